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
/// statistics need. Computed by [`respond`] from the grains alone, so that pairs can be evaluated in parallel
/// and [`ForceSink::apply`]ed in pair order.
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
/// nothing), 10⁴ grains −1 %, the bench heap (2698 grains, in cache) +2 %, within the noise. Measured pair
/// by pair; [`walk`] asks for a whole group of [`LANES`] at once, the group this many pairs on. Two groups on
/// against one, force stage in blocks of 50 steps alternating in one run (docs/SPEED.md, "Session 14"): 10⁵
/// grains 0.988 and 0.981 (33 and 29 of 40 pairs faster; 3 groups 0.971, 4 0.983, 6 0.996), the bench
/// heap 0.9995 and the clogged L = 100 discharge 1.0002, both in cache. Three groups against two (session
/// 16, one thread, pinned): 10⁵ grains 0.978 and 0.978 on a quiet host (30 and 31 of 48 pairs faster;
/// 0.995 with another benchmark on the other core), the bench heap 1.0004 and the clogged discharge 0.9996.
pub(crate) const PREFETCH_AHEAD: usize = 3 * LANES;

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
/// radii in the kernel's float type and the normal damping γ_n = [`ContactLaws::gamma_n`] of the pair's m_eff.
/// The kernel gets exactly the values it computed per step before, so the results are unchanged bit for bit.
/// Only what cannot be derived is stored (24 bytes in f64): the smaller radius comes from the two
/// ([`Self::r_min`]) and whether the pair touches a fixed grain from its higher slot ([`touches_fixed`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairConst<F> {
    /// R_i.
    pub r_i: F,
    /// R_j.
    pub r_j: F,
    /// γ_n of the pair.
    pub gamma_n: F,
}

impl<F: Real> PairConst<F> {
    /// The constants of the pair of slots `i`, `j`.
    #[inline]
    pub fn new(g: &Grains, laws: &ContactLaws<F>, i: usize, j: usize) -> Self {
        Self {
            r_i: F::of(g.radius[i]),
            r_j: F::of(g.radius[j]),
            gamma_n: laws.gamma_n(F::of(g.effective_mass(i, j))),
        }
    }

    /// min(R_i, R_j) in f64, the overlap guard's scale: the grains' own radii, since F is f64
    /// ([`crate::engine::Precision`]).
    #[inline(always)]
    pub fn r_min(&self) -> f64 {
        self.r_i.to_f64().min(self.r_j.to_f64())
    }
}

/// Whether the listed pair of slots `i < j` touches a fixed grain (it then takes
/// [`ContactLaws::fixed_pairs`] when the law set has one): fixed grains hold the slots from `n_free` on, so
/// the higher slot says it.
#[inline(always)]
pub(crate) fn touches_fixed(j: usize, n_free: usize) -> bool {
    j >= n_free
}

/// Evaluates the touching pair `i < j` from its packed grains `a` (slot `i`) and `b` (slot `j`), its
/// constants and its geometry `geom` (formed in f64, then rounded to `F`, by the force loop):
/// relative motion, the kernel, and what the statistics need. `fresh` says the history was just created
/// (zero); `touches_fixed`, that one of the two is a fixed grain ([`touches_fixed`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn respond<F: Real, K: PairKernel<F>>(
    a: &GrainHot,
    b: &GrainHot,
    c: &PairConst<F>,
    geom: &ContactGeometry<F>,
    laws: &K,
    history: &mut [F],
    fresh: bool,
    touches_fixed: bool,
    dt: F,
) -> PairForce {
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
        geom,
        c.gamma_n,
        &kin,
        history,
        Advance { dt, fresh },
        touches_fixed,
    );
    let near = |value: F, cap: F| {
        cap > F::zero() && value.abs().to_f64() >= (1.0 - CAP_MARGIN) * cap.to_f64()
    };
    PairForce {
        fx: r.force_on_j[0].to_f64(),
        fy: r.force_on_j[1].to_f64(),
        torque_i: r.torque_i.to_f64(),
        torque_j: r.torque_j.to_f64(),
        overlap: geom.overlap.to_f64(),
        sliding: near(r.f_t, r.friction_cap),
        rolling_at_cap: near(r.rolling_moment, r.rolling_cap),
    }
}

/// Pairs whose distances the force loops form together ([`Separations`]). Force stage against the loop
/// that took pairs one at a time, in-process paired blocks (docs/SPEED.md, "Session 12"): 4 lanes 1.06,
/// 8 0.86, 16 0.82, 32 0.90 on the bench heap.
pub(crate) const LANES: usize = 16;

/// The packed grains of one group of [`LANES`] pairs, the group's slots checked against them once: one
/// maximum over the 32 slots (a few vector instructions) instead of a check at each of the four reads a
/// pair makes. With no check at all the force stage took 0.93–0.95 of its time; with this one and the
/// sums' one a pair ([`ForceSink::apply`]), 0.94–0.99 on a loaded host (docs/SPEED.md, "Session 17").
struct Group<'a> {
    hot: &'a [GrainHot],
    i: &'a [u32; LANES],
    j: &'a [u32; LANES],
}

impl<'a> Group<'a> {
    /// The group of the pairs `(i[k], j[k])`; panics if a slot lies beyond `hot` (as indexing would).
    #[inline(always)]
    fn new(hot: &'a [GrainHot], i: &'a [u32; LANES], j: &'a [u32; LANES]) -> Self {
        let top = i.iter().chain(j).fold(0, |m, &s| m.max(s));
        assert!(
            (top as usize) < hot.len(),
            "pair list names slot {top} of {} packed grains",
            hot.len()
        );
        Self { hot, i, j }
    }

    /// The packed grains of pair `k`: `i`'s, then `j`'s.
    #[inline(always)]
    fn grains(&self, k: usize) -> (&'a GrainHot, &'a GrainHot) {
        let (a, b) = (self.i[k] as usize, self.j[k] as usize);
        // SAFETY: `new` checked every slot of `i` and `j` against `hot.len()`, and the three fields are
        // shared borrows that no one can change.
        unsafe { (self.hot.get_unchecked(a), self.hot.get_unchecked(b)) }
    }
}

/// The separations of [`LANES`] consecutive pairs, formed before any of their kernels runs: the
/// differences and squared lengths one pair at a time (each reads its own two grains), then the distances
/// and their reciprocals in one loop over the lanes, which the compiler turns into vector square roots and
/// divisions. A kernel's square root and the division that depends on it are the longest chain of its
/// arithmetic (docs/SPEED.md, "Session 9"); formed here, they run several pairs to an instruction and no
/// kernel waits on its own. The values are those the kernel would form (IEEE square root and division are
/// exactly rounded in either unit), so the same bits ([`ContactGeometry::from_distance`]).
struct Separations<F> {
    dx: [[F; 2]; LANES],
    d2: [F; LANES],
    distance: [F; LANES],
    inv: [F; LANES],
}

impl<F: Real> Separations<F> {
    /// The separations of the group's pairs, `j` minus `i`.
    #[inline(always)]
    fn of(group: &Group<'_>) -> Self {
        let mut dx = [[F::zero(); 2]; LANES];
        let mut d2 = [F::zero(); LANES];
        for k in 0..LANES {
            let (a, b) = group.grains(k);
            dx[k] = [F::of(b.x - a.x), F::of(b.y - a.y)];
            d2[k] = dx[k][0] * dx[k][0] + dx[k][1] * dx[k][1];
        }
        let distance = d2.map(F::sqrt);
        let inv = distance.map(F::recip);
        Self {
            dx,
            d2,
            distance,
            inv,
        }
    }

    /// The geometry of pair `k` with constants `c`, `None` if it does not touch.
    #[inline(always)]
    fn geometry(&self, k: usize, c: &PairConst<F>) -> Option<ContactGeometry<F>> {
        ContactGeometry::from_distance(
            self.dx[k],
            self.d2[k],
            self.distance[k],
            self.inv[k],
            c.r_i,
            c.r_j,
        )
    }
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
        // One check for the six sums instead of one each (docs/SPEED.md, "Session 17"). The shortest
        // column's length does not change during a loop, so the compiler computes it once.
        let n = self.fx.len().min(self.fy.len()).min(self.torque.len());
        assert!(i.max(j) < n, "pair ({i}, {j}) beyond the {n} grains");
        let (fx, fy) = (p.fx, p.fy);
        // SAFETY: `i` and `j` are below the length of each of the three columns (checked just above).
        unsafe {
            *self.fx.get_unchecked_mut(i) -= fx;
            *self.fy.get_unchecked_mut(i) -= fy;
            *self.fx.get_unchecked_mut(j) += fx;
            *self.fy.get_unchecked_mut(j) += fy;
            *self.torque.get_unchecked_mut(i) += p.torque_i;
            *self.torque.get_unchecked_mut(j) += p.torque_j;
        }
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

/// A stretch of a pair list in list order, as a force loop walks it: the members, constants, flags and
/// histories (`stride` values a pair) of each pair, and where the fixed slots begin.
pub(crate) struct Stretch<'a, F> {
    /// Lower members.
    pub(crate) i: &'a [u32],
    /// Higher members.
    pub(crate) j: &'a [u32],
    /// The pairs' constants.
    pub(crate) consts: &'a [PairConst<F>],
    /// The pairs' touching flags.
    pub(crate) touching: &'a mut [bool],
    /// The pairs' histories.
    pub(crate) history: &'a mut [F],
    /// The first fixed slot (the grains' `n_free`): a pair whose `j` lies at or past it touches a fixed grain.
    pub(crate) n_free: usize,
}

/// One pair of the slots `a`, `b` as every force loop treats it: a fresh history (the pair did not touch,
/// `t` false) is zeroed, the kernel runs on the geometry `geom` forms (`None`: it does not touch) and the
/// packed grains `grains` gives, `touched` gets its result, and the flag follows. The grains are asked for
/// only once the pair touches: taken before the test, they measured about 2 % slower (docs/SPEED.md,
/// "Session 17"). Zeroing when a pair starts touching rather than when a contact ends measured a few
/// percent faster.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn step_pair<'g, F: Real, K: PairKernel<F>>(
    grains: impl FnOnce() -> (&'g GrainHot, &'g GrainHot),
    (a, b): (usize, usize),
    n_free: usize,
    c: &PairConst<F>,
    geom: impl FnOnce() -> Option<ContactGeometry<F>>,
    laws: &K,
    t: &mut bool,
    h: &mut [F],
    dt: F,
    touched: &mut impl Touched<F>,
) {
    let fresh = !*t;
    if fresh {
        h.fill(F::zero());
    }
    // The geometry after the zeroing: formed first, it measured 5 % slower (docs/SPEED.md, "Session 12").
    *t = match geom() {
        Some(geom) => {
            let fixed = touches_fixed(b, n_free);
            let (ga, gb) = grains();
            let p = respond(ga, gb, c, &geom, laws, h, fresh, fixed, dt);
            touched.add(a, b, &p, c);
            true
        }
        None => false,
    };
}

/// [`step_pair`] forming its own geometry, for a loop that takes pairs one at a time: the result, `None`
/// if the pair does not touch (`n_free`: the first fixed slot).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate_pair<F: Real, K: PairKernel<F>>(
    hot: &[GrainHot],
    (a, b): (usize, usize),
    n_free: usize,
    c: &PairConst<F>,
    laws: &K,
    t: &mut bool,
    h: &mut [F],
    dt: F,
) -> Option<PairForce> {
    let mut out = Kept(None);
    let geom = || geometry(hot, (a, b), c);
    let grains = || (&hot[a], &hot[b]);
    step_pair(grains, (a, b), n_free, c, geom, laws, t, h, dt, &mut out);
    out.0
}

/// Where a force loop puts each touching pair's result ([`walk`]). A trait method marked
/// `#[inline(always)]` rather than a closure: with a closure the walk measured 1.04–1.07× the loop before
/// it, with the method 0.88–0.92× (docs/SPEED.md, "Session 12").
pub(crate) trait Touched<F> {
    /// The touching pair of slots `i < j`, its result `p` and constants `c`.
    fn add(&mut self, i: usize, j: usize, p: &PairForce, c: &PairConst<F>);
}

impl<F, T: Touched<F>> Touched<F> for &mut T {
    #[inline(always)]
    fn add(&mut self, i: usize, j: usize, p: &PairForce, c: &PairConst<F>) {
        (**self).add(i, j, p, c)
    }
}

/// A pair's result kept as it is ([`evaluate_pair`]).
struct Kept(Option<PairForce>);

impl<F> Touched<F> for Kept {
    #[inline(always)]
    fn add(&mut self, _: usize, _: usize, p: &PairForce, _: &PairConst<F>) {
        self.0 = Some(*p);
    }
}

/// The geometry of the pair of slots `(a, b)`, `None` if it does not touch.
#[inline(always)]
fn geometry<F: Real>(
    hot: &[GrainHot],
    (a, b): (usize, usize),
    c: &PairConst<F>,
) -> Option<ContactGeometry<F>> {
    let (a, b) = (&hot[a], &hot[b]);
    let dx = [F::of(b.x - a.x), F::of(b.y - a.y)];
    ContactGeometry::from_separation(dx, c.r_i, c.r_j)
}

/// Walks `pairs` in list order, [`LANES`] at a time: the lanes' separations first ([`Separations`]), then
/// each pair's kernel ([`step_pair`]); `touched` gets every touching pair, in list order. The last
/// `len mod LANES` pairs are taken one by one. `ahead` holds the `j` of the pairs [`PREFETCH_AHEAD`] on (it
/// may run past the stretch, or end early): each group of lanes asks for the grains of the group that many
/// pairs later.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn walk<F: Real, K: PairKernel<F>>(
    pairs: Stretch<'_, F>,
    ahead: &[u32],
    hot: &[GrainHot],
    laws: &K,
    dt: F,
    stride: usize,
    mut touched: impl Touched<F>,
) {
    let Stretch {
        i,
        j,
        consts,
        touching,
        history,
        n_free,
    } = pairs;
    let whole = i.len() / LANES * LANES;
    let (i0, i1) = i.split_at(whole);
    let (j0, j1) = j.split_at(whole);
    let (c0, c1) = consts.split_at(whole);
    let (t0, t1) = touching.split_at_mut(whole);
    let later = ahead
        .chunks_exact(LANES)
        .map(Some)
        .chain(std::iter::repeat(None));
    let (mut h0, h1) = history.split_at_mut(whole * stride);
    let lanes = i0
        .chunks_exact(LANES)
        .zip(j0.chunks_exact(LANES))
        .zip(c0.chunks_exact(LANES))
        .zip(t0.chunks_exact_mut(LANES));
    for ((((il, jl), cl), tl), next) in lanes.zip(later) {
        for &slot in next.into_iter().flatten() {
            prefetch(hot, slot);
        }
        let (il, jl): (&[u32; LANES], &[u32; LANES]) =
            (il.try_into().unwrap(), jl.try_into().unwrap());
        let group = Group::new(hot, il, jl);
        let sep = Separations::of(&group);
        // The lanes' histories split off by slicing rather than in chunks, which a stride of 0 (a
        // frictionless law set) would not allow; on the bench heap this measured as fast as chunks.
        let (hl, rest) = std::mem::take(&mut h0).split_at_mut(LANES * stride);
        h0 = rest;
        for (k, (t, c)) in tl.iter_mut().zip(cl).enumerate() {
            let ab = (il[k] as usize, jl[k] as usize);
            let h = &mut hl[k * stride..(k + 1) * stride];
            let geom = || sep.geometry(k, c);
            let grains = || group.grains(k);
            step_pair(grains, ab, n_free, c, geom, laws, t, h, dt, &mut touched);
        }
    }
    let last = i1.iter().zip(j1).zip(c1).zip(t1);
    for (k, (((&a, &b), c), t)) in last.enumerate() {
        let ab = (a as usize, b as usize);
        let h = &mut h1[k * stride..(k + 1) * stride];
        let geom = || geometry(hot, ab, c);
        let grains = || (&hot[ab.0], &hot[ab.1]);
        step_pair(grains, ab, n_free, c, geom, laws, t, h, dt, &mut touched);
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use granpile_hooks::rolling::RollingConfig;
    use granpile_hooks::tangential::TangentialConfig;
    use granpile_hooks::LawConfig;

    use super::*;
    use crate::state::GrainSpec;

    /// The bits of a value, every NaN counted as one (a NaN's payload is not a result).
    fn bit(v: f64) -> u64 {
        if v.is_nan() {
            u64::MAX
        } else {
            v.to_bits()
        }
    }

    /// The bits of what a touching pair gives.
    fn bits(i: usize, j: usize, p: &PairForce) -> (usize, usize, [u64; 5], bool, bool) {
        let values = [p.fx, p.fy, p.torque_i, p.torque_j, p.overlap].map(bit);
        (i, j, values, p.sliding, p.rolling_at_cap)
    }

    /// Every touching pair's result, in the order the loop gives them.
    #[derive(Default)]
    struct Record(Vec<(usize, usize, [u64; 5], bool, bool)>);

    impl Touched<f64> for Record {
        fn add(&mut self, i: usize, j: usize, p: &PairForce, _: &PairConst<f64>) {
            self.0.push(bits(i, j, p));
        }
    }

    /// A pair list naming a slot beyond the packed grains panics in a group of lanes, as indexing did,
    /// instead of reading past them.
    #[test]
    #[should_panic(expected = "pair list names slot 40 of 40 packed grains")]
    fn a_group_with_a_slot_beyond_the_grains_panics() {
        let laws = ContactLaws::compile(&LawConfig::default()).unwrap();
        let hot = vec![GrainHot::default(); 40];
        let i: Vec<u32> = (0..LANES as u32).collect();
        let mut j: Vec<u32> = (1..=LANES as u32).collect();
        j[LANES - 1] = 40;
        let consts = vec![PairConst::default(); LANES];
        let (mut touching, mut history) = (vec![false; LANES], vec![0.0; LANES]);
        let stretch = Stretch {
            i: &i,
            j: &j,
            consts: &consts,
            touching: &mut touching,
            history: &mut history,
            n_free: 40,
        };
        walk(stretch, &[], &hot, &laws, 1e-3, 1, Record::default());
    }

    /// A pair beyond the force columns panics in [`ForceSink::apply`] instead of writing past them.
    #[test]
    #[should_panic(expected = "pair (2, 5) beyond the 5 grains")]
    fn a_sum_beyond_the_grains_panics() {
        let mut g = Grains::default();
        for k in 0..5 {
            g.push(&GrainSpec::at_rest([k as f64, 0.0], 0.5, 1.0, false));
        }
        let mut sink = ForceSink::new(&mut g);
        let mut stats = ContactStats::default();
        sink.apply::<true>(2, 5, &PairForce::default(), 0.5, &mut stats);
    }

    /// [`walk`] is the plain loop over the pairs, one at a time with the scalar geometry, bit for bit: the
    /// results and their order, the flags and the histories, for stretches shorter than the lanes, of
    /// whole groups of lanes and with the last pairs left over, strides 0, 1 and 2, fresh and continuing
    /// contacts, pairs that do not touch, two grains at one point and a NaN grain.
    #[test]
    fn the_walk_by_lanes_is_the_plain_loop() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let rolling = LawConfig {
            rolling: RollingConfig::fixed(0.05, 0.0),
            ..Default::default()
        };
        let frictionless = LawConfig {
            tangential: TangentialConfig::None,
            ..Default::default()
        };
        let sets = [frictionless, LawConfig::default(), rolling];
        let n = 40;
        let (mut touching_seen, mut fresh_seen) = (0, 0);
        for (stride, cfg) in sets.iter().enumerate() {
            let laws = ContactLaws::compile(cfg).unwrap();
            assert_eq!(laws.history_len(), stride);
            for len in [
                0,
                1,
                LANES - 1,
                LANES,
                LANES + 1,
                2 * LANES,
                3 * LANES + 5,
                150,
            ] {
                let mut v = || rng.random_range(-1.0..1.0);
                let mut hot: Vec<GrainHot> = (0..n)
                    .map(|_| {
                        GrainHot::predicted(2.0 * v(), 2.0 * v(), [v(), v(), v()], [v(), v(), v()])
                    })
                    .collect();
                hot[7].x = hot[6].x;
                hot[7].y = hot[6].y;
                hot[9].y = f64::NAN;
                let mut i: Vec<u32> = Vec::new();
                let mut j: Vec<u32> = Vec::new();
                while i.len() < len {
                    let a = rng.random_range(0..n as u32 - 1);
                    i.push(a);
                    j.push(rng.random_range(a + 1..n as u32));
                }
                if len > LANES + 1 {
                    (i[3], j[3], i[LANES], j[LANES]) = (6, 7, 9, 12);
                }
                let consts: Vec<PairConst<f64>> = (0..len)
                    .map(|_| {
                        let (r_i, r_j): (f64, f64) =
                            (rng.random_range(0.4..0.6), rng.random_range(0.4..0.6));
                        PairConst {
                            r_i,
                            r_j,
                            gamma_n: rng.random_range(0.0..20.0),
                        }
                    })
                    .collect();
                let touching: Vec<bool> = (0..len).map(|_| rng.random_bool(0.5)).collect();
                let history: Vec<f64> = (0..len * stride)
                    .map(|_| rng.random_range(-1e-3..1e-3))
                    .collect();

                let (mut t_walk, mut h_walk) = (touching.clone(), history.clone());
                let mut got = Record::default();
                let stretch = Stretch {
                    i: &i,
                    j: &j,
                    consts: &consts,
                    touching: &mut t_walk,
                    history: &mut h_walk,
                    n_free: n,
                };
                let ahead = j.get(PREFETCH_AHEAD..).unwrap_or_default();
                walk(stretch, ahead, &hot, &laws, 1e-3, stride, &mut got);

                let (mut t_plain, mut h_plain) = (touching.clone(), history.clone());
                let mut want = Vec::new();
                for k in 0..len {
                    let (a, b) = (&hot[i[k] as usize], &hot[j[k] as usize]);
                    let h = &mut h_plain[k * stride..(k + 1) * stride];
                    let fresh = !t_plain[k];
                    if fresh {
                        h.fill(0.0);
                    }
                    let dx = [b.x - a.x, b.y - a.y];
                    let c = &consts[k];
                    let geom = ContactGeometry::from_separation(dx, c.r_i, c.r_j);
                    t_plain[k] = geom.is_some();
                    if let Some(geom) = geom {
                        let p = respond(a, b, c, &geom, &laws, h, fresh, false, 1e-3);
                        want.push(bits(i[k] as usize, j[k] as usize, &p));
                        touching_seen += 1;
                        fresh_seen += usize::from(fresh);
                    }
                }
                assert_eq!(got.0, want, "stride {stride}, {len} pairs");
                assert_eq!(t_walk, t_plain, "stride {stride}, {len} pairs");
                let h_bits = |h: &[f64]| h.iter().copied().map(bit).collect::<Vec<_>>();
                assert_eq!(
                    h_bits(&h_walk),
                    h_bits(&h_plain),
                    "stride {stride}, {len} pairs"
                );
            }
        }
        // Every regime reached: 164 touching pairs with this seed, 75 of them fresh (89 continuing).
        assert!(
            touching_seen > 100 && fresh_seen > 30,
            "{touching_seen} {fresh_seen}"
        );
    }
}
