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
//! Not in the paper, each a scenario field (the built-in scenarios turn them on):
//! * `correct_alignment_bias`: the error the measurements show at exact alignment is predicted
//!   from the models (a render there, [`AlignLoop::predicted_error_at_alignment`]) and
//!   subtracted.
//! * `error_median_frames`: the error of a step is the per-row median of the last n errors.
//! * A tip mark out of sight while its co-point sub-task is inactive is a value, not a stop.

use crate::tasks::pre_align::PreAlignLoop;
use nalgebra::DVector;
use serde::Serialize;
use vservo_calib::Camera;
use vservo_control::multitask::{ActiveMatrix, MobileCameraMount};
use vservo_datasets::HeldObject;
use vservo_vision::Frame;

pub mod align;
pub mod episode;
pub mod objects;
pub mod record;
pub mod report;
pub mod scenario;
pub mod trials;

pub use episode::*;
pub use objects::*;
pub use report::*;
pub use scenario::*;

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
    /// The pre-alignment loop step 1 left: its world (scene, fixed camera, robots) and its
    /// controller (models, taught joints). Step 2 is not yet split into a world and a
    /// controller of its own: it reads the world's truth only to render, to evaluate, and for
    /// the prediction of the error at alignment ([`AlignLoop::predicted_error_at_alignment`]).
    pub pre: PreAlignLoop,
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
    /// The fixed and mobile frames of the last step (what [`record`](crate::tasks::full_task::record) records).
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
