//! The projective path of one end-effector seen by a fixed camera: Eq. 1 and Eq. 6-8 of
//! dual-arm-multicamera-ibvs (the right-arm lines; the left arm uses the same type).

use nalgebra::{
    Complex, Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use vservo_calib::MIN_DEPTH_M;

use super::rotation_eigen::RotationEigen;
use crate::error::{check_finite, ControlError, Result};

/// Largest imaginary part (relative to `1 + max |Re|`) tolerated in `V Λ(σβ) V⁻¹` (Eq. 7).
const MAX_IMAGINARY_REL: f64 = 1e-9;

/// Checks an intrinsic matrix: finite, invertible, bottom row `(0, 0, 1)` (so that the third
/// component of `K x` is the depth); returns `K⁻¹`.
pub(crate) fn check_k(k: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    check_finite("intrinsic matrix K", k.iter())?;
    if k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
        return Err(ControlError::InvalidInput {
            what: "intrinsic matrix K".into(),
            problem: format!(
                "bottom row ({}, {}, {}) is not (0, 0, 1)",
                k[(2, 0)],
                k[(2, 1)],
                k[(2, 2)]
            ),
        });
    }
    let scale = k.amax();
    match k.try_inverse() {
        Some(k_inv)
            if k.determinant().abs() > 1e-12 * scale * scale
                && k_inv.iter().all(|x| x.is_finite()) =>
        {
            Ok(k_inv)
        }
        _ => Err(ControlError::Singular {
            what: "intrinsic matrix K".into(),
            problem: "not invertible".into(),
        }),
    }
}

/// Checks that σ is finite and in [0, 1].
pub(crate) fn check_sigma(sigma: f64) -> Result<()> {
    if sigma.is_finite() && (0.0..=1.0).contains(&sigma) {
        Ok(())
    } else {
        Err(ControlError::InvalidInput {
            what: "path parameter sigma".into(),
            problem: format!("{sigma} is not in [0, 1]"),
        })
    }
}

/// Checks a pose: finite translation and rotation.
pub(crate) fn check_pose(what: &str, pose: &Isometry3<f64>) -> Result<()> {
    check_finite(
        what,
        pose.translation
            .vector
            .iter()
            .chain(pose.rotation.coords.iter()),
    )
}

/// The projective path of one end-effector between two poses seen by a fixed camera
/// (Eq. 1, 6, 7 and 8 of dual-arm-multicamera-ibvs).
///
/// Notation (paper ↔ code): `R_0^F, t_0^F` = `cam_from_ee0` (rotation and origin of the initial
/// end-effector frame in the camera frame F), `R_1^0, t_1^0` = `ee0_from_ee1`, and
/// * `G_0^1 = K R_0^F R_1^0 (R_0^F)ᵀ K⁻¹` ([`ProjectivePath::big_g_0_1`]),
/// * `g_0 = K t_0^F` ([`ProjectivePath::g_0`]), `g_0^1 = K R_0^F t_1^0` ([`ProjectivePath::g_0_1`]),
///
/// so that for a point fixed on the end-effector, with `z [s; 1] = K x^F` (s in undistorted
/// pixels), `z_1 [s_1; 1] = G_0^1 (z_0 [s_0; 1] - g_0) + g_0 + g_0^1` (Eq. 1).
/// The path at σ ∈ [0, 1] is `g_0^σ = σ g_0^1` (Eq. 6) and `G_0^σ = V Λ(σβ) V⁻¹` with
/// `V = K R_0^F U`, `R_1^0 = U Λ(β) U*` (Eq. 7), which corresponds to the end-effector pose
/// `R_σ^F = R_0^F exp(σ β [u]×)`, `t_σ^F = t_0^F + σ (t_1^F - t_0^F)` (rotation about a fixed
/// axis, origin on the straight line): see [`ProjectivePath::cam_from_ee_at`].
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectivePath {
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    rot_cam_from_ee0: Matrix3<f64>,
    big_g_0_1: Matrix3<f64>,
    g_0: Vector3<f64>,
    g_0_1: Vector3<f64>,
    eigen: RotationEigen,
    v: Matrix3<Complex<f64>>,
    v_inv: Matrix3<Complex<f64>>,
}

impl ProjectivePath {
    /// The path from `cam_from_ee0` to `cam_from_ee1` (Eq. 1: `G_0^1`, `g_0`, `g_0^1`; Eq. 7:
    /// the eigen-decomposition of `R_1^0`). Fails on a bad `K` (not finite, singular, bottom row
    /// not `(0, 0, 1)`) or non-finite poses.
    pub fn new(
        k: &Matrix3<f64>,
        cam_from_ee0: &Isometry3<f64>,
        cam_from_ee1: &Isometry3<f64>,
    ) -> Result<Self> {
        let k_inv = check_k(k)?;
        check_pose("cam_from_ee0", cam_from_ee0)?;
        check_pose("cam_from_ee1", cam_from_ee1)?;
        let ee0_from_ee1 = cam_from_ee0.inverse() * cam_from_ee1;
        let r0 = cam_from_ee0.rotation.to_rotation_matrix().into_inner();
        let r_1_0 = ee0_from_ee1.rotation.to_rotation_matrix().into_inner();
        let t_1_0 = ee0_from_ee1.translation.vector;
        let big_g_0_1 = k * r0 * r_1_0 * r0.transpose() * k_inv;
        let g_0 = k * cam_from_ee0.translation.vector;
        let g_0_1 = k * r0 * t_1_0;
        Self::build(*k, k_inv, r0, big_g_0_1, g_0, g_0_1)
    }

    /// A path from its projective parameters (Eq. 1) and the initial orientation `R_0^F` that
    /// Eq. 7 needs (`V = K R_0^F U`). `R_1^0 = (R_0^F)ᵀ K⁻¹ G_0^1 K R_0^F` must be a rotation
    /// (to 1e-6), which it is when `G_0^1` was built as in Eq. 1 or Eq. 3 with the same `R_0^F`.
    /// This is how [`super::DualArmPlan`] builds the left path from the parameters derived by Eq. 3.
    pub fn from_params(
        k: &Matrix3<f64>,
        rot_cam_from_ee0: &Rotation3<f64>,
        big_g_0_1: &Matrix3<f64>,
        g_0: &Vector3<f64>,
        g_0_1: &Vector3<f64>,
    ) -> Result<Self> {
        let k_inv = check_k(k)?;
        check_finite("rotation R_0^F", rot_cam_from_ee0.matrix().iter())?;
        check_finite(
            "projective parameters G_0^1, g_0, g_0^1",
            big_g_0_1.iter().chain(g_0.iter()).chain(g_0_1.iter()),
        )?;
        Self::build(
            *k,
            k_inv,
            rot_cam_from_ee0.into_inner(),
            *big_g_0_1,
            *g_0,
            *g_0_1,
        )
    }

    fn build(
        k: Matrix3<f64>,
        k_inv: Matrix3<f64>,
        r0: Matrix3<f64>,
        big_g_0_1: Matrix3<f64>,
        g_0: Vector3<f64>,
        g_0_1: Vector3<f64>,
    ) -> Result<Self> {
        let r_1_0 = r0.transpose() * k_inv * big_g_0_1 * k * r0;
        let eigen = RotationEigen::new(&r_1_0).map_err(|e| ControlError::InvalidInput {
            what: "projective parameter G_0^1".into(),
            problem: format!("is not K R_0^F R (R_0^F)ᵀ K⁻¹ for a rotation R: {e}"),
        })?;
        let kc = k.map(|x| Complex::new(x, 0.0));
        let r0c = r0.map(|x| Complex::new(x, 0.0));
        let v = kc * r0c * eigen.eigenvectors;
        // V⁻¹ = U* (R_0^F)ᵀ K⁻¹ (U is unitary).
        let v_inv =
            eigen.eigenvectors.adjoint() * r0c.transpose() * k_inv.map(|x| Complex::new(x, 0.0));
        Ok(Self {
            k,
            k_inv,
            rot_cam_from_ee0: r0,
            big_g_0_1,
            g_0,
            g_0_1,
            eigen,
            v,
            v_inv,
        })
    }

    /// The intrinsic matrix K.
    pub fn k(&self) -> &Matrix3<f64> {
        &self.k
    }

    /// `G_0^1 = K R_0^F R_1^0 (R_0^F)ᵀ K⁻¹` (Eq. 1).
    pub fn big_g_0_1(&self) -> &Matrix3<f64> {
        &self.big_g_0_1
    }

    /// `g_0 = K t_0^F`, pixels·metres (Eq. 1).
    pub fn g_0(&self) -> &Vector3<f64> {
        &self.g_0
    }

    /// `g_0^1 = K R_0^F t_1^0 = K (t_1^F - t_0^F)` (Eq. 1).
    pub fn g_0_1(&self) -> &Vector3<f64> {
        &self.g_0_1
    }

    /// The eigen-decomposition `R_1^0 = U Λ(β) U*` used by Eq. 7 (axis in the initial
    /// end-effector frame).
    pub fn rotation_eigen(&self) -> &RotationEigen {
        &self.eigen
    }

    /// `V = K R_0^F U` of Eq. 7.
    pub fn v(&self) -> &Matrix3<Complex<f64>> {
        &self.v
    }

    /// `V⁻¹ = U* (R_0^F)ᵀ K⁻¹` of Eq. 7.
    pub fn v_inv(&self) -> &Matrix3<Complex<f64>> {
        &self.v_inv
    }

    /// `g_0^σ = σ g_0^1` (Eq. 6). Fails when σ is not in [0, 1].
    pub fn g_at(&self, sigma: f64) -> Result<Vector3<f64>> {
        check_sigma(sigma)?;
        Ok(sigma * self.g_0_1)
    }

    /// `G_0^σ = V Λ(σβ) V⁻¹` (Eq. 7), real part; equals `K R_0^F exp(σβ [u]×) (R_0^F)ᵀ K⁻¹`.
    /// `G_0^0 = I`, `G_0^1` = [`ProjectivePath::big_g_0_1`]. Fails when σ is not in [0, 1] or the
    /// imaginary part is not negligible (1e-9 relative; it is ~1e-16 for any valid path).
    pub fn big_g_at(&self, sigma: f64) -> Result<Matrix3<f64>> {
        check_sigma(sigma)?;
        let m = self.v * RotationEigen::lambda(sigma * self.eigen.angle_rad) * self.v_inv;
        let re = m.map(|z| z.re);
        let im = m.map(|z| z.im).amax();
        if im.is_nan() || im > MAX_IMAGINARY_REL * (1.0 + re.amax()) {
            return Err(ControlError::Singular {
                what: "interpolated projective matrix G_0^σ".into(),
                problem: format!("imaginary part {im:e} is not negligible at sigma {sigma}"),
            });
        }
        check_finite("interpolated projective matrix G_0^σ", re.iter())?;
        Ok(re)
    }

    /// The end-effector pose that the path corresponds to at σ: `R_σ^F = R_0^F exp(σβ [u]×)`,
    /// `t_σ^F = t_0^F + σ K⁻¹ g_0^1` (what Eq. 6-7 interpolate). Fails when σ is not in [0, 1].
    pub fn cam_from_ee_at(&self, sigma: f64) -> Result<Isometry3<f64>> {
        check_sigma(sigma)?;
        let rot = self.rot_cam_from_ee0 * self.eigen.rotation_at(sigma);
        let t = self.k_inv * (self.g_0 + sigma * self.g_0_1);
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot));
        Ok(Isometry3::from_parts(Translation3::from(t), q))
    }

    /// Eq. 8 (right line; the left line with the left path's own parameters): the image point
    /// and depth at σ of the point seen at `s0_px` (UNDISTORTED pixels) with depth `z0_m`:
    /// `z_σ [s_σ; 1] = G_0^σ (z_0 [s_0; 1] - g_0) + g_0 + g_0^σ`; `z_σ` is the third component.
    /// Fails when σ is not in [0, 1], an input is not finite, `z0_m <= 0`, or the point is
    /// behind the camera at σ (`z_σ` below `vservo_calib::MIN_DEPTH_M` = 1e-6 m).
    pub fn transfer(
        &self,
        sigma: f64,
        s0_px: Vector2<f64>,
        z0_m: f64,
    ) -> Result<(Vector2<f64>, f64)> {
        let big_g = self.big_g_at(sigma)?;
        transfer_eq8(&big_g, &self.g_0, &(sigma * self.g_0_1), sigma, s0_px, z0_m)
    }
}

/// `z_σ [s_σ; 1] = G (z_0 [s_0; 1] - g_0) + g_0 + g_σ` (the form shared by Eq. 1, 5 and 8), with
/// input checks and the depth check.
pub(crate) fn transfer_eq8(
    big_g: &Matrix3<f64>,
    g_0: &Vector3<f64>,
    g_sigma: &Vector3<f64>,
    sigma: f64,
    s0_px: Vector2<f64>,
    z0_m: f64,
) -> Result<(Vector2<f64>, f64)> {
    check_finite("initial image point s0_px", s0_px.iter())?;
    if !(z0_m.is_finite() && z0_m > 0.0) {
        return Err(ControlError::InvalidInput {
            what: "initial depth z0_m".into(),
            problem: format!("{z0_m} m must be finite and > 0"),
        });
    }
    let x0 = z0_m * Vector3::new(s0_px.x, s0_px.y, 1.0);
    let rhs = big_g * (x0 - g_0) + g_0 + g_sigma;
    let z = rhs.z;
    if !(z.is_finite() && z > MIN_DEPTH_M) {
        return Err(ControlError::InvalidInput {
            what: "planned point".into(),
            problem: format!("depth {z} m at sigma {sigma} is behind the camera"),
        });
    }
    let s = Vector2::new(rhs.x / z, rhs.y / z);
    check_finite("planned image point", s.iter())?;
    Ok((s, z))
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;
    use nalgebra::{Point3, Unit};
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn eq1_is_rigid_motion_of_points_fixed_on_the_ee() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let k = test_camera(false).k_matrix();
        for _ in 0..20 {
            let p0 = random_cam_from_ee(&mut rng);
            let p1 = random_cam_from_ee(&mut rng);
            let path = ProjectivePath::new(&k, &p0, &p1).unwrap();
            for q in ee_points() {
                let x0 = p0 * q;
                let x1 = p1 * q;
                // x1 = R0 R10 R0ᵀ (x0 - t0) + t0 + R0 t10 (the brief's derivation)
                let e01 = p0.inverse() * p1;
                let r0 = p0.rotation.to_rotation_matrix().into_inner();
                let r10 = e01.rotation.to_rotation_matrix().into_inner();
                let x1_formula = r0 * r10 * r0.transpose() * (x0.coords - p0.translation.vector)
                    + p0.translation.vector
                    + r0 * e01.translation.vector;
                assert!((x1_formula - x1.coords).amax() < 1e-12);
                // Eq. 1 at σ = 1 through transfer
                let s0 = (k * x0.coords).xy() / x0.z;
                let (s1, z1) = path.transfer(1.0, s0, x0.z).unwrap();
                let s1_true = (k * x1.coords).xy() / x1.z;
                assert!((s1 - s1_true).amax() < 1e-9, "{s1} vs {s1_true}");
                assert!((z1 - x1.z).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn boundary_values_of_eq6_eq7() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let k = test_camera(false).k_matrix();
        let path = ProjectivePath::new(
            &k,
            &random_cam_from_ee(&mut rng),
            &random_cam_from_ee(&mut rng),
        )
        .unwrap();
        assert!((path.big_g_at(0.0).unwrap() - Matrix3::identity()).amax() < 1e-12);
        let scale = path.big_g_0_1().amax();
        assert!((path.big_g_at(1.0).unwrap() - path.big_g_0_1()).amax() < 1e-12 * scale.max(1.0));
        assert_eq!(path.g_at(0.0).unwrap(), Vector3::zeros());
        assert_eq!(path.g_at(1.0).unwrap(), *path.g_0_1());
        // V V⁻¹ = I, and the analytic V⁻¹ equals the numeric inverse
        let vv = path.v() * path.v_inv();
        assert!((vv - Matrix3::identity().map(|x| Complex::new(x, 0.0))).camax() < 1e-12);
        let v_inv_num = path.v().try_inverse().unwrap();
        assert!((v_inv_num - path.v_inv()).camax() < 1e-12);
    }

    #[test]
    fn identity_motion_and_half_turn_have_no_nan() {
        let k = test_camera(false).k_matrix();
        let p0 = Isometry3::translation(0.05, -0.02, 1.2)
            * Isometry3::rotation(Vector3::new(0.2, 0.4, -0.1));
        let still = ProjectivePath::new(&k, &p0, &p0).unwrap();
        assert_eq!(still.rotation_eigen().angle_rad, 0.0);
        let g = still.big_g_at(0.37).unwrap();
        assert!((g - Matrix3::identity()).amax() < 1e-12);
        let (s, z) = still
            .transfer(0.37, Vector2::new(300.0, 200.0), 1.1)
            .unwrap();
        assert!((s - Vector2::new(300.0, 200.0)).amax() < 1e-9 && (z - 1.1).abs() < 1e-12);
        for angle in [std::f64::consts::PI, std::f64::consts::PI - 1e-10] {
            let turn = Isometry3::rotation(
                Unit::new_normalize(Vector3::new(0.1, 0.2, 1.0)).into_inner() * angle,
            );
            let p1 = p0 * turn;
            let path = ProjectivePath::new(&k, &p0, &p1).unwrap();
            for sigma in [0.0, 0.25, 0.5, 1.0] {
                let g = path.big_g_at(sigma).unwrap();
                assert!(g.iter().all(|x| x.is_finite()));
                let rel = p0.rotation.inverse() * path.cam_from_ee_at(sigma).unwrap().rotation;
                assert!((rel.angle() - sigma * angle).abs() < 1e-7);
            }
            let scale = path.big_g_0_1().amax();
            assert!((path.big_g_at(1.0).unwrap() - path.big_g_0_1()).amax() < 1e-12 * scale);
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let k = test_camera(false).k_matrix();
        let p0 = Isometry3::translation(0.0, 0.0, 1.0);
        // the end-effector ends behind the camera
        let p1 = Isometry3::translation(0.0, 0.0, -1.0);
        let path = ProjectivePath::new(&k, &p0, &p1).unwrap();
        let s0 = Vector2::new(320.0, 240.0);
        assert!(path.transfer(0.25, s0, 1.0).is_ok());
        assert!(path.transfer(0.5, s0, 1.0).is_err()); // z_σ = 0
        assert!(path.transfer(1.0, s0, 1.0).is_err());
        assert!(path.transfer(-0.1, s0, 1.0).is_err());
        assert!(path.transfer(f64::NAN, s0, 1.0).is_err());
        assert!(path.transfer(0.1, s0, 0.0).is_err());
        assert!(path.transfer(0.1, s0, f64::INFINITY).is_err());
        assert!(path
            .transfer(0.1, Vector2::new(f64::NAN, 0.0), 1.0)
            .is_err());
        let mut bad_k = k;
        bad_k[(2, 2)] = 2.0;
        assert!(ProjectivePath::new(&bad_k, &p0, &p1).is_err());
        assert!(ProjectivePath::new(&Matrix3::zeros(), &p0, &p1).is_err());
        let nan_pose = Isometry3::translation(f64::NAN, 0.0, 1.0);
        assert!(ProjectivePath::new(&k, &nan_pose, &p1).is_err());
        // G not a conjugated rotation
        let r0 = Rotation3::identity();
        let err = ProjectivePath::from_params(
            &k,
            &r0,
            &(2.0 * Matrix3::identity()),
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        assert!(err.is_err());
    }

    proptest! {
        /// Eq. 7 against Rodrigues: V Λ(σβ) V⁻¹ = K R_0^F exp(σβ [u]×) (R_0^F)ᵀ K⁻¹, β up to 3.1.
        #[test]
        fn eq7_matches_rodrigues(
            theta in 0.0f64..std::f64::consts::PI, phi in -3.2f64..3.2, beta in 0.0f64..3.1,
            r0 in prop::array::uniform3(-3.0f64..3.0), t0 in prop::array::uniform3(-0.3f64..0.3),
            dt in prop::array::uniform3(-0.3f64..0.3), sigma in 0.0f64..=1.0,
        ) {
            let k = test_camera(false).k_matrix();
            let k_inv = k.try_inverse().unwrap();
            let u = Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            let p0 = Isometry3::new(Vector3::new(t0[0], t0[1], 1.0 + t0[2]), Vector3::from(r0));
            let p1 = p0 * Isometry3::new(Vector3::from(dt), u * beta);
            let path = ProjectivePath::new(&k, &p0, &p1).unwrap();
            let r0m = p0.rotation.to_rotation_matrix().into_inner();
            let rod = Rotation3::from_axis_angle(&Unit::new_normalize(u), sigma * beta).into_inner();
            let expected = k * r0m * rod * r0m.transpose() * k_inv;
            let got = path.big_g_at(sigma).unwrap();
            let scale = 1.0 + expected.amax();
            prop_assert!((got - expected).amax() < 1e-10 * scale, "{got} vs {expected}");
        }

        /// Eq. 8 reproduces the projection of the rigidly interpolated end-effector (Eq. 6-7).
        #[test]
        fn eq8_matches_interpolated_pose(seed in 0u64..10_000, sigma in 0.0f64..=1.0) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let k = test_camera(false).k_matrix();
            let p0 = random_cam_from_ee(&mut rng);
            let p1 = random_cam_from_ee(&mut rng);
            let path = ProjectivePath::new(&k, &p0, &p1).unwrap();
            let ps = slerp_lerp(&p0, &p1, sigma);
            for q in ee_points() {
                let x0: Point3<f64> = p0 * q;
                let xs: Point3<f64> = ps * q;
                let s0 = (k * x0.coords).xy() / x0.z;
                let (s, z) = path.transfer(sigma, s0, x0.z).unwrap();
                prop_assert!((s - (k * xs.coords).xy() / xs.z).amax() < 1e-9);
                prop_assert!((z - xs.z).abs() < 1e-12);
            }
        }
    }
}
