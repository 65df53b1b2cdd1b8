//! How long parsing a GET_SCAN dump takes: one busy office floor is ~100 BSSes per scan.

use osmag::MacAddr;
use scanner::Bss;
use scanner::wire::{encode_bss, encode_scan_message, parse_scan_message};

fn main() {
    divan::main();
}

fn dump(n: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|i| {
            let b = Bss {
                bssid: MacAddr([0x9c, 0xb2, 0xe8, 0x92, (i >> 4) as u8, (i & 0xf) as u8]),
                frequency_mhz: if i % 2 == 0 { 2437 } else { 5180 },
                signal_dbm: -40.0 - (i % 50) as f64,
                age_ms: 120,
                last_seen_boottime_ns: Some(5_000_000_000 + i as u64),
                ssid: Some(format!("ShanghaiTech-{i}")),
            };
            encode_scan_message(3, &encode_bss(&b))
        })
        .collect()
}

#[divan::bench(args = [10, 100, 500])]
fn parse_dump(bencher: divan::Bencher, n: usize) {
    let msgs = dump(n);
    bencher.bench(|| {
        msgs.iter()
            .filter_map(|m| parse_scan_message(divan::black_box(m)).ok().flatten())
            .count()
    });
}
