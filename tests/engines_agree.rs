//! Cross-check (issue #2): the Rapier and the native engine step the same scene to the same trajectories
//! (1e-9 over 10³ steps), and each engine is deterministic (bit-identical reruns).

mod common;

use common::{fixed, free, Scene};
use granpile::engine::{Engine, EngineKind};
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::LawConfig;

fn two_grains() -> Scene {
    let laws = LawConfig {
        rolling: RollingConfig::Fixed {
            l_c: 0.05,
            gamma_r: 0.0,
        },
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
        rolling: RollingConfig::ContactLength {
            rule: Default::default(),
            gamma_r: 0.0,
        },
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

/// (id, x, y, vx, vy, ω) of every free grain, sorted by id.
fn state(e: &dyn Engine) -> Vec<[f64; 6]> {
    let g = e.grains();
    let mut v: Vec<[f64; 6]> = (0..g.n_free)
        .map(|s| [g.id[s] as f64, g.x[s], g.y[s], g.vx[s], g.vy[s], g.omega[s]])
        .collect();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]));
    v
}

fn compare(scene: &Scene, steps: usize) {
    let mut a = scene.build(EngineKind::Native);
    let mut b = scene.build(EngineKind::Rapier);
    let mut worst = 0.0_f64;
    for _ in 0..steps {
        a.step();
        b.step();
        for (p, q) in state(a.as_ref()).iter().zip(state(b.as_ref())) {
            for k in 1..6 {
                worst = worst.max((p[k] - q[k]).abs());
            }
        }
    }
    assert!(worst < 1e-9, "engines differ by {worst:.3e}");
    assert_eq!(a.stats().contacts, b.stats().contacts);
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

#[test]
fn reruns_are_bit_identical() {
    for kind in common::ENGINES {
        let s = twenty_grains();
        let mut a = s.build(kind);
        let mut b = s.build(kind);
        a.run(1500);
        b.run(1500);
        let (sa, sb) = (state(a.as_ref()), state(b.as_ref()));
        for (p, q) in sa.iter().zip(&sb) {
            for k in 0..6 {
                assert_eq!(p[k].to_bits(), q[k].to_bits(), "{kind}: rerun differs");
            }
        }
    }
}
