//! Which channels the nl80211 source scans: every channel, an explicit list, or only the ones
//! the map's APs transmit on (`channels = "map"`).
//!
//! A full active 2.4 + 5 GHz scan takes ≈ 5 s (hwsim; 3–5 s on real cards), more than the 4 s
//! window, so a window holds at most one scan. Scanning only the map's channels takes
//! 0.3–0.5 s: many scans per window and better RSSI averaging. An AP's channels come from its
//! node's `osmAG:WIFI:Frequency:<MHz>` tags (what `wifiloc map-aps` writes), otherwise from the
//! frequencies at which the fingerprints (survey) heard its BSSIDs. One AP with neither makes
//! the whole plan a full scan, with the reason in the log and in `wifiloc status`: scanning too
//! little would silently lose that AP.
//!
//! Tag format. `AP_MAP.osm` (the paper's) writes `osmAG:WIFI:Frequency:<band>` = `<band>`
//! (`2.4G`, `5G`, `5.8G`): a band, not a channel, so it cannot limit a scan. We use the same key
//! prefix with a channel centre frequency in MHz as suffix and value
//! (`osmAG:WIFI:Frequency:5180` = `5180`); band values are recognised and reported as "only a
//! band", anything else as unreadable.

use std::collections::{BTreeSet, HashMap, HashSet};

use osmag::{Fingerprint, MacAddr, Map};
use scanner::{Scan, ScanError};
use serde::{Deserialize, Serialize};

pub mod freq_tags;
pub use freq_tags::{
    FREQUENCY_TAG_PREFIX, FrequencyTag, MAX_WIFI_MHZ, MIN_WIFI_MHZ, frequency_tag_pairs,
    frequency_tags, is_wifi_mhz,
};

/// Default of `full_scan_every` with `channels = "map"`: at ≈ 0.4 s per limited scan one full
/// scan (≈ 5 s) every ≈ 2 min, ≈ 4 % of the radio time, to notice an AP that moved channel.
pub const DEFAULT_FULL_SCAN_EVERY: u32 = 300;
/// Full scans after a failed channel list before the list is tried again (a transient netlink
/// error must not cost the fast scans for good; ≈ 100 s at 5 s per full scan).
pub const RETRY_LIMITED_AFTER: u32 = 20;
/// APs named in a "no known channel" message before it says "and N more".
const NAMED_UNKNOWN: usize = 4;

/// The frequencies at which fingerprints heard each BSSID and each radio (MAC without its last
/// hex digit), because the localizer matches scans by BSSID and then by radio.
#[derive(Debug, Clone, Default)]
pub struct HeardFrequencies {
    exact: HashMap<MacAddr, BTreeSet<u32>>,
    radio: HashMap<MacAddr, BTreeSet<u32>>,
}

impl HeardFrequencies {
    /// Collects every reading with a WiFi frequency (readings without one say nothing).
    pub fn from_fingerprints<'a>(fps: impl IntoIterator<Item = &'a Fingerprint>) -> Self {
        let mut h = HeardFrequencies::default();
        for fp in fps {
            for r in &fp.readings {
                if let Some(f) = r.freq_mhz {
                    h.add(r.bssid, f);
                }
            }
        }
        h
    }

    /// Records one sighting; frequencies outside WiFi's range are ignored.
    pub fn add(&mut self, bssid: MacAddr, mhz: u32) {
        if is_wifi_mhz(mhz) {
            self.exact.entry(bssid).or_default().insert(mhz);
            self.radio.entry(bssid.radio_key()).or_default().insert(mhz);
        }
    }

    /// Every frequency at which any of `bssids` (or a BSSID of the same radio) was heard.
    pub fn of(&self, bssids: impl IntoIterator<Item = MacAddr>) -> BTreeSet<u32> {
        let mut out = BTreeSet::new();
        for b in bssids {
            for set in [self.exact.get(&b), self.radio.get(&b.radio_key())]
                .into_iter()
                .flatten()
            {
                out.extend(set.iter().copied());
            }
        }
        out
    }

    /// No reading with a frequency at all.
    pub fn is_empty(&self) -> bool {
        self.exact.is_empty()
    }
}

/// How one AP's channels were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelEvidence {
    /// The node's `osmAG:WIFI:Frequency:<MHz>` tags.
    Tags,
    /// Frequencies at which fingerprints heard its BSSIDs.
    Survey,
    /// Neither: the plan must scan every channel.
    Unknown,
}

/// One map AP's channels and where they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct ApChannels {
    /// OSM node id.
    pub node_id: i64,
    /// Its name, for messages.
    pub name: Option<String>,
    /// Channels, MHz.
    pub freqs: BTreeSet<u32>,
    /// Where they came from.
    pub evidence: ChannelEvidence,
    /// Why no channel is known, or which tags could not be read.
    pub note: Option<String>,
}

impl ApChannels {
    fn label(&self) -> String {
        match &self.name {
            Some(n) => format!("AP node {} ({n})", self.node_id),
            None => format!("AP node {}", self.node_id),
        }
    }
}

/// The channels of every AP of a map, derived once per map load.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapChannels {
    /// One entry per AP node, in map order.
    pub aps: Vec<ApChannels>,
    bssids: HashSet<MacAddr>,
    radios: HashSet<MacAddr>,
}

/// What a map allows: a channel list, or (with the reason) every channel.
#[derive(Debug, Clone, PartialEq)]
pub enum MapPlan {
    /// Scan these channels (MHz, ascending); the text says where they came from.
    Limited(Vec<u32>, String),
    /// Some AP's channel is unknown: scan everything; the text says which and why.
    Full(String),
}

impl MapChannels {
    /// Derives every AP's channels from `map`'s tags, else from the fingerprints of `map` and
    /// of `survey` (the daemon's `--survey`), matched like the localizer matches (BSSID, then
    /// radio).
    pub fn derive(map: &Map, survey: Option<&Map>) -> MapChannels {
        let heard = HeardFrequencies::from_fingerprints(
            map.fingerprints()
                .iter()
                .chain(survey.map(|s| s.fingerprints()).unwrap_or_default()),
        );
        let mut out = MapChannels::default();
        for ap in map.access_points() {
            for (b, _) in &ap.bssids {
                out.bssids.insert(*b);
                out.radios.insert(b.radio_key());
            }
            let tags = frequency_tags(&ap.tags);
            let tagged: BTreeSet<u32> = tags
                .iter()
                .filter_map(|t| match t {
                    FrequencyTag::Channel(f) => Some(*f),
                    _ => None,
                })
                .collect();
            let bands: Vec<&str> = tags
                .iter()
                .filter_map(|t| match t {
                    FrequencyTag::Band(b) => Some(b.label()),
                    _ => None,
                })
                .collect();
            let unreadable: Vec<&str> = tags
                .iter()
                .filter_map(|t| match t {
                    FrequencyTag::Unreadable(s) => Some(s.as_str()),
                    _ => None,
                })
                .collect();
            let unreadable_note = (!unreadable.is_empty()).then(|| {
                format!(
                    "unreadable frequency tag {} (expected MHz, e.g. {FREQUENCY_TAG_PREFIX}5180=5180)",
                    unreadable.join(", ")
                )
            });
            let (freqs, evidence, note) = if !tagged.is_empty() {
                (tagged, ChannelEvidence::Tags, unreadable_note)
            } else {
                let from_survey = heard.of(ap.bssids.iter().map(|(b, _)| *b));
                if !from_survey.is_empty() {
                    (from_survey, ChannelEvidence::Survey, unreadable_note)
                } else {
                    let mut why = Vec::new();
                    if !bands.is_empty() {
                        why.push(format!("only band tags ({}), no channel", bands.join(", ")));
                    } else if let Some(u) = unreadable_note {
                        why.push(u);
                    } else {
                        why.push("no frequency tag".to_string());
                    }
                    why.push(if heard.is_empty() {
                        "no fingerprints with frequencies to learn from (pass --survey)".to_string()
                    } else {
                        "no fingerprint heard its BSSIDs".to_string()
                    });
                    (
                        BTreeSet::new(),
                        ChannelEvidence::Unknown,
                        Some(why.join(", ")),
                    )
                }
            };
            out.aps.push(ApChannels {
                node_id: ap.node_id,
                name: ap.name.clone().or_else(|| {
                    ap.tags
                        .iter()
                        .find(|(k, _)| k == "name")
                        .map(|(_, v)| v.clone())
                }),
                freqs,
                evidence,
                note,
            });
        }
        out
    }

    /// Every channel of every AP, ascending.
    pub fn freqs(&self) -> Vec<u32> {
        let all: BTreeSet<u32> = self
            .aps
            .iter()
            .flat_map(|a| a.freqs.iter().copied())
            .collect();
        all.into_iter().collect()
    }

    /// Whether a scanned BSSID belongs to a map AP (exactly or by radio), so a full scan can
    /// notice a map AP on a channel the map does not list.
    pub fn matches(&self, bssid: MacAddr) -> bool {
        self.bssids.contains(&bssid) || self.radios.contains(&bssid.radio_key())
    }

    /// Problems worth a warning even when the plan is fine (unreadable tags).
    pub fn warnings(&self) -> Vec<String> {
        self.aps
            .iter()
            .filter(|a| a.evidence != ChannelEvidence::Unknown)
            .filter_map(|a| a.note.as_ref().map(|n| format!("{}: {n}", a.label())))
            .collect()
    }

    /// The scan plan this map allows.
    pub fn plan(&self) -> MapPlan {
        let unknown: Vec<&ApChannels> = self
            .aps
            .iter()
            .filter(|a| a.evidence == ChannelEvidence::Unknown)
            .collect();
        if self.aps.is_empty() {
            return MapPlan::Full("the map has no AP nodes: scanning every channel".into());
        }
        if !unknown.is_empty() {
            let mut named: Vec<String> = unknown
                .iter()
                .take(NAMED_UNKNOWN)
                .map(|a| format!("{}: {}", a.label(), a.note.as_deref().unwrap_or("unknown")))
                .collect();
            if unknown.len() > NAMED_UNKNOWN {
                named.push(format!("and {} more", unknown.len() - NAMED_UNKNOWN));
            }
            return MapPlan::Full(format!(
                "{} of {} map APs have no known channel ({}): scanning every channel",
                unknown.len(),
                self.aps.len(),
                named.join("; ")
            ));
        }
        let freqs = self.freqs();
        let count = |e| self.aps.iter().filter(|a| a.evidence == e).count();
        let text = format!(
            "{} channels for {} map APs ({} from frequency tags, {} from the survey)",
            freqs.len(),
            self.aps.len(),
            count(ChannelEvidence::Tags),
            count(ChannelEvidence::Survey)
        );
        MapPlan::Limited(freqs, text)
    }
}

/// How the nl80211 source picks its channels (config `channels` / `freq` / `full_scan_every`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChannelMode {
    /// Every channel the regulatory domain allows (the default).
    All,
    /// Exactly these channels, MHz (`freq = [..]` / `--freq`).
    List(Vec<u32>),
    /// The loaded map's channels, recomputed on reload; every `full_scan_every`-th scan is a
    /// full one (0 = never) to notice APs that moved channel.
    Map {
        /// Limited scans between two full ones; 0 = no periodic full scan.
        full_scan_every: u32,
    },
}

impl ChannelMode {
    /// The config name: `all`, `list` or `map`.
    pub fn name(&self) -> &'static str {
        match self {
            ChannelMode::All => "all",
            ChannelMode::List(_) => "list",
            ChannelMode::Map { .. } => "map",
        }
    }

    /// What the source is opened with before the planner sets each scan's channels.
    pub fn initial_frequencies(&self) -> Vec<u32> {
        match self {
            ChannelMode::List(l) => l.clone(),
            _ => Vec::new(),
        }
    }
}

/// The channels of one scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ScanKind {
    /// Every channel.
    Full,
    /// These channels, MHz.
    Limited(Vec<u32>),
}

impl ScanKind {
    /// What to hand the source (empty = every channel).
    pub fn frequencies(&self) -> &[u32] {
        match self {
            ScanKind::Full => &[],
            ScanKind::Limited(f) => f,
        }
    }
}

/// Count and total duration of one kind of scan.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Timing {
    n: u64,
    total_s: f64,
}

impl Timing {
    fn add(&mut self, s: f64) {
        self.n += 1;
        self.total_s += s;
    }
    fn mean(&self) -> Option<f64> {
        (self.n > 0).then(|| self.total_s / self.n as f64)
    }
}

/// The channel plan as `wifiloc status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelsInfo {
    /// `all`, `list` or `map`.
    pub mode: String,
    /// Channels of the next limited scan, MHz (empty when every channel is scanned).
    #[serde(default)]
    pub scanning_mhz: Vec<u32>,
    /// Every channel is scanned (mode `all`, or `map` with an AP of unknown channel).
    #[serde(default)]
    pub all_channels: bool,
    /// Why this plan, in words.
    #[serde(default)]
    pub reason: String,
    /// Channels a periodic full scan found map APs on that the map does not list, MHz.
    #[serde(default)]
    pub learned_mhz: Vec<u32>,
    /// Limited scans between periodic full ones (mode `map`; 0 = none).
    #[serde(default)]
    pub full_scan_every: u32,
    /// Completed channel-limited scans.
    #[serde(default)]
    pub limited_scans: u64,
    /// Completed full scans.
    #[serde(default)]
    pub full_scans: u64,
    /// Mean duration of a limited scan, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_limited_scan_s: Option<f64>,
    /// Mean duration of a full scan, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_full_scan_s: Option<f64>,
    /// Duration of the last completed scan, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_scan_s: Option<f64>,
}

impl ChannelsInfo {
    /// One line for the log and `wifiloc status`.
    pub fn describe(&self) -> String {
        let list = if self.all_channels {
            "every channel".to_string()
        } else {
            format!(
                "{} MHz",
                self.scanning_mhz
                    .iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(",")
            )
        };
        let mut s = format!("{}: {list}", self.mode);
        if !self.reason.is_empty() {
            s.push_str(&format!(" ({})", self.reason));
        }
        if self.mode == "map" && !self.all_channels {
            if self.full_scan_every > 0 {
                s.push_str(&format!(
                    "; a full scan every {} scans",
                    self.full_scan_every
                ));
            } else {
                s.push_str("; no periodic full scan");
            }
        }
        s
    }
}

/// Decides each scan's channels and keeps their timings; shared by the scan thread (which
/// asks before and reports after every scan) and the main loop (map reloads, status).
#[derive(Debug, Clone)]
pub struct ScanPlanner {
    mode: ChannelMode,
    map: Option<MapChannels>,
    plan: Option<MapPlan>,
    learned: BTreeSet<u32>,
    since_full: u32,
    /// A limited scan failed in a way a bad channel could cause: the next scan is a full one,
    /// to tell an unsupported channel from a failing radio.
    probe: Option<String>,
    /// A limited scan failed while a full scan worked: scan everything for a while.
    limited_broken: Option<String>,
    /// Full scans since `limited_broken` was set.
    broken_for: u32,
    limited: Timing,
    full: Timing,
    last_scan_s: Option<f64>,
}

impl ScanPlanner {
    /// A planner without a map yet (mode `map` scans everything until [`Self::set_map`]).
    pub fn new(mode: ChannelMode) -> ScanPlanner {
        ScanPlanner {
            mode,
            map: None,
            plan: None,
            learned: BTreeSet::new(),
            since_full: 0,
            probe: None,
            limited_broken: None,
            broken_for: 0,
            limited: Timing::default(),
            full: Timing::default(),
            last_scan_s: None,
        }
    }

    /// The configured mode.
    pub fn mode(&self) -> &ChannelMode {
        &self.mode
    }

    /// Adopts a (re)loaded map's channels; learned channels and a broken-list verdict belong to
    /// the old map and are dropped. Returns the new plan's one-line description.
    pub fn set_map(&mut self, m: MapChannels) -> String {
        if let ChannelMode::Map { .. } = self.mode {
            for w in m.warnings() {
                tracing::warn!("{w}");
            }
            self.plan = Some(m.plan());
            self.map = Some(m);
            self.learned.clear();
            self.limited_broken = None;
            self.probe = None;
            self.since_full = 0;
            let line = self.info().describe();
            match &self.plan {
                Some(MapPlan::Full(why)) => tracing::warn!("channels = \"map\": {why}"),
                _ => tracing::info!("scan channels {line}"),
            }
            line
        } else {
            self.info().describe()
        }
    }

    fn map_list(&self) -> Option<Vec<u32>> {
        match &self.plan {
            Some(MapPlan::Limited(f, _)) => {
                let all: BTreeSet<u32> = f.iter().chain(&self.learned).copied().collect();
                Some(all.into_iter().collect())
            }
            _ => None,
        }
    }

    /// The channels of the next scan.
    pub fn next_scan(&mut self) -> ScanKind {
        match &self.mode {
            ChannelMode::All => ScanKind::Full,
            ChannelMode::List(l) => ScanKind::Limited(l.clone()),
            ChannelMode::Map { full_scan_every } => {
                let Some(list) = self.map_list() else {
                    return ScanKind::Full;
                };
                if self.limited_broken.is_some() && self.broken_for >= RETRY_LIMITED_AFTER {
                    tracing::info!("trying the map's channels again: {list:?}");
                    self.limited_broken = None;
                }
                if self.limited_broken.is_some() || self.probe.is_some() {
                    return ScanKind::Full;
                }
                if *full_scan_every > 0 && self.since_full >= *full_scan_every {
                    return ScanKind::Full;
                }
                ScanKind::Limited(list)
            }
        }
    }

    /// Records how a scan of `kind` went and took `secs`; learns channels from full scans and
    /// falls back to full scans when the channel list itself seems to be the problem.
    pub fn scan_done(&mut self, kind: &ScanKind, secs: f64, result: Result<&Scan, &ScanError>) {
        let is_map = matches!(self.mode, ChannelMode::Map { .. });
        match (kind, result) {
            (ScanKind::Limited(_), Ok(_)) => {
                self.limited.add(secs);
                self.last_scan_s = Some(secs);
                self.since_full = self.since_full.saturating_add(1);
                self.probe = None;
            }
            (ScanKind::Limited(list), Err(e)) => {
                if is_map && matches!(e, ScanError::Netlink(_)) {
                    tracing::info!(
                        "a scan of the map's channels failed ({e}); trying a full scan to see whether a channel is the cause"
                    );
                    self.probe = Some(format!("{e} (channels {list:?})"));
                }
            }
            (ScanKind::Full, Ok(scan)) => {
                self.full.add(secs);
                self.last_scan_s = Some(secs);
                self.since_full = 0;
                if let Some(why) = self.probe.take()
                    && matches!(self.plan, Some(MapPlan::Limited(..)))
                {
                    tracing::warn!(
                        "scanning only the map's channels fails but a full scan works: the radio \
                         probably does not support one of them; scanning every channel (the list \
                         is tried again after {RETRY_LIMITED_AFTER} full scans). Limited scan \
                         error: {why}"
                    );
                    self.limited_broken = Some(why);
                    self.broken_for = 0;
                } else if self.limited_broken.is_some() {
                    self.broken_for = self.broken_for.saturating_add(1);
                }
                self.learn(scan);
            }
            (ScanKind::Full, Err(_)) => {
                // The radio fails either way: the channel list is not to blame.
                self.probe = None;
            }
        }
    }

    /// Adds the channels on which a full scan heard map APs that the plan does not list.
    fn learn(&mut self, scan: &Scan) {
        let (Some(map), Some(list)) = (&self.map, self.map_list()) else {
            return;
        };
        let mut new = BTreeSet::new();
        for b in &scan.bss {
            if is_wifi_mhz(b.frequency_mhz)
                && !list.contains(&b.frequency_mhz)
                && map.matches(b.bssid)
            {
                tracing::info!(
                    bssid = %b.bssid,
                    mhz = b.frequency_mhz,
                    "a full scan heard a map AP on a channel the map does not list: scanning it from now on"
                );
                new.insert(b.frequency_mhz);
            }
        }
        self.learned.extend(new);
    }

    /// The plan and the timings for `wifiloc status`.
    pub fn info(&self) -> ChannelsInfo {
        let (scanning, all, reason) = match &self.mode {
            ChannelMode::All => (Vec::new(), true, "channels = \"all\"".to_string()),
            ChannelMode::List(l) => (l.clone(), false, "explicit freq list".to_string()),
            ChannelMode::Map { .. } => match (&self.plan, &self.limited_broken) {
                (None, _) => (
                    Vec::new(),
                    true,
                    "the map's channels are not known".to_string(),
                ),
                (Some(MapPlan::Full(why)), _) => (Vec::new(), true, why.clone()),
                (Some(MapPlan::Limited(..)), Some(why)) => (
                    Vec::new(),
                    true,
                    format!("the map's channels cannot be scanned ({why}); scanning every channel"),
                ),
                (Some(MapPlan::Limited(_, text)), None) => {
                    let mut text = text.clone();
                    if !self.learned.is_empty() {
                        text.push_str(&format!(
                            ", plus {} learned from full scans",
                            self.learned.len()
                        ));
                    }
                    (self.map_list().unwrap_or_default(), false, text)
                }
            },
        };
        ChannelsInfo {
            mode: self.mode.name().to_string(),
            scanning_mhz: scanning,
            all_channels: all,
            reason,
            learned_mhz: self.learned.iter().copied().collect(),
            full_scan_every: match self.mode {
                ChannelMode::Map { full_scan_every } => full_scan_every,
                _ => 0,
            },
            limited_scans: self.limited.n,
            full_scans: self.full.n,
            mean_limited_scan_s: self.limited.mean(),
            mean_full_scan_s: self.full.mean(),
            last_scan_s: self.last_scan_s,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::*;
    use osmag::MapOptions;
    use proptest::prelude::*;
    use scanner::{Bss, Provenance};

    fn mac(s: &str) -> MacAddr {
        s.parse().unwrap()
    }

    /// An AP node for [`map_xml`]: id, name, BSSIDs, extra tags.
    pub(crate) type TestAp<'a> = (i64, &'a str, &'a [&'a str], &'a [(&'a str, &'a str)]);

    /// A one-room map with the given AP nodes (each: id, name, BSSIDs, extra tags) and
    /// fingerprint nodes (each: readings as (BSSID, dBm, optional MHz)).
    pub(crate) fn map_xml(aps: &[TestAp<'_>], fps: &[&[(&str, Option<u32>)]]) -> String {
        let mut s = String::from("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>\n");
        let corners = [
            (31.0, 121.0),
            (31.0, 121.0002),
            (31.0002, 121.0002),
            (31.0002, 121.0),
        ];
        for (i, (la, lo)) in corners.iter().enumerate() {
            s.push_str(&format!(
                "  <node id='{}' lat='{la}' lon='{lo}' />\n",
                i + 1
            ));
        }
        for (id, name, bssids, tags) in aps {
            s.push_str(&format!(
                "  <node id='{id}' lat='31.0001' lon='121.0001'>\n"
            ));
            s.push_str(&format!("    <tag k='name' v='{name}' />\n"));
            s.push_str("    <tag k='osmAG:node:type' v='AP' />\n");
            s.push_str("    <tag k='osmAG:WiFi:AP:level' v='1' />\n");
            for (k, b) in bssids.iter().enumerate() {
                s.push_str(&format!("    <tag k='osmAG:WiFi:BSSID:{k}' v='{b}' />\n"));
            }
            for (k, v) in tags.iter() {
                s.push_str(&format!("    <tag k='{k}' v='{v}' />\n"));
            }
            s.push_str("  </node>\n");
        }
        for (i, readings) in fps.iter().enumerate() {
            s.push_str(&format!(
                "  <node id='{}' lat='31.00005' lon='121.00005'>\n",
                1000 + i
            ));
            s.push_str("    <tag k='osmAG:node:type' v='fingerprint' />\n");
            s.push_str("    <tag k='osmAG:WiFi:Fingerprint:Floor' v='1' />\n");
            for (k, (b, f)) in readings.iter().enumerate() {
                s.push_str(&format!("    <tag k='osmAG:WiFi:BSSID:{k}' v='{b}' />\n"));
                s.push_str(&format!("    <tag k='osmAG:WiFi:RSSI:{k}' v='-50' />\n"));
                if let Some(f) = f {
                    s.push_str(&format!("    <tag k='osmAG:WiFi:Freq:{k}' v='{f}' />\n"));
                }
            }
            s.push_str("  </node>\n");
        }
        s.push_str("  <way id='-1000'>\n");
        for i in [1, 2, 3, 4, 1] {
            s.push_str(&format!("    <nd ref='{i}' />\n"));
        }
        s.push_str("    <tag k='level' v='1' />\n    <tag k='name' v='room' />\n");
        s.push_str(
            "    <tag k='osmAG:areaType' v='room' />\n    <tag k='osmAG:type' v='area' />\n",
        );
        s.push_str("  </way>\n</osm>\n");
        s
    }

    fn load(xml: &str) -> Map {
        let m = Map::from_xml(xml, "test.osm", &MapOptions::default()).unwrap();
        assert!(m.warnings().is_empty(), "{:?}", m.warnings());
        m
    }

    pub(crate) const A: &str = "02:00:00:00:00:10";
    const A2: &str = "02:00:00:00:00:15"; // same radio as A
    pub(crate) const B: &str = "02:00:00:00:01:20";
    pub(crate) const C: &str = "02:00:00:00:02:30";

    #[test]
    fn tags_win_then_survey_then_full_scan() {
        let xml = map_xml(
            &[
                (
                    -1,
                    "a",
                    &[A],
                    &[
                        ("osmAG:WIFI:Frequency:5180", "5180"),
                        ("osmAG:WIFI:Frequency:2412", "2412"),
                    ],
                ),
                (-2, "b", &[B], &[]),
            ],
            &[
                &[(B, Some(5200)), (A, Some(5745)), (C, Some(2437))],
                &[(B, Some(5200))],
            ],
        );
        let mc = MapChannels::derive(&load(&xml), None);
        assert_eq!(mc.aps[0].evidence, ChannelEvidence::Tags);
        assert_eq!(
            mc.aps[0].freqs,
            BTreeSet::from([2412, 5180]),
            "tags win over the survey's 5745"
        );
        assert_eq!(mc.aps[1].evidence, ChannelEvidence::Survey);
        assert_eq!(mc.aps[1].freqs, BTreeSet::from([5200]));
        match mc.plan() {
            MapPlan::Limited(f, text) => {
                assert_eq!(
                    f,
                    vec![2412, 5180, 5200],
                    "C is not a map AP: its 2437 is not scanned"
                );
                assert!(
                    text.contains("1 from frequency tags, 1 from the survey"),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn radio_siblings_count_and_untagged_frequencies_do_not() {
        // The map lists A; the survey heard A's radio sibling A2 at 5220 and A itself without a
        // frequency.
        let xml = map_xml(&[(-1, "a", &[A], &[])], &[&[(A2, Some(5220)), (A, None)]]);
        let mc = MapChannels::derive(&load(&xml), None);
        assert_eq!(mc.aps[0].freqs, BTreeSet::from([5220]));
        assert!(mc.matches(mac(A2)) && mc.matches(mac(A)) && !mc.matches(mac(B)));
    }

    #[test]
    fn an_ap_without_channel_forces_a_full_scan_and_says_why() {
        let xml = map_xml(
            &[
                (-1, "a", &[A], &[("osmAG:WIFI:Frequency:5180", "5180")]),
                (
                    -2,
                    "b",
                    &[B],
                    &[
                        ("osmAG:WIFI:Frequency:5G", "5G"),
                        ("osmAG:WIFI:Frequency:2.4G", "2.4G"),
                    ],
                ),
                (-3, "c", &[C], &[("osmAG:WIFI:Frequency:x", "5 GHz")]),
            ],
            &[&[(A, Some(5180))]],
        );
        let mc = MapChannels::derive(&load(&xml), None);
        let MapPlan::Full(why) = mc.plan() else {
            panic!("expected a full scan")
        };
        assert!(
            why.starts_with("2 of 3 map APs have no known channel"),
            "{why}"
        );
        assert!(
            why.contains("AP node -2 (b): only band tags (5G, 2.4G), no channel"),
            "{why}"
        );
        assert!(why.contains("no fingerprint heard its BSSIDs"), "{why}");
        assert!(
            why.contains("AP node -3 (c): unreadable frequency tag osmAG:WIFI:Frequency:x=5 GHz"),
            "{why}"
        );
        assert!(why.ends_with("scanning every channel"), "{why}");
    }

    #[test]
    fn no_fingerprints_at_all_says_pass_a_survey_and_the_survey_map_helps() {
        let aps: &[TestAp<'_>] = &[(-1, "a", &[A], &[])];
        let bare = load(&map_xml(aps, &[]));
        let MapPlan::Full(why) = MapChannels::derive(&bare, None).plan() else {
            panic!()
        };
        assert!(why.contains("pass --survey"), "{why}");
        let survey = load(&map_xml(&[], &[&[(A, Some(5320))]]));
        assert_eq!(
            MapChannels::derive(&bare, Some(&survey)).plan(),
            MapPlan::Limited(
                vec![5320],
                "1 channels for 1 map APs (0 from frequency tags, 1 from the survey)".into()
            )
        );
    }

    #[test]
    fn unreadable_tags_next_to_good_ones_are_warned_not_fatal() {
        let xml = map_xml(
            &[(
                -1,
                "a",
                &[A],
                &[
                    ("osmAG:WIFI:Frequency:5180", "5180"),
                    ("osmAG:wifi:frequency:9", "9"),
                ],
            )],
            &[],
        );
        let mc = MapChannels::derive(&load(&xml), None);
        assert_eq!(mc.aps[0].freqs, BTreeSet::from([5180]));
        let w = mc.warnings();
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("osmAG:wifi:frequency:9=9"), "{w:?}");
    }

    #[test]
    fn map_aps_tags_read_back() {
        let f = BTreeSet::from([2437, 5180]);
        let pairs = frequency_tag_pairs(&f);
        assert_eq!(
            pairs,
            vec![
                ("osmAG:WIFI:Frequency:2437".to_string(), "2437".to_string()),
                ("osmAG:WIFI:Frequency:5180".to_string(), "5180".to_string())
            ]
        );
        let back: BTreeSet<u32> = frequency_tags(&pairs)
            .into_iter()
            .map(|t| match t {
                FrequencyTag::Channel(c) => c,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(back, f);
    }

    #[test]
    fn shipped_fixture_ap_map_style_band_tags_are_not_channels() {
        // The paper's AP_MAP.osm style, shipped as a fixture (one AP node).
        let xml = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures/ap_map_band_tags.osm"),
        )
        .unwrap();
        let mc = MapChannels::derive(&load(&xml), None);
        assert_eq!(mc.aps.len(), 1);
        assert_eq!(mc.aps[0].evidence, ChannelEvidence::Unknown);
        assert!(
            mc.aps[0]
                .note
                .as_deref()
                .unwrap()
                .contains("only band tags (2.4G, 5G, 5.8G)")
        );
    }

    pub(crate) fn scan_of(bss: &[(&str, u32)]) -> Scan {
        Scan {
            boottime_ns: 1,
            unix_ns: 1,
            provenance: Provenance::Triggered,
            bss: bss
                .iter()
                .map(|(b, f)| Bss {
                    bssid: mac(b),
                    frequency_mhz: *f,
                    signal_dbm: -40.0,
                    age_ms: 0,
                    last_seen_boottime_ns: None,
                    ssid: None,
                })
                .collect(),
            truth: None,
        }
    }

    fn two_ap_map() -> MapChannels {
        let xml = map_xml(
            &[
                (-1, "a", &[A], &[("osmAG:WIFI:Frequency:5180", "5180")]),
                (-2, "b", &[B], &[("osmAG:WIFI:Frequency:5200", "5200")]),
            ],
            &[],
        );
        MapChannels::derive(&load(&xml), None)
    }

    #[test]
    fn periodic_full_scan_learns_a_moved_channel() {
        let mut p = ScanPlanner::new(ChannelMode::Map { full_scan_every: 2 });
        assert_eq!(p.next_scan(), ScanKind::Full, "no map yet: full scan");
        p.set_map(two_ap_map());
        let lim = ScanKind::Limited(vec![5180, 5200]);
        for _ in 0..2 {
            assert_eq!(p.next_scan(), lim);
            p.scan_done(&lim, 0.4, Ok(&scan_of(&[(A, 5180)])));
        }
        assert_eq!(
            p.next_scan(),
            ScanKind::Full,
            "every 2 limited scans a full one"
        );
        // B moved to 5240; C (not a map AP) is on 2437: only 5240 is learned.
        p.scan_done(
            &ScanKind::Full,
            5.0,
            Ok(&scan_of(&[(A, 5180), (B, 5240), (C, 2437)])),
        );
        assert_eq!(p.next_scan(), ScanKind::Limited(vec![5180, 5200, 5240]));
        let i = p.info();
        assert_eq!(i.learned_mhz, vec![5240]);
        assert_eq!((i.limited_scans, i.full_scans), (2, 1));
        assert_eq!(i.mean_limited_scan_s, Some(0.4));
        assert_eq!(i.mean_full_scan_s, Some(5.0));
        assert!(
            i.describe().starts_with("map: 5180,5200,5240 MHz"),
            "{}",
            i.describe()
        );
        assert!(
            i.describe().contains("a full scan every 2 scans"),
            "{}",
            i.describe()
        );
        // A reload forgets what the old map's scans learned.
        p.set_map(two_ap_map());
        assert_eq!(p.next_scan(), ScanKind::Limited(vec![5180, 5200]));
    }

    #[test]
    fn zero_means_no_periodic_full_scan() {
        let mut p = ScanPlanner::new(ChannelMode::Map { full_scan_every: 0 });
        p.set_map(two_ap_map());
        for _ in 0..1000 {
            let k = p.next_scan();
            assert!(matches!(k, ScanKind::Limited(_)));
            p.scan_done(&k, 0.3, Ok(&scan_of(&[])));
        }
    }

    #[test]
    fn a_failing_channel_list_falls_back_to_full_scans() {
        let mut p = ScanPlanner::new(ChannelMode::Map { full_scan_every: 0 });
        p.set_map(two_ap_map());
        let k = p.next_scan();
        p.scan_done(
            &k,
            0.0,
            Err(&ScanError::Netlink(
                "TRIGGER_SCAN on wlan0 failed: Invalid argument".into(),
            )),
        );
        assert_eq!(p.next_scan(), ScanKind::Full, "probe with a full scan");
        p.scan_done(&ScanKind::Full, 5.0, Ok(&scan_of(&[])));
        assert_eq!(
            p.next_scan(),
            ScanKind::Full,
            "the list is broken: stay full"
        );
        let i = p.info();
        assert!(
            i.all_channels && i.reason.contains("Invalid argument"),
            "{i:?}"
        );
        // ... for a while: then the list is tried again (a transient error must not cost the
        // fast scans for good).
        for _ in 0..RETRY_LIMITED_AFTER {
            assert_eq!(p.next_scan(), ScanKind::Full);
            p.scan_done(&ScanKind::Full, 5.0, Ok(&scan_of(&[])));
        }
        let k = p.next_scan();
        assert_eq!(k, ScanKind::Limited(vec![5180, 5200]));
        p.scan_done(&k, 0.3, Ok(&scan_of(&[])));
        assert!(!p.info().all_channels);
        // A radio that fails both ways does not condemn the list.
        let mut p = ScanPlanner::new(ChannelMode::Map { full_scan_every: 0 });
        p.set_map(two_ap_map());
        let k = p.next_scan();
        let e = ScanError::Netlink("x".into());
        p.scan_done(&k, 0.0, Err(&e));
        p.scan_done(&ScanKind::Full, 0.0, Err(&e));
        assert!(matches!(p.next_scan(), ScanKind::Limited(_)));
        // Interface trouble is not the list's fault either.
        let k = p.next_scan();
        p.scan_done(&k, 0.0, Err(&ScanError::InterfaceDown("wlan0".into())));
        assert!(matches!(p.next_scan(), ScanKind::Limited(_)));
    }

    #[test]
    fn all_and_list_modes_ignore_the_map() {
        let mut p = ScanPlanner::new(ChannelMode::All);
        p.set_map(two_ap_map());
        assert_eq!(p.next_scan(), ScanKind::Full);
        assert!(p.info().all_channels);
        let mut p = ScanPlanner::new(ChannelMode::List(vec![2412]));
        p.set_map(two_ap_map());
        assert_eq!(p.next_scan(), ScanKind::Limited(vec![2412]));
        assert_eq!(p.info().describe(), "list: 2412 MHz (explicit freq list)");
    }

    proptest! {
        /// Whatever a tag value holds, parsing never panics, and a channel is always in range.
        #[test]
        fn frequency_tags_never_panic(k in "osmAG:WIFI:Frequency:.{0,6}", v in ".{0,12}") {
            for t in frequency_tags(&[(k, v)]) {
                if let FrequencyTag::Channel(f) = t {
                    prop_assert!(is_wifi_mhz(f));
                }
            }
        }

        /// The derived list always covers every frequency a map AP was heard at (never too
        /// little), and nothing else.
        #[test]
        fn survey_channels_cover_every_sighting(
            sightings in proptest::collection::vec((0u8..3, 2400u32..2500), 1..20)
        ) {
            let macs = [A, B, C];
            let readings: Vec<(&str, Option<u32>)> =
                sightings.iter().map(|(i, f)| (macs[*i as usize], Some(*f))).collect();
            let xml = map_xml(&[(-1, "a", &[A], &[]), (-2, "b", &[B], &[])], &[&readings]);
            let mc = MapChannels::derive(&load(&xml), None);
            let want: BTreeSet<u32> = sightings.iter().filter(|(i, _)| *i < 2).map(|(_, f)| *f).collect();
            let heard_a = sightings.iter().any(|(i, _)| *i == 0);
            let heard_b = sightings.iter().any(|(i, _)| *i == 1);
            match mc.plan() {
                MapPlan::Limited(f, _) => {
                    prop_assert!(heard_a && heard_b);
                    prop_assert_eq!(f, want.into_iter().collect::<Vec<_>>());
                }
                MapPlan::Full(_) => prop_assert!(!(heard_a && heard_b)),
            }
        }
    }
}
