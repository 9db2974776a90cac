//! The only module that talks to OpenCV: segmentation and connected components of a frame or of
//! a region of it. `image` buffers are wrapped as `Mat` headers without copying; results come back
//! as plain Rust data. Nothing here is public outside the crate.

use std::ffi::c_void;

use image::{GrayImage, RgbImage};
use opencv::boxed_ref::BoxedRef;
use opencv::core::{self, Mat, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use vservo_calib::ImagePoint;

use crate::blob::{BlobKind, PixelRect, Polarity};
use crate::error::{Result, VisionError};
use crate::frame::FrameImage;

pub(crate) fn cv_err(operation: &'static str) -> impl Fn(opencv::Error) -> VisionError {
    move |e| VisionError::OpenCv {
        operation,
        message: e.message,
    }
}

/// A `Mat` header over the grey buffer (no copy).
pub(crate) fn gray_mat(img: &GrayImage) -> Result<BoxedRef<'_, Mat>> {
    let (w, h) = img.dimensions();
    let n = w as usize * h as usize;
    let data = img.as_raw().get(..n).ok_or(VisionError::OpenCv {
        operation: "Mat from GrayImage",
        message: "buffer shorter than width x height".into(),
    })?;
    Mat::new_rows_cols_with_data(h as i32, w as i32, data).map_err(cv_err("Mat from GrayImage"))
}

/// A `Mat` header (CV_8UC3, channels R, G, B) over the RGB buffer (no copy).
fn rgb_mat(img: &RgbImage) -> Result<BoxedRef<'_, Mat>> {
    let (w, h) = img.dimensions();
    let n = w as usize * h as usize * 3;
    let data = img.as_raw().get(..n).ok_or(VisionError::OpenCv {
        operation: "Mat from RgbImage",
        message: "buffer shorter than width x height x 3".into(),
    })?;
    // SAFETY: `data` holds h rows of w * 3 contiguous bytes, the header does not outlive the
    // returned BoxedRef whose lifetime is tied to `img`, and OpenCV only reads through it.
    let m = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            h as i32,
            w as i32,
            core::CV_8UC3,
            data.as_ptr().cast::<c_void>().cast_mut(),
            w as usize * 3,
        )
    }
    .map_err(cv_err("Mat from RgbImage"))?;
    Ok(BoxedRef::from(m))
}

/// Statistics of one connected component, full-image coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ComponentStat {
    /// Label in the component label image.
    pub label: i32,
    /// Bounding box.
    pub bbox: PixelRect,
    /// Pixel count.
    pub area_px: u32,
    /// Binary centroid (OpenCV's, pixel centres at integer coordinates).
    pub centroid: ImagePoint,
}

/// Connected components (8-connectivity) of the segmentation of a region of interest.
pub(crate) struct Components {
    roi: PixelRect,
    labels: Mat,
    /// One entry per foreground component (background label 0 excluded).
    pub stats: Vec<ComponentStat>,
}

impl Components {
    /// The region that was segmented.
    pub fn roi(&self) -> PixelRect {
        self.roi
    }
    /// The label image (row-major over `roi`), or empty if OpenCV gave an unexpected layout.
    pub fn labels(&self) -> &[i32] {
        self.labels.data_typed::<i32>().unwrap_or(&[])
    }
}

/// Label of full-image pixel (`x`, `y`) in a label slice over `roi`, 0 outside.
pub(crate) fn label_at(labels: &[i32], roi: &PixelRect, x: u32, y: u32) -> i32 {
    if x < roi.x || y < roi.y || x >= roi.x_end() || y >= roi.y_end() {
        return 0;
    }
    let i = (y - roi.y) as usize * roi.w as usize + (x - roi.x) as usize;
    labels.get(i).copied().unwrap_or(0)
}

fn hsv_mask(hsv: &Mat, low: [u8; 3], high: [u8; 3]) -> Result<Mat> {
    let s = |h: u8, c: [u8; 3]| Scalar::new(h as f64, c[1] as f64, c[2] as f64, 0.0);
    let mut mask = Mat::default();
    if low[0] <= high[0] {
        core::in_range(hsv, &s(low[0], low), &s(high[0], high), &mut mask)
            .map_err(cv_err("inRange"))?;
    } else {
        // Hue wraps around 180: [low, 180] or [0, high].
        let mut a = Mat::default();
        let mut b = Mat::default();
        core::in_range(hsv, &s(low[0], low), &s(180, high), &mut a).map_err(cv_err("inRange"))?;
        core::in_range(hsv, &s(0, low), &s(high[0], high), &mut b).map_err(cv_err("inRange"))?;
        core::bitwise_or(&a, &b, &mut mask, &core::no_array()).map_err(cv_err("bitwise_or"))?;
    }
    Ok(mask)
}

fn gray_mask(gray: &impl core::ToInputArray, threshold: u8, polarity: Polarity) -> Result<Mat> {
    let typ = match polarity {
        Polarity::Bright => imgproc::THRESH_BINARY,
        Polarity::Dark => imgproc::THRESH_BINARY_INV,
    };
    let mut mask = Mat::default();
    imgproc::threshold(gray, &mut mask, threshold as f64, 255.0, typ)
        .map_err(cv_err("threshold"))?;
    Ok(mask)
}

/// The 0/255 segmentation mask of `roi` (which must be non-empty and inside the image).
fn segment(image: &FrameImage, kind: &BlobKind, roi: PixelRect) -> Result<Mat> {
    let rect = Rect::new(roi.x as i32, roi.y as i32, roi.w as i32, roi.h as i32);
    match (image, kind) {
        (FrameImage::Rgb(rgb), BlobKind::Color { hsv_low, hsv_high }) => {
            let full = rgb_mat(rgb)?;
            let sub = Mat::roi(&full, rect).map_err(cv_err("Mat::roi"))?;
            let mut hsv = Mat::default();
            imgproc::cvt_color_def(&sub, &mut hsv, imgproc::COLOR_RGB2HSV)
                .map_err(cv_err("cvtColor RGB2HSV"))?;
            hsv_mask(&hsv, *hsv_low, *hsv_high)
        }
        (
            FrameImage::Rgb(rgb),
            BlobKind::Gray {
                threshold,
                polarity,
            },
        ) => {
            let full = rgb_mat(rgb)?;
            let sub = Mat::roi(&full, rect).map_err(cv_err("Mat::roi"))?;
            let mut gray = Mat::default();
            imgproc::cvt_color_def(&sub, &mut gray, imgproc::COLOR_RGB2GRAY)
                .map_err(cv_err("cvtColor RGB2GRAY"))?;
            gray_mask(&gray, *threshold, *polarity)
        }
        (
            FrameImage::Gray(g),
            BlobKind::Gray {
                threshold,
                polarity,
            },
        ) => {
            let full = gray_mat(g)?;
            let sub = Mat::roi(&full, rect).map_err(cv_err("Mat::roi"))?;
            gray_mask(&sub, *threshold, *polarity)
        }
        (FrameImage::Gray(_), BlobKind::Color { .. }) => Err(VisionError::OpenCv {
            operation: "segment",
            message: "colour blob kind on a grey frame".into(),
        }),
    }
}

/// Segment `roi` of the image (OpenCV cvtColor + inRange, or threshold) and label its connected
/// components (OpenCV connectedComponentsWithStats, 8-connectivity).
pub(crate) fn segment_components(
    image: &FrameImage,
    kind: &BlobKind,
    roi: PixelRect,
) -> Result<Components> {
    let mask = segment(image, kind, roi)?;
    let mut labels = Mat::default();
    let mut stats = Mat::default();
    let mut centroids = Mat::default();
    let n = imgproc::connected_components_with_stats(
        &mask,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        core::CV_32S,
    )
    .map_err(cv_err("connectedComponentsWithStats"))?;
    if !labels.is_continuous() || labels.typ() != core::CV_32S {
        return Err(VisionError::OpenCv {
            operation: "connectedComponentsWithStats",
            message: "unexpected label image layout".into(),
        });
    }
    let get_i = |r: i32, c: i32| stats.at_2d::<i32>(r, c).copied().map_err(cv_err("stats"));
    let get_f = |r: i32, c: i32| {
        centroids
            .at_2d::<f64>(r, c)
            .copied()
            .map_err(cv_err("centroids"))
    };
    let mut out = Vec::with_capacity(n.max(1) as usize - 1);
    for label in 1..n {
        let x = get_i(label, imgproc::CC_STAT_LEFT)?.max(0) as u32;
        let y = get_i(label, imgproc::CC_STAT_TOP)?.max(0) as u32;
        let w = get_i(label, imgproc::CC_STAT_WIDTH)?.max(0) as u32;
        let h = get_i(label, imgproc::CC_STAT_HEIGHT)?.max(0) as u32;
        let area = get_i(label, imgproc::CC_STAT_AREA)?.max(0) as u32;
        let cu = get_f(label, 0)?;
        let cv = get_f(label, 1)?;
        out.push(ComponentStat {
            label,
            bbox: PixelRect::new(roi.x + x, roi.y + y, w, h),
            area_px: area,
            centroid: ImagePoint::new(roi.x as f64 + cu, roi.y as f64 + cv),
        });
    }
    Ok(Components {
        roi,
        labels,
        stats: out,
    })
}
