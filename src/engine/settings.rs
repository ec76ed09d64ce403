//! How an engine is set up from its settings: the one engine factory that runs, protocols and checkpoints use.

use serde::{Deserialize, Serialize};

use granpile_hooks::{ContactLaws, LawConfig};

use super::{build_with, Detection, Engine, EngineKind, Precision, Setup};
use crate::error::Result;
use crate::state::Grains;

/// How an engine was set up: what a checkpoint needs besides the state to rebuild it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineSettings {
    /// Engine kind.
    pub engine: EngineKind,
    /// Kernel precision.
    pub precision: Precision,
    /// Time step.
    pub dt: f64,
    /// Gravity vector.
    pub gravity: [f64; 2],
    /// Verlet skin.
    pub skin: f64,
    /// Contact laws, as configured.
    pub laws: LawConfig,
    /// How the Rapier engine finds candidate pairs (ignored by the native engine). Omitted from the JSON when
    /// it is the default, so that settings without it read and write as before.
    #[serde(default, skip_serializing_if = "Detection::is_default")]
    pub detection: Detection,
}

impl EngineSettings {
    /// Builds an engine of these settings on `grains`.
    pub fn build(&self, grains: Grains) -> Result<Box<dyn Engine>> {
        let laws = ContactLaws::compile(&self.laws)?;
        Ok(build_with(
            self.engine,
            self.precision,
            self.detection,
            Setup {
                grains,
                laws,
                dt: self.dt,
                gravity: self.gravity,
                skin: self.skin,
            },
        ))
    }
}
