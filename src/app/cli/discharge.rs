//! `granpile discharge`: one deposited pile, an orifice of each width given, h for each.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

use clap::Args;

use super::{
    cancel_on_signals, check_output, frames, say, say_json, whole, OutputKind, ProgressArgs,
    ThreadsArgs,
};
use crate::check;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::frames::check_dir as check_frames_dir;
use crate::io::{fsio, plot};
use crate::progress::Board;
use crate::protocol::discharge::pile_at_equilibrium;
use crate::protocol::discharge::CheckRecord;
use crate::protocol::equilibrium::{Criterion, EquilibriumReport};
use crate::protocol::orifice::{orifice, widest_orifice};
use crate::protocol::{self, DischargeConfig, DischargeEnd, DischargeResult, Fidelity};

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
    /// Fidelity preset of the equilibrium thresholds (MODEL §4.8); default: the pile's own (its scenario's
    /// `fidelity`), else `balanced`. The time step is always the pile's.
    #[arg(long, value_enum)]
    pub fidelity: Option<Fidelity>,
    /// Print exactly one JSON array, one object per width in the order given, instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Widths run at once, ≥ 1 (default: all cores, at most one a width). Each runs on its own copy of the
    /// pile, so every result is that of the widths run one after another, bit for bit. With `--threads 0`
    /// (the default) the cores are shared out: each width's force loop gets cores / N threads.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = whole(1, 4096))]
    pub jobs: Option<u64>,
    /// Force-loop threads.
    #[command(flatten)]
    pub threads: ThreadsArgs,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
    /// Write each remaining pile as `DIR/w<W>.ckpt`.
    #[arg(long, value_name = "DIR")]
    pub keep: Option<PathBuf>,
    /// Write every equilibrium check of each width into DIR: `w<W>.jsonl` (one line a check: `t` since the
    /// opening, grains out, every criterion with its value and threshold) and `w<W>.png` (each criterion over
    /// its threshold against t, on a log scale: the run clogs once all are below 1 and no contact is at a cap).
    #[arg(long, value_name = "DIR")]
    pub checks: Option<PathBuf>,
    /// Write a frame series of the discharge into DIR (`DIR/w<W>/` for each of several widths): PNG frames,
    /// an animated GIF and a VTK series (frames.pvd + .vtu) that ParaView plays as a movie.
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Simulated time between frames, with --frames (default 0.5; at most 400 frames, see the docs).
    #[arg(
        long,
        value_name = "T",
        requires = "frames",
        allow_negative_numbers = true
    )]
    pub every: Option<f64>,
}

/// Runs `granpile discharge`. Interrupted (SIGINT, SIGTERM), it stops the running widths before their next
/// step and writes nothing for them; the table shows the widths finished (`--json` prints nothing: a partial
/// array would read as the whole answer).
pub fn execute(a: DischargeArgs) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = a
        .jobs
        .map_or(cores, |n| n as usize)
        .min(a.widths.len())
        .max(1);
    if a.threads.threads == 0 {
        crate::engine::set_default_threads((cores / jobs).max(1));
    } else {
        a.threads.apply();
    }
    if let Some(dir) = &a.keep {
        check_output("--keep", dir, OutputKind::Folder { what: "kept piles" })?;
    }
    if let Some(dir) = &a.checks {
        check_output(
            "--checks",
            dir,
            OutputKind::Folder {
                what: "check records",
            },
        )?;
    }
    let source = Checkpoint::load(&a.checkpoint)?;
    let shown = a.checkpoint.display().to_string();
    pile_at_equilibrium(&protocol::deposit::progress_of(&source)?, &shown).map_err(
        |e| match e {
            Error::Input { field, message } if field == "checkpoint" => {
                Error::input(format!("checkpoint {shown}"), message)
            }
            e => e,
        },
    )?;
    // Every width is checked before the first discharge runs.
    let mut seen = HashSet::new();
    for &w in &a.widths {
        check::positive("--width", w)?;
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
    frames::check_every(a.every)?;
    let several = a.widths.len() > 1;
    if let Some(dir) = &a.frames {
        for &w in &a.widths {
            check_frames_dir("--frames", &frames::discharge_dir(dir, w, several))?;
        }
    }
    let fidelity = match a.fidelity {
        Some(f) => f,
        None => pile_fidelity(&source),
    };
    let cfg = DischargeConfig {
        equilibrium: fidelity.equilibrium(),
        ..DischargeConfig::default()
    };
    let cancel = cancel_on_signals()?;
    let board = (jobs > 1).then(Board::new);
    let run_width = |w: f64| -> Result<Finished> {
        let dir = a
            .frames
            .as_ref()
            .map(|d| frames::discharge_dir(d, w, several));
        let recorder = frames::discharge(dir.as_deref(), a.every, &source, w)?;
        let opts = protocol::ProtocolOptions {
            progress: a.progress.mode(),
            board: board.clone(),
            checkpoint: a.keep.as_ref().map(|d| d.join(kept_name(w))),
            cancel: cancel.clone(),
            frames: recorder.clone(),
        };
        let outcome = protocol::discharge(&source, w, &cfg, &opts);
        let finished = frames::finish_discharge(recorder, outcome.as_ref().ok(), &source);
        let o = outcome?;
        if let Some(dir) = &a.checks {
            write_checks(dir, w, &o.checks)?;
        }
        Ok((o.result, finished?))
    };
    let ends = run_widths(&a.widths, jobs, run_width);

    let mut results: Vec<DischargeResult> = Vec::with_capacity(a.widths.len());
    let mut series = Vec::new();
    let mut cut = Vec::new();
    for (&w, end) in a.widths.iter().zip(ends) {
        match end {
            Some(Ok((result, frames))) => {
                results.push(result);
                series.extend(frames);
            }
            Some(Err(Error::Interrupted { message, .. })) => cut.push((w, message)),
            Some(Err(e)) => return Err(e),
            None => {}
        }
    }
    if !cut.is_empty() {
        if !a.json {
            say(&Table(&a.checkpoint, &results).to_string());
        }
        return Err(interrupted(&cut, &results, a.json));
    }
    if a.json {
        say_json(&results);
        for f in &series {
            eprintln!("{f}");
        }
        return Ok(());
    }
    let mut text = Table(&a.checkpoint, &results).to_string();
    if let Some(dir) = &a.keep {
        text += &format!("kept the remaining piles in {}\n", dir.display());
    }
    if let Some(dir) = &a.checks {
        text += &format!("wrote the equilibrium checks to {}\n", dir.display());
    }
    for f in &series {
        text += &format!("{f}\n");
    }
    say(&text);
    Ok(())
}

/// What a finished width gives: its result and, with `--frames`, the summary of its frame series.
type Finished = (DischargeResult, Option<crate::io::frames::FrameSummary>);

/// Runs `run` for each of `widths` on `jobs` threads, each taking the next width not yet started, and returns
/// each width's end in the order given: `None` for a width not started because another had failed or been
/// interrupted (a width already running then runs to its own end). Each run is independent (its own copy of
/// the pile), so the order in which they run changes no result.
fn run_widths<T: Send>(
    widths: &[f64],
    jobs: usize,
    run: impl Fn(f64) -> Result<T> + Sync,
) -> Vec<Option<Result<T>>> {
    let ends: Vec<Mutex<Option<Result<T>>>> = widths.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let worker = || {
        while !stop.load(Ordering::Relaxed) {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(&w) = widths.get(k) else { break };
            let end = run(w);
            if end.is_err() {
                stop.store(true, Ordering::Relaxed);
            }
            *ends[k].lock().unwrap_or_else(|e| e.into_inner()) = Some(end);
        }
    };
    std::thread::scope(|s| {
        for _ in 1..jobs {
            s.spawn(worker);
        }
        worker();
    });
    ends.into_iter()
        .map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()))
        .collect()
}

/// The error of an interrupted `discharge`: the widths `cut` short (with what each one's run said), those
/// finished, and what to do.
fn interrupted(cut: &[(f64, String)], finished: &[DischargeResult], json: bool) -> Error {
    let at = match cut {
        [(w, message)] => format!("{message} at w = {w}; nothing written for it"),
        _ => {
            let each: Vec<String> = cut.iter().map(|(w, m)| format!("w = {w}: {m}")).collect();
            format!(
                "the discharges stopped ({}); nothing written for them",
                each.join("; ")
            )
        }
    };
    let done = if finished.is_empty() {
        "none".to_string()
    } else {
        let widths: Vec<String> = finished.iter().map(|r| r.width.to_string()).collect();
        format!(
            "w = {}{}",
            widths.join(", "),
            if json { "" } else { " (table above)" }
        )
    };
    Error::interrupted(
        format!("{at}; finished: {done}; run the remaining widths again"),
        None,
    )
}

/// Writes a discharge's checks as `dir/w<W>.jsonl` and `dir/w<W>.png` (`--checks`), each atomically.
fn write_checks(dir: &Path, w: f64, checks: &[CheckRecord]) -> Result<()> {
    let mut lines = Vec::new();
    for c in checks {
        serde_json::to_writer(&mut lines, c).expect("check records serialise to JSON");
        lines.push(b'\n');
    }
    fsio::atomic_write(&dir.join(format!("w{w}.jsonl")), &lines)?;
    let over = |f: fn(&EquilibriumReport) -> Criterion| -> Vec<(f64, f64)> {
        let ratio = |k: Criterion| k.value / k.threshold;
        checks
            .iter()
            .map(|c| (c.t, ratio(f(&c.equilibrium))))
            .collect()
    };
    let series = [
        ("kinetic energy", over(|e| e.kinetic_energy)),
        ("net force", over(|e| e.force)),
        ("net torque", over(|e| e.torque)),
        ("substrate, vertical", over(|e| e.substrate_vertical)),
        ("substrate, horizontal", over(|e| e.substrate_horizontal)),
    ];
    // A log axis; with no check, or every value 0 (no free grain left), there is nothing to draw and the
    // records say so (as `run` does for a run at rest).
    let shown: Vec<(&str, &[(f64, f64)])> = series.iter().map(|(n, p)| (*n, &p[..])).collect();
    if !plot::has_points(&shown, true) {
        return Ok(());
    }
    plot::time_series(
        &dir.join(format!("w{w}.png")),
        &format!("discharge w = {w}: each criterion / its threshold (holds below 1)"),
        "t since the opening (sqrt(d/g))",
        &shown,
        true,
    )
}

/// The file name of a kept pile for width `w`: `w<W>.ckpt` with W in Rust's shortest form (`w2.ckpt`,
/// `w1.25.ckpt`).
fn kept_name(w: f64) -> String {
    format!("w{w}.ckpt")
}

/// The table of a command's discharges: the pile, then one row per width.
// Belongs as a `Display` of the results in src/protocol/discharge.rs, next to `DischargeResult` (not this
// engineer's file); `DischargeEnd` would then have a `Display` too, as `DepositionEnd` has.
struct Table<'a>(&'a Path, &'a [DischargeResult]);

impl fmt::Display for Table<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(first) = self.1.first() else {
            return Ok(());
        };
        writeln!(
            f,
            "{}: L = {}, seed {}, h0 = {:.4}, {} free grains, {} engine",
            self.0.display(),
            first.length,
            first.seed,
            first.h0,
            first.grains_before,
            first.engine,
        )?;
        writeln!(
            f,
            "{:>8} {:>8} {:>9} {:>10} {:>10} {:>12} {:>10} {:>9}",
            "w", "gap", "h", "outcome", "discharged", "sim. time", "flow time", "wall s"
        )?;
        for r in self.1 {
            writeln!(
                f,
                "{:>8} {:>8} {:>9.4} {:>10} {:>10} {:>12.2} {:>10.2} {:>9.2}",
                r.width,
                r.gap.map_or("-".into(), |g| format!("{g:.4}")),
                r.h,
                match r.outcome {
                    DischargeEnd::Clogged => "clogged",
                    DischargeEnd::Emptied => "emptied",
                    DischargeEnd::TimeLimit => "time_limit",
                },
                r.discharged,
                r.simulated_time,
                r.flow_time,
                r.wall_time_s
            )?;
        }
        Ok(())
    }
}

/// The fidelity preset a pile was deposited with (its scenario's `fidelity`), `balanced` without one.
fn pile_fidelity(source: &Checkpoint) -> Fidelity {
    source
        .scenario
        .get("fidelity")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every width's end comes back in the order given, whatever the number of threads; after a failure no
    /// width starts, so one thread leaves every later width `None`.
    #[test]
    fn widths_end_in_the_order_given_and_none_start_after_a_failure() {
        let widths = [5.0, 1.0, 4.0, 2.0, 3.0];
        for jobs in [1, 2, 7] {
            let ends = run_widths(&widths, jobs, |w| Ok(2.0 * w));
            let got: Vec<f64> = ends.into_iter().map(|e| e.unwrap().unwrap()).collect();
            assert_eq!(got, [10.0, 2.0, 8.0, 4.0, 6.0], "{jobs} threads");
        }
        let fails_at_4 = |w: f64| {
            if w == 4.0 {
                Err(Error::input("--width", "no"))
            } else {
                Ok(w)
            }
        };
        let ends = run_widths(&widths, 1, fails_at_4);
        assert!(matches!(ends[0], Some(Ok(w)) if w == 5.0));
        assert!(matches!(ends[1], Some(Ok(w)) if w == 1.0));
        assert!(matches!(ends[2], Some(Err(Error::Input { .. }))));
        assert!(ends[3].is_none() && ends[4].is_none());
    }
}
