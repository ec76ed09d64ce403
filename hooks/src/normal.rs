//! Normal law: linear spring-dashpot, never attractive (MODEL §3.1).
//!
//! f_el = k_n δ and f_n = max(0, k_n δ − γ_n v_n), with γ_n = 2 ζ sqrt(m_eff k_n). Because the force is clipped
//! at zero the restitution coefficient is the Schwager–Pöschel expression, not the textbook exp(−πζ/sqrt(1−ζ²));
//! ζ is therefore found from a target e_n by inverting the clipped expression numerically.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::error::LawError;

/// Scenario section `laws.normal`: f_n = max(0, k_n δ − γ_n v_n), never attractive (MODEL §3.1). Give `e_n` or
/// `zeta`, not both.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NormalConfig {
    /// Spring stiffness k_n, in m_max g / d; finite, > 0. Default 1000 (the paper's).
    #[serde(default = "default_k_n")]
    pub k_n: f64,
    /// Target normal restitution coefficient e_n, dimensionless, in (exp(−2) ≈ 0.1353, 1] (the underdamped
    /// clipped law). Default 0.5 when neither `e_n` nor `zeta` is given.
    #[serde(default)]
    pub e_n: Option<f64>,
    /// Damping ratio ζ = γ_n / (2 sqrt(m_eff k_n)), dimensionless, in [0, 1); an alternative to `e_n`. Default:
    /// none (from e_n).
    #[serde(default)]
    pub zeta: Option<f64>,
}

fn default_k_n() -> f64 {
    1000.0
}

/// Default restitution when a scenario gives neither `e_n` nor `zeta` (MODEL §3.1 choice).
pub const DEFAULT_RESTITUTION: f64 = 0.5;

impl Default for NormalConfig {
    fn default() -> Self {
        Self {
            k_n: default_k_n(),
            e_n: None,
            zeta: None,
        }
    }
}

impl NormalConfig {
    /// The damping ratio ζ this section asks for, validated.
    pub fn damping_ratio(&self) -> Result<f64, LawError> {
        if !(self.k_n.is_finite() && self.k_n > 0.0) {
            return Err(LawError::new(
                "laws.normal.k_n",
                format!("must be a finite number > 0, got {}", self.k_n),
            ));
        }
        match (self.e_n, self.zeta) {
            (Some(_), Some(_)) => Err(LawError::new(
                "laws.normal",
                "give either `e_n` or `zeta`, not both".to_string(),
            )),
            (None, Some(z)) => {
                if z.is_finite() && (0.0..ZETA_MAX).contains(&z) {
                    Ok(z)
                } else {
                    Err(LawError::new(
                        "laws.normal.zeta",
                        format!("must be in [0, 1) (underdamped), got {z}"),
                    ))
                }
            }
            (e, None) => {
                let e = e.unwrap_or(DEFAULT_RESTITUTION);
                let e_min = min_restitution();
                if e.is_finite() && e > e_min && e <= 1.0 {
                    Ok(zeta_for_restitution(e))
                } else {
                    Err(LawError::new(
                        "laws.normal.e_n",
                        format!(
                            "must be in ({e_min:.4}, 1] (the underdamped clipped law), got {e}"
                        ),
                    ))
                }
            }
        }
    }
}

/// Supremum of the damping ratios handled: the underdamped range ζ < 1. Written with `atan2`, the
/// Schwager–Pöschel phase below covers both of their underdamped branches (ζ < 1/√2 and 1/√2 ≤ ζ < 1).
pub const ZETA_MAX: f64 = 1.0;

/// Smallest restitution the underdamped clipped law reaches (ζ → 1): e → exp(−2).
pub fn min_restitution() -> f64 {
    clipped_restitution(ZETA_MAX - 1e-9)
}

/// Phase ω t_c at which the clipped force vanishes: π − atan(2ζ sqrt(1−ζ²) / (1−2ζ²)), the angle taken in
/// (π/2, π] past ζ = 1/√2.
fn end_phase(zeta: f64) -> f64 {
    let s = (1.0 - zeta * zeta).sqrt();
    PI - (2.0 * zeta * s).atan2(1.0 - 2.0 * zeta * zeta)
}

/// Restitution coefficient of the clipped linear spring-dashpot (Schwager–Pöschel, MODEL §3.1):
/// e = exp[−(ζ/sqrt(1−ζ²)) (π − atan(2ζ sqrt(1−ζ²)/(1−2ζ²)))].
pub fn clipped_restitution(zeta: f64) -> f64 {
    let s = (1.0 - zeta * zeta).sqrt();
    (-(zeta / s) * end_phase(zeta)).exp()
}

/// Duration of a clipped spring-dashpot contact: the time from touching to the force vanishing,
/// t = (π − atan(2ζ sqrt(1−ζ²)/(1−2ζ²))) / (ω0 sqrt(1−ζ²)) with ω0 = sqrt(k_n / m_eff).
pub fn clipped_contact_duration(zeta: f64, k_n: f64, m_eff: f64) -> f64 {
    let omega0 = (k_n / m_eff).sqrt();
    end_phase(zeta) / (omega0 * (1.0 - zeta * zeta).sqrt())
}

/// Undamped contact duration t_c = π sqrt(m_eff / k_n).
pub fn undamped_contact_duration(k_n: f64, m_eff: f64) -> f64 {
    PI * (m_eff / k_n).sqrt()
}

/// The ζ whose clipped restitution is `e` (bisection: the clipped restitution falls monotonically in ζ).
pub fn zeta_for_restitution(e: f64) -> f64 {
    if e >= 1.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, ZETA_MAX - 1e-12);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if clipped_restitution(mid) > e {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-16 {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Normal force kernel: (elastic part k_n δ, clipped total max(0, k_n δ − γ v_n)).
/// `damping_weight` scales the dashpot term (1 except on a contact's first step, see `law::onset`).
#[inline(always)]
pub fn spring_dashpot<F: crate::real::Real>(
    k_n: F,
    gamma_n: F,
    overlap: F,
    v_n: F,
    damping_weight: F,
) -> (F, F) {
    let f_el = k_n * overlap;
    let f_n = (f_el - damping_weight * gamma_n * v_n).max(F::zero());
    (f_el, f_n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undamped_limit_is_elastic() {
        assert_eq!(clipped_restitution(0.0), 1.0);
        assert!(
            (clipped_contact_duration(0.0, 1000.0, 0.5) - undamped_contact_duration(1000.0, 0.5))
                .abs()
                < 1e-15
        );
    }

    #[test]
    fn clipped_law_restitutes_more_than_the_unclipped_one() {
        // The clipped force ends the contact before the unclipped law would pull the grains back together.
        for z in [0.05, 0.2, 0.5] {
            let unclipped = (-PI * z / (1.0 - z * z).sqrt()).exp();
            assert!(clipped_restitution(z) > unclipped);
        }
    }

    #[test]
    fn inversion_round_trips() {
        for e in [0.15, 0.3, 0.5, 0.9, 0.999] {
            let z = zeta_for_restitution(e);
            assert!(
                (clipped_restitution(z) - e).abs() < 1e-12,
                "e = {e}, ζ = {z}"
            );
        }
    }

    #[test]
    fn bad_sections_name_their_field() {
        let both = NormalConfig {
            e_n: Some(0.5),
            zeta: Some(0.1),
            ..Default::default()
        };
        assert_eq!(both.damping_ratio().unwrap_err().field, "laws.normal");
        let e = NormalConfig {
            e_n: Some(1.5),
            ..Default::default()
        };
        assert_eq!(e.damping_ratio().unwrap_err().field, "laws.normal.e_n");
        let k = NormalConfig {
            k_n: -1.0,
            ..Default::default()
        };
        assert_eq!(k.damping_ratio().unwrap_err().field, "laws.normal.k_n");
    }
}
