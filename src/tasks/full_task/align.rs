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
use vservo_control::multitask::{MobileCameraMount, MultiTaskFeatures, ObjectFeatureSet};
use vservo_control::{look_at, Robot};
use vservo_vision::{Frame, FrameImage, ObjectMeasurement, Tracked};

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
    /// Set up step 2 on the world left by step 1, whose held objects are `objects` (as
    /// [`set_up_world`] drew them).
    pub fn new(
        pre: PreAlignLoop,
        scenario: FullTaskScenario,
        objects: WorldObjects,
    ) -> Result<Self> {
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
        // looks at the midpoint of the two terminal points. World set-up: the camera as it is
        // mounted, from the true taught poses and objects.
        let r = &pre.world.arms[right];
        let l = &pre.world.arms[left];
        let tool_r = r.taught_base_from_tool;
        let plug_t = tool_r * objects.plug.terminal_m;
        let sock_t = l.taught_base_from_tool * objects.socket.terminal_m;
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
        // The controller's models of the mobile camera and its mount: the calibration it was
        // given (drawn off the true ones when the scenario has calibration errors).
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
        let ctl =
            AlignController::new(&pre.ctl, scenario.clone(), model_mobile_camera, model_mount)?;
        Ok(Self {
            pre,
            scenario,
            mobile_camera,
            mount,
            objects,
            ctl,
            steps: 0,
            start_s,
            stopped: None,
            last_frames: None,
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
    /// (the model mount on the nominal chain at the joint readings).
    pub fn model_mobile_cam_from_base(&self) -> Result<Isometry3<f64>> {
        let qs = self.pre.world.joint_positions()?;
        self.ctl.model_mobile_cam_from_base(&self.pre.ctl, &qs)
    }

    /// Plug and socket poses (terminal-point frames) in the base frame (truth: the true objects
    /// on the true kinematics; evaluation).
    pub fn object_poses(&self) -> Result<(Isometry3<f64>, Isometry3<f64>)> {
        // Object frames: at the terminal point, z along the axis, x towards the tip mark.
        Ok((
            self.pre.world.base_from_tool(self.right)? * tool_from_object(&self.objects.plug),
            self.pre.world.base_from_tool(self.left)? * tool_from_object(&self.objects.socket),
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

    /// The step-2 features of a fixed-camera and a mobile-camera frame taken at the current
    /// joints (both objects measured in both, the scenario's measurement noise added).
    pub fn features_of(&self, fixed: &Frame, mobile: &Frame) -> Result<MultiTaskFeatures> {
        let qs = self.pre.world.joint_positions()?;
        Ok(self
            .ctl
            .features_with(&self.pre.ctl, &qs, fixed, mobile, true, false)?
            .0)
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

    /// Move the right arm (inverse kinematics from its current joints, on the true kinematics)
    /// to where the true plug is exactly aligned with the true socket (zero
    /// [`AlignLoop::relative_error`]). For tests and evaluation: the controller cannot do this.
    pub fn put_plug_at_alignment(&mut self) -> Result<()> {
        let (_, s) = self.object_poses()?;
        let target = alignment_tool_pose(&s, &self.objects.plug);
        let robot = &mut self.pre.world.robots[self.right];
        let chain = robot.chain().clone();
        let q0 = robot.joint_positions()?;
        let q =
            vservo_control::solve_ik(&chain, &target, &q0, &vservo_control::IkOptions::default())?;
        *robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// The controller's prediction of the step-2 error at exact alignment, from the current
    /// joint readings ([`AlignController::predicted_error_at_alignment`]: nominal models only).
    pub fn predicted_error_at_alignment(&self) -> Result<DVector<f64>> {
        let qs = self.pre.world.joint_positions()?;
        self.ctl.predicted_error_at_alignment(&self.pre.ctl, &qs)
    }

    /// [`AlignLoop::put_plug_at_alignment`], then the self-motion settled (on the true
    /// kinematics) where the posture term of step 2 is at rest: where the step-2 loop ends in
    /// the true cell.
    pub fn put_plug_at_alignment_at_rest(&mut self) -> Result<()> {
        self.put_plug_at_alignment()?;
        let taught = self.pre.ctl.arms[self.right].taught_q.clone();
        let robot = &mut self.pre.world.robots[self.right];
        let chain = robot.chain().clone();
        let q = settle_at_posture(&chain, robot.joint_positions()?, &taught)?;
        *robot = vservo_control::SimRobot::new(chain, q)?;
        Ok(())
    }

    /// True when step 2 is done.
    pub fn done(&self) -> bool {
        self.ctl.done()
    }

    /// One step-2 period: the world renders both cameras at its joints, the controller
    /// ([`AlignController::step`]) turns the frames and the joint readings into commands, the
    /// world executes them; the true relative pose is evaluated beside the loop.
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
        let out = self.ctl.step(&mut self.pre.ctl, &qs, &ff, &fm)?;
        self.stopped = self.ctl.stopped.clone();
        self.last_frames = Some((ff, fm));
        // Evaluation beside the loop: the true relative pose.
        let (dp, dr) = self.relative_error()?;
        let q = &qs[self.right];
        let chain = &self.pre.ctl.arms[self.right].chain;
        let margin = (0..chain.dof())
            .map(|j| (q[j] - chain.joints[j].lower_rad).min(chain.joints[j].upper_rad - q[j]))
            .fold(f64::INFINITY, f64::min);
        self.pre.world.apply(&out.commands)?;
        self.steps += 1;
        Ok(AlignRecord {
            t_s,
            active: self
                .ctl
                .active
                .active()
                .iter()
                .map(|t| t.name().to_string())
                .collect(),
            scaled_errors: out.scaled_errors,
            error: out.error,
            features: out.features,
            relative_position_mm: dp,
            relative_orientation_deg: dr,
            qdot_rad_s: out.commands[self.right].iter().copied().collect(),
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
