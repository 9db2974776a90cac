//! A straight image line in pixel coordinates, in a canonical implicit form.

use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImageLine, ImagePoint};

/// A straight line `a u + b v + c = 0` in pixel coordinates, canonical: `a² + b² = 1` and
/// `a >= 0` (with `b > 0` when `a = 0`), so two descriptions of the same line compare equal
/// whatever angle convention produced them.
///
/// Polar form used here ([`PixelLine::to_polar`]): `u cos θ + v sin θ = ρ` with `θ = atan2(b, a)`
/// in `(-π/2, π/2]` and `ρ = -c` (pixels, either sign). This is the polar form of
/// [`ImageLine`] (calib), restricted to that θ range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelLine {
    /// Coefficient of u (`>= 0`).
    pub a: f64,
    /// Coefficient of v.
    pub b: f64,
    /// Constant term, pixels.
    pub c: f64,
}

impl PixelLine {
    /// The canonical line of `a u + b v + c = 0`; `None` when not finite or `(a, b) = 0`.
    pub fn from_coefficients(a: f64, b: f64, c: f64) -> Option<Self> {
        let n = a.hypot(b);
        if !(n.is_finite() && c.is_finite()) || n < 1e-300 {
            return None;
        }
        let (mut a, mut b, mut c) = (a / n, b / n, c / n);
        if a < 0.0 || (a == 0.0 && b < 0.0) {
            a = -a;
            b = -b;
            c = -c;
        }
        // `-0.0` would make equal lines compare unequal in serialised form.
        Some(PixelLine {
            a: a + 0.0,
            b: b + 0.0,
            c: c + 0.0,
        })
    }

    /// The line through two points; `None` when they are closer than 1e-9 px or not finite.
    pub fn through_points(p1: &ImagePoint, p2: &ImagePoint) -> Option<Self> {
        if !(p1.is_finite() && p2.is_finite()) || p1.distance_px(p2) < 1e-9 {
            return None;
        }
        let (du, dv) = (p2.u_px - p1.u_px, p2.v_px - p1.v_px);
        // Normal (dv, -du).
        Self::from_coefficients(dv, -du, -(dv * p1.u_px - du * p1.v_px))
    }

    /// The line `u cos θ + v sin θ = ρ` (any θ); `None` when not finite.
    pub fn from_polar(rho_px: f64, theta_rad: f64) -> Option<Self> {
        let (s, c) = theta_rad.sin_cos();
        Self::from_coefficients(c, s, -rho_px)
    }

    /// `(ρ, θ)` with `θ = atan2(b, a)` in `(-π/2, π/2]`, `ρ = -c` (see the type docs).
    pub fn to_polar(&self) -> (f64, f64) {
        (-self.c, self.b.atan2(self.a))
    }

    /// The calib [`ImageLine`] of this line for `camera`'s pinhole intrinsics (distortion is
    /// not applied: the line is taken as straight in pixels).
    pub fn to_image_line(&self, camera: &Camera) -> ImageLine {
        let (rho, theta) = self.to_polar();
        ImageLine::from_polar_px(
            rho,
            theta,
            camera.fx_px,
            camera.fy_px,
            camera.cx_px,
            camera.cy_px,
        )
    }

    /// The line of the polar pixel form of a calib [`ImageLine`].
    pub fn from_image_line(line: &ImageLine) -> Option<Self> {
        Self::from_polar(line.rho_px, line.theta_rad)
    }

    /// `[a, b, c]`: homogeneous coordinates of the line.
    pub fn homogeneous(&self) -> [f64; 3] {
        [self.a, self.b, self.c]
    }

    /// Unit normal `(a, b)`.
    pub fn normal(&self) -> [f64; 2] {
        [self.a, self.b]
    }

    /// Unit direction `(-b, a)` (the normal turned by +90°).
    pub fn direction(&self) -> [f64; 2] {
        [-self.b, self.a]
    }

    /// Signed distance of `p` to the line, pixels (positive on the side of the normal).
    pub fn signed_distance_px(&self, p: &ImagePoint) -> f64 {
        self.a * p.u_px + self.b * p.v_px + self.c
    }

    /// Orthogonal projection of `p` on the line.
    pub fn project(&self, p: &ImagePoint) -> ImagePoint {
        let d = self.signed_distance_px(p);
        ImagePoint::new(p.u_px - d * self.a, p.v_px - d * self.b)
    }

    /// Coordinate of `p` along the line direction (arc length from the foot of the origin).
    pub fn abscissa_px(&self, p: &ImagePoint) -> f64 {
        let [du, dv] = self.direction();
        du * p.u_px + dv * p.v_px
    }

    /// The point of the line at abscissa `s` (inverse of [`PixelLine::abscissa_px`]).
    pub fn point_at(&self, s: f64) -> ImagePoint {
        let [du, dv] = self.direction();
        ImagePoint::new(-self.c * self.a + s * du, -self.c * self.b + s * dv)
    }

    /// The line one step further along the motion from `previous` to `self`: constant velocity
    /// of the normal angle and of the distance to the origin (`θ₂ = 2θ₁ − θ₀`, `ρ₂ = 2ρ₁ − ρ₀`,
    /// with `previous`'s normal turned to within 90° of this line's first, so the motion is the
    /// smaller of the two descriptions of it). `None` when not finite.
    pub fn extrapolated_from(&self, previous: &PixelLine) -> Option<PixelLine> {
        let (rho1, theta1) = self.to_polar();
        let (mut rho0, mut n0) = (-previous.c, [previous.a, previous.b]);
        if n0[0] * self.a + n0[1] * self.b < 0.0 {
            (rho0, n0) = (-rho0, [-n0[0], -n0[1]]);
        }
        let dtheta = (n0[0] * self.b - n0[1] * self.a).atan2(n0[0] * self.a + n0[1] * self.b);
        PixelLine::from_polar(2.0 * rho1 - rho0, theta1 + dtheta)
    }

    /// Angle between the two lines, radians in `[0, π/2]`.
    pub fn angle_to_rad(&self, other: &PixelLine) -> f64 {
        let cross = (self.a * other.b - self.b * other.a).abs();
        let dot = (self.a * other.a + self.b * other.b).abs();
        cross.atan2(dot)
    }

    /// Intersection with another line as a finite point; `None` when the lines are parallel
    /// or the point is farther than `1e12` px.
    pub fn intersection(&self, other: &PixelLine) -> Option<ImagePoint> {
        let h = cross3(self.homogeneous(), other.homogeneous());
        let p = ImagePoint::new(h[0] / h[2], h[1] / h[2]);
        (p.is_finite() && p.u_px.abs() < 1e12 && p.v_px.abs() < 1e12).then_some(p)
    }

    /// The part of the line inside `[margin, width - 1 - margin] × [margin, height - 1 - margin]`
    /// as its two end points (ordered by abscissa), or `None` when it misses that rectangle.
    pub fn clip_to_image(
        &self,
        width_px: u32,
        height_px: u32,
        margin_px: f64,
    ) -> Option<(ImagePoint, ImagePoint)> {
        let (u0, v0) = (margin_px, margin_px);
        let (u1, v1) = (
            f64::from(width_px) - 1.0 - margin_px,
            f64::from(height_px) - 1.0 - margin_px,
        );
        if !(u1 > u0 && v1 > v0) {
            return None;
        }
        // Liang-Barsky on the parametric form p(s) = point_at(s).
        let p0 = self.point_at(0.0);
        let [du, dv] = self.direction();
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (p, d, min, max) in [(p0.u_px, du, u0, u1), (p0.v_px, dv, v0, v1)] {
            if d.abs() < 1e-15 {
                if p < min || p > max {
                    return None;
                }
            } else {
                let (t1, t2) = ((min - p) / d, (max - p) / d);
                lo = lo.max(t1.min(t2));
                hi = hi.min(t1.max(t2));
            }
        }
        (hi > lo).then(|| (self.point_at(lo), self.point_at(hi)))
    }
}

/// Cross product of two 3-vectors.
pub(crate) fn cross3(x: [f64; 3], y: [f64; 3]) -> [f64; 3] {
    [
        x[1] * y[2] - x[2] * y[1],
        x[2] * y[0] - x[0] * y[2],
        x[0] * y[1] - x[1] * y[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_form_does_not_depend_on_scale_or_sign() {
        let l1 = PixelLine::from_coefficients(-2.0, 1.0, 4.0).unwrap();
        let l2 = PixelLine::from_coefficients(6.0, -3.0, -12.0).unwrap();
        assert_eq!(l1, l2);
        assert!(l1.a >= 0.0 && (l1.a.hypot(l1.b) - 1.0).abs() < 1e-15);
        assert!(PixelLine::from_coefficients(0.0, 0.0, 1.0).is_none());
        assert!(PixelLine::from_coefficients(f64::NAN, 1.0, 1.0).is_none());
        let h = PixelLine::from_coefficients(0.0, -1.0, 5.0).unwrap();
        assert_eq!((h.a, h.b, h.c), (0.0, 1.0, -5.0));
    }

    #[test]
    fn extrapolation_continues_the_motion_across_the_canonical_flip() {
        let l = |rho: f64, deg: f64| PixelLine::from_polar(rho, deg.to_radians()).unwrap();
        let close = |x: PixelLine, y: PixelLine| {
            (x.a - y.a).abs() < 1e-12 && (x.b - y.b).abs() < 1e-12 && (x.c - y.c).abs() < 1e-9
        };
        // θ from 88° to 91° (canonically -89° with ρ negated) goes on to 94°.
        let e = l(14.0, 91.0).extrapolated_from(&l(10.0, 88.0)).unwrap();
        assert!(close(e, l(18.0, 94.0)), "{e:?}");
        // Either description of the previous line gives the same motion.
        let e2 = l(14.0, 91.0).extrapolated_from(&l(-10.0, 268.0)).unwrap();
        assert!(close(e, e2), "{e2:?}");
        // No motion, no change.
        let s = l(-30.0, -40.0);
        assert!(close(s.extrapolated_from(&s).unwrap(), s));
    }

    #[test]
    fn through_points_projection_and_clip() {
        let p1 = ImagePoint::new(10.0, 20.0);
        let p2 = ImagePoint::new(110.0, 70.0);
        let l = PixelLine::through_points(&p1, &p2).unwrap();
        assert!(l.signed_distance_px(&p1).abs() < 1e-12);
        assert!(l.signed_distance_px(&p2).abs() < 1e-12);
        let q = ImagePoint::new(50.0, 0.0);
        let pq = l.project(&q);
        assert!(l.signed_distance_px(&pq).abs() < 1e-12);
        let s = l.abscissa_px(&pq);
        assert!(l.point_at(s).distance_px(&pq) < 1e-9);
        let (a, b) = l.clip_to_image(200, 100, 0.0).unwrap();
        assert!(l.signed_distance_px(&a).abs() < 1e-9 && l.signed_distance_px(&b).abs() < 1e-9);
        assert!(PixelLine::through_points(&p1, &p1).is_none());
        let far = PixelLine::from_polar(1000.0, 0.0).unwrap();
        assert!(far.clip_to_image(200, 100, 0.0).is_none());
    }
}
