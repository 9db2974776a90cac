//! Calibration on top of OpenCV's calib3d and the AprilTag library (feature `opencv`): target
//! detection ([`target`], [`apriltag`]), intrinsic calibration ([`intrinsics`]), stereo
//! calibration ([`stereo`]) and hand-eye calibration ([`hand_eye`]). OpenCV types never appear in
//! the public API: images come in as [`GrayView`], results go out as calib types
//! ([`crate::Camera`], `nalgebra::Isometry3` poses named `b_from_a`).
//!
//! ```
//! use vservo_calib::opencv::{tag_bit_image, HandEyeMethod, Pattern, TagFamily};
//!
//! let p: Pattern = "chessboard:9x6:0.025".parse()?;
//! assert_eq!(p.point_count(), 54);
//! let tags: Pattern = "apriltag-grid:4x3:0.04:0.01:tag36h11".parse()?;
//! assert_eq!(tags.object_points_m().len(), 48);
//! let bits = tag_bit_image(TagFamily::Tag36h11, 0)?;
//! assert_eq!((bits.total_width, bits.width_at_border), (10, 8));
//! assert_eq!("daniilidis".parse::<HandEyeMethod>()?, HandEyeMethod::Daniilidis);
//! # Ok::<(), vservo_calib::CalibError>(())
//! ```

pub mod apriltag;
mod cv;
pub mod hand_eye;
pub mod intrinsics;
pub mod stereo;
pub mod target;

pub use apriltag::{tag_bit_image, TagBitImage, TagDetection, TagDetector, TagFamily};
pub use hand_eye::{
    calibrate_hand_eye, check_motions, target_pose, HandEyeCalibration, HandEyeMethod, HandEyeSetup,
};
pub use intrinsics::{
    calibrate_intrinsics, check_image_sizes, leave_one_out, view_rms_px, IntrinsicsCalibration,
    IntrinsicsOptions, ViewInput, ViewRejection, ViewResult,
};
pub use stereo::{calibrate_stereo, StereoCalibration, StereoOptions};
pub use target::{
    DetectOptions, GrayView, Pattern, TargetDetection, TargetDetector, LIBRARY_CORNER_TO_PRINTED,
};
