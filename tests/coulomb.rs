//! Coulomb friction on one contact with rotation locked (MODEL §3.2, §7): a grain on a (nearly) flat fixed
//! surface under gravity tilted by θ sticks with bounded creep when tan θ < μ and slides with acceleration
//! g (sin θ − μ cos θ) when tan θ > μ.
//!
//! The surface is the top of a fixed disk of radius 10⁵ d, so the contact normal turns by at most 1e-5 rad over
//! a slide of 1 d; the grain's rotation is locked (zero inverse inertia) so that only sliding can relieve the
//! tangential load.

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::engine::EngineKind;
use granpile::hooks::LawConfig;

const MU: f64 = 0.5;
const BIG: f64 = 2.0e5;

fn scene(theta: f64) -> Scene {
    let overlap = theta.cos() / 1000.0;
    let mut s = Scene::new(
        vec![free(0.0, 0.5 - overlap, 1.0), fixed(0.0, -BIG / 2.0, BIG)],
        LawConfig::default(),
    );
    s.gravity = [theta.sin(), -theta.cos()];
    s.lock_rotation = vec![0];
    s
}

/// x of the grain at times `ts`.
fn track(kind: EngineKind, theta: f64, ts: &[f64]) -> Vec<(f64, f64)> {
    let mut e = scene(theta).build(kind);
    ts.iter()
        .map(|&t| {
            while e.time() < t {
                e.step();
            }
            (common::pos(e.as_ref(), 0)[0], common::vel(e.as_ref(), 0)[0])
        })
        .collect()
}

#[test]
fn below_the_friction_angle_the_grain_sticks_with_bounded_creep() {
    for kind in ENGINES {
        let theta = (0.8 * MU).atan();
        let xs = track(kind, theta, &[10.0, 20.0, 40.0]);
        // Elastic tangential deflection f_t/k_t = sin θ / 500 ≈ 7e-4: the grain stays within a few of those,
        // and has stopped creeping once the contact is loaded.
        assert!(
            xs[2].0.abs() < 5e-3,
            "{kind}: drifted to x = {:.3e}",
            xs[2].0
        );
        assert!(
            (xs[2].0 - xs[1].0).abs() < 1e-6,
            "{kind}: creeps {:.3e}",
            xs[2].0 - xs[1].0
        );
        assert!(
            xs[2].1.abs() < 1e-6,
            "{kind}: still moving at {:.3e}",
            xs[2].1
        );
    }
}

#[test]
fn above_the_friction_angle_the_grain_slides_at_the_coulomb_acceleration() {
    for kind in ENGINES {
        let theta = (1.2 * MU).atan();
        let expected = theta.sin() - MU * theta.cos();
        let vs = track(kind, theta, &[4.0, 8.0]);
        let measured = (vs[1].1 - vs[0].1) / 4.0;
        assert!(
            (measured / expected - 1.0).abs() < 1e-3,
            "{kind}: acceleration {measured:.6} vs g(sin θ − μ cos θ) = {expected:.6}"
        );
    }
}
