//! Online phase on a small synthetic two-floor building: known-position scans are recovered,
//! no-fix reasons are right, and bogus readings are rejected and counted.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use locate::geometry::{P2, link};
use locate::localize::{
    ApIndex, BandFilter, Localizer, Method, NoFixReason, Oracle, PaperOptions, centroid,
};
use locate::model::PathLoss;
use locate::radiomap::{RadioMap, RadioMapOptions};
use locate::site::{SiteIndex, SitePolygon};
use locate::survey::{KnownAp, Pose, Reading, Survey};
use locate::window::{RawReading, Window, WindowOptions};
use osmag::{Band, MacAddr};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn rect(level: i32, name: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> SitePolygon {
    SitePolygon {
        level,
        name: Some(name.to_string()),
        polygon: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
    }
}

/// Two floors: a 40 × 16 m outline, a corridor (y 6–10) and four rooms on each side.
fn building() -> SiteIndex {
    let mut p = Vec::new();
    for level in [1, 2] {
        p.push(rect(level, &format!("F{level}"), 0.0, 0.0, 40.0, 16.0));
        p.push(rect(
            level,
            &format!("F{level}-corridor"),
            0.0,
            6.0,
            40.0,
            10.0,
        ));
        for i in 0..4 {
            let x = 10.0 * i as f64;
            p.push(rect(
                level,
                &format!("F{level}-S{i}"),
                x,
                0.0,
                x + 10.0,
                6.0,
            ));
            p.push(rect(
                level,
                &format!("F{level}-N{i}"),
                x,
                10.0,
                x + 10.0,
                16.0,
            ));
        }
    }
    SiteIndex::new(&p, 3.2)
}

fn ap_bssid(i: usize, k: usize) -> MacAddr {
    MacAddr([0x02, 0, 0, 0, i as u8, 0x20 | k as u8])
}

fn aps() -> Vec<KnownAp> {
    let pos: [(f64, f64, i32); 12] = [
        (5.0, 3.0, 1),
        (25.0, 3.0, 1),
        (15.0, 13.0, 1),
        (35.0, 13.0, 1),
        (20.0, 8.0, 1),
        (2.0, 8.0, 1),
        (10.0, 3.0, 2),
        (30.0, 3.0, 2),
        (5.0, 13.0, 2),
        (25.0, 13.0, 2),
        (38.0, 8.0, 2),
        (15.0, 8.0, 2),
    ];
    pos.iter()
        .enumerate()
        .map(|(i, &(x, y, level))| KnownAp {
            id: 100 + i as i64,
            xy: [x, y],
            level,
            bssids: (0..3).map(|k| (ap_bssid(i, k), Some(Band::G5))).collect(),
            learn: false,
        })
        .collect()
}

fn truth_model() -> PathLoss {
    PathLoss {
        rssi0: -38.0,
        n: 1.9,
        wall_db: 5.0,
        floor_db: 20.0,
        max_walls: None,
        sigma_db: 3.0,
    }
}

/// Readings of every AP radio at a pose; `noise` draws one shadowing value per AP.
fn readings_at(
    site: &SiteIndex,
    aps: &[KnownAp],
    p: P2,
    level: i32,
    mut noise: impl FnMut() -> f64,
) -> Vec<Reading> {
    let m = truth_model();
    let mut out = Vec::new();
    for (i, ap) in aps.iter().enumerate() {
        let l = link(site, ap.xy, ap.level, p, level);
        let v = m.rssi(l.d, l.walls, l.floors) + noise();
        if v < -92.0 {
            continue;
        }
        for k in 0..3 {
            out.push(Reading {
                bssid: ap_bssid(i, k),
                rssi_dbm: v - k as f64 * 0.5,
                freq_mhz: Some(5180 + 20 * (i as u32 % 4)),
            });
        }
    }
    out
}

fn window_of(readings: &[Reading]) -> Window {
    Window::from_readings(
        readings.iter().map(|r| RawReading {
            bssid: r.bssid,
            freq_mhz: r.freq_mhz,
            rssi_dbm: r.rssi_dbm,
            age_ms: 0,
        }),
        &WindowOptions::default(),
    )
}

fn survey(site: &SiteIndex, aps: &[KnownAp], seed: u64) -> Survey {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0, 3.0).unwrap();
    let mut poses = Vec::new();
    for level in [1, 2] {
        for iy in 0..8 {
            for ix in 0..20 {
                let p = [1.0 + 2.0 * ix as f64, 1.0 + 2.0 * iy as f64];
                poses.push(Pose {
                    id: poses.len() as i64,
                    xy: p,
                    level,
                    yaw: None,
                    time_start_ns: None,
                    learn: false,
                    readings: readings_at(site, aps, p, level, || n.sample(&mut rng)),
                });
            }
        }
    }
    Survey { poses }
}

fn dist(a: P2, b: P2) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

const QUERIES: [(f64, f64, i32); 8] = [
    (12.0, 8.0, 1),
    (33.0, 4.0, 1),
    (6.5, 12.5, 1),
    (27.0, 14.0, 1),
    (3.0, 2.0, 2),
    (21.0, 8.5, 2),
    (36.0, 12.0, 2),
    (17.0, 3.5, 2),
];

#[test]
fn noise_free_scans_are_recovered_within_1_5_m() {
    let site = building();
    let aps = aps();
    let index = ApIndex::new(aps.clone());
    let radio = RadioMap::build(
        &site,
        &index,
        &survey(&site, &aps, 1),
        RadioMapOptions::default(),
    );
    let cal = radio.calibration().model;
    assert!((cal.rssi0 - -38.0).abs() < 2.0, "rssi0 {}", cal.rssi0);
    assert!((cal.n - 1.9).abs() < 0.2, "n {}", cal.n);
    assert!((cal.floor_db - 20.0).abs() < 3.0, "floor {}", cal.floor_db);
    let loc = Localizer::new(&site, index, radio);
    for (x, y, level) in QUERIES {
        let w = window_of(&readings_at(&site, &aps, [x, y], level, || 0.0));
        let f = loc.solve(&w).expect("fix");
        let e = dist(f.xy, [x, y]);
        assert_eq!(f.level, level, "floor at ({x}, {y})");
        assert!(
            e < 1.5,
            "error {e:.2} m at ({x}, {y}, {level}): fix {:?}",
            f.xy
        );
        assert!(f.floor_confidence > 0.9);
        assert!(
            f.area
                .as_deref()
                .is_some_and(|a| a.starts_with(&format!("F{level}")))
        );
        assert!(f.aps_used.len() >= 3);
        assert!(f.residual_db.is_finite());
        assert!(f.cov[0][0] > 0.0 && f.cov[1][1] > 0.0);
    }
}

#[test]
fn noisy_scans_have_small_mean_error_and_sane_covariance() {
    let site = building();
    let aps = aps();
    let index = ApIndex::new(aps.clone());
    let radio = RadioMap::build(
        &site,
        &index,
        &survey(&site, &aps, 2),
        RadioMapOptions::default(),
    );
    let loc = Localizer::new(&site, index, radio);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let n = Normal::new(0.0, 4.0).unwrap();
    let mut errs = Vec::new();
    let mut pairs = Vec::new();
    let mut floor_ok = 0;
    for rep in 0..5 {
        for (x, y, level) in QUERIES {
            let p = [x + 0.3 * rep as f64, y];
            let w = window_of(&readings_at(&site, &aps, p, level, || n.sample(&mut rng)));
            let f = loc.solve(&w).expect("fix");
            floor_ok += usize::from(f.level == level);
            errs.push(dist(f.xy, p));
            pairs.push(([f.xy[0] - p[0], f.xy[1] - p[1]], f.cov));
        }
    }
    let s = locate::metrics::ErrorStats::of(&errs);
    assert!(s.mean < 2.5, "mean error {:.2} m", s.mean);
    assert!(floor_ok >= 38, "floor right {floor_ok}/40");
    let cov = locate::metrics::coverage95(&pairs);
    assert!(cov > 0.6, "95 % ellipse holds only {cov:.2} of the truths");
}

#[test]
fn fewer_than_three_aps_is_no_fix() {
    let site = building();
    let aps = aps();
    let index = ApIndex::new(aps.clone());
    let radio = RadioMap::build(
        &site,
        &index,
        &Survey::default(),
        RadioMapOptions::default(),
    );
    let loc = Localizer::new(&site, index, radio);
    let all = readings_at(&site, &aps, [12.0, 8.0], 1, || 0.0);
    // Keep only the BSSIDs of two APs (several BSSIDs each: still two APs).
    let two: Vec<Reading> = all.into_iter().filter(|r| r.bssid.0[4] < 2).collect();
    assert!(two.len() > 2);
    for m in [Method::Robust, Method::Paper] {
        let e = loc
            .solve_with(m, &window_of(&two), &Oracle::default())
            .expect_err("no fix");
        assert_eq!(
            e.reason,
            NoFixReason::TooFewAps {
                usable: 2,
                needed: 3
            },
            "{m:?}"
        );
    }
}

#[test]
fn only_unknown_bssids_is_no_fix() {
    let site = building();
    let index = ApIndex::new(aps());
    let radio = RadioMap::build(
        &site,
        &index,
        &Survey::default(),
        RadioMapOptions::default(),
    );
    let loc = Localizer::new(&site, index, radio);
    let w = Window::from_readings(
        (0..6).map(|i| RawReading {
            bssid: MacAddr([0x0a, 0xbb, 0xcc, 0, i, 0x01]),
            freq_mhz: Some(5180),
            rssi_dbm: -50.0 - f64::from(i),
            age_ms: 0,
        }),
        &WindowOptions::default(),
    );
    for m in [Method::Robust, Method::Paper, Method::Centroid] {
        let e = loc
            .solve_with(m, &w, &Oracle::default())
            .expect_err("no fix");
        assert_eq!(e.reason, NoFixReason::OnlyUnknown { heard: 6 }, "{m:?}");
        assert_eq!(e.counts.unknown, 6);
    }
    let empty = Window::default();
    assert_eq!(
        loc.solve(&empty).unwrap_err().reason,
        NoFixReason::EmptyWindow
    );
}

#[derive(serde::Deserialize)]
struct BogusFixture {
    truth: P2,
    level: i32,
    readings: Vec<RawReading>,
}

#[test]
fn bogus_readings_are_rejected_counted_and_harmless() {
    let fx: BogusFixture =
        serde_json::from_str(include_str!("fixtures/bogus_window.json")).unwrap();
    let site = building();
    let aps = aps();
    let index = ApIndex::new(aps.clone());
    let radio = RadioMap::build(
        &site,
        &index,
        &survey(&site, &aps, 3),
        RadioMapOptions::default(),
    );
    let loc = Localizer::new(&site, index, radio);
    let good = readings_at(&site, &aps, fx.truth, fx.level, || 0.0);
    let clean = window_of(&good);
    let raw = good
        .iter()
        .map(|r| RawReading {
            bssid: r.bssid,
            freq_mhz: r.freq_mhz,
            rssi_dbm: r.rssi_dbm,
            age_ms: 0,
        })
        .chain(fx.readings.iter().copied());
    let w = Window::from_readings(raw, &WindowOptions::default());
    assert_eq!(w.rejected.too_strong, 2);
    assert_eq!(w.rejected.below_noise_floor, 2);
    assert_eq!(w.rejected.stale, 1);
    assert_eq!(w.rejected.total(), 5);
    let f = loc.solve(&w).expect("fix");
    assert_eq!(f.counts.rejected.total(), 5);
    let f_clean = loc.solve(&clean).expect("fix");
    assert!((f.xy[0] - f_clean.xy[0]).abs() < 1e-9 && (f.xy[1] - f_clean.xy[1]).abs() < 1e-9);
    assert!(dist(f.xy, fx.truth) < 1.5);
}

#[test]
fn bssids_match_case_insensitively_and_by_radio() {
    let index = ApIndex::new(aps());
    let upper: MacAddr = "02:00:00:00:03:2F".parse().unwrap();
    let lower: MacAddr = "02:00:00:00:03:21".parse().unwrap();
    let w = Window::from_readings(
        [(upper, -60.0), (lower, -55.0)].map(|(b, v)| RawReading {
            bssid: b,
            freq_mhz: Some(5200),
            rssi_dbm: v,
            age_ms: 0,
        }),
        &WindowOptions::default(),
    );
    let mut obs = Vec::new();
    let c = index.observe(&w, BandFilter::G5, &mut obs);
    assert_eq!((c.exact, c.by_radio, c.aps), (1, 1, 1));
    assert_eq!(obs[0].rssi_dbm, -55.0, "strongest BSSID of the AP wins");
}

#[test]
fn centroid_of_symmetric_aps_is_the_middle() {
    let aps: Vec<KnownAp> = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
        .iter()
        .enumerate()
        .map(|(i, &xy)| KnownAp {
            id: i as i64,
            xy,
            level: 1,
            bssids: vec![(ap_bssid(i, 0), Some(Band::G5))],
            learn: false,
        })
        .collect();
    let obs: Vec<locate::localize::ApObs> = (0..4)
        .map(|i| locate::localize::ApObs {
            ap: i,
            rssi_dbm: -60.0,
            bssid: ap_bssid(i, 0),
        })
        .collect();
    let (xy, level, _) = centroid(&obs, &aps, 4).unwrap();
    assert!(dist(xy, [5.0, 5.0]) < 1e-9);
    assert_eq!(level, 1);
}

#[test]
fn paper_method_recovers_a_noise_free_line_of_sight_scan() {
    // One open hall, readings generated with the paper's own model: its method must find it.
    let site = SiteIndex::new(&[rect(1, "hall", -20.0, -20.0, 40.0, 40.0)], 3.2);
    let o = PaperOptions::default();
    let aps: Vec<KnownAp> = [[0.0, 0.0], [20.0, 0.0], [10.0, 20.0], [25.0, 25.0]]
        .iter()
        .enumerate()
        .map(|(i, &xy)| KnownAp {
            id: i as i64,
            xy,
            level: 1,
            bssids: vec![(ap_bssid(i, 0), Some(Band::G5))],
            learn: false,
        })
        .collect();
    let truth = [8.0, 6.0];
    let w = Window::from_readings(
        aps.iter().enumerate().map(|(i, ap)| {
            let d = dist(ap.xy, truth);
            RawReading {
                bssid: ap_bssid(i, 0),
                freq_mhz: Some(5180),
                rssi_dbm: o.rssi0 - 10.0 * o.n * d.log10(),
                age_ms: 0,
            }
        }),
        &WindowOptions::default(),
    );
    let index = ApIndex::new(aps);
    let f = locate::localize::paper(&site, &index, &w, &Oracle::default(), &o).expect("fix");
    assert!(dist(f.xy, truth) < 0.5, "paper fix {:?}", f.xy);
    assert_eq!(f.aps_used.len(), 3);
    assert_eq!(f.level, 1);
}
