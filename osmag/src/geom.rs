//! Small exact-as-possible 2D predicates shared by walls, the index and point queries.

/// Twice the signed area of triangle (a, b, c); > 0 when c is left of a→b.
#[inline]
pub fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Signed polygon area (shoelace), positive for counter-clockwise rings; ring is open.
pub fn signed_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + 1) % n];
        s += a[0] * b[1] - b[0] * a[1];
    }
    s / 2.0
}

/// Even-odd point-in-polygon on an open ring (boundary points may go either way).
pub fn point_in_ring(ring: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = ring.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Whether query segment a→b crosses wall segment p–q, under the project's counting rule.
///
/// Rule (symbolic perturbation, so split walls and shared corners are counted consistently):
/// a wall endpoint lying exactly on the query line counts as being on the right side of the
/// line directed from the query's lexicographically smaller end (so the answer does not
/// depend on the query's direction). Hence a query passing exactly through the joint of two
/// collinear wall pieces crosses exactly one, and one grazing a corner crosses 0 or 2 (as an
/// infinitesimally shifted line would). A query endpoint lying exactly on a wall's line does
/// not cross that wall (a point on a wall is on neither side), and a query running along a
/// wall does not cross it.
#[inline]
pub fn crosses(a: [f64; 2], b: [f64; 2], p: [f64; 2], q: [f64; 2]) -> bool {
    let (a, b) = if (b[0], b[1]) < (a[0], a[1]) {
        (b, a)
    } else {
        (a, b)
    };
    let op = orient(a, b, p) > 0.0;
    let oq = orient(a, b, q) > 0.0;
    if op == oq {
        return false;
    }
    let oa = orient(p, q, a);
    let ob = orient(p, q, b);
    (oa > 0.0 && ob < 0.0) || (oa < 0.0 && ob > 0.0)
}

/// Whether segments a–b and c–d intersect at all (touching counts); for self-intersection tests.
pub fn segments_touch(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2], o: f64| {
        o == 0.0
            && r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    on(c, d, a, d1) || on(c, d, b, d2) || on(a, b, c, d3) || on(a, b, d, d4)
}

/// Euclidean distance.
#[inline]
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Parameter t of the projection of p on line a→b (0 at a, 1 at b) and the distance to the line.
pub fn project(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> (f64, f64) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    if l2 == 0.0 {
        return (0.0, dist(a, p));
    }
    let t = ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2;
    let off = orient(a, b, p).abs() / l2.sqrt();
    (t, off)
}

/// Point at parameter t on a→b.
#[inline]
pub fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// Slab test: does segment a→b touch the box [lo, hi]? Used to prune Bvh nodes.
pub fn segment_hits_box(a: [f64; 2], b: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> bool {
    let mut t0 = 0.0_f64;
    let mut t1 = 1.0_f64;
    for k in 0..2 {
        let d = b[k] - a[k];
        if d == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let inv = 1.0 / d;
            let mut ta = (lo[k] - a[k]) * inv;
            let mut tb = (hi[k] - a[k]) * inv;
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// A query segment prepared for many box tests (reciprocal direction computed once).
#[derive(Debug, Clone, Copy)]
pub struct SegmentProbe {
    a: [f64; 2],
    d: [f64; 2],
    inv: [f64; 2],
}

impl SegmentProbe {
    /// Prepares a→b.
    pub fn new(a: [f64; 2], b: [f64; 2]) -> SegmentProbe {
        let d = [b[0] - a[0], b[1] - a[1]];
        SegmentProbe {
            a,
            d,
            inv: [1.0 / d[0], 1.0 / d[1]],
        }
    }

    /// Same answer as [`segment_hits_box`], without divisions.
    #[inline]
    pub fn hits_box(&self, lo: [f64; 2], hi: [f64; 2]) -> bool {
        let mut t0 = 0.0_f64;
        let mut t1 = 1.0_f64;
        for k in 0..2 {
            if self.d[k] == 0.0 {
                if self.a[k] < lo[k] || self.a[k] > hi[k] {
                    return false;
                }
            } else {
                let mut ta = (lo[k] - self.a[k]) * self.inv[k];
                let mut tb = (hi[k] - self.a[k]) * self.inv[k];
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_rule_counts_split_walls_once() {
        // Wall along x = 0 split at (0, 0); query along y = 0 through the joint.
        let a = [-1.0, 0.0];
        let b = [1.0, 0.0];
        let n = [
            crosses(a, b, [0.0, -1.0], [0.0, 0.0]),
            crosses(a, b, [0.0, 0.0], [0.0, 1.0]),
        ]
        .iter()
        .filter(|&&x| x)
        .count();
        assert_eq!(n, 1);
        // Running along a wall is not a crossing; ending on a wall is not a crossing.
        assert!(!crosses([0.0, -2.0], [0.0, 2.0], [0.0, -1.0], [0.0, 1.0]));
        assert!(!crosses([-1.0, 0.5], [0.0, 0.5], [0.0, -1.0], [0.0, 1.0]));
        assert!(crosses([-1.0, 0.5], [1.0, 0.5], [0.0, -1.0], [0.0, 1.0]));
        assert!(!crosses([-1.0, 2.5], [1.0, 2.5], [0.0, -1.0], [0.0, 1.0]));
        // Direction never matters, even through a wall endpoint.
        for (a, b) in [([-1.0, -1.0], [1.0, 1.0]), ([-1.0, 1.0], [1.0, -1.0])] {
            for (p, q) in [
                ([0.0, 0.0], [0.0, 1.0]),
                ([0.0, 0.0], [0.0, -1.0]),
                ([0.0, 0.0], [1.0, 0.0]),
            ] {
                assert_eq!(crosses(a, b, p, q), crosses(b, a, p, q));
            }
        }
        // A corner grazed from outside: both pieces or none, never one.
        let corner = [[0.0, 1.0], [0.0, 0.0], [1.0, 0.0]];
        for (a, b) in [([-1.0, 1.0], [1.0, -1.0]), ([1.0, -1.0], [-1.0, 1.0])] {
            let n = usize::from(crosses(a, b, corner[0], corner[1]))
                + usize::from(crosses(a, b, corner[1], corner[2]));
            assert!(n == 0 || n == 2, "{n}");
        }
    }

    #[test]
    fn point_in_ring_and_area() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!((signed_area(&sq) - 4.0).abs() < 1e-12);
        assert!(point_in_ring(&sq, [1.0, 1.0]));
        assert!(!point_in_ring(&sq, [3.0, 1.0]));
        assert!(segment_hits_box(
            [-1.0, 1.0],
            [3.0, 1.0],
            [0.0, 0.0],
            [2.0, 2.0]
        ));
        assert!(!segment_hits_box(
            [-1.0, 3.0],
            [3.0, 3.5],
            [0.0, 0.0],
            [2.0, 2.0]
        ));
        // The prepared probe agrees with the plain slab test, axis-parallel cases included.
        let boxes = [
            ([0.0, 0.0], [2.0, 2.0]),
            ([1.0, 1.0], [1.0, 3.0]),
            ([-1.0, 0.5], [0.0, 0.5]),
        ];
        let segs = [
            ([-1.0, 1.0], [3.0, 1.0]),
            ([1.0, -1.0], [1.0, 4.0]),
            ([-2.0, -2.0], [3.0, 3.0]),
            ([-1.0, 0.5], [-1.0, 0.5]),
            ([5.0, 5.0], [6.0, 7.0]),
        ];
        let mut hits = 0;
        for (lo, hi) in boxes {
            for (a, b) in segs {
                let h = segment_hits_box(a, b, lo, hi);
                assert_eq!(
                    SegmentProbe::new(a, b).hits_box(lo, hi),
                    h,
                    "{a:?}→{b:?} {lo:?}"
                );
                hits += usize::from(h);
            }
        }
        assert!(hits >= 5, "{hits}");
    }
}
