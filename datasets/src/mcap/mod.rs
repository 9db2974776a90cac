//! MCAP recordings: read the image topics of ROS 2 (`ros2 bag record`, CDR) and Foxglove
//! (protobuf) recordings as frames, and write vservo's own runs so Foxglove can show them.
//!
//! - [`McapFile`]: a memory-mapped file, read through its summary's chunk indexes when it has
//!   one and record by record otherwise; [`McapFile::info`] lists topics with counts and time
//!   ranges.
//! - [`McapFrames`]: the frames of one image topic as a [`crate::FrameSource`]
//!   (`sensor_msgs/msg/Image`, `sensor_msgs/msg/CompressedImage`, `foxglove.RawImage`,
//!   `foxglove.CompressedImage`; mono8, mono16, rgb8, bgr8, rgba8, bgra8, the four Bayer
//!   mosaics, PNG and JPEG). mono16 / 16UC1 is reduced to 8 bits (the high byte of each pixel,
//!   either endianness), because a [`vservo_vision::Frame`] holds 8-bit images.
//! - [`McapWriter`]: zstd-chunked output with frames, calibrations, joint states,
//!   `foxglove.ImageAnnotations`, JSON messages, attachments and metadata.
//!
//! Damaged input is an error naming the file and the problem, never a panic; see
//! [`reader`] for the checks.
//!
//! ```
//! use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames, McapWriter};
//! use vservo_datasets::FrameSource;
//! use vservo_vision::{Frame, FrameImage};
//!
//! let dir = std::env::temp_dir().join(format!("vservo-mcap-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let path = dir.join("two.mcap");
//! let mut w = McapWriter::create(&path)?;
//! for k in 0..2u64 {
//!     let img = image::GrayImage::from_fn(8, 4, |x, y| image::Luma([(x + y + k as u32) as u8]));
//!     let frame = Frame::new(k * 40_000_000, "cam", FrameImage::Gray(img));
//!     w.write_frame("/cam/image_raw", &frame, FrameCompression::Raw)?;
//! }
//! w.finish()?;
//! let file = McapFile::open(&path)?;
//! assert_eq!(file.info()?.topics[0].message_count, 2);
//! let mut frames = McapFrames::new(&file, Some("/cam/image_raw"))?;
//! let first = frames.next_frame()?.expect("a frame");
//! assert_eq!(first.image.dimensions(), (8, 4));
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod cdr;
pub mod foxglove;
pub mod frames;
pub mod pixels;
pub mod protobuf;
pub mod reader;
pub mod ros2;
pub mod writer;

pub use frames::{
    decode_calibration, decode_image, image_schema, Calibration, DecodedImage, ImageSchema,
    McapFrames,
};
pub use pixels::{debayer, BayerPattern, FrameCompression};
pub use reader::{
    Attachment, ChannelInfo, McapFile, McapInfo, McapMessage, MessageRef, Messages, ReadMode,
    SchemaInfo, TopicInfo,
};
pub use writer::{ChunkCompression, McapWriteOptions, McapWriter, SchemaSpec};
