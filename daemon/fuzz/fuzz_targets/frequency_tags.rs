//! Fuzzes the AP nodes' frequency-tag reader (tag keys and values come from map files): no
//! input may panic, a channel is always a WiFi frequency, and the tags `map-aps` writes for the
//! channels found read back as exactly those channels.
#![no_main]

use std::collections::BTreeSet;

use libfuzzer_sys::fuzz_target;

#[path = "../../src/channels/freq_tags.rs"]
#[allow(dead_code)]
mod freq_tags;

use freq_tags::{FrequencyTag, frequency_tag_pairs, frequency_tags, is_wifi_mhz};

fuzz_target!(|data: &[u8]| {
    // Lines of "key=value" (or "value" alone, under the tag prefix) as the map would hold them.
    let text = String::from_utf8_lossy(data);
    let tags: Vec<(String, String)> = text
        .lines()
        .map(|l| match l.split_once('=') {
            Some((k, v)) => (k.to_string(), v.to_string()),
            None => (
                format!("{}{l}", freq_tags::FREQUENCY_TAG_PREFIX),
                l.to_string(),
            ),
        })
        .collect();
    let mut channels = BTreeSet::new();
    for t in frequency_tags(&tags) {
        if let FrequencyTag::Channel(f) = t {
            assert!(is_wifi_mhz(f));
            channels.insert(f);
        }
    }
    let back: BTreeSet<u32> = frequency_tags(&frequency_tag_pairs(&channels))
        .into_iter()
        .map(|t| match t {
            FrequencyTag::Channel(f) => f,
            other => panic!("written tag read back as {other:?}"),
        })
        .collect();
    assert_eq!(back, channels);
});
