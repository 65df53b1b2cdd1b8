//! Fuzzes the reference-fixes parser (`eval --reference`, a file from another implementation):
//! no input may panic, and every accepted fix is a real coordinate with a unique node id.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../src/reference.rs"]
#[allow(dead_code)]
mod reference;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(fixes) = reference::parse_reference(text, "fuzz") {
        assert!(!fixes.is_empty());
        for w in fixes.windows(2) {
            assert!(w[0].id < w[1].id, "sorted and unique");
        }
        for f in &fixes {
            if let Some((lat, lon)) = f.lat_lon {
                assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0);
            }
        }
    }
});
