//! The native engine: a hand-rolled cell list over the [`Grains`] arrays supplies the pairs of the shared
//! Verlet list (`engine/verlet.rs`); the speed reference and the cross-check of the Rapier engine.
//!
//! A step is `half_kick → drift → predict → detect → forces → half_kick` (MODEL §4, see
//! [`crate::engine::step`]). *detect* rebuilds the Verlet list when some grain has used up its displacement
//! budget since the last rebuild (`engine/verlet.rs`, `Budgets`): the cell list (`cells.rs`) bins the grains,
//! writes the canonical list directly and reports the nearby unlisted pairs that set the budgets.
//! After grains are added, removed or restored the list is rebuilt at once (a rebuild costs about one step), so
//! it is always the list of the current slots.

mod cells;

use granpile_hooks::ContactLaws;

use super::{ContactRecord, ContactStats, Engine, EngineKind, GrainId, GrainSpec, Grains, Setup};
use crate::engine::step::{self, Clock, Stages};
use crate::engine::verlet::VerletList;
use cells::CellList;

/// The hand-rolled engine (f64 state, kernel and history).
pub struct NativeEngine {
    grains: Grains,
    laws: ContactLaws<f64>,
    clock: Clock,
    stats: ContactStats,
    verlet: VerletList<f64>,
    cells: CellList,
}

impl NativeEngine {
    /// Builds the engine: builds the pair list and computes the initial forces with `Advance { dt: 0 }` (no
    /// history advance; the dashpots see the initial velocities). Contacts found then are ordinary (not fresh)
    /// contacts at the first step. A negative or non-finite skin counts as 0 (detection at every step).
    pub fn new(setup: Setup) -> Self {
        let laws = setup.laws;
        let mut e = Self {
            grains: setup.grains,
            verlet: VerletList::new(laws.layout(), setup.skin),
            laws,
            clock: Clock::new(setup.dt, setup.gravity),
            stats: ContactStats::default(),
            cells: CellList::default(),
        };
        e.detect();
        step::pack_initial(&e.grains, e.clock.gravity, e.verlet.integration().0);
        e.force_stage(0.0);
        e
    }

    /// Number of pairs in the Verlet list (touching or within the skin).
    pub fn pair_count(&self) -> usize {
        self.verlet.pairs().len()
    }

    /// The Verlet skin in use.
    pub fn skin(&self) -> f64 {
        self.verlet.skin()
    }

    /// Detection: the cell list writes the Verlet list, and the displacement budgets, at the current positions.
    fn detect(&mut self) {
        let (g, cells, skin) = (&self.grains, &mut self.cells, self.verlet.skin());
        let search = self.verlet.search(g);
        let pool = self.verlet.shared_pool();
        self.verlet.rebuild_sorted(g, |i, j, budgets| {
            let r_free = g.radius[..g.n_free].iter().copied().fold(0.0, f64::max);
            let r_all = g.radius.iter().copied().fold(r_free, f64::max);
            // Every pair has a free member, so no searched reach exceeds r_free + r_all + search.
            cells.bin(g, r_free + r_all + search, pool.as_deref());
            cells.pairs(g, skin, search, i, j, budgets, pool.as_deref());
        });
    }
}

impl Stages for NativeEngine {
    fn parts(&mut self) -> step::Parts<'_> {
        let (packed, pool) = self.verlet.integration();
        (&mut self.grains, packed, &mut self.clock, pool)
    }

    fn detect_stage(&mut self, max_drift2: f64) {
        if self.verlet.needs_rebuild(&self.grains, max_drift2) {
            self.detect();
        }
    }

    fn force_stage(&mut self, dt: f64) {
        (self.verlet).forces(&mut self.grains, &self.laws, dt, &mut self.stats);
    }
}

impl Engine for NativeEngine {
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

    fn add_grains(&mut self, specs: &[GrainSpec]) -> Vec<GrainId> {
        if specs.is_empty() {
            return Vec::new();
        }
        self.verlet.detach(&self.grains);
        let ids = specs.iter().map(|s| self.grains.push(s)).collect();
        self.detect();
        ids
    }

    fn remove_grains(&mut self, ids: &[GrainId]) {
        if ids.iter().all(|&id| self.grains.slot(id).is_none()) {
            return;
        }
        self.verlet.detach(&self.grains);
        for &id in ids {
            self.grains.remove(id);
        }
        self.detect();
    }

    fn stats(&self) -> &ContactStats {
        &self.stats
    }

    fn contacts(&self) -> Vec<ContactRecord> {
        self.verlet.contacts(&self.grains)
    }

    fn restore_contacts(&mut self, records: &[ContactRecord]) {
        self.verlet.restore(&self.grains, records);
        self.detect();
    }

    fn restore_grains(&mut self, grains: Grains) {
        self.verlet.detach(&self.grains);
        self.grains = super::consistent(grains);
        self.stats = ContactStats::default();
        self.detect();
    }

    fn detections(&self) -> u64 {
        self.verlet.rebuilds()
    }

    fn threads(&self) -> usize {
        self.verlet.threads()
    }

    fn set_threads(&mut self, n: usize) {
        self.verlet.set_threads(n);
    }

    fn set_counting(&mut self, on: bool) {
        self.verlet.set_counting(on);
    }
}

#[cfg(test)]
mod tests;
