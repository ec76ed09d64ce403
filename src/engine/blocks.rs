//! The parallel force loop: the pair list cut into blocks of consecutive lower slots, one thread a block,
//! with the serial loop's sums bit for bit whatever the thread count.
//!
//! The canonical list is sorted by `(i, j)` with `i < j`, and the serial loop ([`super::verlet`]) adds every
//! touching pair's results to both grains in list order, from zero. So grain `s` receives, in order: the pairs
//! where it is `j` (ascending `i < s`), then the pairs where it is `i`. The list holds no fixed–fixed pair and
//! the fixed slots follow the free ones, so `i` is always free and a fixed slot is only ever a `j`. Cut the
//! free slots into ranges `S_0 = 0 ≤ S_1 ≤ … ≤ S_T = n_free`, and the list with them (block `b`: the pairs with
//! `i` in `[S_b, S_{b+1})`, consecutive in the list). A pair of block `b` is *local* if its `j` lies in the
//! block's range too, *fixed* if `j` is a fixed slot, *cross* if `j` is a free slot beyond the range
//! (`S_{b+1} ≤ j < n_free`: `j > i` always).
//!
//! 1. **Cross pairs** are evaluated first, every block's in parallel, their results kept.
//! 2. **Blocks**, in parallel, each over its own slots: clear them, add the cross results of the earlier blocks
//!    whose `j` falls in the range (in list order: these have the lowest `i`, so the serial loop adds them
//!    first), then run the block's pairs in list order exactly as the serial loop does (a local pair evaluated
//!    and added to both grains, a fixed pair evaluated, added to `i` and recorded with what its fixed grain
//!    receives, a cross pair's kept result added to `i` only).
//! 3. **Fixed slots**: cleared, then every block's records added in block order, which is list order, as the
//!    serial loop adds them ([`gather_fixed`]).
//! 4. **Statistics** are combined in block order: counts and the largest overlap exactly; the force on fixed
//!    grains as the serial sum, from the same records; the deepest contacts by replaying each block's
//!    successive record holders (a pair that is the deepest so far in the whole list is the deepest so far in
//!    its block, up to a last-bit tie of δ / R_min, which could only change which of two equally deep contacts
//!    the overlap guard names).
//!
//! The grain state is therefore the serial one bit for bit (tests: `thread_count_does_not_change_the_pile`,
//! the bench heap's hash with 1, 2 and 3 threads). Only the cross pairs (those straddling a boundary between
//! free slots: a thin layer, since slots follow the order of the rain) are kept in memory, unlike a per-pair
//! scratch of the whole list, which measured no faster than one thread (docs/SPEED.md).

use rayon::prelude::*;

use granpile_hooks::kernel::PairKernel;
use granpile_hooks::Real;

use super::pair::{self, GrainHot, PairConst, PairForce};
use super::verlet::PairList;
use super::vex;
use super::{ContactStats, DeepestContact};
use crate::state::{GrainId, Grains};

/// The blocks of the current list, refreshed when the list or the thread count changes.
#[derive(Clone, Debug, Default)]
pub(crate) struct Blocks {
    /// `pair_start[b]..pair_start[b + 1]`: the pairs of block `b`.
    pair_start: Vec<usize>,
    /// `slot_start[b]..slot_start[b + 1]`: the free slots block `b` owns (their forces, and the `i` of its
    /// pairs); the last ends at `n_free`.
    slot_start: Vec<usize>,
    /// Every cross pair (list indices, ascending); block `b`'s are `cross[cross_start[b]..cross_start[b + 1]]`.
    cross: Vec<u32>,
    cross_start: Vec<usize>,
    /// The cross pairs' results, in the order of `cross`.
    kept: Vec<Option<PairForce>>,
    /// Each block's statistics, combined after the loop.
    partial: Vec<BlockStats>,
    /// Built for an older list.
    pub(crate) stale: bool,
}

/// The relative cost of evaluating a pair for the cut: 1 for a pair that did not touch at the last
/// evaluation (the distance test), [`TOUCHING_WORK`] for one that did (the whole kernel).
fn pair_work(touching: bool) -> usize {
    if touching {
        TOUCHING_WORK
    } else {
        1
    }
}

/// The cost of a touching pair in distance tests, chosen by the blocks' measured times: bench heap, 10⁵ grains,
/// 2 threads, step 2's two blocks over 3300 steps took 11.50 s and 9.28 s with equal pair counts (weight 1),
/// 10.15 s and 10.18 s with weight 3, and 9.95 s and 11.37 s with weight 8 (docs/SPEED.md).
const TOUCHING_WORK: usize = 3;

/// Pairs per chunk of the parallel work sums of [`Blocks::cut`].
const CUT_CHUNK: usize = if cfg!(test) { 16 } else { 8192 };

/// Statistics of one block, combined in block order by [`Blocks::combine`].
#[derive(Clone, Debug, Default)]
struct BlockStats {
    contacts: usize,
    sliding: usize,
    rolling_at_cap: usize,
    max_overlap: f64,
    /// The block's pairs with a fixed grain that touch, in list order: the fixed slot `j` and what it
    /// receives (`fx`, `fy`, `torque_j`), added to the fixed slots after the loop ([`gather_fixed`]) and
    /// summed into the force on fixed grains ([`Blocks::combine`]).
    on_fixed: Vec<(u32, [f64; 3])>,
    /// The successive deepest contacts of the block: (δ, R_min, i, j, with a fixed grain).
    deepest: Vec<(f64, f64, u32, u32, bool)>,
    /// The block's running deepest (for the record chain).
    running_free: DeepestContact,
    running_fixed: DeepestContact,
    /// Whether the loop counts every statistic or records only the deepest contacts
    /// ([`crate::engine::Engine::set_counting`]).
    counting: bool,
}

impl Blocks {
    /// Cuts `list` over the `n_free` free slots into `threads` blocks at changes of `i`, so that every block
    /// has about as much local work (step 2; step 1 shares the cross pairs out evenly on its own): a first
    /// cut at equal shares of the work says which pairs straddle a boundary, the final cut leaves those out
    /// of the count (a pair with a fixed grain is local to its block).
    /// The work of a pair is [`pair_work`]: a pair that touched at the last evaluation runs the whole
    /// kernel, the others stop at the distance test; the heap's old grains (low slots, at the bottom) touch
    /// far more often than the falling new ones, so equal pair counts leave the first block the longest.
    fn refresh<F: Sync>(&mut self, list: &PairList<F>, n_free: usize, threads: usize) {
        if !self.stale && self.slot_start.len() == threads + 1 && self.slot_start[threads] == n_free
        {
            return;
        }
        let work = |k: usize| pair_work(list.touching[k]);
        self.cut(list, n_free, threads, work);
        let first = (self.slot_start.clone(), self.pair_start.clone());
        let local = |k: usize| {
            let b = first.1.partition_point(|&p| p <= k) - 1;
            let j = list.j[k] as usize;
            if j < first.0[b + 1] || j >= n_free {
                work(k)
            } else {
                0
            }
        };
        self.cut(list, n_free, threads, local);
        self.cross.clear();
        self.cross_start.clear();
        for b in 0..threads {
            self.cross_start.push(self.cross.len());
            let end = self.slot_start[b + 1] as u32;
            let (p0, p1) = (self.pair_start[b], self.pair_start[b + 1]);
            let is_cross = |k: &usize| (end..n_free as u32).contains(&list.j[*k]);
            // In parallel, in order (a parallel extend keeps the order of the items).
            (self.cross).par_extend((p0..p1).into_par_iter().filter(is_cross).map(|k| k as u32));
        }
        self.cross_start.push(self.cross.len());
        self.partial.resize_with(threads, BlockStats::default);
        self.partial.truncate(threads);
        self.stale = false;
    }

    /// Boundaries over the free slots `0..n_free` at equal shares of the total `work` of the pairs, moved to
    /// the next change of `i`. Called inside the pool: the work is summed per chunk of pairs in parallel,
    /// and the walk to each share skips the chunks that end below it, so it stops where a walk pair by pair
    /// stops (integer sums: the same cut).
    fn cut<F: Sync>(
        &mut self,
        list: &PairList<F>,
        n_free: usize,
        threads: usize,
        work: impl Fn(usize) -> usize + Sync,
    ) {
        let n = list.i.len();
        let chunk_work: Vec<usize> = (0..n.div_ceil(CUT_CHUNK))
            .into_par_iter()
            .map(|c| {
                (c * CUT_CHUNK..((c + 1) * CUT_CHUNK).min(n))
                    .map(&work)
                    .sum()
            })
            .collect();
        let total: usize = chunk_work.iter().sum();
        self.slot_start.clear();
        self.pair_start.clear();
        self.slot_start.push(0);
        self.pair_start.push(0);
        let mut seen = 0;
        let mut k = 0;
        for b in 1..threads {
            let target = b * total / threads;
            while k < n && seen < target {
                // A whole chunk that ends below the share: the walk would pass all of it (work ≥ 0).
                let whole = chunk_work[k / CUT_CHUNK];
                if k % CUT_CHUNK == 0 && seen + whole < target {
                    seen += whole;
                    k = (k + CUT_CHUNK).min(n);
                } else {
                    seen += work(k);
                    k += 1;
                }
            }
            // The slot of that pair, never below the previous boundary; the block starts at its first pair.
            let s = list.i.get(k).map_or(n_free, |&i| i as usize);
            let s = s.max(self.slot_start[b - 1]);
            self.slot_start.push(s);
            self.pair_start
                .push(list.i.partition_point(|&i| (i as usize) < s));
        }
        self.slot_start.push(n_free);
        self.pair_start.push(n);
    }

    /// The statistics of the blocks, in block order, into `stats` (reset by the caller).
    fn combine(&self, id: &[GrainId], stats: &mut ContactStats) {
        for p in &self.partial {
            stats.contacts += p.contacts;
            stats.sliding += p.sliding;
            stats.rolling_at_cap += p.rolling_at_cap;
            stats.max_overlap = stats.max_overlap.max(p.max_overlap);
            for (_, f) in p.on_fixed.iter().filter(|_| p.counting) {
                stats.force_on_fixed[0] += f[0];
                stats.force_on_fixed[1] += f[1];
            }
            for &(overlap, r_min, i, j, fixed) in &p.deepest {
                let deepest = if fixed {
                    &mut stats.deepest_fixed
                } else {
                    &mut stats.deepest_free
                };
                deepest.record_with(overlap, r_min, || (id[i as usize], id[j as usize]));
            }
        }
    }
}

impl BlockStats {
    /// Empties the block's statistics for a new loop (keeping the buffers), which counts every statistic
    /// if `counting`.
    fn reset(&mut self, counting: bool) {
        self.counting = counting;
        (
            self.contacts,
            self.sliding,
            self.rolling_at_cap,
            self.max_overlap,
        ) = (0, 0, 0, 0.0);
        self.on_fixed.clear();
        self.deepest.clear();
        self.running_free = DeepestContact::default();
        self.running_fixed = DeepestContact::default();
    }

    /// [`super::pair::ForceSink::count`] for one block: the same statistics, kept for [`Blocks::combine`]
    /// (`fixed`: `j` is a fixed slot; the block has recorded its force in `on_fixed`). `i` is always free:
    /// the list holds no fixed–fixed pair and fixed slots follow the free ones.
    #[inline(always)]
    fn count(&mut self, i: usize, j: usize, p: &PairForce, r_min: f64, fixed: bool) {
        let overlap = p.overlap;
        if self.counting {
            self.contacts += 1;
            self.max_overlap = self.max_overlap.max(overlap);
            self.sliding += usize::from(p.sliding);
            self.rolling_at_cap += usize::from(p.rolling_at_cap);
        }
        let running = if fixed {
            &mut self.running_fixed
        } else {
            &mut self.running_free
        };
        if overlap > running.fraction * r_min {
            running.record(overlap, r_min, 0, 0);
            self.deepest
                .push((overlap, r_min, i as u32, j as u32, fixed));
        }
    }
}

/// One thread's share of the cross pairs in step 1: their list indices (ascending, from `p0` on) and the
/// flags and histories of the list range `p0..` that holds them.
struct CrossShare<'a, F> {
    p0: usize,
    pairs: &'a [u32],
    touching: &'a mut [bool],
    history: &'a mut [F],
}

/// Step 1 for one share: every cross pair evaluated as the serial loop would, its result kept in `out`. A
/// function of its own for the reason given at [`run_block`].
#[inline(never)]
fn run_cross<F: Real, K: PairKernel<F>, const S: usize>(task: CrossTask<'_, F, K, S>) {
    vex::run(task)
}

/// [`run_cross`]'s work, as [`vex::run`] compiles it.
struct CrossTask<'a, F, K, const S: usize> {
    out: &'a mut [Option<PairForce>],
    share: CrossShare<'a, F>,
    members: (&'a [u32], &'a [u32], &'a [PairConst<F>]),
    hot: &'a [GrainHot],
    laws: &'a K,
    dt: F,
    stride: usize,
    n_free: usize,
}

impl<F: Real, K: PairKernel<F>, const S: usize> vex::Body for CrossTask<'_, F, K, S> {
    type Out = ();

    #[inline(always)]
    fn run(self) {
        let CrossTask {
            out,
            share,
            members: (i, j, consts),
            hot,
            laws,
            dt,
            stride,
            n_free,
        } = self;
        let CrossShare {
            p0,
            pairs,
            touching,
            history,
        } = share;
        let stride = stride_of::<S>(stride);
        for (o, &k) in out.iter_mut().zip(pairs) {
            let (k, l) = (k as usize, k as usize - p0);
            let ab = (i[k] as usize, j[k] as usize);
            let h = &mut history[l * stride..(l + 1) * stride];
            let (c, t) = (&consts[k], &mut touching[l]);
            *o = pair::evaluate_pair(hot, ab, n_free, c, laws, t, h, dt);
        }
    }
}

/// The forces and torques of the slots `s0..s0 + fx.len()` that one block owns.
struct BlockSums<'a> {
    s0: usize,
    fx: &'a mut [f64],
    fy: &'a mut [f64],
    torque: &'a mut [f64],
}

/// One block's pairs: their members, constants, flags and histories, and its cross pairs: their places in the
/// block (ascending) and their kept results.
struct BlockPairs<'a, F> {
    i: &'a [u32],
    j: &'a [u32],
    consts: &'a [PairConst<F>],
    touching: &'a mut [bool],
    history: &'a mut [F],
    /// The list index of the block's first pair.
    p0: usize,
    /// The list indices of the block's cross pairs.
    cross_at: &'a [u32],
    cross: &'a [Option<PairForce>],
}

/// Step 2 of one block, after the earlier blocks' cross results: its pairs in list order exactly as the serial
/// loop runs them ([`BlockRun`]). The runs of pairs between two cross pairs are walked by the serial loop's
/// own walk ([`pair::walk`]), so that a pair is not tested for being a cross pair.
/// A function of its own, with the slices passed in, on purpose: written inside the parallel closure, with
/// the slices captured, the same loop over one block took 1.77 s where this one takes 1.48 s (10⁴ grains,
/// one thread, 6000 steps; the serial loop 0.98 s; docs/SPEED.md).
#[inline(never)]
fn run_block<F: Real, K: PairKernel<F>, const S: usize>(task: BlockTask<'_, F, K, S>) {
    vex::run(task)
}

/// [`run_block`]'s work, as [`vex::run`] compiles it.
struct BlockTask<'a, F, K, const S: usize> {
    sums: BlockSums<'a>,
    pairs: BlockPairs<'a, F>,
    hot: &'a [GrainHot],
    laws: &'a K,
    dt: F,
    stride: usize,
    part: &'a mut BlockStats,
    n_free: usize,
}

impl<F: Real, K: PairKernel<F>, const S: usize> vex::Body for BlockTask<'_, F, K, S> {
    type Out = ();

    #[inline(always)]
    fn run(self) {
        let BlockTask {
            sums,
            pairs,
            hot,
            laws,
            dt,
            stride,
            part,
            n_free,
        } = self;
        let BlockSums { s0, fx, fy, torque } = sums;
        let BlockPairs {
            i,
            j,
            consts,
            mut touching,
            mut history,
            p0,
            cross_at,
            cross,
        } = pairs;
        let stride = stride_of::<S>(stride);
        // One length for the three sums, so that one index check covers all of them.
        let n = fx.len();
        let mut run = BlockRun {
            s0,
            n_free,
            fx,
            fy: &mut fy[..n],
            torque: &mut torque[..n],
            part,
        };
        // The runs end at each cross pair and at the block's end.
        let ends = cross_at.iter().map(|&k| k as usize - p0).chain([i.len()]);
        let mut from = 0;
        for (at, kept) in ends.zip(cross.iter().map(Some).chain([None])) {
            let (t, t_rest) = std::mem::take(&mut touching).split_at_mut(at - from);
            let (h, h_rest) = std::mem::take(&mut history).split_at_mut((at - from) * stride);
            let stretch = pair::Stretch {
                i: &i[from..at],
                j: &j[from..at],
                consts: &consts[from..at],
                touching: t,
                history: h,
                n_free,
            };
            // The prefetch looks past the run, across the cross pairs, to the block's end.
            let ahead = j.get(from + pair::PREFETCH_AHEAD..).unwrap_or_default();
            pair::walk(stretch, ahead, hot, laws, dt, stride, &mut run);
            if let Some(Some(p)) = kept {
                run.cross(i[at], j[at], p, consts[at].r_min());
            }
            // Past the cross pair: its flag and history were advanced in step 1.
            touching = t_rest.get_mut(1..).unwrap_or_default();
            history = h_rest.get_mut(stride..).unwrap_or_default();
            from = at + 1;
        }
    }
}

/// What [`run_block`] writes while it walks one block's pairs: the block's sums (from slot `s0` on) and its
/// statistics.
struct BlockRun<'a, 'b> {
    s0: usize,
    n_free: usize,
    fx: &'a mut [f64],
    fy: &'a mut [f64],
    torque: &'a mut [f64],
    part: &'b mut BlockStats,
}

impl<F: Real> pair::Touched<F> for BlockRun<'_, '_> {
    /// The touching pair `a < b` of the block, not a cross pair: added to both grains, or to `a` and
    /// recorded for the fixed slot `b`.
    #[inline(always)]
    fn add(&mut self, a: usize, b: usize, p: &PairForce, c: &PairConst<F>) {
        let (s0, r_min) = (self.s0, c.r_min());
        self.on_i(a, p);
        let fixed = b >= self.n_free;
        if fixed {
            self.part
                .on_fixed
                .push((b as u32, [p.fx, p.fy, p.torque_j]));
        } else {
            self.fx[b - s0] += p.fx;
            self.fy[b - s0] += p.fy;
            self.torque[b - s0] += p.torque_j;
        }
        self.part.count(a, b, p, r_min, fixed);
    }
}

impl BlockRun<'_, '_> {
    /// A touching cross pair's kept result, added to its `i`; its `j` is a free grain of a later block.
    #[inline(always)]
    fn cross(&mut self, pi: u32, pj: u32, p: &PairForce, r_min: f64) {
        self.on_i(pi as usize, p);
        self.part.count(pi as usize, pj as usize, p, r_min, false);
    }

    /// The pair's force and torque on its `i`, the slot `a` of this block.
    #[inline(always)]
    fn on_i(&mut self, a: usize, p: &PairForce) {
        let s0 = self.s0;
        self.fx[a - s0] -= p.fx;
        self.fy[a - s0] -= p.fy;
        self.torque[a - s0] += p.torque_i;
    }
}

/// Splits `v` into the consecutive pieces `bounds[b]..bounds[b + 1]` (times `scale`).
fn pieces<'a, T>(mut v: &'a mut [T], bounds: &[usize], scale: usize) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len() - 1);
    for w in bounds.windows(2) {
        let (head, tail) = std::mem::take(&mut v).split_at_mut((w[1] - w[0]) * scale);
        out.push(head);
        v = tail;
    }
    out
}

/// The parallel force loop (module docs): the grains' forces and torques (every slot written, no clearing
/// needed) and `stats` (reset by the caller), bit for bit those of the serial loop.
#[allow(clippy::too_many_arguments)]
pub(crate) fn accumulate_blocks<F: Real, K: PairKernel<F>>(
    g: &mut Grains,
    hot: &[GrainHot],
    consts: &[PairConst<F>],
    laws: &K,
    list: &mut PairList<F>,
    dt: F,
    stats: &mut ContactStats,
    blocks: &mut Blocks,
    threads: usize,
    counting: bool,
) {
    // The common history strides as constants, as in the serial loop: with the stride known, zeroing a
    // fresh history is a store or two instead of a call to memset, and the slicing folds away. With a
    // stride read at run time the one-block loop measured 1.6–1.9× slower than the serial loop on the same
    // pairs (docs/SPEED.md).
    match K::STRIDE.unwrap_or(list.stride) {
        0 => blocks_with::<F, K, 0>(
            g, hot, consts, laws, list, dt, stats, blocks, threads, counting,
        ),
        1 => blocks_with::<F, K, 1>(
            g, hot, consts, laws, list, dt, stats, blocks, threads, counting,
        ),
        2 => blocks_with::<F, K, 2>(
            g, hot, consts, laws, list, dt, stats, blocks, threads, counting,
        ),
        _ => blocks_with::<F, K, ANY_STRIDE>(
            g, hot, consts, laws, list, dt, stats, blocks, threads, counting,
        ),
    }
}

/// The `S` of [`blocks_with`] for a history stride that is only known at run time.
const ANY_STRIDE: usize = usize::MAX;

/// The history stride: `S`, or the run-time `dynamic` one when `S` is [`ANY_STRIDE`]. Called where the
/// stride arrives as a value (a capture, a parameter), so that the compiler still sees the constant.
#[inline(always)]
fn stride_of<const S: usize>(dynamic: usize) -> usize {
    if S == ANY_STRIDE {
        dynamic
    } else {
        S
    }
}

/// [`accumulate_blocks`] for the history stride `S` ([`stride_of`]).
#[allow(clippy::too_many_arguments)]
fn blocks_with<F: Real, K: PairKernel<F>, const S: usize>(
    g: &mut Grains,
    hot: &[GrainHot],
    consts: &[PairConst<F>],
    laws: &K,
    list: &mut PairList<F>,
    dt: F,
    stats: &mut ContactStats,
    blocks: &mut Blocks,
    threads: usize,
    counting: bool,
) {
    let (slots, n_free) = (g.len(), g.n_free);
    blocks.refresh(list, n_free, threads);
    let stride = stride_of::<S>(list.stride);
    let PairList {
        i,
        j,
        touching,
        history,
        ..
    } = list;
    let (i, j) = (&i[..], &j[..]);
    let Blocks {
        pair_start,
        slot_start,
        cross,
        cross_start,
        kept,
        partial,
        ..
    } = blocks;
    let (pair_start, slot_start, cross, cross_start) = (
        &pair_start[..],
        &slot_start[..],
        &cross[..],
        &cross_start[..],
    );
    // 1. The cross pairs, in equal shares over the threads (each share's pairs lie in one range of the list).
    let share = cross.len().div_ceil(threads).max(1);
    let mut bounds: Vec<usize> = vec![0];
    bounds.extend(cross.chunks(share).skip(1).map(|c| c[0] as usize));
    bounds.push(touching.len());
    kept.clear();
    kept.resize(cross.len(), None);
    kept.par_chunks_mut(share)
        .zip(cross.par_chunks(share))
        .zip(pieces(&mut touching[..], &bounds, 1))
        .zip(pieces(&mut history[..], &bounds, stride))
        .enumerate()
        .for_each(|(c, (((out, ks), touching), history))| {
            let share = CrossShare {
                p0: bounds[c],
                pairs: ks,
                touching,
                history,
            };
            run_cross(CrossTask::<F, K, S> {
                out,
                share,
                members: (i, j, consts),
                hot,
                laws,
                dt,
                stride,
                n_free,
            })
        });

    // 2. Every block over its own free slots.
    let kept = &kept[..];
    pieces(&mut g.fx[..n_free], slot_start, 1)
        .into_par_iter()
        .zip(pieces(&mut g.fy[..n_free], slot_start, 1))
        .zip(pieces(&mut g.torque[..n_free], slot_start, 1))
        .zip(pieces(&mut touching[..], pair_start, 1))
        .zip(pieces(&mut history[..], pair_start, stride))
        .zip(partial.par_iter_mut())
        .enumerate()
        .for_each(|(b, (((((fx, fy), torque), touching), history), part))| {
            let (s0, s1) = (slot_start[b], slot_start[b + 1]);
            let (p0, p1) = (pair_start[b], pair_start[b + 1]);
            part.reset(counting);
            fx.fill(0.0);
            fy.fill(0.0);
            torque.fill(0.0);
            // The cross pairs of earlier blocks that end here come first in the serial sums.
            let earlier = cross_start[b];
            for (&k, r) in cross[..earlier].iter().zip(&kept[..earlier]) {
                let s = j[k as usize] as usize;
                if let (Some(p), true) = (r, (s0..s1).contains(&s)) {
                    fx[s - s0] += p.fx;
                    fy[s - s0] += p.fy;
                    torque[s - s0] += p.torque_j;
                }
            }
            let own = BlockPairs {
                i: &i[p0..p1],
                j: &j[p0..p1],
                consts: &consts[p0..p1],
                touching,
                history,
                p0,
                cross_at: &cross[cross_start[b]..cross_start[b + 1]],
                cross: &kept[cross_start[b]..cross_start[b + 1]],
            };
            run_block(BlockTask::<F, K, S> {
                sums: BlockSums { s0, fx, fy, torque },
                pairs: own,
                hot,
                laws,
                dt,
                stride,
                part,
                n_free,
            });
        });

    // 3. The fixed slots' sums and the statistics, in block order.
    gather_fixed(g, partial);
    blocks.combine(&g.id[..slots], stats);
}

/// The forces and torques of the fixed slots: every block's touching pairs with a fixed grain, in block order
/// and so in list order, added from zero, as the serial loop adds them (a fixed slot is only ever the `j` of
/// a pair). The blocks own the free slots only, so that these pairs, the substrate's, are no cross pairs:
/// with fixed slots in the last block they were most of the cross pairs (on the bench heap of 10⁵ grains, 2
/// threads, 33 562 cross pairs before, 5 589 after; docs/SPEED.md).
fn gather_fixed(g: &mut Grains, partial: &[BlockStats]) {
    let (slots, n_free) = (g.len(), g.n_free);
    g.fx[n_free..slots].fill(0.0);
    g.fy[n_free..slots].fill(0.0);
    g.torque[n_free..slots].fill(0.0);
    for &(s, [fx, fy, torque]) in partial.iter().flat_map(|p| &p.on_fixed) {
        let s = s as usize;
        g.fx[s] += fx;
        g.fy[s] += fy;
        g.torque[s] += torque;
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{pair_work, Blocks, CUT_CHUNK};
    use crate::engine::verlet::PairList;

    /// The cut of the walk pair by pair, as it was before the walk skipped whole chunks.
    fn walked(list: &PairList<f64>, n_free: usize, threads: usize) -> (Vec<usize>, Vec<usize>) {
        let n = list.i.len();
        let work = |k: usize| pair_work(list.touching[k]);
        let total: usize = (0..n).map(work).sum();
        let (mut slots, mut pairs) = (vec![0], vec![0]);
        let (mut seen, mut k) = (0, 0);
        for b in 1..threads {
            let target = b * total / threads;
            while k < n && seen < target {
                seen += work(k);
                k += 1;
            }
            let s = list
                .i
                .get(k)
                .map_or(n_free, |&i| i as usize)
                .max(slots[b - 1]);
            slots.push(s);
            pairs.push(list.i.partition_point(|&i| (i as usize) < s));
        }
        slots.push(n_free);
        pairs.push(n);
        (slots, pairs)
    }

    /// The chunked walk of [`Blocks::cut`] stops where the walk pair by pair stops, for lists shorter and
    /// longer than a chunk, few and many touching pairs, and thread counts up to more blocks than slots.
    #[test]
    fn the_chunked_cut_is_the_walk_pair_by_pair() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for n_pairs in [0, 5, CUT_CHUNK, 7 * CUT_CHUNK + 3, 40 * CUT_CHUNK] {
            for touching_in_8 in [0, 1, 4, 8] {
                let n_free = 1 + n_pairs / 3;
                let mut i: Vec<u32> = (0..n_pairs)
                    .map(|_| rng.random_range(0..n_free as u32))
                    .collect();
                i.sort_unstable();
                let list = PairList {
                    j: i.iter().map(|&i| i + 1).collect(),
                    touching: (0..n_pairs)
                        .map(|_| rng.random_range(0..8) < touching_in_8)
                        .collect(),
                    i,
                    ..Default::default()
                };
                for threads in [1, 2, 3, 7, 64] {
                    let mut b = Blocks::default();
                    pool.install(|| b.cut(&list, n_free, threads, |k| pair_work(list.touching[k])));
                    let want = walked(&list, n_free, threads);
                    assert_eq!(
                        (b.slot_start, b.pair_start),
                        want,
                        "{n_pairs} {touching_in_8} {threads}"
                    );
                }
            }
        }
    }
}
