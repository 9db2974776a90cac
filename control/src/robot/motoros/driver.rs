//! [`MotorosDriver`]: the PC side of MotoROS, all arms of one controller in one connection.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::message::*;
use crate::error::{check_positive, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::robot::safety::SafetyConfig;
use crate::robot::stream::{Integration, VelocityStream};
use crate::robot::wait::{lock, AdvanceWait};
use crate::robot::{Robot, SteppedRobot};

/// Settings of a [`MotorosDriver`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotorosConfig {
    /// Controller address.
    pub host: String,
    /// Motion server port (50240).
    pub motion_port: u16,
    /// State server port (50241).
    pub state_port: u16,
    /// Byte order of the controller (little: DX100/DX200/YRC1000; big: FS100).
    pub byte_order: ByteOrder,
    /// Time between streamed points, seconds (also the safety layer's cycle).
    pub point_period_s: f64,
    /// Keep at most this much motion queued on the controller, seconds (latency bound).
    pub lead_s: f64,
    /// The controller's interpolation period, seconds (queue counts → time).
    pub interpolation_period_s: f64,
    /// The safety layer of every arm.
    pub safety: SafetyConfig,
    /// `advance` waits until the arms are at rest and the controller's queue is empty.
    pub settle: bool,
    /// Connection and first-feedback timeout, seconds.
    pub connect_timeout_s: f64,
    /// No state message for this long = the link is lost, seconds.
    pub lost_after_s: f64,
    /// `advance(dt)` gives up after `4 dt` plus this, seconds.
    pub advance_timeout_s: f64,
}

impl Default for MotorosConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            motion_port: 50240,
            state_port: 50241,
            byte_order: ByteOrder::Little,
            point_period_s: 0.02,
            lead_s: 0.06,
            interpolation_period_s: 0.004,
            safety: SafetyConfig::default(),
            settle: true,
            connect_timeout_s: 5.0,
            lost_after_s: 0.2,
            advance_timeout_s: 2.0,
        }
    }
}

/// Counters of a [`MotorosDriver`].
#[derive(Debug, Clone, Default, Serialize)]
pub struct MotorosStats {
    /// Points accepted by the controller.
    pub points_sent: u64,
    /// BUSY replies (flow control; the point was resent).
    pub busy: u64,
    /// JOINT_FEEDBACK(_EX) messages received.
    pub feedback: u64,
    /// ROBOT_STATUS messages received.
    pub status: u64,
    /// Why the link stopped, if it did.
    pub stopped: Option<String>,
    /// Why a safety layer latched a stop, if one did.
    pub safety_stop: Option<String>,
}

struct Shared {
    groups: Vec<i32>,
    streams: Vec<VelocityStream>,
    measured: Vec<Option<DVector<f64>>>,
    last_feedback: Instant,
    stats: MotorosStats,
    stopped: Option<String>,
    quit: bool,
    /// The last point sent had zero velocity and the queue was seen empty after it.
    drained: bool,
    status_since_drain: u64,
    last_sent_at_rest: bool,
}

type Inner = Arc<(Mutex<Shared>, Condvar)>;

fn io(what: &str, e: std::io::Error) -> ControlError {
    ControlError::Io {
        what: format!("MotoROS: {what}"),
        problem: e.to_string(),
    }
}

/// Request/reply on the motion port (one at a time, §1).
struct MotionLink {
    conn: TcpStream,
    fb: FrameBuffer,
    order: ByteOrder,
}

impl MotionLink {
    fn request(&mut self, msg_type: i32, body: &[u8]) -> Result<MotionReply> {
        let frame = encode_frame(
            self.order,
            Header {
                msg_type,
                comm_type: COMM_REQUEST,
                reply_code: 0,
            },
            body,
        );
        self.conn
            .write_all(&frame)
            .map_err(|e| io("send on the motion port", e))?;
        let mut buf = [0u8; 1024];
        loop {
            if let Some((h, body)) = self.fb.next_frame()? {
                if h.msg_type != MSG_MOTION_REPLY {
                    return Err(ControlError::Protocol {
                        what: "MotoROS motion reply".into(),
                        problem: format!("message type {} instead of 2002", h.msg_type),
                    });
                }
                return MotionReply::decode(self.order, &body);
            }
            let n = self
                .conn
                .read(&mut buf)
                .map_err(|e| io("receive on the motion port", e))?;
            if n == 0 {
                return Err(ControlError::Io {
                    what: "MotoROS: motion port".into(),
                    problem: "closed by the controller".into(),
                });
            }
            self.fb.push(&buf[..n]);
        }
    }

    fn ctrl(&mut self, group: i32, command: i32) -> Result<MotionReply> {
        let body = MotionCtrl {
            robot_id: group,
            sequence: 0,
            command,
        }
        .encode(self.order);
        self.request(MSG_MOTION_CTRL, &body)
    }
}

fn to_f32x10(v: &DVector<f64>) -> [f32; 10] {
    let mut a = [0.0f32; 10];
    for (i, x) in v.iter().take(10).enumerate() {
        a[i] = *x as f32;
    }
    a
}

/// The PC side of one MotoROS controller; see the [module doc](super). [`MotorosDriver::arms`]
/// gives one [`Robot`] per arm. Dropping the driver (after the arms) ramps every arm to rest,
/// waits for the queue to drain and leaves trajectory mode.
pub struct MotorosDriver {
    inner: Inner,
    chains: Vec<SerialChain>,
    config: MotorosConfig,
    threads: Vec<JoinHandle<()>>,
}

impl MotorosDriver {
    /// Connects to the state and motion servers, starts trajectory mode and streams the first
    /// point (sequence 0 = the current positions) for the arm `groups` (control group number,
    /// chain), then keeps streaming from a thread.
    pub fn connect(config: MotorosConfig, groups: Vec<(i32, SerialChain)>) -> Result<Arc<Self>> {
        check_positive("MotorosConfig::point_period_s", config.point_period_s)?;
        check_positive(
            "MotorosConfig::interpolation_period_s",
            config.interpolation_period_s,
        )?;
        config.safety.validate()?;
        if groups.is_empty() || groups.len() > 4 {
            return Err(ControlError::InvalidInput {
                what: "MotoROS groups".into(),
                problem: format!("{} groups, 1 to 4", groups.len()),
            });
        }
        let timeout = Duration::from_secs_f64(config.connect_timeout_s.max(0.1));
        let connect = |port: u16| -> Result<TcpStream> {
            let addr = std::net::ToSocketAddrs::to_socket_addrs(&(config.host.as_str(), port))
                .map_err(|e| io(&format!("resolve {}:{port}", config.host), e))?
                .next()
                .ok_or_else(|| ControlError::Io {
                    what: format!("MotoROS: resolve {}:{port}", config.host),
                    problem: "no address".into(),
                })?;
            let c = TcpStream::connect_timeout(&addr, timeout)
                .map_err(|e| io(&format!("connect {addr}"), e))?;
            let _ = c.set_nodelay(true);
            Ok(c)
        };
        let state_conn = connect(config.state_port)?;
        let motion_conn = connect(config.motion_port)?;
        let inner: Inner = Arc::new((
            Mutex::new(Shared {
                groups: groups.iter().map(|g| g.0).collect(),
                streams: Vec::new(),
                measured: vec![None; groups.len()],
                last_feedback: Instant::now(),
                stats: MotorosStats::default(),
                stopped: None,
                quit: false,
                drained: true,
                status_since_drain: 0,
                last_sent_at_rest: true,
            }),
            Condvar::new(),
        ));
        let mut threads = Vec::new();
        {
            let inner = inner.clone();
            let order = config.byte_order;
            let chains: Vec<usize> = groups.iter().map(|g| g.1.dof()).collect();
            threads.push(
                std::thread::Builder::new()
                    .name("motoros-state".into())
                    .spawn(move || read_state(state_conn, inner, order, chains))
                    .map_err(|e| io("start the state thread", e))?,
            );
        }
        // wait for feedback of every group
        let deadline = Instant::now() + timeout;
        let q0: Vec<DVector<f64>> = {
            let mut g = lock(&inner.0);
            loop {
                if let Some(all) = g.measured.iter().cloned().collect::<Option<Vec<_>>>() {
                    break all;
                }
                if let Some(r) = &g.stopped {
                    return Err(ControlError::Stopped {
                        what: "MotoROS state port".into(),
                        reason: r.clone(),
                    });
                }
                let now = Instant::now();
                if now >= deadline {
                    return Err(ControlError::ControllerSilent {
                        what: "MotoROS state port (no feedback of every group)".into(),
                        silent_s: config.connect_timeout_s,
                    });
                }
                g = inner
                    .1
                    .wait_timeout(g, deadline - now)
                    .map(|r| r.0)
                    .unwrap_or_else(|p| p.into_inner().0);
            }
        };
        let mut link = MotionLink {
            conn: motion_conn,
            fb: FrameBuffer::new(config.byte_order),
            order: config.byte_order,
        };
        let r = link.ctrl(groups[0].0, command::START_TRAJ_MODE)?;
        if r.result != result::SUCCESS {
            return Err(ControlError::Stopped {
                what: "MotoROS START_TRAJ_MODE".into(),
                reason: format!("result {} subcode {}", r.result, r.subcode),
            });
        }
        let r = link.ctrl(groups[0].0, command::CHECK_MOTION_READY)?;
        if r.result != result::SUCCESS {
            return Err(ControlError::Stopped {
                what: "MotoROS CHECK_MOTION_READY".into(),
                reason: format!("not ready: result {} subcode {}", r.result, r.subcode),
            });
        }
        // sequence 0: the current positions, at rest
        let blocks: Vec<GroupState> = groups
            .iter()
            .zip(&q0)
            .map(|((no, _), q)| GroupState {
                group_no: *no,
                valid_fields: VALID_TIME | VALID_POSITION | VALID_VELOCITY,
                time: 0.0,
                positions: to_f32x10(q),
                velocities: [0.0; 10],
                accelerations: [0.0; 10],
            })
            .collect();
        let r = send_point(&mut link, &config, 0, &blocks)?;
        if r.result != result::SUCCESS {
            return Err(ControlError::Stopped {
                what: "MotoROS first point".into(),
                reason: format!("result {} subcode {}", r.result, r.subcode),
            });
        }
        {
            let mut g = lock(&inner.0);
            for ((_, chain), q) in groups.iter().zip(&q0) {
                g.streams.push(VelocityStream::new(
                    chain.clone(),
                    config.safety.clone(),
                    config.point_period_s,
                    q.clone(),
                    Integration::Trapezoid,
                )?);
            }
        }
        {
            let inner = inner.clone();
            let config = config.clone();
            threads.push(
                std::thread::Builder::new()
                    .name("motoros-motion".into())
                    .spawn(move || stream_points(link, inner, config))
                    .map_err(|e| io("start the motion thread", e))?,
            );
        }
        Ok(Arc::new(Self {
            inner,
            chains: groups.into_iter().map(|g| g.1).collect(),
            config,
            threads,
        }))
    }

    /// One [`Robot`] per arm, in the order of the groups given to `connect`.
    pub fn arms(self: &Arc<Self>) -> Vec<MotorosArm> {
        (0..self.chains.len())
            .map(|index| MotorosArm {
                driver: self.clone(),
                index,
            })
            .collect()
    }

    /// The counters.
    pub fn stats(&self) -> MotorosStats {
        let g = lock(&self.inner.0);
        let mut s = g.stats.clone();
        s.stopped = g.stopped.clone();
        s.safety_stop = g
            .streams
            .iter()
            .find_map(|st| st.safety().stop_reason().map(String::from));
        s
    }

    fn check(&self, g: &Shared) -> Result<()> {
        if let Some(r) = &g.stopped {
            return Err(ControlError::Stopped {
                what: "MotoROS".into(),
                reason: r.clone(),
            });
        }
        let silent = g.last_feedback.elapsed().as_secs_f64();
        if silent > self.config.lost_after_s {
            return Err(ControlError::ControllerSilent {
                what: "MotoROS state port".into(),
                silent_s: silent,
            });
        }
        Ok(())
    }
}

impl Drop for MotorosDriver {
    fn drop(&mut self) {
        {
            let mut g = lock(&self.inner.0);
            g.quit = true;
            for s in &mut g.streams {
                s.request_stop();
            }
        }
        self.inner.1.notify_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// One arm (control group) of a [`MotorosDriver`].
pub struct MotorosArm {
    driver: Arc<MotorosDriver>,
    index: usize,
}

impl MotorosArm {
    /// The driver (counters).
    pub fn driver(&self) -> &MotorosDriver {
        &self.driver
    }
}

impl Robot for MotorosArm {
    fn dof(&self) -> usize {
        self.driver.chains[self.index].dof()
    }

    fn joint_positions(&self) -> Result<DVector<f64>> {
        let g = lock(&self.driver.inner.0);
        self.driver.check(&g)?;
        g.measured[self.index]
            .clone()
            .ok_or_else(|| ControlError::ControllerSilent {
                what: "MotoROS (no feedback yet)".into(),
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
        let mut g = lock(&self.driver.inner.0);
        let link = self.driver.check(&g);
        let s = &mut g.streams[self.index];
        if let Err(e) = link {
            s.request_stop();
            return Err(e);
        }
        s.request(qdot_rad_s, feature_age_s)
    }

    fn stop(&mut self) -> Result<()> {
        lock(&self.driver.inner.0).streams[self.index].request_stop();
        Ok(())
    }
}

impl SteppedRobot for MotorosArm {
    fn chain(&self) -> &SerialChain {
        &self.driver.chains[self.index]
    }

    fn link_report(&self) -> Option<String> {
        let group = lock(&self.driver.inner.0).groups[self.index];
        Some(format!("MotoROS group {group}: {:?}", self.driver.stats()))
    }

    /// Waits for `dt_s` of streamed time under the last request and, with `settle`, until every
    /// arm is at rest, the controller's queue is empty and a state message came after that.
    fn advance(&mut self, dt_s: f64) -> Result<()> {
        let cfg = &self.driver.config;
        let wait = AdvanceWait {
            dt_s,
            timeout_s: cfg.advance_timeout_s,
            max_wait: Duration::from_millis(50),
            what: "MotoROS (advance waited for the motion)",
        };
        wait.run(&self.driver.inner, |g| {
            self.driver.check(g)?;
            let aged = g.streams[self.index].request_age_s() >= dt_s - 1e-9;
            let rested = !cfg.settle || (g.drained && g.status_since_drain >= 1);
            Ok(aged && rested)
        })
    }
}

fn send_point(
    link: &mut MotionLink,
    config: &MotorosConfig,
    sequence: i32,
    blocks: &[GroupState],
) -> Result<MotionReply> {
    if blocks.len() == 1 {
        let b = &blocks[0];
        let p = JointTrajPtFull {
            robot_id: b.group_no,
            sequence,
            valid_fields: b.valid_fields,
            time: b.time,
            positions: b.positions,
            velocities: b.velocities,
            accelerations: b.accelerations,
        };
        link.request(MSG_JOINT_TRAJ_PT_FULL, &p.encode(config.byte_order))
    } else {
        link.request(
            MSG_JOINT_TRAJ_PT_FULL_EX,
            &encode_traj_pt_full_ex(config.byte_order, sequence, blocks),
        )
    }
}

/// The motion thread: keep the controller's queue at about `lead_s`, one point per
/// `point_period_s` from every arm's velocity stream; resend on BUSY.
fn stream_points(mut link: MotionLink, inner: Inner, config: MotorosConfig) {
    let stop_with = |reason: String| {
        let mut g = lock(&inner.0);
        if g.stopped.is_none() {
            g.stopped = Some(reason);
        }
        inner.1.notify_all();
    };
    let group0 = lock(&inner.0).groups[0];
    let mut seq: i32 = 1;
    let mut t_point = 0.0f64;
    let mut quit_since: Option<Instant> = None;
    let sleep = Duration::from_secs_f64(config.interpolation_period_s);
    loop {
        let count = match link.ctrl(group0, command::CHECK_QUEUE_CNT) {
            Ok(r) if r.result == result::SUCCESS => r.subcode,
            Ok(r) => {
                stop_with(format!(
                    "CHECK_QUEUE_CNT: result {} subcode {}",
                    r.result, r.subcode
                ));
                return;
            }
            Err(e) => {
                stop_with(e.to_string());
                return;
            }
        };
        let blocks = {
            let mut g = lock(&inner.0);
            if count == 0 && g.last_sent_at_rest && !g.drained {
                g.drained = true;
                g.status_since_drain = 0;
                inner.1.notify_all();
            }
            if g.quit {
                let q = *quit_since.get_or_insert_with(Instant::now);
                if (g.drained && g.streams.iter().all(|s| s.at_rest()))
                    || q.elapsed().as_secs_f64() > 2.0
                {
                    drop(g);
                    let _ = link.ctrl(group0, command::STOP_TRAJ_MODE);
                    return;
                }
            }
            if g.stopped.is_some() {
                return;
            }
            if count as f64 * config.interpolation_period_s > config.lead_s {
                drop(g);
                std::thread::sleep(sleep);
                continue;
            }
            let requests_idle = g
                .streams
                .iter()
                .all(|s| s.at_rest() && s.request_age_s() > s.safety().config().command_timeout_s);
            if g.last_sent_at_rest && (requests_idle || g.quit) {
                // nothing to move: no point (time does not run for the trajectory)
                drop(g);
                std::thread::sleep(sleep);
                continue;
            }
            let mut blocks = Vec::new();
            let groups = g.groups.clone();
            let mut all_rest = true;
            for (s, no) in g.streams.iter_mut().zip(groups) {
                let out = s.tick(config.point_period_s);
                all_rest &= s.at_rest();
                blocks.push(GroupState {
                    group_no: no,
                    valid_fields: VALID_TIME | VALID_POSITION | VALID_VELOCITY,
                    time: (t_point + config.point_period_s) as f32,
                    positions: to_f32x10(s.target_q()),
                    velocities: to_f32x10(&out.qdot_rad_s),
                    accelerations: [0.0; 10],
                });
            }
            g.last_sent_at_rest = all_rest;
            g.drained = false;
            blocks
        };
        // resend on BUSY until accepted
        loop {
            match send_point(&mut link, &config, seq, &blocks) {
                Ok(r) if r.result == result::SUCCESS => break,
                Ok(r) if r.result == result::BUSY => {
                    lock(&inner.0).stats.busy += 1;
                    std::thread::sleep(sleep);
                }
                Ok(r) => {
                    let _ = link.ctrl(group0, command::STOP_MOTION);
                    stop_with(format!(
                        "point {seq} rejected: result {} subcode {}",
                        r.result, r.subcode
                    ));
                    return;
                }
                Err(e) => {
                    stop_with(e.to_string());
                    return;
                }
            }
        }
        seq += 1;
        t_point += config.point_period_s;
        lock(&inner.0).stats.points_sent += 1;
        inner.1.notify_all();
    }
}

/// The state thread: JOINT_FEEDBACK / _EX per group, ROBOT_STATUS.
fn read_state(mut conn: TcpStream, inner: Inner, order: ByteOrder, dofs: Vec<usize>) {
    let mut fb = FrameBuffer::new(order);
    let mut buf = [0u8; 4096];
    let _ = conn.set_read_timeout(Some(Duration::from_millis(50)));
    loop {
        if lock(&inner.0).quit {
            return;
        }
        match conn.read(&mut buf) {
            Ok(0) => {
                let mut g = lock(&inner.0);
                g.stopped.get_or_insert_with(|| "state port closed".into());
                inner.1.notify_all();
                return;
            }
            Ok(n) => fb.push(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                inner.1.notify_all();
                continue;
            }
            Err(e) => {
                let mut g = lock(&inner.0);
                g.stopped.get_or_insert_with(|| format!("state port: {e}"));
                inner.1.notify_all();
                return;
            }
        }
        loop {
            let (h, body) = match fb.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) => {
                    let mut g = lock(&inner.0);
                    g.stopped.get_or_insert_with(|| e.to_string());
                    inner.1.notify_all();
                    return;
                }
            };
            let mut g = lock(&inner.0);
            let apply = |gs: &GroupState, g: &mut Shared| {
                if gs.valid_fields & VALID_POSITION == 0 {
                    return;
                }
                if let Some(i) = g.groups.iter().position(|n| *n == gs.group_no) {
                    let q = DVector::from_iterator(
                        dofs[i],
                        gs.positions.iter().take(dofs[i]).map(|x| *x as f64),
                    );
                    if q.iter().all(|x| x.is_finite()) {
                        g.measured[i] = Some(q);
                    }
                }
            };
            match h.msg_type {
                MSG_JOINT_FEEDBACK => {
                    if let Ok(gs) = GroupState::read(&mut Reader::new(order, &body)) {
                        apply(&gs, &mut g);
                        g.stats.feedback += 1;
                        g.last_feedback = Instant::now();
                    }
                }
                MSG_JOINT_FEEDBACK_EX => {
                    if let Ok(all) = decode_feedback_ex(order, &body) {
                        for gs in &all {
                            apply(gs, &mut g);
                        }
                        g.stats.feedback += 1;
                        g.last_feedback = Instant::now();
                    }
                }
                MSG_ROBOT_STATUS => {
                    g.stats.status += 1;
                    g.last_feedback = Instant::now();
                    if g.drained {
                        g.status_since_drain += 1;
                    }
                }
                _ => {}
            }
            inner.1.notify_all();
        }
    }
}
