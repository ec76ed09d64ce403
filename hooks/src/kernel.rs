//! The contact kernel resolved once per law set: the sub-models a scene uses fixed at set-up, so that the
//! force loop's kernel carries no branch on which laws it uses (as LAMMPS's granular pair style picks its
//! normal, damping, tangential and rolling sub-models once, when the pair coefficients are read).
//!
//! The kernel is [`crate::law::respond`] in every case, called with two parts:
//! - a [`TangentialPart`]: none, or the Cundall–Strack spring of MODEL §3.2;
//! - a [`RollingPart`]: none, a fixed contact length (spin reading), l_c = δ (spin reading), or the law
//!   set's own optional rolling law, which resolves l_c and the reading at each contact (MODEL §3.3).
//!
//! [`ContactLaws::with_kernel`] hands a [`KernelVisitor`] the kernel of the law set's shape; a force loop
//! written as a visitor is compiled once per shape. Every shape runs the same operations in the same order
//! as [`ContactLaws::evaluate_with_damping`], so the same bits (tested below for every shape and regime).
//! A law set with a law of its own for fixed pairs (`substrate: false`), the chord rule or the
//! `rolling_velocity` reading gets the law set itself ([`ContactLaws`] is a [`PairKernel`] too).

use crate::geometry::ContactGeometry;
use crate::law::{respond, Advance, ContactLaws, ContactResponse, Kinematics, Rolling, Tangential};
use crate::real::Real;
use crate::rolling::{ContactLength, ContactLengthRule, RollingDisplacement};

/// The tangential sub-model as the kernel reads it.
pub trait TangentialPart<F: Real>: Copy + Send + Sync {
    /// The law, if the scene has friction.
    fn part(&self) -> Option<&Tangential<F>>;
}

/// The rolling sub-model as the kernel reads it.
pub trait RollingPart<F: Real>: Copy + Send + Sync {
    /// k_r, μ_r and γ_r of the contact `g`, and the history slot of δ_r; `None` without rolling resistance.
    fn constants(&self, g: &ContactGeometry<F>) -> Option<(F, F, F, usize)>;
}

/// A part fixed at set-up, with the history values it keeps per contact (0 or 1): a [`Shaped`] kernel's
/// history stride is the sum of its two parts'.
pub trait FixedPart {
    /// History values per contact.
    const HISTORY: usize;
}

impl FixedPart for Without {
    const HISTORY: usize = 0;
}

impl<F> FixedPart for Tangential<F> {
    const HISTORY: usize = 1;
}

impl<F> FixedPart for FixedLength<F> {
    const HISTORY: usize = 1;
}

impl<F> FixedPart for OverlapLength<F> {
    const HISTORY: usize = 1;
}

/// No sub-model (a frictionless scene, or one without rolling resistance).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Without;

impl<F: Real> TangentialPart<F> for Without {
    #[inline(always)]
    fn part(&self) -> Option<&Tangential<F>> {
        None
    }
}

impl<F: Real> RollingPart<F> for Without {
    #[inline(always)]
    fn constants(&self, _: &ContactGeometry<F>) -> Option<(F, F, F, usize)> {
        None
    }
}

impl<F: Real> TangentialPart<F> for Tangential<F> {
    #[inline(always)]
    fn part(&self) -> Option<&Tangential<F>> {
        Some(self)
    }
}

/// The law set's own tangential law, looked at per contact.
impl<F: Real> TangentialPart<F> for Option<Tangential<F>> {
    #[inline(always)]
    fn part(&self) -> Option<&Tangential<F>> {
        self.as_ref()
    }
}

/// The law set's own rolling law: l_c and the reading resolved per contact (MODEL §3.3).
impl<F: Real> RollingPart<F> for Option<Rolling<F>> {
    #[inline(always)]
    fn constants(&self, g: &ContactGeometry<F>) -> Option<(F, F, F, usize)> {
        let roll = self.as_ref()?;
        let (k_r, mu_r) = match roll.length {
            ContactLength::Fixed { k_r, mu_r } => (k_r, mu_r),
            ContactLength::Rule(rule) => {
                let l_c = rule.length(g);
                (roll.k_n * l_c * l_c, roll.mu * l_c)
            }
        };
        // `rolling_velocity`: the spring is the length R_eff δ_r with k_roll = k_r/R_ref², its cap
        // μ_roll f_el = (μ_r/R_ref) f_el, and the moment is R_eff times its force: k_r, γ_r × s², cap × s,
        // s = R_eff/R_ref. δ_r itself stays an angle, so the history is the same for both readings.
        Some(match roll.displacement {
            RollingDisplacement::Spin => (k_r, mu_r, roll.gamma_r, roll.slot),
            RollingDisplacement::RollingVelocity => {
                let s = g.r_i * g.r_j / (g.r_i + g.r_j) * roll.inv_r_ref;
                let s2 = s * s;
                (k_r * s2, mu_r * s, roll.gamma_r * s2, roll.slot)
            }
        })
    }
}

/// `fixed`, spin reading: k_r and μ_r of the fixed l_c, the same for every contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedLength<F> {
    k_r: F,
    mu_r: F,
    gamma_r: F,
    slot: usize,
}

impl<F: Real> RollingPart<F> for FixedLength<F> {
    #[inline(always)]
    fn constants(&self, _: &ContactGeometry<F>) -> Option<(F, F, F, usize)> {
        Some((self.k_r, self.mu_r, self.gamma_r, self.slot))
    }
}

/// `contact_length` with the overlap rule, spin reading: l_c = δ, k_r = k_n l_c², μ_r = μ l_c.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlapLength<F> {
    k_n: F,
    mu: F,
    gamma_r: F,
    slot: usize,
}

impl<F: Real> RollingPart<F> for OverlapLength<F> {
    #[inline(always)]
    fn constants(&self, g: &ContactGeometry<F>) -> Option<(F, F, F, usize)> {
        let l_c = g.overlap;
        Some((self.k_n * l_c * l_c, self.mu * l_c, self.gamma_r, self.slot))
    }
}

/// What a force loop calls for each touching pair.
pub trait PairKernel<F: Real>: Sync {
    /// The history stride when the shape fixes it (the loop then needs no stride read at run time).
    const STRIDE: Option<usize>;

    /// [`ContactLaws::evaluate_with_damping`] for a pair of this kernel's law set; `touches_fixed` selects
    /// the law of fixed pairs where the set has one.
    fn evaluate(
        &self,
        g: &ContactGeometry<F>,
        gamma_n: F,
        kin: &Kinematics<F>,
        history: &mut [F],
        advance: Advance<F>,
        touches_fixed: bool,
    ) -> ContactResponse<F>;
}

/// The law set itself: every part looked at per contact, and the law of fixed pairs if it has one.
impl<F: Real> PairKernel<F> for ContactLaws<F> {
    const STRIDE: Option<usize> = None;

    #[inline(always)]
    fn evaluate(
        &self,
        g: &ContactGeometry<F>,
        gamma_n: F,
        kin: &Kinematics<F>,
        history: &mut [F],
        advance: Advance<F>,
        touches_fixed: bool,
    ) -> ContactResponse<F> {
        // A law set of its own for contacts with a fixed grain (`laws.rolling.substrate` = false, MODEL
        // §3.3), like a LAMMPS pair_coeff per type pair; `None` by default. Its k_n and damping are the main
        // set's, so the pair's γ_n holds for it too.
        let laws = match self.fixed_pairs() {
            Some(fixed) if touches_fixed => fixed,
            _ => self,
        };
        laws.evaluate_with_damping(g, gamma_n, kin, history, advance)
    }
}

/// A law set with its parts fixed: tangential `T`, rolling `R` (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaped<F, T, R> {
    k_n: F,
    onset_correction: bool,
    tangential: T,
    rolling: R,
}

impl<F, T, R> PairKernel<F> for Shaped<F, T, R>
where
    F: Real,
    T: TangentialPart<F> + FixedPart,
    R: RollingPart<F> + FixedPart,
{
    const STRIDE: Option<usize> = Some(T::HISTORY + R::HISTORY);

    #[inline(always)]
    fn evaluate(
        &self,
        g: &ContactGeometry<F>,
        gamma_n: F,
        kin: &Kinematics<F>,
        history: &mut [F],
        advance: Advance<F>,
        _touches_fixed: bool,
    ) -> ContactResponse<F> {
        respond(
            self.k_n,
            self.onset_correction,
            &self.tangential,
            &self.rolling,
            g,
            gamma_n,
            kin,
            history,
            advance,
        )
    }
}

/// A force loop compiled once per kernel shape ([`ContactLaws::with_kernel`]).
pub trait KernelVisitor<F: Real> {
    /// What the loop returns.
    type Output;
    /// Runs the loop with `kernel`.
    fn visit<K: PairKernel<F>>(self, kernel: &K) -> Self::Output;
}

impl<F: Real> ContactLaws<F> {
    /// Runs `visitor` with the kernel of this law set's shape (module docs): a [`Shaped`] kernel for friction
    /// with no rolling resistance, a fixed l_c or l_c = δ (spin reading), and no law of its own for fixed
    /// pairs; the law set itself otherwise.
    pub fn with_kernel<V: KernelVisitor<F>>(&self, visitor: V) -> V::Output {
        let (Some(tangential), None) = (self.tangential, self.fixed_pairs()) else {
            return visitor.visit(self);
        };
        let Some(roll) = self.rolling else {
            return visitor.visit(&self.shaped(tangential, Without));
        };
        if roll.displacement != RollingDisplacement::Spin {
            return visitor.visit(self);
        }
        let (gamma_r, slot) = (roll.gamma_r, roll.slot);
        match roll.length {
            ContactLength::Fixed { k_r, mu_r } => visitor.visit(&self.shaped(
                tangential,
                FixedLength {
                    k_r,
                    mu_r,
                    gamma_r,
                    slot,
                },
            )),
            ContactLength::Rule(ContactLengthRule::Overlap) => visitor.visit(&self.shaped(
                tangential,
                OverlapLength {
                    k_n: roll.k_n,
                    mu: roll.mu,
                    gamma_r,
                    slot,
                },
            )),
            ContactLength::Rule(ContactLengthRule::Chord) => visitor.visit(self),
        }
    }

    /// This law set's normal law with the parts `tangential` and `rolling`.
    fn shaped<R>(&self, tangential: Tangential<F>, rolling: R) -> Shaped<F, Tangential<F>, R> {
        Shaped {
            k_n: self.k_n,
            onset_correction: self.onset_correction,
            tangential,
            rolling,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{LawConfig, RelativeMotion};
    use crate::rolling::RollingConfig;
    use crate::tangential::TangentialConfig;

    /// A small deterministic generator (the tests need no rand).
    struct Lcg(u64);
    impl Lcg {
        fn within(&mut self, a: f64, b: f64) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            a + (b - a) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    /// Which kernel a law set gets: its history stride if shaped, `None` for the law set itself.
    struct Shape;
    impl KernelVisitor<f64> for Shape {
        type Output = Option<usize>;
        fn visit<K: PairKernel<f64>>(self, _: &K) -> Option<usize> {
            K::STRIDE
        }
    }

    /// One contact evaluated by the law set's kernel, and by the law set itself.
    struct Both<'a> {
        g: &'a ContactGeometry<f64>,
        gamma_n: f64,
        kin: &'a Kinematics<f64>,
        history: &'a mut [f64],
        advance: Advance<f64>,
        touches_fixed: bool,
    }
    impl KernelVisitor<f64> for Both<'_> {
        type Output = ContactResponse<f64>;
        fn visit<K: PairKernel<f64>>(self, k: &K) -> ContactResponse<f64> {
            k.evaluate(
                self.g,
                self.gamma_n,
                self.kin,
                self.history,
                self.advance,
                self.touches_fixed,
            )
        }
    }

    fn law_sets() -> Vec<(LawConfig, Option<usize>)> {
        let with = |rolling| LawConfig {
            rolling,
            ..Default::default()
        };
        let rough = TangentialConfig::CundallStrack {
            mu: 0.9,
            k_t: Some(900.0),
            gamma_t_ratio: 0.3,
        };
        let no_onset = LawConfig {
            onset_correction: false,
            ..with(RollingConfig::contact_length(
                ContactLengthRule::Overlap,
                0.4,
            ))
        };
        vec![
            // The study's three models, shaped.
            (with(RollingConfig::None), Some(1)),
            (with(RollingConfig::fixed(0.05, 0.0)), Some(2)),
            (
                with(RollingConfig::contact_length(
                    ContactLengthRule::Overlap,
                    0.0,
                )),
                Some(2),
            ),
            // A damped rolling law and a rougher tangential one, shaped; no onset correction.
            (
                LawConfig {
                    tangential: rough,
                    ..with(RollingConfig::fixed(0.08, 0.7))
                },
                Some(2),
            ),
            (no_onset, Some(2)),
            // The law set itself: the chord rule, the rolling-velocity reading, no rolling at the substrate,
            // no friction.
            (
                with(RollingConfig::contact_length(ContactLengthRule::Chord, 0.0)),
                None,
            ),
            (
                with(
                    RollingConfig::fixed(0.05, 0.0)
                        .with_displacement(RollingDisplacement::RollingVelocity),
                ),
                None,
            ),
            (
                with(RollingConfig::fixed(0.05, 0.0).with_substrate(false)),
                None,
            ),
            (
                LawConfig {
                    tangential: TangentialConfig::None,
                    ..Default::default()
                },
                None,
            ),
        ]
    }

    #[test]
    fn the_study_models_get_a_shaped_kernel_and_the_rest_the_law_set() {
        for (cfg, stride) in law_sets() {
            let laws = ContactLaws::compile(&cfg).unwrap();
            assert_eq!(laws.with_kernel(Shape), stride, "{cfg:?}");
            if let Some(s) = stride {
                assert_eq!(s, laws.history_len(), "{cfg:?}");
            }
        }
    }

    /// Every kernel gives the law set's own results and history, bit for bit, in every regime: sticking and
    /// sliding, below and at the rolling cap, a separating contact (f_n clipped to 0), a contact's first
    /// step with and without an approach (the onset weight), and a zero time step. Each regime is reached.
    #[test]
    fn every_kernel_is_the_law_set_bit_for_bit() {
        for (cfg, _) in law_sets() {
            let laws = ContactLaws::compile(&cfg).unwrap();
            let mut rng = Lcg(11);
            let (mut sliding, mut rolling_capped, mut clipped, mut onsets) = (0, 0, 0, 0);
            for round in 0..4000 {
                let regime = round % 6;
                let (r_i, r_j) = (rng.within(0.45, 0.55), rng.within(0.04, 0.55));
                let angle = rng.within(0.0, std::f64::consts::TAU);
                let distance = (r_i + r_j) * rng.within(0.9, 0.99999);
                let g = ContactGeometry::from_separation(
                    [distance * angle.cos(), distance * angle.sin()],
                    r_i,
                    r_j,
                )
                .unwrap();
                let scale = if regime == 3 { 50.0 } else { 1.0 };
                let mut motion = || RelativeMotion {
                    dv: [rng.within(-scale, scale), rng.within(-scale, scale)],
                    w_i: rng.within(-scale, scale),
                    w_j: rng.within(-scale, scale),
                };
                let kin = Kinematics {
                    half: motion(),
                    now: motion(),
                };
                let mut history = match regime {
                    1 => vec![rng.within(-1.0, 1.0), rng.within(-1e-3, 1e-3)],
                    2 => vec![rng.within(-1e-4, 1e-4), rng.within(-2.0, 2.0)],
                    4 => vec![0.0, 0.0],
                    _ => vec![rng.within(-1e-4, 1e-4), rng.within(-1e-5, 1e-5)],
                };
                history.truncate(laws.history_len());
                let advance = Advance {
                    dt: if regime == 5 { 0.0 } else { 1e-3 },
                    fresh: regime == 4,
                };
                let gamma_n = rng.within(0.0, 30.0);
                // Half the pairs touch a fixed grain: those take the law of fixed pairs where there is one.
                let touches_fixed = round % 12 < 6;
                let own_laws = match laws.fixed_pairs() {
                    Some(fixed) if touches_fixed => fixed,
                    _ => &laws,
                };
                let mut own = history.clone();
                let expected = own_laws.evaluate_with_damping(&g, gamma_n, &kin, &mut own, advance);
                let got = laws.with_kernel(Both {
                    g: &g,
                    gamma_n,
                    kin: &kin,
                    history: &mut history,
                    advance,
                    touches_fixed,
                });
                let bits = |r: &ContactResponse<f64>| {
                    [
                        r.force_on_j[0],
                        r.force_on_j[1],
                        r.torque_i,
                        r.torque_j,
                        r.f_n,
                        r.f_el,
                        r.f_t,
                        r.rolling_moment,
                        r.friction_cap,
                        r.rolling_cap,
                    ]
                    .map(f64::to_bits)
                };
                assert_eq!(bits(&got), bits(&expected), "{cfg:?} regime {regime}");
                assert_eq!(
                    (got.sliding, got.rolling_at_cap),
                    (expected.sliding, expected.rolling_at_cap)
                );
                let history_bits = |h: &[f64]| h.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(history_bits(&history), history_bits(&own), "{cfg:?}");
                sliding += usize::from(expected.sliding);
                rolling_capped += usize::from(expected.rolling_at_cap);
                clipped += usize::from(expected.f_n == 0.0);
                onsets += usize::from(advance.fresh && cfg.onset_correction);
            }
            if cfg.tangential != TangentialConfig::None {
                assert!(sliding > 300, "{cfg:?}: {sliding} sliding");
            }
            if laws.has_rolling() {
                assert!(
                    rolling_capped > 100,
                    "{cfg:?}: {rolling_capped} at the rolling cap"
                );
            }
            assert!(clipped > 100, "{cfg:?}: {clipped} clipped");
            if cfg.onset_correction {
                assert!(onsets > 500, "{cfg:?}");
            }
        }
    }
}
