//! The contact kernel over a block of pairs, branch-free, for engines that evaluate many pairs per step.
//!
//! [`ContactLaws::evaluate_block`] computes for every lane of a [`PairBlock`] exactly what
//! [`ContactLaws::evaluate_with_damping`] computes for one pair (after [`ContactGeometry::from_separation`]):
//! the same IEEE operations in the same order, bit for bit. Where the one-pair kernel branches (touching or
//! not, fresh, onset weight, at the cap, which rolling law) the block kernel computes both sides and selects,
//! so that a lane's result never depends on its neighbours and the loop vectorises. A lane that does not touch
//! gets `touching = false` and garbage elsewhere (its history is dead, MODEL §4: never read again).
//!
//! Why the selects give the one-pair bits: an unweighted evaluation is the weighted one with w = 1, and
//! `1 × x = x` exactly, so `f_n` then equals the plain law's `f_n_plain` and the weighted slider equals the
//! plain one; optional laws are compile-time constants of the instantiation (no dispatch per pair); and a
//! quantity the one-pair kernel leaves alone is selected, never "added as zero" (−0 + 0 = +0).
//!
//! Rust never contracts `a * b + c` into a fused multiply-add, and IEEE +, −, ×, ÷ and √ are correctly
//! rounded in vector lanes as in scalar registers, so the AVX2 instantiation (chosen at run time,
//! `is_x86_feature_detected!`) and the portable one give the same bits: `tests` checks both against
//! [`ContactLaws::evaluate_with_damping`] over every regime.

use crate::geometry::ContactGeometry;
use crate::law::ContactLaws;
use crate::real::Real;
use crate::rolling::{ContactLength, ContactLengthRule, RollingDisplacement};

/// Lanes of a [`PairBlock`].
pub const BLOCK: usize = 64;

/// Up to [`BLOCK`] pairs as structure of arrays: the inputs (filled by the engine), the histories (read and
/// written back) and the outputs. Unused lanes must hold a non-touching separation (e.g. [`Self::pad`]).
#[derive(Clone, Debug)]
pub struct PairBlock<F> {
    /// Separation x_j − x_i, x.
    pub dx: [F; BLOCK],
    /// Separation, y.
    pub dy: [F; BLOCK],
    /// R_i.
    pub r_i: [F; BLOCK],
    /// R_j.
    pub r_j: [F; BLOCK],
    /// γ_n of the pair.
    pub gamma_n: [F; BLOCK],
    /// Half-step v_j − v_i, x (advances the springs).
    pub half_dvx: [F; BLOCK],
    /// Half-step v_j − v_i, y.
    pub half_dvy: [F; BLOCK],
    /// Half-step ω_i.
    pub half_wi: [F; BLOCK],
    /// Half-step ω_j.
    pub half_wj: [F; BLOCK],
    /// Predicted v_j − v_i, x (dashpots).
    pub now_dvx: [F; BLOCK],
    /// Predicted v_j − v_i, y.
    pub now_dvy: [F; BLOCK],
    /// Predicted ω_i.
    pub now_wi: [F; BLOCK],
    /// Predicted ω_j.
    pub now_wj: [F; BLOCK],
    /// The contact is fresh (its history, zero, was just created).
    pub fresh: [bool; BLOCK],
    /// The pair touches a fixed grain (takes [`ContactLaws::fixed_pairs`] when there is one).
    pub touches_fixed: [bool; BLOCK],
    /// Tangential spring ξ: in, then out (unused without friction).
    pub xi: [F; BLOCK],
    /// Rolling displacement δ_r: in, then out (unused without rolling resistance).
    pub dr: [F; BLOCK],
    /// Out: the pair touches.
    pub touching: [bool; BLOCK],
    /// Out: force on j, x.
    pub fx: [F; BLOCK],
    /// Out: force on j, y.
    pub fy: [F; BLOCK],
    /// Out: torque on i.
    pub torque_i: [F; BLOCK],
    /// Out: torque on j.
    pub torque_j: [F; BLOCK],
    /// Out: overlap δ.
    pub overlap: [F; BLOCK],
    /// Out: |f_t| ≥ `near` × the Coulomb cap (> 0).
    pub sliding: [bool; BLOCK],
    /// Out: |M_r| ≥ `near` × the rolling cap (> 0).
    pub rolling_at_cap: [bool; BLOCK],
}

impl<F: Real> Default for PairBlock<F> {
    fn default() -> Self {
        let z = [F::zero(); BLOCK];
        Self {
            dx: z,
            dy: z,
            r_i: z,
            r_j: z,
            gamma_n: z,
            half_dvx: z,
            half_dvy: z,
            half_wi: z,
            half_wj: z,
            now_dvx: z,
            now_dvy: z,
            now_wi: z,
            now_wj: z,
            fresh: [false; BLOCK],
            touches_fixed: [false; BLOCK],
            xi: z,
            dr: z,
            touching: [false; BLOCK],
            fx: z,
            fy: z,
            torque_i: z,
            torque_j: z,
            overlap: z,
            sliding: [false; BLOCK],
            rolling_at_cap: [false; BLOCK],
        }
    }
}

impl<F: Real> PairBlock<F> {
    /// Makes lanes `from..BLOCK` non-touching (zero separation), for a partly filled block.
    pub fn pad(&mut self, from: usize) {
        for k in from..BLOCK {
            self.dx[k] = F::zero();
            self.dy[k] = F::zero();
        }
    }
}

/// The inputs of one pair for [`LaneKernel::eval`]: the fields of [`PairBlock`] of one lane.
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneIn<F> {
    /// Separation x_j − x_i, x.
    pub dx: F,
    /// Separation, y.
    pub dy: F,
    /// R_i.
    pub r_i: F,
    /// R_j.
    pub r_j: F,
    /// γ_n of the pair.
    pub gamma_n: F,
    /// Half-step v_j − v_i, x.
    pub half_dvx: F,
    /// Half-step v_j − v_i, y.
    pub half_dvy: F,
    /// Half-step ω_i.
    pub half_wi: F,
    /// Half-step ω_j.
    pub half_wj: F,
    /// Predicted v_j − v_i, x.
    pub now_dvx: F,
    /// Predicted v_j − v_i, y.
    pub now_dvy: F,
    /// Predicted ω_i.
    pub now_wi: F,
    /// Predicted ω_j.
    pub now_wj: F,
    /// Fresh contact (zero history).
    pub fresh: bool,
    /// The pair touches a fixed grain.
    pub touches_fixed: bool,
}

/// The outputs of one pair ([`PairBlock`]'s output fields of one lane).
#[derive(Clone, Copy, Debug, Default)]
pub struct LaneOut<F> {
    /// The pair touches (otherwise the rest is garbage).
    pub touching: bool,
    /// Force on j, x.
    pub fx: F,
    /// Force on j, y.
    pub fy: F,
    /// Torque on i.
    pub torque_i: F,
    /// Torque on j.
    pub torque_j: F,
    /// Overlap δ.
    pub overlap: F,
    /// At the Coulomb cap (within `near`).
    pub sliding: bool,
    /// At the rolling cap (within `near`).
    pub rolling_at_cap: bool,
}

/// The block kernel's lane for one law combination, chosen once per force loop
/// ([`ContactLaws::with_lane_kernel`]): a scene pays only for the laws it enables, with no dispatch per pair.
pub trait LaneKernel<F>: Copy {
    /// One pair: what [`ContactLaws::evaluate_with_damping`] gives it, bit for bit (histories `xi`, `dr`
    /// advanced in place; unused ones untouched), at time step `dt` with the cap margin `near`.
    fn eval(&self, inp: &LaneIn<F>, xi: &mut F, dr: &mut F, dt: F, near: F) -> LaneOut<F>;
}

/// What runs with the law set's [`LaneKernel`] ([`ContactLaws::with_lane_kernel`]).
pub trait LaneVisitor<F> {
    /// What the visit returns.
    type Output;
    /// Runs with kernel `k`, monomorphised for the law combination.
    fn visit<K: LaneKernel<F>>(self, k: K) -> Self::Output;
}

/// The [`LaneKernel`] of one law combination.
#[derive(Clone, Copy)]
struct Lane<F, const TAN: bool, const ROLL: u8, const RV: bool>(Params<F>);

impl<F: Real, const TAN: bool, const ROLL: u8, const RV: bool> LaneKernel<F>
    for Lane<F, TAN, ROLL, RV>
{
    #[inline(always)]
    fn eval(&self, inp: &LaneIn<F>, xi: &mut F, dr: &mut F, dt: F, near: F) -> LaneOut<F> {
        lane::<F, TAN, ROLL, RV, true>(&self.0, inp, xi, dr, dt, near)
    }
}

/// The rolling law of an instantiation.
const ROLL_NONE: u8 = 0;
const ROLL_FIXED: u8 = 1;
const ROLL_CHORD: u8 = 2;
const ROLL_OVERLAP: u8 = 3;

/// The law set's parameters as the block kernel reads them (zero where a law is absent).
#[derive(Clone, Copy)]
struct Params<F> {
    k_n: F,
    onset: bool,
    mu: F,
    k_t: F,
    gamma_ratio: F,
    k_r: F,
    mu_r: F,
    roll_k_n: F,
    roll_mu: F,
    gamma_r: F,
    inv_r_ref: F,
    /// Contacts with a fixed grain carry no rolling moment (`fixed_pairs`).
    fixed_without_rolling: bool,
}

impl<F: Real> ContactLaws<F> {
    /// [`Self::evaluate_with_damping`] over every lane of `b` with `Advance { dt, fresh: b.fresh[k] }`
    /// (module docs), bit for bit; `near` = 1 − the margin at which a force counts as at its cap. Lanes
    /// that touch get their histories advanced in `b.xi`, `b.dr`; the rolling slot of a pair with a fixed
    /// grain under [`Self::fixed_pairs`] is left as it was.
    pub fn evaluate_block(&self, b: &mut PairBlock<F>, dt: F, near: F) {
        self.evaluate_block_on(b, dt, near, avx2());
    }

    /// [`Self::evaluate_block`] on the AVX2 instantiation or not (`avx2` must only be true where
    /// [`block_kernel_uses_avx2`]).
    fn evaluate_block_on(&self, b: &mut PairBlock<F>, dt: F, near: F, avx2: bool) {
        let (p, tan, kind, rv) = self.block_params();
        // One instantiation per law combination (rolling needs friction: `compile` refuses it without).
        macro_rules! go {
            ($tan:expr, $roll:expr, $rv:expr) => {
                dispatch::<F, $tan, $roll, $rv>(b, &p, dt, near, avx2)
            };
        }
        match (tan, kind, rv) {
            (false, _, _) => go!(false, ROLL_NONE, false),
            (true, ROLL_NONE, _) => go!(true, ROLL_NONE, false),
            (true, ROLL_FIXED, false) => go!(true, ROLL_FIXED, false),
            (true, ROLL_FIXED, true) => go!(true, ROLL_FIXED, true),
            (true, ROLL_CHORD, false) => go!(true, ROLL_CHORD, false),
            (true, ROLL_CHORD, true) => go!(true, ROLL_CHORD, true),
            (true, _, false) => go!(true, ROLL_OVERLAP, false),
            (true, _, true) => go!(true, ROLL_OVERLAP, true),
        }
    }

    /// Runs `v` with the [`LaneKernel`] of this law set's combination (tangential law or not, which rolling
    /// law, which rolling displacement), monomorphised: the per-pair counterpart of
    /// [`Self::evaluate_block`], for engines whose loop evaluates only touching pairs one by one.
    pub fn with_lane_kernel<V: LaneVisitor<F>>(&self, v: V) -> V::Output {
        let (p, tan, kind, rv) = self.block_params();
        match (tan, kind, rv) {
            (false, _, _) => v.visit(Lane::<F, false, ROLL_NONE, false>(p)),
            (true, ROLL_NONE, _) => v.visit(Lane::<F, true, ROLL_NONE, false>(p)),
            (true, ROLL_FIXED, false) => v.visit(Lane::<F, true, ROLL_FIXED, false>(p)),
            (true, ROLL_FIXED, true) => v.visit(Lane::<F, true, ROLL_FIXED, true>(p)),
            (true, ROLL_CHORD, false) => v.visit(Lane::<F, true, ROLL_CHORD, false>(p)),
            (true, ROLL_CHORD, true) => v.visit(Lane::<F, true, ROLL_CHORD, true>(p)),
            (true, _, false) => v.visit(Lane::<F, true, ROLL_OVERLAP, false>(p)),
            (true, _, true) => v.visit(Lane::<F, true, ROLL_OVERLAP, true>(p)),
        }
    }

    /// The block kernel's parameters and law combination: (params, has friction, rolling kind, rolling
    /// velocity).
    fn block_params(&self) -> (Params<F>, bool, u8, bool) {
        let tan = self.tangential_params();
        let (length, roll) = match self.rolling_params() {
            Some((length, p)) => (Some(length), Some(p)),
            None => (None, None),
        };
        let (k_r, mu_r) = match length {
            Some(ContactLength::Fixed { k_r, mu_r }) => (k_r, mu_r),
            _ => (F::zero(), F::zero()),
        };
        let p = Params {
            k_n: self.k_n(),
            onset: self.onset_correction(),
            mu: tan.map_or(F::zero(), |t| t.0),
            k_t: tan.map_or(F::zero(), |t| t.1),
            gamma_ratio: tan.map_or(F::zero(), |t| t.2),
            k_r,
            mu_r,
            roll_k_n: roll.map_or(F::zero(), |r| r.0),
            roll_mu: roll.map_or(F::zero(), |r| r.1),
            gamma_r: roll.map_or(F::zero(), |r| r.2),
            inv_r_ref: roll.map_or(F::zero(), |r| r.3),
            fixed_without_rolling: self.fixed_pairs().is_some(),
        };
        let rv = roll.is_some_and(|r| r.4 == RollingDisplacement::RollingVelocity);
        let kind = match length {
            None => ROLL_NONE,
            Some(ContactLength::Fixed { .. }) => ROLL_FIXED,
            Some(ContactLength::Rule(ContactLengthRule::Chord)) => ROLL_CHORD,
            Some(ContactLength::Rule(ContactLengthRule::Overlap)) => ROLL_OVERLAP,
        };
        (p, tan.is_some(), kind, rv)
    }
}

/// Whether [`ContactLaws::evaluate_block`] runs its AVX2 instantiation on this machine.
pub fn block_kernel_uses_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !portable_only() && std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `GRANPILE_PORTABLE_KERNEL=1` forces the portable instantiation (for comparing the two).
fn portable_only() -> bool {
    use std::sync::OnceLock;
    static PORTABLE: OnceLock<bool> = OnceLock::new();
    *PORTABLE.get_or_init(|| std::env::var_os("GRANPILE_PORTABLE_KERNEL").is_some_and(|v| v == "1"))
}

/// [`block_kernel_uses_avx2`], decided once.
fn avx2() -> bool {
    static AVX2: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVX2.get_or_init(block_kernel_uses_avx2)
}

#[inline(always)]
fn dispatch<F: Real, const TAN: bool, const ROLL: u8, const RV: bool>(
    b: &mut PairBlock<F>,
    p: &Params<F>,
    dt: F,
    near: F,
    avx2: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        debug_assert!(block_kernel_uses_avx2() || std::is_x86_feature_detected!("avx2"));
        // SAFETY: `avx2` is only true where the CPU supports AVX2 (`block_kernel_uses_avx2`).
        unsafe { kernel_avx2::<F, TAN, ROLL, RV>(b, p, dt, near) };
        return;
    }
    let _ = avx2;
    kernel::<F, TAN, ROLL, RV>(b, p, dt, near)
}

/// [`kernel`] compiled for AVX2 (4 f64 lanes); same operations, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2<F: Real, const TAN: bool, const ROLL: u8, const RV: bool>(
    b: &mut PairBlock<F>,
    p: &Params<F>,
    dt: F,
    near: F,
) {
    kernel::<F, TAN, ROLL, RV>(b, p, dt, near)
}

/// `if c { a } else { b }` as a select.
#[inline(always)]
fn sel<F: Copy>(c: bool, a: F, b: F) -> F {
    if c {
        a
    } else {
        b
    }
}

/// `if c { a() } else { b }`: a branch when `BR` (the one-pair lane, where `a` is a rare division), a
/// select computing both otherwise (the block kernel, which must not branch to vectorise). Same value.
#[inline(always)]
fn pick<F: Copy, const BR: bool>(c: bool, a: impl FnOnce() -> F, b: F) -> F {
    if BR {
        if c {
            a()
        } else {
            b
        }
    } else {
        sel(c, a(), b)
    }
}

/// The slider of [`crate::slider::capped_spring`] with its onset weight `w` (1 when unweighted) and the
/// weighted law's cap `wcap`: returns (value, at the weighted cap); advances `s`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn slider<F: Real, const BR: bool>(
    k: F,
    gamma: F,
    cap: F,
    s: &mut F,
    rate: F,
    w: F,
    wcap: F,
) -> (F, bool) {
    let damping = gamma * rate;
    let spring = -k * *s;
    let trial = spring - damping;
    let plain_at_cap = trial.abs() > cap;
    *s = pick::<F, BR>(plain_at_cap, || -(cap.copysign(trial) + damping) / k, *s);
    let trial = spring - w * damping;
    let at = trial.abs() > wcap;
    (sel(at, wcap.copysign(trial), trial), at)
}

/// One pair of the block kernel (module docs): what [`ContactLaws::evaluate_with_damping`] gives it, bit
/// for bit, computed without branches on the data; `xi` and `dr` are its histories, advanced in place.
#[inline(always)]
fn lane<F: Real, const TAN: bool, const ROLL: u8, const RV: bool, const BR: bool>(
    p: &Params<F>,
    inp: &LaneIn<F>,
    xi: &mut F,
    dr: &mut F,
    dt: F,
    near: F,
) -> LaneOut<F> {
    let (zero, one, half) = (F::zero(), F::one(), F::of(0.5));
    let advancing = dt != zero;
    // Geometry (ContactGeometry::from_separation).
    let (r_i, r_j) = (inp.r_i, inp.r_j);
    let (dx, dy) = (inp.dx, inp.dy);
    let reach = r_i + r_j;
    let d2 = dx * dx + dy * dy;
    let touching = !((d2 >= reach * reach) | (d2 <= zero));
    let distance = d2.sqrt();
    let inv = distance.recip();
    let n = [dx * inv, dy * inv];
    let overlap = reach - distance;
    let geom = ContactGeometry {
        n,
        distance,
        overlap,
        r_i,
        r_j,
    };
    let t = geom.t();
    let (a_i, a_j) = geom.lever_arms();
    let v_n = inp.now_dvx * n[0] + inp.now_dvy * n[1];
    let gamma_n = inp.gamma_n;

    // Onset: span and weight (1 when unweighted).
    let weighted = advancing & inp.fresh & p.onset;
    let tau = pick::<F, BR>(weighted & (v_n < zero), || (overlap / -v_n).min(dt), dt);
    let span = sel(advancing, sel(weighted, tau, dt), zero);
    let w = pick::<F, BR>(weighted, || half + tau / dt, one);

    // Normal.
    let f_el = p.k_n * overlap;
    let f_n = (f_el - w * gamma_n * v_n).max(zero);
    let f_n_plain = (f_el - one * gamma_n * v_n).max(zero);

    let (mut f_t, mut friction_cap, mut torque_i, mut torque_j) = (zero, zero, zero, zero);
    if TAN {
        let (hw_i, hw_j) = (inp.half_wi, inp.half_wj);
        let (nw_i, nw_j) = (inp.now_wi, inp.now_wj);
        let v_t_half = (inp.half_dvx * t[0] + inp.half_dvy * t[1]) - (hw_i * a_i + hw_j * a_j);
        let v_t_now = (inp.now_dvx * t[0] + inp.now_dvy * t[1]) - (nw_i * a_i + nw_j * a_j);
        let mut s = *xi + v_t_half * span;
        let cap = p.mu * f_n;
        let (value, _) = slider::<F, BR>(
            p.k_t,
            p.gamma_ratio * gamma_n,
            p.mu * f_n_plain,
            &mut s,
            v_t_now,
            w,
            cap,
        );
        *xi = s;
        f_t = value;
        friction_cap = cap;
        torque_i = -a_i * value;
        torque_j = -a_j * value;
    }
    let mut rolling_at_cap = false;
    if ROLL != ROLL_NONE {
        let (k_r, mu_r) = match ROLL {
            ROLL_FIXED => (p.k_r, p.mu_r),
            _ => {
                let l_c = if ROLL == ROLL_CHORD {
                    geom.chord()
                } else {
                    overlap
                };
                (p.roll_k_n * l_c * l_c, p.roll_mu * l_c)
            }
        };
        let (k_r, mu_r, gamma_r) = if RV {
            let s = r_i * r_j / (r_i + r_j) * p.inv_r_ref;
            let s2 = s * s;
            (k_r * s2, mu_r * s, p.gamma_r * s2)
        } else {
            (k_r, mu_r, p.gamma_r)
        };
        let dr_in = *dr;
        let mut s = dr_in + (inp.half_wi - inp.half_wj) * span;
        let cap = mu_r * f_el;
        let (value, _) =
            slider::<F, BR>(k_r, gamma_r, cap, &mut s, inp.now_wi - inp.now_wj, w, cap);
        // `fixed_pairs`: the same laws without the rolling moment for contacts with a fixed grain.
        let on = !(p.fixed_without_rolling & inp.touches_fixed);
        *dr = sel(on, s, dr_in);
        torque_i = sel(on, torque_i + value, torque_i);
        torque_j = sel(on, torque_j - value, torque_j);
        let cap = sel(on, cap, zero);
        let value = sel(on, value, zero);
        rolling_at_cap = (cap > zero) & (value.abs() >= near * cap);
    }
    LaneOut {
        touching,
        fx: f_n * n[0] + f_t * t[0],
        fy: f_n * n[1] + f_t * t[1],
        torque_i,
        torque_j,
        overlap,
        sliding: (friction_cap > zero) & (f_t.abs() >= near * friction_cap),
        rolling_at_cap,
    }
}

#[inline(always)]
fn kernel<F: Real, const TAN: bool, const ROLL: u8, const RV: bool>(
    b: &mut PairBlock<F>,
    p: &Params<F>,
    dt: F,
    near: F,
) {
    for k in 0..BLOCK {
        let inp = LaneIn {
            dx: b.dx[k],
            dy: b.dy[k],
            r_i: b.r_i[k],
            r_j: b.r_j[k],
            gamma_n: b.gamma_n[k],
            half_dvx: b.half_dvx[k],
            half_dvy: b.half_dvy[k],
            half_wi: b.half_wi[k],
            half_wj: b.half_wj[k],
            now_dvx: b.now_dvx[k],
            now_dvy: b.now_dvy[k],
            now_wi: b.now_wi[k],
            now_wj: b.now_wj[k],
            fresh: b.fresh[k],
            touches_fixed: b.touches_fixed[k],
        };
        let o = lane::<F, TAN, ROLL, RV, false>(p, &inp, &mut b.xi[k], &mut b.dr[k], dt, near);
        b.touching[k] = o.touching;
        b.fx[k] = o.fx;
        b.fy[k] = o.fy;
        b.torque_i[k] = o.torque_i;
        b.torque_j[k] = o.torque_j;
        b.overlap[k] = o.overlap;
        b.sliding[k] = o.sliding;
        b.rolling_at_cap[k] = o.rolling_at_cap;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{Advance, Kinematics, LawConfig, RelativeMotion};
    use crate::rolling::RollingConfig;
    use crate::tangential::TangentialConfig;

    /// xorshift64*, uniform in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.next()
        }
        fn pick(&mut self, p: f64) -> bool {
            self.next() < p
        }
    }

    fn law_sets() -> Vec<(String, ContactLaws<f64>)> {
        let mut out = Vec::new();
        let mut add = |name: &str, cfg: LawConfig| {
            out.push((name.to_string(), ContactLaws::compile(&cfg).unwrap()));
        };
        add(
            "frictionless",
            LawConfig {
                tangential: TangentialConfig::None,
                ..Default::default()
            },
        );
        add("default", LawConfig::default());
        add(
            "no onset correction",
            LawConfig {
                onset_correction: false,
                rolling: RollingConfig::fixed(0.05, 0.1),
                ..Default::default()
            },
        );
        for d in [
            RollingDisplacement::Spin,
            RollingDisplacement::RollingVelocity,
        ] {
            for substrate in [true, false] {
                for (name, r) in [
                    ("fixed", RollingConfig::fixed(0.05, 0.1)),
                    (
                        "chord",
                        RollingConfig::contact_length(ContactLengthRule::Chord, 0.1),
                    ),
                    (
                        "overlap",
                        RollingConfig::contact_length(ContactLengthRule::Overlap, 0.0),
                    ),
                ] {
                    add(
                        &format!("{name} {d:?} substrate {substrate}"),
                        LawConfig {
                            rolling: r.with_displacement(d).with_substrate(substrate),
                            ..Default::default()
                        },
                    );
                }
            }
        }
        out
    }

    /// One random pair: touching or not (and the degenerate d = 0), fresh or not, approaching or receding,
    /// springs below and beyond their caps, unequal radii, with a fixed grain or not.
    struct Case {
        dx: [f64; 2],
        r: [f64; 2],
        gamma_n: f64,
        kin: Kinematics<f64>,
        fresh: bool,
        fixed: bool,
        history: [f64; 2],
    }

    fn case(rng: &mut Rng) -> Case {
        let r = [rng.range(0.05, 0.6), rng.range(0.05, 0.6)];
        let reach = r[0] + r[1];
        let dist = if rng.pick(0.02) {
            0.0
        } else if rng.pick(0.3) {
            reach * rng.range(1.0, 1.3)
        } else {
            reach * (1.0 - rng.range(0.0, 0.3).powi(2))
        };
        let a = rng.range(0.0, std::f64::consts::TAU);
        let speed = 10f64.powf(rng.range(-4.0, 1.0));
        let motion = |rng: &mut Rng| RelativeMotion {
            dv: [speed * rng.range(-1.0, 1.0), speed * rng.range(-1.0, 1.0)],
            w_i: speed * rng.range(-5.0, 5.0),
            w_j: speed * rng.range(-5.0, 5.0),
        };
        let half = motion(rng);
        let now = if rng.pick(0.5) { half } else { motion(rng) };
        let fresh = rng.pick(0.3);
        let h = |rng: &mut Rng| {
            if fresh {
                0.0
            } else {
                10f64.powf(rng.range(-7.0, 2.0)) * rng.range(-1.0, 1.0)
            }
        };
        Case {
            dx: [dist * a.cos(), dist * a.sin()],
            r,
            gamma_n: rng.range(1.0, 40.0),
            kin: Kinematics { half, now },
            fresh,
            fixed: rng.pick(0.3),
            history: [h(rng), h(rng)],
        }
    }

    /// Every lane of the block kernel, on both instantiations, and the lane kernel give the one-pair
    /// kernel's bits.
    #[test]
    fn the_block_kernel_gives_the_one_pair_kernels_bits() {
        let near = 1.0 - 1e-6;
        // Some(avx2): the block kernel; None: the lane kernel.
        let mut instantiations = vec![Some(false), None];
        if block_kernel_uses_avx2() {
            instantiations.push(Some(true));
        }
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for (name, laws) in law_sets() {
            let layout = laws.layout();
            let mut touching = 0;
            let mut sliding = 0;
            let mut rolling_at_cap = 0;
            for round in 0..60 {
                let dt = if round % 10 == 0 {
                    0.0
                } else {
                    1e-3 * rng.range(0.5, 2.0)
                };
                let cases: Vec<Case> = (0..BLOCK).map(|_| case(&mut rng)).collect();
                let mut b = PairBlock::<f64>::default();
                for (k, c) in cases.iter().enumerate() {
                    b.dx[k] = c.dx[0];
                    b.dy[k] = c.dx[1];
                    b.r_i[k] = c.r[0];
                    b.r_j[k] = c.r[1];
                    b.gamma_n[k] = c.gamma_n;
                    b.half_dvx[k] = c.kin.half.dv[0];
                    b.half_dvy[k] = c.kin.half.dv[1];
                    b.half_wi[k] = c.kin.half.w_i;
                    b.half_wj[k] = c.kin.half.w_j;
                    b.now_dvx[k] = c.kin.now.dv[0];
                    b.now_dvy[k] = c.kin.now.dv[1];
                    b.now_wi[k] = c.kin.now.w_i;
                    b.now_wj[k] = c.kin.now.w_j;
                    b.fresh[k] = c.fresh;
                    b.touches_fixed[k] = c.fixed;
                    b.xi[k] = layout.tangential.map_or(0.0, |s| c.history[s]);
                    b.dr[k] = layout.rolling.map_or(0.0, |s| c.history[s]);
                }
                // The one-pair lane kernel (with_lane_kernel, branching on its rare divisions), run on
                // every lane as a third "instantiation" of the block.
                struct Lanes<'a>(&'a mut PairBlock<f64>, f64, f64);
                impl LaneVisitor<f64> for Lanes<'_> {
                    type Output = ();
                    fn visit<K: LaneKernel<f64>>(self, kernel: K) {
                        let Lanes(b, dt, near) = self;
                        for k in 0..BLOCK {
                            let inp = LaneIn {
                                dx: b.dx[k],
                                dy: b.dy[k],
                                r_i: b.r_i[k],
                                r_j: b.r_j[k],
                                gamma_n: b.gamma_n[k],
                                half_dvx: b.half_dvx[k],
                                half_dvy: b.half_dvy[k],
                                half_wi: b.half_wi[k],
                                half_wj: b.half_wj[k],
                                now_dvx: b.now_dvx[k],
                                now_dvy: b.now_dvy[k],
                                now_wi: b.now_wi[k],
                                now_wj: b.now_wj[k],
                                fresh: b.fresh[k],
                                touches_fixed: b.touches_fixed[k],
                            };
                            let (mut xi, mut dr) = (b.xi[k], b.dr[k]);
                            let o = kernel.eval(&inp, &mut xi, &mut dr, dt, near);
                            (b.xi[k], b.dr[k]) = (xi, dr);
                            b.touching[k] = o.touching;
                            b.fx[k] = o.fx;
                            b.fy[k] = o.fy;
                            b.torque_i[k] = o.torque_i;
                            b.torque_j[k] = o.torque_j;
                            b.overlap[k] = o.overlap;
                            b.sliding[k] = o.sliding;
                            b.rolling_at_cap[k] = o.rolling_at_cap;
                        }
                    }
                }
                for &avx2 in &instantiations {
                    let mut out = b.clone();
                    if avx2 == Some(true) || avx2 == Some(false) {
                        laws.evaluate_block_on(&mut out, dt, near, avx2 == Some(true));
                    } else {
                        laws.with_lane_kernel(Lanes(&mut out, dt, near));
                    }
                    for (k, c) in cases.iter().enumerate() {
                        let at = format!("{name}, round {round}, lane {k}, kernel {avx2:?}");
                        let Some(g) = ContactGeometry::from_separation(c.dx, c.r[0], c.r[1]) else {
                            assert!(!out.touching[k], "{at}: touching");
                            continue;
                        };
                        assert!(out.touching[k], "{at}: not touching");
                        let set = match laws.fixed_pairs() {
                            Some(f) if c.fixed => f,
                            _ => &laws,
                        };
                        let mut h = c.history[..layout.len].to_vec();
                        let r = set.evaluate_with_damping(
                            &g,
                            c.gamma_n,
                            &c.kin,
                            &mut h,
                            Advance { dt, fresh: c.fresh },
                        );
                        let bits = |x: f64| x.to_bits();
                        let near_cap = |v: f64, cap: f64| cap > 0.0 && v.abs() >= near * cap;
                        assert_eq!(bits(out.fx[k]), bits(r.force_on_j[0]), "{at}: fx");
                        assert_eq!(bits(out.fy[k]), bits(r.force_on_j[1]), "{at}: fy");
                        assert_eq!(bits(out.torque_i[k]), bits(r.torque_i), "{at}: torque_i");
                        assert_eq!(bits(out.torque_j[k]), bits(r.torque_j), "{at}: torque_j");
                        assert_eq!(bits(out.overlap[k]), bits(g.overlap), "{at}: overlap");
                        let slide = near_cap(r.f_t, r.friction_cap);
                        let roll = near_cap(r.rolling_moment, r.rolling_cap);
                        assert_eq!(out.sliding[k], slide, "{at}: sliding");
                        assert_eq!(out.rolling_at_cap[k], roll, "{at}: rolling at cap");
                        if let Some(s) = layout.tangential {
                            assert_eq!(bits(out.xi[k]), bits(h[s]), "{at}: ξ");
                        }
                        if let Some(s) = layout.rolling {
                            assert_eq!(bits(out.dr[k]), bits(h[s]), "{at}: δ_r");
                        }
                        if avx2 == Some(false) {
                            touching += 1;
                            sliding += usize::from(slide);
                            rolling_at_cap += usize::from(roll);
                        }
                    }
                }
            }
            // Every regime was visited.
            assert!(touching > 1000, "{name}: {touching} touching lanes");
            if layout.tangential.is_some() {
                assert!(
                    sliding > 50 && touching - sliding > 50,
                    "{name}: {sliding} sliding"
                );
            }
            if laws.has_rolling() {
                assert!(
                    rolling_at_cap > 20,
                    "{name}: {rolling_at_cap} at the rolling cap"
                );
            }
        }
    }

    /// The AVX2 instantiation is the one taken on a machine that has AVX2 (x86_64 only).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_is_used_where_available() {
        assert_eq!(
            block_kernel_uses_avx2(),
            std::is_x86_feature_detected!("avx2") && !portable_only()
        );
    }
}
