//! OpenCV adapter for edges and straight lines: Canny + standard Hough transform on a grey image
//! or a region of it. `image` buffers are wrapped as `Mat` headers without copying; results come
//! back as plain Rust data. Nothing here is public outside the crate.

use image::GrayImage;
use opencv::core::{Mat, Rect, Vec2f, Vector};
use opencv::imgproc;

use crate::blob::PixelRect;
use crate::error::{Result, VisionError};

use crate::cv::{cv_err, gray_mat};

/// Settings of [`canny_hough`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct HoughSettings {
    /// Canny low / high thresholds (OpenCV's units: Sobel gradient, 3x3 aperture).
    pub canny_low: f64,
    pub canny_high: f64,
    /// Accumulator resolution: distance (px) and angle (rad).
    pub rho_step_px: f64,
    pub theta_step_rad: f64,
    /// Smallest number of votes of a line.
    pub min_votes: i32,
}

/// Canny then `HoughLines` on `roi` of `image` (the whole image when `None`): lines as
/// `(ρ, θ)` with `u cos θ + v sin θ = ρ` in FULL-image pixel coordinates, strongest first
/// (OpenCV's order).
pub(crate) fn canny_hough(
    image: &GrayImage,
    roi: Option<PixelRect>,
    s: &HoughSettings,
) -> Result<Vec<(f64, f64)>> {
    let (w, h) = image.dimensions();
    let roi = roi.unwrap_or(PixelRect::full(w, h));
    if roi.is_empty() || roi.x_end() > w || roi.y_end() > h {
        return Err(VisionError::InvalidParams {
            field: "roi",
            problem: format!(
                "x={} y={} w={} h={} px is empty or not inside the {w}x{h} px image",
                roi.x, roi.y, roi.w, roi.h
            ),
        });
    }
    let full = gray_mat(image)?;
    let rect = Rect::new(roi.x as i32, roi.y as i32, roi.w as i32, roi.h as i32);
    let sub = Mat::roi(&full, rect).map_err(cv_err("Mat::roi"))?;
    let mut edges = Mat::default();
    imgproc::canny(&sub, &mut edges, s.canny_low, s.canny_high, 3, true)
        .map_err(cv_err("Canny"))?;
    let mut lines: Vector<Vec2f> = Vector::new();
    imgproc::hough_lines(
        &edges,
        &mut lines,
        s.rho_step_px,
        s.theta_step_rad,
        s.min_votes,
        0.0,
        0.0,
        0.0,
        std::f64::consts::PI,
    )
    .map_err(cv_err("HoughLines"))?;
    let (ox, oy) = (f64::from(roi.x), f64::from(roi.y));
    Ok(lines
        .iter()
        .map(|l| {
            let (rho, theta) = (f64::from(l[0]), f64::from(l[1]));
            (rho + ox * theta.cos() + oy * theta.sin(), theta)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    #[test]
    fn finds_a_vertical_step_in_full_image_coordinates() {
        let img = GrayImage::from_fn(120, 90, |x, _| Luma([if x >= 70 { 200 } else { 30 }]));
        let s = HoughSettings {
            canny_low: 50.0,
            canny_high: 150.0,
            rho_step_px: 1.0,
            theta_step_rad: std::f64::consts::PI / 180.0,
            min_votes: 30,
        };
        let lines = canny_hough(&img, Some(PixelRect::new(40, 10, 60, 70)), &s).unwrap();
        let (rho, theta) = lines[0];
        assert!(theta.abs() < 0.02 || (theta - std::f64::consts::PI).abs() < 0.02);
        assert!((rho.abs() - 69.5).abs() < 1.5, "{rho}");
        assert!(canny_hough(&img, Some(PixelRect::new(100, 0, 40, 10)), &s).is_err());
    }
}
