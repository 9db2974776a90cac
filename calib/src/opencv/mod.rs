//! Calibration on top of OpenCV's calib3d and the AprilTag library (feature `opencv`): target
//! detection ([`target`], [`apriltag`]), intrinsic calibration ([`intrinsics`]), stereo
//! calibration ([`stereo`]) and hand-eye calibration ([`hand_eye`]). OpenCV types never appear in
//! the public API: images come in as [`GrayView`], results go out as calib types
//! ([`crate::Camera`], `nalgebra::Isometry3` poses named `b_from_a`).

pub mod apriltag;
mod cv;
pub mod intrinsics;
pub mod target;

pub use apriltag::{tag_bit_image, TagBitImage, TagDetection, TagDetector, TagFamily};
pub use intrinsics::{
    calibrate_intrinsics, check_image_sizes, leave_one_out, view_rms_px, IntrinsicsCalibration,
    IntrinsicsOptions, ViewInput, ViewRejection, ViewResult,
};
pub use target::{
    DetectOptions, GrayView, Pattern, TargetDetection, TargetDetector, LIBRARY_CORNER_TO_PRINTED,
};
