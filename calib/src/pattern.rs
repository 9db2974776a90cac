//! [`Pattern`]: the layout of a planar calibration board (chessboard, symmetric or asymmetric
//! circle grid, AprilTag grid) with its counts and sizes, the one description that the detector
//! (`opencv::TargetDetector`, feature `opencv`) and the renderer (`vservo_datasets::targets`)
//! share. Its feature points come from [`crate::board`].
//!
//! Target frame (as OpenCV's `calcBoardCornerPositions`): origin at the first feature point, x
//! along a row, y along a column, z = x × y; feature points row-major.

use crate::error::{CalibError, Result};
use crate::tag_family::TagFamily;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The printed calibration pattern.
///
/// Text form ([`FromStr`], [`fmt::Display`]): `chessboard:COLSxROWS:SQUARE_M`,
/// `circles:COLSxROWS:SPACING_M[:RADIUS_M]`, `acircles:COLSxROWS:SPACING_M[:RADIUS_M]` or
/// `apriltag-grid:COLSxROWS:TAG_M:SPACING_M[:FAMILY[:START_ID]]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Pattern {
    /// `cols × rows` inner corners (OpenCV's pattern size), squares of `square_m`; square
    /// `(a, b)` (the one right/below corner `(a, b)`) is black when `a + b` is even.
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
        /// Disk radius, metres (printing only: detection does not use it; the text form
        /// defaults it to [`Pattern::default_radius_m`]).
        radius_m: f64,
    },
    /// OpenCV's asymmetric circle grid: centre `(i, j)` at `((2 i + j mod 2) s, j s)`.
    AsymmetricCircles {
        /// Circles per row.
        cols: u32,
        /// Rows.
        rows: u32,
        /// `s`, metres (half the distance of two centres in one row).
        spacing_m: f64,
        /// Disk radius, metres (as for [`Pattern::Circles`]).
        radius_m: f64,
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
                radius_m,
            } => {
                write!(f, "circles:{cols}x{rows}:{spacing_m}")?;
                radius_suffix(f, *spacing_m, *radius_m)
            }
            Pattern::AsymmetricCircles {
                cols,
                rows,
                spacing_m,
                radius_m,
            } => {
                write!(f, "acircles:{cols}x{rows}:{spacing_m}")?;
                radius_suffix(f, *spacing_m, *radius_m)
            }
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

    /// `chessboard:COLSxROWS:SQUARE_M`, `circles:COLSxROWS:SPACING_M[:RADIUS_M]`,
    /// `acircles:COLSxROWS:SPACING_M[:RADIUS_M]` or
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
                expect_len(3..=4)?;
                let (cols, rows) = grid(parts.get(1))?;
                let spacing_m = metres(parts.get(2), "SPACING_M", false)?;
                let radius_m = match parts.get(3) {
                    None => Pattern::default_radius_m(spacing_m),
                    r => metres(r, "RADIUS_M", false)?,
                };
                if 2.0 * radius_m >= spacing_m {
                    return Err(bad("RADIUS_M must be less than half of SPACING_M"));
                }
                Ok(if kind == "circles" {
                    Pattern::Circles {
                        cols,
                        rows,
                        spacing_m,
                        radius_m,
                    }
                } else {
                    Pattern::AsymmetricCircles {
                        cols,
                        rows,
                        spacing_m,
                        radius_m,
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

/// Writes `:RADIUS_M` unless it is the default of the spacing (so the short text form prints
/// back as given).
fn radius_suffix(f: &mut fmt::Formatter<'_>, spacing_m: f64, radius_m: f64) -> fmt::Result {
    if radius_m.to_bits() == Pattern::default_radius_m(spacing_m).to_bits() {
        Ok(())
    } else {
        write!(f, ":{radius_m}")
    }
}

impl Pattern {
    /// The disk radius of a circle grid whose text form gives none: a quarter of the spacing.
    pub fn default_radius_m(spacing_m: f64) -> f64 {
        0.25 * spacing_m
    }

    /// Checks what the text form checks, for a pattern built in code (or read with serde): a
    /// non-empty grid, positive finite sizes (tag spacing may be zero), disks that do not touch,
    /// a chessboard of at least 2x2 corners and tag ids within the family. The error is
    /// [`CalibError::InvalidPattern`] with the pattern's text form.
    pub fn validate(&self) -> Result<()> {
        let bad = |problem: String| CalibError::InvalidPattern {
            spec: self.to_string(),
            problem,
        };
        let pos = |name: &str, v: f64, allow_zero: bool| {
            if v.is_finite() && (v > 0.0 || (allow_zero && v == 0.0)) {
                Ok(())
            } else {
                Err(bad(format!("{name} {v} must be positive (metres)")))
            }
        };
        let (cols, rows) = self.grid();
        if cols == 0 || rows == 0 {
            return Err(bad(format!("grid {cols}x{rows} is empty")));
        }
        match *self {
            Pattern::Chessboard { square_m, .. } => {
                if cols < 2 || rows < 2 {
                    return Err(bad("a chessboard needs at least 2x2 inner corners".into()));
                }
                pos("square", square_m, false)
            }
            Pattern::Circles {
                spacing_m,
                radius_m,
                ..
            }
            | Pattern::AsymmetricCircles {
                spacing_m,
                radius_m,
                ..
            } => {
                pos("spacing", spacing_m, false)?;
                pos("radius", radius_m, false)?;
                if 2.0 * radius_m >= spacing_m {
                    return Err(bad(format!(
                        "circle radius {radius_m} m overlaps the spacing {spacing_m} m"
                    )));
                }
                Ok(())
            }
            Pattern::AprilTagGrid {
                tag_m,
                spacing_m,
                family,
                start_id,
                ..
            } => {
                pos("tag size", tag_m, false)?;
                pos("tag spacing", spacing_m, true)?;
                let n = u64::from(cols) * u64::from(rows) + u64::from(start_id);
                if n > u64::from(family.code_count()) {
                    return Err(bad(format!(
                        "ids {start_id}..{n} exceed the {} codes of {}",
                        family.code_count(),
                        family.name()
                    )));
                }
                Ok(())
            }
        }
    }

    /// The centre of the feature points ([`Pattern::object_points_m`]), target frame, metres.
    pub fn centre_m(&self) -> Point3<f64> {
        let pts = self.object_points_m();
        let n = pts.len().max(1) as f64;
        let s = pts
            .iter()
            .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords);
        Point3::from(s / n)
    }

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

    /// Every feature point in the target frame, metres, indexed as the detector's
    /// `TargetDetection::point_ids`: row-major; for a tag grid, tag `k` owns points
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
        // The radius of a circle grid: a quarter of the spacing unless given, printed when given.
        let c: Pattern = "circles:7x5:0.03:0.008".parse().unwrap();
        assert!(matches!(c, Pattern::Circles { radius_m, .. } if radius_m == 0.008));
        assert_eq!(c.to_string(), "circles:7x5:0.03:0.008");
        let d: Pattern = "acircles:4x9:0.02".parse().unwrap();
        assert!(matches!(d, Pattern::AsymmetricCircles { radius_m, .. } if radius_m == 0.005));
        for ok in [p, c, d] {
            ok.validate().unwrap();
        }
        let touching = Pattern::Circles {
            cols: 3,
            rows: 3,
            spacing_m: 0.02,
            radius_m: 0.01,
        };
        assert!(touching.validate().is_err());
        for bad in [
            "chessboard:9x6",
            "chessboard:9:0.02",
            "chessboard:9x6:-1",
            "hexagons:3x3:0.1",
            "apriltag-grid:2x2:0.05:0.01:tag99h1",
            "apriltag-grid:100x100:0.05:0.01:tag16h5",
            "circles:3x3:0.02:0.01",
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
