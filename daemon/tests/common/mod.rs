//! Helpers shared by the binary-level tests: run `wifiloc` (with the developer's log filter
//! removed, so output is what a user sees) and read its JSON.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// The built-in demo building the tests simulate on.
pub fn demo_map() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo_building.osm")
}

/// Runs the binary under test.
pub fn wifiloc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wifiloc"))
        .args(args)
        .env_remove("WIFILOC_LOG")
        .output()
        .expect("run wifiloc")
}

/// Runs the binary and insists it succeeds.
pub fn ok(args: &[&str]) -> Output {
    let out = wifiloc(args);
    assert!(
        out.status.success(),
        "wifiloc {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs the binary, insists it succeeds and parses its stdout as one JSON value.
pub fn ok_json(args: &[&str]) -> Value {
    let out = ok(args);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "wifiloc {args:?}: stdout is not one JSON value ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A number field, or a failure naming the field and the object.
pub fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("missing number {k:?} in {v}"))
}
