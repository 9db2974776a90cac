//! [`RealTimeSim`]: a robot that exists only in software, moved in real time: the dry run of a
//! live servo task (`[robot] url = "sim"`). A thread ticks a [`VelocityStream`] (the drivers'
//! per-cycle core: the safety layer, then the integration of the safe velocity) every cycle of
//! the host's clock, so the loop sees what a driver would make of its commands (speed,
//! acceleration and position limits, the command timeout, stale features) with nothing on a
//! wire. The camera is whatever the task gives: a live camera sees nothing move.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::DVector;

use super::safety::SafetyConfig;
use super::stream::{Integration, VelocityStream};
use super::Robot;
use crate::error::{ControlError, Result};
use crate::kinematics::SerialChain;

/// A kinematic robot integrated on the host clock; see the module doc.
pub struct RealTimeSim {
    stream: Arc<Mutex<VelocityStream>>,
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    dof: usize,
}

impl RealTimeSim {
    /// Starts the robot at rest at `q0_rad` (finite, within the chain's limits), ticking every
    /// `cycle_s` seconds (finite, > 0) through a safety layer with `safety`.
    pub fn start(
        chain: SerialChain,
        safety: SafetyConfig,
        q0_rad: DVector<f64>,
        cycle_s: f64,
    ) -> Result<Self> {
        if !(cycle_s.is_finite() && cycle_s > 0.0) {
            return Err(ControlError::InvalidInput {
                what: "simulation cycle cycle_s".into(),
                problem: format!("{cycle_s} must be finite and > 0"),
            });
        }
        chain.check_limits(&q0_rad)?;
        let dof = chain.dof();
        let stream = Arc::new(Mutex::new(VelocityStream::new(
            chain,
            safety,
            cycle_s,
            q0_rad,
            Integration::Euler,
        )?));
        let quit = Arc::new(AtomicBool::new(false));
        let thread = {
            let (stream, quit) = (stream.clone(), quit.clone());
            std::thread::Builder::new()
                .name("vservo-sim-robot".into())
                .spawn(move || {
                    let period = Duration::from_secs_f64(cycle_s);
                    let start = Instant::now();
                    let mut k: u32 = 0;
                    while !quit.load(Ordering::SeqCst) {
                        k = k.wrapping_add(1);
                        let due = start + period * k;
                        if let Some(wait) = due.checked_duration_since(Instant::now()) {
                            std::thread::sleep(wait);
                        }
                        // A poisoned lock (a panic elsewhere) ends the simulation.
                        let Ok(mut s) = stream.lock() else { break };
                        s.tick(cycle_s);
                    }
                })
                .map_err(|e| ControlError::InvalidInput {
                    what: "simulation thread".into(),
                    problem: e.to_string(),
                })?
        };
        Ok(Self {
            stream,
            quit,
            thread: Some(thread),
            dof,
        })
    }

    fn with<T>(&self, f: impl FnOnce(&mut VelocityStream) -> Result<T>) -> Result<T> {
        let mut s = self.stream.lock().map_err(|_| ControlError::InvalidInput {
            what: "simulated robot".into(),
            problem: "its thread panicked".into(),
        })?;
        f(&mut s)
    }

    /// Cycles ticked so far.
    pub fn cycles(&self) -> u64 {
        self.with(|s| Ok(s.cycles())).unwrap_or(0)
    }
}

impl Robot for RealTimeSim {
    fn dof(&self) -> usize {
        self.dof
    }

    fn joint_positions(&self) -> Result<DVector<f64>> {
        self.with(|s| Ok(s.target_q().clone()))
    }

    fn command_joint_velocities(&mut self, qdot_rad_s: &DVector<f64>) -> Result<()> {
        self.command_with_feature_age(qdot_rad_s, 0.0)
    }

    fn stop(&mut self) -> Result<()> {
        self.with(|s| {
            s.request_stop();
            Ok(())
        })
    }

    fn command_with_feature_age(
        &mut self,
        qdot_rad_s: &DVector<f64>,
        feature_age_s: f64,
    ) -> Result<()> {
        self.with(|s| s.request(qdot_rad_s, feature_age_s))
    }
}

impl Drop for RealTimeSim {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The commanded velocity moves the joints through the safety layer (acceleration-limited,
    /// then at the asked speed); without fresh commands the command timeout brings it to rest; a
    /// non-finite command is refused. Judged by the cycles the thread ticked, not by waiting for
    /// a time.
    #[test]
    // 1.5708 rad: the example cell's start joint, not π/2.
    #[allow(clippy::approx_constant)]
    fn moves_by_the_safe_velocity_and_refuses_a_non_finite_command() {
        let chain = crate::kr210::kr210_l150();
        let q0 = DVector::from_vec(vec![0.0, -0.5, 0.5, 0.0, 1.5708, 0.0]);
        let safety = SafetyConfig::default();
        let mut sim = RealTimeSim::start(chain, safety, q0.clone(), 0.004).unwrap();
        let qd = DVector::from_vec(vec![0.05, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let wait_cycles = |sim: &RealTimeSim, n: u64| {
            let until = sim.cycles() + n;
            while sim.cycles() < until {
                std::thread::yield_now();
            }
        };
        // Command as a servo loop does (fresh requests) until joint 1 has moved 0.01 rad (0.2 s
        // at 0.05 rad/s), within 5000 cycles (20 s).
        let mut moved = 0.0;
        while sim.cycles() < 5000 {
            sim.command_joint_velocities(&qd).unwrap();
            moved = sim.joint_positions().unwrap()[0] - q0[0];
            if moved > 0.01 {
                break;
            }
            wait_cycles(&sim, 1);
        }
        assert!(moved > 0.01, "joint 1 moved {moved} rad");
        let q = sim.joint_positions().unwrap();
        for j in 1..6 {
            assert!((q[j] - q0[j]).abs() < 1e-12, "joint {j} moved");
        }
        // No more commands: the 0.1 s timeout ramps it to rest.
        wait_cycles(&sim, 100);
        let a = sim.joint_positions().unwrap();
        wait_cycles(&sim, 50);
        let b = sim.joint_positions().unwrap();
        assert_eq!(a, b, "still moving after the command timeout");
        let bad = DVector::from_vec(vec![f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(sim.command_joint_velocities(&bad).is_err());
        assert!(sim.command_joint_velocities(&DVector::zeros(5)).is_err());
        assert!(sim.joint_positions().unwrap().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn bad_start_is_an_error() {
        let chain = crate::kr210::kr210_l150();
        let safety = SafetyConfig::default();
        let q0 = DVector::from_vec(vec![10.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(RealTimeSim::start(chain.clone(), safety.clone(), q0, 0.004).is_err());
        let q0 = DVector::zeros(6);
        assert!(RealTimeSim::start(chain, safety, q0, 0.0).is_err());
    }
}
