//! Mechanical equilibrium detector (MODEL §5.3), after Atman et al. (2005). All four criteria must hold:
//! 1. kinetic energy per free grain < `kinetic_energy` m_max g d;
//! 2. net force on each grain |F_i + m_i g| < `force` m_i g and net torque |τ_i| < `torque` m_max g d, where
//!    F_i, τ_i are the contact sums of the last force evaluation;
//! 3. no contact sliding and none at the rolling cap (the engine counts contacts within
//!    [`crate::engine::CAP_MARGIN`] of either cap);
//! 4. the substrate reaction R = −(force of the free grains on the fixed ones) balances the total weight W:
//!    |R_y − W| < `substrate_vertical` W and |R_x| < `substrate_horizontal` W.
//!
//! The report keeps every measured value next to its threshold, so a run that stops at its time limit says
//! how far from equilibrium it was. With no free grain left every criterion holds vacuously (values 0).

use serde::{Deserialize, Serialize};

use super::config::EquilibriumConfig;
use crate::engine::{ContactStats, Engine};
use crate::state::{GrainId, Grains};

/// One measured quantity and its threshold; it holds when `value < threshold`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Criterion {
    /// Measured value.
    pub value: f64,
    /// Threshold.
    pub threshold: f64,
    /// `value < threshold`.
    pub holds: bool,
}

impl Criterion {
    fn new(value: f64, threshold: f64) -> Self {
        Self {
            value,
            threshold,
            holds: value < threshold,
        }
    }
}

/// Which equilibrium criteria hold, and by how much.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EquilibriumReport {
    /// Simulated time of the check.
    pub time: f64,
    /// Free grains.
    pub free_grains: usize,
    /// Criterion 1: kinetic energy per free grain (m_max g d).
    pub kinetic_energy: Criterion,
    /// Criterion 2a: max over grains of |F_i + m_i g| / (m_i g).
    pub force: Criterion,
    /// The grain with the largest relative net force.
    pub worst_force_grain: Option<GrainId>,
    /// Criterion 2b: max over grains of |τ_i| (m_max g d).
    pub torque: Criterion,
    /// Criterion 3a: contacts at the Coulomb cap.
    pub sliding: usize,
    /// Criterion 3b: contacts at the rolling cap.
    pub rolling_at_cap: usize,
    /// Criterion 3: no contact at either cap.
    pub caps_hold: bool,
    /// Criterion 4a: |R_y − W| / W.
    pub substrate_vertical: Criterion,
    /// Criterion 4b: |R_x| / W.
    pub substrate_horizontal: Criterion,
    /// Total weight W of the free grains (m_max g).
    pub weight: f64,
    /// Substrate reaction R (m_max g).
    pub reaction: [f64; 2],
    /// All criteria hold.
    pub holds: bool,
}

/// [`check`] on an engine: its state and last force evaluation, at its gravity and time.
pub fn of_engine(e: &dyn Engine, cfg: &EquilibriumConfig) -> EquilibriumReport {
    check(e.grains(), e.stats(), e.clock().gravity, e.time(), cfg)
}

/// Evaluates every criterion on the state and contact statistics of the last force evaluation.
pub fn check(
    g: &Grains,
    stats: &ContactStats,
    gravity: [f64; 2],
    time: f64,
    cfg: &EquilibriumConfig,
) -> EquilibriumReport {
    let n = g.n_free;
    let g_abs = (gravity[0] * gravity[0] + gravity[1] * gravity[1]).sqrt();
    let ke = if n == 0 {
        0.0
    } else {
        g.kinetic_energy() / n as f64
    };
    let mut worst = (0.0f64, None);
    let mut torque = 0.0f64;
    let mut torque_nan = false;
    let mut weight = 0.0;
    for i in 0..n {
        let m = g.mass(i);
        weight += m * g_abs;
        let fx = g.fx[i] + m * gravity[0];
        let fy = g.fy[i] + m * gravity[1];
        let r = (fx * fx + fy * fy).sqrt() / (m * g_abs);
        // A NaN is kept once seen, so a broken state never looks balanced.
        if (r > worst.0 || r.is_nan()) && !worst.0.is_nan() {
            worst = (r, Some(g.id[i]));
        }
        torque = torque.max(g.torque[i].abs());
        torque_nan |= g.torque[i].is_nan();
    }
    if torque_nan {
        torque = f64::NAN;
    }
    let reaction = [-stats.force_on_fixed[0], -stats.force_on_fixed[1]];
    // Weight points along gravity; the reaction must point against it with the same magnitude.
    let (up, side) = if g_abs > 0.0 {
        let u = [-gravity[0] / g_abs, -gravity[1] / g_abs];
        (
            reaction[0] * u[0] + reaction[1] * u[1],
            reaction[0] * u[1] - reaction[1] * u[0],
        )
    } else {
        (reaction[1], reaction[0])
    };
    let (vertical, horizontal) = if n == 0 {
        (0.0, 0.0)
    } else {
        ((up - weight).abs() / weight, side.abs() / weight)
    };
    let kinetic_energy = Criterion::new(ke, cfg.kinetic_energy);
    let force = Criterion::new(if n == 0 { 0.0 } else { worst.0 }, cfg.force);
    let torque = Criterion::new(torque, cfg.torque);
    let substrate_vertical = Criterion::new(vertical, cfg.substrate_vertical);
    let substrate_horizontal = Criterion::new(horizontal, cfg.substrate_horizontal);
    let caps_hold = stats.sliding == 0 && stats.rolling_at_cap == 0;
    let holds = kinetic_energy.holds
        && force.holds
        && torque.holds
        && caps_hold
        && substrate_vertical.holds
        && substrate_horizontal.holds;
    EquilibriumReport {
        time,
        free_grains: n,
        kinetic_energy,
        force,
        worst_force_grain: worst.1,
        torque,
        sliding: stats.sliding,
        rolling_at_cap: stats.rolling_at_cap,
        caps_hold,
        substrate_vertical,
        substrate_horizontal,
        weight,
        reaction,
        holds,
    }
}

impl EquilibriumReport {
    /// Every criterion with its value and threshold, on one line.
    pub fn criteria(&self) -> String {
        let c = |k: &Criterion| {
            format!(
                "{:.2e} {} {:.0e}",
                k.value,
                if k.holds { "<" } else { "≥" },
                k.threshold
            )
        };
        format!(
            "KE/grain {}, force {}, torque {}, sliding {}, at rolling cap {}, substrate vertical {}, horizontal {}",
            c(&self.kinetic_energy),
            c(&self.force),
            c(&self.torque),
            self.sliding,
            self.rolling_at_cap,
            c(&self.substrate_vertical),
            c(&self.substrate_horizontal)
        )
    }

    /// One line: which criteria fail and by how much (empty list when all hold).
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        let mut c = |name: &str, k: &Criterion| {
            if !k.holds {
                parts.push(format!("{name} {:.2e} ≥ {:.0e}", k.value, k.threshold));
            }
        };
        c("KE/grain", &self.kinetic_energy);
        c("force", &self.force);
        c("torque", &self.torque);
        c("substrate vertical", &self.substrate_vertical);
        c("substrate horizontal", &self.substrate_horizontal);
        if self.sliding > 0 {
            parts.push(format!("{} sliding", self.sliding));
        }
        if self.rolling_at_cap > 0 {
            parts.push(format!("{} at rolling cap", self.rolling_at_cap));
        }
        if parts.is_empty() {
            "equilibrium".into()
        } else {
            parts.join(", ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::GrainSpec;

    /// One grain of mass 1 resting on one substrate grain, forces set by hand.
    fn resting(fy: f64) -> (Grains, ContactStats) {
        let mut g = Grains::new();
        g.push(&GrainSpec::at_rest([0.0, 0.55], 0.5, 1.0, false));
        g.push(&GrainSpec::at_rest([0.0, 0.0], 0.05, 0.0, true));
        g.fy[0] = fy;
        let stats = ContactStats {
            contacts: 1,
            force_on_fixed: [0.0, -fy],
            ..Default::default()
        };
        (g, stats)
    }

    #[test]
    fn a_balanced_grain_is_at_equilibrium() {
        let (g, s) = resting(1.0);
        let r = check(&g, &s, [0.0, -1.0], 0.0, &EquilibriumConfig::default());
        assert!(r.holds, "{r:?}");
        assert_eq!(r.weight, 1.0);
        assert_eq!(r.summary(), "equilibrium");
    }

    #[test]
    fn each_criterion_can_fail_alone() {
        let cfg = EquilibriumConfig::default();
        // Unbalanced by 2e-4 of the weight: criterion 2 and 4 fail.
        let (g, s) = resting(1.0 + 2e-4);
        let r = check(&g, &s, [0.0, -1.0], 0.0, &cfg);
        assert!(!r.force.holds && r.kinetic_energy.holds && !r.holds);
        assert!((r.force.value - 2e-4).abs() < 1e-12);
        // Moving grain: criterion 1.
        let (mut g, s) = resting(1.0);
        g.vx[0] = 1e-3;
        let r = check(&g, &s, [0.0, -1.0], 0.0, &cfg);
        assert!(!r.kinetic_energy.holds && r.force.holds && !r.holds);
        // Torque.
        let (mut g, s) = resting(1.0);
        g.torque[0] = 2e-4;
        assert!(!check(&g, &s, [0.0, -1.0], 0.0, &cfg).torque.holds);
        // A sliding contact: criterion 3.
        let (g, mut s) = resting(1.0);
        s.sliding = 1;
        let r = check(&g, &s, [0.0, -1.0], 0.0, &cfg);
        assert!(!r.caps_hold && !r.holds && r.summary().contains("sliding"));
        // Substrate reaction off (the grain pushed by something else): criterion 4 alone.
        let (g, mut s) = resting(1.0);
        s.force_on_fixed = [0.01, -0.5];
        let r = check(&g, &s, [0.0, -1.0], 0.0, &cfg);
        assert!(!r.substrate_vertical.holds && !r.substrate_horizontal.holds && r.force.holds);
        assert!((r.substrate_vertical.value - 0.5).abs() < 1e-12);
    }

    #[test]
    fn nan_is_never_equilibrium() {
        let (mut g, s) = resting(1.0);
        g.fx[0] = f64::NAN;
        assert!(!check(&g, &s, [0.0, -1.0], 0.0, &EquilibriumConfig::default()).holds);
    }
}
