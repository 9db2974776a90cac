//! The full-task scenario (plug-socket, cup-lid): step 1's scenario, the mobile camera, step 2's
//! thresholds and the deviations from the paper, each a field.

#[allow(unused_imports)]
use super::*;
use crate::tasks::pre_align::scenario::{PreAlignScenario, RelativeErrorSpec};
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use vservo_control::multitask::MultiTaskOptions;
use vservo_vision::ObjectParams;

/// The mobile camera: intrinsics and its mount on a link of the right arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MobileCameraSpec {
    /// Camera id.
    pub id: String,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Index into `SerialChain::link_poses` of the link carrying the camera (3: the forearm,
    /// moved by joints 1-4 of the right arm).
    pub link_index: usize,
    /// Optical centre at the taught pose, relative to the right tool origin, in base axes, m.
    pub eye_from_tool_base_m: [f64; 3],
}

impl Default for MobileCameraSpec {
    fn default() -> Self {
        Self {
            id: "right_forearm".into(),
            hfov_deg: 70.0,
            width_px: 640,
            height_px: 480,
            link_index: 3,
            eye_from_tool_base_m: [0.20, -0.10, 0.22],
        }
    }
}

/// The full plug-socket task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FullTaskScenario {
    /// Name written into the summary.
    pub name: String,
    /// Step 1 (and the world: arms, fixed camera, markers, start).
    pub step1: PreAlignScenario,
    /// The mobile camera.
    #[serde(default)]
    pub mobile: MobileCameraSpec,
    /// The objects (plug-socket or cup-lid; the right arm's object plays the plug's role).
    #[serde(default)]
    pub pair: ObjectPair,
    /// Spin of the plug about its axis, rad (puts its tip mark in view).
    pub plug_spin_rad: f64,
    /// Spin of the socket about its axis, rad.
    pub socket_spin_rad: f64,
    /// The multi-task law and the sub-task thresholds.
    #[serde(default)]
    pub multitask: MultiTaskOptions,
    /// Plug measurement.
    pub plug: ObjectParams,
    /// Socket measurement.
    pub socket: ObjectParams,
    /// Step 2 step budget.
    pub max_steps: usize,
    /// Step 2 is done when every sub-task is active and the mean error over the last
    /// `converged_steps` frames is within this many times the switching thresholds.
    pub done_scaled_error: f64,
    /// See `done_scaled_error`.
    pub converged_steps: usize,
    /// ... and the mean joint-velocity command of those frames is below this (Euclidean norm),
    /// rad/s: the loop has settled where the active sub-tasks' least-squares error is minimal
    /// (with ten rows and seven joints the error itself need not vanish). The mean command of
    /// a window is the net joint motion over it divided by its duration, so with measurement
    /// noise (the pose jitters) this must be larger (see `full_task_trials`).
    #[serde(default = "default_done_joint_speed")]
    pub done_joint_speed_rad_s: f64,
    /// Gain of the posture term in the right arm's self-motion during step 2, 1/s
    /// ([`hold_self_motion`]).
    #[serde(default = "default_self_motion_posture_gain")]
    pub self_motion_posture_gain: f64,
    /// Correct the step-2 error by the error the measurements are predicted to show at exact
    /// alignment ([`AlignLoop::predicted_error_at_alignment`]): the controller then regulates
    /// `e - e_aligned` to zero instead of `e`. Off, the loop stops where the biased rows
    /// balance (cup-lid: the terminal rows k are 1.3 / 2.0 px off at alignment).
    #[serde(default = "default_true")]
    pub correct_alignment_bias: bool,
    /// The error each step uses is the per-row median of the last `error_median_frames`
    /// measured errors (1: the current error only, the paper's law). The median drops
    /// single-frame outliers of a weakly seen feature and lowers the measurement noise the
    /// loop integrates, at a lag of (n - 1) / 2 frames. Not in the paper.
    #[serde(default = "default_one")]
    pub error_median_frames: usize,
    /// Lay the model's image of the tip marks' offset at alignment along and across the
    /// measured centerline of the still object, scaled by its measured / model end diameter
    /// ([`AlignLoop`]'s `camera_features`), instead of using the model's image of it as is.
    /// Off for cup-lid: the cup's end (its rim) is under the lid, so its end diameter is not
    /// measured where the model projects it, and with it on cup-lid seed 1 ended at -0.57 deg
    /// about x (off: -0.31 deg).
    #[serde(default = "default_true")]
    pub offset_in_measured_image: bool,
}

pub(super) fn default_one() -> usize {
    1
}

pub(super) fn default_true() -> bool {
    true
}

pub(super) fn default_self_motion_posture_gain() -> f64 {
    0.5
}

pub(super) fn default_done_joint_speed() -> f64 {
    1e-3
}

impl FullTaskScenario {
    /// The plug-socket task from the paper's initial error (section 6.2).
    pub fn plug_socket() -> Self {
        let mut s1 = PreAlignScenario::plug_socket();
        s1.name = "plug-socket-step1".into();
        // Socket (left) axis pointing to -y turned 10 deg towards +x; the plug (right) facing it
        // with a gap of about 50 mm and a pre-alignment offset of ~15 mm / ~8 deg, both found by
        // a scan of IK solutions well inside the joint limits (margins 0.5 rad).
        s1.arms[0].taught_tool_xyz_m = [0.45, 0.30, 1.00];
        s1.arms[0].taught_tool_rpy_deg = [90.0, 0.0, 10.0];
        s1.arms[0].ik_seed_rad = vec![0.05, -0.66, 0.73, -0.75, 2.56, 1.28, 1.04];
        s1.arms[1].taught_tool_xyz_m = [0.555, -0.245, 1.012];
        s1.arms[1].taught_tool_rpy_deg = [96.0, 14.0, -166.0];
        s1.arms[1].ik_seed_rad = vec![-0.70, -0.57, 1.69, -0.28, -0.47, -1.40, 0.56];
        // Both tip marks face up (towards the cameras) at the taught poses; at alignment the
        // plug's frame is the socket's turned half a turn about x, so the marks are on the same
        // side as the paper's co-point feature n needs.
        let mobile = MobileCameraSpec::default();
        let (plug0, socket0) = ObjectPair::PlugSocket.objects(0.0, 0.0);
        let socket_spin_rad = spin_towards_up(&s1.arms[0].taught_base_from_tool(), &socket0);
        let plug_spin_rad = spin_towards_up(&s1.arms[1].taught_base_from_tool(), &plug0);
        let (plug, socket) = ObjectPair::PlugSocket.objects(plug_spin_rad, socket_spin_rad);
        s1.held_objects = plug.primitives;
        s1.held_objects.extend(socket.primitives);
        if let Some(rel) = s1.start.relative_error.as_mut() {
            *rel = RelativeErrorSpec {
                axes: crate::tasks::pre_align::scenario::ErrorAxes::Base,
                ..RelativeErrorSpec::default()
            };
        }
        // Keep each elbow near its taught posture in the self-motion step 1 leaves free: the
        // mobile camera sits on the forearm (without it 2 of 10 Monte-Carlo trials ended step 1
        // with the forearm camera looking at the table).
        s1.law.posture_gain = 0.5;
        // The paper's rotation error tilts the marker plates by up to ~70 deg at the start.
        s1.blobs.min_circularity = 0.3;
        // Room light: with light from above only (ambient 0.3, the renderer's default) the
        // lower halves of the horizontal bodies fall to 30 % brightness and their lower
        // silhouettes flicker in and out of the colour segmentation (edges lost in 1 frame of 4,
        // the moments' fallback then off by 1.4 deg).
        s1.ambient = Some(0.55);
        // The head camera looks a little further out, over both objects.
        s1.camera.target_base_m = [0.52, 0.02, 1.0];
        // The world is a real cell's, not its drawings: each trial draws grasp errors (±2 mm,
        // ±1 deg per axis), object geometry errors (±0.5 mm), joint zero offsets (±0.05 deg)
        // and link-length errors (±0.3 mm), applied to the world only; the controller keeps the
        // nominal models (`world_error`; zero bounds turn each off).
        s1.world_error = crate::tasks::pre_align::WorldErrorSpec::real_cell();
        Self {
            name: "plug-socket".into(),
            step1: s1,
            mobile,
            pair: ObjectPair::PlugSocket,
            plug_spin_rad,
            socket_spin_rad,
            multitask: MultiTaskOptions {
                gain_lambda: 1.5,
                ..MultiTaskOptions::default()
            },
            plug: ObjectParams {
                tip_min_circularity: 0.05,
                ..ObjectParams::plug()
            },
            socket: ObjectParams {
                tip_min_circularity: 0.05,
                ..socket_params()
            },
            max_steps: 2500,
            // Done when, over the last second, the mean error is within the switching thresholds
            // and the mean command below 1 mrad/s (stopping at 2.5x the thresholds, as before,
            // left up to 0.9 deg about the axis).
            done_scaled_error: 1.0,
            done_joint_speed_rad_s: 1e-3,
            self_motion_posture_gain: 0.5,
            converged_steps: 25,
            correct_alignment_bias: true,
            // The median of 7 frames (0.28 s): under the Monte-Carlo's 0.5 px of noise it
            // lowered the roll about the axis on 4 of 6 trials (seed 70: 2.46 to 1.81 deg).
            error_median_frames: 7,
            offset_in_measured_image: true,
        }
    }
}

impl FullTaskScenario {
    /// This scenario with the paper's printed forms (`vservo demo plug-socket --paper`): step 1
    /// as [`PreAlignScenario::paper_exact`], and every deviation of step 2 that has a setting
    /// turned off: no error-at-alignment correction, no median (each step's own error), the
    /// constant mobile desired features of Eq. 40, Eq. 41's projector `I − J⁺J`, no self-motion
    /// posture term (and no row-space projection with it), the 1 px switch thresholds the paper
    /// reports, the model's image of the tip marks' offset as it is. The done test has no
    /// paper form (the paper gives no stop rule) and stays. The name gets `-paper`.
    pub fn paper_exact(&self) -> Self {
        use vservo_control::multitask::{MobileDesired, NullSpaceProjector};
        let mut s = self.clone();
        s.step1 = s.step1.paper_exact();
        s.correct_alignment_bias = false;
        s.error_median_frames = 1;
        s.multitask.mobile_desired = MobileDesired::Constant;
        s.multitask.projector = NullSpaceProjector::Paper;
        s.self_motion_posture_gain = 0.0;
        let t = &mut s.multitask.thresholds;
        t.co_planar_rho_px = 1.0;
        t.co_linear_rho_px = 1.0;
        t.co_point_mobile_k_px = 1.0;
        t.co_point_mobile_n_px = 1.0;
        t.co_point_fixed_k_px = 1.0;
        t.co_point_fixed_n_px = 1.0;
        s.offset_in_measured_image = false;
        crate::runtime::paper_name(&mut s.name);
        s
    }

    /// The cup-lid task of section 6.3: the left arm holds the cup "in vertical" (its axis,
    /// the left tool's x axis, up, tilted 5 deg towards the head camera), the right arm holds
    /// the lid "in parallel" (its axis along the right tool's z axis) above it, 50 mm from the
    /// rim, 10 mm aside and turned 8 deg at the pre-alignment pose; the paper's initial error
    /// (97.5, 215.8, 81.8) mm / (43.6, -17.2, -0.4) deg. The lid takes the plug's (moving)
    /// role, the cup the socket's. Tip marks (6 mm radius): blue on the lid's top face, 10 mm
    /// in from the rim, and magenta on the cup's side, 90 mm below the rim, each turned towards
    /// a bisector of the directions to the head camera and to the mobile camera (the head
    /// camera weighted twice for the cup), the mobile camera sitting beside the objects on the
    /// head camera's side. The cup (30 mm radius, 220 mm tall) is ours: the paper gives only the
    /// distances to the terminal points. The right arm's marker plate sits above
    /// and to the left of its tool (`plate_shift_base_m`), clear of the lid and of the arm.
    ///
    /// State: seed 1 converges within the 1 mm / 0.5 deg (tests/full_task.rs), with the
    /// predicted error at alignment subtracted ([`AlignLoop::predicted_error_at_alignment`]).
    pub fn cup_lid() -> Self {
        let mut base = Self::plug_socket();
        let s1 = &mut base.step1;
        s1.name = "cup-lid-step1".into();
        // Poses and IK seeds from a scan of IK solutions (joint-limit margins > 0.4 rad).
        s1.arms[0].taught_tool_xyz_m = [0.45, 0.11, 0.72];
        s1.arms[0].taught_tool_rpy_deg = [-80.0373, -85.0, 180.0];
        s1.arms[0].ik_seed_rad = vec![0.46, -1.36, 1.41, -0.99, 1.75, 1.33, -1.11];
        s1.arms[1].taught_tool_xyz_m = [0.4598, -0.074, 1.0487];
        s1.arms[1].taught_tool_rpy_deg = [-171.9698, -4.9512, -0.6976];
        s1.arms[1].ik_seed_rad = vec![2.93, -1.43, -2.09, -0.25, 0.06, -1.43, -2.6];
        // The right tool points down at the lid: its plate sits above and to the left of the
        // tool (seen from the head camera), clear of the lid below and of the arm's links.
        s1.arms[1].plate_shift_base_m = [0.0, 0.08, 0.08];
        // Step 1 only pre-aligns: 0.1 px is ample (the cup's plate, smaller and farther away,
        // jitters by 0.03-0.05 px with the image noise, above the default 0.02 px).
        s1.control.converged_px = 0.1;
        // The cup stands lower than the socket: the table goes down with it.
        s1.table_height_m = 0.6;
        s1.camera.target_base_m = [0.47, -0.05, 0.85];
        if let Some(rel) = s1.start.relative_error.as_mut() {
            rel.position_mm = [97.5, 215.8, 81.8];
            rel.orientation_deg = [43.6, -17.2, -0.4];
            rel.plug_terminal_m = vservo_datasets::objects::LID_TERMINAL_M;
            rel.socket_terminal_m = vservo_datasets::objects::CUP_TERMINAL_PARALLEL_M;
        }
        // The mobile camera sits beside the objects on the head camera's side (on the far side
        // no tip mark could face both cameras: the marks turn about the vertical axes).
        base.mobile.eye_from_tool_base_m = [-0.05, -0.25, 0.0];
        // Turn each tip mark towards a weighted bisector of the directions to the two cameras
        // (the head camera weighted twice for the cup: its mark, on its side, must not graze
        // the head camera's silhouette).
        let (lid0, cup0) = ObjectPair::CupLid.objects(0.0, 0.0);
        let lid_spin = spin_towards_cameras(s1, &base.mobile, 1, &lid0, 1.0);
        let cup_spin = spin_towards_cameras(s1, &base.mobile, 0, &cup0, 2.0);
        let (lid, cup) = ObjectPair::CupLid.objects(lid_spin, cup_spin);
        s1.held_objects = lid.primitives;
        s1.held_objects.extend(cup.primitives);
        base.name = "cup-lid".into();
        base.pair = ObjectPair::CupLid;
        base.plug_spin_rad = lid_spin;
        base.socket_spin_rad = cup_spin;
        base.plug = ObjectParams {
            body_hsv_low: [20, 120, 40],
            body_hsv_high: [34, 255, 255],
            tip_hsv_low: [100, 100, 60],
            tip_hsv_high: [128, 255, 255],
            tip_min_circularity: 0.05,
            // The lid's mark sits on the grey disc's rim, about two handle widths off the
            // handle's centerline, and blends with the disc's grey, not with the body colour.
            tip_max_offset_widths: 3.0,
            tip_max_blend_residual: 1.0,
            ..ObjectParams::plug()
        };
        base.socket = ObjectParams {
            body_hsv_low: [172, 120, 40],
            body_hsv_high: [8, 255, 255],
            tip_hsv_low: [140, 100, 60],
            tip_hsv_high: [166, 255, 255],
            tip_min_circularity: 0.05,
            ..ObjectParams::plug()
        };
        base.offset_in_measured_image = false;
        base
    }

    /// A built-in full-task scenario by name (`plug-socket`, `cup-lid`), or a scenario file
    /// (JSON, as `--print-scenario` writes it).
    pub fn by_name_or_file(name: &str) -> Result<Self> {
        match name {
            "plug-socket" => Ok(Self::plug_socket()),
            "cup-lid" => Ok(Self::cup_lid()),
            path => Self::load(std::path::Path::new(path)),
        }
    }

    /// Read a full-task scenario file (JSON).
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("scenario {}: cannot read", path.display()))?;
        let s: Self =
            serde_json::from_str(&text).map_err(|e| anyhow!("scenario {}: {e}", path.display()))?;
        s.step1
            .validate()
            .with_context(|| format!("scenario {}", path.display()))?;
        if !(s.done_scaled_error > 0.0) || s.max_steps == 0 {
            bail!(
                "scenario {}: done_scaled_error must be > 0 and max_steps >= 1",
                path.display()
            );
        }
        Ok(s)
    }
}
