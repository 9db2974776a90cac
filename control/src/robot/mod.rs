//! Robots: the [`Robot`] trait (joint state in, joint velocities out), [`SteppedRobot`] for loops
//! that step a robot in time with their camera, the kinematic [`SimRobot`], the [`safety`] layer
//! that sits between every control law and every driver, and the drivers of real controllers:
//! KUKA RSI ([`rsi`], Ethernet RSI XML over UDP), Yaskawa MotoROS ([`motoros`],
//! ROS-Industrial simple_message over TCP) and Universal Robots ([`ur`], RTDE over TCP with a
//! speedj script), each with a fake controller for tests and demos without hardware.
//!
//! The drivers are the one place of this crate with threads, sockets and a wall clock: a real
//! controller sets the pace (RSI sends a telegram every 4 ms and wants the answer within that
//! cycle; MotoROS consumes one interpolation increment every 4 ms; a UR sends an RTDE data
//! package every 2 ms and reads the answer at its next cycle). Everything they compute per
//! cycle lives in pure, separately tested parts: [`safety::SafetyLayer`],
//! [`stream::VelocityStream`], [`rsi::telegram`], [`rsi::CycleMonitor`] and
//! [`motoros::message`], [`ur::rtde`] and [`ur::script`].

use nalgebra::DVector;

use crate::error::Result;
use crate::kinematics::SerialChain;

pub mod motoros;
mod realtime_sim;
pub mod rsi;
pub mod safety;
mod sim;
pub mod stream;
pub mod ur;
mod wait;

pub use realtime_sim::RealTimeSim;
pub use sim::SimRobot;

/// A robot driven by joint velocities: [`SimRobot`] and the real drivers implement it.
pub trait Robot {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Current joint positions, radians.
    fn joint_positions(&self) -> Result<DVector<f64>>;
    /// Commands joint velocities (rad/s), held until the next command. An implementation must
    /// reject a non-finite or wrong-length command with an error, and stop the robot then.
    fn command_joint_velocities(&mut self, qdot_rad_s: &DVector<f64>) -> Result<()>;
    /// Commands zero velocity.
    fn stop(&mut self) -> Result<()>;
    /// Like [`Robot::command_joint_velocities`] for a command computed from features that were
    /// already `feature_age_s` old: a driver's watchdog ramps to zero once the features get older
    /// than its limit ([`safety::SafetyConfig::max_feature_age_s`]). The default ignores the age.
    fn command_with_feature_age(
        &mut self,
        qdot_rad_s: &DVector<f64>,
        feature_age_s: f64,
    ) -> Result<()> {
        let _ = feature_age_s;
        self.command_joint_velocities(qdot_rad_s)
    }
}

/// A robot with a kinematic model whose motion a loop steps in time with its camera.
///
/// For [`SimRobot`], [`SteppedRobot::advance`] integrates the last command. For a driver it
/// blocks until the controller has executed the last command for `dt_s` of controller time
/// (counted in controller cycles, not on the PC's clock) and the robot is at rest again, so a
/// loop that renders or processes frames slower than real time still sees the robot move by what
/// it commanded per frame (see the drivers' docs).
pub trait SteppedRobot: Robot {
    /// The kinematic model (limits, forward kinematics, Jacobian).
    fn chain(&self) -> &SerialChain;
    /// Lets the robot move for `dt_s` seconds under the last command.
    fn advance(&mut self, dt_s: f64) -> Result<()>;
    /// How many times a joint had to be stopped at a position limit (simulation only).
    fn limit_hits(&self) -> usize {
        0
    }
    /// A one-line account of the link to the controller (drivers; `None` for simulations).
    fn link_report(&self) -> Option<String> {
        None
    }
    /// Reply times to the controller's cycles, nanoseconds (RSI, UR; empty otherwise).
    fn reply_times_ns(&self) -> Vec<u32> {
        Vec::new()
    }
}

impl<T: Robot + ?Sized> Robot for Box<T> {
    fn dof(&self) -> usize {
        (**self).dof()
    }
    fn joint_positions(&self) -> Result<DVector<f64>> {
        (**self).joint_positions()
    }
    fn command_joint_velocities(&mut self, qdot_rad_s: &DVector<f64>) -> Result<()> {
        (**self).command_joint_velocities(qdot_rad_s)
    }
    fn stop(&mut self) -> Result<()> {
        (**self).stop()
    }
    fn command_with_feature_age(
        &mut self,
        qdot_rad_s: &DVector<f64>,
        feature_age_s: f64,
    ) -> Result<()> {
        (**self).command_with_feature_age(qdot_rad_s, feature_age_s)
    }
}

impl<T: SteppedRobot + ?Sized> SteppedRobot for Box<T> {
    fn chain(&self) -> &SerialChain {
        (**self).chain()
    }
    fn advance(&mut self, dt_s: f64) -> Result<()> {
        (**self).advance(dt_s)
    }
    fn limit_hits(&self) -> usize {
        (**self).limit_hits()
    }
    fn link_report(&self) -> Option<String> {
        (**self).link_report()
    }
    fn reply_times_ns(&self) -> Vec<u32> {
        (**self).reply_times_ns()
    }
}

/// Scale factor `s ∈ (0, 1]` such that `s·|qdot_i| <= max_i` for every joint (1 when nothing
/// exceeds its limit). `qdot` and `max` must have the same length, `max` positive.
pub(crate) fn saturation_scale(qdot: &DVector<f64>, max: &DVector<f64>) -> f64 {
    qdot.iter()
        .zip(max.iter())
        .filter(|(v, _)| v.abs() > 0.0)
        .map(|(v, m)| m / v.abs())
        .fold(1.0, f64::min)
}
