//! `granpile sweep` through the real binary: a killed and restarted sweep ends with exactly the lines of an
//! uninterrupted one, the union of shards equals the whole sweep, the thread count does not change a line,
//! bad sweep files are refused naming the field, and (opt-in, with a local Slurm) a job array runs it.
//!
//! Piles are L = 10 d (a fraction of a second each) so the file stays fast.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use granpile::study::sweep::canonical_lines;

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
