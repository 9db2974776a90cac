//! OpenCV adapter for straight-line extraction: Canny edges and the standard Hough transform on
//! plain 8-bit buffers. Results come back as plain Rust data; nothing here is public outside the
//! crate.

use opencv::core::{self, Mat, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::error::{Result, VisionError};

fn cv_err(operation: &'static str) -> impl Fn(opencv::Error) -> VisionError {
    move |e| VisionError::OpenCv {
        operation,
        message: e.message,
    }
}

/// A line of the Hough accumulator, in the coordinates of the buffer: `u cos θ + v sin θ = ρ`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HoughLine {
    /// ρ, pixels.
    pub rho_px: f64,
    /// θ in [0, π), radians.
    pub theta_rad: f64,
    /// Accumulator votes.
    pub votes: f64,
}

/// Canny edges (OpenCV `Canny`, aperture 3, L2 gradient) of a `w` x `h` 8-bit row-major buffer:
/// 255 on edges, 0 elsewhere.
pub(crate) fn canny(data: &[u8], w: u32, h: u32, low: f64, high: f64) -> Result<Vec<u8>> {
    let n = w as usize * h as usize;
    let data = data.get(..n).ok_or(VisionError::OpenCv {
        operation: "Canny",
        message: "buffer shorter than width x height".into(),
    })?;
    let src = Mat::new_rows_cols_with_data(h as i32, w as i32, data).map_err(cv_err("Mat"))?;
    let mut edges = Mat::default();
    imgproc::canny(&src, &mut edges, low, high, 3, true).map_err(cv_err("Canny"))?;
    let out = edges.data_bytes().map_err(cv_err("Canny output"))?;
    if out.len() != n {
        return Err(VisionError::OpenCv {
            operation: "Canny",
            message: "unexpected output layout".into(),
        });
    }
    Ok(out.to_vec())
}

/// Standard Hough transform (OpenCV `HoughLines`) of a `w` x `h` 0/255 edge buffer, θ
/// restricted to `[min_theta, max_theta]` (within [0, π]), strongest first.
#[allow(clippy::too_many_arguments)]
pub(crate) fn hough_lines(
    edges: &[u8],
    w: u32,
    h: u32,
    rho_res_px: f64,
    theta_res_rad: f64,
    threshold: i32,
    min_theta: f64,
    max_theta: f64,
) -> Result<Vec<HoughLine>> {
    let n = w as usize * h as usize;
    let edges = edges.get(..n).ok_or(VisionError::OpenCv {
        operation: "HoughLines",
        message: "buffer shorter than width x height".into(),
    })?;
    let src = Mat::new_rows_cols_with_data(h as i32, w as i32, edges).map_err(cv_err("Mat"))?;
    let mut lines: Vector<core::Vec3f> = Vector::new();
    imgproc::hough_lines(
        &src,
        &mut lines,
        rho_res_px,
        theta_res_rad,
        threshold.max(1),
        0.0,
        0.0,
        min_theta,
        max_theta,
    )
    .map_err(cv_err("HoughLines"))?;
    Ok(lines
        .iter()
        .map(|l| HoughLine {
            rho_px: l[0] as f64,
            theta_rad: l[1] as f64,
            votes: l[2] as f64,
        })
        .collect())
}
