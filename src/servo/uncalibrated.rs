//! `[law] kind = "uncalibrated"`: the depth-independent adaptive law of uncalibrated-peg-in-hole
//! (Eq. 2-16, [`vservo_control::uncalibrated`]) on the target's points, starting from whatever
//! coarse intrinsics and hand-eye guess the task file gives; for a fixed camera that sees points
//! the robot holds (eye-to-hand, the paper's set-up) and for a camera on the tip that sees a
//! fixed target (eye-in-hand, not in the paper; see below).
//!
//! **Eye-to-hand.** Each point `i` has its own estimate `θ̂ᵢ` of the projection matrix
//! `M = K [R | t]` (`cam_from_base`, one entry held fixed), started at the task's coarse `M₀`.
//! The model is the paper's, `c_z y = M T(q) x̃` with `T = base_from_tip` and `x` the point in
//! the tip frame. Per frame:
//!
//! 1. the end effector's twist `ṙ` is measured from the joint feedback, `J(q) Δq / Δt` over the
//!    last frame interval (what the robot executed, after the safety layer), and every `θ̂ᵢ` is
//!    updated by Eq. 15 with it (window of `k` stored samples, implicit in the window term);
//! 2. the command is the sum of the points' terms of Eq. 12, `ṙ = −Σᵢ (Âᵢᵀ + ½ âᵢ Δyᵢᵀ) K₁ Δyᵢ`,
//!    scaled as a whole to the linear and angular speed limits, and mapped to joint velocities by
//!    the Jacobian's pseudo-inverse (least norm for a redundant arm).
//!
//! The points' coordinates in the end-effector frame are the nominal grasp (`[target]
//! tip_from_target` with the marker layout), as the paper takes the rod's nominal geometry; they
//! are not estimated. No joint-limit avoidance beyond the safety layer's position margin.
//!
//! **Eye-in-hand** (an extension of ours, not the paper's). With the camera on the tip and the
//! target fixed in the base, `c_z y = M' T'(q) x̃` with `M' = K [cam_from_tip]` unknown,
//! `T' = tip_from_base = base_from_tip⁻¹` known from the joints and `x` the target point in the
//! base frame: the paper's model with `T` replaced by its inverse, so the same estimator, Eq. 12
//! and Eq. 15 apply with the twist of `T'` (`ω' = −Rᵀω`, `v' = Rᵀ(ω × t − v)` from the tip's
//! twist `[v; ω]` and `base_from_tip = (R, t)`). The target's base coordinates are unknown to a
//! user without a calibration; they are fixed once, at the first frame, from the target model
//! (tag size or marker layout) located by PnP through the coarse intrinsics and the coarse
//! `tip_from_cam`, and not estimated afterwards (their error is absorbed, to first order, by the
//! estimates `M̂'ᵢ`; the feedback is the measured image, so the image error still goes to zero).

use anyhow::{bail, Result};
use nalgebra::{DVector, Isometry3, Matrix3, Vector2, Vector3, Vector6};
use vservo_calib::{Camera, ImagePoint};
use vservo_control::uncalibrated::{
    projection_matrix, scale_twist, twist_to_joint_velocities, BodyFeature, FeatureEstimator,
    FeatureGains,
};
use vservo_control::SerialChain;

use super::law::LawStep;

/// How the command is made from the estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UncalibratedControl {
    /// Eq. 12 exactly: `ṙ = −Σᵢ (Âᵢᵀ + ½ âᵢ Δyᵢᵀ) K₁ Δyᵢ` (a transpose law).
    Paper,
    /// Not the paper's: IBVS on the estimated interaction matrices, `q̇ = −λ J⁺ Δy` with
    /// `J = L̂ J_chain`, `L̂` the stack of `Âᵢ / ĉ_zᵢ`, plus the joint-limit avoidance and speed
    /// scaling of [`vservo_control::ibvs_step`]. On four coplanar points a transpose law
    /// converges slowly along the weakly observable tilts (measured on projected points: 42 px ->
    /// 6 px in 3 s, still 6 px after 30 s at the gain that keeps it stable), and a redundant arm
    /// driven through a least-norm twist map runs into its joint limits; the pseudo-inverse
    /// equalises the modes. The estimates are still updated by Eq. 15; the paper's stability
    /// proof does not cover this command.
    PseudoInverse,
}

/// Settings of the uncalibrated law (`[law]` keys of the same names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UncalibratedOptions {
    /// The command.
    pub control: UncalibratedControl,
    /// `λ` of [`UncalibratedControl::PseudoInverse`], 1/s.
    pub lambda: f64,
    /// `K₁`, `K₂`, `K₃` of Eq. 12 and 15.
    pub gains: FeatureGains,
    /// `k`: stored samples per point (Eq. 15).
    pub window: usize,
    /// A sample is stored every this many frames.
    pub sample_every: usize,
    /// [`UncalibratedControl::Paper`]: the twist is scaled to at most this linear speed, m/s …
    /// (the pseudo-inverse command is scaled by the joint speed limits instead)
    pub max_linear_m_s: f64,
    /// … and this angular speed, rad/s.
    pub max_angular_rad_s: f64,
    /// Row-major index of the entry of `M` held fixed (10: `M[(2, 2)]`).
    pub fixed_entry: usize,
}

impl UncalibratedOptions {
    /// The defaults for a camera on the tip: [`Default::default`] (the fixed camera's) with a
    /// stronger update, `k2 = 1`, `k3 = 1`. Chosen on the projected-points test's two starts
    /// (its tuning seeds): with the fixed camera's `k2 = 1e3`, `k3 = 1e-4` the estimates hardly
    /// move, and the error of the target's located base coordinates leaves a slow mode (1 px ->
    /// 0.3 px in 22 s); with `k3 / k2` about 1 both starts reach < 0.005 px in 30 s.
    pub fn eye_in_hand() -> Self {
        let d = Self::default();
        Self {
            gains: FeatureGains {
                k2: 1.0,
                k3: 1.0,
                ..d.gains
            },
            ..d
        }
    }
}

impl Default for UncalibratedOptions {
    fn default() -> Self {
        Self {
            control: UncalibratedControl::PseudoInverse,
            lambda: 1.0,
            gains: FeatureGains {
                k1: 2e-7,
                k2: 1e3,
                k3: 1e-4,
            },
            window: 20,
            sample_every: 3,
            max_linear_m_s: 0.05,
            max_angular_rad_s: 0.2,
            fixed_entry: 10,
        }
    }
}

/// Where the camera is, as the law models it.
#[derive(Debug, Clone)]
enum Mount {
    /// Fixed camera; `M = K [cam_from_base]`; the points are on the tip (nominal grasp).
    EyeToHand,
    /// Camera on the tip; `M' = K [cam_from_tip]`; the points are on a fixed target, located in
    /// the base at the first frame (PnP of `target_m` through `camera` and `tip_from_cam`, both
    /// the task's coarse guesses).
    EyeInHand {
        camera: Camera,
        tip_from_cam: Isometry3<f64>,
        target_m: Vec<nalgebra::Point3<f64>>,
    },
}

/// The twist `[v'; ω']` of `tip_from_base` (referenced at the base origin, in the tip frame)
/// made by the tip's twist `[v; ω]` (the chain Jacobian's: tip origin velocity and angular
/// velocity, base frame), with `base_from_tip = (R, t)`: `ω' = −Rᵀω`, `v' = Rᵀ(ω × t − v)`.
pub fn inverse_pose_twist(
    base_from_tip: &Isometry3<f64>,
    tip_twist: &Vector6<f64>,
) -> Vector6<f64> {
    let rt = base_from_tip.rotation.inverse();
    let t = base_from_tip.translation.vector;
    let v = tip_twist.fixed_rows::<3>(0).into_owned();
    let w = tip_twist.fixed_rows::<3>(3).into_owned();
    let v2 = rt * (w.cross(&t) - v);
    let w2 = -(rt * w);
    Vector6::new(v2.x, v2.y, v2.z, w2.x, w2.y, w2.z)
}

/// The inverse of [`inverse_pose_twist`]: the tip's twist `[v; ω]` that makes the twist `[v'; ω']`
/// of `tip_from_base`: `ω = −R ω'`, `v = ω × t − R v'`.
pub fn tip_twist_of_inverse(base_from_tip: &Isometry3<f64>, twist: &Vector6<f64>) -> Vector6<f64> {
    let r = base_from_tip.rotation;
    let t = base_from_tip.translation.vector;
    let v2 = twist.fixed_rows::<3>(0).into_owned();
    let w2 = twist.fixed_rows::<3>(3).into_owned();
    let w = -(r * w2);
    let v = w.cross(&t) - r * v2;
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// The law's state; see the module doc.
#[derive(Debug, Clone)]
pub struct UncalibratedLaw {
    mount: Mount,
    estimators: Vec<FeatureEstimator>,
    /// The coarse `M₀` and the body points, for matching the measured points to the body points
    /// at the first frame.
    m0: nalgebra::Matrix3x4<f64>,
    points_ee_m: Vec<Vector3<f64>>,
    matched: bool,
    desired_px: Vec<ImagePoint>,
    options: UncalibratedOptions,
    ibvs: vservo_control::IbvsOptions,
    frames: usize,
    last: Option<(DVector<f64>, f64)>,
}

impl UncalibratedLaw {
    /// The law for the points `points_ee_m` (end-effector frame, the nominal grasp) driven to
    /// `desired_px`, starting from the coarse camera `camera` at the coarse `cam_from_base`;
    /// `ibvs`: joint-limit avoidance and speed scaling of [`UncalibratedControl::PseudoInverse`]
    /// (its gain is `options.lambda`).
    pub fn new(
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        points_ee_m: &[Vector3<f64>],
        desired_px: Vec<ImagePoint>,
        options: UncalibratedOptions,
        ibvs: vservo_control::IbvsOptions,
    ) -> Result<Self> {
        if points_ee_m.len() != desired_px.len() || points_ee_m.is_empty() {
            bail!(
                "{} points on the end effector for {} desired points",
                points_ee_m.len(),
                desired_px.len()
            );
        }
        options
            .gains
            .validate("[law] uncalibrated gains k1, k2, k3")?;
        if options.window == 0 || options.sample_every == 0 {
            bail!("[law] window and sample_every must be >= 1");
        }
        if !(options.max_linear_m_s > 0.0 && options.max_angular_rad_s > 0.0) {
            bail!("[law] max_linear_m_s and max_angular_rad_s must be > 0");
        }
        let k = Matrix3::new(
            camera.fx_px,
            0.0,
            camera.cx_px,
            0.0,
            camera.fy_px,
            camera.cy_px,
            0.0,
            0.0,
            1.0,
        );
        let m0 = projection_matrix(&k, cam_from_base);
        let estimators = points_ee_m
            .iter()
            .map(|x| {
                FeatureEstimator::new(
                    BodyFeature::point(*x),
                    &m0,
                    options.fixed_entry,
                    options.window,
                )
            })
            .collect::<vservo_control::Result<Vec<_>>>()?;
        Ok(Self {
            mount: Mount::EyeToHand,
            estimators,
            m0,
            points_ee_m: points_ee_m.to_vec(),
            matched: false,
            desired_px,
            options,
            ibvs,
            frames: 0,
            last: None,
        })
    }

    /// The law for a camera on the tip (see the module doc) that drives the points of the fixed
    /// target `target_m` (target frame, in the order of the measured and desired points) to
    /// `desired_px`, starting from the coarse camera `camera` at the coarse `tip_from_cam`.
    pub fn eye_in_hand(
        camera: &Camera,
        tip_from_cam: &Isometry3<f64>,
        target_m: &[nalgebra::Point3<f64>],
        desired_px: Vec<ImagePoint>,
        options: UncalibratedOptions,
        ibvs: vservo_control::IbvsOptions,
    ) -> Result<Self> {
        if target_m.len() < 4 {
            bail!(
                "the uncalibrated eye-in-hand law needs at least 4 target points (PnP), got {}",
                target_m.len()
            );
        }
        // Placeholder body points until the first frame locates the target.
        let placeholder = vec![Vector3::zeros(); target_m.len()];
        let mut law = Self::new(
            camera,
            &tip_from_cam.inverse(),
            &placeholder,
            desired_px,
            options,
            ibvs,
        )?;
        law.mount = Mount::EyeInHand {
            camera: camera.clone(),
            tip_from_cam: *tip_from_cam,
            target_m: target_m.to_vec(),
        };
        law.estimators.clear();
        Ok(law)
    }

    /// `T` of the model: `base_from_tip` (eye-to-hand) or `tip_from_base` (eye-in-hand).
    fn model_pose(&self, base_from_tip: &Isometry3<f64>) -> Isometry3<f64> {
        match self.mount {
            Mount::EyeToHand => *base_from_tip,
            Mount::EyeInHand { .. } => base_from_tip.inverse(),
        }
    }

    /// The twist of `T` made by the tip's twist.
    fn model_twist(
        &self,
        base_from_tip: &Isometry3<f64>,
        tip_twist: &Vector6<f64>,
    ) -> Vector6<f64> {
        match self.mount {
            Mount::EyeToHand => *tip_twist,
            Mount::EyeInHand { .. } => inverse_pose_twist(base_from_tip, tip_twist),
        }
    }

    /// Eye-in-hand, first frame: the target's points in the base frame, from the target pose the
    /// coarse camera sees (PnP) and the coarse `tip_from_cam` at the joints of the frame.
    fn locate_target(&mut self, base_from_tip: &Isometry3<f64>, s_px: &[ImagePoint]) -> Result<()> {
        let Mount::EyeInHand {
            camera,
            tip_from_cam,
            target_m,
        } = &self.mount
        else {
            return Ok(());
        };
        let detection = vservo_calib::opencv::TargetDetection {
            image_points: s_px.to_vec(),
            object_points_m: target_m.clone(),
            point_ids: (0..target_m.len()).collect(),
        };
        let Some(cam_from_target) = vservo_calib::opencv::target_pose(camera, &detection)? else {
            bail!("the target's pose cannot be estimated through the coarse calibration at the first frame (PnP failed)");
        };
        let mut sq = 0.0;
        for (p, px) in target_m.iter().zip(s_px) {
            let Some(proj) = camera.project(&(cam_from_target * p)) else {
                bail!("the target located through the coarse calibration is behind the camera");
            };
            sq += (proj.pixel.u_px - px.u_px).powi(2) + (proj.pixel.v_px - px.v_px).powi(2);
        }
        let rms = (sq / target_m.len() as f64).sqrt();
        // A coarse camera (e.g. focal lengths off in opposite senses) leaves a residual a pose
        // cannot absorb; a wrong point order or layout leaves one of the target's own size.
        let n = s_px.len() as f64;
        let (cu, cv) = s_px
            .iter()
            .fold((0.0, 0.0), |(u, v), p| (u + p.u_px / n, v + p.v_px / n));
        let radius = (s_px
            .iter()
            .map(|p| (p.u_px - cu).powi(2) + (p.v_px - cv).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        if !(rms < 0.25 * radius) {
            bail!("the target's points do not fit its model through the coarse camera (PnP RMS {rms:.1} px, over a quarter of the target's image radius {radius:.1} px): wrong target size, layout or point order");
        }
        let base_from_target = base_from_tip * tip_from_cam * cam_from_target;
        self.points_ee_m = target_m
            .iter()
            .map(|p| (base_from_target * p).coords)
            .collect();
        let fixed = self.options.fixed_entry;
        self.estimators = self
            .points_ee_m
            .iter()
            .map(|x| {
                FeatureEstimator::new(BodyFeature::point(*x), &self.m0, fixed, self.options.window)
            })
            .collect::<vservo_control::Result<Vec<_>>>()?;
        self.matched = true;
        Ok(())
    }

    /// Which body point each measured point is: the measured points come in the order of the
    /// desired ones (taught or projected), which need not be the layout's. At the first frame the
    /// body points are projected with the coarse `M₀` and matched to the measured points (least
    /// squares, translation invariant); the estimators are then rebuilt in the measured order.
    fn match_points(&mut self, base_from_ee: &Isometry3<f64>, s_px: &[ImagePoint]) -> Result<()> {
        let projected: Vec<ImagePoint> = self
            .points_ee_m
            .iter()
            .map(|x| {
                let f = BodyFeature::point(*x);
                match vservo_control::uncalibrated::project(&self.m0, &f.homogeneous(base_from_ee))
                {
                    Some(p) => ImagePoint::new(p[0], p[1]),
                    None => ImagePoint::new(f64::NAN, f64::NAN),
                }
            })
            .collect();
        let Some(order) = vservo_vision::order_markers(&projected, s_px) else {
            bail!("the measured points cannot be matched to the nominal layout seen through the coarse calibration (ambiguous or behind the camera)");
        };
        let fixed = self.options.fixed_entry;
        self.estimators = order
            .iter()
            .map(|&i| {
                FeatureEstimator::new(
                    BodyFeature::point(self.points_ee_m[i]),
                    &self.m0,
                    fixed,
                    self.options.window,
                )
            })
            .collect::<vservo_control::Result<Vec<_>>>()?;
        self.matched = true;
        Ok(())
    }

    /// The estimates `M̂ᵢ` (normalised by the fixed entry).
    pub fn estimates(&self) -> Vec<nalgebra::Matrix3x4<f64>> {
        self.estimators.iter().map(|e| e.m_hat()).collect()
    }

    /// One frame: the points `s_px` of a frame taken at `t_s` (seconds, any origin) when the
    /// joints were `q_seen` (the estimates pair each image with the pose it shows); the command
    /// is computed at the current joints `q`.
    pub fn step(
        &mut self,
        chain: &SerialChain,
        q: &DVector<f64>,
        q_seen: &DVector<f64>,
        s_px: &[ImagePoint],
        t_s: f64,
    ) -> Result<LawStep> {
        let n = self.desired_px.len();
        if s_px.len() != n {
            bail!("{} points measured, {} expected", s_px.len(), n);
        }
        if s_px.iter().any(|p| !p.is_finite()) || !t_s.is_finite() {
            bail!("a measured point or the time is not finite");
        }
        let base_from_tip = chain.forward(q_seen)?;
        let base_from_ee = self.model_pose(&base_from_tip);
        if !self.matched {
            match self.mount {
                Mount::EyeToHand => self.match_points(&base_from_ee, s_px)?,
                Mount::EyeInHand { .. } => self.locate_target(&base_from_tip, s_px)?,
            }
        }
        let ys: Vec<Vector2<f64>> = s_px.iter().map(|p| Vector2::new(p.u_px, p.v_px)).collect();
        let dys: Vec<Vector2<f64>> = ys
            .iter()
            .zip(&self.desired_px)
            .map(|(y, d)| y - Vector2::new(d.u_px, d.v_px))
            .collect();
        // 1. Update with the twist the robot executed since the last frame.
        if let Some((q_prev, t_prev)) = &self.last {
            let dt = t_s - t_prev;
            if dt > 0.0 && dt < 1.0 {
                let j = chain.jacobian(q_seen)?;
                let qd = (q_seen - q_prev) / dt;
                let tw = &j * &qd;
                let twist =
                    self.model_twist(&base_from_tip, &Vector6::from_iterator(tw.iter().copied()));
                for (e, (y, dy)) in self.estimators.iter_mut().zip(ys.iter().zip(&dys)) {
                    e.update(&base_from_ee, y, dy, &twist, &self.options.gains, dt)?;
                }
            }
        }
        if self.frames % self.options.sample_every == 0 {
            for (e, y) in self.estimators.iter_mut().zip(&ys) {
                e.record(&base_from_ee, y);
            }
        }
        self.frames += 1;
        self.last = Some((q_seen.clone(), t_s));
        // 2. The command.
        let qdot = match self.options.control {
            UncalibratedControl::Paper => {
                let mut twist = Vector6::zeros();
                for (e, (y, dy)) in self.estimators.iter().zip(ys.iter().zip(&dys)) {
                    twist += e.control_term(&base_from_ee, y, dy, self.options.gains.k1);
                }
                let twist = match self.mount {
                    Mount::EyeToHand => twist,
                    Mount::EyeInHand { .. } => tip_twist_of_inverse(&base_from_tip, &twist),
                };
                let twist = scale_twist(
                    &twist,
                    self.options.max_linear_m_s,
                    self.options.max_angular_rad_s,
                );
                twist_to_joint_velocities(chain, q, &twist, 1e-4)?
            }
            UncalibratedControl::PseudoInverse => {
                let mut l = nalgebra::DMatrix::<f64>::zeros(2 * n, 6);
                let mut e = DVector::<f64>::zeros(2 * n);
                for (i, (est, (y, dy))) in
                    self.estimators.iter().zip(ys.iter().zip(&dys)).enumerate()
                {
                    let cz = est.depth_hat(&base_from_ee);
                    if !(cz.is_finite() && cz.abs() > 1e-12) {
                        bail!("the estimated depth of point {i} is {cz}: the estimate degenerated");
                    }
                    let a = vservo_control::uncalibrated::a_matrix(
                        &est.m_hat(),
                        &est.feature,
                        &base_from_ee,
                        y,
                    ) / cz;
                    l.view_mut((2 * i, 0), (2, 6)).copy_from(&a);
                    e[2 * i] = dy[0];
                    e[2 * i + 1] = dy[1];
                }
                let j = chain.jacobian(q)?;
                let mut j_model = nalgebra::DMatrix::from_iterator(6, j.ncols(), j.iter().copied());
                if let Mount::EyeInHand { .. } = self.mount {
                    let base_from_tip_now = chain.forward(q)?;
                    for mut col in j_model.column_iter_mut() {
                        let tw = Vector6::from_iterator(col.iter().copied());
                        col.copy_from(&inverse_pose_twist(&base_from_tip_now, &tw));
                    }
                }
                let jac = &l * j_model;
                let opts = vservo_control::IbvsOptions {
                    gain_lambda: self.options.lambda,
                    ..self.ibvs
                };
                vservo_control::ibvs_step(&jac, &e, q, chain, &opts)?.qdot_rad_s
            }
        };
        if qdot.iter().any(|v| !v.is_finite()) {
            bail!("the uncalibrated law produced a non-finite command");
        }
        let mean = dys.iter().map(|d| d.norm()).sum::<f64>() / n as f64;
        let norm = dys.iter().map(|d| d.norm_squared()).sum::<f64>().sqrt();
        Ok(LawStep {
            qdot_rad_s: qdot,
            mean_error_px: mean,
            error_norm_px: norm,
            gain: self.options.gains.k1,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::pose_row::pose_from_row;

    /// 30 s of the law at 30 Hz on the points `project` makes of the joints (the robot does
    /// what it is told): the mean error at the first and the last frame, px.
    fn closed_loop(
        law: &mut UncalibratedLaw,
        chain: &SerialChain,
        q: &mut DVector<f64>,
        project: &dyn Fn(&DVector<f64>) -> Vec<ImagePoint>,
    ) -> (f64, f64) {
        let dt = 1.0 / 30.0;
        let mut first = None;
        let mut last = f64::NAN;
        for i in 0..900 {
            let s = project(q);
            let step = law.step(chain, q, q, &s, i as f64 * dt).unwrap();
            assert!(step.qdot_rad_s.iter().all(|v| v.is_finite()));
            first.get_or_insert(step.mean_error_px);
            last = step.mean_error_px;
            *q += step.qdot_rad_s * dt;
        }
        (first.unwrap(), last)
    }

    /// The twist map of the inverse pose against a finite difference of `tip_from_base`, and
    /// its inverse.
    #[test]
    fn inverse_pose_twist_matches_the_motion_of_the_inverse_pose() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/control/urdf/kr210l150.urdf");
        let chain =
            vservo_control::load_urdf_chain(std::path::Path::new(urdf), "base_link", "tool0")
                .unwrap();
        let q = DVector::from_vec(vec![0.2, -0.4, 0.6, 0.3, 1.2, -0.5]);
        let qd = DVector::from_vec(vec![0.1, -0.2, 0.15, 0.3, -0.1, 0.2]);
        let h = 1e-6;
        let t0 = chain.forward(&q).unwrap();
        let t1 = chain.forward(&(&q + &qd * h)).unwrap();
        let tw = chain.jacobian(&q).unwrap() * &qd;
        let tw = Vector6::from_iterator(tw.iter().copied());
        let inv = inverse_pose_twist(&t0, &tw);
        // A point x of the base seen from the tip: d(T'x)/dt = v' + ω' × (R' x).
        let x = Vector3::new(1.1, -0.3, 0.7);
        let p0 = t0.inverse() * nalgebra::Point3::from(x);
        let p1 = t1.inverse() * nalgebra::Point3::from(x);
        let fd = (p1 - p0) / h;
        let w2 = inv.fixed_rows::<3>(3).into_owned();
        let pred = inv.fixed_rows::<3>(0).into_owned() + w2.cross(&(t0.inverse().rotation * x));
        assert!((fd - pred).norm() < 1e-5, "{fd} vs {pred}");
        let back = tip_twist_of_inverse(&t0, &inv);
        assert!((back - tw).norm() < 1e-12);
    }

    /// Closed loop on projected points (no images): the KR210 with a camera on its flange and a
    /// tag fixed on the table; the law starts from intrinsics 10 % off and a hand-eye guess
    /// 20 mm / 5 deg off, and drives the corners to the goal the true camera sees from starts
    /// 40 mm / 10 deg away. Tuning seeds of the eye-in-hand law: these two starts (the
    /// virtual-cell test uses other, seeded ones).
    #[test]
    // 1.5708 rad: the example cell's start joint as its file gives it, not π/2.
    #[allow(clippy::approx_constant)]
    fn uncalibrated_eye_in_hand_converges_on_projected_points_from_a_wrong_calibration() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/control/urdf/kr210l150.urdf");
        let chain =
            vservo_control::load_urdf_chain(std::path::Path::new(urdf), "base_link", "tool0")
                .unwrap();
        let cam_true = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
        let tip_from_cam_true = Isometry3::identity();
        let cam_coarse = Camera::new(660.0, 540.0, 330.0, 230.0, 640, 480).unwrap();
        let tip_from_cam_coarse = pose_from_row(&[0.012, -0.016, 0.0, 0.0617, -0.0617, 0.0]);
        let q_ref = DVector::from_vec(vec![0.0, -0.5, 0.5, 0.0, 1.5708, 0.0]);
        let cam_goal_from_target = pose_from_row(&[0.02, -0.01, 0.35, 0.0, 0.0, 0.3]);
        // The tag 0.4 m below the camera at the reference joints; the goal 0.35 m in front.
        let base_from_target = chain.forward(&q_ref).unwrap()
            * tip_from_cam_true
            * pose_from_row(&[0.0, 0.0, 0.4, 0.0, 0.0, 0.0]);
        let tag: Vec<nalgebra::Point3<f64>> = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
            .iter()
            .map(|(a, b)| nalgebra::Point3::new(0.05 * a, 0.05 * b, 0.0))
            .collect();
        let project = |q: &DVector<f64>| -> Vec<ImagePoint> {
            let cam_from_base = (chain.forward(q).unwrap() * tip_from_cam_true).inverse();
            tag.iter()
                .map(|p| {
                    cam_true
                        .project(&(cam_from_base * (base_from_target * p)))
                        .unwrap()
                        .pixel
                })
                .collect()
        };
        let desired: Vec<ImagePoint> = tag
            .iter()
            .map(|p| cam_true.project(&(cam_goal_from_target * p)).unwrap().pixel)
            .collect();
        let goal_tip =
            base_from_target * cam_goal_from_target.inverse() * tip_from_cam_true.inverse();
        for (k, offset) in [
            [0.03, -0.02, 0.015, 0.1, 0.08, -0.12],
            [-0.025, 0.03, -0.02, -0.12, 0.05, 0.15],
        ]
        .iter()
        .enumerate()
        {
            let start = goal_tip * pose_from_row(offset);
            for control in [
                UncalibratedControl::PseudoInverse,
                UncalibratedControl::Paper,
            ] {
                let mut q =
                    vservo_control::solve_ik(&chain, &start, &q_ref, &Default::default()).unwrap();
                let mut law = UncalibratedLaw::eye_in_hand(
                    &cam_coarse,
                    &tip_from_cam_coarse,
                    &tag,
                    desired.clone(),
                    UncalibratedOptions {
                        control,
                        ..UncalibratedOptions::eye_in_hand()
                    },
                    vservo_control::IbvsOptions::default(),
                )
                .unwrap();
                let (first, last) = closed_loop(&mut law, &chain, &mut q, &project);
                eprintln!("eye-in-hand start {k} {control:?}: {first:.2} px -> {last:.4} px");
                assert!(first > 30.0, "start {k}: {first}");
                match control {
                    UncalibratedControl::PseudoInverse => {
                        assert!(
                            last < 0.01,
                            "start {k}: {last} px after 30 s (from {first})"
                        )
                    }
                    UncalibratedControl::Paper => {
                        assert!(
                            last < first / 4.0,
                            "start {k}: {last} px after 30 s (from {first})"
                        )
                    }
                }
            }
        }
    }

    /// Closed loop on projected points (no images): the SDA5F right arm holds the marker plate
    /// under a fixed camera; the law starts from intrinsics 10 % off and a hand-eye guess 20 mm /
    /// 5 deg off and drives the markers to the goal the true camera sees, from a start 40 mm /
    /// 10 deg away. Tuning seeds of the law: these starts.
    #[test]
    fn uncalibrated_eye_to_hand_converges_on_projected_points_from_a_wrong_calibration() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/control/urdf/sda5f.urdf");
        let chain = vservo_control::load_urdf_chain(
            std::path::Path::new(urdf),
            "torso_link_b1",
            "arm_right_link_tool0",
        )
        .unwrap();
        let cam_true = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
        let base_from_cam_true =
            pose_from_row(&[0.417664, -0.232029, 0.7604, 0.0, std::f64::consts::PI, 0.0]);
        let cam_coarse = Camera::new(660.0, 540.0, 330.0, 230.0, 640, 480).unwrap();
        let base_from_cam_coarse =
            base_from_cam_true * pose_from_row(&[0.012, -0.016, 0.0, 0.05, -0.06, 0.0]);
        let tool_from_plate = pose_from_row(&[0.0, 0.0, 0.0, std::f64::consts::PI, 0.0, 0.0]);
        let layout: Vec<Vector3<f64>> = vservo_datasets::marker_layout_m(0.03)
            .iter()
            .map(|p| (tool_from_plate * p).coords)
            .collect();
        let q_goal = DVector::from_vec(vec![
            -0.1795, 0.9553, 1.1365, -0.5313, -0.4587, -1.5143, 0.6482,
        ]);
        let project = |q: &DVector<f64>| -> Vec<ImagePoint> {
            let base_from_ee = chain.forward(q).unwrap();
            layout
                .iter()
                .map(|x| {
                    let p =
                        base_from_cam_true.inverse() * (base_from_ee * nalgebra::Point3::from(*x));
                    cam_true.project(&p).unwrap().pixel
                })
                .collect()
        };
        let desired = project(&q_goal);
        let goal_pose = chain.forward(&q_goal).unwrap();
        for (k, offset) in [
            [0.03, -0.02, 0.015, 0.1, 0.08, -0.12],
            [-0.025, 0.03, -0.02, -0.12, 0.05, 0.15],
        ]
        .iter()
        .enumerate()
        {
            let start = goal_pose * pose_from_row(offset);
            for control in [
                UncalibratedControl::PseudoInverse,
                UncalibratedControl::Paper,
            ] {
                let mut q =
                    vservo_control::solve_ik(&chain, &start, &q_goal, &Default::default()).unwrap();
                let mut law = UncalibratedLaw::new(
                    &cam_coarse,
                    &base_from_cam_coarse.inverse(),
                    &layout,
                    desired.clone(),
                    UncalibratedOptions {
                        control,
                        ..UncalibratedOptions::default()
                    },
                    vservo_control::IbvsOptions::default(),
                )
                .unwrap();
                let (first, last) = closed_loop(&mut law, &chain, &mut q, &project);
                assert!(first > 30.0, "start {k}: {first}");
                match control {
                    // Measured: under 0.01 px within 9 s.
                    UncalibratedControl::PseudoInverse => {
                        assert!(
                            last < 0.01,
                            "start {k}: {last} px after 30 s (from {first})"
                        )
                    }
                    // The transpose law of Eq. 12: fast at first, then slow along the tilts
                    // (measured 6-8 px after 30 s).
                    UncalibratedControl::Paper => {
                        assert!(
                            last < first / 4.0,
                            "start {k}: {last} px after 30 s (from {first})"
                        )
                    }
                }
            }
        }
    }
}
