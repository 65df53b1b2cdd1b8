//! One module per subcommand; each exposes its clap args and a `run` function.

pub mod calibrate;
pub mod daemon;
pub mod demo;
pub mod eval;
pub mod locate;
pub mod map;
pub mod map_aps;
pub mod plot;
pub mod record;
pub mod scan;
pub mod simulate;
pub mod status;
pub mod watch;

/// Human-readable logs on stderr for the CLI tools (the daemon sets up its own); colour only on
/// a terminal, so logs captured by scripts and CI stay plain text.
pub fn init_logging() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_env("WIFILOC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}
