//! The paper's single-contact configuration (SPEC §7): one free grain (d = 1) balanced on one fixed grain
//! (d = 1) under gravity, the line of centres tilted by θ from the vertical. Tangential balance needs
//! f_t = m g sin θ ≤ μ f_n, and torque balance about the free grain's centre needs the rolling moment to carry
//! a f_t = a m g sin θ ≤ μ_r f_el, a = R − δ/2; so the grain stands iff tan θ ≤ min(μ, μ_r/(R − δ/2)), and
//! without rolling resistance only at θ = 0.

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::engine::{Engine, EngineKind};
use granpile::hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile::hooks::{ContactGeometry, LawConfig};

const K_N: f64 = 1000.0;
const MU: f64 = 0.5;
const R: f64 = 0.5;

/// The grain resting on the fixed one at tilt θ with the static overlap δ = m g cos θ / k_n.
fn scene(model: &RollingConfig, theta: f64) -> Scene {
    let overlap = theta.cos() / K_N;
    let dist = 2.0 * R - overlap;
    let mut laws = LawConfig::default();
    laws.rolling = model.clone();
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
        let g = ContactGeometry::from_separation([2.0 * R - overlap, 0.0], R, R).unwrap();
        let l_c = match model {
            RollingConfig::Fixed { l_c, .. } => *l_c,
            RollingConfig::ContactLength { rule, .. } => rule.length(&g),
            RollingConfig::None => 0.0,
        };
        theta = (MU * l_c / (R - overlap / 2.0)).min(MU).atan();
    }
    theta
}

/// Tilt of the line of centres after time `t`.
fn tilt_after(kind: EngineKind, model: &RollingConfig, theta: f64, t: f64) -> f64 {
    let mut e: Box<dyn Engine> = scene(model, theta).build(kind);
    while e.time() < t {
        e.step();
        let p = common::pos(e.as_ref(), 0);
        if p[1] < 0.5 {
            break; // fallen well off the top
        }
    }
    let p = common::pos(e.as_ref(), 0);
    p[0].atan2(p[1])
}

fn rolling_models() -> Vec<RollingConfig> {
    vec![
        RollingConfig::Fixed {
            l_c: 0.05,
            gamma_r: 0.0,
        },
        RollingConfig::ContactLength {
            rule: ContactLengthRule::Chord,
            gamma_r: 0.0,
        },
        RollingConfig::ContactLength {
            rule: ContactLengthRule::Overlap,
            gamma_r: 0.0,
        },
    ]
}

#[test]
fn with_rolling_resistance_the_grain_stands_below_the_critical_tilt_and_falls_above() {
    for kind in ENGINES {
        for model in rolling_models() {
            let theta_c = critical_tilt(&model);
            let below = 0.5 * theta_c;
            let stood = tilt_after(kind, &model, below, 40.0);
            assert!(
                (stood - below).abs() < 0.05 * theta_c,
                "{kind} {model:?}: θ = {below:.4} (θ_c = {theta_c:.4}) moved to {stood:.4}"
            );
            let above = 1.5 * theta_c;
            let fell = tilt_after(kind, &model, above, 200.0);
            assert!(
                fell > above + 0.3,
                "{kind} {model:?}: θ = {above:.4} (θ_c = {theta_c:.4}) only reached {fell:.4}"
            );
        }
    }
}

#[test]
fn without_rolling_resistance_any_tilt_falls() {
    for kind in ENGINES {
        let fell = tilt_after(kind, &RollingConfig::None, 0.01, 60.0);
        assert!(fell > 0.3, "{kind}: θ = 0.01 only reached {fell:.4}");
        let stood = tilt_after(kind, &RollingConfig::None, 0.0, 60.0);
        assert_eq!(stood, 0.0, "{kind}: the perfectly balanced grain moved");
    }
}
