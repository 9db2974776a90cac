//! One method of a peg-in-hole trial (uncalibrated adaptive servoing or the IBVS baseline) through
//! the three phases.

#[allow(unused_imports)]
use super::*;
use crate::runtime::sampling::random_unit_vector;
use crate::runtime::summary::{RunStatus, StopCause};
use anyhow::{anyhow, Result};
use nalgebra::{
    DVector, Isometry3, Matrix3, Matrix3x4, Translation3, UnitQuaternion, Vector2, Vector3, Vector6,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use vservo_control::kinematics::SerialChain;
use vservo_control::uncalibrated::AlignmentPhase;
use vservo_control::uncalibrated::{
    longitudinal_error, projection_matrix, twist_to_joint_velocities, vanishing_error, width_error,
    AlignmentTargets, BodyFeature, RodImage, RodModel, ServoStatus, UncalibratedServo,
};
use vservo_control::uncalibrated::{rod_ibvs_twist, RodIbvsOptions, StopReason};
use vservo_control::{Robot, SimRobot};
use vservo_datasets::peg_in_hole::insertion_check;
use vservo_datasets::ROD_DIAMETER_M;
use vservo_vision::{Frame, RodFeatures, RodParams, RodTracker, Tracked};

pub(super) fn approach_pose(
    s: &PegInHoleScenario,
    world_from_om: &Isometry3<f64>,
) -> Isometry3<f64> {
    let retract = world_from_om * Isometry3::translation(0.0, 0.0, s.approach_retract_m);
    let rot = UnitQuaternion::from_scaled_axis(
        Vector3::from(s.approach_rotation_deg).map(f64::to_radians),
    );
    let tip = retract.translation.vector;
    Translation3::from(tip) * rot * Translation3::from(-tip) * retract
}

/// The coarse calibration of a trial and its description.
pub(super) struct Coarse {
    pub(super) m0: Matrix3x4<f64>,
    pub(super) intrinsics_error: [f64; 4],
    pub(super) position_error_mm: f64,
    pub(super) rotation_error_deg: f64,
}

pub(super) fn coarse(world: &PegInHoleWorld, rng: &mut ChaCha8Rng) -> Coarse {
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
        Translation3::from(random_unit_vector(rng) * dp),
        UnitQuaternion::from_scaled_axis(random_unit_vector(rng) * dr.to_radians()),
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

pub(super) fn to_v2(p: &vservo_calib::ImagePoint) -> Vector2<f64> {
    Vector2::new(p.u_px, p.v_px)
}

/// The rod image with the contour points ordered by side: point 0 is to the left of the image
/// direction from the contour midpoint towards the vanishing point (positive cross product).
pub(super) fn rod_image(f: &RodFeatures) -> RodImage {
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

/// The camera centre of a projection matrix `M = K [R | t]` in the frame `M` maps from: the
/// point with `M [c; 1] = 0`, `c = −P⁻¹ m₄`. `None` when `P` is singular.
pub(super) fn camera_centre(m: &Matrix3x4<f64>) -> Option<Vector3<f64>> {
    let p: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let c = p.try_inverse()? * -m.column(3);
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The chord of the end face whose ends are the contour points: perpendicular to the rod axis
/// (+z) and to the viewing ray from `cam_centre` to the tip at `base_from_om`, both in the base
/// frame; the end points `±e₂` in the rod frame, `|e₂|` the rod radius. The contour points
/// are the silhouette's, which turns with the ray as the rod moves: taking the chord at `O_m`
/// is a simplification (a fraction of a degree over phase 2).
pub(super) fn end_face_chord(
    base_from_om: &Isometry3<f64>,
    cam_centre: &Vector3<f64>,
    diameter_m: f64,
) -> Vector3<f64> {
    let ray_rod = base_from_om.inverse().rotation * (base_from_om.translation.vector - cam_centre);
    Vector3::z().cross(&ray_rod).normalize() * (0.5 * diameter_m)
}

/// The rod model in the TCP (= nominal rod) frame, from what the controller knows only: the
/// axis +z and the two end-face points on the chord ([`end_face_chord`]) seen from the coarse
/// camera's centre (of `m0`) at the taught `O_m`, with the nominal diameter, in the order of
/// [`rod_image`] (by the coarse projection at `O_m`).
pub(super) fn rod_model(known: &PegControllerModel) -> Result<RodModel> {
    let om = known.base_from_om_taught;
    let centre = camera_centre(&known.m0)
        .ok_or_else(|| anyhow!("coarse calibration: singular projection matrix"))?;
    let e2 = end_face_chord(&om, &centre, known.rod_diameter_m);
    let mut model = RodModel {
        axis_ee: Vector3::z(),
        points_ee: [e2, -e2],
    };
    let proj = |b: BodyFeature| {
        vservo_control::uncalibrated::project(&known.m0, &b.homogeneous(&om))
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

/// The true rod in the TCP frame, for the evaluation only (the Lyapunov function and the
/// parameter errors against the truth): the chord seen from the true camera centre at the true
/// `O_m`, shifted by the trial's tool error, in the order of the controller's `model` (the
/// point nearer to each model point).
pub(super) fn true_rod(
    world: &PegInHoleWorld,
    model: &RodModel,
    tcp_from_rod: &Isometry3<f64>,
) -> RodModel {
    let base_from_om = world.world_from_base(0.0).inverse() * world.world_from_om;
    let centre_world = world.cam_from_world.inverse().translation.vector;
    let centre = world.world_from_base(0.0).inverse() * nalgebra::Point3::from(centre_world);
    let e2 = end_face_chord(&base_from_om, &centre.coords, ROD_DIAMETER_M);
    let e2 = if e2.dot(&model.points_ee[0]) < 0.0 {
        -e2
    } else {
        e2
    };
    let d = tcp_from_rod.translation.vector;
    RodModel {
        axis_ee: tcp_from_rod.rotation * Vector3::z(),
        points_ee: [e2 + d, -e2 + d],
    }
}

pub(super) fn margin(chain: &SerialChain, q: &DVector<f64>) -> f64 {
    chain
        .joints
        .iter()
        .zip(q.iter())
        .map(|(j, &v)| (v - j.lower_rad).min(j.upper_rad - v))
        .fold(f64::INFINITY, f64::min)
}

pub(super) fn ptp_time(
    chain: &SerialChain,
    a: &DVector<f64>,
    b: &DVector<f64>,
    fraction: f64,
) -> f64 {
    chain
        .joints
        .iter()
        .zip(a.iter().zip(b.iter()))
        .map(|(j, (x, y))| (x - y).abs() / (fraction * j.max_velocity_rad_s))
        .fold(0.0, f64::max)
}

pub(super) fn pose_error(
    reference: &Isometry3<f64>,
    actual: &Isometry3<f64>,
) -> ([f64; 3], [f64; 3]) {
    let d = reference.inverse() * actual;
    let p = d.translation.vector * 1e3;
    let r = d.rotation.scaled_axis().map(f64::to_degrees);
    ([p.x, p.y, p.z], [r.x, r.y, r.z])
}

/// Everything the phase-2 controller is given, and all it is given: what a controller in a real
/// cell has. It holds no field of the world (no true camera, plate angle or tool), so the
/// controller cannot read them: the robot's kinematic model with the *nominal* tool (TCP at the
/// nominal rod tip), the coarse projection `m0` (in the nominal base), the taught transition
/// pose, the nominal rod diameter, the servo and IBVS settings, and the desired features
/// sampled at `O_m`.
#[derive(Debug, Clone)]
pub struct PegControllerModel {
    /// The KR210 with the nominal tool.
    pub chain: SerialChain,
    /// The coarse projection matrix (nominal base).
    pub m0: Matrix3x4<f64>,
    /// `O_m` as taught: the TCP pose at the transition frame with the plate at its nominal
    /// angle (nominal base).
    pub base_from_om_taught: Isometry3<f64>,
    /// The nominal rod diameter, metres.
    pub rod_diameter_m: f64,
    /// The uncalibrated servo's settings.
    pub servo: vservo_control::uncalibrated::UncalibratedConfig,
    /// The IBVS baseline's settings.
    pub ibvs: RodIbvsOptions,
    /// The desired features `y_vdes`, `y_pd1`, `y_pd2`.
    pub targets: AlignmentTargets,
}

impl PegControllerModel {
    /// The cell program's knowledge at set-up: the nominal robot model of the world (no
    /// kinematic error is simulated), the calibration it was given (`coarse`), `O_m` taught at
    /// the nominal plate angle, and the targets sampled at `O_m`.
    pub(super) fn given(
        world: &PegInHoleWorld,
        coarse: &Coarse,
        targets: &AlignmentTargets,
    ) -> Self {
        let s = &world.scenario;
        Self {
            chain: world.chain.clone(),
            m0: coarse.m0,
            base_from_om_taught: world.world_from_base(0.0).inverse() * world.world_from_om,
            rod_diameter_m: ROD_DIAMETER_M,
            servo: s.servo.clone(),
            ibvs: RodIbvsOptions {
                gain_per_s: s.ibvs_gain,
                max_linear_m_s: s.servo.max_linear_m_s,
                max_angular_rad_s: s.servo.max_angular_rad_s,
            },
            targets: *targets,
        }
    }
}

/// The controller of phase 2: its [`PegControllerModel`] and its own state (the uncalibrated
/// servo with its estimators, the rod tracker). It sees only the frame and the joint positions
/// of each period; the world (the rendered cell, the true projection and tool, the robot) stays
/// in [`run_method`].
pub(super) struct PegController {
    method: Method,
    known: PegControllerModel,
    features: [BodyFeature; 3],
    /// The uncalibrated servo (its estimates are read by the evaluation beside the loop).
    pub(super) servo: UncalibratedServo,
    tracker: RodTracker,
}

/// What the controller did with one frame.
pub(super) struct PegCommand {
    /// The commanded TCP twist (base frame).
    pub(super) twist: Vector6<f64>,
    /// The adaptive servo's phase (`None` for IBVS).
    pub(super) phase: Option<AlignmentPhase>,
    /// Phase name as recorded.
    pub(super) phase_name: String,
    pub(super) vanishing_error_px: f64,
    pub(super) collinearity_error_px: f64,
    pub(super) longitudinal_error_px: f64,
    /// The servo ended: aligned (`Ok`) or stopped (`Err`, the status).
    pub(super) stop: Option<std::result::Result<(), RunStatus>>,
    /// The phase switched at this frame.
    pub(super) switched: bool,
    /// The tracker's result.
    pub(super) tracked: Tracked<RodFeatures>,
    /// The rod image the law used.
    pub(super) measured: std::result::Result<RodImage, String>,
}

impl PegController {
    /// A controller for `method` with what it was given; its rod model from that alone
    /// ([`rod_model`]).
    pub(super) fn new(known: PegControllerModel, method: Method) -> Result<Self> {
        let model = rod_model(&known)?;
        Ok(Self {
            method,
            features: [
                BodyFeature::direction(model.axis_ee),
                BodyFeature::point(model.points_ee[0]),
                BodyFeature::point(model.points_ee[1]),
            ],
            servo: UncalibratedServo::new(known.servo.clone(), &known.m0, &model, known.targets)?,
            tracker: RodTracker::new(RodParams::default())?,
            known,
        })
    }

    /// The rod model the controller built (the nominal tool).
    pub(super) fn rod_model(&self) -> RodModel {
        RodModel {
            axis_ee: self.features[0].x_ee,
            points_ee: [self.features[1].x_ee, self.features[2].x_ee],
        }
    }

    /// Frame `k` at joints `q`: track the rod, then the method's command.
    pub(super) fn step(&mut self, k: usize, frame: &Frame, q: &DVector<f64>) -> Result<PegCommand> {
        let targets = &self.known.targets;
        let base_from_tcp = self.known.chain.forward(q)?;
        let tracked = if k == 0 {
            self.tracker.init_auto(frame)?
        } else {
            self.tracker.track(frame)?
        };
        let measured = match &tracked {
            Tracked::Tracked(f) => Ok(rod_image(f)),
            Tracked::Lost { reason } => Err(reason.to_string()),
        };
        let lost = |reason: String| {
            Some(Err(RunStatus::ServoStopped {
                cause: StopCause::FeatureLost,
                reason,
            }))
        };
        let ibvs = |stop, vp, coll, long, twist| PegCommand {
            twist,
            phase: None,
            phase_name: "ibvs".into(),
            vanishing_error_px: vp,
            collinearity_error_px: coll,
            longitudinal_error_px: long,
            stop,
            switched: false,
            tracked: tracked.clone(),
            measured: measured.clone(),
        };
        let cmd = match self.method {
            Method::Adaptive => {
                let step = self
                    .servo
                    .step(&base_from_tcp, measured.as_ref().map_err(|e| e.clone()));
                let stop = match &step.status {
                    ServoStatus::Running => None,
                    ServoStatus::Aligned => Some(Ok(())),
                    ServoStatus::Stopped(r) => Some(Err(RunStatus::ServoStopped {
                        cause: match r {
                            StopReason::TrackingLost(_)
                            | StopReason::VanishingPointLost { .. }
                            | StopReason::FeatureOutsideImage { .. } => StopCause::FeatureLost,
                            _ => StopCause::LawFailed,
                        },
                        reason: r.to_string(),
                    })),
                };
                PegCommand {
                    twist: step.twist,
                    phase: Some(step.phase),
                    phase_name: step.phase.name().to_string(),
                    vanishing_error_px: step.vanishing_error_px.unwrap_or(f64::NAN),
                    collinearity_error_px: step.collinearity_error_px,
                    longitudinal_error_px: step.longitudinal_error_px,
                    stop,
                    switched: step.switched,
                    tracked: tracked.clone(),
                    measured: measured.clone(),
                }
            }
            Method::Ibvs => match &measured {
                Err(e) => ibvs(
                    lost(format!("tracking lost: {e}")),
                    f64::NAN,
                    f64::NAN,
                    f64::NAN,
                    Vector6::zeros(),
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
                    if long < self.known.servo.threshold_longitudinal_px {
                        ibvs(Some(Ok(())), vp_err, coll, long, Vector6::zeros())
                    } else if vp.is_some() {
                        match rod_ibvs_twist(
                            &self.known.m0,
                            &self.features,
                            &base_from_tcp,
                            img,
                            targets,
                            &self.known.ibvs,
                        ) {
                            Ok(tw) => ibvs(None, vp_err, coll, long, tw),
                            Err(e) => ibvs(
                                Some(Err(RunStatus::ServoStopped {
                                    cause: StopCause::LawFailed,
                                    reason: e.to_string(),
                                })),
                                vp_err,
                                coll,
                                long,
                                Vector6::zeros(),
                            ),
                        }
                    } else {
                        ibvs(
                            lost("vanishing point lost".into()),
                            vp_err,
                            coll,
                            long,
                            Vector6::zeros(),
                        )
                    }
                }
            },
        };
        Ok(cmd)
    }

    /// The joint velocities of a twist at `q` (the controller's kinematic model).
    pub(super) fn joint_velocities(
        &self,
        q: &DVector<f64>,
        twist: &Vector6<f64>,
    ) -> Result<DVector<f64>> {
        Ok(twist_to_joint_velocities(
            &self.known.chain,
            q,
            twist,
            1e-3,
        )?)
    }

    /// After the period: the adaptive estimators learn from the executed twist.
    pub(super) fn update(&mut self, executed: &Vector6<f64>, dt_s: f64) -> Result<()> {
        if self.method == Method::Adaptive {
            self.servo.update(executed, dt_s)?;
        }
        Ok(())
    }
}

/// Phase 2 with one method, then phase 3. `q0`: joints after phase 1. The world (the rendered
/// cell at plate angle `phi` with the true rod `tcp_from_rod` off the nominal tool, the true
/// projection, the simulated robot) renders each frame and executes each command; the
/// [`PegController`], built from `known` only, sees frames and joint positions; the evaluation
/// beside the loop (tip errors, the Lyapunov function and parameter errors against the true
/// projection and tool) reads both.
#[allow(clippy::too_many_arguments)]
pub(super) fn run_method(
    world: &PegInHoleWorld,
    method: Method,
    phi: f64,
    tcp_from_rod: &Isometry3<f64>,
    known: &PegControllerModel,
    q0: &DVector<f64>,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
    mut recorder: Option<&mut crate::tasks::peg_in_hole::record::PegRecorder>,
) -> Result<MethodOutcome> {
    let s = &world.scenario;
    let targets = &known.targets;
    // The world: the robot (its kinematics are the nominal ones: no kinematic error is
    // simulated), the true rod on it, the plate at `phi`, the true projection (evaluation).
    let chain = &world.chain;
    let m_true = world.m_true(phi);
    let world_from_base = world.world_from_base(phi);
    let mut robot = SimRobot::new(chain.clone(), q0.clone())?;
    // The controller: only what it was given.
    let mut ctl = PegController::new(known.clone(), method)?;
    // Evaluation only: the true rod in the TCP frame.
    let rod_true = true_rod(world, &ctl.rod_model(), tcp_from_rod);
    let mut records = Vec::new();
    let mut switches = Vec::new();
    let mut status = RunStatus::BudgetExhausted { steps: None };
    let mut converged = false;
    let mut min_margin = margin(chain, q0);
    let mut last_long = f64::NAN;
    let mut t = 0.0;
    let method_seed = seed.wrapping_add(if method == Method::Ibvs { 7_777 } else { 0 });
    for k in 0..s.max_servo_steps {
        if let Some(p) = progress {
            p.inc(1);
        }
        // World: joints and the frame at them.
        let q = robot.joint_positions()?;
        min_margin = min_margin.min(margin(chain, &q));
        let base_from_tcp = chain.forward(&q)?;
        let world_from_rod = world_from_base * base_from_tcp * tcp_from_rod;
        let frame = world.render_frame(&world_from_rod, k as u64, method_seed)?;
        // Controller: the command of this frame.
        let cmd = ctl.step(k, &frame, &q)?;
        if cmd.switched {
            switches.push((cmd.phase_name.clone(), t));
        }
        // Evaluation beside the loop.
        let tip_err = world_from_rod.translation.vector - world.world_from_om.translation.vector;
        let ray_om = (world.world_from_om.translation.vector
            - world.cam_from_world.inverse().translation.vector)
            .normalize();
        let v = match (&cmd.measured, cmd.phase) {
            (Ok(img), Some(phase)) if cmd.stop.is_none() => ctl
                .servo
                .lyapunov_true(phase, &m_true, &rod_true, &base_from_tcp, img)
                .unwrap_or(f64::NAN),
            _ => f64::NAN,
        };
        last_long = cmd.longitudinal_error_px;
        let param_err = std::array::from_fn(|i| {
            let x_true = match i {
                0 => rod_true.axis_ee,
                _ => rod_true.points_ee[i - 1],
            };
            ctl.servo.estimators()[i]
                .relative_parameter_error_true(&m_true, &x_true)
                .unwrap_or(f64::NAN)
        });
        let twist = cmd.twist;
        records.push(StepRecord {
            t_s: t,
            phase: cmd.phase_name.clone(),
            vanishing_error_px: cmd.vanishing_error_px,
            translation_error_px: cmd.collinearity_error_px,
            longitudinal_error_px: cmd.longitudinal_error_px,
            width_error_px: cmd
                .measured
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
        let stop = cmd.stop;
        if let (Some(r), Some(last)) = (recorder.as_mut(), records.last()) {
            // The joint velocities this frame's twist is commanded as (zero on the last frame).
            let qd: Vec<f64> = match stop {
                Some(_) => vec![0.0; q.len()],
                None => ctl
                    .joint_velocities(&q, &twist)
                    .map(|v| v.iter().copied().collect())
                    .unwrap_or_else(|_| vec![0.0; q.len()]),
            };
            r.record_step(k, &frame, &cmd.tracked, last, &qd)?;
        }
        if let Some(r) = stop {
            match r {
                Ok(()) => {
                    converged = true;
                    status = RunStatus::Ok;
                }
                Err(e) => status = e,
            }
            break;
        }
        let qd = match ctl.joint_velocities(&q, &twist) {
            Ok(v) => v,
            Err(e) => {
                robot.stop()?;
                status = RunStatus::ServoStopped {
                    cause: StopCause::LawFailed,
                    reason: format!("twist to joints: {e}"),
                };
                break;
            }
        };
        // World: execute; the controller learns from what was executed.
        robot.command_joint_velocities(&qd)?;
        let executed = chain.jacobian(&q)? * robot.last_command();
        let executed = Vector6::from_column_slice(executed.as_slice());
        robot.advance(s.dt_s)?;
        ctl.update(&executed, s.dt_s)?;
        t += s.dt_s;
    }
    robot.stop()?;
    let q_end = robot.joint_positions()?;
    let world_from_rod_end = world_from_base * chain.forward(&q_end)? * tcp_from_rod;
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
        // Phase 3: the known O_m → probe transform applied to where the robot is now (the
        // cell program's PTP moves, on the nominal tool: the true rod follows `tcp_from_rod` off it).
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
        let world_from_rod_ins = world_from_base * chain.forward(&q_ins)? * tcp_from_rod;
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
