//! Stability bounds of the explicit integrator for every active mode (MODEL §4), and the default time step.
//!
//! Velocity Verlet is stable for an oscillator of angular frequency ω while ω dt < 2. The modes:
//! - normal: ω0² = k_n / m_eff; with damping ratio ζ the bound tightens to ω0 dt < 2 (sqrt(1 + ζ²) − ζ)
//!   (central difference with a dashpot);
//! - tangential: ω_t² = 3 k_t (1/m_i + 1/m_j) (the factor 3 = 1 + m a²/I for a disk);
//! - rolling: ω_r² = k_r (1/I_i + 1/I_j).
//!
//! Each is evaluated at its worst pair: the two lightest grains (or the lightest against a fixed grain if
//! there is only one free grain). The default dt resolves the half period π/ω of the fastest mode with
//! 50 steps, which for the normal mode is MODEL §4.6's t_c(min)/50.
//!
//! With `laws.rolling.displacement = rolling_velocity` a pair's k_r is scaled by s² = (R_eff/R_ref)², which
//! grows with both radii: the bound takes R_eff = r_max/2 for two free grains (with 2/I_min) and, if contacts
//! with fixed grains carry rolling resistance, R_eff = r_max R_f/(r_max + R_f) with the largest fixed radius R_f
//! (with 1/I_min), and keeps the larger. With `laws.rolling.substrate = false` a single free grain has no
//! rolling mode.

use serde::Serialize;

use crate::law::ContactLaws;
use crate::real::Real;
use crate::rolling::{ContactLength, RollingDisplacement};

/// The extremes of the grain population the bounds need.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GrainExtremes {
    /// Lightest free mass.
    pub m_min: f64,
    /// Smallest free moment of inertia.
    pub i_min: f64,
    /// Largest free radius (for the contact-length rolling stiffness).
    pub r_max: f64,
    /// Whether two free grains can touch (false for a single free grain).
    pub free_pairs: bool,
    /// Largest fixed radius (0 without fixed grains), for the rolling stiffness of `rolling_velocity`
    /// against a fixed grain.
    pub r_fixed_max: f64,
    /// Overlap (in d) at which a contact-length rolling stiffness is evaluated for its bound.
    pub overlap_for_bound: f64,
}

/// One mode's bound.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModeBound {
    /// `normal`, `tangential` or `rolling`.
    pub mode: &'static str,
    /// Angular frequency of the worst pair.
    pub omega: f64,
    /// Largest stable time step.
    pub dt_max: f64,
}

/// Steps per half period in the default time step.
pub const DEFAULT_STEPS_PER_HALF_PERIOD: f64 = 50.0;

impl<F: Real> ContactLaws<F> {
    /// Bounds of every active mode for grains with these extremes.
    pub fn stability_bounds(&self, g: &GrainExtremes) -> Vec<ModeBound> {
        let s = self.summary();
        let pair_inv = |inv: f64| if g.free_pairs { 2.0 * inv } else { inv };
        let inv_m = pair_inv(1.0 / g.m_min);
        let inv_i = pair_inv(1.0 / g.i_min);
        let mut out = Vec::new();
        let omega0 = (s.k_n * inv_m).sqrt();
        let z = s.zeta;
        out.push(ModeBound {
            mode: "normal",
            omega: omega0,
            dt_max: 2.0 * ((1.0 + z * z).sqrt() - z) / omega0,
        });
        if let Some(k_t) = s.k_t {
            let w = (3.0 * k_t * inv_m).sqrt();
            out.push(ModeBound {
                mode: "tangential",
                omega: w,
                dt_max: 2.0 / w,
            });
        }
        if let Some(length) = self.rolling_length() {
            let k_r: f64 = match length {
                ContactLength::Fixed { k_r, .. } => k_r.to_f64(),
                ContactLength::Rule(rule) => {
                    let l = rule.length_at(g.r_max, g.overlap_for_bound);
                    s.k_n * l * l
                }
            };
            let displacement = s.rolling_displacement.unwrap_or_default();
            let substrate = s.rolling_substrate.unwrap_or(true);
            // s² (1/I_i + 1/I_j) of the worst pair with rolling resistance, or None if no pair has any.
            let factor = match displacement {
                // s = 1: the worst pair is the lightest one, free–free or (a single free grain) free–fixed.
                RollingDisplacement::Spin => (substrate || g.free_pairs).then_some(inv_i),
                RollingDisplacement::RollingVelocity => {
                    // With two free grains inv_i = 2/I_min; s = 1 for two d grains keeps the spin bound.
                    let free_free = g.free_pairs.then(|| {
                        let s = displacement.scale(g.r_max, g.r_max);
                        s * s * inv_i
                    });
                    let free_fixed = (substrate && g.r_fixed_max > 0.0).then(|| {
                        let s = displacement.scale(g.r_max, g.r_fixed_max);
                        s * s * (1.0 / g.i_min)
                    });
                    free_free.into_iter().chain(free_fixed).reduce(f64::max)
                }
            };
            if let Some(factor) = factor {
                let w = (k_r * factor).sqrt();
                out.push(ModeBound {
                    mode: "rolling",
                    omega: w,
                    dt_max: 2.0 / w,
                });
            }
        }
        out
    }

    /// The default time step: π/ω of the fastest mode over 50 (MODEL §4: t_c(min)/50 or smaller).
    pub fn default_dt(&self, g: &GrainExtremes) -> f64 {
        self.stability_bounds(g)
            .iter()
            .map(|b| std::f64::consts::PI / b.omega / DEFAULT_STEPS_PER_HALF_PERIOD)
            .fold(f64::INFINITY, f64::min)
    }

    /// The first bound `dt` violates, if any.
    pub fn check_dt(&self, dt: f64, g: &GrainExtremes) -> Result<(), ModeBound> {
        match self
            .stability_bounds(g)
            .into_iter()
            .find(|b| dt >= b.dt_max)
        {
            Some(b) => Err(b),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::LawConfig;
    use crate::rolling::{RollingConfig, REFERENCE_RADIUS};

    fn rolling_bound(rolling: RollingConfig, g: &GrainExtremes) -> Option<f64> {
        let laws = ContactLaws::compile(&LawConfig {
            rolling,
            ..Default::default()
        })
        .unwrap();
        laws.stability_bounds(g)
            .into_iter()
            .find(|b| b.mode == "rolling")
            .map(|b| b.omega)
    }

    /// ω_r² = k_r s² (1/I_i + 1/I_j) of one pair of radii `r_i`, `r_j` (inertia m R²/2, m = (2R)²), j fixed
    /// if `fixed`.
    fn pair_omega(k_r: f64, s: f64, r_i: f64, r_j: f64, fixed: bool) -> f64 {
        let inertia = |r: f64| 4.0 * r * r * r * r / 2.0;
        let inv_j = if fixed { 0.0 } else { 1.0 / inertia(r_j) };
        (k_r * s * s * (1.0 / inertia(r_i) + inv_j)).sqrt()
    }

    /// The rolling-velocity bound covers every pair of the population (free–free and against any fixed
    /// grain), `substrate = false` drops the fixed pairs, and the default (spin, substrate) is unchanged.
    #[test]
    fn rolling_bounds_cover_every_pair_of_each_option() {
        let (r_min, r_max): (f64, f64) = (0.475, 0.525);
        let i_min = 4.0 * r_min.powi(4) / 2.0;
        let g = GrainExtremes {
            m_min: 4.0 * r_min * r_min,
            i_min,
            r_max,
            free_pairs: true,
            r_fixed_max: 1e9,
            overlap_for_bound: 0.05,
        };
        let single = GrainExtremes {
            free_pairs: false,
            ..g
        };
        let k_r = 2.5;
        let fixed = RollingConfig::fixed(0.05, 0.0);
        let velocity = fixed
            .clone()
            .with_displacement(crate::rolling::RollingDisplacement::RollingVelocity);
        assert_eq!(
            rolling_bound(fixed.clone(), &g),
            Some((k_r * 2.0 / i_min).sqrt())
        );
        assert_eq!(
            rolling_bound(fixed.clone(), &single),
            Some((k_r / i_min).sqrt())
        );
        assert_eq!(
            rolling_bound(fixed.clone().with_substrate(false), &single),
            None
        );
        assert_eq!(
            rolling_bound(fixed.clone().with_substrate(false), &g),
            rolling_bound(fixed, &g)
        );
        let scale = |a: f64, b: f64| a * b / (a + b) / REFERENCE_RADIUS;
        let w = rolling_bound(velocity.clone(), &g).unwrap();
        let w_free = rolling_bound(velocity.clone().with_substrate(false), &g).unwrap();
        assert!(rolling_bound(velocity.clone().with_substrate(false), &single).is_none());
        for r_i in [r_min, 0.5, r_max] {
            for r_j in [r_min, 0.5, r_max] {
                let pair = pair_omega(k_r, scale(r_i, r_j), r_i, r_j, false);
                assert!(
                    pair <= w_free && pair <= w,
                    "{r_i}/{r_j}: {pair} > {w_free}"
                );
            }
            for r_f in [0.05, 0.5, 1e5] {
                let pair = pair_omega(k_r, scale(r_i, r_f), r_i, r_f, true);
                assert!(pair <= w, "{r_i} on {r_f}: {pair} > {w}");
            }
        }
        // The bound is tight for a free grain against a flat fixed grain.
        let flat = pair_omega(k_r, scale(r_min, 1e9), r_min, 1e9, true);
        assert!(flat / w > 0.85, "{flat} vs {w}");
        // Against 0.1 d substrate disks only, the free pairs bind; a pair of d grains has the spin bound.
        let substrate = GrainExtremes {
            r_fixed_max: 0.05,
            ..g
        };
        assert_eq!(rolling_bound(velocity.clone(), &substrate), Some(w_free));
        let unit = GrainExtremes {
            i_min: 0.125,
            r_max: 0.5,
            ..substrate
        };
        let fixed = RollingConfig::fixed(0.05, 0.0);
        assert_eq!(rolling_bound(velocity, &unit), rolling_bound(fixed, &unit));
    }
}
