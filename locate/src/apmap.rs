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
//!   level, on a subsample; then the best two levels on up to 900 observations), the AP kept on
//!   a level and inside the building (bounds penalty, indoor solutions preferred), and a
//!   covariance of the position from the weighted Jacobian.
//!
//! BSSIDs are pooled into physical APs by [`group_bssids`]: one radio (same
//! [`MacAddr::radio_key`]), radios of one box across bands (same first five octets and strongly
//! correlated RSSI over common poses), and groups a map declares (an AP node with many BSSIDs).

use std::collections::{BTreeMap, HashMap};

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use osmag::{Band, MacAddr};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, P2, link};
use crate::model::{MIN_DISTANCE_M, SignalModel};
use crate::survey::Survey;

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
    for p in &survey.poses {
        for r in &p.readings {
            if exclude.contains(&r.bssid) {
                continue;
            }
            let i = *index.entry(r.bssid).or_insert_with(|| {
                macs.push(r.bssid);
                bands.push(BTreeMap::new());
                macs.len() - 1
            });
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
        let mut acc: BTreeMap<usize, (f64, u32)> = BTreeMap::new();
        for (pi, p) in survey.poses.iter().enumerate() {
            acc.clear();
            for r in &p.readings {
                if let Some(&i) = index.get(&r.bssid) {
                    let e = acc.entry(radio_of[i]).or_insert((0.0, 0));
                    e.0 += r.rssi_dbm;
                    e.1 += 1;
                }
            }
            for (&ri, &(sum, n)) in &acc {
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
    let mut radio_of: HashMap<MacAddr, (usize, usize)> = HashMap::new();
    for (gi, g) in groups.iter().enumerate() {
        for (m, _) in &g.bssids {
            if let Some(ri) = g.radios.iter().position(|k| *k == m.radio_key()) {
                radio_of.insert(*m, (gi, ri));
            }
        }
    }
    let mut out: Vec<Vec<Observation>> = vec![Vec::new(); groups.len()];
    let mut acc: BTreeMap<(usize, usize), (f64, u32, Option<Band>)> = BTreeMap::new();
    for (pi, p) in survey.poses.iter().enumerate() {
        acc.clear();
        for r in &p.readings {
            if let Some(&(gi, ri)) = radio_of.get(&r.bssid) {
                let e = acc.entry((gi, ri)).or_insert((0.0, 0, r.band()));
                e.0 += r.rssi_dbm;
                e.1 += 1;
            }
        }
        for (&(gi, ri), &(sum, n, band)) in &acc {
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

/// RSSI-domain least squares with frozen walls and IRLS weights; params [x, y, o_1..o_R].
struct RssiProblem<'a> {
    obs: &'a [Frozen],
    radios: usize,
    /// 1/σ_o for the offset prior (0 disables offsets' prior residuals and offsets).
    inv_prior: f64,
    fit_offsets: bool,
    /// Level bounds for the containment penalty.
    lo: P2,
    hi: P2,
    p: DVector<f64>,
}

const LN10: f64 = std::f64::consts::LN_10;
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

impl RssiProblem<'_> {
    fn nparams(&self) -> usize {
        if self.fit_offsets { 2 + self.radios } else { 2 }
    }
    fn rows(&self) -> usize {
        self.obs.len() + if self.fit_offsets { self.radios } else { 0 } + 2
    }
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
        let (x, y) = (self.p[0], self.p[1]);
        let mut r = DVector::zeros(self.rows());
        for (i, o) in self.obs.iter().enumerate() {
            let d2 = (x - o.x).powi(2) + (y - o.y).powi(2) + o.dz2;
            let d = d2.sqrt().max(MIN_DISTANCE_M);
            let off = if self.fit_offsets {
                self.p[2 + o.radio]
            } else {
                0.0
            };
            r[i] = o.sw * (o.target + 10.0 * o.n * d.log10() - off);
        }
        let mut k = self.obs.len();
        if self.fit_offsets {
            for j in 0..self.radios {
                r[k] = self.p[2 + j] * self.inv_prior;
                k += 1;
            }
        }
        r[k] = BOUNDS_PENALTY * ((self.lo[0] - x).max(0.0) + (x - self.hi[0]).max(0.0));
        r[k + 1] = BOUNDS_PENALTY * ((self.lo[1] - y).max(0.0) + (y - self.hi[1]).max(0.0));
        Some(r)
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let (x, y) = (self.p[0], self.p[1]);
        let mut j = DMatrix::zeros(self.rows(), self.nparams());
        for (i, o) in self.obs.iter().enumerate() {
            let d2 = (x - o.x).powi(2) + (y - o.y).powi(2) + o.dz2;
            if d2.sqrt() > MIN_DISTANCE_M {
                let g = o.sw * 10.0 * o.n / LN10 / d2;
                j[(i, 0)] = g * (x - o.x);
                j[(i, 1)] = g * (y - o.y);
            }
            if self.fit_offsets {
                j[(i, 2 + o.radio)] = -o.sw;
            }
        }
        let mut k = self.obs.len();
        if self.fit_offsets {
            for jj in 0..self.radios {
                j[(k, 2 + jj)] = self.inv_prior;
                k += 1;
            }
        }
        j[(k, 0)] = if x < self.lo[0] {
            -BOUNDS_PENALTY
        } else if x > self.hi[0] {
            BOUNDS_PENALTY
        } else {
            0.0
        };
        j[(k + 1, 1)] = if y < self.lo[1] {
            -BOUNDS_PENALTY
        } else if y > self.hi[1] {
            BOUNDS_PENALTY
        } else {
            0.0
        };
        Some(j)
    }
}

struct Solved {
    xy: P2,
    offsets: Vec<f64>,
    cost: f64,
    cov: Option<[f64; 3]>,
    indoors: bool,
}

fn cauchy_rho(r: f64, c: f64) -> f64 {
    0.5 * c * c * (1.0 + (r / c).powi(2)).ln()
}

struct RobustCtx<'a, G: ?Sized> {
    obs: &'a [Observation],
    model: &'a SignalModel,
    geom: &'a G,
    level: i32,
    radios: usize,
    opts: &'a RobustOptions,
    lo: P2,
    hi: P2,
}

impl<G: Geometry + ?Sized> RobustCtx<'_, G> {
    fn sigma(&self, band: Option<Band>) -> f64 {
        self.model
            .for_band(band)
            .sigma_db
            .max(self.opts.min_sigma_db)
    }

    /// Residuals (dB) with walls at `xy`, returned with the frozen per-observation constants.
    fn freeze(&self, xy: P2, offsets: &[f64], weights_from: bool) -> (Vec<Frozen>, Vec<f64>) {
        let z_ap = self.geom.level_z(self.level);
        let mut fr = Vec::with_capacity(self.obs.len());
        let mut res = Vec::with_capacity(self.obs.len());
        // Observations come grouped by pose; the radios of one pose share one link.
        let mut cached: Option<(usize, crate::geometry::Link)> = None;
        for o in self.obs {
            let pl = self.model.for_band(o.band);
            let l = match cached {
                Some((p, l)) if p == o.pose => l,
                _ => {
                    let l = link(self.geom, xy, self.level, o.xy, o.level);
                    cached = Some((o.pose, l));
                    l
                }
            };
            let base = pl.rssi0
                - pl.effective_walls(l.walls) * pl.wall_db
                - f64::from(l.floors) * pl.floor_db;
            let off = offsets.get(o.radio).copied().unwrap_or(0.0);
            let pred = base + off - 10.0 * pl.n * l.d.max(MIN_DISTANCE_M).log10();
            let r = o.rssi - pred;
            let sigma = self.sigma(o.band);
            let c = self.opts.cauchy_c * sigma;
            let w = if weights_from {
                1.0 / (1.0 + (r / c).powi(2))
            } else {
                1.0
            };
            res.push(r);
            fr.push(Frozen {
                x: o.xy[0],
                y: o.xy[1],
                dz2: (z_ap - self.geom.level_z(o.level)).powi(2),
                target: o.rssi - base,
                n: pl.n,
                sw: w.sqrt() / sigma,
                radio: o.radio,
            });
        }
        (fr, res)
    }

    fn cost(&self, xy: P2, offsets: &[f64]) -> f64 {
        let (_, res) = self.freeze(xy, offsets, false);
        let mut c = 0.0;
        for (o, r) in self.obs.iter().zip(&res) {
            let s = self.sigma(o.band);
            c += cauchy_rho(r / s, self.opts.cauchy_c);
        }
        if self.opts.fit_offsets {
            for o in offsets {
                c += 0.5 * (o / self.opts.offset_prior_db).powi(2);
            }
        }
        c
    }

    fn solve_from(&self, start: P2, outer: usize) -> Option<Solved> {
        let mut xy = start;
        let mut offsets = vec![0.0; self.radios];
        let mut last: Option<(Vec<Frozen>, DVector<f64>)> = None;
        for it in 0..outer.max(1) {
            let (fr, _) = self.freeze(xy, &offsets, it > 0);
            let mut p0 = vec![xy[0], xy[1]];
            if self.opts.fit_offsets {
                p0.extend_from_slice(&offsets);
            }
            let problem = RssiProblem {
                obs: &fr,
                radios: self.radios,
                inv_prior: 1.0 / self.opts.offset_prior_db,
                fit_offsets: self.opts.fit_offsets,
                lo: self.lo,
                hi: self.hi,
                p: DVector::from_vec(p0),
            };
            // Relative tolerances of 1e-6 are far below the metre-scale answer we need.
            let (res, _report) = LevenbergMarquardt::new()
                .with_ftol(1e-6)
                .with_xtol(1e-6)
                .with_patience(50)
                .minimize(problem);
            let p = res.p.clone();
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
            let moved = ((p[0] - xy[0]).powi(2) + (p[1] - xy[1]).powi(2)).sqrt();
            xy = [p[0], p[1]];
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
        let cov = last.and_then(|(fr, p)| self.covariance(&fr, p));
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
        let problem = RssiProblem {
            obs: fr,
            radios: self.radios,
            inv_prior: 1.0 / self.opts.offset_prior_db,
            fit_offsets: self.opts.fit_offsets,
            lo: self.lo,
            hi: self.hi,
            p,
        };
        let j = problem.jacobian()?;
        let r = problem.residuals()?;
        let m = fr.len();
        let np = problem.nparams();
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
        let (_, res) = self.freeze(xy, &[], false);
        let mut sum = vec![0.0; self.radios];
        let mut cnt = vec![0usize; self.radios];
        for (o, r) in self.obs.iter().zip(&res) {
            sum[o.radio] += r;
            cnt[o.radio] += 1;
        }
        let mut c = 0.0;
        for (o, r) in self.obs.iter().zip(&res) {
            let m = sum[o.radio] / cnt[o.radio].max(1) as f64;
            c += cauchy_rho((r - m) / self.sigma(o.band), self.opts.cauchy_c);
        }
        c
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
        let z_ap = self.geom.level_z(self.level);
        // Free-space prediction without walls; offset profiled out as the mean residual.
        let pre: Vec<(f64, f64, f64, f64, f64, f64)> = self
            .obs
            .iter()
            .map(|o| {
                let pl = self.model.for_band(o.band);
                let floors = o.level.abs_diff(self.level);
                let base = pl.rssi0 - f64::from(floors) * pl.floor_db;
                (
                    o.xy[0],
                    o.xy[1],
                    (z_ap - self.geom.level_z(o.level)).powi(2),
                    o.rssi - base,
                    pl.n,
                    self.sigma(o.band),
                )
            })
            .collect();
        let mut cells: Vec<(f64, P2)> = Vec::new();
        let nx = ((hi[0] - lo[0]) / step).ceil() as usize + 1;
        let ny = ((hi[1] - lo[1]) / step).ceil() as usize + 1;
        let mut r = vec![0.0; pre.len()];
        for ix in 0..nx {
            for iy in 0..ny {
                let c = [lo[0] + ix as f64 * step, lo[1] + iy as f64 * step];
                if !self.geom.is_indoors(self.level, c) {
                    continue;
                }
                let mut mean = 0.0;
                for (k, &(x, y, dz2, t, n, _)) in pre.iter().enumerate() {
                    let d = ((c[0] - x).powi(2) + (c[1] - y).powi(2) + dz2)
                        .sqrt()
                        .max(MIN_DISTANCE_M);
                    r[k] = t + 10.0 * n * d.log10();
                    mean += r[k];
                }
                mean /= pre.len() as f64;
                // Walls only make readings weaker: a one-sided shift to the upper residuals.
                let mut cost = 0.0;
                for (k, &(.., s)) in pre.iter().enumerate() {
                    cost += cauchy_rho((r[k] - mean) / s, self.opts.cauchy_c);
                }
                cells.push((cost, c));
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
    obs: &'a [Observation],
    model: &'a SignalModel,
    geom: &'a G,
    level: i32,
    radios: usize,
    opts: &'a RobustOptions,
) -> Option<RobustCtx<'a, G>> {
    let (lo, hi) = geom.bounds(level)?;
    Some(RobustCtx {
        obs,
        model,
        geom,
        level,
        radios,
        opts,
        lo,
        hi,
    })
}

/// Our estimator for one AP (see the module docs).
pub fn estimate_robust<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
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
    let ctx_for = |level: i32, o| make_ctx(o, model, geom, level, radios, opts);
    // The structure search (level, basin) runs without power offsets: an offset can trade
    // against a floor's or a few walls' loss and lure the search to the wrong level.
    let coarse_opts = RobustOptions {
        fit_offsets: false,
        ..*opts
    };
    // The subsample is the same for every level, so coarse costs compare across levels.
    let mut coarse_by_level: Vec<(i32, Solved)> = Vec::new();
    for level in cands {
        let Some(ctx) = make_ctx(&sub, model, geom, level, radios, &coarse_opts) else {
            continue;
        };
        let mut coarse: Option<Solved> = None;
        for s in ctx.starts() {
            let Some(sol) = ctx.solve_from(s, 3) else {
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
    coarse_by_level.truncate(FINE_LEVELS);
    // Fine: up to FINE_OBS observations (an even subsample) from each surviving level's
    // coarse winner; levels compete on the full robust cost.
    let fine_obs = subsample_by_pose(obs, FINE_OBS);
    let mut best: Option<(i32, Solved)> = None;
    for (level, coarse) in coarse_by_level {
        let Some(full) = ctx_for(level, &fine_obs) else {
            continue;
        };
        let Some(fine) = full.solve_from(coarse.xy, opts.outer_iterations) else {
            continue;
        };
        if best
            .as_ref()
            .is_none_or(|(_, b)| (fine.indoors, -fine.cost) > (b.indoors, -b.cost))
        {
            best = Some((level, fine));
        }
    }
    let (level, sol) = best.ok_or(SkipReason::NoSolution)?;
    let residual_db = rms_residual(obs, model, geom, sol.xy, level, &sol.offsets);
    Ok(ApEstimate {
        group: group.clone(),
        xy: sol.xy,
        z: geom.level_z(level),
        level,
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
    estimate_observed(group, &observations(survey, group), model, geom, opts)
}

/// Places one group from its observations (see [`observations_all`]).
pub fn estimate_observed<G: Geometry + ?Sized>(
    group: &ApGroup,
    obs: &[Observation],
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
        Method::Robust => estimate_robust(group, obs, model, geom, &opts.robust),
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
        match estimate_observed(&g, &obs, model, geom, opts) {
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
}
