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
}

/// Result alias of the calib crate.
pub type Result<T> = std::result::Result<T, CalibError>;
