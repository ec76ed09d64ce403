//! The native engine: a hand-rolled cell list and Verlet list over the [`Grains`] arrays, the speed reference
//! and the cross-check of the Rapier engine.
//!
//! A step is `half_kick → drift → predict → detect → clear_forces + interact → half_kick` (SPEC §4, see
//! [`crate::engine::step`]). *detect* rebuilds the Verlet list only when some grain has moved more than
//! `skin / 2` since the last build (so no pair can have closed a gap of `skin` unseen), or after grains were
//! added or removed. The list holds every slot pair `i < j` (never fixed–fixed) with centre distance
//! `< r_i + r_j + skin` at build time, sorted by `(i, j)`: the force loop adds the same numbers in the same
//! order whenever the list was built, so trajectories do not depend on the skin, on checkpoint restarts or on
//! the engine.
//!
//! Contact history lives in the list (structure of arrays, `laws.history_len()` values per pair) and is carried
//! to the next list by a linear merge of the two sorted lists. When slots change (grains added or removed) it is
//! carried by grain ids instead. A pair that stops touching loses its history; one that starts touching is
//! *fresh* (zero history, onset correction).
//!
//! Orientation of history in [`ContactRecord`]s: the kernel's rolling displacement δ_r = Σ (ω_i − ω_j) dt
//! changes sign when i and j swap (the tangential spring ξ does not), so records hold it oriented from the
//! lower to the higher grain id and the engine flips it where the slot order disagrees.
//!
//! The per-step hot path allocates nothing and hashes nothing; buffers are reused at every rebuild. The force
//! loop is a single pass over the pair arrays; a deterministic parallel version can evaluate pairs into
//! per-pair buffers and gather them per grain in ascending pair order, which reproduces the serial sums bit
//! for bit.

mod cells;
mod list;

use granpile_hooks::{ContactLaws, Real};

use super::{
    pair, ContactRecord, ContactStats, Engine, EngineKind, GrainId, GrainSpec, Grains, Setup,
};
use crate::engine::step::{self, clear_forces, predict, Clock, Predicted, Stages};
use cells::CellGrid;
use list::PairList;

/// The hand-rolled engine, generic over the float type of the contact kernel and history (state stays f64).
pub struct NativeEngine<F: Real> {
    grains: Grains,
    pred: Predicted,
    laws: ContactLaws<F>,
    clock: Clock,
    skin: f64,
    stats: ContactStats,
    detections: u64,
    /// The current Verlet list with its contact history.
    list: PairList<F>,
    /// The previous list, kept for its buffers.
    spare: PairList<F>,
    grid: CellGrid,
    /// Positions at the last build.
    ref_x: Vec<f64>,
    ref_y: Vec<f64>,
    /// Upper bound of the largest displacement since the last build (sum of per-step maxima, tightened to the
    /// exact value whenever it is checked).
    moved: f64,
}

impl<F: Real> NativeEngine<F> {
    /// Builds the engine: bins the grains, builds the pair list and computes the initial forces with
    /// `Advance { dt: 0 }` (no history advance; the dashpots see the initial velocities). Contacts found
    /// then are ordinary (not fresh) contacts at the first step. A negative or non-finite skin counts as 0
    /// (detection at every step).
    pub fn new(setup: Setup) -> Self {
        let laws = setup.laws.to_precision::<F>();
        let stride = laws.history_len();
        let skin = if setup.skin.is_finite() && setup.skin > 0.0 {
            setup.skin
        } else {
            0.0
        };
        let mut e = Self {
            grains: setup.grains,
            pred: Predicted::default(),
            laws,
            clock: Clock::new(setup.dt, setup.gravity),
            skin,
            stats: ContactStats::default(),
            detections: 0,
            list: PairList::new(stride),
            spare: PairList::new(stride),
            grid: CellGrid::default(),
            ref_x: Vec::new(),
            ref_y: Vec::new(),
            moved: 0.0,
        };
        e.rebuild();
        predict(&e.grains, 0.0, e.clock.gravity, &mut e.pred);
        e.compute_forces(F::zero());
        e
    }

    /// Number of pairs in the Verlet list (touching or not).
    pub fn pairs(&self) -> usize {
        self.list.len()
    }

    /// Rebuilds the Verlet list at the current positions, carrying the history of pairs that touch.
    fn rebuild(&mut self) {
        let g = &self.grains;
        let r_free = g.radius[..g.n_free].iter().copied().fold(0.0, f64::max);
        let r_all = g.radius.iter().copied().fold(r_free, f64::max);
        // Every pair has a free member, so no reach exceeds r_free + r_all + skin.
        self.grid.bin(g, r_free + r_all + self.skin);
        std::mem::swap(&mut self.list, &mut self.spare);
        self.grid
            .pairs(g, self.skin, &mut self.list.i, &mut self.list.j);
        self.list.adopt(&self.spare);
        self.ref_x.clear();
        self.ref_x.extend_from_slice(&g.x);
        self.ref_y.clear();
        self.ref_y.extend_from_slice(&g.y);
        self.moved = 0.0;
        self.detections += 1;
    }

    /// The per-step bound says a grain may have moved `skin / 2`: measure exactly, rebuild if it has.
    #[inline(never)]
    fn check_skin(&mut self) {
        let g = &self.grains;
        let mut max2: f64 = 0.0;
        for s in 0..g.n_free {
            let (dx, dy) = (g.x[s] - self.ref_x[s], g.y[s] - self.ref_y[s]);
            max2 = max2.max(dx * dx + dy * dy);
        }
        let moved = max2.sqrt();
        if moved >= 0.5 * self.skin {
            self.rebuild();
        } else {
            self.moved = moved;
        }
    }

    /// Contact forces at the current positions: every pair of the list in canonical order.
    fn compute_forces(&mut self, dt: F) {
        clear_forces(&mut self.grains);
        self.stats = ContactStats::default();
        let (g, pred, laws, list, stats) = (
            &mut self.grains,
            &self.pred,
            &self.laws,
            &mut self.list,
            &mut self.stats,
        );
        // Constant strides let the compiler drop the slice arithmetic of the common layouts.
        match list.stride {
            0 => accumulate(g, pred, laws, list, dt, stats, 0),
            1 => accumulate(g, pred, laws, list, dt, stats, 1),
            2 => accumulate(g, pred, laws, list, dt, stats, 2),
            s => accumulate(g, pred, laws, list, dt, stats, s),
        }
    }

    /// Negates the orientation-dependent history values (the rolling displacement) of one pair.
    fn flip(&self, history: &mut [F]) {
        if let Some(r) = self.laws.layout().rolling {
            history[r] = -history[r];
        }
    }

    /// The touching pairs by grain id (`i` lower), history oriented from the lower id, in list order.
    #[cold]
    fn id_contacts(&self) -> PairList<F> {
        let g = &self.grains;
        let mut out = PairList::new(self.list.stride);
        let mut h = vec![F::zero(); self.list.stride];
        for k in 0..self.list.len() {
            if !self.list.touching[k] {
                continue;
            }
            let (a, b) = (g.id[self.list.i[k] as usize], g.id[self.list.j[k] as usize]);
            h.copy_from_slice(self.list.history(k));
            if a < b {
                out.push_contact(a, b, &h);
            } else {
                self.flip(&mut h);
                out.push_contact(b, a, &h);
            }
        }
        out
    }

    /// Makes the id-keyed contacts `src` (as from [`Self::id_contacts`]) the live contacts at the current
    /// slots, dropping every other history, and rebuilds. Pairs with a missing grain, fixed–fixed pairs and
    /// pairs beyond reach + skin are dropped.
    #[cold]
    fn load_id_contacts(&mut self, src: &PairList<F>) {
        let g = &self.grains;
        let mut out = PairList::new(self.list.stride);
        let mut h = vec![F::zero(); self.list.stride];
        for k in 0..src.len() {
            let (Some(a), Some(b)) = (g.slot(src.i[k]), g.slot(src.j[k])) else {
                continue;
            };
            if a == b || !(g.is_free(a) || g.is_free(b)) {
                continue;
            }
            h.copy_from_slice(src.history(k));
            if a < b {
                out.push_contact(a as u32, b as u32, &h);
            } else {
                self.flip(&mut h);
                out.push_contact(b as u32, a as u32, &h);
            }
        }
        out.sort_dedup();
        self.list = out;
        self.rebuild();
    }
}

/// The force loop: [`pair::interact`] over every listed pair in order. A pair that stops touching has its
/// history zeroed; one that starts touching is evaluated as fresh.
#[inline(always)]
fn accumulate<F: Real>(
    g: &mut Grains,
    pred: &Predicted,
    laws: &ContactLaws<F>,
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
    if stride == 0 {
        for ((&i, &j), t) in i.iter().zip(j.iter()).zip(touching.iter_mut()) {
            *t = pair::interact(
                g,
                pred,
                laws,
                i as usize,
                j as usize,
                &mut [],
                !*t,
                dt,
                stats,
            );
        }
        return;
    }
    let pairs = i
        .iter()
        .zip(j.iter())
        .zip(touching.iter_mut())
        .zip(history.chunks_exact_mut(stride));
    for (((&i, &j), t), h) in pairs {
        let was = *t;
        let now = pair::interact(g, pred, laws, i as usize, j as usize, h, !was, dt, stats);
        if now != was {
            if !now {
                h.fill(F::zero());
            }
            *t = now;
        }
    }
}

impl<F: Real> Stages for NativeEngine<F> {
    fn parts(&mut self) -> (&mut Grains, &mut Predicted, &mut Clock) {
        (&mut self.grains, &mut self.pred, &mut self.clock)
    }

    fn detect_stage(&mut self, max_drift2: f64) {
        self.moved += max_drift2.sqrt();
        if self.moved >= 0.5 * self.skin {
            self.check_skin();
        }
    }

    fn force_stage(&mut self, dt: f64) {
        self.compute_forces(F::of(dt));
    }
}

impl<F: Real> Engine for NativeEngine<F> {
    fn kind(&self) -> EngineKind {
        EngineKind::Native
    }

    fn grains(&self) -> &Grains {
        &self.grains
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

    /// New grains start with zero contact force; their contacts are found at the next step's detection.
    fn add_grains(&mut self, specs: &[GrainSpec]) -> Vec<GrainId> {
        if specs.is_empty() {
            return Vec::new();
        }
        let saved = self.id_contacts();
        let ids = specs.iter().map(|s| self.grains.push(s)).collect();
        self.load_id_contacts(&saved);
        ids
    }

    /// Forces on the remaining grains keep the removed grains' contributions until the next step.
    fn remove_grains(&mut self, ids: &[GrainId]) {
        if ids.is_empty() {
            return;
        }
        let saved = self.id_contacts();
        for &id in ids {
            self.grains.remove(id);
        }
        self.load_id_contacts(&saved);
    }

    fn stats(&self) -> &ContactStats {
        &self.stats
    }

    fn contacts(&self) -> Vec<ContactRecord> {
        let mut c = self.id_contacts();
        c.sort_dedup();
        (0..c.len())
            .map(|k| ContactRecord {
                i: c.i[k],
                j: c.j[k],
                history: c.history(k).iter().map(|&v| Real::to_f64(v)).collect(),
            })
            .collect()
    }

    /// Records naming unknown grains, fixed–fixed pairs or grains beyond reach + skin are ignored; history
    /// values beyond the law set's layout are ignored and missing ones are zero.
    fn restore_contacts(&mut self, records: &[ContactRecord]) {
        let mut src = PairList::new(self.list.stride);
        let mut h = vec![F::zero(); self.list.stride];
        for r in records {
            h.iter_mut().for_each(|v| *v = F::zero());
            for (v, &x) in h.iter_mut().zip(&r.history) {
                *v = F::of(x);
            }
            match r.i.cmp(&r.j) {
                std::cmp::Ordering::Less => src.push_contact(r.i, r.j, &h),
                std::cmp::Ordering::Greater => {
                    self.flip(&mut h);
                    src.push_contact(r.j, r.i, &h);
                }
                std::cmp::Ordering::Equal => {}
            }
        }
        self.load_id_contacts(&src);
    }

    /// Drops every contact history (call [`Engine::restore_contacts`] afterwards); forces are taken as given
    /// and the statistics stay those of the last evaluation.
    fn restore_grains(&mut self, grains: Grains) {
        self.grains = grains;
        self.list.clear();
        self.rebuild();
    }

    fn detections(&self) -> u64 {
        self.detections
    }
}

#[cfg(test)]
mod tests;
