//! The command line (clap derive). Every subcommand is an `Args` struct and a function that returns
//! [`Result`]; `main` prints an error as `error: <field>: <message>` on stderr and exits with
//! [`crate::error::Error::exit_code`] (2 for bad input; clap's own usage errors exit 2 as well).
//!
//! Subcommands `deposit`, `discharge`, `render` and `export` are to be added beside `run` and `bench` by the
//! protocol and output modules: a variant in [`Command`] and an arm in [`execute`].

use std::io::Write;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::bench::{self, BenchOptions};
use crate::engine::{EngineKind, Precision};
use crate::error::{Error, Result};
use crate::run::{self, RunOptions, FINAL_STATE_FILE, SERIES_FILE, SUMMARY_FILE};
use crate::scenario::Scenario;

/// granpile: two-dimensional granular piles with rolling resistance.
#[derive(Debug, Parser)]
#[command(name = "granpile", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario for its duration; write series.csv, summary.json and final_state.json.
    Run(RunArgs),
    /// Measure particle-steps per second of the engines on the benchmark heap.
    Bench(BenchArgs),
}

/// `granpile run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (JSON). Without it, the embedded default scenarios/small-heap.json runs.
    pub scenario: Option<PathBuf>,
    /// Engine, overriding the scenario's.
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Kernel precision, overriding the scenario's (f32 needs the native engine).
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Output folder (default out/<scenario name>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `granpile bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Engine to measure (default: both, native first).
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Approximate number of free grains of the heap (rounded up to whole lattice rows).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=crate::scenario::MAX_GRAINS as u64))]
    pub grains: u64,
    /// Timed steps per repeat.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: u64,
    /// Timed repeats; the median is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub repeats: u64,
    /// Untimed warm-up steps: the lattice falls and settles into a dense pile (20 000 steps ≈ 20 time units,
    /// as the LAMMPS reference deposition); grains spilling past the substrate are removed meanwhile.
    #[arg(long, default_value_t = 20_000)]
    pub warmup: u64,
    /// Kernel precision of the native engine (the rapier engine is always f64).
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    pub precision: Precision,
    /// Print exactly one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs a parsed command line.
pub fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run_command(a),
        Command::Bench(a) => bench_command(a),
    }
}

/// Prints to stdout; a closed pipe (`| head`) is not an error worth a panic.
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

fn run_command(a: RunArgs) -> Result<()> {
    let mut scenario = match &a.scenario {
        Some(path) => Scenario::load(path)?,
        None => Scenario::default_scenario(),
    };
    if let Some(e) = a.engine {
        scenario.engine = e;
    }
    if let Some(p) = a.precision {
        scenario.precision = p;
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&scenario.name));
    if out.is_file() {
        return Err(Error::input(
            "--out",
            format!("{} is a file; give a folder for the outputs", out.display()),
        ));
    }
    let report = run::run(
        &scenario,
        &RunOptions {
            out_dir: Some(out.clone()),
            progress: !a.quiet,
        },
    )?;
    let s = &report.summary;
    let mut files = vec![SERIES_FILE, SUMMARY_FILE];
    if scenario.outputs.final_state {
        files.push(FINAL_STATE_FILE);
    }
    say(&format!(
        "{}: {} engine ({}), {} grains ({} free), {} steps of dt = {:.4e} (t = {:.4}) in {:.2} s \
         ({:.3e} particle-steps/s)\nfinal: kinetic energy {:.4e}, {} contacts, max overlap {:.3e}\nwrote {} in {}\n",
        s.scenario,
        s.engine,
        match s.precision {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        },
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
        files.join(", "),
        out.display()
    ));
    Ok(())
}

fn bench_command(a: BenchArgs) -> Result<()> {
    let opts = BenchOptions {
        engines: match a.engine {
            Some(e) => vec![e],
            None => vec![EngineKind::Native, EngineKind::Rapier],
        },
        grains: a.grains as usize,
        steps: a.steps,
        repeats: a.repeats as usize,
        warmup: a.warmup,
        native_precision: a.precision,
    };
    if a.engine == Some(EngineKind::Rapier) && a.precision == Precision::F32 {
        return Err(Error::input(
            "--precision",
            "f32 is available with the native engine only; use --engine native or drop --precision",
        ));
    }
    let report = bench::bench(&opts)?;
    if a.json {
        let mut text = serde_json::to_string(&report).expect("a bench report serialises to JSON");
        text.push('\n');
        say(&text);
    } else {
        say(&format!(
            "benchmark heap: {} warm-up steps, then {} × {} timed steps (median reported)\n{}",
            opts.warmup,
            opts.repeats,
            opts.steps,
            bench::table(&report)
        ));
    }
    Ok(())
}
