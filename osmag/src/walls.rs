//! Walls: the edges of area polygons on one level, each physical piece once, doors cut out.
//!
//! Construction (per level):
//! 1. polygon vertices closer than [`SNAP_M`] are merged into one vertex;
//! 2. every polygon edge is split at every vertex (of any area) lying on it, so collinear
//!    overlapping edges of neighbouring areas become identical pieces;
//! 3. identical pieces are merged; a piece remembers every area whose boundary it is;
//! 4. each passage lying on a wall line cuts its extent out of the pieces it overlaps;
//! 5. a piece is *exterior* when a probe [`EXTERIOR_PROBE_M`] to one side of its midpoint is
//!    outside every area of the level (the building outline, or a gap wider than the probe).

use crate::error::{MapWarning, WarningKind};
use crate::geom;
use crate::views::{Area, Passage};
use serde::Serialize;
use std::collections::HashMap;

/// Vertices closer than this (metres) are the same corner; also the on-line tolerance.
pub const SNAP_M: f64 = 0.005;
/// A passage endpoint may be this far (metres) from a wall line and still cut a door in it.
pub const DOOR_TOL_M: f64 = 0.02;
/// Probe distance (metres) from a wall's midpoint used to decide whether it faces outdoors.
pub const EXTERIOR_PROBE_M: f64 = 0.10;

/// Index of a wall in [`crate::Map::walls`], stable for one loaded map (for plots and debugging).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct WallId(pub u32);

/// One straight wall piece after de-duplication and door cuts.
#[derive(Debug, Clone, Serialize)]
pub struct Wall {
    /// This wall's id.
    pub id: WallId,
    /// Level the wall is on.
    pub level: i32,
    /// One end, local metres.
    pub a: [f64; 2],
    /// Other end, local metres.
    pub b: [f64; 2],
    /// Way ids of the areas whose boundary contains this piece (1 for outlines, 2+ inside).
    pub areas: Vec<i64>,
    /// True when one side faces outside every area (building outline).
    pub exterior: bool,
}

impl Wall {
    /// Length in metres.
    pub fn length(&self) -> f64 {
        geom::dist(self.a, self.b)
    }
}

/// Merges nearby points into vertex indices with a hash grid of cell size [`SNAP_M`].
struct VertexTable {
    pts: Vec<[f64; 2]>,
    grid: HashMap<(i64, i64), Vec<usize>>,
}

impl VertexTable {
    fn cell(p: [f64; 2]) -> (i64, i64) {
        (
            (p[0] / SNAP_M).floor() as i64,
            (p[1] / SNAP_M).floor() as i64,
        )
    }

    fn insert(&mut self, p: [f64; 2]) -> usize {
        let (cx, cy) = Self::cell(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(v) = self.grid.get(&(cx + dx, cy + dy)) {
                    for &i in v {
                        if geom::dist(self.pts[i], p) < SNAP_M {
                            return i;
                        }
                    }
                }
            }
        }
        let i = self.pts.len();
        self.pts.push(p);
        self.grid.entry((cx, cy)).or_default().push(i);
        i
    }
}

/// A wall piece before ids are assigned.
#[derive(Debug, Clone)]
pub(crate) struct Piece {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub areas: Vec<i64>,
}

/// Builds the de-duplicated, door-cut wall pieces of one level.
pub(crate) fn build_level_walls(
    areas: &[&Area],
    passages: &[&Passage],
    warnings: &mut Vec<MapWarning>,
) -> Vec<Piece> {
    let mut vt = VertexTable {
        pts: Vec::new(),
        grid: HashMap::new(),
    };
    // 1. edges as vertex-index pairs with their owning area.
    let mut edges: Vec<(usize, usize, i64)> = Vec::new();
    for a in areas {
        let idx: Vec<usize> = a
            .polygon
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .map(|&p| vt.insert(p))
            .collect();
        let n = idx.len();
        if n < 2 {
            continue;
        }
        let count = if n == 2 { 1 } else { n };
        for i in 0..count {
            let (u, v) = (idx[i], idx[(i + 1) % n]);
            if u != v {
                edges.push((u, v, a.way_id));
            }
        }
    }
    // 2. split edges at vertices lying on them (bucket grid of 1 m cells).
    const G: f64 = 1.0;
    let mut buckets: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in vt.pts.iter().enumerate() {
        buckets
            .entry(((p[0] / G).floor() as i64, (p[1] / G).floor() as i64))
            .or_default()
            .push(i);
    }
    let mut pieces: Vec<(usize, usize, Vec<i64>)> = Vec::new();
    let mut by_key: HashMap<(usize, usize), usize> = HashMap::new();
    let mut splits: Vec<(f64, usize)> = Vec::new();
    for &(u, v, owner) in &edges {
        let (pu, pv) = (vt.pts[u], vt.pts[v]);
        let len = geom::dist(pu, pv);
        splits.clear();
        let lo = [pu[0].min(pv[0]) - SNAP_M, pu[1].min(pv[1]) - SNAP_M];
        let hi = [pu[0].max(pv[0]) + SNAP_M, pu[1].max(pv[1]) + SNAP_M];
        let (x0, x1) = ((lo[0] / G).floor() as i64, (hi[0] / G).floor() as i64);
        let (y0, y1) = ((lo[1] / G).floor() as i64, (hi[1] / G).floor() as i64);
        let t_eps = SNAP_M / len.max(SNAP_M);
        let consider = |w: usize, splits: &mut Vec<(f64, usize)>| {
            if w == u || w == v {
                return;
            }
            let (t, off) = geom::project(pu, pv, vt.pts[w]);
            if off < SNAP_M && t > t_eps && t < 1.0 - t_eps {
                splits.push((t, w));
            }
        };
        // Huge edges (hostile or mis-projected input) would visit too many cells: scan all
        // vertices instead, which bounds the work by O(edges × vertices).
        let cells = ((x1 - x0) as f64 + 1.0) * ((y1 - y0) as f64 + 1.0);
        if cells > buckets.len() as f64 {
            for w in 0..vt.pts.len() {
                consider(w, &mut splits);
            }
        } else {
            for cx in x0..=x1 {
                for cy in y0..=y1 {
                    // Skip cells the segment cannot reach (long diagonal edges).
                    let clo = [cx as f64 * G - SNAP_M, cy as f64 * G - SNAP_M];
                    let chi = [(cx + 1) as f64 * G + SNAP_M, (cy + 1) as f64 * G + SNAP_M];
                    let Some(bucket) = buckets.get(&(cx, cy)) else {
                        continue;
                    };
                    if !geom::segment_hits_box(pu, pv, clo, chi) {
                        continue;
                    }
                    for &w in bucket {
                        consider(w, &mut splits);
                    }
                }
            }
        }
        splits.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut prev = u;
        let chain = splits.iter().map(|&(_, w)| w).chain(std::iter::once(v));
        for w in chain {
            if w == prev {
                continue;
            }
            let key = (prev.min(w), prev.max(w));
            match by_key.get(&key) {
                Some(&i) => {
                    if !pieces[i].2.contains(&owner) {
                        pieces[i].2.push(owner);
                    }
                }
                None => {
                    by_key.insert(key, pieces.len());
                    pieces.push((key.0, key.1, vec![owner]));
                }
            }
            prev = w;
        }
    }
    let out: Vec<Piece> = pieces
        .into_iter()
        .map(|(u, v, areas)| Piece {
            a: vt.pts[u],
            b: vt.pts[v],
            areas,
        })
        .collect();
    // 4. door cuts: each piece looks up the passages near it (Bvh over passage boxes), cuts
    // the union of their extents, and keeps what is left.
    cut_doors(out, passages, warnings)
}

/// Subtracts door openings from wall pieces; warns about passages that cut nothing.
fn cut_doors(
    pieces: Vec<Piece>,
    passages: &[&Passage],
    warnings: &mut Vec<MapWarning>,
) -> Vec<Piece> {
    use parry2d_f64::bounding_volume::Aabb;
    use parry2d_f64::math::Vector;
    use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};

    let usable: Vec<&Passage> = passages
        .iter()
        .copied()
        .filter(|p| {
            let ok = geom::dist(p.a, p.b) > SNAP_M;
            if !ok {
                warnings.push(MapWarning {
                    element_id: p.way_id,
                    line: p.line,
                    kind: WarningKind::PassageNotOnWall,
                    message: format!(
                        "passage way {} is shorter than {SNAP_M} m; no door cut",
                        p.way_id
                    ),
                });
            }
            ok
        })
        .collect();
    if usable.is_empty() {
        return pieces;
    }
    let boxes: Vec<Aabb> = usable
        .iter()
        .map(|p| {
            Aabb::new(
                Vector::new(
                    p.a[0].min(p.b[0]) - DOOR_TOL_M,
                    p.a[1].min(p.b[1]) - DOOR_TOL_M,
                ),
                Vector::new(
                    p.a[0].max(p.b[0]) + DOOR_TOL_M,
                    p.a[1].max(p.b[1]) + DOOR_TOL_M,
                ),
            )
        })
        .collect();
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
    let mut used = vec![false; usable.len()];
    let mut out = Vec::with_capacity(pieces.len());
    let mut cuts: Vec<(f64, f64)> = Vec::new();
    for piece in pieces {
        let len = geom::dist(piece.a, piece.b);
        let bx = Aabb::new(
            Vector::new(piece.a[0].min(piece.b[0]), piece.a[1].min(piece.b[1])),
            Vector::new(piece.a[0].max(piece.b[0]), piece.a[1].max(piece.b[1])),
        );
        cuts.clear();
        for j in bvh.intersect_aabb(&bx) {
            let Some(p) = usable.get(j as usize) else {
                continue;
            };
            // Collinear within tolerance: the shorter segment's ends lie on the longer's line.
            let plen = geom::dist(p.a, p.b);
            let on_line = if plen <= len {
                geom::project(piece.a, piece.b, p.a).1 <= DOOR_TOL_M
                    && geom::project(piece.a, piece.b, p.b).1 <= DOOR_TOL_M
            } else {
                geom::project(p.a, p.b, piece.a).1 <= DOOR_TOL_M
                    && geom::project(p.a, p.b, piece.b).1 <= DOOR_TOL_M
            };
            if !on_line {
                continue;
            }
            let (sa, sb) = (
                geom::project(piece.a, piece.b, p.a).0,
                geom::project(piece.a, piece.b, p.b).0,
            );
            let (lo, hi) = (sa.min(sb).max(0.0), sa.max(sb).min(1.0));
            if (hi - lo) * len > SNAP_M {
                cuts.push((lo, hi));
                used[j as usize] = true;
            }
        }
        if cuts.is_empty() {
            out.push(piece);
            continue;
        }
        cuts.sort_by(|x, y| x.0.total_cmp(&y.0));
        // Walk [0, 1] keeping the gaps between the (merged) cut intervals.
        let mut t = 0.0_f64;
        let keep = |from: f64, to: f64, out: &mut Vec<Piece>| {
            if (to - from) * len > SNAP_M {
                let a = if from <= 0.0 {
                    piece.a
                } else {
                    geom::lerp(piece.a, piece.b, from)
                };
                let b = if to >= 1.0 {
                    piece.b
                } else {
                    geom::lerp(piece.a, piece.b, to)
                };
                out.push(Piece {
                    a,
                    b,
                    areas: piece.areas.clone(),
                });
            }
        };
        for &(lo, hi) in &cuts {
            if lo > t {
                keep(t, lo, &mut out);
            }
            t = t.max(hi);
        }
        keep(t, 1.0, &mut out);
    }
    for (p, used) in usable.iter().zip(used) {
        if !used {
            warnings.push(MapWarning {
                element_id: p.way_id,
                line: p.line,
                kind: WarningKind::PassageNotOnWall,
                message: format!(
                    "passage way {} ({} → {}) does not lie on any wall of level {}; no door cut",
                    p.way_id,
                    p.from.as_deref().unwrap_or("?"),
                    p.to.as_deref().unwrap_or("?"),
                    p.level
                ),
            });
        }
    }
    out
}
