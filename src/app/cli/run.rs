//! `granpile run`: a scenario for its duration, its outputs in a folder.

use std::fmt;
use std::path::PathBuf;

use clap::Args;

use super::{cancel_on_signals, check_output, precision, say, OutputKind, ProgressArgs};
use crate::app::run::{
    self, RunOptions, Summary, ENERGY_PLOT_FILE, FINAL_PICTURE_FILE, FINAL_STATE_FILE, SERIES_FILE,
    SUMMARY_FILE,
};
use crate::engine::{EngineKind, Precision};
use crate::error::{Error, Result};
use crate::scenario::{Kind, Scenario};

/// `granpile run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (JSON). Without it, the embedded default scenarios/small-heap.json runs.
    pub scenario: Option<PathBuf>,
    /// Engine, overriding the scenario's. A scenario without `engine` runs on native, the faster of the two;
    /// both step the same contact laws.
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Threads of the force loop (0: all cores). Results are bit-identical whatever the count.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Kernel precision, overriding the scenario's: f64, the only one (f32 was removed, docs/SPEED.md).
    #[arg(long, value_parser = precision)]
    pub precision: Option<Precision>,
    /// Output folder (default `out/<scenario name>`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// Runs `granpile run`.
pub fn execute(a: RunArgs) -> Result<()> {
    if let Some(out) = &a.out {
        check_output("--out", out, OutputKind::Folder { what: "outputs" })?;
    }
    crate::engine::set_default_threads(a.threads);
    let scenario = match &a.scenario {
        Some(path) => Scenario::load(path).map_err(|e| Kind::Run.of_file(path, e))?,
        None => Scenario::default_scenario(),
    };
    let scenario = if a.engine.is_some() || a.precision.is_some() {
        scenario.edit(|s| {
            s.engine = a.engine.unwrap_or(s.engine);
            s.precision = a.precision.unwrap_or(s.precision);
        })?
    } else {
        scenario
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&scenario.name));
    check_output("--out", &out, OutputKind::Folder { what: "outputs" })?;
    let report = run::run(
        &scenario,
        &RunOptions {
            out_dir: Some(out.clone()),
            progress: a.progress.mode(),
            cancel: cancel_on_signals()?,
        },
    )
    .map_err(|e| match e {
        // A run has no checkpoint: say that nothing was written and how to get the outputs.
        Error::Interrupted { message, .. } => Error::interrupted(
            format!(
                "{message}; no outputs written (a run is not resumable: run it again for series.csv, \
                 summary.json and final_state.json)"
            ),
            None,
        ),
        e => e,
    })?;
    let mut files = vec![SERIES_FILE, SUMMARY_FILE];
    if out.join(ENERGY_PLOT_FILE).exists() {
        files.push(ENERGY_PLOT_FILE);
    }
    if scenario.outputs.final_state {
        files.push(FINAL_STATE_FILE);
    }
    if out.join(FINAL_PICTURE_FILE).exists() {
        files.push(FINAL_PICTURE_FILE);
    }
    say(&format!(
        "{}\n{}\nwrote {} in {}\n",
        SummaryText(&report.summary),
        report.summary.rest_line(),
        files.join(", "),
        out.display()
    ));
    Ok(())
}

/// The two lines a run prints about itself.
// Belongs as `impl Display for Summary` in src/app/run.rs, next to the type (not this engineer's file).
struct SummaryText<'a>(&'a Summary);

impl fmt::Display for SummaryText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.0;
        write!(
            f,
            "{}: {} engine ({}), {} grains ({} free), {} steps of dt = {:.4e} (t = {:.4}) in {:.2} s \
             ({:.3e} particle-steps/s)\nfinal: kinetic energy {:.4e}, {} contacts, max overlap {:.3e}",
            s.scenario,
            s.engine,
            s.precision,
            s.grains,
            s.free_grains,
            s.steps,
            s.dt,
            s.simulated_time,
            s.wall_time_s,
            s.particle_steps_per_s,
            s.final_kinetic_energy,
            s.contacts,
            s.max_overlap,
        )
    }
}
