//! `granpile sweep` through the real binary: a killed and restarted sweep ends with exactly the lines of an
//! uninterrupted one, the union of shards equals the whole sweep, the thread count does not change a line,
//! a pile or discharge that fails is recorded and the sweep goes on, bad sweep files are refused naming the
//! field before anything runs, and (opt-in, with a local Slurm) a job array runs it.
//!
//! Piles are L = 10 d (a fraction of a second each) so the file stays fast.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use granpile::study::sweep::canonical_lines;

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

/// Two models, two seeds, three widths, refinement: 4 piles, 12 coarse + refined discharges.
const TINY: &str = r#"{
  "description": "test sweep",
  "models": ["none", "fixed"],
  "lengths": [10],
  "seeds": {"first": 1, "count": 2},
  "widths": {"from": 1.5, "to": 3.5, "step": 1.0},
  "refine": {"step": 0.5, "span": 0.5}
}"#;

fn granpile(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let o = granpile(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    String::from_utf8(o.stdout).unwrap()
}

fn write_sweep(dir: &Path, text: &str) -> String {
    let p = dir.join("sweep.json");
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn lines(dir: &Path) -> Vec<String> {
    canonical_lines(&dir.join("results.jsonl")).unwrap()
}

#[test]
fn an_uninterrupted_sweep_writes_every_task_once_whatever_the_thread_count() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), TINY);
    let a = t.path().join("a");
    let b = t.path().join("b");
    ok(&[
        "sweep",
        &sweep,
        "--out",
        a.to_str().unwrap(),
        "--jobs",
        "1",
        "--progress",
        "never",
    ]);
    ok(&[
        "sweep",
        &sweep,
        "--out",
        b.to_str().unwrap(),
        "--jobs",
        "2",
        "--progress",
        "never",
    ]);
    let la = lines(&a);
    // 4 piles × 3 coarse widths, plus refined widths around each group's peak (not on the coarse grid).
    assert!(la.len() >= 12, "{} lines", la.len());
    assert_eq!(la, lines(&b), "1 and 2 threads give the same lines");
    // A rerun finds everything done and adds nothing.
    let out = ok(&[
        "sweep",
        &sweep,
        "--out",
        a.to_str().unwrap(),
        "--progress",
        "never",
    ]);
    assert!(out.contains("0 run now"), "{out}");
    assert_eq!(lines(&a), la);
    // Every line carries the record fields the analysis reads.
    let first: serde_json::Value = serde_json::from_str(&la[0]).unwrap();
    for field in [
        "model",
        "rule",
        "variant",
        "length",
        "seed",
        "width",
        "gap",
        "h0",
        "h",
        "outcome",
        "grains_before",
        "discharged",
        "engine",
        "version",
        "scenario_hash",
    ] {
        assert!(first.get(field).is_some(), "missing {field} in {first}");
    }
    // Every task's CPU time on its thread is recorded (for cost estimates): a thread's CPU time cannot
    // exceed the wall time it ran for (up to the clocks' granularity).
    let raw = std::fs::read_to_string(a.join("results.jsonl")).unwrap();
    let mut costed = std::collections::BTreeSet::new();
    for line in raw.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let num = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("no {k} in {v}"));
        let (cpu, wall) = (num("discharge_cpu_s"), num("discharge_wall_s"));
        assert!(
            cpu >= 0.0 && cpu <= wall + 0.01,
            "{cpu} s CPU in {wall} s wall: {v}"
        );
        // The pile's deposition cost is on the lines of the pass that deposited it (not the refinement's).
        if let Some(d) = v.get("deposition_cpu_s") {
            assert!(d.as_f64().unwrap() >= 0.0, "{v}");
            costed.insert((v["model"].to_string(), v["seed"].to_string()));
        }
    }
    assert_eq!(
        costed.len(),
        4,
        "every pile's deposition CPU time is on some line"
    );
    let piles = std::fs::read_to_string(a.join("depositions.jsonl")).unwrap();
    for line in piles.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let cpu = v["cpu_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("no cpu_s in {v}"));
        assert!(
            cpu >= 0.0 && cpu <= v["wall_s"].as_f64().unwrap() + 0.01,
            "{v}"
        );
    }
}

#[test]
fn a_sweep_killed_with_sigkill_and_restarted_ends_with_the_uninterrupted_lines() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), TINY);
    let whole = t.path().join("whole");
    ok(&[
        "sweep",
        &sweep,
        "--out",
        whole.to_str().unwrap(),
        "--jobs",
        "1",
        "--progress",
        "never",
    ]);
    let expected = lines(&whole);

    let killed = t.path().join("killed");
    let results = killed.join("results.jsonl");
    let mut child = Command::new(BIN)
        .args([
            "sweep",
            &sweep,
            "--out",
            killed.to_str().unwrap(),
            "--jobs",
            "1",
            "--progress",
            "never",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill once a few lines are out, well before the end.
    let start = Instant::now();
    loop {
        let n = std::fs::read_to_string(&results).map_or(0, |s| s.lines().count());
        if n >= 3 || start.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let partial = std::fs::read_to_string(&results).unwrap().lines().count();
    assert!(
        partial < expected.len(),
        "killed too late: {partial} of {} lines",
        expected.len()
    );

    ok(&[
        "sweep",
        &sweep,
        "--out",
        killed.to_str().unwrap(),
        "--jobs",
        "1",
        "--progress",
        "never",
    ]);
    assert_eq!(lines(&killed), expected);
}

#[test]
fn a_rerun_keeps_a_pile_that_ended_short_of_equilibrium_and_does_not_deposit_it_again() {
    // A relaxation too short for any pile to settle: every pile ends at its time limit.
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(
        t.path(),
        r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2.0],
            "scenario": {"deposition": {"relax_max_time": 0.05}}}"#,
    );
    let out = t.path().join("out");
    let run = || {
        ok(&[
            "sweep",
            &sweep,
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            "1",
            "--progress",
            "never",
        ])
    };
    run();
    let records = || std::fs::read_to_string(out.join("depositions.jsonl")).unwrap();
    let first = records();
    assert_eq!(first.lines().count(), 1, "{first}");
    assert!(first.contains("\"time_limit\""), "{first}");
    assert!(!out.join("results.jsonl").exists() || lines(&out).is_empty());
    run();
    assert_eq!(records(), first, "the rerun deposited the pile again");
}

/// A pile whose deposition trips the overlap guard (a `fixed` limit of 0.05 substrate radii, which the rain's
/// first landing on the substrate exceeds), a pile whose discharges trip it (0.01 of the smaller radius, which
/// resting contacts already exceed once they move), and the baseline.
const FAILING: &str = r#"{
  "models": ["fixed"],
  "lengths": [10],
  "seeds": [1],
  "widths": [1.5, 3.5],
  "variants": [
    {"name": "deep", "scenario": {"deposition": {"overlap_guard": {"fixed": 0.05}}}},
    {"name": "shallow", "discharge": {"overlap_guard": {"free": 0.01, "fixed": 0.01}}}
  ]
}"#;

#[test]
fn a_failing_pile_or_discharge_is_recorded_and_the_sweep_goes_on() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), FAILING);
    let out = t.path().join("out");
    let run = || {
        ok(&[
            "sweep",
            &sweep,
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            "2",
            "--progress",
            "never",
        ])
    };
    let summary = run();
    assert!(
        summary.contains("failed: 1 pile(s)") && summary.contains("2 discharge(s)"),
        "{summary}"
    );
    // The failed pile: its record names the guard, the step and the pair, and nothing of a pile.
    let piles: Vec<serde_json::Value> = std::fs::read_to_string(out.join("depositions.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(piles.len(), 3);
    let deep = piles.iter().find(|p| p["variant"] == "deep").unwrap();
    assert_eq!(deep["outcome"], "failed", "{deep}");
    assert!(
        deep["h0"].is_null() && deep["grains_in_pile"].is_null(),
        "{deep}"
    );
    let f = &deep["failure"];
    assert_eq!(f["stage"], "deposition");
    let error = f["error"].as_str().unwrap();
    assert!(
        error.starts_with("deposition.overlap_guard.fixed: at step "),
        "{error}"
    );
    let step = f["step"].as_u64().unwrap();
    assert!(error.contains(&format!("at step {step} ")), "{error}");
    let pair: Vec<u64> = f["grains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g.as_u64().unwrap())
        .collect();
    assert_eq!(pair.len(), 2, "{f}");
    assert!(
        error.contains(&format!(
            "free grain {} and fixed grain {}",
            pair[0], pair[1]
        )),
        "{error}"
    );
    for p in piles.iter().filter(|p| p["variant"] != "deep") {
        assert_eq!(p["outcome"], "equilibrium", "{p}");
        assert!(p.get("failure").is_none(), "{p}");
    }
    // Every task has its line: the baseline's results, the failed pile's widths, the failed discharges.
    let all = lines(&out);
    assert_eq!(all.len(), 6, "{all:#?}");
    let by = |variant: &str| -> Vec<serde_json::Value> {
        all.iter()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["variant"] == variant)
            .collect()
    };
    for v in by("") {
        assert!(
            v["outcome"] == "clogged" || v["outcome"] == "emptied",
            "{v}"
        );
        assert!(v["h"].is_number() && v.get("failure").is_none(), "{v}");
    }
    for v in by("deep") {
        assert_eq!(v["outcome"], "failed", "{v}");
        assert_eq!(v["failure"]["stage"], "deposition", "{v}");
        assert_eq!(v["failure"]["error"], f["error"]);
        assert!(v["h0"].is_null() && v["h"].is_null(), "{v}");
    }
    let baseline_h0 = by("")[0]["h0"].clone();
    for v in by("shallow") {
        assert_eq!(v["outcome"], "failed", "{v}");
        assert_eq!(v["failure"]["stage"], "discharge", "{v}");
        let e = v["failure"]["error"].as_str().unwrap();
        assert!(e.starts_with("discharge.overlap_guard."), "{e}");
        // The pile itself is the baseline's (the variant changes only the discharge).
        assert_eq!(v["h0"], baseline_h0, "{v}");
        assert!(v["h"].is_null() && v["grains_before"].is_number(), "{v}");
    }

    // A rerun retries nothing and writes nothing.
    let depositions = std::fs::read_to_string(out.join("depositions.jsonl")).unwrap();
    let again = run();
    assert!(
        again.contains("0 deposited now") && again.contains("0 run now, 6 already done"),
        "{again}"
    );
    assert!(again.contains("failed: 1 pile(s)"), "{again}");
    assert_eq!(lines(&out), all);
    assert_eq!(
        std::fs::read_to_string(out.join("depositions.jsonl")).unwrap(),
        depositions
    );

    // The analysis counts the failures per width and per length, lists them and leaves them out.
    let results = out.join("results.jsonl");
    let json: serde_json::Value =
        serde_json::from_str(&ok(&["analyze", results.to_str().unwrap(), "--json"])).unwrap();
    let length = |label: &str| {
        let m = json["models"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["model"] == label)
            .unwrap_or_else(|| panic!("no {label}"));
        m["lengths"][0].clone()
    };
    let deep = length("fixed:deep");
    assert_eq!(
        (deep["failed"].as_u64(), deep["failed_piles"].as_u64()),
        (Some(2), Some(1))
    );
    assert_eq!(deep["failures"].as_array().unwrap().len(), 1, "{deep}");
    assert!(
        deep["excluded"].as_str().unwrap().contains("failed"),
        "{deep}"
    );
    let shallow = length("fixed:shallow");
    assert_eq!(shallow["failed"].as_u64(), Some(2), "{shallow}");
    assert!(shallow.get("failed_piles").is_none(), "{shallow}");
    for l in [&deep, &shallow] {
        for w in l["widths"].as_array().unwrap() {
            assert_eq!(w["failed"].as_u64(), Some(1), "{w}");
            assert_eq!(
                (w["clogged"].as_u64(), w["emptied"].as_u64()),
                (Some(0), Some(0))
            );
            assert!(w["mean_h"].is_null() && w["p_clog"].is_null(), "{w}");
        }
    }
    let base = length("fixed");
    assert!(base.get("failed").is_none(), "{base}");
    let used: u64 = base["widths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["clogged"].as_u64().unwrap() + w["emptied"].as_u64().unwrap())
        .sum();
    assert_eq!(used, 2);
    let md = ok(&["analyze", results.to_str().unwrap()]);
    assert!(
        md.contains("- failed: seed 1, deposition: deposition.overlap_guard.fixed"),
        "{md}"
    );
    assert!(
        md.contains("- failed: seed 1, w = 1.5, discharge: discharge.overlap_guard."),
        "{md}"
    );
}

/// A pile that goes non-finite in a sweep (the fault injected as in tests/extremes.rs: a checkpoint of the
/// pile's own deposition carrying a load of 1e308, left as the partial checkpoint the sweep resumes) is
/// recorded as failed, naming the step and the grain, its last good state kept; the other pile is discharged.
#[test]
fn a_pile_that_goes_non_finite_is_recorded_with_its_step_and_grain() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(
        t.path(),
        r#"{"models": ["fixed"], "lengths": [10], "seeds": [1, 2], "widths": [1.5]}"#,
    );
    let out = t.path().join("out");
    let (cp, id) = common::overloaded_deposition(granpile::engine::EngineKind::Native);
    let partial = out.join("piles").join("fixed-L10-s1.partial.ckpt");
    std::fs::create_dir_all(partial.parent().unwrap()).unwrap();
    cp.save(&partial).unwrap();
    let summary = ok(&[
        "sweep",
        &sweep,
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
        "--progress",
        "never",
    ]);
    assert!(
        summary.contains("failed: 1 pile(s)") && summary.contains("0 discharge(s)"),
        "{summary}"
    );
    let piles: Vec<serde_json::Value> = std::fs::read_to_string(out.join("depositions.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let one = piles.iter().find(|p| p["seed"] == 1).unwrap();
    assert_eq!(one["outcome"], "failed", "{one}");
    let f = &one["failure"];
    let step = f["step"].as_u64().unwrap();
    let error = f["error"].as_str().unwrap();
    assert!(
        error.starts_with(&format!("non-finite state after step {step} ")),
        "{error}"
    );
    assert!(error.contains(&format!("grain {id} (slot 0)")), "{error}");
    assert_eq!(f["grains"], serde_json::json!([id]));
    // The last good state, where the error says it is.
    assert!(error.contains(&partial.display().to_string()), "{error}");
    let good = granpile::io::checkpoint::Checkpoint::load(&partial).unwrap();
    assert!(good.steps > cp.steps && good.steps < step, "{error}");
    let two = piles.iter().find(|p| p["seed"] == 2).unwrap();
    assert_eq!(two["outcome"], "equilibrium", "{two}");
    let results: Vec<serde_json::Value> = lines(&out)
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(results.len(), 2);
    for r in &results {
        if r["seed"] == 1 {
            assert_eq!(r["outcome"], "failed", "{r}");
            assert_eq!(r["failure"], *f, "{r}");
        } else {
            assert!(r["h"].is_number() && r.get("failure").is_none(), "{r}");
        }
    }
}

#[test]
fn a_dry_run_counts_the_tasks_and_estimates_their_cost_from_measured_ones() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), TINY);
    let dir = |name: &str| t.path().join(name).to_str().unwrap().to_string();
    let dry = |out: &str, extra: &[&str]| {
        let mut args = vec!["sweep", &sweep, "--out", out, "--dry-run"];
        args.extend(extra);
        ok(&args)
    };
    // Nothing measured: counts only. 4 piles × 3 coarse widths; refine span 0.5 at step 0.5 adds at most
    // 3 widths per pile.
    let fresh = dry(&dir("fresh"), &[]);
    assert!(
        fresh.starts_with(
            "piles: 4 (0 done), discharges: 12 at the coarse widths (0 done), at most 12 refined"
        ),
        "{fresh}"
    );
    assert!(fresh.contains("no CPU estimate"), "{fresh}");
    assert!(
        !t.path().join("fresh").join("piles").exists(),
        "a dry run ran something"
    );
    // A finished sweep: everything done, nothing left to cost.
    let done = dir("done");
    ok(&["sweep", &sweep, "--out", &done, "--progress", "never"]);
    let n = lines(Path::new(&done)).len();
    let again = dry(&done, &[]);
    assert!(
        again.starts_with(&format!(
            "piles: 4 (4 done), discharges: 12 at the coarse widths (12 done), at most {} refined",
            12 - (n - 12)
        )),
        "{again}"
    );
    assert!(again.contains("measured, 2 piles"), "{again}");
    // Its task times cost another sweep's piles: the same lengths measured, another scaled from them.
    let other = write_sweep(
        t.path(),
        r#"{"models": ["fixed"], "lengths": [10, 20], "seeds": [1], "widths": [2]}"#,
    );
    let results = format!("{done}/results.jsonl");
    let plan = ok(&[
        "sweep",
        &other,
        "--out",
        &dir("other"),
        "--dry-run",
        "--costs",
        &results,
    ]);
    assert!(plan.contains("fixed L = 10: 1 piles"), "{plan}");
    assert!(plan.contains("fixed L = 20: 1 piles"), "{plan}");
    assert!(plan.contains("scaled from L = 10 as L^2.5"), "{plan}");
    assert!(
        plan.contains("estimated CPU time of what remains: "),
        "{plan}"
    );
}

#[test]
fn the_union_of_shards_is_the_whole_sweep() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), TINY);
    let whole = t.path().join("whole");
    ok(&[
        "sweep",
        &sweep,
        "--out",
        whole.to_str().unwrap(),
        "--progress",
        "never",
    ]);
    let sharded = t.path().join("sharded");
    let dir = sharded.to_str().unwrap();
    // Shards in any order; the refinement of a group needs every shard's coarse lines, so a second
    // round (as the Slurm script does) completes it.
    for _round in 0..2 {
        for k in ["2/3", "0/3", "1/3"] {
            ok(&[
                "sweep",
                &sweep,
                "--out",
                dir,
                "--shard",
                k,
                "--progress",
                "never",
            ]);
        }
    }
    let merged = ok(&["sweep", &sweep, "--out", dir, "--merge"]);
    assert!(merged.contains("merged"), "{merged}");
    assert_eq!(lines(&sharded), lines(&whole));
}

#[test]
fn bad_sweep_files_are_refused_naming_the_field() {
    let t = tempfile::tempdir().unwrap();
    let cases: &[(&str, &str, &str)] = &[
        (
            r#"{"models": [], "lengths": [10], "seeds": [1], "widths": [2]}"#,
            "models",
            "at least one",
        ),
        (
            r#"{"models": ["stiff"], "lengths": [10], "seeds": [1], "widths": [2]}"#,
            "models[0]",
            "unknown variant",
        ),
        (
            r#"{"models": ["none"], "lengths": [-1], "seeds": [1], "widths": [2]}"#,
            "lengths[0]",
            "> 0",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": {"from": 3, "to": 1, "step": 1}}"#,
            "widths.to",
            "≥ widths.from",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "refine": {"step": 0, "span": 1}}"#,
            "refine.step",
            "> 0",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "colour": 1}"#,
            "colour",
            "unknown field `colour`",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "variants": [{"name": "a b"}]}"#,
            "variants[0].name",
            "letters",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "variants": [{"name": "soft", "scenario": {"laws": {"normal": {"k_n": 0}}}}]}"#,
            "variants[0]",
            "k_n",
        ),
        // The discharge settings are checked before anything runs, too.
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "discharge": {"max_time": -1}}"#,
            "discharge.max_time",
            "> 0",
        ),
        (
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2], "variants": [{"name": "v", "discharge": {"overlap_guard": {"free": 0}}}]}"#,
            "variants[0]: discharge.overlap_guard.free",
            "> 0",
        ),
    ];
    for (i, (text, field, needle)) in cases.iter().enumerate() {
        let p = t.path().join(format!("bad{i}.json"));
        std::fs::write(&p, text).unwrap();
        let o = granpile(&[
            "sweep",
            p.to_str().unwrap(),
            "--out",
            t.path().join("o").to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "case {i}: {stderr}");
        let expect = format!("error: {}: {field}", p.display());
        assert!(
            stderr.starts_with(&expect),
            "case {i}: expected `{expect}…`, got: {stderr}"
        );
        assert!(
            stderr.contains(needle),
            "case {i}: expected {needle:?} in: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            !t.path().join("o").join("piles").exists(),
            "case {i}: something ran"
        );
    }
    let o = granpile(&["sweep", "x.json", "--shard", "3/3"]);
    assert_eq!(o.status.code(), Some(2));
}

/// A real single-node Slurm runs the sweep as a job array, then merges it (`.ci/slurm-up` starts one).
#[test]
#[ignore = "needs a local Slurm: run `bash .ci/slurm-up`, then `cargo test --release --test sweep -- --ignored`"]
fn a_slurm_job_array_runs_the_sweep_and_its_merge_equals_the_local_run() {
    assert!(
        Command::new("sinfo")
            .output()
            .is_ok_and(|o| o.status.success()),
        "sinfo fails: no Slurm controller is running (bash .ci/slurm-up)"
    );
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), TINY);
    let local = t.path().join("local");
    ok(&[
        "sweep",
        &sweep,
        "--out",
        local.to_str().unwrap(),
        "--progress",
        "never",
    ]);
    let cluster = t.path().join("cluster");
    let out = ok(&[
        "sweep",
        &sweep,
        "--out",
        cluster.to_str().unwrap(),
        "--emit-slurm",
        "3",
    ]);
    assert!(out.contains("submit.sh"), "{out}");
    let submit = cluster.join("slurm/submit.sh");
    let o = Command::new("bash").arg(&submit).output().unwrap();
    assert!(
        o.status.success(),
        "submit: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let merge_job = String::from_utf8_lossy(&o.stdout).trim().to_string();
    // Wait for the merge job to leave the queue.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(300) {
        let q = Command::new("squeue")
            .args(["-h", "-j", &merge_job])
            .output()
            .unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    assert_eq!(
        lines(&cluster),
        lines(&local),
        "the merged array equals the local run"
    );
}
