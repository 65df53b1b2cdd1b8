//! The pose fix message: the one `#[repr(C)]` type that crosses the process boundary.
//!
//! Every field is a plain integer, float or byte array so that any bit pattern a foreign
//! publisher writes is a valid Rust value; enums travel as raw integers and are decoded with
//! checked conversions ([`PoseFix::status`], [`PoseFix::reason`]). The layout has no implicit
//! padding (explicit `reserved` bytes instead), so C and Rust agree byte for byte; the test
//! `tests/c_abi.rs` compiles `include/wifiloc_pose.h` and compares every offset.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// The iceoryx2 type name of [`PoseFix`]; bump the version whenever the layout changes so that
/// an old subscriber fails loudly (iceoryx2 rejects mismatched type names) instead of misreading.
pub const POSE_FIX_TYPE_NAME: &str = "wifiloc::PoseFix::v1";

/// Layout version carried inside the message too, for consumers that bypass iceoryx2's type check
/// (raw shared-memory dumps, recordings).
pub const POSE_FIX_ABI_VERSION: u32 = 1;

/// Capacity of [`PoseFix::area_name`] in bytes including the terminating NUL, so names up to
/// 63 bytes of UTF-8 fit.
pub const AREA_NAME_CAPACITY: usize = 64;

/// Length of the map identity; a SHA-256 of the map file, so subscribers notice a map change.
pub const MAP_HASH_LEN: usize = 32;

/// Whether the fix can be used; a navigation stack gates on this before reading the position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum FixStatus {
    /// No position: see the reason; position fields are NaN.
    NoFix = 0,
    /// A normal fix.
    Fix = 1,
    /// A position exists but is less trustworthy (few APs, high residual, scan trouble).
    Degraded = 2,
}

impl FixStatus {
    /// Every status, for exhaustive tests and documentation tables.
    pub const ALL: [FixStatus; 3] = [FixStatus::NoFix, FixStatus::Fix, FixStatus::Degraded];

    /// Stable lower-case name used in JSON output and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            FixStatus::NoFix => "no_fix",
            FixStatus::Fix => "fix",
            FixStatus::Degraded => "degraded",
        }
    }
}

impl std::fmt::Display for FixStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl TryFrom<u8> for FixStatus {
    type Error = UnknownValue;

    fn try_from(value: u8) -> Result<Self, Self::Error> {
        match value {
            0 => Ok(FixStatus::NoFix),
            1 => Ok(FixStatus::Fix),
            2 => Ok(FixStatus::Degraded),
            other => Err(UnknownValue {
                field: "status",
                value: u32::from(other),
            }),
        }
    }
}

impl From<FixStatus> for u8 {
    fn from(value: FixStatus) -> Self {
        value as u8
    }
}

/// Why a fix is missing or degraded, so an operator can tell "no WiFi here" from "dongle unplugged".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum FixReason {
    /// Nothing wrong (status is `fix`).
    Ok = 0,
    /// The daemon has not yet collected its first full scan window.
    Starting = 1,
    /// The window contains no scan results at all.
    NoScans = 2,
    /// Fewer APs matched the map than the configured minimum.
    TooFewAps = 3,
    /// The scan source reported an error; the daemon is retrying with backoff.
    ScanFailed = 4,
    /// The WiFi interface is missing or down (e.g. a USB dongle was unplugged).
    InterfaceDown = 5,
    /// The solver did not converge.
    SolverFailed = 6,
    /// The solution lies outside the mapped building.
    OutsideMap = 7,
    /// The residual is above the configured limit, so the position is suspect.
    HighResidual = 8,
    /// The newest scan in the window is older than expected (the scanner stalled).
    StaleWindow = 9,
    /// No map is loaded (or the map has no access points), so nothing can be solved.
    NoMap = 10,
}

impl FixReason {
    /// Every reason, for exhaustive tests and documentation tables.
    pub const ALL: [FixReason; 11] = [
        FixReason::Ok,
        FixReason::Starting,
        FixReason::NoScans,
        FixReason::TooFewAps,
        FixReason::ScanFailed,
        FixReason::InterfaceDown,
        FixReason::SolverFailed,
        FixReason::OutsideMap,
        FixReason::HighResidual,
        FixReason::StaleWindow,
        FixReason::NoMap,
    ];

    /// Stable lower-case name used in JSON output and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            FixReason::Ok => "ok",
            FixReason::Starting => "starting",
            FixReason::NoScans => "no_scans",
            FixReason::TooFewAps => "too_few_aps",
            FixReason::ScanFailed => "scan_failed",
            FixReason::InterfaceDown => "interface_down",
            FixReason::SolverFailed => "solver_failed",
            FixReason::OutsideMap => "outside_map",
            FixReason::HighResidual => "high_residual",
            FixReason::StaleWindow => "stale_window",
            FixReason::NoMap => "no_map",
        }
    }
}

impl std::fmt::Display for FixReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl TryFrom<u32> for FixReason {
    type Error = UnknownValue;

    fn try_from(value: u32) -> Result<Self, Self::Error> {
        FixReason::ALL
            .iter()
            .copied()
            .find(|r| *r as u32 == value)
            .ok_or(UnknownValue {
                field: "reason",
                value,
            })
    }
}

impl From<FixReason> for u32 {
    fn from(value: FixReason) -> Self {
        value as u32
    }
}

/// A raw enum value from shared memory that this build does not know (a newer publisher?).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {field} value {value} in PoseFix (publisher newer than this subscriber?)")]
pub struct UnknownValue {
    /// Which field carried the value.
    pub field: &'static str,
    /// The raw value.
    pub value: u32,
}

/// Why an area name could not be stored or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AreaNameError {
    /// The name does not fit the fixed-size field.
    #[error(
        "area name {name:?} is {len} bytes but the PoseFix field holds at most {max} bytes of UTF-8"
    )]
    TooLong {
        /// The rejected name.
        name: String,
        /// Its length in bytes.
        len: usize,
        /// The maximum length in bytes.
        max: usize,
    },
    /// A NUL byte inside the name would silently cut it short for C readers.
    #[error("area name {name:?} contains a NUL byte at byte {at}")]
    InteriorNul {
        /// The rejected name.
        name: String,
        /// Byte offset of the NUL.
        at: usize,
    },
    /// The field has no terminating NUL (a foreign publisher overran it).
    #[error("area name field in PoseFix is not NUL-terminated")]
    Unterminated,
    /// The bytes before the NUL are not UTF-8.
    #[error("area name field in PoseFix is not valid UTF-8 (valid up to byte {valid_up_to})")]
    NotUtf8 {
        /// Length of the longest valid UTF-8 prefix.
        valid_up_to: usize,
    },
}

/// One localization result (or the reason there is none), published once per scan window.
///
/// Units: metres, degrees, nanoseconds, dB. Position fields are NaN when `status` is
/// [`FixStatus::NoFix`]. The metric frame is the map's local ENU frame (x east, y north, z up,
/// origin derived from the map's area geometry), the same frame `wifiloc map` prints.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wifiloc::PoseFix::v1")]
pub struct PoseFix {
    /// Increments by one per published message; a gap means the subscriber missed fixes.
    pub seq: u64,
    /// When the fix was computed, CLOCK_BOOTTIME ns (keeps counting in suspend; matches the
    /// kernel's BSS timestamps).
    pub stamp_boottime_ns: u64,
    /// When the fix was computed, CLOCK_MONOTONIC ns (what most fusion stacks time-stamp with).
    pub stamp_monotonic_ns: u64,
    /// When the fix was computed, wall clock ns since the Unix epoch (for logs, not for fusion).
    pub stamp_unix_ns: i64,
    /// Oldest scan in the window this fix summarises, CLOCK_BOOTTIME ns.
    pub window_start_boottime_ns: u64,
    /// Newest scan in the window this fix summarises, CLOCK_BOOTTIME ns.
    pub window_end_boottime_ns: u64,
    /// East in the map's local frame, metres.
    pub x_m: f64,
    /// North in the map's local frame, metres.
    pub y_m: f64,
    /// Up in the map's local frame, metres (level height).
    pub z_m: f64,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above the map origin, metres (osmAG has no absolute height datum).
    pub alt_m: f64,
    /// Position covariance xx, m².
    pub cov_xx: f64,
    /// Position covariance xy, m².
    pub cov_xy: f64,
    /// Position covariance yy, m².
    pub cov_yy: f64,
    /// Height variance, m² (derived from the floor decision).
    pub cov_zz: f64,
    /// RMS of the RSSI residuals of the solution, dB.
    pub residual_rms_db: f64,
    /// SHA-256 of the map the fix refers to; a change means the map was reloaded.
    pub map_hash: [u8; MAP_HASH_LEN],
    /// The floor (osmAG `level`).
    pub level: i32,
    /// Probability that `level` is right, 0..1.
    pub level_confidence: f32,
    /// Number of scans in the window.
    pub window_scans: u32,
    /// Number of map APs used by the solver.
    pub aps_used: u32,
    /// Number of distinct BSSIDs heard in the window (matched or not).
    pub aps_heard: u32,
    /// A [`FixReason`] as raw `u32`; decode with [`PoseFix::reason`].
    pub reason: u32,
    /// A [`FixStatus`] as raw `u8`; decode with [`PoseFix::status`].
    pub status: u8,
    /// Always zero; keeps the layout free of implicit padding and leaves room to grow.
    pub reserved: [u8; 3],
    /// [`POSE_FIX_ABI_VERSION`] of the publisher.
    pub abi_version: u32,
    /// Name of the innermost map area containing the position, NUL-terminated UTF-8
    /// (empty when unknown); use [`PoseFix::area_name`] / [`PoseFix::set_area_name`].
    pub area_name: [u8; AREA_NAME_CAPACITY],
}

impl Default for PoseFix {
    fn default() -> Self {
        PoseFix::no_fix(0, FixReason::Starting)
    }
}

impl PoseFix {
    /// A message with no position, so the daemon can publish *why* there is no fix.
    pub fn no_fix(seq: u64, reason: FixReason) -> PoseFix {
        PoseFix {
            seq,
            stamp_boottime_ns: 0,
            stamp_monotonic_ns: 0,
            stamp_unix_ns: 0,
            window_start_boottime_ns: 0,
            window_end_boottime_ns: 0,
            x_m: f64::NAN,
            y_m: f64::NAN,
            z_m: f64::NAN,
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
            alt_m: f64::NAN,
            cov_xx: f64::NAN,
            cov_xy: f64::NAN,
            cov_yy: f64::NAN,
            cov_zz: f64::NAN,
            residual_rms_db: f64::NAN,
            map_hash: [0; MAP_HASH_LEN],
            level: 0,
            level_confidence: 0.0,
            window_scans: 0,
            aps_used: 0,
            aps_heard: 0,
            reason: FixReason::as_u32(reason),
            status: FixStatus::NoFix as u8,
            reserved: [0; 3],
            abi_version: POSE_FIX_ABI_VERSION,
            area_name: [0; AREA_NAME_CAPACITY],
        }
    }

    /// Decoded status; an error means the publisher uses values this build does not know.
    pub fn status(&self) -> Result<FixStatus, UnknownValue> {
        FixStatus::try_from(self.status)
    }

    /// Stores the status as its raw wire value.
    pub fn set_status(&mut self, status: FixStatus) {
        self.status = status as u8;
    }

    /// Decoded reason; an error means the publisher uses values this build does not know.
    pub fn reason(&self) -> Result<FixReason, UnknownValue> {
        FixReason::try_from(self.reason)
    }

    /// Stores the reason as its raw wire value.
    pub fn set_reason(&mut self, reason: FixReason) {
        self.reason = reason as u32;
    }

    /// True when the position fields carry a usable (possibly degraded) position.
    pub fn has_position(&self) -> bool {
        matches!(self.status(), Ok(FixStatus::Fix | FixStatus::Degraded))
    }

    /// Stores `name` exactly, or explains why it cannot be stored (too long, interior NUL).
    pub fn set_area_name(&mut self, name: &str) -> Result<(), AreaNameError> {
        if let Some(at) = name.bytes().position(|b| b == 0) {
            return Err(AreaNameError::InteriorNul {
                name: name.to_owned(),
                at,
            });
        }
        let max = AREA_NAME_CAPACITY - 1;
        if name.len() > max {
            return Err(AreaNameError::TooLong {
                name: name.to_owned(),
                len: name.len(),
                max,
            });
        }
        self.write_area_bytes(name.as_bytes());
        Ok(())
    }

    /// Stores as much of `name` as fits (cut at a char boundary and at any NUL); returns true
    /// if it had to shorten, so the daemon can log once instead of failing a fix over a label.
    pub fn set_area_name_truncated(&mut self, name: &str) -> bool {
        let mut end = name.find('\0').unwrap_or(name.len());
        let mut truncated = end < name.len();
        if end > AREA_NAME_CAPACITY - 1 {
            end = AREA_NAME_CAPACITY - 1;
            while !name.is_char_boundary(end) {
                end -= 1;
            }
            truncated = true;
        }
        self.write_area_bytes(&name.as_bytes()[..end]);
        truncated
    }

    fn write_area_bytes(&mut self, bytes: &[u8]) {
        self.area_name = [0; AREA_NAME_CAPACITY];
        self.area_name[..bytes.len()].copy_from_slice(bytes);
    }

    /// The area name, checked: NUL-terminated and UTF-8 (a foreign publisher may break both).
    pub fn area_name(&self) -> Result<&str, AreaNameError> {
        let end = self
            .area_name
            .iter()
            .position(|b| *b == 0)
            .ok_or(AreaNameError::Unterminated)?;
        std::str::from_utf8(&self.area_name[..end]).map_err(|e| AreaNameError::NotUtf8 {
            valid_up_to: e.valid_up_to(),
        })
    }

    /// The area name for display: invalid bytes replaced, unterminated field read to its end.
    pub fn area_name_lossy(&self) -> String {
        let end = self
            .area_name
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(AREA_NAME_CAPACITY);
        String::from_utf8_lossy(&self.area_name[..end]).into_owned()
    }

    /// Lower-case hex of the map hash, the form the status socket and logs use.
    pub fn map_hash_hex(&self) -> String {
        hex(&self.map_hash)
    }

    /// A self-describing, owned view for JSON output (`wifiloc watch --json`, status socket),
    /// so every tool prints the same field names.
    pub fn summary(&self) -> FixSummary {
        let pos = |v: f64| if v.is_finite() { Some(v) } else { None };
        let status = match self.status() {
            Ok(s) => s.as_str().to_owned(),
            Err(_) => format!("unknown({})", self.status),
        };
        let reason = match self.reason() {
            Ok(r) => r.as_str().to_owned(),
            Err(_) => format!("unknown({})", self.reason),
        };
        FixSummary {
            seq: self.seq,
            status,
            reason,
            lat: pos(self.lat_deg),
            lon: pos(self.lon_deg),
            alt: pos(self.alt_m),
            x: pos(self.x_m),
            y: pos(self.y_m),
            z: pos(self.z_m),
            level: self.level,
            level_confidence: self.level_confidence,
            area: self.area_name_lossy(),
            cov_xx: pos(self.cov_xx),
            cov_xy: pos(self.cov_xy),
            cov_yy: pos(self.cov_yy),
            cov_zz: pos(self.cov_zz),
            aps_used: self.aps_used,
            aps_heard: self.aps_heard,
            residual_rms_db: pos(self.residual_rms_db),
            window_scans: self.window_scans,
            window_start_boottime_ns: self.window_start_boottime_ns,
            window_end_boottime_ns: self.window_end_boottime_ns,
            stamp_boottime_ns: self.stamp_boottime_ns,
            stamp_monotonic_ns: self.stamp_monotonic_ns,
            stamp_unix_ns: self.stamp_unix_ns,
            map_hash: self.map_hash_hex(),
        }
    }
}

/// Size of [`PoseFix`] in bytes, the length of a raw record in dumps and recordings.
pub const POSE_FIX_SIZE: usize = 264;

const _: () = assert!(std::mem::size_of::<PoseFix>() == POSE_FIX_SIZE);

/// A raw byte record that cannot be a [`PoseFix`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a raw PoseFix record is {want} bytes, got {got}")]
pub struct DecodeError {
    /// Bytes supplied.
    pub got: usize,
    /// Bytes required ([`POSE_FIX_SIZE`]).
    pub want: usize,
}

fn take<const N: usize>(bytes: &[u8], offset: usize) -> [u8; N] {
    let mut a = [0u8; N];
    // invariant: callers pass a POSE_FIX_SIZE slice and offsets from offset_of!
    a.copy_from_slice(&bytes[offset..offset + N]);
    a
}

macro_rules! pose_fix_codec {
    (scalars: [$($s:ident: $t:ty),* $(,)?], arrays: [$($a:ident),* $(,)?] $(,)?) => {
        impl PoseFix {
            /// The message as raw native-endian bytes in the C layout, for raw dumps,
            /// recordings and cross-language tests (iceoryx2 itself copies the struct).
            pub fn to_ne_bytes(&self) -> [u8; POSE_FIX_SIZE] {
                let mut out = [0u8; POSE_FIX_SIZE];
                $(
                    let off = std::mem::offset_of!(PoseFix, $s);
                    let b = self.$s.to_ne_bytes();
                    out[off..off + b.len()].copy_from_slice(&b);
                )*
                $(
                    let off = std::mem::offset_of!(PoseFix, $a);
                    out[off..off + self.$a.len()].copy_from_slice(&self.$a);
                )*
                out
            }

            /// Reads a raw native-endian record (any bit pattern is accepted; decode enums and
            /// the area name with the checked accessors afterwards).
            pub fn from_ne_bytes(bytes: &[u8]) -> Result<PoseFix, DecodeError> {
                if bytes.len() != POSE_FIX_SIZE {
                    return Err(DecodeError { got: bytes.len(), want: POSE_FIX_SIZE });
                }
                let mut f = PoseFix::no_fix(0, FixReason::Ok);
                $(
                    f.$s = <$t>::from_ne_bytes(take(bytes, std::mem::offset_of!(PoseFix, $s)));
                )*
                $(
                    f.$a = take(bytes, std::mem::offset_of!(PoseFix, $a));
                )*
                Ok(f)
            }
        }
    };
}

pose_fix_codec! {
    scalars: [
        seq: u64, stamp_boottime_ns: u64, stamp_monotonic_ns: u64, stamp_unix_ns: i64,
        window_start_boottime_ns: u64, window_end_boottime_ns: u64,
        x_m: f64, y_m: f64, z_m: f64, lat_deg: f64, lon_deg: f64, alt_m: f64,
        cov_xx: f64, cov_xy: f64, cov_yy: f64, cov_zz: f64, residual_rms_db: f64,
        level: i32, level_confidence: f32, window_scans: u32, aps_used: u32, aps_heard: u32,
        reason: u32, status: u8, abi_version: u32,
    ],
    arrays: [map_hash, reserved, area_name],
}

impl FixReason {
    /// Raw wire value (const so it can build constants and statics).
    pub const fn as_u32(self) -> u32 {
        self as u32
    }
}

/// JSON shape of a fix, shared by `wifiloc watch --json` and the status socket; non-finite
/// numbers become `null` so the output is valid JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixSummary {
    /// Sequence number.
    pub seq: u64,
    /// `no_fix`, `fix` or `degraded` (`unknown(N)` for values from a newer publisher).
    pub status: String,
    /// Reason code name, e.g. `too_few_aps`.
    pub reason: String,
    /// WGS84 latitude, degrees.
    pub lat: Option<f64>,
    /// WGS84 longitude, degrees.
    pub lon: Option<f64>,
    /// Altitude above the map origin, metres.
    pub alt: Option<f64>,
    /// East in the map frame, metres.
    pub x: Option<f64>,
    /// North in the map frame, metres.
    pub y: Option<f64>,
    /// Up in the map frame, metres.
    pub z: Option<f64>,
    /// Floor.
    pub level: i32,
    /// Probability that `level` is right.
    pub level_confidence: f32,
    /// Containing area name (empty when unknown).
    pub area: String,
    /// Covariance xx, m².
    pub cov_xx: Option<f64>,
    /// Covariance xy, m².
    pub cov_xy: Option<f64>,
    /// Covariance yy, m².
    pub cov_yy: Option<f64>,
    /// Height variance, m².
    pub cov_zz: Option<f64>,
    /// APs used by the solver.
    pub aps_used: u32,
    /// BSSIDs heard in the window.
    pub aps_heard: u32,
    /// Residual RMS, dB.
    pub residual_rms_db: Option<f64>,
    /// Scans in the window.
    pub window_scans: u32,
    /// Window start, CLOCK_BOOTTIME ns.
    pub window_start_boottime_ns: u64,
    /// Window end, CLOCK_BOOTTIME ns.
    pub window_end_boottime_ns: u64,
    /// Fix time, CLOCK_BOOTTIME ns.
    pub stamp_boottime_ns: u64,
    /// Fix time, CLOCK_MONOTONIC ns.
    pub stamp_monotonic_ns: u64,
    /// Fix time, Unix ns.
    pub stamp_unix_ns: i64,
    /// Map identity, lower-case hex SHA-256.
    pub map_hash: String,
}

fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 0x0f)]));
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn type_name_is_versioned_constant() {
        // SAFETY: `type_name` has no preconditions; the derive returns the attribute literal.
        let name = unsafe { <PoseFix as ZeroCopySend>::type_name() };
        assert_eq!(name, POSE_FIX_TYPE_NAME);
        assert!(name.ends_with(&format!("v{POSE_FIX_ABI_VERSION}")));
    }

    #[test]
    fn no_implicit_padding() {
        // The sum of field sizes equals the struct size: nothing uninitialised crosses shm.
        let f = PoseFix::default();
        let fields = 6 * 8 + 11 * 8 + f.map_hash.len() + 4 * 7 + 1 + 3 + AREA_NAME_CAPACITY;
        assert_eq!(std::mem::size_of::<PoseFix>(), fields);
        assert_eq!(std::mem::size_of::<PoseFix>(), 264);
        assert_eq!(std::mem::align_of::<PoseFix>(), 8);
    }

    #[test]
    fn status_round_trip_and_rejects_unknown() {
        for s in FixStatus::ALL {
            assert_eq!(FixStatus::try_from(u8::from(s)), Ok(s));
        }
        let e = FixStatus::try_from(3).unwrap_err();
        assert_eq!(e.value, 3);
        assert!(e.to_string().contains("status"));
        assert_eq!(FixStatus::NoFix as u8, 0);
        assert_eq!(FixStatus::Fix as u8, 1);
        assert_eq!(FixStatus::Degraded as u8, 2);
    }

    #[test]
    fn reason_round_trip_and_rejects_unknown() {
        for (i, r) in FixReason::ALL.iter().enumerate() {
            assert_eq!(
                *r as u32 as usize, i,
                "reason values are dense and explicit"
            );
            assert_eq!(FixReason::try_from(u32::from(*r)), Ok(*r));
        }
        assert!(FixReason::try_from(FixReason::ALL.len() as u32).is_err());
        assert!(FixReason::try_from(u32::MAX).is_err());
    }

    #[test]
    fn area_name_exact_and_errors() {
        let mut f = PoseFix::default();
        f.set_area_name("E1d-F1-13").unwrap();
        assert_eq!(f.area_name().unwrap(), "E1d-F1-13");
        let max = "x".repeat(AREA_NAME_CAPACITY - 1);
        f.set_area_name(&max).unwrap();
        assert_eq!(f.area_name().unwrap(), max);
        let long = "x".repeat(AREA_NAME_CAPACITY);
        assert!(matches!(
            f.set_area_name(&long),
            Err(AreaNameError::TooLong {
                len: 64,
                max: 63,
                ..
            })
        ));
        // a failed set leaves the old value
        assert_eq!(f.area_name().unwrap(), max);
        assert!(matches!(
            f.set_area_name("a\0b"),
            Err(AreaNameError::InteriorNul { at: 1, .. })
        ));
        // shorter name overwrites the tail completely
        f.set_area_name("ab").unwrap();
        assert!(f.area_name[2..].iter().all(|b| *b == 0));
    }

    #[test]
    fn area_name_truncates_on_char_boundary() {
        let mut f = PoseFix::default();
        // 'é' is 2 bytes: 31 of them = 62 bytes, plus 'é' would be 64 > 63
        let name = "é".repeat(40);
        assert!(f.set_area_name_truncated(&name));
        let got = f.area_name().unwrap();
        assert_eq!(got, "é".repeat(31));
        assert!(!f.set_area_name_truncated("Lobby"));
        assert_eq!(f.area_name().unwrap(), "Lobby");
        assert!(f.set_area_name_truncated("Lab\0junk"));
        assert_eq!(f.area_name().unwrap(), "Lab");
    }

    #[test]
    fn area_name_rejects_foreign_garbage() {
        let mut f = PoseFix {
            area_name: [b'a'; AREA_NAME_CAPACITY],
            ..PoseFix::default()
        };
        assert_eq!(f.area_name(), Err(AreaNameError::Unterminated));
        assert_eq!(f.area_name_lossy(), "a".repeat(AREA_NAME_CAPACITY));
        f.area_name[0] = 0xff;
        f.area_name[1] = 0;
        assert_eq!(
            f.area_name(),
            Err(AreaNameError::NotUtf8 { valid_up_to: 0 })
        );
        assert_eq!(f.area_name_lossy(), "\u{fffd}");
    }

    #[test]
    fn no_fix_has_no_position_and_summary_is_valid_json() {
        let f = PoseFix::no_fix(7, FixReason::TooFewAps);
        assert!(!f.has_position());
        assert_eq!(f.status(), Ok(FixStatus::NoFix));
        assert_eq!(f.reason(), Ok(FixReason::TooFewAps));
        let s = f.summary();
        assert_eq!(s.seq, 7);
        assert_eq!(s.status, "no_fix");
        assert_eq!(s.reason, "too_few_aps");
        assert_eq!(s.lat, None);
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"lat\":null"), "{json}");
        let back: FixSummary = serde_json::from_str(&json).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn summary_of_fix_and_unknown_values() {
        let mut f = PoseFix::no_fix(1, FixReason::Ok);
        f.set_status(FixStatus::Degraded);
        f.set_reason(FixReason::HighResidual);
        f.lat_deg = 31.17;
        f.lon_deg = 121.59;
        f.level = 2;
        f.map_hash[0] = 0xab;
        f.map_hash[31] = 0x01;
        f.set_area_name("Corridor").unwrap();
        assert!(f.has_position());
        let s = f.summary();
        assert_eq!(s.status, "degraded");
        assert_eq!(s.reason, "high_residual");
        assert_eq!(s.lat, Some(31.17));
        assert_eq!(s.area, "Corridor");
        assert_eq!(s.map_hash.len(), 64);
        assert!(s.map_hash.starts_with("ab00") && s.map_hash.ends_with("01"));
        f.status = 9;
        f.reason = 99;
        let s = f.summary();
        assert_eq!(s.status, "unknown(9)");
        assert_eq!(s.reason, "unknown(99)");
        assert!(!f.has_position());
    }

    #[test]
    fn raw_bytes_length_checked_and_fields_placed() {
        assert_eq!(
            PoseFix::from_ne_bytes(&[0u8; 10]),
            Err(DecodeError {
                got: 10,
                want: POSE_FIX_SIZE
            })
        );
        let mut f = PoseFix::no_fix(0x0102_0304_0506_0708, FixReason::NoMap);
        f.set_area_name("Z").unwrap();
        f.map_hash[5] = 9;
        let b = f.to_ne_bytes();
        assert_eq!(&b[0..8], &0x0102_0304_0506_0708u64.to_ne_bytes());
        assert_eq!(b[std::mem::offset_of!(PoseFix, area_name)], b'Z');
        assert_eq!(b[std::mem::offset_of!(PoseFix, map_hash) + 5], 9);
        let back = PoseFix::from_ne_bytes(&b).unwrap();
        // NaN != NaN, so compare bytes
        assert_eq!(back.to_ne_bytes(), b);
        assert_eq!(back.reason(), Ok(FixReason::NoMap));
    }

    proptest::proptest! {
        #[test]
        fn prop_area_name_never_panics_and_round_trips(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..=AREA_NAME_CAPACITY)) {
            let mut f = PoseFix::default();
            f.area_name[..bytes.len()].copy_from_slice(&bytes);
            let _ = f.area_name_lossy();
            if let Ok(name) = f.area_name() {
                let name = name.to_owned();
                let mut g = PoseFix::default();
                proptest::prop_assert!(g.set_area_name(&name).is_ok());
                proptest::prop_assert_eq!(g.area_name().ok(), Some(name.as_str()));
            }
        }

        #[test]
        fn prop_truncated_set_is_prefix(name in ".{0,80}") {
            let mut f = PoseFix::default();
            let truncated = f.set_area_name_truncated(&name);
            let got = f.area_name().map(str::to_owned);
            proptest::prop_assert!(got.is_ok());
            let got = got.unwrap_or_default();
            proptest::prop_assert!(name.starts_with(&got));
            proptest::prop_assert!(got.len() < AREA_NAME_CAPACITY);
            proptest::prop_assert_eq!(truncated, got != name);
        }

        #[test]
        fn prop_raw_bytes_round_trip(bytes in proptest::collection::vec(proptest::num::u8::ANY, POSE_FIX_SIZE)) {
            let f = PoseFix::from_ne_bytes(&bytes).unwrap();
            proptest::prop_assert_eq!(f.to_ne_bytes().to_vec(), bytes);
            let _ = f.summary();
            let _ = (f.status(), f.reason(), f.area_name());
        }

        #[test]
        fn prop_enum_conversion_total(s in proptest::num::u8::ANY, r in proptest::num::u32::ANY) {
            proptest::prop_assert_eq!(FixStatus::try_from(s).is_ok(), s <= 2);
            proptest::prop_assert_eq!(FixReason::try_from(r).is_ok(), (r as usize) < FixReason::ALL.len());
        }
    }
}
