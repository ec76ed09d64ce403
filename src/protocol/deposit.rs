//! Deposition by a dense rain (MODEL §5.1), then relaxation to mechanical equilibrium (§5.3).
//!
//! ## The stages (see [`super::driver`])
//! 1. **Events** (rain phase), when the clock reaches the next release time (rows every
//!    [`DepositionConfig::row_interval`], the first at t = 0): the pile is counted ([`pile_grains`]); if the
//!    count is stationary the rain stops and relaxation begins, else a new row is released.
//! 2. **Every `equilibrium.check_every` steps**: free grains below y = −removal_depth are removed; during
//!    relaxation the equilibrium criteria are checked; the phase's time limit is checked; an intermediate
//!    checkpoint is written if one is due.
//! 3. One engine step, then the overlap guard (`deposition.overlap_guard`): the deepest contacts are recorded
//!    in the report's `max_overlap`.
//!
//! A run paused before step 3 and resumed from its checkpoint does not repeat the events (the release time
//! has moved on, the last check's step is recorded) and continues bit for bit as if it had never stopped.
//!
//! ## Choices (MODEL §5.1 leaves them open; each is a config field where it has a value)
//! - A rain row: diameters uniform in [d_min, d_max] drawn one by one while adding the next brings the sum of
//!   diameters closer to filling × L (so the sum is within d_max/2 of it); the free length
//!   L − Σd is split into N + 1 gaps by N sorted uniform cuts, which places the grains uniformly at random
//!   among the non-overlapping arrangements in [−L/2, L/2]. Grains start at rest with their centres on the
//!   release line y = release_height (default L).
//! - Uniform numbers are `(next_u64 >> 11) · 2⁻⁵³` from `ChaCha8Rng::seed_from_u64(seed)`, a documented
//!   mapping that does not depend on `rand`'s distribution code.
//! - Grains in the pile: free grains connected to the substrate through touching contacts (see
//!   [`pile_grains`]), counted just before each row release. The pile is stationary when
//!   |N_k − N_{k−n}| < tolerance · N_k with n = `stationary_rows`. Under the dense rain the count fluctuates
//!   by some 10–20% from row to row (impacts knock grains off the contact network for a moment), so for
//!   small piles (N < 100, where 1% is less than one grain) the rule asks for N_k = N_{k−n} exactly and the
//!   rain stops at a random row of the steady state; the growth phase never satisfies it. The counts are
//!   in the report (`pile_counts`).
//! - Free grains below y = −removal_depth (1 d) leave the system.
//! - The rain lands at up to √(2 g release_height); its deepest contacts grow with it (the report's
//!   `max_overlap`; at k_n = 1000 and L = 200, 0.91 of the smaller radius between grains and 3 substrate
//!   radii on the substrate). The guard's defaults leave the study's grid alone
//!   ([`crate::engine::OverlapGuard`]).

use std::fmt;
use std::path::PathBuf;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use granpile_hooks::ContactLaws;

use super::config::{DepositionConfig, GRAVITY};
use super::driver::{self, Driver, Found, Guard, MaxOverlap, Protocol, Stop, Until};
use super::equilibrium::{self, EquilibriumReport};
use super::measure::{height_at_centre, pile_grains, surface_angle, SurfaceAngle};
use super::{DepositionScenario, ProtocolOptions};
use crate::engine::EngineSettings;
use crate::engine::{Engine, EngineKind, Precision};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::progress::Total;
use crate::state::{mass_for_diameter, GrainSpec, Grains};

/// A uniform number in [0, 1) from the top 53 bits of one 64-bit draw.
pub fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The substrate (MODEL §2): L/d_s fixed disks of diameter d_s, touching, centres on y = 0 at
/// x_k = (k − (n − 1)/2) d_s, so their surfaces span [−L/2, L/2] and the layout is exactly symmetric.
pub fn substrate(cfg: &DepositionConfig) -> Vec<GrainSpec> {
    let n = cfg.substrate_count();
    let ds = cfg.substrate_diameter;
    (0..n)
        .map(|k| {
            let x = (k as f64 - (n as f64 - 1.0) / 2.0) * ds;
            GrainSpec::at_rest([x, 0.0], 0.5 * ds, 0.0, true)
        })
        .collect()
}

/// One row of the rain (see the module docs for the rule).
pub fn rain_row(cfg: &DepositionConfig, rng: &mut ChaCha8Rng) -> Vec<GrainSpec> {
    let target = cfg.filling * cfg.length;
    let mut diameters = Vec::new();
    let mut sum = 0.0;
    loop {
        let d = cfg.d_min + (cfg.d_max - cfg.d_min) * uniform(rng);
        if (sum + d - target).abs() < (sum - target).abs() {
            diameters.push(d);
            sum += d;
        } else {
            break;
        }
    }
    let free = cfg.length - sum;
    let mut cuts: Vec<f64> = diameters.iter().map(|_| free * uniform(rng)).collect();
    cuts.sort_by(f64::total_cmp);
    let y = cfg.release_height();
    let mut left = -0.5 * cfg.length;
    diameters
        .iter()
        .zip(&cuts)
        .map(|(&d, &cut)| {
            // Grain k sits after k grains and the gap up to its cut: x = −L/2 + cut_k + Σ_{j<k} d_j + d_k/2.
            let x = left + cut + 0.5 * d;
            left += d;
            GrainSpec::at_rest([x, y], 0.5 * d, mass_for_diameter(d, cfg.d_max), false)
        })
        .collect()
}

/// About how many rows a deposition releases, for its progress display (shown as `≈`): the rows that grow
/// the pile to its steady size, L / (2 filling d_max) (at the defaults one row per 1.05 d of substrate: the
/// steady heap holds about L² tan θ / 4 of area and most of a late row bounces off), then the
/// `stationary_rows` over which the count must stay steady. Within 20% of the piles measured at L = 12–50
/// (27–63 rows); the rain ends when the count is stationary, not at this number.
pub fn expected_rows(cfg: &DepositionConfig) -> u64 {
    let fill = 0.5 * cfg.length / (cfg.filling * cfg.d_max);
    cfg.stationary_rows as u64 + fill.ceil().max(1.0) as u64
}

/// Phase of a deposition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Rows are being released.
    Rain,
    /// The rain has stopped; waiting for equilibrium.
    Relax,
    /// Finished.
    Done,
}

/// How a deposition ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepositionEnd {
    /// All equilibrium criteria hold.
    Equilibrium,
    /// A phase reached its maximum simulated time (never treated as equilibrium).
    TimeLimit,
}

impl std::fmt::Display for Phase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Phase::Rain => "rain",
            Phase::Relax => "relax",
            Phase::Done => "done",
        })
    }
}

impl std::fmt::Display for DepositionEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DepositionEnd::Equilibrium => "equilibrium",
            DepositionEnd::TimeLimit => "time_limit",
        })
    }
}

/// The protocol's own state, saved in checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepositionProgress {
    /// Current phase.
    pub phase: Phase,
    /// Rows released.
    pub rows: u64,
    /// Grains released.
    pub released: u64,
    /// Time of the next row.
    pub next_release: f64,
    /// Grains in the pile, counted before each row release.
    pub pile_counts: Vec<usize>,
    /// Grains removed below the substrate.
    pub removed: u64,
    /// The deepest contacts so far.
    #[serde(default)]
    pub max_overlap: MaxOverlap,
    /// Checks at which some free grain was below the intact substrate (centre y < 0 within |x| < L/2): a
    /// grain that got through it. A grain leaving past an end is at |x| > L/2 once below y = 0.
    pub leaks: u64,
    /// Step of the last periodic check (a resumed run does not repeat it).
    pub last_check: Option<u64>,
    /// When relaxation began.
    pub relax_start: Option<f64>,
    /// Simulated time of the last intermediate checkpoint.
    pub last_checkpoint: f64,
    /// Wall time spent so far, over all sessions (s).
    pub wall_time_s: f64,
    /// The final report, once done.
    pub report: Option<DepositionReport>,
}

/// What a deposition produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepositionReport {
    /// How it ended.
    pub outcome: DepositionEnd,
    /// The phase whose time limit was reached, if any.
    pub time_limit_phase: Option<Phase>,
    /// Substrate length L.
    pub length: f64,
    /// Engine.
    pub engine: EngineKind,
    /// Kernel precision.
    pub precision: Precision,
    /// Seed.
    pub seed: u64,
    /// Time step.
    pub dt: f64,
    /// Rows released.
    pub rows: u64,
    /// Grains released.
    pub released: u64,
    /// Grains removed below the substrate.
    pub removed: u64,
    /// Checks that saw a grain below the intact substrate (must be 0; see [`DepositionProgress::leaks`]).
    pub leaks: u64,
    /// Free grains at the end.
    pub free_grains: usize,
    /// Grains in the pile at the end (connected to the substrate).
    pub grains_in_pile: usize,
    /// Height over the centre (MODEL §6), the h0 of later discharges.
    pub h0: f64,
    /// Free-surface angle.
    pub surface: Option<SurfaceAngle>,
    /// The final equilibrium check.
    pub equilibrium: EquilibriumReport,
    /// Simulated time of the rain.
    pub rain_time: f64,
    /// Simulated time of the relaxation.
    pub relax_time: f64,
    /// Total simulated time.
    pub simulated_time: f64,
    /// Steps.
    pub steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// Grains in the pile before each row release.
    pub pile_counts: Vec<usize>,
    /// The deepest contacts of the whole deposition, relative to the smaller radius (the rain's hardest
    /// impacts; what `deposition.overlap_guard` limits).
    #[serde(default)]
    pub max_overlap: MaxOverlap,
    /// Fingerprint of the final state ([`Grains::state_hash_hex`]): equal piles have equal hashes.
    #[serde(default)]
    pub state_hash: String,
}

impl fmt::Display for DepositionReport {
    /// The human summary: outcome, pile, rain, times, deepest contacts, each equilibrium criterion.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.outcome {
            DepositionEnd::Equilibrium => writeln!(f, "outcome: equilibrium")?,
            DepositionEnd::TimeLimit => writeln!(
                f,
                "outcome: time_limit in the {} phase (NOT at equilibrium; `discharge` refuses this pile)",
                match self.time_limit_phase {
                    Some(Phase::Rain) => "rain",
                    Some(Phase::Relax) => "relaxation",
                    _ => "last",
                }
            )?,
        }
        write!(
            f,
            "pile: {} grains in the pile ({} free), h0 = {:.4}, ",
            self.grains_in_pile, self.free_grains, self.h0
        )?;
        match &self.surface {
            Some(a) => writeln!(
                f,
                "free-surface angle {:.2}° (left {}, right {}; {} columns, rms {:.3})",
                a.angle_deg,
                a.left_deg.map_or("-".into(), |v| format!("{v:.2}°")),
                a.right_deg.map_or("-".into(), |v| format!("{v:.2}°")),
                a.columns,
                a.rms
            )?,
            None => writeln!(f, "free-surface angle: not measurable (too few columns)")?,
        }
        writeln!(
            f,
            "rain: {} rows, {} grains released, {} removed below the substrate",
            self.rows, self.released, self.removed
        )?;
        writeln!(
            f,
            "time: {:.2} simulated (rain {:.2}, relaxation {:.2}), {} steps, {:.2} s wall",
            self.simulated_time, self.rain_time, self.relax_time, self.steps, self.wall_time_s
        )?;
        writeln!(f, "{}", self.max_overlap)?;
        writeln!(f, "equilibrium criteria: {}", self.equilibrium.criteria())
    }
}

/// A finished deposition: its report and the recorded pile.
#[derive(Clone, Debug)]
pub struct DepositionOutcome {
    /// The report.
    pub report: DepositionReport,
    /// The final state (also written to the run's checkpoint path, if any).
    pub checkpoint: Checkpoint,
}

/// A deposition in progress: the engine and the protocol's side of the driver's stages.
pub struct Deposition {
    engine: Box<dyn Engine>,
    rain: Rain,
}

/// Everything of a deposition but the engine: what [`Protocol`] stages it runs.
struct Rain {
    scenario: DepositionScenario,
    settings: EngineSettings,
    rng: ChaCha8Rng,
    progress: DepositionProgress,
    /// This session's: where intermediate checkpoints go, when it started, the wall time before it.
    checkpoint_path: Option<PathBuf>,
    session: Instant,
    wall_base: f64,
    /// The last equilibrium check of the relaxation (for the progress display).
    last_eq: Option<EquilibriumReport>,
}

impl Deposition {
    /// Starts a deposition: the substrate alone, clock at 0.
    pub fn new(scenario: &DepositionScenario) -> Result<Self> {
        let cfg = &scenario.deposition;
        cfg.validate()?;
        let laws = ContactLaws::compile(&scenario.laws)?;
        let dt = cfg.time_step(&laws)?;
        let settings = EngineSettings {
            engine: scenario.engine,
            precision: cfg.precision,
            dt,
            gravity: GRAVITY,
            skin: cfg.skin,
            laws: scenario.laws.clone(),
            detection: Default::default(),
        };
        let mut grains = Grains::new();
        for s in substrate(cfg) {
            grains.push(&s);
        }
        let engine = settings.build(grains)?;
        let progress = DepositionProgress {
            phase: Phase::Rain,
            rows: 0,
            released: 0,
            next_release: 0.0,
            pile_counts: Vec::new(),
            removed: 0,
            max_overlap: MaxOverlap::default(),
            leaks: 0,
            last_check: None,
            relax_start: None,
            last_checkpoint: 0.0,
            wall_time_s: 0.0,
            report: None,
        };
        let rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        Ok(Self {
            engine,
            rain: Rain::new(scenario.clone(), settings, rng, progress),
        })
    }

    /// Continues a deposition from its checkpoint.
    pub fn from_checkpoint(cp: &Checkpoint) -> Result<Self> {
        let scenario: DepositionScenario = serde_json::from_value(cp.scenario.clone())
            .map_err(|e| Error::input("checkpoint", format!("not a deposition checkpoint: {e}")))?;
        let progress = progress_of(cp)?;
        let rng = cp.rng.clone().ok_or_else(|| {
            Error::input(
                "checkpoint",
                "a deposition checkpoint must hold the random generator",
            )
        })?;
        Ok(Self {
            engine: cp.restore()?,
            rain: Rain::new(scenario, cp.settings.clone(), rng, progress),
        })
    }

    /// The engine.
    pub fn engine(&self) -> &dyn Engine {
        self.engine.as_ref()
    }

    /// The protocol state.
    pub fn progress(&self) -> &DepositionProgress {
        &self.rain.progress
    }

    /// The current state as a checkpoint.
    pub fn checkpoint(&self) -> Checkpoint {
        self.rain.capture(self.engine.as_ref())
    }

    /// Runs until the deposition ends (returns its report) or, with `until`, until the clock reaches it, or
    /// until `opts.cancel` is set (both return `None`; continue with another call or from
    /// [`Self::checkpoint`]).
    pub fn advance(
        &mut self,
        until: Option<f64>,
        opts: &ProtocolOptions,
    ) -> Result<Option<DepositionReport>> {
        if let Some(r) = &self.rain.progress.report {
            return Ok(Some(r.clone()));
        }
        let cfg = &self.rain.scenario.deposition;
        let driver = Driver {
            removal: Some(-cfg.removal_depth),
            guard: Some(self.rain.guard()),
            until: Until {
                time: until,
                step: None,
            },
            cancel: opts.cancel.clone(),
            display: driver::rows(opts.progress, "deposition", expected_rows(cfg)),
            frames: opts.frames.clone(),
            // A non-finite state writes the last good one where an interruption writes its state.
            last_good: opts.checkpoint.clone(),
        };
        let rain = &mut self.rain;
        rain.checkpoint_path = opts.checkpoint.clone();
        rain.session = Instant::now();
        rain.wall_base = rain.progress.wall_time_s;
        let stop = driver.run(self.engine.as_mut(), rain)?.stop;
        rain.progress.wall_time_s = rain.wall_base + rain.session.elapsed().as_secs_f64();
        let wall = rain.progress.wall_time_s;
        Ok(match stop {
            Stop::Finished(_) => rain.progress.report.as_mut().map(|r| {
                r.wall_time_s = wall;
                r.clone()
            }),
            Stop::Paused | Stop::Cancelled => None,
        })
    }

    /// Runs to the end and returns the report and the final state, writing it to `opts.checkpoint`. A
    /// cancelled run writes its state there too (resume it with [`crate::protocol::resume_deposition`]) and
    /// returns [`Error::Interrupted`] naming where it stopped and the checkpoint.
    pub fn run(mut self, opts: &ProtocolOptions) -> Result<DepositionOutcome> {
        let report = self.advance(None, opts)?;
        let checkpoint = self.checkpoint();
        if let Some(path) = &opts.checkpoint {
            checkpoint.save(path)?;
        }
        match report {
            Some(report) => Ok(DepositionOutcome { report, checkpoint }),
            None => Err(self.interrupted(opts.checkpoint.clone())),
        }
    }

    /// Where a deposition that stopped with an error stands: the engine's step count, and the grains at
    /// fault where they can be told: the first grain holding a NaN or an infinity
    /// ([`Grains::nonfinite`]), else the pair of the contact beyond the overlap guard
    /// ([`Guard::offender`]); none for another error. (A sweep records both with the failure.)
    pub fn fault(&self) -> (u64, Vec<crate::state::GrainId>) {
        let e = self.engine.as_ref();
        let grains = match e.grains().nonfinite() {
            Some(n) => vec![n.id],
            None => self
                .rain
                .guard()
                .offender(e)
                .map_or_else(Vec::new, |p| p.to_vec()),
        };
        (e.steps(), grains)
    }

    /// The interruption of this deposition where it stands, with the checkpoint written at the stop (if any).
    pub fn interrupted(&self, checkpoint: Option<PathBuf>) -> Error {
        let e = self.engine.as_ref();
        let p = &self.rain.progress;
        let kept = match &checkpoint {
            Some(path) => format!("checkpoint written to {}", path.display()),
            None => "no checkpoint written".to_string(),
        };
        Error::interrupted(
            format!(
                "the deposition stopped at step {} (t = {:.2}, {} phase, {} rows released); {kept}",
                e.steps(),
                e.time(),
                p.phase,
                p.rows
            ),
            checkpoint,
        )
    }
}

/// The deposition state a checkpoint holds (its `protocol` section); an error if it is not a deposition's (a
/// discharge's remaining pile, another tool's checkpoint).
pub fn progress_of(cp: &Checkpoint) -> Result<DepositionProgress> {
    serde_json::from_value(cp.protocol.clone()).map_err(|e| {
        Error::input(
            "checkpoint",
            format!("not a deposition checkpoint (a discharge's remaining pile?): {e}"),
        )
    })
}

impl Rain {
    fn new(
        scenario: DepositionScenario,
        settings: EngineSettings,
        rng: ChaCha8Rng,
        progress: DepositionProgress,
    ) -> Self {
        Self {
            scenario,
            settings,
            rng,
            progress,
            checkpoint_path: None,
            session: Instant::now(),
            wall_base: 0.0,
            last_eq: None,
        }
    }

    /// The overlap guard of the deposition (`deposition.overlap_guard`).
    fn guard(&self) -> Guard {
        Guard {
            limits: self.scenario.deposition.overlap_guard,
            field: "deposition.overlap_guard".into(),
            k_n: self.scenario.laws.normal.k_n,
        }
    }

    fn capture(&self, engine: &dyn Engine) -> Checkpoint {
        Checkpoint::capture(
            &self.settings,
            engine,
            Some(&self.rng),
            serde_json::to_value(&self.scenario).expect("scenario serialises"),
            serde_json::to_value(&self.progress).expect("progress serialises"),
        )
    }

    fn stationary(&self) -> bool {
        let c = &self.progress.pile_counts;
        let n = self.scenario.deposition.stationary_rows;
        if c.len() <= n {
            return false;
        }
        let (now, then) = (c[c.len() - 1] as f64, c[c.len() - 1 - n] as f64);
        (now - then).abs() < self.scenario.deposition.stationary_tolerance * now
    }

    fn finish(
        &mut self,
        engine: &dyn Engine,
        outcome: DepositionEnd,
        eq: EquilibriumReport,
    ) -> DepositionReport {
        let cfg = &self.scenario.deposition;
        let g = engine.grains();
        let t = engine.time();
        let relax_start = self.progress.relax_start;
        let report = DepositionReport {
            outcome,
            time_limit_phase: (outcome == DepositionEnd::TimeLimit).then_some(self.progress.phase),
            length: cfg.length,
            engine: engine.kind(),
            precision: self.settings.precision,
            seed: self.scenario.seed,
            dt: engine.dt(),
            rows: self.progress.rows,
            released: self.progress.released,
            removed: self.progress.removed,
            leaks: self.progress.leaks,
            free_grains: g.n_free,
            grains_in_pile: pile_grains(g, &engine.contacts()),
            h0: height_at_centre(g),
            surface: surface_angle(g, 0.5 * cfg.length, &cfg.surface),
            equilibrium: eq,
            rain_time: relax_start.unwrap_or(t),
            relax_time: relax_start.map(|s| t - s).unwrap_or(0.0),
            simulated_time: t,
            steps: engine.steps(),
            wall_time_s: self.progress.wall_time_s,
            pile_counts: self.progress.pile_counts.clone(),
            max_overlap: self.progress.max_overlap,
            state_hash: g.state_hash_hex(),
        };
        self.progress.phase = Phase::Done;
        self.progress.report = Some(report.clone());
        report
    }
}

impl Protocol for Rain {
    type End = DepositionReport;

    /// The next row, or the end of the rain once the pile count is stationary.
    fn events(&mut self, engine: &mut dyn Engine) {
        let t = engine.time();
        if self.progress.phase != Phase::Rain || t < self.progress.next_release - 0.5 * engine.dt()
        {
            return;
        }
        let count = pile_grains(engine.grains(), &engine.contacts());
        self.progress.pile_counts.push(count);
        if self.stationary() {
            self.progress.phase = Phase::Relax;
            self.progress.relax_start = Some(t);
        } else {
            let specs = rain_row(&self.scenario.deposition, &mut self.rng);
            engine.add_grains(&specs);
            self.progress.rows += 1;
            self.progress.released += specs.len() as u64;
            self.progress.next_release += self.scenario.deposition.row_interval();
        }
    }

    fn due(&self, steps: u64) -> bool {
        steps % self.scenario.deposition.equilibrium.check_every == 0
            && self.progress.last_check != Some(steps)
    }

    fn equilibrium(&self) -> Option<&super::config::EquilibriumConfig> {
        (self.progress.phase == Phase::Relax).then_some(&self.scenario.deposition.equilibrium)
    }

    fn check(&mut self, engine: &mut dyn Engine, found: Found) -> Result<Option<DepositionReport>> {
        let cfg = &self.scenario.deposition;
        let t = engine.time();
        self.progress.last_check = Some(engine.steps());
        // A grain below y = 0 within the substrate's span got through it (the removed ones count too).
        let half = 0.5 * cfg.length;
        let g = engine.grains();
        if found.fallen.iter().any(|f| f.x.abs() < half)
            || (0..g.n_free).any(|i| g.y[i] < 0.0 && g.x[i].abs() < half)
        {
            self.progress.leaks += 1;
        }
        self.progress.removed += found.fallen.len() as u64;
        self.progress.wall_time_s = self.wall_base + self.session.elapsed().as_secs_f64();
        let end = match self.progress.phase {
            Phase::Rain if t >= cfg.max_time => {
                let eq = equilibrium::of_engine(engine, &cfg.equilibrium);
                Some(self.finish(engine, DepositionEnd::TimeLimit, eq))
            }
            Phase::Rain => None,
            Phase::Relax => {
                let eq = found.equilibrium.expect("asked for during relaxation");
                if eq.holds {
                    Some(self.finish(engine, DepositionEnd::Equilibrium, eq))
                } else if t - self.progress.relax_start.unwrap_or(t) >= cfg.relax_max_time {
                    Some(self.finish(engine, DepositionEnd::TimeLimit, eq))
                } else {
                    self.last_eq = Some(eq);
                    None
                }
            }
            Phase::Done => unreachable!("a finished deposition returns before driving"),
        };
        Ok(end)
    }

    /// Rows against [`expected_rows`] while it rains (never below the rows so far); rows alone while relaxing,
    /// which has no useful bound (most piles relax in under 100 time units, a rocking grain can take thousands).
    fn position(&self, _engine: &dyn Engine) -> Option<(u64, Total)> {
        let rows = self.progress.rows;
        Some(match self.progress.phase {
            Phase::Rain => (
                rows,
                Total::About(expected_rows(&self.scenario.deposition).max(rows + 1)),
            ),
            _ => (rows, Total::Unknown),
        })
    }

    fn status(&self, engine: &dyn Engine) -> String {
        let t = engine.time();
        match (&self.progress.phase, &self.last_eq) {
            // The rows are the display's position; the status says the rest.
            (Phase::Relax, Some(eq)) => format!(
                "relax t = {t:.1}, free {}: {}",
                engine.grains().n_free,
                eq.summary()
            ),
            _ => format!(
                "rain t = {t:.1}, pile {}, free {}",
                self.progress.pile_counts.last().copied().unwrap_or(0),
                engine.grains().n_free
            ),
        }
    }

    fn checkpoint(&mut self, engine: &dyn Engine) -> Result<()> {
        let t = engine.time();
        if let (Some(each), Some(path)) = (
            self.scenario.deposition.checkpoint_every,
            &self.checkpoint_path,
        ) {
            if t >= self.progress.last_checkpoint + each {
                self.progress.last_checkpoint = t;
                self.capture(engine).save(path)?;
            }
        }
        Ok(())
    }

    fn max_overlap(&mut self) -> Option<&mut MaxOverlap> {
        Some(&mut self.progress.max_overlap)
    }

    fn capture(&self, engine: &dyn Engine) -> Option<Checkpoint> {
        Some(Rain::capture(self, engine))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_do_not_overlap_and_fill_half_the_line() {
        let cfg = DepositionConfig::new(25.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let r = rain_row(&cfg, &mut rng);
            let sum: f64 = r.iter().map(|g| 2.0 * g.radius).sum();
            assert!((sum - 12.5).abs() <= 0.5 * cfg.d_max, "sum {sum}");
            for (a, b) in r.iter().zip(r.iter().skip(1)) {
                assert!(b.position[0] - a.position[0] > a.radius + b.radius);
            }
            for g in &r {
                assert!(g.position[0] - g.radius >= -12.5 && g.position[0] + g.radius <= 12.5);
                assert!(
                    2.0 * g.radius >= cfg.d_min && 2.0 * g.radius <= cfg.d_max,
                    "{}",
                    g.radius
                );
                assert_eq!(g.position[1], 25.0);
                assert_eq!(g.velocity, [0.0, 0.0]);
                assert_eq!(g.mass, (2.0 * g.radius / 1.05).powi(2));
            }
        }
    }

    #[test]
    fn row_positions_cover_the_line_uniformly() {
        // Hard rods placed by random gaps: every part of the line is about as likely to be covered.
        let cfg = DepositionConfig::new(20.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut hist = [0usize; 10];
        let rows = 4000;
        for _ in 0..rows {
            for g in rain_row(&cfg, &mut rng) {
                let k = ((g.position[0] + 10.0) / 2.0).floor() as usize;
                hist[k.min(9)] += 1;
            }
        }
        let mean = hist.iter().sum::<usize>() as f64 / 10.0;
        // Away from the ends (where a rod's centre cannot reach the outer half diameter) within 5%.
        for &h in &hist[1..9] {
            assert!((h as f64 - mean).abs() < 0.05 * mean, "{hist:?}");
        }
    }

    #[test]
    fn the_substrate_spans_the_length_symmetrically() {
        let cfg = DepositionConfig::new(25.0);
        let s = substrate(&cfg);
        assert_eq!(s.len(), 250);
        let first = s.first().unwrap();
        let last = s.last().unwrap();
        assert!((first.position[0] - first.radius + 12.5).abs() < 1e-12);
        assert!((last.position[0] + last.radius - 12.5).abs() < 1e-12);
        for (a, b) in s.iter().zip(s.iter().rev()) {
            assert_eq!(a.position[0], -b.position[0]);
        }
        for w in s.windows(2) {
            assert!((w[1].position[0] - w[0].position[0] - 0.1).abs() < 1e-12);
        }
        assert!(s.iter().all(|g| g.fixed && g.position[1] == 0.0));
    }
}
