//! # granpile: two-dimensional granular piles
//!
//! Disks with viscoelastic contacts, Coulomb friction and rolling resistance, grown into a pile by a dense rain
//! onto a finite substrate, then discharged through an orifice (see `SPEC.md` in the shared notes and the
//! README). Where things live:
//! - contact laws and their kernel: the `granpile-hooks` crate (`hooks/`);
//! - [`state`]: grains as structure of arrays;
//! - [`integrate`]: velocity Verlet stages;
//! - [`engine`]: the engine interface, the Rapier and the native engine, the shared pair evaluation;
//! - [`error`]: errors and exit codes; [`fsio`]: atomic writes;
//! - [`protocol`]: deposition, equilibrium detection, discharge, measurements (SPEC §5–6);
//! - [`checkpoint`]: versioned, checksummed full-state files for bit-identical restarts.

pub mod checkpoint;
pub mod engine;
pub mod error;
pub mod fsio;
pub mod integrate;
pub mod protocol;
pub mod state;

pub use granpile_hooks as hooks;
