//! `wifiloc scan`: one-shot nl80211 scans, like `iw dev IF scan` but one line per BSS.
//!
//! `--json` prints JSON lines, one object per BSS (a scan with no BSS prints nothing; a summary
//! per scan goes to stderr). Fields, in this order: `scan` (1-based scan number), `provenance`
//! ("triggered" | "foreign"), `boottime_ns`, `unix_ns` (scan completion), then the BSS:
//! `bssid` ("02:00:00:00:01:00", lower case), `frequency_mhz`, `signal_dbm`, `age_ms`,
//! and, when known, `last_seen_boottime_ns` and `ssid`.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use scanner::{Bss, Nl80211Source, Provenance, Scan, ScanOptions, ScanSource};
use serde::Serialize;

/// Arguments of `wifiloc scan`.
#[derive(Debug, clap::Args)]
pub struct ScanArgs {
    /// Wireless interface to scan on (e.g. wlan0).
    #[arg(long, short = 'i')]
    pub interface: String,
    /// Print JSON lines (one object per BSS) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Number of scans to run back to back.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub count: u32,
    /// Scan only these channels, MHz, comma-separated (e.g. 2412,2437,5180): much faster.
    #[arg(long, value_delimiter = ',')]
    pub freq: Vec<u32>,
    /// Passive scan: listen for beacons, send no probe requests.
    #[arg(long)]
    pub passive: bool,
    /// Keep the kernel's cached entries (do not ask for NL80211_SCAN_FLAG_FLUSH).
    #[arg(long)]
    pub no_flush: bool,
    /// Give up on one scan after this many seconds.
    #[arg(long, default_value_t = 15.0)]
    pub timeout: f64,
}

impl ScanArgs {
    /// The scanner options these flags ask for.
    pub fn options(&self) -> anyhow::Result<ScanOptions> {
        let timeout = positive_secs("--timeout", self.timeout)?;
        Ok(ScanOptions {
            frequencies_mhz: self.freq.clone(),
            passive: self.passive,
            flush: !self.no_flush,
            timeout,
        })
    }
}

/// Parses a positive duration in seconds, refusing 0, negatives, NaN and overflow.
pub fn positive_secs(flag: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| anyhow::anyhow!("{flag} must be a positive number of seconds, got {v}"))
}

/// One `--json` output line.
#[derive(Serialize)]
struct BssLine<'a> {
    scan: u32,
    provenance: Provenance,
    boottime_ns: u64,
    unix_ns: u64,
    #[serde(flatten)]
    bss: &'a Bss,
}

/// Makes an SSID safe for one line of terminal output.
fn printable_ssid(ssid: Option<&str>) -> String {
    match ssid {
        None => "(hidden)".to_string(),
        Some(s) => s.chars().flat_map(char::escape_default).collect(),
    }
}

/// Formats one BSS as a text line: BSSID, MHz, dBm, age, SSID.
pub fn text_line(b: &Bss) -> String {
    format!(
        "{}  {:>5} MHz  {:>7.2} dBm  {:>6} ms  {}",
        b.bssid,
        b.frequency_mhz,
        b.signal_dbm,
        b.age_ms,
        printable_ssid(b.ssid.as_deref())
    )
}

fn print_scan(n: u32, scan: &Scan, json: bool, out: &mut impl Write) -> anyhow::Result<()> {
    let mut bss: Vec<&Bss> = scan.bss.iter().collect();
    bss.sort_by(|a, b| {
        b.signal_dbm
            .total_cmp(&a.signal_dbm)
            .then(a.bssid.cmp(&b.bssid))
    });
    for b in bss {
        if json {
            let line = BssLine {
                scan: n,
                provenance: scan.provenance,
                boottime_ns: scan.boottime_ns,
                unix_ns: scan.unix_ns,
                bss: b,
            };
            writeln!(out, "{}", serde_json::to_string(&line)?)?;
        } else {
            writeln!(out, "{}", text_line(b))?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Runs `wifiloc scan`.
pub fn run(args: ScanArgs) -> anyhow::Result<ExitCode> {
    let opts = args.options()?;
    let iface = args.interface.clone();
    let mut src = Nl80211Source::open(&iface, opts).with_context(|| format!("scan on {iface}"))?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for n in 1..=args.count {
        let t0 = Instant::now();
        let scan = src.scan().with_context(|| format!("scan on {iface}"))?;
        let provenance = match scan.provenance {
            Provenance::Triggered => "triggered",
            Provenance::Foreign => "foreign",
            Provenance::Replay => "replay",
            Provenance::Simulated => "simulated",
        };
        eprintln!(
            "scan {n} on {iface}: {} BSS ({provenance}) in {} ms",
            scan.bss.len(),
            t0.elapsed().as_millis()
        );
        if !args.json && args.count > 1 {
            writeln!(out, "# scan {n}")?;
        }
        print_scan(n, &scan, args.json, &mut out)?;
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use osmag::MacAddr;

    fn scan() -> Scan {
        let mk = |last: u8, dbm: f64, ssid: Option<&str>| Bss {
            bssid: MacAddr([2, 0, 0, 0, last, 0]),
            frequency_mhz: 2412,
            signal_dbm: dbm,
            age_ms: 5,
            last_seen_boottime_ns: None,
            ssid: ssid.map(str::to_string),
        };
        Scan {
            boottime_ns: 7,
            unix_ns: 8,
            provenance: Provenance::Triggered,
            bss: vec![mk(1, -50.0, Some("a\nb")), mk(2, -30.0, None)],
            truth: None,
        }
    }

    #[test]
    fn json_lines_are_stable() {
        let mut buf = Vec::new();
        print_scan(1, &scan(), true, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(
            lines[0],
            r#"{"scan":1,"provenance":"triggered","boottime_ns":7,"unix_ns":8,"bssid":"02:00:00:00:02:00","frequency_mhz":2412,"signal_dbm":-30.0,"age_ms":5}"#
        );
        assert!(lines[1].ends_with(r#""ssid":"a\nb"}"#), "{}", lines[1]);
    }

    #[test]
    fn text_lines_are_one_line_each() {
        let mut buf = Vec::new();
        print_scan(1, &scan(), false, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text.lines().count(), 2);
        assert!(text.starts_with("02:00:00:00:02:00   2412 MHz   -30.00 dBm       5 ms  (hidden)"));
        assert!(text.contains("a\\nb"));
    }
}
