//! What the daemon needs from "a map plus a localizer", as a trait: the loop and its tests
//! are written against [`Engine`], the real one wraps `osmag::Map` and `locate`'s solver.
//!
//! An engine is immutable once loaded; a map reload builds a new one and swaps an `Arc`, so a
//! solve in progress never sees half a map.

use std::path::Path;
use std::sync::Arc;

use osmag::MacAddr;
use shm_protocol::pose::FixReason;

use crate::config::Method;
use crate::report::{MapApInfo, MapIdentity};

/// Solver knobs from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Fewest matched APs for a fix.
    pub min_aps: u32,
    /// Which method.
    pub method: Method,
}

/// A position the solver found.
#[derive(Debug, Clone, PartialEq)]
pub struct Position {
    /// East, north in the map frame, m.
    pub xy: [f64; 2],
    /// Floor.
    pub level: i32,
    /// Height in the map frame, m.
    pub z: f64,
    /// WGS84 latitude, degrees.
    pub lat: f64,
    /// WGS84 longitude, degrees.
    pub lon: f64,
    /// The containing area's name.
    pub area: Option<String>,
    /// Covariance [xx, xy, yy], m².
    pub cov: [f64; 3],
    /// Height variance, m².
    pub cov_zz: f64,
    /// Probability the floor is right.
    pub level_confidence: f32,
    /// APs the solver used.
    pub aps_used: u32,
    /// RMS residual, dB.
    pub residual_db: f64,
    /// Set when the position exists but is suspect (e.g. high residual).
    pub degraded: Option<FixReason>,
}

/// What one window solved to.
#[derive(Debug, Clone, PartialEq)]
pub enum Solution {
    /// A position.
    Fix(Position),
    /// No position; the reason goes on the wire, the detail into logs and the socket.
    NoFix {
        /// Reason code.
        reason: FixReason,
        /// Human detail ("2 APs matched, 3 needed").
        detail: String,
        /// APs that matched the map (for diagnostics).
        aps_used: u32,
    },
}

/// A loaded map with a solver.
pub trait Engine: Send + Sync {
    /// Which map this is (file, hash, counts).
    fn identity(&self) -> &MapIdentity;
    /// Solves one aggregated window.
    fn solve(&self, window: &locate::window::Window, opts: &SolveOptions) -> Solution;
    /// The map AP a BSSID belongs to, for the `aps` report.
    fn match_ap(&self, bssid: MacAddr) -> Option<MapApInfo>;
    /// The concrete engine, for sources that need the map itself (the simulator).
    fn as_any(&self) -> &dyn std::any::Any;
}

/// Builds an engine from a map file: at start-up and on every reload.
pub trait EngineLoader: Send + Sync {
    /// Loads `path`; the error is shown to the operator as is.
    fn load(&self, path: &Path) -> Result<Arc<dyn Engine>, String>;
}
