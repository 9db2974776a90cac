//! `vservo demo peg-in-hole`: the three-phase assembly of uncalibrated-peg-in-hole (section II-C,
//! V) on rendered frames.
//!
//! A KUKA KR210 L150 on a rotation plate carries the 1500 × 16 mm rod; the plate encoder makes
//! the tip land up to ±50 mm off (seeded). Phase 1: a PTP move to the approach pose under the
//! camera. Phase 2: uncalibrated adaptive servoing to `O_m` (attitude, collinearity,
//! longitudinal; [`vservo_control::uncalibrated`]) on features of the moving-edge rod tracker on
//! rendered 2592 × 2048 frames, starting from a coarse `M` (intrinsics off by up to 10 %, camera
//! pose by up to 20 mm / 3°). Phase 3: a PTP move by the known `O_m → probe` transform and the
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

use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix3x4, Point3, Translation3, UnitQuaternion, Vector2,
    Vector3, Vector6,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use vservo_calib::Camera;
use vservo_control::kinematics::SerialChain;
use vservo_control::uncalibrated::{
    a_matrix, depth, longitudinal_error, projection_matrix, scale_twist, twist_to_joint_velocities,
    vanishing_error, width_error, AlignmentPhase, AlignmentTargets, BodyFeature, RodImage,
    RodModel, ServoStatus, UncalibratedConfig, UncalibratedServo,
};
use vservo_control::{kr210, solve_ik, IkOptions, Robot, SimRobot};
use vservo_datasets::peg_in_hole::{insertion_check, InsertionCheck, PegInHoleLayout};
use vservo_datasets::{
    render, rod_cam_from_world, rod_camera, rod_scene, FramePoses, RenderOptions, ROD_DIAMETER_M,
    ROD_FRAME, ROD_LENGTH_M,
};
use vservo_vision::{Frame, FrameImage, RodFeatures, RodParams, RodTracker, Tracked};

use crate::plots::{self, Series};
use crate::run_folder::{self, Phase};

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
    /// Largest relative error of each intrinsic of the coarse calibration (paper: 10 %).
    pub intrinsics_error_max: f64,
    /// Largest camera position error of the coarse calibration, metres (paper: 20 mm).
    pub camera_position_error_max_m: f64,
    /// Largest camera rotation error of the coarse calibration, degrees (paper: 3°).
    pub camera_rotation_error_max_deg: f64,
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
                ..UncalibratedConfig::default()
            },
            dt_s: 0.05,
            max_servo_steps: 600,
            approach_retract_m: 0.03,
            approach_rotation_deg: [0.8, -0.6, 0.5],
            intrinsics_error_max: 0.10,
            camera_position_error_max_m: 0.02,
            camera_rotation_error_max_deg: 3.0,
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
    /// Reads a scenario JSON file (missing keys keep their defaults).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a peg-in-hole scenario", path.display()))
    }
}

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
    /// `ok` or why it stopped.
    pub status: String,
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
    /// Phase 1 (PTP) duration, s.
    pub ptp_time_s: f64,
    /// The paper's method.
    pub adaptive: MethodOutcome,
    /// Classical IBVS with the same coarse calibration.
    pub ibvs: MethodOutcome,
}

/// The fixed geometry of the scene: camera, robot placement, taught joint positions.
pub struct PegInHoleWorld {
    /// The scenario.
    pub scenario: PegInHoleScenario,
    /// The camera.
    pub camera: Camera,
    /// `cam_from_world`.
    pub cam_from_world: Isometry3<f64>,
    /// The KR210 with its tool at the rod tip (the rod frame: +z into the rod).
    pub chain: SerialChain,
    /// The robot base in the world with an exact plate.
    pub world_from_base_nominal: Isometry3<f64>,
    /// A point on the plate axis (vertical), world.
    pub plate_axis_world: Vector3<f64>,
    /// Horizontal distance of the tip at `O_m` from the plate axis, m.
    pub tip_radius_m: f64,
    /// Taught joints of the approach pose (exact plate).
    pub q_approach: DVector<f64>,
    /// `O_m` in the world.
    pub world_from_om: Isometry3<f64>,
}

/// `tool0_from_rod`: the rod tip 1.5 m out of the flange, rod +z pointing back at the flange.
pub fn tool0_from_rod() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, ROD_LENGTH_M),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

fn ik_multi(
    chain: &SerialChain,
    target: &Isometry3<f64>,
    seeds: &[DVector<f64>],
) -> Result<DVector<f64>> {
    let opts = IkOptions {
        max_iterations: 2000,
        ..IkOptions::default()
    };
    let mut last = None;
    for s in seeds {
        match solve_ik(chain, target, s, &opts) {
            Ok(q) => {
                let sv = chain.jacobian(&q)?.singular_values().min();
                if sv > 0.05 {
                    return Ok(q);
                }
            }
            Err(e) => last = Some(e),
        }
    }
    Err(anyhow!(
        "inverse kinematics of the KR210: no well-conditioned solution ({})",
        last.map(|e| e.to_string())
            .unwrap_or_else(|| "singular".into())
    ))
}

impl PegInHoleWorld {
    /// Places the robot behind the tip (along the horizontal viewing ray), facing the camera,
    /// with the flange 1.7 m in front of the base, and teaches the approach pose.
    pub fn new(scenario: PegInHoleScenario) -> Result<Self> {
        scenario.servo.validate()?;
        if !(scenario.dt_s > 0.0 && scenario.dt_s.is_finite()) {
            bail!("dt_s = {}: must be finite and > 0", scenario.dt_s);
        }
        let layout = scenario.layout;
        let camera = rod_camera()?;
        let cam_from_world = rod_cam_from_world();
        let world_from_om = layout.world_from_om();
        let ray_h = layout.ray_horizontal_world();
        let flange = world_from_om * tool0_from_rod().inverse();
        let f = flange.translation.vector;
        let base_pos =
            Vector3::new(f.x, f.y, 0.0) + ray_h * 1.7 + Vector3::new(0.0, 0.0, f.z - 1.2);
        let yaw = (-ray_h.y).atan2(-ray_h.x);
        let world_from_base_nominal = Isometry3::from_parts(
            Translation3::from(base_pos),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        // The plate axis on the horizontal viewing ray of the tip, behind the robot, at the
        // plate radius from the base: the plate's tangent at the tip is then horizontal and
        // perpendicular to the viewing ray, so its repeat error shows in the image plane.
        let tip_w = world_from_om.translation.vector;
        let w = Vector3::new(tip_w.x - base_pos.x, tip_w.y - base_pos.y, 0.0);
        let wu = w.dot(&ray_h);
        let disc = wu * wu - w.norm_squared() + layout.plate_radius_m.powi(2);
        if disc < 0.0 {
            bail!(
                "plate radius {} m: too small to put the plate axis on the tip's viewing ray",
                layout.plate_radius_m
            );
        }
        let s_axis = -wu + disc.sqrt();
        let plate_axis_world = Vector3::new(tip_w.x, tip_w.y, base_pos.z) + ray_h * s_axis;
        let tip = world_from_om.translation.vector - plate_axis_world;
        let tip_radius_m = tip.x.hypot(tip.y);
        let mut chain = kr210::kr210_l150();
        chain.last_from_tool *= tool0_from_rod();
        chain.name = "kr210_l150_rod_tip".into();
        let approach = approach_pose(&scenario, &world_from_om);
        let seeds: Vec<DVector<f64>> = [
            [0.0, 0.3, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, -0.3, 0.0, 0.8, 0.0],
            [0.0, 0.5, -0.5, 0.5, 1.2, -0.5],
            [0.0, -0.2, 0.2, -0.5, 0.6, 0.5],
        ]
        .iter()
        .map(|s| DVector::from_row_slice(s))
        .collect();
        let q_approach = ik_multi(
            &chain,
            &(world_from_base_nominal.inverse() * approach),
            &seeds,
        )
        .context("teaching the approach pose")?;
        Ok(Self {
            scenario,
            camera,
            cam_from_world,
            chain,
            world_from_base_nominal,
            plate_axis_world,
            tip_radius_m,
            q_approach,
            world_from_om,
        })
    }

    /// `world_from_base` with the plate turned by `phi_rad` from its nominal angle.
    pub fn world_from_base(&self, phi_rad: f64) -> Isometry3<f64> {
        let a = self.plate_axis_world;
        Translation3::from(a)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), phi_rad)
            * Translation3::from(-a)
            * self.world_from_base_nominal
    }

    /// The true projection matrix `M = K · cam_from_world · world_from_base(φ)` (Eq. 2).
    pub fn m_true(&self, phi_rad: f64) -> Matrix3x4<f64> {
        projection_matrix(
            &self.camera.k_matrix(),
            &(self.cam_from_world * self.world_from_base(phi_rad)),
        )
    }

    fn render_frame(
        &self,
        world_from_rod: &Isometry3<f64>,
        index: u64,
        seed: u64,
    ) -> Result<Frame> {
        let mut poses = FramePoses::new();
        poses.insert(ROD_FRAME.into(), *world_from_rod);
        let opts = RenderOptions {
            supersample: self.scenario.supersample,
            noise_sigma_grey: self.scenario.noise_sigma_grey,
            seed: seed.wrapping_mul(100_003).wrapping_add(index),
            ..RenderOptions::default()
        };
        let out = render(
            &rod_scene(),
            &poses,
            &self.camera,
            &self.cam_from_world,
            &opts,
        )?;
        let gray = to_luma8_fast(&out.image);
        let stamp = (index as f64 * self.scenario.dt_s * 1e9).round() as u64;
        Ok(Frame::new(stamp, "magazine", FrameImage::Gray(gray)))
    }
}

/// `image`'s `to_luma8` of every RGB triple, indexed by `(r << 16) | (g << 8) | b` (built once
/// per process by converting an image that holds each triple once).
fn luma_table() -> &'static [u8] {
    static TABLE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let all = image::RgbImage::from_fn(4096, 4096, |u, v| {
            let i = (v << 12) | u;
            image::Rgb([(i >> 16) as u8, (i >> 8) as u8, i as u8])
        });
        image::DynamicImage::ImageRgb8(all).to_luma8().into_raw()
    })
}

/// The same grey image as `DynamicImage::ImageRgb8(rgb).to_luma8()`, pixel for pixel (a table
/// of its per-pixel conversion), several times faster on a 2592 × 2048 frame.
pub fn to_luma8_fast(rgb: &image::RgbImage) -> image::GrayImage {
    let t = luma_table();
    let data: Vec<u8> = rgb
        .as_raw()
        .chunks_exact(3)
        .map(|p| t[(usize::from(p[0]) << 16) | (usize::from(p[1]) << 8) | usize::from(p[2])])
        .collect();
    image::GrayImage::from_raw(rgb.width(), rgb.height(), data)
        .unwrap_or_else(|| image::GrayImage::new(rgb.width(), rgb.height()))
}

fn approach_pose(s: &PegInHoleScenario, world_from_om: &Isometry3<f64>) -> Isometry3<f64> {
    let retract = world_from_om * Isometry3::translation(0.0, 0.0, s.approach_retract_m);
    let rot = UnitQuaternion::from_scaled_axis(
        Vector3::from(s.approach_rotation_deg).map(f64::to_radians),
    );
    let tip = retract.translation.vector;
    Translation3::from(tip) * rot * Translation3::from(-tip) * retract
}

/// The coarse calibration of a trial and its description.
struct Coarse {
    m0: Matrix3x4<f64>,
    intrinsics_error: [f64; 4],
    position_error_mm: f64,
    rotation_error_deg: f64,
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

fn coarse(world: &PegInHoleWorld, rng: &mut ChaCha8Rng) -> Coarse {
    let s = &world.scenario;
    let c = &world.camera;
    let e: [f64; 4] =
        std::array::from_fn(|_| rng.gen_range(-s.intrinsics_error_max..=s.intrinsics_error_max));
    let k = Matrix3::new(
        c.fx_px * (1.0 + e[0]),
        0.0,
        c.cx_px * (1.0 + e[2]),
        0.0,
        c.fy_px * (1.0 + e[1]),
        c.cy_px * (1.0 + e[3]),
        0.0,
        0.0,
        1.0,
    );
    let dp = rng.gen_range(0.0..=s.camera_position_error_max_m);
    let dr = rng.gen_range(0.0..=s.camera_rotation_error_max_deg);
    let err = Isometry3::from_parts(
        Translation3::from(unit(rng) * dp),
        UnitQuaternion::from_scaled_axis(unit(rng) * dr.to_radians()),
    );
    // The robot believes in the nominal plate angle.
    let cam_from_base = err * world.cam_from_world * world.world_from_base(0.0);
    Coarse {
        m0: projection_matrix(&k, &cam_from_base),
        intrinsics_error: e,
        position_error_mm: dp * 1e3,
        rotation_error_deg: dr,
    }
}

fn to_v2(p: &vservo_calib::ImagePoint) -> Vector2<f64> {
    Vector2::new(p.u_px, p.v_px)
}

/// The rod image with the contour points ordered by side: point 0 is to the left of the image
/// direction from the contour midpoint towards the vanishing point (positive cross product).
fn rod_image(f: &RodFeatures) -> RodImage {
    let mut pts = [to_v2(&f.contour_points[0]), to_v2(&f.contour_points[1])];
    let mid = (pts[0] + pts[1]) * 0.5;
    let dir = match f.vanishing.point {
        Some(v) => to_v2(&v) - mid,
        None => Vector2::new(f.vanishing.direction[0], f.vanishing.direction[1]),
    };
    let side = |p: &Vector2<f64>| dir.x * (p.y - mid.y) - dir.y * (p.x - mid.x);
    if side(&pts[0]) < side(&pts[1]) {
        pts.swap(0, 1);
    }
    RodImage {
        vanishing_px: f
            .vanishing
            .point
            .filter(|_| !f.vanishing.at_infinity)
            .map(|p| to_v2(&p)),
        edge_angle_rad: f.vanishing.angle_between_rad,
        contour_px: pts,
    }
}

/// The rod model in the TCP (= rod) frame: the axis +z and the two end-face points on the
/// chord perpendicular to the axis and to the viewing ray at `O_m` (by the coarse camera), in
/// the order of [`rod_image`].
fn rod_model(world: &PegInHoleWorld, m0: &Matrix3x4<f64>) -> Result<RodModel> {
    let om = world.world_from_om;
    let cam_centre = world.cam_from_world.inverse().translation.vector;
    let ray_rod = om.inverse().rotation * (om.translation.vector - cam_centre);
    let e2 = Vector3::z().cross(&ray_rod).normalize() * (0.5 * ROD_DIAMETER_M);
    let mut model = RodModel {
        axis_ee: Vector3::z(),
        points_ee: [e2, -e2],
    };
    // Order as rod_image does, with the coarse projection at O_m in the nominal base.
    let base_from_om = world.world_from_base(0.0).inverse() * om;
    let proj = |b: BodyFeature| {
        vservo_control::uncalibrated::project(m0, &b.homogeneous(&base_from_om))
            .ok_or_else(|| anyhow!("coarse calibration: O_m is behind the camera"))
    };
    let v = proj(BodyFeature::direction(model.axis_ee))?;
    let p0 = proj(BodyFeature::point(model.points_ee[0]))?;
    let p1 = proj(BodyFeature::point(model.points_ee[1]))?;
    let mid = (p0 + p1) * 0.5;
    let dir = v - mid;
    let side = |p: &Vector2<f64>| dir.x * (p.y - mid.y) - dir.y * (p.x - mid.x);
    if side(&p0) < side(&p1) {
        model.points_ee.swap(0, 1);
    }
    Ok(model)
}

fn margin(chain: &SerialChain, q: &DVector<f64>) -> f64 {
    chain
        .joints
        .iter()
        .zip(q.iter())
        .map(|(j, &v)| (v - j.lower_rad).min(j.upper_rad - v))
        .fold(f64::INFINITY, f64::min)
}

fn ptp_time(chain: &SerialChain, a: &DVector<f64>, b: &DVector<f64>, fraction: f64) -> f64 {
    chain
        .joints
        .iter()
        .zip(a.iter().zip(b.iter()))
        .map(|(j, (x, y))| (x - y).abs() / (fraction * j.max_velocity_rad_s))
        .fold(0.0, f64::max)
}

fn pose_error(reference: &Isometry3<f64>, actual: &Isometry3<f64>) -> ([f64; 3], [f64; 3]) {
    let d = reference.inverse() * actual;
    let p = d.translation.vector * 1e3;
    let r = d.rotation.scaled_axis().map(f64::to_degrees);
    ([p.x, p.y, p.z], [r.x, r.y, r.z])
}

/// Phase 2 with one method, then phase 3. `q0`: joints after phase 1.
#[allow(clippy::too_many_arguments)]
fn run_method(
    world: &PegInHoleWorld,
    method: Method,
    phi: f64,
    coarse: &Coarse,
    targets: &AlignmentTargets,
    model: &RodModel,
    q0: &DVector<f64>,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
    mut recorder: Option<&mut crate::record::PegRecorder>,
) -> Result<MethodOutcome> {
    let s = &world.scenario;
    let chain = &world.chain;
    let m_true = world.m_true(phi);
    let world_from_base = world.world_from_base(phi);
    let mut robot = SimRobot::new(chain.clone(), q0.clone())?;
    let mut servo = UncalibratedServo::new(s.servo.clone(), &coarse.m0, model, *targets)?;
    let mut tracker = RodTracker::new(RodParams::default())?;
    let mut records = Vec::new();
    let mut switches = Vec::new();
    let mut status = "step budget exhausted".to_string();
    let mut converged = false;
    let mut min_margin = margin(chain, q0);
    let mut last_long = f64::NAN;
    let mut t = 0.0;
    let features = [
        BodyFeature::direction(model.axis_ee),
        BodyFeature::point(model.points_ee[0]),
        BodyFeature::point(model.points_ee[1]),
    ];
    let method_seed = seed.wrapping_add(if method == Method::Ibvs { 7_777 } else { 0 });
    for k in 0..s.max_servo_steps {
        if let Some(p) = progress {
            p.inc(1);
        }
        let q = robot.joint_positions()?;
        min_margin = min_margin.min(margin(chain, &q));
        let base_from_tcp = chain.forward(&q)?;
        let world_from_rod = world_from_base * base_from_tcp;
        let frame = world.render_frame(&world_from_rod, k as u64, method_seed)?;
        let tracked = if k == 0 {
            tracker.init_auto(&frame)?
        } else {
            tracker.track(&frame)?
        };
        let measured = match &tracked {
            Tracked::Tracked(f) => Ok(rod_image(f)),
            Tracked::Lost { reason } => Err(reason.to_string()),
        };
        let tip_err = world_from_rod.translation.vector - world.world_from_om.translation.vector;
        let ray_om = (world.world_from_om.translation.vector
            - world.cam_from_world.inverse().translation.vector)
            .normalize();
        // The command of this frame.
        let (twist, phase, vp_err, coll, long, v, stop) = match method {
            Method::Adaptive => {
                let step = servo.step(&base_from_tcp, measured.as_ref().map_err(|e| e.clone()));
                if step.switched {
                    switches.push((step.phase.name().to_string(), t));
                }
                let v = match &measured {
                    Ok(img) if step.status == ServoStatus::Running => servo
                        .lyapunov(step.phase, &m_true, &base_from_tcp, img)
                        .unwrap_or(f64::NAN),
                    _ => f64::NAN,
                };
                let stop = match &step.status {
                    ServoStatus::Running => None,
                    ServoStatus::Aligned => Some(Ok(())),
                    ServoStatus::Stopped(r) => Some(Err(r.to_string())),
                };
                (
                    step.twist,
                    step.phase.name().to_string(),
                    step.vanishing_error_px.unwrap_or(f64::NAN),
                    step.collinearity_error_px,
                    step.longitudinal_error_px,
                    v,
                    stop,
                )
            }
            Method::Ibvs => match &measured {
                Err(e) => (
                    Vector6::zeros(),
                    "ibvs".into(),
                    f64::NAN,
                    f64::NAN,
                    f64::NAN,
                    f64::NAN,
                    Some(Err(format!("tracking lost: {e}"))),
                ),
                Ok(img) => {
                    let long = (0..2)
                        .map(|i| longitudinal_error(&img.contour_px[i], i, targets).norm())
                        .fold(0.0, f64::max);
                    let coll = (0..2)
                        .map(|i| {
                            vservo_control::uncalibrated::collinearity_error(
                                &img.contour_px[i],
                                i,
                                targets,
                            )
                            .norm()
                        })
                        .fold(0.0, f64::max);
                    let vp = img.vanishing_px;
                    let vp_err = vp
                        .map(|v| vanishing_error(&v, targets).norm())
                        .unwrap_or(f64::NAN);
                    if long < s.servo.threshold_longitudinal_px {
                        (
                            Vector6::zeros(),
                            "ibvs".into(),
                            vp_err,
                            coll,
                            long,
                            f64::NAN,
                            Some(Ok(())),
                        )
                    } else if let Some(v) = vp {
                        match ibvs_twist(&coarse.m0, &features, &base_from_tcp, img, &v, targets, s)
                        {
                            Ok(tw) => (tw, "ibvs".into(), vp_err, coll, long, f64::NAN, None),
                            Err(e) => (
                                Vector6::zeros(),
                                "ibvs".into(),
                                vp_err,
                                coll,
                                long,
                                f64::NAN,
                                Some(Err(e.to_string())),
                            ),
                        }
                    } else {
                        (
                            Vector6::zeros(),
                            "ibvs".into(),
                            vp_err,
                            coll,
                            long,
                            f64::NAN,
                            Some(Err("vanishing point lost".into())),
                        )
                    }
                }
            },
        };
        last_long = long;
        let param_err = std::array::from_fn(|i| {
            servo.estimators()[i]
                .relative_parameter_error(&m_true)
                .unwrap_or(f64::NAN)
        });
        records.push(StepRecord {
            t_s: t,
            phase,
            vanishing_error_px: vp_err,
            translation_error_px: coll,
            longitudinal_error_px: long,
            width_error_px: measured
                .as_ref()
                .map_or(f64::NAN, |img| width_error(&img.contour_px, targets)),
            tip_along_ray_mm: tip_err.dot(&ray_om) * 1e3,
            lyapunov: v,
            parameter_error: if method == Method::Adaptive {
                param_err
            } else {
                [f64::NAN; 3]
            },
            tip_error_mm: [tip_err.x * 1e3, tip_err.y * 1e3, tip_err.z * 1e3],
            twist: std::array::from_fn(|i| twist[i]),
            q_rad: q.iter().copied().collect(),
        });
        if let (Some(r), Some(last)) = (recorder.as_mut(), records.last()) {
            // The joint velocities this frame's twist is commanded as (zero on the last frame).
            let qd: Vec<f64> = match stop {
                Some(_) => vec![0.0; q.len()],
                None => twist_to_joint_velocities(chain, &q, &twist, 1e-3)
                    .map(|v| v.iter().copied().collect())
                    .unwrap_or_else(|_| vec![0.0; q.len()]),
            };
            r.record_step(k, &frame, &tracked, last, &qd)?;
        }
        if let Some(r) = stop {
            match r {
                Ok(()) => {
                    converged = true;
                    status = "ok".into();
                }
                Err(e) => status = e,
            }
            break;
        }
        let qd = match twist_to_joint_velocities(chain, &q, &twist, 1e-3) {
            Ok(v) => v,
            Err(e) => {
                robot.stop()?;
                status = format!("twist to joints: {e}");
                break;
            }
        };
        robot.command_joint_velocities(&qd)?;
        let executed = chain.jacobian(&q)? * robot.last_command();
        let executed = Vector6::from_column_slice(executed.as_slice());
        robot.advance(s.dt_s)?;
        if method == Method::Adaptive {
            servo.update(&executed, s.dt_s)?;
        }
        t += s.dt_s;
    }
    robot.stop()?;
    let q_end = robot.joint_positions()?;
    let world_from_rod_end = world_from_base * chain.forward(&q_end)?;
    let (om_p, om_r) = pose_error(&world.world_from_om, &world_from_rod_end);
    let tip_err_world =
        world_from_rod_end.translation.vector - world.world_from_om.translation.vector;
    let ray = (world.world_from_om.translation.vector
        - world.cam_from_world.inverse().translation.vector)
        .normalize();
    let axis = world.world_from_om.rotation * Vector3::z();
    let across = axis.cross(&ray).normalize();
    let world_from_probe = world.scenario.layout.world_from_probe();
    let (mut fp, mut fr, mut insertion) = ([f64::NAN; 3], [f64::NAN; 3], None);
    if converged {
        // Phase 3: the known O_m → probe transform applied to where the robot is now.
        let layout = &world.scenario.layout;
        let base_from_tcp = chain.forward(&q_end)?;
        let front = base_from_tcp
            * layout.om_from_probe()
            * Isometry3::translation(0.0, 0.0, layout.probe_standoff_m);
        let inserted = base_from_tcp
            * layout.om_from_probe()
            * Isometry3::translation(0.0, 0.0, -layout.insertion_depth_m);
        let q_front = ik_multi(chain, &front, std::slice::from_ref(&q_end))?;
        let q_ins = ik_multi(chain, &inserted, std::slice::from_ref(&q_front))?;
        min_margin = min_margin
            .min(margin(chain, &q_front))
            .min(margin(chain, &q_ins));
        let world_from_rod_ins = world_from_base * chain.forward(&q_ins)?;
        let target = world_from_probe * Isometry3::translation(0.0, 0.0, -layout.insertion_depth_m);
        let (p, r) = pose_error(&target, &world_from_rod_ins);
        fp = p;
        fr = r;
        insertion = Some(insertion_check(
            layout,
            &world_from_rod_ins,
            &world_from_probe,
        ));
    }
    Ok(MethodOutcome {
        method,
        converged,
        status,
        steps: records.len(),
        servo_time_s: t,
        final_feature_error_px: last_long,
        om_position_error_mm: om_p,
        om_orientation_error_deg: om_r,
        om_error_along_ray_mm: tip_err_world.dot(&ray) * 1e3,
        om_error_across_ray_mm: tip_err_world.dot(&across) * 1e3,
        final_position_error_mm: fp,
        final_orientation_error_deg: fr,
        insertion,
        switches,
        joint_limit_margin_min_rad: min_margin,
        records,
    })
}

/// Classical IBVS: `ṙ = −λ L⁺ Δs` with `L` the stacked `A / c_z` of the coarse `M` (the
/// calibrated interaction matrix with the wrong calibration), `s = [y_v, y_p1, y_p2]`.
#[allow(clippy::too_many_arguments)]
fn ibvs_twist(
    m0: &Matrix3x4<f64>,
    features: &[BodyFeature; 3],
    base_from_tcp: &Isometry3<f64>,
    img: &RodImage,
    vp: &Vector2<f64>,
    targets: &AlignmentTargets,
    s: &PegInHoleScenario,
) -> Result<Vector6<f64>> {
    let ys = [*vp, img.contour_px[0], img.contour_px[1]];
    let errs = [
        vanishing_error(vp, targets),
        longitudinal_error(&img.contour_px[0], 0, targets),
        longitudinal_error(&img.contour_px[1], 1, targets),
    ];
    let mut l = DMatrix::zeros(6, 6);
    let mut e = DVector::zeros(6);
    for (i, f) in features.iter().enumerate() {
        let z = depth(m0, &f.homogeneous(base_from_tcp));
        if !z.is_finite() || z <= 0.0 {
            bail!("coarse depth of feature {i} is not positive");
        }
        let a = a_matrix(m0, f, base_from_tcp, &ys[i]) / z;
        for r in 0..2 {
            for c in 0..6 {
                l[(2 * i + r, c)] = a[(r, c)];
            }
            e[2 * i + r] = errs[i][r];
        }
    }
    let pinv = vservo_control::pseudo_inverse(&l, 1e-6)?;
    let tw = -(pinv * e) * s.ibvs_gain;
    Ok(scale_twist(
        &Vector6::from_column_slice(tw.as_slice()),
        s.servo.max_linear_m_s,
        s.servo.max_angular_rad_s,
    ))
}

/// The desired features at `O_m`, measured by the tracker on a rendered frame.
pub fn sample_targets(world: &PegInHoleWorld) -> Result<AlignmentTargets> {
    let frame = world.render_frame(&world.world_from_om, 0, 0)?;
    let mut tracker = RodTracker::new(RodParams::default())?;
    let Tracked::Tracked(mut f) = tracker.init_auto(&frame)? else {
        bail!("desired features at O_m: the rod tracker found no rod");
    };
    // The moving-edge state after the automatic initialisation is not the one the servo ends
    // in: the contour points move by a few 0.01 px over the first tracked frames (0.047 px of
    // rod width, 1.3 mm along the viewing ray), so the targets are read once the tracker has
    // settled on the O_m frame (changes below 1e-4 px, at most 200 frames).
    for _ in 0..200 {
        let Tracked::Tracked(g) = tracker.track(&frame)? else {
            bail!("desired features at O_m: the rod tracker lost the rod on a still frame");
        };
        let moved = (0..2)
            .map(|i| {
                (g.contour_points[i].u_px - f.contour_points[i].u_px)
                    .hypot(g.contour_points[i].v_px - f.contour_points[i].v_px)
            })
            .fold(0.0, f64::max);
        f = g;
        if moved < 1e-4 {
            break;
        }
    }
    let img = rod_image(&f);
    let vp = img
        .vanishing_px
        .ok_or_else(|| anyhow!("desired features at O_m: vanishing point at infinity"))?;
    Ok(AlignmentTargets {
        vanishing_px: vp,
        contour_px: img.contour_px,
    })
}

/// Status of a method that was not run on a trial.
pub const NOT_RUN: &str = "not run";

/// Runs one seeded trial: the adaptive method, and IBVS when `with_ibvs`.
pub fn run_trial(
    world: &PegInHoleWorld,
    targets: &AlignmentTargets,
    seed: u64,
    with_ibvs: bool,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<TrialOutcome> {
    run_trial_recorded(world, targets, seed, with_ibvs, progress, None)
}

/// [`run_trial`], recording the adaptive method's phase 2 into `recorder` when given.
pub fn run_trial_recorded(
    world: &PegInHoleWorld,
    targets: &AlignmentTargets,
    seed: u64,
    with_ibvs: bool,
    progress: Option<&indicatif::ProgressBar>,
    recorder: Option<&mut crate::record::PegRecorder>,
) -> Result<TrialOutcome> {
    let s = &world.scenario;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let e_tip = rng.gen_range(-s.layout.plate_tip_error_max_m..s.layout.plate_tip_error_max_m);
    let phi = e_tip / world.tip_radius_m;
    let c = coarse(world, &mut rng);
    let model = rod_model(world, &c.m0)?;
    // Phase 1: PTP from a home pose (A1 turned away) to the taught approach pose.
    let mut home = world.q_approach.clone();
    home[0] += 0.6;
    let ptp = ptp_time(&world.chain, &home, &world.q_approach, s.ptp_speed_fraction);
    let adaptive = run_method(
        world,
        Method::Adaptive,
        phi,
        &c,
        targets,
        &model,
        &world.q_approach,
        seed,
        progress,
        recorder,
    )?;
    let ibvs = if with_ibvs {
        run_method(
            world,
            Method::Ibvs,
            phi,
            &c,
            targets,
            &model,
            &world.q_approach,
            seed,
            progress,
            None,
        )?
    } else {
        MethodOutcome {
            method: Method::Ibvs,
            converged: false,
            status: NOT_RUN.into(),
            steps: 0,
            servo_time_s: 0.0,
            final_feature_error_px: f64::NAN,
            om_position_error_mm: [f64::NAN; 3],
            om_orientation_error_deg: [f64::NAN; 3],
            om_error_along_ray_mm: f64::NAN,
            om_error_across_ray_mm: f64::NAN,
            final_position_error_mm: [f64::NAN; 3],
            final_orientation_error_deg: [f64::NAN; 3],
            insertion: None,
            switches: Vec::new(),
            joint_limit_margin_min_rad: f64::NAN,
            records: Vec::new(),
        }
    };
    Ok(TrialOutcome {
        seed,
        plate_tip_error_mm: e_tip * 1e3,
        intrinsics_error: c.intrinsics_error,
        camera_position_error_mm: c.position_error_mm,
        camera_rotation_error_deg: c.rotation_error_deg,
        ptp_time_s: ptp,
        adaptive,
        ibvs,
    })
}

/// Summary of one method over the trials.
#[derive(Debug, Clone, Serialize)]
pub struct MethodSummary {
    /// Trials the method ran on.
    pub trials: usize,
    /// Mean |tip error along the viewing ray| at `O_m`, mm.
    pub mean_abs_along_ray_mm: f64,
    /// Worst |tip error across the viewing ray| at `O_m` of the converged trials, mm.
    pub worst_abs_across_ray_mm: f64,
    /// Trials ending phase 2 with < 1 px.
    pub converged: usize,
    /// Trials where the rod entered the probe.
    pub inserted: usize,
    /// Fraction inserted.
    pub success_rate: f64,
    /// Worst final longitudinal error of the converged trials, px.
    pub worst_final_feature_error_px: f64,
    /// Smallest clearance left, mm (NaN when none inserted).
    pub min_clearance_mm: f64,
    /// Mean clearance left over trials that reached phase 3, mm.
    pub mean_clearance_mm: f64,
    /// Worst tip error norm at `O_m`, mm.
    pub worst_om_position_error_mm: f64,
    /// Mean phase-2 time, s.
    pub mean_servo_time_s: f64,
}

fn method_summary<'a>(outs: impl Iterator<Item = &'a MethodOutcome> + Clone) -> MethodSummary {
    let n = outs.clone().count().max(1);
    let conv: Vec<&MethodOutcome> = outs.clone().filter(|o| o.converged).collect();
    let ins = outs
        .clone()
        .filter(|o| o.insertion.is_some_and(|c| c.inserted))
        .count();
    let clear: Vec<f64> = outs
        .clone()
        .filter_map(|o| o.insertion.map(|c| c.clearance_mm))
        .collect();
    MethodSummary {
        trials: outs.clone().count(),
        mean_abs_along_ray_mm: outs
            .clone()
            .map(|o| o.om_error_along_ray_mm.abs())
            .sum::<f64>()
            / n as f64,
        worst_abs_across_ray_mm: conv
            .iter()
            .map(|o| o.om_error_across_ray_mm.abs())
            .fold(0.0, f64::max),
        converged: conv.len(),
        inserted: ins,
        success_rate: ins as f64 / n as f64,
        worst_final_feature_error_px: conv
            .iter()
            .map(|o| o.final_feature_error_px)
            .fold(0.0, f64::max),
        min_clearance_mm: clear.iter().copied().fold(f64::NAN, f64::min),
        mean_clearance_mm: if clear.is_empty() {
            f64::NAN
        } else {
            clear.iter().sum::<f64>() / clear.len() as f64
        },
        worst_om_position_error_mm: outs
            .clone()
            .map(|o| Vector3::from(o.om_position_error_mm).norm())
            .fold(0.0, f64::max),
        mean_servo_time_s: outs.map(|o| o.servo_time_s).sum::<f64>() / n as f64,
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PegInHoleSummary {
    /// Scenario name.
    pub scenario: String,
    /// First seed.
    pub seed: u64,
    /// Adaptive servo of the first trial reached < 1 px.
    pub converged: bool,
    /// Phase-2 frames of the first trial.
    pub steps: usize,
    /// Simulated time of the first trial (PTP + servo), s.
    pub sim_time_s: f64,
    /// Final longitudinal error of the first trial, px.
    pub final_feature_error_px: f64,
    /// Tip position error at insertion, probe frame, mm (first trial).
    pub final_position_error_mm: [f64; 3],
    /// Rotation error at insertion, probe frame, degrees (first trial).
    pub final_orientation_error_deg: [f64; 3],
    /// Smallest joint-limit margin, rad (first trial).
    pub joint_limit_margin_min_rad: f64,
    /// Phases of the first trial.
    pub phases: Vec<Phase>,
    /// `ok` or why the first trial stopped.
    pub status: String,
    /// The rod entered the probe (first trial).
    pub inserted: bool,
    /// Clearance left at insertion, mm (first trial; null when phase 3 did not run).
    pub insertion_clearance_mm: Option<f64>,
    /// Number of trials.
    pub trials: usize,
    /// Fraction of trials inserted with the adaptive method.
    pub success_rate: f64,
    /// The adaptive method over all trials.
    pub adaptive: MethodSummary,
    /// Classical IBVS with the same coarse calibration over all trials.
    pub ibvs: MethodSummary,
    /// The first trial's details.
    pub first_trial: TrialOutcome,
}

/// Runs `trials` seeded trials and writes the run folder.
pub fn demo_peg_in_hole(
    scenario: &PegInHoleScenario,
    out: &Path,
    seed: u64,
    trials: usize,
) -> Result<PegInHoleSummary> {
    demo_peg_in_hole_recorded(scenario, out, seed, trials, None)
}

/// [`demo_peg_in_hole`], recording the first trial's adaptive phase 2 as MCAP when `record` is
/// given ([`crate::record::PegRecorder`]).
pub fn demo_peg_in_hole_recorded(
    scenario: &PegInHoleScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    record: Option<&crate::record::RecordOptions>,
) -> Result<PegInHoleSummary> {
    if trials == 0 {
        bail!("--trials must be at least 1");
    }
    let world = PegInHoleWorld::new(scenario.clone())?;
    let targets = sample_targets(&world)?;
    run_folder::create(out)?;
    let bar = indicatif::ProgressBar::new((trials * 2 * scenario.max_servo_steps) as u64)
        .with_prefix("peg-in-hole");
    let workers = scenario.threads.clamp(1, trials);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    let recorder = std::sync::Mutex::new(
        record
            .map(|r| crate::record::PegRecorder::create(r, scenario, seed, &world.camera))
            .transpose()?,
    );
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                if i >= trials {
                    break;
                }
                let mut rec = match i {
                    0 => recorder.lock().ok().and_then(|mut g| g.take()),
                    _ => None,
                };
                let r = run_trial_recorded(
                    &world,
                    &targets,
                    seed + i as u64,
                    i < scenario.ibvs_trials,
                    Some(&bar),
                    rec.as_mut(),
                );
                if let (Some(rec), Ok(mut g)) = (rec, recorder.lock()) {
                    *g = Some(rec);
                }
                if let Ok(o) = &r {
                    let line = |m: &MethodOutcome| {
                        format!(
                            "{} {:.1}s {:.3}px ray {:+.2}mm across {:+.2}mm clearance {}",
                            m.status,
                            m.servo_time_s,
                            m.final_feature_error_px,
                            m.om_error_along_ray_mm,
                            m.om_error_across_ray_mm,
                            m.insertion
                                .map_or("-".into(), |c| format!("{:.3}mm", c.clearance_mm)),
                        )
                    };
                    let text = format!(
                        "trial {}: plate {:+.1} mm | adaptive {} | ibvs {}",
                        o.seed,
                        o.plate_tip_error_mm,
                        line(&o.adaptive),
                        line(&o.ibvs)
                    );
                    if bar.is_hidden() {
                        eprintln!("{text}");
                    } else {
                        bar.println(text);
                    }
                }
                if let Ok(mut v) = results.lock() {
                    v.push((i, r));
                }
            });
        }
    });
    if let Some(r) = recorder
        .into_inner()
        .map_err(|_| anyhow!("a trial thread panicked"))?
    {
        r.finish()?;
    }
    let mut results = results
        .into_inner()
        .map_err(|_| anyhow!("a trial thread panicked"))?;
    results.sort_by_key(|(i, _)| *i);
    let outcomes = results
        .into_iter()
        .map(|(i, r)| r.with_context(|| format!("trial {}", seed + i as u64)))
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    write_trials_csv(&out.join("trials.csv"), &outcomes)?;
    let first = outcomes[0].clone();
    write_steps_csv(&out.join("steps.csv"), &first.adaptive.records)?;
    write_steps_csv(&out.join("steps_ibvs.csv"), &first.ibvs.records)?;
    write_plots(&out.join("plots"), &first)?;
    let a = &first.adaptive;
    let mut phases = vec![Phase {
        name: "ptp_to_camera".into(),
        start_s: 0.0,
        end_s: first.ptp_time_s,
    }];
    let mut start = first.ptp_time_s;
    let mut name = AlignmentPhase::Attitude.name().to_string();
    for (n, t) in &a.switches {
        phases.push(Phase {
            name: name.clone(),
            start_s: start,
            end_s: first.ptp_time_s + t,
        });
        start = first.ptp_time_s + t;
        name = n.clone();
    }
    if name != AlignmentPhase::Aligned.name() {
        phases.push(Phase {
            name,
            start_s: start,
            end_s: first.ptp_time_s + a.servo_time_s,
        });
    }
    if a.insertion.is_some() {
        phases.push(Phase {
            name: "ptp_to_probe_and_insert".into(),
            start_s: first.ptp_time_s + a.servo_time_s,
            end_s: first.ptp_time_s + a.servo_time_s + 2.0,
        });
    }
    let adaptive = method_summary(outcomes.iter().map(|o| &o.adaptive));
    let ibvs = method_summary(
        outcomes
            .iter()
            .map(|o| &o.ibvs)
            .filter(|m| m.status != NOT_RUN),
    );
    let summary = PegInHoleSummary {
        scenario: scenario.name.clone(),
        seed,
        converged: a.converged,
        steps: a.steps,
        sim_time_s: first.ptp_time_s + a.servo_time_s,
        final_feature_error_px: a.final_feature_error_px,
        final_position_error_mm: a.final_position_error_mm,
        final_orientation_error_deg: a.final_orientation_error_deg,
        joint_limit_margin_min_rad: a.joint_limit_margin_min_rad,
        phases,
        status: a.status.clone(),
        inserted: a.insertion.is_some_and(|c| c.inserted),
        insertion_clearance_mm: a.insertion.map(|c| c.clearance_mm),
        trials,
        success_rate: adaptive.success_rate,
        adaptive,
        ibvs,
        first_trial: first,
    };
    run_folder::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

fn write_trials_csv(path: &Path, outcomes: &[TrialOutcome]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    w.write_record([
        "seed",
        "plate_tip_error_mm",
        "camera_position_error_mm",
        "camera_rotation_error_deg",
        "method",
        "converged",
        "status",
        "servo_time_s",
        "final_feature_error_px",
        "om_error_x_mm",
        "om_error_y_mm",
        "om_error_z_mm",
        "om_error_along_ray_mm",
        "om_error_across_ray_mm",
        "lateral_entry_mm",
        "lateral_bottom_mm",
        "tilt_deg",
        "clearance_mm",
        "inserted",
    ])?;
    for o in outcomes {
        for m in [&o.adaptive, &o.ibvs] {
            let c = m.insertion;
            let f = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.4}"));
            w.write_record([
                o.seed.to_string(),
                format!("{:.3}", o.plate_tip_error_mm),
                format!("{:.3}", o.camera_position_error_mm),
                format!("{:.3}", o.camera_rotation_error_deg),
                format!("{:?}", m.method).to_lowercase(),
                m.converged.to_string(),
                m.status.clone(),
                format!("{:.3}", m.servo_time_s),
                format!("{:.4}", m.final_feature_error_px),
                format!("{:.4}", m.om_position_error_mm[0]),
                format!("{:.4}", m.om_position_error_mm[1]),
                format!("{:.4}", m.om_position_error_mm[2]),
                format!("{:.4}", m.om_error_along_ray_mm),
                format!("{:.4}", m.om_error_across_ray_mm),
                f(c.map(|c| c.lateral_entry_mm)),
                f(c.map(|c| c.lateral_bottom_mm)),
                f(c.map(|c| c.tilt_deg)),
                f(c.map(|c| c.clearance_mm)),
                c.is_some_and(|c| c.inserted).to_string(),
            ])?;
        }
    }
    w.flush()?;
    Ok(())
}

fn write_steps_csv(path: &Path, records: &[StepRecord]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    let mut header: Vec<String> = [
        "t_s",
        "phase",
        "vanishing_error_px",
        "translation_error_px",
        "longitudinal_error_px",
        "lyapunov",
        "param_err_vp",
        "param_err_p1",
        "param_err_p2",
        "tip_err_x_mm",
        "tip_err_y_mm",
        "tip_err_z_mm",
        "width_error_px",
        "tip_along_ray_mm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    header.extend((0..6).map(|i| format!("twist_{i}")));
    header.extend((1..=6).map(|i| format!("q_a{i}_rad")));
    w.write_record(&header)?;
    for r in records {
        let mut row = vec![format!("{:.3}", r.t_s), r.phase.clone()];
        row.extend(
            [
                r.vanishing_error_px,
                r.translation_error_px,
                r.longitudinal_error_px,
                r.lyapunov,
            ]
            .iter()
            .chain(r.parameter_error.iter())
            .chain(r.tip_error_mm.iter())
            .chain([r.width_error_px, r.tip_along_ray_mm].iter())
            .chain(r.twist.iter())
            .chain(r.q_rad.iter())
            .map(|v| format!("{v:.6e}")),
        );
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

fn with_switches(mut series: Vec<Series>, o: &MethodOutcome, lo: f64, hi: f64) -> Vec<Series> {
    for (name, t) in &o.switches {
        series.push(Series {
            label: format!("switch: {name}"),
            points: vec![(*t, lo), (*t, hi)],
        });
    }
    series
}

fn write_plots(dir: &Path, o: &TrialOutcome) -> Result<()> {
    let a = &o.adaptive;
    let col = |f: &dyn Fn(&StepRecord) -> f64, recs: &[StepRecord]| -> Vec<(f64, f64)> {
        recs.iter().map(|r| (r.t_s, f(r))).collect()
    };
    let range = |pts: &[(f64, f64)]| {
        let v: Vec<f64> = pts
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        (
            v.iter().copied().fold(f64::INFINITY, f64::min).max(1e-3),
            v.iter().copied().fold(0.0, f64::max).max(1.0),
        )
    };
    type Figure<'a> = (&'a str, &'a str, &'a dyn Fn(&StepRecord) -> f64);
    let figs: [Figure; 3] = [
        (
            "vanishing_point_error.png",
            "Image error of the vanishing point |Δy_v| (Fig. 8)",
            &|r| r.vanishing_error_px,
        ),
        (
            "translation_error.png",
            "Translation (collinearity) error max |Δy_di| (Fig. 9)",
            &|r| r.translation_error_px,
        ),
        (
            "longitudinal_error.png",
            "Longitudinal error max |Δy_pi| (Fig. 10)",
            &|r| r.longitudinal_error_px,
        ),
    ];
    for (file, title, f) in figs {
        let pa = col(f, &a.records);
        let pi = col(f, &o.ibvs.records);
        let (lo, hi) = range(&pa);
        let series = with_switches(
            vec![
                Series {
                    label: "adaptive (uncalibrated)".into(),
                    points: pa,
                },
                Series {
                    label: "IBVS, coarse calibration".into(),
                    points: pi,
                },
            ],
            a,
            lo,
            hi,
        );
        plots::time_series(&dir.join(file), title, "px", &series, true)?;
    }
    let pv = col(&|r| r.lyapunov, &a.records);
    let (lo, hi) = range(&pv);
    plots::time_series(
        &dir.join("lyapunov.png"),
        "Lyapunov function V(t) of Eq. 16 (true M)",
        "V",
        &with_switches(
            vec![Series {
                label: "V".into(),
                points: pv,
            }],
            a,
            lo,
            hi,
        ),
        true,
    )?;
    let names = ["vanishing point", "point 1", "point 2"];
    let series: Vec<Series> = (0..3)
        .map(|i| Series {
            label: names[i].into(),
            points: col(&|r| r.parameter_error[i], &a.records),
        })
        .collect();
    plots::time_series(
        &dir.join("parameters.png"),
        "Estimated parameters: |θ̂ − θ| / |θ| per feature",
        "relative error",
        &series,
        false,
    )?;
    let series: Vec<Series> = (0..3)
        .map(|i| Series {
            label: ["x", "y", "z"][i].into(),
            points: col(&|r| r.tip_error_mm[i], &a.records),
        })
        .collect();
    plots::time_series(
        &dir.join("tip_error.png"),
        "Rod tip error against O_m (world), adaptive",
        "mm",
        &series,
        false,
    )?;
    Ok(())
}

/// The position of the rod tip at `O_m` seen by the camera, pixels (for tests).
pub fn om_tip_px(world: &PegInHoleWorld) -> Option<Vector2<f64>> {
    let p = world.cam_from_world * world.world_from_om * Point3::origin();
    world.camera.project(&p).map(|pr| to_v2(&pr.pixel))
}
