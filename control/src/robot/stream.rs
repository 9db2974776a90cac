//! [`VelocityStream`]: the per-cycle core shared by the drivers. It holds the loop's latest
//! velocity request, runs it through the [`SafetyLayer`] once per controller cycle and integrates
//! the safe velocity into the commanded joint position that goes on the wire (RSI: absolute axis
//! corrections; MotoROS: trajectory points).
//!
//! Time is controller time, advanced by the caller with the cycles the controller reports (RSI
//! IPOC steps, MotoROS point times), never read from a clock here.

use nalgebra::DVector;

use super::safety::{SafetyConfig, SafetyInput, SafetyLayer, SafetyOutput};
use crate::error::{check_vector, Result};
use crate::kinematics::SerialChain;

/// How the safe velocity becomes a position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integration {
    /// `q' = q + v' dt`: the controller holds each cycle's correction (RSI).
    Euler,
    /// `q' = q + (v + v') dt / 2`: the controller interpolates between points whose velocities
    /// are given (MotoROS' cubic through position and velocity at both ends is then exactly the
    /// linear velocity ramp from `v` to `v'`).
    Trapezoid,
}

/// The loop's request, the safety layer and the commanded position of one arm.
#[derive(Debug, Clone)]
pub struct VelocityStream {
    safety: SafetyLayer,
    integration: Integration,
    target_q_rad: DVector<f64>,
    request_rad_s: DVector<f64>,
    request_at_s: f64,
    request_feature_age_s: f64,
    now_s: f64,
    cycles: u64,
}

impl VelocityStream {
    /// A stream at rest at `q0_rad` (finite, right length), cycle `dt_s`.
    pub fn new(
        chain: SerialChain,
        config: SafetyConfig,
        dt_s: f64,
        q0_rad: DVector<f64>,
        integration: Integration,
    ) -> Result<Self> {
        let n = chain.dof();
        check_vector("start joint positions", &q0_rad, n)?;
        Ok(Self {
            safety: SafetyLayer::new(chain, config, dt_s)?,
            integration,
            target_q_rad: q0_rad,
            request_rad_s: DVector::zeros(n),
            request_at_s: 0.0,
            request_feature_age_s: 0.0,
            now_s: 0.0,
            cycles: 0,
        })
    }

    /// Stores a request made now (controller time). A wrong-length or non-finite request latches
    /// a stop in the safety layer and is an error.
    pub fn request(&mut self, qdot_rad_s: &DVector<f64>, feature_age_s: f64) -> Result<()> {
        if let Err(e) = check_vector(
            "joint velocity command qdot_rad_s",
            qdot_rad_s,
            self.safety.chain().dof(),
        ) {
            self.safety.stop(e.to_string());
            self.request_rad_s.fill(0.0);
            return Err(e);
        }
        self.request_rad_s = qdot_rad_s.clone();
        self.request_at_s = self.now_s;
        self.request_feature_age_s = feature_age_s;
        Ok(())
    }

    /// Requests zero velocity (the robot ramps to rest; not latched).
    pub fn request_stop(&mut self) {
        self.request_rad_s.fill(0.0);
        self.request_at_s = self.now_s;
        self.request_feature_age_s = 0.0;
    }

    /// Latches a stop with a reason (see [`SafetyLayer::stop`]).
    pub fn latch_stop(&mut self, reason: impl Into<String>) {
        self.safety.stop(reason);
    }

    /// One controller cycle, `elapsed_s` after the previous one: the safe velocity, integrated
    /// into [`VelocityStream::target_q`].
    pub fn tick(&mut self, elapsed_s: f64) -> SafetyOutput {
        if elapsed_s.is_finite() && elapsed_s > 0.0 {
            self.now_s += elapsed_s;
        }
        // 1 ns of slack: controller time is a sum of cycle lengths.
        let age = (self.now_s - self.request_at_s - 1e-9).max(0.0);
        let prev = self.safety.last_output().clone();
        let out = self.safety.step(&SafetyInput {
            requested_rad_s: &self.request_rad_s,
            q_rad: &self.target_q_rad,
            command_age_s: age,
            feature_age_s: self.request_feature_age_s + age,
        });
        let dt = self.safety.dt_s();
        match self.integration {
            Integration::Euler => self.target_q_rad += &out.qdot_rad_s * dt,
            Integration::Trapezoid => self.target_q_rad += (&prev + &out.qdot_rad_s) * (dt / 2.0),
        }
        self.cycles += 1;
        out
    }

    /// Rewinds the commanded position to `q_rad` (one the controller is known to hold, e.g. after
    /// replies it reported late); the velocity state is kept. Ignored unless finite and of the
    /// right length.
    pub fn rewind_to(&mut self, q_rad: &DVector<f64>) {
        if q_rad.len() == self.target_q_rad.len() && q_rad.iter().all(|x| x.is_finite()) {
            self.target_q_rad = q_rad.clone();
        }
    }

    /// The commanded joint positions, rad.
    pub fn target_q(&self) -> &DVector<f64> {
        &self.target_q_rad
    }

    /// The safe velocity of the last cycle, rad/s.
    pub fn velocity(&self) -> &DVector<f64> {
        self.safety.last_output()
    }

    /// Controller time, seconds.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Cycles ticked so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Controller time since the last request, seconds.
    pub fn request_age_s(&self) -> f64 {
        self.now_s - self.request_at_s
    }

    /// True when the last output was zero.
    pub fn at_rest(&self) -> bool {
        self.safety.at_rest()
    }

    /// The safety layer.
    pub fn safety(&self) -> &SafetyLayer {
        &self.safety
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sda5f::left_arm;

    fn stream(integration: Integration) -> VelocityStream {
        VelocityStream::new(
            left_arm(0.0),
            SafetyConfig {
                command_timeout_s: 0.04,
                ..SafetyConfig::default()
            },
            0.004,
            DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]),
            integration,
        )
        .unwrap()
    }

    #[test]
    fn a_request_moves_for_its_timeout_then_ramps_to_rest() {
        for integration in [Integration::Euler, Integration::Trapezoid] {
            let mut s = stream(integration);
            let q0 = s.target_q().clone();
            let v = DVector::from_element(7, 0.01);
            s.request(&v, 0.0).unwrap();
            let mut moving = 0;
            for _ in 0..40 {
                s.tick(0.004);
                if !s.at_rest() {
                    moving += 1;
                }
            }
            // 10 cycles within the timeout (+1 for the cycle at exactly 0.04 s), then rest.
            assert!((10..=12).contains(&moving), "{moving} cycles");
            assert!(s.at_rest());
            let moved = (s.target_q() - &q0)[0];
            // ≈ 0.01 rad/s × 0.04 s; the ramps at 5 rad/s² are within one cycle here.
            assert!((moved - 0.0004).abs() < 0.0001, "{integration:?}: {moved}");
        }
    }

    #[test]
    fn bad_request_is_an_error_and_latches() {
        let mut s = stream(Integration::Euler);
        assert!(s.request(&DVector::from_element(7, f64::NAN), 0.0).is_err());
        assert!(s.request(&DVector::zeros(2), 0.0).is_err());
        s.request(&DVector::from_element(7, 0.01), 0.0).unwrap();
        s.tick(0.004);
        assert!(s.at_rest());
        assert!(s.safety().stop_reason().is_some());
    }
}
