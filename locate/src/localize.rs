//! Online robot localization from one aggregated scan window: AP matching, the result types
//! every method shares, the weighted-centroid baseline and the paper's method (eq. 9).
//!
//! Our default method lives in [`crate::radiomap`]; [`Localizer`] ties them together.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Matrix4x3, U3, U4, Vector3, Vector4, storage::Owned};
use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, P2};
use crate::radiomap::RadioMap;
use crate::site::SiteIndex;
use crate::survey::KnownAp;
use crate::window::{Rejected, Window};

/// Which readings a method listens to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BandFilter {
    /// Channels 36–64 (5180–5320 MHz) only, as the authors' code.
    Paper5G,
    /// Lower 5 GHz band (5150–5350 MHz); readings without a frequency are judged by the map's
    /// band tag for that BSSID.
    G5,
    /// Every band.
    Any,
}

impl BandFilter {
    fn accepts(self, freq: Option<u32>, map_band: Option<Band>) -> bool {
        match self {
            BandFilter::Paper5G => freq.is_some_and(|f| (5180..=5320).contains(&f)),
            BandFilter::G5 => match freq {
                Some(f) => Band::from_mhz(f) == Some(Band::G5),
                None => map_band == Some(Band::G5),
            },
            BandFilter::Any => true,
        }
    }
}

impl BandFilter {
    /// Whether a reading on `freq` passes (frequency-less readings pass only `Any`).
    pub fn accepts_reading(self, freq: Option<u32>) -> bool {
        match self {
            BandFilter::Paper5G => freq.is_some_and(|f| (5180..=5320).contains(&f)),
            BandFilter::G5 => freq.and_then(Band::from_mhz) == Some(Band::G5),
            BandFilter::Any => true,
        }
    }
}

/// How the window's BSSIDs met the AP map: the reasons behind a no-fix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MatchCounts {
    /// BSSIDs in the window.
    pub heard: u32,
    /// Matched a map BSSID exactly (case-insensitive, as MacAddr compares bytes).
    pub exact: u32,
    /// Matched a map AP through its radio (same MAC but the last hex digit).
    pub by_radio: u32,
    /// Listed by two or more APs: dropped rather than guessed.
    pub ambiguous: u32,
    /// Matched but outside the method's band filter.
    pub out_of_band: u32,
    /// Not in the map.
    pub unknown: u32,
    /// Distinct APs with a usable reading.
    pub aps: u32,
    /// Readings the window refused as bogus.
    pub rejected: Rejected,
}

/// BSSID → AP lookup over the map's APs (exact BSSIDs first, then radio keys).
#[derive(Debug, Clone)]
pub struct ApIndex {
    // Shared so cloning an index (one per Localizer) is a reference count.
    aps: Arc<Vec<KnownAp>>,
    exact: Arc<BssidMap>,
    radio: Arc<BssidMap>,
}

/// BSSID (or radio key) → (AP index, band declared in the map).
type BssidMap = HashMap<MacAddr, Vec<(u32, Option<Band>)>>;

/// One AP's reading in a window: the strongest of its BSSIDs that the band filter accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApObs {
    /// Index into [`ApIndex::aps`].
    pub ap: usize,
    /// RSSI, dBm (the window median of the strongest BSSID).
    pub rssi_dbm: f64,
    /// The BSSID that gave it.
    pub bssid: MacAddr,
}

impl ApIndex {
    /// Indexes the APs; a BSSID listed twice by one AP counts once.
    pub fn new(aps: Vec<KnownAp>) -> ApIndex {
        let mut exact: BssidMap = HashMap::new();
        let mut radio: BssidMap = HashMap::new();
        for (i, ap) in aps.iter().enumerate() {
            for &(m, band) in &ap.bssids {
                let e = exact.entry(m).or_default();
                if !e.iter().any(|(j, _)| *j == i as u32) {
                    e.push((i as u32, band));
                }
                let r = radio.entry(m.radio_key()).or_default();
                if !r.iter().any(|(j, _)| *j == i as u32) {
                    r.push((i as u32, band));
                }
            }
        }
        ApIndex {
            aps: Arc::new(aps),
            exact: Arc::new(exact),
            radio: Arc::new(radio),
        }
    }

    /// The indexed APs.
    pub fn aps(&self) -> &[KnownAp] {
        &self.aps
    }

    /// APs listing `bssid` exactly (several when the map has a duplicate).
    pub fn exact(&self, bssid: MacAddr) -> &[(u32, Option<Band>)] {
        self.exact.get(&bssid).map_or(&[], Vec::as_slice)
    }

    /// Per-AP strongest readings of a window, sorted strongest first, with match counts.
    pub fn observe(&self, w: &Window, filter: BandFilter, out: &mut Vec<ApObs>) -> MatchCounts {
        out.clear();
        let mut c = MatchCounts {
            heard: w.bss.len() as u32,
            rejected: w.rejected,
            ..MatchCounts::default()
        };
        for s in &w.bss {
            let (cands, by_radio) = match self.exact.get(&s.bssid) {
                Some(v) => (v.as_slice(), false),
                None => match self.radio.get(&s.bssid.radio_key()) {
                    Some(v) => (v.as_slice(), true),
                    None => {
                        c.unknown += 1;
                        continue;
                    }
                },
            };
            if cands.len() > 1 {
                c.ambiguous += 1;
                continue;
            }
            let (ap, band) = cands[0];
            if !filter.accepts(s.freq_mhz, band) {
                c.out_of_band += 1;
                continue;
            }
            if by_radio {
                c.by_radio += 1;
            } else {
                c.exact += 1;
            }
            let ap = ap as usize;
            match out.iter_mut().find(|o| o.ap == ap) {
                Some(o) if o.rssi_dbm >= s.median_dbm => {}
                Some(o) => {
                    o.rssi_dbm = s.median_dbm;
                    o.bssid = s.bssid;
                }
                None => out.push(ApObs {
                    ap,
                    rssi_dbm: s.median_dbm,
                    bssid: s.bssid,
                }),
            }
        }
        out.sort_by(|a, b| b.rssi_dbm.total_cmp(&a.rssi_dbm).then(a.ap.cmp(&b.ap)));
        c.aps = out.len() as u32;
        c
    }
}

/// An AP that contributed to a fix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApUsed {
    /// AP node id in the map.
    pub ap_id: i64,
    /// BSSID whose reading was used.
    pub bssid: MacAddr,
    /// Measured RSSI, dBm.
    pub rssi_dbm: f64,
    /// What the method's model predicts at the fix, dBm (None for model-free methods).
    pub predicted_dbm: Option<f64>,
}

/// A position fix: everything a LiDAR localizer needs to seed itself, and how sure it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    /// Method that produced it.
    pub method: String,
    /// Position in the map's local frame (east, north), m.
    pub xy: P2,
    /// (lat, lon) when the site knows its frame.
    pub lat_lon: Option<(f64, f64)>,
    /// Floor level.
    pub level: i32,
    /// Probability mass of the chosen level (1 when the method cannot tell).
    pub floor_confidence: f64,
    /// Name of the innermost area containing the fix.
    pub area: Option<String>,
    /// 2×2 position covariance, m² (row-major).
    pub cov: [[f64; 2]; 2],
    /// APs used, strongest first.
    pub aps_used: Vec<ApUsed>,
    /// RMS of measured − predicted RSSI over the APs used, dB (0 for model-free methods).
    pub residual_db: f64,
    /// How the window matched the map.
    pub counts: MatchCounts,
}

/// Why no fix could be given.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
pub enum NoFixReason {
    /// The window heard nothing believable.
    #[error("the scan window holds no usable readings")]
    EmptyWindow,
    /// Every BSSID heard is unknown to the map (wrong building, or the map lacks its APs).
    #[error("none of the {heard} BSSIDs heard belongs to an AP of the map")]
    OnlyUnknown {
        /// BSSIDs heard.
        heard: u32,
    },
    /// Too few distinct map APs were heard to fix a position.
    #[error("only {usable} usable map AP(s) heard; at least {needed} are needed")]
    TooFewAps {
        /// Distinct usable APs.
        usable: u32,
        /// Minimum needed.
        needed: u32,
    },
}

/// A refused fix: the reason and the match counts behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("no fix: {reason}")]
pub struct NoFix {
    /// Why.
    pub reason: NoFixReason,
    /// How the window matched the map.
    pub counts: MatchCounts,
}

/// Decides whether there are enough APs; shared by every method so they refuse alike.
pub fn check_usable(counts: MatchCounts, needed: u32) -> Result<(), NoFix> {
    let reason = if counts.heard == 0 {
        NoFixReason::EmptyWindow
    } else if counts.exact + counts.by_radio + counts.ambiguous + counts.out_of_band == 0 {
        NoFixReason::OnlyUnknown {
            heard: counts.heard,
        }
    } else if counts.aps < needed {
        NoFixReason::TooFewAps {
            usable: counts.aps,
            needed,
        }
    } else {
        return Ok(());
    };
    Err(NoFix { reason, counts })
}

/// Truth handed to the paper's method for comparison only (never to ours).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Oracle {
    /// The true floor.
    pub level: Option<i32>,
    /// The true position, used only to pick the building that contains it.
    pub building_of: Option<P2>,
}

/// Settings of the weighted-centroid baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CentroidOptions {
    /// Number of strongest APs averaged.
    pub k: usize,
    /// Band filter.
    pub band: BandFilter,
}

impl Default for CentroidOptions {
    fn default() -> Self {
        CentroidOptions {
            k: 4,
            band: BandFilter::G5,
        }
    }
}

/// Weighted centroid of the k strongest APs (weights 10^(RSSI/20)), floor of the strongest.
pub fn centroid(obs: &[ApObs], aps: &[KnownAp], k: usize) -> Option<(P2, i32, [[f64; 2]; 2])> {
    let top = &obs[..obs.len().min(k)];
    let first = top.first()?;
    let mut sw = 0.0;
    let mut m = [0.0; 2];
    for o in top {
        let w = 10f64.powf(o.rssi_dbm / 20.0);
        sw += w;
        m[0] += w * aps[o.ap].xy[0];
        m[1] += w * aps[o.ap].xy[1];
    }
    m = [m[0] / sw, m[1] / sw];
    // Spread of the AP positions around the centroid: the honest scale of this guess.
    let mut c = [[0.0; 2]; 2];
    for o in top {
        let w = 10f64.powf(o.rssi_dbm / 20.0) / sw;
        let d = [aps[o.ap].xy[0] - m[0], aps[o.ap].xy[1] - m[1]];
        for i in 0..2 {
            for j in 0..2 {
                c[i][j] += w * d[i] * d[j];
            }
        }
    }
    c[0][0] += 1.0;
    c[1][1] += 1.0;
    Some((m, aps[first.ap].level, c))
}

// ---------------------------------------------------------------------------------------------
// The paper's method, as the authors' code implements it.
// ---------------------------------------------------------------------------------------------

/// Parameters of the authors' online code (robot_AP_localization.py and its helpers).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperOptions {
    /// RSSI at 1 m, dBm.
    pub rssi0: f64,
    /// Path-loss exponent.
    pub n: f64,
    /// Wall attenuation added back to an RSSI whose link crosses a counted wall, dB.
    pub wall_db: f64,
    /// Floor height, m (z = level × this).
    pub floor_height_m: f64,
    /// Refinement rounds including the initial solve.
    pub iterations: usize,
    /// Number of strongest APs used.
    pub max_aps: usize,
    /// Search the weighted-L1 minimum from several starts (the AP mean, each AP, each pair's
    /// midpoint) instead of the AP mean only.
    pub multi_start: bool,
}

impl Default for PaperOptions {
    fn default() -> Self {
        PaperOptions {
            rssi0: -28.791_697_763_522_91,
            n: 2.542_972_169_273_509,
            wall_db: 10.772_449_287_430_723,
            floor_height_m: 3.2,
            iterations: 10,
            max_aps: 3,
            multi_start: false,
        }
    }
}

fn paper_distance(rssi: f64, o: &PaperOptions) -> f64 {
    let e = (o.rssi0 - rssi) / (10.0 * o.n);
    if e > 10.0 {
        return 10_000.0;
    }
    if e < -2.0 {
        return 0.1;
    }
    10f64.powf(e).clamp(0.1, 10_000.0)
}

/// The authors' RSSI confidence weight (strong −10 dBm, weak −80 dBm, 0.3…3.0, sqrt).
fn paper_weight(rssi: f64) -> f64 {
    let t = ((rssi + 80.0) / 70.0).clamp(0.0, 1.0);
    (0.3 + 2.7 * t.sqrt()).clamp(0.3, 3.0)
}

/// Eq. 9 with the authors' weights and a soft building constraint, solved by LM.
struct PaperProblem<'a> {
    aps: [[f64; 3]; 3],
    d: [f64; 3],
    w: [f64; 3],
    /// IRLS scale per residual: turns the squared loss into the authors' weighted L1.
    s: [f64; 3],
    z0: f64,
    fh: f64,
    site: &'a SiteIndex,
    level: i32,
    outlines: &'a [usize],
    /// Parameters: x, y, u with z = z0 + fh·sin(u) (keeps z within one floor, as its bounds).
    p: Vector3<f64>,
    penalty: f64,
}

impl PaperProblem<'_> {
    fn z(&self) -> f64 {
        self.z0 + self.fh * self.p[2].sin()
    }
    fn outside(&self) -> Option<(f64, P2)> {
        let xy = [self.p[0], self.p[1]];
        if self.site.in_outlines(self.level, self.outlines, xy) {
            None
        } else {
            self.site.nearest_in_outlines(self.level, self.outlines, xy)
        }
    }
}

impl levenberg_marquardt::LeastSquaresProblem<f64, U4, U3> for PaperProblem<'_> {
    type ResidualStorage = Owned<f64, U4>;
    type JacobianStorage = Owned<f64, U4, U3>;
    type ParameterStorage = Owned<f64, U3>;

    fn set_params(&mut self, x: &Vector3<f64>) {
        self.p = *x;
    }
    fn params(&self) -> Vector3<f64> {
        self.p
    }
    fn residuals(&self) -> Option<Vector4<f64>> {
        let z = self.z();
        let mut r = Vector4::zeros();
        for k in 0..3 {
            let a = self.aps[k];
            let dist =
                ((self.p[0] - a[0]).powi(2) + (self.p[1] - a[1]).powi(2) + (z - a[2]).powi(2))
                    .sqrt();
            r[k] = (self.w[k] * self.s[k]).sqrt() * (dist - self.d[k]);
        }
        if let Some((dist, _)) = self.outside() {
            r[3] = self.penalty * dist;
        }
        Some(r)
    }
    fn jacobian(&self) -> Option<Matrix4x3<f64>> {
        let z = self.z();
        let dz_du = self.fh * self.p[2].cos();
        let mut j = Matrix4x3::zeros();
        for k in 0..3 {
            let a = self.aps[k];
            let v = [self.p[0] - a[0], self.p[1] - a[1], z - a[2]];
            let dist = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            let s = (self.w[k] * self.s[k]).sqrt() / dist;
            j[(k, 0)] = s * v[0];
            j[(k, 1)] = s * v[1];
            j[(k, 2)] = s * v[2] * dz_du;
        }
        if let Some((dist, near)) = self.outside()
            && dist > 1e-12
        {
            j[(3, 0)] = self.penalty * (self.p[0] - near[0]) / dist;
            j[(3, 1)] = self.penalty * (self.p[1] - near[1]) / dist;
        }
        Some(j)
    }
}

/// The authors' wall rule: one wall (the nearest to the robot) per link, and only if it is
/// within 10 m, the reading is below −30 dBm, the edge is longer than 1 m, and it is an outer
/// wall or within 5 m.
fn paper_corrected(
    site: &SiteIndex,
    level: i32,
    robot: P2,
    ap: P2,
    rssi: f64,
    o: &PaperOptions,
) -> f64 {
    match site.first_hit(level, robot, ap) {
        Some(h)
            if h.dist_m < 10.0
                && rssi < -30.0
                && h.edge_len_m > 1.0
                && (h.outer || h.dist_m < 5.0) =>
        {
            rssi + o.wall_db
        }
        _ => rssi,
    }
}

fn paper_solve(
    site: &SiteIndex,
    level: i32,
    outlines: &[usize],
    aps: &[[f64; 3]; 3],
    rssi: &[f64; 3],
    o: &PaperOptions,
) -> P2 {
    let z0 = f64::from(level) * o.floor_height_m;
    let start = [
        (aps[0][0] + aps[1][0] + aps[2][0]) / 3.0,
        (aps[0][1] + aps[1][1] + aps[2][1]) / 3.0,
    ];
    // The authors start inside the constraint: at the AP mean if it is inside, else at the
    // first constraint outline's centroid that is inside, else on the constraint boundary.
    let start = if site.in_outlines(level, outlines, start) {
        start
    } else {
        let n_out = if outlines.is_empty() {
            site.outline_count(level)
        } else {
            outlines.len()
        };
        (0..n_out)
            .filter_map(|i| {
                let oi = if outlines.is_empty() { i } else { outlines[i] };
                site.outline_centroid(level, oi)
            })
            .find(|c| site.in_outlines(level, outlines, *c))
            .or_else(|| {
                site.nearest_in_outlines(level, outlines, start)
                    .map(|(_, p)| p)
            })
            .unwrap_or(start)
    };
    let d = [
        paper_distance(rssi[0], o),
        paper_distance(rssi[1], o),
        paper_distance(rssi[2], o),
    ];
    let w = [
        paper_weight(rssi[0]),
        paper_weight(rssi[1]),
        paper_weight(rssi[2]),
    ];
    let mut starts: Vec<P2> = vec![start];
    if o.multi_start {
        for k in 0..3 {
            starts.push([aps[k][0], aps[k][1]]);
            let (i, j) = (k, (k + 1) % 3);
            starts.push([0.5 * (aps[i][0] + aps[j][0]), 0.5 * (aps[i][1] + aps[j][1])]);
        }
    }
    let lm = levenberg_marquardt::LevenbergMarquardt::new().with_patience(50);
    let mut best: Option<(f64, PaperProblem<'_>)> = None;
    for st in starts {
        let mut prob = PaperProblem {
            aps: *aps,
            d,
            w,
            s: [1.0; 3],
            z0,
            fh: o.floor_height_m,
            site,
            level,
            outlines,
            p: Vector3::new(st[0], st[1], 0.0),
            penalty: 30.0,
        };
        // The authors minimise Σ w·|‖p − a‖ − d| (weighted L1): iteratively reweighted LM,
        // weights first taken at the start.
        for _ in 0..12 {
            let z = prob.z();
            for k in 0..3 {
                let a = prob.aps[k];
                let dist =
                    ((prob.p[0] - a[0]).powi(2) + (prob.p[1] - a[1]).powi(2) + (z - a[2]).powi(2))
                        .sqrt();
                prob.s[k] = 1.0 / (dist - prob.d[k]).abs().max(0.05);
            }
            let (p2, _) = lm.minimize(prob);
            prob = p2;
        }
        let z = prob.z();
        let mut obj = 0.0;
        for k in 0..3 {
            let a = prob.aps[k];
            let dist =
                ((prob.p[0] - a[0]).powi(2) + (prob.p[1] - a[1]).powi(2) + (z - a[2]).powi(2))
                    .sqrt();
            obj += w[k] * (dist - d[k]).abs();
        }
        if let Some((dist, _)) = prob.outside() {
            obj += 1e3 * dist;
        }
        if best.as_ref().is_none_or(|b| obj < b.0) {
            best = Some((obj, prob));
        }
    }
    let Some((_, prob)) = best else {
        return start;
    };
    let mut xy = [prob.p[0], prob.p[1]];
    if !site.in_outlines(level, outlines, xy)
        && let Some((_, near)) = site.nearest_in_outlines(level, outlines, xy)
    {
        xy = near;
    }
    if let Some((lo, hi)) = site.outlines_bounds(level, outlines) {
        xy = [xy[0].clamp(lo[0], hi[0]), xy[1].clamp(lo[1], hi[1])];
    }
    xy
}

/// The paper's method on one window, as the authors' code does it: 5 GHz channels 36–64,
/// strongest BSSID per AP (a BSSID listed by several APs is resolved toward the robot's
/// floor), the 3 strongest APs, trilateration, then rounds of wall-compensated re-solves.
/// Without an oracle floor the strongest AP's level is used; without an oracle building, all
/// building outlines of that level constrain the solution.
///
/// Inputs and rules follow the authors' code exactly (AP triple and RSSIs on 66/66 real points,
/// wall decisions on 594/594 rounds); the solver does not: each round's weighted-L1 objective is
/// minimised here, while the authors' SciPy optimisers stop early in a build-dependent way, so
/// per-point results differ (`wifiloc eval --reference` measures by how much; README explains).
/// The authors' range/RSSI validity filter is not applied: with three APs it can never keep
/// fewer than three, so it always falls back to all three.
pub fn paper(
    site: &SiteIndex,
    index: &ApIndex,
    w: &Window,
    oracle: &Oracle,
    o: &PaperOptions,
) -> Result<Fix, NoFix> {
    let aps = index.aps();
    // Candidate (ap, rssi) per BSSID, the authors' floor-preferring duplicate rule.
    let mut counts = MatchCounts {
        heard: w.bss.len() as u32,
        rejected: w.rejected,
        ..MatchCounts::default()
    };
    let mut raw: Vec<(usize, f64, MacAddr)> = Vec::new();
    for s in &w.bss {
        let cands = index.exact(s.bssid);
        if cands.is_empty() {
            counts.unknown += 1;
            continue;
        }
        if !BandFilter::Paper5G.accepts(s.freq_mhz, None) {
            counts.out_of_band += 1;
            continue;
        }
        counts.exact += 1;
        if cands.len() > 1 {
            counts.ambiguous += 1;
        }
        for &(ap, _) in cands {
            raw.push((ap as usize, s.median_dbm, s.bssid));
        }
    }
    let strongest_level = raw
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|r| aps[r.0].level);
    let level = oracle.level.or(strongest_level).unwrap_or(0);
    // Resolve duplicates toward `level`: per BSSID keep the same-level AP, else the first.
    let mut chosen: Vec<(usize, f64, MacAddr)> = Vec::new();
    let mut i = 0;
    while i < raw.len() {
        let mut j = i;
        while j < raw.len() && raw[j].2 == raw[i].2 {
            j += 1;
        }
        let group = &raw[i..j];
        let pick = group
            .iter()
            .find(|r| aps[r.0].level == level)
            .unwrap_or(&group[0]);
        chosen.push(*pick);
        i = j;
    }
    // Strongest reading per AP position, then the strongest `max_aps`.
    let mut per_ap: Vec<(usize, f64, MacAddr)> = Vec::new();
    for c in chosen {
        match per_ap.iter_mut().find(|p| aps[p.0].xy == aps[c.0].xy) {
            Some(p) if p.1 >= c.1 => {}
            Some(p) => *p = c,
            None => per_ap.push(c),
        }
    }
    per_ap.sort_by(|a, b| b.1.total_cmp(&a.1));
    counts.aps = per_ap.len() as u32;
    check_usable(counts, 3)?;
    per_ap.truncate(o.max_aps.min(3));

    let outlines: Vec<usize> = match oracle.building_of {
        Some(p) => site.outlines_containing(level, p),
        None => Vec::new(),
    };
    let ap3: [[f64; 3]; 3] = std::array::from_fn(|k| {
        let a = &aps[per_ap[k].0];
        [a.xy[0], a.xy[1], f64::from(a.level) * o.floor_height_m]
    });
    let rssi: [f64; 3] = std::array::from_fn(|k| per_ap[k].1);
    let mut xy = paper_solve(site, level, &outlines, &ap3, &rssi, o);
    tracing::debug!(?ap3, ?rssi, ?outlines, ?xy, "paper: initial solve");
    for _ in 1..o.iterations {
        let corrected: [f64; 3] = std::array::from_fn(|k| {
            paper_corrected(site, level, xy, [ap3[k][0], ap3[k][1]], rssi[k], o)
        });
        xy = paper_solve(site, level, &outlines, &ap3, &corrected, o);
        tracing::debug!(?corrected, ?xy, "paper: refined");
    }
    let used = per_ap
        .iter()
        .map(|p| ApUsed {
            ap_id: aps[p.0].id,
            bssid: p.2,
            rssi_dbm: p.1,
            predicted_dbm: None,
        })
        .collect();
    Ok(Fix {
        method: "paper".into(),
        xy,
        lat_lon: site.wgs84(xy),
        level,
        floor_confidence: 1.0,
        area: site.area_name(level, xy).map(str::to_owned),
        // Three ranges cannot estimate their own spread; the paper reports ~3–5 m errors.
        cov: [[9.0, 0.0], [0.0, 9.0]],
        aps_used: used,
        residual_db: 0.0,
        counts,
    })
}

/// The map's APs as the solvers see them (one conversion for the offline and online phases).
pub use crate::survey::known_aps_from_map as known_aps;

/// The fingerprint nodes of `map` as survey poses, positions converted with `frame` (the AP
/// map's frame, so two files agree).
pub fn survey_of(map: &osmag::Map, frame: &osmag::LocalFrame) -> crate::survey::Survey {
    crate::survey::Survey {
        poses: map
            .fingerprints()
            .iter()
            .map(|f| crate::survey::Pose {
                id: f.node_id,
                xy: frame.to_local(f.lat, f.lon),
                level: f.level,
                yaw: f.yaw,
                time_start_ns: f.time_start_ns,
                learn: f.learn,
                readings: f
                    .readings
                    .iter()
                    .map(|r| crate::survey::Reading {
                        bssid: r.bssid,
                        rssi_dbm: r.rssi_dbm,
                        freq_mhz: r.freq_mhz,
                    })
                    .collect(),
            })
            .collect(),
    }
}

// ---------------------------------------------------------------------------------------------
// The localizer: one object the daemon keeps and calls per window.
// ---------------------------------------------------------------------------------------------

/// Methods the localizer offers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Method {
    /// Ours: radio-map likelihood over the walkable area of every level.
    Robust,
    /// The paper's method (with optional oracle hints, comparison only).
    Paper,
    /// Weighted centroid of the strongest APs.
    Centroid,
}

/// The online solver: built once per map, then `solve` per window (pure, `&self`).
#[derive(Debug)]
pub struct Localizer<'a> {
    site: &'a SiteIndex,
    paper_site: &'a SiteIndex,
    index: ApIndex,
    radio: RadioMap,
    /// Paper method settings.
    pub paper: PaperOptions,
    /// Centroid settings.
    pub centroid: CentroidOptions,
}

impl<'a> Localizer<'a> {
    /// Wraps a site, its AP index and a radio map built for them.
    pub fn new(site: &'a SiteIndex, index: ApIndex, radio: RadioMap) -> Localizer<'a> {
        Localizer {
            site,
            paper_site: site,
            index,
            radio,
            paper: PaperOptions::default(),
            centroid: CentroidOptions::default(),
        }
    }

    /// Uses another site for the paper's method (the authors intersect every area edge).
    pub fn with_paper_site(mut self, site: &'a SiteIndex) -> Localizer<'a> {
        self.paper_site = site;
        self
    }

    /// The AP index.
    pub fn index(&self) -> &ApIndex {
        &self.index
    }

    /// The radio map (calibration, grid).
    pub fn radio_map(&self) -> &RadioMap {
        &self.radio
    }

    /// The site.
    pub fn site(&self) -> &SiteIndex {
        self.site
    }

    /// Our method: finds building, floor and position by itself.
    pub fn solve(&self, w: &Window) -> Result<Fix, NoFix> {
        self.radio.solve(self.site, &self.index, w)
    }

    /// Any method; `oracle` is honoured by the paper's method only.
    pub fn solve_with(&self, method: Method, w: &Window, oracle: &Oracle) -> Result<Fix, NoFix> {
        match method {
            Method::Robust => self.solve(w),
            Method::Paper => paper(self.paper_site, &self.index, w, oracle, &self.paper),
            Method::Centroid => {
                let mut obs = Vec::new();
                let counts = self.index.observe(w, self.centroid.band, &mut obs);
                tracing::debug!(?obs, "centroid: per-AP observations");
                check_usable(counts, 1)?;
                let aps = self.index.aps();
                let (xy, level, cov) = centroid(&obs, aps, self.centroid.k).ok_or(NoFix {
                    reason: NoFixReason::TooFewAps {
                        usable: 0,
                        needed: 1,
                    },
                    counts,
                })?;
                let used = obs[..obs.len().min(self.centroid.k)]
                    .iter()
                    .map(|o| ApUsed {
                        ap_id: aps[o.ap].id,
                        bssid: o.bssid,
                        rssi_dbm: o.rssi_dbm,
                        predicted_dbm: None,
                    })
                    .collect();
                Ok(Fix {
                    method: "centroid".into(),
                    xy,
                    lat_lon: self.site.wgs84(xy),
                    level,
                    floor_confidence: 1.0,
                    area: self.site.area_name(level, xy).map(str::to_owned),
                    cov,
                    aps_used: used,
                    residual_db: 0.0,
                    counts,
                })
            }
        }
    }

    /// Whether the geometry knows `level` (helps callers validate hints).
    pub fn has_level(&self, level: i32) -> bool {
        self.site.levels().contains(&level)
    }
}
