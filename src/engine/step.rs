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

use rayon::prelude::*;

use crate::engine::StageTimes;
use crate::state::{Grains, Loads};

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

/// What [`Stages::parts`] lends the integration stages.
pub type Parts<'a> = (
    &'a mut Grains,
    &'a mut Predicted,
    &'a mut Clock,
    Option<&'a rayon::ThreadPool>,
);

/// The engine-specific stages of a step; everything else is [`velocity_verlet`].
pub trait Stages {
    /// The grain state, the predicted velocities, the clock and the thread pool the integration loops may use
    /// (`None`: serial; the engine's force-loop pool otherwise).
    fn parts(&mut self) -> Parts<'_>;
    /// Refreshes the pair list if the grains moved far enough; `max_drift2` is the largest squared
    /// displacement of this step's drift.
    fn detect_stage(&mut self, max_drift2: f64);
    /// Contact forces at the current positions, histories advanced over `dt`.
    fn force_stage(&mut self, dt: f64);
}

/// One velocity-Verlet step: `half_kick → drift → predict → detect → forces → half_kick`.
pub fn velocity_verlet<S: Stages>(engine: &mut S) {
    let t0 = Instant::now();
    let (g, pred, clock, pool) = engine.parts();
    let (dt, gravity) = (clock.dt, clock.gravity);
    half_kick_on(g, dt, gravity, pool);
    let (max_drift2, placed) = drift_on(g, dt, pool);
    predict_on(g, dt, gravity, pred, pool);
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
    let (g, _, clock, pool) = engine.parts();
    let moved = half_kick_on(g, dt, gravity, pool);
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

/// Free grains from which the integration loops run in parallel (below, the split costs more than it saves).
const PAR_MIN_GRAINS: usize = if cfg!(test) { 64 } else { 16_384 };

/// Grains per parallel chunk of the integration loops (and of the budget check, `VerletList::measure`).
pub(crate) const CHUNK: usize = if cfg!(test) { 16 } else { 4096 };

/// The pool the integration loops (and the native pair search) may use: `pool` when there are enough free
/// grains and the caller is not already inside a rayon task (a sweep's tasks fill the machine).
pub(crate) fn usable(
    pool: Option<&rayon::ThreadPool>,
    n_free: usize,
) -> Option<&rayon::ThreadPool> {
    pool.filter(|_| n_free >= PAR_MIN_GRAINS && rayon::current_thread_index().is_none())
}

/// The read-only columns of the kick and the prediction, over a range of free grains.
#[derive(Clone, Copy)]
struct Accel<'a> {
    fx: &'a [f64],
    fy: &'a [f64],
    torque: &'a [f64],
    inv_m: &'a [f64],
    inv_i: &'a [f64],
    /// External loads (fx, fy, torque), if any.
    loads: Option<[&'a [f64]; 3]>,
}

impl<'a> Accel<'a> {
    /// The columns of the first `n` grains of `g`.
    fn of(g: &'a Grains, n: usize) -> Self {
        let Grains {
            fx,
            fy,
            torque,
            inv_mass,
            inv_inertia,
            loads,
            ..
        } = g;
        Self::columns([fx, fy, torque, inv_mass, inv_inertia], loads.as_ref(), n)
    }

    /// The first `n` entries of the force, torque and inverse-inertia columns (in that order) and the loads.
    fn columns(c: [&'a [f64]; 5], loads: Option<&'a Loads>, n: usize) -> Self {
        Self {
            fx: &c[0][..n],
            fy: &c[1][..n],
            torque: &c[2][..n],
            inv_m: &c[3][..n],
            inv_i: &c[4][..n],
            loads: loads.map(|l| [&l.fx[..n], &l.fy[..n], &l.torque[..n]]),
        }
    }

    /// The grains `start..start + len`.
    fn range(self, start: usize, len: usize) -> Self {
        let r = start..start + len;
        Self {
            fx: &self.fx[r.clone()],
            fy: &self.fy[r.clone()],
            torque: &self.torque[r.clone()],
            inv_m: &self.inv_m[r.clone()],
            inv_i: &self.inv_i[r.clone()],
            loads: self.loads.map(|l| l.map(|c| &c[r.clone()])),
        }
    }

    /// Calls `each(i, h (F/m + g)_x, h (F/m + g)_y, h τ/I)` for every grain `i` of the range (F, τ with the
    /// loads): one expression for the kick and the prediction, hence the same bits in the serial and the
    /// parallel loops.
    #[inline(always)]
    fn apply(self, h: f64, gravity: [f64; 2], mut each: impl FnMut(usize, f64, f64, f64)) {
        let n = self.fx.len();
        let (fx, fy, torque) = (&self.fx[..n], &self.fy[..n], &self.torque[..n]);
        let (inv_m, inv_i) = (&self.inv_m[..n], &self.inv_i[..n]);
        match self.loads {
            None => {
                for i in 0..n {
                    each(
                        i,
                        h * (fx[i] * inv_m[i] + gravity[0]),
                        h * (fy[i] * inv_m[i] + gravity[1]),
                        h * torque[i] * inv_i[i],
                    );
                }
            }
            Some([lx, ly, lt]) => {
                let (lx, ly, lt) = (&lx[..n], &ly[..n], &lt[..n]);
                for i in 0..n {
                    each(
                        i,
                        h * ((fx[i] + lx[i]) * inv_m[i] + gravity[0]),
                        h * ((fy[i] + ly[i]) * inv_m[i] + gravity[1]),
                        h * (torque[i] + lt[i]) * inv_i[i],
                    );
                }
            }
        }
    }
}

/// v += (dt/2) (F/m + g), ω += (dt/2) τ/I for the free grains (F, τ: contact sums plus external loads).
/// Returns whether every new v and ω is finite (a non-finite force or torque makes them so).
pub fn half_kick(g: &mut Grains, dt: f64, gravity: [f64; 2]) -> bool {
    half_kick_on(g, dt, gravity, None)
}

/// [`half_kick`], over chunks of grains in `pool` when it is worth it: every grain's update is independent,
/// so the bits do not depend on the split.
pub fn half_kick_on(
    g: &mut Grains,
    dt: f64,
    gravity: [f64; 2],
    pool: Option<&rayon::ThreadPool>,
) -> bool {
    let (h, n) = (0.5 * dt, g.n_free);
    let pool = usable(pool, n);
    // Split borrows: the velocities are written, the forces and inverse inertias read.
    let Grains {
        vx,
        vy,
        omega,
        fx,
        fy,
        torque,
        inv_mass,
        inv_inertia,
        loads,
        ..
    } = g;
    let acc = Accel::columns([fx, fy, torque, inv_mass, inv_inertia], loads.as_ref(), n);
    let (vx, vy, omega) = (&mut vx[..n], &mut vy[..n], &mut omega[..n]);
    // v_x + v_y + ω is finite iff all three are (short of an overflow near 1e308); reading only.
    let kick = |acc: Accel, vx: &mut [f64], vy: &mut [f64], omega: &mut [f64]| {
        let mut moved = true;
        acc.apply(h, gravity, |i, ax, ay, aw| {
            vx[i] += ax;
            vy[i] += ay;
            omega[i] += aw;
            moved &= (vx[i] + vy[i] + omega[i]).is_finite();
        });
        moved
    };
    match pool {
        None => kick(acc, vx, vy, omega),
        Some(pool) => pool.install(|| {
            vx.par_chunks_mut(CHUNK)
                .zip(vy.par_chunks_mut(CHUNK))
                .zip(omega.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, ((vx, vy), omega))| kick(acc.range(c * CHUNK, vx.len()), vx, vy, omega))
                .reduce(|| true, |a, b| a && b)
        }),
    }
}

/// x += dt v, θ += dt ω for the free grains. Returns the largest squared displacement (for skin checks) and
/// whether every new x, y is finite.
pub fn drift(g: &mut Grains, dt: f64) -> (f64, bool) {
    drift_on(g, dt, None)
}

/// [`drift`], over chunks of grains in `pool` when it is worth it (the maximum and the finiteness flag do not
/// depend on the order in which the chunks are combined).
pub fn drift_on(g: &mut Grains, dt: f64, pool: Option<&rayon::ThreadPool>) -> (f64, bool) {
    let n = g.n_free;
    let pool = usable(pool, n);
    let (x, y, angle) = (&mut g.x[..n], &mut g.y[..n], &mut g.angle[..n]);
    let (vx, vy, omega) = (&g.vx[..n], &g.vy[..n], &g.omega[..n]);
    let advance = |x: &mut [f64], y: &mut [f64], angle: &mut [f64], s: usize| {
        let m = x.len();
        let (y, angle) = (&mut y[..m], &mut angle[..m]);
        let (vx, vy, omega) = (&vx[s..s + m], &vy[s..s + m], &omega[s..s + m]);
        let mut max2: f64 = 0.0;
        let mut placed = true;
        for i in 0..m {
            let dx = dt * vx[i];
            let dy = dt * vy[i];
            x[i] += dx;
            y[i] += dy;
            angle[i] += dt * omega[i];
            max2 = max2.max(dx * dx + dy * dy);
            placed &= (x[i] + y[i]).is_finite();
        }
        (max2, placed)
    };
    match pool {
        None => advance(x, y, angle, 0),
        Some(pool) => pool.install(|| {
            x.par_chunks_mut(CHUNK)
                .zip(y.par_chunks_mut(CHUNK))
                .zip(angle.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, ((x, y), angle))| advance(x, y, angle, c * CHUNK))
                .reduce(|| (0.0, true), |a, b| (a.0.max(b.0), a.1 && b.1))
        }),
    }
}

/// v* = v + (dt/2)(F/m + g) with the forces of the previous step, for every slot (zero for fixed grains).
pub fn predict(g: &Grains, dt: f64, gravity: [f64; 2], out: &mut Predicted) {
    predict_on(g, dt, gravity, out, None)
}

/// [`predict`], over chunks of grains in `pool` when it is worth it.
pub fn predict_on(
    g: &Grains,
    dt: f64,
    gravity: [f64; 2],
    out: &mut Predicted,
    pool: Option<&rayon::ThreadPool>,
) {
    let (h, n, m) = (0.5 * dt, g.len(), g.n_free);
    let pool = usable(pool, m);
    out.vx.resize(n, 0.0);
    out.vy.resize(n, 0.0);
    out.omega.resize(n, 0.0);
    let acc = Accel::of(g, m);
    let (vx, vy, omega) = (&g.vx[..m], &g.vy[..m], &g.omega[..m]);
    let (ovx, ovy, ow) = (&mut out.vx[..m], &mut out.vy[..m], &mut out.omega[..m]);
    let fill = |acc: Accel, ovx: &mut [f64], ovy: &mut [f64], ow: &mut [f64], s: usize| {
        acc.apply(h, gravity, |i, ax, ay, aw| {
            ovx[i] = vx[s + i] + ax;
            ovy[i] = vy[s + i] + ay;
            ow[i] = omega[s + i] + aw;
        });
    };
    match pool {
        None => fill(acc, ovx, ovy, ow, 0),
        Some(pool) => pool.install(|| {
            ovx.par_chunks_mut(CHUNK)
                .zip(ovy.par_chunks_mut(CHUNK))
                .zip(ow.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(c, ((ovx, ovy), ow))| {
                    let s = c * CHUNK;
                    fill(acc.range(s, ovx.len()), ovx, ovy, ow, s)
                })
        }),
    }
    for i in m..n {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::GrainSpec;

    /// 1000 grains (every tenth fixed), with velocities and forces from a small LCG, optionally loaded.
    fn grains(loads: bool) -> Grains {
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut g = Grains::new();
        for k in 0..1000 {
            let spec = GrainSpec::at_rest([k as f64, next()], 0.5, 1.0 + next(), k % 10 == 9);
            let id = g.push(&spec);
            if loads && k % 3 == 0 {
                g.set_load(id, [next(), next()], next());
            }
        }
        for s in 0..g.len() {
            (g.vx[s], g.vy[s], g.omega[s]) = (next(), next(), next());
            (g.fx[s], g.fy[s], g.torque[s]) = (1e3 * next(), 1e3 * next(), 1e2 * next());
        }
        g
    }

    /// The integration stages give the same bits over any split into chunks (here 16 grains, 2 and 3 threads)
    /// as the serial loops, with and without loads; the maximum drift and the flags too.
    #[test]
    fn integration_in_parallel_is_the_serial_bits() {
        for loads in [false, true] {
            let (dt, gravity) = (1e-3, [0.0, -1.0]);
            let mut serial = grains(loads);
            let mut pred_s = Predicted::default();
            let k_s = half_kick(&mut serial, dt, gravity);
            let d_s = drift(&mut serial, dt);
            predict(&serial, dt, gravity, &mut pred_s);
            for threads in [2, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let mut par = grains(loads);
                let mut pred_p = Predicted::default();
                let k_p = half_kick_on(&mut par, dt, gravity, Some(&pool));
                let d_p = drift_on(&mut par, dt, Some(&pool));
                predict_on(&par, dt, gravity, &mut pred_p, Some(&pool));
                assert_eq!(k_s, k_p);
                assert_eq!(d_s.0.to_bits(), d_p.0.to_bits());
                assert_eq!(d_s.1, d_p.1);
                assert_eq!(serial.state_hash(), par.state_hash(), "{threads} threads");
                for (a, b) in [
                    (&pred_s.vx, &pred_p.vx),
                    (&pred_s.vy, &pred_p.vy),
                    (&pred_s.omega, &pred_p.omega),
                ] {
                    assert!(a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits()));
                    assert_eq!(a.len(), b.len());
                }
            }
        }
    }

    /// A non-finite velocity or position in one chunk is reported whatever the split.
    #[test]
    fn a_non_finite_grain_is_caught_in_parallel() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut g = grains(false);
        g.fx[517] = f64::INFINITY;
        assert!(!half_kick_on(&mut g, 1e-3, [0.0, -1.0], Some(&pool)));
        let mut g = grains(false);
        g.vx[733] = f64::NAN;
        assert!(!drift_on(&mut g, 1e-3, Some(&pool)).1);
    }
}
