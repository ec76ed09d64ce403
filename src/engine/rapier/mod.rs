//! The Rapier engine: rapier2d finds the pairs and holds the grains as bodies and colliders; granpile does the
//! physics.
//!
//! ## Division of labour
//! - Rapier (module `world`): free grains are dynamic bodies with a ball collider, fixed grains parentless ball
//!   colliders (so fixed–fixed pairs never occur). Rapier's solver never acts (`solver_groups` none) and Rapier
//!   never integrates: bodies are only teleported to granpile's f64 positions when detection runs.
//! - granpile: the f64 [`Grains`] state is integrated with the stages of [`crate::engine::step`]; contact geometry
//!   and forces come from [`pair::interact`] at the current f64 positions every step (never from Rapier's f32
//!   manifolds, never one step stale).
//!
//! ## Verlet skin
//! Detection runs with `prediction = skin` (plus a few f32 ulps of the scene's extent, so that f32 rounding
//! cannot hide a pair), only when some free grain has moved more than `skin / 2` since the last detection, or
//! after grains were added, removed or restored. Rapier's candidates are filtered in f64 to the pairs closer
//! than `R_i + R_j + skin` and sorted ascending by `(slot_i, slot_j)`, `slot_i < slot_j`: the canonical order
//! shared with the native engine, so that both add the same forces in the same order (SPEC §4). The list is
//! therefore a pure function of the f64 positions at detection: which Rapier variant ran, and Rapier's f32
//! arithmetic, cannot change a result.
//!
//! ## Contact history
//! Keyed by `(lower id, higher id)` in a map, oriented from the lower to the higher id (the rolling
//! displacement δ_r = Σ(ω_i − ω_j) dt changes sign with the pair's orientation; ξ does not), created at first
//! overlap, dropped when the pair separates, purged with removed grains. With [`HistoryMode::Inline`] (the
//! default) the history is cached in the pair list, oriented by slot: a detection carries it over by merging
//! the old and new sorted lists (the slots did not change), and it is written back to the map before every
//! addition, removal and restore (the slots change) and read from it at the next detection.
//! [`HistoryMode::Map`] looks the map up for every pair every step. Both give bit-identical trajectories.
//!
//! ## Measured (`heap_benchmark` test: 2000 grains in a 50 × 40 lattice, spacing 1.2, falling on 641 fixed
//! d = 0.1 disks, 4000 steps of dt = 1.04e-3, skin 0.1, 168 detections; shared 2-core machine, ±20%)
//! | detection / history | µs per detection (Rapier part) | µs per step: forces | whole step |
//! |---|---|---|---|
//! | direct broad phase / inline (default) | 670–830 (570–640) | 20 | 70 µs, 2.8e7 particle-steps/s |
//! | `CollisionPipeline` + skip-manifold hook / inline | 1100 (1020) | 15 | 76–82 µs |
//! | `CollisionPipeline` / inline | 1390–1600 (1300–1500) | 19 | 95–103 µs |
//! | direct broad phase / map | 690–960 | 49 | 91–108 µs |
//!
//! Integration is ~17 µs per step. The inline history beats a map look-up per contact per step by ~30 µs per
//! step (2.5× on the force stage); the direct broad phase is about twice as cheap as the pipeline.

mod world;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use granpile_hooks::ContactLaws;
use serde::{Deserialize, Serialize};

use super::{pair, ContactRecord, ContactStats, Engine, EngineKind, Setup};
use crate::engine::step::{self, Clock, Predicted, Stages};
use crate::state::{GrainId, GrainSpec, Grains};
pub use world::Detection;
use world::World;

/// Where contact history is kept between detections.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HistoryMode {
    /// In the pair list, merged across detections, written back to the map when slots change (fastest).
    #[default]
    Inline,
    /// In the map, looked up for every pair every step (reference for the inline cache).
    Map,
}

/// Engine variants; every combination gives the same trajectory bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RapierOptions {
    /// How Rapier finds candidate pairs.
    pub detection: Detection,
    /// Where contact history lives between detections.
    pub history: HistoryMode,
}

/// History values of one contact (the layout uses at most two).
type History = [f64; 2];

/// One pair of the Verlet list.
#[derive(Clone, Copy, Debug)]
struct PairEntry {
    /// Lower slot.
    i: u32,
    /// Higher slot.
    j: u32,
    /// [`HistoryMode::Inline`]: the pair touched at the last force evaluation (it is a contact).
    live: bool,
    /// [`HistoryMode::Inline`]: its history, oriented from slot `i` to slot `j`.
    hist: History,
}

/// rapier2d detection and bookkeeping, granpile contact laws and integration.
pub struct RapierEngine {
    g: Grains,
    laws: ContactLaws<f64>,
    clock: Clock,
    skin: f64,
    options: RapierOptions,
    world: World,
    pred: Predicted,
    /// The Verlet list in canonical order; valid while `pairs_valid`.
    pairs: Vec<PairEntry>,
    /// The previous list's allocation, reused by the next detection.
    spare: Vec<PairEntry>,
    /// False after grains were added, removed or restored (slots changed): detect before the next forces.
    pairs_valid: bool,
    /// Contact history keyed by (lower id, higher id), oriented lower → higher. Authoritative in
    /// [`HistoryMode::Map`], and in [`HistoryMode::Inline`] while the pair list is not valid.
    history: BTreeMap<(GrainId, GrainId), History>,
    /// Free grains' positions at the last detection, by slot.
    anchor: Vec<[f64; 2]>,
    /// Upper bound of the largest displacement since the last detection (sum of per-step maxima).
    drift_bound: f64,
    candidates: Vec<(GrainId, GrainId)>,
    stats: ContactStats,
    /// The part of `clock.times.detection` spent inside Rapier (moving bodies included).
    rapier_time: Duration,
    detections: u64,
}

impl RapierEngine {
    /// A Rapier engine with the default options; computes the initial forces (no history advance).
    pub fn new(setup: Setup) -> Self {
        Self::with_options(setup, RapierOptions::default())
    }

    /// A Rapier engine with the given detection and history variants. A negative or NaN `setup.skin` counts
    /// as 0 (detection after every displacement).
    pub fn with_options(setup: Setup, options: RapierOptions) -> Self {
        let skin = setup.skin.max(0.0);
        let world = World::with_grains(options.detection, &setup.grains);
        let mut e = Self {
            g: setup.grains,
            laws: setup.laws,
            clock: Clock::new(setup.dt, setup.gravity),
            skin,
            options,
            world,
            pred: Predicted::default(),
            pairs: Vec::new(),
            spare: Vec::new(),
            pairs_valid: false,
            history: BTreeMap::new(),
            anchor: Vec::new(),
            drift_bound: 0.0,
            candidates: Vec::new(),
            stats: ContactStats::default(),
            rapier_time: Duration::ZERO,
            detections: 0,
        };
        // Initial forces a(0): the dashpots see v(0) itself (a prediction over dt = 0), histories are not
        // advanced (an evaluation with dt = 0).
        step::predict(&e.g, 0.0, e.clock.gravity, &mut e.pred);
        let t = Instant::now();
        e.detect();
        let t1 = Instant::now();
        e.evaluate(0.0);
        e.clock.times.detection += t1 - t;
        e.clock.times.forces += t1.elapsed();
        e
    }

    /// The options this engine runs with.
    pub fn options(&self) -> RapierOptions {
        self.options
    }

    /// The Verlet skin in use.
    pub fn skin(&self) -> f64 {
        self.skin
    }

    /// Number of pairs in the current Verlet list (touching or within the skin).
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// The current Verlet list as slot pairs `(i, j)`, `i < j`, ascending.
    pub fn pair_slots(&self) -> Vec<(usize, usize)> {
        self.pairs
            .iter()
            .map(|p| (p.i as usize, p.j as usize))
            .collect()
    }

    /// Wall time spent inside Rapier (moving the bodies and colliders, broad/narrow phase, reading pairs):
    /// the part of [`super::StageTimes::detection`] that is not the pair-list build.
    pub fn rapier_time(&self) -> Duration {
        self.rapier_time
    }

    /// Number of Rapier bodies and colliders (one body per free grain, one collider per grain).
    pub fn rapier_counts(&self) -> (usize, usize) {
        (self.world.body_count(), self.world.collider_count())
    }

    /// Negates the rolling value of a history when the pair is seen in the other orientation.
    #[inline(always)]
    fn orient(&self, mut h: History, flip: bool) -> History {
        if flip {
            if let Some(r) = self.laws.layout().rolling {
                h[r] = -h[r];
            }
        }
        h
    }

    /// The map key of slots `i`, `j` and whether slot order and id order differ.
    #[inline(always)]
    fn key(g: &Grains, i: usize, j: usize) -> ((GrainId, GrainId), bool) {
        let (a, b) = (g.id[i], g.id[j]);
        if a < b {
            ((a, b), false)
        } else {
            ((b, a), true)
        }
    }

    /// Writes the inline history cache back to the map and drops the pair list (its slots are about to
    /// change, or a detection rebuilds it).
    fn invalidate(&mut self) {
        if self.pairs_valid && self.options.history == HistoryMode::Inline {
            for k in 0..self.pairs.len() {
                let p = self.pairs[k];
                if p.live {
                    let (key, flip) = Self::key(&self.g, p.i as usize, p.j as usize);
                    let h = self.orient(p.hist, flip);
                    self.history.insert(key, h);
                }
            }
        }
        self.pairs.clear();
        self.pairs_valid = false;
    }

    /// Prediction distance for Rapier: the skin plus a margin of f32 ulps of the scene's extent, so that every
    /// pair within `R_i + R_j + skin` in f64 has overlapping f32 AABBs.
    fn prediction(&self) -> f32 {
        let g = &self.g;
        let extent = (0..g.len())
            .map(|s| g.x[s].abs().max(g.y[s].abs()) + g.radius[s])
            .fold(0.0_f64, f64::max);
        let margin = 16.0 * f64::from(f32::EPSILON) * (1.0 + extent + self.skin);
        (self.skin + margin) as f32
    }

    /// Detection: Rapier candidates → the Verlet list in canonical order, with the history moved in.
    fn detect(&mut self) {
        // With the slots unchanged since the list being replaced, its inline history carries over by merging
        // the two sorted lists (equivalent to a write-back to the map and a look-up, without either);
        // otherwise (slots changed, or the map mode) the history comes from the map.
        let merge = self.pairs_valid && self.options.history == HistoryMode::Inline;
        let mut old = std::mem::take(&mut self.spare);
        if merge {
            std::mem::swap(&mut old, &mut self.pairs);
        } else {
            self.invalidate();
        }
        self.pairs.clear();
        self.pairs_valid = false;

        let prediction = self.prediction();
        let t = Instant::now();
        self.world.detect(&self.g, prediction, &mut self.candidates);
        self.rapier_time += t.elapsed();

        let g = &self.g;
        let skin = self.skin;
        self.pairs
            .extend(self.candidates.iter().filter_map(|&(a, b)| {
                let (sa, sb) = (g.slot(a)?, g.slot(b)?);
                let (i, j) = if sa < sb { (sa, sb) } else { (sb, sa) };
                if i == j || !g.is_free(i) {
                    // Fixed–fixed (never a contact; Rapier does not report them anyway).
                    return None;
                }
                let (dx, dy) = (g.x[j] - g.x[i], g.y[j] - g.y[i]);
                let reach = g.radius[i] + g.radius[j] + skin;
                (dx * dx + dy * dy < reach * reach).then_some(PairEntry {
                    i: i as u32,
                    j: j as u32,
                    live: false,
                    hist: [0.0; 2],
                })
            }));
        self.pairs.sort_unstable_by_key(|p| (p.i, p.j));
        self.pairs.dedup_by_key(|p| (p.i, p.j));

        // Contacts missing from the new list are farther apart than R_i + R_j + skin: separated, dropped.
        if merge {
            let mut k = 0;
            for p in self.pairs.iter_mut() {
                while k < old.len() && (old[k].i, old[k].j) < (p.i, p.j) {
                    k += 1;
                }
                if k < old.len() && (old[k].i, old[k].j) == (p.i, p.j) {
                    p.live = old[k].live;
                    p.hist = old[k].hist;
                }
            }
        } else {
            let mut stored = std::mem::take(&mut self.history);
            for k in 0..self.pairs.len() {
                let (i, j) = (self.pairs[k].i as usize, self.pairs[k].j as usize);
                let (key, flip) = Self::key(&self.g, i, j);
                if let Some(h) = stored.remove(&key) {
                    match self.options.history {
                        HistoryMode::Inline => {
                            self.pairs[k].live = true;
                            self.pairs[k].hist = self.orient(h, flip);
                        }
                        HistoryMode::Map => {
                            self.history.insert(key, h);
                        }
                    }
                }
            }
        }
        old.clear();
        self.spare = old;

        self.anchor.clear();
        self.anchor
            .extend((0..self.g.n_free).map(|s| [self.g.x[s], self.g.y[s]]));
        self.drift_bound = 0.0;
        self.pairs_valid = true;
        self.detections += 1;
    }

    /// Whether a free grain has moved more than `skin / 2` since the last detection, given the largest squared
    /// displacement of this step. The cheap running bound is checked first, the exact distance only past it.
    fn moved_beyond_half_skin(&mut self, step_max2: f64) -> bool {
        let half = 0.5 * self.skin;
        self.drift_bound += step_max2.sqrt();
        if self.drift_bound <= half {
            return false;
        }
        let g = &self.g;
        let max2 = self
            .anchor
            .iter()
            .enumerate()
            .map(|(s, a)| {
                let (dx, dy) = (g.x[s] - a[0], g.y[s] - a[1]);
                dx * dx + dy * dy
            })
            .fold(0.0_f64, f64::max);
        self.drift_bound = max2.sqrt();
        self.drift_bound > half
    }

    /// Contact forces at the current positions over the Verlet list in canonical order; `dt` = 0 evaluates
    /// without advancing histories (initial forces).
    fn evaluate(&mut self, dt: f64) {
        step::clear_forces(&mut self.g);
        let mut stats = ContactStats::default();
        let hl = self.laws.history_len();
        let rolling = self.laws.layout().rolling;
        let (g, pred, laws) = (&mut self.g, &self.pred, &self.laws);
        match self.options.history {
            HistoryMode::Inline => {
                for p in self.pairs.iter_mut() {
                    let fresh = !p.live;
                    if fresh {
                        p.hist = [0.0; 2];
                    }
                    p.live = pair::interact(
                        g,
                        pred,
                        laws,
                        p.i as usize,
                        p.j as usize,
                        &mut p.hist[..hl],
                        fresh,
                        dt,
                        &mut stats,
                    );
                }
            }
            HistoryMode::Map => {
                let flip_rolling = |h: &mut History, flip: bool| {
                    if let (true, Some(r)) = (flip, rolling) {
                        h[r] = -h[r];
                    }
                };
                for p in &self.pairs {
                    let (i, j) = (p.i as usize, p.j as usize);
                    let (key, flip) = Self::key(g, i, j);
                    match self.history.get_mut(&key) {
                        Some(stored) => {
                            let mut h = *stored;
                            flip_rolling(&mut h, flip);
                            if pair::interact(
                                g,
                                pred,
                                laws,
                                i,
                                j,
                                &mut h[..hl],
                                false,
                                dt,
                                &mut stats,
                            ) {
                                flip_rolling(&mut h, flip);
                                *stored = h;
                            } else {
                                self.history.remove(&key);
                            }
                        }
                        None => {
                            let mut h = [0.0; 2];
                            if pair::interact(
                                g,
                                pred,
                                laws,
                                i,
                                j,
                                &mut h[..hl],
                                true,
                                dt,
                                &mut stats,
                            ) {
                                flip_rolling(&mut h, flip);
                                self.history.insert(key, h);
                            }
                        }
                    }
                }
            }
        }
        self.stats = stats;
    }

    fn record(&self, key: (GrainId, GrainId), h: &History) -> ContactRecord {
        ContactRecord {
            i: key.0,
            j: key.1,
            history: h[..self.laws.history_len()].to_vec(),
        }
    }
}

impl Stages for RapierEngine {
    fn parts(&mut self) -> (&mut Grains, &mut Predicted, &mut Clock) {
        (&mut self.g, &mut self.pred, &mut self.clock)
    }

    fn detect_stage(&mut self, max_drift2: f64) {
        if !self.pairs_valid || self.moved_beyond_half_skin(max_drift2) {
            self.detect();
        }
    }

    fn force_stage(&mut self, dt: f64) {
        self.evaluate(dt);
    }
}

impl Engine for RapierEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Rapier
    }

    fn grains(&self) -> &Grains {
        &self.g
    }

    fn clock(&self) -> &Clock {
        &self.clock
    }

    fn clock_mut(&mut self) -> &mut Clock {
        &mut self.clock
    }

    fn step(&mut self) {
        step::velocity_verlet(self);
    }

    fn add_grains(&mut self, specs: &[GrainSpec]) -> Vec<GrainId> {
        if specs.is_empty() {
            return Vec::new();
        }
        self.invalidate();
        let ids: Vec<GrainId> = specs.iter().map(|s| self.g.push(s)).collect();
        for &id in &ids {
            if let Some(slot) = self.g.slot(id) {
                self.world.insert(&self.g, slot);
            }
        }
        ids
    }

    fn remove_grains(&mut self, ids: &[GrainId]) {
        if ids.iter().all(|&id| self.g.slot(id).is_none()) {
            return;
        }
        self.invalidate();
        let mut gone = Vec::with_capacity(ids.len());
        for &id in ids {
            if self.g.remove(id) {
                self.world.remove(id);
                gone.push(id);
            }
        }
        if !gone.is_empty() {
            gone.sort_unstable();
            self.history.retain(|&(a, b), _| {
                gone.binary_search(&a).is_err() && gone.binary_search(&b).is_err()
            });
        }
    }

    fn stats(&self) -> &ContactStats {
        &self.stats
    }

    fn contacts(&self) -> Vec<ContactRecord> {
        if self.pairs_valid && self.options.history == HistoryMode::Inline {
            let mut out: Vec<ContactRecord> = self
                .pairs
                .iter()
                .filter(|p| p.live)
                .map(|p| {
                    let (key, flip) = Self::key(&self.g, p.i as usize, p.j as usize);
                    self.record(key, &self.orient(p.hist, flip))
                })
                .collect();
            out.sort_unstable_by_key(|r| (r.i, r.j));
            out
        } else {
            self.history
                .iter()
                .map(|(k, h)| self.record(*k, h))
                .collect()
        }
    }

    /// Records naming a dead grain, a grain twice or two fixed grains are skipped; a record with `i > j` is
    /// read as oriented from `i` to `j`. History values beyond the law set's length are ignored, missing
    /// ones are zero.
    fn restore_contacts(&mut self, records: &[ContactRecord]) {
        self.invalidate();
        self.history.clear();
        let hl = self.laws.history_len();
        for r in records {
            let (Some(si), Some(sj)) = (self.g.slot(r.i), self.g.slot(r.j)) else {
                continue;
            };
            if si == sj || (!self.g.is_free(si) && !self.g.is_free(sj)) {
                continue;
            }
            let mut h = [0.0; 2];
            for (dst, src) in h.iter_mut().zip(&r.history).take(hl) {
                *dst = *src;
            }
            let flip = r.i > r.j;
            let key = if flip { (r.j, r.i) } else { (r.i, r.j) };
            let h = self.orient(h, flip);
            self.history.insert(key, h);
        }
    }

    /// The given state is taken as is, forces included (they are a(t) for the next half kick); the Rapier
    /// sets are rebuilt, histories of grains that no longer exist are dropped, and the statistics are reset
    /// until the next step.
    fn restore_grains(&mut self, mut grains: Grains) {
        self.invalidate();
        let consistent = (0..grains.len()).all(|s| grains.slot(grains.id[s]) == Some(s));
        if !consistent {
            let issued = grains.ids_issued();
            grains.reindex(issued);
        }
        self.g = grains;
        self.world = World::with_grains(self.options.detection, &self.g);
        let g = &self.g;
        self.history
            .retain(|&(a, b), _| g.slot(a).is_some() && g.slot(b).is_some());
        self.stats = ContactStats::default();
    }

    fn detections(&self) -> u64 {
        self.detections
    }
}
