//! Foxglove schemas in protobuf: `foxglove.RawImage`, `foxglove.CompressedImage`,
//! `foxglove.CameraCalibration` (read and written) and `foxglove.ImageAnnotations` (points, lines,
//! text and circles over an image), with the `FileDescriptorSet`s that an MCAP schema record
//! carries for them. Field numbers are those of the published Foxglove `.proto` files; each
//! message's fields (name, number, type) are declared once, in a `proto_fields!` module below,
//! which the descriptor, the decoder and the encoder all read.

use super::cdr::Problem;
use super::protobuf::{
    file_descriptor_set, proto_fields, push_doubles, timestamp_fields, timestamp_file, FieldIter,
    FieldSpec, FieldType, FileSpec, MessageSpec, MessageWriter,
};

/// Schema name of a raw image.
pub const RAW_IMAGE: &str = "foxglove.RawImage";
/// Schema name of a compressed image.
pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";
/// Schema name of a camera calibration.
pub const CAMERA_CALIBRATION: &str = "foxglove.CameraCalibration";
/// Schema name of image annotations.
pub const IMAGE_ANNOTATIONS: &str = "foxglove.ImageAnnotations";

const TS: FieldType = FieldType::Message(".google.protobuf.Timestamp");
const POINT2: FieldType = FieldType::Message(".foxglove.Point2");
const COLOR: FieldType = FieldType::Message(".foxglove.Color");

fn file(name: &'static str, deps: Vec<&'static str>, msg: MessageSpec) -> FileSpec {
    FileSpec {
        name,
        package: "foxglove",
        dependencies: deps,
        messages: vec![msg],
    }
}

fn msg(name: &'static str, fields: Vec<FieldSpec>) -> MessageSpec {
    MessageSpec {
        name,
        fields,
        enums: vec![],
    }
}

proto_fields! {
    /// Fields of `foxglove.RawImage`.
    raw_image {
        TIMESTAMP = field("timestamp", 1, TS),
        FRAME_ID = field("frame_id", 7, String),
        WIDTH = field("width", 2, Fixed32),
        HEIGHT = field("height", 3, Fixed32),
        ENCODING = field("encoding", 4, String),
        STEP = field("step", 5, Fixed32),
        DATA = field("data", 6, Bytes),
    }
}

proto_fields! {
    /// Fields of `foxglove.CompressedImage`.
    compressed_image {
        TIMESTAMP = field("timestamp", 1, TS),
        FRAME_ID = field("frame_id", 4, String),
        DATA = field("data", 2, Bytes),
        FORMAT = field("format", 3, String),
    }
}

proto_fields! {
    /// Fields of `foxglove.CameraCalibration`.
    camera_calibration {
        TIMESTAMP = field("timestamp", 1, TS),
        FRAME_ID = field("frame_id", 9, String),
        WIDTH = field("width", 2, Fixed32),
        HEIGHT = field("height", 3, Fixed32),
        DISTORTION_MODEL = field("distortion_model", 4, String),
        D = repeated("D", 5, Double),
        K = repeated("K", 6, Double),
        R = repeated("R", 7, Double),
        P = repeated("P", 8, Double),
    }
}

proto_fields! {
    /// Fields of `foxglove.Point2`.
    point2_fields {
        X = field("x", 1, Double),
        Y = field("y", 2, Double),
    }
}

proto_fields! {
    /// Fields of `foxglove.Color`.
    color_fields {
        R = field("r", 1, Double),
        G = field("g", 2, Double),
        B = field("b", 3, Double),
        A = field("a", 4, Double),
    }
}

proto_fields! {
    /// Fields of `foxglove.CircleAnnotation`.
    circle_annotation {
        TIMESTAMP = field("timestamp", 1, TS),
        POSITION = field("position", 2, POINT2),
        DIAMETER = field("diameter", 3, Double),
        THICKNESS = field("thickness", 4, Double),
        FILL_COLOR = field("fill_color", 5, COLOR),
        OUTLINE_COLOR = field("outline_color", 6, COLOR),
    }
}

proto_fields! {
    /// Fields of `foxglove.PointsAnnotation`.
    points_annotation {
        TIMESTAMP = field("timestamp", 1, TS),
        TYPE = field("type", 2, Enum(".foxglove.PointsAnnotation.Type")),
        POINTS = repeated("points", 3, POINT2),
        OUTLINE_COLOR = field("outline_color", 4, COLOR),
        OUTLINE_COLORS = repeated("outline_colors", 5, COLOR),
        FILL_COLOR = field("fill_color", 6, COLOR),
        THICKNESS = field("thickness", 7, Double),
    }
}

proto_fields! {
    /// Fields of `foxglove.TextAnnotation`.
    text_annotation {
        TIMESTAMP = field("timestamp", 1, TS),
        POSITION = field("position", 2, POINT2),
        TEXT = field("text", 3, String),
        FONT_SIZE = field("font_size", 4, Double),
        TEXT_COLOR = field("text_color", 5, COLOR),
        BACKGROUND_COLOR = field("background_color", 6, COLOR),
    }
}

proto_fields! {
    /// Fields of `foxglove.ImageAnnotations`.
    image_annotations {
        CIRCLES = repeated("circles", 1, Message(".foxglove.CircleAnnotation")),
        POINTS = repeated("points", 2, Message(".foxglove.PointsAnnotation")),
        TEXTS = repeated("texts", 3, Message(".foxglove.TextAnnotation")),
    }
}

/// The `FileDescriptorSet` of one of the four schemas above.
pub fn schema_data(name: &str) -> Option<Vec<u8>> {
    let ts = "google/protobuf/timestamp.proto";
    let one = |file_name, deps, msg_name, fields: &[FieldSpec]| {
        file(file_name, deps, msg(msg_name, fields.to_vec()))
    };
    let files = match name {
        RAW_IMAGE => vec![
            timestamp_file(),
            one(
                "foxglove/RawImage.proto",
                vec![ts],
                "RawImage",
                raw_image::FIELDS,
            ),
        ],
        COMPRESSED_IMAGE => vec![
            timestamp_file(),
            one(
                "foxglove/CompressedImage.proto",
                vec![ts],
                "CompressedImage",
                compressed_image::FIELDS,
            ),
        ],
        CAMERA_CALIBRATION => vec![
            timestamp_file(),
            one(
                "foxglove/CameraCalibration.proto",
                vec![ts],
                "CameraCalibration",
                camera_calibration::FIELDS,
            ),
        ],
        IMAGE_ANNOTATIONS => {
            let deps = || vec!["foxglove/Color.proto", "foxglove/Point2.proto", ts];
            vec![
                timestamp_file(),
                one(
                    "foxglove/Point2.proto",
                    vec![],
                    "Point2",
                    point2_fields::FIELDS,
                ),
                one(
                    "foxglove/Color.proto",
                    vec![],
                    "Color",
                    color_fields::FIELDS,
                ),
                one(
                    "foxglove/CircleAnnotation.proto",
                    deps(),
                    "CircleAnnotation",
                    circle_annotation::FIELDS,
                ),
                file(
                    "foxglove/PointsAnnotation.proto",
                    deps(),
                    MessageSpec {
                        name: "PointsAnnotation",
                        fields: points_annotation::FIELDS.to_vec(),
                        enums: vec![(
                            "Type",
                            PointsType::ALL
                                .iter()
                                .map(|t| (t.proto_name(), t.number() as i32))
                                .collect(),
                        )],
                    },
                ),
                one(
                    "foxglove/TextAnnotation.proto",
                    deps(),
                    "TextAnnotation",
                    text_annotation::FIELDS,
                ),
                one(
                    "foxglove/ImageAnnotations.proto",
                    vec![
                        "foxglove/CircleAnnotation.proto",
                        "foxglove/PointsAnnotation.proto",
                        "foxglove/TextAnnotation.proto",
                    ],
                    "ImageAnnotations",
                    image_annotations::FIELDS,
                ),
            ]
        }
        _ => return None,
    };
    Some(file_descriptor_set(&files))
}

fn timestamp(stamp_ns: u64) -> MessageWriter {
    use timestamp_fields as f;
    let mut t = MessageWriter::new();
    t.varint(f::SECONDS, stamp_ns / 1_000_000_000)
        .varint(f::NANOS, stamp_ns % 1_000_000_000);
    t
}

fn read_timestamp(b: &[u8]) -> Result<u64, Problem> {
    use timestamp_fields as f;
    let (mut s, mut n) = (0i64, 0i64);
    for fv in FieldIter::new(b) {
        match fv? {
            (f::SECONDS, v) => s = v.as_varint()? as i64,
            (f::NANOS, v) => n = v.as_varint()? as i64 as i32 as i64,
            _ => {}
        }
    }
    if s < 0 || !(0..1_000_000_000).contains(&n) {
        return Err(format!("timestamp {s} s {n} ns is out of range"));
    }
    (s as u64)
        .checked_mul(1_000_000_000)
        .and_then(|x| x.checked_add(n as u64))
        .ok_or_else(|| format!("timestamp {s} s overflows nanoseconds"))
}

/// `foxglove.RawImage`, pixels borrowed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawImage<'a> {
    /// Timestamp, ns.
    pub stamp_ns: u64,
    /// Frame id.
    pub frame_id: String,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixel encoding.
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// Pixels.
    pub data: &'a [u8],
}

impl<'a> RawImage<'a> {
    /// Decode.
    pub fn decode(buf: &'a [u8]) -> Result<Self, Problem> {
        use raw_image as f;
        let mut m = Self::default();
        for fv in FieldIter::new(buf) {
            match fv? {
                (f::TIMESTAMP, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (f::FRAME_ID, v) => m.frame_id = v.as_string()?,
                (f::WIDTH, v) => m.width = v.as_u32()?,
                (f::HEIGHT, v) => m.height = v.as_u32()?,
                (f::ENCODING, v) => m.encoding = v.as_string()?,
                (f::STEP, v) => m.step = v.as_u32()?,
                (f::DATA, v) => m.data = v.as_bytes()?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        use raw_image as f;
        let mut w = MessageWriter::new();
        w.message(f::TIMESTAMP, &timestamp(self.stamp_ns))
            .string(f::FRAME_ID, &self.frame_id)
            .fixed32(f::WIDTH, self.width)
            .fixed32(f::HEIGHT, self.height)
            .string(f::ENCODING, &self.encoding)
            .fixed32(f::STEP, self.step)
            .bytes(f::DATA, self.data);
        w.finish()
    }
}

/// `foxglove.CompressedImage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompressedImage<'a> {
    /// Timestamp, ns.
    pub stamp_ns: u64,
    /// Frame id.
    pub frame_id: String,
    /// Compressed bytes.
    pub data: &'a [u8],
    /// `jpeg`, `png`, `webp`...
    pub format: String,
}

impl<'a> CompressedImage<'a> {
    /// Decode.
    pub fn decode(buf: &'a [u8]) -> Result<Self, Problem> {
        use compressed_image as f;
        let mut m = Self::default();
        for fv in FieldIter::new(buf) {
            match fv? {
                (f::TIMESTAMP, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (f::FRAME_ID, v) => m.frame_id = v.as_string()?,
                (f::DATA, v) => m.data = v.as_bytes()?,
                (f::FORMAT, v) => m.format = v.as_string()?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        use compressed_image as f;
        let mut w = MessageWriter::new();
        w.message(f::TIMESTAMP, &timestamp(self.stamp_ns))
            .string(f::FRAME_ID, &self.frame_id)
            .bytes(f::DATA, self.data)
            .string(f::FORMAT, &self.format);
        w.finish()
    }
}

/// `foxglove.CameraCalibration`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraCalibration {
    /// Timestamp, ns.
    pub stamp_ns: u64,
    /// Frame id.
    pub frame_id: String,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Distortion model.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsics, row major (9).
    pub k: Vec<f64>,
    /// Rectification, row major (9).
    pub r: Vec<f64>,
    /// Projection, row major (12).
    pub p: Vec<f64>,
}

impl CameraCalibration {
    /// Decode.
    pub fn decode(buf: &[u8]) -> Result<Self, Problem> {
        use camera_calibration as f;
        let mut m = Self::default();
        for fv in FieldIter::new(buf) {
            match fv? {
                (f::TIMESTAMP, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (f::FRAME_ID, v) => m.frame_id = v.as_string()?,
                (f::WIDTH, v) => m.width = v.as_u32()?,
                (f::HEIGHT, v) => m.height = v.as_u32()?,
                (f::DISTORTION_MODEL, v) => m.distortion_model = v.as_string()?,
                (f::D, v) => push_doubles(&mut m.d, &v)?,
                (f::K, v) => push_doubles(&mut m.k, &v)?,
                (f::R, v) => push_doubles(&mut m.r, &v)?,
                (f::P, v) => push_doubles(&mut m.p, &v)?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        use camera_calibration as f;
        let mut w = MessageWriter::new();
        w.message(f::TIMESTAMP, &timestamp(self.stamp_ns))
            .string(f::FRAME_ID, &self.frame_id)
            .fixed32(f::WIDTH, self.width)
            .fixed32(f::HEIGHT, self.height)
            .string(f::DISTORTION_MODEL, &self.distortion_model)
            .packed_doubles(f::D, &self.d)
            .packed_doubles(f::K, &self.k)
            .packed_doubles(f::R, &self.r)
            .packed_doubles(f::P, &self.p);
        w.finish()
    }
}

/// An RGBA colour, components in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

impl Color {
    /// An opaque colour from 8-bit components.
    pub fn rgb8(r: u8, g: u8, b: u8) -> Self {
        Self {
            r: f64::from(r) / 255.0,
            g: f64::from(g) / 255.0,
            b: f64::from(b) / 255.0,
            a: 1.0,
        }
    }
    fn encode(&self) -> MessageWriter {
        use color_fields as f;
        let mut w = MessageWriter::new();
        w.double(f::R, self.r)
            .double(f::G, self.g)
            .double(f::B, self.b)
            .double(f::A, self.a);
        w
    }
    fn decode(b: &[u8]) -> Result<Self, Problem> {
        use color_fields as f;
        let mut c = Self::default();
        for fv in FieldIter::new(b) {
            match fv? {
                (f::R, v) => c.r = v.as_f64()?,
                (f::G, v) => c.g = v.as_f64()?,
                (f::B, v) => c.b = v.as_f64()?,
                (f::A, v) => c.a = v.as_f64()?,
                _ => {}
            }
        }
        Ok(c)
    }
}

fn point2(p: [f64; 2]) -> MessageWriter {
    use point2_fields as f;
    let mut w = MessageWriter::new();
    w.double(f::X, p[0]).double(f::Y, p[1]);
    w
}

fn read_point2(b: &[u8]) -> Result<[f64; 2], Problem> {
    use point2_fields as f;
    let mut p = [0.0; 2];
    for fv in FieldIter::new(b) {
        match fv? {
            (f::X, v) => p[0] = v.as_f64()?,
            (f::Y, v) => p[1] = v.as_f64()?,
            _ => {}
        }
    }
    Ok(p)
}

/// How the points of a [`PointsAnnotation`] are drawn (`PointsAnnotation.Type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointsType {
    /// 0
    #[default]
    Unknown,
    /// 1: individual points.
    Points,
    /// 2: a closed polygon.
    LineLoop,
    /// 3: a polyline.
    LineStrip,
    /// 4: independent segments, points taken in pairs.
    LineList,
}

impl PointsType {
    /// Every value, in the order of the enum's descriptor.
    const ALL: [PointsType; 5] = [
        PointsType::Unknown,
        PointsType::Points,
        PointsType::LineLoop,
        PointsType::LineStrip,
        PointsType::LineList,
    ];
    /// The value's number and its name in `PointsAnnotation.Type`: the one place both are
    /// written (descriptor, encoder and decoder use it).
    fn proto(self) -> (u64, &'static str) {
        match self {
            PointsType::Unknown => (0, "UNKNOWN"),
            PointsType::Points => (1, "POINTS"),
            PointsType::LineLoop => (2, "LINE_LOOP"),
            PointsType::LineStrip => (3, "LINE_STRIP"),
            PointsType::LineList => (4, "LINE_LIST"),
        }
    }
    fn number(self) -> u64 {
        self.proto().0
    }
    fn proto_name(self) -> &'static str {
        self.proto().1
    }
    fn from_number(n: u64) -> Self {
        Self::ALL
            .into_iter()
            .find(|t| t.number() == n)
            .unwrap_or(PointsType::Unknown)
    }
}

/// `foxglove.PointsAnnotation`: points or lines in pixel coordinates (origin at the top-left
/// corner of the top-left pixel: the centre of pixel (0, 0) is (0.5, 0.5)).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointsAnnotation {
    /// Timestamp of the image it belongs to, ns.
    pub stamp_ns: u64,
    /// Drawing type.
    pub kind: PointsType,
    /// Points, pixels.
    pub points: Vec<[f64; 2]>,
    /// Outline colour.
    pub outline_color: Color,
    /// Fill colour.
    pub fill_color: Color,
    /// Line thickness / point size, pixels.
    pub thickness: f64,
}

/// `foxglove.TextAnnotation`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TextAnnotation {
    /// Timestamp, ns.
    pub stamp_ns: u64,
    /// Bottom-left of the text, pixels.
    pub position: [f64; 2],
    /// Text.
    pub text: String,
    /// Font size, pixels.
    pub font_size: f64,
    /// Text colour.
    pub text_color: Color,
    /// Background colour.
    pub background_color: Color,
}

/// `foxglove.CircleAnnotation`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CircleAnnotation {
    /// Timestamp, ns.
    pub stamp_ns: u64,
    /// Centre, pixels.
    pub position: [f64; 2],
    /// Diameter, pixels.
    pub diameter: f64,
    /// Outline thickness, pixels.
    pub thickness: f64,
    /// Fill colour.
    pub fill_color: Color,
    /// Outline colour.
    pub outline_color: Color,
}

/// `foxglove.ImageAnnotations`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImageAnnotations {
    /// Circles.
    pub circles: Vec<CircleAnnotation>,
    /// Points and lines.
    pub points: Vec<PointsAnnotation>,
    /// Texts.
    pub texts: Vec<TextAnnotation>,
}

impl ImageAnnotations {
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        use {circle_annotation as c_f, points_annotation as p_f, text_annotation as t_f};
        let mut w = MessageWriter::new();
        for c in &self.circles {
            let mut m = MessageWriter::new();
            m.message(c_f::TIMESTAMP, &timestamp(c.stamp_ns))
                .message(c_f::POSITION, &point2(c.position))
                .double(c_f::DIAMETER, c.diameter)
                .double(c_f::THICKNESS, c.thickness)
                .message(c_f::FILL_COLOR, &c.fill_color.encode())
                .message(c_f::OUTLINE_COLOR, &c.outline_color.encode());
            w.message(image_annotations::CIRCLES, &m);
        }
        for p in &self.points {
            let mut m = MessageWriter::new();
            m.message(p_f::TIMESTAMP, &timestamp(p.stamp_ns))
                .varint(p_f::TYPE, p.kind.number());
            for q in &p.points {
                m.message(p_f::POINTS, &point2(*q));
            }
            m.message(p_f::OUTLINE_COLOR, &p.outline_color.encode())
                .message(p_f::FILL_COLOR, &p.fill_color.encode())
                .double(p_f::THICKNESS, p.thickness);
            w.message(image_annotations::POINTS, &m);
        }
        for t in &self.texts {
            let mut m = MessageWriter::new();
            m.message(t_f::TIMESTAMP, &timestamp(t.stamp_ns))
                .message(t_f::POSITION, &point2(t.position))
                .string(t_f::TEXT, &t.text)
                .double(t_f::FONT_SIZE, t.font_size)
                .message(t_f::TEXT_COLOR, &t.text_color.encode())
                .message(t_f::BACKGROUND_COLOR, &t.background_color.encode());
            w.message(image_annotations::TEXTS, &m);
        }
        w.finish()
    }

    /// Decode.
    pub fn decode(buf: &[u8]) -> Result<Self, Problem> {
        use {circle_annotation as c_f, points_annotation as p_f, text_annotation as t_f};
        let mut out = Self::default();
        for fv in FieldIter::new(buf) {
            let (n, v) = fv?;
            match n {
                image_annotations::CIRCLES => {
                    let mut c = CircleAnnotation::default();
                    for fv in FieldIter::new(v.as_bytes()?) {
                        match fv? {
                            (c_f::TIMESTAMP, v) => c.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (c_f::POSITION, v) => c.position = read_point2(v.as_bytes()?)?,
                            (c_f::DIAMETER, v) => c.diameter = v.as_f64()?,
                            (c_f::THICKNESS, v) => c.thickness = v.as_f64()?,
                            (c_f::FILL_COLOR, v) => c.fill_color = Color::decode(v.as_bytes()?)?,
                            (c_f::OUTLINE_COLOR, v) => {
                                c.outline_color = Color::decode(v.as_bytes()?)?
                            }
                            _ => {}
                        }
                    }
                    out.circles.push(c);
                }
                image_annotations::POINTS => {
                    let mut p = PointsAnnotation::default();
                    for fv in FieldIter::new(v.as_bytes()?) {
                        match fv? {
                            (p_f::TIMESTAMP, v) => p.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (p_f::TYPE, v) => p.kind = PointsType::from_number(v.as_varint()?),
                            (p_f::POINTS, v) => p.points.push(read_point2(v.as_bytes()?)?),
                            (p_f::OUTLINE_COLOR, v) => {
                                p.outline_color = Color::decode(v.as_bytes()?)?
                            }
                            (p_f::FILL_COLOR, v) => p.fill_color = Color::decode(v.as_bytes()?)?,
                            (p_f::THICKNESS, v) => p.thickness = v.as_f64()?,
                            _ => {}
                        }
                    }
                    out.points.push(p);
                }
                image_annotations::TEXTS => {
                    let mut t = TextAnnotation::default();
                    for fv in FieldIter::new(v.as_bytes()?) {
                        match fv? {
                            (t_f::TIMESTAMP, v) => t.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (t_f::POSITION, v) => t.position = read_point2(v.as_bytes()?)?,
                            (t_f::TEXT, v) => t.text = v.as_string()?,
                            (t_f::FONT_SIZE, v) => t.font_size = v.as_f64()?,
                            (t_f::TEXT_COLOR, v) => t.text_color = Color::decode(v.as_bytes()?)?,
                            (t_f::BACKGROUND_COLOR, v) => {
                                t.background_color = Color::decode(v.as_bytes()?)?
                            }
                            _ => {}
                        }
                    }
                    out.texts.push(t);
                }
                _ => {}
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_image_round_trip_and_field_numbers() {
        let m = RawImage {
            stamp_ns: 1_500_000_000,
            frame_id: "head".into(),
            width: 2,
            height: 1,
            encoding: "mono8".into(),
            step: 2,
            data: &[1, 2],
        };
        let b = m.encode();
        assert_eq!(RawImage::decode(&b).unwrap(), m);
        // Timestamp first: key (1 << 3) | 2 = 0x0a, then { seconds = 1 (08 01), nanos = 5e8 }.
        assert_eq!(b[0], 0x0a);
        assert_eq!(&b[2..4], &[0x08, 0x01]);
        // width: key (2 << 3) | 5 = 0x15 followed by 4 little-endian bytes.
        let i = b.iter().position(|&x| x == 0x15).unwrap();
        assert_eq!(&b[i + 1..i + 5], &2u32.to_le_bytes());
    }

    #[test]
    fn annotations_round_trip() {
        let a = ImageAnnotations {
            circles: vec![CircleAnnotation {
                stamp_ns: 7,
                position: [1.5, 2.5],
                diameter: 4.0,
                thickness: 1.0,
                fill_color: Color::rgb8(0, 0, 0),
                outline_color: Color::rgb8(255, 0, 0),
            }],
            points: vec![PointsAnnotation {
                stamp_ns: 7,
                kind: PointsType::LineList,
                points: vec![[0.0, 0.0], [10.25, -3.0]],
                outline_color: Color::rgb8(0, 255, 0),
                fill_color: Color::default(),
                thickness: 2.0,
            }],
            texts: vec![TextAnnotation {
                stamp_ns: 7,
                position: [5.0, 6.0],
                text: "e = 1.2 px".into(),
                font_size: 12.0,
                text_color: Color::rgb8(255, 255, 255),
                background_color: Color::default(),
            }],
        };
        assert_eq!(ImageAnnotations::decode(&a.encode()).unwrap(), a);
    }

    #[test]
    fn calibration_reads_packed_and_unpacked_doubles() {
        let c = CameraCalibration {
            stamp_ns: 0,
            frame_id: "cam".into(),
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![1.0, 0.0, 2.0, 0.0, 1.0, 3.0, 0.0, 0.0, 1.0],
            r: vec![],
            p: vec![],
        };
        assert_eq!(CameraCalibration::decode(&c.encode()).unwrap(), c);
        // Unpacked: each double its own field 6 (key 0x31).
        let mut w = MessageWriter::new();
        w.double(6, 1.0).double(6, 2.0);
        assert_eq!(
            CameraCalibration::decode(&w.finish()).unwrap().k,
            vec![1.0, 2.0]
        );
    }

    #[test]
    fn every_schema_has_a_descriptor_set() {
        for n in [
            RAW_IMAGE,
            COMPRESSED_IMAGE,
            CAMERA_CALIBRATION,
            IMAGE_ANNOTATIONS,
        ] {
            let d = schema_data(n).unwrap();
            // Each element of the set is a FileDescriptorProto in field 1.
            let files: Vec<_> = FieldIter::new(&d).collect::<Result<_, _>>().unwrap();
            assert!(files.len() >= 2 && files.iter().all(|(k, _)| *k == 1));
        }
        assert!(schema_data("foxglove.Nope").is_none());
    }
}
