//! `eval --reference`: another run's per-point output in the same table, and every method compared
//! with it point by point — through the real binary, on a simulated survey of the demo building.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{demo_map, num, ok_json, wifiloc};
use serde_json::Value;

#[test]
fn a_reference_run_is_tabled_and_compared_point_by_point() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (survey, fixes, shifted, broken) = (p("s.osm"), p("a.jsonl"), p("ref.json"), p("bad.json"));
    let demo = demo_map();
    let out = wifiloc(&[
        "simulate",
        "--map",
        demo.to_str().unwrap(),
        "--random-aps",
        "8",
        "--learn-aps",
        "8",
        "--poses",
        "40",
        "--seed",
        "3",
        "--out",
        &survey,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let eval = [
        "eval", "--aps", &survey, "--test", &survey, "--method", "paper", "--json",
    ];

    // A run compared with its own fixes: the reference row has the same statistics and every
    // point agrees to the centimetre.
    let own = ok_json(&[&eval[..], &["--fixes", &fixes]].concat());
    let n = num(&own, "n");
    assert!(n >= 30.0, "{own}");
    let both = ok_json(&[&eval[..], &["--reference", &fixes]].concat());
    let rows = both.as_array().expect("reference row + method row");
    assert_eq!(rows.len(), 2, "{both}");
    assert!(
        rows[0]["method"]
            .as_str()
            .unwrap()
            .starts_with("reference: a.jsonl"),
        "{both}"
    );
    assert!(
        (num(&rows[0], "mean_m") - num(&own, "mean_m")).abs() < 1e-6,
        "{both}"
    );
    let agree = &rows[1]["agreement"];
    assert_eq!(num(agree, "n"), n, "{agree}");
    assert_eq!(num(agree, "within_5cm"), n, "{agree}");
    assert!(
        rows[0].get("agreement").is_none(),
        "the reference is not compared with itself"
    );

    // The authors' format, every fix moved 1e-5° north (≈ 1.11 m): nothing agrees to 0.5 m
    // and the median distance is the shift.
    let mut entries = Vec::new();
    for line in std::fs::read_to_string(&fixes).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        if v["lat"].is_null() {
            continue;
        }
        entries.push(format!(
            "\"fingerprint_point_{}\": {{\"pred\": [{}, {}], \"level\": {}, \"t\": 0.5}}",
            v["id"],
            num(&v, "lon"),
            num(&v, "lat") + 1e-5,
            v["level"]
        ));
    }
    std::fs::write(&shifted, format!("{{{}}}", entries.join(",\n"))).unwrap();
    let moved = ok_json(
        &[
            &eval[..],
            &["--reference", &shifted, "--reference-label", "authors"],
        ]
        .concat(),
    );
    let rows = moved.as_array().unwrap();
    assert_eq!(rows[0]["method"], "authors");
    assert_eq!(num(&rows[0], "median_solve_us"), 0.5e6, "{moved}");
    let agree = &rows[1]["agreement"];
    assert_eq!(num(agree, "within_50cm"), 0.0, "{agree}");
    assert!((num(agree, "median_m") - 1.11).abs() < 0.05, "{agree}");
    assert_eq!(num(agree, "same_level"), num(agree, "n"), "{agree}");

    // A broken reference: non-zero exit, the file and the entry named, nothing printed on stdout.
    std::fs::write(&broken, "{\"fingerprint_point_1\": {\"pred\": [121.5]}}").unwrap();
    let out = wifiloc(&[&eval[..], &["--reference", &broken]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("bad.json") && stderr.contains("fingerprint_point_1"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty(), "no half-printed table");
}
