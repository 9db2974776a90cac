//! Full-frame (or region) blob detection: segmentation, connected components, filters and the
//! sub-pixel soft-membership centroid.

use vservo_calib::ImagePoint;

use crate::blob::{Blob, BlobKind, BlobParams, PixelRect};
use crate::centroid::{circularity, measure, PixelSource};
use crate::cv::{segment_components, ComponentStat};
use crate::error::{Result, VisionError};
use crate::frame::{Frame, FrameImage};
use crate::measurement::LostReason;

/// One connected component of a region and what the filters say about it.
#[derive(Debug, Clone)]
pub(crate) struct Candidate {
    /// OpenCV statistics of the component (binary centroid, bbox, area).
    pub stat: ComponentStat,
    /// The component touches an edge of the region that is not an image edge: it may continue
    /// outside, so its statistics are not trusted (verdict not computed).
    pub truncated: bool,
    /// The blob, or why it is rejected.
    pub verdict: std::result::Result<Blob, LostReason>,
}

/// The frame's size, or an error for an empty frame or a frame the blob kind cannot read.
pub(crate) fn check_frame(frame: &Frame, params: &BlobParams) -> Result<(u32, u32)> {
    let (w, h) = frame.image.dimensions();
    if w == 0 || h == 0 {
        return Err(VisionError::EmptyImage {
            camera_id: frame.camera_id.clone(),
            width_px: w,
            height_px: h,
        });
    }
    if w > i32::MAX as u32 / 4 || h > i32::MAX as u32 / 4 {
        return Err(VisionError::UnsupportedImage {
            camera_id: frame.camera_id.clone(),
            problem: format!("{w}x{h} px is too large for OpenCV"),
        });
    }
    if let (FrameImage::Gray(_), BlobKind::Color { .. }) = (&frame.image, &params.kind) {
        return Err(VisionError::UnsupportedImage {
            camera_id: frame.camera_id.clone(),
            problem: "colour blob detection needs an RGB frame, got a grey one".into(),
        });
    }
    Ok((w, h))
}

fn pixel_source<'a>(frame: &'a Frame, params: &BlobParams) -> PixelSource<'a> {
    match (&frame.image, &params.kind) {
        (FrameImage::Gray(g), _) => PixelSource::Gray(g),
        (FrameImage::Rgb(c), BlobKind::Gray { .. }) => PixelSource::Luma(c),
        (FrameImage::Rgb(c), BlobKind::Color { .. }) => PixelSource::Rgb(c),
    }
}

/// Segment `roi` (clipped to the frame), label it and judge every component. The caller has
/// checked the frame and the parameters.
pub(crate) fn candidates(
    frame: &Frame,
    params: &BlobParams,
    roi: PixelRect,
) -> Result<Vec<Candidate>> {
    let (w, h) = frame.image.dimensions();
    let roi = roi.grown_clipped(0, w, h);
    if roi.is_empty() {
        return Ok(Vec::new());
    }
    let comps = segment_components(&frame.image, &params.kind, roi)?;
    let labels = comps.labels();
    let src = pixel_source(frame, params);
    let mut out = Vec::with_capacity(comps.stats.len());
    for stat in &comps.stats {
        let b = stat.bbox;
        let truncated = (b.x == roi.x && roi.x > 0)
            || (b.y == roi.y && roi.y > 0)
            || (b.x_end() == roi.x_end() && roi.x_end() < w)
            || (b.y_end() == roi.y_end() && roi.y_end() < h);
        let verdict = if truncated {
            Err(LostReason::NotFound { window: roi })
        } else {
            judge(src, labels, &comps.roi(), stat, params, w, h)
        };
        out.push(Candidate {
            stat: *stat,
            truncated,
            verdict,
        });
    }
    Ok(out)
}

fn judge(
    src: PixelSource<'_>,
    labels: &[i32],
    roi: &PixelRect,
    stat: &ComponentStat,
    params: &BlobParams,
    w: u32,
    h: u32,
) -> std::result::Result<Blob, LostReason> {
    let b = stat.bbox;
    let area = stat.area_px as f64;
    if area < params.min_area_px || area > params.max_area_px {
        return Err(LostReason::AreaOutOfRange {
            area_px: area,
            min: params.min_area_px,
            max: params.max_area_px,
        });
    }
    if b.max_side_px() > params.max_bbox_px {
        return Err(LostReason::BboxTooLarge {
            side_px: b.max_side_px(),
            max: params.max_bbox_px,
        });
    }
    if params.reject_border_blobs && (b.x == 0 || b.y == 0 || b.x_end() >= w || b.y_end() >= h) {
        return Err(LostReason::OutOfImage);
    }
    let circ = circularity(labels, roi, stat);
    if circ < params.min_circularity {
        return Err(LostReason::NotCircular {
            circularity: circ,
            min: params.min_circularity,
        });
    }
    measure(src, labels, roi, stat, circ, params)
}

/// All acceptable blobs of the full frame.
///
/// Segmentation by OpenCV (`cvtColor` RGB→HSV + `inRange` for [`BlobKind::Color`], `threshold`
/// for [`BlobKind::Gray`], RGB frames converted to luma), connected components (OpenCV
/// `connectedComponentsWithStats`, 8-connectivity), filters on area, bounding box, image border
/// and circularity (axis ratio from the second moments), then the sub-pixel centroid: first
/// moments of a soft membership `w = clamp(((p − bg)·(fg − bg)) / |fg − bg|², 0, 1)` over the
/// pixels within `centroid_margin_px` of the component, with `fg` the mean of the component's
/// interior, `bg` a local background level fitted to the annulus outside that band
/// (`background_fit`, see the `centroid` module), weights below `soft_weight_floor` and
/// pixels of other components dropped. Blobs come in OpenCV label order (raster order of their first pixel).
///
/// Errors: invalid `params`, empty frame, colour kind on a grey frame, OpenCV failure.
pub fn detect_blobs(frame: &Frame, params: &BlobParams) -> Result<Vec<Blob>> {
    params.validate()?;
    let (w, h) = check_frame(frame, params)?;
    Ok(candidates(frame, params, PixelRect::full(w, h))?
        .into_iter()
        .filter_map(|c| c.verdict.ok())
        .collect())
}

/// The naive full-frame OpenCV pipeline, the baseline of the benches: segmentation of the whole
/// frame (`cvtColor` RGB→HSV + `inRange`, or `threshold`), `connectedComponentsWithStats`, and
/// the binary centroids from its statistics for components whose area is in
/// `[min_area_px, max_area_px]`. No sub-pixel refinement, no other filter.
pub fn naive_full_frame_centroids(frame: &Frame, params: &BlobParams) -> Result<Vec<ImagePoint>> {
    params.validate()?;
    let (w, h) = check_frame(frame, params)?;
    let comps = segment_components(&frame.image, &params.kind, PixelRect::full(w, h))?;
    Ok(comps
        .stats
        .iter()
        .filter(|s| {
            (s.area_px as f64) >= params.min_area_px && (s.area_px as f64) <= params.max_area_px
        })
        .map(|s| s.centroid)
        .collect())
}
