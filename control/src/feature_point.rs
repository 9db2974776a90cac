//! Image point features and their interaction matrix (Eq. 19 of dual-arm-multicamera-ibvs).
//!
//! Convention (ViSP's and the paper's): `ṡ = L v_c`, where `v_c = [v; ω]` is the velocity twist
//! of the **camera**, expressed in the camera frame (x right, y down, z forward) and referenced at
//! its optical centre, the point being static. A point seen by a static camera on a moving body
//! obeys `ṡ = -L v_obj` (Eq. 18 with v^F = 0), see [`crate::eye_to_hand`].

use nalgebra::{DMatrix, DVector, Matrix2x6, Vector2};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImagePoint};

use crate::error::{check_positive, ControlError, Result};

/// Interaction matrix of a normalised image point `(x, y) = (X/Z, Y/Z)` at depth `Z`:
///
/// ```text
/// [ -1/Z    0   x/Z   x y   -(1+x²)   y ]
/// [   0   -1/Z  y/Z  1+y²    -x y    -x ]
/// ```
///
/// (camera-velocity convention, see the module doc). `depth_m` must be finite and positive; the
/// result is not finite otherwise (callers such as [`point_interaction_px`] check it).
pub fn point_interaction_norm(x_norm: f64, y_norm: f64, depth_m: f64) -> Matrix2x6<f64> {
    let (x, y) = (x_norm, y_norm);
    let iz = 1.0 / depth_m;
    Matrix2x6::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y, //
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    )
}

/// Interaction matrix of a pixel point: `diag(fx, fy)` × [`point_interaction_norm`] at the
/// undistorted normalised point of `p` (Eq. 19 of dual-arm-multicamera-ibvs).
///
/// With `fx = fy = f` and `(u, v)` measured from the principal point (`u = f x`, `v = f y`) this
/// is exactly the paper's Eq. 19. **Lens distortion is ignored in the derivative**: the matrix is
/// that of the undistorted pinhole pixel `K (x, y, 1)`, which differs from the derivative of the
/// distorted pixel by the distortion Jacobian (≈ identity for mild distortion).
///
/// Fails when `depth_m` is not finite and positive, `p` is not finite, or `p` cannot be
/// undistorted.
pub fn point_interaction_px(
    camera: &Camera,
    p: ImagePoint,
    depth_m: f64,
) -> Result<Matrix2x6<f64>> {
    check_positive("point depth depth_m", depth_m)?;
    if !p.is_finite() {
        return Err(ControlError::NonFinite {
            what: "image point p".into(),
        });
    }
    let n = camera
        .normalized_from_pixel(p)
        .ok_or_else(|| ControlError::InvalidInput {
            what: format!("image point ({}, {}) px", p.u_px, p.v_px),
            problem: "cannot be undistorted with the camera's distortion model".into(),
        })?;
    let mut l = point_interaction_norm(n.x_norm, n.y_norm, depth_m);
    l.row_mut(0).scale_mut(camera.fx_px);
    l.row_mut(1).scale_mut(camera.fy_px);
    Ok(l)
}

/// An image point feature: current value `s`, desired value `s_star` (pixels) and the depth of
/// the point (m) used in its interaction matrix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointFeature {
    /// Current pixel position.
    pub s: ImagePoint,
    /// Desired pixel position.
    pub s_star: ImagePoint,
    /// Depth of the point in the camera frame, metres (current, or desired, or an estimate).
    pub depth_m: f64,
}

impl PointFeature {
    /// The feature error `e = s - s*` in pixels.
    pub fn error_px(&self) -> Vector2<f64> {
        Vector2::new(
            self.s.u_px - self.s_star.u_px,
            self.s.v_px - self.s_star.v_px,
        )
    }

    /// Its interaction matrix in pixels, see [`point_interaction_px`] (at `s`, `depth_m`).
    pub fn interaction_px(&self, camera: &Camera) -> Result<Matrix2x6<f64>> {
        point_interaction_px(camera, self.s, self.depth_m)
    }
}

/// The stacked error `e = s − s*` (2j, pixels) of `features`: rows `2i, 2i+1` are
/// `u − u*, v − v*` of feature `i` (the order of [`stacked_interaction_px`] and of
/// [`crate::eye_to_hand_point_jacobian`]). Empty for no features.
pub fn stacked_error_px(features: &[PointFeature]) -> DVector<f64> {
    DVector::from_iterator(
        2 * features.len(),
        features
            .iter()
            .flat_map(|f| [f.s.u_px - f.s_star.u_px, f.s.v_px - f.s_star.v_px]),
    )
}

/// The stacked interaction matrix `L` (2j × 6, pixels per camera twist `[v; ω]`) of `features`:
/// rows `2i, 2i+1` are [`PointFeature::interaction_px`] of feature `i` (Eq. 19 of
/// dual-arm-multicamera-ibvs, at the current pixel `s` and `depth_m`), so that
/// `ė = L v_c` for a camera moving with twist `v_c` and static points.
///
/// Fails on no features, or when the matrix of a feature fails (depth not finite and positive,
/// pixel not finite or not undistortable); the error names the feature.
pub fn stacked_interaction_px(camera: &Camera, features: &[PointFeature]) -> Result<DMatrix<f64>> {
    if features.is_empty() {
        return Err(ControlError::InvalidInput {
            what: "point features".into(),
            problem: "no feature given".into(),
        });
    }
    let mut l = DMatrix::zeros(2 * features.len(), 6);
    for (i, f) in features.iter().enumerate() {
        let li = f.interaction_px(camera).map_err(|e| match e {
            ControlError::InvalidInput { what, problem } => ControlError::InvalidInput {
                what: format!("point feature {i}: {what}"),
                problem,
            },
            ControlError::NonFinite { what } => ControlError::NonFinite {
                what: format!("point feature {i}: {what}"),
            },
            other => other,
        })?;
        l.view_mut((2 * i, 0), (2, 6)).copy_from(&li);
    }
    Ok(l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3, Vector6};
    use proptest::prelude::*;

    /// Moves a camera-frame point as the camera moves with twist `v` for `dt`: Ṗ = -v - ω × P.
    fn moved(p: &Point3<f64>, v: &Vector6<f64>, dt: f64) -> Point3<f64> {
        let lin = Vector3::new(v[0], v[1], v[2]);
        let ang = Vector3::new(v[3], v[4], v[5]);
        Point3::from(p.coords + dt * (-lin - ang.cross(&p.coords)))
    }

    #[test]
    fn matches_eq_19_in_pixels() {
        let cam = Camera::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        let (u, v, z, f) = (50.0, -30.0, 0.8, 600.0);
        let l = point_interaction_px(&cam, ImagePoint::new(320.0 + u, 240.0 + v), z).unwrap();
        let paper = Matrix2x6::new(
            -f / z,
            0.0,
            u / z,
            u * v / f,
            -(f + u * u / f),
            v, //
            0.0,
            -f / z,
            v / z,
            f + v * v / f,
            -u * v / f,
            -u,
        );
        assert!((l - paper).abs().max() < 1e-9, "{l} vs {paper}");
    }

    #[test]
    fn rejects_bad_depth_and_point() {
        let cam = Camera::from_hfov(60.0, 640, 480).unwrap();
        assert!(point_interaction_px(&cam, ImagePoint::new(1.0, 1.0), 0.0).is_err());
        assert!(point_interaction_px(&cam, ImagePoint::new(1.0, 1.0), f64::NAN).is_err());
        assert!(point_interaction_px(&cam, ImagePoint::new(f64::INFINITY, 1.0), 1.0).is_err());
        let feat = PointFeature {
            s: ImagePoint::new(3.0, 4.0),
            s_star: ImagePoint::new(1.0, 1.0),
            depth_m: 1.0,
        };
        assert_eq!(feat.error_px(), Vector2::new(2.0, 3.0));
        assert!(feat.interaction_px(&cam).is_ok());
    }

    #[test]
    fn stacked_error_and_matrix_follow_the_feature_order() {
        let cam = Camera::new(600.0, 610.0, 320.0, 240.0, 640, 480).unwrap();
        let feats = [
            PointFeature {
                s: ImagePoint::new(300.0, 200.0),
                s_star: ImagePoint::new(310.5, 190.0),
                depth_m: 0.8,
            },
            PointFeature {
                s: ImagePoint::new(400.0, 260.0),
                s_star: ImagePoint::new(398.0, 265.25),
                depth_m: 1.3,
            },
        ];
        let e = stacked_error_px(&feats);
        assert_eq!(e.as_slice(), &[-10.5, 10.0, 2.0, -5.25]);
        let l = stacked_interaction_px(&cam, &feats).unwrap();
        assert_eq!(l.shape(), (4, 6));
        for (i, f) in feats.iter().enumerate() {
            let li = point_interaction_px(&cam, f.s, f.depth_m).unwrap();
            assert_eq!(l.fixed_view::<2, 6>(2 * i, 0).into_owned(), li);
        }
        assert_eq!(stacked_error_px(&[]).len(), 0);
        assert!(stacked_interaction_px(&cam, &[]).is_err());
        let mut bad = feats;
        bad[1].depth_m = 0.0;
        let err = stacked_interaction_px(&cam, &bad).unwrap_err();
        assert!(err.to_string().contains("point feature 1"), "{err}");
    }

    proptest! {
        /// The stacked matrix against central finite differences of the projection of several
        /// static points while the camera moves with twist `v`: `ė = L v`.
        #[test]
        fn stacked_matrix_matches_finite_differences_of_the_projection(
            pts in prop::collection::vec(prop::array::uniform3(-0.4f64..0.4), 1..5),
            v in prop::array::uniform6(-1.0f64..1.0))
        {
            let cam = Camera::new(700.0, 650.0, 317.0, 243.5, 640, 480).unwrap();
            let v = Vector6::from_row_slice(&v);
            let points: Vec<Point3<f64>> = pts.iter().map(|p| Point3::new(p[0], p[1], 1.0 + p[2])).collect();
            let s_star = ImagePoint::new(320.0, 240.0);
            let feats_at = |dt: f64| -> Vec<PointFeature> {
                points.iter().map(|p| {
                    let proj = cam.project(&moved(p, &v, dt)).unwrap();
                    PointFeature { s: proj.pixel, s_star, depth_m: proj.depth_m }
                }).collect()
            };
            let h = 1e-6;
            let fd = (stacked_error_px(&feats_at(h)) - stacked_error_px(&feats_at(-h))) / (2.0 * h);
            let analytic = stacked_interaction_px(&cam, &feats_at(0.0)).unwrap() * v;
            prop_assert!((&fd - &analytic).norm() < 1e-5 * (1.0 + analytic.norm()), "fd {fd} analytic {analytic}");
        }

        #[test]
        fn normalised_matrix_matches_finite_differences(
            p in prop::array::uniform3(-0.5f64..0.5), z in 0.3f64..3.0, v in prop::array::uniform6(-1.0f64..1.0))
        {
            let p = Point3::new(p[0], p[1], z);
            let v = Vector6::from_row_slice(&v);
            let h = 1e-6;
            let proj = |q: Point3<f64>| Vector2::new(q.x / q.z, q.y / q.z);
            let fd = (proj(moved(&p, &v, h)) - proj(moved(&p, &v, -h))) / (2.0 * h);
            let analytic = point_interaction_norm(p.x / p.z, p.y / p.z, p.z) * v;
            prop_assert!((fd - analytic).norm() < 1e-6 * (1.0 + analytic.norm()), "fd {fd} analytic {analytic}");
        }

        #[test]
        fn pixel_matrix_matches_finite_differences_of_project(
            p in prop::array::uniform3(-0.5f64..0.5), z in 0.3f64..3.0, v in prop::array::uniform6(-1.0f64..1.0),
            fx in 300.0f64..1200.0, fy in 300.0f64..1200.0)
        {
            let cam = Camera::new(fx, fy, 317.0, 243.5, 640, 480).unwrap();
            let p = Point3::new(p[0], p[1], z);
            let v = Vector6::from_row_slice(&v);
            let h = 1e-6;
            let px = |q: Point3<f64>| {
                let pix = cam.project(&q).unwrap().pixel;
                Vector2::new(pix.u_px, pix.v_px)
            };
            let fd = (px(moved(&p, &v, h)) - px(moved(&p, &v, -h))) / (2.0 * h);
            let s = cam.project(&p).unwrap();
            let analytic = point_interaction_px(&cam, s.pixel, s.depth_m).unwrap() * v;
            prop_assert!((fd - analytic).norm() < 1e-5 * (1.0 + analytic.norm()), "fd {fd} analytic {analytic}");
        }
    }
}
