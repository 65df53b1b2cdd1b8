//! Arbitrary query segments (including NaN / infinities) on a fixed map: the Bvh must agree
//! with brute force and never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static MAP: OnceLock<osmag::Map> = OnceLock::new();

fuzz_target!(|q: [f64; 4]| {
    let map = MAP.get_or_init(|| {
        osmag::Map::from_xml(
            include_str!("../../tests/fixtures/two_rooms_door.osm"),
            "two_rooms_door.osm",
            &osmag::MapOptions::default(),
        )
        .expect("fixture loads")
    });
    let (a, b) = ([q[0], q[1]], [q[2], q[3]]);
    let n = map.crossings(1, a, b);
    // Beyond ~1e12 m orientation products overflow; such queries only need to not panic.
    if a.iter().chain(&b).all(|v| v.is_finite() && v.abs() < 1e12) {
        assert_eq!(n, map.crossings_brute_force(1, a, b));
    }
    let _ = map.is_indoors(1, a);
});
