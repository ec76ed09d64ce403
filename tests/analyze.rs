//! `granpile analyze` (MODEL §6) on synthetic results drawn from a known model:
//!
//! for each L a pile of height h0 clogs at once (h = h0) with probability p(w) = 1/(1 + exp((w − w_t(L))/s))
//! and empties (h = 0) otherwise, with w_t(L) = w_c + a/L. Then σ_h(w) = h0 sqrt(p(1 − p)) peaks at
//! p = 1/2, i.e. at w = w_t(L), and the analysis must recover w_t(L) and w_c within its reported errors.
//! The other tests check the bookkeeping: time-limit runs, duplicates, malformed lines, piles that do not
//! stand, non-monotone piles, the output files.

use std::path::{Path, PathBuf};

use granpile::study::analyze::{Analysis, LengthAnalysis, Options, PeakMethod};
use granpile::study::{self, results};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

/// The model of the synthetic sweep.
#[derive(Clone, Copy)]
struct Truth {
    w_c: f64,
    a: f64,
    /// Width of the logistic transition, in d.
    s: f64,
}

impl Truth {
    fn w_t(&self, l: f64) -> f64 {
        self.w_c + self.a / l
    }
}

/// Off the 0.25 grid on purpose: w_t(25, 50, 100, 200) = 5.02, 3.96, 3.43, 3.165.
const TRUTH: Truth = Truth {
    w_c: 2.9,
    a: 53.0,
    s: 0.4,
};
const LENGTHS: [f64; 4] = [25.0, 50.0, 100.0, 200.0];

fn widths() -> Vec<f64> {
    (0..=28).map(|k| 1.0 + 0.25 * k as f64).collect()
}

#[allow(clippy::too_many_arguments)]
fn line(
    model: &str,
    rule: Option<&str>,
    length: f64,
    seed: u64,
    width: f64,
    h0: f64,
    h: f64,
    outcome: &str,
) -> String {
    json!({
        "model": model, "rule": rule, "length": length, "seed": seed, "width": width, "gap": width,
        "h0": h0, "h": h, "outcome": outcome, "grains_before": 500, "discharged": 3,
        "engine": "native", "version": "0.1.0", "scenario_hash": format!("L{length}"),
        "discharge_wall_s": 1.5
    })
    .to_string()
}

/// Synthetic results of the `none` model: `piles` seeds per length, every width of `ws`; h0 spreads by ±3%
/// around L/4.
fn synth(truth: Truth, lengths: &[f64], ws: &[f64], piles: u64, seed: u64) -> Vec<String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for &l in lengths {
        for s in 0..piles {
            let h0 = 0.25 * l * (1.0 + 0.03 * (2.0 * rng.random::<f64>() - 1.0));
            for &w in ws {
                let p = 1.0 / (1.0 + ((w - truth.w_t(l)) / truth.s).exp());
                let clog = rng.random::<f64>() < p;
                out.push(line(
                    "none",
                    None,
                    l,
                    s,
                    w,
                    h0,
                    if clog { h0 } else { 0.0 },
                    if clog { "clogged" } else { "emptied" },
                ));
            }
        }
    }
    out
}

fn write(dir: &Path, name: &str, lines: &[String]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

fn analyze_lines(lines: &[String], opts: &Options) -> Analysis {
    let dir = tempfile::tempdir().unwrap();
    study::run(&[write(dir.path(), "r.jsonl", lines)], opts).unwrap()
}

fn length(a: &Analysis, model: usize, l: f64) -> &LengthAnalysis {
    a.models[model]
        .lengths
        .iter()
        .find(|x| x.length == l)
        .unwrap()
}

#[test]
fn recovers_w_t_and_w_c_of_the_synthetic_model() {
    let lines = synth(TRUTH, &LENGTHS, &widths(), 200, 1);
    let a = analyze_lines(&lines, &Options::default());
    assert_eq!(a.models.len(), 1);
    let m = &a.models[0];
    assert_eq!(m.model, "none");
    for &l in &LENGTHS {
        let la = length(&a, 0, l);
        let t = la.threshold.as_ref().unwrap();
        let truth = TRUTH.w_t(l);
        eprintln!(
            "L = {l}: w_t = {:.4} ± {:.4} (grid {} ± {:.4}, 16–84% {:.3}–{:.3}), true {truth:.4}",
            t.w_t, t.w_t_err, t.grid.w_t, t.grid.err, t.parabola.q16, t.parabola.q84
        );
        assert_eq!(t.method, PeakMethod::Parabola);
        assert!(la.excluded.is_none() && !la.flagged && t.at_edge.is_none());
        // Within 3 reported errors (1σ would fail by chance for one of four lengths about 4 times in 5)
        // and within 0.2 d (half a transition width s); the error itself must be informative: neither 0
        // nor as wide as the transition.
        assert!((t.w_t - truth).abs() <= 3.0 * t.w_t_err, "L = {l}");
        assert!((t.w_t - truth).abs() <= 0.2, "L = {l}");
        assert!(
            t.w_t_err > 0.005 && t.w_t_err < 0.2,
            "L = {l}: {}",
            t.w_t_err
        );
        // The grid estimate: the grid width nearest the truth, or a neighbour, with a quantisation error.
        assert!((t.grid.w_t - truth).abs() <= 3.0 * t.grid.err);
        assert!(t.grid.err >= 0.25 / 12f64.sqrt());
        assert!(t.parabola.q16 < t.w_t && t.w_t < t.parabola.q84);
        // σ_h at the peak ≈ h0/2 = L/8 (p = 1/2), ⟨h⟩ there ≈ h0/2.
        assert!((t.sd_h_max / (l / 8.0) - 1.0).abs() < 0.1, "{}", t.sd_h_max);
        let w = &la.widths;
        assert_eq!(w.len(), 29);
        assert!(w.iter().all(|x| x.n == 200 && x.time_limit == 0));
        // Far below the threshold every pile clogs, far above none does.
        // (p(1) ≥ 0.995 and p(8) ≤ 6e-4 for every L here.)
        assert!(w[0].p_clog.unwrap() >= 0.98 && w[28].p_clog.unwrap() <= 0.01);
        assert!((w[0].mean_h_rel.unwrap() - w[0].p_clog.unwrap()).abs() < 1e-12);
        let (p, lo, hi) = (
            w[0].p_clog.unwrap(),
            w[0].p_clog_lo.unwrap(),
            w[0].p_clog_hi.unwrap(),
        );
        assert!(
            lo > 0.95 && lo < p && (hi > p || hi == 1.0),
            "{lo} {p} {hi}"
        );
        // Default PDFs: the grid width nearest w_t and its two neighbours, h in {0, h0}.
        assert_eq!(la.pdfs.len(), 3);
        for p in &la.pdfs {
            let at = w.iter().find(|x| x.width == p.width).unwrap();
            assert_eq!(p.counts.iter().sum::<usize>(), 200);
            assert_eq!(p.counts[0], at.emptied);
        }
        assert!(la.pdfs.iter().any(|p| (p.width - truth).abs() <= 0.125));
    }
    let f = m.fits.linear.as_ref().unwrap();
    eprintln!("{f}");
    assert_eq!(m.w_c, Some(f.w_c));
    assert!((f.w_c - TRUTH.w_c).abs() <= 3.0 * f.w_c_err && (f.w_c - TRUTH.w_c).abs() <= 0.15);
    assert!(f.w_c_err > 0.001 && f.w_c_err < 0.15);
    assert!((f.a - TRUTH.a).abs() <= 3.0 * f.a_err);
    let p = m.fits.power_law.as_ref().unwrap();
    eprintln!("{p}");
    assert!((p.w_c - TRUTH.w_c).abs() <= 3.0 * p.w_c_err);
    assert!((p.nu - 1.0).abs() <= 3.0 * p.nu_err.unwrap());
    // The report names what it computed.
    let text = a.to_string();
    assert!(text.contains("## none") && text.contains("w_c + a/L") && text.contains("L = 200"));
}

/// The reported errors are calibrated: over independent synthetic sweeps, |ŵ_t − w_t| < err about 68% of
/// the time. Errors twice too large cover 90% within one error and all within two here, twice too small
/// about 38%: both fail.
#[test]
fn bootstrap_errors_are_calibrated() {
    let ws = widths();
    let opts = Options {
        bootstrap: 200,
        ..Options::default()
    };
    let (mut inside, mut inside2, mut total) = (0, 0, 0);
    for rep in 0..40 {
        let lines = synth(TRUTH, &[50.0, 100.0], &ws, 100, 1000 + rep);
        let a = analyze_lines(&lines, &opts);
        for l in [50.0, 100.0] {
            let t = length(&a, 0, l).threshold.clone().unwrap();
            let dev = (t.w_t - TRUTH.w_t(l)).abs();
            inside += (dev <= t.w_t_err) as usize;
            inside2 += (dev <= 2.0 * t.w_t_err) as usize;
            total += 1;
        }
    }
    let (c1, c2) = (inside as f64 / total as f64, inside2 as f64 / total as f64);
    eprintln!("coverage: {c1:.3} within 1 error, {c2:.3} within 2 ({total} estimates)");
    // 68% and 95% expected; 80 estimates give a standard error of about 0.05 and 0.025.
    assert!((0.5..=0.85).contains(&c1), "{c1}");
    assert!((0.85..1.0).contains(&c2), "{c2}");
}

#[test]
fn time_limit_runs_are_counted_and_excluded() {
    let ws = widths();
    let base = synth(TRUTH, &[50.0], &ws, 60, 7);
    // Seed 0 stops at the time limit at w = 3..4 with an absurd h: the analysis must be that of the sweep
    // without those records, bit for bit (bootstrap included), apart from the counts.
    let hit = |w: f64| (3.0..=4.0).contains(&w);
    let mut with_tl = Vec::new();
    let mut without = Vec::new();
    for l in &base {
        let v: Value = serde_json::from_str(l).unwrap();
        let (seed, w) = (v["seed"].as_u64().unwrap(), v["width"].as_f64().unwrap());
        if seed == 0 && hit(w) {
            let mut t = v.clone();
            t["outcome"] = "time_limit".into();
            t["h"] = 999.0.into();
            with_tl.push(t.to_string());
        } else {
            with_tl.push(l.clone());
            without.push(l.clone());
        }
    }
    let opts = Options::default();
    let a = analyze_lines(&with_tl, &opts);
    let b = analyze_lines(&without, &opts);
    let (la, lb) = (length(&a, 0, 50.0), length(&b, 0, 50.0));
    assert_eq!(la.time_limit, 5);
    assert_eq!(la.threshold, lb.threshold);
    assert_eq!(la.non_monotone, lb.non_monotone);
    for (x, y) in la.widths.iter().zip(&lb.widths) {
        assert_eq!(x.time_limit, hit(x.width) as usize);
        assert_eq!(x.n, y.n + x.time_limit);
        assert_eq!(x.used(), y.used());
        assert_eq!(
            (x.mean_h, x.sd_h, x.p_clog, x.p_clog_lo),
            (y.mean_h, y.sd_h, y.p_clog, y.p_clog_lo)
        );
    }
    assert_eq!(a.models[0].fits, b.models[0].fits);
    assert!(a.to_string().contains("stopped at the time limit"));
}

#[test]
fn failed_runs_are_counted_listed_and_excluded() {
    let ws = widths();
    let base = synth(TRUTH, &[50.0], &ws, 60, 7);
    // Seed 0's deposition failed (every width), seed 1's discharges at w = 3..4 failed: the analysis must be
    // that of the sweep without those records, bit for bit (bootstrap included), apart from the counts.
    let hit = |w: f64| (3.0..=4.0).contains(&w);
    let mut with_failed = Vec::new();
    let mut without = Vec::new();
    for l in &base {
        let v: Value = serde_json::from_str(l).unwrap();
        let (seed, w) = (v["seed"].as_u64().unwrap(), v["width"].as_f64().unwrap());
        let mut t = v.clone();
        if seed == 0 {
            for k in ["h0", "h", "gap", "grains_before", "discharged"] {
                t[k] = Value::Null;
            }
            t["outcome"] = "failed".into();
            t["failure"] = json!({"stage": "deposition", "error": "deposition.overlap_guard.free: at step 7",
                                  "step": 7, "grains": [300, 301]});
            with_failed.push(t.to_string());
        } else if seed == 1 && hit(w) {
            t["h"] = Value::Null;
            t["discharged"] = Value::Null;
            t["outcome"] = "failed".into();
            t["failure"] =
                json!({"stage": "discharge", "error": format!("non-finite state at w = {w}")});
            with_failed.push(t.to_string());
        } else {
            with_failed.push(l.clone());
            without.push(l.clone());
        }
    }
    let opts = Options::default();
    let a = analyze_lines(&with_failed, &opts);
    let b = analyze_lines(&without, &opts);
    let (la, lb) = (length(&a, 0, 50.0), length(&b, 0, 50.0));
    let n_hit = ws.iter().filter(|&&w| hit(w)).count();
    assert_eq!(la.failed, ws.len() + n_hit);
    assert_eq!(la.failed_piles, 1);
    assert_eq!(la.piles, lb.piles + 1);
    assert_eq!(la.median_h0, lb.median_h0);
    assert_eq!(la.threshold, lb.threshold);
    assert_eq!(la.non_monotone, lb.non_monotone);
    for (x, y) in la.widths.iter().zip(&lb.widths) {
        assert_eq!(x.failed, 1 + hit(x.width) as usize);
        assert_eq!(x.n, y.n + x.failed);
        assert_eq!((x.used(), x.time_limit), (y.used(), y.time_limit));
        assert_eq!(
            (x.mean_h, x.sd_h, x.mean_h_rel, x.p_clog, x.p_clog_lo),
            (y.mean_h, y.sd_h, y.mean_h_rel, y.p_clog, y.p_clog_lo)
        );
    }
    assert_eq!(a.models[0].fits, b.models[0].fits);
    // Listed: the failed pile once, each failed discharge with its width.
    assert_eq!(la.failures.len(), 1 + n_hit);
    assert_eq!(
        (
            la.failures[0].seed,
            la.failures[0].width,
            la.failures[0].stage
        ),
        (0, None, results::Stage::Deposition)
    );
    assert!(la.failures[1..]
        .iter()
        .all(|f| f.seed == 1 && f.width.is_some_and(hit) && f.stage == results::Stage::Discharge));
    let md = a.to_string();
    assert!(
        md.contains("- failed: seed 0, deposition: deposition.overlap_guard.free"),
        "{md}"
    );
    assert!(
        md.contains("- failed: seed 1, w = 3, discharge: non-finite state at w = 3"),
        "{md}"
    );
    // Without failures, neither the report nor the JSON mentions them.
    assert!(!b.to_string().contains("failed"));
    assert!(!serde_json::to_string(&b).unwrap().contains("failed"));
}

#[test]
fn shards_merge_and_conflicting_duplicates_are_refused() {
    let lines = synth(TRUTH, &[50.0, 100.0], &widths(), 40, 3);
    let n = lines.len();
    let dir = tempfile::tempdir().unwrap();
    // Two overlapping shards; in the second, the overlap differs only by wall time.
    let a = write(dir.path(), "a.jsonl", &lines[..n * 6 / 10]);
    let second: Vec<String> = lines[n * 4 / 10..]
        .iter()
        .map(|l| l.replace("\"discharge_wall_s\":1.5", "\"discharge_wall_s\":2.5"))
        .collect();
    assert_ne!(second[0], lines[n * 4 / 10], "the wall time is in the line");
    let b = write(dir.path(), "b.jsonl", &second);
    let whole = write(dir.path(), "all.jsonl", &lines);
    let opts = Options::default();
    let merged = study::run(&[a.clone(), b.clone()], &opts).unwrap();
    let single = study::run(&[whole], &opts).unwrap();
    let overlap = n * 6 / 10 - n * 4 / 10;
    assert_eq!(merged.inputs.duplicates, overlap);
    assert_eq!(merged.inputs.records, n);
    assert_eq!(merged.models, single.models);

    // The same discharge with another h: refused, naming both lines.
    let mut bad = lines[5..8].to_vec();
    bad[1] = bad[1]
        .replace("\"h\":0.0", "\"h\":1.0")
        .replace("\"outcome\":\"clogged\"", "\"outcome\":\"clogged\",\"x\":0");
    if !bad[1].contains("\"h\":1.0") {
        let v: Value = serde_json::from_str(&bad[1]).unwrap();
        let h = v["h"].as_f64().unwrap();
        bad[1] = bad[1].replace(&format!("\"h\":{h}"), "\"h\":1.0");
    }
    let c = write(dir.path(), "c.jsonl", &bad);
    let err = study::run(&[a.clone(), c], &opts).unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.exit_code(), 2, "{msg}");
    assert!(
        msg.contains("c.jsonl:2") && msg.contains("a.jsonl:7"),
        "{msg}"
    );
    assert!(
        msg.contains("duplicate") && msg.contains("different h"),
        "{msg}"
    );
    // A duplicate within one file is caught too.
    let d = write(
        dir.path(),
        "d.jsonl",
        &[
            lines[0].clone(),
            bad[1].clone(),
            lines[1].clone(),
            lines[6].clone(),
        ],
    );
    let msg = study::run(&[d], &opts).unwrap_err().to_string();
    assert!(
        msg.contains("d.jsonl:4") && msg.contains("d.jsonl:2"),
        "{msg}"
    );
}

#[test]
fn malformed_lines_name_file_line_and_field() {
    let good = line("none", None, 50.0, 1, 2.0, 12.0, 12.0, "clogged");
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str); 9] = [
        (r#"{"model":"none"}"#, "field `rule`"),
        (&good.replace("\"h0\":12.0,", ""), "field `h0`"),
        (
            &good.replace("\"h0\":12.0", "\"h0\":\"tall\""),
            "field `h0`",
        ),
        (&good.replace("clogged", "stuck"), "field `outcome`"),
        (&good.replace("\"seed\":1", "\"seed\":-1"), "field `seed`"),
        (
            &good.replace("\"width\":2.0", "\"width\":-2.0"),
            "field `width`",
        ),
        (
            &good.replace("\"rule\":null", "\"rule\":\"chord\""),
            "field `rule`",
        ),
        (&good[..good.len() - 3], "r.jsonl:3"),
        ("[1, 2]", "r.jsonl:3"),
    ];
    for (bad, want) in cases {
        let p = write(
            dir.path(),
            "r.jsonl",
            &[good.clone(), String::new(), bad.to_string(), good.clone()],
        );
        let err = study::run(&[p], &Options::default()).unwrap_err();
        let msg = err.to_string();
        assert_eq!(err.exit_code(), 2, "{msg}");
        assert!(
            msg.starts_with("r.jsonl:3") || msg.contains("/r.jsonl:3"),
            "{msg}"
        );
        assert!(msg.contains(want), "{bad}\n→ {msg}");
    }
    // Invalid UTF-8 is bad input on a line too, not an I/O failure.
    let p = dir.path().join("bin.jsonl");
    let mut bytes = (good.clone() + "\n").into_bytes();
    bytes.extend_from_slice(b"{\"model\":\"\xff\"}\n");
    std::fs::write(&p, bytes).unwrap();
    let err = study::run(&[p], &Options::default()).unwrap_err();
    assert_eq!(err.exit_code(), 2);
    assert!(err.to_string().contains("bin.jsonl:2"), "{err}");
    // A file of blank lines only has nothing to analyse; a missing file is an I/O error.
    let p = write(dir.path(), "empty.jsonl", &[String::new()]);
    assert_eq!(
        study::run(&[p], &Options::default())
            .unwrap_err()
            .exit_code(),
        2
    );
    let err = study::run(&[dir.path().join("nope.jsonl")], &Options::default()).unwrap_err();
    assert_eq!(err.exit_code(), 1);
}

#[test]
fn piles_that_do_not_stand_and_unbracketed_peaks_are_left_out_of_the_fit() {
    let ws = widths();
    let mut lines = synth(TRUTH, &LENGTHS, &ws, 60, 11);
    // L = 12: a monolayer (h0 ≈ 1.5 d) with a "threshold" far off the trend.
    let silly = Truth {
        w_c: 6.0,
        a: 12.0,
        s: 0.4,
    };
    let mut low = synth(silly, &[12.0], &ws, 60, 12);
    for l in &mut low {
        let mut v: Value = serde_json::from_str(l).unwrap();
        let clog = v["outcome"] == "clogged";
        v["h0"] = 1.5.into();
        v["h"] = if clog { 1.5 } else { 0.0 }.into();
        *l = v.to_string();
    }
    // L = 400 measured only at w ≤ 2.5 < w_t(400) = 3.03: σ_h is largest at the widest width.
    let narrow: Vec<f64> = ws.iter().copied().filter(|&w| w <= 2.5).collect();
    let edge = synth(TRUTH, &[400.0], &narrow, 60, 13);
    let base = analyze_lines(&lines, &Options::default());
    lines.extend(low.iter().cloned());
    lines.extend(edge);
    let a = analyze_lines(&lines, &Options::default());
    let l12 = length(&a, 0, 12.0);
    assert!(l12.flagged && l12.excluded.as_deref().unwrap().contains("do not stand"));
    assert!((l12.median_h0 - 1.5).abs() < 1e-12);
    let l400 = length(&a, 0, 400.0);
    assert!(!l400.flagged);
    assert_eq!(l400.threshold.as_ref().unwrap().at_edge, Some("widest"));
    assert!(l400
        .excluded
        .as_deref()
        .unwrap()
        .contains("does not bracket"));
    let m = &a.models[0];
    assert_eq!(m.w_t.len(), 6);
    assert_eq!(m.w_t.iter().filter(|e| e.in_fit).count(), 4);
    // The fit is that of the four good lengths exactly.
    assert_eq!(m.fits, base.models[0].fits);
    let md = a.to_string();
    assert!(md.contains("does not stand") && md.contains("left out of the fits"));
    // With the bound lowered, L = 12 enters the fit and moves it: the flag is what kept it out.
    let b = analyze_lines(
        &lines,
        &Options {
            min_h0: 1.0,
            ..Options::default()
        },
    );
    assert!(!length(&b, 0, 12.0).flagged);
    assert_eq!(b.models[0].w_t.iter().filter(|e| e.in_fit).count(), 5);
    assert!(b.models[0].w_c != base.models[0].w_c);
}

#[test]
fn counts_non_monotone_piles_and_groups_by_model_label() {
    // (seed, width, outcome)
    let runs = [
        (1, 1.0, "clogged"),
        (1, 2.0, "clogged"),
        (1, 3.0, "emptied"),
        (2, 1.0, "emptied"),
        (2, 2.0, "clogged"), // emptied, then clogged wider
        (3, 1.0, "clogged"),
        (3, 2.0, "emptied"),
        (3, 3.0, "clogged"), // emptied at 2, clogged at 3
        (4, 2.0, "emptied"),
        (4, 3.0, "time_limit"), // not a clog
        (5, 1.0, "time_limit"),
        (5, 2.0, "clogged"),
        (5, 3.0, "emptied"),
    ];
    let mut lines = Vec::new();
    for (model, rule) in [("contact_length", Some("overlap")), ("fixed", None)] {
        for &(seed, w, o) in &runs {
            let h = if o == "clogged" { 5.0 } else { 0.0 };
            lines.push(line(model, rule, 30.0, seed, w, 5.0, h, o));
        }
    }
    // The same model under a variant name is a separate label.
    let mut v: Value = serde_json::from_str(&lines[0]).unwrap();
    v["variant"] = "mu0.3".into();
    lines.push(v.to_string());
    let a = analyze_lines(&lines, &Options::default());
    let labels: Vec<&str> = a.models.iter().map(|m| m.model.as_str()).collect();
    assert_eq!(
        labels,
        [
            "fixed",
            "contact_length/overlap",
            "contact_length/overlap:mu0.3"
        ]
    );
    for m in &a.models[..2] {
        let l = &m.lengths[0];
        assert_eq!(l.non_monotone.seeds, vec![2, 3]);
        assert_eq!(l.piles, 5);
        assert_eq!(l.time_limit, 2);
        // w = 2: 3 clogged of 5.
        assert_eq!(l.widths[1].p_clog, Some(0.6));
        assert_eq!(m.rule.is_some(), m.model_name == "contact_length");
    }
}

#[test]
fn writes_json_markdown_and_plots_reproducibly() {
    let lines = synth(TRUTH, &LENGTHS, &widths(), 40, 5);
    let opts = Options {
        bootstrap: 100,
        pdf_widths: vec![2.0, 3.5, 9.0],
        ..Options::default()
    };
    let a = analyze_lines(&lines, &opts);
    let dir = tempfile::tempdir().unwrap();
    let files = study::write_outputs(&a, dir.path()).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "analysis.json",
        "analysis.md",
        "h_vs_w_none.png",
        "h_vs_w_none.svg",
        "p_clog_none.png",
        "p_clog_none.svg",
        "pdf_h_none.png",
        "pdf_h_none.svg",
        "w_t_vs_inv_L.png",
        "w_t_vs_inv_L.svg",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
        let bytes = std::fs::read(dir.path().join(want)).unwrap();
        if want.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
            assert!(bytes.len() > 5_000, "{want}: {} bytes", bytes.len());
        } else if want.ends_with(".svg") {
            let s = String::from_utf8(bytes).unwrap();
            assert!(s.contains("<svg") && s.contains("</svg>"));
        }
    }
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("analysis.json")).unwrap())
            .unwrap();
    let m = &v["models"][0];
    assert_eq!(m["model"], "none");
    assert!(m["w_c"].is_f64() && m["w_c_err"].is_f64());
    assert_eq!(m["w_t"].as_array().unwrap().len(), 4);
    for e in m["w_t"].as_array().unwrap() {
        assert!(e["length"].is_f64() && e["w_t"].is_f64() && e["w_t_err"].is_f64());
    }
    let l = &m["lengths"][0];
    assert_eq!(l["widths"].as_array().unwrap().len(), 29);
    for key in [
        "width",
        "n",
        "mean_h",
        "sd_h",
        "mean_h_rel",
        "p_clog",
        "p_clog_lo",
        "p_clog_hi",
    ] {
        assert!(!l["widths"][0][key].is_null(), "{key}");
    }
    // 9.0 is not measured: two PDFs, and a warning.
    assert_eq!(l["pdfs"].as_array().unwrap().len(), 2);
    assert!(a.warnings.iter().any(|w| w.contains("9")));
    assert!(m["fits"]["linear"]["w_c"].is_f64() && m["fits"]["power_law"]["nu"].is_f64());
    let md = std::fs::read_to_string(dir.path().join("analysis.md")).unwrap();
    assert_eq!(md, a.to_string());
    // The same input and seed give the same numbers; another seed other bootstrap errors.
    // (The input path is in the JSON and differs; compare the models.)
    let b = analyze_lines(&lines, &opts);
    assert!(serde_json::to_string(&a.models).unwrap() == serde_json::to_string(&b.models).unwrap());
    let c = analyze_lines(&lines, &Options { seed: 1, ..opts });
    let (ta, tc) = (
        a.models[0].lengths[0].threshold.as_ref().unwrap(),
        c.models[0].lengths[0].threshold.as_ref().unwrap(),
    );
    assert_eq!(ta.w_t, tc.w_t);
    assert_ne!(ta.w_t_err, tc.w_t_err);
}

#[test]
fn the_record_type_reads_what_it_writes() {
    let text = line(
        "contact-length",
        Some("chord"),
        50.0,
        9,
        3.0,
        10.0,
        4.0,
        "clogged",
    );
    let r = results::parse_line(&text).unwrap();
    assert_eq!(r.label().to_string(), "contact_length/chord");
    let again = results::parse_line(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(r, again);
}

#[test]
fn two_lengths_give_an_exact_linear_fit_and_no_power_law() {
    let lines = synth(TRUTH, &[50.0, 100.0], &widths(), 100, 21);
    let a = analyze_lines(&lines, &Options::default());
    let m = &a.models[0];
    let f = m.fits.linear.as_ref().unwrap();
    assert_eq!((f.points, f.dof), (2, 0));
    assert!(f.note.contains("exact fit") && f.w_c_err > 0.0);
    // Through both points exactly.
    for e in &m.w_t {
        assert!((f.w_c + f.a / e.length - e.w_t).abs() < 1e-9);
    }
    assert!(m.fits.power_law.is_none());
    assert!(m.fits.notes.iter().any(|n| n.contains("≥ 3")));
}

#[test]
fn the_grid_estimate_can_be_the_reported_one() {
    let lines = synth(TRUTH, &LENGTHS, &widths(), 100, 31);
    let grid = analyze_lines(
        &lines,
        &Options {
            peak: PeakMethod::Grid,
            bootstrap: 200,
            ..Options::default()
        },
    );
    let parab = analyze_lines(
        &lines,
        &Options {
            bootstrap: 200,
            ..Options::default()
        },
    );
    for (g, p) in grid.models[0].lengths.iter().zip(&parab.models[0].lengths) {
        let (tg, tp) = (g.threshold.as_ref().unwrap(), p.threshold.as_ref().unwrap());
        // The same bootstrap; only the reported estimate differs.
        assert_eq!((&tg.grid, &tg.parabola), (&tp.grid, &tp.parabola));
        assert_eq!((tg.w_t, tg.w_t_err), (tg.grid.w_t, tg.grid.err));
        assert_eq!((tp.w_t, tp.w_t_err), (tp.parabola.w_t, tp.parabola.err));
        assert_eq!((tg.w_t * 4.0).fract(), 0.0, "on the 0.25 grid");
        assert!((tg.w_t - TRUTH.w_t(g.length)).abs() <= 3.0 * tg.w_t_err);
    }
    let (fg, fp) = (
        grid.models[0].fits.linear.as_ref().unwrap(),
        parab.models[0].fits.linear.as_ref().unwrap(),
    );
    assert_ne!(fg.w_c, fp.w_c);
    assert!((fg.w_c - TRUTH.w_c).abs() <= 3.0 * fg.w_c_err);
}
