//! `granpile sweep`: a sweep file run locally (threads), as one shard of a cluster job, or merged.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use clap::Args;

use crate::error::{Error, Result};
use crate::progress::ProgressMode;
use crate::study::sweep::{self, Shard, SweepConfig, SweepOptions};

/// `granpile sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep file (JSON; see scenarios/sweeps/).
    pub sweep: PathBuf,
    /// Output folder (default `out/sweep-<file stem>`); a rerun into the same folder continues the sweep.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Run only shard K of N (piles whose index mod N is K). Default: from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT inside a Slurm job array, else the whole sweep.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Write a Slurm job-array script for N tasks (DIR/slurm/sweep.sbatch and submit.sh) instead of running.
    #[arg(long, value_name = "N")]
    pub emit_slurm: Option<usize>,
    /// Cores per Slurm task, with --emit-slurm.
    #[arg(long, value_name = "C", default_value_t = 1)]
    pub cpus_per_task: usize,
    /// Merge every shard's results in DIR into DIR/results.jsonl (sorted, duplicates removed) and stop.
    #[arg(long)]
    pub merge: bool,
    /// Progress display: a bar on a terminal, log lines elsewhere, or none.
    #[arg(long, value_enum, default_value_t = ProgressMode::Auto)]
    pub progress: ProgressMode,
}

/// Runs `granpile sweep`.
pub fn execute(a: SweepArgs) -> Result<()> {
    // Command-line values first: a bad flag is refused before any file is read.
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_slurm_env().unwrap_or(Shard::ALL),
    };
    let cfg = SweepConfig::load(&a.sweep)?;
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .sweep
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned());
        PathBuf::from("out").join(format!("sweep-{}", stem.unwrap_or_else(|| "sweep".into())))
    });
    if a.merge {
        let n = sweep::merge(&out)?;
        println!(
            "merged {n} results into {}",
            out.join(sweep::RESULTS_FILE).display()
        );
        return Ok(());
    }
    if let Some(tasks) = a.emit_slurm {
        if tasks == 0 {
            return Err(Error::input(
                "--emit-slurm",
                "give the number of array tasks, ≥ 1",
            ));
        }
        let submit = sweep::emit_slurm(&a.sweep, &cfg, &out, tasks, a.cpus_per_task.max(1))?;
        println!(
            "wrote {}; submit with: bash {}",
            submit.display(),
            submit.display()
        );
        return Ok(());
    }
    let jobs = match a.jobs {
        Some(0) => return Err(Error::input("--jobs", "give at least 1 thread")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let cancel = Arc::new(AtomicBool::new(false));
    let summary = sweep::run(
        &cfg,
        &SweepOptions {
            out,
            jobs,
            shard,
            progress: a.progress,
            cancel,
        },
    )?;
    println!("{summary}");
    Ok(())
}
