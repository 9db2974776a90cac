//! Reading MCAP files: memory-mapped, indexed through the summary's chunk indexes when the file
//! has a summary, streamed record by record otherwise (and whenever the summary is missing or
//! damaged).
//!
//! Robustness rules, checked on every record before anything is allocated:
//! - a record's declared length must fit in what remains of the file;
//! - a chunk's declared uncompressed size is at most [`max_uncompressed_chunk`] of its compressed
//!   size (which itself fits in the file), so a crafted small file cannot make the reader
//!   allocate gigabytes;
//! - every string length declared inside a record must fit in that record's body before the
//!   record is parsed ([`check_record_lengths`]): the `mcap` crate reserves a string's declared
//!   length up front, so a 4-byte length of 2^31 in a 100-byte file would otherwise allocate
//!   2 GiB (found by cargo-fuzz); a summary section with such a record is ignored (linear
//!   reading);
//! - a chunk whose CRC does not match is an error naming its offset;
//! - a damaged or truncated file yields every complete message before the damage, then one error
//!   that says at which byte it stopped and how many messages were read.

use super::cdr::Problem;
use crate::error::{DatasetsError, Result};
use ::mcap::records::{self, op, ChunkHeader, Record};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The 8 magic bytes at both ends of an MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The largest uncompressed size accepted for a chunk of `compressed` bytes: 64 MiB, or 1024
/// times the compressed size if larger (zstd and lz4 rarely exceed ~250:1 on camera frames),
/// capped at 4 GiB.
pub fn max_uncompressed_chunk(compressed: u64) -> u64 {
    (compressed.saturating_mul(1024)).clamp(64 << 20, 4 << 30)
}

/// A schema as recorded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaInfo {
    /// Schema id.
    pub id: u16,
    /// Schema name (`sensor_msgs/msg/Image`, `foxglove.RawImage`).
    pub name: String,
    /// Schema encoding (`ros2msg`, `protobuf`, `jsonschema`).
    pub encoding: String,
    /// Schema data (message definition text, FileDescriptorSet...).
    pub data: Vec<u8>,
}

/// A channel with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding (`cdr`, `protobuf`, `json`).
    pub message_encoding: String,
    /// The schema, `None` for schemaless channels.
    pub schema: Option<Arc<SchemaInfo>>,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// Schema name, or `""` without a schema.
    pub fn schema_name(&self) -> &str {
        self.schema.as_ref().map_or("", |s| s.name.as_str())
    }
}

/// One message with its channel.
#[derive(Debug, Clone)]
pub struct McapMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// Sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Serialized message.
    pub data: Vec<u8>,
}

/// One message borrowed from the reader's buffers (see [`Messages::next_ref`]): the payload is a
/// slice of the decompressed chunk or of the file, valid until the next call.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    /// Its channel.
    pub channel: &'a Arc<ChannelInfo>,
    /// Sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Serialized message.
    pub data: &'a [u8],
}

impl MessageRef<'_> {
    /// An owned copy.
    pub fn to_owned_message(&self) -> McapMessage {
        McapMessage {
            channel: self.channel.clone(),
            sequence: self.sequence,
            log_time: self.log_time,
            publish_time: self.publish_time,
            data: self.data.to_vec(),
        }
    }
}

/// Where a queued message's payload is: a byte range of the current decompressed chunk or of
/// the file.
#[derive(Debug, Clone, Copy)]
enum DataAt {
    Chunk(usize, usize),
    File(usize, usize),
}

/// A message waiting in the queue, its payload not yet copied.
#[derive(Debug, Clone)]
struct Pending {
    channel: Arc<ChannelInfo>,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    at: DataAt,
}

/// Byte offset of `inner` in `outer` (`inner` is a sub-slice of `outer`).
fn offset_in(outer: &[u8], inner: &[u8]) -> (usize, usize) {
    let start = (inner.as_ptr() as usize).saturating_sub(outer.as_ptr() as usize);
    (start, start + inner.len())
}

/// Counts and time range of one topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Number of messages.
    pub message_count: u64,
    /// Earliest log time, ns (0 when there are no messages).
    pub first_log_time_ns: u64,
    /// Latest log time, ns.
    pub last_log_time_ns: u64,
}

/// How the file was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadMode {
    /// Through the summary's chunk indexes.
    Indexed,
    /// Record by record from the start.
    Linear,
}

/// What `vservo info` shows.
#[derive(Debug, Clone, PartialEq)]
pub struct McapInfo {
    /// File size, bytes.
    pub file_bytes: u64,
    /// Profile from the header (`ros2`, ...).
    pub profile: String,
    /// How the topics were counted.
    pub mode: ReadMode,
    /// Topics, sorted by name.
    pub topics: Vec<TopicInfo>,
    /// Attachments: (name, media type, bytes).
    pub attachments: Vec<(String, String, u64)>,
    /// Metadata record names.
    pub metadata: Vec<String>,
    /// Chunks and their compressions.
    pub chunks: Vec<String>,
}

enum Bytes {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
    Empty,
}

/// An open MCAP file.
pub struct McapFile {
    path: PathBuf,
    bytes: Bytes,
    summary: Option<::mcap::Summary>,
}

impl McapFile {
    /// Map `path` and read its summary when it has a valid one.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = std::fs::File::open(&path).map_err(|e| DatasetsError::Mcap {
            path: path.clone(),
            problem: format!("cannot open: {e}"),
        })?;
        let len = file.metadata().map(|m| m.len()).unwrap_or(0);
        let bytes = if len == 0 {
            Bytes::Empty
        } else {
            // SAFETY: the map is read-only; a file truncated by another process while mapped
            // would fault, as with any mapped reader (mcap's own readers take the same risk).
            match unsafe { memmap2::Mmap::map(&file) } {
                Ok(m) => Bytes::Map(m),
                Err(e) => {
                    return Err(DatasetsError::Mcap {
                        path,
                        problem: format!("cannot map: {e}"),
                    })
                }
            }
        };
        let mut f = Self {
            path,
            bytes,
            summary: None,
        };
        f.check_magic()?;
        f.summary = read_summary(f.bytes());
        Ok(f)
    }

    /// An in-memory file (tests, fuzzing, benches); `name` stands for the path in errors.
    pub fn from_bytes(name: impl Into<PathBuf>, bytes: Vec<u8>) -> Result<Self> {
        let mut f = Self {
            path: name.into(),
            bytes: Bytes::Owned(bytes),
            summary: None,
        };
        f.check_magic()?;
        f.summary = read_summary(f.bytes());
        Ok(f)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The mapped bytes.
    pub fn bytes(&self) -> &[u8] {
        match &self.bytes {
            Bytes::Map(m) => m,
            Bytes::Owned(v) => v,
            Bytes::Empty => &[],
        }
    }

    fn err(&self, problem: impl Into<String>) -> DatasetsError {
        DatasetsError::Mcap {
            path: self.path.clone(),
            problem: problem.into(),
        }
    }

    fn check_magic(&self) -> Result<()> {
        let b = self.bytes();
        if b.len() < MAGIC.len() {
            return Err(self.err(format!(
                "file of {} bytes is too short to be MCAP (bad magic)",
                b.len()
            )));
        }
        if &b[..8] != MAGIC {
            return Err(self.err(format!(
                "bad magic: starts with {:02x?}, not the MCAP magic",
                &b[..8]
            )));
        }
        Ok(())
    }

    /// How messages are read: indexed when a summary with chunk indexes was found.
    pub fn mode(&self) -> ReadMode {
        match &self.summary {
            Some(s) if !s.chunk_indexes.is_empty() => ReadMode::Indexed,
            _ => ReadMode::Linear,
        }
    }

    /// Every message in file order.
    pub fn messages(&self) -> Messages<'_> {
        Messages::new(self, None)
    }

    /// The messages of the given topics, in file order (indexed reading skips the chunks that
    /// hold none of them).
    pub fn messages_on(&self, topics: &[&str]) -> Messages<'_> {
        Messages::new(self, Some(topics.iter().map(|t| t.to_string()).collect()))
    }

    /// Every channel: from the summary when indexed, otherwise by a linear scan of the schema and
    /// channel records (stopping at the first damage, which is reported).
    pub fn channels(&self) -> Result<Vec<Arc<ChannelInfo>>> {
        if let (ReadMode::Indexed, Some(s)) = (self.mode(), &self.summary) {
            let mut v: Vec<_> = s.channels.values().map(|c| convert_channel(c)).collect();
            v.sort_by_key(|c| c.id);
            return Ok(v.into_iter().map(Arc::new).collect());
        }
        let mut it = self.messages();
        it.channels_only = true;
        for m in it.by_ref() {
            m?;
        }
        let mut v: Vec<_> = it.channels.values().cloned().collect();
        v.sort_by_key(|c| c.id);
        Ok(v)
    }

    /// Topics with message counts and log-time ranges, plus attachments and metadata names.
    /// Indexed files are summarised from their message indexes without decompressing a chunk.
    pub fn info(&self) -> Result<McapInfo> {
        let b = self.bytes();
        let profile = header_profile(b).unwrap_or_default();
        let mut per: BTreeMap<String, TopicInfo> = BTreeMap::new();
        let add = |per: &mut BTreeMap<String, TopicInfo>, c: &ChannelInfo, t: u64| {
            let e = per.entry(c.topic.clone()).or_insert_with(|| TopicInfo {
                topic: c.topic.clone(),
                schema_name: c.schema_name().to_string(),
                schema_encoding: c
                    .schema
                    .as_ref()
                    .map(|s| s.encoding.clone())
                    .unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                message_count: 0,
                first_log_time_ns: u64::MAX,
                last_log_time_ns: 0,
            });
            e.message_count += 1;
            e.first_log_time_ns = e.first_log_time_ns.min(t);
            e.last_log_time_ns = e.last_log_time_ns.max(t);
        };
        let mut mode = self.mode();
        let mut chunks = Vec::new();
        let mut indexed_ok = false;
        if let (ReadMode::Indexed, Some(s)) = (mode, &self.summary) {
            indexed_ok = true;
            let mut tmp = BTreeMap::new();
            for ci in &s.chunk_indexes {
                chunks.push(if ci.compression.is_empty() {
                    "none".to_string()
                } else {
                    ci.compression.clone()
                });
                // mcap's reader adds these offsets unchecked: keep them inside the file.
                let inside = ci
                    .message_index_offsets
                    .values()
                    .all(|o| *o < (b.len() as u64).saturating_sub(15));
                if !inside {
                    indexed_ok = false;
                    break;
                }
                match s.read_message_indexes(b, ci) {
                    Ok(idx) => {
                        for (ch, entries) in idx {
                            let c = convert_channel(&ch);
                            for e in entries {
                                add(&mut tmp, &c, e.log_time);
                            }
                        }
                    }
                    Err(_) => {
                        indexed_ok = false;
                        break;
                    }
                }
            }
            if indexed_ok {
                per = tmp;
                // Channels without messages are listed too.
                for c in s.channels.values() {
                    let c = convert_channel(c);
                    per.entry(c.topic.clone()).or_insert_with(|| TopicInfo {
                        topic: c.topic.clone(),
                        schema_name: c.schema_name().to_string(),
                        schema_encoding: c
                            .schema
                            .as_ref()
                            .map(|s| s.encoding.clone())
                            .unwrap_or_default(),
                        message_encoding: c.message_encoding.clone(),
                        message_count: 0,
                        first_log_time_ns: 0,
                        last_log_time_ns: 0,
                    });
                }
            }
        }
        if !indexed_ok {
            mode = ReadMode::Linear;
            chunks.clear();
            let mut it = Messages::new_linear(self, None);
            for m in it.by_ref() {
                let m = m?;
                add(&mut per, &m.channel, m.log_time);
            }
            chunks = it.chunk_compressions.clone();
            for c in it.channels.values() {
                per.entry(c.topic.clone()).or_insert_with(|| TopicInfo {
                    topic: c.topic.clone(),
                    schema_name: c.schema_name().to_string(),
                    schema_encoding: c
                        .schema
                        .as_ref()
                        .map(|s| s.encoding.clone())
                        .unwrap_or_default(),
                    message_encoding: c.message_encoding.clone(),
                    message_count: 0,
                    first_log_time_ns: 0,
                    last_log_time_ns: 0,
                });
            }
        }
        let attachments = self
            .attachments()?
            .into_iter()
            .map(|a| (a.name, a.media_type, a.data.len() as u64))
            .collect();
        let metadata = self.metadata()?.into_iter().map(|(n, _)| n).collect();
        Ok(McapInfo {
            file_bytes: b.len() as u64,
            profile,
            mode,
            topics: per.into_values().collect(),
            attachments,
            metadata,
            chunks,
        })
    }

    /// Metadata records (name, key-values), in file order, read by a linear scan of the
    /// top-level records (they are small and few).
    pub fn metadata(&self) -> Result<Vec<(String, BTreeMap<String, String>)>> {
        let mut out = Vec::new();
        self.scan_top_level(|rec| {
            if let Record::Metadata(m) = rec {
                out.push((m.name, m.metadata));
            }
        })?;
        Ok(out)
    }

    /// Attachments, in file order (a damaged attachment record is an error naming its offset).
    pub fn attachments(&self) -> Result<Vec<Attachment>> {
        let b = self.bytes();
        let mut out = Vec::new();
        let mut pos = MAGIC.len();
        while let Ok(Some((opcode, body, next))) = frame_at(b, pos) {
            if opcode == op::FOOTER {
                break;
            }
            if opcode == op::ATTACHMENT {
                out.push(
                    parse_attachment(body)
                        .map_err(|p| self.err(format!("attachment record at byte {pos}: {p}")))?,
                );
            }
            pos = next;
        }
        Ok(out)
    }

    /// Visit every top-level record that is not a chunk or a message, up to the footer.
    /// Damage stops the scan: everything before it was visited; a truncated tail is not an error
    /// here (the message readers report it).
    fn scan_top_level(&self, mut f: impl FnMut(Record<'_>)) -> Result<()> {
        let b = self.bytes();
        let mut pos = MAGIC.len();
        while let Ok(Some((opcode, body, next))) = frame_at(b, pos) {
            if opcode == op::FOOTER {
                break;
            }
            if opcode == op::METADATA {
                let rec = parse_record(opcode, body)
                    .map_err(|e| self.err(format!("record at byte {pos}: {e}")))?;
                f(rec);
            }
            pos = next;
        }
        Ok(())
    }
}

/// An attachment record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Log time, ns.
    pub log_time: u64,
    /// Bytes.
    pub data: Vec<u8>,
}

/// An attachment record body: log_time u64, create_time u64, name and media_type (u32 length +
/// UTF-8), data (u64 length + bytes), crc u32 (of everything before it, 0 = not computed).
fn parse_attachment(body: &[u8]) -> std::result::Result<Attachment, Problem> {
    struct Cur<'a> {
        b: &'a [u8],
        at: usize,
    }
    impl<'a> Cur<'a> {
        fn take(&mut self, n: u64) -> std::result::Result<&'a [u8], Problem> {
            let rest = (self.b.len() - self.at) as u64;
            if n > rest {
                return Err(format!("a field declares {n} bytes, {rest} remain"));
            }
            let s = &self.b[self.at..self.at + n as usize];
            self.at += n as usize;
            Ok(s)
        }
        fn u64(&mut self) -> std::result::Result<u64, Problem> {
            let mut a = [0u8; 8];
            a.copy_from_slice(self.take(8)?);
            Ok(u64::from_le_bytes(a))
        }
        fn u32(&mut self) -> std::result::Result<u32, Problem> {
            let mut a = [0u8; 4];
            a.copy_from_slice(self.take(4)?);
            Ok(u32::from_le_bytes(a))
        }
        fn string(&mut self) -> std::result::Result<String, Problem> {
            let n = self.u32()?;
            let s = self.take(u64::from(n))?;
            String::from_utf8(s.to_vec()).map_err(|_| "a string is not UTF-8".to_string())
        }
    }
    let mut c = Cur { b: body, at: 0 };
    let log_time = c.u64()?;
    let _create_time = c.u64()?;
    let name = c.string()?;
    let media_type = c.string()?;
    let n = c.u64()?;
    let data = c.take(n)?.to_vec();
    let end = c.at;
    let crc = c.u32()?;
    if crc != 0 && crc != crc32fast::hash(&body[..end]) {
        return Err("bad CRC".into());
    }
    Ok(Attachment {
        name,
        media_type,
        log_time,
        data,
    })
}

fn convert_channel(c: &::mcap::Channel<'_>) -> ChannelInfo {
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        message_encoding: c.message_encoding.clone(),
        schema: c.schema.as_ref().map(|s| {
            Arc::new(SchemaInfo {
                id: s.id,
                name: s.name.clone(),
                encoding: s.encoding.clone(),
                data: s.data.to_vec(),
            })
        }),
        metadata: c.metadata.clone(),
    }
}

fn header_profile(b: &[u8]) -> Option<String> {
    match frame_at(b, MAGIC.len()) {
        Ok(Some((op::HEADER, body, _))) => match parse_record(op::HEADER, body) {
            Ok(Record::Header(h)) => Some(h.profile),
            _ => None,
        },
        _ => None,
    }
}

/// One framed record: opcode, body, offset of the next record.
type Framed<'a> = (u8, &'a [u8], usize);

/// The record framed at `pos`: (opcode, body, offset of the next record). `Ok(None)` at the end
/// of the buffer; an error when the frame does not fit.
fn frame_at(b: &[u8], pos: usize) -> std::result::Result<Option<Framed<'_>>, Problem> {
    if pos >= b.len() {
        return Ok(None);
    }
    let rest = b.len() - pos;
    if rest < 9 {
        return Err(format!(
            "truncated at byte {pos} of {}: {rest} bytes left, a record header needs 9",
            b.len()
        ));
    }
    let opcode = b[pos];
    let mut l = [0u8; 8];
    l.copy_from_slice(&b[pos + 1..pos + 9]);
    let len = u64::from_le_bytes(l);
    if len > (rest - 9) as u64 {
        return Err(format!(
            "truncated at byte {pos} of {}: {} record declares {len} bytes, {} remain",
            b.len(),
            opcode_name(opcode),
            rest - 9
        ));
    }
    let end = pos + 9 + len as usize;
    Ok(Some((opcode, &b[pos + 9..end], end)))
}

/// Walks the length-prefixed fields of a record body without allocating.
struct FieldWalk<'a> {
    body: &'a [u8],
    at: usize,
}

impl FieldWalk<'_> {
    fn skip(&mut self, n: usize, what: &str) -> std::result::Result<(), Problem> {
        if self.body.len() - self.at < n {
            return Err(format!(
                "{what} at byte {} of the record needs {n} bytes, {} remain",
                self.at,
                self.body.len() - self.at
            ));
        }
        self.at += n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> std::result::Result<u32, Problem> {
        let at = self.at;
        self.skip(4, what)?;
        let mut l = [0u8; 4];
        l.copy_from_slice(&self.body[at..at + 4]);
        Ok(u32::from_le_bytes(l))
    }

    /// A `u32`-length-prefixed string or byte array.
    fn prefixed(&mut self, what: &str) -> std::result::Result<(), Problem> {
        let at = self.at;
        let len = self.u32(what)? as u64;
        let rest = (self.body.len() - self.at) as u64;
        if len > rest {
            return Err(format!(
                "{what} at byte {at} of the record declares {len} bytes, {rest} remain"
            ));
        }
        self.at += len as usize;
        Ok(())
    }

    /// A map of strings to strings (`u32` byte length, then key/value strings).
    fn string_map(&mut self, what: &str) -> std::result::Result<(), Problem> {
        let at = self.at;
        let len = self.u32(what)? as usize;
        let rest = self.body.len() - self.at;
        if len > rest {
            return Err(format!(
                "{what} at byte {at} of the record declares {len} bytes, {rest} remain"
            ));
        }
        let end = self.at + len;
        let mut inner = FieldWalk {
            body: &self.body[..end],
            at: self.at,
        };
        while inner.at < end {
            inner.prefixed(what)?;
            inner.prefixed(what)?;
        }
        self.at = end;
        Ok(())
    }
}

/// Check that every string, byte array and string map declared inside a record body fits in
/// the body, before the `mcap` crate parses it (it reserves a string's declared length, up to
/// 4 GiB, before reading). Records without such fields pass.
pub fn check_record_lengths(opcode: u8, body: &[u8]) -> std::result::Result<(), Problem> {
    let mut w = FieldWalk { body, at: 0 };
    let n = opcode_name(opcode);
    match opcode {
        op::HEADER => {
            w.prefixed(&format!("{n} profile"))?;
            w.prefixed(&format!("{n} library"))?;
        }
        op::SCHEMA => {
            w.skip(2, &format!("{n} id"))?;
            w.prefixed(&format!("{n} name"))?;
            w.prefixed(&format!("{n} encoding"))?;
            w.prefixed(&format!("{n} data"))?;
        }
        op::CHANNEL => {
            w.skip(4, &format!("{n} ids"))?;
            w.prefixed(&format!("{n} topic"))?;
            w.prefixed(&format!("{n} message encoding"))?;
            w.string_map(&format!("{n} metadata"))?;
        }
        op::CHUNK => {
            w.skip(28, &format!("{n} header"))?;
            w.prefixed(&format!("{n} compression"))?;
        }
        op::CHUNK_INDEX => {
            w.skip(32, &format!("{n} offsets"))?;
            w.prefixed(&format!("{n} message index offsets"))?;
            w.skip(8, &format!("{n} message index length"))?;
            w.prefixed(&format!("{n} compression"))?;
        }
        op::ATTACHMENT => {
            w.skip(16, &format!("{n} times"))?;
            w.prefixed(&format!("{n} name"))?;
            w.prefixed(&format!("{n} media type"))?;
        }
        op::ATTACHMENT_INDEX => {
            w.skip(40, &format!("{n} offsets"))?;
            w.prefixed(&format!("{n} name"))?;
            w.prefixed(&format!("{n} media type"))?;
        }
        op::METADATA => {
            w.prefixed(&format!("{n} name"))?;
            w.string_map(&format!("{n} map"))?;
        }
        op::METADATA_INDEX => {
            w.skip(16, &format!("{n} offsets"))?;
            w.prefixed(&format!("{n} name"))?;
        }
        _ => {}
    }
    Ok(())
}

/// [`check_record_lengths`], then the `mcap` crate's record parser.
fn parse_record(opcode: u8, body: &[u8]) -> std::result::Result<Record<'_>, Problem> {
    check_record_lengths(opcode, body)?;
    ::mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// The summary of a file through the `mcap` crate, when the footer points to a summary section
/// whose records all frame within the file and pass [`check_record_lengths`]; `None` otherwise
/// (the file is then read linearly).
fn read_summary(b: &[u8]) -> Option<::mcap::Summary> {
    // Footer record: opcode, length 20, summary start, summary offset start, CRC; then magic.
    let footer_at = b.len().checked_sub(MAGIC.len() + 9 + 20)?;
    if footer_at < MAGIC.len() || b[footer_at] != op::FOOTER {
        return None;
    }
    let mut s = [0u8; 8];
    s.copy_from_slice(&b[footer_at + 9..footer_at + 17]);
    let start = u64::from_le_bytes(s);
    if start == 0 {
        return None;
    }
    let start = usize::try_from(start).ok()?;
    if start < MAGIC.len() || start > footer_at {
        return None;
    }
    let section = &b[..footer_at];
    let mut pos = start;
    while pos < footer_at {
        let (opcode, body, next) = frame_at(section, pos).ok()??;
        check_record_lengths(opcode, body).ok()?;
        pos = next;
    }
    ::mcap::Summary::read(b).ok().flatten()
}

fn opcode_name(opcode: u8) -> String {
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message index".into(),
        op::CHUNK_INDEX => "chunk index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata index".into(),
        op::SUMMARY_OFFSET => "summary offset".into(),
        op::DATA_END => "data end".into(),
        o => format!("opcode {o:#04x}"),
    }
}

enum Cursor {
    /// Top-level record offset.
    Linear(usize),
    /// Next chunk index (into the sorted chunk list).
    Indexed(usize),
}

/// An iterator of messages (see [`McapFile::messages`]); after an error it ends.
pub struct Messages<'f> {
    file: &'f McapFile,
    cursor: Cursor,
    chunks: Vec<records::ChunkIndex>,
    queue: VecDeque<Pending>,
    /// The message handed out by [`Messages::next_ref`].
    current: Option<Pending>,
    /// The records of the current chunk (reused from chunk to chunk: no allocation per chunk).
    chunk_buf: Vec<u8>,
    /// zstd context, reused.
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    /// The prefetch thread (indexed reading of compressed chunks), started on first use.
    worker: Option<PrefetchWorker>,
    /// The chunk index the prefetch thread is decompressing.
    in_flight: Option<usize>,
    schemas: HashMap<u16, Arc<SchemaInfo>>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    topics: Option<HashSet<String>>,
    wanted_ids: Option<HashSet<u16>>,
    yielded: u64,
    done: bool,
    channels_only: bool,
    chunk_compressions: Vec<String>,
}

impl<'f> Messages<'f> {
    fn new(file: &'f McapFile, topics: Option<HashSet<String>>) -> Self {
        match (file.mode(), &file.summary) {
            (ReadMode::Indexed, Some(s)) => {
                let mut chunks = s.chunk_indexes.clone();
                chunks.sort_by_key(|c| c.chunk_start_offset);
                let channels: HashMap<u16, Arc<ChannelInfo>> = s
                    .channels
                    .iter()
                    .map(|(id, c)| (*id, Arc::new(convert_channel(c))))
                    .collect();
                let wanted_ids = topics.as_ref().map(|t| {
                    channels
                        .values()
                        .filter(|c| t.contains(&c.topic))
                        .map(|c| c.id)
                        .collect()
                });
                Self {
                    cursor: Cursor::Indexed(0),
                    chunks,
                    channels,
                    wanted_ids,
                    ..Self::new_linear(file, topics)
                }
            }
            _ => Self::new_linear(file, topics),
        }
    }

    fn new_linear(file: &'f McapFile, topics: Option<HashSet<String>>) -> Self {
        Self {
            file,
            cursor: Cursor::Linear(MAGIC.len()),
            chunks: Vec::new(),
            queue: VecDeque::new(),
            current: None,
            chunk_buf: Vec::new(),
            zstd: None,
            worker: None,
            in_flight: None,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            topics,
            wanted_ids: None,
            yielded: 0,
            done: false,
            channels_only: false,
            chunk_compressions: Vec::new(),
        }
    }

    /// Messages yielded so far.
    pub fn yielded(&self) -> u64 {
        self.yielded
    }

    /// The channels seen so far.
    pub fn known_channels(&self) -> Vec<Arc<ChannelInfo>> {
        let mut v: Vec<_> = self.channels.values().cloned().collect();
        v.sort_by_key(|c| c.id);
        v
    }

    fn fail(&mut self, problem: String) -> DatasetsError {
        self.done = true;
        self.queue.clear();
        self.file.err(format!(
            "{problem} (stopped after {} complete messages)",
            self.yielded
        ))
    }

    fn wanted(&self, ch: &ChannelInfo) -> bool {
        self.topics.as_ref().is_none_or(|t| t.contains(&ch.topic))
    }

    fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        if header.id == 0 {
            return;
        }
        self.schemas.entry(header.id).or_insert_with(|| {
            Arc::new(SchemaInfo {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data: data.to_vec(),
            })
        });
    }

    fn add_channel(&mut self, c: records::Channel) -> std::result::Result<(), Problem> {
        if self.channels.contains_key(&c.id) {
            return Ok(());
        }
        let schema = if c.schema_id == 0 {
            None
        } else {
            Some(self.schemas.get(&c.schema_id).cloned().ok_or_else(|| {
                format!(
                    "channel {} (`{}`) refers to schema {} that was not defined before it",
                    c.id, c.topic, c.schema_id
                )
            })?)
        };
        self.channels.insert(
            c.id,
            Arc::new(ChannelInfo {
                id: c.id,
                topic: c.topic,
                message_encoding: c.message_encoding,
                schema,
                metadata: c.metadata,
            }),
        );
        Ok(())
    }

    fn message(
        &self,
        header: records::MessageHeader,
        at: DataAt,
    ) -> std::result::Result<Option<Pending>, Problem> {
        let Some(ch) = self.channels.get(&header.channel_id) else {
            return Err(format!(
                "message {} refers to channel {} that was not defined before it",
                header.sequence, header.channel_id
            ));
        };
        if !self.wanted(ch) || self.channels_only {
            return Ok(None);
        }
        Ok(Some(Pending {
            channel: ch.clone(),
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            at,
        }))
    }

    /// Decode one chunk into the queue (all or nothing).
    /// Index of the first chunk at or after `from` that may hold a wanted message.
    fn next_wanted_chunk(&self, from: usize) -> Option<usize> {
        (from..self.chunks.len()).find(|&k| {
            let ci = &self.chunks[k];
            self.wanted_ids.as_ref().is_none_or(|ids| {
                ci.message_index_offsets.is_empty()
                    || ci.message_index_offsets.keys().any(|id| ids.contains(id))
            })
        })
    }

    /// Start decompressing chunk `k` (indexed reading) on the prefetch thread, when it is a
    /// valid compressed chunk; anything wrong with it is left for [`Messages::read_chunk`] to
    /// report when it is reached.
    fn prefetch(&mut self, k: usize, out: Vec<u8>) {
        let b = self.file.bytes();
        let Some(ci) = self.chunks.get(k) else {
            return;
        };
        let pos = usize::try_from(ci.chunk_start_offset).unwrap_or(usize::MAX);
        let Ok(Some((op::CHUNK, body, _))) = frame_at(b, pos) else {
            return;
        };
        let Ok((header, data)) = parse_chunk(pos, body) else {
            return;
        };
        if header.compression.is_empty() || check_chunk_header(pos, &header).is_err() {
            return;
        }
        let worker = match &self.worker {
            Some(w) => w,
            None => {
                let Some(w) = PrefetchWorker::start() else {
                    return;
                };
                self.worker.insert(w)
            }
        };
        let job = PrefetchJob {
            pos,
            header,
            data: data.to_vec(),
            out,
        };
        if worker.jobs.send(job).is_ok() {
            self.in_flight = Some(k);
        }
    }

    fn read_chunk(
        &mut self,
        pos: usize,
        header: ChunkHeader,
        data: &[u8],
        index: Option<usize>,
    ) -> std::result::Result<(), Problem> {
        let compression = header.compression.clone();
        check_chunk_header(pos, &header)?;
        self.chunk_compressions.push(if compression.is_empty() {
            "none".into()
        } else {
            compression
        });
        // Uncompressed chunks are read in place; others are decompressed into `chunk_buf` (taken
        // out while the records are parsed, put back after).
        let in_place = header.compression.is_empty();
        let prefetched = match (self.in_flight.take(), &self.worker) {
            (Some(f), Some(w)) => {
                let r = w.done.recv().ok();
                // Always Some(f) == index (same chunk order); a result for another chunk is
                // dropped rather than used.
                r.filter(|_| index == Some(f))
            }
            _ => None,
        };
        let buf = match prefetched {
            Some(r) => r?,
            None => {
                let mut buf = std::mem::take(&mut self.chunk_buf);
                if in_place {
                    check_chunk_crc(pos, &header, data)?;
                } else {
                    decompress_chunk(pos, &header, data, &mut self.zstd, &mut buf)?;
                }
                buf
            }
        };
        // Decompress the next chunk on the prefetch thread while this one is parsed and decoded
        // (into the previous chunk's buffer).
        if let Some(k) = index {
            if let Some(next) = self.next_wanted_chunk(k + 1) {
                let spare = if self.chunk_buf.capacity() > 0 {
                    std::mem::take(&mut self.chunk_buf)
                } else {
                    Vec::new()
                };
                self.prefetch(next, spare);
            }
        }
        let file_bytes = self.file.bytes();
        let records: &[u8] = if in_place { data } else { &buf };
        let base = if in_place {
            offset_in(file_bytes, data).0
        } else {
            0
        };
        let mut parsed = Vec::new();
        let mut at = 0usize;
        while let Some((opcode, body, next)) =
            frame_at(records, at).map_err(|e| format!("inside the chunk at byte {pos}: {e}"))?
        {
            if matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                parsed.push(parse_record(opcode, body).map_err(|e| {
                    format!(
                        "chunk at byte {pos}: {} record at byte {at} of the chunk: {e}",
                        opcode_name(opcode)
                    )
                })?);
            }
            at = next;
        }
        let mut out = Vec::new();
        let mut result = Ok(());
        for r in parsed {
            match r {
                Record::Schema { header, data } => self.add_schema(header, &data),
                Record::Channel(c) => {
                    if let Err(e) = self.add_channel(c) {
                        result = Err(format!("chunk at byte {pos}: {e}"));
                        break;
                    }
                }
                Record::Message { header, data } => {
                    let std::borrow::Cow::Borrowed(data) = data else {
                        result = Err(format!("chunk at byte {pos}: message not parsed in place"));
                        break;
                    };
                    let (a, b) = offset_in(records, data);
                    let at = if in_place {
                        DataAt::File(base + a, base + b)
                    } else {
                        DataAt::Chunk(a, b)
                    };
                    match self.message(header, at) {
                        Ok(Some(m)) => out.push(m),
                        Ok(None) => {}
                        Err(e) => {
                            result = Err(format!("chunk at byte {pos}: {e}"));
                            break;
                        }
                    }
                }
                _ => {}
            }
        }
        self.chunk_buf = buf;
        result?;
        self.queue.extend(out);
        Ok(())
    }

    /// Advance through records until the queue has a message or the file ends.
    fn fill(&mut self) -> std::result::Result<(), Problem> {
        let file: &'f McapFile = self.file;
        let b = file.bytes();
        while self.queue.is_empty() && !self.done {
            match self.cursor {
                Cursor::Indexed(k) => {
                    let Some(k) = self.next_wanted_chunk(k) else {
                        self.done = true;
                        break;
                    };
                    let ci = &self.chunks[k];
                    self.cursor = Cursor::Indexed(k + 1);
                    let pos = usize::try_from(ci.chunk_start_offset).unwrap_or(usize::MAX);
                    match frame_at(b, pos)? {
                        Some((op::CHUNK, body, _)) => {
                            let (header, data) = parse_chunk(pos, body)?;
                            self.read_chunk(pos, header, data, Some(k))?;
                        }
                        _ => {
                            return Err(format!(
                                "chunk index points at byte {pos}, where there is no chunk"
                            ))
                        }
                    }
                }
                Cursor::Linear(pos) => {
                    let Some((opcode, body, next)) = frame_at(b, pos)? else {
                        return Err(format!(
                            "truncated at byte {pos}: the file ends without a data-end record or footer"
                        ));
                    };
                    self.cursor = Cursor::Linear(next);
                    match opcode {
                        op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                            let rec = parse_record(opcode, body).map_err(|e| {
                                format!("{} record at byte {pos}: {e}", opcode_name(opcode))
                            })?;
                            match rec {
                                Record::Schema { header, data } => self.add_schema(header, &data),
                                Record::Channel(c) => self.add_channel(c)?,
                                Record::Message {
                                    header,
                                    data: std::borrow::Cow::Borrowed(data),
                                } => {
                                    let (a, e) = offset_in(b, data);
                                    if let Some(m) = self.message(header, DataAt::File(a, e))? {
                                        self.queue.push_back(m);
                                    }
                                }
                                _ => {}
                            }
                        }
                        op::CHUNK => {
                            let (header, data) = parse_chunk(pos, body)?;
                            self.read_chunk(pos, header, data, None)?;
                        }
                        op::DATA_END | op::FOOTER => {
                            self.done = true;
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }
}

/// A chunk to decompress on the prefetch thread.
struct PrefetchJob {
    pos: usize,
    header: ChunkHeader,
    /// The compressed bytes (copied: the thread does not borrow the file).
    data: Vec<u8>,
    /// A buffer to decompress into (its capacity is reused).
    out: Vec<u8>,
}

/// A thread decompressing the next chunk while the current one is consumed; it ends when the
/// job channel is dropped with its [`Messages`].
struct PrefetchWorker {
    jobs: std::sync::mpsc::Sender<PrefetchJob>,
    done: std::sync::mpsc::Receiver<std::result::Result<Vec<u8>, Problem>>,
}

impl PrefetchWorker {
    /// `None` when no thread can be started (reading then stays on the calling thread).
    fn start() -> Option<Self> {
        let (jobs, rx) = std::sync::mpsc::channel::<PrefetchJob>();
        let (tx, done) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("mcap-prefetch".into())
            .spawn(move || {
                let mut ctx = None;
                for mut job in rx {
                    let r =
                        decompress_chunk(job.pos, &job.header, &job.data, &mut ctx, &mut job.out)
                            .map(|()| job.out);
                    if tx.send(r).is_err() {
                        break;
                    }
                }
            })
            .ok()?;
        Some(Self { jobs, done })
    }
}

/// Check a chunk header before decompressing: known compression, sizes that make sense.
fn check_chunk_header(pos: usize, header: &ChunkHeader) -> std::result::Result<(), Problem> {
    let compression = header.compression.as_str();
    if !matches!(compression, "" | "zstd" | "lz4") {
        return Err(format!(
            "chunk at byte {pos}: unsupported compression `{compression}` (supported: none, zstd, lz4)"
        ));
    }
    let (c, u) = (header.compressed_size, header.uncompressed_size);
    if compression.is_empty() && c != u {
        return Err(format!(
            "chunk at byte {pos}: uncompressed chunk declares {u} bytes of records but holds {c}"
        ));
    }
    if u > max_uncompressed_chunk(c) {
        return Err(format!(
            "chunk at byte {pos}: declared uncompressed size {u} bytes is absurd for {c} compressed bytes (limit {})",
            max_uncompressed_chunk(c)
        ));
    }
    Ok(())
}

/// Decompress the records of a chunk into `out` (cleared first; its capacity is reused), the
/// size having been checked against [`max_uncompressed_chunk`] before, and check them against
/// the chunk's CRC when it has one.
fn decompress_chunk(
    pos: usize,
    header: &ChunkHeader,
    data: &[u8],
    zstd_ctx: &mut Option<zstd::bulk::Decompressor<'static>>,
    out: &mut Vec<u8>,
) -> std::result::Result<(), Problem> {
    use std::io::Read;
    let u = usize::try_from(header.uncompressed_size)
        .map_err(|_| format!("chunk at byte {pos}: uncompressed size overflows"))?;
    out.clear();
    match header.compression.as_str() {
        "" => out.extend_from_slice(data),
        "zstd" => {
            let ctx = match zstd_ctx {
                Some(c) => c,
                None => zstd_ctx.insert(
                    zstd::bulk::Decompressor::new()
                        .map_err(|e| format!("chunk at byte {pos}: zstd: {e}"))?,
                ),
            };
            out.reserve(u);
            ctx.decompress_to_buffer(data, out)
                .map_err(|e| format!("chunk at byte {pos}: zstd: {e}"))?;
        }
        _ => {
            lz4::Decoder::new(data)
                .map_err(|e| format!("chunk at byte {pos}: lz4: {e}"))?
                .take(u as u64 + 1)
                .read_to_end(out)
                .map_err(|e| format!("chunk at byte {pos}: lz4: {e}"))?;
        }
    }
    if out.len() != u {
        return Err(format!(
            "chunk at byte {pos}: decompresses to {} bytes, its header says {u}",
            out.len()
        ));
    }
    check_chunk_crc(pos, header, out)
}

/// Check decompressed chunk records against the chunk's CRC (0 = not computed).
fn check_chunk_crc(
    pos: usize,
    header: &ChunkHeader,
    records: &[u8],
) -> std::result::Result<(), Problem> {
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(records);
        if crc != header.uncompressed_crc {
            return Err(format!(
                "chunk at byte {pos}: bad CRC (stored {:#010x}, computed {crc:#010x})",
                header.uncompressed_crc
            ));
        }
    }
    Ok(())
}

fn parse_chunk(pos: usize, body: &[u8]) -> std::result::Result<(ChunkHeader, &[u8]), Problem> {
    match parse_record(op::CHUNK, body) {
        Ok(Record::Chunk {
            header,
            data: std::borrow::Cow::Borrowed(data),
        }) => Ok((header, data)),
        Ok(_) => Err(format!("record at byte {pos} is not a chunk")),
        Err(e) => Err(format!("chunk record at byte {pos}: {e}")),
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<McapMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Err(p) = self.fill() {
            return Some(Err(self.fail(p)));
        }
        let p = self.queue.pop_front()?;
        self.yielded += 1;
        let data = self.payload(&p);
        Some(Ok(McapMessage {
            channel: p.channel.clone(),
            sequence: p.sequence,
            log_time: p.log_time,
            publish_time: p.publish_time,
            data: data.to_vec(),
        }))
    }
}

impl Messages<'_> {
    fn payload(&self, p: &Pending) -> &[u8] {
        let (src, a, b) = match p.at {
            DataAt::Chunk(a, b) => (self.chunk_buf.as_slice(), a, b),
            DataAt::File(a, b) => (self.file.bytes(), a, b),
        };
        src.get(a..b).unwrap_or_default()
    }

    /// The next message without copying its payload (the same sequence as
    /// [`Iterator::next`]): the returned slice points into the decompressed chunk (or the
    /// memory-mapped file for uncompressed chunks and top-level messages) and is valid until the
    /// next call. After an error it returns `None`.
    pub fn next_ref(&mut self) -> Option<Result<MessageRef<'_>>> {
        self.current = None;
        if let Err(p) = self.fill() {
            return Some(Err(self.fail(p)));
        }
        let p = self.queue.pop_front()?;
        self.yielded += 1;
        self.current = Some(p);
        let p = self.current.as_ref()?;
        Some(Ok(MessageRef {
            channel: &p.channel,
            sequence: p.sequence,
            log_time: p.log_time,
            publish_time: p.publish_time,
            data: self.payload(p),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::{ChunkCompression, FrameCompression, McapWriteOptions, McapWriter};
    use crate::source::FrameSource;
    use image::RgbImage;
    use rand::{Rng, SeedableRng};
    use vservo_vision::{Frame, FrameImage};

    /// `n` noisy rgb8 frames in zstd chunks of about one frame each.
    fn recording(n: u64, name: &str) -> (Vec<u8>, Vec<Frame>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let path = std::env::temp_dir().join(format!(
            "vservo-reader-test-{}-{name}.mcap",
            std::process::id()
        ));
        let opts = McapWriteOptions {
            compression: ChunkCompression::Zstd,
            chunk_size: 8_000,
            ..McapWriteOptions::default()
        };
        let mut wr = McapWriter::create_with(&path, opts).expect("create");
        let mut frames = Vec::new();
        for k in 0..n {
            let img = RgbImage::from_fn(48, 32, |x, y| {
                image::Rgb([(x * 5 + y) as u8, rng.gen(), (k * 7) as u8])
            });
            let f = Frame::new(1 + k * 1000, "cam", FrameImage::Rgb(img));
            wr.write_frame("/cam", &f, FrameCompression::Raw)
                .expect("frame");
            frames.push(f);
        }
        wr.finish().expect("finish");
        let bytes = std::fs::read(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        (bytes, frames)
    }

    #[test]
    fn prefetched_chunks_give_the_frames_and_next_ref_agrees_with_next() {
        let (bytes, truth) = recording(9, "ok");
        let file = McapFile::from_bytes("r.mcap", bytes).expect("valid");
        assert_eq!(file.mode(), ReadMode::Indexed);
        let chunks = file.summary.as_ref().map_or(0, |s| s.chunk_indexes.len());
        assert!(chunks >= 5, "{chunks} chunks");
        let mut src = crate::mcap::McapFrames::new(&file, Some("/cam")).expect("topic");
        let mut got = Vec::new();
        while let Some(f) = src.next_frame().expect("frame") {
            got.push(f);
        }
        assert_eq!(got.len(), truth.len());
        for (g, t) in got.iter().zip(&truth) {
            assert_eq!(g.image, t.image);
            assert_eq!(g.stamp_ns, t.stamp_ns);
        }
        let owned: Vec<McapMessage> = file.messages().map(|m| m.expect("message")).collect();
        let mut refs = file.messages();
        let mut k = 0;
        while let Some(m) = refs.next_ref() {
            let m = m.expect("message");
            assert_eq!(m.data, owned[k].data.as_slice());
            assert_eq!(m.log_time, owned[k].log_time);
            k += 1;
        }
        assert_eq!(k, owned.len());
    }

    #[test]
    fn damage_in_a_prefetched_chunk_is_reported_after_the_frames_before_it() {
        let (mut bytes, _) = recording(9, "damaged");
        let file = McapFile::from_bytes("r.mcap", bytes.clone()).expect("valid");
        let mut idx = file
            .summary
            .as_ref()
            .expect("summary")
            .chunk_indexes
            .clone();
        idx.sort_by_key(|c| c.chunk_start_offset);
        // Damage the compressed records of the fourth chunk (read while the third is consumed).
        let c = &idx[3];
        let end = (c.chunk_start_offset + c.chunk_length) as usize;
        let at = end - (c.compressed_size as usize) / 2;
        for b in &mut bytes[at..at + 8] {
            *b ^= 0x5a;
        }
        // Every chunk holds at least one frame.
        let before = 3;
        let file = McapFile::from_bytes("r.mcap", bytes).expect("summary intact");
        let mut src = crate::mcap::McapFrames::new(&file, Some("/cam")).expect("topic");
        let mut n = 0;
        let e = loop {
            match src.next_frame() {
                Ok(Some(_)) => n += 1,
                Ok(None) => panic!("no error after {n} frames"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(n >= before, "{n} frames before the damage");
        let pos = c.chunk_start_offset;
        assert!(
            e.contains(&format!("chunk at byte {pos}")) && !e.contains('\n'),
            "{e}"
        );
        eprintln!("{n} frames, then: {e}");
    }

    /// The read path of `datasets/fuzz` (`fuzz_one`): summary, info, metadata, attachments,
    /// every image topic, every message. Errors are fine; a panic fails the test.
    fn read_everything(name: &str, data: &[u8]) {
        let Ok(file) = McapFile::from_bytes(name, data.to_vec()) else {
            return;
        };
        let _ = file.info();
        let _ = file.metadata();
        let _ = file.attachments();
        if let Ok(channels) = file.channels() {
            for ch in &channels {
                if crate::mcap::image_schema(ch).is_ok() {
                    if let Ok(mut src) = crate::mcap::McapFrames::new(&file, Some(&ch.topic)) {
                        while let Ok(Some(_)) = src.next_frame() {}
                    }
                }
            }
        }
        for m in file.messages().flatten() {
            let _ = crate::mcap::decode_calibration(&m.channel, &m.data);
        }
    }

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    /// cargo-fuzz (libFuzzer, ASan) input: a chunk record whose compression string declares
    /// 2^31 bytes; the `mcap` crate reserved them before finding the body too short
    /// (`out-of-memory (malloc(2155905152))`). Minimised by libFuzzer.
    const FUZZ_OOM_CHUNK_STRING: &[u8] =
        include_bytes!("../../fuzz/regressions/oom-chunk-compression-string.mcap");

    /// The same crash minimised by libFuzzer (`-minimize_crash=1`): a header record whose profile
    /// string declares 3.6 GB in a 4-byte body.
    const FUZZ_OOM_HEADER_STRING: &[u8] = &[
        0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a, 0x01, 0x04, 0, 0, 0, 0, 0, 0, 0, 0xff,
        0x7a, 0xd7, 0xd4,
    ];

    #[test]
    fn fuzz_regressions_read_without_panic_or_huge_allocation() {
        read_everything("fuzz.mcap", FUZZ_OOM_HEADER_STRING);
        let e = check_record_lengths(op::HEADER, &FUZZ_OOM_HEADER_STRING[17..]).expect_err("long");
        assert_eq!(
            e,
            "header profile at byte 0 of the record declares 3570891519 bytes, 0 remain"
        );
        // The stored crashing input, and its string lengths rejected by the guard.
        read_everything("fuzz.mcap", FUZZ_OOM_CHUNK_STRING);
        let file =
            McapFile::from_bytes("fuzz.mcap", FUZZ_OOM_CHUNK_STRING.to_vec()).expect("magic");
        let errors: Vec<String> = file
            .messages()
            .filter_map(|m| m.err().map(|e| e.to_string()))
            .collect();
        assert!(
            errors.len() == 1
                && errors[0].starts_with("mcap fuzz.mcap: chunk record at byte 50: ")
                && errors[0].contains("declares 2155905152 bytes")
                && !errors[0].contains('\n'),
            "{errors:?}"
        );
    }

    #[test]
    fn declared_string_lengths_must_fit_in_the_record() {
        // Chunk whose compression string declares 2 GiB inside a 40-byte body.
        let mut body = vec![0u8; 28];
        body.extend_from_slice(&0x8000_0000u32.to_le_bytes());
        body.extend_from_slice(b"zstd\0\0\0\0\0\0\0\0");
        let e = check_record_lengths(op::CHUNK, &body).expect_err("too long");
        assert_eq!(
            e,
            "chunk compression at byte 28 of the record declares 2147483648 bytes, 12 remain"
        );
        let mut file = MAGIC.to_vec();
        let mut header = Vec::new();
        for s in ["ros2", "x"] {
            header.extend_from_slice(&(s.len() as u32).to_le_bytes());
            header.extend_from_slice(s.as_bytes());
        }
        file.extend(record(op::HEADER, &header));
        file.extend(record(op::CHUNK, &body));
        file.extend(record(op::DATA_END, &[0; 4]));
        file.extend_from_slice(MAGIC);
        let f = McapFile::from_bytes("crafted.mcap", file).expect("magic");
        let e = f
            .messages()
            .find_map(|m| m.err())
            .expect("an error")
            .to_string();
        assert!(
            e.starts_with("mcap crafted.mcap: ") && e.contains("declares 2147483648 bytes"),
            "{e}"
        );
        // A channel whose metadata map holds a key declaring more than the map.
        let mut ch = vec![1, 0, 1, 0];
        for s in ["/t", "cdr"] {
            ch.extend_from_slice(&(s.len() as u32).to_le_bytes());
            ch.extend_from_slice(s.as_bytes());
        }
        ch.extend_from_slice(&8u32.to_le_bytes());
        ch.extend_from_slice(&u32::MAX.to_le_bytes());
        ch.extend_from_slice(b"abcd");
        let e = check_record_lengths(op::CHANNEL, &ch).expect_err("key too long");
        assert_eq!(
            e,
            "channel metadata at byte 21 of the record declares 4294967295 bytes, 4 remain"
        );
        // Valid records pass (every record the writer produces).
        let (bytes, _) = recording(2, "lengths");
        let mut pos = MAGIC.len();
        let mut n = 0;
        while let Ok(Some((opcode, body, next))) = frame_at(&bytes, pos) {
            check_record_lengths(opcode, body).expect("valid record");
            n += 1;
            pos = next;
        }
        assert!(n > 5, "{n} records");
    }

    #[test]
    fn a_summary_with_an_absurd_string_length_is_ignored() {
        let (mut bytes, truth) = recording(3, "summary");
        // The first channel record of the summary section: its topic declares 2^31 bytes.
        let footer_at = bytes.len() - MAGIC.len() - 29;
        let mut s = [0u8; 8];
        s.copy_from_slice(&bytes[footer_at + 9..footer_at + 17]);
        let mut pos = u64::from_le_bytes(s) as usize;
        loop {
            let (opcode, _, next) = frame_at(&bytes, pos).expect("frame").expect("record");
            if opcode == op::CHANNEL {
                break;
            }
            pos = next;
        }
        bytes[pos + 9 + 4..pos + 9 + 8].copy_from_slice(&0x8000_0000u32.to_le_bytes());
        let file = McapFile::from_bytes("s.mcap", bytes).expect("magic");
        assert_eq!(file.mode(), ReadMode::Linear);
        let mut src = crate::mcap::McapFrames::new(&file, Some("/cam")).expect("topic");
        let mut n = 0;
        while let Some(f) = src.next_frame().expect("frame") {
            assert_eq!(f.image, truth[n].image);
            n += 1;
        }
        assert_eq!(n, truth.len());
    }
}
