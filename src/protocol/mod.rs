//! The study's protocol (MODEL §5–6): deposit a pile by a dense rain, record it, discharge it through an
//! orifice of width w, measure h.
//!
//! - [`config`]: every parameter, with the MODEL defaults;
//! - [`driver`]: the one loop that steps an engine, its stages (removal, equilibrium checks, checkpoints,
//!   progress, cancellation, the overlap guard) and the [`driver::Protocol`] each use fills in;
//! - [`deposit`](mod@deposit): the rain and the relaxation ([`deposit()`], [`resume_deposition`]);
//! - [`equilibrium`]: the four equilibrium criteria of MODEL §5.3;
//! - [`overlap`]: the overlap guard and the deepest contacts of a run (MODEL §3.1, §5.1);
//! - [`orifice`](mod@orifice): which substrate disks an orifice of width w removes (MODEL §5.2);
//! - [`discharge`](mod@discharge): opening the orifice and running to a clog or an empty centre
//!   ([`discharge()`], [`discharge_file`]);
//! - [`measure`]: h, the free-surface angle, the grains in the pile.
//!
//! Entry points take [`ProtocolOptions`] (progress display, checkpoint path, cancel request). A scenario file
//! for a deposition is a [`DepositionScenario`]; [`Model`] names the three rolling-resistance presets.

pub mod config;
pub mod deposit;
pub mod discharge;
pub mod driver;
pub mod equilibrium;
pub mod measure;
pub mod orifice;
pub mod overlap;

use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile_hooks::LawConfig;

use crate::engine::EngineKind;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;

pub use config::{DepositionConfig, DischargeConfig, EquilibriumConfig, SurfaceConfig};
pub use deposit::{Deposition, DepositionEnd, DepositionOutcome, DepositionReport};
pub use discharge::{discharge, discharge_file, DischargeEnd, DischargeOutcome, DischargeResult};
pub use driver::Cancel;
pub use equilibrium::EquilibriumReport;

/// How a protocol run (deposition, discharge) shows progress, records itself and is stopped.
#[derive(Clone, Debug, Default)]
pub struct ProtocolOptions {
    /// Show progress on stderr (only when it is a terminal).
    pub progress: bool,
    /// Where to write the final state (and intermediate ones, if the config asks for them).
    pub checkpoint: Option<PathBuf>,
    /// Stops the run before its next step once set (a deposition writes its checkpoint, resumable).
    pub cancel: Cancel,
}

/// A deposition scenario file: `{"deposition": {...}, "laws": {...}, "engine": "native", "seed": 1}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepositionScenario {
    /// The rain and relaxation.
    pub deposition: DepositionConfig,
    /// Contact laws (default: the paper's normal and tangential laws, no rolling resistance).
    #[serde(default)]
    pub laws: LawConfig,
    /// Engine (default rapier).
    #[serde(default)]
    pub engine: EngineKind,
    /// Seed of the rain's random generator.
    #[serde(default)]
    pub seed: u64,
}

impl DepositionScenario {
    /// Reads a scenario file; unknown fields are errors.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text).map_err(|e| match e {
            Error::Input { field, message } => Error::Input {
                field: format!("{}: {field}", path.display()),
                message,
            },
            e => e,
        })
    }

    /// Parses a scenario; the error names the field (serde's path) and the problem.
    pub fn from_json(text: &str) -> Result<Self> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let s: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            Error::input(
                if path == "." { "scenario".into() } else { path },
                e.into_inner().to_string(),
            )
        })?;
        s.deposition.validate()?;
        granpile_hooks::ContactLaws::compile(&s.laws)?;
        Ok(s)
    }

    /// A scenario with the SPEC defaults for a model and length.
    pub fn preset(model: Model, length: f64, engine: EngineKind, seed: u64) -> Self {
        Self {
            deposition: DepositionConfig::new(length),
            laws: model.laws(),
            engine,
            seed,
        }
    }
}

/// The three rolling-resistance models of the study (SPEC §3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// No rolling resistance (the earlier study's model).
    None,
    /// l_c = 0.05 d for every contact.
    Fixed,
    /// l_c = the overlap chord of the contact.
    ContactLength,
}

impl Model {
    /// All models.
    pub const ALL: [Model; 3] = [Model::None, Model::Fixed, Model::ContactLength];

    /// The name used in file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Model::None => "none",
            Model::Fixed => "fixed",
            Model::ContactLength => "contact-length",
        }
    }

    /// The paper's laws (k_n = 1000, e_n = 0.5, μ = 0.5) with this rolling model.
    pub fn laws(self) -> LawConfig {
        LawConfig {
            rolling: match self {
                Model::None => RollingConfig::None,
                Model::Fixed => RollingConfig::Fixed {
                    l_c: 0.05,
                    gamma_r: 0.0,
                },
                Model::ContactLength => RollingConfig::ContactLength {
                    rule: ContactLengthRule::Chord,
                    gamma_r: 0.0,
                },
            },
            ..LawConfig::default()
        }
    }
}

impl FromStr for Model {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Model::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                Error::input(
                    "model",
                    format!("unknown model {s:?}; use none, fixed or contact-length"),
                )
            })
    }
}

/// The laws of a model given by name (`none`, `fixed`, `contact-length`).
pub fn laws_for_model(name: &str) -> Result<LawConfig> {
    Ok(name.parse::<Model>()?.laws())
}

/// Deposits a pile (SPEC §5.1) and relaxes it to equilibrium (§5.3); writes the final state to
/// `opts.checkpoint` if given.
pub fn deposit(
    cfg: &DepositionConfig,
    laws: &LawConfig,
    engine: EngineKind,
    seed: u64,
    opts: &ProtocolOptions,
) -> Result<DepositionOutcome> {
    deposit_scenario(
        &DepositionScenario {
            deposition: cfg.clone(),
            laws: laws.clone(),
            engine,
            seed,
        },
        opts,
    )
}

/// [`deposit()`] from a scenario.
pub fn deposit_scenario(
    scenario: &DepositionScenario,
    opts: &ProtocolOptions,
) -> Result<DepositionOutcome> {
    Deposition::new(scenario)?.run(opts)
}

/// Continues a deposition from an intermediate checkpoint to its end.
pub fn resume_deposition(
    checkpoint: &Checkpoint,
    opts: &ProtocolOptions,
) -> Result<DepositionOutcome> {
    Deposition::from_checkpoint(checkpoint)?.run(opts)
}
