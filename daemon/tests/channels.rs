//! `channels = "map"` end to end through the binary: `map-aps` writes the channels every AP was
//! heard on as `osmAG:WIFI:Frequency:<MHz>` tags, so the compact AP map (no fingerprints) alone
//! gives the daemon its channel list; and the channel options are validated like every other.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;
use std::path::Path;

mod common;

use common::{ok, wifiloc};
use osmag::{Map, MapOptions};
use wifiloc::channels::{ChannelEvidence, HeardFrequencies, MapChannels, MapPlan};

#[test]
fn map_aps_tags_every_ap_with_its_channels() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (survey, truth, compact) = (p("survey.osm"), p("truth.osm"), p("compact.osm"));
    let demo = common::demo_map();
    ok(&[
        "simulate",
        "--map",
        demo.to_str().unwrap(),
        "--random-aps",
        "6",
        "--learn-aps",
        "3",
        "--poses",
        "200",
        "--seed",
        "3",
        "--out",
        &survey,
        "--truth-out",
        &truth,
    ]);
    let out = ok(&[
        "map-aps",
        "--survey",
        &survey,
        "--out",
        &compact,
        "--drop-fingerprints",
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let placed = summary["placed"].as_array().unwrap();
    assert!(!placed.is_empty(), "{summary}");

    let opts = MapOptions::default();
    let survey_map = Map::from_file(Path::new(&survey), &opts).unwrap();
    let heard = HeardFrequencies::from_fingerprints(survey_map.fingerprints());
    assert!(!heard.is_empty(), "the simulator writes frequencies");
    let aps_map = Map::from_file(Path::new(&compact), &opts).unwrap();
    assert!(aps_map.fingerprints().is_empty());
    assert_eq!(
        aps_map.access_points().len(),
        placed.len() + 3,
        "3 learn APs kept"
    );

    // Every AP, placed or kept learn AP, carries exactly the channels the survey heard it on.
    let channels = MapChannels::derive(&aps_map, None);
    let mut want_all = BTreeSet::new();
    for (ap, ch) in aps_map.access_points().iter().zip(&channels.aps) {
        let want = heard.of(ap.bssids.iter().map(|b| b.0));
        assert!(!want.is_empty(), "AP {} was heard", ap.node_id);
        assert_eq!(ch.evidence, ChannelEvidence::Tags, "AP {}", ap.node_id);
        assert_eq!(ch.freqs, want, "AP {}", ap.node_id);
        want_all.extend(want);
    }
    for p in placed {
        let f: BTreeSet<u32> = p["freqs_mhz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        assert!(!f.is_empty(), "{p}");
    }
    match channels.plan() {
        MapPlan::Limited(f, _) => assert_eq!(f, want_all.into_iter().collect::<Vec<_>>()),
        MapPlan::Full(why) => panic!("expected a channel list: {why}"),
    }

    // The text summary names the channels too.
    let text = ok(&["map-aps", "--survey", &survey, "--out", &p("full.osm")]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("placed APs tagged with the channels they were heard on"),
        "{text}"
    );
    assert!(text.contains("plus 3 kept learn APs"), "{text}");
}

#[test]
fn channel_options_are_validated_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("m.osm");
    std::fs::write(&map, "<osm/>").unwrap();
    let m = map.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["--source", "sim", "--channels", "map"],
            "only apply to the nl80211 source",
        ),
        (
            vec![
                "--interface",
                "wlan0",
                "--channels",
                "map",
                "--freq",
                "5180",
            ],
            "contradict",
        ),
        (
            vec!["--interface", "wlan0", "--channels", "most"],
            "unknown channels \"most\"",
        ),
        (
            vec!["--interface", "wlan0", "--full-scan-every", "5"],
            "full_scan_every only applies",
        ),
    ] {
        let mut a = vec!["daemon", "--config", "/dev/null", "--map", m];
        a.extend(args.iter().copied());
        let out = wifiloc(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains(needle), "{a:?}: {err}");
    }
}
