//! The peg-in-hole scenario.

#[allow(unused_imports)]
use super::*;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use vservo_control::uncalibrated::UncalibratedConfig;
use vservo_datasets::peg_in_hole::PegInHoleLayout;

/// The scenario: layout, servo settings, errors drawn per trial, rendering.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PegInHoleScenario {
    /// Scenario name.
    pub name: String,
    /// Magazine, probe and plate.
    pub layout: PegInHoleLayout,
    /// The uncalibrated alignment.
    pub servo: UncalibratedConfig,
    /// Control period = camera frame period, seconds.
    pub dt_s: f64,
    /// Frame budget of phase 2 (per method).
    pub max_servo_steps: usize,
    /// The approach pose of phase 1: `O_m` retracted this far along the rod axis, metres.
    pub approach_retract_m: f64,
    /// ... and turned about the tip by this rotation vector (world frame), degrees.
    pub approach_rotation_deg: [f64; 3],
    /// Largest relative error of each intrinsic of the coarse calibration (our choice: 10 %;
    /// the paper says only "coarse camera calibration" and gives no bound).
    pub intrinsics_error_max: f64,
    /// Largest camera position error of the coarse calibration, metres (our choice: 20 mm;
    /// no bound in the paper).
    pub camera_position_error_max_m: f64,
    /// Largest camera rotation error of the coarse calibration, degrees (our choice: 3°; no
    /// bound in the paper).
    pub camera_rotation_error_max_deg: f64,
    /// Largest tool error across the rod axis, per axis (x, y of the rod frame), metres: the
    /// true rod's end face is off the nominal tool (the TCP the controller's kinematics use) by
    /// a per-trial offset drawn uniformly within these bounds; the world renders and inserts
    /// the true rod, the controller keeps the nominal tool. Our choice, 2 mm: the seat of a
    /// 16 mm rod in its clamp (the paper gives no number; it says the rod deforms over time and
    /// rods with different parameters are used).
    pub tool_offset_lateral_max_m: f64,
    /// Largest tool error along the rod axis, metres. Our choice, 10 mm: how far the rod sits
    /// in its clamp, wear of the tip, and the thermal growth of a 1.5 m steel rod (about 9 mm
    /// at 500 K above the temperature it was measured at). The tool's rotation is not
    /// perturbed: the paper's vanishing point is the image of the end-effector z axis, so the
    /// rod axis is the tool's z axis by its definition.
    pub tool_offset_axial_max_m: f64,
    /// Anti-aliasing of the renderer (n × n samples at edges).
    pub supersample: u32,
    /// Image noise, grey levels.
    pub noise_sigma_grey: f64,
    /// Gain λ of the classical IBVS comparison, 1/s.
    pub ibvs_gain: f64,
    /// PTP moves run at this fraction of the joint speed limits.
    pub ptp_speed_fraction: f64,
    /// Trials run on this many threads.
    pub threads: usize,
    /// The IBVS comparison runs on the first this many trials only (all when larger).
    pub ibvs_trials: usize,
}

impl Default for PegInHoleScenario {
    fn default() -> Self {
        Self {
            name: "peg-in-hole".into(),
            layout: PegInHoleLayout::default(),
            servo: UncalibratedConfig {
                max_linear_m_s: 0.03,
                max_angular_rad_s: 0.03,
                width_gain_per_s: 1.0,
                threshold_width_px: 0.005,
                width_switch_frames: 20,
                threshold_v_px: 20.0,
                vanishing_switch_frames: 20,
                estimate_tool: true,
                ..UncalibratedConfig::default()
            },
            dt_s: 0.05,
            max_servo_steps: 600,
            approach_retract_m: 0.03,
            approach_rotation_deg: [0.8, -0.6, 0.5],
            intrinsics_error_max: 0.10,
            camera_position_error_max_m: 0.02,
            camera_rotation_error_max_deg: 3.0,
            tool_offset_lateral_max_m: 0.002,
            tool_offset_axial_max_m: 0.010,
            supersample: 2,
            noise_sigma_grey: 1.0,
            ibvs_gain: 1.5,
            ptp_speed_fraction: 0.3,
            threads: 2,
            ibvs_trials: usize::MAX,
        }
    }
}

impl PegInHoleScenario {
    /// This scenario with the paper's printed forms (`vservo demo peg-in-hole --paper`): every
    /// deviation of docs/papers.md that has a setting turned off: no width term (and no width
    /// test), the instantaneous attitude switch `|Δy_v| < 1 px`, the camera parameters estimated
    /// with the printed regressors only (the tool taken as nominal: the lifted tool parameters
    /// are our extension). The paper's gains and the other thresholds are the defaults already
    /// and are set back to them. The name gets `-paper`.
    pub fn paper_exact(&self) -> Self {
        let mut s = self.clone();
        let paper = UncalibratedConfig::default();
        let v = &mut s.servo;
        v.attitude = paper.attitude;
        v.collinearity = paper.collinearity;
        v.longitudinal = paper.longitudinal;
        v.threshold_v_px = paper.threshold_v_px;
        v.vanishing_switch_frames = 1;
        v.threshold_transl_px = paper.threshold_transl_px;
        v.threshold_longitudinal_px = paper.threshold_longitudinal_px;
        v.width_gain_per_s = 0.0;
        v.width_switch_frames = 1;
        v.estimate_tool = false;
        crate::runtime::paper_name(&mut s.name);
        s
    }

    /// Reads a scenario JSON file (missing keys keep their defaults).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a peg-in-hole scenario", path.display()))
    }
}
