//! `granpile render`: one or several piles drawn as PNG or SVG.

use std::path::{Path, PathBuf};

use clap::builder::TypedValueParser;
use clap::Args;

use super::{check_picture, say, whole};
use crate::error::{Error, Result};
use crate::io::render::{self, ColourBy, RenderOptions};
use crate::io::state_file;
use crate::state::Grains;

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
    /// Title above the picture.
    #[arg(long, value_name = "T")]
    pub title: Option<String>,
    /// Label of each STATE, in order (default: the file stem, or the folder of a final_state.json).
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
    let opts = RenderOptions {
        by: a.by,
        k_n,
        ticks: a.ticks,
        width: a.px,
        title: a.title.clone(),
    };
    let drawn = if states.len() == 1 && a.labels.is_empty() {
        render::render(&states[0].grains, &opts, &a.out)
    } else {
        let labels: Vec<String> = if a.labels.is_empty() {
            a.states.iter().map(|p| default_label(p)).collect()
        } else {
            a.labels.clone()
        };
        let piles: Vec<(&str, &Grains)> = labels
            .iter()
            .zip(&states)
            .map(|(l, s)| (l.as_str(), &s.grains))
            .collect();
        render::render_many(&piles, &opts, &a.out)
    };
    drawn.map_err(px_flag)?;
    say(&format!(
        "wrote {} ({} pile{})\n",
        a.out.display(),
        states.len(),
        if states.len() == 1 { "" } else { "s" }
    ));
    Ok(())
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
