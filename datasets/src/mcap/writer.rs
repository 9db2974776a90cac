//! Writing MCAP files (zstd-compressed chunks by default, profile `ros2`): frames as ROS 2
//! `sensor_msgs/msg/Image` / `CompressedImage`, calibrations as `CameraInfo`, joint states and
//! commands as `JointState`, annotations as `foxglove.ImageAnnotations`, anything else as JSON
//! with a JSON schema; attachments and metadata records.
//!
//! The file is written on a thread of its own: the calling thread serialises each message and
//! queues it (at most [`QUEUE_DEPTH`] at once; beyond that a write waits), the writer thread
//! compresses the chunks and writes them, in the order the calls were made, so the file is the
//! one a writer on the calling thread would make, byte for byte. Registering a schema or a
//! channel waits for its id. A failure on the writer thread is returned by the next call (or by
//! [`McapWriter::finish`]), and nothing after it is written.

use super::foxglove::{self, ImageAnnotations};
use super::pixels::{encode_compressed, encode_raw, FrameCompression};
use super::ros2::{self, CameraInfo, Header, JointState};
use crate::error::{DatasetsError, Result};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use vservo_vision::Frame;

/// Messages queued for the writer thread at most (raw VGA frames: about 30 MB).
pub const QUEUE_DEPTH: usize = 32;

type Inner = ::mcap::Writer<BufWriter<File>>;
type Job = Box<dyn FnOnce(&mut Inner) -> std::result::Result<(), String> + Send>;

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
    jobs: Option<SyncSender<Job>>,
    thread: Option<JoinHandle<()>>,
    /// The first failure on the writer thread.
    failed: Arc<Mutex<Option<String>>>,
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
        let (jobs, queue) = sync_channel::<Job>(QUEUE_DEPTH);
        let failed = Arc::new(Mutex::new(None));
        let slot = failed.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let mut inner = inner;
                let lock = || slot.lock().unwrap_or_else(|e| e.into_inner());
                for job in queue {
                    // The lock is not held while the job runs: the caller checks it per call.
                    if lock().is_some() {
                        continue;
                    }
                    if let Err(e) = job(&mut inner) {
                        *lock() = Some(e);
                    }
                }
            })
            .map_err(|e| err(format!("cannot start the writer thread: {e}")))?;
        Ok(Self {
            path,
            jobs: Some(jobs),
            thread: Some(thread),
            failed,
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

    /// The writer thread's first failure, if any.
    fn check(&self) -> Result<()> {
        match &*self.failed.lock().unwrap_or_else(|e| e.into_inner()) {
            Some(p) => Err(DatasetsError::Mcap {
                path: self.path.clone(),
                problem: p.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Queue `job` for the writer thread (after checking for an earlier failure).
    fn submit(
        &self,
        job: impl FnOnce(&mut Inner) -> std::result::Result<(), String> + Send + 'static,
    ) -> Result<()> {
        self.check()?;
        let sent = self.jobs.as_ref().map(|j| j.send(Box::new(job)));
        match sent {
            Some(Ok(())) => Ok(()),
            _ => Err(self.err("write", "the writer thread has stopped")),
        }
    }

    /// Run `f` on the writer thread and wait for its result.
    fn call<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Inner) -> std::result::Result<T, String> + Send + 'static,
    ) -> Result<T> {
        let (tx, rx) = sync_channel(1);
        self.submit(move |w| {
            let r = f(w);
            let failed = r.as_ref().err().cloned();
            let _ = tx.send(r);
            failed.map_or(Ok(()), Err)
        })?;
        match rx.recv() {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(p)) => Err(DatasetsError::Mcap {
                path: self.path.clone(),
                problem: p,
            }),
            // The job was skipped after an earlier failure.
            Err(_) => self
                .check()
                .and_then(|()| Err(self.err("write", "the writer thread has stopped"))),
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
                let s = schema.clone();
                let id = self.call(move |w| {
                    w.add_schema(&s.name, &s.encoding, &s.data)
                        .map_err(|e| format!("schema {}: {e}", s.name))
                })?;
                self.schemas.insert(schema.name.clone(), id);
                id
            }
        };
        let (t, enc) = (topic.to_string(), schema.message_encoding.clone());
        let id = self.call(move |w| {
            w.add_channel(sid, &t, &enc, &BTreeMap::new())
                .map_err(|e| format!("channel {t}: {e}"))
        })?;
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
        let (t, data) = (topic.to_string(), data.to_vec());
        self.submit(move |w| {
            w.write_to_known_channel(&header, &data)
                .map_err(|e| format!("message on {t}: {e}"))
        })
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
            data: std::borrow::Cow::Owned(data.to_vec()),
        };
        self.submit(move |w| {
            w.attach(&a)
                .map_err(|e| format!("attachment {}: {e}", a.name))
        })
    }

    /// A metadata record.
    pub fn metadata(&mut self, name: &str, values: BTreeMap<String, String>) -> Result<()> {
        let m = ::mcap::records::Metadata {
            name: name.into(),
            metadata: values,
        };
        self.submit(move |w| {
            w.write_metadata(&m)
                .map_err(|e| format!("metadata {}: {e}", m.name))
        })
    }

    /// Write the summary and the footer, and flush; waits for the writer thread.
    pub fn finish(mut self) -> Result<()> {
        self.call(|w| w.finish().map_err(|e| format!("finish: {e}")))?;
        self.stop();
        self.check()
    }

    /// Close the queue and wait for the writer thread to write what it holds.
    fn stop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for McapWriter {
    /// Without [`McapWriter::finish`], the queued messages are still written (the mcap writer
    /// then ends the file as on its own drop).
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A failure of a queued job on the writer thread is returned by the next call and by
    /// `finish`, naming the file, and nothing queued after it is written.
    #[test]
    fn a_failure_on_the_writer_thread_is_returned_by_the_next_call() {
        let path =
            std::env::temp_dir().join(format!("vservo-writer-{}-x.mcap", std::process::id()));
        let mut w = McapWriter::create(&path).unwrap();
        let schema = SchemaSpec::json("test.Blob", &serde_json::json!({"type": "object"}));
        w.write("/a", &schema, 0, b"{}").unwrap();
        w.submit(|_| Err("injected failure".into())).unwrap();
        // The queue is FIFO: a synchronous call after the failing job sees its failure.
        let e = w.channel("/b", &schema).unwrap_err().to_string();
        assert!(
            e.contains("injected failure") && e.contains("x.mcap"),
            "{e}"
        );
        let e = w.write("/a", &schema, 1, b"{}").unwrap_err().to_string();
        assert!(e.contains("injected failure"), "{e}");
        let e = w.finish().unwrap_err().to_string();
        assert!(e.contains("injected failure"), "{e}");
        let _ = std::fs::remove_file(&path);
    }

    /// A device that takes no data (`/dev/full`): the write error comes back as a value, from
    /// the call that hit it or a later one, and `finish` fails too; nothing hangs.
    #[test]
    fn a_full_device_gives_an_error_not_a_hang() {
        let mut w = McapWriter::create("/dev/full").expect("/dev/full opens for writing");
        let schema = SchemaSpec::json("test.Blob", &serde_json::json!({"type": "object"}));
        let data = vec![7u8; 1 << 20];
        let failed = (0..200u64).find_map(|k| w.write("/blob", &schema, k, &data).err());
        let e = failed.expect("a write fails").to_string();
        assert!(e.contains("/dev/full"), "{e}");
        assert!(w.finish().is_err());
    }
}
