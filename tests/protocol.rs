//! The protocol end to end (MODEL §5–6): deposition to equilibrium in both engines, rolling resistance and the
//! angle of the pile, discharges that clog and that empty, the orifice gap, the intact substrate, presets.
//!
//! Piles are L = 20 d with the release line at 12 d (the rain's impact speed, not the pile, depends on it)
//! to keep the suite fast. `measure_protocol` (ignored) prints the figures of the report:
//! `cargo test --release --test protocol -- --ignored --nocapture measure_protocol`.

use std::path::Path;
use std::sync::OnceLock;
use std::time::Instant;

use granpile::app::run;
use granpile::engine::{EngineKind, OverlapGuard};
use granpile::error::Error;
use granpile::hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile::hooks::{ContactLaws, LawConfig};
use granpile::io::checkpoint::Checkpoint;
use granpile::protocol::{
    self, DepositionConfig, DepositionEnd, DepositionOutcome, DepositionScenario, DischargeConfig,
    DischargeEnd, Model, ProtocolOptions,
};
use granpile::scenario::Scenario;

fn scene(model: Model, length: f64, engine: EngineKind, seed: u64) -> DepositionScenario {
    DepositionScenario::preset(model, length, engine, seed)
        .and_then(|s| s.edit(|s| s.deposition.release_height = Some(12.0f64.min(length))))
        .unwrap()
}

fn run(s: &DepositionScenario) -> DepositionOutcome {
    protocol::deposit_scenario(s, &ProtocolOptions::default()).unwrap()
}

/// One L = 20 pile per engine, shared by the tests of this file.
fn pile(engine: EngineKind) -> &'static DepositionOutcome {
    static NATIVE: OnceLock<DepositionOutcome> = OnceLock::new();
    static RAPIER: OnceLock<DepositionOutcome> = OnceLock::new();
    let cell = match engine {
        EngineKind::Native => &NATIVE,
        EngineKind::Rapier => &RAPIER,
    };
    cell.get_or_init(|| run(&scene(Model::Fixed, 20.0, engine, 1)))
}

fn deposits_to_equilibrium(engine: EngineKind) {
    let out = pile(engine);
    let r = &out.report;
    let eq = &r.equilibrium;
    assert_eq!(r.outcome, DepositionEnd::Equilibrium, "{}", eq.summary());
    // All four criteria, each with its measured value below the MODEL §5.3 threshold.
    assert!(
        eq.kinetic_energy.holds && eq.kinetic_energy.value < 1e-8,
        "{eq:?}"
    );
    assert!(eq.force.holds && eq.force.value < 1e-4, "{eq:?}");
    assert!(eq.torque.holds && eq.torque.value < 1e-4, "{eq:?}");
    assert!(
        eq.caps_hold && eq.sliding == 0 && eq.rolling_at_cap == 0,
        "{eq:?}"
    );
    assert!(eq.substrate_vertical.value < 1e-3 && eq.substrate_horizontal.value < 1e-3);
    assert!(eq.holds);
    // A real pile: the rain stopped because the count was stationary, every free grain rests in it.
    let c = &r.pile_counts;
    let n = c.len();
    assert!(n > 21 && (c[n - 1] as f64 - c[n - 21] as f64).abs() < 0.01 * c[n - 1] as f64);
    assert_eq!(r.grains_in_pile, r.free_grains);
    // The count is chaotic in the rain's details: fixed-l_c piles of L = 20 measured 46–65 grains over seeds
    // 1, 11, 12 (seed 1 went from 52 to 46 when the onset correction's sliding first step was fixed, issue #6).
    assert!(r.free_grains > 40, "{}", r.free_grains);
    assert!(r.h0 > 2.0);
    assert_eq!(r.leaks, 0, "a grain got through the intact substrate");
    // Weight is carried by the substrate alone: the reaction is the weight.
    assert!((eq.reaction[1] - eq.weight).abs() < 1e-3 * eq.weight);
    // The recorded pile is the final state.
    assert_eq!(out.checkpoint.grains.n_free, r.free_grains);
}

#[test]
fn deposits_to_equilibrium_native() {
    deposits_to_equilibrium(EngineKind::Native);
}

#[test]
fn deposits_to_equilibrium_rapier() {
    deposits_to_equilibrium(EngineKind::Rapier);
}

/// The engines visit pairs in the same canonical order through the same kernel: the whole deposition (rain,
/// removals, relaxation) gives the same pile bit for bit, and so does a discharge run in the other engine.
#[test]
fn both_engines_give_the_same_pile_bit_for_bit() {
    let (a, b) = (pile(EngineKind::Native), pile(EngineKind::Rapier));
    assert_eq!(a.report.steps, b.report.steps);
    let (ga, gb) = (&a.checkpoint.grains, &b.checkpoint.grains);
    assert_eq!(ga.id, gb.id);
    for (u, v) in [
        (&ga.x, &gb.x),
        (&ga.y, &gb.y),
        (&ga.vx, &gb.vx),
        (&ga.vy, &gb.vy),
        (&ga.omega, &gb.omega),
        (&ga.fx, &gb.fx),
        (&ga.fy, &gb.fy),
        (&ga.torque, &gb.torque),
    ] {
        assert!(u.iter().zip(v).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
    let mut cfg = DischargeConfig::default();
    let native =
        protocol::discharge(&a.checkpoint, 2.0, &cfg, &ProtocolOptions::default()).unwrap();
    cfg.engine = Some(protocol::config::EngineOverride {
        kind: EngineKind::Rapier,
        precision: Default::default(),
    });
    let rapier =
        protocol::discharge(&a.checkpoint, 2.0, &cfg, &ProtocolOptions::default()).unwrap();
    assert_eq!(rapier.result.engine, EngineKind::Rapier);
    assert_eq!(native.result.steps, rapier.result.steps);
    assert_eq!(native.result.h.to_bits(), rapier.result.h.to_bits());
    assert_eq!(native.result.discharged, rapier.result.discharged);
}

/// Rolling resistance lets a pile stand steeper (the paper's premise). Three seeds per law on L = 20 (native
/// engine): every pile with a stiff rolling spring (fixed l_c = 0.05 d, or the chord reading of the
/// contact-length law) stands steeper than every pile without. The default overlap reading is left out: its
/// k_r = k_n δ² is too soft to hold a slope at this size (MODEL §3.3, docs/STUDY.md).
#[test]
fn rolling_resistance_steepens_the_pile() {
    let seeds = [11, 12, 13];
    let angles = |rolling: RollingConfig| -> Vec<f64> {
        seeds
            .iter()
            .map(|&seed| {
                let s = scene(Model::None, 20.0, EngineKind::Native, seed);
                let s = s.edit(|s| s.laws.rolling = rolling.clone()).unwrap();
                let out = run(&s);
                assert_eq!(out.report.outcome, DepositionEnd::Equilibrium);
                out.report.surface.expect("a fit").angle_deg
            })
            .collect()
    };
    let none = angles(RollingConfig::None);
    let steepest_none = none.iter().cloned().fold(f64::MIN, f64::max);
    for rolling in [
        Model::Fixed.laws().rolling,
        RollingConfig::contact_length(ContactLengthRule::Chord, 0.0),
    ] {
        let with = angles(rolling.clone());
        eprintln!("angles: none {none:?}, {rolling:?} {with:?}");
        let shallowest = with.iter().cloned().fold(f64::MAX, f64::min);
        assert!(shallowest > steepest_none, "{with:?} vs {none:?}");
    }
}

/// w = 1 d: an arch forms at once; only the grains right over the hole move.
#[test]
fn a_narrow_orifice_clogs_at_once() {
    let src = &pile(EngineKind::Native).checkpoint;
    let out = protocol::discharge(
        src,
        1.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap();
    let r = &out.result;
    assert_eq!(r.outcome, DischargeEnd::Clogged, "{r:?}");
    assert!((r.gap.unwrap() - 1.0).abs() < 1e-9);
    assert!(r.h > 0.0 && r.h0 - r.h < 2.0, "h0 {} h {}", r.h0, r.h);
    assert!(r.discharged <= 3, "{}", r.discharged);
    assert_eq!(
        r.grains_after + r.discharged + r.fell_off_ends,
        r.grains_before
    );
    assert!(r.equilibrium.as_ref().unwrap().holds);
}

/// w ≥ L/2: the centre of the pile empties and h = 0.
#[test]
fn a_wide_orifice_empties_the_centre() {
    let src = &pile(EngineKind::Native).checkpoint;
    let out = protocol::discharge(
        src,
        10.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap();
    let r = &out.result;
    assert_eq!(r.outcome, DischargeEnd::Emptied, "{r:?}");
    assert_eq!(r.h, 0.0);
    assert!((r.gap.unwrap() - 10.0).abs() < 1e-9);
    assert!(r.discharged > r.grains_before / 4, "{r:?}");
    assert!(!out
        .checkpoint
        .grains
        .x
        .iter()
        .zip(&out.checkpoint.grains.radius)
        .take(out.checkpoint.grains.n_free)
        .any(|(x, r)| x.abs() < *r));
}

/// `flow_time` is the time of the check that removed the last grain: a run limited to half a check
/// interval before it ends at that check with every grain of the full run out, one limited to a check and a
/// half before it ends one check earlier with fewer out.
#[test]
fn the_flow_ends_at_the_check_that_removes_the_last_grain() {
    let src = &pile(EngineKind::Native).checkpoint;
    let cfg = DischargeConfig::default();
    let cadence = cfg.equilibrium.check_every as f64 * src.settings.dt;
    let run = |max_time: f64| {
        let cfg = DischargeConfig {
            max_time,
            ..cfg.clone()
        };
        protocol::discharge(src, 2.0, &cfg, &ProtocolOptions::default())
            .unwrap()
            .result
    };
    let full = run(cfg.max_time);
    let out = |r: &protocol::DischargeResult| r.discharged + r.fell_off_ends;
    assert_eq!(full.outcome, DischargeEnd::Clogged, "{full:?}");
    assert!(out(&full) > 0, "{full:?}");
    let flow = full.flow_time;
    assert!(flow >= 2.0 * cadence, "{full:?}");
    // A clogged pile settles after its flow: at least one check without a removal.
    assert!(flow < full.simulated_time - 0.5 * cadence, "{full:?}");

    let at_last = run(flow - 0.5 * cadence);
    assert_eq!(out(&at_last), out(&full), "{at_last:?}");
    assert_eq!(at_last.flow_time.to_bits(), flow.to_bits());
    assert!((at_last.simulated_time - flow).abs() < 1e-9, "{at_last:?}");

    let before = run(flow - 1.5 * cadence);
    assert_eq!(before.outcome, DischargeEnd::TimeLimit, "{before:?}");
    assert!(out(&before) < out(&full), "{before:?}");
    assert!(before.flow_time <= before.simulated_time);
}

/// The free gap between the remaining substrate disks is w on the lattice of 2 d_s, and the next lattice
/// value above w otherwise; the discharge reports it.
#[test]
fn the_free_gap_equals_the_width() {
    let src = &pile(EngineKind::Native).checkpoint;
    for (w, gap) in [(1.0, 1.0), (2.4, 2.4), (1.25, 1.4), (3.1, 3.2)] {
        let hole = protocol::orifice::orifice(&src.grains, w);
        let measured = hole.gap.unwrap();
        assert!((measured - gap).abs() < 1e-9, "w {w}: gap {measured}");
        // Direct measurement: surfaces of the nearest remaining disks on each side.
        let g = &src.grains;
        let kept: Vec<usize> = (g.n_free..g.len())
            .filter(|&s| !hole.removed.contains(&g.id[s]))
            .collect();
        let right = kept
            .iter()
            .filter(|&&s| g.x[s] > 0.0)
            .map(|&s| g.x[s] - g.radius[s])
            .fold(f64::MAX, f64::min);
        let left = kept
            .iter()
            .filter(|&&s| g.x[s] < 0.0)
            .map(|&s| g.x[s] + g.radius[s])
            .fold(f64::MIN, f64::max);
        assert!((right - left - gap).abs() < 1e-9);
        // Every removed disk intruded into |x| < w/2, every kept one does not.
        for s in g.n_free..g.len() {
            let intrudes = g.x[s].abs() - g.radius[s] < 0.5 * w - 1e-9;
            assert_eq!(intrudes, hole.removed.contains(&g.id[s]));
        }
    }
}

/// Discharging from the file gives the same result as from memory (same engine, same bits).
#[test]
fn discharge_from_file_matches_memory() {
    let src = &pile(EngineKind::Native).checkpoint;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pile.ckpt");
    src.save(&p).unwrap();
    let cfg = DischargeConfig::default();
    let a = protocol::discharge_file(&p, 1.0, &cfg, &ProtocolOptions::default()).unwrap();
    let b = protocol::discharge(src, 1.0, &cfg, &ProtocolOptions::default()).unwrap();
    assert_eq!(a.h.to_bits(), b.result.h.to_bits());
    assert_eq!(a.steps, b.result.steps);
    assert_eq!(a.discharged, b.result.discharged);
}

/// Reaching a phase's time limit is an outcome, never equilibrium; such a pile cannot be discharged.
#[test]
fn time_limits_are_outcomes() {
    let s = scene(Model::None, 12.0, EngineKind::Native, 2)
        .edit(|s| s.deposition.max_time = 4.0)
        .unwrap();
    let out = run(&s);
    assert_eq!(out.report.outcome, DepositionEnd::TimeLimit);
    assert_eq!(
        out.report.time_limit_phase,
        Some(protocol::deposit::Phase::Rain)
    );
    assert!(!out.report.equilibrium.holds);
    let e = protocol::discharge(
        &out.checkpoint,
        1.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not at equilibrium"), "{e}");

    let src = &pile(EngineKind::Native).checkpoint;
    let cfg = DischargeConfig {
        max_time: 0.5,
        ..DischargeConfig::default()
    };
    let r = protocol::discharge(src, 6.0, &cfg, &ProtocolOptions::default())
        .unwrap()
        .result;
    assert_eq!(r.outcome, DischargeEnd::TimeLimit);
    // The limit is checked at the equilibrium cadence.
    let cadence = cfg.equilibrium.check_every as f64 * src.settings.dt;
    assert!(r.simulated_time >= 0.5 && r.simulated_time < 0.5 + cadence + 1e-9);
    assert!(!r.equilibrium.unwrap().holds);
}

#[test]
fn presets_load_and_match_the_models() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/deposition");
    let mut found = 0;
    for model in Model::ALL {
        for length in [25, 50, 100] {
            let p = dir.join(format!("deposit-{}-L{length}.json", model.name()));
            let s = DepositionScenario::load(&p).unwrap();
            assert_eq!(s.deposition, DepositionConfig::new(length as f64), "{p:?}");
            let a = ContactLaws::compile(&s.laws).unwrap();
            let b = ContactLaws::compile(&model.laws()).unwrap();
            assert_eq!(a.summary(), b.summary(), "{p:?}");
            assert_eq!(s.seed, 1);
            found += 1;
        }
    }
    assert_eq!(found, 9);
    // The default reading is the overlap (MODEL §3.3); the chord reading has its own presets.
    assert_eq!(
        Model::ContactLength.laws().rolling,
        RollingConfig::contact_length(ContactLengthRule::Overlap, 0.0)
    );
    for length in [25, 50, 100] {
        let p = dir.join(format!("deposit-contact_length-chord-L{length}.json"));
        let s = DepositionScenario::load(&p).unwrap();
        assert_eq!(s.deposition, DepositionConfig::new(length as f64), "{p:?}");
        let chord = LawConfig {
            rolling: RollingConfig::contact_length(ContactLengthRule::Chord, 0.0),
            ..Model::ContactLength.laws()
        };
        let (a, b) = (ContactLaws::compile(&s.laws), ContactLaws::compile(&chord));
        assert_eq!(a.unwrap().summary(), b.unwrap().summary(), "{p:?}");
        assert_eq!(s.laws.rolling, chord.rolling, "{p:?}");
    }
    assert_eq!(
        protocol::laws_for_model("contact-length").unwrap(),
        Model::ContactLength.laws()
    );
    let e = protocol::laws_for_model("rolling").unwrap_err().to_string();
    assert!(e.contains("model") && e.contains("contact_length"), "{e}");
}

#[test]
fn bad_scenarios_name_the_field() {
    let e = DepositionScenario::from_json(r#"{"deposition": {"length": 20, "filing": 0.5}}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("deposition") && e.contains("filing"), "{e}");
    let e = DepositionScenario::from_json(r#"{"deposition": {"length": -3}}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("deposition.length"), "{e}");
    let e = DepositionScenario::from_json(
        r#"{"deposition": {"length": 20}, "laws": {"rolling": {"model": "fixed", "l_c": 3}}}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("laws.rolling.l_c"), "{e}");
    let e = DepositionScenario::from_json(r#"{"deposition": {"length": 20, "dt": 0.5}}"#)
        .and_then(|s| protocol::deposit_scenario(&s, &ProtocolOptions::default()).map(|_| ()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("deposition.dt"), "{e}");
}

#[test]
fn a_bad_width_or_an_unfinished_pile_is_refused() {
    // An unfinished deposition (paused mid-rain) cannot be discharged; neither can a zero width.
    let mut d =
        protocol::Deposition::new(&scene(Model::None, 12.0, EngineKind::Native, 1)).unwrap();
    assert!(d
        .advance(Some(1.0), &ProtocolOptions::default())
        .unwrap()
        .is_none());
    let cp: Checkpoint = d.checkpoint();
    let e = protocol::discharge(
        &cp,
        1.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("unfinished"), "{e}");
    let src = &pile(EngineKind::Native).checkpoint;
    let e = protocol::discharge(
        src,
        0.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("width"), "{e}");
}

/// A two-grain scene without gravity: equal grains (d = 1) meeting head-on at relative speed `v`, or (with
/// `substrate`) one grain falling at `v` onto a substrate of d_s = 0.1 disks.
fn impact(engine: EngineKind, v: f64, substrate: bool, guard: &str) -> Scenario {
    let grains = if substrate {
        format!(r#"[{{"x": 0.0, "y": 0.56, "d": 1, "vy": {}}}]"#, -v)
    } else {
        format!(
            r#"[{{"x": -0.6, "y": 0, "d": 1, "vx": {}}}, {{"x": 0.6, "y": 0, "d": 1, "vx": {}}}]"#,
            0.5 * v,
            -0.5 * v
        )
    };
    let floor = if substrate {
        r#", "substrate": {"length": 4.0, "diameter": 0.1}"#
    } else {
        ""
    };
    Scenario::from_json_str(&format!(
        r#"{{"name": "impact", "engine": "{engine}", "gravity": [0, 0], "duration": 0.2,
            "grains": {{"list": {grains}}}{floor}{guard}}}"#
    ))
    .unwrap()
}

/// Issue #6: two grains meeting at 50 √(gd) overlap by 0.79 d, and nothing warned. The guard stops the run in
/// both engines with a user error (exit code 2) naming the field, the grains, the overlap and the fix; on the
/// substrate likewise. Raising the field lets the same impact run.
#[test]
fn a_hard_impact_is_stopped_by_the_overlap_guard() {
    for engine in [EngineKind::Native, EngineKind::Rapier] {
        for (substrate, field) in [(false, "overlap_guard.free"), (true, "overlap_guard.fixed")] {
            let e =
                run::run(&impact(engine, 50.0, substrate, ""), &Default::default()).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            let Error::Input { field: f, message } = &e else {
                panic!("{e:?}")
            };
            assert_eq!(f, field, "{engine}: {message}");
            for needle in [
                "at step",
                "overlap by",
                "of the smaller radius",
                "√(2gL)",
                "k_n",
                field,
            ] {
                assert!(
                    message.contains(needle),
                    "{engine}: {needle:?} missing: {message}"
                );
            }
            // 10 √(gd) is a rain at L = 50: it runs.
            run::run(&impact(engine, 10.0, substrate, ""), &Default::default()).unwrap();
            let raised = r#", "overlap_guard": {"free": 2.0, "fixed": 8.0}"#;
            let r = run::run(
                &impact(engine, 50.0, substrate, raised),
                &Default::default(),
            )
            .unwrap();
            assert!(r.summary.state_hash.len() == 16, "{}", r.summary.state_hash);
        }
    }
}

/// The rain's deepest contacts are in the report, below the guard's defaults (the test pile rains from 12 d:
/// impacts at ≤ 4.9 √(gd)); the report and the discharge carry the state's fingerprint.
#[test]
fn a_normal_deposition_reports_its_deepest_contacts() {
    let out = pile(EngineKind::Native);
    let r = &out.report;
    let guard = OverlapGuard::default();
    let free = r.max_overlap.free.expect("grains touched");
    let fixed = r.max_overlap.fixed.expect("grains landed on the substrate");
    assert!(
        free.fraction > 0.0 && free.fraction < guard.free,
        "{free:?}"
    );
    assert!(
        fixed.fraction > 0.0 && fixed.fraction < guard.fixed,
        "{fixed:?}"
    );
    let r_min = 0.5 * 0.95;
    assert!((free.overlap / free.fraction - r_min).abs() < 0.5 * 0.1 + 1e-12);
    assert!((fixed.overlap / fixed.fraction - 0.05).abs() < 1e-12);
    assert!(free.step <= r.steps && free.time <= r.simulated_time);
    assert_eq!(r.state_hash, out.checkpoint.grains.state_hash_hex());
    assert_eq!(pile(EngineKind::Rapier).report.state_hash, r.state_hash);
    let d = protocol::discharge(
        &out.checkpoint,
        1.0,
        &DischargeConfig::default(),
        &ProtocolOptions::default(),
    )
    .unwrap();
    assert_eq!(d.result.state_hash, d.checkpoint.grains.state_hash_hex());
    assert!(d.result.max_overlap.free.is_some());
    let text = r.to_string();
    assert!(
        text.contains("deepest contact between grains") && text.contains("equilibrium criteria")
    );
}

/// A cancel request stops a deposition before its next step; the checkpoint it leaves resumes to the same
/// pile as an uninterrupted run.
#[test]
fn a_cancelled_deposition_resumes_to_the_same_pile() {
    let scene = scene(Model::None, 12.0, EngineKind::Native, 4);
    let straight = run(&scene);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cancelled.ckpt");
    let opts = ProtocolOptions {
        checkpoint: Some(path.clone()),
        ..Default::default()
    };
    let mut d = protocol::Deposition::new(&scene).unwrap();
    assert!(d.advance(Some(5.0), &opts).unwrap().is_none());
    opts.cancel.cancel();
    let e = d.run(&opts).unwrap_err();
    assert!(
        matches!(&e, Error::Interrupted { checkpoint: Some(p), .. } if *p == path),
        "{e}"
    );
    assert_eq!(e.exit_code(), 130);
    assert!(e.to_string().contains("checkpoint written to"), "{e}");
    let cp = Checkpoint::load(&path).unwrap();
    assert!((cp.time - 5.0).abs() < cp.settings.dt, "{}", cp.time);
    let resumed = protocol::resume_deposition(&cp, &ProtocolOptions::default()).unwrap();
    assert_eq!(resumed.report.state_hash, straight.report.state_hash);
    assert_eq!(resumed.report.steps, straight.report.steps);
}

/// The figures of the report: per engine and model, grains in the pile, angle, h0, wall times.
#[test]
#[ignore = "measurement, minutes: run with --ignored --nocapture"]
fn measure_protocol() {
    let lengths: Vec<f64> = std::env::var("GRANPILE_MEASURE_L")
        .unwrap_or_else(|_| "25".into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let engines: Vec<EngineKind> = std::env::var("GRANPILE_MEASURE_ENGINES")
        .unwrap_or_else(|_| "native,rapier".into())
        .split(',')
        .map(|s| match s.trim() {
            "native" => EngineKind::Native,
            _ => EngineKind::Rapier,
        })
        .collect();
    println!(
        "engine  model           L    rows  pile  angle   left  right  h0     t_sim   dep_wall  w   \
         outcome  h      out  dis_wall"
    );
    for &engine in &engines {
        for &length in &lengths {
            for model in Model::ALL {
                let s = DepositionScenario::preset(model, length, engine, 1).unwrap();
                let t = Instant::now();
                let out = run(&s);
                let dep_wall = t.elapsed().as_secs_f64();
                let r = &out.report;
                let a = r.surface.clone().unwrap();
                let w = 3.0;
                let d = protocol::discharge(
                    &out.checkpoint,
                    w,
                    &DischargeConfig::default(),
                    &ProtocolOptions::default(),
                )
                .unwrap()
                .result;
                println!(
                    "{engine:<7} {:<15} {length:<4} {:<5} {:<5} {:<7.2} {:<5.1} {:<6.1} {:<6.2} {:<7.1} {:<9.1} \
                     {w:<3} {:<8} {:<6.2} {:<4} {:.1}   [{:?}; {}]",
                    model.name(),
                    r.rows,
                    r.grains_in_pile,
                    a.angle_deg,
                    a.left_deg.unwrap_or(f64::NAN),
                    a.right_deg.unwrap_or(f64::NAN),
                    r.h0,
                    r.simulated_time,
                    dep_wall,
                    format!("{:?}", d.outcome),
                    d.h,
                    d.discharged,
                    d.wall_time_s,
                    r.outcome,
                    r.equilibrium.summary(),
                );
            }
        }
    }
}
