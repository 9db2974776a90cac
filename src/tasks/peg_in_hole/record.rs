//! Recording a peg-in-hole run as MCAP.

#[allow(unused_imports)]
use super::*;
use crate::runtime::recorder::*;
use anyhow::{Context, Result};
use vservo_calib::Camera;
use vservo_datasets::mcap::foxglove::{Color, ImageAnnotations, PointsAnnotation, PointsType};
use vservo_vision::Frame;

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
        scenario: &crate::tasks::peg_in_hole::PegInHoleScenario,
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
        r: &crate::tasks::peg_in_hole::StepRecord,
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
