//! The two rolling-law options of the sensitivity study (MODEL §3.3), at two-grain level in both engines.
//!
//! `laws.rolling.displacement = rolling_velocity` (Jiang's original, LAMMPS `rolling sds`): the rolling spring
//! is the length R_eff δ_r, with k_roll = k_r/R_ref² and μ_roll = μ_r/R_ref, R_ref = d/4, and the moment is R_eff
//! times its force. So a pair's moment is −k_r s² δθ capped at s μ_r f_el, s = R_eff/R_ref:
//! - two grains of diameter d (s = 1) follow the `spin` trajectory bit for bit;
//! - a grain on a 0.1 d substrate disk (s = 2/11) and an unequal free pair (d and 0.6 d, s = 3/4) feel
//!   −k_r s² δθ below the cap and s μ_r f_el at it, with δθ the relative rotation the engine integrated,
//!   also on a contact's first step (the onset rule of MODEL §4.3: the spring advances over τ = δ/(−v_n));
//! - an equal pair of 0.6 d grains (s = 0.6) is the oscillator of tests/rolling.rs with k_r s² and cap s μ_r f_el.
//!
//! `laws.rolling.substrate = false`: a grain rolling on a substrate disk feels no rolling moment there (δ_r
//! stays 0), while its contact with a free neighbour in the same scene keeps the full law, sticking and at
//! the cap; both engines step the scene bit for bit alike.
//!
//! The rolling moment of a contact (i, j) is read off the grain j when that is j's only contact: the force on
//! j is f_n n + f_t t and its torque τ_j = −a_j f_t − M_r (MODEL §3), so M_r = −τ_j − a_j f_t, from the
//! engine's stored contact force and torque alone.

mod common;

use common::{fixed, free, Scene, ENGINES};
use granpile::engine::{Engine, EngineKind};
use granpile::hooks::rolling::{
    ContactLengthRule, RollingConfig, RollingDisplacement, REFERENCE_RADIUS,
};
use granpile::hooks::{ContactGeometry, LawConfig};

const K_N: f64 = 1000.0;
const MU: f64 = 0.5;
const P: f64 = 1.0;

/// The two rolling models with `rolling_velocity` (γ_r = `gamma_r`).
fn velocity_models(gamma_r: f64) -> Vec<RollingConfig> {
    [
        RollingConfig::fixed(0.05, gamma_r),
        RollingConfig::contact_length(ContactLengthRule::Chord, gamma_r),
    ]
    .into_iter()
    .map(|m| m.with_displacement(RollingDisplacement::RollingVelocity))
    .collect()
}

fn laws(rolling: &RollingConfig) -> LawConfig {
    LawConfig {
        rolling: rolling.clone(),
        ..Default::default()
    }
}

/// s = R_eff/R_ref.
fn scale(r_i: f64, r_j: f64) -> f64 {
    r_i * r_j / (r_i + r_j) / REFERENCE_RADIUS
}

/// What one contact (i, j) looks like after a step, from the engine's state.
struct Seen {
    geometry: ContactGeometry<f64>,
    /// M_r on i.
    moment: f64,
    /// Relative rotation θ_i − θ_j integrated by the engine.
    rotation: f64,
    /// δ_r of the contact's history (oriented from the lower id, i).
    history: f64,
}

/// The contact between the `i`-th and `j`-th created grains (i < j), when grain j has no other contact.
fn seen(e: &dyn Engine, laws: &LawConfig, i: usize, j: usize) -> Option<Seen> {
    let g = e.grains();
    let (si, sj) = (common::slot(e, i), common::slot(e, j));
    let dx = [g.x[sj] - g.x[si], g.y[sj] - g.y[si]];
    let geometry = ContactGeometry::from_separation(dx, g.radius[si], g.radius[sj])?;
    let t = geometry.t();
    let (_, a_j) = geometry.lever_arms();
    let f_t = g.fx[sj] * t[0] + g.fy[sj] * t[1];
    let slot = granpile::hooks::ContactLaws::compile(laws)
        .unwrap()
        .layout()
        .rolling
        .expect("a rolling model");
    let record = e
        .contacts()
        .into_iter()
        .find(|c| (c.i, c.j) == (i as u32, j as u32))?;
    Some(Seen {
        geometry,
        moment: -g.torque[sj] - a_j * f_t,
        rotation: g.angle[si] - g.angle[sj],
        history: record.history[slot],
    })
}

/// (k_r, μ_r) of the spin law at this contact: k_n l_c², μ l_c.
fn spin_law(model: &RollingConfig, g: &ContactGeometry<f64>) -> (f64, f64) {
    let l_c = match model {
        RollingConfig::Fixed { l_c, .. } => *l_c,
        RollingConfig::ContactLength { rule, .. } => rule.length(g),
        RollingConfig::None => unreachable!(),
    };
    (K_N * l_c * l_c, MU * l_c)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs()
}

/// The pressed pair of tests/rolling.rs (two grains of diameter `d` along x, loads ±P, torques ±τ).
fn pressed_pair(model: &RollingConfig, d: f64, tau: f64) -> Scene {
    let overlap = P / K_N;
    let mut s = Scene::new(
        vec![
            free(-0.5 * d + overlap / 2.0, 0.0, d),
            free(0.5 * d - overlap / 2.0, 0.0, d),
        ],
        laws(model),
    );
    s.loads = vec![(0, [P, 0.0], tau), (1, [-P, 0.0], -tau)];
    s
}

#[test]
fn rolling_velocity_between_two_d_grains_is_the_spin_trajectory() {
    for kind in ENGINES {
        for velocity in velocity_models(0.0)
            .into_iter()
            .chain(velocity_models(0.05))
        {
            let spin = velocity
                .clone()
                .with_displacement(RollingDisplacement::Spin);
            // Below the cap (a quarter of the fixed law's cap) and well above it.
            for tau in [0.00625, 0.1] {
                let mut a = pressed_pair(&spin, 1.0, tau).build(kind);
                let mut b = pressed_pair(&velocity, 1.0, tau).build(kind);
                assert_eq!(a.dt(), b.dt(), "{kind} {velocity:?}");
                for _ in 0..3000 {
                    a.step();
                    b.step();
                }
                assert!(
                    common::angle(a.as_ref(), 0) > 1e-4,
                    "{kind}: the pair turned"
                );
                assert_eq!(
                    a.grains().state_hash(),
                    b.grains().state_hash(),
                    "{kind} {velocity:?} τ = {tau}"
                );
                assert_eq!(a.contacts(), b.contacts(), "{kind} {velocity:?} τ = {tau}");
            }
        }
    }
}

/// A grain of diameter d on a substrate disk (0.1 d), pressed onto it by P with a torque τ (i: the grain,
/// j: the disk), or an unequal free pair (d and 0.6 d) pressed together with torques ±τ.
#[derive(Clone, Copy, Debug)]
enum Pair {
    OnSubstrate,
    Unequal,
}

impl Pair {
    fn radii(self) -> (f64, f64) {
        match self {
            Pair::OnSubstrate => (0.5, 0.05),
            Pair::Unequal => (0.5, 0.3),
        }
    }

    fn pressed(self, model: &RollingConfig, tau: f64) -> Scene {
        let (r_i, r_j) = self.radii();
        let dist = r_i + r_j - P / K_N;
        match self {
            Pair::OnSubstrate => {
                let mut s = Scene::new(
                    vec![free(0.0, dist, 2.0 * r_i), fixed(0.0, 0.0, 2.0 * r_j)],
                    laws(model),
                );
                s.loads = vec![(0, [0.0, -P], tau)];
                s
            }
            Pair::Unequal => {
                let mut s = Scene::new(
                    vec![free(0.0, 0.0, 2.0 * r_i), free(dist, 0.0, 2.0 * r_j)],
                    laws(model),
                );
                s.loads = vec![(0, [P, 0.0], tau), (1, [-P, 0.0], -tau)];
                s
            }
        }
    }

    /// The grains apart by `gap` along the line of centres, closing at `speed`, grain i spinning at `spin`.
    fn approaching(self, model: &RollingConfig, gap: f64, speed: f64, spin: f64) -> Scene {
        let (r_i, r_j) = self.radii();
        let mut s = match self {
            Pair::OnSubstrate => Scene::new(
                vec![
                    free(0.0, r_i + r_j + gap, 2.0 * r_i),
                    fixed(0.0, 0.0, 2.0 * r_j),
                ],
                laws(model),
            ),
            Pair::Unequal => Scene::new(
                vec![
                    free(0.0, 0.0, 2.0 * r_i),
                    free(r_i + r_j + gap, 0.0, 2.0 * r_j),
                ],
                laws(model),
            ),
        };
        s.grains[0].velocity = match self {
            Pair::OnSubstrate => [0.0, -speed],
            Pair::Unequal => [speed, 0.0],
        };
        s.grains[0].omega = spin;
        s
    }
}

#[test]
fn rolling_velocity_moment_is_scaled_below_and_at_the_cap() {
    for kind in ENGINES {
        for model in velocity_models(0.0) {
            for pair in [Pair::OnSubstrate, Pair::Unequal] {
                let (r_i, r_j) = pair.radii();
                let s = scale(r_i, r_j);
                let g0 =
                    ContactGeometry::from_separation([r_i + r_j - P / K_N, 0.0], r_i, r_j).unwrap();
                let (_, mu_r) = spin_law(&model, &g0);
                let cap0 = s * mu_r * P;
                for (tau, at_cap) in [(0.3 * cap0, false), (10.0 * cap0, true)] {
                    let what = format!("{kind} {model:?} {pair:?} τ = {tau:.3e}");
                    let scene = pair.pressed(&model, tau);
                    let mut e = scene.build(kind);
                    let (mut peak, mut capped) = (0.0_f64, 0);
                    // 2000 steps ≈ 2.3 time units: below the cap, before the grain on the disk has rolled
                    // far (it topples: MODEL §3.3); above it, until the grain has rolled off the disk.
                    for _ in 0..2000 {
                        e.step();
                        let Some(c) = seen(e.as_ref(), &scene.laws, 0, 1) else {
                            assert!(at_cap, "{what}: the pair stays in contact");
                            break;
                        };
                        let (k_r, mu_r) = spin_law(&model, &c.geometry);
                        let cap = s * mu_r * K_N * c.geometry.overlap;
                        assert!(c.moment.abs() <= cap * (1.0 + 1e-9), "{what}");
                        peak = peak.max(c.moment.abs() / cap);
                        if e.stats().rolling_at_cap == 1 {
                            capped += 1;
                            assert!(close(c.moment.abs(), cap, 1e-9), "{what}: {}", c.moment);
                            assert!(
                                c.moment * c.rotation < 0.0,
                                "{what}: the cap opposes the roll"
                            );
                        } else {
                            // The analytic moment of the relative rotation the engine integrated (after
                            // a rescaling at the cap, of the rescaled spring).
                            let spring = if capped == 0 { c.rotation } else { c.history };
                            assert!(
                                close(c.moment, -k_r * s * s * spring, 1e-9),
                                "{what}: M_r = {:e}, −k_r s² δθ = {:e}",
                                c.moment,
                                -k_r * s * s * spring
                            );
                            if capped == 0 {
                                assert!(close(c.history, c.rotation, 1e-9), "{what}");
                            }
                        }
                    }
                    if at_cap {
                        assert!(capped > 300, "{what}: {capped} steps at the cap");
                    } else {
                        assert_eq!(capped, 0, "{what}");
                        // The soft spring of a grain on a substrate disk loads slowly (the chord's
                        // k_r s² ≈ 0.01: a quarter period ≈ 5 time units).
                        assert!(peak > 0.03, "{what}: the spring was loaded ({peak})");
                    }
                }
            }
        }
    }
}

#[test]
fn rolling_velocity_first_step_follows_the_onset_rule() {
    let speed = 0.5;
    for kind in ENGINES {
        for model in velocity_models(0.0) {
            for pair in [Pair::OnSubstrate, Pair::Unequal] {
                let (r_i, r_j) = pair.radii();
                let s = scale(r_i, r_j);
                let dt = pair.approaching(&model, 0.0, speed, 0.0).dt();
                // Spin rates with the first moment below and above the cap; four phases of first contact.
                for (spin, at_cap) in [(2.0, false), (1000.0, true)] {
                    for phase in [0.1, 0.4, 0.7, 0.95] {
                        let what = format!("{kind} {model:?} {pair:?} ω = {spin} phase {phase}");
                        let gap = speed * dt * (3.0 - phase);
                        let scene = pair.approaching(&model, gap, speed, spin);
                        let mut e = scene.build(kind);
                        let c = loop {
                            e.step();
                            if let Some(c) = seen(e.as_ref(), &scene.laws, 0, 1) {
                                break c;
                            }
                            assert!(e.steps() < 10, "{what}: no contact");
                        };
                        // No force before the contact: the predicted approach speed is `speed`.
                        let onset = (c.geometry.overlap / speed).min(dt);
                        assert!(onset < dt, "{what}");
                        let (k_r, mu_r) = spin_law(&model, &c.geometry);
                        let cap = s * mu_r * K_N * c.geometry.overlap;
                        let trial = -k_r * s * s * spin * onset;
                        assert_eq!(trial.abs() > cap, at_cap, "{what}");
                        if at_cap {
                            assert!(close(c.moment, -cap, 1e-9), "{what}: {:e}", c.moment);
                            // The stored spring holds the cap (γ_r = 0).
                            assert!(close(c.history, cap / (k_r * s * s), 1e-9), "{what}");
                        } else {
                            assert!(close(c.history, spin * onset, 1e-9), "{what}");
                            assert!(close(c.moment, trial, 1e-9), "{what}: {:e}", c.moment);
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn equal_grains_off_the_reference_size_oscillate_with_the_scaled_law() {
    let d = 0.6;
    let (r, m) = (0.5 * d, d * d);
    let inertia = m * r * r / 2.0;
    let s = scale(r, r);
    for kind in ENGINES {
        for model in velocity_models(0.0) {
            let g0 = ContactGeometry::from_separation([d - P / K_N, 0.0], r, r).unwrap();
            let (k_r, mu_r) = spin_law(&model, &g0);
            let (k, cap) = (k_r * s * s, s * mu_r * P);
            let omega_r = (2.0 * k / inertia).sqrt();
            let what = format!("{kind} {model:?}");

            // Critically damped: the rotation settles at ±τ/(2 k_r s²). γ_r scales by s² too.
            let gamma_r = (2.0 * k * inertia).sqrt() / (s * s);
            let damped = match &model {
                RollingConfig::Fixed { l_c, .. } => RollingConfig::fixed(*l_c, gamma_r),
                RollingConfig::ContactLength { rule, .. } => {
                    RollingConfig::contact_length(*rule, gamma_r)
                }
                RollingConfig::None => unreachable!(),
            }
            .with_displacement(RollingDisplacement::RollingVelocity);
            let tau = 0.5 * cap;
            let mut e = pressed_pair(&damped, d, tau).build(kind);
            while e.time() < 25.0 / omega_r {
                e.step();
            }
            let want = tau / (2.0 * k);
            let a0 = common::angle(e.as_ref(), 0);
            assert!(
                (a0 / want - 1.0).abs() < 1e-6,
                "{what}: θ = {a0:e}, want {want:e}"
            );

            // Undamped: the period is 2π/ω_r (the swing reaches twice the static moment: stay below the cap).
            let mut e = pressed_pair(&model, d, 0.25 * cap).build(kind);
            let (mut crossings, mut prev) = (Vec::new(), (0.0, 0.0));
            while crossings.len() < 4 {
                e.step();
                let cur = (e.time(), common::omega(e.as_ref(), 0));
                if prev.1 > 0.0 && cur.1 <= 0.0 {
                    crossings.push(prev.0 + prev.1 / (prev.1 - cur.1) * (cur.0 - prev.0));
                }
                prev = cur;
                assert!(e.time() < 100.0 / omega_r, "{what}: no oscillation");
            }
            let period = (crossings[3] - crossings[0]) / 3.0;
            let want = std::f64::consts::TAU / omega_r;
            assert!(
                (period / want - 1.0).abs() < 1e-3,
                "{what}: {period} vs {want}"
            );

            // Above the scaled cap the grains spin up at (τ − s μ_r f_el)/I.
            let tau = 3.0 * cap;
            let mut e = pressed_pair(&model, d, tau).build(kind);
            while e.time() < 1.0 {
                e.step();
            }
            let (t0, w0) = (e.time(), common::omega(e.as_ref(), 0));
            while e.time() < 2.0 {
                e.step();
            }
            let (t1, w1) = (e.time(), common::omega(e.as_ref(), 0));
            let alpha = (tau - cap) / inertia;
            let measured = (w1 - w0) / (t1 - t0);
            assert!(
                (measured / alpha - 1.0).abs() < 1e-6,
                "{what}: α = {measured} vs {alpha}"
            );
            assert_eq!(e.stats().rolling_at_cap, 1, "{what}");
        }
    }
}

/// Grain A (d) on a substrate disk F (0.1 d) and pressed by a free neighbour B (d) from the right: ids A = 0,
/// B = 1, F = 2. Loads hold A on F and B against A; torques τ on A and −τ on B roll A on F and roll A and B
/// against each other.
fn grain_on_substrate_with_neighbour(rolling: &RollingConfig, tau: f64) -> Scene {
    let overlap = P / K_N;
    let y = 0.55 - overlap;
    let mut s = Scene::new(
        vec![
            free(0.0, y, 1.0),
            free(1.0 - overlap, y, 1.0),
            fixed(0.0, 0.0, 0.1),
        ],
        laws(rolling),
    );
    s.loads = vec![(0, [P, -P], tau), (1, [-P, 0.0], -tau)];
    s
}

#[test]
fn without_substrate_rolling_only_free_pairs_feel_a_rolling_moment() {
    for model in [
        RollingConfig::fixed(0.05, 0.0),
        RollingConfig::contact_length(ContactLengthRule::Chord, 0.0),
        RollingConfig::fixed(0.05, 0.0).with_displacement(RollingDisplacement::RollingVelocity),
    ] {
        let off = model.clone().with_substrate(false);
        let g0 = ContactGeometry::from_separation([1.0 - P / K_N, 0.0], 0.5, 0.5).unwrap();
        let cap0 = spin_law(&model, &g0).1 * P;
        // Sticking (a quarter of the free pair's cap) and at the cap (three times it).
        for (tau, at_cap) in [(0.25 * cap0, false), (3.0 * cap0, true)] {
            let scene = grain_on_substrate_with_neighbour(&off, tau);
            let mut engines: Vec<Box<dyn Engine>> =
                ENGINES.iter().map(|&k| scene.build(k)).collect();
            let mut with_substrate =
                grain_on_substrate_with_neighbour(&model, tau).build(EngineKind::Native);
            let (mut free_peak, mut substrate_peak, mut capped) = (0.0_f64, 0.0_f64, 0);
            for step in 0..1500 {
                for e in engines.iter_mut() {
                    e.step();
                }
                with_substrate.step();
                let what = format!("{off:?} τ = {tau:.3e} step {step}");
                // The engines agree bit for bit.
                assert_eq!(
                    engines[0].grains().state_hash(),
                    engines[1].grains().state_hash(),
                    "{what}"
                );
                assert_eq!(engines[0].contacts(), engines[1].contacts(), "{what}");
                for e in &engines {
                    let kind = e.kind();
                    let on_f = seen(e.as_ref(), &scene.laws, 0, 2)
                        .unwrap_or_else(|| panic!("{kind} {what}: A stays on F"));
                    let ab = seen(e.as_ref(), &scene.laws, 0, 1)
                        .unwrap_or_else(|| panic!("{kind} {what}: A and B stay in contact"));
                    // A rolls on F, but that contact has no rolling spring and no rolling moment.
                    assert_eq!(on_f.history, 0.0, "{kind} {what}");
                    let scale = e.grains().torque[common::slot(e.as_ref(), 2)].abs() + 1e-6;
                    assert!(
                        on_f.moment.abs() < 1e-12 * scale,
                        "{kind} {what}: {:e}",
                        on_f.moment
                    );
                    // The free pair keeps the full law.
                    let (k_r, mu_r) = spin_law(&model, &ab.geometry);
                    let s = match model.displacement() {
                        RollingDisplacement::Spin => 1.0,
                        RollingDisplacement::RollingVelocity => scale_of(&ab.geometry),
                    };
                    let cap = s * mu_r * K_N * ab.geometry.overlap;
                    if e.stats().rolling_at_cap == 1 {
                        assert!(close(ab.moment.abs(), cap, 1e-9), "{kind} {what}");
                        capped += 1;
                    } else {
                        assert_eq!(e.stats().rolling_at_cap, 0, "{kind} {what}");
                        // Before any rescaling the spring is the relative rotation integrated by the engine.
                        let spring = if capped == 0 { ab.rotation } else { ab.history };
                        assert!(
                            close(ab.moment, -k_r * s * s * spring, 1e-9),
                            "{kind} {what}: {:e} vs {:e}",
                            ab.moment,
                            -k_r * s * s * spring
                        );
                    }
                    free_peak = free_peak.max(ab.moment.abs() / cap);
                }
                // With substrate rolling on, the same scene loads the A–F spring.
                if let Some(c) = seen(with_substrate.as_ref(), &scene.laws, 0, 2) {
                    substrate_peak = substrate_peak.max(c.history.abs());
                }
            }
            let what = format!("{off:?} τ = {tau:.3e}");
            assert!(substrate_peak > 1e-5, "{what}: {substrate_peak:e}");
            if at_cap {
                assert!(capped > 1000, "{what}: {capped} evaluations at the cap");
            } else {
                assert_eq!(capped, 0, "{what}");
                assert!(
                    free_peak > 0.2,
                    "{what}: the free pair's spring was loaded ({free_peak})"
                );
            }
        }
    }
}

fn scale_of(g: &ContactGeometry<f64>) -> f64 {
    scale(g.r_i, g.r_j)
}
