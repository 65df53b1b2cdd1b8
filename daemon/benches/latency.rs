//! Cross-process fix latency: the `wifiloc daemon` binary replays a simulated walk (20 scans
//! per second); this process subscribes over iceoryx2 and, for every fix, measures
//! CLOCK_MONOTONIC at receipt minus the fix's `stamp_monotonic_ns` (taken when the window was
//! closed, before the solve): window-closed → solved → published → subscriber woken → copied.
//! Also prints the daemon's peak RSS. `cargo bench -p wifiloc --bench latency`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Duration;

use iceoryx2::prelude::SignalHandlingMode;
use scanner::ScanSource;
use shm_protocol::{Connect, GroupSharing, PoseSubscriber, WaitOutcome, create_node};

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("map.osm");
    std::fs::write(&map, wifiloc::demo::DEMO_MAP_XML).unwrap();
    let engine =
        wifiloc::locate_engine::LocateEngine::from_xml(wifiloc::demo::DEMO_MAP_XML, "demo", 3)
            .unwrap();
    let mut sim = wifiloc::sim_source::sim_source(&engine, 3, false).unwrap();
    let replay = dir.path().join("walk.jsonl");
    let mut f = std::fs::File::create(&replay).unwrap();
    let n = 300;
    for _ in 0..n {
        let s = sim.scan().unwrap();
        writeln!(f, "{}", scanner::replay::to_jsonl_line(&s).unwrap()).unwrap();
    }
    drop(f);

    let service = format!("wifiloc-bench/{}/latency", std::process::id());
    let node = create_node("wifiloc-latency-bench", SignalHandlingMode::Disabled).unwrap();
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_wifiloc"))
        .arg("daemon")
        .arg("--map")
        .arg(&map)
        .arg("--source")
        .arg(format!("replay:{}", replay.display()))
        .args(["--replay-speed", "20", "--service", &service, "--socket"])
        .arg(dir.path().join("s.sock"))
        .env("WIFILOC_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // The daemon creates the services; a subscriber only opens them, once they exist.
    let sub = match PoseSubscriber::wait_for_daemon(
        &node,
        &service,
        GroupSharing::Auto,
        Some(Duration::from_secs(30)),
    )
    .unwrap()
    {
        Connect::Connected(sub) => sub,
        other => panic!("the daemon did not create {service:?}: {other:?}"),
    };
    let mut lat_us = Vec::new();
    let mut peak_rss_kb = 0u64;
    while lat_us.len() < n - 10 {
        match sub.wait(Some(Duration::from_secs(30))).unwrap() {
            WaitOutcome::Ready => {}
            other => {
                eprintln!("stopped waiting: {other:?}");
                break;
            }
        }
        while let Some(fix) = sub.recv().unwrap() {
            let now = shm_protocol::clock::monotonic_ns();
            lat_us.push(now.saturating_sub(fix.stamp_monotonic_ns) as f64 / 1e3);
        }
        if let Ok(s) = std::fs::read_to_string(format!("/proc/{}/status", daemon.id())) {
            for l in s.lines().filter(|l| l.starts_with("VmHWM:")) {
                let kb = l.split_whitespace().nth(1).and_then(|v| v.parse().ok());
                peak_rss_kb = peak_rss_kb.max(kb.unwrap_or(0));
            }
        }
    }
    let _ = daemon.kill();
    let _ = daemon.wait();
    // The first fix may be history from before the subscriber woke: drop it.
    if !lat_us.is_empty() {
        lat_us.remove(0);
    }
    lat_us.sort_by(f64::total_cmp);
    let q = |p: f64| lat_us[((lat_us.len() as f64 * p) as usize).min(lat_us.len() - 1)];
    println!(
        "window→subscriber latency over {} fixes: median {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        lat_us.len(),
        q(0.5),
        q(0.9),
        q(0.99),
        lat_us[lat_us.len() - 1]
    );
    println!("daemon peak RSS (demo building): {} kB", peak_rss_kb);
}
