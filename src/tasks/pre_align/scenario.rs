//! Scenario files: everything a closed-loop run needs, as one serde document (JSON).
//!
//! `vservo demo pre-align --print-scenario` writes the built-in scenario so a user can edit it and
//! run it back with `--scenario FILE`.

use anyhow::{bail, Context, Result};
use nalgebra::{DVector, Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;
use vservo_calib::{Camera, Distortion};
use vservo_control::{look_at, rpy_isometry, IbvsOptions};
use vservo_datasets::RenderOptions;
use vservo_vision::BlobParams;

/// The fixed (head) camera: intrinsics from a field of view and its pose in the robot base.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FixedCameraSpec {
    /// Camera id written into frames and files.
    pub id: String,
    /// Horizontal field of view, degrees (square pixels, centred principal point).
    pub hfov_deg: f64,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Lens distortion (OpenCV k1 k2 p1 p2 k3).
    pub distortion: Distortion,
    /// Optical centre in the robot base frame, metres.
    pub eye_base_m: [f64; 3],
    /// Point the optical axis goes through, base frame, metres.
    pub target_base_m: [f64; 3],
    /// Direction that appears up in the image, base frame.
    pub up_base: [f64; 3],
    /// Calibrated intrinsics; when present they replace `hfov_deg`, the image size and
    /// `distortion` (`vservo demo --camera FILE` fills it from a ROS camera_info YAML).
    pub intrinsics: Option<Camera>,
}

impl Default for FixedCameraSpec {
    fn default() -> Self {
        // A head camera above the SDA5F torso looking down at the workspace in front of it.
        Self {
            id: "head_left".into(),
            hfov_deg: 65.0,
            width_px: 640,
            height_px: 480,
            distortion: Distortion {
                k1: -0.05,
                k2: 0.01,
                ..Distortion::NONE
            },
            eye_base_m: [0.05, 0.0, 1.50],
            target_base_m: [0.50, 0.0, 1.08],
            up_base: [0.0, 0.0, 1.0],
            intrinsics: None,
        }
    }
}

impl FixedCameraSpec {
    /// The camera model.
    pub fn camera(&self) -> Result<Camera> {
        if let Some(c) = &self.intrinsics {
            c.validate().context("scenario camera intrinsics")?;
            return Ok(c.clone());
        }
        Ok(
            Camera::from_hfov(self.hfov_deg, self.width_px, self.height_px)
                .context("scenario camera")?
                .with_distortion(self.distortion),
        )
    }
    /// `cam_from_base` of the fixed camera.
    pub fn cam_from_base(&self) -> Result<Isometry3<f64>> {
        let p = |a: [f64; 3]| Point3::new(a[0], a[1], a[2]);
        look_at(
            p(self.eye_base_m),
            p(self.target_base_m),
            Vector3::from(self.up_base),
        )
        .context("scenario camera pose")
    }
}

/// Which arm of the SDA5F.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Left arm (holds the hole / socket in the paper).
    Left,
    /// Right arm (holds the peg / plug).
    Right,
}

impl Side {
    /// `"left"` or `"right"`.
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// One arm: its taught pre-alignment tool pose and its marker plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmSpec {
    /// Which arm.
    pub side: Side,
    /// Taught tool0 position in the base frame, metres.
    pub taught_tool_xyz_m: [f64; 3],
    /// Taught tool0 orientation, URDF roll-pitch-yaw (R = Rz Ry Rx), degrees.
    pub taught_tool_rpy_deg: [f64; 3],
    /// Joint positions the inverse kinematics of the taught pose starts from, radians.
    pub ik_seed_rad: Vec<f64>,
    /// The marker plate is mounted on the tool this far from the tool origin towards the fixed
    /// camera (as seen at the taught pose), metres, and turned so that its markers face the
    /// camera there; the mount is rigid afterwards.
    pub plate_lift_toward_camera_m: f64,
    /// ... and shifted by this from there (base axes at the taught pose), metres: e.g. a plate
    /// above and beside a tool that points down keeps the held object below it and the arm's
    /// links out of the plate's way (the cup-lid task's lid). Default zero.
    #[serde(default)]
    pub plate_shift_base_m: [f64; 3],
}

/// Marker geometry shared by both plates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MarkerSpec {
    /// Half the side of the square of marker centres, metres.
    pub half_side_m: f64,
    /// Radius of each disc, metres.
    pub radius_m: f64,
    /// Colour of the discs.
    pub rgb: [u8; 3],
}

impl Default for MarkerSpec {
    fn default() -> Self {
        Self {
            half_side_m: 0.045,
            radius_m: 0.009,
            rgb: [40, 200, 60],
        }
    }
}

/// How the start poses are drawn around the taught ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StartSpec {
    /// Range of the position offset of each tool, millimetres (uniform in the range, random direction).
    pub position_offset_mm: [f64; 2],
    /// Range of the rotation offset of each tool, degrees (uniform in the range, random axis).
    pub orientation_offset_deg: [f64; 2],
    /// When set, the start is instead given by a relative pose error between the two held
    /// objects (section 6.2 of dual-arm-multicamera-ibvs), and the offsets above are ignored.
    pub relative_error: Option<RelativeErrorSpec>,
}

impl Default for StartSpec {
    fn default() -> Self {
        Self {
            position_offset_mm: [30.0, 60.0],
            orientation_offset_deg: [10.0, 20.0],
            relative_error: None,
        }
    }
}

/// A start given by the relative pose error of the plug (right) against the socket (left).
///
/// Both errors are expressed in the fixed camera's axes (x right, y down, z forward); the paper
/// gives them in its robot's axes, which we cannot reproduce, so the per-axis numbers are kept and
/// the frame is ours (documented in the issue note). Position: (p_plug - p_socket) at the start
/// minus the same at the taught pose; orientation: `R_err = (R_plug R_socket^T)_start
/// ((R_plug R_socket^T)_taught)^T` written as roll-pitch-yaw `Rz Ry Rx` in degrees. The error is
/// split evenly between the arms: the plug moves by +dp/2 and turns by R_err^(1/2) about its
/// terminal point, the socket moves by -dp/2 and turns by the matching half so that the relative
/// error is exact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RelativeErrorSpec {
    /// Relative position error, millimetres (camera axes).
    pub position_mm: [f64; 3],
    /// Relative orientation error, roll-pitch-yaw degrees (camera axes).
    pub orientation_deg: [f64; 3],
    /// Terminal point of the plug along the right tool's z axis, metres (245 mm in the paper).
    pub plug_terminal_m: f64,
    /// Terminal point of the socket along the left tool's z axis, metres (252 mm in the paper).
    pub socket_terminal_m: f64,
    /// The axes the per-axis errors are given in.
    pub axes: ErrorAxes,
    /// Monte Carlo: keep the magnitudes (norm of the position error, angle of the rotation error)
    /// but draw their directions at random from the trial seed (redrawn until every marker is
    /// visible at the start and both arms can reach it).
    pub random_directions: bool,
}

impl Default for RelativeErrorSpec {
    fn default() -> Self {
        Self {
            position_mm: [81.2, 280.6, -74.3],
            orientation_deg: [44.3, -86.2, -0.9],
            plug_terminal_m: 0.245,
            socket_terminal_m: 0.252,
            random_directions: false,
            axes: ErrorAxes::Camera,
        }
    }
}

/// Axes of a relative pose error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ErrorAxes {
    /// The fixed camera's axes (x right, y down, z forward).
    #[default]
    Camera,
    /// The robot base axes.
    Base,
}

/// Visual path planning (section 3 of dual-arm-multicamera-ibvs) for the pre-alignment loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlanningSpec {
    /// Plan the image trajectories (true) or servo straight to the final features (false).
    pub enabled: bool,
    /// Number of intermediate waypoints (the paper uses 50).
    pub waypoints: usize,
    /// Both arms advance to the next waypoint when every marker of both arms is closer than
    /// this to its current waypoint, pixels.
    pub advance_px: f64,
}

impl Default for PlanningSpec {
    fn default() -> Self {
        Self {
            enabled: false,
            waypoints: 50,
            advance_px: 1.0,
        }
    }
}

/// Loop settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoopSpec {
    /// Control period = camera frame period, seconds.
    pub dt_s: f64,
    /// Step budget.
    pub max_steps: usize,
    /// Converged when every marker of both arms is closer than this to its desired pixel.
    pub converged_px: f64,
    /// ... for this many consecutive steps.
    pub converged_steps: usize,
    /// Depth used in the interaction matrices: `current` (from the robot model and the camera
    /// calibration, as the paper does) or `desired` (the depths at the taught pose).
    pub depth: DepthSource,
    /// Visual path planning.
    pub planning: PlanningSpec,
    /// Joint-limit saturation: a joint whose command would carry it past its limit within one
    /// period is taken out of the task (its Jacobian column zeroed, the command recomputed), so
    /// the other joints carry the task and the null-space terms move it off the limit. Without
    /// it the simulated arm clamps the joint and the remaining command no longer moves the
    /// features towards their targets (the arm can stall at the limit).
    pub saturate_joint_limits: bool,
    /// Marker acceptance limits from the model's prediction of each marker's image (see
    /// [`MarkerAcceptance`]); `None`: the fixed limits of `blobs`.
    pub marker_acceptance: Option<MarkerAcceptance>,
    /// Smallest number of tracked markers an arm keeps servoing on: with fewer than all four
    /// (a marker hidden by the other arm's object, say) the arm servoes on the visible ones and
    /// waits for the hidden one to reappear (convergence still needs every marker); below this
    /// it stops. 4 (the default): the first lost marker stops the arm.
    pub min_tracked_markers: usize,
    /// Stall detection, seconds: when the visual path plan has not advanced to its next waypoint
    /// for this long while a joint is at its limit, the run stops with a status naming the
    /// joint. `None` (the default): the run goes on until the step budget.
    pub stall_s: Option<f64>,
}

/// Marker acceptance limits that follow the predicted image of each marker: the controller's
/// model (robot kinematics, calibrated camera) predicts each marker's depth and tilt, so its
/// image area `π r² fx fy cos θ / (d² cos³ α)` (θ: angle of the plate normal to the viewing ray,
/// d: distance, α: angle of the ray to the optical axis) and its axis ratio `cos θ` (a disc seen
/// obliquely is an ellipse). Each frame the arm's tracker accepts blobs whose area is at least
/// `min_area_fraction` of the smallest predicted area (but not below `min_area_floor_px`) and
/// whose circularity is at least `min_circularity_fraction` of the smallest predicted axis
/// ratio (not below `min_circularity_floor`). A hidden marker's visible part still falls below
/// these limits and is reported lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MarkerAcceptance {
    /// Accepted area over the predicted area, lower bound.
    pub min_area_fraction: f64,
    /// Absolute lower bound of the accepted area, pixels.
    pub min_area_floor_px: f64,
    /// Accepted circularity over the predicted axis ratio, lower bound.
    pub min_circularity_fraction: f64,
    /// Absolute lower bound of the accepted circularity.
    pub min_circularity_floor: f64,
}

impl Default for MarkerAcceptance {
    fn default() -> Self {
        Self {
            min_area_fraction: 0.4,
            min_area_floor_px: 6.0,
            min_circularity_fraction: 0.5,
            min_circularity_floor: 0.08,
        }
    }
}

impl Default for LoopSpec {
    fn default() -> Self {
        Self {
            dt_s: 0.04,
            max_steps: 1500,
            converged_px: 0.02,
            converged_steps: 5,
            depth: DepthSource::Current,
            planning: PlanningSpec::default(),
            saturate_joint_limits: true,
            marker_acceptance: None,
            min_tracked_markers: 4,
            stall_s: None,
        }
    }
}

/// Which depth enters the interaction matrix of a point (Eq. 19).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthSource {
    /// Current depth estimated from the robot model and the camera calibration.
    Current,
    /// Depth at the desired (taught) pose.
    Desired,
}

/// The pre-alignment scenario (step 1 of dual-arm-multicamera-ibvs): both end-effectors servo to
/// their taught pre-alignment poses on four markers each, seen by the fixed camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreAlignScenario {
    /// Name written into the summary.
    pub name: String,
    /// Torso angle (fixed during the task), radians.
    pub torso_rad: f64,
    /// The head camera.
    pub camera: FixedCameraSpec,
    /// Both arms.
    pub arms: Vec<ArmSpec>,
    /// Marker plates.
    #[serde(default)]
    pub markers: MarkerSpec,
    /// Start poses.
    #[serde(default)]
    pub start: StartSpec,
    /// Renderer settings (noise, anti-aliasing). The seed is replaced per frame.
    #[serde(default)]
    pub render: RenderOptions,
    /// Blob detection and tracking.
    #[serde(default)]
    pub blobs: BlobParams,
    /// Control law (Eq. 24-28).
    #[serde(default)]
    pub law: IbvsOptions,
    /// Loop settings.
    #[serde(default)]
    pub control: LoopSpec,
    /// Objects held by the grippers: primitives attached to the frames `left_tool` /
    /// `right_tool` (rendered, not used by step 1's control).
    #[serde(default)]
    pub held_objects: Vec<vservo_datasets::Primitive>,
    /// Ambient share of the scene light in [0, 1]; `None`: the renderer's default
    /// ([`vservo_datasets::Scene::default`]).
    #[serde(default)]
    pub ambient: Option<f64>,
    /// Calibration errors of the controller's camera models (the renderer keeps the true
    /// cameras); `None`: the controller knows the cameras exactly.
    #[serde(default)]
    pub calibration_error: Option<CalibrationErrorSpec>,
    /// Standard deviation of Gaussian noise added to every measured image point (marker
    /// centroids; in step 2 the object's centroid, tip mark and centerline end points), pixels.
    /// 0: only the renderer's grey-level noise.
    #[serde(default)]
    pub measurement_noise_px: f64,
    /// Height of the table top in the base frame, metres.
    #[serde(default = "default_table_height")]
    pub table_height_m: f64,
    /// How the world differs from the nominal models the controller is given (grasp, object
    /// geometry, joint zeros, link lengths), drawn per trial and applied to the world only
    /// ([`super::world_error`]); the default is none.
    #[serde(default)]
    pub world_error: super::world_error::WorldErrorSpec,
}

fn default_table_height() -> f64 {
    0.75
}

/// Calibration errors of the camera models the controller uses (the renderer draws with the
/// true cameras). Drawn once per trial from the trial seed: `fx, fy, cx, cy` each scaled by
/// `1 + U(-intrinsics_fraction, intrinsics_fraction)`; the camera position moved by
/// `U(-position_mm, position_mm)` per base axis; the camera turned by an angle
/// `U(0, orientation_deg)` about a random axis. The distortion is kept.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibrationErrorSpec {
    /// Relative error bound of fx, fy, cx, cy (0.03 = ±3 %).
    pub intrinsics_fraction: f64,
    /// Position error bound per axis, millimetres.
    pub position_mm: f64,
    /// Rotation error bound, degrees.
    pub orientation_deg: f64,
}

impl Default for CalibrationErrorSpec {
    fn default() -> Self {
        Self {
            intrinsics_fraction: 0.03,
            position_mm: 5.0,
            orientation_deg: 1.0,
        }
    }
}

impl CalibrationErrorSpec {
    /// Checks that every bound is finite and non-negative (and the intrinsics bound < 0.5).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("intrinsics_fraction", self.intrinsics_fraction),
            ("position_mm", self.position_mm),
            ("orientation_deg", self.orientation_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("`calibration_error.{name}` = {v} must be finite and >= 0");
            }
        }
        if self.intrinsics_fraction >= 0.5 {
            bail!(
                "`calibration_error.intrinsics_fraction` = {} must be < 0.5",
                self.intrinsics_fraction
            );
        }
        Ok(())
    }

    /// The controller's model of `camera`: intrinsics off by the drawn fractions.
    pub fn perturb_camera(&self, camera: &Camera, rng: &mut impl rand::Rng) -> Camera {
        let f = self.intrinsics_fraction;
        let mut scale = || {
            if f > 0.0 {
                1.0 + rng.gen_range(-f..=f)
            } else {
                1.0
            }
        };
        Camera {
            fx_px: camera.fx_px * scale(),
            fy_px: camera.fy_px * scale(),
            cx_px: camera.cx_px * scale(),
            cy_px: camera.cy_px * scale(),
            ..camera.clone()
        }
    }

    /// The controller's model of a camera pose `cam_from_base`: the camera moved and turned in
    /// the base frame by the drawn errors.
    pub fn perturb_pose(
        &self,
        cam_from_base: &Isometry3<f64>,
        rng: &mut impl rand::Rng,
    ) -> Isometry3<f64> {
        let p = self.position_mm / 1000.0;
        let mut u = |b: f64| if b > 0.0 { rng.gen_range(-b..=b) } else { 0.0 };
        let dt = Vector3::new(u(p), u(p), u(p));
        let axis = loop {
            let v = Vector3::new(u(1.0), u(1.0), u(1.0));
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                break v / n;
            }
            if self.orientation_deg == 0.0 {
                break Vector3::z();
            }
        };
        let angle = self.orientation_deg.to_radians() * u(1.0).abs();
        let base_from_cam = cam_from_base.inverse();
        let moved = Isometry3::from_parts(
            (base_from_cam.translation.vector + dt).into(),
            nalgebra::UnitQuaternion::from_scaled_axis(axis * angle) * base_from_cam.rotation,
        );
        moved.inverse()
    }
}

impl PreAlignScenario {
    /// This scenario with the paper's printed forms (`vservo demo pre-align --paper`): every
    /// deviation of step 1 that has a setting (docs/papers.md, "Deviations from the papers") is
    /// turned off: no posture term, no joint-limit saturation, the fixed marker acceptance, the
    /// first lost marker stops the arm, no stall detection. The name gets `-paper`. The
    /// deviations without a setting stay (the table says which); so do the world, the cameras
    /// and the errors of the scenario.
    pub fn paper_exact(&self) -> Self {
        let mut s = self.clone();
        s.law.posture_gain = 0.0;
        s.control.saturate_joint_limits = false;
        s.control.marker_acceptance = None;
        s.control.min_tracked_markers = 4;
        s.control.stall_s = None;
        crate::runtime::paper_name(&mut s.name);
        s
    }

    /// The built-in scenario of `vservo demo pre-align`.
    pub fn builtin() -> Self {
        // Found by a scan of IK solutions: well inside the joint limits (margin 0.54 rad) and away
        // from singularities (smallest singular value of the tool Jacobian 0.11).
        let seed = vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7];
        Self {
            name: "pre-align".into(),
            torso_rad: 0.0,
            camera: FixedCameraSpec::default(),
            arms: vec![
                ArmSpec {
                    side: Side::Left,
                    taught_tool_xyz_m: [0.45, 0.20, 1.10],
                    taught_tool_rpy_deg: [90.0, 0.0, 30.0],
                    ik_seed_rad: seed.clone(),
                    plate_lift_toward_camera_m: 0.07,
                    plate_shift_base_m: [0.0; 3],
                },
                ArmSpec {
                    side: Side::Right,
                    taught_tool_xyz_m: [0.45, -0.20, 1.10],
                    taught_tool_rpy_deg: [-90.0, 0.0, -30.0],
                    ik_seed_rad: seed,
                    plate_lift_toward_camera_m: 0.07,
                    plate_shift_base_m: [0.0; 3],
                },
            ],
            markers: MarkerSpec::default(),
            start: StartSpec::default(),
            render: RenderOptions {
                noise_sigma_grey: 1.0,
                ..RenderOptions::default()
            },
            blobs: BlobParams::default(),
            law: IbvsOptions {
                gain_lambda: 1.0,
                ..IbvsOptions::default()
            },
            control: LoopSpec::default(),
            held_objects: Vec::new(),
            ambient: None,
            calibration_error: None,
            measurement_noise_px: 0.0,
            table_height_m: default_table_height(),
            world_error: Default::default(),
        }
    }

    /// The plug-socket start of section 6.2 of dual-arm-multicamera-ibvs: the paper's relative
    /// error (81.2, 280.6, −74.3) mm / (44.3, −86.2, −0.9) deg between plug and socket, reached
    /// from the pre-alignment poses with visual path planning (50 waypoints).
    pub fn plug_socket() -> Self {
        let mut s = Self::builtin();
        s.name = "plug-socket".into();
        s.start.relative_error = Some(RelativeErrorSpec::default());
        s.control.planning = PlanningSpec {
            enabled: true,
            ..PlanningSpec::default()
        };
        s.control.max_steps = 3000;
        // The paper's rotations tilt the plates by up to 75 deg (a marker is then an ellipse of
        // axis ratio 0.26 and a quarter of its face-on area), and on the way the other arm's
        // object can hide a marker for a while: acceptance limits from the predicted marker
        // images, and servoing on three markers while the fourth is hidden.
        s.control.marker_acceptance = Some(MarkerAcceptance::default());
        s.control.min_tracked_markers = 3;
        // A start from which the straight path leaves the joint limits stalls at a limit: say so
        // after 10 s without a waypoint instead of spending the rest of the budget.
        s.control.stall_s = Some(10.0);
        // Waypoint tracking needs a stiffer loop than the final regulation: with λ dt = 0.24 a
        // waypoint step of a few pixels is regulated below 1 px in about six frames, as in the paper.
        s.law.gain_lambda = 6.0;
        s.camera.hfov_deg = 75.0;
        s
    }

    /// A built-in scenario by name (`pre-align`, `plug-socket`), or a scenario file.
    pub fn by_name_or_file(name: &str) -> Result<Self> {
        match name {
            "pre-align" => Ok(Self::builtin()),
            "plug-socket" => Ok(Self::plug_socket()),
            path => Self::load(Path::new(path)),
        }
    }

    /// Read a scenario file (JSON).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("scenario {}: cannot read", path.display()))?;
        let s: Self = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("scenario {}: {e}", path.display()))?;
        s.validate()
            .with_context(|| format!("scenario {}", path.display()))?;
        Ok(s)
    }

    /// Check what serde cannot.
    pub fn validate(&self) -> Result<()> {
        if self.arms.is_empty() {
            bail!("`arms` is empty");
        }
        self.world_error.validate()?;
        for a in &self.arms {
            if a.ik_seed_rad.len() != 7 {
                bail!(
                    "arm {}: `ik_seed_rad` has {} values, the SDA5F arm has 7",
                    a.side.name(),
                    a.ik_seed_rad.len()
                );
            }
        }
        if self.control.planning.enabled && self.control.planning.waypoints == 0 {
            bail!("`control.planning.waypoints` must be at least 1");
        }
        if self.control.planning.enabled
            && !self.arms.iter().any(|a| a.side == Side::Left)
                | !self.arms.iter().any(|a| a.side == Side::Right)
        {
            bail!("`control.planning` needs one left and one right arm");
        }
        if !(3..=4).contains(&self.control.min_tracked_markers) {
            bail!(
                "`control.min_tracked_markers` = {} must be 3 or 4 (three points fix a pose)",
                self.control.min_tracked_markers
            );
        }
        if let Some(t) = self.control.stall_s {
            if !(t.is_finite() && t > 0.0) {
                bail!("`control.stall_s` = {t} must be positive");
            }
        }
        if let Some(a) = &self.control.marker_acceptance {
            for (name, v) in [
                ("min_area_fraction", a.min_area_fraction),
                ("min_area_floor_px", a.min_area_floor_px),
                ("min_circularity_fraction", a.min_circularity_fraction),
                ("min_circularity_floor", a.min_circularity_floor),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    bail!("`control.marker_acceptance.{name}` = {v} must be finite and >= 0");
                }
            }
        }
        if !(self.control.dt_s > 0.0 && self.control.dt_s.is_finite()) {
            bail!("`control.dt_s` = {} must be positive", self.control.dt_s);
        }
        if self.markers.radius_m <= 0.0 || self.markers.half_side_m <= self.markers.radius_m {
            bail!("`markers`: radius_m must be positive and smaller than half_side_m");
        }
        if let Some(a) = self.ambient {
            if !(0.0..=1.0).contains(&a) {
                bail!("`ambient` = {a} is not in [0, 1]");
            }
        }
        if let Some(c) = &self.calibration_error {
            c.validate()?;
        }
        if !(self.measurement_noise_px.is_finite() && self.measurement_noise_px >= 0.0) {
            bail!(
                "`measurement_noise_px` = {} must be finite and >= 0",
                self.measurement_noise_px
            );
        }
        self.law.validate().context("`law`")?;
        self.render.validate().context("`render`")?;
        self.blobs.validate().context("`blobs`")?;
        self.camera.camera()?;
        self.camera.cam_from_base()?;
        Ok(())
    }
}

impl ArmSpec {
    /// The taught tool pose `base_from_tool`.
    pub fn taught_base_from_tool(&self) -> Isometry3<f64> {
        let r = self.taught_tool_rpy_deg.map(f64::to_radians);
        rpy_isometry(self.taught_tool_xyz_m, r)
    }
    /// The IK seed as a vector.
    pub fn seed(&self) -> DVector<f64> {
        DVector::from_vec(self.ik_seed_rad.clone())
    }
}
