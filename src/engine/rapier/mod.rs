//! The Rapier engine: rapier2d finds the candidate pairs and holds the grains as bodies and colliders; granpile
//! does the physics.
//!
//! ## Division of labour
//! - Rapier (module `world`): free grains are dynamic bodies with a ball collider, fixed grains parentless ball
//!   colliders (so fixed–fixed pairs never occur). Rapier's solver never acts (`solver_groups` none) and Rapier
//!   never integrates: bodies are only teleported to granpile's f64 positions when detection runs.
//! - granpile: the f64 [`Grains`] state is integrated with the stages of [`crate::engine::step`]; the pairs live
//!   in the Verlet list shared with the native engine (`engine/verlet.rs`: skin, canonical order,
//!   history); contact geometry and forces come from [`crate::engine::pair::respond`] at the current f64
//!   positions every step (never from Rapier's f32 manifolds, never one step stale).
//!
//! ## Detection
//! Runs with `prediction` = the Verlet list's search gap (the skin, widened for the displacement budgets of
//! `engine/verlet.rs`; plus a few f32 ulps of the scene's extent, so that f32 rounding cannot hide a pair)
//! when some free grain has used up its displacement budget since the last detection, or after grains were
//! added, removed or restored: then once, at the next step, however many changes came in between (a
//! detection costs about ten steps here). Rapier's candidates are filtered in f64 to the pairs closer than
//! `R_i + R_j + skin` and sorted into the canonical order, so the list is a pure function of the f64 positions
//! at detection: which [`Detection`] ran, and Rapier's f32 arithmetic, cannot change a result.
//!
//! [`Detection::BroadPhase`] (the default) drives rapier2d's BVH broad phase directly.
//! [`Detection::Pipeline`] runs the whole `CollisionPipeline`, narrow phase included, and reads the narrow
//! phase's contact graph. It is kept as a setting ([`crate::engine::EngineSettings::detection`]) because it is
//! rapier2d used as designed, the reference that the direct broad-phase driving (which has to move colliders
//! and purge removed pairs by hand) is checked against: the tests run the engine contract on both and require
//! bit-identical trajectories. The history map and the manifold-skipping pipeline variant that used to exist
//! only for such comparisons are gone: the history now lives in the shared Verlet list.
//!
//! ## Measured (`detection_benchmark` test, ignored by default: 2000 grains in a 50 × 40 lattice falling on
//! 641 fixed d = 0.1 disks, 4000 steps of dt = 1.04e-3, skin 0.1, 168 detections; shared 2-core machine)
//! | detection | µs per detection (Rapier part) | µs per step: forces | whole step |
//! |---|---|---|---|
//! | direct broad phase (default) | 440–690 (380–560) | 18–24 | 55–77 µs, 2.6–3.7e7 particle-steps/s |
//! | `CollisionPipeline` | 1170–1580 (1130–1460) | 19–23 | 86–110 µs, 1.8–2.3e7 particle-steps/s |
//!
//! `granpile bench` measures the default only.

mod world;

#[cfg(test)]
mod tests;

use std::time::{Duration, Instant};

use granpile_hooks::ContactLaws;

use super::{ContactRecord, ContactStats, Engine, EngineKind, Setup};
use crate::engine::step::{self, Clock, Stages};
use crate::engine::verlet::VerletList;
use crate::state::{GrainId, GrainSpec, Grains};
pub use world::Detection;
use world::World;

/// rapier2d detection and bookkeeping, granpile contact laws and integration.
pub struct RapierEngine {
    grains: Grains,
    laws: ContactLaws<f64>,
    clock: Clock,
    stats: ContactStats,
    verlet: VerletList<f64>,
    world: World,
    /// Rapier's candidate pairs of the last detection, by grain id.
    candidates: Vec<(GrainId, GrainId)>,
    /// The part of `clock.times.detection` spent inside Rapier (moving bodies included).
    rapier_time: Duration,
}

impl RapierEngine {
    /// A Rapier engine with the default detection; computes the initial forces (no history advance).
    pub fn new(setup: Setup) -> Self {
        Self::with_detection(setup, Detection::default())
    }

    /// A Rapier engine with the given detection. A negative or non-finite `setup.skin` counts as 0 (detection
    /// after every displacement).
    pub fn with_detection(setup: Setup, detection: Detection) -> Self {
        let world = World::with_grains(detection, &setup.grains);
        let mut e = Self {
            grains: setup.grains,
            verlet: VerletList::new(setup.laws.layout(), setup.skin),
            laws: setup.laws,
            clock: Clock::new(setup.dt, setup.gravity),
            stats: ContactStats::default(),
            world,
            candidates: Vec::new(),
            rapier_time: Duration::ZERO,
        };
        // Initial forces a(0): the dashpots see v(0) itself (a prediction over dt = 0), histories are not
        // advanced (an evaluation with dt = 0).
        step::pack_initial(&e.grains, e.clock.gravity, e.verlet.integration().0);
        e.detect();
        e.force_stage(0.0);
        e
    }

    /// How this engine finds candidate pairs.
    pub fn detection(&self) -> Detection {
        self.world.detection()
    }

    /// The Verlet skin in use.
    pub fn skin(&self) -> f64 {
        self.verlet.skin()
    }

    /// Number of pairs in the current Verlet list (touching or within the skin).
    pub fn pair_count(&self) -> usize {
        self.verlet.pairs().len()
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

    /// Prediction distance for Rapier: the Verlet list's search gap (the skin, or more for the displacement
    /// budgets) plus a margin of f32 ulps of the scene's extent, so that every pair within `R_i + R_j +
    /// search` in f64 has overlapping f32 AABBs.
    fn prediction(&self) -> f32 {
        let g = &self.grains;
        let skin = self.verlet.search(g);
        let extent = (0..g.len())
            .map(|s| g.x[s].abs().max(g.y[s].abs()) + g.radius[s])
            .fold(0.0_f64, f64::max);
        let margin = 16.0 * f64::from(f32::EPSILON) * (1.0 + extent + skin);
        (skin + margin) as f32
    }

    /// Detection: Rapier's candidates become the Verlet list.
    fn detect(&mut self) {
        let prediction = self.prediction();
        let t = Instant::now();
        self.world
            .detect(&self.grains, prediction, &mut self.candidates);
        self.rapier_time += t.elapsed();
        let g = &self.grains;
        let slots = self
            .candidates
            .iter()
            .filter_map(|&(a, b)| Some((g.slot(a)?, g.slot(b)?)));
        self.verlet.rebuild_from_candidates(g, slots);
    }
}

impl Stages for RapierEngine {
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

impl Engine for RapierEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Rapier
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
        let ids: Vec<GrainId> = specs.iter().map(|s| self.grains.push(s)).collect();
        for &id in &ids {
            if let Some(slot) = self.grains.slot(id) {
                self.world.insert(&self.grains, slot);
            }
        }
        ids
    }

    fn remove_grains(&mut self, ids: &[GrainId]) {
        if ids.iter().all(|&id| self.grains.slot(id).is_none()) {
            return;
        }
        self.verlet.detach(&self.grains);
        for &id in ids {
            if self.grains.remove(id) {
                self.world.remove(id);
            }
        }
    }

    fn stats(&self) -> &ContactStats {
        &self.stats
    }

    fn contacts(&self) -> Vec<ContactRecord> {
        self.verlet.contacts(&self.grains)
    }

    fn restore_contacts(&mut self, records: &[ContactRecord]) {
        self.verlet.restore(&self.grains, records);
    }

    fn restore_grains(&mut self, grains: Grains) {
        self.verlet.detach(&self.grains);
        self.grains = super::consistent(grains);
        self.world = World::with_grains(self.world.detection(), &self.grains);
        self.stats = ContactStats::default();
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
