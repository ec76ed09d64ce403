//! Frame series (`deposit --frames`, `discharge --frames`) and the picture of `run`, through the real binary:
//! the PNG frames, the GIF decoded frame by frame, the ParaView collection and its `.vtu` files; the cap on the
//! number of frames through the library.
//!
//! The `.vtu` read-back runs the Python of `GRANPILE_PYTHON` (else `python3`) with meshio; as in
//! tests/export.rs this file has its own harness (libtest-mimic, `harness = false`), so that the test reports
//! itself `ignored` when meshio cannot be imported, or fails with GRANPILE_REQUIRE_READERS=1 (CI).

#[path = "common/outputs_pile.rs"]
mod pile;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use libtest_mimic::{Arguments, Completion, Failed, Trial};
use serde_json::Value;

use granpile::io::frames::{FinalFrame, FrameRecorder, FrameSettings, GIF_FILE, PVD_FILE};

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

fn main() {
    let args = Arguments::from_args();
    let trials = vec![
        test(
            "discharge_frames_are_pngs_a_gif_and_a_vtk_series",
            discharge_frames_are_pngs_a_gif_and_a_vtk_series,
        ),
        test(
            "deposit_frames_cover_the_rain_and_the_relaxation",
            deposit_frames_cover_the_rain_and_the_relaxation,
        ),
        test(
            "a_frame_series_refuses_an_old_series_and_a_bad_spacing",
            a_frame_series_refuses_an_old_series_and_a_bad_spacing,
        ),
        test(
            "the_cap_thins_the_series_and_keeps_the_whole_run",
            the_cap_thins_the_series_and_keeps_the_whole_run,
        ),
        test(
            "run_draws_the_final_state_and_says_whether_it_came_to_rest",
            run_draws_the_final_state_and_says_whether_it_came_to_rest,
        ),
        meshio_test(
            "a_frame_vtu_reads_back_in_meshio",
            a_frame_vtu_reads_back_in_meshio,
        ),
    ];
    libtest_mimic::run(&args, trials).exit();
}

fn test(name: &str, body: fn()) -> Trial {
    Trial::test(name, move || {
        body();
        Ok(())
    })
}

/// A test that needs meshio: ignored when it cannot be imported, failed then with GRANPILE_REQUIRE_READERS=1.
fn meshio_test(name: &str, body: fn()) -> Trial {
    Trial::ignorable_test(name, move || {
        if let Err(why) = run_python("import meshio", &[]) {
            let what = format!(
                "needs Python meshio in {} (pip install meshio; CI installs it, see .ci/run)",
                python()
            );
            return if std::env::var("GRANPILE_REQUIRE_READERS").is_ok_and(|v| v == "1") {
                Err(Failed::from(format!(
                    "GRANPILE_REQUIRE_READERS=1 but this test {what}:\n{why}"
                )))
            } else {
                Ok(Completion::ignored_with(format!(
                    "{what}; set GRANPILE_REQUIRE_READERS=1 to fail instead"
                )))
            };
        }
        body();
        Ok(Completion::Completed)
    })
}

fn python() -> String {
    std::env::var("GRANPILE_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

fn run_python(script: &str, args: &[&str]) -> Result<String, String> {
    let python = python();
    let out = Command::new(&python)
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8(out.stdout).unwrap())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

fn granpile<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> (String, String) {
    let o = granpile(args);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    (String::from_utf8(o.stdout).unwrap(), stderr)
}

fn refused<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S], needle: &str) {
    let o = granpile(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {needle:?} in {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// One L = 12 pile (fixed model, seed 1, native), deposited once for this file.
fn pile_ckpt() -> &'static Path {
    static PILE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &PILE
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let ckpt = dir.path().join("pile.ckpt");
            ok(&[
                "deposit",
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
                "--quiet",
            ]);
            (dir, ckpt)
        })
        .1
}

/// A discharge's frame series, made once: (folder, the discharge's JSON result, stderr).
fn discharge_series() -> &'static (tempfile::TempDir, Value, String) {
    static SERIES: OnceLock<(tempfile::TempDir, Value, String)> = OnceLock::new();
    SERIES.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let frames = dir.path().join("frames");
        let (out, err) = ok(&[
            "discharge",
            p(pile_ckpt()),
            "--width",
            "2",
            "--frames",
            p(&frames),
            "--every",
            "0.5",
            "--json",
            "--quiet",
        ]);
        assert_eq!(out.lines().count(), 1, "one JSON array on stdout: {out}");
        let v: Value = serde_json::from_str(&out).unwrap();
        (dir, v[0].clone(), err)
    })
}

/// The frame PNGs of a folder, in order; checks they are numbered 0..n without a gap.
fn frame_pngs(dir: &Path) -> Vec<PathBuf> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("frame_") && n.ends_with(".png"))
        .collect();
    names.sort();
    for (k, n) in names.iter().enumerate() {
        assert_eq!(n, &format!("frame_{k:04}.png"));
    }
    names.iter().map(|n| dir.join(n)).collect()
}

/// Decodes the GIF: (screen size, frames), each frame composited over the previous ones.
fn gif_frames(path: &Path) -> ((u32, u32), Vec<Vec<u8>>) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (d.width() as usize, d.height() as usize);
    let mut screen = vec![255u8; w * h * 4];
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let src = &f.buffer[(y * f.width as usize + x) * 4..][..4];
                if src[3] == 0 {
                    continue;
                }
                let at = ((f.top as usize + y) * w + f.left as usize + x) * 4;
                screen[at..at + 4].copy_from_slice(src);
            }
        }
        frames.push(screen.clone());
    }
    ((w as u32, h as u32), frames)
}

/// The collection's data sets: (timestep, file).
fn pvd_entries(path: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains("<VTKFile type=\"Collection\""), "{text}");
    text.lines()
        .filter(|l| l.trim_start().starts_with("<DataSet"))
        .map(|l| {
            let attr = |name: &str| {
                let start = l.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
                l[start..start + l[start..].find('"').unwrap()].to_string()
            };
            (attr("timestep").parse().unwrap(), attr("file"))
        })
        .collect()
}

fn vtu_points(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    let start = text.find("NumberOfPoints=\"").unwrap() + 16;
    text[start..start + text[start..].find('"').unwrap()]
        .parse()
        .unwrap()
}

/// A frame series on disk is consistent: n PNGs of one size, a GIF of n frames of that size whose colours
/// match the PNGs, a collection of n `.vtu` files that exist, timesteps from 0 rising to `end`.
fn check_series(dir: &Path, end: f64) -> usize {
    let pngs = frame_pngs(dir);
    let n = pngs.len();
    assert!(n >= 3, "{n} frames");
    let pixmaps: Vec<tiny_skia::Pixmap> = pngs
        .iter()
        .map(|f| tiny_skia::Pixmap::decode_png(&std::fs::read(f).unwrap()).unwrap())
        .collect();
    let size = (pixmaps[0].width(), pixmaps[0].height());
    assert!(pixmaps.iter().all(|p| (p.width(), p.height()) == size));
    let (screen, frames) = gif_frames(&dir.join(GIF_FILE));
    assert_eq!(frames.len(), n, "the GIF has one frame per PNG");
    assert_eq!(screen, size);
    // The GIF's palette has 255 colours: each pixel is close to the PNG's.
    for k in [0, n / 2, n - 1] {
        let (png, gif) = (pixmaps[k].data(), &frames[k]);
        let off = png
            .iter()
            .zip(gif.iter())
            .map(|(a, b)| (*a as i32 - *b as i32).unsigned_abs())
            .max()
            .unwrap();
        let mean = png
            .iter()
            .zip(gif.iter())
            .map(|(a, b)| (*a as i32 - *b as i32).unsigned_abs() as f64)
            .sum::<f64>()
            / png.len() as f64;
        assert!(
            mean < 2.0 && off < 96,
            "frame {k}: mean {mean}, worst {off}"
        );
    }
    let entries = pvd_entries(&dir.join(PVD_FILE));
    assert_eq!(entries.len(), n);
    assert_eq!(entries[0].0, 0.0);
    assert!(entries.windows(2).all(|w| w[1].0 > w[0].0), "{entries:?}");
    assert!(
        (entries[n - 1].0 - end).abs() < 1e-9,
        "last {} vs {end}",
        entries[n - 1].0
    );
    for (k, (_, file)) in entries.iter().enumerate() {
        assert_eq!(file, &format!("frame_{k:04}.vtu"));
        assert!(dir.join(file).exists(), "{file}");
    }
    n
}

fn discharge_frames_are_pngs_a_gif_and_a_vtk_series() {
    let (dir, result, stderr) = discharge_series();
    let frames = dir.path().join("frames");
    let t = result["simulated_time"].as_f64().unwrap();
    let n = check_series(&frames, t);
    // A frame at every multiple of 0.5 up to the end, and the final state.
    let every = (t / 0.5).floor() as usize + 1;
    assert!(n == every || n == every + 1, "{n} frames over t = {t}");
    // The first frame has the opened pile, the last what remains.
    let substrate = 120 - result["substrate_removed"].as_u64().unwrap() as usize;
    let before = result["grains_before"].as_u64().unwrap() as usize;
    let after = result["grains_after"].as_u64().unwrap() as usize;
    assert_eq!(
        vtu_points(&frames.join("frame_0000.vtu")),
        before + substrate
    );
    let last = frames.join(format!("frame_{:04}.vtu", n - 1));
    assert_eq!(vtu_points(&last), after + substrate);
    // With --json the series is reported on stderr.
    assert!(
        stderr.contains(&format!("frames: {n} every 0.5")),
        "{stderr}"
    );
    pile::keep(&frames.join(GIF_FILE));
}

fn deposit_frames_cover_the_rain_and_the_relaxation() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("rain");
    let (out, _) = ok(&[
        "deposit",
        "--model",
        "fixed",
        "--length",
        "12",
        "--seed",
        "1",
        "--out",
        p(&dir.path().join("p.ckpt")),
        "--frames",
        p(&frames),
        "--every",
        "5",
        "--json",
        "--quiet",
    ]);
    let report: Value = serde_json::from_str(&out).unwrap();
    let t = report["simulated_time"].as_f64().unwrap();
    let n = check_series(&frames, t);
    assert!(n >= (t / 5.0) as usize, "{n} frames over t = {t}");
    // The first frame shows the substrate and the first row (released at t = 0, before the first step),
    // the last the whole pile.
    let free = report["free_grains"].as_u64().unwrap() as usize;
    let first = vtu_points(&frames.join("frame_0000.vtu"));
    assert!(first > 120 && first <= 120 + 12, "{first}");
    assert_eq!(
        vtu_points(&frames.join(format!("frame_{:04}.vtu", n - 1))),
        120 + free
    );
}

fn a_frame_series_refuses_an_old_series_and_a_bad_spacing() {
    let (dir, _, _) = discharge_series();
    let frames = dir.path().join("frames");
    let ckpt = pile_ckpt();
    refused(
        &[
            "discharge",
            p(ckpt),
            "--width",
            "2",
            "--frames",
            p(&frames),
            "--quiet",
        ],
        "already holds a frame series",
    );
    let fresh = dir.path().join("fresh");
    for bad in ["0", "-1", "nan"] {
        refused(
            &[
                "discharge",
                p(ckpt),
                "--width",
                "2",
                "--frames",
                p(&fresh),
                "--every",
                bad,
            ],
            "--every",
        );
    }
    assert!(!fresh.exists(), "nothing written for a refused command");
    // --every needs --frames.
    refused(
        &["discharge", p(ckpt), "--width", "2", "--every", "1"],
        "--frames",
    );
}

fn the_cap_thins_the_series_and_keeps_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = pile::pile(true);
    let mut settings = FrameSettings::new(0.1, "cap", "a pile");
    settings.max_frames = 10;
    settings.render.width = 300;
    let mut rec = FrameRecorder::new(dir.path(), settings).unwrap();
    // 100 steps of dt = 0.05: 50 frames asked for at 0.1, five times the cap.
    let dt = 0.05;
    for k in 0..100 {
        g.x[0] += 0.01;
        rec.observe(&g, 10.0 + k as f64 * dt, dt).unwrap();
        assert!(rec.frames() < 10);
    }
    let end = 10.0 + 100.0 * dt;
    let summary = rec
        .finish(Some(FinalFrame {
            grains: &g,
            time: end,
            caption: "the end".into(),
            arch: None,
        }))
        .unwrap();
    assert!(summary.frames <= 10, "{}", summary.frames);
    assert!(summary.every > 0.1 && (summary.every / 0.1).log2().fract().abs() < 1e-9);
    assert!(summary
        .message
        .as_deref()
        .unwrap()
        .contains("every other frame"));
    let n = check_series(dir.path(), end - 10.0);
    assert_eq!(n, summary.frames);
    // Kept frames are evenly spaced by the final spacing, then the end.
    let times: Vec<f64> = pvd_entries(&dir.path().join(PVD_FILE))
        .iter()
        .map(|e| e.0)
        .collect();
    for w in times[..n - 1].windows(2) {
        assert!((w[1] - w[0] - summary.every).abs() < dt, "{times:?}");
    }
}

fn run_draws_the_final_state_and_says_whether_it_came_to_rest() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("drop.json");
    let write = |duration: f64| {
        std::fs::write(
            &scenario,
            format!(
                r#"{{ "name": "drop", "engine": "native", "duration": {duration},
                  "grains": {{ "list": [ {{ "x": -1, "y": 1.5, "d": 1 }}, {{ "x": 0.2, "y": 1.5, "d": 0.95 }},
                                         {{ "x": 7, "y": 1.5, "d": 1 }} ] }},
                  "substrate": {{ "length": 6.0, "diameter": 0.1 }}, "remove_below": -1 }}"#
            ),
        )
        .unwrap();
    };
    for (duration, at_rest) in [(0.5, false), (60.0, true)] {
        write(duration);
        let out = dir.path().join(format!("out{duration}"));
        let (stdout, _) = ok(&["run", p(&scenario), "--quiet", "--out", p(&out)]);
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let rest = &summary["rest"];
        let (ke, threshold) = (
            rest["kinetic_energy_per_grain"].as_f64().unwrap(),
            rest["threshold"].as_f64().unwrap(),
        );
        assert_eq!(threshold, 1e-8);
        assert_eq!(rest["at_rest"].as_bool().unwrap(), at_rest, "{summary}");
        assert_eq!(ke < threshold, at_rest);
        // The grain beyond the substrate's end falls and is removed, once it is below y = −1.
        let removed = summary["removed"].as_u64().unwrap();
        assert_eq!(removed, u64::from(at_rest), "{summary}");
        assert!(
            stdout.contains(&format!(
                "removed: {removed} grain{} below remove_below; at rest: {}",
                if removed == 1 { "" } else { "s" },
                if at_rest { "yes" } else { "no" }
            )),
            "{stdout}"
        );
        assert!(stdout.contains("final_state.png"), "{stdout}");
        let png = std::fs::read(out.join("final_state.png")).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
        pile::keep(&out.join("final_state.png"));
    }
}

const MESHIO: &str = r#"
import sys, json, meshio
m = meshio.read(sys.argv[1])
print(json.dumps({"n": len(m.points), "id": [int(v) for v in m.point_data["id"].ravel()],
                  "fixed": [int(v) for v in m.point_data["fixed"].ravel()]}))
"#;

fn a_frame_vtu_reads_back_in_meshio() {
    let (dir, result, _) = discharge_series();
    let frames = dir.path().join("frames");
    let n = frame_pngs(&frames).len();
    for k in [0, n - 1] {
        let file = frames.join(format!("frame_{k:04}.vtu"));
        let out = run_python(MESHIO, &[p(&file)]).unwrap();
        let v: Value = serde_json::from_str(&out).unwrap();
        let points = vtu_points(&file);
        assert_eq!(v["n"].as_u64().unwrap() as usize, points);
        let free = v["fixed"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f.as_i64() == Some(0))
            .count();
        let want = if k == 0 {
            result["grains_before"].as_u64()
        } else {
            result["grains_after"].as_u64()
        };
        assert_eq!(free as u64, want.unwrap(), "frame {k}");
    }
}
