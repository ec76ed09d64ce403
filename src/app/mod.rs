//! The application layer: the command line, the `run` command and its outputs, and the engine benchmark.

pub mod bench;
pub mod cli;
pub mod memory;
pub mod run;
pub mod side_by_side;
pub mod tradeoff;
pub mod vs_lammps;
