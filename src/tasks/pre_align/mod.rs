//! The first closed loop (step 1 of dual-arm-multicamera-ibvs, section 5.1): rendered frames of
//! the fixed head camera → blob centroids of four markers per end-effector → point IBVS with
//! null-space joint-limit avoidance (Eq. 22-28) → two simulated 7-DOF SDA5F arms.
//!
//! Each arm servoes its own four markers to the features rendered at its taught pre-alignment
//! pose. Features always come from the images (blob tracking), never from the renderer's ground
//! truth; the robot model and the camera calibration are used for what the paper uses them for:
//! the depths in the interaction matrix and the Jacobian `W J` (Eq. 20-23), plus the seeds that
//! tell the tracker which blob is which marker in the first frame.
//!
//! The loop is two values that meet at one seam ([`crate::runtime::seam`]): the simulated
//! [`PreAlignWorld`] (true camera and pose, scene, plate mounts, robots; renders frames,
//! integrates commands, evaluates) and the [`PreAlignController`] (the scenario's nominal
//! models, the calibrated camera model, trackers, the law), which sees only stamped frames and
//! joint positions and returns joint velocities. [`PreAlignLoop`] holds both for the stepped
//! simulation; the controller never holds a reference to the world.

use crate::runtime::seam::World;
use crate::runtime::summary::StopCause;
use crate::tasks::pre_align::scenario::{PreAlignScenario, Side};
use anyhow::Result;
use nalgebra::{DVector, Isometry3, Point3};
use vservo_calib::{Camera, ImagePoint};
use vservo_control::{PlannedWaypoints, SerialChain, SimRobot, SteppedRobot};
use vservo_vision::{Blob, BlobTracker, Frame, Tracked};

pub mod controller;
pub mod drivers;
pub mod episode;
pub mod plots;
pub mod record;
pub mod replay;
pub mod scenario;
pub mod setup;
pub mod world;
pub mod world_error;

pub use controller::*;
pub use setup::*;
pub use world::*;
pub use world_error::WorldErrorSpec;

/// What the controller knows and tracks of one arm: its kinematic model, taught joints and
/// nominal marker plate, the desired features measured at the taught pose, its tracker.
pub struct ArmController {
    /// Which arm.
    pub side: Side,
    /// The controller's kinematic model of the arm (nominal).
    pub chain: SerialChain,
    /// Joint positions at the taught pose.
    pub taught_q: DVector<f64>,
    /// Where the marker plate sits on the tool (nominal mount).
    pub tool_from_plate: Isometry3<f64>,
    /// Marker centres in the plate frame (nominal layout).
    pub markers_plate_m: [Point3<f64>; 4],
    /// Desired features s* (pixels), measured in the frame at the taught pose.
    pub desired_px: Vec<ImagePoint>,
    /// Depths of the markers at the taught pose (model), metres.
    pub desired_depth_m: Vec<f64>,
    /// Frame-to-frame tracker of the four markers.
    pub tracker: BlobTracker,
    /// Current features (last frame), `None` for a lost marker.
    pub current_px: Vec<Option<ImagePoint>>,
    /// Why the arm was stopped, if it was.
    pub stopped: Option<String>,
    /// The kind of [`stopped`](Self::stopped).
    pub stop_cause: Option<StopCause>,
    /// Last joint-velocity command, rad/s.
    pub last_qdot: DVector<f64>,
}

impl ArmController {
    /// Marker centres in the camera frame at joint positions `q` (the controller's models).
    pub fn markers_cam(
        &self,
        q: &DVector<f64>,
        cam_from_base: &Isometry3<f64>,
    ) -> Result<Vec<Point3<f64>>> {
        let cam_from_plate = cam_from_base * self.chain.forward(q)? * self.tool_from_plate;
        Ok(self
            .markers_plate_m
            .iter()
            .map(|p| cam_from_plate * p)
            .collect())
    }
    /// Largest distance of a current feature to its desired one (infinite when one is lost).
    pub fn max_error_px(&self) -> f64 {
        self.max_error_to_px(&self.desired_px)
    }
    /// Store the tracker's output as the current features; the first lost marker stops the arm
    /// with a status naming it (`what` says when it was lost).
    pub fn take_measurements(&mut self, found: &[Tracked<Blob>], what: &str) {
        self.take_measurements_min(found, what, found.len());
    }

    /// [`take_measurements`](Self::take_measurements) that stops the arm only when fewer than
    /// `min_tracked` markers are tracked (a hidden marker is `None` in `current_px` meanwhile;
    /// the status names the first lost marker and how many were tracked).
    pub fn take_measurements_min(
        &mut self,
        found: &[Tracked<Blob>],
        what: &str,
        min_tracked: usize,
    ) {
        self.current_px = found
            .iter()
            .map(|m| m.tracked().map(|b| b.centroid))
            .collect();
        let tracked = found.iter().filter(|m| m.is_tracked()).count();
        if tracked >= min_tracked.min(found.len()) {
            return;
        }
        if let Some((k, r)) = found
            .iter()
            .enumerate()
            .find_map(|(k, m)| m.lost_reason().map(|r| (k, r)))
        {
            let count = if tracked + 1 < found.len() {
                format!("; {tracked} of {} markers tracked", found.len())
            } else {
                String::new()
            };
            self.stop_cause = Some(StopCause::FeatureLost);
            self.stopped = Some(format!(
                "marker {}/{k} {what} ({r}{count})",
                self.side.name()
            ));
        }
    }

    /// Largest distance of a tracked feature to its target (hidden markers are skipped; 0 when
    /// none is tracked).
    pub fn max_visible_error_to_px(&self, targets: &[ImagePoint]) -> f64 {
        self.current_px
            .iter()
            .zip(targets)
            .filter_map(|(c, d)| c.map(|c| c.distance_px(d)))
            .fold(0.0, f64::max)
    }

    /// Largest distance of a current feature to a target feature set (infinite when lost).
    pub fn max_error_to_px(&self, targets: &[ImagePoint]) -> f64 {
        self.current_px
            .iter()
            .zip(targets)
            .map(|(c, d)| c.map_or(f64::INFINITY, |c| c.distance_px(d)))
            .fold(0.0, f64::max)
    }
    /// Norm of the stacked error vector e = s - s* (Eq. 24), pixels.
    pub fn error_norm_px(&self) -> f64 {
        self.current_px
            .iter()
            .zip(&self.desired_px)
            .map(|(c, d)| c.map_or(f64::INFINITY, |c| c.distance_px(d).powi(2)))
            .sum::<f64>()
            .sqrt()
    }
}

/// What one control step did.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// Simulation time at the frame, seconds.
    pub t_s: f64,
    /// Per arm (scenario order): current features (NaN when lost), desired features, joints,
    /// command, error norm and max point error.
    pub arms: Vec<ArmStepRecord>,
    /// Index of the current waypoint (1..=n) when planning, `None` otherwise.
    pub waypoint: Option<usize>,
}

/// One arm's part of a [`StepRecord`].
#[derive(Debug, Clone)]
pub struct ArmStepRecord {
    /// u0, v0, u1, v1, ... (NaN for a lost marker).
    pub s_px: Vec<f64>,
    /// Desired u0, v0, ...
    pub s_star_px: Vec<f64>,
    /// Joint positions at the frame, rad.
    pub q_rad: Vec<f64>,
    /// Command sent after the frame, rad/s.
    pub qdot_rad_s: Vec<f64>,
    /// ‖e‖, pixels.
    pub error_norm_px: f64,
    /// max_i ‖s_i − s_i*‖, pixels.
    pub max_error_px: f64,
    /// Smallest distance of a joint to its limit, rad.
    pub limit_margin_rad: f64,
    /// The reference the arm servoes to at this step: the current waypoint when planning, else
    /// the desired features (u0, v0, ...).
    pub target_px: Vec<f64>,
    /// max_i ‖s_i − target_i‖, pixels.
    pub target_max_error_px: f64,
    /// Smallest distance of a tracked marker centroid to the image border, pixels.
    pub border_margin_px: f64,
}

/// A switch to the next waypoint.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WaypointSwitch {
    /// Time of the frame that triggered it, seconds.
    pub t_s: f64,
    /// The waypoint switched to.
    pub to_index: usize,
    /// Largest marker error to the waypoint left behind, pixels (both arms).
    pub max_error_px: f64,
}

/// The visual path plan being followed.
#[derive(Debug, Clone)]
pub struct PlanState {
    /// Waypoints 0..=n of both arms; the last one is the measured desired feature set.
    pub waypoints: PlannedWaypoints,
    /// Current waypoint (1..=n).
    pub index: usize,
    /// Every switch so far.
    pub switches: Vec<WaypointSwitch>,
}

/// The controller of the pre-alignment loop: nominal models, the calibration it was given, the
/// trackers, the plan, the law's state. It sees the world only through the frames and joint
/// positions handed to [`PreAlignController::step`].
pub struct PreAlignController {
    /// The scenario it runs (its nominal models and control settings).
    pub scenario: PreAlignScenario,
    /// The controller's model of the fixed camera (the true camera unless the scenario has a
    /// `calibration_error`): planning, depths and interaction matrices use it.
    pub model_camera: Camera,
    /// The controller's model of `cam_from_base`.
    pub model_cam_from_base: Isometry3<f64>,
    /// Both arms.
    pub arms: Vec<ArmController>,
    /// Steps done.
    pub step_count: usize,
    /// Trial seed: the simulated measurement noise (`measurement_noise_px`) added to the
    /// tracked centroids derives from it.
    pub seed: u64,
    /// Consecutive steps below the convergence threshold.
    below_count: usize,
    /// Step of the last waypoint switch (0 before the first).
    progress_step: usize,
    /// The visual path plan, when planning.
    pub plan: Option<PlanState>,
}

/// The stepped simulation of the loop: the world and the controller, side by side (driving
/// robots `R`: the kinematic [`SimRobot`] by default, or drivers of real or fake controllers,
/// [`PreAlignLoop::with_robots`]).
pub struct PreAlignLoop<R = SimRobot> {
    /// The simulated world (truth: read by the renderer, the robots and the evaluation only).
    pub world: PreAlignWorld<R>,
    /// The controller.
    pub ctl: PreAlignController,
}

impl PreAlignController {
    /// A controller before teaching: its scenario, the camera model and pose it was given, its
    /// arms' models; `seed` drives the simulated measurement noise.
    pub fn new(
        scenario: PreAlignScenario,
        model_camera: Camera,
        model_cam_from_base: Isometry3<f64>,
        arms: Vec<ArmController>,
        seed: u64,
    ) -> Self {
        Self {
            scenario,
            model_camera,
            model_cam_from_base,
            arms,
            step_count: 0,
            seed,
            below_count: 0,
            progress_step: 0,
            plan: None,
        }
    }

    /// Forget the run so far (stops, convergence count, plan), keeping what was taught: before
    /// the trackers are started again on other robots.
    pub fn restart(&mut self) {
        self.step_count = 0;
        self.below_count = 0;
        self.progress_step = 0;
        self.plan = None;
        for a in &mut self.arms {
            a.stopped = None;
            a.stop_cause = None;
        }
    }
}

impl<R: SteppedRobot> PreAlignLoop<R> {
    /// Steps done.
    pub fn step_count(&self) -> usize {
        self.ctl.step_count
    }

    /// True when the controller converged.
    pub fn converged(&self) -> bool {
        self.ctl.converged()
    }

    /// Current joint positions of every arm.
    pub fn joint_positions(&self) -> Result<Vec<DVector<f64>>> {
        self.world.joint_positions()
    }

    /// The frame the next [`step`](Self::step) processes: rendered at the current joints, `None`
    /// for step 0 (its features come from the tracker initialisation).
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        let obs = self.world.observe(self.ctl.step_count as u64)?;
        Ok(obs.frames.into_iter().next())
    }

    /// One control period on a given frame (rendered by [`next_frame`](Self::next_frame) or
    /// replayed from a recording): the controller tracks and commands at the world's joint
    /// positions, the world executes the commands. `None` keeps the current features.
    pub fn step_on_frame(&mut self, frame: Option<&Frame>) -> Result<StepRecord> {
        let qs = self.world.joint_positions()?;
        let (commands, record) = self.ctl.step_frame(frame, &qs)?;
        self.world.apply(&commands)?;
        Ok(record)
    }

    /// One control period: render the frame at the current joints, track, command, integrate.
    pub fn step(&mut self) -> Result<StepRecord> {
        let frame = self.next_frame()?;
        self.step_on_frame(frame.as_ref())
    }
}
