//! A small protobuf wire-format codec: base-128 varints, the four wire types we meet (varint,
//! 64-bit, length-delimited, 32-bit), and a builder of the `FileDescriptorSet` that an MCAP
//! channel with schema encoding `protobuf` carries as its schema data.
//!
//! Decoding never allocates from a declared length: a length-delimited field is a slice of the
//! message, checked against the bytes that remain.

use super::cdr::Problem;

/// Wire type of a field (the low 3 bits of its key).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireType {
    /// 0: int32, int64, uint32, bool, enum.
    Varint,
    /// 1: fixed64, double.
    I64,
    /// 2: string, bytes, embedded messages, packed repeated fields.
    Len,
    /// 5: fixed32, float.
    I32,
}

/// One decoded field: its number and its raw value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldValue<'a> {
    /// A varint.
    Varint(u64),
    /// 8 little-endian bytes.
    I64(u64),
    /// A length-delimited payload.
    Len(&'a [u8]),
    /// 4 little-endian bytes.
    I32(u32),
}

impl<'a> FieldValue<'a> {
    /// The value as a double (wire type I64).
    pub fn as_f64(&self) -> Result<f64, Problem> {
        match self {
            FieldValue::I64(b) => Ok(f64::from_bits(*b)),
            other => Err(format!("expected a double, found {other:?}")),
        }
    }
    /// The value as a fixed32 or a varint that fits in 32 bits.
    pub fn as_u32(&self) -> Result<u32, Problem> {
        match self {
            FieldValue::I32(v) => Ok(*v),
            FieldValue::Varint(v) => u32::try_from(*v).map_err(|_| format!("{v} overflows u32")),
            other => Err(format!("expected a 32-bit integer, found {other:?}")),
        }
    }
    /// The value as a varint (int64 as two's complement).
    pub fn as_varint(&self) -> Result<u64, Problem> {
        match self {
            FieldValue::Varint(v) => Ok(*v),
            other => Err(format!("expected a varint, found {other:?}")),
        }
    }
    /// The value as a length-delimited payload.
    pub fn as_bytes(&self) -> Result<&'a [u8], Problem> {
        match self {
            FieldValue::Len(b) => Ok(b),
            other => Err(format!(
                "expected a length-delimited field, found {other:?}"
            )),
        }
    }
    /// The value as a UTF-8 string.
    pub fn as_string(&self) -> Result<String, Problem> {
        String::from_utf8(self.as_bytes()?.to_vec()).map_err(|_| "string is not UTF-8".into())
    }
}

/// Reads a base-128 varint at `*pos`, advancing it.
pub fn read_varint(buf: &[u8], pos: &mut usize) -> Result<u64, Problem> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let Some(&b) = buf.get(*pos) else {
            return Err(format!(
                "varint runs past the end of the message at byte {pos}"
            ));
        };
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(format!("varint longer than 10 bytes ending at byte {pos}"))
}

/// Appends a base-128 varint.
pub fn write_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Iterates the fields of one message.
pub struct FieldIter<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> FieldIter<'a> {
    /// The fields of `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }
}

impl<'a> Iterator for FieldIter<'a> {
    type Item = Result<(u32, FieldValue<'a>), Problem>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.pos >= self.buf.len() {
            return None;
        }
        let r = (|| {
            let key = read_varint(self.buf, &mut self.pos)?;
            let number =
                u32::try_from(key >> 3).map_err(|_| format!("field number {key} too large"))?;
            let rest = self.buf.len() - self.pos;
            let value = match key & 7 {
                0 => FieldValue::Varint(read_varint(self.buf, &mut self.pos)?),
                1 => {
                    if rest < 8 {
                        return Err(format!("field {number}: 8 bytes needed, {rest} remain"));
                    }
                    let mut a = [0u8; 8];
                    a.copy_from_slice(&self.buf[self.pos..self.pos + 8]);
                    self.pos += 8;
                    FieldValue::I64(u64::from_le_bytes(a))
                }
                2 => {
                    let n = read_varint(self.buf, &mut self.pos)?;
                    let rest = self.buf.len() - self.pos;
                    if n > rest as u64 {
                        return Err(format!(
                            "field {number} declares {n} bytes but only {rest} remain"
                        ));
                    }
                    let s = &self.buf[self.pos..self.pos + n as usize];
                    self.pos += n as usize;
                    FieldValue::Len(s)
                }
                5 => {
                    if rest < 4 {
                        return Err(format!("field {number}: 4 bytes needed, {rest} remain"));
                    }
                    let mut a = [0u8; 4];
                    a.copy_from_slice(&self.buf[self.pos..self.pos + 4]);
                    self.pos += 4;
                    FieldValue::I32(u32::from_le_bytes(a))
                }
                w => return Err(format!("field {number}: unsupported wire type {w}")),
            };
            Ok((number, value))
        })();
        if r.is_err() {
            // Stop after the first error.
            self.pos = self.buf.len();
        }
        Some(r)
    }
}

/// Decodes a `repeated double` field, packed (one length-delimited run) or not (one I64 each).
pub fn push_doubles(out: &mut Vec<f64>, v: &FieldValue<'_>) -> Result<(), Problem> {
    match v {
        FieldValue::Len(b) => {
            if b.len() % 8 != 0 {
                return Err(format!("packed doubles of {} bytes", b.len()));
            }
            out.extend(b.chunks_exact(8).map(|c| {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                f64::from_le_bytes(a)
            }));
            Ok(())
        }
        other => {
            out.push(other.as_f64()?);
            Ok(())
        }
    }
}

/// Builds one protobuf message.
#[derive(Debug, Clone, Default)]
pub struct MessageWriter {
    buf: Vec<u8>,
}

impl MessageWriter {
    /// An empty message.
    pub fn new() -> Self {
        Self::default()
    }
    fn key(&mut self, number: u32, wire: WireType) {
        let w = match wire {
            WireType::Varint => 0,
            WireType::I64 => 1,
            WireType::Len => 2,
            WireType::I32 => 5,
        };
        write_varint(&mut self.buf, (u64::from(number) << 3) | w);
    }
    /// A varint field (int32/int64/uint32/enum/bool); proto3 skips zero, so do we.
    pub fn varint(&mut self, number: u32, v: u64) -> &mut Self {
        if v != 0 {
            self.key(number, WireType::Varint);
            write_varint(&mut self.buf, v);
        }
        self
    }
    /// A varint field written even when zero (proto2 required/optional fields of descriptors).
    pub fn varint_always(&mut self, number: u32, v: u64) -> &mut Self {
        self.key(number, WireType::Varint);
        write_varint(&mut self.buf, v);
        self
    }
    /// A double field (skipped when +0.0).
    pub fn double(&mut self, number: u32, v: f64) -> &mut Self {
        if v.to_bits() != 0 {
            self.key(number, WireType::I64);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        self
    }
    /// A fixed32 field (skipped when zero).
    pub fn fixed32(&mut self, number: u32, v: u32) -> &mut Self {
        if v != 0 {
            self.key(number, WireType::I32);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        self
    }
    /// A bytes / string / embedded-message field (empty strings and bytes are skipped).
    pub fn bytes(&mut self, number: u32, b: &[u8]) -> &mut Self {
        if !b.is_empty() {
            self.len_always(number, b);
        }
        self
    }
    /// A length-delimited field written even when empty (embedded messages, repeated elements).
    pub fn len_always(&mut self, number: u32, b: &[u8]) -> &mut Self {
        self.key(number, WireType::Len);
        write_varint(&mut self.buf, b.len() as u64);
        self.buf.extend_from_slice(b);
        self
    }
    /// A string field.
    pub fn string(&mut self, number: u32, s: &str) -> &mut Self {
        self.bytes(number, s.as_bytes())
    }
    /// A packed `repeated double` field.
    pub fn packed_doubles(&mut self, number: u32, v: &[f64]) -> &mut Self {
        if !v.is_empty() {
            self.key(number, WireType::Len);
            write_varint(&mut self.buf, 8 * v.len() as u64);
            for x in v {
                self.buf.extend_from_slice(&x.to_le_bytes());
            }
        }
        self
    }
    /// An embedded message.
    pub fn message(&mut self, number: u32, m: &MessageWriter) -> &mut Self {
        self.len_always(number, &m.buf)
    }
    /// The encoded message.
    pub fn finish(&self) -> Vec<u8> {
        self.buf.clone()
    }
    /// Encoded bytes so far.
    pub fn as_slice(&self) -> &[u8] {
        &self.buf
    }
}

/// Field types of a descriptor (`FieldDescriptorProto.Type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// TYPE_DOUBLE = 1
    Double,
    /// TYPE_INT64 = 3
    Int64,
    /// TYPE_INT32 = 5
    Int32,
    /// TYPE_FIXED32 = 7
    Fixed32,
    /// TYPE_STRING = 9
    String,
    /// TYPE_MESSAGE = 11, with the full type name (".foxglove.Point2").
    Message(&'static str),
    /// TYPE_BYTES = 12
    Bytes,
    /// TYPE_ENUM = 14, with the full type name.
    Enum(&'static str),
}

/// One field of a message descriptor.
#[derive(Debug, Clone, Copy)]
pub struct FieldSpec {
    /// Field name.
    pub name: &'static str,
    /// Field number.
    pub number: u32,
    /// Type.
    pub ty: FieldType,
    /// `repeated`.
    pub repeated: bool,
}

/// Shorthand for a singular field.
pub const fn field(name: &'static str, number: u32, ty: FieldType) -> FieldSpec {
    FieldSpec {
        name,
        number,
        ty,
        repeated: false,
    }
}

/// Shorthand for a repeated field.
pub const fn repeated(name: &'static str, number: u32, ty: FieldType) -> FieldSpec {
    FieldSpec {
        name,
        number,
        ty,
        repeated: true,
    }
}

/// Declares the fields of one protobuf message once: a module with a `u32` const per field number
/// (usable as a `match` pattern by a decoder and as the number an encoder writes) and `FIELDS`,
/// the field list of the message descriptor in declaration order.
///
/// ```ignore
/// proto_fields! {
///     /// `google.protobuf.Timestamp`.
///     timestamp {
///         SECONDS = field("seconds", 1, Int64),
///         NANOS = field("nanos", 2, Int32),
///     }
/// }
/// ```
macro_rules! proto_fields {
    ($(#[$doc:meta])* $module:ident {
        $($(#[$fdoc:meta])* $konst:ident = $kind:ident($name:literal, $number:literal, $ty:expr)),+ $(,)?
    }) => {
        $(#[$doc])*
        #[allow(dead_code)]
        pub mod $module {
            #[allow(unused_imports)]
            use super::*;
            #[allow(unused_imports)]
            use $crate::mcap::protobuf::{field, repeated, FieldSpec, FieldType::*};
            $($(#[$fdoc])* #[doc = concat!("Field `", $name, "`.")] pub const $konst: u32 = $number;)+
            /// The message's fields, as its descriptor lists them.
            pub const FIELDS: &[FieldSpec] = &[$($kind($name, $number, $ty)),+];
        }
    };
}
pub(crate) use proto_fields;

proto_fields! {
    /// Fields of `google.protobuf.Timestamp`.
    timestamp_fields {
        SECONDS = field("seconds", 1, Int64),
        NANOS = field("nanos", 2, Int32),
    }
}

/// One message type of a `.proto` file.
#[derive(Debug, Clone)]
pub struct MessageSpec {
    /// Short name (`RawImage`).
    pub name: &'static str,
    /// Its fields.
    pub fields: Vec<FieldSpec>,
    /// Nested enums: (name, [(value name, number)]).
    pub enums: Vec<(&'static str, Vec<(&'static str, i32)>)>,
}

/// One `.proto` file.
#[derive(Debug, Clone)]
pub struct FileSpec {
    /// File name (`foxglove/RawImage.proto`).
    pub name: &'static str,
    /// Package (`foxglove`).
    pub package: &'static str,
    /// Imported files.
    pub dependencies: Vec<&'static str>,
    /// Messages defined in the file.
    pub messages: Vec<MessageSpec>,
}

impl FileSpec {
    /// `FileDescriptorProto` bytes (proto3 syntax).
    pub fn encode(&self) -> Vec<u8> {
        let mut f = MessageWriter::new();
        f.string(1, self.name).string(2, self.package);
        for d in &self.dependencies {
            f.len_always(3, d.as_bytes());
        }
        for m in &self.messages {
            let mut dm = MessageWriter::new();
            dm.string(1, m.name);
            for fs in &m.fields {
                let (ty, type_name) = match fs.ty {
                    FieldType::Double => (1, None),
                    FieldType::Int64 => (3, None),
                    FieldType::Int32 => (5, None),
                    FieldType::Fixed32 => (7, None),
                    FieldType::String => (9, None),
                    FieldType::Message(n) => (11, Some(n)),
                    FieldType::Bytes => (12, None),
                    FieldType::Enum(n) => (14, Some(n)),
                };
                let mut fd = MessageWriter::new();
                fd.string(1, fs.name)
                    .varint_always(3, u64::from(fs.number))
                    .varint_always(4, if fs.repeated { 3 } else { 1 })
                    .varint_always(5, ty);
                if let Some(n) = type_name {
                    fd.string(6, n);
                }
                fd.string(10, fs.name);
                dm.message(2, &fd);
            }
            for (name, values) in &m.enums {
                let mut e = MessageWriter::new();
                e.string(1, name);
                for (vn, num) in values {
                    let mut v = MessageWriter::new();
                    v.string(1, vn).varint_always(2, *num as i64 as u64);
                    e.message(2, &v);
                }
                dm.message(4, &e);
            }
            f.message(4, &dm);
        }
        f.string(12, "proto3");
        f.finish()
    }
}

/// `FileDescriptorSet` bytes of the given files (dependencies first).
pub fn file_descriptor_set(files: &[FileSpec]) -> Vec<u8> {
    let mut set = MessageWriter::new();
    for f in files {
        set.len_always(1, &f.encode());
    }
    set.finish()
}

/// `google/protobuf/timestamp.proto`.
pub fn timestamp_file() -> FileSpec {
    FileSpec {
        name: "google/protobuf/timestamp.proto",
        package: "google.protobuf",
        dependencies: vec![],
        messages: vec![MessageSpec {
            name: "Timestamp",
            fields: timestamp_fields::FIELDS.to_vec(),
            enums: vec![],
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn varint_round_trip(v in any::<u64>()) {
            let mut b = Vec::new();
            write_varint(&mut b, v);
            // Length: ceil(bits / 7), at least 1.
            let bits = 64 - v.leading_zeros() as usize;
            prop_assert_eq!(b.len(), bits.div_ceil(7).max(1));
            let mut pos = 0;
            prop_assert_eq!(read_varint(&b, &mut pos).unwrap(), v);
            prop_assert_eq!(pos, b.len());
        }
    }

    #[test]
    fn known_encodings() {
        // The protobuf documentation's examples: 150 -> 96 01, field 1 = 150 -> 08 96 01.
        let mut b = Vec::new();
        write_varint(&mut b, 150);
        assert_eq!(b, [0x96, 0x01]);
        let mut m = MessageWriter::new();
        m.varint(1, 150);
        assert_eq!(m.finish(), [0x08, 0x96, 0x01]);
        // Field 2 = "testing" -> 12 07 74 65 73 74 69 6e 67.
        let mut m = MessageWriter::new();
        m.string(2, "testing");
        assert_eq!(m.finish(), b"\x12\x07testing");
    }

    #[test]
    fn fields_decode_and_truncation_is_an_error() {
        let mut m = MessageWriter::new();
        m.double(1, 2.5)
            .fixed32(2, 640)
            .string(3, "mono8")
            .varint(4, 7);
        let b = m.finish();
        let f: Vec<_> = FieldIter::new(&b).collect::<Result<_, _>>().unwrap();
        assert_eq!(f[0], (1, FieldValue::I64(2.5f64.to_bits())));
        assert_eq!(f[1], (2, FieldValue::I32(640)));
        assert_eq!(f[2], (3, FieldValue::Len(b"mono8")));
        assert_eq!(f[3], (4, FieldValue::Varint(7)));
        for cut in 1..b.len() {
            let r: Result<Vec<_>, _> = FieldIter::new(&b[..cut]).collect();
            // Either an error or fewer fields, never a panic or a wrong value.
            if let Ok(v) = r {
                assert!(v.len() < 4);
            }
        }
        // A length of 2^62 in a 5-byte message.
        let bad = [0x1a, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x40];
        assert!(FieldIter::new(&bad).next().unwrap().is_err());
    }
}
