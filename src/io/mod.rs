//! Files: checkpoints, state files, exports, pictures, frame series, plots, and the atomic write they all go
//! through.

pub mod checkpoint;
pub mod export;
pub mod frames;
pub mod fsio;
pub mod plot;
pub mod render;
pub mod state_file;
