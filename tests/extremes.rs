//! Stable or refused at every extreme (issue #9 items 4–5), each in both engines: stiffness k_n from 1e2 to
//! 1e6 with the derived dt, μ = 0 and 10, rolling l_c up to 0.5 d, polydispersity 0 and 50 %, impacts up to
//! 50 √(gd) (the overlap guard, MODEL §5.5), coordinates up to 1e4 d, a grain resting
//! 10⁶ steps on the 0.1 d substrate, one grain alone, 10⁵ grains; the stability bounds of MODEL §4.6 are the
//! real ones (stable just below, unstable just above); a NaN or an infinity stops a run at once, naming the step,
//! the grain and the quantity, with the last good state saved.
//!
//! Every test asserts physics (restitution, overlap against m g/k_n or v √(m_eff/k_n), energy not growing,
//! momentum), not only that nothing panicked.

mod common;

use common::*;
use granpile::app::run::{self as app_run, RunOptions, LAST_GOOD_FILE};
use granpile::engine::{self, ContactRecord, EngineKind, Precision, Setup};
use granpile::error::Error;
use granpile::hooks::normal::clipped_restitution;
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::tangential::TangentialConfig;
use granpile::hooks::{ContactLaws, LawConfig};
use granpile::io::checkpoint::Checkpoint;
use granpile::scenario::Scenario;
use granpile::state::Grains;

/// Radius of the fixed disk used as a flat (its surface turns by 1e-5 rad over 1 d).
const FLAT: f64 = 1e5;

fn laws_with(f: impl FnOnce(&mut LawConfig)) -> LawConfig {
    let mut l = LawConfig::default();
    f(&mut l);
    l
}

fn friction(mu: f64) -> TangentialConfig {
    TangentialConfig::CundallStrack {
        mu,
        k_t: None,
        gamma_t_ratio: 1.0,
    }
}

/// Two equal grains (d = 1, m = 1) meeting head-on at relative speed `v` from a gap of 1e-3 d; returns the
/// restitution and the deepest overlap of the contact.
fn head_on(
    kind: EngineKind,
    precision: Precision,
    laws: &LawConfig,
    v: f64,
    at: [f64; 2],
) -> (f64, f64) {
    let mut a = free(at[0] - 0.5005, at[1], 1.0);
    let mut b = free(at[0] + 0.5005, at[1], 1.0);
    a.velocity = [0.5 * v, 0.0];
    b.velocity = [-0.5 * v, 0.0];
    let scene = Scene::new(vec![a, b], laws.clone());
    let mut e = engine::build(kind, precision, scene.setup());
    let (mut touched, mut deepest) = (false, 0.0_f64);
    for _ in 0..1_000_000 {
        e.step();
        let s = e.stats();
        deepest = deepest.max(s.max_overlap);
        if s.contacts > 0 {
            touched = true;
        } else if touched {
            break;
        }
    }
    assert!(
        touched && e.stats().contacts == 0,
        "the contact did not end"
    );
    let rel = vel(e.as_ref(), 1)[0] - vel(e.as_ref(), 0)[0];
    assert!(!e.clock().nonfinite);
    (rel / v, deepest)
}

fn zeta_of(laws: &LawConfig) -> f64 {
    ContactLaws::<f64>::compile(laws).unwrap().summary().zeta
}

#[test]
fn stiffness_from_1e2_to_1e6_with_the_derived_dt() {
    for kind in ENGINES {
        for k_n in [1e2, 1e3, 1e4, 1e5, 1e6] {
            let laws = laws_with(|l| l.normal.k_n = k_n);
            let e_target = clipped_restitution(zeta_of(&laws));
            let (e, deepest) = head_on(kind, Precision::F64, &laws, 1.0, [0.0, 0.0]);
            // The restitution does not depend on k_n (the dt follows it, MODEL §4.6).
            assert!(
                (e - e_target).abs() < 2e-3,
                "{kind} k_n {k_n}: e = {e}, want {e_target}"
            );
            // The undamped peak v √(m_eff/k_n) bounds the damped one, which is not far below it.
            let undamped = (0.5 / k_n).sqrt();
            assert!(
                deepest < undamped && deepest > 0.6 * undamped,
                "{kind} k_n {k_n}: {deepest}"
            );

            // At rest on a flat, the overlap is the static m g / k_n.
            // A flat of radius 1e3 (not 1e5): the overlap of 1e-6 d at k_n = 1e6 stays far above the rounding
            // of the centre distance.
            let mut s = Scene::new(
                vec![free(0.0, 0.5, 1.0), fixed(0.0, -1e3, 2e3)],
                laws.clone(),
            );
            s.gravity = [0.0, -1.0];
            let mut e = s.build(kind);
            let dt = e.dt();
            let steps = (60.0 * std::f64::consts::PI / (k_n.sqrt() * dt)).ceil() as u64;
            let mut lowest = f64::INFINITY;
            for _ in 0..steps {
                e.step();
                lowest = lowest.min(pos(e.as_ref(), 0)[1]);
            }
            let overlap = 0.5 - pos(e.as_ref(), 0)[1];
            assert!(
                (overlap / (1.0 / k_n) - 1.0).abs() < 1e-6,
                "{kind} k_n {k_n}: overlap {overlap}"
            );
            // Released at first touch, the grain overshoots to at most twice the static overlap.
            assert!(0.5 - lowest <= 2.0 / k_n, "{kind} k_n {k_n}: {lowest}");
        }
    }
}

/// A grain striking a flat at 45° at speed 1, no gravity: (v before, v after, ω after) of the grain.
fn oblique(kind: EngineKind, laws: LawConfig) -> ([f64; 2], [f64; 2], f64) {
    let mut g = free(-0.01, 0.5 + 0.01, 1.0);
    let v0 = [
        std::f64::consts::FRAC_1_SQRT_2,
        -std::f64::consts::FRAC_1_SQRT_2,
    ];
    g.velocity = v0;
    let s = Scene::new(vec![g, fixed(0.0, -FLAT, 2.0 * FLAT)], laws);
    let mut e = s.build(kind);
    let mut touched = false;
    for _ in 0..100_000 {
        e.step();
        if e.stats().contacts > 0 {
            touched = true;
        } else if touched {
            break;
        }
    }
    assert!(touched && e.stats().contacts == 0 && !e.clock().nonfinite);
    (v0, vel(e.as_ref(), 0), omega(e.as_ref(), 0))
}

#[test]
fn friction_coefficients_zero_and_ten() {
    for kind in ENGINES {
        // μ = 0: no tangential force, so no spin and the tangential velocity is kept (up to the flat's
        // curvature, 1e-5 over the contact), the normal one rebounds with e.
        let laws = laws_with(|l| l.tangential = friction(0.0));
        let e_target = clipped_restitution(zeta_of(&laws));
        let (v0, v1, w) = oblique(kind, laws);
        assert_eq!(w, 0.0, "{kind}");
        assert!((v1[0] - v0[0]).abs() < 1e-4, "{kind}: {v1:?}");
        assert!((-v1[1] / v0[1] - e_target).abs() < 2e-3, "{kind}: {v1:?}");

        // μ = 10: the contact sticks. Energy does not grow, the tangential impulse stays within the Coulomb
        // cone, and the grain leaves spinning with its contact point's slip no faster than it came.
        let (v0, v1, w) = oblique(kind, laws_with(|l| l.tangential = friction(10.0)));
        let ke = |v: [f64; 2], w: f64| 0.5 * (v[0] * v[0] + v[1] * v[1]) + 0.5 * 0.125 * w * w;
        assert!(ke(v1, w) < ke(v0, 0.0), "{kind}: {v1:?} {w}");
        assert!(
            (v1[0] - v0[0]).abs() <= 10.0 * (v1[1] - v0[1]).abs(),
            "{kind}"
        );
        assert!(
            w < 0.0,
            "{kind}: a grain moving +x on a floor spins clockwise, got {w}"
        );
        assert!(
            (v1[0] + 0.5 * w).abs() <= v0[0],
            "{kind}: slip {}",
            v1[0] + 0.5 * w
        );
    }
}

#[test]
fn rolling_contact_length_up_to_half_a_diameter() {
    // MODEL §7.3: two grains pressed by P, torques ±τ; I θ̈ = τ − 2 k_r θ, so each turns to at most
    // 2 × τ/(2 k_r) (the undamped overshoot) and oscillates about τ/(2 k_r), below the rolling cap.
    for kind in ENGINES {
        for l_c in [0.05, 0.25, 0.5] {
            let laws = laws_with(|l| {
                l.tangential = friction(0.5);
                l.rolling = RollingConfig::fixed(l_c, 0.0);
            });
            let (p, k_r) = (10.0, 1000.0 * l_c * l_c);
            let tau = 0.4 * 0.5 * l_c * p; // 40 % of the cap μ l_c f_el
            let delta = p / 1000.0;
            let mut s = Scene::new(
                vec![
                    free(-0.5 + 0.5 * delta, 0.0, 1.0),
                    free(0.5 - 0.5 * delta, 0.0, 1.0),
                ],
                laws,
            );
            s.loads = vec![(0, [p, 0.0], tau), (1, [-p, 0.0], -tau)];
            let mut e = s.build(kind);
            let period = 2.0 * std::f64::consts::PI / (2.0 * k_r / 0.125).sqrt();
            let steps = (3.0 * period / e.dt()).ceil() as u64;
            let (mut hi, mut sum) = (0.0_f64, 0.0);
            for _ in 0..steps {
                e.step();
                hi = hi.max(angle(e.as_ref(), 0).abs());
                sum += angle(e.as_ref(), 0);
                assert_eq!(e.stats().rolling_at_cap, 0, "{kind} l_c {l_c}");
            }
            let stat = tau / (2.0 * k_r);
            assert!(
                hi <= 2.0 * stat * (1.0 + 2e-3) && hi > 1.9 * stat,
                "{kind} l_c {l_c}: {hi} vs {stat}"
            );
            let mean = sum / steps as f64;
            assert!(
                (mean / stat - 1.0).abs() < 0.05,
                "{kind} l_c {l_c}: mean {mean} vs {stat}"
            );
            assert!(!e.clock().nonfinite);
        }
    }
}

/// A run scenario in JSON, run in memory.
fn run_json(text: &str) -> granpile::error::Result<app_run::RunReport> {
    let s = Scenario::from_json_str(text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    app_run::run(&s, &RunOptions::default())
}

#[test]
fn polydispersity_zero_and_fifty_percent() {
    for engine in ["native", "rapier"] {
        for (lo, hi) in [(1.0, 1.0), (0.5, 1.5)] {
            let text = format!(
                r#"{{"name": "poly", "engine": "{engine}", "duration": 12, "seed": 3,
                "grains": {{"lattice": {{"columns": 8, "rows": 4, "spacing": {sp}, "origin": [-5.25, 1.0],
                            "d": [{lo}, {hi}], "velocity": 0.1}}}},
                "substrate": {{"length": 60}}, "remove_below": -2}}"#,
                sp = hi * 1.01
            );
            let s = Scenario::from_json_str(&text).unwrap();
            let start = s.build_grains().unwrap();
            let r = run_json(&text).unwrap();
            let g = &r.final_state.grains;
            let d_m = hi;
            // Potential + kinetic energy of the start, with the masses of MODEL §2.1.
            let e0: f64 = (0..start.n_free)
                .map(|i| {
                    let m = start.mass(i);
                    m * start.y[i] + 0.5 * m * (start.vx[i].powi(2) + start.vy[i].powi(2))
                })
                .sum();
            let e1: f64 = g
                .iter()
                .filter(|g| !g.fixed)
                .map(|g| {
                    let m = (2.0 * g.radius / d_m).powi(2);
                    m * g.y
                        + 0.5 * m * (g.vx * g.vx + g.vy * g.vy)
                        + 0.5 * m * (2.0 * g.radius).powi(2) / 8.0 * g.omega * g.omega
                })
                .sum();
            assert_eq!(r.summary.removed, 0, "{engine} {lo}-{hi}");
            // The elastic energy is ≥ 0 and contacts dissipate: the mechanical energy cannot grow.
            assert!(e1 < e0, "{engine} {lo}-{hi}: {e1} ≥ {e0}");
            // Settled (the impacts of the fall are over): no contact is deeper than the weight of every grain
            // on that one contact would press it, Σ m g / k_n.
            let weight: f64 = (0..start.n_free).map(|i| start.mass(i)).sum();
            assert!(
                r.summary.max_overlap < weight / 1000.0,
                "{engine} {lo}-{hi}: {}",
                r.summary.max_overlap
            );
            println!(
                "{engine} d in [{lo}, {hi}]: E {e0} -> {e1}, max overlap {}",
                r.summary.max_overlap
            );
        }
    }
}

#[test]
fn impacts_up_to_50_sqrt_gd_stop_cleanly_or_stay_stable() {
    // A grain dropped onto the 0.1 d substrate at speed v (no gravity): up to 20 √(gd) (the study's rain at
    // L = 200) it rebounds, slower, within the guard; at 50 √(gd) it sinks 6.4 substrate radii and the guard
    // stops the run (MODEL §5.5). Two grains meeting at 50 √(gd) are stopped too, and run with a k_n 100 times
    // stiffer, which keeps the overlap to a tenth.
    let on_substrate = |engine: &str, v: f64| {
        format!(
            r#"{{"name": "impact", "engine": "{engine}", "gravity": [0, 0], "duration": {t},
            "grains": {{"list": [{{"x": 0.013, "y": 0.56, "d": 1, "vy": {vy}}}]}},
            "substrate": {{"length": 4}}}}"#,
            t = 0.2 + 1.0 / v,
            vy = -v
        )
    };
    for engine in ["native", "rapier"] {
        for v in [1.0, 5.0, 20.0] {
            let r = run_json(&on_substrate(engine, v)).unwrap();
            let g = &r.final_state.grains[0];
            assert!(g.vy > 0.0 && g.vy < v, "{engine} {v}: {}", g.vy);
            let speed2 = g.vx * g.vx + g.vy * g.vy + 0.125 * g.omega * g.omega;
            assert!(speed2 < v * v, "{engine} {v}: energy grew");
            assert_eq!(r.summary.contacts, 0, "{engine} {v}: it left the substrate");
        }
        match run_json(&on_substrate(engine, 50.0)) {
            Err(Error::Input { field, message }) => {
                assert_eq!(field, "overlap_guard.fixed", "{message}");
                assert!(message.contains("still closing"), "{message}");
            }
            other => panic!(
                "{engine}: a 50 √(gd) landing was not stopped: {:?}",
                other.map(|r| r.summary)
            ),
        }
        let pair = |k_n: f64| {
            format!(
                r#"{{"name": "pair", "engine": "{engine}", "gravity": [0, 0], "duration": 0.1,
                "laws": {{"normal": {{"k_n": {k_n}}}}},
                "grains": {{"list": [{{"x": -0.52, "y": 0, "d": 1, "vx": 25}}, {{"x": 0.52, "y": 0, "d": 1, "vx": -25}}]}}}}"#
            )
        };
        match run_json(&pair(1000.0)) {
            Err(Error::Input { field, .. }) => assert_eq!(field, "overlap_guard.free"),
            other => panic!("{engine}: not stopped: {:?}", other.map(|r| r.summary)),
        }
        let r = run_json(&pair(1e5)).unwrap();
        let g = &r.final_state.grains;
        let e = (g[1].vx - g[0].vx) / 50.0;
        assert!((e - 0.5).abs() < 5e-3, "{engine}: e = {e}");
        // Undamped peak v √(m_eff/k_n) = 50 √(0.5/1e5) = 0.112 d bounds the deepest overlap.
        assert!(r.summary.max_overlap < 0.112, "{engine}");
    }
}

#[test]
fn coordinates_up_to_1e4_d() {
    let laws = LawConfig::default();
    for kind in ENGINES {
        let (e0, d0) = head_on(kind, Precision::F64, &laws, 1.0, [0.0, 0.0]);
        for at in [[1e3, -1e3], [1e4, 1e4]] {
            let (e, d) = head_on(kind, Precision::F64, &laws, 1.0, at);
            // f64 state: an ulp of 1e4 is 1.8e-12 d, nothing the contact sees.
            assert!(
                (e - e0).abs() < 1e-9 && (d - d0).abs() < 1e-9,
                "{kind} {at:?}: {e} {e0}"
            );
        }
    }
}

#[test]
fn a_grain_resting_a_million_steps_on_the_substrate_never_sinks() {
    // A grain (d = 1) between two substrate disks (d_s = 0.1, centres ±0.05): each contact is at α from the
    // vertical, sin α = 0.05/0.55, and carries f_n = m g/(2 cos α) without friction; with friction the tangential
    // force |f_t| ≤ μ f_n shifts f_n within m g / (2 (cos α ± μ sin α)). Dropped from 1e-3 d above first touch,
    // its height after settling stays within that band, and at no step goes below it by more than the landing's
    // overshoot (measured: 4.5e-4 d below, the bound 1.0e-3; at rest 2.6e-5 d above the band's floor).
    let k_n = 1000.0;
    let sin_a: f64 = 0.05 / 0.55;
    let cos_a = (1.0 - sin_a * sin_a).sqrt();
    let height = |f_n: f64| ((0.55 - f_n / k_n).powi(2) - 0.05f64.powi(2)).sqrt();
    let lowest = height(1.0 / (2.0 * (cos_a - 0.5 * sin_a)));
    let highest = height(1.0 / (2.0 * (cos_a + 0.5 * sin_a)));
    // The drop's dynamic overshoot below the band: the landing speed √(2 g 1e-3) against the vertical
    // stiffness 2 k_n cos² α of the two contacts.
    let overshoot = (2.0 * 1e-3_f64).sqrt() / (2.0 * k_n * cos_a * cos_a).sqrt();
    for kind in ENGINES {
        let mut grains = vec![free(0.0, height(0.0) + 1e-3, 1.0)];
        grains.extend((0..20).map(|k| fixed(-0.95 + 0.1 * k as f64, 0.0, 0.1)));
        let mut s = Scene::new(grains, LawConfig::default());
        s.gravity = [0.0, -1.0];
        let mut e = s.build(kind);
        let mut min_y = f64::INFINITY;
        for _ in 0..1_000_000 {
            e.step();
            min_y = min_y.min(e.grains().y[slot(e.as_ref(), 0)]);
        }
        let y = pos(e.as_ref(), 0)[1];
        assert!(
            y >= lowest && y <= highest,
            "{kind}: {y} not in [{lowest}, {highest}]"
        );
        assert!(min_y >= lowest - overshoot, "{kind}: sank to {min_y}");
        assert!(e.grains().kinetic_energy() < 1e-20, "{kind}");
        assert!(pos(e.as_ref(), 0)[0].abs() < 1e-9, "{kind}: rolled off");
        println!("{kind}: rests at {y} (band [{lowest}, {highest}]), lowest {min_y}");
    }
}

#[test]
fn one_grain_alone_falls_exactly() {
    // No contact: velocity Verlet integrates a constant acceleration exactly (to rounding).
    for kind in ENGINES {
        let mut g = free(3.0, 7.0, 1.0);
        g.velocity = [0.25, 0.0];
        g.omega = 2.0;
        let mut s = Scene::new(vec![g], LawConfig::default());
        s.gravity = [0.0, -1.0];
        let mut e = s.build(kind);
        e.run(10_000);
        let t = e.time();
        let p = pos(e.as_ref(), 0);
        assert!((p[0] - (3.0 + 0.25 * t)).abs() < 1e-9, "{kind}");
        assert!((p[1] - (7.0 - 0.5 * t * t)).abs() < 1e-9 * t * t, "{kind}");
        assert!((vel(e.as_ref(), 0)[1] + t).abs() < 1e-9, "{kind}");
        assert_eq!(omega(e.as_ref(), 0), 2.0, "{kind}");
        assert_eq!(e.stats().contacts, 0);
    }
}

#[test]
fn a_hundred_thousand_grains_take_a_few_steps() {
    // A 316 × 317 lattice compressed by 1e-3 d, no gravity: it expands from its edges. Internal forces are
    // equal and opposite, so the momentum stays zero; the kinetic energy stays below the initial elastic energy.
    let (nx, ny, sp) = (316usize, 317usize, 0.999);
    let grains: Vec<_> = (0..nx * ny)
        .map(|k| free((k % nx) as f64 * sp, (k / nx) as f64 * sp, 1.0))
        .collect();
    let contacts = (nx - 1) * ny + nx * (ny - 1);
    let elastic = 0.5 * 1000.0 * 1e-6 * contacts as f64;
    for kind in ENGINES {
        let s = Scene::new(grains.clone(), LawConfig::default());
        let mut e = s.build(kind);
        assert_eq!(e.stats().contacts, contacts, "{kind}");
        e.run(20);
        let g = e.grains();
        assert!(g.nonfinite().is_none() && !e.clock().nonfinite, "{kind}");
        let (px, py) = (0..g.n_free).fold((0.0, 0.0), |(a, b), i| {
            (a + g.vx[i] / g.inv_mass[i], b + g.vy[i] / g.inv_mass[i])
        });
        assert!(
            px.abs() < 1e-9 && py.abs() < 1e-9,
            "{kind}: momentum {px} {py}"
        );
        let ke = g.kinetic_energy();
        assert!(ke > 0.0 && ke < elastic, "{kind}: {ke} vs {elastic}");
        assert!(e.stats().max_overlap <= 1e-3 * (1.0 + 1e-9), "{kind}");
    }
}

/// Steps `scene` at `factor` × its tightest stability bound (the check bypassed) and says whether a small
/// disturbance grew 100-fold within 3000 steps.
fn grows(kind: EngineKind, scene: &Scene, factor: f64) -> bool {
    let laws = scene.compiled_laws();
    let bound = laws
        .stability_bounds(&scene.extremes())
        .iter()
        .map(|b| b.dt_max)
        .fold(f64::INFINITY, f64::min);
    let mut grains = Grains::new();
    let ids: Vec<_> = scene.grains.iter().map(|g| grains.push(g)).collect();
    for &(k, f, t) in &scene.loads {
        grains.set_load(ids[k], f, t);
    }
    let mut e = engine::build(
        kind,
        Precision::F64,
        Setup {
            grains,
            laws,
            dt: factor * bound,
            gravity: scene.gravity,
            skin: 0.1,
        },
    );
    for _ in 0..3000 {
        e.step();
        let g = e.grains();
        let v = g.vx[0].abs() + g.vy[0].abs() + g.omega[0].abs();
        if v.is_nan() || v >= 1.0 {
            return true;
        }
    }
    false
}

/// A grain pressed on a flat by 10 m g, spinning at 0.01: every mode is excited.
fn pressed_on_flat(laws: LawConfig) -> Scene {
    let mut g = free(0.0, 0.5 - 0.01, 1.0);
    g.omega = 0.01;
    let mut s = Scene::new(vec![g, fixed(0.0, -FLAT, 2.0 * FLAT)], laws);
    s.loads = vec![(0, [0.0, -10.0], 0.0)];
    s
}

#[test]
fn the_stability_bounds_are_the_real_ones() {
    // MODEL §4.6. Undamped modes go unstable within 10 % above their bound; damped ones stay stable below it
    // (the dashpot's bound is exact for the normal mode with friction present, conservative elsewhere).
    let sticking = |gamma_t_ratio: f64, k_t: Option<f64>| TangentialConfig::CundallStrack {
        mu: 10.0,
        k_t,
        gamma_t_ratio,
    };
    let cases: Vec<(&str, LawConfig, bool)> = vec![
        (
            "normal, e_n = 1",
            laws_with(|l| {
                l.tangential = TangentialConfig::None;
                l.normal.e_n = Some(1.0)
            }),
            true,
        ),
        (
            "normal, default damping (binding with an undamped tangential spring)",
            laws_with(|l| l.tangential = sticking(0.0, None)),
            true,
        ),
        (
            "tangential, k_t = 5 k_n, undamped",
            laws_with(|l| l.tangential = sticking(0.0, Some(5000.0))),
            true,
        ),
        (
            "tangential, default damping",
            laws_with(|l| l.tangential = sticking(1.0, None)),
            false,
        ),
        (
            "rolling + tangential coupled, l_c = 0.5, undamped",
            laws_with(|l| {
                l.tangential = sticking(0.0, None);
                l.rolling = RollingConfig::fixed(0.5, 0.0)
            }),
            true,
        ),
        (
            "rolling + tangential coupled, l_c = 1, undamped",
            laws_with(|l| {
                l.tangential = sticking(0.0, None);
                l.rolling = RollingConfig::fixed(1.0, 0.0)
            }),
            true,
        ),
        (
            "rolling, l_c = 0.5, default damping",
            laws_with(|l| {
                l.tangential = sticking(1.0, None);
                l.rolling = RollingConfig::fixed(0.5, 0.0)
            }),
            false,
        ),
    ];
    for kind in ENGINES {
        for (name, laws, undamped) in &cases {
            let s = pressed_on_flat(laws.clone());
            assert!(
                !grows(kind, &s, 0.98),
                "{kind} {name}: unstable below its bound"
            );
            if *undamped {
                assert!(
                    grows(kind, &s, 1.1),
                    "{kind} {name}: still stable above its bound"
                );
            }
        }
    }
}

/// The NaN check of the step, at engine level: a NaN velocity, an infinite load, a NaN contact history
/// (which makes the force, and then the velocity, NaN while the positions stay finite).
#[test]
fn a_nan_is_flagged_by_the_step_that_makes_it_and_named() {
    for kind in ENGINES {
        let two = || {
            vec![
                free(-0.499, 0.0, 1.0),
                free(0.499, 0.0, 1.0),
                free(5.0, 0.0, 1.0),
            ]
        };
        // A NaN velocity: the drift makes the position NaN.
        let mut grains = two();
        grains[2].velocity = [0.0, f64::NAN];
        let mut e = Scene::new(grains, LawConfig::default()).build(kind);
        assert!(!e.clock().nonfinite, "{kind}: flagged before any step");
        e.step();
        assert!(e.clock().nonfinite, "{kind}");
        let n = e.grains().nonfinite().unwrap();
        assert_eq!(
            (n.id, n.slot, n.grains),
            (2, slot(e.as_ref(), 2), 1),
            "{kind}: {n}"
        );
        assert!(
            n.quantities[0].starts_with("position (5.0, NaN)"),
            "{kind}: {n}"
        );
        assert!(n.to_string().contains("velocity (0.0, NaN)"), "{kind}: {n}");

        // An infinite load.
        let mut s = Scene::new(two(), LawConfig::default());
        s.loads = vec![(2, [f64::INFINITY, 0.0], 0.0)];
        let mut e = s.build(kind);
        e.step();
        let n = e.grains().nonfinite().unwrap();
        assert!(
            e.clock().nonfinite && n.id == 2 && n.grains == 1,
            "{kind}: {n}"
        );
        assert!(n.to_string().contains("load (inf, 0.0)"), "{kind}: {n}");

        // A NaN spring: positions finite after the drift, the force NaN, caught in the last half kick.
        let mut e = Scene::new(two(), LawConfig::default()).build(kind);
        e.restore_contacts(&[ContactRecord {
            i: 0,
            j: 1,
            history: vec![f64::NAN],
        }]);
        e.step();
        assert!(e.clock().nonfinite, "{kind}");
        let n = e.grains().nonfinite().unwrap();
        assert_eq!(n.grains, 2, "{kind}: {n}");
        let text = n.to_string();
        assert!(
            !text.contains("position")
                && text.contains("contact force")
                && text.contains("velocity"),
            "{kind}: {text}"
        );
    }
}

/// One grain (d = 0.01, m = 1e-4 next to a d = 1 grain) under a load of 1e308: its acceleration, 1e312,
/// overflows f64 in the first half kick. With d = 1 it takes ~1570 steps for the velocity to overflow.
fn overflowing(engine: &str, small: bool) -> String {
    let d = if small { 0.01 } else { 1.0 };
    format!(
        r#"{{"name": "overflow", "engine": "{engine}", "gravity": [0, 0], "duration": 5,
        "grains": {{"list": [{{"x": 0, "y": 0, "d": {d}, "force": [1e308, 0]}}, {{"x": 5, "y": 0, "d": 1}}]}}}}"#
    )
}

#[test]
fn a_run_that_goes_infinite_stops_and_keeps_its_last_good_state() {
    for engine in ["native", "rapier"] {
        let dir = tempfile::tempdir().unwrap();
        let s = Scenario::from_json_str(&overflowing(engine, false)).unwrap();
        let opts = RunOptions {
            out_dir: Some(dir.path().to_path_buf()),
            ..RunOptions::default()
        };
        let (message, checkpoint) = match app_run::run(&s, &opts) {
            Err(Error::NonFinite {
                message,
                checkpoint,
            }) => (message, checkpoint.unwrap()),
            other => panic!("{engine}: {:?}", other.map(|r| r.summary)),
        };
        let e = Error::NonFinite {
            message: message.clone(),
            checkpoint: None,
        };
        assert_eq!(e.exit_code(), 2);
        assert!(
            message.starts_with("non-finite state after step "),
            "{message}"
        );
        let step: u64 = message["non-finite state after step ".len()..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(step > 1000 && step < 5000, "{message}");
        assert!(
            message.contains("grain 0 (slot 0): position (inf, 0.0), velocity (inf, 0.0)"),
            "{message}"
        );
        assert!(
            message.contains("carries a load (1e308, 0.0), torque 0.0"),
            "{message}"
        );
        assert_eq!(checkpoint, dir.path().join(LAST_GOOD_FILE));
        assert!(
            message.contains(&format!("written to {}", checkpoint.display())),
            "{message}"
        );
        // The last good state: a valid checkpoint (every value finite, or it would not load) at the last copy,
        // every 1000 steps.
        let cp = Checkpoint::load(&checkpoint).unwrap();
        assert_eq!(cp.steps, 1000 * (step / 1000).min((step - 1) / 1000));
        assert!(
            message.contains(&format!("(step {}, t = ", cp.steps)),
            "{message}"
        );
        assert!(cp.grains.nonfinite().is_none());
        assert!(cp.restore().is_ok());
        // No outputs of a finished run.
        assert!(!dir.path().join(app_run::SUMMARY_FILE).exists());

        // Overflow at the first step: the last good state is the initial one; in memory, nothing written.
        let s = Scenario::from_json_str(&overflowing(engine, true)).unwrap();
        match app_run::run(&s, &RunOptions::default()) {
            Err(Error::NonFinite {
                message,
                checkpoint: None,
            }) => {
                assert!(
                    message.starts_with("non-finite state after step 1 "),
                    "{message}"
                );
                assert!(message.contains("no state was written"), "{message}");
            }
            other => panic!("{engine}: {:?}", other.map(|r| r.summary)),
        }
    }
}

#[test]
fn the_cli_exits_2_on_a_nan_and_says_where_the_last_good_state_is() {
    for engine in ["native", "rapier"] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("overflow.json");
        std::fs::write(&path, overflowing(engine, false)).unwrap();
        let out = dir.path().join("out");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_granpile"))
            .args(["run", "--quiet", "--out"])
            .arg(&out)
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.starts_with("error: non-finite state after step "),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        let ckpt = out.join(LAST_GOOD_FILE);
        assert!(stderr.contains(&ckpt.display().to_string()), "{stderr}");
        assert!(Checkpoint::load(&ckpt).is_ok());
    }
}

/// #9 item 4 at deposition: a deposition whose state goes infinite stops at once with [`Error::NonFinite`]
/// naming the step and the grain, writes its last good state where its checkpoint goes, and the CLI exits 2.
#[test]
fn a_deposition_that_goes_infinite_stops_naming_step_and_grain_and_keeps_its_last_good_state() {
    use granpile::protocol::{Deposition, ProtocolOptions};
    for engine in [EngineKind::Native, EngineKind::Rapier] {
        let (cp, id) = overloaded_deposition(engine);
        let start = cp.steps;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pile.ckpt");
        // The library: the error and the last good state.
        let opts = ProtocolOptions {
            checkpoint: Some(path.clone()),
            ..ProtocolOptions::default()
        };
        let (message, written) = match Deposition::from_checkpoint(&cp).unwrap().run(&opts) {
            Err(Error::NonFinite {
                message,
                checkpoint,
            }) => (message, checkpoint),
            other => panic!("{engine:?}: {:?}", other.map(|o| o.report)),
        };
        assert_eq!(written.as_deref(), Some(path.as_path()), "{message}");
        let step: u64 = message
            .strip_prefix("non-finite state after step ")
            .and_then(|m| m.split(' ').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{engine:?}: {message}"));
        assert!(step > start + 1000 && step < start + 2000, "{message}");
        assert!(
            message.contains(&format!("grain {id} (slot 0): "))
                && message.contains("velocity (inf"),
            "{engine:?}: {message}"
        );
        assert!(message.contains("carries a load (1e308, 0.0)"), "{message}");
        let good = Checkpoint::load(&path).unwrap();
        assert_eq!(
            good.steps,
            start + 1000 * ((step - 1 - start) / 1000),
            "{message}"
        );
        assert!(
            message.contains(&format!("(step {}, t = ", good.steps)),
            "{message}"
        );
        assert!(good.grains.nonfinite().is_none());
        // It is a deposition's: resumable, and resumed it fails again at the same step (deterministic).
        let again = Deposition::from_checkpoint(&good)
            .unwrap()
            .run(&ProtocolOptions::default());
        match again {
            Err(Error::NonFinite { message: m, .. }) => assert!(
                m.starts_with(&format!("non-finite state after step {step} ")),
                "{m}"
            ),
            other => panic!("{engine:?}: {:?}", other.map(|o| o.report)),
        }

        // The command line: `deposit --resume` exits 2, says where, overwrites the file with the last good
        // state.
        cp.save(&path).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_granpile"))
            .args(["deposit", "--quiet", "--resume"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.starts_with(&format!("error: non-finite state after step {step} ")),
            "{stderr}"
        );
        assert!(stderr.contains(&format!("grain {id} (slot 0)")), "{stderr}");
        assert!(stderr.contains(&path.display().to_string()), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert_eq!(Checkpoint::load(&path).unwrap().steps, good.steps);
    }
}
