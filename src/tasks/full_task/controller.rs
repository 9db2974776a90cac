//! The controller of step 2: what a real controller of the cell holds and computes. It is built
//! from the scenario's nominal values and the step-1 controller's models only (nominal objects
//! and grasps, nominal kinematic chains, the calibrated camera models it was given) and it sees
//! the world only through frames and joint readings: none of its fields and none of its
//! methods' arguments is a world type, so no code path here can read the true grasps, the true
//! object geometry, the true kinematics or the true cameras.

use super::align::{add_measurement_noise, features_from, row_median, values};
#[allow(unused_imports)]
use super::*;
use crate::tasks::pre_align::scenario::Side;
use crate::tasks::pre_align::{cell_frame_poses, cell_scene, PreAlignController};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, UnitQuaternion, Vector3};
use vservo_calib::Camera;
use vservo_control::multitask::{
    multitask_jacobian, multitask_step, ActiveMatrix, MobileCameraMount, MultiTaskCameras,
    MultiTaskFeatures, ObjectFeatureSet, SubTask,
};
use vservo_control::{hold_self_motion, tool_row_space_projector, SerialChain};
use vservo_control::{IkOptions, SELF_MOTION_PINV_TOLERANCE};
use vservo_datasets::{render, HeldObject, RenderOptions, Rendered, Scene};
use vservo_vision::{measure_object, Frame, FrameImage, Tracked};

/// The controller's model of the cell, for the renders of
/// [`AlignController::predicted_error_at_alignment`]: the scene as the drawings have it (the
/// nominal held objects in their nominal grasps, the nominal plates and links), posed by the
/// nominal chains, seen through the camera models.
pub struct NominalCell {
    scene: Scene,
    arms: Vec<(Side, SerialChain, Isometry3<f64>)>,
    render: RenderOptions,
    seed: u64,
}

impl NominalCell {
    /// The model of the cell of `pre` (its scenario's nominal held objects, its arms' nominal
    /// chains, taught joints and plates).
    pub fn new(pre: &PreAlignController) -> Result<Self> {
        let parts: Vec<_> = pre
            .arms
            .iter()
            .map(|a| (a.side, &a.chain, &a.taught_q))
            .collect();
        let scene = cell_scene(&pre.scenario, &parts, pre.scenario.held_objects.clone())?;
        Ok(Self {
            scene,
            arms: pre
                .arms
                .iter()
                .map(|a| (a.side, a.chain.clone(), a.tool_from_plate))
                .collect(),
            render: pre.scenario.render.clone(),
            seed: pre.seed,
        })
    }

    /// Render the model cell at joints `qs` through `camera` at `cam_from_base` (image noise of
    /// `frame_index`).
    pub fn render(
        &self,
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        qs: &[DVector<f64>],
        frame_index: u64,
    ) -> Result<Rendered> {
        let parts: Vec<_> = self.arms.iter().map(|(s, c, p)| (*s, c, *p)).collect();
        let poses = cell_frame_poses(&parts, qs)?;
        // The image noise of the model's renders: drawn as the world draws its frames' (the
        // prediction's frame indices are far from every loop frame's).
        let opts = RenderOptions {
            seed: self
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(frame_index),
            ..self.render.clone()
        };
        Ok(render(&self.scene, &poses, camera, cam_from_base, &opts)?)
    }
}

/// What one controller period returns.
pub struct AlignCommand {
    /// Joint velocities of every arm (scenario order), rad/s; zero when stopped or done.
    pub commands: Vec<DVector<f64>>,
    /// The scaled errors of the sub-tasks (NaN when the features were not measured).
    pub scaled_errors: [f64; 4],
    /// The 10-entry task error (NaN when not measured).
    pub error: Vec<f64>,
    /// The features shown in the record.
    pub features: [[f64; 5]; 4],
}

/// Step 2's controller (see the module doc).
pub struct AlignController {
    /// The scenario (nominal values).
    pub scenario: FullTaskScenario,
    /// The controller's model of the mobile camera.
    pub model_mobile_camera: Camera,
    /// The controller's model of the mount.
    pub model_mount: MobileCameraMount,
    /// The active matrix (Eq. 30-31).
    pub active: ActiveMatrix,
    /// Why the controller stopped, when it did.
    pub stopped: Option<String>,
    /// The step-2 error predicted at exact alignment (subtracted from the measured error when
    /// `correct_alignment_bias` is on), computed at the first step.
    pub error_at_alignment: Option<DVector<f64>>,
    /// The nominal plug and socket in their nominal tool poses.
    pub plug: HeldObject,
    /// See `plug`.
    pub socket: HeldObject,
    /// The model of the cell for the prediction renders.
    model: NominalCell,
    done_count: usize,
    recent_errors: std::collections::VecDeque<(DVector<f64>, DVector<f64>)>,
    error_history: std::collections::VecDeque<DVector<f64>>,
    pub(super) right: usize,
    pub(super) left: usize,
}

impl AlignController {
    /// The controller of `scenario`, given the step-1 controller's models and its models of the
    /// mobile camera and mount.
    pub fn new(
        pre: &PreAlignController,
        scenario: FullTaskScenario,
        model_mobile_camera: Camera,
        model_mount: MobileCameraMount,
    ) -> Result<Self> {
        let side = |s: Side| {
            pre.arms
                .iter()
                .position(|a| a.side == s)
                .with_context(|| format!("no {} arm", s.name()))
        };
        let (right, left) = (side(Side::Right)?, side(Side::Left)?);
        let (plug, socket) = scenario
            .pair
            .objects(scenario.plug_spin_rad, scenario.socket_spin_rad);
        Ok(Self {
            model: NominalCell::new(pre)?,
            scenario,
            model_mobile_camera,
            model_mount,
            active: ActiveMatrix::new(),
            stopped: None,
            error_at_alignment: None,
            plug,
            socket,
            done_count: 0,
            recent_errors: Default::default(),
            error_history: Default::default(),
            right,
            left,
        })
    }

    /// True when step 2 is done.
    pub fn done(&self) -> bool {
        self.done_count >= self.scenario.converged_steps.max(1)
    }

    /// `cam_from_base` of the mobile camera at joints `qs` as the controller believes it.
    pub fn model_mobile_cam_from_base(
        &self,
        pre: &PreAlignController,
        qs: &[DVector<f64>],
    ) -> Result<Isometry3<f64>> {
        Ok(self
            .model_mount
            .base_from_cam(&pre.arms[self.right].chain, &qs[self.right])?
            .inverse())
    }

    /// Depths (camera z, m) of the model points behind c, t, n of an object in a camera.
    fn depths(
        &self,
        base_from_tool: &Isometry3<f64>,
        cam_from_base: &Isometry3<f64>,
        obj: &HeldObject,
    ) -> [f64; 3] {
        let mid = Point3::from((obj.axis_start_m.coords + obj.terminal_m.coords) * 0.5);
        let z = |p: &Point3<f64>| (cam_from_base * base_from_tool * p).z;
        [z(&mid), z(&obj.terminal_m), z(&obj.tip_mark_m)]
    }

    /// Measure both objects in one camera and build (plug, shifted socket) features;
    /// `tools` = the model `base_from_tool` of the (right, left) arm.
    #[allow(clippy::too_many_arguments)]
    fn camera_features(
        &self,
        pre: &PreAlignController,
        tools: (&Isometry3<f64>, &Isometry3<f64>),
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
        let sigma = pre.scenario.measurement_noise_px;
        if sigma > 0.0 && add_noise {
            // Frame stamps differ per step; the camera name separates the two cameras.
            let index = frame.stamp_ns / 1000 + if which == "mobile" { 1 << 40 } else { 0 };
            let mut rng = crate::tasks::pre_align::measurement_noise_rng(pre.seed, index);
            add_measurement_noise(&mut mp, camera, sigma, &mut rng)?;
            add_measurement_noise(&mut ms, camera, sigma, &mut rng)?;
        }
        let zp = self.depths(tools.0, cam_from_base, &self.plug);
        let zs = self.depths(tools.1, cam_from_base, &self.socket);
        let (plug, plug_tip_lost) = features_from(&mp, zp, None, tip_may_be_lost)
            .with_context(|| format!("plug in the {which} camera"))?;
        // The tip marks sit TIP_MARK_FROM_END_M before each end face (and at each object's
        // radius), so at alignment the plug's mark and its foot on the axis are not where the
        // socket's are (plug-socket: 2 x 7 mm along the axis, towards the plug). The image of
        // that rigid offset comes from the object models, the robot model and the calibration
        // (the same knowledge the depths come from).
        let base_from_tool = tools.1;
        let (socket_mark, socket_foot, plug_mark, plug_foot) = self.marks_at_alignment();
        let model_px = |p: Point3<f64>| -> Result<[f64; 2]> {
            let q = camera
                .project(&(cam_from_base * base_from_tool * p))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            Ok([q.pixel.u_px, q.pixel.v_px])
        };
        let shift_of = |from: Point3<f64>, to: Point3<f64>| -> Result<[f64; 2]> {
            let (a, b) = (model_px(from)?, model_px(to)?);
            Ok([b[0] - a[0], b[1] - a[1]])
        };
        // The model's image of that offset is re-expressed in the measured image of the socket:
        // its components along and across the model's image of the socket axis are laid along
        // and across the measured centerline, scaled by the measured / model end diameter. An
        // error of the camera model (focal length, principal point, pose) then does not turn
        // or scale the offset: under the Monte-Carlo's ±3 % intrinsics it did, by up to
        // 0.5 px across the axis, i.e. about 1 deg about it.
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

    /// In the socket's (left) tool frame, for the nominal objects: the socket's tip mark and its
    /// foot on the socket's axis, and where the plug's tip mark and its foot on that axis are
    /// at exact alignment.
    pub fn marks_at_alignment(&self) -> (Point3<f64>, Point3<f64>, Point3<f64>, Point3<f64>) {
        let s = tool_from_object(&self.socket);
        let p = tool_from_object(&self.plug);
        // socket tool <- socket object <- (facing) plug object <- plug tool.
        let plug_mark = s * facing() * p.inverse() * self.plug.tip_mark_m;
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

    /// The step-2 features of a fixed-camera and a mobile-camera frame taken at joint readings
    /// `qs`, with the scenario's measurement noise added or not; with `tip_may_be_lost`, a lost
    /// tip mark is reported (mobile camera, fixed camera) instead of failing.
    pub fn features_with(
        &self,
        pre: &PreAlignController,
        qs: &[DVector<f64>],
        fixed: &Frame,
        mobile: &Frame,
        add_noise: bool,
        tip_may_be_lost: bool,
    ) -> Result<(MultiTaskFeatures, [bool; 2])> {
        let tool_r = pre.arms[self.right].chain.forward(&qs[self.right])?;
        let tool_l = pre.arms[self.left].chain.forward(&qs[self.left])?;
        let tools = (&tool_r, &tool_l);
        let mobile_pose = self.model_mobile_cam_from_base(pre, qs)?;
        let (pm, sm, lost_m) = self.camera_features(
            pre,
            tools,
            mobile,
            &self.model_mobile_camera,
            &mobile_pose,
            "mobile",
            add_noise,
            tip_may_be_lost,
        )?;
        let (pf, sf, lost_f) = self.camera_features(
            pre,
            tools,
            fixed,
            &pre.model_camera,
            &pre.model_cam_from_base,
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

    /// The step-2 error `e` (Eq. 29) the measurements are predicted to show at exact alignment.
    ///
    /// Zero for ideal features; in the images it is not: the terminal point of a lid or a cup
    /// is hidden, the silhouette bisector of a short wide body is not the image of its axis,
    /// and the tip marks are off the axes (what `marks_at_alignment` handles for
    /// n and t as points, but not for how the images of the bodies are measured). The
    /// prediction uses only what the controller knows: the nominal chain puts the right arm
    /// (inverse kinematics from its current reading) where the nominal plug is aligned with the
    /// nominal socket at the left arm's current reading, its self-motion settled where step 2's
    /// posture term is at rest; the controller's model of the cell ([`NominalCell`]) is
    /// rendered there through its camera models (model intrinsics, model head-camera pose,
    /// model mount of the mobile camera), and the renders are measured as in
    /// [`AlignController::step`] without the measurement noise. The per-row medians of the
    /// errors of [`ALIGNMENT_PREDICTION_FRAMES`] renders (different image noise) are taken (the
    /// median, as the loop's `error_median_frames`: a weakly seen feature has single-frame
    /// outliers). Grasp, geometry and kinematic errors of the world are not in it: they are what
    /// makes the prediction differ from what the true cell shows at alignment.
    ///
    /// This is not in the paper, whose desired features are the hole's features as measured:
    /// a choice of ours, stated in the issue note.
    pub fn predicted_error_at_alignment(
        &self,
        pre: &PreAlignController,
        qs: &[DVector<f64>],
    ) -> Result<DVector<f64>> {
        let run = || -> Result<DVector<f64>> {
            let mut at = qs.to_vec();
            at[self.right] = self.model_alignment_joints(pre, qs)?;
            let mobile_pose = self.model_mobile_cam_from_base(pre, &at)?;
            let mut errors = Vec::new();
            for k in 0..ALIGNMENT_PREDICTION_FRAMES {
                // Frame indices of their own (image noise), far from the loop's.
                let idx = (1u64 << 50) + 2 * k;
                let rf =
                    self.model
                        .render(&pre.model_camera, &pre.model_cam_from_base, &at, idx)?;
                let rm =
                    self.model
                        .render(&self.model_mobile_camera, &mobile_pose, &at, idx + 1)?;
                let ff = Frame::new(0, "head_left", FrameImage::Rgb(rf.image));
                let fm = Frame::new(
                    0,
                    self.scenario.mobile.id.clone(),
                    FrameImage::Rgb(rm.image),
                );
                errors.push(
                    self.features_with(pre, &at, &ff, &fm, false, false)?
                        .0
                        .error(),
                );
            }
            Ok(row_median(errors.iter()))
        };
        run().context("predicting the step-2 features at exact alignment")
    }

    /// The right arm's joints where, by the nominal models, the plug is exactly aligned with the
    /// socket (the left arm at `qs[left]`), its self-motion settled at step 2's posture rest.
    pub fn model_alignment_joints(
        &self,
        pre: &PreAlignController,
        qs: &[DVector<f64>],
    ) -> Result<DVector<f64>> {
        let (cr, cl) = (&pre.arms[self.right].chain, &pre.arms[self.left].chain);
        let socket = cl.forward(&qs[self.left])? * tool_from_object(&self.socket);
        let target = alignment_tool_pose(&socket, &self.plug);
        let q = vservo_control::solve_ik(cr, &target, &qs[self.right], &IkOptions::default())?;
        settle_at_posture(cr, q, &pre.arms[self.right].taught_q)
    }

    /// One step-2 control period on the frames of both cameras taken at joint readings `qs`:
    /// the error (bias corrected, median filtered), Eq. 40-41 for the right arm, the left arm
    /// still. A lost feature stops the arm (zero command, `stopped` says why).
    pub fn step(
        &mut self,
        pre: &mut PreAlignController,
        qs: &[DVector<f64>],
        ff: &Frame,
        fm: &Frame,
    ) -> Result<AlignCommand> {
        let q = qs[self.right].clone();
        let zero = DVector::zeros(q.len());
        let mut measured = Ok(());
        if self.scenario.correct_alignment_bias && self.error_at_alignment.is_none() {
            measured = self
                .predicted_error_at_alignment(pre, qs)
                .map(|e| self.error_at_alignment = Some(e));
        }
        // A tip mark may be out of sight while its co-point sub-task is not active yet (its
        // rows are zeroed then); once the sub-task is active, a lost mark stops the arm.
        let measured = measured
            .and_then(|()| self.features_with(pre, qs, ff, fm, true, true))
            .and_then(|(feats, lost)| {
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
            Ok((feats, tips_lost)) => self.law(pre, &q, feats, tips_lost)?,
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
            for task in SubTask::ORDER {
                ok &= th.scaled_error(task, &mean)? <= self.scenario.done_scaled_error;
            }
            ok
        };
        self.done_count = if finished { window } else { 0 };
        let command = if self.stopped.is_some() || self.done() {
            zero
        } else {
            qdot
        };
        pre.arms[self.right].last_qdot = command.clone();
        let mut commands = vec![DVector::zeros(0); qs.len()];
        commands[self.left] = DVector::zeros(qs[self.left].len());
        commands[self.right] = command;
        Ok(AlignCommand {
            commands,
            scaled_errors: scaled,
            error,
            features: feats,
        })
    }

    /// The law on measured features: bias correction, median, Eq. 40-41, self-motion posture.
    #[allow(clippy::type_complexity)]
    fn law(
        &mut self,
        pre: &PreAlignController,
        q: &DVector<f64>,
        feats: MultiTaskFeatures,
        tips_lost: [bool; 2],
    ) -> Result<(DVector<f64>, [f64; 4], Vec<f64>, [[f64; 5]; 4])> {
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
        let chain = &pre.arms[self.right].chain;
        let cameras = MultiTaskCameras {
            fixed: pre.model_camera.clone(),
            fixed_cam_from_base: pre.model_cam_from_base,
            mobile: self.model_mobile_camera.clone(),
            mobile_mount: self.model_mount,
        };
        let j = multitask_jacobian(
            chain,
            q,
            &cameras,
            &feats,
            self.scenario.multitask.mobile_desired,
        )?;
        // The sub-tasks act through the tool's motion only: J_Rs2 restricted to the row
        // space of the tool Jacobian (J_Rs2 J_tool⁺ J_tool). The self-motion, which
        // moves only the forearm camera and is weakly and (with a wrong mount) wrongly
        // observed by J_Rs2, is left to the posture term of `hold_self_motion`.
        let j = if self.scenario.self_motion_posture_gain > 0.0 {
            &j * tool_row_space_projector(chain, q, SELF_MOTION_PINV_TOLERANCE)?
        } else {
            j
        };
        let cmd = multitask_step(&j, &e, &mut self.active, q, chain, &self.scenario.multitask)?;
        let (pm, sm, pf, sf) = (
            &feats.plug_mobile,
            &feats.socket_mobile,
            &feats.plug_fixed,
            &feats.socket_fixed,
        );
        let mut shown = [values(pm), values(sm), values(pf), values(sf)];
        for (lost, objects) in [(tips_lost[0], 0..2), (tips_lost[1], 2..4)] {
            for o in objects.filter(|_| lost) {
                shown[o][2..].fill(f64::NAN);
            }
        }
        let taught = &pre.arms[self.right].taught_q;
        let qdot = hold_self_motion(
            chain,
            q,
            &cmd.qdot_rad_s,
            taught,
            self.scenario.self_motion_posture_gain,
            self.scenario.multitask.max_joint_speed_fraction,
        )?;
        Ok((qdot, cmd.scaled_errors, e.iter().copied().collect(), shown))
    }
}

/// Half a turn about x: the plug's object frame at alignment is the socket's turned by it (z
/// axes facing each other, tip marks on the same side).
pub fn facing() -> Isometry3<f64> {
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// The tool pose at which `plug` (in its tool frame) is exactly aligned with a socket whose
/// object frame is `base_from_socket`.
pub fn alignment_tool_pose(base_from_socket: &Isometry3<f64>, plug: &HeldObject) -> Isometry3<f64> {
    base_from_socket * facing() * tool_from_object(plug).inverse()
}

/// `q` moved along the self-motion of `chain` (the tool held where it is at `q`) to where the
/// posture term of step 2 ([`hold_self_motion`]) is at rest: `(I − J⁺J)(q_taught − q) = 0`.
/// That is where the step-2 loop ends, and the forearm's mobile camera sees the objects from
/// there. Null-space steps, each followed by inverse kinematics back onto the tool pose; stops
/// when the null-space posture error is below 1e-4 rad (or after 200 steps).
pub fn settle_at_posture(
    chain: &SerialChain,
    mut q: DVector<f64>,
    taught: &DVector<f64>,
) -> Result<DVector<f64>> {
    let target = chain.forward(&q)?;
    let n = q.len();
    for _ in 0..200 {
        let p = tool_row_space_projector(chain, &q, SELF_MOTION_PINV_TOLERANCE)?;
        let step = (DMatrix::identity(n, n) - p) * (taught - &q);
        if step.amax() < 1e-4 {
            break;
        }
        q = vservo_control::solve_ik(chain, &target, &(&q + step * 0.5), &IkOptions::default())?;
    }
    Ok(q)
}
