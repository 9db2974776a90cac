//! Yaskawa MotoROS (ROS-Industrial simple_message over TCP): the PC side as [`MotorosDriver`]
//! (one connection for all arms of a controller, one [`MotorosArm`] robot per control group) and
//! a faithful fake controller [`FakeMotoros`] for tests and demos. Wire facts:
//! `docs/protocols.md` of the repository, part simple_message, whose sections the § numbers below
//! cite (after the ROS-Industrial simple_message package and the MotoROS sources); the byte layouts are in [`message`].
//!
//! **Velocity commands → streamed points.** The motion thread keeps about
//! [`MotorosConfig::lead_s`] of motion queued on the controller (polling CHECK_QUEUE_CNT, §6)
//! and then streams one point per [`MotorosConfig::point_period_s`] for all arms at once
//! (JOINT_TRAJ_PT_FULL_EX with a shared sequence, or JOINT_TRAJ_PT_FULL for one arm, §5, §9),
//! resending on BUSY (flow control, §7). Each arm's point comes from its [`VelocityStream`]: the
//! loop's latest request through the [`SafetyLayer`] at the point period, integrated
//! trapezoidally, `p' = p + (v + v') T / 2`, with `v'` sent as the point velocity: the
//! controller's cubic through position and velocity at both ends (§7) is then exactly the
//! linear velocity ramp from `v` to `v'`, so the interpolated speeds stay within the layer's
//! limits. While every arm is at rest with no fresh request, no points are sent and trajectory
//! time does not run.
//!
//! **Stepped loops.** With [`MotorosConfig::settle`], [`SteppedRobot::advance`] returns once the
//! request has been streamed for `dt`, every arm is at rest again, the controller's queue is
//! empty and a state message arrived after that: the motion per loop step is fixed by the
//! streamed time, however slow the loop is.
//!
//! **Multi-group.** The SDA5F arms are control groups 0 (left) and 1 (right) as in the SDA
//! layout of §9 (the torso is groups 2 and 3 and is not commanded); this layout is UNVERIFIED
//! for the SDA5F, check the groupNo values of the state server.
//!
//! **Link loss.** No state message for [`MotorosConfig::lost_after_s`] (0.2 s = 8 state
//! periods), a closed port or a rejected point stop the link: commands and `advance` fail.
//! Dropping the driver ramps the arms to rest, waits for the queue to drain and sends
//! STOP_TRAJ_MODE.
//!
//! [`SafetyLayer`]: crate::robot::safety::SafetyLayer
//! [`VelocityStream`]: crate::robot::stream::VelocityStream
//! [`SteppedRobot::advance`]: crate::robot::SteppedRobot::advance

mod driver;
mod fake;
pub mod message;

pub use driver::{MotorosArm, MotorosConfig, MotorosDriver, MotorosStats};
pub use fake::{FakeMotoros, FakeMotorosConfig, FakeMotorosReport};
