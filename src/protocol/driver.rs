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
//! 4. **one engine step**;
//! 5. the **overlap guard** ([`Guard`]): the deepest contacts of the step are recorded
//!    ([`Protocol::max_overlap`]) and one beyond its limit stops the run with an error (MODEL §4).
//!
//! A stage's order is part of the results: a run paused at stage 3 and resumed from its checkpoint repeats
//! nothing (the protocol's `due` skips a periodic stage already done) and continues bit for bit.
//!
//! A new tool (a sweep, a trade-off study) is one more [`Protocol`]; `app::bench` shows the smallest.

use std::fmt;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::config::EquilibriumConfig;
use super::equilibrium::{self, EquilibriumReport};
use crate::engine::{DeepestContact, Engine, OverlapGuard};
use crate::error::{Error, Result};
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

/// The error of a cancelled run (one place, so that the command line can give it its own exit code).
pub fn cancelled(engine: &dyn Engine, what: &str) -> Error {
    Error::input(
        "cancelled",
        format!(
            "{what} stopped on request at step {} (t = {:.4})",
            engine.steps(),
            engine.time()
        ),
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
    /// Stage 2.5: writes a checkpoint if one is due.
    fn checkpoint(&mut self, _engine: &dyn Engine) -> Result<()> {
        Ok(())
    }
    /// Stage 5: where the run's deepest contacts are recorded, if the protocol reports them.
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
    fn reached(&self, e: &dyn Engine) -> bool {
        self.time.is_some_and(|u| e.time() >= u - 0.5 * e.dt())
            || self.step.is_some_and(|s| e.steps() >= s)
    }
}

/// The overlap guard of a run: the limits, the scenario field that sets them (named in the error) and k_n
/// (for the impact speed the error quotes).
#[derive(Clone, Debug, PartialEq)]
pub struct Guard {
    /// The limits.
    pub limits: OverlapGuard,
    /// Dotted path of the field, e.g. `deposition.overlap_guard`.
    pub field: String,
    /// Normal stiffness of the laws.
    pub k_n: f64,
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
    /// When to pause.
    pub until: Until,
    /// Stops the run before its next step once set.
    pub cancel: Cancel,
    /// Progress display ([`spinner`], [`bar`], or hidden).
    pub display: Option<ProgressBar>,
}

impl Driver {
    /// Runs the stages until the protocol ends the run, [`Driver::until`] is reached or a cancel request.
    pub fn run<P: Protocol + ?Sized>(
        &self,
        engine: &mut dyn Engine,
        protocol: &mut P,
    ) -> Result<Session<P::End>> {
        let start = (Instant::now(), engine.steps());
        let mut particle_steps = 0;
        let stop = loop {
            // 1. Events at this time.
            protocol.events(engine);
            // 2. The periodic stage.
            if protocol.due(engine.steps()) {
                let fallen = self
                    .removal
                    .map_or_else(Vec::new, |y| remove_below(engine, y));
                let equilibrium = protocol
                    .equilibrium()
                    .map(|cfg| equilibrium::of_engine(engine, cfg));
                if let Some(end) = protocol.check(
                    engine,
                    Found {
                        fallen,
                        equilibrium,
                    },
                )? {
                    break Stop::Finished(end);
                }
                if let Some(d) = &self.display {
                    d.set_position(engine.steps() - start.1);
                    d.set_message(protocol.status(engine));
                }
                protocol.checkpoint(engine)?;
            }
            // 3. Session limits.
            if self.cancel.is_cancelled() {
                break Stop::Cancelled;
            }
            if self.until.reached(engine) {
                break Stop::Paused;
            }
            // 4. One step.
            particle_steps += engine.grains().len() as u64;
            engine.step();
            // 5. The overlap guard.
            let stats = engine.stats();
            if let Some(record) = protocol.max_overlap() {
                record.update(&stats.deepest_free, &stats.deepest_fixed, engine);
            }
            if let Some(guard) = &self.guard {
                guard.check(engine)?;
            }
        };
        if let Some(d) = &self.display {
            d.finish_and_clear();
        }
        Ok(Session {
            stop,
            steps: engine.steps() - start.1,
            particle_steps,
            wall: start.0.elapsed(),
        })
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

/// One deep contact of a run and when it happened.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeepContact {
    /// δ (d).
    pub overlap: f64,
    /// δ / min(R_i, R_j).
    pub fraction: f64,
    /// The two grains' ids.
    pub grains: [GrainId; 2],
    /// Step count after the step where it was deepest.
    pub step: u64,
    /// Simulated time then.
    pub time: f64,
}

/// The deepest contacts of a run relative to the smaller radius (the statistic the guard limits), reported as
/// `max_overlap`: between two free grains, and of a free grain on a fixed one (the substrate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaxOverlap {
    /// Between two free grains.
    pub free: Option<DeepContact>,
    /// A free grain on a fixed one.
    pub fixed: Option<DeepContact>,
}

impl MaxOverlap {
    fn update(&mut self, free: &DeepestContact, fixed: &DeepestContact, e: &dyn Engine) {
        for (kept, now) in [(&mut self.free, free), (&mut self.fixed, fixed)] {
            if now.fraction > kept.map_or(0.0, |k| k.fraction) {
                *kept = Some(DeepContact {
                    overlap: now.overlap,
                    fraction: now.fraction,
                    grains: [now.i, now.j],
                    step: e.steps(),
                    time: e.time(),
                });
            }
        }
    }
}

impl fmt::Display for MaxOverlap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut one = |name: &str, c: &Option<DeepContact>| match c {
            Some(c) => write!(
                f,
                "{name} {:.3} d = {:.2} of the smaller radius (grains {} and {}, t = {:.2})",
                c.overlap, c.fraction, c.grains[0], c.grains[1], c.time
            ),
            None => write!(f, "{name} none"),
        };
        one("deepest contact between grains", &self.free)?;
        one("; on the substrate", &self.fixed)
    }
}

impl Guard {
    /// Stops the run on a contact of the last step deeper than its limit that is still closing. A pair
    /// placed overlapping (a rain row released into the pile) is pushed apart from its first step: it is
    /// recorded in `max_overlap` but not stopped, an impact is stopped while it digs in.
    fn check(&self, e: &dyn Engine) -> Result<()> {
        let s = e.stats();
        for (c, kind, limit) in [
            (s.deepest_free, "free", self.limits.free),
            (s.deepest_fixed, "fixed", self.limits.fixed),
        ] {
            if c.fraction > limit {
                if let Some(v_n) = normal_velocity(e, &c).filter(|&v| v < 0.0) {
                    return Err(self.error(e, c, kind, limit, v_n));
                }
            }
        }
        Ok(())
    }

    /// The error of a contact beyond its limit: when, which grains, how deep, how fast, and the fixes.
    fn error(&self, e: &dyn Engine, c: DeepestContact, kind: &str, limit: f64, v_n: f64) -> Error {
        let g = e.grains();
        // The spring's energy: a lower bound of the speed at first touch (the dashpot only took more).
        let m_eff = match (g.slot(c.i), g.slot(c.j)) {
            (Some(a), Some(b)) => g.effective_mass(a, b),
            _ => f64::NAN,
        };
        let v0 = (v_n * v_n + self.k_n * c.overlap * c.overlap / m_eff).sqrt();
        let pair = if kind == "free" {
            "grains"
        } else {
            "free grain and fixed grain"
        };
        Error::input(
            format!("{}.{kind}", self.field),
            format!(
                "at step {} (t = {:.4}) {pair} {} and {} overlap by {:.3} d = {:.2} of the smaller radius, beyond \
                 the limit {limit}, and still close at {:.2} √(gd) (an impact at ≳ {v0:.1} √(gd) with k_n = {}). \
                 The linear contact law is silently wrong that deep (restitution, contact network). For scale: the \
                 study's rain, released at height L, lands at up to √(2gL) (14 √(gd) at L = 100, 20 at L = 200) \
                 and its deepest contacts reach about 0.85 (between grains) and 3 (on the substrate) at L = 200 \
                 with k_n = 1000. Fixes: a stiffer contact (laws.normal.k_n; δ ∝ 1/√k_n, and the default dt \
                 follows; a smaller dt alone does not help), slower impacts (a lower release height), or, if this \
                 depth is acceptable, a higher {}.{kind} (now {limit})",
                e.steps(),
                e.time(),
                c.i,
                c.j,
                c.overlap,
                c.fraction,
                -v_n,
                self.k_n,
                self.field
            ),
        )
    }
}

/// (v_j − v_i)·n of a contact, n from i to j (negative while closing); `None` if a grain is gone.
fn normal_velocity(e: &dyn Engine, c: &DeepestContact) -> Option<f64> {
    let g = e.grains();
    let (a, b) = (g.slot(c.i)?, g.slot(c.j)?);
    let (dx, dy) = (g.x[b] - g.x[a], g.y[b] - g.y[a]);
    Some(((g.vx[b] - g.vx[a]) * dx + (g.vy[b] - g.vy[a]) * dy) / (dx * dx + dy * dy).sqrt())
}

/// A spinner on stderr with a message, hidden unless asked for and stderr is a terminal.
pub fn spinner(show: bool, prefix: &str) -> Option<ProgressBar> {
    if !(show && std::io::stderr().is_terminal()) {
        return None;
    }
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} {prefix} [{elapsed_precise}] {msg}")
            .expect("valid template"),
    );
    bar.set_prefix(prefix.to_string());
    bar.enable_steady_tick(Duration::from_millis(250));
    Some(bar)
}

/// A bar of `steps` steps on stderr, hidden unless asked for and stderr is a terminal.
pub fn bar(show: bool, steps: u64) -> Option<ProgressBar> {
    if !(show && std::io::stderr().is_terminal()) {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(steps), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {wide_bar} {human_pos}/{human_len} steps (eta {eta})",
    ) {
        bar.set_style(style);
    }
    Some(bar)
}
