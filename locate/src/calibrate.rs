//! Calibration of the signal model from APs with known positions (paper eq. 2–5), extended
//! with floor attenuation for cross-floor pairs, an optional wall cap and per-band fits.
//!
//! Each (known AP, pose, radio) triple is one pair: the readings of the BSSIDs one radio
//! broadcasts at one pose carry the same signal, so they are averaged into one value rather
//! than counted as independent evidence. Same-level pairs without a crossed wall are LOS and
//! fit (RSSI0, n) by linear least squares (eq. 2–3); same-level pairs through walls then fit W
//! with those fixed (eq. 4–5); cross-floor pairs fit the floor attenuation the same way.

use std::collections::BTreeMap;

use nalgebra::{Matrix2, Vector2};
use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, link};
use crate::model::{PathLoss, SignalModel};
use crate::survey::{KnownAp, Survey};

/// How to calibrate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationOptions {
    /// Also fit separate parameters for each band with enough pairs.
    pub per_band: bool,
    /// Cap on counted walls per link (`None`: every wall counts, the paper's model).
    pub max_walls: Option<u32>,
    /// Fit the floor attenuation from cross-floor pairs (otherwise they are ignored).
    pub fit_floor: bool,
    /// Use only poses marked `osmAG:WiFi:Learn=true` (the paper's learning subset), if any.
    pub learn_poses_only: bool,
    /// Fewer LOS pairs than this cannot pin down (RSSI0, n).
    pub min_los_pairs: usize,
    /// Floor height, m, stored in the resulting model.
    pub floor_height_m: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            per_band: true,
            max_walls: None,
            fit_floor: true,
            learn_poses_only: false,
            min_los_pairs: 10,
            floor_height_m: 3.2,
        }
    }
}

/// Why calibration could not produce parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// No AP with a known position was given, so there is no distance to regress against.
    #[error(
        "no APs with known positions: calibration needs `osmAG:WiFi:AP:learn` APs (or use self-calibration)"
    )]
    NoKnownAps,
    /// The known APs were never heard in the survey.
    #[error("none of the {aps} known APs is heard at any survey pose")]
    NoPairs {
        /// Number of known APs.
        aps: usize,
    },
    /// Too few line-of-sight pairs to fit RSSI0 and n.
    #[error("only {found} line-of-sight AP–pose pairs, need at least {needed} to fit RSSI0 and n")]
    TooFewLos {
        /// LOS pairs found.
        found: usize,
        /// LOS pairs needed.
        needed: usize,
    },
    /// All LOS pairs are at (nearly) the same distance: the slope n is undetermined.
    #[error("line-of-sight pairs span too small a distance range to fit the path-loss exponent")]
    Degenerate,
}

/// One AP–pose–radio measurement with its geometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    /// 3D distance, m.
    pub d: f64,
    /// Walls crossed (same level).
    pub walls: usize,
    /// Floors between AP and pose.
    pub floors: u32,
    /// Mean RSSI of the radio's BSSIDs at the pose, dBm.
    pub rssi: f64,
    /// Band of the radio.
    pub band: Option<Band>,
}

/// Fit quality, so a user can judge whether the parameters mean anything.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct FitStats {
    /// Same-level pairs without walls (fit RSSI0, n).
    pub los_pairs: usize,
    /// Same-level pairs through walls (fit W).
    pub nlos_pairs: usize,
    /// Cross-floor pairs (fit floor attenuation).
    pub floor_pairs: usize,
    /// Residual standard deviation over all used pairs, dB.
    pub residual_db: f64,
    /// Residual standard deviation of the LOS fit, dB.
    pub los_residual_db: f64,
    /// Residual standard deviation of the NLOS pairs, dB.
    pub nlos_residual_db: f64,
    /// Residual standard deviation of the cross-floor pairs, dB (0 when none).
    pub floor_residual_db: f64,
}

/// Calibrated model and how well it fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The fitted model (default parameters from all bands, per-band overrides when asked).
    pub model: SignalModel,
    /// Fit statistics of the all-band fit.
    pub stats: FitStats,
    /// Fit statistics of each per-band fit that was made.
    pub per_band: Vec<(Band, FitStats)>,
}

/// Builds the AP–pose–radio pairs of the known APs (poses filtered by `learn_only`).
pub fn collect_pairs<G: Geometry + ?Sized>(
    survey: &Survey,
    known: &[KnownAp],
    geom: &G,
    learn_only: bool,
) -> Vec<Pair> {
    let use_learn = learn_only && survey.poses.iter().any(|p| p.learn);
    let mut pairs = Vec::new();
    for ap in known {
        for pose in &survey.poses {
            if use_learn && !pose.learn {
                continue;
            }
            // radio key → (sum, count, band)
            let mut radios: BTreeMap<MacAddr, (f64, u32, Option<Band>)> = BTreeMap::new();
            for r in &pose.readings {
                if ap.has(r.bssid) {
                    let e = radios
                        .entry(r.bssid.radio_key())
                        .or_insert((0.0, 0, r.band()));
                    e.0 += r.rssi_dbm;
                    e.1 += 1;
                }
            }
            if radios.is_empty() {
                continue;
            }
            let l = link(geom, ap.xy, ap.level, pose.xy, pose.level);
            for (_, (sum, n, band)) in radios {
                pairs.push(Pair {
                    d: l.d,
                    walls: l.walls,
                    floors: l.floors,
                    rssi: sum / f64::from(n),
                    band,
                });
            }
        }
    }
    pairs
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
}

/// Fits eq. 2–5 (plus floors) to pairs.
pub fn fit_pairs(
    pairs: &[Pair],
    opts: &CalibrationOptions,
) -> Result<(PathLoss, FitStats), CalibrationError> {
    let los: Vec<&Pair> = pairs
        .iter()
        .filter(|p| p.floors == 0 && p.walls == 0)
        .collect();
    let nlos: Vec<&Pair> = pairs
        .iter()
        .filter(|p| p.floors == 0 && p.walls > 0)
        .collect();
    let floor: Vec<&Pair> = pairs.iter().filter(|p| p.floors > 0).collect();
    if los.len() < opts.min_los_pairs {
        return Err(CalibrationError::TooFewLos {
            found: los.len(),
            needed: opts.min_los_pairs,
        });
    }
    // Eq. 2–3: rssi = RSSI0 − n·L with L = 10·log10(d); normal equations of [1, −L].
    let mut ata = Matrix2::<f64>::zeros();
    let mut atb = Vector2::<f64>::zeros();
    let (mut lmin, mut lmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &los {
        let l = 10.0 * p.d.max(crate::model::MIN_DISTANCE_M).log10();
        lmin = lmin.min(l);
        lmax = lmax.max(l);
        let row = Vector2::new(1.0, -l);
        ata += row * row.transpose();
        atb += row * p.rssi;
    }
    if lmax - lmin < 1.0 {
        return Err(CalibrationError::Degenerate);
    }
    let sol = ata.lu().solve(&atb).ok_or(CalibrationError::Degenerate)?;
    let mut pl = PathLoss {
        rssi0: sol[0],
        n: sol[1],
        wall_db: 0.0,
        floor_db: 0.0,
        max_walls: opts.max_walls,
        sigma_db: 0.0,
    };
    // Eq. 4–5: W = Σ N·e / Σ N² with e the LOS-model excess loss.
    let los_model =
        |p: &Pair| pl.rssi0 - 10.0 * pl.n * p.d.max(crate::model::MIN_DISTANCE_M).log10();
    let (mut num, mut den) = (0.0, 0.0);
    for p in &nlos {
        let nw = pl.effective_walls(p.walls);
        num += nw * (los_model(p) - p.rssi);
        den += nw * nw;
    }
    if den > 0.0 {
        pl.wall_db = (num / den).max(0.0);
    }
    if opts.fit_floor {
        let (mut num, mut den) = (0.0, 0.0);
        for p in &floor {
            let f = f64::from(p.floors);
            num += f * (los_model(p) - p.rssi);
            den += f * f;
        }
        if den > 0.0 {
            pl.floor_db = (num / den).max(0.0);
        }
    }
    let resid = |p: &Pair| p.rssi - pl.rssi(p.d, p.walls, p.floors);
    let used: Vec<&Pair> = if opts.fit_floor {
        pairs.iter().collect()
    } else {
        pairs.iter().filter(|p| p.floors == 0).collect()
    };
    let stats = FitStats {
        los_pairs: los.len(),
        nlos_pairs: nlos.len(),
        floor_pairs: if opts.fit_floor { floor.len() } else { 0 },
        residual_db: rms(used.iter().map(|p| resid(p))),
        los_residual_db: rms(los.iter().map(|p| resid(p))),
        nlos_residual_db: rms(nlos.iter().map(|p| resid(p))),
        floor_residual_db: if opts.fit_floor {
            rms(floor.iter().map(|p| resid(p)))
        } else {
            0.0
        },
    };
    pl.sigma_db = stats.residual_db;
    Ok((pl, stats))
}

/// Calibrates the model from known APs: the API both the CLI and the online phase's tests use.
pub fn calibrate<G: Geometry + ?Sized>(
    survey: &Survey,
    known: &[KnownAp],
    geom: &G,
    opts: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    if known.is_empty() {
        return Err(CalibrationError::NoKnownAps);
    }
    let pairs = collect_pairs(survey, known, geom, opts.learn_poses_only);
    if pairs.is_empty() {
        return Err(CalibrationError::NoPairs { aps: known.len() });
    }
    let (default, stats) = fit_pairs(&pairs, opts)?;
    let mut model = SignalModel::single(default);
    model.floor_height_m = opts.floor_height_m;
    let mut per_band = Vec::new();
    if opts.per_band {
        let mut bands: Vec<Band> = pairs.iter().filter_map(|p| p.band).collect();
        bands.sort_unstable();
        bands.dedup();
        for b in bands {
            let sub: Vec<Pair> = pairs
                .iter()
                .filter(|p| p.band == Some(b))
                .copied()
                .collect();
            match fit_pairs(&sub, opts) {
                Ok((pl, st)) => {
                    model.bands.push((b, pl));
                    per_band.push((b, st));
                }
                Err(e) => {
                    tracing::info!(
                        band = b.label(),
                        "no separate parameters for this band: {e}"
                    );
                }
            }
        }
    }
    Ok(Calibration {
        model,
        stats,
        per_band,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn exact_pairs_give_exact_parameters() {
        let truth = PathLoss {
            rssi0: -30.0,
            n: 2.2,
            wall_db: 7.0,
            floor_db: 15.0,
            max_walls: None,
            sigma_db: 0.0,
        };
        let mut pairs = Vec::new();
        for i in 1..60 {
            let d = f64::from(i) * 0.7 + 1.0;
            for (w, f) in [(0usize, 0u32), (1, 0), (3, 0), (0, 1)] {
                pairs.push(Pair {
                    d,
                    walls: w,
                    floors: f,
                    rssi: truth.rssi(d, w, f),
                    band: None,
                });
            }
        }
        let (p, st) = fit_pairs(&pairs, &CalibrationOptions::default()).unwrap();
        assert!((p.rssi0 - truth.rssi0).abs() < 1e-9);
        assert!((p.n - truth.n).abs() < 1e-9);
        assert!((p.wall_db - truth.wall_db).abs() < 1e-9);
        assert!((p.floor_db - truth.floor_db).abs() < 1e-9);
        assert!(st.residual_db < 1e-9);
        assert_eq!(st.los_pairs, 59);
        assert_eq!(st.nlos_pairs, 118);
        assert_eq!(st.floor_pairs, 59);
    }

    #[test]
    fn too_few_los_pairs_is_an_error() {
        let pairs = vec![Pair {
            d: 3.0,
            walls: 0,
            floors: 0,
            rssi: -50.0,
            band: None,
        }];
        assert!(matches!(
            fit_pairs(&pairs, &CalibrationOptions::default()),
            Err(CalibrationError::TooFewLos { found: 1, .. })
        ));
    }
}
