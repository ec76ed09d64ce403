//! The `granpile` binary end to end: `run` writes its three files with the documented fields, `bench --json`
//! prints one parseable object, usage errors exit 2.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

/// Two equal grains (d = 1, m = 1) head-on at relative speed 1 without gravity: contact at t = 0.2, over by
/// t ≈ 0.3 (t_c ≈ π sqrt(m_eff/k_n) = 0.07), so at t = 0.5 they have separated.
const IMPACT: &str = r#"{
  "name": "impact",
  "engine": "native",
  "gravity": [0, 0],
  "duration": 0.5,
  "laws": { "normal": { "k_n": 1000, "e_n": 0.5 } },
  "grains": { "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] },
  "outputs": { "series_every": 7 }
}"#;

fn granpile(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

/// Runs IMPACT with `extra` arguments into a temporary folder; returns (summary, series rows, final state).
fn run_impact(text: &str, extra: &[&str]) -> (Value, Vec<Vec<f64>>, Option<Value>) {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("impact.json");
    std::fs::write(&scenario, text).unwrap();
    let out = dir.path().join("out");
    let mut args = vec![
        "run",
        scenario.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = granpile(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = read_json(&out.join("summary.json"));
    let csv = std::fs::read_to_string(out.join("series.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("step,t,kinetic_energy,contacts,max_overlap")
    );
    let rows = lines
        .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
        .collect();
    let fin = out
        .join("final_state.json")
        .exists()
        .then(|| read_json(&out.join("final_state.json")));
    // The kinetic energy is plotted (the impact has energy throughout), as a PNG.
    let png = std::fs::read(out.join("kinetic_energy.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // No temporary files are left beside the outputs.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "left over: {name}");
    }
    (summary, rows, fin)
}

fn check_run(engine: &str, precision: &str) {
    let (s, rows, fin) = run_impact(IMPACT, &["--engine", engine, "--precision", precision]);
    assert_eq!(s["scenario"], "impact");
    assert_eq!(s["engine"], engine);
    assert_eq!(s["precision"], precision);
    assert_eq!(s["grains"], 2);
    assert_eq!(s["free_grains"], 2);
    assert_eq!(s["removed"], 0);
    let dt = num(&s, "dt");
    let steps = s["steps"].as_u64().unwrap();
    // The steps cover the duration: ceil(duration / dt).
    assert_eq!(steps, (0.5 / dt - 1e-9).ceil() as u64);
    assert!((num(&s, "simulated_time") - steps as f64 * dt).abs() < 1e-9);
    assert!(num(&s, "wall_time_s") >= 0.0);
    assert!(num(&s, "particle_steps_per_s") >= 0.0);
    assert!(s["detections"].as_u64().unwrap() >= 1);
    for k in ["detection", "forces", "integration"] {
        assert!(num(&s["stages_s"], k) >= 0.0, "{k}");
    }
    assert_eq!(s["contacts"], 0, "the grains have separated by t = 0.5");
    assert!(num(&s, "max_overlap") >= 0.0);
    assert!(s["laws"]["k_n"].as_f64() == Some(1000.0));
    assert!(s["stability"].as_array().unwrap().len() >= 2);

    // Series: a row at step 0, every 7 steps, and at the last step.
    let every = 7u64;
    let expected_rows = steps.div_ceil(every) + 1;
    assert_eq!(rows.len() as u64, expected_rows);
    assert_eq!(rows[0][0], 0.0);
    assert_eq!(*rows.last().unwrap().first().unwrap(), steps as f64);
    for r in &rows {
        assert!((r[1] - r[0] * dt).abs() < 1e-9, "t = step dt: {r:?}");
    }
    // Initial kinetic energy of the scene: 2 × ½ m v² = 0.25.
    assert!((rows[0][2] - 0.25).abs() < 1e-12, "{:?}", rows[0]);
    // Some row sees the contact (contact from t = 0.2 for ≈ 0.07 ≈ 45 steps, rows every 7 steps).
    assert!(rows.iter().any(|r| r[3] == 1.0 && r[4] > 0.0));
    // After the impact the kinetic energy is e_n² of the initial one (head-on, no spin: MODEL §3.1).
    let ke_end = num(&s, "final_kinetic_energy");
    assert!(
        (ke_end / 0.25 - 0.25).abs() < 0.01,
        "restitution² = {}",
        ke_end / 0.25
    );
    assert_eq!(rows.last().unwrap()[2], ke_end);

    let fin = fin.expect("final_state.json is written by default");
    assert_eq!(fin["steps"].as_u64(), Some(steps));
    let grains = fin["grains"].as_array().unwrap();
    assert_eq!(grains.len(), 2);
    for (k, g) in grains.iter().enumerate() {
        assert_eq!(g["id"].as_u64(), Some(k as u64));
        for f in ["x", "y", "vx", "vy", "omega", "radius"] {
            assert!(g[f].is_number(), "{f} in {g}");
        }
        assert_eq!(g["fixed"], false);
        assert_eq!(g["radius"], 0.5);
    }
    // Symmetric impact: the grains leave with opposite velocities, grain 0 to the left.
    assert!(num(&grains[0], "vx") < 0.0 && num(&grains[1], "vx") > 0.0);
    assert!(fin["contacts"].as_array().unwrap().is_empty());
}

#[test]
fn run_native_f64_writes_the_documented_outputs() {
    check_run("native", "f64");
}

#[test]
fn run_rapier_writes_the_documented_outputs() {
    check_run("rapier", "f64");
}

#[test]
fn final_state_can_be_switched_off() {
    let text = IMPACT.replace(
        r#""series_every": 7"#,
        r#""series_every": 7, "final_state": false"#,
    );
    let (s, rows, fin) = run_impact(&text, &[]);
    assert!(fin.is_none());
    assert_eq!(s["engine"], "native");
    assert!(!rows.is_empty());
}

#[test]
fn a_scenario_without_engine_runs_on_native() {
    // One default engine for every command: native (`deposit` has always defaulted to it).
    let text = IMPACT.replace(r#""engine": "native","#, "");
    assert!(!text.contains("engine"));
    let (s, _, _) = run_impact(&text, &[]);
    assert_eq!(s["engine"], "native");
}

#[test]
fn a_contact_survives_into_the_final_state() {
    // A grain resting on a fixed one under gravity keeps its contact and history.
    let text = r#"{
      "name": "rest", "engine": "native", "duration": 0.2,
      "laws": { "rolling": { "model": "fixed" } },
      "grains": { "list": [ { "x": 0, "y": 0, "d": 1, "fixed": true }, { "x": 0, "y": 0.999, "d": 1 } ] }
    }"#;
    let (s, _, fin) = run_impact(text, &[]);
    assert_eq!(s["contacts"], 1);
    let fin = fin.unwrap();
    let c = &fin["contacts"].as_array().unwrap()[0];
    assert_eq!((c["i"].as_u64(), c["j"].as_u64()), (Some(0), Some(1)));
    assert_eq!(c["history"].as_array().unwrap().len(), 2);
    assert_eq!(fin["grains"][0]["fixed"], true);
}

fn bench_json(extra: &[&str]) -> Value {
    let mut args = vec![
        "bench",
        "--grains",
        "30",
        "--steps",
        "20",
        "--repeats",
        "3",
        "--warmup",
        "10",
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = granpile(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert_eq!(stdout.trim_end().lines().count(), 1, "one object: {stdout}");
    serde_json::from_str(&stdout).unwrap()
}

#[test]
fn bench_json_is_one_object_with_both_engines() {
    let v = bench_json(&[]);
    let engines = v["engines"].as_array().unwrap();
    let names: Vec<&str> = engines
        .iter()
        .map(|e| e["engine"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["native", "rapier"]);
    for e in engines {
        assert!(num(e, "particle_steps_per_s") > 0.0);
        assert_eq!(e["steps"], 20);
        // 30 grains: 6 columns × 5 rows; substrate 6 × 1.2 = 7.2 long, 72 disks; walls 1 + 5 × 1.2 = 7 high,
        // 7 disks each.
        assert_eq!(e["free_grains"], 30);
        assert_eq!(e["grains"], 30 + 72 + 2 * 7);
        assert_eq!(e["samples"].as_array().unwrap().len(), 3);
        for k in ["detection", "forces", "integration"] {
            assert!(num(&e["stages_s"], k) >= 0.0, "{k}");
        }
        // The resident memory the engine added, per grain, where the system says it (Linux).
        if cfg!(target_os = "linux") {
            let bytes = e["memory_bytes"].as_u64().unwrap();
            assert_eq!(num(e, "bytes_per_grain"), bytes as f64 / num(e, "grains"));
        } else {
            assert!(e["memory_bytes"].is_null() && e["bytes_per_grain"].is_null());
        }
    }
    // The first engine of the process adds at least its own grains' columns.
    if cfg!(target_os = "linux") {
        assert!(engines[0]["memory_bytes"].as_u64().unwrap() > 0);
    }
}

#[test]
fn bench_json_one_engine() {
    let v = bench_json(&["--engine", "native", "--precision", "f64"]);
    let engines = v["engines"].as_array().unwrap();
    assert_eq!(engines.len(), 1);
    assert_eq!(engines[0]["engine"], "native");
    assert_eq!(engines[0]["precision"], "f64");
}

/// `bench` with several sizes and thread counts: one engine per configuration, timed round by round; the
/// ratios are paired within rounds, the smaller heap steps more to the same particle-steps, and the engines
/// of one size, whatever their thread counts, end in one state. (These heaps are below the parallel force
/// loop's threshold; its bit-identity across thread counts is tested in `engine::verlet`.)
#[test]
fn bench_side_by_side_pairs_the_configurations_and_checks_determinism() {
    let o = granpile(&[
        "bench",
        "--engine",
        "native",
        "--grains",
        "300,2000",
        "--threads",
        "1,2",
        "--steps",
        "20",
        "--repeats",
        "3",
        "--warmup",
        "200",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let reports = v.as_array().unwrap();
    assert_eq!(reports.len(), 1);
    let r = &reports[0];
    assert_eq!(r["engine"], "native");
    assert_eq!(r["deterministic"], true);
    let c = r["configurations"].as_array().unwrap();
    let key = |e: &Value| {
        (
            e["grains_asked"].as_u64().unwrap(),
            e["threads"].as_u64().unwrap(),
        )
    };
    let keys: Vec<_> = c.iter().map(key).collect();
    assert_eq!(keys, [(300, 1), (300, 2), (2000, 1), (2000, 2)]);
    for e in c {
        assert_eq!(e["samples"].as_array().unwrap().len(), 3);
        let contacts = e["contacts"].as_u64().unwrap();
        assert!(e["sliding"].as_u64().unwrap() <= contacts);
        assert!(e["rolling_at_cap"].as_u64().unwrap() <= contacts);
        assert!(num(e, "particle_steps_per_s") > 0.0);
        // 20 steps of the largest heap, ceil(20 × 2000 / 300) = 134 of the smaller (the grains asked for).
        let steps = if key(e).0 == 2000 { 20 } else { 134 };
        assert_eq!(e["steps_per_block"], steps);
        if key(e).0 == 300 {
            assert_eq!(num(e, "vs_smallest"), 1.0);
        }
        if key(e).1 == 1 {
            assert_eq!(num(e, "vs_first_threads"), 1.0);
        }
    }
    assert_eq!(c[0]["state_hash"], c[1]["state_hash"]);
    assert_eq!(c[2]["state_hash"], c[3]["state_hash"]);
    assert_ne!(c[0]["state_hash"], c[2]["state_hash"]);
    assert_eq!(c[2]["free_grains"], 2000);
}

/// Without `--engine` both engines' tables are printed, each ending its own line.
#[test]
fn bench_side_by_side_tables_end_their_lines() {
    let o = granpile(&[
        "bench",
        "--grains",
        "100,200",
        "--threads",
        "1",
        "--steps",
        "5",
        "--repeats",
        "1",
        "--warmup",
        "10",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8(o.stdout).unwrap();
    assert!(out.ends_with('\n'), "{out}");
    let verdicts = out
        .lines()
        .filter(|l| l.starts_with("determinism: "))
        .count();
    let headers = out.lines().filter(|l| l.ends_with(" engine, 10 warm-up steps, 1 rounds (each ratio: median over rounds of two blocks of one round)")).count();
    assert_eq!((verdicts, headers), (2, 2), "{out}");
}

#[test]
fn bench_vs_lammps_takes_one_size() {
    for (args, field) in [
        (
            &["bench", "--vs-lammps", "--grains", "100,200"][..],
            "--grains",
        ),
        (&["bench", "--vs-lammps", "--threads", "1,2"], "--threads"),
    ] {
        let o = granpile(args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.starts_with(&format!("error: {field}: ")), "{stderr}");
        assert!(o.stdout.is_empty());
    }
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        &["bench", "--repeats", "0"][..],
        &["bench", "--grains", "0"],
        &["bench", "--engine", "bullet"],
        &["frobnicate"],
        &["run", "--precision", "f16"],
    ] {
        let o = granpile(args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains("error"), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn bench_refuses_f32() {
    let o = granpile(&["bench", "--precision", "f32", "--json"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr.starts_with("error: --precision: "), "{stderr}");
    assert!(
        stderr.contains("f32 was removed") && stderr.contains("docs/SPEED.md"),
        "{stderr}"
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn a_missing_scenario_file_is_an_io_error() {
    let o = granpile(&["run", "/nonexistent/granpile/scenario.json", "--quiet"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr.starts_with("error: /nonexistent/granpile/scenario.json: "),
        "{stderr}"
    );
}

#[test]
fn help_lists_the_subcommands() {
    let o = granpile(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("run") && text.contains("bench"), "{text}");
}

#[test]
fn grains_below_remove_below_leave_the_system() {
    // Two grains side by side fall freely from rest; only one has a substrate disk beneath it.
    // Free fall to y = -1 from y = 2 takes sqrt(2 · 3) ≈ 2.45 < duration.
    let text = r#"{
      "name": "spill", "engine": "native", "duration": 3.0, "remove_below": -1.0,
      "grains": { "list": [ { "x": 0, "y": 2, "d": 1 }, { "x": 5, "y": 2, "d": 1 } ] },
      "substrate": { "length": 1.0, "diameter": 0.1 },
      "outputs": { "series_every": 50 }
    }"#;
    let (s, _, fin) = run_impact(text, &[]);
    assert_eq!(s["removed"], 1);
    assert_eq!(s["free_grains"], 1);
    let fin = fin.unwrap();
    let free: Vec<&Value> = fin["grains"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|g| g["fixed"] == false)
        .collect();
    assert_eq!(free.len(), 1);
    assert_eq!(free[0]["id"], 0, "the grain above the substrate stays");
    assert!(num(free[0], "y") > 0.0);
}
