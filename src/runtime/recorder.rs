//! The MCAP recorder core every task's recorder is built on (`run.mcap` in the run folder):
//! camera frames, camera calibrations, tracked features with `foxglove.ImageAnnotations`
//! drawing them over the image, task errors, joint states and joint-velocity commands, all
//! logged at the simulation time of their frame. The scenario and the seed are stored as a
//! metadata record (and the scenario also as an attachment), so a replay can rebuild the loop.
//!
//! Topics (`<cam>` is the scenario's camera id; the pre-alignment recorder's, the other tasks
//! add theirs):
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/<cam>/image_raw` or `/<cam>/image/compressed` | `sensor_msgs/msg/Image` / `CompressedImage` | the frame of each step (step 0: the frame the trackers were initialised on) |
//! | `/<cam>/camera_info` | `sensor_msgs/msg/CameraInfo` | intrinsics and distortion, at t = 0 |
//! | `/<cam>/annotations` | `foxglove.ImageAnnotations` | current features (points), desired features (points), current → reference (lines), error text |
//! | `/vservo/taught/image_raw` | `sensor_msgs/msg/Image` | the frame at the taught poses (where s* comes from), at t = 0 |
//! | `/vservo/features` | JSON `vservo.Features` | s, s*, reference per arm (pixels; `null` for a lost marker) |
//! | `/vservo/task_error` | JSON `vservo.TaskError` | e = s − reference per arm, its norm and max |
//! | `/vservo/<side>/joint_states` | `sensor_msgs/msg/JointState` | joint positions at the frame |
//! | `/vservo/<side>/joint_commands` | `sensor_msgs/msg/JointState` | the joint velocities commanded after the frame |
//!
//! With [`RecordOptions::live`] every message also goes to the live view
//! ([`crate::runtime::live`]), on the same topics; [`RecordOptions::live_only`] streams without
//! writing the file.

use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::PathBuf;
use vservo_calib::Camera;
use vservo_datasets::mcap::foxglove::{Color, ImageAnnotations, TextAnnotation};
use vservo_datasets::mcap::ros2::{CameraInfo, Header, JointState};
use vservo_datasets::mcap::{FrameCompression, McapWriter, SchemaSpec};
use vservo_vision::Frame;

use crate::runtime::live::LiveLink;

/// Name of the metadata record that describes the run.
pub const RUN_METADATA: &str = "vservo.run";
/// Topic of the features.
pub const FEATURES_TOPIC: &str = "/vservo/features";
/// Topic of the task errors.
pub const TASK_ERROR_TOPIC: &str = "/vservo/task_error";
/// Topic of the frame at the taught poses.
pub const TAUGHT_TOPIC: &str = "/vservo/taught/image_raw";

/// The camera-frame topic of a camera id and compression.
pub fn image_topic(camera_id: &str, compression: FrameCompression) -> String {
    match compression {
        FrameCompression::Raw => format!("/{camera_id}/image_raw"),
        _ => format!("/{camera_id}/image/compressed"),
    }
}

/// The joint-command topic of an arm.
pub fn command_topic(side: &str) -> String {
    format!("/vservo/{side}/joint_commands")
}

/// The joint-state topic of an arm.
pub fn joint_state_topic(side: &str) -> String {
    format!("/vservo/{side}/joint_states")
}

/// Joint names of an arm, as recorded (`left_joint_1` ... `left_joint_7`).
pub fn joint_names(side: &str, dof: usize) -> Vec<String> {
    (1..=dof).map(|j| format!("{side}_joint_{j}")).collect()
}

/// Where and how to record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordOptions {
    /// Output file.
    pub path: PathBuf,
    /// Frame compression (raw frames are bit-exact; PNG too; JPEG is lossy).
    pub frames: FrameCompression,
    /// Also stream every message to this live view.
    pub live: Option<LiveLink>,
    /// Stream to `live` only: no file is written (`path` is not used).
    pub live_only: bool,
}

pub fn json_schema(title: &str) -> serde_json::Value {
    serde_json::json!({
        "title": title,
        "type": "object",
        "properties": {
            "t_s": {"type": "number"},
            "step": {"type": "integer"},
            "arms": {"type": "array", "items": {"type": "object"}}
        }
    })
}

/// A colour per arm (current features) and for the references.
pub fn arm_color(k: usize) -> Color {
    match k {
        0 => Color::rgb8(40, 220, 40),
        _ => Color::rgb8(255, 150, 20),
    }
}

/// Foxglove draws in pixel coordinates whose origin is the top-left corner of the top-left
/// pixel; vservo's pixel coordinates put the centre of that pixel at (0, 0): add half a pixel.
pub fn to_foxglove(u_px: f64, v_px: f64) -> [f64; 2] {
    [u_px + 0.5, v_px + 0.5]
}

pub fn pairs(flat: &[f64]) -> Vec<[f64; 2]> {
    flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

/// What a recording's metadata record (`vservo.run`) and `scenario.json` attachment describe.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// `pre-align`, `plug-socket`, `cup-lid`, `peg-in-hole`, `run`.
    pub demo: String,
    /// Trial seed.
    pub seed: u64,
    /// The scenario as JSON.
    pub scenario_json: String,
    /// More metadata entries (robot URL, method...).
    pub extra: BTreeMap<String, String>,
}

/// One camera of a recording and its topics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedCamera {
    /// Camera id (`head_left`, `right_forearm`, `magazine`).
    pub id: String,
    /// Frame topic ([`image_topic`]).
    pub image_topic: String,
    /// `/<id>/camera_info`.
    pub info_topic: String,
    /// `/<id>/annotations`.
    pub annotations_topic: String,
}

/// The joint state and command of one arm at a step.
#[derive(Debug, Clone, Copy)]
pub struct JointSample<'a> {
    /// Arm name (`left`, `right`, `kr210`): topics `/vservo/<side>/joint_states` and
    /// `/vservo/<side>/joint_commands`, joint names `<side>_joint_<j>`.
    pub side: &'a str,
    /// Joint positions at the frame, rad.
    pub q_rad: &'a [f64],
    /// Joint velocities commanded after the frame, rad/s.
    pub qdot_rad_s: &'a [f64],
}

/// Everything recorded for one control step, all at `t_ns` (simulation clock).
#[derive(Debug, Clone)]
pub struct StepPayload<'a> {
    /// Log time, ns.
    pub t_ns: u64,
    /// Frames by camera index (the order given to [`Recorder::create`]).
    pub frames: Vec<(usize, &'a Frame)>,
    /// Annotations by camera index.
    pub annotations: Vec<(usize, ImageAnnotations)>,
    /// `/vservo/features` message (JSON object).
    pub features: serde_json::Value,
    /// `/vservo/task_error` message (JSON object).
    pub task_error: serde_json::Value,
    /// Joint states and commands of every arm.
    pub joints: Vec<JointSample<'a>>,
}

/// An MCAP recording of a run with any number of cameras: metadata, camera calibrations, and
/// per step frames, annotations, features, task errors, joint states and commands
/// ([`StepPayload`]). Every demo's recorder is built on it.
pub struct Recorder {
    /// `None`: live only.
    w: Option<McapWriter>,
    live: Option<LiveLink>,
    compression: FrameCompression,
    cameras: Vec<RecordedCamera>,
    features_schema: SchemaSpec,
    error_schema: SchemaSpec,
    annotations_schema: SchemaSpec,
    joint_state_schema: SchemaSpec,
}

/// The `sensor_msgs/CameraInfo` of a camera model (plumb-bob distortion).
pub fn camera_info(camera: &Camera, camera_id: &str, stamp_ns: u64) -> CameraInfo {
    let c = camera;
    let d = &c.distortion;
    CameraInfo {
        header: Header {
            stamp_ns,
            frame_id: camera_id.to_string(),
        },
        height: c.height_px,
        width: c.width_px,
        distortion_model: "plumb_bob".into(),
        d: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
        k: [c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

impl Recorder {
    /// Create the file: the `vservo.run` metadata record (demo, seed, scenario, image topics,
    /// frame compression, version) and the scenario as the attachment `scenario.json`.
    /// `camera_ids` fixes the camera indices of [`StepPayload`].
    pub fn create(opts: &RecordOptions, info: &RunInfo, camera_ids: &[&str]) -> Result<Self> {
        anyhow::ensure!(
            !opts.live_only || opts.live.is_some(),
            "recording: live only, but no live view"
        );
        let cameras: Vec<RecordedCamera> = camera_ids
            .iter()
            .map(|id| RecordedCamera {
                id: id.to_string(),
                image_topic: image_topic(id, opts.frames),
                info_topic: format!("/{id}/camera_info"),
                annotations_topic: format!("/{id}/annotations"),
            })
            .collect();
        let mut meta = info.extra.clone();
        meta.insert("demo".into(), info.demo.clone());
        meta.insert("seed".into(), info.seed.to_string());
        meta.insert("scenario".into(), info.scenario_json.clone());
        if let Some(c) = cameras.first() {
            meta.insert("image_topic".into(), c.image_topic.clone());
        }
        meta.insert(
            "image_topics".into(),
            cameras
                .iter()
                .map(|c| c.image_topic.as_str())
                .collect::<Vec<_>>()
                .join(","),
        );
        meta.insert(
            "frame_compression".into(),
            format!("{:?}", opts.frames).to_lowercase(),
        );
        meta.insert("vservo_version".into(), env!("CARGO_PKG_VERSION").into());
        let w = if opts.live_only {
            None
        } else {
            if let Some(dir) = opts.path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("{}: cannot create", dir.display()))?;
            }
            let mut w = McapWriter::create(&opts.path)?;
            w.metadata(RUN_METADATA, meta)?;
            w.attach(
                "scenario.json",
                "application/json",
                info.scenario_json.as_bytes(),
                0,
            )?;
            Some(w)
        };
        Ok(Self {
            w,
            live: opts.live.clone(),
            compression: opts.frames,
            cameras,
            features_schema: SchemaSpec::json("vservo.Features", &json_schema("vservo.Features")),
            error_schema: SchemaSpec::json("vservo.TaskError", &json_schema("vservo.TaskError")),
            annotations_schema: annotations_schema()?,
            joint_state_schema: joint_state_schema()?,
        })
    }

    /// The cameras, in index order.
    pub fn cameras(&self) -> &[RecordedCamera] {
        &self.cameras
    }

    /// Camera `cam`, or an error naming the index.
    fn camera(&self, cam: usize) -> Result<&RecordedCamera> {
        self.cameras
            .get(cam)
            .with_context(|| format!("recording: no camera {cam}"))
    }

    /// Write the calibration of camera `cam` at `t_ns`.
    pub fn camera_info(&mut self, cam: usize, camera: &Camera, t_ns: u64) -> Result<()> {
        let c = self.camera(cam)?.clone();
        let info = camera_info(camera, &c.id, t_ns);
        if let Some(w) = self.w.as_mut() {
            w.write_camera_info(&c.info_topic, &info, t_ns)?;
        }
        if let Some(l) = &self.live {
            l.camera_info(&c.info_topic, &info, t_ns)?;
        }
        Ok(())
    }

    /// Record one step (on the live view: one step, see [`LiveLink::end_step`]).
    pub fn record(&mut self, p: &StepPayload<'_>) -> Result<()> {
        let t = p.t_ns;
        for (cam, frame) in &p.frames {
            let topic = self.camera(*cam)?.image_topic.clone();
            if let Some(w) = self.w.as_mut() {
                let mut f = (*frame).clone();
                f.stamp_ns = t;
                w.write_frame(&topic, &f, self.compression)?;
            }
            if let Some(l) = &self.live {
                l.frame(&topic, frame, t, false)?;
            }
        }
        for (cam, ann) in &p.annotations {
            let topic = self.camera(*cam)?.annotations_topic.clone();
            if let Some(w) = self.w.as_mut() {
                w.write_annotations(&topic, ann, t)?;
            }
            if let Some(l) = &self.live {
                l.message(&topic, &self.annotations_schema, t, || ann.encode())?;
            }
        }
        for j in &p.joints {
            let names = joint_names(j.side, j.q_rad.len().max(j.qdot_rad_s.len()));
            let header = Header {
                stamp_ns: t,
                frame_id: String::new(),
            };
            let state = JointState {
                header: header.clone(),
                name: names.clone(),
                position: j.q_rad.to_vec(),
                ..Default::default()
            };
            let command = JointState {
                header,
                name: names,
                velocity: j.qdot_rad_s.to_vec(),
                ..Default::default()
            };
            for (topic, js) in [
                (joint_state_topic(j.side), state),
                (command_topic(j.side), command),
            ] {
                if let Some(w) = self.w.as_mut() {
                    w.write_joint_state(&topic, &js, t)?;
                }
                if let Some(l) = &self.live {
                    l.message(&topic, &self.joint_state_schema, t, || js.encode())?;
                }
            }
        }
        for (topic, schema, value) in [
            (FEATURES_TOPIC, &self.features_schema, &p.features),
            (TASK_ERROR_TOPIC, &self.error_schema, &p.task_error),
        ] {
            if let Some(w) = self.w.as_mut() {
                w.write_json(topic, schema, value, t)?;
            }
            if let Some(l) = &self.live {
                l.message(topic, schema, t, || value.to_string().into_bytes())?;
            }
        }
        if let Some(l) = &self.live {
            l.end_step()?;
        }
        Ok(())
    }

    /// A frame outside [`StepPayload`] (the taught frame), stored raw; latched on the live
    /// view.
    pub fn frame(&mut self, topic: &str, frame: &Frame) -> Result<()> {
        if let Some(w) = self.w.as_mut() {
            w.write_frame(topic, frame, FrameCompression::Raw)?;
        }
        if let Some(l) = &self.live {
            l.frame(topic, frame, frame.stamp_ns, true)?;
        }
        Ok(())
    }

    /// Write the summary and close the file (the live view goes on until its owner finishes
    /// it).
    pub fn finish(self) -> Result<()> {
        if let Some(w) = self.w {
            w.finish()?;
        }
        Ok(())
    }
}

fn annotations_schema() -> Result<SchemaSpec> {
    SchemaSpec::known(vservo_datasets::mcap::foxglove::IMAGE_ANNOTATIONS)
        .context("recording: no schema foxglove.ImageAnnotations")
}

fn joint_state_schema() -> Result<SchemaSpec> {
    SchemaSpec::known(vservo_datasets::mcap::ros2::JOINT_STATE)
        .context("recording: no schema sensor_msgs/msg/JointState")
}

/// A text annotation on a translucent black background.
pub fn text(stamp_ns: u64, position: [f64; 2], text: String, color: Color) -> TextAnnotation {
    TextAnnotation {
        stamp_ns,
        position,
        text,
        font_size: 14.0,
        text_color: color,
        background_color: Color {
            a: 0.6,
            ..Color::default()
        },
    }
}

/// Clip the infinite line through `p` with direction `d` to the image `[0, w] × [0, h]`
/// (Liang–Barsky); `None` when the line misses the image.
pub fn clip_line(p: [f64; 2], d: [f64; 2], w: f64, h: f64) -> Option<[[f64; 2]; 2]> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (pk, dk, max) in [(p[0], d[0], w), (p[1], d[1], h)] {
        if dk.abs() < 1e-12 {
            if pk < 0.0 || pk > max {
                return None;
            }
            continue;
        }
        let (a, b) = ((0.0 - pk) / dk, (max - pk) / dk);
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
    }
    (lo.is_finite() && hi.is_finite() && lo <= hi).then(|| {
        [
            [p[0] + lo * d[0], p[1] + lo * d[1]],
            [p[0] + hi * d[0], p[1] + hi * d[1]],
        ]
    })
}
