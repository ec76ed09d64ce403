//! SIGINT and SIGTERM through the real binary: a deposition stops at the next step with exit code 130, a
//! message naming the checkpoint and the command that continues it, and `deposit --resume` gives the pile of
//! an uninterrupted run bit for bit; a sweep keeps whole lines and resumes its piles; a discharge and a run
//! stop and say what they kept. Every signal is sent once the run is known to be under way (its first
//! periodic checkpoint or progress line), and every test asserts that the run really was interrupted.
#![cfg(unix)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use granpile::io::checkpoint::Checkpoint;
use granpile::protocol::deposit::progress_of;
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn spawn(args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill(2) on our own child's pid has no memory effects.
    let r = unsafe { libc::kill(child.id() as libc::pid_t, sig) };
    assert_eq!(r, 0, "kill failed");
}

/// Waits until `ready()` or the child exits (then `false`); panics after a minute.
fn wait_for(child: &mut Child, mut ready: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    loop {
        if ready() {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "timed out");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn ok(args: &[&str]) -> String {
    let o = Command::new(BIN).args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", text(&o.stderr));
    text(&o.stdout)
}

/// A deposition scenario of length `l` that writes a checkpoint every 2 time units.
fn scenario(dir: &Path, l: u32) -> PathBuf {
    let path = dir.join(format!("dep-L{l}.json"));
    std::fs::write(
        &path,
        format!(
            r#"{{"description": "SIGINT test", "deposition": {{"length": {l}, "checkpoint_every": 2}},
                "laws": {{"rolling": {{"model": "fixed"}}}}, "engine": "native", "seed": 2}}"#
        ),
    )
    .unwrap();
    path
}

/// Starts a deposition, sends SIGINT once its first periodic checkpoint is on disk, and returns its output;
/// `None` if it finished before the signal.
fn interrupted_deposit(scenario: &Path, ckpt: &Path) -> Option<Output> {
    let mut child = spawn(&[
        "deposit",
        "--scenario",
        p(scenario),
        "--out",
        p(ckpt),
        "--json",
        "--progress",
        "never",
    ]);
    if !wait_for(&mut child, || ckpt.exists()) {
        let _ = child.wait_with_output();
        return None;
    }
    signal(&child, libc::SIGINT);
    let out = child.wait_with_output().unwrap();
    (out.status.code() != Some(0)).then_some(out)
}

fn report(stdout: &str) -> Value {
    assert_eq!(stdout.lines().count(), 1, "one JSON object: {stdout}");
    serde_json::from_str(stdout).unwrap()
}

#[test]
fn an_interrupted_deposition_resumes_to_the_uninterrupted_pile_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    // Larger piles take longer: if one finished before the signal, try the next.
    let (l, out) = [20, 30, 50]
        .into_iter()
        .find_map(|l| {
            let ckpt = dir.path().join(format!("i-L{l}.ckpt"));
            interrupted_deposit(&scenario(dir.path(), l), &ckpt).map(|o| (l, o))
        })
        .expect("no deposition could be interrupted before its end");
    let ckpt = dir.path().join(format!("i-L{l}.ckpt"));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        out.stdout.is_empty(),
        "an interrupted deposit printed a report"
    );
    assert!(
        stderr.starts_with("interrupted: the deposition stopped at step "),
        "{stderr}"
    );
    for needle in [
        format!("checkpoint written to {}", ckpt.display()),
        format!(
            "continue with `granpile deposit --resume {}`",
            ckpt.display()
        ),
    ] {
        assert!(stderr.contains(&needle), "expected {needle:?} in {stderr}");
    }
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    // Really mid-way: the checkpoint holds an unfinished deposition.
    let cp = Checkpoint::load(&ckpt).unwrap();
    assert!(progress_of(&cp).unwrap().report.is_none());

    // An unfinished pile cannot be discharged; the refusal names the command that finishes it.
    let o = Command::new(BIN)
        .args(["discharge", p(&ckpt), "--width", "2"])
        .output()
        .unwrap();
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("unfinished") && e.contains(&format!("granpile deposit --resume {}", p(&ckpt))),
        "{e}"
    );

    let resumed = report(&ok(&[
        "deposit",
        "--resume",
        p(&ckpt),
        "--json",
        "--progress",
        "never",
    ]));
    let straight_ckpt = dir.path().join("u.ckpt");
    let straight = report(&ok(&[
        "deposit",
        "--scenario",
        p(&scenario(dir.path(), l)),
        "--out",
        p(&straight_ckpt),
        "--json",
        "--quiet",
    ]));
    assert!(cp.time < straight["simulated_time"].as_f64().unwrap());
    for key in [
        "state_hash",
        "steps",
        "rows",
        "released",
        "removed",
        "pile_counts",
        "h0",
        "simulated_time",
        "max_overlap",
        "outcome",
    ] {
        assert_eq!(resumed[key], straight[key], "{key}");
    }
    let (a, b) = (
        Checkpoint::load(&ckpt).unwrap(),
        Checkpoint::load(&straight_ckpt).unwrap(),
    );
    assert_eq!(a.grains.state_hash_hex(), b.grains.state_hash_hex());
    assert_eq!(a.steps, b.steps);

    // A finished checkpoint has nothing to resume.
    let o = Command::new(BIN)
        .args(["deposit", "--resume", p(&straight_ckpt)])
        .output()
        .unwrap();
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.starts_with("error: --resume: ")
            && e.contains("finished deposition")
            && e.contains("nothing to resume"),
        "{e}"
    );
}

/// The results of a sweep folder, sorted, without the wall times.
fn results(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("results.jsonl")).unwrap();
    assert!(text.is_empty() || text.ends_with('\n'), "a torn last line");
    let mut v: Vec<Value> = text
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).expect("every line is whole JSON");
            // Wall and CPU times differ between runs; everything else must not.
            granpile::study::sweep::strip_times(&v)
        })
        .collect();
    v.sort_by_key(|v| v.to_string());
    v
}

fn partials(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir.join("piles"))
        .map(|d| {
            d.map(|e| e.unwrap().path())
                .filter(|p| p.to_string_lossy().ends_with(".partial.ckpt"))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn an_interrupted_sweep_keeps_whole_lines_and_resumes_its_piles() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sweep.json");
    std::fs::write(
        &file,
        r#"{"models": ["fixed"], "lengths": [20], "seeds": [1, 2], "widths": [1.5, 3],
            "scenario": {"deposition": {"checkpoint_every": 2}}}"#,
    )
    .unwrap();
    let straight = dir.path().join("straight");
    let args = |out: &Path| {
        vec![
            "sweep".to_string(),
            p(&file).to_string(),
            "--out".into(),
            p(out).to_string(),
            "--jobs".into(),
            "1".into(),
            "--quiet".into(),
        ]
    };
    let o = Command::new(BIN).args(args(&straight)).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));

    let cut = dir.path().join("cut");
    let a = args(&cut);
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let mut child = spawn(&a);
    assert!(
        wait_for(&mut child, || !partials(&cut).is_empty()),
        "the sweep ended before its first pile's first checkpoint"
    );
    signal(&child, libc::SIGINT);
    let out = child.wait_with_output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.starts_with("interrupted: the sweep stopped: ")
            && stderr.contains(&format!(
                "continue with `granpile sweep {} --out {}`",
                p(&file),
                p(&cut)
            )),
        "{stderr}"
    );
    assert!(text(&out.stdout).contains("interrupted: rerun the same command"));
    assert!(
        !partials(&cut).is_empty(),
        "the cut pile left no checkpoint"
    );
    let before = results(&cut);
    assert!(before.len() < 4, "nothing was left to do");

    let o = Command::new(BIN).args(args(&cut)).output().unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        partials(&cut).is_empty(),
        "a partial checkpoint outlived its pile"
    );
    assert_eq!(results(&cut), results(&straight));
    assert_eq!(results(&straight).len(), 4);
}

/// Starts `args` with `--progress always` and sends `sig` at its first progress line.
fn interrupted_at_first_progress_line(args: &[&str], sig: libc::c_int) -> Output {
    let mut a = args.to_vec();
    a.extend(["--progress", "always"]);
    let mut child = spawn(&a);
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let first = lines.next().expect("a progress line").unwrap();
    signal(&child, sig);
    let rest: Vec<String> = lines.map(Result::unwrap).collect();
    let mut out = child.wait_with_output().unwrap();
    out.stderr = format!("{first}\n{}", rest.join("\n")).into_bytes();
    out
}

#[test]
fn a_discharge_stops_on_sigterm_and_writes_nothing_for_the_cut_width() {
    discharge_stops_on_sigterm("1");
}

#[test]
fn a_discharge_of_two_widths_at_once_stops_on_sigterm_and_writes_nothing_for_either() {
    discharge_stops_on_sigterm("2");
}

/// A discharge of seven widths, `jobs` at once, stopped by SIGTERM at its first progress line.
fn discharge_stops_on_sigterm(jobs: &str) {
    let dir = tempfile::tempdir().unwrap();
    let pile = dir.path().join("pile.ckpt");
    ok(&[
        "deposit",
        "--model",
        "fixed",
        "--length",
        "20",
        "--seed",
        "2",
        "--out",
        p(&pile),
        "--quiet",
    ]);
    let keep = dir.path().join("kept");
    let out = interrupted_at_first_progress_line(
        &[
            "discharge",
            p(&pile),
            "--width",
            "1,1.5,2,2.5,3,3.5,4",
            "--jobs",
            jobs,
            "--keep",
            p(&keep),
        ],
        libc::SIGTERM,
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    let last = stderr.lines().last().unwrap();
    // One width at a time (`--jobs 1`) the message names the width cut; with two at once, both.
    let cut = if jobs == "1" {
        last.starts_with("interrupted: the discharge stopped ")
            && last.contains("nothing written for it")
    } else {
        last.starts_with("interrupted: the discharges stopped (w = ")
            && last.contains("nothing written for them")
    };
    assert!(
        cut && last.contains("run the remaining widths again"),
        "{stderr}"
    );
    // The widths finished before the cut are in the table and kept; none after it.
    let table = text(&out.stdout);
    let kept = std::fs::read_dir(&keep).map_or(0, |d| d.count());
    assert_eq!(table.lines().count().saturating_sub(2), kept, "{table}");
    assert!(kept < 7);
}

#[test]
fn a_run_stops_on_sigint_and_says_nothing_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("long.json");
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/small-heap.json"),
    )
    .unwrap();
    let mut v: Value = serde_json::from_str(&base).unwrap();
    v["duration"] = 1e6.into();
    std::fs::write(&scenario, v.to_string()).unwrap();
    let out_dir = dir.path().join("out");
    let out = interrupted_at_first_progress_line(
        &["run", p(&scenario), "--out", p(&out_dir)],
        libc::SIGINT,
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.lines().next().unwrap().starts_with("run: steps "),
        "{stderr}"
    );
    let last = stderr.lines().last().unwrap();
    assert!(
        last.starts_with("interrupted: the run stopped at step ")
            && last.contains("no outputs written"),
        "{stderr}"
    );
    assert!(!out_dir.join("summary.json").exists());
}
