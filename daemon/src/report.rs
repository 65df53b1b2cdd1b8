//! What the daemon reports about itself on the status socket: plain serde data, shared by the
//! server (daemon) and the client (`wifiloc status`).

use serde::{Deserialize, Serialize};
use shm_protocol::pose::FixSummary;

/// The identity of a loaded map: which file, which bytes, what it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct MapIdentity {
    /// The file it came from.
    pub path: String,
    /// SHA-256 of the file's bytes; published in every fix so subscribers notice a map change.
    pub hash: [u8; 32],
    /// AP nodes.
    pub aps: u32,
    /// BSSIDs the APs declare.
    pub bssids: u32,
    /// Levels.
    pub levels: Vec<i32>,
}

impl MapIdentity {
    /// Lower-case hex of the hash, as the fix JSON prints it.
    pub fn hash_hex(&self) -> String {
        self.hash.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Where the robot really was (simulation, annotated replays), and how far off the fix is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthInfo {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Level.
    pub level: i32,
    /// 2D error of the fix, m (absent for a no-fix).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub err_m: Option<f64>,
}

/// One published fix as the socket reports it: the shm message's JSON form plus what only the
/// daemon knows (the reason in words, the truth when the source has it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixReport {
    /// The published message, as `wifiloc watch --json` prints it.
    #[serde(flatten)]
    pub fix: FixSummary,
    /// Why there is no fix, in words.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
    /// Ground truth of the newest scan, when the source knows it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthInfo>,
}

/// The map the daemon runs on, so an operator can tell which file and version it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    /// The file.
    pub path: String,
    /// Hex SHA-256 of the file's bytes (the shm message carries the same hash).
    pub hash: String,
    /// AP nodes.
    pub aps: u32,
    /// BSSIDs known.
    pub bssids: u32,
    /// Levels.
    pub levels: Vec<i32>,
    /// Successful reloads since start.
    pub reloads: u32,
    /// Rejected reloads since start.
    pub reload_failures: u32,
}

/// The last error, with its age.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorInfo {
    /// What went wrong.
    pub message: String,
    /// How long ago, s.
    pub age_s: f64,
}

/// Daemon state for operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaemonState {
    /// Starting up (before the first scan).
    Starting,
    /// Scanning and publishing.
    Running,
    /// Scans are failing; retrying with backoff.
    Degraded,
    /// The source has no more scans (end of a replay); still serving the last fix.
    SourceEnded,
    /// Shutting down.
    Stopping,
}

impl DaemonState {
    /// The wire name, for logs and sd-notify STATUS.
    pub fn as_str(self) -> &'static str {
        match self {
            DaemonState::Starting => "starting",
            DaemonState::Running => "running",
            DaemonState::Degraded => "degraded",
            DaemonState::SourceEnded => "source_ended",
            DaemonState::Stopping => "stopping",
        }
    }
}

/// The `status` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusInfo {
    /// State.
    pub state: DaemonState,
    /// Seconds since start.
    pub uptime_s: f64,
    /// The scan source.
    pub source: String,
    /// Completed scans.
    pub scans: u64,
    /// Failed scans.
    pub scan_failures: u64,
    /// Failures since the last good scan.
    pub consecutive_failures: u32,
    /// Scans the solver never saw because newer ones replaced them (solver too slow).
    pub scans_overwritten: u64,
    /// Fixes published (status fix or degraded).
    pub fixes: u64,
    /// No-fixes published.
    pub no_fixes: u64,
    /// The last published fix or no-fix.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_fix: Option<FixReport>,
    /// The last error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_error: Option<ErrorInfo>,
    /// Window length, s.
    pub window_s: f64,
    /// Method.
    pub method: String,
    /// The iceoryx2 service.
    pub service: String,
    /// The map.
    pub map: MapInfo,
    /// Clients connected to the socket.
    pub clients: u32,
    /// The nl80211 source's channel plan and scan timings (absent for other sources and from
    /// daemons that predate it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<crate::channels::ChannelsInfo>,
}

/// One BSSID heard in the last window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApInfo {
    /// BSSID.
    pub bssid: String,
    /// Frequency, MHz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub freq_mhz: Option<u32>,
    /// Median RSSI over the window, dBm (what the solver uses).
    pub rssi_dbm: f64,
    /// Readings aggregated.
    pub count: u32,
    /// Spread of the readings, dB.
    pub spread_db: f64,
    /// The map AP it belongs to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_ap: Option<MapApInfo>,
}

/// A map AP node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapApInfo {
    /// OSM node id.
    pub node_id: i64,
    /// Its name tag.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Level.
    pub level: i32,
}
