//! Intrinsic calibration with OpenCV's `calibrateCamera` (Zhang's planar method followed by a
//! Levenberg-Marquardt refinement of all views) into calib's distortion model `(k1, k2, p1, p2,
//! k3)`, with per-view reprojection errors and rejection of bad views.
//!
//! Reprojection RMS of a view: `sqrt(Σ |π(K, d, cam_from_target · X_i) − x_i|² / N)` over its N
//! points, computed with calib's own [`Camera::project`] (not OpenCV's `projectPoints`), so it
//! also checks that the two distortion models agree; the total RMS is the same sum over all used
//! views, which is what `calibrateCamera` returns.

use crate::camera::Camera;
use crate::error::{CalibError, Result};
use crate::opencv::cv::{
    camera_from_cv, cv_err, dist_mat, isometry_from_rvec, k_mat, points2f, points3f, vector3,
};
use crate::opencv::target::TargetDetection;
use nalgebra::Isometry3;
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use serde::{Deserialize, Serialize};
use std::fmt;

/// One image given to a calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewInput {
    /// Name of the image (its file), used in reports and errors.
    pub name: String,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// The target found in it, `None` when not found.
    pub detection: Option<TargetDetection>,
}

/// Options of [`calibrate_intrinsics`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IntrinsicsOptions {
    /// Fewest usable views.
    pub min_views: usize,
    /// Fewest points of a view (a partial tag grid view).
    pub min_points: usize,
    /// Keep k3 at zero (advisable with few views or a narrow field of view).
    pub fix_k3: bool,
    /// Keep p1 and p2 at zero.
    pub zero_tangential: bool,
    /// A view whose RMS is above `max(outlier_factor × median view RMS, outlier_floor_px)` is
    /// dropped and the calibration redone (worst view first, while enough views remain).
    pub outlier_factor: f64,
    /// See `outlier_factor`, pixels.
    pub outlier_floor_px: f64,
}

impl Default for IntrinsicsOptions {
    /// 3 views of at least 8 points, full 5-coefficient model, outliers above 3 × median and
    /// 0.5 px.
    fn default() -> Self {
        IntrinsicsOptions {
            min_views: 3,
            min_points: 8,
            fix_k3: false,
            zero_tangential: false,
            outlier_factor: 3.0,
            outlier_floor_px: 0.5,
        }
    }
}

/// Why a view was not used.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewRejection {
    /// The pattern was not found.
    NotFound,
    /// Fewer points than `min_points`.
    TooFewPoints {
        /// Points found.
        found: usize,
        /// The minimum.
        needed: usize,
    },
    /// Reprojection RMS above the outlier limit.
    RmsOutlier {
        /// The view's RMS when it was dropped, pixels.
        rms_px: f64,
        /// The limit, pixels.
        limit_px: f64,
    },
}

impl fmt::Display for ViewRejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ViewRejection::NotFound => write!(f, "pattern not found"),
            ViewRejection::TooFewPoints { found, needed } => {
                write!(f, "too few points ({found} < {needed})")
            }
            ViewRejection::RmsOutlier { rms_px, limit_px } => {
                write!(f, "RMS outlier ({rms_px:.3} px > {limit_px:.3} px)")
            }
        }
    }
}

/// The outcome for one view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewResult {
    /// The image name.
    pub name: String,
    /// `Ok(rms_px)` for a used view, the reason otherwise.
    pub status: std::result::Result<f64, ViewRejection>,
    /// The target pose of a used view.
    pub cam_from_target: Option<Isometry3<f64>>,
}

/// A calibrated camera with its reprojection errors.
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicsCalibration {
    /// The camera.
    pub camera: Camera,
    /// RMS over every point of the used views, pixels.
    pub rms_px: f64,
    /// What `calibrateCamera` returned (equal to `rms_px` up to rounding).
    pub opencv_rms_px: f64,
    /// One entry per input view, in input order.
    pub views: Vec<ViewResult>,
}

impl IntrinsicsCalibration {
    /// Number of used views.
    pub fn used_views(&self) -> usize {
        self.views.iter().filter(|v| v.status.is_ok()).count()
    }
}

/// Reprojection RMS of a view with calib's projection (pixels); infinite when a point projects
/// behind the camera.
pub fn view_rms_px(
    camera: &Camera,
    cam_from_target: &Isometry3<f64>,
    det: &TargetDetection,
) -> f64 {
    let (sum, n) = reprojection_sum(camera, cam_from_target, det);
    if n == 0 {
        return f64::INFINITY;
    }
    (sum / n as f64).sqrt()
}

fn reprojection_sum(camera: &Camera, pose: &Isometry3<f64>, det: &TargetDetection) -> (f64, usize) {
    let mut sum = 0.0;
    for (x, o) in det.image_points.iter().zip(&det.object_points_m) {
        match camera.project(&(pose * o)) {
            Some(p) => sum += (p.pixel.u_px - x.u_px).powi(2) + (p.pixel.v_px - x.v_px).powi(2),
            None => return (f64::INFINITY, det.image_points.len()),
        }
    }
    (sum, det.image_points.len())
}

/// Check that every view has the size of the first one.
pub fn check_image_sizes(views: &[ViewInput]) -> Result<(u32, u32)> {
    let first = views.first().ok_or(CalibError::TooFewViews {
        usable: 0,
        needed: 1,
        detail: "; no images given".into(),
    })?;
    for v in views {
        if (v.width_px, v.height_px) != (first.width_px, first.height_px) {
            return Err(CalibError::InconsistentImageSize {
                file: v.name.clone(),
                size: format!("{}x{}", v.width_px, v.height_px),
                first_file: first.name.clone(),
                expected: format!("{}x{}", first.width_px, first.height_px),
            });
        }
    }
    Ok((first.width_px, first.height_px))
}

/// Calibrate a camera from views of a planar target (`pattern` only names the target in errors).
///
/// Errors: no views, inconsistent image sizes, the pattern found in no image (every file named),
/// fewer than `min_views` usable views (with the reason of each dropped view), OpenCV failures.
pub fn calibrate_intrinsics(
    views: &[ViewInput],
    pattern: &str,
    options: &IntrinsicsOptions,
) -> Result<IntrinsicsCalibration> {
    let (w, h) = check_image_sizes(views)?;
    if views.iter().all(|v| v.detection.is_none()) {
        return Err(CalibError::PatternNotFound {
            pattern: pattern.to_string(),
            files: views
                .iter()
                .map(|v| v.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let needed = options.min_points.max(4);
    let mut status: Vec<std::result::Result<(), ViewRejection>> = views
        .iter()
        .map(|v| match &v.detection {
            None => Err(ViewRejection::NotFound),
            Some(d) if d.image_points.len() < needed => Err(ViewRejection::TooFewPoints {
                found: d.image_points.len(),
                needed,
            }),
            Some(_) => Ok(()),
        })
        .collect();
    let min_views = options.min_views.max(2);
    loop {
        let used: Vec<usize> = (0..views.len()).filter(|&i| status[i].is_ok()).collect();
        if used.len() < min_views {
            return Err(too_few(views, &status, used.len(), min_views));
        }
        let dets: Vec<&TargetDetection> = used
            .iter()
            .filter_map(|&i| views[i].detection.as_ref())
            .collect();
        let (camera, poses, cv_rms) = run_calibrate_camera(&dets, w, h, options, None)?;
        let rms: Vec<f64> = dets
            .iter()
            .zip(&poses)
            .map(|(d, p)| view_rms_px(&camera, p, d))
            .collect();
        let mut sorted = rms.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let limit = (options.outlier_factor * median).max(options.outlier_floor_px);
        let worst = rms
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(k, r)| (k, *r));
        if let Some((k, r)) = worst {
            if (r > limit || r.is_nan()) && used.len() > min_views {
                status[used[k]] = Err(ViewRejection::RmsOutlier {
                    rms_px: r,
                    limit_px: limit,
                });
                continue;
            }
        }
        let (mut sum, mut n) = (0.0, 0usize);
        for (d, p) in dets.iter().zip(&poses) {
            let (s, k) = reprojection_sum(&camera, p, d);
            sum += s;
            n += k;
        }
        let mut out_views = Vec::with_capacity(views.len());
        let mut k = 0;
        for (i, v) in views.iter().enumerate() {
            match &status[i] {
                Ok(()) => {
                    out_views.push(ViewResult {
                        name: v.name.clone(),
                        status: Ok(rms[k]),
                        cam_from_target: Some(poses[k]),
                    });
                    k += 1;
                }
                Err(e) => out_views.push(ViewResult {
                    name: v.name.clone(),
                    status: Err(e.clone()),
                    cam_from_target: None,
                }),
            }
        }
        return Ok(IntrinsicsCalibration {
            camera,
            rms_px: (sum / n.max(1) as f64).sqrt(),
            opencv_rms_px: cv_rms,
            views: out_views,
        });
    }
}

fn too_few(
    views: &[ViewInput],
    status: &[std::result::Result<(), ViewRejection>],
    usable: usize,
    needed: usize,
) -> CalibError {
    let dropped: Vec<String> = views
        .iter()
        .zip(status)
        .filter_map(|(v, s)| s.as_ref().err().map(|e| format!("{}: {e}", v.name)))
        .collect();
    CalibError::TooFewViews {
        usable,
        needed,
        detail: if dropped.is_empty() {
            String::new()
        } else {
            format!("; dropped {}", dropped.join(", "))
        },
    }
}

pub(crate) fn criteria() -> Result<TermCriteria> {
    TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        200,
        1e-12,
    )
    .map_err(cv_err("TermCriteria"))
}

pub(crate) fn cv_points(
    dets: &[&TargetDetection],
) -> (Vector<Vector<Point3f>>, Vector<Vector<Point2f>>) {
    let obj: Vector<Vector<Point3f>> = dets.iter().map(|d| points3f(&d.object_points_m)).collect();
    let img: Vector<Vector<Point2f>> = dets.iter().map(|d| points2f(&d.image_points)).collect();
    (obj, img)
}

pub(crate) fn flags(options: &IntrinsicsOptions) -> i32 {
    let mut f = 0;
    if options.fix_k3 {
        f |= calib3d::CALIB_FIX_K3;
    }
    if options.zero_tangential {
        f |= calib3d::CALIB_ZERO_TANGENT_DIST;
    }
    f
}

/// `calibrateCamera` on the given views: camera, target poses, OpenCV's RMS.
fn run_calibrate_camera(
    dets: &[&TargetDetection],
    w: u32,
    h: u32,
    options: &IntrinsicsOptions,
    guess: Option<&Camera>,
) -> Result<(Camera, Vec<Isometry3<f64>>, f64)> {
    let (obj, img) = cv_points(dets);
    let (mut k, mut d) = match guess {
        Some(c) => (k_mat(c)?, dist_mat(&c.distortion)?),
        None => (Mat::default(), Mat::default()),
    };
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let mut f = flags(options);
    if guess.is_some() {
        f |= calib3d::CALIB_USE_INTRINSIC_GUESS;
    }
    let rms = calib3d::calibrate_camera(
        &obj,
        &img,
        Size::new(w as i32, h as i32),
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        f,
        criteria()?,
    )
    .map_err(cv_err("calibrateCamera"))?;
    let camera = camera_from_cv(&k, &d, w, h)?;
    let mut poses = Vec::with_capacity(dets.len());
    for (r, t) in rvecs.iter().zip(tvecs.iter()) {
        poses.push(isometry_from_rvec(
            &vector3(&r, "rvec")?,
            &vector3(&t, "tvec")?,
        ));
    }
    Ok((camera, poses, rms))
}

/// Leave-one-out stability: for every used view of `full`, the camera calibrated without it
/// (same options, no further rejection). Returns `(left-out view name, camera)`.
pub fn leave_one_out(
    views: &[ViewInput],
    full: &IntrinsicsCalibration,
    options: &IntrinsicsOptions,
) -> Result<Vec<(String, Camera)>> {
    let used: Vec<&ViewInput> = views
        .iter()
        .zip(&full.views)
        .filter(|(_, r)| r.status.is_ok())
        .map(|(v, _)| v)
        .collect();
    let (w, h) = (full.camera.width_px, full.camera.height_px);
    let mut out = Vec::new();
    for skip in 0..used.len() {
        let dets: Vec<&TargetDetection> = used
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != skip)
            .filter_map(|(_, v)| v.detection.as_ref())
            .collect();
        if dets.len() < 2 {
            break;
        }
        let (cam, _, _) = run_calibrate_camera(&dets, w, h, options, None)?;
        out.push((used[skip].name.clone(), cam));
    }
    Ok(out)
}
