//! The offline phase's input as plain values: robot poses with the RSSI heard there, and APs
//! whose positions are known. Kept independent of the XML model so the solvers, the simulator
//! and tests share one small vocabulary; `from_map` fills it from an osmAG map.

use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

use crate::geometry::P2;

/// One BSSID heard at a pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// The BSSID heard.
    pub bssid: MacAddr,
    /// Received signal strength, dBm (may be an average over a few seconds).
    pub rssi_dbm: f64,
    /// Channel centre frequency, MHz, when the survey recorded it.
    pub freq_mhz: Option<u32>,
}

impl Reading {
    /// The band of the reading, so per-band parameters apply.
    pub fn band(&self) -> Option<Band> {
        self.freq_mhz.and_then(Band::from_mhz)
    }
}

/// A robot pose of the survey (position from SLAM) and what it heard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// The fingerprint node id, so reports can name the element.
    pub id: i64,
    /// Position in the map's local frame, m.
    pub xy: P2,
    /// Floor level.
    pub level: i32,
    /// Robot heading, rad, when recorded.
    pub yaw: Option<f64>,
    /// Scan start time, ns since the Unix epoch, when recorded.
    pub time_start_ns: Option<i64>,
    /// Marked `osmAG:WiFi:Learn=true`: the authors used it for parameter learning.
    pub learn: bool,
    /// Readings at this pose.
    pub readings: Vec<Reading>,
}

/// A survey: the offline phase's measurements.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Survey {
    /// Robot poses in survey order.
    pub poses: Vec<Pose>,
}

impl Survey {
    /// Total number of readings over all poses.
    pub fn reading_count(&self) -> usize {
        self.poses.iter().map(|p| p.readings.len()).sum()
    }
}

/// An AP whose position is given (the `osmAG:WiFi:AP:learn` APs, or the simulator's truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnownAp {
    /// Node id in the map (0 when the AP did not come from a map).
    pub id: i64,
    /// Position in the local frame, m.
    pub xy: P2,
    /// Floor level the AP hangs on.
    pub level: i32,
    /// Every BSSID the box broadcasts, with its band when declared.
    pub bssids: Vec<(MacAddr, Option<Band>)>,
    /// Whether the map marks it as a learn (calibration) AP.
    pub learn: bool,
}

impl KnownAp {
    /// Whether this box broadcasts `bssid`.
    pub fn has(&self, bssid: MacAddr) -> bool {
        self.bssids.iter().any(|(m, _)| *m == bssid)
    }
}

/// Fills a survey from a map's fingerprint nodes; positions are in `map`'s own frame.
pub fn survey_from_map(map: &osmag::Map) -> Survey {
    Survey {
        poses: map
            .fingerprints()
            .iter()
            .map(|f| Pose {
                id: f.node_id,
                xy: f.xy,
                level: f.level,
                yaw: f.yaw,
                time_start_ns: f.time_start_ns,
                learn: f.learn,
                readings: f
                    .readings
                    .iter()
                    .map(|r| Reading {
                        bssid: r.bssid,
                        rssi_dbm: r.rssi_dbm,
                        freq_mhz: r.freq_mhz,
                    })
                    .collect(),
            })
            .collect(),
    }
}

/// The map's APs as known APs (learn flag kept, so callers choose which ones count as truth).
pub fn known_aps_from_map(map: &osmag::Map) -> Vec<KnownAp> {
    map.access_points()
        .iter()
        .map(|a| KnownAp {
            id: a.node_id,
            xy: a.xy,
            level: a.level,
            bssids: a.bssids.clone(),
            learn: a.learn,
        })
        .collect()
}

/// Formats a float the way the dataset (Python `repr`) does: `-66.0`, `-34.333333333333336`.
pub fn python_float(v: f64) -> String {
    if v.is_finite() && v == v.trunc() && v.abs() < 1e16 {
        format!("{v:.1}")
    } else {
        format!("{v}")
    }
}

/// The tags of a fingerprint node exactly as the real dataset writes them (key-sorted as the
/// dataset's writer sorts them: `BSSID:1, BSSID:10, BSSID:2, …`), so simulated surveys load
/// through the same parser as real ones.
pub fn fingerprint_tags(pose: &Pose) -> Vec<(String, String)> {
    let mut tags: Vec<(String, String)> = Vec::with_capacity(pose.readings.len() * 3 + 5);
    for (k, r) in pose.readings.iter().enumerate() {
        let k = k + 1;
        tags.push((format!("osmAG:WiFi:BSSID:{k}"), r.bssid.to_string()));
        tags.push((format!("osmAG:WiFi:RSSI:{k}"), python_float(r.rssi_dbm)));
        if let Some(f) = r.freq_mhz {
            tags.push((format!("osmAG:WiFi:Freq:{k}"), f.to_string()));
        }
    }
    tags.push((
        "osmAG:WiFi:Fingerprint:Floor".to_string(),
        pose.level.to_string(),
    ));
    if pose.learn {
        tags.push(("osmAG:WiFi:Learn".to_string(), "true".to_string()));
    }
    if let Some(y) = pose.yaw {
        tags.push(("osmAG:WiFi:Yaw".to_string(), format!("{y}")));
    }
    tags.push(("osmAG:node:type".to_string(), "fingerprint".to_string()));
    if let Some(t) = pose.time_start_ns {
        tags.push(("time_start_ns".to_string(), t.to_string()));
    }
    tags.sort_by(|a, b| a.0.cmp(&b.0));
    tags
}

/// Escapes a string for a double-quoted XML attribute value.
fn xml_attr(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// One fingerprint `<node>` element as the dataset writes it (JOSM attribute style, tags in
/// double quotes, four-space tag indent).
pub fn fingerprint_node_xml(id: i64, lat: f64, lon: f64, pose: &Pose) -> String {
    let mut s = format!(
        "  <node id='{id}' action='modify' visible='true' lat='{lat:.11}' lon='{lon:.11}'>\n"
    );
    for (k, v) in fingerprint_tags(pose) {
        s.push_str(&format!(
            "    <tag k=\"{}\" v=\"{}\" />\n",
            xml_attr(&k),
            xml_attr(&v)
        ));
    }
    s.push_str("  </node>\n");
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn floats_print_like_python() {
        assert_eq!(python_float(-66.0), "-66.0");
        assert_eq!(python_float(-34.333333333333336), "-34.333333333333336");
        assert_eq!(python_float(0.0), "0.0");
    }

    #[test]
    fn tags_are_sorted_like_the_dataset() {
        let m: MacAddr = "a0:44:5c:9b:fa:c4".parse().unwrap();
        let pose = Pose {
            id: -1,
            xy: [0.0, 0.0],
            level: 2,
            yaw: Some(0.5),
            time_start_ns: Some(17),
            learn: false,
            readings: (0..11)
                .map(|i| Reading {
                    bssid: m,
                    rssi_dbm: -50.0 - f64::from(i),
                    freq_mhz: Some(2412),
                })
                .collect(),
        };
        let t = fingerprint_tags(&pose);
        assert_eq!(t[0].0, "osmAG:WiFi:BSSID:1");
        assert_eq!(t[1].0, "osmAG:WiFi:BSSID:10");
        assert!(
            t.iter()
                .any(|(k, v)| k == "osmAG:WiFi:RSSI:10" && v == "-59.0")
        );
        assert_eq!(t.last().unwrap().0, "time_start_ns");
        let xml = fingerprint_node_xml(-5, 31.1, 121.5, &pose);
        assert!(xml.contains("<tag k=\"osmAG:node:type\" v=\"fingerprint\" />"));
    }
}
