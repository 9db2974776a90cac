//! Point layouts of planar calibration boards in the board frame (z = 0, metres): the one place
//! where [`crate::Pattern`], and through it the detector side (`opencv::TargetDetector`) and the
//! renderer side (`vservo_datasets::targets`), get their feature points from, so the two cannot
//! disagree.

use nalgebra::Point3;

/// A `cols x rows` grid with pitch `pitch_m`, row-major from the origin: chessboard inner
/// corners and symmetric circle-grid centres.
pub fn grid_points_m(cols: u32, rows: u32, pitch_m: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(cols as usize * rows as usize);
    for j in 0..rows {
        for i in 0..cols {
            out.push(Point3::new(i as f64 * pitch_m, j as f64 * pitch_m, 0.0));
        }
    }
    out
}

/// An asymmetric circle grid as OpenCV lays it out: `cols` circles per row at pitch
/// `2 spacing_m`, odd rows shifted by `spacing_m`, rows `spacing_m` apart; row-major.
pub fn asymmetric_grid_points_m(cols: u32, rows: u32, spacing_m: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(cols as usize * rows as usize);
    for j in 0..rows {
        for i in 0..cols {
            out.push(Point3::new(
                (2 * i + j % 2) as f64 * spacing_m,
                j as f64 * spacing_m,
                0.0,
            ));
        }
    }
    out
}

/// A grid of `cols x rows` square tags of side `tag_m` with gaps `spacing_m`: for each tag,
/// row-major, its 4 outer border corners top-left, top-right, bottom-right, bottom-left (tag `k`
/// owns points `4k..4k+4`).
pub fn tag_grid_corners_m(cols: u32, rows: u32, tag_m: f64, spacing_m: f64) -> Vec<Point3<f64>> {
    let p = tag_m + spacing_m;
    let mut out = Vec::with_capacity(4 * cols as usize * rows as usize);
    for r in 0..rows {
        for c in 0..cols {
            let (x, y) = (c as f64 * p, r as f64 * p);
            out.push(Point3::new(x, y, 0.0));
            out.push(Point3::new(x + tag_m, y, 0.0));
            out.push(Point3::new(x + tag_m, y + tag_m, 0.0));
            out.push(Point3::new(x, y + tag_m, 0.0));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_the_expected_points() {
        let close = |a: Point3<f64>, b: [f64; 3]| (a - Point3::from(b)).norm() < 1e-12;
        let g = grid_points_m(3, 2, 0.02);
        assert_eq!(g.len(), 6);
        assert!(close(g[4], [0.02, 0.02, 0.0]), "{}", g[4]);
        let a = asymmetric_grid_points_m(2, 3, 0.01);
        // Row 1 is shifted by one spacing; pitch within a row is two spacings.
        assert!(close(a[2], [0.01, 0.01, 0.0]), "{}", a[2]);
        assert!(close(a[3], [0.03, 0.01, 0.0]), "{}", a[3]);
        let t = tag_grid_corners_m(2, 1, 0.05, 0.01);
        assert_eq!(t.len(), 8);
        assert!(close(t[4], [0.06, 0.0, 0.0]), "{}", t[4]);
        assert!(close(t[6], [0.11, 0.05, 0.0]), "{}", t[6]);
    }
}
