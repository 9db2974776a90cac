//! Foxglove schemas in protobuf: `foxglove.RawImage`, `foxglove.CompressedImage`,
//! `foxglove.CameraCalibration` (read and written) and `foxglove.ImageAnnotations` (points, lines,
//! text and circles over an image), with the `FileDescriptorSet`s that an MCAP schema record
//! carries for them. Field numbers are those of the published Foxglove `.proto` files.

use super::cdr::Problem;
use super::protobuf::{
    field, file_descriptor_set, push_doubles, repeated, timestamp_file, FieldIter, FieldSpec,
    FieldType, FileSpec, MessageSpec, MessageWriter,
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

/// The `FileDescriptorSet` of one of the four schemas above.
pub fn schema_data(name: &str) -> Option<Vec<u8>> {
    use FieldType::*;
    let ts = "google/protobuf/timestamp.proto";
    let files = match name {
        RAW_IMAGE => vec![
            timestamp_file(),
            file(
                "foxglove/RawImage.proto",
                vec![ts],
                msg(
                    "RawImage",
                    vec![
                        field("timestamp", 1, TS),
                        field("frame_id", 7, String),
                        field("width", 2, Fixed32),
                        field("height", 3, Fixed32),
                        field("encoding", 4, String),
                        field("step", 5, Fixed32),
                        field("data", 6, Bytes),
                    ],
                ),
            ),
        ],
        COMPRESSED_IMAGE => vec![
            timestamp_file(),
            file(
                "foxglove/CompressedImage.proto",
                vec![ts],
                msg(
                    "CompressedImage",
                    vec![
                        field("timestamp", 1, TS),
                        field("frame_id", 4, String),
                        field("data", 2, Bytes),
                        field("format", 3, String),
                    ],
                ),
            ),
        ],
        CAMERA_CALIBRATION => vec![
            timestamp_file(),
            file(
                "foxglove/CameraCalibration.proto",
                vec![ts],
                msg(
                    "CameraCalibration",
                    vec![
                        field("timestamp", 1, TS),
                        field("frame_id", 9, String),
                        field("width", 2, Fixed32),
                        field("height", 3, Fixed32),
                        field("distortion_model", 4, String),
                        repeated("D", 5, Double),
                        repeated("K", 6, Double),
                        repeated("R", 7, Double),
                        repeated("P", 8, Double),
                    ],
                ),
            ),
        ],
        IMAGE_ANNOTATIONS => {
            let p2 = Message(".foxglove.Point2");
            let color = Message(".foxglove.Color");
            vec![
                timestamp_file(),
                file(
                    "foxglove/Point2.proto",
                    vec![],
                    msg("Point2", vec![field("x", 1, Double), field("y", 2, Double)]),
                ),
                file(
                    "foxglove/Color.proto",
                    vec![],
                    msg(
                        "Color",
                        vec![
                            field("r", 1, Double),
                            field("g", 2, Double),
                            field("b", 3, Double),
                            field("a", 4, Double),
                        ],
                    ),
                ),
                file(
                    "foxglove/CircleAnnotation.proto",
                    vec!["foxglove/Color.proto", "foxglove/Point2.proto", ts],
                    msg(
                        "CircleAnnotation",
                        vec![
                            field("timestamp", 1, TS),
                            field("position", 2, p2),
                            field("diameter", 3, Double),
                            field("thickness", 4, Double),
                            field("fill_color", 5, color),
                            field("outline_color", 6, color),
                        ],
                    ),
                ),
                file(
                    "foxglove/PointsAnnotation.proto",
                    vec!["foxglove/Color.proto", "foxglove/Point2.proto", ts],
                    MessageSpec {
                        name: "PointsAnnotation",
                        fields: vec![
                            field("timestamp", 1, TS),
                            field("type", 2, Enum(".foxglove.PointsAnnotation.Type")),
                            repeated("points", 3, p2),
                            field("outline_color", 4, color),
                            repeated("outline_colors", 5, color),
                            field("fill_color", 6, color),
                            field("thickness", 7, Double),
                        ],
                        enums: vec![(
                            "Type",
                            vec![
                                ("UNKNOWN", 0),
                                ("POINTS", 1),
                                ("LINE_LOOP", 2),
                                ("LINE_STRIP", 3),
                                ("LINE_LIST", 4),
                            ],
                        )],
                    },
                ),
                file(
                    "foxglove/TextAnnotation.proto",
                    vec!["foxglove/Color.proto", "foxglove/Point2.proto", ts],
                    msg(
                        "TextAnnotation",
                        vec![
                            field("timestamp", 1, TS),
                            field("position", 2, p2),
                            field("text", 3, String),
                            field("font_size", 4, Double),
                            field("text_color", 5, color),
                            field("background_color", 6, color),
                        ],
                    ),
                ),
                file(
                    "foxglove/ImageAnnotations.proto",
                    vec![
                        "foxglove/CircleAnnotation.proto",
                        "foxglove/PointsAnnotation.proto",
                        "foxglove/TextAnnotation.proto",
                    ],
                    msg(
                        "ImageAnnotations",
                        vec![
                            repeated("circles", 1, Message(".foxglove.CircleAnnotation")),
                            repeated("points", 2, Message(".foxglove.PointsAnnotation")),
                            repeated("texts", 3, Message(".foxglove.TextAnnotation")),
                        ],
                    ),
                ),
            ]
        }
        _ => return None,
    };
    Some(file_descriptor_set(&files))
}

fn timestamp(stamp_ns: u64) -> MessageWriter {
    let mut t = MessageWriter::new();
    t.varint(1, stamp_ns / 1_000_000_000)
        .varint(2, stamp_ns % 1_000_000_000);
    t
}

fn read_timestamp(b: &[u8]) -> Result<u64, Problem> {
    let (mut s, mut n) = (0i64, 0i64);
    for f in FieldIter::new(b) {
        match f? {
            (1, v) => s = v.as_varint()? as i64,
            (2, v) => n = v.as_varint()? as i64 as i32 as i64,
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
        let mut m = Self::default();
        for f in FieldIter::new(buf) {
            match f? {
                (1, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (7, v) => m.frame_id = v.as_string()?,
                (2, v) => m.width = v.as_u32()?,
                (3, v) => m.height = v.as_u32()?,
                (4, v) => m.encoding = v.as_string()?,
                (5, v) => m.step = v.as_u32()?,
                (6, v) => m.data = v.as_bytes()?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = MessageWriter::new();
        w.message(1, &timestamp(self.stamp_ns))
            .string(7, &self.frame_id)
            .fixed32(2, self.width)
            .fixed32(3, self.height)
            .string(4, &self.encoding)
            .fixed32(5, self.step)
            .bytes(6, self.data);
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
        let mut m = Self::default();
        for f in FieldIter::new(buf) {
            match f? {
                (1, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (4, v) => m.frame_id = v.as_string()?,
                (2, v) => m.data = v.as_bytes()?,
                (3, v) => m.format = v.as_string()?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = MessageWriter::new();
        w.message(1, &timestamp(self.stamp_ns))
            .string(4, &self.frame_id)
            .bytes(2, self.data)
            .string(3, &self.format);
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
        let mut m = Self::default();
        for f in FieldIter::new(buf) {
            match f? {
                (1, v) => m.stamp_ns = read_timestamp(v.as_bytes()?)?,
                (9, v) => m.frame_id = v.as_string()?,
                (2, v) => m.width = v.as_u32()?,
                (3, v) => m.height = v.as_u32()?,
                (4, v) => m.distortion_model = v.as_string()?,
                (5, v) => push_doubles(&mut m.d, &v)?,
                (6, v) => push_doubles(&mut m.k, &v)?,
                (7, v) => push_doubles(&mut m.r, &v)?,
                (8, v) => push_doubles(&mut m.p, &v)?,
                _ => {}
            }
        }
        Ok(m)
    }
    /// Encode.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = MessageWriter::new();
        w.message(1, &timestamp(self.stamp_ns))
            .string(9, &self.frame_id)
            .fixed32(2, self.width)
            .fixed32(3, self.height)
            .string(4, &self.distortion_model)
            .packed_doubles(5, &self.d)
            .packed_doubles(6, &self.k)
            .packed_doubles(7, &self.r)
            .packed_doubles(8, &self.p);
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
        let mut w = MessageWriter::new();
        w.double(1, self.r)
            .double(2, self.g)
            .double(3, self.b)
            .double(4, self.a);
        w
    }
    fn decode(b: &[u8]) -> Result<Self, Problem> {
        let mut c = Self::default();
        for f in FieldIter::new(b) {
            match f? {
                (1, v) => c.r = v.as_f64()?,
                (2, v) => c.g = v.as_f64()?,
                (3, v) => c.b = v.as_f64()?,
                (4, v) => c.a = v.as_f64()?,
                _ => {}
            }
        }
        Ok(c)
    }
}

fn point2(p: [f64; 2]) -> MessageWriter {
    let mut w = MessageWriter::new();
    w.double(1, p[0]).double(2, p[1]);
    w
}

fn read_point2(b: &[u8]) -> Result<[f64; 2], Problem> {
    let mut p = [0.0; 2];
    for f in FieldIter::new(b) {
        match f? {
            (1, v) => p[0] = v.as_f64()?,
            (2, v) => p[1] = v.as_f64()?,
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
    fn number(self) -> u64 {
        match self {
            PointsType::Unknown => 0,
            PointsType::Points => 1,
            PointsType::LineLoop => 2,
            PointsType::LineStrip => 3,
            PointsType::LineList => 4,
        }
    }
    fn from_number(n: u64) -> Self {
        match n {
            1 => PointsType::Points,
            2 => PointsType::LineLoop,
            3 => PointsType::LineStrip,
            4 => PointsType::LineList,
            _ => PointsType::Unknown,
        }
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
        let mut w = MessageWriter::new();
        for c in &self.circles {
            let mut m = MessageWriter::new();
            m.message(1, &timestamp(c.stamp_ns))
                .message(2, &point2(c.position))
                .double(3, c.diameter)
                .double(4, c.thickness)
                .message(5, &c.fill_color.encode())
                .message(6, &c.outline_color.encode());
            w.message(1, &m);
        }
        for p in &self.points {
            let mut m = MessageWriter::new();
            m.message(1, &timestamp(p.stamp_ns))
                .varint(2, p.kind.number());
            for q in &p.points {
                m.message(3, &point2(*q));
            }
            m.message(4, &p.outline_color.encode())
                .message(6, &p.fill_color.encode())
                .double(7, p.thickness);
            w.message(2, &m);
        }
        for t in &self.texts {
            let mut m = MessageWriter::new();
            m.message(1, &timestamp(t.stamp_ns))
                .message(2, &point2(t.position))
                .string(3, &t.text)
                .double(4, t.font_size)
                .message(5, &t.text_color.encode())
                .message(6, &t.background_color.encode());
            w.message(3, &m);
        }
        w.finish()
    }

    /// Decode.
    pub fn decode(buf: &[u8]) -> Result<Self, Problem> {
        let mut out = Self::default();
        for f in FieldIter::new(buf) {
            let (n, v) = f?;
            let b = match n {
                1..=3 => v.as_bytes()?,
                _ => continue,
            };
            match n {
                1 => {
                    let mut c = CircleAnnotation::default();
                    for f in FieldIter::new(b) {
                        match f? {
                            (1, v) => c.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (2, v) => c.position = read_point2(v.as_bytes()?)?,
                            (3, v) => c.diameter = v.as_f64()?,
                            (4, v) => c.thickness = v.as_f64()?,
                            (5, v) => c.fill_color = Color::decode(v.as_bytes()?)?,
                            (6, v) => c.outline_color = Color::decode(v.as_bytes()?)?,
                            _ => {}
                        }
                    }
                    out.circles.push(c);
                }
                2 => {
                    let mut p = PointsAnnotation::default();
                    for f in FieldIter::new(b) {
                        match f? {
                            (1, v) => p.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (2, v) => p.kind = PointsType::from_number(v.as_varint()?),
                            (3, v) => p.points.push(read_point2(v.as_bytes()?)?),
                            (4, v) => p.outline_color = Color::decode(v.as_bytes()?)?,
                            (6, v) => p.fill_color = Color::decode(v.as_bytes()?)?,
                            (7, v) => p.thickness = v.as_f64()?,
                            _ => {}
                        }
                    }
                    out.points.push(p);
                }
                _ => {
                    let mut t = TextAnnotation::default();
                    for f in FieldIter::new(b) {
                        match f? {
                            (1, v) => t.stamp_ns = read_timestamp(v.as_bytes()?)?,
                            (2, v) => t.position = read_point2(v.as_bytes()?)?,
                            (3, v) => t.text = v.as_string()?,
                            (4, v) => t.font_size = v.as_f64()?,
                            (5, v) => t.text_color = Color::decode(v.as_bytes()?)?,
                            (6, v) => t.background_color = Color::decode(v.as_bytes()?)?,
                            _ => {}
                        }
                    }
                    out.texts.push(t);
                }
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
