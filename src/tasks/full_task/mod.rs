//! The full plug-socket task of dual-arm-multicamera-ibvs: step 1 (the pre-alignment loop of
//! [`crate::tasks::pre_align`], with visual path planning) and step 2 (section 5.2): the left arm holds the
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
//! Not in the paper, each a scenario field:
//! * `correct_alignment_bias` (on unless a scenario sets it false, also in scenario files that
//!   omit it): the error the measurements show at exact alignment is predicted from the
//!   controller's nominal models (a render of its model of the cell there,
//!   [`AlignController::predicted_error_at_alignment`]) and subtracted.
//! * `error_median_frames` (the built-ins: 7; 1 when omitted): the error of a step is the per-row
//!   median of the last n errors.
//! * A tip mark out of sight while its co-point sub-task is inactive is a value, not a stop.
//!
//! The world and the controller: [`AlignLoop`] holds the world step 1 left (robots on the true
//! kinematics, the true cameras and scene, the true held objects [`WorldObjects`] with their
//! grasp and geometry errors) and renders, executes and evaluates; [`AlignController`] holds what
//! a real controller has (nominal objects, nominal chains, the camera models it was given, its
//! own model of the cell for the prediction) and sees frames and joint readings only.

use crate::tasks::pre_align::PreAlignLoop;
use serde::Serialize;
use vservo_calib::Camera;
use vservo_control::multitask::MobileCameraMount;
use vservo_vision::Frame;

pub mod align;
pub mod controller;
pub mod episode;
pub mod objects;
pub mod record;
pub mod report;
pub mod scenario;
pub mod trials;
pub mod truth;

pub use controller::*;
pub use episode::*;
pub use objects::*;
pub use report::*;
pub use scenario::*;
pub use truth::*;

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

/// Step 2: the world step 1 left (its robots, cameras and scene), the true mobile camera and
/// held objects, and the controller ([`AlignController`]) beside it. The world half renders,
/// executes and evaluates; the controller sees frames and joint readings only.
pub struct AlignLoop {
    /// The pre-alignment loop step 1 left: its world (scene, fixed camera, robots) and its
    /// controller (models, taught joints), which step 2's controller reads.
    pub pre: PreAlignLoop,
    /// The scenario.
    pub scenario: FullTaskScenario,
    /// The mobile camera as it is (world).
    pub mobile_camera: Camera,
    /// Its mount on the right arm as it is (world).
    pub mount: MobileCameraMount,
    /// The held objects as they are (world: grasp and geometry errors).
    pub objects: WorldObjects,
    /// The controller of step 2.
    pub ctl: AlignController,
    /// Steps done in step 2.
    pub steps: usize,
    /// Time at which step 2 started, seconds.
    pub start_s: f64,
    /// Why step 2 stopped, when it did.
    pub stopped: Option<String>,
    /// The fixed and mobile frames of the last step (what [`record`](crate::tasks::full_task::record) records).
    pub last_frames: Option<(Frame, Frame)>,
    right: usize,
    left: usize,
}

/// Renders averaged by [`AlignLoop::predicted_error_at_alignment`].
pub const ALIGNMENT_PREDICTION_FRAMES: u64 = 16;

/// Colour of the socket's tip mark: yellow, so that the two tip marks, which come within a few
/// pixels of each other near alignment, are never confused.
pub const SOCKET_TIP_RGB: [u8; 3] = [240, 220, 30];
