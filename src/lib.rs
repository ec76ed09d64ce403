//! # granpile: two-dimensional granular piles
//!
//! Disks with viscoelastic contacts, Coulomb friction and rolling resistance, grown into a pile by a dense rain
//! onto a finite substrate, then discharged through an orifice (see `SPEC.md` in the shared notes and the
//! README). Where things live:
//! - contact laws and their kernel: the `granpile-hooks` crate (`hooks/`);
//! - [`state`]: grains as structure of arrays;
//! - [`integrate`]: velocity Verlet stages;
//! - [`engine`]: the engine interface, the Rapier and the native engine, the shared pair evaluation;
//! - [`error`]: errors and exit codes; [`check`]: input value checks; [`fsio`]: atomic writes;
//! - [`scenario`]: the scenario format, validation and set-up;
//! - [`run`]: the run loop and its outputs; [`bench`](mod@bench): the engine benchmark; [`cli`]: the command line;
//! - [`protocol`]: deposition, equilibrium detection, discharge, measurements (SPEC §5–6);
//! - [`checkpoint`]: versioned, checksummed full-state files for bit-identical restarts;
//! - [`render`]: pictures of piles (PNG, SVG); [`export`]: VTK, LAMMPS and CSV files; [`plot`]: time-series plots;
//! - [`state_file`]: reading a checkpoint or a `final_state.json` for pictures and exports.

pub mod bench;
pub mod check;
pub mod checkpoint;
pub mod cli;
pub mod engine;
pub mod error;
pub mod export;
pub mod fsio;
pub mod integrate;
pub mod plot;
pub mod protocol;
pub mod render;
pub mod run;
pub mod scenario;
pub mod state;
pub mod state_file;

pub use granpile_hooks as hooks;
