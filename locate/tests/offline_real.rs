//! Offline phase on the real ShanghaiTech building (skipped with a message when the shared
//! data is absent): calibration and AP mapping on the real survey, and the estimator
//! comparison on simulated surveys over the real building.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use locate::apeval::{ErrorStats, ap_errors};
use locate::apmap::{MapApsOptions, Method, map_aps};
use locate::calibrate::{CalibrationOptions, calibrate};
use locate::geometry::MapGeometry;
use locate::hygiene::{HygieneOptions, clean};
use locate::model::{PathLoss, SignalModel};
use locate::sim::{SimOptions, place_aps, plan_from_map, simulate};
use locate::survey::{KnownAp, known_aps_from_map, survey_from_map};
use osmag::{Map, MapOptions};

fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/shanghaitech");
    if d.join("wifi_data.osm").exists() {
        Some(d)
    } else {
        println!("SKIP: {} not present", d.display());
        None
    }
}

#[test]
#[ignore = "real-data report; run with --release --ignored --nocapture"]
fn real_survey_report() {
    let Some(dir) = data_dir() else { return };
    let t0 = Instant::now();
    let map = Map::from_file(&dir.join("wifi_data.osm"), &MapOptions::default()).unwrap();
    let t_load = t0.elapsed();
    let geom = MapGeometry(&map);
    let raw = survey_from_map(&map);
    let (survey, hyg) = clean(&raw, &HygieneOptions::default());
    println!(
        "poses {} readings {} hygiene {hyg:?}",
        survey.poses.len(),
        raw.reading_count()
    );
    let known: Vec<KnownAp> = known_aps_from_map(&map)
        .into_iter()
        .filter(|a| a.learn)
        .collect();
    let t1 = Instant::now();
    let cal = calibrate(&survey, &known, &geom, &CalibrationOptions::default()).unwrap();
    println!("calibration ({:?}): {:?}", t1.elapsed(), cal.model.default);
    println!("stats {:?}", cal.stats);
    for (b, st) in &cal.per_band {
        println!("  band {b:?}: {:?} {st:?}", cal.model.for_band(Some(*b)));
    }
    let exclude: Vec<_> = known
        .iter()
        .flat_map(|a| a.bssids.iter().map(|b| b.0))
        .collect();
    let declared: Vec<Vec<_>> = known
        .iter()
        .map(|a| a.bssids.iter().map(|b| b.0).collect())
        .collect();
    for m in [Method::Paper, Method::Robust] {
        let t2 = Instant::now();
        let res = map_aps(
            &survey,
            &cal.model,
            &geom,
            &declared,
            &exclude,
            &MapApsOptions {
                method: m,
                ..Default::default()
            },
            &mut |_, _| {},
        );
        println!(
            "{}: placed {} skipped {} in {:?} (load {:?})",
            m.name(),
            res.placed.len(),
            res.skipped.len(),
            t2.elapsed(),
            t_load
        );
    }
    // Leave-one-out on the learn APs: calibrate without AP i, then place AP i.
    for m in [Method::Trilateration, Method::Paper, Method::Robust] {
        let mut errs = Vec::new();
        for i in 0..known.len() {
            let others: Vec<KnownAp> = known
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, a)| a.clone())
                .collect();
            let cal = calibrate(&survey, &others, &geom, &CalibrationOptions::default()).unwrap();
            let declared = vec![known[i].bssids.iter().map(|b| b.0).collect::<Vec<_>>()];
            let exclude: Vec<_> = others
                .iter()
                .flat_map(|a| a.bssids.iter().map(|b| b.0))
                .collect();
            let sub = locate::survey::Survey {
                poses: survey
                    .poses
                    .iter()
                    .map(|p| {
                        let mut p = p.clone();
                        p.readings.retain(|r| known[i].has(r.bssid));
                        p
                    })
                    .collect(),
            };
            let res = map_aps(
                &sub,
                &cal.model,
                &geom,
                &declared,
                &exclude,
                &MapApsOptions {
                    method: m,
                    ..Default::default()
                },
                &mut |_, _| {},
            );
            let e = ap_errors(&res.placed, &known[i..=i], &geom);
            errs.extend(e);
        }
        let s = ErrorStats::of(&errs);
        println!(
            "leave-one-out learn APs {:>14}: n {} mean {:.2} std {:.2} p95 {:.2} max {:.2}",
            m.name(),
            s.n,
            s.mean,
            s.std,
            s.p95,
            s.max
        );
    }
}

/// The simulator's truth model for the comparison (close to what the real survey calibrates to).
fn sim_truth(sigma: f64) -> SignalModel {
    SignalModel::single(PathLoss {
        rssi0: -30.0,
        n: 2.5,
        wall_db: 5.0,
        floor_db: 15.0,
        max_walls: None,
        sigma_db: sigma,
    })
}

#[test]
#[ignore = "simulated comparison table over the real building; run with --release --ignored --nocapture"]
fn simulated_comparison_table() {
    let Some(dir) = data_dir() else { return };
    let map = Map::from_file(&dir.join("base_map.osm"), &MapOptions::default()).unwrap();
    let geom = MapGeometry(&map);
    let plan = plan_from_map(&map);
    println!(
        "plan: {} areas, {} doors",
        plan.areas.len(),
        plan.doors.len()
    );
    println!("| σ (dB) | method | n | mean | std | p95 | max |");
    println!("|---|---|---|---|---|---|---|");
    let sigmas: Vec<f64> = std::env::var("SIGMAS")
        .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|_| vec![2.0, 4.0, 6.0]);
    // OFFSETS=1 turns on the robust method's transmit-power offsets (off by default).
    let offsets = std::env::var("OFFSETS").is_ok();
    for sigma in sigmas {
        let mut all: Vec<(Method, Vec<f64>)> = vec![
            (Method::Trilateration, vec![]),
            (Method::Paper, vec![]),
            (Method::Robust, vec![]),
        ];
        for seed in [1u64, 2, 3] {
            let aps = place_aps(&plan, 48, 5, 2.0, seed);
            let truth: Vec<KnownAp> = aps
                .iter()
                .enumerate()
                .map(|(i, a)| a.known(i as i64))
                .collect();
            let model = sim_truth(sigma);
            let opts = SimOptions {
                seed,
                sigma_db: sigma,
                poses: 1500,
                ..SimOptions::default()
            };
            let survey = simulate(&plan, &geom, &aps, &model, &opts);
            let (survey, _) = clean(&survey, &HygieneOptions::default());
            // Calibrate from 11 "learn" APs, map the rest.
            let learn = &truth[..11];
            let cal = calibrate(&survey, learn, &geom, &CalibrationOptions::default()).unwrap();
            let exclude: Vec<_> = learn
                .iter()
                .flat_map(|a| a.bssids.iter().map(|b| b.0))
                .collect();
            for (m, errs) in all.iter_mut() {
                let res = map_aps(
                    &survey,
                    &cal.model,
                    &geom,
                    &[],
                    &exclude,
                    &{
                        let mut o = MapApsOptions {
                            method: *m,
                            ..Default::default()
                        };
                        o.robust.fit_offsets = offsets;
                        o
                    },
                    &mut |_, _| {},
                );
                errs.extend(ap_errors(&res.placed, &truth[11..], &geom));
            }
        }
        for (m, errs) in &all {
            let s = ErrorStats::of(errs);
            println!(
                "| {sigma} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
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
