//! The two-grain rolling test of MODEL §7 for every rolling model: two equal grains (d = 1, m = 1,
//! I = 1/8) pressed together by opposite loads P along the line of centres, with torques +τ and −τ.
//! - below the cap the relative rotation settles at τ/k_r, each grain at ±τ/(2 k_r);
//! - undamped, each grain oscillates about it at ω_r = sqrt(2 k_r / I);
//! - above the cap (τ > μ_r f_el) the grains spin up at (τ − μ_r f_el)/I;
//! - co-rotating grains (ω_i = ω_j) feel no rolling moment.
//!
//! With ω_i = −ω_j and equal radii the tangential slip v_t = −(ω_i a_i + ω_j a_j) vanishes, so friction stays out.

mod common;

use common::{free, Scene, ENGINES};
use granpile::hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile::hooks::{ContactGeometry, LawConfig};

const K_N: f64 = 1000.0;
const MU: f64 = 0.5;
const P: f64 = 1.0;
const INERTIA: f64 = 1.0 / 8.0;

fn models(gamma_r: f64) -> Vec<RollingConfig> {
    vec![
        RollingConfig::fixed(0.05, gamma_r),
        RollingConfig::contact_length(ContactLengthRule::Chord, gamma_r),
        RollingConfig::contact_length(ContactLengthRule::Overlap, gamma_r),
    ]
}

/// (k_r, rolling cap μ_r f_el) at the static overlap δ = P / k_n, from MODEL §3.3.
fn expected(model: &RollingConfig) -> (f64, f64) {
    let overlap = P / K_N;
    let l_c = match model {
        RollingConfig::Fixed { l_c, .. } => *l_c,
        RollingConfig::ContactLength { rule, .. } => {
            let g = ContactGeometry::from_separation([1.0 - overlap, 0.0], 0.5, 0.5).unwrap();
            rule.length(&g)
        }
        RollingConfig::None => unreachable!(),
    };
    (K_N * l_c * l_c, MU * l_c * K_N * overlap)
}

fn scene(model: &RollingConfig, tau: f64, spin: f64) -> Scene {
    let overlap = P / K_N;
    let laws = LawConfig {
        rolling: model.clone(),
        ..Default::default()
    };
    let mut s = Scene::new(
        vec![
            free(-0.5 + overlap / 2.0, 0.0, 1.0),
            free(0.5 - overlap / 2.0, 0.0, 1.0),
        ],
        laws,
    );
    s.grains[0].omega = spin;
    s.grains[1].omega = spin;
    s.loads = vec![(0, [P, 0.0], tau), (1, [-P, 0.0], -tau)];
    s
}

fn run_until(e: &mut dyn granpile::engine::Engine, t: f64) {
    while e.time() < t {
        e.step();
    }
}

#[test]
fn below_the_cap_the_rotation_settles_at_tau_over_2kr() {
    for kind in ENGINES {
        for model in models(0.0) {
            let (k_r, cap) = expected(&model);
            let tau = 0.5 * cap;
            // Critical damping of the antisymmetric mode I θ̈ + 2 γ_r θ̇ + 2 k_r θ = τ: γ_r = sqrt(2 k_r I).
            let omega_r = (2.0 * k_r / INERTIA).sqrt();
            let gamma_r = (2.0 * k_r * INERTIA).sqrt();
            let damped = match model {
                RollingConfig::Fixed { l_c, .. } => RollingConfig::fixed(l_c, gamma_r),
                RollingConfig::ContactLength { rule, .. } => {
                    RollingConfig::contact_length(rule, gamma_r)
                }
                RollingConfig::None => unreachable!(),
            };
            let mut e = scene(&damped, tau, 0.0).build(kind);
            // (1 + ω t) e^{−ω t} < 1e-9 after ω t = 25.
            run_until(e.as_mut(), 25.0 / omega_r);
            let (a0, a1) = (common::angle(e.as_ref(), 0), common::angle(e.as_ref(), 1));
            let want = tau / (2.0 * k_r);
            assert!(
                (a0 / want - 1.0).abs() < 1e-6,
                "{kind} {model:?}: θ_i = {a0:.6e}, want {want:.6e}"
            );
            assert!(
                (a1 / -want - 1.0).abs() < 1e-6,
                "{kind} {model:?}: θ_j = {a1:.6e}, want {:.6e}",
                -want
            );
        }
    }
}

#[test]
fn undamped_grains_oscillate_at_the_rolling_frequency() {
    for kind in ENGINES {
        for model in models(0.0) {
            let (k_r, cap) = expected(&model);
            let tau = 0.5 * cap;
            let omega_r = (2.0 * k_r / INERTIA).sqrt();
            let mut e = scene(&model, tau, 0.0).build(kind);
            // Times at which ω of grain i crosses zero downwards: the maxima of θ_i(t) = (τ/2k_r)(1 − cos ω_r t).
            let (mut crossings, mut prev, mut peak) = (Vec::new(), (0.0, 0.0), 0.0_f64);
            while crossings.len() < 4 {
                e.step();
                let cur = (e.time(), common::omega(e.as_ref(), 0));
                if prev.1 > 0.0 && cur.1 <= 0.0 {
                    crossings.push(prev.0 + prev.1 / (prev.1 - cur.1) * (cur.0 - prev.0));
                }
                peak = peak.max(common::angle(e.as_ref(), 0));
                prev = cur;
                assert!(
                    e.time() < 20.0 * std::f64::consts::TAU / omega_r,
                    "{kind}: no oscillation"
                );
            }
            let period = (crossings[3] - crossings[0]) / 3.0;
            let want = std::f64::consts::TAU / omega_r;
            assert!(
                (period / want - 1.0).abs() < 1e-3,
                "{kind} {model:?}: period {period:.6}, want {want:.6}"
            );
            // Started from rest, the swing reaches twice the static rotation.
            let static_rotation = tau / (2.0 * k_r);
            assert!(
                (peak / (2.0 * static_rotation) - 1.0).abs() < 1e-3,
                "{kind} {model:?}: peak {peak:.6e}"
            );
        }
    }
}

#[test]
fn above_the_cap_the_grains_spin_up_against_the_capped_moment() {
    for kind in ENGINES {
        for model in models(0.0) {
            let (k_r, cap) = expected(&model);
            let tau = 2.0 * cap;
            let alpha = (tau - cap) / INERTIA;
            // The relative rotation (τ/k_r)(1 − cos ω_r t) reaches the cap cap/k_r at ω_r t = π/3.
            let yield_time = std::f64::consts::FRAC_PI_3 / (2.0 * k_r / INERTIA).sqrt();
            let mut e = scene(&model, tau, 0.0).build(kind);
            run_until(e.as_mut(), 2.0 * yield_time);
            let (t0, w0) = (e.time(), common::omega(e.as_ref(), 0));
            run_until(e.as_mut(), 2.0 * yield_time + 1.0);
            let (t1, w1) = (e.time(), common::omega(e.as_ref(), 0));
            let measured = (w1 - w0) / (t1 - t0);
            assert!(
                (measured / alpha - 1.0).abs() < 1e-6,
                "{kind} {model:?}: α = {measured:.6e}, want {alpha:.6e}"
            );
            assert!(
                e.stats().rolling_at_cap == 1,
                "{kind} {model:?}: contact not at the rolling cap"
            );
        }
    }
}

#[test]
fn co_rotation_gives_no_rolling_moment() {
    // The pressed pair turns as one rigid body: ω_i = ω_j = ω and v = ω × (x − centre), so neither the
    // rolling displacement nor the tangential slip grows.
    let spin = 0.1;
    for kind in ENGINES {
        for model in models(0.0) {
            let mut s = scene(&model, 0.0, spin);
            let half = 0.5 - P / K_N / 2.0;
            s.grains[0].velocity = [0.0, -spin * half];
            s.grains[1].velocity = [0.0, spin * half];
            let layout = s.compiled_laws().layout();
            let slot = layout.rolling.expect("rolling model has a rolling slot");
            let mut e = s.build(kind);
            for _ in 0..500 {
                e.step();
                let c = e.contacts();
                assert_eq!(c.len(), 1, "{kind}: the pressed pair stays in contact");
                assert_eq!(
                    c[0].history[slot], 0.0,
                    "{kind} {model:?}: rolling displacement appeared"
                );
                assert_eq!(common::omega(e.as_ref(), 0), common::omega(e.as_ref(), 1));
            }
            assert!(
                common::angle(e.as_ref(), 0) > 0.0,
                "{kind}: the pair did turn"
            );
        }
    }
}

#[test]
fn the_shipped_two_grain_rolling_scenario_swings_to_twice_the_static_rotation() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/two-grain-rolling.json");
    let scenario = granpile::scenario::Scenario::load(&path).unwrap();
    let (k_r, tau) = (2.5, 0.0125);
    for kind in ENGINES {
        let mut e = granpile::engine::build(kind, scenario.precision, scenario.setup().unwrap());
        let mut peak = 0.0_f64;
        while e.time() < scenario.duration {
            e.step();
            peak = peak.max(common::angle(e.as_ref(), 0));
        }
        let want = 2.0 * tau / (2.0 * k_r);
        assert!(
            (peak / want - 1.0).abs() < 1e-3,
            "{kind}: peak {peak:.6e}, want {want:.6e}"
        );
    }
}
