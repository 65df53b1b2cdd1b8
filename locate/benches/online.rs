//! Online-phase benchmarks: one fix per method on the real ShanghaiTech map (AP_MAP.osm, radio
//! map from wifi_data.osm, queries = the 66 FingerprintedAreas.osm windows) when `../shared` is
//! present; otherwise on the shipped office fixture with a simulated survey.
#![allow(clippy::expect_used)]

use std::path::Path;
use std::sync::OnceLock;

use locate::knn::{KnnDb, KnnOptions};
use locate::localize::{ApIndex, Localizer, Method, Oracle, known_aps, survey_of};
use locate::model::{PathLoss, SignalModel};
use locate::radiomap::{RadioMap, RadioMapOptions, pose_window};
use locate::sim::{SimOptions, place_aps, plan_from_map, simulate};
use locate::site::{SiteIndex, WallSource};
use locate::survey::Survey;
use locate::window::{Window, WindowOptions};
use osmag::{Map, MapOptions};

struct Setup {
    site: SiteIndex,
    paper_site: SiteIndex,
    index: ApIndex,
    radio: RadioMap,
    knn: KnnDb,
    windows: Vec<Window>,
}

fn load(p: &Path) -> Map {
    Map::from_file(p, &MapOptions::default()).expect("bench map loads")
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
        let data = manifest.join("../../shared/data/shanghaitech");
        let wopts = WindowOptions::default();
        let (map, index, survey, queries) = if data.join("AP_MAP.osm").exists() {
            let map = load(&data.join("AP_MAP.osm"));
            let survey = survey_of(&load(&data.join("wifi_data.osm")), map.frame());
            let queries = survey_of(&load(&data.join("FingerprintedAreas.osm")), map.frame());
            let index = ApIndex::new(known_aps(&map));
            (map, index, survey, queries)
        } else {
            eprintln!("note: shared data absent, benchmarking on tests/fixtures/office.osm");
            let map = load(&manifest.join("tests/fixtures/office.osm"));
            let plan = plan_from_map(&map);
            let aps = place_aps(&plan, 24, 5, 2.0, 42);
            let model = SignalModel::single(PathLoss {
                rssi0: -38.0,
                n: 1.9,
                wall_db: 5.0,
                floor_db: 20.0,
                max_walls: None,
                sigma_db: 4.0,
            });
            let site = SiteIndex::from_map(&map, WallSource::MapWalls);
            let sim = |seed, poses| {
                simulate(
                    &plan,
                    &site,
                    &aps,
                    &model,
                    &SimOptions {
                        seed,
                        poses,
                        ..SimOptions::default()
                    },
                )
            };
            let survey: Survey = sim(1, 800);
            let queries = sim(2, 66);
            let index = ApIndex::new(
                aps.iter()
                    .enumerate()
                    .map(|(i, a)| a.known(i as i64))
                    .collect(),
            );
            (map, index, survey, queries)
        };
        let site = SiteIndex::from_map(&map, WallSource::MapWalls);
        let paper_site = SiteIndex::from_map(&map, WallSource::AreaEdges);
        let radio = RadioMap::build(&site, &index, &survey, RadioMapOptions::default());
        let knn = KnnDb::build(&survey, KnnOptions::default());
        let windows = queries
            .poses
            .iter()
            .map(|p| pose_window(&p.readings, &wopts))
            .collect();
        Setup {
            site,
            paper_site,
            index,
            radio,
            knn,
            windows,
        }
    })
}

fn main() {
    let _ = setup();
    divan::main();
}

fn cycle<T>(bencher: divan::Bencher, mut f: impl FnMut(&Window) -> T) {
    let s = setup();
    let mut i = 0;
    bencher.bench_local(|| {
        i = (i + 1) % s.windows.len();
        divan::black_box(f(&s.windows[i]))
    });
}

/// Ours: one fix (radio-map scoring over every walkable cell of every level).
#[divan::bench]
fn robust_fix(b: divan::Bencher) {
    let s = setup();
    cycle(b, |w| s.radio.solve(&s.site, &s.index, w).is_ok());
}

/// The paper's method (10 rounds of wall-compensated trilateration).
#[divan::bench]
fn paper_fix(b: divan::Bencher) {
    let s = setup();
    let loc =
        Localizer::new(&s.site, s.index.clone(), s.radio.clone()).with_paper_site(&s.paper_site);
    cycle(b, |w| {
        loc.solve_with(Method::Paper, w, &Oracle::default()).is_ok()
    });
}

/// Weighted centroid.
#[divan::bench]
fn centroid_fix(b: divan::Bencher) {
    let s = setup();
    let loc = Localizer::new(&s.site, s.index.clone(), s.radio.clone());
    cycle(b, |w| {
        loc.solve_with(Method::Centroid, w, &Oracle::default())
            .is_ok()
    });
}

/// k-NN over the survey database.
#[divan::bench]
fn knn_fix(b: divan::Bencher) {
    let s = setup();
    cycle(b, |w| s.knn.locate(w).is_some());
}
