//! `granpile study`: the embedded quick study, the first thing a new user runs. A few piles of each model at
//! small L, discharged over a range of widths (`scenarios/sweeps/quick.json`); then the analysis (MODEL §6),
//! the piles and one clogging arch as pictures, and the h(w) plots, all in one folder.

use std::path::{Path, PathBuf};

use clap::Args;

use granpile_hooks::rolling::ContactLengthRule;

use super::{cancel_on_signals, check_output, OutputKind};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::render::{self, ColourBy, RenderOptions};
use crate::progress::ProgressMode;
use crate::protocol::{self, Fidelity, ProtocolOptions};
use crate::study::results::Outcome;
use crate::study::sweep::{self, pile_checkpoint, Shard, SweepConfig, SweepOptions};
use crate::study::{self, Record};

/// The embedded quick study.
pub const QUICK_STUDY: &str = include_str!("../../../scenarios/sweeps/quick.json");

/// `granpile study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// A sweep file to run instead of the embedded quick study.
    pub sweep: Option<PathBuf>,
    /// Output folder; a rerun into the same folder reuses what is done.
    #[arg(long, value_name = "DIR", default_value = "out/quick-study")]
    pub out: PathBuf,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Fidelity preset of every pile and discharge (MODEL §4.8); replaces the sweep file's `fidelity`.
    #[arg(long, value_enum)]
    pub fidelity: Option<Fidelity>,
    /// Progress display: a bar on a terminal, log lines elsewhere, or none.
    #[arg(long, value_enum, default_value_t = ProgressMode::Auto)]
    pub progress: ProgressMode,
}

/// Runs `granpile study`.
pub fn execute(a: StudyArgs) -> Result<()> {
    let mut cfg = match &a.sweep {
        Some(p) => SweepConfig::load(p)?,
        None => SweepConfig::from_json(QUICK_STUDY)?,
    };
    if a.fidelity.is_some() {
        cfg.fidelity = a.fidelity;
    }
    check_output(
        "--out",
        &a.out,
        OutputKind::Folder {
            what: "the study's outputs",
        },
    )?;
    let jobs = match a.jobs {
        Some(0) => return Err(Error::input("--jobs", "give at least 1 thread")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    println!(
        "granpile study: {} → {}",
        if a.sweep.is_some() {
            "sweep file"
        } else {
            "the embedded quick study (scenarios/sweeps/quick.json)"
        },
        a.out.display()
    );
    let summary = sweep::run(
        &cfg,
        &SweepOptions {
            out: a.out.clone(),
            jobs,
            shard: Shard::ALL,
            progress: a.progress,
            cancel: cancel_on_signals()?.flag(),
        },
    )?;
    println!("{summary}\n");
    let results = a.out.join(sweep::RESULTS_FILE);
    let analysis = study::run(std::slice::from_ref(&results), &study::Options::default())?;
    let analysis_dir = a.out.join("analysis");
    let written = study::write_outputs(&analysis, &analysis_dir)?;
    print!("{}", Brief(&analysis));
    println!(
        "The full report (every width, PDFs of h, fits): {}",
        analysis_dir.join(study::MARKDOWN_FILE).display()
    );
    let data = study::results::load(std::slice::from_ref(&results))?;
    let mut pictures = Vec::new();
    pictures.extend(draw_piles(&cfg, &a.out)?);
    pictures.extend(draw_one_arch(&data.records, &a.out)?);
    println!(
        "\nwrote: {} (one discharge per line), {} analysis files in {}, pictures {}",
        results.display(),
        written.len(),
        analysis_dir.display(),
        pictures
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "next: `granpile analyze {}` for other settings, `granpile sweep scenarios/sweeps/paper.json` for the \
         study's grid (README: Sweeps)",
        results.display()
    );
    Ok(())
}

/// One pile of each model at the largest L (seed: the sweep's first), side by side.
fn draw_piles(cfg: &SweepConfig, out: &Path) -> Result<Vec<PathBuf>> {
    let Some(length) = cfg.lengths.iter().copied().reduce(f64::max) else {
        return Ok(Vec::new());
    };
    let seed = cfg.seeds.first();
    let mut piles = Vec::new();
    for m in &cfg.models {
        let (model, rule) = match m.name() {
            "contact-length" | "contact_length" => (
                "contact_length",
                cfg.rules.first().map(|r| match r {
                    ContactLengthRule::Chord => "chord",
                    ContactLengthRule::Overlap => "overlap",
                }),
            ),
            other => (other, None),
        };
        let path = pile_checkpoint(out, model, rule, "", length, seed);
        if let Ok(cp) = Checkpoint::load(&path) {
            let label = match rule {
                Some(r) => format!("{model} ({r}), L = {length}, seed {seed}"),
                None => format!("{model}, L = {length}, seed {seed}"),
            };
            piles.push((label, cp.grains));
        }
    }
    if piles.is_empty() {
        return Ok(Vec::new());
    }
    let refs: Vec<(&str, &crate::state::Grains)> =
        piles.iter().map(|(l, g)| (l.as_str(), g)).collect();
    let path = out.join("piles.png");
    let opts = RenderOptions {
        by: ColourBy::Force,
        title: Some(format!(
            "Deposited piles, L = {length} d (colour: contact force)"
        )),
        ..RenderOptions::default()
    };
    render::render_many(&refs, &opts, &path)?;
    Ok(vec![path])
}

/// The clogged discharge at the largest L and widest clogging width of the first model that has one, run again
/// with its final state kept, drawn.
fn draw_one_arch(records: &[Record], out: &Path) -> Result<Vec<PathBuf>> {
    let Some(r) = records
        .iter()
        .filter(|r| r.outcome == Outcome::Clogged && r.variant.is_empty())
        .max_by(|a, b| {
            (a.length, a.width)
                .partial_cmp(&(b.length, b.width))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
    else {
        return Ok(Vec::new());
    };
    let pile = pile_checkpoint(
        out,
        r.model.name(),
        r.rule.map(|x| x.name()),
        "",
        r.length,
        r.seed,
    );
    let source = Checkpoint::load(&pile)?;
    let kept = out.join(format!("arch-w{}.ckpt", r.width));
    protocol::discharge(
        &source,
        r.width,
        &protocol::DischargeConfig::default(),
        &ProtocolOptions {
            checkpoint: Some(kept.clone()),
            ..Default::default()
        },
    )?;
    let after = Checkpoint::load(&kept)?;
    let path = out.join("arch.png");
    let opts = RenderOptions {
        by: ColourBy::Force,
        title: Some(format!(
            "{} L = {} seed {}: clogged at w = {} (h = {:.1}, h0 = {:.1})",
            r.model.name(),
            r.length,
            r.seed,
            r.width,
            r.h.unwrap_or(0.0),
            r.h0.unwrap_or(0.0)
        )),
        ..RenderOptions::default()
    };
    render::render_many(
        &[("before", &source.grains), ("after", &after.grains)],
        &opts,
        &path,
    )?;
    Ok(vec![path])
}

/// The quick study's terminal view: ⟨h/h0⟩ against w for each model and L, then w_t(L) and w_c per model.
struct Brief<'a>(&'a study::Analysis);

impl std::fmt::Display for Brief<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for m in &self.0.models {
            writeln!(f, "{}: ⟨h/h0⟩ (σ_h/h0) against w", m.model)?;
            let mut widths: Vec<f64> = m
                .lengths
                .iter()
                .flat_map(|l| l.widths.iter().map(|w| w.width))
                .collect();
            widths.sort_by(f64::total_cmp);
            widths.dedup();
            write!(f, "  {:>5}", "w")?;
            for l in &m.lengths {
                write!(f, " {:>16}", format!("L = {}", l.length))?;
            }
            writeln!(f)?;
            for w in &widths {
                write!(f, "  {w:>5}")?;
                for l in &m.lengths {
                    let cell = l
                        .widths
                        .iter()
                        .find(|s| s.width == *w)
                        .and_then(|s| Some(format!("{:.2} ({:.2})", s.mean_h_rel?, s.sd_h_rel?)))
                        .unwrap_or_default();
                    write!(f, " {cell:>16}")?;
                }
                writeln!(f)?;
            }
            for l in &m.lengths {
                let t = l.threshold.as_ref().map_or("–".to_string(), |t| {
                    format!("{:.2} ± {:.2}", t.w_t, t.w_t_err)
                });
                writeln!(
                    f,
                    "  L = {}: {} piles, median h0 = {:.1} d, w_t = {t}{}",
                    l.length,
                    l.piles,
                    l.median_h0,
                    if l.flagged {
                        " (piles do not stand: left out of the fit)"
                    } else {
                        ""
                    }
                )?;
            }
            match (m.w_c, m.w_c_err) {
                (Some(c), Some(e)) => writeln!(f, "  w_c (w_t = w_c + a/L) = {c:.2} ± {e:.2}\n")?,
                _ => writeln!(f, "  w_c: needs w_t at ≥ 2 lengths where piles stand\n")?,
            }
        }
        Ok(())
    }
}
