//! Contact history lifetime (issue #2): created at first overlap, dropped on separation — a grain that bounces
//! twice starts fresh the second time — and gone with a removed grain (the orifice removes substrate grains).

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::hooks::normal::NormalConfig;
use granpile::hooks::LawConfig;

/// A grain dropped with a sideways speed onto a fixed grain: friction loads the tangential spring.
fn bouncing() -> Scene {
    let laws = LawConfig {
        normal: NormalConfig {
            e_n: Some(0.9),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut s = Scene::new(vec![free(0.0, 1.2, 1.0), fixed(0.0, 0.0, 1.0)], laws);
    s.grains[0].velocity = [0.05, 0.0];
    s.grains[0].omega = 0.3;
    s.gravity = [0.0, -1.0];
    s
}

#[test]
fn a_second_bounce_starts_with_fresh_history() {
    // Between the bounces the grain is in free flight. An engine built from the grains alone at that moment
    // knows no history; if the original engine carried anything from the first contact into the second, the
    // two would part. They must agree to the last bit.
    for kind in ENGINES {
        let s = bouncing();
        let slot = s.compiled_laws().layout().tangential.unwrap();
        let mut e = s.build(kind);
        assert!(
            e.contacts().is_empty(),
            "{kind}: no contact before the fall"
        );
        let mut loaded = 0.0_f64;
        while e.contacts().is_empty() {
            e.step();
            assert!(e.time() < 20.0, "{kind}: no first bounce");
        }
        let first = e.contacts();
        assert_eq!(
            (first[0].i, first[0].j),
            (0, 1),
            "{kind}: contact keyed by (lower id, higher id)"
        );
        while let Some(c) = e.contacts().first() {
            loaded = loaded.max(c.history[slot].abs());
            e.step();
        }
        assert!(
            loaded > 1e-3,
            "{kind}: friction never loaded the spring ({loaded:.2e})"
        );
        let mut setup = s.setup();
        setup.grains = e.grains().clone();
        let mut fresh = granpile::engine::build(kind, granpile::engine::Precision::F64, setup);
        let mut bounces = 0;
        let mut touching = false;
        while bounces < 2 {
            e.step();
            fresh.step();
            assert!(e.time() < 40.0, "{kind}: no second bounce");
            let now = !e.contacts().is_empty();
            if now && !touching {
                bounces += 1;
            }
            touching = now;
            let (a, b) = (e.grains(), fresh.grains());
            for (p, q) in [
                (&a.x, &b.x),
                (&a.y, &b.y),
                (&a.vx, &b.vx),
                (&a.vy, &b.vy),
                (&a.omega, &b.omega),
            ] {
                assert_eq!(
                    p[0].to_bits(),
                    q[0].to_bits(),
                    "{kind}: history leaked into the next bounce"
                );
            }
            assert_eq!(e.contacts(), fresh.contacts());
        }
    }
}

#[test]
fn removing_a_grain_drops_its_contacts() {
    for kind in ENGINES {
        // A grain resting on a fixed grain; remove the fixed one and the contact goes with it.
        let overlap = 1.0 / 1000.0;
        let mut s = Scene::new(
            vec![free(0.0, 1.0 - overlap, 1.0), fixed(0.0, 0.0, 1.0)],
            LawConfig::default(),
        );
        s.gravity = [0.0, -1.0];
        let mut e = s.build(kind);
        for _ in 0..200 {
            e.step();
        }
        assert_eq!(e.contacts().len(), 1, "{kind}: resting contact");
        e.remove_grains(&[1]);
        assert!(
            e.contacts().is_empty(),
            "{kind}: history survived the removal"
        );
        // The first half kick after the removal still carries the last contact force (the removal acts at
        // t + dt/2, see `Engine::remove_grains`); from the next force evaluation on the grain falls freely.
        e.step();
        let v0 = common::vel(e.as_ref(), 0)[1];
        let t0 = e.time();
        for _ in 0..200 {
            e.step();
            assert!(
                e.contacts().is_empty(),
                "{kind}: a contact with a removed grain came back"
            );
        }
        // Free fall from then on: Δv = −g Δt.
        let dv = common::vel(e.as_ref(), 0)[1] - v0;
        assert!((dv + (e.time() - t0)).abs() < 1e-9, "{kind}: Δv = {dv}");
    }
}
