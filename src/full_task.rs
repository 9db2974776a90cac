//! The full plug-socket task of dual-arm-multicamera-ibvs: step 1 (the pre-alignment loop of
//! [`crate::pre_align`], with visual path planning) and step 2 (section 5.2): the left arm holds the
//! socket still while the right arm aligns the plug with it by the multi-task IBVS of Eq. 29-41,
//! on object features measured in two rendered cameras — the fixed head camera and a mobile camera
//! on the right forearm.
//!
//! Features of step 2 come from the images (`vservo_vision::measure_object`: colour region,
//! moments, Hough and sub-pixel edges, tip mark). The robot model and the calibrations give what
//! the paper takes from them: the depths in the interaction matrices and the Jacobians.
//!
//! Choices the paper leaves open, stated here and in the issue note:
//! * c (the centroid point of Eq. 38) and t (the terminal point) are taken ON the measured
//!   centerline: c is the foot of the region centroid, t the foot of the tip mark n (Eq. 13 read as
//!   in `vservo_control::multitask::terminal_from_tip`).
//! * The tip marks sit [`vservo_datasets::objects::TIP_MARK_FROM_END_M`] before each end face (a mark on the end face would
//!   be hidden by the other object at contact). At alignment the plug's mark and its foot are then
//!   2 x 7 mm from the socket's along the axis, so the socket's t and n are shifted along its
//!   centerline towards the plug by that length, scaled to pixels with the measured end diameter
//!   l (the scale Eq. 13 uses): shift = l · 2 · 7 mm / (2 r). Without it, k* and n* would ask the
//!   plug to enter the socket by 14 mm. With `offset_in_measured_image` that offset is laid
//!   along and across the socket's measured centerline (scaled by its measured end diameter),
//!   so that errors of the camera models do not turn it.
//!
//! Not in the paper, each a scenario field (the built-in scenarios turn them on):
//! * `correct_alignment_bias`: the error the measurements show at exact alignment is predicted
//!   from the models (a render there, [`AlignLoop::predicted_error_at_alignment`]) and
//!   subtracted.
//! * `error_median_frames`: the error of a step is the per-row median of the last n errors.
//! * A tip mark out of sight while its co-point sub-task is inactive is a value, not a stop.

use crate::pre_align::PreAlignLoop;
use crate::scenario::{PreAlignScenario, RelativeErrorSpec, Side};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{DVector, Isometry3, Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_control::multitask::{
    multitask_jacobian, multitask_step, ActiveMatrix, MobileCameraMount, MultiTaskCameras,
    MultiTaskFeatures, MultiTaskOptions, ObjectFeatureSet,
};
use vservo_control::{look_at, Robot};
use vservo_datasets::HeldObject;
use vservo_vision::{measure_object, Frame, FrameImage, ObjectMeasurement, ObjectParams, Tracked};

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

fn default_one() -> usize {
    1
}

fn default_true() -> bool {
    true
}

fn default_self_motion_posture_gain() -> f64 {
    0.5
}

fn default_done_joint_speed() -> f64 {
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
                axes: crate::scenario::ErrorAxes::Base,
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

/// Seed offset of the mobile camera's calibration-error draw.
const MOBILE_CALIBRATION_STREAM: u64 = 0xCA1B_0000_0000_0002;

/// The object's frame in its tool frame: origin at the terminal point, z along its axis (start
/// to terminal), x towards its tip mark (the mark's direction across the axis).
pub fn tool_from_object(o: &HeldObject) -> Isometry3<f64> {
    let z = o.axis_dir();
    let radial = (o.tip_mark_m - o.terminal_m) - z * (o.tip_mark_m - o.terminal_m).dot(&z);
    let x = radial.try_normalize(1e-12).unwrap_or_else(|| {
        z.cross(&Vector3::x())
            .try_normalize(1e-12)
            .unwrap_or(Vector3::y())
    });
    let y = z.cross(&x);
    let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        o.terminal_m.coords.into(),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The object turned about its own axis by `spin_rad`: primitives and model points (for an
/// object whose axis is the tool's z axis, a turn about tool z).
pub fn spun(mut o: HeldObject, spin_rad: f64) -> HeldObject {
    let axis = nalgebra::Unit::new_normalize(o.axis_dir());
    let t = o.terminal_m.coords;
    let r = Isometry3::from_parts(t.into(), UnitQuaternion::identity())
        * Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&axis, spin_rad),
        )
        * Isometry3::from_parts((-t).into(), UnitQuaternion::identity());
    for p in &mut o.primitives {
        p.frame_from_primitive = r * p.frame_from_primitive;
    }
    o.axis_start_m = r * o.axis_start_m;
    o.terminal_m = r * o.terminal_m;
    o.tip_mark_m = r * o.tip_mark_m;
    o.frame_from_tip_mark = r * o.frame_from_tip_mark;
    o
}

/// The spin about the object's axis that turns its tip mark towards base +z (the cameras look
/// down on the workspace) at a tool pose.
pub fn spin_towards_up(base_from_tool: &Isometry3<f64>, o: &HeldObject) -> f64 {
    let f = tool_from_object(o);
    let up = f.rotation.inverse() * (base_from_tool.rotation.inverse() * Vector3::z());
    up.y.atan2(up.x)
}

/// The spin (about its axis, rad) that turns an object's tip mark towards a weighted bisector
/// of the directions from the object's terminal point to the head camera (weight
/// `head_weight`) and to the mobile camera (weight 1), at the taught pose of arm `arm` of
/// `s1`; the mobile camera's eye is where `mobile` mounts it (beside the right tool).
pub fn spin_towards_cameras(
    s1: &PreAlignScenario,
    mobile: &MobileCameraSpec,
    arm: usize,
    o: &HeldObject,
    head_weight: f64,
) -> f64 {
    let head_eye = Point3::from(s1.camera.eye_base_m);
    let right = s1
        .arms
        .iter()
        .position(|a| a.side == Side::Right)
        .unwrap_or(1);
    let mobile_eye = Point3::from(
        s1.arms[right].taught_base_from_tool().translation.vector
            + Vector3::from(mobile.eye_from_tool_base_m),
    );
    let f = s1.arms[arm].taught_base_from_tool() * tool_from_object(o);
    let p = Point3::from(f.translation.vector);
    let d: Vector3<f64> = head_weight * (head_eye - p).normalize() + (mobile_eye - p).normalize();
    let local: Vector3<f64> = f.rotation.inverse() * d;
    local.y.atan2(local.x)
}

/// One step-2 record.
#[derive(Debug, Clone, Serialize)]
pub struct AlignRecord {
    /// Time since the start of step 1, seconds.
    pub t_s: f64,
    /// Active sub-tasks.
    pub active: Vec<String>,
    /// Scaled error of each sub-task (1 = its threshold), in order co-planar M, co-linear F,
    /// co-point M, co-point F.
    pub scaled_errors: [f64; 4],
    /// The 10-entry task error e (Eq. 29).
    pub error: Vec<f64>,
    /// (ρ px, θ rad, k px, n_u, n_v) of the plug and the (shifted) socket, mobile then fixed.
    pub features: [[f64; 5]; 4],
    /// Relative position of the plug's terminal point to the socket's, base axes, mm.
    pub relative_position_mm: [f64; 3],
    /// Relative orientation error (rotation vector, base axes), deg.
    pub relative_orientation_deg: [f64; 3],
    /// Right-arm command, rad/s.
    pub qdot_rad_s: Vec<f64>,
    /// Smallest joint-limit margin of the right arm, rad.
    pub limit_margin_rad: f64,
}

/// Step 2 state.
pub struct AlignLoop {
    /// The world from step 1 (arms, scene, fixed camera).
    pub world: PreAlignLoop,
    /// The scenario.
    pub scenario: FullTaskScenario,
    /// The mobile camera model.
    pub mobile_camera: Camera,
    /// Its mount on the right arm.
    pub mount: MobileCameraMount,
    /// The controller's model of the mobile camera (= `mobile_camera` unless the scenario has a
    /// `calibration_error`).
    pub model_mobile_camera: Camera,
    /// The controller's model of the mount.
    pub model_mount: MobileCameraMount,
    /// The active matrix (Eq. 30-31).
    pub active: ActiveMatrix,
    /// Steps done in step 2.
    pub steps: usize,
    /// Time at which step 2 started, seconds.
    pub start_s: f64,
    /// Why step 2 stopped, when it did.
    pub stopped: Option<String>,
    /// The fixed and mobile frames of the last step (what [`crate::record`] records).
    pub last_frames: Option<(Frame, Frame)>,
    /// `converged_steps` once the mean error of the last frames is within the done tolerance.
    done_count: usize,
    /// Errors and commands of the last `converged_steps` frames with every sub-task active.
    recent_errors: std::collections::VecDeque<(DVector<f64>, DVector<f64>)>,
    /// The step-2 error predicted at exact alignment (subtracted from the measured error when
    /// `correct_alignment_bias` is on), computed at the first step.
    pub error_at_alignment: Option<DVector<f64>>,
    /// The last `error_median_frames` errors (bias corrected), oldest first.
    error_history: std::collections::VecDeque<DVector<f64>>,
    /// Plug and socket models in their tool frames.
    plug: HeldObject,
    socket: HeldObject,
    right: usize,
    left: usize,
}

/// Renders averaged by [`AlignLoop::predicted_error_at_alignment`].
pub const ALIGNMENT_PREDICTION_FRAMES: u64 = 16;

/// Colour of the socket's tip mark: yellow, so that the two tip marks, which come within a few
/// pixels of each other near alignment, are never confused.
pub const SOCKET_TIP_RGB: [u8; 3] = [240, 220, 30];

/// Which pair of objects the full task aligns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectPair {
    /// Plug (right arm) and socket (left arm), section 6.2.
    #[default]
    PlugSocket,
    /// Lid (right arm, the moving "plug" role) and cup (left arm, held still), section 6.3.
    CupLid,
}

impl ObjectPair {
    /// (moving object on the right tool, still object on the left tool), spun about their axes.
    pub fn objects(self, right_spin_rad: f64, left_spin_rad: f64) -> (HeldObject, HeldObject) {
        match self {
            ObjectPair::PlugSocket => objects(right_spin_rad, left_spin_rad),
            ObjectPair::CupLid => {
                let mut lid = HeldObject::lid("right_tool", "lid/");
                recolour_tip(&mut lid, "lid/tip", LID_TIP_RGB);
                // Both cameras look down on the lid: its mark goes on the top face, 10 mm in
                // from the rim (on the 15 mm rim the head camera hardly sees it).
                let top_z = lid.terminal_m.z - 0.015;
                place_tip_mark(
                    &mut lid,
                    Point3::new(0.032, 0.0, top_z - TIP_MARK_LIFT_M),
                    -Vector3::z(),
                    CUP_LID_TIP_RADIUS_M,
                );
                // The cup's mark 90 mm below the rim, where the lid above does not hide it.
                let mut cup = HeldObject::cup("left_tool", "cup/");
                let (dir, t, r) = (cup.axis_dir(), cup.terminal_m, cup.radius_m);
                let radial = Vector3::z();
                place_tip_mark(
                    &mut cup,
                    t - 0.09 * dir + (r + TIP_MARK_LIFT_M) * radial,
                    radial,
                    CUP_LID_TIP_RADIUS_M,
                );
                (spun(lid, right_spin_rad), spun(cup, left_spin_rad))
            }
        }
    }
}

/// Radius of the cup's and the lid's tip marks, m: a choice, 1.5x the plug's and socket's
/// 4 mm marks; not compared against the smaller marks on cup-lid.
pub const CUP_LID_TIP_RADIUS_M: f64 = 0.006;

/// Height of a tip mark above its surface, m (as the datasets objects).
const TIP_MARK_LIFT_M: f64 = vservo_datasets::objects::TIP_MARK_LIFT_M;

/// Moves the tip mark of `o` (the primitive named `*tip`) to `centre_m` (object frame) facing
/// `normal` (unit), with radius `radius_m`.
fn place_tip_mark(o: &mut HeldObject, centre_m: Point3<f64>, normal: Vector3<f64>, radius_m: f64) {
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &normal).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let pose = Isometry3::from_parts(centre_m.coords.into(), rot);
    for p in o.primitives.iter_mut().filter(|p| p.name.ends_with("tip")) {
        p.frame_from_primitive = pose;
        p.shape = vservo_datasets::Shape::Disc { radius_m };
    }
    o.tip_mark_m = centre_m;
    o.frame_from_tip_mark = pose;
    o.tip_mark_radius_m = radius_m;
}

/// Colour of the lid's tip mark (blue: the lid is yellow, the cup's mark magenta).
pub const LID_TIP_RGB: [u8; 3] = [30, 70, 220];

/// Gives the primitive `name` of `o` (its tip mark) the colour `rgb`.
fn recolour_tip(o: &mut HeldObject, name: &str, rgb: [u8; 3]) {
    for p in o.primitives.iter_mut().filter(|p| p.name == name) {
        p.material = match p.material.clone() {
            vservo_datasets::Material::Lambert { .. } => vservo_datasets::Material::Lambert { rgb },
            _ => vservo_datasets::Material::Flat { rgb },
        };
    }
    o.tip_rgb = rgb;
}

/// The plug (right tool) and the socket (left tool, yellow tip mark), spun about their axes.
pub fn objects(plug_spin_rad: f64, socket_spin_rad: f64) -> (HeldObject, HeldObject) {
    let mut socket = HeldObject::socket("left_tool", "socket/");
    recolour_tip(&mut socket, "socket/tip", SOCKET_TIP_RGB);
    (
        spun(HeldObject::plug("right_tool", "plug/"), plug_spin_rad),
        spun(socket, socket_spin_rad),
    )
}

/// Socket measurement with the yellow tip mark (OpenCV hue 22-34).
pub fn socket_params() -> ObjectParams {
    ObjectParams {
        tip_hsv_low: [22, 100, 60],
        tip_hsv_high: [34, 255, 255],
        ..ObjectParams::socket()
    }
}

/// A measured object turned into control features: c and t are the feet of the region centroid
/// and of the tip mark n on the measured centerline; `shift` = (Δt, Δn) moves t (kept on the line)
/// and n by image vectors (the socket's features moved to where the plug's must be at alignment).
/// The (ρ, θ, k, n) features of one measured object. With `tip_may_be_lost`, a lost tip mark
/// gives stand-in points and `true` (its k and n are meaningless) instead of an error.
fn features_from(
    m: &ObjectMeasurement,
    z: [f64; 3],
    shift: Option<([f64; 2], [f64; 2])>,
    tip_may_be_lost: bool,
) -> Result<(ObjectFeatureSet, bool)> {
    let line = &m.centerline;
    let foot = |p: ImagePoint| -> ImagePoint {
        let d = line.signed_distance_px(&p);
        let (s, c) = line.theta_rad.sin_cos();
        ImagePoint::new(p.u_px - d * c, p.v_px - d * s)
    };
    let c = foot(m.centroid);
    let n = match &m.tip {
        Tracked::Tracked(n) => *n,
        Tracked::Lost { reason } => {
            if !tip_may_be_lost {
                bail!("tip mark lost ({reason})");
            }
            // No tip: t and n stand in on the centerline, 20 px from c (rows k and n of this
            // object are then not used: the caller zeroes them and keeps them inactive).
            let (s, co) = line.theta_rad.sin_cos();
            let t = ImagePoint::new(c.u_px - 20.0 * s, c.v_px + 20.0 * co);
            return Ok((
                ObjectFeatureSet::from_points(c, t, t, z[0], z[1], z[2])?,
                true,
            ));
        }
    };
    let (t, n) = match shift {
        None => (foot(n), n),
        Some((dt, dn)) => {
            let t0 = foot(n);
            (
                foot(ImagePoint::new(t0.u_px + dt[0], t0.v_px + dt[1])),
                ImagePoint::new(n.u_px + dn[0], n.v_px + dn[1]),
            )
        }
    };
    Ok((
        ObjectFeatureSet::from_points(c, t, n, z[0], z[1], z[2])?,
        false,
    ))
}

/// Gaussian noise of standard deviation `sigma_px` on the image points an object measurement is
/// made of: the region centroid and the tip mark get N(0, σ²) per coordinate; the centerline
/// moves as the line through its two end points (±length/2 from the centroid) each moved by
/// N(0, σ²) across it, i.e. ρ by N(0, σ²/2) and θ by N(0, 2σ²/L²).
fn add_measurement_noise(
    m: &mut ObjectMeasurement,
    camera: &Camera,
    sigma_px: f64,
    rng: &mut ChaCha8Rng,
) -> Result<()> {
    use rand::Rng;
    let normal =
        rand_distr::Normal::new(0.0, sigma_px).map_err(|e| anyhow!("noise {sigma_px} px: {e}"))?;
    m.centroid.u_px += rng.sample(normal);
    m.centroid.v_px += rng.sample(normal);
    if let Tracked::Tracked(n) = &mut m.tip {
        n.u_px += rng.sample(normal);
        n.v_px += rng.sample(normal);
    }
    let half = (0.5 * m.length_px).max(1.0);
    let (e1, e2) = (rng.sample(normal), rng.sample(normal));
    let line = &m.centerline;
    // Rotate about the foot of the centroid by (e2 - e1) / L, then move across by (e1 + e2) / 2.
    let d_theta = (e2 - e1) / (2.0 * half);
    let foot_d = line.signed_distance_px(&m.centroid);
    let (s, c) = line.theta_rad.sin_cos();
    let foot = [m.centroid.u_px - foot_d * c, m.centroid.v_px - foot_d * s];
    let theta = line.theta_rad + d_theta;
    let rho = foot[0] * theta.cos() + foot[1] * theta.sin() + 0.5 * (e1 + e2);
    m.centerline = ImageLine::from_polar_px(
        rho,
        theta,
        camera.fx_px,
        camera.fy_px,
        camera.cx_px,
        camera.cy_px,
    );
    Ok(())
}

/// Per-row median of equally long vectors (the mean of the two middle values for an even
/// count); empty input gives an empty vector.
fn row_median<'a>(vs: impl Iterator<Item = &'a DVector<f64>> + Clone) -> DVector<f64> {
    let rows = vs.clone().next().map_or(0, |v| v.len());
    DVector::from_fn(rows, |i, _| {
        crate::full_task_trials::median(vs.clone().map(|v| v[i]).collect())
    })
}

fn values(f: &ObjectFeatureSet) -> [f64; 5] {
    [f.rho_px, f.theta_rad, f.k_px, f.n.u_px, f.n.v_px]
}

impl AlignLoop {
    /// Set up step 2 on the world left by step 1.
    pub fn new(world: PreAlignLoop, scenario: FullTaskScenario) -> Result<Self> {
        let right = world
            .arms
            .iter()
            .position(|a| a.side == Side::Right)
            .context("no right arm")?;
        let left = world
            .arms
            .iter()
            .position(|a| a.side == Side::Left)
            .context("no left arm")?;
        let ms = &scenario.mobile;
        let mobile_camera = Camera::from_hfov(ms.hfov_deg, ms.width_px, ms.height_px)?;
        // Mount: at the taught pose the camera sits at `eye_from_tool_base_m` from the tool and
        // looks at the midpoint of the two terminal points.
        let (plug, socket) = scenario
            .pair
            .objects(scenario.plug_spin_rad, scenario.socket_spin_rad);
        let r = &world.arms[right];
        let l = &world.arms[left];
        let tool_r = r.taught_base_from_tool;
        let plug_t = tool_r * plug.terminal_m;
        let sock_t = l.taught_base_from_tool * socket.terminal_m;
        let eye = Point3::from(tool_r.translation.vector + Vector3::from(ms.eye_from_tool_base_m));
        let target = Point3::from((plug_t.coords + sock_t.coords) * 0.5);
        let cam_from_base = look_at(eye, target, Vector3::z())?;
        let links = r.robot.chain().link_poses(&r.taught_q)?;
        let base_from_link = links
            .get(ms.link_index)
            .copied()
            .ok_or_else(|| anyhow!("mobile camera link_index {} out of range", ms.link_index))?;
        let mount = MobileCameraMount {
            link_index: ms.link_index,
            link_from_cam: base_from_link.inverse() * cam_from_base.inverse(),
        };
        let start_s = world.step_count as f64 * world.scenario.control.dt_s;
        let (model_mobile_camera, model_mount) = match &world.scenario.calibration_error {
            Some(c) => {
                let mut rng = ChaCha8Rng::seed_from_u64(world.seed ^ MOBILE_CALIBRATION_STREAM);
                let cam = c.perturb_camera(&mobile_camera, &mut rng);
                // The mount error is drawn in the link frame.
                let cam_from_link = c.perturb_pose(&mount.link_from_cam.inverse(), &mut rng);
                (
                    cam,
                    MobileCameraMount {
                        link_index: mount.link_index,
                        link_from_cam: cam_from_link.inverse(),
                    },
                )
            }
            None => (mobile_camera.clone(), mount),
        };
        Ok(Self {
            world,
            scenario,
            mobile_camera,
            mount,
            model_mobile_camera,
            model_mount,
            active: ActiveMatrix::new(),
            steps: 0,
            start_s,
            stopped: None,
            last_frames: None,
            done_count: 0,
            recent_errors: std::collections::VecDeque::new(),
            error_at_alignment: None,
            error_history: std::collections::VecDeque::new(),
            plug,
            socket,
            right,
            left,
        })
    }

    /// `cam_from_base` of the mobile camera at the current joints (the true mount).
    pub fn mobile_cam_from_base(&self) -> Result<Isometry3<f64>> {
        let arm = &self.world.arms[self.right];
        Ok(self
            .mount
            .base_from_cam(arm.robot.chain(), &arm.robot.joint_positions()?)?
            .inverse())
    }

    /// `cam_from_base` of the mobile camera at the current joints as the controller believes it
    /// (the model mount).
    pub fn model_mobile_cam_from_base(&self) -> Result<Isometry3<f64>> {
        let arm = &self.world.arms[self.right];
        Ok(self
            .model_mount
            .base_from_cam(arm.robot.chain(), &arm.robot.joint_positions()?)?
            .inverse())
    }

    /// Plug and socket poses (terminal-point frames) in the base frame.
    pub fn object_poses(&self) -> Result<(Isometry3<f64>, Isometry3<f64>)> {
        let r = &self.world.arms[self.right];
        let l = &self.world.arms[self.left];
        // Object frames: at the terminal point, z along the axis, x towards the tip mark.
        Ok((
            r.base_from_tool()? * tool_from_object(&self.plug),
            l.base_from_tool()? * tool_from_object(&self.socket),
        ))
    }

    /// Relative pose error of the plug to the socket: terminal points (mm, base axes, plug −
    /// socket) and the rotation taking the socket's frame turned half a turn about its x axis (so
    /// that its z faces the plug, marks on the same side) to the plug's (deg, base axes).
    pub fn relative_error(&self) -> Result<([f64; 3], [f64; 3])> {
        let (p, s) = self.object_poses()?;
        let dp = (p.translation.vector - s.translation.vector) * 1000.0;
        let facing =
            s.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let dr = (p.rotation * facing.inverse())
            .scaled_axis()
            .map(f64::to_degrees);
        Ok(([dp.x, dp.y, dp.z], [dr.x, dr.y, dr.z]))
    }

    /// Depths (camera z, m) of the model points behind c, t, n of an object in a camera.
    fn depths(
        &self,
        cam_from_base: &Isometry3<f64>,
        arm: usize,
        obj: &HeldObject,
    ) -> Result<[f64; 3]> {
        let tool = self.world.arms[arm].base_from_tool()?;
        let mid = Point3::from((obj.axis_start_m.coords + obj.terminal_m.coords) * 0.5);
        let z = |p: &Point3<f64>| (cam_from_base * tool * p).z;
        Ok([z(&mid), z(&obj.terminal_m), z(&obj.tip_mark_m)])
    }

    /// Measure both objects in one camera and build (plug, shifted socket) features.
    fn camera_features(
        &self,
        frame: &Frame,
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        which: &str,
        add_noise: bool,
        tip_may_be_lost: bool,
    ) -> Result<(ObjectFeatureSet, ObjectFeatureSet, bool)> {
        let mut mp = match measure_object(frame, camera, &self.scenario.plug, None)? {
            Tracked::Tracked(m) => m,
            Tracked::Lost { reason } => bail!("plug lost in the {which} camera ({reason})"),
        };
        let mut ms = match measure_object(frame, camera, &self.scenario.socket, None)? {
            Tracked::Tracked(m) => m,
            Tracked::Lost { reason } => bail!("socket lost in the {which} camera ({reason})"),
        };
        let sigma = self.world.scenario.measurement_noise_px;
        if sigma > 0.0 && add_noise {
            // Frame stamps differ per step; the camera name separates the two cameras.
            let index = frame.stamp_ns / 1000 + if which == "mobile" { 1 << 40 } else { 0 };
            let mut rng = crate::pre_align::measurement_noise_rng(self.world.seed, index);
            add_measurement_noise(&mut mp, camera, sigma, &mut rng)?;
            add_measurement_noise(&mut ms, camera, sigma, &mut rng)?;
        }
        let zp = self.depths(cam_from_base, self.right, &self.plug)?;
        let zs = self.depths(cam_from_base, self.left, &self.socket)?;
        let (plug, plug_tip_lost) = features_from(&mp, zp, None, tip_may_be_lost)
            .with_context(|| format!("plug in the {which} camera"))?;
        // The tip marks sit TIP_MARK_FROM_END_M before each end face (and at each object's
        // radius), so at alignment the plug's mark and its foot on the axis are not where the
        // socket's are (plug-socket: 2 x 7 mm along the axis, towards the plug). The image of
        // that rigid offset comes from the object models, the robot model and the calibration
        // (the same knowledge the depths come from).
        let base_from_tool = self.world.arms[self.left].base_from_tool()?;
        let (socket_mark, socket_foot, plug_mark, plug_foot) = self.marks_at_alignment();
        let shift_of = |from: Point3<f64>, to: Point3<f64>| -> Result<[f64; 2]> {
            let a = camera
                .project(&(cam_from_base * base_from_tool * from))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            let b = camera
                .project(&(cam_from_base * base_from_tool * to))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            Ok([b.pixel.u_px - a.pixel.u_px, b.pixel.v_px - a.pixel.v_px])
        };
        // The model's image of that offset is re-expressed in the measured image of the socket:
        // its components along and across the model's image of the socket axis are laid along
        // and across the measured centerline, scaled by the measured / model end diameter. An
        // error of the camera model (focal length, principal point, pose) then does not turn
        // or scale the offset: under the Monte-Carlo's ±3 % intrinsics it did, by up to
        // 0.5 px across the axis, i.e. about 1 deg about it.
        let model_px = |p: Point3<f64>| -> Result<[f64; 2]> {
            let q = camera
                .project(&(cam_from_base * base_from_tool * p))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            Ok([q.pixel.u_px, q.pixel.v_px])
        };
        let (a, b) = (
            model_px(self.socket.axis_start_m)?,
            model_px(self.socket.terminal_m)?,
        );
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let frame = if len > 1.0 && self.scenario.offset_in_measured_image {
            let model_dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let (st, ct) = ms.centerline.theta_rad.sin_cos();
            let mut dir = [-st, ct];
            if dir[0] * model_dir[0] + dir[1] * model_dir[1] < 0.0 {
                dir = [st, -ct];
            }
            // Model diameter at the terminal point: across the axis and the viewing ray.
            let cam_t = cam_from_base * base_from_tool * self.socket.terminal_m;
            let axis_cam = (cam_from_base * base_from_tool).rotation * self.socket.axis_dir();
            let across = axis_cam.cross(&cam_t.coords);
            let across = across / across.norm().max(1e-12);
            let tool_from_cam = (cam_from_base * base_from_tool).inverse();
            let side = |k: f64| tool_from_cam * (cam_t + across * (k * self.socket.radius_m));
            let (p, q) = (model_px(side(1.0))?, model_px(side(-1.0))?);
            let model_l = (q[0] - p[0]).hypot(q[1] - p[1]);
            let scale = match ms.end_diameter_px {
                Some(l) if model_l > 1.0 && l > 1.0 => l / model_l,
                _ => 1.0,
            };
            Some((model_dir, dir, scale))
        } else {
            None
        };
        let remap = |v: [f64; 2]| -> [f64; 2] {
            let Some((m, d, k)) = frame else { return v };
            let along = k * (v[0] * m[0] + v[1] * m[1]);
            let across = k * (-v[0] * m[1] + v[1] * m[0]);
            [along * d[0] - across * d[1], along * d[1] + across * d[0]]
        };
        let shift = (
            remap(shift_of(socket_foot, plug_foot)?),
            remap(shift_of(socket_mark, plug_mark)?),
        );
        let (socket, socket_tip_lost) = features_from(&ms, zs, Some(shift), tip_may_be_lost)
            .with_context(|| format!("socket in the {which} camera"))?;
        Ok((plug, socket, plug_tip_lost || socket_tip_lost))
    }

    /// In the socket's (left) tool frame: the socket's tip mark and its foot on the socket's
    /// axis, and where the plug's tip mark and its foot on that axis are at exact alignment.
    fn marks_at_alignment(&self) -> (Point3<f64>, Point3<f64>, Point3<f64>, Point3<f64>) {
        let s = tool_from_object(&self.socket);
        let p = tool_from_object(&self.plug);
        let facing = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        // socket tool <- socket object <- (facing) plug object <- plug tool.
        let plug_mark = s * facing * p.inverse() * self.plug.tip_mark_m;
        let foot = |q: Point3<f64>| -> Point3<f64> {
            let local = s.inverse() * q;
            s * Point3::new(0.0, 0.0, local.z)
        };
        (
            self.socket.tip_mark_m,
            foot(self.socket.tip_mark_m),
            plug_mark,
            foot(plug_mark),
        )
    }

    /// The step-2 features of a fixed-camera and a mobile-camera frame (both objects measured in
    /// both).
    pub fn features_of(&self, fixed: &Frame, mobile: &Frame) -> Result<MultiTaskFeatures> {
        Ok(self.features_with(fixed, mobile, true, false)?.0)
    }

    /// [`AlignLoop::features_of`], with the scenario's measurement noise added or not; with
    /// `tip_may_be_lost`, a lost tip mark is reported (mobile camera, fixed camera) instead of
    /// failing.
    fn features_with(
        &self,
        fixed: &Frame,
        mobile: &Frame,
        add_noise: bool,
        tip_may_be_lost: bool,
    ) -> Result<(MultiTaskFeatures, [bool; 2])> {
        let mobile_pose = self.model_mobile_cam_from_base()?;
        let (pm, sm, lost_m) = self.camera_features(
            mobile,
            &self.model_mobile_camera,
            &mobile_pose,
            "mobile",
            add_noise,
            tip_may_be_lost,
        )?;
        let (pf, sf, lost_f) = self.camera_features(
            fixed,
            &self.world.model_camera,
            &self.world.model_cam_from_base,
            "fixed",
            add_noise,
            tip_may_be_lost,
        )?;
        let feats = MultiTaskFeatures {
            plug_mobile: pm,
            socket_mobile: sm,
            plug_fixed: pf,
            socket_fixed: sf,
        };
        Ok((feats, [lost_m, lost_f]))
    }

    /// Render both cameras at the current joints (noise of frame `index`) and measure.
    pub fn measure_now(&self, index: u64) -> Result<MultiTaskFeatures> {
        let qs = self.world.joint_positions()?;
        let t_ns = index * 40_000_000;
        let rf =
            self.world
                .render_camera(&self.world.camera, &self.world.cam_from_base, &qs, index)?;
        let mp = self.mobile_cam_from_base()?;
        let rm = self
            .world
            .render_camera(&self.mobile_camera, &mp, &qs, index + 1_000_000)?;
        let ff = Frame::new(t_ns, "head_left", FrameImage::Rgb(rf.image));
        let fm = Frame::new(
            t_ns,
            self.scenario.mobile.id.clone(),
            FrameImage::Rgb(rm.image),
        );
        self.features_of(&ff, &fm)
    }

    /// Move the right arm (inverse kinematics from its current joints) to where the plug is
    /// exactly aligned with the socket (zero [`AlignLoop::relative_error`]).
    pub fn put_plug_at_alignment(&mut self) -> Result<()> {
        let (_, s) = self.object_poses()?;
        let facing =
            s.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let base_from_plug = Isometry3::from_parts(s.translation, facing);
        let target = base_from_plug * tool_from_object(&self.plug).inverse();
        let arm = &mut self.world.arms[self.right];
        let chain = arm.robot.chain().clone();
        let q0 = arm.robot.joint_positions()?;
        let q =
            vservo_control::solve_ik(&chain, &target, &q0, &vservo_control::IkOptions::default())?;
        arm.robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// The step-2 error `e` (Eq. 29) the measurements are predicted to show at exact alignment.
    ///
    /// Zero for ideal features; in the images it is not: the terminal point of a lid or a cup
    /// is hidden, the silhouette bisector of a short wide body is not the image of its axis,
    /// and the tip marks are off the axes (what `marks_at_alignment` handles for
    /// n and t as points, but not for how the images of the bodies are measured). The
    /// prediction uses only what the controller knows: the robot model puts the right arm
    /// where the plug is aligned with the socket (inverse kinematics from the current joints),
    /// both cameras are rendered there from the controller's camera models (model intrinsics,
    /// model head-camera pose, model mount of the mobile camera) and the object models, and
    /// the renders are measured as in [`AlignLoop::step`] without the measurement noise. The
    /// per-row medians of the errors of [`ALIGNMENT_PREDICTION_FRAMES`] renders (different image
    /// noise) are taken (the median, as the loop's `error_median_frames`: a weakly seen feature
    /// has single-frame outliers).
    /// The arm is put back where it was; nothing moves.
    ///
    /// This is not in the paper, whose desired features are the hole's features as measured:
    /// a choice of ours, stated in the issue note.
    pub fn predicted_error_at_alignment(&mut self) -> Result<DVector<f64>> {
        let saved = self.world.arms[self.right].robot.clone();
        let result = self.measure_model_at_alignment();
        self.world.arms[self.right].robot = saved;
        result.context("predicting the step-2 features at exact alignment")
    }

    fn measure_model_at_alignment(&mut self) -> Result<DVector<f64>> {
        self.put_plug_at_alignment_at_rest()?;
        let qs = self.world.joint_positions()?;
        let mobile_pose = self.model_mobile_cam_from_base()?;
        let mut errors = Vec::new();
        for k in 0..ALIGNMENT_PREDICTION_FRAMES {
            // Frame indices of their own (image noise), far from the loop's.
            let idx = (1u64 << 50) + 2 * k;
            let rf = self.world.render_camera(
                &self.world.model_camera,
                &self.world.model_cam_from_base,
                &qs,
                idx,
            )?;
            let rm =
                self.world
                    .render_camera(&self.model_mobile_camera, &mobile_pose, &qs, idx + 1)?;
            let ff = Frame::new(0, "head_left", FrameImage::Rgb(rf.image));
            let fm = Frame::new(
                0,
                self.scenario.mobile.id.clone(),
                FrameImage::Rgb(rm.image),
            );
            errors.push(self.features_with(&ff, &fm, false, false)?.0.error());
        }
        Ok(row_median(errors.iter()))
    }

    /// [`AlignLoop::put_plug_at_alignment`], then the self-motion settled where the posture
    /// term of step 2 is at rest: the joints the step-2 loop ends at, and those
    /// [`AlignLoop::predicted_error_at_alignment`] renders.
    pub fn put_plug_at_alignment_at_rest(&mut self) -> Result<()> {
        self.put_plug_at_alignment()?;
        self.settle_self_motion_at_posture()
    }

    /// Move the right arm along its self-motion (the tool held where it is) to where the
    /// posture term of step 2 ([`hold_self_motion`]) is at rest: `(I − J⁺J)(q_taught − q) = 0`.
    /// That is where the step-2 loop ends, and the forearm's mobile camera sees the objects
    /// from there. Null-space steps, each followed by inverse kinematics back onto the tool
    /// pose; stops when the null-space posture error is below 1e-4 rad (or after 200 steps).
    fn settle_self_motion_at_posture(&mut self) -> Result<()> {
        let arm = &mut self.world.arms[self.right];
        let chain = arm.robot.chain().clone();
        let taught = arm.taught_q.clone();
        let mut q = arm.robot.joint_positions()?;
        let target = chain.forward(&q)?;
        let n = q.len();
        for _ in 0..200 {
            let p = tool_row_space_projector(&chain, &q)?;
            let step = (nalgebra::DMatrix::identity(n, n) - p) * (&taught - &q);
            if step.amax() < 1e-4 {
                break;
            }
            q = vservo_control::solve_ik(
                &chain,
                &target,
                &(&q + step * 0.5),
                &vservo_control::IkOptions::default(),
            )?;
        }
        arm.robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// True when step 2 is done.
    pub fn done(&self) -> bool {
        self.done_count >= self.scenario.converged_steps.max(1)
    }

    /// One step-2 control period: render both cameras, measure, Eq. 40-41 for the right arm, the
    /// left arm still.
    pub fn step(&mut self) -> Result<AlignRecord> {
        let qs = self.world.joint_positions()?;
        let idx = (self.world.step_count + self.steps) as u64 + 1;
        let t_s = self.start_s + self.steps as f64 * self.world.scenario.control.dt_s;
        let fixed_cam = self.world.camera.clone();
        let fixed_pose = self.world.cam_from_base;
        let mobile_pose = self.mobile_cam_from_base()?;
        let rf = self
            .world
            .render_camera(&fixed_cam, &fixed_pose, &qs, idx)?;
        let rm =
            self.world
                .render_camera(&self.mobile_camera, &mobile_pose, &qs, idx + 1_000_000)?;
        let ff = Frame::new((t_s * 1e9) as u64, "head_left", FrameImage::Rgb(rf.image));
        let fm = Frame::new(
            (t_s * 1e9) as u64,
            self.scenario.mobile.id.clone(),
            FrameImage::Rgb(rm.image),
        );
        let q = qs[self.right].clone();
        let zero = DVector::zeros(q.len());
        let mut measured = Ok(());
        if self.scenario.correct_alignment_bias && self.error_at_alignment.is_none() {
            measured = self
                .predicted_error_at_alignment()
                .map(|e| self.error_at_alignment = Some(e));
        }
        // A tip mark may be out of sight while its co-point sub-task is not active yet (its
        // rows are zeroed then); once the sub-task is active, a lost mark stops the arm.
        let measured = measured
            .and_then(|()| self.features_with(&ff, &fm, true, true))
            .and_then(|(feats, lost)| {
                use vservo_control::multitask::SubTask;
                for (lost, task, which) in [
                    (lost[0], SubTask::CoPointMobile, "mobile"),
                    (lost[1], SubTask::CoPointFixed, "fixed"),
                ] {
                    if lost && self.active.is_active(task) {
                        bail!(
                            "a tip mark is lost in the {which} camera while {} is active",
                            task.name()
                        );
                    }
                }
                Ok((feats, lost))
            });
        self.last_frames = Some((ff, fm));
        let (qdot, scaled, error, feats) = match measured {
            Err(e) => {
                self.error_history.clear();
                // A lost feature stops the arm: zero command and a status, never a guess.
                self.stopped = Some(format!("{e:#}"));
                (
                    zero.clone(),
                    [f64::NAN; 4],
                    vec![f64::NAN; 10],
                    [[f64::NAN; 5]; 4],
                )
            }
            Ok((feats, tips_lost)) => {
                let (pm, sm, pf, sf) = (
                    feats.plug_mobile,
                    feats.socket_mobile,
                    feats.plug_fixed,
                    feats.socket_fixed,
                );
                let mut e = match &self.error_at_alignment {
                    Some(bias) => feats.error() - bias,
                    None => feats.error(),
                };
                // Rows of a lost tip mark: zero (their sub-task is not active yet).
                for (lost, rows) in [(tips_lost[0], 4..7), (tips_lost[1], 7..10)] {
                    if lost {
                        e.rows_mut(rows.start, rows.len()).fill(0.0);
                    }
                }
                self.error_history.push_back(e);
                while self.error_history.len() > self.scenario.error_median_frames.max(1) {
                    self.error_history.pop_front();
                }
                let e = row_median(self.error_history.iter());
                let chain = self.world.arms[self.right].robot.chain();
                let cameras = MultiTaskCameras {
                    fixed: self.world.model_camera.clone(),
                    fixed_cam_from_base: self.world.model_cam_from_base,
                    mobile: self.model_mobile_camera.clone(),
                    mobile_mount: self.model_mount,
                };
                let j = multitask_jacobian(
                    chain,
                    &q,
                    &cameras,
                    &feats,
                    self.scenario.multitask.mobile_desired,
                )?;
                // The sub-tasks act through the tool's motion only: J_Rs2 restricted to the row
                // space of the tool Jacobian (J_Rs2 J_tool⁺ J_tool). The self-motion, which
                // moves only the forearm camera and is weakly and (with a wrong mount) wrongly
                // observed by J_Rs2, is left to the posture term of `hold_self_motion`.
                let j = if self.scenario.self_motion_posture_gain > 0.0 {
                    &j * tool_row_space_projector(chain, &q)?
                } else {
                    j
                };
                let cmd = multitask_step(
                    &j,
                    &e,
                    &mut self.active,
                    &q,
                    chain,
                    &self.scenario.multitask,
                )?;
                let mut shown = [values(&pm), values(&sm), values(&pf), values(&sf)];
                for (lost, objects) in [(tips_lost[0], 0..2), (tips_lost[1], 2..4)] {
                    for o in objects.filter(|_| lost) {
                        shown[o][2..].fill(f64::NAN);
                    }
                }
                let taught = &self.world.arms[self.right].taught_q;
                let qdot = hold_self_motion(
                    chain,
                    &q,
                    &cmd.qdot_rad_s,
                    taught,
                    self.scenario.self_motion_posture_gain,
                    self.scenario.multitask.max_joint_speed_fraction,
                )?;
                (qdot, cmd.scaled_errors, e.iter().copied().collect(), shown)
            }
        };
        // Done: every sub-task active and the mean error of the last `converged_steps` frames
        // within `done_scaled_error` x the thresholds (the mean, so that measurement noise of
        // the size of the thresholds does not keep the task from ending).
        let window = self.scenario.converged_steps.max(1);
        if error.iter().all(|v| v.is_finite()) && self.active.is_complete() {
            self.recent_errors
                .push_back((DVector::from_vec(error.clone()), qdot.clone()));
            while self.recent_errors.len() > window {
                self.recent_errors.pop_front();
            }
        } else {
            self.recent_errors.clear();
        }
        let finished = self.recent_errors.len() == window && {
            let mean = self
                .recent_errors
                .iter()
                .fold(DVector::zeros(error.len()), |a, (e, _)| a + e)
                / window as f64;
            let mean_qdot = self
                .recent_errors
                .iter()
                .fold(DVector::zeros(qdot.len()), |a, (_, v)| a + v)
                / window as f64;
            let th = &self.scenario.multitask.thresholds;
            let mut ok = mean_qdot.norm() <= self.scenario.done_joint_speed_rad_s;
            for task in vservo_control::multitask::SubTask::ORDER {
                ok &= th.scaled_error(task, &mean)? <= self.scenario.done_scaled_error;
            }
            ok
        };
        self.done_count = if finished { window } else { 0 };
        let command = if self.stopped.is_some() || self.done() {
            zero.clone()
        } else {
            qdot
        };
        {
            let right = &mut self.world.arms[self.right];
            if command.iter().all(|v| *v == 0.0) {
                right.robot.stop()?;
            } else {
                right.robot.command_joint_velocities(&command)?;
            }
            right.last_qdot = command.clone();
        }
        self.world.arms[self.left].robot.stop()?;
        let (dp, dr) = self.relative_error()?;
        let chain = self.world.arms[self.right].robot.chain();
        let margin = (0..chain.dof())
            .map(|j| (q[j] - chain.joints[j].lower_rad).min(chain.joints[j].upper_rad - q[j]))
            .fold(f64::INFINITY, f64::min);
        for arm in &mut self.world.arms {
            arm.robot.advance(self.world.scenario.control.dt_s)?;
        }
        self.steps += 1;
        Ok(AlignRecord {
            t_s,
            active: self
                .active
                .active()
                .iter()
                .map(|t| t.name().to_string())
                .collect(),
            scaled_errors: scaled,
            error,
            features: feats,
            relative_position_mm: dp,
            relative_orientation_deg: dr,
            qdot_rad_s: command.iter().copied().collect(),
            limit_margin_rad: margin,
        })
    }
}

/// Everything a full run produced.
pub struct FullTaskOutcome {
    /// Step 1 (pre-alignment) result.
    pub step1: crate::demo::RunOutcome,
    /// Control periods of the posture restoration between the steps ([`restore_posture`]).
    pub posture_steps: usize,
    /// Step 2 records.
    pub step2: Vec<AlignRecord>,
    /// Switch instants of the sub-tasks (name, time s).
    pub switches: Vec<(String, f64)>,
    /// Step 2 done.
    pub converged: bool,
    /// `ok` or why it stopped.
    pub status: String,
    /// Final relative position error, mm (base axes).
    pub final_position_error_mm: [f64; 3],
    /// Final relative orientation error, deg (base axes).
    pub final_orientation_error_deg: [f64; 3],
    /// Initial relative position error (step 1 start), mm.
    pub initial_position_error_mm: [f64; 3],
    /// Initial relative orientation error (step 1 start), deg.
    pub initial_orientation_error_deg: [f64; 3],
    /// Last fixed and mobile frames.
    pub last_frames: (Frame, Frame),
}

/// The step-2 command plus a posture term in the self-motion of the right arm:
/// `q̇ = q̇_task + (I − P) k_p (q_taught − q)` with `P = J⁺J` of the right tool's 6 × 7 Jacobian,
/// then scaled to `max_speed_fraction` of the joint speed limits. The self-motion of the 7-joint
/// arm moves only its forearm, i.e. the mobile camera, which changes the plug's and the socket's
/// mobile features nearly alike: J_Rs2 sees it as a weakly observable direction, and measurement
/// noise (0.5 px) made it drift until the socket left the mobile view (2 of 10 trials); the
/// posture term pulls it back. (Removing the task's self-motion instead, `P q̇_task`, left
/// 0.73 deg about the axis on seed 1: the task uses that direction.) `posture_gain = 0` returns
/// the task command. Not in the paper.
pub fn hold_self_motion(
    chain: &vservo_control::SerialChain,
    q: &DVector<f64>,
    qdot_task: &DVector<f64>,
    taught_q: &DVector<f64>,
    posture_gain: f64,
    max_speed_fraction: f64,
) -> Result<DVector<f64>> {
    let n = q.len();
    let null = nalgebra::DMatrix::identity(n, n) - tool_row_space_projector(chain, q)?;
    let mut out = qdot_task + null * ((taught_q - q) * posture_gain);
    let mut scale: f64 = 1.0;
    for (i, v) in out.iter().enumerate() {
        let lim = max_speed_fraction * chain.joints[i].max_velocity_rad_s;
        if v.abs() > lim && lim > 0.0 {
            scale = scale.min(lim / v.abs());
        }
    }
    out *= scale;
    if !out.iter().all(|v| v.is_finite()) {
        bail!("non-finite step-2 command");
    }
    Ok(out)
}

/// `J⁺J` of the tool's 6 × n Jacobian at `q`: the projector onto the joint motions that move
/// the tool (its complement is the self-motion of a redundant arm).
pub fn tool_row_space_projector(
    chain: &vservo_control::SerialChain,
    q: &DVector<f64>,
) -> Result<nalgebra::DMatrix<f64>> {
    let j6 = chain.jacobian(q)?;
    let j = nalgebra::DMatrix::from_iterator(6, q.len(), j6.iter().copied());
    let jp = vservo_control::law::pseudo_inverse(&j, 1e-9)?;
    Ok(&jp * &j)
}

/// Between the steps: each arm moves in the null space of its tool Jacobian (the tool, the held
/// object and the markers stay where step 1 left them) back towards its taught joint posture.
/// Step 1 servoes the tool pose only, and a 7-joint arm can reach it with its elbow elsewhere,
/// which points the forearm's mobile camera away from the objects (2 of 10 Monte-Carlo trials
/// before the step-1 posture term). This is a descent along the self-motion only: it removes a
/// residual elbow offset, but it could not bring back the elbow of those two trials, which
/// stopped at a local minimum far from the taught joints - the step-1 posture term
/// ([`vservo_control::IbvsOptions::posture_gain`]) is what fixed them. Runs until the
/// null-space part of the posture error is below 1 mrad or `max_steps` periods; returns the
/// periods used. Not in the paper (its trials start from taught poses whose elbow the operator
/// chose).
pub fn restore_posture(world: &mut PreAlignLoop, max_steps: usize) -> Result<usize> {
    let dt = world.scenario.control.dt_s;
    let gain = 2.0; // 1/s
    let tol = world.scenario.law.pinv_tolerance;
    for k in 0..max_steps {
        let mut worst: f64 = 0.0;
        let mut commands = Vec::new();
        for arm in &world.arms {
            let chain = arm.robot.chain();
            let q = arm.robot.joint_positions()?;
            let j6 = chain.jacobian(&q)?;
            let j = nalgebra::DMatrix::from_iterator(6, j6.ncols(), j6.iter().copied());
            let jp = vservo_control::law::pseudo_inverse(&j, tol)?;
            let n = q.len();
            let projector = nalgebra::DMatrix::identity(n, n) - &jp * &j;
            let step = projector * (&arm.taught_q - &q);
            worst = worst.max(step.amax());
            let mut qdot = step * gain;
            // At most 0.2 of each joint's speed limit, as the control laws.
            let mut scale: f64 = 1.0;
            for (i, v) in qdot.iter().enumerate() {
                let lim = 0.2 * chain.joints[i].max_velocity_rad_s;
                if v.abs() > lim && lim > 0.0 {
                    scale = scale.min(lim / v.abs());
                }
            }
            qdot *= scale;
            commands.push(qdot);
        }
        if worst < 1e-3 {
            return Ok(k);
        }
        for (arm, qdot) in world.arms.iter_mut().zip(&commands) {
            if !qdot.iter().all(|v| v.is_finite()) {
                bail!("non-finite posture command for the {} arm", arm.side.name());
            }
            arm.robot.command_joint_velocities(qdot)?;
            arm.robot.advance(dt)?;
            arm.robot.stop()?;
        }
        world.step_count += 1;
    }
    Ok(max_steps)
}

/// Run step 1 then step 2.
pub fn run_full_task(
    scenario: &FullTaskScenario,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FullTaskOutcome> {
    run_full_task_recorded(scenario, seed, progress, None)
}

/// [`run_full_task`], recording both steps as MCAP when `record` is given
/// ([`crate::record::full_task_step1`], [`crate::record::FullTaskRecorder`]).
pub fn run_full_task_recorded(
    scenario: &FullTaskScenario,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
    record: Option<&crate::record::RecordOptions>,
) -> Result<FullTaskOutcome> {
    let (step1, mut world, recorder) =
        crate::demo::run_trial_recording(&scenario.step1, seed, progress, |lp, taught| {
            record
                .map(|r| crate::record::full_task_step1(r, scenario, seed, lp, taught))
                .transpose()
        })?;
    let posture_steps = if step1.summary.converged {
        restore_posture(&mut world, 250)?
    } else {
        0
    };
    let mut al = AlignLoop::new(world, scenario.clone())?;
    let mut recorder = recorder
        .map(|r| crate::record::FullTaskRecorder::start(r, &al))
        .transpose()?;
    // Initial relative error: re-created from the step 1 start joints.
    let (ip, ir) = {
        let saved: Vec<DVector<f64>> = al.world.joint_positions()?;
        let starts: Vec<DVector<f64>> = step1
            .records
            .first()
            .map(|r| {
                r.arms
                    .iter()
                    .map(|a| DVector::from_vec(a.q_rad.clone()))
                    .collect()
            })
            .unwrap_or_default();
        for (arm, q) in al.world.arms.iter_mut().zip(&starts) {
            arm.robot = vservo_control::SimRobot::new(arm.robot.chain().clone(), q.clone())?;
        }
        let e = al.relative_error()?;
        for (arm, q) in al.world.arms.iter_mut().zip(&saved) {
            arm.robot = vservo_control::SimRobot::new(arm.robot.chain().clone(), q.clone())?;
        }
        e
    };
    let mut records = Vec::new();
    let mut status = String::from("ok");
    if !step1.summary.converged {
        status = format!("step 1 did not converge: {}", step1.summary.status);
    } else {
        while !al.done() {
            if al.steps >= scenario.max_steps {
                status = format!("step 2: budget of {} steps exhausted", scenario.max_steps);
                break;
            }
            let q_before = match recorder {
                Some(_) => al.world.joint_positions()?,
                None => Vec::new(),
            };
            records.push(al.step()?);
            if let (Some(r), Some(last)) = (recorder.as_mut(), records.last()) {
                r.record_step(&al, &q_before, last)?;
            }
            if let Some(p) = progress {
                p.inc(1);
            }
            if let Some(why) = &al.stopped {
                status = format!("stopped in step 2: {why}");
                break;
            }
        }
    }
    let switches = al
        .active
        .events()
        .iter()
        .map(|ev| {
            (
                ev.activated.name().to_string(),
                al.start_s + ev.update as f64 * al.world.scenario.control.dt_s,
            )
        })
        .collect();
    let (p, r) = al.relative_error()?;
    let qs = al.world.joint_positions()?;
    let idx = (al.world.step_count + al.steps) as u64 + 7;
    let ff = al.world.render_camera(
        &al.world.camera.clone(),
        &al.world.cam_from_base.clone(),
        &qs,
        idx,
    )?;
    let mp = al.mobile_cam_from_base()?;
    let fm = al
        .world
        .render_camera(&al.mobile_camera.clone(), &mp, &qs, idx)?;
    let converged = al.done() && status == "ok";
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(FullTaskOutcome {
        step1,
        posture_steps,
        step2: records,
        switches,
        converged,
        status,
        final_position_error_mm: p,
        final_orientation_error_deg: r,
        initial_position_error_mm: ip,
        initial_orientation_error_deg: ir,
        last_frames: (
            Frame::new(0, "head_left", FrameImage::Rgb(ff.image)),
            Frame::new(0, al.scenario.mobile.id.clone(), FrameImage::Rgb(fm.image)),
        ),
    })
}

/// `summary.json` of a full-task run.
#[derive(Debug, Clone, Serialize)]
pub struct FullTaskSummary {
    /// Scenario name.
    pub scenario: String,
    /// Trial seed.
    pub seed: u64,
    /// Both steps done.
    pub converged: bool,
    /// Control steps, both steps.
    pub steps: usize,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// Largest scaled sub-task error at the end (1 = its switching threshold).
    pub final_feature_error_px: f64,
    /// Plug terminal point minus socket terminal point, base axes, mm.
    pub final_position_error_mm: [f64; 3],
    /// Plug orientation against the facing socket (rotation vector, base axes), deg.
    pub final_orientation_error_deg: [f64; 3],
    /// The same at the start of step 1.
    pub initial_position_error_mm: [f64; 3],
    /// The same at the start of step 1.
    pub initial_orientation_error_deg: [f64; 3],
    /// Smallest joint-limit margin over the run, rad.
    pub joint_limit_margin_min_rad: f64,
    /// Step 1 and the sub-tasks of step 2 with their start and end times.
    pub phases: Vec<crate::run_folder::Phase>,
    /// Switch instants of the sub-tasks (name, s).
    pub switches: Vec<(String, f64)>,
    /// `ok` or why it stopped.
    pub status: String,
    /// Step 1's own summary.
    pub step1: crate::demo::RunSummary,
}

/// Write the run folder of a full task.
pub fn write_full_task_folder(
    dir: &std::path::Path,
    scenario: &FullTaskScenario,
    seed: u64,
    out: &FullTaskOutcome,
) -> Result<FullTaskSummary> {
    use crate::plots::{time_series, Series};
    use crate::run_folder::{self, Phase};
    run_folder::create(dir)?;
    crate::demo::write_run_folder(&dir.join("step1"), &out.step1)?;
    let dt = scenario.step1.control.dt_s;
    let t1 = out.step1.summary.sim_time_s;
    let t_end = out.step2.last().map_or(t1, |r| r.t_s + dt);
    let mut phases = vec![Phase {
        name: "step1-pre-align".into(),
        start_s: 0.0,
        end_s: t1,
    }];
    let t2 = t1 + out.posture_steps as f64 * dt;
    if out.posture_steps > 0 {
        phases.push(Phase {
            name: "posture".into(),
            start_s: t1,
            end_s: t2,
        });
    }
    let mut starts: Vec<(String, f64)> = vec![("co-planar M".into(), t2)];
    starts.extend(out.switches.iter().cloned());
    for (k, (name, t)) in starts.iter().enumerate() {
        let end = starts.get(k + 1).map_or(t_end, |n| n.1);
        phases.push(Phase {
            name: format!("step2-{name}"),
            start_s: *t,
            end_s: end,
        });
    }
    let margin = out
        .step2
        .iter()
        .map(|r| r.limit_margin_rad)
        .fold(out.step1.summary.joint_limit_margin_min_rad, f64::min);
    let summary = FullTaskSummary {
        scenario: scenario.name.clone(),
        seed,
        converged: out.converged,
        steps: out.step1.summary.steps + out.step2.len(),
        sim_time_s: t_end,
        final_feature_error_px: out.step2.last().map_or(f64::NAN, |r| {
            r.scaled_errors.iter().copied().fold(0.0, f64::max)
        }),
        final_position_error_mm: out.final_position_error_mm,
        final_orientation_error_deg: out.final_orientation_error_deg,
        initial_position_error_mm: out.initial_position_error_mm,
        initial_orientation_error_deg: out.initial_orientation_error_deg,
        joint_limit_margin_min_rad: margin,
        phases,
        switches: out.switches.clone(),
        status: out.status.clone(),
        step1: out.step1.summary.clone(),
    };
    run_folder::write_json(&dir.join("summary.json"), &summary)?;
    // steps.csv of step 2.
    let mut w = csv::Writer::from_path(dir.join("steps.csv"))?;
    let mut header = vec!["t_s".to_string(), "active".into()];
    for n in ["coplanar_m", "colinear_f", "copoint_m", "copoint_f"] {
        header.push(format!("scaled_error_{n}"));
    }
    for (cam, obj) in [
        ("m", "plug"),
        ("m", "socket"),
        ("f", "plug"),
        ("f", "socket"),
    ] {
        for f in ["rho_px", "theta_rad", "k_px", "n_u_px", "n_v_px"] {
            header.push(format!("{obj}_{cam}_{f}"));
        }
    }
    header.extend(
        [
            "rel_x_mm",
            "rel_y_mm",
            "rel_z_mm",
            "rel_rx_deg",
            "rel_ry_deg",
            "rel_rz_deg",
        ]
        .map(String::from),
    );
    header.extend((1..=7).map(|j| format!("right_qdot{j}_rad_s")));
    w.write_record(&header)?;
    for r in &out.step2 {
        let mut row = vec![format!("{:.4}", r.t_s), r.active.join("+")];
        row.extend(r.scaled_errors.iter().map(|v| format!("{v:.5}")));
        row.extend(r.features.iter().flatten().map(|v| format!("{v:.5}")));
        row.extend(
            r.relative_position_mm
                .iter()
                .chain(&r.relative_orientation_deg)
                .map(|v| format!("{v:.4}")),
        );
        row.extend(r.qdot_rad_s.iter().map(|v| format!("{v:.6}")));
        w.write_record(&row)?;
    }
    w.flush()?;
    for (name, f) in [
        ("last_fixed.png", &out.last_frames.0),
        ("last_mobile.png", &out.last_frames.1),
    ] {
        if let FrameImage::Rgb(img) = &f.image {
            img.save(dir.join(name))
                .with_context(|| format!("{}: cannot write", dir.join(name).display()))?;
        }
    }
    // Figures like Fig. 10-12 of the paper.
    let series = |label: &str, f: &dyn Fn(&AlignRecord) -> f64| Series {
        label: label.into(),
        points: out.step2.iter().map(|r| (r.t_s, f(r))).collect(),
    };
    let mut figs: Vec<(&str, &str, &str, Vec<Series>, bool)> = Vec::new();
    for (k, (fname, title, unit)) in [
        ("rho.png", "Centerline rho (Fig. 10a)", "rho (px)"),
        ("theta.png", "Centerline theta (Fig. 10b)", "theta (rad)"),
        ("k.png", "Terminal point k (Fig. 10c)", "k (px)"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut v = Vec::new();
        for (i, lab) in ["plug M", "socket M", "plug F", "socket F"]
            .iter()
            .enumerate()
        {
            // Show |rho| and |k|: the two objects' lines are oriented oppositely.
            v.push(series(lab, &move |r: &AlignRecord| {
                if k == 1 {
                    r.features[i][k]
                } else {
                    r.features[i][k].abs()
                }
            }));
        }
        figs.push((fname, title, unit, v, false));
    }
    figs.push((
        "subtask_errors.png",
        "Sub-task errors, scaled by their switching thresholds (Fig. 11)",
        "scaled error",
        (0..4)
            .map(|i| {
                series(
                    ["co-planar M", "co-linear F", "co-point M", "co-point F"][i],
                    &move |r: &AlignRecord| r.scaled_errors[i],
                )
            })
            .collect(),
        true,
    ));
    figs.push((
        "relative_position.png",
        "Plug terminal - socket terminal (Fig. 12a)",
        "mm",
        (0..3)
            .map(|i| {
                series(["x", "y", "z"][i], &move |r: &AlignRecord| {
                    r.relative_position_mm[i]
                })
            })
            .collect(),
        false,
    ));
    figs.push((
        "relative_orientation.png",
        "Plug orientation error (Fig. 12b)",
        "deg",
        (0..3)
            .map(|i| {
                series(["rx", "ry", "rz"][i], &move |r: &AlignRecord| {
                    r.relative_orientation_deg[i]
                })
            })
            .collect(),
        false,
    ));
    for (name, title, y, s, log) in figs {
        if let Err(e) = time_series(&dir.join("plots").join(name), title, y, &s, log) {
            eprintln!("warning: plot {name} not written: {e:#}");
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::row_median;
    use nalgebra::DVector;

    #[test]
    fn row_median_takes_each_row_separately() {
        let vs = [
            DVector::from_vec(vec![1.0, 10.0]),
            DVector::from_vec(vec![5.0, -3.0]),
            DVector::from_vec(vec![2.0, 100.0]),
        ];
        assert_eq!(row_median(vs.iter()).as_slice(), &[2.0, 10.0]);
        // An even count: the mean of the two middle values; one vector: itself.
        assert_eq!(row_median(vs[..2].iter()).as_slice(), &[3.0, 3.5]);
        assert_eq!(row_median(vs[2..].iter()).as_slice(), &[2.0, 100.0]);
        assert_eq!(row_median(vs[..0].iter()).len(), 0);
    }
}
