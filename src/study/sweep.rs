//! Sweeps: models × lengths × seeds × widths (× parameter variants), each pile deposited once and its
//! checkpoint reused for every width (MODEL §5.2, §6).
//!
//! ## Tasks and their keys
//! A *pile* is keyed by (model, contact-length rule, variant, L, seed); a *discharge* by its pile and w. Every
//! task is a pure function of its key and the sweep file: the rain's seed is the key's seed, a discharge reads
//! only its pile's checkpoint. So tasks run in any order, on any number of threads or machines, and give the
//! same lines.
//!
//! ## Files in the output folder
//! - `piles/<pile>.ckpt`: each deposited pile (atomic write; a rerun reuses it after checking that it holds
//!   the same scenario); `piles/<pile>.json`: its deposition report;
//! - `results.jsonl` (or `results.shard-K-of-N.jsonl`): one [`DischargeRecord`] per line, each line written
//!   whole with one `write` and flushed to disk before the next task starts;
//! - `depositions.jsonl`: one [`PileRecord`] per pile, written the same way.
//!
//! ## Failed tasks
//! A deposition or discharge that stops with an error of its own run (the overlap guard, MODEL §5.1; a NaN
//! or an infinity, MODEL §4.6) does not stop the sweep. A failed pile gets its line in `depositions.jsonl`
//! (and `piles/<pile>.json`) with `"outcome": "failed"` and a [`Failure`] (the error, the step, the grains
//! at fault); each of its widths gets a results line with `"outcome": "failed"`, stage `deposition`. A failed
//! discharge gets its results line with `"outcome": "failed"`, stage `discharge`. Failures are deterministic,
//! so a rerun counts them as done and does not retry them; `analyze` counts and lists them and leaves them
//! out of the statistics (as time-limit runs). Bad input (a field error) still stops the sweep before
//! anything runs: every pile's scenario and discharge settings are validated up front; an I/O error stops it
//! too.
//!
//! ## Crash safety
//! A rerun reads every result file in the folder, skips the tasks whose lines are there, cuts a torn last
//! line (a SIGKILL between two writes of one line cannot happen since a line is one `write`, but a full disk
//! or a killed NFS client can tear it) and appends the rest. A killed and restarted sweep therefore ends with
//! exactly the lines of an uninterrupted one (`merge` sorts them canonically).
//!
//! ## Refinement
//! With `refine`, once every seed of a (model, variant, L) has its coarse widths, the widths within
//! `refine.span` of the coarse transition are added at `refine.step`: the centre is where ⟨h/h0⟩ crosses 1/2
//! between two coarse widths (there P_clog ≈ 1/2 and σ_h peaks, MODEL §6; with few piles the σ_h argmax
//! itself is noise), or the σ_h argmax when ⟨h/h0⟩ never crosses 1/2. The added
//! widths depend only on coarse results, which are deterministic, so a refined sweep is deterministic too.
//! On a cluster, the shards of one pass cannot see each other's peaks until they are all done: the Slurm
//! script runs the array twice (the second pass, after the first, does only the refinement), then merges.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};

use crate::engine::EngineKind;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::fsio;
use crate::progress::{Progress, ProgressMode};
use crate::protocol::arch::find_arch;
use crate::protocol::deposit::Deposition;
use crate::protocol::measure::height_at_centre;
use crate::protocol::orifice::orifice;
use crate::protocol::{
    self, Cancel, DepositionEnd, DepositionOutcome, DepositionScenario, DepositionSpec,
    DischargeConfig, DischargeEnd, Fidelity, Model, ProtocolOptions,
};
use crate::study::cpu;
use crate::study::results::{Failure, Outcome, Stage};

/// The version written into every record.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Name of the unsharded results file, and of the merged one.
pub const RESULTS_FILE: &str = "results.jsonl";
/// Name of the pile records file.
pub const PILES_FILE: &str = "depositions.jsonl";

/// A sweep file (`granpile sweep FILE`; `scenarios/sweeps/*.json`): models × lengths × seeds × widths
/// (× variants), each pile deposited once and discharged at every width (MODEL §5.2, §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// Free text, ignored by granpile. Default: empty.
    #[serde(default)]
    pub description: String,
    /// Rolling-resistance models (MODEL §3.3), at least one: `none`, `fixed`, `contact_length`
    /// (`contact-length` is accepted too). Required.
    pub models: Vec<Model>,
    /// Contact-length readings the `contact_length` model is run with, at least one: `chord`, `overlap`.
    /// Default ["overlap"] (MODEL §3.3).
    #[serde(default = "default_rules")]
    pub rules: Vec<ContactLengthRule>,
    /// Substrate lengths L, in d; at least one, each > 0 and a whole number of substrate diameters.
    /// Required.
    pub lengths: Vec<f64>,
    /// Seeds of the rain: a list of whole numbers ≥ 0, or `{"first": 1, "count": 16}`; at least one.
    /// Required.
    pub seeds: SeedSpec,
    /// Orifice widths w, in d, each > 0: a list, or `{"from": 1, "to": 9, "step": 0.4}` (both ends included,
    /// at most 10 000 widths). Required.
    pub widths: WidthSpec,
    /// Refinement near the σ_h peak of each (model, variant, L): widths added at `step` within `span` of it.
    /// Default: none.
    #[serde(default)]
    pub refine: Option<RefineSpec>,
    /// Engine of every pile: `native` or `rapier` (both give bit-identical piles). Default `native`.
    #[serde(default = "default_engine")]
    pub engine: EngineKind,
    /// A JSON merge patch (RFC 7386) applied to every pile's deposition scenario (a deposition scenario's
    /// fields: `{"deposition": {...}, "laws": {...}}`), after the model preset. Default: none.
    #[serde(default)]
    pub scenario: Option<serde_json::Value>,
    /// A JSON merge patch applied to the discharge settings (`max_time`, `removal_depth`, `empty_hold`,
    /// `equilibrium`, `engine`, `overlap_guard`). Default: none.
    #[serde(default)]
    pub discharge: Option<serde_json::Value>,
    /// Run the unmodified protocol too; false runs only the variants (then at least one is needed). Default
    /// true.
    #[serde(default = "default_true")]
    pub baseline: bool,
    /// Parameter variations, each run through the whole sweep beside the baseline. Default: none.
    #[serde(default)]
    pub variants: Vec<Variant>,
    /// Fidelity preset of every pile and discharge (MODEL §4.8): `fast`, `balanced` or `accurate`, applied
    /// before the `scenario` and `discharge` patches (which win); `--fidelity` overrides it. Default: none
    /// (the MODEL's defaults, which `balanced` equals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fidelity: Option<Fidelity>,
}

fn default_rules() -> Vec<ContactLengthRule> {
    vec![ContactLengthRule::default()]
}
fn default_engine() -> EngineKind {
    EngineKind::Native
}
fn default_true() -> bool {
    true
}

/// Seeds of a sweep: a list, or a range `{"first": F, "count": N}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum SeedSpec {
    /// Explicit seeds, whole numbers ≥ 0.
    List(Vec<u64>),
    /// `first, first + 1, ..., first + count − 1`.
    Range {
        /// First seed, a whole number ≥ 0. Required.
        first: u64,
        /// Number of seeds, ≥ 1. Required.
        count: u64,
    },
}

/// Widths of a sweep: a list, or a range `{"from": A, "to": B, "step": S}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum WidthSpec {
    /// Explicit widths, in d, each > 0.
    List(Vec<f64>),
    /// `from, from + step, ...` up to `to` (included when on the grid).
    Range {
        /// First width, in d; > 0. Required.
        from: f64,
        /// Last width, in d; ≥ from. Required.
        to: f64,
        /// Spacing, in d; > 0. Required.
        step: f64,
    },
}

/// Refinement near the σ_h peak.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RefineSpec {
    /// Spacing of the added widths, in d; > 0. Required.
    pub step: f64,
    /// Half-width of the refined window around the coarse peak, in d; > 0. Required.
    pub span: f64,
}

/// A named parameter variation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Name, used in file names and records: letters, digits, `-`, `_`, `.`; unique. Required.
    pub name: String,
    /// Free text, ignored by granpile. Default: empty.
    #[serde(default)]
    pub description: String,
    /// Merge patch over the pile's deposition scenario (after the sweep's own `scenario` patch). Default:
    /// none.
    #[serde(default)]
    pub scenario: Option<serde_json::Value>,
    /// Merge patch over the discharge settings (after the sweep's own `discharge` patch). Default: none.
    #[serde(default)]
    pub discharge: Option<serde_json::Value>,
}

/// Rounds a width to the 1e-9 grid, so that widths computed as `from + i step` compare and key exactly.
fn snap(w: f64) -> f64 {
    (w * 1e9).round() / 1e9
}

impl SeedSpec {
    /// The first seed.
    pub fn first(&self) -> u64 {
        self.seeds().first().copied().unwrap_or(0)
    }

    /// Every seed, in order.
    pub fn seeds(&self) -> Vec<u64> {
        match self {
            SeedSpec::List(v) => v.clone(),
            SeedSpec::Range { first, count } => (*first..first + count).collect(),
        }
    }
}

impl WidthSpec {
    /// Every width, snapped to the 1e-9 grid.
    pub fn widths(&self) -> Vec<f64> {
        match self {
            WidthSpec::List(v) => v.iter().map(|&w| snap(w)).collect(),
            WidthSpec::Range { from, to, step } => {
                let n = ((to - from) / step + 1e-9).floor() as usize;
                (0..=n).map(|i| snap(from + i as f64 * step)).collect()
            }
        }
    }
}

/// A pile of the sweep: what determines it.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct PileKey {
    /// Model name (`none`, `fixed`, `contact_length`).
    pub model: String,
    /// Contact-length reading, for the contact-length model.
    pub rule: Option<String>,
    /// Variant name ("" for the baseline).
    pub variant: String,
    /// L, as its bits' decimal text (exact, hashable): see [`PileKey::length`].
    length_text: String,
    /// Seed.
    pub seed: u64,
}

impl PileKey {
    /// L.
    pub fn length(&self) -> f64 {
        self.length_text.parse().expect("written by format!")
    }

    /// The file stem of the pile: `contact_length-chord-L50-s3`, `fixed+en0.1-L25-s1`.
    pub fn stem(&self) -> String {
        let mut s = self.model.clone();
        if let Some(r) = &self.rule {
            s.push('-');
            s.push_str(r);
        }
        if !self.variant.is_empty() {
            s.push('+');
            s.push_str(&self.variant);
        }
        format!("{s}-L{}-s{}", self.length_text, self.seed)
    }

    /// The (model, rule, variant, L) group the pile belongs to.
    fn group(&self) -> (String, Option<String>, String, String) {
        (
            self.model.clone(),
            self.rule.clone(),
            self.variant.clone(),
            self.length_text.clone(),
        )
    }
}

/// One discharge: the line a sweep appends to its results (MODEL §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DischargeRecord {
    /// Model name.
    pub model: String,
    /// Contact-length reading, or null.
    pub rule: Option<String>,
    /// Variant name ("" for the baseline).
    pub variant: String,
    /// Substrate length L.
    pub length: f64,
    /// Seed of the pile.
    pub seed: u64,
    /// Requested orifice width w.
    pub width: f64,
    /// Actual free gap.
    pub gap: Option<f64>,
    /// Height over the centre before (`None` for a failed deposition).
    pub h0: Option<f64>,
    /// Height over the centre after (`None` for a failed run).
    pub h: Option<f64>,
    /// clogged | emptied | time_limit | failed.
    pub outcome: Outcome,
    /// Free grains before (`None` for a failed deposition).
    pub grains_before: Option<usize>,
    /// Grains that left through the orifice (`None` for a failed run).
    pub discharged: Option<usize>,
    /// Grains that fell past the substrate ends (`None` for a failed run).
    pub fell_off_ends: Option<usize>,
    /// Engine.
    pub engine: EngineKind,
    /// granpile version.
    pub version: String,
    /// XXH3 of the pile's deposition scenario (16 hex digits).
    pub scenario_hash: String,
    /// The clogging arch (MODEL §6.4), for a clogged discharge: its grains, span and height.
    pub arch: Option<ArchSummary>,
    /// Simulated time of the discharge (`None` for a failed run).
    pub simulated_time: Option<f64>,
    /// Simulated time of its flow, up to the last grain that left ([`crate::protocol::DischargeResult`]'s
    /// `flow_time`; absent for a failed run and in records written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow_time: Option<f64>,
    /// Wall time of the pile's deposition (s; 0 when the pile was reused from an earlier run).
    pub deposition_wall_s: f64,
    /// Wall time of the discharge (s).
    pub discharge_wall_s: f64,
    /// CPU time of the pile's deposition on its sweep thread (s; absent when the pile was reused or resumed
    /// from a partial checkpoint, whose earlier part is not counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deposition_cpu_s: Option<f64>,
    /// CPU time of the discharge on its sweep thread (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discharge_cpu_s: Option<f64>,
    /// Why the run failed, for `outcome: failed` (module docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<Failure>,
}

/// The arch of a clogged discharge, as a record carries it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArchSummary {
    /// Grains in the arch.
    pub grains: usize,
    /// Edge-to-edge span (d).
    pub span: f64,
    /// Highest grain top (d).
    pub height: f64,
}

/// One pile: the line a sweep appends to `depositions.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PileRecord {
    /// Model name.
    pub model: String,
    /// Contact-length reading, or null.
    pub rule: Option<String>,
    /// Variant name.
    pub variant: String,
    /// L.
    pub length: f64,
    /// Seed.
    pub seed: u64,
    /// How the deposition ended.
    pub outcome: PileEnd,
    /// Grains in the pile (`None` for a failed deposition).
    pub grains_in_pile: Option<usize>,
    /// h0 (`None` for a failed deposition).
    pub h0: Option<f64>,
    /// Free-surface angle (degrees), if measured.
    pub angle_deg: Option<f64>,
    /// Rows released.
    pub rows: u64,
    /// Scenario hash.
    pub scenario_hash: String,
    /// Wall time (s).
    pub wall_s: f64,
    /// CPU time on its sweep thread (s; absent for a pile resumed from a partial checkpoint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// Why the deposition failed, for `outcome: failed` (module docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<Failure>,
}

/// How a sweep's deposition ended: [`DepositionEnd`], or failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PileEnd {
    /// All equilibrium criteria hold.
    Equilibrium,
    /// A phase reached its maximum simulated time.
    TimeLimit,
    /// The run stopped with an error (module docs).
    Failed,
}

impl From<DepositionEnd> for PileEnd {
    fn from(e: DepositionEnd) -> Self {
        match e {
            DepositionEnd::Equilibrium => PileEnd::Equilibrium,
            DepositionEnd::TimeLimit => PileEnd::TimeLimit,
        }
    }
}

impl From<DischargeEnd> for Outcome {
    fn from(e: DischargeEnd) -> Self {
        match e {
            DischargeEnd::Clogged => Outcome::Clogged,
            DischargeEnd::Emptied => Outcome::Emptied,
            DischargeEnd::TimeLimit => Outcome::TimeLimit,
        }
    }
}

/// Whether an error out of a running deposition or discharge is the run's own failure, which the sweep
/// records (module docs): the overlap guard's (an [`Error::Input`] naming `*.overlap_guard.*`; every other
/// input was validated before the sweep started) and a non-finite state. An I/O error and an interruption
/// are not: they stop the sweep.
fn is_run_failure(e: &Error) -> bool {
    matches!(
        e,
        Error::Input { .. } | Error::NonFinite { .. } | Error::Checkpoint { .. }
    )
}

/// Fields that identify a discharge line, read back from any results file.
#[derive(Deserialize)]
struct LineKey {
    model: String,
    rule: Option<String>,
    #[serde(default)]
    variant: String,
    length: f64,
    seed: u64,
    width: f64,
}

type TaskKey = (PileKey, u64);

fn pile_key(model: &str, rule: Option<&str>, variant: &str, length: f64, seed: u64) -> PileKey {
    PileKey {
        model: model.to_string(),
        rule: rule.map(str::to_string),
        variant: variant.to_string(),
        length_text: format!("{length}"),
        seed,
    }
}

/// Where a sweep in `out` keeps the checkpoint of a pile.
pub fn pile_checkpoint(
    out: &Path,
    model: &str,
    rule: Option<&str>,
    variant: &str,
    length: f64,
    seed: u64,
) -> PathBuf {
    let key = pile_key(model, rule, variant, length, seed);
    out.join("piles").join(format!("{}.ckpt", key.stem()))
}

/// A shard of a sweep: this process runs the piles whose index modulo `count` is `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `K/N` (0 ≤ K < N).
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || {
            Error::input(
                "--shard",
                format!("expected K/N with 0 <= K < N (e.g. 0/4), got {text:?}"),
            )
        };
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Slurm array task: SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN of
    /// SLURM_ARRAY_TASK_COUNT, if those are set.
    pub fn from_slurm_env() -> Option<Shard> {
        let var = |k: &str| std::env::var(k).ok()?.parse::<usize>().ok();
        let (id, count) = (var("SLURM_ARRAY_TASK_ID")?, var("SLURM_ARRAY_TASK_COUNT")?);
        let index = id.checked_sub(var("SLURM_ARRAY_TASK_MIN").unwrap_or(0))?;
        (index < count).then_some(Shard { index, count })
    }

    fn results_file(self) -> String {
        if self.count == 1 {
            RESULTS_FILE.to_string()
        } else {
            format!("results.shard-{}-of-{}.jsonl", self.index, self.count)
        }
    }
}

/// How a sweep runs.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Worker threads (each task is single-threaded).
    pub jobs: usize,
    /// Which part of the sweep this process runs.
    pub shard: Shard,
    /// Progress display.
    pub progress: ProgressMode,
    /// Set to stop (SIGINT, SIGTERM): the running depositions stop before their next step and leave their
    /// state in `piles/<pile>.partial.ckpt` (a rerun resumes them bit for bit), the running discharges stop
    /// and write no line, no task starts; finished lines are kept.
    pub cancel: Arc<AtomicBool>,
}

/// What a sweep did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SweepSummary {
    /// Piles of this shard.
    pub piles: usize,
    /// Piles deposited now (the others were reused).
    pub deposited: usize,
    /// Piles whose deposition did not reach equilibrium (their widths are skipped).
    pub unsettled: usize,
    /// Piles of this shard whose deposition failed (now or in an earlier run; their widths are recorded as
    /// failed).
    pub failed_piles: usize,
    /// Discharges of this shard that failed (now or in an earlier run), piles that failed not counted.
    pub failed_discharges: usize,
    /// Discharges run now.
    pub discharged: usize,
    /// Discharges already in the results.
    pub skipped: usize,
    /// Groups whose refinement waits for other shards.
    pub refinement_deferred: usize,
    /// The results file.
    pub results: PathBuf,
    /// Wall time (s).
    pub wall_s: f64,
    /// Whether the sweep was interrupted.
    pub interrupted: bool,
}

impl fmt::Display for SweepSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "piles: {} ({} deposited now, {} reused{})",
            self.piles,
            self.deposited,
            self.piles - self.deposited,
            if self.unsettled > 0 {
                format!(
                    ", {} not at equilibrium: their widths skipped",
                    self.unsettled
                )
            } else {
                String::new()
            }
        )?;
        writeln!(
            f,
            "discharges: {} run now, {} already done",
            self.discharged, self.skipped
        )?;
        if self.failed_piles + self.failed_discharges > 0 {
            writeln!(
                f,
                "failed: {} pile(s) (deposition; their widths recorded as failed), {} discharge(s): see the \
                 `failure` of the `\"outcome\": \"failed\"` lines; not retried by a rerun",
                self.failed_piles, self.failed_discharges
            )?;
        }
        if self.refinement_deferred > 0 {
            writeln!(
                f,
                "refinement: {} groups wait for other shards (rerun after all shards are done)",
                self.refinement_deferred
            )?;
        }
        write!(
            f,
            "results: {} ({:.1} s){}",
            self.results.display(),
            self.wall_s,
            if self.interrupted {
                "; interrupted: rerun the same command to continue (unfinished piles resume from \
                 piles/*.partial.ckpt)"
            } else {
                ""
            }
        )
    }
}

/// A prepared pile: its key, validated scenario and hash.
#[derive(Clone, Debug)]
struct PilePlan {
    key: PileKey,
    scenario: DepositionScenario,
    scenario_hash: String,
    discharge: DischargeConfig,
}

impl SweepConfig {
    /// Reads and validates a sweep file; errors name the field (with line and column for syntax and type
    /// errors) and exit with code 2.
    pub fn load(path: &Path) -> Result<Self> {
        let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text).map_err(|e| match e {
            Error::Input { field, message } => crate::scenario::Kind::Sweep.of_file(
                path,
                Error::Input {
                    field: format!("{}: {field}", path.display()),
                    message,
                },
            ),
            e => e,
        })
    }

    /// Parses and validates a sweep.
    pub fn from_json(text: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let cfg: SweepConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            Error::input(
                if path == "." { "sweep".into() } else { path },
                format!("{inner} (see scenarios/sweeps/quick.json for an example)"),
            )
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    fn validate(&self) -> Result<()> {
        let positive = |field: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::input(
                    field,
                    format!("must be a finite number > 0 (in d), got {v}"),
                ))
            }
        };
        if self.models.is_empty() {
            return Err(Error::input(
                "models",
                "give at least one model: none, fixed or contact_length",
            ));
        }
        if self.rules.is_empty() {
            return Err(Error::input(
                "rules",
                "give at least one contact-length reading (chord or overlap), or leave the field out",
            ));
        }
        if self.lengths.is_empty() {
            return Err(Error::input(
                "lengths",
                "give at least one substrate length L",
            ));
        }
        for (i, &l) in self.lengths.iter().enumerate() {
            positive(&format!("lengths[{i}]"), l)?;
        }
        if self.seeds.seeds().is_empty() {
            return Err(Error::input(
                "seeds",
                "give at least one seed (or count ≥ 1)",
            ));
        }
        match &self.widths {
            WidthSpec::List(v) => {
                if v.is_empty() {
                    return Err(Error::input("widths", "give at least one width"));
                }
                for (i, &w) in v.iter().enumerate() {
                    positive(&format!("widths[{i}]"), w)?;
                }
            }
            WidthSpec::Range { from, to, step } => {
                positive("widths.from", *from)?;
                positive("widths.step", *step)?;
                if !(to.is_finite() && to >= from) {
                    return Err(Error::input(
                        "widths.to",
                        format!("must be a finite number ≥ widths.from = {from}, got {to}"),
                    ));
                }
                if (to - from) / step > 10_000.0 {
                    return Err(Error::input(
                        "widths.step",
                        "more than 10000 widths: use a larger step",
                    ));
                }
            }
        }
        if let Some(r) = &self.refine {
            positive("refine.step", r.step)?;
            positive("refine.span", r.span)?;
        }
        if !self.baseline && self.variants.is_empty() {
            return Err(Error::input(
                "baseline",
                "false with no variants leaves nothing to run",
            ));
        }
        let mut names = BTreeSet::new();
        for (i, v) in self.variants.iter().enumerate() {
            let ok = !v.name.is_empty()
                && v.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
            if !ok {
                return Err(Error::input(
                    format!("variants[{i}].name"),
                    format!(
                        "{:?}: use a non-empty name of letters, digits, '-', '_', '.'",
                        v.name
                    ),
                ));
            }
            if !names.insert(&v.name) {
                return Err(Error::input(
                    format!("variants[{i}].name"),
                    format!("{:?} is used twice", v.name),
                ));
            }
        }
        // Every pile's scenario must be valid: build them all once, before anything runs.
        self.plans().map(|_| ())
    }

    /// Every pile of the sweep, in canonical order, with its validated scenario.
    fn plans(&self) -> Result<Vec<PilePlan>> {
        let mut variants: Vec<(
            String,
            Option<&serde_json::Value>,
            Option<&serde_json::Value>,
            String,
        )> = Vec::new();
        if self.baseline {
            variants.push((String::new(), None, None, "scenario".into()));
        }
        for (i, v) in self.variants.iter().enumerate() {
            variants.push((
                v.name.clone(),
                v.scenario.as_ref(),
                v.discharge.as_ref(),
                format!("variants[{i}]"),
            ));
        }
        let mut plans = Vec::new();
        for (vname, vscen, vdis, vfield) in &variants {
            let mut base_discharge = DischargeConfig::default();
            if let Some(f) = self.fidelity {
                base_discharge.equilibrium = f.equilibrium();
            }
            let discharge: DischargeConfig = patched(
                &base_discharge,
                [self.discharge.as_ref(), *vdis],
                &format!("{vfield}.discharge"),
            )?;
            // Validated here, before anything runs (a bad value would otherwise fail every discharge).
            discharge.validate().map_err(|e| {
                if vname.is_empty() {
                    e
                } else {
                    prefix_field(e, vfield)
                }
            })?;
            for &model in &self.models {
                let rules: Vec<Option<ContactLengthRule>> = if model == Model::ContactLength {
                    self.rules.iter().copied().map(Some).collect()
                } else {
                    vec![None]
                };
                for rule in rules {
                    for &length in &self.lengths {
                        for seed in self.seeds.seeds() {
                            let mut preset =
                                DepositionSpec::preset(model, length, self.engine, seed);
                            if let Some(f) = self.fidelity {
                                preset = preset.with_fidelity(f);
                            }
                            if let Some(r) = rule {
                                preset.laws.rolling = RollingConfig::contact_length(r, 0.0);
                            }
                            let scenario: DepositionSpec =
                                patched(&preset, [self.scenario.as_ref(), *vscen], vfield)?;
                            // The one scenario parser validates it (fields, bounds, stability).
                            let text = serde_json::to_string(&scenario).expect("serialisable");
                            let scenario = DepositionScenario::from_json(&text)
                                .map_err(|e| prefix_field(e, vfield))?;
                            let hash =
                                format!("{:016x}", xxhash_rust::xxh3::xxh3_64(text.as_bytes()));
                            let (mname, rname) = model_names(&scenario.laws.rolling);
                            plans.push(PilePlan {
                                key: pile_key(mname, rname, vname, length, seed),
                                scenario,
                                scenario_hash: hash,
                                discharge: discharge.clone(),
                            });
                        }
                    }
                }
            }
        }
        let mut seen = BTreeSet::new();
        for p in &plans {
            if !seen.insert(p.key.clone()) {
                return Err(Error::input(
                    "models",
                    format!(
                        "the pile {} appears twice: a model or rule is listed twice",
                        p.key.stem()
                    ),
                ));
            }
        }
        Ok(plans)
    }
}

/// The record's model and rule names for a rolling law (a variant may change the model itself).
fn model_names(r: &RollingConfig) -> (&'static str, Option<&'static str>) {
    match r {
        RollingConfig::None => ("none", None),
        RollingConfig::Fixed { .. } => ("fixed", None),
        RollingConfig::ContactLength { rule, .. } => (
            "contact_length",
            Some(match rule {
                ContactLengthRule::Chord => "chord",
                ContactLengthRule::Overlap => "overlap",
            }),
        ),
    }
}

fn prefix_field(e: Error, prefix: &str) -> Error {
    match e {
        Error::Input { field, message } => Error::input(format!("{prefix}: {field}"), message),
        e => e,
    }
}

/// `base` with the merge patches applied in order, read back as a `T`.
fn patched<'a, T: Serialize + serde::de::DeserializeOwned>(
    base: &T,
    patches: impl IntoIterator<Item = Option<&'a serde_json::Value>>,
    field: &str,
) -> Result<T> {
    let mut value = serde_json::to_value(base).expect("serialisable");
    for p in patches.into_iter().flatten() {
        json_patch::merge(&mut value, p);
    }
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        Error::input(
            format!("{field}.{path}"),
            format!("{} (in the merged settings)", e.into_inner()),
        )
    })
}

/// Appends whole lines to a file, one `write` each, flushed to disk before returning.
struct LineSink {
    file: Mutex<File>,
}

impl LineSink {
    /// Opens `path` for appending, cutting a torn last line.
    fn open(path: &Path) -> Result<Self> {
        let mut file = OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        if len > 0 {
            let text = fs::read(path).map_err(|e| Error::io(path, e))?;
            let keep = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1) as u64;
            if keep < len {
                file.set_len(keep).map_err(|e| Error::io(path, e))?;
                file.seek(SeekFrom::End(0))
                    .map_err(|e| Error::io(path, e))?;
            }
        }
        Ok(Self {
            file: Mutex::new(file),
        })
    }

    fn append<T: Serialize>(&self, record: &T, path: &Path) -> Result<()> {
        let mut line = serde_json::to_vec(record).expect("serialisable");
        line.push(b'\n');
        let mut f = self.file.lock().expect("no panics while holding the sink");
        f.write_all(&line).map_err(|e| Error::io(path, e))?;
        f.sync_data().map_err(|e| Error::io(path, e))
    }
}

/// Result files in `dir`: `results.jsonl` and every shard's.
pub fn result_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    if let Ok(entries) = fs::read_dir(dir) {
        for e in entries {
            let p = e.map_err(|e| Error::io(dir, e))?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name == RESULTS_FILE
                || (name.starts_with("results.shard-") && name.ends_with(".jsonl"))
            {
                files.push(p);
            }
        }
    }
    files.sort();
    Ok(files)
}

/// Every pile line of the `depositions*.jsonl` files in `dir` (none for a missing folder; lines that do not
/// parse, such as a torn last line, are skipped).
pub fn pile_records(dir: &Path) -> Result<Vec<PileRecord>> {
    let mut out = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(out);
    };
    let mut files = Vec::new();
    for e in entries {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with("depositions") && name.ends_with(".jsonl") {
            files.push(p);
        }
    }
    files.sort();
    for p in files {
        let text = fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        out.extend(
            text.lines()
                .filter_map(|line| serde_json::from_str::<PileRecord>(line).ok()),
        );
    }
    Ok(out)
}

/// Piles recorded in any `depositions*.jsonl` of `dir` whose deposition did not reach equilibrium.
fn unsettled_piles(dir: &Path) -> Result<BTreeSet<PileKey>> {
    // A failed pile has its lines (outcome failed) at every width: it is not waited for.
    Ok(pile_records(dir)?
        .into_iter()
        .filter(|r| r.outcome == PileEnd::TimeLimit)
        .map(|r| pile_key(&r.model, r.rule.as_deref(), &r.variant, r.length, r.seed))
        .collect())
}

/// Complete lines of the result files (a torn last line is ignored), with their keys.
fn read_results(dir: &Path) -> Result<Vec<(TaskKey, serde_json::Value)>> {
    let mut out = Vec::new();
    for path in result_files(dir)? {
        out.extend(read_result_file(&path)?);
    }
    Ok(out)
}

/// Complete lines of one results file, with their keys.
fn read_result_file(path: &Path) -> Result<Vec<(TaskKey, serde_json::Value)>> {
    let mut out = Vec::new();
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let complete = text.rfind('\n').map_or("", |i| &text[..=i]);
    for (n, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |m: String| Error::input(format!("{}:{}", path.display(), n + 1), m);
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not a JSON line: {e}")))?;
        let k: LineKey = serde_json::from_value(value.clone())
            .map_err(|e| bad(format!("not a discharge record: {e}")))?;
        let pile = pile_key(&k.model, k.rule.as_deref(), &k.variant, k.length, k.seed);
        out.push(((pile, snap(k.width).to_bits()), value));
    }
    Ok(out)
}

/// Exponent of the cost's growth with L (cost ∝ L^p) when a model's costs are measured at one length only:
/// the `none` model's measured growth from L = 25 to 100 (deposition 2.7 s → 66 s, discharge 0.075 s →
/// 2.3 s on this machine: p ≈ 2.3 and 2.5).
pub const COST_EXPONENT: f64 = 2.5;

/// What a sweep would run, and an estimate of its CPU time (`granpile sweep --dry-run`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DryRun {
    /// Piles of this shard.
    pub piles: usize,
    /// Of which already deposited (or recorded as unsettled or failed) in the output folder.
    pub piles_done: usize,
    /// Discharges at the coarse widths.
    pub coarse: usize,
    /// Of which already in the results.
    pub coarse_done: usize,
    /// At most this many refined discharges more (the exact set depends on the coarse results).
    pub refined_max: usize,
    /// Per (model label, L).
    pub groups: Vec<GroupCost>,
    /// Estimated CPU time of what remains (s), when every group has a cost.
    pub cpu_s: Option<f64>,
    /// Where the costs come from.
    pub cost_files: Vec<PathBuf>,
}

/// The estimated cost of one (model label, L) of a dry run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupCost {
    /// `model[/rule][:variant]`.
    pub label: String,
    /// L.
    pub length: f64,
    /// Piles still to deposit.
    pub piles: usize,
    /// Discharges still to run (coarse, plus at most the refined ones).
    pub discharges: usize,
    /// Seconds per deposition.
    pub deposition_s: Option<f64>,
    /// Seconds per discharge.
    pub discharge_s: Option<f64>,
    /// How the costs were obtained: `measured (n piles)`, `scaled from L = 50 (L^2.31)`, or `no timing`.
    pub basis: String,
    /// Estimated seconds of the group's remaining tasks.
    pub cpu_s: Option<f64>,
}

impl fmt::Display for DryRun {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "piles: {} ({} done), discharges: {} at the coarse widths ({} done){}",
            self.piles,
            self.piles_done,
            self.coarse,
            self.coarse_done,
            if self.refined_max > 0 {
                format!(", at most {} refined", self.refined_max)
            } else {
                String::new()
            }
        )?;
        let rows: Vec<String> = self
            .groups
            .iter()
            .map(|g| {
                let s = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.2} s"));
                format!(
                    "  {} L = {}: {} piles × {}, {} discharges × {} = {} ({})",
                    g.label,
                    g.length,
                    g.piles,
                    s(g.deposition_s),
                    g.discharges,
                    s(g.discharge_s),
                    g.cpu_s.map_or("–".to_string(), hours),
                    g.basis
                )
            })
            .collect();
        for r in rows {
            writeln!(f, "{r}")?;
        }
        match self.cpu_s {
            Some(t) => write!(
                f,
                "estimated CPU time of what remains: {} (task wall times of {}, single-threaded tasks; \
                 refined widths at their most; divide by --jobs for the wall time on idle cores)",
                hours(t),
                if self.cost_files.is_empty() {
                    "the output folder's results".to_string()
                } else {
                    self.cost_files
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            ),
            None => write!(
                f,
                "no CPU estimate: some groups have no timing; give --costs RESULTS.jsonl (a finished \
                 sweep's results, e.g. docs/study/medium/short-results.jsonl)"
            ),
        }
    }
}

fn hours(s: f64) -> String {
    if s >= 3600.0 {
        format!("{:.1} CPU-hours", s / 3600.0)
    } else {
        format!("{:.1} CPU-minutes", s / 60.0)
    }
}

/// Measured seconds per deposition and per discharge of each (model, rule, L), from results lines: a pile's
/// deposition time is the largest `deposition_cpu_s` of its lines, or, on lines without CPU times (older
/// sweeps), of its `deposition_wall_s` (0 on lines of a reused pile); its discharges' their `discharge_cpu_s`,
/// else `discharge_wall_s`. Wall times overstate the cost on a shared machine. Failed lines are left out. Baseline lines only, unless a group has
/// none.
type CostKey = (String, Option<String>, u64);

fn measured_costs(
    lines: &[(TaskKey, serde_json::Value)],
) -> BTreeMap<CostKey, (Vec<f64>, Vec<f64>)> {
    let mut dep: BTreeMap<(PileKey, bool), f64> = BTreeMap::new();
    let mut dis: BTreeMap<(CostKey, bool), Vec<f64>> = BTreeMap::new();
    for ((pile, _), v) in lines {
        if v.get("outcome").and_then(|o| o.as_str()) == Some("failed") {
            continue;
        }
        let num = |k: &str| v.get(k).and_then(|x| x.as_f64());
        let cost = |cpu: &str, wall: &str| num(cpu).or_else(|| num(wall)).unwrap_or(0.0);
        let base = pile.variant.is_empty();
        let d = dep.entry((pile.clone(), base)).or_default();
        *d = d.max(cost("deposition_cpu_s", "deposition_wall_s"));
        let key = (
            pile.model.clone(),
            pile.rule.clone(),
            pile.length().to_bits(),
        );
        dis.entry((key, base))
            .or_default()
            .push(cost("discharge_cpu_s", "discharge_wall_s"));
    }
    let mut out: BTreeMap<CostKey, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    // Baseline timings win; a group measured only in variants uses those.
    for want_base in [true, false] {
        for ((pile, base), t) in &dep {
            let key = (
                pile.model.clone(),
                pile.rule.clone(),
                pile.length().to_bits(),
            );
            if *base == want_base && *t > 0.0 && (want_base || !out.contains_key(&key)) {
                out.entry(key).or_default().0.push(*t);
            }
        }
        for ((key, base), ts) in &dis {
            if *base == want_base && (want_base || out.get(key).is_none_or(|c| c.1.is_empty())) {
                out.entry(key.clone()).or_default().1.extend(ts);
            }
        }
    }
    out
}

/// Seconds per task of (model, rule) at L: measured, or scaled from the measured lengths (module docs of
/// [`dry_run`]).
fn cost_at(
    costs: &BTreeMap<CostKey, (Vec<f64>, Vec<f64>)>,
    model: &str,
    rule: Option<&str>,
    length: f64,
) -> (Option<f64>, Option<f64>, String) {
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let mine: Vec<(f64, Option<f64>, Option<f64>, usize)> = costs
        .iter()
        .filter(|((m, r, _), _)| m == model && r.as_deref() == rule)
        .map(|((_, _, l), (d, s))| (f64::from_bits(*l), mean(d), mean(s), d.len()))
        .filter(|c| c.1.is_some() && c.2.is_some())
        .collect();
    if let Some(c) = mine.iter().find(|c| c.0 == length) {
        return (c.1, c.2, format!("measured, {} piles", c.3));
    }
    // The two measured lengths nearest L (in log L) give the exponent; one alone, COST_EXPONENT.
    let mut by_distance = mine.clone();
    by_distance.sort_by(|a, b| {
        (a.0.ln() - length.ln())
            .abs()
            .total_cmp(&(b.0.ln() - length.ln()).abs())
    });
    match by_distance.as_slice() {
        [] => (None, None, "no timing".into()),
        [a] => {
            let k = (length / a.0).powf(COST_EXPONENT);
            (
                a.1.map(|t| t * k),
                a.2.map(|t| t * k),
                format!("scaled from L = {} as L^{COST_EXPONENT}", a.0),
            )
        }
        [a, b, ..] => {
            let p = |x: f64, y: f64| (y / x).ln() / (b.0 / a.0).ln();
            let (pd, ps) = (p(a.1.unwrap(), b.1.unwrap()), p(a.2.unwrap(), b.2.unwrap()));
            let scale = |t: f64, p: f64| t * (length / a.0).powf(p);
            (
                Some(scale(a.1.unwrap(), pd)),
                Some(scale(a.2.unwrap(), ps)),
                format!(
                    "scaled from L = {} and {} (depositions L^{pd:.2}, discharges L^{ps:.2})",
                    a.0, b.0
                ),
            )
        }
    }
}

/// What (this shard of) a sweep would run, without running it: piles and discharges, those already done in
/// `opts.out`, and the CPU time of the rest estimated from measured task times: of `cost_files` (results
/// files of earlier sweeps) if given, else of the results already in `opts.out`. A (model, rule, L) not
/// measured is scaled from the model's measured lengths: by the power of L that the two nearest give, or
/// by L^[`COST_EXPONENT`] from one. Variants are costed as their model.
pub fn dry_run(cfg: &SweepConfig, opts: &SweepOptions, cost_files: &[PathBuf]) -> Result<DryRun> {
    let plans: Vec<PilePlan> = cfg
        .plans()?
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % opts.shard.count == opts.shard.index)
        .map(|(_, p)| p)
        .collect();
    let done: BTreeSet<TaskKey> = read_results(&opts.out)?
        .into_iter()
        .map(|(k, _)| k)
        .collect();
    let mut timing = Vec::new();
    if cost_files.is_empty() {
        timing = read_results(&opts.out)?;
    } else {
        for p in cost_files {
            timing.extend(read_result_file(p)?);
        }
    }
    let costs = measured_costs(&timing);
    let coarse = cfg.widths.widths();
    let refined_per_pile = cfg
        .refine
        .as_ref()
        .map_or(0, |r| 2 * (r.span / r.step + 1e-9).floor() as usize + 1);
    let piles_dir = opts.out.join("piles");
    let mut run = DryRun {
        piles: plans.len(),
        piles_done: 0,
        coarse: plans.len() * coarse.len(),
        coarse_done: 0,
        refined_max: 0,
        groups: Vec::new(),
        cpu_s: Some(0.0),
        cost_files: cost_files.to_vec(),
    };
    let mut groups: BTreeMap<(String, u64), GroupCost> = BTreeMap::new();
    let labels: HashMap<PileKey, String> = plans
        .iter()
        .map(|p| {
            let mut l = p.key.model.clone();
            if let Some(r) = &p.key.rule {
                l += &format!("/{r}");
            }
            if !p.key.variant.is_empty() {
                l += &format!(":{}", p.key.variant);
            }
            (p.key.clone(), l)
        })
        .collect();
    for p in &plans {
        let stem = p.key.stem();
        let pile_done = piles_dir.join(format!("{stem}.ckpt")).exists()
            || piles_dir.join(format!("{stem}.json")).exists();
        let coarse_done = coarse
            .iter()
            .filter(|w| done.contains(&(p.key.clone(), w.to_bits())))
            .count();
        let refined_done = done
            .iter()
            .filter(|(k, w)| *k == p.key && !coarse.iter().any(|c| c.to_bits() == *w))
            .count();
        run.piles_done += pile_done as usize;
        run.coarse_done += coarse_done;
        let refined_left = refined_per_pile.saturating_sub(refined_done);
        run.refined_max += refined_left;
        let key = (labels[&p.key].clone(), p.key.length().to_bits());
        let g = groups.entry(key.clone()).or_insert_with(|| {
            let (d, s, basis) =
                cost_at(&costs, &p.key.model, p.key.rule.as_deref(), p.key.length());
            GroupCost {
                label: key.0,
                length: p.key.length(),
                piles: 0,
                discharges: 0,
                deposition_s: d,
                discharge_s: s,
                basis,
                cpu_s: None,
            }
        });
        g.piles += !pile_done as usize;
        g.discharges += coarse.len() - coarse_done + refined_left;
    }
    for mut g in groups.into_values() {
        g.cpu_s = match (g.deposition_s, g.discharge_s) {
            (Some(d), Some(s)) => Some(g.piles as f64 * d + g.discharges as f64 * s),
            _ if g.piles + g.discharges == 0 => Some(0.0),
            _ => None,
        };
        run.cpu_s = run.cpu_s.zip(g.cpu_s).map(|(a, b)| a + b);
        run.groups.push(g);
    }
    Ok(run)
}

/// Runs (this shard of) a sweep; returns what it did. Finished lines survive any interruption.
pub fn run(cfg: &SweepConfig, opts: &SweepOptions) -> Result<SweepSummary> {
    let t0 = Instant::now();
    let plans: Vec<PilePlan> = cfg
        .plans()?
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % opts.shard.count == opts.shard.index)
        .map(|(_, p)| p)
        .collect();
    let piles_dir = opts.out.join("piles");
    fs::create_dir_all(&piles_dir).map_err(|e| Error::io(&piles_dir, e))?;
    fsio::write_json(&opts.out.join("sweep.json"), cfg)?;
    let results_path = opts.out.join(opts.shard.results_file());
    let sink = LineSink::open(&results_path)?;
    let piles_path = opts.out.join(if opts.shard.count == 1 {
        PILES_FILE.to_string()
    } else {
        format!(
            "depositions.shard-{}-of-{}.jsonl",
            opts.shard.index, opts.shard.count
        )
    });
    let pile_sink = LineSink::open(&piles_path)?;

    let done: BTreeSet<TaskKey> = read_results(&opts.out)?
        .into_iter()
        .map(|(k, _)| k)
        .collect();
    let coarse = cfg.widths.widths();
    let mut summary = SweepSummary {
        piles: plans.len(),
        results: results_path.clone(),
        ..Default::default()
    };

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.max(1))
        .build()
        .map_err(|e| Error::input("--jobs", format!("cannot start {} threads: {e}", opts.jobs)))?;

    // Pass 1: the coarse widths; pass 2: the refinement, from every result visible in the folder.
    let mut pass_widths: HashMap<PileKey, Vec<f64>> = plans
        .iter()
        .map(|p| (p.key.clone(), coarse.clone()))
        .collect();
    for pass in 0..2 {
        if pass == 1 {
            let Some(refine) = &cfg.refine else { break };
            let (extra, deferred) =
                refinement(&opts.out, cfg, &plans, &read_results(&opts.out)?, refine)?;
            summary.refinement_deferred = deferred;
            pass_widths = extra;
        }
        let todo: Vec<(&PilePlan, Vec<f64>)> = plans
            .iter()
            .filter_map(|p| {
                let ws: Vec<f64> = pass_widths
                    .get(&p.key)?
                    .iter()
                    .copied()
                    .filter(|w| !done.contains(&(p.key.clone(), w.to_bits())))
                    .collect();
                summary.skipped += pass_widths[&p.key].len() - ws.len();
                (!ws.is_empty()).then_some((p, ws))
            })
            .collect();
        if todo.is_empty() {
            continue;
        }
        let total: usize = todo.iter().map(|(_, ws)| ws.len() + 1).sum();
        let label = if pass == 0 { "sweep" } else { "refine" };
        let progress = Progress::new(opts.progress, label, total as u64);
        let counts = Mutex::new((0usize, 0usize, 0usize));
        let cancel = Cancel::from(Arc::clone(&opts.cancel));
        let outcome: Result<()> = pool.install(|| {
            todo.par_iter()
                .try_for_each(|(plan, widths)| -> Result<()> {
                    if opts.cancel.load(Ordering::Relaxed) {
                        return Ok(());
                    }
                    let pile = match ensure_pile(plan, &piles_dir, &pile_sink, &piles_path, &cancel)
                    {
                        // Stopped mid-rain: its state is in the partial checkpoint, nothing else written.
                        Err(e) if e.is_interrupted() => return Ok(()),
                        other => other?,
                    };
                    let (cp, h0_wall, h0_cpu) = match pile {
                        PileState::Ready(cp, wall, cpu) => (cp, wall, cpu),
                        PileState::Unsettled => {
                            progress.inc(1, &plan.key.stem());
                            counts.lock().unwrap().2 += 1;
                            progress.inc(widths.len() as u64, "");
                            return Ok(());
                        }
                        PileState::Failed(failure, now) => {
                            progress.inc(1, &format!("{}: deposition failed", plan.key.stem()));
                            if now {
                                counts.lock().unwrap().0 += 1;
                            }
                            // Every width of the pile is done, as failed.
                            for &w in widths {
                                if opts.cancel.load(Ordering::Relaxed) {
                                    return Ok(());
                                }
                                let record = failed_pile_record(plan, w, &failure);
                                sink.append(&record, &results_path)?;
                                progress.inc(1, "");
                            }
                            return Ok(());
                        }
                    };
                    progress.inc(1, &plan.key.stem());
                    if h0_wall > 0.0 {
                        counts.lock().unwrap().0 += 1;
                    }
                    widths.par_iter().try_for_each(|&w| -> Result<()> {
                        if opts.cancel.load(Ordering::Relaxed) {
                            return Ok(());
                        }
                        let record = match discharge_one(plan, &cp, w, (h0_wall, h0_cpu), &cancel) {
                            // Cut mid-flow: no line (a rerun runs this width again).
                            Err(e) if e.is_interrupted() => return Ok(()),
                            other => other?,
                        };
                        sink.append(&record, &results_path)?;
                        counts.lock().unwrap().1 += 1;
                        let failed = if record.failure.is_some() {
                            ": failed"
                        } else {
                            ""
                        };
                        progress.inc(1, &format!("{} w={w}{failed}", plan.key.stem()));
                        Ok(())
                    })
                })
        });
        progress.finish();
        outcome?;
        let (dep, dis, unsettled) = *counts.lock().unwrap();
        summary.deposited += dep;
        summary.discharged += dis;
        summary.unsettled = summary.unsettled.max(unsettled);
        if opts.cancel.load(Ordering::Relaxed) {
            summary.interrupted = true;
            break;
        }
    }
    // Failures of this shard's piles, now or in an earlier run: from the lines in the folder.
    let mine: BTreeSet<&PileKey> = plans.iter().map(|p| &p.key).collect();
    let mut failed_piles = BTreeSet::new();
    for ((pile, _), v) in read_results(&opts.out)? {
        if !mine.contains(&pile) {
            continue;
        }
        match v
            .get("failure")
            .and_then(|f| f.get("stage"))
            .and_then(|s| s.as_str())
        {
            Some("deposition") => {
                failed_piles.insert(pile);
            }
            Some(_) => summary.failed_discharges += 1,
            None => {}
        }
    }
    summary.failed_piles = failed_piles.len();
    summary.wall_s = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// Where a pile of the sweep stands ([`ensure_pile`]).
enum PileState {
    /// Deposited at equilibrium: its checkpoint, the deposition's wall time (0 when reused) and its CPU
    /// time (when deposited from scratch now).
    Ready(Box<Checkpoint>, f64, Option<f64>),
    /// Ended short of equilibrium: its widths are skipped.
    Unsettled,
    /// Its deposition failed (module docs); `true` when it failed now, in this run.
    Failed(Failure, bool),
}

/// The results line of width `w` of a pile whose deposition failed.
fn failed_pile_record(plan: &PilePlan, width: f64, failure: &Failure) -> DischargeRecord {
    DischargeRecord {
        model: plan.key.model.clone(),
        rule: plan.key.rule.clone(),
        variant: plan.key.variant.clone(),
        length: plan.key.length(),
        seed: plan.key.seed,
        width,
        gap: None,
        h0: None,
        h: None,
        outcome: Outcome::Failed,
        grains_before: None,
        discharged: None,
        fell_off_ends: None,
        engine: plan.scenario.engine,
        version: VERSION.to_string(),
        scenario_hash: plan.scenario_hash.clone(),
        arch: None,
        simulated_time: None,
        flow_time: None,
        deposition_wall_s: 0.0,
        discharge_wall_s: 0.0,
        deposition_cpu_s: None,
        discharge_cpu_s: None,
        failure: Some(failure.clone()),
    }
}

/// The pile's state: its checkpoint, deposited now (or finished from its partial checkpoint) or reused;
/// unsettled, if its deposition did not reach equilibrium; failed, if its deposition stopped with an error
/// of its run (module docs), now or in an earlier run (`piles/<pile>.json` says so, and a rerun does not
/// retry it). Cancelled, the deposition leaves its state in `piles/<pile>.partial.ckpt` (also where
/// `deposition.checkpoint_every` writes, and where a non-finite state leaves the last good one) and returns
/// [`Error::Interrupted`].
fn ensure_pile(
    plan: &PilePlan,
    dir: &Path,
    sink: &LineSink,
    sink_path: &Path,
    cancel: &Cancel,
) -> Result<PileState> {
    let path = dir.join(format!("{}.ckpt", plan.key.stem()));
    let partial = dir.join(format!("{}.partial.ckpt", plan.key.stem()));
    let report_path = dir.join(format!("{}.json", plan.key.stem()));
    let expected = serde_json::to_value(&plan.scenario).expect("serialisable");
    let same_scenario = |cp: &Checkpoint, file: &Path| {
        if cp.scenario == expected {
            Ok(())
        } else {
            Err(Error::input(
                "--out",
                format!(
                    "{} holds a pile of another scenario (the sweep file changed?); use a new --out folder",
                    file.display()
                ),
            ))
        }
    };
    if path.exists() {
        let cp = Checkpoint::load(&path)?;
        same_scenario(&cp, &path)?;
        return Ok(PileState::Ready(Box::new(cp), 0.0, None));
    }
    // A pile that ended short of equilibrium, or failed, has its report but no checkpoint: it is done too.
    if let Ok(text) = fs::read_to_string(&report_path) {
        let report = serde_json::from_str::<serde_json::Value>(&text).ok();
        let outcome = report.as_ref().and_then(|v| v.get("outcome").cloned());
        if outcome.as_ref().is_some_and(|o| o == "failed") {
            let failed: PileRecord = report
                .and_then(|v| serde_json::from_value(v).ok())
                .filter(|r: &PileRecord| r.failure.is_some())
                .ok_or_else(|| {
                    Error::input(
                        "--out",
                        format!(
                            "{} is not a failed pile's record; remove it to deposit the pile again",
                            report_path.display()
                        ),
                    )
                })?;
            if failed.scenario_hash != plan.scenario_hash {
                return Err(Error::input(
                    "--out",
                    format!(
                        "{} records a pile of another scenario (the sweep file changed?); use a new --out folder",
                        report_path.display()
                    ),
                ));
            }
            return Ok(PileState::Failed(failed.failure.expect("filtered"), false));
        }
        if outcome.is_some_and(|o| o != "equilibrium") {
            return Ok(PileState::Unsettled);
        }
    }
    // CPU time only for a pile deposited from scratch here (a resumed one's earlier part is not known).
    let (mut deposition, cpu_start) = if partial.exists() {
        let cp = Checkpoint::load(&partial)?;
        same_scenario(&cp, &partial)?;
        (Deposition::from_checkpoint(&cp)?, None)
    } else {
        (Deposition::new(&plan.scenario)?, cpu::thread_cpu_s())
    };
    let opts = ProtocolOptions {
        checkpoint: Some(partial.clone()),
        cancel: cancel.clone(),
        ..ProtocolOptions::default()
    };
    let started = Instant::now();
    let report = match deposition.advance(None, &opts) {
        Ok(Some(report)) => report,
        Ok(None) => {
            deposition.checkpoint().save(&partial)?;
            return Err(deposition.interrupted(Some(partial)));
        }
        Err(e) if is_run_failure(&e) => {
            let (step, grains) = deposition.fault();
            let failure = Failure {
                stage: Stage::Deposition,
                error: e.to_string(),
                step: Some(step),
                grains,
            };
            let record = PileRecord {
                model: plan.key.model.clone(),
                rule: plan.key.rule.clone(),
                variant: plan.key.variant.clone(),
                length: plan.key.length(),
                seed: plan.key.seed,
                outcome: PileEnd::Failed,
                grains_in_pile: None,
                h0: None,
                angle_deg: None,
                rows: deposition.progress().rows,
                scenario_hash: plan.scenario_hash.clone(),
                wall_s: deposition.progress().wall_time_s + started.elapsed().as_secs_f64(),
                cpu_s: cpu::since(cpu_start),
                failure: Some(failure.clone()),
            };
            sink.append(&record, sink_path)?;
            // The report is the proof the pile is done (a rerun does not retry it): written last. A partial
            // checkpoint (the last good state of a non-finite run, named in the error) is kept.
            fsio::write_json(&report_path, &record)?;
            return Ok(PileState::Failed(failure, true));
        }
        Err(e) => return Err(e),
    };
    let outcome = DepositionOutcome {
        report,
        checkpoint: deposition.checkpoint(),
    };
    let r = &outcome.report;
    let record = PileRecord {
        model: plan.key.model.clone(),
        rule: plan.key.rule.clone(),
        variant: plan.key.variant.clone(),
        length: plan.key.length(),
        seed: plan.key.seed,
        outcome: r.outcome.into(),
        grains_in_pile: Some(r.grains_in_pile),
        h0: Some(r.h0),
        angle_deg: r.surface.as_ref().map(|s| s.angle_deg),
        rows: r.rows,
        scenario_hash: plan.scenario_hash.clone(),
        wall_s: r.wall_time_s,
        cpu_s: cpu::since(cpu_start),
        failure: None,
    };
    fsio::write_json(&report_path, r)?;
    if r.outcome != DepositionEnd::Equilibrium {
        sink.append(&record, sink_path)?;
        let _ = fs::remove_file(&partial);
        return Ok(PileState::Unsettled);
    }
    // The checkpoint is the proof the pile is done: written last, atomically.
    outcome.checkpoint.save(&path)?;
    sink.append(&record, sink_path)?;
    let _ = fs::remove_file(&partial);
    Ok(PileState::Ready(
        Box::new(outcome.checkpoint),
        r.wall_time_s.max(f64::MIN_POSITIVE),
        record.cpu_s,
    ))
}

/// The results line of the discharge of `plan`'s pile at `width`: its result, or, if the run stopped with
/// an error of its own (module docs), a failed line with the pile's h0 and grains and the error.
fn discharge_one(
    plan: &PilePlan,
    cp: &Checkpoint,
    width: f64,
    (dep_wall, deposition_cpu_s): (f64, Option<f64>),
    cancel: &Cancel,
) -> Result<DischargeRecord> {
    let opts = ProtocolOptions {
        cancel: cancel.clone(),
        ..ProtocolOptions::default()
    };
    let deposition_wall_s = if dep_wall > f64::MIN_POSITIVE {
        dep_wall
    } else {
        0.0
    };
    let started = Instant::now();
    let cpu_start = cpu::thread_cpu_s();
    let o = match protocol::discharge(cp, width, &plan.discharge, &opts) {
        Ok(o) => o,
        Err(e) if is_run_failure(&e) => {
            // The failed pile's record, with what is known of this pile and this run.
            let failure = Failure {
                stage: Stage::Discharge,
                error: e.to_string(),
                step: None,
                grains: Vec::new(),
            };
            let mut record = failed_pile_record(plan, width, &failure);
            record.gap = orifice(&cp.grains, width).gap;
            record.h0 = Some(height_at_centre(&cp.grains));
            record.grains_before = Some(cp.grains.n_free);
            record.engine = plan.discharge.engine.map_or(cp.settings.engine, |o| o.kind);
            record.deposition_wall_s = deposition_wall_s;
            record.discharge_wall_s = started.elapsed().as_secs_f64();
            record.deposition_cpu_s = deposition_cpu_s;
            record.discharge_cpu_s = cpu::since(cpu_start);
            return Ok(record);
        }
        Err(e) => return Err(e),
    };
    let r = o.result;
    let arch = (r.outcome == DischargeEnd::Clogged)
        .then(|| find_arch(&o.checkpoint.grains))
        .flatten()
        .map(|a| ArchSummary {
            grains: a.grains.len(),
            span: a.span,
            height: a.height,
        });
    Ok(DischargeRecord {
        arch,
        model: plan.key.model.clone(),
        rule: plan.key.rule.clone(),
        variant: plan.key.variant.clone(),
        length: plan.key.length(),
        seed: plan.key.seed,
        width,
        gap: r.gap,
        h0: Some(r.h0),
        h: Some(r.h),
        outcome: r.outcome.into(),
        grains_before: Some(r.grains_before),
        discharged: Some(r.discharged),
        fell_off_ends: Some(r.fell_off_ends),
        engine: r.engine,
        version: VERSION.to_string(),
        scenario_hash: plan.scenario_hash.clone(),
        simulated_time: Some(r.simulated_time),
        flow_time: Some(r.flow_time),
        deposition_wall_s,
        discharge_wall_s: r.wall_time_s,
        deposition_cpu_s,
        discharge_cpu_s: cpu::since(cpu_start),
        failure: None,
    })
}

/// The refined widths of each pile, and the number of groups whose coarse results are not all there yet.
fn refinement(
    dir: &Path,
    cfg: &SweepConfig,
    plans: &[PilePlan],
    results: &[(TaskKey, serde_json::Value)],
    refine: &RefineSpec,
) -> Result<(HashMap<PileKey, Vec<f64>>, usize)> {
    let coarse = cfg.widths.widths();
    let seeds = cfg.seeds.seeds();
    // h per (group, width bits, seed), over time-limit-free coarse results.
    let mut h: BTreeMap<_, BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
    let mut have: BTreeMap<_, usize> = BTreeMap::new();
    let coarse_bits: BTreeSet<u64> = coarse.iter().map(|w| w.to_bits()).collect();
    for ((pile, wbits), v) in results {
        if !coarse_bits.contains(wbits) {
            continue;
        }
        *have.entry(pile.group()).or_default() += 1;
        if matches!(
            v.get("outcome").and_then(|o| o.as_str()),
            Some("time_limit" | "failed")
        ) {
            continue;
        }
        // h/h0: piles of one group differ in size, and the transition is where ⟨h/h0⟩ falls.
        let hv = v.get("h").and_then(|x| x.as_f64()).unwrap_or(0.0);
        let h0 = v.get("h0").and_then(|x| x.as_f64()).unwrap_or(0.0);
        let hv = if h0 > 0.0 { hv / h0 } else { 0.0 };
        h.entry(pile.group())
            .or_default()
            .entry(*wbits)
            .or_default()
            .push(hv);
    }
    let mut unsettled: BTreeMap<_, usize> = BTreeMap::new();
    for pile in unsettled_piles(dir)? {
        *unsettled.entry(pile.group()).or_default() += 1;
    }
    let mut extra = HashMap::new();
    let mut deferred = BTreeSet::new();
    let groups: BTreeSet<_> = plans.iter().map(|p| p.key.group()).collect();
    let mut peaks = BTreeMap::new();
    for g in groups {
        // Piles of the group that did not reach equilibrium have no lines; only the others are awaited.
        let settled = seeds.len() - unsettled.get(&g).copied().unwrap_or(0);
        if have.get(&g).copied().unwrap_or(0) < settled * coarse.len() {
            deferred.insert(g);
            continue;
        }
        let by_w = h.get(&g).cloned().unwrap_or_default();
        let at = |w: &f64| by_w.get(&w.to_bits()).map(Vec::as_slice).unwrap_or(&[]);
        let (sd_peak, _) = coarse.iter().map(|w| (*w, std_dev(at(w)))).fold(
            (coarse[0], f64::NEG_INFINITY),
            |a, b| if b.1 > a.1 { b } else { a },
        );
        // Centre on where ⟨h/h0⟩ crosses 1/2 (on the refinement grid): with many piles that is the σ_h peak
        // (P_clog = 1/2), with few it is robust where the σ_h argmax is noise (every coarse width all-clogged
        // or all-emptied, or two widths of nearly equal σ_h). Without a crossing, the σ_h argmax.
        let mean = |w: &f64| {
            let v = at(w);
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let crossing = coarse.windows(2).find_map(|p| {
            let (m0, m1) = (mean(&p[0]), mean(&p[1]));
            (m0 >= 0.5 && m1 < 0.5).then(|| {
                let w = p[0] + (p[1] - p[0]) * (m0 - 0.5) / (m0 - m1);
                (w / refine.step).round() * refine.step
            })
        });
        let peak = crossing.unwrap_or(sd_peak);
        peaks.insert(g, peak);
    }
    let n = (refine.span / refine.step + 1e-9).floor() as i64;
    for p in plans {
        let Some(&peak) = peaks.get(&p.key.group()) else {
            continue;
        };
        let ws: Vec<f64> = (-n..=n)
            .map(|k| snap(peak + k as f64 * refine.step))
            .filter(|w| *w > 0.0 && !coarse_bits.contains(&w.to_bits()))
            .collect();
        extra.insert(p.key.clone(), ws);
    }
    Ok((extra, deferred.len()))
}

/// Sample standard deviation (n − 1); 0 for fewer than two values.
fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Merges every result file in `dir` into one canonical `results.jsonl` (sorted by key, duplicates dropped
/// when identical but for wall times, refused otherwise); returns the number of lines.
pub fn merge(dir: &Path) -> Result<usize> {
    let mut merged: BTreeMap<TaskKey, serde_json::Value> = BTreeMap::new();
    for (key, value) in read_results(dir)? {
        match merged.get(&key) {
            Some(old) if strip_times(old) != strip_times(&value) => {
                return Err(Error::input(
                    "results",
                    format!(
                        "two different results for {} w = {}: the shards ran different sweeps or versions",
                        key.0.stem(),
                        f64::from_bits(key.1)
                    ),
                ))
            }
            Some(_) => {}
            None => {
                merged.insert(key, value);
            }
        }
    }
    let mut bytes = Vec::new();
    for v in merged.values() {
        bytes.extend(serde_json::to_vec(v).expect("serialisable"));
        bytes.push(b'\n');
    }
    fsio::atomic_write(&dir.join(RESULTS_FILE), &bytes)?;
    Ok(merged.len())
}

/// A record without its wall times: what must agree between two runs of the same task.
pub fn strip_times(v: &serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
    if let Some(o) = v.as_object_mut() {
        for k in [
            "deposition_wall_s",
            "discharge_wall_s",
            "deposition_cpu_s",
            "discharge_cpu_s",
        ] {
            o.remove(k);
        }
    }
    v
}

/// Reads a results file's complete lines without their wall times, sorted: what two runs of one sweep must
/// share. (Used by tests and by `merge`'s users to compare runs.)
pub fn canonical_lines(path: &Path) -> Result<Vec<String>> {
    let f = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut lines = Vec::new();
    for line in BufReader::new(f).lines() {
        let line = line.map_err(|e| Error::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(&line)
            .map_err(|e| Error::input(path.display().to_string(), e.to_string()))?;
        lines.push(strip_times(&v).to_string());
    }
    lines.sort();
    Ok(lines)
}

/// Writes a Slurm job-array script (`DIR/slurm/sweep.sbatch`) and its submitter (`DIR/slurm/submit.sh`):
/// `tasks` array tasks of `cpus` cores, a second array for the refinement if the sweep refines, then a merge.
pub fn emit_slurm(
    sweep_file: &Path,
    cfg: &SweepConfig,
    out: &Path,
    tasks: usize,
    cpus: usize,
) -> Result<PathBuf> {
    let exe = std::env::current_exe().map_err(|e| Error::io("granpile", e))?;
    let sweep = fs::canonicalize(sweep_file).map_err(|e| Error::io(sweep_file, e))?;
    fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let out = fs::canonicalize(out).map_err(|e| Error::io(out, e))?;
    let dir = out.join("slurm");
    let q = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
    let sbatch = format!(
        "#!/bin/bash\n\
         # granpile sweep as a Slurm job array: task K of N runs every pile whose index mod N is K.\n\
         #SBATCH --job-name=granpile-sweep\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --output={log}/%A_%a.out\n\
         set -euo pipefail\n\
         exec {exe} sweep {sweep} --out {out} --jobs \"${{SLURM_CPUS_PER_TASK:-{cpus}}}\" --progress never\n",
        last = tasks - 1,
        log = q(&dir),
        exe = q(&exe),
        sweep = q(&sweep),
        out = q(&out),
    );
    let refine = if cfg.refine.is_some() {
        "# The refinement needs every coarse result: a second pass of the array after the first.\n\
         jid=$(sbatch --parsable --dependency=afterok:$jid \"$here/sweep.sbatch\")\n"
    } else {
        ""
    };
    let submit = format!(
        "#!/bin/bash\n\
         # Submits the sweep array{r}, then merges the shards into results.jsonl. Prints the merge job's id.\n\
         set -euo pipefail\n\
         here=$(cd \"$(dirname \"$0\")\" && pwd)\n\
         jid=$(sbatch --parsable \"$here/sweep.sbatch\")\n\
         {refine}\
         sbatch --parsable --dependency=afterok:$jid --job-name=granpile-merge --output={log}/merge.out \
         --wrap \"{exe} sweep {sweep} --out {out} --merge\"\n",
        r = if cfg.refine.is_some() { " (twice: coarse, then refinement)" } else { "" },
        log = q(&dir),
        exe = q(&exe),
        sweep = q(&sweep),
        out = q(&out),
    );
    fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let script = dir.join("sweep.sbatch");
    fsio::atomic_write(&script, sbatch.as_bytes())?;
    let submitter = dir.join("submit.sh");
    fsio::atomic_write(&submitter, submit.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        for p in [&script, &submitter] {
            fs::set_permissions(p, fs::Permissions::from_mode(0o755))
                .map_err(|e| Error::io(p, e))?;
        }
    }
    Ok(submitter)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn costs_are_measured_or_scaled_by_the_measured_power_of_l() {
        let mut costs = BTreeMap::new();
        let key = |m: &str, l: f64| (m.to_string(), None, l.to_bits());
        costs.insert(key("fixed", 25.0), (vec![1.0, 3.0], vec![0.1, 0.1]));
        costs.insert(key("fixed", 50.0), (vec![8.0], vec![0.4]));
        costs.insert(key("none", 25.0), (vec![2.0], vec![0.2]));
        let (d, s, basis) = cost_at(&costs, "fixed", None, 25.0);
        assert_eq!((d, s), (Some(2.0), Some(0.1)));
        assert_eq!(basis, "measured, 2 piles");
        // 2 → 8 and 0.1 → 0.4 from L = 25 to 50: L^2 for both; at 100 four times the cost at 50.
        let (d, s, basis) = cost_at(&costs, "fixed", None, 100.0);
        assert!((d.unwrap() - 32.0).abs() < 1e-9 && (s.unwrap() - 1.6).abs() < 1e-9);
        assert!(basis.contains("L^2.00"), "{basis}");
        let (d, _, basis) = cost_at(&costs, "none", None, 50.0);
        assert!(
            (d.unwrap() - 2.0 * 2f64.powf(COST_EXPONENT)).abs() < 1e-9,
            "{basis}"
        );
        assert_eq!(
            cost_at(&costs, "contact_length", Some("chord"), 50.0).2,
            "no timing"
        );
    }

    #[test]
    fn widths_lie_on_a_grid_that_includes_both_ends() {
        let w = WidthSpec::Range {
            from: 1.0,
            to: 2.0,
            step: 0.2,
        }
        .widths();
        assert_eq!(w, vec![1.0, 1.2, 1.4, 1.6, 1.8, 2.0]);
    }

    #[test]
    fn shards_parse_and_refuse_out_of_range() {
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
        for bad in ["4/4", "1", "a/2", "0/0"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with("--shard:"), "{e}");
        }
    }

    #[test]
    fn a_torn_last_line_is_cut_before_appending() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.jsonl");
        fs::write(&p, "{\"a\":1}\n{\"a\":").unwrap();
        let sink = LineSink::open(&p).unwrap();
        sink.append(&serde_json::json!({"a": 2}), &p).unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "{\"a\":1}\n{\"a\":2}\n");
    }

    #[test]
    fn merge_patches_reach_the_scenario_and_are_validated() {
        let cfg = SweepConfig::from_json(
            r#"{"models": ["fixed"], "lengths": [10], "seeds": [1], "widths": [2],
                "variants": [{"name": "en0.2", "scenario": {"laws": {"normal": {"e_n": 0.2}}}}]}"#,
        )
        .unwrap();
        let plans = cfg.plans().unwrap();
        assert_eq!(plans.len(), 2);
        assert_ne!(plans[0].scenario_hash, plans[1].scenario_hash);
        assert_eq!(plans[1].key.stem(), "fixed+en0.2-L10-s1");
        let e = SweepConfig::from_json(
            r#"{"models": ["fixed"], "lengths": [10], "seeds": [1], "widths": [2],
                "variants": [{"name": "bad", "scenario": {"laws": {"normal": {"k_n": -1}}}}]}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("variants[0]") && e.contains("k_n"), "{e}");
    }

    /// The rolling-law options of MODEL §3.3 are reachable by a variant's merge patch over the model presets,
    /// and the baseline keeps the preset as it was (the options are not written out at their defaults, so its
    /// `scenario_hash` is the one it had before they existed).
    #[test]
    fn rolling_options_are_reachable_by_a_variant_patch() {
        let cfg = SweepConfig::from_json(
            r#"{"models": ["fixed", "contact-length"], "lengths": [10], "seeds": [1], "widths": [2],
                "variants": [
                  {"name": "no-substrate", "scenario": {"laws": {"rolling": {"substrate": false}}}},
                  {"name": "sds", "scenario": {"laws": {"rolling": {"displacement": "rolling_velocity"}}}}
                ]}"#,
        )
        .unwrap();
        let plans = cfg.plans().unwrap();
        let rolling = |variant: &str, model: &str| {
            plans
                .iter()
                .find(|p| p.key.variant == variant && p.key.model == model)
                .map(|p| p.scenario.laws.rolling.clone())
                .unwrap_or_else(|| panic!("{variant} {model}"))
        };
        assert_eq!(rolling("", "fixed"), RollingConfig::fixed(0.05, 0.0));
        assert_eq!(
            rolling("no-substrate", "fixed"),
            RollingConfig::fixed(0.05, 0.0).with_substrate(false)
        );
        assert_eq!(
            rolling("sds", "contact_length"),
            RollingConfig::contact_length(ContactLengthRule::Overlap, 0.0)
                .with_displacement(granpile_hooks::rolling::RollingDisplacement::RollingVelocity)
        );
        let text = serde_json::to_string(&rolling("", "fixed")).unwrap();
        assert_eq!(text, r#"{"model":"fixed","l_c":0.05,"gamma_r":0.0}"#);
        // Over `none` the options are refused, naming the variant and the field.
        let e = SweepConfig::from_json(
            r#"{"models": ["none"], "lengths": [10], "seeds": [1], "widths": [2],
                "variants": [{"name": "x", "scenario": {"laws": {"rolling": {"substrate": false}}}}]}"#,
        )
        .and_then(|c| c.plans())
        .unwrap_err()
        .to_string();
        assert!(e.contains("variants[0]") && e.contains("substrate"), "{e}");
    }
}
