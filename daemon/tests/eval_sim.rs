//! `eval --simulate`: every method on the same simulated scans of the demo building, next to the
//! Cramér–Rao bound — through the real binary. Seeded, so the run is reproducible; the bounds
//! are loose enough for any sane estimator and fail if a method is dropped or mis-wired.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{demo_map, ok_json};

#[test]
fn simulated_evaluation_runs_every_method_on_the_same_scans() {
    let demo = demo_map();
    let v = ok_json(&[
        "eval",
        "--aps",
        demo.to_str().unwrap(),
        "--simulate",
        "--json",
    ]);
    let num = |m: &str, k: &str| {
        v[m][k]
            .as_f64()
            .unwrap_or_else(|| panic!("missing {m}.{k} in {v}"))
    };
    let methods = ["robust", "centroid", "paper", "paper_true_model", "knn"];
    let n = num("robust", "n") + num("robust", "no_fix");
    assert!(n >= 250.0, "{v}");
    for m in methods {
        assert_eq!(
            num(m, "n") + num(m, "no_fix"),
            n,
            "{m} saw other scans: {v}"
        );
        assert!(num(m, "mean_m") > 0.5, "{m} is implausibly exact: {v}");
    }
    assert!(num("robust", "mean_m") < num("paper", "mean_m"), "{v}");
    assert!(num("robust", "mean_m") < num("centroid", "mean_m"), "{v}");
    assert!(num("robust", "floor_accuracy") >= 0.95, "{v}");
    let crb = v["crb_rmse_m"].as_f64().unwrap();
    let ratio = v["rmse_over_crb"].as_f64().unwrap();
    assert!(crb > 0.5 && crb < 20.0, "{v}");
    assert!(ratio > 0.5 && ratio < 3.0, "{v}");
}
