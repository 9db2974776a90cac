//! The object features of one object in one camera: centerline `(ρ, θ)`, terminal-point feature
//! `k`, tip point `n` (Eq. 9-13 of dual-arm-multicamera-ibvs) and their interaction matrices
//! (Eq. 38-39).
//!
//! # Conventions
//!
//! * Pixels `(u, v)` are the raw image coordinates of [`ImagePoint`] (origin at the top-left pixel
//!   centre, u right, v down), not coordinates relative to the principal point. The interaction
//!   matrices below only need `(u, v)` and `ρ` in the same frame, so either choice is exact.
//! * Line (Eq. 10): `ρ = u cos θ + v sin θ` for every point of the line: `ν = (cos θ, sin θ)` is
//!   the unit **normal**, `d = (−sin θ, cos θ)` the unit **direction**. [`ObjectFeatureSet::from_points`]
//!   orients the line from the centroid `c` to the terminal point `t` (`d ∥ t − c`), so its
//!   `θ ∈ (−π, π]` and `ρ` is signed. Any θ is accepted on input (e.g. a Hough line with
//!   θ ∈ [0, π)).
//! * `(ρ, θ)` and `(−ρ, θ + π)` are the same (unoriented) line; `k = t·d` changes sign with it.
//!   The error of a current feature against a desired one ([`ObjectFeatureSet::error_to`]) first
//!   re-expresses the current feature in the representation whose θ is within π/2 of the desired θ
//!   ([`ObjectFeatureSet::aligned_to`]); the θ error is then wrapped into [−π/2, π/2]. A plug and a
//!   socket that face each other have opposite c → t orientations, so this is needed.
//! * `k` (Eq. 11 vs 39): **Eq. 39 as printed is the derivative of `k = t·d = −u_t sin θ + v_t cos θ`**,
//!   the terminal point's coordinate along the line, whereas Eq. 11 prints
//!   `k = u_t cos θ − v_t sin θ`, whose derivative is different (tested in this file). We implement
//!   `k = t·d` with Eq. 39 as its interaction row. Note that the θ̇ coefficient of Eq. 39,
//!   `−u_t cos θ − v_t sin θ`, equals `−ρ` for a terminal point on the line.
//! * Interaction matrices use the camera-velocity convention of [`crate::feature_point`]
//!   (`ṡ = L v_c` for a static object), built from [`point_interaction_px`] (Eq. 19), so lens
//!   distortion is ignored in the derivative as there.

use nalgebra::{Matrix2x6, Matrix5x6, RowVector6, Vector5};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImagePoint};

use crate::error::{check_finite, check_positive, ControlError, Result};
use crate::feature_point::point_interaction_px;

/// Below this distance (pixels) along the line between `c` and `t`, the line feature is singular
/// (Eq. 38 cannot be inverted) and [`line_interaction_px`] fails.
pub const MIN_LINE_POINT_SEPARATION_PX: f64 = 1e-3;

/// Wraps an angle into (−π, π].
pub fn wrap_angle_rad(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut a = angle_rad.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

/// `k = t·d = −u_t sin θ + v_t cos θ`: the terminal point's coordinate along the line (pixels),
/// the feature whose derivative is Eq. 39 of dual-arm-multicamera-ibvs (the printed Eq. 11,
/// `u_t cos θ − v_t sin θ`, is not; see the module doc).
pub fn k_along_line_px(t: ImagePoint, theta_rad: f64) -> f64 {
    -t.u_px * theta_rad.sin() + t.v_px * theta_rad.cos()
}

/// The terminal point `t` from the tip point `n` (Eq. 13 of dual-arm-multicamera-ibvs): the foot
/// of the perpendicular from `n` to the centerline `(ρ, θ)`, `t = n + (ρ − n·ν) ν` with
/// `ν = (cos θ, sin θ)`.
///
/// This is Eq. 13 with `l/2 = ρ − n·ν` (signed, measured) for a tip mark on the rim of the end
/// face. The printed Eq. 13 offsets `n` along `(sin θ, cos θ)`, which is the normal only if θ is
/// measured from the vertical axis (the text's words) — inconsistent with Eq. 10, where θ is the
/// normal's angle from the u axis and the normal is `(cos θ, sin θ)`. Under perspective the foot
/// of the perpendicular is the image of the end-face centre only approximately (exactly when the
/// rim offset is parallel to the image plane and perpendicular to the axis).
pub fn terminal_from_tip(n: ImagePoint, rho_px: f64, theta_rad: f64) -> ImagePoint {
    let (s, c) = theta_rad.sin_cos();
    let offset = rho_px - (n.u_px * c + n.v_px * s);
    ImagePoint::new(n.u_px + offset * c, n.v_px + offset * s)
}

/// The interaction matrix `L_ρθ` (2 × 6, rows ρ̇, θ̇) of the line through the image points `c` and
/// `t` (depths `z_c_m`, `z_t_m`) with angle `theta_rad`: Eq. 38 of dual-arm-multicamera-ibvs.
///
/// Differentiating `ρ = u cos θ + v sin θ` at both points gives
/// `[1, u sin θ − v cos θ] [ρ̇; θ̇] = [cos θ, sin θ] [u̇; v̇]` for `c` and for `t`, i.e.
/// `M [ρ̇; θ̇] = N [L_c; L_t] v_c`. Eq. 38 prints `(−M)⁻¹ (−N)`, the same matrix (the two signs
/// cancel). `det M = −(t − c)·d`: fails with [`ControlError::Singular`] when `c` and `t` are
/// closer than [`MIN_LINE_POINT_SEPARATION_PX`] along the line, and when a point matrix fails
/// (depth not positive, point not finite).
pub fn line_interaction_px(
    camera: &Camera,
    c: ImagePoint,
    z_c_m: f64,
    t: ImagePoint,
    z_t_m: f64,
    theta_rad: f64,
) -> Result<Matrix2x6<f64>> {
    check_finite("line angle theta_rad", [theta_rad].iter())?;
    let l_c = point_interaction_px(camera, c, z_c_m)?;
    let l_t = point_interaction_px(camera, t, z_t_m)?;
    let (s, co) = theta_rad.sin_cos();
    let m12 = c.u_px * s - c.v_px * co;
    let m22 = t.u_px * s - t.v_px * co;
    let det = m22 - m12;
    if det.is_nan() || det.abs() < MIN_LINE_POINT_SEPARATION_PX {
        return Err(ControlError::Singular {
            what: "line interaction matrix (Eq. 38)".into(),
            problem: format!(
                "centroid and terminal point are {:e} px apart along the line",
                det.abs()
            ),
        });
    }
    let nc: RowVector6<f64> = l_c.row(0) * co + l_c.row(1) * s;
    let nt: RowVector6<f64> = l_t.row(0) * co + l_t.row(1) * s;
    // M⁻¹ = [[m22, −m12], [−1, 1]] / det
    let rho_row = (nc * m22 - nt * m12) / det;
    let theta_row = (nt - nc) / det;
    let mut l = Matrix2x6::zeros();
    l.set_row(0, &rho_row);
    l.set_row(1, &theta_row);
    Ok(l)
}

/// The features of one object (plug or socket) in one camera, pixels and radians, with the depths
/// of its three points for the interaction matrices (section 4.1 of dual-arm-multicamera-ibvs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectFeatureSet {
    /// Signed distance of the centerline from the image origin, `ρ = u cos θ + v sin θ` (Eq. 10), px.
    pub rho_px: f64,
    /// Angle of the centerline's normal `(cos θ, sin θ)` from the u axis, radians (Eq. 9-10).
    pub theta_rad: f64,
    /// Terminal-point feature `k = t·d`, `d = (−sin θ, cos θ)` (Eq. 39; not the printed Eq. 11,
    /// see the module doc), px.
    pub k_px: f64,
    /// Tip point `n` (Eq. 12), px.
    pub n: ImagePoint,
    /// Image centroid `c` (a point of the centerline), px.
    pub c: ImagePoint,
    /// Terminal point `t` (on the centerline at the end face), px.
    pub t: ImagePoint,
    /// Depth of the 3-D point imaged at `c`, m.
    pub z_c_m: f64,
    /// Depth of the 3-D terminal point, m.
    pub z_t_m: f64,
    /// Depth of the 3-D tip point, m.
    pub z_n_m: f64,
}

impl ObjectFeatureSet {
    /// The features of the line oriented from `c` to `t` (so `d ∥ t − c`, `θ ∈ (−π, π]`),
    /// `ρ = c·ν`, `k = t·d`. Fails when a value is not finite, a depth is not positive, or `c` and
    /// `t` are closer than [`MIN_LINE_POINT_SEPARATION_PX`].
    pub fn from_points(
        c: ImagePoint,
        t: ImagePoint,
        n: ImagePoint,
        z_c_m: f64,
        z_t_m: f64,
        z_n_m: f64,
    ) -> Result<Self> {
        let (du, dv) = (t.u_px - c.u_px, t.v_px - c.v_px);
        let len = du.hypot(dv);
        if !len.is_finite() || !n.is_finite() {
            return Err(ControlError::NonFinite {
                what: "object feature points c, t, n".into(),
            });
        }
        if len < MIN_LINE_POINT_SEPARATION_PX {
            return Err(ControlError::Singular {
                what: "object centerline".into(),
                problem: format!("centroid and terminal point are {len:e} px apart"),
            });
        }
        // d = (−sin θ, cos θ) = (t − c) / |t − c|
        let theta_rad = (-du / len).atan2(dv / len);
        let (s, co) = theta_rad.sin_cos();
        let f = Self {
            rho_px: c.u_px * co + c.v_px * s,
            theta_rad,
            k_px: k_along_line_px(t, theta_rad),
            n,
            c,
            t,
            z_c_m,
            z_t_m,
            z_n_m,
        };
        f.validate()?;
        Ok(f)
    }

    /// Checks that every value is finite and every depth positive.
    pub fn validate(&self) -> Result<()> {
        check_finite(
            "object features (rho, theta, k, n, c, t)",
            [
                self.rho_px,
                self.theta_rad,
                self.k_px,
                self.n.u_px,
                self.n.v_px,
                self.c.u_px,
                self.c.v_px,
                self.t.u_px,
                self.t.v_px,
            ]
            .iter(),
        )?;
        check_positive("object feature depth z_c_m", self.z_c_m)?;
        check_positive("object feature depth z_t_m", self.z_t_m)?;
        check_positive("object feature depth z_n_m", self.z_n_m)
    }

    /// The same line in the other representation `(−ρ, θ + π)` (θ wrapped into (−π, π]), with
    /// `k` negated (`d` flips); the points are unchanged.
    pub fn flipped(&self) -> Self {
        Self {
            rho_px: -self.rho_px,
            theta_rad: wrap_angle_rad(self.theta_rad + std::f64::consts::PI),
            k_px: -self.k_px,
            ..*self
        }
    }

    /// `self` or [`ObjectFeatureSet::flipped`], whichever has its θ within π/2 of `desired`'s θ
    /// (`self` on a tie).
    pub fn aligned_to(&self, desired: &Self) -> Self {
        if wrap_angle_rad(self.theta_rad - desired.theta_rad).abs() > std::f64::consts::FRAC_PI_2 {
            self.flipped()
        } else {
            *self
        }
    }

    /// The feature values `(ρ, θ, k, n_u, n_v)`.
    pub fn values(&self) -> Vector5<f64> {
        Vector5::new(
            self.rho_px,
            self.theta_rad,
            self.k_px,
            self.n.u_px,
            self.n.v_px,
        )
    }

    /// The error `(ρ − ρ*, θ − θ*, k − k*, n_u − n_u*, n_v − n_v*)` of `self` against `desired`,
    /// `self` taken in the representation [`ObjectFeatureSet::aligned_to`] `desired`, the θ error
    /// wrapped into [−π/2, π/2] (module doc).
    pub fn error_to(&self, desired: &Self) -> Vector5<f64> {
        let a = self.aligned_to(desired);
        Vector5::new(
            a.rho_px - desired.rho_px,
            wrap_angle_rad(a.theta_rad - desired.theta_rad),
            a.k_px - desired.k_px,
            a.n.u_px - desired.n.u_px,
            a.n.v_px - desired.n.v_px,
        )
    }

    /// `L_ρθ` of Eq. 38 at this feature, see [`line_interaction_px`].
    pub fn line_interaction_px(&self, camera: &Camera) -> Result<Matrix2x6<f64>> {
        line_interaction_px(
            camera,
            self.c,
            self.z_c_m,
            self.t,
            self.z_t_m,
            self.theta_rad,
        )
    }

    /// `L_k` of Eq. 39 of dual-arm-multicamera-ibvs:
    /// `[−sin θ, cos θ, 0, −u_t cos θ − v_t sin θ] [L_t; L_ρθ]` (1 × 6), the interaction row of
    /// `k = t·d`.
    pub fn k_interaction_px(&self, camera: &Camera) -> Result<RowVector6<f64>> {
        let l_t = point_interaction_px(camera, self.t, self.z_t_m)?;
        let l_line = self.line_interaction_px(camera)?;
        let (s, co) = self.theta_rad.sin_cos();
        let theta_coef = -self.t.u_px * co - self.t.v_px * s;
        Ok(l_t.row(0) * (-s) + l_t.row(1) * co + l_line.row(1) * theta_coef)
    }

    /// The interaction matrix of all five features `(ρ, θ, k, n_u, n_v)` (5 × 6): Eq. 38, Eq. 39
    /// and Eq. 19 at the tip point.
    pub fn interaction_px(&self, camera: &Camera) -> Result<Matrix5x6<f64>> {
        let l_line = self.line_interaction_px(camera)?;
        let l_k = self.k_interaction_px(camera)?;
        let l_n = point_interaction_px(camera, self.n, self.z_n_m)?;
        let mut l = Matrix5x6::zeros();
        l.fixed_view_mut::<2, 6>(0, 0).copy_from(&l_line);
        l.set_row(2, &l_k);
        l.fixed_view_mut::<2, 6>(3, 0).copy_from(&l_n);
        Ok(l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3, Vector6};
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// Moves a camera-frame point as the camera moves with twist `v` for `dt`: Ṗ = −v − ω × P.
    fn moved(p: &Point3<f64>, v: &Vector6<f64>, dt: f64) -> Point3<f64> {
        let lin = Vector3::new(v[0], v[1], v[2]);
        let ang = Vector3::new(v[3], v[4], v[5]);
        Point3::from(p.coords + dt * (-lin - ang.cross(&p.coords)))
    }

    fn cam() -> Camera {
        Camera::new(600.0, 620.0, 317.0, 243.0, 640, 480).unwrap()
    }

    fn features(
        camera: &Camera,
        c: &Point3<f64>,
        t: &Point3<f64>,
        n: &Point3<f64>,
    ) -> ObjectFeatureSet {
        let (pc, pt, pn) = (
            camera.project(c).unwrap(),
            camera.project(t).unwrap(),
            camera.project(n).unwrap(),
        );
        ObjectFeatureSet::from_points(
            pc.pixel, pt.pixel, pn.pixel, pc.depth_m, pt.depth_m, pn.depth_m,
        )
        .unwrap()
    }

    /// Central differences of the features of three camera-frame points under a camera twist,
    /// θ difference wrapped, every representation aligned to the one at dt = 0.
    fn fd_rates(
        camera: &Camera,
        pts: [Point3<f64>; 3],
        v: &Vector6<f64>,
        flip: bool,
    ) -> (ObjectFeatureSet, Vector5<f64>) {
        let h = 1e-6;
        let f0 = features(camera, &pts[0], &pts[1], &pts[2]);
        let f0 = if flip { f0.flipped() } else { f0 };
        let at = |dt: f64| {
            let m = pts.map(|p| moved(&p, v, dt));
            features(camera, &m[0], &m[1], &m[2]).aligned_to(&f0)
        };
        let (fp, fm) = (at(h), at(-h));
        let mut d = (fp.values() - fm.values()) / (2.0 * h);
        d[1] = wrap_angle_rad(fp.theta_rad - fm.theta_rad) / (2.0 * h);
        (f0, d)
    }

    #[test]
    fn eq_38_as_printed_equals_the_derivation() {
        let camera = cam();
        let (c, t) = (ImagePoint::new(200.0, 150.0), ImagePoint::new(330.0, 260.0));
        let f = ObjectFeatureSet::from_points(c, t, t, 0.6, 0.7, 0.7).unwrap();
        let th = f.theta_rad;
        let (s, co) = th.sin_cos();
        // Eq. 38 as printed: [-1, v cos − u sin]⁻¹ [-cos, -sin, 0, 0; 0, 0, -cos, -sin] [L_c; L_t]
        let m = nalgebra::Matrix2::new(
            -1.0,
            c.v_px * co - c.u_px * s,
            -1.0,
            t.v_px * co - t.u_px * s,
        );
        let n = nalgebra::Matrix2x4::new(-co, -s, 0.0, 0.0, 0.0, 0.0, -co, -s);
        let mut lct = nalgebra::Matrix4x6::zeros();
        lct.fixed_view_mut::<2, 6>(0, 0)
            .copy_from(&point_interaction_px(&camera, c, 0.6).unwrap());
        lct.fixed_view_mut::<2, 6>(2, 0)
            .copy_from(&point_interaction_px(&camera, t, 0.7).unwrap());
        let printed = m.try_inverse().unwrap() * n * lct;
        let ours = f.line_interaction_px(&camera).unwrap();
        assert!(
            (printed - ours).abs().max() < 1e-9 * ours.abs().max(),
            "{printed} vs {ours}"
        );
    }

    #[test]
    fn singular_when_c_equals_t() {
        let camera = cam();
        let p = ImagePoint::new(100.0, 100.0);
        assert!(matches!(
            line_interaction_px(&camera, p, 1.0, p, 1.0, 0.3),
            Err(ControlError::Singular { .. })
        ));
        assert!(ObjectFeatureSet::from_points(p, p, p, 1.0, 1.0, 1.0).is_err());
        let q = ImagePoint::new(120.0, 110.0);
        assert!(ObjectFeatureSet::from_points(p, q, q, 1.0, -1.0, 1.0).is_err());
        assert!(
            ObjectFeatureSet::from_points(p, q, ImagePoint::new(f64::NAN, 0.0), 1.0, 1.0, 1.0)
                .is_err()
        );
    }

    #[test]
    fn representation_flip_and_error_wrap() {
        let c = ImagePoint::new(100.0, 100.0);
        let t = ImagePoint::new(200.0, 140.0);
        let f = ObjectFeatureSet::from_points(c, t, t, 1.0, 1.0, 1.0).unwrap();
        // ρ from both points, k = t·d
        let (s, co) = f.theta_rad.sin_cos();
        assert!((t.u_px * co + t.v_px * s - f.rho_px).abs() < 1e-9);
        assert!((f.k_px - (-t.u_px * s + t.v_px * co)).abs() < 1e-12);
        // the same line oriented the other way (socket facing the plug): zero error
        let beyond = ImagePoint::new(2.0 * t.u_px - c.u_px, 2.0 * t.v_px - c.v_px);
        let g = ObjectFeatureSet::from_points(beyond, t, t, 1.0, 1.0, 1.0).unwrap();
        assert!((wrap_angle_rad(g.theta_rad - f.theta_rad).abs() - PI).abs() < 1e-12);
        let e = g.error_to(&f);
        assert!(e.norm() < 1e-9, "{e}");
        // a small rotation across the ±π boundary gives a small θ error
        let mut a = f;
        a.theta_rad = PI - 0.01;
        let mut b = f;
        b.theta_rad = -PI + 0.01;
        b.rho_px = a.rho_px;
        assert!((a.error_to(&b)[1] + 0.02).abs() < 1e-12);
        // flipping twice is the identity
        let ff = f.flipped().flipped();
        assert!((ff.values() - f.values()).norm() < 1e-12);
        assert!((wrap_angle_rad(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(-PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn terminal_from_tip_is_the_foot_of_the_perpendicular() {
        let c = ImagePoint::new(100.0, 100.0);
        let t = ImagePoint::new(200.0, 140.0);
        let f = ObjectFeatureSet::from_points(c, t, t, 1.0, 1.0, 1.0).unwrap();
        let (s, co) = f.theta_rad.sin_cos();
        // a tip mark 12 px off the line on either side of t
        for off in [12.0, -7.5] {
            let n = ImagePoint::new(t.u_px + off * co, t.v_px + off * s);
            let back = terminal_from_tip(n, f.rho_px, f.theta_rad);
            assert!(back.distance_px(&t) < 1e-9, "{back:?}");
        }
    }

    /// Eq. 11 as printed vs Eq. 39: Eq. 39's row matches the finite-difference derivative of
    /// k = t·d, and does NOT match that of the printed k = u_t cos θ − v_t sin θ.
    #[test]
    fn eq_39_is_the_derivative_of_t_dot_d_not_of_printed_eq_11() {
        let camera = cam();
        let pts = [
            Point3::new(-0.05, 0.02, 0.6),
            Point3::new(0.06, -0.03, 0.7),
            Point3::new(0.07, -0.02, 0.7),
        ];
        let v = Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.2);
        let (f0, fd) = fd_rates(&camera, pts, &v, false);
        let eq39 = (f0.k_interaction_px(&camera).unwrap() * v)[0];
        assert!(
            (eq39 - fd[2]).abs() < 1e-5 * (1.0 + fd[2].abs()),
            "Eq. 39 {eq39} vs fd {}",
            fd[2]
        );
        let h = 1e-6;
        let eq11 = |dt: f64| {
            let m = pts.map(|p| moved(&p, &v, dt));
            let f = features(&camera, &m[0], &m[1], &m[2]);
            f.t.u_px * f.theta_rad.cos() - f.t.v_px * f.theta_rad.sin()
        };
        let fd11 = (eq11(h) - eq11(-h)) / (2.0 * h);
        assert!(
            (eq39 - fd11).abs() > 1.0,
            "Eq. 39 {eq39} should differ from d/dt of Eq. 11 {fd11}"
        );
    }

    proptest! {
        /// Eq. 38 (ρ, θ), Eq. 39 (k) and Eq. 19 (n) against central differences of the projected
        /// points, in both line representations.
        #[test]
        fn interaction_matrix_matches_finite_differences(
            c in prop::array::uniform3(-0.15f64..0.15), dir in prop::array::uniform3(-1.0f64..1.0),
            zc in 0.4f64..1.5, len in 0.03f64..0.2, v in prop::array::uniform6(-0.5f64..0.5), flip in any::<bool>())
        {
            let d = Vector3::from(dir);
            prop_assume!(d.norm() > 0.2);
            let d = d.normalize();
            let c = Point3::new(c[0], c[1], zc);
            let t = c + d * len;
            prop_assume!(t.z > 0.3);
            let side = d.cross(&Vector3::z());
            prop_assume!(side.norm() > 0.3);
            let n = t + side.normalize() * 0.012;
            let camera = cam();
            let (pc, pt) = (camera.project(&c).unwrap().pixel, camera.project(&t).unwrap().pixel);
            prop_assume!(pc.distance_px(&pt) > 5.0);
            let v = Vector6::from_row_slice(&v);
            let (f0, fd) = fd_rates(&camera, [c, t, n], &v, flip);
            let analytic = f0.interaction_px(&camera).unwrap() * v;
            prop_assert!((analytic - fd).norm() < 1e-5 * (1.0 + fd.norm()), "analytic {analytic} fd {fd}");
        }
    }
}
