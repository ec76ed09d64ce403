//! The spring-dashpot-slider kernel shared by the tangential and the rolling law (MODEL §3.2, §3.3;
//! docs/MODEL.md §3.2).
//!
//! A history variable s (tangential spring ξ, or rolling displacement δ_r) gives a trial response
//! −k s − γ rate. Above the cap the response is the cap with the trial's sign and s is rescaled so that
//! −k s − γ rate equals it, as LAMMPS `pair granular` does: the spring then holds exactly the capped load and
//! the contact can stick again without a jump.
//!
//! ## A contact's first evaluation (`onset_correction`, docs/MODEL.md §4)
//! There the dashpot is weighted by w = 1/2 + τ/dt (see `law`'s module docs) and the cap may be weighted too
//! (the tangential cap μ f_n contains the weighted normal dashpot). The weight is a quadrature weight for the
//! impulse of this one kick, not a property of the contact, so the two outputs are kept apart:
//! - the returned response is the weighted law, −k s − w γ rate capped at the weighted cap;
//! - the stored history is what the plain law (w = 1, unweighted cap) stores at this time.
//!
//! The next evaluation has w = 1 and reads s as the plain law's spring. Rescaling s with the weighted dashpot
//! instead would leave (w − 1) γ rate / k in it: on the next step the trial would be off the cap by
//! (w − 1) γ rate, enough to reverse the friction of a contact that slides from its first step (for about
//! 2 cap / (k |rate|) time units, whatever dt), and with the weighted cap it would stick for a while when
//! w < 1. Issue #6 measured 17 % in the spin of a 70° impact; `tests/oblique_impact.rs` covers it.

use crate::real::Real;

/// Result of one slider evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SliderOutput<F> {
    /// The response (force or moment), already capped.
    pub value: F,
    /// Whether the cap was reached (sliding, or rolling at the cap).
    pub at_cap: bool,
}

/// The dashpot weight of a contact's first evaluation and the cap the weighted law uses with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OnsetWeight<F> {
    /// w = 1/2 + τ/dt, multiplying the dashpot of the returned response.
    pub weight: F,
    /// The cap of the weighted law (for the tangential law μ f_n with the weighted normal dashpot).
    pub cap: F,
}

/// Evaluates a spring-dashpot-slider whose history `s` has already been advanced to the current time.
///
/// `cap` is the plain law's cap. `onset` is `Some` on a contact's first evaluation when the onset correction
/// weights the dashpot (module docs): the response is then the weighted law's, while `s` is still rescaled
/// by the plain law, so that the next evaluation finds the spring the plain law would hold.
#[inline(always)]
pub fn capped_spring<F: Real>(
    k: F,
    gamma: F,
    cap: F,
    s: &mut F,
    rate: F,
    onset: Option<OnsetWeight<F>>,
) -> SliderOutput<F> {
    let damping = gamma * rate;
    let spring = -k * *s;
    let trial = spring - damping;
    let plain_at_cap = trial.abs() > cap;
    if plain_at_cap {
        *s = -(cap.copysign(trial) + damping) / k;
    }
    match onset {
        None => SliderOutput {
            value: if plain_at_cap {
                cap.copysign(trial)
            } else {
                trial
            },
            at_cap: plain_at_cap,
        },
        Some(w) => {
            let trial = spring - w.weight * damping;
            if trial.abs() > w.cap {
                SliderOutput {
                    value: w.cap.copysign(trial),
                    at_cap: true,
                }
            } else {
                SliderOutput {
                    value: trial,
                    at_cap: false,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn below_the_cap_the_spring_is_linear() {
        let mut s = 0.01_f64;
        let out = capped_spring(100.0, 0.0, 5.0, &mut s, 0.0, None);
        assert_eq!(out.value, -1.0);
        assert!(!out.at_cap);
        assert_eq!(s, 0.01);
    }

    #[test]
    fn above_the_cap_the_history_is_rescaled_to_it() {
        let mut s = 0.1_f64;
        let out = capped_spring(100.0, 2.0, 5.0, &mut s, 1.0, None);
        assert_eq!(out.value, -5.0);
        assert!(out.at_cap);
        // −k s − γ rate reproduces the capped value.
        assert!((-100.0 * s - 2.0 - out.value).abs() < 1e-12);
    }

    #[test]
    fn at_onset_the_response_is_weighted_and_the_history_is_the_plain_laws() {
        let (k, gamma, rate) = (100.0_f64, 2.0, 1.0);
        for weight in [0.55, 1.0, 1.45] {
            // Sliding: both the plain and the weighted trial are beyond their caps.
            let (cap, weighted_cap) = (1.0, weight * 1.0);
            let mut s = 0.001;
            let onset = OnsetWeight {
                weight,
                cap: weighted_cap,
            };
            let out = capped_spring(k, gamma, cap, &mut s, rate, Some(onset));
            assert_eq!(out.value, -weighted_cap, "w = {weight}");
            assert!(out.at_cap);
            // The stored spring is the plain law's: with the unweighted dashpot it is exactly at the plain cap.
            assert!((-k * s - gamma * rate + cap).abs() < 1e-12, "w = {weight}");
            // And it is what the plain law stores.
            let mut plain = 0.001;
            capped_spring(k, gamma, cap, &mut plain, rate, None);
            assert_eq!(s, plain, "w = {weight}");

            // Sticking: the history is left alone and the response has the weighted dashpot.
            let mut s = 0.001;
            let out = capped_spring(
                k,
                gamma,
                10.0,
                &mut s,
                rate,
                Some(OnsetWeight { weight, cap: 10.0 }),
            );
            assert_eq!(s, 0.001);
            assert!(!out.at_cap);
            assert!((out.value - (-k * 0.001 - weight * gamma * rate)).abs() < 1e-12);
        }
    }
}
