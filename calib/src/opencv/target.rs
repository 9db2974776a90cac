//! Calibration targets and their detection in grey images: chessboards (OpenCV
//! `findChessboardCorners` + `cornerSubPix`), symmetric and asymmetric circle grids
//! (`findCirclesGrid`) and grids of AprilTags (the AprilTag library).
//!
//! Target frame (as OpenCV's `calcBoardCornerPositions`): origin at the first feature point, x
//! along a row of the pattern, y along a column, z = x × y; feature points row-major. A chessboard
//! of `COLS×ROWS` has that many *inner* corners. Symmetric circle grids and chessboards whose
//! pattern looks the same turned by 180° give their points in either of the two orders (OpenCV
//! cannot tell); that is harmless for intrinsics and stereo (each view has its own pose, both
//! cameras see the same order) but not for hand-eye, where an AprilTag grid or an asymmetric grid
//! is the safe choice.

use crate::error::{CalibError, Result};
use crate::geometry::ImagePoint;
use crate::opencv::apriltag::TagDetector;
use crate::opencv::cv::{cv_err, gray_mat, image_points};
pub use crate::pattern::Pattern;
use nalgebra::Point3;
use opencv::calib3d;
use opencv::core::{Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::features2d::{Feature2D, SimpleBlobDetector, SimpleBlobDetector_Params};
use opencv::imgproc;

/// A borrowed 8-bit grey image, row-major without padding.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// `width × height` grey levels, row 0 first.
    pub pixels: &'a [u8],
}

impl<'a> GrayView<'a> {
    /// A view over `pixels`; fails when the buffer does not hold `width × height` bytes.
    pub fn new(width_px: u32, height_px: u32, pixels: &'a [u8]) -> Result<Self> {
        if width_px == 0 || height_px == 0 || pixels.len() != width_px as usize * height_px as usize
        {
            return Err(CalibError::InvalidInput {
                what: "grey image".into(),
                problem: format!("{} bytes for {width_px}x{height_px} pixels", pixels.len()),
            });
        }
        Ok(GrayView {
            width_px,
            height_px,
            pixels,
        })
    }
}

/// The feature points of a target found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetDetection {
    /// Pixels (centres at integer coordinates, as everywhere in calib).
    pub image_points: Vec<ImagePoint>,
    /// The same points in the target frame, metres.
    pub object_points_m: Vec<Point3<f64>>,
    /// Index of each point in [`Pattern::object_points_m`].
    pub point_ids: Vec<usize>,
}

/// Detection options.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DetectOptions {
    /// Half size of the `cornerSubPix` search window (pixels); 0 = choose from the corner
    /// spacing (a third of the smallest distance between two neighbouring corners, 3 to 11).
    pub subpix_half_window_px: u32,
    /// Largest accepted AprilTag bit error count.
    pub max_hamming: u32,
    /// AprilTag quad decimation (1 = full resolution).
    pub tag_decimate: f32,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            subpix_half_window_px: 0,
            max_hamming: 1,
            tag_decimate: 1.0,
        }
    }
}

/// Finds a [`Pattern`] in grey images (keeps the AprilTag detector between images).
pub struct TargetDetector {
    pattern: Pattern,
    options: DetectOptions,
    tags: Option<TagDetector>,
}

impl TargetDetector {
    /// A detector for one pattern.
    pub fn new(pattern: Pattern, options: DetectOptions) -> Result<Self> {
        let tags = match pattern {
            Pattern::AprilTagGrid { family, .. } => {
                let mut d = TagDetector::new(family)?;
                d.set_decimate(options.tag_decimate)?;
                Some(d)
            }
            _ => None,
        };
        Ok(TargetDetector {
            pattern,
            options,
            tags,
        })
    }

    /// The pattern.
    pub fn pattern(&self) -> &Pattern {
        &self.pattern
    }

    /// The pattern in one image: `None` when it is not there (for a tag grid: no tag of the
    /// grid found).
    pub fn detect(&mut self, view: &GrayView<'_>) -> Result<Option<TargetDetection>> {
        let all = self.pattern.object_points_m();
        let (cols, rows) = self.pattern.grid();
        let size = Size::new(cols as i32, rows as i32);
        let mat = gray_mat(view)?;
        let full = |pts: Vec<ImagePoint>| {
            Some(TargetDetection {
                point_ids: (0..pts.len()).collect(),
                object_points_m: all.clone(),
                image_points: pts,
            })
        };
        match self.pattern {
            Pattern::Chessboard { .. } => {
                let mut corners = Vector::<Point2f>::new();
                let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
                let found = calib3d::find_chessboard_corners(&mat, size, &mut corners, flags)
                    .map_err(cv_err("findChessboardCorners"))?;
                if !found || corners.len() != all.len() {
                    return Ok(None);
                }
                let half = if self.options.subpix_half_window_px > 0 {
                    self.options.subpix_half_window_px as i32
                } else {
                    let pts = image_points(&corners);
                    (min_neighbour_distance(&pts, cols as usize) / 3.0).clamp(3.0, 11.0) as i32
                };
                let criteria = TermCriteria::new(
                    TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
                    100,
                    1e-4,
                )
                .map_err(cv_err("TermCriteria"))?;
                imgproc::corner_sub_pix(
                    &mat,
                    &mut corners,
                    Size::new(half, half),
                    Size::new(-1, -1),
                    criteria,
                )
                .map_err(cv_err("cornerSubPix"))?;
                Ok(full(image_points(&corners)))
            }
            Pattern::Circles { .. } | Pattern::AsymmetricCircles { .. } => {
                let mut params =
                    SimpleBlobDetector_Params::default().map_err(cv_err("SimpleBlobDetector"))?;
                params.max_area = (view.width_px as f32 * view.height_px as f32) / 16.0;
                params.min_area = 10.0;
                let blobs: opencv::core::Ptr<Feature2D> = SimpleBlobDetector::create(params)
                    .map_err(cv_err("SimpleBlobDetector"))?
                    .into();
                let flags = if matches!(self.pattern, Pattern::Circles { .. }) {
                    calib3d::CALIB_CB_SYMMETRIC_GRID
                } else {
                    calib3d::CALIB_CB_ASYMMETRIC_GRID
                };
                let mut centres = Vector::<Point2f>::new();
                let found =
                    calib3d::find_circles_grid_1(&mat, size, &mut centres, flags, Some(&blobs))
                        .map_err(cv_err("findCirclesGrid"))?;
                if !found || centres.len() != all.len() {
                    return Ok(None);
                }
                Ok(full(image_points(&centres)))
            }
            Pattern::AprilTagGrid { start_id, .. } => {
                let Some(det) = self.tags.as_mut() else {
                    return Ok(None);
                };
                let n_tags = cols * rows;
                let mut tags = det.detect(view)?;
                tags.retain(|t| {
                    t.id >= start_id
                        && t.id - start_id < n_tags
                        && t.hamming <= self.options.max_hamming
                });
                // One detection per id (the strongest).
                tags.sort_by(|a, b| {
                    a.id.cmp(&b.id)
                        .then(b.decision_margin.total_cmp(&a.decision_margin))
                });
                tags.dedup_by_key(|t| t.id);
                if tags.is_empty() {
                    return Ok(None);
                }
                let mut out = TargetDetection {
                    image_points: Vec::new(),
                    object_points_m: Vec::new(),
                    point_ids: Vec::new(),
                };
                for t in &tags {
                    let k = (t.id - start_id) as usize;
                    for (lib, printed) in LIBRARY_CORNER_TO_PRINTED.iter().enumerate() {
                        let id = 4 * k + printed;
                        out.image_points.push(t.corners[lib]);
                        out.object_points_m.push(all[id]);
                        out.point_ids.push(id);
                    }
                }
                Ok(Some(out))
            }
        }
    }
}

/// The AprilTag library returns the corners of a tag counter-clockwise in the image starting at
/// the bottom-left of the printed tag: bottom-left, bottom-right, top-right, top-left. Entry `i`
/// is the printed corner (0 top-left, 1 top-right, 2 bottom-right, 3 bottom-left) of library
/// corner `i` (checked in `tests/calib_targets.rs` on rendered tags).
pub const LIBRARY_CORNER_TO_PRINTED: [usize; 4] = [3, 2, 1, 0];

/// Smallest distance between two neighbours of a row-major grid of points.
fn min_neighbour_distance(pts: &[ImagePoint], cols: usize) -> f64 {
    let mut best = f64::INFINITY;
    for (i, p) in pts.iter().enumerate() {
        if (i + 1) % cols != 0 {
            if let Some(q) = pts.get(i + 1) {
                best = best.min(p.distance_px(q));
            }
        }
        if let Some(q) = pts.get(i + cols) {
            best = best.min(p.distance_px(q));
        }
    }
    if best.is_finite() {
        best
    } else {
        15.0
    }
}
