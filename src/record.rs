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

    /// Camera `cam`, or an error naming the index.
    fn camera(&self, cam: usize) -> Result<&RecordedCamera> {
        self.cameras
            .get(cam)
            .with_context(|| format!("recording: no camera {cam}"))
    }

    /// Write the calibration of camera `cam` at `t_ns`.
    pub fn camera_info(&mut self, cam: usize, camera: &Camera, t_ns: u64) -> Result<()> {
        let c = self.camera(cam)?.clone();
        self.w
            .write_camera_info(&c.info_topic, &camera_info(camera, &c.id, t_ns), t_ns)?;
        Ok(())
    }

    /// Record one step.
    pub fn record(&mut self, p: &StepPayload<'_>) -> Result<()> {
        let t = p.t_ns;
        for (cam, frame) in &p.frames {
            let topic = self.camera(*cam)?.image_topic.clone();
            let mut f = (*frame).clone();
            f.stamp_ns = t;
            self.w.write_frame(&topic, &f, self.compression)?;
        }
        for (cam, ann) in &p.annotations {
            let topic = self.camera(*cam)?.annotations_topic.clone();
            self.w.write_annotations(&topic, ann, t)?;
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
        Self::create_with(
            opts,
            "pre-align",
            BTreeMap::new(),
            scenario,
            seed,
            lp,
            taught_frame,
        )
    }

    /// [`RunRecorder::create`] with another demo name (`run`) and more metadata entries.
    pub fn create_with<R>(
        opts: &RecordOptions,
        demo: &str,
        extra: BTreeMap<String, String>,
        scenario: &PreAlignScenario,
        seed: u64,
        lp: &PreAlignLoop<R>,
        taught_frame: &Frame,
    ) -> Result<Self> {
        let info = RunInfo {
            demo: demo.into(),
            seed,
            scenario_json: serde_json::to_string(scenario)?,
            extra,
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

/// Clip the infinite line through `p` with direction `d` to the image `[0, w] × [0, h]`
/// (Liang–Barsky); `None` when the line misses the image.
fn clip_line(p: [f64; 2], d: [f64; 2], w: f64, h: f64) -> Option<[[f64; 2]; 2]> {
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

/// The annotations of the step-2 features of one object in one camera: the centerline
/// `u cos θ + v sin θ = ρ` across the image, the terminal point `t = ρ ν + k d` (Eq. 39,
/// `ν = (cos θ, sin θ)`, `d = (−sin θ, cos θ)`) and the tip point `n`.
fn object_annotations(
    ann: &mut ImageAnnotations,
    t_ns: u64,
    f: &[f64; 5],
    size: (u32, u32),
    color: Color,
) {
    let [rho, theta, k, nu, nv] = *f;
    if !f.iter().all(|v| v.is_finite()) {
        return;
    }
    let (c, s) = (theta.cos(), theta.sin());
    let foot = [rho * c, rho * s];
    let d = [-s, c];
    if let Some([a, b]) = clip_line(foot, d, size.0 as f64, size.1 as f64) {
        ann.points.push(PointsAnnotation {
            stamp_ns: t_ns,
            kind: PointsType::LineList,
            points: vec![to_foxglove(a[0], a[1]), to_foxglove(b[0], b[1])],
            outline_color: color,
            fill_color: Color::default(),
            thickness: 1.5,
        });
    }
    let term = [foot[0] + k * d[0], foot[1] + k * d[1]];
    ann.points.push(PointsAnnotation {
        stamp_ns: t_ns,
        kind: PointsType::Points,
        points: vec![to_foxglove(term[0], term[1]), to_foxglove(nu, nv)],
        outline_color: color,
        fill_color: color,
        thickness: 6.0,
    });
}

/// Demo name of a full-task scenario's object pair.
pub fn full_task_demo_name(scenario: &crate::full_task::FullTaskScenario) -> &'static str {
    match scenario.pair {
        crate::full_task::ObjectPair::PlugSocket => "plug-socket",
        crate::full_task::ObjectPair::CupLid => "cup-lid",
    }
}

/// The step-1 recorder of `demo plug-socket` / `demo cup-lid`: cameras 0 = the fixed head
/// camera, 1 = the mobile camera; step 1 is recorded as `demo pre-align` records it, then
/// [`FullTaskRecorder`] goes on with step 2 in the same file.
pub fn full_task_step1(
    opts: &RecordOptions,
    scenario: &crate::full_task::FullTaskScenario,
    seed: u64,
    lp: &PreAlignLoop,
    taught_frame: &Frame,
) -> Result<RunRecorder> {
    let info = RunInfo {
        demo: full_task_demo_name(scenario).into(),
        seed,
        scenario_json: serde_json::to_string(scenario)?,
        extra: BTreeMap::new(),
    };
    let rec = Recorder::create(
        opts,
        &info,
        &[
            scenario.step1.camera.id.as_str(),
            scenario.mobile.id.as_str(),
        ],
    )
    .with_context(|| format!("recording {}", opts.path.display()))?;
    RunRecorder::start(rec, lp, taught_frame)
}

/// Step 2 of a full-task recording: both cameras' frames
/// ([`crate::full_task::AlignLoop::last_frames`]), the plug's and socket's lines, terminal and
/// tip points drawn on each, the 10-entry task error (Eq. 29) and the scaled sub-task errors,
/// both arms' joint states, the right arm's command (the left arm is held: zero command).
pub struct FullTaskRecorder {
    rec: Recorder,
    step1_steps: usize,
}

impl FullTaskRecorder {
    /// Continue the step-1 recording with step 2: the mobile camera's calibration at the start
    /// of step 2.
    pub fn start(step1: RunRecorder, al: &crate::full_task::AlignLoop) -> Result<Self> {
        let mut rec = step1.into_recorder();
        rec.camera_info(1, &al.mobile_camera, (al.start_s * 1e9) as u64)?;
        Ok(Self {
            rec,
            step1_steps: al.world.step_count,
        })
    }

    /// Record the step `al` just did (`q_before`: the joints at its frames).
    pub fn record_step(
        &mut self,
        al: &crate::full_task::AlignLoop,
        q_before: &[nalgebra::DVector<f64>],
        r: &crate::full_task::AlignRecord,
    ) -> Result<()> {
        let (ff, fm) = al
            .last_frames
            .as_ref()
            .context("recording step 2: the step kept no frames")?;
        let t = ff.stamp_ns;
        let names = ["plug_mobile", "socket_mobile", "plug_fixed", "socket_fixed"];
        let plug = Color::rgb8(40, 220, 40);
        let socket = Color::rgb8(255, 150, 20);
        let mut anns = Vec::new();
        for (cam, frame) in [(0usize, ff), (1, fm)] {
            let size = frame.image.dimensions();
            let (p, s) = if cam == 0 { (2, 3) } else { (0, 1) };
            let mut ann = ImageAnnotations::default();
            object_annotations(&mut ann, t, &r.features[p], size, plug);
            object_annotations(&mut ann, t, &r.features[s], size, socket);
            ann.texts.push(text(
                t,
                [10.0, 20.0],
                format!(
                    "step 2 [{}] scaled errors {:.2} {:.2} {:.2} {:.2}",
                    r.active.join(", "),
                    r.scaled_errors[0],
                    r.scaled_errors[1],
                    r.scaled_errors[2],
                    r.scaled_errors[3]
                ),
                Color::rgb8(255, 255, 255),
            ));
            anns.push((cam, ann));
        }
        let step = self.step1_steps + al.steps - 1;
        let mut features = serde_json::Map::new();
        for (n, f) in names.iter().zip(&r.features) {
            features.insert(n.to_string(), serde_json::json!(f));
        }
        let zero: Vec<Vec<f64>> = q_before.iter().map(|q| vec![0.0; q.len()]).collect();
        let sides: Vec<&str> = al.world.arms.iter().map(|a| a.side.name()).collect();
        let q: Vec<Vec<f64>> = q_before
            .iter()
            .map(|q| q.iter().copied().collect())
            .collect();
        let joints = sides
            .iter()
            .enumerate()
            .map(|(k, side)| JointSample {
                side,
                q_rad: &q[k],
                qdot_rad_s: if *side == "right" {
                    &r.qdot_rad_s
                } else {
                    &zero[k]
                },
            })
            .collect();
        self.rec.record(&StepPayload {
            t_ns: t,
            frames: vec![(0, ff), (1, fm)],
            annotations: anns,
            features: serde_json::json!({
                "phase": "step2", "t_s": r.t_s, "step": step,
                "frame_index": al.world.step_count + al.steps,
                "active": r.active, "objects": features,
                "relative_position_mm": r.relative_position_mm,
                "relative_orientation_deg": r.relative_orientation_deg,
            }),
            task_error: serde_json::json!({
                "phase": "step2", "t_s": r.t_s, "step": step, "error": r.error,
                "scaled_errors": r.scaled_errors,
            }),
            joints,
        })
    }

    /// Write the summary and close the file.
    pub fn finish(self) -> Result<()> {
        self.rec.finish()
    }
}

/// A `demo peg-in-hole` recording (the first trial's adaptive method, phase 2): the 2592 × 2048
/// grey frames of the magazine camera, its calibration, the rod features (the two edge
/// segments, the end-face segment, the contour points `y_p1`, `y_p2` (Eq. 9) and the vanishing
/// point `y_v` (Eq. 8)) as features and annotations, the phase errors, the KR210's joint
/// states and joint-velocity commands.
pub struct PegRecorder {
    rec: Recorder,
}

fn image_point(p: &vservo_calib::ImagePoint) -> [f64; 2] {
    [p.u_px, p.v_px]
}

impl PegRecorder {
    /// Create the file: metadata, scenario, the camera calibration at t = 0.
    pub fn create(
        opts: &RecordOptions,
        scenario: &crate::peg_in_hole::PegInHoleScenario,
        seed: u64,
        camera: &Camera,
    ) -> Result<Self> {
        let info = RunInfo {
            demo: "peg-in-hole".into(),
            seed,
            scenario_json: serde_json::to_string(scenario)?,
            extra: [("method".to_string(), "adaptive".to_string())].into(),
        };
        let mut rec = Recorder::create(opts, &info, &["magazine"])
            .with_context(|| format!("recording {}", opts.path.display()))?;
        rec.camera_info(0, camera, 0)?;
        Ok(Self { rec })
    }

    /// Record one phase-2 step: its frame, what the tracker saw, the step record and the joint
    /// velocities commanded after it.
    pub fn record_step(
        &mut self,
        step: usize,
        frame: &Frame,
        tracked: &vservo_vision::Tracked<vservo_vision::RodFeatures>,
        r: &crate::peg_in_hole::StepRecord,
        qdot_rad_s: &[f64],
    ) -> Result<()> {
        let t = frame.stamp_ns;
        let mut ann = ImageAnnotations::default();
        let green = Color::rgb8(40, 220, 40);
        let features = match tracked {
            vservo_vision::Tracked::Tracked(f) => {
                let mut lines = Vec::new();
                for l in f.edges.iter().chain(std::iter::once(&f.end_face)) {
                    for p in &l.extremities {
                        lines.push(to_foxglove(p.u_px, p.v_px));
                    }
                }
                ann.points.push(PointsAnnotation {
                    stamp_ns: t,
                    kind: PointsType::LineList,
                    points: lines,
                    outline_color: Color::rgb8(255, 255, 0),
                    fill_color: Color::default(),
                    thickness: 3.0,
                });
                let mut pts: Vec<[f64; 2]> = f
                    .contour_points
                    .iter()
                    .map(|p| to_foxglove(p.u_px, p.v_px))
                    .collect();
                let vp = f.vanishing.point.filter(|_| !f.vanishing.at_infinity);
                let (w, h) = frame.image.dimensions();
                let size = (w as f64, h as f64);
                if let Some(v) = vp
                    .filter(|v| (0.0..size.0).contains(&v.u_px) && (0.0..size.1).contains(&v.v_px))
                {
                    pts.push(to_foxglove(v.u_px, v.v_px));
                }
                ann.points.push(PointsAnnotation {
                    stamp_ns: t,
                    kind: PointsType::Points,
                    points: pts,
                    outline_color: green,
                    fill_color: green,
                    thickness: 12.0,
                });
                let seg = |l: &vservo_vision::MeLine| {
                    serde_json::json!({
                        "extremities_px": [image_point(&l.extremities[0]), image_point(&l.extremities[1])],
                        "sites": l.sites,
                    })
                };
                serde_json::json!({
                    "tracked": true,
                    "contour_px": [image_point(&f.contour_points[0]), image_point(&f.contour_points[1])],
                    "vanishing_px": vp.map(|v| image_point(&v)),
                    "vanishing_direction": f.vanishing.direction,
                    "edges": [seg(&f.edges[0]), seg(&f.edges[1])],
                    "end_face": seg(&f.end_face),
                })
            }
            vservo_vision::Tracked::Lost { reason } => {
                serde_json::json!({"tracked": false, "lost": reason.to_string()})
            }
        };
        ann.texts.push(text(
            t,
            [20.0, 40.0],
            format!(
                "{}: |dy_v| {:.2} px, collinearity {:.2} px, longitudinal {:.2} px",
                r.phase, r.vanishing_error_px, r.translation_error_px, r.longitudinal_error_px
            ),
            Color::rgb8(255, 255, 255),
        ));
        self.rec.record(&StepPayload {
            t_ns: t,
            frames: vec![(0, frame)],
            annotations: vec![(0, ann)],
            features: serde_json::json!({
                "t_s": r.t_s, "step": step, "phase": r.phase, "rod": features,
            }),
            task_error: serde_json::json!({
                "t_s": r.t_s, "step": step, "phase": r.phase,
                "vanishing_error_px": r.vanishing_error_px,
                "translation_error_px": r.translation_error_px,
                "longitudinal_error_px": r.longitudinal_error_px,
                "lyapunov": r.lyapunov, "parameter_error": r.parameter_error,
                "tip_error_mm": r.tip_error_mm, "twist": r.twist,
            }),
            joints: vec![JointSample {
                side: "kr210",
                q_rad: &r.q_rad,
                qdot_rad_s,
            }],
        })
    }

    /// Write the summary and close the file.
    pub fn finish(self) -> Result<()> {
        self.rec.finish()
    }
}
