//! Offline phase end to end on the shipped fixture `office.osm` (a two-level office loaded
//! through the real osmAG parser): the simulator's survey survives the dataset's XML form,
//! calibration recovers the simulator's parameters, and our AP mapper beats the paper's.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use locate::apeval::{ErrorStats, ap_errors};
use locate::apmap::{MapApsOptions, Method, SkipReason, map_aps};
use locate::calibrate::{CalibrationError, CalibrationOptions, calibrate};
use locate::geometry::{Geometry, MapGeometry, SegmentGeometry};
use locate::hygiene::{HygieneOptions, clean};
use locate::model::{PathLoss, SignalModel};
use locate::selfcal::{SelfCalOptions, self_calibrate};
use locate::sim::{SimAp, SimOptions, place_aps, plan_from_map, simulate};
use locate::survey::{KnownAp, Survey, fingerprint_node_xml, survey_from_map};
use osmag::{Map, MapOptions};

fn office() -> Map {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/office.osm");
    Map::from_file(&p, &MapOptions::default()).expect("fixture loads")
}

fn truth_model() -> SignalModel {
    SignalModel::single(PathLoss {
        rssi0: -30.0,
        n: 2.5,
        wall_db: 5.0,
        floor_db: 15.0,
        max_walls: None,
        sigma_db: 4.0,
    })
}

fn known(aps: &[SimAp]) -> Vec<KnownAp> {
    aps.iter()
        .enumerate()
        .map(|(i, a)| a.known(i as i64))
        .collect()
}

#[test]
fn plan_of_the_fixture_has_every_room_and_door() {
    let map = office();
    let plan = plan_from_map(&map);
    assert_eq!(plan.areas.len(), 26);
    assert_eq!(plan.doors.len(), 24);
}

#[test]
fn simulated_survey_round_trips_through_the_dataset_xml() {
    let map = office();
    let geom = MapGeometry(&map);
    let plan = plan_from_map(&map);
    let aps = place_aps(&plan, 3, 2, 2.0, 9);
    let s = simulate(
        &plan,
        &geom,
        &aps,
        &truth_model(),
        &SimOptions {
            poses: 40,
            ..SimOptions::default()
        },
    );
    // Insert the nodes into the map's XML text, as the dataset has them, and parse back.
    let mut xml = map.to_xml();
    let at = xml.find("<way").expect("fixture has ways");
    let mut nodes = String::new();
    for (i, p) in s.poses.iter().enumerate() {
        let (lat, lon) = map.frame().to_wgs84(p.xy);
        nodes.push_str(&fingerprint_node_xml(-900_000 - i as i64, lat, lon, p));
    }
    xml.insert_str(at, &nodes);
    let back = Map::from_xml(&xml, "roundtrip", &MapOptions::default()).unwrap();
    let s2 = survey_from_map(&back);
    assert_eq!(s2.poses.len(), s.poses.len());
    for (a, b) in s.poses.iter().zip(&s2.poses) {
        assert!((a.xy[0] - b.xy[0]).abs() < 1e-3 && (a.xy[1] - b.xy[1]).abs() < 1e-3);
        assert_eq!(a.level, b.level);
        assert_eq!(a.readings.len(), b.readings.len());
        for (ra, rb) in a.readings.iter().zip(&b.readings) {
            assert_eq!(ra.bssid, rb.bssid);
            assert_eq!(ra.freq_mhz, rb.freq_mhz);
            assert!((ra.rssi_dbm - rb.rssi_dbm).abs() < 1e-9);
        }
    }
}

/// The simulator's parameters come back. Tolerances: without censoring (sensitivity off) and
/// outliers, the LOS fit is ordinary least squares with ≈ 4.3 dB noise (4 dB shadowing, 1.5 dB
/// fast fading averaged over 3 scans, ±0.5 dB rounding); with ≈ 150 LOS pairs spread over
/// log-distances of 0–1.5 decades the standard errors are ≈ 0.6 dB for RSSI0 and ≈ 0.06 for n;
/// W and the floor loss are fitted on thousands of NLOS / cross-floor pairs but inherit the
/// LOS errors (≈ 0.3 dB each). We allow about 2.5 standard errors.
#[test]
fn calibration_recovers_the_simulator_parameters() {
    let map = office();
    let geom = MapGeometry(&map);
    let plan = plan_from_map(&map);
    let aps = place_aps(&plan, 12, 2, 0.0, 21);
    let s = simulate(
        &plan,
        &geom,
        &aps,
        &truth_model(),
        &SimOptions {
            seed: 21,
            poses: 500,
            sensitivity_dbm: -200.0,
            outlier_rate: 0.0,
            artefact_rate: 0.0,
            wall_sigma_db: 0.0,
            ..SimOptions::default()
        },
    );
    let cal = calibrate(&s, &known(&aps), &geom, &CalibrationOptions::default()).unwrap();
    let p = cal.model.default;
    let t = truth_model().default;
    println!("{p:?} {:?}", cal.stats);
    assert!((p.rssi0 - t.rssi0).abs() < 1.5, "rssi0 {}", p.rssi0);
    assert!((p.n - t.n).abs() < 0.15, "n {}", p.n);
    assert!((p.wall_db - t.wall_db).abs() < 0.75, "W {}", p.wall_db);
    assert!(
        (p.floor_db - t.floor_db).abs() < 0.75,
        "floor {}",
        p.floor_db
    );
    assert!(
        (cal.stats.residual_db - 4.3).abs() < 0.8,
        "σ {}",
        cal.stats.residual_db
    );
    assert!(cal.stats.los_pairs > 50 && cal.stats.nlos_pairs > 500 && cal.stats.floor_pairs > 500);
}

fn compare(sigma: f64, seed: u64) -> Vec<(Method, ErrorStats)> {
    let map = office();
    let geom = MapGeometry(&map);
    let plan = plan_from_map(&map);
    let aps = place_aps(&plan, 16, 2, 2.0, seed);
    let s = simulate(
        &plan,
        &geom,
        &aps,
        &truth_model(),
        &SimOptions {
            seed,
            sigma_db: sigma,
            poses: 500,
            ..SimOptions::default()
        },
    );
    let (s, _) = clean(&s, &HygieneOptions::default());
    let truth = known(&aps);
    let learn = &truth[..5];
    let cal = calibrate(&s, learn, &geom, &CalibrationOptions::default()).unwrap();
    let exclude: Vec<_> = learn
        .iter()
        .flat_map(|a| a.bssids.iter().map(|b| b.0))
        .collect();
    [Method::Trilateration, Method::Paper, Method::Robust]
        .into_iter()
        .map(|m| {
            let opts = MapApsOptions {
                method: m,
                ..MapApsOptions::default()
            };
            let r = map_aps(&s, &cal.model, &geom, &[], &exclude, &opts, &mut |_, _| {});
            assert_eq!(r.placed.len(), 11, "{m:?}: {:?}", r.skipped);
            (m, ErrorStats::of(&ap_errors(&r.placed, &truth[5..], &geom)))
        })
        .collect()
}

#[test]
fn robust_beats_the_paper_on_the_fixture() {
    for sigma in [2.0, 6.0] {
        let r = compare(sigma, 4);
        for (m, s) in &r {
            println!(
                "σ {sigma}: {:>14} mean {:.2} p95 {:.2} max {:.2}",
                m.name(),
                s.mean,
                s.p95,
                s.max
            );
        }
        let paper = r[1].1;
        let ours = r[2].1;
        assert!(
            ours.mean < 0.6 * paper.mean,
            "σ {sigma}: ours {ours:?} paper {paper:?}"
        );
        assert!(ours.p95 < paper.p95, "σ {sigma}");
    }
}

#[test]
fn self_calibration_gets_close_to_known_ap_calibration() {
    let map = office();
    let geom = MapGeometry(&map);
    let plan = plan_from_map(&map);
    let aps = place_aps(&plan, 16, 2, 2.0, 8);
    let s = simulate(
        &plan,
        &geom,
        &aps,
        &truth_model(),
        &SimOptions {
            seed: 8,
            poses: 500,
            ..SimOptions::default()
        },
    );
    let (s, _) = clean(&s, &HygieneOptions::default());
    let with = calibrate(&s, &known(&aps), &geom, &CalibrationOptions::default()).unwrap();
    let sc = self_calibrate(&s, &geom, &SignalModel::paper(), &SelfCalOptions::default()).unwrap();
    let (a, b) = (with.model.default, sc.calibration.model.default);
    println!(
        "known APs: {a:?}\nself:      {b:?}\nhistory: {:?}",
        sc.history.iter().map(|m| m.default).collect::<Vec<_>>()
    );
    // Wall and floor losses come back close; RSSI0 and n are biased towards a flatter model
    // (≈ 4–5 dB weaker at 6 m, ≈ 1 dB at 20 m): self-placed anchors carry position noise,
    // which inflates short distances (errors in variables). Measured, not hidden.
    assert!(
        (a.wall_db - b.wall_db).abs() < 1.5,
        "W {} vs {}",
        a.wall_db,
        b.wall_db
    );
    assert!(
        (a.floor_db - b.floor_db).abs() < 3.0,
        "floor {} vs {}",
        a.floor_db,
        b.floor_db
    );
    let far = a.rssi(20.0, 3, 0) - b.rssi(20.0, 3, 0);
    assert!(far.abs() < 2.5, "20 m through 3 walls: {far}");
    // What matters: AP maps made with either model are about as good.
    let truth = known(&aps);
    let err = |m: &SignalModel| {
        let r = map_aps(
            &s,
            m,
            &geom,
            &[],
            &[],
            &MapApsOptions::default(),
            &mut |_, _| {},
        );
        ErrorStats::of(&ap_errors(&r.placed, &truth, &geom))
    };
    let (ek, es) = (err(&with.model), err(&sc.calibration.model));
    println!("AP error with known-AP calibration {ek:?}\nwith self-calibration {es:?}");
    assert!(es.mean < 1.5 * ek.mean + 0.5, "{es:?} vs {ek:?}");
}

#[test]
fn no_known_aps_and_unheard_known_aps_are_errors() {
    let g = SegmentGeometry::from_areas(
        vec![(1, vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])],
        3.2,
    );
    let s = Survey::default();
    assert_eq!(
        calibrate(&s, &[], &g, &CalibrationOptions::default()),
        Err(CalibrationError::NoKnownAps)
    );
    let k = KnownAp {
        id: 1,
        xy: [1.0, 1.0],
        level: 1,
        bssids: vec![("00:11:22:33:44:50".parse().unwrap(), None)],
        learn: true,
    };
    assert_eq!(
        calibrate(&s, &[k], &g, &CalibrationOptions::default()),
        Err(CalibrationError::NoPairs { aps: 1 })
    );
}

#[test]
fn rarely_heard_aps_are_skipped_with_a_reason_and_no_walls_still_maps() {
    // A building without walls: every link is LOS; mapping still works in free space.
    let g = SegmentGeometry {
        walls: vec![],
        areas: vec![(1, vec![[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [0.0, 30.0]])],
        floor_height_m: 3.2,
    };
    assert_eq!(g.crossings(1, [0.0, 0.0], [30.0, 30.0]), 0);
    let model = truth_model();
    let ap = SimAp {
        xy: [12.0, 17.0],
        level: 1,
        radios: vec![(
            osmag::Band::G5,
            5180,
            vec!["02:00:00:00:00:20".parse().unwrap()],
        )],
        tx_offset_db: 0.0,
    };
    let rare = SimAp {
        xy: [5.0, 5.0],
        level: 1,
        radios: vec![(
            osmag::Band::G5,
            5180,
            vec!["02:00:00:00:01:20".parse().unwrap()],
        )],
        tx_offset_db: 0.0,
    };
    let mut s = Survey::default();
    let mut k = 0;
    for ix in 0..10 {
        for iy in 0..10 {
            let xy = [1.5 + 3.0 * f64::from(ix), 1.5 + 3.0 * f64::from(iy)];
            let mut readings = vec![locate::survey::Reading {
                bssid: ap.radios[0].2[0],
                rssi_dbm: model.default.rssi(
                    ((xy[0] - 12.0f64).powi(2) + (xy[1] - 17.0f64).powi(2)).sqrt(),
                    0,
                    0,
                ),
                freq_mhz: Some(5180),
            }];
            if k < 2 {
                readings.push(locate::survey::Reading {
                    bssid: rare.radios[0].2[0],
                    rssi_dbm: -60.0,
                    freq_mhz: Some(5180),
                });
            }
            k += 1;
            s.poses.push(locate::survey::Pose {
                id: k,
                xy,
                level: 1,
                yaw: None,
                time_start_ns: None,
                learn: false,
                readings,
            });
        }
    }
    let r = map_aps(
        &s,
        &model,
        &g,
        &[],
        &[],
        &MapApsOptions::default(),
        &mut |_, _| {},
    );
    assert_eq!(r.placed.len(), 1);
    let e = &r.placed[0];
    assert!(
        (e.xy[0] - 12.0).abs() < 0.2 && (e.xy[1] - 17.0).abs() < 0.2,
        "{:?}",
        e.xy
    );
    assert!(e.cov.is_some());
    assert_eq!(r.skipped.len(), 1);
    assert_eq!(
        r.skipped[0].reason,
        SkipReason::TooFewPoses {
            poses: 2,
            needed: 4
        }
    );
}
