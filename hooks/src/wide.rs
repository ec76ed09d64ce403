//! The contact laws of four pairs at once, one pair in each f64 lane of an AVX register (MODEL §3.1–§3.3).
//!
//! Why: on a static pile the serial kernel waits on each contact's square root and the division of
//! 1/distance after it, and its length per pair keeps the next pair's chain out of the processor's window
//! (docs/SPEED.md, "Session 9" and "Session 10"). Four lanes share one `vsqrtpd` and one `vdivpd`, and
//! about a quarter of the arithmetic.
//!
//! **Same bits.** Every lane performs the operations of [`ContactLaws::evaluate_with_damping`] for a
//! contact that is not fresh, in the same order: IEEE addition, multiplication, division and square root
//! round the same in the vector units as in the scalar ones, no multiply-add is formed (only `avx` is
//! enabled, not `fma`), and each branch of the scalar kernel becomes a select between values computed the
//! same way. The tests below compare every lane with the scalar kernel bit for bit, in every regime:
//! apart, touching, sticking and sliding, below and at both caps, with and without rolling resistance.
//!
//! **Scope.** What the lanes do not cover stays with the scalar kernel:
//! - a contact's first evaluation (`fresh`, with the onset weight of MODEL §4): the caller evaluates
//!   those pairs one by one; on a pile they are a small share of the touching pairs;
//! - law sets without tangential friction, with the chord rule, with the `rolling_velocity` reading, or
//!   with a law set of their own for fixed pairs (`substrate: false`): [`ContactLaws::wide`] is `None` and
//!   the caller runs the scalar loop. The study's three models (`none`, `fixed`, `contact_length` with
//!   the overlap rule) are covered.

use crate::law::ContactLaws;
use crate::rolling::{ContactLength, ContactLengthRule, RollingDisplacement};

/// The constants of a law set the lanes evaluate, resolved once from a [`ContactLaws`] (see the module
/// docs for which law sets have one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WideLaws {
    k_n: f64,
    mu: f64,
    k_t: f64,
    gamma_ratio: f64,
    rolling: WideRolling,
    /// History slot of the tangential spring ξ.
    pub tangential_slot: usize,
    /// History slot of the rolling displacement δ_r, if the law set has rolling resistance.
    pub rolling_slot: Option<usize>,
}

/// The rolling law of a [`WideLaws`] (spin reading only, MODEL §3.3).
#[derive(Clone, Copy, Debug, PartialEq)]
enum WideRolling {
    None,
    /// l_c fixed: k_r and μ_r constants, γ_r the rolling damping.
    Fixed {
        k_r: f64,
        mu_r: f64,
        gamma_r: f64,
    },
    /// l_c = δ: k_r = k_n δ², μ_r = μ δ.
    Overlap {
        k_n: f64,
        mu: f64,
        gamma_r: f64,
    },
}

impl ContactLaws<f64> {
    /// The lanes' form of this law set, or `None` where the scalar kernel must do it (module docs).
    pub fn wide(&self) -> Option<WideLaws> {
        let tan = self.tangential?;
        if self.fixed_pairs.is_some() {
            return None;
        }
        let (rolling, rolling_slot) = match &self.rolling {
            None => (WideRolling::None, None),
            Some(r) if r.displacement == RollingDisplacement::Spin => {
                let law = match r.length {
                    ContactLength::Fixed { k_r, mu_r } => WideRolling::Fixed {
                        k_r,
                        mu_r,
                        gamma_r: r.gamma_r,
                    },
                    ContactLength::Rule(ContactLengthRule::Overlap) => WideRolling::Overlap {
                        k_n: r.k_n,
                        mu: r.mu,
                        gamma_r: r.gamma_r,
                    },
                    ContactLength::Rule(ContactLengthRule::Chord) => return None,
                };
                (law, Some(r.slot))
            }
            Some(_) => return None,
        };
        Some(WideLaws {
            k_n: self.k_n,
            mu: tan.mu,
            k_t: tan.k_t,
            gamma_ratio: tan.gamma_ratio,
            rolling,
            tangential_slot: tan.slot,
            rolling_slot,
        })
    }
}

#[cfg(target_arch = "x86_64")]
pub use lanes::{respond, MotionLanes, PairLanes, ResponseLanes};

#[cfg(target_arch = "x86_64")]
mod lanes {
    use super::{WideLaws, WideRolling};
    use std::arch::x86_64::*;

    /// Relative motion of four pairs (one [`RelativeMotion`](crate::RelativeMotion) per lane).
    #[derive(Clone, Copy, Debug)]
    pub struct MotionLanes {
        /// v_j − v_i, x.
        pub dvx: __m256d,
        /// v_j − v_i, y.
        pub dvy: __m256d,
        /// ω_i.
        pub w_i: __m256d,
        /// ω_j.
        pub w_j: __m256d,
    }

    /// Four pairs' inputs: what [`ContactLaws::evaluate_with_damping`](crate::ContactLaws) reads, one pair a
    /// lane.
    #[derive(Clone, Copy, Debug)]
    pub struct PairLanes {
        /// x_j − x_i.
        pub dx: __m256d,
        /// y_j − y_i.
        pub dy: __m256d,
        /// Velocities at t − dt/2 (the histories advance with them).
        pub half: MotionLanes,
        /// Predicted velocities at t (the dashpots).
        pub now: MotionLanes,
        /// R_i.
        pub r_i: __m256d,
        /// R_j.
        pub r_j: __m256d,
        /// γ_n of the pair.
        pub gamma_n: __m256d,
        /// Tangential spring ξ before this step.
        pub xi: __m256d,
        /// Rolling displacement δ_r before this step (ignored without rolling resistance).
        pub dr: __m256d,
    }

    /// Four pairs' results. A lane whose `touching` mask is clear holds no result (its history values
    /// are the ones it came with).
    #[derive(Clone, Copy, Debug)]
    pub struct ResponseLanes {
        /// All ones where the pair touches (`ContactGeometry::from_separation` is `Some`).
        pub touching: __m256d,
        /// Force on j, x.
        pub fx: __m256d,
        /// Force on j, y.
        pub fy: __m256d,
        /// Torque on i.
        pub torque_i: __m256d,
        /// Torque on j.
        pub torque_j: __m256d,
        /// Overlap δ.
        pub overlap: __m256d,
        /// Tangential force f_t.
        pub f_t: __m256d,
        /// Coulomb cap μ f_n.
        pub friction_cap: __m256d,
        /// Rolling moment (0 without rolling resistance).
        pub rolling_moment: __m256d,
        /// Rolling cap (0 without rolling resistance).
        pub rolling_cap: __m256d,
        /// ξ after this step.
        pub xi: __m256d,
        /// δ_r after this step.
        pub dr: __m256d,
    }

    /// The sign bit of each lane.
    #[inline(always)]
    fn sign() -> __m256d {
        unsafe { _mm256_set1_pd(-0.0) }
    }

    /// −x (`f64::neg`: the sign bit flipped).
    #[inline]
    #[target_feature(enable = "avx")]
    fn neg(x: __m256d) -> __m256d {
        _mm256_xor_pd(x, sign())
    }

    /// |x| (`f64::abs`: the sign bit cleared).
    #[inline]
    #[target_feature(enable = "avx")]
    fn abs(x: __m256d) -> __m256d {
        _mm256_andnot_pd(sign(), x)
    }

    /// `magnitude.copysign(sign_of)`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn copysign(magnitude: __m256d, sign_of: __m256d) -> __m256d {
        _mm256_or_pd(abs(magnitude), _mm256_and_pd(sign_of, sign()))
    }

    /// `if mask { a } else { b }` lane by lane.
    #[inline]
    #[target_feature(enable = "avx")]
    fn select(mask: __m256d, a: __m256d, b: __m256d) -> __m256d {
        _mm256_blendv_pd(b, a, mask)
    }

    /// `v[0] u[0] + v[1] u[1]`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn dot(vx: __m256d, vy: __m256d, ux: __m256d, uy: __m256d) -> __m256d {
        _mm256_add_pd(_mm256_mul_pd(vx, ux), _mm256_mul_pd(vy, uy))
    }

    /// The capped spring-dashpot of `slider::capped_spring` without an onset weight: the response and the
    /// advanced history `s`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn capped_spring(
        k: __m256d,
        gamma: __m256d,
        cap: __m256d,
        s: __m256d,
        rate: __m256d,
    ) -> (__m256d, __m256d) {
        let damping = _mm256_mul_pd(gamma, rate);
        let spring = _mm256_mul_pd(neg(k), s);
        let trial = _mm256_sub_pd(spring, damping);
        let at_cap = _mm256_cmp_pd::<_CMP_GT_OQ>(abs(trial), cap);
        let capped = copysign(cap, trial);
        let rescaled = _mm256_div_pd(neg(_mm256_add_pd(capped, damping)), k);
        (select(at_cap, capped, trial), select(at_cap, rescaled, s))
    }

    /// [`ContactLaws::evaluate_with_damping`](crate::ContactLaws::evaluate_with_damping) of four pairs that
    /// are not fresh, with a step `dt` > 0, preceded by `ContactGeometry::from_separation` (its touching
    /// test is the `touching` mask).
    ///
    /// # Safety
    /// The machine must have AVX (`is_x86_feature_detected!("avx")`).
    #[inline]
    #[target_feature(enable = "avx")]
    pub fn respond(laws: &WideLaws, p: &PairLanes, dt: f64) -> ResponseLanes {
        let zero = _mm256_setzero_pd();
        let dt = _mm256_set1_pd(dt);
        // Geometry (MODEL §3): touching unless d² ≥ (R_i + R_j)² or d² ≤ 0 (a NaN touches, as there).
        let reach = _mm256_add_pd(p.r_i, p.r_j);
        let d2 = dot(p.dx, p.dy, p.dx, p.dy);
        let apart = _mm256_or_pd(
            _mm256_cmp_pd::<_CMP_GE_OQ>(d2, _mm256_mul_pd(reach, reach)),
            _mm256_cmp_pd::<_CMP_LE_OQ>(d2, zero),
        );
        let touching = _mm256_andnot_pd(apart, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)));
        let distance = _mm256_sqrt_pd(d2);
        let inv = _mm256_div_pd(_mm256_set1_pd(1.0), distance);
        let (nx, ny) = (_mm256_mul_pd(p.dx, inv), _mm256_mul_pd(p.dy, inv));
        let overlap = _mm256_sub_pd(reach, distance);
        let (tx, ty) = (neg(ny), nx);
        let half_overlap = _mm256_mul_pd(overlap, _mm256_set1_pd(0.5));
        let (a_i, a_j) = (
            _mm256_sub_pd(p.r_i, half_overlap),
            _mm256_sub_pd(p.r_j, half_overlap),
        );
        let v_n = dot(p.now.dvx, p.now.dvy, nx, ny);

        // Normal (§3.1): f_n = max(0, k_n δ − 1·γ_n v_n); `max` returns 0 for −0 and NaN, as f64::max here.
        let f_el = _mm256_mul_pd(_mm256_set1_pd(laws.k_n), overlap);
        let damping_n = _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(1.0), p.gamma_n), v_n);
        let f_n = _mm256_max_pd(_mm256_sub_pd(f_el, damping_n), zero);

        // Tangential (§3.2): ξ += v_t(t − dt/2) dt; dashpot on v_t(t).
        let lever = |m: &super::lanes::MotionLanes| {
            _mm256_add_pd(_mm256_mul_pd(m.w_i, a_i), _mm256_mul_pd(m.w_j, a_j))
        };
        let v_t_half = _mm256_sub_pd(dot(p.half.dvx, p.half.dvy, tx, ty), lever(&p.half));
        let v_t_now = _mm256_sub_pd(dot(p.now.dvx, p.now.dvy, tx, ty), lever(&p.now));
        let xi = _mm256_add_pd(p.xi, _mm256_mul_pd(v_t_half, dt));
        let friction_cap = _mm256_mul_pd(_mm256_set1_pd(laws.mu), f_n);
        let (f_t, xi) = capped_spring(
            _mm256_set1_pd(laws.k_t),
            _mm256_mul_pd(_mm256_set1_pd(laws.gamma_ratio), p.gamma_n),
            friction_cap,
            xi,
            v_t_now,
        );
        let mut torque_i = _mm256_mul_pd(neg(a_i), f_t);
        let mut torque_j = _mm256_mul_pd(neg(a_j), f_t);

        // Rolling (§3.3): δ_r += (ω_i − ω_j)(t − dt/2) dt; τ_rr on i, −τ_rr on j.
        let (k_r, mu_r, gamma_r) = match laws.rolling {
            WideRolling::None => (zero, zero, zero),
            WideRolling::Fixed { k_r, mu_r, gamma_r } => (
                _mm256_set1_pd(k_r),
                _mm256_set1_pd(mu_r),
                _mm256_set1_pd(gamma_r),
            ),
            WideRolling::Overlap { k_n, mu, gamma_r } => (
                _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(k_n), overlap), overlap),
                _mm256_mul_pd(_mm256_set1_pd(mu), overlap),
                _mm256_set1_pd(gamma_r),
            ),
        };
        let (mut rolling_moment, mut rolling_cap, mut dr) = (zero, zero, p.dr);
        if laws.rolling != WideRolling::None {
            let advanced = _mm256_add_pd(
                p.dr,
                _mm256_mul_pd(_mm256_sub_pd(p.half.w_i, p.half.w_j), dt),
            );
            rolling_cap = _mm256_mul_pd(mu_r, f_el);
            (rolling_moment, dr) = capped_spring(
                k_r,
                gamma_r,
                rolling_cap,
                advanced,
                _mm256_sub_pd(p.now.w_i, p.now.w_j),
            );
            torque_i = _mm256_add_pd(torque_i, rolling_moment);
            torque_j = _mm256_sub_pd(torque_j, rolling_moment);
        }

        ResponseLanes {
            touching,
            fx: _mm256_add_pd(_mm256_mul_pd(f_n, nx), _mm256_mul_pd(f_t, tx)),
            fy: _mm256_add_pd(_mm256_mul_pd(f_n, ny), _mm256_mul_pd(f_t, ty)),
            torque_i,
            torque_j,
            overlap,
            f_t,
            friction_cap,
            rolling_moment,
            rolling_cap,
            xi,
            dr,
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::geometry::ContactGeometry;
    use crate::law::{Advance, Kinematics, LawConfig, RelativeMotion};
    use crate::rolling::{ContactLengthRule, RollingConfig};
    use crate::tangential::TangentialConfig;
    use std::arch::x86_64::*;

    /// A small deterministic generator (the tests need no rand).
    struct Lcg(u64);
    impl Lcg {
        fn unit(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn within(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.unit()
        }
    }

    /// One pair's inputs, drawn to land in the regime `regime` picks: 0 apart, 1 sticking, 2 sliding
    /// (large history), 3 at the rolling cap (large δ_r), 4 separating fast (f_n clipped to 0), 5 exactly
    /// at contact distance (apart), 6 on top of each other (d² = 0: apart).
    #[derive(Clone, Copy, Debug)]
    struct Pair {
        dx: [f64; 2],
        half: RelativeMotion<f64>,
        now: RelativeMotion<f64>,
        r: [f64; 2],
        gamma_n: f64,
        history: [f64; 2],
    }

    fn draw(rng: &mut Lcg, regime: u32) -> Pair {
        let r = [rng.within(0.45, 0.55), rng.within(0.04, 0.55)];
        let reach = r[0] + r[1];
        let angle = rng.within(0.0, std::f64::consts::TAU);
        let distance = match regime {
            0 => reach * rng.within(1.0001, 1.3),
            5 => reach,
            6 => 0.0,
            _ => reach * rng.within(0.9, 0.99999),
        };
        let motion = |rng: &mut Lcg, scale: f64| RelativeMotion {
            dv: [rng.within(-scale, scale), rng.within(-scale, scale)],
            w_i: rng.within(-scale, scale),
            w_j: rng.within(-scale, scale),
        };
        let scale = if regime == 4 { 50.0 } else { 1.0 };
        let half = motion(rng, scale);
        let mut now = motion(rng, scale);
        if regime == 4 {
            // Separating along the normal, fast enough that the dashpot exceeds the spring.
            now.dv = [angle.cos() * 80.0, angle.sin() * 80.0];
        }
        let history = match regime {
            2 => [rng.within(-1.0, 1.0), rng.within(-1e-3, 1e-3)],
            3 => [rng.within(-1e-4, 1e-4), rng.within(-2.0, 2.0)],
            _ => [rng.within(-1e-4, 1e-4), rng.within(-1e-5, 1e-5)],
        };
        Pair {
            dx: [distance * angle.cos(), distance * angle.sin()],
            half,
            now,
            r,
            gamma_n: rng.within(0.0, 30.0),
            history,
        }
    }

    fn law_sets() -> Vec<LawConfig> {
        let with = |rolling| LawConfig {
            rolling,
            ..Default::default()
        };
        let mut sets = vec![
            with(RollingConfig::None),
            with(RollingConfig::fixed(0.05, 0.0)),
            with(RollingConfig::contact_length(
                ContactLengthRule::Overlap,
                0.0,
            )),
        ];
        // A rolling damping γ_r > 0 and a stiffer, rougher tangential law.
        let mut damped = with(RollingConfig::fixed(0.08, 0.7));
        damped.tangential = TangentialConfig::CundallStrack {
            mu: 0.9,
            k_t: Some(900.0),
            gamma_t_ratio: 0.3,
        };
        sets.push(damped);
        let mut overlap_damped = with(RollingConfig::contact_length(
            ContactLengthRule::Overlap,
            0.4,
        ));
        overlap_damped.onset_correction = false;
        sets.push(overlap_damped);
        sets
    }

    fn lanes(p: &[Pair; 4], laws: &WideLaws) -> PairLanes {
        let v = |f: &dyn Fn(&Pair) -> f64| unsafe {
            _mm256_set_pd(f(&p[3]), f(&p[2]), f(&p[1]), f(&p[0]))
        };
        let motion = |half: bool| MotionLanes {
            dvx: v(&|q| if half { q.half.dv[0] } else { q.now.dv[0] }),
            dvy: v(&|q| if half { q.half.dv[1] } else { q.now.dv[1] }),
            w_i: v(&|q| if half { q.half.w_i } else { q.now.w_i }),
            w_j: v(&|q| if half { q.half.w_j } else { q.now.w_j }),
        };
        let (ts, rs) = (laws.tangential_slot, laws.rolling_slot);
        PairLanes {
            dx: v(&|q| q.dx[0]),
            dy: v(&|q| q.dx[1]),
            half: motion(true),
            now: motion(false),
            r_i: v(&|q| q.r[0]),
            r_j: v(&|q| q.r[1]),
            gamma_n: v(&|q| q.gamma_n),
            xi: v(&|q| q.history[ts]),
            dr: v(&|q| rs.map_or(0.0, |s| q.history[s])),
        }
    }

    fn lane(x: __m256d, l: usize) -> f64 {
        let mut out = [0.0; 4];
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), x) };
        out[l]
    }

    /// Every lane against the scalar kernel, bit for bit, over 4000 pairs per law set in every regime; and
    /// every regime is reached (so that no comparison is vacuous).
    #[test]
    fn every_lane_is_the_scalar_kernel_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this machine: the lanes cannot run");
            return;
        }
        for cfg in law_sets() {
            let scalar = ContactLaws::compile(&cfg).unwrap();
            let wide = scalar.wide().expect("the study's law sets have lanes");
            let mut rng = Lcg(7);
            let (mut touching, mut sliding, mut rolling_capped, mut clipped) = (0, 0, 0, 0);
            for round in 0..1000 {
                let pairs: [Pair; 4] =
                    std::array::from_fn(|l| draw(&mut rng, (round * 4 + l as u32) % 7));
                let dt = 1e-3 * (1.0 + (round % 3) as f64);
                let out = unsafe { respond(&wide, &lanes(&pairs, &wide), dt) };
                for (l, p) in pairs.iter().enumerate() {
                    let geom = ContactGeometry::from_separation(p.dx, p.r[0], p.r[1]);
                    let touches = lane(out.touching, l).to_bits() != 0;
                    assert_eq!(touches, geom.is_some(), "{cfg:?} {p:?}");
                    let Some(geom) = geom else { continue };
                    touching += 1;
                    let mut h = p.history;
                    let kin = Kinematics {
                        half: p.half,
                        now: p.now,
                    };
                    let r = scalar.evaluate_with_damping(
                        &geom,
                        p.gamma_n,
                        &kin,
                        &mut h[..scalar.history_len()],
                        Advance { dt, fresh: false },
                    );
                    sliding += usize::from(r.sliding);
                    rolling_capped += usize::from(r.rolling_at_cap);
                    clipped += usize::from(r.f_n == 0.0);
                    let same = |name: &str, wide: __m256d, scalar: f64| {
                        assert_eq!(
                            lane(wide, l).to_bits(),
                            scalar.to_bits(),
                            "{name}: lane {} vs scalar {scalar}, {cfg:?} {p:?}",
                            lane(wide, l)
                        )
                    };
                    same("fx", out.fx, r.force_on_j[0]);
                    same("fy", out.fy, r.force_on_j[1]);
                    same("torque_i", out.torque_i, r.torque_i);
                    same("torque_j", out.torque_j, r.torque_j);
                    same("overlap", out.overlap, geom.overlap);
                    same("f_t", out.f_t, r.f_t);
                    same("friction_cap", out.friction_cap, r.friction_cap);
                    same("rolling_moment", out.rolling_moment, r.rolling_moment);
                    same("rolling_cap", out.rolling_cap, r.rolling_cap);
                    same("xi", out.xi, h[wide.tangential_slot]);
                    if let Some(s) = wide.rolling_slot {
                        same("dr", out.dr, h[s]);
                    }
                }
            }
            assert!(touching > 2000 && sliding > 300 && clipped > 100, "{cfg:?}");
            if wide.rolling_slot.is_some() {
                assert!(
                    rolling_capped > 100,
                    "{cfg:?}: {rolling_capped} at the rolling cap"
                );
            }
        }
    }

    #[test]
    fn law_sets_beyond_the_lanes_have_none() {
        let chord = LawConfig {
            rolling: RollingConfig::contact_length(ContactLengthRule::Chord, 0.0),
            ..Default::default()
        };
        let frictionless = LawConfig {
            tangential: TangentialConfig::None,
            ..Default::default()
        };
        let no_substrate = LawConfig {
            rolling: RollingConfig::fixed(0.05, 0.0).with_substrate(false),
            ..Default::default()
        };
        for cfg in [chord, frictionless, no_substrate] {
            assert!(
                ContactLaws::compile(&cfg).unwrap().wide().is_none(),
                "{cfg:?}"
            );
        }
        let plain = ContactLaws::compile(&LawConfig::default()).unwrap();
        assert!(plain.wide().is_some());
    }
}
