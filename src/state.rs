//! Grain state as structure of arrays, in f64.
//!
//! Hot data (positions, velocities, forces, radii, inverse masses) live in parallel arrays indexed by *slot*.
//! Free grains occupy slots `0..n_free`, fixed grains (the substrate) the slots after them, so the integrator
//! walks one contiguous range and never tests a flag. Every grain also has a stable [`GrainId`] that survives
//! insertions and removals; contact history and outputs refer to grains by id, engines by slot.
//!
//! The per-slot columns are listed once, in [`Grains::columns`]: insertion, swaps, removal, the file checks,
//! the fingerprint and the test comparisons all go through that list, so a new column cannot be forgotten in
//! one of them (the list destructures [`Grains`] exhaustively: a new field does not compile until it is
//! placed there).
//!
//! Masses follow MODEL §2: m_i = d_i² / d_max² (equal density, heaviest grain of mass 1) and I_i = m_i d_i² / 8.

use granpile_hooks::GrainExtremes;
use serde::{Deserialize, Serialize};

/// Stable identity of a grain for its whole life.
pub type GrainId = u32;

/// Marker for "no slot" in the id → slot map.
const NO_SLOT: u32 = u32::MAX;

/// Everything needed to create one grain.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GrainSpec {
    /// Centre.
    pub position: [f64; 2],
    /// Velocity.
    pub velocity: [f64; 2],
    /// Angular velocity (counter-clockwise positive).
    pub omega: f64,
    /// Radius.
    pub radius: f64,
    /// Mass (ignored for fixed grains).
    pub mass: f64,
    /// Fixed grains never move and never pair with each other.
    pub fixed: bool,
}

impl GrainSpec {
    /// A grain at rest.
    pub fn at_rest(position: [f64; 2], radius: f64, mass: f64, fixed: bool) -> Self {
        Self {
            position,
            velocity: [0.0; 2],
            omega: 0.0,
            radius,
            mass,
            fixed,
        }
    }

    /// Moment of inertia of a disk, I = m d² / 8.
    pub fn inertia(&self) -> f64 {
        self.mass * (2.0 * self.radius).powi(2) / 8.0
    }
}

/// Mass of a free grain of diameter `d` in units of the heaviest grain (diameter `d_max`): (d/d_max)².
pub fn mass_for_diameter(d: f64, d_max: f64) -> f64 {
    (d / d_max).powi(2)
}

/// Structure-of-arrays grain state. Forces and torques are the contact sums only; gravity is added by the
/// integrator, so `fx, fy, torque` are also what the substrate and neighbours exert.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Grains {
    /// Stable id of each slot.
    pub id: Vec<GrainId>,
    /// Centre x.
    pub x: Vec<f64>,
    /// Centre y.
    pub y: Vec<f64>,
    /// Velocity x. Between the two half kicks of a step this is the half-step velocity.
    pub vx: Vec<f64>,
    /// Velocity y.
    pub vy: Vec<f64>,
    /// Orientation (integrated ω, for pictures).
    pub angle: Vec<f64>,
    /// Angular velocity.
    pub omega: Vec<f64>,
    /// Radius.
    pub radius: Vec<f64>,
    /// 1/m (0 for fixed grains).
    pub inv_mass: Vec<f64>,
    /// 1/I (0 for fixed grains).
    pub inv_inertia: Vec<f64>,
    /// Contact force x.
    pub fx: Vec<f64>,
    /// Contact force y.
    pub fy: Vec<f64>,
    /// Contact torque.
    pub torque: Vec<f64>,
    /// Number of free grains; they occupy slots `0..n_free`.
    pub n_free: usize,
    /// Constant external loads per slot (like LAMMPS `fix addforce`), allocated only when a scene has any,
    /// so that a scene without them pays nothing.
    #[serde(default)]
    pub loads: Option<Loads>,
    /// Slot of each id ever issued (`u32::MAX` once removed).
    slot_of: Vec<u32>,
}

/// A grain with a NaN or an infinity in its state ([`Grains::nonfinite`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NonFinite {
    /// Its slot.
    pub slot: usize,
    /// Its id.
    pub id: GrainId,
    /// Each non-finite quantity with its value, e.g. `velocity (NaN, 0.5)` (values as `{:?}` prints them:
    /// `1e308`, not 309 digits).
    pub quantities: Vec<String>,
    /// Grains with a non-finite value, this one included.
    pub grains: usize,
    /// The grain's external load (f_x, f_y, torque), if it carries one: the usual suspect.
    pub load: Option<[f64; 3]>,
}

impl std::fmt::Display for NonFinite {
    /// `grain 7 (slot 3): velocity (NaN, NaN), angular velocity NaN (1 grain affected)`, and `; it carries a
    /// load (1e308, 0.0), torque 0.0` when it does.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "grain {} (slot {}): {} ({} grain{} affected)",
            self.id,
            self.slot,
            self.quantities.join(", "),
            self.grains,
            if self.grains == 1 { "" } else { "s" }
        )?;
        if let Some([fx, fy, t]) = self.load {
            write!(f, "; it carries a load ({fx:?}, {fy:?}), torque {t:?}")?;
        }
        Ok(())
    }
}

/// Constant external force and torque on each slot, added to the contact forces by the integrator.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Loads {
    /// External force x.
    pub fx: Vec<f64>,
    /// External force y.
    pub fy: Vec<f64>,
    /// External torque.
    pub torque: Vec<f64>,
}

/// The per-slot f64 columns of a [`Grains`] (a `&Grains` or a `&mut Grains`), named as in the files, then the
/// load columns when the state has loads; `$opt` is `iter` or `iter_mut` to match. The one list of them.
macro_rules! columns {
    ($grains:expr, $opt:ident) => {{
        // Exhaustive on purpose: a new field must be placed here, as a column or as not one.
        let Grains {
            id: _,
            n_free: _,
            slot_of: _,
            x,
            y,
            vx,
            vy,
            angle,
            omega,
            radius,
            inv_mass,
            inv_inertia,
            fx,
            fy,
            torque,
            loads,
        } = $grains;
        [
            ("x", x),
            ("y", y),
            ("vx", vx),
            ("vy", vy),
            ("angle", angle),
            ("omega", omega),
            ("radius", radius),
            ("inv_mass", inv_mass),
            ("inv_inertia", inv_inertia),
            ("fx", fx),
            ("fy", fy),
            ("torque", torque),
        ]
        .into_iter()
        .chain(loads.$opt().flat_map(|l| {
            let Loads { fx, fy, torque } = l;
            [("loads.fx", fx), ("loads.fy", fy), ("loads.torque", torque)]
        }))
    }};
}

impl Grains {
    /// An empty state.
    pub fn new() -> Self {
        Self::default()
    }

    /// Every per-slot f64 column with its name (`x`, `y`, `vx`, `vy`, `angle`, `omega`, `radius`, `inv_mass`,
    /// `inv_inertia`, `fx`, `fy`, `torque`, then `loads.fx`, `loads.fy`, `loads.torque` when the state has
    /// loads), in that order. The `id` column is the only per-slot array not listed (it is not f64).
    pub fn columns(&self) -> impl Iterator<Item = (&'static str, &[f64])> + '_ {
        columns!(self, iter).map(|(name, c)| (name, c.as_slice()))
    }

    /// [`Self::columns`], to change them all alike (push, swap, pop).
    fn columns_mut(&mut self) -> impl Iterator<Item = (&'static str, &mut Vec<f64>)> + '_ {
        columns!(self, iter_mut)
    }

    /// A 64-bit fingerprint of the whole state, bit for bit: the free/fixed split, the ids and every column
    /// of [`Self::columns`] (positions, velocities, angles, radii, masses, the forces of the last evaluation,
    /// loads), in slot order (XXH3 over the IEEE bits). Two runs that should agree bit for bit (two engines,
    /// two thread counts, a resumed and an uninterrupted run) agree on this number.
    pub fn state_hash(&self) -> u64 {
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        h.update(&(self.n_free as u64).to_le_bytes());
        for id in &self.id {
            h.update(&id.to_le_bytes());
        }
        for (name, column) in self.columns() {
            // The name separates the columns, so that a state with loads never hashes like one without.
            h.update(name.as_bytes());
            for v in column {
                h.update(&v.to_bits().to_le_bytes());
            }
        }
        h.digest()
    }

    /// [`Self::state_hash`] as 16 hex digits, the form the reports use.
    pub fn state_hash_hex(&self) -> String {
        format!("{:016x}", self.state_hash())
    }

    /// Number of grains, free and fixed.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// Whether there are no grains.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Whether `slot` holds a free grain.
    #[inline(always)]
    pub fn is_free(&self, slot: usize) -> bool {
        slot < self.n_free
    }

    /// Slot of a live grain.
    pub fn slot(&self, id: GrainId) -> Option<usize> {
        match self.slot_of.get(id as usize) {
            Some(&s) if s != NO_SLOT => Some(s as usize),
            _ => None,
        }
    }

    /// Mass of the grain in `slot` (infinite for fixed grains).
    pub fn mass(&self, slot: usize) -> f64 {
        1.0 / self.inv_mass[slot]
    }

    /// Effective mass of a pair, m_i m_j/(m_i + m_j), or the free grain's mass against a fixed one (MODEL §3).
    #[inline(always)]
    pub fn effective_mass(&self, i: usize, j: usize) -> f64 {
        1.0 / (self.inv_mass[i] + self.inv_mass[j])
    }

    /// Adds a grain and returns its new id. A free grain goes to slot `n_free` (the first fixed grain, if any,
    /// moves to the end), a fixed grain to the end.
    pub fn push(&mut self, g: &GrainSpec) -> GrainId {
        let id = self.slot_of.len() as GrainId;
        self.push_with_id(id, g);
        id
    }

    /// Adds a grain under a given id (reading back a saved state); ids in between stay unissued. Returns
    /// false, adding nothing, if `id` is alive already.
    pub fn push_with_id(&mut self, id: GrainId, g: &GrainSpec) -> bool {
        if self.slot(id).is_some() {
            return false;
        }
        if id as usize >= self.slot_of.len() {
            self.slot_of.resize(id as usize + 1, NO_SLOT);
        }
        let (inv_m, inv_i) = if g.fixed {
            (0.0, 0.0)
        } else {
            (1.0 / g.mass, 1.0 / g.inertia())
        };
        let (v, w) = if g.fixed {
            ([0.0; 2], 0.0)
        } else {
            (g.velocity, g.omega)
        };
        let slot = self.len();
        // Every column gets a zero (angle, forces, loads start at 0), then the spec fills its own.
        self.id.push(id);
        for (_, c) in self.columns_mut() {
            c.push(0.0);
        }
        self.x[slot] = g.position[0];
        self.y[slot] = g.position[1];
        self.vx[slot] = v[0];
        self.vy[slot] = v[1];
        self.omega[slot] = w;
        self.radius[slot] = g.radius;
        self.inv_mass[slot] = inv_m;
        self.inv_inertia[slot] = inv_i;
        self.slot_of[id as usize] = slot as u32;
        if !g.fixed {
            if slot != self.n_free {
                self.swap_slots(slot, self.n_free);
            }
            self.n_free += 1;
        }
        true
    }

    /// Removes a live grain. The last grain of the same kind takes its slot, and the last grain overall
    /// fills any hole left in the fixed range; callers that index by slot must rebuild.
    pub fn remove(&mut self, id: GrainId) -> bool {
        let Some(slot) = self.slot(id) else {
            return false;
        };
        let last = self.len() - 1;
        if slot < self.n_free {
            let last_free = self.n_free - 1;
            self.swap_slots(slot, last_free);
            self.swap_slots(last_free, last);
            self.n_free -= 1;
        } else {
            self.swap_slots(slot, last);
        }
        self.slot_of[id as usize] = NO_SLOT;
        self.id.pop();
        for (_, c) in self.columns_mut() {
            c.pop();
        }
        true
    }

    fn swap_slots(&mut self, a: usize, b: usize) {
        if a == b {
            return;
        }
        self.id.swap(a, b);
        for (_, c) in self.columns_mut() {
            c.swap(a, b);
        }
        self.slot_of[self.id[a] as usize] = a as u32;
        self.slot_of[self.id[b] as usize] = b as u32;
    }

    /// Sets a constant external force and torque on a live grain (allocating the load arrays on first use).
    pub fn set_load(&mut self, id: GrainId, force: [f64; 2], torque: f64) -> bool {
        let Some(slot) = self.slot(id) else {
            return false;
        };
        let n = self.len();
        let l = self.loads.get_or_insert_with(|| Loads {
            fx: vec![0.0; n],
            fy: vec![0.0; n],
            torque: vec![0.0; n],
        });
        l.fx[slot] = force[0];
        l.fy[slot] = force[1];
        l.torque[slot] = torque;
        true
    }

    /// The spec of the grain in `slot` (velocities as stored).
    pub fn spec(&self, slot: usize) -> GrainSpec {
        GrainSpec {
            position: [self.x[slot], self.y[slot]],
            velocity: [self.vx[slot], self.vy[slot]],
            omega: self.omega[slot],
            radius: self.radius[slot],
            mass: if self.is_free(slot) {
                self.mass(slot)
            } else {
                0.0
            },
            fixed: !self.is_free(slot),
        }
    }

    /// Total kinetic energy of the free grains, translational and rotational.
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.n_free)
            .map(|i| {
                // A zero inverse inertia is a grain whose rotation is locked: it has no rotational energy.
                let rot = if self.inv_inertia[i] > 0.0 {
                    self.omega[i] * self.omega[i] / self.inv_inertia[i]
                } else {
                    0.0
                };
                0.5 * ((self.vx[i] * self.vx[i] + self.vy[i] * self.vy[i]) / self.inv_mass[i] + rot)
            })
            .sum()
    }

    /// What the stability bounds (MODEL §4) need to know about these grains: the lightest free mass and
    /// inertia, the largest free radius, whether two free grains can touch, the largest fixed radius;
    /// `overlap_for_bound` is the overlap
    /// (in d) at which a contact-length rolling stiffness is evaluated. Scenarios and checkpoints check dt
    /// with it.
    pub fn stability_extremes(&self, overlap_for_bound: f64) -> GrainExtremes {
        let free = 0..self.n_free;
        GrainExtremes {
            m_min: free
                .clone()
                .map(|i| self.mass(i))
                .fold(f64::INFINITY, f64::min),
            i_min: free
                .clone()
                .map(|i| 1.0 / self.inv_inertia[i])
                .fold(f64::INFINITY, f64::min),
            r_max: free.map(|i| self.radius[i]).fold(0.0, f64::max),
            free_pairs: self.n_free >= 2,
            r_fixed_max: self.radius[self.n_free..]
                .iter()
                .copied()
                .fold(0.0, f64::max),
            overlap_for_bound,
        }
    }

    /// The first slot holding a NaN or an infinity, with every non-finite quantity of that grain and the
    /// number of grains affected; `None` if the whole state is finite. The diagnosis of a run the step's
    /// check stopped ([`crate::engine::step::Clock::nonfinite`]): a scan, run only then.
    pub fn nonfinite(&self) -> Option<NonFinite> {
        let quantities = |s: usize| -> Vec<String> {
            let pair = |name: &str, a: f64, b: f64| {
                (!(a.is_finite() && b.is_finite())).then(|| format!("{name} ({a:?}, {b:?})"))
            };
            let one = |name: &str, a: f64| (!a.is_finite()).then(|| format!("{name} {a:?}"));
            let load = self.loads.as_ref();
            [
                pair("position", self.x[s], self.y[s]),
                pair("velocity", self.vx[s], self.vy[s]),
                one("angular velocity", self.omega[s]),
                pair("contact force", self.fx[s], self.fy[s]),
                one("contact torque", self.torque[s]),
                one("orientation", self.angle[s]),
                load.and_then(|l| pair("load", l.fx[s], l.fy[s])),
                load.and_then(|l| one("load torque", l.torque[s])),
            ]
            .into_iter()
            .flatten()
            .collect()
        };
        let mut bad = (0..self.len())
            .map(|s| (s, quantities(s)))
            .filter(|(_, q)| !q.is_empty());
        let (slot, first) = bad.next()?;
        let load = self
            .loads
            .as_ref()
            .map(|l| [l.fx[slot], l.fy[slot], l.torque[slot]])
            .filter(|l| l.iter().any(|&v| v != 0.0));
        Some(NonFinite {
            slot,
            id: self.id[slot],
            quantities: first,
            grains: 1 + bad.count(),
            load,
        })
    }

    /// Ids of the free grains whose centre is below `y`.
    pub fn free_below(&self, y: f64) -> Vec<GrainId> {
        (0..self.n_free)
            .filter(|&i| self.y[i] < y)
            .map(|i| self.id[i])
            .collect()
    }

    /// Number of ids ever issued (the next id).
    pub fn ids_issued(&self) -> usize {
        self.slot_of.len()
    }

    /// Rebuilds the id → slot map from `id` (after deserialising a state), reserving ids up to `ids_issued`.
    pub fn reindex(&mut self, ids_issued: usize) {
        self.slot_of = vec![
            NO_SLOT;
            ids_issued
                .max(self.id.iter().map(|&i| i as usize + 1).max().unwrap_or(0))
        ];
        for (s, &id) in self.id.iter().enumerate() {
            self.slot_of[id as usize] = s as u32;
        }
    }
}

/// Asserts that two states agree to the last bit in every per-slot array (engine tests), naming the first
/// column and slot that differ.
#[cfg(test)]
pub(crate) fn assert_bit_identical(a: &Grains, b: &Grains, what: &str) {
    assert_eq!(a.n_free, b.n_free, "{what}: n_free");
    assert_eq!(a.id, b.id, "{what}: ids");
    let names = |g: &Grains| g.columns().map(|(n, _)| n).collect::<Vec<_>>();
    assert_eq!(names(a), names(b), "{what}: columns");
    for ((name, u), (_, v)) in a.columns().zip(b.columns()) {
        assert_eq!(u.len(), v.len(), "{what}: {name} lengths");
        for (s, (p, q)) in u.iter().zip(v).enumerate() {
            assert_eq!(p.to_bits(), q.to_bits(), "{what}: {name}[{s}] {p} vs {q}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn free(x: f64) -> GrainSpec {
        GrainSpec::at_rest([x, 0.0], 0.5, 1.0, false)
    }
    fn fixed(x: f64) -> GrainSpec {
        GrainSpec::at_rest([x, 0.0], 0.05, 0.0, true)
    }

    #[test]
    fn free_grains_stay_in_front_of_fixed_ones() {
        let mut g = Grains::new();
        let s0 = g.push(&fixed(0.0));
        let a = g.push(&free(1.0));
        let s1 = g.push(&fixed(2.0));
        let b = g.push(&free(3.0));
        assert_eq!(g.n_free, 2);
        for id in [a, b] {
            assert!(g.is_free(g.slot(id).unwrap()));
        }
        for id in [s0, s1] {
            assert!(!g.is_free(g.slot(id).unwrap()));
        }
        assert_eq!(g.x[g.slot(b).unwrap()], 3.0);
        assert!(g.remove(a));
        assert!(g.remove(s0));
        assert_eq!(g.len(), 2);
        assert_eq!(g.n_free, 1);
        assert_eq!(g.slot(a), None);
        assert_eq!(g.x[g.slot(b).unwrap()], 3.0);
        assert_eq!(g.x[g.slot(s1).unwrap()], 2.0);
        assert!(!g.remove(a));
    }

    #[test]
    fn saved_ids_are_kept_and_never_reissued() {
        let mut g = Grains::new();
        assert!(g.push_with_id(5, &free(1.0)));
        assert!(g.push_with_id(2, &fixed(0.0)));
        assert!(!g.push_with_id(5, &free(2.0)), "an alive id is refused");
        assert_eq!((g.slot(5), g.slot(2), g.slot(3)), (Some(0), Some(1), None));
        assert_eq!(
            g.push(&free(3.0)),
            6,
            "new ids continue after the highest saved one"
        );
        assert_eq!(g.n_free, 2);
    }

    /// The load of every live grain, by id.
    fn loads_by_id(g: &Grains) -> Vec<(GrainId, [f64; 3])> {
        let l = g.loads.as_ref().expect("loads allocated");
        assert_eq!(
            (l.fx.len(), l.fy.len(), l.torque.len()),
            (g.len(), g.len(), g.len()),
            "one load per slot"
        );
        let mut v: Vec<_> = (0..g.len())
            .map(|s| (g.id[s], [l.fx[s], l.fy[s], l.torque[s]]))
            .collect();
        v.sort_by_key(|&(id, _)| id);
        v
    }

    #[test]
    fn loads_follow_their_grain_through_insertions_and_removals() {
        let mut g = Grains::new();
        let s0 = g.push(&fixed(-1.0));
        let ids: Vec<GrainId> = (0..5).map(|k| g.push(&free(k as f64))).collect();
        let load = |id: GrainId| [id as f64, -(id as f64), 0.5 * id as f64];
        for &id in &ids[1..] {
            let [fx, fy, t] = load(id);
            assert!(g.set_load(id, [fx, fy], t));
        }
        // A free grain pushed behind a fixed one swaps slots with it.
        let late = g.push(&free(9.0));
        assert!(g.set_load(late, [7.0, 8.0], 9.0));
        let s1 = g.push(&fixed(-2.0));
        // A removal in the middle of the free range reshuffles slots.
        assert!(g.remove(ids[2]));
        assert!(g.remove(s0));
        let mut want: Vec<(GrainId, [f64; 3])> = vec![(ids[0], [0.0; 3]), (s1, [0.0; 3])];
        want.extend([1, 3, 4].map(|k| (ids[k], load(ids[k]))));
        want.push((late, [7.0, 8.0, 9.0]));
        want.sort_by_key(|&(id, _)| id);
        assert_eq!(loads_by_id(&g), want);
    }

    /// A loaded grain keeps its load when another one is removed from under it in a running engine: in zero
    /// net force (its load cancels gravity) it stays put while the unloaded grain falls.
    #[test]
    fn an_engine_keeps_each_load_on_its_grain_after_a_removal() {
        use crate::engine::{build, EngineKind, Precision, Setup};
        use granpile_hooks::{ContactLaws, LawConfig};
        for kind in [EngineKind::Native, EngineKind::Rapier] {
            let mut g = Grains::new();
            let below = g.push(&free(-10.0)); // y = 0, under the removal line
            let falling = g.push(&GrainSpec::at_rest([0.0, 10.0], 0.5, 1.0, false));
            let held = g.push(&GrainSpec::at_rest([10.0, 10.0], 0.5, 1.0, false));
            assert!(g.set_load(held, [0.0, 1.0], 0.0));
            let setup = Setup {
                grains: g,
                laws: ContactLaws::compile(&LawConfig::default()).unwrap(),
                dt: 1e-3,
                gravity: [0.0, -1.0],
                skin: 0.1,
            };
            let mut e = build(kind, Precision::F64, setup);
            e.step();
            let gone = e.grains().free_below(1.0);
            assert_eq!(gone, vec![below]);
            e.remove_grains(&gone);
            e.run(1000);
            let g = e.grains();
            let vy = |id| g.vy[g.slot(id).unwrap()];
            assert_eq!(vy(held), 0.0, "{kind}: the held grain lost its load");
            assert!(
                (vy(falling) + e.time()).abs() < 1e-9,
                "{kind}: the falling grain got a load: vy = {}",
                vy(falling)
            );
        }
    }

    /// The fingerprint sees every bit of every column, loads included, and the free/fixed split.
    #[test]
    fn the_state_hash_sees_every_column() {
        let mut g = Grains::new();
        g.push(&fixed(0.0));
        let a = g.push(&free(1.0));
        g.push(&free(2.0));
        let base = g.state_hash();
        assert_eq!(g.clone().state_hash(), base);
        let mut loaded = g.clone();
        loaded.set_load(a, [0.0; 2], 0.0);
        assert_ne!(loaded.state_hash(), base, "zero loads are still a column");
        let names: Vec<&str> = loaded.columns().map(|(n, _)| n).collect();
        for (k, name) in names.iter().enumerate() {
            for slot in 0..loaded.len() {
                let mut h = loaded.clone();
                let c = h.columns_mut().nth(k).unwrap().1;
                // 0 → −0 flips one bit only.
                c[slot] = if c[slot] == 0.0 {
                    -0.0
                } else {
                    c[slot] * (1.0 + f64::EPSILON)
                };
                assert_ne!(h.state_hash(), loaded.state_hash(), "{name}[{slot}]");
            }
        }
        let mut split = g.clone();
        split.n_free -= 1;
        assert_ne!(split.state_hash(), base);
    }

    #[test]
    fn disk_inertia() {
        let g = GrainSpec::at_rest([0.0; 2], 0.5, 2.0, false);
        assert!((g.inertia() - 2.0 * 1.0 / 8.0).abs() < 1e-15);
        assert_eq!(mass_for_diameter(0.95, 1.05), (0.95f64 / 1.05).powi(2));
    }
}
