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

/// A run being recorded.
pub struct RunRecorder {
    w: McapWriter,
    image_topic: String,
    annotations_topic: String,
    compression: FrameCompression,
    sides: Vec<String>,
    dofs: Vec<usize>,
    features_schema: SchemaSpec,
    error_schema: SchemaSpec,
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
fn to_foxglove(u_px: f64, v_px: f64) -> [f64; 2] {
    [u_px + 0.5, v_px + 0.5]
}

fn pairs(flat: &[f64]) -> Vec<[f64; 2]> {
    flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

impl RunRecorder {
    /// Start recording: metadata (scenario, seed), the scenario as an attachment, the camera
    /// calibration and the taught frame at t = 0.
    pub fn create(
        opts: &RecordOptions,
        scenario: &PreAlignScenario,
        seed: u64,
        lp: &PreAlignLoop,
        taught_frame: &Frame,
    ) -> Result<Self> {
        if let Some(dir) = opts.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create", dir.display()))?;
        }
        let mut w = McapWriter::create(&opts.path)?;
        let scenario_json = serde_json::to_string(scenario)?;
        let cam_id = scenario.camera.id.clone();
        let image_topic = image_topic(&cam_id, opts.frames);
        let mut meta = BTreeMap::new();
        meta.insert("demo".into(), "pre-align".into());
        meta.insert("seed".into(), seed.to_string());
        meta.insert("scenario".into(), scenario_json.clone());
        meta.insert("image_topic".into(), image_topic.clone());
        meta.insert(
            "frame_compression".into(),
            format!("{:?}", opts.frames).to_lowercase(),
        );
        meta.insert("vservo_version".into(), env!("CARGO_PKG_VERSION").into());
        w.metadata(RUN_METADATA, meta)?;
        w.attach(
            "scenario.json",
            "application/json",
            scenario_json.as_bytes(),
            0,
        )?;
        let c = &lp.camera;
        let d = &c.distortion;
        let info = CameraInfo {
            header: Header {
                stamp_ns: 0,
                frame_id: cam_id.clone(),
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
        };
        w.write_camera_info(&format!("/{cam_id}/camera_info"), &info, 0)?;
        let mut taught = taught_frame.clone();
        taught.stamp_ns = 0;
        w.write_frame(TAUGHT_TOPIC, &taught, FrameCompression::Raw)?;
        Ok(Self {
            w,
            image_topic,
            annotations_topic: format!("/{cam_id}/annotations"),
            compression: opts.frames,
            sides: lp.arms.iter().map(|a| a.side.name().to_string()).collect(),
            dofs: lp.arms.iter().map(|a| a.taught_q.len()).collect(),
            features_schema: SchemaSpec::json("vservo.Features", &json_schema("vservo.Features")),
            error_schema: SchemaSpec::json("vservo.TaskError", &json_schema("vservo.TaskError")),
        })
    }

    /// Record one step: the frame it processed and what it did, at the frame's stamp.
    pub fn record_step(&mut self, step: usize, frame: &Frame, rec: &StepRecord) -> Result<()> {
        let t = frame.stamp_ns;
        self.w
            .write_frame(&self.image_topic, frame, self.compression)?;
        let mut ann = ImageAnnotations::default();
        let mut features = Vec::new();
        let mut errors = Vec::new();
        for (k, a) in rec.arms.iter().enumerate() {
            let side = self
                .sides
                .get(k)
                .cloned()
                .unwrap_or_else(|| format!("arm{k}"));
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
            ann.texts.push(TextAnnotation {
                stamp_ns: t,
                position: anchor,
                text: format!("{side}: max |e| = {:.2} px", a.max_error_px),
                font_size: 14.0,
                text_color: arm_color(k),
                background_color: Color {
                    a: 0.6,
                    ..Color::default()
                },
            });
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
            let dof = self.dofs.get(k).copied().unwrap_or(a.q_rad.len());
            let names = joint_names(&side, dof);
            let header = Header {
                stamp_ns: t,
                frame_id: String::new(),
            };
            self.w.write_joint_state(
                &joint_state_topic(&side),
                &JointState {
                    header: header.clone(),
                    name: names.clone(),
                    position: a.q_rad.clone(),
                    ..Default::default()
                },
                t,
            )?;
            self.w.write_joint_state(
                &command_topic(&side),
                &JointState {
                    header,
                    name: names,
                    velocity: a.qdot_rad_s.clone(),
                    ..Default::default()
                },
                t,
            )?;
        }
        self.w.write_annotations(&self.annotations_topic, &ann, t)?;
        let fs = self.features_schema.clone();
        self.w.write_json(
            FEATURES_TOPIC,
            &fs,
            &serde_json::json!({"t_s": rec.t_s, "step": step, "waypoint": rec.waypoint, "arms": features}),
            t,
        )?;
        let es = self.error_schema.clone();
        self.w.write_json(
            TASK_ERROR_TOPIC,
            &es,
            &serde_json::json!({"t_s": rec.t_s, "step": step, "arms": errors}),
            t,
        )?;
        Ok(())
    }

    /// Write the summary and close the file.
    pub fn finish(self) -> Result<()> {
        Ok(self.w.finish()?)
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
