//! One camera image with its timestamp and camera id.

use image::{GrayImage, RgbImage};

/// The pixels of a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameImage {
    /// 8-bit grey levels.
    Gray(GrayImage),
    /// 8-bit RGB (R first).
    Rgb(RgbImage),
}

impl FrameImage {
    /// Width and height in pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        match self {
            FrameImage::Gray(g) => g.dimensions(),
            FrameImage::Rgb(c) => c.dimensions(),
        }
    }

    /// A grey-level view of the pixels (luma, ITU-R 601 weights, as the `image` crate converts).
    pub fn to_gray(&self) -> GrayImage {
        match self {
            FrameImage::Gray(g) => g.clone(),
            FrameImage::Rgb(c) => image::DynamicImage::ImageRgb8(c.clone()).to_luma8(),
        }
    }
}

/// One image as it comes from a frame source.
///
/// `stamp_ns` is the capture or simulation time in nanoseconds; vision and control never read the
/// wall clock, they use this.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Capture / simulation timestamp, nanoseconds.
    pub stamp_ns: u64,
    /// Which camera took it (e.g. `"head_left"`).
    pub camera_id: String,
    /// The pixels.
    pub image: FrameImage,
}

impl Frame {
    /// A frame from its parts.
    pub fn new(stamp_ns: u64, camera_id: impl Into<String>, image: FrameImage) -> Self {
        Self {
            stamp_ns,
            camera_id: camera_id.into(),
            image,
        }
    }
}
