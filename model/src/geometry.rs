//! Where the chair is: its pose in the ramp plane, and that plane in the world.
//!
//! The paper's Eq. 1 projects the speed onto the horizontal with `cos(φ)`
//! whatever the heading, which only holds when driving along the fall line.
//! Here the chair moves on the inclined plane itself (`docs/model.md`, Eq. 1'):
//! the pose `(x_p, y_p, ψ)` is planar and exact, and the world position is the
//! plane's embedding. On flat ground the two coincide.

use serde::{Deserialize, Serialize};

/// The ground: a plane tilted by `slope_rad` whose steepest ascent points
/// along `uphill_direction_rad` (measured in the plane from its x axis).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ground {
    /// Slope angle φ of the ramp, rad, in `[0, π/2)`.
    pub slope_rad: f64,
    /// Direction of steepest ascent in the plane's own coordinates, rad.
    pub uphill_direction_rad: f64,
}

impl Ground {
    /// Flat ground.
    pub const FLAT: Ground = Ground { slope_rad: 0.0, uphill_direction_rad: 0.0 };

    /// A ramp of `slope_deg` rising along `uphill_direction_deg`.
    pub fn from_degrees(slope_deg: f64, uphill_direction_deg: f64) -> Ground {
        Ground { slope_rad: slope_deg.to_radians(), uphill_direction_rad: uphill_direction_deg.to_radians() }
    }

    /// `(sin φ, cos φ)`.
    #[inline]
    pub fn sin_cos(&self) -> (f64, f64) {
        self.slope_rad.sin_cos()
    }

    /// The chair's pitch and roll on this ground with heading `heading_rad`,
    /// as an inclinometer fixed to the chassis would read them: pitch positive
    /// nose up, roll positive right side down (ISO 8855). Returns
    /// `(pitch_rad, roll_rad)`.
    #[inline]
    pub fn pitch_roll(&self, heading_rad: f64) -> (f64, f64) {
        let (s, _) = self.sin_cos();
        let rel = heading_rad - self.uphill_direction_rad;
        let (sr, cr) = rel.sin_cos();
        ((s * cr).asin(), (-s * sr).asin())
    }
}

/// The chair's pose in the ramp plane: P0 at `(x_plane_m, y_plane_m)`, heading
/// `heading_rad` (unwrapped, counter-clockwise positive seen from above).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// x of P0 in the ramp plane, m.
    pub x_plane_m: f64,
    /// y of P0 in the ramp plane, m.
    pub y_plane_m: f64,
    /// Heading ψ in the plane, rad (not wrapped).
    pub heading_rad: f64,
}

impl Pose {
    /// P0 in world coordinates `(x, y, z)`, m: the plane rotated about its
    /// horizontal axis perpendicular to the uphill direction.
    #[inline]
    pub fn world(&self, ground: &Ground) -> [f64; 3] {
        let (sa, ca) = ground.uphill_direction_rad.sin_cos();
        let (sp, cp) = ground.sin_cos();
        // Along-slope and cross-slope coordinates in the plane.
        let s = self.x_plane_m * ca + self.y_plane_m * sa;
        let t = -self.x_plane_m * sa + self.y_plane_m * ca;
        let horizontal = s * cp;
        [horizontal * ca - t * sa, horizontal * sa + t * ca, s * sp]
    }
}

/// The slope of the plane that best fits a 3-D trajectory, rad: the paper's
/// check `atan(Δz / Δxy)` (Section 3) generalised to any path.
///
/// The plane through the points' centroid is fitted by total least squares
/// (the normal is the covariance's eigenvector of least eigenvalue). When the
/// path is (nearly) a straight line the plane is not determined; the slope of
/// the line itself is returned, which is the least slope of any plane holding
/// the path. Returns `None` for fewer than two distinct points.
pub fn recovered_slope_rad(points: impl Iterator<Item = [f64; 3]> + Clone) -> Option<f64> {
    let mut n = 0.0;
    let mut c = [0.0; 3];
    for p in points.clone() {
        n += 1.0;
        for k in 0..3 {
            c[k] += p[k];
        }
    }
    if n < 2.0 {
        return None;
    }
    for v in &mut c {
        *v /= n;
    }
    let mut cov = [[0.0; 3]; 3];
    for p in points {
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += d[i] * d[j];
            }
        }
    }
    let (vals, vecs) = symmetric_eigen3(cov);
    // vals ascending; vecs[k] is the unit eigenvector of vals[k].
    if vals[2] <= 1e-18 {
        return None;
    }
    let direction = vecs[2];
    if vals[1] < 1e-6 * vals[2] {
        // A line: its own inclination.
        let h = direction[0].hypot(direction[1]);
        return Some(direction[2].abs().atan2(h));
    }
    let normal = vecs[0];
    let h = normal[0].hypot(normal[1]);
    Some(h.atan2(normal[2].abs()))
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations.
/// Returns the eigenvalues ascending and their unit eigenvectors.
fn symmetric_eigen3(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let cs = 1.0 / (t * t + 1.0).sqrt();
            let sn = t * cs;
            for k in 0..3 {
                let akp = a[k][p];
                let akq = a[k][q];
                a[k][p] = cs * akp - sn * akq;
                a[k][q] = sn * akp + cs * akq;
            }
            for k in 0..3 {
                let apk = a[p][k];
                let aqk = a[q][k];
                a[p][k] = cs * apk - sn * aqk;
                a[q][k] = sn * apk + cs * aqk;
            }
            for row in &mut v {
                let vp = row[p];
                let vq = row[q];
                row[p] = cs * vp - sn * vq;
                row[q] = sn * vp + cs * vq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = [a[idx[0]][idx[0]], a[idx[1]][idx[1]], a[idx[2]][idx[2]]];
    let col = |k: usize| [v[0][k], v[1][k], v[2][k]];
    (vals, [col(idx[0]), col(idx[1]), col(idx[2])])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_of_flat_ground_is_the_plane() {
        let p = Pose { x_plane_m: 3.0, y_plane_m: -2.0, heading_rad: 1.0 };
        let w = p.world(&Ground::FLAT);
        assert_eq!(w, [3.0, -2.0, 0.0]);
    }

    #[test]
    fn uphill_point_rises_by_sin_slope() {
        let g = Ground::from_degrees(4.0, 90.0);
        let p = Pose { x_plane_m: 0.0, y_plane_m: 10.0, heading_rad: 0.0 };
        let w = p.world(&g);
        assert!((w[2] - 10.0 * 4f64.to_radians().sin()).abs() < 1e-12);
        assert!((w[1] - 10.0 * 4f64.to_radians().cos()).abs() < 1e-12);
        assert!(w[0].abs() < 1e-12);
        // Cross-slope points stay at z = 0.
        let q = Pose { x_plane_m: 5.0, y_plane_m: 0.0, heading_rad: 0.0 };
        assert!(q.world(&g)[2].abs() < 1e-12);
    }

    #[test]
    fn pitch_and_roll_follow_the_heading() {
        let g = Ground::from_degrees(4.0, 0.0);
        let (p, r) = g.pitch_roll(0.0);
        assert!((p - 4f64.to_radians()).abs() < 1e-12 && r.abs() < 1e-12);
        let (p, r) = g.pitch_roll(std::f64::consts::PI);
        assert!((p + 4f64.to_radians()).abs() < 1e-12 && r.abs() < 1e-12);
        // Facing +y (left of uphill): the right side is downhill.
        let (p, r) = g.pitch_roll(std::f64::consts::FRAC_PI_2);
        assert!(p.abs() < 1e-12 && (r + 4f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn slope_from_a_plane_and_from_a_line() {
        let g = Ground::from_degrees(7.0, 30.0);
        let mut pts = Vec::new();
        for i in 0..50 {
            let a = i as f64 * 0.3;
            let pose = Pose { x_plane_m: 3.0 * a.cos() + a, y_plane_m: 2.0 * a.sin(), heading_rad: 0.0 };
            pts.push(pose.world(&g));
        }
        let s = recovered_slope_rad(pts.iter().copied()).unwrap();
        assert!((s.to_degrees() - 7.0).abs() < 1e-9, "{}", s.to_degrees());
        let line: Vec<_> = (0..20)
            .map(|i| Pose { x_plane_m: i as f64 * 0.1, y_plane_m: 0.0, heading_rad: 0.0 }.world(&Ground::from_degrees(4.0, 0.0)))
            .collect();
        let s = recovered_slope_rad(line.iter().copied()).unwrap();
        assert!((s.to_degrees() - 4.0).abs() < 1e-9);
        assert!(recovered_slope_rad([[1.0, 1.0, 1.0]].into_iter()).is_none());
    }
}
