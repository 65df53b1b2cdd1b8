//! Survey simulator: a plausible robot tour through the corridors and rooms of each level, and
//! the RSSI a scanner would report there under eq. 1 plus the things real data has — log-normal
//! shadowing, per-wall attenuation spread, floor attenuation, per-AP transmit-power spread,
//! a sensitivity cut-off, averaging over a few integer-dBm scans, outliers and scanner
//! artefacts. Seeded and deterministic: the same inputs give the same survey, bit for bit.
//!
//! The per-wall spread is a fixed property of each wall (N(0, σ_w²) drawn once per wall from the
//! seed, keyed by `Geometry::crossed_wall_ids`), so all links through one wall share it — a
//! concrete wall is lossy for every AP behind it, which is what makes real wall loss hard to fit.

use osmag::{Band, MacAddr};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, P2, link, point_in_polygon};
use crate::model::SignalModel;
use crate::survey::{KnownAp, Pose, Reading, Survey};

/// A walkable area of the floor plan (a room, corridor, stairwell…).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanArea {
    /// Level of the area.
    pub level: i32,
    /// Outline, m.
    pub polygon: Vec<P2>,
}

/// A door (osmAG passage) between two areas of one level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanDoor {
    /// Level of the door.
    pub level: i32,
    /// Door midpoint, m.
    pub at: P2,
    /// Index of one area in `FloorPlan::areas`.
    pub a: usize,
    /// Index of the other area.
    pub b: usize,
}

/// What the tour planner needs: walkable areas and the doors between them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FloorPlan {
    /// Walkable leaf areas.
    pub areas: Vec<PlanArea>,
    /// Doors between them.
    pub doors: Vec<PlanDoor>,
}

/// Simulation knobs; defaults resemble the real ShanghaiTech survey.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimOptions {
    /// RNG seed.
    pub seed: u64,
    /// Log-normal shadowing σ, dB (per pose and radio).
    pub sigma_db: f64,
    /// Spread of the attenuation of each crossed wall, dB.
    pub wall_sigma_db: f64,
    /// Scanner sensitivity, dBm: weaker scans are not reported.
    pub sensitivity_dbm: f64,
    /// Probability that a reading is an outlier (multipath spike or bogus value).
    pub outlier_rate: f64,
    /// Outliers are shifted uniformly within ± this many dB.
    pub outlier_db: f64,
    /// Probability per pose of a +17 dBm scanner artefact (as on the real channel 2437).
    pub artefact_rate: f64,
    /// Scans averaged per pose (the dataset averages a few seconds).
    pub scans_per_pose: u32,
    /// Target number of poses over all levels (the tour is resampled to it).
    pub poses: usize,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            seed: 1,
            sigma_db: 4.0,
            wall_sigma_db: 2.0,
            sensitivity_dbm: -92.0,
            outlier_rate: 0.02,
            outlier_db: 20.0,
            artefact_rate: 0.01,
            scans_per_pose: 3,
            poses: 1500,
        }
    }
}

/// A simulated AP: the truth the estimators are scored against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimAp {
    /// Position, m.
    pub xy: P2,
    /// Level.
    pub level: i32,
    /// Radios: band, channel (MHz), and the BSSIDs it broadcasts.
    pub radios: Vec<(Band, u32, Vec<MacAddr>)>,
    /// Transmit-power offset from RSSI0, dB.
    pub tx_offset_db: f64,
}

impl SimAp {
    /// As a known AP (for calibration tests and for writing the truth into a map).
    pub fn known(&self, id: i64) -> KnownAp {
        KnownAp {
            id,
            xy: self.xy,
            level: self.level,
            bssids: self
                .radios
                .iter()
                .flat_map(|(b, _, ms)| ms.iter().map(move |m| (*m, Some(*b))))
                .collect(),
            learn: false,
        }
    }
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

fn bbox(poly: &[P2]) -> (P2, P2) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in poly {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    (lo, hi)
}

fn area_size(poly: &[P2]) -> f64 {
    let n = poly.len();
    let mut s = 0.0;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s.abs()
}

/// A random point inside `poly` (rejection sampling, falling back to the vertex mean).
fn inside_point(poly: &[P2], r: &mut ChaCha8Rng) -> P2 {
    let (lo, hi) = bbox(poly);
    for _ in 0..64 {
        let p = [r.random_range(lo[0]..=hi[0]), r.random_range(lo[1]..=hi[1])];
        if point_in_polygon(p, poly) {
            return p;
        }
    }
    let n = poly.len().max(1) as f64;
    [
        poly.iter().map(|p| p[0]).sum::<f64>() / n,
        poly.iter().map(|p| p[1]).sum::<f64>() / n,
    ]
}

/// The tour's waypoints per level: a depth-first walk over the door graph that enters every
/// area (walking to a door, into the room, around a point or two, and back), starting each
/// connected part at its largest area (usually the corridor).
pub fn tour(plan: &FloorPlan, seed: u64) -> Vec<(i32, Vec<P2>)> {
    let mut r = rng(seed, 1);
    let mut levels: Vec<i32> = plan.areas.iter().map(|a| a.level).collect();
    levels.sort_unstable();
    levels.dedup();
    let mut out = Vec::new();
    for level in levels {
        let ids: Vec<usize> = (0..plan.areas.len())
            .filter(|&i| plan.areas[i].level == level && plan.areas[i].polygon.len() >= 3)
            .collect();
        let mut adj: Vec<Vec<(usize, P2)>> = vec![Vec::new(); plan.areas.len()];
        for d in plan.doors.iter().filter(|d| d.level == level) {
            if d.a < plan.areas.len() && d.b < plan.areas.len() && d.a != d.b {
                adj[d.a].push((d.b, d.at));
                adj[d.b].push((d.a, d.at));
            }
        }
        let mut visited = vec![false; plan.areas.len()];
        let mut order = ids.clone();
        order.sort_by(|a, b| {
            area_size(&plan.areas[*b].polygon).total_cmp(&area_size(&plan.areas[*a].polygon))
        });
        let mut way: Vec<P2> = Vec::new();
        for &root in &order {
            if visited[root] {
                continue;
            }
            visited[root] = true;
            let start = inside_point(&plan.areas[root].polygon, &mut r);
            way.push(start);
            // Iterative DFS: (area, entry point, next neighbour index).
            let mut stack: Vec<(usize, P2, usize)> = vec![(root, start, 0)];
            while let Some(top) = stack.last_mut() {
                let (area, here, k) = (top.0, top.1, top.2);
                if k < adj[area].len() {
                    top.2 += 1;
                    let (next, door) = adj[area][k];
                    if visited[next] {
                        continue;
                    }
                    visited[next] = true;
                    way.push(door);
                    let inner = inside_point(&plan.areas[next].polygon, &mut r);
                    way.push(inner);
                    if area_size(&plan.areas[next].polygon) > 30.0 {
                        way.push(inside_point(&plan.areas[next].polygon, &mut r));
                    }
                    let back = *way.last().unwrap_or(&inner);
                    stack.push((next, back, 0));
                } else {
                    stack.pop();
                    if let Some(parent) = stack.last() {
                        // Walk back out through the door we came in by, to the parent point.
                        let door = adj[parent.0]
                            .iter()
                            .find(|(n, _)| *n == area)
                            .map(|(_, d)| *d);
                        if let Some(d) = door {
                            way.push(d);
                        }
                        way.push(parent.1);
                    }
                    let _ = here;
                }
            }
        }
        out.push((level, way));
    }
    out
}

/// Resamples each level's tour into evenly spaced poses, `total` over all levels, keeping only
/// poses that are indoors; headings follow the walking direction.
pub fn resample<G: Geometry + ?Sized>(
    tours: &[(i32, Vec<P2>)],
    geom: &G,
    total: usize,
) -> Vec<(i32, P2, f64)> {
    let len: f64 = tours
        .iter()
        .map(|(_, w)| {
            w.windows(2)
                .map(|s| ((s[1][0] - s[0][0]).powi(2) + (s[1][1] - s[0][1]).powi(2)).sqrt())
                .sum::<f64>()
        })
        .sum();
    if total == 0 || len <= 0.0 {
        return Vec::new();
    }
    let step = len / total as f64;
    let mut out = Vec::new();
    for (level, w) in tours {
        let mut carry = 0.0;
        for s in w.windows(2) {
            let (a, b) = (s[0], s[1]);
            let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            if l <= 0.0 {
                continue;
            }
            let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
            let mut t = carry;
            while t < l {
                let p = [a[0] + (b[0] - a[0]) * t / l, a[1] + (b[1] - a[1]) * t / l];
                if geom.is_indoors(*level, p) {
                    out.push((*level, p, yaw));
                }
                t += step;
            }
            carry = t - l;
        }
    }
    out
}

/// Picks `count` AP positions spread over the levels (proportional to their area), each inside
/// a walkable area and at least 8 m from the others when possible, with transmit powers
/// spread N(0, `tx_sigma_db`²) around RSSI0. Bands and BSSIDs follow
/// the real boxes: 2.4, 5 and 5.8 GHz radios with `per_radio` BSSIDs each, differing only in
/// the last hex digit (radio nibble 0, 2, 1 like the ShanghaiTech APs).
pub fn place_aps(
    plan: &FloorPlan,
    count: usize,
    per_radio: usize,
    tx_sigma_db: f64,
    seed: u64,
) -> Vec<SimAp> {
    let mut r = rng(seed, 2);
    let weights: Vec<f64> = plan.areas.iter().map(|a| area_size(&a.polygon)).collect();
    let total: f64 = weights.iter().sum();
    let mut aps: Vec<SimAp> = Vec::new();
    if total <= 0.0 {
        return aps;
    }
    let tx = Normal::new(0.0, 1.0).ok();
    let mut tries = 0;
    while aps.len() < count && tries < count * 200 {
        tries += 1;
        let mut pick = r.random_range(0.0..total);
        let mut ai = 0;
        for (i, w) in weights.iter().enumerate() {
            if pick < *w {
                ai = i;
                break;
            }
            pick -= w;
        }
        let area = &plan.areas[ai];
        let p = inside_point(&area.polygon, &mut r);
        let far = aps.iter().all(|a| {
            a.level != area.level || (a.xy[0] - p[0]).powi(2) + (a.xy[1] - p[1]).powi(2) > 64.0
        });
        if !far && tries < count * 100 {
            continue;
        }
        let i = aps.len();
        let mac = |nib: u8, k: usize| {
            MacAddr([
                0x02,
                0x1a,
                (seed & 0xff) as u8,
                (i >> 8) as u8,
                (i & 0xff) as u8,
                (nib << 4) | (k as u8 & 0x0f),
            ])
        };
        let per = per_radio.clamp(1, 16);
        let ch24 = [2412, 2437, 2462][i % 3];
        let ch5 = [5180, 5220, 5260, 5300][i % 4];
        let ch58 = [5745, 5785][i % 2];
        let radios = vec![
            (Band::G2_4, ch24, (0..per).map(|k| mac(0, k)).collect()),
            (Band::G5_8, ch58, (0..per).map(|k| mac(1, k)).collect()),
            (Band::G5, ch5, (0..per).map(|k| mac(2, k)).collect()),
        ];
        let z: f64 = tx.map(|n| n.sample(&mut r)).unwrap_or(0.0);
        aps.push(SimAp {
            xy: p,
            level: area.level,
            radios,
            tx_offset_db: z * tx_sigma_db,
        });
    }
    aps
}

/// The fixed attenuation deviation of one wall, in units of the wall spread: a standard normal
/// drawn from (seed, level, wall), so every link through that wall sees the same value and the
/// same seed gives the same building.
fn wall_deviation(seed: u64, level: i32, wall: u64) -> f64 {
    let key = seed
        ^ (wall.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        ^ (u64::from(level as u32).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    let mut r = ChaCha8Rng::seed_from_u64(key);
    Normal::new(0.0, 1.0).map_or(0.0, |n| n.sample(&mut r))
}

/// Simulates a survey: the tour resampled to `opts.poses` poses, and at each pose the averaged
/// scans of every radio of every AP above the sensitivity.
pub fn simulate<G: Geometry + ?Sized>(
    plan: &FloorPlan,
    geom: &G,
    aps: &[SimAp],
    model: &SignalModel,
    opts: &SimOptions,
) -> Survey {
    let tours = tour(plan, opts.seed);
    let poses = resample(&tours, geom, opts.poses);
    let mut r = rng(opts.seed, 3);
    let unit = Normal::new(0.0, 1.0).ok();
    let g = move |r: &mut ChaCha8Rng| unit.map(|n| n.sample(r)).unwrap_or(0.0);
    let scans = opts.scans_per_pose.max(1);
    let mut survey = Survey::default();
    let mut wall_ids = Vec::new();
    for (pi, (level, xy, yaw)) in poses.into_iter().enumerate() {
        let mut readings = Vec::new();
        for ap in aps {
            let l = link(geom, ap.xy, ap.level, xy, level);
            for (band, freq, macs) in &ap.radios {
                let pl = model.for_band(Some(*band));
                // Each crossed wall adds its own fixed deviation from the mean loss; with a wall
                // cap, the capped count shares the crossed walls' mean deviation.
                let mut wall_dev = 0.0;
                if l.walls > 0 && opts.wall_sigma_db > 0.0 {
                    wall_ids.clear();
                    geom.crossed_wall_ids(level, ap.xy, xy, &mut wall_ids);
                    if !wall_ids.is_empty() {
                        let sum: f64 = wall_ids
                            .iter()
                            .map(|&id| wall_deviation(opts.seed, level, id))
                            .sum();
                        wall_dev = sum * pl.effective_walls(wall_ids.len()) / wall_ids.len() as f64
                            * opts.wall_sigma_db;
                    }
                }
                let mean = pl.rssi(l.d, l.walls, l.floors)
                    + ap.tx_offset_db
                    + wall_dev
                    + opts.sigma_db * g(&mut r);
                if mean < opts.sensitivity_dbm - 10.0 {
                    continue;
                }
                for m in macs {
                    // A few integer-dBm scans with fast fading; the pose reports their mean.
                    let mut sum = 0.0;
                    let mut heard = 0u32;
                    for _ in 0..scans {
                        let v = (mean + 1.5 * g(&mut r)).round();
                        if v >= opts.sensitivity_dbm {
                            sum += v;
                            heard += 1;
                        }
                    }
                    if heard == 0 {
                        continue;
                    }
                    let mut v = sum / f64::from(heard);
                    if r.random_bool(opts.outlier_rate.clamp(0.0, 1.0)) {
                        v += r.random_range(-opts.outlier_db..=opts.outlier_db);
                        v = v.min(-20.0);
                    }
                    readings.push(Reading {
                        bssid: *m,
                        rssi_dbm: v,
                        freq_mhz: Some(*freq),
                    });
                }
            }
        }
        if !readings.is_empty() && r.random_bool(opts.artefact_rate.clamp(0.0, 1.0)) {
            let k = r.random_range(0..readings.len());
            readings[k].rssi_dbm = 17.0;
        }
        survey.poses.push(Pose {
            id: -(1_000_000 + pi as i64),
            xy,
            level,
            yaw: Some(yaw),
            time_start_ns: Some(1_751_365_118_466_439_936 + pi as i64 * 2_000_000_000),
            learn: false,
            readings,
        });
    }
    survey
}

/// The walkable plan of an osmAG map: its leaf areas (those no other area names as parent;
/// structures and outlines with rooms inside are not walked) and its passages as doors.
pub fn plan_from_map(map: &osmag::Map) -> FloorPlan {
    let areas = map.areas();
    let mut is_parent = vec![false; areas.len()];
    for a in areas {
        if let Some(p) = a.parent_index
            && p < is_parent.len()
        {
            is_parent[p] = true;
        }
    }
    let mut plan = FloorPlan::default();
    let mut index_of = vec![usize::MAX; areas.len()];
    for (i, a) in areas.iter().enumerate() {
        if is_parent[i] || !a.valid || a.polygon.len() < 3 {
            continue;
        }
        index_of[i] = plan.areas.len();
        plan.areas.push(PlanArea {
            level: a.level,
            polygon: a.polygon.clone(),
        });
    }
    let find = |name: &Option<String>, level: i32| -> Option<usize> {
        let n = name.as_deref()?;
        areas
            .iter()
            .enumerate()
            .find(|(i, a)| {
                a.level == level && a.name.as_deref() == Some(n) && index_of[*i] != usize::MAX
            })
            .map(|(i, _)| index_of[i])
    };
    for p in map.passages() {
        if let (Some(a), Some(b)) = (find(&p.from, p.level), find(&p.to, p.level)) {
            plan.doors.push(PlanDoor {
                level: p.level,
                at: [0.5 * (p.a[0] + p.b[0]), 0.5 * (p.a[1] + p.b[1])],
                a,
                b,
            });
        }
    }
    plan
}

/// A small two-corridor office building for tests, benchmarks and survey-planning demos: on
/// each level a 4 m × `rooms`·8 m corridor with `rooms` 8 m × 8 m rooms on each side, each room
/// entered by a 1.2 m door gap (doors are not walls, as osmAG passages are not).
pub fn demo_building(
    levels: &[i32],
    rooms: usize,
) -> (FloorPlan, crate::geometry::SegmentGeometry) {
    let w = 8.0;
    let len = rooms as f64 * w;
    let mut plan = FloorPlan::default();
    let mut walls = Vec::new();
    let mut areas = Vec::new();
    for &level in levels {
        let corridor = plan.areas.len();
        let c = vec![[0.0, 0.0], [len, 0.0], [len, 4.0], [0.0, 4.0]];
        plan.areas.push(PlanArea {
            level,
            polygon: c.clone(),
        });
        areas.push((level, c));
        // Outer ends of the corridor.
        walls.push((level, [0.0, -w], [0.0, 4.0 + w]));
        walls.push((level, [len, -w], [len, 4.0 + w]));
        for side in [0.0f64, 1.0] {
            let (y0, y1, yd) = if side == 0.0 {
                (-w, 0.0, 0.0)
            } else {
                (4.0, 4.0 + w, 4.0)
            };
            // Outer wall of this row.
            let yo = if side == 0.0 { y0 } else { y1 };
            walls.push((level, [0.0, yo], [len, yo]));
            for i in 0..rooms {
                let x0 = i as f64 * w;
                let x1 = x0 + w;
                let poly = vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
                let idx = plan.areas.len();
                plan.areas.push(PlanArea {
                    level,
                    polygon: poly.clone(),
                });
                areas.push((level, poly));
                if i > 0 {
                    walls.push((level, [x0, y0], [x0, y1]));
                }
                // Corridor-side wall with a door gap in the middle.
                let xm = 0.5 * (x0 + x1);
                walls.push((level, [x0, yd], [xm - 0.6, yd]));
                walls.push((level, [xm + 0.6, yd], [x1, yd]));
                plan.doors.push(PlanDoor {
                    level,
                    at: [xm, yd],
                    a: corridor,
                    b: idx,
                });
            }
        }
    }
    (
        plan,
        crate::geometry::SegmentGeometry {
            walls,
            areas,
            floor_height_m: 3.2,
        },
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::geometry::SegmentGeometry;

    fn plan() -> (FloorPlan, SegmentGeometry) {
        let areas = vec![
            (1, vec![[0.0, 0.0], [40.0, 0.0], [40.0, 4.0], [0.0, 4.0]]),
            (1, vec![[0.0, 4.0], [10.0, 4.0], [10.0, 14.0], [0.0, 14.0]]),
            (
                1,
                vec![[10.0, 4.0], [20.0, 4.0], [20.0, 14.0], [10.0, 14.0]],
            ),
        ];
        let g = SegmentGeometry::from_areas(areas.clone(), 3.2);
        let plan = FloorPlan {
            areas: areas
                .into_iter()
                .map(|(level, polygon)| PlanArea { level, polygon })
                .collect(),
            doors: vec![
                PlanDoor {
                    level: 1,
                    at: [5.0, 4.0],
                    a: 0,
                    b: 1,
                },
                PlanDoor {
                    level: 1,
                    at: [15.0, 4.0],
                    a: 0,
                    b: 2,
                },
            ],
        };
        (plan, g)
    }

    #[test]
    fn same_seed_same_survey_other_seed_other_survey() {
        let (plan, g) = plan();
        let aps = place_aps(&plan, 3, 2, 2.0, 7);
        assert_eq!(aps.len(), 3);
        let o = SimOptions {
            poses: 120,
            ..SimOptions::default()
        };
        let a = simulate(&plan, &g, &aps, &SignalModel::paper(), &o);
        let b = simulate(&plan, &g, &aps, &SignalModel::paper(), &o);
        assert_eq!(a, b);
        let c = simulate(
            &plan,
            &g,
            &aps,
            &SignalModel::paper(),
            &SimOptions { seed: 2, ..o },
        );
        assert_ne!(a, c);
        assert!(
            a.poses.len() > 100 && a.poses.len() <= 125,
            "{}",
            a.poses.len()
        );
        // The tour enters both rooms.
        assert!(a.poses.iter().any(|p| p.xy[1] > 5.0 && p.xy[0] < 10.0));
        assert!(a.poses.iter().any(|p| p.xy[1] > 5.0 && p.xy[0] > 10.0));
        assert!(a.poses.iter().all(|p| g.is_indoors(1, p.xy)));
        assert!(
            a.poses
                .iter()
                .flat_map(|p| &p.readings)
                .all(|r| r.rssi_dbm >= -92.0 - 20.0 || r.rssi_dbm == 17.0)
        );
    }

    #[test]
    fn each_wall_keeps_its_own_attenuation_deviation() {
        assert_eq!(wall_deviation(7, 1, 42), wall_deviation(7, 1, 42));
        assert_ne!(wall_deviation(7, 1, 42), wall_deviation(7, 2, 42));
        assert_ne!(wall_deviation(7, 1, 42), wall_deviation(8, 1, 42));
        let v: Vec<f64> = (0..4000).map(|w| wall_deviation(3, 1, w)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 0.06, "mean {mean}");
        assert!((var.sqrt() - 1.0).abs() < 0.05, "std {}", var.sqrt());
    }
}
