//! KUKA RobotSensorInterface (Ethernet RSI XML over UDP): the PC ("sensor") side as
//! [`RsiDriver`] and a faithful fake controller [`FakeKuka`] for tests and demos.
//!
//! Facts used (all from `docs/protocols.md` of the repository, part KUKA RSI, after the
//! KUKA.RobotSensorInterface manual and KUKA's and ROS-Industrial's RSI drivers): the PC is the UDP server and answers
//! each telegram to its source address (§1); one telegram per cycle, 4 ms (`#IPO_FAST`) or
//! 12 ms (§2); IPOC is echoed verbatim and steps by the cycle in ms on a real controller (§3);
//! corrections are absolute offsets from the axis positions at RSI start, in degrees
//! (`RSI_ON(#ABSOLUTE)`, §6); a reply that misses the next cycle counts as late, the controller
//! holds the previous correction, reports the run of late replies in `Delay D` and stops RSI when
//! it reaches `Timeout` (100, §5).
//!
//! **Velocity commands → corrections.** The driver keeps a [`VelocityStream`]: every telegram
//! (one controller cycle) the loop's latest request goes through the [`SafetyLayer`] and the safe
//! velocity is integrated (`q' = q + v dt`, `dt` = the nominal cycle) into the commanded joint
//! position; the reply carries `AKorr = degrees(q_cmd − q_start)`. A request counts as fresh for
//! [`SafetyConfig::command_timeout_s`] of controller time (IPOC-derived), then the robot ramps to
//! rest at the acceleration limit. A missing telegram (IPOC gap) is detected and counted; the
//! driver integrates only on telegrams it answers, so a lost cycle makes the robot move less,
//! never jump.
//!
//! **Stepped loops.** [`SteppedRobot::advance`] waits until the request is as old as `dt` in
//! controller time and, with [`RsiConfig::settle`] (default), until the robot is at rest again and
//! the controller has reported the final position. The joint motion per loop step is then fixed
//! by the controller's own cycle count, whatever time the loop spends rendering or tracking a
//! frame: a loop that runs slower than real time (rendered frames) stays consistent with the
//! robot's real-time motion. Without `settle`, `advance` returns once `dt` of controller time has
//! passed and the robot keeps moving under the request until its timeout (a real camera loop).
//!
//! **Silence.** [`CycleMonitor`] reports the controller as silent ([`LinkState::Silent`]) when no
//! telegram arrived for [`RsiConfig::silent_after_cycles`] cycles (1.5 by default, so within 3
//! cycles). One lost telegram already does that, so silence alone is transient; after
//! [`RsiConfig::lost_after_cycles`] (25 = 0.1 s) the link is [`LinkState::Lost`]: the safety
//! layer latches a stop, and commands and `advance` fail with
//! [`ControlError::ControllerSilent`].
//!
//! [`SafetyLayer`]: crate::robot::safety::SafetyLayer
//! [`SafetyConfig::command_timeout_s`]: crate::robot::safety::SafetyConfig::command_timeout_s
//! [`VelocityStream`]: crate::robot::stream::VelocityStream
//! [`SteppedRobot::advance`]: crate::robot::SteppedRobot::advance
//! [`ControlError::ControllerSilent`]: crate::ControlError::ControllerSilent

mod driver;
mod fake;
pub mod telegram;

pub use driver::{LinkState, RsiConfig, RsiDriver, RsiStats};
pub use fake::{FakeKuka, FakeKukaConfig, FakeKukaReport, ReceivedCorrection};
pub use telegram::{RobTelegram, RsiTags, SenReply};

/// Detects missing telegrams (IPOC gaps) and a silent controller; pure (the caller passes the
/// receive times).
#[derive(Debug, Clone)]
pub struct CycleMonitor {
    cycle_s: f64,
    silent_after_s: f64,
    ipoc_per_cycle: u64,
    last_rx_s: Option<f64>,
    last_ipoc: Option<u64>,
    missing: u64,
}

impl CycleMonitor {
    /// A monitor for cycle `cycle_s`, IPOC steps of `ipoc_per_cycle` per cycle, silence after
    /// `silent_after_cycles` cycles without a telegram.
    pub fn new(cycle_s: f64, ipoc_per_cycle: u64, silent_after_cycles: f64) -> Self {
        Self {
            cycle_s,
            silent_after_s: silent_after_cycles * cycle_s,
            ipoc_per_cycle: ipoc_per_cycle.max(1),
            last_rx_s: None,
            last_ipoc: None,
            missing: 0,
        }
    }

    /// A telegram with `ipoc` arrived at `t_s`: returns how many cycles are missing before it
    /// (0 when it is the next one, or the first, or when IPOC went backwards).
    pub fn on_telegram(&mut self, t_s: f64, ipoc: u64) -> u64 {
        let gap = match self.last_ipoc {
            Some(last) if ipoc > last => ((ipoc - last) / self.ipoc_per_cycle).saturating_sub(1),
            _ => 0,
        };
        self.missing += gap;
        self.last_ipoc = Some(ipoc);
        self.last_rx_s = Some(t_s);
        gap
    }

    /// `Some(silent_for_s)` when no telegram arrived for longer than the silence threshold.
    pub fn check(&self, t_s: f64) -> Option<f64> {
        let last = self.last_rx_s?;
        let silent = t_s - last;
        (silent > self.silent_after_s).then_some(silent)
    }

    /// When [`CycleMonitor::check`] will first report silence (receive-timeout planning).
    pub fn silence_due_s(&self) -> Option<f64> {
        self.last_rx_s.map(|t| t + self.silent_after_s)
    }

    /// Missing cycles so far.
    pub fn missing(&self) -> u64 {
        self.missing
    }

    /// The cycle, seconds.
    pub fn cycle_s(&self) -> f64 {
        self.cycle_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_is_reported_within_three_cycles() {
        let mut m = CycleMonitor::new(0.004, 4, 2.5);
        assert_eq!(m.check(1.0), None); // nothing yet: waiting, not silent
        for k in 0..10u64 {
            assert_eq!(m.on_telegram(k as f64 * 0.004, 1000 + 4 * k), 0);
            assert_eq!(m.check(k as f64 * 0.004 + 0.0039), None);
        }
        let last = 9.0 * 0.004;
        // the next telegram is due at +1 cycle; silence is declared after 2.5 cycles
        assert_eq!(m.check(last + 0.004 * 2.4), None);
        let s = m.check(last + 0.004 * 2.6).unwrap();
        assert!(s < 3.0 * 0.004);
        assert!((m.silence_due_s().unwrap() - (last + 0.01)).abs() < 1e-12);
    }

    #[test]
    fn ipoc_gaps_count_missing_cycles() {
        let mut m = CycleMonitor::new(0.004, 4, 2.5);
        m.on_telegram(0.0, 100);
        assert_eq!(m.on_telegram(0.004, 104), 0);
        assert_eq!(m.on_telegram(0.012, 112), 1);
        assert_eq!(m.on_telegram(0.024, 124), 2);
        assert_eq!(m.on_telegram(0.028, 90), 0); // backwards (restart): no gap
        assert_eq!(m.missing(), 3);
        // simulators step IPOC by 1
        let mut s = CycleMonitor::new(0.004, 1, 2.5);
        s.on_telegram(0.0, 7);
        assert_eq!(s.on_telegram(0.008, 9), 1);
    }
}
