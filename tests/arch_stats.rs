//! The arch statistics of `granpile analyze` (MODEL §6.4) on synthetic records: per model label and width the
//! mean ± sd of the arches' grains, span and height, the distribution of their grain counts, and where they
//! appear (analysis JSON, markdown report, plot).

use std::path::{Path, PathBuf};

use granpile::study::analyze::{Analysis, Options};
use granpile::study::{self, results};
use serde_json::{json, Value};

/// One record; `arch` is `(grains, span, height)`, `None` writes `"arch": null`.
fn line(
    model: &str,
    length: f64,
    seed: u64,
    width: f64,
    outcome: &str,
    arch: Option<(usize, f64, f64)>,
) -> String {
    let h = if outcome == "clogged" { 8.0 } else { 0.0 };
    let mut v = json!({
        "model": model, "rule": null, "length": length, "seed": seed, "width": width, "gap": width,
        "h0": 8.0, "h": h, "outcome": outcome, "grains_before": 300, "discharged": 4,
        "engine": "native", "version": "0.1.0", "scenario_hash": format!("{model}{length}"),
        // What the sweep writes besides (ignored by analyze).
        "fell_off_ends": 0, "simulated_time": 12.5, "deposition_wall_s": 3.0, "discharge_wall_s": 0.5,
    });
    v["arch"] = match arch {
        Some((grains, span, height)) => json!({"grains": grains, "span": span, "height": height}),
        None => Value::Null,
    };
    v.to_string()
}

fn write(dir: &Path, lines: &[String]) -> PathBuf {
    let p = dir.join("results.jsonl");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

fn analyze(dir: &Path, lines: &[String]) -> Analysis {
    let opts = Options {
        bootstrap: 20,
        ..Options::default()
    };
    study::run(&[write(dir, lines)], &opts).unwrap()
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// The `fixed` model: at w = 2 arches of 3, 4, 4 grains (L = 25 and 50 pooled) and a clog without its arch;
/// at w = 3 arches of 6 and 8 grains and an emptied run. The `none` model clogs once, without an arch.
fn records() -> Vec<String> {
    vec![
        line("fixed", 25.0, 1, 2.0, "clogged", Some((3, 2.4, 1.6))),
        line("fixed", 25.0, 2, 2.0, "clogged", Some((4, 3.0, 2.0))),
        line("fixed", 50.0, 1, 2.0, "clogged", Some((4, 3.2, 2.2))),
        line("fixed", 50.0, 2, 2.0, "clogged", None),
        line("fixed", 25.0, 1, 3.0, "clogged", Some((6, 4.1, 2.9))),
        line("fixed", 50.0, 1, 3.0, "clogged", Some((8, 5.0, 3.5))),
        line("fixed", 25.0, 2, 3.0, "emptied", None),
        line("fixed", 50.0, 2, 3.0, "emptied", None),
        line("none", 25.0, 1, 2.0, "clogged", None),
        line("none", 25.0, 2, 2.0, "emptied", None),
    ]
}

#[test]
fn arch_statistics_per_model_and_width() {
    let dir = tempfile::tempdir().unwrap();
    let a = analyze(dir.path(), &records());
    let fixed = a.models.iter().find(|m| m.model == "fixed").unwrap();
    let arches = &fixed.arches;
    assert_eq!((arches.clogged, arches.with_arch), (6, 5));
    assert_eq!(arches.per_width.len(), 2);
    let w2 = &arches.per_width[0];
    assert_eq!((w2.width, w2.clogged, w2.with_arch), (2.0, 4, 3));
    let (m, sd) = mean_sd(&[3.0, 4.0, 4.0]);
    let g = w2.grains.unwrap();
    assert!((g.mean - m).abs() < 1e-12 && (g.sd.unwrap() - sd).abs() < 1e-12);
    let (m, sd) = mean_sd(&[2.4, 3.0, 3.2]);
    let s = w2.span.unwrap();
    assert!((s.mean - m).abs() < 1e-12 && (s.sd.unwrap() - sd).abs() < 1e-12);
    let (m, sd) = mean_sd(&[1.6, 2.0, 2.2]);
    let h = w2.height.unwrap();
    assert!((h.mean - m).abs() < 1e-12 && (h.sd.unwrap() - sd).abs() < 1e-12);
    let w3 = &arches.per_width[1];
    assert_eq!((w3.width, w3.clogged, w3.with_arch), (3.0, 2, 2));
    assert_eq!(w3.grains.unwrap().mean, 7.0);
    // All widths: 3, 4, 4, 6, 8 grains; every count from 3 to 8, zeros included.
    let hist: Vec<(usize, usize)> = arches
        .histogram
        .iter()
        .map(|c| (c.grains, c.count))
        .collect();
    assert_eq!(hist, vec![(3, 1), (4, 2), (5, 0), (6, 1), (7, 0), (8, 1)]);
    let (m, sd) = mean_sd(&[3.0, 4.0, 4.0, 6.0, 8.0]);
    let all = arches.grains.unwrap();
    assert!((all.mean - m).abs() < 1e-12 && (all.sd.unwrap() - sd).abs() < 1e-12);
    // One value has no sd; a model whose clogs carry no arch has none.
    let none = a.models.iter().find(|m| m.model == "none").unwrap();
    assert_eq!((none.arches.clogged, none.arches.with_arch), (1, 0));
    assert!(none.arches.grains.is_none() && none.arches.histogram.is_empty());
    assert!(none.arches.per_width[0].grains.is_none());
}

#[test]
fn arches_appear_in_the_json_the_report_and_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let a = analyze(dir.path(), &records());
    let out = dir.path().join("out");
    let files = study::write_outputs(&a, &out).unwrap();
    for name in ["arch_grains.png", "arch_grains.svg"] {
        assert!(
            files.iter().any(|f| f.ends_with(name)),
            "{name} in {files:?}"
        );
    }
    let png = std::fs::read(out.join("arch_grains.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 5_000);
    let svg = std::fs::read_to_string(out.join("arch_grains.svg")).unwrap();
    assert!(svg.contains("fixed: 5 arches"), "the panel says how many");
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("analysis.json")).unwrap()).unwrap();
    let fixed = v["models"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["model"] == "fixed")
        .unwrap();
    let w2 = &fixed["arches"]["per_width"][0];
    assert_eq!(w2["with_arch"], 3);
    for key in ["grains", "span", "height"] {
        assert!(
            w2[key]["mean"].is_f64() && w2[key]["sd"].is_f64(),
            "{key}: {w2}"
        );
    }
    assert_eq!(
        fixed["arches"]["histogram"][0],
        json!({"grains": 3, "count": 1})
    );
    let md = std::fs::read_to_string(out.join("analysis.md")).unwrap();
    assert!(
        md.contains("### Arches (clogged discharges, all L; MODEL §6.4)"),
        "{md}"
    );
    assert!(
        md.contains("6 clogged discharge(s), 5 with their arch"),
        "{md}"
    );
    // The w = 2 row: 4 clogged, 3 with arch, grains 3.67 ± 0.58, span 2.87 ± 0.42, height 1.93 ± 0.31.
    let row = md
        .lines()
        .find(|l| l.starts_with("| 2 ") && l.contains("±"))
        .unwrap_or_else(|| panic!("{md}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(
        &cells[1..7],
        &["2", "4", "3", "3.67 ± 0.58", "2.87 ± 0.42", "1.93 ± 0.31"]
    );
    assert!(
        md.contains("   4 grains      2 ########################################"),
        "{md}"
    );
    // The `none` model has a clog but no arch: said so.
    assert!(md.contains("No record carries its arch"), "{md}");
}

#[test]
fn records_read_their_arch_and_refuse_a_bad_one() {
    let r =
        results::parse_line(&line("fixed", 25.0, 1, 2.0, "clogged", Some((5, 3.8, 2.1)))).unwrap();
    let a = r.arch.clone().unwrap();
    assert_eq!((a.grains, a.span, a.height), (5, 3.8, 2.1));
    // Written back and read again, the same record.
    let again = results::parse_line(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(r, again);
    // `null` and absent are both "no arch".
    assert!(
        results::parse_line(&line("fixed", 25.0, 1, 2.0, "emptied", None))
            .unwrap()
            .arch
            .is_none()
    );
    let mut v: Value = serde_json::from_str(&line("fixed", 25.0, 1, 2.0, "emptied", None)).unwrap();
    v.as_object_mut().unwrap().remove("arch");
    assert!(results::parse_line(&v.to_string()).unwrap().arch.is_none());
    let field = |arch: Value| {
        let mut v: Value =
            serde_json::from_str(&line("fixed", 25.0, 1, 2.0, "clogged", None)).unwrap();
        v["arch"] = arch;
        results::parse_line(&v.to_string()).unwrap_err().0
    };
    assert_eq!(
        field(json!({"grains": 0, "span": 1.0, "height": 1.0})),
        "arch.grains"
    );
    assert_eq!(
        field(json!({"grains": 3, "span": -1.0, "height": 1.0})),
        "arch.span"
    );
    assert_eq!(field(json!({"grains": 3, "span": 1.0})), "arch.height");
    // Two records of one discharge that disagree on the arch are a conflict.
    let dir = tempfile::tempdir().unwrap();
    let lines = [
        line("fixed", 25.0, 1, 2.0, "clogged", Some((5, 3.8, 2.1))),
        line("fixed", 25.0, 1, 2.0, "clogged", Some((6, 3.8, 2.1))),
    ];
    let e = study::run(&[write(dir.path(), &lines)], &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("arch"), "{e}");
}

#[test]
fn no_arch_no_arch_plot() {
    let dir = tempfile::tempdir().unwrap();
    let lines: Vec<String> = records()
        .into_iter()
        .filter(|l| l.contains("\"none\""))
        .collect();
    let a = analyze(dir.path(), &lines);
    let files = study::write_outputs(&a, dir.path()).unwrap();
    assert!(!files.iter().any(|f| f.to_string_lossy().contains("arch")));
}
