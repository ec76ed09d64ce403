//! How a contact's history transforms when its two grains swap roles, i ↔ j (LAMMPS `pair granular`:
//! `transfer_history_factor`).
//!
//! An engine evaluates a pair in whatever order suits it (slot order) and exchanges the history keyed by grain
//! ids; where the two orders disagree it carries the history over with [`HistoryLayout::swap_ends`]. Each
//! sub-model states the factor of its value. Swapping i and j turns n into −n and t into −t and exchanges the
//! lever arms a_i, a_j:
//! - tangential spring ξ, advanced by v_t dt with v_t = (v_j − v_i)·t − (ω_i a_i + ω_j a_j): seen from j,
//!   (v_i − v_j)·(−t) − (ω_j a_j + ω_i a_i) = v_t, so ξ is unchanged (factor +1); the force f_t t on j turns
//!   with t into the force on i, as it must;
//! - rolling displacement δ_r = Σ (ω_i − ω_j) dt: factor −1.
//!
//! With these factors the kernel is exactly symmetric: evaluating (j, i) gives the forces of (i, j) on the
//! other grain bit for bit, except with the chord contact length, whose formula is not symmetric in its
//! rounding (see the tests).

use crate::law::HistoryLayout;
use crate::real::Real;

/// Factor of the tangential spring ξ under i ↔ j.
pub const TANGENTIAL_TRANSFER: f64 = 1.0;

/// Factor of the rolling displacement δ_r under i ↔ j.
pub const ROLLING_TRANSFER: f64 = -1.0;

impl HistoryLayout {
    /// The factor history value `slot` is multiplied by when the pair's i and j swap (1 outside the layout).
    pub fn transfer_factor(&self, slot: usize) -> f64 {
        if self.rolling == Some(slot) {
            ROLLING_TRANSFER
        } else if self.tangential == Some(slot) {
            TANGENTIAL_TRANSFER
        } else {
            1.0
        }
    }

    /// Rewrites one contact's history, stored as seen from i to j, as seen from j to i (an involution).
    #[inline]
    pub fn swap_ends<F: Real>(&self, history: &mut [F]) {
        for (slot, h) in history.iter_mut().enumerate() {
            let factor = self.transfer_factor(slot);
            if factor != 1.0 {
                *h = *h * F::of(factor);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::geometry::ContactGeometry;
    use crate::law::{
        Advance, ContactLaws, ContactResponse, Kinematics, LawConfig, RelativeMotion,
    };
    use crate::rolling::{ContactLengthRule, RollingConfig};
    use crate::tangential::TangentialConfig;

    /// One pair evaluated step after step as (i, j) and, from the same start, as (j, i): the responses and the
    /// stored histories (through the factors) agree to `rel` (0: bit for bit).
    fn mirrored(cfg: &LawConfig, rel: f64) {
        let laws = ContactLaws::compile(cfg).unwrap();
        let layout = laws.layout();
        let (r_i, r_j, m_eff) = (0.5, 0.47, 0.21);
        let mut h_ij = vec![0.0; laws.history_len()];
        let mut h_ji = h_ij.clone();
        let (mut stuck, mut slid) = (false, false);
        for step in 0..40 {
            // Grains pressing together at an angle, sliding past and spinning (the Coulomb cap is reached).
            let s = f64::from(step);
            let dx = [0.93 - 0.001 * s, 0.11 + 0.002 * s];
            let half = RelativeMotion {
                dv: [-0.3 + 0.01 * s, 0.2],
                w_i: 5.0 - 0.3 * s,
                w_j: -0.4,
            };
            let now = RelativeMotion {
                dv: [-0.29 + 0.01 * s, 0.21],
                ..half
            };
            let swap = |m: RelativeMotion<f64>| RelativeMotion {
                dv: [-m.dv[0], -m.dv[1]],
                w_i: m.w_j,
                w_j: m.w_i,
            };
            let advance = Advance {
                dt: 4e-3,
                fresh: step == 0,
            };
            let g = ContactGeometry::from_separation(dx, r_i, r_j).unwrap();
            let a = laws.evaluate(&g, m_eff, &Kinematics { half, now }, &mut h_ij, advance);
            let g = ContactGeometry::from_separation([-dx[0], -dx[1]], r_j, r_i).unwrap();
            let kin = Kinematics {
                half: swap(half),
                now: swap(now),
            };
            let b = laws.evaluate(&g, m_eff, &kin, &mut h_ji, advance);
            let what = format!("{cfg:?} step {step}");
            same_physics(&a, &b, rel, &what);
            slid |= a.sliding;
            stuck |= !a.sliding;
            let mut seen = h_ij.clone();
            layout.swap_ends(&mut seen);
            for (p, q) in seen.iter().zip(&h_ji) {
                check_close(*p, *q, rel, &format!("{what}: history"));
            }
        }
        assert!(h_ij.iter().all(|&h| h != 0.0), "{cfg:?}: history loaded");
        assert!(stuck && slid, "{cfg:?}: below and at the Coulomb cap");
    }

    fn check_close(a: f64, b: f64, rel: f64, what: &str) {
        if rel == 0.0 {
            // Exactly equal (0 and −0 compare equal: the negations above make −0 of an absent rolling moment).
            assert!(a == b, "{what}: {a} vs {b}");
        } else {
            assert!(
                (a - b).abs() <= rel * a.abs().max(b.abs()),
                "{what}: {a} vs {b}"
            );
        }
    }

    /// (j, i) exerts on i what (i, j) exerted on j, to `rel` (0: bit for bit).
    fn same_physics(a: &ContactResponse<f64>, b: &ContactResponse<f64>, rel: f64, what: &str) {
        for (p, q, name) in [
            (a.force_on_j[0], -b.force_on_j[0], "force x"),
            (a.force_on_j[1], -b.force_on_j[1], "force y"),
            (a.torque_i, b.torque_j, "torque on i"),
            (a.torque_j, b.torque_i, "torque on j"),
            (a.f_n, b.f_n, "f_n"),
            (a.f_t, b.f_t, "f_t"),
            (a.rolling_moment, -b.rolling_moment, "rolling moment"),
        ] {
            check_close(p, q, rel, &format!("{what}: {name}"));
        }
        assert_eq!(
            (a.sliding, a.rolling_at_cap),
            (b.sliding, b.rolling_at_cap),
            "{what}: caps"
        );
    }

    fn rolling(rolling: RollingConfig) -> LawConfig {
        LawConfig {
            tangential: TangentialConfig::CundallStrack {
                mu: 0.5,
                k_t: None,
                gamma_t_ratio: 1.0,
            },
            rolling,
            ..Default::default()
        }
    }

    #[test]
    fn factors_follow_the_layout() {
        let laws = ContactLaws::compile(&rolling(RollingConfig::fixed(0.05, 0.0))).unwrap();
        let l = laws.layout();
        assert_eq!(l.transfer_factor(l.tangential.unwrap()), 1.0);
        assert_eq!(l.transfer_factor(l.rolling.unwrap()), -1.0);
        let mut h = [0.25, -0.5];
        l.swap_ends(&mut h);
        assert_eq!(h, [0.25, 0.5]);
    }

    #[test]
    fn swapping_i_and_j_with_the_factors_gives_the_same_contact() {
        for cfg in [
            LawConfig::default(),
            rolling(RollingConfig::fixed(0.05, 0.3)),
            rolling(RollingConfig::contact_length(
                ContactLengthRule::Overlap,
                0.0,
            )),
        ] {
            mirrored(&cfg, 0.0);
        }
        // The chord x = (D² + R_i² − R_j²)/(2D), l = 2 sqrt(R_i² − x²) rounds differently with R_i and R_j
        // exchanged: equal to round-off only (engines evaluate every pair in one fixed order).
        let chord = rolling(RollingConfig::contact_length(ContactLengthRule::Chord, 0.0));
        mirrored(&chord, 1e-12);
    }
}
