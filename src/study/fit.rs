//! Finite-size fits of the threshold (MODEL §6): w_t(L) = w_c + a/L by weighted least squares, and the
//! power-law alternative w_t(L) = w_c + a L^(−ν).
//!
//! Weights are 1/σ_i² with σ_i the error of w_t(L_i). Parameter errors come from the covariance
//! (XᵀWX)⁻¹, i.e. from the σ_i alone; when the reduced χ² exceeds 1 the points scatter more than their
//! errors say, and the covariance is multiplied by χ²/dof (the fit says so). With as many points as
//! parameters the fit is exact: the errors are still those propagated from the σ_i, but there is no χ²
//! to check them against (the fit says so too).

use std::fmt;

use serde::Serialize;

/// One point of a fit: substrate length L, threshold w_t and its error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Point {
    /// Substrate length L.
    pub length: f64,
    /// Threshold width w_t(L).
    pub w_t: f64,
    /// Its error (> 0).
    pub err: f64,
}

/// w_t = w_c + a/L (MODEL §6).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinearFit {
    /// Critical width, the limit L → ∞.
    pub w_c: f64,
    /// Its error.
    pub w_c_err: f64,
    /// Slope a.
    pub a: f64,
    /// Its error.
    pub a_err: f64,
    /// Covariance of w_c and a (scaled like the errors).
    pub cov_wc_a: f64,
    /// χ² of the fit.
    pub chi2: f64,
    /// Degrees of freedom (points − 2).
    pub dof: usize,
    /// Whether the covariance was scaled by χ²/dof > 1.
    pub scaled: bool,
    /// Points used.
    pub points: usize,
    /// What the reader should know about this fit.
    pub note: String,
}

/// w_t = w_c + a L^(−ν) (MODEL §6, the alternative form).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PowerFit {
    /// Critical width.
    pub w_c: f64,
    /// Its error (from the full three-parameter covariance unless the note says otherwise).
    pub w_c_err: f64,
    /// Amplitude a.
    pub a: f64,
    /// Its error.
    pub a_err: f64,
    /// Exponent ν.
    pub nu: f64,
    /// Its error (`None` when it cannot be estimated: ν at a bound of the search, or unidentifiable).
    pub nu_err: Option<f64>,
    /// χ² at the best ν.
    pub chi2: f64,
    /// Degrees of freedom (points − 3).
    pub dof: usize,
    /// Whether the covariance was scaled by χ²/dof > 1.
    pub scaled: bool,
    /// Points used.
    pub points: usize,
    /// What the reader should know about this fit.
    pub note: String,
}

/// Search range of ν.
pub const NU_RANGE: (f64, f64) = (0.2, 3.0);
/// Grid step of the ν search (then refined by golden section).
const NU_STEP: f64 = 1e-3;

/// Weighted straight line y = c0 + c1 x: (c0, c1, [[var c0, cov], [cov, var c1]], χ²), or `None` when
/// the x are all equal.
fn line(x: &[f64], y: &[f64], sigma: &[f64]) -> Option<(f64, f64, [[f64; 2]; 2], f64)> {
    let (mut s, mut sx, mut sxx, mut sy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..x.len() {
        let w = 1.0 / (sigma[i] * sigma[i]);
        s += w;
        sx += w * x[i];
        sxx += w * x[i] * x[i];
        sy += w * y[i];
        sxy += w * x[i] * y[i];
    }
    let det = s * sxx - sx * sx;
    if det.is_nan() || det <= 1e-12 * s * sxx {
        return None;
    }
    let c0 = (sxx * sy - sx * sxy) / det;
    let c1 = (s * sxy - sx * sy) / det;
    let chi2 = (0..x.len())
        .map(|i| ((y[i] - c0 - c1 * x[i]) / sigma[i]).powi(2))
        .sum();
    Some((c0, c1, [[sxx / det, -sx / det], [-sx / det, s / det]], chi2))
}

/// Scale factor of the covariance and whether it applies: χ²/dof when that exceeds 1.
fn scale(chi2: f64, dof: usize) -> (f64, bool) {
    if dof > 0 && chi2 / dof as f64 > 1.0 {
        (chi2 / dof as f64, true)
    } else {
        (1.0, false)
    }
}

fn chi2_note(chi2: f64, dof: usize, scaled: bool, params: usize) -> String {
    if dof == 0 {
        format!(
            "{params} points for {params} parameters: exact fit, no χ² check; errors propagated from the w_t \
             errors only"
        )
    } else if scaled {
        format!(
            "χ²/dof = {:.2} > 1: errors scaled by sqrt(χ²/dof) = {:.2}",
            chi2 / dof as f64,
            (chi2 / dof as f64).sqrt()
        )
    } else {
        format!(
            "χ²/dof = {:.2} ≤ 1: errors from the w_t errors, unscaled",
            chi2 / dof as f64
        )
    }
}

/// Fits w_t = w_c + a/L to `points` (≥ 2 with distinct L; else `None`).
pub fn inverse_length(points: &[Point]) -> Option<LinearFit> {
    if points.len() < 2 {
        return None;
    }
    let x: Vec<f64> = points.iter().map(|p| 1.0 / p.length).collect();
    let y: Vec<f64> = points.iter().map(|p| p.w_t).collect();
    let s: Vec<f64> = points.iter().map(|p| p.err).collect();
    let (w_c, a, cov, chi2) = line(&x, &y, &s)?;
    let dof = points.len() - 2;
    let (k, scaled) = scale(chi2, dof);
    Some(LinearFit {
        w_c,
        w_c_err: (k * cov[0][0]).sqrt(),
        a,
        a_err: (k * cov[1][1]).sqrt(),
        cov_wc_a: k * cov[0][1],
        chi2,
        dof,
        scaled,
        points: points.len(),
        note: chi2_note(chi2, dof, scaled, 2),
    })
}

/// The best (w_c, a, χ²) at fixed ν.
fn at_nu(points: &[Point], nu: f64) -> Option<(f64, f64, [[f64; 2]; 2], f64)> {
    let x: Vec<f64> = points.iter().map(|p| p.length.powf(-nu)).collect();
    let y: Vec<f64> = points.iter().map(|p| p.w_t).collect();
    let s: Vec<f64> = points.iter().map(|p| p.err).collect();
    line(&x, &y, &s)
}

/// Inverse of a symmetric 3×3 matrix, `None` when (nearly) singular.
fn inverse3(m: [[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    let norm = (0..3).map(|i| m[i][i].abs()).product::<f64>();
    if det.is_nan() || det.abs() <= 1e-12 * norm {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            // inverse = adjugate / det, adjugate = transpose of the cofactors.
            *v = c(j, i) / det;
        }
    }
    Some(inv)
}

/// Fits w_t = w_c + a L^(−ν), ν in [`NU_RANGE`], to `points` (≥ 3 with distinct L; else `None`).
///
/// ν by a grid search of χ² in steps of 0.001 refined by golden section, with the linear fit of (w_c, a)
/// inside; the errors from the covariance of all three parameters (Jacobian at the optimum), which
/// includes the uncertainty of ν. When ν sits at a bound of the range, or the three parameters are not
/// identifiable (a ≈ 0), the errors are those at fixed ν, an underestimate, and the note says so.
pub fn power_law(points: &[Point]) -> Option<PowerFit> {
    if points.len() < 3 {
        return None;
    }
    let chi2 = |nu: f64| at_nu(points, nu).map_or(f64::INFINITY, |f| f.3);
    let n_grid = ((NU_RANGE.1 - NU_RANGE.0) / NU_STEP).round() as usize;
    let (mut best, mut best_chi2) = (NU_RANGE.0, f64::INFINITY);
    for k in 0..=n_grid {
        let nu = NU_RANGE.0 + k as f64 * NU_STEP;
        let c = chi2(nu);
        if c < best_chi2 {
            (best, best_chi2) = (nu, c);
        }
    }
    if !best_chi2.is_finite() {
        return None;
    }
    // Golden section inside the grid cell around the best grid point.
    let (mut lo, mut hi) = (
        (best - NU_STEP).max(NU_RANGE.0),
        (best + NU_STEP).min(NU_RANGE.1),
    );
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..60 {
        let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if chi2(m1) < chi2(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let nu = if chi2(0.5 * (lo + hi)) < best_chi2 {
        0.5 * (lo + hi)
    } else {
        best
    };
    let (w_c, a, cov2, chi2_min) = at_nu(points, nu)?;
    let dof = points.len() - 3;
    let (k, scaled) = scale(chi2_min, dof);
    let at_bound = nu - NU_RANGE.0 < 2.0 * NU_STEP || NU_RANGE.1 - nu < 2.0 * NU_STEP;
    let fixed_nu = |why: &str| PowerFit {
        w_c,
        w_c_err: (k * cov2[0][0]).sqrt(),
        a,
        a_err: (k * cov2[1][1]).sqrt(),
        nu,
        nu_err: None,
        chi2: chi2_min,
        dof,
        scaled,
        points: points.len(),
        note: format!(
            "{why}: errors at fixed ν (an underestimate); {}",
            chi2_note(chi2_min, dof, scaled, 3)
        ),
    };
    if at_bound {
        return Some(fixed_nu(&format!(
            "ν = {nu:.3} at a bound of the search range [{}, {}]",
            NU_RANGE.0, NU_RANGE.1
        )));
    }
    // Jacobian of w_c + a L^-ν with respect to (w_c, a, ν), rows weighted by 1/σ.
    let mut m = [[0.0; 3]; 3];
    for p in points {
        let x = p.length.powf(-nu);
        let j = [1.0, x, -a * x * p.length.ln()];
        for r in 0..3 {
            for c in 0..3 {
                m[r][c] += j[r] * j[c] / (p.err * p.err);
            }
        }
    }
    let Some(cov) = inverse3(m) else {
        return Some(fixed_nu("ν not identifiable (a ≈ 0)"));
    };
    Some(PowerFit {
        w_c,
        w_c_err: (k * cov[0][0]).sqrt(),
        a,
        a_err: (k * cov[1][1]).sqrt(),
        nu,
        nu_err: Some((k * cov[2][2]).sqrt()),
        chi2: chi2_min,
        dof,
        scaled,
        points: points.len(),
        note: chi2_note(chi2_min, dof, scaled, 3),
    })
}

impl fmt::Display for LinearFit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "w_t = w_c + a/L: w_c = {:.4} ± {:.4}, a = {:.3} ± {:.3} ({} points; {})",
            self.w_c, self.w_c_err, self.a, self.a_err, self.points, self.note
        )
    }
}

impl fmt::Display for PowerFit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "w_t = w_c + a L^-ν: w_c = {:.4} ± {:.4}, a = {:.3} ± {:.3}, ν = {:.3}{} ({} points; {})",
            self.w_c,
            self.w_c_err,
            self.a,
            self.a_err,
            self.nu,
            self.nu_err.map_or(String::new(), |e| format!(" ± {e:.3}")),
            self.points,
            self.note
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(f: impl Fn(f64) -> f64, errs: &[f64]) -> Vec<Point> {
        [25.0, 50.0, 100.0, 200.0]
            .iter()
            .zip(errs)
            .map(|(&l, &e)| Point {
                length: l,
                w_t: f(l),
                err: e,
            })
            .collect()
    }

    #[test]
    fn linear_fit_recovers_exact_data_and_propagates_errors() {
        let p = pts(|l| 3.0 + 40.0 / l, &[0.1; 4]);
        let f = inverse_length(&p).unwrap();
        assert!((f.w_c - 3.0).abs() < 1e-12 && (f.a - 40.0).abs() < 1e-9);
        assert!(f.chi2 < 1e-20 && !f.scaled && f.dof == 2);
        // Equal errors: var(w_c) = σ² Σx² / (n Σx² − (Σx)²).
        let x: Vec<f64> = p.iter().map(|q| 1.0 / q.length).collect();
        let (sx, sxx) = (x.iter().sum::<f64>(), x.iter().map(|v| v * v).sum::<f64>());
        let expect = (0.01 * sxx / (4.0 * sxx - sx * sx)).sqrt();
        assert!((f.w_c_err - expect).abs() < 1e-12 * expect);
        // Doubling every error doubles the parameter errors (unscaled regime).
        let f2 = inverse_length(&pts(|l| 3.0 + 40.0 / l, &[0.2; 4])).unwrap();
        assert!((f2.w_c_err / f.w_c_err - 2.0).abs() < 1e-12);
    }

    #[test]
    fn linear_fit_scales_errors_by_reduced_chi2() {
        // Residuals ±0.5 with errors 0.1: χ²/dof ≫ 1.
        let bump = [0.5, -0.5, 0.5, -0.5];
        let p: Vec<Point> = pts(|l| 3.0 + 40.0 / l, &[0.1; 4])
            .into_iter()
            .zip(bump)
            .map(|(mut q, b)| {
                q.w_t += b;
                q
            })
            .collect();
        let f = inverse_length(&p).unwrap();
        assert!(f.scaled && f.chi2 / 2.0 > 1.0);
        let unscaled = inverse_length(&pts(|l| 3.0 + 40.0 / l, &[0.1; 4])).unwrap();
        let ratio = f.w_c_err / unscaled.w_c_err;
        assert!((ratio - (f.chi2 / 2.0).sqrt()).abs() < 1e-9, "{ratio}");
        assert!(f.note.contains("scaled"));
    }

    #[test]
    fn weights_favour_the_precise_points() {
        // The last point is off by 1 but has a huge error: the fit follows the other three.
        let mut p = pts(|l| 3.0 + 40.0 / l, &[0.01, 0.01, 0.01, 100.0]);
        p[3].w_t += 1.0;
        let f = inverse_length(&p).unwrap();
        assert!((f.w_c - 3.0).abs() < 1e-3, "{}", f.w_c);
    }

    #[test]
    fn two_points_are_an_exact_fit_and_one_is_none() {
        let p = pts(|l| 2.0 + 10.0 / l, &[0.1, 0.1]);
        let f = inverse_length(&p[..2]).unwrap();
        assert_eq!(f.dof, 0);
        assert!(f.note.contains("exact fit"));
        assert!((f.w_c - 2.0).abs() < 1e-12 && f.w_c_err > 0.0);
        assert!(inverse_length(&p[..1]).is_none());
        assert!(power_law(&p[..2]).is_none());
    }

    #[test]
    fn power_law_recovers_the_exponent() {
        let p = pts(|l| 2.5 + 30.0 * l.powf(-1.3), &[0.05; 4]);
        let f = power_law(&p).unwrap();
        assert!((f.nu - 1.3).abs() < 1e-4, "{}", f.nu);
        assert!((f.w_c - 2.5).abs() < 1e-4 && (f.a - 30.0).abs() < 1e-2);
        let e = f.nu_err.unwrap();
        assert!(e > 0.0 && f.w_c_err > 0.0);
        // The full covariance includes ν's uncertainty: larger than the fixed-ν error.
        let (_, _, cov2, _) = at_nu(&p, f.nu).unwrap();
        assert!(f.w_c_err > cov2[0][0].sqrt());
    }

    #[test]
    fn power_law_reports_a_bound() {
        // A straight line in L (w_t rising with L) wants ν < 0: the search ends at its lower bound.
        let p = pts(|l| 2.0 + 0.01 * l, &[0.05; 4]);
        let f = power_law(&p).unwrap();
        assert!((f.nu - NU_RANGE.0).abs() < 1e-2, "{}", f.nu);
        assert!(f.nu_err.is_none() && f.note.contains("bound"));
    }

    #[test]
    fn inverse3_inverts() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let inv = inverse3(m).unwrap();
        for (i, row) in m.iter().enumerate() {
            for j in 0..3 {
                let v: f64 = row.iter().zip(&inv).map(|(a, r)| a * r[j]).sum();
                assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        assert!(inverse3([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_none());
    }
}
