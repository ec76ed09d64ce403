//! Shared scene builders for the physics tests: scenes are built directly from grains and laws so that each
//! test states its analytic set-up in full.
#![allow(dead_code)]

use granpile::engine::{self, Engine, EngineKind, Precision, Setup};
use granpile::hooks::stability::GrainExtremes;
use granpile::hooks::{ContactLaws, LawConfig};
use granpile::state::{GrainSpec, Grains};

/// Both engines, for tests that must hold in each.
pub const ENGINES: [EngineKind; 2] = [EngineKind::Native, EngineKind::Rapier];

/// A scene: grains, laws, time step (default: the laws' default for these grains), gravity.
pub struct Scene {
    pub grains: Vec<GrainSpec>,
    pub laws: LawConfig,
    pub dt: Option<f64>,
    pub gravity: [f64; 2],
    pub loads: Vec<(usize, [f64; 2], f64)>,
    pub lock_rotation: Vec<usize>,
}

impl Scene {
    pub fn new(grains: Vec<GrainSpec>, laws: LawConfig) -> Self {
        Self {
            grains,
            laws,
            dt: None,
            gravity: [0.0, 0.0],
            loads: Vec::new(),
            lock_rotation: Vec::new(),
        }
    }

    pub fn compiled_laws(&self) -> ContactLaws<f64> {
        ContactLaws::compile(&self.laws).expect("test laws compile")
    }

    pub fn extremes(&self) -> GrainExtremes {
        let free: Vec<&GrainSpec> = self.grains.iter().filter(|g| !g.fixed).collect();
        GrainExtremes {
            m_min: free.iter().map(|g| g.mass).fold(f64::INFINITY, f64::min),
            i_min: free
                .iter()
                .map(|g| g.inertia())
                .fold(f64::INFINITY, f64::min),
            r_max: free.iter().map(|g| g.radius).fold(0.0, f64::max),
            free_pairs: free.len() > 1,
            r_fixed_max: self
                .grains
                .iter()
                .filter(|g| g.fixed)
                .map(|g| g.radius)
                .fold(0.0, f64::max),
            overlap_for_bound: 0.05,
        }
    }

    pub fn dt(&self) -> f64 {
        self.dt
            .unwrap_or_else(|| self.compiled_laws().default_dt(&self.extremes()))
    }

    pub fn setup(&self) -> Setup {
        let mut grains = Grains::new();
        let ids: Vec<_> = self.grains.iter().map(|g| grains.push(g)).collect();
        for &(k, f, t) in &self.loads {
            grains.set_load(ids[k], f, t);
        }
        for &k in &self.lock_rotation {
            let s = grains.slot(ids[k]).unwrap();
            grains.inv_inertia[s] = 0.0;
        }
        let laws = self.compiled_laws();
        let dt = self.dt();
        laws.check_dt(dt, &self.extremes())
            .expect("test dt is stable");
        Setup {
            grains,
            laws,
            dt,
            gravity: self.gravity,
            skin: 0.1,
        }
    }

    pub fn build(&self, kind: EngineKind) -> Box<dyn Engine> {
        engine::build(kind, Precision::F64, self.setup())
    }
}

/// Slot of the grain created `k`-th (ids are issued in creation order from 0).
pub fn slot(e: &dyn Engine, k: usize) -> usize {
    e.grains().slot(k as u32).expect("grain is alive")
}

/// Position, velocity and angular velocity of the `k`-th created grain.
pub fn pos(e: &dyn Engine, k: usize) -> [f64; 2] {
    let s = slot(e, k);
    [e.grains().x[s], e.grains().y[s]]
}
pub fn vel(e: &dyn Engine, k: usize) -> [f64; 2] {
    let s = slot(e, k);
    [e.grains().vx[s], e.grains().vy[s]]
}
pub fn omega(e: &dyn Engine, k: usize) -> f64 {
    e.grains().omega[slot(e, k)]
}
pub fn angle(e: &dyn Engine, k: usize) -> f64 {
    e.grains().angle[slot(e, k)]
}

/// A free grain of diameter `d` at rest (mass from MODEL §2 with d_max = 1).
pub fn free(x: f64, y: f64, d: f64) -> GrainSpec {
    GrainSpec::at_rest([x, y], 0.5 * d, d * d, false)
}

/// A fixed grain of diameter `d`.
pub fn fixed(x: f64, y: f64, d: f64) -> GrainSpec {
    GrainSpec::at_rest([x, y], 0.5 * d, 0.0, true)
}

/// Least-squares slope of log(err) against log(dt): the observed order of convergence.
pub fn observed_order(dts: &[f64], errs: &[f64]) -> f64 {
    let xs: Vec<f64> = dts.iter().map(|d| d.ln()).collect();
    let ys: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// A paused deposition (L = 10, the `fixed` preset, seed 1, t = 5: rows falling on the first grains) whose
/// checkpoint gets a constant load of 1e308 on one free grain.
///
/// No valid deposition scenario reaches a NaN: its dt is checked against every stability bound before it
/// starts (item 5), the overlap guard stops an impact long before a force could overflow, and gravity is
/// fixed (a release height of 1e300 d, beyond f64's resolution, piles rows onto each other: the guard stops
/// it, and with the guard raised to 1e300 the rain only reaches its time limit). So the fault is injected the
/// one way a deposition's input can carry it without a test hook: its checkpoint, a valid file (every value
/// finite) resumed by `granpile deposit --resume` or a sweep. With d ≈ 1 the load overflows the grain's velocity after some 1300
/// steps, past the driver's first copy of the last good state (every 1000 steps).
pub fn overloaded_deposition(engine: EngineKind) -> (granpile::io::checkpoint::Checkpoint, u32) {
    use granpile::protocol::{
        Deposition, DepositionScenario, DepositionSpec, Model, ProtocolOptions,
    };
    let spec = DepositionSpec::preset(Model::Fixed, 10.0, engine, 1);
    let scenario = DepositionScenario::from_json(&serde_json::to_string(&spec).unwrap()).unwrap();
    let mut d = Deposition::new(&scenario).unwrap();
    assert!(d
        .advance(Some(5.0), &ProtocolOptions::default())
        .unwrap()
        .is_none());
    let mut cp = d.checkpoint();
    assert!(cp.grains.n_free > 0);
    let id = cp.grains.id[0];
    assert!(cp.grains.set_load(id, [1e308, 0.0], 0.0));
    (cp, id)
}
