//! Stereo calibration of a camera pair with OpenCV's `stereoCalibrate`: each camera is first
//! calibrated alone ([`calibrate_intrinsics`]), then the pairs of views where both cameras saw the
//! target (the points both saw, matched by id) give `right_from_left` — OpenCV's `(R, T)` with
//! `X_right = R X_left + T`.

use crate::camera::Camera;
use crate::error::{CalibError, Result};
use crate::opencv::cv::{camera_from_cv, cv_err, dist_mat, k_mat, matrix3, vector3};
use crate::opencv::intrinsics::{
    calibrate_intrinsics, criteria, cv_points, flags, IntrinsicsCalibration, IntrinsicsOptions,
    ViewInput,
};
use crate::opencv::target::TargetDetection;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use opencv::calib3d;
use opencv::core::{Mat, Size};
use serde::{Deserialize, Serialize};

/// Options of [`calibrate_stereo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StereoOptions {
    /// Options of the two single-camera calibrations (`min_views` is also the fewest pairs).
    pub intrinsics: IntrinsicsOptions,
    /// Keep the single-camera intrinsics (`CALIB_FIX_INTRINSIC`); otherwise refine them jointly.
    pub fix_intrinsics: bool,
}

impl Default for StereoOptions {
    fn default() -> Self {
        StereoOptions {
            intrinsics: IntrinsicsOptions::default(),
            fix_intrinsics: true,
        }
    }
}

/// A calibrated camera pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCalibration {
    /// Left camera (after the joint refinement when intrinsics were not fixed).
    pub left: Camera,
    /// Right camera.
    pub right: Camera,
    /// Maps left camera coordinates to right camera coordinates.
    pub right_from_left: Isometry3<f64>,
    /// RMS of `stereoCalibrate` over both images of every used pair, pixels.
    pub rms_px: f64,
    /// Names `(left, right)` of the pairs used.
    pub pairs: Vec<(String, String)>,
    /// The single-camera calibrations.
    pub left_alone: IntrinsicsCalibration,
    /// See `left_alone`.
    pub right_alone: IntrinsicsCalibration,
}

/// The points both detections saw, in the order of `a`'s ids.
fn common(a: &TargetDetection, b: &TargetDetection) -> (TargetDetection, TargetDetection) {
    let mut ca = TargetDetection {
        image_points: vec![],
        object_points_m: vec![],
        point_ids: vec![],
    };
    let mut cb = ca.clone();
    for (i, id) in a.point_ids.iter().enumerate() {
        if let Some(j) = b.point_ids.iter().position(|x| x == id) {
            ca.image_points.push(a.image_points[i]);
            ca.object_points_m.push(a.object_points_m[i]);
            ca.point_ids.push(*id);
            cb.image_points.push(b.image_points[j]);
            cb.object_points_m.push(b.object_points_m[j]);
            cb.point_ids.push(*id);
        }
    }
    (ca, cb)
}

/// Calibrate a stereo pair from synchronised views: `left[i]` and `right[i]` were taken at the
/// same time.
pub fn calibrate_stereo(
    left: &[ViewInput],
    right: &[ViewInput],
    pattern: &str,
    options: &StereoOptions,
) -> Result<StereoCalibration> {
    if left.len() != right.len() {
        return Err(CalibError::InvalidInput {
            what: "stereo views".into(),
            problem: format!(
                "{} left images but {} right images (they must pair up)",
                left.len(),
                right.len()
            ),
        });
    }
    let lcal = calibrate_intrinsics(left, pattern, &options.intrinsics)?;
    let rcal = calibrate_intrinsics(right, pattern, &options.intrinsics)?;
    let mut dl = Vec::new();
    let mut dr = Vec::new();
    let mut pairs = Vec::new();
    let min_points = options.intrinsics.min_points.max(4);
    for i in 0..left.len() {
        if lcal.views[i].status.is_err() || rcal.views[i].status.is_err() {
            continue;
        }
        let (Some(a), Some(b)) = (&left[i].detection, &right[i].detection) else {
            continue;
        };
        let (ca, cb) = common(a, b);
        if ca.image_points.len() >= min_points {
            dl.push(ca);
            dr.push(cb);
            pairs.push((left[i].name.clone(), right[i].name.clone()));
        }
    }
    let needed = options.intrinsics.min_views.max(1);
    if pairs.len() < needed {
        return Err(CalibError::TooFewViews {
            usable: pairs.len(),
            needed,
            detail: "; pairs where both cameras saw the target".into(),
        });
    }
    let rl: Vec<&TargetDetection> = dl.iter().collect();
    let rr: Vec<&TargetDetection> = dr.iter().collect();
    let (obj, img_l) = cv_points(&rl);
    let (_, img_r) = cv_points(&rr);
    let (mut k1, mut d1) = (k_mat(&lcal.camera)?, dist_mat(&lcal.camera.distortion)?);
    let (mut k2, mut d2) = (k_mat(&rcal.camera)?, dist_mat(&rcal.camera.distortion)?);
    let (mut r, mut t, mut e, mut f) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let mut fl = flags(&options.intrinsics);
    fl |= if options.fix_intrinsics {
        calib3d::CALIB_FIX_INTRINSIC
    } else {
        calib3d::CALIB_USE_INTRINSIC_GUESS
    };
    let size = Size::new(lcal.camera.width_px as i32, lcal.camera.height_px as i32);
    let rms = calib3d::stereo_calibrate(
        &obj,
        &img_l,
        &img_r,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        fl,
        criteria()?,
    )
    .map_err(cv_err("stereoCalibrate"))?;
    let rot = matrix3(&r, "stereo R")?;
    let tv = vector3(&t, "stereo T")?;
    if !(rot.iter().all(|x| x.is_finite()) && tv.iter().all(|x| x.is_finite())) {
        return Err(CalibError::OpenCv {
            operation: "stereoCalibrate",
            message: "non-finite R or T".into(),
        });
    }
    let right_from_left = Isometry3::from_parts(
        Translation3::from(tv),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rot)),
    );
    Ok(StereoCalibration {
        left: camera_from_cv(&k1, &d1, lcal.camera.width_px, lcal.camera.height_px)?,
        right: camera_from_cv(&k2, &d2, rcal.camera.width_px, rcal.camera.height_px)?,
        right_from_left,
        rms_px: rms,
        pairs,
        left_alone: lcal,
        right_alone: rcal,
    })
}
