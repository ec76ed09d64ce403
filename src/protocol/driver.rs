//! The one loop that steps an engine: `run`, `bench`, the deposition (MODEL §5.1) and the discharge (§5.2)
//! all go through [`Driver::run`], each as a [`Protocol`] that fills in its own stages.
//!
//! Around every step the driver calls the same stages, in this order:
//! 1. **events** due at the current time ([`Protocol::events`]: the rain releases a row);
//! 2. the **periodic stage**, at the steps [`Protocol::due`] names:
//!    1. free grains below the removal line leave ([`Driver::removal`]; MODEL §5.1, §5.2);
//!    2. the equilibrium criteria (MODEL §5.3) are evaluated if [`Protocol::equilibrium`] asks;
//!    3. [`Protocol::check`] sees both and may end the run (clogged, emptied, a phase's time limit…);
//!    4. the progress display shows [`Protocol::status`];
//!    5. [`Protocol::checkpoint`] writes a checkpoint if one is due;
//! 3. **session limits**: a cancel request ([`Cancel`]) or the stop time or step ([`Until`]) pause the run;
//! 4. **one engine step**, after the frame recorder ([`Driver::frames`]) has seen the state if a frame is due;
//!    it counts the contacts into the statistics only if the periodic stage after it or the end of the
//!    session reads them ([`Engine::set_counting`]);
//! 5. the **finiteness check**: a step whose state holds a NaN or an infinity (the engine's step flags it,
//!    [`crate::engine::step::Clock::nonfinite`]) stops the run with [`Error::NonFinite`], naming the step, the
//!    time, the grain and the quantities, after writing the last good state to [`Driver::last_good`];
//! 6. the **overlap guard** ([`Guard`], [`super::overlap`]): the deepest contacts of the step are recorded
//!    ([`Protocol::max_overlap`]) and one beyond its limit stops the run with an error (MODEL §3.1, §5.1).
//!
//! The last good state: with [`Driver::last_good`] set, the driver keeps [`Protocol::capture`] of the state
//! before the session's first step and again every [`LAST_GOOD_EVERY`] steps (at stage 4, where a cancel
//! would write its checkpoint), so the one written is at most that many steps before the fault. A copy
//! every step would cost more than the check itself.
//!
//! A stage's order is part of the results: a run paused at stage 3 and resumed from its checkpoint repeats
//! nothing (the protocol's `due` skips a periodic stage already done) and continues bit for bit.
//!
//! A new tool (a sweep, a trade-off study) is one more [`Protocol`]; `app::bench` shows the smallest.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::config::EquilibriumConfig;
use super::equilibrium::{self, EquilibriumReport};
pub use super::overlap::{Guard, MaxOverlap};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::io::frames::SharedFrames;
use crate::progress::{Board, Progress, ProgressMode, Total};
use crate::state::GrainId;

/// A cancel request, shared by clones: set it from anywhere (a SIGINT handler, another thread) and the run
/// stops before its next step. `signal_hook::flag::register(SIGINT, cancel.flag())` wires Ctrl-C to it.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A request not yet made.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks every run holding a clone to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    /// Whether a stop was asked for.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
    /// The flag itself, for signal handlers.
    pub fn flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.0)
    }
}

impl From<Arc<AtomicBool>> for Cancel {
    /// A request set through `flag` (a sweep's, a signal handler's).
    fn from(flag: Arc<AtomicBool>) -> Self {
        Self(flag)
    }
}

/// The error of a cancelled run, [`Error::Interrupted`] (exit code 130): `what` stopped at the engine's step
/// and time; nothing kept (a protocol that writes a checkpoint says so with its own message).
pub fn cancelled(engine: &dyn Engine, what: &str) -> Error {
    Error::interrupted(
        format!(
            "{what} stopped at step {} (t = {:.4})",
            engine.steps(),
            engine.time()
        ),
        None,
    )
}

/// A free grain that fell below the removal line and left, with its centre at that moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fallen {
    /// Its id.
    pub id: GrainId,
    /// Centre x.
    pub x: f64,
}

/// What the periodic stage found before [`Protocol::check`].
#[derive(Clone, Debug, Default)]
pub struct Found {
    /// Grains removed below the line, in slot order.
    pub fallen: Vec<Fallen>,
    /// The equilibrium criteria, when [`Protocol::equilibrium`] asked for them.
    pub equilibrium: Option<EquilibriumReport>,
}

/// The protocol-specific side of a run: what happens at the driver's stages (module docs).
pub trait Protocol {
    /// What a finished run returns.
    type End;
    /// Stage 1, before every step: events due at the current time.
    fn events(&mut self, _engine: &mut dyn Engine) {}
    /// Whether the periodic stage runs at `steps` steps (before the step from there).
    fn due(&self, steps: u64) -> bool;
    /// Stage 2.2: the thresholds to evaluate the equilibrium criteria against now, if any.
    fn equilibrium(&self) -> Option<&EquilibriumConfig> {
        None
    }
    /// Stage 2.3: `Some` ends the run.
    fn check(&mut self, engine: &mut dyn Engine, found: Found) -> Result<Option<Self::End>>;
    /// Stage 2.4: one line for the progress display.
    fn status(&self, _engine: &dyn Engine) -> String {
        String::new()
    }
    /// Stage 2.4: units done and their total for the progress display (a deposition's rows); `None` counts the
    /// session's steps against the display's own total ([`bar`], [`spinner`]).
    fn position(&self, _engine: &dyn Engine) -> Option<(u64, Total)> {
        None
    }
    /// Stage 2.5: writes a checkpoint if one is due.
    fn checkpoint(&mut self, _engine: &dyn Engine) -> Result<()> {
        Ok(())
    }
    /// The run's state as a checkpoint, for the driver to keep as the last good state (module docs); `None`
    /// (the default) keeps none.
    fn capture(&self, _engine: &dyn Engine) -> Option<Checkpoint> {
        None
    }
    /// Stage 6: where the run's deepest contacts are recorded, if the protocol reports them.
    fn max_overlap(&mut self) -> Option<&mut MaxOverlap> {
        None
    }
}

/// When a session pauses (stage 3); the run can go on with another [`Driver::run`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Until {
    /// Pause once the clock is within dt/2 of this time.
    pub time: Option<f64>,
    /// Pause after this many steps (the engine's count).
    pub step: Option<u64>,
}

impl Until {
    /// Pause after `steps` steps (the engine's count).
    pub fn step(steps: u64) -> Self {
        Self {
            step: Some(steps),
            ..Self::default()
        }
    }

    fn reached(&self, e: &dyn Engine) -> bool {
        self.time.is_some_and(|u| e.time() >= u - 0.5 * e.dt())
            || self.step.is_some_and(|s| e.steps() >= s)
    }

    /// Whether [`Self::reached`] may hold after one more step (a step's rounding of t is within the half
    /// step of slack).
    fn reached_after_step(&self, e: &dyn Engine) -> bool {
        self.time.is_some_and(|u| e.time() + e.dt() >= u - e.dt())
            || self.step.is_some_and(|s| e.steps() + 1 >= s)
    }
}

/// How a session ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop<E> {
    /// The protocol ended the run.
    Finished(E),
    /// [`Until`] was reached.
    Paused,
    /// A [`Cancel`] request.
    Cancelled,
}

/// What one [`Driver::run`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Session<E> {
    /// Why it returned.
    pub stop: Stop<E>,
    /// Steps taken.
    pub steps: u64,
    /// Σ over the steps of the grains stepped (free and fixed): the numerator of particle-steps/s.
    pub particle_steps: u64,
    /// Wall time of the session.
    pub wall: Duration,
}

/// Steps an engine through the stages of the module docs.
#[derive(Debug, Default)]
pub struct Driver {
    /// Free grains whose centre is below this height leave at the periodic stage.
    pub removal: Option<f64>,
    /// The overlap guard.
    pub guard: Option<Guard>,
    /// Where a run stopped by a non-finite state writes its last good state (module docs); `None`: nowhere,
    /// and no copy of the state is kept.
    pub last_good: Option<PathBuf>,
    /// When to pause.
    pub until: Until,
    /// Stops the run before its next step once set.
    pub cancel: Cancel,
    /// Progress display ([`spinner`], [`bar`], [`rows`], or hidden).
    pub display: Option<Progress>,
    /// A frame series (`--frames`): shown the grains before every step, it takes a frame every T of simulated
    /// time ([`crate::io::frames`]).
    pub frames: Option<SharedFrames>,
}

impl Driver {
    /// Runs the stages until the protocol ends the run, [`Driver::until`] is reached or a cancel request.
    pub fn run<P: Protocol + ?Sized>(
        &self,
        engine: &mut dyn Engine,
        protocol: &mut P,
    ) -> Result<Session<P::End>> {
        let (wall, first) = (Instant::now(), engine.steps());
        let mut particle_steps = 0;
        let stop = self.stages(engine, protocol, &mut particle_steps);
        engine.set_counting(true);
        if let Some(d) = &self.display {
            d.finish();
        }
        Ok(Session {
            stop: stop?,
            steps: engine.steps() - first,
            particle_steps,
            wall: wall.elapsed(),
        })
    }

    /// The session's steps as a total: exact when [`Until::step`] bounds it, else unknown (the protocol ends
    /// the run).
    fn steps_total(&self, first: u64) -> Total {
        self.until
            .step
            .map_or(Total::Unknown, |s| Total::Exact(s.saturating_sub(first)))
    }

    /// The loop of the module docs.
    fn stages<P: Protocol + ?Sized>(
        &self,
        engine: &mut dyn Engine,
        protocol: &mut P,
        particle_steps: &mut u64,
    ) -> Result<Stop<P::End>> {
        let first = engine.steps();
        let (mut good, mut next_good) = (None, first);
        loop {
            // 1. Events at this time.
            protocol.events(engine);
            // 2. The periodic stage.
            if protocol.due(engine.steps()) {
                let found = Found {
                    fallen: self
                        .removal
                        .map_or_else(Vec::new, |y| remove_below(engine, y)),
                    equilibrium: protocol
                        .equilibrium()
                        .map(|c| equilibrium::of_engine(engine, c)),
                };
                if let Some(end) = protocol.check(engine, found)? {
                    return Ok(Stop::Finished(end));
                }
                if let Some(d) = &self.display {
                    let (done, total) = protocol
                        .position(engine)
                        .unwrap_or((engine.steps() - first, self.steps_total(first)));
                    let status = protocol.status(engine);
                    // A protocol without a status line still shows where the clock is.
                    let status = if status.is_empty() {
                        format!("t = {:.2}", engine.time())
                    } else {
                        status
                    };
                    d.set(done, total, &status);
                }
                protocol.checkpoint(engine)?;
            }
            // 3. Session limits.
            if self.cancel.is_cancelled() {
                return Ok(Stop::Cancelled);
            }
            if self.until.reached(engine) {
                return Ok(Stop::Paused);
            }
            // 4. One step (a frame first, when one is due).
            if let Some(frames) = &self.frames {
                frames
                    .lock()
                    .unwrap_or_else(|poisoned| poisoned.into_inner())
                    .observe(engine.grains(), engine.time(), engine.dt())?;
            }
            if self.last_good.is_some() && engine.steps() >= next_good {
                good = protocol.capture(engine).or(good);
                next_good = engine.steps() + LAST_GOOD_EVERY;
            }
            *particle_steps += engine.grains().len() as u64;
            // The step counts its contacts only if the periodic stage after it or the end of the session
            // reads them; the deepest contacts are always there for the guard (Engine::set_counting). `due`
            // depends on the step count and on what the periodic stage itself records, so asking it one step
            // ahead is exact.
            engine.set_counting(
                protocol.due(engine.steps() + 1)
                    || self.until.reached_after_step(engine)
                    || self.cancel.is_cancelled(),
            );
            engine.step();
            // 5. The finiteness check.
            if engine.clock().nonfinite {
                return Err(self.nonfinite(engine, good.as_ref()));
            }
            // 6. The overlap guard.
            if let Some(record) = protocol.max_overlap() {
                record.update(engine);
            }
            if let Some(guard) = &self.guard {
                guard.check(engine)?;
            }
        }
    }
}

/// Steps between two copies of the last good state (module docs).
pub const LAST_GOOD_EVERY: u64 = 1000;

impl Driver {
    /// The error of a step that left a NaN or an infinity: where, which grain and quantity, and the last good
    /// state, written to [`Driver::last_good`] if there is one.
    fn nonfinite(&self, engine: &dyn Engine, good: Option<&Checkpoint>) -> Error {
        let what = engine
            .grains()
            .nonfinite()
            .map_or_else(|| "a value".to_string(), |n| n.to_string());
        let (kept, checkpoint) = match (&self.last_good, good) {
            (Some(path), Some(cp)) => match cp.save(path) {
                Ok(()) => (
                    format!(
                        "the last good state (step {}, t = {:.4}) was written to {}",
                        cp.steps,
                        cp.time,
                        path.display()
                    ),
                    Some(path.clone()),
                ),
                Err(e) => (
                    format!("the last good state could not be written ({e})"),
                    None,
                ),
            },
            _ => ("no state was written".to_string(), None),
        };
        Error::NonFinite {
            message: format!(
                "non-finite state after step {} (t = {:.4}): {what}. The run stopped at once; {kept}. Causes: \
                 a value or a stiffness so large that f64 overflows (a load, a velocity, laws.normal.k_n), or a \
                 scene beyond what the laws can step (a dt near a stability bound in a dense packing, overlaps \
                 far beyond the grains' sizes); the quantities above say where to look",
                engine.steps(),
                engine.time(),
            ),
            checkpoint,
        }
    }
}

/// Removes the free grains whose centre is below `y` and returns them.
fn remove_below(engine: &mut dyn Engine, y: f64) -> Vec<Fallen> {
    let g = engine.grains();
    let fallen: Vec<Fallen> = (0..g.n_free)
        .filter(|&i| g.y[i] < y)
        .map(|i| Fallen {
            id: g.id[i],
            x: g.x[i],
        })
        .collect();
    if !fallen.is_empty() {
        let ids: Vec<GrainId> = fallen.iter().map(|f| f.id).collect();
        engine.remove_grains(&ids);
    }
    fallen
}

/// A display of unknown length (a discharge, which ends when it clogs or empties), labelled `label`, its
/// bar a line of `board` if given; `None` when `mode` shows nothing.
pub fn spinner(
    mode: impl Into<ProgressMode>,
    board: Option<&Board>,
    label: &str,
) -> Option<Progress> {
    shown(Progress::on_board(
        board,
        mode.into(),
        label,
        "steps",
        Total::Unknown,
    ))
}

/// A display of `steps` steps (a run of known duration).
pub fn bar(mode: impl Into<ProgressMode>, steps: u64) -> Option<Progress> {
    shown(Progress::with_total(
        mode.into(),
        "run",
        "steps",
        Total::Exact(steps),
    ))
}

/// A display of rows against an estimate (a deposition; the protocol reports the position).
pub fn rows(mode: impl Into<ProgressMode>, label: &str, expected: u64) -> Option<Progress> {
    shown(Progress::with_total(
        mode.into(),
        label,
        "rows",
        Total::About(expected),
    ))
}

fn shown(p: Progress) -> Option<Progress> {
    p.is_shown().then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::bench::bench_scenario;
    use crate::engine::{build, EngineKind, Precision};

    /// At every periodic stage, the statistics must be those of a twin engine that counts at every step.
    struct Twin {
        every: u64,
        twin: Box<dyn Engine>,
        checked: u64,
        touching: usize,
    }

    impl Twin {
        fn compare(&mut self, engine: &dyn Engine) {
            self.twin.run(engine.steps() - self.twin.steps());
            assert_eq!(engine.stats(), self.twin.stats(), "step {}", engine.steps());
            self.touching = self.touching.max(engine.stats().contacts);
        }
    }

    impl Protocol for Twin {
        type End = ();

        fn due(&self, s: u64) -> bool {
            s % self.every == 0
        }

        fn check(&mut self, engine: &mut dyn Engine, _: Found) -> Result<Option<()>> {
            self.compare(engine);
            self.checked += 1;
            Ok(None)
        }
    }

    /// The driver counts the contacts only on the steps whose statistics a stage reads: there they are
    /// complete (the periodic stage, the end of a session), on both engines, serial and with the block
    /// loop; the trajectory is the twin's.
    #[test]
    fn the_counts_are_complete_wherever_a_stage_reads_them() {
        let s = bench_scenario(120).unwrap();
        for (kind, threads) in [
            (EngineKind::Native, 1),
            (EngineKind::Native, 2),
            (EngineKind::Rapier, 1),
        ] {
            let mut e = build(kind, Precision::F64, s.prepare().unwrap().setup);
            let mut twin = build(kind, Precision::F64, s.prepare().unwrap().setup);
            e.set_threads(threads);
            twin.set_threads(threads);
            let mut p = Twin {
                every: 7,
                twin,
                checked: 0,
                touching: 0,
            };
            let session = Driver {
                until: Until::step(1500),
                ..Driver::default()
            }
            .run(e.as_mut(), &mut p)
            .unwrap();
            assert_eq!(session.stop, Stop::Paused);
            assert_eq!(p.checked, 1500 / 7 + 1, "steps 0, 7, …, 1498");
            assert!(
                p.touching > 50,
                "{kind}, {threads} threads: a pile, not a lattice in flight"
            );
            // The session's end reads them too.
            p.compare(e.as_ref());
            assert_eq!(e.grains().state_hash(), p.twin.grains().state_hash());
        }
    }

    /// A step without counting keeps the deepest contacts (the guard's statistic) and leaves the counts at
    /// zero, serial and with the block loop; the trajectory does not change.
    #[test]
    fn without_counting_only_the_deepest_contacts_are_kept() {
        let s = bench_scenario(120).unwrap();
        for (kind, threads) in [
            (EngineKind::Native, 1),
            (EngineKind::Native, 2),
            (EngineKind::Rapier, 1),
            (EngineKind::Rapier, 2),
        ] {
            let mut lean = build(kind, Precision::F64, s.prepare().unwrap().setup);
            let mut full = build(kind, Precision::F64, s.prepare().unwrap().setup);
            lean.set_threads(threads);
            full.set_threads(threads);
            lean.set_counting(false);
            for _ in 0..1500 {
                lean.step();
                full.step();
                let (l, f) = (lean.stats(), full.stats());
                assert_eq!(l.deepest_free, f.deepest_free);
                assert_eq!(l.deepest_fixed, f.deepest_fixed);
                assert_eq!((l.contacts, l.sliding, l.max_overlap), (0, 0, 0.0));
                assert_eq!(l.force_on_fixed, [0.0; 2]);
            }
            assert!(full.stats().contacts > 50);
            assert!(full.stats().deepest_free.fraction > 0.0);
            assert_eq!(lean.grains().state_hash(), full.grains().state_hash());
        }
    }
}
