//! [`SimRobot`], a kinematic simulation of a [`SerialChain`].

use nalgebra::DVector;

use super::{saturation_scale, Robot, SteppedRobot};
use crate::error::{check_positive, check_vector, ControlError, Result};
use crate::kinematics::SerialChain;

/// A kinematic simulation of a serial chain: it integrates the last joint-velocity command.
///
/// * Commands are scaled as a whole (direction kept) so that every `|q̇_i|` stays within the
///   chain's velocity limit.
/// * [`SimRobot::advance`] integrates with explicit Euler and clamps every joint that would cross
///   a limit at that limit; the commanded velocity of that joint is then zeroed and the event is
///   counted in [`SimRobot::limit_hits`].
#[derive(Debug, Clone)]
pub struct SimRobot {
    chain: SerialChain,
    q_rad: DVector<f64>,
    command_rad_s: DVector<f64>,
    limit_hits: usize,
}

impl SimRobot {
    /// A robot at `q0` (which must be finite and within the limits), at rest. Every joint's
    /// velocity limit must be finite and positive.
    pub fn new(chain: SerialChain, q0: DVector<f64>) -> Result<Self> {
        chain.check_limits(&q0)?;
        for joint in &chain.joints {
            check_positive(
                &format!("velocity limit of joint {}", joint.name),
                joint.max_velocity_rad_s,
            )?;
        }
        let n = chain.dof();
        Ok(Self {
            chain,
            q_rad: q0,
            command_rad_s: DVector::zeros(n),
            limit_hits: 0,
        })
    }

    /// Integrates the last command over `dt_s` seconds (explicit Euler), then enforces the joint
    /// limits: a joint that would cross a limit is set at it, and its commanded velocity is zeroed.
    /// `dt_s` must be finite and >= 0.
    pub fn advance(&mut self, dt_s: f64) -> Result<()> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ControlError::InvalidInput {
                what: "time step dt_s".into(),
                problem: format!("{dt_s} must be finite and >= 0"),
            });
        }
        for (i, joint) in self.chain.joints.iter().enumerate() {
            let next = self.q_rad[i] + dt_s * self.command_rad_s[i];
            if next > joint.upper_rad || next < joint.lower_rad {
                self.q_rad[i] = next.clamp(joint.lower_rad, joint.upper_rad);
                self.command_rad_s[i] = 0.0;
                self.limit_hits += 1;
            } else {
                self.q_rad[i] = next;
            }
        }
        Ok(())
    }

    /// The simulated chain.
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }

    /// The command being integrated (after velocity scaling and limit zeroing), rad/s.
    pub fn last_command(&self) -> &DVector<f64> {
        &self.command_rad_s
    }

    /// How many times a joint was stopped at a position limit.
    pub fn limit_hits(&self) -> usize {
        self.limit_hits
    }
}

impl Robot for SimRobot {
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    fn joint_positions(&self) -> Result<DVector<f64>> {
        Ok(self.q_rad.clone())
    }

    /// Rejects (and then stops) on a wrong length or a non-finite entry; otherwise scales the
    /// whole vector so that every `|q̇_i| <= max_velocity_i`, keeping its direction.
    fn command_joint_velocities(&mut self, qdot_rad_s: &DVector<f64>) -> Result<()> {
        if let Err(e) = check_vector(
            "joint velocity command qdot_rad_s",
            qdot_rad_s,
            self.chain.dof(),
        ) {
            self.command_rad_s.fill(0.0);
            return Err(e);
        }
        let max = self.chain.max_velocities();
        self.command_rad_s = qdot_rad_s * saturation_scale(qdot_rad_s, &max);
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.command_rad_s.fill(0.0);
        Ok(())
    }
}

impl SteppedRobot for SimRobot {
    fn chain(&self) -> &SerialChain {
        &self.chain
    }

    fn advance(&mut self, dt_s: f64) -> Result<()> {
        SimRobot::advance(self, dt_s)
    }

    fn limit_hits(&self) -> usize {
        self.limit_hits
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sda5f::right_arm;

    fn robot() -> SimRobot {
        SimRobot::new(
            right_arm(0.0),
            DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]),
        )
        .unwrap()
    }

    #[test]
    fn new_rejects_start_outside_limits() {
        let mut q = DVector::zeros(7);
        q[3] = 2.5;
        assert!(
            matches!(SimRobot::new(right_arm(0.0), q), Err(ControlError::OutsideLimits { ref joint, .. }) if joint == "arm_right_joint_4_u")
        );
        assert!(SimRobot::new(right_arm(0.0), DVector::zeros(6)).is_err());
    }

    #[test]
    fn euler_integration() {
        let mut r = robot();
        let q0 = r.joint_positions().unwrap();
        let qd = DVector::from_vec(vec![0.1, -0.2, 0.0, 0.3, 0.0, 0.0, -0.1]);
        r.command_joint_velocities(&qd).unwrap();
        r.advance(0.5).unwrap();
        assert!((r.joint_positions().unwrap() - (&q0 + &qd * 0.5)).norm() < 1e-12);
        r.stop().unwrap();
        r.advance(1.0).unwrap();
        assert!((r.joint_positions().unwrap() - (q0 + qd * 0.5)).norm() < 1e-12);
        assert_eq!(r.limit_hits(), 0);
    }

    #[test]
    fn bad_command_is_rejected_and_stops() {
        let mut r = robot();
        r.command_joint_velocities(&DVector::from_element(7, 0.1))
            .unwrap();
        let mut bad = DVector::from_element(7, 0.1);
        bad[2] = f64::NAN;
        assert!(matches!(
            r.command_joint_velocities(&bad),
            Err(ControlError::NonFinite { .. })
        ));
        assert_eq!(r.last_command(), &DVector::zeros(7));
        r.command_joint_velocities(&DVector::from_element(7, 0.1))
            .unwrap();
        assert!(matches!(
            r.command_joint_velocities(&DVector::zeros(3)),
            Err(ControlError::DimensionMismatch { .. })
        ));
        assert_eq!(r.last_command(), &DVector::zeros(7));
        assert!(r.advance(f64::NAN).is_err());
        assert!(r.advance(-1.0).is_err());
    }

    #[test]
    fn velocity_limit_scales_whole_vector() {
        let mut r = robot();
        // joint 6 (B) limit 4.0, joint 7 (T) 6.1: 8 rad/s on B is the worst, scale 0.5
        let qd = DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0, 0.0, 8.0, 6.0]);
        r.command_joint_velocities(&qd).unwrap();
        assert!((r.last_command() - qd * 0.5).norm() < 1e-12);
    }

    #[test]
    fn joint_limit_clamps_and_zeroes_velocity() {
        let mut r = robot();
        let mut qd = DVector::zeros(7);
        qd[3] = 1.0; // U: 0.6 -> upper 2.0
        qd[0] = -0.1;
        r.command_joint_velocities(&qd).unwrap();
        r.advance(1.0).unwrap();
        assert!((r.joint_positions().unwrap()[3] - 1.6).abs() < 1e-12);
        r.advance(1.0).unwrap();
        let q = r.joint_positions().unwrap();
        assert_eq!(q[3], 2.0);
        assert_eq!(r.last_command()[3], 0.0);
        assert_eq!(r.last_command()[0], -0.1);
        assert_eq!(r.limit_hits(), 1);
        assert!(r.chain().within_limits(&q));
        r.advance(1.0).unwrap();
        assert_eq!(r.limit_hits(), 1);
        assert_eq!(r.dof(), 7);
    }
}
