//! The engines: one interface, two implementations, the same contact kernel.
//!
//! Every step reads top to bottom as the same stages (see [`crate::engine::step`]):
//! `half_kick → drift → predict → detect → forces → half_kick`. Both engines keep their pairs and contact
//! history in the same Verlet list (`verlet.rs`) and differ only in where *detect* gets the candidate pairs:
//! - [`rapier::RapierEngine`]: rapier2d's broad phase (or its whole collision pipeline, see [`Detection`]),
//!   its body/collider sets holding the grains; its solver never acts on them;
//! - [`native::NativeEngine`]: a hand-rolled cell list over the same arrays.
//!
//! *forces* is `pair::walk` and [`pair::ForceSink::apply`] over the pairs in canonical order (ascending slot
//! pairs), so that the two engines, and one engine before and after a checkpoint, add the same numbers in the same order.

mod blocks;
pub mod native;
pub mod pair;
pub mod rapier;
pub mod settings;
pub mod step;
mod verlet;
mod vex;

#[cfg(test)]
mod contract_tests;

pub use rapier::Detection;
pub use settings::EngineSettings;

use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Duration;

use granpile_hooks::ContactLaws;

use crate::engine::step::Clock;
use crate::state::{GrainId, GrainSpec, Grains};

/// Which engine steps a scene.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum EngineKind {
    /// rapier2d detection and bookkeeping, granpile contact laws.
    #[default]
    Rapier,
    /// Hand-rolled cell and Verlet lists: the speed reference and cross-check.
    Native,
}

impl fmt::Display for EngineKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EngineKind::Rapier => "rapier",
            EngineKind::Native => "native",
        })
    }
}

/// Float type of the contact kernel and history: f64 only. The f32 kernel was removed (docs/SPEED.md,
/// "f32: removed"): it was slower than f64 and its force noise kept piles from reaching the equilibrium
/// thresholds. The field stays so that `"precision": "f64"` keeps reading; `"f32"` is refused with
/// [`PRECISION_F32_REMOVED`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// f64 everywhere.
    #[default]
    F64,
}

/// Why `f32` is refused where a precision is read (scenario fields, `--precision`, checkpoints).
pub const PRECISION_F32_REMOVED: &str = "f32 was removed: it was slower than f64 (4.59× vs 5.18× LAMMPS) \
     and f32 piles never reach the equilibrium thresholds (at x ~ 50 d its spacing ~4e-6 d times k_n = 1000 is a \
     force noise above the 1e-4 threshold); use \"f64\" or leave the field out (docs/SPEED.md, \"f32: removed\")";

impl std::str::FromStr for Precision {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f64" => Ok(Precision::F64),
            "f32" => Err(PRECISION_F32_REMOVED.to_string()),
            other => Err(format!("expected \"f64\", got {other:?}")),
        }
    }
}

impl<'de> Deserialize<'de> for Precision {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Precision::F64 => "f64",
        })
    }
}

/// Everything an engine needs to start: the initial grains and the physics.
#[derive(Clone, Debug)]
pub struct Setup {
    /// Initial grains (forces are computed by the engine at start).
    pub grains: Grains,
    /// Compiled contact laws.
    pub laws: ContactLaws<f64>,
    /// Time step.
    pub dt: f64,
    /// Gravity vector.
    pub gravity: [f64; 2],
    /// Verlet skin: pairs closer than their contact distance plus `skin` are kept between re-detections, and
    /// detection runs again once any grain has used up its displacement budget (at least about `skin / 2`,
    /// more for grains far from others; `engine/verlet.rs`) since the last one.
    pub skin: f64,
}

/// Statistics of the touching contacts at the last force evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactStats {
    /// Touching contacts.
    pub contacts: usize,
    /// Largest overlap δ.
    pub max_overlap: f64,
    /// Contacts at or within 1e-6 of the Coulomb cap (MODEL §5.3).
    pub sliding: usize,
    /// Contacts at or within 1e-6 of the rolling cap.
    pub rolling_at_cap: usize,
    /// Sum of the contact forces exerted on fixed grains by free ones (the substrate reaction is its opposite).
    pub force_on_fixed: [f64; 2],
    /// The deepest contact between two free grains, relative to the smaller radius (the overlap guard).
    #[serde(default)]
    pub deepest_free: DeepestContact,
    /// The deepest contact of a free grain with a fixed one (a substrate disk: relative to its radius d_s/2).
    #[serde(default)]
    pub deepest_fixed: DeepestContact,
}

/// The touching contact with the largest overlap relative to the smaller of its two radii.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeepestContact {
    /// δ / min(R_i, R_j) (0 when there is no contact).
    pub fraction: f64,
    /// δ (d).
    pub overlap: f64,
    /// Lower-slot grain id.
    pub i: GrainId,
    /// Higher-slot grain id.
    pub j: GrainId,
}

impl DeepestContact {
    /// Keeps the contact of overlap `overlap` and smaller radius `r_min` if it is deeper, relative to that
    /// radius, than the one kept so far (one multiply and one compare; the division only when it is).
    #[inline(always)]
    pub fn record(&mut self, overlap: f64, r_min: f64, i: GrainId, j: GrainId) {
        if overlap > self.fraction * r_min {
            *self = Self {
                fraction: overlap / r_min,
                overlap,
                i,
                j,
            };
        }
    }

    /// [`Self::record`] with the ids fetched only when the contact is kept.
    #[inline(always)]
    pub fn record_with(
        &mut self,
        overlap: f64,
        r_min: f64,
        ids: impl FnOnce() -> (GrainId, GrainId),
    ) {
        if overlap > self.fraction * r_min {
            let (i, j) = ids();
            self.record(overlap, r_min, i, j);
        }
    }
}

/// The overlap guard's limits, the scenario field `overlap_guard` (MODEL §3.1, §5.1): a contact still closing
/// beyond these fractions of its smaller radius stops the run. Applied by the driver after every step; the
/// defaults come from the study's rain, measured in [`crate::protocol::overlap`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverlapGuard {
    /// Largest δ / min(R_i, R_j) between two free grains (default 1.25: above the rain's bound at L = 200,
    /// below the 1.58 of two grains meeting at 50 √(gd)).
    #[serde(default = "default_guard_free")]
    pub free: f64,
    /// Largest δ / min(R_i, R_j) between a free grain and a fixed one, i.e. in substrate-disk radii d_s/2 on the
    /// substrate (default 4: the grain's rim two substrate diameters deep; the rain reaches 3 at L = 200, a
    /// landing at 50 √(gd) 6.4).
    #[serde(default = "default_guard_fixed")]
    pub fixed: f64,
}

fn default_guard_free() -> f64 {
    1.25
}
fn default_guard_fixed() -> f64 {
    4.0
}

impl Default for OverlapGuard {
    fn default() -> Self {
        Self {
            free: default_guard_free(),
            fixed: default_guard_fixed(),
        }
    }
}

impl OverlapGuard {
    /// Checks both limits; `prefix` is the dotted path of the field (e.g. `deposition.overlap_guard`).
    pub fn validate(&self, prefix: &str) -> crate::error::Result<()> {
        crate::check::positive(&format!("{prefix}.free"), self.free)?;
        crate::check::positive(&format!("{prefix}.fixed"), self.fixed)
    }
}

/// Margin under which a contact counts as at its cap (MODEL §5.3: |f_t| < (1 − 1e-6) μ f_n).
pub const CAP_MARGIN: f64 = 1e-6;

/// A touching contact and its history, identified by grain ids with `i < j`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// Lower grain id.
    pub i: GrainId,
    /// Higher grain id.
    pub j: GrainId,
    /// History values in the law set's layout.
    pub history: Vec<f64>,
}

/// Wall time spent in each stage since the engine was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Neighbour search / Rapier broad and narrow phase.
    pub detection: Duration,
    /// Contact kernel over all pairs.
    pub forces: Duration,
    /// Kicks, drift and prediction.
    pub integration: Duration,
}

/// The interface both engines implement.
pub trait Engine: Send {
    /// Which engine this is.
    fn kind(&self) -> EngineKind;
    /// The grain state (slots as the engine holds them).
    fn grains(&self) -> &Grains;
    /// Time step, gravity, simulated time, steps taken and stage timers.
    fn clock(&self) -> &Clock;
    /// The clock, for checkpoint restores.
    fn clock_mut(&mut self) -> &mut Clock;
    /// The time step.
    fn dt(&self) -> f64 {
        self.clock().dt
    }
    /// Simulated time.
    fn time(&self) -> f64 {
        self.clock().time
    }
    /// Steps taken.
    fn steps(&self) -> u64 {
        self.clock().steps
    }
    /// Sets the clock (checkpoint restore).
    fn set_clock(&mut self, time: f64, steps: u64) {
        let c = self.clock_mut();
        c.time = time;
        c.steps = steps;
    }
    /// One velocity-Verlet step.
    fn step(&mut self);
    /// Adds grains (at run time too) and returns their ids. They feel contacts from the next force
    /// evaluation on (the next step's first half kick still uses the forces of the last one).
    fn add_grains(&mut self, specs: &[GrainSpec]) -> Vec<GrainId>;
    /// Removes grains (free or fixed) and every contact history that involves them; unknown ids are ignored.
    /// Forces are not re-evaluated: the next step's first half kick still carries the removed grains'
    /// pushes, so a removal between steps acts at t + dt/2, and every other contact is left exactly as it was.
    fn remove_grains(&mut self, ids: &[GrainId]);
    /// Contact statistics of the last force evaluation. The deepest contacts are there after every step;
    /// the counts, the largest overlap and the force on fixed grains only after a step with
    /// [`Engine::set_counting`] on (the default).
    fn stats(&self) -> &ContactStats;
    /// Whether the next steps fill every field of [`Engine::stats`] (`true`, the default) or only the deepest
    /// contacts, which the overlap guard reads after every step (`false`). The driver counts only before the
    /// stages that read the counts (equilibrium, outputs, the end of a session): the counting is a tenth of
    /// the serial force loop on a static pile (docs/SPEED.md, "Session 10"). No trajectory depends on it.
    fn set_counting(&mut self, _on: bool) {}
    /// Touching contacts with their history, sorted by (i, j).
    fn contacts(&self) -> Vec<ContactRecord>;
    /// Replaces the contact history (checkpoint restore): the given pairs count as existing contacts. A
    /// record with `i > j` is read as oriented from `i` to `j`. Records naming a dead grain, a grain twice or
    /// two fixed grains are ignored, and so, at the next detection, are pairs beyond reach + skin; of
    /// duplicates the first counts. History values beyond the law set's layout are ignored, missing ones are
    /// zero.
    fn restore_contacts(&mut self, records: &[ContactRecord]);
    /// Replaces the grain state wholesale (checkpoint restore), keeping laws, dt and gravity. Forces are taken
    /// as given (they are a(t) for the next half kick); contact histories are kept by grain id for the grains
    /// still alive (call [`Engine::restore_contacts`] to replace them); the statistics are reset until the
    /// next step.
    fn restore_grains(&mut self, grains: Grains);
    /// Wall time per stage.
    fn stage_times(&self) -> StageTimes {
        self.clock().times
    }
    /// How many times detection has run.
    fn detections(&self) -> u64;
    /// Threads of the force loop (1: serial). Trajectories do not depend on it (bit for bit).
    fn threads(&self) -> usize {
        1
    }
    /// Uses `n` threads in the force loop (0 or 1: serial); the results stay bit-identical.
    fn set_threads(&mut self, _n: usize) {}
    /// Advances `n` steps.
    fn run(&mut self, n: u64) {
        for _ in 0..n {
            self.step();
        }
    }
}

static DEFAULT_THREADS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(1);

/// Threads of the force loop of engines built from now on (see [`set_default_threads`]); 1 unless set.
pub fn default_threads() -> usize {
    DEFAULT_THREADS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Sets the force-loop threads of every engine built from now on (0: all cores; 1: serial, the library
/// default). The force loop runs over blocks of slots, each summing its grains' forces in the serial loop's
/// order, and the integration stages over chunks of grains (`engine/blocks.rs`, `engine/step.rs`), so the
/// results are bit-identical whatever the count. An engine stepped inside a rayon task (the sweep's, which
/// already runs one task per core) stays serial.
pub fn set_default_threads(n: usize) {
    DEFAULT_THREADS.store(resolve_threads(n), std::sync::atomic::Ordering::Relaxed);
}

/// The thread count `n` means: `n`, or all cores for 0.
pub fn resolve_threads(n: usize) -> usize {
    if n == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        n
    }
}

/// Builds an engine of the given kind (the Rapier engine with the default [`Detection`]).
pub fn build(kind: EngineKind, precision: Precision, setup: Setup) -> Box<dyn Engine> {
    build_with(kind, precision, Detection::default(), setup)
}

/// Builds an engine of the given kind; `detection` says how the Rapier engine finds candidate pairs (the
/// native engine ignores it; `precision` is f64, the only one).
pub fn build_with(
    kind: EngineKind,
    precision: Precision,
    detection: Detection,
    setup: Setup,
) -> Box<dyn Engine> {
    let Precision::F64 = precision;
    match kind {
        EngineKind::Rapier => Box::new(rapier::RapierEngine::with_detection(setup, detection)),
        EngineKind::Native => Box::new(native::NativeEngine::new(setup)),
    }
}

/// `grains` with its id → slot map rebuilt if it does not match the slots (a state put together by hand).
fn consistent(mut grains: Grains) -> Grains {
    if !(0..grains.len()).all(|s| grains.slot(grains.id[s]) == Some(s)) {
        let issued = grains.ids_issued();
        grains.reindex(issued);
    }
    grains
}
