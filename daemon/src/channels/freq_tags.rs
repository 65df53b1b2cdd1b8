//! The `osmAG:WIFI:Frequency:*` tags of AP nodes: reading them (outside bytes from a map file,
//! so kept free of the daemon's other dependencies for the fuzz target in `daemon/fuzz/`) and
//! writing the ones `wifiloc map-aps` adds.

use std::collections::BTreeSet;

use osmag::Band;

/// Key prefix of an AP node's frequency tags (spelled as in `AP_MAP.osm`; matched ignoring case).
pub const FREQUENCY_TAG_PREFIX: &str = "osmAG:WIFI:Frequency:";
/// Lowest WiFi channel centre frequency we accept, MHz (2.4 GHz band).
pub const MIN_WIFI_MHZ: u32 = 2400;
/// Highest WiFi channel centre frequency we accept, MHz (top of 6 GHz).
pub const MAX_WIFI_MHZ: u32 = 7125;

/// Whether `mhz` can be a WiFi channel centre frequency, so typos like 36 are caught.
pub fn is_wifi_mhz(mhz: u32) -> bool {
    (MIN_WIFI_MHZ..=MAX_WIFI_MHZ).contains(&mhz)
}

/// What one `osmAG:WIFI:Frequency:*` tag says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrequencyTag {
    /// A channel centre frequency, MHz: usable for a limited scan.
    Channel(u32),
    /// Only a band (`AP_MAP.osm` style): too coarse to limit a scan.
    Band(Band),
    /// Neither; the `key=value` as written, for the message.
    Unreadable(String),
}

/// The frequency tags among an AP node's tags, in order.
pub fn frequency_tags(tags: &[(String, String)]) -> Vec<FrequencyTag> {
    let n = FREQUENCY_TAG_PREFIX.len();
    tags.iter()
        .filter(|(k, _)| {
            k.len() > n
                && k.is_char_boundary(n)
                && k[..n].eq_ignore_ascii_case(FREQUENCY_TAG_PREFIX)
        })
        .map(|(k, v)| {
            let t = v.trim();
            match t.parse::<u32>() {
                Ok(f) if is_wifi_mhz(f) => FrequencyTag::Channel(f),
                _ => match Band::from_label(t) {
                    Some(b) => FrequencyTag::Band(b),
                    None => FrequencyTag::Unreadable(format!("{k}={v}")),
                },
            }
        })
        .collect()
}

/// The tags `map-aps` writes for an AP heard at `freqs` (one per channel, ascending).
pub fn frequency_tag_pairs(freqs: &BTreeSet<u32>) -> Vec<(String, String)> {
    freqs
        .iter()
        .map(|f| (format!("{FREQUENCY_TAG_PREFIX}{f}"), f.to_string()))
        .collect()
}
