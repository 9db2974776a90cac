//! Setting up a pre-alignment trial: taught poses by IK, plate mounts, the scene, start
//! configurations (random offsets, the paper's relative error, IK continuation), the visual path plan.

#[allow(unused_imports)]
use super::*;
use crate::runtime::sampling::random_unit_vector;
use crate::tasks::pre_align::scenario::{ArmSpec, PreAlignScenario, RelativeErrorSpec, Side};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_control::ik::{solve_ik, IkOptions};
use vservo_control::{look_at, rpy_isometry, sda5f, SerialChain, SimRobot, SteppedRobot};
use vservo_datasets::{marker_layout_m, marker_plate, Material, Primitive, Scene, Shape};
use vservo_vision::BlobTracker;

/// The plate mount: centre `plate_lift_toward_camera_m` from the tool origin towards the camera
/// centre, then shifted by `plate_shift_base_m` (base axes), and normal (+z) pointing at the
/// camera, all when the tool is at its taught pose.
pub(super) fn plate_mount(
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

/// The nominal chain of arm `i` of `scenario` (the model the controller is given).
pub fn arm_chain_of(scenario: &PreAlignScenario, i: usize) -> SerialChain {
    arm_chain(scenario.arms[i].side, scenario.torso_rad)
}

pub(super) fn arm_chain(side: Side, torso_rad: f64) -> SerialChain {
    match side {
        Side::Left => sda5f::left_arm(torso_rad),
        Side::Right => sda5f::right_arm(torso_rad),
    }
}

/// A joint closer than this to a limit counts as at the limit for `control.stall_s`, radians.
pub(super) const STALL_LIMIT_MARGIN_RAD: f64 = 0.01;

/// Sub-steps of [`ik_by_continuation`].
pub(super) const CONTINUATION_STEPS: usize = 20;
/// Null-space posture iterations before each continuation sub-step.
pub(super) const CONTINUATION_POSTURE_ITERATIONS: usize = 5;
/// Largest joint change of one continuation sub-step, radians: more is a jump to another IK
/// branch.
pub(super) const CONTINUATION_MAX_JUMP_RAD: f64 = 0.5;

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
pub(super) const START_BRANCH_STREAM: u64 = 0x57A2_7B2A_0000_0001;
/// Random IK seeds [`start_configuration`] tries.
pub(super) const START_BRANCH_SEEDS: usize = 8;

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
pub(super) const CALIBRATION_ERROR_STREAM: u64 = 0xCA1B_0000_0000_0001;
/// Seed offset of the kinematic-error draw of the world's chains (its own stream).
pub(super) const KINEMATIC_ERROR_STREAM: u64 = 0x4B1E_0000_0000_0001;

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
    let len_m = rng.gen_range(mm[0]..=mm[1]) / 1000.0;
    let t = random_unit_vector(rng) * len_m;
    let ang = rng.gen_range(deg[0]..=deg[1]).to_radians();
    let r = UnitQuaternion::from_scaled_axis(random_unit_vector(rng) * ang);
    (t, r)
}

/// The scene of a pre-alignment cell: background and light, the table, each arm's marker plate
/// and links (cylinders between its joint origins, lengths from each arm's chain at its taught
/// joints), and the held objects `held`. The world builds it from its own chains
/// and the true held objects; a controller's model of the cell from the nominal ones.
pub fn cell_scene(
    scenario: &PreAlignScenario,
    arms: &[(Side, &SerialChain, &DVector<f64>)],
    held: Vec<Primitive>,
) -> Result<Scene> {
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
    for (side, chain, taught_q) in arms {
        let name = side.name();
        scene.primitives.extend(marker_plate(
            &format!("{name}_plate"),
            &format!("{name}/"),
            scenario.markers.half_side_m,
            scenario.markers.radius_m,
            scenario.markers.rgb,
        ));
        // The links, drawn as grey cylinders between successive joint origins (link lengths
        // are constant: taken at the taught joints).
        let links = chain.link_poses(taught_q)?;
        for (k, pair) in links.windows(2).enumerate() {
            let len = (pair[1].translation.vector - pair[0].translation.vector).norm();
            scene.primitives.push(Primitive {
                name: format!("{name}_link{k}"),
                frame: format!("{name}_link{k}"),
                frame_from_primitive: Isometry3::identity(),
                shape: Shape::Cylinder {
                    radius_m: 0.035,
                    half_length_m: 0.5 * len.max(1e-3),
                },
                material: Material::Lambert {
                    rgb: [200, 200, 205],
                },
                is_marker: false,
            });
        }
    }
    scene.primitives.extend(held);
    scene.primitives.retain(
        |p| !matches!(p.shape, Shape::Cylinder { half_length_m, .. } if half_length_m <= 0.0),
    );
    Ok(scene)
}

impl PreAlignLoop<SimRobot> {
    /// Set up a trial: taught poses by IK, plate mounts, the scene, desired features from a
    /// frame rendered at the taught poses, random start poses (seeded) and tracker seeds.
    pub fn new(scenario: PreAlignScenario, seed: u64) -> Result<Self> {
        Self::new_with_held(scenario, seed, None)
    }

    /// [`PreAlignLoop::new`], the world's scene holding `world_held` (the held objects as they
    /// truly are: grasp and geometry errors, [`super::world_error`]) instead of the scenario's
    /// nominal `held_objects`, which the controller keeps.
    pub fn new_with_held(
        scenario: PreAlignScenario,
        seed: u64,
        world_held: Option<Vec<Primitive>>,
    ) -> Result<Self> {
        scenario.validate()?;
        let mut kin_rng = ChaCha8Rng::seed_from_u64(seed ^ KINEMATIC_ERROR_STREAM);
        let camera = scenario.camera.camera()?;
        let cam_from_base = scenario.camera.cam_from_base()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut arms = Vec::new();
        let mut ctl_arms = Vec::new();
        let mut robots = Vec::new();
        for spec in &scenario.arms {
            let chain = arm_chain(spec.side, scenario.torso_rad);
            let taught = spec.taught_base_from_tool();
            let taught_q = solve_ik(&chain, &taught, &spec.seed(), &IkOptions::default())
                .with_context(|| format!("taught pose of the {} arm", spec.side.name()))?;
            let tool_from_plate = plate_mount(spec, &taught, &cam_from_base)?;
            // The start configuration is set below, once every arm is known.
            let tracker = BlobTracker::new(scenario.blobs.clone())?;
            let markers_plate_m = marker_layout_m(scenario.markers.half_side_m);
            // The controller's models are the nominal ones; the world's chain has the drawn
            // joint zero offsets and link-length errors (`scenario.world_error`). The taught
            // joints are the encoder readings at the taught pose: the true taught tool pose is
            // where the world's chain puts them. No plate-mounting error is simulated.
            let world_chain = scenario.world_error.perturb_chain(&chain, &mut kin_rng);
            let true_taught = world_chain.forward(&taught_q)?;
            ctl_arms.push(ArmController {
                side: spec.side,
                chain: chain.clone(),
                taught_q: taught_q.clone(),
                tool_from_plate,
                markers_plate_m,
                desired_px: Vec::new(),
                desired_depth_m: Vec::new(),
                tracker,
                current_px: vec![None; 4],
                stopped: None,
                stop_cause: None,
                last_qdot: DVector::zeros(7),
            });
            robots.push(SimRobot::new(world_chain, taught_q.clone())?);
            arms.push(ArmTruth {
                side: spec.side,
                taught_q,
                taught_base_from_tool: true_taught,
                tool_from_plate,
                markers_plate_m,
            });
        }
        let held = world_held.unwrap_or_else(|| scenario.held_objects.clone());
        let parts: Vec<_> = arms
            .iter()
            .zip(&robots)
            .map(|(a, r)| (a.side, r.chain(), &a.taught_q))
            .collect();
        let scene = cell_scene(&scenario, &parts, held)?;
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
        let ctl = PreAlignController::new(
            scenario.clone(),
            model_camera,
            model_cam_from_base,
            ctl_arms,
            seed,
        );
        let mut world = PreAlignWorld {
            scenario,
            camera,
            cam_from_base,
            scene,
            arms,
            robots,
            seed,
        };
        let starts = match world.scenario.start.relative_error.clone() {
            None => world.random_offset_starts(&mut rng)?,
            Some(spec) => world.relative_error_starts(&spec, &mut rng)?,
        };
        for (robot, q0) in world.robots.iter_mut().zip(starts) {
            *robot = SimRobot::new(robot.chain().clone(), q0)?;
        }
        let mut lp = Self { world, ctl };
        lp.teach()?;
        lp.start_trackers()?;
        Ok(lp)
    }
}

impl<R: SteppedRobot> PreAlignLoop<R> {
    /// The same loop, before its first step, driving `robots` (one per arm, scenario order; e.g.
    /// drivers of real or fake controllers) instead of its robots: the trackers (and the plan)
    /// are initialised again at the new robots' joint positions.
    pub fn with_robots<S: SteppedRobot>(self, robots: Vec<S>) -> Result<PreAlignLoop<S>> {
        if robots.len() != self.world.robots.len() {
            bail!(
                "{} robots for {} arms",
                robots.len(),
                self.world.robots.len()
            );
        }
        if self.ctl.step_count != 0 {
            bail!("robots can only be swapped before the first step");
        }
        for ((old, new), arm) in self.world.robots.iter().zip(&robots).zip(&self.world.arms) {
            if new.dof() != old.dof() {
                bail!(
                    "the {} arm has {} joints, its robot {}",
                    arm.side.name(),
                    old.dof(),
                    new.dof()
                );
            }
        }
        let w = self.world;
        let world = PreAlignWorld {
            scenario: w.scenario,
            camera: w.camera,
            cam_from_base: w.cam_from_base,
            scene: w.scene,
            arms: w.arms,
            robots,
            seed: w.seed,
        };
        let mut ctl = self.ctl;
        ctl.restart();
        let mut lp = PreAlignLoop { world, ctl };
        lp.start_trackers()?;
        Ok(lp)
    }

    /// Teach the controller: the frame at the taught poses and the operator's seeds there.
    fn teach(&mut self) -> Result<()> {
        let frame = self.world.taught_frame()?;
        let (taught, _) = self.world.seeds()?;
        self.ctl.teach(&frame, &taught)
    }

    /// Start the controller's trackers on the first frame (frame 0 at the current joints) from
    /// the operator's seeds there.
    fn start_trackers(&mut self) -> Result<()> {
        let qs = self.world.joint_positions()?;
        let frame = self.world.render_at(&qs, 0)?;
        let (_, now) = self.world.seeds()?;
        self.ctl.init_trackers(&frame, &qs, &now)
    }
}

impl<R: SteppedRobot> PreAlignWorld<R> {
    /// Start configurations: a random offset of each taught tool pose, reached by IK from the
    /// taught joints.
    pub(super) fn random_offset_starts(&self, rng: &mut ChaCha8Rng) -> Result<Vec<DVector<f64>>> {
        let st = &self.scenario.start;
        let mut out = Vec::new();
        for (arm, robot) in self.arms.iter().zip(&self.robots) {
            let (dt, dr) = random_offset(rng, st.position_offset_mm, st.orientation_offset_deg);
            let taught = arm.taught_base_from_tool;
            let start = Isometry3::from_parts(
                Translation3::from(taught.translation.vector + dt),
                dr * taught.rotation,
            );
            let q0 = solve_ik(robot.chain(), &start, &arm.taught_q, &IkOptions::default())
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

    pub(super) fn side_index(&self, side: Side) -> Result<usize> {
        self.arms
            .iter()
            .position(|a| a.side == side)
            .ok_or_else(|| anyhow!("the scenario has no {} arm", side.name()))
    }

    /// True when every marker of `arm` at joints `q` projects inside the image with `margin_px`
    /// and its plate faces the camera (normal within 75 deg of the viewing ray).
    pub fn markers_visible(&self, i: usize, q: &DVector<f64>, margin_px: f64) -> Result<bool> {
        let cam_from_plate =
            self.cam_from_base * self.robots[i].chain().forward(q)? * self.arms[i].tool_from_plate;
        for p in self.markers_cam(i, q)? {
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
    pub(super) fn relative_error_starts(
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
        if spec.axes == crate::tasks::pre_align::scenario::ErrorAxes::Base {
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
                        self.robots[i].chain(),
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
                        Ok((q, _)) if self.markers_visible(i, &q, 10.0)? => qs[i] = q,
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
}
