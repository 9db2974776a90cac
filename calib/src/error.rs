//! The error type of the calib crate.

use std::path::PathBuf;

/// Everything that can go wrong in `vservo-calib`.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// A camera file could not be read from disk.
    #[error("camera file {path}: cannot read: {source}")]
    CameraFileRead {
        /// The file that was asked for.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A camera file could not be written.
    #[error("camera file {path}: cannot write: {source}")]
    CameraFileWrite {
        /// The file that was asked for.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A camera file is missing a field or a field is malformed.
    #[error("camera file {path}: field `{field}`: {problem}")]
    CameraFileField {
        /// The file (or `<string>` when parsed from memory).
        path: PathBuf,
        /// The field that is missing or wrong.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Camera parameters that cannot describe a camera (zero focal length, zero size, NaN...).
    #[error("invalid camera: {problem}")]
    InvalidCamera {
        /// What is wrong.
        problem: String,
    },
    /// A calibration pattern description (`chessboard:9x6:0.025`, ...) that cannot be used.
    #[error("pattern `{spec}`: {problem}")]
    InvalidPattern {
        /// The pattern text as given.
        spec: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Too few usable views (or poses) for a calibration.
    #[error("too few views: {usable} usable, at least {needed} needed{detail}")]
    TooFewViews {
        /// Views that passed detection and rejection.
        usable: usize,
        /// The minimum.
        needed: usize,
        /// Why the other views were dropped (starts with "; " when not empty).
        detail: String,
    },
    /// The calibration pattern was found in none of the images.
    #[error("pattern {pattern} not found in any image: {files}")]
    PatternNotFound {
        /// The pattern, as text.
        pattern: String,
        /// The images, comma separated.
        files: String,
    },
    /// Images of one calibration do not all have the same size.
    #[error("inconsistent image sizes: {file} is {size}, {first_file} is {expected}")]
    InconsistentImageSize {
        /// The image with the other size.
        file: String,
        /// Its size `WxH`.
        size: String,
        /// The first image.
        first_file: String,
        /// The size of the first image `WxH`.
        expected: String,
    },
    /// Hand-eye motions that do not determine the transform (all rotations about one axis...).
    #[error("degenerate hand-eye motion: {problem}")]
    DegenerateMotion {
        /// What is missing in the motions.
        problem: String,
    },
    /// Inputs of a calibration routine that do not fit together.
    #[error("{what}: {problem}")]
    InvalidInput {
        /// The input.
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An OpenCV call failed (feature `opencv`).
    #[error("OpenCV {operation}: {message}")]
    OpenCv {
        /// The OpenCV function.
        operation: &'static str,
        /// OpenCV's message.
        message: String,
    },
}

/// Result alias of the calib crate.
pub type Result<T> = std::result::Result<T, CalibError>;
