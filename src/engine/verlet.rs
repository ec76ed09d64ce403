//! The Verlet pair list both engines step: pairs in canonical order with their contact history (structure of
//! arrays), the displacement budgets that say when to rebuild it, the force loop over it, and the carrying of history
//! across rebuilds and slot changes. An engine only supplies the candidate pairs of a rebuild: the native
//! engine from its cell list ([`VerletList::rebuild_sorted`]), the Rapier engine from rapier2d's broad phase
//! ([`VerletList::rebuild_from_candidates`]).
//!
//! ## Invariants
//! - **Canonical.** After a rebuild the list holds exactly the slot pairs `i < j`, not both fixed, with centre
//!   distance `< r_i + r_j + skin` at the rebuild positions, strictly ascending by `(i, j)`. The force loop adds
//!   the same numbers in the same order however and whenever the list was built, so trajectories depend
//!   neither on the skin, nor on checkpoint restarts, nor on the engine.
//! - **Complete.** Every touching pair is listed. A rebuild gives each free grain a displacement budget and
//!   watches some pairs ([`Budgets`]) such that no unlisted pair can close its gap (`≥ skin`) while every
//!   grain stays within its budget of its position at the rebuild (its anchor) and every watched pair's
//!   relative displacement stays below its gap; the list is rebuilt before that can fail. A grain far from
//!   all others (a rain grain in free fall) gets a budget of up to `B` (a quarter diameter), one whose
//!   nearest unlisted neighbour is at the skin about `skin / 2` (the former uniform rule). `moved` bounds
//!   the displacement since the last exact measure from above (a sum of per-step maxima); the exact measure
//!   runs when it passes the least room left (`slack`).
//! - **History.** `touching[k]` says pair `k` touched at the last force evaluation; its `stride` history values
//!   are then live, oriented from slot `i` to slot `j`; otherwise they are dead (never read, zeroed when the
//!   pair starts touching). A pair that stops touching loses its history; one that starts touching is *fresh*
//!   (zero history, onset correction).
//! - **Across rebuilds** (slots unchanged) history is carried by a linear merge of the old and the new sorted
//!   list: no hashing, and no allocation once the buffers have grown.
//! - **Across slot changes** (grains added, removed, restored) the contacts are held by grain id from
//!   [`VerletList::detach`] until the next rebuild, as [`ContactRecord`]s hold them: lower id first, history
//!   oriented from the lower id, sorted. The rebuild maps them to the new slots, dropping pairs with a missing
//!   grain, fixed–fixed pairs and pairs beyond reach + skin. Where slot and id order disagree the history is
//!   converted by the laws' transfer factors ([`HistoryLayout::swap_ends`]: the rolling displacement flips
//!   sign, the tangential spring does not).
//!
//! The per-step path (skin bound, force loop) allocates nothing and hashes nothing. The force loop reads the
//! grains packed one cache line each and per-pair constants computed once per rebuild (`pair.rs`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;

use granpile_hooks::kernel::{KernelVisitor, PairKernel};
use granpile_hooks::{ContactLaws, HistoryLayout, Real};

use super::blocks::{accumulate_blocks, Blocks};
use super::pair::{self, ForceSink, GrainHot, PairConst, PairForce};
use super::vex;
use super::{ContactRecord, ContactStats};
use crate::engine::step::{self, clear_forces, Packed};
use crate::state::Grains;

/// Pairs with their touching flag and history (`stride` values per pair, live only while touching), as
/// parallel arrays. Keyed by slots in the live list, by grain ids while detached.
#[derive(Clone, Debug, Default)]
pub(crate) struct PairList<F> {
    /// Lower member of each pair.
    pub(crate) i: Vec<u32>,
    /// Higher member of each pair.
    pub(crate) j: Vec<u32>,
    /// The pair touched at the last force evaluation (its history is live).
    pub(crate) touching: Vec<bool>,
    /// History, `stride` values per pair.
    pub(crate) history: Vec<F>,
    /// History values per pair.
    pub(crate) stride: usize,
}

/// Sort key of a pair.
#[inline(always)]
fn key(i: u32, j: u32) -> u64 {
    (u64::from(i) << 32) | u64::from(j)
}

impl<F: Real> PairList<F> {
    /// An empty list with `stride` history values per pair.
    fn new(stride: usize) -> Self {
        Self {
            stride,
            ..Default::default()
        }
    }

    /// Number of pairs.
    pub(crate) fn len(&self) -> usize {
        self.i.len()
    }

    /// Drops every pair (capacity is kept).
    fn clear(&mut self) {
        self.i.clear();
        self.j.clear();
        self.touching.clear();
        self.history.clear();
    }

    /// History of pair `k`.
    fn history(&self, k: usize) -> &[F] {
        &self.history[k * self.stride..(k + 1) * self.stride]
    }

    /// Once `i`, `j` hold a freshly built sorted list: takes the touching flag and history of every pair that
    /// also touches in `src` (sorted likewise); all other pairs start fresh (not touching, zero history).
    /// With a `pool`, in chunks of consecutive pairs: each pair's flag and history depend on `src` alone, so
    /// the chunks write the serial values.
    fn adopt(&mut self, src: &PairList<F>, pool: Option<&rayon::ThreadPool>) {
        let (n, s) = (self.len(), self.stride);
        debug_assert_eq!(s, src.stride);
        // Every value is written below; resizing only sizes the buffers.
        self.touching.resize(n, false);
        self.history.resize(n * s, F::zero());
        let (i, j) = (&self.i[..], &self.j[..]);
        let (touching, history) = (&mut self.touching[..], &mut self.history[..]);
        match pool {
            Some(pool) if n > ADOPT_CHUNK => pool.install(|| {
                let one = |(c, (t, h)): (usize, (&mut [bool], &mut [F]))| {
                    let k0 = c * ADOPT_CHUNK;
                    let k1 = k0 + t.len();
                    adopt_range(&i[k0..k1], &j[k0..k1], t, h, src);
                };
                if s == 0 {
                    (touching.par_chunks_mut(ADOPT_CHUNK))
                        .enumerate()
                        .for_each(|(c, t)| one((c, (t, &mut []))));
                } else {
                    (touching.par_chunks_mut(ADOPT_CHUNK))
                        .zip(history.par_chunks_mut(ADOPT_CHUNK * s))
                        .enumerate()
                        .for_each(one);
                }
            }),
            _ => adopt_range(i, j, touching, history, src),
        }
    }

    /// Appends a touching pair with its history (missing values zero, extra ones ignored).
    #[cold]
    fn push_contact(&mut self, i: u32, j: u32, history: &[F]) {
        debug_assert!(i < j);
        self.i.push(i);
        self.j.push(j);
        self.touching.push(true);
        let s = self.stride;
        let at = self.history.len();
        self.history.resize(at + s, F::zero());
        let m = s.min(history.len());
        self.history[at..at + m].copy_from_slice(&history[..m]);
    }

    /// Sorts by `(i, j)`, keeping the first of duplicate pairs and only the pairs `keep` accepts.
    #[cold]
    fn sorted(&self, keep: impl Fn(u32, u32) -> bool) -> Self {
        let mut order: Vec<usize> = (0..self.len())
            .filter(|&k| keep(self.i[k], self.j[k]))
            .collect();
        // Stable, so the first of duplicates stays first.
        order.sort_by_key(|&k| key(self.i[k], self.j[k]));
        order.dedup_by_key(|k| key(self.i[*k], self.j[*k]));
        let mut out = PairList::new(self.stride);
        for &k in &order {
            out.i.push(self.i[k]);
            out.j.push(self.j[k]);
            out.touching.push(self.touching[k]);
            out.history.extend_from_slice(self.history(k));
        }
        out
    }
}

/// Pairs per chunk of the parallel [`PairList::adopt`].
const ADOPT_CHUNK: usize = if cfg!(test) { 16 } else { 8192 };

/// [`PairList::adopt`] for a run of consecutive new pairs `i`, `j` (sorted): writes each one's flag and
/// history (`stride` values each; zero for a pair that did not touch in `src`).
fn adopt_range<F: Real>(
    i: &[u32],
    j: &[u32],
    touching: &mut [bool],
    history: &mut [F],
    src: &PairList<F>,
) {
    let s = src.stride;
    let Some(&i0) = i.first() else {
        return;
    };
    let src_key = |a: usize| key(src.i[a], src.j[a]);
    // `src` is sorted: start at its first pair with the run's first `i`; the walk below passes the few
    // with a lower `j`.
    let mut a = src.i.partition_point(|&x| x < i0);
    for k in 0..i.len() {
        let want = key(i[k], j[k]);
        while a < src.len() && src_key(a) < want {
            a += 1;
        }
        let h = &mut history[k * s..(k + 1) * s];
        // A touching pair missing from the new list has moved beyond its reach + skin in one step: it does not
        // touch now, and its history would be dropped at this evaluation anyway.
        touching[k] = a < src.len() && src_key(a) == want && src.touching[a];
        if touching[k] {
            h.copy_from_slice(src.history(a));
        } else {
            h.fill(F::zero());
        }
    }
}

/// The Verlet list of one engine with its contact history (see the module docs for the invariants).
#[derive(Clone, Debug)]
pub(crate) struct VerletList<F> {
    /// The list of the last rebuild, by slot; empty while detached.
    pairs: PairList<F>,
    /// The previous list, kept for its buffers.
    spare: PairList<F>,
    /// Between a slot change and the next rebuild: the touching contacts by grain id.
    by_id: Option<PairList<F>>,
    layout: HistoryLayout,
    skin: f64,
    /// Free grains' positions at the last rebuild, by slot.
    anchor_x: Vec<f64>,
    anchor_y: Vec<f64>,
    /// Upper bound of the largest displacement since the last exact measure (or rebuild).
    moved: f64,
    /// How far the grains may move before the list can be incomplete (see [`Budgets`]).
    budgets: Budgets,
    /// Lower bound, at the last exact measure, of the room left under every budget and watched pair:
    /// `moved` may grow this far before a grain can be over its budget.
    slack: f64,
    /// Scratch: sort keys of the candidate pairs.
    keys: Vec<u64>,
    /// Scratch: unlisted candidates within the search gap, with their squared centre distance.
    near: Vec<(u64, f64)>,
    rebuilds: u64,
    /// The force loop's thread pool (`None`: serial).
    pool: Option<Arc<rayon::ThreadPool>>,
    /// The grains as the kernel reads them, one cache line per slot, written by the step's first half.
    packed: Packed,
    /// Per-pair constants of `pairs`, in pair order; recomputed by the first force loop after a rebuild.
    consts: Vec<PairConst<F>>,
    /// `consts` belong to an older list.
    consts_stale: bool,
    /// The blocks of the parallel force loop ([`accumulate_blocks`]); refreshed when stale.
    blocks: Blocks,
    /// Whether the force loops fill every statistic or only the deepest contacts
    /// ([`Engine::set_counting`](super::Engine::set_counting)).
    counting: bool,
}

impl<F: Real> VerletList<F> {
    /// An empty list, detached (the first rebuild builds it). A negative or non-finite skin counts as 0
    /// (a rebuild after every displacement).
    pub(crate) fn new(layout: HistoryLayout, skin: f64) -> Self {
        Self {
            pairs: PairList::new(layout.len),
            spare: PairList::new(layout.len),
            by_id: Some(PairList::new(layout.len)),
            layout,
            skin: if skin.is_finite() && skin > 0.0 {
                skin
            } else {
                0.0
            },
            anchor_x: Vec::new(),
            anchor_y: Vec::new(),
            moved: 0.0,
            budgets: Budgets::default(),
            slack: 0.0,
            keys: Vec::new(),
            near: Vec::new(),
            rebuilds: 0,
            packed: Packed::default(),
            pool: None,
            consts: Vec::new(),
            consts_stale: true,
            blocks: Blocks::default(),
            counting: true,
        }
        .with_threads(crate::engine::default_threads())
    }

    /// Uses `n` threads in the force loop (0 or 1: serial). The results do not depend on `n`.
    pub(crate) fn with_threads(mut self, n: usize) -> Self {
        self.set_threads(n);
        self
    }

    /// Uses `n` threads in the force loop (0 or 1: serial). The results do not depend on `n`.
    pub(crate) fn set_threads(&mut self, n: usize) {
        self.pool = (n > 1).then(|| pool(n));
    }

    /// See [`Engine::set_counting`](super::Engine::set_counting); both the serial loop and the block loop
    /// (threads) honour it.
    pub(crate) fn set_counting(&mut self, on: bool) {
        self.counting = on;
    }

    /// The force loop's pool, which the integration stages share (`None`: serial).
    pub(crate) fn pool(&self) -> Option<&rayon::ThreadPool> {
        self.pool.as_deref()
    }

    /// The pool itself, for a stage that runs while the list is borrowed (the native pair search).
    pub(crate) fn shared_pool(&self) -> Option<Arc<rayon::ThreadPool>> {
        self.pool.clone()
    }

    /// What the step's first half writes and runs on: the packed grains and the pool.
    pub(crate) fn integration(&mut self) -> (&mut Packed, Option<&rayon::ThreadPool>) {
        (&mut self.packed, self.pool.as_deref())
    }

    /// Threads of the force loop.
    pub(crate) fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// The skin in use.
    pub(crate) fn skin(&self) -> f64 {
        self.skin
    }

    /// The list of the last rebuild (empty while detached).
    pub(crate) fn pairs(&self) -> &PairList<F> {
        &self.pairs
    }

    /// Free grains' positions at the last rebuild, by slot.
    #[cfg(test)]
    pub(crate) fn anchors(&self) -> (&[f64], &[f64]) {
        (&self.anchor_x, &self.anchor_y)
    }

    /// Rebuilds so far (the engine's detections).
    pub(crate) fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// The displacement budgets of the last rebuild.
    #[cfg(test)]
    pub(crate) fn budgets(&self) -> &Budgets {
        &self.budgets
    }

    /// Whether the contacts are held by id, waiting for a rebuild at the new slots.
    #[cfg(test)]
    pub(crate) fn is_detached(&self) -> bool {
        self.by_id.is_some()
    }

    /// Whether the list must be rebuilt before the next force evaluation, given the largest squared
    /// displacement of this step's drift: detached, or some free grain over its budget, or some watched pair
    /// closer than it may come (see [`Budgets`]).
    #[inline]
    pub(crate) fn needs_rebuild(&mut self, g: &Grains, max_drift2: f64) -> bool {
        if self.by_id.is_some() {
            return true;
        }
        self.moved += max_drift2.sqrt();
        self.moved > self.slack && self.measure(g)
    }

    /// The running bound says a grain may be over its budget: measure exactly. Returns whether some grain is
    /// over its budget or some watched pair has closed its gap; else records the room left as the new slack.
    #[inline(never)]
    fn measure(&mut self, g: &Grains) -> bool {
        let n = g.n_free;
        let (x, y) = (&g.x[..n], &g.y[..n]);
        let (ax, ay) = (&self.anchor_x[..n], &self.anchor_y[..n]);
        let b = &self.budgets.b[..n];
        // The least room of the grains `s0..s0 + b.len()`.
        let least = |s0: usize, b: &[f64]| {
            let r = s0..s0 + b.len();
            vex::run(LeastRoom {
                at: [&x[r.clone()], &y[r.clone()], &ax[r.clone()], &ay[r]],
                b,
            })
        };
        let w = &self.budgets;
        // The least room of the watched pairs `k0..k0 + gap.len()`.
        let least_watched = |k0: usize, gap: &[f64]| {
            let (wi, wj) = (&w.wi[k0..], &w.wj[k0..]);
            let mut room = f64::INFINITY;
            for (k, &gap) in gap.iter().enumerate() {
                let (i, j) = (wi[k] as usize, wj[k] as usize);
                let dx = (x[j] - ax[j]) - (x[i] - ax[i]);
                let dy = (y[j] - ay[j]) - (y[i] - ay[i]);
                // Both grains move: the pair's relative displacement grows by up to twice the running bound.
                room = room.min(0.5 * (gap - (dx * dx + dy * dy).sqrt()));
            }
            room
        };
        // A minimum is the same whatever the order its terms are taken in (`f64::min` drops a NaN either
        // way), so the chunks change no bit.
        let room = match step::usable(self.pool(), n) {
            None => least(0, b).min(least_watched(0, &w.wgap)),
            Some(pool) => pool.install(|| {
                let grains = b
                    .par_chunks(step::CHUNK)
                    .enumerate()
                    .map(|(c, b)| least(c * step::CHUNK, b));
                let pairs = (w.wgap.par_chunks(step::CHUNK).enumerate())
                    .map(|(c, gap)| least_watched(c * step::CHUNK, gap));
                grains.chain(pairs).reduce(|| f64::INFINITY, f64::min)
            }),
        };
        self.moved = 0.0;
        self.slack = room;
        // `f64::min` drops a NaN, so a NaN term could not make the room NaN; none reaches here anyway: a step
        // with a non-finite position skips detection (`step::velocity_verlet`).
        room < 0.0
    }

    /// The gap below which a rebuild must report an unlisted pair to [`Budgets::note`] at the current grains
    /// (at least the skin): candidate sources must cover centre distances up to `r_i + r_j + search`.
    pub(crate) fn search(&self, g: &Grains) -> f64 {
        Budgets::limits(g, self.skin).2.max(self.skin)
    }

    /// Rebuilds the list at the current positions from a source that writes the canonical list itself:
    /// `fill` appends exactly the pairs of the module docs, in ascending `(i, j)`, to the two (empty) vectors,
    /// and reports every other pair with a free member and a gap below [`Self::search`] to
    /// [`Budgets::note`], in any order.
    pub(crate) fn rebuild_sorted(
        &mut self,
        g: &Grains,
        fill: impl FnOnce(&mut Vec<u32>, &mut Vec<u32>, &mut Budgets),
    ) {
        std::mem::swap(&mut self.pairs, &mut self.spare);
        if let Some(by_id) = self.by_id.take() {
            self.spare = self.to_slots(g, &by_id);
        }
        // `adopt` writes every flag and history value, so only the pairs themselves start empty.
        self.pairs.i.clear();
        self.pairs.j.clear();
        self.budgets.reset(g, self.skin);
        fill(&mut self.pairs.i, &mut self.pairs.j, &mut self.budgets);
        self.budgets.finish();
        debug_assert!(
            (1..self.pairs.len()).all(|k| key(self.pairs.i[k - 1], self.pairs.j[k - 1])
                < key(self.pairs.i[k], self.pairs.j[k])),
            "not canonical"
        );
        self.pairs
            .adopt(&self.spare, step::usable(self.pool.as_deref(), g.n_free));
        self.anchor_x.clear();
        self.anchor_x.extend_from_slice(&g.x[..g.n_free]);
        self.anchor_y.clear();
        self.anchor_y.extend_from_slice(&g.y[..g.n_free]);
        self.moved = 0.0;
        self.slack = self.budgets.least;
        self.rebuilds += 1;
        self.consts_stale = true;
    }

    /// Rebuilds the list from candidate slot pairs (any order, either orientation, duplicates and pairs beyond
    /// reach allowed): they are filtered in f64 and sorted here.
    pub(crate) fn rebuild_from_candidates(
        &mut self,
        g: &Grains,
        candidates: impl IntoIterator<Item = (usize, usize)>,
    ) {
        let skin = self.skin;
        let search = self.search(g);
        let mut keys = std::mem::take(&mut self.keys);
        let mut near = std::mem::take(&mut self.near);
        keys.clear();
        near.clear();
        for (a, b) in candidates {
            let (i, j) = if a < b { (a, b) } else { (b, a) };
            // Fixed slots follow the free ones: a fixed `i` is a fixed–fixed pair.
            if i == j || !g.is_free(i) {
                continue;
            }
            let (dx, dy) = (g.x[j] - g.x[i], g.y[j] - g.y[i]);
            let d2 = dx * dx + dy * dy;
            let rr = g.radius[i] + g.radius[j];
            if d2 < (rr + skin) * (rr + skin) {
                keys.push(key(i as u32, j as u32));
            } else if d2 < (rr + search) * (rr + search) {
                near.push((key(i as u32, j as u32), d2));
            }
        }
        keys.sort_unstable();
        keys.dedup();
        // Sorted, so that duplicates collapse and watched pairs come in one order whatever Rapier's.
        near.sort_unstable_by_key(|p| p.0);
        near.dedup_by_key(|p| p.0);
        self.rebuild_sorted(g, |i, j, budgets| {
            i.extend(keys.iter().map(|&k| (k >> 32) as u32));
            j.extend(keys.iter().map(|&k| k as u32));
            for &(k, d2) in &near {
                budgets.note(g, (k >> 32) as usize, k as u32 as usize, d2.sqrt());
            }
        });
        self.keys = keys;
        self.near = near;
    }

    /// Contact forces at the current positions, read from the packed grains ([`Packed`], written by the step's
    /// first half): clears the forces, refreshes the pair constants after a rebuild ([`PairConst`]), then
    /// [`pair::walk`] and [`ForceSink::apply`] over every listed pair in order, advancing histories over
    /// `dt` (0: initial forces, no advance), counting into `stats` (reset first). The list must not be
    /// detached. Inlined into each engine's force stage, where grains, laws, list and statistics are fields of
    /// one struct: as a call of its own the loop measured 2–3% slower.
    #[inline(always)]
    pub(crate) fn forces(
        &mut self,
        g: &mut Grains,
        laws: &ContactLaws<F>,
        dt: F,
        stats: &mut ContactStats,
    ) {
        debug_assert!(self.by_id.is_none(), "forces on a detached list");
        *stats = ContactStats::default();
        // In parallel only from outside any rayon pool (a sweep's tasks already fill the machine) and when
        // there is enough work to split.
        let parallel = self.pool.clone().filter(|_| {
            self.pairs.len() >= PAR_MIN_PAIRS && rayon::current_thread_index().is_none()
        });
        if self.consts_stale {
            refresh_consts(g, laws, &self.pairs, &mut self.consts, parallel.as_deref());
            self.blocks.stale = true;
            self.consts_stale = false;
        }
        // The block loop writes every slot's sums, so it needs no clearing.
        if let Some(pool) = parallel {
            return self.forces_in_parallel(&pool, g, laws, dt, stats);
        }
        clear_forces(g);
        let (list, hot, consts) = (&mut self.pairs, self.packed.slots(), &self.consts[..]);
        let counting = self.counting;
        laws.with_kernel(SerialLoop {
            g,
            hot,
            consts,
            list,
            dt,
            stats,
            counting,
        });
    }

    /// The parallel branch of [`Self::forces`]: the block loop ([`accumulate_blocks`]) in the pool. Not
    /// inlined: the serial loop is inlined into each engine's force stage, and this branch need not be there
    /// with it.
    #[inline(never)]
    fn forces_in_parallel(
        &mut self,
        pool: &rayon::ThreadPool,
        g: &mut Grains,
        laws: &ContactLaws<F>,
        dt: F,
        stats: &mut ContactStats,
    ) {
        let (list, hot, consts) = (&mut self.pairs, self.packed.slots(), &self.consts[..]);
        let threads = pool.current_num_threads();
        let blocks = &mut self.blocks;
        let blocks = BlockLoop {
            g,
            hot,
            consts,
            list,
            dt,
            stats,
            blocks,
            threads,
            counting: self.counting,
        };
        pool.install(|| laws.with_kernel(blocks));
    }

    /// The touching contacts by grain id, sorted by `(i, j)`.
    pub(crate) fn contacts(&self, g: &Grains) -> Vec<ContactRecord> {
        let record = |i, j, h: &[F]| ContactRecord {
            i,
            j,
            history: h.iter().map(|v| Real::to_f64(*v)).collect(),
        };
        match &self.by_id {
            Some(c) => (0..c.len())
                .filter(|&k| pairable(g, c.i[k], c.j[k]))
                .map(|k| record(c.i[k], c.j[k], c.history(k)))
                .collect(),
            None => {
                let c = self.to_ids(g);
                (0..c.len())
                    .map(|k| record(c.i[k], c.j[k], c.history(k)))
                    .collect()
            }
        }
    }

    /// Holds the contacts by grain id until the next rebuild: call before the slots change (grains added,
    /// removed or replaced). Contacts of grains that are gone are dropped.
    #[cold]
    pub(crate) fn detach(&mut self, g: &Grains) {
        self.packed.slots_changed();
        let by_id = match &self.by_id {
            Some(c) => c.sorted(|a, b| pairable(g, a, b)),
            None => self.to_ids(g),
        };
        self.by_id = Some(by_id);
        self.pairs.clear();
    }

    /// Replaces every contact by `records` (detached until the next rebuild). A record with `i > j` is read as
    /// oriented from `i` to `j`; records naming a dead grain, a grain twice or two fixed grains are dropped, and
    /// of duplicates the first counts. History values beyond the layout are ignored, missing ones are zero.
    #[cold]
    pub(crate) fn restore(&mut self, g: &Grains, records: &[ContactRecord]) {
        let mut src = PairList::new(self.layout.len);
        let mut h = vec![F::zero(); self.layout.len];
        for r in records {
            h.fill(F::zero());
            for (v, &x) in h.iter_mut().zip(&r.history) {
                *v = F::of(x);
            }
            match r.i.cmp(&r.j) {
                std::cmp::Ordering::Less => src.push_contact(r.i, r.j, &h),
                std::cmp::Ordering::Greater => {
                    self.layout.swap_ends(&mut h);
                    src.push_contact(r.j, r.i, &h);
                }
                std::cmp::Ordering::Equal => {}
            }
        }
        self.by_id = Some(src.sorted(|a, b| pairable(g, a, b)));
        self.pairs.clear();
    }

    /// The touching pairs of the live list by grain id, sorted.
    #[cold]
    fn to_ids(&self, g: &Grains) -> PairList<F> {
        self.reorient(&self.pairs, |s| Some(g.id[s as usize]))
    }

    /// Contacts by id (as held while detached) at the current slots, sorted.
    #[cold]
    fn to_slots(&self, g: &Grains, by_id: &PairList<F>) -> PairList<F> {
        let c = self.reorient(by_id, |id| g.slot(id).map(|s| s as u32));
        c.sorted(|i, j| g.is_free(i as usize) || g.is_free(j as usize))
    }

    /// The touching pairs of `src` with both members mapped by `to` (pairs with an unmapped member dropped),
    /// lower first, history oriented accordingly, sorted.
    fn reorient(&self, src: &PairList<F>, to: impl Fn(u32) -> Option<u32>) -> PairList<F> {
        let mut out = PairList::new(src.stride);
        let mut h = vec![F::zero(); src.stride];
        for k in 0..src.len() {
            let (Some(a), Some(b)) = (to(src.i[k]), to(src.j[k])) else {
                continue;
            };
            if !src.touching[k] || a == b {
                continue;
            }
            h.copy_from_slice(src.history(k));
            if a < b {
                out.push_contact(a, b, &h);
            } else {
                self.layout.swap_ends(&mut h);
                out.push_contact(b, a, &h);
            }
        }
        out.sorted(|_, _| true)
    }
}

/// Largest displacement budget `B`, in largest free diameters (and never less than `skin / 2`). The pair search
/// must then cover gaps up to `2 B` instead of the skin, so its cells widen from `d + skin` to `d + 2 B`;
/// callgrind of the first 38 600 steps of the L = 50 `fixed` deposition (the rain): uniform `skin / 2` 3120
/// rebuilds, 6.42e9 instructions; `B` = 0.25 d 1370 rebuilds, 5.86e9; `B` = 0.5 d 1059 rebuilds, 6.19e9
/// (the search costs more than the rebuilds it saves).
pub(crate) const BUDGET_DIAMETERS: f64 = 0.25;

/// Split of a pair's gap between its grains: in proportion to their speeds at the rebuild plus this fraction
/// of the faster speed each.
const SHARE_FLOOR: f64 = 0.1;

/// Safety margin of every budget and watched gap, relative to the largest reach `r_i + r_j` (no skin): covers
/// the rounding of the gaps formed at a rebuild and of the kernel's own overlap test (`F` = f32 included).
const BUDGET_MARGIN: f64 = 1e-5;

/// What one unlisted pair near reach does to the budgets ([`Budgets::judge`], [`Budgets::apply`]), with the
/// gap left `allowed` = gap − ε.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Note {
    /// `j` is fixed: `b_i ≤ allowed`.
    Fixed { i: u32, allowed: f64 },
    /// Both free and moving alike: the pair is watched.
    Watch { i: u32, j: u32, allowed: f64 },
    /// Both free, not moving alike: `i` and `j` may move at most `b_i` and `b_j`, their shares of `allowed`.
    Share { i: u32, j: u32, b_i: f64, b_j: f64 },
}

/// Per-grain displacement budgets, and watched pairs, set at a rebuild: the list stays complete (every
/// touching pair listed) as long as every free grain is within its budget `b_i` of its anchor and every
/// watched pair's relative displacement is below its gap.
///
/// For every unlisted pair `(i, j)` (gap `≥ skin` at the rebuild) with a gap below `search = 2 B + ε`:
/// - `j` fixed: `b_i ≤ gap − ε` (fixed grains never move);
/// - both free and moving alike (`|u_i − u_j| ≤ max(|u_i|, |u_j|) / 2` at the rebuild, e.g. a rain row
///   falling in lock step, where budgets would be half the gaps between neighbours in the row): the pair is
///   *watched*, `|Δ_i − Δ_j| < gap − ε`;
/// - else `b_i ≤ w_i (gap − ε)`, `b_j ≤ (1 − w_i)(gap − ε)`, the share `w_i` growing with the grain's speed
///   at the rebuild ([`SHARE_FLOOR`]): a grain falling onto a resting one may close most of the gap.
///
/// Every budget is at most `B`, so a pair beyond the search gap (`≥ 2 B + ε`) cannot close it unseen either.
/// In all cases the distance of an unlisted pair drops by less than `gap − ε`: it cannot touch. `ε`
/// ([`BUDGET_MARGIN`]) covers the rounding of gaps and of the kernel's overlap test. With skin 0 the
/// budgets are 0 (a rebuild after every displacement, as documented for the skin).
///
/// The budgets only decide *when* to rebuild: the list built is always the canonical one of the module docs
/// (all pairs with gap `< skin`, ascending), touching pairs are always in it, and non-touching pairs add
/// nothing, so forces and trajectories do not depend on them, bit for bit. What limits the gain is that a
/// pair must be listed before it touches: in the rain, with contacts forming every few steps, some rebuild
/// has to fall in the few steps during which each new pair's gap is below the skin.
#[derive(Clone, Debug, Default)]
pub(crate) struct Budgets {
    /// Budget of each free slot.
    b: Vec<f64>,
    /// Watched pairs: lower slot, higher slot, and how far their relative displacement may grow.
    wi: Vec<u32>,
    wj: Vec<u32>,
    wgap: Vec<f64>,
    /// Largest budget `B`.
    b_max: f64,
    /// Safety margin `ε`.
    eps: f64,
    /// The least budget (or half watched gap), after [`Self::finish`].
    least: f64,
}

impl Budgets {
    /// `(B, ε, search)` for the grains and skin.
    fn limits(g: &Grains, skin: f64) -> (f64, f64, f64) {
        if skin <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let r_free = g.radius[..g.n_free].iter().copied().fold(0.0, f64::max);
        let r_all = g.radius.iter().copied().fold(r_free, f64::max);
        let b_max = (0.5 * skin).max(BUDGET_DIAMETERS * 2.0 * r_free);
        let eps = BUDGET_MARGIN * (r_free + r_all);
        (b_max, eps, 2.0 * b_max + eps)
    }

    /// Every free grain at budget `B`, no watched pair.
    fn reset(&mut self, g: &Grains, skin: f64) {
        let (b_max, eps, _) = Self::limits(g, skin);
        self.b_max = b_max;
        self.eps = eps;
        self.b.clear();
        self.b.resize(g.n_free, b_max);
        self.wi.clear();
        self.wj.clear();
        self.wgap.clear();
    }

    /// An unlisted pair of slots `i < j`, `i` free, with centre distance `dist` and a gap below the search
    /// gap ([`VerletList::search`]): lowers the budgets or watches the pair (see the type docs).
    #[inline]
    pub(crate) fn note(&mut self, g: &Grains, i: usize, j: usize, dist: f64) {
        let n = self.judge(g, i, j, dist);
        self.apply(n);
    }

    /// What [`Self::note`] does for the pair, decided from the grains alone (so that a parallel pair search
    /// decides its pairs where it finds them, and [`Self::apply`] follows in the serial order).
    #[inline]
    pub(crate) fn judge(&self, g: &Grains, i: usize, j: usize, dist: f64) -> Note {
        let allowed = dist - g.radius[i] - g.radius[j] - self.eps;
        let (slot_i, slot_j) = (i as u32, j as u32);
        if !g.is_free(j) {
            return Note::Fixed { i: slot_i, allowed };
        }
        let (ui, uj) = ([g.vx[i], g.vy[i]], [g.vx[j], g.vy[j]]);
        let (dx, dy) = (uj[0] - ui[0], uj[1] - ui[1]);
        // Plain square roots, not `hypot` (2 % of a rebuild-heavy run at 10⁵ grains, docs/SPEED.md): the speeds
        // only choose between the two rules and weigh the shares, and both rules are safe for any speeds (a
        // watched pair is measured directly; the shares lie in [0, 1] and sum to one), so their rounding
        // moves no pair into or out of reach.
        let speed = |u: [f64; 2]| (u[0] * u[0] + u[1] * u[1]).sqrt();
        let (si, sj) = (speed(ui), speed(uj));
        let fast = si.max(sj);
        if 2.0 * speed([dx, dy]) <= fast && fast > 0.0 {
            return Note::Watch {
                i: slot_i,
                j: slot_j,
                allowed,
            };
        }
        // The faster grain gets the larger share (a resting grain hardly uses its own); the shares sum to 1.
        let floor = SHARE_FLOOR * fast;
        let wi = if fast > 0.0 {
            (si + floor) / (si + sj + 2.0 * floor)
        } else {
            0.5
        };
        Note::Share {
            i: slot_i,
            j: slot_j,
            b_i: wi * allowed,
            b_j: (1.0 - wi) * allowed,
        }
    }

    /// Applies a decision of [`Self::judge`]: the budgets take the smaller value, a watched pair is appended.
    #[inline]
    pub(crate) fn apply(&mut self, n: Note) {
        match n {
            Note::Fixed { i, allowed } => self.b[i as usize] = self.b[i as usize].min(allowed),
            Note::Watch { i, j, allowed } => {
                self.wi.push(i);
                self.wj.push(j);
                self.wgap.push(allowed);
            }
            Note::Share { i, j, b_i, b_j } => {
                self.b[i as usize] = self.b[i as usize].min(b_i);
                self.b[j as usize] = self.b[j as usize].min(b_j);
            }
        }
    }

    /// Records the least budget or half watched gap.
    fn finish(&mut self) {
        let b = self.b.iter().copied().fold(f64::INFINITY, f64::min);
        let w = self.wgap.iter().copied().fold(f64::INFINITY, f64::min);
        self.least = b.min(0.5 * w);
    }

    /// Budget of each free slot.
    #[cfg(test)]
    pub(crate) fn per_grain(&self) -> &[f64] {
        &self.b
    }

    /// Watched pairs.
    #[cfg(test)]
    pub(crate) fn watched(&self) -> Vec<(u32, u32)> {
        self.wi
            .iter()
            .copied()
            .zip(self.wj.iter().copied())
            .collect()
    }
}

/// Whether grains `a` and `b` (ids) are both alive and not both fixed.
fn pairable(g: &Grains, a: u32, b: u32) -> bool {
    match (g.slot(a), g.slot(b)) {
        (Some(s), Some(t)) => s != t && (g.is_free(s) || g.is_free(t)),
        _ => false,
    }
}

/// The constants of every pair of `list`, in pair order (on `pool` when the force loop runs there).
#[cold]
fn refresh_consts<F: Real>(
    g: &Grains,
    laws: &ContactLaws<F>,
    list: &PairList<F>,
    out: &mut Vec<PairConst<F>>,
    pool: Option<&rayon::ThreadPool>,
) {
    let one = |(&i, &j): (&u32, &u32)| PairConst::new(g, laws, i as usize, j as usize);
    // Each pair's constants are its own: computed in chunks on the pool, they are the same values in the
    // same order.
    match pool {
        None => {
            out.clear();
            out.extend(list.i.iter().zip(&list.j).map(one));
        }
        Some(pool) => pool.install(|| {
            list.i
                .par_iter()
                .zip(&list.j[..])
                .map(one)
                .collect_into_vec(out)
        }),
    }
}

/// The least room `b − |x − anchor|` of a range of grains (`at`: its `[x, y, anchor_x, anchor_y]`, `b`: its
/// budgets), for [`VerletList::measure`]: [`ROOM_LANES`] running minima side by side, which the compiler
/// evaluates several grains per instruction (a square root each), combined at the end. A minimum is the same
/// whatever the order of its terms (`f64::min` drops a NaN either way), so the lanes change no bit.
struct LeastRoom<'a> {
    at: [&'a [f64]; 4],
    b: &'a [f64],
}

/// Running minima of [`LeastRoom`]. Bench heap warm-up, callgrind: `measure` 89.4e6 → 61.5e6 instructions over
/// its 782 calls, the rest being the watched pairs (a gather by slot, left as it was; docs/SPEED.md,
/// "Session 11").
const ROOM_LANES: usize = 8;

impl vex::Body for LeastRoom<'_> {
    type Out = f64;

    #[inline(always)]
    fn run(self) -> f64 {
        let [x, y, ax, ay] = self.at;
        // The room of one grain: its budget less its displacement since the rebuild.
        let room = |x: f64, y: f64, ax: f64, ay: f64, b: f64| {
            let (dx, dy) = (x - ax, y - ay);
            b - (dx * dx + dy * dy).sqrt()
        };
        let n = self.b.len();
        let whole = n - n % ROOM_LANES;
        let mut lanes = [f64::INFINITY; ROOM_LANES];
        for s in (0..whole).step_by(ROOM_LANES) {
            let (x, y) = (&x[s..s + ROOM_LANES], &y[s..s + ROOM_LANES]);
            let (ax, ay) = (&ax[s..s + ROOM_LANES], &ay[s..s + ROOM_LANES]);
            let b = &self.b[s..s + ROOM_LANES];
            for k in 0..ROOM_LANES {
                lanes[k] = lanes[k].min(room(x[k], y[k], ax[k], ay[k], b[k]));
            }
        }
        let rest = (whole..n).fold(f64::INFINITY, |r, s| {
            r.min(room(x[s], y[s], ax[s], ay[s], self.b[s]))
        });
        lanes.iter().fold(rest, |r, &l| r.min(l))
    }
}

/// The serial force loop ([`accumulate`]) as a [`KernelVisitor`]: compiled once per kernel shape, so that a
/// scene's loop carries no branch on which laws it uses ([`ContactLaws::with_kernel`]).
struct SerialLoop<'a, F> {
    g: &'a mut Grains,
    hot: &'a [GrainHot],
    consts: &'a [PairConst<F>],
    list: &'a mut PairList<F>,
    dt: F,
    stats: &'a mut ContactStats,
    /// Every statistic, or only the deepest contacts.
    counting: bool,
}

impl<F: Real> KernelVisitor<F> for SerialLoop<'_, F> {
    type Output = ();

    fn visit<K: PairKernel<F>>(self, laws: &K) {
        vex::run(SerialRun { lp: self, laws })
    }
}

/// The serial loop with its kernel, as [`vex::run`] compiles it.
struct SerialRun<'a, 'k, F, K> {
    lp: SerialLoop<'a, F>,
    laws: &'k K,
}

impl<F: Real, K: PairKernel<F>> vex::Body for SerialRun<'_, '_, F, K> {
    type Out = ();

    #[inline(always)]
    fn run(self) {
        self.lp.counted(self.laws)
    }
}

impl<F: Real> SerialLoop<'_, F> {
    /// [`Self::run`] with or without the counts.
    #[inline(always)]
    fn counted<K: PairKernel<F>>(self, laws: &K) {
        if self.counting {
            self.run::<K, true>(laws)
        } else {
            self.run::<K, false>(laws)
        }
    }

    /// [`accumulate`] with the kernel `K`, counting every statistic if `COUNT`.
    #[inline(always)]
    fn run<K: PairKernel<F>, const COUNT: bool>(self, laws: &K) {
        let Self {
            g,
            hot,
            consts,
            list,
            dt,
            stats,
            ..
        } = self;
        // Constant strides let the compiler drop the slice arithmetic of the common layouts (a shaped
        // kernel fixes its own, so only that arm is compiled for it).
        match K::STRIDE.unwrap_or(list.stride) {
            0 => accumulate::<F, K, COUNT>(g, hot, consts, laws, list, dt, stats, 0),
            1 => accumulate::<F, K, COUNT>(g, hot, consts, laws, list, dt, stats, 1),
            2 => accumulate::<F, K, COUNT>(g, hot, consts, laws, list, dt, stats, 2),
            s => accumulate::<F, K, COUNT>(g, hot, consts, laws, list, dt, stats, s),
        }
    }
}

/// The parallel block loop ([`accumulate_blocks`]) as a [`KernelVisitor`], as [`SerialLoop`].
struct BlockLoop<'a, F> {
    g: &'a mut Grains,
    hot: &'a [GrainHot],
    consts: &'a [PairConst<F>],
    list: &'a mut PairList<F>,
    dt: F,
    stats: &'a mut ContactStats,
    blocks: &'a mut Blocks,
    threads: usize,
    counting: bool,
}

impl<F: Real> KernelVisitor<F> for BlockLoop<'_, F> {
    type Output = ();

    fn visit<K: PairKernel<F>>(self, laws: &K) {
        let Self {
            g,
            hot,
            consts,
            list,
            dt,
            stats,
            blocks,
            threads,
            counting,
        } = self;
        accumulate_blocks(
            g, hot, consts, laws, list, dt, stats, blocks, threads, counting,
        )
    }
}

/// The force loop: every listed pair in list order ([`pair::walk`]), each touching one's results added to
/// both grains and counted ([`ForceSink::apply`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate<F: Real, K: PairKernel<F>, const COUNT: bool>(
    g: &mut Grains,
    hot: &[GrainHot],
    consts: &[PairConst<F>],
    laws: &K,
    list: &mut PairList<F>,
    dt: F,
    stats: &mut ContactStats,
    stride: usize,
) {
    let PairList {
        i,
        j,
        touching,
        history,
        ..
    } = list;
    let ahead = j.get(pair::PREFETCH_AHEAD..).unwrap_or_default();
    let pairs = pair::Stretch {
        i,
        j,
        consts,
        touching,
        history,
        n_free: g.n_free,
    };
    let sums = Sums::<COUNT> {
        sink: ForceSink::new(g),
        stats,
    };
    pair::walk(pairs, ahead, hot, laws, dt, stride, sums);
}

/// The serial loop's sums: the grains' forces and the statistics ([`ForceSink::apply`]).
struct Sums<'a, 'b, const COUNT: bool> {
    sink: ForceSink<'a>,
    stats: &'b mut ContactStats,
}

impl<F: Real, const COUNT: bool> pair::Touched<F> for Sums<'_, '_, COUNT> {
    #[inline(always)]
    fn add(&mut self, i: usize, j: usize, p: &PairForce, c: &PairConst<F>) {
        self.sink.apply::<COUNT>(i, j, p, c.r_min(), self.stats);
    }
}

/// Fewer pairs than this are evaluated serially even with a pool (the split costs more than it saves).
/// `bench --grains … --threads 1,2` (docs/SPEED.md, "Session 13"; paired rounds, two threads over one):
/// 0.76–0.89 at 10³ free grains, 0.72–0.90 at 3 × 10³, 0.98 at 6 × 10³, 0.89–1.13 at 10⁴, 1.26 at
/// 1.5 × 10⁴, 1.51 at 2 × 10⁴, 1.43 at 3 × 10⁴ and 1.56 at 10⁵, with the threshold at 2048 pairs.
const PAR_MIN_PAIRS: usize = if cfg!(test) { 16 } else { 32_768 };

/// The shared pool of `n` threads (one per count, built on first use).
fn pool(n: usize) -> Arc<rayon::ThreadPool> {
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    pools
        .entry(n)
        .or_insert_with(|| {
            Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .thread_name(|k| format!("granpile-forces-{k}"))
                    .build()
                    .expect("a thread pool for the force loop"),
            )
        })
        .clone()
}

#[cfg(test)]
mod parallel_tests {
    use crate::app::bench::bench_scenario;
    use crate::engine::{build, EngineKind, Precision};

    /// The force loops' VEX copies and their SSE copies give the same pile, bit for bit, on both engines,
    /// serial and by blocks (the machine must have AVX, or there would be only one copy to run).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_vex_and_sse_loops_give_the_same_pile() {
        assert!(
            std::is_x86_feature_detected!("avx"),
            "no AVX: the VEX copy of the serial loop cannot run here"
        );
        let s = bench_scenario(120).unwrap();
        for (kind, threads) in [
            (EngineKind::Native, 1),
            (EngineKind::Rapier, 1),
            (EngineKind::Native, 2),
        ] {
            let run = |sse: bool| {
                crate::engine::vex::SSE_ONLY.store(sse, std::sync::atomic::Ordering::Relaxed);
                let mut e = build(kind, Precision::F64, s.prepare().unwrap().setup);
                e.set_threads(threads);
                e.run(1500);
                crate::engine::vex::SSE_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
                (e.grains().state_hash(), e.stats().clone())
            };
            let (vex, sse) = (run(false), run(true));
            assert!(
                vex.1.contacts > 50,
                "{kind}: a pile, not a lattice in flight"
            );
            assert_eq!(vex, sse, "{kind}, {threads} threads");
        }
    }

    /// 1, 2 and 3 force-loop threads give the same state, bit for bit, on both engines, and rebuild the list
    /// at the same steps (the budget check, `VerletList::measure`, runs in chunks with a pool).
    #[test]
    fn thread_count_does_not_change_the_pile() {
        let s = bench_scenario(120).unwrap();
        for (kind, precision) in [
            (EngineKind::Native, Precision::F64),
            (EngineKind::Rapier, Precision::F64),
        ] {
            let hashes: Vec<(u64, usize, u64)> = [1, 2, 3]
                .into_iter()
                .map(|threads| {
                    let mut e = build(kind, precision, s.prepare().unwrap().setup);
                    e.set_threads(threads);
                    assert_eq!(e.threads(), threads);
                    e.run(1500);
                    (e.grains().state_hash(), e.stats().contacts, e.detections())
                })
                .collect();
            assert!(
                hashes[0].1 > 50,
                "{kind} {precision:?}: a pile, not a lattice in flight"
            );
            assert!(
                hashes.iter().all(|h| *h == hashes[0]),
                "{kind} {precision:?}: {hashes:?}"
            );
        }
    }

    /// The statistics too (the force on fixed grains to the bit, the deepest contacts, the counts) are those
    /// of the serial loop, at every step, for thread counts up to more blocks than the pile has distinct lower
    /// slots to cut at (empty blocks).
    #[test]
    fn thread_count_does_not_change_the_statistics() {
        let s = bench_scenario(120).unwrap();
        let mut engines: Vec<_> = [1, 2, 3, 7, 64]
            .into_iter()
            .map(|threads| {
                let mut e = build(
                    EngineKind::Native,
                    Precision::F64,
                    s.prepare().unwrap().setup,
                );
                e.set_threads(threads);
                e
            })
            .collect();
        let mut touching = 0;
        for step in 0..1500 {
            for e in &mut engines {
                e.run(1);
            }
            let serial = engines[0].stats().clone();
            touching = touching.max(serial.contacts);
            for e in &engines[1..] {
                let st = e.stats();
                assert_eq!(st, &serial, "step {step}, {} threads", e.threads());
                assert_eq!(
                    st.force_on_fixed.map(f64::to_bits),
                    serial.force_on_fixed.map(f64::to_bits)
                );
                assert_eq!(
                    st.deepest_free.fraction.to_bits(),
                    serial.deepest_free.fraction.to_bits()
                );
            }
        }
        assert!(
            touching > 50,
            "a pile, not a lattice in flight: {touching} contacts"
        );
    }
}

#[cfg(test)]
mod adopt_tests {
    use std::collections::HashMap;

    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{key, pool, PairList};

    /// A sorted list of random distinct pairs `i < j < 60`, each touching with probability 1/2, with random
    /// histories of `stride` values.
    fn random_list(rng: &mut ChaCha8Rng, stride: usize) -> PairList<f64> {
        let mut keys: Vec<(u32, u32)> = (0..400)
            .map(|_| {
                let i = rng.random_range(0..59u32);
                (i, rng.random_range(i + 1..60))
            })
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let mut list = PairList::new(stride);
        for (i, j) in keys {
            list.i.push(i);
            list.j.push(j);
            list.touching.push(rng.random_range(0..2) == 1);
            list.history
                .extend((0..stride).map(|_| rng.random_range(-1.0..1.0)));
        }
        list
    }

    /// Adopting in parallel chunks gives what a lookup by key gives: each new pair that touched in the old
    /// list keeps its flag and history, bit for bit, every other one starts fresh; with stale values in the
    /// buffers, which every value overwrites.
    #[test]
    fn adopt_in_chunks_is_the_lookup_by_key() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for stride in [0, 1, 2, 3] {
            let old = random_list(&mut rng, stride);
            let new = random_list(&mut rng, stride);
            let by_key: HashMap<u64, usize> = (0..old.len())
                .map(|a| (key(old.i[a], old.j[a]), a))
                .collect();
            for threads in [None, Some(2), Some(3)] {
                let mut list = random_list(&mut rng, stride);
                (list.i, list.j) = (new.i.clone(), new.j.clone());
                let p = threads.map(pool);
                list.adopt(&old, p.as_deref());
                assert_eq!(list.touching.len(), new.len());
                assert_eq!(list.history.len(), new.len() * stride);
                let mut kept = 0;
                for k in 0..new.len() {
                    let was = by_key
                        .get(&key(new.i[k], new.j[k]))
                        .filter(|&&a| old.touching[a]);
                    assert_eq!(list.touching[k], was.is_some(), "{threads:?} {stride} {k}");
                    let want = was.map_or(vec![0.0; stride], |&a| old.history(a).to_vec());
                    assert_eq!(list.history(k), &want[..], "{threads:?} {stride} {k}");
                    kept += usize::from(was.is_some());
                }
                assert!(kept > 10 && kept < new.len(), "{kept} of {}", new.len());
            }
        }
    }
}

#[cfg(test)]
mod room_tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{vex, LeastRoom, ROOM_LANES};

    /// The lanes of [`LeastRoom`] give the minimum of the plain loop, bit for bit, for every length around
    /// whole groups (the last grains taken one by one), with a NaN among the terms (dropped either way) and
    /// with the least room in a lane or among the last grains.
    #[test]
    fn the_least_room_is_the_plain_minimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [
            0,
            1,
            ROOM_LANES - 1,
            ROOM_LANES,
            3 * ROOM_LANES + 5,
            40 * ROOM_LANES,
        ] {
            for (nan, last_least) in [(None, false), (Some(n / 2), false), (None, true)] {
                let mut col = |scale: f64| -> Vec<f64> {
                    (0..n)
                        .map(|_| scale * rng.random_range(-1.0..1.0))
                        .collect()
                };
                let (x, y, ax, ay) = (col(1.0), col(1.0), col(1.0), col(1.0));
                let mut b: Vec<f64> = col(2.0).iter().map(|v| v.abs()).collect();
                if let Some(k) = nan.filter(|_| n > 1) {
                    b[k] = f64::NAN;
                }
                if last_least && n > 0 {
                    b[n - 1] = -10.0;
                }
                let plain = (0..n).fold(f64::INFINITY, |r, s| {
                    let (dx, dy) = (x[s] - ax[s], y[s] - ay[s]);
                    r.min(b[s] - (dx * dx + dy * dy).sqrt())
                });
                let lanes = vex::run(LeastRoom {
                    at: [&x, &y, &ax, &ay],
                    b: &b,
                });
                assert_eq!(
                    lanes.to_bits(),
                    plain.to_bits(),
                    "n = {n}, NaN at {nan:?}, {last_least}"
                );
                assert!(n == 0 || plain.is_finite());
            }
        }
    }
}
