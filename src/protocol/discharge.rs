//! Discharge through an orifice (MODEL §5.2) and the order parameter h (§6).
//!
//! The run starts from the recorded equilibrium pile with the substrate disks of [`orifice`] removed (the
//! result reports the actual `gap` next to the requested `width`). Every `equilibrium.check_every` steps the
//! grains below y = −removal_depth are removed (counted as `discharged` when they left through the orifice,
//! |x| ≤ L/2, and as `fell_off_ends` otherwise), then:
//! - `emptied` when no free grain has covered x = 0 for `empty_hold` (the pile above the orifice is gone);
//! - `clogged` when all equilibrium criteria hold (an arch holds the pile), or `emptied` if at that moment
//!   no grain covers x = 0;
//! - `time_limit` after `max_time` of simulated time.
//!
//! The first check comes `check_every` steps after opening: at the opening instant the stored contact
//! forces still include the removed disks, so the pile would look balanced. After every step the overlap
//! guard (`discharge.overlap_guard`) watches the contacts; the deepest are reported as `max_overlap`.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::config::{DischargeConfig, EquilibriumConfig};
use super::deposit::{DepositionEnd, DepositionProgress};
use super::driver::{self, Driver, Found, Guard, MaxOverlap, Protocol, Stop};
use super::equilibrium::EquilibriumReport;
use super::measure::{centre_covered, height_at_centre};
use super::orifice::orifice;
use super::{DepositionScenario, ProtocolOptions};
use crate::engine::EngineSettings;
use crate::engine::{Engine, EngineKind, Precision};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;

/// How a discharge ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DischargeEnd {
    /// A new equilibrium with the orifice covered: an arch clogs it.
    Clogged,
    /// No grain covers the orifice any more.
    Emptied,
    /// The maximum simulated time was reached.
    TimeLimit,
}

/// What a discharge produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DischargeResult {
    /// Requested orifice width w.
    pub width: f64,
    /// Actual free gap between the remaining substrate disks (module docs).
    pub gap: Option<f64>,
    /// Substrate disks removed to open the orifice.
    pub substrate_removed: usize,
    /// Height over the centre before the discharge.
    pub h0: f64,
    /// Height over the centre at the end (0 when no grain covers x = 0).
    pub h: f64,
    /// How it ended.
    pub outcome: DischargeEnd,
    /// Grains that left through the orifice.
    pub discharged: usize,
    /// Grains that fell past the substrate ends.
    pub fell_off_ends: usize,
    /// Free grains before.
    pub grains_before: usize,
    /// Free grains after.
    pub grains_after: usize,
    /// Substrate length L.
    pub length: f64,
    /// Seed of the deposition.
    pub seed: u64,
    /// Engine.
    pub engine: EngineKind,
    /// Kernel precision.
    pub precision: Precision,
    /// Simulated time of the discharge.
    pub simulated_time: f64,
    /// Simulated time from the opening to the last check that removed a grain (0 when none left): the flow.
    /// The rest of `simulated_time` is spent settling, until the equilibrium criteria hold (`clogged`) or
    /// through the `empty_hold` (`emptied`). Known to one check interval (`equilibrium.check_every` steps),
    /// the cadence of the removals. In the L = 100 cost sweep the clogged discharges spent 98.6–100 % of
    /// their simulated time settling (docs/SPEED.md, "Session 15"). Read as 0 from results written before it
    /// was recorded.
    #[serde(default)]
    pub flow_time: f64,
    /// Steps of the discharge.
    pub steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// The last equilibrium check.
    pub equilibrium: Option<EquilibriumReport>,
    /// The deepest contacts of the discharge, relative to the smaller radius.
    #[serde(default)]
    pub max_overlap: MaxOverlap,
    /// Fingerprint of the remaining pile ([`crate::state::Grains::state_hash_hex`]).
    #[serde(default)]
    pub state_hash: String,
}

impl fmt::Display for DischargeResult {
    /// One line: width and gap, outcome, h against h0, grains out, times.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "w = {} (gap {}): {}, h = {:.4} (h0 = {:.4}), {} discharged, {} off the ends, t = {:.2} (flow {:.2}) in {:.2} s",
            self.width,
            self.gap.map_or("-".into(), |g| format!("{g:.4}")),
            self.outcome,
            self.h,
            self.h0,
            self.discharged,
            self.fell_off_ends,
            self.simulated_time,
            self.flow_time,
            self.wall_time_s
        )
    }
}

impl fmt::Display for DischargeEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DischargeEnd::Clogged => "clogged",
            DischargeEnd::Emptied => "emptied",
            DischargeEnd::TimeLimit => "time_limit",
        })
    }
}

/// A discharge's result and the remaining pile.
#[derive(Clone, Debug)]
pub struct DischargeOutcome {
    /// The result.
    pub result: DischargeResult,
    /// The remaining pile (also written to the run's checkpoint path, if any).
    pub checkpoint: Checkpoint,
    /// Every equilibrium check of the run, in order (`granpile discharge --checks`): the last is the
    /// result's `equilibrium`.
    pub checks: Vec<CheckRecord>,
}

/// One equilibrium check of a discharge: when, how many grains had left by then, and every criterion
/// (MODEL §5.3). A clogged run's checks show which criterion held last, and how its settling went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckRecord {
    /// Simulated time since the opening.
    pub t: f64,
    /// Grains that had left through the orifice.
    pub discharged: usize,
    /// Grains that had fallen past the substrate ends.
    pub fell_off_ends: usize,
    /// The criteria.
    pub equilibrium: EquilibriumReport,
}

/// Discharges the pile recorded in the checkpoint file at `path` through an orifice of width `width`.
pub fn discharge_file(
    path: &Path,
    width: f64,
    cfg: &DischargeConfig,
    opts: &ProtocolOptions,
) -> Result<DischargeResult> {
    discharge(&Checkpoint::load(path)?, width, cfg, opts).map(|o| o.result)
}

/// Discharges the pile recorded in `source` through an orifice of width `width` (module docs).
pub fn discharge(
    source: &Checkpoint,
    width: f64,
    cfg: &DischargeConfig,
    opts: &ProtocolOptions,
) -> Result<DischargeOutcome> {
    cfg.validate()?;
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::input(
            "width",
            format!("the orifice width must be a finite number > 0 (in d), got {width}"),
        ));
    }
    let scenario: DepositionScenario =
        serde_json::from_value(source.scenario.clone()).map_err(|e| {
            Error::input(
                "checkpoint",
                format!("not a deposition checkpoint (scenario: {e})"),
            )
        })?;
    pile_at_equilibrium(&super::deposit::progress_of(source)?, "its checkpoint")?;
    let dep = &scenario.deposition;
    let depth = cfg.removal_depth.unwrap_or(dep.removal_depth);
    let (kind, precision) = match cfg.engine {
        Some(o) => (o.kind, o.precision),
        None => (source.settings.engine, source.settings.precision),
    };
    let settings = EngineSettings {
        engine: kind,
        precision,
        ..source.settings.clone()
    };

    let wall = Instant::now();
    let mut engine = source.restore_with(kind, precision)?;
    let h0 = height_at_centre(engine.grains());
    let grains_before = engine.grains().n_free;
    let hole = orifice(engine.grains(), width);
    engine.remove_grains(&hole.removed);

    let driver = Driver {
        removal: Some(-depth),
        guard: Some(Guard {
            limits: cfg.overlap_guard,
            field: "discharge.overlap_guard".into(),
            k_n: settings.laws.normal.k_n,
        }),
        cancel: opts.cancel.clone(),
        display: driver::spinner(
            opts.progress,
            opts.board.as_ref(),
            &format!("discharge w = {width}"),
        ),
        frames: opts.frames.clone(),
        ..Driver::default()
    };
    let mut flow = Outflow {
        cfg,
        half: 0.5 * dep.length,
        start: (engine.time(), engine.steps()),
        discharged: 0,
        off_ends: 0,
        last_exit: 0.0,
        empty_since: None,
        checks: Vec::new(),
        max_overlap: MaxOverlap::default(),
    };
    let outcome = match driver.run(engine.as_mut(), &mut flow)?.stop {
        Stop::Finished(end) => end,
        Stop::Paused | Stop::Cancelled => {
            return Err(Error::interrupted(
                format!(
                    "the discharge stopped {} steps (t = {:.2}) after the opening",
                    engine.steps() - flow.start.1,
                    engine.time() - flow.start.0
                ),
                None,
            ))
        }
    };
    let g = engine.grains();
    let result = DischargeResult {
        width,
        gap: hole.gap,
        substrate_removed: hole.removed.len(),
        h0,
        h: height_at_centre(g),
        outcome,
        discharged: flow.discharged,
        fell_off_ends: flow.off_ends,
        grains_before,
        grains_after: g.n_free,
        length: dep.length,
        seed: scenario.seed,
        engine: kind,
        precision,
        simulated_time: engine.time() - flow.start.0,
        flow_time: flow.last_exit,
        steps: engine.steps() - flow.start.1,
        wall_time_s: wall.elapsed().as_secs_f64(),
        equilibrium: flow.checks.last().map(|c| c.equilibrium.clone()),
        max_overlap: flow.max_overlap,
        state_hash: g.state_hash_hex(),
    };
    let checkpoint = Checkpoint::capture(
        &settings,
        engine.as_ref(),
        None,
        source.scenario.clone(),
        serde_json::json!({ "discharge": result }),
    );
    if let Some(path) = &opts.checkpoint {
        checkpoint.save(path)?;
    }
    Ok(DischargeOutcome {
        result,
        checkpoint,
        checks: flow.checks,
    })
}

/// Refuses a deposition that is not finished at equilibrium: an unfinished one names the command that finishes
/// it (`file` names its checkpoint: a path, or "its checkpoint"), a time-limited one the fix.
pub fn pile_at_equilibrium(progress: &DepositionProgress, file: &str) -> Result<()> {
    match &progress.report {
        Some(r) if r.outcome == DepositionEnd::Equilibrium => Ok(()),
        Some(r) => Err(Error::input(
            "checkpoint",
            format!(
                "the deposition ended by {} in its {} phase, not at equilibrium; deposit again with \
                 a longer max_time / relax_max_time",
                r.outcome,
                r.time_limit_phase.map_or("last".to_string(), |p| p.to_string())
            ),
        )),
        None => Err(Error::input(
            "checkpoint",
            format!(
                "the deposition is unfinished ({} phase, {} rows released); finish it first with \
                 `granpile deposit --resume {file}`",
                progress.phase, progress.rows
            ),
        )),
    }
}

/// The discharge's side of the driver's stages.
struct Outflow<'a> {
    cfg: &'a DischargeConfig,
    /// Half the substrate length: grains removed within it left through the orifice.
    half: f64,
    /// Time and step count at the opening.
    start: (f64, u64),
    discharged: usize,
    off_ends: usize,
    /// Time since the opening of the last check that removed a grain.
    last_exit: f64,
    /// Since when no grain covers x = 0.
    empty_since: Option<f64>,
    /// Every check so far (the last one is the result's `equilibrium`).
    checks: Vec<CheckRecord>,
    max_overlap: MaxOverlap,
}

impl Protocol for Outflow<'_> {
    type End = DischargeEnd;

    fn due(&self, steps: u64) -> bool {
        steps != self.start.1 && (steps - self.start.1) % self.cfg.equilibrium.check_every == 0
    }

    fn equilibrium(&self) -> Option<&EquilibriumConfig> {
        Some(&self.cfg.equilibrium)
    }

    fn check(&mut self, engine: &mut dyn Engine, found: Found) -> Result<Option<DischargeEnd>> {
        let t = engine.time() - self.start.0;
        if !found.fallen.is_empty() {
            self.last_exit = t;
        }
        for f in &found.fallen {
            if f.x.abs() <= self.half {
                self.discharged += 1;
            } else {
                self.off_ends += 1;
            }
        }
        let eq = found.equilibrium.expect("asked for at every check");
        let holds = eq.holds;
        self.checks.push(CheckRecord {
            t,
            discharged: self.discharged,
            fell_off_ends: self.off_ends,
            equilibrium: eq,
        });
        let covered = centre_covered(engine.grains());
        if covered {
            self.empty_since = None;
        } else if t - *self.empty_since.get_or_insert(t) >= self.cfg.empty_hold {
            return Ok(Some(DischargeEnd::Emptied));
        }
        Ok(if holds {
            Some(if covered {
                DischargeEnd::Clogged
            } else {
                DischargeEnd::Emptied
            })
        } else if t >= self.cfg.max_time {
            Some(DischargeEnd::TimeLimit)
        } else {
            None
        })
    }

    fn status(&self, engine: &dyn Engine) -> String {
        format!(
            "t = {:.1}, discharged {}, h = {:.2}: {}",
            engine.time() - self.start.0,
            self.discharged,
            height_at_centre(engine.grains()),
            (self.checks.last()).map_or(String::new(), |c| c.equilibrium.summary())
        )
    }

    fn max_overlap(&mut self) -> Option<&mut MaxOverlap> {
        Some(&mut self.max_overlap)
    }
}
