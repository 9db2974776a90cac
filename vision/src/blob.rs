//! Blobs (colour markers, grey dots) and the parameters that define what a blob is.
//!
//! Pixel convention (as OpenCV): the centre of pixel (column `x`, row `y`) is at
//! `ImagePoint { u_px: x, v_px: y }`; the image spans `[-0.5, width - 0.5]` in `u_px`.

use serde::{Deserialize, Serialize};
use vservo_calib::ImagePoint;

use crate::error::{Result, VisionError};

/// An axis-aligned rectangle of whole pixels, full-image coordinates: columns `x .. x + w`,
/// rows `y .. y + h` (end exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct PixelRect {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Width in pixels.
    pub w: u32,
    /// Height in pixels.
    pub h: u32,
}

impl PixelRect {
    /// A rectangle from its first column and row and its size.
    pub const fn new(x: u32, y: u32, w: u32, h: u32) -> Self {
        Self { x, y, w, h }
    }
    /// The whole `width_px` x `height_px` image.
    pub const fn full(width_px: u32, height_px: u32) -> Self {
        Self {
            x: 0,
            y: 0,
            w: width_px,
            h: height_px,
        }
    }
    /// True when it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.w == 0 || self.h == 0
    }
    /// One past the last column.
    pub fn x_end(&self) -> u32 {
        self.x + self.w
    }
    /// One past the last row.
    pub fn y_end(&self) -> u32 {
        self.y + self.h
    }
    /// Larger side, pixels.
    pub fn max_side_px(&self) -> u32 {
        self.w.max(self.h)
    }
    /// True when the pixel whose centre is nearest to `p` is inside.
    pub fn contains(&self, p: &ImagePoint) -> bool {
        let (u, v) = (p.u_px.round(), p.v_px.round());
        u >= self.x as f64
            && v >= self.y as f64
            && u < self.x_end() as f64
            && v < self.y_end() as f64
    }
    /// Shifted by (`du_px`, `dv_px`) (rounded), grown by `margin_px` on every side, clipped to a
    /// `width_px` x `height_px` image. May be empty when it leaves the image.
    pub fn shifted_grown_clipped(
        &self,
        du_px: f64,
        dv_px: f64,
        margin_px: u32,
        width_px: u32,
        height_px: u32,
    ) -> PixelRect {
        let du = if du_px.is_finite() {
            du_px.round() as i64
        } else {
            0
        };
        let dv = if dv_px.is_finite() {
            dv_px.round() as i64
        } else {
            0
        };
        let m = margin_px as i64;
        let x0 = (self.x as i64 + du - m).clamp(0, width_px as i64);
        let y0 = (self.y as i64 + dv - m).clamp(0, height_px as i64);
        let x1 = (self.x_end() as i64 + du + m).clamp(0, width_px as i64);
        let y1 = (self.y_end() as i64 + dv + m).clamp(0, height_px as i64);
        PixelRect::new(
            x0 as u32,
            y0 as u32,
            (x1 - x0).max(0) as u32,
            (y1 - y0).max(0) as u32,
        )
    }
    /// Grown by `margin_px` on every side, clipped to a `width_px` x `height_px` image.
    pub fn grown_clipped(&self, margin_px: u32, width_px: u32, height_px: u32) -> PixelRect {
        self.shifted_grown_clipped(0.0, 0.0, margin_px, width_px, height_px)
    }
    /// The smallest rectangle holding both.
    pub fn union(&self, other: &PixelRect) -> PixelRect {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        let x0 = self.x.min(other.x);
        let y0 = self.y.min(other.y);
        let x1 = self.x_end().max(other.x_end());
        let y1 = self.y_end().max(other.y_end());
        PixelRect::new(x0, y0, x1 - x0, y1 - y0)
    }
    /// A square of side `2 * radius_px + 1` around `p`, clipped to the image.
    pub fn around(p: &ImagePoint, radius_px: f64, width_px: u32, height_px: u32) -> PixelRect {
        let r = if radius_px.is_finite() {
            radius_px.max(0.0).ceil() as u32
        } else {
            0
        };
        let c = PixelRect::new(
            p.u_px.round().clamp(0.0, width_px.saturating_sub(1) as f64) as u32,
            p.v_px
                .round()
                .clamp(0.0, height_px.saturating_sub(1) as f64) as u32,
            1,
            1,
        );
        c.grown_clipped(r, width_px, height_px)
    }
}

/// One blob found in a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Blob {
    /// Sub-pixel centroid from soft-membership weighted moments (see [`crate::detect_blobs`]).
    pub centroid: ImagePoint,
    /// Area of the segmented (hard threshold) component, pixels.
    pub area_px: f64,
    /// Sum of the soft membership weights: the anti-aliased area, pixels.
    pub soft_area_px: f64,
    /// Bounding box of the segmented component.
    pub bbox: PixelRect,
    /// Axis ratio `sqrt(λ_min / λ_max)` of the eigenvalues of the component's second central
    /// moments: 1 for a disc, b/a for an ellipse of semi-axes a ≥ b.
    pub circularity: f64,
    /// Mean grey level (luma for colour frames) of the component's pixels, 0..255.
    pub mean_intensity: f64,
}

/// Which pixels belong to a blob: a colour range or a grey threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum BlobKind {
    /// HSV range, OpenCV 8-bit convention: H in 0..=180 (degrees / 2), S and V in 0..=255, bounds
    /// inclusive. When `hsv_low[0] > hsv_high[0]` the hue range wraps around 180 (reds). The frame
    /// must be RGB.
    Color {
        /// Lower bound (H, S, V).
        hsv_low: [u8; 3],
        /// Upper bound (H, S, V).
        hsv_high: [u8; 3],
    },
    /// Grey threshold. RGB frames are converted to luma first.
    Gray {
        /// `Bright`: pixels `> threshold`; `Dark`: pixels `<= threshold`.
        threshold: u8,
        /// Whether blobs are brighter or darker than the background.
        polarity: Polarity,
    },
}

/// How the sub-pixel centroid models the background around a blob from the annulus outside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BackgroundFit {
    /// One level per channel: the median of the annulus (right on a uniform background).
    Median,
    /// A plane per channel fitted robustly (Tukey biweight) to the annulus and evaluated at
    /// every pixel: follows gradients and the low-frequency part of a texture.
    Plane,
    /// The plane plus the annulus residuals smoothed along the rim (normalised convolution
    /// with a Gaussian of 1 px): the background just outside each part of the rim, which is
    /// what a textured background needs. The default.
    PlaneAndLocal,
}

/// Whether grey blobs are brighter or darker than their background.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Polarity {
    /// Blobs are bright on a dark background.
    Bright,
    /// Blobs are dark on a bright background.
    Dark,
}

/// What a blob is and how it is tracked. Defaults: green markers (H 35..=85, S ≥ 80, V ≥ 50),
/// 20..=20000 px², circularity ≥ 0.5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BlobParams {
    /// Segmentation rule.
    pub kind: BlobKind,
    /// Smallest accepted area of the segmented component, pixels.
    pub min_area_px: f64,
    /// Largest accepted area of the segmented component, pixels.
    pub max_area_px: f64,
    /// Smallest accepted circularity (axis ratio from the second moments, see [`Blob`]).
    pub min_circularity: f64,
    /// Largest accepted side of the bounding box, pixels.
    pub max_bbox_px: u32,
    /// Tracking: the search window is the last bounding box (shifted by the last displacement
    /// when `predict_motion`) grown by this on every side.
    pub search_margin_px: u32,
    /// Tracking: largest accepted distance between the prediction and the new centroid, pixels.
    pub max_jump_px: f64,
    /// Tracking: largest accepted area change between two frames (ratio ≥ 1, both directions).
    pub max_area_ratio: f64,
    /// Tracking: shift the search window and the prediction by the last displacement.
    pub predict_motion: bool,
    /// Tracking: when a blob is not found in its window, search the full frame for the nearest
    /// acceptable blob within `max_jump_px` of the prediction. This also re-acquires blobs
    /// lost earlier (near their last good position); without it a lost blob stays lost until
    /// re-initialised.
    pub full_frame_fallback: bool,
    /// Initialisation: a seed picks the blob containing it, or else the nearest blob whose
    /// centroid is within this radius, pixels.
    pub seed_radius_px: f64,
    /// Sub-pixel centroid: the moments are taken over the pixels within this (chamfer) distance
    /// of the segmented component, pixels: wide enough for the blur of the marker's edge, and
    /// no wider (every background pixel in the band adds its texture to the weights).
    pub centroid_margin_px: u32,
    /// Sub-pixel centroid: width of the annulus just outside the moment band (distances
    /// `centroid_margin_px` .. `centroid_margin_px + background_ring_px`) whose pixels give the
    /// local background level, pixels (0 is read as 1).
    pub background_ring_px: u32,
    /// Sub-pixel centroid: how the background under the blob is modelled from the annulus.
    pub background_fit: BackgroundFit,
    /// Sub-pixel centroid: soft weights below this are set to 0 (noise in the background).
    pub soft_weight_floor: f64,
    /// Sub-pixel centroid of colour blobs: when set, a pixel whose colour is farther than this
    /// fraction of |marker − background| from the background → marker segment is not a blend
    /// of the two (another object's colour in the window) and gets no weight. Default `None`
    /// (every pixel counts: right for markers on a uniform plate, and what the golden scenes
    /// with a checkered background need); the tip marks of `ObjectParams` use 0.2.
    pub max_blend_residual: Option<f64>,
    /// Reject blobs whose component touches the image border (their centroid is biased).
    pub reject_border_blobs: bool,
    /// Two tracked blobs whose centroids are closer than this are the same blob: both are
    /// reported `Lost { Ambiguous }`.
    pub min_separation_px: f64,
}

impl Default for BlobParams {
    fn default() -> Self {
        Self {
            kind: BlobKind::Color {
                hsv_low: [35, 80, 50],
                hsv_high: [85, 255, 255],
            },
            min_area_px: 20.0,
            max_area_px: 20000.0,
            min_circularity: 0.5,
            max_bbox_px: 200,
            search_margin_px: 10,
            max_jump_px: 20.0,
            max_area_ratio: 2.0,
            predict_motion: true,
            full_frame_fallback: true,
            seed_radius_px: 15.0,
            centroid_margin_px: 2,
            background_ring_px: 3,
            background_fit: BackgroundFit::PlaneAndLocal,
            soft_weight_floor: 0.05,
            max_blend_residual: None,
            reject_border_blobs: true,
            min_separation_px: 2.0,
        }
    }
}

impl BlobParams {
    /// Small bright dots on a dark target, grey threshold 150: the four dots of ViSP's
    /// `mire-2` sequence (areas 70..=300 px over the sequence).
    pub fn white_dots() -> Self {
        Self {
            kind: BlobKind::Gray {
                threshold: 150,
                polarity: Polarity::Bright,
            },
            min_area_px: 30.0,
            max_area_px: 1000.0,
            min_circularity: 0.25,
            max_bbox_px: 60,
            search_margin_px: 12,
            max_jump_px: 25.0,
            max_area_ratio: 1.5,
            ..Self::default()
        }
    }

    /// Check that the parameters can work.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, problem: String| {
            Err(VisionError::InvalidParams { field, problem })
        };
        if !(self.min_area_px.is_finite() && self.min_area_px >= 0.0) {
            return bad(
                "min_area_px",
                format!("{} must be finite and >= 0", self.min_area_px),
            );
        }
        if !(self.max_area_px.is_finite() && self.max_area_px >= self.min_area_px) {
            return bad(
                "max_area_px",
                format!(
                    "{} must be finite and >= min_area_px = {}",
                    self.max_area_px, self.min_area_px
                ),
            );
        }
        if !(0.0..=1.0).contains(&self.min_circularity) {
            return bad(
                "min_circularity",
                format!("{} must be in [0, 1]", self.min_circularity),
            );
        }
        if self.max_bbox_px == 0 {
            return bad("max_bbox_px", "must be > 0".into());
        }
        if !(self.max_jump_px.is_finite() && self.max_jump_px > 0.0) {
            return bad(
                "max_jump_px",
                format!("{} must be finite and > 0", self.max_jump_px),
            );
        }
        if !(self.max_area_ratio.is_finite() && self.max_area_ratio >= 1.0) {
            return bad(
                "max_area_ratio",
                format!("{} must be finite and >= 1", self.max_area_ratio),
            );
        }
        if !(self.seed_radius_px.is_finite() && self.seed_radius_px >= 0.0) {
            return bad(
                "seed_radius_px",
                format!("{} must be finite and >= 0", self.seed_radius_px),
            );
        }
        if let Some(r) = self.max_blend_residual {
            if !(r > 0.0) {
                return Err(VisionError::InvalidParams {
                    field: "max_blend_residual",
                    problem: format!("{r} must be positive"),
                });
            }
        }
        if !(0.0..1.0).contains(&self.soft_weight_floor) {
            return bad(
                "soft_weight_floor",
                format!("{} must be in [0, 1)", self.soft_weight_floor),
            );
        }
        if !(self.min_separation_px.is_finite() && self.min_separation_px >= 0.0) {
            return bad(
                "min_separation_px",
                format!("{} must be finite and >= 0", self.min_separation_px),
            );
        }
        if let BlobKind::Color { hsv_low, hsv_high } = &self.kind {
            if hsv_low[0] > 180 || hsv_high[0] > 180 {
                return bad(
                    "kind",
                    format!(
                        "hue bounds {} and {} must be <= 180 (OpenCV H)",
                        hsv_low[0], hsv_high[0]
                    ),
                );
            }
            for (c, name) in [(1, "saturation"), (2, "value")] {
                if hsv_low[c] > hsv_high[c] {
                    return bad(
                        "kind",
                        format!("{name} low {} > high {}", hsv_low[c], hsv_high[c]),
                    );
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_roundtrip_serde() {
        for p in [BlobParams::default(), BlobParams::white_dots()] {
            p.validate().unwrap();
            let s = serde_json::to_string(&p).unwrap();
            let back: BlobParams = serde_json::from_str(&s).unwrap();
            assert_eq!(back, p);
        }
        let partial: BlobParams = serde_json::from_str(r#"{"min_area_px": 5.0}"#).unwrap();
        assert_eq!(partial.min_area_px, 5.0);
        assert_eq!(partial.max_area_px, BlobParams::default().max_area_px);
    }

    #[test]
    fn invalid_params_are_named() {
        let p = BlobParams {
            min_area_px: 50.0,
            max_area_px: 10.0,
            ..BlobParams::default()
        };
        let e = p.validate().unwrap_err();
        assert!(e.to_string().contains("max_area_px"), "{e}");
        let p = BlobParams {
            kind: BlobKind::Color {
                hsv_low: [0, 0, 0],
                hsv_high: [200, 255, 255],
            },
            ..BlobParams::default()
        };
        assert!(p.validate().is_err());
        let p = BlobParams {
            max_jump_px: f64::NAN,
            ..BlobParams::default()
        };
        assert!(p.validate().is_err());
    }

    #[test]
    fn rect_grow_shift_clip() {
        let r = PixelRect::new(5, 5, 10, 10);
        assert_eq!(r.grown_clipped(3, 100, 100), PixelRect::new(2, 2, 16, 16));
        assert_eq!(r.grown_clipped(10, 18, 100), PixelRect::new(0, 0, 18, 25));
        assert_eq!(r.shifted_grown_clipped(-100.0, 0.0, 2, 100, 100).w, 0);
        assert_eq!(
            r.union(&PixelRect::new(20, 0, 1, 1)),
            PixelRect::new(5, 0, 16, 15)
        );
        assert!(r.contains(&ImagePoint::new(5.0, 14.4)));
        assert!(!r.contains(&ImagePoint::new(4.4, 10.0)));
    }
}
