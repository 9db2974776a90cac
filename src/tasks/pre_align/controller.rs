//! The pre-alignment controller: teaching (desired features measured in the frame at the
//! taught pose), tracker set-up from the operator's seeds, the visual path plan, and one
//! control period (tracking, the simulated measurement noise, the waypoint switch, the IBVS
//! command with joint-limit saturation, stall detection, convergence). It reads frames and
//! joint positions only: every model here is the controller's own.

#[allow(unused_imports)]
use super::*;
use crate::runtime::seam::{Controller, Observation};
use crate::tasks::pre_align::scenario::{DepthSource, Side};
use anyhow::{anyhow, bail, Result};
use nalgebra::{DVector, Vector3};
use rand::Rng;
use vservo_calib::{Camera, ImagePoint};
use vservo_control::DualArmPlan;
use vservo_control::{eye_to_hand_point_task, ibvs_step_saturated, PointFeature};
use vservo_vision::{BlobTracker, Frame, FrameImage, Tracked};

impl PreAlignController {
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

    /// Teach: measure the desired features s* in `frame`, the frame at the taught pose, from
    /// the operator's `seeds` (one set per arm); depths from the models at the taught joints.
    pub fn teach(&mut self, frame: &Frame, seeds: &[Vec<ImagePoint>]) -> Result<()> {
        if let (Ok(dir), FrameImage::Rgb(img)) =
            (std::env::var("VSERVO_DEBUG_TAUGHT"), &frame.image)
        {
            let _ = img.save(dir);
        }
        if seeds.len() != self.arms.len() {
            bail!(
                "teach: {} seed sets for {} arms",
                seeds.len(),
                self.arms.len()
            );
        }
        for (i, arm_seeds) in seeds.iter().enumerate() {
            let arm = &self.arms[i];
            let depths: Vec<f64> = arm
                .markers_cam(&arm.taught_q, &self.model_cam_from_base)?
                .iter()
                .map(|p| p.z)
                .collect();
            let mut t = BlobTracker::new(self.scenario.blobs.clone())?;
            let found = t.init_from_seeds(frame, arm_seeds)?;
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

    /// Start the trackers on `frame` (the first frame, at joints `qs`) from the operator's
    /// `seeds`, then the plan when the scenario plans and every marker was found.
    pub fn init_trackers(
        &mut self,
        frame: &Frame,
        qs: &[DVector<f64>],
        seeds: &[Vec<ImagePoint>],
    ) -> Result<()> {
        if seeds.len() != self.arms.len() || qs.len() != self.arms.len() {
            bail!(
                "tracker set-up: {} seed sets and {} joint vectors for {} arms",
                seeds.len(),
                qs.len(),
                self.arms.len()
            );
        }
        for (i, q) in qs.iter().enumerate() {
            self.prepare_tracker(i, q)?;
            let arm = &mut self.arms[i];
            let found = arm.tracker.init_from_seeds(frame, &seeds[i])?;
            arm.take_measurements(&found, "not found in the first frame");
        }
        self.plan = None;
        if self.scenario.control.planning.enabled && self.arms.iter().all(|a| a.stopped.is_none()) {
            self.plan = Some(self.make_plan(qs)?);
        }
        Ok(())
    }

    /// Adds the scenario's `measurement_noise_px` to the current features (seeded by the trial
    /// seed and the step: the same trial gives the same noise).
    pub(super) fn add_measurement_noise(&mut self) -> Result<()> {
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

    /// One control period on `frame` (rendered, replayed from a recording, or live) at joint
    /// positions `qs`: track, command. `None` keeps the current features. Returns the command
    /// of every arm (zero: stop) and the step's record.
    pub fn step_frame(
        &mut self,
        frame: Option<&Frame>,
        qs: &[DVector<f64>],
    ) -> Result<(Vec<DVector<f64>>, StepRecord)> {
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
        let mut commands = Vec::new();
        for (i, q) in qs.iter().enumerate() {
            let qdot = self.arm_command(i, q)?;
            let target = self.target_px(i);
            let arm = &mut self.arms[i];
            arm.last_qdot = qdot.clone();
            let chain = &arm.chain;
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
                border_margin_px: border_margin(&self.model_camera, &arm.current_px),
            });
            commands.push(qdot);
        }
        self.check_stall(qs)?;
        if self.all_below_threshold() {
            self.below_count += 1;
        } else {
            self.below_count = 0;
        }
        self.step_count += 1;
        let record = StepRecord {
            t_s,
            arms: records,
            waypoint: self.plan.as_ref().map(|p| p.index),
        };
        Ok((commands, record))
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
        let cam_from_plate = self.model_cam_from_base * arm.chain.forward(q)? * arm.tool_from_plate;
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
    pub(super) fn prepare_tracker(&mut self, i: usize, q: &DVector<f64>) -> Result<()> {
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
    pub(super) fn check_stall(&mut self, qs: &[DVector<f64>]) -> Result<()> {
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
            let chain = &arm.chain;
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
                arm.stop_cause = Some(crate::runtime::summary::StopCause::Stalled);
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
    pub(super) fn arm_command(&self, i: usize, q: &DVector<f64>) -> Result<DVector<f64>> {
        let arm = &self.arms[i];
        let n = arm.chain.dof();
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
        let chain = &arm.chain;
        // The point task of Eq. 22-24 (e = s - s*, J_s), then Eq. 26 / 28 with the posture term,
        // with joint-limit saturation when the scenario asks for it.
        let features: Vec<PointFeature> = current
            .iter()
            .zip(&target)
            .zip(&depths)
            .map(|((&s, &s_star), &depth_m)| PointFeature { s, s_star, depth_m })
            .collect();
        let task = eye_to_hand_point_task(
            &self.model_camera,
            &self.model_cam_from_base,
            &chain.jacobian(q)?,
            &chain.forward(q)?,
            &features,
        )?;
        let (js, e) = (task.jacobian, task.error_px);
        let qdot = if self.scenario.control.saturate_joint_limits {
            ibvs_step_saturated(
                &js,
                &e,
                q,
                chain,
                &self.scenario.law,
                Some(&arm.taught_q),
                self.scenario.control.dt_s,
            )?
            .qdot_rad_s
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

    pub(super) fn side_index(&self, side: Side) -> Result<usize> {
        self.arms
            .iter()
            .position(|a| a.side == side)
            .ok_or_else(|| anyhow!("the scenario has no {} arm", side.name()))
    }

    /// The visual path plan from the measured initial features (depths from the model) to the
    /// measured desired ones (section 3; right arm planned, left derived through Eq. 3).
    pub(super) fn make_plan(&self, qs: &[DVector<f64>]) -> Result<PlanState> {
        let (ri, li) = (self.side_index(Side::Right)?, self.side_index(Side::Left)?);
        let cam_from_plate = |i: usize, q: &DVector<f64>| -> Result<Isometry3<f64>> {
            Ok(self.model_cam_from_base
                * self.arms[i].chain.forward(q)?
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

impl Controller for PreAlignController {
    type Record = StepRecord;
    fn step(&mut self, obs: &Observation) -> Result<(Vec<DVector<f64>>, StepRecord)> {
        self.step_frame(obs.frames.first(), &obs.joints_rad)
    }
    fn steps_done(&self) -> usize {
        self.step_count
    }
    fn finished(&self) -> bool {
        self.converged() || self.arms.iter().all(|a| a.stopped.is_some())
    }
}
