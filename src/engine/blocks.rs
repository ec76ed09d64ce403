//! The parallel force loop: the pair list cut into blocks of consecutive lower slots, one thread a block,
//! with the serial loop's sums bit for bit whatever the thread count.
//!
//! The canonical list is sorted by `(i, j)` with `i < j`, and the serial loop ([`super::verlet`]) adds every
//! touching pair's results to both grains in list order, from zero. So grain `s` receives, in order: the pairs
//! where it is `j` (ascending `i < s`), then the pairs where it is `i`. Cut the slots into ranges
//! `S_0 = 0 ≤ S_1 ≤ … ≤ S_T = slots`, and the list with them (block `b`: the pairs with `i` in `[S_b, S_{b+1})`,
//! consecutive in the list). A pair of block `b` is *local* if its `j` lies in the block's range too, *cross*
//! if beyond it (`j ≥ S_{b+1}`: `j > i` always).
//!
//! 1. **Cross pairs** are evaluated first, every block's in parallel, their results kept.
//! 2. **Blocks**, in parallel, each over its own slots: clear them, add the cross results of the earlier blocks
//!    whose `j` falls in the range (in list order: these have the lowest `i`, so the serial loop adds them
//!    first), then run the block's pairs in list order exactly as the serial loop does (a local pair evaluated
//!    and added to both grains, a cross pair's kept result added to `i` only).
//! 3. **Statistics** are combined in block order: counts and the largest overlap exactly; the force on fixed
//!    grains as the serial sum, from each block's list of fixed-pair forces in list order; the deepest
//!    contacts by replaying each block's successive record holders (a pair that is the deepest so far in the
//!    whole list is the deepest so far in its block, up to a last-bit tie of δ / R_min, which could only change
//!    which of two equally deep contacts the overlap guard names).
//!
//! The grain state is therefore the serial one bit for bit (tests: `thread_count_does_not_change_the_pile`,
//! the bench heap's hash with 1, 2 and 3 threads). Only the cross pairs (those straddling a slot boundary: a
//! thin layer, since slots follow the order of the rain) are kept in memory, unlike a per-pair scratch of the
//! whole list, which measured no faster than one thread (docs/SPEED.md).

use rayon::prelude::*;

use granpile_hooks::{ContactLaws, Real};

use super::pair::{self, GrainHot, PairConst, PairForce};
use super::verlet::PairList;
use super::{ContactStats, DeepestContact};
use crate::state::{GrainId, Grains};

/// The blocks of the current list, refreshed when the list or the thread count changes.
#[derive(Clone, Debug, Default)]
pub(crate) struct Blocks {
    /// `pair_start[b]..pair_start[b + 1]`: the pairs of block `b`.
    pair_start: Vec<usize>,
    /// `slot_start[b]..slot_start[b + 1]`: the slots block `b` owns (their forces, and the `i` of its pairs).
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

/// Statistics of one block, combined in block order by [`Blocks::combine`].
#[derive(Clone, Debug, Default)]
struct BlockStats {
    contacts: usize,
    sliding: usize,
    rolling_at_cap: usize,
    max_overlap: f64,
    /// The signed forces on fixed grains, in list order.
    on_fixed: Vec<[f64; 2]>,
    /// The successive deepest contacts of the block: (δ, R_min, i, j, with a fixed grain).
    deepest: Vec<(f64, f64, u32, u32, bool)>,
    /// The block's running deepest (for the record chain).
    running_free: DeepestContact,
    running_fixed: DeepestContact,
}

impl Blocks {
    /// Cuts `list` over `slots` slots into `threads` blocks at changes of `i`, so that every block has about
    /// as much local work (step 2; step 1 shares the cross pairs out evenly on its own): a first cut at equal
    /// shares of the work says which pairs straddle a boundary, the final cut leaves those out of the count.
    /// The work of a pair is [`pair_work`]: a pair that touched at the last evaluation runs the whole
    /// kernel, the others stop at the distance test; the heap's old grains (low slots, at the bottom) touch
    /// far more often than the falling new ones, so equal pair counts leave the first block the longest.
    fn refresh<F>(&mut self, list: &PairList<F>, slots: usize, threads: usize) {
        if !self.stale && self.slot_start.len() == threads + 1 && self.slot_start[threads] == slots
        {
            return;
        }
        let work = |k: usize| pair_work(list.touching[k]);
        self.cut(list, slots, threads, work);
        let first = (self.slot_start.clone(), self.pair_start.clone());
        let local = |k: usize| {
            let b = first.1.partition_point(|&p| p <= k) - 1;
            if (list.j[k] as usize) < first.0[b + 1] {
                work(k)
            } else {
                0
            }
        };
        self.cut(list, slots, threads, local);
        self.cross.clear();
        self.cross_start.clear();
        for b in 0..threads {
            self.cross_start.push(self.cross.len());
            let end = self.slot_start[b + 1] as u32;
            let (p0, p1) = (self.pair_start[b], self.pair_start[b + 1]);
            self.cross
                .extend((p0..p1).filter(|&k| list.j[k] >= end).map(|k| k as u32));
        }
        self.cross_start.push(self.cross.len());
        self.partial.resize_with(threads, BlockStats::default);
        self.partial.truncate(threads);
        self.stale = false;
    }

    /// Boundaries at equal shares of the total `work` of the pairs, moved to the next change of `i`.
    fn cut<F>(
        &mut self,
        list: &PairList<F>,
        slots: usize,
        threads: usize,
        work: impl Fn(usize) -> usize,
    ) {
        let n = list.i.len();
        let total: usize = (0..n).map(&work).sum();
        self.slot_start.clear();
        self.pair_start.clear();
        self.slot_start.push(0);
        self.pair_start.push(0);
        let mut seen = 0;
        let mut k = 0;
        for b in 1..threads {
            let target = b * total / threads;
            while k < n && seen < target {
                seen += work(k);
                k += 1;
            }
            // The slot of that pair, never below the previous boundary; the block starts at its first pair.
            let s = list.i.get(k).map_or(slots, |&i| i as usize);
            let s = s.max(self.slot_start[b - 1]);
            self.slot_start.push(s);
            self.pair_start
                .push(list.i.partition_point(|&i| (i as usize) < s));
        }
        self.slot_start.push(slots);
        self.pair_start.push(n);
    }

    /// The statistics of the blocks, in block order, into `stats` (reset by the caller).
    fn combine(&self, id: &[GrainId], stats: &mut ContactStats) {
        for p in &self.partial {
            stats.contacts += p.contacts;
            stats.sliding += p.sliding;
            stats.rolling_at_cap += p.rolling_at_cap;
            stats.max_overlap = stats.max_overlap.max(p.max_overlap);
            for f in &p.on_fixed {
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
    /// Empties the block's statistics for a new loop (keeping the buffers).
    fn reset(&mut self) {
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

    /// [`super::pair::ForceSink::count`] for one block: the same statistics, kept for [`Blocks::combine`].
    #[inline(always)]
    fn count(&mut self, i: usize, j: usize, p: &PairForce, r_min: f64, n_free: usize) {
        self.contacts += 1;
        let overlap = p.overlap;
        self.max_overlap = self.max_overlap.max(overlap);
        self.sliding += usize::from(p.sliding);
        self.rolling_at_cap += usize::from(p.rolling_at_cap);
        let fixed = j >= n_free || i >= n_free;
        if j >= n_free {
            self.on_fixed.push([p.fx, p.fy]);
        } else if i >= n_free {
            self.on_fixed.push([-p.fx, -p.fy]);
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
pub(crate) fn accumulate_blocks<F: Real>(
    g: &mut Grains,
    hot: &[GrainHot],
    consts: &[PairConst<F>],
    laws: &ContactLaws<F>,
    list: &mut PairList<F>,
    dt: F,
    stats: &mut ContactStats,
    blocks: &mut Blocks,
    threads: usize,
) {
    let slots = g.len();
    blocks.refresh(list, slots, threads);
    let (stride, n_free) = (list.stride, g.n_free);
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
    // The serial loop's treatment of one pair: a fresh history is zeroed, the kernel runs, the flag follows.
    let evaluate = |k: usize, t: &mut bool, h: &mut [F]| {
        let fresh = !*t;
        if fresh {
            h.fill(F::zero());
        }
        let (a, b) = (&hot[i[k] as usize], &hot[j[k] as usize]);
        let p = pair::evaluate(a, b, &consts[k], laws, h, fresh, dt);
        *t = p.is_some();
        p
    };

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
            let p0 = bounds[c];
            for (o, &k) in out.iter_mut().zip(ks) {
                let l = k as usize - p0;
                *o = evaluate(
                    k as usize,
                    &mut touching[l],
                    &mut history[l * stride..(l + 1) * stride],
                );
            }
        });

    // 2. Every block over its own slots.
    let kept = &kept[..];
    pieces(&mut g.fx[..slots], slot_start, 1)
        .into_par_iter()
        .zip(pieces(&mut g.fy[..slots], slot_start, 1))
        .zip(pieces(&mut g.torque[..slots], slot_start, 1))
        .zip(pieces(&mut touching[..], pair_start, 1))
        .zip(pieces(&mut history[..], pair_start, stride))
        .zip(partial.par_iter_mut())
        .enumerate()
        .for_each(|(b, (((((fx, fy), torque), touching), history), part))| {
            let (s0, s1) = (slot_start[b], slot_start[b + 1]);
            let (p0, p1) = (pair_start[b], pair_start[b + 1]);
            part.reset();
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
            let mut next_cross = kept[cross_start[b]..cross_start[b + 1]].iter();
            for k in p0..p1 {
                let (a, c) = (i[k] as usize - s0, j[k] as usize);
                let l = k - p0;
                let r = if c < s1 {
                    let r = evaluate(
                        k,
                        &mut touching[l],
                        &mut history[l * stride..(l + 1) * stride],
                    );
                    if let Some(p) = &r {
                        fx[a] -= p.fx;
                        fy[a] -= p.fy;
                        fx[c - s0] += p.fx;
                        fy[c - s0] += p.fy;
                        torque[a] += p.torque_i;
                        torque[c - s0] += p.torque_j;
                    }
                    r
                } else {
                    let r = *next_cross.next().expect("one kept result per cross pair");
                    if let Some(p) = &r {
                        fx[a] -= p.fx;
                        fy[a] -= p.fy;
                        torque[a] += p.torque_i;
                    }
                    r
                };
                if let Some(p) = &r {
                    part.count(i[k] as usize, c, p, consts[k].r_min, n_free);
                }
            }
        });

    // 3. The statistics, in block order.
    blocks.combine(&g.id[..slots], stats);
}
