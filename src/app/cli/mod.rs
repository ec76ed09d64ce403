//! The command line (clap derive): one file per command, each an `Args` struct and an `execute` that returns
//! [`Result`]; `main` prints an error as `error: <field>: <message>` on stderr and exits with
//! [`crate::error::Error::exit_code`] (2 for bad input; clap's own usage errors exit 2 as well).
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
pub mod sweep;

use std::io::Write;
use std::path::Path;

use clap::{Parser, Subcommand, ValueEnum};

pub use bench::BenchArgs;
pub use deposit::DepositArgs;
pub use discharge::DischargeArgs;
pub use export::ExportArgs;
pub use render::RenderArgs;
pub use run::RunArgs;

use crate::engine::Precision;
use crate::error::{Error, Result};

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

/// The command-line spelling of a precision (`f64`, `f32`).
// Belongs as `impl Display for Precision` in src/engine/mod.rs, as `EngineKind` has.
fn precision_name(p: Precision) -> String {
    p.to_possible_value()
        .map_or_else(|| format!("{p:?}"), |v| v.get_name().to_string())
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

/// Refuses an output folder that is an existing file.
fn check_out_dir(field: &str, path: &Path, what: &str) -> Result<()> {
    if path.is_file() {
        return Err(Error::input(
            field,
            format!("{} is a file; give a folder for the {what}", path.display()),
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
        assert_eq!(precision_name(Precision::F32), "f32");
    }

    #[test]
    fn the_json_spelling_of_a_rolling_model_is_accepted() {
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
