//! Any bytes through the whole load path (UTF-8 check, XML, views, walls, indexes) and, when
//! they load, through write → re-read, which must reproduce the same document.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(doc) = osmag::parse_document(text, "fuzz") {
        let again = osmag::parse_document(&doc.to_xml(), "fuzz-rewritten")
            .expect("written documents must parse");
        assert_eq!(doc, again, "round trip changed the document");
    }
    if let Ok(map) = osmag::Map::from_xml(text, "fuzz", &osmag::MapOptions::default()) {
        for &l in map.levels() {
            if let Some((lo, hi)) = map.bounds(l) {
                let _ = map.crossings(l, lo, hi);
                let _ = map.area_at(l, [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]);
            }
        }
    }
});
