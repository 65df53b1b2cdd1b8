//! Publisher and subscribers as DIFFERENT users over real iceoryx2 shared memory: a member of
//! the daemon's group receives fixes, a non-member gets a clear error (no hang, no panic).
//!
//! `harness = false`: this binary is the driver and, started with `--child-*`, the peers. The
//! driver needs root to switch identities (setgroups/setgid/setuid in `pre_exec`); without root
//! it prints why and passes. Identities need not exist in /etc/passwd. Each run uses its own
//! iceoryx2 root directory and shared-memory prefix, so it never touches /tmp/iceoryx2.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{CHILD_TIMEOUT, Proc, TestFn};

use std::io::{Read, Write};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path as StdPath, PathBuf};
use std::process::{Command, ExitCode};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use shm_protocol::iceoryx2::config::Config;
use shm_protocol::iceoryx2::prelude::*;
use shm_protocol::{
    Connect, FixReason, FixStatus, GroupSharing, PosePublisher, PoseSubscriber, WaitOutcome,
    create_node_with,
};

const RUN_TIMEOUT: Duration = Duration::from_secs(150);

/// The shared group (the role of `wifiloc`).
const GID_SHARED: u32 = 64_500;
/// The daemon: uid with primary group GID_SHARED.
const UID_DAEMON: u32 = 64_501;
/// A navigation process in the group (own primary group, GID_SHARED supplementary).
const UID_MEMBER: u32 = 64_502;
const GID_MEMBER: u32 = 64_502;
/// Someone else entirely.
const UID_OUTSIDER: u32 = 64_503;
const GID_OUTSIDER: u32 = 64_503;

#[derive(Debug, Clone, Copy)]
struct Identity {
    uid: u32,
    gid: u32,
    groups: &'static [u32],
}

const DAEMON: Identity = Identity {
    uid: UID_DAEMON,
    gid: GID_SHARED,
    groups: &[],
};
const MEMBER: Identity = Identity {
    uid: UID_MEMBER,
    gid: GID_MEMBER,
    groups: &[GID_SHARED],
};
const OUTSIDER: Identity = Identity {
    uid: UID_OUTSIDER,
    gid: GID_OUTSIDER,
    groups: &[],
};

fn make_fix(seq: u64) -> shm_protocol::PoseFix {
    let mut f = shm_protocol::PoseFix::no_fix(seq, FixReason::Ok);
    f.set_status(FixStatus::Fix);
    f.x_m = 1.5 * seq as f64;
    f.lat_deg = 31.179 + 1e-6 * seq as f64;
    f.lon_deg = 121.590;
    f.level = 1;
    f.set_area_name(&format!("Room-{seq}")).unwrap();
    f
}

/// iceoryx2 config of one run: its own root directory and shm prefix.
fn config(root: &str, prefix: &str) -> Config {
    let mut c = Config::default();
    c.global.set_root_path(&Path::new(root.as_bytes()).unwrap());
    c.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
    c
}

/// `--child-publisher ROOT PREFIX SERVICE SHARING`: publishes a fix every 50 ms until stdin
/// closes; prints READY once the ports exist.
fn child_publisher(args: &[String]) -> ExitCode {
    let cfg = config(&args[0], &args[1]);
    let service = &args[2];
    let sharing = GroupSharing::parse(&args[3]).unwrap();
    let node = create_node_with("perm-test-pub", SignalHandlingMode::Disabled, &cfg, sharing)
        .unwrap_or_else(|e| {
            println!("ERROR: {e}");
            std::process::exit(1)
        });
    let mut publisher = PosePublisher::with_sharing(&node, service, sharing).unwrap_or_else(|e| {
        println!("ERROR: {e}");
        std::process::exit(1)
    });
    let (eof_tx, eof_rx) = mpsc::channel::<()>();
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = std::io::stdin().read_to_end(&mut buf);
        let _ = eof_tx.send(());
    });
    println!("READY {:?}", publisher.shared_gid());
    std::io::stdout().flush().unwrap();
    let mut seq = 0;
    let mut next = Instant::now();
    loop {
        if Instant::now() >= next {
            seq += 1;
            publisher.publish(&make_fix(seq)).unwrap();
            next += Duration::from_millis(50);
        }
        publisher.maintain().unwrap();
        match eof_rx.recv_timeout(Duration::from_millis(10)) {
            Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
    }
    ExitCode::SUCCESS
}

/// `--child-subscriber ROOT PREFIX SERVICE COUNT`: prints COUNT fixes as JSON lines and exits
/// 0; any error is printed as `ERROR: …` and exits 1.
fn child_subscriber(args: &[String]) -> ExitCode {
    let cfg = config(&args[0], &args[1]);
    let service = &args[2];
    let count: u64 = args[3].parse().unwrap();
    let run = || -> Result<(), shm_protocol::ShmError> {
        let node = create_node_with(
            "perm-test-sub",
            SignalHandlingMode::HandleTerminationRequests,
            &cfg,
            GroupSharing::Auto,
        )?;
        // subscribers never create the service: say so, then wait for the daemon to
        let connect =
            |t| PoseSubscriber::wait_for_daemon(&node, service, GroupSharing::Auto, Some(t));
        let sub = match connect(Duration::ZERO)? {
            Connect::Connected(sub) => *sub,
            _ => {
                println!("WAITING");
                std::io::stdout().flush().unwrap();
                match connect(CHILD_TIMEOUT)? {
                    Connect::Connected(sub) => *sub,
                    other => {
                        println!("ERROR: no daemon created the service: {other:?}");
                        std::process::exit(3)
                    }
                }
            }
        };
        println!("SUBSCRIBED {:?}", sub.shared_gid());
        let mut got = 0;
        loop {
            while let Some(fix) = sub.recv()? {
                println!("{}", serde_json::to_string(&fix.summary()).unwrap());
                got += 1;
                if got >= count {
                    return Ok(());
                }
            }
            match sub.wait(Some(CHILD_TIMEOUT))? {
                WaitOutcome::Ready | WaitOutcome::PublisherGone => {}
                WaitOutcome::Timeout => {
                    println!("ERROR: timeout waiting for fixes");
                    std::process::exit(3)
                }
                WaitOutcome::Interrupted => return Ok(()),
            }
        }
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            println!("ERROR: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Spawns this binary in `role` as `who`.
fn spawn_as(name: &'static str, who: Identity, role: &str, args: &[&str]) -> Proc {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.arg(role).args(args);
    // SAFETY: only async-signal-safe libc calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::setgroups(who.groups.len(), who.groups.as_ptr()) != 0
                || libc::setgid(who.gid) != 0
                || libc::setuid(who.uid) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    Proc::spawn(name, cmd)
}

/// One run's private iceoryx2 world, laid out like `wifiloc.tmpfiles` does for /tmp/iceoryx2:
/// root directory owned by the daemon, group GID_SHARED, mode 2770.
struct World {
    base: PathBuf,
    root: String,
    prefix: String,
}

impl World {
    /// `tmpfiles`: also pre-create `nodes/` and `services/` (2770) as `wifiloc.tmpfiles`
    /// does; otherwise the first process creates them.
    fn new(test: &str, tmpfiles: bool) -> World {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos();
        let tag = format!("{}{:x}", std::process::id(), nanos);
        let base = std::env::temp_dir().join(format!("wifiloc-shmperm-{tag}-{test}"));
        std::fs::create_dir_all(&base).unwrap();
        std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o755)).unwrap();
        let root = base.join("iox2");
        std::fs::create_dir(&root).unwrap();
        std::os::unix::fs::chown(&root, Some(UID_DAEMON), Some(GID_SHARED)).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o2770)).unwrap();
        if tmpfiles {
            for sub in ["nodes", "services"] {
                let d = root.join(sub);
                std::fs::create_dir(&d).unwrap();
                std::os::unix::fs::chown(&d, Some(UID_DAEMON), Some(GID_SHARED)).unwrap();
                std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o2770)).unwrap();
            }
        }
        World {
            base,
            root: format!("{}/", root.display()),
            prefix: format!("wlt{tag}_"),
        }
    }

    fn args<'a>(&'a self, service: &'a str) -> Vec<&'a str> {
        vec![&self.root, &self.prefix, service]
    }

    /// Every file of this run (root directory tree and our /dev/shm objects).
    fn files(&self) -> Vec<(PathBuf, std::fs::Metadata)> {
        fn walk(dir: &StdPath, out: &mut Vec<(PathBuf, std::fs::Metadata)>) {
            let Ok(rd) = std::fs::read_dir(dir) else {
                return;
            };
            for e in rd.flatten() {
                let Ok(md) = std::fs::symlink_metadata(e.path()) else {
                    continue;
                };
                if md.is_dir() {
                    walk(&e.path(), out);
                }
                out.push((e.path(), md));
            }
        }
        let mut out = Vec::new();
        walk(StdPath::new(&self.root), &mut out);
        for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
            if e.file_name().to_string_lossy().starts_with(&self.prefix)
                && let Ok(md) = std::fs::symlink_metadata(e.path())
            {
                out.push((e.path(), md));
            }
        }
        out
    }

    /// Nothing of this run may be accessible to "others", apart from iceoryx2's own global
    /// management segment (created world-accessible by iceoryx2 on purpose, no payload).
    fn check_no_world_access(&self) -> Result<(), String> {
        let mut bad = Vec::new();
        for (p, md) in self.files() {
            let name = p.to_string_lossy();
            if name.ends_with(".global_mgmt") {
                continue;
            }
            if md.mode() & 0o007 != 0 {
                bad.push(format!("{name} {:o}", md.mode() & 0o7777));
            }
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(format!("world-accessible files: {bad:?}"))
        }
    }

    /// The publisher's data segment (fix payloads) must be group read-only.
    fn check_data_segment_read_only(&self) -> Result<(), String> {
        let mut seen = 0;
        for (p, md) in self.files() {
            if p.to_string_lossy().ends_with(".data") && md.uid() == UID_DAEMON {
                seen += 1;
                if md.mode() & 0o070 != 0o040 || md.gid() != GID_SHARED {
                    return Err(format!(
                        "data segment {} is {:o} gid {}: want group read-only for {GID_SHARED}",
                        p.display(),
                        md.mode() & 0o7777,
                        md.gid()
                    ));
                }
            }
        }
        if seen == 0 {
            return Err("no data segment of the publisher found".into());
        }
        Ok(())
    }
}

impl Drop for World {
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

/// The whole payload must arrive intact; compared as JSON text (shortest round-trip floats,
/// so equal text means bit-equal numbers).
fn check_fix_line(line: &str) -> Result<(), String> {
    let s: shm_protocol::FixSummary =
        serde_json::from_str(line).map_err(|e| format!("not a fix: {line:?} ({e})"))?;
    let want = serde_json::to_string(&make_fix(s.seq).summary()).unwrap();
    if line != want {
        return Err(format!("payload mismatch:\n got {line}\nwant {want}"));
    }
    Ok(())
}

fn expect_fixes(sub: &Proc, n: usize) -> Result<(), String> {
    let first = sub.line()?;
    if !first.starts_with("SUBSCRIBED") {
        return Err(format!("{}: {first}", sub.name));
    }
    if !first.contains(&format!("Some({GID_SHARED})")) {
        return Err(format!(
            "{}: should have found group {GID_SHARED} from the setgid root: {first}",
            sub.name
        ));
    }
    for _ in 0..n {
        let line = sub.line()?;
        check_fix_line(&line)?;
    }
    Ok(())
}

/// The daemon runs first; a group member subscribes and receives; an outsider is refused.
fn member_receives_outsider_refused() -> Result<(), String> {
    let world = World::new("a", false);
    let service = "wifiloc-perm-test/pose";
    let gid = GID_SHARED.to_string();
    let mut args = world.args(service);
    args.push(&gid);
    let mut publisher = spawn_as("publisher", DAEMON, "--child-publisher", &args);
    let ready = publisher.line()?;
    if ready != format!("READY Some({GID_SHARED})") {
        return Err(format!("publisher: {ready}"));
    }
    let mut sargs = world.args(service);
    sargs.push("3");
    let mut member = spawn_as("member", MEMBER, "--child-subscriber", &sargs);
    expect_fixes(&member, 3)?;
    match member.wait_exit()? {
        0 => {}
        c => return Err(format!("member exited with {c}")),
    }
    let mut outsider = spawn_as("outsider", OUTSIDER, "--child-subscriber", &sargs);
    let line = outsider.line()?;
    let code = outsider.wait_exit()?;
    if code != 1 || !line.starts_with("ERROR: ") || !line.contains("not allowed to subscribe") {
        return Err(format!(
            "outsider should fail with a clear error, got exit {code}: {line}"
        ));
    }
    if !line.contains(&format!("group {GID_SHARED}")) {
        return Err(format!("the error should name the group to join: {line}"));
    }
    if std::env::var_os("WIFILOC_TEST_VERBOSE").is_some() {
        for (p, md) in world.files() {
            println!(
                "  {:o} {}:{} {}",
                md.mode() & 0o7777,
                md.uid(),
                md.gid(),
                p.display()
            );
        }
    }
    world.check_no_world_access()?;
    world.check_data_segment_read_only()?;
    match publisher.wait_exit()? {
        0 => Ok(()),
        c => Err(format!("publisher exited with {c}")),
    }
}

/// The subscriber starts first: it does not create the services but waits; the daemon
/// creates them later and the subscriber connects and gets its fixes.
fn member_first_then_daemon() -> Result<(), String> {
    let world = World::new("b", true);
    let service = "wifiloc-perm-test/pose";
    let mut sargs = world.args(service);
    sargs.push("3");
    let mut member = spawn_as("member", MEMBER, "--child-subscriber", &sargs);
    let first = member.line()?;
    if first != "WAITING" {
        return Err(format!("member should wait for the daemon: {first}"));
    }
    let services = StdPath::new(&world.root).join("services");
    if std::fs::read_dir(&services).is_ok_and(|mut d| d.next().is_some()) {
        return Err("the waiting member must not create the service".into());
    }
    let gid = GID_SHARED.to_string();
    let mut args = world.args(service);
    args.push(&gid);
    let mut publisher = spawn_as("publisher", DAEMON, "--child-publisher", &args);
    let ready = publisher.line()?;
    if !ready.starts_with("READY") {
        return Err(format!("publisher: {ready}"));
    }
    let subscribed = member.line()?;
    if !subscribed.starts_with("SUBSCRIBED") {
        return Err(format!("member: {subscribed}"));
    }
    for _ in 0..3 {
        let line = member.line()?;
        check_fix_line(&line)?;
    }
    match member.wait_exit()? {
        0 => {}
        c => return Err(format!("member exited with {c}")),
    }
    world.check_no_world_access()?;
    match publisher.wait_exit()? {
        0 => Ok(()),
        c => Err(format!("publisher exited with {c}")),
    }
}

/// The sharing window, made long on purpose: while the member connects, every connection
/// file (whichever side created it) is kept unreadable for the group, as right after
/// iceoryx2 created it and before its owner's chmod. The first connection attempts fail and
/// iceoryx2 alone retries only when the port lists change: both sides must heal their data
/// path once the files are shared, and the member must receive fixes.
fn member_heals_after_late_share() -> Result<(), String> {
    let world = World::new("d", true);
    let service = "wifiloc-perm-test/pose";
    let gid = GID_SHARED.to_string();
    let mut args = world.args(service);
    args.push(&gid);
    let mut publisher = spawn_as("publisher", DAEMON, "--child-publisher", &args);
    let ready = publisher.line()?;
    if ready != format!("READY Some({GID_SHARED})") {
        return Err(format!("publisher: {ready}"));
    }
    let mut sargs = world.args(service);
    sargs.push("3");
    let mut member = spawn_as("member", MEMBER, "--child-subscriber", &sargs);
    let t0 = Instant::now();
    let mut hidden = std::collections::BTreeMap::new();
    while t0.elapsed() < Duration::from_millis(1500) {
        for (p, md) in world.files() {
            let mode = md.mode() & 0o7777;
            if p.to_string_lossy().ends_with(".connection") && mode & 0o070 != 0 {
                // a file vanishing meanwhile is fine
                let _ =
                    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode & !0o070));
                hidden.insert(p, mode);
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    if hidden.is_empty() {
        return Err("no connection file appeared while the member connected".into());
    }
    // now share them, as their owners would have (and later do on their own)
    for (p, mode) in &hidden {
        let _ = std::fs::set_permissions(p, std::fs::Permissions::from_mode(*mode));
    }
    let first = member.line()?;
    if !first.starts_with("SUBSCRIBED") {
        return Err(format!("member: {first}"));
    }
    for _ in 0..3 {
        let line = member.line()?;
        check_fix_line(&line)?;
    }
    println!(
        "  member received after {:.1?} ({} connection file(s) hidden for 1.5 s)",
        t0.elapsed(),
        hidden.len()
    );
    match member.wait_exit()? {
        0 => {}
        c => return Err(format!("member exited with {c}")),
    }
    match publisher.wait_exit()? {
        0 => Ok(()),
        c => Err(format!("publisher exited with {c}")),
    }
}

/// Control: a daemon that does not share (iceoryx2's owner-only default) cannot serve a
/// subscriber of another user, even one in its group; the subscriber fails, it does not hang.
fn without_sharing_member_fails() -> Result<(), String> {
    let world = World::new("c", true);
    let service = "wifiloc-perm-test/pose";
    let mut args = world.args(service);
    args.push("off");
    let mut publisher = spawn_as("publisher", DAEMON, "--child-publisher", &args);
    let ready = publisher.line()?;
    if ready != "READY None" {
        return Err(format!("publisher: {ready}"));
    }
    let mut sargs = world.args(service);
    sargs.push("1");
    let mut member = spawn_as("member", MEMBER, "--child-subscriber", &sargs);
    let line = member.line()?;
    let code = member.wait_exit()?;
    if code == 0 || !line.starts_with("ERROR: ") {
        return Err(format!(
            "without sharing the member must fail, got exit {code}: {line}"
        ));
    }
    println!("  (control) member without sharing: {line}");
    match publisher.wait_exit()? {
        0 => Ok(()),
        c => Err(format!("publisher exited with {c}")),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    set_log_level_from_env_or(LogLevel::Fatal);
    match args.get(1).map(String::as_str) {
        Some("--child-publisher") => return child_publisher(&args[2..]),
        Some("--child-subscriber") => return child_subscriber(&args[2..]),
        _ => {}
    }
    if rustix::process::geteuid().as_raw() != 0 {
        println!(
            "shm_permissions: SKIPPED: needs root to run peers as different users (CI runs as root)"
        );
        return ExitCode::SUCCESS;
    }
    // The children re-exec this binary as other users: it must be reachable by them.
    let exe = std::env::current_exe().unwrap();
    for dir in exe.ancestors().skip(1) {
        if let Ok(md) = std::fs::metadata(dir)
            && md.permissions().mode() & 0o001 == 0
        {
            println!(
                "shm_permissions: SKIPPED: {} is not searchable by other users (mode {:o}), so the test binary cannot run as them",
                dir.display(),
                md.permissions().mode() & 0o7777
            );
            return ExitCode::SUCCESS;
        }
    }
    std::thread::spawn(|| {
        std::thread::sleep(RUN_TIMEOUT);
        eprintln!("watchdog: shm_permissions did not finish within {RUN_TIMEOUT:?}");
        std::process::exit(2);
    });
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, TestFn); 4] = [
        (
            "member_receives_outsider_refused",
            member_receives_outsider_refused,
        ),
        ("member_first_then_daemon", member_first_then_daemon),
        (
            "member_heals_after_late_share",
            member_heals_after_late_share,
        ),
        ("without_sharing_member_fails", without_sharing_member_fails),
    ];
    common::run_cases("shm_permissions", filter.as_deref(), &tests)
}
