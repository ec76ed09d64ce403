//! Oblique impact of two free disks against an independent fine-step reference (MODEL §3.1, §3.2; issue #6).
//!
//! Two equal free disks (d = 1, m = 1, I = m d²/8, so m_eff = 1/2), no gravity, approach at relative speed
//! |v| = 1 at an angle θ to the line of centres, without spin: at first touch the relative velocity is
//! v_j − v_i = (−cos θ, sin θ) in the frame n = (1, 0), t = (0, 1) of the line of centres at that instant.
//! The angles cover a sticking contact (10°: tan θ < μ, the tangential trial starts inside the cone), mixed
//! stick–slip (30°, 50°) and gross sliding (70°, 85°). Laws: k_n = 1000, e_n = 0.5, μ = 0.5, k_t = k_n/2,
//! γ_t = γ_n, no rolling resistance, `onset_correction` on (the default) and off.
//!
//! The engines run at dt = 1e-4 (~700 steps per contact) with the first touch at a chosen phase of a step:
//! the grains are placed so that they touch at t = (N + φ) dt, i.e. a fraction φ of a step after a step
//! boundary (free flight is exact, so the phase is what we set).
//!
//! The reference integrates the same laws in plain code written here (it does not call the hooks kernel),
//! starting exactly at the touch: classical RK4 on positions, velocities, spins and the tangential spring ξ,
//! with ξ̇ = v_t and the tangential force clamped to the Coulomb cap at every stage; after each step ξ is
//! projected back onto the cap when the trial −k_t ξ − γ_t v_t exceeds it (return mapping,
//! ξ = −(±μ f_n + γ_t v_t)/k_t). The dashpots see the exact velocities of each stage. The projection and the
//! kinks (stick–slip, the end of the clipped normal force) make it first order in its step h = dt/1000;
//! `the_reference_is_converged_and_restitutes_e_n_head_on` checks it by halving h (measured: v and ω move by
//! at most 2e-7, the duration by 3e-6 steps) and against the analytic head-on restitution and duration.
//!
//! Compared after the impact: the relative translational velocity of the centres in the touch frame (normal
//! v_n, tangential v_t, in units of the incoming relative speed |v| = 1) and both spins ω (in units of |v|/d),
//! each to 2e-3 absolute (0.2 % of the incoming speed); and the contact duration, first touch to the zero of
//! the unclipped normal force k_n δ − γ_n v_n (where the clipped force ends), to within 2 dt.
//!
//! Before the fix of issue #6 (the first step of a sliding contact stored ξ with the onset-weighted dashpot)
//! the corrected scheme missed by up to 8.2e-2 in ω, 4.1e-2 in v_t and 2.7 steps (70°, φ = 0.05); now it
//! stays within 1.3e-4, and the plain scheme (`onset_correction` off) within 5.1e-4.

mod common;

use common::{free, Scene, ENGINES};
use granpile::engine::{Engine, EngineKind};
use granpile::hooks::normal::{clipped_contact_duration, NormalConfig};
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::tangential::TangentialConfig;
use granpile::hooks::{ContactLaws, LawConfig};

const DT: f64 = 1e-4;
const K_N: f64 = 1000.0;
const K_T: f64 = 0.5 * K_N;
const MU: f64 = 0.5;
const E_N: f64 = 0.5;
const R: f64 = 0.5;
const MASS: f64 = 1.0;
const INERTIA: f64 = MASS * (2.0 * R) * (2.0 * R) / 8.0;
const M_EFF: f64 = 0.5 * MASS;
/// Angles to the line of centres, in degrees.
const ANGLES: [f64; 5] = [10.0, 30.0, 50.0, 70.0, 85.0];
/// Phases of first touch within a step.
const PHASES: [f64; 4] = [0.05, 0.35, 0.65, 0.95];
/// Whole steps of free flight before the touch.
const APPROACH_STEPS: f64 = 50.0;
/// Tolerance on v_n, v_t (units of |v|) and ω (units of |v|/d).
const TOL: f64 = 2e-3;
/// Tolerance on the duration, in steps.
const TOL_STEPS: f64 = 2.0;
/// Reference step: h = dt / REF_DIV.
const REF_DIV: f64 = 1000.0;

fn laws(onset_correction: bool) -> LawConfig {
    LawConfig {
        normal: NormalConfig {
            k_n: K_N,
            e_n: Some(E_N),
            zeta: None,
        },
        tangential: TangentialConfig::CundallStrack {
            mu: MU,
            k_t: Some(K_T),
            gamma_t_ratio: 1.0,
        },
        rolling: RollingConfig::None,
        onset_correction,
    }
}

/// γ_n = 2 ζ sqrt(m_eff k_n) with the ζ the law set resolves from e_n (a parameter of the law, not its kernel).
fn gamma_n() -> f64 {
    let zeta = ContactLaws::compile(&laws(true)).unwrap().summary().zeta;
    2.0 * zeta * (M_EFF * K_N).sqrt()
}

/// The result of one impact.
#[derive(Clone, Copy, Debug)]
struct Outcome {
    /// Relative normal velocity of the centres after the impact, along the touch normal.
    v_n: f64,
    /// Relative tangential velocity of the centres after the impact, along the touch tangent.
    v_t: f64,
    /// Spins after the impact.
    w: [f64; 2],
    /// First touch to the end of the normal force.
    duration: f64,
}

impl Outcome {
    /// Largest of the velocity and spin errors, and the duration error in steps.
    fn errors(&self, reference: &Outcome) -> Errors {
        Errors {
            v_n: (self.v_n - reference.v_n).abs(),
            v_t: (self.v_t - reference.v_t).abs(),
            w: (self.w[0] - reference.w[0])
                .abs()
                .max((self.w[1] - reference.w[1]).abs()),
            steps: (self.duration - reference.duration) / DT,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Errors {
    v_n: f64,
    v_t: f64,
    w: f64,
    /// Signed duration error in steps.
    steps: f64,
}

impl Errors {
    fn within(&self, tol: f64, tol_steps: f64) -> bool {
        self.v_n < tol && self.v_t < tol && self.w < tol && self.steps.abs() <= tol_steps
    }
}

/// Relative velocity v_j − v_i at first touch: |v| = 1 at θ to the line of centres n = (1, 0).
fn approach(theta_deg: f64) -> [f64; 2] {
    let th = theta_deg.to_radians();
    [-th.cos(), th.sin()]
}

// ---------------------------------------------------------------------------------------------------------
// Reference: RK4 of the same laws, started exactly at the touch.

/// Pair state: centres, velocities, spins, tangential spring ξ.
#[derive(Clone, Copy, Debug)]
struct Pair {
    x: [[f64; 2]; 2],
    v: [[f64; 2]; 2],
    w: [f64; 2],
    xi: f64,
}

impl Pair {
    fn axpy(&self, h: f64, d: &Pair) -> Pair {
        let mut p = *self;
        for k in 0..2 {
            for c in 0..2 {
                p.x[k][c] += h * d.x[k][c];
                p.v[k][c] += h * d.v[k][c];
            }
            p.w[k] += h * d.w[k];
        }
        p.xi += h * d.xi;
        p
    }
}

/// The contact of a pair state under the law of MODEL §3.1–3.2, written out.
struct Contact {
    n: [f64; 2],
    t: [f64; 2],
    /// Lever arm a = R − δ/2 (both disks).
    a: f64,
    /// Contact-point slip v_t = (v_j − v_i)·t − (ω_i a + ω_j a).
    slip: f64,
    /// Unclipped normal force k_n δ − γ_n v_n.
    unclipped: f64,
    f_n: f64,
    /// −k_t ξ − γ_t v_t.
    trial: f64,
    /// Trial clamped to ±μ f_n.
    f_t: f64,
}

fn contact(p: &Pair, gamma: f64) -> Contact {
    let d = [p.x[1][0] - p.x[0][0], p.x[1][1] - p.x[0][1]];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let n = [d[0] / dist, d[1] / dist];
    let t = [-n[1], n[0]];
    let overlap = 2.0 * R - dist;
    let a = R - 0.5 * overlap;
    let dv = [p.v[1][0] - p.v[0][0], p.v[1][1] - p.v[0][1]];
    let v_n = dv[0] * n[0] + dv[1] * n[1];
    let slip = dv[0] * t[0] + dv[1] * t[1] - (p.w[0] + p.w[1]) * a;
    let unclipped = K_N * overlap - gamma * v_n;
    let f_n = unclipped.max(0.0);
    let trial = -K_T * p.xi - gamma * slip;
    let cap = MU * f_n;
    Contact {
        n,
        t,
        a,
        slip,
        unclipped,
        f_n,
        trial,
        f_t: trial.clamp(-cap, cap),
    }
}

fn rhs(p: &Pair, gamma: f64) -> Pair {
    let c = contact(p, gamma);
    // Force on j; −a f_t is the torque on each disk (the contact point is at +a n from i, −a n from j).
    let f = [
        c.f_n * c.n[0] + c.f_t * c.t[0],
        c.f_n * c.n[1] + c.f_t * c.t[1],
    ];
    Pair {
        x: p.v,
        v: [[-f[0] / MASS, -f[1] / MASS], [f[0] / MASS, f[1] / MASS]],
        w: [-c.a * c.f_t / INERTIA, -c.a * c.f_t / INERTIA],
        xi: c.slip,
    }
}

/// The reference impact at step h, from the touch (t = 0) to the zero of the unclipped normal force (after
/// which every force is zero: f_n = 0 and the cap μ f_n = 0).
fn reference(theta_deg: f64, h: f64) -> Outcome {
    let gamma = gamma_n();
    let dv = approach(theta_deg);
    let mut p = Pair {
        x: [[0.0, 0.0], [2.0 * R, 0.0]],
        v: [[-0.5 * dv[0], -0.5 * dv[1]], [0.5 * dv[0], 0.5 * dv[1]]],
        w: [0.0, 0.0],
        xi: 0.0,
    };
    let mut time = 0.0;
    let mut prev = contact(&p, gamma).unclipped;
    loop {
        let k1 = rhs(&p, gamma);
        let k2 = rhs(&p.axpy(0.5 * h, &k1), gamma);
        let k3 = rhs(&p.axpy(0.5 * h, &k2), gamma);
        let k4 = rhs(&p.axpy(h, &k3), gamma);
        p = p
            .axpy(h / 6.0, &k1)
            .axpy(h / 3.0, &k2)
            .axpy(h / 3.0, &k3)
            .axpy(h / 6.0, &k4);
        let c = contact(&p, gamma);
        // Return mapping: a spring beyond the cone is brought back onto it.
        let cap = MU * c.f_n;
        if c.trial.abs() > cap {
            p.xi = -(cap.copysign(c.trial) + gamma * c.slip) / K_T;
        }
        if c.unclipped <= 0.0 {
            let end = time + prev / (prev - c.unclipped) * h;
            return Outcome {
                v_n: p.v[1][0] - p.v[0][0],
                v_t: p.v[1][1] - p.v[0][1],
                w: p.w,
                duration: end,
            };
        }
        prev = c.unclipped;
        time += h;
        assert!(time < 1.0, "reference impact at {theta_deg}° did not end");
    }
}

// ---------------------------------------------------------------------------------------------------------
// Engines.

/// One impact in an engine, first touch at (APPROACH_STEPS + phase) dt.
fn engine_impact(kind: EngineKind, theta_deg: f64, phase: f64, onset: bool) -> Outcome {
    let dv = approach(theta_deg);
    let touch = (APPROACH_STEPS + phase) * DT;
    // At the touch the centres are at (0, 0) and (1, 0); back up along the straight free-flight paths.
    let mut scene = Scene::new(
        vec![
            free(0.5 * dv[0] * touch, 0.5 * dv[1] * touch, 2.0 * R),
            free(2.0 * R - 0.5 * dv[0] * touch, -0.5 * dv[1] * touch, 2.0 * R),
        ],
        laws(onset),
    );
    scene.grains[0].velocity = [-0.5 * dv[0], -0.5 * dv[1]];
    scene.grains[1].velocity = [0.5 * dv[0], 0.5 * dv[1]];
    scene.dt = Some(DT);
    let gamma = gamma_n();
    let mut e = scene.build(kind);
    // (time, overlap, unclipped normal force).
    let observe = |e: &dyn Engine| {
        let (p0, p1) = (common::pos(e, 0), common::pos(e, 1));
        let (v0, v1) = (common::vel(e, 0), common::vel(e, 1));
        let d = [p1[0] - p0[0], p1[1] - p0[1]];
        let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let v_n = ((v1[0] - v0[0]) * d[0] + (v1[1] - v0[1]) * d[1]) / dist;
        let overlap = 2.0 * R - dist;
        (e.time(), overlap, K_N * overlap - gamma * v_n)
    };
    let (mut prev, mut touched, mut end) = (observe(e.as_ref()), false, None);
    while e.time() < touch + 1.0 {
        e.step();
        let cur = observe(e.as_ref());
        touched |= cur.1 > 0.0;
        if touched && end.is_none() && prev.2 > 0.0 && cur.2 <= 0.0 {
            end = Some(prev.0 + prev.2 / (prev.2 - cur.2) * (cur.0 - prev.0));
        }
        if let (Some(end), true) = (end, cur.1 < 0.0) {
            let (v0, v1) = (common::vel(e.as_ref(), 0), common::vel(e.as_ref(), 1));
            return Outcome {
                v_n: v1[0] - v0[0],
                v_t: v1[1] - v0[1],
                w: [common::omega(e.as_ref(), 0), common::omega(e.as_ref(), 1)],
                duration: end - touch,
            };
        }
        prev = cur;
    }
    panic!("{kind}: the impact at {theta_deg}° did not end");
}

/// Runs the table angle × phase × engine, prints it, and returns the failing rows.
fn table(onset: bool, tol: f64, tol_steps: f64) -> Vec<String> {
    let mut failures = Vec::new();
    eprintln!(
        "onset_correction = {onset}: |error| against the reference (v in |v|, ω in |v|/d, duration in steps)"
    );
    eprintln!(
        "{:>5} {:>5} {:>7} | {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9} {:>7}",
        "θ", "φ", "engine", "ref v_n", "ref v_t", "ref ω", "err v_n", "err v_t", "err ω", "steps"
    );
    for theta in ANGLES {
        let r = reference(theta, DT / REF_DIV);
        for phase in PHASES {
            for kind in ENGINES {
                let out = engine_impact(kind, theta, phase, onset);
                let err = out.errors(&r);
                let row = format!(
                    "{theta:>5} {phase:>5} {kind:>7} | {:>9.5} {:>9.5} {:>9.5} | {:>9.2e} {:>9.2e} {:>9.2e} {:>+7.2}",
                    r.v_n, r.v_t, r.w[1], err.v_n, err.v_t, err.w, err.steps
                );
                eprintln!("{row}");
                if !err.within(tol, tol_steps) {
                    failures.push(format!("{row}   (engine: {out:?})"));
                }
            }
        }
    }
    failures
}

#[test]
fn the_reference_is_converged_and_restitutes_e_n_head_on() {
    // Head on, the clipped spring-dashpot restitutes e_n and lasts the Schwager–Pöschel duration.
    let zeta = ContactLaws::compile(&laws(true)).unwrap().summary().zeta;
    let head_on = reference(0.0, DT / REF_DIV);
    let t_c = clipped_contact_duration(zeta, K_N, M_EFF);
    eprintln!(
        "reference head on: v_n = {:.8} (e_n = {E_N}), duration {:.8} (clipped law {t_c:.8}), v_t = {:.1e}, ω = {:.1e}",
        head_on.v_n, head_on.duration, head_on.v_t, head_on.w[0]
    );
    assert!((head_on.v_n - E_N).abs() < 1e-6, "{head_on:?}");
    assert!((head_on.duration - t_c).abs() < 1e-8, "{head_on:?}");
    assert!(head_on.v_t.abs() < 1e-12 && head_on.w[0].abs() < 1e-12);
    // Halving h moves nothing by more than a hundredth of the tolerance.
    for theta in ANGLES {
        let (a, b) = (
            reference(theta, DT / REF_DIV),
            reference(theta, DT / (2.0 * REF_DIV)),
        );
        let d = a.errors(&b);
        eprintln!(
            "reference {theta}°: {a:?}; h → h/2 moves v_n {:.1e}, v_t {:.1e}, ω {:.1e}, duration {:.1e} steps",
            d.v_n, d.v_t, d.w, d.steps
        );
        assert!(
            d.within(TOL / 100.0, 1e-3),
            "reference at {theta}° not converged: {d:?}"
        );
        // Equal disks: equal spins.
        assert!((a.w[0] - a.w[1]).abs() < 1e-12);
    }
}

#[test]
fn oblique_impacts_match_the_reference_in_both_engines() {
    let failures = table(true, TOL, TOL_STEPS);
    assert!(
        failures.is_empty(),
        "{} of {} impacts off the reference by more than {TOL:.0e} or {TOL_STEPS} steps:\n{}",
        failures.len(),
        ANGLES.len() * PHASES.len() * ENGINES.len(),
        failures.join("\n")
    );
}

#[test]
fn without_the_onset_correction_oblique_impacts_match_the_reference_too() {
    // The plain scheme is first order in the normal restitution (tests/normal_impact.rs) but well within the
    // tolerance at ~700 steps per contact: a check of the reference as much as of the engines.
    let failures = table(false, TOL, TOL_STEPS);
    assert!(
        failures.is_empty(),
        "{} impacts off the reference:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
