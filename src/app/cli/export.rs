//! `granpile export`: a pile as VTK, LAMMPS data or CSV.

use std::path::PathBuf;

use clap::Args;

use super::{check_out_file, say};
use crate::error::Result;
use crate::io::export::{self, ExportFormat};
use crate::io::state_file;

/// `granpile export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A checkpoint (.ckpt) or a final_state.json.
    #[arg(value_name = "STATE")]
    pub state: PathBuf,
    /// Output format (vtk: legacy .vtk, or XML when --out ends in .vtu).
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Output file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Runs `granpile export`.
pub fn execute(a: ExportArgs) -> Result<()> {
    check_out_file("--out", &a.out)?;
    let state = state_file::load(&a.state)?;
    export::export(&state.grains, a.format, &a.out)?;
    say(&format!(
        "wrote {} ({} grains, {} free)\n",
        a.out.display(),
        state.grains.len(),
        state.grains.n_free
    ));
    Ok(())
}
