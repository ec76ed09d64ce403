//! Tests of the native engine: the pair list against brute force, history carried across rebuilds and slot
//! changes, conservation, removal, checkpoint restart.

use super::*;
use crate::state::assert_bit_identical;
use crate::state::mass_for_diameter;
use granpile_hooks::rolling::RollingConfig;
use granpile_hooks::tangential::TangentialConfig;
use granpile_hooks::LawConfig;
use std::time::Instant;

/// SplitMix64: a tiny deterministic generator for test scenes.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

const D_MAX: f64 = 1.05;

fn laws(rolling: bool) -> ContactLaws<f64> {
    let cfg = LawConfig {
        rolling: if rolling {
            RollingConfig::Fixed {
                l_c: 0.05,
                gamma_r: 0.0,
            }
        } else {
            RollingConfig::None
        },
        ..Default::default()
    };
    ContactLaws::compile(&cfg).unwrap()
}

fn free_spec(rng: &mut Rng, x: f64, y: f64, v: f64) -> GrainSpec {
    let d = rng.range(0.95, 1.05);
    GrainSpec {
        velocity: [rng.range(-v, v), rng.range(-v, v)],
        omega: rng.range(-v, v),
        ..GrainSpec::at_rest([x, y], 0.5 * d, mass_for_diameter(d, D_MAX), false)
    }
}

/// Random polydisperse free grains (small initial overlaps allowed) above a substrate row of d = 0.1 disks,
/// plus two large fixed disks, pushed in a mixed order so that free and fixed slots interleave in id.
fn scene(seed: u64, n_free: usize, width: f64) -> Grains {
    let mut rng = Rng(seed);
    let mut g = Grains::new();
    let n_sub = (width / 0.1) as usize;
    let mut placed: Vec<[f64; 3]> = Vec::new();
    let mut k_sub = 0;
    while placed.len() < n_free {
        if k_sub < n_sub && rng.next() < 0.5 {
            let x = -0.5 * width + 0.05 + 0.1 * k_sub as f64;
            g.push(&GrainSpec::at_rest([x, 0.0], 0.05, 0.0, true));
            k_sub += 1;
            continue;
        }
        // Rejection sampling: keep overlaps below 0.05 so the scene starts sane.
        let s = loop {
            let x = rng.range(-0.5 * width + 0.6, 0.5 * width - 0.6);
            let y = rng.range(0.7, 0.7 + 1.3 * n_free as f64 / width);
            let s = free_spec(&mut rng, x, y, 0.3);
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
        let x = -0.5 * width + 0.05 + 0.1 * k as f64;
        g.push(&GrainSpec::at_rest([x, 0.0], 0.05, 0.0, true));
    }
    for x in [-0.5 * width - 1.0, 0.5 * width + 1.0] {
        g.push(&GrainSpec::at_rest([x, 1.0], 1.0, 0.0, true));
    }
    g
}

fn setup(grains: Grains, rolling: bool, skin: f64) -> Setup {
    Setup {
        grains,
        laws: laws(rolling),
        dt: 2e-3,
        gravity: [0.0, -1.0],
        skin,
    }
}

/// Every slot pair i < j, not both fixed, closer than r_i + r_j + skin: the list's definition, O(N²).
fn brute_force(g: &Grains, skin: f64) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for i in 0..g.len() {
        for j in i + 1..g.len() {
            if !g.is_free(i) && !g.is_free(j) {
                continue;
            }
            let (dx, dy) = (g.x[j] - g.x[i], g.y[j] - g.y[i]);
            let reach = g.radius[i] + g.radius[j] + skin;
            if dx * dx + dy * dy < reach * reach {
                out.push((i as u32, j as u32));
            }
        }
    }
    out
}

fn listed<F: Real>(e: &NativeEngine<F>) -> Vec<(u32, u32)> {
    e.list
        .i
        .iter()
        .copied()
        .zip(e.list.j.iter().copied())
        .collect()
}

/// The list is exactly the brute-force set at the build positions, in strictly ascending order.
fn assert_list_exact<F: Real>(e: &NativeEngine<F>, what: &str) {
    let l = listed(e);
    assert!(l.windows(2).all(|w| w[0] < w[1]), "{what}: not canonical");
    assert_eq!(
        l,
        brute_force(&e.grains, e.skin),
        "{what}: list differs from brute force"
    );
    assert_eq!(e.list.touching.len(), l.len());
    assert_eq!(e.list.history.len(), l.len() * e.list.stride);
}

/// Every pair touching now is listed.
fn assert_touching_listed<F: Real>(e: &NativeEngine<F>, what: &str) {
    let l = listed(e);
    for p in brute_force(&e.grains, 0.0) {
        assert!(
            l.binary_search(&p).is_ok(),
            "{what}: touching pair {p:?} not listed"
        );
    }
}

#[test]
fn pair_list_matches_brute_force_through_steps_and_slot_changes() {
    for seed in 0..3 {
        let mut e = NativeEngine::<f64>::new(setup(scene(seed, 150, 14.0), true, 0.25));
        assert_list_exact(&e, "construction");
        let mut rebuilds_checked = 0;
        let mut rng = Rng(100 + seed);
        for round in 0..3 {
            for step in 0..800 {
                let before = e.detections();
                e.step();
                if e.detections() != before {
                    // Built during this step at the current positions.
                    assert_list_exact(&e, "rebuild");
                    rebuilds_checked += 1;
                }
                if step % 40 == 0 {
                    assert_touching_listed(&e, "step");
                }
            }
            // Add a row of grains above the pile, then remove random grains (free and fixed).
            let specs: Vec<GrainSpec> = (0..8)
                .map(|k| free_spec(&mut rng, -5.6 + 1.6 * k as f64, 14.0 + round as f64, 0.1))
                .collect();
            let new_ids = e.add_grains(&specs);
            assert_eq!(new_ids.len(), 8);
            assert_list_exact(&e, "after add");
            let ids: Vec<GrainId> = (0..6)
                .map(|_| e.grains.id[(rng.next() * e.grains.len() as f64) as usize])
                .collect();
            e.remove_grains(&ids);
            for id in &ids {
                assert_eq!(e.grains.slot(*id), None);
            }
            assert_list_exact(&e, "after remove");
            assert_touching_listed(&e, "after remove");
        }
        assert!(
            rebuilds_checked > 10,
            "too few rebuilds: {rebuilds_checked}"
        );
        assert!(e.stats().contacts > 100, "scene never packed");
    }
}

#[test]
fn stray_grain_caps_the_grid() {
    let mut g = scene(7, 60, 10.0);
    let mut rng = Rng(5);
    g.push(&free_spec(&mut rng, 1.0e9, -3.0e8, 0.0));
    let n = g.len();
    let mut e = NativeEngine::<f64>::new(setup(g, false, 0.2));
    assert!(e.grid.cells() <= (cells::CELLS_PER_GRAIN * n).max(cells::MIN_CELL_CAP));
    assert_list_exact(&e, "stray grain");
    for _ in 0..300 {
        e.step();
        assert_touching_listed(&e, "stray grain step");
    }
}

/// A small falling, colliding scene with friction and rolling: every contact quantity is exercised.
fn run_scene<F: Real>(skin: f64, steps: u64) -> NativeEngine<F> {
    let mut e = NativeEngine::<F>::new(setup(scene(11, 60, 8.0), true, skin));
    e.run(steps);
    e
}

#[test]
fn trajectories_do_not_depend_on_the_skin() {
    let a = run_scene::<f64>(0.3, 3000);
    let b = run_scene::<f64>(0.1, 3000);
    let c = run_scene::<f64>(0.0, 3000);
    assert!(b.detections() > a.detections());
    assert_eq!(c.detections(), 3001);
    let ca = a.contacts();
    assert!(ca.len() > 30, "too few contacts: {}", ca.len());
    assert!(ca
        .iter()
        .any(|r| r.history[0] != 0.0 && r.history[1] != 0.0));
    for (other, what) in [(&b, "skin 0.1"), (&c, "skin 0")] {
        assert_bit_identical(&a.grains, &other.grains, what);
        assert_eq!(ca, other.contacts(), "{what}: contacts");
        assert_eq!(a.stats(), other.stats(), "{what}: stats");
    }
}

#[test]
fn trajectories_do_not_depend_on_the_skin_in_f32() {
    let a = run_scene::<f32>(0.3, 1500);
    let b = run_scene::<f32>(0.05, 1500);
    assert!(b.detections() > a.detections());
    assert_bit_identical(&a.grains, &b.grains, "f32");
    assert_eq!(a.contacts(), b.contacts());
}

/// The other history layouts (0 values: frictionless; 1 value: friction only) take their own force-loop path.
#[test]
fn trajectories_do_not_depend_on_the_skin_for_every_layout() {
    for (tangential, stride) in [
        (TangentialConfig::None, 0),
        (TangentialConfig::default(), 1),
    ] {
        let run = |skin: f64| {
            let cfg = LawConfig {
                tangential: tangential.clone(),
                ..Default::default()
            };
            let mut s = setup(scene(12, 50, 8.0), false, skin);
            s.laws = ContactLaws::compile(&cfg).unwrap();
            let mut e = NativeEngine::<f64>::new(s);
            assert_eq!(e.list.stride, stride);
            e.run(2000);
            e
        };
        let (a, b) = (run(0.3), run(0.05));
        assert!(b.detections() > a.detections());
        assert!(a.stats().contacts > 20);
        assert_bit_identical(&a.grains, &b.grains, "layout");
        assert_eq!(a.contacts(), b.contacts());
    }
}

#[test]
fn degenerate_scenes_step() {
    let mut rng = Rng(9);
    let mut only_fixed = Grains::new();
    only_fixed.push(&GrainSpec::at_rest([0.0, 0.0], 0.5, 0.0, true));
    only_fixed.push(&GrainSpec::at_rest([0.5, 0.0], 0.5, 0.0, true));
    let mut one = Grains::new();
    one.push(&free_spec(&mut rng, 0.0, 0.0, 1.0));
    let mut blown = scene(3, 20, 6.0);
    blown.x[0] = f64::NAN;
    blown.y[1] = f64::INFINITY;
    blown.x[2] = 1e307;
    blown.x[3] = -1e307;
    for (g, what) in [
        (Grains::new(), "empty"),
        (only_fixed, "only fixed"),
        (one, "one grain"),
        (blown, "non-finite"),
    ] {
        let mut e = NativeEngine::<f64>::new(setup(g, true, 0.2));
        e.run(50);
        assert_eq!(e.steps(), 50, "{what}");
        let finite: Vec<(u32, u32)> = brute_force(&e.grains, 0.0);
        let l = listed(&e);
        assert!(finite.iter().all(|p| l.binary_search(p).is_ok()), "{what}");
    }
}

#[test]
fn checkpoint_restart_is_bit_identical() {
    let mut whole = run_scene::<f64>(0.2, 1500);
    let grains = whole.grains().clone();
    let records = whole.contacts();
    let (time, steps) = (whole.time(), whole.steps());
    whole.run(1500);

    // A different skin, so the restarted engine rebuilds at other steps.
    let mut again = NativeEngine::<f64>::new(setup(grains.clone(), true, 0.35));
    again.restore_grains(grains);
    again.restore_contacts(&records);
    again.set_clock(time, steps);
    assert_eq!(again.contacts(), records);
    again.run(1500);
    assert_bit_identical(&whole.grains, &again.grains, "restart");
    assert_eq!(whole.contacts(), again.contacts());
    assert_eq!(whole.steps(), again.steps());
    assert_eq!(whole.time().to_bits(), again.time().to_bits());
}

#[test]
fn reversed_records_mean_the_same_contact() {
    let e = run_scene::<f64>(0.2, 1500);
    let records = e.contacts();
    let flipped: Vec<ContactRecord> = records
        .iter()
        .map(|r| ContactRecord {
            i: r.j,
            j: r.i,
            // History oriented from the record's i: the rolling displacement changes sign.
            history: vec![r.history[0], -r.history[1]],
        })
        .collect();
    let mut f = NativeEngine::<f64>::new(setup(e.grains().clone(), true, 0.2));
    f.restore_contacts(&flipped);
    assert_eq!(f.contacts(), records);
}

fn momentum(g: &Grains) -> [f64; 2] {
    let mut p = [0.0; 2];
    for s in 0..g.n_free {
        p[0] += g.vx[s] / g.inv_mass[s];
        p[1] += g.vy[s] / g.inv_mass[s];
    }
    p
}

fn head_on<F: Real>() {
    // Unequal grains, offset by a fraction of a radius so friction and rotation take part.
    let mut g = Grains::new();
    let (da, db) = (1.0, 0.95);
    g.push(&GrainSpec {
        velocity: [1.0, 0.0],
        omega: 0.3,
        ..GrainSpec::at_rest([-1.0, 0.0], 0.5 * da, mass_for_diameter(da, D_MAX), false)
    });
    g.push(&GrainSpec {
        velocity: [-0.7, 0.05],
        omega: -1.0,
        ..GrainSpec::at_rest([1.0, 0.2], 0.5 * db, mass_for_diameter(db, D_MAX), false)
    });
    let p0 = momentum(&g);
    let mut s = setup(g, true, 0.1);
    s.gravity = [0.0, 0.0];
    s.dt = 1e-3;
    let mut e = NativeEngine::<F>::new(s);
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

#[test]
fn head_on_collision_conserves_momentum() {
    head_on::<f64>();
    head_on::<f32>();
}

fn without(records: &[ContactRecord], id: GrainId) -> Vec<ContactRecord> {
    records
        .iter()
        .filter(|r| r.i != id && r.j != id)
        .cloned()
        .collect()
}

#[test]
fn removing_a_grain_removes_exactly_its_contacts() {
    let mut e = run_scene::<f64>(0.2, 3000);
    let before = e.contacts();
    // The free grain with the most contacts.
    let mut count = std::collections::BTreeMap::new();
    for r in &before {
        for id in [r.i, r.j] {
            if e.grains.is_free(e.grains.slot(id).unwrap()) {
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
    let sub = before
        .iter()
        .map(|r| r.j)
        .find(|&id| e.grains.slot(id).is_some_and(|s| !e.grains.is_free(s)))
        .unwrap();
    e.remove_grains(&[sub]);
    assert_eq!(e.contacts(), without(&after, sub));

    // Adding grains leaves the others' contacts alone.
    let mut rng = Rng(3);
    let ids = e.add_grains(&[free_spec(&mut rng, 0.0, 30.0, 0.0)]);
    assert_eq!(e.contacts(), without(&without(&after, sub), ids[0]));
    e.run(200);
    assert_touching_listed(&e, "after changes");
}

/// Pushes the grains of `src` at `slots`, in that order, into `dst`; returns the new id of each old id.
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
#[test]
fn slot_reshuffle_keeps_the_physics() {
    let scene = scene(11, 60, 8.0);
    // Probe for a well-connected free grain and put it in the last free slot, the one removal moves.
    let mut probe = NativeEngine::<f64>::new(setup(scene.clone(), true, 0.2));
    probe.run(1500);
    let free_free = |e: &NativeEngine<f64>, id: GrainId| {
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
    let mut a = NativeEngine::<f64>::new(setup(with, true, 0.2));
    let mut b = NativeEngine::<f64>::new(setup(base, true, 0.2));
    a.run(1500);
    b.run(1500);
    let same = |a: &NativeEngine<f64>, b: &NativeEngine<f64>, tol: f64| {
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

/// Settles a ~2000-grain pile, then times three rounds of 2000 steps and prints the throughput and the stage
/// split.
fn throughput<F: Real>(name: &str, g: Grains) {
    let mut e = NativeEngine::<F>::new(setup(g, true, 0.2));
    for _ in 0..150 {
        e.run(100);
        let out = e.grains().free_below(-1.0);
        e.remove_grains(&out);
    }
    let (n, n_free) = (e.grains().len(), e.grains().n_free);
    println!(
        "{name}: {n} grains ({n_free} free), {} pairs listed, {} contacts, KE/grain {:.2e}",
        e.pairs(),
        e.stats().contacts,
        e.grains().kinetic_energy() / n_free as f64
    );
    for _ in 0..3 {
        let (t0, d0) = (e.stage_times(), e.detections());
        let steps = 2000;
        let wall = Instant::now();
        e.run(steps);
        let wall = wall.elapsed().as_secs_f64();
        let t1 = e.stage_times();
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        println!(
            "  {:.2} M particle-steps/s ({:.2} M free); {} detections in {steps} steps; \
             ms: detection {:.1}, forces {:.1}, integration {:.1}, wall {:.1}",
            (n * steps as usize) as f64 / wall / 1e6,
            (n_free * steps as usize) as f64 / wall / 1e6,
            e.detections() - d0,
            ms(t1.detection - t0.detection),
            ms(t1.forces - t0.forces),
            ms(t1.integration - t0.integration),
            wall * 1e3
        );
    }
}

/// Throughput on a ~2000-grain pile (manual: `cargo test --release -- --ignored --nocapture pile_throughput`).
#[test]
#[ignore]
fn pile_throughput() {
    let mut rng = Rng(1);
    let mut g = Grains::new();
    for k in 0..600 {
        g.push(&GrainSpec::at_rest(
            [0.05 + 0.1 * k as f64, 0.0],
            0.05,
            0.0,
            true,
        ));
    }
    // Side walls of d = 1 disks keep the pile on the floor, like the periodic box of the LAMMPS runs.
    for k in 0..56 {
        for x in [-0.5, 60.5] {
            g.push(&GrainSpec::at_rest([x, 0.5 + k as f64], 0.5, 0.0, true));
        }
    }
    for row in 0..40 {
        for col in 0..50 {
            let (x, y) = (0.6 + 1.2 * col as f64, 1.0 + 1.2 * row as f64);
            g.push(&free_spec(&mut rng, x, y, 0.01));
        }
    }
    throughput::<f64>("f64", g.clone());
    throughput::<f32>("f32", g);
}
