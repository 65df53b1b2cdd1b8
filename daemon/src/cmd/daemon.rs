//! `wifiloc daemon`: the long-running service (scan → window → solve → publish).

use std::path::PathBuf;
use std::process::ExitCode;

use wifiloc::config::{Config, ConfigError, RawConfig};

/// Flags of `wifiloc daemon`; every config-file key has a flag of the same name.
#[derive(Debug, clap::Args)]
pub struct DaemonArgs {
    /// Config file (TOML). Default /etc/wifiloc/wifiloc.toml, used only if it exists.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Settings that override the config file.
    #[command(flatten)]
    pub settings: RawConfig,
}

pub fn run(a: DaemonArgs) -> anyhow::Result<ExitCode> {
    let config = match Config::load(a.config.as_deref(), a.settings) {
        Ok(c) => c,
        Err(e) => {
            // One clear message per problem, nothing started.
            match &e {
                ConfigError::Invalid(problems) => {
                    eprintln!("wifiloc daemon: invalid configuration:");
                    for p in problems {
                        eprintln!("  - {p}");
                    }
                }
                other => eprintln!("wifiloc daemon: {other}"),
            }
            return Ok(ExitCode::from(2));
        }
    };
    wifiloc::logging::init(config.log_format);
    for w in &config.warnings {
        tracing::warn!("{w}");
    }
    let parts = wifiloc::sources::standard_parts(config, None, true, true);
    let (handle, rx) = wifiloc::daemon::control_channel();
    match wifiloc::daemon::run(parts, handle, rx) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            // One message, wherever the log goes (stderr or the journal).
            tracing::error!("{e}");
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&format!("failed: {e}"))]);
            Ok(ExitCode::from(1))
        }
    }
}
