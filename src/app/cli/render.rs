//! `granpile render`: one or several piles drawn as PNG or SVG.
//!
//! Each pile's header says what the file records (the captions below), and the picture has a title (`--title`,
//! or the files and what they hold). The arch of a clogged discharge ([`find_arch`]) is highlighted
//! automatically; `--arch` looks for one in every pile.
//!
//! Captions, with lengths in d (h and h0 to one decimal):
//! - a deposited pile: `L = 50 d · fixed · 325 grains · h0 = 12.2 d` (`· time_limit` when it did not reach
//!   equilibrium; an unfinished deposition says its phase and rows);
//! - a kept discharge: `w = 4 d · clogged, h = 6.7 d (h0 = 12.2 d) · 23 discharged · L = 50 d, fixed`;
//! - a run's final state: `t = 2.00 · 3 free grains`;
//! - the arch: `arch: 7 grains, span 5.2 d`.

use std::path::{Path, PathBuf};

use clap::builder::TypedValueParser;
use clap::Args;

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile_hooks::LawConfig;

use super::{check_picture, say, whole};
use crate::error::{Error, Result};
use crate::io::render::{self, ArchMark, ColourBy, PileView, RenderOptions};
use crate::io::state_file::{self, LoadedState};
use crate::protocol::arch::{find_arch, Arch};
use crate::protocol::deposit::DepositionProgress;
use crate::protocol::{
    DepositionEnd, DepositionReport, DepositionSpec, DischargeEnd, DischargeResult,
};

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
    /// Highlight the arch over the orifice in every pile (a clogged discharge's is highlighted without it).
    #[arg(long)]
    pub arch: bool,
    /// Leave out the axes and the scale bar.
    #[arg(long = "no-axes")]
    pub no_axes: bool,
    /// Picture width in pixels (PNG) or user units (SVG), 200 to 16384.
    #[arg(long, value_name = "PX", default_value_t = 1600, allow_negative_numbers = true,
          value_parser = whole(0, u32::MAX as u64).map(|n| n as u32))]
    pub px: u32,
    /// Not a render flag: refused with a pointer to --px (`--width` is the orifice of `discharge`).
    #[arg(
        long = "width",
        value_name = "PX",
        hide = true,
        allow_hyphen_values = true
    )]
    pub width: Option<String>,
    /// Title above the picture (default: the files and what they hold).
    #[arg(long, value_name = "T")]
    pub title: Option<String>,
    /// Label of each STATE, in order (default: the file stem, or the folder of a final_state.json; a single
    /// STATE has none).
    #[arg(long = "label", value_name = "L")]
    pub labels: Vec<String>,
}

/// Runs `granpile render`.
pub fn execute(a: RenderArgs) -> Result<()> {
    if let Some(w) = &a.width {
        return Err(Error::input(
            "--width",
            format!(
                "render has no --width (that is the orifice width of `granpile discharge`); the picture's width \
                 in pixels is --px, e.g. --px {w}"
            ),
        ));
    }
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
    let described: Vec<Described> = states.iter().map(describe).collect();
    let title = a.title.clone().unwrap_or_else(|| {
        if states.len() == 1 {
            format!("{}: {}", shown_name(&a.states[0]), described[0].what)
        } else {
            format!(
                "{} piles at one scale: {}",
                states.len(),
                a.states
                    .iter()
                    .map(|p| shown_name(p))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    });
    let opts = RenderOptions {
        by: a.by,
        k_n,
        ticks: a.ticks,
        width: a.px,
        title: Some(title),
        axes: !a.no_axes,
        view: None,
    };
    let labels: Vec<String> = if !a.labels.is_empty() {
        a.labels.clone()
    } else if states.len() == 1 {
        vec![String::new()]
    } else {
        a.states.iter().map(|p| default_label(p)).collect()
    };
    let views: Vec<PileView> = states
        .iter()
        .zip(&described)
        .zip(labels)
        .map(|((s, d), label)| PileView {
            grains: &s.grains,
            label,
            caption: d.caption.clone(),
            arch: (a.arch || d.clogged).then(|| arch_mark(find_arch(&s.grains).as_ref())),
        })
        .collect();
    render::render_views(&views, &opts, &a.out).map_err(px_flag)?;
    let arches: Vec<&str> = views
        .iter()
        .filter_map(|v| v.arch.as_ref().map(|m| m.caption.as_str()))
        .collect();
    say(&format!(
        "wrote {} ({} pile{}{})\n",
        a.out.display(),
        states.len(),
        if states.len() == 1 { "" } else { "s" },
        if arches.is_empty() {
            String::new()
        } else {
            format!("; {}", arches.join("; "))
        }
    ));
    Ok(())
}

/// What a state file holds, in words.
struct Described {
    /// For the title: `pile after deposition, seed 1`, `pile after discharge through w = 4 d`, ….
    what: String,
    /// The pile's caption (module docs).
    caption: String,
    /// A discharge that ended clogged: its arch is highlighted.
    clogged: bool,
}

fn describe(s: &LoadedState) -> Described {
    let spec: Option<DepositionSpec> = serde_json::from_value(s.scenario.clone()).ok();
    let model = spec.as_ref().map(|sp| model_name(&sp.laws));
    if let Some(d) = s.protocol.get("discharge") {
        if let Ok(r) = serde_json::from_value::<DischargeResult>(d.clone()) {
            return Described {
                what: format!("pile after discharge through w = {} d", r.width),
                caption: discharge_caption(&r, model.as_deref()),
                clogged: r.outcome == DischargeEnd::Clogged,
            };
        }
    }
    if let (Some(spec), Ok(p)) = (
        &spec,
        serde_json::from_value::<DepositionProgress>(s.protocol.clone()),
    ) {
        let caption = match &p.report {
            Some(r) => deposition_caption(&spec.laws, r),
            None => format!(
                "L = {} d · {} · deposition in progress ({} phase, {} rows, t = {:.1})",
                spec.deposition.length,
                model_name(&spec.laws),
                p.phase,
                p.rows,
                s.time
            ),
        };
        return Described {
            what: format!("pile after deposition, seed {}", spec.seed),
            caption,
            clogged: false,
        };
    }
    if s.scenario.is_null() {
        Described {
            what: format!("final state of `granpile run`, t = {:.2}", s.time),
            caption: format!("t = {:.2} · {} free grains", s.time, s.grains.n_free),
            clogged: false,
        }
    } else {
        Described {
            what: format!("checkpoint at t = {:.2}", s.time),
            caption: format!("t = {:.2} · {} free grains", s.time, s.grains.n_free),
            clogged: false,
        }
    }
}

/// The rolling-resistance model of a law set: `none`, `fixed` (`fixed l_c = …` off the paper's 0.05),
/// `contact-length (overlap)` or `contact-length (chord)` (the reading always named), followed by the rolling
/// options that differ from their defaults (`, rolling_velocity displacement`, `, none on fixed grains`).
pub fn model_name(laws: &LawConfig) -> String {
    let name: String = match laws.rolling {
        RollingConfig::None => "none".into(),
        RollingConfig::Fixed { l_c: 0.05, .. } => "fixed".into(),
        RollingConfig::Fixed { l_c, .. } => format!("fixed l_c = {l_c}"),
        RollingConfig::ContactLength {
            rule: ContactLengthRule::Chord,
            ..
        } => "contact-length (chord)".into(),
        RollingConfig::ContactLength {
            rule: ContactLengthRule::Overlap,
            ..
        } => "contact-length (overlap)".into(),
    };
    name + &laws.rolling.options_note()
}

/// `L = 50 d · fixed · 325 grains · h0 = 12.2 d`, and `· time_limit` when the deposition did not reach
/// equilibrium.
pub fn deposition_caption(laws: &LawConfig, r: &DepositionReport) -> String {
    let mut s = format!(
        "L = {} d · {} · {} grains · h0 = {:.1} d",
        r.length,
        model_name(laws),
        r.grains_in_pile,
        r.h0
    );
    if r.outcome != DepositionEnd::Equilibrium {
        s += &format!(" · {}", r.outcome);
    }
    s
}

/// `w = 4 d · clogged, h = 6.7 d (h0 = 12.2 d) · 23 discharged · L = 50 d, fixed` (the model when known).
pub fn discharge_caption(r: &DischargeResult, model: Option<&str>) -> String {
    format!(
        "w = {} d · {}, h = {:.1} d (h0 = {:.1} d) · {} discharged · L = {} d{}",
        r.width,
        r.outcome,
        r.h,
        r.h0,
        r.discharged,
        r.length,
        model.map_or(String::new(), |m| format!(", {m}"))
    )
}

/// `arch: 7 grains, span 5.2 d`.
pub fn arch_caption(a: &Arch) -> String {
    format!("arch: {} grains, span {:.1} d", a.grains.len(), a.span)
}

/// The highlight of an arch, or a caption saying there is none.
pub fn arch_mark(a: Option<&Arch>) -> ArchMark {
    match a {
        Some(a) => ArchMark {
            grains: a.grains.clone(),
            caption: arch_caption(a),
        },
        None => ArchMark {
            grains: Vec::new(),
            caption: "no arch spans the orifice".into(),
        },
    }
}

/// The renderer names the picture width `--width` in its refusals; on this command line it is `--px`.
// Drop once src/io/render.rs names it `--px` (or a field name the command line maps).
fn px_flag(e: Error) -> Error {
    match e {
        Error::Input { field, message } if field == "--width" => Error::Input {
            field: "--px".into(),
            message: message.replace("--width", "--px"),
        },
        e => e,
    }
}

/// A file's name as the title shows it: the file name, with its folder for a `final_state.json`.
fn shown_name(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match path.parent().and_then(|p| p.file_name()) {
        Some(dir) if name == "final_state.json" => format!("{}/{name}", dir.to_string_lossy()),
        _ => name,
    }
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
