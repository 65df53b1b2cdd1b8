//! AP mapping: where is each AP heard in the survey?
//!
//! Three estimators share one input (an [`ApGroup`] and its per-pose observations):
//! - [`Method::Trilateration`]: eq. 6–7 only (the paper's geometry-unaware baseline);
//! - [`Method::Paper`]: eq. 6–7 then a fixed number of wall-compensated re-solves (eq. 8),
//!   faithful to the paper so it can be compared against;
//! - [`Method::Robust`] (default): residuals in the RSSI domain (where shadowing is Gaussian in
//!   dB) with per-band parameters, a Cauchy loss by iteratively reweighted Levenberg–Marquardt,
//!   walls and floors recomputed at every outer iteration, optionally a transmit-power offset
//!   (with a prior; off by default, see [`RobustOptions::fit_offsets`]), a coarse-to-fine
//!   search (starts from a grid over the indoor cells near the strong readings, every candidate
//!   level, on a subsample; then the best three levels on up to 900 observations), the AP kept
//!   on a level and inside the building (bounds penalty, indoor solutions preferred), and a
//!   covariance of the position from the weighted Jacobian.
//!
//! Level ties (robust method): an AP heard only from level L fits L−1 and L+1 equally well
//! (the same floors crossed, walls counted on the AP's own level only, so the same position
//! and cost). Levels whose costs agree within a relative 1e-6 (the fit's own tolerance; real
//! gaps between levels are ≥ 3e-3 on the real survey) and that agree on being indoors are
//! tied; among them the level heard from at the most poses wins, then the one with the fewest
//! survey poses nearby that did not hear the AP (on the real survey, 68 of the 76 tied APs
//! have at least 5 silent level-1 poses within 10 m, so level 3 is the one consistent with
//! the survey), then the lower level. The other tied levels are kept in
//! [`ApEstimate::level_alternatives`] (written by `wifiloc map-aps` as the
//! `wifiloc:level_alternatives` tag), so the choice is visible. Pass the survey's poses
//! ([`estimate_observed_in`], [`map_aps`] and [`estimate_group`] do) to use the silence key.
//!
//! BSSIDs are pooled into physical APs by [`group_bssids`]: one radio (same
//! [`MacAddr::radio_key`]), radios of one box across bands (same first five octets and strongly
//! correlated RSSI over common poses), and groups a map declares (an AP node with many BSSIDs).

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap, VecDeque};

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Matrix3x2, Owned, U2, U3, Vector2, Vector3};
use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, P2, link};
use crate::model::{MIN_DISTANCE_M, PathLoss, SignalModel};
use crate::survey::{Pose, Survey};

/// Which estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Eq. 6–7 only: log-distance ranges, least-squares trilateration.
    Trilateration,
    /// The paper: eq. 6–7 then fixed iterations of eq. 8.
    Paper,
    /// Ours: robust RSSI-domain fit (see the module docs).
    #[default]
    Robust,
}

impl Method {
    /// Name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Method::Trilateration => "trilateration",
            Method::Paper => "paper",
            Method::Robust => "robust",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How BSSIDs are pooled into physical APs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroupingOptions {
    /// Pool BSSIDs that share a radio key (differ only in the last hex digit).
    pub pool_radios: bool,
    /// Pool radios of one box across bands when the evidence supports it.
    pub pool_bands: bool,
    /// Minimum Pearson correlation of two radios' RSSI over common poses to pool them.
    pub min_correlation: f64,
    /// Minimum number of common poses for the correlation test.
    pub min_common_poses: usize,
}

impl Default for GroupingOptions {
    fn default() -> Self {
        GroupingOptions {
            pool_radios: true,
            pool_bands: true,
            min_correlation: 0.45,
            min_common_poses: 8,
        }
    }
}

/// Options of the robust estimator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobustOptions {
    /// Cauchy scale as a multiple of the model's σ (2.385 gives 95 % efficiency on Gaussians).
    pub cauchy_c: f64,
    /// Fit a transmit-power offset (off by default: on simulated surveys at σ = 6 dB the
    /// offset–distance trade-off let the fit slide far from the AP, mean error 4.9 → 7.5 m).
    pub fit_offsets: bool,
    /// One offset per radio instead of one per AP (radios of a box usually share a power
    /// setting, and per-band differences are the per-band model's job).
    pub offset_per_radio: bool,
    /// Prior standard deviation of those offsets, dB.
    pub offset_prior_db: f64,
    /// Grid step of the start search, m.
    pub grid_step_m: f64,
    /// Number of starts kept from the grid.
    pub grid_starts: usize,
    /// Outer (reweighting + wall recomputation) iterations.
    pub outer_iterations: usize,
    /// Lower bound on the residual scale, dB (a perfect calibration must not make weights 0).
    pub min_sigma_db: f64,
}

impl Default for RobustOptions {
    fn default() -> Self {
        RobustOptions {
            cauchy_c: 2.385,
            fit_offsets: false,
            offset_per_radio: false,
            offset_prior_db: 3.0,
            grid_step_m: 2.5,
            grid_starts: 4,
            outer_iterations: 6,
            min_sigma_db: 1.0,
        }
    }
}

/// Everything `map_aps` needs besides data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapApsOptions {
    /// Estimator.
    pub method: Method,
    /// APs heard at fewer distinct poses are skipped (not enough geometry to place them).
    pub min_poses: usize,
    /// Fixed iterations of eq. 8 for the paper's method (its Figure 3 uses 10).
    pub paper_iterations: usize,
    /// Readings per AP the paper's method keeps (the authors' code: 6 strongest, 2 m apart).
    pub paper_max_samples: usize,
    /// BSSID pooling.
    pub grouping: GroupingOptions,
    /// Robust estimator options.
    pub robust: RobustOptions,
}

impl Default for MapApsOptions {
    fn default() -> Self {
        MapApsOptions {
            method: Method::Robust,
            min_poses: 4,
            paper_iterations: 10,
            paper_max_samples: 6,
            grouping: GroupingOptions::default(),
            robust: RobustOptions::default(),
        }
    }
}

/// One physical AP as far as the evidence goes: its BSSIDs, grouped by radio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApGroup {
    /// Every BSSID, with its band (from the readings' frequency or the map's declaration).
    pub bssids: Vec<(MacAddr, Option<Band>)>,
    /// Radio keys of the radios in the group (one transmit-power offset each).
    pub radios: Vec<MacAddr>,
}

/// One radio heard at one pose: the mean over its BSSIDs' readings there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Pose position, m.
    pub xy: P2,
    /// Pose level.
    pub level: i32,
    /// Mean RSSI, dBm.
    pub rssi: f64,
    /// Band of the radio.
    pub band: Option<Band>,
    /// Index into the group's `radios`.
    pub radio: usize,
    /// Index of the pose in the survey.
    pub pose: usize,
}

/// Where one AP was placed and how sure we are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApEstimate {
    /// The group that was placed.
    pub group: ApGroup,
    /// Position, m (local frame).
    pub xy: P2,
    /// Height, m (free in the paper's 3D trilateration; the level's height otherwise).
    pub z: f64,
    /// Level the AP is put on.
    pub level: i32,
    /// Other levels the AP fits exactly as well on (robust method; see "Level ties" in the
    /// module docs): the survey cannot tell them from `level`, which the tie-break chose;
    /// ascending, empty when the level is unambiguous.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub level_alternatives: Vec<i32>,
    /// Position covariance (xx, xy, yy), m²; `None` for methods that do not model noise.
    pub cov: Option<[f64; 3]>,
    /// Transmit-power offsets per radio, dB (robust method only).
    pub offsets_db: Vec<f64>,
    /// Observations used.
    pub observations: usize,
    /// Distinct poses used.
    pub poses: usize,
    /// RMS RSSI residual at the solution, dB.
    pub residual_db: f64,
    /// Method that produced it.
    pub method: Method,
}

impl ApEstimate {
    /// 1-σ horizontal uncertainty, m: sqrt of the covariance's largest eigenvalue.
    pub fn sigma_m(&self) -> Option<f64> {
        self.cov.map(|[a, b, c]| {
            let t = 0.5 * (a + c);
            let d = (0.25 * (a - c) * (a - c) + b * b).sqrt();
            (t + d).max(0.0).sqrt()
        })
    }
}

/// Why an AP was not placed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub enum SkipReason {
    /// Heard at too few poses to constrain a position.
    #[error("heard at only {poses} pose(s), need at least {needed}")]
    TooFewPoses {
        /// Distinct poses hearing it.
        poses: usize,
        /// Required.
        needed: usize,
    },
    /// The map has no level the AP could be on.
    #[error("the map has no area on level {level}, so the AP cannot be placed there")]
    NoLevel {
        /// Level the observations point to.
        level: i32,
    },
    /// The solver produced no finite solution from any start.
    #[error("the solver found no finite solution")]
    NoSolution,
}

/// An AP that was not placed, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// The group.
    pub group: ApGroup,
    /// Why.
    pub reason: SkipReason,
}

/// Result of mapping all APs of a survey.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Mapping {
    /// Placed APs.
    pub placed: Vec<ApEstimate>,
    /// APs not placed, with reasons.
    pub skipped: Vec<Skipped>,
}

struct Dsu(Vec<usize>);
impl Dsu {
    fn find(&mut self, i: usize) -> usize {
        let mut r = i;
        while self.0[r] != r {
            r = self.0[r];
        }
        let mut j = i;
        while self.0[j] != r {
            let n = self.0[j];
            self.0[j] = r;
            j = n;
        }
        r
    }
    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            self.0[a.max(b)] = a.min(b);
        }
    }
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

/// Pools the survey's BSSIDs into physical APs (see the module docs). `declared` lists BSSID
/// groups the map already asserts belong to one box; `exclude` lists BSSIDs not to map at all
/// (the learn APs, which stay as they are).
pub fn group_bssids(
    survey: &Survey,
    declared: &[Vec<MacAddr>],
    exclude: &[MacAddr],
    opts: &GroupingOptions,
) -> Vec<ApGroup> {
    // Every heard BSSID (in order of first hearing) with its most common band.
    let exclude: std::collections::HashSet<MacAddr> = exclude.iter().copied().collect();
    let mut index: HashMap<MacAddr, usize> = HashMap::new();
    let mut macs: Vec<MacAddr> = Vec::new();
    let mut bands: Vec<BTreeMap<Option<Band>, u32>> = Vec::new();
    // Each reading's BSSID index (in survey order; `usize::MAX` for excluded), so the pass
    // below does not hash every reading again.
    let mut reading_index: Vec<usize> = Vec::new();
    for p in &survey.poses {
        for r in &p.readings {
            if exclude.contains(&r.bssid) {
                reading_index.push(usize::MAX);
                continue;
            }
            let i = *index.entry(r.bssid).or_insert_with(|| {
                macs.push(r.bssid);
                bands.push(BTreeMap::new());
                macs.len() - 1
            });
            reading_index.push(i);
            *bands[i].entry(r.band()).or_default() += 1;
        }
    }
    // Radios (radio keys) in order of first appearance, and each BSSID's radio.
    let mut radio_index: HashMap<MacAddr, usize> = HashMap::new();
    let mut radio_keys: Vec<MacAddr> = Vec::new();
    let mut radio_first: Vec<usize> = Vec::new();
    let radio_of: Vec<usize> = macs
        .iter()
        .enumerate()
        .map(|(i, m)| {
            *radio_index.entry(m.radio_key()).or_insert_with(|| {
                radio_keys.push(m.radio_key());
                radio_first.push(i);
                radio_keys.len() - 1
            })
        })
        .collect();
    let mut dsu = Dsu((0..macs.len()).collect());
    if opts.pool_radios {
        for (i, &r) in radio_of.iter().enumerate() {
            dsu.union(i, radio_first[r]);
        }
    }
    for g in declared {
        let members: Vec<usize> = g.iter().filter_map(|m| index.get(m).copied()).collect();
        for w in members.windows(2) {
            dsu.union(w[0], w[1]);
        }
    }
    if opts.pool_bands {
        // Per radio, (pose, mean RSSI) in pose order.
        let mut series: Vec<Vec<(usize, f64)>> = vec![Vec::new(); radio_keys.len()];
        // Per radio (sum, count) at the current pose, and the radios touched there.
        let mut acc: Vec<(f64, u32)> = vec![(0.0, 0); radio_keys.len()];
        let mut touched: Vec<usize> = Vec::new();
        let mut k = 0;
        for (pi, p) in survey.poses.iter().enumerate() {
            for r in &p.readings {
                let i = reading_index[k];
                k += 1;
                if i == usize::MAX {
                    continue;
                }
                let e = &mut acc[radio_of[i]];
                if e.1 == 0 {
                    touched.push(radio_of[i]);
                }
                e.0 += r.rssi_dbm;
                e.1 += 1;
            }
            for ri in touched.drain(..) {
                let (sum, n) = std::mem::replace(&mut acc[ri], (0.0, 0));
                series[ri].push((pi, sum / f64::from(n)));
            }
        }
        // Candidates: radios with the same first five octets (sorted so equal prefixes meet).
        let mut order: Vec<usize> = (0..radio_keys.len()).collect();
        order.sort_by_key(|&r| radio_keys[r]);
        for (ai, &a) in order.iter().enumerate() {
            for &b in &order[ai + 1..] {
                if radio_keys[a].0[..5] != radio_keys[b].0[..5] {
                    break;
                }
                let (sa, sb) = (&series[a], &series[b]);
                let (mut xa, mut xb) = (Vec::new(), Vec::new());
                let (mut i, mut j) = (0, 0);
                while i < sa.len() && j < sb.len() {
                    match sa[i].0.cmp(&sb[j].0) {
                        std::cmp::Ordering::Less => i += 1,
                        std::cmp::Ordering::Greater => j += 1,
                        std::cmp::Ordering::Equal => {
                            xa.push(sa[i].1);
                            xb.push(sb[j].1);
                            i += 1;
                            j += 1;
                        }
                    }
                }
                if xa.len() >= opts.min_common_poses && pearson(&xa, &xb) >= opts.min_correlation {
                    dsu.union(radio_first[a], radio_first[b]);
                }
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..macs.len() {
        let r = dsu.find(i);
        groups.entry(r).or_default().push(i);
    }
    groups
        .into_values()
        .map(|members| {
            let mut bssids: Vec<(MacAddr, Option<Band>)> = members
                .iter()
                .map(|&i| {
                    let band = bands[i]
                        .iter()
                        .max_by_key(|(_, c)| **c)
                        .and_then(|(b, _)| *b);
                    (macs[i], band)
                })
                .collect();
            bssids.sort();
            let mut radios: Vec<MacAddr> = bssids.iter().map(|(m, _)| m.radio_key()).collect();
            radios.dedup();
            ApGroup { bssids, radios }
        })
        .collect()
}

/// The group's observations: per pose and radio, the mean RSSI of its BSSIDs.
pub fn observations(survey: &Survey, group: &ApGroup) -> Vec<Observation> {
    let mut out = Vec::new();
    for (pi, p) in survey.poses.iter().enumerate() {
        let mut acc: BTreeMap<usize, (f64, u32, Option<Band>)> = BTreeMap::new();
        for r in &p.readings {
            if group
                .bssids
                .binary_search_by(|(m, _)| m.cmp(&r.bssid))
                .is_ok()
            {
                let key = r.bssid.radio_key();
                if let Some(ri) = group.radios.iter().position(|k| *k == key) {
                    let e = acc.entry(ri).or_insert((0.0, 0, r.band()));
                    e.0 += r.rssi_dbm;
                    e.1 += 1;
                }
            }
        }
        for (ri, (s, n, band)) in acc {
            out.push(Observation {
                xy: p.xy,
                level: p.level,
                rssi: s / f64::from(n),
                band,
                radio: ri,
                pose: pi,
            });
        }
    }
    out
}

/// The observations of every group in one pass over the survey (what `map_aps` uses; the
/// per-group [`observations`] rescans the survey each time).
pub fn observations_all(survey: &Survey, groups: &[ApGroup]) -> Vec<Vec<Observation>> {
    // Radios numbered group by group, so slot order is (group, radio) order.
    let mut first_slot: Vec<usize> = Vec::with_capacity(groups.len());
    let mut slot_of: Vec<(usize, usize)> = Vec::new();
    let mut radio_of: HashMap<MacAddr, usize> = HashMap::new();
    for (gi, g) in groups.iter().enumerate() {
        first_slot.push(slot_of.len());
        for (m, _) in &g.bssids {
            if let Some(ri) = g.radios.iter().position(|k| *k == m.radio_key()) {
                radio_of.insert(*m, first_slot[gi] + ri);
            }
        }
        slot_of.extend((0..g.radios.len()).map(|ri| (gi, ri)));
    }
    let mut out: Vec<Vec<Observation>> = vec![Vec::new(); groups.len()];
    // Per slot (sum, count, band of the first reading) at the current pose; slots touched.
    let mut acc: Vec<(f64, u32, Option<Band>)> = vec![(0.0, 0, None); slot_of.len()];
    let mut touched: Vec<usize> = Vec::new();
    for (pi, p) in survey.poses.iter().enumerate() {
        for r in &p.readings {
            if let Some(&slot) = radio_of.get(&r.bssid) {
                let e = &mut acc[slot];
                if e.1 == 0 {
                    *e = (0.0, 0, r.band());
                    touched.push(slot);
                }
                e.0 += r.rssi_dbm;
                e.1 += 1;
            }
        }
        touched.sort_unstable();
        for slot in touched.drain(..) {
            let (sum, n, band) = std::mem::replace(&mut acc[slot], (0.0, 0, None));
            let (gi, ri) = slot_of[slot];
            out[gi].push(Observation {
                xy: p.xy,
                level: p.level,
                rssi: sum / f64::from(n),
                band,
                radio: ri,
                pose: pi,
            });
        }
    }
    out
}

fn distinct_poses(obs: &[Observation]) -> usize {
    let mut v: Vec<usize> = obs.iter().map(|o| o.pose).collect();
    v.sort_unstable();
    v.dedup();
    v.len()
}

// ---------------------------------------------------------------- paper (eq. 6–8)

/// Eq. 7: 3D least-squares trilateration, min Σ (‖p − pᵢ‖ − dᵢ)².
struct Trilateration<'a> {
    pts: &'a [[f64; 3]],
    d: &'a [f64],
    p: DVector<f64>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Trilateration<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        Some(DVector::from_iterator(
            self.pts.len(),
            self.pts.iter().zip(self.d).map(|(q, d)| {
                let (dx, dy, dz) = (self.p[0] - q[0], self.p[1] - q[1], self.p[2] - q[2]);
                (dx * dx + dy * dy + dz * dz).sqrt() - d
            }),
        ))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let mut j = DMatrix::zeros(self.pts.len(), 3);
        for (i, q) in self.pts.iter().enumerate() {
            let v = [self.p[0] - q[0], self.p[1] - q[1], self.p[2] - q[2]];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if n > 1e-9 {
                for k in 0..3 {
                    j[(i, k)] = v[k] / n;
                }
            }
        }
        Some(j)
    }
}

fn solve_trilateration(pts: &[[f64; 3]], d: &[f64], start: [f64; 3]) -> Option<[f64; 3]> {
    let problem = Trilateration {
        pts,
        d,
        p: DVector::from_row_slice(&start),
    };
    let (res, _report) = LevenbergMarquardt::new().minimize(problem);
    let p = res.p;
    if p.iter().all(|v| v.is_finite()) {
        Some([p[0], p[1], p[2]])
    } else {
        None
    }
}

fn strongest(obs: &[Observation]) -> Option<&Observation> {
    obs.iter().max_by(|a, b| a.rssi.total_cmp(&b.rssi))
}

/// The authors' sample selection: strongest first, skipping poses within 2 m of one already
/// taken, at most `max` (0 = all); with fewer than 3 left, the strongest 5 regardless.
fn select_samples(obs: &[Observation], max: usize) -> Vec<Observation> {
    if max == 0 || obs.len() <= 3 {
        return obs.to_vec();
    }
    let mut sorted = obs.to_vec();
    sorted.sort_by(|a, b| b.rssi.total_cmp(&a.rssi));
    let mut out: Vec<Observation> = Vec::new();
    for o in &sorted {
        if out.len() >= max {
            break;
        }
        if out
            .iter()
            .all(|s| (s.xy[0] - o.xy[0]).powi(2) + (s.xy[1] - o.xy[1]).powi(2) >= 4.0)
        {
            out.push(*o);
        }
    }
    if out.len() < 3 {
        sorted.truncate(5);
        return sorted;
    }
    out
}

/// The paper's estimator: eq. 6–7, then `iterations` rounds of eq. 8 (0 = trilateration only).
/// Uses the readings of the level the AP is heard at most (as the authors' code does), puts
/// the AP on that level, keeps the `max_samples` strongest readings at least 2 m apart (the
/// authors' trajectory filter; 0 keeps all), and starts at their centroid at the level's height.
pub fn estimate_paper<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
    model: &SignalModel,
    geom: &G,
    iterations: usize,
    max_samples: usize,
) -> Result<ApEstimate, SkipReason> {
    // As the reference code does: keep the level the AP is heard at most often and put the AP
    // there; cross-floor readings would be ranged without floor loss and mislead eq. 7.
    let mut counts: BTreeMap<i32, usize> = BTreeMap::new();
    for o in obs {
        *counts.entry(o.level).or_default() += 1;
    }
    let level = counts
        .iter()
        .max_by_key(|(l, c)| (**c, -**l))
        .map(|(l, _)| *l)
        .ok_or(SkipReason::NoSolution)?;
    let same: Vec<Observation> = obs.iter().filter(|o| o.level == level).copied().collect();
    let obs = &select_samples(&same, max_samples)[..];
    let pts: Vec<[f64; 3]> = obs
        .iter()
        .map(|o| [o.xy[0], o.xy[1], geom.level_z(o.level)])
        .collect();
    let n = pts.len() as f64;
    let start = [
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
        geom.level_z(level),
    ];
    // Eq. 6.
    let mut d: Vec<f64> = obs
        .iter()
        .map(|o| model.for_band(o.band).distance(o.rssi, 0, 0))
        .collect();
    let mut p = solve_trilateration(&pts, &d, start).ok_or(SkipReason::NoSolution)?;
    for _ in 0..iterations {
        // Eq. 8 for NLOS pairs (same level as the current estimate); LOS unchanged.
        for (i, o) in obs.iter().enumerate() {
            let walls = if o.level == level {
                geom.crossings(level, [p[0], p[1]], o.xy)
            } else {
                0
            };
            d[i] = model.for_band(o.band).distance(o.rssi, walls, 0);
        }
        p = solve_trilateration(&pts, &d, p).ok_or(SkipReason::NoSolution)?;
    }
    let resid = rms_residual(obs, model, geom, [p[0], p[1]], level, &[]);
    Ok(ApEstimate {
        group: group.clone(),
        xy: [p[0], p[1]],
        z: p[2],
        level,
        level_alternatives: Vec::new(),
        cov: None,
        offsets_db: Vec::new(),
        observations: obs.len(),
        poses: distinct_poses(obs),
        residual_db: resid,
        method: if iterations == 0 {
            Method::Trilateration
        } else {
            Method::Paper
        },
    })
}

fn rms_residual<G: Geometry + ?Sized>(
    obs: &[Observation],
    model: &SignalModel,
    geom: &G,
    xy: P2,
    level: i32,
    offsets: &[f64],
) -> f64 {
    let mut s = 0.0;
    for o in obs {
        let l = link(geom, xy, level, o.xy, o.level);
        let off = offsets.get(o.radio).copied().unwrap_or(0.0);
        let r = o.rssi - (model.for_band(o.band).rssi(l.d, l.walls, l.floors) + off);
        s += r * r;
    }
    if obs.is_empty() {
        0.0
    } else {
        (s / obs.len() as f64).sqrt()
    }
}

// ---------------------------------------------------------------- robust (ours)
//
// Where the time goes (`cargo bench -p locate --bench offline`): wall crossings (BVH segment
// queries; about half of it, most of them in re-scoring the start grid's best cells and in the
// IRLS rounds), the Levenberg–Marquardt crate's per-iteration QR and norms over every row,
// and logarithms (start grid, residuals). Hence: radios heard at one pose share one distance,
// logarithm and wall count, and without offsets one least-squares row ([`lsq_rows`]); the
// two-parameter fit reaches the LM QR-compressed to three rows ([`XyProblem`]); wall counts at
// a position already scored are remembered ([`WallMemo`]); a coarse start that lands where an
// earlier one landed is not followed further ([`SAME_BASIN_M`]); the Cauchy cost takes one
// logarithm per eight terms ([`CauchySum`]). None of it changes the objective; only dropping
// a start can change a result, when its path would have drifted from its twin's.

/// Per-observation constants while walls and weights are frozen.
#[derive(Debug, Clone, Copy)]
struct Frozen {
    x: f64,
    y: f64,
    dz2: f64,
    /// rssi − (RSSI0 − walls·W − floors·F): what −10·n·log10(d) + offset must explain.
    target: f64,
    n: f64,
    /// sqrt(weight) / σ.
    sw: f64,
    radio: usize,
}

/// One least-squares row: `beta + alpha·log10(d) − sw·offset[radio]`, d the 3D distance from
/// the AP to (x, y, dz2). One observation gives `alpha = sw·10·n`, `beta = sw·target`.
#[derive(Debug, Clone, Copy)]
struct Row {
    x: f64,
    y: f64,
    dz2: f64,
    alpha: f64,
    beta: f64,
    sw: f64,
    radio: usize,
}

/// The least-squares rows of frozen observations. Without offsets the rows of one pose differ
/// only in their constants, so they fold into one row plus a constant remainder (exactly: the
/// sum of squares, its gradient and Gauss–Newton matrix in (x, y) are unchanged); the
/// remainders of all poses are returned as one sum of squares. With offsets every
/// observation keeps its own row and the remainder is 0.
fn lsq_rows(fr: &[Frozen], fold: bool, rows: &mut Vec<Row>) -> f64 {
    rows.clear();
    let mut rest2 = 0.0;
    let mut i = 0;
    while i < fr.len() {
        let o = &fr[i];
        let mut j = i + 1;
        if fold {
            while j < fr.len() && fr[j].x == o.x && fr[j].y == o.y && fr[j].dz2 == o.dz2 {
                j += 1;
            }
        }
        if j == i + 1 {
            rows.push(Row {
                x: o.x,
                y: o.y,
                dz2: o.dz2,
                alpha: o.sw * 10.0 * o.n,
                beta: o.sw * o.target,
                sw: o.sw,
                radio: o.radio,
            });
        } else {
            // Σ (b_k + a_k·L)² = A·(L + B/A)² + Σ (b_k + a_k·L*)², A = Σa², B = Σab, L* = −B/A.
            let (mut aa, mut ab) = (0.0, 0.0);
            for f in &fr[i..j] {
                let (a, b) = (f.sw * 10.0 * f.n, f.sw * f.target);
                aa += a * a;
                ab += a * b;
            }
            if aa > 0.0 {
                let l_star = -ab / aa;
                for f in &fr[i..j] {
                    let e = f.sw * f.target + f.sw * 10.0 * f.n * l_star;
                    rest2 += e * e;
                }
                let alpha = aa.sqrt();
                rows.push(Row {
                    x: o.x,
                    y: o.y,
                    dz2: o.dz2,
                    alpha,
                    beta: ab / alpha,
                    sw: 0.0,
                    radio: o.radio,
                });
            } else {
                for f in &fr[i..j] {
                    let b = f.sw * f.target;
                    rest2 += b * b;
                }
            }
        }
        i = j;
    }
    rest2
}

const LN10: f64 = std::f64::consts::LN_10;

/// log10 of the distance √`d2` floored at [`MIN_DISTANCE_M`], as eq. 1 uses it; through `ln`
/// of the squared distance (no square root, and `ln` is cheaper than `log10`).
fn log10_distance(d2: f64) -> f64 {
    const HALF_LOG10_E: f64 = 0.5 * std::f64::consts::LOG10_E;
    HALF_LOG10_E * d2.max(MIN_DISTANCE_M * MIN_DISTANCE_M).ln()
}
/// Penalty slope (normalized residual per metre outside the level's bounds).
const BOUNDS_PENALTY: f64 = 3.0;
/// Free-space grid cells re-scored with walls when choosing starts.
const RESCORE_CELLS: usize = 24;
/// How far a solution may be moved to get indoors, m.
const SNAP_RADIUS_M: f64 = 4.0;
/// Levels that go on from the coarse stage to the fine one.
const FINE_LEVELS: usize = 3;
/// Observations (an even subsample) the fine stage uses at most.
const FINE_OBS: usize = 900;
/// Observations (an even subsample) the start search uses.
const COARSE_OBS: usize = 250;
/// A coarse start that ends a round this close to where an earlier start ended the same round
/// is dropped: offsets are off in the coarse stage, so the rest of its path depends only on
/// that position and would repeat the earlier one (m).
const SAME_BASIN_M: f64 = 0.5;
/// Relative difference of two levels' robust costs below which they count as equal (see
/// [`level_tie`]).
///
/// The fits stop at a relative cost change of 1e-6 (the Levenberg–Marquardt `ftol`), so the
/// same optimum reached on two levels can differ by about that much and no less reliably;
/// a real difference between levels is a floor's or a wall's attenuation on some readings,
/// orders of magnitude above. On the real ShanghaiTech survey the gaps between the best
/// level and another are bimodal: symmetric ties at most 1.0e-8 (0 to 1e-13 for all but
/// one), every other gap at least 3.1e-3, so 1e-6 sits in the empty middle.
const LEVEL_TIE_REL: f64 = 1e-6;
/// Survey poses on a tied level this close (horizontally, m) to its solution that did not hear
/// the AP count against that level. With the real survey's calibration an AP 10 m away on the
/// same level is predicted at about −60 dBm before walls (−43.7 dBm at 1 m, n = 1.67), far
/// above the scanner's floor even through several walls, so such silence is strong evidence.
const SILENT_RADIUS_M: f64 = 10.0;

/// RSSI-domain least squares with frozen walls and IRLS weights; params [x, y, o_1..o_R].
/// Residuals: one per row, then the folded rows' constant remainder, the offsets' prior (if
/// fitted) and the two bounds penalties.
struct RssiLsq<'a> {
    rows: &'a [Row],
    /// Square root of the folded rows' constant remainder.
    rest: f64,
    radios: usize,
    /// 1/σ_o for the offset prior.
    inv_prior: f64,
    fit_offsets: bool,
    /// Level bounds for the containment penalty.
    lo: P2,
    hi: P2,
}

impl RssiLsq<'_> {
    fn nparams(&self) -> usize {
        if self.fit_offsets { 2 + self.radios } else { 2 }
    }
    fn nrows(&self) -> usize {
        self.rows.len() + 1 + if self.fit_offsets { self.radios } else { 0 } + 2
    }
    /// Residuals at (x, y) with `offsets` (read only when fitted) into `r` (`nrows` long).
    fn fill_residuals(&self, x: f64, y: f64, offsets: &[f64], r: &mut [f64]) {
        for (ri, o) in r.iter_mut().zip(self.rows) {
            let d2 = (x - o.x).powi(2) + (y - o.y).powi(2) + o.dz2;
            let off = if self.fit_offsets {
                offsets[o.radio]
            } else {
                0.0
            };
            *ri = o.beta + o.alpha * log10_distance(d2) - o.sw * off;
        }
        let mut k = self.rows.len();
        r[k] = self.rest;
        k += 1;
        if self.fit_offsets {
            for o in &offsets[..self.radios] {
                r[k] = o * self.inv_prior;
                k += 1;
            }
        }
        r[k] = BOUNDS_PENALTY * ((self.lo[0] - x).max(0.0) + (x - self.hi[0]).max(0.0));
        r[k + 1] = BOUNDS_PENALTY * ((self.lo[1] - y).max(0.0) + (y - self.hi[1]).max(0.0));
    }
    /// The Jacobian's non-zero entries at (x, y) as `set(row, column, value)` (the caller's
    /// matrix starts at zero).
    fn fill_jacobian(&self, x: f64, y: f64, mut set: impl FnMut(usize, usize, f64)) {
        for (i, o) in self.rows.iter().enumerate() {
            let d2 = (x - o.x).powi(2) + (y - o.y).powi(2) + o.dz2;
            if d2.sqrt() > MIN_DISTANCE_M {
                let g = o.alpha / LN10 / d2;
                set(i, 0, g * (x - o.x));
                set(i, 1, g * (y - o.y));
            }
            if self.fit_offsets {
                set(i, 2 + o.radio, -o.sw);
            }
        }
        let mut k = self.rows.len() + 1;
        if self.fit_offsets {
            for jj in 0..self.radios {
                set(k, 2 + jj, self.inv_prior);
                k += 1;
            }
        }
        let slope = |v: f64, lo: f64, hi: f64| {
            if v < lo {
                -BOUNDS_PENALTY
            } else if v > hi {
                BOUNDS_PENALTY
            } else {
                0.0
            }
        };
        set(k, 0, slope(x, self.lo[0], self.hi[0]));
        set(k + 1, 1, slope(y, self.lo[1], self.hi[1]));
    }
}

/// [`RssiLsq`] with power offsets: params [x, y, o_1..o_R], sized at run time.
struct RssiProblem<'a> {
    lsq: RssiLsq<'a>,
    p: DVector<f64>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for RssiProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(self.lsq.nrows());
        let offsets = &self.p.as_slice()[2..];
        self.lsq
            .fill_residuals(self.p[0], self.p[1], offsets, r.as_mut_slice());
        Some(r)
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let mut j = DMatrix::zeros(self.lsq.nrows(), self.lsq.nparams());
        self.lsq
            .fill_jacobian(self.p[0], self.p[1], |r, c, v| j[(r, c)] = v);
        Some(j)
    }
}

/// [`RssiLsq`] without offsets (the default, and most of the solver's time), handed to the LM
/// as its QR-compressed equivalent: residuals `[z₁, z₂, e]` and Jacobian `[R; 0]`, where `R` is
/// the Cholesky factor of JᵀJ, `Rᵀz = Jᵀr` and `e² = ‖r‖² − ‖z‖²`. The norm, gradient and
/// Gauss–Newton matrix are those of the full problem, so the LM takes the same steps, but its
/// QR, norms and allocations cost O(1) per iteration instead of O(rows): one pass over the
/// rows per evaluation is all that is left.
struct XyProblem<'a> {
    lsq: RssiLsq<'a>,
    p: Vector2<f64>,
}

impl XyProblem<'_> {
    /// JᵀJ as (xx, xy, yy) and, with `residuals`, also (‖r‖², Jᵀr) of the full problem at p.
    fn normal_equations(&self, residuals: bool) -> ([f64; 3], f64, [f64; 2]) {
        let l = &self.lsq;
        let (x, y) = (self.p[0], self.p[1]);
        let (mut jj, mut rr, mut jr) = ([0.0; 3], 0.0, [0.0; 2]);
        for o in l.rows {
            let d2 = (x - o.x).powi(2) + (y - o.y).powi(2) + o.dz2;
            let (jx, jy) = if d2.sqrt() > MIN_DISTANCE_M {
                let g = o.alpha / LN10 / d2;
                (g * (x - o.x), g * (y - o.y))
            } else {
                (0.0, 0.0)
            };
            jj[0] += jx * jx;
            jj[1] += jx * jy;
            jj[2] += jy * jy;
            if residuals {
                let r = o.beta + o.alpha * log10_distance(d2);
                rr += r * r;
                jr[0] += jx * r;
                jr[1] += jy * r;
            }
        }
        // The constant remainder and the two bounds penalties (one coordinate each).
        rr += l.rest * l.rest;
        for (k, v) in [x, y].into_iter().enumerate() {
            let r = BOUNDS_PENALTY * ((l.lo[k] - v).max(0.0) + (v - l.hi[k]).max(0.0));
            let j = if v < l.lo[k] {
                -BOUNDS_PENALTY
            } else if v > l.hi[k] {
                BOUNDS_PENALTY
            } else {
                0.0
            };
            jj[2 * k] += j * j;
            rr += r * r;
            jr[k] += j * r;
        }
        (jj, rr, jr)
    }

    /// Cholesky factor (r₁₁, r₁₂, r₂₂) of JᵀJ; a column without information gets 0.
    fn factor(jj: [f64; 3]) -> [f64; 3] {
        let r11 = jj[0].max(0.0).sqrt();
        let r12 = if r11 > 0.0 { jj[1] / r11 } else { 0.0 };
        let r22 = (jj[2] - r12 * r12).max(0.0).sqrt();
        // Nearly parallel columns: the second carries no information of its own.
        let r22 = if r22 > 1e-12 * r11 { r22 } else { 0.0 };
        [r11, r12, r22]
    }
}

impl LeastSquaresProblem<f64, U3, U2> for XyProblem<'_> {
    type ResidualStorage = Owned<f64, U3>;
    type JacobianStorage = Owned<f64, U3, U2>;
    type ParameterStorage = Owned<f64, U2>;

    fn set_params(&mut self, x: &Vector2<f64>) {
        self.p = *x;
    }
    fn params(&self) -> Vector2<f64> {
        self.p
    }
    fn residuals(&self) -> Option<Vector3<f64>> {
        let (jj, rr, jr) = self.normal_equations(true);
        let [r11, r12, r22] = Self::factor(jj);
        let z1 = if r11 > 0.0 { jr[0] / r11 } else { 0.0 };
        let z2 = if r22 > 0.0 {
            (jr[1] - r12 * z1) / r22
        } else {
            0.0
        };
        let e = (rr - z1 * z1 - z2 * z2).max(0.0).sqrt();
        Some(Vector3::new(z1, z2, e))
    }
    fn jacobian(&self) -> Option<Matrix3x2<f64>> {
        let (jj, ..) = self.normal_equations(false);
        let [r11, r12, r22] = Self::factor(jj);
        Some(Matrix3x2::new(r11, r12, 0.0, r22, 0.0, 0.0))
    }
}

struct Solved {
    xy: P2,
    offsets: Vec<f64>,
    cost: f64,
    cov: Option<[f64; 3]>,
    indoors: bool,
}

/// Σ ρ(u) of the Cauchy loss with scale `c`, ρ(u) = c²/2 · ln(1 + (u/c)²), taking one
/// logarithm per [`CauchySum::CHUNK`] terms (the log of their product: the logarithm was most
/// of the cost of the start grid).
struct CauchySum {
    c: f64,
    prod: f64,
    k: usize,
    acc: f64,
}

impl CauchySum {
    const CHUNK: usize = 8;
    /// Factors and products beyond this are logged at once: two of them multiply to at most
    /// 1e200, so the product stays finite for any finite residual.
    const LOG_ABOVE: f64 = 1e100;

    fn new(c: f64) -> Self {
        CauchySum {
            c,
            prod: 1.0,
            k: 0,
            acc: 0.0,
        }
    }
    fn add(&mut self, u: f64) {
        let q = u / self.c;
        let f = 1.0 + q * q;
        if f > Self::LOG_ABOVE {
            self.acc += f.ln();
            return;
        }
        self.prod *= f;
        self.k += 1;
        if self.k == Self::CHUNK || self.prod > Self::LOG_ABOVE {
            self.acc += self.prod.ln();
            self.prod = 1.0;
            self.k = 0;
        }
    }
    fn total(&self) -> f64 {
        0.5 * self.c * self.c * (self.acc + self.prod.ln())
    }
}

/// Wall counts from recent AP positions to survey poses (same level only), so a position scored
/// twice — a grid cell rescored and then solved from, a coarse solution scored and then
/// refined on more observations, the final position scored and then reported — counts its
/// walls once.
#[derive(Default)]
struct WallMemo {
    /// (level, AP position, (pose, walls) sorted by pose), newest last.
    entries: RefCell<VecDeque<MemoEntry>>,
    /// Emptied lists, reused so the solver does not allocate one per position.
    spare: RefCell<Vec<Vec<(usize, usize)>>>,
}

type MemoEntry = (i32, P2, Vec<(usize, usize)>);

impl WallMemo {
    /// Positions remembered: more than one level's rescored cells plus its coarse solves, so a
    /// start still finds its cell's walls.
    const CAPACITY: usize = 64;

    /// Takes what is known at (`level`, `xy`) out (give it back with [`WallMemo::put`]).
    fn take(&self, level: i32, xy: P2) -> Vec<(usize, usize)> {
        let mut e = self.entries.borrow_mut();
        match e.iter().rposition(|(l, p, _)| *l == level && *p == xy) {
            Some(i) => e.remove(i).map(|(.., w)| w).unwrap_or_default(),
            None => self.buffer(),
        }
    }

    /// An empty list, reusing a spare one.
    fn buffer(&self) -> Vec<(usize, usize)> {
        self.spare.borrow_mut().pop().unwrap_or_default()
    }

    fn recycle(&self, mut v: Vec<(usize, usize)>) {
        v.clear();
        self.spare.borrow_mut().push(v);
    }

    /// Remembers `known` (as taken) merged with `fresh` (both sorted by pose) at `xy`.
    fn put(&self, level: i32, xy: P2, known: Vec<(usize, usize)>, fresh: Vec<(usize, usize)>) {
        let merged = if fresh.is_empty() {
            self.recycle(fresh);
            known
        } else if known.is_empty() {
            self.recycle(known);
            fresh
        } else {
            let mut m = self.buffer();
            m.reserve(known.len() + fresh.len());
            let (mut i, mut j) = (0, 0);
            while i < known.len() || j < fresh.len() {
                if j >= fresh.len() || (i < known.len() && known[i].0 <= fresh[j].0) {
                    if j < fresh.len() && known[i].0 == fresh[j].0 {
                        j += 1;
                    }
                    m.push(known[i]);
                    i += 1;
                } else {
                    m.push(fresh[j]);
                    j += 1;
                }
            }
            self.recycle(known);
            self.recycle(fresh);
            m
        };
        if merged.is_empty() {
            self.recycle(merged);
            return;
        }
        let mut e = self.entries.borrow_mut();
        if e.len() >= Self::CAPACITY
            && let Some((.., old)) = e.pop_front()
        {
            self.recycle(old);
        }
        e.push_back((level, xy, merged));
    }
}

/// What a context needs per observation besides the observation: its band's model, its σ,
/// and the height difference to the context's level.
#[derive(Debug, Clone, Copy)]
struct ObsModel {
    pl: PathLoss,
    sigma: f64,
    /// z(AP level) − z(pose level), m.
    dz: f64,
}

struct RobustCtx<'a, G: ?Sized> {
    memo: &'a WallMemo,
    obs: &'a [Observation],
    /// One per observation.
    om: Vec<ObsModel>,
    geom: &'a G,
    level: i32,
    radios: usize,
    opts: &'a RobustOptions,
    lo: P2,
    hi: P2,
}

impl<G: Geometry + ?Sized> RobustCtx<'_, G> {
    /// Calls `f(observation, its model, base, residual)` for every observation with
    /// the AP at `xy` (base = RSSI0 − walls·W − floors·F). Links are those of [`link`]; the
    /// radios of one pose share one, and wall counts come from the memo when known there.
    fn visit_links(
        &self,
        xy: P2,
        offsets: &[f64],
        mut f: impl FnMut(&Observation, &ObsModel, f64, f64),
    ) {
        let known = self.memo.take(self.level, xy);
        let mut cursor = 0;
        let mut fresh = self.memo.buffer();
        // Observations come grouped by pose: (pose, walls, floors, log10 of the distance).
        let mut cached: Option<(usize, usize, u32, f64)> = None;
        for (o, m) in self.obs.iter().zip(&self.om) {
            let pl = &m.pl;
            let (walls, floors, lg) = match cached {
                Some((p, w, f, lg)) if p == o.pose => (w, f, lg),
                _ => {
                    let (dx, dy) = (xy[0] - o.xy[0], xy[1] - o.xy[1]);
                    let d2 = dx * dx + dy * dy + m.dz * m.dz;
                    let (walls, floors) = if o.level == self.level {
                        while cursor < known.len() && known[cursor].0 < o.pose {
                            cursor += 1;
                        }
                        let w = match known.get(cursor) {
                            Some(&(p, w)) if p == o.pose => w,
                            _ => {
                                let w = self.geom.crossings(self.level, xy, o.xy);
                                fresh.push((o.pose, w));
                                w
                            }
                        };
                        (w, 0)
                    } else {
                        (0, self.level.abs_diff(o.level))
                    };
                    let lg = log10_distance(d2);
                    cached = Some((o.pose, walls, floors, lg));
                    (walls, floors, lg)
                }
            };
            let base =
                pl.rssi0 - pl.effective_walls(walls) * pl.wall_db - f64::from(floors) * pl.floor_db;
            let off = offsets.get(o.radio).copied().unwrap_or(0.0);
            let pred = base + off - 10.0 * pl.n * lg;
            f(o, m, base, o.rssi - pred);
        }
        self.memo.put(self.level, xy, known, fresh);
    }

    /// Residuals (dB) with walls at `xy`.
    fn residuals_at(&self, xy: P2, offsets: &[f64]) -> Vec<f64> {
        let mut res = Vec::with_capacity(self.obs.len());
        self.visit_links(xy, offsets, |_, _, _, r| res.push(r));
        res
    }

    /// The frozen per-observation constants at `xy`: walls there and, if `weights_from`,
    /// IRLS weights from the residuals there (else weight 1).
    fn freeze(&self, xy: P2, offsets: &[f64], weights_from: bool) -> Vec<Frozen> {
        let mut fr = Vec::with_capacity(self.obs.len());
        self.visit_links(xy, offsets, |o, m, base, r| {
            let w = if weights_from {
                let c = self.opts.cauchy_c * m.sigma;
                1.0 / (1.0 + (r / c).powi(2))
            } else {
                1.0
            };
            fr.push(Frozen {
                x: o.xy[0],
                y: o.xy[1],
                dz2: m.dz.powi(2),
                target: o.rssi - base,
                n: m.pl.n,
                sw: w.sqrt() / m.sigma,
                radio: o.radio,
            });
        });
        fr
    }

    fn cost(&self, xy: P2, offsets: &[f64]) -> f64 {
        let mut sum = CauchySum::new(self.opts.cauchy_c);
        self.visit_links(xy, offsets, |_, m, _, r| sum.add(r / m.sigma));
        let mut c = sum.total();
        if self.opts.fit_offsets {
            for o in offsets {
                c += 0.5 * (o / self.opts.offset_prior_db).powi(2);
            }
        }
        c
    }

    /// IRLS from `start` with at most `outer` rounds. `seen` (coarse stage) collects the
    /// positions of earlier starts after each round; a start landing within [`SAME_BASIN_M`]
    /// of one after the same round gives `None`. The covariance is computed only when
    /// `want_cov`.
    fn solve_from(
        &self,
        start: P2,
        outer: usize,
        seen: Option<&mut Vec<(usize, P2)>>,
        want_cov: bool,
    ) -> Option<Solved> {
        let mut xy = start;
        let mut offsets = vec![0.0; self.radios];
        let mut last: Option<(Vec<Frozen>, DVector<f64>)> = None;
        let mut rows: Vec<Row> = Vec::with_capacity(self.obs.len());
        let mut seen = seen;
        for it in 0..outer.max(1) {
            let fr = self.freeze(xy, &offsets, it > 0);
            let rest2 = lsq_rows(&fr, !self.opts.fit_offsets, &mut rows);
            let lsq = RssiLsq {
                rows: &rows,
                rest: rest2.sqrt(),
                radios: self.radios,
                inv_prior: 1.0 / self.opts.offset_prior_db,
                fit_offsets: self.opts.fit_offsets,
                lo: self.lo,
                hi: self.hi,
            };
            // Relative tolerances of 1e-6 are far below the metre-scale answer we need.
            let lm = LevenbergMarquardt::new()
                .with_ftol(1e-6)
                .with_xtol(1e-6)
                .with_patience(50);
            let p = if self.opts.fit_offsets {
                let mut p0 = vec![xy[0], xy[1]];
                p0.extend_from_slice(&offsets);
                let (res, _report) = lm.minimize(RssiProblem {
                    lsq,
                    p: DVector::from_vec(p0),
                });
                res.p
            } else {
                let (res, _report) = lm.minimize(XyProblem {
                    lsq,
                    p: Vector2::new(xy[0], xy[1]),
                });
                DVector::from_column_slice(res.p.as_slice())
            };
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
            let moved = ((p[0] - xy[0]).powi(2) + (p[1] - xy[1]).powi(2)).sqrt();
            xy = [p[0], p[1]];
            if it + 1 < outer
                && let Some(v) = seen.as_mut()
            {
                let close = |q: &P2| (q[0] - xy[0]).powi(2) + (q[1] - xy[1]).powi(2);
                if v.iter()
                    .any(|(i, q)| *i == it && close(q) < SAME_BASIN_M * SAME_BASIN_M)
                {
                    return None;
                }
                v.push((it, xy));
            }
            if self.opts.fit_offsets {
                offsets = p.rows(2, self.radios).iter().copied().collect();
            }
            last = Some((fr, p));
            if it > 0 && moved < 0.02 {
                break;
            }
        }
        let mut indoors = self.geom.is_indoors(self.level, xy);
        if !indoors && let Some(p) = self.snap_indoors(xy) {
            // A solution just outside an area (in a wall gap, or past an outline by a metre)
            // moves to the nearest indoor point; the cost below is evaluated there.
            xy = p;
            indoors = true;
        }
        let cost = self.cost(xy, &offsets);
        let cov = if want_cov {
            last.and_then(|(fr, p)| self.covariance(&fr, p))
        } else {
            None
        };
        Some(Solved {
            xy,
            offsets,
            cost,
            cov,
            indoors,
        })
    }

    /// The nearest indoor point within `SNAP_RADIUS_M` (rings of 0.5 m, 16 directions).
    fn snap_indoors(&self, xy: P2) -> Option<P2> {
        let mut r = 0.5;
        while r <= SNAP_RADIUS_M {
            for k in 0..16 {
                let a = f64::from(k) * std::f64::consts::PI / 8.0;
                let p = [xy[0] + r * a.cos(), xy[1] + r * a.sin()];
                if self.geom.is_indoors(self.level, p) {
                    return Some(p);
                }
            }
            r += 0.5;
        }
        None
    }

    /// (JᵀJ)⁻¹ scaled by the weighted residual variance, position block.
    fn covariance(&self, fr: &[Frozen], p: DVector<f64>) -> Option<[f64; 3]> {
        let mut rows = Vec::with_capacity(fr.len());
        lsq_rows(fr, false, &mut rows);
        let problem = RssiProblem {
            lsq: RssiLsq {
                rows: &rows,
                rest: 0.0,
                radios: self.radios,
                inv_prior: 1.0 / self.opts.offset_prior_db,
                fit_offsets: self.opts.fit_offsets,
                lo: self.lo,
                hi: self.hi,
            },
            p,
        };
        let j = problem.jacobian()?;
        let r = problem.residuals()?;
        let m = fr.len();
        let np = problem.lsq.nparams();
        let dof = m.saturating_sub(np).max(1) as f64;
        let s2 = (r.rows(0, m).norm_squared() / dof).max(1e-6);
        let h = j.transpose() * &j;
        let inv = h.try_inverse()?;
        let c = [inv[(0, 0)] * s2, inv[(0, 1)] * s2, inv[(1, 1)] * s2];
        if c.iter().all(|v| v.is_finite()) && c[0] >= 0.0 && c[2] >= 0.0 {
            Some(c)
        } else {
            None
        }
    }

    /// Robust cost at `xy` with walls, each radio's offset profiled out as its mean residual.
    fn profiled_cost(&self, xy: P2) -> f64 {
        let res = self.residuals_at(xy, &[]);
        let mut sum = vec![0.0; self.radios];
        let mut cnt = vec![0usize; self.radios];
        for (o, r) in self.obs.iter().zip(&res) {
            sum[o.radio] += r;
            cnt[o.radio] += 1;
        }
        let mut c = CauchySum::new(self.opts.cauchy_c);
        for ((o, m), r) in self.obs.iter().zip(&self.om).zip(&res) {
            let mean = sum[o.radio] / cnt[o.radio].max(1) as f64;
            c.add((r - mean) / m.sigma);
        }
        c.total()
    }

    /// Starts: the best cells of a coarse grid (walls ignored, offsets 0) over the indoor part of
    /// the region near the strong readings, plus the strongest pose.
    fn starts(&self) -> Vec<P2> {
        let mut out = Vec::new();
        let same: Vec<&Observation> = self.obs.iter().filter(|o| o.level == self.level).collect();
        let pool: Vec<&Observation> = if same.is_empty() {
            self.obs.iter().collect()
        } else {
            same
        };
        let Some(best) = pool.iter().max_by(|a, b| a.rssi.total_cmp(&b.rssi)) else {
            return out;
        };
        out.push(best.xy);
        let thr = best.rssi - 10.0;
        let (mut lo, mut hi) = (best.xy, best.xy);
        for o in pool.iter().filter(|o| o.rssi >= thr) {
            lo = [lo[0].min(o.xy[0]), lo[1].min(o.xy[1])];
            hi = [hi[0].max(o.xy[0]), hi[1].max(o.xy[1])];
        }
        let m = 10.0;
        lo = [(lo[0] - m).max(self.lo[0]), (lo[1] - m).max(self.lo[1])];
        hi = [(hi[0] + m).min(self.hi[0]), (hi[1] + m).min(self.hi[1])];
        let step = self.opts.grid_step_m.max(0.5);
        // Free-space prediction without walls; offset profiled out as the mean residual. The
        // radios of one pose share its distance: per pose (x, y, dz²), per observation (pose
        // slot, target, 10·n, σ).
        let mut pts: Vec<(f64, f64, f64)> = Vec::new();
        let mut pre: Vec<(usize, f64, f64, f64)> = Vec::with_capacity(self.obs.len());
        for (o, m) in self.obs.iter().zip(&self.om) {
            let floors = o.level.abs_diff(self.level);
            let base = m.pl.rssi0 - f64::from(floors) * m.pl.floor_db;
            let pt = (o.xy[0], o.xy[1], m.dz.powi(2));
            if pts.last() != Some(&pt) {
                pts.push(pt);
            }
            pre.push((pts.len() - 1, o.rssi - base, 10.0 * m.pl.n, m.sigma));
        }
        let mut cells: Vec<(f64, P2)> = Vec::new();
        let nx = ((hi[0] - lo[0]) / step).ceil() as usize + 1;
        let ny = ((hi[1] - lo[1]) / step).ceil() as usize + 1;
        let mut r = vec![0.0; pre.len()];
        let mut lg = vec![0.0; pts.len()];
        for ix in 0..nx {
            for iy in 0..ny {
                let c = [lo[0] + ix as f64 * step, lo[1] + iy as f64 * step];
                if !self.geom.is_indoors(self.level, c) {
                    continue;
                }
                for (l, &(x, y, dz2)) in lg.iter_mut().zip(&pts) {
                    *l = log10_distance((c[0] - x).powi(2) + (c[1] - y).powi(2) + dz2);
                }
                let mut mean = 0.0;
                for (rk, &(slot, t, n10, _)) in r.iter_mut().zip(&pre) {
                    *rk = t + n10 * lg[slot];
                    mean += *rk;
                }
                mean /= pre.len() as f64;
                // Walls only make readings weaker: a one-sided shift to the upper residuals.
                let mut cost = CauchySum::new(self.opts.cauchy_c);
                for (rk, &(.., s)) in r.iter().zip(&pre) {
                    cost.add((rk - mean) / s);
                }
                cells.push((cost.total(), c));
            }
        }
        cells.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Re-score the best free-space cells with walls (they shift the optimum a lot indoors).
        let mut top: Vec<(f64, P2)> = Vec::new();
        for (_, c) in cells {
            if top.len() >= RESCORE_CELLS {
                break;
            }
            if top
                .iter()
                .all(|(_, p)| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) > 8.0)
            {
                top.push((self.profiled_cost(c), c));
            }
        }
        top.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, c) in top {
            if out.len() > self.opts.grid_starts {
                break;
            }
            if out
                .iter()
                .all(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) > 36.0)
            {
                out.push(c);
            }
        }
        out
    }
}

/// Candidate levels: every level the AP is heard on and the levels next to the strongest
/// reading (an AP right above a pose is heard best one floor down), if the map has them.
fn candidate_levels(obs: &[Observation], levels: &[i32]) -> Vec<i32> {
    let mut out: Vec<i32> = obs.iter().map(|o| o.level).collect();
    if let Some(s) = strongest(obs) {
        out.extend([s.level - 1, s.level + 1]);
    }
    out.sort_unstable();
    out.dedup();
    out.retain(|l| levels.contains(l));
    out
}

/// Every k-th pose with all its observations, so at most about `max` remain (all radios of
/// a kept pose stay, so every radio keeps its share).
fn subsample_by_pose(obs: &[Observation], max: usize) -> Vec<Observation> {
    let k = obs.len().div_ceil(max.max(1)).max(1);
    if k == 1 {
        return obs.to_vec();
    }
    let mut out = Vec::with_capacity(max + 8);
    let mut rank = 0usize;
    let mut last = usize::MAX;
    for o in obs {
        if o.pose != last {
            if last != usize::MAX {
                rank += 1;
            }
            last = o.pose;
        }
        if rank.is_multiple_of(k) {
            out.push(*o);
        }
    }
    out
}

fn make_ctx<'a, G: Geometry + ?Sized>(
    memo: &'a WallMemo,
    obs: &'a [Observation],
    model: &'a SignalModel,
    geom: &'a G,
    level: i32,
    radios: usize,
    opts: &'a RobustOptions,
) -> Option<RobustCtx<'a, G>> {
    let (lo, hi) = geom.bounds(level)?;
    let z_ap = geom.level_z(level);
    let om = obs
        .iter()
        .map(|o| {
            let pl = *model.for_band(o.band);
            ObsModel {
                pl,
                sigma: pl.sigma_db.max(opts.min_sigma_db),
                dz: z_ap - geom.level_z(o.level),
            }
        })
        .collect();
    Some(RobustCtx {
        memo,
        obs,
        om,
        geom,
        level,
        radios,
        opts,
        lo,
        hi,
    })
}

/// Whether two levels' solutions are equally good: both indoors or both not, and robust
/// costs within [`LEVEL_TIE_REL`] of each other (relative to the larger; costs are sums of
/// non-negative losses, the 1e-12 floor only keeps two exact fits of zero cost tied).
fn level_tie(a: &Solved, b: &Solved) -> bool {
    a.indoors == b.indoors
        && (a.cost - b.cost).abs() <= LEVEL_TIE_REL * a.cost.abs().max(b.cost.abs()).max(1e-12)
}

/// Picks the level from the refined candidates and reports the ones tied with it.
///
/// The best is the indoor solution of least cost (an indoor one beats an outdoor one of any
/// cost). Levels tied with it ([`level_tie`]) are indistinguishable to the fit — typically
/// L−1 and L+1 for an AP heard only from level L: same floors crossed, no walls counted, same
/// position, same cost — so among them the rule is, in order:
/// 1. the level the AP is heard from at the most poses (the survey's own evidence);
/// 2. the level with the fewest `survey` poses within [`SILENT_RADIUS_M`] of its solution that
///    did not hear the AP (an AP on a surveyed level would have been heard there; empty
///    `survey` skips this);
/// 3. the lower level (any fixed order would do).
///
/// Whether the position is indoors needs no key of its own: tied solutions agree on it by
/// definition. Returns the level, its solution and the other tied levels, ascending; `None`
/// if no level was solved.
fn choose_level(
    fine_by_level: Vec<(i32, Solved)>,
    obs: &[Observation],
    survey: &[Pose],
) -> Option<(i32, Solved, Vec<i32>)> {
    let best = (0..fine_by_level.len()).max_by(|&a, &b| {
        let (a, b) = (&fine_by_level[a].1, &fine_by_level[b].1);
        (a.indoors, -a.cost)
            .partial_cmp(&(b.indoors, -b.cost))
            .unwrap_or(std::cmp::Ordering::Equal)
    })?;
    let is_tied: Vec<bool> = fine_by_level
        .iter()
        .enumerate()
        .map(|(i, (_, s))| i == best || level_tie(s, &fine_by_level[best].1))
        .collect();
    let mut tied: Vec<(i32, Solved)> = fine_by_level
        .into_iter()
        .zip(is_tied)
        .filter_map(|(c, t)| t.then_some(c))
        .collect();
    let heard_from = |level: i32| {
        let mut poses: Vec<usize> = obs
            .iter()
            .filter(|o| o.level == level)
            .map(|o| o.pose)
            .collect();
        poses.sort_unstable();
        poses.dedup();
        poses.len()
    };
    if tied.len() > 1 {
        let mut hearing: Vec<usize> = obs.iter().map(|o| o.pose).collect();
        hearing.sort_unstable();
        hearing.dedup();
        let silent_near = |level: i32, xy: P2| {
            survey
                .iter()
                .enumerate()
                .filter(|(i, p)| {
                    p.level == level
                        && (p.xy[0] - xy[0]).powi(2) + (p.xy[1] - xy[1]).powi(2)
                            <= SILENT_RADIUS_M * SILENT_RADIUS_M
                        && hearing.binary_search(i).is_err()
                })
                .count()
        };
        tied.sort_by_cached_key(|(l, s)| {
            (std::cmp::Reverse(heard_from(*l)), silent_near(*l, s.xy), *l)
        });
    }
    let mut it = tied.into_iter();
    let (level, sol) = it.next()?;
    let mut alternatives: Vec<i32> = it.map(|(l, _)| l).collect();
    alternatives.sort_unstable();
    Some((level, sol, alternatives))
}

/// Our estimator for one AP (see the module docs), without the survey's silent poses to
/// break level ties (see [`estimate_robust_in`]).
pub fn estimate_robust<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
    model: &SignalModel,
    geom: &G,
    opts: &RobustOptions,
) -> Result<ApEstimate, SkipReason> {
    estimate_robust_in(group, obs, &[], model, geom, opts)
}

/// Our estimator for one AP; `survey` is the survey's poses (those `obs` index), whose
/// silence breaks level ties (empty: the lower level wins them).
pub fn estimate_robust_in<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
    survey: &[Pose],
    model: &SignalModel,
    geom: &G,
    opts: &RobustOptions,
) -> Result<ApEstimate, SkipReason> {
    let levels = geom.levels();
    let cands = candidate_levels(obs, &levels);
    if cands.is_empty() {
        return Err(SkipReason::NoLevel {
            level: strongest(obs).map(|o| o.level).unwrap_or(0),
        });
    }
    // Coarse: an even subsample of the observations (not the strongest: selecting on the
    // noise would bias the fit), every candidate level and start, few iterations.
    let (radios, shared);
    let obs: &[Observation] = if opts.offset_per_radio {
        radios = group.radios.len();
        obs
    } else {
        radios = 1;
        shared = obs
            .iter()
            .map(|o| Observation { radio: 0, ..*o })
            .collect::<Vec<_>>();
        &shared
    };
    let sub = subsample_by_pose(obs, COARSE_OBS);
    let memo = WallMemo::default();
    let ctx_for = |level: i32, o| make_ctx(&memo, o, model, geom, level, radios, opts);
    // The structure search (level, basin) runs without power offsets: an offset can trade
    // against a floor's or a few walls' loss and lure the search to the wrong level.
    let coarse_opts = RobustOptions {
        fit_offsets: false,
        ..*opts
    };
    // The subsample is the same for every level, so coarse costs compare across levels.
    let mut coarse_by_level: Vec<(i32, Solved)> = Vec::new();
    for level in cands {
        let Some(ctx) = make_ctx(&memo, &sub, model, geom, level, radios, &coarse_opts) else {
            continue;
        };
        let mut coarse: Option<Solved> = None;
        let mut seen: Vec<(usize, P2)> = Vec::new();
        for s in ctx.starts() {
            let Some(sol) = ctx.solve_from(s, 3, Some(&mut seen), false) else {
                continue;
            };
            if coarse
                .as_ref()
                .is_none_or(|b| (sol.indoors, -sol.cost) > (b.indoors, -b.cost))
            {
                coarse = Some(sol);
            }
        }
        if let Some(c) = coarse {
            coarse_by_level.push((level, c));
        }
    }
    coarse_by_level.sort_by(|a, b| {
        (b.1.indoors, -b.1.cost)
            .partial_cmp(&(a.1.indoors, -a.1.cost))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    // Levels tied with the last one kept are refined too, so the cut cannot drop one of two
    // equally good levels by their order.
    let mut keep = FINE_LEVELS.min(coarse_by_level.len());
    while keep > 0
        && keep < coarse_by_level.len()
        && level_tie(&coarse_by_level[keep - 1].1, &coarse_by_level[keep].1)
    {
        keep += 1;
    }
    coarse_by_level.truncate(keep);
    // Fine: up to FINE_OBS observations (an even subsample) from each surviving level's
    // coarse winner; levels compete on the full robust cost. (Every surviving level is
    // refined: on the simulated and real surveys the refined winner differed from the coarse
    // one for 41 of 619 APs, some with a large coarse gap, so the coarse ranking cannot be
    // trusted to stop early.)
    let fine_obs = subsample_by_pose(obs, FINE_OBS);
    let mut fine_by_level: Vec<(i32, Solved)> = Vec::new();
    for (level, coarse) in coarse_by_level {
        let Some(full) = ctx_for(level, &fine_obs) else {
            continue;
        };
        if let Some(fine) = full.solve_from(coarse.xy, opts.outer_iterations, None, true) {
            fine_by_level.push((level, fine));
        }
    }
    let (level, sol, level_alternatives) =
        choose_level(fine_by_level, obs, survey).ok_or(SkipReason::NoSolution)?;
    // The same quantity as `rms_residual`, through the context so the fine stage's wall
    // counts at the solution are reused.
    let residual_db = match ctx_for(level, obs) {
        Some(ctx) => {
            let res = ctx.residuals_at(sol.xy, &sol.offsets);
            (res.iter().map(|r| r * r).sum::<f64>() / res.len().max(1) as f64).sqrt()
        }
        None => rms_residual(obs, model, geom, sol.xy, level, &sol.offsets),
    };
    Ok(ApEstimate {
        group: group.clone(),
        xy: sol.xy,
        z: geom.level_z(level),
        level,
        level_alternatives,
        cov: sol.cov,
        offsets_db: if opts.fit_offsets {
            sol.offsets
        } else {
            Vec::new()
        },
        observations: obs.len(),
        poses: distinct_poses(obs),
        residual_db,
        method: Method::Robust,
    })
}

/// Places one group with the chosen method (the unit the per-AP benchmark measures).
pub fn estimate_group<G: Geometry + ?Sized>(
    survey: &Survey,
    group: &ApGroup,
    model: &SignalModel,
    geom: &G,
    opts: &MapApsOptions,
) -> Result<ApEstimate, SkipReason> {
    estimate_observed_in(
        group,
        &observations(survey, group),
        &survey.poses,
        model,
        geom,
        opts,
    )
}

/// Places one group from its observations (see [`observations_all`]), without the survey's
/// poses: level ties go to the lower level (prefer [`estimate_observed_in`]).
pub fn estimate_observed<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
    model: &SignalModel,
    geom: &G,
    opts: &MapApsOptions,
) -> Result<ApEstimate, SkipReason> {
    estimate_observed_in(group, obs, &[], model, geom, opts)
}

/// Places one group from its observations; `survey` is the survey's poses (those `obs`
/// index), so the robust method can break level ties by where the AP was not heard.
pub fn estimate_observed_in<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
    survey: &[Pose],
    model: &SignalModel,
    geom: &G,
    opts: &MapApsOptions,
) -> Result<ApEstimate, SkipReason> {
    let poses = distinct_poses(obs);
    if poses < opts.min_poses.max(1) {
        return Err(SkipReason::TooFewPoses {
            poses,
            needed: opts.min_poses.max(1),
        });
    }
    match opts.method {
        Method::Trilateration => estimate_paper(group, obs, model, geom, 0, opts.paper_max_samples),
        Method::Paper => estimate_paper(
            group,
            obs,
            model,
            geom,
            opts.paper_iterations,
            opts.paper_max_samples,
        ),
        Method::Robust => estimate_robust_in(group, obs, survey, model, geom, &opts.robust),
    }
}

/// Maps every AP heard in `survey` (except BSSIDs in `exclude`); `progress(done, total)` is
/// called after each AP so a caller can draw a bar without this crate doing I/O.
pub fn map_aps<G: Geometry + ?Sized>(
    survey: &Survey,
    model: &SignalModel,
    geom: &G,
    declared: &[Vec<MacAddr>],
    exclude: &[MacAddr],
    opts: &MapApsOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Mapping {
    let groups = group_bssids(survey, declared, exclude, &opts.grouping);
    let total = groups.len();
    let mut out = Mapping::default();
    let all = observations_all(survey, &groups);
    for (i, (g, obs)) in groups.into_iter().zip(all).enumerate() {
        match estimate_observed_in(&g, &obs, &survey.poses, model, geom, opts) {
            Ok(e) => out.placed.push(e),
            Err(reason) => out.skipped.push(Skipped { group: g, reason }),
        }
        progress(i + 1, total);
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::sim::{SimOptions, demo_building, place_aps, simulate};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Frozen observations of 40 poses heard by 1–3 radios each, some from another floor.
    fn frozen(seed: u64) -> Vec<Frozen> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for _ in 0..40 {
            let (x, y) = (r.random_range(-20.0..20.0), r.random_range(-20.0..20.0));
            let dz2 = if r.random_bool(0.3) { 10.24 } else { 0.0 };
            for _ in 0..r.random_range(1..4) {
                out.push(Frozen {
                    x,
                    y,
                    dz2,
                    target: r.random_range(-80.0..-20.0),
                    n: r.random_range(1.5..3.0),
                    sw: r.random_range(0.05..0.4),
                    radio: 0,
                });
            }
        }
        out
    }

    fn lsq(rows: &[Row], rest: f64) -> RssiLsq<'_> {
        RssiLsq {
            rows,
            rest,
            radios: 1,
            inv_prior: 1.0 / 3.0,
            fit_offsets: false,
            lo: [-15.0, -15.0],
            hi: [15.0, 15.0],
        }
    }

    /// (‖r‖², JᵀJ, Jᵀr) of the compressed problem as the LM sees it.
    fn xy_normal(p: &XyProblem<'_>) -> (f64, [f64; 3], [f64; 2]) {
        let r = p.residuals().unwrap();
        let j = p.jacobian().unwrap();
        let jj = j.transpose() * j;
        let jr = j.transpose() * r;
        (
            r.norm_squared(),
            [jj[(0, 0)], jj[(0, 1)], jj[(1, 1)]],
            [jr[0], jr[1]],
        )
    }

    fn dyn_normal(l: RssiLsq<'_>, at: P2) -> (f64, [f64; 3], [f64; 2]) {
        let p = RssiProblem {
            lsq: l,
            p: DVector::from_column_slice(&at),
        };
        let r = p.residuals().unwrap();
        let j = p.jacobian().unwrap();
        let jj = j.transpose() * &j;
        let jr = j.transpose() * &r;
        (
            r.norm_squared(),
            [jj[(0, 0)], jj[(0, 1)], jj[(1, 1)]],
            [jr[0], jr[1]],
        )
    }

    fn assert_close(a: (f64, [f64; 3], [f64; 2]), b: (f64, [f64; 3], [f64; 2]), what: &str) {
        let va = [a.0, a.1[0], a.1[1], a.1[2], a.2[0], a.2[1]];
        let vb = [b.0, b.1[0], b.1[1], b.1[2], b.2[0], b.2[1]];
        for (x, y) in va.iter().zip(&vb) {
            assert!(
                (x - y).abs() <= 1e-9 * (1.0 + x.abs().max(y.abs())),
                "{what}: {va:?} vs {vb:?}"
            );
        }
    }

    /// Points inside, outside the bounds (penalty active) and on a pose (distance floor).
    fn probe_points(fr: &[Frozen]) -> Vec<P2> {
        vec![
            [0.3, -1.2],
            [7.5, 9.0],
            [-18.0, 3.0],
            [4.0, 22.0],
            [fr[0].x, fr[0].y],
        ]
    }

    #[test]
    fn folding_the_radios_of_a_pose_keeps_norm_gradient_and_gauss_newton_matrix() {
        for seed in 0..5 {
            let fr = frozen(seed);
            let (mut full, mut folded) = (Vec::new(), Vec::new());
            assert_eq!(lsq_rows(&fr, false, &mut full), 0.0);
            let rest2 = lsq_rows(&fr, true, &mut folded);
            assert_eq!(full.len(), fr.len());
            assert!(folded.len() < full.len() && rest2 > 0.0);
            for at in probe_points(&fr) {
                assert_close(
                    dyn_normal(lsq(&full, 0.0), at),
                    dyn_normal(lsq(&folded, rest2.sqrt()), at),
                    "folded",
                );
            }
        }
    }

    #[test]
    fn the_compressed_two_parameter_problem_matches_the_full_one() {
        for seed in 0..5 {
            let fr = frozen(seed);
            let mut rows = Vec::new();
            let rest = lsq_rows(&fr, true, &mut rows).sqrt();
            for at in probe_points(&fr) {
                let xy = XyProblem {
                    lsq: lsq(&rows, rest),
                    p: Vector2::new(at[0], at[1]),
                };
                assert_close(
                    dyn_normal(lsq(&rows, rest), at),
                    xy_normal(&xy),
                    "compressed",
                );
            }
            // And the LM ends where it ends on the full problem.
            let lm = LevenbergMarquardt::new().with_ftol(1e-10).with_xtol(1e-10);
            let (a, _) = lm.minimize(XyProblem {
                lsq: lsq(&rows, rest),
                p: Vector2::new(1.0, 2.0),
            });
            let (b, _) = lm.minimize(RssiProblem {
                lsq: lsq(&rows, rest),
                p: DVector::from_column_slice(&[1.0, 2.0]),
            });
            let d = ((a.p[0] - b.p[0]).powi(2) + (a.p[1] - b.p[1]).powi(2)).sqrt();
            assert!(d < 1e-4, "seed {seed}: {:?} vs {:?}", a.p, b.p);
        }
    }

    #[test]
    fn chunked_cauchy_sum_matches_the_termwise_sum() {
        let c = 2.385;
        let mut r = ChaCha8Rng::seed_from_u64(7);
        let mut us: Vec<f64> = (0..1001).map(|_| r.random_range(-30.0..30.0)).collect();
        us.extend([0.0, 1e6, -1e150, 1e150, 3.0]);
        let mut sum = CauchySum::new(c);
        let mut direct = 0.0;
        for &u in &us {
            sum.add(u);
            direct += 0.5 * c * c * (1.0 + (u / c).powi(2)).ln();
        }
        let got = sum.total();
        assert!(got.is_finite());
        assert!((got - direct).abs() <= 1e-12 * direct, "{got} vs {direct}");
        assert_eq!(CauchySum::new(c).total(), 0.0);
    }

    #[test]
    fn wall_memo_merges_by_pose_and_forgets_the_oldest() {
        let m = WallMemo::default();
        let xy = [1.5, -2.0];
        assert!(m.take(1, xy).is_empty());
        m.put(1, xy, Vec::new(), vec![(1, 2), (5, 0)]);
        assert!(m.take(2, xy).is_empty(), "levels are kept apart");
        let known = m.take(1, xy);
        assert_eq!(known, vec![(1, 2), (5, 0)]);
        m.put(1, xy, known, vec![(0, 4), (3, 1), (7, 2)]);
        assert_eq!(m.take(1, xy), vec![(0, 4), (1, 2), (3, 1), (5, 0), (7, 2)]);
        assert!(m.take(1, xy).is_empty(), "taken means gone until put back");
        for i in 0..=WallMemo::CAPACITY {
            m.put(1, [i as f64, 0.0], Vec::new(), vec![(i, i)]);
        }
        assert!(m.take(1, [0.0, 0.0]).is_empty());
        assert_eq!(m.take(1, [1.0, 0.0]), vec![(1, 1)]);
    }

    #[test]
    fn radios_of_one_box_are_pooled_across_bands() {
        let (plan, geom) = demo_building(&[1], 6);
        let aps = place_aps(&plan, 4, 3, 2.0, 5);
        let s = simulate(
            &plan,
            &geom,
            &aps,
            &SignalModel::paper(),
            &SimOptions {
                poses: 300,
                ..SimOptions::default()
            },
        );
        let groups = group_bssids(&s, &[], &[], &GroupingOptions::default());
        assert_eq!(groups.len(), 4, "{groups:#?}");
        for g in &groups {
            assert_eq!(g.radios.len(), 3);
            assert_eq!(g.bssids.len(), 9);
        }
    }

    /// Three levels (3.2 m apart) with one 30 × 20 m room each, except that `small` levels
    /// only have a 6 × 6 m room in the far corner; a 15 dB floor loss.
    fn three_levels(small: &[i32]) -> (crate::geometry::SegmentGeometry, SignalModel) {
        let room = |l: i32| {
            if small.contains(&l) {
                vec![[24.0, 14.0], [30.0, 14.0], [30.0, 20.0], [24.0, 20.0]]
            } else {
                vec![[0.0, 0.0], [30.0, 0.0], [30.0, 20.0], [0.0, 20.0]]
            }
        };
        let geom = crate::geometry::SegmentGeometry::from_areas(
            (1..=3).map(|l| (l, room(l))).collect(),
            3.2,
        );
        let model = SignalModel::single(PathLoss {
            floor_db: 15.0,
            ..PathLoss::PAPER
        });
        (geom, model)
    }

    /// Readings at a grid of poses on `pose_level` from an AP at `ap` on `ap_level`, with a
    /// deterministic ±2 dB ripple so no fit is exact.
    fn heard_from(
        geom: &crate::geometry::SegmentGeometry,
        model: &SignalModel,
        ap: P2,
        ap_level: i32,
        pose_level: i32,
    ) -> Vec<Observation> {
        let mut obs = Vec::new();
        for i in 0..8 {
            for j in 0..5 {
                let xy = [2.0 + 3.5 * f64::from(i), 2.0 + 4.0 * f64::from(j)];
                let dz = geom.level_z(ap_level) - geom.level_z(pose_level);
                let d = ((xy[0] - ap[0]).powi(2) + (xy[1] - ap[1]).powi(2) + dz * dz).sqrt();
                let walls = if ap_level == pose_level {
                    geom.crossings(ap_level, ap, xy)
                } else {
                    0
                };
                let ripple = 2.0 * (1.7 * f64::from(i) + 2.3 * f64::from(j)).sin();
                obs.push(Observation {
                    xy,
                    level: pose_level,
                    rssi: model.default.rssi(d, walls, ap_level.abs_diff(pose_level)) + ripple,
                    band: None,
                    radio: 0,
                    pose: obs.len(),
                });
            }
        }
        obs
    }

    fn one_radio() -> ApGroup {
        let m: MacAddr = "02:00:00:00:00:01".parse().unwrap();
        ApGroup {
            bssids: vec![(m, None)],
            radios: vec![m],
        }
    }

    #[test]
    fn an_ap_heard_from_one_level_only_ties_the_levels_above_and_below() {
        let (geom, model) = three_levels(&[]);
        // On level 3, heard only from level 2: levels 1 and 3 explain the readings equally
        // (one floor, no walls counted), both better than level 2 itself.
        let obs = heard_from(&geom, &model, [12.0, 8.0], 3, 2);
        let e =
            estimate_robust(&one_radio(), &obs, &model, &geom, &RobustOptions::default()).unwrap();
        assert_eq!(e.level, 1, "the lower of the tied levels: {e:?}");
        assert_eq!(e.level_alternatives, vec![3]);
        assert!(
            ((e.xy[0] - 12.0).powi(2) + (e.xy[1] - 8.0).powi(2)).sqrt() < 2.0,
            "{e:?}"
        );
        // Deterministic: the same answer again, and from the observations in reverse order.
        let again =
            estimate_robust(&one_radio(), &obs, &model, &geom, &RobustOptions::default()).unwrap();
        assert_eq!(again, e);
        let mut rev = obs.clone();
        rev.reverse();
        let r =
            estimate_robust(&one_radio(), &rev, &model, &geom, &RobustOptions::default()).unwrap();
        assert_eq!((r.level, r.level_alternatives), (1, vec![3]));
    }

    /// The survey's poses for `obs` (level 2, hearing the AP) plus `silent` level-1 poses on
    /// a grid around `at` that did not hear it.
    fn survey_poses(obs: &[Observation], at: P2, silent: usize) -> Vec<Pose> {
        let pose = |xy: P2, level: i32| Pose {
            id: 0,
            xy,
            level,
            yaw: None,
            time_start_ns: None,
            learn: false,
            readings: Vec::new(),
        };
        let mut v: Vec<Pose> = obs.iter().map(|o| pose(o.xy, o.level)).collect();
        for k in 0..silent {
            let (i, j) = (k % 3, k / 3);
            v.push(pose(
                [at[0] - 3.0 + 3.0 * i as f64, at[1] - 3.0 + 3.0 * j as f64],
                1,
            ));
        }
        v
    }

    #[test]
    fn silent_poses_on_a_tied_level_send_the_ap_to_the_other() {
        let (geom, model) = three_levels(&[]);
        let obs = heard_from(&geom, &model, [12.0, 8.0], 3, 2);
        let opts = RobustOptions::default();
        // Level 1 was surveyed around the AP and never heard it: level 3 is the consistent one.
        let with = survey_poses(&obs, [12.0, 8.0], 6);
        let e = estimate_robust_in(&one_radio(), &obs, &with, &model, &geom, &opts).unwrap();
        assert_eq!(
            (e.level, e.level_alternatives.clone()),
            (3, vec![1]),
            "{e:?}"
        );
        // Silent poses far from the AP (beyond SILENT_RADIUS_M) say nothing: lower level.
        let far = survey_poses(&obs, [12.0 + 3.0 * SILENT_RADIUS_M, 8.0], 6);
        let e = estimate_robust_in(&one_radio(), &obs, &far, &model, &geom, &opts).unwrap();
        assert_eq!((e.level, e.level_alternatives), (1, vec![3]));
        // The poses that heard it are not silent: without extra poses the lower level wins.
        let heard_only = survey_poses(&obs, [12.0, 8.0], 0);
        let e = estimate_robust_in(&one_radio(), &obs, &heard_only, &model, &geom, &opts).unwrap();
        assert_eq!((e.level, e.level_alternatives), (1, vec![3]));
    }

    #[test]
    fn a_level_whose_floor_plan_misses_the_ap_breaks_the_tie_without_alternatives() {
        // Level 1's only room is far from the AP, so the indoor solution on level 3 wins
        // outright although it is the upper level.
        let (geom, model) = three_levels(&[1]);
        let obs = heard_from(&geom, &model, [8.0, 6.0], 3, 2);
        let e =
            estimate_robust(&one_radio(), &obs, &model, &geom, &RobustOptions::default()).unwrap();
        assert_eq!(
            (e.level, e.level_alternatives.clone()),
            (3, vec![]),
            "{e:?}"
        );
    }

    #[test]
    fn an_ap_on_the_surveyed_level_has_no_alternative() {
        let (geom, model) = three_levels(&[]);
        let obs = heard_from(&geom, &model, [12.0, 8.0], 2, 2);
        let e =
            estimate_robust(&one_radio(), &obs, &model, &geom, &RobustOptions::default()).unwrap();
        assert_eq!(e.level, 2, "{e:?}");
        assert!(e.level_alternatives.is_empty(), "{e:?}");
    }

    fn solved(cost: f64, indoors: bool) -> Solved {
        Solved {
            xy: [0.0, 0.0],
            offsets: Vec::new(),
            cost,
            cov: None,
            indoors,
        }
    }

    #[test]
    fn level_choice_prefers_the_level_heard_from_then_the_lower_one() {
        let obs = |levels: &[i32]| -> Vec<Observation> {
            levels
                .iter()
                .enumerate()
                .map(|(pose, &level)| Observation {
                    xy: [0.0, 0.0],
                    level,
                    rssi: -60.0,
                    band: None,
                    radio: 0,
                    pose,
                })
                .collect()
        };
        let c = 100.0;
        let within = c * (1.0 + 0.5 * LEVEL_TIE_REL);
        let beyond = c * (1.0 + 10.0 * LEVEL_TIE_REL);
        // Level 3 is heard from at 2 poses, level 1 at one: 3 wins the three-way tie.
        let (l, _, alt) = choose_level(
            vec![
                (1, solved(c, true)),
                (2, solved(within, true)),
                (3, solved(within, true)),
            ],
            &obs(&[3, 1, 3]),
            &[],
        )
        .unwrap();
        assert_eq!((l, alt), (3, vec![1, 2]));
        // Equal evidence: the lower level; the cheapest level need not be the one chosen.
        let (l, _, alt) = choose_level(
            vec![(4, solved(c, true)), (2, solved(within, true))],
            &obs(&[3]),
            &[],
        )
        .unwrap();
        assert_eq!((l, alt), (2, vec![4]));
        // Beyond the tolerance there is no tie.
        let (l, _, alt) = choose_level(
            vec![(2, solved(beyond, true)), (4, solved(c, true))],
            &obs(&[2, 2]),
            &[],
        )
        .unwrap();
        assert_eq!((l, alt), (4, vec![]));
        // An outdoor solution never ties with an indoor one of the same cost.
        let (l, _, alt) = choose_level(
            vec![(1, solved(c, false)), (3, solved(c, true))],
            &obs(&[1]),
            &[],
        )
        .unwrap();
        assert_eq!((l, alt), (3, vec![]));
        assert!(choose_level(Vec::new(), &obs(&[1]), &[]).is_none());
    }
}
