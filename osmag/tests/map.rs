//! Behaviour on the shipped fixtures: views, walls, crossings, point queries, editing, errors.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is a failure report

use osmag::{AreaType, Band, MacAddr, Map, MapError, MapOptions, NewAccessPoint, WarningKind};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn load(name: &str) -> Map {
    Map::from_file(&fixture(name), &MapOptions::default()).unwrap()
}

fn mac(s: &str) -> MacAddr {
    s.parse().unwrap()
}

/// The fixture's design coordinates (metres from room A's south-west corner) in map metres.
fn at(map: &Map, x: f64, y: f64) -> [f64; 2] {
    let (lat, lon) = (
        31.17 + y / 110_872.390_687_104_17,
        121.59 + x / 95_334.417_035_954_47,
    );
    map.frame().to_local(lat, lon)
}

#[test]
fn two_rooms_views() {
    let m = load("two_rooms_door.osm");
    assert_eq!(m.levels(), &[1]);
    assert_eq!(m.areas().len(), 2);
    let a = &m.areas()[0];
    assert_eq!(a.name.as_deref(), Some("A"));
    assert_eq!(a.area_type, AreaType::Room);
    assert_eq!(a.parent.as_deref(), Some("F1"));
    assert_eq!(a.height, Some(3.2));
    assert_eq!(a.polygon.len(), 6, "closing node is not repeated");
    assert!((a.area_m2 - 12.0).abs() < 1e-3, "{}", a.area_m2);
    assert!((m.areas()[1].area_m2 - 12.0).abs() < 1e-3);
    assert_eq!(m.passages().len(), 1);
    let p = &m.passages()[0];
    assert_eq!((p.from.as_deref(), p.to.as_deref()), (Some("A"), Some("B")));
    assert!((osmag::geom::dist(p.a, p.b) - 1.0).abs() < 1e-4);
    // Frame origin is the centre of the area bounding box: design point (4, 1.5).
    let c = at(&m, 4.0, 1.5);
    assert!(c[0].abs() < 1e-3 && c[1].abs() < 1e-3, "{c:?}");
    assert!((m.level_z(1) - 3.2).abs() < 1e-12);
    assert!((m.level_z(-1) + 3.2).abs() < 1e-12);
    let (lo, hi) = m.bounds(1).unwrap();
    assert!((hi[0] - lo[0] - 8.0).abs() < 1e-3 && (hi[1] - lo[1] - 3.0).abs() < 1e-3);
    assert!(m.bounds(2).is_none());
    // A has no parent area in this map: one UnknownParent warning for "F1".
    assert!(
        m.warnings()
            .iter()
            .any(|w| w.kind == WarningKind::UnknownParent)
    );
}

#[test]
fn two_rooms_walls_are_deduplicated_split_and_door_cut() {
    let m = load("two_rooms_door.osm");
    // A: 6 edges; B: 4 edges of which (4,0)-(4,3) is split at A's vertices into 3 pieces that
    // coincide with A's; the door piece (4,1)-(4,2) is cut out → 6 + 3 - 1 = 8.
    assert_eq!(m.walls().len(), 8, "{:#?}", m.walls());
    let shared: Vec<_> = m.walls().iter().filter(|w| w.areas.len() == 2).collect();
    assert_eq!(shared.len(), 2);
    for w in &shared {
        assert!(!w.exterior, "shared wall is interior: {w:?}");
        assert!((w.length() - 1.0).abs() < 1e-3);
    }
    assert_eq!(m.walls().iter().filter(|w| w.exterior).count(), 6);
    let total: f64 = m.walls().iter().map(|w| w.length()).sum();
    // Outline 2·8 + 2·3 = 22 m, plus the shared wall 3 m minus the 1 m door.
    assert!((total - 24.0).abs() < 1e-3, "{total}");
    for (i, w) in m.walls().iter().enumerate() {
        assert_eq!(w.id.0 as usize, i);
        assert_eq!(m.wall(w.id).map(|x| x.id), Some(w.id));
    }
    assert!(
        !m.warnings()
            .iter()
            .any(|w| w.kind == WarningKind::PassageNotOnWall)
    );
}

#[test]
fn two_rooms_crossings_are_exact() {
    let m = load("two_rooms_door.osm");
    type Case = ((f64, f64), (f64, f64), usize);
    let cases: &[Case] = &[
        ((2.0, 1.5), (6.0, 1.5), 0),  // through the door
        ((2.0, 0.5), (6.0, 0.5), 1),  // through the shared wall below the door
        ((2.0, 2.5), (6.0, 2.5), 1),  // ... above the door
        ((2.0, 0.5), (10.0, 0.5), 2), // shared wall + B's east wall
        ((-1.0, 1.5), (9.0, 1.5), 2), // west wall, door, east wall
        ((-1.0, 0.5), (9.0, 0.5), 3), // west, shared, east
        ((2.0, -1.0), (2.0, 4.0), 2), // A's south and north walls
        ((1.0, 1.0), (3.0, 2.0), 0),  // inside A
        ((-1.0, -1.0), (-2.0, 5.0), 0),
        ((1.0, 0.5), (7.0, 2.5), 0), // diagonal: meets x=4 at y=1.5, inside the door
        ((1.0, 0.2), (7.0, 0.8), 1), // diagonal below the door
    ];
    for &((ax, ay), (bx, by), want) in cases {
        let (a, b) = (at(&m, ax, ay), at(&m, bx, by));
        assert_eq!(
            m.crossings(1, a, b),
            want,
            "({ax},{ay})→({bx},{by}): {:?}",
            m.crossed_walls(1, a, b)
        );
        assert_eq!(m.crossings(1, b, a), want, "reversed");
        assert_eq!(m.crossings_brute_force(1, a, b), want, "brute force");
        assert_eq!(m.crossed_walls(1, a, b).len(), want);
    }
    // Unknown level: no walls.
    assert_eq!(m.crossings(7, at(&m, 2.0, 0.5), at(&m, 6.0, 0.5)), 0);
    // Which walls: the shared piece below the door, owned by both rooms.
    let ids = m.crossed_walls(1, at(&m, 2.0, 0.5), at(&m, 6.0, 0.5));
    let w = m.wall(ids[0]).unwrap();
    let mut owners = w.areas.clone();
    owners.sort_unstable();
    assert_eq!(owners, vec![-11, -10]);
    // Non-finite input never panics and crosses nothing.
    assert_eq!(m.crossings(1, [f64::NAN, 0.0], [1.0, 1.0]), 0);
}

#[test]
fn two_rooms_point_queries() {
    let m = load("two_rooms_door.osm");
    assert_eq!(
        m.area_at(1, at(&m, 1.0, 1.0))
            .and_then(|a| a.name.as_deref()),
        Some("A")
    );
    assert_eq!(
        m.area_at(1, at(&m, 7.0, 2.0))
            .and_then(|a| a.name.as_deref()),
        Some("B")
    );
    assert!(m.area_at(1, at(&m, 9.0, 2.0)).is_none());
    assert!(m.is_indoors(1, at(&m, 5.0, 0.1)));
    assert!(!m.is_indoors(1, at(&m, -0.1, 1.0)));
    assert!(!m.is_indoors(2, at(&m, 1.0, 1.0)), "no areas on level 2");
}

#[test]
fn two_rooms_wifi_views() {
    let m = load("two_rooms_door.osm");
    assert_eq!(m.access_points().len(), 2);
    let ap = &m.access_points()[0];
    assert_eq!(ap.node_id, -100);
    assert_eq!(ap.name.as_deref(), Some("ap-A"));
    assert!(ap.learn, "\"True\" is truthy");
    assert_eq!(ap.level, 1);
    // Upper- and lower-case spellings of one MAC are one BSSID.
    assert_eq!(
        ap.bssids,
        vec![
            (mac("9c:b2:e8:92:9b:00"), Some(Band::G2_4)),
            (mac("9c:b2:e8:92:9b:20"), Some(Band::G5)),
        ]
    );
    assert!(
        m.warnings()
            .iter()
            .any(|w| w.kind == WarningKind::DuplicateBssid && w.element_id == -100)
    );
    let d = osmag::geom::dist(ap.xy, at(&m, 2.0, 1.5));
    assert!(d < 1e-3, "{d}");
    assert_eq!(
        m.access_points()[1].bssids,
        vec![(mac("5c:c0:a0:ac:58:b0"), None)]
    );
    assert!(!m.access_points()[1].learn);

    assert_eq!(m.fingerprints().len(), 1);
    let f = &m.fingerprints()[0];
    assert_eq!(f.level, 1);
    assert!(f.learn);
    assert_eq!(f.yaw, Some(1.25));
    assert_eq!(f.time_start_ns, Some(1_751_365_118_466_439_936));
    assert_eq!(f.readings.len(), 2);
    assert_eq!(f.readings[0].bssid, mac("9c:b2:e8:92:9b:00"));
    assert_eq!(f.readings[0].rssi_dbm, -61.5);
    assert_eq!(f.readings[0].freq_mhz, Some(2437));
    assert_eq!(f.readings[1].bssid, mac("5c:c0:a0:ac:58:b0"));
    assert_eq!(f.readings[1].freq_mhz, Some(5180));
}

#[test]
fn figure2_form_is_accepted_and_degenerate_area_is_reported() {
    let m = load("figure2.osm");
    assert_eq!(
        m.areas().len(),
        1,
        "untyped way with osmAG:areaType is an area"
    );
    let a = &m.areas()[0];
    assert!(!a.valid, "the four Figure 2 nodes are collinear");
    assert!(
        m.warnings()
            .iter()
            .any(|w| w.kind == WarningKind::DegeneratePolygon && w.element_id == -4001)
    );
    // Its edges remain walls (a collinear ring folds onto itself: 3 distinct pieces).
    assert_eq!(m.walls().len(), 3);
    assert!(m.area_at(1, a.polygon[1]).is_none());
    let ap = &m.access_points()[0];
    assert_eq!(ap.name.as_deref(), Some("1F-WiFi"));
    assert_eq!(ap.bssids, vec![(mac("9c:b2:e8:92:b4:d4"), None)]);
    let f = &m.fingerprints()[0];
    assert_eq!(f.readings.len(), 2);
    assert_eq!(f.readings[1].rssi_dbm, -78.0);
    assert_eq!(f.readings[1].freq_mhz, None);
}

#[test]
fn quirks_are_handled_and_reported() {
    let m = load("quirks.osm");
    let d = m.document();
    assert_eq!(d.node_count(), 12);
    assert_eq!(d.way_count(), 5);
    assert_eq!(d.relation_count(), 1);
    assert_eq!(d.root.attr("generator"), Some("hand & script"));
    // Areas: 20 (level 1), 21 bow tie + 22 unclosed (level 2); 23 has no integer level.
    let ids: Vec<i64> = m.areas().iter().map(|a| a.way_id).collect();
    assert_eq!(ids, vec![20, 21, 22]);
    assert_eq!(m.levels(), &[1, 2]);
    assert_eq!(m.areas()[0].name.as_deref(), Some("Hall <1>"));
    let kinds = |k: WarningKind| {
        m.warnings()
            .iter()
            .filter(|w| w.kind == k)
            .map(|w| w.element_id)
            .collect::<Vec<_>>()
    };
    assert_eq!(kinds(WarningKind::SelfIntersecting), vec![21]);
    assert!(m.areas()[1].self_intersecting);
    assert_eq!(kinds(WarningKind::NotClosed), vec![22]);
    assert_eq!(kinds(WarningKind::MissingLevel), vec![23]);
    assert_eq!(kinds(WarningKind::MissingNodeLevel), vec![12]);
    // Deleted AP node 9 is not an AP; node 10 (lower-case "ap", `level`) is.
    assert_eq!(m.access_points().len(), 1);
    let ap = &m.access_points()[0];
    assert_eq!(ap.node_id, 10);
    assert!(ap.learn);
    assert_eq!(
        ap.bssids,
        vec![
            (mac("aa:bb:cc:dd:ee:01"), None),
            (mac("aa:bb:cc:dd:ee:02"), None),
            (mac("aa:bb:cc:dd:ee:03"), None), // unknown band 7G: kept, no band
        ]
    );
    let bad: Vec<_> = kinds(WarningKind::BadTagValue);
    assert!(bad.iter().filter(|&&id| id == 10).count() >= 2, "{bad:?}");
    let comment = ap.tags.iter().find(|(k, _)| k == "comment").unwrap();
    assert_eq!(comment.1, "quote \" apostrophe ' tab\tnewline\nend");
    // Fingerprint: readings 1 and 2 in index order; 3 and 4 incomplete; 5 unparsable.
    let f = &m.fingerprints()[0];
    assert_eq!(f.readings.len(), 2);
    assert_eq!(f.readings[0].bssid, mac("aa:bb:cc:dd:ee:01"));
    assert_eq!(f.readings[0].rssi_dbm, 17.0, "artefacts are kept as read");
    assert_eq!(kinds(WarningKind::IncompleteReading), vec![11, 11]);
    assert!(bad.contains(&11));
    // The bow tie still contributes walls; the unclosed area is closed implicitly (4 edges).
    assert!(!m.walls_on(2).is_empty());
}

#[test]
fn round_trip_is_lossless_for_every_fixture() {
    for name in ["two_rooms_door.osm", "figure2.osm", "quirks.osm"] {
        let text = std::fs::read_to_string(fixture(name)).unwrap();
        let d1 = osmag::parse_document(&text, name).unwrap();
        let out = d1.to_xml();
        let d2 = osmag::parse_document(&out, "rewritten").unwrap();
        assert_eq!(d1, d2, "{name}");
        assert_eq!(out, d2.to_xml(), "{name}: writing is idempotent");
    }
    let text = std::fs::read_to_string(fixture("quirks.osm")).unwrap();
    let d = osmag::parse_document(&text, "q").unwrap();
    // Everything is kept: the comment inside node 3, <bounds>, <note> text, relation members,
    // prolog/epilog comments and the processing instruction.
    let out = d.to_xml();
    for needle in [
        "<!-- corner -->",
        "<bounds ",
        "free text &lt;kept&gt;",
        "<member type='way' ref='20' role='outer' />",
        "<!-- prolog comment -->",
        "<!-- epilog comment -->",
        "<?josm ignored-processing-instruction?>",
        "version='3'",
        "timestamp='2024-01-01T00:00:00Z'",
        "v='quote &quot; apostrophe &apos; tab&#9;newline&#10;end'",
    ] {
        assert!(out.contains(needle), "missing {needle:?} in\n{out}");
    }
}

#[test]
fn josm_normalisation_renames_coordinate_attributes_only() {
    let text = std::fs::read_to_string(fixture("figure2.osm")).unwrap();
    let mut d = osmag::parse_document(&text, "f2").unwrap();
    d.normalize_coordinate_attributes();
    let out = d.to_xml();
    assert!(!out.contains("latitude="));
    assert!(out.contains("lat='31.1795000000' lon='121.5910000000'"));
    let m1 = Map::from_xml(&text, "a", &MapOptions::default()).unwrap();
    let m2 = Map::from_xml(&out, "b", &MapOptions::default()).unwrap();
    assert_eq!(m1.areas()[0].polygon, m2.areas()[0].polygon);
}

#[test]
fn editing_access_points() {
    let m = load("two_rooms_door.osm");
    let new = NewAccessPoint {
        lat: 31.17001,
        lon: 121.59006,
        level: 1,
        bssids: vec![
            (mac("11:22:33:44:55:60"), Some(Band::G5)),
            (mac("11:22:33:44:55:61"), Some(Band::G5)),
            (mac("11:22:33:44:55:50"), Some(Band::G2_4)),
            (mac("11:22:33:44:55:70"), None),
        ],
        name: Some("mapped-1".into()),
        extra_tags: vec![("osmAG:WiFi:AP:fit_rms_db".into(), "3.1".into())],
    };
    // Add without replacing: both old APs stay.
    let m2 = m
        .with_access_points(std::slice::from_ref(&new), false)
        .unwrap();
    assert_eq!(m2.access_points().len(), 3);
    // Replace non-learn: AP -101 goes, learn AP -100 stays, the new one is added.
    let m3 = m
        .with_access_points(std::slice::from_ref(&new), true)
        .unwrap();
    let ids: Vec<i64> = m3.access_points().iter().map(|a| a.node_id).collect();
    assert_eq!(ids.len(), 2);
    assert_eq!(ids[0], -100);
    let added = &m3.access_points()[1];
    assert!(added.node_id < -200, "fresh negative id: {}", added.node_id);
    assert_eq!(added.bssids, new.bssids);
    assert_eq!(added.level, 1);
    assert_eq!(added.name.as_deref(), Some("mapped-1"));
    assert!((added.lat - new.lat).abs() < 1e-10 && (added.lon - new.lon).abs() < 1e-10);
    assert!(
        added
            .tags
            .contains(&("osmAG:WiFi:AP:fit_rms_db".into(), "3.1".into()))
    );
    // The rest of the document is untouched: same areas, walls, frame, fingerprints.
    assert_eq!(m3.frame(), m.frame(), "adding APs never moves the frame");
    assert_eq!(m3.walls().len(), m.walls().len());
    assert_eq!(m3.fingerprints().len(), 1);
    assert_eq!(m3.document().way_count(), m.document().way_count());
    // New node sits after the last node, before the ways.
    let names: Vec<&str> = m3.document().elements().map(|e| e.name.as_str()).collect();
    let last_node = names.iter().rposition(|n| *n == "node").unwrap();
    let first_way = names.iter().position(|n| *n == "way").unwrap();
    assert!(last_node < first_way);
    // Survives a write → read.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.osm");
    m3.write_atomic(&path).unwrap();
    let m4 = Map::from_file(&path, &MapOptions::default()).unwrap();
    assert_eq!(m4.document(), m3.document());
    assert_eq!(m4.access_points()[1].bssids, new.bssids);
    // Only the target file remains (the temporary was renamed away).
    let entries: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(entries.len(), 1);
    // Removal: only AP nodes, and only existing ones.
    let m5 = m3.without_access_points(&[-100]).unwrap();
    assert_eq!(m5.access_points().len(), 1);
    assert_eq!(m5.document().node_count(), m3.document().node_count() - 1);
    assert!(
        m3.without_access_points(&[-1]).is_err(),
        "-1 is a room corner"
    );
    assert!(m3.without_access_points(&[12345]).is_err());
    // Invalid positions are refused.
    let bad = NewAccessPoint {
        lat: f64::NAN,
        ..new
    };
    assert!(matches!(
        m.with_access_points(&[bad], false),
        Err(MapError::Edit { .. })
    ));
}

#[test]
fn atomic_write_failure_leaves_no_file() {
    let m = load("two_rooms_door.osm");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing-subdir").join("out.osm");
    let err = m.write_atomic(&path).unwrap_err();
    assert!(err.to_string().contains("out.osm"), "{err}");
    assert!(!path.exists());
}

#[test]
fn floor_height_is_configurable() {
    let opts = MapOptions {
        floor_height_m: 4.0,
    };
    let m = Map::from_file(&fixture("two_rooms_door.osm"), &opts).unwrap();
    assert_eq!(m.level_z(2), 8.0);
}

fn err_of(xml: &str) -> String {
    match Map::from_xml(xml, "bad.osm", &MapOptions::default()) {
        Ok(_) => panic!("expected an error for {xml}"),
        Err(e) => e.to_string(),
    }
}

const AREA: &str = "<node id='1' lat='31.17' lon='121.59'/><node id='2' lat='31.17' lon='121.5901'/>\
<node id='3' lat='31.1701' lon='121.5901'/>\
<way id='5'><nd ref='1'/><nd ref='2'/><nd ref='3'/><nd ref='1'/><tag k='osmAG:type' v='area'/><tag k='level' v='1'/></way>";

#[test]
fn errors_name_file_position_and_element() {
    let e = err_of("<osm>\n  <node id='1' lat='1' lon='2'>\n</osm>");
    assert!(e.starts_with("bad.osm:3:"), "{e}");
    assert!(e.contains("malformed XML"), "{e}");
    let e = err_of("<osm>\n<node id='1' lat='1' lon='2' lat='3'/></osm>");
    assert!(e.starts_with("bad.osm:2:"), "{e}");
    let e = err_of(&format!(
        "<osm>{AREA}<way id='77'><nd ref='1'/><nd ref='999'/></way></osm>"
    ));
    assert!(e.contains("way 77") && e.contains("node 999"), "{e}");
    let e = err_of(&format!(
        "<osm>{AREA}<node id='42' lat='north' lon='2'/></osm>"
    ));
    assert!(
        e.contains("node 42") && e.contains("\"north\" is not a number"),
        "{e}"
    );
    let e = err_of(&format!(
        "<osm>{AREA}<node id='43' lat='91' lon='2'/></osm>"
    ));
    assert!(e.contains("node 43") && e.contains("out of range"), "{e}");
    let e = err_of(&format!("<osm>{AREA}<node id='44' lat='1'/></osm>"));
    assert!(
        e.contains("node 44") && e.contains("missing longitude"),
        "{e}"
    );
    let e = err_of("<osm version='0.6'></osm>");
    assert!(e.contains("empty map"), "{e}");
    let e = err_of("<osm><node id='1' lat='1' lon='2'/></osm>");
    assert!(e.contains("no areas"), "{e}");
    let e = err_of("<gpx></gpx>");
    assert!(e.contains("expected <osm>"), "{e}");
    let e = err_of("");
    assert!(e.contains("no root element"), "{e}");
    let e = err_of("<osm><node id='x' lat='1' lon='2'/></osm>");
    assert!(e.contains("not an integer"), "{e}");
    let e = err_of("<osm><tag k='a' v='&bogus;'/></osm>");
    assert!(e.contains("bad.osm:1:"), "{e}");
    let e = err_of("<osm><!-- a -- b --></osm>");
    assert!(e.contains("malformed XML"), "{e}");
    let e = err_of("<osm></osm><osm></osm>");
    assert!(e.contains("more than one root"), "{e}");
    let e = err_of("junk<osm></osm>");
    assert!(e.contains("text outside the root"), "{e}");
    // Files: missing file names the path; invalid UTF-8 gives a position.
    let err = Map::from_file(Path::new("/nonexistent/x.osm"), &MapOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/x.osm"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("latin1.osm");
    std::fs::write(
        &p,
        b"<osm>\n<node id='1' lat='1' lon='2'><tag k='name' v='caf\xe9'/></node></osm>",
    )
    .unwrap();
    let err = Map::from_file(&p, &MapOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("latin1.osm:2:") && err.contains("UTF-8"),
        "{err}"
    );
}

/// Builds an osmAG map from design coordinates (metres) with the fixture's lat/lon scale.
/// A way of a design map: id, node refs, tags.
type DesignWay<'a> = (i64, &'a [i64], &'a [(&'a str, &'a str)]);

fn design_map(nodes: &[(i64, f64, f64)], ways: &[DesignWay<'_>]) -> Map {
    let mut s = String::from("<osm version='0.6'>\n");
    for &(id, x, y) in nodes {
        let lat = 31.17 + y / 110_872.390_687_104_17;
        let lon = 121.59 + x / 95_334.417_035_954_47;
        s += &format!("<node id='{id}' lat='{lat:.12}' lon='{lon:.12}'/>\n");
    }
    for (id, refs, tags) in ways {
        s += &format!("<way id='{id}'>");
        for r in refs.iter() {
            s += &format!("<nd ref='{r}'/>");
        }
        for (k, v) in tags.iter() {
            s += &format!("<tag k='{k}' v='{v}'/>");
        }
        s += "</way>\n";
    }
    s += "</osm>\n";
    Map::from_xml(&s, "design", &MapOptions::default()).unwrap()
}

#[test]
fn overlapping_collinear_edges_and_a_door_in_mid_wall() {
    // A = [0,4]×[0,3]; B = [4,8]×[-1,3], so B's west edge (4,-1)-(4,3) overlaps A's east edge
    // (4,0)-(4,3) without being identical. The door's nodes are in neither polygon.
    let area = [("osmAG:type", "area"), ("level", "0")];
    let door = [("osmAG:type", "passage"), ("level", "0")];
    let m = design_map(
        &[
            (1, 0.0, 0.0),
            (2, 4.0, 0.0),
            (3, 4.0, 3.0),
            (4, 0.0, 3.0),
            (5, 4.0, -1.0),
            (6, 8.0, -1.0),
            (7, 8.0, 3.0),
            (8, 4.0, 1.0),
            (9, 4.0, 2.0),
        ],
        &[
            (10, &[1, 2, 3, 4, 1], &area),
            (11, &[5, 6, 7, 3, 5], &area),
            (12, &[8, 9], &door),
        ],
    );
    // A: 4 edges; B: 3 + its west edge split at (4,0) into a shared piece and a lone piece;
    // the door splits the shared piece in two → 9 walls, 2 of them interior.
    assert_eq!(m.walls().len(), 9, "{:#?}", m.walls());
    assert_eq!(m.walls().iter().filter(|w| !w.exterior).count(), 2);
    assert!(m.warnings().is_empty(), "{:?}", m.warnings());
    let to = |x: f64, y: f64| {
        m.frame().to_local(
            31.17 + y / 110_872.390_687_104_17,
            121.59 + x / 95_334.417_035_954_47,
        )
    };
    for ((ax, ay), (bx, by), want) in [
        ((2.0, 1.5), (6.0, 1.5), 0),
        ((2.0, 0.5), (6.0, 0.5), 1),
        ((2.0, 2.5), (6.0, 2.5), 1),
        ((2.0, -0.5), (6.0, -0.5), 1),
        ((6.0, -2.0), (6.0, 4.0), 2),
        ((-1.0, 0.5), (9.0, 0.5), 3),
    ] {
        let (a, b) = (to(ax, ay), to(bx, by));
        assert_eq!(m.crossings(0, a, b), want, "({ax},{ay})→({bx},{by})");
        assert_eq!(m.crossings_brute_force(0, a, b), want);
    }
    // Levels may be zero or negative; level_z follows.
    assert_eq!(m.levels(), &[0]);
    assert_eq!(m.level_z(0), 0.0);
}

#[test]
fn dropping_fingerprints_keeps_geometry_and_aps() {
    let m = load("two_rooms_door.osm");
    assert!(!m.fingerprints().is_empty(), "fixture has fingerprints");
    let c = m.without_fingerprints().unwrap();
    assert!(c.fingerprints().is_empty());
    assert_eq!(c.access_points().len(), m.access_points().len());
    assert_eq!(c.areas().len(), m.areas().len());
    assert_eq!(c.walls().len(), m.walls().len());
    assert!(c.to_xml().len() < m.to_xml().len());
    // A fingerprint-tagged node that a way uses is geometry: it stays.
    let xml = format!(
        "<osm>{}<node id='9' lat='31.1700' lon='121.5900'><tag k='osmAG:node:type' v='fingerprint'/></node></osm>",
        AREA.replace("<node id='1' lat='31.17' lon='121.59'/>", "<node id='1' lat='31.17' lon='121.59'><tag k='osmAG:node:type' v='fingerprint'/></node>")
    );
    let m = Map::from_xml(&xml, "t.osm", &MapOptions::default()).unwrap();
    let c = m.without_fingerprints().unwrap();
    assert_eq!(
        c.document().node_count(),
        3,
        "node 1 (used by way 5) kept, node 9 dropped"
    );
}
