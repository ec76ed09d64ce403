//! The overlap guard (MODEL §3.1, §5.1): the run's deepest contacts relative to the smaller radius, recorded for the
//! reports (`max_overlap`), and the error that stops a run on one beyond the scenario's `overlap_guard`.
//!
//! The statistic comes from the pair evaluation ([`crate::engine::ContactStats::deepest_free`] and
//! `deepest_fixed`); the limits and their defaults are [`OverlapGuard`]. The driver applies both after every
//! step ([`super::driver`]).
//!
//! ## Why
//! The linear law knows nothing of geometry: a contact far deeper than the grains' sizes keeps pushing, with a
//! restitution and a contact network that are silently wrong. Two grains meeting at 50 √(gd) overlap by
//! 0.79 d; a grain hitting the substrate at that speed sinks 0.32 d into it, across ten substrate disks at
//! once, and leaves with e ≈ 0.21, not 0.5.
//!
//! ## The defaults: above what the study's own rain does (k_n = 1000)
//! Released at height L, grains land at up to √(2gL). The deepest contacts of a whole deposition (fixed model,
//! native engine, the report's `max_overlap`), as fractions of the smaller radius:
//!
//! | L   | landing speed √(2gL) | between grains   | on the substrate (d_s/2 = 0.05 d) |
//! |-----|----------------------|------------------|-----------------------------------|
//! | 25  | 7.1 √(gd)            | 0.27 (0.137 d)   | 1.34 (0.067 d)                    |
//! | 50  | 10.0                 | 0.40 (0.201 d)   | 1.75 (0.088 d)                    |
//! | 100 | 14.1                 | 0.57 (0.280 d)   | 2.29 (0.115 d)                    |
//! | 200 | 20.0                 | 0.91 (0.439 d)   | 2.98 (0.149 d)                    |
//!
//! (seed 1; seeds 2 and 3 at L = 100: 0.59 and 0.58 between grains, 2.34 and 2.54 on the substrate.) The
//! deepest between grains is a grain landing on one that rests on the bare substrate; its bound,
//! v √(m/k_n) × 0.71 (the damped peak at e = 0.5) for the heaviest grain over the smallest radius, is 0.94 at
//! L = 200 and reaches the default limit `free` = 1.25 near L = 350; two grains meeting at 50 √(gd) reach 1.58.
//! On the substrate the default `fixed` = 4 (the grain's rim two substrate diameters deep) is above the rain's
//! 3 at L = 200 and below the 6.4 of a landing at 50 √(gd). A smaller dt does not make contacts shallower
//! (δ_max ≈ 0.71 v √(m_eff/k_n)); a stiffer k_n does.
//!
//! Only a contact still closing is stopped: a pair placed overlapping (a rain row released into a pile that
//! has grown to the release line, as in short test scenes) is pushed apart from its first step and only
//! recorded.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::engine::{DeepestContact, Engine, OverlapGuard};
use crate::error::{Error, Result};
use crate::state::GrainId;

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
    /// Keeps the deeper of each kind: the record so far or the engine's last force evaluation.
    pub fn update(&mut self, e: &dyn Engine) {
        let s = e.stats();
        for (kept, now) in [
            (&mut self.free, &s.deepest_free),
            (&mut self.fixed, &s.deepest_fixed),
        ] {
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
    pub fn check(&self, e: &dyn Engine) -> Result<()> {
        match self.violation(e) {
            Some((c, kind, limit, v_n)) => Err(self.error(e, c, kind, limit, v_n)),
            None => Ok(()),
        }
    }

    /// The two grains of the contact [`Guard::check`] stops the run on, if it does: after a run stopped by
    /// the guard, the pair at fault (a sweep records it with the failure).
    pub fn offender(&self, e: &dyn Engine) -> Option<[GrainId; 2]> {
        self.violation(e).map(|(c, ..)| [c.i, c.j])
    }

    /// The first contact of the last step beyond its limit and still closing: the contact, its kind, the
    /// limit and its normal velocity.
    fn violation(&self, e: &dyn Engine) -> Option<(DeepestContact, &'static str, f64, f64)> {
        let s = e.stats();
        [
            (s.deepest_free, "free", self.limits.free),
            (s.deepest_fixed, "fixed", self.limits.fixed),
        ]
        .into_iter()
        .filter(|(c, _, limit)| c.fraction > *limit)
        .find_map(|(c, kind, limit)| {
            normal_velocity(e, &c)
                .filter(|&v| v < 0.0)
                .map(|v_n| (c, kind, limit, v_n))
        })
    }

    /// The error of a contact beyond its limit: when, which grains, how deep, how fast, and the fixes.
    fn error(&self, e: &dyn Engine, c: DeepestContact, kind: &str, limit: f64, v_n: f64) -> Error {
        let g = e.grains();
        let (pair, impact) = match (kind, g.slot(c.i), g.slot(c.j)) {
            // Two free grains alone: the spring's energy bounds the speed at first touch from below.
            ("free", Some(a), Some(b)) => (
                format!("grains {} and {}", c.i, c.j),
                format!(
                    " (alone, they met at ≥ {:.1} √(gd))",
                    (v_n * v_n + self.k_n * c.overlap * c.overlap / g.effective_mass(a, b)).sqrt()
                ),
            ),
            _ => (
                format!("free grain {} and fixed grain {}", c.i, c.j),
                String::new(),
            ),
        };
        let field = format!("{}.{kind}", self.field);
        Error::input(
            &field,
            format!(
                "at step {} (t = {:.4}) {pair} overlap by {:.3} d, {:.2} of the smaller radius (limit {limit}), \
                 still closing at {:.1} √(gd){impact}. So deep, the linear contact law is silently wrong \
                 (restitution, contact network). For scale, with k_n = 1000 the study's rain lands at up to \
                 √(2gL) (14 √(gd) at L = 100, 20 at L = 200) and its deepest contacts reach {SCALE}. Fix: a stiffer \
                 contact (laws.normal.k_n, δ ∝ 1/√k_n; the default dt follows it, a smaller dt alone does not \
                 help), slower impacts (a lower release height), or, to accept the depth, a higher {field}",
                e.steps(),
                e.time(),
                c.overlap,
                c.fraction,
                -v_n,
            ),
        )
    }
}

/// The rain's deepest contacts as fractions of the smaller radius, measured (seed 1, fixed model, native
/// engine, `max_overlap` of the deposition report): quoted by the error.
const SCALE: &str =
    "0.57 between grains and 2.3 on the substrate at L = 100, 0.91 and 3.0 at L = 200";

/// (v_j − v_i)·n of a contact, n from i to j (negative while closing); `None` if a grain is gone.
fn normal_velocity(e: &dyn Engine, c: &DeepestContact) -> Option<f64> {
    let g = e.grains();
    let (a, b) = (g.slot(c.i)?, g.slot(c.j)?);
    let (dx, dy) = (g.x[b] - g.x[a], g.y[b] - g.y[a]);
    Some(((g.vx[b] - g.vx[a]) * dx + (g.vy[b] - g.vy[a]) * dy) / (dx * dx + dy * dy).sqrt())
}
