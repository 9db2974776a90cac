//! Writing MCAP files (zstd-compressed chunks by default, profile `ros2`): frames as ROS 2
//! `sensor_msgs/msg/Image` / `CompressedImage`, calibrations as `CameraInfo`, joint states and
//! commands as `JointState`, annotations as `foxglove.ImageAnnotations`, anything else as JSON
//! with a JSON schema; attachments and metadata records.

use super::foxglove::{self, ImageAnnotations};
use super::pixels::{encode_compressed, encode_raw, FrameCompression};
use super::ros2::{self, CameraInfo, Header, JointState};
use crate::error::{DatasetsError, Result};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use vservo_vision::Frame;

/// Chunk compression of a written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// zstd (the default; what `ros2 bag record` uses), at level 1: the fastest of the
    /// positive levels, since a recording of live frames competes with the loop for the cores
    /// (raw frames: about twice the speed of the default level 3 for a slightly larger file).
    #[default]
    Zstd,
    /// lz4.
    Lz4,
    /// Chunks stored as they are.
    None,
}

/// How a file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McapWriteOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Write messages in chunks (otherwise one record each, in the data section).
    pub chunked: bool,
    /// Write the summary section (schemas, channels, statistics, chunk indexes).
    pub summary: bool,
    /// Target uncompressed chunk size, bytes.
    pub chunk_size: u64,
}

impl Default for McapWriteOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            chunked: true,
            summary: true,
            chunk_size: 4 << 20,
        }
    }
}

/// A schema to register: name, encoding and data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaSpec {
    /// Name.
    pub name: String,
    /// Encoding (`ros2msg`, `protobuf`, `jsonschema`).
    pub encoding: String,
    /// Data.
    pub data: Vec<u8>,
    /// Message encoding of channels using it (`cdr`, `protobuf`, `json`).
    pub message_encoding: String,
}

impl SchemaSpec {
    /// The schema of a known ROS 2 or Foxglove message name.
    pub fn known(name: &str) -> Option<Self> {
        if let Some(text) = ros2::schema_text(name) {
            return Some(Self {
                name: name.into(),
                encoding: "ros2msg".into(),
                data: text.into_bytes(),
                message_encoding: "cdr".into(),
            });
        }
        foxglove::schema_data(name).map(|data| Self {
            name: name.into(),
            encoding: "protobuf".into(),
            data,
            message_encoding: "protobuf".into(),
        })
    }

    /// A JSON message with its JSON schema.
    pub fn json(name: &str, json_schema: &serde_json::Value) -> Self {
        Self {
            name: name.into(),
            encoding: "jsonschema".into(),
            data: json_schema.to_string().into_bytes(),
            message_encoding: "json".into(),
        }
    }
}

/// An MCAP file being written.
pub struct McapWriter {
    path: PathBuf,
    inner: ::mcap::Writer<BufWriter<File>>,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
}

impl McapWriter {
    /// Create `path` with the default options.
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        Self::create_with(path, McapWriteOptions::default())
    }

    /// Create `path`.
    pub fn create_with(path: impl AsRef<Path>, opts: McapWriteOptions) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let err = |p: String| DatasetsError::Mcap {
            path: path.clone(),
            problem: p,
        };
        let file = File::create(&path).map_err(|e| err(format!("cannot create: {e}")))?;
        let compression = match opts.compression {
            ChunkCompression::Zstd => Some(::mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(::mcap::Compression::Lz4),
            ChunkCompression::None => None,
        };
        let inner = ::mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("vservo-datasets ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(match opts.compression {
                ChunkCompression::Zstd => 1,
                _ => 0,
            })
            .use_chunks(opts.chunked)
            .chunk_size(Some(opts.chunk_size))
            .emit_summary_records(opts.summary)
            .emit_summary_offsets(opts.summary)
            .emit_statistics(opts.summary)
            .emit_chunk_indexes(opts.summary)
            .emit_attachment_indexes(opts.summary)
            .emit_metadata_indexes(opts.summary)
            .create(BufWriter::new(file))
            .map_err(|e| err(format!("cannot start the file: {e}")))?;
        Ok(Self {
            path,
            inner,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequences: HashMap::new(),
        })
    }

    fn err(&self, what: &str, e: impl std::fmt::Display) -> DatasetsError {
        DatasetsError::Mcap {
            path: self.path.clone(),
            problem: format!("{what}: {e}"),
        }
    }

    /// The channel of `topic`, registered with `schema` the first time.
    pub fn channel(&mut self, topic: &str, schema: &SchemaSpec) -> Result<u16> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let sid = match self.schemas.get(&schema.name) {
            Some(id) => *id,
            None => {
                let id = self
                    .inner
                    .add_schema(&schema.name, &schema.encoding, &schema.data)
                    .map_err(|e| self.err(&format!("schema {}", schema.name), e))?;
                self.schemas.insert(schema.name.clone(), id);
                id
            }
        };
        let id = self
            .inner
            .add_channel(sid, topic, &schema.message_encoding, &BTreeMap::new())
            .map_err(|e| self.err(&format!("channel {topic}"), e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Write serialized `data` on `topic` at `log_time_ns` (publish time = log time).
    pub fn write(
        &mut self,
        topic: &str,
        schema: &SchemaSpec,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        let id = self.channel(topic, schema)?;
        let seq = self.sequences.entry(id).or_insert(0);
        let header = ::mcap::records::MessageHeader {
            channel_id: id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        *seq = seq.wrapping_add(1);
        self.inner
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(&format!("message on {topic}"), e))
    }

    fn known(&self, name: &str) -> Result<SchemaSpec> {
        SchemaSpec::known(name).ok_or_else(|| self.err("schema", format!("`{name}` is not known")))
    }

    /// A frame as `sensor_msgs/msg/Image` (raw) or `CompressedImage` (PNG/JPEG), header stamp and
    /// log time both the frame's stamp, frame id the camera id.
    pub fn write_frame(
        &mut self,
        topic: &str,
        frame: &Frame,
        compression: FrameCompression,
    ) -> Result<()> {
        let header = Header {
            stamp_ns: frame.stamp_ns,
            frame_id: frame.camera_id.clone(),
        };
        let (w, h) = frame.image.dimensions();
        match compression {
            FrameCompression::Raw => {
                let (encoding, step, data) = encode_raw(&frame.image);
                let msg = ros2::Image {
                    header,
                    height: h,
                    width: w,
                    encoding: encoding.into(),
                    is_bigendian: false,
                    step,
                    data,
                };
                let s = self.known(ros2::IMAGE)?;
                self.write(topic, &s, frame.stamp_ns, &msg.encode())
            }
            _ => {
                let bytes =
                    encode_compressed(&frame.image, compression).map_err(|p| self.err(topic, p))?;
                let msg = ros2::CompressedImage {
                    header,
                    format: if compression == FrameCompression::Png {
                        "png".into()
                    } else {
                        "jpeg".into()
                    },
                    data: &bytes,
                };
                let s = self.known(ros2::COMPRESSED_IMAGE)?;
                self.write(topic, &s, frame.stamp_ns, &msg.encode())
            }
        }
    }

    /// A camera calibration.
    pub fn write_camera_info(
        &mut self,
        topic: &str,
        info: &CameraInfo,
        log_time_ns: u64,
    ) -> Result<()> {
        let s = self.known(ros2::CAMERA_INFO)?;
        self.write(topic, &s, log_time_ns, &info.encode())
    }

    /// Joint states (positions, velocities...).
    pub fn write_joint_state(
        &mut self,
        topic: &str,
        js: &JointState,
        log_time_ns: u64,
    ) -> Result<()> {
        let s = self.known(ros2::JOINT_STATE)?;
        self.write(topic, &s, log_time_ns, &js.encode())
    }

    /// Image annotations.
    pub fn write_annotations(
        &mut self,
        topic: &str,
        a: &ImageAnnotations,
        log_time_ns: u64,
    ) -> Result<()> {
        let s = self.known(foxglove::IMAGE_ANNOTATIONS)?;
        self.write(topic, &s, log_time_ns, &a.encode())
    }

    /// A JSON message.
    pub fn write_json(
        &mut self,
        topic: &str,
        schema: &SchemaSpec,
        value: &serde_json::Value,
        log_time_ns: u64,
    ) -> Result<()> {
        let data = value.to_string();
        self.write(topic, schema, log_time_ns, data.as_bytes())
    }

    /// An attachment.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
        log_time_ns: u64,
    ) -> Result<()> {
        let a = ::mcap::Attachment {
            log_time: log_time_ns,
            create_time: log_time_ns,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.inner
            .attach(&a)
            .map_err(|e| self.err(&format!("attachment {name}"), e))
    }

    /// A metadata record.
    pub fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<()> {
        let m = ::mcap::records::Metadata {
            name: name.into(),
            metadata: values,
        };
        self.inner
            .write_metadata(&m)
            .map_err(|e| self.err(&format!("metadata {name}"), e))
    }

    /// Write the summary and the footer, and flush.
    pub fn finish(mut self) -> Result<()> {
        self.inner.finish().map_err(|e| self.err("finish", e))?;
        Ok(())
    }
}
