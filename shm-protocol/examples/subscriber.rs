//! Minimal wifiloc pose subscriber: blocks on the event service until a new fix arrives and
//! prints it. Start it before or after the daemon; a late start still gets the last fix at once.
//!
//! ```text
//! cargo run -p shm-protocol --example subscriber -- [SERVICE] [--count N] [--json]
//! ```

use std::process::ExitCode;

use shm_protocol::iceoryx2::prelude::{LogLevel, SignalHandlingMode, set_log_level_from_env_or};
use shm_protocol::{
    Connect, FixStatus, GroupSharing, POSE_SERVICE_NAME, PoseSubscriber, WaitOutcome, create_node,
};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("subscriber: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut service = POSE_SERVICE_NAME.to_owned();
    let mut count: Option<u64> = None;
    let mut json = false;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--count" => count = Some(args.next().ok_or("--count needs a number")?.parse()?),
            "--json" => json = true,
            s if !s.starts_with('-') => service = s.to_owned(),
            other => return Err(format!("unknown argument {other:?}").into()),
        }
    }

    // Quiet iceoryx2's own logger unless IOX2_LOG_LEVEL asks for more.
    set_log_level_from_env_or(LogLevel::Error);
    // iceoryx2 catches SIGINT/SIGTERM so `wait` returns `Interrupted` on Ctrl-C.
    let node = create_node(
        "wifiloc-example-subscriber",
        SignalHandlingMode::HandleTerminationRequests,
    )?;
    // only the daemon creates the service: wait for it (Ctrl-C ends the wait)
    let sub = match PoseSubscriber::wait_for_daemon(&node, &service, GroupSharing::Auto, None)? {
        Connect::Connected(sub) => *sub,
        Connect::Timeout | Connect::Interrupted => return Ok(()),
    };
    eprintln!("subscribed to {service:?}, waiting for fixes (Ctrl-C to stop)");

    let mut received = 0u64;
    loop {
        while let Some(fix) = sub.recv()? {
            if json {
                println!("{}", serde_json::to_string(&fix.summary())?);
            } else {
                match fix.status() {
                    Ok(FixStatus::NoFix) => {
                        println!("#{} no fix ({})", fix.seq, fix.summary().reason)
                    }
                    _ => println!(
                        "#{} {} lat {:.7} lon {:.7} level {} area {:?} ±{:.1} m ({} APs, rms {:.1} dB)",
                        fix.seq,
                        fix.summary().status,
                        fix.lat_deg,
                        fix.lon_deg,
                        fix.level,
                        fix.area_name_lossy(),
                        (fix.cov_xx + fix.cov_yy).max(0.0).sqrt(),
                        fix.aps_used,
                        fix.residual_rms_db,
                    ),
                }
            }
            received += 1;
            if count.is_some_and(|n| received >= n) {
                return Ok(());
            }
        }
        match sub.wait(None)? {
            WaitOutcome::Ready | WaitOutcome::Timeout => {}
            WaitOutcome::PublisherGone => {
                eprintln!("publisher went away; waiting for it to return")
            }
            WaitOutcome::Interrupted => return Ok(()),
        }
    }
}
