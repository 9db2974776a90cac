//! `run.mcap` of `vservo servo`, written by its own thread so that the control loop never waits
//! for the disk: the loop hands each step over a bounded queue and counts the steps it had to
//! drop when the writer fell behind. The topics are the recorder's ([`crate::runtime::recorder`]):
//! the camera frame (`/camera/image_raw`), its calibration, annotations (measured corners green,
//! desired corners orange, lines from each corner to its goal, the error as text), features and
//! task error (JSON), joint states and commands (`/vservo/robot/…`). Log times are the frames'
//! capture stamps.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use anyhow::{Context, Result};
use vservo_calib::{Camera, ImagePoint};
use vservo_datasets::mcap::foxglove::{Color, ImageAnnotations, PointsAnnotation, PointsType};
use vservo_datasets::mcap::FrameCompression;
use vservo_vision::Frame;

use crate::runtime::recorder::{
    arm_color, text, to_foxglove, JointSample, RecordOptions, Recorder, RunInfo, StepPayload,
};

/// The camera id of the recording's topics.
pub const CAMERA_ID: &str = "camera";
/// The arm name of the recording's joint topics.
pub const ARM: &str = "robot";

/// One control step to record.
#[derive(Debug, Clone)]
pub struct RecordStep {
    /// Capture stamp, ns.
    pub stamp_ns: u64,
    /// Camera frame id.
    pub frame_id: u64,
    /// The frame (none when the loop stepped without one, e.g. the stop after a missing frame).
    pub frame: Option<Frame>,
    /// Measured corners (none: the tag was not seen).
    pub corners: Option<Vec<ImagePoint>>,
    /// Joint positions, rad.
    pub q_rad: Vec<f64>,
    /// Command sent, rad/s.
    pub qdot_rad_s: Vec<f64>,
    /// Mean corner error, px (NaN when unseen).
    pub mean_error_px: f64,
    /// What the loop did (`servo`, `zero: target not seen`, ...).
    pub action: String,
}

/// What the writer did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Steps written.
    pub written: u64,
    /// Steps the loop dropped because the writer was behind.
    pub dropped: u64,
}

/// The recording thread; see the module doc.
pub struct ServoRecorder {
    tx: Option<SyncSender<RecordStep>>,
    thread: Option<JoinHandle<Result<u64>>>,
    dropped: u64,
}

/// Steps the queue holds before the loop drops them.
const QUEUE: usize = 64;

impl ServoRecorder {
    /// Creates `path` and starts the writer (which also streams to `live`). `desired` are the
    /// goal corners, drawn on every frame.
    pub fn start(
        path: &Path,
        task_toml: String,
        camera: &Camera,
        desired: Vec<ImagePoint>,
        link: &str,
        live: Option<crate::runtime::live::LiveLink>,
    ) -> Result<Self> {
        let mut extra = BTreeMap::new();
        extra.insert("robot".into(), link.to_string());
        let info = RunInfo {
            demo: "servo".into(),
            seed: 0,
            scenario_json: serde_json::json!({ "task_toml": task_toml }).to_string(),
            extra,
        };
        let rec = Recorder::create(
            &RecordOptions {
                path: path.to_path_buf(),
                frames: FrameCompression::Raw,
                live,
                live_only: false,
            },
            &info,
            &[CAMERA_ID],
        )
        .with_context(|| format!("{}: cannot record", path.display()))?;
        let (tx, rx) = sync_channel(QUEUE);
        let camera = camera.clone();
        let thread = std::thread::Builder::new()
            .name("servo-record".into())
            .spawn(move || write_loop(rec, rx, camera, desired))
            .context("start the recording thread")?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            dropped: 0,
        })
    }

    /// Hands a step to the writer; drops it (and counts it) when the queue is full.
    pub fn push(&mut self, step: RecordStep) {
        if let Some(tx) = &self.tx {
            match tx.try_send(step) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.dropped += 1
                }
            }
        }
    }

    /// Writes what is queued, closes the file (complete and readable), and says what was done.
    pub fn finish(mut self) -> Result<RecordStats> {
        self.tx.take();
        let written = match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the recording thread panicked")))?,
            None => 0,
        };
        Ok(RecordStats {
            written,
            dropped: self.dropped,
        })
    }
}

impl Drop for ServoRecorder {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn points(stamp_ns: u64, pts: &[ImagePoint], color: Color, size: f64) -> PointsAnnotation {
    PointsAnnotation {
        stamp_ns,
        kind: PointsType::Points,
        points: pts.iter().map(|p| to_foxglove(p.u_px, p.v_px)).collect(),
        outline_color: color,
        fill_color: color,
        thickness: size,
    }
}

fn write_loop(
    mut rec: Recorder,
    rx: Receiver<RecordStep>,
    camera: Camera,
    desired: Vec<ImagePoint>,
) -> Result<u64> {
    let mut written = 0u64;
    let mut info_written = false;
    let pair = |p: &ImagePoint| [p.u_px, p.v_px];
    while let Ok(s) = rx.recv() {
        let t = s.stamp_ns;
        if !info_written {
            rec.camera_info(0, &camera, t)?;
            info_written = true;
        }
        let mut ann = ImageAnnotations::default();
        ann.points
            .push(points(t, &desired, Color::rgb8(255, 150, 20), 6.0));
        if let Some(c) = &s.corners {
            ann.points.push(points(t, c, arm_color(0), 5.0));
            let mut lines = Vec::new();
            for (a, b) in c.iter().zip(&desired) {
                lines.push(to_foxglove(a.u_px, a.v_px));
                lines.push(to_foxglove(b.u_px, b.v_px));
            }
            ann.points.push(PointsAnnotation {
                stamp_ns: t,
                kind: PointsType::LineList,
                points: lines,
                outline_color: arm_color(0),
                fill_color: arm_color(0),
                thickness: 1.0,
            });
        }
        ann.texts.push(text(
            t,
            [10.0, 20.0],
            if s.mean_error_px.is_finite() {
                format!("{}: mean corner error {:.2} px", s.action, s.mean_error_px)
            } else {
                s.action.clone()
            },
            Color::rgb8(255, 255, 255),
        ));
        let features = serde_json::json!({
            "frame_id": s.frame_id,
            "s_px": s.corners.as_ref().map(|c| c.iter().map(pair).collect::<Vec<_>>()),
            "s_star_px": desired.iter().map(pair).collect::<Vec<_>>(),
        });
        let e: Option<Vec<[f64; 2]>> = s.corners.as_ref().map(|c| {
            c.iter()
                .zip(&desired)
                .map(|(a, b)| [a.u_px - b.u_px, a.v_px - b.v_px])
                .collect()
        });
        let task_error = serde_json::json!({
            "frame_id": s.frame_id,
            "e_px": e,
            "mean_error_px": if s.mean_error_px.is_finite() { Some(s.mean_error_px) } else { None },
            "action": s.action,
        });
        let frames: Vec<(usize, &Frame)> = s.frame.iter().map(|f| (0, f)).collect();
        rec.record(&StepPayload {
            t_ns: t,
            frames,
            annotations: vec![(0, ann)],
            features,
            task_error,
            joints: vec![JointSample {
                side: ARM,
                q_rad: &s.q_rad,
                qdot_rad_s: &s.qdot_rad_s,
            }],
        })?;
        written += 1;
    }
    rec.finish()?;
    Ok(written)
}
