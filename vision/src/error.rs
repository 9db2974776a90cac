//! The error type of the vision crate.
//!
//! An error means the call could not be carried out at all (bad input, OpenCV failure). A marker
//! that is simply not visible is not an error: it is a [`crate::Tracked::Lost`] value.

/// Everything that can go wrong in `vservo-vision`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    /// The frame has zero width or zero height.
    #[error("frame from camera `{camera_id}` is empty ({width_px}x{height_px} px)")]
    EmptyImage {
        /// The camera that produced the frame.
        camera_id: String,
        /// Width of the frame in pixels.
        width_px: u32,
        /// Height of the frame in pixels.
        height_px: u32,
    },
    /// A tracker seed lies outside the image (or is not finite).
    #[error("seed {index} at ({u_px}, {v_px}) px is outside the {width_px}x{height_px} px image")]
    SeedOutsideImage {
        /// Index of the seed in the slice given to the tracker.
        index: usize,
        /// Column of the seed, pixels.
        u_px: f64,
        /// Row of the seed, pixels.
        v_px: f64,
        /// Width of the image, pixels.
        width_px: u32,
        /// Height of the image, pixels.
        height_px: u32,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {operation} failed: {message}")]
    OpenCv {
        /// The OpenCV function or step that failed (e.g. `cvtColor`).
        operation: &'static str,
        /// OpenCV's message.
        message: String,
    },
    /// Parameters that cannot work (e.g. `min_area_px > max_area_px`).
    #[error("invalid parameter `{field}`: {problem}")]
    InvalidParams {
        /// The offending field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A frame with the wrong pixel format for the requested detector.
    #[error("frame from camera `{camera_id}`: {problem}")]
    UnsupportedImage {
        /// The camera that produced the frame.
        camera_id: String,
        /// What is wrong (e.g. a colour detector given a grey frame).
        problem: String,
    },
}

/// `Result` with [`VisionError`].
pub type Result<T> = std::result::Result<T, VisionError>;
