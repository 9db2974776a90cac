//! Poses, skew matrices and the 6×6 velocity twist transform.
//!
//! Poses are `nalgebra::Isometry3<f64>`, named `b_from_a`: the transform that maps coordinates
//! expressed in frame `a` to coordinates in frame `b` (ViSP writes it bMa). Twists are 6-vectors
//! `[v; ω]`, linear velocity first, in m/s and rad/s.

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3, Vector6};

/// Skew-symmetric matrix `[t]×` such that `[t]× w = t × w`.
pub fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// The velocity twist transform `W` of Eq. 20 of dual-arm-multicamera-ibvs.
///
/// `W = [[R, [t]× R], [0, R]]` with `(R, t)` taken from `b_from_a`. It maps a twist expressed in
/// frame `a` and referenced at the origin of `a` to the same rigid motion expressed in frame `b`
/// and referenced at the origin of `b`: `v_b = W v_a` (ViSP's vpVelocityTwistMatrix).
pub fn twist_transform(b_from_a: &Isometry3<f64>) -> Matrix6<f64> {
    let r = b_from_a.rotation.to_rotation_matrix().into_inner();
    let t = b_from_a.translation.vector;
    let mut w = Matrix6::zeros();
    w.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    w.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&t) * r));
    w.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    w
}

/// Moves the reference point of a twist: given the twist `[v_p; ω]` of a body at point `p`
/// (both expressed in the same frame), returns `[v_o; ω]`, the velocity of the body point that
/// coincides with the frame origin `o`: `v_o = v_p + ω × (o - p) = v_p - ω × p`.
pub fn twist_at_origin(twist_at_p: &Vector6<f64>, p: &Vector3<f64>) -> Vector6<f64> {
    let v = Vector3::new(twist_at_p[0], twist_at_p[1], twist_at_p[2]);
    let w = Vector3::new(twist_at_p[3], twist_at_p[4], twist_at_p[5]);
    let vo = v - w.cross(p);
    Vector6::new(vo.x, vo.y, vo.z, w.x, w.y, w.z)
}

/// Angle of the rotation between two poses (degrees) and the distance between their origins (m).
pub fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};
    use proptest::prelude::*;

    fn pose(t: [f64; 3], r: [f64; 3]) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2])),
        )
    }

    #[test]
    fn skew_is_cross_product() {
        let t = Vector3::new(1.0, -2.0, 3.5);
        let w = Vector3::new(-0.3, 0.7, 2.0);
        assert!((skew(&t) * w - t.cross(&w)).norm() < 1e-12);
    }

    proptest! {
        /// Twist transform against differentiating a moving point: a body moving with twist v_a
        /// (in frame a, at a's origin) for a small time dt moves a point p; seen in frame b the
        /// point's velocity must match the twist W v_a applied at the point's b coordinates.
        #[test]
        fn twist_transform_matches_moving_point(
            t in prop::array::uniform3(-2.0f64..2.0), r in prop::array::uniform3(-1.5f64..1.5),
            v in prop::array::uniform6(-1.0f64..1.0), p in prop::array::uniform3(-1.0f64..1.0))
        {
            let b_from_a = pose(t, r);
            let va = Vector6::from_row_slice(&v);
            let vb = twist_transform(&b_from_a) * va;
            let p_a = Point3::new(p[0], p[1], p[2]);
            // Exact rigid motion of the point over dt in frame a: p(dt) = exp(dt ξ) p.
            let dt = 1e-6;
            let motion = |dt: f64| {
                let lin = Vector3::new(va[0], va[1], va[2]);
                let ang = Vector3::new(va[3], va[4], va[5]);
                // first-order exact for the derivative at 0: p' = v + ω × p
                Point3::from(p_a.coords + dt * (lin + ang.cross(&p_a.coords)))
            };
            let pb0 = b_from_a * motion(-dt);
            let pb1 = b_from_a * motion(dt);
            let vel_fd = (pb1 - pb0) / (2.0 * dt);
            let p_b = b_from_a * p_a;
            let lin_b = Vector3::new(vb[0], vb[1], vb[2]);
            let ang_b = Vector3::new(vb[3], vb[4], vb[5]);
            let vel_twist = lin_b + ang_b.cross(&p_b.coords);
            prop_assert!((vel_fd - vel_twist).norm() < 1e-6, "fd {vel_fd} twist {vel_twist}");
        }

        #[test]
        fn twist_at_origin_keeps_point_velocity(
            v in prop::array::uniform6(-1.0f64..1.0), p in prop::array::uniform3(-1.0f64..1.0),
            q in prop::array::uniform3(-1.0f64..1.0))
        {
            let tw = Vector6::from_row_slice(&v);
            let p = Vector3::from_row_slice(&p);
            let q = Vector3::from_row_slice(&q);
            let ang = Vector3::new(v[3], v[4], v[5]);
            let at_o = twist_at_origin(&tw, &p);
            // velocity of any point q computed from either reference point agrees
            let from_p = Vector3::new(v[0], v[1], v[2]) + ang.cross(&(q - p));
            let from_o = Vector3::new(at_o[0], at_o[1], at_o[2]) + ang.cross(&q);
            prop_assert!((from_p - from_o).norm() < 1e-12);
        }
    }
}
