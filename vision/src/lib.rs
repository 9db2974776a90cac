//! # vservo-vision
//!
//! Feature extraction and tracking from images.

pub mod frame;

pub use frame::{Frame, FrameImage};
