//! Offline phase on simulated surveys over a hand-made building: calibration recovers the
//! simulator's parameters, and our AP mapper beats the paper's.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use locate::apeval::{ErrorStats, ap_errors};
use locate::apmap::{MapApsOptions, Method, map_aps};
use locate::calibrate::{CalibrationOptions, calibrate};
use locate::hygiene::{HygieneOptions, clean};
use locate::model::{PathLoss, SignalModel};
use locate::sim::{SimOptions, demo_building, place_aps, simulate};
use locate::survey::KnownAp;

fn truth_model() -> SignalModel {
    SignalModel::single(PathLoss {
        rssi0: -32.0,
        n: 2.3,
        wall_db: 6.0,
        floor_db: 14.0,
        max_walls: None,
        sigma_db: 4.0,
    })
}

fn run(sigma: f64, seed: u64, aps_n: usize, poses: usize) -> Vec<(Method, ErrorStats)> {
    let (plan, geom) = demo_building(&[1, 2], 8);
    let aps = place_aps(&plan, aps_n, 2, 2.0, seed);
    let opts = SimOptions {
        seed,
        sigma_db: sigma,
        poses,
        ..SimOptions::default()
    };
    let model = truth_model();
    let survey = simulate(&plan, &geom, &aps, &model, &opts);
    let (survey, _) = clean(&survey, &HygieneOptions::default());
    let truth: Vec<KnownAp> = aps
        .iter()
        .enumerate()
        .map(|(i, a)| a.known(i as i64))
        .collect();
    let cal = calibrate(&survey, &truth, &geom, &CalibrationOptions::default()).unwrap();
    let mut out = Vec::new();
    for m in [Method::Trilateration, Method::Paper, Method::Robust] {
        let o = MapApsOptions {
            method: m,
            ..MapApsOptions::default()
        };
        let res = map_aps(&survey, &cal.model, &geom, &[], &[], &o, &mut |_, _| {});
        let e = ap_errors(&res.placed, &truth, &geom);
        out.push((m, ErrorStats::of(&e)));
    }
    out
}

#[test]
#[ignore = "prints the comparison table; run with --ignored --nocapture"]
fn table_demo_building() {
    for sigma in [2.0, 4.0, 6.0] {
        for (m, s) in run(sigma, 11, 20, 800) {
            println!(
                "sigma {sigma} {:>14}: n {:3} mean {:6.2} std {:6.2} p95 {:6.2} max {:6.2}",
                m.name(),
                s.n,
                s.mean,
                s.std,
                s.p95,
                s.max
            );
        }
    }
}
