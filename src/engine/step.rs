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
//! The first three stages run as one pass over the grains ([`advance_on`]), which also packs them for the force
//! loop; the last is [`half_kick_on`].
//!
//! [`velocity_verlet`] strings the stages together for any engine that provides the two engine-specific ones through
//! [`Stages`], and keeps the clock and the stage timers in one place.

use std::time::Instant;

use rayon::prelude::*;

use crate::engine::pair::GrainHot;
use crate::engine::{vex, StageTimes};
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

/// What [`Stages::parts`] lends the integration stages: the grains, the force loop's packed view of them
/// (written by [`advance_on`]), the clock and the pool.
pub type Parts<'a> = (
    &'a mut Grains,
    &'a mut Packed,
    &'a mut Clock,
    Option<&'a rayon::ThreadPool>,
);

/// The engine-specific stages of a step; everything else is [`velocity_verlet`].
pub trait Stages {
    /// The grain state, the packed view of the force loop, the clock and the thread pool the integration loops may use
    /// (`None`: serial; the engine's force-loop pool otherwise).
    fn parts(&mut self) -> Parts<'_>;
    /// Refreshes the pair list if the grains moved far enough; `max_drift2` is the largest squared
    /// displacement of this step's drift.
    fn detect_stage(&mut self, max_drift2: f64);
    /// Contact forces at the current positions, histories advanced over `dt`.
    fn force_stage(&mut self, dt: f64);
}

/// One velocity-Verlet step: `half_kick → drift → predict` (one pass, [`advance_on`]) `→ detect → forces →
/// half_kick`.
pub fn velocity_verlet<S: Stages>(engine: &mut S) {
    let t0 = Instant::now();
    let (g, hot, clock, pool) = engine.parts();
    let (dt, gravity) = (clock.dt, clock.gravity);
    let (max_drift2, placed) = advance_on(g, dt, gravity, hot, pool);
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
        let columns = [&g.fx, &g.fy, &g.torque, &g.inv_mass, &g.inv_inertia];
        Self::columns(columns.map(|c| &c[..]), g.loads.as_ref(), n)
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

    /// The scaled accelerations h (F/m + g)_x, h (F/m + g)_y, h τ/I of the `N` grains from `s` (F, τ with the
    /// loads): one expression for the kick and the prediction, hence the same bits in every loop.
    #[inline(always)]
    fn group<const N: usize>(&self, s: usize, h: f64, gravity: [f64; 2]) -> [[f64; N]; 3] {
        let at = |c: &'a [f64]| -> &'a [f64; N] { group_of(c, s) };
        let (fx, fy, torque) = (at(self.fx), at(self.fy), at(self.torque));
        let (inv_m, inv_i) = (at(self.inv_m), at(self.inv_i));
        let mut a = [[0.0; N]; 3];
        match self.loads {
            None => {
                for k in 0..N {
                    a[0][k] = h * (fx[k] * inv_m[k] + gravity[0]);
                    a[1][k] = h * (fy[k] * inv_m[k] + gravity[1]);
                    a[2][k] = h * torque[k] * inv_i[k];
                }
            }
            Some([lx, ly, lt]) => {
                let (lx, ly, lt) = (at(lx), at(ly), at(lt));
                for k in 0..N {
                    a[0][k] = h * ((fx[k] + lx[k]) * inv_m[k] + gravity[0]);
                    a[1][k] = h * ((fy[k] + ly[k]) * inv_m[k] + gravity[1]);
                    a[2][k] = h * (torque[k] + lt[k]) * inv_i[k];
                }
            }
        }
        a
    }

    /// Runs `pass` over every grain of the range, [`GROUP`] grains at a time and the rest one by one, each
    /// group with its [`Self::group`] accelerations; compiled with AVX where the machine has it
    /// ([`vex::run`]). Returns the pass, with what it gathered.
    #[inline(always)]
    fn run<P: GroupPass>(self, h: f64, gravity: [f64; 2], pass: P) -> P {
        vex::run(Groups {
            acc: self,
            h,
            gravity,
            pass,
        })
    }
}

/// Grains per group of the integration passes ([`GroupPass`]): each stage of a pass runs over a group's
/// grains in one short loop of fixed length, which the compiler evaluates two (SSE2) or four (AVX) grains per
/// instruction, every grain's operations and their order unchanged, hence the same bits as grain by grain.
/// Bench heap, callgrind, per free grain: `advance_on` 67 → 35 instructions, `half_kick_on` 17 → 9 (groups of 4:
/// 61 and 13, every group paying its index checks; 8: 50 and 9; 32: 37 and 9). In time (blocks alternating
/// with the code before, grain by grain, in one run): the integration stage 0.61× at 10⁵ grains, where
/// the passes stream from memory, 0.89× on a clogged L = 100 discharge, 0.96× on the bench heap, whose
/// grains stay in cache and whose stores bound the pass (docs/SPEED.md, "Session 11").
const GROUP: usize = 16;

/// The `N` entries of `c` from `s`, as an array (the group's loops then check no index).
#[inline(always)]
fn group_of<T, const N: usize>(c: &[T], s: usize) -> &[T; N] {
    c[s..s + N].try_into().expect("a whole group")
}

/// [`group_of`], writable.
#[inline(always)]
fn group_of_mut<T, const N: usize>(c: &mut [T], s: usize) -> &mut [T; N] {
    (&mut c[s..s + N]).try_into().expect("a whole group")
}

/// An integration pass over groups of free grains ([`Accel::run`]).
trait GroupPass {
    /// The `N` grains from `s`, with their scaled accelerations `a` ([`Accel::group`]).
    fn group<const N: usize>(&mut self, s: usize, a: [[f64; N]; 3]);
}

/// [`Accel::run`] as [`vex::run`] compiles it.
struct Groups<'a, P> {
    acc: Accel<'a>,
    h: f64,
    gravity: [f64; 2],
    pass: P,
}

impl<P: GroupPass> vex::Body for Groups<'_, P> {
    type Out = P;

    #[inline(always)]
    fn run(self) -> P {
        let Self {
            acc,
            h,
            gravity,
            mut pass,
        } = self;
        let n = acc.fx.len();
        let whole = n - n % GROUP;
        for s in (0..whole).step_by(GROUP) {
            pass.group::<GROUP>(s, acc.group::<GROUP>(s, h, gravity));
        }
        for s in whole..n {
            pass.group::<1>(s, acc.group::<1>(s, h, gravity));
        }
        pass
    }
}

/// The last kick of a step ([`half_kick_on`]) over one range of free grains: `v` holds its `[v_x, v_y, ω]`.
struct Kick<'a> {
    v: [&'a mut [f64]; 3],
    /// Every new v and ω so far is finite.
    moved: bool,
}

impl GroupPass for Kick<'_> {
    #[inline(always)]
    fn group<const N: usize>(&mut self, s: usize, a: [[f64; N]; 3]) {
        let [vx, vy, omega] = &mut self.v;
        let [vx, vy, omega] = [vx, vy, omega].map(|c| group_of_mut::<_, N>(c, s));
        self.moved &= kick(vx, vy, omega, a);
    }
}

/// v += a for one group (`a`: the scaled accelerations); whether every new v and ω is finite. The columns
/// come as separate borrows so that the compiler knows they do not overlap (and can evaluate several grains
/// at once).
#[inline(always)]
fn kick<const N: usize>(
    vx: &mut [f64; N],
    vy: &mut [f64; N],
    omega: &mut [f64; N],
    [ax, ay, aw]: [[f64; N]; 3],
) -> bool {
    let mut finite = [true; N];
    for k in 0..N {
        vx[k] += ax[k];
        vy[k] += ay[k];
        omega[k] += aw[k];
        // v_x + v_y + ω is finite iff all three are (short of an overflow near 1e308).
        finite[k] = (vx[k] + vy[k] + omega[k]).is_finite();
    }
    finite.iter().fold(true, |all, &f| all & f)
}

/// The last stage of a step: v += (dt/2) (F/m + g), ω += (dt/2) τ/I for the free grains (F, τ: contact sums
/// plus external loads), over chunks of grains in `pool` when it is worth it (every grain's update is
/// independent, so the bits do not depend on the split). Returns whether every new v and ω is finite (a
/// non-finite force or torque makes them so).
pub fn half_kick_on(
    g: &mut Grains,
    dt: f64,
    gravity: [f64; 2],
    pool: Option<&rayon::ThreadPool>,
) -> bool {
    let (h, n) = (0.5 * dt, g.n_free);
    let pool = usable(pool, n);
    let (acc, [_, _, _, vx, vy, omega]) = split(g);
    let kick_range = |acc: Accel, vx: &mut [f64], vy: &mut [f64], omega: &mut [f64]| {
        let pass = Kick {
            v: [vx, vy, omega],
            moved: true,
        };
        acc.run(h, gravity, pass).moved
    };
    match pool {
        None => kick_range(acc, vx, vy, omega),
        Some(pool) => pool.install(|| {
            vx.par_chunks_mut(CHUNK)
                .zip(vy.par_chunks_mut(CHUNK))
                .zip(omega.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, ((vx, vy), omega))| {
                    kick_range(acc.range(c * CHUNK, vx.len()), vx, vy, omega)
                })
                .reduce(|| true, |a, b| a && b)
        }),
    }
}

/// The first half of a step for the free grains — `half_kick`, `drift`, `predict` of the module docs — and
/// the packing of every slot for the force loop ([`GrainHot`]: x, v(t + dt/2), v*(t + dt)), in one pass per
/// grain instead of four: each grain's (dt/2) a(t) is computed once ([`Accel::group`]) and used by the kick and
/// the prediction, which formed it from the same expression, so the bits are those of the separate stages.
/// The fixed slots are packed as they are, with zero predicted velocities, when they changed ([`Packed`]).
/// Over chunks of grains in `pool` when it is worth it (each grain is independent; the maximum and the flag do
/// not depend on the order in which the chunks are combined). Returns the largest squared displacement (for
/// the skin check) and whether every new x, y is finite.
pub fn advance_on(
    g: &mut Grains,
    dt: f64,
    gravity: [f64; 2],
    packed: &mut Packed,
    pool: Option<&rayon::ThreadPool>,
) -> (f64, bool) {
    let (h, n) = (0.5 * dt, g.n_free);
    let pool = usable(pool, n);
    let free = packed.free_slots(g);
    let (acc, moving) = split(g);
    match pool {
        None => advance_range(moving, free, acc, h, dt, gravity),
        Some(pool) => pool.install(|| {
            let [x, y, angle, vx, vy, omega] = moving;
            (
                x.par_chunks_mut(CHUNK),
                y.par_chunks_mut(CHUNK),
                angle.par_chunks_mut(CHUNK),
                vx.par_chunks_mut(CHUNK),
                vy.par_chunks_mut(CHUNK),
                omega.par_chunks_mut(CHUNK),
                free.par_chunks_mut(CHUNK),
            )
                .into_par_iter()
                .enumerate()
                .map(|(c, (x, y, angle, vx, vy, omega, hot))| {
                    let acc = acc.range(c * CHUNK, x.len());
                    advance_range([x, y, angle, vx, vy, omega], hot, acc, h, dt, gravity)
                })
                .reduce(|| (0.0, true), |a, b| (a.0.max(b.0), a.1 && b.1))
        }),
    }
}

/// The force loop's view at t = 0, before any step: every slot packed ([`GrainHot`]) with the prediction over
/// dt = 0, v* = v(0) + 0 · a(0) (MODEL §4.1: the dashpots see v(0) itself), positions and velocities untouched.
pub fn pack_initial(g: &Grains, gravity: [f64; 2], packed: &mut Packed) {
    let n = g.n_free;
    let free = packed.free_slots(g);
    let (x, y) = (&g.x[..n], &g.y[..n]);
    let (vx, vy, omega) = (&g.vx[..n], &g.vy[..n], &g.omega[..n]);
    Accel::of(g, n).run(
        0.0,
        gravity,
        Pack {
            at: [x, y, vx, vy, omega],
            hot: free,
        },
    );
}

/// The packing of [`pack_initial`]: `at` holds the free grains' `[x, y, v_x, v_y, ω]`.
struct Pack<'a> {
    at: [&'a [f64]; 5],
    hot: &'a mut [GrainHot],
}

impl GroupPass for Pack<'_> {
    #[inline(always)]
    fn group<const N: usize>(&mut self, s: usize, [ax, ay, aw]: [[f64; N]; 3]) {
        let [x, y, vx, vy, omega] = self.at.map(|c| group_of::<_, N>(c, s));
        let hot = group_of_mut::<_, N>(self.hot, s);
        for k in 0..N {
            hot[k] =
                GrainHot::predicted(x[k], y[k], [vx[k], vy[k], omega[k]], [ax[k], ay[k], aw[k]]);
        }
    }
}

/// The grains as the force loop reads them: every slot packed into one cache line ([`GrainHot`]). The free
/// slots are written at every step by [`advance_on`]. The fixed ones never move, so they are packed only when
/// the slots have changed: every change of slots goes through the pair list's `detach` (the list is by
/// slot), which calls [`Packed::slots_changed`].
#[derive(Clone, Debug, Default)]
pub struct Packed {
    slots: Vec<GrainHot>,
    /// The fixed slots hold the fixed grains of the current slots.
    fixed_current: bool,
}

impl Packed {
    /// Every slot, packed.
    pub fn slots(&self) -> &[GrainHot] {
        &self.slots
    }

    /// The slots are about to change: the fixed ones are packed again at the next step.
    pub fn slots_changed(&mut self) {
        self.fixed_current = false;
    }

    /// One packed slot per slot of `g`, the fixed ones packed if they changed; returns the free slots for
    /// the caller to write.
    fn free_slots(&mut self, g: &Grains) -> &mut [GrainHot] {
        let n = g.n_free;
        self.fixed_current &= self.slots.len() == g.len();
        self.slots.resize(g.len(), GrainHot::default());
        let (free, fixed) = self.slots.split_at_mut(n);
        if !self.fixed_current {
            pack_fixed(g, fixed);
            self.fixed_current = true;
        }
        // A change of slots that bypassed `slots_changed` would leave stale fixed grains here; every unit
        // test (the engine contract tests add, remove and replace grains) checks that it did not happen.
        #[cfg(test)]
        {
            let mut fresh = vec![GrainHot::default(); fixed.len()];
            pack_fixed(g, &mut fresh);
            let bits = |h: &GrainHot| [h.x, h.y, h.vx, h.vy, h.omega].map(f64::to_bits);
            let same = fresh
                .iter()
                .zip(fixed.iter())
                .all(|(a, b)| bits(a) == bits(b));
            assert!(same, "fixed slots changed without Packed::slots_changed");
        }
        free
    }
}

/// Packs the fixed slots (those after `n_free`) into `fixed`: position and velocity as stored, zero predicted
/// velocity (a fixed grain is never kicked).
fn pack_fixed(g: &Grains, fixed: &mut [GrainHot]) {
    let s = g.n_free;
    let (x, y) = (&g.x[s..], &g.y[s..]);
    let (vx, vy, omega) = (&g.vx[s..], &g.vy[s..], &g.omega[s..]);
    for (k, h) in fixed.iter_mut().enumerate() {
        *h = GrainHot {
            x: x[k],
            y: y[k],
            vx: vx[k],
            vy: vy[k],
            omega: omega[k],
            ..GrainHot::default()
        };
    }
}

/// Split borrows of the free grains of `g`: what the kicks and the prediction read ([`Accel`]) and what the
/// kicks and the drift write, `[x, y, θ, v_x, v_y, ω]`.
fn split(g: &mut Grains) -> (Accel<'_>, [&mut [f64]; 6]) {
    let n = g.n_free;
    let Grains {
        x,
        y,
        angle,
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
    let moving = [x, y, angle, vx, vy, omega].map(|c| &mut c[..n]);
    (acc, moving)
}

/// Kick, drift, predict and pack every grain of one range of free grains, in that order per grain: `moving`
/// holds its `[x, y, θ, v_x, v_y, ω]` ([`split`]), `hot` its packed slots, `acc` the same range. Returns the
/// largest squared displacement and whether every new x, y is finite.
fn advance_range(
    moving: [&mut [f64]; 6],
    hot: &mut [GrainHot],
    acc: Accel,
    h: f64,
    dt: f64,
    gravity: [f64; 2],
) -> (f64, bool) {
    let pass = Advance {
        moving,
        hot,
        dt,
        max2: 0.0,
        placed: true,
    };
    let done = acc.run(h, gravity, pass);
    (done.max2, done.placed)
}

/// The pass of [`advance_range`], with the largest squared displacement and the finiteness of the positions
/// so far.
struct Advance<'a> {
    moving: [&'a mut [f64]; 6],
    hot: &'a mut [GrainHot],
    dt: f64,
    max2: f64,
    placed: bool,
}

impl GroupPass for Advance<'_> {
    #[inline(always)]
    fn group<const N: usize>(&mut self, s: usize, a: [[f64; N]; 3]) {
        let [x, y, angle, vx, vy, omega] = &mut self.moving;
        let [x, y, angle, vx, vy, omega] =
            [x, y, angle, vx, vy, omega].map(|c| group_of_mut::<_, N>(c, s));
        let hot = group_of_mut::<_, N>(self.hot, s);
        let (d2, placed) = advance(x, y, angle, vx, vy, omega, hot, a, self.dt);
        // The largest of the squares in any order (f64::max passes over a NaN either way).
        self.max2 = d2.iter().fold(self.max2, |m, &d| m.max(d));
        self.placed &= placed;
    }
}

/// Kick, drift, predict and pack one group (`a`: the scaled accelerations); returns each grain's squared
/// displacement and whether every new x, y is finite. Separate borrows, as in [`kick`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn advance<const N: usize>(
    x: &mut [f64; N],
    y: &mut [f64; N],
    angle: &mut [f64; N],
    vx: &mut [f64; N],
    vy: &mut [f64; N],
    omega: &mut [f64; N],
    hot: &mut [GrainHot; N],
    [ax, ay, aw]: [[f64; N]; 3],
    dt: f64,
) -> ([f64; N], bool) {
    let (mut d2, mut finite) = ([0.0; N], [true; N]);
    for k in 0..N {
        // half_kick: v(t + dt/2) = v(t) + (dt/2) a(t)
        vx[k] += ax[k];
        vy[k] += ay[k];
        omega[k] += aw[k];
        // drift: x(t + dt) = x(t) + dt v(t + dt/2), θ += dt ω
        let (dx, dy) = (dt * vx[k], dt * vy[k]);
        x[k] += dx;
        y[k] += dy;
        angle[k] += dt * omega[k];
        d2[k] = dx * dx + dy * dy;
        finite[k] = (x[k] + y[k]).is_finite();
    }
    // predict: v*(t + dt) = v(t + dt/2) + (dt/2) a(t), packed with the new position
    for k in 0..N {
        hot[k] = GrainHot::predicted(x[k], y[k], [vx[k], vy[k], omega[k]], [ax[k], ay[k], aw[k]]);
    }
    (d2, finite.iter().fold(true, |all, &f| all & f))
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

    /// (dt/2) (F/m + g) and (dt/2) τ/I of slot `i` (F, τ with the loads), written out.
    fn accel_of(g: &Grains, i: usize, h: f64, gravity: [f64; 2]) -> [f64; 3] {
        let l = g.loads.as_ref();
        let l = l.map_or([0.0; 3], |l| [l.fx[i], l.fy[i], l.torque[i]]);
        [
            h * ((g.fx[i] + l[0]) * g.inv_mass[i] + gravity[0]),
            h * ((g.fy[i] + l[1]) * g.inv_mass[i] + gravity[1]),
            h * (g.torque[i] + l[2]) * g.inv_inertia[i],
        ]
    }

    /// The kick v += (dt/2) a of every free grain as a plain loop.
    fn kick_one_by_one(g: &mut Grains, dt: f64, gravity: [f64; 2]) {
        for i in 0..g.n_free {
            let a = accel_of(g, i, 0.5 * dt, gravity);
            g.vx[i] += a[0];
            g.vy[i] += a[1];
            g.omega[i] += a[2];
        }
    }

    /// The stages of the module docs as plain loops, one after the other, and the packing: the reference that
    /// the one pass of [`advance_on`] must match bit for bit. Returns the largest squared displacement, the
    /// finiteness of the positions and the packed slots.
    fn stages_one_by_one(g: &mut Grains, dt: f64, gravity: [f64; 2]) -> (f64, bool, Vec<GrainHot>) {
        let (h, n) = (0.5 * dt, g.n_free);
        let accel = |g: &Grains, i: usize| accel_of(g, i, h, gravity);
        kick_one_by_one(g, dt, gravity);
        let (mut max2, mut placed) = (0.0_f64, true);
        for i in 0..n {
            let (dx, dy) = (dt * g.vx[i], dt * g.vy[i]);
            g.x[i] += dx;
            g.y[i] += dy;
            g.angle[i] += dt * g.omega[i];
            max2 = max2.max(dx * dx + dy * dy);
            placed &= (g.x[i] + g.y[i]).is_finite();
        }
        let hot = (0..g.len())
            .map(|i| {
                let pred = |v: f64, a: f64| if i < n { v + a } else { 0.0 };
                let a = if i < n { accel(g, i) } else { [0.0; 3] };
                GrainHot {
                    x: g.x[i],
                    y: g.y[i],
                    vx: g.vx[i],
                    vy: g.vy[i],
                    omega: g.omega[i],
                    pvx: pred(g.vx[i], a[0]),
                    pvy: pred(g.vy[i], a[1]),
                    pomega: pred(g.omega[i], a[2]),
                }
            })
            .collect();
        (max2, placed, hot)
    }

    /// Every field of every packed slot, bit for bit.
    fn same_bits(a: &[GrainHot], b: &[GrainHot]) -> bool {
        let bits = |h: &GrainHot| {
            [h.x, h.y, h.vx, h.vy, h.omega, h.pvx, h.pvy, h.pomega].map(f64::to_bits)
        };
        a.len() == b.len() && a.iter().zip(b).all(|(a, b)| bits(a) == bits(b))
    }

    /// The one pass of [`advance_on`] gives the bits of the stages one by one, serially and over any split into
    /// chunks (here 16 grains, 2 and 3 threads), with and without loads: state, packed slots, the maximum drift
    /// and the flag. [`pack_initial`] is the packing of a step over dt = 0.
    #[test]
    fn one_pass_is_the_stages_one_by_one_in_any_split() {
        for loads in [false, true] {
            let (dt, gravity) = (1e-3, [0.0, -1.0]);
            let mut reference = grains(loads);
            let (max2, placed, hot) = stages_one_by_one(&mut reference, dt, gravity);
            let pools = [2, 3].map(|threads| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
            });
            for pool in [None, Some(&pools[0]), Some(&pools[1])] {
                let mut g = grains(loads);
                let mut packed = Packed::default();
                let (m, p) = advance_on(&mut g, dt, gravity, &mut packed, pool);
                assert_eq!((m.to_bits(), p), (max2.to_bits(), placed));
                assert_eq!(g.state_hash(), reference.state_hash(), "{pool:?}");
                assert!(same_bits(packed.slots(), &hot), "{pool:?}");
                // The last kick, on the new forces of a step.
                let mut kicked = reference.clone();
                for s in 0..g.len() {
                    g.fx[s] = -g.fx[s] * 0.5;
                    kicked.fx[s] = g.fx[s];
                }
                assert!(half_kick_on(&mut g, dt, gravity, pool));
                kick_one_by_one(&mut kicked, dt, gravity);
                assert_eq!(g.state_hash(), kicked.state_hash(), "{pool:?}");
            }
            let mut at_rest = grains(loads);
            let (_, _, hot0) = stages_one_by_one(&mut at_rest, 0.0, gravity);
            let mut packed = Packed::default();
            pack_initial(&grains(loads), gravity, &mut packed);
            assert!(same_bits(packed.slots(), &hot0));
        }
    }

    /// A non-finite velocity or position is reported whatever the split, in a whole group of [`GROUP`] grains
    /// and among the last grains (900 free: 56 groups and 4 grains one by one).
    #[test]
    fn a_non_finite_grain_is_caught_in_any_split() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        assert_eq!(grains(false).n_free % GROUP, 4);
        for pool in [None, Some(&pool)] {
            for slot in [517, 733, 898] {
                let mut g = grains(false);
                g.fx[slot] = f64::INFINITY;
                assert!(!half_kick_on(&mut g, 1e-3, [0.0, -1.0], pool));
                let mut g = grains(false);
                g.vx[slot] = f64::NAN;
                let mut packed = Packed::default();
                assert!(!advance_on(&mut g, 1e-3, [0.0, -1.0], &mut packed, pool).1);
            }
            let mut g = grains(false);
            assert!(half_kick_on(&mut g, 1e-3, [0.0, -1.0], pool));
            assert!(advance_on(&mut g, 1e-3, [0.0, -1.0], &mut Packed::default(), pool).1);
        }
    }
}
