//! simple_message framing and the message bodies MotoROS uses, byte for byte as in
//! `docs/protocols.md`, part simple_message (SM §2 framing, §3 header values, §4 type ids,
//! §5 bodies, §6 motion-control codes).
//!
//! A frame is `length: i32` (bytes after itself), then the header `msg_type, comm_type,
//! reply_code` (3 × i32) and the body; every field is a 4-byte int or float, packed, in the
//! controller's byte order (little-endian on DX100/DX200/YRC1000, big-endian on FS100, §2).
//! Joint arrays are 10 × f32 in ROS joint order, radians.

use crate::error::{ControlError, Result};

/// PING (§4).
pub const MSG_PING: i32 = 1;
/// ROBOT_STATUS (state port, topic).
pub const MSG_ROBOT_STATUS: i32 = 13;
/// JOINT_TRAJ_PT_FULL (motion port, request).
pub const MSG_JOINT_TRAJ_PT_FULL: i32 = 14;
/// JOINT_FEEDBACK (state port, topic).
pub const MSG_JOINT_FEEDBACK: i32 = 15;
/// MOTO_MOTION_CTRL (request).
pub const MSG_MOTION_CTRL: i32 = 2001;
/// MOTO_MOTION_REPLY.
pub const MSG_MOTION_REPLY: i32 = 2002;
/// MOTO_JOINT_TRAJ_PT_FULL_EX (multi-group point).
pub const MSG_JOINT_TRAJ_PT_FULL_EX: i32 = 2016;
/// MOTO_JOINT_FEEDBACK_EX (multi-group feedback).
pub const MSG_JOINT_FEEDBACK_EX: i32 = 2017;

/// comm_type TOPIC.
pub const COMM_TOPIC: i32 = 1;
/// comm_type SERVICE_REQUEST.
pub const COMM_REQUEST: i32 = 2;
/// comm_type SERVICE_REPLY.
pub const COMM_REPLY: i32 = 3;
/// reply_code SUCCESS.
pub const REPLY_SUCCESS: i32 = 1;

/// valid_fields bits.
pub const VALID_TIME: i32 = 0x01;
/// Positions valid.
pub const VALID_POSITION: i32 = 0x02;
/// Velocities valid.
pub const VALID_VELOCITY: i32 = 0x04;
/// Accelerations valid.
pub const VALID_ACCELERATION: i32 = 0x08;

/// Motion-control commands (§6).
pub mod command {
    /// Result 0 when ready.
    pub const CHECK_MOTION_READY: i32 = 200101;
    /// Result 0, subcode = queued increments.
    pub const CHECK_QUEUE_CNT: i32 = 200102;
    /// Clear all queues, stop.
    pub const STOP_MOTION: i32 = 200111;
    /// Servo power on.
    pub const START_SERVOS: i32 = 200112;
    /// Stop and servo off.
    pub const STOP_SERVOS: i32 = 200113;
    /// Reset alarm.
    pub const RESET_ALARM: i32 = 200114;
    /// Start INIT_ROS, wait for motion-ready.
    pub const START_TRAJ_MODE: i32 = 200121;
    /// Refused while motion is queued.
    pub const STOP_TRAJ_MODE: i32 = 200122;
    /// Like STOP_TRAJ_MODE, then close without a reply.
    pub const DISCONNECT: i32 = 200130;
}

/// Motion reply results and subcodes (§6).
pub mod result {
    /// Success / true.
    pub const SUCCESS: i32 = 0;
    /// The point slot is occupied: resend.
    pub const BUSY: i32 = 1;
    /// Failure / false.
    pub const FAILURE: i32 = 2;
    /// Invalid request (subcode says why).
    pub const INVALID: i32 = 3;
    /// Alarm.
    pub const ALARM: i32 = 4;
    /// Not ready (subcode says why).
    pub const NOT_READY: i32 = 5;
    /// INVALID: message size.
    pub const SUB_MSGSIZE: i32 = 3001;
    /// INVALID: message type.
    pub const SUB_MSGTYPE: i32 = 3003;
    /// INVALID: group number.
    pub const SUB_GROUPNO: i32 = 3004;
    /// INVALID: sequence.
    pub const SUB_SEQUENCE: i32 = 3005;
    /// INVALID: first point is not the current position.
    pub const SUB_DATA_START_POS: i32 = 3011;
    /// INVALID: position.
    pub const SUB_DATA_POSITION: i32 = 3012;
    /// INVALID: speed above the axis limit.
    pub const SUB_DATA_SPEED: i32 = 3013;
    /// INVALID: TIME|POSITION|VELOCITY missing.
    pub const SUB_DATA_INSUFFICIENT: i32 = 3015;
    /// INVALID: time.
    pub const SUB_DATA_TIME: i32 = 3016;
    /// NOT_READY: job not started (trajectory mode off).
    pub const SUB_NOT_STARTED: i32 = 5008;
}

/// Byte order of the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ByteOrder {
    /// DX100, DX200, YRC1000.
    Little,
    /// FS100.
    Big,
}

/// The three header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Message type id.
    pub msg_type: i32,
    /// TOPIC / SERVICE_REQUEST / SERVICE_REPLY.
    pub comm_type: i32,
    /// 0 for requests and topics; SUCCESS / FAILURE for replies.
    pub reply_code: i32,
}

fn protocol(problem: impl Into<String>) -> ControlError {
    ControlError::Protocol {
        what: "simple_message frame".into(),
        problem: problem.into(),
    }
}

/// Appends packed fields.
#[derive(Debug, Clone)]
pub struct Writer {
    order: ByteOrder,
    /// The bytes so far.
    pub buf: Vec<u8>,
}

impl Writer {
    /// An empty body.
    pub fn new(order: ByteOrder) -> Self {
        Self {
            order,
            buf: Vec::with_capacity(160),
        }
    }
    /// Appends an int32.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        match self.order {
            ByteOrder::Little => self.buf.extend(v.to_le_bytes()),
            ByteOrder::Big => self.buf.extend(v.to_be_bytes()),
        }
        self
    }
    /// Appends a float32.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        match self.order {
            ByteOrder::Little => self.buf.extend(v.to_le_bytes()),
            ByteOrder::Big => self.buf.extend(v.to_be_bytes()),
        }
        self
    }
    /// Appends 10 floats.
    pub fn f32x10(&mut self, v: &[f32; 10]) -> &mut Self {
        for x in v {
            self.f32(*x);
        }
        self
    }
}

/// Reads packed fields.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    order: ByteOrder,
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Reads `data` from its start.
    pub fn new(order: ByteOrder, data: &'a [u8]) -> Self {
        Self {
            order,
            data,
            pos: 0,
        }
    }
    fn take4(&mut self) -> Result<[u8; 4]> {
        let b = self
            .data
            .get(self.pos..self.pos + 4)
            .ok_or_else(|| protocol(format!("body too short ({} bytes)", self.data.len())))?;
        self.pos += 4;
        Ok([b[0], b[1], b[2], b[3]])
    }
    /// Reads an int32.
    pub fn i32(&mut self) -> Result<i32> {
        let b = self.take4()?;
        Ok(match self.order {
            ByteOrder::Little => i32::from_le_bytes(b),
            ByteOrder::Big => i32::from_be_bytes(b),
        })
    }
    /// Reads a float32.
    pub fn f32(&mut self) -> Result<f32> {
        let b = self.take4()?;
        Ok(match self.order {
            ByteOrder::Little => f32::from_le_bytes(b),
            ByteOrder::Big => f32::from_be_bytes(b),
        })
    }
    /// Reads 10 floats.
    pub fn f32x10(&mut self) -> Result<[f32; 10]> {
        let mut v = [0.0; 10];
        for x in &mut v {
            *x = self.f32()?;
        }
        Ok(v)
    }
}

/// A whole frame: length prefix (12 + body length), header, body.
pub fn encode_frame(order: ByteOrder, header: Header, body: &[u8]) -> Vec<u8> {
    let mut w = Writer::new(order);
    w.i32(12 + body.len() as i32)
        .i32(header.msg_type)
        .i32(header.comm_type)
        .i32(header.reply_code);
    w.buf.extend_from_slice(body);
    w.buf
}

/// Largest frame accepted (the biggest MotoROS message, GET_DH_PARAMETERS, is < 600 bytes).
pub const MAX_FRAME_LEN: usize = 4096;

/// Reassembles frames from a byte stream (TCP gives no message boundaries).
#[derive(Debug, Clone)]
pub struct FrameBuffer {
    order: ByteOrder,
    buf: Vec<u8>,
}

impl FrameBuffer {
    /// An empty buffer.
    pub fn new(order: ByteOrder) -> Self {
        Self {
            order,
            buf: Vec::new(),
        }
    }
    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        self.buf.extend_from_slice(data);
    }
    /// The next complete frame, if one is buffered. Fails on a length below 12 or above
    /// [`MAX_FRAME_LEN`] (a wrong byte order shows up here: 148 read swapped is 0x94000000).
    pub fn next_frame(&mut self) -> Result<Option<(Header, Vec<u8>)>> {
        if self.buf.len() < 4 {
            return Ok(None);
        }
        let len = Reader::new(self.order, &self.buf[..4]).i32()?;
        if !(12..=MAX_FRAME_LEN as i32).contains(&len) {
            return Err(protocol(format!(
                "length prefix {len} outside 12..={MAX_FRAME_LEN} (wrong byte order?)"
            )));
        }
        let total = 4 + len as usize;
        if self.buf.len() < total {
            return Ok(None);
        }
        let mut r = Reader::new(self.order, &self.buf[4..16]);
        let header = Header {
            msg_type: r.i32()?,
            comm_type: r.i32()?,
            reply_code: r.i32()?,
        };
        let body = self.buf[16..total].to_vec();
        self.buf.drain(..total);
        Ok(Some((header, body)))
    }
}

/// JOINT_TRAJ_PT_FULL (14): body 136 bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajPtFull {
    /// Control group (0-based).
    pub robot_id: i32,
    /// 0 = first point (current position), then 1, 2, ...
    pub sequence: i32,
    /// valid_fields bits.
    pub valid_fields: i32,
    /// Seconds from trajectory start.
    pub time: f32,
    /// Positions, rad.
    pub positions: [f32; 10],
    /// Velocities, rad/s.
    pub velocities: [f32; 10],
    /// Accelerations (ignored by MotoROS).
    pub accelerations: [f32; 10],
}

impl JointTrajPtFull {
    /// The body.
    pub fn encode(&self, order: ByteOrder) -> Vec<u8> {
        let mut w = Writer::new(order);
        w.i32(self.robot_id)
            .i32(self.sequence)
            .i32(self.valid_fields)
            .f32(self.time)
            .f32x10(&self.positions)
            .f32x10(&self.velocities)
            .f32x10(&self.accelerations);
        w.buf
    }
    /// From a body.
    pub fn decode(order: ByteOrder, body: &[u8]) -> Result<Self> {
        let mut r = Reader::new(order, body);
        Ok(Self {
            robot_id: r.i32()?,
            sequence: r.i32()?,
            valid_fields: r.i32()?,
            time: r.f32()?,
            positions: r.f32x10()?,
            velocities: r.f32x10()?,
            accelerations: r.f32x10()?,
        })
    }
}

/// One group's block: the JOINT_FEEDBACK (15) body, and the group blocks of 2016 / 2017
/// (groupNo, valid_fields, time, pos, vel, acc; 132 bytes).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GroupState {
    /// Control group (0-based).
    pub group_no: i32,
    /// valid_fields bits.
    pub valid_fields: i32,
    /// Seconds (points: from trajectory start; feedback: 0).
    pub time: f32,
    /// Positions, rad.
    pub positions: [f32; 10],
    /// Velocities, rad/s.
    pub velocities: [f32; 10],
    /// Accelerations.
    pub accelerations: [f32; 10],
}

impl GroupState {
    /// Appends the 132-byte block.
    pub fn write(&self, w: &mut Writer) {
        w.i32(self.group_no)
            .i32(self.valid_fields)
            .f32(self.time)
            .f32x10(&self.positions)
            .f32x10(&self.velocities)
            .f32x10(&self.accelerations);
    }
    /// Reads a 132-byte block.
    pub fn read(r: &mut Reader<'_>) -> Result<Self> {
        Ok(Self {
            group_no: r.i32()?,
            valid_fields: r.i32()?,
            time: r.f32()?,
            positions: r.f32x10()?,
            velocities: r.f32x10()?,
            accelerations: r.f32x10()?,
        })
    }
}

/// MOTO_JOINT_TRAJ_PT_FULL_EX (2016): `n`, shared sequence, `n` group blocks.
pub fn encode_traj_pt_full_ex(order: ByteOrder, sequence: i32, groups: &[GroupState]) -> Vec<u8> {
    let mut w = Writer::new(order);
    w.i32(groups.len() as i32).i32(sequence);
    for g in groups {
        g.write(&mut w);
    }
    w.buf
}

/// Decodes 2016: (sequence, groups). Fails on more than 4 groups or a short body.
pub fn decode_traj_pt_full_ex(order: ByteOrder, body: &[u8]) -> Result<(i32, Vec<GroupState>)> {
    let mut r = Reader::new(order, body);
    let n = r.i32()?;
    if !(0..=4).contains(&n) {
        return Err(protocol(format!("{n} groups in a 2016 point (at most 4)")));
    }
    let seq = r.i32()?;
    let groups = (0..n)
        .map(|_| GroupState::read(&mut r))
        .collect::<Result<_>>()?;
    Ok((seq, groups))
}

/// MOTO_JOINT_FEEDBACK_EX (2017): `n`, then always 4 blocks (unused ones zero).
pub fn encode_feedback_ex(order: ByteOrder, groups: &[GroupState]) -> Vec<u8> {
    let mut w = Writer::new(order);
    w.i32(groups.len().min(4) as i32);
    for k in 0..4 {
        groups.get(k).cloned().unwrap_or_default().write(&mut w);
    }
    w.buf
}

/// Decodes 2017: the `n` valid blocks.
pub fn decode_feedback_ex(order: ByteOrder, body: &[u8]) -> Result<Vec<GroupState>> {
    let mut r = Reader::new(order, body);
    let n = r.i32()?;
    if !(0..=4).contains(&n) {
        return Err(protocol(format!(
            "{n} groups in a 2017 feedback (at most 4)"
        )));
    }
    let mut out = Vec::new();
    for k in 0..4i32 {
        let g = GroupState::read(&mut r)?;
        if k < n {
            out.push(g);
        }
    }
    Ok(out)
}

/// ROBOT_STATUS (13): seven tri-state ints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotStatus {
    /// Servo power on.
    pub drives_powered: i32,
    /// E-stop pressed.
    pub e_stopped: i32,
    /// Active alarm number.
    pub error_code: i32,
    /// An alarm is active.
    pub in_error: i32,
    /// Moving.
    pub in_motion: i32,
    /// 1 manual (teach), 2 auto (play).
    pub mode: i32,
    /// Ready for motion.
    pub motion_possible: i32,
}

impl RobotStatus {
    /// The body.
    pub fn encode(&self, order: ByteOrder) -> Vec<u8> {
        let mut w = Writer::new(order);
        for v in [
            self.drives_powered,
            self.e_stopped,
            self.error_code,
            self.in_error,
            self.in_motion,
            self.mode,
            self.motion_possible,
        ] {
            w.i32(v);
        }
        w.buf
    }
    /// From a body.
    pub fn decode(order: ByteOrder, body: &[u8]) -> Result<Self> {
        let mut r = Reader::new(order, body);
        Ok(Self {
            drives_powered: r.i32()?,
            e_stopped: r.i32()?,
            error_code: r.i32()?,
            in_error: r.i32()?,
            in_motion: r.i32()?,
            mode: r.i32()?,
            motion_possible: r.i32()?,
        })
    }
}

/// MOTO_MOTION_CTRL (2001): body 52 bytes (`data[10]` zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotionCtrl {
    /// Control group.
    pub robot_id: i32,
    /// Echoed in the reply.
    pub sequence: i32,
    /// One of [`command`].
    pub command: i32,
}

impl MotionCtrl {
    /// The body.
    pub fn encode(&self, order: ByteOrder) -> Vec<u8> {
        let mut w = Writer::new(order);
        w.i32(self.robot_id)
            .i32(self.sequence)
            .i32(self.command)
            .f32x10(&[0.0; 10]);
        w.buf
    }
    /// From a body.
    pub fn decode(order: ByteOrder, body: &[u8]) -> Result<Self> {
        let mut r = Reader::new(order, body);
        Ok(Self {
            robot_id: r.i32()?,
            sequence: r.i32()?,
            command: r.i32()?,
        })
    }
}

/// MOTO_MOTION_REPLY (2002): body 60 bytes (`data[10]` zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotionReply {
    /// Control group (-1 for other requests).
    pub robot_id: i32,
    /// The request's sequence.
    pub sequence: i32,
    /// The ctrl command, or the request's msg_type.
    pub command: i32,
    /// One of [`result`].
    pub result: i32,
    /// Detail (queue count for CHECK_QUEUE_CNT).
    pub subcode: i32,
}

impl MotionReply {
    /// The body.
    pub fn encode(&self, order: ByteOrder) -> Vec<u8> {
        let mut w = Writer::new(order);
        w.i32(self.robot_id)
            .i32(self.sequence)
            .i32(self.command)
            .i32(self.result)
            .i32(self.subcode)
            .f32x10(&[0.0; 10]);
        w.buf
    }
    /// From a body.
    pub fn decode(order: ByteOrder, body: &[u8]) -> Result<Self> {
        let mut r = Reader::new(order, body);
        Ok(Self {
            robot_id: r.i32()?,
            sequence: r.i32()?,
            command: r.i32()?,
            result: r.i32()?,
            subcode: r.i32()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    fn pad10(v: &[f32]) -> [f32; 10] {
        let mut a = [0.0; 10];
        a[..v.len()].copy_from_slice(v);
        a
    }

    /// The JOINT_TRAJ_PT_FULL example of §10 (152 bytes; it writes π/2 as 1.5707963).
    #[test]
    #[allow(clippy::approx_constant)]
    fn joint_traj_pt_full_matches_the_hex_example() {
        let p = JointTrajPtFull {
            robot_id: 0,
            sequence: 1,
            valid_fields: 0x07,
            time: 0.5,
            positions: pad10(&[0.1, -0.2, 0.3, 0.0, 1.5707963, 0.0]),
            velocities: pad10(&[0.05, -0.05, 0.05]),
            accelerations: [0.0; 10],
        };
        let frame = encode_frame(
            ByteOrder::Little,
            Header {
                msg_type: MSG_JOINT_TRAJ_PT_FULL,
                comm_type: COMM_REQUEST,
                reply_code: 0,
            },
            &p.encode(ByteOrder::Little),
        );
        let mut want = hex("94 00 00 00 0e 00 00 00 02 00 00 00 00 00 00 00
             00 00 00 00 01 00 00 00 07 00 00 00 00 00 00 3f
             cd cc cc 3d cd cc 4c be 9a 99 99 3e 00 00 00 00
             da 0f c9 3f 00 00 00 00 00 00 00 00 00 00 00 00
             00 00 00 00 00 00 00 00 cd cc 4c 3d cd cc 4c bd
             cd cc 4c 3d");
        want.resize(152, 0);
        assert_eq!(frame, want);
        // the FS100 (big-endian) start of the same message
        let be = encode_frame(
            ByteOrder::Big,
            Header {
                msg_type: 14,
                comm_type: 2,
                reply_code: 0,
            },
            &p.encode(ByteOrder::Big),
        );
        assert_eq!(
            be[..32],
            hex("00 00 00 94 00 00 00 0e 00 00 00 02 00 00 00 00 00 00 00 00 00 00 00 01 00 00 00 07 3f 00 00 00")[..]
        );
        let mut fb = FrameBuffer::new(ByteOrder::Little);
        fb.push(&frame[..50]);
        assert!(fb.next_frame().unwrap().is_none());
        fb.push(&frame[50..]);
        let (h, body) = fb.next_frame().unwrap().unwrap();
        assert_eq!(h.msg_type, 14);
        assert_eq!(
            JointTrajPtFull::decode(ByteOrder::Little, &body).unwrap(),
            p
        );
    }

    #[test]
    fn busy_reply_start_traj_mode_ping_and_status_match_the_examples() {
        let busy = MotionReply {
            robot_id: 0,
            sequence: 1,
            command: 14,
            result: result::BUSY,
            subcode: 0,
        };
        let f = encode_frame(
            ByteOrder::Little,
            Header {
                msg_type: MSG_MOTION_REPLY,
                comm_type: COMM_REPLY,
                reply_code: REPLY_SUCCESS,
            },
            &busy.encode(ByteOrder::Little),
        );
        let mut want = hex("48 00 00 00 d2 07 00 00 03 00 00 00 01 00 00 00
             00 00 00 00 01 00 00 00 0e 00 00 00 01 00 00 00");
        want.resize(76, 0);
        assert_eq!(f, want);
        let start = MotionCtrl {
            robot_id: 0,
            sequence: 0,
            command: command::START_TRAJ_MODE,
        };
        let f = encode_frame(
            ByteOrder::Little,
            Header {
                msg_type: MSG_MOTION_CTRL,
                comm_type: COMM_REQUEST,
                reply_code: 0,
            },
            &start.encode(ByteOrder::Little),
        );
        let mut want = hex("40 00 00 00 d1 07 00 00 02 00 00 00 00 00 00 00
             00 00 00 00 00 00 00 00 b9 0d 03 00");
        want.resize(68, 0);
        assert_eq!(f, want);
        let ping = encode_frame(
            ByteOrder::Little,
            Header {
                msg_type: MSG_PING,
                comm_type: COMM_REQUEST,
                reply_code: 0,
            },
            &[],
        );
        assert_eq!(ping, hex("0c 00 00 00 01 00 00 00 02 00 00 00 00 00 00 00"));
        let status = RobotStatus {
            drives_powered: 1,
            e_stopped: 0,
            error_code: 0,
            in_error: 0,
            in_motion: 0,
            mode: 2,
            motion_possible: 1,
        };
        let f = encode_frame(
            ByteOrder::Little,
            Header {
                msg_type: MSG_ROBOT_STATUS,
                comm_type: COMM_TOPIC,
                reply_code: 0,
            },
            &status.encode(ByteOrder::Little),
        );
        assert_eq!(f, hex("28 00 00 00 0d 00 00 00 01 00 00 00 00 00 00 00 01 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 02 00 00 00 01 00 00 00"));
        let (_, body) = FrameBuffer::new(ByteOrder::Little)
            .tap_push(&f)
            .next_frame()
            .unwrap()
            .unwrap();
        assert_eq!(
            RobotStatus::decode(ByteOrder::Little, &body).unwrap(),
            status
        );
    }

    impl FrameBuffer {
        fn tap_push(mut self, d: &[u8]) -> Self {
            self.push(d);
            self
        }
    }

    #[test]
    fn multi_group_bodies_round_trip() {
        let g = |n: i32| GroupState {
            group_no: n,
            valid_fields: 0x07,
            time: 0.25,
            positions: pad10(&[0.1 * n as f32; 7]),
            velocities: pad10(&[0.01; 7]),
            accelerations: [0.0; 10],
        };
        let body = encode_traj_pt_full_ex(ByteOrder::Big, 9, &[g(0), g(1)]);
        assert_eq!(body.len(), 8 + 2 * 132);
        assert_eq!(
            decode_traj_pt_full_ex(ByteOrder::Big, &body).unwrap(),
            (9, vec![g(0), g(1)])
        );
        let fb = encode_feedback_ex(ByteOrder::Little, &[g(0), g(1), g(2)]);
        assert_eq!(fb.len(), 532);
        assert_eq!(
            decode_feedback_ex(ByteOrder::Little, &fb).unwrap(),
            vec![g(0), g(1), g(2)]
        );
        assert!(decode_traj_pt_full_ex(ByteOrder::Little, &body[..100]).is_err());
    }

    #[test]
    fn bad_frames_are_errors() {
        // a big-endian frame read as little-endian: length 0x94000000
        let be = encode_frame(
            ByteOrder::Big,
            Header {
                msg_type: 14,
                comm_type: 2,
                reply_code: 0,
            },
            &[0; 136],
        );
        let mut fb = FrameBuffer::new(ByteOrder::Little);
        fb.push(&be);
        let e = fb.next_frame().unwrap_err().to_string();
        assert!(e.contains("byte order"), "{e}");
        let mut fb = FrameBuffer::new(ByteOrder::Little);
        fb.push(&[4, 0, 0, 0, 1, 0, 0, 0]);
        assert!(fb.next_frame().is_err());
        assert!(MotionReply::decode(ByteOrder::Little, &[0; 10]).is_err());
    }
}
