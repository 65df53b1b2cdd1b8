//! The building as the online solvers need it: wall edges in a uniform bucket grid (so a
//! segment query touches only the cells it passes), area polygons for "which room am I in" and
//! the walkable prior, and per-level building outlines (the paper's building constraint).
//!
//! Built from plain polygons so it works on any map source and on tiny test geometries.

use crate::geometry::{Geometry, P2};

/// One area polygon as the site is built from it.
#[derive(Debug, Clone, PartialEq)]
pub struct SitePolygon {
    /// Level (floor) of the area.
    pub level: i32,
    /// Area name, reported as the fix's containing area.
    pub name: Option<String>,
    /// Outline in the local metric frame (closing vertex optional).
    pub polygon: Vec<P2>,
}

/// The first wall a segment hits, with what the paper's wall rule needs to know about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallHit {
    /// Distance from the segment's start to the hit, m.
    pub dist_m: f64,
    /// Length of the hit wall edge, m.
    pub edge_len_m: f64,
    /// Whether the edge touches a building outline (the paper's "outer wall").
    pub outer: bool,
}

#[derive(Debug, Clone, Copy)]
struct Edge {
    a: P2,
    b: P2,
    len: f64,
    outer: bool,
}

#[derive(Debug, Clone)]
struct Poly {
    name: Option<String>,
    pts: Vec<P2>,
    area: f64,
    min: P2,
    max: P2,
}

#[derive(Debug, Clone)]
struct LevelIndex {
    level: i32,
    edges: Vec<Edge>,
    polys: Vec<Poly>,
    /// Indices into `polys` of the building outlines (largest polygon of each cluster).
    outlines: Vec<usize>,
    origin: P2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// Edge ids per bucket, flattened: `cells[start[i]..start[i+1]]`.
    start: Vec<u32>,
    cells: Vec<u32>,
    min: P2,
    max: P2,
}

/// Converts a local point to (lat, lon); boxed so the site needs no map crate type.
pub type ToWgs84 = Box<dyn Fn(P2) -> (f64, f64) + Send + Sync>;

/// Indexed building: implements [`Geometry`] and adds area lookup and wall-hit queries.
pub struct SiteIndex {
    levels: Vec<LevelIndex>,
    floor_height_m: f64,
    to_wgs84: Option<ToWgs84>,
}

impl std::fmt::Debug for SiteIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SiteIndex")
            .field(
                "levels",
                &self.levels.iter().map(|l| l.level).collect::<Vec<_>>(),
            )
            .field("floor_height_m", &self.floor_height_m)
            .finish()
    }
}

const BUCKET_M: f64 = 4.0;
const EPS: f64 = 1e-9;

/// Parameter t along p→q where it properly crosses segment a→b (touching counts).
fn seg_hit(p: P2, q: P2, a: P2, b: P2) -> Option<f64> {
    let r = [q[0] - p[0], q[1] - p[1]];
    let s = [b[0] - a[0], b[1] - a[1]];
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < EPS {
        return None;
    }
    let ap = [a[0] - p[0], a[1] - p[1]];
    let t = (ap[0] * s[1] - ap[1] * s[0]) / den;
    let u = (ap[0] * r[1] - ap[1] * r[0]) / den;
    if (-EPS..=1.0 + EPS).contains(&t) && (-EPS..=1.0 + EPS).contains(&u) {
        Some(t.clamp(0.0, 1.0))
    } else {
        None
    }
}

fn segments_touch(p: P2, q: P2, a: P2, b: P2, tol: f64) -> bool {
    if seg_hit(p, q, a, b).is_some() {
        return true;
    }
    point_seg_dist(p, a, b) < tol
        || point_seg_dist(q, a, b) < tol
        || point_seg_dist(a, p, q) < tol
        || point_seg_dist(b, p, q) < tol
}

/// Distance from `p` to segment a→b and the closest point.
pub fn closest_on_segment(p: P2, a: P2, b: P2) -> (f64, P2) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    let t = if l2 < EPS {
        0.0
    } else {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
    };
    let c = [a[0] + t * d[0], a[1] + t * d[1]];
    (((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt(), c)
}

fn point_seg_dist(p: P2, a: P2, b: P2) -> f64 {
    closest_on_segment(p, a, b).0
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: P2, pts: &[P2]) -> bool {
    let n = pts.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (pts[i], pts[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn polygon_area(pts: &[P2]) -> f64 {
    let n = pts.len();
    let mut s = 0.0;
    for i in 0..n {
        let (a, b) = (pts[i], pts[(i + 1) % n]);
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s.abs()
}

impl Poly {
    fn contains(&self, p: P2) -> bool {
        p[0] >= self.min[0]
            && p[0] <= self.max[0]
            && p[1] >= self.min[1]
            && p[1] <= self.max[1]
            && point_in_polygon(p, &self.pts)
    }
    fn edges(&self) -> impl Iterator<Item = (P2, P2)> + '_ {
        let n = self.pts.len();
        (0..n).map(move |i| (self.pts[i], self.pts[(i + 1) % n]))
    }
    fn boundary_dist(&self, p: P2) -> (f64, P2) {
        let mut best = (f64::INFINITY, p);
        for (a, b) in self.edges() {
            let c = closest_on_segment(p, a, b);
            if c.0 < best.0 {
                best = c;
            }
        }
        best
    }
}

fn polys_touch(a: &Poly, b: &Poly) -> bool {
    let tol = 1e-3;
    if a.max[0] + tol < b.min[0]
        || b.max[0] + tol < a.min[0]
        || a.max[1] + tol < b.min[1]
        || b.max[1] + tol < a.min[1]
    {
        return false;
    }
    if a.pts.iter().any(|&p| b.contains(p)) || b.pts.iter().any(|&p| a.contains(p)) {
        return true;
    }
    a.edges()
        .any(|(p, q)| b.edges().any(|(r, s)| segments_touch(p, q, r, s, tol)))
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

impl LevelIndex {
    fn build(level: i32, polys_in: Vec<&SitePolygon>, walls: Option<Vec<(P2, P2)>>) -> LevelIndex {
        let mut polys: Vec<Poly> = Vec::new();
        for sp in polys_in {
            let mut pts = sp.polygon.clone();
            if pts.len() > 1 && pts.first() == pts.last() {
                pts.pop();
            }
            if pts.len() < 3 {
                continue;
            }
            let mut min = [f64::INFINITY; 2];
            let mut max = [f64::NEG_INFINITY; 2];
            for p in &pts {
                for k in 0..2 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
            polys.push(Poly {
                name: sp.name.clone(),
                area: polygon_area(&pts),
                pts,
                min,
                max,
            });
        }
        // Building clusters: polygons that touch are one building; its largest polygon is the outline.
        let n = polys.len();
        let mut parent: Vec<usize> = (0..n).collect();
        for i in 0..n {
            for j in i + 1..n {
                if find(&mut parent, i) != find(&mut parent, j) && polys_touch(&polys[i], &polys[j])
                {
                    let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                    parent[ri] = rj;
                }
            }
        }
        let mut best: std::collections::BTreeMap<usize, usize> = Default::default();
        for i in 0..n {
            let r = find(&mut parent, i);
            let e = best.entry(r).or_insert(i);
            if polys[i].area > polys[*e].area {
                *e = i;
            }
        }
        let outlines: Vec<usize> = best.values().copied().collect();
        // Wall edges, deduplicated (adjacent rooms share walls; levels repeat outlines).
        let mut seen = std::collections::HashSet::new();
        let mut edges = Vec::new();
        let q = |p: P2| ((p[0] * 100.0).round() as i64, (p[1] * 100.0).round() as i64);
        let from_polys: Vec<(P2, P2)> = polys.iter().flat_map(|p| p.edges()).collect();
        for (a, b) in walls.unwrap_or(from_polys) {
            {
                let (ka, kb) = (q(a), q(b));
                if ka == kb || !seen.insert(if ka < kb { (ka, kb) } else { (kb, ka) }) {
                    continue;
                }
                let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                let outer = outlines.iter().any(|&o| {
                    polys[o]
                        .edges()
                        .any(|(r, s)| segments_touch(a, b, r, s, 1e-3))
                });
                edges.push(Edge { a, b, len, outer });
            }
        }
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for p in &polys {
            for k in 0..2 {
                min[k] = min[k].min(p.min[k]);
                max[k] = max[k].max(p.max[k]);
            }
        }
        if polys.is_empty() {
            min = [0.0; 2];
            max = [0.0; 2];
        }
        let origin = [min[0] - 1.0, min[1] - 1.0];
        let nx = (((max[0] - origin[0]) / BUCKET_M).ceil() as usize + 1).max(1);
        let ny = (((max[1] - origin[1]) / BUCKET_M).ceil() as usize + 1).max(1);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (id, e) in edges.iter().enumerate() {
            // Register the edge in every bucket its bounding box covers (edges are short).
            let cx0 = ((e.a[0].min(e.b[0]) - origin[0]) / BUCKET_M)
                .floor()
                .max(0.0) as usize;
            let cx1 = ((e.a[0].max(e.b[0]) - origin[0]) / BUCKET_M)
                .floor()
                .max(0.0) as usize;
            let cy0 = ((e.a[1].min(e.b[1]) - origin[1]) / BUCKET_M)
                .floor()
                .max(0.0) as usize;
            let cy1 = ((e.a[1].max(e.b[1]) - origin[1]) / BUCKET_M)
                .floor()
                .max(0.0) as usize;
            for cy in cy0..=cy1.min(ny - 1) {
                for cx in cx0..=cx1.min(nx - 1) {
                    lists[cy * nx + cx].push(id as u32);
                }
            }
        }
        let mut start = Vec::with_capacity(nx * ny + 1);
        let mut cells = Vec::new();
        start.push(0u32);
        for l in lists {
            cells.extend_from_slice(&l);
            start.push(cells.len() as u32);
        }
        LevelIndex {
            level,
            edges,
            polys,
            outlines,
            origin,
            cell: BUCKET_M,
            nx,
            ny,
            start,
            cells,
            min,
            max,
        }
    }

    /// Visits every bucket the segment a→b passes, in order (2D DDA); `f` returns false to stop.
    fn walk(&self, a: P2, b: P2, mut f: impl FnMut(usize, usize) -> bool) {
        let to_cell = |p: P2| {
            (
                ((p[0] - self.origin[0]) / self.cell).floor(),
                ((p[1] - self.origin[1]) / self.cell).floor(),
            )
        };
        let (mut cx, mut cy) = to_cell(a);
        let (ex, ey) = to_cell(b);
        let d = [b[0] - a[0], b[1] - a[1]];
        let step_x = if d[0] > 0.0 { 1.0 } else { -1.0 };
        let step_y = if d[1] > 0.0 { 1.0 } else { -1.0 };
        let next_bx = self.origin[0] + (cx + if d[0] > 0.0 { 1.0 } else { 0.0 }) * self.cell;
        let next_by = self.origin[1] + (cy + if d[1] > 0.0 { 1.0 } else { 0.0 }) * self.cell;
        let mut t_max_x = if d[0].abs() < EPS {
            f64::INFINITY
        } else {
            (next_bx - a[0]) / d[0]
        };
        let mut t_max_y = if d[1].abs() < EPS {
            f64::INFINITY
        } else {
            (next_by - a[1]) / d[1]
        };
        let t_dx = if d[0].abs() < EPS {
            f64::INFINITY
        } else {
            self.cell / d[0].abs()
        };
        let t_dy = if d[1].abs() < EPS {
            f64::INFINITY
        } else {
            self.cell / d[1].abs()
        };
        let max_steps = self.nx + self.ny + 4;
        for _ in 0..max_steps {
            if cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.nx && (cy as usize) < self.ny {
                let id = cy as usize * self.nx + cx as usize;
                if !f(id, 0) {
                    return;
                }
            }
            if (cx == ex && cy == ey) || (t_max_x > 1.0 && t_max_y > 1.0) {
                return;
            }
            if t_max_x < t_max_y {
                cx += step_x;
                t_max_x += t_dx;
            } else {
                cy += step_y;
                t_max_y += t_dy;
            }
        }
    }

    fn bucket_of(&self, p: P2) -> Option<usize> {
        let cx = ((p[0] - self.origin[0]) / self.cell).floor();
        let cy = ((p[1] - self.origin[1]) / self.cell).floor();
        if cx < 0.0 || cy < 0.0 || cx as usize >= self.nx || cy as usize >= self.ny {
            None
        } else {
            Some(cy as usize * self.nx + cx as usize)
        }
    }

    fn crossings(&self, a: P2, b: P2) -> usize {
        let mut n = 0;
        self.walk(a, b, |bucket, _| {
            for &e in &self.cells[self.start[bucket] as usize..self.start[bucket + 1] as usize] {
                let e = &self.edges[e as usize];
                if let Some(t) = seg_hit(a, b, e.a, e.b) {
                    let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                    // Count each hit once: in the bucket that owns the hit point.
                    if self.bucket_of(p).is_none_or(|o| o == bucket) {
                        n += 1;
                    }
                }
            }
            true
        });
        n
    }

    fn crossed_ids(&self, a: P2, b: P2, out: &mut Vec<u64>) {
        self.walk(a, b, |bucket, _| {
            for &e in &self.cells[self.start[bucket] as usize..self.start[bucket + 1] as usize] {
                let ed = &self.edges[e as usize];
                if let Some(t) = seg_hit(a, b, ed.a, ed.b) {
                    let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                    // Same ownership rule as `crossings`, so both agree on the count.
                    if self.bucket_of(p).is_none_or(|o| o == bucket) {
                        out.push(u64::from(e));
                    }
                }
            }
            true
        });
    }

    fn first_hit(&self, a: P2, b: P2) -> Option<WallHit> {
        let mut best: Option<(f64, usize)> = None;
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        self.walk(a, b, |bucket, _| {
            for &e in &self.cells[self.start[bucket] as usize..self.start[bucket + 1] as usize] {
                let ed = &self.edges[e as usize];
                if let Some(t) = seg_hit(a, b, ed.a, ed.b) {
                    let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                    let owned = self.bucket_of(p).is_none_or(|o| o == bucket);
                    if owned && best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, e as usize));
                    }
                }
            }
            // Buckets come in order along the segment: the first with an owned hit holds the
            // nearest one.
            best.is_none()
        });
        best.map(|(t, e)| WallHit {
            dist_m: t * len,
            edge_len_m: self.edges[e].len,
            outer: self.edges[e].outer,
        })
    }
}

impl SiteIndex {
    /// Indexes the polygons; `floor_height_m` sets z = level × floor height.
    pub fn new(polygons: &[SitePolygon], floor_height_m: f64) -> SiteIndex {
        SiteIndex::with_walls(polygons, None, floor_height_m)
    }

    /// Like [`SiteIndex::new`] but with explicit wall segments `(level, a, b)` (e.g. the map's
    /// de-duplicated, door-cut walls) instead of the area edges.
    pub fn with_walls(
        polygons: &[SitePolygon],
        walls: Option<&[(i32, P2, P2)]>,
        floor_height_m: f64,
    ) -> SiteIndex {
        let mut lv: Vec<i32> = polygons.iter().map(|p| p.level).collect();
        lv.sort_unstable();
        lv.dedup();
        let levels = lv
            .into_iter()
            .map(|l| {
                let w = walls.map(|w| {
                    w.iter()
                        .filter(|x| x.0 == l)
                        .map(|x| (x.1, x.2))
                        .collect::<Vec<_>>()
                });
                LevelIndex::build(l, polygons.iter().filter(|p| p.level == l).collect(), w)
            })
            .collect();
        SiteIndex {
            levels,
            floor_height_m,
            to_wgs84: None,
        }
    }

    /// Attaches the map frame's local→WGS84 conversion so fixes carry lat/lon.
    pub fn with_wgs84(mut self, f: ToWgs84) -> SiteIndex {
        self.to_wgs84 = Some(f);
        self
    }

    /// (lat, lon) of a local point, when a frame is attached.
    pub fn wgs84(&self, p: P2) -> Option<(f64, f64)> {
        self.to_wgs84.as_ref().map(|f| f(p))
    }

    fn level(&self, level: i32) -> Option<&LevelIndex> {
        self.levels.iter().find(|l| l.level == level)
    }

    /// Name of the innermost (smallest) area containing `p` on `level`.
    pub fn area_name(&self, level: i32, p: P2) -> Option<&str> {
        let l = self.level(level)?;
        l.polys
            .iter()
            .filter(|a| a.contains(p))
            .min_by(|a, b| a.area.total_cmp(&b.area))
            .and_then(|a| a.name.as_deref())
    }

    /// The nearest wall the segment a→b crosses on `level` (the paper's wall rule).
    pub fn first_hit(&self, level: i32, a: P2, b: P2) -> Option<WallHit> {
        self.level(level)?.first_hit(a, b)
    }

    /// Indices of building outlines on `level` containing `p` (the paper's oracle building).
    pub fn outlines_containing(&self, level: i32, p: P2) -> Vec<usize> {
        let Some(l) = self.level(level) else {
            return Vec::new();
        };
        l.outlines
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                let poly = &l.polys[**o];
                poly.contains(p) || poly.boundary_dist(p).0 < 1e-6
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// Names and areas (m²) of the building outlines on `level` (diagnostics).
    pub fn outline_info(&self, level: i32) -> Vec<(Option<String>, f64)> {
        self.level(level).map_or(Vec::new(), |l| {
            l.outlines
                .iter()
                .map(|&o| (l.polys[o].name.clone(), l.polys[o].area))
                .collect()
        })
    }

    /// Area centroid of outline `i` on `level`.
    pub fn outline_centroid(&self, level: i32, i: usize) -> Option<P2> {
        let l = self.level(level)?;
        let pts = &l.polys[*l.outlines.get(i)?].pts;
        let n = pts.len();
        let (mut cx, mut cy, mut a2) = (0.0, 0.0, 0.0);
        for k in 0..n {
            let (p, q) = (pts[k], pts[(k + 1) % n]);
            let c = p[0] * q[1] - q[0] * p[1];
            a2 += c;
            cx += (p[0] + q[0]) * c;
            cy += (p[1] + q[1]) * c;
        }
        (a2.abs() > 1e-12).then(|| [cx / (3.0 * a2), cy / (3.0 * a2)])
    }

    /// Number of building outlines on `level`.
    pub fn outline_count(&self, level: i32) -> usize {
        self.level(level).map_or(0, |l| l.outlines.len())
    }

    /// Whether `p` is inside one of the chosen outlines (all when `which` is empty).
    pub fn in_outlines(&self, level: i32, which: &[usize], p: P2) -> bool {
        let Some(l) = self.level(level) else {
            return false;
        };
        let check = |i: usize| l.outlines.get(i).is_some_and(|&o| l.polys[o].contains(p));
        if which.is_empty() {
            (0..l.outlines.len()).any(check)
        } else {
            which.iter().any(|&i| check(i))
        }
    }

    /// Nearest point on the boundary of the chosen outlines and its distance.
    pub fn nearest_in_outlines(&self, level: i32, which: &[usize], p: P2) -> Option<(f64, P2)> {
        let l = self.level(level)?;
        let idx: Vec<usize> = if which.is_empty() {
            (0..l.outlines.len()).collect()
        } else {
            which.to_vec()
        };
        idx.iter()
            .filter_map(|&i| l.outlines.get(i))
            .map(|&o| l.polys[o].boundary_dist(p))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Bounding box of the chosen outlines.
    pub fn outlines_bounds(&self, level: i32, which: &[usize]) -> Option<(P2, P2)> {
        let l = self.level(level)?;
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for (i, &o) in l.outlines.iter().enumerate() {
            if which.is_empty() || which.contains(&i) {
                for k in 0..2 {
                    min[k] = min[k].min(l.polys[o].min[k]);
                    max[k] = max[k].max(l.polys[o].max[k]);
                }
            }
        }
        (min[0] <= max[0]).then_some((min, max))
    }

    /// Number of indexed wall edges on `level` (diagnostics).
    pub fn wall_count(&self, level: i32) -> usize {
        self.level(level).map_or(0, |l| l.edges.len())
    }

    /// Floor height used for z.
    pub fn floor_height_m(&self) -> f64 {
        self.floor_height_m
    }
}

/// Which segments of an osmAG map count as walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WallSource {
    /// Every area edge (what the authors' code intersects).
    AreaEdges,
    /// The map's de-duplicated walls with doors cut out.
    MapWalls,
}

impl SiteIndex {
    /// Builds the site of an osmAG map (areas, walls, and its WGS84 frame).
    pub fn from_map(map: &osmag::Map, walls: WallSource) -> SiteIndex {
        let polys: Vec<SitePolygon> = map
            .areas()
            .iter()
            .filter(|a| a.valid)
            .map(|a| SitePolygon {
                level: a.level,
                name: a.name.clone(),
                polygon: a.polygon.clone(),
            })
            .collect();
        let w: Vec<(i32, P2, P2)> = map.walls().iter().map(|w| (w.level, w.a, w.b)).collect();
        let frame = *map.frame();
        let site = match walls {
            WallSource::AreaEdges => SiteIndex::new(&polys, map.level_z(1) - map.level_z(0)),
            WallSource::MapWalls => {
                SiteIndex::with_walls(&polys, Some(&w), map.level_z(1) - map.level_z(0))
            }
        };
        site.with_wgs84(Box::new(move |p| frame.to_wgs84(p)))
    }
}

impl Geometry for SiteIndex {
    fn crossings(&self, level: i32, a: P2, b: P2) -> usize {
        self.level(level).map_or(0, |l| l.crossings(a, b))
    }
    fn crossed_wall_ids(&self, level: i32, a: P2, b: P2, out: &mut Vec<u64>) {
        if let Some(l) = self.level(level) {
            l.crossed_ids(a, b, out);
        }
    }
    fn level_z(&self, level: i32) -> f64 {
        f64::from(level) * self.floor_height_m
    }
    fn is_indoors(&self, level: i32, p: P2) -> bool {
        self.level(level)
            .is_some_and(|l| l.polys.iter().any(|a| a.contains(p)))
    }
    fn levels(&self) -> Vec<i32> {
        self.levels.iter().map(|l| l.level).collect()
    }
    fn bounds(&self, level: i32) -> Option<(P2, P2)> {
        let l = self.level(level)?;
        (!l.polys.is_empty()).then_some((l.min, l.max))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn rect(level: i32, name: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> SitePolygon {
        SitePolygon {
            level,
            name: Some(name.into()),
            polygon: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]],
        }
    }

    /// Brute-force reference for the indexed crossing count.
    fn brute(polys: &[SitePolygon], level: i32, a: P2, b: P2) -> usize {
        let mut seen = std::collections::HashSet::new();
        let q = |p: P2| ((p[0] * 100.0).round() as i64, (p[1] * 100.0).round() as i64);
        let mut n = 0;
        for p in polys.iter().filter(|p| p.level == level) {
            let pts = &p.polygon[..p.polygon.len() - 1];
            for i in 0..pts.len() {
                let (e0, e1) = (pts[i], pts[(i + 1) % pts.len()]);
                let k = if q(e0) < q(e1) {
                    (q(e0), q(e1))
                } else {
                    (q(e1), q(e0))
                };
                if seen.insert(k) && seg_hit(a, b, e0, e1).is_some() {
                    n += 1;
                }
            }
        }
        n
    }

    fn site() -> (Vec<SitePolygon>, SiteIndex) {
        let polys = vec![
            rect(1, "hall", 0.0, 0.0, 30.0, 10.0),
            rect(1, "room-a", 0.0, 0.0, 10.0, 10.0),
            rect(1, "room-b", 10.0, 0.0, 20.0, 10.0),
            rect(1, "other-building", 50.0, 0.0, 60.0, 10.0),
            rect(2, "hall2", 0.0, 0.0, 30.0, 10.0),
        ];
        let s = SiteIndex::new(&polys, 3.2);
        (polys, s)
    }

    #[test]
    fn areas_walls_and_outlines() {
        let (_, s) = site();
        assert_eq!(s.area_name(1, [5.0, 5.0]), Some("room-a"));
        assert_eq!(s.area_name(1, [25.0, 5.0]), Some("hall"));
        assert_eq!(s.area_name(1, [40.0, 5.0]), None);
        assert_eq!(s.crossings(1, [5.0, 5.0], [15.0, 5.0]), 1);
        assert_eq!(s.crossings(1, [5.0, 5.0], [25.0, 5.0]), 2);
        assert_eq!(s.crossings(1, [5.0, 5.0], [55.0, 5.0]), 4);
        assert_eq!(s.outline_count(1), 2);
        assert_eq!(s.outlines_containing(1, [5.0, 5.0]).len(), 1);
        let hit = s.first_hit(1, [5.0, 5.0], [25.0, 5.0]).unwrap();
        assert!((hit.dist_m - 5.0).abs() < 1e-9);
        assert!(
            hit.outer,
            "room wall touching the hall outline counts as outer"
        );
        assert!(s.is_indoors(2, [1.0, 1.0]) && !s.is_indoors(2, [40.0, 1.0]));
    }

    proptest::proptest! {
        #[test]
        fn index_matches_brute_force(ax in -5.0f64..65.0, ay in -5.0f64..15.0, bx in -5.0f64..65.0, by in -5.0f64..15.0) {
            let (polys, s) = site();
            let (a, b) = ([ax, ay], [bx, by]);
            proptest::prop_assert_eq!(s.crossings(1, a, b), brute(&polys, 1, a, b));
        }
    }
}
