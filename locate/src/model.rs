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

/// Tags `map-aps` writes on every AP node it places, so the online phase can use the model the
/// offline phase fitted even without the survey at hand.
pub mod tags {
    /// RSSI at 1 m, dBm.
    pub const RSSI0: &str = "wifiloc:model:rssi0";
    /// Path-loss exponent.
    pub const N: &str = "wifiloc:model:n";
    /// Loss per wall, dB.
    pub const WALL_DB: &str = "wifiloc:model:wall_db";
    /// Loss per floor, dB.
    pub const FLOOR_DB: &str = "wifiloc:model:floor_db";
}

/// The path-loss model stored in an AP map by `map-aps` (the median of each parameter over the
/// AP nodes that carry all four tags), or `None` when no AP node carries it.
pub fn stored_model(map: &osmag::Map) -> Option<PathLoss> {
    let mut cols: [Vec<f64>; 4] = Default::default();
    for ap in map.access_points() {
        let get = |k: &str| {
            ap.tags
                .iter()
                .find(|(tk, _)| tk == k)
                .and_then(|(_, v)| v.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
        };
        if let (Some(a), Some(b), Some(c), Some(d)) = (
            get(tags::RSSI0),
            get(tags::N),
            get(tags::WALL_DB),
            get(tags::FLOOR_DB),
        ) {
            for (col, v) in cols.iter_mut().zip([a, b, c, d]) {
                col.push(v);
            }
        }
    }
    if cols[0].is_empty() {
        return None;
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 {
            v[m]
        } else {
            0.5 * (v[m - 1] + v[m])
        }
    };
    let [mut a, mut b, mut c, mut d] = cols;
    Some(PathLoss {
        rssi0: med(&mut a),
        n: med(&mut b),
        wall_db: med(&mut c),
        floor_db: med(&mut d),
        max_walls: None,
        sigma_db: default_sigma(),
    })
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

    #[test]
    fn stored_model_is_the_median_of_ap_tags() {
        let xml = r#"<osm version="0.6">
  <node id="1" lat="31.0" lon="121.0"/><node id="2" lat="31.0001" lon="121.0"/>
  <node id="3" lat="31.0001" lon="121.0001"/><node id="4" lat="31.0" lon="121.0001"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/>
    <tag k="osmAG:type" v="area"/><tag k="osmAG:areaType" v="room"/><tag k="level" v="1"/></way>
  <node id="5" lat="31.00005" lon="121.00005"><tag k="osmAG:node:type" v="AP"/>
    <tag k="osmAG:WiFi:AP:level" v="1"/><tag k="osmAG:WiFi:BSSID" v="02:00:00:00:00:01"/>
    <tag k="wifiloc:model:rssi0" v="-40"/><tag k="wifiloc:model:n" v="2.0"/>
    <tag k="wifiloc:model:wall_db" v="4"/><tag k="wifiloc:model:floor_db" v="15"/></node>
  <node id="6" lat="31.00006" lon="121.00005"><tag k="osmAG:node:type" v="AP"/>
    <tag k="osmAG:WiFi:AP:level" v="1"/><tag k="osmAG:WiFi:BSSID" v="02:00:00:00:00:11"/>
    <tag k="wifiloc:model:rssi0" v="-30"/><tag k="wifiloc:model:n" v="3.0"/>
    <tag k="wifiloc:model:wall_db" v="6"/><tag k="wifiloc:model:floor_db" v="25"/></node>
  <node id="7" lat="31.00007" lon="121.00005"><tag k="osmAG:node:type" v="AP"/>
    <tag k="osmAG:WiFi:AP:level" v="1"/><tag k="osmAG:WiFi:BSSID" v="02:00:00:00:00:21"/>
    <tag k="wifiloc:model:rssi0" v="-35"/><tag k="wifiloc:model:n" v="2.5"/>
    <tag k="wifiloc:model:wall_db" v="5"/><tag k="wifiloc:model:floor_db" v="20"/></node>
</osm>"#;
        let map = osmag::Map::from_xml(xml, "t.osm", &osmag::MapOptions::default()).unwrap();
        let m = stored_model(&map).unwrap();
        assert_eq!(
            (m.rssi0, m.n, m.wall_db, m.floor_db),
            (-35.0, 2.5, 5.0, 20.0)
        );
        let bare = xml.replace("wifiloc:model:n", "other");
        let map = osmag::Map::from_xml(&bare, "t.osm", &osmag::MapOptions::default()).unwrap();
        assert_eq!(stored_model(&map), None);
    }
}
