//! The adapter between calib types and OpenCV: `Mat` headers over borrowed pixels, point and
//! pose conversions. Nothing here is public outside the crate.

use crate::camera::{Camera, Distortion};
use crate::error::{CalibError, Result};
use crate::geometry::ImagePoint;
use crate::opencv::target::GrayView;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::boxed_ref::BoxedRef;
use opencv::core::{Mat, Point2f, Point3f, Vector};
use opencv::prelude::*;

/// Map an OpenCV error to [`CalibError::OpenCv`].
pub(crate) fn cv_err(operation: &'static str) -> impl Fn(opencv::Error) -> CalibError {
    move |e| CalibError::OpenCv {
        operation,
        message: e.message,
    }
}

/// A `Mat` header (CV_8UC1) over the grey pixels, no copy.
pub(crate) fn gray_mat<'a>(view: &GrayView<'a>) -> Result<BoxedRef<'a, Mat>> {
    Mat::new_rows_cols_with_data(view.height_px as i32, view.width_px as i32, view.pixels)
        .map_err(cv_err("Mat from grey pixels"))
}

pub(crate) fn points2f(points: &[ImagePoint]) -> Vector<Point2f> {
    points
        .iter()
        .map(|p| Point2f::new(p.u_px as f32, p.v_px as f32))
        .collect()
}

pub(crate) fn points3f(points: &[Point3<f64>]) -> Vector<Point3f> {
    points
        .iter()
        .map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32))
        .collect()
}

pub(crate) fn image_points(points: &Vector<Point2f>) -> Vec<ImagePoint> {
    points
        .iter()
        .map(|p| ImagePoint::new(p.x as f64, p.y as f64))
        .collect()
}

/// 3×3 CV_64F matrix of K.
pub(crate) fn k_mat(camera: &Camera) -> Result<Mat> {
    let k = camera.k_matrix();
    mat3(&k)
}

pub(crate) fn mat3(m: &Matrix3<f64>) -> Result<Mat> {
    let rows: Vec<[f64; 3]> = (0..3).map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]).collect();
    Mat::from_slice_2d(&rows).map_err(cv_err("Mat from 3x3"))
}

/// 1×5 CV_64F distortion `[k1 k2 p1 p2 k3]`.
pub(crate) fn dist_mat(d: &Distortion) -> Result<Mat> {
    let v = d.to_array();
    Mat::from_slice(&v)
        .map_err(cv_err("Mat from distortion"))?
        .try_clone()
        .map_err(cv_err("Mat clone"))
}

/// The elements of a CV_64F matrix, row-major.
pub(crate) fn mat_f64(m: &Mat, what: &'static str) -> Result<Vec<f64>> {
    let m = if m.is_continuous() {
        m.try_clone().map_err(cv_err(what))?
    } else {
        m.clone()
    };
    let data = m.data_typed::<f64>().map_err(cv_err(what))?;
    Ok(data.to_vec())
}

pub(crate) fn matrix3(m: &Mat, what: &'static str) -> Result<Matrix3<f64>> {
    let v = mat_f64(m, what)?;
    if v.len() != 9 {
        return Err(CalibError::OpenCv {
            operation: what,
            message: format!("expected a 3x3 matrix, got {} elements", v.len()),
        });
    }
    Ok(Matrix3::from_row_slice(&v))
}

pub(crate) fn vector3(m: &Mat, what: &'static str) -> Result<Vector3<f64>> {
    let v = mat_f64(m, what)?;
    if v.len() != 3 {
        return Err(CalibError::OpenCv {
            operation: what,
            message: format!("expected 3 elements, got {}", v.len()),
        });
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// Camera from OpenCV's K and distortion (the first 5 coefficients; the others must be zero).
pub(crate) fn camera_from_cv(k: &Mat, dist: &Mat, width_px: u32, height_px: u32) -> Result<Camera> {
    let k = matrix3(k, "camera matrix")?;
    let d = mat_f64(dist, "distortion coefficients")?;
    let c = |i: usize| d.get(i).copied().unwrap_or(0.0);
    let cam = Camera {
        fx_px: k[(0, 0)],
        fy_px: k[(1, 1)],
        cx_px: k[(0, 2)],
        cy_px: k[(1, 2)],
        distortion: Distortion {
            k1: c(0),
            k2: c(1),
            p1: c(2),
            p2: c(3),
            k3: c(4),
        },
        width_px,
        height_px,
    };
    cam.validate()?;
    Ok(cam)
}

/// Rotation from a proper 3×3 matrix (re-orthonormalised).
pub(crate) fn rotation(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(m))
}

/// Isometry from an OpenCV rotation vector and translation.
pub(crate) fn isometry_from_rvec(rvec: &Vector3<f64>, tvec: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*tvec),
        UnitQuaternion::from_scaled_axis(*rvec),
    )
}

/// The 3×3 CV_64F rotation matrix and 3×1 translation of a pose.
pub(crate) fn pose_mats(pose: &Isometry3<f64>) -> Result<(Mat, Mat)> {
    let r = pose.rotation.to_rotation_matrix().into_inner();
    let t = pose.translation.vector;
    let tm = Mat::from_slice_2d(&[[t.x], [t.y], [t.z]]).map_err(cv_err("Mat from translation"))?;
    Ok((mat3(&r)?, tm))
}
