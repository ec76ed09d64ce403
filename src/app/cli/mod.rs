//! The command line (clap derive). Every subcommand is an `Args` struct and a function that returns
//! [`Result`]; `main` prints an error as `error: <field>: <message>` on stderr and exits with
//! [`crate::error::Error::exit_code`] (2 for bad input; clap's own usage errors exit 2 as well).
//!
//! - `run`, `bench`: a scenario for its duration; the engine benchmark;
//! - `deposit`, `discharge`: the study's protocol ([`crate::protocol`]);
//! - `render`, `export`: pictures and files for other tools from a checkpoint or a `final_state.json`
//!   ([`crate::io::state_file`]).

use std::collections::HashSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile_hooks::LawConfig;

use crate::app::bench::{self, BenchOptions};
use crate::app::run::{
    self, RunOptions, ENERGY_PLOT_FILE, FINAL_STATE_FILE, SERIES_FILE, SUMMARY_FILE,
};
use crate::engine::{EngineKind, Precision};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::export::{self, ExportFormat};
use crate::io::render::{self, ColourBy, RenderOptions};
use crate::io::state_file;
use crate::protocol::orifice::{orifice, widest_orifice};
use crate::protocol::{
    self, DepositionEnd, DepositionReport, DepositionScenario, DischargeConfig, DischargeResult,
    Model,
};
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
    /// Grow a pile by a dense rain until it is at mechanical equilibrium; write it as a checkpoint.
    Deposit(DepositArgs),
    /// Open an orifice of each width in a deposited pile and run until it clogs or empties; report h.
    Discharge(DischargeArgs),
    /// Draw one or several piles (checkpoints or final_state.json) as PNG or SVG.
    Render(RenderArgs),
    /// Write a pile (checkpoint or final_state.json) as VTK, LAMMPS data or CSV.
    Export(ExportArgs),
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
    /// Output folder (default `out/<scenario name>`).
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
    /// Untimed warm-up steps: the lattice falls and settles into a dense pile (10 000 steps of dt = 2e-3 = 20 time units,
    /// as the LAMMPS reference deposition); grains spilling past the substrate are removed meanwhile.
    #[arg(long, default_value_t = 10_000)]
    pub warmup: u64,
    /// Kernel precision of the native engine (the rapier engine is always f64).
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    pub precision: Precision,
    /// Print exactly one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `granpile deposit`.
#[derive(Debug, Args)]
pub struct DepositArgs {
    /// Rolling-resistance model (required without --scenario; with one, replaces its `laws.rolling`).
    #[arg(long, value_enum)]
    pub model: Option<Model>,
    /// Substrate length L in d, a whole number of substrate diameters (required without --scenario).
    #[arg(long, value_name = "L", allow_negative_numbers = true)]
    pub length: Option<f64>,
    /// Seed of the rain (required without --scenario).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Engine (default: the scenario's, else native; both give the same pile bit for bit).
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// A deposition scenario (scenarios/deposition/*.json); --model, --length, --seed and --engine given
    /// explicitly override it.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Checkpoint file to write the final pile to (atomically).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Also draw the final pile (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub picture: Option<PathBuf>,
    /// Print exactly one JSON object (the deposition report) on stdout instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
}

/// `granpile discharge`.
#[derive(Debug, Args)]
pub struct DischargeArgs {
    /// Checkpoint of an equilibrium pile written by `granpile deposit`.
    #[arg(value_name = "CHECKPOINT")]
    pub checkpoint: PathBuf,
    /// Orifice width w in d (repeat, or separate by commas, for several; each runs on a fresh copy of the pile).
    #[arg(
        long = "width",
        value_name = "W",
        required = true,
        allow_negative_numbers = true,
        value_delimiter = ','
    )]
    pub widths: Vec<f64>,
    /// Print exactly one JSON array, one object per width in the order given, instead of a table.
    #[arg(long)]
    pub json: bool,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
    /// Write each remaining pile as `DIR/w<W>.ckpt`.
    #[arg(long, value_name = "DIR")]
    pub keep: Option<PathBuf>,
}

/// `granpile render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Checkpoints (.ckpt) or final_state.json files; several are drawn side by side (or stacked) at one scale.
    #[arg(value_name = "STATE", required = true)]
    pub states: Vec<PathBuf>,
    /// Picture file: .png or .svg.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Colour of the free grains: one colour, number of contacts, or sum of elastic normal forces.
    #[arg(long, value_enum, default_value_t = ColourBy::None)]
    pub by: ColourBy,
    /// Normal stiffness for --by force (default: the checkpoints' k_n, else 1000).
    #[arg(long = "kn", value_name = "K", allow_negative_numbers = true)]
    pub kn: Option<f64>,
    /// Draw each free grain's orientation as a tick from centre to rim.
    #[arg(long)]
    pub ticks: bool,
    /// Picture width in pixels (PNG) or user units (SVG), 200 to 16384.
    #[arg(long, value_name = "PX", default_value_t = 1600)]
    pub width: u32,
    /// Title above the picture.
    #[arg(long, value_name = "T")]
    pub title: Option<String>,
    /// Label of each STATE, in order (default: the file stem, or the folder of a final_state.json).
    #[arg(long = "label", value_name = "L")]
    pub labels: Vec<String>,
}

/// `granpile export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A checkpoint (.ckpt) or a final_state.json.
    #[arg(value_name = "STATE")]
    pub state: PathBuf,
    /// Output format (vtk: legacy .vtk, or XML when --out ends in .vtu).
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Output file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Runs a parsed command line.
pub fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run_command(a),
        Command::Bench(a) => bench_command(a),
        Command::Deposit(a) => deposit_command(a),
        Command::Discharge(a) => discharge_command(a),
        Command::Render(a) => render_command(a),
        Command::Export(a) => export_command(a),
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
            ..RunOptions::default()
        },
    )?;
    let s = &report.summary;
    let mut files = vec![SERIES_FILE, SUMMARY_FILE];
    if out.join(ENERGY_PLOT_FILE).exists() {
        files.push(ENERGY_PLOT_FILE);
    }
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
            opts.warmup, opts.repeats, opts.steps, report
        ));
    }
    Ok(())
}

/// Prints one JSON value and a newline on stdout.
fn say_json<T: serde::Serialize>(value: &T) {
    let mut text = serde_json::to_string(value).expect("granpile reports serialise to JSON");
    text.push('\n');
    say(&text);
}

/// Refuses an output path that is an existing folder (the atomic rename would fail late, after the work).
fn check_out_file(field: &str, path: &Path) -> Result<()> {
    if path.is_dir() {
        return Err(Error::input(
            field,
            format!("{} is a folder; give a file name", path.display()),
        ));
    }
    Ok(())
}

/// Refuses a picture path whose extension is neither .png nor .svg, before any work is done.
fn check_picture(field: &str, path: &Path) -> Result<()> {
    check_out_file(field, path)?;
    match path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .as_deref()
    {
        Some("png") | Some("svg") => Ok(()),
        other => Err(Error::input(
            field,
            format!(
                "cannot draw a picture as {}: use a file name ending in .png or .svg",
                other.map_or("a file without extension".to_string(), |e| format!(".{e}"))
            ),
        )),
    }
}

/// The rolling-resistance part of a law set, in words.
fn rolling_name(laws: &LawConfig) -> String {
    match laws.rolling {
        RollingConfig::None => "no rolling resistance".into(),
        RollingConfig::Fixed { l_c, .. } => format!("fixed rolling resistance, l_c = {l_c}"),
        RollingConfig::ContactLength { rule, .. } => format!(
            "contact-length rolling resistance, l_c = {}",
            match rule {
                ContactLengthRule::Chord => "chord",
                ContactLengthRule::Overlap => "overlap",
            }
        ),
    }
}

/// The deposition scenario of the command line: the file (if any) with the flags given laid over it.
fn deposition_scenario(a: &DepositArgs) -> Result<DepositionScenario> {
    let missing = |flag: &str, what: &str| {
        Error::input(
            flag,
            format!("is required without --scenario ({what}); or give --scenario FILE"),
        )
    };
    if let Some(l) = a.length {
        if !(l.is_finite() && l > 0.0) {
            return Err(Error::input(
                "--length",
                format!("must be a finite number > 0 (in d), got {l}"),
            ));
        }
    }
    let mut s = match &a.scenario {
        Some(path) => DepositionScenario::load(path)?,
        None => DepositionScenario::preset(
            a.model
                .ok_or_else(|| missing("--model", "none, fixed or contact-length"))?,
            a.length
                .ok_or_else(|| missing("--length", "the substrate length L in d"))?,
            a.engine.unwrap_or(EngineKind::Native),
            a.seed
                .ok_or_else(|| missing("--seed", "the seed of the rain"))?,
        ),
    };
    if let Some(m) = a.model {
        // A model is a rolling-resistance law: the scenario's normal and tangential laws stay.
        s.laws.rolling = m.laws().rolling;
    }
    if let Some(l) = a.length {
        s.deposition.length = l;
    }
    if let Some(seed) = a.seed {
        s.seed = seed;
    }
    if let Some(e) = a.engine {
        s.engine = e;
    }
    // The flags may have broken what the file had right: check again, naming the flag where it is one.
    s.deposition.validate().map_err(|e| match e {
        Error::Input { field, message } if field == "deposition.length" && a.length.is_some() => {
            Error::Input {
                field: "--length".into(),
                message,
            }
        }
        e => e,
    })?;
    granpile_hooks::ContactLaws::compile(&s.laws)?;
    Ok(s)
}

/// The human summary of a deposition.
fn deposition_summary(s: &DepositionScenario, r: &DepositionReport) -> String {
    let mut out = format!(
        "deposition: L = {}, seed {}, {}, {} engine ({}), dt = {:.4e}\n",
        r.length,
        r.seed,
        rolling_name(&s.laws),
        r.engine,
        match r.precision {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        },
        r.dt
    );
    out += &match r.outcome {
        DepositionEnd::Equilibrium => "outcome: equilibrium\n".to_string(),
        DepositionEnd::TimeLimit => format!(
            "outcome: time_limit in the {} phase (NOT at equilibrium; `discharge` refuses this pile)\n",
            match r.time_limit_phase {
                Some(protocol::deposit::Phase::Rain) => "rain",
                Some(protocol::deposit::Phase::Relax) => "relaxation",
                _ => "last",
            }
        ),
    };
    out += &format!(
        "pile: {} grains in the pile ({} free), h0 = {:.4}, ",
        r.grains_in_pile, r.free_grains, r.h0
    );
    out += &match &r.surface {
        Some(a) => format!(
            "free-surface angle {:.2}° (left {}, right {}; {} columns, rms {:.3})\n",
            a.angle_deg,
            a.left_deg.map_or("-".into(), |v| format!("{v:.2}°")),
            a.right_deg.map_or("-".into(), |v| format!("{v:.2}°")),
            a.columns,
            a.rms
        ),
        None => "free-surface angle: not measurable (too few columns)\n".into(),
    };
    out += &format!(
        "rain: {} rows, {} grains released, {} removed below the substrate\n",
        r.rows, r.released, r.removed
    );
    out += &format!(
        "time: {:.2} simulated (rain {:.2}, relaxation {:.2}), {} steps, {:.2} s wall\n",
        r.simulated_time, r.rain_time, r.relax_time, r.steps, r.wall_time_s
    );
    let e = &r.equilibrium;
    let c = |k: &protocol::equilibrium::Criterion| {
        format!(
            "{:.2e} {} {:.0e}",
            k.value,
            if k.holds { "<" } else { "≥" },
            k.threshold
        )
    };
    out += &format!(
        "equilibrium criteria: KE/grain {}, force {}, torque {}, sliding {}, at rolling cap {}, \
         substrate vertical {}, horizontal {}\n",
        c(&e.kinetic_energy),
        c(&e.force),
        c(&e.torque),
        e.sliding,
        e.rolling_at_cap,
        c(&e.substrate_vertical),
        c(&e.substrate_horizontal)
    );
    out
}

fn deposit_command(a: DepositArgs) -> Result<()> {
    check_out_file("--out", &a.out)?;
    if let Some(p) = &a.picture {
        check_picture("--picture", p)?;
    }
    let scenario = deposition_scenario(&a)?;
    let outcome = protocol::deposit_scenario(
        &scenario,
        &protocol::ProtocolOptions {
            progress: !a.quiet,
            checkpoint: Some(a.out.clone()),
            ..Default::default()
        },
    )?;
    let r = &outcome.report;
    if let Some(p) = &a.picture {
        let opts = RenderOptions {
            k_n: scenario.laws.normal.k_n,
            title: Some(format!(
                "L = {}, seed {}, {}",
                r.length,
                r.seed,
                rolling_name(&scenario.laws)
            )),
            ..RenderOptions::default()
        };
        render::render(&outcome.checkpoint.grains, &opts, p)?;
    }
    if r.outcome == DepositionEnd::TimeLimit {
        eprintln!(
            "warning: the deposition reached its time limit before equilibrium ({}); the checkpoint {} is \
             written but `granpile discharge` refuses it: raise deposition.max_time / relax_max_time",
            r.equilibrium.summary(),
            a.out.display()
        );
    }
    if a.json {
        say_json(r);
    } else {
        let mut text = deposition_summary(&scenario, r);
        text += &format!("wrote {}", a.out.display());
        if let Some(p) = &a.picture {
            text += &format!(" and {}", p.display());
        }
        text.push('\n');
        say(&text);
    }
    Ok(())
}

/// The file name of a kept pile for width `w`: `w<W>.ckpt` with W in Rust's shortest form (`w2.ckpt`,
/// `w1.25.ckpt`).
pub fn kept_name(w: f64) -> String {
    format!("w{w}.ckpt")
}

fn discharge_command(a: DischargeArgs) -> Result<()> {
    if let Some(dir) = &a.keep {
        if dir.is_file() {
            return Err(Error::input(
                "--keep",
                format!("{} is a file; give a folder for the piles", dir.display()),
            ));
        }
    }
    let source = Checkpoint::load(&a.checkpoint)?;
    // Every width is checked before the first discharge runs.
    let mut seen = HashSet::new();
    for &w in &a.widths {
        if !(w.is_finite() && w > 0.0) {
            return Err(Error::input(
                "--width",
                format!("the orifice width must be a finite number > 0 (in d), got {w}"),
            ));
        }
        if !seen.insert(w.to_bits()) {
            return Err(Error::input(
                "--width",
                format!("{w} is given twice; give each width once"),
            ));
        }
        if orifice(&source.grains, w).gap.is_none() {
            return Err(Error::input(
                "--width",
                format!(
                    "{w} removes every substrate disk on a side; the widest orifice this pile's substrate \
                     allows is {}",
                    widest_orifice(&source.grains)
                ),
            ));
        }
    }
    let cfg = DischargeConfig::default();
    let mut results: Vec<DischargeResult> = Vec::with_capacity(a.widths.len());
    for &w in &a.widths {
        let opts = protocol::ProtocolOptions {
            progress: !a.quiet,
            checkpoint: a.keep.as_ref().map(|d| d.join(kept_name(w))),
            ..Default::default()
        };
        results.push(protocol::discharge(&source, w, &cfg, &opts)?.result);
    }
    if a.json {
        say_json(&results);
        return Ok(());
    }
    let first = &results[0];
    let mut text = format!(
        "{}: L = {}, seed {}, h0 = {:.4}, {} free grains, {} engine\n{:>8} {:>8} {:>9} {:>10} {:>10} {:>12} {:>9}\n",
        a.checkpoint.display(),
        first.length,
        first.seed,
        first.h0,
        first.grains_before,
        first.engine,
        "w",
        "gap",
        "h",
        "outcome",
        "discharged",
        "sim. time",
        "wall s"
    );
    for r in &results {
        text += &format!(
            "{:>8} {:>8} {:>9.4} {:>10} {:>10} {:>12.2} {:>9.2}\n",
            r.width,
            r.gap.map_or("-".into(), |g| format!("{g:.4}")),
            r.h,
            match r.outcome {
                protocol::DischargeEnd::Clogged => "clogged",
                protocol::DischargeEnd::Emptied => "emptied",
                protocol::DischargeEnd::TimeLimit => "time_limit",
            },
            r.discharged,
            r.simulated_time,
            r.wall_time_s
        );
    }
    if let Some(dir) = &a.keep {
        text += &format!("kept the remaining piles in {}\n", dir.display());
    }
    say(&text);
    Ok(())
}

/// The default label of a state file: its stem, or its folder's name for a `final_state.json` (the run's
/// output folder is named after its scenario).
fn default_label(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if stem == "final_state" {
        if let Some(dir) = path
            .parent()
            .and_then(|p| p.file_name())
            .map(|d| d.to_string_lossy().into_owned())
        {
            return dir;
        }
    }
    stem
}

fn render_command(a: RenderArgs) -> Result<()> {
    check_picture("--out", &a.out)?;
    if !a.labels.is_empty() && a.labels.len() != a.states.len() {
        return Err(Error::input(
            "--label",
            format!(
                "{} label(s) for {} state(s); give one --label per STATE, in order, or none",
                a.labels.len(),
                a.states.len()
            ),
        ));
    }
    let states = a
        .states
        .iter()
        .map(|p| state_file::load(p))
        .collect::<Result<Vec<_>>>()?;
    let k_n = match a.kn {
        Some(k) => k,
        None => {
            let known: Vec<f64> = states.iter().filter_map(|s| s.k_n).collect();
            match known.first() {
                Some(&k) if known.iter().any(|&o| o != k) && a.by == ColourBy::Force => {
                    return Err(Error::input(
                        "--kn",
                        format!(
                            "the checkpoints were made with different k_n ({}); give the stiffness to colour \
                             by with --kn",
                            known
                                .iter()
                                .map(|k| k.to_string())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
                Some(&k) => k,
                None => RenderOptions::default().k_n,
            }
        }
    };
    let opts = RenderOptions {
        by: a.by,
        k_n,
        ticks: a.ticks,
        width: a.width,
        title: a.title.clone(),
    };
    if states.len() == 1 && a.labels.is_empty() {
        render::render(&states[0].grains, &opts, &a.out)?;
    } else {
        let labels: Vec<String> = if a.labels.is_empty() {
            a.states.iter().map(|p| default_label(p)).collect()
        } else {
            a.labels.clone()
        };
        let piles: Vec<(&str, &crate::state::Grains)> = labels
            .iter()
            .zip(&states)
            .map(|(l, s)| (l.as_str(), &s.grains))
            .collect();
        render::render_many(&piles, &opts, &a.out)?;
    }
    say(&format!(
        "wrote {} ({} pile{})\n",
        a.out.display(),
        states.len(),
        if states.len() == 1 { "" } else { "s" }
    ));
    Ok(())
}

fn export_command(a: ExportArgs) -> Result<()> {
    check_out_file("--out", &a.out)?;
    let state = state_file::load(&a.state)?;
    export::export(&state.grains, a.format, &a.out)?;
    say(&format!(
        "wrote {} ({} grains, {} free)\n",
        a.out.display(),
        state.grains.len(),
        state.grains.n_free
    ));
    Ok(())
}
