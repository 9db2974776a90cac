//! Recording a pre-alignment run (`demo pre-align`, `vservo run`) as MCAP.

#[allow(unused_imports)]
use super::*;
use crate::runtime::recorder::*;
use crate::tasks::pre_align::scenario::PreAlignScenario;
use crate::tasks::pre_align::{PreAlignLoop, StepRecord};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::Path;
use vservo_datasets::mcap::foxglove::{Color, ImageAnnotations, PointsAnnotation, PointsType};
use vservo_vision::Frame;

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
        rec.camera_info(0, &lp.world.camera, 0)?;
        let mut taught = taught_frame.clone();
        taught.stamp_ns = 0;
        rec.frame(TAUGHT_TOPIC, &taught)?;
        Ok(Self {
            rec,
            sides: lp
                .ctl
                .arms
                .iter()
                .map(|a| a.side.name().to_string())
                .collect(),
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
