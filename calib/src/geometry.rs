//! Image-plane geometry: points and lines, in pixels or on the normalised image plane.

use serde::{Deserialize, Serialize};

/// A point in pixel coordinates (u to the right, v down, origin at the centre of the top-left pixel).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ImagePoint {
    /// Column coordinate in pixels.
    pub u_px: f64,
    /// Row coordinate in pixels.
    pub v_px: f64,
}

impl ImagePoint {
    /// A point from its pixel coordinates.
    pub const fn new(u_px: f64, v_px: f64) -> Self {
        Self { u_px, v_px }
    }
    /// Euclidean distance to another point, in pixels.
    pub fn distance_px(&self, other: &ImagePoint) -> f64 {
        (self.u_px - other.u_px).hypot(self.v_px - other.v_px)
    }
    /// True when both coordinates are finite.
    pub fn is_finite(&self) -> bool {
        self.u_px.is_finite() && self.v_px.is_finite()
    }
}

/// A point on the normalised image plane (z = 1 in the camera frame, undistorted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct NormalizedPoint {
    /// x / z.
    pub x_norm: f64,
    /// y / z.
    pub y_norm: f64,
}

impl NormalizedPoint {
    /// A point from its normalised coordinates.
    pub const fn new(x_norm: f64, y_norm: f64) -> Self {
        Self { x_norm, y_norm }
    }
}

/// A straight image line.
///
/// It is kept in two forms at once:
/// * polar: `u cos θ + v sin θ = ρ` in pixels (`rho_px`, `theta_rad`, θ in (-π, π]), and
/// * implicit on the normalised plane: `a x + b y + c = 0` with `a² + b² = 1`.
///
/// The two forms are tied by the camera's intrinsics (without distortion: a straight line in the
/// normalised plane is straight in pixels only when distortion is zero or has been removed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageLine {
    /// Distance of the line to the pixel origin, pixels (may be negative together with θ).
    pub rho_px: f64,
    /// Angle of the line normal with the u axis, radians.
    pub theta_rad: f64,
    /// Normalised-plane coefficient of x.
    pub a_norm: f64,
    /// Normalised-plane coefficient of y.
    pub b_norm: f64,
    /// Normalised-plane constant term.
    pub c_norm: f64,
}

impl ImageLine {
    /// Build a line from its polar pixel form and the pinhole intrinsics (fx, fy, cx, cy).
    ///
    /// In pixels, `u cos θ + v sin θ - ρ = 0`; with `u = fx x + cx`, `v = fy y + cy` this becomes
    /// `fx cos θ x + fy sin θ y + (cx cos θ + cy sin θ - ρ) = 0`, then scaled to `a² + b² = 1`.
    pub fn from_polar_px(rho_px: f64, theta_rad: f64, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        let (s, c) = theta_rad.sin_cos();
        let a = fx * c;
        let b = fy * s;
        let k = cx * c + cy * s - rho_px;
        let n = a.hypot(b);
        Self {
            rho_px,
            theta_rad,
            a_norm: a / n,
            b_norm: b / n,
            c_norm: k / n,
        }
    }

    /// Signed distance of a pixel point to the line in pixels (positive on the side of the normal).
    pub fn signed_distance_px(&self, p: &ImagePoint) -> f64 {
        p.u_px * self.theta_rad.cos() + p.v_px * self.theta_rad.sin() - self.rho_px
    }
}
