//! Data hygiene for surveys: explicit, documented rules for readings that cannot be real.
//! Every rule counts what it removed, so a report can say why data went missing.
//!
//! Rules, applied in this order per pose:
//! 1. **non-finite**: NaN/∞ RSSI is dropped.
//! 2. **too strong**: RSSI ≥ `max_plausible_dbm` (default −10 dBm) is dropped. Received power
//!    of 0 dBm or more means ≥ 1 mW at the antenna, impossible ≥ 0.5 m from an indoor AP; the
//!    real survey has +17, +11, +7, 0 dBm, all on channel 2437 (a scanner artefact).
//! 3. **below noise floor**: RSSI ≤ `noise_floor_dbm` (default −100 dBm) is dropped; a 20 MHz
//!    channel's thermal floor is about −101 dBm, so the −109…−120 dBm entries are not signal.
//! 4. **contaminated average**: a fractional RSSI (an average over a few scans) on a channel
//!    where the same pose also holds a too-strong artefact is dropped: that average was taken
//!    over the artefact (e.g. (−60 −60 +17)/3 = −34.33).
//! 5. **duplicate**: the same BSSID twice at one pose is merged into one reading (mean RSSI).
//!
//! A BSSID heard at too few poses is not a reading problem; the AP mapper skips such APs and
//! reports them with that reason (`apmap::SkipReason::TooFewPoses`).

use serde::{Deserialize, Serialize};

use crate::survey::{Reading, Survey};

/// Thresholds of the hygiene rules; the defaults match the online window's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HygieneOptions {
    /// Readings at or above this, dBm, are physically implausible (rule 2).
    pub max_plausible_dbm: f64,
    /// Readings at or below this, dBm, are the noise floor (rule 3).
    pub noise_floor_dbm: f64,
    /// Apply rule 4 (contaminated averages).
    pub drop_contaminated_averages: bool,
}

impl Default for HygieneOptions {
    fn default() -> Self {
        HygieneOptions {
            max_plausible_dbm: -10.0,
            noise_floor_dbm: -100.0,
            drop_contaminated_averages: true,
        }
    }
}

/// What each rule removed or merged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HygieneReport {
    /// Readings seen.
    pub readings_in: usize,
    /// Readings kept.
    pub readings_out: usize,
    /// Rule 1.
    pub non_finite: usize,
    /// Rule 2.
    pub too_strong: usize,
    /// Rule 3.
    pub below_noise_floor: usize,
    /// Rule 4.
    pub contaminated_average: usize,
    /// Rule 5: readings merged into another one.
    pub duplicates_merged: usize,
    /// Poses left without any reading.
    pub empty_poses: usize,
}

impl HygieneReport {
    /// Readings removed or merged by any rule.
    pub fn removed(&self) -> usize {
        self.readings_in - self.readings_out
    }
}

/// Applies the rules; returns the cleaned survey (same poses, same order) and the counts.
pub fn clean(survey: &Survey, opts: &HygieneOptions) -> (Survey, HygieneReport) {
    let mut rep = HygieneReport::default();
    let mut out = survey.clone();
    for pose in &mut out.poses {
        rep.readings_in += pose.readings.len();
        let artefact_freqs: Vec<Option<u32>> = pose
            .readings
            .iter()
            .filter(|r| r.rssi_dbm.is_finite() && r.rssi_dbm >= opts.max_plausible_dbm)
            .map(|r| r.freq_mhz)
            .collect();
        let mut kept: Vec<(Reading, u32)> = Vec::with_capacity(pose.readings.len());
        for r in &pose.readings {
            let v = r.rssi_dbm;
            if !v.is_finite() {
                rep.non_finite += 1;
                continue;
            }
            if v >= opts.max_plausible_dbm {
                rep.too_strong += 1;
                continue;
            }
            if v <= opts.noise_floor_dbm {
                rep.below_noise_floor += 1;
                continue;
            }
            if opts.drop_contaminated_averages
                && v.fract() != 0.0
                && artefact_freqs.contains(&r.freq_mhz)
            {
                rep.contaminated_average += 1;
                continue;
            }
            if let Some((k, n)) = kept.iter_mut().find(|(k, _)| k.bssid == r.bssid) {
                // Running mean of the duplicates.
                k.rssi_dbm = (k.rssi_dbm * f64::from(*n) + v) / f64::from(*n + 1);
                *n += 1;
                rep.duplicates_merged += 1;
                continue;
            }
            kept.push((*r, 1));
        }
        pose.readings = kept.into_iter().map(|(r, _)| r).collect();
        rep.readings_out += pose.readings.len();
        if pose.readings.is_empty() {
            rep.empty_poses += 1;
        }
    }
    (out, rep)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::survey::Pose;
    use osmag::MacAddr;

    fn r(m: &str, v: f64, f: u32) -> Reading {
        Reading {
            bssid: m.parse::<MacAddr>().unwrap(),
            rssi_dbm: v,
            freq_mhz: Some(f),
        }
    }

    #[test]
    fn each_rule_counts_what_it_removes() {
        let s = Survey {
            poses: vec![Pose {
                id: -1,
                xy: [0.0, 0.0],
                level: 1,
                yaw: None,
                time_start_ns: None,
                learn: false,
                readings: vec![
                    r("00:00:00:00:00:01", 17.0, 2437),
                    r("00:00:00:00:00:02", -34.333333333333336, 2437),
                    r("00:00:00:00:00:03", -34.5, 5180),
                    r("00:00:00:00:00:04", -113.0, 5180),
                    r("00:00:00:00:00:05", f64::NAN, 5180),
                    r("00:00:00:00:00:06", -60.0, 5180),
                    r("00:00:00:00:00:06", -70.0, 5180),
                ],
            }],
        };
        let (c, rep) = clean(&s, &HygieneOptions::default());
        assert_eq!(rep.too_strong, 1);
        assert_eq!(rep.contaminated_average, 1);
        assert_eq!(rep.below_noise_floor, 1);
        assert_eq!(rep.non_finite, 1);
        assert_eq!(rep.duplicates_merged, 1);
        assert_eq!(rep.readings_in, 7);
        assert_eq!(rep.readings_out, 2);
        assert_eq!(rep.removed(), 5);
        let kept = &c.poses[0].readings;
        assert_eq!(kept[0].rssi_dbm, -34.5);
        assert_eq!(kept[1].rssi_dbm, -65.0);
    }
}
