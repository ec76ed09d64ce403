//! One pair, evaluated the same way in both engines: geometry at the current positions in f64, relative
//! motion from the half-step and predicted velocities, the hooks kernel, force accumulation and statistics.
//!
//! The kernel reads the grains packed one cache line each ([`GrainHot`], written by the step's first half)
//! and the pair's constants ([`PairConst`], computed when the pair list is rebuilt), and the results go
//! through a [`ForceSink`]: the same arithmetic in the same order as reading the [`Grains`] columns directly,
//! so the same bits.

use granpile_hooks::kernel::PairKernel;
use granpile_hooks::{Advance, ContactGeometry, ContactLaws, Kinematics, Real, RelativeMotion};

use super::{ContactStats, CAP_MARGIN};
use crate::state::{GrainId, Grains};

/// What one touching pair contributes: the force on `j` (minus that on `i`), both torques, and what the
/// statistics need. Computed by [`evaluate`] from the grains alone, so that pairs can be evaluated in parallel
/// and [`apply`]ed in pair order.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairForce {
    /// Force on `j`, x.
    pub fx: f64,
    /// Force on `j`, y.
    pub fy: f64,
    /// Torque on `i`.
    pub torque_i: f64,
    /// Torque on `j`.
    pub torque_j: f64,
    /// Overlap δ.
    pub overlap: f64,
    /// Whether the tangential force is at its Coulomb cap.
    pub sliding: bool,
    /// Whether the rolling moment is at its cap.
    pub rolling_at_cap: bool,
}

/// What the kernel reads of one grain, packed into one cache line (hot/cold split): position, half-step and
/// predicted velocities. Written for every slot by the first half of each step
/// ([`advance_on`](crate::engine::step::advance_on)), in the same pass that computes them.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct GrainHot {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// v_x(t − dt/2).
    pub vx: f64,
    /// v_y(t − dt/2).
    pub vy: f64,
    /// ω(t − dt/2).
    pub omega: f64,
    /// Predicted v_x(t).
    pub pvx: f64,
    /// Predicted v_y(t).
    pub pvy: f64,
    /// Predicted ω(t).
    pub pomega: f64,
}

impl GrainHot {
    /// A free grain at `(x, y)` with half-step velocities `v = [v_x, v_y, ω]`, and its predicted ones
    /// v* = v + a, where `a` is (dt/2) times its acceleration (MODEL §4.1).
    #[inline(always)]
    pub fn predicted(x: f64, y: f64, v: [f64; 3], a: [f64; 3]) -> Self {
        Self {
            x,
            y,
            vx: v[0],
            vy: v[1],
            omega: v[2],
            pvx: v[0] + a[0],
            pvy: v[1] + a[1],
            pomega: v[2] + a[2],
        }
    }
}

/// How many pairs ahead the force loops ask for the packed grain `j` ([`prefetch`]). The list runs in `i`
/// order, so `hot[i]` streams, but `hot[j]` jumps to wherever the neighbour's slot lies; beyond the caches
/// (10⁵ grains: 8.3 MB of packed grains) each such jump waited on memory. Force stage, one thread, blocks of
/// 100 steps alternating with and without the prefetch in one run (paired medians, docs/SPEED.md): 10⁵
/// grains −12 % at 16 ahead (−5 % at 4, −12 % to −15 % from 8 to 48; asking for `hot[i]` too adds
/// nothing), 10⁴ grains −1 %, the bench heap (2698 grains, in cache) +2 %, within the noise.
pub(crate) const PREFETCH_AHEAD: usize = 16;

/// The `j` of the pair [`PREFETCH_AHEAD`] places after each pair of `j` (slot 0 past the end), to zip with
/// the pairs for [`prefetch`].
#[inline(always)]
pub(crate) fn ahead(j: &[u32]) -> impl Iterator<Item = u32> + '_ {
    let later = j.get(PREFETCH_AHEAD..).unwrap_or(&[]);
    later.iter().copied().chain(std::iter::repeat(0))
}

/// Asks the cache for the packed grain `slot` ahead of its use: a hint, which changes no result (a no-op
/// off x86-64).
#[inline(always)]
pub(crate) fn prefetch(hot: &[GrainHot], slot: u32) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let at = hot.as_ptr().wrapping_add(slot as usize).cast::<i8>();
        // SAFETY: a prefetch only hints the cache; it reads nothing and never faults, whatever the address.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(at) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (hot, slot);
}

/// The constants of a listed pair, computed once per rebuild of the pair list instead of at every step: both
/// radii in the kernel's float type, the normal damping γ_n = [`ContactLaws::gamma_n`] of the pair's m_eff, and
/// the smaller radius for the overlap guard's statistic. The kernel gets exactly the values it computed per
/// step before, so the results are unchanged bit for bit.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairConst<F> {
    /// R_i.
    pub r_i: F,
    /// R_j.
    pub r_j: F,
    /// γ_n of the pair.
    pub gamma_n: F,
    /// min(R_i, R_j) in f64.
    pub r_min: f64,
    /// The pair touches a fixed grain (it takes [`ContactLaws::fixed_pairs`] when the law set has one).
    pub touches_fixed: bool,
}

impl<F: Real> PairConst<F> {
    /// The constants of the pair of slots `i`, `j`.
    #[inline]
    pub fn new(g: &Grains, laws: &ContactLaws<F>, i: usize, j: usize) -> Self {
        Self {
            r_i: F::of(g.radius[i]),
            r_j: F::of(g.radius[j]),
            gamma_n: laws.gamma_n(F::of(g.effective_mass(i, j))),
            r_min: g.radius[i].min(g.radius[j]),
            touches_fixed: !(g.is_free(i) && g.is_free(j)),
        }
    }
}

/// Evaluates the pair `i < j` from its packed grains `a` (slot `i`) and `b` (slot `j`) and its constants:
/// `None` if it does not touch (then `history` is left alone, the caller drops it). `fresh` says the history
/// was just created (zero). Geometry is formed in f64, then rounded to `F`.
#[inline(always)]
pub fn evaluate<F: Real, K: PairKernel<F>>(
    a: &GrainHot,
    b: &GrainHot,
    c: &PairConst<F>,
    laws: &K,
    history: &mut [F],
    fresh: bool,
    dt: F,
) -> Option<PairForce> {
    let dx = [F::of(b.x - a.x), F::of(b.y - a.y)];
    let geom = ContactGeometry::from_separation(dx, c.r_i, c.r_j)?;
    let kin = Kinematics {
        half: RelativeMotion {
            dv: [F::of(b.vx - a.vx), F::of(b.vy - a.vy)],
            w_i: F::of(a.omega),
            w_j: F::of(b.omega),
        },
        now: RelativeMotion {
            dv: [F::of(b.pvx - a.pvx), F::of(b.pvy - a.pvy)],
            w_i: F::of(a.pomega),
            w_j: F::of(b.pomega),
        },
    };
    let r = laws.evaluate(
        &geom,
        c.gamma_n,
        &kin,
        history,
        Advance { dt, fresh },
        c.touches_fixed,
    );
    let near = |value: F, cap: F| {
        cap > F::zero() && value.abs().to_f64() >= (1.0 - CAP_MARGIN) * cap.to_f64()
    };
    Some(PairForce {
        fx: r.force_on_j[0].to_f64(),
        fy: r.force_on_j[1].to_f64(),
        torque_i: r.torque_i.to_f64(),
        torque_j: r.torque_j.to_f64(),
        overlap: geom.overlap.to_f64(),
        sliding: near(r.f_t, r.friction_cap),
        rolling_at_cap: near(r.rolling_moment, r.rolling_cap),
    })
}

/// Where the force loop adds pair results: the grains' force and torque columns (cleared first by the caller),
/// with what the statistics need, borrowed apart so that the loop's index checks are shared.
pub struct ForceSink<'a> {
    fx: &'a mut [f64],
    fy: &'a mut [f64],
    torque: &'a mut [f64],
    id: &'a [GrainId],
    n_free: usize,
}

impl<'a> ForceSink<'a> {
    /// The sink of `g`'s slots.
    pub fn new(g: &'a mut Grains) -> Self {
        let n = g.len();
        Self {
            fx: &mut g.fx[..n],
            fy: &mut g.fy[..n],
            torque: &mut g.torque[..n],
            id: &g.id[..n],
            n_free: g.n_free,
        }
    }

    /// Adds the forces and torques of the touching pair `i < j` to both grains and counts it into `stats`
    /// (`r_min`: the smaller radius, [`PairConst::r_min`]): every statistic if `COUNT`, else only the
    /// deepest contacts ([`crate::engine::Engine::set_counting`]).
    #[inline(always)]
    pub fn apply<const COUNT: bool>(
        &mut self,
        i: usize,
        j: usize,
        p: &PairForce,
        r_min: f64,
        stats: &mut ContactStats,
    ) {
        let (fx, fy) = (p.fx, p.fy);
        self.fx[i] -= fx;
        self.fy[i] -= fy;
        self.fx[j] += fx;
        self.fy[j] += fy;
        self.torque[i] += p.torque_i;
        self.torque[j] += p.torque_j;
        if COUNT {
            self.count(i, j, p, r_min, stats);
        } else {
            self.deepest(i, j, p.overlap, r_min, stats);
        }
    }

    /// Records the touching pair `i < j` in the deepest contacts (the overlap guard's statistic, read after
    /// every step; see `DeepestContact::record`); ids are read only for a new deepest.
    #[inline(always)]
    pub fn deepest(&self, i: usize, j: usize, overlap: f64, r_min: f64, stats: &mut ContactStats) {
        let ids = || (self.id[i], self.id[j]);
        if j >= self.n_free || i >= self.n_free {
            stats.deepest_fixed.record_with(overlap, r_min, ids);
        } else {
            stats.deepest_free.record_with(overlap, r_min, ids);
        }
    }

    /// Counts the touching pair `i < j` into `stats` (the statistics part of [`Self::apply`]).
    #[inline(always)]
    pub fn count(&self, i: usize, j: usize, p: &PairForce, r_min: f64, stats: &mut ContactStats) {
        stats.contacts += 1;
        let overlap = p.overlap;
        stats.max_overlap = stats.max_overlap.max(overlap);
        stats.sliding += usize::from(p.sliding);
        stats.rolling_at_cap += usize::from(p.rolling_at_cap);
        if j >= self.n_free {
            stats.force_on_fixed[0] += p.fx;
            stats.force_on_fixed[1] += p.fy;
        } else if i >= self.n_free {
            stats.force_on_fixed[0] -= p.fx;
            stats.force_on_fixed[1] -= p.fy;
        }
        self.deepest(i, j, overlap, r_min, stats);
    }
}
