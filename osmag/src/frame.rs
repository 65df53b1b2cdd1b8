//! Local east-north-up tangent frame on the WGS84 ellipsoid.
//!
//! `to_local` goes geodetic → ECEF → ENU and drops "up"; `to_wgs84` returns the point *on the
//! ellipsoid* whose ENU projection is the given (east, north), found by Newton iteration, so the
//! two are inverse to far below a millimetre anywhere on a campus.

use serde::Serialize;

const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;
const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// Metric frame around a map origin; the only way lat/lon becomes metres in this project.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LocalFrame {
    origin_lat: f64,
    origin_lon: f64,
    origin_ecef: [f64; 3],
    sin_lat: f64,
    cos_lat: f64,
    sin_lon: f64,
    cos_lon: f64,
}

/// Geodetic (degrees, metres above ellipsoid) → Earth-centred Earth-fixed metres.
fn geodetic_to_ecef(lat_deg: f64, lon_deg: f64, h: f64) -> [f64; 3] {
    let (sl, cl) = lat_deg.to_radians().sin_cos();
    let (so, co) = lon_deg.to_radians().sin_cos();
    let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
    [
        (n + h) * cl * co,
        (n + h) * cl * so,
        (n * (1.0 - WGS84_E2) + h) * sl,
    ]
}

impl LocalFrame {
    /// A frame whose (0, 0) is at `origin` (lat, lon in degrees).
    pub fn new(origin_lat: f64, origin_lon: f64) -> LocalFrame {
        let (sin_lat, cos_lat) = origin_lat.to_radians().sin_cos();
        let (sin_lon, cos_lon) = origin_lon.to_radians().sin_cos();
        LocalFrame {
            origin_lat,
            origin_lon,
            origin_ecef: geodetic_to_ecef(origin_lat, origin_lon, 0.0),
            sin_lat,
            cos_lat,
            sin_lon,
            cos_lon,
        }
    }

    /// The origin (lat, lon) in degrees, to record which frame results are expressed in.
    pub fn origin(&self) -> (f64, f64) {
        (self.origin_lat, self.origin_lon)
    }

    /// (east, north, up) metres of a geodetic point with height `h` above the ellipsoid.
    pub fn to_enu(&self, lat: f64, lon: f64, h: f64) -> [f64; 3] {
        let p = geodetic_to_ecef(lat, lon, h);
        let d = [
            p[0] - self.origin_ecef[0],
            p[1] - self.origin_ecef[1],
            p[2] - self.origin_ecef[2],
        ];
        let e = -self.sin_lon * d[0] + self.cos_lon * d[1];
        let n = -self.sin_lat * self.cos_lon * d[0] - self.sin_lat * self.sin_lon * d[1]
            + self.cos_lat * d[2];
        let u = self.cos_lat * self.cos_lon * d[0]
            + self.cos_lat * self.sin_lon * d[1]
            + self.sin_lat * d[2];
        [e, n, u]
    }

    /// (east, north) metres of a point on the ellipsoid, the planar map coordinates.
    pub fn to_local(&self, lat: f64, lon: f64) -> [f64; 2] {
        let [e, n, _] = self.to_enu(lat, lon, 0.0);
        [e, n]
    }

    /// (lat, lon) degrees of the ellipsoid point that `to_local` maps to `xy`.
    pub fn to_wgs84(&self, xy: [f64; 2]) -> (f64, f64) {
        // Start: tangent-plane point → ECEF → geodetic, then Newton on the 2×2 system
        // to_local(lat, lon) = xy using the local meridian / prime-vertical radii.
        let [e, n] = xy;
        let x = self.origin_ecef[0] - self.sin_lon * e - self.sin_lat * self.cos_lon * n;
        let y = self.origin_ecef[1] + self.cos_lon * e - self.sin_lat * self.sin_lon * n;
        let z = self.origin_ecef[2] + self.cos_lat * n;
        let (mut lat, mut lon) = ecef_to_geodetic(x, y, z);
        for _ in 0..4 {
            let [ce, cn] = self.to_local(lat, lon);
            let (de, dn) = (e - ce, n - cn);
            if de.abs() < 1e-10 && dn.abs() < 1e-10 {
                break;
            }
            let sl = lat.to_radians().sin();
            let w = (1.0 - WGS84_E2 * sl * sl).sqrt();
            let m = WGS84_A * (1.0 - WGS84_E2) / (w * w * w);
            let nr = WGS84_A / w;
            // Jacobian of (e, n) w.r.t. (lat, lon) in radians, numerically robust form:
            // near the origin it is diag(m, nr cos lat) rotated by the meridian convergence.
            let h = 1e-7_f64; // degrees
            let [e1, n1] = self.to_local(lat + h, lon);
            let [e2, n2] = self.to_local(lat, lon + h);
            let (a, b, c, d) = ((e1 - ce) / h, (e2 - ce) / h, (n1 - cn) / h, (n2 - cn) / h);
            let det = a * d - b * c;
            if !det.is_finite() || det.abs() < 1e-6 {
                // Degenerate (pole); fall back to the diagonal approximation.
                lat += (dn / m).to_degrees();
                lon += (de / (nr * lat.to_radians().cos().max(1e-12))).to_degrees();
                continue;
            }
            lat += (d * de - b * dn) / det;
            lon += (-c * de + a * dn) / det;
        }
        (lat, lon)
    }
}

/// ECEF metres → geodetic (degrees) by fixed-point iteration; converges to < 1e-12 rad near
/// the surface in a few steps.
fn ecef_to_geodetic(x: f64, y: f64, z: f64) -> (f64, f64) {
    let lon = y.atan2(x);
    let p = x.hypot(y);
    let mut lat = z.atan2(p * (1.0 - WGS84_E2));
    for _ in 0..8 {
        let sl = lat.sin();
        let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
        let h = if lat.cos().abs() > 1e-9 {
            p / lat.cos() - n
        } else {
            z.abs() - n * (1.0 - WGS84_E2)
        };
        let next = z.atan2(p * (1.0 - WGS84_E2 * n / (n + h)));
        if (next - lat).abs() < 1e-14 {
            lat = next;
            break;
        }
        lat = next;
    }
    (lat.to_degrees(), lon.to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_maps_to_zero_and_back() {
        let f = LocalFrame::new(31.179, 121.590);
        let p = f.to_local(31.179, 121.590);
        assert!(p[0].abs() < 1e-9 && p[1].abs() < 1e-9);
    }

    #[test]
    fn round_trip_is_sub_millimetre_over_a_campus() {
        let f = LocalFrame::new(31.179, 121.590);
        for &(dx, dy) in &[
            (0.0, 0.0),
            (150.0, -80.0),
            (-500.0, 700.0),
            (1000.0, 1000.0),
        ] {
            let (lat, lon) = f.to_wgs84([dx, dy]);
            let back = f.to_local(lat, lon);
            assert!((back[0] - dx).abs() < 1e-6, "{back:?} vs {dx}");
            assert!((back[1] - dy).abs() < 1e-6, "{back:?} vs {dy}");
        }
    }

    #[test]
    fn metres_per_degree_match_the_ellipsoid() {
        // Independent check against the closed-form meridian (M) and prime-vertical (N) radii:
        // at 31.179° N, 0.001° of latitude is M·π/180·0.001 ≈ 110.8725 m, of longitude
        // N·cos φ·π/180·0.001 ≈ 95.3254 m. Chord vs arc differs by < 1 µm at this size.
        let phi = 31.179_f64.to_radians();
        let w = (1.0 - WGS84_E2 * phi.sin().powi(2)).sqrt();
        let m = WGS84_A * (1.0 - WGS84_E2) / (w * w * w);
        let n = WGS84_A / w;
        let f = LocalFrame::new(31.179, 121.590);
        let north = f.to_local(31.179 + 0.001, 121.590);
        let east = f.to_local(31.179, 121.590 + 0.001);
        assert!(
            (north[1] - m * 0.001_f64.to_radians()).abs() < 1e-4,
            "{north:?}"
        );
        assert!(
            (east[0] - n * phi.cos() * 0.001_f64.to_radians()).abs() < 1e-4,
            "{east:?}"
        );
        assert!((north[1] - 110.8725).abs() < 1e-3 && (east[0] - 95.3254).abs() < 1e-3);
        assert!(north[0].abs() < 1e-6);
    }
}
