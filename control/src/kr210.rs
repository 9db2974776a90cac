//! The KUKA KR 210 L150 arm (the robot of section V of uncalibrated-peg-in-hole).
//!
//! # Where the numbers come from and how exact they are
//!
//! Every origin, axis, limit and speed is that of the ROS-Industrial model
//! `kuka_kr210_support/urdf/kr210l150_macro.xacro` of `ros-industrial/kuka_experimental`
//! (`melodic-devel` at `e78bbd15`, macro last changed in `652600df`, the only KR 210 model merged
//! there), evaluated as in `docs/robots.md` of the repository, KR 210 §3-§6.
//!
//! * The offsets are **CAD-extracted, not nominal**: e.g. A1 sits (−2.62, +0.98) mm off the base
//!   origin, A2→A3 is 1.2499 m, and the file deviates from the round datasheet values (a1 0.350,
//!   c1 0.750, c2 1.250, c3 1.500, c4 0.230 m) by up to about 2.8 mm. They are printed with 5
//!   significant digits (0.1 mm or better), which is the precision assumed here.
//! * The tool frame is `tool0` (flange rotated +90° about y): its z axis points out of the flange.
//!   The checked-in `kr210l150.urdf` is stale (its tool0 has no rotation); the xacro is used.
//! * Joint zeros and signs are those of the URDF, **not** of the KUKA controller:
//!   `q_urdf = (−A1, A2 + 90°, A3 − 90°, −A4, A5, −A6)` with A1…A6 in KUKA's convention
//!   (`docs/robots.md`, KR 210 note 3). Convert before sending these angles to a KRC.
//! * Limits and speeds are the URDF's ("KR QUANTEC extra" datasheet per package.xml). The model
//!   has no acceleration limits.
//! * q = 0 is a wrist singularity (A4 and A6 collinear, Jacobian rank 5).

use nalgebra::{Isometry3, Unit, Vector3};

use crate::kinematics::{rpy_isometry, Joint, SerialChain};

/// `flange` in `link_6` (fixed joint `link_6-flange`), metres.
pub const LINK6_FROM_FLANGE_XYZ_M: [f64; 3] = [0.0375, 0.0, -0.00023924];

/// `tool0` in `flange`: a rotation of +90° about y (z out of the flange), no translation.
pub fn flange_from_tool0() -> Isometry3<f64> {
    rpy_isometry([0.0; 3], [0.0, std::f64::consts::FRAC_PI_2, 0.0])
}

/// One row of the joint table of `docs/robots.md`, KR 210 §3: name, origin xyz, axis, lower, upper (rad), speed (rad/s).
type JointRow = (&'static str, [f64; 3], Vector3<f64>, f64, f64, f64);

/// The 6-DOF KR 210 L150, base `base_link`, tool `tool0`; joints `joint_a1` … `joint_a6`.
pub fn kr210_l150() -> SerialChain {
    // (name, origin xyz in the parent link, axis, lower, upper, velocity), `docs/robots.md` KR 210 §3;
    // every origin rpy is zero.
    let deg = |d: f64| d.to_radians();
    let table: [JointRow; 6] = [
        (
            "joint_a1",
            [-0.00262, 0.00097586, 0.33099],
            Vector3::z(),
            deg(-185.0),
            deg(185.0),
            deg(123.0),
        ),
        (
            "joint_a2",
            [0.35277, -0.037476, 0.4192],
            Vector3::y(),
            deg(-45.0),
            deg(85.0),
            deg(115.0),
        ),
        (
            "joint_a3",
            [-9.8483e-05, -0.1475, 1.2499],
            Vector3::y(),
            deg(-210.0),
            deg(155.0 - 90.0),
            deg(112.0),
        ),
        (
            "joint_a4",
            [0.95795, 0.184, -0.055059],
            Vector3::x(),
            deg(-350.0),
            deg(350.0),
            deg(179.0),
        ),
        (
            "joint_a5",
            [0.542, 0.0, 0.0],
            Vector3::y(),
            deg(-125.0),
            deg(125.0),
            deg(172.0),
        ),
        (
            "joint_a6",
            [0.1925, 0.0, 0.0],
            Vector3::x(),
            deg(-350.0),
            deg(350.0),
            deg(219.0),
        ),
    ];
    let joints = table
        .iter()
        .map(
            |&(name, xyz, axis, lower_rad, upper_rad, max_velocity_rad_s)| Joint {
                name: name.into(),
                parent_from_joint: rpy_isometry(xyz, [0.0; 3]),
                axis: Unit::new_normalize(axis),
                lower_rad,
                upper_rad,
                max_velocity_rad_s,
            },
        )
        .collect();
    SerialChain {
        name: "kr210_l150".into(),
        joints,
        last_from_tool: rpy_isometry(LINK6_FROM_FLANGE_XYZ_M, [0.0; 3]) * flange_from_tool0(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn assert_position(p: &Isometry3<f64>, expected: [f64; 3], tol: f64) {
        let d = (p.translation.vector - Vector3::from(expected)).norm();
        assert!(d < tol, "{} vs {expected:?}: {d:e}", p.translation.vector);
    }

    #[test]
    fn fk_matches_docs_robots_kr210_section_6() {
        let chain = kr210_l150();
        let q0 = DVector::zeros(6);
        let poses = chain.link_poses(&q0).unwrap();
        let expected = [
            [-0.00262, 0.000976, 0.33099],
            [0.35015, -0.0365, 0.75019],
            [0.350052, -0.184, 2.00009],
            [1.308002, 0.0, 1.945031],
            [1.850002, 0.0, 1.945031],
            [2.042502, 0.0, 1.945031],
            [2.080002, 0.0, 1.944792],
        ];
        for (p, e) in poses.iter().zip(expected) {
            assert_position(p, e, 2e-6);
        }
        // tool0 z = +x_base, x = -z_base at q = 0
        let tool = poses[6].rotation;
        assert!((tool * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((tool * Vector3::x() + Vector3::z()).norm() < 1e-12);
        let q = DVector::from_vec(vec![0.3, -0.4, 0.5, 0.6, 0.7, 0.8]);
        assert_position(
            &chain.forward(&q).unwrap(),
            [1.420812, 0.528071, 1.557618],
            2e-6,
        );
    }

    #[test]
    fn jacobian_matches_finite_differences_and_rank() {
        let chain = kr210_l150();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let h = 1e-6;
        for _ in 0..20 {
            let q = DVector::from_iterator(
                6,
                chain.joints.iter().map(|j| {
                    let lo = j.lower_rad.max(-2.0);
                    let hi = j.upper_rad.min(2.0);
                    rng.gen_range(lo..hi)
                }),
            );
            let jac = chain.jacobian(&q).unwrap();
            for i in 0..6 {
                let (mut qp, mut qm) = (q.clone(), q.clone());
                qp[i] += h;
                qm[i] -= h;
                let tp = chain.forward(&qp).unwrap();
                let tm = chain.forward(&qm).unwrap();
                let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let c = jac.column(i);
                let err = (c.fixed_rows::<3>(0) - lin).norm() + (c.fixed_rows::<3>(3) - ang).norm();
                assert!(err < 1e-7, "joint {i} at {q}: {err:e}");
            }
        }
        let sv = |q: DVector<f64>| chain.jacobian(&q).unwrap().singular_values();
        let regular = sv(DVector::from_vec(vec![0.3, -0.4, 0.5, 0.6, 0.7, 0.8]));
        assert!(regular.min() > 1e-2, "{regular}");
        assert!(
            sv(DVector::zeros(6)).min() < 1e-9,
            "q = 0 is a wrist singularity"
        );
    }

    #[test]
    fn names_and_limits() {
        let chain = kr210_l150();
        assert_eq!(chain.dof(), 6);
        assert_eq!(chain.joints[2].name, "joint_a3");
        assert!((chain.upper_limits()[2] - 1.134464).abs() < 1e-6);
        assert!((chain.max_velocities()[5] - 3.822271).abs() < 1e-6);
    }
}
