//! Daemon service levels: CPU per window (aggregate + solve + message), iceoryx2
//! publish→receive latency, and map load (what a reload costs).
//!
//! `cargo bench -p wifiloc --bench daemon`. The real-map cases skip (with a message) when
//! ../shared/data/shanghaitech is absent.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use divan::Bencher;
use scanner::ScanSource;
use shm_protocol::Stamps;
use wifiloc::config::Method;
use wifiloc::engine::SolveOptions;
use wifiloc::locate_engine::LocateEngine;
use wifiloc::window::Core;

fn main() {
    divan::main();
}

fn demo_engine() -> LocateEngine {
    LocateEngine::from_xml(wifiloc::demo::DEMO_MAP_XML, "demo", 3).unwrap()
}

/// A core holding a full 4 s window of simulated scans (one per second).
fn full_core(engine: &LocateEngine, method: Method) -> Core {
    let mut src = wifiloc::sim_source::sim_source(engine, 5, false).unwrap();
    let mut core = Core::new(Duration::from_secs(4), SolveOptions { min_aps: 3, method });
    for _ in 0..5 {
        core.on_scan(src.scan().unwrap(), engine, Stamps::now());
    }
    core
}

#[divan::bench(args = [Method::Robust, Method::Paper, Method::Centroid])]
fn window_solve_demo(b: Bencher, method: Method) {
    let e = demo_engine();
    let mut core = full_core(&e, method);
    b.bench_local(|| core.solve(&e, Stamps::now()));
}

fn real_map() -> Option<std::path::PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/shanghaitech/AP_MAP.osm");
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipping real-map benches: {} not found", p.display());
        None
    }
}

/// A window on the real ShanghaiTech AP map: the first test fingerprint replayed as 4 scans.
#[divan::bench(args = [Method::Robust, Method::Paper])]
fn window_solve_real(b: Bencher, method: Method) {
    let Some(map) = real_map() else { return };
    let e = LocateEngine::from_file(&map, 3).unwrap();
    let test = map.with_file_name("FingerprintedAreas.osm");
    let mut replay = scanner::ReplaySource::from_map_file(&test, Duration::from_secs(1), None)
        .unwrap()
        .with_speed(0.0);
    let mut core = Core::new(Duration::from_secs(4), SolveOptions { min_aps: 3, method });
    core.on_scan(replay.scan().unwrap(), &e, Stamps::now());
    b.bench_local(|| core.solve(&e, Stamps::now()));
}

#[divan::bench(sample_count = 10)]
fn map_load_demo() -> LocateEngine {
    demo_engine()
}

#[divan::bench(sample_count = 5)]
fn map_load_real(b: Bencher) {
    let Some(map) = real_map() else { return };
    b.bench(|| LocateEngine::from_file(&map, 3).unwrap());
}

/// One fix from `PosePublisher::publish` to `PoseSubscriber::recv` in another port
/// (same process; the shared-memory path is the same as across processes).
#[divan::bench]
fn publish_to_receive(b: Bencher) {
    use iceoryx2::prelude::SignalHandlingMode;
    let service = format!("wifiloc-bench/{}/pose", std::process::id());
    let node = shm_protocol::create_node("wifiloc-bench", SignalHandlingMode::Disabled).unwrap();
    let mut publisher = shm_protocol::PosePublisher::new(&node, &service).unwrap();
    let subscriber = shm_protocol::PoseSubscriber::new(&node, &service).unwrap();
    let mut msg = shm_protocol::PoseFix::no_fix(0, shm_protocol::FixReason::Ok);
    b.bench_local(|| {
        msg.seq += 1;
        publisher.publish(&msg).unwrap();
        loop {
            if let Some(got) = subscriber.recv().unwrap()
                && got.seq == msg.seq
            {
                break got.seq;
            }
        }
    });
}
