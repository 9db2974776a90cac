//! # vservo-calib
//!
//! Camera models and geometry shared by every vservo crate: a pinhole [`Camera`] with
//! OpenCV-compatible distortion, pixel ↔ normalised conversions, projection with depth, poses as
//! `nalgebra::Isometry3<f64>` named `b_from_a`, skew matrices, the 6×6 velocity twist transform
//! (Eq. 20 of dual-arm-multicamera-ibvs) and camera files in the ROS `camera_info` YAML format.
//!
//! ```
//! use vservo_calib::{Camera, Distortion, ImagePoint};
//! use nalgebra::Point3;
//!
//! let cam = Camera::new(800.0, 800.0, 320.0, 240.0, 640, 480)?
//!     .with_distortion(Distortion { k1: -0.1, ..Distortion::NONE });
//! let proj = cam.project(&Point3::new(0.1, 0.0, 1.0)).unwrap();
//! let back = cam.normalized_from_pixel(proj.pixel).unwrap();
//! assert!((back.x_norm - 0.1).abs() < 1e-9);
//! assert!(cam.contains(&ImagePoint::new(10.0, 10.0), 0.0));
//! # Ok::<(), vservo_calib::CalibError>(())
//! ```

pub mod board;
pub mod camera;
pub mod camera_info;
pub mod error;
pub mod geometry;
#[cfg(feature = "opencv")]
pub mod opencv;
pub mod pattern;
pub mod pose;
pub mod tag_family;

pub use camera::{Camera, Distortion, Projection, MIN_DEPTH_M};
pub use camera_info::CameraInfo;
pub use error::{CalibError, Result};
pub use geometry::{ImageLine, ImagePoint, NormalizedPoint};
pub use pattern::Pattern;
pub use pose::{pose_distance, skew, twist_at_origin, twist_transform};
pub use tag_family::TagFamily;
