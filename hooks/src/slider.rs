//! The spring-dashpot-slider kernel shared by the tangential and the rolling law (SPEC §3.2, §3.3).
//!
//! A history variable s (tangential spring ξ, or rolling displacement δ_r) gives a trial response
//! −k s − γ rate. Above the cap the response is the cap with the trial's sign and s is rescaled so that
//! −k s − γ rate equals it, as LAMMPS `pair granular` does: the spring then holds exactly the capped load and
//! the contact can stick again without a jump.

use crate::real::Real;

/// Result of one slider evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SliderOutput<F> {
    /// The response (force or moment), already capped.
    pub value: F,
    /// Whether the cap was reached (sliding, or rolling at the cap).
    pub at_cap: bool,
}

/// Evaluates a spring-dashpot-slider whose history `s` has already been advanced to the current time.
/// `damping_weight` scales the dashpot on a contact's first step (see `law::onset`).
#[inline(always)]
pub fn capped_spring<F: Real>(
    k: F,
    gamma: F,
    cap: F,
    s: &mut F,
    rate: F,
    damping_weight: F,
) -> SliderOutput<F> {
    let damping = damping_weight * gamma * rate;
    let trial = -k * *s - damping;
    if trial.abs() > cap {
        let value = cap.copysign(trial);
        *s = -(value + damping) / k;
        SliderOutput {
            value,
            at_cap: true,
        }
    } else {
        SliderOutput {
            value: trial,
            at_cap: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn below_the_cap_the_spring_is_linear() {
        let mut s = 0.01_f64;
        let out = capped_spring(100.0, 0.0, 5.0, &mut s, 0.0, 1.0);
        assert_eq!(out.value, -1.0);
        assert!(!out.at_cap);
        assert_eq!(s, 0.01);
    }

    #[test]
    fn above_the_cap_the_history_is_rescaled_to_it() {
        let mut s = 0.1_f64;
        let out = capped_spring(100.0, 2.0, 5.0, &mut s, 1.0, 1.0);
        assert_eq!(out.value, -5.0);
        assert!(out.at_cap);
        // −k s − γ rate reproduces the capped value.
        assert!((-100.0 * s - 2.0 - out.value).abs() < 1e-12);
    }
}
