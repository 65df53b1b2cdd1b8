//! Feeds arbitrary bytes to every parser of kernel netlink bytes: none may panic, and any BSS
//! that parses must re-encode to bytes that parse again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use scanner::wire;

fuzz_target!(|data: &[u8]| {
    if let Ok(b) = wire::parse_bss(data) {
        // Whatever parsed is well-formed enough to encode and read back.
        let again = wire::parse_bss(&wire::encode_bss(&b));
        assert!(again.is_ok(), "re-encoded BSS failed to parse: {again:?}");
        assert_eq!(again.as_ref().map(|x| x.bssid).ok(), Some(b.bssid));
        assert_eq!(
            again.as_ref().map(|x| x.frequency_mhz).ok(),
            Some(b.frequency_mhz)
        );
    }
    let _ = wire::parse_scan_message(data);
    let _ = wire::parse_event(data);
    let _ = wire::parse_family(data);
    let _ = wire::ssid_from_ies(data);
    for a in wire::Attrs::new(data, "fuzz") {
        if a.is_err() {
            break;
        }
    }
});
