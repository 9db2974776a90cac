//! # vservo-vision
//!
//! Feature extraction and tracking from images: colour markers and grey dots as sub-pixel
//! [`Blob`]s ([`detect_blobs`]), tracked from frame to frame in small windows ([`BlobTracker`],
//! like ViSP's vpDot2), ordered against a known marker layout ([`order_markers`]); object
//! features (centerline, tip, terminal point) measured per frame ([`measure_object`]) or tracked
//! around the last measurement ([`ObjectTracker`], a full measurement only to (re)initialise);
//! moving-edge lines ([`MeLineTracker`]). Every per-feature result is a [`Tracked`] value:
//! found, or `Lost { reason }` — never a guess.
//!
//! Conventions: pixel centres at integer coordinates (OpenCV's); OpenCV hue in 0..=180; OpenCV
//! is used only inside the crate (segmentation and connected components) and never appears in
//! a public signature. The sub-pixel centroid is the first moment of a soft membership weight
//! in [0, 1] (the projection of each pixel's value on the local background → marker segment, the
//! background fitted to an annulus around each blob), so anti-aliased edge pixels count by
//! their coverage.
//!
//! ```
//! use image::{Rgb, RgbImage};
//! use vservo_calib::ImagePoint;
//! use vservo_vision::{detect_blobs, BlobParams, BlobTracker, Frame, FrameImage};
//!
//! // A green disc of radius 6 px centred on (40, 30) on grey.
//! let img = RgbImage::from_fn(80, 60, |x, y| {
//!     let d2 = (x as f64 - 40.0).powi(2) + (y as f64 - 30.0).powi(2);
//!     if d2 <= 36.0 { Rgb([40, 200, 60]) } else { Rgb([110, 110, 110]) }
//! });
//! let frame = Frame::new(0, "cam", FrameImage::Rgb(img));
//! let blobs = detect_blobs(&frame, &BlobParams::default())?;
//! assert_eq!(blobs.len(), 1);
//! assert!(blobs[0].centroid.distance_px(&ImagePoint::new(40.0, 30.0)) < 0.05);
//!
//! let mut tracker = BlobTracker::new(BlobParams::default())?;
//! let found = tracker.init_from_seeds(&frame, &[ImagePoint::new(41.0, 29.0)])?;
//! assert!(found[0].is_tracked());
//! assert!(tracker.track(&frame)?[0].is_tracked());
//! # Ok::<(), vservo_vision::VisionError>(())
//! ```

pub mod blob;
mod centroid;
mod cv;
mod cv_edges;
mod cv_lines;
pub mod detect;
pub mod error;
pub mod frame;
pub mod me;
pub mod measurement;
pub mod object;
pub mod object_tracker;
pub mod ordering;
pub mod tracker;

pub use blob::{BackgroundFit, Blob, BlobKind, BlobParams, PixelRect, Polarity};
pub use detect::{detect_blobs, naive_full_frame_centroids};
pub use error::{Result, VisionError};
pub use frame::{Frame, FrameImage};
pub use me::{
    detect_rod_edges, hough_lines, naive_full_frame_lines, rod_geometry, vanishing_point,
    HalfPlane, HoughInitParams, MeLine, MeLineTracker, MeParams, MeSite, PixelLine, RodFeatures,
    RodParams, RodTracker, VanishingPoint,
};
pub use measurement::{LostReason, Measurement, Tracked};
pub use object::{
    measure_object, naive_full_frame_object, NaiveObject, ObjectMeasurement, ObjectParams,
    PartialReason,
};
pub use object_tracker::{
    ObjectTrack, ObjectTrackMode, ObjectTracker, ObjectTrackerParams, ReinitReason,
};
pub use ordering::{
    detect_markers_ordered, order_markers, order_markers_with_margin, MAX_ORDERED_MARKERS,
    ORDER_MIN_MARGIN_FRACTION,
};
pub use tracker::BlobTracker;
