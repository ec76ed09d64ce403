//! # granpile: two-dimensional granular piles
//!
//! Disks with viscoelastic contacts, Coulomb friction and rolling resistance, grown into a pile by a dense rain
//! onto a finite substrate, then discharged through an orifice. The model, with every formula and choice, is
//! `docs/MODEL.md` (cited below as "MODEL §"). The crate is layered; each layer uses only those below it:
//! - [`app`]: the command line ([`app::cli`]), the `run` command and its outputs, the engine benchmark;
//! - [`protocol`]: the study's protocol (MODEL §5–6): deposition, equilibrium, discharge, measurements;
//! - [`io`]: files: checkpoints, state files, exports (VTK, LAMMPS, CSV), pictures, plots, atomic writes;
//! - [`scenario`]: the scenario format, its validation and the set-up of an engine;
//! - [`engine`]: the engine interface, the velocity-Verlet step ([`engine::step`]), the shared pair evaluation,
//!   the Rapier and the native engine;
//! - [`state`]: grains as structure of arrays;
//! - [`error`]: errors and exit codes; [`check`]: input value checks;
//! - the contact laws and their kernel: the `granpile-hooks` crate (`hooks/`), re-exported as [`hooks`].

pub mod app;
pub mod check;
pub mod engine;
pub mod error;
pub mod io;
pub mod protocol;
pub mod scenario;
pub mod state;
pub mod study;

pub use granpile_hooks as hooks;
