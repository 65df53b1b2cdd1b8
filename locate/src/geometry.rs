//! What the science needs to know about the building, as a trait so the solvers can be tested
//! on tiny hand-made geometries and run on real osmAG maps alike.

/// A point in the map's local metric frame (east, north), metres.
pub type P2 = [f64; 2];

/// The building as seen by the signal model and the solvers.
pub trait Geometry {
    /// Number of wall segments the straight segment a→b crosses on `level`.
    fn crossings(&self, level: i32, a: P2, b: P2) -> usize;
    /// Appends an identity for each wall a→b crosses on `level` (as many as `crossings`), so
    /// per-wall properties — the simulator's fixed attenuation of each wall — can be keyed on it.
    fn crossed_wall_ids(&self, level: i32, a: P2, b: P2, out: &mut Vec<u64>);
    /// Height (z, metres) of a device on `level`: level × floor height.
    fn level_z(&self, level: i32) -> f64;
    /// Whether `p` lies inside some area of `level` (a map prior for the solvers).
    fn is_indoors(&self, level: i32, p: P2) -> bool;
    /// The levels the map has, ascending.
    fn levels(&self) -> Vec<i32>;
    /// Axis-aligned bounds (min, max) of `level`'s areas, if it has any.
    fn bounds(&self, level: i32) -> Option<(P2, P2)>;
}

/// The real building: an osmAG map seen through the `Geometry` trait (its wall index counts
/// de-duplicated, door-cut walls).
#[derive(Debug, Clone, Copy)]
pub struct MapGeometry<'a>(pub &'a osmag::Map);

impl Geometry for MapGeometry<'_> {
    fn crossings(&self, level: i32, a: P2, b: P2) -> usize {
        self.0.crossings(level, a, b)
    }
    fn crossed_wall_ids(&self, level: i32, a: P2, b: P2, out: &mut Vec<u64>) {
        out.extend(
            self.0
                .crossed_walls(level, a, b)
                .into_iter()
                .map(|w| u64::from(w.0)),
        );
    }
    fn level_z(&self, level: i32) -> f64 {
        self.0.level_z(level)
    }
    fn is_indoors(&self, level: i32, p: P2) -> bool {
        self.0.is_indoors(level, p)
    }
    fn levels(&self) -> Vec<i32> {
        self.0.levels().to_vec()
    }
    fn bounds(&self, level: i32) -> Option<(P2, P2)> {
        self.0.bounds(level)
    }
}

/// A radio link between an AP and a pose as eq. 1 sees it: 3D distance, walls crossed on a
/// shared level, floors between them. Cross-floor links count floors only (the walls of two
/// levels along a slanted path are not in a 2D map); the simulator uses the same rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// 3D distance, m (z from `level_z`).
    pub d: f64,
    /// Walls crossed (same level only; 0 across floors).
    pub walls: usize,
    /// Number of floors between AP and pose.
    pub floors: u32,
}

/// Computes the link between an AP at (`ap`, `ap_level`) and a pose at (`pose`, `pose_level`).
pub fn link<G: Geometry + ?Sized>(g: &G, ap: P2, ap_level: i32, pose: P2, pose_level: i32) -> Link {
    let dz = g.level_z(ap_level) - g.level_z(pose_level);
    let dx = ap[0] - pose[0];
    let dy = ap[1] - pose[1];
    let d = (dx * dx + dy * dy + dz * dz).sqrt();
    if ap_level == pose_level {
        Link {
            d,
            walls: g.crossings(ap_level, ap, pose),
            floors: 0,
        }
    } else {
        Link {
            d,
            walls: 0,
            floors: ap_level.abs_diff(pose_level),
        }
    }
}

/// A hand-made building: wall segments and area polygons per level. Tests, benchmarks and the
/// simulator's unit tests use it where a real osmAG map would be overkill.
#[derive(Debug, Clone, Default)]
pub struct SegmentGeometry {
    /// Wall segments as (level, a, b).
    pub walls: Vec<(i32, P2, P2)>,
    /// Indoor areas as (level, polygon).
    pub areas: Vec<(i32, Vec<P2>)>,
    /// Height of one floor, m.
    pub floor_height_m: f64,
}

impl SegmentGeometry {
    /// A building whose areas' edges are its walls (as osmAG area boundaries are).
    pub fn from_areas(areas: Vec<(i32, Vec<P2>)>, floor_height_m: f64) -> SegmentGeometry {
        let mut walls = Vec::new();
        for (level, poly) in &areas {
            for i in 0..poly.len() {
                let a = poly[i];
                let b = poly[(i + 1) % poly.len()];
                if a != b {
                    walls.push((*level, a, b));
                }
            }
        }
        SegmentGeometry {
            walls,
            areas,
            floor_height_m,
        }
    }
}

/// Whether segments p1p2 and q1q2 properly intersect (touching at an end counts once per wall).
pub fn segments_cross(p1: P2, p2: P2, q1: P2, q2: P2) -> bool {
    fn orient(a: P2, b: P2, c: P2) -> f64 {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    }
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 <= 0.0) || (d3 < 0.0 && d4 >= 0.0))
}

/// Even-odd point-in-polygon test (the map crate's, so both crates agree on boundaries).
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    osmag::geom::point_in_ring(poly, p)
}

impl Geometry for SegmentGeometry {
    fn crossings(&self, level: i32, a: P2, b: P2) -> usize {
        self.walls
            .iter()
            .filter(|(l, p, q)| *l == level && segments_cross(a, b, *p, *q))
            .count()
    }

    fn crossed_wall_ids(&self, level: i32, a: P2, b: P2, out: &mut Vec<u64>) {
        out.extend(
            self.walls
                .iter()
                .enumerate()
                .filter(|(_, (l, p, q))| *l == level && segments_cross(a, b, *p, *q))
                .map(|(i, _)| i as u64),
        );
    }

    fn level_z(&self, level: i32) -> f64 {
        f64::from(level) * self.floor_height_m
    }

    fn is_indoors(&self, level: i32, p: P2) -> bool {
        self.areas
            .iter()
            .any(|(l, poly)| *l == level && point_in_polygon(p, poly))
    }

    fn levels(&self) -> Vec<i32> {
        let mut v: Vec<i32> = self.areas.iter().map(|(l, _)| *l).collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    fn bounds(&self, level: i32) -> Option<(P2, P2)> {
        let mut it = self
            .areas
            .iter()
            .filter(|(l, _)| *l == level)
            .flat_map(|(_, p)| p.iter());
        let first = *it.next()?;
        let (mut lo, mut hi) = (first, first);
        for p in it {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        Some((lo, hi))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn two_rooms() -> SegmentGeometry {
        SegmentGeometry::from_areas(
            vec![
                (1, vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]),
                (
                    1,
                    vec![[10.0, 0.0], [20.0, 0.0], [20.0, 10.0], [10.0, 10.0]],
                ),
            ],
            3.2,
        )
    }

    #[test]
    fn shared_wall_is_crossed_once_per_area_edge() {
        let g = two_rooms();
        // The shared edge exists twice (one per room), as in osmAG where each area owns its
        // boundary.
        assert_eq!(g.crossings(1, [5.0, 5.0], [15.0, 5.0]), 2);
        assert_eq!(g.crossings(1, [2.0, 5.0], [8.0, 5.0]), 0);
        assert_eq!(g.crossings(2, [5.0, 5.0], [15.0, 5.0]), 0);
    }

    #[test]
    fn link_counts_floors_across_levels() {
        let g = two_rooms();
        let l = link(&g, [5.0, 5.0], 1, [5.0, 5.0], 2);
        assert_eq!(l.floors, 1);
        assert_eq!(l.walls, 0);
        assert!((l.d - 3.2).abs() < 1e-12);
        assert!(g.is_indoors(1, [15.0, 2.0]));
        assert!(!g.is_indoors(1, [25.0, 2.0]));
        assert_eq!(g.bounds(1), Some(([0.0, 0.0], [20.0, 10.0])));
    }
}
