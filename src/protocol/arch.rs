//! The arch that clogs an orifice (MODEL §6.4): the chain of touching free grains that spans the gap and
//! carries the pile above it.
//!
//! ## Definition
//! After a clog, the contact network is the set of touching pairs (δ > 0: in a static pile every such contact
//! carries an elastic load k_n δ). A *foot* is a free grain that touches a substrate grain beside the orifice:
//! on the left (x_s < 0) or on the right (x_s > 0). The arch is the chain of touching free grains from a left
//! foot to a right foot with the fewest grains; among chains of equally few grains, the lowest (least sum of
//! centre heights). Fewest grains is the usual reading of an arch (To, Lai & Pak 2001: the mutually
//! supporting grains that span the outlet); the height tie-break picks the bottom chain, the one the pile
//! rests on, over one higher up in the pile. Only chains that cross x = 0 are arches, which any left-to-right
//! chain does.
//!
//! ## Reported
//! The number of grains, the span (outermost grain edges, x_max + R − (x_min − R)), and the height (the
//! highest grain top of the chain above the substrate).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

use crate::io::export::overlapping_pairs;
use crate::state::{GrainId, Grains};

/// The arch over an orifice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Arch {
    /// Grain ids from the left foot to the right foot.
    pub grains: Vec<GrainId>,
    /// Horizontal extent of the chain, edge to edge (d).
    pub span: f64,
    /// Highest grain top of the chain (d above the substrate's centre line).
    pub height: f64,
}

/// The arch of a clogged pile, if one spans the orifice (`None` when no chain of touching free grains links a
/// grain resting on the substrate left of the centre to one resting right of it).
pub fn find_arch(g: &Grains) -> Option<Arch> {
    let n = g.len();
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
    let (mut left, mut right) = (vec![false; n], vec![false; n]);
    for p in overlapping_pairs(g) {
        match (g.is_free(p.i), g.is_free(p.j)) {
            (true, true) => {
                neighbours[p.i].push(p.j);
                neighbours[p.j].push(p.i);
            }
            (true, false) | (false, true) => {
                let (free, fixed) = if g.is_free(p.i) {
                    (p.i, p.j)
                } else {
                    (p.j, p.i)
                };
                if g.x[fixed] < 0.0 {
                    left[free] = true;
                } else {
                    right[free] = true;
                }
            }
            (false, false) => {}
        }
    }
    // Dijkstra from every left foot at once; cost = (grains, Σ y) compared lexicographically, with the heights
    // as integer nanometres-of-d so the heap orders exactly.
    let height_units = |s: usize| (g.y[s].max(0.0) * 1e9) as u64;
    let mut best: Vec<Option<(u64, u64)>> = vec![None; n];
    let mut from: Vec<usize> = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    for s in (0..n).filter(|&s| left[s]) {
        let c = (1, height_units(s));
        best[s] = Some(c);
        heap.push(Reverse((c, s)));
    }
    let mut end = None;
    while let Some(Reverse((c, s))) = heap.pop() {
        if best[s] != Some(c) {
            continue;
        }
        if right[s] {
            end = Some(s);
            break;
        }
        for &t in &neighbours[s] {
            let ct = (c.0 + 1, c.1 + height_units(t));
            if best[t].is_none_or(|b| ct < b) {
                best[t] = Some(ct);
                from[t] = s;
                heap.push(Reverse((ct, t)));
            }
        }
    }
    let mut s = end?;
    let mut chain = vec![s];
    while from[s] != usize::MAX {
        s = from[s];
        chain.push(s);
    }
    chain.reverse();
    let x_lo = chain
        .iter()
        .map(|&s| g.x[s] - g.radius[s])
        .fold(f64::INFINITY, f64::min);
    let x_hi = chain
        .iter()
        .map(|&s| g.x[s] + g.radius[s])
        .fold(f64::NEG_INFINITY, f64::max);
    let height = chain
        .iter()
        .map(|&s| g.y[s] + g.radius[s])
        .fold(0.0, f64::max);
    Some(Arch {
        grains: chain.iter().map(|&s| g.id[s]).collect(),
        span: x_hi - x_lo,
        height,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::GrainSpec;

    /// A substrate of d_s = 0.1 disks on [−3, 3] without the ones in |x| < gap/2.
    fn substrate(g: &mut Grains, gap: f64) {
        for k in -30..=30 {
            let x = k as f64 * 0.1;
            if x.abs() >= gap / 2.0 {
                g.push(&GrainSpec::at_rest([x, 0.0], 0.05, 0.0, true));
            }
        }
    }

    fn disk(g: &mut Grains, x: f64, y: f64) -> GrainId {
        g.push(&GrainSpec::at_rest([x, y], 0.5, 1.0, false))
    }

    #[test]
    fn a_hand_built_arch_is_found_grain_by_grain_and_the_pile_above_is_not_in_it() {
        let mut g = Grains::new();
        substrate(&mut g, 2.0);
        // Feet at x = ±1.4 resting on the substrate (centre at 0.54: overlap 0.01 with the 0.05 disks below).
        let a = disk(&mut g, -1.4, 0.54);
        let b = disk(&mut g, -0.73, 1.25);
        let c = disk(&mut g, 0.0, 1.55);
        let d = disk(&mut g, 0.73, 1.25);
        let e = disk(&mut g, 1.4, 0.54);
        // Loads above: one on the keystone and one on a shoulder, touching the arch.
        let top = disk(&mut g, 0.0, 2.54);
        disk(&mut g, -1.2, 2.1);
        // The chain touches: neighbours are just under 1 apart.
        let arch = find_arch(&g).expect("an arch spans the gap");
        assert_eq!(arch.grains, vec![a, b, c, d, e]);
        assert!(!arch.grains.contains(&top));
        assert!(
            (arch.span - (1.4 + 0.5) * 2.0).abs() < 1e-12,
            "{}",
            arch.span
        );
        assert!((arch.height - 2.05).abs() < 1e-12, "{}", arch.height);
    }

    #[test]
    fn no_chain_no_arch() {
        let mut g = Grains::new();
        substrate(&mut g, 2.0);
        disk(&mut g, -1.4, 0.54);
        disk(&mut g, 1.4, 0.54);
        assert!(find_arch(&g).is_none());
    }

    #[test]
    fn of_two_spanning_chains_the_one_with_fewer_grains_is_the_arch() {
        let mut g = Grains::new();
        substrate(&mut g, 0.8);
        // Feet at ±0.9 touch each other's neighbour at the centre: left foot, keystone, right foot.
        let a = disk(&mut g, -0.95, 0.54);
        let k = disk(&mut g, 0.0, 0.85);
        let b = disk(&mut g, 0.95, 0.54);
        // A longer detour above the keystone, touching both feet.
        disk(&mut g, -0.6, 1.45);
        disk(&mut g, 0.3, 1.8);
        disk(&mut g, 0.9, 1.5);
        let arch = find_arch(&g).unwrap();
        assert_eq!(arch.grains, vec![a, k, b]);
    }
}
