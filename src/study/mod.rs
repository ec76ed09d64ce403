//! The study (MODEL §6): sweeps over models, lengths, seeds and widths, and their analysis.

pub mod sweep;
