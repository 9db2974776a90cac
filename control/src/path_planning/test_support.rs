//! Shared fixtures of the path-planning tests: camera, random poses, points, Kabsch fit.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use vservo_calib::{Camera, Distortion, ImagePoint};

/// 640×480 camera, optionally with a realistic lens distortion.
pub fn test_camera(distorted: bool) -> Camera {
    let cam = Camera::new(800.0, 790.0, 320.5, 241.0, 640, 480).unwrap();
    if distorted {
        cam.with_distortion(Distortion {
            k1: -0.21,
            k2: 0.06,
            p1: 8e-4,
            p2: -5e-4,
            k3: 0.0,
        })
    } else {
        cam
    }
}

/// Feature points fixed on an end-effector (ee frame, metres), non-coplanar.
pub fn ee_points() -> Vec<Point3<f64>> {
    vec![
        Point3::new(0.04, 0.0, 0.0),
        Point3::new(-0.03, 0.035, 0.0),
        Point3::new(0.0, -0.04, 0.01),
        Point3::new(0.02, 0.03, -0.03),
        Point3::new(-0.025, -0.02, 0.02),
    ]
}

/// A random `cam_from_ee` in front of the camera (origin 0.9-1.4 m deep, ±0.2 m laterally),
/// rotation up to about 1 rad from a nominal orientation.
pub fn random_cam_from_ee(rng: &mut impl Rng) -> Isometry3<f64> {
    let t = Vector3::new(
        rng.gen_range(-0.2..0.2),
        rng.gen_range(-0.15..0.15),
        rng.gen_range(0.9..1.4),
    );
    let axis = Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    );
    let rot = axis.normalize() * rng.gen_range(0.0..1.0);
    Isometry3::new(t, rot)
}

/// Reference SE(3) path: `R_0 exp(σ log(R_0ᵀ R_1))` (angle in (0, π]), origin on the straight line.
pub fn slerp_lerp(p0: &Isometry3<f64>, p1: &Isometry3<f64>, sigma: f64) -> Isometry3<f64> {
    let rel = p0.rotation.inverse() * p1.rotation;
    let r = p0.rotation * UnitQuaternion::from_scaled_axis(rel.scaled_axis() * sigma);
    let t = p0.translation.vector + sigma * (p1.translation.vector - p0.translation.vector);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// Distorted pixels and depths of the ee points seen from `cam_from_ee`.
pub fn observe(camera: &Camera, cam_from_ee: &Isometry3<f64>) -> Vec<(ImagePoint, f64)> {
    ee_points()
        .iter()
        .map(|q| {
            let pr = camera.project(&(cam_from_ee * q)).unwrap();
            (pr.pixel, pr.depth_m)
        })
        .collect()
}

/// Rigid transform `b_from_a` minimising Σ |b_i - (R a_i + t)|² (Kabsch, SVD).
pub fn kabsch(a: &[Point3<f64>], b: &[Point3<f64>]) -> Isometry3<f64> {
    let n = a.len() as f64;
    let ca = a.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (pa, pb) in a.iter().zip(b) {
        h += (pb.coords - cb) * (pa.coords - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * v_t).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    let q = UnitQuaternion::from_matrix(&r);
    let t = cb - q * ca;
    Isometry3::from_parts(Translation3::from(t), q)
}

/// Largest rotation angle (rad) and translation distance (m) between two poses.
pub fn pose_gap(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (
        d.rotation.angle(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}
