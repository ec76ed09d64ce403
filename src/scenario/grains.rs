//! The `grains` and `substrate` sections of a scenario: what they say, how they are checked, how they become
//! [`Grains`].
//!
//! Masses follow MODEL §2: m_i = (d_i/d_max)², with d_max the largest free diameter of a `list`, or the upper
//! bound of the diameter range of `random` and `lattice` (so that a sample's masses do not depend on which
//! diameters it happened to draw); I = m d²/8 ([`GrainSpec::inertia`]).

use std::collections::HashMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::check::{finite, non_negative, positive};
use crate::error::{Error, Result};
use crate::state::{mass_for_diameter, GrainSpec, Grains};

/// Largest number of grains (free and fixed) a scenario may ask for: far beyond what fits in memory-bound
/// runs on one node, low enough that a typo (an extra zero or three) is refused instead of exhausting memory.
pub const MAX_GRAINS: usize = 20_000_000;

/// Attempts per grain before random placement gives up.
pub const PLACEMENT_ATTEMPTS: usize = 10_000;

/// Scenario section `grains`: exactly one of `list`, `random`, `lattice`. Masses are m = (d/d_max)² with
/// d_max the largest free diameter of a list, or the upper diameter bound of `random` and `lattice`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum GrainSet {
    /// Explicit grains, at least one free; overlaps are allowed (a valid initial compression).
    List(Vec<GrainEntry>),
    /// `count` non-overlapping grains placed at random in a box.
    Random(RandomGrains),
    /// A rectangular lattice of grains with random diameters.
    Lattice(LatticeGrains),
}

/// One explicit grain of `grains.list`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GrainEntry {
    /// Centre x, in d; finite. Required.
    pub x: f64,
    /// Centre y, in d; finite. Required.
    pub y: f64,
    /// Diameter, in d; finite, > 0. Required.
    pub d: f64,
    /// Initial velocity x, in sqrt(g d); finite. Default 0.
    #[serde(default)]
    pub vx: f64,
    /// Initial velocity y, in sqrt(g d); finite. Default 0.
    #[serde(default)]
    pub vy: f64,
    /// Initial angular velocity, counter-clockwise positive, in sqrt(g/d); finite. Default 0.
    #[serde(default)]
    pub omega: f64,
    /// A fixed grain never moves. Default false.
    #[serde(default)]
    pub fixed: bool,
    /// Constant external force [f_x, f_y] on a free grain, in m_max g, like LAMMPS `fix addforce`; finite.
    /// Default: none (a scene without loads stores and computes nothing for them).
    #[serde(default)]
    pub force: Option<[f64; 2]>,
    /// Constant external torque on a free grain, counter-clockwise positive, in m_max g d; finite. Default:
    /// none.
    #[serde(default)]
    pub torque: Option<f64>,
}

/// `grains.random`: random sequential placement without overlap (10 000 attempts per grain), seeded by the
/// scenario's `seed`; the substrate, if any, is avoided.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RandomGrains {
    /// Number of grains, 1 to 20 000 000. Required.
    pub count: usize,
    /// Range of the centres' x, [lo, hi] in d with lo ≤ hi. Required.
    pub x: [f64; 2],
    /// Range of the centres' y, [lo, hi] in d with lo ≤ hi. Required.
    pub y: [f64; 2],
    /// Range of the diameters, drawn uniformly in [lo, hi] (in d, 0 < lo ≤ hi). Required.
    pub d: [f64; 2],
}

/// `grains.lattice`: centres at `origin + (c, r) · spacing`, columns along x, rows along +y.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LatticeGrains {
    /// Grains per row, ≥ 1. Required.
    pub columns: usize,
    /// Number of rows, ≥ 1 (columns × rows ≤ 20 000 000). Required.
    pub rows: usize,
    /// Centre-to-centre distance, in d; ≥ the largest diameter d[1]. Required.
    pub spacing: f64,
    /// Centre [x, y] of the first grain (lowest row, leftmost column), in d. Required.
    pub origin: [f64; 2],
    /// Range of the diameters, drawn uniformly in [lo, hi] (in d, 0 < lo ≤ hi), seeded by the scenario's
    /// `seed`. Required.
    pub d: [f64; 2],
    /// Initial velocity components drawn uniformly in [−velocity, velocity], in sqrt(g d); ≥ 0. Default 0.
    /// Breaks the lattice's symmetry (an exact lattice of disks falls as balanced columns), like LAMMPS's
    /// `velocity create` in the reference inputs.
    #[serde(default)]
    pub velocity: f64,
}

/// Scenario section `substrate` (MODEL §2.2): fixed disks of diameter `diameter`, touching (pitch = diameter),
/// centres on y = `y`, spanning x ∈ [−length/2, length/2].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Substrate {
    /// Length L, in d; > 0 and a whole number of disk diameters. Required.
    pub length: f64,
    /// Disk diameter d_s, in d; > 0. Default 0.1.
    #[serde(default = "default_substrate_diameter")]
    pub diameter: f64,
    /// Height of the disks' centres, in d; finite. Default 0.
    #[serde(default)]
    pub y: f64,
    /// Side walls: a column of touching fixed disks just beyond each end of the substrate, making it a
    /// container (MODEL §2.3). Default: none (an open pile, MODEL §5).
    #[serde(default)]
    pub walls: Option<Walls>,
}

/// `substrate.walls`: fixed disks of diameter `diameter` stacked at pitch `diameter` from the substrate up to
/// `height`, centred at x = ±(L/2 + diameter/2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Walls {
    /// Height of the walls above the substrate's centre line, in d; > 0. Required.
    pub height: f64,
    /// Wall disk diameter, in d; > 0. Default 1.
    #[serde(default = "default_wall_diameter")]
    pub diameter: f64,
}

fn default_wall_diameter() -> f64 {
    1.0
}

fn default_substrate_diameter() -> f64 {
    0.1
}

fn range(field: &str, r: [f64; 2]) -> Result<()> {
    finite(&format!("{field}[0]"), r[0])?;
    finite(&format!("{field}[1]"), r[1])?;
    if r[0] > r[1] {
        return Err(Error::input(
            field,
            format!(
                "range [{}, {}] is reversed: write it as [lo, hi] with lo ≤ hi",
                r[0], r[1]
            ),
        ));
    }
    Ok(())
}

fn diameter_range(field: &str, r: [f64; 2]) -> Result<()> {
    range(field, r)?;
    if r[0] <= 0.0 {
        return Err(Error::input(
            format!("{field}[0]"),
            format!("diameters must be > 0, got a lower bound of {}", r[0]),
        ));
    }
    Ok(())
}

fn count_cap(field: &str, n: Option<usize>) -> Result<usize> {
    match n {
        Some(n) if n <= MAX_GRAINS => Ok(n),
        _ => Err(Error::input(
            field,
            format!("asks for more than {MAX_GRAINS} grains; use fewer"),
        )),
    }
}

impl GrainSet {
    /// Checks the section without building it.
    pub fn validate(&self) -> Result<()> {
        match self {
            GrainSet::List(list) => {
                count_cap("grains.list", Some(list.len()))?;
                for (k, g) in list.iter().enumerate() {
                    let f = |name: &str| format!("grains.list[{k}].{name}");
                    finite(&f("x"), g.x)?;
                    finite(&f("y"), g.y)?;
                    positive(&f("d"), g.d)?;
                    finite(&f("vx"), g.vx)?;
                    finite(&f("vy"), g.vy)?;
                    finite(&f("omega"), g.omega)?;
                    if let Some(force) = g.force {
                        finite(&f("force[0]"), force[0])?;
                        finite(&f("force[1]"), force[1])?;
                    }
                    if let Some(torque) = g.torque {
                        finite(&f("torque"), torque)?;
                    }
                    if g.fixed && (g.force.is_some() || g.torque.is_some()) {
                        return Err(Error::input(
                            f("fixed"),
                            "a fixed grain never moves, so a load on it does nothing; remove \"force\" and \"torque\" \
                             or make the grain free",
                        ));
                    }
                }
                if !list.iter().any(|g| !g.fixed) {
                    return Err(Error::input(
                        "grains.list",
                        "no free grain: the list is empty or every grain is fixed; add at least one grain \
                         without \"fixed\": true",
                    ));
                }
            }
            GrainSet::Random(r) => {
                if r.count == 0 {
                    return Err(Error::input(
                        "grains.random.count",
                        "must be at least 1 (a scene needs a free grain)",
                    ));
                }
                count_cap("grains.random.count", Some(r.count))?;
                range("grains.random.x", r.x)?;
                range("grains.random.y", r.y)?;
                diameter_range("grains.random.d", r.d)?;
            }
            GrainSet::Lattice(l) => {
                if l.columns == 0 {
                    return Err(Error::input("grains.lattice.columns", "must be at least 1"));
                }
                if l.rows == 0 {
                    return Err(Error::input("grains.lattice.rows", "must be at least 1"));
                }
                count_cap("grains.lattice", l.columns.checked_mul(l.rows))?;
                diameter_range("grains.lattice.d", l.d)?;
                positive("grains.lattice.spacing", l.spacing)?;
                if l.spacing < l.d[1] {
                    return Err(Error::input(
                        "grains.lattice.spacing",
                        format!(
                            "{} is below the largest diameter {}: lattice neighbours would overlap; use a \
                             spacing ≥ grains.lattice.d[1]",
                            l.spacing, l.d[1]
                        ),
                    ));
                }
                finite("grains.lattice.origin[0]", l.origin[0])?;
                finite("grains.lattice.origin[1]", l.origin[1])?;
                non_negative("grains.lattice.velocity", l.velocity)?;
            }
        }
        Ok(())
    }

    /// Number of grains the section makes.
    fn count(&self) -> usize {
        match self {
            GrainSet::List(l) => l.len(),
            GrainSet::Random(r) => r.count,
            // Checked against overflow by `validate`.
            GrainSet::Lattice(l) => l.columns.saturating_mul(l.rows),
        }
    }

    /// d_max of MODEL §2: the largest free diameter of a list, or the upper bound of a range.
    fn d_max(&self) -> f64 {
        match self {
            GrainSet::List(list) => list
                .iter()
                .filter(|g| !g.fixed)
                .map(|g| g.d)
                .fold(0.0, f64::max),
            GrainSet::Random(r) => r.d[1],
            GrainSet::Lattice(l) => l.d[1],
        }
    }

    /// The grains of this section, in order (random draws from `rng`). Random placement avoids `obstacles`
    /// (the substrate).
    fn specs(&self, rng: &mut ChaCha8Rng, obstacles: &[GrainSpec]) -> Result<Vec<GrainSpec>> {
        let d_max = self.d_max();
        let free = |position: [f64; 2], d: f64| {
            GrainSpec::at_rest(position, 0.5 * d, mass_for_diameter(d, d_max), false)
        };
        Ok(match self {
            GrainSet::List(list) => list
                .iter()
                .map(|g| GrainSpec {
                    position: [g.x, g.y],
                    velocity: [g.vx, g.vy],
                    omega: g.omega,
                    radius: 0.5 * g.d,
                    mass: if g.fixed {
                        0.0
                    } else {
                        mass_for_diameter(g.d, d_max)
                    },
                    fixed: g.fixed,
                })
                .collect(),
            GrainSet::Lattice(l) => {
                let mut out = Vec::with_capacity(l.columns * l.rows);
                for r in 0..l.rows {
                    for c in 0..l.columns {
                        let d = rng.random_range(l.d[0]..=l.d[1]);
                        let p = [
                            l.origin[0] + c as f64 * l.spacing,
                            l.origin[1] + r as f64 * l.spacing,
                        ];
                        let mut g = free(p, d);
                        if l.velocity > 0.0 {
                            g.velocity = [
                                rng.random_range(-l.velocity..=l.velocity),
                                rng.random_range(-l.velocity..=l.velocity),
                            ];
                        }
                        out.push(g);
                    }
                }
                out
            }
            GrainSet::Random(r) => place_random(r, rng, obstacles)?
                .into_iter()
                .map(|(p, d)| free(p, d))
                .collect(),
        })
    }
}

/// Disks (centre, radius) by grid cell.
type CellGrid = HashMap<(i64, i64), Vec<([f64; 2], f64)>>;

/// Random sequential addition: each grain draws its diameter, then up to [`PLACEMENT_ATTEMPTS`] centres until
/// one overlaps neither an earlier grain nor an obstacle. A uniform grid of cell size ≥ every diameter makes
/// each test look at 9 cells only.
fn place_random(
    r: &RandomGrains,
    rng: &mut ChaCha8Rng,
    obstacles: &[GrainSpec],
) -> Result<Vec<([f64; 2], f64)>> {
    let cell = obstacles
        .iter()
        .map(|o| 2.0 * o.radius)
        .fold(r.d[1], f64::max);
    let key = |p: [f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: CellGrid = HashMap::new();
    for o in obstacles {
        grid.entry(key(o.position))
            .or_default()
            .push((o.position, o.radius));
    }
    let mut placed = Vec::with_capacity(r.count);
    for k in 0..r.count {
        let d = rng.random_range(r.d[0]..=r.d[1]);
        let rad = 0.5 * d;
        let mut spot = None;
        for _ in 0..PLACEMENT_ATTEMPTS {
            let p = [
                rng.random_range(r.x[0]..=r.x[1]),
                rng.random_range(r.y[0]..=r.y[1]),
            ];
            let (cx, cy) = key(p);
            let clear = (cx - 1..=cx + 1).all(|i| {
                (cy - 1..=cy + 1).all(|j| {
                    grid.get(&(i, j)).is_none_or(|v| {
                        v.iter().all(|&(q, rq)| {
                            let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                            dx * dx + dy * dy >= (rad + rq) * (rad + rq)
                        })
                    })
                })
            });
            if clear {
                spot = Some(p);
                break;
            }
        }
        let Some(p) = spot else {
            return Err(Error::input(
                "grains.random.count",
                format!(
                    "placed only {k} of {} grains without overlap ({PLACEMENT_ATTEMPTS} attempts for the \
                     next one); enlarge grains.random.x / grains.random.y or lower the count",
                    r.count
                ),
            ));
        };
        grid.entry(key(p)).or_default().push((p, rad));
        placed.push((p, d));
    }
    Ok(placed)
}

impl Substrate {
    /// Checks the section, walls included, and returns the number of fixed disks it makes.
    pub fn validate(&self) -> Result<usize> {
        let disks = self.disk_count()?;
        let walls = match &self.walls {
            Some(w) => 2 * w.per_wall()?,
            None => 0,
        };
        count_cap("substrate", disks.checked_add(walls))
    }

    /// Number of substrate disks, L / d_s, after checking `length`, `diameter` and `y`.
    fn disk_count(&self) -> Result<usize> {
        positive("substrate.length", self.length)?;
        positive("substrate.diameter", self.diameter)?;
        finite("substrate.y", self.y)?;
        let n = self.length / self.diameter;
        let whole = n.round();
        if whole < 1.0 || (n - whole).abs() > 1e-6 * n.max(1.0) {
            return Err(Error::input(
                "substrate.length",
                format!(
                    "{} is not a whole number of substrate diameters ({}): the disks touch with pitch d_s, so \
                     use a length that is a multiple of substrate.diameter",
                    self.length, self.diameter
                ),
            ));
        }
        count_cap("substrate.length", Some(whole as usize))
    }

    /// The fixed disks of a validated section, centres at −L/2 + d_s/2 + k d_s, then the walls' disks if any.
    fn specs(&self) -> Vec<GrainSpec> {
        let n = (self.length / self.diameter).round() as usize;
        let start = -0.5 * self.length + 0.5 * self.diameter;
        let disk = |x: f64, y: f64, d: f64| GrainSpec::at_rest([x, y], 0.5 * d, 0.0, true);
        let mut out: Vec<GrainSpec> = (0..n)
            .map(|k| disk(start + k as f64 * self.diameter, self.y, self.diameter))
            .collect();
        if let Some(w) = self.walls {
            let x = 0.5 * self.length + 0.5 * w.diameter;
            for k in 0..(w.height / w.diameter).ceil() as usize {
                let y = self.y + (k as f64 + 0.5) * w.diameter;
                out.push(disk(-x, y, w.diameter));
                out.push(disk(x, y, w.diameter));
            }
        }
        out
    }
}

impl Walls {
    /// Disks in each wall, after checking `height` and `diameter`.
    fn per_wall(&self) -> Result<usize> {
        positive("substrate.walls.height", self.height)?;
        positive("substrate.walls.diameter", self.diameter)?;
        let per_wall = (self.height / self.diameter).ceil();
        // Twice: both walls must fit under the cap (a float this large would saturate the cast).
        if per_wall > (MAX_GRAINS / 2) as f64 {
            return Err(Error::input(
                "substrate.walls.height",
                format!(
                    "{} / diameter {} asks for more than {MAX_GRAINS} wall disks; lower the height or raise \
                     substrate.walls.diameter",
                    self.height, self.diameter
                ),
            ));
        }
        Ok(per_wall as usize)
    }
}

/// Checks the `grains` and `substrate` sections together: each one, then their total against [`MAX_GRAINS`].
pub(super) fn validate(set: &GrainSet, substrate: Option<&Substrate>) -> Result<()> {
    set.validate()?;
    let fixed = substrate.map_or(Ok(0), Substrate::validate)?;
    count_cap("grains", set.count().checked_add(fixed)).map(|_| ())
}

/// Builds the grains of a validated scene ([`validate`]): the `grains` section first (ids 0, 1, …), then the
/// substrate. Fails only when random placement finds no room.
pub(super) fn build(set: &GrainSet, substrate: Option<&Substrate>, seed: u64) -> Result<Grains> {
    let fixed = substrate.map(Substrate::specs).unwrap_or_default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let specs = set.specs(&mut rng, &fixed)?;
    let mut grains = Grains::new();
    let ids: Vec<_> = specs
        .iter()
        .chain(fixed.iter())
        .map(|s| grains.push(s))
        .collect();
    if let GrainSet::List(list) = set {
        for (g, &id) in list.iter().zip(&ids) {
            if g.force.is_some() || g.torque.is_some() {
                grains.set_load(id, g.force.unwrap_or([0.0; 2]), g.torque.unwrap_or(0.0));
            }
        }
    }
    Ok(grains)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn substrate_spans_its_length_with_touching_disks() {
        let s = Substrate {
            length: 20.0,
            diameter: 0.1,
            y: 0.0,
            walls: None,
        };
        assert_eq!(s.validate().unwrap(), 200);
        let d = s.specs();
        assert_eq!(d.len(), 200);
        assert!((d[0].position[0] - (-10.0 + 0.05)).abs() < 1e-12);
        assert!((d[199].position[0] - (10.0 - 0.05)).abs() < 1e-9);
        assert!(d.iter().all(|g| g.fixed && g.radius == 0.05));
        let bad = Substrate { length: 20.05, ..s };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn walls_stand_just_beyond_the_substrate_ends() {
        let s = Substrate {
            length: 20.0,
            diameter: 0.1,
            y: 0.0,
            walls: Some(Walls {
                height: 5.0,
                diameter: 1.0,
            }),
        };
        assert_eq!(s.validate().unwrap(), 210);
        let d = s.specs();
        let walls: Vec<_> = d.iter().filter(|g| g.radius == 0.5).collect();
        assert_eq!(walls.len(), 10);
        // Inner surfaces at x = ±L/2, bottom disk resting on the substrate's centre line, touching columns.
        assert!(walls
            .iter()
            .all(|g| (g.position[0].abs() - 10.5).abs() < 1e-12 && g.fixed));
        let lowest = walls
            .iter()
            .map(|g| g.position[1])
            .fold(f64::INFINITY, f64::min);
        let highest = walls.iter().map(|g| g.position[1]).fold(0.0, f64::max);
        assert_eq!((lowest, highest), (0.5, 4.5));
    }

    #[test]
    fn walls_are_checked_with_the_substrate() {
        let field = |walls: Walls| match (Substrate {
            length: 20.0,
            diameter: 0.1,
            y: 0.0,
            walls: Some(walls),
        })
        .validate()
        {
            Err(Error::Input { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let w = |height, diameter| Walls { height, diameter };
        assert_eq!(field(w(0.0, 1.0)), "substrate.walls.height");
        assert_eq!(field(w(f64::NAN, 1.0)), "substrate.walls.height");
        assert_eq!(field(w(5.0, -1.0)), "substrate.walls.diameter");
        assert_eq!(field(w(1e300, 1.0)), "substrate.walls.height");
    }

    #[test]
    fn random_placement_has_no_overlap_and_is_seeded() {
        let set = GrainSet::Random(RandomGrains {
            count: 150,
            x: [-8.0, 8.0],
            y: [1.0, 15.0],
            d: [0.95, 1.05],
        });
        let sub = Substrate {
            length: 20.0,
            diameter: 0.1,
            y: 0.0,
            walls: None,
        };
        let a = build(&set, Some(&sub), 7).unwrap();
        let b = build(&set, Some(&sub), 7).unwrap();
        let c = build(&set, Some(&sub), 8).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.x, c.x);
        assert_eq!(a.n_free, 150);
        assert_eq!(a.len(), 350);
        // Substrate disks touch each other; every other pair must be clear.
        for i in 0..a.n_free {
            for j in (i + 1)..a.len() {
                let (dx, dy) = (a.x[j] - a.x[i], a.y[j] - a.y[i]);
                assert!(
                    (dx * dx + dy * dy).sqrt() >= a.radius[i] + a.radius[j],
                    "{i} {j}"
                );
            }
        }
        // Masses against the upper diameter bound (MODEL §2).
        for i in 0..a.n_free {
            let d = 2.0 * a.radius[i];
            assert!((a.mass(i) - (d / 1.05).powi(2)).abs() < 1e-12);
        }
    }

    #[test]
    fn impossible_random_placement_is_refused() {
        let set = GrainSet::Random(RandomGrains {
            count: 50,
            x: [0.0, 2.0],
            y: [0.0, 2.0],
            d: [1.0, 1.0],
        });
        let e = build(&set, None, 0).unwrap_err();
        assert!(matches!(e, Error::Input { ref field, .. } if field == "grains.random.count"));
    }

    #[test]
    fn list_masses_use_the_largest_free_diameter() {
        let g = |d: f64, fixed: bool| GrainEntry {
            x: 0.0,
            y: 0.0,
            d,
            vx: 0.0,
            vy: 0.0,
            omega: 0.0,
            fixed,
            force: None,
            torque: None,
        };
        let set = GrainSet::List(vec![g(0.5, false), g(1.0, false), g(3.0, true)]);
        let grains = build(&set, None, 0).unwrap();
        assert_eq!(grains.n_free, 2);
        assert_eq!(grains.mass(0), 0.25);
        assert_eq!(grains.mass(1), 1.0);
        assert!((grains.inv_inertia[1] - 8.0).abs() < 1e-12);
    }
}
