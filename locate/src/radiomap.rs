//! Our online method: a radio map over the walkable area of every level, scored robustly.
//!
//! For each map AP and each walkable grid cell (all levels) the map stores the expected RSSI:
//! the path-loss model (walls capped, floors attenuating) with parameters and per-AP offsets
//! fitted on the survey, plus a survey-driven correction — a kernel-smoothed residual that
//! shrinks to zero away from survey poses (the mean of a GP whose prior mean is the model).
//! A window is scored against every cell with a bounded (Geman–McClure) loss, so one AP that
//! is far off (a reflection, a moved AP) cannot drag the fix; the posterior over cells gives
//! the floor (its mass per level), the position (posterior mean near the mode) and the
//! covariance. Nothing of the test data is used: calibration reads the survey only.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, P2, link};
use crate::localize::{ApIndex, ApObs, ApUsed, BandFilter, Fix, NoFix, check_usable};
use crate::model::PathLoss;
use crate::site::SiteIndex;
use crate::survey::Survey;
use crate::window::{RawReading, Window, WindowOptions};

/// Tuning of the radio map and its scoring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RadioMapOptions {
    /// Grid spacing, m.
    pub cell_m: f64,
    /// Cells farther than this from an AP get no prediction (the AP is not expected there).
    pub max_range_m: f64,
    /// Kernel length of the survey correction, m.
    pub kernel_m: f64,
    /// Prior weight of the model mean in the correction (pseudo-observations at residual 0).
    pub prior_weight: f64,
    /// Shrinkage of per-AP offsets toward 0 (pseudo-pairs at residual 0).
    pub offset_shrink: f64,
    /// Walls counted per link at most (1 = "blocked link" model).
    pub max_walls: Option<u32>,
    /// Scale of the bounded loss, in units of σ.
    pub loss_scale: f64,
    /// Likelihood tempering (readings of one window are correlated, not independent).
    pub temper: f64,
    /// Radius around the posterior mode that the position mean is taken over, m.
    pub mean_radius_m: f64,
    /// Whether the survey correction is used (off = pure calibrated model).
    pub survey_correction: bool,
    /// Penalise cells where an AP that was not heard is predicted stronger than this (dBm).
    pub miss_threshold_dbm: Option<f64>,
    /// Band the method listens to.
    pub band: BandFilter,
    /// Minimum distinct APs for a fix.
    pub min_aps: u32,
    /// Model used when the survey is too small to fit one: normally the model `map-aps` stored
    /// in the AP map (`locate::model::stored_model`); `None` = a generic indoor model.
    #[serde(default)]
    pub fallback_model: Option<PathLoss>,
}

/// Defaults chosen by 10-fold blocked cross-validation on the survey (`wifiloc eval --cv 10`),
/// never on test points.
impl Default for RadioMapOptions {
    fn default() -> Self {
        RadioMapOptions {
            cell_m: 1.0,
            max_range_m: 250.0,
            kernel_m: 2.5,
            prior_weight: 1.0,
            offset_shrink: 10.0,
            max_walls: None,
            loss_scale: 4.0,
            temper: 0.5,
            mean_radius_m: 10.0,
            survey_correction: true,
            miss_threshold_dbm: None,
            band: BandFilter::G5,
            min_aps: 3,
            fallback_model: None,
        }
    }
}

/// What the survey taught: the model, per-AP offsets, and how much data backed them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Path-loss parameters (σ = robust spread of the residuals after offsets).
    pub model: PathLoss,
    /// Per-AP offset added to the model, dB (index = AP index).
    pub offsets: Vec<f64>,
    /// (AP, pose) pairs the fit used.
    pub pairs: usize,
}

#[derive(Debug, Clone, Copy)]
struct Pair {
    ap: usize,
    y: f64,
    log_d: f64,
    walls: f64,
    floors: f64,
}

/// Turns a survey pose into a window (readings are already window averages).
pub fn pose_window(readings: &[crate::survey::Reading], opts: &WindowOptions) -> Window {
    Window::from_readings(
        readings.iter().map(|r| RawReading {
            bssid: r.bssid,
            freq_mhz: r.freq_mhz,
            rssi_dbm: r.rssi_dbm,
            age_ms: 0,
        }),
        opts,
    )
}

fn huber_weights(res: &[f64], k: f64, out: &mut Vec<f64>) {
    out.clear();
    out.extend(res.iter().map(|r| {
        let a = r.abs();
        if a <= k { 1.0 } else { k / a }
    }));
}

fn mad_sigma(res: &[f64]) -> f64 {
    if res.is_empty() {
        return 6.0;
    }
    let mut a: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    a.sort_by(f64::total_cmp);
    (1.4826 * a[a.len() / 2]).max(1.0)
}

/// Robust fit of RSSI0, n, wall and floor attenuation and per-AP offsets on the survey
/// (Huber IRLS; the model is linear in its parameters once the geometry is fixed).
pub fn calibrate<G: Geometry + ?Sized>(
    g: &G,
    index: &ApIndex,
    survey: &Survey,
    opts: &RadioMapOptions,
) -> (Calibration, Vec<(usize, usize, f64)>) {
    let aps = index.aps();
    let wopts = WindowOptions::default();
    let mut pairs = Vec::new();
    let mut obs: Vec<ApObs> = Vec::new();
    let mut raw = Vec::new();
    for (pi, pose) in survey.poses.iter().enumerate() {
        let w = pose_window(&pose.readings, &wopts);
        index.observe(&w, opts.band, &mut obs);
        for o in &obs {
            let ap = &aps[o.ap];
            let l = link(g, ap.xy, ap.level, pose.xy, pose.level);
            let walls = match opts.max_walls {
                Some(c) => l.walls.min(c as usize),
                None => l.walls,
            };
            pairs.push(Pair {
                ap: o.ap,
                y: o.rssi_dbm,
                log_d: 10.0 * l.d.max(crate::model::MIN_DISTANCE_M).log10(),
                walls: walls as f64,
                floors: f64::from(l.floors),
            });
            raw.push((o.ap, pi, o.rssi_dbm));
        }
    }
    let mut theta = [-40.0, 2.0, 5.0, 15.0];
    let mut offsets = vec![0.0; aps.len()];
    let has_floor = pairs.iter().any(|p| p.floors > 0.0);
    let has_wall = pairs.iter().any(|p| p.walls > 0.0);
    let mut res = vec![0.0; pairs.len()];
    let mut wts = Vec::new();
    let predict = |t: &[f64; 4], p: &Pair| t[0] - t[1] * p.log_d - t[2] * p.walls - t[3] * p.floors;
    for _round in 0..8 {
        // Globals given offsets: weighted linear least squares.
        for (r, p) in res.iter_mut().zip(&pairs) {
            *r = p.y - offsets[p.ap] - predict(&theta, p);
        }
        let k = 1.345 * mad_sigma(&res);
        huber_weights(&res, k, &mut wts);
        if pairs.len() >= 4 {
            let mut a = DMatrix::<f64>::zeros(4, 4);
            let mut b = DVector::<f64>::zeros(4);
            for (p, &w) in pairs.iter().zip(&wts) {
                let x = [1.0, -p.log_d, -p.walls, -p.floors];
                let y = p.y - offsets[p.ap];
                for i in 0..4 {
                    b[i] += w * x[i] * y;
                    for j in 0..4 {
                        a[(i, j)] += w * x[i] * x[j];
                    }
                }
            }
            // Tiny ridge keeps unidentifiable terms (no walls / no floors seen) at their prior.
            let prior = [-40.0, 2.0, 5.0, 15.0];
            let ridge = [
                1e-6,
                1e-6,
                if has_wall { 1e-6 } else { 1.0 },
                if has_floor { 1e-6 } else { 1.0 },
            ];
            for i in 0..4 {
                a[(i, i)] += ridge[i];
                b[i] += ridge[i] * prior[i];
            }
            if let Some(sol) = a.lu().solve(&b) {
                theta = [sol[0], sol[1], sol[2], sol[3]];
            }
        }
        // Offsets given globals: shrunk weighted mean residual per AP.
        let mut sum = vec![0.0; aps.len()];
        let mut cnt = vec![0.0; aps.len()];
        for (p, &w) in pairs.iter().zip(&wts) {
            sum[p.ap] += w * (p.y - predict(&theta, p));
            cnt[p.ap] += w;
        }
        for a in 0..aps.len() {
            offsets[a] = sum[a] / (cnt[a] + opts.offset_shrink);
        }
    }
    for (r, p) in res.iter_mut().zip(&pairs) {
        *r = p.y - offsets[p.ap] - predict(&theta, p);
    }
    let sigma = mad_sigma(&res);
    (
        Calibration {
            model: PathLoss {
                rssi0: theta[0],
                n: theta[1],
                wall_db: theta[2],
                floor_db: theta[3],
                max_walls: opts.max_walls,
                sigma_db: sigma,
            },
            offsets,
            pairs: pairs.len(),
        },
        raw,
    )
}

#[derive(Debug, Clone)]
struct LevelGrid {
    level: i32,
    origin: P2,
    nx: usize,
    ny: usize,
    /// Dense grid → cell id (u32::MAX = not walkable).
    id: Vec<u32>,
}

/// The radio map: walkable cells of all levels and each AP's expected RSSI there.
#[derive(Clone)]
pub struct RadioMap {
    opts: RadioMapOptions,
    calib: Calibration,
    grids: Vec<LevelGrid>,
    // Shared so a clone (one per Localizer) costs a reference count, not megabytes.
    cell_xy: Arc<Vec<P2>>,
    cell_level: Arc<Vec<i32>>,
    /// AP-major expected RSSI, dBm; NaN = out of range.
    mean: Arc<Vec<f32>>,
    n_aps: usize,
}

impl std::fmt::Debug for RadioMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RadioMap")
            .field("cells", &self.cell_xy.len())
            .field("aps", &self.n_aps)
            .field("calibration", &self.calib.model)
            .field("opts", &self.opts)
            .finish()
    }
}

impl RadioMap {
    /// Builds the map: calibrates on `survey` (may be empty: then a generic model), predicts
    /// every AP at every walkable cell, and adds the survey correction.
    pub fn build(
        site: &SiteIndex,
        index: &ApIndex,
        survey: &Survey,
        opts: RadioMapOptions,
    ) -> RadioMap {
        let (mut calib, raw) = calibrate(site, index, survey, &opts);
        if calib.pairs < 20 {
            // Too little survey to trust a fit: the model the offline phase stored in the map,
            // else a generic indoor model (the refit reported for the ShanghaiTech building:
            // RSSI0 ≈ −38 dBm, n ≈ 1.9, one blocked link ≈ 11 dB, floor ≈ 25 dB).
            calib.model = opts.fallback_model.unwrap_or(PathLoss {
                rssi0: -38.0,
                n: 1.9,
                wall_db: 11.0,
                floor_db: 25.0,
                max_walls: Some(1),
                sigma_db: 6.0,
            });
            calib.offsets = vec![0.0; index.aps().len()];
        }
        let h = opts.cell_m;
        let mut grids = Vec::new();
        let mut cell_xy = Vec::new();
        let mut cell_level = Vec::new();
        for level in site.levels() {
            let Some((lo, hi)) = site.bounds(level) else {
                continue;
            };
            let origin = [lo[0], lo[1]];
            let nx = ((hi[0] - lo[0]) / h).ceil() as usize + 1;
            let ny = ((hi[1] - lo[1]) / h).ceil() as usize + 1;
            let mut id = vec![u32::MAX; nx * ny];
            for iy in 0..ny {
                for ix in 0..nx {
                    let p = [
                        origin[0] + (ix as f64 + 0.5) * h,
                        origin[1] + (iy as f64 + 0.5) * h,
                    ];
                    if site.is_indoors(level, p) {
                        id[iy * nx + ix] = cell_xy.len() as u32;
                        cell_xy.push(p);
                        cell_level.push(level);
                    }
                }
            }
            grids.push(LevelGrid {
                level,
                origin,
                nx,
                ny,
                id,
            });
        }
        let n_cells = cell_xy.len();
        let aps = index.aps();
        let n_aps = aps.len();
        let mut mean = vec![f32::NAN; n_aps * n_cells];
        let m = &calib.model;
        for (a, ap) in aps.iter().enumerate() {
            for c in 0..n_cells {
                let p = cell_xy[c];
                let dx = p[0] - ap.xy[0];
                let dy = p[1] - ap.xy[1];
                if dx * dx + dy * dy > opts.max_range_m * opts.max_range_m {
                    continue;
                }
                let l = link(site, ap.xy, ap.level, p, cell_level[c]);
                mean[a * n_cells + c] = (m.rssi(l.d, l.walls, l.floors) + calib.offsets[a]) as f32;
            }
        }
        let mut map = RadioMap {
            opts,
            calib,
            grids,
            cell_xy: Arc::new(cell_xy),
            cell_level: Arc::new(cell_level),
            mean: Arc::new(mean),
            n_aps,
        };
        if opts.survey_correction {
            map.add_survey_correction(site, index, survey, &raw);
        }
        map
    }

    fn add_survey_correction(
        &mut self,
        site: &SiteIndex,
        index: &ApIndex,
        survey: &Survey,
        raw: &[(usize, usize, f64)],
    ) {
        let n_cells = self.cell_xy.len();
        let ell = self.opts.kernel_m;
        let reach = (3.0 * ell / self.opts.cell_m).ceil() as i64;
        let mut num = vec![0.0f64; n_cells];
        let mut den = vec![0.0f64; n_cells];
        let aps = self.n_aps;
        let mut by_ap: Vec<Vec<(usize, f64)>> = vec![Vec::new(); aps];
        for &(a, pi, y) in raw {
            by_ap[a].push((pi, y));
        }
        for (a, list) in by_ap.iter().enumerate() {
            if list.is_empty() {
                continue;
            }
            num.iter_mut().for_each(|v| *v = 0.0);
            den.iter_mut().for_each(|v| *v = 0.0);
            for &(pi, y) in list {
                let pose = &survey.poses[pi];
                let Some(g) = self.grids.iter().find(|g| g.level == pose.level) else {
                    continue;
                };
                // The model (with offset) at the pose itself, not at the nearest cell centre.
                let e = y - self.model_at(site, index, a, pose.xy, pose.level);
                let cx = ((pose.xy[0] - g.origin[0]) / self.opts.cell_m).floor() as i64;
                let cy = ((pose.xy[1] - g.origin[1]) / self.opts.cell_m).floor() as i64;
                for iy in (cy - reach).max(0)..=(cy + reach).min(g.ny as i64 - 1) {
                    for ix in (cx - reach).max(0)..=(cx + reach).min(g.nx as i64 - 1) {
                        let id = g.id[iy as usize * g.nx + ix as usize];
                        if id == u32::MAX {
                            continue;
                        }
                        let p = self.cell_xy[id as usize];
                        let d2 = (p[0] - pose.xy[0]).powi(2) + (p[1] - pose.xy[1]).powi(2);
                        let k = (-0.5 * d2 / (ell * ell)).exp();
                        num[id as usize] += k * e;
                        den[id as usize] += k;
                    }
                }
            }
            let row = &mut Arc::make_mut(&mut self.mean)[a * n_cells..(a + 1) * n_cells];
            for c in 0..n_cells {
                if den[c] > 0.0 && row[c].is_finite() {
                    row[c] += (num[c] / (den[c] + self.opts.prior_weight)) as f32;
                }
            }
        }
    }

    /// The calibrated model (with the AP's offset) at an exact position.
    fn model_at(&self, site: &SiteIndex, index: &ApIndex, a: usize, p: P2, level: i32) -> f64 {
        let ap = &index.aps()[a];
        let l = link(site, ap.xy, ap.level, p, level);
        self.calib.model.rssi(l.d, l.walls, l.floors) + self.calib.offsets[a]
    }

    /// The calibration the map was built with.
    pub fn calibration(&self) -> &Calibration {
        &self.calib
    }

    /// The options the map was built with.
    pub fn options(&self) -> &RadioMapOptions {
        &self.opts
    }

    /// Number of walkable cells over all levels.
    pub fn cell_count(&self) -> usize {
        self.cell_xy.len()
    }

    /// Our method on one window.
    pub fn solve(&self, site: &SiteIndex, index: &ApIndex, w: &Window) -> Result<Fix, NoFix> {
        let mut obs = Vec::new();
        let counts = index.observe(w, self.opts.band, &mut obs);
        check_usable(counts, self.opts.min_aps)?;
        let n_cells = self.cell_xy.len();
        let sigma = self.calib.model.sigma_db.max(1.0);
        let c2 = self.opts.loss_scale * self.opts.loss_scale;
        let far = (30.0 / sigma).powi(2);
        let far_cost = (far / (1.0 + far / c2)) as f32;
        let inv_s = (1.0 / sigma) as f32;
        let c2f = c2 as f32;
        let mut cost = vec![0.0f32; n_cells];
        for o in &obs {
            let row = &self.mean[o.ap * n_cells..(o.ap + 1) * n_cells];
            let y = o.rssi_dbm as f32;
            for (c, &m) in cost.iter_mut().zip(row) {
                *c += if m.is_finite() {
                    let u = (y - m) * inv_s;
                    let u2 = u * u;
                    u2 / (1.0 + u2 / c2f)
                } else {
                    far_cost
                };
            }
        }
        if let Some(th) = self.opts.miss_threshold_dbm {
            let th = th as f32;
            for a in 0..self.n_aps {
                if obs.iter().any(|o| o.ap == a) {
                    continue;
                }
                let row = &self.mean[a * n_cells..(a + 1) * n_cells];
                for (c, &m) in cost.iter_mut().zip(row) {
                    if m.is_finite() && m > th {
                        let u = (m - th) * inv_s;
                        let u2 = u * u;
                        *c += u2 / (1.0 + u2 / c2f);
                    }
                }
            }
        }
        // Posterior over cells: exp(−temper·cost/2), normalised.
        let (best, &best_cost) = cost
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .ok_or(NoFix {
                reason: crate::localize::NoFixReason::TooFewAps {
                    usable: counts.aps,
                    needed: self.opts.min_aps,
                },
                counts,
            })?;
        let t = self.opts.temper * 0.5;
        let mut level_mass: Vec<(i32, f64)> = self.grids.iter().map(|g| (g.level, 0.0)).collect();
        let mut total = 0.0;
        for (c, &v) in cost.iter().enumerate() {
            let p = (-(t * f64::from(v - best_cost))).exp();
            total += p;
            if let Some(m) = level_mass.iter_mut().find(|m| m.0 == self.cell_level[c]) {
                m.1 += p;
            }
        }
        let (level, mass) = level_mass
            .iter()
            .copied()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((self.cell_level[best], total));
        // Mode of the chosen level, then the posterior mean and covariance around it.
        let mode = (0..n_cells)
            .filter(|&c| self.cell_level[c] == level)
            .min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
            .unwrap_or(best);
        let mc = self.cell_xy[mode];
        let r2 = self.opts.mean_radius_m * self.opts.mean_radius_m;
        let mut sw = 0.0;
        let mut mx = [0.0; 2];
        let mut sxx = [0.0; 3];
        for ((&p, &lv), &cc) in self.cell_xy.iter().zip(self.cell_level.iter()).zip(&cost) {
            if lv != level {
                continue;
            }
            let d2 = (p[0] - mc[0]).powi(2) + (p[1] - mc[1]).powi(2);
            if d2 > r2 {
                continue;
            }
            let wgt = (-(t * f64::from(cc - best_cost))).exp();
            sw += wgt;
            mx[0] += wgt * p[0];
            mx[1] += wgt * p[1];
            sxx[0] += wgt * p[0] * p[0];
            sxx[1] += wgt * p[0] * p[1];
            sxx[2] += wgt * p[1] * p[1];
        }
        let xy = [mx[0] / sw, mx[1] / sw];
        let h2 = self.opts.cell_m * self.opts.cell_m / 12.0;
        let cov = [
            [
                sxx[0] / sw - xy[0] * xy[0] + h2,
                sxx[1] / sw - xy[0] * xy[1],
            ],
            [
                sxx[1] / sw - xy[0] * xy[1],
                sxx[2] / sw - xy[1] * xy[1] + h2,
            ],
        ];
        let at = self.cell_at(level, xy).unwrap_or(mode);
        let mut rss = 0.0;
        let mut used = Vec::with_capacity(obs.len());
        let aps = index.aps();
        for o in &obs {
            let m = self.mean[o.ap * n_cells + at];
            let pred = m.is_finite().then_some(f64::from(m));
            if let Some(p) = pred {
                rss += (o.rssi_dbm - p).powi(2);
            }
            used.push(ApUsed {
                ap_id: aps[o.ap].id,
                bssid: o.bssid,
                rssi_dbm: o.rssi_dbm,
                predicted_dbm: pred,
            });
        }
        Ok(Fix {
            method: "robust".into(),
            xy,
            lat_lon: site.wgs84(xy),
            level,
            floor_confidence: mass / total,
            area: site.area_name(level, xy).map(str::to_owned),
            cov,
            aps_used: used,
            residual_db: (rss / obs.len().max(1) as f64).sqrt(),
            counts,
        })
    }

    /// Expected RSSI of AP `ap` (index into the AP index) at the cell holding `p` on `level`.
    pub fn predict(&self, ap: usize, level: i32, p: P2) -> Option<f64> {
        let c = self.cell_at(level, p)?;
        let m = *self.mean.get(ap * self.cell_xy.len() + c)?;
        m.is_finite().then_some(f64::from(m))
    }

    fn cell_at(&self, level: i32, p: P2) -> Option<usize> {
        let g = self.grids.iter().find(|g| g.level == level)?;
        let ix = ((p[0] - g.origin[0]) / self.opts.cell_m).floor();
        let iy = ((p[1] - g.origin[1]) / self.opts.cell_m).floor();
        if ix < 0.0 || iy < 0.0 || ix as usize >= g.nx || iy as usize >= g.ny {
            return None;
        }
        let id = g.id[iy as usize * g.nx + ix as usize];
        (id != u32::MAX).then_some(id as usize)
    }
}
