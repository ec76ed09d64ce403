//! Tests of the Rapier engine. Run: `cargo test --release --lib engine::rapier`.

use std::collections::BTreeSet;

use granpile_hooks::rolling::RollingConfig;
use granpile_hooks::{Advance, ContactGeometry, ContactLaws, GrainExtremes, Kinematics, LawConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::state::mass_for_diameter;

const D_MAX: f64 = 1.05;

fn laws(rolling: bool) -> ContactLaws<f64> {
    let mut cfg = LawConfig::default();
    if rolling {
        cfg.rolling = RollingConfig::Fixed {
            l_c: 0.05,
            gamma_r: 0.0,
        };
    }
    ContactLaws::compile(&cfg).unwrap()
}

fn free(x: f64, y: f64, d: f64) -> GrainSpec {
    GrainSpec::at_rest([x, y], 0.5 * d, mass_for_diameter(d, D_MAX), false)
}

/// Fixed disks of diameter 0.1 on y = 0, touching, centres from `x0` to `x1`.
fn substrate(g: &mut Grains, x0: f64, x1: f64) -> Vec<GrainId> {
    let n = ((x1 - x0) / 0.1).round() as usize;
    (0..=n)
        .map(|k| {
            g.push(&GrainSpec::at_rest(
                [x0 + 0.1 * k as f64, 0.0],
                0.05,
                0.0,
                true,
            ))
        })
        .collect()
}

fn setup(grains: Grains, laws: ContactLaws<f64>, gravity: f64, skin: f64) -> Setup {
    Setup {
        grains,
        laws,
        dt: 1e-3,
        gravity: [0.0, -gravity],
        skin,
    }
}

const ALL_OPTIONS: [RapierOptions; 6] = {
    let d = [
        Detection::BroadPhase,
        Detection::Pipeline,
        Detection::PipelineFiltered,
    ];
    let h = [HistoryMode::Inline, HistoryMode::Map];
    let mut out = [RapierOptions {
        detection: Detection::BroadPhase,
        history: HistoryMode::Inline,
    }; 6];
    let mut k = 0;
    while k < 6 {
        out[k] = RapierOptions {
            detection: d[k / 2],
            history: h[k % 2],
        };
        k += 1;
    }
    out
};

/// Slot pairs `i < j`, not both fixed, with centre distance < R_i + R_j + `extra`, by brute force.
fn brute_pairs(g: &Grains, extra: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for i in 0..g.len() {
        for j in i + 1..g.len() {
            if !g.is_free(i) && !g.is_free(j) {
                continue;
            }
            let (dx, dy) = (g.x[j] - g.x[i], g.y[j] - g.y[i]);
            let reach = g.radius[i] + g.radius[j] + extra;
            let d2 = dx * dx + dy * dy;
            if d2 < reach * reach && d2 > 0.0 {
                out.push((i, j));
            }
        }
    }
    out
}

fn id_pairs(g: &Grains, slots: &[(usize, usize)]) -> BTreeSet<(GrainId, GrainId)> {
    slots
        .iter()
        .map(|&(i, j)| {
            let (a, b) = (g.id[i], g.id[j]);
            (a.min(b), a.max(b))
        })
        .collect()
}

fn contact_ids(e: &RapierEngine) -> BTreeSet<(GrainId, GrainId)> {
    e.contacts().iter().map(|r| (r.i, r.j)).collect()
}

/// The grains as they were at the last detection (free grains at their anchors).
fn at_last_detection(e: &RapierEngine) -> Grains {
    let mut g = e.g.clone();
    for (s, a) in e.anchor.iter().enumerate() {
        g.x[s] = a[0];
        g.y[s] = a[1];
    }
    g
}

/// The engine's pair list and contacts against brute force (the statistics too, unless grains were removed
/// since the last evaluation).
fn check_pairs(e: &RapierEngine, what: &str) {
    check_pairs_and(e, what, true)
}

fn check_pairs_and(e: &RapierEngine, what: &str, with_stats: bool) {
    let g = e.grains();
    if e.pairs_valid {
        assert_eq!(
            e.pair_slots(),
            brute_pairs(&at_last_detection(e), e.skin),
            "{what}: Verlet list"
        );
    }
    let touching = brute_pairs(g, 0.0);
    assert_eq!(contact_ids(e), id_pairs(g, &touching), "{what}: contacts");
    if with_stats {
        assert_eq!(e.stats().contacts, touching.len(), "{what}: stats");
    }
}

/// Random free grains (overlaps below 0.15 d) above and on a substrate, with random velocities, shifted
/// by `offset` along x (far from the origin f32 positions are coarse).
fn random_scene(seed: u64, n: usize, offset: f64) -> Grains {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = Grains::new();
    substrate(&mut g, -8.0, 8.0);
    for s in g.n_free..g.len() {
        g.x[s] += offset;
    }
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    while placed.len() < n {
        let d = rng.random_range(0.95..1.05);
        let x = rng.random_range(-8.0..8.0);
        let y = rng.random_range(0.45..9.0);
        if placed.iter().any(|&(px, py, pd)| {
            ((px - x).powi(2) + (py - y).powi(2)).sqrt() < 0.5 * (pd + d) - 0.15
        }) {
            continue;
        }
        placed.push((x, y, d));
        let mut s = free(x + offset, y, d);
        s.velocity = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        s.omega = rng.random_range(-2.0..2.0);
        g.push(&s);
    }
    g
}

#[test]
fn pairs_match_brute_force() {
    for (seed, offset) in [(0, 0.0), (1, 0.0), (2, 0.0), (3, 2000.0)] {
        for options in ALL_OPTIONS {
            let what = |t: &str| format!("seed {seed} at x + {offset} {options:?} {t}");
            let mut e = RapierEngine::with_options(
                setup(random_scene(seed, 120, offset), laws(true), 1.0, 0.2),
                options,
            );
            check_pairs(&e, &what("start"));
            assert!(e.stats().contacts > 20, "the scene has contacts");
            for round in 0..4 {
                e.run(150);
                check_pairs(&e, &what(&format!("round {round}")));
            }
            // Grains added (one overlapping a grain) and removed mid-run, free and fixed.
            let g = e.grains();
            let (x0, y0) = (g.x[0], g.y[0]);
            let new = e.add_grains(&[free(x0 + 0.9, y0, 1.0), free(3.0, 20.0, 1.0)]);
            assert_eq!(new.len(), 2);
            // Contacts are those of the last evaluation: the new grains' appear with the next step.
            assert!(contact_ids(&e)
                .iter()
                .all(|&(a, b)| !new.contains(&a) && !new.contains(&b)));
            e.step();
            check_pairs(&e, &what("added"));
            assert!(contact_ids(&e)
                .iter()
                .any(|&(a, b)| a == new[0] || b == new[0]));
            let g = e.grains();
            let victims = [g.id[1], g.id[5], g.id[g.n_free + 3], g.id[g.len() - 1]];
            e.remove_grains(&victims);
            check_pairs_and(&e, &what("removed"), false);
            for round in 0..2 {
                e.run(100);
                check_pairs(&e, &what(&format!("after changes {round}")));
            }
            assert_eq!(
                e.rapier_counts(),
                (e.grains().n_free, e.grains().len()),
                "{}",
                what("rapier sets")
            );
        }
    }
}

#[test]
fn rapier_only_mirrors_our_positions() {
    for detection in [
        Detection::BroadPhase,
        Detection::Pipeline,
        Detection::PipelineFiltered,
    ] {
        let options = RapierOptions {
            detection,
            history: HistoryMode::Inline,
        };
        // Through the engine interface, as the simulator builds it.
        let mut e: Box<dyn Engine> = if options == RapierOptions::default() {
            crate::engine::build(
                EngineKind::Rapier,
                crate::engine::Precision::F64,
                setup(small_heap(), laws(true), 1.0, 0.1),
            )
        } else {
            Box::new(RapierEngine::with_options(
                setup(small_heap(), laws(true), 1.0, 0.1),
                options,
            ))
        };
        assert_eq!(e.kind(), EngineKind::Rapier);
        e.run(1_000);
        assert!(e.stats().contacts > 10, "{}", e.stats().contacts);
        // The internals of the same run, on a concrete engine.
        let mut r = RapierEngine::with_options(setup(small_heap(), laws(true), 1.0, 0.1), options);
        r.run(1_000);
        assert_eq!(r.grains().x, e.grains().x);
        let anchors = at_last_detection(&r);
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

/// A grain of diameter 1 on a substrate from −3 to 3, overlapping a few disks.
fn grain_on_substrate(x: f64) -> (Grains, Vec<GrainId>, GrainId) {
    let mut g = Grains::new();
    let sub = substrate(&mut g, -3.0, 3.0);
    let id = g.push(&free(x, 0.54, 1.0));
    (g, sub, id)
}

#[test]
fn resting_grain_forces_match_direct_sum() {
    for rolling in [false, true] {
        let (g0, _, id) = grain_on_substrate(0.03);
        let laws = laws(rolling);
        let e = RapierEngine::new(setup(g0.clone(), laws.clone(), 1.0, 0.1));
        let g = e.grains();
        let s = g.slot(id).unwrap();

        // Direct: the kernel against every substrate disk, at rest, with fresh history.
        let (mut fx, mut fy, mut tq, mut n) = (0.0, 0.0, 0.0, 0);
        for k in 0..g.len() {
            if k == s {
                continue;
            }
            let dx = [g.x[k] - g.x[s], g.y[k] - g.y[s]];
            let Some(geom) = ContactGeometry::from_separation(dx, g.radius[s], g.radius[k]) else {
                continue;
            };
            let mut h = vec![0.0; laws.history_len()];
            let r = laws.evaluate(
                &geom,
                g.effective_mass(s, k),
                &Kinematics::default(),
                &mut h,
                Advance {
                    dt: 0.0,
                    fresh: true,
                },
            );
            // At rest the normal force is the spring alone.
            assert!((r.f_n - 1000.0 * geom.overlap).abs() < 1e-12);
            fx -= r.force_on_j[0];
            fy -= r.force_on_j[1];
            tq += r.torque_i;
            n += 1;
        }
        assert!(n >= 2, "the grain touches several disks ({n})");
        assert_eq!(e.stats().contacts, n);
        for (a, b) in [(g.fx[s], fx), (g.fy[s], fy), (g.torque[s], tq)] {
            assert!((a - b).abs() < 1e-12, "engine {a} vs direct {b}");
        }
        assert!(fy > 0.0);

        // Settled (the rocking in the pocket between two disks decays slowly), the substrate carries the
        // weight and the grain is at rest (SPEC §5.3 thresholds).
        let mut e = e;
        e.run(120_000);
        let g = e.grains();
        let s = g.slot(id).unwrap();
        let m = g.mass(s);
        assert!(g.kinetic_energy() < 1e-8, "at rest: {}", g.kinetic_energy());
        // Net force (contacts + gravity) below 1e-4 m g, net torque below 1e-4.
        assert!((g.fy[s] - m).abs() < 1e-4 * m, "{} vs weight {m}", g.fy[s]);
        assert!(
            g.fx[s].abs() < 1e-4 * m,
            "rolling {rolling}: fx {}",
            g.fx[s]
        );
        assert!(g.torque[s].abs() < 1e-4);
        // The substrate reaction (the opposite of the force on it) equals the weight to 1e-3.
        let f = e.stats().force_on_fixed;
        assert!(
            (-f[1] / m - 1.0).abs() < 1e-3 && f[0].abs() < 1e-3 * m,
            "{f:?}"
        );
    }
}

#[test]
fn removing_substrate_under_a_grain_drops_it() {
    for detection in [
        Detection::BroadPhase,
        Detection::Pipeline,
        Detection::PipelineFiltered,
    ] {
        let (g0, sub, id) = grain_on_substrate(0.05);
        let options = RapierOptions {
            detection,
            history: HistoryMode::Inline,
        };
        let mut e = RapierEngine::with_options(setup(g0, laws(true), 1.0, 0.1), options);
        e.run(10_000);
        let before = e.contacts();
        assert!(before.len() >= 2, "resting in a pocket: {before:?}");
        assert!(
            before.iter().any(|r| r.history.iter().any(|&h| h != 0.0)),
            "some history to purge"
        );

        // The orifice: the disks with |x| < 0.65 go; the gap between the remaining ones is 1.2 d.
        let g = e.grains();
        let hole: Vec<GrainId> = sub
            .iter()
            .copied()
            .filter(|&k| g.x[g.slot(k).unwrap()].abs() < 0.65)
            .collect();
        assert!(before
            .iter()
            .all(|r| hole.contains(&r.i) || hole.contains(&r.j)));
        let (bodies, colliders) = e.rapier_counts();
        e.remove_grains(&hole);
        assert_eq!(e.rapier_counts(), (bodies, colliders - hole.len()));
        assert!(e.contacts().is_empty(), "{detection:?}: history purged");
        assert!(e.history.is_empty());
        let g = e.grains();
        assert!(hole.iter().all(|&k| g.slot(k).is_none()));
        let y0 = g.y[g.slot(id).unwrap()];

        let mut steps = 0;
        while e.grains().y[e.grains().slot(id).unwrap()] > -1.0 {
            e.step();
            assert_eq!(
                e.stats().contacts,
                0,
                "{detection:?}: falls through the gap"
            );
            steps += 1;
            assert!(steps < 5_000, "{detection:?}: the grain fell");
        }
        // Free fall from rest down to y = −1.
        let t = steps as f64 * 1e-3;
        let expected = (2.0 * (y0 + 1.0)).sqrt();
        assert!((t - expected).abs() < 0.01, "fall time {t} vs {expected}");
        assert!(e.contacts().is_empty());
    }
}

#[test]
fn detection_runs_only_on_displacement() {
    // Resting: no detection at all once settled.
    let (g0, _, _) = grain_on_substrate(0.0);
    let mut e = RapierEngine::new(setup(g0, laws(true), 1.0, 0.1));
    e.run(10_000);
    let settled = e.detections();
    e.run(5_000);
    assert_eq!(e.detections(), settled, "a resting grain never re-detects");

    // Free fall from rest: one detection per skin/2 of fall.
    let mut g = Grains::new();
    g.push(&free(0.0, 0.0, 1.0));
    let skin = 0.2;
    let mut e = RapierEngine::new(setup(g, laws(false), 1.0, skin));
    assert_eq!(e.detections(), 1);
    let n = 3_000;
    e.run(n);
    let t = n as f64 * 1e-3;
    let fall = 0.5 * t * t;
    let v_max = t;
    let extra = (e.detections() - 1) as f64;
    assert!((-e.grains().y[0] - fall).abs() < 1e-9);
    assert!(
        extra <= fall / (0.5 * skin),
        "{extra} detections for {fall}"
    );
    assert!(
        extra >= fall / (0.5 * skin + v_max * 1e-3) - 1.0,
        "{extra} detections for {fall}"
    );
}

#[test]
fn two_grain_collision_conserves_momentum() {
    let mut g = Grains::new();
    let mut a = free(-0.7, 0.0, 0.95);
    a.velocity = [1.0, 0.05];
    a.omega = 3.0;
    let mut b = free(0.7, 0.35, 1.05);
    b.velocity = [-0.8, 0.0];
    b.omega = -1.0;
    g.push(&a);
    g.push(&b);
    let mut e = RapierEngine::new(setup(g, laws(true), 0.0, 0.1));
    let momentum = |g: &Grains| {
        let (mut p, mut l) = ([0.0; 2], 0.0);
        for s in 0..g.n_free {
            let m = g.mass(s);
            p[0] += m * g.vx[s];
            p[1] += m * g.vy[s];
            l += m * (g.x[s] * g.vy[s] - g.y[s] * g.vx[s]) + g.omega[s] / g.inv_inertia[s];
        }
        (p, l)
    };
    let (p0, l0) = momentum(e.grains());
    let mut touched = 0;
    for _ in 0..2_000 {
        e.step();
        touched += e.stats().contacts;
    }
    assert!(touched > 30, "they collided ({touched} contact steps)");
    assert_eq!(e.stats().contacts, 0, "and separated");
    let (p1, l1) = momentum(e.grains());
    for k in 0..2 {
        assert!((p1[k] - p0[k]).abs() < 1e-13, "{p0:?} → {p1:?}");
    }
    assert!((l1 - l0).abs() < 1e-12, "{l0} → {l1}");
    // The collision changed the motion (it was not a miss).
    assert!((e.grains().vx[0] - 1.0).abs() > 0.1);
}

/// A small frictional heap with rolling resistance: 60 grains dropped on a substrate.
fn small_heap() -> Grains {
    let mut g = Grains::new();
    substrate(&mut g, -6.0, 6.0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for row in 0..6 {
        for col in 0..10 {
            let d = rng.random_range(0.95..1.05);
            let x = -5.4 + 1.2 * col as f64 + rng.random_range(-0.05..0.05);
            g.push(&free(x, 0.6 + 1.2 * row as f64, d));
        }
    }
    g
}

fn assert_same_state(a: &RapierEngine, b: &RapierEngine, what: &str) {
    crate::state::assert_bit_identical(a.grains(), b.grains(), what);
    assert_eq!(a.contacts(), b.contacts(), "{what}: contacts");
}

#[test]
fn every_variant_and_skin_gives_the_same_trajectory() {
    let steps = 2_500;
    let mut reference = RapierEngine::new(setup(small_heap(), laws(true), 1.0, 0.0));
    reference.run(steps);
    assert!(reference.stats().contacts > 50);
    assert_eq!(reference.detections(), steps + 1, "skin 0: every step");
    for options in ALL_OPTIONS {
        for skin in [0.1, 0.4] {
            let mut e =
                RapierEngine::with_options(setup(small_heap(), laws(true), 1.0, skin), options);
            e.run(steps);
            assert!(
                e.detections() < steps / 4,
                "{options:?}: {}",
                e.detections()
            );
            assert_same_state(&reference, &e, &format!("{options:?} skin {skin}"));
        }
    }
}

#[test]
fn checkpoint_restart_is_bit_identical() {
    for options in [ALL_OPTIONS[0], ALL_OPTIONS[1], ALL_OPTIONS[4]] {
        let mut straight =
            RapierEngine::with_options(setup(small_heap(), laws(true), 1.0, 0.1), options);
        straight.run(1_500);
        // A removal before the checkpoint, so that ids and slots disagree.
        let victim = straight.grains().id[3];
        straight.remove_grains(&[victim]);
        straight.run(300);

        // Through JSON, as a checkpoint file would (exact only with serde_json's `float_roundtrip`).
        let saved = serde_json::to_string(&(
            straight.grains(),
            straight.contacts(),
            straight.time(),
            straight.steps(),
        ))
        .unwrap();
        let (grains, contacts, time, steps): (Grains, Vec<ContactRecord>, f64, u64) =
            serde_json::from_str(&saved).unwrap();
        let mut restarted =
            RapierEngine::with_options(setup(grains.clone(), laws(true), 1.0, 0.1), options);
        restarted.restore_contacts(&contacts);
        restarted.restore_grains(grains);
        restarted.set_clock(time, steps);
        assert_eq!(restarted.contacts(), contacts);

        straight.run(700);
        restarted.run(700);
        assert_same_state(&straight, &restarted, &format!("{options:?}"));
        assert_eq!(straight.time().to_bits(), restarted.time().to_bits());
        assert_eq!(straight.steps(), restarted.steps());
    }
}

/// Grain B rests on the substrate, C is balanced on top of B with a spin, A is far away. Removing A swaps C
/// in front of B: the B–C pair is then evaluated as (C, B), and its rolling history must follow.
fn stack() -> (Grains, [GrainId; 3]) {
    let mut g = Grains::new();
    let a = g.push(&free(-20.0, 5.0, 1.0));
    let b = g.push(&free(0.0, 0.5 + 0.05 - 0.001, 1.0));
    let mut top = free(0.0, 1.55 - 0.002, 1.0);
    top.omega = 0.5;
    let c = g.push(&top);
    substrate(&mut g, -2.0, 2.0);
    (g, [a, b, c])
}

#[test]
fn history_orientation_follows_slot_swaps() {
    for options in [ALL_OPTIONS[0], ALL_OPTIONS[1]] {
        let (g, [a, b, c]) = stack();
        let mut with_removal =
            RapierEngine::with_options(setup(g.clone(), laws(true), 1.0, 0.1), options);
        let mut without = RapierEngine::with_options(setup(g, laws(true), 1.0, 0.1), options);
        with_removal.run(300);
        without.run(300);
        with_removal.remove_grains(&[a]);
        // The same re-detection in the reference run (nothing removed).
        without.invalidate();
        let gw = with_removal.grains();
        assert!(gw.slot(c).unwrap() < gw.slot(b).unwrap(), "C now before B");
        let rec = |e: &RapierEngine| {
            e.contacts()
                .into_iter()
                .find(|r| (r.i, r.j) == (b, c))
                .expect("B–C contact")
        };
        let rolling = laws(true).layout().rolling.unwrap();
        let r0 = rec(&without);
        assert!(r0.history[rolling].abs() > 1e-5, "rolling history built up");
        assert_eq!(rec(&with_removal), r0);

        with_removal.run(400);
        without.run(400);
        let r1 = rec(&without);
        let r2 = rec(&with_removal);
        for k in 0..r1.history.len() {
            assert!(
                (r1.history[k] - r2.history[k]).abs() < 1e-12,
                "{options:?}: {r1:?} vs {r2:?}"
            );
        }
        for id in [b, c] {
            let (g1, g2) = (without.grains(), with_removal.grains());
            let (s1, s2) = (g1.slot(id).unwrap(), g2.slot(id).unwrap());
            assert!((g1.omega[s1] - g2.omega[s2]).abs() < 1e-12);
            assert!((g1.x[s1] - g2.x[s2]).abs() < 1e-12);
        }
    }
}

#[test]
fn restored_records_may_come_in_either_orientation() {
    let (g, [_, b, c]) = stack();
    let mut e = RapierEngine::new(setup(g, laws(true), 1.0, 0.1));
    e.run(300);
    let records = e.contacts();
    let swapped: Vec<ContactRecord> = records
        .iter()
        .map(|r| {
            let mut h = r.history.clone();
            h[laws(true).layout().rolling.unwrap()] *= -1.0;
            ContactRecord {
                i: r.j,
                j: r.i,
                history: h,
            }
        })
        .collect();
    e.restore_contacts(&swapped);
    assert_eq!(e.contacts(), records);
    assert!(records.iter().any(|r| (r.i, r.j) == (b, c)));
}

/// Manual measurement (no assertion on time): 2000 grains (50 × 40 lattice, spacing 1.2) falling onto fixed
/// d = 0.1 disks at y = 0, gravity −1. Run:
/// `cargo test --release --lib heap_benchmark -- --ignored --nocapture`.
#[test]
#[ignore]
fn heap_benchmark() {
    let laws = laws(true);
    let m_min = mass_for_diameter(0.95, D_MAX);
    let dt = laws.default_dt(&GrainExtremes {
        m_min,
        i_min: m_min * 0.95 * 0.95 / 8.0,
        r_max: 0.5 * D_MAX,
        free_pairs: true,
        overlap_for_bound: 0.01,
    });
    // HEAP_JITTER=a shifts each grain by a random x in [−a, a] (the exact lattice falls into columns).
    let jitter: f64 = std::env::var("HEAP_JITTER")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0);
    let mut g = Grains::new();
    substrate(&mut g, -32.0, 32.0);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for row in 0..40 {
        for col in 0..50 {
            let d = rng.random_range(0.95..1.05);
            let dx = if jitter > 0.0 {
                rng.random_range(-jitter..jitter)
            } else {
                0.0
            };
            g.push(&free(
                -29.4 + 1.2 * col as f64 + dx,
                0.6 + 1.2 * row as f64,
                d,
            ));
        }
    }
    let steps: u64 = std::env::var("HEAP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4_000);
    let skin = 0.1;
    println!(
        "heap: {} free + {} fixed grains, dt = {dt:.3e}, {steps} steps, skin {skin}, jitter {jitter}",
        g.n_free,
        g.len() - g.n_free
    );
    // HEAP_ONLY=k runs variant k of ALL_OPTIONS alone (for profiling).
    let only: Option<usize> = std::env::var("HEAP_ONLY").ok().and_then(|s| s.parse().ok());
    let mut states = Vec::new();
    for (k, options) in ALL_OPTIONS.into_iter().enumerate() {
        if only.is_some_and(|o| o != k) {
            continue;
        }
        let mut e = RapierEngine::with_options(
            Setup {
                grains: g.clone(),
                laws: laws.clone(),
                dt,
                gravity: [0.0, -1.0],
                skin,
            },
            options,
        );
        // As the protocol does, grains that fell off the substrate's ends leave once below y = −1
        // (checked every 100 steps; each removal forces a detection).
        let t0 = Instant::now();
        let mut particle_steps = 0.0;
        let mut done = 0;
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
        let us = |d: std::time::Duration| d.as_secs_f64() * 1e6 / steps as f64;
        println!(
            "{:?}/{:?}: {:.2e} particle-steps/s, {:.0} µs/step: detection {:.0} (x{} = {:.0} µs each, \
             Rapier {:.0} of it), forces {:.0}, integration {:.0}; end: {} free, {} pairs, {} contacts",
            options.detection,
            options.history,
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
        let g = e.grains();
        let ys = (0..g.n_free).map(|s| g.y[s]);
        let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
        let xs = (0..g.n_free).map(|s| g.x[s]);
        let (xl, xh) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
        println!(
            "    end state: y in [{lo:.2}, {hi:.2}], x in [{xl:.2}, {xh:.2}], kinetic energy per grain {:.2e}, \
             max overlap {:.2e}",
            g.kinetic_energy() / g.n_free as f64,
            e.stats().max_overlap
        );
        states.push(e);
    }
    for e in &states[1..] {
        assert_same_state(&states[0], e, "heap variants");
    }
}
