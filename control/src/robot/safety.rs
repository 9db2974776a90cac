//! The safety layer between every control law and every driver.
//!
//! [`SafetyLayer::step`] runs once per driver cycle (`dt_s`, fixed at construction: 4 ms for RSI,
//! the point period for MotoROS) and turns the velocity the law requested into one that is
//! always finite and within the limits:
//!
//! 1. **Non-finite guard.** A wrong-length or non-finite request, non-finite joint positions or
//!    a Jacobian that cannot be computed latch a stop with the reason ([`SafetyLayer::stop_reason`]);
//!    the robot then decelerates to rest and stays there until [`SafetyLayer::reset`].
//! 2. **Watchdog.** A request older than [`SafetyConfig::command_timeout_s`] (the control loop
//!    missed its deadline) or computed from features older than
//!    [`SafetyConfig::max_feature_age_s`] is replaced by zero, so the robot ramps to rest at the
//!    acceleration limit. Not latched: a fresh request moves the robot again.
//! 3. **Limits, whole vector scaled (direction kept):** joint speeds
//!    `|q̇_i| <= velocity_fraction · q̇max_i`; tool speed `‖J_v q̇‖ <= max_tool_speed_m_s` and
//!    `‖J_ω q̇‖ <= max_tool_angular_speed_rad_s` with the chain's geometric Jacobian at `q`;
//!    joint positions: moving towards a limit at most at the speed from which the joint can still
//!    stop `position_margin_rad` before it at the acceleration limit, in discrete steps of `dt`:
//!    `v <= a (sqrt(dt² + 2 d / a) - dt)` for the distance `d` left (from
//!    `v dt + v² / (2a) <= d`), with `d` reduced by `a dt²`: this bound keeps the next step
//!    feasible and the stop inside the margin both for Euler steps `q' = q + v' dt` and for
//!    trapezoidal ones `q' = q + (v + v') dt / 2` (checked in the tests).
//! 4. **Acceleration:** the change from the previous output is scaled as a whole so that
//!    `|Δq̇_i| <= a dt`. While the robot is braking for a position limit, a joint's velocity is
//!    additionally clipped into its stopping bound (this transient is the one place where the
//!    direction is not kept; it cannot exceed the acceleration limit along a consistent
//!    trajectory, see the tests).
//!
//! Pure: the caller passes the ages; no clocks, no I/O.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::error::{check_positive, ControlError, Result};
use crate::kinematics::SerialChain;

/// Limits and watchdog settings of the [`SafetyLayer`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SafetyConfig {
    /// Joint speeds are limited to this fraction of the chain's (URDF) speed limits, in (0, 1].
    pub velocity_fraction: f64,
    /// Acceleration limit of every joint, rad/s² (> 0).
    pub max_acceleration_rad_s2: f64,
    /// The robot stops this far inside every position limit, radians (≥ 0).
    pub position_margin_rad: f64,
    /// Linear speed limit of the tool origin, m/s (> 0).
    pub max_tool_speed_m_s: f64,
    /// Angular speed limit of the tool, rad/s (> 0).
    pub max_tool_angular_speed_rad_s: f64,
    /// A request older than this ramps to zero (the loop missed its deadline), seconds (> 0).
    pub command_timeout_s: f64,
    /// A request from features older than this ramps to zero, seconds (> 0).
    pub max_feature_age_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            velocity_fraction: 0.5,
            max_acceleration_rad_s2: 5.0,
            position_margin_rad: 0.02,
            max_tool_speed_m_s: 0.25,
            max_tool_angular_speed_rad_s: 1.0,
            command_timeout_s: 0.1,
            max_feature_age_s: 0.2,
        }
    }
}

impl SafetyConfig {
    /// Checks every field's range (see the field docs).
    pub fn validate(&self) -> Result<()> {
        let f = self.velocity_fraction;
        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
            return Err(ControlError::InvalidInput {
                what: "SafetyConfig::velocity_fraction".into(),
                problem: format!("{f} must be in (0, 1]"),
            });
        }
        check_positive(
            "SafetyConfig::max_acceleration_rad_s2",
            self.max_acceleration_rad_s2,
        )?;
        if !(self.position_margin_rad.is_finite() && self.position_margin_rad >= 0.0) {
            return Err(ControlError::InvalidInput {
                what: "SafetyConfig::position_margin_rad".into(),
                problem: format!("{} must be finite and >= 0", self.position_margin_rad),
            });
        }
        check_positive("SafetyConfig::max_tool_speed_m_s", self.max_tool_speed_m_s)?;
        check_positive(
            "SafetyConfig::max_tool_angular_speed_rad_s",
            self.max_tool_angular_speed_rad_s,
        )?;
        check_positive("SafetyConfig::command_timeout_s", self.command_timeout_s)?;
        check_positive("SafetyConfig::max_feature_age_s", self.max_feature_age_s)?;
        Ok(())
    }
}

/// What the safety layer is given each cycle.
#[derive(Debug, Clone, Copy)]
pub struct SafetyInput<'a> {
    /// The velocity the law asked for, rad/s (may be anything, NaN included).
    pub requested_rad_s: &'a DVector<f64>,
    /// Joint positions the output will start from (the commanded position of a driver), rad.
    pub q_rad: &'a DVector<f64>,
    /// Time since the request was made, seconds.
    pub command_age_s: f64,
    /// Age of the features the request was computed from, seconds.
    pub feature_age_s: f64,
}

/// Which limits shaped an output (several may hold at once).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Limiting {
    /// The request was older than the command timeout.
    pub deadline_missed: bool,
    /// The features were older than their limit.
    pub stale_features: bool,
    /// Scaled for a joint speed limit.
    pub joint_speed: bool,
    /// Scaled for the tool speed limit.
    pub tool_speed: bool,
    /// Scaled or clipped for a joint position limit.
    pub joint_position: bool,
    /// The change was scaled for the acceleration limit.
    pub acceleration: bool,
    /// A latched stop is in force.
    pub stopped: bool,
}

/// The safe velocity of one cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyOutput {
    /// Joint velocities to command for the next `dt_s`, rad/s: finite and within the limits.
    pub qdot_rad_s: DVector<f64>,
    /// Which limits were active.
    pub limiting: Limiting,
}

/// Per-cycle limiter of joint-velocity commands; see the module doc.
#[derive(Debug, Clone)]
pub struct SafetyLayer {
    config: SafetyConfig,
    chain: SerialChain,
    dt_s: f64,
    max_velocity_rad_s: DVector<f64>,
    last_rad_s: DVector<f64>,
    stop_reason: Option<String>,
    events: usize,
}

/// The largest speed from which a joint stops within distance `d` at deceleration `a` in
/// discrete steps of `dt` (`v dt + v²/(2a) <= d`); zero for `d <= 0`.
pub fn stopping_speed(d: f64, a: f64, dt: f64) -> f64 {
    // below 1e-12 rad: at the stop (the approach converges quadratically to it)
    if d <= 1e-12 || !d.is_finite() {
        return 0.0;
    }
    a * ((dt * dt + 2.0 * d / a).sqrt() - dt)
}

impl SafetyLayer {
    /// A layer for `chain` at cycle `dt_s` (> 0), at rest.
    pub fn new(chain: SerialChain, config: SafetyConfig, dt_s: f64) -> Result<Self> {
        config.validate()?;
        check_positive("safety layer cycle dt_s", dt_s)?;
        for j in &chain.joints {
            check_positive(
                &format!("velocity limit of joint {}", j.name),
                j.max_velocity_rad_s,
            )?;
            if !(j.lower_rad.is_finite() && j.upper_rad.is_finite() && j.lower_rad < j.upper_rad) {
                return Err(ControlError::InvalidInput {
                    what: format!("limits of joint {}", j.name),
                    problem: format!("[{}, {}] is not a finite range", j.lower_rad, j.upper_rad),
                });
            }
        }
        let n = chain.dof();
        let max_velocity_rad_s = chain.max_velocities() * config.velocity_fraction;
        Ok(Self {
            config,
            chain,
            dt_s,
            max_velocity_rad_s,
            last_rad_s: DVector::zeros(n),
            stop_reason: None,
            events: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The cycle, seconds.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The chain whose limits are enforced.
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }

    /// The joint speed limits in force (`velocity_fraction` × the chain's), rad/s.
    pub fn max_velocities(&self) -> &DVector<f64> {
        &self.max_velocity_rad_s
    }

    /// The last output, rad/s.
    pub fn last_output(&self) -> &DVector<f64> {
        &self.last_rad_s
    }

    /// True when the last output was exactly zero.
    pub fn at_rest(&self) -> bool {
        self.last_rad_s.iter().all(|v| *v == 0.0)
    }

    /// Why the layer latched a stop, if it did.
    pub fn stop_reason(&self) -> Option<&str> {
        self.stop_reason.as_deref()
    }

    /// How many cycles had a watchdog, guard or limit active.
    pub fn limited_cycles(&self) -> usize {
        self.events
    }

    /// Latches a stop (the robot decelerates to rest and stays there); the first reason is kept.
    pub fn stop(&mut self, reason: impl Into<String>) {
        if self.stop_reason.is_none() {
            self.stop_reason = Some(reason.into());
        }
    }

    /// Clears a latched stop.
    pub fn reset(&mut self) {
        self.stop_reason = None;
    }

    /// One cycle: the safe velocity for the next `dt_s` (see the module doc).
    pub fn step(&mut self, input: &SafetyInput<'_>) -> SafetyOutput {
        let n = self.chain.dof();
        let a = self.config.max_acceleration_rad_s2;
        let dt = self.dt_s;
        let mut lim = Limiting::default();

        let q = input.q_rad;
        let q_ok = q.len() == n && q.iter().all(|x| x.is_finite());
        if !q_ok {
            self.stop(format!(
                "joint positions not finite or of length {} instead of {n}",
                q.len()
            ));
        }
        let req = input.requested_rad_s;
        if req.len() != n {
            self.stop(format!(
                "velocity command of length {} instead of {n}",
                req.len()
            ));
        } else if let Some(k) = req.iter().position(|v| !v.is_finite()) {
            self.stop(format!(
                "velocity command not finite (joint {k} = {})",
                req[k]
            ));
        }
        if !(input.command_age_s.is_finite()
            && input.command_age_s <= self.config.command_timeout_s)
        {
            lim.deadline_missed = true;
        }
        if !(input.feature_age_s.is_finite()
            && input.feature_age_s <= self.config.max_feature_age_s)
        {
            lim.stale_features = true;
        }

        // The Jacobian at q, when q is usable.
        let jac = if q_ok {
            match self.chain.jacobian(q) {
                Ok(j) if j.iter().all(|x| x.is_finite()) => Some(j),
                _ => {
                    self.stop("tool Jacobian not computable at the joint positions");
                    None
                }
            }
        } else {
            None
        };
        lim.stopped = self.stop_reason.is_some();

        let mut target = if lim.stopped || lim.deadline_missed || lim.stale_features {
            DVector::zeros(n)
        } else {
            req.clone()
        };

        // Stopping bounds towards the upper (+) and lower (-) limits.
        let margin = self.config.position_margin_rad;
        // a dt²: covers what trapezoidal steps travel beyond Euler ones while braking.
        let slack = a * dt * dt;
        let (bound_up, bound_down): (Vec<f64>, Vec<f64>) = if q_ok {
            self.chain
                .joints
                .iter()
                .zip(q.iter())
                .map(|(j, &qi)| {
                    (
                        stopping_speed(j.upper_rad - margin - qi - slack, a, dt),
                        stopping_speed(qi - (j.lower_rad + margin) - slack, a, dt),
                    )
                })
                .unzip()
        } else {
            (vec![f64::INFINITY; n], vec![f64::INFINITY; n])
        };

        // Whole-vector scales (each constraint is homogeneous in the target).
        let mut scale: f64 = 1.0;
        let s_v = crate::robot::saturation_scale(&target, &self.max_velocity_rad_s);
        if s_v < 1.0 {
            lim.joint_speed = true;
            scale = scale.min(s_v);
        }
        if let Some(j) = &jac {
            let s_c = self.tool_scale(j, &target);
            if s_c < 1.0 {
                lim.tool_speed = true;
                scale = scale.min(s_c);
            }
        }
        for i in 0..n {
            let (v, b) = if target[i] > 0.0 {
                (target[i], bound_up[i])
            } else {
                (-target[i], bound_down[i])
            };
            if v > b {
                lim.joint_position = true;
                scale = scale.min(b / v);
            }
        }
        target *= scale.max(0.0);

        // Acceleration: scale the change as a whole.
        let delta = &target - &self.last_rad_s;
        let s_a = delta
            .iter()
            .filter(|d| d.abs() > 0.0)
            .map(|d| a * dt / d.abs())
            .fold(1.0, f64::min);
        if s_a < 1.0 {
            lim.acceleration = true;
        }
        let mut out = &self.last_rad_s + delta * s_a;

        // Hard bounds of the transient (braking for a limit while the change is scaled).
        for i in 0..n {
            let hi = bound_up[i].min(self.max_velocity_rad_s[i]);
            let lo = -bound_down[i].min(self.max_velocity_rad_s[i]);
            if out[i] > hi || out[i] < lo {
                lim.joint_position = true;
                out[i] = out[i].clamp(lo, hi);
            }
        }
        if let Some(j) = &jac {
            let s_c = self.tool_scale(j, &out);
            if s_c < 1.0 {
                lim.tool_speed = true;
                out *= s_c;
            }
        }
        if !out.iter().all(|v| v.is_finite()) {
            // Cannot happen with finite limits; never let it through.
            self.stop("safety layer produced a non-finite velocity");
            out = DVector::zeros(n);
            lim.stopped = true;
        }
        // Snap tiny residues to exact rest so `at_rest` becomes true.
        if target.iter().all(|v| *v == 0.0) && out.iter().all(|v| v.abs() < 1e-12) {
            out.fill(0.0);
        }
        if lim != Limiting::default() {
            self.events += 1;
        }
        self.last_rad_s = out.clone();
        SafetyOutput {
            qdot_rad_s: out,
            limiting: lim,
        }
    }

    /// Largest `s <= 1` with `‖J_v s v‖ <= max_tool_speed` and `‖J_ω s v‖ <= max_angular`.
    fn tool_scale(&self, jac: &nalgebra::Matrix6xX<f64>, v: &DVector<f64>) -> f64 {
        let twist = jac * v;
        let lin = twist.fixed_rows::<3>(0).norm();
        let ang = twist.fixed_rows::<3>(3).norm();
        let mut s: f64 = 1.0;
        if lin > self.config.max_tool_speed_m_s {
            s = s.min(self.config.max_tool_speed_m_s / lin);
        }
        if ang > self.config.max_tool_angular_speed_rad_s {
            s = s.min(self.config.max_tool_angular_speed_rad_s / ang);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::pseudo_inverse;
    use crate::sda5f::right_arm;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    const DT: f64 = 0.004;

    fn layer() -> SafetyLayer {
        SafetyLayer::new(right_arm(0.0), SafetyConfig::default(), DT).unwrap()
    }

    fn q_regular() -> DVector<f64> {
        DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    }

    fn fresh<'a>(req: &'a DVector<f64>, q: &'a DVector<f64>) -> SafetyInput<'a> {
        SafetyInput {
            requested_rad_s: req,
            q_rad: q,
            command_age_s: 0.0,
            feature_age_s: 0.0,
        }
    }

    /// Runs `steps` cycles of a constant request along a consistent trajectory.
    fn run(s: &mut SafetyLayer, req: &DVector<f64>, q: &mut DVector<f64>, steps: usize) {
        for _ in 0..steps {
            let out = s.step(&fresh(req, q));
            *q += out.qdot_rad_s * DT;
        }
    }

    #[test]
    fn stopping_speed_solves_its_quadratic() {
        for (d, a) in [(0.1, 5.0), (1e-4, 2.0), (2.0, 10.0)] {
            let v = stopping_speed(d, a, DT);
            assert!((v * DT + v * v / (2.0 * a) - d).abs() < 1e-12);
        }
        assert_eq!(stopping_speed(-1.0, 5.0, DT), 0.0);
        assert_eq!(stopping_speed(f64::NAN, 5.0, DT), 0.0);
    }

    #[test]
    fn reaches_the_request_at_the_acceleration_limit_direction_kept() {
        let mut s = layer();
        let req = DVector::from_vec(vec![0.1, -0.05, 0.0, 0.02, 0.0, 0.0, 0.0]);
        let mut q = q_regular();
        let out = s.step(&fresh(&req, &q));
        // The largest change is 0.1 on joint 1: scaled to a·dt = 0.02.
        assert!((&out.qdot_rad_s - &req * 0.2).norm() < 1e-12);
        assert!(out.limiting.acceleration);
        run(&mut s, &req, &mut q, 10);
        assert!((s.last_output() - &req).norm() < 1e-12);
    }

    #[test]
    fn joint_speed_is_scaled_as_a_whole() {
        let mut s = layer();
        let mut q = q_regular();
        let req = DVector::from_vec(vec![10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        run(&mut s, &req, &mut q, 2000);
        let out = s.last_output().clone();
        // S limit 3.48·0.5 = 1.74 rad/s or the tool speed, whichever is lower; direction kept.
        assert!(out[0] <= 1.74 + 1e-12);
        assert!((out[6] / out[0] - 0.1).abs() < 1e-9);
    }

    #[test]
    fn tool_speed_limit_uses_the_jacobian() {
        let mut s = layer();
        let q = q_regular();
        let req = DVector::from_element(7, 1.0);
        let mut qq = q.clone();
        for _ in 0..500 {
            let out = s.step(&fresh(&req, &qq));
            let j = s.chain().jacobian(&qq).unwrap();
            let tw = j * &out.qdot_rad_s;
            assert!(tw.fixed_rows::<3>(0).norm() <= 0.25 + 1e-9);
            assert!(tw.fixed_rows::<3>(3).norm() <= 1.0 + 1e-9);
            qq += out.qdot_rad_s * DT;
        }
        assert!(s.last_output().iter().all(|v| *v > 0.0));
    }

    #[test]
    fn stops_before_a_position_limit() {
        let mut s = layer();
        let mut q = q_regular();
        // U (joint 4) upward: 0.6 -> upper 2.0 (margin 0.02).
        let mut req = DVector::zeros(7);
        req[3] = 1.5;
        run(&mut s, &req, &mut q, 2000);
        assert!(q[3] <= 2.0 - 0.02 + 1e-12, "q4 = {}", q[3]);
        assert!(q[3] > 2.0 - 0.03, "q4 = {}", q[3]);
        assert!(s.at_rest());
        // moving away is allowed
        req[3] = -0.5;
        let out = s.step(&fresh(&req, &q));
        assert!(out.qdot_rad_s[3] < 0.0);
    }

    #[test]
    fn watchdog_ramps_to_zero_and_recovers() {
        let mut s = layer();
        let mut q = q_regular();
        let req = DVector::from_element(7, 0.05);
        run(&mut s, &req, &mut q, 20);
        let before = s.last_output().amax();
        let late = SafetyInput {
            command_age_s: 1.0,
            ..fresh(&req, &q)
        };
        let out = s.step(&late);
        assert!(out.limiting.deadline_missed);
        assert!(out.qdot_rad_s.amax() < before);
        for _ in 0..10 {
            s.step(&late);
        }
        assert!(s.at_rest());
        let stale = SafetyInput {
            feature_age_s: 5.0,
            ..fresh(&req, &q)
        };
        assert!(s.step(&stale).limiting.stale_features);
        assert!(s.at_rest());
        // A fresh request moves again: the watchdog does not latch.
        assert!(s.step(&fresh(&req, &q)).qdot_rad_s.amax() > 0.0);
    }

    #[test]
    fn non_finite_request_latches_a_stop() {
        let mut s = layer();
        let mut q = q_regular();
        run(&mut s, &DVector::from_element(7, 0.05), &mut q, 20);
        let mut bad = DVector::from_element(7, 0.05);
        bad[2] = f64::NAN;
        let out = s.step(&fresh(&bad, &q));
        assert!(out.limiting.stopped);
        assert!(out.qdot_rad_s.iter().all(|v| v.is_finite()));
        assert!(s.stop_reason().unwrap().contains("joint 2"));
        // stays stopped even with a good request
        run(&mut s, &DVector::from_element(7, 0.05), &mut q, 20);
        assert!(s.at_rest());
        s.reset();
        assert!(
            s.step(&fresh(&DVector::from_element(7, 0.05), &q))
                .qdot_rad_s[0]
                > 0.0
        );
        let mut s2 = layer();
        let nan_q = DVector::from_element(7, f64::NAN);
        let out = s2.step(&fresh(&DVector::zeros(7), &nan_q));
        assert!(out.limiting.stopped && out.qdot_rad_s.iter().all(|v| *v == 0.0));
        assert!(s2.step(&fresh(&DVector::zeros(3), &q)).limiting.stopped);
    }

    #[test]
    fn config_round_trips_and_validates() {
        let c = SafetyConfig::default();
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<SafetyConfig>(&json).unwrap(), c);
        let partial: SafetyConfig = serde_json::from_str(r#"{"max_tool_speed_m_s": 0.1}"#).unwrap();
        assert_eq!(partial.max_tool_speed_m_s, 0.1);
        assert_eq!(partial.command_timeout_s, c.command_timeout_s);
        for bad in [
            SafetyConfig {
                velocity_fraction: 1.5,
                ..c.clone()
            },
            SafetyConfig {
                max_acceleration_rad_s2: 0.0,
                ..c.clone()
            },
            SafetyConfig {
                position_margin_rad: f64::NAN,
                ..c.clone()
            },
        ] {
            assert!(bad.validate().is_err());
        }
        assert!(SafetyLayer::new(right_arm(0.0), c, 0.0).is_err());
    }

    /// A request as a law would make it: `q̇ = -λ J⁺ e` for a random task Jacobian and error, which
    /// may be singular, huge or hold NaNs (a failed pseudo-inverse gives a NaN request).
    fn law_request(j: &DMatrix<f64>, e: &DVector<f64>) -> DVector<f64> {
        match pseudo_inverse(j, 1e-6) {
            Ok(p) => -(p * e) * 0.5,
            Err(_) => DVector::from_element(j.ncols(), f64::NAN),
        }
    }

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -10.0..10.0f64,
            1 => -1e6..1e6f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            2 => Just(0.0),
        ]
    }

    /// (task Jacobian 8×7, feature errors) per cycle; `rank` zeroes columns to make it singular.
    fn task() -> impl Strategy<Value = (Vec<f64>, Vec<f64>, usize)> {
        (
            prop::collection::vec(value(), 56),
            prop::collection::vec(value(), 8),
            0usize..7,
        )
    }

    fn check_output(
        s: &SafetyLayer,
        q: &DVector<f64>,
        out: &SafetyOutput,
        prev: &DVector<f64>,
        consistent: bool,
    ) -> std::result::Result<(), TestCaseError> {
        let v = &out.qdot_rad_s;
        prop_assert!(v.iter().all(|x| x.is_finite()), "non-finite {v}");
        for i in 0..7 {
            prop_assert!(v[i].abs() <= s.max_velocities()[i] * (1.0 + 1e-12));
        }
        if q.iter().all(|x| x.is_finite()) {
            let j = s.chain().jacobian(q).unwrap();
            let tw = j * v;
            prop_assert!(tw.fixed_rows::<3>(0).norm() <= 0.25 * (1.0 + 1e-9));
            prop_assert!(tw.fixed_rows::<3>(3).norm() <= 1.0 * (1.0 + 1e-9));
            let next = q + v * DT;
            for (i, jt) in s.chain().joints.iter().enumerate() {
                let inside = q[i] >= jt.lower_rad && q[i] <= jt.upper_rad;
                if inside {
                    prop_assert!(
                        next[i] <= jt.upper_rad + 1e-12 && next[i] >= jt.lower_rad - 1e-12,
                        "joint {i} leaves its limits: {} -> {}",
                        q[i],
                        next[i]
                    );
                }
            }
        }
        if consistent {
            let dv = (v - prev).amax();
            prop_assert!(
                dv <= 5.0 * DT * (1.0 + 1e-6),
                "acceleration {} rad/s²",
                dv / DT
            );
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Along a consistent trajectory (q integrates the output) with random law requests,
        /// singular and NaN ones included, and random ages: every output is finite, within the
        /// speed, tool-speed, position and acceleration limits.
        #[test]
        fn outputs_are_finite_and_within_limits(
            q0 in prop::collection::vec(0.0..1.0f64, 7),
            tasks in prop::collection::vec(task(), 1..6),
            ages in prop::collection::vec(prop_oneof![8 => 0.0..0.05f64, 1 => 0.0..1.0f64, 1 => Just(f64::NAN)], 6),
            repeat in 1usize..60,
        ) {
            let mut s = layer();
            let chain = right_arm(0.0);
            // start anywhere within the limits, including right at them
            let mut q = DVector::from_iterator(7, chain.joints.iter().zip(&q0).map(|(j, u)| {
                j.lower_rad + (j.upper_rad - j.lower_rad) * u
            }));
            for (k, (jv, ev, rank)) in tasks.iter().enumerate() {
                let mut j = DMatrix::from_vec(8, 7, jv.clone());
                for c in 0..*rank {
                    j.column_mut(c).fill(0.0);
                }
                let e = DVector::from_vec(ev.clone());
                let req = law_request(&j, &e);
                let age = ages[k % ages.len()];
                for _ in 0..repeat {
                    let prev = s.last_output().clone();
                    let out = s.step(&SafetyInput {
                        requested_rad_s: &req,
                        q_rad: &q,
                        command_age_s: age,
                        feature_age_s: age,
                    });
                    check_output(&s, &q, &out, &prev, true)?;
                    q += &out.qdot_rad_s * DT;
                }
            }
        }

        /// Random, unrelated states (joint positions anywhere, NaN included) and requests: the
        /// output is always finite and within the speed, tool-speed and position limits.
        #[test]
        fn random_states_give_finite_bounded_outputs(
            states in prop::collection::vec((prop::collection::vec(value(), 7), prop::collection::vec(value(), 7)), 1..20),
        ) {
            let mut s = layer();
            for (qv, rv) in &states {
                let q = DVector::from_vec(qv.iter().map(|x| x * 0.3).collect());
                let req = DVector::from_vec(rv.clone());
                let prev = s.last_output().clone();
                let out = s.step(&fresh(&req, &q));
                check_output(&s, &q, &out, &prev, false)?;
            }
        }
    }

    #[test]
    fn trapezoidal_steps_also_stop_before_the_limit() {
        let mut s = layer();
        let mut q = q_regular();
        let mut req = DVector::zeros(7);
        req[1] = -1.7; // L towards its lower limit -1.90
        let mut prev = DVector::zeros(7);
        for _ in 0..3000 {
            let out = s.step(&fresh(&req, &q));
            q += (&prev + &out.qdot_rad_s) * (DT / 2.0);
            prev = out.qdot_rad_s;
            assert!(q[1] >= -1.90 + 0.02 - 1e-12, "q2 = {}", q[1]);
        }
    }
}
