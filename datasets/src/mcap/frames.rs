//! Image topics of an MCAP file as a [`FrameSource`], and the decoding of one image or camera
//! calibration message by its channel's schema.

use super::cdr::Problem;
use super::pixels::{decode_compressed, decode_raw};
use super::reader::{ChannelInfo, McapFile, McapMessage, Messages};
use super::{foxglove, ros2};
use crate::error::{DatasetsError, Result};
use crate::source::FrameSource;
use vservo_vision::{Frame, FrameImage};

/// Which image message a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageSchema {
    /// `sensor_msgs/msg/Image` in CDR.
    Ros2Image,
    /// `sensor_msgs/msg/CompressedImage` in CDR.
    Ros2CompressedImage,
    /// `foxglove.RawImage` in protobuf.
    FoxgloveRawImage,
    /// `foxglove.CompressedImage` in protobuf.
    FoxgloveCompressedImage,
}

/// The image schemas this reader decodes, for error messages.
pub const SUPPORTED_IMAGE_SCHEMAS: &str = "sensor_msgs/msg/Image, sensor_msgs/msg/CompressedImage (cdr); foxglove.RawImage, foxglove.CompressedImage (protobuf)";

/// The image schema of a channel, or why it is not one.
pub fn image_schema(ch: &ChannelInfo) -> std::result::Result<ImageSchema, Problem> {
    let name = ch.schema_name();
    let enc = ch.message_encoding.as_str();
    // ROS 1 style names without `msg/` are accepted for ROS 2 CDR too.
    let kind = match (name, enc) {
        (ros2::IMAGE | "sensor_msgs/Image", "cdr") => ImageSchema::Ros2Image,
        (ros2::COMPRESSED_IMAGE | "sensor_msgs/CompressedImage", "cdr") => {
            ImageSchema::Ros2CompressedImage
        }
        (foxglove::RAW_IMAGE, "protobuf") => ImageSchema::FoxgloveRawImage,
        (foxglove::COMPRESSED_IMAGE, "protobuf") => ImageSchema::FoxgloveCompressedImage,
        _ => {
            return Err(format!(
                "topic `{}` has schema `{name}` with message encoding `{enc}`, which is not an image schema this reader knows (supported: {SUPPORTED_IMAGE_SCHEMAS})",
                ch.topic
            ))
        }
    };
    Ok(kind)
}

/// A decoded image message.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedImage {
    /// Header / timestamp field, ns (0 when the message has none).
    pub stamp_ns: u64,
    /// Frame id of the message.
    pub frame_id: String,
    /// Pixels.
    pub image: FrameImage,
}

/// Decode one image message of a channel.
pub fn decode_image(ch: &ChannelInfo, data: &[u8]) -> std::result::Result<DecodedImage, Problem> {
    Ok(match image_schema(ch)? {
        ImageSchema::Ros2Image => {
            let m = ros2::Image::decode(data)?;
            DecodedImage {
                image: decode_raw(
                    &m.encoding,
                    m.width,
                    m.height,
                    m.step,
                    m.is_bigendian,
                    m.data,
                )?,
                stamp_ns: m.header.stamp_ns,
                frame_id: m.header.frame_id,
            }
        }
        ImageSchema::Ros2CompressedImage => {
            let m = ros2::CompressedImage::decode(data)?;
            DecodedImage {
                image: decode_compressed(&m.format, m.data)?,
                stamp_ns: m.header.stamp_ns,
                frame_id: m.header.frame_id,
            }
        }
        ImageSchema::FoxgloveRawImage => {
            let m = foxglove::RawImage::decode(data)?;
            // Foxglove's 16UC1 is little endian.
            DecodedImage {
                image: decode_raw(&m.encoding, m.width, m.height, m.step, false, m.data)?,
                stamp_ns: m.stamp_ns,
                frame_id: m.frame_id,
            }
        }
        ImageSchema::FoxgloveCompressedImage => {
            let m = foxglove::CompressedImage::decode(data)?;
            DecodedImage {
                image: decode_compressed(&m.format, m.data)?,
                stamp_ns: m.stamp_ns,
                frame_id: m.frame_id,
            }
        }
    })
}

/// A camera calibration message, whichever schema it came in.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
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
    /// Intrinsic matrix, row major.
    pub k: [f64; 9],
}

/// Decode a `sensor_msgs/msg/CameraInfo` or `foxglove.CameraCalibration` message; `Ok(None)` for
/// channels of another schema.
pub fn decode_calibration(
    ch: &ChannelInfo,
    data: &[u8],
) -> std::result::Result<Option<Calibration>, Problem> {
    match (ch.schema_name(), ch.message_encoding.as_str()) {
        (ros2::CAMERA_INFO | "sensor_msgs/CameraInfo", "cdr") => {
            let m = ros2::CameraInfo::decode(data)?;
            Ok(Some(Calibration {
                stamp_ns: m.header.stamp_ns,
                frame_id: m.header.frame_id,
                width: m.width,
                height: m.height,
                distortion_model: m.distortion_model,
                d: m.d,
                k: m.k,
            }))
        }
        (foxglove::CAMERA_CALIBRATION, "protobuf") => {
            let m = foxglove::CameraCalibration::decode(data)?;
            let k: [f64; 9] = m.k.as_slice().try_into().map_err(|_| {
                format!("camera calibration K has {} values, 9 expected", m.k.len())
            })?;
            Ok(Some(Calibration {
                stamp_ns: m.stamp_ns,
                frame_id: m.frame_id,
                width: m.width,
                height: m.height,
                distortion_model: m.distortion_model,
                d: m.d,
                k,
            }))
        }
        _ => Ok(None),
    }
}

/// The frames of one image topic, in file order.
///
/// A frame's `stamp_ns` is the message header's stamp (its log time when the header stamp is
/// zero); its `camera_id` is the header's frame id (the topic when empty).
pub struct McapFrames<'f> {
    file: &'f McapFile,
    topic: String,
    messages: Messages<'f>,
    frames: u64,
}

impl<'f> McapFrames<'f> {
    /// The frames of `topic`, or of the file's only image topic when `None`.
    pub fn new(file: &'f McapFile, topic: Option<&str>) -> Result<Self> {
        let topic = match topic {
            Some(t) => t.to_string(),
            None => {
                let images: Vec<String> = file
                    .channels()?
                    .iter()
                    .filter(|c| image_schema(c).is_ok())
                    .map(|c| c.topic.clone())
                    .collect();
                match images.as_slice() {
                    [one] => one.clone(),
                    [] => {
                        return Err(DatasetsError::Mcap {
                            path: file.path().to_path_buf(),
                            problem: format!(
                                "no image topic (supported schemas: {SUPPORTED_IMAGE_SCHEMAS})"
                            ),
                        })
                    }
                    many => {
                        return Err(DatasetsError::Mcap {
                            path: file.path().to_path_buf(),
                            problem: format!(
                                "several image topics ({}): choose one with --topic",
                                many.join(", ")
                            ),
                        })
                    }
                }
            }
        };
        Ok(Self {
            file,
            messages: file.messages_on(&[topic.as_str()]),
            topic,
            frames: 0,
        })
    }

    /// The topic read.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The next frame with the message it came from.
    pub fn next_with_message(&mut self) -> Result<Option<(Frame, McapMessage)>> {
        // With `keep_message` the message is always there.
        Ok(self
            .next_decoded(true)?
            .and_then(|(f, m)| m.map(|m| (f, m))))
    }

    /// The next frame, and the message it came from when `keep_message` (the payload is copied
    /// only then; the pixels are copied once, from the decompressed chunk into the frame).
    fn next_decoded(&mut self, keep_message: bool) -> Result<Option<(Frame, Option<McapMessage>)>> {
        let path = self.file.path();
        let Some(m) = self.messages.next_ref() else {
            if self.frames == 0 {
                let topics: Vec<String> = self
                    .messages
                    .known_channels()
                    .iter()
                    .map(|c| c.topic.clone())
                    .collect();
                let seen = topics.contains(&self.topic);
                return Err(DatasetsError::Mcap {
                    path: path.to_path_buf(),
                    problem: if seen {
                        format!("topic `{}` has no message", self.topic)
                    } else {
                        format!(
                            "no topic `{}` (topics: {})",
                            self.topic,
                            if topics.is_empty() {
                                "none".to_string()
                            } else {
                                topics.join(", ")
                            }
                        )
                    },
                });
            }
            return Ok(None);
        };
        let m = m?;
        let d = decode_image(m.channel, m.data).map_err(|p| DatasetsError::Mcap {
            path: path.to_path_buf(),
            problem: format!(
                "topic `{}` message {} (log time {} ns): {p}",
                self.topic, self.frames, m.log_time
            ),
        })?;
        let owned = keep_message.then(|| m.to_owned_message());
        let log_time = m.log_time;
        self.frames += 1;
        let stamp = if d.stamp_ns == 0 {
            log_time
        } else {
            d.stamp_ns
        };
        let id = if d.frame_id.is_empty() {
            self.topic.clone()
        } else {
            d.frame_id
        };
        Ok(Some((Frame::new(stamp, id, d.image), owned)))
    }
}

impl FrameSource for McapFrames<'_> {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        Ok(self.next_decoded(false)?.map(|(f, _)| f))
    }
}
