//! ROS 2 messages in CDR: `sensor_msgs/msg/Image`, `CompressedImage`, `CameraInfo`,
//! `JointState`, with their `ros2msg` schema texts (dependencies appended after `MSG:` separators,
//! as `ros2 bag record` writes them).

use super::cdr::{CdrReader, CdrWriter, Problem};

/// Schema name of a raw image.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// Schema name of a compressed image.
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// Schema name of a camera calibration.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// Schema name of joint states.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

const SEP: &str =
    "================================================================================\n";

fn with_header(body: &str, extra: &[(&str, &str)]) -> String {
    let mut s = body.to_string();
    s.push_str(SEP);
    s.push_str("MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n");
    s.push_str(SEP);
    s.push_str("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n");
    for (name, text) in extra {
        s.push_str(SEP);
        s.push_str(&format!("MSG: {name}\n{text}"));
    }
    s
}

/// The `ros2msg` schema text of one of the message types above.
pub fn schema_text(name: &str) -> Option<String> {
    Some(match name {
        IMAGE => with_header(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[],
        ),
        COMPRESSED_IMAGE => with_header("std_msgs/Header header\nstring format\nuint8[] data\n", &[]),
        CAMERA_INFO => with_header(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
            &[(
                "sensor_msgs/RegionOfInterest",
                "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
            )],
        ),
        JOINT_STATE => with_header(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
            &[],
        ),
        _ => return None,
    })
}

/// `std_msgs/Header`: stamp (ns since the epoch of the recording's clock) and frame id.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// `stamp.sec * 1e9 + stamp.nanosec`.
    pub stamp_ns: u64,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, Problem> {
        let sec = r.i32()?;
        let nsec = r.u32()?;
        let frame_id = r.string()?;
        if sec < 0 {
            return Err(format!("header stamp has negative seconds ({sec})"));
        }
        Ok(Self {
            stamp_ns: sec as u64 * 1_000_000_000 + u64::from(nsec),
            frame_id,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        // ROS 2 time is int32 seconds: stamps past 2038 wrap, as in ROS 2 itself.
        w.i32((self.stamp_ns / 1_000_000_000) as i32);
        w.u32((self.stamp_ns % 1_000_000_000) as u32);
        w.string(&self.frame_id);
    }
}

/// `sensor_msgs/msg/Image`, pixels borrowed from the message.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`mono8`, `rgb8`, `bayer_rggb8`, ...).
    pub encoding: String,
    /// Multi-byte pixels are big endian.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// Pixels.
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    /// Decode from CDR.
    pub fn decode(buf: &'a [u8]) -> Result<Self, Problem> {
        let mut r = CdrReader::new(buf)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            encoding: r.string()?,
            is_bigendian: r.u8()? != 0,
            step: r.u32()?,
            data: r.bytes()?,
        })
    }
    /// Encode as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + 64 + self.encoding.len());
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(u8::from(self.is_bigendian));
        w.u32(self.step);
        w.bytes(self.data);
        w.finish()
    }
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    /// Header.
    pub header: Header,
    /// `jpeg`, `png`, or the image_transport form `rgb8; jpeg compressed bgr8`.
    pub format: String,
    /// Compressed bytes.
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    /// Decode from CDR.
    pub fn decode(buf: &'a [u8]) -> Result<Self, Problem> {
        let mut r = CdrReader::new(buf)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            format: r.string()?,
            data: r.bytes()?,
        })
    }
    /// Encode as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        self.header.write(&mut w);
        w.string(&self.format);
        w.bytes(self.data);
        w.finish()
    }
}

/// `sensor_msgs/msg/CameraInfo` (binning and region of interest are written as zero / full
/// image and ignored when read).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`...
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row major.
    pub k: [f64; 9],
    /// Rectification rotation, row major.
    pub r: [f64; 9],
    /// Projection matrix, row major.
    pub p: [f64; 12],
}

impl CameraInfo {
    /// Decode from CDR.
    pub fn decode(buf: &[u8]) -> Result<Self, Problem> {
        let mut r = CdrReader::new(buf)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            distortion_model: r.string()?,
            d: r.f64_seq()?,
            k: r.f64_array()?,
            r: r.f64_array()?,
            p: r.f64_array()?,
        })
    }
    /// Encode as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(0);
        w.u32(0);
        for v in [0, 0, 0, 0] {
            w.u32(v);
        }
        w.u8(0);
        w.finish()
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

impl JointState {
    /// Decode from CDR.
    pub fn decode(buf: &[u8]) -> Result<Self, Problem> {
        let mut r = CdrReader::new(buf)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            name: r.string_seq()?,
            position: r.f64_seq()?,
            velocity: r.f64_seq()?,
            effort: r.f64_seq()?,
        })
    }
    /// Encode as CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_layout_matches_hand_computed_bytes() {
        let img = Image {
            header: Header {
                stamp_ns: 3_000_000_007,
                frame_id: "cam".into(),
            },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: 2,
            data: &[10, 20],
        };
        let b = img.encode();
        let mut want = vec![0u8, 1, 0, 0];
        want.extend(3i32.to_le_bytes());
        want.extend(7u32.to_le_bytes());
        want.extend(4u32.to_le_bytes());
        want.extend(b"cam\0");
        want.extend(1u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(6u32.to_le_bytes());
        want.extend(b"mono8\0");
        want.push(0); // is_bigendian at offset 26
        want.push(0); // pad to 28
        want.extend(2u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend([10, 20]);
        assert_eq!(b, want);
        assert_eq!(Image::decode(&b).unwrap(), img);
    }

    #[test]
    fn camera_info_and_joint_state_round_trip() {
        let ci = CameraInfo {
            header: Header::default(),
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
            k: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                500.0, 0.0, 320.0, 0.0, 0.0, 500.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        assert_eq!(CameraInfo::decode(&ci.encode()).unwrap(), ci);
        let js = JointState {
            header: Header {
                stamp_ns: 5,
                frame_id: String::new(),
            },
            name: vec!["a".into(), "bb".into()],
            position: vec![0.1, f64::MIN_POSITIVE],
            velocity: vec![-0.0, 1e-300],
            effort: vec![],
        };
        let back = JointState::decode(&js.encode()).unwrap();
        assert_eq!(back, js);
        assert!(back.velocity[0].is_sign_negative());
    }

    #[test]
    fn truncated_messages_are_errors() {
        let js = JointState {
            name: vec!["j1".into()],
            position: vec![1.0],
            ..Default::default()
        };
        let b = js.encode();
        for cut in 0..b.len() {
            assert!(JointState::decode(&b[..cut]).is_err(), "cut at {cut}");
        }
    }
}
