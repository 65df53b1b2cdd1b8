//! Publish → subscribe between real, separate processes over real iceoryx2 shared memory.
//!
//! `harness = false`: this binary is both the test driver and, when started with
//! `--child-publisher` / `--child-subscriber`, the peer processes it spawns. One test also runs
//! the shipped `examples/subscriber` binary (built on demand through `$CARGO`).
//! Every service name is unique per run; every child and the whole run have watchdogs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{CHILD_TIMEOUT, Proc, TestFn};

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use shm_protocol::iceoryx2::prelude::*;
use shm_protocol::{
    FixReason, FixStatus, FixSummary, PosePublisher, PoseSubscriber, ShmError, WaitOutcome,
    create_node, event_service_name, open_pose_service,
};

/// Path of the built `examples/subscriber`, resolved before the run watchdog starts (the build
/// may wait on cargo's lock for a while on a busy machine).
static EXAMPLE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

const RUN_TIMEOUT: Duration = Duration::from_secs(120);

/// A fix whose every field depends on `seq`, so the receiver can check the whole payload.
fn make_fix(seq: u64) -> shm_protocol::PoseFix {
    let mut f = shm_protocol::PoseFix::no_fix(seq, FixReason::Ok);
    f.set_status(if seq.is_multiple_of(2) {
        FixStatus::Degraded
    } else {
        FixStatus::Fix
    });
    f.set_reason(if seq.is_multiple_of(2) {
        FixReason::HighResidual
    } else {
        FixReason::Ok
    });
    f.stamp_boottime_ns = 1_000 + seq;
    f.stamp_monotonic_ns = 2_000 + seq;
    f.stamp_unix_ns = 1_700_000_000_000_000_000 + seq as i64;
    f.window_start_boottime_ns = 10 * seq;
    f.window_end_boottime_ns = 10 * seq + 4;
    f.window_scans = 4;
    f.x_m = 1.5 * seq as f64;
    f.y_m = -2.25 * seq as f64;
    f.z_m = 3.2;
    f.lat_deg = 31.179 + 1e-6 * seq as f64;
    f.lon_deg = 121.590 - 1e-6 * seq as f64;
    f.alt_m = 3.2;
    f.cov_xx = 4.0;
    f.cov_xy = 0.5;
    f.cov_yy = 9.0;
    f.cov_zz = 0.1;
    f.residual_rms_db = 3.75;
    f.map_hash = [seq as u8; 32];
    f.level = (seq % 3) as i32 - 1;
    f.level_confidence = 0.875;
    f.aps_used = 5 + seq as u32;
    f.aps_heard = 20;
    f.set_area_name(&format!("Room-{seq}-é")).unwrap();
    f
}

fn child_publisher(args: &[String]) -> ExitCode {
    let service = &args[0];
    let mode = args[1].as_str();
    let n: u64 = args[2].parse().unwrap();
    let node = create_node("wifiloc-test-publisher", SignalHandlingMode::Disabled).unwrap();
    let mut publisher = PosePublisher::new(&node, service).unwrap();
    // stdin EOF = the driver wants us gone
    let (eof_tx, eof_rx) = mpsc::channel::<()>();
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = std::io::stdin().read_to_end(&mut buf);
        let _ = eof_tx.send(());
    });
    let mut out = std::io::stdout();
    match mode {
        "latched" => {
            for seq in 1..=n {
                publisher.publish(&make_fix(seq)).unwrap();
            }
        }
        "stream" => {
            let t0 = Instant::now();
            while publisher.subscriber_count() == 0 {
                assert!(t0.elapsed() < CHILD_TIMEOUT, "no subscriber connected");
                std::thread::sleep(Duration::from_millis(10));
            }
            for seq in 1..=n {
                publisher.publish(&make_fix(seq)).unwrap();
                std::thread::sleep(Duration::from_millis(30));
            }
        }
        other => panic!("unknown publisher mode {other}"),
    }
    writeln!(out, "READY").unwrap();
    out.flush().unwrap();
    loop {
        publisher.maintain().unwrap();
        match eof_rx.recv_timeout(Duration::from_millis(20)) {
            Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
    }
    drop(publisher);
    ExitCode::SUCCESS
}

fn child_subscriber(args: &[String]) -> ExitCode {
    let service = &args[0];
    let count: u64 = args[1].parse().unwrap();
    let until_gone = args.get(2).is_some_and(|a| a == "--until-gone");
    let node = create_node(
        "wifiloc-test-subscriber",
        SignalHandlingMode::HandleTerminationRequests,
    )
    .unwrap();
    let connect = PoseSubscriber::wait_for_daemon(
        &node,
        service,
        shm_protocol::GroupSharing::Auto,
        Some(Duration::from_secs(30)),
    )
    .unwrap();
    let shm_protocol::Connect::Connected(sub) = connect else {
        panic!("no publisher created {service:?}: {connect:?}");
    };
    let mut got = 0;
    loop {
        while got < count {
            match sub.recv().unwrap() {
                Some(fix) => {
                    println!("{}", serde_json::to_string(&fix.summary()).unwrap());
                    got += 1;
                }
                None => break,
            }
        }
        if got >= count && !until_gone {
            return ExitCode::SUCCESS;
        }
        match sub.wait(Some(CHILD_TIMEOUT)).unwrap() {
            WaitOutcome::Ready => {}
            WaitOutcome::PublisherGone if until_gone && got >= count => {
                println!("GONE");
                return ExitCode::SUCCESS;
            }
            WaitOutcome::PublisherGone => {}
            WaitOutcome::Timeout => {
                eprintln!("subscriber child: timed out waiting");
                return ExitCode::from(3);
            }
            WaitOutcome::Interrupted => return ExitCode::from(4),
        }
    }
}

// ---------------------------------------------------------------- driver

fn unique_service(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!("wifiloc-test/{}-{nanos}/{test}/pose", std::process::id())
}

fn self_cmd(role: &str, args: &[&str]) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.arg(role).args(args);
    c
}

/// Builds (if needed) and locates the shipped `examples/subscriber` binary via cargo, so the
/// test never runs a stale build of it.
fn example_subscriber() -> Result<PathBuf, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "build",
            "--quiet",
            "-p",
            "shm-protocol",
            "--example",
            "subscriber",
            "--message-format=json",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| format!("cannot run cargo to build examples/subscriber: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "cargo build --example subscriber failed: {}",
            out.status
        ));
    }
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if msg["reason"] == "compiler-artifact"
            && msg["target"]["name"] == "subscriber"
            && let Some(exe) = msg["executable"].as_str()
        {
            return Ok(PathBuf::from(exe));
        }
    }
    Err("cargo did not report the examples/subscriber executable".into())
}

fn parse_summary(line: &str) -> Result<FixSummary, String> {
    serde_json::from_str(line).map_err(|e| format!("bad JSON line {line:?}: {e}"))
}

/// Compares the JSON text exactly: serde_json prints shortest round-trip floats, so equal
/// text means bit-equal numbers (parsing back would lose the last ulp).
fn expect_fix(line: &str, seq: u64) -> Result<(), String> {
    parse_summary(line)?;
    let want = serde_json::to_string(&make_fix(seq).summary()).map_err(|e| e.to_string())?;
    if line != want {
        return Err(format!(
            "payload mismatch for seq {seq}:\n got {line}\nwant {want}"
        ));
    }
    Ok(())
}

/// A subscriber started after the last publish gets that fix at once (history + maintain wake),
/// although the publisher never sends again.
fn late_subscriber_gets_last_fix() -> Result<(), String> {
    let service = unique_service("latched");
    let publisher = Proc::spawn(
        "publisher",
        self_cmd("--child-publisher", &[&service, "latched", "3"]),
    );
    if publisher.line()? != "READY" {
        return Err("publisher did not report READY".into());
    }
    let sub = Proc::spawn(
        "subscriber",
        self_cmd("--child-subscriber", &[&service, "1"]),
    );
    let line = sub.line()?;
    expect_fix(&line, 3)?;
    sub.finish()?;
    publisher.finish()
}

/// Fixes stream in order with every field intact, received by the shipped example binary.
fn stream_reaches_example_subscriber() -> Result<(), String> {
    let service = unique_service("stream");
    let n = 5u64;
    let mut c = Command::new(EXAMPLE.get().ok_or("example path not resolved")?);
    c.args([service.as_str(), "--json", "--count", &n.to_string()]);
    let sub = Proc::spawn("examples/subscriber", c);
    let publisher = Proc::spawn(
        "publisher",
        self_cmd("--child-publisher", &[&service, "stream", &n.to_string()]),
    );
    for seq in 1..=n {
        let line = sub.line()?;
        expect_fix(&line, seq)?;
    }
    sub.finish()?;
    if publisher.line()? != "READY" {
        return Err("publisher did not finish streaming".into());
    }
    publisher.finish()
}

/// A clean publisher shutdown reaches subscribers as `PublisherGone` (notifier-dropped event).
fn subscriber_notices_publisher_gone() -> Result<(), String> {
    let service = unique_service("gone");
    let mut publisher = Proc::spawn(
        "publisher",
        self_cmd("--child-publisher", &[&service, "latched", "1"]),
    );
    if publisher.line()? != "READY" {
        return Err("publisher did not report READY".into());
    }
    let sub = Proc::spawn(
        "subscriber",
        self_cmd("--child-subscriber", &[&service, "1", "--until-gone"]),
    );
    expect_fix(&sub.line()?, 1)?;
    publisher.close_stdin();
    let line = sub.line()?;
    if line != "GONE" {
        return Err(format!("expected GONE after publisher exit, got {line:?}"));
    }
    sub.finish()?;
    publisher.finish()
}

/// In-process guards: a second publisher is refused, a different payload type under the same
/// name is refused, and waiting with no daemon times out instead of hanging.
fn guards() -> Result<(), String> {
    let node = create_node("wifiloc-test-guards", SignalHandlingMode::Disabled)
        .map_err(|e| e.to_string())?;
    let service = unique_service("guards");

    // subscribers never create the service: without a daemon they are told so, or wait
    match PoseSubscriber::new(&node, &service) {
        Err(e @ ShmError::NotPublished { .. }) => {
            if !e.to_string().contains(&service) {
                return Err(format!("error should name the service: {e}"));
            }
        }
        other => return Err(format!("expected NotPublished, got {other:?}")),
    }
    match PoseSubscriber::wait_for_daemon(
        &node,
        &service,
        shm_protocol::GroupSharing::Auto,
        Some(Duration::from_millis(300)),
    ) {
        Ok(shm_protocol::Connect::Timeout) => {}
        other => return Err(format!("expected Timeout, got {other:?}")),
    }

    let first = PosePublisher::new(&node, &service).map_err(|e| e.to_string())?;
    match PosePublisher::new(&node, &service) {
        Err(ShmError::Publisher { .. }) => {}
        other => return Err(format!("second publisher must be refused, got {other:?}")),
    }
    drop(first);

    let other = unique_service("wrongtype");
    let _wrong = node
        .service_builder(&ServiceName::new(&other).unwrap())
        .publish_subscribe::<u64>()
        .open_or_create()
        .map_err(|e| e.to_string())?;
    match open_pose_service(&node, &other) {
        Err(e @ ShmError::PoseService { .. }) => {
            let msg = e.to_string();
            if !msg.contains(&other) {
                return Err(format!("error should name the service: {msg}"));
            }
        }
        Err(e) => return Err(format!("wrong error kind: {e}")),
        Ok(_) => return Err("opening a u64 service as PoseFix must fail".into()),
    }
    if event_service_name(&service) != format!("{service}/event") {
        return Err("event service name rule changed".into());
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    set_log_level_from_env_or(LogLevel::Error);
    match args.get(1).map(String::as_str) {
        Some("--child-publisher") => return child_publisher(&args[2..]),
        Some("--child-subscriber") => return child_subscriber(&args[2..]),
        _ => {}
    }
    match example_subscriber() {
        Ok(p) => {
            let _ = EXAMPLE.set(p);
        }
        Err(e) => {
            println!("ipc: cannot build examples/subscriber: {e}");
            return ExitCode::FAILURE;
        }
    }
    std::thread::spawn(|| {
        std::thread::sleep(RUN_TIMEOUT);
        eprintln!("watchdog: ipc tests did not finish within {RUN_TIMEOUT:?}");
        std::process::exit(2);
    });
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, TestFn); 4] = [
        (
            "late_subscriber_gets_last_fix",
            late_subscriber_gets_last_fix,
        ),
        (
            "stream_reaches_example_subscriber",
            stream_reaches_example_subscriber,
        ),
        (
            "subscriber_notices_publisher_gone",
            subscriber_notices_publisher_gone,
        ),
        ("guards", guards),
    ];
    common::run_cases("ipc", filter.as_deref(), &tests)
}
