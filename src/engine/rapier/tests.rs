//! Tests of what is Rapier only: its sets mirror our grains and positions, both [`Detection`]s give the same
//! trajectory, the setting reaches the engine. The engine contract ([`crate::engine::contract_tests`]) runs on
//! this engine with either detection. Run: `cargo test --release --lib engine::`.

use granpile_hooks::{GrainExtremes, LawConfig};

use super::*;
use crate::engine::contract_tests::{
    assert_same, free, laws, scene, setup, small_heap, substrate, Listed, Rng, Subject, D_MAX,
};
use crate::engine::{build_with, EngineSettings, Precision};

impl Subject for RapierEngine {
    fn listed(&self) -> Listed {
        Listed::of(&self.verlet, &self.grains)
    }

    fn redetect(&mut self) {
        self.verlet.detach(&self.grains);
    }
}

const DETECTIONS: [Detection; 2] = [Detection::BroadPhase, Detection::Pipeline];

#[test]
fn rapier_only_mirrors_our_positions() {
    for detection in DETECTIONS {
        // Through the engine interface, as the simulator builds it.
        let mut e = build_with(
            EngineKind::Rapier,
            Precision::F64,
            detection,
            setup(small_heap(), laws(true), 1e-3, 1.0, 0.1),
        );
        assert_eq!(e.kind(), EngineKind::Rapier);
        e.run(1_000);
        assert!(e.stats().contacts > 10, "{}", e.stats().contacts);
        // The internals of the same run, on a concrete engine.
        let mut r = RapierEngine::with_detection(
            setup(small_heap(), laws(true), 1e-3, 1.0, 0.1),
            detection,
        );
        assert_eq!(r.detection(), detection);
        r.run(1_000);
        assert_eq!(r.grains().x, e.grains().x);
        let anchors = r.listed().at_rebuild;
        for s in 0..anchors.len() {
            let (body, collider, no_solver) = r.world.inspect(anchors.id[s]).unwrap();
            let at = (anchors.x[s] as f32, anchors.y[s] as f32);
            assert!(no_solver, "{detection:?}: Rapier's solver is off");
            if anchors.is_free(s) {
                let (t, v) = body.unwrap();
                assert_eq!(
                    (t.x, t.y),
                    at,
                    "{detection:?}: body at our last detected position"
                );
                assert_eq!((v.x, v.y), (0.0, 0.0), "{detection:?}: never integrated");
            }
            assert_eq!((collider.x, collider.y), at, "{detection:?}: collider too");
        }
    }
}

/// One body per free grain and one collider per grain, through additions and removals of free and fixed
/// grains; and both detections step the same trajectory through them, bit for bit.
#[test]
fn detections_agree_through_slot_changes() {
    let run = |detection: Detection| {
        let mut e = RapierEngine::with_detection(
            setup(scene(5, 120, 14.0, 0.0), laws(true), 2e-3, 1.0, 0.2),
            detection,
        );
        let counts = |e: &RapierEngine, what: &str| {
            let g = e.grains();
            assert_eq!(
                e.rapier_counts(),
                (g.n_free, g.len()),
                "{detection:?} {what}: Rapier sets"
            );
        };
        counts(&e, "start");
        for round in 0..3 {
            e.run(400);
            let g = e.grains();
            let (x0, y0) = (g.x[0], g.y[0]);
            e.add_grains(&[free(x0 + 0.9, y0, 1.0), free(3.0, 20.0 + round as f64, 1.0)]);
            counts(&e, "added");
            e.run(100);
            let g = e.grains();
            let victims = [g.id[1], g.id[5], g.id[g.n_free + 3], g.id[g.len() - 1]];
            e.remove_grains(&victims);
            counts(&e, "removed");
            e.step();
            counts(&e, "stepped");
        }
        e.run(400);
        assert!(e.stats().contacts > 50);
        e
    };
    let (a, b) = (run(Detection::BroadPhase), run(Detection::Pipeline));
    assert_same(&a, &b, "broad phase vs pipeline");
}

/// `detection` is a field of the engine settings, omitted from their JSON when it is the default.
#[test]
fn detection_is_an_engine_setting() {
    let settings = EngineSettings {
        engine: EngineKind::Rapier,
        precision: Precision::F64,
        dt: 1e-3,
        gravity: [0.0, -1.0],
        skin: 0.1,
        laws: LawConfig::default(),
        detection: Detection::default(),
    };
    let json = serde_json::to_value(&settings).unwrap();
    assert!(json.get("detection").is_none(), "{json}");
    let mut pipeline = json.clone();
    pipeline["detection"] = "pipeline".into();
    let pipeline: EngineSettings = serde_json::from_value(pipeline).unwrap();
    assert_eq!(pipeline.detection, Detection::Pipeline);
    assert_eq!(
        serde_json::to_value(&pipeline).unwrap()["detection"],
        "pipeline"
    );
    assert_eq!(
        serde_json::from_value::<EngineSettings>(json).unwrap(),
        settings
    );

    let mut a = settings.build(small_heap()).unwrap();
    let mut b = pipeline.build(small_heap()).unwrap();
    a.run(1_000);
    b.run(1_000);
    assert_same(a.as_ref(), b.as_ref(), "settings");
}

/// Manual measurement (no assertion on time): 2000 grains (50 × 40 lattice, spacing 1.2) falling onto fixed
/// d = 0.1 disks at y = 0, gravity −1, with either detection. Run:
/// `cargo test --release --lib detection_benchmark -- --ignored --nocapture`.
#[test]
#[ignore]
fn detection_benchmark() {
    let laws = laws(true);
    let m_min = crate::state::mass_for_diameter(0.95, D_MAX);
    let dt = laws.default_dt(&GrainExtremes {
        m_min,
        i_min: m_min * 0.95 * 0.95 / 8.0,
        r_max: 0.5 * D_MAX,
        free_pairs: true,
        r_fixed_max: 0.05,
        overlap_for_bound: 0.01,
    });
    let mut g = Grains::new();
    substrate(&mut g, -32.0, 32.0);
    let mut rng = Rng::new(1);
    for row in 0..40 {
        for col in 0..50 {
            let d = rng.range(0.95, 1.05);
            g.push(&free(-29.4 + 1.2 * col as f64, 0.6 + 1.2 * row as f64, d));
        }
    }
    let steps: u64 = std::env::var("HEAP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4_000);
    let skin = 0.1;
    println!(
        "heap: {} free + {} fixed grains, dt = {dt:.3e}, {steps} steps, skin {skin}",
        g.n_free,
        g.len() - g.n_free
    );
    let mut states = Vec::new();
    for detection in DETECTIONS {
        let mut e =
            RapierEngine::with_detection(setup(g.clone(), laws.clone(), dt, 1.0, skin), detection);
        // As the protocol does, grains that fell off the substrate's ends leave once below y = −1
        // (checked every 100 steps; each removal forces a detection).
        let t0 = Instant::now();
        let (mut particle_steps, mut done) = (0.0, 0);
        while done < steps {
            let gone = e.grains().free_below(-1.0);
            e.remove_grains(&gone);
            let n = (steps - done).min(100);
            e.run(n);
            done += n;
            particle_steps += (e.grains().n_free as u64 * n) as f64;
        }
        let wall = t0.elapsed().as_secs_f64();
        let st = e.stage_times();
        let us = |d: Duration| d.as_secs_f64() * 1e6 / steps as f64;
        println!(
            "{detection:?}: {:.2e} particle-steps/s, {:.0} µs/step: detection {:.0} (x{} = {:.0} µs each, \
             Rapier {:.0} of it), forces {:.0}, integration {:.0}; end: {} free, {} pairs, {} contacts",
            particle_steps / wall,
            wall * 1e6 / steps as f64,
            us(st.detection),
            e.detections(),
            st.detection.as_secs_f64() * 1e6 / e.detections() as f64,
            e.rapier_time().as_secs_f64() * 1e6 / e.detections() as f64,
            us(st.forces),
            us(st.integration),
            e.grains().n_free,
            e.pair_count(),
            e.stats().contacts,
        );
        states.push(e);
    }
    assert_same(&states[0], &states[1], "heap, both detections");
}
