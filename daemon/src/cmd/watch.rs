//! `wifiloc watch`: subscribe to the daemon's pose service and print every fix (think
//! `gpspipe -w`). Works before the daemon starts (waits for it) and after (gets the last fix at
//! once from the service history).

use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use shm_protocol::iceoryx2::prelude::{LogLevel, SignalHandlingMode, set_log_level_from_env_or};
use shm_protocol::{
    Connect, GroupSharing, POSE_SERVICE_NAME, PoseFix, PoseSubscriber, WaitOutcome,
    create_node_with,
};

/// Arguments of `wifiloc watch`.
#[derive(Debug, clap::Args)]
pub struct WatchArgs {
    /// iceoryx2 pose service to subscribe to (the daemon's `--service`).
    #[arg(long, default_value = POSE_SERVICE_NAME)]
    service: String,
    /// Exit after this many messages (fixes and no-fix reports); default: run until Ctrl-C.
    #[arg(long, short = 'n', value_parser = clap::value_parser!(u64).range(1..))]
    count: Option<u64>,
    /// Print one JSON object per line (fields: seq, status, reason, lat, lon, level, area, ...).
    #[arg(long)]
    json: bool,
    /// Give up with exit code 2 if no message arrives for this many seconds.
    #[arg(long, value_name = "SECONDS")]
    timeout: Option<f64>,
    /// Group to share this subscriber's iceoryx2 files with when the daemon runs as another
    /// user (group name, gid, `auto` = the setgid iceoryx2 root directory's group, or `off`).
    #[arg(long, value_name = "GROUP", default_value = "auto")]
    shm_group: String,
}

/// Runs the subscription loop until `--count`, `--timeout`, Ctrl-C/SIGTERM or a closed stdout.
pub fn run(args: WatchArgs) -> anyhow::Result<ExitCode> {
    let timeout = match args.timeout {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--timeout must be a positive number of seconds, got {s}"),
    };
    // iceoryx2 logs to stderr on its own; keep it quiet unless IOX2_LOG_LEVEL asks otherwise.
    set_log_level_from_env_or(LogLevel::Error);
    let sharing = GroupSharing::parse(&args.shm_group)
        .with_context(|| format!("--shm-group {:?}", args.shm_group))?;
    // iceoryx2's handler turns Ctrl-C / SIGTERM into WaitOutcome::Interrupted: a clean exit
    // that drops the subscriber and node, releasing their shared-memory resources.
    let node = create_node_with(
        &format!("wifiloc-watch-{}", std::process::id()),
        SignalHandlingMode::HandleTerminationRequests,
        shm_protocol::iceoryx2::config::Config::global_config(),
        sharing,
    )
    .context("cannot start the iceoryx2 node for `wifiloc watch`")?;
    // Only the daemon creates the pose service; until it has, wait for it (counted against
    // --timeout, interrupted by Ctrl-C).
    let started = std::time::Instant::now();
    let connect = |t: Option<Duration>| {
        PoseSubscriber::wait_for_daemon(&node, &args.service, sharing, t)
            .with_context(|| format!("cannot subscribe to pose service {:?}", args.service))
    };
    let mut said_waiting = false;
    let sub = match connect(Some(Duration::ZERO))? {
        Connect::Connected(sub) => *sub,
        Connect::Interrupted => return Ok(ExitCode::SUCCESS),
        Connect::Timeout => {
            said_waiting = true;
            eprintln!(
                "wifiloc watch: no daemon publishes on {:?} yet; waiting",
                args.service
            );
            match connect(timeout)? {
                Connect::Connected(sub) => *sub,
                Connect::Interrupted => return Ok(ExitCode::SUCCESS),
                Connect::Timeout => {
                    eprintln!(
                        "wifiloc watch: no fix on {:?} within {:.1} s (no daemon has created the service)",
                        args.service,
                        started.elapsed().as_secs_f64()
                    );
                    return Ok(ExitCode::from(2));
                }
            }
        }
    };
    if sub.publisher_count() == 0 && !said_waiting {
        eprintln!(
            "wifiloc watch: no daemon publishes on {:?} yet; waiting",
            args.service
        );
    }

    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut printed = 0u64;
    loop {
        while let Some(fix) = sub.recv()? {
            let line = if args.json {
                serde_json::to_string(&fix.summary())?
            } else {
                human_line(&fix)
            };
            if let Err(e) = writeln!(out, "{line}").and_then(|()| out.flush()) {
                if e.kind() == std::io::ErrorKind::BrokenPipe {
                    return Ok(ExitCode::SUCCESS);
                }
                return Err(e).context("cannot write to stdout");
            }
            printed += 1;
            if args.count.is_some_and(|n| printed >= n) {
                return Ok(ExitCode::SUCCESS);
            }
        }
        match sub.wait(timeout)? {
            WaitOutcome::Ready => {}
            WaitOutcome::Interrupted => return Ok(ExitCode::SUCCESS),
            WaitOutcome::PublisherGone => {
                eprintln!("wifiloc watch: the daemon stopped; waiting for it to come back");
            }
            WaitOutcome::Timeout => {
                eprintln!(
                    "wifiloc watch: no fix on {:?} within {:.1} s",
                    args.service,
                    timeout.map_or(0.0, |t| t.as_secs_f64())
                );
                return Ok(ExitCode::from(2));
            }
        }
    }
}

/// One readable line per message, e.g.
/// `#12 fix 31.1791234,121.5901234 level 2 "E1d-F2-03" ±2.1 m 7 APs rms 3.4 dB`.
fn human_line(fix: &PoseFix) -> String {
    let s = fix.summary();
    if !fix.has_position() {
        return format!("#{} {} ({})", s.seq, s.status, s.reason);
    }
    let sigma = (fix.cov_xx + fix.cov_yy).max(0.0).sqrt();
    let mut line = format!(
        "#{} {} {:.7},{:.7} level {} {:?} ±{:.1} m {} APs rms {:.1} dB",
        s.seq,
        s.status,
        fix.lat_deg,
        fix.lon_deg,
        fix.level,
        s.area,
        sigma,
        fix.aps_used,
        fix.residual_rms_db
    );
    if s.reason != "ok" {
        line.push_str(&format!(" ({})", s.reason));
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_protocol::{FixReason, FixStatus};

    #[test]
    fn human_line_for_fix_and_no_fix() {
        let f = PoseFix::no_fix(3, FixReason::TooFewAps);
        assert_eq!(human_line(&f), "#3 no_fix (too_few_aps)");
        let mut f = PoseFix::no_fix(4, FixReason::Ok);
        f.set_status(FixStatus::Degraded);
        f.set_reason(FixReason::HighResidual);
        f.lat_deg = 31.0;
        f.lon_deg = 121.5;
        f.level = 2;
        f.cov_xx = 3.0;
        f.cov_yy = 1.0;
        f.aps_used = 6;
        f.residual_rms_db = 4.3;
        f.set_area_name_truncated("Lab");
        assert_eq!(
            human_line(&f),
            "#4 degraded 31.0000000,121.5000000 level 2 \"Lab\" ±2.0 m 6 APs rms 4.3 dB (high_residual)"
        );
    }
}
