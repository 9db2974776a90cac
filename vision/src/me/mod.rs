//! Moving-edge (ME) tracking of straight edges, in the spirit of ViSP's `vpMe` / `vpMeLine`
//! (section V of uncalibrated-peg-in-hole: "Moving line tracker from ViSP is utilized to
//! reduce the time spent on image processing"), and the features built on it: the vanishing
//! point of two lines (Eq. 8) and the rod features of Fig. 5 (two edges, the end face, the
//! contour points `y_p1`, `y_p2` of Eq. 9).
//!
//! Conventions: pixel coordinates with pixel centres at integer positions (u right, v down);
//! lines in the canonical implicit form `a u + b v + c = 0`, `a² + b² = 1`, `a >= 0`
//! ([`PixelLine`]); mask responses in grey levels (mean on the `+normal` side minus mean on the
//! other side). Pure Rust on the image buffer (a site touches a few hundred pixels); OpenCV
//! (Canny + Hough, in the crate's `cv_edges` adapter) only for the automatic initialisation and
//! the benchmark baseline.

// `!(x > y)` is used on purpose: it is also true when x is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod fit;
pub mod init;
pub mod line_tracker;
pub mod params;
pub mod pixel_line;
pub mod rod;
pub mod site;
pub mod vanishing;

pub use init::{detect_rod_edges, hough_lines, naive_full_frame_lines, HoughInitParams};
pub use line_tracker::{HalfPlane, MeLine, MeLineTracker};
pub use params::MeParams;
pub use pixel_line::PixelLine;
pub use rod::{rod_geometry, RodFeatures, RodParams, RodTracker};
pub use site::{EdgeMasks, MeSite, ME_MASK_COUNT};
pub use vanishing::{vanishing_point, VanishingPoint, VANISHING_MAX_DISTANCE_PX};
