//! One pair, evaluated the same way in both engines: geometry at the current positions in f64, relative
//! motion from the half-step and predicted velocities, the hooks kernel, force accumulation and statistics.

use granpile_hooks::{Advance, ContactGeometry, ContactLaws, Kinematics, Real, RelativeMotion};

use super::{ContactStats, CAP_MARGIN};
use crate::engine::step::Predicted;
use crate::state::Grains;

/// What one touching pair contributes: the force on `j` (minus that on `i`), both torques, and what the
/// statistics need. Computed by [`evaluate`] from the grains alone, so that pairs can be evaluated in parallel
/// and [`apply`]ed in pair order.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairForce {
    /// Force on `j`, x.
    pub fx: f64,
    /// Force on `j`, y.
    pub fy: f64,
    /// Torque on `i`.
    pub torque_i: f64,
    /// Torque on `j`.
    pub torque_j: f64,
    /// Overlap δ.
    pub overlap: f64,
    /// Whether the tangential force is at its Coulomb cap.
    pub sliding: bool,
    /// Whether the rolling moment is at its cap.
    pub rolling_at_cap: bool,
}

/// Evaluates the pair of slots `i < j`: `None` if it does not touch (then `history` is left alone, the
/// caller drops it). `fresh` says the history was just created (zero).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn evaluate<F: Real>(
    g: &Grains,
    pred: &Predicted,
    laws: &ContactLaws<F>,
    i: usize,
    j: usize,
    history: &mut [F],
    fresh: bool,
    dt: F,
) -> Option<PairForce> {
    let dx = [F::of(g.x[j] - g.x[i]), F::of(g.y[j] - g.y[i])];
    let geom = ContactGeometry::from_separation(dx, F::of(g.radius[i]), F::of(g.radius[j]))?;
    let m_eff = F::of(g.effective_mass(i, j));
    let kin = Kinematics {
        half: RelativeMotion {
            dv: [F::of(g.vx[j] - g.vx[i]), F::of(g.vy[j] - g.vy[i])],
            w_i: F::of(g.omega[i]),
            w_j: F::of(g.omega[j]),
        },
        now: RelativeMotion {
            dv: [
                F::of(pred.vx[j] - pred.vx[i]),
                F::of(pred.vy[j] - pred.vy[i]),
            ],
            w_i: F::of(pred.omega[i]),
            w_j: F::of(pred.omega[j]),
        },
    };
    // A law set of its own for contacts with a fixed grain (`laws.rolling.substrate` = false, MODEL §3.3),
    // like a LAMMPS pair_coeff per type pair; `None` by default, then nothing else is looked at.
    let laws = match laws.fixed_pairs() {
        Some(fixed) if !(g.is_free(i) && g.is_free(j)) => fixed,
        _ => laws,
    };
    let r = laws.evaluate(&geom, m_eff, &kin, history, Advance { dt, fresh });
    let near = |value: F, cap: F| {
        cap > F::zero() && value.abs().to_f64() >= (1.0 - CAP_MARGIN) * cap.to_f64()
    };
    Some(PairForce {
        fx: r.force_on_j[0].to_f64(),
        fy: r.force_on_j[1].to_f64(),
        torque_i: r.torque_i.to_f64(),
        torque_j: r.torque_j.to_f64(),
        overlap: geom.overlap.to_f64(),
        sliding: near(r.f_t, r.friction_cap),
        rolling_at_cap: near(r.rolling_moment, r.rolling_cap),
    })
}

/// Adds the forces and torques of the touching pair `i < j` to both grains and counts it into `stats`.
#[inline(always)]
pub fn apply(g: &mut Grains, i: usize, j: usize, p: &PairForce, stats: &mut ContactStats) {
    let (fx, fy) = (p.fx, p.fy);
    g.fx[i] -= fx;
    g.fy[i] -= fy;
    g.fx[j] += fx;
    g.fy[j] += fy;
    g.torque[i] += p.torque_i;
    g.torque[j] += p.torque_j;

    stats.contacts += 1;
    let overlap = p.overlap;
    stats.max_overlap = stats.max_overlap.max(overlap);
    // The overlap guard's statistic (see `DeepestContact::record`).
    let r_min = g.radius[i].min(g.radius[j]);
    let (id_i, id_j) = (g.id[i], g.id[j]);
    stats.sliding += usize::from(p.sliding);
    stats.rolling_at_cap += usize::from(p.rolling_at_cap);
    if !g.is_free(j) {
        stats.force_on_fixed[0] += fx;
        stats.force_on_fixed[1] += fy;
        stats.deepest_fixed.record(overlap, r_min, id_i, id_j);
    } else if !g.is_free(i) {
        stats.force_on_fixed[0] -= fx;
        stats.force_on_fixed[1] -= fy;
        stats.deepest_fixed.record(overlap, r_min, id_i, id_j);
    } else {
        stats.deepest_free.record(overlap, r_min, id_i, id_j);
    }
}

/// Evaluates the pair of slots `i < j` if it touches, adds its forces and torques to both grains and
/// updates `stats` ([`evaluate`] then [`apply`]). Returns whether it touches; a pair that does not touch
/// leaves `history` alone (the caller drops it). `fresh` says the history was just created (zero).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn interact<F: Real>(
    g: &mut Grains,
    pred: &Predicted,
    laws: &ContactLaws<F>,
    i: usize,
    j: usize,
    history: &mut [F],
    fresh: bool,
    dt: F,
    stats: &mut ContactStats,
) -> bool {
    match evaluate(g, pred, laws, i, j, history, fresh, dt) {
        Some(p) => {
            apply(g, i, j, &p, stats);
            true
        }
        None => false,
    }
}
