//! The order parameter and the finite-size analysis (MODEL §6) of a set of discharges.
//!
//! Per model label and substrate length L, for each orifice width w: the number of discharges, ⟨h⟩ and σ_h
//! (sample standard deviation, n − 1), the same for h/h0, the jamming probability P_clog with a Wilson 95%
//! interval. Runs that hit the time limit ended neither clogged nor emptied, and failed runs (a deposition or
//! discharge stopped by an error: the overlap guard, a NaN; [`super::results::Failure`]) have no result:
//! both are counted and reported (the failures listed), and left out of every average, of P_clog and of
//! w_t.
//!
//! The threshold w_t(L) is the width where σ_h is largest (MODEL §6), on the grid of widths measured, and
//! refined by the vertex of the parabola through the largest σ_h and its two neighbours. Its uncertainty
//! comes from a bootstrap over piles: the seeds of (label, L) that have a result at some width are
//! resampled with replacement, each drawn
//! pile bringing its discharges at every width, σ_h(w) is recomputed at every width and the peak located
//! again; the spread of the B replicates is the error. The grid argmax can only take grid values, so its
//! error adds the quantisation spread Δw/√12 (Δw the local grid step) to the bootstrap's. The generator is
//! ChaCha8 seeded from the analysis seed and the (label, L), so the output is reproducible and a group's
//! numbers do not change when other groups are added.
//!
//! Lengths whose piles do not stand (median h0 below `min_h0`), or whose σ_h peaks at the first or last
//! width measured (the grid does not bracket the transition, so the "peak" is only a bound), are reported
//! but left out of the fits of w_t(L) ([`super::fit`]).
//!
//! The arches (MODEL §6.4): per model label, the clogged discharges whose record carries its arch, pooled
//! over L, give per width the mean ± sample standard deviation of the arch's grains, span and height, and
//! over all widths the distribution of the number of grains ([`ArchAnalysis`]). A clogged record without an
//! arch (no chain found, or written before records carried arches) is counted as such.

use std::collections::{BTreeMap, BTreeSet};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::fit::{self, LinearFit, Point, PowerFit};
use super::results::{ArchRecord, Dataset, FileSummary, ModelLabel, Outcome, Record, Stage};
use super::stats::{self, Z95};

/// Default lower bound of the median h0 of a length, in d.
///
/// A pile that does not stand spreads into a monolayer, h0 ≈ 1 d (one grain over the centre); two layers
/// give h0 ≈ 2 d. Below 3 d there is no heap above the orifice for an arch to hold, and h can only take the
/// values of one or two grain tops, so σ_h measures a layer count rather than a jamming transition. Three
/// grain diameters is the smallest height above the monolayer and bilayer values; it is a choice, set by
/// `--min-h0`.
pub const DEFAULT_MIN_H0: f64 = 3.0;
/// Default number of bootstrap replicates.
pub const DEFAULT_BOOTSTRAP: usize = 1000;
/// Default seed of the bootstrap generator ("granpile" in ASCII).
pub const DEFAULT_SEED: u64 = 0x6772_616e_7069_6c65;
/// Default number of histogram bins of the PDFs of h.
pub const DEFAULT_BINS: usize = 20;
/// Two widths closer than this (in d) are the same width when matching `pdf_widths`.
const WIDTH_TOL: f64 = 1e-6;

/// Which estimate of w_t is reported and fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum PeakMethod {
    /// The measured width with the largest σ_h.
    Grid,
    /// The vertex of the parabola through the largest σ_h and its two neighbours.
    Parabola,
}

/// Settings of an analysis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Options {
    /// Bootstrap replicates B (≥ 2).
    pub bootstrap: usize,
    /// Seed of the bootstrap generator.
    pub seed: u64,
    /// Lengths whose median h0 is below this (in d) are flagged and left out of the fits.
    pub min_h0: f64,
    /// Widths at which to give the PDF of h; empty: the measured widths nearest w_t and their neighbours.
    pub pdf_widths: Vec<f64>,
    /// Histogram bins of the PDFs.
    pub bins: usize,
    /// The estimate of w_t that is reported and fitted.
    pub peak: PeakMethod,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            bootstrap: DEFAULT_BOOTSTRAP,
            seed: DEFAULT_SEED,
            min_h0: DEFAULT_MIN_H0,
            pdf_widths: Vec::new(),
            bins: DEFAULT_BINS,
            peak: PeakMethod::Parabola,
        }
    }
}

/// The statistics at one width (module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WidthStats {
    /// Requested orifice width w.
    pub width: f64,
    /// The free gap, when every record at this width agrees on it.
    pub gap: Option<f64>,
    /// Discharges at this width.
    pub n: usize,
    /// Of which clogged.
    pub clogged: usize,
    /// Of which emptied.
    pub emptied: usize,
    /// Of which stopped at the time limit (excluded from the statistics below).
    pub time_limit: usize,
    /// Of which failed (excluded from the statistics below; not written when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub failed: usize,
    /// ⟨h⟩ over clogged and emptied runs.
    pub mean_h: Option<f64>,
    /// σ_h, sample standard deviation (n − 1).
    pub sd_h: Option<f64>,
    /// ⟨h/h0⟩ (runs with h0 > 0).
    pub mean_h_rel: Option<f64>,
    /// σ of h/h0.
    pub sd_h_rel: Option<f64>,
    /// Jamming probability: clogged / (clogged + emptied).
    pub p_clog: Option<f64>,
    /// Lower end of its Wilson 95% interval.
    pub p_clog_lo: Option<f64>,
    /// Upper end of its Wilson 95% interval.
    pub p_clog_hi: Option<f64>,
}

impl WidthStats {
    /// Runs in the statistics: clogged and emptied.
    pub fn used(&self) -> usize {
        self.clogged + self.emptied
    }
}

/// One estimate of the location of the σ_h peak, with its bootstrap spread.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PeakEstimate {
    /// The estimate on the full sample.
    pub w_t: f64,
    /// Its error: the bootstrap standard deviation (plus the grid quantisation for the grid estimate).
    pub err: f64,
    /// Standard deviation of the bootstrap replicates.
    pub boot_sd: f64,
    /// 16% quantile of the bootstrap replicates.
    pub q16: f64,
    /// 84% quantile of the bootstrap replicates.
    pub q84: f64,
}

/// The threshold w_t(L) (module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Threshold {
    /// Which estimate `w_t` and `w_t_err` are.
    pub method: PeakMethod,
    /// The reported w_t.
    pub w_t: f64,
    /// Its error.
    pub w_t_err: f64,
    /// The argmax on the grid.
    pub grid: PeakEstimate,
    /// The parabola vertex.
    pub parabola: PeakEstimate,
    /// The largest σ_h.
    pub sd_h_max: f64,
    /// `lowest` or `widest` when σ_h is largest at an end of the width grid (then w_t is only a bound).
    pub at_edge: Option<&'static str>,
    /// Bootstrap replicates drawn.
    pub replicates: usize,
    /// Of which had a σ_h peak (some resamples may lack the widths or the spread).
    pub replicates_with_peak: usize,
}

/// A histogram of h at one width.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pdf {
    /// Width.
    pub width: f64,
    /// Discharges in it (clogged and emptied).
    pub n: usize,
    /// Bin edges in h (bins + 1 values, from 0).
    pub edges: Vec<f64>,
    /// Counts per bin.
    pub counts: Vec<usize>,
    /// Probability density per bin: count / (n × bin width).
    pub density: Vec<f64>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// A failed task of one (model label, L): a pile whose deposition failed (all its widths), or one discharge.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailedTask {
    /// Seed of the pile.
    pub seed: u64,
    /// The width of a failed discharge; `None` for a failed deposition (every width of the pile).
    pub width: Option<f64>,
    /// The stage that failed.
    pub stage: Stage,
    /// The error's text.
    pub error: String,
}

/// Piles that emptied at one width and clogged at a wider one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NonMonotone {
    /// How many.
    pub piles: usize,
    /// Their seeds.
    pub seeds: Vec<u64>,
}

/// The analysis of one (model label, L).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LengthAnalysis {
    /// Substrate length L.
    pub length: f64,
    /// Distinct piles (seeds).
    pub piles: usize,
    /// Discharges.
    pub records: usize,
    /// Median over piles of h0.
    pub median_h0: f64,
    /// Discharges that stopped at the time limit (all widths).
    pub time_limit: usize,
    /// Records that failed (all widths, both stages; not written when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub failed: usize,
    /// Piles whose deposition failed (not written when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub failed_piles: usize,
    /// The failures: each failed pile once, each failed discharge (not written when empty).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<FailedTask>,
    /// Why this length is left out of the fits (`None`: used).
    pub excluded: Option<String>,
    /// Whether the piles do not stand (median h0 < min_h0).
    pub flagged: bool,
    /// The threshold, when σ_h has a peak.
    pub threshold: Option<Threshold>,
    /// Non-monotone piles ("expected for a stochastic arch").
    pub non_monotone: NonMonotone,
    /// Per width, in increasing w.
    pub widths: Vec<WidthStats>,
    /// PDFs of h.
    pub pdfs: Vec<Pdf>,
}

/// One entry of a model's w_t(L) list.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WtEntry {
    /// Substrate length L.
    pub length: f64,
    /// Reported threshold.
    pub w_t: f64,
    /// Its error.
    pub w_t_err: f64,
    /// Whether it is in the fits.
    pub in_fit: bool,
}

/// Both fits of one model, and why one is missing.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fits {
    /// w_t = w_c + a/L (≥ 2 usable lengths).
    pub linear: Option<LinearFit>,
    /// w_t = w_c + a L^(−ν) (≥ 3 usable lengths).
    pub power_law: Option<PowerFit>,
    /// Why a fit is missing.
    pub notes: Vec<String>,
}

/// Mean and sample standard deviation of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Moments {
    /// The mean.
    pub mean: f64,
    /// The sample standard deviation (n − 1; `None` for one value).
    pub sd: Option<f64>,
}

impl Moments {
    /// The moments of `v`, `None` when it is empty.
    pub fn of(v: &[f64]) -> Option<Self> {
        Some(Self {
            mean: stats::mean(v)?,
            sd: stats::sample_sd(v),
        })
    }
}

/// The arches of one model label at one width (all L).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArchWidthStats {
    /// Orifice width w.
    pub width: f64,
    /// Clogged discharges at this width.
    pub clogged: usize,
    /// Of which carry their arch (the statistics below are over these).
    pub with_arch: usize,
    /// Grains in the arch.
    pub grains: Option<Moments>,
    /// Edge-to-edge span, d.
    pub span: Option<Moments>,
    /// Highest grain top, d.
    pub height: Option<Moments>,
}

/// How many arches had a given number of grains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct ArchCount {
    /// Grains in the arch.
    pub grains: usize,
    /// Arches with that many.
    pub count: usize,
}

/// The arches of one model label (module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArchAnalysis {
    /// Clogged discharges (all L, all w).
    pub clogged: usize,
    /// Of which carry their arch.
    pub with_arch: usize,
    /// Grains per arch over all widths.
    pub grains: Option<Moments>,
    /// Per width with a clogged discharge, in increasing w.
    pub per_width: Vec<ArchWidthStats>,
    /// The distribution of grains per arch, every count from the fewest to the most (zeros included).
    pub histogram: Vec<ArchCount>,
}

/// The arch statistics of a model label's records (module docs).
pub fn arch_analysis(rs: &[&Record]) -> ArchAnalysis {
    let clogged: Vec<&Record> = rs
        .iter()
        .copied()
        .filter(|r| r.outcome == Outcome::Clogged)
        .collect();
    let arches =
        |rs: &[&Record]| -> Vec<ArchRecord> { rs.iter().filter_map(|r| r.arch.clone()).collect() };
    let column =
        |a: &[ArchRecord], f: fn(&ArchRecord) -> f64| -> Vec<f64> { a.iter().map(f).collect() };
    let mut widths: BTreeMap<u64, Vec<&Record>> = BTreeMap::new();
    for r in &clogged {
        // Widths are > 0, whose bit patterns order like their values.
        widths.entry(r.width.to_bits()).or_default().push(r);
    }
    let per_width = widths
        .into_iter()
        .map(|(w, rs)| {
            let a = arches(&rs);
            ArchWidthStats {
                width: f64::from_bits(w),
                clogged: rs.len(),
                with_arch: a.len(),
                grains: Moments::of(&column(&a, |a| a.grains as f64)),
                span: Moments::of(&column(&a, |a| a.span)),
                height: Moments::of(&column(&a, |a| a.height)),
            }
        })
        .collect();
    let all = arches(&clogged);
    let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
    for a in &all {
        *counts.entry(a.grains).or_default() += 1;
    }
    let histogram = match (counts.keys().next(), counts.keys().next_back()) {
        (Some(&lo), Some(&hi)) => (lo..=hi)
            .map(|g| ArchCount {
                grains: g,
                count: counts.get(&g).copied().unwrap_or(0),
            })
            .collect(),
        _ => Vec::new(),
    };
    ArchAnalysis {
        clogged: clogged.len(),
        with_arch: all.len(),
        grains: Moments::of(&column(&all, |a| a.grains as f64)),
        per_width,
        histogram,
    }
}

/// The analysis of one model label.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelAnalysis {
    /// The label, e.g. `contact_length/chord`.
    pub model: String,
    /// The model alone.
    pub model_name: &'static str,
    /// The contact-length rule.
    pub rule: Option<&'static str>,
    /// The parameter variant.
    pub variant: String,
    /// Critical width from the w_c + a/L fit.
    pub w_c: Option<f64>,
    /// Its error.
    pub w_c_err: Option<f64>,
    /// w_t per length (those with a peak).
    pub w_t: Vec<WtEntry>,
    /// The fits.
    pub fits: Fits,
    /// Per length, in increasing L.
    pub lengths: Vec<LengthAnalysis>,
    /// The clogging arches, all lengths pooled.
    pub arches: ArchAnalysis,
}

/// What was read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Inputs {
    /// Per file.
    pub files: Vec<FileSummary>,
    /// Distinct records analysed.
    pub records: usize,
    /// Identical duplicates counted once.
    pub duplicates: usize,
}

/// A complete analysis; `Display` gives the markdown report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Analysis {
    /// What was read.
    pub inputs: Inputs,
    /// The settings.
    pub settings: Options,
    /// Per model label.
    pub models: Vec<ModelAnalysis>,
    /// Things worth a look: mixed versions, inconsistent h0 of a pile, widths sharing a gap.
    pub warnings: Vec<String>,
}

/// Analyses a dataset (module docs).
pub fn analyze(data: &Dataset, opts: &Options) -> Analysis {
    let mut groups: BTreeMap<ModelLabel, BTreeMap<u64, Vec<&Record>>> = BTreeMap::new();
    for r in &data.records {
        // Lengths are > 0, whose bit patterns order like their values.
        groups
            .entry(r.label())
            .or_default()
            .entry(r.length.to_bits())
            .or_default()
            .push(r);
    }
    let mut warnings = Vec::new();
    let models = groups
        .into_iter()
        .map(|(label, lengths)| {
            let all: Vec<&Record> = lengths.values().flatten().copied().collect();
            let arches = arch_analysis(&all);
            let lengths: Vec<LengthAnalysis> = lengths
                .values()
                .map(|rs| length_analysis(&label, rs, opts, &mut warnings))
                .collect();
            model_analysis(&label, lengths, arches)
        })
        .collect();
    Analysis {
        inputs: Inputs {
            files: data.files.clone(),
            records: data.records.len(),
            duplicates: data.duplicates(),
        },
        settings: opts.clone(),
        models,
        warnings,
    }
}

fn model_analysis(
    label: &ModelLabel,
    lengths: Vec<LengthAnalysis>,
    arches: ArchAnalysis,
) -> ModelAnalysis {
    let w_t: Vec<WtEntry> = lengths
        .iter()
        .filter_map(|l| {
            l.threshold.as_ref().map(|t| WtEntry {
                length: l.length,
                w_t: t.w_t,
                w_t_err: t.w_t_err,
                in_fit: l.excluded.is_none(),
            })
        })
        .collect();
    let points: Vec<Point> = w_t
        .iter()
        .filter(|e| e.in_fit)
        .map(|e| Point {
            length: e.length,
            w_t: e.w_t,
            err: e.w_t_err,
        })
        .collect();
    let mut notes = Vec::new();
    let linear = fit::inverse_length(&points);
    if linear.is_none() {
        notes.push(format!(
            "no w_c + a/L fit: it needs ≥ 2 usable lengths, {} here",
            points.len()
        ));
    }
    let power_law = fit::power_law(&points);
    if power_law.is_none() {
        notes.push(format!(
            "no power-law fit: it needs ≥ 3 usable lengths, {} here",
            points.len()
        ));
    }
    ModelAnalysis {
        model: label.to_string(),
        model_name: label.model.name(),
        rule: label.rule.map(|r| r.name()),
        variant: label.variant.clone(),
        w_c: linear.as_ref().map(|f| f.w_c),
        w_c_err: linear.as_ref().map(|f| f.w_c_err),
        w_t,
        fits: Fits {
            linear,
            power_law,
            notes,
        },
        lengths,
        arches,
    }
}

/// One pile's discharges on the width grid: h of the clogged or emptied run at each width, if any.
type PileRow = Vec<Option<f64>>;

fn length_analysis(
    label: &ModelLabel,
    rs: &[&Record],
    opts: &Options,
    warnings: &mut Vec<String>,
) -> LengthAnalysis {
    let length = rs[0].length;
    let group = format!("{label}, L = {length}");
    let widths: Vec<f64> = rs
        .iter()
        .map(|r| r.width.to_bits())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .map(f64::from_bits)
        .collect();
    let col = |w: f64| widths.binary_search_by(|x| x.total_cmp(&w)).unwrap();
    let mut by_seed: BTreeMap<u64, Vec<&Record>> = BTreeMap::new();
    for r in rs {
        by_seed.entry(r.seed).or_default().push(r);
    }
    // One h0 per pile; a pile whose records disagree on it is suspicious (records of different piles?).
    // A failed deposition has no h0: its pile is left out.
    let mut pile_h0 = Vec::with_capacity(by_seed.len());
    let mut bad_h0 = Vec::new();
    for (seed, prs) in &by_seed {
        let h0: Vec<f64> = prs.iter().filter_map(|r| r.h0).collect();
        let h0s: BTreeSet<u64> = h0.iter().map(|h| h.to_bits()).collect();
        if h0s.len() > 1 {
            bad_h0.push(*seed);
        }
        pile_h0.extend(stats::median(&h0));
    }
    if !bad_h0.is_empty() {
        warnings.push(format!(
            "{group}: {} pile(s) with different h0 at different widths (seeds {}); every width should \
             discharge the same recorded pile",
            bad_h0.len(),
            list(&bad_h0)
        ));
    }
    for (what, values) in [
        ("versions", distinct(rs.iter().map(|r| r.version.as_str()))),
        ("engines", distinct(rs.iter().map(|r| r.engine.as_str()))),
    ] {
        if values.len() > 1 {
            warnings.push(format!("{group}: mixes {what} {}", values.join(", ")));
        }
    }
    // 0 when every pile failed (then the length is left out of the fits for that reason).
    let median_h0 = stats::median(&pile_h0).unwrap_or(0.0);
    let mut failures = Vec::new();
    for (seed, prs) in &by_seed {
        let mut pile_failed = false;
        for r in prs {
            let Some(f) = &r.failure else { continue };
            match f.stage {
                Stage::Deposition if pile_failed => continue,
                Stage::Deposition => pile_failed = true,
                Stage::Discharge => {}
            }
            failures.push(FailedTask {
                seed: *seed,
                width: (f.stage == Stage::Discharge).then_some(r.width),
                stage: f.stage,
                error: f.error.clone(),
            });
        }
    }
    failures.sort_by(|a, b| {
        (a.seed, a.width.unwrap_or(0.0))
            .partial_cmp(&(b.seed, b.width.unwrap_or(0.0)))
            .unwrap()
    });
    let failed_piles = failures
        .iter()
        .filter(|f| f.stage == Stage::Deposition)
        .count();

    // Per width.
    let mut table = Vec::with_capacity(widths.len());
    for &w in &widths {
        let at: Vec<&&Record> = rs.iter().filter(|r| r.width == w).collect();
        let used: Vec<&&Record> = at
            .iter()
            .copied()
            .filter(|r| r.outcome.is_result())
            .collect();
        let hs: Vec<f64> = used.iter().filter_map(|r| r.h).collect();
        let rel: Vec<f64> = used
            .iter()
            .filter_map(|r| match (r.h, r.h0) {
                (Some(h), Some(h0)) if h0 > 0.0 => Some(h / h0),
                _ => None,
            })
            .collect();
        let count = |o: Outcome| at.iter().filter(|r| r.outcome == o).count();
        let clogged = used
            .iter()
            .filter(|r| r.outcome == Outcome::Clogged)
            .count();
        let gaps: BTreeSet<Option<u64>> = at.iter().map(|r| r.gap.map(f64::to_bits)).collect();
        if gaps.len() > 1 {
            warnings.push(format!("{group}, w = {w}: the records disagree on the gap"));
        }
        let wilson = stats::wilson(clogged, used.len(), Z95);
        table.push(WidthStats {
            width: w,
            gap: if gaps.len() == 1 { at[0].gap } else { None },
            n: at.len(),
            clogged,
            emptied: used.len() - clogged,
            time_limit: count(Outcome::TimeLimit),
            failed: count(Outcome::Failed),
            mean_h: stats::mean(&hs),
            sd_h: stats::sample_sd(&hs),
            mean_h_rel: stats::mean(&rel),
            sd_h_rel: stats::sample_sd(&rel),
            p_clog: (!used.is_empty()).then(|| clogged as f64 / used.len() as f64),
            p_clog_lo: wilson.map(|w| w.0),
            p_clog_hi: wilson.map(|w| w.1),
        });
    }
    let mut shared: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for t in &table {
        if let Some(g) = t.gap {
            shared.entry(g.to_bits()).or_default().push(t.width);
        }
    }
    for (g, ws) in shared.iter().filter(|(_, ws)| ws.len() > 1) {
        warnings.push(format!(
            "{group}: widths {} open the same gap {} (the same discharge, counted at each)",
            list(ws),
            f64::from_bits(*g)
        ));
    }

    // The pile × width matrix for the bootstrap and the monotonicity count.
    let mut rows: Vec<PileRow> = Vec::with_capacity(by_seed.len());
    let mut non_monotone = Vec::new();
    for (seed, prs) in &by_seed {
        let mut row = vec![None; widths.len()];
        let (mut first_emptied, mut last_clogged) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in prs {
            match r.outcome {
                Outcome::TimeLimit | Outcome::Failed => continue,
                Outcome::Emptied => first_emptied = first_emptied.min(r.width),
                Outcome::Clogged => last_clogged = last_clogged.max(r.width),
            }
            row[col(r.width)] = r.h;
        }
        if first_emptied < last_clogged {
            non_monotone.push(*seed);
        }
        // A pile without a result at any width (its deposition failed) is not resampled: it would only
        // thin the replicates.
        if row.iter().any(Option::is_some) {
            rows.push(row);
        }
    }

    let sd: Vec<Option<f64>> = table.iter().map(|t| t.sd_h).collect();
    let threshold = locate(&widths, &sd).map(|peak| {
        let mut rng = ChaCha8Rng::seed_from_u64(
            opts.seed
                ^ xxhash_rust::xxh3::xxh3_64(format!("{label}|{}", length.to_bits()).as_bytes()),
        );
        let (mut grid, mut parab) = (Vec::new(), Vec::new());
        let mut mult = vec![0u32; rows.len()];
        let mut sd_b = vec![None; widths.len()];
        for _ in 0..opts.bootstrap {
            mult.iter_mut().for_each(|m| *m = 0);
            for _ in 0..rows.len() {
                mult[stats::index(&mut rng, rows.len())] += 1;
            }
            for (j, s) in sd_b.iter_mut().enumerate() {
                *s = weighted_sd(&rows, &mult, j);
            }
            if let Some(p) = locate(&widths, &sd_b) {
                grid.push(p.grid);
                parab.push(p.parabola);
            }
        }
        let step = local_step(&widths, peak.k);
        let estimate = |w_t: f64, reps: &mut Vec<f64>, quantum: f64| {
            reps.sort_by(f64::total_cmp);
            let boot_sd = stats::sample_sd(reps).unwrap_or(0.0);
            PeakEstimate {
                w_t,
                err: (boot_sd * boot_sd + quantum * quantum).sqrt(),
                boot_sd,
                q16: stats::quantile_sorted(reps, 0.16).unwrap_or(w_t),
                q84: stats::quantile_sorted(reps, 0.84).unwrap_or(w_t),
            }
        };
        let grid_est = estimate(peak.grid, &mut grid, step / 12f64.sqrt());
        let mut parab_est = estimate(peak.parabola, &mut parab, 0.0);
        // A spread of exactly zero would give the point an infinite weight in the fits.
        let floor = 1e-3 * step;
        if parab_est.err < floor {
            warnings.push(format!(
                "{group}: the bootstrap spread of the parabola vertex is {:.2e}; its error is raised to \
                 {floor:.2e} (10⁻³ of the grid step)",
                parab_est.err
            ));
            parab_est.err = floor;
        }
        let reported = match opts.peak {
            PeakMethod::Grid => &grid_est,
            PeakMethod::Parabola => &parab_est,
        };
        Threshold {
            method: opts.peak,
            w_t: reported.w_t,
            w_t_err: reported.err,
            sd_h_max: sd[peak.k].unwrap_or(0.0),
            at_edge: peak.edge,
            replicates: opts.bootstrap,
            replicates_with_peak: grid.len(),
            grid: grid_est,
            parabola: parab_est,
        }
    });

    let flagged = !pile_h0.is_empty() && median_h0 < opts.min_h0;
    let excluded = if pile_h0.is_empty() {
        Some(format!(
            "every pile's deposition failed ({} piles): no result",
            by_seed.len()
        ))
    } else if flagged {
        Some(format!(
            "median h0 = {median_h0:.3} d < {} d (min h0): the piles do not stand",
            opts.min_h0
        ))
    } else {
        match &threshold {
            None => Some("σ_h has no peak (no spread at any width)".into()),
            Some(t) => t.at_edge.map(|e| {
                format!("σ_h is largest at the {e} width measured: the grid does not bracket w_t")
            }),
        }
    };

    // PDFs.
    let pdf_widths: Vec<f64> = if opts.pdf_widths.is_empty() {
        match &threshold {
            Some(t) => {
                let k = nearest(&widths, t.w_t);
                widths[k.saturating_sub(1)..(k + 2).min(widths.len())].to_vec()
            }
            None => Vec::new(),
        }
    } else {
        let mut found = Vec::new();
        let mut missing = Vec::new();
        for &w in &opts.pdf_widths {
            let k = nearest(&widths, w);
            if (widths[k] - w).abs() < WIDTH_TOL {
                found.push(widths[k]);
            } else {
                missing.push(w);
            }
        }
        if !missing.is_empty() {
            warnings.push(format!(
                "{group}: no discharge at the PDF width(s) {}",
                list(&missing)
            ));
        }
        found
    };
    let h_max = rs
        .iter()
        .flat_map(|r| [r.h0, r.h])
        .flatten()
        .fold(0.0, f64::max);
    let h_max = if h_max > 0.0 { h_max } else { 1.0 };
    let pdfs = pdf_widths
        .iter()
        .map(|&w| {
            let hs: Vec<f64> = rows.iter().filter_map(|row| row[col(w)]).collect();
            histogram(w, &hs, h_max, opts.bins)
        })
        .collect();

    LengthAnalysis {
        length,
        piles: by_seed.len(),
        records: rs.len(),
        median_h0,
        time_limit: table.iter().map(|t| t.time_limit).sum(),
        failed: table.iter().map(|t| t.failed).sum(),
        failed_piles,
        failures,
        excluded,
        flagged,
        threshold,
        non_monotone: NonMonotone {
            piles: non_monotone.len(),
            seeds: non_monotone,
        },
        widths: table,
        pdfs,
    }
}

/// The σ_h peak on a width grid.
struct Peak {
    /// Index of the largest σ_h.
    k: usize,
    /// Its width.
    grid: f64,
    /// The parabola vertex (the grid width at an edge).
    parabola: f64,
    /// `lowest` / `widest` when the largest σ_h is at an end of the widths that have one.
    edge: Option<&'static str>,
}

/// Locates the largest σ_h (first of equal ones), `None` when no width has a positive σ_h.
fn locate(widths: &[f64], sd: &[Option<f64>]) -> Option<Peak> {
    let valid: Vec<usize> = (0..widths.len()).filter(|&j| sd[j].is_some()).collect();
    let mut best: Option<usize> = None;
    for (i, &j) in valid.iter().enumerate() {
        if best.is_none_or(|b| sd[j] > sd[valid[b]]) {
            best = Some(i);
        }
    }
    let i = best?;
    let k = valid[i];
    let top = sd[k].unwrap();
    if top.is_nan() || top <= 0.0 {
        return None;
    }
    let edge = if i == 0 {
        Some("lowest")
    } else if i == valid.len() - 1 {
        Some("widest")
    } else {
        None
    };
    let parabola = match edge {
        Some(_) => widths[k],
        None => {
            let p = |j: usize| (widths[j], sd[j].unwrap());
            stats::parabola_vertex(p(valid[i - 1]), p(k), p(valid[i + 1]))
        }
    };
    Some(Peak {
        k,
        grid: widths[k],
        parabola,
        edge,
    })
}

/// σ_h at width column `j` of a bootstrap resample where pile i is drawn `mult[i]` times.
fn weighted_sd(rows: &[PileRow], mult: &[u32], j: usize) -> Option<f64> {
    let (mut n, mut sum) = (0u64, 0.0);
    for (row, &m) in rows.iter().zip(mult) {
        if let (Some(h), true) = (row[j], m > 0) {
            n += m as u64;
            sum += m as f64 * h;
        }
    }
    if n < 2 {
        return None;
    }
    let mean = sum / n as f64;
    let ss: f64 = rows
        .iter()
        .zip(mult)
        .filter_map(|(row, &m)| row[j].map(|h| m as f64 * (h - mean) * (h - mean)))
        .sum();
    Some((ss / (n - 1) as f64).sqrt())
}

/// The grid step around index k: half the distance between its neighbours (one-sided at an end).
fn local_step(widths: &[f64], k: usize) -> f64 {
    match widths.len() {
        0 | 1 => 0.0,
        n => {
            let lo = widths[k.saturating_sub(1)];
            let hi = widths[(k + 1).min(n - 1)];
            let spans = (k > 0) as usize + (k + 1 < n) as usize;
            (hi - lo) / spans as f64
        }
    }
}

/// Index of the grid width nearest w.
fn nearest(widths: &[f64], w: f64) -> usize {
    (0..widths.len())
        .min_by(|&a, &b| (widths[a] - w).abs().total_cmp(&(widths[b] - w).abs()))
        .unwrap()
}

fn histogram(width: f64, hs: &[f64], h_max: f64, bins: usize) -> Pdf {
    let bins = bins.max(1);
    let bin = h_max / bins as f64;
    let mut counts = vec![0; bins];
    for &h in hs {
        counts[((h / bin) as usize).min(bins - 1)] += 1;
    }
    let n = hs.len();
    Pdf {
        width,
        n,
        edges: (0..=bins).map(|k| k as f64 * bin).collect(),
        density: counts
            .iter()
            .map(|&c| {
                if n > 0 {
                    c as f64 / (n as f64 * bin)
                } else {
                    0.0
                }
            })
            .collect(),
        counts,
    }
}

fn distinct<'a>(it: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in it {
        *counts.entry(s).or_default() += 1;
    }
    counts
        .into_iter()
        .map(|(s, c)| format!("{s} ({c})"))
        .collect()
}

fn list<T: std::fmt::Display>(v: &[T]) -> String {
    const MAX: usize = 10;
    let mut s: Vec<String> = v.iter().take(MAX).map(|x| x.to_string()).collect();
    if v.len() > MAX {
        s.push(format!("… {} more", v.len() - MAX));
    }
    s.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_finds_interior_and_edge_peaks() {
        let w = [1.0, 2.0, 3.0, 4.0];
        let p = locate(&w, &[Some(0.1), Some(0.5), Some(0.4), None]).unwrap();
        assert_eq!((p.k, p.grid, p.edge), (1, 2.0, None));
        // Vertex of the parabola through (1, .1), (2, .5), (3, .4): s01 = .4, c = (-.1 - .4)/2 = -.25,
        // x = 1.5 + .4/.5 = 2.3.
        assert!((p.parabola - 2.3).abs() < 1e-12, "{}", p.parabola);
        // The last width with a σ_h is an edge even when a later width has none.
        let p = locate(&w, &[Some(0.1), Some(0.2), Some(0.4), None]).unwrap();
        assert_eq!((p.grid, p.edge, p.parabola), (3.0, Some("widest"), 3.0));
        assert!(locate(&w, &[Some(0.0), Some(0.0), None, None]).is_none());
        // Widths without σ_h are skipped as neighbours.
        let p = locate(&w, &[Some(0.1), None, Some(0.5), Some(0.4)]).unwrap();
        assert_eq!((p.grid, p.edge), (3.0, None));
    }

    #[test]
    fn weighted_sd_equals_the_sd_of_the_repeated_sample() {
        let rows = vec![
            vec![Some(1.0)],
            vec![Some(4.0)],
            vec![None],
            vec![Some(2.0)],
        ];
        let got = weighted_sd(&rows, &[2, 0, 3, 1], 0).unwrap();
        let want = stats::sample_sd(&[1.0, 1.0, 2.0]).unwrap();
        assert!((got - want).abs() < 1e-15);
        assert_eq!(weighted_sd(&rows, &[0, 1, 0, 0], 0), None);
    }

    #[test]
    fn local_step_and_histogram() {
        let w = [1.0, 1.5, 2.0, 3.0];
        assert_eq!(local_step(&w, 0), 0.5);
        assert_eq!(local_step(&w, 2), 0.75);
        assert_eq!(local_step(&w, 3), 1.0);
        let p = histogram(2.0, &[0.0, 0.4, 5.0, 10.0], 10.0, 5);
        assert_eq!(p.counts, vec![2, 0, 1, 0, 1]);
        let total: f64 = p.density.iter().map(|d| d * 2.0).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
}
