//! The Yaskawa MOTOMAN SDA5F dual-arm robot (the robot of dual-arm-multicamera-ibvs, section 2.1).
//!
//! # Where the numbers come from and how exact they are
//!
//! All origins, axes, limits and speeds are those of the ROS-Industrial model
//! `motoman_sda5f_support` (`urdf/sda5f_macro.xacro` evaluated, identical to the checked-in
//! `urdf/sda5f.urdf`), commit `084492a4` of `ros-industrial/motoman`, which is reachable **only from
//! pull request #71, closed without being merged**; Yaskawa has never published an official model.
//! See `docs/robots.md` of the repository, SDA5F §1 and §3.
//!
//! * π/2 is the URDF's printed `1.5707963268` and π its `3.14159265359`.
//! * **The two `3.14` literals of the URDF are kept as `3.14`, not π** (`docs/robots.md`, SDA5F note 4): the yaw of
//!   `joint_3_e` and the pitch of the fixed `tool0` joint. Each is 1.59e-3 rad short of π, so tool0's
//!   z axis is tilted by 3.19e-3 rad at q = 0, and the zero-pose tool0 sits 0.9 mm away from the
//!   clean-π geometry. This reproduces the ROS model (and SDA5F §6 of `docs/robots.md`) exactly.
//! * The zero-angle convention has **not** been verified against a real controller (SDA5F note 9 of `docs/robots.md`:
//!   at q = 0 the forearms point up here, forward in another community model). Check the offsets
//!   before driving a real SDA5F with these angles.
//! * Limits and speeds are the URDF's (said to come from Yaskawa's datasheet, not checked).
//! * The torso (`torso_joint_b1`; `torso_joint_b2` is a mimic with no children) is held fixed at a
//!   given angle and folded into the first joint's origin, as the paper treats it. q = 0 is a
//!   singular pose (S/E and R/T coaxial): don't use it for Jacobian or IK work.

use nalgebra::{Unit, Vector3};

use crate::kinematics::{rpy_isometry, Joint, SerialChain};

/// π/2 as printed in the generated URDF.
#[allow(clippy::approx_constant)] // deliberately the URDF's printed value
const HALF_PI_URDF: f64 = 1.5707963268;
/// π as printed in the generated URDF (the arm macro's `pi`).
#[allow(clippy::approx_constant)] // deliberately the URDF's printed value
const PI_URDF: f64 = 3.14159265359;
/// The `3.14` literal of the URDF (joint_3_e yaw and tool0 pitch): deliberately not π.
#[allow(clippy::approx_constant)] // deliberately the URDF's literal, see the module doc
const URDF_LITERAL_3_14: f64 = 3.14;

/// Lower limit of the torso joint `torso_joint_b1`, radians (URDF).
pub const TORSO_LOWER_RAD: f64 = -2.957;
/// Upper limit of the torso joint `torso_joint_b1`, radians (URDF).
pub const TORSO_UPPER_RAD: f64 = 2.957;

/// The 7-DOF left arm of the SDA5F, base `base_link`, tool `arm_left_link_tool0`, with the torso
/// joint b1 held at `torso_rad` (not clamped or checked: the torso limits are
/// [`TORSO_LOWER_RAD`], [`TORSO_UPPER_RAD`]; a non-finite angle makes `forward` fail).
/// Joint order S, L, E, U, R, B, T (`arm_left_joint_1_s` … `arm_left_joint_7_t`).
pub fn left_arm(torso_rad: f64) -> SerialChain {
    arm(Side::Left, torso_rad)
}

/// The 7-DOF right arm of the SDA5F, base `base_link`, tool `arm_right_link_tool0`; the torso as
/// in [`left_arm`]. It mirrors the left arm through the base x–z plane for equal joint values.
pub fn right_arm(torso_rad: f64) -> SerialChain {
    arm(Side::Right, torso_rad)
}

/// One row of the joint table of `docs/robots.md`, SDA5F §3: name suffix, origin xyz, origin rpy, axis sign (of z),
/// lower, upper (rad), velocity limit (rad/s).
type JointRow = (&'static str, [f64; 3], [f64; 3], f64, f64, f64, f64);

#[derive(Clone, Copy)]
enum Side {
    Left,
    Right,
}

fn arm(side: Side, torso_rad: f64) -> SerialChain {
    // The macro's `reflect`: +1 left, -1 right. It flips the shoulder y offset, the shoulder rpy
    // and the axis sign of joints 1, 3, 5 and 7.
    let (label, reflect) = match side {
        Side::Left => ("left", 1.0),
        Side::Right => ("right", -1.0),
    };
    let base_from_torso = rpy_isometry([0.045, 0.0, 0.7296], [0.0, 0.0, 0.0])
        * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), torso_rad);
    let shoulder_rpy = match side {
        Side::Left => [-HALF_PI_URDF, 0.0, 0.0],
        Side::Right => [HALF_PI_URDF, PI_URDF, 0.0],
    };
    let z = |sign: f64| Unit::new_unchecked(Vector3::new(0.0, 0.0, sign));
    // (suffix, xyz, rpy, axis, lower, upper, velocity) from `docs/robots.md` SDA5F §3.
    let table: [JointRow; 7] = [
        (
            "1_s",
            [0.150, 0.101 * reflect, 0.1704],
            shoulder_rpy,
            reflect,
            -1.57,
            4.71,
            3.48,
        ),
        (
            "2_l",
            [0.0195, 0.0, 0.142],
            [-HALF_PI_URDF, 0.0, -HALF_PI_URDF],
            1.0,
            -1.90,
            1.90,
            3.48,
        ),
        (
            "3_e",
            [0.0, -0.165, -0.0195],
            [-HALF_PI_URDF, 0.0, URDF_LITERAL_3_14],
            reflect,
            -2.95,
            2.95,
            3.48,
        ),
        (
            "4_u",
            [-0.085, 0.017, 0.105],
            [-HALF_PI_URDF, 0.0, 0.0],
            1.0,
            -1.57,
            2.00,
            3.48,
        ),
        (
            "5_r",
            [-0.134, -0.060, -0.017],
            [-HALF_PI_URDF, 0.0, -HALF_PI_URDF],
            reflect,
            -3.13,
            3.13,
            3.48,
        ),
        (
            "6_b",
            [0.0, 0.015, -0.136],
            [0.0, HALF_PI_URDF, -HALF_PI_URDF],
            1.0,
            -1.90,
            1.90,
            4.00,
        ),
        (
            "7_t",
            [0.148, 0.0, 0.015],
            [-HALF_PI_URDF, 0.0, HALF_PI_URDF],
            reflect,
            -3.13,
            3.13,
            6.10,
        ),
    ];
    let joints = table
        .iter()
        .enumerate()
        .map(
            |(i, &(suffix, xyz, rpy, axis_sign, lower_rad, upper_rad, max_velocity_rad_s))| {
                let origin = rpy_isometry(xyz, rpy);
                Joint {
                    name: format!("arm_{label}_joint_{suffix}"),
                    parent_from_joint: if i == 0 {
                        base_from_torso * origin
                    } else {
                        origin
                    },
                    axis: z(axis_sign),
                    lower_rad,
                    upper_rad,
                    max_velocity_rad_s,
                }
            },
        )
        .collect();
    SerialChain {
        name: format!("sda5f_arm_{label}"),
        joints,
        last_from_tool: rpy_isometry([0.0, 0.0, -0.05], [0.0, URDF_LITERAL_3_14, 0.0]),
    }
}

#[cfg(test)]
#[allow(clippy::approx_constant)] // expected values are the printed numbers of docs/robots.md
mod tests {
    use super::*;
    use nalgebra::{DVector, Isometry3, Matrix3, Vector3};
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    fn q_regular() -> DVector<f64> {
        DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    }

    fn assert_position(pose: &Isometry3<f64>, expected: [f64; 3], tol: f64) {
        let d = pose.translation.vector - Vector3::from(expected);
        assert!(
            d.norm() < tol,
            "position {:?} expected {:?} (|d| = {:e})",
            pose.translation.vector,
            expected,
            d.norm()
        );
    }

    #[test]
    fn fk_at_zero_matches_docs_robots_sda5f_section_6() {
        let q = DVector::zeros(7);
        let left = left_arm(0.0);
        let right = right_arm(0.0);
        let lt = left.forward(&q).unwrap();
        let rt = right.forward(&q).unwrap();
        assert_position(&lt, [0.195000, 0.573881, 1.452737], 1e-5);
        assert_position(&rt, [0.195000, -0.573881, 1.452737], 1e-5);
        let (r, p, y) = lt.rotation.euler_angles();
        assert!(
            r.abs() < 1e-5 && (p + 0.003185).abs() < 1e-5 && (y + 1.570796).abs() < 1e-5,
            "left rpy {r} {p} {y}"
        );
        let (r, p, y) = rt.rotation.euler_angles();
        assert!(
            r.abs() < 1e-5 && (p + 0.003185).abs() < 1e-5 && (y - 1.570796).abs() < 1e-5,
            "right rpy {r} {p} {y}"
        );
        // joint frame origins (left arm table; right arm x differs for 2_l, 4_u, 6_b)
        let expected_left = [
            [0.195, 0.101, 0.900],
            [0.2145, 0.243, 0.900],
            [0.195, 0.408, 0.900],
            [0.178, 0.513135, 0.984833],
            [0.195, 0.573349, 1.118737],
            [0.210, 0.573565, 1.254737],
            [0.195, 0.573801, 1.402737],
            [0.195, 0.573881, 1.452737],
        ];
        let right_x = [0.195, 0.1755, 0.195, 0.212, 0.195, 0.180, 0.195, 0.195];
        let lp = left.link_poses(&q).unwrap();
        let rp = right.link_poses(&q).unwrap();
        for i in 0..8 {
            assert_position(&lp[i], expected_left[i], 1e-5);
            let e = expected_left[i];
            assert_position(&rp[i], [right_x[i], -e[1], e[2]], 1e-5);
        }
        // link_7_t z axis points down into the arm, tool0 z up
        assert!((lp[6].rotation * Vector3::z() + Vector3::z()).norm() < 1e-2);
        assert!((lt.rotation * Vector3::z() - Vector3::z()).norm() < 1e-2);
    }

    #[test]
    fn fk_at_regular_pose_matches_docs_robots_sda5f_section_6() {
        let q = q_regular();
        assert_position(
            &left_arm(0.0).forward(&q).unwrap(),
            [0.560725, 0.738203, 1.280917],
            1e-5,
        );
        assert_position(
            &right_arm(0.0).forward(&q).unwrap(),
            [0.560725, -0.738203, 1.280917],
            1e-5,
        );
    }

    #[test]
    fn torso_quarter_turn_matches_docs_robots_sda5f_section_6() {
        let q = DVector::zeros(7);
        assert_position(
            &left_arm(FRAC_PI_2).forward(&q).unwrap(),
            [-0.528881, 0.150, 1.452737],
            1e-5,
        );
        assert_position(
            &right_arm(FRAC_PI_2).forward(&q).unwrap(),
            [0.618881, 0.150, 1.452737],
            1e-5,
        );
    }

    #[test]
    fn jacobian_has_rank_6_at_regular_pose_and_is_singular_at_zero() {
        for chain in [left_arm(0.0), right_arm(0.0)] {
            let sv = chain.jacobian(&q_regular()).unwrap().singular_values();
            let smallest = sv.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!(smallest > 1e-2, "{}: singular values {sv}", chain.name);
            let sv0 = chain
                .jacobian(&DVector::zeros(7))
                .unwrap()
                .singular_values();
            let smallest0 = sv0.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!(
                smallest0 < 1e-3,
                "{}: q = 0 should be (numerically) singular: {sv0}",
                chain.name
            );
        }
    }

    #[test]
    fn torso_non_finite_is_an_error_not_nan() {
        assert!(left_arm(f64::NAN).forward(&DVector::zeros(7)).is_err());
    }

    #[test]
    fn names_dof_and_limits() {
        let r = right_arm(0.0);
        assert_eq!(r.dof(), 7);
        assert_eq!(r.joints[0].name, "arm_right_joint_1_s");
        assert_eq!(r.joints[6].name, "arm_right_joint_7_t");
        assert_eq!(left_arm(0.0).lower_limits(), r.lower_limits());
        assert_eq!(r.max_velocities()[5], 4.0);
        assert_eq!(r.upper_limits()[0], 4.71);
    }

    /// Central finite differences of `forward`: linear part from the position, angular part from
    /// the log map of the rotation difference R(q+h) R(q-h)ᵀ (spatial angular velocity).
    fn jacobian_fd(chain: &SerialChain, q: &DVector<f64>, h: f64) -> nalgebra::Matrix6xX<f64> {
        let mut jac = nalgebra::Matrix6xX::zeros(chain.dof());
        for i in 0..chain.dof() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[i] += h;
            qm[i] -= h;
            let tp = chain.forward(&qp).unwrap();
            let tm = chain.forward(&qm).unwrap();
            let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        jac
    }

    fn q_in_limits(u: &[f64]) -> DVector<f64> {
        let chain = left_arm(0.0);
        DVector::from_iterator(
            7,
            chain
                .joints
                .iter()
                .zip(u)
                .map(|(j, &t)| j.lower_rad + t * (j.upper_rad - j.lower_rad)),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn jacobian_matches_finite_differences(
            u in prop::collection::vec(0.0f64..1.0, 7), torso in -1.0f64..1.0, right in any::<bool>())
        {
            let chain = if right { right_arm(torso) } else { left_arm(torso) };
            let q = q_in_limits(&u);
            let analytic = chain.jacobian(&q).unwrap();
            let fd = jacobian_fd(&chain, &q, 1e-6);
            let err = (analytic.clone() - fd).abs().max();
            prop_assert!(err < 1e-7, "{}: max |J - J_fd| = {err:e} at q = {q}", chain.name);
        }

        #[test]
        fn arms_mirror_through_base_xz_plane(u in prop::collection::vec(0.0f64..1.0, 7), torso in -0.5f64..0.5) {
            let q = q_in_limits(&u);
            let lt = left_arm(torso).forward(&q).unwrap();
            let rt = right_arm(-torso).forward(&q).unwrap();
            let m = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
            let lp = lt.translation.vector;
            let rp = rt.translation.vector;
            prop_assert!((lp - m * rp).norm() < 1e-9, "left {lp} right {rp}");
            let lr = lt.rotation.to_rotation_matrix().into_inner();
            let rr = rt.rotation.to_rotation_matrix().into_inner();
            prop_assert!((lr - m * rr * m).norm() < 1e-9, "left {lr} right {rr}");
        }
    }
}
