//! `granpile bench`: particle-steps per second of each engine on the benchmark heap.
//!
//! The heap is scenarios/bench-heap.json, the pile of the LAMMPS reference inputs: 50 × 40 grains on a lattice
//! of spacing 1.2 falling into a container (a substrate of length 60 between two walls), rescaled for another
//! grain count: the reference depth of 40 rows (fewer only below 40 grains) and as many columns as needed, the
//! substrate as wide as the lattice and the walls as high. The depth is held so that every size settles into
//! the same pile — the same pressure at the base and contacts per grain, only wider — which is what a scaling
//! measurement must compare (a square lattice of 10⁵ grains would be 340 d deep: 280 grains pressing on the
//! base, overlaps of 0.3 d at k_n = 1000, not the same physics). Per engine: build, let the lattice fall and settle for the warm-up steps (default 10 000
//! steps of dt = 2e-3 = 20 time units, the deposition time of the LAMMPS reference in
//! shared/anchors/lammps), removing grains that escape below the substrate (`remove_below`), then time
//! `repeats` consecutive blocks of `steps` steps on the dense pile. The rate is (free + fixed grains) × steps /
//! wall time of a block; the reported rate is the median over blocks, with the stage split of that block.

use std::convert::Infallible;
use std::fmt;

use serde::Serialize;

use crate::app::memory;
use crate::app::run::{StageSeconds, REMOVAL_CHECK_EVERY};
use crate::engine::{self, Engine, EngineKind, Precision};
use crate::error::{Error, Result};
use crate::protocol::driver::{Driver, Found, Guard, Protocol, Until};
use crate::scenario::{GrainSet, Scenario, BENCH_SCENARIO, MAX_GRAINS};

/// What to benchmark.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchOptions {
    /// Engines, in order.
    pub engines: Vec<EngineKind>,
    /// Approximate number of free grains (the lattice is rounded up to whole rows).
    pub grains: usize,
    /// Timed steps per block.
    pub steps: u64,
    /// Timed blocks; the median is reported.
    pub repeats: usize,
    /// Untimed steps before the first block.
    pub warmup: u64,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            engines: vec![EngineKind::Native, EngineKind::Rapier],
            grains: 2000,
            steps: 1000,
            repeats: 3,
            warmup: 10_000,
        }
    }
}

/// One engine's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EngineBench {
    /// The engine.
    pub engine: EngineKind,
    /// Its kernel precision.
    pub precision: Precision,
    /// Median over blocks of (free + fixed grains) × steps / wall time.
    pub particle_steps_per_s: f64,
    /// The heap at the end: grains, contacts, memory, state hash.
    #[serde(flatten)]
    pub heap: HeapEnd,
    /// Timed steps per block.
    pub steps: u64,
    /// Timed blocks.
    pub repeats: usize,
    /// Untimed warm-up steps.
    pub warmup_steps: u64,
    /// Time step.
    pub dt: f64,
    /// Rate of every block, in order.
    pub samples: Vec<f64>,
    /// Stage split of the median block, seconds.
    pub stages_s: StageSeconds,
}

/// A benchmark heap at the end of its timed blocks, as both `bench` reports give it (flattened into their
/// JSON objects).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HeapEnd {
    /// Grains stepped, free and fixed.
    pub grains: usize,
    /// Free grains.
    pub free_grains: usize,
    /// Contacts at the end.
    pub contacts: usize,
    /// Of those, sliding (at the Coulomb cap): how far the heap still is from rest, which the kernel's cost
    /// follows (the capped branches), so that rates of different heaps can be compared.
    pub sliding: usize,
    /// Of those, at the rolling cap.
    pub rolling_at_cap: usize,
    /// Resident memory the process grew by while the engine was built and warmed up, bytes
    /// ([`crate::app::memory`]); `None` where the system does not say.
    pub memory_bytes: Option<u64>,
    /// `memory_bytes` per grain, free and fixed.
    pub bytes_per_grain: Option<f64>,
    /// [`Grains::state_hash`](crate::state::Grains::state_hash) at the end: the same for every thread count
    /// (the determinism check of a parallel run).
    pub state_hash: String,
}

impl HeapEnd {
    /// Engine `e` as it is now; `memory_bytes` as measured when it was built ([`memory::grown_by`]).
    pub(crate) fn of(e: &dyn Engine, memory_bytes: Option<u64>) -> Self {
        let (g, stats) = (e.grains(), e.stats());
        Self {
            grains: g.len(),
            free_grains: g.n_free,
            contacts: stats.contacts,
            sliding: stats.sliding,
            rolling_at_cap: stats.rolling_at_cap,
            memory_bytes,
            bytes_per_grain: memory::per_grain(memory_bytes, g.len()),
            state_hash: g.state_hash_hex(),
        }
    }
}

/// Refuses timed blocks of no steps or no blocks at all, naming the flag.
pub(crate) fn check_blocks(steps: u64, repeats: usize) -> Result<()> {
    if steps == 0 {
        return Err(Error::input("--steps", "must be at least 1"));
    }
    if repeats == 0 {
        return Err(Error::input("--repeats", "must be at least 1"));
    }
    Ok(())
}

/// `bench --json` output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchReport {
    /// One entry per engine.
    pub engines: Vec<EngineBench>,
}

/// Rows of the reference heap (bench-heap.json), the depth kept at every grain count.
const REFERENCE_ROWS: usize = 40;

/// The benchmark heap with about `grains` free grains: the reference heap, as deep, wider or narrower.
pub fn bench_scenario(grains: usize) -> Result<Scenario> {
    if grains == 0 || grains > MAX_GRAINS {
        return Err(Error::input(
            "--grains",
            format!("must be in 1..={MAX_GRAINS}, got {grains}"),
        ));
    }
    let mut s = Scenario::from_json_str(BENCH_SCENARIO)?.into_spec();
    let GrainSet::Lattice(lattice) = &mut s.grains else {
        unreachable!("bench-heap.json is a lattice");
    };
    if grains != lattice.columns * lattice.rows {
        let columns = grains.div_ceil(REFERENCE_ROWS);
        lattice.columns = columns;
        lattice.rows = grains.div_ceil(columns);
        lattice.origin[0] = -0.5 * (columns - 1) as f64 * lattice.spacing;
        let width = columns as f64 * lattice.spacing;
        let top = lattice.origin[1] + lattice.rows as f64 * lattice.spacing;
        if let Some(sub) = &mut s.substrate {
            // A whole number of substrate disks at least as wide as the lattice, walls as high as it.
            let disks = (width / sub.diameter - 1e-9).ceil().max(1.0);
            sub.length = disks * sub.diameter;
            if let Some(w) = &mut sub.walls {
                w.height = top;
            }
        }
    }
    Scenario::new(s)
}

pub(crate) fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The bench's side of the driver's stages: nothing but the removal of escaping grains, every
/// [`REMOVAL_CHECK_EVERY`] steps and at `last` (`None`: no periodic stage at all, the timed blocks).
pub(crate) struct Heap {
    pub(crate) last: Option<u64>,
}

impl Protocol for Heap {
    type End = Infallible;

    fn due(&self, s: u64) -> bool {
        self.last
            .is_some_and(|last| s != 0 && (s % REMOVAL_CHECK_EVERY == 0 || s == last))
    }

    fn check(&mut self, _: &mut dyn Engine, _: Found) -> Result<Option<Infallible>> {
        Ok(None)
    }
}

/// Times one block of `steps` steps of `e`: (particle-steps per second, stage split in seconds).
pub(crate) fn time_block(
    e: &mut dyn Engine,
    guard: &Option<Guard>,
    steps: u64,
) -> Result<(f64, StageSeconds)> {
    let before = StageSeconds::of(&e.stage_times());
    let block = Driver {
        guard: guard.clone(),
        until: Until::step(e.steps() + steps),
        ..Driver::default()
    }
    .run(e, &mut Heap { last: None })?;
    let wall = block.wall.as_secs_f64();
    let rate = if wall > 0.0 {
        block.particle_steps as f64 / wall
    } else {
        f64::INFINITY
    };
    Ok((rate, StageSeconds::of(&e.stage_times()).since(&before)))
}

/// Builds `kind` on `scenario` and lets the lattice fall and settle for `warmup` steps, removing grains
/// that spill past the substrate (the timed blocks remove none, so that every block steps a fixed set of
/// grains): the engine and the overlap guard of its timed blocks. `threads`: the force loop's, if not the
/// default ([`engine::default_threads`]).
pub(crate) fn settled_heap(
    scenario: &Scenario,
    kind: EngineKind,
    precision: Precision,
    warmup: u64,
    threads: Option<usize>,
) -> Result<(Box<dyn Engine>, Option<Guard>)> {
    let s = scenario.clone().edit(|s| {
        s.engine = kind;
        s.precision = precision;
    })?;
    let prepared = s.prepare()?;
    let mut e = engine::build(kind, precision, prepared.setup);
    if let Some(n) = threads {
        e.set_threads(n);
    }
    let guard = Some(Guard {
        limits: s.overlap_guard,
        field: "overlap_guard".into(),
        k_n: s.laws.normal.k_n,
    });
    Driver {
        removal: s.remove_below,
        guard: guard.clone(),
        until: Until::step(warmup),
        ..Driver::default()
    }
    .run(e.as_mut(), &mut Heap { last: Some(warmup) })?;
    Ok((e, guard))
}

/// Benchmarks one engine on `scenario`.
pub fn bench_engine(
    scenario: &Scenario,
    kind: EngineKind,
    precision: Precision,
    opts: &BenchOptions,
) -> Result<EngineBench> {
    let ((mut e, guard), memory_bytes) =
        memory::grown_by(|| settled_heap(scenario, kind, precision, opts.warmup, None))?;
    let mut samples = Vec::with_capacity(opts.repeats);
    let mut stages = Vec::with_capacity(opts.repeats);
    for _ in 0..opts.repeats {
        let (rate, split) = time_block(e.as_mut(), &guard, opts.steps)?;
        samples.push(rate);
        stages.push(split);
    }
    let rate = median(&samples);
    let at = samples.iter().position(|&x| x == rate).unwrap_or_else(|| {
        // Even count: the block nearest the median.
        let mut best = 0;
        for (k, x) in samples.iter().enumerate() {
            if (x - rate).abs() < (samples[best] - rate).abs() {
                best = k;
            }
        }
        best
    });
    Ok(EngineBench {
        engine: kind,
        precision,
        particle_steps_per_s: rate,
        heap: HeapEnd::of(e.as_ref(), memory_bytes),
        steps: opts.steps,
        repeats: opts.repeats,
        warmup_steps: opts.warmup,
        dt: e.dt(),
        samples,
        stages_s: stages[at],
    })
}

/// Runs the benchmark for every engine asked for.
pub fn bench(opts: &BenchOptions) -> Result<BenchReport> {
    check_blocks(opts.steps, opts.repeats)?;
    let scenario = bench_scenario(opts.grains)?;
    let mut engines = Vec::new();
    for &kind in &opts.engines {
        engines.push(bench_engine(&scenario, kind, Precision::F64, opts)?);
    }
    Ok(BenchReport { engines })
}

impl fmt::Display for BenchReport {
    /// A table: one line per engine with its rate and stage split.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<8} {:<9} {:>7} {:>7} {:>7} {:>18} {:>10} {:>10} {:>12} {:>8}",
            "engine",
            "precision",
            "grains",
            "free",
            "steps",
            "particle-steps/s",
            "detection",
            "forces",
            "integration",
            "B/grain"
        )?;
        for e in &self.engines {
            let s = e.stages_s;
            let total = (s.detection + s.forces + s.integration).max(f64::MIN_POSITIVE);
            let pct = |x: f64| format!("{:.0}%", 100.0 * x / total);
            writeln!(
                f,
                "{:<8} {:<9} {:>7} {:>7} {:>7} {:>18.4e} {:>10} {:>10} {:>12} {:>8}",
                e.engine.to_string(),
                e.precision.to_string(),
                e.heap.grains,
                e.heap.free_grains,
                e.steps,
                e.particle_steps_per_s,
                pct(s.detection),
                pct(s.forces),
                pct(s.integration),
                memory::table_cell(e.heap.bytes_per_grain)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_heap_is_the_scenario_file() {
        let s = bench_scenario(2000).unwrap();
        assert_eq!(s, Scenario::from_json_str(BENCH_SCENARIO).unwrap());
        let g = s.build_grains().unwrap();
        assert_eq!(g.n_free, 2000);
        // 600 substrate disks and two walls of 49 disks (height 49 = 1 + 40 × 1.2).
        assert_eq!(g.len(), 2000 + 600 + 2 * 49);
    }

    #[test]
    fn rescaled_heap_covers_the_count_and_sits_on_the_substrate() {
        for n in [1, 7, 50, 333, 5000] {
            let s = bench_scenario(n).unwrap();
            let g = s.build_grains().unwrap();
            let GrainSet::Lattice(l) = &s.grains else {
                unreachable!()
            };
            assert!(g.n_free >= n && g.n_free < n + l.columns, "{n}");
            let half = 0.5 * s.substrate.unwrap().length;
            let xmax = (0..g.n_free).map(|i| g.x[i].abs()).fold(0.0, f64::max);
            assert!(xmax <= half, "{n}: {xmax} > {half}");
        }
        assert!(bench_scenario(0).is_err());
    }

    #[test]
    fn rescaled_heap_keeps_the_reference_depth() {
        for n in [1000, 30_000, 100_000] {
            let s = bench_scenario(n).unwrap();
            let GrainSet::Lattice(l) = &s.grains else {
                unreachable!()
            };
            assert_eq!(l.rows, REFERENCE_ROWS, "{n}");
            assert_eq!(l.columns, n / REFERENCE_ROWS, "{n}");
        }
    }

    #[test]
    fn median_of_odd_and_even() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
