//! Every command that writes checks every output path before any work: a wrong extension, a folder where a
//! file goes (or the reverse), a path under a regular file, a place it cannot write. Each refusal is one
//! `error: <flag>: …` line, exit code 2, in well under a second, and leaves nothing behind. The inputs named
//! here need not exist: the output is checked first.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

/// Runs `args`, expects a refusal naming `flag` with every needle, fast.
fn refused(args: &[&str], flag: &str, needles: &[&str]) {
    let start = Instant::now();
    let o = Command::new(BIN).args(args).output().unwrap();
    let took = start.elapsed();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(
        stderr.starts_with(&format!("error: {flag}: ")),
        "{args:?}: {stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: expected {n:?} in {stderr}");
    }
    assert!(o.stdout.is_empty(), "{args:?}");
    assert!(
        took < Duration::from_secs(1),
        "{args:?}: refused after {took:?}, not before the work"
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Everything a temporary folder holds, recursively.
fn listing(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        v.push(p.display().to_string());
        if p.is_dir() {
            v.extend(listing(&p));
        }
    }
    v.sort();
    v
}

#[test]
fn an_output_under_a_regular_file_is_refused_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("notes.txt");
    std::fs::write(&file, "a regular file\n").unwrap();
    let under = |name: &str| file.join(name).to_str().unwrap().to_string();
    let missing = dir.path().join("missing");
    let m = s(&missing);
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/small-heap.json");
    let sweep = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sweeps/quick.json");
    let before = listing(dir.path());
    let not_a_folder = "is a file, not a folder, so";
    let dep = [
        "deposit", "--model", "fixed", "--length", "12", "--seed", "1",
    ];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            [&dep[..], &["--out", &under("x.ckpt")]]
                .concat()
                .iter()
                .map(|a| a.to_string())
                .collect(),
            "--out",
        ),
        (
            [
                &dep[..],
                &[
                    "--out",
                    &dir.path().join("p.ckpt").display().to_string(),
                    "--picture",
                    &under("p.png"),
                ],
            ]
            .concat()
            .iter()
            .map(|a| a.to_string())
            .collect(),
            "--picture",
        ),
        (
            vec![
                "run".into(),
                s(&scenario).into(),
                "--out".into(),
                under("run"),
            ],
            "--out",
        ),
        (
            vec![
                "discharge".into(),
                m.into(),
                "--width".into(),
                "2".into(),
                "--keep".into(),
                under("kept"),
            ],
            "--keep",
        ),
        (
            vec![
                "sweep".into(),
                s(&sweep).into(),
                "--out".into(),
                under("sweep"),
            ],
            "--out",
        ),
        (
            vec![
                "analyze".into(),
                m.into(),
                "--out".into(),
                under("analysis"),
            ],
            "--out",
        ),
        (
            vec![
                "export".into(),
                m.into(),
                "--format".into(),
                "csv".into(),
                "--out".into(),
                under("x.csv"),
            ],
            "--out",
        ),
        (
            vec!["render".into(), m.into(), "--out".into(), under("x.png")],
            "--out",
        ),
        (
            vec![
                "schema".into(),
                "all".into(),
                "--out".into(),
                under("schema"),
            ],
            "--out",
        ),
    ];
    for (args, flag) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, flag, &[not_a_folder, s(&file)]);
    }
    assert_eq!(
        listing(dir.path()),
        before,
        "a refused command wrote something"
    );
}

#[test]
fn outputs_of_the_wrong_kind_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let dep = |out: &str| {
        vec![
            "deposit".to_string(),
            "--model".into(),
            "fixed".into(),
            "--length".into(),
            "12".into(),
            "--seed".into(),
            "1".into(),
            "--out".into(),
            out.to_string(),
        ]
    };
    let run = |args: Vec<String>, flag: &str, needles: &[&str]| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&a, flag, needles);
    };
    // A checkpoint ends in .ckpt; a picture name given as --out points to --picture.
    run(
        dep(&d("pile.png")),
        "--out",
        &[
            "a checkpoint is written as .ckpt, got .png",
            "add --picture",
        ],
    );
    run(dep(&d("pile")), "--out", &["without extension", ".ckpt"]);
    run(dep(s(dir.path())), "--out", &["is a folder", ".ckpt"]);
    run(
        vec!["run".into(), "--out".into(), s(&file).into()],
        "--out",
        &["is a file; give a folder for the outputs"],
    );
    run(
        vec![
            "export".into(),
            "missing.ckpt".into(),
            "--format".into(),
            "vtk".into(),
            "--out".into(),
            d("pile.csv"),
        ],
        "--out",
        &["a VTK file is written as .vtk or .vtu, got .csv"],
    );
    run(
        vec![
            "export".into(),
            "missing.ckpt".into(),
            "--format".into(),
            "lammps".into(),
            "--out".into(),
            d("pile.vtk"),
        ],
        "--out",
        &[".data, .lmp or .lammps"],
    );
    run(
        vec![
            "render".into(),
            "missing.ckpt".into(),
            "--out".into(),
            d("pile.jpg"),
        ],
        "--out",
        &["cannot draw a picture as .jpg: use a file name ending in .png or .svg"],
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

/// A folder this process cannot write: a read-only one, or (as root, who writes anywhere on a normal
/// file system) one on a read-only file system.
#[cfg(unix)]
fn unwritable(dir: &Path) -> Option<std::path::PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let ro = dir.join("read-only");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    if std::fs::write(ro.join("probe"), "x").is_err() {
        return Some(ro);
    }
    let _ = std::fs::remove_file(ro.join("probe"));
    // Root: /proc and /sys take no new files.
    ["/proc", "/sys"]
        .into_iter()
        .map(Path::new)
        .find(|p| p.is_dir() && std::fs::write(p.join("granpile-probe"), "x").is_err())
        .map(Path::to_path_buf)
}

#[cfg(unix)]
#[test]
fn an_unwritable_place_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let Some(ro) = unwritable(dir.path()) else {
        eprintln!("no unwritable folder on this machine: skipped");
        return;
    };
    let out = ro.join("piles").join("pile.ckpt");
    refused(
        &[
            "deposit",
            "--model",
            "fixed",
            "--length",
            "50",
            "--seed",
            "1",
            "--out",
            s(&out),
        ],
        "--out",
        &["is not writable", &ro.display().to_string()],
    );
    refused(
        &["run", "--out", s(&ro.join("run"))],
        "--out",
        &["is not writable"],
    );
    assert!(!ro.join("piles").exists());
}
