//! Replays recorded scans (`wifiloc record` JSON lines, or osmAG fingerprint nodes) with their
//! original timing, faster, or as fast as possible — for tests, demos and offline evaluation.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::{Bss, Provenance, Scan, ScanError, ScanSource, Truth, clock};

/// A scan source that plays back a fixed list of scans, then reports `Exhausted`.
#[derive(Debug, Clone)]
pub struct ReplaySource {
    name: String,
    scans: Vec<Scan>,
    /// Offset of each scan from the first, ns of recorded time.
    offsets_ns: Vec<u64>,
    next: usize,
    speed: f64,
    restamp: bool,
    started: Option<Instant>,
}

/// Parses JSON lines (one [`Scan`] per line, blank lines allowed); errors name the line.
pub fn parse_jsonl(text: &str, name: &str) -> Result<Vec<Scan>, ScanError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let scan: Scan = serde_json::from_str(line).map_err(|e| ScanError::Replay {
            path: name.to_string(),
            msg: format!("line {}: not a scan record: {e}", i + 1),
        })?;
        out.push(scan);
    }
    Ok(out)
}

/// Writes scans as JSON lines, the format [`parse_jsonl`] reads and `wifiloc record` writes.
pub fn to_jsonl_line(scan: &Scan) -> Result<String, ScanError> {
    serde_json::to_string(scan).map_err(|e| ScanError::Replay {
        path: String::new(),
        msg: format!("cannot encode scan: {e}"),
    })
}

impl ReplaySource {
    /// Plays `scans` (in order) under the description `name`.
    pub fn from_scans(scans: Vec<Scan>, name: &str) -> ReplaySource {
        let mut offsets_ns = Vec::with_capacity(scans.len());
        let mut acc = 0u64;
        for (i, s) in scans.iter().enumerate() {
            if i > 0 {
                let prev = &scans[i - 1];
                // Boottime is monotonic within one recording; across concatenated recordings
                // (a reboot) fall back to wall-clock gaps, and never go backwards.
                let gap = s
                    .boottime_ns
                    .checked_sub(prev.boottime_ns)
                    .or_else(|| s.unix_ns.checked_sub(prev.unix_ns))
                    .unwrap_or(0);
                acc = acc.saturating_add(gap);
            }
            offsets_ns.push(acc);
        }
        ReplaySource {
            name: name.to_string(),
            scans,
            offsets_ns,
            next: 0,
            speed: 1.0,
            restamp: false,
            started: None,
        }
    }

    /// Reads a `wifiloc record` file (JSON lines).
    pub fn from_jsonl(path: &Path) -> Result<ReplaySource, ScanError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScanError::Replay {
            path: name.clone(),
            msg: format!("cannot read: {e}"),
        })?;
        let scans = parse_jsonl(&text, &name)?;
        if scans.is_empty() {
            return Err(ScanError::Replay {
                path: name,
                msg: "contains no scans".into(),
            });
        }
        Ok(ReplaySource::from_scans(scans, &name))
    }

    /// Turns survey fingerprints (one scan each, with its position as truth) into a replay.
    /// Fingerprints with `time_start_ns` play in time order with their gaps; the others
    /// follow in document order, `period` apart. Readings without a frequency get
    /// `frequency_mhz: 0` (unknown). With `frame`, truth positions are re-projected from
    /// lat/lon into that (another map's) frame, as combining two files requires.
    pub fn from_fingerprints(
        fps: &[osmag::Fingerprint],
        name: &str,
        period: Duration,
        frame: Option<&osmag::LocalFrame>,
    ) -> ReplaySource {
        let mut order: Vec<&osmag::Fingerprint> = fps.iter().collect();
        // Stable: untimed fingerprints keep document order after the timed ones.
        order.sort_by_key(|f| (f.time_start_ns.is_none(), f.time_start_ns.unwrap_or(0)));
        let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
        let mut t = 0u64;
        let mut scans = Vec::with_capacity(order.len());
        for (i, f) in order.iter().enumerate() {
            t = match f.time_start_ns {
                Some(ns) => u64::try_from(ns).unwrap_or(0),
                None if i == 0 => 0,
                None => t.saturating_add(period_ns),
            };
            let bss = f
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
            scans.push(Scan {
                boottime_ns: t,
                unix_ns: t,
                provenance: Provenance::Replay,
                bss,
                truth: Some(Truth {
                    xy: frame.map_or(f.xy, |fr| fr.to_local(f.lat, f.lon)),
                    level: f.level,
                }),
            });
        }
        ReplaySource::from_scans(scans, name)
    }

    /// Loads an osmAG file and replays its fingerprint nodes (see [`Self::from_fingerprints`]).
    pub fn from_map_file(
        path: &Path,
        period: Duration,
        frame: Option<&osmag::LocalFrame>,
    ) -> Result<ReplaySource, ScanError> {
        let name = path.display().to_string();
        let map = osmag::Map::from_file(path, &osmag::MapOptions::default()).map_err(|e| {
            ScanError::Replay {
                path: name.clone(),
                msg: e.to_string(),
            }
        })?;
        if map.fingerprints().is_empty() {
            return Err(ScanError::Replay {
                path: name,
                msg: "has no WiFi fingerprint nodes".into(),
            });
        }
        Ok(ReplaySource::from_fingerprints(
            map.fingerprints(),
            &name,
            period,
            frame,
        ))
    }

    /// Playback speed: 1 = original timing, 10 = ten times faster; 0 (or any value that is
    /// not a positive finite number) = as fast as possible.
    pub fn with_speed(mut self, speed: f64) -> ReplaySource {
        self.speed = if speed.is_finite() && speed > 0.0 {
            speed
        } else {
            0.0
        };
        self
    }

    /// Stamp each played scan with the current clocks instead of the recorded ones, so a
    /// consumer that compares scan times with "now" (the daemon's window) sees live data.
    pub fn with_restamp(mut self, restamp: bool) -> ReplaySource {
        self.restamp = restamp;
        self
    }

    /// Number of scans in the recording.
    pub fn len(&self) -> usize {
        self.scans.len()
    }

    /// Whether the recording has no scans.
    pub fn is_empty(&self) -> bool {
        self.scans.is_empty()
    }

    /// The scans, for callers that want them all at once (evaluation tools).
    pub fn scans(&self) -> &[Scan] {
        &self.scans
    }
}

impl ScanSource for ReplaySource {
    fn scan(&mut self) -> Result<Scan, ScanError> {
        let Some(scan) = self.scans.get(self.next) else {
            return Err(ScanError::Exhausted);
        };
        let offset = self.offsets_ns[self.next];
        let started = *self.started.get_or_insert_with(Instant::now);
        if self.speed > 0.0 {
            let due = Duration::try_from_secs_f64(offset as f64 / 1e9 / self.speed)
                .ok()
                .and_then(|d| started.checked_add(d))
                .ok_or_else(|| ScanError::Replay {
                    path: self.name.clone(),
                    msg: format!(
                        "scan {} is due too far in the future at speed {}",
                        self.next + 1,
                        self.speed
                    ),
                })?;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let mut s = scan.clone();
        self.next += 1;
        s.provenance = Provenance::Replay;
        if self.restamp {
            s.boottime_ns = clock::boottime_ns();
            s.unix_ns = clock::unix_ns();
        }
        Ok(s)
    }

    fn describe(&self) -> String {
        format!("replay {}", self.name)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use osmag::MacAddr;

    fn scan(boot_s: u64, n: u8) -> Scan {
        Scan {
            boottime_ns: boot_s * 1_000_000_000,
            unix_ns: 1_700_000_000_000_000_000 + boot_s * 1_000_000_000,
            provenance: Provenance::Triggered,
            bss: (0..n)
                .map(|i| Bss {
                    bssid: MacAddr([2, 0, 0, 0, 0, i]),
                    frequency_mhz: 2412 + 5 * u32::from(i),
                    signal_dbm: -40.0 - f64::from(i),
                    age_ms: 10,
                    last_seen_boottime_ns: Some(boot_s * 1_000_000_000 - 10_000_000),
                    ssid: Some(format!("ap{i}")),
                })
                .collect(),
            truth: None,
        }
    }

    #[test]
    fn jsonl_roundtrip_and_exhaustion() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rec.jsonl");
        let text: String = [scan(100, 2), scan(103, 3)]
            .iter()
            .map(|s| to_jsonl_line(s).unwrap() + "\n")
            .collect();
        std::fs::write(&p, format!("{text}\n")).unwrap();
        let mut r = ReplaySource::from_jsonl(&p).unwrap().with_speed(0.0);
        assert_eq!(r.len(), 2);
        let a = r.scan().unwrap();
        assert_eq!(a.bss, scan(100, 2).bss);
        assert_eq!(a.provenance, Provenance::Replay);
        assert_eq!(a.boottime_ns, 100_000_000_000);
        assert_eq!(r.scan().unwrap().bss.len(), 3);
        assert!(matches!(r.scan(), Err(ScanError::Exhausted)));
        assert!(r.describe().contains("rec.jsonl"));
    }

    #[test]
    fn bad_line_is_named() {
        let good = to_jsonl_line(&scan(1, 1)).unwrap();
        let text = format!("{good}\n{{\"boottime_ns\": \"x\"}}\n");
        match parse_jsonl(&text, "f.jsonl") {
            Err(ScanError::Replay { path, msg }) => {
                assert_eq!(path, "f.jsonl");
                assert!(msg.starts_with("line 2:"), "{msg}");
            }
            other => panic!("{other:?}"),
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("empty.jsonl");
        std::fs::write(&p, "\n\n").unwrap();
        assert!(matches!(
            ReplaySource::from_jsonl(&p),
            Err(ScanError::Replay { msg, .. }) if msg.contains("no scans")
        ));
        assert!(matches!(
            ReplaySource::from_jsonl(&dir.path().join("missing")),
            Err(ScanError::Replay { msg, .. }) if msg.starts_with("cannot read")
        ));
    }

    #[test]
    fn original_timing_is_scaled() {
        // Recorded 0 s, 0.2 s, 0.4 s apart; at speed 2 playback takes ≥ 0.2 s in total.
        let scans = vec![
            Scan {
                boottime_ns: 0,
                ..scan(1, 1)
            },
            Scan {
                boottime_ns: 200_000_000,
                ..scan(1, 1)
            },
            Scan {
                boottime_ns: 400_000_000,
                ..scan(1, 1)
            },
        ];
        let mut r = ReplaySource::from_scans(scans.clone(), "t").with_speed(2.0);
        let t0 = Instant::now();
        for _ in 0..3 {
            r.scan().unwrap();
        }
        assert!(t0.elapsed() >= Duration::from_millis(200));
        // Backwards boottime (a reboot between recordings) does not stall or go negative.
        let mut back = scans;
        back[2].boottime_ns = 1;
        let r = ReplaySource::from_scans(back, "t");
        assert_eq!(r.offsets_ns, vec![0, 200_000_000, 200_000_000]);
    }

    #[test]
    fn fingerprints_replay_in_time_order_with_truth() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fingerprints.osm");
        let mut r = ReplaySource::from_map_file(&p, Duration::from_secs(1), None)
            .unwrap()
            .with_speed(0.0);
        assert_eq!(r.len(), 2);
        let first = r.scan().unwrap();
        // Node -11 has the earlier time_start_ns, so it plays first.
        assert_eq!(first.bss.len(), 1);
        assert_eq!(first.bss[0].signal_dbm, -60.0);
        assert_eq!(first.unix_ns, 1_751_365_118_466_439_936);
        let second = r.scan().unwrap();
        assert_eq!(second.bss.len(), 2);
        assert_eq!(second.bss[0].frequency_mhz, 5180);
        assert_eq!(second.bss[1].frequency_mhz, 0, "no Freq tag = unknown");
        assert_eq!(second.bss[1].bssid, "a0:44:5c:9b:e4:d0".parse().unwrap());
        let t1 = first.truth.unwrap();
        let t2 = second.truth.unwrap();
        assert_eq!((t1.level, t2.level), (1, 1));
        // -11 lies north-east of -10 by ~5.5 m north and ~4.8 m east.
        assert!((t1.xy[1] - t2.xy[1] - 5.56).abs() < 0.2, "{t1:?} {t2:?}");
        assert!((t1.xy[0] - t2.xy[0] - 4.77).abs() < 0.2, "{t1:?} {t2:?}");
        assert_eq!(r.offsets_ns, vec![0, 2_000_000_000]);
        assert!(matches!(r.scan(), Err(ScanError::Exhausted)));
        // A map without fingerprints is refused by name.
        let dir = tempfile::tempdir().unwrap();
        let q = dir.path().join("nofp.osm");
        let xml = std::fs::read_to_string(&p)
            .unwrap()
            .replace("fingerprint", "nothing");
        std::fs::write(&q, xml).unwrap();
        assert!(matches!(
            ReplaySource::from_map_file(&q, Duration::from_secs(1), None),
            Err(ScanError::Replay { msg, .. }) if msg.contains("no WiFi fingerprint")
        ));
    }

    #[test]
    fn absurd_speed_is_an_error_not_a_panic() {
        let scans = vec![scan(1, 1), scan(1_000_000, 1)];
        let mut r = ReplaySource::from_scans(scans, "t").with_speed(1e-300);
        r.scan().unwrap();
        assert!(matches!(r.scan(), Err(ScanError::Replay { msg, .. }) if msg.contains("speed")));
    }

    #[test]
    fn restamp_uses_live_clocks() {
        let mut r = ReplaySource::from_scans(vec![scan(5, 1)], "t")
            .with_speed(f64::NAN)
            .with_restamp(true);
        let before = clock::boottime_ns();
        let s = r.scan().unwrap();
        assert!(s.boottime_ns >= before);
        assert!(s.unix_ns > 1_700_000_000_000_000_000);
    }
}
