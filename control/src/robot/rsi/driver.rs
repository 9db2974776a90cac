//! [`RsiDriver`]: the UDP server side of RSI, one channel (one controller / one arm) per driver.

use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::telegram::{
    axes_from_joints, format_sen, joints_from_axes, parse_rob, RsiTags, SenReply,
};
use super::CycleMonitor;
use crate::error::{check_positive, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::robot::safety::SafetyConfig;
use crate::robot::stream::{Integration, VelocityStream};
use crate::robot::wait::{lock, AdvanceWait};
use crate::robot::{Robot, SteppedRobot};

/// Settings of an [`RsiDriver`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RsiConfig {
    /// The RSI cycle, seconds: 0.004 (`#IPO_FAST`) or 0.012 (`#IPO`).
    pub cycle_s: f64,
    /// IPOC increment per cycle: 4 on a real controller at 4 ms (a ms clock), 1 on simulators.
    pub ipoc_per_cycle: u64,
    /// Channel names of the controller's Ethernet config.
    pub tags: RsiTags,
    /// No telegram for this many cycles = the controller is silent (default 1.5: reported within
    /// 3 cycles even with a millisecond of scheduling latency).
    pub silent_after_cycles: f64,
    /// Silent for this many cycles = the link is lost (latched stop; default 25 = 0.1 s at 4 ms).
    pub lost_after_cycles: f64,
    /// The safety layer (its `command_timeout_s` is how long a request is applied).
    pub safety: SafetyConfig,
    /// `advance` also waits until the robot is at rest again (see the module doc).
    pub settle: bool,
    /// `advance(dt)` gives up (controller silent) after `4 dt` plus this, seconds: a backstop,
    /// silence itself is detected from the telegrams (controller time may run slower than the
    /// wall clock on a loaded machine, hence the factor).
    pub advance_timeout_s: f64,
    /// How long the driver keeps answering after a stop on exit, seconds.
    pub stop_timeout_s: f64,
}

impl Default for RsiConfig {
    fn default() -> Self {
        Self {
            cycle_s: 0.004,
            ipoc_per_cycle: 4,
            tags: RsiTags::default(),
            silent_after_cycles: 1.5,
            lost_after_cycles: 25.0,
            safety: SafetyConfig::default(),
            settle: true,
            advance_timeout_s: 2.0,
            stop_timeout_s: 1.0,
        }
    }
}

/// State of the link to the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkState {
    /// Bound, no telegram yet.
    Waiting,
    /// Telegrams arrive and are answered.
    Running,
    /// No telegram for [`RsiConfig::silent_after_cycles`] (reported within 3 cycles). Transient:
    /// the next telegram makes the link `Running` again, and a request made before the silence
    /// has aged by the IPOC gap by then, so the robot ramps to rest instead of resuming it.
    Silent {
        /// How long nothing has arrived, seconds.
        silent_s: f64,
    },
    /// Silent for longer than [`RsiConfig::lost_after_cycles`]: the safety layer is latched
    /// stopped, commands and `advance` fail.
    Lost {
        /// How long nothing had arrived when the link was declared lost, seconds.
        silent_s: f64,
    },
    /// The link ended (stop on exit, socket error).
    Stopped {
        /// Why.
        reason: String,
    },
}

/// Counters of an [`RsiDriver`].
#[derive(Debug, Clone, Default, Serialize)]
pub struct RsiStats {
    /// Telegrams received and parsed.
    pub telegrams: u64,
    /// Replies sent.
    pub replies: u64,
    /// Cycles missing between telegrams (IPOC gaps).
    pub missing_cycles: u64,
    /// Datagrams that were not a valid telegram (not answered).
    pub malformed: u64,
    /// Telegrams without `AIPos` (the short first frame of RSI <= 2.3; not answered).
    pub skipped_empty: u64,
    /// Largest `Delay D` the controller reported.
    pub max_delay_reported: u64,
    /// Replies the controller reported late (held, not applied); the commanded position was
    /// rewound to the last applied one for each.
    pub late_replies: u64,
    /// Cycles in which the safety layer limited the request.
    pub limited_cycles: u64,
    /// How long the controller had been silent when that was detected, seconds.
    pub silent_detected_s: Option<f64>,
    /// Times the controller went silent.
    pub silences: u64,
    /// The last malformed datagram's error.
    pub last_error: Option<String>,
    /// Why the safety layer latched a stop, if it did.
    pub safety_stop: Option<String>,
}

struct Shared {
    state: LinkState,
    stream: Option<VelocityStream>,
    start_q: Option<DVector<f64>>,
    measured_q: Option<DVector<f64>>,
    stats: RsiStats,
    reply_times_ns: Vec<u32>,
    rest_telegrams: u64,
    quit_at: Option<Instant>,
    /// Commanded positions of the last replies (oldest first), for rewinding after late ones.
    sent: std::collections::VecDeque<DVector<f64>>,
    prev_delay: u64,
}

type Inner = Arc<(Mutex<Shared>, Condvar)>;

/// The PC side of one RSI channel; see the [module doc](super).
///
/// Binding starts a thread that answers every telegram. Dropping the driver ramps the robot to
/// rest, sends a final reply with the stop element and ends the thread.
pub struct RsiDriver {
    inner: Inner,
    thread: Option<JoinHandle<()>>,
    chain: SerialChain,
    config: RsiConfig,
    local: SocketAddr,
    name: String,
}

impl RsiDriver {
    /// Binds `addr` (the controller's `IP_NUMBER:PORT`; port 0 picks a free one) for `chain`.
    pub fn bind(addr: &str, chain: SerialChain, config: RsiConfig) -> Result<Self> {
        check_positive("RsiConfig::cycle_s", config.cycle_s)?;
        check_positive("RsiConfig::silent_after_cycles", config.silent_after_cycles)?;
        config.safety.validate()?;
        if chain.dof() > 12 {
            return Err(ControlError::InvalidInput {
                what: format!("RSI driver for {}", chain.name),
                problem: format!("{} joints, at most 12 (A1-A6, E1-E6)", chain.dof()),
            });
        }
        let io = |problem: std::io::Error| ControlError::Io {
            what: format!("RSI: bind {addr}"),
            problem: problem.to_string(),
        };
        let sock = UdpSocket::bind(addr).map_err(io)?;
        let local = sock.local_addr().map_err(io)?;
        let inner: Inner = Arc::new((
            Mutex::new(Shared {
                state: LinkState::Waiting,
                stream: None,
                start_q: None,
                measured_q: None,
                stats: RsiStats::default(),
                reply_times_ns: Vec::new(),
                rest_telegrams: 0,
                quit_at: None,
                sent: std::collections::VecDeque::new(),
                prev_delay: 0,
            }),
            Condvar::new(),
        ));
        let thread = {
            let inner = inner.clone();
            let chain = chain.clone();
            let config = config.clone();
            std::thread::Builder::new()
                .name(format!("rsi-{local}"))
                .spawn(move || serve(sock, inner, chain, config))
                .map_err(|e| ControlError::Io {
                    what: format!("RSI {local}: start the driver thread"),
                    problem: e.to_string(),
                })?
        };
        Ok(Self {
            inner,
            thread: Some(thread),
            chain,
            config,
            local,
            name: format!("RSI {local}"),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Waits until the first telegram was answered (`Running`), at most `timeout_s`.
    pub fn wait_running(&self, timeout_s: f64) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s.max(0.0));
        let mut g = lock(&self.inner.0);
        loop {
            match &g.state {
                LinkState::Running => return Ok(()),
                LinkState::Stopped { reason } => {
                    return Err(ControlError::Stopped {
                        what: self.name.clone(),
                        reason: reason.clone(),
                    })
                }
                _ => {}
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ControlError::ControllerSilent {
                    what: format!("{} (waiting for the first telegram)", self.name),
                    silent_s: timeout_s,
                });
            }
            g = self
                .inner
                .1
                .wait_timeout(g, deadline - now)
                .map(|r| r.0)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }

    /// The link state.
    pub fn state(&self) -> LinkState {
        lock(&self.inner.0).state.clone()
    }

    /// The counters.
    pub fn stats(&self) -> RsiStats {
        let g = lock(&self.inner.0);
        let mut s = g.stats.clone();
        s.safety_stop = g
            .stream
            .as_ref()
            .and_then(|st| st.safety().stop_reason().map(String::from));
        s
    }

    /// Time from receiving each telegram to having sent its reply, nanoseconds (the first
    /// million replies).
    pub fn reply_times_ns(&self) -> Vec<u32> {
        lock(&self.inner.0).reply_times_ns.clone()
    }

    /// Joint positions when RSI started (the origin of the absolute corrections), rad.
    pub fn start_q(&self) -> Option<DVector<f64>> {
        lock(&self.inner.0).start_q.clone()
    }

    /// The joint positions the driver commands now, rad.
    pub fn commanded_q(&self) -> Option<DVector<f64>> {
        lock(&self.inner.0)
            .stream
            .as_ref()
            .map(|s| s.target_q().clone())
    }

    fn check_link(&self, g: &Shared) -> Result<()> {
        match &g.state {
            LinkState::Running => Ok(()),
            LinkState::Waiting => Err(ControlError::ControllerSilent {
                what: format!("{} (no telegram yet)", self.name),
                silent_s: 0.0,
            }),
            LinkState::Silent { .. } => Ok(()),
            LinkState::Lost { silent_s } => Err(ControlError::ControllerSilent {
                what: self.name.clone(),
                silent_s: *silent_s,
            }),
            LinkState::Stopped { reason } => Err(ControlError::Stopped {
                what: self.name.clone(),
                reason: reason.clone(),
            }),
        }
    }
}

impl Robot for RsiDriver {
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    fn joint_positions(&self) -> Result<DVector<f64>> {
        let g = lock(&self.inner.0);
        self.check_link(&g)?;
        g.measured_q
            .clone()
            .ok_or_else(|| ControlError::ControllerSilent {
                what: format!("{} (no joint positions yet)", self.name),
                silent_s: 0.0,
            })
    }

    fn command_joint_velocities(&mut self, qdot_rad_s: &DVector<f64>) -> Result<()> {
        self.command_with_feature_age(qdot_rad_s, 0.0)
    }

    fn command_with_feature_age(
        &mut self,
        qdot_rad_s: &DVector<f64>,
        feature_age_s: f64,
    ) -> Result<()> {
        let mut g = lock(&self.inner.0);
        let link = self.check_link(&g);
        let stream = g
            .stream
            .as_mut()
            .ok_or_else(|| ControlError::ControllerSilent {
                what: format!("{} (no telegram yet)", self.name),
                silent_s: 0.0,
            })?;
        if let Err(e) = link {
            stream.request_stop();
            return Err(e);
        }
        stream.request(qdot_rad_s, feature_age_s)
    }

    fn stop(&mut self) -> Result<()> {
        if let Some(s) = lock(&self.inner.0).stream.as_mut() {
            s.request_stop();
        }
        Ok(())
    }
}

impl SteppedRobot for RsiDriver {
    fn chain(&self) -> &SerialChain {
        &self.chain
    }

    fn link_report(&self) -> Option<String> {
        Some(format!("{}: {:?}", self.name, self.stats()))
    }

    fn reply_times_ns(&self) -> Vec<u32> {
        RsiDriver::reply_times_ns(self)
    }

    /// Waits for `dt_s` of controller time under the last request (and, with `settle`, for
    /// rest); fails when the controller is or goes silent.
    fn advance(&mut self, dt_s: f64) -> Result<()> {
        let what = format!("{} (advance waited for cycles)", self.name);
        let wait = AdvanceWait {
            dt_s,
            timeout_s: self.config.advance_timeout_s,
            max_wait: Duration::MAX,
            what: &what,
        };
        wait.run(&self.inner, |g| {
            self.check_link(g)?;
            Ok(g.stream.as_ref().is_some_and(|st| {
                let aged = st.request_age_s() >= dt_s - 1e-9;
                let rested = !self.config.settle || (st.at_rest() && g.rest_telegrams >= 2);
                aged && rested
            }))
        })
    }
}

impl Drop for RsiDriver {
    /// Explicit stop on exit: the robot ramps to rest, the last reply carries the stop element.
    fn drop(&mut self) {
        {
            let mut g = lock(&self.inner.0);
            g.quit_at = Some(Instant::now());
            if let Some(s) = g.stream.as_mut() {
                s.request_stop();
            }
        }
        self.inner.1.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The driver thread: answer every telegram within its cycle.
fn serve(sock: UdpSocket, inner: Inner, chain: SerialChain, config: RsiConfig) {
    let n = chain.dof();
    let cycle = config.cycle_s;
    let t0 = Instant::now();
    let mut monitor = CycleMonitor::new(cycle, config.ipoc_per_cycle, config.silent_after_cycles);
    let mut buf = [0u8; 4096];
    let set_state = |g: &mut Shared, s: LinkState| {
        g.state = s;
        inner.1.notify_all();
    };
    loop {
        let now_s = t0.elapsed().as_secs_f64();
        let wait = match monitor.silence_due_s() {
            Some(due) if due > now_s => (due - now_s + 1e-4).min(cycle),
            _ => cycle,
        };
        let _ = sock.set_read_timeout(Some(Duration::from_secs_f64(wait.max(1e-4))));
        match sock.recv_from(&mut buf) {
            Ok((len, from)) => {
                let rx = Instant::now();
                let parsed = std::str::from_utf8(&buf[..len])
                    .map_err(|e| ControlError::Protocol {
                        what: "RSI telegram".into(),
                        problem: format!("not UTF-8: {e}"),
                    })
                    .and_then(parse_rob);
                let mut g = lock(&inner.0);
                let tel = match parsed {
                    Ok(t) => t,
                    Err(e) => {
                        g.stats.malformed += 1;
                        g.stats.last_error = Some(e.to_string());
                        continue;
                    }
                };
                let Some(ai) = tel.aipos else {
                    g.stats.skipped_empty += 1;
                    continue;
                };
                let gap = monitor.on_telegram(rx.duration_since(t0).as_secs_f64(), tel.ipoc);
                g.stats.telegrams += 1;
                g.stats.missing_cycles += gap;
                // Replies the controller did not apply: new late cycles (Delay D counts them,
                // consecutively on KUKA's reading, §5; both a reset and a cumulative counter work
                // here) minus the cycles whose telegram never reached us (no reply was sent).
                let mut unapplied = 0;
                if let Some(d) = tel.delay {
                    g.stats.max_delay_reported = g.stats.max_delay_reported.max(d);
                    let new_late = if d >= g.prev_delay {
                        d - g.prev_delay
                    } else {
                        d
                    };
                    g.prev_delay = d;
                    unapplied = new_late.saturating_sub(gap) as usize;
                }
                let q = match joints_from_axes(&ai, tel.eipos.as_ref(), n) {
                    Ok(q) if q.iter().all(|x| x.is_finite()) => {
                        DVector::from_iterator(n, q.iter().map(|d| d.to_radians()))
                    }
                    Ok(_) => {
                        g.stats.malformed += 1;
                        g.stats.last_error = Some("RSI telegram: non-finite AIPos/EIPos".into());
                        continue;
                    }
                    Err(e) => {
                        g.stats.malformed += 1;
                        g.stats.last_error = Some(e.to_string());
                        continue;
                    }
                };
                g.measured_q = Some(q.clone());
                let elapsed = if g.stream.is_none() {
                    match VelocityStream::new(
                        chain.clone(),
                        config.safety.clone(),
                        cycle,
                        q.clone(),
                        Integration::Euler,
                    ) {
                        Ok(s) => g.stream = Some(s),
                        Err(e) => {
                            set_state(
                                &mut g,
                                LinkState::Stopped {
                                    reason: e.to_string(),
                                },
                            );
                            return;
                        }
                    }
                    g.start_q = Some(q);
                    0.0
                } else {
                    (gap + 1) as f64 * cycle
                };
                if matches!(g.state, LinkState::Waiting | LinkState::Silent { .. }) {
                    set_state(&mut g, LinkState::Running);
                }
                let quitting = g.quit_at.is_some();
                let Some(start) = g.start_q.clone() else {
                    continue;
                };
                let mut rewind = None;
                if unapplied > 0 {
                    g.stats.late_replies += unapplied as u64;
                    let len = g.sent.len();
                    rewind = Some(if len > unapplied {
                        g.sent[len - 1 - unapplied].clone()
                    } else {
                        start.clone()
                    });
                    g.sent.truncate(len.saturating_sub(unapplied));
                }
                let Some(stream) = g.stream.as_mut() else {
                    continue;
                };
                if quitting {
                    stream.request_stop();
                }
                if let Some(held) = &rewind {
                    // the controller holds the correction sent `unapplied` replies before the last
                    stream.rewind_to(held);
                }
                let out = stream.tick(elapsed);
                let limited = out.limiting != Default::default();
                let at_rest = stream.at_rest();
                let corr: Vec<f64> = (stream.target_q() - &start)
                    .iter()
                    .map(|r| r.to_degrees())
                    .collect();
                let (axis_deg, ext_deg) = axes_from_joints(&corr);
                let commanded = stream.target_q().clone();
                let stop_now = quitting && at_rest;
                let reply = SenReply {
                    axis_deg,
                    ext_deg,
                    stop: stop_now,
                    ipoc: tel.ipoc,
                };
                match format_sen(&reply, &config.tags) {
                    Ok(text) => {
                        if sock.send_to(text.as_bytes(), from).is_ok() {
                            g.stats.replies += 1;
                            g.sent.push_back(commanded);
                            if g.sent.len() > 256 {
                                g.sent.pop_front();
                            }
                            let dt_ns = rx.elapsed().as_nanos().min(u32::MAX as u128) as u32;
                            if g.reply_times_ns.len() < 1_000_000 {
                                g.reply_times_ns.push(dt_ns);
                            }
                        }
                    }
                    Err(e) => {
                        // Unreachable with a finite start and safety output; never send it.
                        if let Some(s) = g.stream.as_mut() {
                            s.latch_stop(e.to_string());
                        }
                    }
                }
                if limited {
                    g.stats.limited_cycles += 1;
                }
                g.rest_telegrams = if at_rest { g.rest_telegrams + 1 } else { 0 };
                inner.1.notify_all();
                if stop_now {
                    set_state(
                        &mut g,
                        LinkState::Stopped {
                            reason: "stopped on exit".into(),
                        },
                    );
                    return;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                let mut g = lock(&inner.0);
                let now_s = t0.elapsed().as_secs_f64();
                if let Some(silent_s) = monitor.check(now_s) {
                    match g.state {
                        LinkState::Running => {
                            g.stats.silences += 1;
                            if g.stats.silent_detected_s.is_none() {
                                g.stats.silent_detected_s = Some(silent_s);
                            }
                            set_state(&mut g, LinkState::Silent { silent_s });
                        }
                        LinkState::Silent { .. } if silent_s > config.lost_after_cycles * cycle => {
                            if let Some(s) = g.stream.as_mut() {
                                s.latch_stop(format!("controller silent for {silent_s:.3} s"));
                            }
                            set_state(&mut g, LinkState::Lost { silent_s });
                        }
                        LinkState::Silent { .. } => g.state = LinkState::Silent { silent_s },
                        _ => {}
                    }
                }
                if let Some(q) = g.quit_at {
                    let silent = matches!(g.state, LinkState::Lost { .. } | LinkState::Waiting);
                    if silent || q.elapsed().as_secs_f64() > config.stop_timeout_s {
                        set_state(
                            &mut g,
                            LinkState::Stopped {
                                reason: "stopped on exit".into(),
                            },
                        );
                        return;
                    }
                }
            }
            Err(e) => {
                let mut g = lock(&inner.0);
                set_state(
                    &mut g,
                    LinkState::Stopped {
                        reason: format!("socket error: {e}"),
                    },
                );
                return;
            }
        }
    }
}
