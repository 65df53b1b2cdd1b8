//! Property tests: random documents round-trip losslessly; random input never panics;
//! the Bvh agrees with brute force and crossing counts do not depend on direction.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is a failure report

use osmag::doc::{Content, Document, Element};
use osmag::{Map, MapOptions};
use proptest::prelude::*;
use std::path::Path;

/// Text with the characters that need escaping, plus non-ASCII.
fn tricky_text() -> impl Strategy<Value = String> {
    proptest::string::string_regex("[a-zA-Z0-9 :_.&<>'\"\t\nµé°-]{0,12}").unwrap()
}

/// XML names (element and attribute), optionally with a prefix-like colon.
fn xml_name() -> impl Strategy<Value = String> {
    proptest::string::string_regex("[a-zA-Z_][a-zA-Z0-9_.-]{0,6}(:[a-zA-Z][a-zA-Z0-9]{0,4})?")
        .unwrap()
}

fn attrs() -> impl Strategy<Value = Vec<(String, String)>> {
    proptest::collection::vec((xml_name(), tricky_text()), 0..4).prop_map(|v| {
        // XML forbids duplicate attribute names.
        let mut seen = std::collections::HashSet::new();
        v.into_iter()
            .filter(|(k, _)| seen.insert(k.clone()))
            .collect()
    })
}

fn comment() -> impl Strategy<Value = String> {
    proptest::string::string_regex("[a-z <>&'\"]{0,10}")
        .unwrap()
        .prop_map(|s| s.replace("--", "-"))
        .prop_filter("no trailing dash", |s| !s.ends_with('-'))
}

fn text() -> impl Strategy<Value = String> {
    // Stored text is trimmed and non-empty (see doc.rs invariants).
    tricky_text().prop_filter_map("non-empty trimmed", |s| {
        let t = s.trim().to_string();
        (!t.is_empty()).then_some(t)
    })
}

fn leaf_element() -> impl Strategy<Value = Element> {
    (xml_name(), attrs()).prop_map(|(name, attrs)| Element::new(&name, attrs))
}

fn element() -> impl Strategy<Value = Element> {
    leaf_element().prop_recursive(3, 24, 5, |inner| {
        (
            xml_name(),
            attrs(),
            proptest::collection::vec(
                prop_oneof![
                    4 => inner.prop_map(Content::Element),
                    1 => comment().prop_map(Content::Comment),
                    1 => text().prop_map(Content::Text),
                ],
                0..5,
            ),
        )
            .prop_map(|(name, attrs, children)| {
                // Adjacent text pieces would merge when re-read; keep at most one in a row.
                let mut kids: Vec<Content> = Vec::new();
                for c in children {
                    if matches!(
                        (&c, kids.last()),
                        (Content::Text(_), Some(Content::Text(_)))
                    ) {
                        continue;
                    }
                    kids.push(c);
                }
                let mut e = Element::new(&name, attrs);
                e.children = kids;
                e
            })
    })
}

fn document() -> impl Strategy<Value = Document> {
    (
        proptest::collection::vec(comment().prop_map(Content::Comment), 0..2),
        attrs(),
        proptest::collection::vec(element().prop_map(Content::Element), 0..6),
        proptest::collection::vec(comment().prop_map(Content::Comment), 0..2),
    )
        .prop_map(|(prolog, root_attrs, children, epilog)| {
            let mut root = Element::new("osm", root_attrs);
            root.children = children;
            Document {
                prolog,
                root,
                epilog,
            }
        })
}

/// A random osmAG-like map: rectangles (areas) on random levels with tagged AP nodes.
fn random_map_xml() -> impl Strategy<Value = String> {
    proptest::collection::vec(
        (0.0..100.0f64, 0.0..100.0f64, 0.5..20.0f64, 0.5..20.0f64, -1..3i32),
        1..8,
    )
    .prop_map(|rects| {
        let mut s = String::from("<?xml version='1.0'?>\n<osm version='0.6'>\n");
        let mut ways = String::new();
        let mut id = 1;
        for (k, (x, y, w, h, level)) in rects.into_iter().enumerate() {
            let first = id;
            for (dx, dy) in [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)] {
                let lat = 31.17 + (y + dy) / 110_872.39;
                let lon = 121.59 + (x + dx) / 95_334.42;
                s += &format!("<node id='{id}' lat='{lat:.11}' lon='{lon:.11}'/>\n");
                id += 1;
            }
            ways += &format!(
                "<way id='{}'><nd ref='{first}'/><nd ref='{}'/><nd ref='{}'/><nd ref='{}'/><nd ref='{first}'/>\
                 <tag k='osmAG:type' v='area'/><tag k='level' v='{level}'/><tag k='name' v='r{k}'/></way>\n",
                1000 + k,
                first + 1,
                first + 2,
                first + 3
            );
        }
        s += &format!(
            "<node id='{id}' lat='31.1701' lon='121.5901'><tag k='osmAG:node:type' v='AP'/>\
             <tag k='osmAG:WiFi:AP:level' v='1'/><tag k='osmAG:WiFi:BSSID:5G:0' v='aa:bb:cc:dd:ee:ff'/></node>\n"
        );
        s + &ways + "</osm>\n"
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn random_documents_round_trip(doc in document()) {
        let xml = doc.to_xml();
        let back = osmag::parse_document(&xml, "prop").map_err(|e| TestCaseError::fail(format!("{e}\n{xml}")))?;
        prop_assert_eq!(&back, &doc, "{}", xml);
        prop_assert_eq!(back.to_xml(), xml);
    }

    #[test]
    fn random_maps_round_trip_and_keep_views(xml in random_map_xml()) {
        let m = Map::from_xml(&xml, "prop", &MapOptions::default()).unwrap();
        let again = Map::from_xml(&m.to_xml(), "again", &MapOptions::default()).unwrap();
        prop_assert_eq!(m.document(), again.document());
        prop_assert_eq!(m.frame(), again.frame());
        prop_assert_eq!(m.walls().len(), again.walls().len());
        prop_assert_eq!(m.access_points().len(), 1);
    }

    #[test]
    fn random_strings_never_panic(s in "\\PC{0,200}") {
        let _ = Map::from_xml(&s, "fuzz", &MapOptions::default());
    }

    #[test]
    fn xml_like_garbage_never_panics(parts in proptest::collection::vec(
        prop_oneof![
            Just("<osm>".to_string()), Just("</osm>".to_string()), Just("<node id='1' lat='1' lon='2'/>".to_string()),
            Just("<way id='2'>".to_string()), Just("</way>".to_string()), Just("<nd ref='1'/>".to_string()),
            Just("<tag k='osmAG:type' v='area'/>".to_string()), Just("<tag k='level' v='1'/>".to_string()),
            Just("<!--".to_string()), Just("-->".to_string()), Just("&amp;".to_string()), Just("&#0;".to_string()),
            Just("<![CDATA[x]]>".to_string()), Just("<?pi x?>".to_string()), Just("'".to_string()), Just("\"".to_string()),
            "[ -~]{0,5}",
        ], 0..30)) {
        let s: String = parts.concat();
        let _ = Map::from_xml(&s, "fuzz", &MapOptions::default());
    }

    #[test]
    fn mutated_fixture_never_panics(pos in 0usize..10_000, len in 0usize..40, junk in "\\PC{0,8}") {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/quirks.osm");
        let text = std::fs::read_to_string(path).unwrap();
        let mut cut = pos.min(text.len());
        while !text.is_char_boundary(cut) { cut -= 1; }
        let mut end = (cut + len).min(text.len());
        while !text.is_char_boundary(end) { end -= 1; }
        let mutated = format!("{}{}{}", &text[..cut], junk, &text[end..]);
        let _ = Map::from_xml(&mutated, "fuzz", &MapOptions::default());
    }

    #[test]
    fn bvh_equals_brute_force_and_is_symmetric(
        ax in -3.0..11.0f64, ay in -2.0..5.0f64, bx in -3.0..11.0f64, by in -2.0..5.0f64,
    ) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/two_rooms_door.osm");
        let m = Map::from_file(&path, &MapOptions::default()).unwrap();
        let to = |x: f64, y: f64| m.frame().to_local(31.17 + y / 110_872.39, 121.59 + x / 95_334.42);
        let (a, b) = (to(ax, ay), to(bx, by));
        let n = m.crossings(1, a, b);
        prop_assert_eq!(n, m.crossings_brute_force(1, a, b));
        prop_assert_eq!(n, m.crossings(1, b, a));
        prop_assert_eq!(m.crossed_walls(1, a, b), m.crossed_walls(1, b, a));
        // Through a building of two convex rooms, a segment crosses at most 4 wall lines.
        prop_assert!(n <= 4);
        // Both endpoints indoors in the same room → no wall between them (rooms are convex).
        if let (Some(ra), Some(rb)) = (m.area_at(1, a), m.area_at(1, b))
            && ra.way_id == rb.way_id
        {
            prop_assert_eq!(n, 0);
        }
    }
}

#[test]
fn random_bytes_never_panic() {
    // Byte-level garbage through the file path (UTF-8 decoding included).
    let dir = tempfile::tempdir().unwrap();
    let mut state = 1u64;
    for i in 0..300 {
        let len = (i * 7) % 300;
        let bytes: Vec<u8> = (0..len)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                let b = (state >> 33) as u8;
                // Bias towards XML punctuation so the parser gets past the first byte.
                match b % 8 {
                    0 => b'<',
                    1 => b'>',
                    2 => b'\'',
                    3 => b'/',
                    _ => b,
                }
            })
            .collect();
        let p = dir.path().join("x.osm");
        std::fs::write(&p, &bytes).unwrap();
        let _ = Map::from_file(&p, &MapOptions::default());
    }
}
