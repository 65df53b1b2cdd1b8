//! Costs of the pose path: encoding a fix, publishing it (copy + notify), and the full
//! publish → event wake-up → receive latency a subscriber in another thread sees.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::mpsc;
use std::time::Duration;

use shm_protocol::iceoryx2::prelude::*;
use shm_protocol::{
    FixReason, FixStatus, PoseFix, PosePublisher, PoseSubscriber, WaitOutcome, create_node,
};

fn main() {
    set_log_level(LogLevel::Error);
    divan::main();
}

fn fix(seq: u64) -> PoseFix {
    let mut f = PoseFix::no_fix(seq, FixReason::Ok);
    f.set_status(FixStatus::Fix);
    f.lat_deg = 31.179;
    f.lon_deg = 121.59;
    f.level = 2;
    f.set_area_name("E1d-F2-03").unwrap();
    f
}

fn service(tag: &str) -> String {
    format!("wifiloc-bench/{}/{tag}/pose", std::process::id())
}

#[divan::bench]
fn summary_to_json(bencher: divan::Bencher) {
    let f = fix(1);
    bencher.bench(|| serde_json::to_string(&divan::black_box(&f).summary()).unwrap());
}

#[divan::bench]
fn raw_bytes_round_trip(bencher: divan::Bencher) {
    let f = fix(1);
    bencher.bench(|| PoseFix::from_ne_bytes(&divan::black_box(&f).to_ne_bytes()).unwrap());
}

/// Publisher-side cost per fix with one subscriber connected (it drains between samples so
/// the queue never overflows).
#[divan::bench]
fn publish_and_receive_same_thread(bencher: divan::Bencher) {
    let node = create_node("wifiloc-bench-a", SignalHandlingMode::Disabled).unwrap();
    let name = service("same-thread");
    let mut publisher = PosePublisher::new(&node, &name).unwrap();
    let sub = PoseSubscriber::new(&node, &name).unwrap();
    let mut seq = 0;
    bencher.bench_local(|| {
        seq += 1;
        publisher.publish(&fix(seq)).unwrap();
        let got = sub.recv().unwrap().unwrap();
        // consume the wake-up so the listener's queue does not grow
        sub.listener().try_wait(|_| {}).unwrap();
        got.seq
    });
}

/// Publish → event → a blocked subscriber thread wakes, receives and acknowledges: what a
/// navigation stack waiting in `PoseSubscriber::wait` experiences (plus one channel hop).
#[divan::bench]
fn publish_to_blocked_subscriber(bencher: divan::Bencher) {
    let name = service("wake");
    let (ack_tx, ack_rx) = mpsc::channel::<u64>();
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let sub_name = name.clone();
    let subscriber = std::thread::spawn(move || {
        let node = create_node("wifiloc-bench-sub", SignalHandlingMode::Disabled).unwrap();
        let connect = PoseSubscriber::wait_for_daemon(
            &node,
            &sub_name,
            shm_protocol::GroupSharing::Auto,
            Some(Duration::from_secs(10)),
        );
        let Ok(shm_protocol::Connect::Connected(sub)) = connect else {
            panic!("no publisher: {connect:?}");
        };
        ready_tx.send(()).unwrap();
        loop {
            match sub.wait(Some(Duration::from_secs(5))).unwrap() {
                WaitOutcome::Ready => {
                    while let Some(f) = sub.recv().unwrap() {
                        if f.seq == u64::MAX {
                            return;
                        }
                        ack_tx.send(f.seq).unwrap();
                    }
                }
                WaitOutcome::Timeout | WaitOutcome::PublisherGone | WaitOutcome::Interrupted => {
                    return;
                }
            }
        }
    });
    let node = create_node("wifiloc-bench-pub", SignalHandlingMode::Disabled).unwrap();
    ready_rx.recv().unwrap();
    let mut publisher = PosePublisher::new(&node, &name).unwrap();
    let mut seq = 0;
    bencher.bench_local(|| {
        seq += 1;
        publisher.publish(&fix(seq)).unwrap();
        ack_rx.recv_timeout(Duration::from_secs(5)).unwrap()
    });
    publisher.publish(&fix(u64::MAX)).unwrap();
    subscriber.join().unwrap();
}
