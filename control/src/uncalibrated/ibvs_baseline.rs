//! The classical (calibrated) IBVS baseline that uncalibrated-peg-in-hole compares the adaptive
//! servo with: the rod's vanishing point and two contour points, servoed with the interaction
//! matrix of a **fixed**, possibly wrong, projection matrix `M` (the coarse calibration the
//! adaptive servo starts from), and no adaptation.
//!
//! From Eq. 6, `c_z ẏ = A ṙ`, so `ẏ = (A / c_z) ṙ` is the calibrated interaction matrix of each
//! feature at the coarse `M`. With `s = [y_v; y_p1; y_p2]` (6) and `s*` the targets sampled at
//! `O_m`, the law is `ṙ = −λ L⁺ (s − s*)` with `L` the 6 × 6 stack of `A_i / c_z,i`, then scaled
//! ([`super::scale_twist`]) to the servo's linear and angular speed limits. `L⁺` is
//! [`crate::pseudo_inverse`] with relative tolerance 1e-6. Not one of the paper's equations: the
//! baseline of its comparison (section V), written in its notation.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3x4, Vector6};
use serde::{Deserialize, Serialize};

use super::model::{a_matrix, depth, BodyFeature};
use super::servo::{longitudinal_error, scale_twist, vanishing_error, AlignmentTargets, RodImage};
use crate::error::{check_finite, ControlError, Result};
use crate::law::pseudo_inverse;

/// The relative tolerance of `L⁺` in [`rod_ibvs_twist`].
const PINV_TOLERANCE: f64 = 1e-6;

/// Gain and speed limits of [`rod_ibvs_twist`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RodIbvsOptions {
    /// Gain λ, 1/s (finite, ≥ 0).
    pub gain_per_s: f64,
    /// Largest linear speed of the twist, m/s (the servo's `max_linear_m_s`).
    pub max_linear_m_s: f64,
    /// Largest angular speed of the twist, rad/s (the servo's `max_angular_rad_s`).
    pub max_angular_rad_s: f64,
}

impl Default for RodIbvsOptions {
    /// λ = 1.5 1/s and the speed limits of [`super::UncalibratedConfig::default`].
    fn default() -> Self {
        Self {
            gain_per_s: 1.5,
            max_linear_m_s: 0.1,
            max_angular_rad_s: 0.2,
        }
    }
}

/// One step of the classical IBVS baseline (module doc): the end-effector twist
/// `ṙ = −λ L⁺ (s − s*)` (base frame, `[v; ω]` about the end-effector origin, as the adaptive
/// servo's), scaled to the speed limits of `opts`.
///
/// * `m0`: the fixed (coarse) projection matrix; `features`: the rod axis direction and the two
///   end-face points in the end-effector frame, in the order of `s`; `base_from_ee`: the
///   current end-effector pose (from the joint encoders).
/// * `image`: the measured features; its vanishing point must be finite (`Some`);
///   `targets`: `s*`.
///
/// Rows `2i, 2i+1` of `L` are `A_i / c_z,i` of `features[i]` at the measured `y_i` (Eq. 6 at
/// `m0`); the error is [`vanishing_error`], then [`longitudinal_error`] of both points (Eq. 8, 9).
/// Fails when the vanishing point is missing, a coarse depth `c_z,i` is not finite and
/// positive, `opts.gain_per_s` is negative or not finite, or `L⁺` fails. A non-finite twist is
/// returned as zero by the scaling.
pub fn rod_ibvs_twist(
    m0: &Matrix3x4<f64>,
    features: &[BodyFeature; 3],
    base_from_ee: &Isometry3<f64>,
    image: &RodImage,
    targets: &AlignmentTargets,
    opts: &RodIbvsOptions,
) -> Result<Vector6<f64>> {
    if !(opts.gain_per_s.is_finite() && opts.gain_per_s >= 0.0) {
        return Err(ControlError::InvalidInput {
            what: "rod IBVS gain_per_s".into(),
            problem: format!("{} must be finite and >= 0", opts.gain_per_s),
        });
    }
    let vp = image
        .vanishing_px
        .ok_or_else(|| ControlError::InvalidInput {
            what: "rod image".into(),
            problem: "vanishing point lost".into(),
        })?;
    check_finite("vanishing point", vp.iter())?;
    let ys = [vp, image.contour_px[0], image.contour_px[1]];
    let errs = [
        vanishing_error(&vp, targets),
        longitudinal_error(&image.contour_px[0], 0, targets),
        longitudinal_error(&image.contour_px[1], 1, targets),
    ];
    let mut l = DMatrix::zeros(6, 6);
    let mut e = DVector::zeros(6);
    for (i, f) in features.iter().enumerate() {
        let z = depth(m0, &f.homogeneous(base_from_ee));
        if !z.is_finite() || z <= 0.0 {
            return Err(ControlError::InvalidInput {
                what: format!("coarse depth of feature {i}"),
                problem: format!("{z} is not positive"),
            });
        }
        let a = a_matrix(m0, f, base_from_ee, &ys[i]) / z;
        for r in 0..2 {
            for c in 0..6 {
                l[(2 * i + r, c)] = a[(r, c)];
            }
            e[2 * i + r] = errs[i][r];
        }
    }
    let pinv = pseudo_inverse(&l, PINV_TOLERANCE)?;
    let tw = -(pinv * e) * opts.gain_per_s;
    Ok(scale_twist(
        &Vector6::from_column_slice(tw.as_slice()),
        opts.max_linear_m_s,
        opts.max_angular_rad_s,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncalibrated::model::{project, projection_matrix};
    use nalgebra::{Matrix2x6, Matrix3, Translation3, UnitQuaternion, Vector2, Vector3};

    fn m_cam() -> Matrix3x4<f64> {
        let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 512.0, 0.0, 0.0, 1.0);
        projection_matrix(&k, &Isometry3::translation(0.0, 0.0, 2.0))
    }

    fn features() -> [BodyFeature; 3] {
        [
            BodyFeature::direction(Vector3::new(0.3, 0.4, 1.0).normalize()),
            BodyFeature::point(Vector3::new(0.02, 0.0, 0.0)),
            BodyFeature::point(Vector3::new(-0.02, 0.01, 0.0)),
        ]
    }

    fn image_at(m: &Matrix3x4<f64>, pose: &Isometry3<f64>) -> RodImage {
        let y = |f: &BodyFeature| project(m, &f.homogeneous(pose)).unwrap();
        let f = features();
        RodImage {
            vanishing_px: Some(y(&f[0])),
            edge_angle_rad: 0.1,
            contour_px: [y(&f[1]), y(&f[2])],
        }
    }

    fn targets_at(m: &Matrix3x4<f64>, pose: &Isometry3<f64>) -> AlignmentTargets {
        let img = image_at(m, pose);
        AlignmentTargets {
            vanishing_px: img.vanishing_px.unwrap(),
            contour_px: img.contour_px,
        }
    }

    const FREE: RodIbvsOptions = RodIbvsOptions {
        gain_per_s: 2.0,
        max_linear_m_s: 1e3,
        max_angular_rad_s: 1e3,
    };

    /// Hand-computed case: with the two points as the only error (vanishing point on target) and
    /// a known `L`, the twist is `−λ L⁻¹ e`; checked by `L ṙ = −λ e` and against the explicit
    /// stack of Eq. 6.
    #[test]
    fn twist_solves_the_stacked_eq_6_system() {
        let m = m_cam();
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.05, -0.03, 0.02)),
        );
        let goal = Isometry3::identity();
        let img = image_at(&m, &pose);
        let targets = targets_at(&m, &goal);
        let tw = rod_ibvs_twist(&m, &features(), &pose, &img, &targets, &FREE).unwrap();
        // The explicit stack, written out here.
        let f = features();
        let ys = [
            img.vanishing_px.unwrap(),
            img.contour_px[0],
            img.contour_px[1],
        ];
        let mut l = DMatrix::zeros(6, 6);
        for i in 0..3 {
            let z = depth(&m, &f[i].homogeneous(&pose));
            let a: Matrix2x6<f64> = a_matrix(&m, &f[i], &pose, &ys[i]) / z;
            l.view_mut((2 * i, 0), (2, 6)).copy_from(&a);
        }
        let e = DVector::from_vec(vec![
            ys[0].x - targets.vanishing_px.x,
            ys[0].y - targets.vanishing_px.y,
            ys[1].x - targets.contour_px[0].x,
            ys[1].y - targets.contour_px[0].y,
            ys[2].x - targets.contour_px[1].x,
            ys[2].y - targets.contour_px[1].y,
        ]);
        assert!(e.amax() > 1.0);
        let tw_d = DVector::from_column_slice(tw.as_slice());
        let residual = &l * &tw_d + &e * FREE.gain_per_s;
        assert!(
            residual.amax() < 1e-6 * e.amax(),
            "L ṙ + λ e = {residual}, L {l}"
        );
        // At the goal: zero twist.
        let at_goal = rod_ibvs_twist(
            &m,
            &features(),
            &goal,
            &image_at(&m, &goal),
            &targets,
            &FREE,
        )
        .unwrap();
        assert_eq!(at_goal, Vector6::zeros());
    }

    /// A 1 px offset of both points along u with the vanishing point on target, camera 2 m in
    /// front of the end effector at the identity: `L` maps a pure x translation `v_x` to
    /// `ẏ_pu = f v_x / z = 500 v_x` px and leaves `y_v` alone, so `ṙ = (−λ / 500, 0, …)`.
    #[test]
    fn hand_computed_translation() {
        let m = m_cam();
        let goal = Isometry3::identity();
        let targets = targets_at(&m, &goal);
        let mut img = image_at(&m, &goal);
        img.contour_px[0].x += 1.0;
        img.contour_px[1].x += 1.0;
        let tw = rod_ibvs_twist(&m, &features(), &goal, &img, &targets, &FREE).unwrap();
        let expected = Vector6::new(-2.0 / 500.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!((tw - expected).amax() < 1e-9, "{tw}");
        // Scaled to the linear limit, direction kept.
        let slow = RodIbvsOptions {
            max_linear_m_s: 1e-3,
            ..FREE
        };
        let tw = rod_ibvs_twist(&m, &features(), &goal, &img, &targets, &slow).unwrap();
        assert!((tw - expected * (1e-3 / 4e-3)).amax() < 1e-12, "{tw}");
    }

    #[test]
    fn closed_loop_converges_with_the_true_matrix() {
        let m = m_cam();
        let goal = Isometry3::identity();
        let targets = targets_at(&m, &goal);
        let mut pose = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.01),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.05, -0.04, 0.03)),
        );
        let opts = RodIbvsOptions::default();
        for _ in 0..400 {
            let tw = rod_ibvs_twist(
                &m,
                &features(),
                &pose,
                &image_at(&m, &pose),
                &targets,
                &opts,
            )
            .unwrap();
            // base-frame twist about the end-effector origin
            let dt = 0.02;
            let v = Vector3::new(tw[0], tw[1], tw[2]) * dt;
            let w = Vector3::new(tw[3], tw[4], tw[5]) * dt;
            pose = Isometry3::from_parts(
                Translation3::from(pose.translation.vector + v),
                UnitQuaternion::from_scaled_axis(w) * pose.rotation,
            );
        }
        let img = image_at(&m, &pose);
        let err = (img.contour_px[0] - targets.contour_px[0])
            .norm()
            .max((img.contour_px[1] - targets.contour_px[1]).norm())
            .max((img.vanishing_px.unwrap() - targets.vanishing_px).norm());
        assert!(err < 1e-3, "{err} px");
    }

    #[test]
    fn rejects_a_lost_vanishing_point_and_bad_depths() {
        let m = m_cam();
        let goal = Isometry3::identity();
        let targets = targets_at(&m, &goal);
        let mut img = image_at(&m, &goal);
        img.vanishing_px = None;
        assert!(rod_ibvs_twist(&m, &features(), &goal, &img, &targets, &FREE).is_err());
        let behind = Isometry3::translation(0.0, 0.0, -3.0);
        let mut img = image_at(&m, &goal);
        img.vanishing_px = Some(Vector2::new(640.0, 512.0));
        let err = rod_ibvs_twist(&m, &features(), &behind, &img, &targets, &FREE).unwrap_err();
        assert!(
            err.to_string().contains("coarse depth of feature 1"),
            "{err}"
        );
        let bad = RodIbvsOptions {
            gain_per_s: -1.0,
            ..FREE
        };
        assert!(rod_ibvs_twist(&m, &features(), &goal, &img, &targets, &bad).is_err());
    }
}
