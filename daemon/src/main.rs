//! `wifiloc`: WiFi global localization on osmAG maps — the daemon and its command-line tools.

use clap::{Parser, Subcommand};

mod cmd;

/// WiFi-based global localization for indoor robots on osmAG maps.
#[derive(Debug, Parser)]
#[command(name = "wifiloc", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the localization service: scan, solve each window, publish over iceoryx2.
    Daemon(cmd::daemon::DaemonArgs),
    /// Ask a running daemon for its status, last fix, APs heard, or a map reload.
    Status(cmd::status::StatusArgs),
    /// Run the daemon on a built-in building with a simulated robot (no hardware needed).
    Demo(cmd::demo::DemoArgs),
    /// Inspect an osmAG map.
    #[command(subcommand)]
    Map(cmd::map::MapCommand),
    /// Evaluate localization methods on test fingerprints with known positions.
    Eval(cmd::eval::EvalArgs),
    /// Locate the robot from a recorded scan window (or each fingerprint node of an osmAG file).
    Locate(cmd::locate::LocateArgs),
    /// Draw a floor plan with walls, doors, APs and fixes (or an error CDF) as SVG.
    Plot(cmd::plot::PlotArgs),
    /// Scan for WiFi access points over nl80211 (one line per BSS, or JSON lines).
    Scan(cmd::scan::ScanArgs),
    /// Record scans to a JSON-lines file for later replay.
    Record(cmd::record::RecordArgs),
    /// Subscribe to the pose service and print fixes (JSON lines with --json).
    Watch(cmd::watch::WatchArgs),
    /// Fit the signal model (RSSI0, n, wall and floor loss) from a survey's learn APs.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Place every AP heard in a survey and write them into the map.
    MapAps(cmd::map_aps::MapApsArgs),
    /// Simulate a survey over a map (robot tour + RSSI), written like the real dataset.
    Simulate(cmd::simulate::SimulateArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Daemon(_) | Command::Demo(_)) {
        cmd::init_logging(); // the daemon and the demo set up their own logging
    }
    let result = match cli.command {
        Command::Daemon(a) => cmd::daemon::run(a),
        Command::Status(a) => cmd::status::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Map(c) => cmd::map::run(c),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Locate(a) => cmd::locate::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Scan(a) => cmd::scan::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Watch(a) => cmd::watch::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::MapAps(a) => cmd::map_aps::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("wifiloc: error: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}
