//! Parameters of the moving-edge trackers ([`crate::MeLineTracker`], [`crate::RodTracker`]).

use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};

/// Parameters of the moving-edge (ME) line tracker, in the spirit of ViSP's `vpMe`.
///
/// Every field has a documented default ([`MeParams::default`]); a `me.toml` file may set any
/// subset of them (`#[serde(default)]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeParams {
    /// Distance between two sample sites along the line, pixels. Default 10.
    pub sample_step_px: f64,
    /// Half length of the search along the normal at each site, pixels (candidates at
    /// -range..=range in 1 px steps). Default 10.
    pub range_px: u32,
    /// Side of the square oriented step-edge masks, pixels (odd, 3..=15). Default 5.
    pub mask_size: u32,
    /// Likelihood threshold, grey levels: a candidate is kept when the absolute mask response
    /// reaches it. The response is normalised so that an ideal step of height `h` grey levels
    /// through the mask centre gives `h` (the mask weights are divided by the sum of their
    /// positive weights: the response is the mean grey level on the `+normal` side minus the
    /// mean on the other side). Default 20.
    pub threshold_grey: f64,
    /// Contrast test: the ratio of a candidate's response to the site's previous response must
    /// be above `1 - mu1`. Default 0.5.
    pub mu1: f64,
    /// Contrast test: ... and below `1 + mu2`. Default 0.5.
    pub mu2: f64,
    /// Predict the line's motion before the search: each site starts from the line
    /// extrapolated at constant velocity from the last two frames
    /// ([`crate::PixelLine::extrapolated_from`]), rounded to whole pixels along the normal, so
    /// an edge moving by more than `range_px` per frame at a steady speed stays in range.
    /// Default true.
    pub predict_motion: bool,
    /// When fewer than this fraction of the sites pass the search (a sudden start, stop or
    /// jerk), every site searches again with `retry_range_px` before the fit; the second
    /// search is kept when more sites pass it. Default 0.5.
    pub retry_fraction: f64,
    /// Half length of the second search, pixels (no second search when it is not larger than
    /// `range_px`). Default 20.
    pub retry_range_px: u32,
    /// The line is `lost` when fewer sites than this support the fit. Default 5.
    pub min_sites: usize,
    /// When fewer sites remain than this fraction of `length / sample_step_px`, the whole
    /// segment is re-sampled. Default 0.5.
    pub resample_fraction: f64,
    /// Tukey constant of the robust fit, in units of the MAD scale. Default 4.6851.
    pub tukey_c: f64,
    /// Floor of the robust residual scale, pixels (a perfect edge has MAD 0). Default 0.25.
    pub min_scale_px: f64,
    /// Iterations of the IRLS line fit. Default 10.
    pub irls_iterations: usize,
    /// Largest number of sites added at each extremity per frame while the edge continues.
    /// Default 1000 (in practice: until the edge ends or the image border).
    pub max_extension_sites: usize,
    /// A site added at an extremity must lie within this distance of the fitted line, pixels.
    /// Default 2.
    pub extension_tolerance_px: f64,
}

impl Default for MeParams {
    fn default() -> Self {
        MeParams {
            sample_step_px: 10.0,
            range_px: 10,
            mask_size: 5,
            threshold_grey: 20.0,
            mu1: 0.5,
            mu2: 0.5,
            predict_motion: true,
            retry_fraction: 0.5,
            retry_range_px: 20,
            min_sites: 5,
            resample_fraction: 0.5,
            tukey_c: 4.6851,
            min_scale_px: 0.25,
            irls_iterations: 10,
            max_extension_sites: 1000,
            extension_tolerance_px: 2.0,
        }
    }
}

impl MeParams {
    /// The parameters of ViSP 3.5's `line/` example, the anchor of `benches/me_lines.rs`
    /// (`trackMeLine.cpp`: `setRange(15)`, `setThreshold(15000)`, `setPointsToTrack(160)`, which
    /// only the NURBS tracker reads) on the `vpMe` defaults of 3.5 (sample step 10 px, mask size
    /// 5, 180 masks, mu1 = mu2 = 0.5), in our units:
    /// - threshold: ViSP's masks have integer weights ±100 (0 on the centre row of a 5 px mask), so
    ///   a step of `h` grey levels gives a convolution of `1000 h`, and its likelihood (the sum of
    ///   the current and previous convolutions, or twice the convolution without a previous one) is
    ///   `2000 h`: 15000 is a step of 7.5 grey levels, our `threshold_grey`;
    /// - extremities: `vpMeLine::seekExtremities` tries 3 new sites beyond each end per frame
    ///   (`max_extension_sites: 3`);
    /// - re-sampling: `vpMeLine::reSample` re-samples when fewer than 0.9 of `length / sample_step`
    ///   sites remain (`resample_fraction: 0.9`);
    /// - lost: `vpMeLine::leastSquare` throws with 2 sites or fewer (`min_sites: 3`).
    ///
    /// Not carried over (ours has no equivalent setting): ViSP's masks sit on the pixel grid at
    /// integer sites, ours on a rotated grid at sub-pixel sites; ViSP's extremity sites search
    /// ±1 px, ours the full range.
    pub fn visp_line_example() -> Self {
        Self {
            sample_step_px: 10.0,
            range_px: 15,
            mask_size: 5,
            threshold_grey: 7.5,
            mu1: 0.5,
            mu2: 0.5,
            max_extension_sites: 3,
            resample_fraction: 0.9,
            min_sites: 3,
            ..Self::default()
        }
    }

    /// Check the ranges; [`VisionError::InvalidParams`] names the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, problem: String| {
            Err(VisionError::InvalidParams { field, problem })
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(pos(self.sample_step_px) && self.sample_step_px >= 1.0) {
            return bad(
                "sample_step_px",
                format!("{} must be finite and >= 1", self.sample_step_px),
            );
        }
        if !(1..=200).contains(&self.range_px) {
            return bad("range_px", format!("{} is not in 1..=200", self.range_px));
        }
        if !(3..=15).contains(&self.mask_size) || self.mask_size.is_multiple_of(2) {
            return bad(
                "mask_size",
                format!("{} must be odd and in 3..=15", self.mask_size),
            );
        }
        if !pos(self.threshold_grey) {
            return bad(
                "threshold_grey",
                format!("{} must be positive and finite", self.threshold_grey),
            );
        }
        if !(self.mu1.is_finite() && (0.0..=1.0).contains(&self.mu1)) {
            return bad("mu1", format!("{} is not in [0, 1]", self.mu1));
        }
        if !(self.mu2.is_finite() && self.mu2 >= 0.0) {
            return bad("mu2", format!("{} must be finite and >= 0", self.mu2));
        }
        if !(self.retry_fraction.is_finite() && (0.0..=1.0).contains(&self.retry_fraction)) {
            return bad(
                "retry_fraction",
                format!("{} is not in [0, 1]", self.retry_fraction),
            );
        }
        if self.retry_range_px > 200 {
            return bad(
                "retry_range_px",
                format!("{} is not in 0..=200", self.retry_range_px),
            );
        }
        if self.min_sites < 2 {
            return bad(
                "min_sites",
                format!("{} must be at least 2", self.min_sites),
            );
        }
        if !(self.resample_fraction.is_finite() && (0.0..=1.0).contains(&self.resample_fraction)) {
            return bad(
                "resample_fraction",
                format!("{} is not in [0, 1]", self.resample_fraction),
            );
        }
        if !pos(self.tukey_c) {
            return bad("tukey_c", format!("{} must be positive", self.tukey_c));
        }
        if !pos(self.min_scale_px) {
            return bad(
                "min_scale_px",
                format!("{} must be positive", self.min_scale_px),
            );
        }
        if self.irls_iterations == 0 || self.irls_iterations > 100 {
            return bad(
                "irls_iterations",
                format!("{} is not in 1..=100", self.irls_iterations),
            );
        }
        if !pos(self.extension_tolerance_px) {
            return bad(
                "extension_tolerance_px",
                format!("{} must be positive", self.extension_tolerance_px),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_fields_are_named() {
        MeParams::default().validate().unwrap();
        let p = MeParams {
            mask_size: 4,
            ..MeParams::default()
        };
        let msg = p.validate().unwrap_err().to_string();
        assert!(msg.contains("mask_size") && !msg.contains('\n'), "{msg}");
        let p = MeParams {
            sample_step_px: f64::NAN,
            ..MeParams::default()
        };
        assert!(p.validate().is_err());
    }

    #[test]
    fn serde_defaults_fill_missing_fields() {
        let p: MeParams = serde_json::from_str(r#"{"range_px": 15}"#).unwrap();
        assert_eq!(p.range_px, 15);
        assert_eq!(p.mask_size, 5);
    }
}
