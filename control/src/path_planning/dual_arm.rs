//! Dual-arm coordination of the projective paths: Eq. 3-5 of dual-arm-multicamera-ibvs.

use nalgebra::{Isometry3, Matrix3, Vector2, Vector3};

use super::projective_path::{check_k, check_pose, check_sigma, transfer_eq8, ProjectivePath};
use crate::error::Result;

/// The relative projective parameters of the two end-effectors (Eq. 3 of
/// dual-arm-multicamera-ibvs):
/// * `G_R^L = K R_L0^F R_R0^L0 R_L1^R1 (R_L0^F)ᵀ K⁻¹`,
/// * `g_R0^L0 = K R_R0^F t_L0^R0`, `g_R1^L1 = K R_R1^F t_L1^R1`,
///
/// where `R_B^A, t_B^A` is the pose of frame B in frame A (`a_from_b`).
#[derive(Debug, Clone, PartialEq)]
pub struct RelativeParams {
    /// `G_R^L`.
    pub big_g_r_l: Matrix3<f64>,
    /// `g_R0^L0 = K (t_L0^F - t_R0^F)`.
    pub g_r0_l0: Vector3<f64>,
    /// `g_R1^L1 = K (t_L1^F - t_R1^F)`.
    pub g_r1_l1: Vector3<f64>,
}

impl RelativeParams {
    /// The relative parameters from the four `cam_from_ee` poses, with the paper's factors
    /// literally (Eq. 3). Fails on a bad `K` or non-finite poses.
    pub fn new(
        k: &Matrix3<f64>,
        cam_from_right0: &Isometry3<f64>,
        cam_from_right1: &Isometry3<f64>,
        cam_from_left0: &Isometry3<f64>,
        cam_from_left1: &Isometry3<f64>,
    ) -> Result<Self> {
        let k_inv = check_k(k)?;
        check_pose("cam_from_right0", cam_from_right0)?;
        check_pose("cam_from_right1", cam_from_right1)?;
        check_pose("cam_from_left0", cam_from_left0)?;
        check_pose("cam_from_left1", cam_from_left1)?;
        let rot = |p: &Isometry3<f64>| p.rotation.to_rotation_matrix().into_inner();
        let right0_from_left0 = cam_from_right0.inverse() * cam_from_left0;
        let right1_from_left1 = cam_from_right1.inverse() * cam_from_left1;
        let r_l0_f = rot(cam_from_left0);
        let r_r0_l0 = rot(&right0_from_left0).transpose();
        let r_l1_r1 = rot(&right1_from_left1);
        Ok(Self {
            big_g_r_l: k * r_l0_f * r_r0_l0 * r_l1_r1 * r_l0_f.transpose() * k_inv,
            g_r0_l0: k * rot(cam_from_right0) * right0_from_left0.translation.vector,
            g_r1_l1: k * rot(cam_from_right1) * right1_from_left1.translation.vector,
        })
    }

    /// Eq. 3: the left arm's projective parameters from the right arm's,
    /// `(G_L0^L1, g_L0, g_L0^L1) = (G_R0^R1 G_R^L, g_R0 + g_R0^L0, g_R0^R1 + g_R1^L1 - g_R0^L0)`.
    pub fn left_params(
        &self,
        right: &ProjectivePath,
    ) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
        (
            right.big_g_0_1() * self.big_g_r_l,
            right.g_0() + self.g_r0_l0,
            right.g_0_1() + self.g_r1_l1 - self.g_r0_l0,
        )
    }
}

/// The coordinated plan of both end-effectors seen by one fixed camera (section 3 of
/// dual-arm-multicamera-ibvs).
///
/// Convention (vservo's reading of Eq. 3-5): the right path is planned from its poses (Eq. 1,
/// 6-7); the left arm's projective parameters are DERIVED from the right arm's through Eq. 3 and
/// interpolated with Eq. 6-7 with the SAME σ (one σ drives both arms: time synchronisation).
/// Both boundary conditions hold for both arms. Because the Eq. 3 identities are exact, the left
/// path equals planning the left arm directly from its own poses (for any motion, in particular
/// a rigid relative one). Eq. 5 as printed is NOT used: see [`DualArmPlan::eq5_literal_left`].
///
/// What the plan does not do: it does not keep the relative pose constant at intermediate σ when
/// the arms rotate. Both rotations are interpolated about fixed axes and stay consistent (for a
/// constant relative rotation `R_L^R`, `R_Lσ = R_Rσ R_L^R` at every σ), but both origins move on
/// straight lines, so a constant lever arm `c = t_L^R` is carried along the chord
/// `R_R0 (I + σ (R_R1^R0 - I)) c` instead of the arc `R_R0 exp(σβ[u]×) c`.
#[derive(Debug, Clone, PartialEq)]
pub struct DualArmPlan {
    right: ProjectivePath,
    left: ProjectivePath,
    relative: RelativeParams,
}

impl DualArmPlan {
    /// Plans both arms from their initial and final `cam_from_ee` poses (right path by Eq. 1,
    /// relative parameters by Eq. 3, left path derived by Eq. 3 with the left initial orientation
    /// `R_L0^F` for its Eq. 7 basis `V_L = K R_L0^F U_L`). Fails on a bad `K` or non-finite poses.
    pub fn new(
        k: &Matrix3<f64>,
        cam_from_right0: &Isometry3<f64>,
        cam_from_right1: &Isometry3<f64>,
        cam_from_left0: &Isometry3<f64>,
        cam_from_left1: &Isometry3<f64>,
    ) -> Result<Self> {
        let right = ProjectivePath::new(k, cam_from_right0, cam_from_right1)?;
        let relative = RelativeParams::new(
            k,
            cam_from_right0,
            cam_from_right1,
            cam_from_left0,
            cam_from_left1,
        )?;
        let (big_g, g_0, g_0_1) = relative.left_params(&right);
        let left = ProjectivePath::from_params(
            k,
            &cam_from_left0.rotation.to_rotation_matrix(),
            &big_g,
            &g_0,
            &g_0_1,
        )?;
        Ok(Self {
            right,
            left,
            relative,
        })
    }

    /// The right arm's path.
    pub fn right(&self) -> &ProjectivePath {
        &self.right
    }

    /// The left arm's path (parameters derived by Eq. 3).
    pub fn left(&self) -> &ProjectivePath {
        &self.left
    }

    /// The relative projective parameters (Eq. 3).
    pub fn relative(&self) -> &RelativeParams {
        &self.relative
    }

    /// The left line of Eq. 5 (= Eq. 8) AS PRINTED in the paper, kept to document its problem:
    /// `z [s; 1] = G_R0^Rσ G_R^L (z_0 [s_0; 1] - g_R0 - g_R0^L0) + g_R0 + g_R0^Rσ + g_R1^L1`.
    /// It interpolates only the right arm's parameters and keeps the relative ones at their final
    /// values, so at σ = 0 it places the left end-effector at rotation `R_R0^F (R_R1^F)ᵀ R_L1^F`
    /// and origin `t_R0^F + R_R1^F t_L1^R1` instead of `(R_L0^F, t_L0^F)`: it reproduces the
    /// initial left features only when the relative pose is unchanged AND the right arm does not
    /// rotate (σ = 1 is always right). Inputs and errors as [`ProjectivePath::transfer`].
    pub fn eq5_literal_left(
        &self,
        sigma: f64,
        s0_px: Vector2<f64>,
        z0_m: f64,
    ) -> Result<(Vector2<f64>, f64)> {
        check_sigma(sigma)?;
        let big_g = self.right.big_g_at(sigma)? * self.relative.big_g_r_l;
        let g_0 = self.right.g_0() + self.relative.g_r0_l0;
        // transfer_eq8 adds g_0 back: g_R0 + g_R0^L0 + (g_R0^Rσ + g_R1^L1 - g_R0^L0)
        let g_sigma = self.right.g_at(sigma)? + self.relative.g_r1_l1 - self.relative.g_r0_l0;
        transfer_eq8(&big_g, &g_0, &g_sigma, sigma, s0_px, z0_m)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;
    use nalgebra::Point3;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn px(k: &Matrix3<f64>, x: &Point3<f64>) -> Vector2<f64> {
        (k * x.coords).xy() / x.z
    }

    proptest! {
        /// The Eq. 3 identities hold exactly with the a_from_b convention.
        #[test]
        fn eq3_identities_hold_for_random_poses(seed in 0u64..100_000) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let k = test_camera(false).k_matrix();
            let (r0, r1, l0, l1) = (
                random_cam_from_ee(&mut rng),
                random_cam_from_ee(&mut rng),
                random_cam_from_ee(&mut rng),
                random_cam_from_ee(&mut rng),
            );
            let right = ProjectivePath::new(&k, &r0, &r1).unwrap();
            let left_direct = ProjectivePath::new(&k, &l0, &l1).unwrap();
            let rel = RelativeParams::new(&k, &r0, &r1, &l0, &l1).unwrap();
            let (g, g0, g01) = rel.left_params(&right);
            let scale = 1.0 + left_direct.big_g_0_1().amax();
            prop_assert!((g - left_direct.big_g_0_1()).amax() < 1e-12 * scale);
            prop_assert!((g0 - left_direct.g_0()).amax() < 1e-9);
            prop_assert!((g01 - left_direct.g_0_1()).amax() < 1e-9);
        }
    }

    /// A generic case: both arms move and rotate, the relative pose changes.
    fn generic_poses() -> [Isometry3<f64>; 4] {
        [
            Isometry3::new(Vector3::new(0.12, 0.05, 1.1), Vector3::new(0.3, -0.4, 0.2)),
            Isometry3::new(
                Vector3::new(-0.05, -0.02, 1.0),
                Vector3::new(-0.2, 0.3, 0.5),
            ),
            Isometry3::new(
                Vector3::new(-0.15, 0.08, 1.3),
                Vector3::new(-0.1, 0.5, -0.3),
            ),
            Isometry3::new(Vector3::new(0.03, 0.01, 1.05), Vector3::new(0.1, -0.2, 0.6)),
        ]
    }

    #[test]
    fn eq5_literal_misses_initial_left_features() {
        let k = test_camera(false).k_matrix();
        let [r0, r1, l0, l1] = generic_poses();
        let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
        let mut worst0 = 0.0f64;
        for q in ee_points() {
            let (x0, x1) = (l0 * q, l1 * q);
            let (s, _) = plan.eq5_literal_left(0.0, px(&k, &x0), x0.z).unwrap();
            worst0 = worst0.max((s - px(&k, &x0)).norm());
            // σ = 1 is right
            let (s1, z1) = plan.eq5_literal_left(1.0, px(&k, &x0), x0.z).unwrap();
            assert!((s1 - px(&k, &x1)).norm() < 1e-9 && (z1 - x1.z).abs() < 1e-12);
            // the σ = 0 pose predicted above: R_R0 R_R1ᵀ R_L1, t_R0 + R_R1 t_L1^R1
            let rot = r0.rotation * r1.rotation.inverse() * l1.rotation;
            let t = r0.translation.vector + (l1.translation.vector - r1.translation.vector);
            let x_pred = rot * q + t;
            assert!((s - px(&k, &x_pred)).norm() < 1e-9);
            // vservo's derived left path satisfies σ = 0
            let (sd, zd) = plan.left().transfer(0.0, px(&k, &x0), x0.z).unwrap();
            assert!((sd - px(&k, &x0)).norm() < 1e-9 && (zd - x0.z).abs() < 1e-12);
        }
        println!("Eq. 5 literal, generic case: worst sigma = 0 discrepancy {worst0:.1} px");
        assert!(worst0 > 1.0, "discrepancy {worst0} px");
    }

    #[test]
    fn eq5_literal_is_right_for_translating_right_arm_and_constant_relative_pose() {
        let k = test_camera(false).k_matrix();
        let r0 = Isometry3::new(Vector3::new(0.12, 0.05, 1.1), Vector3::new(0.3, -0.4, 0.2));
        let r1 = Isometry3::translation(-0.2, -0.05, -0.1) * r0; // pure translation
        let offset = Isometry3::new(Vector3::new(-0.25, 0.03, 0.1), Vector3::new(0.1, 0.7, -0.2));
        let (l0, l1) = (r0 * offset, r1 * offset);
        let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
        for sigma in [0.0, 0.3, 0.7, 1.0] {
            for q in ee_points() {
                let x0 = l0 * q;
                let (s, _) = plan.eq5_literal_left(sigma, px(&k, &x0), x0.z).unwrap();
                let (sd, _) = plan.left().transfer(sigma, px(&k, &x0), x0.z).unwrap();
                assert!((s - sd).norm() < 1e-9, "sigma {sigma}: {s} vs {sd}");
            }
        }
        // ...but as soon as the right arm rotates, σ = 0 is off even with a constant relative pose
        let r1_rot = r1 * Isometry3::rotation(Vector3::new(0.0, 0.0, 0.4));
        let l1_rot = r1_rot * offset;
        let plan = DualArmPlan::new(&k, &r0, &r1_rot, &l0, &l1_rot).unwrap();
        let x0 = l0 * ee_points()[0];
        let (s, _) = plan.eq5_literal_left(0.0, px(&k, &x0), x0.z).unwrap();
        let gap = (s - px(&k, &x0)).norm();
        println!(
            "Eq. 5 literal, rotating right arm, constant relative pose: {gap:.1} px at sigma 0"
        );
        assert!(gap > 1.0);
    }

    #[test]
    fn rigid_relative_motion_left_equals_direct_planning() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let k = test_camera(false).k_matrix();
        for _ in 0..20 {
            let r0 = random_cam_from_ee(&mut rng);
            let r1 = random_cam_from_ee(&mut rng);
            let offset =
                Isometry3::new(Vector3::new(-0.2, 0.05, 0.05), Vector3::new(0.2, -0.5, 0.3));
            let (l0, l1) = (r0 * offset, r1 * offset);
            let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
            let direct = ProjectivePath::new(&k, &l0, &l1).unwrap();
            for i in 0..=10 {
                let sigma = i as f64 / 10.0;
                for q in ee_points() {
                    let x0 = l0 * q;
                    let (a, za) = plan.left().transfer(sigma, px(&k, &x0), x0.z).unwrap();
                    let (b, zb) = direct.transfer(sigma, px(&k, &x0), x0.z).unwrap();
                    assert!((a - b).norm() < 1e-6, "sigma {sigma}: {a} vs {b}");
                    assert!((za - zb).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn derived_left_equals_direct_planning_for_any_motion() {
        let k = test_camera(false).k_matrix();
        let [r0, r1, l0, l1] = generic_poses();
        let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
        let direct = ProjectivePath::new(&k, &l0, &l1).unwrap();
        for i in 0..=8 {
            let sigma = i as f64 / 8.0;
            let a = plan.left().cam_from_ee_at(sigma).unwrap();
            let b = direct.cam_from_ee_at(sigma).unwrap();
            let (dr, dt) = pose_gap(&a, &b);
            assert!(dr < 1e-9 && dt < 1e-9);
        }
    }

    /// Documents the chord effect: with a rigid relative motion the relative ROTATION stays
    /// constant along the plan, the relative position follows the chord formula.
    #[test]
    fn rigid_relative_motion_keeps_relative_rotation_and_follows_the_chord() {
        let k = test_camera(false).k_matrix();
        let r0 = Isometry3::new(Vector3::new(0.1, 0.0, 1.2), Vector3::new(0.2, -0.3, 0.1));
        let r1 = Isometry3::new(Vector3::new(-0.1, 0.05, 1.0), Vector3::new(-0.3, 0.4, 0.6));
        let offset = Isometry3::new(Vector3::new(-0.3, 0.0, 0.0), Vector3::zeros());
        let (l0, l1) = (r0 * offset, r1 * offset);
        let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
        let c = offset.translation.vector;
        let r_1_0 = (r0.rotation.inverse() * r1.rotation)
            .to_rotation_matrix()
            .into_inner();
        let mut worst_mm = 0.0f64;
        for i in 0..=10 {
            let sigma = i as f64 / 10.0;
            let right = plan.right().cam_from_ee_at(sigma).unwrap();
            let left = plan.left().cam_from_ee_at(sigma).unwrap();
            let rel = right.inverse() * left;
            assert!((rel.rotation.inverse() * offset.rotation).angle() < 1e-9);
            let chord = r0.rotation.to_rotation_matrix().into_inner()
                * (Matrix3::identity() + sigma * (r_1_0 - Matrix3::identity()))
                * c;
            let got = left.translation.vector - right.translation.vector;
            assert!((got - chord).norm() < 1e-9);
            worst_mm = worst_mm.max(1e3 * (rel.translation.vector - c).norm());
        }
        println!("relative position drift of a 0.3 m lever over the plan: {worst_mm:.1} mm");
        assert!(worst_mm > 1.0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let k = test_camera(false).k_matrix();
        let [r0, r1, l0, l1] = generic_poses();
        let nan = Isometry3::translation(0.0, f64::NAN, 1.0);
        assert!(DualArmPlan::new(&k, &r0, &r1, &l0, &nan).is_err());
        assert!(DualArmPlan::new(&Matrix3::zeros(), &r0, &r1, &l0, &l1).is_err());
        let plan = DualArmPlan::new(&k, &r0, &r1, &l0, &l1).unwrap();
        assert!(plan
            .eq5_literal_left(1.5, Vector2::new(300.0, 200.0), 1.0)
            .is_err());
        assert!(plan
            .eq5_literal_left(0.5, Vector2::new(300.0, 200.0), -1.0)
            .is_err());
    }
}
