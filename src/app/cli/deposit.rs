//! `granpile deposit`: one pile by the dense rain, relaxed to equilibrium, written as a checkpoint; or, with
//! `--resume FILE`, the rest of an interrupted one.
//!
//! Ctrl-C (SIGINT) or SIGTERM stops the deposition before its next step and writes its state to `--out`;
//! `granpile deposit --resume FILE` continues it to the same pile, bit for bit, as if it had never stopped.
//! With `deposition.checkpoint_every` the same file is also written every that much simulated time, so a
//! SIGKILL (a node lost) costs at most that much.

use std::fmt;
use std::path::PathBuf;

use clap::Args;

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile_hooks::LawConfig;

use super::{
    cancel_on_signals, check_output, check_picture, frames, say, say_json, whole, ProgressArgs,
    ThreadsArgs, CHECKPOINT,
};
use crate::check;
use crate::engine::EngineKind;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::render::{self, RenderOptions};
use crate::protocol::deposit::Deposition;
use crate::protocol::{
    DepositionEnd, DepositionReport, DepositionScenario, DepositionSpec, Fidelity, Model,
    ProtocolOptions,
};
use crate::scenario::{Kind, DEFAULT_ENGINE};

/// `granpile deposit`.
#[derive(Debug, Args)]
pub struct DepositArgs {
    /// Rolling-resistance model (required without --scenario; with one, replaces its `laws.rolling`).
    #[arg(long, value_enum)]
    pub model: Option<Model>,
    /// Substrate length L in d, a whole number of substrate diameters (required without --scenario).
    #[arg(long, value_name = "L", allow_negative_numbers = true)]
    pub length: Option<f64>,
    /// Seed of the rain, a whole number ≥ 0 (required without --scenario).
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = whole(0, u64::MAX))]
    pub seed: Option<u64>,
    /// Engine (default: the scenario's, else native, the faster; both give the same pile bit for bit).
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Force-loop threads.
    #[command(flatten)]
    pub threads: ThreadsArgs,
    /// A deposition scenario (scenarios/deposition/*.json); --model, --length, --seed and --engine given
    /// explicitly override it.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Continue the interrupted deposition in this checkpoint (written by an interrupted `deposit` or by
    /// `deposition.checkpoint_every`) to its end; the result is the pile of an uninterrupted run, bit for bit.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["model", "length", "seed", "engine", "scenario"])]
    pub resume: Option<PathBuf>,
    /// Checkpoint file (.ckpt) for the final pile, written atomically; also where an interrupted deposition
    /// and `deposition.checkpoint_every` write its state. Required, except with --resume (default: that file).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also draw the final pile (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub picture: Option<PathBuf>,
    /// Fidelity preset (MODEL §4.8): time-step resolution and equilibrium thresholds; replaces the
    /// scenario's `fidelity`, dt and thresholds (docs/TRADEOFF.md has each preset's measured error).
    #[arg(long, value_enum, conflicts_with = "resume")]
    pub fidelity: Option<Fidelity>,
    /// Print exactly one JSON object (the deposition report) on stdout instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Progress display.
    #[command(flatten)]
    pub progress: ProgressArgs,
    /// Write a frame series of the deposition into DIR: PNG frames, an animated GIF and a VTK series
    /// (frames.pvd + .vtu) that ParaView plays as a movie.
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Simulated time between frames, with --frames (default 5; at most 400 frames, see the docs).
    #[arg(
        long,
        value_name = "T",
        requires = "frames",
        allow_negative_numbers = true
    )]
    pub every: Option<f64>,
}

/// Runs `granpile deposit`.
pub fn execute(a: DepositArgs) -> Result<()> {
    a.threads.apply();
    let out = match (&a.out, &a.resume) {
        (Some(out), _) => out.clone(),
        (None, Some(resume)) => resume.clone(),
        (None, None) => {
            return Err(Error::input(
                "--out",
                "is required: the checkpoint file (.ckpt) to write the pile to",
            ))
        }
    };
    check_output("--out", &out, CHECKPOINT).map_err(|e| match e {
        // A picture name given as --out: say where a picture goes.
        Error::Input { field, message } if super::check_picture("--out", &out).is_ok() => {
            Error::Input {
                field,
                message: format!(
                    "{message} (to draw the pile too, add --picture {})",
                    out.display()
                ),
            }
        }
        e => e,
    })?;
    if let Some(p) = &a.picture {
        check_picture("--picture", p)?;
    }
    frames::check_every(a.every)?;
    let (deposition, scenario) = match &a.resume {
        Some(path) => resumable(path)?,
        None => {
            let scenario = scenario(&a)?;
            (Deposition::new(&scenario)?, scenario)
        }
    };
    let recorder = frames::deposit(a.frames.as_deref(), a.every, &scenario)?;
    let outcome = deposition.run(&ProtocolOptions {
        progress: a.progress.mode(),
        board: None,
        checkpoint: Some(out.clone()),
        cancel: cancel_on_signals()?,
        frames: recorder.clone(),
    });
    let series = frames::finish_deposit(recorder, outcome.as_ref().ok(), &scenario);
    let outcome = outcome.map_err(|e| match e {
        Error::Interrupted {
            message,
            checkpoint: Some(cp),
        } => Error::Interrupted {
            message: format!(
                "{message}; continue with `granpile deposit --resume {}`",
                cp.display()
            ),
            checkpoint: Some(cp),
        },
        e => e,
    })?;
    let series = series?;
    let r = &outcome.report;
    if let Some(p) = &a.picture {
        let opts = RenderOptions {
            k_n: scenario.laws.normal.k_n,
            title: Some(format!(
                "L = {}, seed {}, {}",
                r.length,
                r.seed,
                Rolling(&scenario.laws)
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
            out.display()
        );
    }
    if a.json {
        say_json(r);
        if let Some(f) = &series {
            eprintln!("{f}");
        }
    } else {
        let mut text = format!("{}wrote {}", Report(&scenario.laws, r), out.display());
        if let Some(p) = &a.picture {
            text += &format!(" and {}", p.display());
        }
        text.push('\n');
        if let Some(f) = &series {
            text += &format!("{f}\n");
        }
        say(&text);
    }
    Ok(())
}

/// The deposition of an unfinished checkpoint, and its scenario; a finished one is refused (there is nothing
/// to resume), as is a checkpoint that is not a deposition's.
fn resumable(path: &std::path::Path) -> Result<(Deposition, DepositionScenario)> {
    let named = |e: Error| match e {
        Error::Input { field, message } if field == "checkpoint" => Error::Input {
            field: "--resume".into(),
            message: format!("{}: {message}", path.display()),
        },
        e => e,
    };
    let cp = Checkpoint::load(path)?;
    let deposition = Deposition::from_checkpoint(&cp).map_err(named)?;
    if let Some(r) = &deposition.progress().report {
        return Err(Error::input(
            "--resume",
            match r.outcome {
                DepositionEnd::Equilibrium => format!(
                    "{} holds a finished deposition (equilibrium at t = {:.2}): nothing to resume; \
                     discharge it with `granpile discharge {} --width W`",
                    path.display(),
                    r.simulated_time,
                    path.display()
                ),
                DepositionEnd::TimeLimit => format!(
                    "{} holds a finished deposition that reached its time limit (t = {:.2}) before \
                     equilibrium: nothing to resume; deposit again with a longer deposition.max_time / \
                     relax_max_time",
                    path.display(),
                    r.simulated_time
                ),
            },
        ));
    }
    let scenario: DepositionScenario = serde_json::from_value(cp.scenario.clone())
        .map_err(|e| named(Error::input("checkpoint", format!("bad scenario: {e}"))))?;
    Ok((deposition, scenario))
}

/// The deposition scenario of the command line: the file (if any) with the flags given laid over it, checked
/// once as a whole.
fn scenario(a: &DepositArgs) -> Result<DepositionScenario> {
    let missing = |flag: &str, what: &str| {
        Error::input(
            flag,
            format!("is required without --scenario ({what}); or give --scenario FILE"),
        )
    };
    if let Some(l) = a.length {
        check::positive("--length", l)?;
    }
    let mut spec = match &a.scenario {
        Some(path) => Kind::Deposition
            .load(path, DepositionScenario::load)?
            .into_spec(),
        None => DepositionSpec::preset(
            a.model
                .ok_or_else(|| missing("--model", "none, fixed or contact_length"))?,
            a.length
                .ok_or_else(|| missing("--length", "the substrate length L in d"))?,
            a.engine.unwrap_or(DEFAULT_ENGINE),
            a.seed
                .ok_or_else(|| missing("--seed", "the seed of the rain"))?,
        ),
    };
    if let Some(m) = a.model {
        // A model is a rolling-resistance law: the scenario's normal and tangential laws stay.
        spec.laws.rolling = m.laws().rolling;
    }
    if let Some(l) = a.length {
        spec.deposition.length = l;
    }
    if let Some(seed) = a.seed {
        spec.seed = seed;
    }
    if let Some(e) = a.engine {
        spec.engine = e;
    }
    if let Some(f) = a.fidelity {
        spec = spec.with_fidelity(f);
    }
    // Name the flag where the value at fault came from one.
    DepositionScenario::new(spec).map_err(|e| match e {
        Error::Input { field, message } if field == "deposition.length" && a.length.is_some() => {
            Error::Input {
                field: "--length".into(),
                message,
            }
        }
        e => e,
    })
}

/// The rolling-resistance part of a law set, in words.
// Belongs as a `Display` of `RollingConfig` in the hooks crate (hooks/src/rolling.rs).
struct Rolling<'a>(&'a LawConfig);

impl fmt::Display for Rolling<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.rolling {
            RollingConfig::None => f.write_str("no rolling resistance"),
            RollingConfig::Fixed { l_c, .. } => write!(f, "fixed rolling resistance, l_c = {l_c}"),
            RollingConfig::ContactLength { rule, .. } => write!(
                f,
                "contact_length rolling resistance, l_c = {}",
                match rule {
                    ContactLengthRule::Chord => "chord",
                    ContactLengthRule::Overlap => "overlap",
                }
            ),
        }?;
        f.write_str(&self.0.rolling.options_note())
    }
}

/// The human summary of a deposition: a header with the laws' rolling model (which the report does not
/// record), then the report's own `Display`.
struct Report<'a>(&'a LawConfig, &'a DepositionReport);

impl fmt::Display for Report<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self.1;
        writeln!(
            f,
            "deposition: L = {}, seed {}, {}, {} engine ({}), dt = {:.4e}",
            r.length,
            r.seed,
            Rolling(self.0),
            r.engine,
            r.precision,
            r.dt
        )?;
        // The rest is the report's own summary (src/protocol/deposit.rs).
        write!(f, "{r}")
    }
}
