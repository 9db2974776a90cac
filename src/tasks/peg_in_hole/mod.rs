//! `vservo demo peg-in-hole`: the three-phase assembly of uncalibrated-peg-in-hole (section II-C,
//! V) on rendered frames.
//!
//! A KUKA KR210 L150 on a rotation plate carries the 1500 × 16 mm rod; the plate encoder makes
//! the tip land up to ±50 mm off (seeded). Phase 1: a PTP move to the approach pose under the
//! camera. Phase 2: uncalibrated adaptive servoing to `O_m` (attitude, collinearity,
//! longitudinal; [`vservo_control::uncalibrated`]) on features of the moving-edge rod tracker on
//! rendered 2592 × 2048 frames, starting from a coarse `M` (intrinsics off by up to 10 %, camera
//! pose by up to 20 mm / 3°: our bounds, the paper gives none) and the nominal tool while the
//! true rod's end face is off it by up to 2 mm across and 10 mm along the axis (our bounds, see
//! [`PegInHoleScenario::tool_offset_axial_max_m`]); the camera and tool parameters are
//! estimated (section VI). Phase 3: a PTP move by the known `O_m → probe` transform and the
//! insertion into the 18 mm opening, checked against the clearance. The same start is also run
//! with classical IBVS whose interaction matrix comes from the same coarse calibration.
//!
//! Choices (see the issue note): the servo's end-effector frame is a TCP at the rod tip; the
//! plate moves the tip perpendicular to the camera's viewing ray (the plate axis lies behind the
//! robot on the ray's horizontal projection), because the depth along that ray is observed only
//! through the 45 px width of the rod.
//!
//! Deviations from the paper in the default scenario (see the issue note for the numbers):
//! - the width term (`width_gain_per_s` 1/s, aligned when the 20-frame mean `|Δw|` is below
//!   0.005 px): the along-ray depth of the tip is seen only through the rod width, 0.034 px/mm
//!   at 1.1 m, a mode that Eq. 12 corrects about 10⁴ times more slowly than the others, while the
//!   probe's radial clearance is 1 mm and the probe axis is the rod axis at `O_m`, perpendicular to
//!   that ray (edge-on end face), so every along-ray millimetre is a lateral millimetre at the
//!   probe;
//! - the attitude switch compares the 20-frame mean of `Δy_v` with 20 px instead of the current
//!   `|Δy_v|` with 1 px: with 1 grey level of noise the far vanishing point jitters by about
//!   30 px (20 px there is about 0.06° of rod direction, 0.1 mm at the probe).

use serde::Serialize;
use vservo_datasets::peg_in_hole::InsertionCheck;

/// The scenario: layout, servo settings, errors drawn per trial, rendering.
pub mod method;
pub mod record;
pub mod report;
pub mod scenario;
pub mod trial;
pub mod world;

#[allow(unused_imports)] // its items are pub(super): shared by the sibling modules
use method::*;

pub use method::PegControllerModel;
pub use report::*;
pub use scenario::*;
pub use trial::*;
pub use world::*;

/// Phase-2 method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's uncalibrated adaptive servoing (Eq. 12, 15) with the three phases.
    Adaptive,
    /// Classical IBVS on `[y_v, y_p1, y_p2]` with the interaction matrix of the coarse `M`.
    Ibvs,
}

/// One control step of phase 2.
#[derive(Debug, Clone, Serialize)]
pub struct StepRecord {
    /// Time since the start of phase 2, s.
    pub t_s: f64,
    /// Phase name.
    pub phase: String,
    /// `|Δy_v|` (Eq. 8), px.
    pub vanishing_error_px: f64,
    /// Collinearity error `max |Δy_di|`, px.
    pub translation_error_px: f64,
    /// Longitudinal error `max |Δy_pi|` (Eq. 9), px.
    pub longitudinal_error_px: f64,
    /// Width error `Δw` (`vservo_control::uncalibrated::width_error`), px.
    pub width_error_px: f64,
    /// Tip error along the camera's viewing ray of the tip at `O_m`, mm.
    pub tip_along_ray_mm: f64,
    /// Lyapunov function Eq. 16 (adaptive only), with the true `M`.
    pub lyapunov: f64,
    /// `|θ̂ − θ| / |θ|` of the vanishing point, point 1 and point 2 (adaptive only).
    pub parameter_error: [f64; 3],
    /// Tip position error against `O_m`, world frame, mm.
    pub tip_error_mm: [f64; 3],
    /// Commanded TCP twist `[v (m/s); ω (rad/s)]`, robot base frame.
    pub twist: [f64; 6],
    /// Joint positions, rad.
    pub q_rad: Vec<f64>,
}

/// Result of one method on one trial.
#[derive(Debug, Clone, Serialize)]
pub struct MethodOutcome {
    /// Which method.
    pub method: Method,
    /// The servo ended below 1 px longitudinal error.
    pub converged: bool,
    /// How phase 2 ended.
    pub status: crate::runtime::summary::RunStatus,
    /// Phase-2 frames.
    pub steps: usize,
    /// Phase-2 duration, s.
    pub servo_time_s: f64,
    /// Final longitudinal error, px.
    pub final_feature_error_px: f64,
    /// Rod pose error at the end of phase 2 against `O_m` (tip position in the `O_m` frame),
    /// mm.
    pub om_position_error_mm: [f64; 3],
    /// ... rotation vector in the `O_m` frame, degrees.
    pub om_orientation_error_deg: [f64; 3],
    /// Tip error at the end of phase 2 along the camera's viewing ray of the tip (observed only
    /// through the rod's image width), mm.
    pub om_error_along_ray_mm: f64,
    /// Tip error perpendicular to the viewing ray and to the rod axis (seen directly), mm.
    pub om_error_across_ray_mm: f64,
    /// Tip position error at insertion (probe frame), mm.
    pub final_position_error_mm: [f64; 3],
    /// Rotation error at insertion (probe frame), degrees.
    pub final_orientation_error_deg: [f64; 3],
    /// The insertion check, when phase 3 ran.
    pub insertion: Option<InsertionCheck>,
    /// Phase switches of phase 2 (name, time s).
    pub switches: Vec<(String, f64)>,
    /// Smallest joint-limit margin over the run, rad.
    pub joint_limit_margin_min_rad: f64,
    /// Every phase-2 step.
    #[serde(skip)]
    pub records: Vec<StepRecord>,
}

/// One trial: the drawn errors and both methods.
#[derive(Debug, Clone, Serialize)]
pub struct TrialOutcome {
    /// Seed.
    pub seed: u64,
    /// Tip error caused by the plate, mm (signed, along the plate's tangent).
    pub plate_tip_error_mm: f64,
    /// Coarse calibration: relative errors of fx, fy, cx, cy.
    pub intrinsics_error: [f64; 4],
    /// Coarse calibration: camera position error, mm.
    pub camera_position_error_mm: f64,
    /// Coarse calibration: camera rotation error, degrees.
    pub camera_rotation_error_deg: f64,
    /// Tool error: the true rod's end face in the nominal TCP frame (x, y across the axis, z
    /// along it), mm.
    pub tool_offset_mm: [f64; 3],
    /// Phase 1 (PTP) duration, s.
    pub ptp_time_s: f64,
    /// The paper's method.
    pub adaptive: MethodOutcome,
    /// Classical IBVS with the same coarse calibration.
    pub ibvs: MethodOutcome,
}
