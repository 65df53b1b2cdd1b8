//! Acceptance on the real ShanghaiTech data (skipped with a message when ../shared is absent):
//! our method, calibrated on the survey only, beats the centroid baseline's 3.36 m on the 66
//! fingerprinted test points with p95 < 6.5 m and ≥ 98 % floor accuracy, finding floor and
//! building itself; bad inputs give no-fix rather than a wild guess.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use locate::localize::{ApIndex, Localizer, Method, Oracle, known_aps, survey_of};
use locate::metrics::{ErrorStats, coverage95};
use locate::radiomap::{RadioMap, RadioMapOptions, pose_window};
use locate::site::{SiteIndex, WallSource};
use locate::window::WindowOptions;
use osmag::{Map, MapOptions};

#[test]
fn robust_beats_centroid_on_real_points() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/shanghaitech");
    if !data.join("AP_MAP.osm").exists() {
        println!("skipping: {} not present", data.display());
        return;
    }
    let load = |f: &str| Map::from_file(&data.join(f), &MapOptions::default()).unwrap();
    let map = load("AP_MAP.osm");
    let survey = survey_of(&load("wifi_data.osm"), map.frame());
    let test = survey_of(&load("FingerprintedAreas.osm"), map.frame());
    assert_eq!(test.poses.len(), 66);
    let site = SiteIndex::from_map(&map, WallSource::MapWalls);
    let index = ApIndex::new(known_aps(&map));
    let radio = RadioMap::build(&site, &index, &survey, RadioMapOptions::default());
    let loc = Localizer::new(&site, index, radio);
    let wopts = WindowOptions::default();
    let (mut ours, mut cen, mut pairs, mut floor_ok) = (Vec::new(), Vec::new(), Vec::new(), 0);
    for p in &test.poses {
        let w = pose_window(&p.readings, &wopts);
        let f = loc.solve(&w).expect("every real point hears ≥ 3 map APs");
        let e = [f.xy[0] - p.xy[0], f.xy[1] - p.xy[1]];
        ours.push(e[0].hypot(e[1]));
        pairs.push((e, f.cov));
        floor_ok += usize::from(f.level == p.level);
        let c = loc
            .solve_with(Method::Centroid, &w, &Oracle::default())
            .unwrap();
        cen.push((c.xy[0] - p.xy[0]).hypot(c.xy[1] - p.xy[1]));
    }
    let s = ErrorStats::of(&ours);
    let c = ErrorStats::of(&cen);
    println!(
        "ours {s:?}\ncentroid {c:?}\ncoverage95 {}",
        coverage95(&pairs)
    );
    assert!(
        s.mean < 3.36 && s.mean < c.mean,
        "mean {:.2} vs centroid {:.2}",
        s.mean,
        c.mean
    );
    assert!(s.p95 < 6.5, "p95 {:.2}", s.p95);
    assert!(floor_ok as f64 / 66.0 >= 0.98, "floor {floor_ok}/66");
    let cov = coverage95(&pairs);
    assert!(
        (0.85..=1.0).contains(&cov),
        "95 % ellipse coverage {cov:.2}"
    );
}
