//! Scan-window aggregation: many raw readings over a few seconds become one robust RSSI per
//! BSSID, with the artefacts real scanners produce rejected and counted rather than averaged in.

use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

/// Rules for which readings are believable; defaults follow what the real data contains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowOptions {
    /// Readings older than this (ms, scanner's "seen ago") describe an earlier pose: dropped.
    pub max_age_ms: u32,
    /// Readings at or below this (dBm) are the receiver's noise floor, not signal
    /// (the real data has −113/−114 dBm entries).
    pub noise_floor_dbm: f64,
    /// Readings at or above this (dBm) are physically implausible for a robot ≥ 0.5 m from an
    /// AP (the real data has +17, +7 and 0 dBm entries).
    pub max_plausible_dbm: f64,
}

impl Default for WindowOptions {
    fn default() -> Self {
        WindowOptions {
            max_age_ms: 6_000,
            noise_floor_dbm: -100.0,
            max_plausible_dbm: -10.0,
        }
    }
}

/// Counts of readings refused, so an operator sees a misbehaving scanner instead of a bad fix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejected {
    /// NaN or infinite RSSI.
    pub non_finite: u32,
    /// At or above `max_plausible_dbm` (positive dBm and friends).
    pub too_strong: u32,
    /// At or below the noise floor.
    pub below_noise_floor: u32,
    /// Older than `max_age_ms`.
    pub stale: u32,
}

impl Rejected {
    /// Total number of refused readings.
    pub fn total(&self) -> u32 {
        self.non_finite + self.too_strong + self.below_noise_floor + self.stale
    }
}

/// One raw reading as any scan source delivers it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RawReading {
    /// The BSSID heard.
    pub bssid: MacAddr,
    /// Channel centre frequency, MHz, when known.
    pub freq_mhz: Option<u32>,
    /// Received signal strength, dBm.
    pub rssi_dbm: f64,
    /// How long before the window's end the reading was taken, ms.
    pub age_ms: u32,
}

/// What the window says about one BSSID: the solvers use `median`, the rest is diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BssStats {
    /// The BSSID.
    pub bssid: MacAddr,
    /// Frequency of the latest accepted reading, MHz.
    pub freq_mhz: Option<u32>,
    /// Band derived from the frequency.
    pub band: Option<Band>,
    /// Accepted readings.
    pub count: u32,
    /// Mean RSSI, dBm.
    pub mean_dbm: f64,
    /// Median RSSI, dBm (robust to one bad reading in the window).
    pub median_dbm: f64,
    /// Standard deviation of the accepted readings, dB (0 for one reading).
    pub spread_db: f64,
    /// Strongest accepted reading, dBm.
    pub max_dbm: f64,
}

/// An aggregated scan window: one entry per BSSID, sorted by BSSID for determinism.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Per-BSSID statistics.
    pub bss: Vec<BssStats>,
    /// Readings refused, by reason.
    pub rejected: Rejected,
}

impl Window {
    /// Aggregates raw readings under `opts`; never fails: bad readings are counted, not fatal.
    pub fn from_readings<I>(readings: I, opts: &WindowOptions) -> Window
    where
        I: IntoIterator<Item = RawReading>,
    {
        let mut rejected = Rejected::default();
        let mut acc: Vec<RawReading> = Vec::new();
        for r in readings {
            if !r.rssi_dbm.is_finite() {
                rejected.non_finite += 1;
            } else if r.rssi_dbm >= opts.max_plausible_dbm {
                rejected.too_strong += 1;
            } else if r.rssi_dbm <= opts.noise_floor_dbm {
                rejected.below_noise_floor += 1;
            } else if r.age_ms > opts.max_age_ms {
                rejected.stale += 1;
            } else {
                acc.push(r);
            }
        }
        // Stable sort by BSSID then age descending, so "latest" is the last of each group.
        acc.sort_by(|a, b| a.bssid.cmp(&b.bssid).then(b.age_ms.cmp(&a.age_ms)));
        let mut bss = Vec::new();
        let mut values: Vec<f64> = Vec::new();
        let mut i = 0;
        while i < acc.len() {
            let mut j = i;
            values.clear();
            while j < acc.len() && acc[j].bssid == acc[i].bssid {
                values.push(acc[j].rssi_dbm);
                j += 1;
            }
            let last = acc[j - 1];
            bss.push(stats_of(last.bssid, last.freq_mhz, &mut values));
            i = j;
        }
        Window { bss, rejected }
    }

    /// Statistics of one BSSID, if the window heard it.
    pub fn get(&self, bssid: MacAddr) -> Option<&BssStats> {
        self.bss
            .binary_search_by(|s| s.bssid.cmp(&bssid))
            .ok()
            .map(|i| &self.bss[i])
    }
}

fn stats_of(bssid: MacAddr, freq_mhz: Option<u32>, values: &mut [f64]) -> BssStats {
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    values.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    };
    BssStats {
        bssid,
        freq_mhz,
        band: freq_mhz.and_then(Band::from_mhz),
        count: n as u32,
        mean_dbm: mean,
        median_dbm: median,
        spread_db: var.sqrt(),
        max_dbm: values[n - 1],
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn mac(s: &str) -> MacAddr {
        s.parse().unwrap()
    }

    fn rd(b: &str, rssi: f64, age: u32) -> RawReading {
        RawReading {
            bssid: mac(b),
            freq_mhz: Some(5180),
            rssi_dbm: rssi,
            age_ms: age,
        }
    }

    #[test]
    fn aggregates_and_rejects() {
        let w = Window::from_readings(
            [
                rd("aa:bb:cc:dd:ee:01", -50.0, 0),
                rd("AA:BB:CC:DD:EE:01", -54.0, 100),
                rd("aa:bb:cc:dd:ee:01", -90.0, 200),
                rd("aa:bb:cc:dd:ee:02", 17.0, 0),
                rd("aa:bb:cc:dd:ee:02", 0.0, 0),
                rd("aa:bb:cc:dd:ee:03", -113.0, 0),
                rd("aa:bb:cc:dd:ee:04", -60.0, 60_000),
                rd("aa:bb:cc:dd:ee:05", f64::NAN, 0),
            ],
            &WindowOptions::default(),
        );
        assert_eq!(w.bss.len(), 1);
        let s = w.get(mac("aa:bb:cc:dd:ee:01")).unwrap();
        assert_eq!(s.count, 3);
        assert_eq!(s.median_dbm, -54.0);
        assert!((s.mean_dbm + 64.666_666).abs() < 1e-3);
        assert_eq!(s.max_dbm, -50.0);
        assert!(s.spread_db > 10.0);
        assert_eq!(s.band, Some(Band::G5));
        assert_eq!(w.rejected.too_strong, 2);
        assert_eq!(w.rejected.below_noise_floor, 1);
        assert_eq!(w.rejected.stale, 1);
        assert_eq!(w.rejected.non_finite, 1);
        assert_eq!(w.rejected.total(), 5);
    }

    proptest::proptest! {
        #[test]
        fn never_panics_and_conserves(v in proptest::collection::vec((0u8..6, -130.0f64..30.0, 0u32..10_000), 0..50)) {
            let n = v.len() as u32;
            let w = Window::from_readings(v.into_iter().map(|(b, r, a)| RawReading {
                bssid: MacAddr([0, 1, 2, 3, 4, b]), freq_mhz: None, rssi_dbm: r, age_ms: a,
            }), &WindowOptions::default());
            let kept: u32 = w.bss.iter().map(|s| s.count).sum();
            proptest::prop_assert_eq!(kept + w.rejected.total(), n);
            for s in &w.bss {
                proptest::prop_assert!(s.median_dbm <= s.max_dbm);
                proptest::prop_assert!(s.median_dbm > -100.0 && s.max_dbm < -10.0);
            }
        }
    }
}
