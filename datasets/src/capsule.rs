//! The bounding capsule of a bounded primitive, for the renderer's tile and pixel culls.

use crate::ray_table::NormRect;
use crate::scene::Shape;
use nalgebra::{Isometry3, Point3, Vector3};
use vservo_calib::MIN_DEPTH_M;

/// A capsule (the points within `radius` of the segment `a`-`b`, camera frame) that contains a
/// bounded primitive: the segment runs along the longest local half-extent `h_k` of its box
/// (`±h_k`), the radius is the norm of the other two half-extents, so the capsule contains the
/// box and the shape.
///
/// Tile test. Every sphere of the capsule has its centre `C` on the segment and, when both ends
/// are more than `radius` in front of the camera, `C_z ≥ z_min = min(a_z, b_z) > radius`. A ray
/// `p = (x, y, 1)` meets the sphere only if `|p × C| ≤ radius |p|`; with `p = C / C_z + δ` (`δ`
/// in the normalised plane, so `|δ × C| ≥ |δ| C_z`) that gives `|δ| ≤ radius |p| / C_z`. The
/// projected centres `C / C_z` lie on the projected segment, so a ray of the tile rectangle hits
/// the primitive only if its normalised point is within `radius · max|p| / z_min` of the projected
/// segment. A tile whose centre is farther than that plus its half-diagonal is skipped.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Capsule {
    /// Projected segment ends on the normalised plane.
    a: [f64; 2],
    b: [f64; 2],
    /// `radius / z_min`.
    radius_over_z: f64,
}

impl Capsule {
    pub(crate) fn new(shape: &Shape, cam_from_prim: &Isometry3<f64>) -> Option<Capsule> {
        let h = shape.local_half_extents_m()?;
        let k = (0..3).max_by(|&i, &j| h[i].total_cmp(&h[j]))?;
        let radius = (0..3)
            .filter(|&i| i != k)
            .map(|i| h[i] * h[i])
            .sum::<f64>()
            .sqrt();
        let mut end = Vector3::zeros();
        end[k] = h[k];
        let pa = cam_from_prim * Point3::from(end);
        let pb = cam_from_prim * Point3::from(-end);
        let z_min = pa.z.min(pb.z);
        // The camera centre well outside every sphere of the capsule.
        if !(z_min > radius * (1.0 + 1e-6) + MIN_DEPTH_M) || !radius.is_finite() {
            return None;
        }
        Some(Capsule {
            a: [pa.x / pa.z, pa.y / pa.z],
            b: [pb.x / pb.z, pb.y / pb.z],
            radius_over_z: radius / z_min,
        })
    }

    /// False only when no ray of the normalised rectangle `r` can meet the capsule.
    pub(crate) fn may_hit(&self, r: &NormRect) -> bool {
        if !r.iter().all(|c| c.is_finite()) {
            return true;
        }
        let c = [0.5 * (r[0] + r[1]), 0.5 * (r[2] + r[3])];
        let half_diag = 0.5 * (r[1] - r[0]).hypot(r[3] - r[2]);
        let max_x = r[0].abs().max(r[1].abs());
        let max_y = r[2].abs().max(r[3].abs());
        let p_max = (1.0 + max_x * max_x + max_y * max_y).sqrt();
        let (ab, ac) = (
            [self.b[0] - self.a[0], self.b[1] - self.a[1]],
            [c[0] - self.a[0], c[1] - self.a[1]],
        );
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let s = if len2 > 0.0 {
            ((ab[0] * ac[0] + ab[1] * ac[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let dist = (ac[0] - s * ab[0]).hypot(ac[1] - s * ab[1]);
        let reach = self.radius_over_z * p_max + half_diag;
        // Relative margin against rounding.
        dist <= reach * (1.0 + 1e-6) + 1e-9
    }
}
