//! A contact law set composed once from a scenario, and the one kernel both engines call.
//!
//! Composition follows LAMMPS `pair granular`: each sub-model (normal, tangential, rolling) declares the
//! per-contact history it needs when the set is compiled, so a scene pays only for what it uses — no rolling
//! slot and no rolling work without rolling resistance, no tangential slot for frictionless contacts.
//! The arithmetic lives in the stateless kernels of [`crate::normal`], [`crate::slider`] and
//! [`crate::rolling`]; [`ContactLaws::evaluate`] strings them together.
//!
//! ## Which velocities the kernel sees (MODEL §4, docs/MODEL.md §4)
//! Engines integrate with velocity Verlet. When forces are evaluated at x(t) the engine has the half-step
//! velocities v(t − dt/2). The kernel takes two sets of relative motion:
//! - `half`: v(t − dt/2), ω(t − dt/2), used to advance the spring histories ξ and δ_r. Positions advance by
//!   exactly v(t − dt/2) dt, so the springs stretch exactly as the grains moved (the rolling spring is then a
//!   leapfrog-integrated oscillator, energy-conserving without damping);
//! - `now`: the predicted v(t) = v(t − dt/2) + (dt/2) a(t − dt), used by the dashpots. Using the half-step
//!   velocity there lags the dashpot by dt/2 and makes every damped contact first-order accurate.
//!
//! ## Contact onset (`onset_correction`, docs/MODEL.md §4)
//! The dashpot force jumps from 0 to −γ v_n when a contact appears, and an explicit step samples that jump once:
//! the impulse it applies is off by up to γ v_n dt/2, a first-order error in the restitution (2.6% at
//! dt = t_c/100 for ζ = 0.5). With the correction on, a contact's first evaluation estimates how long ago it
//! began, τ = δ/(−v_n) ∈ [0, dt], weights its dashpots by w = 1/2 + τ/dt — the fraction of the kick interval
//! [t − dt/2, t + dt/2] plus the missed part of the previous one that the contact really covered — and advances
//! the springs over τ instead of dt. The error becomes second order. The switch is a scenario field so that the
//! plain (LAMMPS-like) scheme stays available for comparison.
//!
//! The weight corrects the *impulse* of that one kick; it is not part of the contact's state. So the first
//! evaluation returns the weighted law (normal force with w γ_n, tangential trial −k_t ξ − w γ_t v_t capped at
//! μ times that normal force, rolling likewise with w γ_r), but the histories it stores are the plain law's
//! (w = 1) at time t: ξ is rescaled only when the plain trial −k_t ξ − γ_t v_t exceeds the plain cap
//! μ max(0, k_n δ − γ_n v_n), and then onto that cap — the unweighted dashpot and the unweighted cap
//! (docs/MODEL.md §3.2; [`crate::slider`]); δ_r likewise. The next evaluation, with w = 1, then finds the spring
//! the plain law would hold.
//! Storing the weighted rescale instead (as before issue #6) left (w − 1) γ_t v_t / k_t in ξ, which reversed
//! the friction of an impact sliding from its first step for ~2 μ f_n / (k_t |v_t|) whatever dt (17% in the
//! spin of a 70° impact); rescaling with the unweighted dashpot but the weighted cap still stuck such contacts
//! for several steps when w < 1 (1.6e-2 in the spin of 0.39 at 30°). `tests/oblique_impact.rs` checks oblique
//! impacts over sticking, mixed and sliding angles and onset phases against a fine-step reference.

use serde::{Deserialize, Serialize};

use crate::error::LawError;
use crate::geometry::ContactGeometry;
use crate::kernel::{RollingPart, TangentialPart};
use crate::normal::{spring_dashpot, NormalConfig};
use crate::real::Real;
use crate::rolling::{self, ContactLength, RollingConfig, RollingDisplacement, REFERENCE_RADIUS};
use crate::slider::{capped_spring, OnsetWeight};
use crate::tangential::{self, TangentialConfig};

/// Scenario section `laws`: the contact laws (MODEL §3). `Default` is the paper's law set with the onset
/// correction on, the same as an empty `{}` in a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LawConfig {
    /// Normal law: linear spring-dashpot (MODEL §3.1). Default: k_n = 1000, e_n = 0.5.
    #[serde(default)]
    pub normal: NormalConfig,
    /// Tangential law: Cundall–Strack spring with Coulomb cap, or none (MODEL §3.2). Default: cundall_strack
    /// with μ = 0.5.
    #[serde(default)]
    pub tangential: TangentialConfig,
    /// Rolling resistance (MODEL §3.3): none, fixed or contact_length. Default: none.
    #[serde(default)]
    pub rolling: RollingConfig,
    /// Weight the dashpots of a contact's first step by the fraction of the step it really existed (MODEL §4).
    /// Default true.
    #[serde(default = "default_true")]
    pub onset_correction: bool,
}

fn default_true() -> bool {
    true
}

impl Default for LawConfig {
    fn default() -> Self {
        Self {
            normal: NormalConfig::default(),
            tangential: TangentialConfig::default(),
            rolling: RollingConfig::default(),
            onset_correction: default_true(),
        }
    }
}

/// Where each sub-model keeps its history inside a contact's history slice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HistoryLayout {
    /// Offset of the tangential spring ξ, if the law has friction.
    pub tangential: Option<usize>,
    /// Offset of the rolling displacement δ_r, if the law has rolling resistance.
    pub rolling: Option<usize>,
    /// Number of history values per contact.
    pub len: usize,
}

/// Relative motion of a pair: v_j − v_i and both angular velocities.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RelativeMotion<F> {
    /// v_j − v_i.
    pub dv: [F; 2],
    /// ω_i (counter-clockwise positive).
    pub w_i: F,
    /// ω_j.
    pub w_j: F,
}

/// The two velocity sets the kernel uses (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Kinematics<F> {
    /// Half-step motion: advances spring histories.
    pub half: RelativeMotion<F>,
    /// Predicted motion at the force time: dashpots.
    pub now: RelativeMotion<F>,
}

/// How far the contact's clock moves in this evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Advance<F> {
    /// Time step over which histories advance; 0 for an evaluation that must not advance them (initial forces).
    pub dt: F,
    /// The contact was created by this evaluation.
    pub fresh: bool,
}

/// What the kernel returns for one contact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactResponse<F> {
    /// Force on j (the force on i is its opposite).
    pub force_on_j: [F; 2],
    /// Torque on i.
    pub torque_i: F,
    /// Torque on j.
    pub torque_j: F,
    /// Normal force f_n ≥ 0.
    pub f_n: F,
    /// Elastic normal force k_n δ.
    pub f_el: F,
    /// Tangential force f_t (component along t, on j).
    pub f_t: F,
    /// Rolling moment on i.
    pub rolling_moment: F,
    /// The Coulomb cap μ f_n (0 when frictionless).
    pub friction_cap: F,
    /// The rolling cap μ_r f_el (0 without rolling resistance).
    pub rolling_cap: F,
    /// The Coulomb cap is reached.
    pub sliding: bool,
    /// The rolling cap is reached.
    pub rolling_at_cap: bool,
}

/// The compiled Cundall–Strack law (MODEL §3.2): μ, k_t, γ_t/γ_n and the history slot of ξ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tangential<F> {
    pub(crate) mu: F,
    pub(crate) k_t: F,
    pub(crate) gamma_ratio: F,
    pub(crate) slot: usize,
}

/// The compiled rolling-resistance law (MODEL §3.3): l_c or its rule, k_n and μ for the rule, γ_r, the
/// reading, and the history slot of δ_r.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rolling<F> {
    pub(crate) length: ContactLength<F>,
    pub(crate) k_n: F,
    pub(crate) mu: F,
    pub(crate) gamma_r: F,
    /// `Spin`, or `RollingVelocity` with its per-contact factor s = R_eff/R_ref (MODEL §3.3).
    pub(crate) displacement: RollingDisplacement,
    /// 1/R_ref, for s.
    pub(crate) inv_r_ref: F,
    pub(crate) slot: usize,
}

/// A compiled law set: parameters in the engine's float type and the history layout.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactLaws<F> {
    pub(crate) k_n: F,
    /// γ_n = damping_coefficient · sqrt(m_eff), with damping_coefficient = 2 ζ sqrt(k_n).
    damping_coefficient: F,
    pub(crate) tangential: Option<Tangential<F>>,
    pub(crate) rolling: Option<Rolling<F>>,
    pub(crate) onset_correction: bool,
    layout: HistoryLayout,
    /// The law set of contacts with a fixed grain, when it differs from this one (`laws.rolling.substrate` =
    /// false: the same laws without the rolling moment, the same history layout). `None` by default, so a
    /// scene that keeps rolling resistance on the substrate pays one test of this option per contact.
    pub(crate) fixed_pairs: Option<Box<ContactLaws<F>>>,
    /// The configuration it was built from, with ζ resolved.
    summary: LawSummary,
}

/// The resolved parameters of a law set in f64, for reports and stability bounds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LawSummary {
    /// k_n.
    pub k_n: f64,
    /// ζ (resolved from e_n if needed).
    pub zeta: f64,
    /// μ, if frictional.
    pub mu: Option<f64>,
    /// k_t, if frictional.
    pub k_t: Option<f64>,
    /// γ_t / γ_n.
    pub gamma_t_ratio: Option<f64>,
    /// Rolling model description: `none`, `fixed`, `contact_length/chord`, `contact_length/overlap`.
    pub rolling: String,
    /// Fixed l_c, if the rolling model is fixed.
    pub l_c: Option<f64>,
    /// γ_r.
    pub gamma_r: f64,
    /// `laws.rolling.displacement` (`spin` or `rolling_velocity`), if the law set has rolling resistance.
    pub rolling_displacement: Option<RollingDisplacement>,
    /// `laws.rolling.substrate`: whether contacts with a fixed grain carry rolling resistance, if the law set
    /// has rolling resistance.
    pub rolling_substrate: Option<bool>,
}

impl ContactLaws<f64> {
    /// Composes a law set from its configuration, rejecting impossible combinations.
    pub fn compile(cfg: &LawConfig) -> Result<Self, LawError> {
        let zeta = cfg.normal.damping_ratio()?;
        let k_n = cfg.normal.k_n;
        let tan = tangential::resolve(&cfg.tangential, k_n)?;
        let roll = rolling::resolve(&cfg.rolling, k_n, tan.map(|t| t.0))?;
        let mut layout = HistoryLayout::default();
        let tangential = tan.map(|(mu, k_t, gamma_ratio)| {
            layout.tangential = Some(layout.len);
            layout.len += 1;
            Tangential {
                mu,
                k_t,
                gamma_ratio,
                slot: layout.tangential.unwrap(),
            }
        });
        let rolling = roll.map(|r| {
            layout.rolling = Some(layout.len);
            layout.len += 1;
            Rolling {
                length: r.length,
                k_n,
                mu: tan.map(|t| t.0).unwrap_or(0.0),
                gamma_r: r.gamma_r,
                displacement: r.displacement,
                inv_r_ref: 1.0 / REFERENCE_RADIUS,
                slot: layout.rolling.unwrap(),
            }
        });
        let summary = LawSummary {
            k_n,
            zeta,
            mu: tan.map(|t| t.0),
            k_t: tan.map(|t| t.1),
            gamma_t_ratio: tan.map(|t| t.2),
            rolling: match cfg.rolling {
                RollingConfig::None => "none".into(),
                RollingConfig::Fixed { .. } => "fixed".into(),
                RollingConfig::ContactLength { rule, .. } => format!(
                    "contact_length/{}",
                    match rule {
                        rolling::ContactLengthRule::Chord => "chord",
                        rolling::ContactLengthRule::Overlap => "overlap",
                    }
                ),
            },
            l_c: match cfg.rolling {
                RollingConfig::Fixed { l_c, .. } if rolling.is_some() => Some(l_c),
                _ => None,
            },
            gamma_r: rolling.map(|r| r.gamma_r).unwrap_or(0.0),
            rolling_displacement: roll.map(|r| r.displacement),
            rolling_substrate: roll.map(|r| r.substrate),
        };
        let mut laws = Self {
            k_n,
            damping_coefficient: 2.0 * zeta * k_n.sqrt(),
            tangential,
            rolling,
            onset_correction: cfg.onset_correction,
            layout,
            fixed_pairs: None,
            summary,
        };
        // `substrate: false`: contacts with a fixed grain get the same laws without the rolling moment, as
        // LAMMPS gives a type pair its own pair_coeff. The layout stays, so the rolling slot is there for
        // every pair (one history stride, one orientation rule) and stays 0 where nothing advances it.
        if roll.is_some_and(|r| !r.substrate) {
            laws.fixed_pairs = Some(Box::new(Self {
                rolling: None,
                ..laws.clone()
            }));
        }
        Ok(laws)
    }
}

impl ContactLaws<f64> {
    /// The same law set in another float type (parameters rounded once, here).
    pub fn to_precision<F: Real>(&self) -> ContactLaws<F> {
        ContactLaws {
            k_n: F::of(self.k_n),
            damping_coefficient: F::of(self.damping_coefficient),
            tangential: self.tangential.map(|t| Tangential {
                mu: F::of(t.mu),
                k_t: F::of(t.k_t),
                gamma_ratio: F::of(t.gamma_ratio),
                slot: t.slot,
            }),
            rolling: self.rolling.map(|r| Rolling {
                length: match r.length {
                    ContactLength::Fixed { k_r, mu_r } => ContactLength::Fixed {
                        k_r: F::of(k_r),
                        mu_r: F::of(mu_r),
                    },
                    ContactLength::Rule(rule) => ContactLength::Rule(rule),
                },
                k_n: F::of(r.k_n),
                mu: F::of(r.mu),
                gamma_r: F::of(r.gamma_r),
                displacement: r.displacement,
                inv_r_ref: F::of(r.inv_r_ref),
                slot: r.slot,
            }),
            onset_correction: self.onset_correction,
            layout: self.layout,
            fixed_pairs: self
                .fixed_pairs
                .as_ref()
                .map(|l| Box::new(l.to_precision())),
            summary: self.summary.clone(),
        }
    }
}

impl<F: Real> ContactLaws<F> {
    /// Per-contact history layout, fixed at compile time.
    pub fn layout(&self) -> HistoryLayout {
        self.layout
    }

    /// Number of history values per contact (0, 1 or 2).
    pub fn history_len(&self) -> usize {
        self.layout.len
    }

    /// The resolved parameters.
    pub fn summary(&self) -> &LawSummary {
        &self.summary
    }

    /// The rolling contact-length model, if the law set has rolling resistance.
    pub fn rolling_length(&self) -> Option<ContactLength<F>> {
        self.rolling.map(|r| r.length)
    }

    /// Whether the law set has rolling resistance.
    pub fn has_rolling(&self) -> bool {
        self.rolling.is_some()
    }

    /// The law set for contacts between a free and a fixed grain, when it differs from this one
    /// (`laws.rolling.substrate` = false: no rolling moment, same history layout); `None` when every contact
    /// takes this law set. Engines pick it per pair: `laws.fixed_pairs().filter(|_| touches_fixed)`.
    #[inline(always)]
    pub fn fixed_pairs(&self) -> Option<&ContactLaws<F>> {
        self.fixed_pairs.as_deref()
    }

    /// Normal damping coefficient γ_n = 2 ζ sqrt(m_eff k_n) of a pair.
    #[inline(always)]
    pub fn gamma_n(&self, m_eff: F) -> F {
        self.damping_coefficient * m_eff.sqrt()
    }

    /// The contact kernel: forces and torques of one touching pair, advancing its `history`
    /// (a slice of [`Self::history_len`] values, zero for a fresh contact).
    ///
    /// Sign conventions of MODEL §3: n points from i to j, t is n rotated +90°, the force on j is
    /// f_n n + f_t t, torques are counter-clockwise positive.
    #[inline(always)]
    pub fn evaluate(
        &self,
        g: &ContactGeometry<F>,
        m_eff: F,
        kin: &Kinematics<F>,
        history: &mut [F],
        advance: Advance<F>,
    ) -> ContactResponse<F> {
        self.evaluate_with_damping(g, self.gamma_n(m_eff), kin, history, advance)
    }

    /// [`Self::evaluate`] with the pair's normal damping γ_n = [`Self::gamma_n`]`(m_eff)` given instead of
    /// m_eff, for engines that compute it once per pair when the pair list is rebuilt (the same value, so the
    /// same result bit for bit).
    #[inline(always)]
    pub fn evaluate_with_damping(
        &self,
        g: &ContactGeometry<F>,
        gamma_n: F,
        kin: &Kinematics<F>,
        history: &mut [F],
        advance: Advance<F>,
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

/// The kernel of [`ContactLaws::evaluate_with_damping`] with its sub-models as parameters: the normal law
/// (k_n, the onset correction), a tangential part and a rolling part (`kernel`). The law set passes its own
/// optional parts, read at every contact; a [`crate::kernel::Shaped`] kernel passes parts fixed at set-up, so
/// that a scene's force loop carries no branch on which laws it uses. Same operations either way, so the same
/// bits.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn respond<F: Real, T: TangentialPart<F>, R: RollingPart<F>>(
    k_n: F,
    onset_correction: bool,
    tangential: &T,
    rolling: &R,
    g: &ContactGeometry<F>,
    gamma_n: F,
    kin: &Kinematics<F>,
    history: &mut [F],
    advance: Advance<F>,
) -> ContactResponse<F> {
    let half = F::of(0.5);
    let n = g.n;
    let t = g.t();
    let (a_i, a_j) = g.lever_arms();
    let dot = |v: [F; 2], u: [F; 2]| v[0] * u[0] + v[1] * u[1];
    let v_n = dot(kin.now.dv, n);

    // Onset (module docs): span over which histories advance and weight of the dashpots.
    let (span, weight) = if advance.dt == F::zero() {
        (F::zero(), None)
    } else if advance.fresh && onset_correction {
        let tau = if v_n < F::zero() {
            (g.overlap / -v_n).min(advance.dt)
        } else {
            advance.dt
        };
        (tau, Some(half + tau / advance.dt))
    } else {
        (advance.dt, None)
    };

    // Normal (MODEL §3.1). `f_n` is the force of this evaluation (weighted dashpot at onset); `f_n_plain`,
    // the plain law's, sets the cap against which the springs are stored (see `slider`).
    let (f_el, f_n) = spring_dashpot(k_n, gamma_n, g.overlap, v_n, weight.unwrap_or(F::one()));
    let f_n_plain = match weight {
        Some(_) => spring_dashpot(k_n, gamma_n, g.overlap, v_n, F::one()).1,
        None => f_n,
    };
    let mut out = ContactResponse {
        f_n,
        f_el,
        ..Default::default()
    };

    // Tangential (MODEL §3.2): ξ += v_t(t − dt/2) span; dashpot on v_t(t).
    if let Some(tan) = tangential.part() {
        let v_t_half = dot(kin.half.dv, t) - (kin.half.w_i * a_i + kin.half.w_j * a_j);
        let v_t_now = dot(kin.now.dv, t) - (kin.now.w_i * a_i + kin.now.w_j * a_j);
        let xi = &mut history[tan.slot];
        *xi = *xi + v_t_half * span;
        let s = capped_spring(
            tan.k_t,
            tan.gamma_ratio * gamma_n,
            tan.mu * f_n_plain,
            xi,
            v_t_now,
            weight.map(|w| OnsetWeight {
                weight: w,
                cap: tan.mu * f_n,
            }),
        );
        out.f_t = s.value;
        out.friction_cap = tan.mu * f_n;
        out.sliding = s.at_cap;
        out.torque_i = -a_i * s.value;
        out.torque_j = -a_j * s.value;
    }

    // Rolling (MODEL §3.3): δ_r += (ω_i − ω_j)(t − dt/2) span; τ_rr on i, −τ_rr on j.
    if let Some((k_r, mu_r, gamma_r, slot)) = rolling.constants(g) {
        let dr = &mut history[slot];
        *dr = *dr + (kin.half.w_i - kin.half.w_j) * span;
        // The rolling cap μ_r f_el has no dashpot: the weighted law shares it.
        let cap = mu_r * f_el;
        let s = capped_spring(
            k_r,
            gamma_r,
            cap,
            dr,
            kin.now.w_i - kin.now.w_j,
            weight.map(|w| OnsetWeight { weight: w, cap }),
        );
        out.rolling_moment = s.value;
        out.rolling_cap = cap;
        out.rolling_at_cap = s.at_cap;
        out.torque_i = out.torque_i + s.value;
        out.torque_j = out.torque_j - s.value;
    }

    out.force_on_j = [f_n * n[0] + out.f_t * t[0], f_n * n[1] + out.f_t * t[1]];
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_law_set_is_the_empty_scenario_section() {
        let parsed: LawConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(parsed, LawConfig::default());
    }

    #[test]
    fn history_is_declared_only_for_what_the_scene_uses() {
        let frictionless = LawConfig {
            tangential: TangentialConfig::None,
            ..Default::default()
        };
        assert_eq!(
            ContactLaws::compile(&frictionless).unwrap().history_len(),
            0
        );
        let plain = ContactLaws::compile(&LawConfig::default()).unwrap();
        assert_eq!(
            plain.layout(),
            HistoryLayout {
                tangential: Some(0),
                rolling: None,
                len: 1
            }
        );
        let rolling = LawConfig {
            rolling: RollingConfig::fixed(0.05, 0.0),
            ..Default::default()
        };
        let l = ContactLaws::compile(&rolling).unwrap().layout();
        assert_eq!(
            l,
            HistoryLayout {
                tangential: Some(0),
                rolling: Some(1),
                len: 2
            }
        );
    }

    /// Two d = 1 disks touching along n = (1, 0) with overlap `overlap`.
    fn touching(overlap: f64) -> ContactGeometry<f64> {
        ContactGeometry::from_separation([1.0 - overlap, 0.0], 0.5, 0.5).unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * b.abs().max(1e-300)
    }

    /// Issue #6: a 70° impact (gross sliding) whose first evaluation comes τ after the touch. The first force
    /// is the weighted law's, at its cap; the stored ξ is the plain law's spring, at the plain cap; and the
    /// next (ordinary) step is still at the cap, opposing the slip. Rescaling ξ with the weighted dashpot left
    /// (w − 1) γ_t v_t / k_t in it: for τ = 0.95 dt (w = 1.45) the next force came out at +1.93 against a cap
    /// of 1.99, with the slip instead of against it.
    #[test]
    fn a_contact_sliding_from_its_first_step_stores_the_plain_laws_spring() {
        let laws = ContactLaws::compile(&LawConfig::default()).unwrap();
        let sum = laws.summary().clone();
        let (k_n, mu, k_t) = (sum.k_n, sum.mu.unwrap(), sum.k_t.unwrap());
        assert_eq!(sum.gamma_t_ratio, Some(1.0));
        let (m_eff, dt) = (0.5, 1e-4);
        let gamma = laws.gamma_n(m_eff);
        let theta = 70.0_f64.to_radians();
        let (v_n, v_t) = (-theta.cos(), theta.sin());
        let motion = RelativeMotion {
            dv: [v_n, v_t],
            w_i: 0.0,
            w_j: 0.0,
        };
        let kin = Kinematics {
            half: motion,
            now: motion,
        };
        for tau_over_dt in [0.95, 0.65, 0.35, 0.05] {
            let g = touching(-v_n * tau_over_dt * dt);
            let tau = g.overlap / -v_n;
            let w = 0.5 + tau / dt;
            let mut history = vec![0.0; laws.history_len()];
            let first = laws.evaluate(&g, m_eff, &kin, &mut history, Advance { dt, fresh: true });
            let f_n_weighted = k_n * g.overlap - w * gamma * v_n;
            assert!(close(first.f_n, f_n_weighted), "τ/dt = {tau_over_dt}");
            assert!(first.sliding);
            assert!(close(first.f_t, -mu * f_n_weighted), "τ/dt = {tau_over_dt}");
            // ξ: the plain law at this time, −k_t ξ − γ_t v_t = −μ (k_n δ − γ_n v_n).
            let f_n_plain = k_n * g.overlap - gamma * v_n;
            let xi = (mu * f_n_plain - gamma * v_t) / k_t;
            assert!(
                close(history[0], xi),
                "τ/dt = {tau_over_dt}: ξ = {:e}, plain law {xi:e}",
                history[0]
            );

            let g2 = touching(g.overlap - v_n * dt);
            let second =
                laws.evaluate(&g2, m_eff, &kin, &mut history, Advance { dt, fresh: false });
            assert!(second.sliding, "τ/dt = {tau_over_dt}");
            assert!(
                second.f_t < 0.0 && close(second.f_t, -mu * second.f_n),
                "τ/dt = {tau_over_dt}: f_t = {:e}, μ f_n = {:e}",
                second.f_t,
                mu * second.f_n
            );
        }
    }

    /// The same rule for the rolling spring, with rolling damping: relative rotation ω_i − ω_j = 4 without
    /// slip, at the cap μ_r f_el from the first step. The spring (k_r (ω_i − ω_j) dt = 1e-3 a step) outgrows
    /// the cap (μ_r k_n |v_n| dt = 2.5e-4 a step), so the plain law stays at the cap on the second step.
    #[test]
    fn rolling_at_the_cap_from_the_first_step_stores_the_plain_laws_displacement() {
        let (l_c, gamma_r) = (0.05, 0.1);
        let cfg = LawConfig {
            rolling: RollingConfig::fixed(l_c, gamma_r),
            ..Default::default()
        };
        let laws = ContactLaws::compile(&cfg).unwrap();
        let slot = laws.layout().rolling.unwrap();
        let sum = laws.summary().clone();
        let (k_r, mu_r) = (sum.k_n * l_c * l_c, sum.mu.unwrap() * l_c);
        let (m_eff, dt, v_n, rate) = (0.5, 1e-4, -0.1, 4.0);
        // Counter-rotation ω_i = −ω_j: no tangential slip.
        let motion = RelativeMotion {
            dv: [v_n, 0.0],
            w_i: 0.5 * rate,
            w_j: -0.5 * rate,
        };
        let kin = Kinematics {
            half: motion,
            now: motion,
        };
        for tau_over_dt in [0.95, 0.05] {
            let g = touching(-v_n * tau_over_dt * dt);
            let w = 0.5 + (g.overlap / -v_n) / dt;
            let mut history = vec![0.0; laws.history_len()];
            let first = laws.evaluate(&g, m_eff, &kin, &mut history, Advance { dt, fresh: true });
            let cap = mu_r * sum.k_n * g.overlap;
            assert!(first.rolling_at_cap && w * gamma_r * rate > cap);
            assert!(close(first.rolling_moment, -cap));
            // −k_r δ_r − γ_r (ω_i − ω_j) = −cap with the unweighted dashpot.
            let dr = (cap - gamma_r * rate) / k_r;
            assert!(close(history[slot], dr), "τ/dt = {tau_over_dt}");

            let g2 = touching(g.overlap - v_n * dt);
            let second =
                laws.evaluate(&g2, m_eff, &kin, &mut history, Advance { dt, fresh: false });
            assert!(second.rolling_at_cap, "τ/dt = {tau_over_dt}");
            assert!(
                close(second.rolling_moment, -second.rolling_cap),
                "τ/dt = {tau_over_dt}: moment {:e}, cap {:e}",
                second.rolling_moment,
                second.rolling_cap
            );
        }
    }

    fn rolling_laws(rolling: RollingConfig) -> ContactLaws<f64> {
        ContactLaws::compile(&LawConfig {
            rolling,
            ..Default::default()
        })
        .unwrap()
    }

    /// Pure relative rotation ω_i − ω_j = `rate` (counter-rotation scaled so that v_t = 0 for these radii)
    /// at rest along n, over `steps` steps of `dt` from a fresh contact of `g`; returns the last response and
    /// the history.
    fn roll(
        laws: &ContactLaws<f64>,
        g: &ContactGeometry<f64>,
        rate: f64,
        steps: usize,
    ) -> (ContactResponse<f64>, Vec<f64>) {
        let (a_i, a_j) = g.lever_arms();
        // ω_i a_i + ω_j a_j = 0 and ω_i − ω_j = rate.
        let w_i = rate * a_j / (a_i + a_j);
        let motion = RelativeMotion {
            dv: [0.0, 0.0],
            w_i,
            w_j: w_i - rate,
        };
        let kin = Kinematics {
            half: motion,
            now: motion,
        };
        let mut history = vec![0.0; laws.history_len()];
        let mut out = ContactResponse::default();
        for k in 0..steps {
            out = laws.evaluate(
                g,
                0.5,
                &kin,
                &mut history,
                Advance {
                    dt: 1e-3,
                    fresh: k == 0,
                },
            );
        }
        (out, history)
    }

    /// `displacement = rolling_velocity` (MODEL §3.3): for two grains of the reference diameter d the kernel
    /// returns exactly what `spin` returns; for other radii k_r and γ_r scale by s² and the cap by s,
    /// s = R_eff/R_ref, while δ_r stays the accumulated relative rotation.
    #[test]
    fn rolling_velocity_scales_the_rolling_law_by_the_effective_radius() {
        for base in [
            RollingConfig::fixed(0.05, 0.0),
            RollingConfig::fixed(0.05, 0.2),
            RollingConfig::contact_length(rolling::ContactLengthRule::Chord, 0.0),
        ] {
            let spin = rolling_laws(base.clone());
            let velocity = rolling_laws(
                base.clone()
                    .with_displacement(RollingDisplacement::RollingVelocity),
            );
            assert_eq!(spin.layout(), velocity.layout());
            let slot = spin.layout().rolling.unwrap();
            let sum = spin.summary().clone();
            // Two d grains: bit for bit the same, below and at the cap.
            for rate in [0.01, 50.0] {
                let g = touching(1e-3);
                assert_eq!(roll(&spin, &g, rate, 20), roll(&velocity, &g, rate, 20));
            }
            // A d grain on a 0.1 d substrate disk, and an unequal free pair.
            for (r_i, r_j) in [(0.5, 0.05), (0.5, 0.3)] {
                let delta = 1e-3;
                let g =
                    ContactGeometry::from_separation([r_i + r_j - delta, 0.0], r_i, r_j).unwrap();
                let s = r_i * r_j / (r_i + r_j) / REFERENCE_RADIUS;
                let l_c = match base {
                    RollingConfig::Fixed { l_c, .. } => l_c,
                    _ => g.chord(),
                };
                let (k_r, cap) = (sum.k_n * l_c * l_c, sum.mu.unwrap() * l_c * sum.k_n * delta);
                let gamma_r = sum.gamma_r;
                // Below the cap: the spring holds rate · 20 dt (the onset advance is dt: v_n = 0).
                let (r, h) = roll(&velocity, &g, 0.01, 20);
                let dr = 0.01 * 20.0 * 1e-3;
                assert!(
                    close(h[slot], dr),
                    "{base:?} {r_i}/{r_j}: δ_r = {}",
                    h[slot]
                );
                assert!(!r.rolling_at_cap);
                assert!(
                    close(r.rolling_moment, -k_r * s * s * dr - gamma_r * s * s * 0.01),
                    "{base:?} {r_i}/{r_j}: M_r = {:e}",
                    r.rolling_moment
                );
                // At the cap: s μ_r f_el.
                let (r, _) = roll(&velocity, &g, 50.0, 20);
                assert!(r.rolling_at_cap);
                assert!(close(r.rolling_cap, s * cap), "{base:?} {r_i}/{r_j}");
                assert!(close(r.rolling_moment, -s * cap), "{base:?} {r_i}/{r_j}");
                // ... whereas spin keeps the reference values.
                let (r, _) = roll(&spin, &g, 50.0, 20);
                assert!(close(r.rolling_moment, -cap), "{base:?} {r_i}/{r_j}");
            }
        }
    }

    /// `substrate = false` (MODEL §3.3): contacts with a fixed grain get a law set without the rolling moment
    /// but with the same history layout, whose δ_r stays 0; free–free contacts keep the full law. By default
    /// there is no second law set.
    #[test]
    fn without_substrate_rolling_fixed_pairs_have_no_rolling_moment() {
        assert!(ContactLaws::compile(&LawConfig::default())
            .unwrap()
            .fixed_pairs()
            .is_none());
        assert!(rolling_laws(RollingConfig::fixed(0.05, 0.0))
            .fixed_pairs()
            .is_none());
        for displacement in [
            RollingDisplacement::Spin,
            RollingDisplacement::RollingVelocity,
        ] {
            let laws = rolling_laws(
                RollingConfig::fixed(0.05, 0.1)
                    .with_displacement(displacement)
                    .with_substrate(false),
            );
            let with_substrate =
                rolling_laws(RollingConfig::fixed(0.05, 0.1).with_displacement(displacement));
            let fixed = laws
                .fixed_pairs()
                .expect("a law set for fixed pairs")
                .to_precision::<f64>();
            assert_eq!(fixed.layout(), laws.layout());
            let slot = laws.layout().rolling.unwrap();
            let g = ContactGeometry::from_separation([0.549, 0.0], 0.5, 0.05).unwrap();
            for rate in [0.01, 50.0] {
                let (free, _) = roll(&laws, &g, rate, 20);
                assert_eq!((free, rate), (roll(&with_substrate, &g, rate, 20).0, rate));
                assert!(free.rolling_moment != 0.0);
                let (r, h) = roll(&fixed, &g, rate, 20);
                assert_eq!(h[slot], 0.0);
                assert_eq!(r.rolling_moment, 0.0);
                assert_eq!(r.rolling_cap, 0.0);
                assert!(!r.rolling_at_cap);
                // The tangential and normal laws are untouched.
                assert_eq!((r.f_n, r.f_t), (free.f_n, free.f_t));
                let (a_i, a_j) = g.lever_arms();
                assert_eq!((r.torque_i, r.torque_j), (-a_i * r.f_t, -a_j * r.f_t));
            }
            let f32_laws = laws.to_precision::<f32>();
            assert!(f32_laws.fixed_pairs().is_some_and(|l| !l.has_rolling()));
            assert_eq!(laws.summary().rolling_substrate, Some(false));
            assert_eq!(laws.summary().rolling_displacement, Some(displacement));
        }
    }

    #[test]
    fn rolling_without_friction_is_refused() {
        let cfg = LawConfig {
            tangential: TangentialConfig::None,
            rolling: RollingConfig::fixed(0.05, 0.0),
            ..Default::default()
        };
        assert_eq!(
            ContactLaws::compile(&cfg).unwrap_err().field,
            "laws.rolling"
        );
    }
}
