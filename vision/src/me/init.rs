//! Line detection for initialisation: Canny + Hough (OpenCV) in a region of interest, the
//! rod-edge pair of the rendered rod scene, and the naive full-frame baseline of the benches.

use image::GrayImage;
use serde::{Deserialize, Serialize};

use super::pixel_line::PixelLine;
use crate::blob::PixelRect;
use crate::cv_edges::{canny_hough, HoughSettings};
use crate::error::Result;

/// Settings of the Hough initialisation ([`hough_lines`], [`detect_rod_edges`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HoughInitParams {
    /// Region of interest; `None` = the whole image. Default `None`.
    pub roi: Option<PixelRect>,
    /// Canny low threshold (OpenCV Sobel units, L2 gradient). Default 40.
    pub canny_low: f64,
    /// Canny high threshold. Default 120.
    pub canny_high: f64,
    /// Accumulator distance step, pixels. Default 1.
    pub rho_step_px: f64,
    /// Accumulator angle step, degrees (fine, so that a long edge is predicted within the ME
    /// search range over its whole length). Default 0.1.
    pub theta_step_deg: f64,
    /// Smallest number of votes. Default 150.
    pub min_votes: i32,
    /// The two rod edges: largest angle between them, degrees. Default 10.
    pub max_edge_angle_deg: f64,
    /// The two rod edges: smallest distance between them, pixels (also rejects the duplicates
    /// Hough gives for one edge). Default 8.
    pub min_edge_separation_px: f64,
}

impl Default for HoughInitParams {
    fn default() -> Self {
        HoughInitParams {
            roi: None,
            canny_low: 40.0,
            canny_high: 120.0,
            rho_step_px: 1.0,
            theta_step_deg: 0.1,
            min_votes: 150,
            max_edge_angle_deg: 10.0,
            min_edge_separation_px: 8.0,
        }
    }
}

/// Canny + standard Hough lines in `params.roi`, strongest first, full-image pixels.
pub fn hough_lines(image: &GrayImage, params: &HoughInitParams) -> Result<Vec<PixelLine>> {
    let s = HoughSettings {
        canny_low: params.canny_low,
        canny_high: params.canny_high,
        rho_step_px: params.rho_step_px,
        theta_step_rad: params.theta_step_deg.to_radians(),
        min_votes: params.min_votes,
    };
    Ok(canny_hough(image, params.roi, &s)?
        .into_iter()
        .filter_map(|(rho, theta)| PixelLine::from_polar(rho, theta))
        .collect())
}

/// The naive full-frame pipeline the benches compare with: Canny (50, 150) on the whole image
/// and `HoughLines` at 1 px / 1°, 100 votes; at most `max_lines` lines, strongest first.
pub fn naive_full_frame_lines(image: &GrayImage, max_lines: usize) -> Result<Vec<PixelLine>> {
    let s = HoughSettings {
        canny_low: 50.0,
        canny_high: 150.0,
        rho_step_px: 1.0,
        theta_step_rad: 1f64.to_radians(),
        min_votes: 100,
    };
    Ok(canny_hough(image, None, &s)?
        .into_iter()
        .take(max_lines)
        .filter_map(|(rho, theta)| PixelLine::from_polar(rho, theta))
        .collect())
}

/// The two edges of a rod: the strongest Hough line, and the strongest one within
/// `max_edge_angle_deg` of it and at least `min_edge_separation_px` away from it (measured at
/// the centre of the region of interest); `None` when there is no such pair.
pub fn detect_rod_edges(
    image: &GrayImage,
    params: &HoughInitParams,
) -> Result<Option<[PixelLine; 2]>> {
    let lines = hough_lines(image, params)?;
    let Some(first) = lines.first().copied() else {
        return Ok(None);
    };
    let (w, h) = image.dimensions();
    let roi = params.roi.unwrap_or(PixelRect::full(w, h));
    let centre = vservo_calib::ImagePoint::new(
        f64::from(roi.x) + 0.5 * f64::from(roi.w),
        f64::from(roi.y) + 0.5 * f64::from(roi.h),
    );
    let on_first = first.project(&centre);
    let second = lines.iter().skip(1).find(|l| {
        l.angle_to_rad(&first).to_degrees() <= params.max_edge_angle_deg
            && l.signed_distance_px(&on_first).abs() >= params.min_edge_separation_px
    });
    Ok(second.map(|s| [first, *s]))
}
