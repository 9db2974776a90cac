//! URDF-like serial chains of revolute joints: forward kinematics, link frames and the geometric
//! Jacobian.
//!
//! Conventions (those of URDF): a joint's `parent_from_joint` is its `origin` (xyz in metres, rpy in
//! radians with R = Rz(yaw)·Ry(pitch)·Rx(roll)) expressed in the parent link frame; the joint then
//! rotates its child link by `q_i` about `axis`, given in the joint (= child link) frame. So
//! `parent_from_child(q_i) = parent_from_joint · Rot(axis, q_i)` and
//! `base_from_tool(q) = Π_i parent_from_child_i(q_i) · last_from_tool`.

use nalgebra::{DVector, Isometry3, Matrix6xX, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_vector, ControlError, Result};

/// The rigid transform of a URDF `<origin xyz=".." rpy=".."/>`: translation `xyz` (m) and rotation
/// R = Rz(yaw)·Ry(pitch)·Rx(roll) with `rpy = [roll, pitch, yaw]` (rad).
pub fn rpy_isometry(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// One revolute joint of a [`SerialChain`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// Joint name (as in the URDF).
    pub name: String,
    /// The joint origin: the joint frame in its parent link frame (URDF `origin`, see
    /// [`rpy_isometry`]). For the first joint the parent is the chain's base frame, and any fixed
    /// prefix (e.g. a torso held at a given angle) is folded into it.
    pub parent_from_joint: Isometry3<f64>,
    /// Rotation axis in the joint frame (unit vector).
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit, radians (`-∞` for a joint without limits, e.g. a URDF
    /// `continuous` joint; [`crate::SafetyLayer`] and the joint-limit cost need finite limits).
    pub lower_rad: f64,
    /// Upper position limit, radians (`+∞` for a joint without limits).
    pub upper_rad: f64,
    /// Velocity limit (absolute value), rad/s (`+∞` when the URDF gives none).
    pub max_velocity_rad_s: f64,
}

/// A serial chain of revolute joints from a base frame to a tool frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SerialChain {
    /// Chain name (e.g. "sda5f_arm_right").
    pub name: String,
    /// The joints from the base to the last link.
    pub joints: Vec<Joint>,
    /// The tool frame in the last link frame (a fixed joint).
    pub last_from_tool: Isometry3<f64>,
}

impl SerialChain {
    /// Number of joints (degrees of freedom).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Checks that `q` has one finite entry per joint.
    pub fn check_positions(&self, q: &DVector<f64>) -> Result<()> {
        check_vector(
            &format!("joint positions q of chain {}", self.name),
            q,
            self.dof(),
        )
    }

    /// Checks `q` as [`SerialChain::check_positions`] and that every joint is within its limits
    /// (inclusive), naming the first joint outside.
    pub fn check_limits(&self, q: &DVector<f64>) -> Result<()> {
        self.check_positions(q)?;
        for (joint, &value_rad) in self.joints.iter().zip(q.iter()) {
            if value_rad < joint.lower_rad || value_rad > joint.upper_rad {
                return Err(ControlError::OutsideLimits {
                    joint: joint.name.clone(),
                    value_rad,
                    lower_rad: joint.lower_rad,
                    upper_rad: joint.upper_rad,
                });
            }
        }
        Ok(())
    }

    /// The frame of every joint (its child link, rotated by `q_i`) in the base frame, followed by
    /// the tool frame: `dof() + 1` poses `base_from_joint_i`, the last one `base_from_tool`.
    /// The origin of frame `i` lies on joint `i`'s axis. Useful for drawing the arm.
    pub fn link_poses(&self, q: &DVector<f64>) -> Result<Vec<Isometry3<f64>>> {
        self.check_positions(q)?;
        let mut poses = Vec::with_capacity(self.dof() + 1);
        let mut base_from_link = Isometry3::identity();
        for (joint, &qi) in self.joints.iter().zip(q.iter()) {
            base_from_link = base_from_link
                * joint.parent_from_joint
                * UnitQuaternion::from_axis_angle(&joint.axis, qi);
            poses.push(base_from_link);
        }
        poses.push(base_from_link * self.last_from_tool);
        let finite = poses.iter().all(|p| {
            p.translation.vector.iter().all(|x| x.is_finite())
                && p.rotation.coords.iter().all(|x| x.is_finite())
        });
        if !finite {
            return Err(ControlError::NonFinite {
                what: format!("forward kinematics of chain {}", self.name),
            });
        }
        Ok(poses)
    }

    /// Forward kinematics: `base_from_tool(q)`. Fails on a `q` of the wrong length or with a
    /// non-finite entry.
    pub fn forward(&self, q: &DVector<f64>) -> Result<Isometry3<f64>> {
        let poses = self.link_poses(q)?;
        poses
            .last()
            .copied()
            .ok_or_else(|| ControlError::NonFinite {
                what: "empty pose list".into(),
            })
    }

    /// Geometric Jacobian in the base frame: `[v; ω] = J(q) q̇`, where `v` is the linear velocity of
    /// the tool origin and `ω` the angular velocity, both expressed in the base frame (the tool
    /// twist referenced at the tool point). Column `i` is `[z_i × (p_tool - p_i); z_i]` with `z_i`
    /// joint `i`'s axis and `p_i` its frame origin in the base frame.
    pub fn jacobian(&self, q: &DVector<f64>) -> Result<Matrix6xX<f64>> {
        let poses = self.link_poses(q)?;
        let p_tool = poses[self.dof()].translation.vector;
        let mut jac = Matrix6xX::zeros(self.dof());
        for (i, joint) in self.joints.iter().enumerate() {
            let z = poses[i].rotation * joint.axis.into_inner();
            let lin = z.cross(&(p_tool - poses[i].translation.vector));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        Ok(jac)
    }

    /// Geometric Jacobian of a point rigidly attached to an intermediate link, in the base frame:
    /// `[v; ω] = J q̇` with `v` the linear velocity of the point and `ω` the link's angular
    /// velocity, both expressed in the base frame (6 × dof).
    ///
    /// * `link_index` indexes [`SerialChain::link_poses`]: `i < dof()` is the frame of joint `i`
    ///   (moved by joints `0..=i`), `dof()` is the tool frame (then this equals
    ///   [`SerialChain::jacobian`] for `link_from_point` = identity).
    /// * `link_from_point`: the point's frame in that link frame; only its origin matters (e.g. a
    ///   camera `link_from_cam` rigidly mounted on a forearm link, Eq. 33-34 of
    ///   dual-arm-multicamera-ibvs).
    ///
    /// Column `j` is `[z_j × (p - p_j); z_j]` for `j <= link_index` (`j < dof()`) and zero for
    /// the joints after the link. Fails on a bad `q`, `link_index > dof()` or a non-finite
    /// `link_from_point`.
    pub fn link_jacobian(
        &self,
        q: &DVector<f64>,
        link_index: usize,
        link_from_point: &Isometry3<f64>,
    ) -> Result<Matrix6xX<f64>> {
        if link_index > self.dof() {
            return Err(ControlError::InvalidInput {
                what: format!("link index of chain {}", self.name),
                problem: format!("{link_index} exceeds the number of joints {}", self.dof()),
            });
        }
        check_finite(
            "link_from_point",
            link_from_point
                .translation
                .vector
                .iter()
                .chain(link_from_point.rotation.coords.iter()),
        )?;
        let poses = self.link_poses(q)?;
        let p = (poses[link_index] * link_from_point).translation.vector;
        let last_joint = link_index.min(self.dof().saturating_sub(1));
        let mut jac = Matrix6xX::zeros(self.dof());
        for (i, joint) in self.joints.iter().enumerate() {
            if i > last_joint {
                break;
            }
            let z = poses[i].rotation * joint.axis.into_inner();
            let lin = z.cross(&(p - poses[i].translation.vector));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        Ok(jac)
    }

    /// Lower position limits, radians.
    pub fn lower_limits(&self) -> DVector<f64> {
        DVector::from_iterator(self.dof(), self.joints.iter().map(|j| j.lower_rad))
    }

    /// Upper position limits, radians.
    pub fn upper_limits(&self) -> DVector<f64> {
        DVector::from_iterator(self.dof(), self.joints.iter().map(|j| j.upper_rad))
    }

    /// Velocity limits, rad/s.
    pub fn max_velocities(&self) -> DVector<f64> {
        DVector::from_iterator(self.dof(), self.joints.iter().map(|j| j.max_velocity_rad_s))
    }

    /// True when `q` has the right length, is finite and every joint is within its limits
    /// (inclusive).
    pub fn within_limits(&self, q: &DVector<f64>) -> bool {
        self.check_limits(q).is_ok()
    }

    /// `q` with every entry clamped into its joint's limits. Fails on a wrong length or a
    /// non-finite entry.
    pub fn clamp_to_limits(&self, q: &DVector<f64>) -> Result<DVector<f64>> {
        self.check_positions(q)?;
        Ok(DVector::from_iterator(
            self.dof(),
            self.joints
                .iter()
                .zip(q.iter())
                .map(|(j, &qi)| qi.clamp(j.lower_rad, j.upper_rad)),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn two_link() -> SerialChain {
        let joint = |name: &str, x: f64| Joint {
            name: name.into(),
            parent_from_joint: rpy_isometry([x, 0.0, 0.0], [0.0, 0.0, 0.0]),
            axis: Vector3::z_axis(),
            lower_rad: -2.0,
            upper_rad: 2.0,
            max_velocity_rad_s: 1.0,
        };
        SerialChain {
            name: "planar".into(),
            joints: vec![joint("j1", 0.0), joint("j2", 1.0)],
            last_from_tool: rpy_isometry([0.5, 0.0, 0.0], [0.0, 0.0, 0.0]),
        }
    }

    #[test]
    fn rpy_is_rz_ry_rx() {
        let (r, p, y) = (0.3, -0.7, 1.1);
        let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r);
        let got = rpy_isometry([1.0, 2.0, 3.0], [r, p, y]);
        assert!(got.rotation.angle_to(&expected) < 1e-12);
        assert_eq!(got.translation.vector, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn planar_two_link_fk_and_jacobian() {
        let chain = two_link();
        let q = DVector::from_vec(vec![FRAC_PI_2, -FRAC_PI_2]);
        let tool = chain.forward(&q).unwrap();
        // first link along +y (length 1), second link back along +x (length 0.5)
        assert!((tool.translation.vector - Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-12);
        let jac = chain.jacobian(&q).unwrap();
        // joint 1 at origin: z × (0.5, 1, 0) = (-1, 0.5, 0)
        assert!((jac.column(0).fixed_rows::<3>(0) - Vector3::new(-1.0, 0.5, 0.0)).norm() < 1e-12);
        // joint 2 at (0, 1, 0): z × (0.5, 0, 0) = (0, 0.5, 0)
        assert!((jac.column(1).fixed_rows::<3>(0) - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
        assert!((jac.column(1).fixed_rows::<3>(3) - Vector3::z()).norm() < 1e-12);
        assert_eq!(chain.link_poses(&q).unwrap().len(), 3);
    }

    /// Central differences of the position of a point on link `k` and of the link rotation.
    #[test]
    fn link_jacobian_matches_finite_differences() {
        let chain = crate::sda5f::right_arm(0.2);
        let q = DVector::from_vec(vec![0.9, 0.4, 0.3, -0.8, 0.2, 0.7, 0.5]);
        let link_from_point = rpy_isometry([0.05, -0.08, 0.12], [0.3, -0.2, 0.9]);
        let h = 1e-6;
        for k in 0..=chain.dof() {
            let jac = chain.link_jacobian(&q, k, &link_from_point).unwrap();
            for i in 0..chain.dof() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[i] += h;
                qm[i] -= h;
                let tp = chain.link_poses(&qp).unwrap()[k] * link_from_point;
                let tm = chain.link_poses(&qm).unwrap()[k] * link_from_point;
                let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let col = jac.column(i);
                let err =
                    (col.fixed_rows::<3>(0) - lin).norm() + (col.fixed_rows::<3>(3) - ang).norm();
                assert!(err < 1e-7, "link {k} joint {i}: error {err:e}");
                if i > k && k < chain.dof() {
                    assert_eq!(col.norm(), 0.0, "joint {i} cannot move link {k}");
                }
            }
        }
        // the tool index reproduces `jacobian`
        let tool = chain
            .link_jacobian(&q, chain.dof(), &Isometry3::identity())
            .unwrap();
        assert!((tool - chain.jacobian(&q).unwrap()).abs().max() < 1e-15);
        assert!(chain.link_jacobian(&q, 8, &Isometry3::identity()).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let chain = two_link();
        assert!(matches!(
            chain.forward(&DVector::zeros(3)),
            Err(ControlError::DimensionMismatch {
                expected: 2,
                found: 3,
                ..
            })
        ));
        assert!(matches!(
            chain.jacobian(&DVector::from_vec(vec![0.0, f64::NAN])),
            Err(ControlError::NonFinite { .. })
        ));
        let outside = DVector::from_vec(vec![0.0, 2.5]);
        assert!(!chain.within_limits(&outside));
        assert!(
            matches!(chain.check_limits(&outside), Err(ControlError::OutsideLimits { ref joint, .. }) if joint == "j2")
        );
        assert_eq!(
            chain.clamp_to_limits(&outside).unwrap(),
            DVector::from_vec(vec![0.0, 2.0])
        );
        assert!(chain.within_limits(&DVector::from_vec(vec![2.0, -2.0])));
        assert_eq!(chain.lower_limits(), DVector::from_vec(vec![-2.0, -2.0]));
        assert_eq!(chain.max_velocities(), DVector::from_vec(vec![1.0, 1.0]));
    }
}
