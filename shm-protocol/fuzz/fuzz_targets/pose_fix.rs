//! Any bytes a foreign publisher writes must decode without panicking, re-encode to the same
//! bytes, and give checked (never trusted) enums and area names.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shm_protocol::{AREA_NAME_CAPACITY, POSE_FIX_SIZE, PoseFix};

fuzz_target!(|data: &[u8]| {
    let (record, rest) = data.split_at(data.len().min(POSE_FIX_SIZE));
    match PoseFix::from_ne_bytes(record) {
        Ok(fix) => {
            assert_eq!(&fix.to_ne_bytes()[..], record);
            let _ = fix.status();
            let _ = fix.reason();
            let _ = fix.has_position();
            if let Ok(name) = fix.area_name() {
                assert!(name.len() < AREA_NAME_CAPACITY);
                assert_eq!(fix.area_name_lossy(), name);
            }
            let s = fix.summary();
            assert_eq!(s.seq, fix.seq);
        }
        Err(e) => assert_eq!(e.got, record.len()),
    }
    // the setters must keep the field a valid NUL-terminated string whatever the input
    if let Ok(name) = std::str::from_utf8(rest) {
        let mut f = PoseFix::default();
        let exact = f.set_area_name(name).is_ok();
        if exact {
            assert_eq!(f.area_name().ok(), Some(name));
        }
        let truncated = f.set_area_name_truncated(name);
        let got = f.area_name().map(str::to_owned);
        assert!(got.is_ok());
        let got = got.unwrap_or_default();
        assert!(name.starts_with(&got));
        assert_eq!(truncated, got != name);
    }
});
