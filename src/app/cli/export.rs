//! `granpile export`: a pile as VTK, LAMMPS data or CSV.

use std::path::PathBuf;

use clap::Args;

use super::{check_output, say, OutputKind};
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
    /// Output file: .vtk or .vtu (vtk), .data, .lmp or .lammps (lammps), .csv (csv).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// The file names each format is written under: VTK as legacy `.vtk` or XML `.vtu`, LAMMPS data as `.data`,
/// `.lmp` or `.lammps`, CSV as `.csv`.
pub fn extensions(format: ExportFormat) -> &'static [&'static str] {
    match format {
        ExportFormat::Vtk => &["vtk", "vtu"],
        ExportFormat::Lammps => &["data", "lmp", "lammps"],
        ExportFormat::Csv => &["csv"],
    }
}

/// Runs `granpile export`.
pub fn execute(a: ExportArgs) -> Result<()> {
    check_output(
        "--out",
        &a.out,
        OutputKind::File {
            what: match a.format {
                ExportFormat::Vtk => "VTK file",
                ExportFormat::Lammps => "LAMMPS data file",
                ExportFormat::Csv => "CSV file",
            },
            extensions: extensions(a.format),
        },
    )?;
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
