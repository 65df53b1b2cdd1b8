//! The real binaries as different users: `wifiloc demo` publishes as the "daemon" user with
//! `WIFILOC_SHM_GROUP`, `wifiloc watch --json` as a member of that group receives fixes, and
//! `wifiloc watch` as an outsider exits with a clear error instead of hanging.
//!
//! Needs root (to setuid the children); otherwise prints why and passes. Both sides find a
//! private iceoryx2 root directory and prefix through `./config/iceoryx2.toml` in their working
//! directory (iceoryx2's first config location), so /tmp/iceoryx2 is never touched.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use shm_protocol::iceoryx2::config::Config;
use shm_protocol::iceoryx2::prelude::{FileName, Path as IoxPath, SemanticString};

const GID_SHARED: u32 = 64_510;
const UID_DAEMON: u32 = 64_511;
const UID_MEMBER: u32 = 64_512;
const UID_OUTSIDER: u32 = 64_513;
const TIMEOUT: Duration = Duration::from_secs(60);

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wifiloc(dir: &Path, uid: u32, gid: u32, groups: &'static [u32], args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_wifiloc"));
    c.args(args).current_dir(dir).env("NO_COLOR", "1");
    // SAFETY: only async-signal-safe libc calls between fork and exec.
    unsafe {
        c.pre_exec(move || {
            if libc::setgroups(groups.len(), groups.as_ptr()) != 0
                || libc::setgid(gid) != 0
                || libc::setuid(uid) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c
}

/// Runs `cmd` to completion with a watchdog; returns (exit code, stdout, stderr).
fn run(mut cmd: Command) -> (i32, String, String) {
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let out = rx
        .recv_timeout(TIMEOUT)
        .expect("child hung (watchdog)")
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn watch_as_group_member_receives_outsider_is_refused() {
    if !is_root() {
        println!("shm_permissions: SKIPPED: needs root to run peers as different users");
        return;
    }
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_wifiloc"));
    for dir in exe.ancestors().skip(1) {
        if let Ok(md) = std::fs::metadata(dir)
            && md.permissions().mode() & 0o001 == 0
        {
            println!(
                "shm_permissions: SKIPPED: {} is not searchable by other users",
                dir.display()
            );
            return;
        }
    }
    let tag = format!(
        "{}{:x}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos()
    );
    let base = std::env::temp_dir().join(format!("wifiloc-watchperm-{tag}"));
    std::fs::create_dir_all(base.join("config")).unwrap();
    let prefix = format!("wlw{tag}_");
    let _cleanup = Cleanup {
        base: base.clone(),
        prefix: prefix.clone(),
    };
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o755)).unwrap();
    // the layout wifiloc.tmpfiles creates, in a private place
    let root = base.join("iox2");
    for d in [root.clone(), root.join("nodes"), root.join("services")] {
        std::fs::create_dir(&d).unwrap();
        std::os::unix::fs::chown(&d, Some(UID_DAEMON), Some(GID_SHARED)).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o2770)).unwrap();
    }
    let mut cfg = Config::default();
    cfg.global
        .set_root_path(&IoxPath::new(format!("{}/", root.display()).as_bytes()).unwrap());
    cfg.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
    let cfg_file = base.join("config/iceoryx2.toml");
    std::fs::write(&cfg_file, toml::to_string(&cfg).unwrap()).unwrap();
    std::fs::set_permissions(&cfg_file, std::fs::Permissions::from_mode(0o644)).unwrap();

    let service = "wifiloc-perm-test/pose";
    let mut demo = wifiloc(
        &base,
        UID_DAEMON,
        GID_SHARED,
        &[],
        &[
            "demo",
            "--service",
            service,
            "--no-socket",
            "--duration",
            "60",
        ],
    );
    demo.env("WIFILOC_SHM_GROUP", GID_SHARED.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut demo = Kill(demo.spawn().unwrap());
    // the demo logs on stderr; keep draining it so it never blocks
    let stderr = demo.0.stderr.take().unwrap();
    std::thread::spawn(move || for _ in BufReader::new(stderr).lines() {});

    let t0 = Instant::now();
    let (code, out, err) = run(wifiloc(
        &base,
        UID_MEMBER,
        UID_MEMBER,
        &[GID_SHARED],
        &[
            "watch",
            "--json",
            "--service",
            service,
            "-n",
            "2",
            "--timeout",
            "40",
        ],
    ));
    assert_eq!(code, 0, "member's watch failed: {err}\n{out}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 2, "want 2 messages, got: {out}");
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(v["seq"].as_u64().is_some(), "not a fix: {l}");
    }
    println!("member received 2 messages in {:.1?}", t0.elapsed());

    let (code, out, err) = run(wifiloc(
        &base,
        UID_OUTSIDER,
        UID_OUTSIDER,
        &[],
        &[
            "watch",
            "--json",
            "--service",
            service,
            "-n",
            "1",
            "--timeout",
            "10",
        ],
    ));
    assert_ne!(code, 0, "outsider must be refused: {out}");
    assert!(out.is_empty(), "outsider got data: {out}");
    assert!(
        err.contains("not allowed to subscribe") && err.contains(&format!("group {GID_SHARED}")),
        "outsider's error should say why and which group to join: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    println!("outsider: {}", err.trim());
    assert!(
        demo.0.try_wait().unwrap().is_none(),
        "the demo publisher died"
    );
}

struct Cleanup {
    base: PathBuf,
    prefix: String,
}
impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.base);
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}
