//! `granpile tradeoff`: the cost and the error of each speed knob ([`crate::app::tradeoff`]), written as
//! `DIR/TRADEOFF.md` (the source of docs/TRADEOFF.md), `DIR/tradeoff.json` and a cost-against-error plot.

use std::path::PathBuf;

use clap::Args;

use super::{cancel_on_signals, check_output, OutputKind, ProgressArgs};
use crate::app::tradeoff::{tradeoff, TradeoffOptions};
use crate::error::{Error, Result};

/// `granpile tradeoff`.
#[derive(Debug, Args)]
pub struct TradeoffArgs {
    /// Output folder; a rerun into the same folder continues the measurement's sweep.
    #[arg(long, value_name = "DIR", default_value = "out/tradeoff")]
    pub out: PathBuf,
    /// The small version (L = 25, 6 seeds, widths 1–6: minutes on 2 cores) instead of L = 50, 16 seeds.
    #[arg(long)]
    pub quick: bool,
    /// Worker threads (default: all cores). Results do not depend on it; wall times do.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// Runs `granpile tradeoff`.
pub fn execute(a: TradeoffArgs) -> Result<()> {
    check_output(
        "--out",
        &a.out,
        OutputKind::Folder {
            what: "the trade-off's outputs",
        },
    )?;
    let jobs = match a.jobs {
        Some(0) => return Err(Error::input("--jobs", "give at least 1 thread")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let report = tradeoff(&TradeoffOptions {
        out: a.out.clone(),
        quick: a.quick,
        jobs,
        progress: a.progress.mode(),
        cancel: cancel_on_signals()?.flag(),
    })?;
    print!("{report}");
    println!(
        "\nwrote {}, {} and the plot tradeoff_cost_vs_error.png/.svg in {}",
        a.out.join("TRADEOFF.md").display(),
        a.out.join("tradeoff.json").display(),
        a.out.display()
    );
    Ok(())
}
