//! `wifiloc record`: scan repeatedly and save the scans as JSON lines (one `scanner::Scan`
//! per line), the format `scanner::ReplaySource::from_jsonl` plays back.
//!
//! The file appears only when recording ends (temp file + rename), so a crash or a fatal error
//! never leaves a half-written recording behind.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Context;
use scanner::{Nl80211Source, ScanError, ScanOptions, ScanSource};

/// Arguments of `wifiloc record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Wireless interface to scan on (e.g. wlan0).
    #[arg(long, short = 'i')]
    pub interface: String,
    /// Output file (JSON lines); written atomically when recording ends.
    #[arg(long, short = 'o')]
    pub out: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C / SIGTERM).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Scan only these channels, MHz, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub freq: Vec<u32>,
    /// Passive scans.
    #[arg(long)]
    pub passive: bool,
    /// Give up on one scan after this many seconds.
    #[arg(long, default_value_t = 15.0)]
    pub timeout: f64,
}

/// Errors after which more scanning cannot help.
fn is_fatal(e: &ScanError) -> bool {
    matches!(
        e,
        ScanError::NoNl80211
            | ScanError::NoSuchInterface(_)
            | ScanError::NotWireless(_)
            | ScanError::InterfaceDown(_)
            | ScanError::Io(_)
    )
}

/// The temp file next to `out` (same directory, so the final rename is atomic).
fn temp_path(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    out.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Records from `src` into `out` until `deadline` or `stop`; returns the number of scans.
pub fn record(
    src: &mut dyn ScanSource,
    out: &Path,
    deadline: Option<Instant>,
    stop: &AtomicBool,
) -> anyhow::Result<usize> {
    let tmp = temp_path(out);
    let result = (|| -> anyhow::Result<usize> {
        let f = File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut w = BufWriter::new(f);
        let mut n = 0usize;
        while !stop.load(Ordering::Relaxed) && deadline.is_none_or(|d| Instant::now() < d) {
            match src.scan() {
                Ok(scan) => {
                    let line = serde_json::to_string(&scan)?;
                    writeln!(w, "{line}").with_context(|| format!("writing {}", tmp.display()))?;
                    n += 1;
                    eprintln!("recorded scan {n}: {} BSS", scan.bss.len());
                }
                Err(ScanError::Exhausted) => break,
                Err(e) if is_fatal(&e) => {
                    return Err(
                        anyhow::Error::new(e).context(format!("record on {}", src.describe()))
                    );
                }
                Err(e) => tracing::warn!("{}: scan failed, continuing: {e}", src.describe()),
            }
        }
        if n == 0 {
            anyhow::bail!("no scans recorded; {} not written", out.display());
        }
        let f = w
            .into_inner()
            .map_err(|e| anyhow::anyhow!("writing {}: {}", tmp.display(), e.error()))?;
        f.sync_all()
            .with_context(|| format!("syncing {}", tmp.display()))?;
        std::fs::rename(&tmp, out)
            .with_context(|| format!("renaming {} to {}", tmp.display(), out.display()))?;
        Ok(n)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Runs `wifiloc record`.
pub fn run(args: RecordArgs) -> anyhow::Result<ExitCode> {
    let timeout = super::scan::positive_secs("--timeout", args.timeout)?;
    let deadline = match args.seconds {
        None => None,
        Some(s) => {
            let d = super::scan::positive_secs("--seconds", s)?;
            Some(
                Instant::now()
                    .checked_add(d)
                    .ok_or_else(|| anyhow::anyhow!("--seconds {s} is too far in the future"))?,
            )
        }
    };
    let opts = ScanOptions {
        frequencies_mhz: args.freq.clone(),
        passive: args.passive,
        flush: true,
        timeout,
    };
    let iface = &args.interface;
    let mut src = Nl80211Source::open(iface, opts).with_context(|| format!("record on {iface}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // First signal: finish the current scan and write the file; a second one exits at once
        // (the temp file is left behind, the output file is never half-written).
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    let n = record(&mut src, &args.out, deadline, &stop)?;
    eprintln!("wrote {n} scans to {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use scanner::{Provenance, ReplaySource, Scan};

    fn scans(n: usize) -> Vec<Scan> {
        (0..n)
            .map(|i| Scan {
                boottime_ns: i as u64 * 1_000_000_000,
                unix_ns: 0,
                provenance: Provenance::Triggered,
                bss: Vec::new(),
                truth: None,
            })
            .collect()
    }

    #[test]
    fn records_then_replays() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("r.jsonl");
        let mut src = ReplaySource::from_scans(scans(3), "t").with_speed(0.0);
        let n = record(&mut src, &out, None, &AtomicBool::new(false)).unwrap();
        assert_eq!(n, 3);
        let back = ReplaySource::from_jsonl(&out).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back.scans()[2].boottime_ns, 2_000_000_000);
        // Only the output remains, no temp file.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn nothing_recorded_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("r.jsonl");
        let mut src = ReplaySource::from_scans(scans(3), "t").with_speed(0.0);
        let err = record(&mut src, &out, None, &AtomicBool::new(true)).unwrap_err();
        assert!(err.to_string().contains("no scans recorded"));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
