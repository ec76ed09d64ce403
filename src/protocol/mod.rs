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

pub mod arch;
pub mod config;
pub mod deposit;
pub mod discharge;
pub mod driver;
pub mod equilibrium;
pub mod fidelity;
pub mod measure;
pub mod orifice;
pub mod overlap;

use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use granpile_hooks::rolling::{ContactLengthRule, RollingConfig};
use granpile_hooks::LawConfig;

use crate::engine::EngineKind;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::progress::{Board, ProgressMode};
use crate::scenario::{parse, DEFAULT_ENGINE};

pub use config::{DepositionConfig, DischargeConfig, EquilibriumConfig, SurfaceConfig};
pub use deposit::{Deposition, DepositionEnd, DepositionOutcome, DepositionReport};
pub use discharge::{discharge, discharge_file, DischargeEnd, DischargeOutcome, DischargeResult};
pub use driver::Cancel;
pub use equilibrium::EquilibriumReport;
pub use fidelity::Fidelity;

/// How a protocol run (deposition, discharge) shows progress, records itself and is stopped.
#[derive(Clone, Debug, Default)]
pub struct ProtocolOptions {
    /// Progress on stderr ([`ProgressMode`]; default none).
    pub progress: ProgressMode,
    /// The board the display's terminal bar joins, when several runs show progress at once (the widths of
    /// one `discharge` run side by side); `None`: the bar is alone on stderr.
    pub board: Option<Board>,
    /// Where to write the final state (and intermediate ones, if the config asks for them).
    pub checkpoint: Option<PathBuf>,
    /// Stops the run before its next step once set (a deposition writes its checkpoint, resumable).
    pub cancel: Cancel,
    /// A frame series to feed every step ([`driver::Driver::frames`]); the caller finishes it.
    pub frames: Option<crate::io::frames::SharedFrames>,
}

/// A deposition scenario (`granpile deposit --scenario FILE`), `{"deposition": {...}, "laws": {...},
/// "engine": "native", "seed": 1}`: one pile by the dense rain, relaxed to equilibrium (MODEL §5.1, §5.3).
/// Not checked; [`DepositionScenario::new`] checks it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DepositionSpec {
    /// Free text, ignored by granpile. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The rain and the relaxation. Required (at least `length`).
    pub deposition: DepositionConfig,
    /// Contact laws (MODEL §3). Default: the paper's normal and tangential laws, no rolling resistance.
    #[serde(default)]
    pub laws: LawConfig,
    /// Engine: `native` or `rapier` (both give the same pile bit for bit). Default `native`, as for every
    /// command.
    #[serde(default = "default_engine")]
    pub engine: EngineKind,
    /// Seed of the rain's random generator (ChaCha8), a whole number ≥ 0. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Fidelity preset (MODEL §4.8): `fast`, `balanced` or `accurate`, laid under the fields given here (a
    /// field given explicitly wins). Default: none, which is `balanced`, the MODEL's defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fidelity: Option<Fidelity>,
}

fn default_engine() -> EngineKind {
    DEFAULT_ENGINE
}

impl DepositionSpec {
    /// The defaults of MODEL §5 for a model and length.
    pub fn preset(model: Model, length: f64, engine: EngineKind, seed: u64) -> Self {
        Self {
            description: None,
            deposition: DepositionConfig::new(length),
            laws: model.laws(),
            engine,
            seed,
            fidelity: None,
        }
    }

    /// This spec under a fidelity preset: the preset's values replace the fields it sets (used by the
    /// command line's `--fidelity` and by sweeps; a scenario file's own fields win over its `fidelity`
    /// instead, see [`DepositionScenario::from_json`]).
    pub fn with_fidelity(mut self, fidelity: Fidelity) -> Self {
        let d = &mut self.deposition;
        if fidelity == Fidelity::Balanced {
            d.dt_resolution = None;
        } else {
            d.dt = None;
            d.dt_resolution = Some(fidelity.dt_resolution());
        }
        d.equilibrium = EquilibriumConfig {
            check_every: d.equilibrium.check_every,
            ..fidelity.equilibrium()
        };
        self.fidelity = Some(fidelity);
        self
    }

    /// Checks every field, the time step against the laws' stability bounds included; the error names the
    /// field.
    pub fn validate(&self) -> Result<()> {
        self.deposition.validate()?;
        let laws = granpile_hooks::ContactLaws::compile(&self.laws)?;
        self.deposition.time_step(&laws).map(|_| ())
    }
}

/// A deposition scenario that passed [`DepositionSpec::validate`]; it reads as its spec (`Deref`). A checkpoint
/// stores it as its spec and is checked again when read back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "DepositionSpec", into = "DepositionSpec")]
pub struct DepositionScenario(DepositionSpec);

impl Deref for DepositionScenario {
    type Target = DepositionSpec;
    fn deref(&self) -> &DepositionSpec {
        &self.0
    }
}

impl TryFrom<DepositionSpec> for DepositionScenario {
    type Error = Error;
    fn try_from(spec: DepositionSpec) -> Result<Self> {
        Self::new(spec)
    }
}

impl From<DepositionScenario> for DepositionSpec {
    fn from(s: DepositionScenario) -> Self {
        s.0
    }
}

impl DepositionScenario {
    /// Checks `spec` ([`DepositionSpec::validate`]).
    pub fn new(spec: DepositionSpec) -> Result<Self> {
        spec.validate()?;
        Ok(Self(spec))
    }

    /// Reads, parses and checks a scenario file; the error's field starts with the file's path.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_json(&parse::read(path)?).map_err(|e| match e {
            Error::Input { field, message } => Error::Input {
                field: format!("{}: {field}", path.display()),
                message,
            },
            e => e,
        })
    }

    /// Parses and checks a scenario; the error names the field path, and the line and column of a JSON
    /// error ([`parse`]).
    pub fn from_json(text: &str) -> Result<Self> {
        let spec: DepositionSpec = parse::from_json(text)?;
        let Some(fidelity) = spec.fidelity else {
            return Self::new(spec);
        };
        // The preset lies under the file's own fields (MODEL §4.8).
        let user: serde_json::Value = parse::from_json(text)?;
        let mut merged = fidelity::under(fidelity.deposition_patch(), &user);
        // A dt given in the file replaces the preset's resolution, as any field given does.
        let given = |k: &str| user.get("deposition").and_then(|d| d.get(k)).is_some();
        if given("dt") && !given("dt_resolution") {
            if let Some(d) = merged.get_mut("deposition").and_then(|d| d.as_object_mut()) {
                d.remove("dt_resolution");
            }
        }
        let spec: DepositionSpec = serde_path_to_error::deserialize(merged).map_err(|e| {
            Error::input(
                e.path().to_string(),
                format!("{} (with the fidelity preset)", e.into_inner()),
            )
        })?;
        Self::new(spec)
    }

    /// [`DepositionSpec::preset`], checked.
    pub fn preset(model: Model, length: f64, engine: EngineKind, seed: u64) -> Result<Self> {
        Self::new(DepositionSpec::preset(model, length, engine, seed))
    }

    /// This scenario with `change` applied, checked again.
    pub fn edit(self, change: impl FnOnce(&mut DepositionSpec)) -> Result<Self> {
        let mut spec = self.0;
        change(&mut spec);
        Self::new(spec)
    }

    /// The spec, to change freely (then [`DepositionScenario::new`] checks it again).
    pub fn into_spec(self) -> DepositionSpec {
        self.0
    }
}

/// The three rolling-resistance models of the study (MODEL §3.3), spelt as `laws.rolling.model` in JSON:
/// `none`, `fixed`, `contact_length` (on the command line, in sweep files and in records alike;
/// `contact-length` is accepted too).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Model {
    /// `none`: no rolling resistance (the earlier study's model).
    None,
    /// `fixed`: l_c = 0.05 d for every contact.
    Fixed,
    /// `contact_length`: l_c read off each contact (the rule: overlap, l_c = δ, by default; MODEL §3.3).
    #[serde(alias = "contact-length")]
    #[value(name = "contact_length", alias = "contact-length")]
    ContactLength,
}

impl Model {
    /// All models.
    pub const ALL: [Model; 3] = [Model::None, Model::Fixed, Model::ContactLength];

    /// The name on the command line, in JSON and in records: `none`, `fixed`, `contact_length`.
    pub fn name(self) -> &'static str {
        match self {
            Model::None => "none",
            Model::Fixed => "fixed",
            Model::ContactLength => "contact_length",
        }
    }

    /// The paper's laws (k_n = 1000, e_n = 0.5, μ = 0.5) with this rolling model.
    pub fn laws(self) -> LawConfig {
        LawConfig {
            rolling: match self {
                Model::None => RollingConfig::None,
                Model::Fixed => RollingConfig::fixed(0.05, 0.0),
                Model::ContactLength => {
                    RollingConfig::contact_length(ContactLengthRule::default(), 0.0)
                }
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
            .find(|m| m.name() == s || m.name().replace('_', "-") == s)
            .ok_or_else(|| {
                Error::input(
                    "model",
                    format!("unknown model {s:?}; use none, fixed or contact_length"),
                )
            })
    }
}

/// The laws of a model given by name (`none`, `fixed`, `contact_length`; `contact-length` too).
pub fn laws_for_model(name: &str) -> Result<LawConfig> {
    Ok(name.parse::<Model>()?.laws())
}

/// Deposits a pile (MODEL §5.1) and relaxes it to equilibrium (§5.3); writes the final state to
/// `opts.checkpoint` if given.
pub fn deposit(
    cfg: &DepositionConfig,
    laws: &LawConfig,
    engine: EngineKind,
    seed: u64,
    opts: &ProtocolOptions,
) -> Result<DepositionOutcome> {
    deposit_scenario(
        &DepositionScenario::new(DepositionSpec {
            description: None,
            deposition: cfg.clone(),
            laws: laws.clone(),
            engine,
            seed,
            fidelity: None,
        })?,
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
