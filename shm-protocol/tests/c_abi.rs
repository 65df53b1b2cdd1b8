//! The C header `include/wifiloc_pose.h` and the Rust `PoseFix` describe the same bytes.
//!
//! Compiles a probe program against the header with the system C compiler (`$CC`, else `cc`)
//! and, when available, the C++ compiler (`$CXX`, else `c++`), runs it, and compares sizeof,
//! alignof, every field's offset and size, and every constant with the Rust side. Both field
//! lists are also checked for completeness: on each side the field sizes must add up to the
//! struct size, so a field added on one side only fails here.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command;

use shm_protocol::*;

macro_rules! field {
    ($name:ident) => {{
        let f = PoseFix::default();
        (
            stringify!($name),
            offset_of!(PoseFix, $name),
            std::mem::size_of_val(&f.$name),
        )
    }};
}

/// Every Rust field with (offset, size), in declaration order.
fn rust_fields() -> Vec<(&'static str, usize, usize)> {
    vec![
        field!(seq),
        field!(stamp_boottime_ns),
        field!(stamp_monotonic_ns),
        field!(stamp_unix_ns),
        field!(window_start_boottime_ns),
        field!(window_end_boottime_ns),
        field!(x_m),
        field!(y_m),
        field!(z_m),
        field!(lat_deg),
        field!(lon_deg),
        field!(alt_m),
        field!(cov_xx),
        field!(cov_xy),
        field!(cov_yy),
        field!(cov_zz),
        field!(residual_rms_db),
        field!(map_hash),
        field!(level),
        field!(level_confidence),
        field!(window_scans),
        field!(aps_used),
        field!(aps_heard),
        field!(reason),
        field!(status),
        field!(reserved),
        field!(abi_version),
        field!(area_name),
    ]
}

/// Integer constants the header must define with the same value as Rust.
fn rust_constants() -> Vec<(&'static str, u64)> {
    let mut v = vec![
        (
            "WIFILOC_POSE_FIX_ABI_VERSION",
            u64::from(POSE_FIX_ABI_VERSION),
        ),
        ("WIFILOC_AREA_NAME_CAPACITY", AREA_NAME_CAPACITY as u64),
        ("WIFILOC_MAP_HASH_LEN", MAP_HASH_LEN as u64),
        ("WIFILOC_HISTORY_SIZE", HISTORY_SIZE as u64),
        (
            "WIFILOC_SUBSCRIBER_MAX_BUFFER_SIZE",
            SUBSCRIBER_MAX_BUFFER_SIZE as u64,
        ),
        (
            "WIFILOC_SUBSCRIBER_BUFFER_SIZE",
            SUBSCRIBER_BUFFER_SIZE as u64,
        ),
        (
            "WIFILOC_SUBSCRIBER_MAX_BORROWED_SAMPLES",
            SUBSCRIBER_MAX_BORROWED_SAMPLES as u64,
        ),
        ("WIFILOC_MAX_PUBLISHERS", MAX_PUBLISHERS as u64),
        ("WIFILOC_MAX_SUBSCRIBERS", MAX_SUBSCRIBERS as u64),
        ("WIFILOC_MAX_NODES", MAX_NODES as u64),
        ("WIFILOC_MAX_NOTIFIERS", MAX_NOTIFIERS as u64),
        ("WIFILOC_MAX_LISTENERS", MAX_LISTENERS as u64),
        ("WIFILOC_EVENT_NEW_FIX", EVENT_NEW_FIX as u64),
        (
            "WIFILOC_EVENT_PUBLISHER_STARTED",
            EVENT_PUBLISHER_STARTED as u64,
        ),
        (
            "WIFILOC_EVENT_PUBLISHER_STOPPED",
            EVENT_PUBLISHER_STOPPED as u64,
        ),
        ("WIFILOC_EVENT_PUBLISHER_DEAD", EVENT_PUBLISHER_DEAD as u64),
        ("WIFILOC_EVENT_ID_MAX", EVENT_ID_MAX as u64),
    ];
    for s in FixStatus::ALL {
        v.push((c_status_name(s), u64::from(u8::from(s))));
    }
    for r in FixReason::ALL {
        v.push((c_reason_name(r), u64::from(u32::from(r))));
    }
    v
}

fn c_status_name(s: FixStatus) -> &'static str {
    match s {
        FixStatus::NoFix => "WIFILOC_FIX_STATUS_NO_FIX",
        FixStatus::Fix => "WIFILOC_FIX_STATUS_FIX",
        FixStatus::Degraded => "WIFILOC_FIX_STATUS_DEGRADED",
    }
}

fn c_reason_name(r: FixReason) -> &'static str {
    // derived from the stable snake_case name, so a new reason needs a header #define
    let upper = format!("WIFILOC_FIX_REASON_{}", r.as_str().to_ascii_uppercase());
    Box::leak(upper.into_boxed_str())
}

/// String constants the header must define identically.
fn rust_strings() -> Vec<(&'static str, &'static str)> {
    vec![
        ("WIFILOC_POSE_FIX_TYPE_NAME", POSE_FIX_TYPE_NAME),
        ("WIFILOC_POSE_SERVICE_NAME", POSE_SERVICE_NAME),
        ("WIFILOC_EVENT_SERVICE_SUFFIX", EVENT_SERVICE_SUFFIX),
        ("WIFILOC_POSE_EVENT_SERVICE_NAME", POSE_EVENT_SERVICE_NAME),
    ]
}

fn probe_source(cpp: bool) -> String {
    let mut s = String::new();
    s.push_str("#include \"wifiloc_pose.h\"\n#include <stdio.h>\n#include <stddef.h>\n");
    if !cpp {
        s.push_str("#include <stdalign.h>\n");
    }
    s.push_str("#define FSIZE(f) sizeof(((wifiloc_pose_fix_t*)0)->f)\n");
    s.push_str("int main(void) {\n");
    s.push_str(
        "  printf(\"struct %zu %zu\\n\", sizeof(wifiloc_pose_fix_t), (size_t)alignof(wifiloc_pose_fix_t));\n",
    );
    for (name, _, _) in rust_fields() {
        s.push_str(&format!(
            "  printf(\"field {name} %zu %zu\\n\", offsetof(wifiloc_pose_fix_t, {name}), FSIZE({name}));\n"
        ));
    }
    for (name, _) in rust_constants() {
        s.push_str(&format!(
            "  printf(\"const {name} %llu\\n\", (unsigned long long)({name}));\n"
        ));
    }
    for (name, _) in rust_strings() {
        s.push_str(&format!("  printf(\"string {name} %s\\n\", {name});\n"));
    }
    s.push_str("  return 0;\n}\n");
    s
}

fn include_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("include")
}

/// Compiles and runs the probe; `None` only when the compiler binary does not exist.
fn run_probe(compiler: &str, cpp: bool, dir: &Path) -> Option<String> {
    let src = dir.join(if cpp { "probe.cpp" } else { "probe.c" });
    let exe = dir.join(if cpp { "probe_cpp" } else { "probe_c" });
    std::fs::write(&src, probe_source(cpp)).unwrap();
    let std_flag = if cpp { "-std=c++11" } else { "-std=c11" };
    let out = match Command::new(compiler)
        .args([std_flag, "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(include_dir())
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .output()
    {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
        Err(e) => panic!("cannot run {compiler}: {e}"),
    };
    assert!(
        out.status.success(),
        "{compiler} failed to compile the header probe:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe).output().unwrap();
    assert!(run.status.success(), "probe exited with {}", run.status);
    Some(String::from_utf8(run.stdout).unwrap())
}

fn check_probe_output(label: &str, out: &str) {
    let mut c_fields: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    let mut c_consts: BTreeMap<&str, u64> = BTreeMap::new();
    let mut c_strings: BTreeMap<&str, &str> = BTreeMap::new();
    let mut c_struct = None;
    for line in out.lines() {
        let mut it = line.splitn(3, ' ');
        match (it.next(), it.next(), it.next()) {
            (Some("struct"), Some(size), Some(align)) => {
                c_struct = Some((
                    size.parse::<usize>().unwrap(),
                    align.parse::<usize>().unwrap(),
                ))
            }
            (Some("field"), Some(name), Some(rest)) => {
                let (off, size) = rest.split_once(' ').unwrap();
                c_fields.insert(name, (off.parse().unwrap(), size.parse().unwrap()));
            }
            (Some("const"), Some(name), Some(v)) => {
                c_consts.insert(name, v.parse().unwrap());
            }
            (Some("string"), Some(name), Some(v)) => {
                c_strings.insert(name, v);
            }
            _ => panic!("{label}: unexpected probe line {line:?}"),
        }
    }

    let (c_size, c_align) = c_struct.expect("probe printed no struct line");
    assert_eq!(c_size, size_of::<PoseFix>(), "{label}: sizeof differs");
    assert_eq!(c_align, align_of::<PoseFix>(), "{label}: alignof differs");

    let mut c_sum = 0;
    for (name, off, size) in rust_fields() {
        let (c_off, c_sz) = c_fields[name];
        assert_eq!(
            c_off, off,
            "{label}: offset of {name} differs (C {c_off}, Rust {off})"
        );
        assert_eq!(
            c_sz, size,
            "{label}: size of {name} differs (C {c_sz}, Rust {size})"
        );
        c_sum += c_sz;
    }
    assert_eq!(
        c_sum, c_size,
        "{label}: C field sizes do not add up to sizeof: the header has a field or padding the Rust list lacks"
    );

    for (name, v) in rust_constants() {
        assert_eq!(c_consts[name], v, "{label}: constant {name} differs");
    }
    for (name, v) in rust_strings() {
        assert_eq!(c_strings[name], v, "{label}: string {name} differs");
    }
}

#[test]
fn rust_fields_cover_struct_without_overlap() {
    let mut fields = rust_fields();
    fields.sort_by_key(|f| f.1);
    let mut expected_offset = 0;
    for (name, off, size) in &fields {
        assert_eq!(*off, expected_offset, "gap or overlap before {name}");
        expected_offset += size;
    }
    assert_eq!(
        expected_offset,
        size_of::<PoseFix>(),
        "Rust field list incomplete or trailing padding"
    );
    assert_eq!(size_of::<PoseFix>(), 264);
    assert_eq!(align_of::<PoseFix>(), 8);
}

#[test]
fn c_header_matches_rust_layout() {
    let dir = tempfile::tempdir().unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = run_probe(&cc, false, dir.path()).unwrap_or_else(|| {
        panic!("C compiler {cc:?} not found; install gcc or set CC (the ABI check needs it)")
    });
    check_probe_output("C", &out);
}

#[test]
fn cpp_header_matches_rust_layout() {
    let dir = tempfile::tempdir().unwrap();
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    match run_probe(&cxx, true, dir.path()) {
        Some(out) => check_probe_output("C++", &out),
        // the C check above is mandatory; C++ is extra coverage when a compiler exists
        None => eprintln!("skipping C++ header check: {cxx:?} not found"),
    }
}

#[test]
fn probe_detects_a_moved_field() {
    // The comparison must be able to fail: feed it a probe output with one offset shifted.
    let dir = tempfile::tempdir().unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = run_probe(&cc, false, dir.path()).expect("C compiler needed");
    let bad = out.replacen(
        &format!("field level {} ", offset_of!(PoseFix, level)),
        &format!("field level {} ", offset_of!(PoseFix, level) + 4),
        1,
    );
    assert_ne!(bad, out);
    let r = std::panic::catch_unwind(|| check_probe_output("C (tampered)", &bad));
    assert!(r.is_err(), "a moved field must fail the check");
}

/// Values written by C must read back identically in Rust: catches type mismatches (signed vs
/// unsigned, float vs double) that offsets and sizes alone could miss.
#[test]
fn c_written_record_decodes_in_rust() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("writer.c");
    let exe = dir.path().join("writer");
    std::fs::write(
        &src,
        r#"#include "wifiloc_pose.h"
#include <stdio.h>
#include <string.h>
int main(void) {
    wifiloc_pose_fix_t f;
    memset(&f, 0, sizeof f);
    f.seq = 0x0102030405060708ull;
    f.stamp_boottime_ns = 11; f.stamp_monotonic_ns = 12; f.stamp_unix_ns = -13;
    f.window_start_boottime_ns = 14; f.window_end_boottime_ns = 15;
    f.x_m = 1.5; f.y_m = -2.5; f.z_m = 3.25;
    f.lat_deg = 31.1791; f.lon_deg = 121.5901; f.alt_m = -0.75;
    f.cov_xx = 4.0; f.cov_xy = -0.5; f.cov_yy = 9.0; f.cov_zz = 0.125;
    f.residual_rms_db = 2.5;
    for (int i = 0; i < WIFILOC_MAP_HASH_LEN; i++) f.map_hash[i] = (uint8_t)(i * 7);
    f.level = -2; f.level_confidence = 0.75f;
    f.window_scans = 4; f.aps_used = 6; f.aps_heard = 21;
    f.reason = WIFILOC_FIX_REASON_HIGH_RESIDUAL; f.status = WIFILOC_FIX_STATUS_DEGRADED;
    f.abi_version = WIFILOC_POSE_FIX_ABI_VERSION;
    strcpy(f.area_name, "C-side \xc3\xa9");
    const unsigned char *p = (const unsigned char *)&f;
    for (size_t i = 0; i < sizeof f; i++) printf("%02x", p[i]);
    printf("\n");
    return 0;
}
"#,
    )
    .unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(include_dir())
        .arg(&src)
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("C compiler {cc:?} not runnable: {e}"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let hex = String::from_utf8(Command::new(&exe).output().unwrap().stdout).unwrap();
    let hex = hex.trim();
    let bytes: Vec<u8> = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect();
    let f = PoseFix::from_ne_bytes(&bytes).unwrap();
    assert_eq!(f.seq, 0x0102_0304_0506_0708);
    assert_eq!(
        (f.stamp_boottime_ns, f.stamp_monotonic_ns, f.stamp_unix_ns),
        (11, 12, -13)
    );
    assert_eq!(
        (f.window_start_boottime_ns, f.window_end_boottime_ns),
        (14, 15)
    );
    assert_eq!((f.x_m, f.y_m, f.z_m), (1.5, -2.5, 3.25));
    assert_eq!((f.lat_deg, f.lon_deg, f.alt_m), (31.1791, 121.5901, -0.75));
    assert_eq!(
        (f.cov_xx, f.cov_xy, f.cov_yy, f.cov_zz),
        (4.0, -0.5, 9.0, 0.125)
    );
    assert_eq!(f.residual_rms_db, 2.5);
    for (i, b) in f.map_hash.iter().enumerate() {
        assert_eq!(usize::from(*b), i * 7);
    }
    assert_eq!((f.level, f.level_confidence), (-2, 0.75));
    assert_eq!((f.window_scans, f.aps_used, f.aps_heard), (4, 6, 21));
    assert_eq!(f.reason(), Ok(FixReason::HighResidual));
    assert_eq!(f.status(), Ok(FixStatus::Degraded));
    assert_eq!(f.reserved, [0; 3]);
    assert_eq!(f.abi_version, POSE_FIX_ABI_VERSION);
    assert_eq!(f.area_name(), Ok("C-side é"));
}
