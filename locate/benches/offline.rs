//! Offline-phase benchmarks: `map_aps` on a 1,500-pose, 60-AP simulated survey, and one AP's
//! solve. The building is the real ShanghaiTech map when `../shared` is present (the number the
//! issue asks for), otherwise the shipped two-level office fixture. With `../shared` present,
//! also `map_aps` on the real survey (323 small APs: many short solves, unlike the simulated
//! survey's big ones).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::OnceLock;

use locate::apmap::{ApGroup, MapApsOptions, Method, estimate_group, group_bssids, map_aps};
use locate::calibrate::{CalibrationOptions, calibrate};
use locate::geometry::MapGeometry;
use locate::hygiene::{HygieneOptions, clean};
use locate::model::{PathLoss, SignalModel};
use locate::sim::{SimOptions, place_aps, plan_from_map, simulate};
use locate::survey::{KnownAp, Survey, known_aps_from_map, survey_from_map};
use osmag::MacAddr;
use osmag::{Map, MapOptions};

struct Setup {
    map: Map,
    survey: Survey,
    groups: Vec<ApGroup>,
    model: SignalModel,
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
        let real = manifest.join("../../shared/data/shanghaitech/base_map.osm");
        let path = if real.exists() {
            real
        } else {
            eprintln!("note: shared data absent, benchmarking on tests/fixtures/office.osm");
            manifest.join("tests/fixtures/office.osm")
        };
        let map = Map::from_file(&path, &MapOptions::default()).expect("bench map loads");
        let plan = plan_from_map(&map);
        let aps = place_aps(&plan, 60, 5, 2.0, 42);
        let model = SignalModel::single(PathLoss {
            rssi0: -30.0,
            n: 2.5,
            wall_db: 5.0,
            floor_db: 15.0,
            max_walls: None,
            sigma_db: 4.0,
        });
        let survey = simulate(
            &plan,
            &MapGeometry(&map),
            &aps,
            &model,
            &SimOptions {
                seed: 42,
                poses: 1500,
                ..SimOptions::default()
            },
        );
        let groups = group_bssids(&survey, &[], &[], &Default::default());
        Setup {
            map,
            survey,
            groups,
            model,
        }
    })
}

/// The real survey as `wifiloc map-aps` sees it: cleaned, calibrated on the learn APs, which are
/// excluded from mapping and declare their BSSID groups.
struct RealSetup {
    map: Map,
    survey: Survey,
    model: SignalModel,
    declared: Vec<Vec<MacAddr>>,
    exclude: Vec<MacAddr>,
}

fn real_setup() -> Option<&'static RealSetup> {
    static S: OnceLock<Option<RealSetup>> = OnceLock::new();
    S.get_or_init(|| {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/shanghaitech/wifi_data.osm");
        if !path.exists() {
            eprintln!("note: shared data absent, the real-survey bench measures nothing");
            return None;
        }
        let map = Map::from_file(&path, &MapOptions::default()).expect("survey map loads");
        let (survey, _) = clean(&survey_from_map(&map), &HygieneOptions::default());
        let known: Vec<KnownAp> = known_aps_from_map(&map)
            .into_iter()
            .filter(|a| a.learn)
            .collect();
        let model = calibrate(
            &survey,
            &known,
            &MapGeometry(&map),
            &CalibrationOptions::default(),
        )
        .expect("real survey calibrates")
        .model;
        let declared = known
            .iter()
            .map(|a| a.bssids.iter().map(|b| b.0).collect())
            .collect();
        let exclude = known
            .iter()
            .flat_map(|a| a.bssids.iter().map(|b| b.0))
            .collect();
        Some(RealSetup {
            map,
            survey,
            model,
            declared,
            exclude,
        })
    })
    .as_ref()
}

fn main() {
    divan::main();
}

#[divan::bench(args = [Method::Paper, Method::Robust], sample_count = 10)]
fn map_aps_1500_poses_60_aps(method: Method) -> usize {
    let s = setup();
    let opts = MapApsOptions {
        method,
        ..MapApsOptions::default()
    };
    map_aps(
        &s.survey,
        &s.model,
        &MapGeometry(&s.map),
        &[],
        &[],
        &opts,
        &mut |_, _| {},
    )
    .placed
    .len()
}

#[divan::bench(args = [Method::Paper, Method::Robust], sample_count = 30)]
fn one_ap(method: Method) -> bool {
    let s = setup();
    let opts = MapApsOptions {
        method,
        ..MapApsOptions::default()
    };
    estimate_group(
        &s.survey,
        &s.groups[0],
        &s.model,
        &MapGeometry(&s.map),
        &opts,
    )
    .is_ok()
}

#[divan::bench(sample_count = 10)]
fn group_bssids_1500_poses() -> usize {
    let s = setup();
    group_bssids(&s.survey, &[], &[], &Default::default()).len()
}

#[divan::bench(args = [Method::Paper, Method::Robust], sample_count = 10)]
fn map_aps_real_survey(method: Method) -> usize {
    let Some(s) = real_setup() else { return 0 };
    let opts = MapApsOptions {
        method,
        ..MapApsOptions::default()
    };
    map_aps(
        &s.survey,
        &s.model,
        &MapGeometry(&s.map),
        &s.declared,
        &s.exclude,
        &opts,
        &mut |_, _| {},
    )
    .placed
    .len()
}
