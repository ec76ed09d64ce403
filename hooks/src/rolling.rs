//! Rolling resistance after Jiang, Yu & Harris (2005), as simplified by the paper (MODEL §3.3).
//!
//! δ_r = Σ (ω_i − ω_j) dt over the life of the contact; τ_rr = −k_r δ_r capped at μ_r f_el, with k_r = k_n l_c²
//! and μ_r = μ l_c. The moment on j is −τ_rr (equal and opposite: a granpile choice, MODEL §3.3). l_c is either fixed or follows
//! the contact through a pluggable [`ContactLengthRule`].

use serde::{Deserialize, Serialize};

use crate::error::LawError;
use crate::geometry::ContactGeometry;
use crate::real::Real;

/// Scenario section `laws.rolling`, chosen by `model`: `none` (default), `fixed` or `contact_length`
/// (`contact-length` is accepted too). Rolling resistance needs friction (μ > 0): its cap is μ l_c f_el.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum RollingConfig {
    /// `none`: no rolling resistance (the earlier study's model): no history, no work.
    #[default]
    None,
    /// `fixed`: the same contact length l_c for every contact at every time.
    Fixed {
        /// Contact length l_c, in d; in (0, 1]. Default 0.05 (the paper's).
        #[serde(default = "default_l_c")]
        l_c: f64,
        /// Rolling damping γ_r: torque −γ_r (ω_i − ω_j), in m_max g d sqrt(d/g); finite, ≥ 0. Default 0 (off,
        /// as in the paper).
        #[serde(default)]
        gamma_r: f64,
    },
    /// `contact_length`: l_c follows the contact geometry, read by `rule`.
    #[serde(alias = "contact-length")]
    ContactLength {
        /// How l_c is read off the contact: `chord` or `overlap`. Default `chord`.
        #[serde(default)]
        rule: ContactLengthRule,
        /// Rolling damping γ_r: torque −γ_r (ω_i − ω_j), in m_max g d sqrt(d/g); finite, ≥ 0. Default 0 (off,
        /// as in the paper).
        #[serde(default)]
        gamma_r: f64,
    },
}

fn default_l_c() -> f64 {
    0.05
}

/// How a contact-length dependent rolling law measures l_c: `chord` (default) or `overlap`.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ContactLengthRule {
    /// `chord`: the geometric chord of the two overlapping circles (the default: the paper's figure spreads
    /// the force over the overlap segment).
    #[default]
    Chord,
    /// `overlap`: the overlap depth, l_c = δ (the second reading, for comparison).
    Overlap,
}

impl ContactLengthRule {
    /// l_c of a contact under this rule.
    #[inline(always)]
    pub fn length<F: Real>(self, g: &ContactGeometry<F>) -> F {
        match self {
            ContactLengthRule::Chord => g.chord(),
            ContactLengthRule::Overlap => g.overlap,
        }
    }

    /// l_c at overlap δ between equal disks of radius r (used for the stability bound).
    pub fn length_at(self, r: f64, overlap: f64) -> f64 {
        let g = ContactGeometry::from_separation([2.0 * r - overlap, 0.0], r, r)
            .expect("overlap > 0 gives a contact");
        self.length(&g)
    }
}

/// How the compiled law obtains l_c.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactLength<F> {
    /// Fixed l_c, with k_r and μ_r precomputed.
    Fixed {
        /// k_r = k_n l_c².
        k_r: F,
        /// μ_r = μ l_c.
        mu_r: F,
    },
    /// l_c from the contact geometry at every evaluation.
    Rule(ContactLengthRule),
}

/// Validated rolling parameters: (length model, γ_r), or `None` when there is no rolling resistance.
pub(crate) fn resolve(
    cfg: &RollingConfig,
    k_n: f64,
    mu: Option<f64>,
) -> Result<Option<(ContactLength<f64>, f64)>, LawError> {
    let gamma_r = match *cfg {
        RollingConfig::None => return Ok(None),
        RollingConfig::Fixed { gamma_r, .. } | RollingConfig::ContactLength { gamma_r, .. } => {
            gamma_r
        }
    };
    if !(gamma_r.is_finite() && gamma_r >= 0.0) {
        return Err(LawError::new(
            "laws.rolling.gamma_r",
            format!("must be a finite number ≥ 0, got {gamma_r}"),
        ));
    }
    let Some(mu) = mu else {
        return Err(LawError::new(
            "laws.rolling",
            "rolling resistance needs friction: μ_r = μ l_c is zero without a tangential law with μ > 0; \
             set laws.tangential to cundall_strack with mu > 0, or laws.rolling to none"
                .to_string(),
        ));
    };
    let length = match *cfg {
        RollingConfig::Fixed { l_c, .. } => {
            if !(l_c.is_finite() && l_c > 0.0 && l_c <= 1.0) {
                return Err(LawError::new(
                    "laws.rolling.l_c",
                    format!("must be in (0, 1] d, got {l_c}"),
                ));
            }
            ContactLength::Fixed {
                k_r: k_n * l_c * l_c,
                mu_r: mu * l_c,
            }
        }
        RollingConfig::ContactLength { rule, .. } => ContactLength::Rule(rule),
        RollingConfig::None => unreachable!("handled above"),
    };
    Ok(Some((length, gamma_r)))
}
