//! Contact geometry of two disks (MODEL §3): overlap, normal, tangent and lever arms.

use crate::real::Real;

/// Geometry of one touching pair `i`, `j`, computed at the current positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactGeometry<F> {
    /// Unit normal from `i` to `j`.
    pub n: [F; 2],
    /// Centre distance D.
    pub distance: F,
    /// Overlap δ = R_i + R_j − D (> 0 for a contact).
    pub overlap: F,
    /// Radius of `i`.
    pub r_i: F,
    /// Radius of `j`.
    pub r_j: F,
}

/// Whether disks of radii `r_i`, `r_j` whose centres are `√d2` apart overlap (and are not at one point,
/// where the normal is undefined). A NaN distance counts as touching, so that the NaN reaches the forces
/// and the step's finiteness check.
#[inline(always)]
fn touches<F: Real>(d2: F, r_i: F, r_j: F) -> bool {
    let reach = r_i + r_j;
    !(d2 >= reach * reach || d2 <= F::zero())
}

impl<F: Real> ContactGeometry<F> {
    /// The geometry of disks at `x_i` and `x_j` with radii `r_i`, `r_j`, or `None` when they do not overlap.
    /// `dx = x_j − x_i` is passed in so that callers can use periodic images or a precomputed difference.
    #[inline(always)]
    pub fn from_separation(dx: [F; 2], r_i: F, r_j: F) -> Option<Self> {
        let d2 = dx[0] * dx[0] + dx[1] * dx[1];
        if !touches(d2, r_i, r_j) {
            return None;
        }
        let distance = d2.sqrt();
        Some(Self::at(dx, distance, distance.recip(), r_i, r_j))
    }

    /// [`Self::from_separation`] with `d2 = dx·dx`, the distance `√d2` and its reciprocal formed by the
    /// caller (a force loop forms them for several pairs at once, in the vector unit): the same values bit
    /// for bit, since square root and division are the exactly rounded IEEE operations in either unit.
    #[inline(always)]
    pub fn from_distance(dx: [F; 2], d2: F, distance: F, inv: F, r_i: F, r_j: F) -> Option<Self> {
        touches(d2, r_i, r_j).then(|| Self::at(dx, distance, inv, r_i, r_j))
    }

    /// The geometry of touching disks at separation `dx`, distance D and 1/D.
    #[inline(always)]
    fn at(dx: [F; 2], distance: F, inv: F, r_i: F, r_j: F) -> Self {
        Self {
            n: [dx[0] * inv, dx[1] * inv],
            distance,
            overlap: r_i + r_j - distance,
            r_i,
            r_j,
        }
    }

    /// Tangent t: the normal rotated by +90°.
    #[inline(always)]
    pub fn t(&self) -> [F; 2] {
        [-self.n[1], self.n[0]]
    }

    /// Lever arms a_i = R_i − δ/2 and a_j = R_j − δ/2 (MODEL §3).
    #[inline(always)]
    pub fn lever_arms(&self) -> (F, F) {
        let half = self.overlap * F::of(0.5);
        (self.r_i - half, self.r_j - half)
    }

    /// Chord of the two overlapping circles: x = (D² + R_i² − R_j²)/(2D), l = 2 sqrt(R_i² − x²) (MODEL §3.3).
    #[inline(always)]
    pub fn chord(&self) -> F {
        let d = self.distance;
        let x = (d * d + self.r_i * self.r_i - self.r_j * self.r_j) / (d + d);
        let h2 = self.r_i * self.r_i - x * x;
        F::of(2.0) * h2.max(F::zero()).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chord_matches_small_overlap_limit() {
        // l_c ≈ 2 sqrt(2 R_eff δ) for δ ≪ R (MODEL §3.3).
        let (ri, rj, delta) = (0.5_f64, 0.45_f64, 1e-4);
        let g = ContactGeometry::from_separation([ri + rj - delta, 0.0], ri, rj).unwrap();
        let r_eff = ri * rj / (ri + rj);
        let approx = 2.0 * (2.0 * r_eff * delta).sqrt();
        assert!(
            (g.chord() / approx - 1.0).abs() < 1e-3,
            "{} vs {}",
            g.chord(),
            approx
        );
        assert!((g.overlap - delta).abs() < 1e-15);
    }

    /// The geometry from a distance formed outside is the one formed inside, and the same pairs touch: apart,
    /// overlapping, at one point, and NaN (which counts as touching, so that it reaches the forces).
    #[test]
    fn the_geometry_of_a_given_distance_is_the_geometry() {
        for dx in [
            [0.3_f64, 0.7],
            [0.9, 0.05],
            [-0.61, 0.2],
            [1.2, 0.0],
            [0.0, 0.0],
            [f64::NAN, 0.1],
        ] {
            let d2 = dx[0] * dx[0] + dx[1] * dx[1];
            let distance = d2.sqrt();
            let given = ContactGeometry::from_distance(dx, d2, distance, 1.0 / distance, 0.5, 0.45);
            let own = ContactGeometry::from_separation(dx, 0.5, 0.45);
            assert_eq!(given.is_some(), own.is_some(), "{dx:?}");
            assert_eq!(
                given.is_some(),
                dx != [1.2, 0.0] && dx != [0.0, 0.0],
                "{dx:?}"
            );
            if dx[0].is_nan() {
                assert!(given.unwrap().overlap.is_nan() && own.unwrap().overlap.is_nan());
            } else {
                assert_eq!(given, own, "{dx:?}");
            }
        }
    }

    #[test]
    fn separated_disks_have_no_geometry() {
        assert!(ContactGeometry::from_separation([1.0_f64, 0.0], 0.5, 0.5).is_none());
        assert!(ContactGeometry::from_separation([0.6_f64, 0.8], 0.5, 0.4).is_none());
    }

    #[test]
    fn frame_is_right_handed() {
        let g = ContactGeometry::from_separation([0.0_f64, 0.9], 0.5, 0.5).unwrap();
        let t = g.t();
        assert_eq!(g.n, [0.0, 1.0]);
        assert_eq!(t, [-1.0, 0.0]);
        assert!((g.n[0] * t[1] - g.n[1] * t[0] - 1.0).abs() < 1e-15);
    }
}
