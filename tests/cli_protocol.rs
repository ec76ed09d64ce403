//! The protocol and output commands through the real binary: `deposit`, `discharge`, `render`, `export`, and
//! their refusals (exit code 2, one `error: <field>: …` line, never a panic).
//!
//! Piles are L = 12 d with the native engine (release line at L, about 0.3 s each) so the file stays fast.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

fn granpile<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

/// Runs and expects success; returns stdout.
fn ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> String {
    let o = granpile(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    String::from_utf8(o.stdout).unwrap()
}

/// Runs and expects a refusal: exit 2, stderr starting with `error: <prefix>`, containing `needles`, no panic.
fn refused<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(
    args: &[S],
    prefix: &str,
    needles: &[&str],
) {
    let o = granpile(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(
        stderr.starts_with(&format!("error: {prefix}")),
        "{args:?}: expected `error: {prefix}…`, got: {stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: expected {n:?} in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!stderr.contains("RUST_BACKTRACE"), "{stderr}");
    assert!(o.stdout.is_empty(), "a refusal printed a result");
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The `deposit` of the shared pile: fixed model, L = 12, seed 1, native.
const DEPOSIT_PILE: [&str; 9] = [
    "deposit", "--model", "fixed", "--length", "12", "--seed", "1", "--engine", "native",
];

/// One deposited pile ([`DEPOSIT_PILE`]), shared by the tests of this file.
struct Pile {
    _dir: tempfile::TempDir,
    ckpt: PathBuf,
    picture: PathBuf,
    report: Value,
}

fn pile() -> &'static Pile {
    static PILE: OnceLock<Pile> = OnceLock::new();
    PILE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let ckpt = dir.path().join("piles").join("pile.ckpt");
        let picture = dir.path().join("pile.png");
        let out = ok(&[
            &DEPOSIT_PILE[..],
            &[
                "--out",
                p(&ckpt),
                "--picture",
                p(&picture),
                "--json",
                "--quiet",
            ],
        ]
        .concat());
        assert_eq!(out.lines().count(), 1, "exactly one JSON object: {out}");
        let report: Value = serde_json::from_str(&out).unwrap();
        Pile {
            _dir: dir,
            ckpt,
            picture,
            report,
        }
    })
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path)
        .unwrap()
        .starts_with(b"\x89PNG\r\n\x1a\n")
}

fn is_svg(path: &Path) -> bool {
    let text = std::fs::read_to_string(path).unwrap();
    text.trim_start().starts_with("<svg") && text.trim_end().ends_with("</svg>")
}

/// A run's final_state.json: a few grains dropped onto a short substrate (fast).
fn run_final_state(dir: &Path) -> PathBuf {
    let scenario = dir.join("drop.json");
    std::fs::write(
        &scenario,
        r#"{
          "name": "drop", "engine": "native", "duration": 2.0,
          "grains": { "list": [ { "x": -1, "y": 1.5, "d": 1 }, { "x": 0.2, "y": 1.5, "d": 0.95 },
                                { "x": 1.4, "y": 1.5, "d": 1.05 } ] },
          "substrate": { "length": 6.0, "diameter": 0.1 },
          "outputs": { "series_every": 100 }
        }"#,
    )
    .unwrap();
    let out = dir.join("drop");
    ok(&["run", p(&scenario), "--quiet", "--out", p(&out)]);
    out.join("final_state.json")
}

#[test]
fn deposit_writes_the_checkpoint_and_one_json_report() {
    let pile = pile();
    let r = &pile.report;
    for key in [
        "outcome",
        "length",
        "engine",
        "seed",
        "dt",
        "grains_in_pile",
        "free_grains",
        "h0",
        "surface",
        "equilibrium",
        "simulated_time",
        "wall_time_s",
        "pile_counts",
    ] {
        assert!(r.get(key).is_some(), "{key} missing from {r}");
    }
    assert_eq!(r["outcome"], "equilibrium");
    assert_eq!(r["length"], 12.0);
    assert_eq!(r["seed"], 1);
    assert_eq!(r["engine"], "native");
    assert_eq!(r["equilibrium"]["holds"], true);
    assert!(r["grains_in_pile"].as_u64().unwrap() > 0);
    assert_eq!(r["grains_in_pile"], r["free_grains"]);
    assert!(num(r, "h0") > 1.0, "{r}");
    // The checkpoint is complete (magic line) and no temporary file is left beside it.
    let bytes = std::fs::read(&pile.ckpt).unwrap();
    assert!(bytes.starts_with(b"granpile checkpoint\nformat 1\n"));
    for e in std::fs::read_dir(pile.ckpt.parent().unwrap()).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "left over: {name}");
    }
    assert!(is_png(&pile.picture));
}

#[test]
fn deposit_prints_a_human_summary() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("p.ckpt");
    let svg = dir.path().join("p.svg");
    let text = ok(&[
        "deposit",
        "--model",
        "none",
        "--length",
        "12",
        "--seed",
        "2",
        "--out",
        p(&ckpt),
        "--picture",
        p(&svg),
        "--quiet",
    ]);
    for needle in [
        "outcome: equilibrium",
        "grains in the pile",
        "h0 = ",
        "free-surface angle",
        "simulated",
        "s wall",
        "equilibrium criteria: KE/grain",
        "no rolling resistance",
        "native engine",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
    assert!(ckpt.exists());
    assert!(is_svg(&svg));
}

/// Flags given explicitly override the scenario file: a file that says L = 14, seed 3, no rolling
/// resistance, rapier, overridden to the shared pile's settings, deposits the same pile bit for bit.
#[test]
fn flags_override_the_scenario_file() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("dep.json");
    std::fs::write(
        &scenario,
        r#"{"deposition": {"length": 14}, "laws": {"rolling": {"model": "none"}}, "engine": "rapier", "seed": 3}"#,
    )
    .unwrap();
    let ckpt = dir.path().join("p.ckpt");
    let out = ok(&[
        "deposit",
        "--scenario",
        p(&scenario),
        "--model",
        "fixed",
        "--length",
        "12",
        "--seed",
        "1",
        "--engine",
        "native",
        "--out",
        p(&ckpt),
        "--json",
        "--quiet",
    ]);
    let r: Value = serde_json::from_str(&out).unwrap();
    for key in [
        "length",
        "seed",
        "engine",
        "steps",
        "h0",
        "grains_in_pile",
        "pile_counts",
    ] {
        assert_eq!(r[key], pile.report[key], "{key}");
    }
    // Without the overrides the file's own values hold.
    let own = dir.path().join("own.ckpt");
    let grown: Value = serde_json::from_str(&ok(&[
        "deposit",
        "--scenario",
        p(&scenario),
        "--engine",
        "native",
        "--out",
        p(&own),
        "--json",
        "--quiet",
    ]))
    .unwrap();
    assert_eq!(grown["length"], 14.0);
    assert_eq!(grown["seed"], 3);
}

/// A deposition that reaches its time limit still writes its checkpoint, exits 0 and says so; the pile is
/// then refused by `discharge`.
#[test]
fn a_time_limit_is_reported_and_the_pile_refused_for_discharge() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("short.json");
    std::fs::write(
        &scenario,
        r#"{"deposition": {"length": 12, "relax_max_time": 0.5}, "engine": "native", "seed": 1}"#,
    )
    .unwrap();
    let ckpt = dir.path().join("short.ckpt");
    let o = granpile(&[
        "deposit",
        "--scenario",
        p(&scenario),
        "--out",
        p(&ckpt),
        "--json",
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.starts_with("warning: ") && stderr.contains("time limit"),
        "{stderr}"
    );
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["outcome"], "time_limit");
    assert_eq!(r["time_limit_phase"], "relax");
    assert_eq!(r["equilibrium"]["holds"], false);
    assert!(ckpt.exists());
    refused(
        &["discharge", p(&ckpt), "--width", "2", "--quiet"],
        &format!("checkpoint {}: ", p(&ckpt)),
        &["not at equilibrium"],
    );
}

/// `--checks DIR`: one JSON line per equilibrium check, every `check_every` steps in order, with the grains
/// out so far; the last line is the result's `equilibrium` and grain counts; a plot beside it. A file where
/// the folder goes is refused before any work.
#[test]
fn discharge_writes_every_equilibrium_check() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let checks = dir.path().join("checks");
    let out = ok(&[
        "discharge",
        p(&pile.ckpt),
        "--width",
        "1,4",
        "--json",
        "--quiet",
        "--checks",
        p(&checks),
    ]);
    let v: Value = serde_json::from_str(&out).unwrap();
    for r in v.as_array().unwrap() {
        let w = num(r, "width");
        let text = std::fs::read_to_string(checks.join(format!("w{w}.jsonl"))).unwrap();
        let lines: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        // MODEL §5.3's cadence: a check every `check_every` steps, the last one ending the run.
        let every = r["steps"].as_u64().unwrap() / lines.len() as u64;
        assert_eq!(
            every * lines.len() as u64,
            r["steps"].as_u64().unwrap(),
            "{w}"
        );
        let dt = num(r, "simulated_time") / r["steps"].as_u64().unwrap() as f64;
        for (k, c) in lines.iter().enumerate() {
            let t = (k + 1) as f64 * every as f64 * dt;
            assert!((num(c, "t") - t).abs() < 1e-6 * t, "{w}: check {k} at {c}");
        }
        let counts = |c: &Value| {
            (
                c["discharged"].as_u64().unwrap(),
                c["fell_off_ends"].as_u64().unwrap(),
            )
        };
        assert!(
            lines.windows(2).all(|p| counts(&p[0]) <= counts(&p[1])),
            "{w}"
        );
        let last = lines.last().unwrap();
        assert_eq!(last["equilibrium"], r["equilibrium"], "{w}");
        assert_eq!(last["discharged"], r["discharged"], "{w}");
        assert_eq!(last["fell_off_ends"], r["fell_off_ends"], "{w}");
        assert!(is_png(&checks.join(format!("w{w}.png"))), "{w}");
    }
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    refused(
        &[
            "discharge",
            p(&pile.ckpt),
            "--width",
            "1",
            "--checks",
            p(&file),
        ],
        "--checks",
        &["is a file; give a folder"],
    );
}

#[test]
fn discharge_runs_every_width_on_a_fresh_copy_of_the_pile() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let keep = dir.path().join("kept");
    let out = ok(&[
        "discharge",
        p(&pile.ckpt),
        "--width",
        "1",
        "--width",
        "4",
        "--json",
        "--quiet",
        "--keep",
        p(&keep),
    ]);
    assert_eq!(out.lines().count(), 1, "exactly one JSON array: {out}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let results = v.as_array().unwrap();
    assert_eq!(results.len(), 2);
    for (r, w) in results.iter().zip([1.0, 4.0]) {
        for key in [
            "width",
            "gap",
            "h0",
            "h",
            "outcome",
            "discharged",
            "simulated_time",
            "flow_time",
            "equilibrium",
        ] {
            assert!(r.get(key).is_some(), "{key} missing from {r}");
        }
        assert_eq!(num(r, "width"), w);
        // On the lattice of gaps (multiples of 2 d_s) the gap is the width.
        assert!((num(r, "gap") - w).abs() < 1e-9, "{r}");
        // h0 is the deposited pile's, bit for bit.
        assert_eq!(num(r, "h0").to_bits(), num(&pile.report, "h0").to_bits());
        assert!(keep.join(format!("w{w}.ckpt")).exists());
    }
    assert_eq!(results[0]["outcome"], "clogged", "{}", results[0]);
    assert!(num(&results[0], "h") > 0.0);
    // The second width ran on the recorded pile, not on what the first left: alone it gives the same.
    let alone: Value = serde_json::from_str(&ok(&[
        "discharge",
        p(&pile.ckpt),
        "--width",
        "4",
        "--json",
        "--quiet",
    ]))
    .unwrap();
    for key in ["h", "outcome", "discharged", "steps", "grains_after"] {
        assert_eq!(alone[0][key], results[1][key], "{key}");
    }
    // The kept piles are states `render` and `export` read.
    let png = dir.path().join("kept.png");
    ok(&[
        "render",
        p(&pile.ckpt),
        p(&keep.join("w1.ckpt")),
        p(&keep.join("w4.ckpt")),
        "--out",
        p(&png),
    ]);
    assert!(is_png(&png));
}

/// `--jobs N` runs N widths at once, each on its own copy of the pile: every result (but the wall times) and
/// every kept pile is that of the widths run one after another, and the array keeps the order given.
#[test]
fn discharge_runs_widths_at_once_with_the_results_of_one_after_another() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let run = |jobs: &str| {
        let keep = dir.path().join(format!("kept{jobs}"));
        let out = ok(&[
            "discharge",
            p(&pile.ckpt),
            "--width",
            "4,1,3,2",
            "--jobs",
            jobs,
            "--json",
            "--quiet",
            "--keep",
            p(&keep),
        ]);
        let mut v: Value = serde_json::from_str(&out).unwrap();
        for r in v.as_array_mut().unwrap() {
            let r = r.as_object_mut().unwrap();
            assert!(r.remove("wall_time_s").is_some(), "{r:?}");
        }
        (v, keep)
    };
    let (one, kept_one) = run("1");
    let (three, kept_three) = run("3");
    assert_eq!(one, three);
    let widths: Vec<f64> = one
        .as_array()
        .unwrap()
        .iter()
        .map(|r| num(r, "width"))
        .collect();
    assert_eq!(widths, [4.0, 1.0, 3.0, 2.0]);
    for w in ["4", "1", "3", "2"] {
        let name = format!("w{w}.ckpt");
        // The checkpoint's payload (after its three header lines), less the discharge's wall time.
        let payload = |dir: &Path| {
            let text = std::fs::read_to_string(dir.join(&name)).unwrap();
            let mut v: Value = serde_json::from_str(text.splitn(4, '\n').nth(3).unwrap()).unwrap();
            let record = v["protocol"]["discharge"].as_object_mut().unwrap();
            assert!(record.remove("wall_time_s").is_some());
            v
        };
        assert!(payload(&kept_one) == payload(&kept_three), "{name}");
    }
    refused(
        &["discharge", p(&pile.ckpt), "--width", "1,2", "--jobs", "0"],
        "--jobs",
        &["whole number"],
    );
}

#[test]
fn discharge_prints_a_table() {
    let text = ok(&["discharge", p(&pile().ckpt), "--width", "1,2", "--quiet"]);
    assert!(text.contains("h0 = ") && text.contains("outcome"), "{text}");
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("clogged") || l.contains("emptied") || l.contains("time_limit"))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
}

/// Issue #6: a hard impact (two grains meeting at 50 √(gd)) stops `run` with a user error naming the guard's
/// field and the grains; the deposit and discharge reports name their deepest contacts and every report
/// carries the state's fingerprint.
#[test]
fn a_hard_impact_is_refused_and_reports_carry_overlaps_and_hashes() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("impact.json");
    std::fs::write(
        &scenario,
        r#"{"name": "impact", "engine": "native", "gravity": [0, 0], "duration": 0.2,
            "grains": {"list": [{"x": -0.6, "y": 0, "d": 1, "vx": 25}, {"x": 0.6, "y": 0, "d": 1, "vx": -25}]}}"#,
    )
    .unwrap();
    refused(
        &[
            "run",
            p(&scenario),
            "--quiet",
            "--out",
            p(&dir.path().join("impact")),
        ],
        "overlap_guard.free",
        &["grains 0 and 1", "of the smaller radius", "laws.normal.k_n"],
    );

    let r = &pile().report;
    assert_eq!(r["state_hash"].as_str().unwrap().len(), 16, "{r}");
    for kind in ["free", "fixed"] {
        let c = &r["max_overlap"][kind];
        assert!(num(c, "overlap") > 0.0 && num(c, "fraction") > 0.0, "{r}");
        assert_eq!(c["grains"].as_array().unwrap().len(), 2);
    }
    let d: Value = serde_json::from_str(&ok(&[
        "discharge",
        p(&pile().ckpt),
        "--width",
        "1",
        "--json",
        "--quiet",
    ]))
    .unwrap();
    assert_eq!(d[0]["state_hash"].as_str().unwrap().len(), 16, "{d}");
    assert!(d[0]["max_overlap"].get("free").is_some(), "{d}");

    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(run_final_state(dir.path()).with_file_name("summary.json"))
            .unwrap(),
    )
    .unwrap();
    let hash = summary["state_hash"].as_str().unwrap();
    assert!(
        hash.len() == 16 && hash.chars().all(|c| c.is_ascii_hexdigit()),
        "{summary}"
    );
}

#[test]
fn render_draws_checkpoints_and_final_states() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let fin = run_final_state(dir.path());
    for (state, name) in [(&pile.ckpt, "ckpt"), (&fin, "final")] {
        let png = dir.path().join(format!("{name}.png"));
        let svg = dir.path().join(format!("{name}.svg"));
        ok(&["render", p(state), "--out", p(&png), "--by", "contacts"]);
        ok(&[
            "render",
            p(state),
            "--out",
            p(&svg),
            "--by",
            "force",
            "--ticks",
            "--px",
            "800",
            "--title",
            "a pile",
        ]);
        assert!(is_png(&png), "{name}");
        assert!(is_svg(&svg), "{name}");
        assert!(std::fs::read_to_string(&svg).unwrap().contains("a pile"));
    }
    // Several states in one picture, labelled by hand or by default (file stem, a run's folder name).
    let both = dir.path().join("both.svg");
    ok(&[
        "render",
        p(&pile.ckpt),
        p(&fin),
        "--out",
        p(&both),
        "--label",
        "deposited",
        "--label",
        "dropped",
    ]);
    let text = std::fs::read_to_string(&both).unwrap();
    assert!(is_svg(&both) && text.contains("deposited") && text.contains("dropped"));
    let defaults = dir.path().join("defaults.svg");
    ok(&["render", p(&pile.ckpt), p(&fin), "--out", p(&defaults)]);
    let text = std::fs::read_to_string(&defaults).unwrap();
    assert!(
        text.contains("pile") && text.contains("drop"),
        "default labels"
    );
}

#[test]
fn export_writes_all_three_formats() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let fin = run_final_state(dir.path());
    let free = pile.report["free_grains"].as_u64().unwrap() as usize;
    // The L = 12 substrate has 120 disks.
    let total = free + 120;
    for (state, grains) in [(&pile.ckpt, total), (&fin, 3 + 60)] {
        let vtk = dir.path().join("s.vtk");
        let lmp = dir.path().join("s.data");
        let csv = dir.path().join("s.csv");
        ok(&["export", p(state), "--format", "vtk", "--out", p(&vtk)]);
        ok(&["export", p(state), "--format", "lammps", "--out", p(&lmp)]);
        ok(&["export", p(state), "--format", "csv", "--out", p(&csv)]);
        let vtk = std::fs::read_to_string(&vtk).unwrap();
        assert!(vtk.starts_with("# vtk DataFile"));
        assert!(
            vtk.contains(&format!("POINTS {grains} double")),
            "{vtk:.300}"
        );
        let lmp = std::fs::read_to_string(&lmp).unwrap();
        assert!(lmp.contains(&format!("\n{grains} atoms\n")), "{lmp:.600}");
        let csv = std::fs::read_to_string(&csv).unwrap();
        let mut lines = csv.lines();
        assert!(lines.next().unwrap().starts_with("id,fixed,x,y,radius"));
        assert_eq!(lines.count(), grains);
    }
}

/// A copy of the shared checkpoint with one payload byte flipped.
fn corrupted(dir: &Path) -> PathBuf {
    let mut bytes = std::fs::read(&pile().ckpt).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x01;
    let path = dir.join("bad.ckpt");
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn a_corrupted_checkpoint_is_refused_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let bad = corrupted(dir.path());
    let png = dir.path().join("x.png");
    let csv = dir.path().join("x.csv");
    refused(
        &["discharge", p(&bad), "--width", "2", "--quiet"],
        "checkpoint ",
        &["bad.ckpt", "checksum mismatch", "corrupted"],
    );
    refused(
        &["render", p(&bad), "--out", p(&png)],
        "checkpoint ",
        &["corrupted"],
    );
    refused(
        &["export", p(&bad), "--format", "csv", "--out", p(&csv)],
        "checkpoint ",
        &["corrupted"],
    );
    assert!(!png.exists() && !csv.exists());
}

#[test]
fn bad_widths_are_refused_naming_the_flag() {
    let ckpt = p(&pile().ckpt);
    for w in ["0", "-1", "NaN", "inf"] {
        refused(
            &["discharge", ckpt, "--width", w, "--quiet"],
            "--width: ",
            &["finite number > 0"],
        );
    }
    // Wider than the 12 d substrate allows (the outermost disks' inner rims are 11.8 d apart).
    refused(
        &["discharge", ckpt, "--width", "12", "--quiet"],
        "--width: ",
        &["widest orifice", "11.8"],
    );
    // A bad width anywhere in the list stops everything before the first discharge runs.
    refused(
        &["discharge", ckpt, "--width", "1", "--width", "0", "--quiet"],
        "--width: ",
        &[],
    );
    refused(
        &["discharge", ckpt, "--width", "2,2", "--quiet"],
        "--width: ",
        &["twice"],
    );
}

#[test]
fn bad_deposit_arguments_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.ckpt");
    let o = p(&out);
    // An unknown model: exit 2, one line naming the flag and listing the models in their one spelling.
    let r = granpile(&[
        "deposit", "--model", "bogus", "--length", "12", "--seed", "1", "--out", o,
    ]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.starts_with("error: --model: \"bogus\" is not one of none, fixed, contact_length")
            && stderr.lines().count() == 1,
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
    refused(
        &["deposit", "--length", "12", "--seed", "1", "--out", o],
        "--model: ",
        &["required without --scenario"],
    );
    refused(
        &["deposit", "--model", "none", "--seed", "1", "--out", o],
        "--length: ",
        &[],
    );
    refused(
        &["deposit", "--model", "none", "--length", "12", "--out", o],
        "--seed: ",
        &[],
    );
    refused(
        &[
            "deposit", "--model", "none", "--length", "12.05", "--seed", "1", "--out", o,
        ],
        "--length: ",
        &["whole number"],
    );
    refused(
        &[
            "deposit", "--model", "none", "--length", "-3", "--seed", "1", "--out", o,
        ],
        "--length: ",
        &["> 0"],
    );
    refused(
        &[
            "deposit",
            "--model",
            "none",
            "--length",
            "12",
            "--seed",
            "1",
            "--out",
            o,
            "--picture",
            "pile.jpg",
        ],
        "--picture: ",
        &[".png or .svg"],
    );
    let bad_scenario = dir.path().join("s.json");
    std::fs::write(
        &bad_scenario,
        r#"{"deposition": {"length": 12, "lenght": 3}}"#,
    )
    .unwrap();
    refused(
        &["deposit", "--scenario", p(&bad_scenario), "--out", o],
        "",
        &["s.json", "lenght"],
    );
    assert!(!out.exists(), "a refused deposition wrote a checkpoint");
}

#[test]
fn bad_render_and_export_arguments_are_refused() {
    let pile = pile();
    let dir = tempfile::tempdir().unwrap();
    let ckpt = p(&pile.ckpt);
    refused(
        &["render", ckpt, "--out", p(&dir.path().join("x.jpg"))],
        "--out: ",
        &[".png or .svg"],
    );
    refused(
        &["render", ckpt, "--out", p(&dir.path().join("x"))],
        "--out: ",
        &["without extension"],
    );
    refused(
        &[
            "render",
            ckpt,
            "--out",
            p(&dir.path().join("x.png")),
            "--label",
            "a",
            "--label",
            "b",
        ],
        "--label: ",
        &["2 label(s) for 1 state(s)"],
    );
    refused(
        &[
            "render",
            ckpt,
            "--out",
            p(&dir.path().join("x.png")),
            "--by",
            "force",
            "--kn",
            "-5",
        ],
        "--kn: ",
        &[],
    );
    refused(
        &[
            "render",
            ckpt,
            "--out",
            p(&dir.path().join("x.png")),
            "--px",
            "50",
        ],
        "--px: ",
        &["200 to 16384"],
    );
    // `--width` is the orifice of `discharge`; render's picture width is `--px`.
    refused(
        &[
            "render",
            ckpt,
            "--out",
            p(&dir.path().join("x.png")),
            "--width",
            "800",
        ],
        "--width: ",
        &["--px 800", "discharge"],
    );
    let junk = dir.path().join("notes.txt");
    std::fs::write(&junk, "hello\n").unwrap();
    refused(
        &["render", p(&junk), "--out", p(&dir.path().join("x.png"))],
        "STATE: ",
        &[
            "notes.txt",
            "neither a granpile checkpoint nor a final_state.json",
        ],
    );
    refused(
        &[
            "export",
            p(&junk),
            "--format",
            "csv",
            "--out",
            p(&dir.path().join("x.csv")),
        ],
        "STATE: ",
        &[],
    );
    let r = granpile(&[
        "export",
        ckpt,
        "--format",
        "xyz",
        "--out",
        p(&dir.path().join("x.xyz")),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(!String::from_utf8_lossy(&r.stderr).contains("panicked"));
}

/// `--progress always` logs rows against the ≈ estimate outside a terminal; `never` and `--quiet` are silent;
/// both together are refused.
#[test]
fn deposition_progress_is_logged_against_the_expected_rows() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.ckpt");
    let args = |mode: &[&'static str]| {
        let mut v = vec![
            "deposit", "--model", "fixed", "--length", "12", "--seed", "1", "--out",
        ];
        v.push(p(&out));
        v.extend_from_slice(mode);
        v
    };
    let o = granpile(&args(&["--progress", "always"]));
    assert!(o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(lines.len() >= 2, "a first and a last line: {stderr}");
    assert!(
        lines[0].starts_with("deposition: rows ")
            && lines[0].contains("/≈")
            && lines[0].contains("ETA ≈"),
        "{stderr}"
    );
    assert!(
        lines.iter().all(|l| l.starts_with("deposition: rows ")),
        "{stderr}"
    );
    assert!(stderr.contains("rain t = "), "{stderr}");
    for quiet in [&["--progress", "never"][..], &["--quiet"][..]] {
        let o = granpile(&args(quiet));
        assert!(o.status.success());
        assert!(
            o.stderr.is_empty(),
            "{quiet:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let o = granpile(&args(&["--quiet", "--progress", "always"]));
    assert_eq!(o.status.code(), Some(2));
}

/// `deposit` and `discharge` take `--threads` (the force loop's, 0: all cores) and give the same bits with
/// any count. This L = 12 pile is below the parallel threshold, so this checks the flag; the parallel
/// loop's bit-identity is tested in `engine::verlet`.
#[test]
fn deposit_and_discharge_take_a_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let hash = |v: &Value| v["state_hash"].as_str().unwrap().to_string();
    let mut seen = Vec::new();
    for t in ["1", "2"] {
        let ckpt = dir.path().join(format!("t{t}.ckpt"));
        let dep: Value = serde_json::from_str(&ok(&[
            &DEPOSIT_PILE[..],
            &["--threads", t, "--out", p(&ckpt), "--json", "--quiet"],
        ]
        .concat()))
        .unwrap();
        let dis: Value = serde_json::from_str(&ok(&[
            "discharge",
            p(&ckpt),
            "--width",
            "3",
            "--threads",
            t,
            "--json",
            "--quiet",
        ]))
        .unwrap();
        seen.push((hash(&dep), hash(&dis[0])));
    }
    assert_eq!(seen[0], seen[1]);
    assert_eq!(seen[0].0, hash(&pile().report));
    refused(
        &[&DEPOSIT_PILE[..], &["--threads", "-1"]].concat(),
        "--threads",
        &["whole number"],
    );
}
