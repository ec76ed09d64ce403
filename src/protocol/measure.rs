//! Measurements on a pile: the height over the orifice h (MODEL §6), the free-surface angle, the grains in
//! the pile.

use serde::{Deserialize, Serialize};

use super::config::SurfaceConfig;
use crate::engine::ContactRecord;
use crate::state::Grains;

/// Whether the free grain in `slot` covers x = 0 (|x_i| < R_i).
fn covers_centre(g: &Grains, slot: usize) -> bool {
    g.x[slot].abs() < g.radius[slot]
}

/// h (MODEL §6): the highest grain top y_i + R_i among free grains that cover x = 0 (|x_i| < R_i); 0 when
/// there is none. Measured before a discharge it is h0.
pub fn height_at_centre(g: &Grains) -> f64 {
    (0..g.n_free)
        .filter(|&i| covers_centre(g, i))
        .map(|i| g.y[i] + g.radius[i])
        .fold(0.0, f64::max)
}

/// Whether any free grain covers x = 0.
pub fn centre_covered(g: &Grains) -> bool {
    (0..g.n_free).any(|i| covers_centre(g, i))
}

/// Grains in the pile (MODEL §5.1 choice): the free grains connected to a fixed (substrate) grain through a
/// chain of touching contacts. Grains in flight, and grains bouncing off the pile at the moment of the count,
/// are not in the pile; grains resting on or rolling down it are.
pub fn pile_grains(g: &Grains, contacts: &[ContactRecord]) -> usize {
    // Union-find over slots; every fixed grain is joined to one root so "connected to the substrate" is one
    // find per free grain.
    let n = g.len();
    let mut parent: Vec<usize> = (0..=n).collect();
    fn find(p: &mut [usize], mut a: usize) -> usize {
        while p[a] != a {
            p[a] = p[p[a]];
            a = p[a];
        }
        a
    }
    let substrate = n;
    let union = |p: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(p, a), find(p, b));
        if ra != rb {
            p[ra] = rb;
        }
    };
    for s in g.n_free..n {
        union(&mut parent, s, substrate);
    }
    for c in contacts {
        if let (Some(a), Some(b)) = (g.slot(c.i), g.slot(c.j)) {
            union(&mut parent, a, b);
        }
    }
    let root = find(&mut parent, substrate);
    (0..g.n_free)
        .filter(|&i| find(&mut parent, i) == root)
        .count()
}

/// One column of the surface profile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    /// Centre of the column.
    pub x: f64,
    /// Highest grain top y_i + R_i among free grains whose centre lies in the column.
    pub top: f64,
}

/// Surface profile: columns of width `bin` tiling [−L/2, L/2] from x = 0 outwards (so that x = 0 is a column
/// boundary and both flanks are binned alike), each with the highest top of the free grains whose centre lies
/// in it, resting on the substrate (centre above y = 0). Empty columns are left out.
pub fn surface_profile(g: &Grains, half_length: f64, bin: f64) -> Vec<ProfilePoint> {
    let per_side = (half_length / bin).ceil() as i64;
    let mut top = vec![f64::NEG_INFINITY; 2 * per_side.max(0) as usize];
    for i in 0..g.n_free {
        if g.y[i] <= 0.0 || g.x[i].abs() > half_length {
            continue;
        }
        let k = ((g.x[i] / bin).floor() as i64 + per_side).clamp(0, 2 * per_side - 1) as usize;
        top[k] = top[k].max(g.y[i] + g.radius[i]);
    }
    top.iter()
        .enumerate()
        .filter(|(_, t)| t.is_finite())
        .map(|(k, &t)| ProfilePoint {
            x: (k as f64 - per_side as f64 + 0.5) * bin,
            top: t,
        })
        .collect()
}

/// Free-surface angle of a pile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfaceAngle {
    /// Angle of the joint fit top = a − s |x| over both flanks, in degrees: atan(s).
    pub angle_deg: f64,
    /// Angle of the left flank alone (fit top = a + s x over x < 0, angle atan(s)), if it has ≥ 2 columns.
    pub left_deg: Option<f64>,
    /// Angle of the right flank alone (angle atan(−s)), if it has ≥ 2 columns.
    pub right_deg: Option<f64>,
    /// Height of the fitted apex a.
    pub apex: f64,
    /// Root-mean-square residual of the joint fit.
    pub rms: f64,
    /// Columns used.
    pub columns: usize,
}

/// Least-squares line y = a + b x: (a, b), or `None` with fewer than two distinct abscissae.
fn line_fit(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

/// Free-surface angle: least-squares fit of the surface profile ([`surface_profile`], columns of width
/// `cfg.bin`) over both flanks, leaving out the columns whose centre is within `cfg.central_exclusion` of
/// x = 0 (the rounded apex) or within `cfg.edge_exclusion` of a substrate end (the foot, where grains roll off).
/// The joint fit top = a − s |x| gives `angle_deg = atan(s)`; each flank is also fitted on its own.
/// `None` when fewer than two columns remain.
pub fn surface_angle(g: &Grains, half_length: f64, cfg: &SurfaceConfig) -> Option<SurfaceAngle> {
    let pts: Vec<ProfilePoint> = surface_profile(g, half_length, cfg.bin)
        .into_iter()
        .filter(|p| {
            p.x.abs() >= cfg.central_exclusion && p.x.abs() <= half_length - cfg.edge_exclusion
        })
        .collect();
    let joint: Vec<(f64, f64)> = pts.iter().map(|p| (p.x.abs(), p.top)).collect();
    let (a, b) = line_fit(&joint)?;
    let rms = (joint
        .iter()
        .map(|&(x, y)| (y - a - b * x).powi(2))
        .sum::<f64>()
        / joint.len() as f64)
        .sqrt();
    let flank = |left: bool| {
        let f: Vec<(f64, f64)> = pts
            .iter()
            .filter(|p| (p.x < 0.0) == left)
            .map(|p| (p.x, p.top))
            .collect();
        line_fit(&f).map(|(_, s)| (if left { s } else { -s }).atan().to_degrees())
    };
    Some(SurfaceAngle {
        angle_deg: (-b).atan().to_degrees(),
        left_deg: flank(true),
        right_deg: flank(false),
        apex: a,
        rms,
        columns: joint.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::GrainSpec;

    fn grains(points: &[(f64, f64)]) -> Grains {
        let mut g = Grains::new();
        for &(x, y) in points {
            g.push(&GrainSpec::at_rest([x, y], 0.5, 1.0, false));
        }
        g.push(&GrainSpec::at_rest([0.0, 0.0], 0.05, 0.0, true));
        g
    }

    #[test]
    fn height_counts_only_grains_over_the_centre() {
        let g = grains(&[(0.4, 1.0), (0.6, 5.0), (-0.2, 2.0)]);
        assert_eq!(height_at_centre(&g), 2.5);
        assert!(centre_covered(&g));
        let g = grains(&[(0.6, 5.0), (-0.5, 2.0)]);
        assert_eq!(height_at_centre(&g), 0.0);
        assert!(!centre_covered(&g));
    }

    #[test]
    fn a_triangular_heap_gives_its_slope() {
        // Tops on the line 6 − tan(25°)|x|, one grain per half-column, plus noise-free interior grains.
        let s = 25f64.to_radians().tan();
        let mut pts = Vec::new();
        for k in -10..10 {
            let x = k as f64 + 0.5;
            let top = 6.0 - s * x.abs();
            pts.push((x, top - 0.5));
            pts.push((x, top - 1.5));
        }
        let g = grains(&pts);
        let a = surface_angle(&g, 10.0, &SurfaceConfig::default()).unwrap();
        assert!((a.angle_deg - 25.0).abs() < 1e-9, "{a:?}");
        assert!((a.left_deg.unwrap() - 25.0).abs() < 1e-9);
        assert!((a.right_deg.unwrap() - 25.0).abs() < 1e-9);
        assert!((a.apex - 6.0).abs() < 1e-9);
        // Columns 2..9 on each side: |x| ∈ {2.5, …, 8.5} (edge 1 d and centre 2 d left out).
        assert_eq!(a.columns, 14);
    }

    #[test]
    fn the_pile_is_what_touches_the_substrate() {
        let mut g = grains(&[(0.0, 0.5), (0.0, 1.5), (3.0, 8.0), (3.0, 9.0)]);
        let ids = g.id.clone();
        let id = |s: usize| ids[s];
        let sub = ids[g.n_free];
        let c = |i, j| ContactRecord {
            i,
            j,
            history: vec![],
        };
        let contacts = vec![c(id(0), sub), c(id(0), id(1)), c(id(2), id(3))];
        assert_eq!(pile_grains(&g, &contacts), 2);
        g.remove(id(1));
        assert_eq!(pile_grains(&g, &contacts), 1);
    }
}
