//! Stability bounds of the explicit integrator for every active mode (MODEL §4.6), and the default time step.
//!
//! Each mode is a linear oscillator of angular frequency ω and damping ratio ζ. Velocity Verlet with the
//! dashpot driven by the *predicted* velocity v* = v(t − dt/2) + (dt/2) a(t − dt) (MODEL §4.2) steps it
//! stably while ω dt < g(ζ), [`damped_limit`]: g(0) = 2 (leapfrog), g(0.2553) = 1.2245 (the default e_n = 0.5),
//! g(0.625) = 0.702 (the default tangential damping). g comes from the scheme's own amplification matrix (Jury
//! test), not from the central-difference formula 2 (sqrt(1 + ζ²) − ζ), which is 27% too optimistic at
//! ζ = 0.2553 and 58% at ζ = 0.625 for this scheme (both measured on a grain resting on a flat, `tests/extremes.rs`).
//! The modes:
//! - normal: ω0² = k_n (1/m_i + 1/m_j), ζ as set by e_n (or `zeta`);
//! - tangential: ω_t² = 3 k_t (1/m_i + 1/m_j) (the factor 3 = 1 + m a²/I for a disk), ζ_t = γ_t/(2 sqrt(k_t
//!   m_t)) with m_t = m_eff/3, which is (γ_t/γ_n) ζ sqrt(3 k_n/k_t) (0.625 with the defaults);
//! - rolling: ω_r² = k_r (1/I_i + 1/I_j), ζ_r = γ_r ω_r/(2 k_r). A single free grain on a fixed one has its
//!   tangential and rolling springs on one rotation: their coupled mode, the larger eigenvalue of
//!   [[k_t/m, −k_t a/m], [−k_t a/I, (k_t a² + k_r)/I]], is faster than either (by 26% at l_c = 0.5 d), and the
//!   rolling bound is that mode's, with the larger of ζ_t and ζ_r. Between two equal free grains the two springs
//!   act on independent combinations (u with θ_i + θ_j, and θ_i − θ_j) and do not couple.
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
            dt_max: damped_limit(z) / omega0,
        });
        let mut zeta_t = 0.0;
        if let Some(k_t) = s.k_t {
            let w = (3.0 * k_t * inv_m).sqrt();
            zeta_t = s.gamma_t_ratio.unwrap_or(1.0) * z * (3.0 * s.k_n / k_t).sqrt();
            out.push(ModeBound {
                mode: "tangential",
                omega: w,
                dt_max: damped_limit(zeta_t) / w,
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
                let w_r = (k_r * factor).sqrt();
                // γ_r scales as k_r does (s² under rolling_velocity), so ζ_r = γ_r ω_r / (2 k_r) either way.
                let zeta_r = if k_r > 0.0 {
                    s.gamma_r * w_r / (2.0 * k_r)
                } else {
                    0.0
                };
                let (w, zeta) = match (g.free_pairs, s.k_t) {
                    // One free grain on a fixed one: the rolling and tangential springs turn one rotation.
                    (false, Some(k_t)) => {
                        let (m, i) = (g.m_min, g.i_min);
                        // The pair's own rolling stiffness (s² k_r under rolling_velocity; factor = s²/I).
                        let k_r = k_r * factor * i;
                        let a2 = 2.0 * i / m; // a = R for a disk, I = m R²/2
                        let (p, q) = (k_t / m, (k_t * a2 + k_r) / i);
                        let off = k_t * k_t * a2 / (m * i);
                        let lambda = 0.5 * (p + q + ((p - q) * (p - q) + 4.0 * off).sqrt());
                        (lambda.sqrt(), zeta_r.max(zeta_t))
                    }
                    _ => (w_r, zeta_r),
                };
                out.push(ModeBound {
                    mode: "rolling",
                    omega: w,
                    dt_max: damped_limit(zeta) / w,
                });
            }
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

    /// The tightest bound `dt` violates, if any (so that a dt below it passes every mode).
    pub fn check_dt(&self, dt: f64, g: &GrainExtremes) -> Result<(), ModeBound> {
        match self
            .stability_bounds(g)
            .into_iter()
            .filter(|b| dt >= b.dt_max)
            .min_by(|a, b| a.dt_max.total_cmp(&b.dt_max))
        {
            Some(b) => Err(b),
            None => Ok(()),
        }
    }
}

/// The largest ω dt at which velocity Verlet with a predicted-velocity dashpot (MODEL §4.2) steps an
/// oscillator of damping ratio `zeta` stably: 2 at ζ = 0, falling with ζ (module docs). The scheme's state
/// (x_n, v_{n−1/2}, a_{n−1}) advances by a 3×3 matrix; its spectral radius stays below 1 while ω dt is below
/// this limit (Jury's test on the characteristic polynomial, then bisection to 1e-12).
pub fn damped_limit(zeta: f64) -> f64 {
    // Undamped (or a NaN ζ, which no compiled law has): the leapfrog's 2.
    if zeta.is_nan() || zeta <= 0.0 {
        return 2.0;
    }
    let stable = |h: f64| {
        let c = 2.0 * zeta;
        // Rows x_{n+1}, v_{n+1/2}, a_n of the step, with ω = 1 and h = ω dt.
        let a = [
            [1.0 - h * h, h * (1.0 - c * h), -0.5 * c * h * h * h],
            [-h, 1.0 - c * h, -0.5 * c * h * h],
            [-1.0, -c, -0.5 * c * h],
        ];
        let tr = a[0][0] + a[1][1] + a[2][2];
        let minors = a[0][0] * a[1][1] - a[0][1] * a[1][0] + a[0][0] * a[2][2] - a[0][2] * a[2][0]
            + a[1][1] * a[2][2]
            - a[1][2] * a[2][1];
        let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
        // λ³ + a2 λ² + a1 λ + a0: every root inside the unit circle (Jury, n = 3).
        let (a2, a1, a0) = (-tr, minors, -det);
        let p = |l: f64| ((l + a2) * l + a1) * l + a0;
        p(1.0) > 0.0
            && -p(-1.0) > 0.0
            && a0.abs() < 1.0
            && (a0 * a0 - 1.0).abs() > (a0 * a2 - a1).abs()
    };
    // The stable range starts at h → 0 (damped roots inside the circle); scan for its end, then bisect.
    let step = 1e-3;
    let mut lo = step;
    while lo < 2.0 && stable(lo + step) {
        lo += step;
    }
    let mut hi = lo + step;
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::LawConfig;
    use crate::rolling::{RollingConfig, REFERENCE_RADIUS};

    #[test]
    fn the_damped_limit_is_the_leapfrog_one_undamped_and_falls_with_damping() {
        assert_eq!(damped_limit(0.0), 2.0);
        // The values of the amplification matrix's spectral radius, found independently by a dense scan.
        for (zeta, g) in [
            (0.1, 1.6397),
            (0.2553, 1.2245),
            (0.625, 0.7016),
            (1.0, 0.4722),
        ] {
            assert!(
                (damped_limit(zeta) - g).abs() < 2e-4,
                "{zeta}: {}",
                damped_limit(zeta)
            );
        }
        let mut last = 2.0;
        for k in 1..40 {
            let g = damped_limit(k as f64 * 0.05);
            assert!(g < last, "{k}");
            last = g;
        }
    }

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
        // A single free grain: its rolling spring couples to the tangential one, a faster mode than either.
        assert!(rolling_bound(fixed.clone(), &single).unwrap() > (k_r / i_min).sqrt());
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
