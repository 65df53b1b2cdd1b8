//! Weighted k-NN fingerprinting in signal space: the paper's comparison baseline.
//!
//! Like the authors' code: features are every BSSID of the database (5 GHz channels 36–64),
//! missing readings filled with a floor value, Euclidean distance, inverse-distance weights.
//! The distance is computed sparsely (per row: the all-fill baseline minus/plus the BSSIDs the
//! query or the row actually heard), so a query costs O(rows × heard), not O(rows × BSSIDs).

use std::collections::HashMap;

use osmag::MacAddr;
use serde::{Deserialize, Serialize};

use crate::geometry::P2;
use crate::localize::BandFilter;
use crate::survey::Survey;
use crate::window::Window;

/// k-NN settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KnnOptions {
    /// Neighbours averaged.
    pub k: usize,
    /// RSSI assumed for a BSSID not heard, dBm.
    pub fill_dbm: f64,
    /// Which readings count.
    pub band: BandFilter,
}

impl Default for KnnOptions {
    fn default() -> Self {
        KnnOptions {
            k: 5,
            fill_dbm: -100.0,
            band: BandFilter::Paper5G,
        }
    }
}

/// The fingerprint database in a query-friendly layout.
#[derive(Debug, Clone)]
pub struct KnnDb {
    opts: KnnOptions,
    col: HashMap<MacAddr, u32>,
    /// Per row: (column, rssi) heard, sorted by column.
    rows: Vec<Vec<(u32, f32)>>,
    /// Per row: Σ over heard columns of (rssi − fill)².
    row_base: Vec<f64>,
    xy: Vec<P2>,
    level: Vec<i32>,
}

/// A k-NN estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnnFix {
    /// Weighted mean position of the neighbours.
    pub xy: P2,
    /// Weighted majority level.
    pub level: i32,
    /// Weighted share of that level among the neighbours.
    pub level_share: f64,
    /// Weighted spread of the neighbours, m².
    pub cov: [[f64; 2]; 2],
}

impl KnnDb {
    /// Builds the database from survey poses.
    pub fn build(survey: &Survey, opts: KnnOptions) -> KnnDb {
        let mut col: HashMap<MacAddr, u32> = HashMap::new();
        let mut rows = Vec::new();
        let mut row_base = Vec::new();
        let mut xy = Vec::new();
        let mut level = Vec::new();
        for p in &survey.poses {
            let mut row: Vec<(u32, f32)> = Vec::new();
            for r in &p.readings {
                if !opts.band.accepts_reading(r.freq_mhz) || !r.rssi_dbm.is_finite() {
                    continue;
                }
                let n = col.len() as u32;
                let c = *col.entry(r.bssid).or_insert(n);
                // Last value wins for a repeated BSSID, as a dict in the authors' parser.
                match row.iter_mut().find(|e| e.0 == c) {
                    Some(e) => e.1 = r.rssi_dbm as f32,
                    None => row.push((c, r.rssi_dbm as f32)),
                }
            }
            row.sort_by_key(|e| e.0);
            row_base.push(
                row.iter()
                    .map(|e| (f64::from(e.1) - opts.fill_dbm).powi(2))
                    .sum(),
            );
            rows.push(row);
            xy.push(p.xy);
            level.push(p.level);
        }
        KnnDb {
            opts,
            col,
            rows,
            row_base,
            xy,
            level,
        }
    }

    /// Number of fingerprints.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the database is empty.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Number of distinct BSSIDs (feature columns).
    pub fn columns(&self) -> usize {
        self.col.len()
    }

    /// Locates one window; None when the database is empty or nothing heard is in it.
    pub fn locate(&self, w: &Window) -> Option<KnnFix> {
        let fill = self.opts.fill_dbm;
        let q: Vec<(u32, f64)> = w
            .bss
            .iter()
            .filter(|s| self.opts.band.accepts_reading(s.freq_mhz))
            .filter_map(|s| self.col.get(&s.bssid).map(|&c| (c, s.median_dbm)))
            .collect();
        if q.is_empty() || self.rows.is_empty() {
            return None;
        }
        let q_base: f64 = q.iter().map(|(_, v)| (v - fill).powi(2)).sum();
        let mut best: Vec<(f64, usize)> = Vec::with_capacity(self.opts.k + 1);
        for (i, row) in self.rows.iter().enumerate() {
            // d² = Σ_row (f−fill)² + Σ_q (q−fill)² − Σ_both [(f−fill)² + (q−fill)² − (q−f)²]
            let mut d2 = self.row_base[i] + q_base;
            for &(c, v) in &q {
                if let Ok(j) = row.binary_search_by_key(&c, |e| e.0) {
                    let f = f64::from(row[j].1);
                    d2 -= (f - fill).powi(2) + (v - fill).powi(2) - (v - f).powi(2);
                }
            }
            if best.len() < self.opts.k || d2 < best[best.len() - 1].0 {
                let pos = best.partition_point(|b| b.0 <= d2);
                best.insert(pos, (d2, i));
                best.truncate(self.opts.k.max(1));
            }
        }
        // Inverse-distance weights; an exact match takes all the weight (as scikit-learn).
        let exact: Vec<usize> = best.iter().filter(|b| b.0 <= 1e-12).map(|b| b.1).collect();
        let wts: Vec<(f64, usize)> = if exact.is_empty() {
            best.iter()
                .map(|b| (1.0 / b.0.max(0.0).sqrt(), b.1))
                .collect()
        } else {
            exact.into_iter().map(|i| (1.0, i)).collect()
        };
        let sw: f64 = wts.iter().map(|w| w.0).sum();
        let mut m = [0.0; 2];
        for &(wt, i) in &wts {
            m[0] += wt * self.xy[i][0] / sw;
            m[1] += wt * self.xy[i][1] / sw;
        }
        let mut votes: Vec<(i32, f64)> = Vec::new();
        let mut c = [[0.0; 2]; 2];
        for &(wt, i) in &wts {
            match votes.iter_mut().find(|v| v.0 == self.level[i]) {
                Some(v) => v.1 += wt / sw,
                None => votes.push((self.level[i], wt / sw)),
            }
            let d = [self.xy[i][0] - m[0], self.xy[i][1] - m[1]];
            for a in 0..2 {
                for b in 0..2 {
                    c[a][b] += wt / sw * d[a] * d[b];
                }
            }
        }
        c[0][0] += 1.0;
        c[1][1] += 1.0;
        let (level, share) = votes
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        Some(KnnFix {
            xy: m,
            level,
            level_share: share,
            cov: c,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::survey::{Pose, Reading};
    use crate::window::{RawReading, WindowOptions};

    fn pose(x: f64, level: i32, r: &[(u8, f64)]) -> Pose {
        Pose {
            id: 0,
            xy: [x, 0.0],
            level,
            yaw: None,
            time_start_ns: None,
            learn: false,
            readings: r
                .iter()
                .map(|&(b, v)| Reading {
                    bssid: MacAddr([0, 0, 0, 0, 0, b]),
                    rssi_dbm: v,
                    freq_mhz: Some(5180),
                })
                .collect(),
        }
    }

    #[test]
    fn nearest_fingerprint_wins_and_sparse_distance_is_exact() {
        let s = Survey {
            poses: vec![
                pose(0.0, 1, &[(1, -40.0), (2, -70.0)]),
                pose(10.0, 1, &[(1, -70.0), (2, -40.0)]),
                pose(20.0, 2, &[(3, -50.0)]),
            ],
        };
        let db = KnnDb::build(
            &s,
            KnnOptions {
                k: 1,
                ..KnnOptions::default()
            },
        );
        let w = Window::from_readings(
            [(1u8, -42.0), (2, -69.0)].map(|(b, v)| RawReading {
                bssid: MacAddr([0, 0, 0, 0, 0, b]),
                freq_mhz: Some(5200),
                rssi_dbm: v,
                age_ms: 0,
            }),
            &WindowOptions::default(),
        );
        let f = db.locate(&w).unwrap();
        assert_eq!(f.xy, [0.0, 0.0]);
        assert_eq!(f.level, 1);
        // k = 3: weights 1/d with d computed densely by hand.
        let db3 = KnnDb::build(&s, KnnOptions::default());
        let f3 = db3.locate(&w).unwrap();
        let dense = |row: [f64; 3]| {
            let q = [-42.0, -69.0, -100.0];
            ((0..3).map(|i| (q[i] - row[i]).powi(2)).sum::<f64>()).sqrt()
        };
        let d = [
            dense([-40.0, -70.0, -100.0]),
            dense([-70.0, -40.0, -100.0]),
            dense([-100.0, -100.0, -50.0]),
        ];
        let w: Vec<f64> = d.iter().map(|d| 1.0 / d).collect();
        let x = (w[1] * 10.0 + w[2] * 20.0) / w.iter().sum::<f64>();
        assert!((f3.xy[0] - x).abs() < 1e-6, "{} vs {x}", f3.xy[0]);
    }
}
