//! `granpile tradeoff`: what each speed knob costs in accuracy, measured on the quantities the study cares
//! about (docs/TRADEOFF.md, MODEL §4.8).
//!
//! Each row changes one knob from the MODEL's defaults (or applies a fidelity preset), and is measured on
//! three levels against the reference row, the `accurate` preset:
//! 1. **two grains** (rows that change the integration): restitution and contact duration of a head-on
//!    impact, spin after a 50° oblique impact, each the worst over four phases of first contact within a step;
//!    here the reference is the same laws at 1000 steps per half period, itself exact to ~1e-6 (restitution,
//!    duration) and ~1e-4 (spin: the stick-slip transition depends on the phase);
//! 2. **piles**: the sweep's piles over the same seeds (fixed model): grains in the pile, h0, free-surface
//!    angle and coordination number, as mean ± standard error over seeds;
//! 3. **discharges**: ⟨h/h0⟩(w) over the common widths and w_t with its bootstrap error (`study::analyze`).
//!
//! A difference is *resolved* when it exceeds twice its standard error (the row's and the reference's
//! combined); otherwise the table says it is within the sampling spread. Cost is the time of a pile and
//! of a discharge (medians over the row's tasks, each task single-threaded) and the speed-up of the row's
//! whole work (every pile and its coarse-width discharges) over the reference's. Times are the CPU time of each
//! task on its sweep thread (the sweep records it), so the costs do not depend on what else the machine runs;
//! wall time stands in only for a task without a recorded CPU time (a pile resumed from a partial checkpoint).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use serde_json::{json, Value};

use granpile_hooks::normal::NormalConfig;
use granpile_hooks::rolling::RollingConfig;
use granpile_hooks::tangential::TangentialConfig;
use granpile_hooks::{ContactLaws, GrainExtremes, LawConfig};

use crate::engine::{self, EngineKind, Precision, Setup};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::fsio::{atomic_write, write_json};
use crate::progress::ProgressMode;
use crate::protocol::Fidelity;
use crate::state::{GrainSpec, Grains};
use crate::study::sweep::{self, pile_checkpoint, Shard, SweepConfig, SweepOptions};
use crate::study::{self, stats, Options as AnalysisOptions};

/// The reference row's name.
pub const REFERENCE: &str = "accurate";
/// The sweep's model (the study's fixed rolling-resistance model: every sub-law active).
const MODEL: &str = "fixed";

/// One row of the table: a knob and its setting, as merge patches over the pile scenario and the discharge
/// settings, and the two-grain setting it implies (when it changes the integration).
#[derive(Clone, Debug)]
pub struct Row {
    /// Variant name in the sweep.
    pub name: &'static str,
    /// The knob.
    pub knob: &'static str,
    /// The setting, in words.
    pub setting: &'static str,
    /// Merge patch over the deposition scenario.
    pub scenario: Value,
    /// Merge patch over the discharge settings.
    pub discharge: Option<Value>,
    /// The integration it implies for the two-grain tests.
    pub two_grain: Option<Integration>,
}

/// How a two-grain test is integrated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Integration {
    /// Steps per half period of the fastest mode.
    pub resolution: f64,
    /// Engine.
    pub engine: EngineKind,
    /// k_n.
    pub k_n: f64,
}

const DEFAULT_INTEGRATION: Integration = Integration {
    resolution: 50.0,
    engine: EngineKind::Native,
    k_n: 1000.0,
};

fn preset_row(f: Fidelity, setting: &'static str) -> Row {
    Row {
        name: f.name(),
        knob: "preset",
        setting,
        scenario: f.deposition_patch(),
        discharge: Some(f.discharge_patch()),
        two_grain: Some(Integration {
            resolution: f.dt_resolution(),
            ..DEFAULT_INTEGRATION
        }),
    }
}

fn resolution_row(name: &'static str, setting: &'static str, steps: f64) -> Row {
    Row {
        name,
        knob: "dt",
        setting,
        scenario: json!({"deposition": {"dt_resolution": steps}}),
        discharge: None,
        two_grain: Some(Integration {
            resolution: steps,
            ..DEFAULT_INTEGRATION
        }),
    }
}

fn equilibrium_row(name: &'static str, setting: &'static str, factor: f64) -> Row {
    let d = crate::protocol::EquilibriumConfig::default();
    let eq = json!({
        "kinetic_energy": d.kinetic_energy * factor,
        "force": d.force * factor,
        "torque": d.torque * factor,
        "substrate_vertical": d.substrate_vertical * factor,
        "substrate_horizontal": d.substrate_horizontal * factor,
    });
    Row {
        name,
        knob: "equilibrium thresholds",
        setting,
        scenario: json!({"deposition": {"equilibrium": eq.clone()}}),
        discharge: Some(json!({ "equilibrium": eq })),
        two_grain: None,
    }
}

/// Every row, the reference first.
pub fn rows() -> Vec<Row> {
    vec![
        preset_row(
            Fidelity::Accurate,
            "preset `accurate`: 100 steps per half period, thresholds ÷10",
        ),
        preset_row(
            Fidelity::Balanced,
            "preset `balanced` = the MODEL defaults (50 steps, MODEL thresholds)",
        ),
        preset_row(
            Fidelity::Fast,
            "preset `fast`: 25 steps per half period, thresholds ×10",
        ),
        resolution_row("dt200", "dt: 200 steps per half period (dt ÷4)", 200.0),
        resolution_row("dt25", "dt: 25 steps per half period (dt ×2)", 25.0),
        resolution_row("dt12", "dt: 12.5 steps per half period (dt ×4)", 12.5),
        Row {
            name: "rapier",
            knob: "engine",
            setting: "Rapier engine (rapier2d detection)",
            scenario: json!({"engine": "rapier"}),
            discharge: None,
            two_grain: Some(Integration {
                engine: EngineKind::Rapier,
                ..DEFAULT_INTEGRATION
            }),
        },
        Row {
            name: "skin0.05",
            knob: "neighbour skin",
            setting: "Verlet skin 0.05 d (default 0.2)",
            scenario: json!({"deposition": {"skin": 0.05}}),
            discharge: None,
            two_grain: None,
        },
        Row {
            name: "skin0.5",
            knob: "neighbour skin",
            setting: "Verlet skin 0.5 d",
            scenario: json!({"deposition": {"skin": 0.5}}),
            discharge: None,
            two_grain: None,
        },
        equilibrium_row("eq-x10", "equilibrium thresholds ×10", 10.0),
        equilibrium_row("eq-div10", "equilibrium thresholds ÷10", 0.1),
        Row {
            name: "kn1e4",
            knob: "k_n",
            setting: "k_n = 10⁴ (stiffer; dt follows)",
            scenario: json!({"laws": {"normal": {"k_n": 1e4}}}),
            discharge: None,
            two_grain: Some(Integration {
                k_n: 1e4,
                ..DEFAULT_INTEGRATION
            }),
        },
        Row {
            name: "kn1e2",
            knob: "k_n",
            setting: "k_n = 10² (softer; dt follows)",
            scenario: json!({"laws": {"normal": {"k_n": 100.0}}}),
            discharge: None,
            two_grain: Some(Integration {
                k_n: 100.0,
                ..DEFAULT_INTEGRATION
            }),
        },
    ]
}

/// The sweep behind the pile and discharge levels.
pub fn sweep_config(quick: bool) -> Result<SweepConfig> {
    let (length, seeds, to) = if quick { (25, 6, 6.0) } else { (50, 16, 9.0) };
    let variants: Vec<Value> = rows()
        .iter()
        .map(|r| {
            let mut v = json!({"name": r.name, "description": r.setting, "scenario": r.scenario});
            if let Some(d) = &r.discharge {
                v["discharge"] = d.clone();
            }
            v
        })
        .collect();
    let cfg = json!({
        "description": format!("granpile tradeoff{}: one knob at a time, fixed model, L = {length}", if quick { " --quick" } else { "" }),
        "models": [MODEL],
        "lengths": [length],
        "seeds": {"first": 1, "count": seeds},
        "widths": {"from": 1.0, "to": to, "step": 1.0},
        "refine": {"step": 0.2, "span": 0.6},
        "baseline": false,
        "variants": variants,
    });
    SweepConfig::from_json(&cfg.to_string())
}

/// `granpile tradeoff` options.
#[derive(Clone, Debug)]
pub struct TradeoffOptions {
    /// Output folder (the sweep's files, the report, the plot).
    pub out: PathBuf,
    /// The small version: L = 25, 6 seeds, widths 1..6 (minutes); else L = 50, 16 seeds, widths 1..9.
    pub quick: bool,
    /// Worker threads.
    pub jobs: usize,
    /// Progress display.
    pub progress: ProgressMode,
    /// Stop request.
    pub cancel: Arc<AtomicBool>,
}

/// Mean ± standard error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// Mean.
    pub mean: f64,
    /// Standard error of the mean (0 with one value).
    pub se: f64,
    /// Number of values.
    pub n: usize,
}

impl Estimate {
    /// No values: NaN, shown as "–".
    pub const NONE: Self = Self {
        mean: f64::NAN,
        se: f64::NAN,
        n: 0,
    };

    /// Of a sample; `None` when empty.
    pub fn of(v: &[f64]) -> Option<Self> {
        let mean = stats::mean(v)?;
        let se = stats::sample_sd(v).map_or(0.0, |sd| sd / (v.len() as f64).sqrt());
        Some(Self {
            mean,
            se,
            n: v.len(),
        })
    }

    /// self − reference, with the combined standard error.
    pub fn minus(&self, reference: &Estimate) -> Difference {
        Difference {
            delta: self.mean - reference.mean,
            se: self.se.hypot(reference.se),
        }
    }
}

/// A difference from the reference and its standard error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// The difference.
    pub delta: f64,
    /// Its standard error.
    pub se: f64,
}

impl Difference {
    /// The difference exceeds twice its standard error.
    pub fn resolved(&self) -> bool {
        self.delta.abs() > 2.0 * self.se
    }
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.delta.is_finite() {
            return write!(f, "–");
        }
        let p = if self.se > 0.0 {
            (2 - self.se.log10().floor() as i32).clamp(0, 6) as usize
        } else {
            3
        };
        write!(f, "{:+.p$} ± {:.p$}", self.delta, self.se)?;
        if !self.resolved() {
            write!(f, " (within spread)")?;
        }
        Ok(())
    }
}

/// The two-grain measurements of one integration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TwoGrain {
    /// The integration.
    pub integration: Integration,
    /// Restitution of the head-on impact (worst phase's).
    pub restitution: f64,
    /// Contact duration of the head-on impact, in sqrt(d/g).
    pub duration: f64,
    /// Spin after the 50° impact.
    pub spin: f64,
    /// Largest |error| over the phases against the fine reference: restitution, duration / t_c, spin.
    pub err_restitution: f64,
    /// See `err_restitution` (relative to the reference duration).
    pub err_duration: f64,
    /// See `err_restitution` (relative to the reference spin).
    pub err_spin: f64,
}

/// Pile statistics of one row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PileStats {
    /// Grains in the pile.
    pub grains: Estimate,
    /// h0, in d.
    pub h0: Estimate,
    /// Free-surface angle, degrees.
    pub angle: Option<Estimate>,
    /// Mean contacts per free grain of the pile (substrate contacts included).
    pub coordination: Estimate,
    /// Median CPU time of a deposition, s (module docs).
    pub deposition_s: f64,
    /// Median CPU time of a discharge, s.
    pub discharge_s: f64,
    /// CPU time of every pile and its coarse-width discharges, s.
    pub work_s: f64,
    /// CPU time of every pile and all its discharges (refined widths included), s.
    pub total_s: f64,
    /// Deposition steps per CPU second (median).
    pub steps_per_s: f64,
    /// Steps of a deposition (median): the cost free of the machine's load.
    pub steps: f64,
    /// Piles that did not reach equilibrium within the relaxation's time limit (no discharges; their grains,
    /// h0 and angle are of the state at the limit, their coordination is not counted).
    pub unsettled: usize,
    /// Piles whose deposition failed (the overlap guard, a non-finite value: no pile, no discharges).
    pub failed: usize,
    /// The first failed pile's error, which names the step, the grains and the fix.
    pub failure: Option<String>,
}

impl PileStats {
    /// Whether no pile of the row stands (every deposition failed): the row has no cost and no errors.
    pub fn none_stand(&self) -> bool {
        self.grains.n == 0
    }
}

/// One measured row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowResult {
    /// Variant name.
    pub name: String,
    /// The knob.
    pub knob: String,
    /// The setting.
    pub setting: String,
    /// Two-grain level, for rows that change the integration.
    pub two_grain: Option<TwoGrain>,
    /// Pile level.
    pub piles: PileStats,
    /// w_t and its bootstrap error, if the row has a threshold.
    pub w_t: Option<(f64, f64)>,
    /// ⟨h/h0⟩ per coarse width: (w, mean, standard error).
    pub h_rel: Vec<(f64, f64, f64)>,
    /// Differences from the reference: grains, h0, angle, coordination, w_t.
    pub vs_reference: Option<Deltas>,
    /// Work of the reference over this row's.
    pub speedup: f64,
}

/// Differences of a row from the reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Deltas {
    /// Grains in the pile.
    pub grains: Difference,
    /// h0.
    pub h0: Difference,
    /// Free-surface angle.
    pub angle: Option<Difference>,
    /// Coordination number.
    pub coordination: Difference,
    /// w_t.
    pub w_t: Option<Difference>,
    /// Largest |Δ⟨h/h0⟩| / its standard error over the common widths, and that |Δ⟨h/h0⟩|.
    pub h_rel_worst: Option<(f64, f64)>,
}

/// The whole measurement.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TradeoffReport {
    /// `granpile tradeoff` or `granpile tradeoff --quick`.
    pub command: String,
    /// L of the sweep.
    pub length: f64,
    /// Seeds per row.
    pub seeds: usize,
    /// Rows, the reference first.
    pub rows: Vec<RowResult>,
    /// Wall time of this invocation, s (of a rerun that only regenerates the report: seconds).
    pub wall_s: f64,
    /// CPU time of all the measurement's piles and discharges, s, whichever invocation ran them.
    pub cpu_s: f64,
    /// Worker threads.
    pub jobs: usize,
}

/// Runs the measurement (module docs) into `opts.out`: `sweep/` (resumable), `tradeoff.json`,
/// `TRADEOFF.md`, `tradeoff_cost_vs_error.{png,svg}`.
pub fn tradeoff(opts: &TradeoffOptions) -> Result<TradeoffReport> {
    let t0 = Instant::now();
    let cfg = sweep_config(opts.quick)?;
    let dir = opts.out.join("sweep");
    let summary = sweep::run(
        &cfg,
        &SweepOptions {
            out: dir.clone(),
            jobs: opts.jobs,
            shard: Shard::ALL,
            progress: opts.progress,
            cancel: Arc::clone(&opts.cancel),
        },
    )?;
    if summary.interrupted {
        return Err(Error::interrupted(
            format!(
                "tradeoff stopped; its sweep keeps what is done in {} (rerun the same command to continue)",
                dir.display()
            ),
            None,
        ));
    }
    let length = cfg.lengths[0];
    let seeds = cfg.seeds.seeds();
    let coarse = cfg.widths.widths();
    let results = dir.join(sweep::RESULTS_FILE);
    let data = study::results::load(std::slice::from_ref(&results))?;
    let analysis = study::analyze(&data, &AnalysisOptions::default());
    let pile_records = sweep::pile_records(&dir)?;

    let mut two_grain_cache: BTreeMap<String, TwoGrain> = BTreeMap::new();
    let mut out = Vec::new();
    for row in rows() {
        let two_grain = match row.two_grain {
            Some(i) => {
                let key = format!("{i:?}");
                if let Some(t) = two_grain_cache.get(&key) {
                    Some(*t)
                } else {
                    let t = two_grain(i)?;
                    two_grain_cache.insert(key, t);
                    Some(t)
                }
            }
            None => None,
        };
        let piles = pile_stats(
            &dir,
            &data.records,
            &pile_records,
            row.name,
            length,
            &seeds,
            &coarse,
        )?;
        let model = analysis.models.iter().find(|m| m.variant == row.name);
        let la = model.and_then(|m| m.lengths.iter().find(|l| l.length == length));
        let w_t = la
            .and_then(|l| l.threshold.as_ref())
            .map(|t| (t.w_t, t.w_t_err));
        let h_rel = la
            .map(|l| {
                l.widths
                    .iter()
                    .filter(|w| coarse.iter().any(|c| (c - w.width).abs() < 1e-9))
                    .filter_map(|w| {
                        let (m, sd) = (w.mean_h_rel?, w.sd_h_rel.unwrap_or(0.0));
                        Some((w.width, m, sd / (w.n.max(1) as f64).sqrt()))
                    })
                    .collect()
            })
            .unwrap_or_default();
        out.push(RowResult {
            name: row.name.into(),
            knob: row.knob.into(),
            setting: row.setting.into(),
            two_grain,
            piles,
            w_t,
            h_rel,
            vs_reference: None,
            speedup: 1.0,
        });
    }
    let reference = out[0].clone();
    for r in out.iter_mut().skip(1) {
        r.speedup = reference.piles.work_s / r.piles.work_s; // NaN for a row whose piles all failed
        r.vs_reference = Some(deltas(r, &reference));
    }
    let report = TradeoffReport {
        command: format!(
            "granpile tradeoff{}",
            if opts.quick { " --quick" } else { "" }
        ),
        length,
        seeds: seeds.len(),
        wall_s: t0.elapsed().as_secs_f64(),
        cpu_s: out.iter().map(|r| r.piles.total_s).sum(),
        rows: out,
        jobs: opts.jobs,
    };
    write_json(&opts.out.join("tradeoff.json"), &report)?;
    atomic_write(&opts.out.join("TRADEOFF.md"), report.to_string().as_bytes())?;
    plot::write(&report, &opts.out)?;
    Ok(report)
}

fn deltas(r: &RowResult, reference: &RowResult) -> Deltas {
    let (p, q) = (&r.piles, &reference.piles);
    let w_t = match (r.w_t, reference.w_t) {
        (Some((a, ea)), Some((b, eb))) => Some(Difference {
            delta: a - b,
            se: ea.hypot(eb),
        }),
        _ => None,
    };
    let h_rel_worst = r
        .h_rel
        .iter()
        .filter_map(|&(w, m, se)| {
            let &(_, m0, se0) = reference.h_rel.iter().find(|x| (x.0 - w).abs() < 1e-9)?;
            let d = (m - m0).abs();
            let s = se.hypot(se0);
            Some((
                if s > 0.0 {
                    d / s
                } else if d > 0.0 {
                    f64::INFINITY
                } else {
                    0.0
                },
                d,
            ))
        })
        .fold(None, |acc: Option<(f64, f64)>, x| match acc {
            Some(a) if a.0 >= x.0 => Some(a),
            _ => Some(x),
        });
    Deltas {
        grains: p.grains.minus(&q.grains),
        h0: p.h0.minus(&q.h0),
        angle: match (p.angle, q.angle) {
            (Some(a), Some(b)) => Some(a.minus(&b)),
            _ => None,
        },
        coordination: p.coordination.minus(&q.coordination),
        w_t,
        h_rel_worst,
    }
}

/// The pile level of one row: records of `depositions.jsonl` and `piles/*.json`, coordination from the
/// checkpoints, costs from both (CPU times, module docs).
fn pile_stats(
    dir: &Path,
    records: &[study::Record],
    piles: &[sweep::PileRecord],
    variant: &str,
    length: f64,
    seeds: &[u64],
    coarse: &[f64],
) -> Result<PileStats> {
    let (mut grains, mut h0, mut angle, mut z) = (vec![], vec![], vec![], vec![]);
    let (mut dep_s, mut steps_per_s, mut steps) = (vec![], vec![], vec![]);
    let mut unsettled = 0;
    for &seed in seeds {
        let ckpt = pile_checkpoint(dir, MODEL, None, variant, length, seed);
        let report_path = ckpt.with_extension("json");
        let Ok(text) = std::fs::read_to_string(&report_path) else {
            continue; // a pile that did not reach equilibrium has no report
        };
        let rep: Value = serde_json::from_str(&text)
            .map_err(|e| Error::input(report_path.display().to_string(), e.to_string()))?;
        let num = |k: &str| rep.get(k).and_then(Value::as_f64);
        if let (Some(g), Some(h)) = (num("grains_in_pile"), num("h0")) {
            grains.push(g);
            h0.push(h);
        }
        if let Some(a) = rep
            .get("surface")
            .and_then(|s| s.get("angle_deg"))
            .and_then(Value::as_f64)
        {
            angle.push(a);
        }
        let cpu = piles
            .iter()
            .find(|p| p.variant == variant && p.seed == seed && p.length == length)
            .and_then(|p| p.cpu_s);
        if let (Some(t), Some(s)) = (cpu.or(num("wall_time_s")), num("steps")) {
            dep_s.push(t);
            steps.push(s);
            if t > 0.0 {
                steps_per_s.push(s / t);
            }
        }
        match rep.get("outcome").and_then(Value::as_str) {
            Some("equilibrium") => {}
            // A failed pile (counted from `depositions.jsonl` below) is not an unsettled one.
            Some("failed") => continue,
            _ => {
                unsettled += 1;
                continue;
            }
        }
        let cp = Checkpoint::load(&ckpt)?;
        z.push(coordination(&cp.grains));
    }
    let failures: Vec<&sweep::PileRecord> = piles
        .iter()
        .filter(|p| p.variant == variant && p.length == length && seeds.contains(&p.seed))
        .filter(|p| p.failure.is_some())
        .collect();
    let failure = failures
        .first()
        .and_then(|p| p.failure.as_ref())
        .map(|f| f.error.clone());
    if grains.is_empty() && !failures.is_empty() {
        // Every pile failed: the row is reported as refused, with nothing to compare.
        return Ok(PileStats {
            grains: Estimate::NONE,
            h0: Estimate::NONE,
            angle: None,
            coordination: Estimate::NONE,
            deposition_s: f64::NAN,
            discharge_s: f64::NAN,
            work_s: f64::NAN,
            total_s: dep_s.iter().sum(),
            steps_per_s: f64::NAN,
            steps: f64::NAN,
            unsettled,
            failed: failures.len(),
            failure,
        });
    }
    let mine: Vec<&study::Record> = records.iter().filter(|r| r.variant == variant).collect();
    let cost = |r: &&study::Record| r.discharge_cpu_s.or(r.discharge_wall_s);
    let dis_s: Vec<f64> = mine.iter().filter_map(cost).collect();
    let coarse_dis: f64 = mine
        .iter()
        .filter(|r| coarse.iter().any(|c| (c - r.width).abs() < 1e-9))
        .filter_map(cost)
        .sum();
    let missing = |what: &str| {
        Error::input(
            "tradeoff",
            format!(
                "the row {variant} has no {what} in {}: rerun to finish its sweep",
                dir.display()
            ),
        )
    };
    Ok(PileStats {
        grains: Estimate::of(&grains).ok_or_else(|| missing("pile"))?,
        h0: Estimate::of(&h0).ok_or_else(|| missing("pile"))?,
        angle: Estimate::of(&angle),
        coordination: Estimate::of(&z).unwrap_or(Estimate::NONE),
        deposition_s: median(&dep_s),
        discharge_s: median(&dis_s),
        work_s: dep_s.iter().sum::<f64>() + coarse_dis,
        total_s: dep_s.iter().sum::<f64>() + dis_s.iter().sum::<f64>(),
        steps_per_s: median(&steps_per_s),
        steps: median(&steps),
        unsettled,
        failed: failures.len(),
        failure,
    })
}

/// The median, NaN for no values (a row without discharges).
fn median(v: &[f64]) -> f64 {
    stats::median(v).unwrap_or(f64::NAN)
}

/// Mean number of touching contacts per free grain (contacts with the substrate included); 0 without free
/// grains.
pub fn coordination(g: &Grains) -> f64 {
    let n = g.n_free;
    if n == 0 {
        return 0.0;
    }
    // Cells of the largest diameter: each grain meets only the 3×3 cells around its own.
    let r_max = g.radius.iter().copied().fold(0.0, f64::max);
    let cell = (2.0 * r_max).max(1e-9);
    let key = |i: usize| {
        (
            (g.x[i] / cell).floor() as i64,
            (g.y[i] / cell).floor() as i64,
        )
    };
    let mut cells: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for i in 0..g.x.len() {
        cells.entry(key(i)).or_default().push(i);
    }
    let mut contacts = 0usize;
    for i in 0..n {
        let (cx, cy) = key(i);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in cells.get(&(cx + dx, cy + dy)).map_or(&[][..], |v| v) {
                    if j == i {
                        continue;
                    }
                    let d = (g.x[j] - g.x[i]).hypot(g.y[j] - g.y[i]);
                    if d < g.radius[i] + g.radius[j] {
                        contacts += 1;
                    }
                }
            }
        }
    }
    contacts as f64 / n as f64
}

/// The laws of the two-grain tests: the study's laws with fixed rolling resistance at this k_n.
fn two_grain_laws(k_n: f64) -> LawConfig {
    LawConfig {
        normal: NormalConfig {
            k_n,
            e_n: Some(0.5),
            zeta: None,
        },
        tangential: TangentialConfig::default(),
        rolling: RollingConfig::fixed(0.05, 0.0),
        onset_correction: true,
    }
}

/// Restitution, duration and spin of one integration, worst phase against the fine reference (module docs).
pub fn two_grain(i: Integration) -> Result<TwoGrain> {
    let reference = Integration {
        resolution: 1000.0,
        engine: EngineKind::Native,
        k_n: i.k_n,
    };
    let (e0, t0, s0) = impacts(reference, 0.0)?;
    let (mut er, mut ed, mut es) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut worst = (e0, t0, s0);
    for k in 0..4 {
        let (e, t, s) = impacts(i, k as f64 / 4.0)?;
        if (e - e0).abs() >= er {
            worst.0 = e;
        }
        er = er.max((e - e0).abs());
        ed = ed.max(((t - t0) / t0).abs());
        es = es.max(((s - s0) / s0).abs());
        if ((t - t0) / t0).abs() >= ed {
            worst.1 = t;
        }
        if ((s - s0) / s0).abs() >= es {
            worst.2 = s;
        }
    }
    Ok(TwoGrain {
        integration: i,
        restitution: worst.0,
        duration: worst.1,
        spin: worst.2,
        err_restitution: er,
        err_duration: ed,
        err_spin: es,
    })
}

/// (restitution, contact duration) of a head-on impact and the spin after a 50° one, two free unit grains
/// at relative speed 1 without gravity; `phase` ∈ [0, 1) shifts the first contact within a step.
fn impacts(i: Integration, phase: f64) -> Result<(f64, f64, f64)> {
    let laws = ContactLaws::compile(&two_grain_laws(i.k_n))?;
    let ext = GrainExtremes {
        m_min: 1.0,
        i_min: 1.0 / 8.0,
        r_max: 0.5,
        free_pairs: true,
        r_fixed_max: 0.0,
        overlap_for_bound: 0.05,
    };
    let dt = laws.dt_for_resolution(&ext, i.resolution);
    let run = |angle_deg: f64| -> (f64, f64, f64) {
        let a = angle_deg.to_radians();
        // Relative velocity of 1 at `a` from the line of centres; the gap closes in a whole number of steps
        // plus `phase`.
        let (vn, vt) = (a.cos(), a.sin());
        let gap = (20.0 + phase) * dt * vn;
        let mut grains = Grains::new();
        let mut left = GrainSpec::at_rest([-0.5 - gap / 2.0, 0.0], 0.5, 1.0, false);
        left.velocity = [vn / 2.0, vt / 2.0];
        let mut right = GrainSpec::at_rest([0.5 + gap / 2.0, 0.0], 0.5, 1.0, false);
        right.velocity = [-vn / 2.0, -vt / 2.0];
        grains.push(&left);
        grains.push(&right);
        let mut e = engine::build(
            i.engine,
            Precision::F64,
            Setup {
                grains,
                laws: laws.clone(),
                dt,
                gravity: [0.0, 0.0],
                skin: 0.1,
            },
        );
        let (mut start, mut end) = (None, None);
        let overlap = |e: &dyn engine::Engine| {
            let g = e.grains();
            1.0 - (g.x[1] - g.x[0]).hypot(g.y[1] - g.y[0])
        };
        let mut prev = overlap(e.as_ref());
        for _ in 0..200_000 {
            e.step();
            let cur = overlap(e.as_ref());
            let t = e.time();
            if start.is_none() && cur > 0.0 {
                start = Some(t - dt * cur / (cur - prev));
            }
            if start.is_some() && cur <= 0.0 && prev > 0.0 {
                end = Some(t - dt * cur / (cur - prev));
                break;
            }
            prev = cur;
        }
        let g = e.grains();
        let s0 = g.slot(0).expect("grain 0");
        let s1 = g.slot(1).expect("grain 1");
        let v_n_after = ((g.vx[s1] - g.vx[s0]) * (g.x[s1] - g.x[s0])
            + (g.vy[s1] - g.vy[s0]) * (g.y[s1] - g.y[s0]))
            / (g.x[s1] - g.x[s0]).hypot(g.y[s1] - g.y[s0]);
        let duration = match (start, end) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        (v_n_after / vn, duration, g.omega[s0])
    };
    let (e, t, _) = run(0.0);
    let (_, _, spin) = run(50.0);
    Ok((e, t, spin))
}

mod plot {
    //! Cost against error: one point per row, one colour per knob.
    use std::path::{Path, PathBuf};

    use plotters::coord::Shift;
    use plotters::prelude::*;

    use super::TradeoffReport;
    use crate::error::Result;
    use crate::io::plot::COLOURS;
    use crate::study::plots::{e, save, Draw, Figure};

    struct CostError<'a>(&'a TradeoffReport);

    impl Figure for CostError<'_> {
        fn size(&self) -> (u32, u32) {
            (1100, 520)
        }

        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
            root.fill(&WHITE).map_err(e)?;
            let panels = root.split_evenly((1, 2));
            let knobs: Vec<&str> = {
                let mut k: Vec<&str> = self.0.rows.iter().map(|r| r.knob.as_str()).collect();
                k.dedup();
                k
            };
            type Metric = fn(&super::RowResult) -> Option<f64>;
            let metrics: [(&str, Metric); 2] = [
                ("|Δ h0| / its standard error", |r| {
                    r.vs_reference
                        .as_ref()
                        .map(|d| d.h0.delta.abs() / d.h0.se.max(1e-12))
                }),
                ("|Δ w_t| / its error", |r| {
                    r.vs_reference
                        .as_ref()
                        .and_then(|d| d.w_t)
                        .map(|d| d.delta.abs() / d.se.max(1e-12))
                }),
            ];
            for (area, (label, metric)) in panels.iter().zip(metrics) {
                let pts: Vec<(f64, f64, usize)> = self
                    .0
                    .rows
                    .iter()
                    .skip(1)
                    .filter_map(|r| {
                        let y = metric(r).filter(|y| y.is_finite())?;
                        let k = knobs.iter().position(|k| *k == r.knob)?;
                        Some((r.speedup, y, k)).filter(|p| p.0.is_finite() && p.0 > 0.0)
                    })
                    .collect();
                let x1 = pts.iter().map(|p| p.0).fold(2.0, f64::max) * 1.2;
                let x0 = pts.iter().map(|p| p.0).fold(0.5, f64::min) / 1.2;
                let y1 = pts.iter().map(|p| p.1).fold(3.0, f64::max) * 1.1;
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("speed-up vs {label}"), ("sans-serif", 18))
                    .margin(12)
                    .x_label_area_size(40)
                    .y_label_area_size(50)
                    .build_cartesian_2d((x0..x1).log_scale(), 0.0..y1)
                    .map_err(e)?;
                chart
                    .configure_mesh()
                    .x_desc("speed-up in CPU time over the reference (accurate)")
                    .y_desc(label)
                    .label_style(("sans-serif", 13))
                    .draw()
                    .map_err(e)?;
                chart
                    .draw_series(LineSeries::new(vec![(x0, 2.0), (x1, 2.0)], BLACK.mix(0.4)))
                    .map_err(e)?;
                for (k, knob) in knobs.iter().enumerate() {
                    let c = COLOURS[k % COLOURS.len()];
                    let mine: Vec<(f64, f64)> = pts
                        .iter()
                        .filter(|p| p.2 == k)
                        .map(|p| (p.0, p.1))
                        .collect();
                    if mine.is_empty() {
                        continue;
                    }
                    chart
                        .draw_series(
                            mine.iter()
                                .map(|&(x, y)| Circle::new((x, y), 6, c.filled())),
                        )
                        .map_err(e)?
                        .label(knob.to_string())
                        .legend(move |(x, y)| Circle::new((x + 8, y), 5, c.filled()));
                }
                chart
                    .configure_series_labels()
                    .label_font(("sans-serif", 13))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(e)?;
            }
            Ok(())
        }
    }

    /// Writes `tradeoff_cost_vs_error.{png,svg}`.
    pub fn write(report: &TradeoffReport, dir: &Path) -> Result<Vec<PathBuf>> {
        save(&CostError(report), dir, "tradeoff_cost_vs_error")
    }
}

fn fmt_opt<T: fmt::Display>(x: Option<T>) -> String {
    x.map_or("–".into(), |v| v.to_string())
}

impl fmt::Display for TradeoffReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "# Speed against accuracy (`{}`)\n", self.command)?;
        writeln!(
            f,
            "Generated by `{}` ({} worker thread{}; the piles and discharges took {:.1} CPU-hours; this \
             invocation {:.0} s wall). Every row changes one knob from the MODEL \
             defaults (or applies a fidelity preset, MODEL §4.8) and is compared with the reference row, \
             `{REFERENCE}`. Piles: the fixed model at L = {} d, seeds 1–{}, the same seeds in every row. A \
             difference is shown as Δ ± its standard error and marked *(within spread)* unless it exceeds \
             twice that error: the seed-to-seed spread is the yardstick. Costs are CPU seconds of each task \
             on its (single) sweep thread, so they do not depend on what else the machine runs; the steps \
             beside them are the cost in simulation work.\n",
            self.command,
            self.jobs,
            if self.jobs == 1 { "" } else { "s" },
            self.cpu_s / 3600.0,
            self.wall_s,
            self.length,
            self.seeds
        )?;
        writeln!(f, "## Cost\n")?;
        writeln!(
            f,
            "| row | knob | setting | deposition steps (median) | deposition (CPU s, median) | discharge (CPU s, median) | \
             steps per CPU s | speed-up (CPU) |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|---|---|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| `{}` | {} | {} | {} |",
                r.name,
                r.knob,
                r.setting,
                if r.piles.none_stand() {
                    format!(
                        "{} of {} piles failed | – | – | – | –",
                        r.piles.failed, r.piles.failed
                    )
                } else {
                    format!(
                        "{:.0} | {:.2} | {:.3} | {:.0} | {:.2}×",
                        r.piles.steps,
                        r.piles.deposition_s,
                        r.piles.discharge_s,
                        r.piles.steps_per_s,
                        r.speedup
                    )
                }
            )?;
        }
        writeln!(f, "\n## Two grains (against 1000 steps per half period)\n")?;
        writeln!(
            f,
            "| row | restitution | its error | duration | rel. error | spin after 50° | rel. error |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|---|")?;
        for r in &self.rows {
            if let Some(t) = &r.two_grain {
                writeln!(
                    f,
                    "| `{}` | {:.5} | {:.1e} | {:.5} | {:.1e} | {:.4} | {:.1e} |",
                    r.name,
                    t.restitution,
                    t.err_restitution,
                    t.duration,
                    t.err_duration,
                    t.spin,
                    t.err_spin
                )?;
            }
        }
        writeln!(f, "\n## Piles (mean ± standard error over seeds)\n")?;
        writeln!(
            f,
            "*Not at rest*: piles that reached the relaxation's time limit without meeting the equilibrium \
             criteria (MODEL §5.3); their grains, h0 and angle are of the state at the limit, and they have \
             no discharges.\n"
        )?;
        writeln!(
            f,
            "| row | not at rest | grains | h0 (d) | angle (°) | coordination | Δ grains | Δ h0 | Δ angle | \
             Δ coordination |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|---|---|---|---|")?;
        let est = |e: &Estimate| {
            if e.n == 0 {
                "–".to_string()
            } else {
                format!("{:.2} ± {:.2}", e.mean, e.se)
            }
        };
        for r in &self.rows {
            let p = &r.piles;
            let d = r.vs_reference.as_ref();
            writeln!(
                f,
                "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                if p.failed > 0 {
                    format!("{} of {} ({} failed)", p.unsettled, p.grains.n, p.failed)
                } else {
                    format!("{} of {}", p.unsettled, p.grains.n)
                },
                est(&p.grains),
                est(&p.h0),
                p.angle.as_ref().map_or("–".into(), est),
                est(&p.coordination),
                fmt_opt(d.map(|d| d.grains)),
                fmt_opt(d.map(|d| d.h0)),
                fmt_opt(d.and_then(|d| d.angle)),
                fmt_opt(d.map(|d| d.coordination)),
            )?;
        }
        for r in self.rows.iter().filter(|r| r.piles.failed > 0) {
            writeln!(
                f,
                "\n**`{}`: {} of {} piles failed**, the first with: {}",
                r.name,
                r.piles.failed,
                r.piles.failed + r.piles.grains.n,
                r.piles.failure.as_deref().unwrap_or("(no message)")
            )?;
        }
        writeln!(f, "\n## Discharges\n")?;
        writeln!(
            f,
            "| row | w_t | Δ w_t | worst Δ⟨h/h0⟩ over the coarse widths (in its standard errors) |"
        )?;
        writeln!(f, "|---|---|---|---|")?;
        for r in &self.rows {
            let d = r.vs_reference.as_ref();
            writeln!(
                f,
                "| `{}` | {} | {} | {} |",
                r.name,
                r.w_t
                    .map_or("–".into(), |(w, e)| format!("{w:.2} ± {e:.2}")),
                fmt_opt(d.and_then(|d| d.w_t)),
                d.and_then(|d| d.h_rel_worst)
                    .map_or("–".into(), |(z, dh)| format!("{dh:.3} ({z:.1} σ)")),
            )?;
        }
        writeln!(
            f,
            "\n![cost against error](tradeoff_cost_vs_error.png)\n\nThe raw data: `sweep/` (results.jsonl, \
             depositions.jsonl, piles/), `tradeoff.json`."
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_has_a_unique_name_and_the_reference_comes_first() {
        let rows = rows();
        assert_eq!(rows[0].name, REFERENCE);
        let mut names: Vec<&str> = rows.iter().map(|r| r.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), rows.len());
        assert!(rows.len() >= 8);
        for quick in [true, false] {
            let cfg = sweep_config(quick).expect("the tradeoff's sweep is valid");
            assert_eq!(cfg.variants.len(), rows.len());
        }
    }

    #[test]
    fn coordination_counts_touching_neighbours_substrate_included() {
        let mut g = Grains::new();
        // Three free grains in a touching row on one fixed grain under the middle one.
        for x in [-0.99, 0.0, 0.99] {
            g.push(&GrainSpec::at_rest([x, 0.0], 0.5, 1.0, false));
        }
        g.push(&GrainSpec::at_rest([0.0, -0.99], 0.5, 1.0, true));
        // Contacts per free grain: ends 1, middle 3 (two neighbours, the fixed grain).
        assert!((coordination(&g) - 5.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn two_grain_errors_fall_with_the_resolution_and_vanish_at_the_reference() {
        let at = |resolution| {
            two_grain(Integration {
                resolution,
                ..DEFAULT_INTEGRATION
            })
            .unwrap()
        };
        // At the reference's own resolution only the phase of first contact differs (module docs).
        let exact = at(1000.0);
        assert!(
            exact.err_restitution < 1e-5 && exact.err_duration < 1e-5 && exact.err_spin < 1e-3,
            "{exact:?}"
        );
        // e_n is the restitution of the clipped law (MODEL §3.1).
        assert!((exact.restitution - 0.5).abs() < 1e-4, "{exact:?}");
        assert!(exact.spin.abs() > 0.1, "a 50° impact spins the grains");
        let (coarse, fine) = (at(12.5), at(50.0));
        assert!(fine.err_restitution < coarse.err_restitution);
        assert!(fine.err_duration < coarse.err_duration);
        assert!(fine.err_restitution < 5e-3 && fine.err_duration < 5e-3);
    }

    /// A row whose every pile failed (here: the overlap guard in the rain) is reported with its count and the
    /// first error, with no cost and no differences; a row with no pile recorded at all is an unfinished sweep.
    #[test]
    fn a_row_whose_piles_all_failed_is_reported_not_an_error() {
        use crate::study::results::{Failure, Stage};
        let dir = tempfile::tempdir().unwrap();
        let ckpt = pile_checkpoint(dir.path(), MODEL, None, "soft", 50.0, 1);
        std::fs::create_dir_all(ckpt.parent().unwrap()).unwrap();
        std::fs::write(
            ckpt.with_extension("json"),
            r#"{"outcome": "failed", "grains_in_pile": null, "h0": null}"#,
        )
        .unwrap();
        let failed = sweep::PileRecord {
            model: MODEL.into(),
            rule: None,
            variant: "soft".into(),
            length: 50.0,
            seed: 1,
            outcome: sweep::PileEnd::Failed,
            grains_in_pile: None,
            h0: None,
            angle_deg: None,
            rows: 7,
            scenario_hash: String::new(),
            wall_s: 0.02,
            cpu_s: Some(0.01),
            failure: Some(Failure {
                stage: Stage::Deposition,
                error: "deposition.overlap_guard.fixed: too deep".into(),
                step: Some(3040),
                grains: vec![],
            }),
        };
        let stats = pile_stats(dir.path(), &[], &[failed], "soft", 50.0, &[1], &[1.0]).unwrap();
        assert!(stats.none_stand());
        assert_eq!((stats.failed, stats.unsettled), (1, 0));
        assert_eq!(
            stats.failure.as_deref(),
            Some("deposition.overlap_guard.fixed: too deep")
        );
        assert!(stats.work_s.is_nan(), "no cost for a row without piles");
        // Nothing recorded for a row: the sweep is unfinished.
        let err = pile_stats(dir.path(), &[], &[], "other", 50.0, &[1], &[1.0]).unwrap_err();
        assert!(err.to_string().contains("rerun to finish"), "{err}");
    }
}
