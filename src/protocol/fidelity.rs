//! Fidelity presets (MODEL §4.8): named settings of the two knobs that buy the most speed for the least error
//! in the protocol, the time-step resolution and the equilibrium thresholds, measured by `granpile tradeoff`
//! (docs/TRADEOFF.md).
//!
//! A preset is a set of defaults, not a mode: it is applied as a JSON merge patch *under* the user's own
//! settings, so a field given explicitly (`deposition.dt`, one equilibrium threshold) wins over the preset.
//! `balanced` is the MODEL's defaults exactly, so choosing it changes no bit.

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::protocol::EquilibriumConfig;

/// `fidelity` (scenario field, sweep field, `--fidelity`): `fast`, `balanced` (default) or `accurate`.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Fidelity {
    /// Half the steps per contact period (dt_resolution 25) and equilibrium thresholds ×10.
    Fast,
    /// The MODEL's defaults: dt_resolution 50, the MODEL §5.3 thresholds.
    #[default]
    Balanced,
    /// Twice the steps per contact period (dt_resolution 100) and equilibrium thresholds ÷10.
    Accurate,
}

impl Fidelity {
    /// Every preset, fastest first.
    pub const ALL: [Fidelity; 3] = [Fidelity::Fast, Fidelity::Balanced, Fidelity::Accurate];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Fidelity::Fast => "fast",
            Fidelity::Balanced => "balanced",
            Fidelity::Accurate => "accurate",
        }
    }

    /// Steps per half period of the fastest contact mode (`deposition.dt_resolution`, MODEL §4.6).
    pub fn dt_resolution(self) -> f64 {
        match self {
            Fidelity::Fast => 25.0,
            Fidelity::Balanced => 50.0,
            Fidelity::Accurate => 100.0,
        }
    }

    /// Factor on every equilibrium threshold of MODEL §5.3 (deposition and discharge).
    pub fn equilibrium_factor(self) -> f64 {
        match self {
            Fidelity::Fast => 10.0,
            Fidelity::Balanced => 1.0,
            Fidelity::Accurate => 0.1,
        }
    }

    /// The equilibrium thresholds of this preset (the MODEL's scaled; the check cadence unchanged).
    pub fn equilibrium(self) -> EquilibriumConfig {
        let f = self.equilibrium_factor();
        let d = EquilibriumConfig::default();
        EquilibriumConfig {
            check_every: d.check_every,
            kinetic_energy: d.kinetic_energy * f,
            force: d.force * f,
            torque: d.torque * f,
            substrate_vertical: d.substrate_vertical * f,
            substrate_horizontal: d.substrate_horizontal * f,
        }
    }

    /// The merge patch this preset lays under a deposition scenario (`{"deposition": {...}}`); empty for
    /// `balanced`.
    pub fn deposition_patch(self) -> Value {
        if self == Fidelity::Balanced {
            return json!({});
        }
        json!({
            "deposition": {
                "dt_resolution": self.dt_resolution(),
                "equilibrium": self.equilibrium(),
            }
        })
    }

    /// The merge patch this preset lays under the discharge settings (`{"equilibrium": {...}}`); empty for
    /// `balanced`. A discharge keeps its pile's time step.
    pub fn discharge_patch(self) -> Value {
        if self == Fidelity::Balanced {
            return json!({});
        }
        json!({ "equilibrium": self.equilibrium() })
    }
}

/// `user` laid over `base` (RFC 7386 merge patch): `user`'s fields win.
pub fn under(base: Value, user: &Value) -> Value {
    let mut out = base;
    json_patch::merge(&mut out, user);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_is_the_model_defaults_and_adds_nothing() {
        assert_eq!(Fidelity::default(), Fidelity::Balanced);
        assert_eq!(Fidelity::Balanced.deposition_patch(), json!({}));
        assert_eq!(Fidelity::Balanced.discharge_patch(), json!({}));
        assert_eq!(
            Fidelity::Balanced.equilibrium(),
            EquilibriumConfig::default()
        );
        assert_eq!(
            Fidelity::Balanced.dt_resolution(),
            granpile_hooks::stability::DEFAULT_STEPS_PER_HALF_PERIOD
        );
    }

    #[test]
    fn a_users_field_wins_over_the_preset() {
        let user = json!({"deposition": {"length": 25, "equilibrium": {"force": 5e-4}}});
        let merged = under(Fidelity::Accurate.deposition_patch(), &user);
        let eq = &merged["deposition"]["equilibrium"];
        assert_eq!(eq["force"], json!(5e-4));
        assert_eq!(eq["torque"], json!(1e-5));
        assert_eq!(merged["deposition"]["dt_resolution"], json!(100.0));
        assert_eq!(merged["deposition"]["length"], json!(25));
    }
}
