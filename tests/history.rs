//! Contact history lifetime (issue #2): created at first overlap, dropped on separation — a grain that bounces
//! twice starts fresh the second time — and gone with a removed grain (the orifice removes substrate grains).

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::hooks::normal::NormalConfig;
use granpile::hooks::LawConfig;

/// A grain dropped with a sideways speed onto a fixed grain: friction loads the tangential spring.
fn bouncing() -> Scene {
    let mut laws = LawConfig::default();
    laws.normal = NormalConfig {
        e_n: Some(0.9),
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
    for kind in ENGINES {
        let s = bouncing();
        let dt = s.dt();
        let slot = s.compiled_laws().layout().tangential.unwrap();
        let mut e = s.build(kind);
        assert!(
            e.contacts().is_empty(),
            "{kind}: no contact before the fall"
        );
        let (mut contacts_seen, mut was_touching, mut last_xi) = (0, false, 0.0_f64);
        while contacts_seen < 2 {
            e.step();
            assert!(e.time() < 20.0, "{kind}: fewer than two bounces");
            let c = e.contacts();
            assert!(c.len() <= 1);
            match (was_touching, c.first()) {
                (false, Some(rec)) => {
                    contacts_seen += 1;
                    assert_eq!(
                        (rec.i, rec.j),
                        (0, 1),
                        "{kind}: contact keyed by (lower id, higher id)"
                    );
                    // Fresh: ξ has grown over at most one step, |ξ| ≤ |v_t| dt with |v_t| ≤ |v| + R|ω|.
                    let bound = (0.05 + 0.5 * 0.3 + 1.0) * dt;
                    assert!(
                        rec.history[slot].abs() <= bound,
                        "{kind}: history not fresh: {:?}",
                        rec.history
                    );
                    if contacts_seen == 2 {
                        // The first contact ended loaded: a carried-over spring would be far larger.
                        assert!(
                            last_xi.abs() > 10.0 * bound,
                            "{kind}: first contact left ξ = {last_xi:.2e}"
                        );
                    }
                }
                (true, Some(rec)) => last_xi = rec.history[slot],
                (true, None) => {}
                (false, None) => {}
            }
            was_touching = !c.is_empty();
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
