//! Tangential law: Cundall–Strack spring with a Coulomb cap (MODEL §3.2).
//!
//! ξ accumulates v_t dt over the life of the contact; f_t* = −k_t ξ − γ_t v_t; |f_t| ≤ μ f_n.
//! Defaults (granpile choices, MODEL §3.2): k_t = k_n / 2 and γ_t = γ_n. A `none` tangential law makes the scene frictionless
//! and stores no tangential history.

use serde::{Deserialize, Serialize};

use crate::error::LawError;

/// Scenario section `laws.tangential`, chosen by `model`: `cundall_strack` (default) or `none`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum TangentialConfig {
    /// `none`: frictionless contacts, no tangential force, no history.
    None,
    /// `cundall_strack`: a tangential spring-dashpot on the accumulated slip, capped at μ f_n (MODEL §3.2).
    CundallStrack {
        /// Coulomb friction coefficient μ, dimensionless, finite, ≥ 0. Default 0.5 (the paper's).
        #[serde(default = "default_mu")]
        mu: f64,
        /// Tangential stiffness k_t, in m_max g / d; finite, > 0. Default k_n / 2.
        #[serde(default)]
        k_t: Option<f64>,
        /// Tangential damping as a fraction of the normal one, γ_t = ratio · γ_n; dimensionless, finite, ≥ 0.
        /// Default 1.
        #[serde(default = "default_gamma_ratio")]
        gamma_t_ratio: f64,
    },
}

fn default_mu() -> f64 {
    0.5
}
fn default_gamma_ratio() -> f64 {
    1.0
}

impl Default for TangentialConfig {
    fn default() -> Self {
        TangentialConfig::CundallStrack {
            mu: default_mu(),
            k_t: None,
            gamma_t_ratio: default_gamma_ratio(),
        }
    }
}

/// Validated tangential parameters: (μ, k_t, γ_t/γ_n), or `None` when frictionless.
pub(crate) fn resolve(
    cfg: &TangentialConfig,
    k_n: f64,
) -> Result<Option<(f64, f64, f64)>, LawError> {
    match *cfg {
        TangentialConfig::None => Ok(None),
        TangentialConfig::CundallStrack {
            mu,
            k_t,
            gamma_t_ratio,
        } => {
            if !(mu.is_finite() && mu >= 0.0) {
                return Err(LawError::new(
                    "laws.tangential.mu",
                    format!("must be a finite number ≥ 0, got {mu} (use model \"none\" for frictionless)"),
                ));
            }
            let k_t = k_t.unwrap_or(0.5 * k_n);
            if !(k_t.is_finite() && k_t > 0.0) {
                return Err(LawError::new(
                    "laws.tangential.k_t",
                    format!("must be a finite number > 0, got {k_t}"),
                ));
            }
            if !(gamma_t_ratio.is_finite() && gamma_t_ratio >= 0.0) {
                return Err(LawError::new(
                    "laws.tangential.gamma_t_ratio",
                    format!("must be a finite number ≥ 0, got {gamma_t_ratio}"),
                ));
            }
            if mu == 0.0 {
                // A zero cap is a frictionless contact: store no history for it.
                return Ok(None);
            }
            Ok(Some((mu, k_t, gamma_t_ratio)))
        }
    }
}
