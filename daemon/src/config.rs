//! Daemon configuration: raw TOML/flag values → one validated [`Config`].
//!
//! Like ripgrep, two layers: [`RawConfig`] mirrors the file and the command line (every field
//! optional, no meaning attached yet); [`Config::from_raw`] checks every field, collects *all*
//! problems (one message each) and only then hands the daemon a value it can trust.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use crate::channels::{ChannelMode, DEFAULT_FULL_SCAN_EVERY};

/// Where the daemon looks for its config when `--config` is not given.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/wifiloc/wifiloc.toml";
/// The iceoryx2 service the daemon publishes fixes on unless told otherwise.
pub const DEFAULT_SERVICE: &str = "wifiloc/pose";
/// The status socket unless told otherwise (systemd's tmpfiles.d creates its directory).
pub const DEFAULT_SOCKET: &str = "/run/wifiloc/wifiloc.sock";
/// The window the paper uses (3–5 s of scans per fix).
pub const DEFAULT_WINDOW_S: f64 = 4.0;
/// Shortest window allowed: fewer scans than this cannot average out fading.
pub const MIN_WINDOW_S: f64 = 3.0;
/// Longest window that needs no warning; longer ones blur a moving robot.
pub const MAX_QUIET_WINDOW_S: f64 = 5.0;
/// Longest window accepted at all.
pub const MAX_WINDOW_S: f64 = 60.0;
/// Fewest APs for a fix by default (trilateration in 2D needs three).
pub const DEFAULT_MIN_APS: u32 = 3;
/// Longest path a Unix socket address can hold (sun_path minus the NUL).
pub const MAX_SOCKET_PATH: usize = 107;
/// Longest iceoryx2 service name we accept (iceoryx2's own limit is larger; this keeps
/// the C side's buffers small).
pub const MAX_SERVICE_NAME: usize = 200;

/// Config values as written in the TOML file or given as flags; all optional, not yet checked.
///
/// The same struct is the file's schema (unknown keys are an error, so typos are caught) and
/// the flags (clap), so the help text and the file keys cannot drift apart.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub struct RawConfig {
    /// The osmAG map with AP nodes (as written by `wifiloc map-aps`).
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// A survey (osmAG fingerprint nodes, e.g. wifi_data.osm) to calibrate the signal model
    /// and build the radio map from; without it a generic model is used.
    #[arg(long, value_name = "FILE")]
    pub survey: Option<PathBuf>,
    /// The wireless interface to scan with (nl80211 source).
    #[arg(long, value_name = "IF")]
    pub interface: Option<String>,
    /// Where scans come from: `nl80211`, `replay:FILE` (recorded JSON lines or an osmAG file
    /// with fingerprint nodes) or `sim` (a simulated robot walking the map).
    #[arg(long, value_name = "SOURCE")]
    pub source: Option<String>,
    /// Scan window per fix, seconds (3–5; longer is accepted with a warning).
    #[arg(long, value_name = "SECS")]
    pub window: Option<f64>,
    /// Fewest matched APs for a fix; fewer gives a no-fix with a reason.
    #[arg(long, value_name = "N")]
    pub min_aps: Option<u32>,
    /// Localization method: robust (default), paper, centroid or knn.
    #[arg(long, value_name = "METHOD")]
    pub method: Option<String>,
    /// iceoryx2 service name fixes are published on.
    #[arg(long, value_name = "NAME")]
    pub service: Option<String>,
    /// Path of the status socket.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Log format: auto (journald under systemd, else human), human, json or journald.
    #[arg(long, value_name = "FORMAT")]
    pub log_format: Option<String>,
    /// Replay/simulation speed (1 = original timing, 0 = as fast as possible).
    #[arg(long, value_name = "FACTOR")]
    pub replay_speed: Option<f64>,
    /// Seed of the simulated source (same seed, same walk).
    #[arg(long, value_name = "N")]
    pub sim_seed: Option<u64>,
    /// nl80211: scan only these channels, MHz (e.g. 5180,5200; default all). Fewer
    /// channels make scans much faster, so more of them fit in a window.
    #[arg(long = "freq", value_name = "MHZ,...", value_delimiter = ',')]
    #[serde(default)]
    pub freq: Option<Vec<u32>>,
    /// nl80211: `all` channels (default) or only the channels the `map`'s APs transmit on
    /// (their frequency tags, else where the survey heard them; recomputed on reload).
    #[arg(long, value_name = "all|map")]
    pub channels: Option<String>,
    /// With `channels = "map"`: every N-th scan covers every channel, to notice an AP that
    /// moved channel (0 = never; default 300, ≈ one per 2 min).
    #[arg(long, value_name = "N")]
    pub full_scan_every: Option<u32>,
    /// Group whose members may subscribe to the fixes (the iceoryx2 files are shared with it):
    /// a group name, a gid, `auto` (the group of a setgid iceoryx2 root directory, as
    /// `wifiloc.tmpfiles` creates it; the default) or `off` (owner only). Without the key,
    /// `$WIFILOC_SHM_GROUP` is used if set.
    #[arg(long, value_name = "GROUP")]
    pub shm_group: Option<String>,
}

impl RawConfig {
    /// Reads a TOML config file that must exist (the caller decides whether absence is fine).
    pub fn from_file(path: &Path) -> Result<RawConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.to_path_buf(),
            source: e,
        })?;
        RawConfig::from_toml(&text, path)
    }

    /// Parses TOML text; `path` only names the file in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<RawConfig, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            msg: e.to_string().trim_end().to_string(),
        })
    }

    /// Values set in `over` win; the rest come from `self` (file, then flags on top).
    pub fn overlay(self, over: RawConfig) -> RawConfig {
        RawConfig {
            map: over.map.or(self.map),
            survey: over.survey.or(self.survey),
            interface: over.interface.or(self.interface),
            source: over.source.or(self.source),
            window: over.window.or(self.window),
            min_aps: over.min_aps.or(self.min_aps),
            method: over.method.or(self.method),
            service: over.service.or(self.service),
            socket: over.socket.or(self.socket),
            log_format: over.log_format.or(self.log_format),
            replay_speed: over.replay_speed.or(self.replay_speed),
            sim_seed: over.sim_seed.or(self.sim_seed),
            freq: over.freq.or(self.freq),
            channels: over.channels.or(self.channels),
            full_scan_every: over.full_scan_every.or(self.full_scan_every),
            shm_group: over.shm_group.or(self.shm_group),
        }
    }
}

/// Where scans come from, decided once at start-up.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// The kernel's nl80211 on a wireless interface.
    Nl80211 {
        /// Interface name, e.g. wlan0.
        interface: String,
        /// Which channels to scan.
        channels: ChannelMode,
    },
    /// A recording (JSON lines or osmAG fingerprint nodes).
    Replay {
        /// The recording.
        path: PathBuf,
        /// 1 = original timing, 0 = as fast as possible.
        speed: f64,
    },
    /// A simulated robot on the map's APs.
    Sim {
        /// Seed of the walk and the noise.
        seed: u64,
        /// 1 = one scan per simulated second, 0 = as fast as possible (tests).
        speed: f64,
    },
}

impl fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceSpec::Nl80211 {
                interface,
                channels,
            } => write!(f, "nl80211 on {interface} (channels: {})", channels.name()),
            SourceSpec::Replay { path, .. } => write!(f, "replay of {}", path.display()),
            SourceSpec::Sim { seed, .. } => write!(f, "simulation (seed {seed})"),
        }
    }
}

/// The localization methods `locate` offers; names match `wifiloc eval --method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Our method (the default).
    Robust,
    /// The paper's eq. 9, faithful.
    Paper,
    /// Weighted centroid of the strongest APs.
    Centroid,
    /// k-NN over fingerprint nodes in the map.
    Knn,
}

impl Method {
    /// Every method with its config name, for parsing and for messages.
    pub const ALL: [(&'static str, Method); 4] = [
        ("robust", Method::Robust),
        ("paper", Method::Paper),
        ("centroid", Method::Centroid),
        ("knn", Method::Knn),
    ];

    /// The config/CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Robust => "robust",
            Method::Paper => "paper",
            Method::Centroid => "centroid",
            Method::Knn => "knn",
        }
    }
}

/// How the daemon writes its log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// journald under systemd, human otherwise.
    Auto,
    /// Readable lines on stderr.
    Human,
    /// One JSON object per line on stderr.
    Json,
    /// Structured entries straight to journald.
    Journald,
}

/// The validated configuration the daemon runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The osmAG map with APs.
    pub map: PathBuf,
    /// Survey to calibrate on (re-read with the map on reload).
    pub survey: Option<PathBuf>,
    /// Where scans come from.
    pub source: SourceSpec,
    /// Scan window per fix.
    pub window: Duration,
    /// Fewest matched APs for a fix.
    pub min_aps: u32,
    /// Localization method.
    pub method: Method,
    /// iceoryx2 service name.
    pub service: String,
    /// Status socket path (`None`: no socket, used by `wifiloc demo --no-socket`).
    pub socket: Option<PathBuf>,
    /// Log format.
    pub log_format: LogFormat,
    /// Who besides the daemon's user may subscribe to the fixes.
    pub shm_group: shm_protocol::GroupSharing,
    /// Things an operator should know but that do not stop the start (e.g. a long window).
    pub warnings: Vec<String>,
}

/// One thing wrong with the configuration, phrased for the operator.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The config file is not valid TOML or has unknown keys.
    #[error("config file {path}: {msg}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The TOML parser's message (with line and column).
        msg: String,
    },
    /// Field-level problems, all of them.
    #[error("invalid configuration:\n{}", .0.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<String>),
}

impl Config {
    /// Loads the file (explicit path: must exist; default path: optional), applies the flags,
    /// and validates.
    pub fn load(explicit: Option<&Path>, flags: RawConfig) -> Result<Config, ConfigError> {
        let file = match explicit {
            Some(p) => RawConfig::from_file(p)?,
            None => {
                let p = Path::new(DEFAULT_CONFIG_PATH);
                if p.exists() {
                    RawConfig::from_file(p)?
                } else {
                    RawConfig::default()
                }
            }
        };
        Config::from_raw(file.overlay(flags))
    }

    /// Checks every field of `raw`; returns every problem at once, one message each.
    pub fn from_raw(raw: RawConfig) -> Result<Config, ConfigError> {
        let mut problems = Vec::new();
        let mut warnings = Vec::new();

        let map = match raw.map {
            None => {
                problems.push(
                    "no map given: set `map = \"FILE\"` in the config or pass --map FILE"
                        .to_string(),
                );
                PathBuf::new()
            }
            Some(p) => {
                if !p.is_file() {
                    problems.push(format!("map {}: no such file", p.display()));
                }
                p
            }
        };

        if let Some(s) = &raw.survey
            && !s.is_file()
        {
            problems.push(format!("survey {}: no such file", s.display()));
        }

        let channels = match parse_channels(
            raw.channels.as_deref(),
            raw.freq.as_deref(),
            raw.full_scan_every,
        ) {
            Ok(c) => Some(c),
            Err(mut e) => {
                problems.append(&mut e);
                None
            }
        };
        let source = match parse_source(
            raw.source.as_deref(),
            raw.interface.as_deref(),
            raw.replay_speed,
            raw.sim_seed,
            channels,
        ) {
            Ok(s) => Some(s),
            Err(mut e) => {
                problems.append(&mut e);
                None
            }
        };

        let window_s = raw.window.unwrap_or(DEFAULT_WINDOW_S);
        if !window_s.is_finite() || window_s < MIN_WINDOW_S {
            problems.push(format!(
                "window {window_s} s is too short: at least {MIN_WINDOW_S} s of scans are needed per fix (default {DEFAULT_WINDOW_S})"
            ));
        } else if window_s > MAX_WINDOW_S {
            problems.push(format!(
                "window {window_s} s is too long: at most {MAX_WINDOW_S} s (3–5 s is recommended)"
            ));
        } else if window_s > MAX_QUIET_WINDOW_S {
            warnings.push(format!(
                "window {window_s} s is longer than the recommended 3–5 s: fixes of a moving robot will lag and blur"
            ));
        }

        let min_aps = raw.min_aps.unwrap_or(DEFAULT_MIN_APS);
        if !(1..=64).contains(&min_aps) {
            problems.push(format!(
                "min_aps {min_aps} is out of range: expected 1 to 64"
            ));
        }

        let method = match raw.method.as_deref() {
            None => Method::Robust,
            Some(m) => match Method::ALL.iter().find(|(n, _)| *n == m) {
                Some((_, method)) => *method,
                None => {
                    problems.push(format!(
                        "unknown method {m:?}: expected one of {}",
                        Method::ALL.map(|(n, _)| n).join(", ")
                    ));
                    Method::Robust
                }
            },
        };

        let service = raw.service.unwrap_or_else(|| DEFAULT_SERVICE.to_string());
        if let Err(e) = check_service_name(&service) {
            problems.push(e);
        }

        let socket = raw.socket.unwrap_or_else(|| PathBuf::from(DEFAULT_SOCKET));
        if let Err(e) = check_socket_path(&socket) {
            problems.push(e);
        }

        let log_format = match raw.log_format.as_deref() {
            None | Some("auto") => LogFormat::Auto,
            Some("human") => LogFormat::Human,
            Some("json") => LogFormat::Json,
            Some("journald") => LogFormat::Journald,
            Some(other) => {
                problems.push(format!(
                    "unknown log format {other:?}: expected auto, human, json or journald"
                ));
                LogFormat::Auto
            }
        };

        let shm_group = match raw.shm_group.as_deref() {
            Some(g) => shm_protocol::GroupSharing::parse(g).map_err(|e| {
                format!("shm_group {g:?}: {e} (expected a group name, a gid, \"auto\" or \"off\")")
            }),
            None => crate::publish::sharing_from_env(),
        }
        .unwrap_or_else(|e| {
            problems.push(e);
            shm_protocol::GroupSharing::Off
        });

        match (problems.is_empty(), source) {
            (true, Some(source)) => Ok(Config {
                map,
                survey: raw.survey,
                source,
                window: Duration::from_secs_f64(window_s),
                min_aps,
                method,
                service,
                socket: Some(socket),
                log_format,
                shm_group,
                warnings,
            }),
            _ => Err(ConfigError::Invalid(problems)),
        }
    }
}

/// Parses `channels` / `freq` / `full_scan_every` into one mode; `None` for a mode means the
/// nl80211 keys were not used at all (so other sources need not complain). All problems returned.
fn parse_channels(
    channels: Option<&str>,
    freq: Option<&[u32]>,
    full_scan_every: Option<u32>,
) -> Result<Option<ChannelMode>, Vec<String>> {
    let mut problems = Vec::new();
    if let Some(f) = freq
        .unwrap_or_default()
        .iter()
        .find(|f| !crate::channels::is_wifi_mhz(**f))
    {
        problems.push(format!(
            "scan frequency {f} MHz is not a WiFi channel: expected 2400–7125 MHz, e.g. 2437 or 5180"
        ));
    }
    let freq = freq.filter(|f| !f.is_empty());
    let mode = match (channels.map(str::trim), freq) {
        (None, None) => None,
        (None, Some(f)) => Some(ChannelMode::List(f.to_vec())),
        (Some("all"), None) => Some(ChannelMode::All),
        (Some("map"), None) => Some(ChannelMode::Map {
            full_scan_every: full_scan_every.unwrap_or(DEFAULT_FULL_SCAN_EVERY),
        }),
        (Some(c @ ("all" | "map")), Some(f)) => {
            problems.push(format!(
                "channels = {c:?} and freq = {f:?} contradict each other: give an explicit freq list or channels = \"all\"/\"map\", not both"
            ));
            None
        }
        (Some(other), _) => {
            problems.push(format!(
                "unknown channels {other:?}: expected \"all\" (every channel), \"map\" (the map's APs' channels), or an explicit list with freq = [5180, ...]"
            ));
            None
        }
    };
    if full_scan_every.is_some() && !matches!(mode, Some(ChannelMode::Map { .. })) {
        problems.push(
            "full_scan_every only applies to channels = \"map\" (the other modes scan a fixed set of channels every time)"
                .to_string(),
        );
    }
    if problems.is_empty() {
        Ok(mode)
    } else {
        Err(problems)
    }
}

/// Parses `nl80211` / `replay:FILE` / `sim` with the fields each needs; all problems returned.
/// `channels` is `Some(None)` when the channel keys were not set, `None` when they were invalid
/// (already reported).
fn parse_source(
    source: Option<&str>,
    interface: Option<&str>,
    replay_speed: Option<f64>,
    sim_seed: Option<u64>,
    channels: Option<Option<ChannelMode>>,
) -> Result<SourceSpec, Vec<String>> {
    let mut problems = Vec::new();
    let spec = source.unwrap_or("nl80211").trim();
    if spec != "nl80211" && matches!(channels, Some(Some(_))) {
        problems.push(format!(
            "channels/freq/full_scan_every only apply to the nl80211 source, not {spec:?}: remove them or use source = \"nl80211\""
        ));
    }
    let result = if spec == "nl80211" {
        match interface.map(str::trim) {
            Some(i) if is_valid_ifname(i) => channels.map(|c| SourceSpec::Nl80211 {
                interface: i.to_string(),
                channels: c.unwrap_or(ChannelMode::All),
            }),
            Some(i) => {
                problems.push(format!(
                    "interface {i:?} is not a valid interface name: 1–15 characters, no '/', ':' or whitespace"
                ));
                None
            }
            None => {
                problems.push(
                    "the nl80211 source needs an interface: set `interface = \"wlan0\"` or pass --interface IF"
                        .to_string(),
                );
                None
            }
        }
    } else if let Some(file) = spec.strip_prefix("replay:") {
        let path = PathBuf::from(file);
        if file.is_empty() {
            problems.push(
                "source replay: needs a file, e.g. replay:/var/lib/wifiloc/scans.jsonl".to_string(),
            );
        } else if !path.is_file() {
            problems.push(format!("replay file {}: no such file", path.display()));
        }
        let speed = replay_speed.unwrap_or(1.0);
        if !speed.is_finite() || speed < 0.0 {
            problems.push(format!(
                "replay_speed {speed} is invalid: expected 0 (as fast as possible) or a positive factor"
            ));
        }
        Some(SourceSpec::Replay { path, speed })
    } else if spec == "sim" {
        let speed = replay_speed.unwrap_or(1.0);
        if !speed.is_finite() || speed < 0.0 {
            problems.push(format!(
                "replay_speed {speed} is invalid: expected 0 (as fast as possible) or a positive factor"
            ));
        }
        Some(SourceSpec::Sim {
            seed: sim_seed.unwrap_or(1),
            speed,
        })
    } else {
        problems.push(format!(
            "unknown source {spec:?}: expected nl80211, replay:FILE or sim"
        ));
        None
    };
    match result {
        Some(s) if problems.is_empty() => Ok(s),
        _ => Err(problems),
    }
}

/// Linux interface names: 1–15 bytes, no '/', ':', NUL or whitespace.
fn is_valid_ifname(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 15
        && !s
            .chars()
            .any(|c| c == '/' || c == ':' || c == '\0' || c.is_whitespace())
}

/// An iceoryx2 service name we can also pass to C subscribers unchanged.
fn check_service_name(s: &str) -> Result<(), String> {
    if s.is_empty() {
        return Err("service name is empty: expected e.g. wifiloc/pose".to_string());
    }
    if s.len() > MAX_SERVICE_NAME {
        return Err(format!(
            "service name is {} bytes long: at most {MAX_SERVICE_NAME}",
            s.len()
        ));
    }
    if let Some(c) = s
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '/' | '_' | '-' | '.')))
    {
        return Err(format!(
            "service name {s:?} contains {c:?}: use letters, digits, '/', '_', '-' and '.'"
        ));
    }
    Ok(())
}

/// A socket path the kernel can bind.
fn check_socket_path(p: &Path) -> Result<(), String> {
    let len = p.as_os_str().len();
    if len == 0 {
        return Err("socket path is empty".to_string());
    }
    if len > MAX_SOCKET_PATH {
        return Err(format!(
            "socket path {} is {len} bytes long: Unix sockets allow at most {MAX_SOCKET_PATH}",
            p.display()
        ));
    }
    if p.file_name().is_none() {
        return Err(format!("socket path {} names no file", p.display()));
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn problems(raw: RawConfig) -> Vec<String> {
        match Config::from_raw(raw) {
            Err(ConfigError::Invalid(p)) => p,
            other => panic!("expected problems, got {other:?}"),
        }
    }

    fn map_file() -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), "<osm/>").unwrap();
        f
    }

    fn sim(map: &Path) -> RawConfig {
        RawConfig {
            map: Some(map.to_path_buf()),
            source: Some("sim".into()),
            ..RawConfig::default()
        }
    }

    #[test]
    fn defaults_fill_in() {
        let m = map_file();
        let c = Config::from_raw(sim(m.path())).unwrap();
        assert_eq!(c.window, Duration::from_secs(4));
        assert_eq!(c.min_aps, 3);
        assert_eq!(c.method, Method::Robust);
        assert_eq!(c.service, "wifiloc/pose");
        assert_eq!(c.socket.as_deref(), Some(Path::new(DEFAULT_SOCKET)));
        assert_eq!(c.log_format, LogFormat::Auto);
        assert_eq!(
            c.source,
            SourceSpec::Sim {
                seed: 1,
                speed: 1.0
            }
        );
        assert!(c.warnings.is_empty());
    }

    #[test]
    fn every_problem_is_reported_once() {
        let p = problems(RawConfig {
            window: Some(1.0),
            min_aps: Some(0),
            method: Some("magic".into()),
            service: Some("bad name!".into()),
            log_format: Some("xml".into()),
            source: Some("nl80211".into()),
            ..RawConfig::default()
        });
        assert_eq!(p.len(), 7, "{p:#?}");
        assert!(p[0].contains("no map given"));
        assert!(p[1].contains("needs an interface"));
        assert!(p[2].contains("too short"));
        assert!(p[3].contains("min_aps 0"));
        assert!(p[4].contains("unknown method \"magic\""));
        assert!(p[5].contains("contains ' '"));
        assert!(p[6].contains("unknown log format"));
    }

    #[test]
    fn shm_group_is_parsed_and_bad_groups_are_named() {
        let m = map_file();
        let group = |g: &str| {
            Config::from_raw(RawConfig {
                shm_group: Some(g.into()),
                ..sim(m.path())
            })
        };
        assert_eq!(
            group("off").unwrap().shm_group,
            shm_protocol::GroupSharing::Off
        );
        assert_eq!(
            group("auto").unwrap().shm_group,
            shm_protocol::GroupSharing::Auto
        );
        assert_eq!(
            group("4242").unwrap().shm_group,
            shm_protocol::GroupSharing::Group(4242)
        );
        let p = problems(RawConfig {
            shm_group: Some("no-such-group-wifiloc-cfg".into()),
            ..sim(m.path())
        });
        assert_eq!(p.len(), 1, "{p:#?}");
        assert!(
            p[0].contains("shm_group") && p[0].contains("no-such-group-wifiloc-cfg"),
            "{p:#?}"
        );
        // The file key and the flag overlay like every other setting.
        let file = RawConfig::from_toml("shm_group = \"off\"", Path::new("x.toml")).unwrap();
        let merged = file.overlay(RawConfig {
            shm_group: Some("auto".into()),
            ..RawConfig::default()
        });
        assert_eq!(merged.shm_group.as_deref(), Some("auto"));
    }

    #[test]
    fn window_bounds() {
        let m = map_file();
        for (w, ok, warn) in [
            (3.0, true, false),
            (5.0, true, false),
            (2.9, false, false),
            (f64::NAN, false, false),
            (8.0, true, true),
            (61.0, false, false),
        ] {
            let r = Config::from_raw(RawConfig {
                window: Some(w),
                ..sim(m.path())
            });
            assert_eq!(r.is_ok(), ok, "window {w}");
            if let Ok(c) = r {
                assert_eq!(!c.warnings.is_empty(), warn, "window {w}");
            }
        }
    }

    #[test]
    fn sources() {
        let m = map_file();
        let c = Config::from_raw(RawConfig {
            source: None,
            interface: Some("wlan0".into()),
            ..sim(m.path())
        })
        .unwrap();
        assert_eq!(
            c.source,
            SourceSpec::Nl80211 {
                interface: "wlan0".into(),
                channels: ChannelMode::All
            }
        );
        let c = Config::from_raw(RawConfig {
            source: Some("nl80211".into()),
            interface: Some("wlan0".into()),
            freq: Some(vec![5180, 2437]),
            ..sim(m.path())
        })
        .unwrap();
        assert!(
            matches!(c.source, SourceSpec::Nl80211 { channels: ChannelMode::List(ref f), .. } if f == &[5180, 2437])
        );
        let p = problems(RawConfig {
            source: Some("nl80211".into()),
            interface: Some("wlan0".into()),
            freq: Some(vec![36]),
            ..sim(m.path())
        });
        assert!(p[0].contains("36 MHz"), "{p:?}");
        let c = Config::from_raw(RawConfig {
            source: Some(format!("replay:{}", m.path().display())),
            replay_speed: Some(0.0),
            ..sim(m.path())
        })
        .unwrap();
        assert!(matches!(c.source, SourceSpec::Replay { speed, .. } if speed == 0.0));
        let p = problems(RawConfig {
            source: Some("replay:/nonexistent/x.jsonl".into()),
            ..sim(m.path())
        });
        assert_eq!(p, vec!["replay file /nonexistent/x.jsonl: no such file"]);
        let p = problems(RawConfig {
            source: Some("wext".into()),
            ..sim(m.path())
        });
        assert!(p[0].contains("unknown source \"wext\""));
        let p = problems(RawConfig {
            source: Some("nl80211".into()),
            interface: Some("way-too-long-interface".into()),
            ..sim(m.path())
        });
        assert!(p[0].contains("not a valid interface name"));
    }

    fn nl(m: &Path) -> RawConfig {
        RawConfig {
            source: Some("nl80211".into()),
            interface: Some("wlan0".into()),
            ..sim(m)
        }
    }

    #[test]
    fn channel_modes() {
        let m = map_file();
        let mode = |raw: RawConfig| match Config::from_raw(raw).unwrap().source {
            SourceSpec::Nl80211 { channels, .. } => channels,
            other => panic!("{other:?}"),
        };
        assert_eq!(mode(nl(m.path())), ChannelMode::All);
        assert_eq!(
            mode(RawConfig {
                channels: Some("all".into()),
                ..nl(m.path())
            }),
            ChannelMode::All
        );
        assert_eq!(
            mode(RawConfig {
                channels: Some(" map ".into()),
                ..nl(m.path())
            }),
            ChannelMode::Map {
                full_scan_every: DEFAULT_FULL_SCAN_EVERY
            }
        );
        assert_eq!(
            mode(RawConfig {
                channels: Some("map".into()),
                full_scan_every: Some(0),
                ..nl(m.path())
            }),
            ChannelMode::Map { full_scan_every: 0 }
        );
        // An empty list means "all", as before.
        assert_eq!(
            mode(RawConfig {
                freq: Some(vec![]),
                ..nl(m.path())
            }),
            ChannelMode::All
        );
        // channels and freq together contradict; flags override a file's value first.
        let p = problems(RawConfig {
            channels: Some("map".into()),
            freq: Some(vec![5180]),
            ..nl(m.path())
        });
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("contradict"), "{p:?}");
        let file = RawConfig {
            channels: Some("map".into()),
            ..nl(m.path())
        };
        let flags = RawConfig {
            channels: Some("all".into()),
            ..RawConfig::default()
        };
        assert_eq!(mode(file.overlay(flags)), ChannelMode::All);
        let p = problems(RawConfig {
            channels: Some("mapped".into()),
            ..nl(m.path())
        });
        assert!(p[0].contains("unknown channels \"mapped\""), "{p:?}");
        let p = problems(RawConfig {
            full_scan_every: Some(10),
            ..nl(m.path())
        });
        assert!(p[0].contains("full_scan_every only applies"), "{p:?}");
        let p = problems(RawConfig {
            channels: Some("all".into()),
            full_scan_every: Some(10),
            ..nl(m.path())
        });
        assert!(p[0].contains("full_scan_every only applies"), "{p:?}");
        // Channel keys with a source that cannot choose channels are an error, not ignored.
        let p = problems(RawConfig {
            channels: Some("map".into()),
            ..sim(m.path())
        });
        assert!(p[0].contains("only apply to the nl80211 source"), "{p:?}");
        // A bad frequency and a bad mode are both reported.
        let p = problems(RawConfig {
            channels: Some("some".into()),
            freq: Some(vec![36]),
            ..nl(m.path())
        });
        assert_eq!(p.len(), 2, "{p:?}");
    }

    #[test]
    fn missing_map_file_named() {
        let p = problems(RawConfig {
            map: Some("/nonexistent/map.osm".into()),
            source: Some("sim".into()),
            ..RawConfig::default()
        });
        assert_eq!(p, vec!["map /nonexistent/map.osm: no such file"]);
    }

    #[test]
    fn socket_path_length() {
        let m = map_file();
        let long = format!("/tmp/{}.sock", "x".repeat(120));
        let p = problems(RawConfig {
            socket: Some(long.into()),
            ..sim(m.path())
        });
        assert!(p[0].contains("at most 107"), "{p:?}");
    }

    #[test]
    fn flags_override_file() {
        let m = map_file();
        let toml = format!(
            "map = {:?}\nsource = \"sim\"\nwindow = 3.5\nmethod = \"paper\"\nservice = \"a/b\"\n",
            m.path().display().to_string()
        );
        let file = RawConfig::from_toml(&toml, Path::new("t.toml")).unwrap();
        let flags = RawConfig {
            method: Some("centroid".into()),
            ..RawConfig::default()
        };
        let c = Config::from_raw(file.overlay(flags)).unwrap();
        assert_eq!(c.method, Method::Centroid);
        assert_eq!(c.window, Duration::from_secs_f64(3.5));
        assert_eq!(c.service, "a/b");
    }

    #[test]
    fn every_key_has_a_toml_spelling() {
        let m = map_file();
        let toml = format!(
            r#"
map = {map:?}
survey = {map:?}
interface = "wlan0"
source = "nl80211"
freq = [5180, 5200, 2437]
full_scan_every = 50
window = 4.5
min_aps = 4
method = "paper"
service = "robot1/wifiloc/pose"
socket = "/run/wifiloc/other.sock"
log_format = "json"
replay_speed = 2.0
sim_seed = 9
"#,
            map = m.path().display().to_string()
        );
        let raw = RawConfig::from_toml(&toml, Path::new("full.toml")).unwrap();
        // freq and channels are alternatives: the file above sets freq, so check channels
        // (and that full_scan_every parses) on a copy with channels instead.
        let with_map = RawConfig {
            freq: None,
            channels: Some("map".into()),
            ..raw.clone()
        };
        let raw = RawConfig {
            full_scan_every: None,
            ..raw
        };
        assert_eq!(
            Config::from_raw(with_map).unwrap().source,
            SourceSpec::Nl80211 {
                interface: "wlan0".into(),
                channels: ChannelMode::Map {
                    full_scan_every: 50
                }
            }
        );
        let t = RawConfig::from_toml("channels = \"map\"\n", Path::new("c.toml")).unwrap();
        assert_eq!(t.channels.as_deref(), Some("map"));
        let c = Config::from_raw(raw).unwrap();
        assert_eq!(c.survey.as_deref(), Some(m.path()));
        assert_eq!(
            c.source,
            SourceSpec::Nl80211 {
                interface: "wlan0".into(),
                channels: ChannelMode::List(vec![5180, 5200, 2437])
            }
        );
        assert_eq!(c.min_aps, 4);
        assert_eq!(c.method, Method::Paper);
        assert_eq!(c.service, "robot1/wifiloc/pose");
        assert_eq!(c.log_format, LogFormat::Json);
        assert_eq!(
            c.socket.as_deref(),
            Some(Path::new("/run/wifiloc/other.sock"))
        );
    }

    #[test]
    fn toml_errors_name_the_file_and_key() {
        let e = RawConfig::from_toml("windw = 4\n", Path::new("/etc/x.toml")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("/etc/x.toml") && s.contains("windw"), "{s}");
        let e = RawConfig::from_toml("window = \"four\"\n", Path::new("/etc/x.toml")).unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
    }

    #[test]
    fn explicit_missing_config_is_an_error() {
        let e = Config::load(
            Some(Path::new("/nonexistent/wifiloc.toml")),
            RawConfig::default(),
        )
        .unwrap_err();
        assert!(matches!(e, ConfigError::Read { .. }), "{e}");
    }
}
