//! Files: checkpoints, state files, exports, pictures, plots, and the atomic write they all go through.

pub mod checkpoint;
pub mod export;
pub mod fsio;
pub mod plot;
pub mod render;
pub mod state_file;
