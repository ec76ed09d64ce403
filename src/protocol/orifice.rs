//! The orifice (MODEL §5.2): the one rule for which substrate disks an orifice of width w removes, used by
//! the discharge, the command line's width checks and anything that draws or measures an orifice.
//!
//! Every substrate disk that intrudes into |x| < w/2 is removed: a disk at x_k of radius r_s goes when
//! |x_k| − r_s < w/2 − ε, with ε = [`GAP_EPS`] absorbing the rounding of the lattice positions. The free gap
//! between the surfaces of the innermost remaining disks is then the smallest value ≥ w on the lattice of
//! gaps the substrate allows, because the removal is symmetric:
//! - with an even number of substrate disks (L/d_s even; the defaults: L = 25, 50, 100 with d_s = 0.1) the
//!   gaps are the multiples of 2 d_s: gap = 2 d_s ⌈w / (2 d_s)⌉ (w = 1 → 1.0, w = 1.25 → 1.4, w = 1.5 → 1.6);
//! - with an odd number, the odd multiples of d_s: gap = d_s (2 ⌈(w/d_s − 1)/2⌉ + 1).
//!
//! So gap ∈ [w, w + 2 d_s), gap = w exactly when w is on the lattice. A width grid in steps of 2 d_s (0.2 d)
//! avoids the rounding altogether. w = 0 removes nothing: `orifice(g, 0.0)` describes the opening a pile
//! already has (its `gap` is ≤ 0 for an intact substrate).

use crate::state::{GrainId, Grains};

/// Tolerance of the intrusion test, in d (see the module docs).
pub const GAP_EPS: f64 = 1e-9;

/// The substrate disks to remove for an orifice of width `width`, and the opening they leave.
#[derive(Clone, Debug, PartialEq)]
pub struct Orifice {
    /// Requested width w.
    pub width: f64,
    /// Ids of the substrate disks that intrude into |x| < w/2.
    pub removed: Vec<GrainId>,
    /// Rims of the opening: the inner surfaces of the innermost remaining disks, left and right (`None` when a
    /// side has none left).
    pub rims: Option<(f64, f64)>,
    /// Free gap between them, `rims.1 − rims.0`.
    pub gap: Option<f64>,
}

/// Which fixed (substrate) disks of `g` an orifice of width `width` removes, and the gap they leave (module
/// docs).
pub fn orifice(g: &Grains, width: f64) -> Orifice {
    let mut removed = Vec::new();
    let mut left = f64::NEG_INFINITY;
    let mut right = f64::INFINITY;
    for s in g.n_free..g.len() {
        let (x, r) = (g.x[s], g.radius[s]);
        if width > 0.0 && x.abs() - r < 0.5 * width - GAP_EPS {
            removed.push(g.id[s]);
        } else if x < 0.0 {
            left = left.max(x + r);
        } else {
            right = right.min(x - r);
        }
    }
    let rims = (left.is_finite() && right.is_finite()).then_some((left, right));
    Orifice {
        width,
        removed,
        rims,
        gap: rims.map(|(l, r)| r - l),
    }
}

/// The widest orifice that leaves a substrate disk on each side: twice the smaller of the two outermost
/// disks' inner rims (a wider one removes a whole side, [`Orifice::gap`] is `None`).
pub fn widest_orifice(g: &Grains) -> f64 {
    let (mut left, mut right) = (0.0f64, 0.0f64);
    for s in g.n_free..g.len() {
        let inner = g.x[s].abs() - g.radius[s];
        if g.x[s] < 0.0 {
            left = left.max(inner);
        } else {
            right = right.max(inner);
        }
    }
    2.0 * left.min(right)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::config::DepositionConfig;
    use crate::protocol::deposit::substrate;

    fn floor(length: f64) -> Grains {
        let mut g = Grains::new();
        for s in substrate(&DepositionConfig::new(length)) {
            g.push(&s);
        }
        g
    }

    /// The gap is the smallest lattice value ≥ w: multiples of 2 d_s for an even substrate count.
    #[test]
    fn the_free_gap_is_w_rounded_up_to_the_lattice() {
        let g = floor(25.0);
        for k in 1..=120 {
            let w = 0.05 * k as f64;
            let o = orifice(&g, w);
            let gap = o.gap.unwrap();
            let expected = 0.2 * (w / 0.2 - 1e-9).ceil();
            assert!((gap - expected).abs() < 1e-9, "w {w}: gap {gap}");
            assert!(gap >= w - 1e-9 && gap < w + 0.2, "w {w}: gap {gap}");
            assert_eq!(o.removed.len(), (expected / 0.1).round() as usize);
            let (l, r) = o.rims.unwrap();
            assert!((l + r).abs() < 1e-9 && r - l == gap);
        }
        for w in [1.0, 2.0, 3.0, 4.6, 10.0] {
            assert!((orifice(&g, w).gap.unwrap() - w).abs() < 1e-9, "w {w}");
        }
    }

    /// An odd count (L = 20.1): odd multiples of d_s.
    #[test]
    fn an_odd_substrate_has_odd_multiple_gaps() {
        let g = floor(20.1);
        assert_eq!(g.len(), 201);
        for w in [0.05, 0.3, 0.95, 1.0, 1.1, 1.25] {
            let gap = orifice(&g, w).gap.unwrap();
            // Centres at m d_s; the innermost kept disk has m* = ⌈w/(2 d_s) + 1/2⌉, gap (2 m* − 1) d_s.
            let expected = 0.1 * (2.0 * (w / 0.2 + 0.5 - 1e-9).ceil() - 1.0);
            assert!(
                (gap - expected).abs() < 1e-9,
                "w {w}: gap {gap}, expected {expected}"
            );
            assert!(gap >= w - 1e-9 && gap < w + 0.2);
        }
    }

    #[test]
    fn an_orifice_wider_than_the_substrate_removes_it_all() {
        let g = floor(20.0);
        let o = orifice(&g, 20.0);
        assert_eq!(o.removed.len(), 200);
        assert_eq!(o.gap, None);
        // The widest orifice that keeps a disk on each side: 2 × (10 − 0.1) d.
        let widest = widest_orifice(&g);
        assert!((widest - 19.8).abs() < 1e-9, "{widest}");
        assert!(orifice(&g, widest).gap.is_some());
        assert!(orifice(&g, widest + 0.01).gap.is_none());
    }

    /// w = 0 describes the substrate as it is: closed when intact (even and odd counts), the opening once cut.
    #[test]
    fn a_zero_width_reads_the_existing_opening() {
        for length in [20.0, 20.1] {
            let mut g = floor(length);
            let o = orifice(&g, 0.0);
            assert!(o.removed.is_empty() && o.gap.unwrap() <= 1e-12, "{o:?}");
            for id in orifice(&g, 3.0).removed {
                g.remove(id);
            }
            assert_eq!(orifice(&g, 0.0).gap, orifice(&floor(length), 3.0).gap);
        }
    }
}
