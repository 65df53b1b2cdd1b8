//! Fuzzes the status socket's request parser (outside bytes from any local client) and the
//! line splitter's bound: no input may panic, and every accepted request re-encodes to a line
//! that parses back to the same request.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../src/proto.rs"]
#[allow(dead_code)]
mod proto;

fuzz_target!(|data: &[u8]| {
    match proto::parse_request(data) {
        Ok(req) => {
            let line = proto::encode_request(&req);
            assert_eq!(proto::parse_request(line.as_bytes()), Ok(req));
        }
        Err(e) => {
            let _ = (e.code(), e.to_string());
        }
    }
});
