//! The first closed loop (step 1 of dual-arm-multicamera-ibvs, section 5.1): rendered frames of
//! the fixed head camera → blob centroids of four markers per end-effector → point IBVS with
//! null-space joint-limit avoidance (Eq. 22-28) → two simulated 7-DOF SDA5F arms.
//!
//! Each arm servoes its own four markers to the features rendered at its taught pre-alignment
//! pose. Features always come from the images (blob tracking), never from the renderer's ground
//! truth; the robot model and the camera calibration are used for what the paper uses them for:
//! the depths in the interaction matrix and the Jacobian `W J` (Eq. 20-23), plus the seeds that
//! tell the tracker which blob is which marker in the first frame.

use crate::scenario::{ArmSpec, DepthSource, PreAlignScenario, RelativeErrorSpec, Side};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_calib::{Camera, ImagePoint};
use vservo_control::ik::{solve_ik, IkOptions};
use vservo_control::{
    eye_to_hand_point_jacobian, look_at, rpy_isometry, sda5f, DualArmPlan, PlannedWaypoints,
    SerialChain, SimRobot, SteppedRobot,
};
use vservo_datasets::{
    marker_layout_m, marker_plate, render, FramePoses, Material, Primitive, RenderOptions,
    Rendered, Scene, Shape,
};
use vservo_vision::{Blob, BlobTracker, Frame, FrameImage, Tracked};

/// Everything about one arm during a run. `R` is the robot: the kinematic [`SimRobot`] by default,
/// or a driver of a real or fake controller ([`PreAlignLoop::with_robots`]).
pub struct ArmLoop<R = SimRobot> {
    /// Which arm.
    pub side: Side,
    /// The arm (simulated, or a controller's driver).
    pub robot: R,
    /// Joint positions at the taught pose.
    pub taught_q: DVector<f64>,
    /// Taught tool pose.
    pub taught_base_from_tool: Isometry3<f64>,
    /// Where the marker plate sits on the tool.
    pub tool_from_plate: Isometry3<f64>,
    /// Marker centres in the plate frame.
    pub markers_plate_m: [Point3<f64>; 4],
    /// Desired features s* (pixels), from the frame rendered at the taught pose.
    pub desired_px: Vec<ImagePoint>,
    /// Depths of the markers at the taught pose, metres.
    pub desired_depth_m: Vec<f64>,
    /// Frame-to-frame tracker of the four markers.
    pub tracker: BlobTracker,
    /// Current features (last frame), `None` for a lost marker.
    pub current_px: Vec<Option<ImagePoint>>,
    /// Why the arm was stopped, if it was.
    pub stopped: Option<String>,
    /// Last joint-velocity command, rad/s.
    pub last_qdot: DVector<f64>,
}

impl<R: SteppedRobot> ArmLoop<R> {
    /// Frame id of the plate in the scene.
    pub fn plate_frame(&self) -> String {
        format!("{}_plate", self.side.name())
    }
    /// Current `base_from_tool`.
    pub fn base_from_tool(&self) -> Result<Isometry3<f64>> {
        Ok(self.robot.chain().forward(&self.robot.joint_positions()?)?)
    }
    /// Marker centres in the camera frame at joint positions `q`.
    pub fn markers_cam(
        &self,
        q: &DVector<f64>,
        cam_from_base: &Isometry3<f64>,
    ) -> Result<Vec<Point3<f64>>> {
        let cam_from_plate = cam_from_base * self.robot.chain().forward(q)? * self.tool_from_plate;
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
    /// Tool pose error against the taught pose: position (mm, base axes, signed: current − taught)
    /// and orientation (rotation vector of R_taught⁻¹... expressed in base axes, degrees).
    pub fn pose_error(&self) -> Result<([f64; 3], [f64; 3])> {
        let cur = self.base_from_tool()?;
        let dp = (cur.translation.vector - self.taught_base_from_tool.translation.vector) * 1000.0;
        let dr = (cur.rotation * self.taught_base_from_tool.rotation.inverse())
            .scaled_axis()
            .map(f64::to_degrees);
        Ok(([dp.x, dp.y, dp.z], [dr.x, dr.y, dr.z]))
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

/// The whole closed loop: world, camera, arms (driving robots `R`, see [`ArmLoop`]).
pub struct PreAlignLoop<R = SimRobot> {
    /// The scenario it runs.
    pub scenario: PreAlignScenario,
    /// The fixed camera.
    pub camera: Camera,
    /// Its pose.
    pub cam_from_base: Isometry3<f64>,
    /// The controller's model of the fixed camera (= `camera` unless the scenario has a
    /// `calibration_error`): planning, depths and interaction matrices use it, the renderer
    /// draws with `camera`.
    pub model_camera: Camera,
    /// The controller's model of `cam_from_base`.
    pub model_cam_from_base: Isometry3<f64>,
    /// The scene drawn by the renderer.
    pub scene: Scene,
    /// Both arms.
    pub arms: Vec<ArmLoop<R>>,
    /// Steps done.
    pub step_count: usize,
    /// Trial seed (noise of every frame derives from it).
    pub seed: u64,
    /// Consecutive steps below the convergence threshold.
    below_count: usize,
    /// Step of the last waypoint switch (0 before the first).
    progress_step: usize,
    /// The visual path plan, when planning.
    pub plan: Option<PlanState>,
}

/// Frame poses of the scene for the given joint positions.
fn frame_poses<R: SteppedRobot>(arms: &[ArmLoop<R>], qs: &[DVector<f64>]) -> Result<FramePoses> {
    let mut poses = FramePoses::new();
    for (arm, q) in arms.iter().zip(qs) {
        let chain = arm.robot.chain();
        let base_from_tool = chain.forward(q)?;
        poses.insert(arm.plate_frame(), base_from_tool * arm.tool_from_plate);
        // Held objects (scenario `held_objects`) attach to `<side>_tool`.
        poses.insert(format!("{}_tool", arm.side.name()), base_from_tool);
        // The arm's links, drawn as grey cylinders between successive joint origins.
        let links = chain.link_poses(q)?;
        for (k, pair) in links.windows(2).enumerate() {
            poses.insert(
                format!("{}_link{k}", arm.side.name()),
                segment_pose(&pair[0].translation.vector, &pair[1].translation.vector),
            );
        }
    }
    Ok(poses)
}

/// A frame at the midpoint of a segment with z along it (for drawing a link as a cylinder).
fn segment_pose(a: &Vector3<f64>, b: &Vector3<f64>) -> Isometry3<f64> {
    let d = b - a;
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
        // d is anti-parallel to z (or zero): a half turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts(Translation3::from(0.5 * (a + b)), rot)
}

/// The plate mount: centre `plate_lift_toward_camera_m` from the tool origin towards the camera
/// centre, then shifted by `plate_shift_base_m` (base axes), and normal (+z) pointing at the
/// camera, all when the tool is at its taught pose.
fn plate_mount(
    spec: &ArmSpec,
    taught: &Isometry3<f64>,
    cam_from_base: &Isometry3<f64>,
) -> Result<Isometry3<f64>> {
    let eye_base = cam_from_base.inverse() * Point3::origin();
    let tool_base = Point3::from(taught.translation.vector);
    let towards = (eye_base - tool_base)
        .try_normalize(1e-9)
        .context("the camera is at the tool origin")?;
    let centre_base = tool_base
        + towards * spec.plate_lift_toward_camera_m
        + Vector3::from(spec.plate_shift_base_m);
    // look_at gives cam_from_world for a camera at `centre` looking at `eye` (its z axis); we
    // want the plate's +z to point at the eye, so use the inverse of that pose.
    let plate_as_cam = look_at(centre_base, eye_base, Vector3::z()).context("plate orientation")?;
    let base_from_plate = plate_as_cam.inverse();
    Ok(taught.inverse() * base_from_plate)
}

fn arm_chain(side: Side, torso_rad: f64) -> SerialChain {
    match side {
        Side::Left => sda5f::left_arm(torso_rad),
        Side::Right => sda5f::right_arm(torso_rad),
    }
}

/// A joint closer than this to a limit counts as at the limit for `control.stall_s`, radians.
const STALL_LIMIT_MARGIN_RAD: f64 = 0.01;

/// Sub-steps of [`ik_by_continuation`].
const CONTINUATION_STEPS: usize = 20;
/// Null-space posture iterations before each continuation sub-step.
const CONTINUATION_POSTURE_ITERATIONS: usize = 5;
/// Largest joint change of one continuation sub-step, radians: more is a jump to another IK
/// branch.
const CONTINUATION_MAX_JUMP_RAD: f64 = 0.5;

/// Joint positions at `target` reached from the taught configuration the way the arm would get
/// there: IK along the straight pose path from `taught` to `target` (translation interpolated,
/// rotation slerped, [`CONTINUATION_STEPS`] sub-steps), each sub-step seeded with the previous
/// solution. The result is on the taught configuration's IK branch and connected to it within
/// the joint limits. A single IK from the taught joints can land on another branch (a wrist half
/// a turn away) from which the straight path back needs a joint past its limit: the servo then
/// stalls at that limit. Fails when a sub-step has no solution or jumps by more than
/// [`CONTINUATION_MAX_JUMP_RAD`].
pub fn ik_by_continuation(
    chain: &SerialChain,
    taught: &Isometry3<f64>,
    taught_q: &DVector<f64>,
    target: &Isometry3<f64>,
) -> Result<DVector<f64>> {
    let mut q = taught_q.clone();
    for k in 1..=CONTINUATION_STEPS {
        // Self-motion towards the taught posture first (as the servo's posture term does): the
        // arm's one redundant degree of freedom keeps the elbow where it was taught instead of
        // drifting into a joint limit along the path.
        for _ in 0..CONTINUATION_POSTURE_ITERATIONS {
            let j6 = chain.jacobian(&q)?;
            let j = DMatrix::from_iterator(6, j6.ncols(), j6.iter().copied());
            let pinv = vservo_control::pseudo_inverse(&j, 1e-6)?;
            let pull = taught_q - &q;
            let step = (&pull - &pinv * (&j * &pull)) * 0.5;
            let amax = step.amax();
            let scale = if amax > 0.05 { 0.05 / amax } else { 1.0 };
            q = chain.clamp_to_limits(&(&q + step * scale))?;
        }
        let f = k as f64 / CONTINUATION_STEPS as f64;
        let pose = Isometry3::from_parts(
            Translation3::from(
                taught
                    .translation
                    .vector
                    .lerp(&target.translation.vector, f),
            ),
            taught.rotation.slerp(&target.rotation, f),
        );
        let next = solve_ik(chain, &pose, &q, &IkOptions::default())
            .with_context(|| format!("IK continuation to the start, sub-step {k}"))?;
        let jump = (&next - &q).amax();
        if jump > CONTINUATION_MAX_JUMP_RAD {
            bail!(
                "IK continuation to the start, sub-step {k}: the joints jump by {jump:.2} rad \
                 (another IK branch)"
            );
        }
        q = next;
    }
    Ok(q)
}

/// Seed offset of the IK seeds [`start_configuration`] tries (its own stream: the start draws
/// do not change).
const START_BRANCH_STREAM: u64 = 0x57A2_7B2A_0000_0001;
/// Random IK seeds [`start_configuration`] tries.
const START_BRANCH_SEEDS: usize = 8;

/// The joint configuration of an arm at its start pose `target`: the first of
///
/// 1. the configuration reached from the taught one along the straight pose path
///    ([`ik_by_continuation`] from `taught_q`), i.e. where the arm is after moving there;
/// 2. an IK solution (from the taught joints, then from [`START_BRANCH_SEEDS`] random seeds
///    drawn from `branch_seed`) from which the straight pose path back to `taught` stays within
///    the joint limits ([`ik_by_continuation`] from it to `taught`);
/// 3. the IK solution from the taught joints.
///
/// The flag is false in case 3.
/// Step 1's visual path plan interpolates the pose on that straight path: from a configuration
/// of case 3 the arm meets a joint limit on its way (the trial then fails there). The start pose
/// is the same in every case, only the IK branch differs. Fails when the pose has no IK solution.
pub fn start_configuration(
    chain: &SerialChain,
    taught: &Isometry3<f64>,
    taught_q: &DVector<f64>,
    target: &Isometry3<f64>,
    branch_seed: u64,
) -> Result<(DVector<f64>, bool)> {
    if let Ok(q) = ik_by_continuation(chain, taught, taught_q, target) {
        return Ok((q, true));
    }
    let plain = solve_ik(chain, target, taught_q, &IkOptions::default())?;
    let connected = |q: &DVector<f64>| ik_by_continuation(chain, target, q, taught).is_ok();
    if connected(&plain) {
        return Ok((plain, true));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(branch_seed);
    for _ in 0..START_BRANCH_SEEDS {
        let seed = DVector::from_fn(chain.dof(), |j, _| {
            let (lo, hi) = (chain.joints[j].lower_rad, chain.joints[j].upper_rad);
            rng.gen_range(lo..=hi)
        });
        if let Ok(q) = solve_ik(chain, target, &seed, &IkOptions::default()) {
            if connected(&q) {
                return Ok((q, true));
            }
        }
    }
    Ok((plain, false))
}

/// Seed offset of the calibration-error draw (its own stream: the start draws do not change).
const CALIBRATION_ERROR_STREAM: u64 = 0xCA1B_0000_0000_0001;

/// The generator of the measurement noise of frame `index` of trial `seed` (step 1 and step 2
/// use distinct indices).
pub fn measurement_noise_rng(seed: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        seed.wrapping_mul(0xD1B5_4A32_D192_ED03)
            .wrapping_add(index.wrapping_mul(0x9E37_79B9_7F4A_7C15))
            ^ 0x0123_4567_89AB_CDEF,
    )
}

/// A random pose offset: translation of a length uniform in `mm` along a random direction and a
/// rotation of an angle uniform in `deg` about a random axis (applied in the base frame at the tool).
pub fn random_offset(
    rng: &mut ChaCha8Rng,
    mm: [f64; 2],
    deg: [f64; 2],
) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let unit = |rng: &mut ChaCha8Rng| -> Vector3<f64> {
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
    };
    let len_m = rng.gen_range(mm[0]..=mm[1]) / 1000.0;
    let t = unit(rng) * len_m;
    let ang = rng.gen_range(deg[0]..=deg[1]).to_radians();
    let r = UnitQuaternion::from_scaled_axis(unit(rng) * ang);
    (t, r)
}

impl PreAlignLoop<SimRobot> {
    /// Set up a trial: taught poses by IK, plate mounts, the scene, desired features from a
    /// frame rendered at the taught poses, random start poses (seeded) and tracker seeds.
    pub fn new(scenario: PreAlignScenario, seed: u64) -> Result<Self> {
        scenario.validate()?;
        let camera = scenario.camera.camera()?;
        let cam_from_base = scenario.camera.cam_from_base()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut scene = Scene {
            background_rgb: [90, 90, 95],
            ..Scene::default()
        };
        if let Some(a) = scenario.ambient {
            scene.ambient = a;
        }
        // A table below the workspace.
        scene.primitives.push(Primitive {
            name: "table".into(),
            frame: "world".into(),
            frame_from_primitive: Isometry3::translation(0.6, 0.0, scenario.table_height_m),
            shape: Shape::Plane {
                half_width_m: Some(0.5),
                half_height_m: Some(0.8),
            },
            material: Material::Checker {
                rgb_a: [150, 140, 120],
                rgb_b: [120, 110, 95],
                square_m: 0.1,
            },
            is_marker: false,
        });
        let mut arms = Vec::new();
        for spec in &scenario.arms {
            let chain = arm_chain(spec.side, scenario.torso_rad);
            let taught = spec.taught_base_from_tool();
            let taught_q = solve_ik(&chain, &taught, &spec.seed(), &IkOptions::default())
                .with_context(|| format!("taught pose of the {} arm", spec.side.name()))?;
            let tool_from_plate = plate_mount(spec, &taught, &cam_from_base)?;
            let name = spec.side.name();
            scene.primitives.extend(marker_plate(
                &format!("{name}_plate"),
                &format!("{name}/"),
                scenario.markers.half_side_m,
                scenario.markers.radius_m,
                scenario.markers.rgb,
            ));
            for k in 0..chain.dof() {
                scene.primitives.push(Primitive {
                    name: format!("{name}_link{k}"),
                    frame: format!("{name}_link{k}"),
                    frame_from_primitive: Isometry3::identity(),
                    shape: Shape::Cylinder {
                        radius_m: 0.035,
                        half_length_m: 0.0,
                    },
                    material: Material::Lambert {
                        rgb: [200, 200, 205],
                    },
                    is_marker: false,
                });
            }
            // The start configuration is set below, once every arm is known.
            let robot = SimRobot::new(chain, taught_q.clone())?;
            let tracker = BlobTracker::new(scenario.blobs.clone())?;
            let markers_plate_m = marker_layout_m(scenario.markers.half_side_m);
            arms.push(ArmLoop {
                side: spec.side,
                robot,
                taught_q,
                taught_base_from_tool: taught,
                tool_from_plate,
                markers_plate_m,
                desired_px: Vec::new(),
                desired_depth_m: Vec::new(),
                tracker,
                current_px: vec![None; 4],
                stopped: None,
                last_qdot: DVector::zeros(7),
            });
        }
        // The link cylinders need lengths: set them from the zero pose (link lengths are constant).
        for arm in &arms {
            let links = arm.robot.chain().link_poses(&arm.taught_q)?;
            for (k, pair) in links.windows(2).enumerate() {
                let len = (pair[1].translation.vector - pair[0].translation.vector).norm();
                let name = format!("{}_link{k}", arm.side.name());
                if let Some(p) = scene.primitives.iter_mut().find(|p| p.name == name) {
                    p.shape = Shape::Cylinder {
                        radius_m: 0.035,
                        half_length_m: 0.5 * len.max(1e-3),
                    };
                }
            }
        }
        scene
            .primitives
            .extend(scenario.held_objects.iter().cloned());
        scene.primitives.retain(
            |p| !matches!(p.shape, Shape::Cylinder { half_length_m, .. } if half_length_m <= 0.0),
        );
        let (model_camera, model_cam_from_base) = match &scenario.calibration_error {
            Some(c) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ CALIBRATION_ERROR_STREAM);
                (
                    c.perturb_camera(&camera, &mut rng),
                    c.perturb_pose(&cam_from_base, &mut rng),
                )
            }
            None => (camera.clone(), cam_from_base),
        };
        let mut lp = Self {
            scenario,
            camera,
            cam_from_base,
            model_camera,
            model_cam_from_base,
            scene,
            arms,
            step_count: 0,
            seed,
            below_count: 0,
            progress_step: 0,
            plan: None,
        };
        let starts = match lp.scenario.start.relative_error.clone() {
            None => lp.random_offset_starts(&mut rng)?,
            Some(spec) => lp.relative_error_starts(&spec, &mut rng)?,
        };
        for (arm, q0) in lp.arms.iter_mut().zip(starts) {
            arm.robot = SimRobot::new(arm.robot.chain().clone(), q0)?;
        }
        lp.init_desired_features()?;
        lp.init_trackers()?;
        if lp.scenario.control.planning.enabled && lp.arms.iter().all(|a| a.stopped.is_none()) {
            lp.plan = Some(lp.make_plan()?);
        }
        Ok(lp)
    }
}

impl<R: SteppedRobot> PreAlignLoop<R> {
    /// The same loop, before its first step, driving `robots` (one per arm, scenario order; e.g.
    /// drivers of real or fake controllers) instead of its robots: the trackers (and the plan)
    /// are initialised again at the new robots' joint positions.
    pub fn with_robots<S: SteppedRobot>(self, robots: Vec<S>) -> Result<PreAlignLoop<S>> {
        if robots.len() != self.arms.len() {
            bail!("{} robots for {} arms", robots.len(), self.arms.len());
        }
        if self.step_count != 0 {
            bail!("robots can only be swapped before the first step");
        }
        let mut arms = Vec::new();
        for (a, robot) in self.arms.into_iter().zip(robots) {
            if robot.dof() != a.robot.dof() {
                bail!(
                    "the {} arm has {} joints, its robot {}",
                    a.side.name(),
                    a.robot.dof(),
                    robot.dof()
                );
            }
            arms.push(ArmLoop {
                side: a.side,
                robot,
                taught_q: a.taught_q,
                taught_base_from_tool: a.taught_base_from_tool,
                tool_from_plate: a.tool_from_plate,
                markers_plate_m: a.markers_plate_m,
                desired_px: a.desired_px,
                desired_depth_m: a.desired_depth_m,
                tracker: a.tracker,
                current_px: a.current_px,
                stopped: None,
                last_qdot: a.last_qdot,
            });
        }
        let mut lp = PreAlignLoop {
            scenario: self.scenario,
            camera: self.camera,
            cam_from_base: self.cam_from_base,
            model_camera: self.model_camera,
            model_cam_from_base: self.model_cam_from_base,
            scene: self.scene,
            arms,
            step_count: 0,
            seed: self.seed,
            below_count: 0,
            progress_step: 0,
            plan: None,
        };
        lp.init_trackers()?;
        if lp.scenario.control.planning.enabled && lp.arms.iter().all(|a| a.stopped.is_none()) {
            lp.plan = Some(lp.make_plan()?);
        }
        Ok(lp)
    }

    /// Start configurations: a random offset of each taught tool pose, reached by IK from the
    /// taught joints.
    fn random_offset_starts(&self, rng: &mut ChaCha8Rng) -> Result<Vec<DVector<f64>>> {
        let st = &self.scenario.start;
        let mut out = Vec::new();
        for arm in &self.arms {
            let (dt, dr) = random_offset(rng, st.position_offset_mm, st.orientation_offset_deg);
            let taught = arm.taught_base_from_tool;
            let start = Isometry3::from_parts(
                Translation3::from(taught.translation.vector + dt),
                dr * taught.rotation,
            );
            let q0 = solve_ik(
                arm.robot.chain(),
                &start,
                &arm.taught_q,
                &IkOptions::default(),
            )
            .with_context(|| {
                format!(
                    "start pose of the {} arm (seed {})",
                    arm.side.name(),
                    self.seed
                )
            })?;
            out.push(q0);
        }
        Ok(out)
    }

    fn side_index(&self, side: Side) -> Result<usize> {
        self.arms
            .iter()
            .position(|a| a.side == side)
            .ok_or_else(|| anyhow!("the scenario has no {} arm", side.name()))
    }

    /// True when every marker of `arm` at joints `q` projects inside the image with `margin_px`
    /// and its plate faces the camera (normal within 75 deg of the viewing ray).
    pub fn markers_visible(
        &self,
        arm: &ArmLoop<R>,
        q: &DVector<f64>,
        margin_px: f64,
    ) -> Result<bool> {
        let cam_from_plate =
            self.cam_from_base * arm.robot.chain().forward(q)? * arm.tool_from_plate;
        for p in arm.markers_cam(q, &self.cam_from_base)? {
            let Some(pr) = self.camera.project(&p) else {
                return Ok(false);
            };
            if !self.camera.contains(&pr.pixel, margin_px) {
                return Ok(false);
            }
            let normal = cam_from_plate.rotation * Vector3::z();
            if normal.dot(&p.coords.normalize()) > -(75f64.to_radians().cos()) {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Start configurations from a relative error between plug and socket (see
    /// [`RelativeErrorSpec`]); with random directions, redrawn until both arms reach a start
    /// where every marker is visible.
    fn relative_error_starts(
        &self,
        spec: &RelativeErrorSpec,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<DVector<f64>>> {
        let (ri, li) = (self.side_index(Side::Right)?, self.side_index(Side::Left)?);
        let cam_from_tool = |i: usize| self.cam_from_base * self.arms[i].taught_base_from_tool;
        let plug_from_tool = Isometry3::translation(0.0, 0.0, -spec.plug_terminal_m);
        let socket_from_tool = Isometry3::translation(0.0, 0.0, -spec.socket_terminal_m);
        let plug1 = cam_from_tool(ri) * plug_from_tool.inverse();
        let socket1 = cam_from_tool(li) * socket_from_tool.inverse();
        let mut dp_given = Vector3::from(spec.position_mm) / 1000.0;
        let mut r_given =
            rpy_isometry([0.0; 3], spec.orientation_deg.map(f64::to_radians)).rotation;
        if spec.axes == crate::scenario::ErrorAxes::Base {
            let cb = self.cam_from_base.rotation;
            dp_given = cb * dp_given;
            r_given = cb * r_given * cb.inverse();
        }
        // Fixed errors: the paper does not say which object its error is measured from, so the
        // opposite sign (start and goal swapped) is the second draw.
        let attempts = if spec.random_directions { 500 } else { 2 };
        let mut why = String::new();
        for attempt in 0..attempts {
            let (dp, r_err) = if !spec.random_directions && attempt == 1 {
                (-dp_given, r_given.inverse())
            } else if spec.random_directions {
                let (d, r) = random_offset(
                    rng,
                    [dp_given.norm() * 1000.0; 2],
                    [r_given.angle().to_degrees(); 2],
                );
                (d, r)
            } else {
                (dp_given, r_given)
            };
            // Split the error between the arms: the plug takes the fraction f, the socket the
            // rest; an even split first, then uneven ones when an arm cannot reach its share.
            let c = plug1.rotation * socket1.rotation.inverse();
            let base_from_cam = self.cam_from_base.inverse();
            let mut qs = vec![DVector::zeros(0); self.arms.len()];
            let mut ok = false;
            // First only splits from which both arms can move straight back to their taught
            // poses within the joint limits (the path step 1 plans; see `start_configuration`),
            // then any split: the relative error is the same, only its share per arm differs.
            let splits = [0.5, 0.65, 0.35, 0.8, 0.2, 1.0, 0.0];
            for (connected_only, f) in [true, false]
                .into_iter()
                .flat_map(|c| splits.into_iter().map(move |f| (c, f)))
            {
                let q_plug = UnitQuaternion::from_scaled_axis(r_err.scaled_axis() * f);
                let q_sock = UnitQuaternion::from_scaled_axis(r_err.scaled_axis() * -(1.0 - f));
                let plug0 = Isometry3::from_parts(
                    Translation3::from(plug1.translation.vector + dp * f),
                    q_plug * plug1.rotation,
                );
                let socket0 = Isometry3::from_parts(
                    Translation3::from(socket1.translation.vector - dp * (1.0 - f)),
                    c.inverse() * q_sock * c * socket1.rotation,
                );
                let targets = [
                    (ri, base_from_cam * plug0 * plug_from_tool),
                    (li, base_from_cam * socket0 * socket_from_tool),
                ];
                ok = true;
                for (i, target) in targets {
                    let arm = &self.arms[i];
                    // The configuration the arm reaches from its taught one along the straight
                    // pose path when there is one, else (the straight path leaves the joint
                    // limits on the taught branch) the plain IK solution: the same start poses
                    // as without the continuation, only the IK branch can differ.
                    let q_start = start_configuration(
                        arm.robot.chain(),
                        &arm.taught_base_from_tool,
                        &arm.taught_q,
                        &target,
                        self.seed ^ START_BRANCH_STREAM ^ ((attempt as u64) << 8) ^ i as u64,
                    );
                    match q_start {
                        Ok((_, false)) if connected_only => {
                            why = format!(
                                "split {f}: the straight path of the {} arm to its taught pose \
                                 leaves the joint limits",
                                arm.side.name()
                            );
                            ok = false;
                        }
                        Ok((q, _)) if self.markers_visible(arm, &q, 10.0)? => qs[i] = q,
                        Ok(_) => {
                            why = format!(
                                "split {f}: a marker of the {} arm is not visible at the start",
                                arm.side.name()
                            );
                            ok = false;
                        }
                        Err(e) => {
                            why = format!("split {f}: {e}");
                            ok = false;
                        }
                    }
                }
                if ok {
                    // Every marker must also be unoccluded (the held objects and the arms may
                    // hide one): checked on the renderer's ground truth.
                    let truth = self.render_with_truth(&qs, 0)?;
                    let hidden = truth.markers.iter().find(|m| {
                        self.arms
                            .iter()
                            .any(|a| m.name.starts_with(&format!("{}/", a.side.name())))
                            && !(m.in_image && m.visible_fraction > 0.98)
                    });
                    match hidden {
                        None => break,
                        Some(m) => {
                            why = format!(
                                "split {f}: marker {} is hidden at the start ({:.0} % visible)",
                                m.name,
                                100.0 * m.visible_fraction
                            );
                            ok = false;
                        }
                    }
                }
                if std::env::var_os("VSERVO_DEBUG_START").is_some() {
                    eprintln!("{why}");
                }
            }
            if ok {
                if attempt == 1 && !spec.random_directions {
                    eprintln!("note: the relative error is applied with the opposite sign (the first sign has no reachable start with every marker visible: {why0})", why0 = why);
                }
                return Ok(qs);
            }
        }
        bail!(
            "start pose from the relative error (seed {}): {why} (after {attempts} draws)",
            self.seed
        )
    }

    /// The visual path plan from the measured initial features (depths from the model) to the
    /// measured desired ones (section 3; right arm planned, left derived through Eq. 3).
    fn make_plan(&self) -> Result<PlanState> {
        let (ri, li) = (self.side_index(Side::Right)?, self.side_index(Side::Left)?);
        let qs = self.joint_positions()?;
        let cam_from_plate = |i: usize, q: &DVector<f64>| -> Result<Isometry3<f64>> {
            Ok(self.model_cam_from_base
                * self.arms[i].robot.chain().forward(q)?
                * self.arms[i].tool_from_plate)
        };
        let plan = DualArmPlan::new(
            &self.model_camera.k_matrix(),
            &cam_from_plate(ri, &qs[ri])?,
            &cam_from_plate(ri, &self.arms[ri].taught_q)?,
            &cam_from_plate(li, &qs[li])?,
            &cam_from_plate(li, &self.arms[li].taught_q)?,
        )?;
        let points = |i: usize| -> Result<Vec<(ImagePoint, f64)>> {
            let arm = &self.arms[i];
            let depths = arm.markers_cam(&qs[i], &self.model_cam_from_base)?;
            arm.current_px
                .iter()
                .zip(depths)
                .map(|(c, d)| {
                    c.map(|c| (c, d.z))
                        .ok_or_else(|| anyhow!("marker lost before planning"))
                })
                .collect()
        };
        let mut waypoints = plan.waypoints(
            &self.model_camera,
            &points(ri)?,
            &points(li)?,
            self.scenario.control.planning.waypoints,
        )?;
        waypoints.replace_final(&self.arms[ri].desired_px, &self.arms[li].desired_px)?;
        Ok(PlanState {
            waypoints,
            index: 1,
            switches: Vec::new(),
        })
    }

    /// The features arm `i` servoes to now: its current waypoint, or its desired features.
    pub fn target_px(&self, i: usize) -> Vec<ImagePoint> {
        let arm = &self.arms[i];
        match &self.plan {
            Some(p) => match arm.side {
                Side::Right => p.waypoints.right[p.index].clone(),
                Side::Left => p.waypoints.left[p.index].clone(),
            },
            None => arm.desired_px.clone(),
        }
    }

    /// True when the last waypoint (the desired features) is the reference, or without a plan.
    pub fn on_final_waypoint(&self) -> bool {
        self.plan
            .as_ref()
            .is_none_or(|p| p.index + 1 >= p.waypoints.len())
    }

    fn render_opts(&self, frame_index: u64) -> RenderOptions {
        RenderOptions {
            seed: self
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(frame_index),
            ..self.scenario.render.clone()
        }
    }

    /// Render any camera (`cam_from_base`) at joint positions `qs` (one per arm).
    pub fn render_camera(
        &self,
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        qs: &[DVector<f64>],
        frame_index: u64,
    ) -> Result<Rendered> {
        let poses = frame_poses(&self.arms, qs)?;
        Ok(render(
            &self.scene,
            &poses,
            camera,
            cam_from_base,
            &self.render_opts(frame_index),
        )?)
    }

    /// Render the head camera at joint positions `qs` (one per arm), with the renderer's ground
    /// truth of the markers.
    pub fn render_with_truth(&self, qs: &[DVector<f64>], frame_index: u64) -> Result<Rendered> {
        let poses = frame_poses(&self.arms, qs)?;
        Ok(render(
            &self.scene,
            &poses,
            &self.camera,
            &self.cam_from_base,
            &self.render_opts(frame_index),
        )?)
    }

    /// Render the head camera at joint positions `qs` (one per arm).
    pub fn render_at(&self, qs: &[DVector<f64>], frame_index: u64) -> Result<Frame> {
        let r = self.render_with_truth(qs, frame_index)?;
        let stamp_ns = (frame_index as f64 * self.scenario.control.dt_s * 1e9).round() as u64;
        Ok(Frame::new(
            stamp_ns,
            self.scenario.camera.id.clone(),
            FrameImage::Rgb(r.image),
        ))
    }

    /// Pixels of an arm's markers at `q`, used only as tracker seeds. They come from the true
    /// camera, not the controller's model: they stand for the operator's clicks (or a detector)
    /// that start a tracker; with calibration errors the model's prediction can be 25 px off,
    /// more than the spacing of the markers.
    fn predicted_px(&self, arm: &ArmLoop<R>, q: &DVector<f64>) -> Result<Vec<ImagePoint>> {
        arm.markers_cam(q, &self.cam_from_base)?
            .iter()
            .map(|p| {
                self.camera.project(p).map(|pr| pr.pixel).ok_or_else(|| {
                    anyhow!(
                        "a marker of the {} arm is behind the camera",
                        arm.side.name()
                    )
                })
            })
            .collect()
    }

    /// Current joint positions of every arm.
    pub fn joint_positions(&self) -> Result<Vec<DVector<f64>>> {
        self.arms
            .iter()
            .map(|a| a.robot.joint_positions().map_err(Into::into))
            .collect()
    }

    /// The frame rendered at the taught poses (where s* comes from).
    pub fn taught_frame(&self) -> Result<Frame> {
        let qs: Vec<_> = self.arms.iter().map(|a| a.taught_q.clone()).collect();
        // Frame index u64::MAX: its own noise, distinct from every loop frame.
        self.render_at(&qs, u64::MAX / 2)
    }

    fn init_desired_features(&mut self) -> Result<()> {
        let frame = self.taught_frame()?;
        if let (Ok(dir), FrameImage::Rgb(img)) =
            (std::env::var("VSERVO_DEBUG_TAUGHT"), &frame.image)
        {
            let _ = img.save(dir);
        }
        for i in 0..self.arms.len() {
            let arm = &self.arms[i];
            let seeds = self.predicted_px(arm, &arm.taught_q)?;
            let depths: Vec<f64> = arm
                .markers_cam(&arm.taught_q, &self.model_cam_from_base)?
                .iter()
                .map(|p| p.z)
                .collect();
            let mut t = BlobTracker::new(self.scenario.blobs.clone())?;
            let found = t.init_from_seeds(&frame, &seeds)?;
            let mut desired = Vec::new();
            for (k, m) in found.iter().enumerate() {
                match m {
                    Tracked::Tracked(b) => desired.push(b.centroid),
                    Tracked::Lost { reason } => bail!("desired features: marker {}/{k} not found in the frame at the taught pose ({reason})", arm.side.name()),
                }
            }
            let arm = &mut self.arms[i];
            arm.desired_px = desired;
            arm.desired_depth_m = depths;
        }
        Ok(())
    }

    fn init_trackers(&mut self) -> Result<()> {
        let qs = self.joint_positions()?;
        let frame = self.render_at(&qs, 0)?;
        for (i, q) in qs.iter().enumerate() {
            let seeds = self.predicted_px(&self.arms[i], q)?;
            self.prepare_tracker(i, q)?;
            let arm = &mut self.arms[i];
            let found = arm.tracker.init_from_seeds(&frame, &seeds)?;
            arm.take_measurements(&found, "not found in the first frame");
        }
        Ok(())
    }

    /// Adds the scenario's `measurement_noise_px` to the current features (seeded by the trial
    /// seed and the step: the same trial gives the same noise).
    fn add_measurement_noise(&mut self) -> Result<()> {
        let sigma = self.scenario.measurement_noise_px;
        if sigma <= 0.0 {
            return Ok(());
        }
        let mut rng = measurement_noise_rng(self.seed, self.step_count as u64);
        let normal = rand_distr::Normal::new(0.0, sigma)
            .map_err(|e| anyhow!("measurement_noise_px = {sigma}: {e}"))?;
        for arm in &mut self.arms {
            for p in arm.current_px.iter_mut().flatten() {
                p.u_px += rng.sample(normal);
                p.v_px += rng.sample(normal);
            }
        }
        Ok(())
    }

    /// True when every arm is within the convergence threshold.
    pub fn all_below_threshold(&self) -> bool {
        self.on_final_waypoint()
            && self
                .arms
                .iter()
                .all(|a| a.max_error_px() < self.scenario.control.converged_px)
    }

    /// True when converged (below the threshold for `converged_steps` consecutive steps).
    pub fn converged(&self) -> bool {
        self.below_count >= self.scenario.control.converged_steps.max(1)
    }

    /// One control period: render the frame at the current joints, track, command, integrate.
    pub fn step(&mut self) -> Result<StepRecord> {
        let frame = self.next_frame()?;
        self.step_on_frame(frame.as_ref())
    }

    /// The frame the next [`step`](Self::step) processes: rendered at the current joints, `None`
    /// for step 0 (its features come from the tracker initialisation).
    pub fn next_frame(&self) -> Result<Option<Frame>> {
        if self.step_count == 0 {
            return Ok(None);
        }
        let qs = self.joint_positions()?;
        Ok(Some(self.render_at(&qs, self.step_count as u64)?))
    }

    /// One control period on a given frame (rendered by [`next_frame`](Self::next_frame) or
    /// replayed from a recording): track, command, integrate. `None` keeps the current features.
    pub fn step_on_frame(&mut self, frame: Option<&Frame>) -> Result<StepRecord> {
        let qs = self.joint_positions()?;
        let t_s = self.step_count as f64 * self.scenario.control.dt_s;
        if let Some(frame) = frame {
            let min_tracked = self.scenario.control.min_tracked_markers;
            for (i, q) in qs.iter().enumerate() {
                if self.arms[i].stopped.is_some() {
                    continue;
                }
                self.prepare_tracker(i, q)?;
                let arm = &mut self.arms[i];
                let found = arm.tracker.track(frame)?;
                arm.take_measurements_min(&found, &format!("lost at t = {t_s:.2} s"), min_tracked);
            }
            self.add_measurement_noise()?;
        }
        // Both arms advance together when both are close to their current waypoint.
        let advance_px = self.scenario.control.planning.advance_px;
        if !self.on_final_waypoint() {
            let worst = (0..self.arms.len())
                .map(|i| self.arms[i].max_visible_error_to_px(&self.target_px(i)))
                .fold(0.0, f64::max);
            if let Some(plan) = self.plan.as_mut() {
                if worst < advance_px {
                    self.progress_step = self.step_count;
                    plan.index += 1;
                    plan.switches.push(WaypointSwitch {
                        t_s,
                        to_index: plan.index,
                        max_error_px: worst,
                    });
                }
            }
        }
        let mut records = Vec::new();
        for (i, q) in qs.iter().enumerate() {
            let qdot = self.arm_command(i, q)?;
            let target = self.target_px(i);
            let arm = &mut self.arms[i];
            if qdot.iter().all(|v| *v == 0.0) {
                arm.robot.stop()?;
            } else {
                arm.robot.command_joint_velocities(&qdot)?;
            }
            arm.last_qdot = qdot.clone();
            let chain = arm.robot.chain();
            let margin = (0..chain.dof())
                .map(|j| (q[j] - chain.joints[j].lower_rad).min(chain.joints[j].upper_rad - q[j]))
                .fold(f64::INFINITY, f64::min);
            records.push(ArmStepRecord {
                s_px: arm
                    .current_px
                    .iter()
                    .flat_map(|p| p.map_or([f64::NAN; 2], |p| [p.u_px, p.v_px]))
                    .collect(),
                s_star_px: arm
                    .desired_px
                    .iter()
                    .flat_map(|p| [p.u_px, p.v_px])
                    .collect(),
                q_rad: q.iter().copied().collect(),
                qdot_rad_s: qdot.iter().copied().collect(),
                error_norm_px: arm.error_norm_px(),
                max_error_px: arm.max_error_px(),
                limit_margin_rad: margin,
                target_max_error_px: arm.max_error_to_px(&target),
                target_px: target.iter().flat_map(|p| [p.u_px, p.v_px]).collect(),
                border_margin_px: border_margin(&self.camera, &arm.current_px),
            });
        }
        self.check_stall(&qs)?;
        if self.all_below_threshold() {
            self.below_count += 1;
        } else {
            self.below_count = 0;
        }
        for arm in &mut self.arms {
            arm.robot.advance(self.scenario.control.dt_s)?;
        }
        self.step_count += 1;
        Ok(StepRecord {
            t_s,
            arms: records,
            waypoint: self.plan.as_ref().map(|p| p.index),
        })
    }

    /// The controller's prediction of arm `i`'s marker images at joints `q` (model camera and
    /// pose): per marker the pixel, the image area `π r² fx fy cos θ / (d² cos³ α)` (θ: plate
    /// normal to viewing ray, d: distance, α: ray to optical axis; a small disc's solid angle
    /// times the pixel density at that ray) and the axis ratio `cos θ` of its ellipse.
    pub fn expected_marker_images(
        &self,
        i: usize,
        q: &DVector<f64>,
    ) -> Result<Vec<(Option<ImagePoint>, f64, f64)>> {
        let arm = &self.arms[i];
        let cam_from_plate =
            self.model_cam_from_base * arm.robot.chain().forward(q)? * arm.tool_from_plate;
        let normal = cam_from_plate.rotation * Vector3::z();
        let r = self.scenario.markers.radius_m;
        let cam = &self.model_camera;
        Ok(arm
            .markers_plate_m
            .iter()
            .map(|m| {
                let p = cam_from_plate * m;
                let d = p.coords.norm();
                let ray = p.coords / d.max(1e-12);
                let cos_theta = normal.dot(&ray).abs();
                let cos_alpha = ray.z.max(1e-6);
                let area = std::f64::consts::PI * r * r * cam.fx_px * cam.fy_px * cos_theta
                    / (d * d * cos_alpha.powi(3));
                let px = cam.project(&p).map(|pr| pr.pixel);
                (px, area, cos_theta)
            })
            .collect())
    }

    /// Before tracking arm `i` at joints `q`: acceptance limits from the predicted marker images
    /// (`control.marker_acceptance`) and, for a hidden marker, its search anchor moved to its
    /// predicted pixel (model projection shifted by the mean offset of the tracked markers
    /// from their predictions, which absorbs most of the calibration error).
    fn prepare_tracker(&mut self, i: usize, q: &DVector<f64>) -> Result<()> {
        let acc = self.scenario.control.marker_acceptance;
        let hidden = self.arms[i].current_px.iter().any(|c| c.is_none());
        if acc.is_none() && !hidden {
            return Ok(());
        }
        let expected = self.expected_marker_images(i, q)?;
        if let Some(acc) = acc {
            let min_area = expected.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
            let min_ratio = expected.iter().map(|e| e.2).fold(f64::INFINITY, f64::min);
            let base = &self.scenario.blobs;
            let mut p = base.clone();
            p.min_area_px = (acc.min_area_fraction * min_area)
                .max(acc.min_area_floor_px)
                .min(base.max_area_px);
            p.min_circularity = (acc.min_circularity_fraction * min_ratio)
                .max(acc.min_circularity_floor)
                .clamp(0.0, 1.0);
            if p.min_area_px.is_finite() && p.min_circularity.is_finite() {
                self.arms[i].tracker.set_params(p)?;
            }
        }
        if hidden {
            let arm = &self.arms[i];
            let offsets: Vec<(f64, f64)> = arm
                .current_px
                .iter()
                .zip(&expected)
                .filter_map(|(c, e)| match (c, e.0) {
                    (Some(c), Some(x)) => Some((c.u_px - x.u_px, c.v_px - x.v_px)),
                    _ => None,
                })
                .collect();
            if !offsets.is_empty() {
                let k = offsets.len() as f64;
                let du = offsets.iter().map(|o| o.0).sum::<f64>() / k;
                let dv = offsets.iter().map(|o| o.1).sum::<f64>() / k;
                let lost: Vec<(usize, ImagePoint)> = arm
                    .current_px
                    .iter()
                    .zip(&expected)
                    .enumerate()
                    .filter_map(|(m, (c, e))| match (c, e.0) {
                        (None, Some(x)) => Some((m, ImagePoint::new(x.u_px + du, x.v_px + dv))),
                        _ => None,
                    })
                    .collect();
                let arm = &mut self.arms[i];
                for (m, at) in lost {
                    arm.tracker.reanchor_lost(m, at);
                }
            }
        }
        Ok(())
    }

    /// `control.stall_s`: when the plan has not advanced for that long and a joint of an arm is
    /// at its limit, every arm is stopped with a status naming the joint (the straight path to
    /// the taught pose leaves the joint limits there; the rest of the step budget would be spent
    /// pushing against the limit).
    fn check_stall(&mut self, qs: &[DVector<f64>]) -> Result<()> {
        let Some(stall_s) = self.scenario.control.stall_s else {
            return Ok(());
        };
        if self.on_final_waypoint() {
            return Ok(());
        }
        let since_s = (self.step_count - self.progress_step) as f64 * self.scenario.control.dt_s;
        if since_s < stall_s {
            return Ok(());
        }
        let mut at_limit = None;
        for (arm, q) in self.arms.iter().zip(qs) {
            let chain = arm.robot.chain();
            if let Some(j) = (0..chain.dof()).find(|&j| {
                (q[j] - chain.joints[j].lower_rad).min(chain.joints[j].upper_rad - q[j])
                    < STALL_LIMIT_MARGIN_RAD
            }) {
                at_limit = Some((arm.side, j));
                break;
            }
        }
        let Some((side, j)) = at_limit else {
            return Ok(());
        };
        let (index, n) = self
            .plan
            .as_ref()
            .map_or((0, 0), |p| (p.index, p.waypoints.len().saturating_sub(1)));
        let why = format!(
            "stalled at waypoint {index}/{n} for {since_s:.0} s: joint {j} of the {} arm at its \
             limit (the straight path to the taught pose leaves the joint limits)",
            side.name()
        );
        for arm in &mut self.arms {
            if arm.stopped.is_none() {
                arm.stopped = Some(if arm.side == side {
                    why.clone()
                } else {
                    format!("the {} arm stalled", side.name())
                });
            }
        }
        Ok(())
    }

    /// The joint-velocity command of arm `i` at joints `q`: Eq. 26 (left) / Eq. 28 (right) with
    /// the task Jacobian of Eq. 23; zero when the arm is stopped or converged.
    fn arm_command(&self, i: usize, q: &DVector<f64>) -> Result<DVector<f64>> {
        let arm = &self.arms[i];
        let n = arm.robot.dof();
        if arm.stopped.is_some() || self.converged() {
            return Ok(DVector::zeros(n));
        }
        // The tracked markers (all four, or the visible ones while one is hidden, see
        // `min_tracked_markers`).
        let visible: Vec<usize> = (0..arm.current_px.len())
            .filter(|&k| arm.current_px[k].is_some())
            .collect();
        let needed = self
            .scenario
            .control
            .min_tracked_markers
            .clamp(3, arm.current_px.len().max(3));
        if visible.len() < needed.min(arm.current_px.len()) {
            return Ok(DVector::zeros(n));
        }
        let current: Vec<ImagePoint> = visible.iter().filter_map(|&k| arm.current_px[k]).collect();
        let all_depths: Vec<f64> = match self.scenario.control.depth {
            DepthSource::Current => arm
                .markers_cam(q, &self.model_cam_from_base)?
                .iter()
                .map(|p| p.z)
                .collect(),
            DepthSource::Desired => arm.desired_depth_m.clone(),
        };
        let depths: Vec<f64> = visible.iter().map(|&k| all_depths[k]).collect();
        let all_targets = self.target_px(i);
        let target: Vec<ImagePoint> = visible.iter().map(|&k| all_targets[k]).collect();
        let chain = arm.robot.chain();
        let points: Vec<(ImagePoint, f64)> = current.iter().copied().zip(depths).collect();
        let js = eye_to_hand_point_jacobian(
            &self.model_camera,
            &self.model_cam_from_base,
            &chain.jacobian(q)?,
            &chain.forward(q)?,
            &points,
        )?;
        let e = DVector::from_iterator(
            2 * current.len(),
            current
                .iter()
                .zip(&target)
                .flat_map(|(c, d)| [c.u_px - d.u_px, c.v_px - d.v_px]),
        );
        let js = DMatrix::from(js);
        let qdot = if self.scenario.control.saturate_joint_limits {
            saturated_command(
                &js,
                &e,
                q,
                chain,
                &self.scenario.law,
                &arm.taught_q,
                self.scenario.control.dt_s,
            )?
        } else {
            vservo_control::law::ibvs_step_with_posture(
                &js,
                &e,
                q,
                chain,
                &self.scenario.law,
                Some(&arm.taught_q),
            )?
            .qdot_rad_s
        };
        if !qdot.iter().all(|v| v.is_finite()) {
            bail!("non-finite command for the {} arm", arm.side.name());
        }
        Ok(qdot)
    }
}

/// The IBVS command (Eq. 26 / 28 with the posture term) with joint-limit saturation: while the
/// command would carry a joint past its limit within one period `dt_s`, that joint is taken out
/// of the task (its column of `js` zeroed) and the command recomputed, so the remaining joints
/// carry the task; a saturated joint then moves only by its null-space terms (the joint-limit
/// gradient and the posture term, both pointing away from the limit), and never further into
/// the limit. Without joints at their limits this is the plain law.
pub fn saturated_command(
    js: &DMatrix<f64>,
    e: &DVector<f64>,
    q: &DVector<f64>,
    chain: &SerialChain,
    law: &vservo_control::IbvsOptions,
    posture: &DVector<f64>,
    dt_s: f64,
) -> Result<DVector<f64>> {
    let n = chain.dof();
    let mut saturated = vec![false; n];
    let mut j = js.clone();
    loop {
        let mut qdot =
            vservo_control::law::ibvs_step_with_posture(&j, e, q, chain, law, Some(posture))?
                .qdot_rad_s;
        let past = |k: usize, v: f64| {
            let next = q[k] + v * dt_s;
            (v > 0.0 && next > chain.joints[k].upper_rad)
                || (v < 0.0 && next < chain.joints[k].lower_rad)
        };
        for k in (0..n).filter(|&k| saturated[k]) {
            if past(k, qdot[k]) {
                qdot[k] = 0.0;
            }
        }
        match (0..n).find(|&k| !saturated[k] && past(k, qdot[k])) {
            Some(k) => {
                saturated[k] = true;
                j.column_mut(k).fill(0.0);
            }
            None => return Ok(qdot),
        }
    }
}

/// Smallest distance of the tracked centroids to the image border, pixels (infinite when none).
pub fn border_margin(camera: &Camera, points: &[Option<ImagePoint>]) -> f64 {
    let (w, h) = (camera.width_px as f64, camera.height_px as f64);
    points
        .iter()
        .flatten()
        .map(|p| {
            (p.u_px + 0.5)
                .min(p.v_px + 0.5)
                .min(w - 0.5 - p.u_px)
                .min(h - 0.5 - p.v_px)
        })
        .fold(f64::INFINITY, f64::min)
}
