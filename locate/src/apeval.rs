//! Scoring AP maps against truth, so the estimators can be compared on simulated surveys.

use serde::{Deserialize, Serialize};

use crate::apmap::ApEstimate;
use crate::geometry::Geometry;
use crate::survey::KnownAp;

/// Summary of a set of errors, m.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Number of errors.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

impl ErrorStats {
    /// Summarises `errors` (NaNs are not expected and sort last).
    pub fn of(errors: &[f64]) -> ErrorStats {
        if errors.is_empty() {
            return ErrorStats::default();
        }
        let n = errors.len();
        let mean = errors.iter().sum::<f64>() / n as f64;
        let var = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n as f64;
        let mut s = errors.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1;
        ErrorStats {
            n,
            mean,
            std: var.sqrt(),
            p95: s[rank],
            max: s[n - 1],
        }
    }
}

/// 3D error of each estimate whose BSSIDs belong to a truth AP (the truth AP sharing most
/// BSSIDs); the z of the truth is its level's height.
pub fn ap_errors<G: Geometry + ?Sized>(
    placed: &[ApEstimate],
    truth: &[KnownAp],
    geom: &G,
) -> Vec<f64> {
    let mut out = Vec::new();
    for e in placed {
        let best = truth
            .iter()
            .map(|t| {
                let shared = e.group.bssids.iter().filter(|(m, _)| t.has(*m)).count();
                (shared, t)
            })
            .max_by_key(|(s, _)| *s);
        if let Some((shared, t)) = best {
            if shared == 0 {
                continue;
            }
            let dz = e.z - geom.level_z(t.level);
            let d = ((e.xy[0] - t.xy[0]).powi(2) + (e.xy[1] - t.xy[1]).powi(2) + dz * dz).sqrt();
            out.push(d);
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_known_values() {
        let s = ErrorStats::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.p95, 4.0);
        assert_eq!(s.max, 4.0);
        assert_eq!(ErrorStats::of(&[]).n, 0);
    }
}
