//! Benchmarks: loading each real file, and `crossings` per query (Bvh vs brute force).
//! Files come from ../shared; without it the real-file benches are skipped with a message.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is a failure report

use osmag::{Map, MapOptions};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn main() {
    divan::main();
}

fn data(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/shanghaitech")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIP: {} absent", p.display());
        None
    }
}

const FILES: &[&str] = &[
    "base_map.osm",
    "AP_MAP.osm",
    "FingerprintedAreas.osm",
    "wifi_data.osm",
];

/// Full load: XML parse + views + walls + indexes.
#[divan::bench(args = FILES, sample_count = 20)]
fn load_map(bencher: divan::Bencher, name: &str) {
    let Some(p) = data(name) else { return };
    let text = std::fs::read_to_string(p).unwrap_or_default();
    bencher.bench(|| Map::from_xml(divan::black_box(&text), name, &MapOptions::default()));
}

/// XML → raw document only.
#[divan::bench(args = FILES, sample_count = 20)]
fn parse_document(bencher: divan::Bencher, name: &str) {
    let Some(p) = data(name) else { return };
    let text = std::fs::read_to_string(p).unwrap_or_default();
    bencher.bench(|| osmag::parse_document(divan::black_box(&text), name));
}

/// Document → XML.
#[divan::bench(args = ["wifi_data.osm"], sample_count = 20)]
fn write_document(bencher: divan::Bencher, name: &str) {
    let Some(p) = data(name) else { return };
    let text = std::fs::read_to_string(p).unwrap_or_default();
    let Ok(doc) = osmag::parse_document(&text, name) else {
        return;
    };
    bencher.bench(|| divan::black_box(&doc).to_xml());
}

struct Queries {
    map: Map,
    /// (level, a, b): random segments inside each level's bounds; lengths up to the building.
    segs: Vec<(i32, [f64; 2], [f64; 2])>,
}

fn queries() -> Option<&'static Queries> {
    static Q: OnceLock<Option<Queries>> = OnceLock::new();
    Q.get_or_init(|| {
        let map = Map::from_file(&data("AP_MAP.osm")?, &MapOptions::default()).ok()?;
        let mut s = 0x1234_5678_u64;
        let mut r = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut segs = Vec::new();
        for _ in 0..1024 {
            let level = 1 + (r() * 2.0) as i32; // floors 1 and 2, where APs are
            let (lo, hi) = map.bounds(level)?;
            let p = |u: f64, v: f64| [lo[0] + (hi[0] - lo[0]) * u, lo[1] + (hi[1] - lo[1]) * v];
            segs.push((level, p(r(), r()), p(r(), r())));
        }
        Some(Queries { map, segs })
    })
    .as_ref()
}

/// AP-to-point style queries across the real building, Bvh index (per query).
#[divan::bench]
fn crossings_bvh(bencher: divan::Bencher) {
    let Some(q) = queries() else { return };
    let mut i = 0;
    bencher.bench_local(|| {
        let (l, a, b) = q.segs[i % q.segs.len()];
        i += 1;
        q.map.crossings(l, divan::black_box(a), divan::black_box(b))
    });
}

/// The same queries testing every wall of the level (per query).
#[divan::bench]
fn crossings_brute_force(bencher: divan::Bencher) {
    let Some(q) = queries() else { return };
    let mut i = 0;
    bencher.bench_local(|| {
        let (l, a, b) = q.segs[i % q.segs.len()];
        i += 1;
        q.map
            .crossings_brute_force(l, divan::black_box(a), divan::black_box(b))
    });
}

/// Short queries (≤ 5 m), typical of local refinement steps.
#[divan::bench]
fn crossings_bvh_short(bencher: divan::Bencher) {
    let Some(q) = queries() else { return };
    let mut i = 0;
    bencher.bench_local(|| {
        let (l, a, b) = q.segs[i % q.segs.len()];
        i += 1;
        let d = [b[0] - a[0], b[1] - a[1]];
        let n = d[0].hypot(d[1]).max(1e-9);
        let b = [a[0] + d[0] / n * 5.0, a[1] + d[1] / n * 5.0];
        q.map.crossings(l, divan::black_box(a), divan::black_box(b))
    });
}

/// Point queries: innermost area.
#[divan::bench]
fn area_at(bencher: divan::Bencher) {
    let Some(q) = queries() else { return };
    let mut i = 0;
    bencher.bench_local(|| {
        let (l, a, _) = q.segs[i % q.segs.len()];
        i += 1;
        q.map.area_at(l, divan::black_box(a)).map(|a| a.way_id)
    });
}
