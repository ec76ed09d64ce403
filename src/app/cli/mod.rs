//! The command line (clap derive): one file per command, each an `Args` struct and an `execute` that returns
//! [`Result`]; `main` prints an error as `error: <field>: <message>` on stderr (a bad flag value too, see
//! [`value_error`]) and exits with [`crate::error::Error::exit_code`]: 2 for bad input (clap's own usage
//! errors exit 2 as well), 1 for I/O failures, 130 for a run interrupted by SIGINT or SIGTERM, which prints
//! `interrupted: …` with what it kept and how to continue.
//!
//! Every command checks every output path before any work ([`check_output`]), and the long ones (`run`,
//! `deposit`, `discharge`, `sweep`) stop at the next step on SIGINT or SIGTERM ([`cancel_on_signals`]).
//!
//! - [`run`](mod@run), [`bench`](mod@bench): a scenario for its duration; the engine benchmark;
//! - [`deposit`](mod@deposit), [`discharge`](mod@discharge): the study's protocol ([`crate::protocol`]);
//! - [`render`](mod@render), [`export`](mod@export): pictures and files for other tools from a checkpoint or a
//!   `final_state.json` ([`crate::io::state_file`]).
//!
//! Every command that builds a scene defaults to the native engine ([`crate::scenario::DEFAULT_ENGINE`]).

pub mod analyze;
pub mod bench;
pub mod deposit;
pub mod discharge;
pub mod export;
pub mod frames;
pub mod render;
pub mod run;
pub mod schema;
pub mod study;
pub mod sweep;
pub mod tradeoff;

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};

pub use bench::BenchArgs;
pub use deposit::DepositArgs;
pub use discharge::DischargeArgs;
pub use export::ExportArgs;
pub use render::RenderArgs;
pub use run::RunArgs;

use crate::engine::Precision;
use crate::error::{Error, Result, INTERRUPTED_EXIT};
use crate::progress::ProgressMode;
use crate::protocol::Cancel;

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
    /// Run a sweep: models × lengths × seeds × widths, each pile deposited once; results as JSON lines.
    Sweep(sweep::SweepArgs),
    /// Analyse results files of a sweep: <h>, σ_h, P_clog per width; w_t(L) and the critical width w_c.
    Analyze(analyze::AnalyzeArgs),
    /// Print (or write) the JSON Schema of a scenario kind: run scenario, deposition scenario, sweep.
    Schema(schema::SchemaArgs),
    /// The embedded quick study: a few piles of each model, discharged over a range of widths, analysed and
    /// drawn (a few minutes on 2 cores).
    Study(study::StudyArgs),
    /// Measure what each speed knob (dt, precision, engine, skin, thresholds, k_n, the fidelity presets)
    /// costs in accuracy, from two grains to w_t; write TRADEOFF.md and a plot.
    Tradeoff(tradeoff::TradeoffArgs),
}

/// Runs a parsed command line.
pub fn execute(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run::execute(a),
        Command::Bench(a) => bench::execute(a),
        Command::Deposit(a) => deposit::execute(a),
        Command::Discharge(a) => discharge::execute(a),
        Command::Render(a) => render::execute(a),
        Command::Export(a) => export::execute(a),
        Command::Sweep(a) => sweep::execute(a),
        Command::Analyze(a) => analyze::execute(a),
        Command::Study(a) => study::execute(a),
        Command::Schema(a) => schema::execute(a),
        Command::Tradeoff(a) => tradeoff::execute(a),
    }
}

/// `--threads` of the commands that step one pile (`deposit`, `discharge`).
#[derive(Clone, Copy, Debug, Args)]
pub struct ThreadsArgs {
    /// Threads of the force loop (0: all cores). Results are bit-identical whatever the count; scenes of
    /// fewer than 32 768 listed pairs (about 10⁴ grains) run serially, where two threads measured slower.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = whole(0, 1024))]
    pub threads: u64,
}

impl ThreadsArgs {
    /// Makes the engines built from now on use these threads.
    pub fn apply(self) {
        crate::engine::set_default_threads(self.threads as usize);
    }
}

/// `--progress` and its alias `--quiet`, shared by the long commands.
#[derive(Clone, Copy, Debug, Args)]
pub struct ProgressArgs {
    /// Progress on stderr: auto = a bar on a terminal, else a log line every 10 s (phase, rows, grains,
    /// simulated time, ETA where bounded); always = as auto, plus a first and a last line however short the
    /// work; never = none.
    #[arg(long, value_enum, value_name = "WHEN", default_value_t = ProgressMode::Auto)]
    pub progress: ProgressMode,
    /// Same as --progress never.
    #[arg(long, conflicts_with = "progress")]
    pub quiet: bool,
}

impl ProgressArgs {
    /// The mode asked for (`--quiet` is `never`).
    pub fn mode(&self) -> ProgressMode {
        if self.quiet {
            ProgressMode::Never
        } else {
            self.progress
        }
    }
}

/// A cancel request that SIGINT (Ctrl-C) and SIGTERM (`kill`, Slurm's time limit) set: the run stops before
/// its next step and says what it kept. A second signal ends the process at once with exit code 130.
pub fn cancel_on_signals() -> Result<Cancel> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let cancel = Cancel::new();
    for signal in [SIGINT, SIGTERM] {
        // The shutdown hook is registered first: it sees the flag as it was before this signal set it.
        signal_hook::flag::register_conditional_shutdown(signal, INTERRUPTED_EXIT, cancel.flag())
            .and_then(|_| signal_hook::flag::register(signal, cancel.flag()))
            .map_err(|e| Error::io("<signal handlers>", e))?;
    }
    Ok(cancel)
}

/// The one-line form of clap's refusal of a flag's value, `--seed: must be a whole number ≥ 0, got -1` or
/// `--model: "bogus" is not one of none, fixed, contact_length`, for `main` to print after `error: ` (exit
/// code 2). `None` for what clap reports best itself: usage errors, unknown flags, help and version.
pub fn value_error(e: &clap::Error) -> Option<String> {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    let arg = match e.get(ContextKind::InvalidArg) {
        Some(ContextValue::String(s)) => s.clone(),
        _ => return None,
    };
    // `--seed <S>` → `--seed`; a positional `<STATE>...` → `STATE`.
    let flag = match arg.split_whitespace().next() {
        Some(f) if f.starts_with('-') => f.to_string(),
        _ => arg
            .trim_matches(|c| matches!(c, '<' | '>' | '.'))
            .to_string(),
    };
    match e.kind() {
        ErrorKind::ValueValidation => {
            let why = std::error::Error::source(e).map(|s| s.to_string())?;
            Some(format!("{flag}: {why}"))
        }
        ErrorKind::InvalidValue => {
            let value = match e.get(ContextKind::InvalidValue) {
                Some(ContextValue::String(v)) => v.clone(),
                _ => String::new(),
            };
            let valid = match e.get(ContextKind::ValidValue) {
                Some(ContextValue::Strings(v)) => v.join(", "),
                _ => String::new(),
            };
            Some(match (value.is_empty(), valid.is_empty()) {
                (true, true) => format!("{flag}: needs a value"),
                (true, false) => format!("{flag}: needs a value: one of {valid}"),
                (false, true) => format!("{flag}: {value:?} is not allowed"),
                (false, false) => format!("{flag}: {value:?} is not one of {valid}"),
            })
        }
        _ => None,
    }
}

/// Prints to stdout; a closed pipe (`| head`) is not an error worth a panic.
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

/// Prints one JSON value and a newline on stdout.
fn say_json<T: serde::Serialize>(value: &T) {
    let mut text = serde_json::to_string(value).expect("granpile reports serialise to JSON");
    text.push('\n');
    say(&text);
}

/// A clap value parser for a whole number in `min..=max`. With `allow_negative_numbers` on the flag, `-1`
/// reaches it (instead of clap's "unexpected argument '-1'") and is refused by what is allowed; clap prefixes
/// the flag: `invalid value '-1' for '--seed <S>': must be a whole number ≥ 0, got -1`.
fn whole(
    min: u64,
    max: u64,
) -> impl Fn(&str) -> std::result::Result<u64, String> + Clone + Send + Sync + 'static {
    move |text| match text.parse::<u64>() {
        Ok(n) if (min..=max).contains(&n) => Ok(n),
        _ if max == u64::MAX => Err(format!("must be a whole number ≥ {min}, got {text}")),
        _ => Err(format!(
            "must be a whole number from {min} to {max}, got {text}"
        )),
    }
}

/// The clap value parser of `--precision`: `f64`; `f32` is refused with why it was removed
/// ([`crate::engine::PRECISION_F32_REMOVED`]). clap prefixes the flag and exits with code 2.
fn precision(text: &str) -> std::result::Result<Precision, String> {
    text.parse()
}

/// What an output path must be ([`check_output`]).
#[derive(Clone, Copy, Debug)]
pub enum OutputKind<'a> {
    /// A folder, created if missing; `what` goes in it (for messages: "outputs", "kept piles").
    Folder {
        /// What the folder is for.
        what: &'a str,
    },
    /// A file whose name ends in one of `extensions` (lower case, no dot; matched in any case).
    File {
        /// What the file is, for messages ("checkpoint", "picture").
        what: &'a str,
        /// The allowed extensions.
        extensions: &'a [&'a str],
    },
}

/// The extension of a checkpoint: `deposit --out` and `discharge --keep DIR/w<W>.ckpt` write `.ckpt` files,
/// and every command reads any `*.ckpt` as a checkpoint.
pub const CHECKPOINT_EXTENSION: &str = "ckpt";

/// A checkpoint file ([`CHECKPOINT_EXTENSION`]).
pub const CHECKPOINT: OutputKind<'static> = OutputKind::File {
    what: "checkpoint",
    extensions: &[CHECKPOINT_EXTENSION],
};

/// A picture: PNG or SVG.
pub const PICTURE: OutputKind<'static> = OutputKind::File {
    what: "picture",
    extensions: &["png", "svg"],
};

/// Refuses, before any work, an output path that could not be written at the end: a file of the wrong
/// kind or extension, an existing folder where a file goes (or the reverse), a path under a regular file, a
/// place this process cannot write. Creates nothing (a probe file is made and removed in the nearest
/// existing folder).
pub fn check_output(field: &str, path: &Path, kind: OutputKind) -> Result<()> {
    let shown = path.display();
    let folder = match kind {
        OutputKind::Folder { what } => {
            if path.exists() && !path.is_dir() {
                return Err(Error::input(
                    field,
                    format!("{shown} is a file; give a folder for the {what}"),
                ));
            }
            path.to_path_buf()
        }
        OutputKind::File { what, extensions } => {
            if path.is_dir() {
                return Err(Error::input(
                    field,
                    format!(
                        "{shown} is a folder; give a file name ending in {}",
                        dotted(extensions)
                    ),
                ));
            }
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase());
            if !ext.as_deref().is_some_and(|e| extensions.contains(&e)) {
                let got = ext.map_or("a file without extension".to_string(), |e| format!(".{e}"));
                return Err(Error::input(
                    field,
                    if what == "picture" {
                        format!(
                            "cannot draw a picture as {got}: use a file name ending in {}",
                            dotted(extensions)
                        )
                    } else {
                        format!(
                            "a {what} is written as {}, got {got} ({shown}): use a file name ending in {}",
                            dotted(extensions),
                            dotted(extensions)
                        )
                    },
                ));
            }
            match path.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                _ => PathBuf::from("."),
            }
        }
    };
    writable(field, &folder, path)
}

/// `.a or .b` / `.a, .b or .c`.
fn dotted(extensions: &[&str]) -> String {
    let d: Vec<String> = extensions.iter().map(|e| format!(".{e}")).collect();
    match d.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
        Some((last, _)) => last.clone(),
        None => String::new(),
    }
}

/// Whether `folder` (the one `target` goes in) exists as a writable folder or can be made in one: the
/// nearest existing ancestor must be a folder this process can create a file in.
fn writable(field: &str, folder: &Path, target: &Path) -> Result<()> {
    let mut existing = folder;
    while !existing.exists() {
        match existing.parent() {
            Some(p) if !p.as_os_str().is_empty() => existing = p,
            _ => {
                existing = Path::new(".");
                break;
            }
        }
    }
    if !existing.is_dir() {
        return Err(Error::input(
            field,
            format!(
                "{} is a file, not a folder, so {} cannot be written under it",
                existing.display(),
                target.display()
            ),
        ));
    }
    // The one reliable test (permissions, read-only mounts, root, ACLs): make a file and remove it.
    let probe = existing.join(format!(".granpile-write-probe.{}", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        // A probe left by an earlier process of the same id: the folder took a file once.
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(Error::input(
            field,
            format!(
                "cannot write {}: {} is not writable ({e})",
                target.display(),
                existing.display()
            ),
        )),
    }
}

/// Refuses a picture path whose extension is neither .png nor .svg, or that could not be written, before any
/// work is done.
fn check_picture(field: &str, path: &Path) -> Result<()> {
    check_output(field, path, PICTURE)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn whole_numbers_name_what_is_allowed() {
        let seed = whole(0, u64::MAX);
        assert_eq!(seed("7"), Ok(7));
        assert_eq!(
            seed("-1").unwrap_err(),
            "must be a whole number ≥ 0, got -1"
        );
        assert!(seed("1.5").is_err());
        let repeats = whole(1, 1000);
        assert_eq!(
            repeats("0").unwrap_err(),
            "must be a whole number from 1 to 1000, got 0"
        );
        assert_eq!(precision("f64"), Ok(Precision::F64));
        assert!(precision("f32").unwrap_err().contains("docs/SPEED.md"));
    }

    #[test]
    fn both_spellings_of_a_rolling_model_are_accepted() {
        for spelling in ["contact-length", "contact_length"] {
            let cli = Cli::try_parse_from([
                "granpile", "deposit", "--model", spelling, "--length", "12", "--seed", "1",
                "--out", "x.ckpt",
            ])
            .unwrap();
            let Command::Deposit(a) = cli.command else {
                panic!("not deposit");
            };
            assert_eq!(a.model, Some(crate::protocol::Model::ContactLength));
        }
    }

    #[test]
    fn render_takes_its_picture_width_as_px() {
        let cli = Cli::try_parse_from([
            "granpile", "render", "s.ckpt", "--out", "x.png", "--px", "800",
        ])
        .unwrap();
        let Command::Render(a) = cli.command else {
            panic!("not render");
        };
        assert_eq!((a.px, a.width), (800, None));
    }
}
