//! `granpile run`: step a scenario for its duration and record what happened.
//!
//! [`run`] is the library entry point (the CLI, the tests and the benches call it). It drives the engine
//! ([`crate::protocol::driver`]) for the scenario's duration, records a time series every
//! `outputs.series_every` steps (and at the first and the last step), removes the free grains that fell below
//! `remove_below` (checked every [`REMOVAL_CHECK_EVERY`] steps at most, counted from the last series row),
//! stops on a contact beyond `overlap_guard` and on a NaN or an infinity (writing the last good state to
//! `last_good.ckpt`, [`LAST_GOOD_FILE`]), then writes, each atomically through [`crate::io::fsio`]:
//! - `series.csv`: `step,t,kinetic_energy,contacts,max_overlap`;
//! - `summary.json`: [`Summary`], with the grains removed and whether the scene came to rest ([`Rest`]);
//! - `final_state.json`: [`FinalState`] (unless `outputs.final_state` is false);
//! - `final_state.png`: a picture of the final state ([`crate::io::render`]), when grains are left.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use granpile_hooks::law::LawSummary;
use granpile_hooks::ModeBound;

use crate::engine::{
    self, ContactRecord, Engine, EngineKind, EngineSettings, Precision, StageTimes,
};
use crate::error::Result;
use crate::io::checkpoint::Checkpoint;
use crate::io::fsio;
use crate::io::render::{self, PileView, RenderOptions};
use crate::protocol::driver::{self, Cancel, Driver, Found, Guard, Protocol, Stop};
use crate::protocol::EquilibriumConfig;
use crate::scenario::Scenario;
use crate::state::{GrainId, Grains};

/// File names inside the output folder.
pub const SERIES_FILE: &str = "series.csv";
/// See [`SERIES_FILE`].
pub const SUMMARY_FILE: &str = "summary.json";
/// See [`SERIES_FILE`].
pub const FINAL_STATE_FILE: &str = "final_state.json";

/// Plot of the kinetic energy against time, written beside the series.
pub const ENERGY_PLOT_FILE: &str = "kinetic_energy.png";

/// The last good state of a run stopped by a NaN or an infinity, a checkpoint ([`crate::protocol::driver`]):
/// `granpile render` draws it, `granpile export` converts it.
pub const LAST_GOOD_FILE: &str = "last_good.ckpt";

/// Picture of the final state, written beside the series.
pub const FINAL_PICTURE_FILE: &str = "final_state.png";

/// Steps between two checks for grains below `remove_below` (at most; series rows also end a chunk).
pub const REMOVAL_CHECK_EVERY: u64 = 100;

/// Header of `series.csv`.
pub const SERIES_HEADER: &str = "step,t,kinetic_energy,contacts,max_overlap";

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Folder for the outputs; `None` keeps everything in memory.
    pub out_dir: Option<PathBuf>,
    /// Progress on stderr over the run's steps (default none).
    pub progress: crate::progress::ProgressMode,
    /// Stops the run before its next step once set (the run then returns the cancellation error).
    pub cancel: Cancel,
}

/// Wall time per stage, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Neighbour search / Rapier broad and narrow phase.
    pub detection: f64,
    /// Contact kernel over all pairs.
    pub forces: f64,
    /// Kicks, drift and prediction.
    pub integration: f64,
}

impl StageSeconds {
    /// Converts engine stage times.
    pub fn of(t: &StageTimes) -> Self {
        Self {
            detection: t.detection.as_secs_f64(),
            forces: t.forces.as_secs_f64(),
            integration: t.integration.as_secs_f64(),
        }
    }

    /// `self − earlier`, stage by stage.
    pub fn since(&self, earlier: &StageSeconds) -> Self {
        Self {
            detection: self.detection - earlier.detection,
            forces: self.forces - earlier.forces,
            integration: self.integration - earlier.integration,
        }
    }
}

/// One row of `series.csv`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeriesRow {
    /// Steps taken.
    pub step: u64,
    /// Simulated time.
    pub t: f64,
    /// Kinetic energy of the free grains, translational and rotational.
    pub kinetic_energy: f64,
    /// Touching contacts.
    pub contacts: usize,
    /// Largest overlap.
    pub max_overlap: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Engine that ran it.
    pub engine: EngineKind,
    /// Kernel precision.
    pub precision: Precision,
    /// Grains at the end, free and fixed.
    pub grains: usize,
    /// Free grains at the end.
    pub free_grains: usize,
    /// Free grains removed below `remove_below`.
    pub removed: usize,
    /// Steps taken.
    pub steps: u64,
    /// Time step.
    pub dt: f64,
    /// Simulated time, steps × dt.
    pub simulated_time: f64,
    /// Wall time of the driven loop (steps and periodic stages), seconds.
    pub wall_time_s: f64,
    /// Σ grains × steps / wall time (grains counted free and fixed, as they were at each step).
    pub particle_steps_per_s: f64,
    /// Kinetic energy at the end.
    pub final_kinetic_energy: f64,
    /// Touching contacts at the end.
    pub contacts: usize,
    /// Largest overlap at the end.
    pub max_overlap: f64,
    /// Sliding contacts at the end.
    pub sliding: usize,
    /// Contacts at the rolling cap at the end.
    pub rolling_at_cap: usize,
    /// How many times detection ran.
    pub detections: u64,
    /// Wall time per stage.
    pub stages_s: StageSeconds,
    /// The resolved contact laws.
    pub laws: LawSummary,
    /// The stability bound of every active mode.
    pub stability: Vec<ModeBound>,
    /// Fingerprint of the final state ([`crate::state::Grains::state_hash_hex`]): runs that agree bit for
    /// bit have the same.
    pub state_hash: String,
    /// Whether the scene came to rest.
    pub rest: Rest,
}

/// Whether a scene came to rest: its kinetic energy per free grain against the threshold of the study's first
/// equilibrium criterion (MODEL §5.3; [`EquilibriumConfig::kinetic_energy`], 1e-8 m_max g d). The other
/// criteria (forces, sliding, the substrate's reaction) need a pile on a substrate; this one says whether
/// anything still moves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Rest {
    /// Kinetic energy per free grain at the end (m_max g d; 0 without free grains).
    pub kinetic_energy_per_grain: f64,
    /// The threshold.
    pub threshold: f64,
    /// Below it.
    pub at_rest: bool,
}

impl Rest {
    /// The rest of `grains` against the default threshold.
    pub fn of(grains: &crate::state::Grains) -> Self {
        let threshold = EquilibriumConfig::default().kinetic_energy;
        let kinetic_energy_per_grain = if grains.n_free == 0 {
            0.0
        } else {
            grains.kinetic_energy() / grains.n_free as f64
        };
        Self {
            kinetic_energy_per_grain,
            threshold,
            at_rest: kinetic_energy_per_grain < threshold,
        }
    }
}

impl Summary {
    /// `removed: 3 grains below remove_below; at rest: yes (kinetic energy per free grain 2.1e-12 < 1e-8
    /// m_max g d)`, or `at rest: no (… ≥ …)`.
    pub fn rest_line(&self) -> String {
        let r = &self.rest;
        format!(
            "removed: {} grain{} below remove_below; at rest: {} (kinetic energy per free grain {:.2e} {} {:.0e} \
             m_max g d)",
            self.removed,
            if self.removed == 1 { "" } else { "s" },
            if r.at_rest { "yes" } else { "no" },
            r.kinetic_energy_per_grain,
            if r.at_rest { "<" } else { "≥" },
            r.threshold
        )
    }
}

impl fmt::Display for Summary {
    /// What ran, how fast, and the final state in two lines.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: {} engine ({}), {} grains ({} free), {} steps of dt = {:.4e} (t = {:.4}) in {:.2} s \
             ({:.3e} particle-steps/s)",
            self.scenario,
            self.engine,
            self.precision,
            self.grains,
            self.free_grains,
            self.steps,
            self.dt,
            self.simulated_time,
            self.wall_time_s,
            self.particle_steps_per_s
        )?;
        writeln!(
            f,
            "final: kinetic energy {:.4e}, {} contacts, max overlap {:.3e}, state {}",
            self.final_kinetic_energy, self.contacts, self.max_overlap, self.state_hash
        )?;
        writeln!(f, "{}", self.rest_line())
    }
}

/// One grain of `final_state.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GrainRecord {
    /// Stable id.
    pub id: GrainId,
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Velocity x.
    pub vx: f64,
    /// Velocity y.
    pub vy: f64,
    /// Angular velocity.
    pub omega: f64,
    /// Radius.
    pub radius: f64,
    /// Fixed grain.
    pub fixed: bool,
}

/// `final_state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinalState {
    /// Simulated time.
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Grains, sorted by id.
    pub grains: Vec<GrainRecord>,
    /// Touching contacts with their history, sorted by (i, j).
    pub contacts: Vec<ContactRecord>,
}

/// Everything a run produced.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The summary.
    pub summary: Summary,
    /// The time series.
    pub series: Vec<SeriesRow>,
    /// The final state.
    pub final_state: FinalState,
}

impl SeriesRow {
    /// The row of an engine's current state.
    pub fn of(e: &dyn Engine) -> Self {
        let s = e.stats();
        Self {
            step: e.steps(),
            t: e.time(),
            kinetic_energy: e.grains().kinetic_energy(),
            contacts: s.contacts,
            max_overlap: s.max_overlap,
        }
    }
}

/// The final state of an engine, grains sorted by id.
pub fn final_state(e: &dyn Engine) -> FinalState {
    let g = e.grains();
    let mut grains: Vec<GrainRecord> = (0..g.len())
        .map(|s| GrainRecord {
            id: g.id[s],
            x: g.x[s],
            y: g.y[s],
            vx: g.vx[s],
            vy: g.vy[s],
            omega: g.omega[s],
            radius: g.radius[s],
            fixed: !g.is_free(s),
        })
        .collect();
    grains.sort_by_key(|r| r.id);
    FinalState {
        time: e.time(),
        steps: e.steps(),
        grains,
        contacts: e.contacts(),
    }
}

/// Renders the time series as CSV (full precision, `{}` of f64 round-trips).
pub fn series_csv(rows: &[SeriesRow]) -> String {
    let mut out = String::with_capacity(64 * (rows.len() + 1));
    out.push_str(SERIES_HEADER);
    out.push('\n');
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{},{}\n",
            r.step, r.t, r.kinetic_energy, r.contacts, r.max_overlap
        ));
    }
    out
}

/// `run`'s side of the driver's stages: the series rows, the removal cadence and the end.
struct Recorder {
    /// Steps to take.
    total: u64,
    /// Steps between series rows.
    every: u64,
    /// Whether grains are removed (a removal check ends every chunk of at most [`REMOVAL_CHECK_EVERY`]
    /// steps, counted from the last series row).
    removal: bool,
    series: Vec<SeriesRow>,
    removed: usize,
    /// The engine's settings and the scenario, for the last good state.
    settings: EngineSettings,
    scenario: serde_json::Value,
}

impl Protocol for Recorder {
    type End = ();

    fn due(&self, s: u64) -> bool {
        s > 0
            && (s == self.total
                || s % self.every == 0
                || (self.removal && (s % self.every) % REMOVAL_CHECK_EVERY == 0))
    }

    fn check(&mut self, engine: &mut dyn Engine, found: Found) -> Result<Option<()>> {
        self.removed += found.fallen.len();
        let s = engine.steps();
        if s % self.every == 0 || s == self.total {
            self.series.push(SeriesRow::of(engine));
        }
        Ok((s == self.total).then_some(()))
    }

    fn capture(&self, engine: &dyn Engine) -> Option<Checkpoint> {
        let progress =
            serde_json::json!({ "run": { "steps": self.total, "removed": self.removed } });
        Some(Checkpoint::capture(
            &self.settings,
            engine,
            None,
            self.scenario.clone(),
            progress,
        ))
    }
}

/// Runs `scenario` for its duration with its engine and precision, recording the series and, with an
/// output folder, writing the three files.
pub fn run(scenario: &Scenario, opts: &RunOptions) -> Result<RunReport> {
    let prepared = scenario.prepare()?;
    let laws = prepared.setup.laws.summary().clone();
    let settings = EngineSettings {
        engine: scenario.engine,
        precision: scenario.precision,
        dt: prepared.setup.dt,
        gravity: prepared.setup.gravity,
        skin: prepared.setup.skin,
        laws: scenario.laws.clone(),
        detection: Default::default(),
    };
    let mut engine = engine::build(scenario.engine, scenario.precision, prepared.setup);
    let mut recorder = Recorder {
        total: prepared.steps,
        every: scenario.outputs.series_every,
        removal: scenario.remove_below.is_some(),
        series: vec![SeriesRow::of(engine.as_ref())],
        removed: 0,
        settings,
        scenario: serde_json::to_value(&**scenario).expect("a scenario serialises"),
    };
    let session = Driver {
        removal: scenario.remove_below,
        guard: Some(Guard {
            limits: scenario.overlap_guard,
            field: "overlap_guard".into(),
            k_n: scenario.laws.normal.k_n,
        }),
        cancel: opts.cancel.clone(),
        display: driver::bar(opts.progress, prepared.steps),
        last_good: opts.out_dir.as_ref().map(|d| d.join(LAST_GOOD_FILE)),
        ..Driver::default()
    }
    .run(engine.as_mut(), &mut recorder)?;
    if session.stop != Stop::Finished(()) {
        return Err(driver::cancelled(engine.as_ref(), "the run"));
    }

    let g = engine.grains();
    let stats = engine.stats().clone();
    let wall_s = session.wall.as_secs_f64();
    let summary = Summary {
        scenario: scenario.name.clone(),
        engine: engine.kind(),
        precision: scenario.precision,
        grains: g.len(),
        free_grains: g.n_free,
        removed: recorder.removed,
        steps: engine.steps(),
        dt: engine.dt(),
        simulated_time: engine.time(),
        wall_time_s: wall_s,
        particle_steps_per_s: if wall_s > 0.0 {
            session.particle_steps as f64 / wall_s
        } else {
            0.0
        },
        final_kinetic_energy: g.kinetic_energy(),
        contacts: stats.contacts,
        max_overlap: stats.max_overlap,
        sliding: stats.sliding,
        rolling_at_cap: stats.rolling_at_cap,
        detections: engine.detections(),
        stages_s: StageSeconds::of(&engine.stage_times()),
        laws,
        stability: prepared.bounds,
        state_hash: g.state_hash_hex(),
        rest: Rest::of(g),
    };
    let report = RunReport {
        summary,
        series: recorder.series,
        final_state: final_state(engine.as_ref()),
    };
    if let Some(dir) = &opts.out_dir {
        write_outputs(dir, scenario, &report)?;
        if !g.is_empty() {
            write_picture(&dir.join(FINAL_PICTURE_FILE), scenario, &report.summary, g)?;
        }
    }
    Ok(report)
}

/// Draws the final state: the scenario and time in the title, the grains left, the removed ones and the rest
/// in the caption.
fn write_picture(path: &Path, scenario: &Scenario, s: &Summary, g: &Grains) -> Result<()> {
    let caption = format!(
        "t = {:.2} · {} free grains · {} removed · {}",
        s.simulated_time,
        s.free_grains,
        s.removed,
        if s.rest.at_rest {
            "at rest".to_string()
        } else {
            format!(
                "still moving (kinetic energy per grain {:.1e})",
                s.rest.kinetic_energy_per_grain
            )
        }
    );
    let opts = RenderOptions {
        k_n: scenario.laws.normal.k_n,
        title: Some(format!("{}: final state", scenario.name)),
        ..RenderOptions::default()
    };
    render::render_views(
        &[PileView {
            caption,
            ..PileView::new(g)
        }],
        &opts,
        path,
    )
}

/// Writes series.csv, summary.json and (if asked for) final_state.json into `dir`.
pub fn write_outputs(dir: &Path, scenario: &Scenario, report: &RunReport) -> Result<()> {
    fsio::atomic_write(
        &dir.join(SERIES_FILE),
        series_csv(&report.series).as_bytes(),
    )?;
    // A log axis shows relaxation over decades; a run that is at rest throughout (E = 0) has nothing to plot.
    let energy: Vec<(f64, f64)> = report
        .series
        .iter()
        .map(|r| (r.t, r.kinetic_energy))
        .collect();
    if energy.iter().any(|&(_, e)| e > 0.0) {
        crate::io::plot::time_series(
            &dir.join(ENERGY_PLOT_FILE),
            &format!("{}: kinetic energy", scenario.name),
            "t (sqrt(d/g))",
            &[("kinetic energy (m_max g d)", &energy)],
            true,
        )?;
    }
    if scenario.outputs.final_state {
        fsio::write_json(&dir.join(FINAL_STATE_FILE), &report.final_state)?;
    }
    fsio::write_json(&dir.join(SUMMARY_FILE), &report.summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_csv_round_trips_every_value() {
        let rows = [
            SeriesRow {
                step: 0,
                t: 0.0,
                kinetic_energy: 0.25,
                contacts: 0,
                max_overlap: 0.0,
            },
            SeriesRow {
                step: 7,
                t: 7.0 * 0.0011472,
                kinetic_energy: 1.0 / 3.0,
                contacts: 12,
                max_overlap: 1.234e-5,
            },
        ];
        let text = series_csv(&rows);
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(SERIES_HEADER));
        for (line, r) in lines.zip(rows.iter()) {
            let v: Vec<&str> = line.split(',').collect();
            assert_eq!(v.len(), 5);
            assert_eq!(v[0].parse::<u64>().unwrap(), r.step);
            assert_eq!(v[1].parse::<f64>().unwrap(), r.t);
            assert_eq!(v[2].parse::<f64>().unwrap(), r.kinetic_energy);
            assert_eq!(v[3].parse::<usize>().unwrap(), r.contacts);
            assert_eq!(v[4].parse::<f64>().unwrap(), r.max_overlap);
        }
        assert_eq!(text.lines().count(), 3);
    }
}
