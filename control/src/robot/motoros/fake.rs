//! [`FakeMotoros`]: a fake MotoROS controller on loopback (§7-§9 of
//! `docs/protocols.md`, part simple_message).
//!
//! * Motion server (one connection): PING; MOTION_CTRL (CHECK_MOTION_READY, CHECK_QUEUE_CNT,
//!   STOP_MOTION, START/STOP_TRAJ_MODE, START/STOP_SERVOS, RESET_ALARM); JOINT_TRAJ_PT_FULL and
//!   _EX with MotoROS' checks in its order: not ready → NOT_READY, bad group → INVALID/3004,
//!   missing TIME|POSITION|VELOCITY → INVALID/3015, time ≥ 14400 s → INVALID/3016, sequence 0 must
//!   be the current position (INVALID/3011), sequence > 0 → BUSY while the group's point slot is
//!   occupied, INVALID/3013 for a speed above the axis limit, else stored; negative → 3005.
//!   Unknown types → INVALID/3003.
//! * Streaming: per group one point slot and an increment queue (200 entries); a tick thread
//!   every interpolation period (4 ms) moves the slot's segment into the queue (cubic through
//!   position and velocity at both ends, one increment per period) when it fits, and pops one
//!   increment per group to move the joints.
//! * State server: every 25 ms JOINT_FEEDBACK per group, one JOINT_FEEDBACK_EX with all groups,
//!   ROBOT_STATUS.
//!
//! Every point it receives is checked and recorded; non-finite values, positions outside the
//! joint limits and speeds above the limits (of the points and of the interpolated increments)
//! are [`FakeMotorosReport::violations`].

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::message::*;
use crate::error::{check_vector, ControlError, Result};
use crate::kinematics::{Joint, SerialChain};
use crate::robot::wait::lock;

/// Behaviour of a [`FakeMotoros`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FakeMotorosConfig {
    /// Interpolation period, seconds.
    pub interpolation_period_s: f64,
    /// State server period, seconds.
    pub state_period_s: f64,
    /// Increment queue length per group.
    pub queue_size: usize,
    /// Byte order of the wire.
    pub byte_order: ByteOrder,
    /// Sequence 0 must be within this of the current position, rad (≈ 30 encoder pulses).
    pub start_tolerance_rad: f64,
}

impl Default for FakeMotorosConfig {
    fn default() -> Self {
        Self {
            interpolation_period_s: 0.004,
            state_period_s: 0.025,
            queue_size: 200,
            byte_order: ByteOrder::Little,
            start_tolerance_rad: 1e-3,
        }
    }
}

/// What the fake saw.
#[derive(Debug, Clone, Default)]
pub struct FakeMotorosReport {
    /// Trajectory points received (every group block counts).
    pub points_received: u64,
    /// BUSY replies sent.
    pub busy_replies: u64,
    /// Other non-success replies sent.
    pub rejected: Vec<String>,
    /// Limit or finiteness violations in what was received or interpolated.
    pub violations: Vec<String>,
    /// Largest interpolated joint speed, as a fraction of its limit.
    pub max_speed_fraction: f64,
    /// Interpolation periods run.
    pub periods: u64,
    /// Motion-control commands received.
    pub ctrl_commands: Vec<i32>,
}

struct Group {
    no: i32,
    chain: SerialChain,
    q: DVector<f64>,
    /// Last point accepted: (time, positions, velocities).
    last: Option<(f64, DVector<f64>, DVector<f64>)>,
    slot: Option<(f64, DVector<f64>, DVector<f64>)>,
    queue: VecDeque<DVector<f64>>,
    commanded: bool,
}

struct State {
    groups: Vec<Group>,
    traj_mode: bool,
    report: FakeMotorosReport,
}

/// A fake MotoROS controller; see the module doc. Dropping it ends its threads.
pub struct FakeMotoros {
    state: Arc<Mutex<State>>,
    quit: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    motion_port: u16,
}

/// A one-joint chain for the SDA5F torso groups (B1, B2): ±2.957 rad, 3.14 rad/s.
fn torso_chain(name: &str) -> SerialChain {
    SerialChain {
        name: name.into(),
        joints: vec![Joint {
            name: name.into(),
            parent_from_joint: nalgebra::Isometry3::identity(),
            axis: nalgebra::Vector3::z_axis(),
            lower_rad: -2.957,
            upper_rad: 2.957,
            // the URDF's literal 3.14 rad/s (`docs/robots.md`, SDA5F §3), not π
            #[allow(clippy::approx_constant)]
            max_velocity_rad_s: 3.14,
        }],
        last_from_tool: nalgebra::Isometry3::identity(),
    }
}

impl FakeMotoros {
    /// An SDA5F-like controller: the given arm groups (group number, chain, start joints), plus
    /// the torso groups 2 (B1) and 3 (B2) of one axis each at 0, as the SDA layout of §9. The
    /// motion server listens on a free loopback port P, the state server on P + 1.
    pub fn start_sda5f(
        arms: Vec<(i32, SerialChain, DVector<f64>)>,
        config: FakeMotorosConfig,
    ) -> Result<Self> {
        let mut all = arms;
        // the arms given are commanded, the torso groups added here stand still
        let mut commanded = vec![true; all.len()];
        for (no, name) in [(2, "torso_joint_b1"), (3, "torso_joint_b2")] {
            if all.iter().all(|g| g.0 != no) {
                all.push((no, torso_chain(name), DVector::zeros(1)));
                commanded.push(false);
            }
        }
        Self::start_groups(all, commanded, None, config)
    }

    /// A controller with exactly the given control groups (group number 0-3, chain, start joints),
    /// every one of them commanded, its motion server on `motion_port` (the state server on the
    /// next port) or on a free pair of loopback ports when `None`. A port in use is an error.
    pub fn start(
        groups: Vec<(i32, SerialChain, DVector<f64>)>,
        motion_port: Option<u16>,
        config: FakeMotorosConfig,
    ) -> Result<Self> {
        let commanded = vec![true; groups.len()];
        Self::start_groups(groups, commanded, motion_port, config)
    }

    fn start_groups(
        arms: Vec<(i32, SerialChain, DVector<f64>)>,
        commanded: Vec<bool>,
        motion_port: Option<u16>,
        config: FakeMotorosConfig,
    ) -> Result<Self> {
        let mut groups = Vec::new();
        for ((no, chain, q), commanded) in arms.into_iter().zip(commanded) {
            if !(0..=3).contains(&no) || groups.iter().any(|g: &Group| g.no == no) {
                return Err(ControlError::InvalidInput {
                    what: "fake MotoROS group".into(),
                    problem: format!("group number {no} is not in 0-3 or given twice"),
                });
            }
            check_vector("fake MotoROS start joints", &q, chain.dof())?;
            chain.check_limits(&q)?;
            if chain.dof() > 10 {
                return Err(ControlError::InvalidInput {
                    what: "fake MotoROS group".into(),
                    problem: format!("{} joints, at most 10", chain.dof()),
                });
            }
            groups.push(Group {
                no,
                chain,
                q,
                last: None,
                slot: None,
                queue: VecDeque::new(),
                commanded,
            });
        }
        groups.sort_by_key(|g| g.no);
        let io = |e: std::io::Error| ControlError::Io {
            what: "fake MotoROS: listen".into(),
            problem: e.to_string(),
        };
        // motion on P, state on P + 1: retry until both are free
        let mut pair = None;
        if let Some(p) = motion_port {
            let busy = |port: u16, e: std::io::Error| ControlError::Io {
                what: format!("fake MotoROS: listen on 127.0.0.1:{port}"),
                problem: e.to_string(),
            };
            if p == u16::MAX || p == 0 {
                return Err(ControlError::InvalidInput {
                    what: "fake MotoROS port".into(),
                    problem: format!(
                        "{p}: the motion port must be in 1..65534 (state on the next)"
                    ),
                });
            }
            let m = TcpListener::bind(("127.0.0.1", p)).map_err(|e| busy(p, e))?;
            let s = TcpListener::bind(("127.0.0.1", p + 1)).map_err(|e| busy(p + 1, e))?;
            pair = Some((m, s, p));
        }
        for _ in 0..50 {
            if pair.is_some() {
                break;
            }
            let m = TcpListener::bind("127.0.0.1:0").map_err(io)?;
            let p = m.local_addr().map_err(io)?.port();
            if p == u16::MAX {
                continue;
            }
            if let Ok(s) = TcpListener::bind(("127.0.0.1", p + 1)) {
                pair = Some((m, s, p));
                break;
            }
        }
        let (motion, state_l, motion_port) = pair.ok_or_else(|| ControlError::Io {
            what: "fake MotoROS: listen".into(),
            problem: "no free pair of ports".into(),
        })?;
        motion.set_nonblocking(true).map_err(io)?;
        state_l.set_nonblocking(true).map_err(io)?;
        let state = Arc::new(Mutex::new(State {
            groups,
            traj_mode: false,
            report: FakeMotorosReport::default(),
        }));
        let quit = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|e| ControlError::Io {
                    what: format!("fake MotoROS: start {name}"),
                    problem: e.to_string(),
                })
        };
        {
            let (s, q, c) = (state.clone(), quit.clone(), config.clone());
            threads.push(spawn("fake-motoros-tick", Box::new(move || tick(s, q, c)))?);
        }
        {
            let (s, q, c) = (state.clone(), quit.clone(), config.clone());
            threads.push(spawn(
                "fake-motoros-motion",
                Box::new(move || serve_motion(motion, s, q, c)),
            )?);
        }
        {
            let (s, q, c) = (state.clone(), quit.clone(), config);
            threads.push(spawn(
                "fake-motoros-state",
                Box::new(move || serve_state(state_l, s, q, c)),
            )?);
        }
        Ok(Self {
            state,
            quit,
            threads,
            motion_port,
        })
    }

    /// The motion server port (the state server is on the next one).
    pub fn motion_port(&self) -> u16 {
        self.motion_port
    }

    /// A copy of what the fake saw so far.
    pub fn report(&self) -> FakeMotorosReport {
        lock(&self.state).report.clone()
    }

    /// Joint positions of group `no`, rad.
    pub fn q(&self, no: i32) -> Option<DVector<f64>> {
        lock(&self.state)
            .groups
            .iter()
            .find(|g| g.no == no)
            .map(|g| g.q.clone())
    }

    /// Ends the fake and returns its report.
    pub fn finish(mut self) -> FakeMotorosReport {
        self.shutdown();
        self.report()
    }

    fn shutdown(&mut self) {
        self.quit.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for FakeMotoros {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Cubic Hermite position at `s ∈ [0, 1]` of a segment of duration `t`.
fn hermite(p0: f64, v0: f64, p1: f64, v1: f64, t: f64, s: f64) -> f64 {
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * t * v0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * t * v1
}

fn tick(state: Arc<Mutex<State>>, quit: Arc<AtomicBool>, config: FakeMotorosConfig) {
    let period = Duration::from_secs_f64(config.interpolation_period_s);
    let t0 = Instant::now();
    let mut k: u32 = 0;
    while !quit.load(Ordering::SeqCst) {
        let next = t0 + period * k;
        let now = Instant::now();
        if now < next {
            std::thread::sleep(next - now);
        }
        k = k.wrapping_add(1);
        let mut g = lock(&state);
        let st = &mut *g;
        st.report.periods += 1;
        for grp in &mut st.groups {
            // the slot's segment enters the queue when it fits
            if let (Some((t1, p1, v1)), Some((t0s, p0, v0))) = (&grp.slot, &grp.last) {
                let t = t1 - t0s;
                let n = ((t / config.interpolation_period_s).round() as usize).max(1);
                if grp.queue.len() + n <= config.queue_size {
                    for i in 1..=n {
                        let s = i as f64 / n as f64;
                        let q = DVector::from_iterator(
                            p0.len(),
                            (0..p0.len()).map(|j| hermite(p0[j], v0[j], p1[j], v1[j], t, s)),
                        );
                        grp.queue.push_back(q);
                    }
                    grp.last = grp.slot.take();
                }
            }
            if let Some(next_q) = grp.queue.pop_front() {
                for (i, j) in grp.chain.joints.iter().enumerate() {
                    let speed = (next_q[i] - grp.q[i]).abs() / config.interpolation_period_s;
                    let f = speed / j.max_velocity_rad_s;
                    st.report.max_speed_fraction = st.report.max_speed_fraction.max(f);
                    if !next_q[i].is_finite() || f > 1.0 + 1e-6 {
                        st.report.violations.push(format!(
                            "group {} joint {i}: interpolated speed {speed} rad/s above {}",
                            grp.no, j.max_velocity_rad_s
                        ));
                    }
                    if next_q[i] > j.upper_rad + 1e-9 || next_q[i] < j.lower_rad - 1e-9 {
                        st.report.violations.push(format!(
                            "group {} joint {i}: interpolated position {} outside [{}, {}]",
                            grp.no, next_q[i], j.lower_rad, j.upper_rad
                        ));
                    }
                }
                grp.q = grp.chain.clamp_to_limits(&next_q).unwrap_or(grp.q.clone());
            }
        }
    }
}

fn reply_frame(order: ByteOrder, r: MotionReply) -> Vec<u8> {
    encode_frame(
        order,
        Header {
            msg_type: MSG_MOTION_REPLY,
            comm_type: COMM_REPLY,
            reply_code: REPLY_SUCCESS,
        },
        &r.encode(order),
    )
}

fn serve_motion(
    listener: TcpListener,
    state: Arc<Mutex<State>>,
    quit: Arc<AtomicBool>,
    config: FakeMotorosConfig,
) {
    while !quit.load(Ordering::SeqCst) {
        let conn = match listener.accept() {
            Ok((c, _)) => c,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
        };
        let _ = conn.set_nonblocking(false);
        let _ = conn.set_read_timeout(Some(Duration::from_millis(20)));
        let _ = conn.set_nodelay(true);
        handle_motion(conn, &state, &quit, &config);
    }
}

fn handle_motion(
    mut conn: TcpStream,
    state: &Mutex<State>,
    quit: &AtomicBool,
    config: &FakeMotorosConfig,
) {
    let order = config.byte_order;
    let mut fb = FrameBuffer::new(order);
    let mut buf = [0u8; 2048];
    while !quit.load(Ordering::SeqCst) {
        match conn.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => fb.push(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => return,
        }
        loop {
            let (h, body) = match fb.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(_) => return, // garbage: MotoROS closes
            };
            let out = handle_request(h, &body, state, config);
            if let Some(bytes) = out {
                if conn.write_all(&bytes).is_err() {
                    return;
                }
            }
        }
    }
}

fn handle_request(
    h: Header,
    body: &[u8],
    state: &Mutex<State>,
    config: &FakeMotorosConfig,
) -> Option<Vec<u8>> {
    let order = config.byte_order;
    let invalid = |command: i32, sub: i32| {
        Some(reply_frame(
            order,
            MotionReply {
                robot_id: -1,
                sequence: -1,
                command,
                result: result::INVALID,
                subcode: sub,
            },
        ))
    };
    match h.msg_type {
        MSG_PING => Some(encode_frame(
            order,
            Header {
                msg_type: MSG_PING,
                comm_type: COMM_REPLY,
                reply_code: REPLY_SUCCESS,
            },
            &[],
        )),
        MSG_MOTION_CTRL => {
            let Ok(c) = MotionCtrl::decode(order, body) else {
                return invalid(MSG_MOTION_CTRL, result::SUB_MSGSIZE);
            };
            let mut g = lock(state);
            g.report.ctrl_commands.push(c.command);
            let (res, sub) = match c.command {
                command::CHECK_MOTION_READY => {
                    if g.traj_mode {
                        (result::SUCCESS, 0)
                    } else {
                        (result::FAILURE, result::SUB_NOT_STARTED)
                    }
                }
                command::CHECK_QUEUE_CNT => match g.groups.iter().find(|x| x.no == c.robot_id) {
                    Some(grp) => (
                        result::SUCCESS,
                        grp.queue.len() as i32 + i32::from(grp.slot.is_some()),
                    ),
                    None => (result::FAILURE, 0),
                },
                command::STOP_MOTION => {
                    for grp in &mut g.groups {
                        grp.queue.clear();
                        grp.slot = None;
                        grp.last = None;
                    }
                    (result::SUCCESS, 0)
                }
                command::START_TRAJ_MODE => {
                    g.traj_mode = true;
                    for grp in &mut g.groups {
                        grp.last = None;
                    }
                    (result::SUCCESS, 0)
                }
                command::STOP_TRAJ_MODE | command::DISCONNECT => {
                    if g.groups
                        .iter()
                        .any(|x| !x.queue.is_empty() || x.slot.is_some())
                    {
                        (result::FAILURE, 0)
                    } else {
                        g.traj_mode = false;
                        (result::SUCCESS, 0)
                    }
                }
                command::START_SERVOS | command::STOP_SERVOS | command::RESET_ALARM => {
                    (result::SUCCESS, 0)
                }
                _ => (result::INVALID, 3006),
            };
            if c.command == command::DISCONNECT && res == result::SUCCESS {
                return None;
            }
            Some(reply_frame(
                order,
                MotionReply {
                    robot_id: c.robot_id,
                    sequence: c.sequence,
                    command: c.command,
                    result: res,
                    subcode: sub,
                },
            ))
        }
        MSG_JOINT_TRAJ_PT_FULL | MSG_JOINT_TRAJ_PT_FULL_EX => {
            let parsed = if h.msg_type == MSG_JOINT_TRAJ_PT_FULL {
                JointTrajPtFull::decode(order, body).map(|p| {
                    (
                        p.sequence,
                        vec![GroupState {
                            group_no: p.robot_id,
                            valid_fields: p.valid_fields,
                            time: p.time,
                            positions: p.positions,
                            velocities: p.velocities,
                            accelerations: p.accelerations,
                        }],
                    )
                })
            } else {
                decode_traj_pt_full_ex(order, body)
            };
            let Ok((seq, blocks)) = parsed else {
                return invalid(h.msg_type, result::SUB_MSGSIZE);
            };
            let mut g = lock(state);
            let (res, sub, last_group) = handle_points(&mut g, seq, &blocks);
            if res == result::BUSY {
                g.report.busy_replies += 1;
            } else if res != result::SUCCESS {
                g.report
                    .rejected
                    .push(format!("seq {seq}: result {res} subcode {sub}"));
            }
            Some(reply_frame(
                order,
                MotionReply {
                    robot_id: last_group,
                    sequence: seq,
                    command: h.msg_type,
                    result: res,
                    subcode: sub,
                },
            ))
        }
        _ => invalid(h.msg_type, result::SUB_MSGTYPE),
    }
}

/// MotoROS' checks of §7 items 4-5; returns (result, subcode, last group handled).
fn handle_points(st: &mut State, seq: i32, blocks: &[GroupState]) -> (i32, i32, i32) {
    let last_group = blocks.last().map_or(-1, |b| b.group_no);
    if !st.traj_mode {
        return (result::NOT_READY, result::SUB_NOT_STARTED, last_group);
    }
    if seq < 0 {
        return (result::INVALID, result::SUB_SEQUENCE, last_group);
    }
    let need = VALID_TIME | VALID_POSITION | VALID_VELOCITY;
    for b in blocks {
        let Some(grp) = st.groups.iter().find(|g| g.no == b.group_no) else {
            return (result::INVALID, result::SUB_GROUPNO, b.group_no);
        };
        if seq > 0 && grp.slot.is_some() {
            return (result::BUSY, 0, b.group_no);
        }
        if b.valid_fields & need != need {
            return (result::INVALID, result::SUB_DATA_INSUFFICIENT, b.group_no);
        }
        if b.time.is_nan() || b.time >= 14400.0 {
            return (result::INVALID, result::SUB_DATA_TIME, b.group_no);
        }
    }
    st.report.points_received += blocks.len() as u64;
    for b in blocks {
        let Some(gi) = st.groups.iter().position(|g| g.no == b.group_no) else {
            continue;
        };
        let n = st.groups[gi].chain.dof();
        let p = DVector::from_iterator(n, b.positions.iter().take(n).map(|x| *x as f64));
        let v = DVector::from_iterator(n, b.velocities.iter().take(n).map(|x| *x as f64));
        let mut bad = Vec::new();
        let mut too_fast = false;
        for (i, j) in st.groups[gi].chain.joints.iter().enumerate() {
            if !p[i].is_finite() || !v[i].is_finite() {
                bad.push(format!("group {} joint {i}: non-finite point", b.group_no));
                continue;
            }
            if p[i] > j.upper_rad + 1e-6 || p[i] < j.lower_rad - 1e-6 {
                bad.push(format!(
                    "group {} joint {i}: point at {} outside [{}, {}]",
                    b.group_no, p[i], j.lower_rad, j.upper_rad
                ));
            }
            if v[i].abs() > j.max_velocity_rad_s * (1.0 + 1e-6) {
                too_fast = true;
                bad.push(format!(
                    "group {} joint {i}: point speed {} above {}",
                    b.group_no, v[i], j.max_velocity_rad_s
                ));
            }
        }
        let any_bad = !bad.is_empty();
        st.report.violations.extend(bad);
        if too_fast {
            return (result::INVALID, result::SUB_DATA_SPEED, b.group_no);
        }
        if any_bad {
            return (result::INVALID, result::SUB_DATA_POSITION, b.group_no);
        }
        let tol = 1e-3;
        let grp = &mut st.groups[gi];
        if seq == 0 {
            if (&p - &grp.q).amax() > tol {
                return (result::INVALID, result::SUB_DATA_START_POS, b.group_no);
            }
            grp.last = Some((b.time as f64, grp.q.clone(), DVector::zeros(n)));
            grp.queue.clear();
        } else {
            match &grp.last {
                Some((t0, _, _)) if (b.time as f64) > *t0 => {
                    grp.slot = Some((b.time as f64, p, v));
                }
                _ => return (result::INVALID, result::SUB_DATA_TIME, b.group_no),
            }
        }
    }
    (result::SUCCESS, 0, last_group)
}

fn serve_state(
    listener: TcpListener,
    state: Arc<Mutex<State>>,
    quit: Arc<AtomicBool>,
    config: FakeMotorosConfig,
) {
    let mut conns: Vec<TcpStream> = Vec::new();
    let order = config.byte_order;
    let period = Duration::from_secs_f64(config.state_period_s);
    let t0 = Instant::now();
    let mut k: u32 = 0;
    while !quit.load(Ordering::SeqCst) {
        while let Ok((c, _)) = listener.accept() {
            let _ = c.set_nonblocking(false);
            let _ = c.set_nodelay(true);
            if conns.len() < 4 {
                conns.push(c);
            }
        }
        let mut frames = Vec::new();
        {
            let g = lock(&state);
            let mut blocks = Vec::new();
            for grp in &g.groups {
                let mut pos = [0.0f32; 10];
                for (i, x) in grp.q.iter().enumerate().take(10) {
                    pos[i] = *x as f32;
                }
                let b = GroupState {
                    group_no: grp.no,
                    valid_fields: VALID_POSITION,
                    time: 0.0,
                    positions: pos,
                    velocities: [0.0; 10],
                    accelerations: [0.0; 10],
                };
                let mut w = Writer::new(order);
                b.write(&mut w);
                frames.extend(encode_frame(
                    order,
                    Header {
                        msg_type: MSG_JOINT_FEEDBACK,
                        comm_type: COMM_TOPIC,
                        reply_code: 0,
                    },
                    &w.buf,
                ));
                blocks.push(b);
            }
            if blocks.len() >= 2 {
                frames.extend(encode_frame(
                    order,
                    Header {
                        msg_type: MSG_JOINT_FEEDBACK_EX,
                        comm_type: COMM_TOPIC,
                        reply_code: 0,
                    },
                    &encode_feedback_ex(order, &blocks),
                ));
            }
            let moving = g
                .groups
                .iter()
                .any(|x| !x.queue.is_empty() || x.slot.is_some());
            let status = RobotStatus {
                drives_powered: 1,
                e_stopped: 0,
                error_code: 0,
                in_error: 0,
                in_motion: i32::from(moving),
                mode: 2,
                motion_possible: i32::from(g.traj_mode),
            };
            frames.extend(encode_frame(
                order,
                Header {
                    msg_type: MSG_ROBOT_STATUS,
                    comm_type: COMM_TOPIC,
                    reply_code: 0,
                },
                &status.encode(order),
            ));
            let _ = g.groups.iter().filter(|x| x.commanded).count();
        }
        conns.retain_mut(|c| c.write_all(&frames).is_ok());
        k = k.wrapping_add(1);
        let next = t0 + period * k;
        let now = Instant::now();
        if now < next {
            std::thread::sleep(next - now);
        }
    }
}
