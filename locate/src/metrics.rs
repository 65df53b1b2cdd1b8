//! Error statistics as the paper's Table I reports them, covariance calibration checks, and the
//! Cramér–Rao bound of RSSI ranging for a given AP geometry.

use serde::{Deserialize, Serialize};

use crate::geometry::P2;

/// Summary of position errors (m), numpy conventions (population std, linear percentiles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Number of errors.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Root mean square.
    pub rmse: f64,
    /// Median.
    pub median: f64,
    /// 95th percentile (linear interpolation).
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

/// Percentile `q` ∈ [0, 100] of sorted data with numpy's default linear interpolation.
pub fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

impl ErrorStats {
    /// Statistics of `errors` (NaNs are not expected and are ignored).
    pub fn of(errors: &[f64]) -> ErrorStats {
        let mut e: Vec<f64> = errors.iter().copied().filter(|v| v.is_finite()).collect();
        if e.is_empty() {
            return ErrorStats::default();
        }
        e.sort_by(f64::total_cmp);
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let var = e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let ms = e.iter().map(|v| v * v).sum::<f64>() / n;
        ErrorStats {
            n: e.len(),
            mean,
            std: var.sqrt(),
            rmse: ms.sqrt(),
            median: percentile_sorted(&e, 50.0),
            p95: percentile_sorted(&e, 95.0),
            max: e[e.len() - 1],
        }
    }
}

/// Squared Mahalanobis distance of `err` under the 2×2 covariance `cov` (∞ if singular).
pub fn mahalanobis2(err: P2, cov: [[f64; 2]; 2]) -> f64 {
    let det = cov[0][0] * cov[1][1] - cov[0][1] * cov[1][0];
    if det <= 0.0 || !det.is_finite() {
        return f64::INFINITY;
    }
    let inv = [
        [cov[1][1] / det, -cov[0][1] / det],
        [-cov[1][0] / det, cov[0][0] / det],
    ];
    err[0] * (inv[0][0] * err[0] + inv[0][1] * err[1])
        + err[1] * (inv[1][0] * err[0] + inv[1][1] * err[1])
}

/// χ²(2) quantile at 95 %: a 2D error is inside the 95 % ellipse iff its d² is below this.
pub const CHI2_2_95: f64 = 5.991_464_547_107_979;

/// Fraction of errors inside their fix's 95 % ellipse (0.95 = calibrated).
pub fn coverage95(pairs: &[(P2, [[f64; 2]; 2])]) -> f64 {
    if pairs.is_empty() {
        return f64::NAN;
    }
    let inside = pairs
        .iter()
        .filter(|(e, c)| mahalanobis2(*e, *c) <= CHI2_2_95)
        .count();
    inside as f64 / pairs.len() as f64
}

/// Cramér–Rao bound (m², trace of the inverse Fisher information) on the 2D position from
/// RSSI readings of APs at 3D positions `aps` (x, y, z) for a robot at (`p`, `z`), with path
/// loss exponent `n` and Gaussian shadowing `sigma_db`. None if the geometry is degenerate.
pub fn crb_trace(p: P2, z: f64, aps: &[[f64; 3]], n: f64, sigma_db: f64) -> Option<f64> {
    let k = 10.0 * n / std::f64::consts::LN_10 / sigma_db;
    let mut f = [[0.0; 2]; 2];
    for a in aps {
        let d = [p[0] - a[0], p[1] - a[1]];
        let d2 = d[0] * d[0] + d[1] * d[1] + (z - a[2]).powi(2);
        let d2 = d2.max(crate::model::MIN_DISTANCE_M * crate::model::MIN_DISTANCE_M);
        let g = [k * d[0] / d2, k * d[1] / d2];
        for i in 0..2 {
            for j in 0..2 {
                f[i][j] += g[i] * g[j];
            }
        }
    }
    let det = f[0][0] * f[1][1] - f[0][1] * f[1][0];
    if det <= 1e-12 {
        return None;
    }
    Some((f[0][0] + f[1][1]) / det)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn stats_match_numpy() {
        let s = ErrorStats::of(&[1.0, 2.0, 3.0, 4.0, 10.0]);
        assert_eq!(s.n, 5);
        assert!((s.mean - 4.0).abs() < 1e-12);
        assert!((s.std - 3.162_277_660_168_379_5).abs() < 1e-12);
        assert!((s.p95 - 8.8).abs() < 1e-12);
        assert_eq!(s.median, 3.0);
        assert_eq!(s.max, 10.0);
    }

    #[test]
    fn coverage_of_unit_covariance() {
        let c = [[1.0, 0.0], [0.0, 1.0]];
        let pairs = [([1.0, 1.0], c), ([3.0, 0.0], c)];
        assert_eq!(coverage95(&pairs), 0.5);
    }

    #[test]
    fn crb_shrinks_with_more_aps_and_less_noise() {
        let aps = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [-10.0, -10.0, 0.0]];
        let a = crb_trace([0.0, 0.0], 0.0, &aps, 2.0, 4.0).unwrap();
        let b = crb_trace([0.0, 0.0], 0.0, &aps, 2.0, 2.0).unwrap();
        assert!((a / b - 4.0).abs() < 1e-9);
        assert!(crb_trace([0.0, 0.0], 0.0, &aps[..1], 2.0, 4.0).is_none());
    }
}
