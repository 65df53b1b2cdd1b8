//! End-to-end tests with real processes: the `wifiloc` binary as daemon, `wifiloc watch` as a
//! separate subscriber process over real iceoryx2 shared memory, `wifiloc status` over the
//! real Unix socket, and real signals.
//!
//! Every wait is bounded by a watchdog deadline that fails the test with the daemon's log;
//! nothing asserts how long anything took. Each test uses its own service name and socket.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use scanner::ScanSource;
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_wifiloc");
/// Watchdog for any single wait: generous, since CI machines are slow and shared.
const DEADLINE: Duration = Duration::from_secs(90);

static COUNTER: AtomicU32 = AtomicU32::new(0);

fn unique_service(test: &str) -> String {
    format!(
        "wifiloc-test/{}-{}-{test}/pose",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

/// A child process that is killed when the test ends, however it ends.
struct Proc {
    child: Option<Child>,
    log: PathBuf,
}

impl Proc {
    fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let r = unsafe { libc::kill(self.pid(), sig) };
        assert_eq!(r, 0, "kill({}, {sig}) failed", self.pid());
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits for the exit (bounded by the watchdog).
    fn wait(&mut self) -> ExitStatus {
        let child = self.child.as_mut().expect("running");
        let start = Instant::now();
        loop {
            if let Some(s) = child.try_wait().expect("try_wait") {
                self.child = None;
                return s;
            }
            if start.elapsed() > DEADLINE {
                let _ = child.kill();
                panic!("watchdog: process did not exit; log:\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(dir: &Path, name: &str, args: &[&str], stdout: Stdio) -> Proc {
    spawn_env(dir, name, args, stdout, &[])
}

fn spawn_env(dir: &Path, name: &str, args: &[&str], stdout: Stdio, env: &[(&str, &str)]) -> Proc {
    let log = dir.join(format!("{name}.log"));
    let err = std::fs::File::create(&log).expect("log file");
    let child = Command::new(BIN)
        .args(args)
        .env("WIFILOC_LOG", "info")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("WATCHDOG_PID")
        .env_remove("JOURNAL_STREAM")
        .env_remove("INVOCATION_ID")
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(err)
        .spawn()
        .expect("spawn wifiloc");
    Proc {
        child: Some(child),
        log,
    }
}

/// Polls `f` until it returns Some, or fails with `what` and the daemon log.
fn wait_for<T>(what: &str, daemon: &Proc, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        if start.elapsed() > DEADLINE {
            panic!(
                "watchdog: gave up waiting for {what}; daemon log:\n{}",
                daemon.log()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `wifiloc status --json [query]`, parsed; None when the daemon does not answer (yet).
fn status(sock: &Path, query: &str) -> Option<Value> {
    let out = Command::new(BIN)
        .args(["status", query, "--json", "--socket"])
        .arg(sock)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

struct Setup {
    dir: tempfile::TempDir,
    map: PathBuf,
    sock: PathBuf,
    service: String,
}

fn setup(test: &str) -> Setup {
    let dir = tempfile::tempdir().expect("tempdir");
    let map = dir.path().join("map.osm");
    std::fs::write(&map, wifiloc::demo::DEMO_MAP_XML).expect("write map");
    let sock = dir.path().join("wifiloc.sock");
    Setup {
        map,
        sock,
        service: unique_service(test),
        dir,
    }
}

fn daemon_args<'a>(s: &'a Setup, source: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "daemon",
        "--map",
        s.map.to_str().expect("utf8 path"),
        "--source",
        source,
        "--service",
        &s.service,
        "--socket",
        s.sock.to_str().expect("utf8 path"),
        "--log-format",
        "human",
    ];
    v.extend_from_slice(extra);
    v
}

/// A recording of a simulated walk on the demo building (scans carry their truth).
fn write_replay(path: &Path, scans: usize) -> Vec<scanner::Scan> {
    let engine =
        wifiloc::locate_engine::LocateEngine::from_xml(wifiloc::demo::DEMO_MAP_XML, "demo", 3)
            .expect("demo map");
    let mut src = wifiloc::sim_source::sim_source(&engine, 11, false).expect("sim");
    let mut f = std::fs::File::create(path).expect("replay file");
    let mut out = Vec::new();
    for _ in 0..scans {
        let s = src.scan().expect("sim scan");
        writeln!(f, "{}", scanner::replay::to_jsonl_line(&s).expect("encode")).expect("write");
        out.push(s);
    }
    out
}

#[test]
fn separate_subscriber_receives_expected_positions_and_status_answers() {
    let s = setup("replay");
    let replay = s.dir.path().join("walk.jsonl");
    let scans = write_replay(&replay, 40);
    let source = format!("replay:{}", replay.display());

    // The subscriber process starts first and waits for the daemon.
    let watch_out = s.dir.path().join("watch.jsonl");
    let watch = spawn(
        s.dir.path(),
        "watch",
        &[
            "watch",
            "--service",
            &s.service,
            "--json",
            "--count",
            "30",
            "--timeout",
            "90",
        ],
        Stdio::from(std::fs::File::create(&watch_out).expect("watch out")),
    );
    let mut watch = watch;
    // Wait until the subscriber is connected (it says so when no publisher is there yet), so
    // it sees the fixes from the first one on.
    wait_for("the subscriber to connect", &watch, || {
        watch.log().contains("waiting").then_some(())
    });
    let daemon = spawn(
        s.dir.path(),
        "daemon",
        &daemon_args(&s, &source, &["--replay-speed", "4"]),
        Stdio::null(),
    );
    let status_ws = watch.wait();
    assert!(
        status_ws.success(),
        "watch failed: {}\n{}",
        watch.log(),
        daemon.log()
    );

    // Every received fix is compared with the truth of the scan that ended its window.
    let text = std::fs::read_to_string(&watch_out).expect("watch output");
    let fixes: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("watch JSON line"))
        .collect();
    assert_eq!(fixes.len(), 30, "{text}");
    let mut errs = Vec::new();
    let mut level_ok = 0;
    for f in &fixes {
        assert!(f["seq"].as_u64().is_some() && f["lat"].is_number() || f["status"] == "no_fix");
        if f["status"] == "no_fix" {
            continue;
        }
        let end = f["window_end_boottime_ns"].as_u64().expect("window end");
        let truth = scans
            .iter()
            .find(|sc| sc.boottime_ns == end)
            .and_then(|sc| sc.truth)
            .unwrap_or_else(|| panic!("no recorded scan ends window {end}: {f}"));
        let (x, y) = (f["x"].as_f64().expect("x"), f["y"].as_f64().expect("y"));
        errs.push((x - truth.xy[0]).hypot(y - truth.xy[1]));
        level_ok += usize::from(f["level"].as_i64() == Some(i64::from(truth.level)));
        assert!(
            f["area"].as_str().is_some_and(|a| a.starts_with('L')),
            "{f}"
        );
    }
    assert!(errs.len() >= 25, "too few fixes: {} of 30", errs.len());
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    assert!(median < 5.0, "median error {median:.1} m: {errs:?}");
    assert!(
        level_ok * 10 >= errs.len() * 9,
        "floor right {level_ok} of {}",
        errs.len()
    );

    // The status socket answers with what was published.
    let st = wait_for("status after the replay", &daemon, || {
        status(&s.sock, "status").filter(|v| v["state"] == "source_ended")
    });
    assert_eq!(st["scans"], 40);
    assert_eq!(st["service"], s.service.as_str());
    assert_eq!(st["map"]["aps"], 8);
    assert_eq!(st["map"]["hash"].as_str().map(str::len), Some(64));
    assert!(st["last_fix"]["seq"].as_u64().is_some_and(|n| n >= 30));
    let aps = status(&s.sock, "aps").expect("aps");
    assert!(
        aps.as_array()
            .is_some_and(|a| a.iter().any(|ap| ap["map_ap"].is_object()))
    );
    let pose = status(&s.sock, "pose").expect("pose");
    assert!(pose["truth"]["err_m"].is_number(), "{pose}");
}

#[test]
fn sighup_with_broken_map_keeps_serving_and_sigterm_exits_zero() {
    let s = setup("hup");
    let mut daemon = spawn(
        s.dir.path(),
        "daemon",
        &daemon_args(&s, "sim", &["--replay-speed", "1"]),
        Stdio::null(),
    );
    let first = wait_for("a first fix", &daemon, || {
        status(&s.sock, "status").filter(|v| v["fixes"].as_u64().is_some_and(|n| n >= 1))
    });
    let hash = first["map"]["hash"].as_str().expect("hash").to_string();

    std::fs::write(&s.map, "<osm version='0.6'><node id='1' lat='x'/>").expect("break map");
    daemon.signal(libc::SIGHUP);
    let after = wait_for("the rejected reload", &daemon, || {
        status(&s.sock, "status").filter(|v| v["map"]["reload_failures"] == 1)
    });
    assert_eq!(after["map"]["hash"], hash.as_str(), "old map kept");
    assert!(
        after["last_error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("reload rejected")),
        "{after}"
    );
    let n = after["fixes"].as_u64().expect("fixes");
    wait_for("fixes after the rejected reload", &daemon, || {
        status(&s.sock, "status").filter(|v| v["fixes"].as_u64().is_some_and(|m| m > n))
    });

    // A good map again: the socket's reload takes it.
    std::fs::write(&s.map, wifiloc::demo::DEMO_MAP_XML).expect("restore map");
    let r = status(&s.sock, "reload").expect("reload reply");
    assert_eq!(r["reloads"], 1, "{r}");

    daemon.signal(libc::SIGTERM);
    let code = daemon.wait();
    assert!(code.success(), "exit {code:?}; log:\n{}", daemon.log());
    assert!(!s.sock.exists(), "socket removed on shutdown");
    assert!(daemon.log().contains("stopped"), "{}", daemon.log());
}

#[test]
fn kill_9_then_restart_works() {
    let s = setup("kill9");
    let args = daemon_args(&s, "sim", &["--replay-speed", "1"]);
    let mut first = spawn(s.dir.path(), "daemon1", &args, Stdio::null());
    wait_for("the first daemon's first fix", &first, || {
        status(&s.sock, "status").filter(|v| v["fixes"].as_u64().is_some_and(|n| n >= 1))
    });
    first.signal(libc::SIGKILL);
    let _ = first.wait();
    assert!(s.sock.exists(), "SIGKILL leaves the socket file behind");

    // The second start removes the stale socket and the dead publisher's iceoryx2 resources.
    let second = spawn(s.dir.path(), "daemon2", &args, Stdio::null());
    wait_for("the restarted daemon's first fix", &second, || {
        status(&s.sock, "status").filter(|v| v["fixes"].as_u64().is_some_and(|n| n >= 1))
    });
    // And a separate subscriber process gets its fixes.
    let out = Command::new(BIN)
        .args([
            "watch",
            "--service",
            &s.service,
            "--json",
            "--count",
            "2",
            "--timeout",
            "60",
        ])
        .output()
        .expect("watch");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        second.log()
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 2);
}

#[test]
fn second_daemon_on_the_same_socket_is_refused() {
    let s = setup("twice");
    let args = daemon_args(&s, "sim", &["--replay-speed", "1"]);
    let first = spawn(s.dir.path(), "daemon1", &args, Stdio::null());
    wait_for("the first daemon", &first, || status(&s.sock, "status"));
    let mut second = spawn(s.dir.path(), "daemon2", &args, Stdio::null());
    let code = second.wait();
    assert!(!code.success());
    assert!(second.log().contains("already"), "{}", second.log());
    assert!(
        status(&s.sock, "status").is_some(),
        "the first keeps serving"
    );
}

#[test]
fn invalid_config_lists_every_problem_and_starts_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sock = dir.path().join("s.sock");
    let out = Command::new(BIN)
        .args([
            "daemon",
            "--map",
            "/nonexistent.osm",
            "--window",
            "1",
            "--source",
            "wext",
        ])
        .args(["--method", "magic", "--socket"])
        .arg(&sock)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for needle in [
        "/nonexistent.osm",
        "window 1 s is too short",
        "unknown source",
        "unknown method",
    ] {
        assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
    }
    assert!(!sock.exists());
    let out = Command::new(BIN)
        .args(["daemon", "--config", "/nonexistent/wifiloc.toml"])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/wifiloc.toml"));
}

#[test]
fn demo_runs_briefly_with_no_hardware() {
    let dir = tempfile::tempdir().expect("tempdir");
    let service = unique_service("demo");
    let out = Command::new(BIN)
        .args([
            "demo",
            "--fast",
            "--count",
            "12",
            "--json",
            "--service",
            &service,
            "--socket",
        ])
        .arg(dir.path().join("demo.sock"))
        .output()
        .expect("run demo");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    assert_eq!(lines.len(), 12);
    assert!(lines.iter().all(|l| l["truth"].is_object()));
    assert!(lines.iter().filter(|l| l["status"] == "fix").count() >= 10);
}

#[test]
fn sd_notify_ready_status_and_watchdog_pings() {
    let s = setup("notify");
    let notify_path = s.dir.path().join("notify.sock");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).expect("notify socket");
    notify
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let mut daemon = spawn_env(
        s.dir.path(),
        "daemon",
        &daemon_args(&s, "sim", &["--replay-speed", "1"]),
        Stdio::null(),
        &[
            ("NOTIFY_SOCKET", notify_path.to_str().expect("utf8")),
            ("WATCHDOG_USEC", "300000"),
        ],
    );
    let mut seen: Vec<String> = Vec::new();
    let mut buf = [0u8; 4096];
    let watchdogs = |seen: &[String]| seen.iter().filter(|m| m.contains("WATCHDOG=1")).count();
    wait_for("READY, STATUS and three watchdog pings", &daemon, || {
        if let Ok(n) = notify.recv(&mut buf) {
            seen.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        let ready = seen.iter().any(|m| m.lines().any(|l| l == "READY=1"));
        let status = seen.iter().any(|m| m.contains("STATUS=running"));
        (ready && status && watchdogs(&seen) >= 3).then_some(())
    });
    daemon.signal(libc::SIGTERM);
    wait_for("STOPPING", &daemon, || {
        if let Ok(n) = notify.recv(&mut buf) {
            seen.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        seen.iter().any(|m| m.contains("STOPPING=1")).then_some(())
    });
    assert!(daemon.wait().success());
}

#[test]
fn missing_interface_degrades_retries_and_still_stops_cleanly() {
    let s = setup("degraded");
    let mut daemon = spawn(
        s.dir.path(),
        "daemon",
        &daemon_args(&s, "nl80211", &["--interface", "wlnothere0"]),
        Stdio::null(),
    );
    let st = wait_for("two failed scans", &daemon, || {
        status(&s.sock, "status").filter(|v| v["consecutive_failures"].as_u64() >= Some(2))
    });
    assert_eq!(st["state"], "degraded", "{st}");
    assert_eq!(st["scans"], 0);
    let err = st["last_error"]["message"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        err.contains("nl80211") || err.contains("wlnothere0"),
        "{err}"
    );
    // The no-fixes tell subscribers why.
    let pose = status(&s.sock, "pose").expect("pose");
    assert_eq!(pose["status"], "no_fix");
    assert!(
        pose["reason"] == "interface_down" || pose["reason"] == "scan_failed",
        "{pose}"
    );
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait().success(), "{}", daemon.log());
}
