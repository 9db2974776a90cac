//! The error type of the datasets crate.

use std::path::PathBuf;

/// Everything that can go wrong in `vservo-datasets`.
#[derive(Debug, thiserror::Error)]
pub enum DatasetsError {
    /// A primitive is attached to a frame that the poses do not give.
    #[error("primitive `{primitive}`: frame `{frame}` is missing from the frame poses")]
    MissingFrame {
        /// The primitive that needs the frame.
        primitive: String,
        /// The frame that is missing.
        frame: String,
    },
    /// A primitive with impossible parameters (negative radius, NaN pose...).
    #[error("primitive `{primitive}`: {problem}")]
    InvalidPrimitive {
        /// The primitive.
        primitive: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A pose (camera or frame) that is not finite.
    #[error("pose `{name}` is not finite")]
    InvalidPose {
        /// Which pose.
        name: String,
    },
    /// Camera parameters that cannot be rendered.
    #[error("invalid camera: {problem}")]
    InvalidCamera {
        /// What is wrong.
        problem: String,
    },
    /// Render options out of range.
    #[error("invalid render options: {problem}")]
    InvalidOptions {
        /// What is wrong.
        problem: String,
    },
    /// An image-sequence pattern without a `%d` / `%0Nd` placeholder, or with a malformed one.
    #[error("image pattern `{pattern}`: {problem}")]
    BadPattern {
        /// The pattern as given.
        pattern: String,
        /// What is wrong with it.
        problem: String,
    },
    /// No file matches an image-sequence pattern.
    #[error("image pattern `{pattern}`: no file matches")]
    NoFilesForPattern {
        /// The pattern as given.
        pattern: String,
    },
    /// A directory could not be listed.
    #[error("directory {path}: cannot list: {reason}")]
    UnreadableDirectory {
        /// The directory.
        path: PathBuf,
        /// The I/O error, as text.
        reason: String,
    },
    /// An image file could not be read or decoded.
    #[error("image {path}: cannot read: {reason}")]
    UnreadableImage {
        /// The file.
        path: PathBuf,
        /// Why (I/O or decoder error, as text).
        reason: String,
    },
    /// An MCAP recording that cannot be read or written (bad magic, damaged record, unknown
    /// schema, image that does not fit its declared size...).
    #[error("mcap {path}: {problem}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What is wrong, with where it was found.
        problem: String,
    },
    /// A live camera that cannot be found, opened, configured or read (discovery, pixel format,
    /// timeout, disconnection...).
    #[error("camera {camera}: {problem}")]
    Live {
        /// The camera (id, spec or backend).
        camera: String,
        /// What went wrong.
        problem: String,
    },
}

/// Result alias of the datasets crate.
pub type Result<T> = std::result::Result<T, DatasetsError>;
