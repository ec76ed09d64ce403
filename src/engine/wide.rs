//! The serial force loop by groups of four pairs: the laws of a group evaluated at once in the four f64 lanes
//! of an AVX register ([`granpile_hooks::wide`]), then the pairs applied one by one in list order.
//!
//! Same bits as the pair-by-pair loop (`verlet::accumulate`): the lanes compute what [`pair::evaluate`]
//! computes (the hooks' tests compare every lane bit for bit), every pair is applied through the same
//! [`ForceSink::apply`] in the same order, and what the lanes do not cover goes through the scalar kernel
//! in its place: a pair that starts touching (`fresh`), and the pairs left over after the last group. A law
//! set the lanes do not cover ([`ContactLaws::wide`] is `None`), a machine without AVX, a zero time step or
//! `GRANPILE_KERNEL=scalar` (for measurements) run the scalar loop throughout.
//!
//! Each group's grains are loaded as two 256-bit halves of their packed cache line ([`GrainHot`]) and
//! transposed in registers, so that nothing passes through memory between the loads and the lanes (the
//! block kernel that filled arrays first measured slower: docs/SPEED.md, "Kernel levers, second session").

use std::any::Any;

use granpile_hooks::{ContactLaws, Real};

use super::pair::{GrainHot, PairConst};
use super::verlet::PairList;
use super::ContactStats;
use crate::state::Grains;

/// Whether the lanes can run on this machine and were not switched off by `GRANPILE_KERNEL=scalar` (read
/// once; the scalar kernel gives the same bits, the switch is there to measure one against the other).
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static AVAILABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *AVAILABLE.get_or_init(|| {
            std::is_x86_feature_detected!("avx")
                && std::env::var("GRANPILE_KERNEL").map_or(true, |v| v != "scalar")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Runs the serial force loop by groups of four if it can (f64, a law set with lanes, `dt` > 0, and
/// [`available`] checked by the caller): returns `false`, having done nothing, where the scalar loop must
/// run instead. Forces are cleared by the caller.
// `&Vec`: a slice is unsized and cannot be downcast.
#[allow(clippy::too_many_arguments, clippy::ptr_arg)]
pub(crate) fn accumulate<F: Real>(
    g: &mut Grains,
    hot: &[GrainHot],
    consts: &Vec<PairConst<F>>,
    laws: &ContactLaws<F>,
    list: &mut PairList<F>,
    dt: F,
    stats: &mut ContactStats,
) -> bool {
    // The lanes are f64; the engines run f64 only (docs/SPEED.md, "f32: removed").
    let (Some(laws), Some(consts), Some(list)) = (
        (laws as &dyn Any).downcast_ref::<ContactLaws<f64>>(),
        (consts as &dyn Any).downcast_ref::<Vec<PairConst<f64>>>(),
        (list as &mut dyn Any).downcast_mut::<PairList<f64>>(),
    ) else {
        return false;
    };
    let dt = dt.to_f64();
    let Some(wide) = laws.wide().filter(|_| dt > 0.0 && available()) else {
        return false;
    };
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: `available` found AVX on this machine.
        unsafe { lanes::accumulate(g, hot, consts, laws, &wide, list, dt, stats) };
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (g, hot, wide, stats);
        false
    }
}

#[cfg(target_arch = "x86_64")]
mod lanes {
    use std::arch::x86_64::*;

    use granpile_hooks::wide::{respond, MotionLanes, PairLanes, ResponseLanes, WideLaws};
    use granpile_hooks::ContactLaws;

    use super::super::pair::{
        self, ForceSink, GrainHot, LaneForce, PairConst, PairForce, PREFETCH_AHEAD,
    };
    use super::super::verlet::{serial_pair, PairList};
    use super::super::{ContactStats, CAP_MARGIN};
    use crate::state::Grains;

    /// Rows to columns: lane `l` of output `c` is element `c` of input `l`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn transpose(r: [__m256d; 4]) -> [__m256d; 4] {
        let t0 = _mm256_unpacklo_pd(r[0], r[1]);
        let t1 = _mm256_unpackhi_pd(r[0], r[1]);
        let t2 = _mm256_unpacklo_pd(r[2], r[3]);
        let t3 = _mm256_unpackhi_pd(r[2], r[3]);
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    }

    /// The four lanes of `x`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn unpack(x: __m256d) -> [f64; 4] {
        let mut out = [0.0; 4];
        // SAFETY: `out` holds four f64.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), x) };
        out
    }

    /// `cap > 0 && |value| >= (1 − CAP_MARGIN) cap`, lane by lane, as bits (`pair::evaluate`'s `near`).
    #[inline]
    #[target_feature(enable = "avx")]
    fn near(value: __m256d, cap: __m256d) -> i32 {
        let positive = _mm256_cmp_pd::<_CMP_GT_OQ>(cap, _mm256_setzero_pd());
        let margin = _mm256_mul_pd(_mm256_set1_pd(1.0 - CAP_MARGIN), cap);
        let magnitude = _mm256_andnot_pd(_mm256_set1_pd(-0.0), value);
        let close = _mm256_cmp_pd::<_CMP_GE_OQ>(magnitude, margin);
        _mm256_movemask_pd(_mm256_and_pd(positive, close))
    }

    /// The lanes of four pairs: grains `a` (the `i`s) and `b` (the `j`s), constants `c`, history rows `h`
    /// (`stride` values a pair).
    #[inline]
    #[target_feature(enable = "avx")]
    fn gather(
        a: [&GrainHot; 4],
        b: [&GrainHot; 4],
        c: &[PairConst<f64>; 4],
        h: &[f64],
        stride: usize,
        wide: &WideLaws,
    ) -> PairLanes {
        // SAFETY: a `GrainHot` is eight f64 aligned to 64 bytes (position and half-step velocities, then the
        // predicted ones); a `PairConst<f64>` is `repr(C)` with r_i, r_j, γ_n and r_min first.
        let (lo, hi, b_hi, consts) = unsafe {
            let lo = |g: &GrainHot| _mm256_load_pd(&g.x);
            let hi = |g: &GrainHot| _mm256_load_pd(&g.omega);
            let row =
                |c: &PairConst<f64>| _mm256_loadu_pd((c as *const PairConst<f64>).cast::<f64>());
            let (b0, b1, b2, b3) = (hi(b[0]), hi(b[1]), hi(b[2]), hi(b[3]));
            let (a0, a1, a2, a3) = (hi(a[0]), hi(a[1]), hi(a[2]), hi(a[3]));
            // ω_i, then v_j − v_i predicted, then ω_i predicted.
            let mixed = |a: __m256d, b: __m256d| _mm256_blend_pd::<0b0110>(a, _mm256_sub_pd(b, a));
            (
                [
                    _mm256_sub_pd(lo(b[0]), lo(a[0])),
                    _mm256_sub_pd(lo(b[1]), lo(a[1])),
                    _mm256_sub_pd(lo(b[2]), lo(a[2])),
                    _mm256_sub_pd(lo(b[3]), lo(a[3])),
                ],
                [mixed(a0, b0), mixed(a1, b1), mixed(a2, b2), mixed(a3, b3)],
                [b0, b1, b2, b3],
                [row(&c[0]), row(&c[1]), row(&c[2]), row(&c[3])],
            )
        };
        let [dx, dy, dvx_half, dvy_half] = transpose(lo);
        let [w_i_half, dvx_now, dvy_now, w_i_now] = transpose(hi);
        let [w_j_half, _, _, w_j_now] = transpose(b_hi);
        let [r_i, r_j, gamma_n, _] = transpose(consts);
        let slot =
            |s: usize| _mm256_set_pd(h[3 * stride + s], h[2 * stride + s], h[stride + s], h[s]);
        PairLanes {
            dx,
            dy,
            half: MotionLanes {
                dvx: dvx_half,
                dvy: dvy_half,
                w_i: w_i_half,
                w_j: w_j_half,
            },
            now: MotionLanes {
                dvx: dvx_now,
                dvy: dvy_now,
                w_i: w_i_now,
                w_j: w_j_now,
            },
            r_i,
            r_j,
            gamma_n,
            xi: slot(wide.tangential_slot),
            dr: wide.rolling_slot.map_or(_mm256_setzero_pd(), slot),
        }
    }

    /// A mask of the lanes whose bit is set in `bits`.
    #[inline]
    #[target_feature(enable = "avx")]
    fn mask(bits: i32) -> __m256d {
        let on = |l: i32| -i64::from(bits >> l & 1);
        _mm256_castsi256_pd(_mm256_set_epi64x(on(3), on(2), on(1), on(0)))
    }

    /// The loop (module docs). A group in which no pair starts touching is applied without a branch on
    /// which pairs touch ([`ForceSink::apply_lane`]): on a pile that pattern is random along the list, and
    /// its mispredictions cost the pair-by-pair loop more than its arithmetic.
    #[target_feature(enable = "avx")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn accumulate(
        g: &mut Grains,
        hot: &[GrainHot],
        consts: &[PairConst<f64>],
        laws: &ContactLaws<f64>,
        wide: &WideLaws,
        list: &mut PairList<f64>,
        dt: f64,
        stats: &mut ContactStats,
    ) {
        let PairList {
            i,
            j,
            touching,
            history,
            stride,
        } = list;
        let stride = *stride;
        let mut sink = ForceSink::new(g);
        let n_free = sink.n_free();
        let n = i.len();
        let whole = n - n % 4;
        // Software pipeline: group g + 1's lanes are computed before group g is applied, so that the
        // application (stores, no long chains) runs while the next group waits on its square roots.
        let mut pending: Option<Group> = None;
        for k0 in (0..whole).step_by(4) {
            for next in j.iter().skip(k0 + PREFETCH_AHEAD).take(4) {
                pair::prefetch(hot, *next);
            }
            let ii: [usize; 4] = std::array::from_fn(|l| i[k0 + l] as usize);
            let jj: [usize; 4] = std::array::from_fn(|l| j[k0 + l] as usize);
            let rows = &history[k0 * stride..(k0 + 4) * stride];
            let c: &[PairConst<f64>; 4] = consts[k0..k0 + 4].try_into().expect("four pairs");
            let lanes = gather(
                ii.map(|s| &hot[s]),
                jj.map(|s| &hot[s]),
                c,
                rows,
                stride,
                wide,
            );
            let r = respond(wide, &lanes, dt);
            let ready = Group {
                k0,
                ii,
                jj,
                xi: lanes.xi,
                dr: lanes.dr,
                r,
            };
            if let Some(g) = pending.replace(ready) {
                apply_group(
                    &mut sink, hot, consts, laws, wide, &g, i, j, touching, history, stride,
                    n_free, dt, stats,
                );
            }
        }
        if let Some(g) = pending {
            apply_group(
                &mut sink, hot, consts, laws, wide, &g, i, j, touching, history, stride, n_free,
                dt, stats,
            );
        }
        for k in whole..n {
            let row = &mut history[k * stride..(k + 1) * stride];
            let fresh = !touching[k];
            if fresh {
                row.fill(0.0);
            }
            touching[k] = serial_pair(
                &mut sink, hot, &consts[k], laws, i[k], j[k], fresh, row, dt, stats,
            );
        }
    }

    /// A group's lanes, computed ahead of its application.
    struct Group {
        k0: usize,
        ii: [usize; 4],
        jj: [usize; 4],
        /// History before the step.
        xi: __m256d,
        dr: __m256d,
        r: ResponseLanes,
    }

    /// Applies group `g` (module docs).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn apply_group(
        sink: &mut ForceSink<'_>,
        hot: &[GrainHot],
        consts: &[PairConst<f64>],
        laws: &ContactLaws<f64>,
        wide: &WideLaws,
        g: &Group,
        i: &[u32],
        j: &[u32],
        touching: &mut [bool],
        history: &mut [f64],
        stride: usize,
        n_free: usize,
        dt: f64,
        stats: &mut ContactStats,
    ) {
        // SAFETY: the caller runs with AVX (`accumulate`).
        unsafe {
            apply_group_avx(
                sink, hot, consts, laws, wide, g, i, j, touching, history, stride, n_free, dt,
                stats,
            )
        }
    }

    #[inline]
    #[target_feature(enable = "avx")]
    #[allow(clippy::too_many_arguments)]
    fn apply_group_avx(
        sink: &mut ForceSink<'_>,
        hot: &[GrainHot],
        consts: &[PairConst<f64>],
        laws: &ContactLaws<f64>,
        wide: &WideLaws,
        g: &Group,
        i: &[u32],
        j: &[u32],
        touching: &mut [bool],
        history: &mut [f64],
        stride: usize,
        n_free: usize,
        dt: f64,
        stats: &mut ContactStats,
    ) {
        let (k0, ii, jj, r) = (g.k0, g.ii, g.jj, &g.r);
        let minus_zero = _mm256_set1_pd(-0.0);
        let rows = &mut history[k0 * stride..(k0 + 4) * stride];
        let c: &[PairConst<f64>; 4] = consts[k0..k0 + 4].try_into().expect("four pairs");
        let touch_bits = _mm256_movemask_pd(r.touching);
        let fresh_bits = (0..4).fold(0, |m, l| m | i32::from(!touching[k0 + l]) << l);
        if fresh_bits & touch_bits != 0 {
            // A pair starts touching: the group pair by pair.
            group_by_pairs(
                sink, hot, c, laws, wide, r, touch_bits, k0, i, j, touching, rows, stride, dt,
                stats,
            );
            return;
        }
        let touch = r.touching;
        // History: advanced where touching, zero where fresh (not touching: the scalar loop zeroes it),
        // left alone elsewhere.
        let fresh = mask(fresh_bits);
        let kept =
            |new: __m256d, old: __m256d| _mm256_andnot_pd(fresh, _mm256_blendv_pd(old, new, touch));
        let xi = unpack(kept(r.xi, g.xi));
        for (l, x) in xi.iter().enumerate() {
            rows[l * stride + wide.tangential_slot] = *x;
        }
        if let Some(s) = wide.rolling_slot {
            let dr = unpack(kept(r.dr, g.dr));
            for (l, x) in dr.iter().enumerate() {
                rows[l * stride + s] = *x;
            }
        }
        for (l, t) in touching[k0..k0 + 4].iter_mut().enumerate() {
            *t = touch_bits >> l & 1 == 1;
        }
        // The counts, as `ForceSink::count` makes them pair by pair (integers, and a maximum of overlaps
        // ≥ 0 with 0 for the pairs apart).
        let sliding = near(r.f_t, r.friction_cap) & touch_bits;
        let rolling_at_cap = near(r.rolling_moment, r.rolling_cap) & touch_bits;
        stats.contacts += touch_bits.count_ones() as usize;
        stats.sliding += sliding.count_ones() as usize;
        stats.rolling_at_cap += rolling_at_cap.count_ones() as usize;
        let overlap = unpack(_mm256_and_pd(touch, r.overlap));
        for o in overlap {
            stats.max_overlap = stats.max_overlap.max(o);
        }
        let fixed_j = mask((0..4).fold(0, |m, l| m | i32::from(jj[l] >= n_free) << l));
        let fixed_i = mask((0..4).fold(0, |m, l| m | i32::from(ii[l] >= n_free) << l));
        let (to_fixed, from_fixed) = (
            _mm256_and_pd(touch, fixed_j),
            _mm256_andnot_pd(fixed_j, _mm256_and_pd(touch, fixed_i)),
        );
        let plus = |x: __m256d, m: __m256d| unpack(_mm256_blendv_pd(minus_zero, x, m));
        let minus = |x: __m256d, m: __m256d| unpack(_mm256_and_pd(m, x));
        let (minus_x, minus_y) = (minus(r.fx, touch), minus(r.fy, touch));
        let (plus_x, plus_y) = (plus(r.fx, touch), plus(r.fy, touch));
        let (torque_i, torque_j) = (plus(r.torque_i, touch), plus(r.torque_j, touch));
        let (fixed_plus_x, fixed_plus_y) = (plus(r.fx, to_fixed), plus(r.fy, to_fixed));
        let (fixed_minus_x, fixed_minus_y) = (minus(r.fx, from_fixed), minus(r.fy, from_fixed));
        for l in 0..4 {
            let p = LaneForce {
                minus: [minus_x[l], minus_y[l]],
                plus: [plus_x[l], plus_y[l]],
                torque: [torque_i[l], torque_j[l]],
                on_fixed_plus: [fixed_plus_x[l], fixed_plus_y[l]],
                on_fixed_minus: [fixed_minus_x[l], fixed_minus_y[l]],
                overlap: overlap[l],
            };
            sink.apply_lane(ii[l], jj[l], &p, c[l].r_min, stats);
        }
    }

    /// A group with a pair that starts touching, pair by pair in list order: that pair through the scalar
    /// kernel (its onset, MODEL §4), the others from the lanes `r`.
    #[inline(never)]
    #[target_feature(enable = "avx")]
    #[allow(clippy::too_many_arguments)]
    fn group_by_pairs(
        sink: &mut ForceSink<'_>,
        hot: &[GrainHot],
        c: &[PairConst<f64>; 4],
        laws: &ContactLaws<f64>,
        wide: &WideLaws,
        r: &ResponseLanes,
        touch_bits: i32,
        k0: usize,
        i: &[u32],
        j: &[u32],
        touching: &mut [bool],
        rows: &mut [f64],
        stride: usize,
        dt: f64,
        stats: &mut ContactStats,
    ) {
        let sliding = near(r.f_t, r.friction_cap);
        let rolling_at_cap = near(r.rolling_moment, r.rolling_cap);
        let [fx, fy, torque_i, torque_j] = [r.fx, r.fy, r.torque_i, r.torque_j].map(|x| unpack(x));
        let [overlap, xi, dr] = [r.overlap, r.xi, r.dr].map(|x| unpack(x));
        for l in 0..4 {
            let k = k0 + l;
            let row = &mut rows[l * stride..(l + 1) * stride];
            let touches = touch_bits >> l & 1 == 1;
            touching[k] = if !touching[k] {
                row.fill(0.0);
                touches && serial_pair(sink, hot, &c[l], laws, i[k], j[k], true, row, dt, stats)
            } else if touches {
                row[wide.tangential_slot] = xi[l];
                if let Some(s) = wide.rolling_slot {
                    row[s] = dr[l];
                }
                let p = PairForce {
                    fx: fx[l],
                    fy: fy[l],
                    torque_i: torque_i[l],
                    torque_j: torque_j[l],
                    overlap: overlap[l],
                    sliding: sliding >> l & 1 == 1,
                    rolling_at_cap: rolling_at_cap >> l & 1 == 1,
                };
                sink.apply(i[k] as usize, j[k] as usize, &p, c[l].r_min, stats);
                true
            } else {
                false
            };
        }
    }
}
