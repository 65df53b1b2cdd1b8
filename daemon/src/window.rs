//! The daemon's pure core: a sliding window of scans and the step that turns it into one
//! published message. No I/O, no clocks, no threads: the loop passes time in and does the
//! publishing with what comes back (boringtun's "return actions" style), so every rule here is
//! testable with hand-made scans and a trivial engine.
//!
//! Per-BSSID aggregation and the bogus-reading rules are `locate::window`'s; this module only
//! decides which scans are in the window and what the result means for subscribers.

use std::collections::VecDeque;
use std::time::Duration;

use locate::window::{RawReading, Window, WindowOptions};
use scanner::{Scan, Truth};
use shm_protocol::Stamps;
use shm_protocol::pose::{FixReason, FixStatus, PoseFix};

use crate::engine::{Engine, Solution, SolveOptions};
use crate::report::{ApInfo, FixReport, TruthInfo};

/// The scans of the last `span`, ordered by their CLOCK_BOOTTIME completion time.
#[derive(Debug, Clone)]
pub struct ScanWindow {
    span_ns: u64,
    scans: VecDeque<Scan>,
}

impl ScanWindow {
    /// An empty window of length `span`.
    pub fn new(span: Duration) -> ScanWindow {
        ScanWindow {
            span_ns: u64::try_from(span.as_nanos()).unwrap_or(u64::MAX),
            scans: VecDeque::new(),
        }
    }

    /// Adds a scan and drops the ones that fell out of the window. A scan far older than the
    /// newest (a replay restarting, a clock step) starts a new window instead of mixing times.
    pub fn push(&mut self, scan: Scan) {
        if let Some(end) = self.end_ns()
            && scan.boottime_ns.saturating_add(self.span_ns) < end
        {
            self.scans.clear();
        }
        let at = self
            .scans
            .iter()
            .rposition(|s| s.boottime_ns <= scan.boottime_ns)
            .map_or(0, |i| i + 1);
        self.scans.insert(at, scan);
        if let Some(end) = self.end_ns() {
            let start = end.saturating_sub(self.span_ns);
            while self.scans.front().is_some_and(|s| s.boottime_ns < start) {
                self.scans.pop_front();
            }
        }
    }

    /// Newest scan time, ns.
    pub fn end_ns(&self) -> Option<u64> {
        self.scans.back().map(|s| s.boottime_ns)
    }

    /// Oldest scan time, ns.
    pub fn start_ns(&self) -> Option<u64> {
        self.scans.front().map(|s| s.boottime_ns)
    }

    /// Scans in the window.
    pub fn len(&self) -> usize {
        self.scans.len()
    }

    /// Whether the window holds no scan.
    pub fn is_empty(&self) -> bool {
        self.scans.is_empty()
    }

    /// Forgets every scan (after an outage, old scans describe another place).
    pub fn clear(&mut self) {
        self.scans.clear();
    }

    /// Every reading with its age relative to the window's end (scan age + "seen ago").
    pub fn readings(&self) -> impl Iterator<Item = RawReading> + '_ {
        let end = self.end_ns().unwrap_or(0);
        self.scans.iter().flat_map(move |s| {
            let scan_age_ms = end.saturating_sub(s.boottime_ns) / 1_000_000;
            s.bss.iter().map(move |b| RawReading {
                bssid: b.bssid,
                freq_mhz: Some(b.frequency_mhz),
                rssi_dbm: b.signal_dbm,
                age_ms: u32::try_from(scan_age_ms.saturating_add(u64::from(b.age_ms)))
                    .unwrap_or(u32::MAX),
            })
        })
    }

    /// Readings aggregated per BSSID. The window holds the scans completed in the last `span`,
    /// and each scan covers the time it took to sweep the channels — a full nl80211 scan takes
    /// ≈ 5 s, longer than a 4 s window, so the channels swept first report a few seconds of
    /// "seen ago". A reading is therefore stale only when it is older than the span plus the
    /// longest sweep in the window (the sweep allowance capped at one span, so an entry the
    /// kernel cached long before, as a dump of other programs' results may carry, still drops).
    pub fn aggregate(&self) -> Window {
        let span_ms = u32::try_from(self.span_ns / 1_000_000).unwrap_or(u32::MAX);
        let sweep_ms = self
            .scans
            .iter()
            .flat_map(|s| s.bss.iter().map(|b| b.age_ms))
            .max()
            .unwrap_or(0)
            .min(span_ms);
        let opts = WindowOptions {
            max_age_ms: span_ms.saturating_add(sweep_ms),
            ..WindowOptions::default()
        };
        Window::from_readings(self.readings(), &opts)
    }

    /// Ground truth of the newest scan, when the source knows it.
    pub fn newest_truth(&self) -> Option<Truth> {
        self.scans.back().and_then(|s| s.truth)
    }
}

/// What the loop should publish after one step, in both forms.
#[derive(Debug, Clone)]
pub struct Published {
    /// The shared-memory message.
    pub msg: PoseFix,
    /// The same fix for the socket and logs.
    pub report: FixReport,
    /// The BSSIDs of the window, for the socket's `aps`.
    pub aps: Vec<ApInfo>,
    /// Readings the window refused (stale, bogus).
    pub rejected: u32,
}

/// Window plus sequence numbering plus the fault memory that turns fixes into `degraded`.
#[derive(Debug)]
pub struct Core {
    window: ScanWindow,
    opts: SolveOptions,
    seq: u64,
    /// Scan-clock time the last failure happened after (the newest scan then); scan time,
    /// not loop time, because replays carry their recording's clock.
    last_failure_ns: Option<u64>,
    /// A failure happened while the window was empty: mark the next scan.
    failure_pending: bool,
}

impl Core {
    /// A core with an empty window.
    pub fn new(span: Duration, opts: SolveOptions) -> Core {
        Core {
            window: ScanWindow::new(span),
            opts,
            seq: 0,
            last_failure_ns: None,
            failure_pending: false,
        }
    }

    /// The window, for inspection.
    pub fn window(&self) -> &ScanWindow {
        &self.window
    }

    /// Adds a scan and solves the new window.
    pub fn on_scan(&mut self, scan: Scan, engine: &dyn Engine, now: Stamps) -> Published {
        self.push(scan);
        self.solve(engine, now)
    }

    fn push(&mut self, scan: Scan) {
        if self.failure_pending {
            self.failure_pending = false;
            self.last_failure_ns = Some(scan.boottime_ns);
        }
        self.window.push(scan);
    }

    /// Adds several scans that arrived together (the solver fell behind) and solves once.
    pub fn on_scans(
        &mut self,
        scans: impl IntoIterator<Item = Scan>,
        engine: &dyn Engine,
        now: Stamps,
    ) -> Published {
        for s in scans {
            self.push(s);
        }
        self.solve(engine, now)
    }

    /// A scan failed: remember it (fixes in this window become degraded) and produce the
    /// no-fix that tells subscribers why nothing new is coming.
    pub fn on_scan_error(
        &mut self,
        reason: FixReason,
        detail: String,
        engine: &dyn Engine,
        now: Stamps,
    ) -> Published {
        match self.window.end_ns() {
            Some(end) => self.last_failure_ns = Some(end),
            None => self.failure_pending = true,
        }
        let aggregated = self.window.aggregate();
        let mut msg = self.base_msg(engine, now, &aggregated);
        msg.set_status(FixStatus::NoFix);
        msg.set_reason(reason);
        self.finish(msg, Some(detail), engine, &aggregated)
    }

    /// Solves the current window.
    pub fn solve(&mut self, engine: &dyn Engine, now: Stamps) -> Published {
        let aggregated = self.window.aggregate();
        let mut msg = self.base_msg(engine, now, &aggregated);
        let detail = if self.window.is_empty() || aggregated.bss.is_empty() {
            msg.set_reason(FixReason::NoScans);
            Some(format!(
                "no usable readings in the window ({} scans, {} readings refused)",
                self.window.len(),
                aggregated.rejected.total()
            ))
        } else {
            match engine.solve(&aggregated, &self.opts) {
                Solution::Fix(p) => {
                    msg.x_m = p.xy[0];
                    msg.y_m = p.xy[1];
                    msg.z_m = p.z;
                    msg.lat_deg = p.lat;
                    msg.lon_deg = p.lon;
                    msg.alt_m = p.z;
                    msg.cov_xx = p.cov[0];
                    msg.cov_xy = p.cov[1];
                    msg.cov_yy = p.cov[2];
                    msg.cov_zz = p.cov_zz;
                    msg.residual_rms_db = p.residual_db;
                    msg.level = p.level;
                    msg.level_confidence = p.level_confidence;
                    msg.aps_used = p.aps_used;
                    if let Some(area) = &p.area {
                        msg.set_area_name_truncated(area);
                    }
                    let failed_in_window = match (self.last_failure_ns, self.window.start_ns()) {
                        (Some(f), Some(start)) => f >= start,
                        _ => false,
                    };
                    if let Some(r) = p.degraded {
                        msg.set_status(FixStatus::Degraded);
                        msg.set_reason(r);
                        None
                    } else if failed_in_window {
                        msg.set_status(FixStatus::Degraded);
                        msg.set_reason(FixReason::ScanFailed);
                        Some("a scan failed during this window".to_string())
                    } else {
                        msg.set_status(FixStatus::Fix);
                        msg.set_reason(FixReason::Ok);
                        None
                    }
                }
                Solution::NoFix {
                    reason,
                    detail,
                    aps_used,
                } => {
                    msg.set_reason(reason);
                    msg.aps_used = aps_used;
                    Some(detail)
                }
            }
        };
        self.finish(msg, detail, engine, &aggregated)
    }

    fn base_msg(&mut self, engine: &dyn Engine, now: Stamps, w: &Window) -> PoseFix {
        self.seq += 1;
        let mut msg = PoseFix::no_fix(self.seq, FixReason::NoScans);
        msg.stamp_boottime_ns = now.boottime_ns;
        msg.stamp_monotonic_ns = now.monotonic_ns;
        msg.stamp_unix_ns = now.unix_ns;
        msg.window_start_boottime_ns = self.window.start_ns().unwrap_or(0);
        msg.window_end_boottime_ns = self.window.end_ns().unwrap_or(0);
        msg.window_scans = u32::try_from(self.window.len()).unwrap_or(u32::MAX);
        msg.aps_heard = u32::try_from(w.bss.len()).unwrap_or(u32::MAX);
        msg.map_hash = engine.identity().hash;
        msg
    }

    fn finish(
        &self,
        msg: PoseFix,
        detail: Option<String>,
        engine: &dyn Engine,
        w: &Window,
    ) -> Published {
        let truth = self.window.newest_truth().map(|t| {
            let err_m = if msg.has_position() {
                Some((msg.x_m - t.xy[0]).hypot(msg.y_m - t.xy[1]))
            } else {
                None
            };
            TruthInfo {
                x: t.xy[0],
                y: t.xy[1],
                level: t.level,
                err_m,
            }
        });
        let aps = w
            .bss
            .iter()
            .map(|b| ApInfo {
                bssid: b.bssid.to_string(),
                freq_mhz: b.freq_mhz,
                rssi_dbm: b.median_dbm,
                count: b.count,
                spread_db: b.spread_db,
                map_ap: engine.match_ap(b.bssid),
            })
            .collect();
        Published {
            report: FixReport {
                fix: msg.summary(),
                detail,
                truth,
            },
            msg,
            aps,
            rejected: w.rejected.total(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::*;
    use crate::engine::Position;
    use crate::report::{MapApInfo, MapIdentity};
    use osmag::MacAddr;
    use scanner::{Bss, Provenance};

    /// A toy engine: the fix is the RSSI-weighted mean of its APs' positions.
    pub(crate) struct ToyEngine {
        pub id: MapIdentity,
        pub aps: Vec<(MacAddr, [f64; 2])>,
    }

    impl ToyEngine {
        pub(crate) fn new() -> ToyEngine {
            ToyEngine {
                id: MapIdentity {
                    path: "toy.osm".into(),
                    hash: [7; 32],
                    aps: 4,
                    bssids: 4,
                    levels: vec![0],
                },
                aps: (0..4u8)
                    .map(|i| {
                        (
                            MacAddr([2, 0, 0, 0, 0, i]),
                            [f64::from(i % 2) * 10.0, f64::from(i / 2) * 10.0],
                        )
                    })
                    .collect(),
            }
        }
    }

    impl Engine for ToyEngine {
        fn identity(&self) -> &MapIdentity {
            &self.id
        }
        fn solve(&self, w: &Window, opts: &SolveOptions) -> Solution {
            let used: Vec<_> = self
                .aps
                .iter()
                .filter_map(|(m, p)| w.get(*m).map(|s| (p, 10f64.powf(s.median_dbm / 20.0))))
                .collect();
            if used.len() < opts.min_aps as usize {
                return Solution::NoFix {
                    reason: FixReason::TooFewAps,
                    detail: format!("{} APs matched, {} needed", used.len(), opts.min_aps),
                    aps_used: used.len() as u32,
                };
            }
            let wsum: f64 = used.iter().map(|(_, w)| w).sum();
            let x = used.iter().map(|(p, w)| p[0] * w).sum::<f64>() / wsum;
            let y = used.iter().map(|(p, w)| p[1] * w).sum::<f64>() / wsum;
            Solution::Fix(Position {
                xy: [x, y],
                level: 0,
                z: 0.0,
                lat: 31.0,
                lon: 121.0,
                area: Some("Room".into()),
                cov: [1.0, 0.0, 1.0],
                cov_zz: 0.1,
                level_confidence: 1.0,
                aps_used: used.len() as u32,
                residual_db: 2.0,
                degraded: None,
            })
        }
        fn as_any(&self) -> &dyn std::any::Any {
            self
        }
        fn match_ap(&self, bssid: MacAddr) -> Option<MapApInfo> {
            self.aps
                .iter()
                .position(|(m, _)| *m == bssid)
                .map(|i| MapApInfo {
                    node_id: -(i as i64) - 1,
                    name: None,
                    level: 0,
                })
        }
    }

    pub(crate) fn scan(t_s: f64, rssi: &[(u8, f64)]) -> Scan {
        Scan {
            boottime_ns: (t_s * 1e9) as u64,
            unix_ns: (t_s * 1e9) as u64,
            provenance: Provenance::Simulated,
            bss: rssi
                .iter()
                .map(|(i, r)| Bss {
                    bssid: MacAddr([2, 0, 0, 0, 0, *i]),
                    frequency_mhz: 5180,
                    signal_dbm: *r,
                    age_ms: 0,
                    last_seen_boottime_ns: None,
                    ssid: None,
                })
                .collect(),
            truth: Some(Truth {
                xy: [5.0, 5.0],
                level: 0,
            }),
        }
    }

    fn opts() -> SolveOptions {
        SolveOptions {
            min_aps: 3,
            method: crate::config::Method::Robust,
        }
    }

    #[test]
    fn window_slides_and_restarts() {
        let mut w = ScanWindow::new(Duration::from_secs(4));
        for t in [10.0, 11.0, 12.0, 13.0, 14.0, 15.0] {
            w.push(scan(t, &[(0, -50.0)]));
        }
        assert_eq!(w.len(), 5, "10 s fell out, 11..=15 are within 4 s of 15");
        assert_eq!(w.start_ns(), Some(11_000_000_000));
        w.push(scan(14.5, &[(0, -50.0)]));
        assert_eq!(w.len(), 6, "a slightly late scan is inserted in order");
        let ends: Vec<_> = w.scans.iter().map(|s| s.boottime_ns).collect();
        assert!(ends.windows(2).all(|p| p[0] <= p[1]));
        w.push(scan(2.0, &[(0, -50.0)]));
        assert_eq!(w.len(), 1, "a scan from long ago starts a new window");
    }

    #[test]
    fn readings_age_from_window_end_and_stale_ones_drop() {
        let mut w = ScanWindow::new(Duration::from_secs(4));
        let mut old = scan(10.0, &[(1, -60.0), (2, -70.0)]);
        old.bss[0].age_ms = 3_500; // swept 3.5 s before its scan completed, 2 s before the end
        old.bss[1].age_ms = 20_000; // an entry cached long before (a foreign dump)
        w.push(old);
        w.push(scan(12.0, &[(0, -50.0)]));
        let ages: Vec<_> = w.readings().map(|r| r.age_ms).collect();
        assert_eq!(ages, vec![5_500, 22_000, 0]);
        let agg = w.aggregate();
        assert_eq!(
            agg.bss.len(),
            2,
            "the swept reading is part of its scan: {agg:?}"
        );
        assert_eq!(agg.rejected.stale, 1);
    }

    #[test]
    fn a_sweep_longer_than_the_window_keeps_all_its_channels() {
        // What real hardware does (seen on mac80211_hwsim): a 5 s full scan, a 4 s window, the
        // first channels seen ≈ 5 s before the scan completed.
        let mut w = ScanWindow::new(Duration::from_secs(4));
        let mut s = scan(30.0, &[(0, -40.0), (1, -45.0), (2, -50.0), (3, -55.0)]);
        for (b, age) in s.bss.iter_mut().zip([4_900, 3_600, 1_200, 10]) {
            b.age_ms = age;
        }
        w.push(s);
        let agg = w.aggregate();
        assert_eq!(agg.bss.len(), 4, "{agg:?}");
        assert_eq!(agg.rejected.stale, 0);
    }

    #[test]
    fn fix_then_too_few_then_no_scans() {
        let e = ToyEngine::new();
        let mut c = Core::new(Duration::from_secs(4), opts());
        let now = Stamps {
            boottime_ns: 1,
            monotonic_ns: 2,
            unix_ns: 3,
        };
        let p = c.on_scan(
            scan(1.0, &[(0, -40.0), (1, -40.0), (2, -40.0), (3, -40.0)]),
            &e,
            now,
        );
        assert_eq!(p.msg.status(), Ok(FixStatus::Fix));
        assert!((p.msg.x_m - 5.0).abs() < 1e-9 && (p.msg.y_m - 5.0).abs() < 1e-9);
        assert_eq!(p.msg.seq, 1);
        assert_eq!(p.msg.map_hash, [7; 32]);
        assert_eq!(p.msg.area_name().unwrap(), "Room");
        assert_eq!(p.report.truth.as_ref().unwrap().err_m, Some(0.0));
        assert_eq!(p.aps.len(), 4);
        assert!(p.aps.iter().all(|a| a.map_ap.is_some()));

        // A new window far later with only two known APs (plus a bogus reading).
        let p = c.on_scan(scan(100.0, &[(0, -40.0), (1, -40.0), (9, 15.0)]), &e, now);
        assert_eq!(p.msg.status(), Ok(FixStatus::NoFix));
        assert_eq!(p.msg.reason(), Ok(FixReason::TooFewAps));
        assert_eq!(p.report.detail.as_deref(), Some("2 APs matched, 3 needed"));
        assert_eq!(p.rejected, 1);
        assert_eq!(p.msg.window_scans, 1);
        assert_eq!(p.msg.seq, 2);
        assert!(!p.msg.has_position());
        assert_eq!(p.report.truth.as_ref().unwrap().err_m, None);

        let p = c.on_scan(scan(200.0, &[]), &e, now);
        assert_eq!(p.msg.reason(), Ok(FixReason::NoScans));
    }

    #[test]
    fn scan_failure_degrades_fixes_in_that_window() {
        let e = ToyEngine::new();
        let mut c = Core::new(Duration::from_secs(4), opts());
        let all = [(0, -40.0), (1, -40.0), (2, -40.0), (3, -40.0)];
        let at = |t: f64| Stamps {
            boottime_ns: (t * 1e9) as u64,
            monotonic_ns: 0,
            unix_ns: 0,
        };
        c.on_scan(scan(1.0, &all), &e, at(1.0));
        let p = c.on_scan_error(
            FixReason::InterfaceDown,
            "no such interface wlan0".into(),
            &e,
            at(2.0),
        );
        assert_eq!(p.msg.status(), Ok(FixStatus::NoFix));
        assert_eq!(p.msg.reason(), Ok(FixReason::InterfaceDown));
        let p = c.on_scan(scan(3.0, &all), &e, at(3.0));
        assert_eq!(p.msg.status(), Ok(FixStatus::Degraded));
        assert_eq!(p.msg.reason(), Ok(FixReason::ScanFailed));
        // once the failure left the window, fixes are clean again
        let p = c.on_scan(scan(7.0, &all), &e, at(7.0));
        assert_eq!(p.msg.status(), Ok(FixStatus::Fix));
        assert_eq!(p.msg.seq, 4);
    }
}
