//! `wifiloc scan` / `wifiloc record` against this machine's kernel: without cfg80211 they must
//! fail with one clear line, and never leave an output file behind.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

fn wifiloc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wifiloc"))
}

fn has_cfg80211() -> bool {
    Path::new("/sys/module/cfg80211").exists() || Path::new("/sys/class/ieee80211").exists()
}

#[test]
fn scan_without_nl80211_fails_with_one_line() {
    if Path::new("/sys/class/net/wlan0").exists() {
        println!("skipping: this machine has a wlan0; the test is for kernels without WiFi");
        return;
    }
    let out = wifiloc()
        .args(["scan", "--interface", "wlan0"])
        .env_remove("WIFILOC_LOG")
        .output()
        .expect("run wifiloc");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must fail; stderr: {stderr}");
    assert!(out.stdout.is_empty(), "no scan output expected");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "one-line explanation expected, got: {stderr}"
    );
    assert!(
        lines[0].starts_with("wifiloc: error: scan on wlan0: "),
        "{stderr}"
    );
    if has_cfg80211() {
        assert!(
            lines[0].contains("no such network interface: wlan0"),
            "{stderr}"
        );
    } else {
        assert!(lines[0].contains("nl80211 is not available"), "{stderr}");
    }
}

#[test]
fn record_without_nl80211_writes_nothing() {
    if Path::new("/sys/class/net/wlan0").exists() {
        println!("skipping: this machine has a wlan0");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let out_file = dir.path().join("rec.jsonl");
    let out = wifiloc()
        .args(["record", "--interface", "wlan0", "--seconds", "1", "--out"])
        .arg(&out_file)
        .output()
        .expect("run wifiloc");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("record on wlan0"), "{stderr}");
    assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 0);
}

#[test]
fn scan_rejects_bad_arguments() {
    let out = wifiloc()
        .args(["scan", "--interface", "wlan0", "--count", "0"])
        .output()
        .expect("run wifiloc");
    assert!(!out.status.success());
    let out = wifiloc()
        .args(["scan", "--interface", "wlan0", "--freq", "2412,x"])
        .output()
        .expect("run wifiloc");
    assert!(!out.status.success());
}
