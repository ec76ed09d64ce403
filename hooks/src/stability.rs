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

use serde::Serialize;

use crate::law::ContactLaws;
use crate::real::Real;
use crate::rolling::ContactLength;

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
            let w = (k_r * inv_i).sqrt();
            out.push(ModeBound {
                mode: "rolling",
                omega: w,
                dt_max: 2.0 / w,
            });
        }
        out
    }

    /// The default time step: π/ω of the fastest mode over 50 (MODEL §4: t_c(min)/50 or smaller).
    pub fn default_dt(&self, g: &GrainExtremes) -> f64 {
        self.dt_for_resolution(g, DEFAULT_STEPS_PER_HALF_PERIOD)
    }

    /// The time step that resolves the half period π/ω of the fastest mode by `steps` steps (MODEL §4.6;
    /// `deposition.dt_resolution`, the fidelity presets). `steps` = 50 is [`Self::default_dt`].
    pub fn dt_for_resolution(&self, g: &GrainExtremes, steps: f64) -> f64 {
        self.stability_bounds(g)
            .iter()
            .map(|b| std::f64::consts::PI / b.omega / steps)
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
