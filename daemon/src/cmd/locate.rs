//! `wifiloc locate`: one fix from a recorded scan window (JSON), or one fix per fingerprint node
//! of an osmAG file.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use locate::localize::{Fix, NoFix};
use locate::radiomap::pose_window;
use locate::window::{RawReading, Window, WindowOptions};
use scanner::Scan;

use super::eval::{Solver, SolverArgs, load_map};

/// `wifiloc locate` arguments.
#[derive(Debug, clap::Args)]
pub struct LocateArgs {
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Scan window: a JSON scan object, JSON lines of scans (`wifiloc record`), or an osmAG
    /// file whose fingerprint nodes are each located.
    #[arg(long)]
    pub scan: PathBuf,
    /// Print JSON (one object per fix) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// All scans of a recording as one window; ages are taken relative to the last scan.
pub fn window_of_scans(scans: &[Scan], opts: &WindowOptions) -> Window {
    let end = scans.iter().map(|s| s.boottime_ns).max().unwrap_or(0);
    Window::from_readings(
        scans.iter().flat_map(|s| {
            let behind_ms = (end.saturating_sub(s.boottime_ns) / 1_000_000) as u32;
            s.bss.iter().map(move |b| RawReading {
                bssid: b.bssid,
                freq_mhz: Some(b.frequency_mhz),
                rssi_dbm: b.signal_dbm,
                age_ms: b.age_ms.saturating_add(behind_ms),
            })
        }),
        opts,
    )
}

fn read_scans(path: &std::path::Path) -> anyhow::Result<Vec<Scan>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read scan file {}", path.display()))?;
    let trimmed = text.trim_start();
    if trimmed.starts_with('[') {
        return serde_json::from_str(&text)
            .with_context(|| format!("{}: expected a JSON array of scan objects", path.display()));
    }
    if let Ok(one) = serde_json::from_str::<Scan>(&text) {
        return Ok(vec![one]);
    }
    scanner::replay::parse_jsonl(&text, &path.display().to_string())
        .map_err(|e| anyhow::anyhow!("{e}"))
}

fn print_fix(label: &str, r: &Result<Fix, NoFix>, json: bool) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        let v = match r {
            Ok(f) => serde_json::json!({"query": label, "fix": f}),
            Err(e) => {
                serde_json::json!({"query": label, "no_fix": e.reason.to_string(), "counts": e.counts})
            }
        };
        writeln!(out, "{}", serde_json::to_string(&v)?)?;
        return Ok(());
    }
    match r {
        Ok(f) => {
            let (lat, lon) = f.lat_lon.unwrap_or((f64::NAN, f64::NAN));
            let sd = ((f.cov[0][0] + f.cov[1][1]) / 2.0).max(0.0).sqrt();
            writeln!(
                out,
                "{label}: level {} ({:.0}%), lat {lat:.8} lon {lon:.8} (x {:.2}, y {:.2} m) ±{sd:.1} m, area {}, {} APs, residual {:.1} dB, {} bogus readings rejected",
                f.level,
                100.0 * f.floor_confidence,
                f.xy[0],
                f.xy[1],
                f.area.as_deref().unwrap_or("-"),
                f.aps_used.len(),
                f.residual_db,
                f.counts.rejected.total()
            )?;
        }
        Err(e) => writeln!(out, "{label}: {e}")?,
    }
    Ok(())
}

/// Runs `wifiloc locate`.
pub fn run(a: LocateArgs) -> anyhow::Result<ExitCode> {
    let solver = Solver::load(&a.solver)?;
    let loc = solver.localizer();
    let wopts = WindowOptions::default();
    let is_osm = a
        .scan
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("osm"));
    let mut any_fix = false;
    if is_osm {
        let m = load_map(&a.scan)?;
        let q = locate::localize::survey_of(&m, solver.map.frame());
        if q.poses.is_empty() {
            anyhow::bail!(
                "{}: no fingerprint nodes (osmAG:node:type=fingerprint) to locate",
                a.scan.display()
            );
        }
        for p in &q.poses {
            let r = loc.solve(&pose_window(&p.readings, &wopts));
            any_fix |= r.is_ok();
            print_fix(&format!("node {}", p.id), &r, a.json)?;
        }
    } else {
        let scans = read_scans(&a.scan)?;
        if scans.is_empty() {
            anyhow::bail!("{}: no scans in the file", a.scan.display());
        }
        let r = loc.solve(&window_of_scans(&scans, &wopts));
        any_fix = r.is_ok();
        print_fix(&a.scan.display().to_string(), &r, a.json)?;
    }
    Ok(if any_fix {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}
