//! `granpile sweep`: a sweep file run locally (threads), as one shard of a cluster job, or merged.

use std::path::PathBuf;

use clap::Args;

use super::{cancel_on_signals, check_output, whole, OutputKind, ProgressArgs};
use crate::error::{Error, Result};
use crate::study::sweep::{self, Shard, SweepConfig, SweepOptions};

/// `granpile sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep file (JSON; see scenarios/sweeps/).
    pub sweep: PathBuf,
    /// Output folder (default `out/sweep-<file stem>`); a rerun into the same folder continues the sweep.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Worker threads, ≥ 1 (default: all cores). Results do not depend on it.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole(1, 4096))]
    pub jobs: Option<u64>,
    /// Run only shard K of N (piles whose index mod N is K). Default: from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT inside a Slurm job array, else the whole sweep.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Write a Slurm job-array script for N ≥ 1 tasks (DIR/slurm/sweep.sbatch and submit.sh) instead of
    /// running.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole(1, 1_000_000))]
    pub emit_slurm: Option<u64>,
    /// Cores per Slurm task, ≥ 1, with --emit-slurm.
    #[arg(long, value_name = "C", default_value_t = 1, allow_negative_numbers = true,
          value_parser = whole(1, 4096))]
    pub cpus_per_task: u64,
    /// Merge every shard's results in DIR into DIR/results.jsonl (sorted, duplicates removed) and stop.
    #[arg(long)]
    pub merge: bool,
    /// Print what the sweep (or --shard) would run: piles and discharges, how many the output folder already
    /// holds, and the CPU time of the rest estimated from measured task times; then stop.
    #[arg(long)]
    pub dry_run: bool,
    /// With --dry-run: a results file (of an earlier sweep, e.g. docs/study/medium/short-results.jsonl) whose
    /// task times give the costs; repeatable. Default: the results already in the output folder.
    #[arg(long, value_name = "RESULTS", requires = "dry_run")]
    pub costs: Vec<PathBuf>,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
}

/// Runs `granpile sweep`.
pub fn execute(a: SweepArgs) -> Result<()> {
    // Command-line values and the output folder first: refused before any file is read.
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_slurm_env().unwrap_or(Shard::ALL),
    };
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .sweep
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned());
        PathBuf::from("out").join(format!("sweep-{}", stem.unwrap_or_else(|| "sweep".into())))
    });
    check_output(
        "--out",
        &out,
        OutputKind::Folder {
            what: "sweep's files",
        },
    )?;
    let cfg = SweepConfig::load(&a.sweep)?;
    if a.merge {
        let n = sweep::merge(&out)?;
        println!(
            "merged {n} results into {}",
            out.join(sweep::RESULTS_FILE).display()
        );
        return Ok(());
    }
    if let Some(tasks) = a.emit_slurm {
        let submit = sweep::emit_slurm(
            &a.sweep,
            &cfg,
            &out,
            tasks as usize,
            a.cpus_per_task as usize,
        )?;
        println!(
            "wrote {}; submit with: bash {}",
            submit.display(),
            submit.display()
        );
        return Ok(());
    }
    let jobs = match a.jobs {
        Some(n) => n as usize,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if a.dry_run {
        let plan = sweep::dry_run(
            &cfg,
            &SweepOptions {
                out,
                jobs,
                shard,
                progress: a.progress.mode(),
                cancel: Default::default(),
            },
            &a.costs,
        )?;
        println!("{plan}");
        return Ok(());
    }
    let cancel = cancel_on_signals()?;
    let summary = sweep::run(
        &cfg,
        &SweepOptions {
            out: out.clone(),
            jobs,
            shard,
            progress: a.progress.mode(),
            cancel: cancel.flag(),
        },
    )?;
    println!("{summary}");
    if summary.interrupted {
        let mut again = format!(
            "granpile sweep {} --out {}",
            a.sweep.display(),
            out.display()
        );
        if let Some(s) = &a.shard {
            again += &format!(" --shard {s}");
        }
        return Err(Error::interrupted(
            format!(
                "the sweep stopped: {} discharges written to {} (each line whole), unfinished piles \
                 checkpointed in {}; continue with `{again}`",
                summary.discharged,
                summary.results.display(),
                out.join("piles").join("*.partial.ckpt").display()
            ),
            None,
        ));
    }
    Ok(())
}
