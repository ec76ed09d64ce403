//! Small statistics: mean, sample standard deviation, median and quantiles, the Wilson interval, the
//! vertex of a parabola, and a uniform index for the bootstrap.

use rand::Rng;

/// Arithmetic mean (`None` for no values).
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Sample standard deviation with the n − 1 denominator, two-pass (`None` for fewer than 2 values).
pub fn sample_sd(v: &[f64]) -> Option<f64> {
    if v.len() < 2 {
        return None;
    }
    let m = mean(v)?;
    let ss: f64 = v.iter().map(|x| (x - m) * (x - m)).sum();
    Some((ss / (v.len() - 1) as f64).sqrt())
}

/// Quantile q ∈ [0, 1] of sorted values, linear interpolation between order statistics (R's type 7).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let (i, frac) = (h.floor() as usize, h - h.floor());
    let next = sorted[(i + 1).min(sorted.len() - 1)];
    Some(sorted[i] + frac * (next - sorted[i]))
}

/// Median (`None` for no values).
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    quantile_sorted(&s, 0.5)
}

/// z of a two-sided 95% normal interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of a binomial proportion k/n at confidence z (`None` for n = 0).
///
/// Unlike the Wald interval p ± z sqrt(p(1−p)/n), it stays inside [0, 1] and does not collapse to a point
/// at k = 0 or k = n, which is where a jamming probability spends most widths.
pub fn wilson(k: usize, n: usize, z: f64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// The abscissa of the vertex of the parabola through three points with x0 < x1 < x2 and y1 ≥ y0, y2,
/// clamped to [x0, x2]; x1 when the three are collinear.
pub fn parabola_vertex((x0, y0): (f64, f64), (x1, y1): (f64, f64), (x2, y2): (f64, f64)) -> f64 {
    // Newton form: y = y0 + s01 (x − x0) + c (x − x0)(x − x1).
    let s01 = (y1 - y0) / (x1 - x0);
    let s12 = (y2 - y1) / (x2 - x1);
    let c = (s12 - s01) / (x2 - x0);
    if c.is_nan() || c >= 0.0 {
        return x1;
    }
    // y' = s01 + c (2x − x0 − x1) = 0.
    let v = 0.5 * (x0 + x1) - s01 / (2.0 * c);
    v.clamp(x0, x2)
}

/// A uniform index in 0..n from one 64-bit draw (multiply-shift; the bias, below n/2⁶⁴, is immaterial).
/// Written out rather than taken from `rand` so that the bootstrap depends only on the ChaCha stream.
pub fn index<R: Rng>(rng: &mut R, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_and_quantiles() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]), Some(3.0));
        // Sample sd of 1, 2, 6: ss = 4 + 1 + 9 = 14, /2 = 7.
        assert!((sample_sd(&[1.0, 2.0, 6.0]).unwrap() - 7f64.sqrt()).abs() < 1e-15);
        assert_eq!(sample_sd(&[1.0]), None);
        assert_eq!(median(&[5.0, 1.0, 3.0]), Some(3.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        let s: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(quantile_sorted(&s, 0.16), Some(16.0));
        assert_eq!(quantile_sorted(&s, 0.845), Some(84.5));
    }

    #[test]
    fn wilson_matches_reference_values() {
        // 0/10: upper bound z²/(n + z²) = 0.2775.
        let (lo, hi) = wilson(0, 10, Z95).unwrap();
        assert_eq!(lo, 0.0);
        assert!((hi - 0.277_532).abs() < 1e-5, "{hi}");
        // 5/10: 0.2366 .. 0.7634 (symmetric).
        let (lo, hi) = wilson(5, 10, Z95).unwrap();
        assert!((lo - 0.236_593).abs() < 1e-5 && (hi - 0.763_407).abs() < 1e-5);
        // 81/263 (Wilson 1927's example as tabulated by Newcombe 1998): 0.2553 .. 0.3662.
        let (lo, hi) = wilson(81, 263, Z95).unwrap();
        assert!(
            (lo - 0.2553).abs() < 1e-4 && (hi - 0.3662).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0, Z95), None);
    }

    #[test]
    fn parabola_vertex_is_exact_for_a_parabola() {
        let f = |x: f64| 2.0 - 3.0 * (x - 1.37).powi(2);
        let v = parabola_vertex((1.0, f(1.0)), (1.5, f(1.5)), (1.75, f(1.75)));
        assert!((v - 1.37).abs() < 1e-12, "{v}");
        assert_eq!(parabola_vertex((0.0, 1.0), (1.0, 1.0), (2.0, 1.0)), 1.0);
    }

    #[test]
    fn index_is_uniform_enough() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 7];
        for _ in 0..70_000 {
            counts[index(&mut rng, 7)] += 1;
        }
        // Each ≈ 10 000 ± 95: a wrong range (0..6, 1..7) empties a bin.
        assert!(
            counts.iter().all(|&c| (9_500..10_500).contains(&c)),
            "{counts:?}"
        );
    }
}
