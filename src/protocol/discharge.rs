//! Discharge through an orifice (SPEC §5.2) and the order parameter h (§6).
//!
//! ## Opening the orifice
//! Every substrate disk that intrudes into |x| < w/2 is removed: a disk at x_k of radius r_s goes when
//! |x_k| − r_s < w/2 − ε, with ε = [`GAP_EPS`] absorbing the rounding of the lattice positions. The free gap
//! between the surfaces of the innermost remaining disks is then the smallest value ≥ w on the lattice of
//! gaps the substrate allows, because the removal is symmetric:
//! - with an even number of substrate disks (L/d_s even; the defaults: L = 25, 50, 100 with d_s = 0.1) the
//!   gaps are the multiples of 2 d_s: gap = 2 d_s ⌈w / (2 d_s)⌉ (w = 1 → 1.0, w = 1.25 → 1.4, w = 1.5 → 1.6);
//! - with an odd number, the odd multiples of d_s: gap = d_s (2 ⌈(w/d_s − 1)/2⌉ + 1).
//!
//! So gap ∈ [w, w + 2 d_s), gap = w exactly when w is on the lattice. The result reports the actual `gap`
//! next to the requested `width`; a width grid in steps of 2 d_s (0.2 d) avoids the rounding altogether.
//!
//! ## Running
//! The run starts from the recorded equilibrium pile; every `equilibrium.check_every` steps the grains below
//! y = −removal_depth are removed (counted as `discharged` when they left through the orifice, |x| ≤ L/2, and
//! as `fell_off_ends` otherwise), then:
//! - `emptied` when no free grain has covered x = 0 for `empty_hold` (the pile above the orifice is gone);
//! - `clogged` when all equilibrium criteria hold (an arch holds the pile), or `emptied` if at that moment
//!   no grain covers x = 0;
//! - `time_limit` after `max_time` of simulated time.
//!
//! The first check comes `check_every` steps after opening: at the opening instant the stored contact
//! forces still include the removed disks, so the pile would look balanced.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::config::DischargeConfig;
use super::deposit::{DepositionEnd, DepositionProgress};
use super::equilibrium::{self, EquilibriumReport};
use super::measure::{centre_covered, height_at_centre};
use super::{spinner, DepositionScenario, RunOptions};
use crate::engine::EngineSettings;
use crate::engine::{EngineKind, Precision};
use crate::error::{Error, Result};
use crate::io::checkpoint::Checkpoint;
use crate::state::{GrainId, Grains};

/// Tolerance of the intrusion test, in d (see the module docs).
pub const GAP_EPS: f64 = 1e-9;

/// The substrate disks to remove for an orifice of width `width`, and the gap they leave.
#[derive(Clone, Debug, PartialEq)]
pub struct Orifice {
    /// Requested width w.
    pub width: f64,
    /// Ids of the substrate disks that intrude into |x| < w/2.
    pub removed: Vec<GrainId>,
    /// Free gap between the surfaces of the innermost remaining disks (`None` when a side has none left).
    pub gap: Option<f64>,
}

/// Which substrate disks an orifice of width `width` removes (module docs).
pub fn orifice(g: &Grains, width: f64) -> Orifice {
    let mut removed = Vec::new();
    let mut left = f64::NEG_INFINITY;
    let mut right = f64::INFINITY;
    for s in g.n_free..g.len() {
        let (x, r) = (g.x[s], g.radius[s]);
        if x.abs() - r < 0.5 * width - GAP_EPS {
            removed.push(g.id[s]);
        } else if x < 0.0 {
            left = left.max(x + r);
        } else {
            right = right.min(x - r);
        }
    }
    Orifice {
        width,
        removed,
        gap: (left.is_finite() && right.is_finite()).then_some(right - left),
    }
}

/// How a discharge ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DischargeEnd {
    /// A new equilibrium with the orifice covered: an arch clogs it.
    Clogged,
    /// No grain covers the orifice any more.
    Emptied,
    /// The maximum simulated time was reached.
    TimeLimit,
}

/// What a discharge produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DischargeResult {
    /// Requested orifice width w.
    pub width: f64,
    /// Actual free gap between the remaining substrate disks (module docs).
    pub gap: Option<f64>,
    /// Substrate disks removed to open the orifice.
    pub substrate_removed: usize,
    /// Height over the centre before the discharge.
    pub h0: f64,
    /// Height over the centre at the end (0 when no grain covers x = 0).
    pub h: f64,
    /// How it ended.
    pub outcome: DischargeEnd,
    /// Grains that left through the orifice.
    pub discharged: usize,
    /// Grains that fell past the substrate ends.
    pub fell_off_ends: usize,
    /// Free grains before.
    pub grains_before: usize,
    /// Free grains after.
    pub grains_after: usize,
    /// Substrate length L.
    pub length: f64,
    /// Seed of the deposition.
    pub seed: u64,
    /// Engine.
    pub engine: EngineKind,
    /// Kernel precision.
    pub precision: Precision,
    /// Simulated time of the discharge.
    pub simulated_time: f64,
    /// Steps of the discharge.
    pub steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// The last equilibrium check.
    pub equilibrium: Option<EquilibriumReport>,
}

/// A discharge's result and the remaining pile.
#[derive(Clone, Debug)]
pub struct DischargeOutcome {
    /// The result.
    pub result: DischargeResult,
    /// The remaining pile (also written to the run's checkpoint path, if any).
    pub checkpoint: Checkpoint,
}

/// Discharges the pile recorded in the checkpoint file at `path` through an orifice of width `width`.
pub fn discharge_file(
    path: &Path,
    width: f64,
    cfg: &DischargeConfig,
    opts: &RunOptions,
) -> Result<DischargeResult> {
    discharge(&Checkpoint::load(path)?, width, cfg, opts).map(|o| o.result)
}

/// Discharges the pile recorded in `source` through an orifice of width `width` (module docs).
pub fn discharge(
    source: &Checkpoint,
    width: f64,
    cfg: &DischargeConfig,
    opts: &RunOptions,
) -> Result<DischargeOutcome> {
    cfg.validate()?;
    if !(width.is_finite() && width > 0.0) {
        return Err(Error::input(
            "width",
            format!("the orifice width must be a finite number > 0 (in d), got {width}"),
        ));
    }
    let scenario: DepositionScenario =
        serde_json::from_value(source.scenario.clone()).map_err(|e| {
            Error::input(
                "checkpoint",
                format!("not a deposition checkpoint (scenario: {e})"),
            )
        })?;
    let progress: DepositionProgress =
        serde_json::from_value(source.protocol.clone()).map_err(|e| {
            Error::input(
                "checkpoint",
                format!("not a deposition checkpoint (progress: {e})"),
            )
        })?;
    match &progress.report {
        Some(r) if r.outcome == DepositionEnd::Equilibrium => {}
        Some(r) => {
            return Err(Error::input(
                "checkpoint",
                format!(
                    "the deposition ended by {} in its {} phase, not at equilibrium; deposit again with \
                     a longer max_time / relax_max_time",
                    r.outcome,
                    r.time_limit_phase.map_or("last".to_string(), |p| p.to_string())
                ),
            ))
        }
        None => {
            return Err(Error::input(
                "checkpoint",
                format!(
                    "the deposition is unfinished (phase {}); resume it before discharging",
                    progress.phase
                ),
            ))
        }
    }
    let dep = &scenario.deposition;
    let depth = cfg.removal_depth.unwrap_or(dep.removal_depth);
    let half = 0.5 * dep.length;
    let (kind, precision) = match cfg.engine {
        Some(o) => (o.kind, o.precision),
        None => (source.settings.engine, source.settings.precision),
    };
    let settings = EngineSettings {
        engine: kind,
        precision,
        ..source.settings.clone()
    };

    let wall = Instant::now();
    let mut engine = source.restore_with(kind, precision)?;
    let h0 = height_at_centre(engine.grains());
    let grains_before = engine.grains().n_free;
    let hole = orifice(engine.grains(), width);
    engine.remove_grains(&hole.removed);

    let bar = spinner(opts.progress, &format!("discharge w = {width}"));
    let every = cfg.equilibrium.check_every;
    let (t0, s0) = (engine.time(), engine.steps());
    let (mut discharged, mut off_ends) = (0usize, 0usize);
    let mut empty_since: Option<f64> = None;
    let mut last_eq = None;
    let outcome = loop {
        engine.step();
        let k = engine.steps() - s0;
        if k % every != 0 {
            continue;
        }
        let g = engine.grains();
        let fallen = g.free_below(-depth);
        if !fallen.is_empty() {
            for &id in &fallen {
                let s = g.slot(id).expect("live grain");
                if g.x[s].abs() <= half {
                    discharged += 1;
                } else {
                    off_ends += 1;
                }
            }
            engine.remove_grains(&fallen);
        }
        let t = engine.time() - t0;
        let covered = centre_covered(engine.grains());
        if covered {
            empty_since = None;
        } else if t - *empty_since.get_or_insert(t) >= cfg.empty_hold {
            break DischargeEnd::Emptied;
        }
        let eq = equilibrium::check(
            engine.grains(),
            engine.stats(),
            settings.gravity,
            engine.time(),
            &cfg.equilibrium,
        );
        bar.set_message(format!(
            "t = {t:.1}, discharged {discharged}, h = {:.2}: {}",
            height_at_centre(engine.grains()),
            eq.summary()
        ));
        let holds = eq.holds;
        last_eq = Some(eq);
        if holds {
            break if covered {
                DischargeEnd::Clogged
            } else {
                DischargeEnd::Emptied
            };
        }
        if t >= cfg.max_time {
            break DischargeEnd::TimeLimit;
        }
    };
    bar.finish_and_clear();
    let g = engine.grains();
    let result = DischargeResult {
        width,
        gap: hole.gap,
        substrate_removed: hole.removed.len(),
        h0,
        h: height_at_centre(g),
        outcome,
        discharged,
        fell_off_ends: off_ends,
        grains_before,
        grains_after: g.n_free,
        length: dep.length,
        seed: scenario.seed,
        engine: kind,
        precision,
        simulated_time: engine.time() - t0,
        steps: engine.steps() - s0,
        wall_time_s: wall.elapsed().as_secs_f64(),
        equilibrium: last_eq,
    };
    let checkpoint = Checkpoint::capture(
        &settings,
        engine.as_ref(),
        None,
        source.scenario.clone(),
        serde_json::json!({ "discharge": result }),
    );
    if let Some(path) = &opts.checkpoint {
        checkpoint.save(path)?;
    }
    Ok(DischargeOutcome { result, checkpoint })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::config::DepositionConfig;
    use crate::protocol::deposit::substrate;

    fn floor(length: f64) -> Grains {
        let mut g = Grains::new();
        for s in substrate(&DepositionConfig::new(length)) {
            g.push(&s);
        }
        g
    }

    /// The gap is the smallest lattice value ≥ w: multiples of 2 d_s for an even substrate count.
    #[test]
    fn the_free_gap_is_w_rounded_up_to_the_lattice() {
        let g = floor(25.0);
        for k in 1..=120 {
            let w = 0.05 * k as f64;
            let o = orifice(&g, w);
            let gap = o.gap.unwrap();
            let expected = 0.2 * (w / 0.2 - 1e-9).ceil();
            assert!((gap - expected).abs() < 1e-9, "w {w}: gap {gap}");
            assert!(gap >= w - 1e-9 && gap < w + 0.2, "w {w}: gap {gap}");
            assert_eq!(o.removed.len(), (expected / 0.1).round() as usize);
        }
        for w in [1.0, 2.0, 3.0, 4.6, 10.0] {
            assert!((orifice(&g, w).gap.unwrap() - w).abs() < 1e-9, "w {w}");
        }
    }

    /// An odd count (L = 20.1): odd multiples of d_s.
    #[test]
    fn an_odd_substrate_has_odd_multiple_gaps() {
        let g = floor(20.1);
        assert_eq!(g.len(), 201);
        for w in [0.05, 0.3, 0.95, 1.0, 1.1, 1.25] {
            let gap = orifice(&g, w).gap.unwrap();
            // Centres at m d_s; the innermost kept disk has m* = ⌈w/(2 d_s) + 1/2⌉, gap (2 m* − 1) d_s.
            let expected = 0.1 * (2.0 * (w / 0.2 + 0.5 - 1e-9).ceil() - 1.0);
            assert!(
                (gap - expected).abs() < 1e-9,
                "w {w}: gap {gap}, expected {expected}"
            );
            assert!(gap >= w - 1e-9 && gap < w + 0.2);
        }
    }

    #[test]
    fn an_orifice_wider_than_the_substrate_removes_it_all() {
        let g = floor(20.0);
        let o = orifice(&g, 20.0);
        assert_eq!(o.removed.len(), 200);
        assert_eq!(o.gap, None);
    }
}
