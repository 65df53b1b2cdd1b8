//! Log output for the daemon: journald under systemd, readable lines on a terminal, JSON lines
//! when asked. Levels follow iceoryx2's rule: INFO/WARN/ERROR tell an operator what the daemon
//! does and why it is degraded; DEBUG/TRACE are for developers. `WIFILOC_LOG` (an EnvFilter
//! directive such as `debug` or `wifiloc=trace`) overrides the default `info`.

use std::io::IsTerminal;
use std::os::unix::fs::MetadataExt;

use tracing_subscriber::EnvFilter;
use tracing_subscriber::prelude::*;

use crate::config::LogFormat;

/// Whether stderr is connected to the journal (systemd sets JOURNAL_STREAM to its dev:inode).
pub fn stderr_is_journal() -> bool {
    let Ok(v) = std::env::var("JOURNAL_STREAM") else {
        return false;
    };
    let Some((dev, ino)) = v.split_once(':') else {
        return false;
    };
    let Ok(meta) = std::fs::metadata("/proc/self/fd/2") else {
        return false;
    };
    dev.parse::<u64>().ok() == Some(meta.dev()) && ino.parse::<u64>().ok() == Some(meta.ino())
}

/// The format `auto` resolves to here and now.
pub fn resolve(format: LogFormat) -> LogFormat {
    match format {
        LogFormat::Auto if stderr_is_journal() => LogFormat::Journald,
        LogFormat::Auto => LogFormat::Human,
        f => f,
    }
}

fn filter() -> EnvFilter {
    EnvFilter::try_from_env("WIFILOC_LOG").unwrap_or_else(|_| EnvFilter::new("info"))
}

/// Installs the global subscriber; returns the format used (journald falls back to human
/// when the journal socket is unreachable, and says so).
pub fn init(format: LogFormat) -> LogFormat {
    let resolved = resolve(format);
    let registry = tracing_subscriber::registry().with(filter());
    let result = match resolved {
        LogFormat::Journald => match tracing_journald::layer() {
            Ok(layer) => registry
                .with(layer.with_syslog_identifier("wifiloc".into()))
                .try_init(),
            Err(e) => {
                let r = registry
                    .with(
                        tracing_subscriber::fmt::layer()
                            .with_writer(std::io::stderr)
                            .with_ansi(false),
                    )
                    .try_init();
                tracing::warn!("journald is not reachable ({e}); logging to stderr instead");
                return if r.is_ok() {
                    LogFormat::Human
                } else {
                    resolved
                };
            }
        },
        LogFormat::Json => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .json()
                    .with_writer(std::io::stderr),
            )
            .try_init(),
        LogFormat::Human | LogFormat::Auto => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .with_writer(std::io::stderr)
                    .with_ansi(std::io::stderr().is_terminal()),
            )
            .try_init(),
    };
    let _ = result;
    resolved
}
