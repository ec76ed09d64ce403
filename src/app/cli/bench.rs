//! `granpile bench`: particle-steps per second of the engines on the benchmark heap.

use clap::Args;

use super::{precision, say, say_json, whole};
use crate::app::bench::{self, BenchOptions};
use crate::app::side_by_side::{side_by_side, SideBySideOptions};
use crate::engine::{EngineKind, Precision};
use crate::error::{Error, Result};
use crate::scenario::MAX_GRAINS;

/// `granpile bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Engine to measure (default: both, native first).
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Approximate number of free grains of the heap (rounded up to whole lattice rows). Several, separated
    /// by commas (`1000,10000,100000`): the heaps are timed side by side in one run, round by round, for a
    /// scaling table whose ratios the machine's load does not move (blocks of about the same
    /// particle-steps, `--steps` steps of the largest).
    #[arg(long, default_value = "2000", value_delimiter = ',', allow_negative_numbers = true, value_parser = whole(1, MAX_GRAINS as u64))]
    pub grains: Vec<u64>,
    /// Timed steps per repeat (side by side: per block of the largest heap).
    #[arg(long, default_value_t = 1000, allow_negative_numbers = true, value_parser = whole(1, u64::MAX))]
    pub steps: u64,
    /// Timed repeats; the median is reported (side by side: rounds).
    #[arg(long, default_value_t = 3, allow_negative_numbers = true, value_parser = whole(1, 1000))]
    pub repeats: u64,
    /// Untimed warm-up steps: the lattice falls and settles into a dense pile (10 000 steps of dt = 2e-3 = 20 time units,
    /// as the LAMMPS reference deposition); grains spilling past the substrate are removed meanwhile.
    #[arg(long, default_value_t = 10_000, allow_negative_numbers = true, value_parser = whole(0, u64::MAX))]
    pub warmup: u64,
    /// Kernel precision: f64, the only one (f32 was removed, docs/SPEED.md "f32: removed").
    #[arg(long, default_value_t = Precision::F64, value_parser = precision)]
    pub precision: Precision,
    /// Compare with LAMMPS: the settled heap as a LAMMPS data file with bench/lammps/in.bench (laws matched),
    /// LAMMPS and the native and rapier engines (f64) timed in alternating rounds (`--repeats`
    /// rounds of `--steps` steps). Run it pinned to one core: `taskset -c 0 granpile bench --vs-lammps`.
    #[arg(long)]
    pub vs_lammps: bool,
    /// The LAMMPS executable for --vs-lammps (default: $LAMMPS, else lmp on PATH).
    #[arg(long, requires = "vs_lammps")]
    pub lammps: Option<std::path::PathBuf>,
    /// Threads of the force loop (0: all cores). Results are bit-identical whatever the count. Several,
    /// separated by commas (`1,2`): one engine per count, timed side by side in one run, round by round (the
    /// speed-up), and their states compared at the end (the determinism check).
    #[arg(long, default_value = "0", value_delimiter = ',', allow_negative_numbers = true, value_parser = whole(0, 1024))]
    pub threads: Vec<u64>,
    /// Print exactly one JSON object on stdout instead of a table (side by side: one array, an object per
    /// engine).
    #[arg(long)]
    pub json: bool,
}

/// Runs `granpile bench`.
pub fn execute(a: BenchArgs) -> Result<()> {
    let Precision::F64 = a.precision;
    let engines = match a.engine {
        Some(e) => vec![e],
        None => vec![EngineKind::Native, EngineKind::Rapier],
    };
    if let ([grains], [threads]) = (&a.grains[..], &a.threads[..]) {
        crate::engine::set_default_threads(*threads as usize);
        let opts = BenchOptions {
            engines,
            grains: *grains as usize,
            steps: a.steps,
            repeats: a.repeats as usize,
            warmup: a.warmup,
        };
        return single(&a, &opts);
    }
    if a.vs_lammps {
        let field = if a.grains.len() > 1 {
            "--grains"
        } else {
            "--threads"
        };
        return Err(Error::input(
            field,
            "--vs-lammps times one heap on one thread count; give one value",
        ));
    }
    let mut reports = Vec::new();
    for engine in engines {
        let opts = SideBySideOptions {
            engine,
            sizes: a.grains.iter().map(|&n| n as usize).collect(),
            threads: a.threads.iter().map(|&n| n as usize).collect(),
            steps: a.steps,
            rounds: a.repeats as usize,
            warmup: a.warmup,
        };
        let report = side_by_side(&opts)?;
        if !a.json {
            say(&format!("{report}\n"));
        }
        reports.push(report);
    }
    if a.json {
        say_json(&reports);
    }
    // The report is out first, so that the rates and the differing hashes are kept.
    match reports.iter().find(|r| !r.deterministic) {
        Some(r) => Err(Error::SelfCheck {
            message: format!(
                "{} engine: the thread counts of one heap size ended in different states ({}): the parallel \
                 force loop is not deterministic; please report it",
                r.engine,
                r.differing_hashes()
            ),
        }),
        None => Ok(()),
    }
}

/// One heap at one thread count: the plain benchmark, or `--vs-lammps`.
fn single(a: &BenchArgs, opts: &BenchOptions) -> Result<()> {
    if a.vs_lammps {
        let report = crate::app::vs_lammps::vs_lammps(opts, a.lammps.as_deref())?;
        if a.json {
            say_json(&report);
        } else {
            say(&report.to_string());
        }
        return Ok(());
    }
    let report = bench::bench(opts)?;
    if a.json {
        say_json(&report);
    } else {
        say(&format!(
            "benchmark heap: {} warm-up steps, then {} × {} timed steps (median reported)\n{}",
            opts.warmup, opts.repeats, opts.steps, report
        ));
    }
    Ok(())
}
