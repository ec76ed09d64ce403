//! Velocity Verlet for translation and rotation (MODEL §4), as the stages every engine's step calls:
//!
//! ```text
//! half_kick   v(t + dt/2) = v(t) + (dt/2) a(t)
//! drift       x(t + dt)   = x(t) + dt v(t + dt/2)
//! predict     v*(t + dt)  = v(t + dt/2) + (dt/2) a(t)      (for the dashpots, see granpile_hooks::law)
//! (detect, forces: engine-specific)  a(t + dt)
//! half_kick   v(t + dt)   = v(t + dt/2) + (dt/2) a(t + dt)
//! ```
//! a = F/m + g for free grains; fixed grains are never touched (they occupy the slots after `n_free`).
//!
//! [`velocity_verlet`] strings the stages together for any engine that provides the two engine-specific ones through
//! [`Stages`], and keeps the clock and the stage timers in one place.

use std::time::Instant;

use crate::engine::StageTimes;
use crate::state::Grains;

/// Time step, gravity, simulated time, steps taken and wall time per stage.
#[derive(Clone, Debug, Default)]
pub struct Clock {
    /// Time step.
    pub dt: f64,
    /// Gravity vector.
    pub gravity: [f64; 2],
    /// Simulated time.
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Wall time per stage.
    pub times: StageTimes,
    /// Set by the step whose end state holds a NaN or an infinity: a position (checked in [`drift`]; that
    /// step then skips detection and forces), or a velocity or angular velocity (checked in the last
    /// [`half_kick`], which also catches a non-finite force or torque). The driver stops the run on it.
    pub nonfinite: bool,
}

impl Clock {
    /// A clock at t = 0.
    pub fn new(dt: f64, gravity: [f64; 2]) -> Self {
        Self {
            dt,
            gravity,
            ..Default::default()
        }
    }
}

/// The engine-specific stages of a step; everything else is [`velocity_verlet`].
pub trait Stages {
    /// The grain state, the predicted velocities and the clock.
    fn parts(&mut self) -> (&mut Grains, &mut Predicted, &mut Clock);
    /// Refreshes the pair list if the grains moved far enough; `max_drift2` is the largest squared
    /// displacement of this step's drift.
    fn detect_stage(&mut self, max_drift2: f64);
    /// Contact forces at the current positions, histories advanced over `dt`.
    fn force_stage(&mut self, dt: f64);
}

/// One velocity-Verlet step: `half_kick → drift → predict → detect → forces → half_kick`.
pub fn velocity_verlet<S: Stages>(engine: &mut S) {
    let t0 = Instant::now();
    let (g, pred, clock) = engine.parts();
    let (dt, gravity) = (clock.dt, clock.gravity);
    half_kick(g, dt, gravity);
    let (max_drift2, placed) = drift(g, dt);
    predict(g, dt, gravity, pred);
    let t1 = Instant::now();
    // Non-finite positions would reach the pair search (cell indices); the run stops on the flag anyway.
    if placed {
        engine.detect_stage(max_drift2);
    }
    let t2 = Instant::now();
    if placed {
        engine.force_stage(dt);
    }
    let t3 = Instant::now();
    let (g, _, clock) = engine.parts();
    let moved = half_kick(g, dt, gravity);
    clock.nonfinite |= !(placed && moved);
    clock.time += dt;
    clock.steps += 1;
    let t4 = Instant::now();
    clock.times.integration += (t1 - t0) + (t4 - t3);
    clock.times.detection += t2 - t1;
    clock.times.forces += t3 - t2;
}

/// Predicted full-step velocities of the free grains (v*, ω*), refreshed each step before the forces.
#[derive(Clone, Debug, Default)]
pub struct Predicted {
    /// v*_x.
    pub vx: Vec<f64>,
    /// v*_y.
    pub vy: Vec<f64>,
    /// ω*.
    pub omega: Vec<f64>,
}

/// v += (dt/2) (F/m + g), ω += (dt/2) τ/I for the free grains (F, τ: contact sums plus external loads).
/// Returns whether every new v and ω is finite (a non-finite force or torque makes them so).
pub fn half_kick(g: &mut Grains, dt: f64, gravity: [f64; 2]) -> bool {
    let h = 0.5 * dt;
    let n = g.n_free;
    // Columns sliced to one length, so that the loops carry no index checks.
    let (vx, vy, omega) = (&mut g.vx[..n], &mut g.vy[..n], &mut g.omega[..n]);
    let (fx, fy, torque) = (&g.fx[..n], &g.fy[..n], &g.torque[..n]);
    let (inv_m, inv_i) = (&g.inv_mass[..n], &g.inv_inertia[..n]);
    // v_x + v_y + ω is finite iff all three are (short of an overflow near 1e308); reading only.
    let mut moved = true;
    match &g.loads {
        None => {
            for i in 0..n {
                vx[i] += h * (fx[i] * inv_m[i] + gravity[0]);
                vy[i] += h * (fy[i] * inv_m[i] + gravity[1]);
                omega[i] += h * torque[i] * inv_i[i];
                moved &= (vx[i] + vy[i] + omega[i]).is_finite();
            }
        }
        Some(l) => {
            let (lx, ly, lt) = (&l.fx[..n], &l.fy[..n], &l.torque[..n]);
            for i in 0..n {
                vx[i] += h * ((fx[i] + lx[i]) * inv_m[i] + gravity[0]);
                vy[i] += h * ((fy[i] + ly[i]) * inv_m[i] + gravity[1]);
                omega[i] += h * (torque[i] + lt[i]) * inv_i[i];
                moved &= (vx[i] + vy[i] + omega[i]).is_finite();
            }
        }
    }
    moved
}

/// x += dt v, θ += dt ω for the free grains. Returns the largest squared displacement (for skin checks) and
/// whether every new x, y is finite.
pub fn drift(g: &mut Grains, dt: f64) -> (f64, bool) {
    let n = g.n_free;
    let (x, y, angle) = (&mut g.x[..n], &mut g.y[..n], &mut g.angle[..n]);
    let (vx, vy, omega) = (&g.vx[..n], &g.vy[..n], &g.omega[..n]);
    let mut max2: f64 = 0.0;
    let mut placed = true;
    for i in 0..n {
        let dx = dt * vx[i];
        let dy = dt * vy[i];
        x[i] += dx;
        y[i] += dy;
        angle[i] += dt * omega[i];
        max2 = max2.max(dx * dx + dy * dy);
        placed &= (x[i] + y[i]).is_finite();
    }
    (max2, placed)
}

/// v* = v + (dt/2)(F/m + g) with the forces of the previous step, for every slot (zero for fixed grains).
pub fn predict(g: &Grains, dt: f64, gravity: [f64; 2], out: &mut Predicted) {
    let h = 0.5 * dt;
    let n = g.len();
    out.vx.resize(n, 0.0);
    out.vy.resize(n, 0.0);
    out.omega.resize(n, 0.0);
    let m = g.n_free;
    let (ovx, ovy, ow) = (&mut out.vx[..m], &mut out.vy[..m], &mut out.omega[..m]);
    let (vx, vy, omega) = (&g.vx[..m], &g.vy[..m], &g.omega[..m]);
    let (fx, fy, torque) = (&g.fx[..m], &g.fy[..m], &g.torque[..m]);
    let (inv_m, inv_i) = (&g.inv_mass[..m], &g.inv_inertia[..m]);
    match &g.loads {
        None => {
            for i in 0..m {
                ovx[i] = vx[i] + h * (fx[i] * inv_m[i] + gravity[0]);
                ovy[i] = vy[i] + h * (fy[i] * inv_m[i] + gravity[1]);
                ow[i] = omega[i] + h * torque[i] * inv_i[i];
            }
        }
        Some(l) => {
            let (lx, ly, lt) = (&l.fx[..m], &l.fy[..m], &l.torque[..m]);
            for i in 0..m {
                ovx[i] = vx[i] + h * ((fx[i] + lx[i]) * inv_m[i] + gravity[0]);
                ovy[i] = vy[i] + h * ((fy[i] + ly[i]) * inv_m[i] + gravity[1]);
                ow[i] = omega[i] + h * (torque[i] + lt[i]) * inv_i[i];
            }
        }
    }
    for i in g.n_free..n {
        out.vx[i] = 0.0;
        out.vy[i] = 0.0;
        out.omega[i] = 0.0;
    }
}

/// Zeroes the contact forces and torques of every slot.
pub fn clear_forces(g: &mut Grains) {
    g.fx.iter_mut().for_each(|f| *f = 0.0);
    g.fy.iter_mut().for_each(|f| *f = 0.0);
    g.torque.iter_mut().for_each(|f| *f = 0.0);
}
