//! `wifiloc status`: the status socket's client.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use wifiloc::control::Client;
use wifiloc::proto::Command;
use wifiloc::report::{ApInfo, StatusInfo};

/// What to ask the daemon.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Query {
    /// State, counters, last fix and error, window, map.
    Status,
    /// The last fix.
    Pose,
    /// APs heard in the last window.
    Aps,
    /// Make the daemon re-read its map.
    Reload,
}

/// Flags of `wifiloc status`.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// What to ask (default: status).
    #[arg(value_enum, default_value = "status")]
    pub query: Query,
    /// The daemon's status socket.
    #[arg(long, value_name = "PATH", default_value = wifiloc::config::DEFAULT_SOCKET)]
    pub socket: PathBuf,
    /// Print the daemon's JSON answer as is.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: StatusArgs) -> anyhow::Result<ExitCode> {
    let mut c = Client::connect(&a.socket, Duration::from_secs(65))?;
    let cmd = match a.query {
        Query::Status => Command::Status,
        Query::Pose => Command::Pose,
        Query::Aps => Command::Aps,
        Query::Reload => Command::Reload,
    };
    let reply = c.request(cmd)?;
    if !reply.ok {
        let e = reply
            .error
            .map(|e| format!("{} ({:?})", e.message, e.code))
            .unwrap_or_else(|| "unknown error".into());
        if a.json {
            println!("{}", serde_json::json!({"ok": false, "error": e}));
        }
        eprintln!("wifiloc status: the daemon answered: {e}");
        return Ok(ExitCode::from(1));
    }
    let result = reply.result.unwrap_or_default();
    if a.json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(ExitCode::SUCCESS);
    }
    match a.query {
        Query::Status => {
            let s: StatusInfo = serde_json::from_value(result)?;
            print_status(&s, &c.greeting.wifiloc);
        }
        Query::Pose => {
            let r: wifiloc::report::FixReport = serde_json::from_value(result)?;
            println!("{}", wifiloc::daemon::describe(&r));
        }
        Query::Aps => {
            let aps: Vec<ApInfo> = serde_json::from_value(result)?;
            println!(
                "{:<17}  {:>5}  {:>6}  {:>3}  map AP",
                "BSSID", "MHz", "dBm", "n"
            );
            for ap in aps {
                let m = ap
                    .map_ap
                    .map(|m| {
                        format!(
                            "{} (node {}, level {})",
                            m.name.unwrap_or_default(),
                            m.node_id,
                            m.level
                        )
                    })
                    .unwrap_or_else(|| "-".into());
                println!(
                    "{:<17}  {:>5}  {:>6.1}  {:>3}  {m}",
                    ap.bssid,
                    ap.freq_mhz.map_or("-".into(), |f| f.to_string()),
                    ap.rssi_dbm,
                    ap.count
                );
            }
        }
        Query::Reload => println!("map reloaded: {result}"),
    }
    Ok(ExitCode::SUCCESS)
}

fn print_status(s: &StatusInfo, version: &str) {
    println!("wifiloc {version}: {}", s.state.as_str());
    println!("  uptime     {:.0} s", s.uptime_s);
    println!("  source     {}", s.source);
    println!(
        "  scans      {} ok, {} failed ({} in a row), {} overwritten",
        s.scans, s.scan_failures, s.consecutive_failures, s.scans_overwritten
    );
    println!(
        "  published  {} fixes, {} no-fixes on {}",
        s.fixes, s.no_fixes, s.service
    );
    println!("  window     {:.1} s, method {}", s.window_s, s.method);
    println!(
        "  map        {} ({} APs, {} BSSIDs, levels {:?}, sha256 {}…, {} reloads, {} rejected)",
        s.map.path,
        s.map.aps,
        s.map.bssids,
        s.map.levels,
        s.map.hash.get(..12).unwrap_or(&s.map.hash),
        s.map.reloads,
        s.map.reload_failures
    );
    if let Some(c) = &s.channels {
        println!("  channels   {}", c.describe());
        let mean = |m: Option<f64>| m.map_or("-".to_string(), |v| format!("{v:.2} s"));
        println!(
            "  scan time  {} channel-limited scans (mean {}), {} full scans (mean {})",
            c.limited_scans,
            mean(c.mean_limited_scan_s),
            c.full_scans,
            mean(c.mean_full_scan_s)
        );
    }
    if let Some(f) = &s.last_fix {
        println!("  last fix   {}", wifiloc::daemon::describe(f));
    }
    if let Some(e) = &s.last_error {
        println!("  last error {} ({:.0} s ago)", e.message, e.age_s);
    }
    println!("  clients    {}", s.clients);
}
