//! The whole offline → online pipeline through the real binary, on the shipped demo building:
//! `simulate` a survey, `calibrate`, `map-aps` (which stores the model in the map), `map info`
//! on the result, then `eval` of fresh simulated scans against the AP map the pipeline wrote.
//! Everything is seeded, so the numbers are reproducible; the bounds are loose enough to hold for
//! any sane estimator and tight enough to fail if a stage is broken or mis-wired.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;

use common::{demo_map, ok_json, wifiloc};
use serde_json::Value;

fn f(v: &Value, k: &str) -> f64 {
    common::num(v, k)
}

struct Files {
    _dir: tempfile::TempDir,
    survey: String,
    truth: String,
    aps: String,
    test: String,
}

fn files() -> Files {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    Files {
        survey: p("survey.osm"),
        truth: p("truth.osm"),
        aps: p("aps.osm"),
        test: p("test.osm"),
        _dir: dir,
    }
}

fn simulate_survey(fs: &Files) {
    let map = demo_map();
    let out = wifiloc(&[
        "simulate",
        "--map",
        map.to_str().unwrap(),
        "--random-aps",
        "8",
        "--learn-aps",
        "4",
        "--poses",
        "400",
        "--seed",
        "1",
        "--out",
        &fs.survey,
        "--truth-out",
        &fs.truth,
    ]);
    assert!(
        out.status.success(),
        "simulate: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn survey_to_ap_map_to_fixes() {
    let fs = files();
    simulate_survey(&fs);

    // Calibration on the 4 learn APs comes back near the simulator's truth
    // (rssi0 −30 dBm, n 2.5, 5 dB per wall, 15 dB per floor, σ 4 dB).
    let cal = ok_json(&["calibrate", "--survey", &fs.survey, "--json"]);
    assert!(
        f(&cal, "los_pairs") > 50.0 && f(&cal, "nlos_pairs") > 50.0,
        "{cal}"
    );
    assert!((f(&cal, "rssi0") + 30.0).abs() < 3.0, "{cal}");
    assert!((f(&cal, "n") - 2.5).abs() < 0.5, "{cal}");
    assert!((f(&cal, "wall_db") - 5.0).abs() < 2.5, "{cal}");
    assert!(
        f(&cal, "residual_db") > 2.0 && f(&cal, "residual_db") < 8.0,
        "{cal}"
    );

    // The other 4 APs are placed, close to where the simulator put them.
    let mapped = ok_json(&[
        "map-aps", "--survey", &fs.survey, "--out", &fs.aps, "--truth", &fs.truth, "--json",
    ]);
    assert_eq!(mapped["placed"].as_array().unwrap().len(), 4, "{mapped}");
    let err = &mapped["truth_error_m"];
    assert_eq!(f(err, "n"), 4.0, "{mapped}");
    assert!(f(err, "mean") < 4.0, "AP error too large: {err}");

    // The written map holds all 8 APs (4 learn APs kept as they were), and the model tags.
    let info = ok_json(&["map", "info", &fs.aps, "--json"]);
    assert_eq!(f(&info, "aps"), 8.0, "{info}");
    assert_eq!(f(&info, "learn_aps"), 4.0, "{info}");
    let xml = std::fs::read_to_string(&fs.aps).unwrap();
    assert!(
        xml.contains(locate::model::tags::RSSI0),
        "model tags missing"
    );
    assert!(xml.contains("wifiloc:cov_m2"), "covariance tags missing");

    // The compact form: same APs, no fingerprints, a fraction of the size.
    let compact = format!("{}.compact.osm", fs.aps);
    ok_json(&[
        "map-aps",
        "--survey",
        &fs.survey,
        "--out",
        &compact,
        "--drop-fingerprints",
        "--json",
    ]);
    let cinfo = ok_json(&["map", "info", &compact, "--json"]);
    assert_eq!(f(&cinfo, "aps"), 8.0, "{cinfo}");
    assert_eq!(f(&cinfo, "fingerprints"), 0.0, "{cinfo}");
    assert_eq!(
        f(&cinfo, "areas"),
        f(&info, "areas"),
        "building kept: {cinfo}"
    );
    let size = |p: &str| std::fs::metadata(p).unwrap().len();
    assert!(
        size(&compact) * 5 < size(&fs.aps),
        "compact map is not compact"
    );

    // Fresh scans elsewhere (another seed) against the AP map the pipeline wrote. The online
    // phase has no survey here: it must use the model map-aps stored in the map.
    let map = demo_map();
    let out = wifiloc(&[
        "simulate",
        "--map",
        map.to_str().unwrap(),
        "--aps",
        &fs.truth,
        "--learn-aps",
        "0",
        "--poses",
        "60",
        "--seed",
        "7",
        "--out",
        &fs.test,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = ok_json(&["eval", "--aps", &fs.aps, "--test", &fs.test, "--json"]);
    let centroid = ok_json(&[
        "eval", "--aps", &fs.aps, "--test", &fs.test, "--method", "centroid", "--json",
    ]);
    assert!(f(&ours, "n") >= 50.0, "{ours}");
    assert_eq!(f(&ours, "no_fix"), 0.0, "{ours}");
    assert!(f(&ours, "mean_m") < 4.5, "ours: {ours}");
    assert!(f(&ours, "floor_accuracy") >= 0.9, "ours: {ours}");
    assert!(
        f(&ours, "mean_m") < f(&centroid, "mean_m"),
        "ours {ours} vs centroid {centroid}"
    );
}

#[test]
fn a_map_without_fingerprints_is_refused_and_nothing_is_written() {
    let fs = files();
    let map = demo_map();
    for cmd in [
        vec!["calibrate", "--survey", map.to_str().unwrap()],
        vec![
            "map-aps",
            "--survey",
            map.to_str().unwrap(),
            "--out",
            &fs.aps,
        ],
    ] {
        let out = wifiloc(&cmd);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{cmd:?} must fail");
        assert!(
            stderr.contains("demo_building.osm"),
            "names the file: {stderr}"
        );
        assert!(
            stderr.contains("fingerprint"),
            "says what is missing: {stderr}"
        );
    }
    assert!(!Path::new(&fs.aps).exists(), "no half-written output");
}

#[test]
fn a_broken_survey_names_file_line_and_column() {
    let fs = files();
    std::fs::write(
        &fs.survey,
        "<osm version=\"0.6\">\n  <node id=\"1\" lat=\"31\"\n</osm>\n",
    )
    .unwrap();
    let out = wifiloc(&["calibrate", "--survey", &fs.survey]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("survey.osm:2:"),
        "names file and line: {stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "one clear line: {stderr}");
}
