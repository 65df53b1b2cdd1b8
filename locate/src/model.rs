//! The log-distance path-loss model with wall and floor attenuation (paper eq. 1).

use serde::{Deserialize, Serialize};

pub use osmag::Band;

/// Parameters of eq. 1 for one band; a value type so it can be saved next to a map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathLoss {
    /// Received power at 1 m, dBm.
    pub rssi0: f64,
    /// Path-loss exponent.
    pub n: f64,
    /// Attenuation per crossed wall, dB (positive = loss).
    pub wall_db: f64,
    /// Attenuation per floor between AP and robot, dB (positive = loss).
    #[serde(default)]
    pub floor_db: f64,
    /// Cap on counted walls per link (`None` = every crossing counts, the paper's model).
    #[serde(default)]
    pub max_walls: Option<u32>,
    /// Shadowing standard deviation, dB: the noise the fit left over.
    #[serde(default = "default_sigma")]
    pub sigma_db: f64,
}

fn default_sigma() -> f64 {
    6.0
}

/// Distances below this are clamped so log10(d) stays finite next to an AP.
pub const MIN_DISTANCE_M: f64 = 0.5;

impl PathLoss {
    /// The parameters the paper learned on SIST floor 1 (as its reference code uses them).
    pub const PAPER: PathLoss = PathLoss {
        rssi0: -28.79,
        n: 2.543,
        wall_db: 10.77,
        floor_db: 0.0,
        max_walls: None,
        sigma_db: 6.0,
    };

    /// Walls that count toward attenuation after the optional cap.
    pub fn effective_walls(&self, walls: usize) -> f64 {
        match self.max_walls {
            Some(cap) => walls.min(cap as usize) as f64,
            None => walls as f64,
        }
    }

    /// Expected RSSI (dBm) at 3D distance `d` (m) through `walls` walls and `floors` floors.
    pub fn rssi(&self, d: f64, walls: usize, floors: u32) -> f64 {
        let d = d.max(MIN_DISTANCE_M);
        self.rssi0
            - 10.0 * self.n * d.log10()
            - self.effective_walls(walls) * self.wall_db
            - f64::from(floors) * self.floor_db
    }

    /// Distance (m) that the model maps `rssi` to after compensating walls/floors (eq. 6 and 8).
    pub fn distance(&self, rssi: f64, walls: usize, floors: u32) -> f64 {
        let compensated =
            rssi + self.effective_walls(walls) * self.wall_db + f64::from(floors) * self.floor_db;
        10f64.powf((self.rssi0 - compensated) / (10.0 * self.n))
    }
}

/// Model parameters, optionally per band; the single-band model is the paper's special case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalModel {
    /// Parameters used for any band without its own entry.
    pub default: PathLoss,
    /// Per-band overrides.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bands: Vec<(Band, PathLoss)>,
    /// Height of one floor, m: z = level × floor_height.
    #[serde(default = "default_floor_height")]
    pub floor_height_m: f64,
}

fn default_floor_height() -> f64 {
    3.2
}

impl SignalModel {
    /// A single-band model with the given parameters.
    pub fn single(p: PathLoss) -> SignalModel {
        SignalModel {
            default: p,
            bands: Vec::new(),
            floor_height_m: default_floor_height(),
        }
    }

    /// The paper's model: one band, the paper's parameters, 3.2 m floors.
    pub fn paper() -> SignalModel {
        SignalModel::single(PathLoss::PAPER)
    }

    /// Parameters for a band (falls back to `default`).
    pub fn for_band(&self, band: Option<Band>) -> &PathLoss {
        band.and_then(|b| self.bands.iter().find(|(bb, _)| *bb == b).map(|(_, p)| p))
            .unwrap_or(&self.default)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_inverts_rssi() {
        let p = PathLoss::PAPER;
        for &(d, w, f) in &[(1.0, 0, 0), (7.5, 2, 0), (31.0, 5, 1)] {
            let r = p.rssi(d, w, f);
            assert!((p.distance(r, w, f) - d).abs() < 1e-9, "d={d} w={w}");
        }
    }

    #[test]
    fn wall_cap_limits_attenuation() {
        let mut p = PathLoss::PAPER;
        p.max_walls = Some(1);
        assert_eq!(p.rssi(10.0, 1, 0), p.rssi(10.0, 4, 0));
        assert!(PathLoss::PAPER.rssi(10.0, 4, 0) < PathLoss::PAPER.rssi(10.0, 1, 0));
    }
}
