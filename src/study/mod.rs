//! The study (MODEL §6): sweeps over models, lengths, seeds and widths, and their analysis, from results
//! files of discharges to the order parameter, the threshold w_t(L) and the critical width w_c.
//!
//! - [`sweep`]: running a sweep file (locally, as shards, on Slurm) into results files;
//! - [`results`]: the JSON-lines record of one discharge (the contract with the sweep tool), reading and
//!   merging files;
//! - [`mod@analyze`]: per model label, L and w: ⟨h⟩, σ_h, P_clog; w_t(L) with a bootstrap error; PDFs of h;
//! - [`fit`]: w_t = w_c + a/L and w_t = w_c + a L^(−ν);
//! - [`report`]: the markdown report (`Display` of [`Analysis`]); [`plots`]: PNG and SVG figures.
//!
//! [`run`] reads files and analyses them; [`write_outputs`] writes `analysis.json`, `analysis.md` and the
//! plots into a folder.

pub mod analyze;
pub mod cpu;
pub mod fit;
pub mod plots;
pub mod report;
pub mod results;
pub mod stats;
pub mod sweep;

use std::path::{Path, PathBuf};

pub use analyze::{analyze, Analysis, Options, PeakMethod};
pub use results::{Dataset, Record};

use crate::error::Result;
use crate::io::fsio::{atomic_write, write_json};

/// The JSON report's file name in the output folder.
pub const JSON_FILE: &str = "analysis.json";
/// The markdown report's file name in the output folder.
pub const MARKDOWN_FILE: &str = "analysis.md";

/// Reads the results files and analyses them.
pub fn run(paths: &[PathBuf], opts: &Options) -> Result<Analysis> {
    let data = results::load(paths)?;
    Ok(analyze(&data, opts))
}

/// Writes `analysis.json`, `analysis.md` and the plots (PNG and SVG) into `dir`, each atomically; returns
/// the files written.
pub fn write_outputs(analysis: &Analysis, dir: &Path) -> Result<Vec<PathBuf>> {
    let json = dir.join(JSON_FILE);
    write_json(&json, analysis)?;
    let md = dir.join(MARKDOWN_FILE);
    atomic_write(&md, analysis.to_string().as_bytes())?;
    let mut files = vec![json, md];
    files.extend(plots::write_all(analysis, dir)?);
    Ok(files)
}
