//! Tests of what is native only: the cell list, the list rebuilt at once after slot changes.
//! The engine contract ([`crate::engine::contract_tests`]) runs on this engine as well.

use super::*;
use crate::engine::contract_tests::{
    check_list, laws, random_free, scene, setup, Listed, Rng, Subject,
};

impl Subject for NativeEngine {
    fn listed(&self) -> Listed {
        Listed::of(&self.verlet, &self.grains)
    }

    fn redetect(&mut self) {
        self.verlet.detach(&self.grains);
        self.detect();
    }
}

#[test]
fn stray_grain_caps_the_grid() {
    let mut g = scene(7, 60, 10.0, 0.0);
    let mut rng = Rng::new(5);
    g.push(&random_free(&mut rng, 1.0e9, -3.0e8, 0.0));
    let n = g.len();
    let mut e = NativeEngine::new(setup(g, laws(false), 2e-3, 1.0, 0.2));
    assert!(e.cells.cells() <= (cells::CELLS_PER_GRAIN * n).max(cells::MIN_CELL_CAP));
    check_list(&e, "stray grain");
    for _ in 0..300 {
        e.step();
        check_list(&e, "stray grain step");
    }
}

/// Blown-up grains (NaN, infinite, beyond f32) do not pair, and the others' list stays exact. (Rapier's f32
/// bounding volumes are not finite then, and it finds no pairs at all.)
#[test]
fn non_finite_grains_do_not_break_the_list() {
    let mut g = scene(3, 20, 6.0, 0.0);
    g.x[0] = f64::NAN;
    g.y[1] = f64::INFINITY;
    g.x[2] = 1e307;
    g.x[3] = -1e307;
    let mut e = NativeEngine::new(setup(g, laws(true), 2e-3, 1.0, 0.2));
    e.run(50);
    assert_eq!(e.steps(), 50);
    assert!(e.pair_count() > 0);
    check_list(&e, "non-finite");
}

/// The native engine rebuilds at once after every slot change (the Rapier engine waits for the next step).
#[test]
fn the_list_follows_slot_changes_at_once() {
    let mut e = NativeEngine::new(setup(scene(4, 80, 10.0, 0.0), laws(true), 2e-3, 1.0, 0.2));
    e.run(500);
    let at_once = |e: &NativeEngine, what: &str| {
        assert!(!e.verlet.is_detached(), "{what}: detached");
        check_list(e, what);
    };
    let mut rng = Rng::new(8);
    let new = e.add_grains(&[random_free(&mut rng, 0.0, 20.0, 0.0)]);
    at_once(&e, "add");
    let g = e.grains();
    let gone = [new[0], g.id[0], g.id[g.n_free], g.id[g.len() - 1]];
    e.remove_grains(&gone);
    at_once(&e, "remove");
    let records = e.contacts();
    assert!(records.len() > 5, "{} contacts", records.len());
    e.restore_contacts(&records);
    at_once(&e, "restore contacts");
    e.restore_grains(e.grains().clone());
    at_once(&e, "restore grains");
    assert_eq!(e.contacts(), records);
}

/// The pair search in parallel chunks gives the serial search's list and displacement budgets, bit for bit:
/// the same pairs in the same order, the same budget for every grain, the same watched pairs.
#[test]
fn the_parallel_pair_search_is_the_serial_one() {
    let mut e = NativeEngine::new(setup(scene(6, 400, 24.0, 0.0), laws(true), 2e-3, 1.0, 0.2));
    e.set_threads(1);
    e.run(400);
    let searched = |threads: usize| {
        let mut f = NativeEngine::new(setup(e.grains().clone(), laws(true), 2e-3, 1.0, 0.2));
        f.set_threads(threads);
        f.redetect();
        let (l, b) = (f.verlet.pairs(), f.verlet.budgets());
        let bits: Vec<u64> = b.per_grain().iter().map(|x| x.to_bits()).collect();
        (l.i.clone(), l.j.clone(), bits, b.watched())
    };
    let serial = searched(1);
    assert!(serial.0.len() > 400, "{} pairs", serial.0.len());
    assert!(
        serial.2.iter().any(|&b| f64::from_bits(b) < 0.1),
        "no budget was lowered"
    );
    for threads in [2, 3, 7] {
        assert!(searched(threads) == serial, "{threads} threads");
    }
}
