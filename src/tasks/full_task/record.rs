//! Recording a full-task run (`demo plug-socket`, `demo cup-lid`) as MCAP.

#[allow(unused_imports)]
use super::*;
use crate::runtime::recorder::*;
use crate::tasks::pre_align::record::RunRecorder;
use crate::tasks::pre_align::PreAlignLoop;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use vservo_datasets::mcap::foxglove::{Color, ImageAnnotations, PointsAnnotation, PointsType};
use vservo_vision::Frame;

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
pub fn full_task_demo_name(scenario: &crate::tasks::full_task::FullTaskScenario) -> &'static str {
    match scenario.pair {
        crate::tasks::full_task::ObjectPair::PlugSocket => "plug-socket",
        crate::tasks::full_task::ObjectPair::CupLid => "cup-lid",
    }
}

/// The step-1 recorder of `demo plug-socket` / `demo cup-lid`: cameras 0 = the fixed head
/// camera, 1 = the mobile camera; step 1 is recorded as `demo pre-align` records it, then
/// [`FullTaskRecorder`] goes on with step 2 in the same file.
pub fn full_task_step1(
    opts: &RecordOptions,
    scenario: &crate::tasks::full_task::FullTaskScenario,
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
/// ([`crate::tasks::full_task::AlignLoop::last_frames`]), the plug's and socket's lines, terminal and
/// tip points drawn on each, the 10-entry task error (Eq. 29) and the scaled sub-task errors,
/// both arms' joint states, the right arm's command (the left arm is held: zero command).
pub struct FullTaskRecorder {
    rec: Recorder,
    step1_steps: usize,
}

impl FullTaskRecorder {
    /// Continue the step-1 recording with step 2: the mobile camera's calibration at the start
    /// of step 2.
    pub fn start(step1: RunRecorder, al: &crate::tasks::full_task::AlignLoop) -> Result<Self> {
        let mut rec = step1.into_recorder();
        rec.camera_info(1, &al.mobile_camera, (al.start_s * 1e9) as u64)?;
        Ok(Self {
            rec,
            step1_steps: al.pre.ctl.step_count,
        })
    }

    /// Record the step `al` just did (`q_before`: the joints at its frames).
    pub fn record_step(
        &mut self,
        al: &crate::tasks::full_task::AlignLoop,
        q_before: &[nalgebra::DVector<f64>],
        r: &crate::tasks::full_task::AlignRecord,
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
        let sides: Vec<&str> = al.pre.ctl.arms.iter().map(|a| a.side.name()).collect();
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
                "frame_index": al.pre.ctl.step_count + al.steps,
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
