//! Two-grain normal impact against the clipped linear spring-dashpot (MODEL §3.1, §7): restitution and contact
//! duration of Schwager & Pöschel (2007), and the order at which the error falls as dt halves.
//!
//! Two equal grains (d = 1, m = 1, so m_eff = 1/2) approach head-on at relative speed 1 without gravity. The
//! measured restitution is −v_n(after)/v_n(before); the measured duration runs from the overlap's first zero
//! (positions are exact in free flight, so linear interpolation is exact) to the zero of the unclipped force
//! k_n δ − γ_n v_n (interpolated linearly: O(dt²)). Each error is the worst over six phases of the first
//! contact within a step, since the dashpot's jump at first contact makes the error depend on that phase.
//!
//! Order: the phase of the contact's *end* within a step (where the clipped force has a kink) cannot be held
//! fixed as dt halves, so a second-order error carries a coefficient that wanders by a factor of up to ~3
//! between resolutions, and a least-squares slope over three halvings wanders with it (1.6–2.0 measured for
//! ζ = 0.05). The tests therefore assert the fall over three halvings, n = 100 → 800 steps per t_c:
//! second order falls 64× (more than 20× with that spread), first order 8× (between 5× and 13×). The slope
//! is printed in the failure message.

mod common;

use common::{free, observed_order, Scene, ENGINES};
use granpile::engine::EngineKind;
use granpile::hooks::normal::{
    clipped_contact_duration, clipped_restitution, undamped_contact_duration, NormalConfig,
};
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::tangential::TangentialConfig;
use granpile::hooks::LawConfig;

const K_N: f64 = 1000.0;
const M_EFF: f64 = 0.5;
/// Phases of first contact within a step: sixteen, evenly spaced.
const PHASES: usize = 16;

fn laws(zeta: f64, onset_correction: bool) -> LawConfig {
    LawConfig {
        normal: NormalConfig {
            k_n: K_N,
            e_n: None,
            zeta: Some(zeta),
        },
        tangential: TangentialConfig::None,
        rolling: RollingConfig::None,
        onset_correction,
    }
}

/// (restitution, contact duration) of one impact.
fn impact(kind: EngineKind, zeta: f64, onset: bool, dt: f64, gap: f64) -> (f64, f64) {
    let mut scene = Scene::new(
        vec![
            free(-0.5 - gap / 2.0, 0.0, 1.0),
            free(0.5 + gap / 2.0, 0.0, 1.0),
        ],
        laws(zeta, onset),
    );
    scene.grains[0].velocity = [0.5, 0.0];
    scene.grains[1].velocity = [-0.5, 0.0];
    scene.dt = Some(dt);
    let gamma = 2.0 * zeta * (M_EFF * K_N).sqrt();
    let mut e = scene.build(kind);
    let observe = |e: &dyn granpile::engine::Engine| {
        let (p0, p1) = (common::pos(e, 0), common::pos(e, 1));
        let (v0, v1) = (common::vel(e, 0), common::vel(e, 1));
        let overlap = 1.0 - (p1[0] - p0[0]);
        let v_n = v1[0] - v0[0];
        (e.time(), overlap, K_N * overlap - gamma * v_n, v_n)
    };
    let (mut prev, mut start, mut end) = (observe(e.as_ref()), None, None);
    let limit = 10.0 * undamped_contact_duration(K_N, M_EFF) + gap;
    while e.time() < limit {
        e.step();
        let cur = observe(e.as_ref());
        if start.is_none() && cur.1 > 0.0 {
            start = Some(prev.0 + (0.0 - prev.1) / (cur.1 - prev.1) * dt);
        }
        if start.is_some() && end.is_none() && cur.2 <= 0.0 && prev.2 > 0.0 {
            end = Some(prev.0 + prev.2 / (prev.2 - cur.2) * dt);
        }
        if let (Some(end), Some(start), true) = (end, start, cur.1 < 0.0) {
            // Approach at v_n = −1: e = −v_n(after)/v_n(before) = v_n(after).
            return (cur.3, end - start);
        }
        prev = cur;
    }
    panic!("the impact did not end within {limit}");
}

/// Worst relative errors (restitution, duration) over the phases, at `n` steps per undamped t_c.
fn worst_errors(kind: EngineKind, zeta: f64, onset: bool, n: f64) -> (f64, f64) {
    let dt = undamped_contact_duration(K_N, M_EFF) / n;
    let (e_ref, t_ref) = (
        clipped_restitution(zeta),
        clipped_contact_duration(zeta, K_N, M_EFF),
    );
    (0..PHASES).fold((0.0_f64, 0.0_f64), |(we, wt), k| {
        // The same phases of first contact within a step at every dt: gap = (k + phase) dt, k dt ≈ 0.01.
        let phase = k as f64 / PHASES as f64;
        let (e, t) = impact(kind, zeta, onset, dt, ((0.01 / dt).round() + phase) * dt);
        (
            we.max((e / e_ref - 1.0).abs()),
            wt.max((t / t_ref - 1.0).abs()),
        )
    })
}

#[test]
fn restitution_and_duration_match_the_clipped_law_at_a_hundredth_of_tc() {
    for kind in ENGINES {
        for zeta in [0.05, 0.2, 0.5] {
            let (de, dtc) = worst_errors(kind, zeta, true, 100.0);
            eprintln!(
                "{kind}: ζ = {zeta}: worst restitution error {de:.2e}, duration error {dtc:.2e}"
            );
            assert!(de < 1e-3, "{kind}: ζ = {zeta}: restitution error {de:.2e}");
            assert!(dtc < 1e-3, "{kind}: ζ = {zeta}: duration error {dtc:.2e}");
        }
    }
}

/// (fall of the worst restitution error from n = 100 to 800, least-squares order, errors).
fn convergence(kind: EngineKind, zeta: f64, onset: bool) -> (f64, f64, Vec<f64>) {
    let ns = [100.0, 200.0, 400.0, 800.0];
    let errs: Vec<f64> = ns
        .iter()
        .map(|&n| worst_errors(kind, zeta, onset, n).0)
        .collect();
    let dts: Vec<f64> = ns.iter().map(|n| 1.0 / n).collect();
    (errs[0] / errs[3], observed_order(&dts, &errs), errs)
}

#[test]
fn error_falls_at_second_order_with_the_onset_correction() {
    for kind in ENGINES {
        for zeta in [0.0, 0.05, 0.2, 0.5] {
            let (fall, p, errs) = convergence(kind, zeta, true);
            eprintln!(
                "{kind}: ζ = {zeta}, corrected: fell {fall:.1}× (order {p:.2}), errors {errs:?}"
            );
            assert!(
                fall > 20.0,
                "{kind}: ζ = {zeta}: fell {fall:.1}× (order {p:.2}), errors {errs:?}"
            );
        }
    }
}

#[test]
fn without_the_onset_correction_the_dashpot_jump_makes_it_first_order() {
    for kind in ENGINES {
        // Undamped: the force is continuous at first contact, second order (or better) remains.
        let (fall, p, errs) = convergence(kind, 0.0, false);
        assert!(
            fall > 20.0,
            "{kind}: undamped fell {fall:.1}× (order {p:.2}), errors {errs:?}"
        );
        for zeta in [0.05, 0.2, 0.5] {
            let (fall, p, errs) = convergence(kind, zeta, false);
            eprintln!("{kind}: ζ = {zeta}, plain: fell {fall:.1}× (order {p:.2}), errors {errs:?}");
            assert!(
                (5.0..13.0).contains(&fall),
                "{kind}: ζ = {zeta}: fell {fall:.1}× (order {p:.2}), errors {errs:?}"
            );
            // And the correction is what buys the accuracy: at dt = t_c/100 the plain scheme misses 1e-3.
            assert!(
                errs[0] > 1e-3,
                "{kind}: ζ = {zeta}: plain scheme error {:.2e}",
                errs[0]
            );
        }
    }
}
