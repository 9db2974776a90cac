//! Step 2 of the full task: multi-task IBVS on the object features of the fixed and the mobile
//! camera (Eq. 29-40 of dual-arm-multicamera-ibvs).

#[allow(unused_imports)]
use super::*;
use crate::tasks::pre_align::scenario::Side;
use crate::tasks::pre_align::PreAlignLoop;
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{DVector, Isometry3, Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_control::multitask::{
    multitask_jacobian, multitask_step, ActiveMatrix, MobileCameraMount, MultiTaskCameras,
    MultiTaskFeatures, ObjectFeatureSet,
};
use vservo_control::{hold_self_motion, tool_row_space_projector, SELF_MOTION_PINV_TOLERANCE};
use vservo_control::{look_at, Robot};
use vservo_datasets::HeldObject;
use vservo_vision::{measure_object, Frame, FrameImage, ObjectMeasurement, Tracked};

/// A measured object turned into control features: c and t are the feet of the region centroid
/// and of the tip mark n on the measured centerline; `shift` = (Δt, Δn) moves t (kept on the line)
/// and n by image vectors (the socket's features moved to where the plug's must be at alignment).
/// The (ρ, θ, k, n) features of one measured object. With `tip_may_be_lost`, a lost tip mark
/// gives stand-in points and `true` (its k and n are meaningless) instead of an error.
pub(super) fn features_from(
    m: &ObjectMeasurement,
    z: [f64; 3],
    shift: Option<([f64; 2], [f64; 2])>,
    tip_may_be_lost: bool,
) -> Result<(ObjectFeatureSet, bool)> {
    let line = &m.centerline;
    let foot = |p: ImagePoint| -> ImagePoint {
        let d = line.signed_distance_px(&p);
        let (s, c) = line.theta_rad.sin_cos();
        ImagePoint::new(p.u_px - d * c, p.v_px - d * s)
    };
    let c = foot(m.centroid);
    let n = match &m.tip {
        Tracked::Tracked(n) => *n,
        Tracked::Lost { reason } => {
            if !tip_may_be_lost {
                bail!("tip mark lost ({reason})");
            }
            // No tip: t and n stand in on the centerline, 20 px from c (rows k and n of this
            // object are then not used: the caller zeroes them and keeps them inactive).
            let (s, co) = line.theta_rad.sin_cos();
            let t = ImagePoint::new(c.u_px - 20.0 * s, c.v_px + 20.0 * co);
            return Ok((
                ObjectFeatureSet::from_points(c, t, t, z[0], z[1], z[2])?,
                true,
            ));
        }
    };
    let (t, n) = match shift {
        None => (foot(n), n),
        Some((dt, dn)) => {
            let t0 = foot(n);
            (
                foot(ImagePoint::new(t0.u_px + dt[0], t0.v_px + dt[1])),
                ImagePoint::new(n.u_px + dn[0], n.v_px + dn[1]),
            )
        }
    };
    Ok((
        ObjectFeatureSet::from_points(c, t, n, z[0], z[1], z[2])?,
        false,
    ))
}

/// Gaussian noise of standard deviation `sigma_px` on the image points an object measurement is
/// made of: the region centroid and the tip mark get N(0, σ²) per coordinate; the centerline
/// moves as the line through its two end points (±length/2 from the centroid) each moved by
/// N(0, σ²) across it, i.e. ρ by N(0, σ²/2) and θ by N(0, 2σ²/L²).
pub(super) fn add_measurement_noise(
    m: &mut ObjectMeasurement,
    camera: &Camera,
    sigma_px: f64,
    rng: &mut ChaCha8Rng,
) -> Result<()> {
    use rand::Rng;
    let normal =
        rand_distr::Normal::new(0.0, sigma_px).map_err(|e| anyhow!("noise {sigma_px} px: {e}"))?;
    m.centroid.u_px += rng.sample(normal);
    m.centroid.v_px += rng.sample(normal);
    if let Tracked::Tracked(n) = &mut m.tip {
        n.u_px += rng.sample(normal);
        n.v_px += rng.sample(normal);
    }
    let half = (0.5 * m.length_px).max(1.0);
    let (e1, e2) = (rng.sample(normal), rng.sample(normal));
    let line = &m.centerline;
    // Rotate about the foot of the centroid by (e2 - e1) / L, then move across by (e1 + e2) / 2.
    let d_theta = (e2 - e1) / (2.0 * half);
    let foot_d = line.signed_distance_px(&m.centroid);
    let (s, c) = line.theta_rad.sin_cos();
    let foot = [m.centroid.u_px - foot_d * c, m.centroid.v_px - foot_d * s];
    let theta = line.theta_rad + d_theta;
    let rho = foot[0] * theta.cos() + foot[1] * theta.sin() + 0.5 * (e1 + e2);
    m.centerline = ImageLine::from_polar_px(
        rho,
        theta,
        camera.fx_px,
        camera.fy_px,
        camera.cx_px,
        camera.cy_px,
    );
    Ok(())
}

/// Per-row median of equally long vectors (the mean of the two middle values for an even
/// count); empty input gives an empty vector.
pub(super) fn row_median<'a>(vs: impl Iterator<Item = &'a DVector<f64>> + Clone) -> DVector<f64> {
    let rows = vs.clone().next().map_or(0, |v| v.len());
    DVector::from_fn(rows, |i, _| {
        crate::runtime::stats::median(vs.clone().map(|v| v[i]).collect())
    })
}

pub(super) fn values(f: &ObjectFeatureSet) -> [f64; 5] {
    [f.rho_px, f.theta_rad, f.k_px, f.n.u_px, f.n.v_px]
}

impl AlignLoop {
    /// Set up step 2 on the world left by step 1.
    pub fn new(pre: PreAlignLoop, scenario: FullTaskScenario) -> Result<Self> {
        let right = pre
            .world
            .arms
            .iter()
            .position(|a| a.side == Side::Right)
            .context("no right arm")?;
        let left = pre
            .world
            .arms
            .iter()
            .position(|a| a.side == Side::Left)
            .context("no left arm")?;
        let ms = &scenario.mobile;
        let mobile_camera = Camera::from_hfov(ms.hfov_deg, ms.width_px, ms.height_px)?;
        // Mount: at the taught pose the camera sits at `eye_from_tool_base_m` from the tool and
        // looks at the midpoint of the two terminal points.
        let (plug, socket) = scenario
            .pair
            .objects(scenario.plug_spin_rad, scenario.socket_spin_rad);
        // The mobile camera's mount: world set-up, from the true taught poses.
        let r = &pre.world.arms[right];
        let l = &pre.world.arms[left];
        let tool_r = r.taught_base_from_tool;
        let plug_t = tool_r * plug.terminal_m;
        let sock_t = l.taught_base_from_tool * socket.terminal_m;
        let eye = Point3::from(tool_r.translation.vector + Vector3::from(ms.eye_from_tool_base_m));
        let target = Point3::from((plug_t.coords + sock_t.coords) * 0.5);
        let cam_from_base = look_at(eye, target, Vector3::z())?;
        let links = pre.world.robots[right].chain().link_poses(&r.taught_q)?;
        let base_from_link = links
            .get(ms.link_index)
            .copied()
            .ok_or_else(|| anyhow!("mobile camera link_index {} out of range", ms.link_index))?;
        let mount = MobileCameraMount {
            link_index: ms.link_index,
            link_from_cam: base_from_link.inverse() * cam_from_base.inverse(),
        };
        let start_s = pre.ctl.step_count as f64 * pre.ctl.scenario.control.dt_s;
        let (model_mobile_camera, model_mount) = match &pre.ctl.scenario.calibration_error {
            Some(c) => {
                let mut rng = ChaCha8Rng::seed_from_u64(pre.ctl.seed ^ MOBILE_CALIBRATION_STREAM);
                let cam = c.perturb_camera(&mobile_camera, &mut rng);
                // The mount error is drawn in the link frame.
                let cam_from_link = c.perturb_pose(&mount.link_from_cam.inverse(), &mut rng);
                (
                    cam,
                    MobileCameraMount {
                        link_index: mount.link_index,
                        link_from_cam: cam_from_link.inverse(),
                    },
                )
            }
            None => (mobile_camera.clone(), mount),
        };
        Ok(Self {
            pre,
            scenario,
            mobile_camera,
            mount,
            model_mobile_camera,
            model_mount,
            active: ActiveMatrix::new(),
            steps: 0,
            start_s,
            stopped: None,
            last_frames: None,
            done_count: 0,
            recent_errors: std::collections::VecDeque::new(),
            error_at_alignment: None,
            error_history: std::collections::VecDeque::new(),
            plug,
            socket,
            right,
            left,
        })
    }

    /// `cam_from_base` of the mobile camera at the current joints (the true mount).
    pub fn mobile_cam_from_base(&self) -> Result<Isometry3<f64>> {
        let robot = &self.pre.world.robots[self.right];
        Ok(self
            .mount
            .base_from_cam(robot.chain(), &robot.joint_positions()?)?
            .inverse())
    }

    /// `cam_from_base` of the mobile camera at the current joints as the controller believes it
    /// (the model mount).
    pub fn model_mobile_cam_from_base(&self) -> Result<Isometry3<f64>> {
        let q = self.pre.world.robots[self.right].joint_positions()?;
        Ok(self
            .model_mount
            .base_from_cam(&self.pre.ctl.arms[self.right].chain, &q)?
            .inverse())
    }

    /// `base_from_tool` of arm `i` as the controller computes it: its kinematic model at the
    /// measured joints.
    pub(super) fn model_base_from_tool(&self, i: usize) -> Result<Isometry3<f64>> {
        let q = self.pre.world.robots[i].joint_positions()?;
        Ok(self.pre.ctl.arms[i].chain.forward(&q)?)
    }

    /// Plug and socket poses (terminal-point frames) in the base frame (truth: evaluation).
    pub fn object_poses(&self) -> Result<(Isometry3<f64>, Isometry3<f64>)> {
        // Object frames: at the terminal point, z along the axis, x towards the tip mark.
        Ok((
            self.pre.world.base_from_tool(self.right)? * tool_from_object(&self.plug),
            self.pre.world.base_from_tool(self.left)? * tool_from_object(&self.socket),
        ))
    }

    /// Relative pose error of the plug to the socket: terminal points (mm, base axes, plug −
    /// socket) and the rotation taking the socket's frame turned half a turn about its x axis (so
    /// that its z faces the plug, marks on the same side) to the plug's (deg, base axes).
    pub fn relative_error(&self) -> Result<([f64; 3], [f64; 3])> {
        let (p, s) = self.object_poses()?;
        let dp = (p.translation.vector - s.translation.vector) * 1000.0;
        let facing =
            s.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let dr = (p.rotation * facing.inverse())
            .scaled_axis()
            .map(f64::to_degrees);
        Ok(([dp.x, dp.y, dp.z], [dr.x, dr.y, dr.z]))
    }

    /// Depths (camera z, m) of the model points behind c, t, n of an object in a camera.
    pub(super) fn depths(
        &self,
        cam_from_base: &Isometry3<f64>,
        arm: usize,
        obj: &HeldObject,
    ) -> Result<[f64; 3]> {
        let tool = self.model_base_from_tool(arm)?;
        let mid = Point3::from((obj.axis_start_m.coords + obj.terminal_m.coords) * 0.5);
        let z = |p: &Point3<f64>| (cam_from_base * tool * p).z;
        Ok([z(&mid), z(&obj.terminal_m), z(&obj.tip_mark_m)])
    }

    /// Measure both objects in one camera and build (plug, shifted socket) features.
    pub(super) fn camera_features(
        &self,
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
        let sigma = self.pre.ctl.scenario.measurement_noise_px;
        if sigma > 0.0 && add_noise {
            // Frame stamps differ per step; the camera name separates the two cameras.
            let index = frame.stamp_ns / 1000 + if which == "mobile" { 1 << 40 } else { 0 };
            let mut rng = crate::tasks::pre_align::measurement_noise_rng(self.pre.ctl.seed, index);
            add_measurement_noise(&mut mp, camera, sigma, &mut rng)?;
            add_measurement_noise(&mut ms, camera, sigma, &mut rng)?;
        }
        let zp = self.depths(cam_from_base, self.right, &self.plug)?;
        let zs = self.depths(cam_from_base, self.left, &self.socket)?;
        let (plug, plug_tip_lost) = features_from(&mp, zp, None, tip_may_be_lost)
            .with_context(|| format!("plug in the {which} camera"))?;
        // The tip marks sit TIP_MARK_FROM_END_M before each end face (and at each object's
        // radius), so at alignment the plug's mark and its foot on the axis are not where the
        // socket's are (plug-socket: 2 x 7 mm along the axis, towards the plug). The image of
        // that rigid offset comes from the object models, the robot model and the calibration
        // (the same knowledge the depths come from).
        let base_from_tool = self.model_base_from_tool(self.left)?;
        let (socket_mark, socket_foot, plug_mark, plug_foot) = self.marks_at_alignment();
        let shift_of = |from: Point3<f64>, to: Point3<f64>| -> Result<[f64; 2]> {
            let a = camera
                .project(&(cam_from_base * base_from_tool * from))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            let b = camera
                .project(&(cam_from_base * base_from_tool * to))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            Ok([b.pixel.u_px - a.pixel.u_px, b.pixel.v_px - a.pixel.v_px])
        };
        // The model's image of that offset is re-expressed in the measured image of the socket:
        // its components along and across the model's image of the socket axis are laid along
        // and across the measured centerline, scaled by the measured / model end diameter. An
        // error of the camera model (focal length, principal point, pose) then does not turn
        // or scale the offset: under the Monte-Carlo's ±3 % intrinsics it did, by up to
        // 0.5 px across the axis, i.e. about 1 deg about it.
        let model_px = |p: Point3<f64>| -> Result<[f64; 2]> {
            let q = camera
                .project(&(cam_from_base * base_from_tool * p))
                .ok_or_else(|| anyhow!("socket behind the {which} camera"))?;
            Ok([q.pixel.u_px, q.pixel.v_px])
        };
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

    /// In the socket's (left) tool frame: the socket's tip mark and its foot on the socket's
    /// axis, and where the plug's tip mark and its foot on that axis are at exact alignment.
    pub(super) fn marks_at_alignment(
        &self,
    ) -> (Point3<f64>, Point3<f64>, Point3<f64>, Point3<f64>) {
        let s = tool_from_object(&self.socket);
        let p = tool_from_object(&self.plug);
        let facing = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        // socket tool <- socket object <- (facing) plug object <- plug tool.
        let plug_mark = s * facing * p.inverse() * self.plug.tip_mark_m;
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

    /// The step-2 features of a fixed-camera and a mobile-camera frame (both objects measured in
    /// both).
    pub fn features_of(&self, fixed: &Frame, mobile: &Frame) -> Result<MultiTaskFeatures> {
        Ok(self.features_with(fixed, mobile, true, false)?.0)
    }

    /// [`AlignLoop::features_of`], with the scenario's measurement noise added or not; with
    /// `tip_may_be_lost`, a lost tip mark is reported (mobile camera, fixed camera) instead of
    /// failing.
    pub(super) fn features_with(
        &self,
        fixed: &Frame,
        mobile: &Frame,
        add_noise: bool,
        tip_may_be_lost: bool,
    ) -> Result<(MultiTaskFeatures, [bool; 2])> {
        let mobile_pose = self.model_mobile_cam_from_base()?;
        let (pm, sm, lost_m) = self.camera_features(
            mobile,
            &self.model_mobile_camera,
            &mobile_pose,
            "mobile",
            add_noise,
            tip_may_be_lost,
        )?;
        let (pf, sf, lost_f) = self.camera_features(
            fixed,
            &self.pre.ctl.model_camera,
            &self.pre.ctl.model_cam_from_base,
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

    /// Render both cameras at the current joints (noise of frame `index`) and measure.
    pub fn measure_now(&self, index: u64) -> Result<MultiTaskFeatures> {
        let qs = self.pre.world.joint_positions()?;
        let t_ns = index * 40_000_000;
        let w = &self.pre.world;
        let rf = w.render_camera(&w.camera, &w.cam_from_base, &qs, index)?;
        let mp = self.mobile_cam_from_base()?;
        let rm = w.render_camera(&self.mobile_camera, &mp, &qs, index + 1_000_000)?;
        let ff = Frame::new(t_ns, "head_left", FrameImage::Rgb(rf.image));
        let fm = Frame::new(
            t_ns,
            self.scenario.mobile.id.clone(),
            FrameImage::Rgb(rm.image),
        );
        self.features_of(&ff, &fm)
    }

    /// Move the right arm (inverse kinematics from its current joints) to where the plug is
    /// exactly aligned with the socket (zero [`AlignLoop::relative_error`]).
    pub fn put_plug_at_alignment(&mut self) -> Result<()> {
        let (_, s) = self.object_poses()?;
        let facing =
            s.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let base_from_plug = Isometry3::from_parts(s.translation, facing);
        let target = base_from_plug * tool_from_object(&self.plug).inverse();
        let robot = &mut self.pre.world.robots[self.right];
        let chain = robot.chain().clone();
        let q0 = robot.joint_positions()?;
        let q =
            vservo_control::solve_ik(&chain, &target, &q0, &vservo_control::IkOptions::default())?;
        *robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// The step-2 error `e` (Eq. 29) the measurements are predicted to show at exact alignment.
    ///
    /// Zero for ideal features; in the images it is not: the terminal point of a lid or a cup
    /// is hidden, the silhouette bisector of a short wide body is not the image of its axis,
    /// and the tip marks are off the axes (what `marks_at_alignment` handles for
    /// n and t as points, but not for how the images of the bodies are measured). The
    /// prediction uses only what the controller knows: the robot model puts the right arm
    /// where the plug is aligned with the socket (inverse kinematics from the current joints),
    /// both cameras are rendered there from the controller's camera models (model intrinsics,
    /// model head-camera pose, model mount of the mobile camera) and the object models, and
    /// the renders are measured as in [`AlignLoop::step`] without the measurement noise. The
    /// per-row medians of the errors of [`ALIGNMENT_PREDICTION_FRAMES`] renders (different image
    /// noise) are taken (the median, as the loop's `error_median_frames`: a weakly seen feature
    /// has single-frame outliers).
    /// The arm is put back where it was; nothing moves.
    ///
    /// This is not in the paper, whose desired features are the hole's features as measured:
    /// a choice of ours, stated in the issue note.
    pub fn predicted_error_at_alignment(&mut self) -> Result<DVector<f64>> {
        let saved = self.pre.world.robots[self.right].clone();
        let result = self.measure_model_at_alignment();
        self.pre.world.robots[self.right] = saved;
        result.context("predicting the step-2 features at exact alignment")
    }

    pub(super) fn measure_model_at_alignment(&mut self) -> Result<DVector<f64>> {
        self.put_plug_at_alignment_at_rest()?;
        let qs = self.pre.world.joint_positions()?;
        let mobile_pose = self.model_mobile_cam_from_base()?;
        let mut errors = Vec::new();
        for k in 0..ALIGNMENT_PREDICTION_FRAMES {
            // Frame indices of their own (image noise), far from the loop's.
            let idx = (1u64 << 50) + 2 * k;
            let rf = self.pre.world.render_camera(
                &self.pre.ctl.model_camera,
                &self.pre.ctl.model_cam_from_base,
                &qs,
                idx,
            )?;
            let rm = self.pre.world.render_camera(
                &self.model_mobile_camera,
                &mobile_pose,
                &qs,
                idx + 1,
            )?;
            let ff = Frame::new(0, "head_left", FrameImage::Rgb(rf.image));
            let fm = Frame::new(
                0,
                self.scenario.mobile.id.clone(),
                FrameImage::Rgb(rm.image),
            );
            errors.push(self.features_with(&ff, &fm, false, false)?.0.error());
        }
        Ok(row_median(errors.iter()))
    }

    /// [`AlignLoop::put_plug_at_alignment`], then the self-motion settled where the posture
    /// term of step 2 is at rest: the joints the step-2 loop ends at, and those
    /// [`AlignLoop::predicted_error_at_alignment`] renders.
    pub fn put_plug_at_alignment_at_rest(&mut self) -> Result<()> {
        self.put_plug_at_alignment()?;
        self.settle_self_motion_at_posture()
    }

    /// Move the right arm along its self-motion (the tool held where it is) to where the
    /// posture term of step 2 ([`hold_self_motion`]) is at rest: `(I − J⁺J)(q_taught − q) = 0`.
    /// That is where the step-2 loop ends, and the forearm's mobile camera sees the objects
    /// from there. Null-space steps, each followed by inverse kinematics back onto the tool
    /// pose; stops when the null-space posture error is below 1e-4 rad (or after 200 steps).
    pub(super) fn settle_self_motion_at_posture(&mut self) -> Result<()> {
        let taught = self.pre.ctl.arms[self.right].taught_q.clone();
        let robot = &mut self.pre.world.robots[self.right];
        let chain = robot.chain().clone();
        let mut q = robot.joint_positions()?;
        let target = chain.forward(&q)?;
        let n = q.len();
        for _ in 0..200 {
            let p = tool_row_space_projector(&chain, &q, SELF_MOTION_PINV_TOLERANCE)?;
            let step = (nalgebra::DMatrix::identity(n, n) - p) * (&taught - &q);
            if step.amax() < 1e-4 {
                break;
            }
            q = vservo_control::solve_ik(
                &chain,
                &target,
                &(&q + step * 0.5),
                &vservo_control::IkOptions::default(),
            )?;
        }
        *robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// True when step 2 is done.
    pub fn done(&self) -> bool {
        self.done_count >= self.scenario.converged_steps.max(1)
    }

    /// One step-2 control period: render both cameras, measure, Eq. 40-41 for the right arm, the
    /// left arm still.
    pub fn step(&mut self) -> Result<AlignRecord> {
        let qs = self.pre.world.joint_positions()?;
        let idx = (self.pre.ctl.step_count + self.steps) as u64 + 1;
        let t_s = self.start_s + self.steps as f64 * self.pre.ctl.scenario.control.dt_s;
        let mobile_pose = self.mobile_cam_from_base()?;
        let w = &self.pre.world;
        let rf = w.render_camera(&w.camera, &w.cam_from_base, &qs, idx)?;
        let rm = w.render_camera(&self.mobile_camera, &mobile_pose, &qs, idx + 1_000_000)?;
        let ff = Frame::new((t_s * 1e9) as u64, "head_left", FrameImage::Rgb(rf.image));
        let fm = Frame::new(
            (t_s * 1e9) as u64,
            self.scenario.mobile.id.clone(),
            FrameImage::Rgb(rm.image),
        );
        let q = qs[self.right].clone();
        let zero = DVector::zeros(q.len());
        let mut measured = Ok(());
        if self.scenario.correct_alignment_bias && self.error_at_alignment.is_none() {
            measured = self
                .predicted_error_at_alignment()
                .map(|e| self.error_at_alignment = Some(e));
        }
        // A tip mark may be out of sight while its co-point sub-task is not active yet (its
        // rows are zeroed then); once the sub-task is active, a lost mark stops the arm.
        let measured = measured
            .and_then(|()| self.features_with(&ff, &fm, true, true))
            .and_then(|(feats, lost)| {
                use vservo_control::multitask::SubTask;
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
        self.last_frames = Some((ff, fm));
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
            Ok((feats, tips_lost)) => {
                let (pm, sm, pf, sf) = (
                    feats.plug_mobile,
                    feats.socket_mobile,
                    feats.plug_fixed,
                    feats.socket_fixed,
                );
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
                let chain = &self.pre.ctl.arms[self.right].chain;
                let cameras = MultiTaskCameras {
                    fixed: self.pre.ctl.model_camera.clone(),
                    fixed_cam_from_base: self.pre.ctl.model_cam_from_base,
                    mobile: self.model_mobile_camera.clone(),
                    mobile_mount: self.model_mount,
                };
                let j = multitask_jacobian(
                    chain,
                    &q,
                    &cameras,
                    &feats,
                    self.scenario.multitask.mobile_desired,
                )?;
                // The sub-tasks act through the tool's motion only: J_Rs2 restricted to the row
                // space of the tool Jacobian (J_Rs2 J_tool⁺ J_tool). The self-motion, which
                // moves only the forearm camera and is weakly and (with a wrong mount) wrongly
                // observed by J_Rs2, is left to the posture term of `hold_self_motion`.
                let j = if self.scenario.self_motion_posture_gain > 0.0 {
                    &j * tool_row_space_projector(chain, &q, SELF_MOTION_PINV_TOLERANCE)?
                } else {
                    j
                };
                let cmd = multitask_step(
                    &j,
                    &e,
                    &mut self.active,
                    &q,
                    chain,
                    &self.scenario.multitask,
                )?;
                let mut shown = [values(&pm), values(&sm), values(&pf), values(&sf)];
                for (lost, objects) in [(tips_lost[0], 0..2), (tips_lost[1], 2..4)] {
                    for o in objects.filter(|_| lost) {
                        shown[o][2..].fill(f64::NAN);
                    }
                }
                let taught = &self.pre.ctl.arms[self.right].taught_q;
                let qdot = hold_self_motion(
                    chain,
                    &q,
                    &cmd.qdot_rad_s,
                    taught,
                    self.scenario.self_motion_posture_gain,
                    self.scenario.multitask.max_joint_speed_fraction,
                )?;
                (qdot, cmd.scaled_errors, e.iter().copied().collect(), shown)
            }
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
            for task in vservo_control::multitask::SubTask::ORDER {
                ok &= th.scaled_error(task, &mean)? <= self.scenario.done_scaled_error;
            }
            ok
        };
        self.done_count = if finished { window } else { 0 };
        let command = if self.stopped.is_some() || self.done() {
            zero.clone()
        } else {
            qdot
        };
        self.pre.ctl.arms[self.right].last_qdot = command.clone();
        let mut commands = vec![DVector::zeros(0); self.pre.world.robots.len()];
        commands[self.left] = DVector::zeros(qs[self.left].len());
        commands[self.right] = command.clone();
        // Evaluation beside the loop: the true relative pose.
        let (dp, dr) = self.relative_error()?;
        let chain = &self.pre.ctl.arms[self.right].chain;
        let margin = (0..chain.dof())
            .map(|j| (q[j] - chain.joints[j].lower_rad).min(chain.joints[j].upper_rad - q[j]))
            .fold(f64::INFINITY, f64::min);
        self.pre.world.apply(&commands)?;
        self.steps += 1;
        Ok(AlignRecord {
            t_s,
            active: self
                .active
                .active()
                .iter()
                .map(|t| t.name().to_string())
                .collect(),
            scaled_errors: scaled,
            error,
            features: feats,
            relative_position_mm: dp,
            relative_orientation_deg: dr,
            qdot_rad_s: command.iter().copied().collect(),
            limit_margin_rad: margin,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::row_median;
    use nalgebra::DVector;

    #[test]
    fn row_median_takes_each_row_separately() {
        let vs = [
            DVector::from_vec(vec![1.0, 10.0]),
            DVector::from_vec(vec![5.0, -3.0]),
            DVector::from_vec(vec![2.0, 100.0]),
        ];
        assert_eq!(row_median(vs.iter()).as_slice(), &[2.0, 10.0]);
        // An even count: the mean of the two middle values; one vector: itself.
        assert_eq!(row_median(vs[..2].iter()).as_slice(), &[3.0, 3.5]);
        assert_eq!(row_median(vs[2..].iter()).as_slice(), &[2.0, 100.0]);
        assert_eq!(row_median(vs[..0].iter()).len(), 0);
    }
}
