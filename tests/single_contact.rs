//! The paper's single-contact configuration (MODEL §7): one free grain (d = 1) balanced on one fixed grain
//! (d = 1) under gravity, the line of centres tilted by θ from the vertical. Tangential balance needs
//! f_t = m g sin θ ≤ μ f_n, and torque balance about the free grain's centre needs the rolling moment to carry
//! a f_t = a m g sin θ ≤ μ_r f_el, a = R − δ/2; so the grain stands iff tan θ ≤ min(μ, μ_r/(R − δ/2)), and
//! without rolling resistance only at θ = 0.
//!
//! The criterion is static, so each run starts in the static state of its tilt: the contact history is
//! preloaded (through `restore_contacts`, as a checkpoint would) with the springs that carry the load,
//! ξ = −m g sin θ / k_t and δ_r = −a m g sin θ / k_r (capped at μ_r f_el / k_r), and the grain is nudged
//! with ω = 1e-4. Released with unloaded springs instead, the undamped rolling spring overshoots twice its
//! static moment and a grain at 0.9 θ_c yields and falls: a dynamic question, not this one.
//!
//! The criterion also needs a stiff enough rolling spring. Rolling without slip over the fixed grain by dθ
//! turns the grain by (R + R_f)/R dθ = 2 dθ, so U(θ) = m g (R + R_f) cos θ + ½ k_r (2 θ − …)² is a minimum only
//! if k_r > m g (R + R_f) cos θ / 4 ≈ 0.25 (the toppling stiffness). The fixed (k_r = 2.5) and chord
//! (k_r ≈ 2.0) laws pass; the overlap rule (l_c = δ ≈ 1e-3, k_r ≈ 1e-3) does not, and its grain topples at
//! any tilt: a property of that reading of l_c, tested as such.

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::engine::{ContactRecord, Engine, EngineKind};
use granpile::hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile::hooks::{ContactGeometry, LawConfig};

const K_N: f64 = 1000.0;
const MU: f64 = 0.5;
const R: f64 = 0.5;

/// The grain resting on the fixed one at tilt θ with the static overlap δ = m g cos θ / k_n.
fn scene(model: &RollingConfig, theta: f64) -> Scene {
    let overlap = theta.cos() / K_N;
    let dist = 2.0 * R - overlap;
    let laws = LawConfig {
        rolling: model.clone(),
        ..Default::default()
    };
    let mut s = Scene::new(
        vec![
            free(dist * theta.sin(), dist * theta.cos(), 1.0),
            fixed(0.0, 0.0, 1.0),
        ],
        laws,
    );
    s.gravity = [0.0, -1.0];
    s
}

/// The critical tilt: tan θ_c = min(μ, μ_r/(R − δ/2)), with μ_r = μ l_c at the static overlap of that tilt.
fn critical_tilt(model: &RollingConfig) -> f64 {
    // l_c depends (weakly) on δ = cos θ / k_n: iterate the fixed point.
    let mut theta: f64 = 0.0;
    for _ in 0..50 {
        let overlap = theta.cos() / K_N;
        theta = (MU * contact_length(model, theta) / (R - overlap / 2.0))
            .min(MU)
            .atan();
    }
    theta
}

/// l_c of the static contact at tilt θ under `model` (0 without rolling resistance).
fn contact_length(model: &RollingConfig, theta: f64) -> f64 {
    let overlap = theta.cos() / K_N;
    let g = ContactGeometry::from_separation([2.0 * R - overlap, 0.0], R, R).unwrap();
    match model {
        RollingConfig::Fixed { l_c, .. } => *l_c,
        RollingConfig::ContactLength { rule, .. } => rule.length(&g),
        RollingConfig::None => 0.0,
    }
}

/// Tilt of the line of centres sampled every step up to time `t` (stops early once the grain has fallen off).
fn tilts(kind: EngineKind, model: &RollingConfig, theta: f64, t: f64) -> Vec<f64> {
    let s = scene(model, theta);
    let layout = s.compiled_laws().layout();
    let mut e: Box<dyn Engine> = s.build(kind);
    // Static loads of MODEL §3 at this tilt (i = the free grain, n from it to the fixed one).
    let (f_n, f_t) = (theta.cos(), theta.sin());
    let a = R - f_n / K_N / 2.0;
    let mut history = vec![0.0; layout.len];
    if let Some(k) = layout.tangential {
        history[k] = -f_t / (K_N / 2.0);
    }
    if let Some(k) = layout.rolling {
        let l_c = contact_length(model, theta);
        let (k_r, cap) = (K_N * l_c * l_c, MU * l_c * f_n);
        history[k] = -(a * f_t).min(cap) / k_r;
    }
    // The forces of that static state: the contact carries the weight, no net torque.
    let mut g = e.grains().clone();
    let k = common::slot(e.as_ref(), 0);
    (g.fx[k], g.fy[k], g.torque[k], g.omega[k]) = (0.0, 1.0, 0.0, 1e-4);
    e.restore_grains(g);
    e.restore_contacts(&[ContactRecord {
        i: 0,
        j: 1,
        history,
    }]);
    let mut out = Vec::new();
    while e.time() < t {
        e.step();
        let p = common::pos(e.as_ref(), 0);
        out.push(p[0].atan2(p[1]));
        if p[1] < 0.5 {
            break; // fallen well off the top
        }
    }
    out
}

/// The grain stands: its tilt stays within 1e-3 θ_c of the start for 60 time units.
fn assert_stands(kind: EngineKind, model: &RollingConfig, theta: f64, theta_c: f64) {
    let th = tilts(kind, model, theta, 60.0);
    let worst = th.iter().fold(0.0_f64, |w, &x| w.max((x - theta).abs()));
    assert!(
        worst < 1e-3 * theta_c,
        "{kind} {model:?}: θ = {theta:.5} (θ_c = {theta_c:.5}) moved by {worst:.3e}"
    );
}

fn assert_falls(kind: EngineKind, model: &RollingConfig, theta: f64, theta_c: f64) {
    let fell = *tilts(kind, model, theta, 200.0).last().unwrap();
    assert!(
        (fell - theta).abs() > 0.3,
        "{kind} {model:?}: θ = {theta:.5} (θ_c = {theta_c:.5}) only reached {fell:.5}"
    );
}

/// Rolling stiffness of the static contact at tilt θ, k_r = k_n l_c².
fn rolling_stiffness(model: &RollingConfig, theta: f64) -> f64 {
    K_N * contact_length(model, theta).powi(2)
}

/// k_r below which a grain rolling over the fixed grain topples: m g (R + R_f) cos θ / 4.
fn toppling_stiffness(theta: f64) -> f64 {
    2.0 * R * theta.cos() / 4.0
}

#[test]
fn with_rolling_resistance_the_grain_stands_below_the_critical_tilt_and_falls_above() {
    let stiff = [
        RollingConfig::fixed(0.05, 0.0),
        RollingConfig::contact_length(ContactLengthRule::Chord, 0.0),
    ];
    for kind in ENGINES {
        for model in &stiff {
            let theta_c = critical_tilt(model);
            assert!(
                rolling_stiffness(model, theta_c) > toppling_stiffness(0.0),
                "{model:?} is not stiff"
            );
            assert_stands(kind, model, 0.9 * theta_c, theta_c);
            assert_falls(kind, model, 1.1 * theta_c, theta_c);
        }
    }
}

#[test]
fn a_rolling_spring_softer_than_the_toppling_stiffness_holds_no_single_contact() {
    let soft = RollingConfig::contact_length(ContactLengthRule::Overlap, 0.0);
    for kind in ENGINES {
        let theta_c = critical_tilt(&soft);
        assert!(rolling_stiffness(&soft, theta_c) < toppling_stiffness(0.0));
        assert_falls(kind, &soft, 0.5 * theta_c, theta_c);
    }
}

#[test]
fn without_rolling_resistance_any_tilt_falls() {
    for kind in ENGINES {
        assert_falls(kind, &RollingConfig::None, 0.01, 0.0);
        assert_falls(kind, &RollingConfig::None, 1e-4, 0.0);
    }
}
