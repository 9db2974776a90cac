//! Pinhole camera with OpenCV-compatible distortion.

use crate::error::{CalibError, Result};
use crate::geometry::{ImagePoint, NormalizedPoint};
use nalgebra::{Matrix3, Point3};
use serde::{Deserialize, Serialize};

/// Lens distortion with OpenCV's `plumb_bob` / 5-coefficient model `(k1, k2, p1, p2, k3)`.
///
/// A normalised undistorted point `(x, y)`, with `r² = x² + y²`, becomes
/// `x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)` and
/// `y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y` (OpenCV's `projectPoints`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Distortion {
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of r⁶.
    pub k3: f64,
}

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        *self == Self::NONE
    }

    /// The coefficients in OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Apply the distortion to an undistorted normalised point.
    #[inline]
    pub fn distort(&self, p: NormalizedPoint) -> NormalizedPoint {
        let (x, y) = (p.x_norm, p.y_norm);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        NormalizedPoint::new(xd, yd)
    }

    /// Invert [`Distortion::distort`] by Gauss-Newton iterations on the 2×2 Jacobian of the model.
    ///
    /// OpenCV's `undistortPoints` uses a fixed-point iteration that stops after a fixed count; the
    /// Newton form converges quadratically and reports failure instead of returning a wrong point:
    /// `None` when the model is not invertible there (the distortion folds over itself).
    pub fn undistort(&self, pd: NormalizedPoint) -> Option<NormalizedPoint> {
        if self.is_zero() {
            return Some(pd);
        }
        let (mut x, mut y) = (pd.x_norm, pd.y_norm);
        for _ in 0..50 {
            let d = self.distort(NormalizedPoint::new(x, y));
            let (ex, ey) = (d.x_norm - pd.x_norm, d.y_norm - pd.y_norm);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                return Some(NormalizedPoint::new(x, y));
            }
            let j = self.jacobian(x, y);
            let det = j[0] * j[3] - j[1] * j[2];
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            let dx = (j[3] * ex - j[1] * ey) / det;
            let dy = (-j[2] * ex + j[0] * ey) / det;
            x -= dx;
            y -= dy;
            if !x.is_finite() || !y.is_finite() {
                return None;
            }
        }
        let d = self.distort(NormalizedPoint::new(x, y));
        ((d.x_norm - pd.x_norm).hypot(d.y_norm - pd.y_norm) < 1e-10)
            .then_some(NormalizedPoint::new(x, y))
    }

    /// Row-major 2×2 Jacobian of the distorted point with respect to the undistorted one.
    #[inline]
    pub fn jacobian(&self, x: f64, y: f64) -> [f64; 4] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r2
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let dxdx = radial + x * dradial * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxdy = x * dradial * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dydx = y * dradial * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dydy = radial + y * dradial * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        [dxdx, dxdy, dydx, dydy]
    }
}

/// Where a 3-D point lands in a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Pixel coordinates (distorted, as the sensor sees them).
    pub pixel: ImagePoint,
    /// Undistorted normalised coordinates `(X/Z, Y/Z)`.
    pub normalized: NormalizedPoint,
    /// Depth `Z` of the point in the camera frame, metres.
    pub depth_m: f64,
}

/// A pinhole camera: intrinsics, distortion and image size.
///
/// Camera frame: x right, y down, z forward (optical axis), as OpenCV and ViSP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Focal length along u, pixels.
    pub fx_px: f64,
    /// Focal length along v, pixels.
    pub fy_px: f64,
    /// Principal point column, pixels.
    pub cx_px: f64,
    /// Principal point row, pixels.
    pub cy_px: f64,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

/// Points closer than this to the camera plane (metres) are not projected.
pub const MIN_DEPTH_M: f64 = 1e-6;

impl Camera {
    /// A distortion-free camera; fails on non-positive or non-finite parameters.
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self> {
        let cam = Camera {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            distortion: Distortion::NONE,
            width_px,
            height_px,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The same camera with a distortion model.
    pub fn with_distortion(mut self, distortion: Distortion) -> Self {
        self.distortion = distortion;
        self
    }

    /// A distortion-free camera from a horizontal field of view (degrees), centred principal point.
    pub fn from_hfov(hfov_deg: f64, width_px: u32, height_px: u32) -> Result<Self> {
        if !(hfov_deg > 0.0 && hfov_deg < 180.0) {
            return Err(CalibError::InvalidCamera {
                problem: format!("horizontal field of view {hfov_deg} deg is not in (0, 180)"),
            });
        }
        let f = 0.5 * width_px as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Self::new(
            f,
            f,
            0.5 * (width_px as f64 - 1.0),
            0.5 * (height_px as f64 - 1.0),
            width_px,
            height_px,
        )
    }

    /// Check that the parameters can describe a camera.
    pub fn validate(&self) -> Result<()> {
        let bad = |p: String| Err(CalibError::InvalidCamera { problem: p });
        if !(self.fx_px.is_finite()
            && self.fx_px > 0.0
            && self.fy_px.is_finite()
            && self.fy_px > 0.0)
        {
            return bad(format!(
                "focal lengths fx={} fy={} must be positive and finite",
                self.fx_px, self.fy_px
            ));
        }
        if !(self.cx_px.is_finite() && self.cy_px.is_finite()) {
            return bad("principal point is not finite".into());
        }
        if self.width_px == 0 || self.height_px == 0 {
            return bad(format!(
                "image size {}x{} is empty",
                self.width_px, self.height_px
            ));
        }
        if !self.distortion.to_array().iter().all(|c| c.is_finite()) {
            return bad("distortion coefficients are not finite".into());
        }
        Ok(())
    }

    /// The intrinsic matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0,
        )
    }

    /// Pixel of an undistorted normalised point (distortion applied, then K).
    pub fn pixel_from_normalized(&self, p: NormalizedPoint) -> ImagePoint {
        let d = self.distortion.distort(p);
        ImagePoint::new(
            self.fx_px * d.x_norm + self.cx_px,
            self.fy_px * d.y_norm + self.cy_px,
        )
    }

    /// Undistorted normalised point of a pixel (K⁻¹, then iterative undistortion);
    /// `None` where the distortion model cannot be inverted.
    pub fn normalized_from_pixel(&self, p: ImagePoint) -> Option<NormalizedPoint> {
        let xd = (p.u_px - self.cx_px) / self.fx_px;
        let yd = (p.v_px - self.cy_px) / self.fy_px;
        self.distortion.undistort(NormalizedPoint::new(xd, yd))
    }

    /// Project a point given in the camera frame (metres). `None` when it is behind the camera
    /// (depth below [`MIN_DEPTH_M`]) or not finite. The point may fall outside the image: check
    /// with [`Camera::contains`].
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Projection> {
        if !(p_cam.coords.iter().all(|c| c.is_finite()) && p_cam.z > MIN_DEPTH_M) {
            return None;
        }
        let n = NormalizedPoint::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some(Projection {
            pixel: self.pixel_from_normalized(n),
            normalized: n,
            depth_m: p_cam.z,
        })
    }

    /// The 3-D point at a given depth along the ray of a pixel, in the camera frame.
    pub fn backproject(&self, p: ImagePoint, depth_m: f64) -> Option<Point3<f64>> {
        let n = self.normalized_from_pixel(p)?;
        Some(Point3::new(n.x_norm * depth_m, n.y_norm * depth_m, depth_m))
    }

    /// True when a pixel lies inside the image, with a margin in pixels.
    pub fn contains(&self, p: &ImagePoint, margin_px: f64) -> bool {
        p.is_finite()
            && p.u_px >= -0.5 + margin_px
            && p.v_px >= -0.5 + margin_px
            && p.u_px <= self.width_px as f64 - 0.5 - margin_px
            && p.v_px <= self.height_px as f64 - 0.5 - margin_px
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cam() -> Camera {
        Camera::new(800.0, 790.0, 320.5, 241.0, 640, 480).unwrap()
    }

    #[test]
    fn projection_matches_pinhole() {
        let c = cam();
        let p = c.project(&Point3::new(0.1, -0.05, 2.0)).unwrap();
        assert!((p.pixel.u_px - (800.0 * 0.05 + 320.5)).abs() < 1e-12);
        assert!((p.pixel.v_px - (790.0 * -0.025 + 241.0)).abs() < 1e-12);
        assert_eq!(p.depth_m, 2.0);
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(c.project(&Point3::new(f64::NAN, 0.0, 1.0)).is_none());
    }

    #[test]
    fn invalid_cameras_are_rejected() {
        assert!(Camera::new(0.0, 1.0, 0.0, 0.0, 10, 10).is_err());
        assert!(Camera::new(1.0, 1.0, f64::NAN, 0.0, 10, 10).is_err());
        assert!(Camera::new(1.0, 1.0, 0.0, 0.0, 0, 10).is_err());
        assert!(Camera::from_hfov(190.0, 10, 10).is_err());
    }

    /// Distortion values against numbers computed by hand from OpenCV's documented model.
    #[test]
    fn distortion_known_value() {
        let d = Distortion {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.01,
        };
        let (x, y) = (0.3f64, -0.2f64);
        let r2: f64 = 0.13;
        let radial = 1.0 - 0.2 * r2 + 0.05 * r2 * r2 + 0.01 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * 0.001 * x * y - 0.002 * (r2 + 2.0 * x * x);
        let yd = y * radial + 0.001 * (r2 + 2.0 * y * y) + 2.0 * -0.002 * x * y;
        let got = d.distort(NormalizedPoint::new(x, y));
        assert!((got.x_norm - xd).abs() < 1e-15 && (got.y_norm - yd).abs() < 1e-15);
    }

    proptest! {
        /// pixel -> normalised -> pixel round trip with distortion, over the whole image.
        #[test]
        fn pixel_normalized_round_trip(u in 0.0f64..640.0, v in 0.0f64..480.0,
            k1 in -0.3f64..0.3, k2 in -0.1f64..0.1, p1 in -0.002f64..0.002, p2 in -0.002f64..0.002, k3 in -0.02f64..0.02)
        {
            let c = cam().with_distortion(Distortion { k1, k2, p1, p2, k3 });
            let px = ImagePoint::new(u, v);
            if let Some(n) = c.normalized_from_pixel(px) {
                let back = c.pixel_from_normalized(n);
                prop_assert!(back.distance_px(&px) < 1e-8, "{px:?} -> {n:?} -> {back:?}");
            } else {
                // Only strong barrel distortion at the image corner may fail to invert.
                prop_assert!(k1 < -0.1);
            }
        }

        /// normalised -> pixel -> normalised round trip.
        #[test]
        fn normalized_pixel_round_trip(x in -0.4f64..0.4, y in -0.3f64..0.3,
            k1 in -0.2f64..0.2, k2 in -0.05f64..0.05, p1 in -0.002f64..0.002, p2 in -0.002f64..0.002)
        {
            let c = cam().with_distortion(Distortion { k1, k2, p1, p2, k3: 0.0 });
            let n = NormalizedPoint::new(x, y);
            let back = c.normalized_from_pixel(c.pixel_from_normalized(n)).unwrap();
            prop_assert!((back.x_norm - x).abs() < 1e-10 && (back.y_norm - y).abs() < 1e-10);
        }

        /// The analytic distortion Jacobian against central differences.
        #[test]
        fn distortion_jacobian_fd(x in -0.5f64..0.5, y in -0.5f64..0.5,
            k1 in -0.3f64..0.3, k2 in -0.1f64..0.1, p1 in -0.01f64..0.01, p2 in -0.01f64..0.01, k3 in -0.05f64..0.05)
        {
            let d = Distortion { k1, k2, p1, p2, k3 };
            let j = d.jacobian(x, y);
            let h = 1e-6;
            let fx = |dx: f64, dy: f64| d.distort(NormalizedPoint::new(x + dx, y + dy));
            let (a, b) = (fx(h, 0.0), fx(-h, 0.0));
            let (c, e) = (fx(0.0, h), fx(0.0, -h));
            let fd = [(a.x_norm - b.x_norm) / (2.0 * h), (c.x_norm - e.x_norm) / (2.0 * h),
                      (a.y_norm - b.y_norm) / (2.0 * h), (c.y_norm - e.y_norm) / (2.0 * h)];
            for k in 0..4 { prop_assert!((fd[k] - j[k]).abs() < 1e-6); }
        }
    }
}
