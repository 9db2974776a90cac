//! [`FakeKuka`]: a fake KR C4 with RSI for tests and demos, following §9 of
//! `docs/protocols.md` (part KUKA RSI) of the repository.
//!
//! It is a UDP client on an ephemeral port that sends a `<Rob Type="KUKA">` telegram every cycle
//! (real 4 ms by default, paced on the wall clock) to the PC, IPOC stepping by the cycle in ms;
//! it accepts a reply only if it parses, echoes the current IPOC and arrives before the next
//! tick; otherwise the cycle is late, the previous correction is held (HOLDON = 1), `Delay D`
//! counts the run of late cycles and RSI stops when it reaches `Timeout` (100). Absolute mode:
//! `AIPos = start + AKorr` (joint 7 from `EKorr.E1`), limited to the joint limits.
//!
//! Every reply it receives is checked and recorded, on time or not: non-finite values, a
//! correction beyond AXISCORRMON `Max`, a position outside the joint limits, or a per-cycle speed
//! above the chain's (URDF) speed limit are [`FakeKukaReport::violations`]; tests assert there
//! are none. Faults can be injected: dropped telegrams (seeded), malformed telegrams at given
//! cycles, going silent, a short first frame.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::telegram::{
    axes_from_joints, format_rob, joints_from_axes, parse_sen, RobTelegram, RsiTags,
};
use crate::error::{check_vector, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::robot::wait::lock;

/// Behaviour and injected faults of a [`FakeKuka`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FakeKukaConfig {
    /// Cycle, seconds (0.004 = `#IPO_FAST`).
    pub cycle_s: f64,
    /// IPOC of the first telegram.
    pub ipoc_start: u64,
    /// IPOC increment per cycle (4 = ms clock at 4 ms; 1 = simulator mode).
    pub ipoc_step: u64,
    /// Decimals of the telegram values (`Precision`).
    pub precision: usize,
    /// Channel names expected in the replies.
    pub tags: RsiTags,
    /// RSI stops when this many consecutive cycles were late (`Timeout`).
    pub late_timeout: u64,
    /// AXISCORRMON `Max`: RSI stops if a correction exceeds it, degrees.
    pub max_correction_deg: f64,
    /// Probability that a telegram is not sent (lost), seeded.
    pub drop_probability: f64,
    /// Seed of the drops.
    pub seed: u64,
    /// Cycles at which a malformed datagram is sent instead of the telegram.
    pub malformed_cycles: Vec<u64>,
    /// Stop sending (silently, no error) from this cycle on.
    pub silent_from_cycle: Option<u64>,
    /// Send a nearly empty `<Rob>` first (RSI <= 2.3 behaviour).
    pub short_first_frame: bool,
}

impl Default for FakeKukaConfig {
    fn default() -> Self {
        Self {
            cycle_s: 0.004,
            ipoc_start: 762_192,
            ipoc_step: 4,
            precision: 4,
            tags: RsiTags::default(),
            late_timeout: 100,
            max_correction_deg: 180.0,
            drop_probability: 0.0,
            seed: 1,
            malformed_cycles: Vec::new(),
            silent_from_cycle: None,
            short_first_frame: false,
        }
    }
}

/// One reply as the fake received it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedCorrection {
    /// Cycle it answered (by IPOC), or the cycle it arrived in when its IPOC was unknown.
    pub cycle: u64,
    /// Echoed IPOC.
    pub ipoc: u64,
    /// Arrived before the next tick with the current IPOC.
    pub on_time: bool,
    /// Corrections per joint, degrees.
    pub correction_deg: Vec<f64>,
    /// The stop element was set.
    pub stop: bool,
}

/// What the fake saw.
#[derive(Debug, Clone, Default)]
pub struct FakeKukaReport {
    /// Cycles run.
    pub cycles: u64,
    /// Telegrams sent.
    pub telegrams_sent: u64,
    /// Telegrams dropped on purpose.
    pub dropped: u64,
    /// Malformed datagrams sent on purpose.
    pub malformed_sent: u64,
    /// Cycles answered on time.
    pub on_time: u64,
    /// Cycles without an on-time reply.
    pub late: u64,
    /// Largest `Delay D` (consecutive late cycles).
    pub max_delay: u64,
    /// Replies that did not parse.
    pub unparsable: u64,
    /// Every limit or finiteness violation seen in a reply.
    pub violations: Vec<String>,
    /// Every reply received.
    pub received: Vec<ReceivedCorrection>,
    /// Largest per-cycle joint speed commanded, as a fraction of the joint's limit.
    pub max_speed_fraction: f64,
    /// Why RSI stopped, if it did.
    pub stopped: Option<String>,
    /// Actual joint positions, rad.
    pub q_rad: Vec<f64>,
}

struct State {
    report: FakeKukaReport,
}

/// A fake KUKA controller on loopback; see the module doc. Dropping it ends its thread.
pub struct FakeKuka {
    state: Arc<Mutex<State>>,
    quit: Arc<AtomicBool>,
    silent: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// splitmix64: the fake's seeded drop decisions (no external RNG in the library).
fn next_unit(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

impl FakeKuka {
    /// Starts sending to `pc` (the driver's address) with the robot at `q0_rad` (within the
    /// chain's limits; at most 12 joints).
    pub fn start(
        pc: SocketAddr,
        chain: SerialChain,
        q0_rad: DVector<f64>,
        config: FakeKukaConfig,
    ) -> Result<Self> {
        check_vector("fake KUKA start joints", &q0_rad, chain.dof())?;
        chain.check_limits(&q0_rad)?;
        if chain.dof() > 12 {
            return Err(ControlError::InvalidInput {
                what: "fake KUKA".into(),
                problem: format!("{} joints, at most 12", chain.dof()),
            });
        }
        let io = |e: std::io::Error| ControlError::Io {
            what: "fake KUKA: socket".into(),
            problem: e.to_string(),
        };
        let bind = if pc.is_ipv4() {
            "127.0.0.1:0"
        } else {
            "[::1]:0"
        };
        let sock = UdpSocket::bind(bind).map_err(io)?;
        let state = Arc::new(Mutex::new(State {
            report: FakeKukaReport {
                q_rad: q0_rad.iter().copied().collect(),
                ..Default::default()
            },
        }));
        let quit = Arc::new(AtomicBool::new(false));
        let silent = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, quit, silent) = (state.clone(), quit.clone(), silent.clone());
            std::thread::Builder::new()
                .name("fake-kuka".into())
                .spawn(move || run(sock, pc, chain, q0_rad, config, state, quit, silent))
                .map_err(|e| ControlError::Io {
                    what: "fake KUKA: start thread".into(),
                    problem: e.to_string(),
                })?
        };
        Ok(Self {
            state,
            quit,
            silent,
            thread: Some(thread),
        })
    }

    /// A copy of what the fake saw so far.
    pub fn report(&self) -> FakeKukaReport {
        lock(&self.state).report.clone()
    }

    /// Actual joint positions, rad.
    pub fn q(&self) -> DVector<f64> {
        DVector::from_vec(lock(&self.state).report.q_rad.clone())
    }

    /// Stops sending telegrams from now on (a controller that stops answering).
    pub fn go_silent(&self) {
        self.silent.store(true, Ordering::SeqCst);
    }

    /// Ends the fake and returns its final report.
    pub fn finish(mut self) -> FakeKukaReport {
        self.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.report()
    }
}

impl Drop for FakeKuka {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Checks a received correction; returns the violations (empty when fine).
#[allow(clippy::too_many_arguments)]
fn check_correction(
    chain: &SerialChain,
    start_rad: &DVector<f64>,
    prev_rad: &DVector<f64>,
    corr_deg: &[f64],
    max_corr_deg: f64,
    cycle_s: f64,
    cycle: u64,
    speed_fraction: &mut f64,
    check_speed: bool,
) -> Vec<String> {
    let mut v = Vec::new();
    for (i, (j, c)) in chain.joints.iter().zip(corr_deg).enumerate() {
        if !c.is_finite() {
            v.push(format!(
                "cycle {cycle}: joint {i} correction {c} not finite"
            ));
            continue;
        }
        if c.abs() > max_corr_deg {
            v.push(format!(
                "cycle {cycle}: joint {i} correction {c} deg beyond AXISCORRMON {max_corr_deg}"
            ));
        }
        let pos = start_rad[i] + c.to_radians();
        // 1e-6 deg of slack for the 6 written decimals
        let tol = 1e-6f64.to_radians();
        if pos > j.upper_rad + tol || pos < j.lower_rad - tol {
            v.push(format!(
                "cycle {cycle}: joint {i} ({}) commanded to {pos} rad outside [{}, {}]",
                j.name, j.lower_rad, j.upper_rad
            ));
        }
        if check_speed {
            let speed = ((pos - prev_rad[i]).abs() - tol).max(0.0) / cycle_s;
            let f = speed / j.max_velocity_rad_s;
            *speed_fraction = speed_fraction.max(f);
            if f > 1.0 + 1e-9 {
                v.push(format!(
                    "cycle {cycle}: joint {i} ({}) commanded at {speed} rad/s above {}",
                    j.name, j.max_velocity_rad_s
                ));
            }
        }
    }
    v
}

#[allow(clippy::too_many_arguments)]
fn run(
    sock: UdpSocket,
    pc: SocketAddr,
    chain: SerialChain,
    q0: DVector<f64>,
    config: FakeKukaConfig,
    state: Arc<Mutex<State>>,
    quit: Arc<AtomicBool>,
    silent: Arc<AtomicBool>,
) {
    let n = chain.dof();
    let cycle = Duration::from_secs_f64(config.cycle_s);
    let start = q0.clone();
    let mut q = q0;
    let mut applied = q.clone();
    let mut rng = config.seed;
    let mut consecutive_late = 0u64;
    let mut buf = [0u8; 4096];
    let t0 = Instant::now();
    let mut k: u64 = 0;
    if config.short_first_frame {
        let _ = sock.send_to(b"<Rob Type=\"KUKA\"><IPOC>0</IPOC></Rob>", pc);
    }
    loop {
        if quit.load(Ordering::SeqCst) {
            return;
        }
        let tick = t0 + cycle * (k as u32);
        let now = Instant::now();
        if now < tick {
            std::thread::sleep(tick - now);
        }
        // The reply is due at the next tick. A real controller sends exactly on its tick; this
        // fake may itself be late on a loaded machine, which must not count against the client:
        // the reply gets at least half a cycle after the telegram actually left, and the tick
        // grid is kept (a late fake catches up), so the mean cycle stays the configured one.
        let next = (tick + cycle).max(Instant::now() + cycle / 2);
        let ipoc = config.ipoc_start + k * config.ipoc_step;
        let is_silent = silent.load(Ordering::SeqCst)
            || config.silent_from_cycle.is_some_and(|c| k >= c)
            || lock(&state).report.stopped.is_some();
        let mut sent = false;
        if !is_silent {
            let deg: Vec<f64> = q.iter().map(|r| r.to_degrees()).collect();
            let (ai, ei) = axes_from_joints(&deg);
            let sdeg: Vec<f64> = start.iter().map(|r| r.to_degrees()).collect();
            let (asp, _) = axes_from_joints(&sdeg);
            let pose = chain.forward(&q).ok().map(|t| {
                let (c, b, a) = t.rotation.euler_angles();
                let p = t.translation.vector * 1000.0;
                [
                    p.x,
                    p.y,
                    p.z,
                    a.to_degrees(),
                    b.to_degrees(),
                    c.to_degrees(),
                ]
            });
            let tel = RobTelegram {
                rist: pose,
                rsol: pose,
                aipos: Some(ai),
                aspos: Some(asp),
                eipos: ei,
                delay: Some(consecutive_late),
                ipoc,
            };
            let mut g = lock(&state);
            if config.malformed_cycles.contains(&k) {
                let _ = sock.send_to(b"<Rob Type=\"KUKA\"><AIPos A1=\"1.0\" A2=", pc);
                g.report.malformed_sent += 1;
            } else if next_unit(&mut rng) < config.drop_probability {
                g.report.dropped += 1;
            } else {
                let _ = sock.send_to(format_rob(&tel, config.precision).as_bytes(), pc);
                g.report.telegrams_sent += 1;
                sent = true;
            }
        }
        // Wait for the reply until the next tick.
        let mut got = false;
        // Until the on-time reply or the deadline (a late reply to this cycle is read, and
        // recorded as late, in the next cycle's window).
        while !got {
            let now = Instant::now();
            if now >= next {
                break;
            }
            let _ = sock.set_read_timeout(Some((next - now).max(Duration::from_micros(50))));
            let len = match sock.recv_from(&mut buf) {
                Ok((len, _)) => len,
                Err(_) => continue,
            };
            let mut g = lock(&state);
            let text = String::from_utf8_lossy(&buf[..len]);
            let reply = match parse_sen(&text, &config.tags) {
                Ok(r) => r,
                Err(e) => {
                    g.report.unparsable += 1;
                    g.report
                        .violations
                        .push(format!("cycle {k}: unparsable reply: {e}"));
                    continue;
                }
            };
            let corr = match joints_from_axes(&reply.axis_deg, reply.ext_deg.as_ref(), n) {
                Ok(c) => c,
                Err(e) => {
                    g.report.violations.push(format!("cycle {k}: {e}"));
                    continue;
                }
            };
            let on_time = sent && !got && reply.ipoc == ipoc;
            let answered = (reply.ipoc.saturating_sub(config.ipoc_start)) / config.ipoc_step.max(1);
            let mut frac = g.report.max_speed_fraction;
            let v = check_correction(
                &chain,
                &start,
                &applied,
                &corr,
                config.max_correction_deg,
                config.cycle_s,
                answered,
                &mut frac,
                on_time,
            );
            g.report.max_speed_fraction = frac;
            // NaN counts as beyond
            let beyond_max = corr
                .iter()
                .any(|c| c.is_nan() || c.abs() > config.max_correction_deg);
            g.report.violations.extend(v);
            g.report.received.push(ReceivedCorrection {
                cycle: answered,
                ipoc: reply.ipoc,
                on_time,
                correction_deg: corr.clone(),
                stop: reply.stop,
            });
            if on_time {
                got = true;
                if beyond_max {
                    g.report.stopped = Some(format!("AXISCORRMON exceeded at cycle {k}"));
                } else {
                    // absolute corrections, limited to the joint limits (clamp: our choice, §9)
                    let mut target = DVector::zeros(n);
                    for (i, j) in chain.joints.iter().enumerate() {
                        let c = if corr[i].is_finite() { corr[i] } else { 0.0 };
                        target[i] = (start[i] + c.to_radians()).clamp(j.lower_rad, j.upper_rad);
                    }
                    applied = target.clone();
                    q = target;
                    g.report.q_rad = q.iter().copied().collect();
                }
                if reply.stop {
                    g.report.stopped = Some(format!("stop element received at cycle {k}"));
                }
            }
        }
        let mut g = lock(&state);
        g.report.cycles = k + 1;
        if !is_silent {
            if got {
                g.report.on_time += 1;
                consecutive_late = 0;
            } else {
                g.report.late += 1;
                consecutive_late += 1;
                g.report.max_delay = g.report.max_delay.max(consecutive_late);
                if consecutive_late >= config.late_timeout && g.report.stopped.is_none() {
                    g.report.stopped = Some(format!(
                        "RSI timeout: {consecutive_late} late cycles at cycle {k}"
                    ));
                }
            }
        }
        drop(g);
        k += 1;
    }
}
