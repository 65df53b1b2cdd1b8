//! Checks on the real ShanghaiTech files; each test skips (with a message) when ../shared is absent.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is a failure report

use osmag::{Band, Map, MapOptions};
use std::path::{Path, PathBuf};

fn data(name: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/shanghaitech");
    let p = dir.join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIP: {} not found (the real dataset lives in ../shared, absent here)",
            p.display()
        );
        None
    }
}

fn load(name: &str) -> Option<Map> {
    let p = data(name)?;
    Some(Map::from_file(&p, &MapOptions::default()).unwrap())
}

#[test]
fn base_map_counts() {
    let Some(m) = load("base_map.osm") else {
        return;
    };
    let d = m.document();
    assert_eq!(d.node_count(), 4209);
    assert_eq!(d.way_count(), 520);
    assert_eq!(d.relation_count(), 0);
    assert_eq!(m.levels(), &[1, 2, 3]);
    assert_eq!(m.areas().len(), 250);
    assert_eq!(m.passages().len(), 269);
    assert!(m.access_points().is_empty() && m.fingerprints().is_empty());
    // Walls: every level has some, and more interior than exterior pieces.
    for &l in m.levels() {
        let w = m.walls_on(l);
        let ext = w.iter().filter(|w| w.exterior).count();
        assert!(
            w.len() > 1000 && ext > 50 && ext * 3 < w.len(),
            "level {l}: {ext}/{}",
            w.len()
        );
    }
    // Doors were cut for all but the few passages that do not lie on a wall.
    let not_on_wall = m
        .warnings()
        .iter()
        .filter(|w| w.kind == osmag::WarningKind::PassageNotOnWall)
        .count();
    assert!(not_on_wall <= 5, "{not_on_wall}");
    // Three doors are listed twice with different room pairs (a data quirk, reported).
    let dup = m
        .warnings()
        .iter()
        .filter(|w| w.kind == osmag::WarningKind::DuplicatePassage)
        .map(|w| w.element_id)
        .collect::<Vec<_>>();
    assert_eq!(dup, vec![-305356, -305358, -305721]);
}

#[test]
fn ap_map_has_48_aps() {
    let Some(m) = load("AP_MAP.osm") else { return };
    assert_eq!(m.access_points().len(), 48);
    assert_eq!(m.areas().len(), 250);
    for ap in m.access_points() {
        assert!(matches!(ap.level, 1 | 2), "{}", ap.level);
        assert!(!ap.bssids.is_empty() && ap.bssids.len() <= 5);
        assert!(ap.bssids.iter().all(|(_, b)| *b == Some(Band::G5)));
        assert!(!ap.learn);
        assert!(m.is_indoors(ap.level, ap.xy), "AP {} outside", ap.node_id);
    }
}

#[test]
fn fingerprinted_areas_has_66_test_points() {
    let Some(m) = load("FingerprintedAreas.osm") else {
        return;
    };
    let f = m.fingerprints();
    assert_eq!(f.len(), 66);
    assert_eq!(f.iter().filter(|f| f.level == 1).count(), 26);
    assert_eq!(f.iter().filter(|f| f.level == 2).count(), 40);
    assert_eq!(f.iter().map(|f| f.readings.len()).sum::<usize>(), 3255);
    assert!(
        f.iter()
            .all(|f| f.yaw.is_some() && f.time_start_ns.is_some() && !f.learn)
    );
    assert!(
        f.iter()
            .all(|f| f.readings.iter().all(|r| r.freq_mhz.is_some()))
    );
    // The robot drove indoors: its poses lie in areas of their floor.
    let inside = f.iter().filter(|f| m.is_indoors(f.level, f.xy)).count();
    assert!(inside >= 60, "{inside} of 66 indoors");
}

#[test]
fn wifi_data_survey() {
    let Some(m) = load("wifi_data.osm") else {
        return;
    };
    let f = m.fingerprints();
    assert_eq!(f.len(), 1492);
    assert_eq!(f.iter().filter(|f| f.level == 1).count(), 765);
    assert_eq!(f.iter().filter(|f| f.level == 2).count(), 727);
    assert_eq!(f.iter().filter(|f| f.learn).count(), 200);
    assert_eq!(f.iter().map(|f| f.readings.len()).sum::<usize>(), 69862);
    let aps = m.access_points();
    assert_eq!(aps.len(), 11);
    for ap in aps {
        assert!(ap.learn);
        assert_eq!(ap.bssids.len(), 15, "AP {}", ap.node_id);
        for band in [Band::G2_4, Band::G5, Band::G5_8] {
            assert_eq!(
                ap.bssids.iter().filter(|(_, b)| *b == Some(band)).count(),
                5
            );
        }
    }
    // The file reuses 5 map node ids for fingerprints: reported, and the map is intact.
    let dups = m
        .warnings()
        .iter()
        .filter(|w| w.kind == osmag::WarningKind::DuplicateId)
        .count();
    assert_eq!(dups, 5);
    assert_eq!(m.areas().len(), 250);
}

#[test]
fn same_building_same_frame() {
    let (Some(a), Some(b), Some(c), Some(d)) = (
        load("base_map.osm"),
        load("AP_MAP.osm"),
        load("wifi_data.osm"),
        load("FingerprintedAreas.osm"),
    ) else {
        return;
    };
    assert_eq!(a.frame(), b.frame());
    assert_eq!(a.frame(), c.frame());
    // FingerprintedAreas was drawn from a slightly different map version (3 fewer areas);
    // its origin is within a couple of metres, which is why callers convert with one frame.
    let (lat, lon) = d.frame().origin();
    let off = a.frame().to_local(lat, lon);
    assert!(off[0].hypot(off[1]) < 2.0, "{off:?}");
    assert!(off[0].hypot(off[1]) > 0.0);
    // Loading the test scans in the AP map's frame puts them where that map's areas are.
    let p = data("FingerprintedAreas.osm").unwrap();
    let e = Map::from_file_in_frame(&p, &MapOptions::default(), *b.frame()).unwrap();
    assert!(e.frame_is_foreign() && !d.frame_is_foreign());
    assert_eq!(e.frame(), b.frame());
    let inside = e
        .fingerprints()
        .iter()
        .filter(|f| b.is_indoors(f.level, f.xy))
        .count();
    assert!(inside >= 60, "{inside}");
    for (f, g) in e.fingerprints().iter().zip(d.fingerprints()) {
        let (lat, lon) = b.frame().to_wgs84(f.xy);
        assert!((lat - g.lat).abs() < 1e-9 && (lon - g.lon).abs() < 1e-9);
    }
}

#[test]
fn real_files_round_trip_losslessly() {
    for name in [
        "base_map.osm",
        "AP_MAP.osm",
        "FingerprintedAreas.osm",
        "wifi_data.osm",
    ] {
        let Some(p) = data(name) else { return };
        let text = std::fs::read_to_string(&p).unwrap();
        let d1 = osmag::parse_document(&text, name).unwrap();
        let d2 = osmag::parse_document(&d1.to_xml(), "rewritten").unwrap();
        assert!(d1 == d2, "{name} changed in a round trip");
    }
}

#[test]
fn josm_file_is_reproduced_byte_for_byte() {
    // Our writer uses JOSM's layout, so a JOSM-written file comes back unchanged.
    let Some(p) = data("base_map.osm") else {
        return;
    };
    let text = std::fs::read_to_string(&p).unwrap();
    let out = osmag::parse_document(&text, "base_map.osm")
        .unwrap()
        .to_xml();
    assert!(out == text, "base_map.osm is not reproduced exactly");
}

/// Deterministic pseudo-random numbers (SplitMix64) so failures reproduce.
fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn bvh_matches_brute_force_on_the_real_map() {
    let Some(m) = load("AP_MAP.osm") else { return };
    let mut s = 7u64;
    let mut total = 0;
    for &level in m.levels() {
        let (lo, hi) = m.bounds(level).unwrap();
        let r = |s: &mut u64| {
            [
                lo[0] + (hi[0] - lo[0]) * splitmix(s),
                lo[1] + (hi[1] - lo[1]) * splitmix(s),
            ]
        };
        for _ in 0..500 {
            let (a, b) = (r(&mut s), r(&mut s));
            let n = m.crossings(level, a, b);
            assert_eq!(n, m.crossings_brute_force(level, a, b));
            assert_eq!(n, m.crossings(level, b, a));
            total += n;
        }
        // Segments between existing wall vertices hit every degenerate case.
        let walls = m.walls_on(level);
        for i in (0..walls.len()).step_by(7) {
            let j = (i * 31 + 17) % walls.len();
            let (a, b) = (walls[i].a, walls[j].b);
            assert_eq!(
                m.crossings(level, a, b),
                m.crossings_brute_force(level, a, b),
                "{a:?}→{b:?}"
            );
        }
    }
    assert!(
        total > 1000,
        "random segments across a building cross walls: {total}"
    );
}
