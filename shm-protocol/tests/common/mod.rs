//! The driver side shared by the `harness = false` process tests: child processes with line-wise
//! stdout and watchdogs, and the loop that runs the named cases.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Longest a child may take for one line of output or to exit.
pub const CHILD_TIMEOUT: Duration = Duration::from_secs(30);

/// A spawned peer; killed when dropped, so a failed case never leaves it running.
pub struct Proc {
    /// Name for messages.
    pub name: &'static str,
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Proc {
    /// Spawns `cmd` with piped stdin/stdout (stderr inherited) and reads its stdout by line.
    pub fn spawn(name: &'static str, mut cmd: Command) -> Proc {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Proc {
            name,
            child,
            lines: rx,
        }
    }

    /// The next stdout line, or an error after [`CHILD_TIMEOUT`].
    pub fn line(&self) -> Result<String, String> {
        self.lines.recv_timeout(CHILD_TIMEOUT).map_err(|e| {
            format!(
                "{}: no output line within {CHILD_TIMEOUT:?} ({e})",
                self.name
            )
        })
    }

    /// Closes the child's stdin (the children stop when it closes).
    pub fn close_stdin(&mut self) {
        drop(self.child.stdin.take());
    }

    /// Closes stdin and waits for exit with a watchdog; returns the exit code (a hung child is
    /// killed and reported as an error).
    pub fn wait_exit(&mut self) -> Result<i32, String> {
        self.close_stdin();
        let t0 = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().map_err(|e| e.to_string())? {
                return status
                    .code()
                    .ok_or_else(|| format!("{} killed by a signal: {status}", self.name));
            }
            if t0.elapsed() > CHILD_TIMEOUT {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return Err(format!("{} hung; killed by watchdog", self.name));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// [`Proc::wait_exit`], insisting on exit code 0.
    pub fn finish(mut self) -> Result<(), String> {
        match self.wait_exit()? {
            0 => Ok(()),
            c => Err(format!("{} exited with code {c}", self.name)),
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// One driver-side test case.
pub type TestFn = fn() -> Result<(), String>;

/// Runs the cases whose names contain `filter` (all without one), like libtest's output;
/// failure if any failed.
pub fn run_cases(suite: &str, filter: Option<&str>, tests: &[(&str, TestFn)]) -> ExitCode {
    let mut failed = 0;
    let mut ran = 0;
    for (name, test) in tests {
        if filter.is_some_and(|f| !name.contains(f)) {
            continue;
        }
        ran += 1;
        let t0 = Instant::now();
        match test() {
            Ok(()) => println!("test {name} ... ok ({:.0?})", t0.elapsed()),
            Err(e) => {
                failed += 1;
                println!("test {name} ... FAILED\n  {e}");
            }
        }
    }
    println!("{suite}: {ran} run, {failed} failed");
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
