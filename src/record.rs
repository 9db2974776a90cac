//! Recording a `vservo demo pre-align` run as MCAP (`run.mcap` in the run folder): every camera
//! frame, the camera calibration, the tracked features, `foxglove.ImageAnnotations` drawing them
//! over the image, the task errors, the joint states and the joint-velocity commands, all logged
//! at the simulation time of their frame. The scenario and the seed are stored as a metadata
//! record (and the scenario also as an attachment), so [`crate::replay`] can rebuild the loop.
//!
//! Topics (`<cam>` is the scenario's camera id):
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

use crate::pre_align::{PreAlignLoop, StepRecord};
use crate::scenario::PreAlignScenario;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use vservo_calib::Camera;
use vservo_datasets::mcap::foxglove::{
    Color, ImageAnnotations, PointsAnnotation, PointsType, TextAnnotation,
};
use vservo_datasets::mcap::ros2::{CameraInfo, Header, JointState};
use vservo_datasets::mcap::{FrameCompression, McapWriter, SchemaSpec};
use vservo_vision::Frame;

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
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// Output file.
    pub path: PathBuf,
    /// Frame compression (raw frames are bit-exact; PNG too; JPEG is lossy).
    pub frames: FrameCompression,
}

fn json_schema(title: &str) -> serde_json::Value {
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
fn arm_color(k: usize) -> Color {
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

fn pairs(flat: &[f64]) -> Vec<[f64; 2]> {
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
    w: McapWriter,
    compression: FrameCompression,
    cameras: Vec<RecordedCamera>,
    features_schema: SchemaSpec,
    error_schema: SchemaSpec,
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
        if let Some(dir) = opts.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create", dir.display()))?;
        }
        let mut w = McapWriter::create(&opts.path)?;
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
        w.metadata(RUN_METADATA, meta)?;
        w.attach(
            "scenario.json",
            "application/json",
            info.scenario_json.as_bytes(),
            0,
        )?;
        Ok(Self {
            w,
            compression: opts.frames,
            cameras,
            features_schema: SchemaSpec::json("vservo.Features", &json_schema("vservo.Features")),
            error_schema: SchemaSpec::json("vservo.TaskError", &json_schema("vservo.TaskError")),
        })
    }

    /// The cameras, in index order.
    pub fn cameras(&self) -> &[RecordedCamera] {
        &self.cameras
    }

    /// Write the calibration of camera `cam` at `t_ns`.
    pub fn camera_info(&mut self, cam: usize, camera: &Camera, t_ns: u64) -> Result<()> {
        let c = self
            .cameras
            .get(cam)
            .with_context(|| format!("recording: no camera {cam}"))?
            .clone();
        self.w
            .write_camera_info(&c.info_topic, &camera_info(camera, &c.id, t_ns), t_ns)?;
        Ok(())
    }

    /// Record one step.
    pub fn record(&mut self, p: &StepPayload<'_>) -> Result<()> {
        let t = p.t_ns;
        for (cam, frame) in &p.frames {
            let topic = &self
                .cameras
                .get(*cam)
                .with_context(|| format!("recording: no camera {cam}"))?
                .image_topic;
            let mut f = (*frame).clone();
            f.stamp_ns = t;
            self.w.write_frame(topic, &f, self.compression)?;
        }
        for (cam, ann) in &p.annotations {
            let topic = &self
                .cameras
                .get(*cam)
                .with_context(|| format!("recording: no camera {cam}"))?
                .annotations_topic;
            self.w.write_annotations(topic, ann, t)?;
        }
        for j in &p.joints {
            let names = joint_names(j.side, j.q_rad.len().max(j.qdot_rad_s.len()));
            let header = Header {
                stamp_ns: t,
                frame_id: String::new(),
            };
            self.w.write_joint_state(
                &joint_state_topic(j.side),
                &JointState {
                    header: header.clone(),
                    name: names.clone(),
                    position: j.q_rad.to_vec(),
                    ..Default::default()
                },
                t,
            )?;
            self.w.write_joint_state(
                &command_topic(j.side),
                &JointState {
                    header,
                    name: names,
                    velocity: j.qdot_rad_s.to_vec(),
                    ..Default::default()
                },
                t,
            )?;
        }
        self.w
            .write_json(FEATURES_TOPIC, &self.features_schema, &p.features, t)?;
        self.w
            .write_json(TASK_ERROR_TOPIC, &self.error_schema, &p.task_error, t)?;
        Ok(())
    }

    /// The writer, for messages outside [`StepPayload`] (the taught frame).
    pub fn writer(&mut self) -> &mut McapWriter {
        &mut self.w
    }

    /// Write the summary and close the file.
    pub fn finish(self) -> Result<()> {
        Ok(self.w.finish()?)
    }
}

/// A `demo pre-align` / `vservo run` recording (see the module doc), on a [`Recorder`] with one
/// camera.
pub struct RunRecorder {
    rec: Recorder,
    sides: Vec<String>,
}

impl RunRecorder {
    /// Start recording: metadata (scenario, seed), the scenario as an attachment, the camera
    /// calibration and the taught frame at t = 0.
    pub fn create<R>(
        opts: &RecordOptions,
        scenario: &PreAlignScenario,
        seed: u64,
        lp: &PreAlignLoop<R>,
        taught_frame: &Frame,
    ) -> Result<Self> {
        let info = RunInfo {
            demo: "pre-align".into(),
            seed,
            scenario_json: serde_json::to_string(scenario)?,
            extra: BTreeMap::new(),
        };
        let rec = Recorder::create(opts, &info, &[scenario.camera.id.as_str()])?;
        Self::start(rec, lp, taught_frame)
    }

    /// Continue `rec` (camera 0 = the loop's fixed camera) with a pre-alignment loop: the
    /// camera calibration and the taught frame at t = 0.
    pub fn start<R>(mut rec: Recorder, lp: &PreAlignLoop<R>, taught_frame: &Frame) -> Result<Self> {
        rec.camera_info(0, &lp.camera, 0)?;
        let mut taught = taught_frame.clone();
        taught.stamp_ns = 0;
        rec.writer()
            .write_frame(TAUGHT_TOPIC, &taught, FrameCompression::Raw)?;
        Ok(Self {
            rec,
            sides: lp.arms.iter().map(|a| a.side.name().to_string()).collect(),
        })
    }

    /// Record one step: the frame it processed and what it did, at the frame's stamp.
    pub fn record_step(&mut self, step: usize, frame: &Frame, rec: &StepRecord) -> Result<()> {
        let t = frame.stamp_ns;
        let mut ann = ImageAnnotations::default();
        let mut features = Vec::new();
        let mut errors = Vec::new();
        let sides: Vec<String> = (0..rec.arms.len())
            .map(|k| {
                self.sides
                    .get(k)
                    .cloned()
                    .unwrap_or_else(|| format!("arm{k}"))
            })
            .collect();
        for (k, a) in rec.arms.iter().enumerate() {
            let side = &sides[k];
            let cur = pairs(&a.s_px);
            let tracked: Vec<[f64; 2]> = cur
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| to_foxglove(p[0], p[1]))
                .collect();
            ann.points.push(PointsAnnotation {
                stamp_ns: t,
                kind: PointsType::Points,
                points: tracked,
                outline_color: arm_color(k),
                fill_color: arm_color(k),
                thickness: 6.0,
            });
            ann.points.push(PointsAnnotation {
                stamp_ns: t,
                kind: PointsType::Points,
                points: pairs(&a.s_star_px)
                    .iter()
                    .map(|p| to_foxglove(p[0], p[1]))
                    .collect(),
                outline_color: Color::rgb8(0, 160, 255),
                fill_color: Color::rgb8(0, 160, 255),
                thickness: 4.0,
            });
            let mut lines = Vec::new();
            for (c, r) in cur.iter().zip(pairs(&a.target_px)) {
                if c[0].is_finite() && c[1].is_finite() {
                    lines.push(to_foxglove(c[0], c[1]));
                    lines.push(to_foxglove(r[0], r[1]));
                }
            }
            ann.points.push(PointsAnnotation {
                stamp_ns: t,
                kind: PointsType::LineList,
                points: lines,
                outline_color: Color::rgb8(255, 255, 0),
                fill_color: Color::default(),
                thickness: 1.5,
            });
            let anchor = cur
                .iter()
                .find(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| to_foxglove(p[0] + 12.0, p[1] - 12.0))
                .unwrap_or([10.0, 20.0 + 20.0 * k as f64]);
            ann.texts.push(text(
                t,
                anchor,
                format!("{side}: max |e| = {:.2} px", a.max_error_px),
                arm_color(k),
            ));
            let e: Vec<f64> = a
                .s_px
                .iter()
                .zip(&a.target_px)
                .map(|(s, r)| s - r)
                .collect();
            features.push(serde_json::json!({
                "side": side, "s_px": a.s_px, "s_star_px": a.s_star_px, "target_px": a.target_px,
            }));
            errors.push(serde_json::json!({
                "side": side, "e_px": e, "error_norm_px": a.error_norm_px,
                "max_error_px": a.max_error_px, "target_max_error_px": a.target_max_error_px,
            }));
        }
        let joints = rec
            .arms
            .iter()
            .zip(&sides)
            .map(|(a, side)| JointSample {
                side,
                q_rad: &a.q_rad,
                qdot_rad_s: &a.qdot_rad_s,
            })
            .collect();
        self.rec.record(&StepPayload {
            t_ns: t,
            frames: vec![(0, frame)],
            annotations: vec![(0, ann)],
            features: serde_json::json!({"t_s": rec.t_s, "step": step, "waypoint": rec.waypoint, "arms": features}),
            task_error: serde_json::json!({"t_s": rec.t_s, "step": step, "arms": errors}),
            joints,
        })
    }

    /// The underlying recorder (the full task goes on recording step 2 into the same file).
    pub fn into_recorder(self) -> Recorder {
        self.rec
    }

    /// Write the summary and close the file.
    pub fn finish(self) -> Result<()> {
        self.rec.finish()
    }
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

/// The run description stored by [`RunRecorder::create`].
#[derive(Debug, Clone)]
pub struct RecordedRun {
    /// The scenario.
    pub scenario: PreAlignScenario,
    /// Its JSON as stored.
    pub scenario_json: String,
    /// The seed.
    pub seed: u64,
    /// The frame topic.
    pub image_topic: String,
}

/// Read the run description of a recording.
pub fn read_run_metadata(file: &vservo_datasets::mcap::McapFile) -> Result<RecordedRun> {
    let path: &Path = file.path();
    let meta = file.metadata()?;
    let (_, m) = meta
        .into_iter()
        .find(|(n, _)| n == RUN_METADATA)
        .with_context(|| {
            format!(
                "{}: no `{RUN_METADATA}` metadata record: not a vservo run recording",
                path.display()
            )
        })?;
    let get = |k: &str| {
        m.get(k)
            .cloned()
            .with_context(|| format!("{}: metadata `{RUN_METADATA}` has no `{k}`", path.display()))
    };
    if let Some(demo) = m
        .get("demo")
        .filter(|d| !matches!(d.as_str(), "pre-align" | "run"))
    {
        anyhow::bail!(
            "{}: a `{demo}` recording; replay rebuilds pre-alignment loops only (`demo pre-align`, `vservo run`)",
            path.display()
        );
    }
    let scenario_json = get("scenario")?;
    let scenario: PreAlignScenario = serde_json::from_str(&scenario_json)
        .map_err(|e| anyhow::anyhow!("{}: stored scenario: {e}", path.display()))?;
    let seed: u64 = get("seed")?
        .parse()
        .map_err(|e| anyhow::anyhow!("{}: stored seed: {e}", path.display()))?;
    Ok(RecordedRun {
        scenario,
        scenario_json,
        seed,
        image_topic: get("image_topic")?,
    })
}
