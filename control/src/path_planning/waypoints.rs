//! Pixel-level waypoints of a dual-arm plan, from measured (distorted) pixels to planned ones.

use nalgebra::{Matrix3, Vector2};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImagePoint, NormalizedPoint};

use super::dual_arm::DualArmPlan;
use super::projective_path::{check_sigma, transfer_eq8, ProjectivePath};
use crate::error::{ControlError, Result};

/// The planned image trajectories of both end-effectors (Eq. 8 of dual-arm-multicamera-ibvs,
/// `s_R*(t)`, `s_L*(t)` of section 5.1), sampled at `σ_k = k/n`, `k = 0..=n`. The outer index of
/// every field is the waypoint. Pixels are DISTORTED (as the sensor sees them), depths in metres.
///
/// The last waypoint is the model's prediction of the final features; the paper's loop uses the
/// constant measured desired feature set there instead ("the final waypoint is the constant
/// desired feature set"): replace it with [`PlannedWaypoints::replace_final`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedWaypoints {
    /// σ of each waypoint, from 0 to 1.
    pub sigma: Vec<f64>,
    /// Right end-effector feature points at each waypoint, distorted pixels.
    pub right: Vec<Vec<ImagePoint>>,
    /// Left end-effector feature points at each waypoint, distorted pixels.
    pub left: Vec<Vec<ImagePoint>>,
    /// Depth of each right point at each waypoint, metres.
    pub right_depth_m: Vec<Vec<f64>>,
    /// Depth of each left point at each waypoint, metres.
    pub left_depth_m: Vec<Vec<f64>>,
}

impl PlannedWaypoints {
    /// Number of waypoints (`n + 1`).
    pub fn len(&self) -> usize {
        self.sigma.len()
    }

    /// True when there is no waypoint.
    pub fn is_empty(&self) -> bool {
        self.sigma.is_empty()
    }

    /// Replaces the features of the last waypoint (σ = 1) by the measured desired features
    /// (distorted pixels); the planned depths are kept. Fails when a point count differs from the
    /// plan's or a pixel is not finite.
    pub fn replace_final(
        &mut self,
        right_desired: &[ImagePoint],
        left_desired: &[ImagePoint],
    ) -> Result<()> {
        let (Some(right), Some(left)) = (self.right.last_mut(), self.left.last_mut()) else {
            return Err(ControlError::InvalidInput {
                what: "planned waypoints".into(),
                problem: "are empty".into(),
            });
        };
        for (what, planned, desired) in [
            ("right desired features", &*right, right_desired),
            ("left desired features", &*left, left_desired),
        ] {
            if planned.len() != desired.len() {
                return Err(ControlError::DimensionMismatch {
                    what: what.into(),
                    expected: planned.len(),
                    found: desired.len(),
                });
            }
            if !desired.iter().all(ImagePoint::is_finite) {
                return Err(ControlError::NonFinite { what: what.into() });
            }
        }
        *right = right_desired.to_vec();
        *left = left_desired.to_vec();
        Ok(())
    }
}

/// Undistorted pixel `K [x_n; y_n; 1]` of a measured (distorted) pixel.
fn undistorted_px(camera: &Camera, what: &str, p: ImagePoint) -> Result<Vector2<f64>> {
    let n = camera
        .normalized_from_pixel(p)
        .ok_or_else(|| ControlError::InvalidInput {
            what: what.into(),
            problem: format!("pixel ({}, {}) cannot be undistorted", p.u_px, p.v_px),
        })?;
    Ok(Vector2::new(
        camera.fx_px * n.x_norm + camera.cx_px,
        camera.fy_px * n.y_norm + camera.cy_px,
    ))
}

/// Re-distorted pixel of an undistorted pixel.
fn distorted_px(camera: &Camera, what: &str, s: Vector2<f64>) -> Result<ImagePoint> {
    let n = NormalizedPoint::new(
        (s.x - camera.cx_px) / camera.fx_px,
        (s.y - camera.cy_px) / camera.fy_px,
    );
    let p = camera.pixel_from_normalized(n);
    if p.is_finite() {
        Ok(p)
    } else {
        Err(ControlError::NonFinite { what: what.into() })
    }
}

/// Eq. 8 for all points of one arm at one σ (G_0^σ computed once).
fn plan_arm(
    camera: &Camera,
    path: &ProjectivePath,
    what: &str,
    start: &[Vector2<f64>],
    depths: &[f64],
    sigma: f64,
) -> Result<(Vec<ImagePoint>, Vec<f64>)> {
    check_sigma(sigma)?;
    let big_g = path.big_g_at(sigma)?;
    let g_sigma = sigma * path.g_0_1();
    let mut pts = Vec::with_capacity(start.len());
    let mut zs = Vec::with_capacity(start.len());
    for (s0, &z0) in start.iter().zip(depths) {
        let (s, z) = transfer_eq8(&big_g, path.g_0(), &g_sigma, sigma, *s0, z0).map_err(|e| {
            ControlError::InvalidInput {
                what: what.into(),
                problem: e.to_string(),
            }
        })?;
        pts.push(distorted_px(camera, what, s)?);
        zs.push(z);
    }
    Ok((pts, zs))
}

impl DualArmPlan {
    /// The planned waypoints for the loop (Eq. 8 of dual-arm-multicamera-ibvs at `σ_k = k/n`,
    /// `k = 0..=n`, one σ for both arms). Inputs are the initial MEASURED (distorted) pixels of
    /// the feature points of each arm with their depths (metres): they are undistorted
    /// (`camera.normalized_from_pixel`, then K), transferred, and re-distorted
    /// (`camera.pixel_from_normalized`). The first waypoint reproduces the inputs; the last is the
    /// model's prediction of the final features (see [`PlannedWaypoints::replace_final`]).
    ///
    /// Fails when `n == 0`, both point lists are empty, the camera is invalid or its K differs
    /// from the plan's (1e-9 relative), a pixel cannot be undistorted, a depth is not > 0, or a
    /// planned point is behind the camera.
    pub fn waypoints(
        &self,
        camera: &Camera,
        right0: &[(ImagePoint, f64)],
        left0: &[(ImagePoint, f64)],
        n: usize,
    ) -> Result<PlannedWaypoints> {
        if n == 0 {
            return Err(ControlError::InvalidInput {
                what: "waypoint count n".into(),
                problem: "must be at least 1".into(),
            });
        }
        if right0.is_empty() && left0.is_empty() {
            return Err(ControlError::InvalidInput {
                what: "initial feature points".into(),
                problem: "both arms have none".into(),
            });
        }
        camera.validate().map_err(|e| ControlError::InvalidInput {
            what: "camera".into(),
            problem: e.to_string(),
        })?;
        check_same_k(&camera.k_matrix(), self.right().k())?;
        let split =
            |what: &str, pts: &[(ImagePoint, f64)]| -> Result<(Vec<Vector2<f64>>, Vec<f64>)> {
                let mut s = Vec::with_capacity(pts.len());
                let mut z = Vec::with_capacity(pts.len());
                for &(p, d) in pts {
                    if !p.is_finite() {
                        return Err(ControlError::NonFinite { what: what.into() });
                    }
                    s.push(undistorted_px(camera, what, p)?);
                    z.push(d);
                }
                Ok((s, z))
            };
        let (rs, rz) = split("right initial feature points", right0)?;
        let (ls, lz) = split("left initial feature points", left0)?;
        let mut out = PlannedWaypoints {
            sigma: Vec::with_capacity(n + 1),
            right: Vec::with_capacity(n + 1),
            left: Vec::with_capacity(n + 1),
            right_depth_m: Vec::with_capacity(n + 1),
            left_depth_m: Vec::with_capacity(n + 1),
        };
        for k in 0..=n {
            let sigma = k as f64 / n as f64;
            let (r, rd) = plan_arm(
                camera,
                self.right(),
                "right planned points",
                &rs,
                &rz,
                sigma,
            )?;
            let (l, ld) = plan_arm(camera, self.left(), "left planned points", &ls, &lz, sigma)?;
            out.sigma.push(sigma);
            out.right.push(r);
            out.right_depth_m.push(rd);
            out.left.push(l);
            out.left_depth_m.push(ld);
        }
        Ok(out)
    }
}

fn check_same_k(camera_k: &Matrix3<f64>, plan_k: &Matrix3<f64>) -> Result<()> {
    let gap = (camera_k - plan_k).amax();
    if gap > 1e-9 * plan_k.amax() {
        return Err(ControlError::InvalidInput {
            what: "camera".into(),
            problem: format!("intrinsics differ from the plan's K by {gap:e}"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;
    use nalgebra::{Isometry3, Point3, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Four poses in front of the camera with visible points, random but seeded.
    fn random_scene(rng: &mut ChaCha8Rng) -> [Isometry3<f64>; 4] {
        let lateral = |p: Isometry3<f64>, dx: f64| Isometry3::translation(dx, 0.0, 0.0) * p;
        [
            lateral(random_cam_from_ee(rng), 0.1),
            lateral(random_cam_from_ee(rng), 0.05),
            lateral(random_cam_from_ee(rng), -0.1),
            lateral(random_cam_from_ee(rng), -0.05),
        ]
    }

    #[test]
    fn boundary_conditions_hold_for_both_arms_with_and_without_distortion() {
        for distorted in [false, true] {
            let camera = test_camera(distorted);
            let k = camera.k_matrix();
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let mut worst = 0.0f64;
            for _ in 0..10 {
                let [r0, r1, l0, l1] = random_scene(&mut rng);
                let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
                let wp = plan
                    .waypoints(&camera, &observe(&camera, &r0), &observe(&camera, &l0), 7)
                    .unwrap();
                assert_eq!(wp.len(), 8);
                assert_eq!(wp.sigma[0], 0.0);
                assert_eq!(wp.sigma[7], 1.0);
                for (planned, depths, truth) in [
                    (&wp.right[0], &wp.right_depth_m[0], observe(&camera, &r0)),
                    (&wp.right[7], &wp.right_depth_m[7], observe(&camera, &r1)),
                    (&wp.left[0], &wp.left_depth_m[0], observe(&camera, &l0)),
                    (&wp.left[7], &wp.left_depth_m[7], observe(&camera, &l1)),
                ] {
                    assert_eq!(planned.len(), truth.len());
                    for ((p, z), (t, tz)) in planned.iter().zip(depths).zip(&truth) {
                        worst = worst.max(p.distance_px(t));
                        assert!((z - tz).abs() < 1e-12);
                    }
                }
            }
            println!("boundary conditions, distorted = {distorted}: worst {worst:e} px");
            assert!(worst < 1e-9, "worst {worst} px");
        }
    }

    /// Back-projects the planned points with the planned depths, fits the ee pose by Kabsch and
    /// compares it with the interpolated SE(3) path R_0 exp(σβ[u]×), t_0 + σ (t_1 - t_0).
    #[test]
    fn planned_points_are_a_rigid_ee_on_the_interpolated_path() {
        let camera = test_camera(true);
        let k = camera.k_matrix();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut worst = (0.0f64, 0.0f64);
        for _ in 0..10 {
            let [r0, r1, l0, l1] = random_scene(&mut rng);
            let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
            let wp = plan
                .waypoints(&camera, &observe(&camera, &r0), &observe(&camera, &l0), 6)
                .unwrap();
            for (i, &sigma) in wp.sigma.iter().enumerate() {
                for (pts, depths, p0, p1) in [
                    (&wp.right[i], &wp.right_depth_m[i], r0, r1),
                    (&wp.left[i], &wp.left_depth_m[i], l0, l1),
                ] {
                    let cam_pts: Vec<Point3<f64>> = pts
                        .iter()
                        .zip(depths)
                        .map(|(p, &z)| camera.backproject(*p, z).unwrap())
                        .collect();
                    let fit = kabsch(&ee_points(), &cam_pts);
                    let (dr, dt) = pose_gap(&fit, &slerp_lerp(&p0, &p1, sigma));
                    worst = (worst.0.max(dr), worst.1.max(dt));
                    assert!(dr < 1e-9 && dt < 1e-9, "sigma {sigma}: {dr} rad, {dt} m");
                }
            }
        }
        println!(
            "physical consistency: worst {:e} rad, {:e} m",
            worst.0, worst.1
        );
    }

    #[test]
    fn errors_not_nan() {
        let camera = test_camera(true);
        let k = camera.k_matrix();
        let r0 = Isometry3::new(Vector3::new(0.1, 0.0, 1.0), Vector3::new(0.1, 0.2, 0.0));
        let l0 = Isometry3::new(Vector3::new(-0.1, 0.0, 1.1), Vector3::new(0.0, -0.2, 0.1));
        let (right0, left0) = (observe(&camera, &r0), observe(&camera, &l0));
        let plan = DualArmPlan::new(&k, &r0, &r0, &l0, &l0).unwrap();
        assert!(plan.waypoints(&camera, &right0, &left0, 0).is_err());
        assert!(plan.waypoints(&camera, &[], &[], 3).is_err());
        let mut bad_depth = right0.clone();
        bad_depth[1].1 = -0.5;
        assert!(plan.waypoints(&camera, &bad_depth, &left0, 3).is_err());
        let mut nan_px = left0.clone();
        nan_px[0].0.u_px = f64::NAN;
        assert!(plan.waypoints(&camera, &right0, &nan_px, 3).is_err());
        let other_cam = Camera::new(700.0, 700.0, 320.0, 240.0, 640, 480).unwrap();
        assert!(plan.waypoints(&other_cam, &right0, &left0, 3).is_err());
        // one arm may be empty
        let wp = plan.waypoints(&camera, &right0, &[], 2).unwrap();
        assert!(wp.left.iter().all(Vec::is_empty));
        // the left end-effector goes behind the camera
        let l1 = Isometry3::translation(0.0, 0.0, -2.5) * l0;
        let plan = DualArmPlan::new(&k, &r0, &r0, &l0, &l1).unwrap();
        let err = plan.waypoints(&camera, &right0, &left0, 4).unwrap_err();
        assert!(err.to_string().contains("behind the camera"), "{err}");
        // replace_final with mismatched sizes
        let plan = DualArmPlan::new(&k, &r0, &r0, &l0, &l0).unwrap();
        let mut wp = plan.waypoints(&camera, &right0, &left0, 2).unwrap();
        let desired_r: Vec<ImagePoint> = right0.iter().map(|p| p.0).collect();
        let desired_l: Vec<ImagePoint> = left0.iter().map(|p| p.0).collect();
        assert!(wp.replace_final(&desired_r[1..], &desired_l).is_err());
        assert!(wp.replace_final(&desired_r, &desired_l[..2]).is_err());
        let mut nan_l = desired_l.clone();
        nan_l[0].v_px = f64::INFINITY;
        assert!(wp.replace_final(&desired_r, &nan_l).is_err());
        let shifted: Vec<ImagePoint> = desired_r
            .iter()
            .map(|p| ImagePoint::new(p.u_px + 1.0, p.v_px))
            .collect();
        wp.replace_final(&shifted, &desired_l).unwrap();
        assert_eq!(wp.right[2], shifted);
        assert_eq!(wp.right[1], wp.right[0]); // earlier waypoints untouched
    }

    #[test]
    fn waypoints_serialize() {
        let camera = test_camera(false);
        let k = camera.k_matrix();
        let r0 = Isometry3::new(Vector3::new(0.1, 0.0, 1.0), Vector3::new(0.1, 0.2, 0.0));
        let r1 = Isometry3::new(Vector3::new(0.0, 0.05, 1.1), Vector3::new(0.0, 0.3, 0.2));
        let plan = DualArmPlan::new(&k, &r0, &r1, &r0, &r1).unwrap();
        let wp = plan
            .waypoints(&camera, &observe(&camera, &r0), &[], 3)
            .unwrap();
        let json = serde_json::to_string(&wp).unwrap();
        let back: PlannedWaypoints = serde_json::from_str(&json).unwrap();
        assert_eq!(back.sigma.len(), wp.sigma.len());
        assert_eq!(back.left, wp.left);
        for (a, b) in back.right.iter().flatten().zip(wp.right.iter().flatten()) {
            assert!(a.distance_px(b) < 1e-9);
        }
        for (a, b) in back
            .right_depth_m
            .iter()
            .flatten()
            .zip(wp.right_depth_m.iter().flatten())
        {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
