//! A simulated robot: walks `locate::sim`'s tour through a floor plan with known APs and
//! reports what its scanner would hear under the signal model, with the true pose attached —
//! for `wifiloc demo`, daemon tests and anything that needs ground truth.

use std::time::{Duration, Instant};

use locate::geometry::Geometry;
use locate::model::SignalModel;
use locate::sim::{FloorPlan, SimAp, SimOptions};
use locate::survey::Survey;

use crate::{Bss, Provenance, Scan, ScanError, ScanSource, Truth, clock};

/// Plays a simulated survey as live scans, one pose per `step`.
#[derive(Debug, Clone)]
pub struct SimSource {
    name: String,
    /// Readings and truth per pose, in tour order.
    poses: Vec<(Vec<Bss>, Truth)>,
    step: Duration,
    realtime: bool,
    looping: bool,
    next: usize,
    /// Scans emitted so far (drives the virtual clock).
    emitted: u64,
    base_boot_ns: u64,
    base_unix_ns: u64,
    started: Option<Instant>,
}

impl SimSource {
    /// Simulates the robot's tour through `plan` (see `locate::sim::simulate`) hearing `aps`.
    /// Use `opts.scans_per_pose = 1` for single raw scans as a live scanner reports them.
    pub fn new<G: Geometry + ?Sized>(
        plan: &FloorPlan,
        geom: &G,
        aps: &[SimAp],
        model: &SignalModel,
        opts: &SimOptions,
        step: Duration,
    ) -> SimSource {
        let survey = locate::sim::simulate(plan, geom, aps, model, opts);
        SimSource::from_survey(&survey, step, &format!("sim seed {}", opts.seed))
    }

    /// Plays an existing survey's poses as scans (readings without a frequency get 0 MHz).
    pub fn from_survey(survey: &Survey, step: Duration, name: &str) -> SimSource {
        let poses = survey
            .poses
            .iter()
            .map(|p| {
                let bss = p
                    .readings
                    .iter()
                    .map(|r| Bss {
                        bssid: r.bssid,
                        frequency_mhz: r.freq_mhz.unwrap_or(0),
                        signal_dbm: r.rssi_dbm,
                        age_ms: 0,
                        last_seen_boottime_ns: None,
                        ssid: None,
                    })
                    .collect();
                (
                    bss,
                    Truth {
                        xy: p.xy,
                        level: p.level,
                    },
                )
            })
            .collect();
        SimSource {
            name: name.to_string(),
            poses,
            step,
            realtime: false,
            looping: false,
            next: 0,
            emitted: 0,
            base_boot_ns: clock::boottime_ns(),
            base_unix_ns: clock::unix_ns(),
            started: None,
        }
    }

    /// Real-time pacing: `scan` sleeps so scans come one `step` apart (the demo); without it
    /// scans return at once while their timestamps still advance by `step` (tests).
    pub fn with_realtime(mut self, realtime: bool) -> SimSource {
        self.realtime = realtime;
        self
    }

    /// Start the tour again after its last pose instead of reporting `Exhausted`.
    pub fn with_looping(mut self, looping: bool) -> SimSource {
        self.looping = looping;
        self
    }

    /// Number of poses on one tour.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the tour has no poses (no indoor area to walk).
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
}

impl ScanSource for SimSource {
    fn scan(&mut self) -> Result<Scan, ScanError> {
        if self.next >= self.poses.len() {
            if self.looping && !self.poses.is_empty() {
                self.next = 0;
            } else {
                return Err(ScanError::Exhausted);
            }
        }
        let step_ns = u64::try_from(self.step.as_nanos()).unwrap_or(u64::MAX);
        let offset_ns = self.emitted.saturating_mul(step_ns);
        if self.realtime {
            let started = *self.started.get_or_insert_with(Instant::now);
            if let Some(due) = started.checked_add(Duration::from_nanos(offset_ns)) {
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
        }
        let (bss, truth) = &self.poses[self.next];
        self.next += 1;
        self.emitted += 1;
        Ok(Scan {
            boottime_ns: self.base_boot_ns.saturating_add(offset_ns),
            unix_ns: self.base_unix_ns.saturating_add(offset_ns),
            provenance: Provenance::Simulated,
            bss: bss.clone(),
            truth: Some(*truth),
        })
    }

    fn describe(&self) -> String {
        format!("simulated {} ({} poses)", self.name, self.poses.len())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn source(poses: usize) -> (SimSource, Vec<SimAp>) {
        let (plan, geom) = locate::sim::demo_building(&[0], 4);
        let aps = locate::sim::place_aps(&plan, 3, 1, 0.0, 7);
        let opts = SimOptions {
            poses,
            scans_per_pose: 1,
            ..SimOptions::default()
        };
        let src = SimSource::new(
            &plan,
            &geom,
            &aps,
            &SignalModel::paper(),
            &opts,
            Duration::from_millis(500),
        );
        (src, aps)
    }

    #[test]
    fn yields_truth_and_advancing_time() {
        let (mut s, aps) = source(40);
        assert!(s.len() > 10, "tour has {} poses", s.len());
        let a = s.scan().unwrap();
        let b = s.scan().unwrap();
        assert_eq!(a.provenance, Provenance::Simulated);
        assert_eq!(b.boottime_ns - a.boottime_ns, 500_000_000);
        let (ta, tb) = (a.truth.unwrap(), b.truth.unwrap());
        assert_ne!(ta.xy, tb.xy, "the robot moves");
        // Every reported BSSID belongs to a simulated AP and carries its channel.
        for bss in a.bss.iter().chain(&b.bss) {
            let radio = aps
                .iter()
                .flat_map(|ap| &ap.radios)
                .find(|(_, _, macs)| macs.contains(&bss.bssid))
                .expect("BSSID of a simulated AP");
            assert_eq!(bss.frequency_mhz, radio.1);
            assert!(bss.signal_dbm < 0.0 || bss.signal_dbm == 17.0);
        }
        assert!(!a.bss.is_empty());
    }

    #[test]
    fn nearer_aps_are_louder_on_average() {
        let (mut s, aps) = source(200);
        let mut near = Vec::new();
        let mut far = Vec::new();
        while let Ok(scan) = s.scan() {
            let t = scan.truth.unwrap();
            for b in &scan.bss {
                let ap = aps
                    .iter()
                    .find(|ap| ap.radios.iter().any(|(_, _, m)| m.contains(&b.bssid)))
                    .unwrap();
                let d = ((ap.xy[0] - t.xy[0]).powi(2) + (ap.xy[1] - t.xy[1]).powi(2)).sqrt();
                if d < 5.0 {
                    near.push(b.signal_dbm);
                } else if d > 20.0 {
                    far.push(b.signal_dbm);
                }
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        assert!(!near.is_empty() && !far.is_empty());
        assert!(
            mean(&near) > mean(&far) + 10.0,
            "{} vs {}",
            mean(&near),
            mean(&far)
        );
    }

    #[test]
    fn exhausts_or_loops() {
        let (s, _) = source(20);
        let n = s.len();
        let mut once = s.clone();
        for _ in 0..n {
            once.scan().unwrap();
        }
        assert!(matches!(once.scan(), Err(ScanError::Exhausted)));
        let mut looped = s.with_looping(true);
        for _ in 0..n {
            looped.scan().unwrap();
        }
        let again = looped.scan().unwrap();
        assert_eq!(
            again.boottime_ns - looped.base_boot_ns,
            n as u64 * 500_000_000
        );
    }

    #[test]
    fn realtime_pacing_sleeps() {
        let (plan, geom) = locate::sim::demo_building(&[0], 2);
        let aps = locate::sim::place_aps(&plan, 1, 1, 0.0, 1);
        let opts = SimOptions {
            poses: 10,
            ..SimOptions::default()
        };
        let mut s = SimSource::new(
            &plan,
            &geom,
            &aps,
            &SignalModel::paper(),
            &opts,
            Duration::from_millis(50),
        )
        .with_realtime(true);
        let t0 = Instant::now();
        for _ in 0..3 {
            s.scan().unwrap();
        }
        assert!(t0.elapsed() >= Duration::from_millis(100));
    }
}
