//! Cross-check (issue #2): the Rapier and the native engine step the same scene to the same trajectories bit for
//! bit (same pairs in the same canonical order through the same kernel), and each engine is deterministic
//! (bit-identical reruns).

mod common;

use common::{fixed, free, Scene};
use granpile::engine::{Engine, EngineKind};
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::LawConfig;

fn two_grains() -> Scene {
    let laws = LawConfig {
        rolling: RollingConfig::fixed(0.05, 0.0),
        ..Default::default()
    };
    let mut s = Scene::new(vec![free(-0.6, 0.0, 1.0), free(0.6, 0.3, 0.96)], laws);
    s.grains[0].velocity = [0.8, 0.1];
    s.grains[0].omega = 1.0;
    s.grains[1].velocity = [-0.7, -0.2];
    s
}

/// Twenty grains stacked on a short row of fixed grains, pushing apart and settling.
fn twenty_grains() -> Scene {
    let laws = LawConfig {
        rolling: RollingConfig::contact_length(Default::default(), 0.0),
        ..Default::default()
    };
    let mut grains = Vec::new();
    // A 4 × 5 stack at unit spacing on the substrate: polydisperse neighbours overlap from the start.
    for k in 0..20 {
        let (col, row) = (k % 4, k / 4);
        let d = 0.95 + 0.1 * ((k * 7 % 11) as f64 / 10.0);
        let x = -1.5 + col as f64 + 0.05 * (row % 2) as f64;
        grains.push(free(x, 0.52 + row as f64, d));
    }
    for k in 0..60 {
        grains.push(fixed(-2.95 + 0.1 * k as f64, 0.0, 0.1));
    }
    let mut s = Scene::new(grains, laws);
    s.gravity = [0.0, -1.0];
    s
}

/// Both engines, stepped side by side: after every step the whole state (positions, velocities, angles, forces,
/// slot order), the contacts with their history and the statistics agree to the last bit.
fn compare(scene: &Scene, steps: usize) {
    compare_with(scene, steps, |_, _| {});
}

/// [`compare`], calling `change` on each engine before every step (grains added or removed at run time).
fn compare_with(scene: &Scene, steps: usize, change: impl Fn(usize, &mut dyn Engine)) {
    let mut a = scene.build(EngineKind::Native);
    let mut b = scene.build(EngineKind::Rapier);
    for step in 1..=steps {
        change(step, a.as_mut());
        change(step, b.as_mut());
        a.step();
        b.step();
        let (ga, gb) = (a.grains(), b.grains());
        if ga.state_hash() != gb.state_hash() {
            // Name the first differing value.
            for (name, u, v) in [
                ("x", &ga.x, &gb.x),
                ("y", &ga.y, &gb.y),
                ("vx", &ga.vx, &gb.vx),
                ("vy", &ga.vy, &gb.vy),
                ("omega", &ga.omega, &gb.omega),
                ("angle", &ga.angle, &gb.angle),
                ("fx", &ga.fx, &gb.fx),
                ("fy", &ga.fy, &gb.fy),
                ("torque", &ga.torque, &gb.torque),
            ] {
                for (s, (p, q)) in u.iter().zip(v).enumerate() {
                    assert_eq!(
                        p.to_bits(),
                        q.to_bits(),
                        "step {step}: {name}[{s}] {p} vs {q}"
                    );
                }
            }
            assert_eq!(ga.id, gb.id, "step {step}: slot order");
            panic!("step {step}: state hashes differ");
        }
        assert_eq!(a.contacts(), b.contacts(), "step {step}: contacts");
        assert_eq!(a.stats(), b.stats(), "step {step}: statistics");
    }
}

#[test]
fn two_grains_agree_in_both_engines() {
    compare(&two_grains(), 1000);
}

#[test]
fn twenty_grains_agree_in_both_engines() {
    let s = twenty_grains();
    let mut e = s.build(EngineKind::Native);
    e.run(1000);
    assert!(
        e.stats().contacts > 10,
        "the scene must be dense enough to test something: {} contacts at t = {}",
        e.stats().contacts,
        e.time()
    );
    compare(&s, 1000);
}

/// Grains removed (free and fixed: slots reshuffle, pairs change orientation) and added during the run.
#[test]
fn slot_changes_agree_in_both_engines() {
    compare_with(&twenty_grains(), 1500, |step, e| match step {
        300 => e.remove_grains(&[0, 7, 25]),
        600 => {
            e.add_grains(&[free(-0.2, 6.0, 1.0), free(0.9, 6.5, 0.97)]);
        }
        900 => e.remove_grains(&[3, 40, 41, 80]),
        _ => {}
    });
}

#[test]
fn reruns_are_bit_identical() {
    for kind in common::ENGINES {
        let s = twenty_grains();
        let mut a = s.build(kind);
        let mut b = s.build(kind);
        a.run(1500);
        b.run(1500);
        assert_eq!(
            a.grains().state_hash(),
            b.grains().state_hash(),
            "{kind}: rerun differs"
        );
        assert_eq!(a.contacts(), b.contacts(), "{kind}: rerun contacts differ");
    }
}
