//! Vanishing point of two image lines (homogeneous intersection) and its conditioning.

use serde::{Deserialize, Serialize};
use vservo_calib::ImagePoint;

use super::pixel_line::{cross3, PixelLine};

/// A finite vanishing point farther than this from the pixel origin is reported at infinity.
pub const VANISHING_MAX_DISTANCE_PX: f64 = 1e9;

/// The intersection of two image lines, e.g. the projections of two parallel 3-D lines (the
/// rod edges of section IV-A of uncalibrated-peg-in-hole: their vanishing point `y_v` is the
/// projection of the direction `[r_3ᵀ, 0]ᵀ`).
///
/// `homogeneous = l1 × l2` with both lines in canonical form ([`PixelLine`]); its third
/// coordinate is `sin` of the angle between the lines, so `1 / |sin|` measures how
/// ill-conditioned the point is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VanishingPoint {
    /// `l1 × l2`, scaled to unit norm (sign as computed: third coordinate `>= 0`).
    pub homogeneous: [f64; 3],
    /// The finite point, pixels; `None` when at infinity.
    pub point: Option<ImagePoint>,
    /// True when the lines are parallel in the image (to working precision) or the point is
    /// farther than [`VANISHING_MAX_DISTANCE_PX`] from the origin: only the direction is known.
    pub at_infinity: bool,
    /// Unit direction of the point at infinity, or of the two lines (mean of their directions,
    /// oriented alike), pixels.
    pub direction: [f64; 2],
    /// Angle between the two lines, radians in `[0, π/2]`.
    pub angle_between_rad: f64,
    /// Displacement of the point per pixel of normal displacement of one line
    /// (`1 / sin(angle)`), px/px; `f64::MAX` when at infinity.
    pub sensitivity: f64,
}

/// The vanishing point of two lines; never NaN (near-parallel lines give a flagged point at
/// infinity).
pub fn vanishing_point(l1: &PixelLine, l2: &PixelLine) -> VanishingPoint {
    let mut h = cross3(l1.homogeneous(), l2.homogeneous());
    if h[2] < 0.0 {
        h = [-h[0], -h[1], -h[2]];
    }
    let n = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
    let angle = l1.angle_to_rad(l2);
    let mut d1 = l1.direction();
    let d2 = l2.direction();
    if d1[0] * d2[0] + d1[1] * d2[1] < 0.0 {
        d1 = [-d1[0], -d1[1]];
    }
    let (mu, mv) = (d1[0] + d2[0], d1[1] + d2[1]);
    let m = mu.hypot(mv).max(1e-300);
    let mean_dir = [mu / m, mv / m];
    let unit = if n > 0.0 && n.is_finite() {
        [h[0] / n, h[1] / n, h[2] / n]
    } else {
        // The same line twice: no intersection at all; report the direction at infinity.
        [mean_dir[0], mean_dir[1], 0.0]
    };
    let finite = unit[2] > 0.0 && {
        let (u, v) = (unit[0] / unit[2], unit[1] / unit[2]);
        u.is_finite() && v.is_finite() && u.hypot(v) <= VANISHING_MAX_DISTANCE_PX
    };
    let point = finite.then(|| ImagePoint::new(unit[0] / unit[2], unit[1] / unit[2]));
    let direction = if finite {
        mean_dir
    } else {
        let d = unit[0].hypot(unit[1]);
        if d > 0.0 {
            [unit[0] / d, unit[1] / d]
        } else {
            mean_dir
        }
    };
    let s = angle.sin();
    VanishingPoint {
        homogeneous: unit,
        point,
        at_infinity: !finite,
        direction,
        angle_between_rad: angle,
        sensitivity: if finite && s > 0.0 { 1.0 / s } else { f64::MAX },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_lines_meet_at_their_intersection() {
        let p = ImagePoint::new(300.0, -5000.0);
        let l1 = PixelLine::through_points(&p, &ImagePoint::new(100.0, 500.0)).unwrap();
        let l2 = PixelLine::through_points(&p, &ImagePoint::new(200.0, 500.0)).unwrap();
        let vp = vanishing_point(&l1, &l2);
        assert!(!vp.at_infinity);
        assert!(vp.point.unwrap().distance_px(&p) < 1e-6);
        assert!(vp.sensitivity > 1.0);
    }

    #[test]
    fn parallel_and_identical_lines_are_at_infinity_not_nan() {
        let l1 = PixelLine::from_polar(10.0, 0.4).unwrap();
        let l2 = PixelLine::from_polar(50.0, 0.4).unwrap();
        for (a, b) in [(l1, l2), (l1, l1)] {
            let vp = vanishing_point(&a, &b);
            assert!(vp.at_infinity && vp.point.is_none());
            assert!(vp.homogeneous.iter().all(|x| x.is_finite()));
            assert!(vp.direction.iter().all(|x| x.is_finite()));
            let d = l1.direction();
            assert!((vp.direction[0] * d[1] - vp.direction[1] * d[0]).abs() < 1e-12);
        }
        let l3 = PixelLine::from_polar(50.0, 0.4 + 1e-14).unwrap();
        let vp = vanishing_point(&l1, &l3);
        assert!(vp.at_infinity, "{vp:?}");
    }
}
