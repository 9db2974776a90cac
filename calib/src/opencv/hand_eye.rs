//! Hand-eye calibration with OpenCV's `calibrateHandEye` (Tsai–Lenz, Park–Martin, Horaud–Dornaika,
//! Andreff, Daniilidis): the solution `X` of `A_ij X = X B_ij` for the relative motions
//! `A_ij = M_i⁻¹ M_j` of the robot and `B_ij = C_i C_j⁻¹` of the target seen by the camera.
//!
//! * Eye-in-hand (the mobile camera on the arm; `W_R^M` of dual-arm-multicamera-ibvs, Sec. 5):
//!   `M_i = base_from_gripper_i`, `C_i = cam_from_target_i`, the target is fixed in the base, and
//!   `X = gripper_from_cam` (OpenCV's `cam2gripper`).
//! * Eye-to-hand (the fixed camera; `W_B^F` of the same paper): the target is held by the gripper,
//!   the robot poses are inverted before the call (`M_i = gripper_from_base_i`, as OpenCV's
//!   documentation prescribes), and `X = base_from_cam`.
//!
//! Motions whose rotations are all about one axis leave the translation along that axis (and for
//! some methods the rotation) undetermined: [`check_motions`] rejects them before OpenCV is
//! called.

use crate::camera::Camera;
use crate::error::{CalibError, Result};
use crate::opencv::cv::{
    cv_err, dist_mat, isometry_from_rvec, k_mat, matrix3, points2f, points3f, pose_mats, rotation,
    vector3,
};
use crate::opencv::target::TargetDetection;
use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Translation3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Vector};
use std::fmt;
use std::str::FromStr;

/// The five solvers of `calibrateHandEye`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HandEyeMethod {
    /// Tsai & Lenz 1989 (rotation first, then translation by least squares).
    Tsai,
    /// Park & Martin 1994 (rotation on the Lie group).
    Park,
    /// Horaud & Dornaika 1995 (quaternions).
    Horaud,
    /// Andreff, Horaud & Espiau 1999 (linear, simultaneous).
    Andreff,
    /// Daniilidis 1999 (dual quaternions, simultaneous).
    Daniilidis,
}

impl HandEyeMethod {
    /// Every method.
    pub const ALL: [HandEyeMethod; 5] = [
        HandEyeMethod::Tsai,
        HandEyeMethod::Park,
        HandEyeMethod::Horaud,
        HandEyeMethod::Andreff,
        HandEyeMethod::Daniilidis,
    ];

    /// Lower-case name (`tsai`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            HandEyeMethod::Tsai => "tsai",
            HandEyeMethod::Park => "park",
            HandEyeMethod::Horaud => "horaud",
            HandEyeMethod::Andreff => "andreff",
            HandEyeMethod::Daniilidis => "daniilidis",
        }
    }

    fn cv(&self) -> calib3d::HandEyeCalibrationMethod {
        use calib3d::HandEyeCalibrationMethod as M;
        match self {
            HandEyeMethod::Tsai => M::CALIB_HAND_EYE_TSAI,
            HandEyeMethod::Park => M::CALIB_HAND_EYE_PARK,
            HandEyeMethod::Horaud => M::CALIB_HAND_EYE_HORAUD,
            HandEyeMethod::Andreff => M::CALIB_HAND_EYE_ANDREFF,
            HandEyeMethod::Daniilidis => M::CALIB_HAND_EYE_DANIILIDIS,
        }
    }
}

impl fmt::Display for HandEyeMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for HandEyeMethod {
    type Err = CalibError;
    fn from_str(s: &str) -> Result<Self> {
        HandEyeMethod::ALL
            .iter()
            .find(|m| m.name() == s.to_ascii_lowercase())
            .copied()
            .ok_or_else(|| CalibError::InvalidInput {
                what: format!("hand-eye method `{s}`"),
                problem: "unknown (tsai, park, horaud, andreff or daniilidis)".into(),
            })
    }
}

/// Where the camera is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandEyeSetup {
    /// On the arm; the result is `gripper_from_cam`, the target is fixed in the base.
    EyeInHand,
    /// Fixed; the result is `base_from_cam`, the target is held by the gripper.
    EyeToHand,
}

/// The result of a hand-eye calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeCalibration {
    /// Setup.
    pub setup: HandEyeSetup,
    /// Solver.
    pub method: HandEyeMethod,
    /// `gripper_from_cam` (eye-in-hand) or `base_from_cam` (eye-to-hand).
    pub mount_from_cam: Isometry3<f64>,
    /// The fixed pose of the target (`base_from_target` eye-in-hand, `gripper_from_target`
    /// eye-to-hand) averaged over the views.
    pub holder_from_target: Isometry3<f64>,
    /// RMS distance of each view's target position to the average, metres.
    pub target_spread_m: f64,
    /// RMS angle of each view's target orientation to the average, degrees.
    pub target_spread_deg: f64,
}

/// Smallest relative rotation counted by [`check_motions`], degrees.
pub const MIN_MOTION_ROTATION_DEG: f64 = 2.0;
/// Smallest spread of the rotation axes accepted by [`check_motions`], degrees.
pub const MIN_AXIS_SPREAD_DEG: f64 = 3.0;

/// Reject robot motions that do not determine a hand-eye transform: fewer than 3 poses, relative
/// rotations all below [`MIN_MOTION_ROTATION_DEG`], or rotation axes all within
/// [`MIN_AXIS_SPREAD_DEG`] of one axis. The axes are those of `M_i⁻¹ M_j` over all pairs; their
/// spread is read from the scatter matrix `S = Σ a aᵀ`: two unit axes at angle φ give eigenvalues
/// `1 ± cos φ`, so `λ₂/λ₁ = tan²(φ/2)`.
pub fn check_motions(poses: &[Isometry3<f64>]) -> Result<()> {
    if poses.len() < 3 {
        return Err(CalibError::DegenerateMotion {
            problem: format!("{} robot poses, at least 3 needed", poses.len()),
        });
    }
    let mut s = Matrix3::zeros();
    let mut count = 0;
    for i in 0..poses.len() {
        for j in i + 1..poses.len() {
            let a = poses[i].inverse() * poses[j];
            if let Some((axis, angle)) = a.rotation.axis_angle() {
                if angle.to_degrees() >= MIN_MOTION_ROTATION_DEG {
                    s += axis.into_inner() * axis.into_inner().transpose();
                    count += 1;
                }
            }
        }
    }
    if count < 2 {
        return Err(CalibError::DegenerateMotion {
            problem: format!(
                "the robot poses rotate by less than {MIN_MOTION_ROTATION_DEG} deg relative to each other; rotate the gripper about two non-parallel axes"
            ),
        });
    }
    let eig = SymmetricEigen::new(s);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (l1, l2) = (eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]]);
    let spread_deg = 2.0 * (l2.max(0.0) / l1).sqrt().atan().to_degrees();
    if spread_deg < MIN_AXIS_SPREAD_DEG {
        let a = eig.eigenvectors.column(idx[0]);
        return Err(CalibError::DegenerateMotion {
            problem: format!(
                "all relative rotations are about one axis ({:.3}, {:.3}, {:.3}) (axes spread {spread_deg:.2} deg < {MIN_AXIS_SPREAD_DEG} deg); rotate the gripper about two non-parallel axes",
                a[0], a[1], a[2]
            ),
        });
    }
    Ok(())
}

fn finite(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|c| c.is_finite())
        && p.rotation.coords.iter().all(|c| c.is_finite())
}

/// Hand-eye calibration from robot poses `base_from_gripper[i]` and the target poses
/// `cam_from_target[i]` seen at the same instants.
pub fn calibrate_hand_eye(
    base_from_gripper: &[Isometry3<f64>],
    cam_from_target: &[Isometry3<f64>],
    setup: HandEyeSetup,
    method: HandEyeMethod,
) -> Result<HandEyeCalibration> {
    if base_from_gripper.len() != cam_from_target.len() {
        return Err(CalibError::InvalidInput {
            what: "hand-eye poses".into(),
            problem: format!(
                "{} robot poses but {} target poses",
                base_from_gripper.len(),
                cam_from_target.len()
            ),
        });
    }
    if let Some(i) = base_from_gripper
        .iter()
        .chain(cam_from_target)
        .position(|p| !finite(p))
    {
        return Err(CalibError::InvalidInput {
            what: "hand-eye poses".into(),
            problem: format!("pose {} is not finite", i % base_from_gripper.len().max(1)),
        });
    }
    let robot: Vec<Isometry3<f64>> = match setup {
        HandEyeSetup::EyeInHand => base_from_gripper.to_vec(),
        HandEyeSetup::EyeToHand => base_from_gripper.iter().map(|p| p.inverse()).collect(),
    };
    check_motions(&robot)?;
    let mut rg = Vector::<Mat>::new();
    let mut tg = Vector::<Mat>::new();
    let mut rc = Vector::<Mat>::new();
    let mut tc = Vector::<Mat>::new();
    for (m, c) in robot.iter().zip(cam_from_target) {
        let (r, t) = pose_mats(m)?;
        rg.push(r);
        tg.push(t);
        let (r, t) = pose_mats(c)?;
        rc.push(r);
        tc.push(t);
    }
    let mut r = Mat::default();
    let mut t = Mat::default();
    calib3d::calibrate_hand_eye(&rg, &tg, &rc, &tc, &mut r, &mut t, method.cv())
        .map_err(cv_err("calibrateHandEye"))?;
    let rot = matrix3(&r, "hand-eye R")?;
    let tv = vector3(&t, "hand-eye t")?;
    if !(rot.iter().all(|x| x.is_finite()) && tv.iter().all(|x| x.is_finite())) {
        return Err(CalibError::OpenCv {
            operation: "calibrateHandEye",
            message: "non-finite result".into(),
        });
    }
    let x = Isometry3::from_parts(Translation3::from(tv), rotation(&rot));
    // The fixed target pose of every view: M_i X C_i.
    let holders: Vec<Isometry3<f64>> = robot
        .iter()
        .zip(cam_from_target)
        .map(|(m, c)| m * x * c)
        .collect();
    let mean = mean_pose(&holders);
    let n = holders.len() as f64;
    let (mut st, mut sr) = (0.0, 0.0);
    for h in &holders {
        let d = mean.inverse() * h;
        st += d.translation.vector.norm_squared();
        sr += d.rotation.angle().to_degrees().powi(2);
    }
    Ok(HandEyeCalibration {
        setup,
        method,
        mount_from_cam: x,
        holder_from_target: mean,
        target_spread_m: (st / n).sqrt(),
        target_spread_deg: (sr / n).sqrt(),
    })
}

/// Mean of poses: mean translation, rotation from the normalised sum of sign-aligned quaternions
/// (accurate for poses close to each other, which is the case here).
fn mean_pose(poses: &[Isometry3<f64>]) -> Isometry3<f64> {
    let Some(first) = poses.first() else {
        return Isometry3::identity();
    };
    let q0 = first.rotation.coords;
    let mut q = nalgebra::Vector4::zeros();
    let mut t = Vector3::zeros();
    for p in poses {
        let c = p.rotation.coords;
        q += if c.dot(&q0) < 0.0 { -c } else { c };
        t += p.translation.vector;
    }
    let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q));
    Isometry3::from_parts(Translation3::from(t / poses.len() as f64), rot)
}

/// The pose of the target in one view from its detection and the camera (`solvePnP`, iterative
/// Levenberg-Marquardt from the homography initialisation); `None` when OpenCV finds none.
pub fn target_pose(camera: &Camera, detection: &TargetDetection) -> Result<Option<Isometry3<f64>>> {
    if detection.image_points.len() < 4 {
        return Ok(None);
    }
    let obj = points3f(&detection.object_points_m);
    let img = points2f(&detection.image_points);
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = calib3d::solve_pnp(
        &obj,
        &img,
        &k_mat(camera)?,
        &dist_mat(&camera.distortion)?,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )
    .map_err(cv_err("solvePnP"))?;
    if !ok {
        return Ok(None);
    }
    let p = isometry_from_rvec(&vector3(&rvec, "rvec")?, &vector3(&tvec, "tvec")?);
    Ok(finite(&p).then_some(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn methods_parse() {
        for m in HandEyeMethod::ALL {
            assert_eq!(m.name().parse::<HandEyeMethod>().unwrap(), m);
        }
        assert!("lenz".parse::<HandEyeMethod>().is_err());
    }

    /// The axis spread of two rotations about axes at a known angle φ is φ (the tan²(φ/2)
    /// relation of the scatter matrix, checked against the construction).
    #[test]
    fn axis_spread_threshold() {
        let make = |phi_deg: f64| {
            let a = Vector3::x_axis();
            let b = nalgebra::Unit::new_normalize(Vector3::new(
                phi_deg.to_radians().cos(),
                phi_deg.to_radians().sin(),
                0.0,
            ));
            vec![
                Isometry3::identity(),
                Isometry3::from_parts(
                    Translation3::new(0.1, 0.0, 0.0),
                    UnitQuaternion::from_axis_angle(&a, 0.5),
                ),
                Isometry3::from_parts(
                    Translation3::new(0.0, 0.1, 0.0),
                    UnitQuaternion::from_axis_angle(&b, 0.5),
                ),
            ]
        };
        // Pairs (0,1) about a, (0,2) about b, (1,2) about something in between.
        assert!(check_motions(&make(10.0)).is_ok());
        let e = check_motions(&make(1.0)).unwrap_err().to_string();
        assert!(e.contains("about one axis"), "{e}");
        assert!(check_motions(&make(0.0)[..2]).is_err());
    }
}
