//! `wifiloc demo`: the daemon on a built-in building with a simulated robot.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use wifiloc::demo::{DemoOptions, default_demo_socket, run_demo};

/// Flags of `wifiloc demo` (none are needed).
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Stop after this many seconds.
    #[arg(long, value_name = "SECS")]
    pub duration: Option<f64>,
    /// Stop after this many published fixes (or no-fixes).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// iceoryx2 service to publish on.
    #[arg(long, value_name = "NAME", default_value = wifiloc::config::DEFAULT_SERVICE)]
    pub service: String,
    /// Status socket (default: $XDG_RUNTIME_DIR/wifiloc-demo.sock or /tmp/wifiloc-demo-UID.sock).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// No status socket.
    #[arg(long, conflicts_with = "socket")]
    pub no_socket: bool,
    /// Seed of the simulated walk.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulate as fast as possible instead of one scan per second.
    #[arg(long)]
    pub fast: bool,
    /// One JSON object per fix instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: DemoArgs) -> anyhow::Result<ExitCode> {
    wifiloc::logging::init(wifiloc::config::LogFormat::Human);
    let duration = match a.duration {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--duration {s}: expected a positive number of seconds"),
        None => None,
    };
    let opts = DemoOptions {
        duration,
        count: a.count,
        service: a.service,
        socket: if a.no_socket {
            None
        } else {
            Some(a.socket.unwrap_or_else(default_demo_socket))
        },
        seed: a.seed,
        fast: a.fast,
        json: a.json,
    };
    let mut out = std::io::stdout().lock();
    run_demo(&opts, &mut out)?;
    Ok(ExitCode::SUCCESS)
}
