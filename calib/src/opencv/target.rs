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
use crate::opencv::apriltag::{TagDetector, TagFamily};
use crate::opencv::cv::{cv_err, gray_mat, image_points};
use nalgebra::Point3;
use opencv::calib3d;
use opencv::core::{Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::features2d::{Feature2D, SimpleBlobDetector, SimpleBlobDetector_Params};
use opencv::imgproc;
use std::fmt;
use std::str::FromStr;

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

/// The printed calibration pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// `cols × rows` inner corners, squares of `square_m`.
    Chessboard {
        /// Inner corners per row.
        cols: u32,
        /// Inner corners per column.
        rows: u32,
        /// Square edge, metres.
        square_m: f64,
    },
    /// Symmetric grid of dark circles, centre distance `spacing_m`.
    Circles {
        /// Circles per row.
        cols: u32,
        /// Circles per column.
        rows: u32,
        /// Centre distance, metres.
        spacing_m: f64,
    },
    /// OpenCV's asymmetric circle grid: centre `(i, j)` at `((2 i + j mod 2) s, j s)`.
    AsymmetricCircles {
        /// Circles per row.
        cols: u32,
        /// Rows.
        rows: u32,
        /// `s`, metres (half the distance of two centres in one row).
        spacing_m: f64,
    },
    /// `cols × rows` AprilTags of `family`, ids row-major from `start_id`; the black border square
    /// of tag `(c, r)` spans `[c p, c p + tag_m] × [r p, r p + tag_m]` with `p = tag_m + spacing_m`.
    AprilTagGrid {
        /// Tags per row.
        cols: u32,
        /// Rows of tags.
        rows: u32,
        /// Edge of a tag's black border square, metres.
        tag_m: f64,
        /// Gap between two tags, metres.
        spacing_m: f64,
        /// Tag family.
        family: TagFamily,
        /// Id of the top-left tag.
        start_id: u32,
    },
}

impl fmt::Display for Pattern {
    /// The text form [`Pattern::from_str`] reads.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Pattern::Chessboard {
                cols,
                rows,
                square_m,
            } => write!(f, "chessboard:{cols}x{rows}:{square_m}"),
            Pattern::Circles {
                cols,
                rows,
                spacing_m,
            } => write!(f, "circles:{cols}x{rows}:{spacing_m}"),
            Pattern::AsymmetricCircles {
                cols,
                rows,
                spacing_m,
            } => write!(f, "acircles:{cols}x{rows}:{spacing_m}"),
            Pattern::AprilTagGrid {
                cols,
                rows,
                tag_m,
                spacing_m,
                family,
                start_id,
            } => write!(
                f,
                "apriltag-grid:{cols}x{rows}:{tag_m}:{spacing_m}:{}:{start_id}",
                family.name()
            ),
        }
    }
}

impl FromStr for Pattern {
    type Err = CalibError;

    /// `chessboard:COLSxROWS:SQUARE_M`, `circles:COLSxROWS:SPACING_M`,
    /// `acircles:COLSxROWS:SPACING_M` or
    /// `apriltag-grid:COLSxROWS:TAG_M:SPACING_M[:FAMILY[:START_ID]]` (default tag36h11, 0).
    fn from_str(spec: &str) -> Result<Self> {
        let bad = |problem: &str| CalibError::InvalidPattern {
            spec: spec.to_string(),
            problem: problem.to_string(),
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let grid = |s: Option<&&str>| -> Result<(u32, u32)> {
            let s = s.ok_or_else(|| bad("missing COLSxROWS"))?;
            let (c, r) = s
                .split_once(['x', 'X'])
                .ok_or_else(|| bad("expected COLSxROWS, e.g. 9x6"))?;
            let c: u32 = c
                .parse()
                .map_err(|_| bad("COLS is not a positive integer"))?;
            let r: u32 = r
                .parse()
                .map_err(|_| bad("ROWS is not a positive integer"))?;
            if c == 0 || r == 0 {
                return Err(bad("COLS and ROWS must be positive"));
            }
            Ok((c, r))
        };
        let metres = |s: Option<&&str>, name: &str, allow_zero: bool| -> Result<f64> {
            let s = s.ok_or_else(|| bad(&format!("missing {name}")))?;
            let v: f64 = s
                .parse()
                .map_err(|_| bad(&format!("{name} `{s}` is not a number")))?;
            if !(v.is_finite() && (v > 0.0 || (allow_zero && v == 0.0))) {
                return Err(bad(&format!("{name} {v} must be positive (metres)")));
            }
            Ok(v)
        };
        let kind = parts.first().copied().unwrap_or("");
        let expect_len = |n: std::ops::RangeInclusive<usize>| {
            if n.contains(&parts.len()) {
                Ok(())
            } else {
                Err(bad(&format!(
                    "expected {} fields separated by `:`, found {}",
                    if n.start() == n.end() {
                        n.start().to_string()
                    } else {
                        format!("{} to {}", n.start(), n.end())
                    },
                    parts.len()
                )))
            }
        };
        match kind {
            "chessboard" => {
                expect_len(3..=3)?;
                let (cols, rows) = grid(parts.get(1))?;
                if cols < 2 || rows < 2 {
                    return Err(bad("a chessboard needs at least 2x2 inner corners"));
                }
                Ok(Pattern::Chessboard {
                    cols,
                    rows,
                    square_m: metres(parts.get(2), "SQUARE_M", false)?,
                })
            }
            "circles" | "acircles" => {
                expect_len(3..=3)?;
                let (cols, rows) = grid(parts.get(1))?;
                let spacing_m = metres(parts.get(2), "SPACING_M", false)?;
                Ok(if kind == "circles" {
                    Pattern::Circles {
                        cols,
                        rows,
                        spacing_m,
                    }
                } else {
                    Pattern::AsymmetricCircles {
                        cols,
                        rows,
                        spacing_m,
                    }
                })
            }
            "apriltag-grid" => {
                expect_len(4..=6)?;
                let (cols, rows) = grid(parts.get(1))?;
                let tag_m = metres(parts.get(2), "TAG_M", false)?;
                let spacing_m = metres(parts.get(3), "SPACING_M", true)?;
                let family = match parts.get(4) {
                    None => TagFamily::Tag36h11,
                    Some(name) => name.parse().map_err(|e: CalibError| bad(&e.to_string()))?,
                };
                let start_id = match parts.get(5) {
                    None => 0,
                    Some(s) => s
                        .parse()
                        .map_err(|_| bad("START_ID is not a non-negative integer"))?,
                };
                let n = u64::from(cols) * u64::from(rows) + u64::from(start_id);
                if n > u64::from(family.code_count()) {
                    return Err(bad(&format!(
                        "ids {start_id}..{n} exceed the {} codes of {}",
                        family.code_count(),
                        family.name()
                    )));
                }
                Ok(Pattern::AprilTagGrid {
                    cols,
                    rows,
                    tag_m,
                    spacing_m,
                    family,
                    start_id,
                })
            }
            _ => Err(bad(
                "unknown kind (chessboard, circles, acircles or apriltag-grid)",
            )),
        }
    }
}

impl Pattern {
    /// `(cols, rows)` of the grid.
    pub fn grid(&self) -> (u32, u32) {
        match *self {
            Pattern::Chessboard { cols, rows, .. }
            | Pattern::Circles { cols, rows, .. }
            | Pattern::AsymmetricCircles { cols, rows, .. }
            | Pattern::AprilTagGrid { cols, rows, .. } => (cols, rows),
        }
    }

    /// Number of feature points of a full view (4 per tag for a tag grid).
    pub fn point_count(&self) -> usize {
        let (c, r) = self.grid();
        let n = c as usize * r as usize;
        if matches!(self, Pattern::AprilTagGrid { .. }) {
            4 * n
        } else {
            n
        }
    }

    /// Every feature point in the target frame, metres, indexed as
    /// [`TargetDetection::point_ids`]: row-major; for a tag grid, tag `k` owns points
    /// `4k..4k+4`, the outer border corners top-left, top-right, bottom-right, bottom-left of the
    /// tag as printed.
    pub fn object_points_m(&self) -> Vec<Point3<f64>> {
        let (cols, rows) = self.grid();
        match *self {
            Pattern::Chessboard { square_m: s, .. } | Pattern::Circles { spacing_m: s, .. } => {
                crate::board::grid_points_m(cols, rows, s)
            }
            Pattern::AsymmetricCircles { spacing_m: s, .. } => {
                crate::board::asymmetric_grid_points_m(cols, rows, s)
            }
            Pattern::AprilTagGrid {
                tag_m, spacing_m, ..
            } => crate::board::tag_grid_corners_m(cols, rows, tag_m, spacing_m),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_parse_and_print() {
        for s in [
            "chessboard:9x6:0.025",
            "circles:6x6:0.034",
            "acircles:4x11:0.02",
            "apriltag-grid:4x3:0.04:0.01:tag36h11:5",
        ] {
            let p: Pattern = s.parse().unwrap();
            assert_eq!(p.to_string(), s);
        }
        let p: Pattern = "apriltag-grid:2x2:0.05:0.01".parse().unwrap();
        assert_eq!(p.point_count(), 16);
        for bad in [
            "chessboard:9x6",
            "chessboard:9:0.02",
            "chessboard:9x6:-1",
            "hexagons:3x3:0.1",
            "apriltag-grid:2x2:0.05:0.01:tag99h1",
            "apriltag-grid:100x100:0.05:0.01:tag16h5",
        ] {
            let e = bad.parse::<Pattern>().unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn object_points_follow_opencv_order() {
        let p: Pattern = "acircles:4x3:0.02".parse().unwrap();
        let o = p.object_points_m();
        assert_eq!(o.len(), 12);
        assert!((o[1].x - 0.04).abs() < 1e-12 && o[1].y == 0.0);
        assert!((o[4].x - 0.02).abs() < 1e-12 && (o[4].y - 0.02).abs() < 1e-12);
        let t: Pattern = "apriltag-grid:2x1:0.05:0.01".parse().unwrap();
        let o = t.object_points_m();
        assert!((o[4].x - 0.06).abs() < 1e-12);
        assert!((o[6].x - 0.11).abs() < 1e-12 && (o[6].y - 0.05).abs() < 1e-12);
    }
}
