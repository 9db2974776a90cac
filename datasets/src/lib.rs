//! # vservo-datasets
//!
//! Frame sources for vservo: a deterministic software renderer of analytic scenes (with exact
//! lens distortion, anti-aliasing, ground truth of the markers), numbered image sequences, and
//! helpers to build marker plates for end effectors.
//!
//! ```
//! use vservo_datasets::{marker_plate, render, FramePoses, RenderOptions, Scene};
//! use vservo_calib::Camera;
//! use nalgebra::{Isometry3, Vector3};
//!
//! let mut scene = Scene::default();
//! scene.primitives = marker_plate("tool", "m", 0.03, 0.008, [255, 0, 0]);
//! let mut poses = FramePoses::new();
//! // The tool 0.5 m in front of the camera, facing it (its +z towards the camera).
//! poses.insert("tool".into(), Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(std::f64::consts::PI, 0.0, 0.0)));
//! let camera = Camera::from_hfov(60.0, 160, 120)?;
//! let out = render(&scene, &poses, &camera, &Isometry3::identity(), &RenderOptions::default())?;
//! assert_eq!(out.image.dimensions(), (160, 120));
//! assert_eq!(out.markers.len(), 4);
//! assert!(out.markers.iter().all(|m| m.in_image && m.visible_fraction > 0.95));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

// `!(x > y)` is used on purpose: it is also true when x is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod capsule;
pub mod error;
pub mod image_sequence;
pub mod intersect;
pub mod live;
pub mod marker_truth;
pub mod markers;
pub mod mcap;
mod noise;
pub mod objects;
pub mod peg_in_hole;
mod post;
mod ray_table;
pub mod render;
mod render_fast;
pub mod rod;
pub mod scene;
pub mod source;
pub mod targets;

pub use error::{DatasetsError, Result};
pub use image_sequence::{read_image, ImageSequence};
pub use intersect::{intersect, Hit};
pub use marker_truth::{projected_circle_centre_norm, MarkerTruth};
pub use markers::{marker_layout_m, marker_plate, MARKER_LIFT_M, PLATE_RGB, PLATE_THICKNESS_M};
pub use objects::{centerline_truth, CenterlineTruth, HeldObject};
pub use ray_table::RAY_TABLE_CACHE_SIZE;
pub use render::{
    render, render_reference, render_with_threads, set_render_threads_of_this_thread,
    RenderOptions, Rendered, MAX_SUPERSAMPLE,
};
pub use rod::{
    cam_from_rod_edge_on, rod_cam_from_world, rod_camera, rod_scene, rod_sequence_pose, rod_truth,
    RodTruth, ROD_CAMERA_TILT_DEG, ROD_DIAMETER_M, ROD_FRAME, ROD_LENGTH_M,
};
pub use scene::{FramePoses, Material, Primitive, Scene, Shape, WORLD_FRAME};
pub use source::FrameSource;
pub use targets::{
    calibration_poses, project_features, render_target, PrintedSheet, TargetRenderOptions,
    TargetRenderer,
};
