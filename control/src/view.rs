//! Placing a camera: the look-at pose.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::error::{check_finite, ControlError, Result};

/// `cam_from_world` of a camera at `eye` looking at `target`, with the camera convention of
/// `vservo-calib` (x right, y down, z forward): z points from `eye` to `target`, and the world
/// direction `up` appears as image "up" (towards −v) — the camera's x is `z × up` (normalised) and
/// its y is `z × x`. Fails when an input is not finite, `eye == target`, or `up` is parallel to
/// the viewing direction.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>, up: Vector3<f64>) -> Result<Isometry3<f64>> {
    check_finite(
        "look_at eye, target and up",
        eye.coords
            .iter()
            .chain(target.coords.iter())
            .chain(up.iter()),
    )?;
    let forward = target - eye;
    let dist = forward.norm();
    if dist < 1e-12 {
        return Err(ControlError::InvalidInput {
            what: "look_at target".into(),
            problem: "coincides with the eye".into(),
        });
    }
    let z = forward / dist;
    let x_raw = z.cross(&up);
    if x_raw.norm() < 1e-9 * up.norm().max(1e-300) || up.norm() < 1e-12 {
        return Err(ControlError::InvalidInput {
            what: "look_at up".into(),
            problem: "is zero or parallel to the viewing direction".into(),
        });
    }
    let x = x_raw.normalize();
    let y = z.cross(&x);
    let world_from_cam_rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let world_from_cam = Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&world_from_cam_rot),
    );
    Ok(world_from_cam.inverse())
}

#[cfg(test)]
mod tests {
    use super::*;
    use vservo_calib::Camera;

    #[test]
    fn target_projects_to_centre_and_up_points_to_minus_v() {
        let cam = Camera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let eye = Point3::new(1.6, -0.7, 1.5);
        let target = Point3::new(0.5, -0.6, 1.2);
        let up = Vector3::z();
        let cam_from_world = look_at(eye, target, up).unwrap();
        let c = cam.project(&(cam_from_world * target)).unwrap();
        assert!((c.pixel.u_px - 320.0).abs() < 1e-9 && (c.pixel.v_px - 240.0).abs() < 1e-9);
        assert!((c.depth_m - (target - eye).norm()).abs() < 1e-12);
        let above = cam
            .project(&(cam_from_world * (target + 0.1 * up)))
            .unwrap();
        assert!(
            above.pixel.v_px < 240.0 - 10.0,
            "up should go to -v: {:?}",
            above.pixel
        );
        assert!((above.pixel.u_px - 320.0).abs() < 1e-6);
        // right-handed rotation
        let r = cam_from_world.rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let p = Point3::new(1.0, 2.0, 3.0);
        assert!(look_at(p, p, Vector3::z()).is_err());
        assert!(look_at(p, Point3::new(1.0, 2.0, 0.0), Vector3::z()).is_err());
        assert!(look_at(p, Point3::origin(), Vector3::zeros()).is_err());
        assert!(look_at(p, Point3::new(f64::NAN, 0.0, 0.0), Vector3::z()).is_err());
    }
}
