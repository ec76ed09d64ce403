//! The engine contract: what every engine must do, written once as functions generic over the engine and
//! instantiated for each (native f64, Rapier with either [`Detection`]) by [`engine_contract!`] at the end.
//! Engine-specific tests stay with their engine (native: cell list; Rapier: its sets, detection variants),
//! reusing these helpers. Run: `cargo test --release --lib engine::`.

use std::collections::BTreeSet;

use granpile_hooks::rolling::RollingConfig;
use granpile_hooks::tangential::TangentialConfig;
use granpile_hooks::{Advance, ContactGeometry, ContactLaws, Kinematics, LawConfig, Real};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::verlet::{VerletList, BUDGET_DIAMETERS};
use super::{ContactRecord, Engine, Setup};
use crate::state::{assert_bit_identical, mass_for_diameter, GrainId, GrainSpec, Grains};

/// An engine under test, with a view of its Verlet list.
pub(super) trait Subject: Engine {
    /// The Verlet list as it stands.
    fn listed(&self) -> Listed;
    /// Re-detects as after a slot change, without one (the history goes by id and back).
    fn redetect(&mut self);
}

/// A view of an engine's Verlet list.
pub(super) struct Listed {
    /// Slot pairs, or `None` while detached (slots changed, the next detection rebuilds).
    pub(super) pairs: Option<Vec<(u32, u32)>>,
    /// Lengths of the touching flags and of the history, and the history stride.
    pub(super) touching: usize,
    pub(super) history: usize,
    pub(super) stride: usize,
    /// The grains with the free ones at their positions of the last rebuild.
    pub(super) at_rebuild: Grains,
    pub(super) skin: f64,
    /// The displacement budgets of the free slots and the watched pairs of the last rebuild.
    pub(super) budgets: Vec<f64>,
    pub(super) watched: Vec<(u32, u32)>,
}

impl Listed {
    /// The view of `v`, the list of an engine holding `g`.
    pub(super) fn of<F: Real>(v: &VerletList<F>, g: &Grains) -> Self {
        let p = v.pairs();
        let mut at_rebuild = g.clone();
        let (ax, ay) = v.anchors();
        if !v.is_detached() {
            at_rebuild.x[..ax.len()].copy_from_slice(ax);
            at_rebuild.y[..ay.len()].copy_from_slice(ay);
        }
        Self {
            pairs: (!v.is_detached())
                .then(|| p.i.iter().copied().zip(p.j.iter().copied()).collect()),
            touching: p.touching.len(),
            history: p.history.len(),
            stride: p.stride,
            at_rebuild,
            skin: v.skin(),
            budgets: v.budgets().per_grain().to_vec(),
            watched: v.budgets().watched(),
        }
    }
}

/// A seeded generator for test scenes.
pub(super) struct Rng(ChaCha8Rng);

impl Rng {
    pub(super) fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }
    /// Uniform in [0, 1).
    pub(super) fn next(&mut self) -> f64 {
        self.0.random_range(0.0..1.0)
    }
    /// Uniform in [a, b) (a when b = a).
    pub(super) fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

pub(super) const D_MAX: f64 = 1.05;

/// The paper's law set, with fixed rolling resistance if `rolling`.
pub(super) fn laws(rolling: bool) -> ContactLaws<f64> {
    let mut cfg = LawConfig::default();
    if rolling {
        cfg.rolling = RollingConfig::fixed(0.05, 0.0);
    }
    ContactLaws::compile(&cfg).unwrap()
}

pub(super) fn setup(
    grains: Grains,
    laws: ContactLaws<f64>,
    dt: f64,
    gravity: f64,
    skin: f64,
) -> Setup {
    Setup {
        grains,
        laws,
        dt,
        gravity: [0.0, -gravity],
        skin,
    }
}

/// A free grain of diameter `d` at rest.
pub(super) fn free(x: f64, y: f64, d: f64) -> GrainSpec {
    GrainSpec::at_rest([x, y], 0.5 * d, mass_for_diameter(d, D_MAX), false)
}

/// A free grain of random diameter in [0.95, 1.05) and random velocities up to `v`.
pub(super) fn random_free(rng: &mut Rng, x: f64, y: f64, v: f64) -> GrainSpec {
    GrainSpec {
        velocity: [rng.range(-v, v), rng.range(-v, v)],
        omega: rng.range(-v, v),
        ..free(x, y, rng.range(0.95, 1.05))
    }
}

/// Fixed disks of diameter 0.1 on y = 0, touching, centres from `x0` to `x1`.
pub(super) fn substrate(g: &mut Grains, x0: f64, x1: f64) -> Vec<GrainId> {
    let n = ((x1 - x0) / 0.1).round() as usize;
    (0..=n)
        .map(|k| {
            g.push(&GrainSpec::at_rest(
                [x0 + 0.1 * k as f64, 0.0],
                0.05,
                0.0,
                true,
            ))
        })
        .collect()
}

/// Random polydisperse free grains (overlaps below 0.05) above a substrate row of d = 0.1 disks, plus two large
/// fixed disks, pushed in a mixed order so that free and fixed slots interleave in id; shifted by `offset`
/// along x (far from the origin, Rapier's f32 positions are coarse).
pub(super) fn scene(seed: u64, n_free: usize, width: f64, offset: f64) -> Grains {
    let mut rng = Rng::new(seed);
    let mut g = Grains::new();
    let n_sub = (width / 0.1) as usize;
    let sub_x = |k: usize| offset - 0.5 * width + 0.05 + 0.1 * k as f64;
    let mut placed: Vec<[f64; 3]> = Vec::new();
    let mut k_sub = 0;
    while placed.len() < n_free {
        if k_sub < n_sub && rng.next() < 0.5 {
            g.push(&GrainSpec::at_rest([sub_x(k_sub), 0.0], 0.05, 0.0, true));
            k_sub += 1;
            continue;
        }
        let s = loop {
            let x = offset + rng.range(-0.5 * width + 0.6, 0.5 * width - 0.6);
            let y = rng.range(0.7, 0.7 + 1.3 * n_free as f64 / width);
            let s = random_free(&mut rng, x, y, 0.3);
            if placed
                .iter()
                .all(|p| ((p[0] - x).powi(2) + (p[1] - y).powi(2)).sqrt() > p[2] + s.radius - 0.05)
            {
                break s;
            }
        };
        placed.push([s.position[0], s.position[1], s.radius]);
        g.push(&s);
    }
    for k in k_sub..n_sub {
        g.push(&GrainSpec::at_rest([sub_x(k), 0.0], 0.05, 0.0, true));
    }
    for x in [-0.5 * width - 1.0, 0.5 * width + 1.0] {
        g.push(&GrainSpec::at_rest([offset + x, 1.0], 1.0, 0.0, true));
    }
    g
}

/// A small frictional heap: 60 grains on a lattice dropped on a substrate.
pub(super) fn small_heap() -> Grains {
    let mut g = Grains::new();
    substrate(&mut g, -6.0, 6.0);
    let mut rng = Rng::new(7);
    for row in 0..6 {
        for col in 0..10 {
            let d = rng.range(0.95, 1.05);
            let x = -5.4 + 1.2 * col as f64 + rng.range(-0.05, 0.05);
            g.push(&free(x, 0.6 + 1.2 * row as f64, d));
        }
    }
    g
}

/// A grain of diameter 1 on a substrate from −3 to 3, overlapping a few disks.
fn grain_on_substrate(x: f64) -> (Grains, Vec<GrainId>, GrainId) {
    let mut g = Grains::new();
    let sub = substrate(&mut g, -3.0, 3.0);
    let id = g.push(&free(x, 0.54, 1.0));
    (g, sub, id)
}

/// Grain B rests on the substrate, C is balanced on top of B with a spin, A is far away. Removing A swaps C
/// in front of B: the B–C pair is then evaluated as (C, B), and its rolling history must follow.
fn stack() -> (Grains, [GrainId; 3]) {
    let mut g = Grains::new();
    let a = g.push(&free(-20.0, 5.0, 1.0));
    let b = g.push(&free(0.0, 0.5 + 0.05 - 0.001, 1.0));
    let mut top = free(0.0, 1.55 - 0.002, 1.0);
    top.omega = 0.5;
    let c = g.push(&top);
    substrate(&mut g, -2.0, 2.0);
    (g, [a, b, c])
}

/// Every slot pair i < j, not both fixed, closer than r_i + r_j + `extra`: the list's definition, O(N²).
pub(super) fn brute_force(g: &Grains, extra: f64) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for i in 0..g.len() {
        for j in i + 1..g.len() {
            if !g.is_free(i) && !g.is_free(j) {
                continue;
            }
            let (dx, dy) = (g.x[j] - g.x[i], g.y[j] - g.y[i]);
            let reach = g.radius[i] + g.radius[j] + extra;
            if dx * dx + dy * dy < reach * reach {
                out.push((i as u32, j as u32));
            }
        }
    }
    out
}

/// The touching pairs by id (coincident centres have no contact geometry).
fn touching_ids(g: &Grains) -> BTreeSet<(GrainId, GrainId)> {
    brute_force(g, 0.0)
        .into_iter()
        .filter(|&(i, j)| g.x[i as usize] != g.x[j as usize] || g.y[i as usize] != g.y[j as usize])
        .map(|(i, j)| {
            let (a, b) = (g.id[i as usize], g.id[j as usize]);
            (a.min(b), a.max(b))
        })
        .collect()
}

fn contact_ids(e: &impl Engine) -> BTreeSet<(GrainId, GrainId)> {
    e.contacts().iter().map(|r| (r.i, r.j)).collect()
}

/// Unless detached, the list is exactly the brute-force set at the rebuild positions, in strictly ascending
/// order, and every pair touching now is in it.
pub(super) fn check_list(e: &impl Subject, what: &str) {
    let l = e.listed();
    let Some(pairs) = l.pairs else {
        return;
    };
    assert!(
        pairs.windows(2).all(|w| w[0] < w[1]),
        "{what}: not canonical"
    );
    assert_eq!(
        pairs,
        brute_force(&l.at_rebuild, l.skin),
        "{what}: list differs from brute force"
    );
    assert_eq!(l.touching, pairs.len());
    assert_eq!(l.history, pairs.len() * l.stride);
    for p in brute_force(e.grains(), 0.0) {
        assert!(
            pairs.binary_search(&p).is_ok(),
            "{what}: touching pair {p:?} not listed"
        );
    }
}

/// The contacts are the touching pairs (the statistics count them too, unless grains were removed since the
/// last evaluation), and the list is right.
fn check_contacts(e: &impl Subject, what: &str, with_stats: bool) {
    check_list(e, what);
    let touching = touching_ids(e.grains());
    assert_eq!(contact_ids(e), touching, "{what}: contacts");
    if with_stats {
        assert_eq!(e.stats().contacts, touching.len(), "{what}: stats");
    }
}

/// Bit-identical states, contacts and statistics.
pub(super) fn assert_same(a: &dyn Engine, b: &dyn Engine, what: &str) {
    assert_bit_identical(a.grains(), b.grains(), what);
    assert_eq!(
        a.grains().state_hash(),
        b.grains().state_hash(),
        "{what}: state hash"
    );
    assert_eq!(a.contacts(), b.contacts(), "{what}: contacts");
    assert_eq!(a.stats(), b.stats(), "{what}: stats");
}

pub(super) fn pair_list_matches_brute_force<E: Subject>(build: impl Fn(Setup) -> E) {
    for (seed, offset) in [(0, 0.0), (1, 0.0), (2, 2000.0)] {
        let what = |t: &str| format!("seed {seed} at x + {offset}: {t}");
        let mut e = build(setup(
            scene(seed, 150, 14.0, offset),
            laws(true),
            2e-3,
            1.0,
            0.25,
        ));
        check_contacts(&e, &what("construction"), true);
        let mut rebuilds_checked = 0;
        let mut rng = Rng::new(100 + seed);
        for round in 0..3 {
            for step in 0..800 {
                let before = e.detections();
                e.step();
                if e.detections() != before {
                    // Built during this step at the current positions.
                    check_list(&e, &what("rebuild"));
                    rebuilds_checked += 1;
                }
                if step % 40 == 0 {
                    check_contacts(&e, &what("step"), true);
                }
            }
            // A row of grains above the pile and one overlapping a grain: their contacts appear with the next
            // force evaluation.
            let g = e.grains();
            let (x0, y0) = (g.x[0], g.y[0]);
            let mut specs: Vec<GrainSpec> = (0..8)
                .map(|k| {
                    random_free(
                        &mut rng,
                        offset - 5.6 + 1.6 * k as f64,
                        14.0 + round as f64,
                        0.1,
                    )
                })
                .collect();
            specs.push(free(x0 + 0.9, y0, 1.0));
            let new = e.add_grains(&specs);
            assert_eq!(new.len(), 9);
            check_list(&e, &what("after add"));
            assert!(contact_ids(&e)
                .iter()
                .all(|(a, b)| !new.contains(a) && !new.contains(b)));
            e.step();
            check_contacts(&e, &what("added"), true);
            assert!(contact_ids(&e)
                .iter()
                .any(|&(a, b)| a == new[8] || b == new[8]));
            // Random grains (free and fixed) and the last slot removed.
            let g = e.grains();
            let mut ids: Vec<GrainId> = (0..6)
                .map(|_| g.id[(rng.next() * g.len() as f64) as usize])
                .collect();
            ids.push(g.id[g.len() - 1]);
            e.remove_grains(&ids);
            for id in &ids {
                assert_eq!(e.grains().slot(*id), None);
            }
            check_contacts(&e, &what("after remove"), false);
        }
        assert!(
            rebuilds_checked > 10,
            "too few rebuilds: {rebuilds_checked}"
        );
        assert!(e.stats().contacts > 100, "scene never packed");
    }
}

/// A small falling, colliding scene with friction and rolling: every contact quantity is exercised.
fn run_scene<E: Subject>(build: impl Fn(Setup) -> E, skin: f64, steps: u64) -> E {
    let mut e = build(setup(scene(11, 60, 8.0, 0.0), laws(true), 2e-3, 1.0, skin));
    e.run(steps);
    e
}

pub(super) fn trajectories_do_not_depend_on_the_skin<E: Subject>(build: impl Fn(Setup) -> E) {
    let a = run_scene(&build, 0.3, 3000);
    let b = run_scene(&build, 0.1, 3000);
    let c = run_scene(&build, 0.0, 3000);
    assert!(b.detections() > a.detections());
    assert_eq!(c.detections(), 3001, "skin 0: every step");
    let ca = a.contacts();
    assert!(ca.len() > 30, "too few contacts: {}", ca.len());
    assert!(ca
        .iter()
        .any(|r| r.history[0] != 0.0 && r.history[1] != 0.0));
    for (other, what) in [(&b, "skin 0.1"), (&c, "skin 0")] {
        assert_same(&a, other, what);
    }

    // A heap settling.
    let steps = 2_500;
    let heap = |skin: f64| {
        let mut e = build(setup(small_heap(), laws(true), 1e-3, 1.0, skin));
        e.run(steps);
        e
    };
    let reference = heap(0.0);
    assert!(reference.stats().contacts > 50);
    assert_eq!(reference.detections(), steps + 1, "skin 0: every step");
    for skin in [0.1, 0.4] {
        let e = heap(skin);
        assert!(
            e.detections() < steps / 4,
            "skin {skin}: {}",
            e.detections()
        );
        assert_same(&reference, &e, &format!("heap, skin {skin}"));
    }
}

/// The other history layouts (0 values: frictionless; 1 value: friction only) take their own force-loop path.
pub(super) fn trajectories_do_not_depend_on_the_skin_for_every_layout<E: Subject>(
    build: impl Fn(Setup) -> E,
) {
    for (tangential, stride) in [
        (TangentialConfig::None, 0),
        (TangentialConfig::default(), 1),
    ] {
        let run = |skin: f64| {
            let cfg = LawConfig {
                tangential: tangential.clone(),
                ..Default::default()
            };
            let laws = ContactLaws::compile(&cfg).unwrap();
            let mut e = build(setup(scene(12, 50, 8.0, 0.0), laws, 2e-3, 1.0, skin));
            assert_eq!(e.listed().stride, stride);
            e.run(2000);
            e
        };
        let (a, b) = (run(0.3), run(0.05));
        assert!(b.detections() > a.detections());
        assert!(a.stats().contacts > 20);
        assert_same(&a, &b, &format!("stride {stride}"));
    }
}

pub(super) fn degenerate_scenes_step<E: Subject>(build: impl Fn(Setup) -> E) {
    let mut only_fixed = Grains::new();
    only_fixed.push(&GrainSpec::at_rest([0.0, 0.0], 0.5, 0.0, true));
    only_fixed.push(&GrainSpec::at_rest([0.5, 0.0], 0.5, 0.0, true));
    let mut one = Grains::new();
    one.push(&random_free(&mut Rng::new(9), 0.0, 0.0, 1.0));
    for (g, what) in [
        (Grains::new(), "empty"),
        (only_fixed, "only fixed"),
        (one, "one grain"),
    ] {
        let mut e = build(setup(g, laws(true), 2e-3, 1.0, 0.2));
        e.run(50);
        assert_eq!(e.steps(), 50, "{what}");
        check_list(&e, what);
    }
}

pub(super) fn checkpoint_restart_is_bit_identical<E: Subject>(build: impl Fn(Setup) -> E) {
    for grains_first in [true, false] {
        let mut straight = build(setup(small_heap(), laws(true), 1e-3, 1.0, 0.1));
        straight.run(1_500);
        // A removal before the checkpoint, so that ids and slots disagree.
        let victim = straight.grains().id[3];
        straight.remove_grains(&[victim]);
        straight.run(300);

        // Through JSON, as a checkpoint file would (exact only with serde_json's `float_roundtrip`).
        let saved = serde_json::to_string(&(
            straight.grains(),
            straight.contacts(),
            straight.time(),
            straight.steps(),
        ))
        .unwrap();
        let (grains, contacts, time, steps): (Grains, Vec<ContactRecord>, f64, u64) =
            serde_json::from_str(&saved).unwrap();
        assert!(contacts.len() > 40, "{} contacts", contacts.len());
        // Another skin, so that the restarted engine detects at other steps.
        let mut restarted = build(setup(grains.clone(), laws(true), 1e-3, 1.0, 0.35));
        if grains_first {
            restarted.restore_grains(grains);
            restarted.restore_contacts(&contacts);
        } else {
            restarted.restore_contacts(&contacts);
            restarted.restore_grains(grains);
        }
        restarted.set_clock(time, steps);
        assert_eq!(restarted.contacts(), contacts);

        straight.run(700);
        restarted.run(700);
        let what = format!("restart, grains restored first: {grains_first}");
        assert_same(&straight, &restarted, &what);
        assert_eq!(straight.time().to_bits(), restarted.time().to_bits());
        assert_eq!(straight.steps(), restarted.steps());
    }
}

pub(super) fn reversed_records_mean_the_same_contact<E: Subject>(build: impl Fn(Setup) -> E) {
    let mut e = run_scene(&build, 0.2, 1500);
    let records = e.contacts();
    let rolling = laws(true).layout().rolling.unwrap();
    assert!(records.len() > 30 && records.iter().any(|r| r.history[rolling] != 0.0));
    let flipped: Vec<ContactRecord> = records
        .iter()
        .map(|r| {
            // History oriented from the record's i: the rolling displacement changes sign.
            let mut history = r.history.clone();
            history[rolling] = -history[rolling];
            ContactRecord {
                i: r.j,
                j: r.i,
                history,
            }
        })
        .collect();
    let mut f = build(setup(e.grains().clone(), laws(true), 2e-3, 1.0, 0.2));
    f.restore_contacts(&flipped);
    assert_eq!(f.contacts(), records, "into a new engine");
    e.restore_contacts(&flipped);
    assert_eq!(e.contacts(), records, "into the running engine");
}

fn momentum(g: &Grains) -> [f64; 2] {
    let mut p = [0.0; 2];
    for s in 0..g.n_free {
        p[0] += g.vx[s] / g.inv_mass[s];
        p[1] += g.vy[s] / g.inv_mass[s];
    }
    p
}

pub(super) fn head_on_collision_conserves_momentum<E: Subject>(build: impl Fn(Setup) -> E) {
    // Unequal grains, offset by a fraction of a radius so friction and rotation take part.
    let mut g = Grains::new();
    g.push(&GrainSpec {
        velocity: [1.0, 0.0],
        omega: 0.3,
        ..free(-1.0, 0.0, 1.0)
    });
    g.push(&GrainSpec {
        velocity: [-0.7, 0.05],
        omega: -1.0,
        ..free(1.0, 0.2, 0.95)
    });
    let p0 = momentum(&g);
    let mut e = build(setup(g, laws(true), 1e-3, 0.0, 0.1));
    let mut touched = 0;
    for _ in 0..3000 {
        e.step();
        touched += e.stats().contacts;
        let p = momentum(e.grains());
        for k in 0..2 {
            assert!(
                (p[k] - p0[k]).abs() < 1e-14,
                "momentum {k}: {} vs {}",
                p[k],
                p0[k]
            );
        }
    }
    assert!(touched > 20, "the grains never collided");
    let g = e.grains();
    assert_eq!(e.stats().contacts, 0, "the grains did not separate");
    assert!(g.vx[0] < 0.0 && g.vx[1] > 0.0, "no rebound");
}

pub(super) fn oblique_collision_conserves_angular_momentum<E: Subject>(build: impl Fn(Setup) -> E) {
    let mut g = Grains::new();
    let mut a = free(-0.7, 0.0, 0.95);
    a.velocity = [1.0, 0.05];
    a.omega = 3.0;
    let mut b = free(0.7, 0.35, 1.05);
    b.velocity = [-0.8, 0.0];
    b.omega = -1.0;
    g.push(&a);
    g.push(&b);
    let mut e = build(setup(g, laws(true), 1e-3, 0.0, 0.1));
    let momenta = |g: &Grains| {
        let (mut p, mut l) = ([0.0; 2], 0.0);
        for s in 0..g.n_free {
            let m = g.mass(s);
            p[0] += m * g.vx[s];
            p[1] += m * g.vy[s];
            l += m * (g.x[s] * g.vy[s] - g.y[s] * g.vx[s]) + g.omega[s] / g.inv_inertia[s];
        }
        (p, l)
    };
    let (p0, l0) = momenta(e.grains());
    let mut touched = 0;
    for _ in 0..2_000 {
        e.step();
        touched += e.stats().contacts;
    }
    assert!(touched > 30, "they collided ({touched} contact steps)");
    assert_eq!(e.stats().contacts, 0, "and separated");
    let (p1, l1) = momenta(e.grains());
    for k in 0..2 {
        assert!((p1[k] - p0[k]).abs() < 1e-13, "{p0:?} → {p1:?}");
    }
    assert!((l1 - l0).abs() < 1e-12, "{l0} → {l1}");
    // The collision changed the motion (it was not a miss).
    assert!((e.grains().vx[0] - 1.0).abs() > 0.1);
}

fn without(records: &[ContactRecord], id: GrainId) -> Vec<ContactRecord> {
    records
        .iter()
        .filter(|r| r.i != id && r.j != id)
        .cloned()
        .collect()
}

pub(super) fn removing_a_grain_removes_exactly_its_contacts<E: Subject>(
    build: impl Fn(Setup) -> E,
) {
    let mut e = run_scene(&build, 0.2, 3000);
    let before = e.contacts();
    // The free grain with the most contacts.
    let mut count = std::collections::BTreeMap::new();
    let g = e.grains();
    for r in &before {
        for id in [r.i, r.j] {
            if g.is_free(g.slot(id).unwrap()) {
                *count.entry(id).or_insert(0) += 1;
            }
        }
    }
    let (&victim, &n) = count.iter().max_by_key(|(_, &n)| n).unwrap();
    assert!(n >= 2);
    e.remove_grains(&[victim]);
    let after = e.contacts();
    assert!(after.iter().all(|r| r.i != victim && r.j != victim));
    // Everything else survives, history bit for bit (in id orientation, whatever the new slot order).
    assert_eq!(after, without(&before, victim));

    // Removing a fixed grain under the pile as well.
    let g = e.grains();
    let sub = before
        .iter()
        .map(|r| r.j)
        .find(|&id| g.slot(id).is_some_and(|s| !g.is_free(s)))
        .unwrap();
    e.remove_grains(&[sub]);
    assert_eq!(e.contacts(), without(&after, sub));

    // Adding grains leaves the others' contacts alone.
    let mut rng = Rng::new(3);
    let ids = e.add_grains(&[random_free(&mut rng, 0.0, 30.0, 0.0)]);
    assert_eq!(e.contacts(), without(&without(&after, sub), ids[0]));
    e.run(200);
    check_list(&e, "after changes");
}

/// Pushes the grains of `src` at `slots`, in that order, into `dst`; records the new id of each old id.
fn push_copy(src: &Grains, slots: &[usize], dst: &mut Grains, new_id: &mut [GrainId]) {
    for &s in slots {
        let id = dst.push(&src.spec(s));
        new_id[src.id[s] as usize] = id;
        // `spec` gives m = 1/(1/m), which may round: copy the inverse masses exactly.
        let d = dst.slot(id).unwrap();
        dst.inv_mass[d] = src.inv_mass[s];
        dst.inv_inertia[d] = src.inv_inertia[s];
    }
}

/// Removing a grain reshuffles slots (the last free grain takes its slot), which reverses the slot order of
/// that grain's free–free pairs. The physics must not notice: a run where an isolated grain sitting in slot 0
/// is removed must follow the run that never had it, to round-off (the summation order changes, so not bit
/// for bit).
pub(super) fn slot_reshuffle_keeps_the_physics<E: Subject>(build: impl Fn(Setup) -> E) {
    let scene = scene(11, 60, 8.0, 0.0);
    let start = |g: Grains| build(setup(g, laws(true), 2e-3, 1.0, 0.2));
    // Probe for a well-connected free grain and put it in the last free slot, the one removal moves.
    let mut probe = start(scene.clone());
    probe.run(1500);
    let free_free = |e: &E, id: GrainId| {
        let g = e.grains();
        e.contacts()
            .iter()
            .filter(|r| (r.i == id || r.j == id) && r.history[1] != 0.0)
            .filter(|r| [r.i, r.j].iter().all(|&k| g.is_free(g.slot(k).unwrap())))
            .count()
    };
    let pg = probe.grains();
    let victim = (0..pg.n_free)
        .max_by_key(|&s| free_free(&probe, pg.id[s]))
        .map(|s| pg.id[s])
        .unwrap();
    let v_slot = scene.slot(victim).unwrap();
    let mut order: Vec<usize> = (0..scene.n_free).filter(|&s| s != v_slot).collect();
    order.push(v_slot);
    order.extend(scene.n_free..scene.len());

    let mut base = Grains::new();
    let mut b_id = vec![0; scene.ids_issued()];
    push_copy(&scene, &order, &mut base, &mut b_id);
    let mut with = Grains::new();
    let lonely = with.push(&GrainSpec::at_rest([0.0, 500.0], 0.5, 1.0, false));
    let mut w_id = vec![0; scene.ids_issued()];
    push_copy(&scene, &order, &mut with, &mut w_id);
    // Id in `with` of each id in `base`.
    let mut a_id = vec![0; base.ids_issued()];
    for old in 0..scene.ids_issued() {
        a_id[b_id[old] as usize] = w_id[old];
    }
    let mut a = start(with);
    let mut b = start(base);
    a.run(1500);
    b.run(1500);
    let same = |a: &E, b: &E, tol: f64| {
        let (ga, gb) = (a.grains(), b.grains());
        let mut worst: f64 = 0.0;
        for sb in 0..gb.len() {
            let sa = ga.slot(a_id[gb.id[sb] as usize]).unwrap();
            for (u, v) in [
                (&ga.x, &gb.x),
                (&ga.y, &gb.y),
                (&ga.vx, &gb.vx),
                (&ga.omega, &gb.omega),
            ] {
                worst = worst.max((u[sa] - v[sb]).abs());
            }
        }
        assert!(worst <= tol, "runs differ by {worst}");
        let mut rb: Vec<_> = b
            .contacts()
            .into_iter()
            .map(|r| {
                let (i, j) = (a_id[r.i as usize], a_id[r.j as usize]);
                // Ids may compare the other way round in `a`: the rolling displacement flips with them.
                if i < j {
                    (i, j, r.history)
                } else {
                    (j, i, vec![r.history[0], -r.history[1]])
                }
            })
            .collect();
        rb.sort_by_key(|r| (r.0, r.1));
        let ra: Vec<_> = a
            .contacts()
            .into_iter()
            .map(|r| (r.i, r.j, r.history))
            .collect();
        assert_eq!(ra.len(), rb.len());
        for (p, q) in ra.iter().zip(&rb) {
            assert_eq!((p.0, p.1), (q.0, q.1));
            for (x, y) in p.2.iter().zip(&q.2) {
                assert!((x - y).abs() <= tol, "history {x} vs {y}");
            }
        }
    };
    same(&a, &b, 0.0);
    let moved = w_id[victim as usize];
    assert_eq!(a.grains().slot(moved), Some(a.grains().n_free - 1));
    assert!(
        free_free(&a, moved) > 0,
        "the moved grain has no rolling contact"
    );
    a.remove_grains(&[lonely]);
    assert_eq!(a.grains().slot(lonely), None);
    assert_eq!(a.grains().slot(moved), Some(0));
    a.run(300);
    b.run(300);
    same(&a, &b, 1e-9);
}

pub(super) fn history_orientation_follows_slot_swaps<E: Subject>(build: impl Fn(Setup) -> E) {
    let (g, [a, b, c]) = stack();
    let mut with_removal = build(setup(g.clone(), laws(true), 1e-3, 1.0, 0.1));
    let mut without = build(setup(g, laws(true), 1e-3, 1.0, 0.1));
    with_removal.run(300);
    without.run(300);
    with_removal.remove_grains(&[a]);
    // The same re-detection in the reference run (nothing removed).
    without.redetect();
    let gw = with_removal.grains();
    assert!(gw.slot(c).unwrap() < gw.slot(b).unwrap(), "C now before B");
    let rec = |e: &E| {
        e.contacts()
            .into_iter()
            .find(|r| (r.i, r.j) == (b, c))
            .expect("B–C contact")
    };
    let rolling = laws(true).layout().rolling.unwrap();
    let r0 = rec(&without);
    assert!(r0.history[rolling].abs() > 1e-5, "rolling history built up");
    assert_eq!(rec(&with_removal), r0);

    with_removal.run(400);
    without.run(400);
    let (r1, r2) = (rec(&without), rec(&with_removal));
    for k in 0..r1.history.len() {
        assert!(
            (r1.history[k] - r2.history[k]).abs() < 1e-12,
            "{r1:?} vs {r2:?}"
        );
    }
    for id in [b, c] {
        let (g1, g2) = (without.grains(), with_removal.grains());
        let (s1, s2) = (g1.slot(id).unwrap(), g2.slot(id).unwrap());
        assert!((g1.omega[s1] - g2.omega[s2]).abs() < 1e-12);
        assert!((g1.x[s1] - g2.x[s2]).abs() < 1e-12);
    }
}

pub(super) fn resting_grain_forces_match_direct_sum<E: Subject>(build: impl Fn(Setup) -> E) {
    for rolling in [false, true] {
        let (g0, _, id) = grain_on_substrate(0.03);
        let laws = laws(rolling);
        let mut e = build(setup(g0, laws.clone(), 1e-3, 1.0, 0.1));
        let g = e.grains();
        let s = g.slot(id).unwrap();

        // Direct: the kernel against every substrate disk, at rest, with fresh history.
        let (mut fx, mut fy, mut tq, mut n) = (0.0, 0.0, 0.0, 0);
        for k in 0..g.len() {
            if k == s {
                continue;
            }
            let dx = [g.x[k] - g.x[s], g.y[k] - g.y[s]];
            let Some(geom) = ContactGeometry::from_separation(dx, g.radius[s], g.radius[k]) else {
                continue;
            };
            let mut h = vec![0.0; laws.history_len()];
            let advance = Advance {
                dt: 0.0,
                fresh: true,
            };
            let r = laws.evaluate(
                &geom,
                g.effective_mass(s, k),
                &Kinematics::default(),
                &mut h,
                advance,
            );
            // At rest the normal force is the spring alone.
            assert!((r.f_n - 1000.0 * geom.overlap).abs() < 1e-12);
            fx -= r.force_on_j[0];
            fy -= r.force_on_j[1];
            tq += r.torque_i;
            n += 1;
        }
        assert!(n >= 2, "the grain touches several disks ({n})");
        assert_eq!(e.stats().contacts, n);
        for (a, b) in [(g.fx[s], fx), (g.fy[s], fy), (g.torque[s], tq)] {
            assert!((a - b).abs() < 1e-12, "engine {a} vs direct {b}");
        }
        assert!(fy > 0.0);

        // Settled (the rocking in the pocket between two disks decays slowly), the substrate carries the
        // weight and the grain is at rest (MODEL §5.3 thresholds).
        e.run(120_000);
        let g = e.grains();
        let s = g.slot(id).unwrap();
        let m = g.mass(s);
        assert!(g.kinetic_energy() < 1e-8, "at rest: {}", g.kinetic_energy());
        // Net force (contacts + gravity) below 1e-4 m g, net torque below 1e-4.
        assert!((g.fy[s] - m).abs() < 1e-4 * m, "{} vs weight {m}", g.fy[s]);
        assert!(
            g.fx[s].abs() < 1e-4 * m,
            "rolling {rolling}: fx {}",
            g.fx[s]
        );
        assert!(g.torque[s].abs() < 1e-4);
        // The substrate reaction (the opposite of the force on it) equals the weight to 1e-3.
        let f = e.stats().force_on_fixed;
        assert!(
            (-f[1] / m - 1.0).abs() < 1e-3 && f[0].abs() < 1e-3 * m,
            "{f:?}"
        );
    }
}

pub(super) fn removing_substrate_under_a_grain_drops_it<E: Subject>(build: impl Fn(Setup) -> E) {
    let (g0, sub, id) = grain_on_substrate(0.05);
    let mut e = build(setup(g0, laws(true), 1e-3, 1.0, 0.1));
    e.run(10_000);
    let before = e.contacts();
    assert!(before.len() >= 2, "resting in a pocket: {before:?}");
    assert!(
        before.iter().any(|r| r.history.iter().any(|&h| h != 0.0)),
        "some history to purge"
    );

    // The orifice: the disks with |x| < 0.65 go; the gap between the remaining ones is 1.2 d.
    let g = e.grains();
    let hole: Vec<GrainId> = sub
        .iter()
        .copied()
        .filter(|&k| g.x[g.slot(k).unwrap()].abs() < 0.65)
        .collect();
    assert!(before
        .iter()
        .all(|r| hole.contains(&r.i) || hole.contains(&r.j)));
    e.remove_grains(&hole);
    assert!(e.contacts().is_empty(), "history purged");
    let g = e.grains();
    assert!(hole.iter().all(|&k| g.slot(k).is_none()));
    let y0 = g.y[g.slot(id).unwrap()];

    let mut steps = 0;
    while e.grains().y[e.grains().slot(id).unwrap()] > -1.0 {
        e.step();
        assert_eq!(e.stats().contacts, 0, "falls through the gap");
        steps += 1;
        assert!(steps < 5_000, "the grain fell");
    }
    // Free fall from rest down to y = −1.
    let t = steps as f64 * 1e-3;
    let expected = (2.0 * (y0 + 1.0)).sqrt();
    assert!((t - expected).abs() < 0.01, "fall time {t} vs {expected}");
    assert!(e.contacts().is_empty());
}

pub(super) fn detection_runs_only_on_displacement<E: Subject>(build: impl Fn(Setup) -> E) {
    // Resting: no detection at all once settled.
    let (g0, _, _) = grain_on_substrate(0.0);
    let mut e = build(setup(g0, laws(true), 1e-3, 1.0, 0.1));
    e.run(10_000);
    let settled = e.detections();
    e.run(5_000);
    assert_eq!(e.detections(), settled, "a resting grain never re-detects");

    // Free fall from rest, alone: one detection per budget B = BUDGET_DIAMETERS d of fall (no other grain is
    // near, so the grain has the largest budget).
    let mut g = Grains::new();
    g.push(&free(0.0, 0.0, 1.0));
    let skin: f64 = 0.2;
    let budget = (0.5 * skin).max(BUDGET_DIAMETERS * 1.0);
    let mut e = build(setup(g, laws(false), 1e-3, 1.0, skin));
    assert_eq!(e.detections(), 1);
    let n = 3_000;
    e.run(n);
    let t = n as f64 * 1e-3;
    let fall = 0.5 * t * t;
    let v_max = t;
    let extra = (e.detections() - 1) as f64;
    assert!((-e.grains().y[0] - fall).abs() < 1e-9);
    assert!(extra <= fall / budget, "{extra} detections for {fall}");
    assert!(
        extra >= fall / (budget + v_max * 1e-3) - 1.0,
        "{extra} detections for {fall}"
    );
}

/// Every unlisted, unwatched pair at the last rebuild has a gap of at least the sum of its grains' budgets
/// (0 for a fixed grain), no budget exceeds the largest, and some budget exceeds `skin / 2`.
fn check_budgets(e: &impl Subject, what: &str) {
    let l = e.listed();
    let (g, b) = (&l.at_rebuild, &l.budgets);
    let pairs = l.pairs.expect("attached");
    assert_eq!(b.len(), g.n_free, "{what}: budgets");
    let budget = |s: usize| if g.is_free(s) { b[s] } else { 0.0 };
    let b_max = (0.5 * l.skin)
        .max(BUDGET_DIAMETERS * 2.0 * g.radius[..g.n_free].iter().copied().fold(0.0, f64::max));
    assert!(
        b.iter().all(|&v| v <= b_max),
        "{what}: a budget above {b_max}"
    );
    assert!(
        b.iter().any(|&v| v > 0.5 * l.skin),
        "{what}: no budget above skin / 2"
    );
    for i in 0..g.n_free {
        for j in i + 1..g.len() {
            let p = (i as u32, j as u32);
            if pairs.binary_search(&p).is_ok() || l.watched.contains(&p) {
                continue;
            }
            let gap = (g.x[j] - g.x[i]).hypot(g.y[j] - g.y[i]) - g.radius[i] - g.radius[j];
            assert!(gap >= l.skin, "{what}: unlisted pair {p:?} at gap {gap}");
            assert!(
                budget(i) + budget(j) < gap,
                "{what}: pair {p:?} at gap {gap} with budgets {} + {}",
                budget(i),
                budget(j)
            );
        }
    }
}

/// Rows of grains falling in lock step (as the rain does) onto a resting heap, with a few grains thrown
/// sideways: at every step every touching pair is listed, each rebuild's list is the canonical one, and the
/// trajectories are those of detection at every step, bit for bit. The displacement budgets (and the watched
/// pairs of the rows) make rebuilds rarer than the uniform `skin / 2` rule would: fewer than one per
/// `skin / 2` of the fastest grain's fall.
pub(super) fn budgets_keep_every_contact_listed<E: Subject>(build: impl Fn(Setup) -> E) {
    let rain = |skin: f64| {
        let mut g = small_heap();
        let top = (0..g.n_free).map(|s| g.y[s]).fold(0.0, f64::max);
        let mut rng = Rng::new(7);
        for row in 0..3 {
            let mut x = -4.0;
            while x < 4.0 {
                let d = rng.range(0.95, 1.05);
                g.push(&free(x + 0.5 * d, top + 3.0 + 2.5 * row as f64, d));
                x += d + rng.range(0.21, 0.6);
            }
        }
        for k in 0..3 {
            let mut s = free(-6.0 + 6.0 * k as f64, top + 1.5, 1.0);
            s.velocity = [3.0 - 3.0 * k as f64, 1.0];
            g.push(&s);
        }
        build(setup(g, laws(true), 1e-3, 1.0, skin))
    };
    let skin = 0.2;
    let mut e = rain(skin);
    let mut reference = rain(0.0);
    let (mut fastest_fall, mut rebuilds) = (0.0, 0);
    for step in 0..3_000 {
        let before = e.detections();
        let y0: Vec<f64> = e.grains().y.clone();
        e.step();
        reference.step();
        let g = e.grains();
        fastest_fall += (0..g.n_free)
            .map(|s| (y0[s] - g.y[s]).abs())
            .fold(0.0, f64::max);
        if e.detections() != before {
            check_list(&e, &format!("rebuild at step {step}"));
            check_budgets(&e, &format!("rebuild at step {step}"));
            rebuilds += 1;
        }
        let listed = e.listed().pairs.expect("attached");
        for p in brute_force(g, 0.0) {
            assert!(
                listed.binary_search(&p).is_ok(),
                "step {step}: touching pair {p:?} not listed"
            );
        }
    }
    assert_same(&reference, &e, "budgets against detection at every step");
    assert!(e.stats().contacts > 50, "{}", e.stats().contacts);
    let uniform = fastest_fall / (0.5 * skin);
    assert!(
        (rebuilds as f64) < 0.8 * uniform,
        "{rebuilds} rebuilds, the uniform rule would take about {uniform:.0}"
    );
}

/// One `#[test]` per contract function, each calling it with the engine builder `$build`.
macro_rules! engine_contract {
    ($build:expr) => {
        engine_contract!(@each $build;
            pair_list_matches_brute_force,
            trajectories_do_not_depend_on_the_skin,
            trajectories_do_not_depend_on_the_skin_for_every_layout,
            degenerate_scenes_step,
            checkpoint_restart_is_bit_identical,
            reversed_records_mean_the_same_contact,
            head_on_collision_conserves_momentum,
            oblique_collision_conserves_angular_momentum,
            removing_a_grain_removes_exactly_its_contacts,
            slot_reshuffle_keeps_the_physics,
            history_orientation_follows_slot_swaps,
            resting_grain_forces_match_direct_sum,
            removing_substrate_under_a_grain_drops_it,
            detection_runs_only_on_displacement,
            budgets_keep_every_contact_listed,
        );
    };
    (@each $build:expr; $($test:ident),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                super::$test($build);
            }
        )*
    };
}

mod native {
    engine_contract!(crate::engine::native::NativeEngine::new);
}

mod rapier {
    engine_contract!(crate::engine::rapier::RapierEngine::new);
}

mod rapier_pipeline {
    use crate::engine::rapier::RapierEngine;
    use crate::engine::Detection;
    engine_contract!(|s| RapierEngine::with_detection(s, Detection::Pipeline));
}
