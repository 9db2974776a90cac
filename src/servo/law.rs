//! The control law of `vservo servo` for an eye-in-hand camera on an AprilTag: four corner points,
//! the classic IBVS `q̇ = −λ J⁺ e` with `e = s − s*` in pixels and `J = L_s W J_tip`, where
//! `L_s` (8 × 6) stacks the pixel interaction matrices of the corners
//! ([`vservo_control::point_interaction_px`]), `W` maps the tip twist (base axes, at the tip) to
//! the camera twist (camera axes, at the camera) through the hand-eye pose, and `J_tip` is the
//! URDF chain's Jacobian. Joint-limit avoidance and speed scaling are
//! [`vservo_control::ibvs_step`]'s. Only the task's models are used: the camera model, the
//! hand-eye pose, the tag size and the nominal chain.

use anyhow::{bail, Context, Result};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, UnitQuaternion};
use vservo_calib::opencv::LIBRARY_CORNER_TO_PRINTED;
use vservo_calib::{twist_transform, Camera, ImagePoint, Pattern};
use vservo_control::{ibvs_step, point_interaction_px, IbvsOptions, SerialChain};

use super::task::{DepthMode, Gain};

/// The tag's corners in its frame (centre, x along its columns, y down its rows, z into the
/// sheet), in the order the detector returns them (library corner `i` is printed corner
/// [`LIBRARY_CORNER_TO_PRINTED`]`[i]` of [`Pattern::object_points_m`] of a 1 × 1 tag grid).
pub fn tag_corners_m(size_m: f64, family: vservo_calib::TagFamily, id: u32) -> Vec<Point3<f64>> {
    let grid = Pattern::AprilTagGrid {
        cols: 1,
        rows: 1,
        tag_m: size_m,
        spacing_m: 0.25 * size_m,
        family,
        start_id: id,
    };
    let printed = grid.object_points_m();
    LIBRARY_CORNER_TO_PRINTED
        .iter()
        .map(|&k| {
            let p = printed[k];
            Point3::new(p.x - 0.5 * size_m, p.y - 0.5 * size_m, p.z)
        })
        .collect()
}

/// The corners (pixels) and depths (m) of the tag at `cam_from_target`, by the model camera.
pub fn project_corners(
    camera: &Camera,
    cam_from_target: &Isometry3<f64>,
    corners_m: &[Point3<f64>],
) -> Result<(Vec<ImagePoint>, Vec<f64>)> {
    let mut px = Vec::new();
    let mut z = Vec::new();
    for c in corners_m {
        let p = cam_from_target * c;
        let proj = camera
            .project(&p)
            .context("a tag corner of the goal pose is behind the camera")?;
        px.push(proj.pixel);
        z.push(p.z);
    }
    Ok((px, z))
}

/// One step's result.
#[derive(Debug, Clone)]
pub struct LawStep {
    /// Joint velocities, rad/s.
    pub qdot_rad_s: DVector<f64>,
    /// Mean distance of the corners to their goal, px.
    pub mean_error_px: f64,
    /// Norm of the stacked error, px.
    pub error_norm_px: f64,
    /// The gain used.
    pub gain: f64,
}

/// The law's settings.
#[derive(Debug, Clone)]
pub struct EyeInHandLaw {
    /// Model camera.
    pub camera: Camera,
    /// Hand-eye pose.
    pub tip_from_cam: Isometry3<f64>,
    /// Desired corners, px.
    pub desired_px: Vec<ImagePoint>,
    /// Desired depths, m.
    pub desired_depth_m: Vec<f64>,
    /// Gain.
    pub gain: Gain,
    /// Depths of the interaction matrix.
    pub depth: DepthMode,
    /// Joint-limit avoidance and speed scaling.
    pub ibvs: IbvsOptions,
}

impl EyeInHandLaw {
    /// The command at joints `q` for the measured corners `s_px` at depths `depth_m` (from the
    /// tag pose the model camera estimates).
    pub fn step(
        &self,
        chain: &SerialChain,
        q: &DVector<f64>,
        s_px: &[ImagePoint],
        depth_m: &[f64],
    ) -> Result<LawStep> {
        let n = self.desired_px.len();
        check_measurement(s_px, depth_m, n)?;
        let (e, mean) = error_px(s_px, &self.desired_px);
        let stack = |pts: &[ImagePoint], zs: &[f64]| -> Result<DMatrix<f64>> {
            let mut l = DMatrix::zeros(2 * n, 6);
            for i in 0..n {
                let li = point_interaction_px(&self.camera, pts[i], zs[i])?;
                l.view_mut((2 * i, 0), (2, 6)).copy_from(&li);
            }
            Ok(l)
        };
        let l = match self.depth {
            DepthMode::Current => stack(s_px, depth_m)?,
            DepthMode::Desired => stack(&self.desired_px, &self.desired_depth_m)?,
            DepthMode::Mean => {
                (stack(s_px, depth_m)? + stack(&self.desired_px, &self.desired_depth_m)?) * 0.5
            }
        };
        // Tip twist (base axes, at the tip origin) -> camera twist (camera axes, at the camera).
        let base_from_tip = chain.forward(q)?;
        let tip_axes_at_tip = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            base_from_tip.rotation.inverse() * UnitQuaternion::identity(),
        );
        let cam_from_base_axes_at_tip = self.tip_from_cam.inverse() * tip_axes_at_tip;
        let w = twist_transform(&cam_from_base_axes_at_tip);
        let j_tip = chain.jacobian(q)?;
        let j_cam = w * j_tip;
        let jac = &l * DMatrix::from_iterator(6, j_cam.ncols(), j_cam.iter().copied());
        finish_step(&jac, &e, mean, q, chain, self.gain, &self.ibvs)
    }
}

/// The law for a fixed camera looking at points the robot holds (eye-to-hand):
/// `q̇ = −λ J⁺ e` with `J = −L_s W J'` of [`vservo_control::eye_to_hand_point_jacobian`]
/// (dual-arm-multicamera-ibvs Eq. 18-23), from the hand-eye pose `base_from_cam` the task gives
/// and the points' measured depths. Joint-limit avoidance and speed scaling as
/// [`EyeInHandLaw`].
#[derive(Debug, Clone)]
pub struct EyeToHandLaw {
    /// Model camera.
    pub camera: Camera,
    /// Hand-eye pose (the camera in the chain's base frame).
    pub base_from_cam: Isometry3<f64>,
    /// Desired points, px.
    pub desired_px: Vec<ImagePoint>,
    /// Desired depths, m.
    pub desired_depth_m: Vec<f64>,
    /// Gain.
    pub gain: Gain,
    /// Depths of the interaction matrix.
    pub depth: DepthMode,
    /// Joint-limit avoidance and speed scaling.
    pub ibvs: IbvsOptions,
}

impl EyeToHandLaw {
    /// The command at joints `q` for the measured points `s_px` at depths `depth_m`.
    pub fn step(
        &self,
        chain: &SerialChain,
        q: &DVector<f64>,
        s_px: &[ImagePoint],
        depth_m: &[f64],
    ) -> Result<LawStep> {
        check_measurement(s_px, depth_m, self.desired_px.len())?;
        let (e, mean) = error_px(s_px, &self.desired_px);
        let base_from_tool = chain.forward(q)?;
        let j_tool = chain.jacobian(q)?;
        let cam_from_base = self.base_from_cam.inverse();
        let stack = |pts: &[ImagePoint], zs: &[f64]| -> Result<DMatrix<f64>> {
            let points: Vec<(ImagePoint, f64)> =
                pts.iter().copied().zip(zs.iter().copied()).collect();
            Ok(vservo_control::eye_to_hand_point_jacobian(
                &self.camera,
                &cam_from_base,
                &j_tool,
                &base_from_tool,
                &points,
            )?)
        };
        let jac = match self.depth {
            DepthMode::Current => stack(s_px, depth_m)?,
            DepthMode::Desired => stack(&self.desired_px, &self.desired_depth_m)?,
            DepthMode::Mean => {
                (stack(s_px, depth_m)? + stack(&self.desired_px, &self.desired_depth_m)?) * 0.5
            }
        };
        finish_step(&jac, &e, mean, q, chain, self.gain, &self.ibvs)
    }
}

/// `n` finite points with positive, finite depths.
fn check_measurement(s_px: &[ImagePoint], depth_m: &[f64], n: usize) -> Result<()> {
    if s_px.len() != n || depth_m.len() != n {
        bail!("{} points measured, {} expected", s_px.len(), n);
    }
    if s_px.iter().any(|p| !p.is_finite()) || depth_m.iter().any(|z| !(z.is_finite() && *z > 0.0)) {
        bail!("a measured point or depth is not finite");
    }
    Ok(())
}

/// `e = s − s*` (stacked u, v) and the mean point distance, px.
fn error_px(s_px: &[ImagePoint], desired: &[ImagePoint]) -> (DVector<f64>, f64) {
    let n = desired.len();
    let mut e = DVector::zeros(2 * n);
    let mut mean = 0.0;
    for i in 0..n {
        e[2 * i] = s_px[i].u_px - desired[i].u_px;
        e[2 * i + 1] = s_px[i].v_px - desired[i].v_px;
        mean += e[2 * i].hypot(e[2 * i + 1]) / n as f64;
    }
    (e, mean)
}

/// One IBVS step on the task Jacobian `jac` (joint-limit avoidance, speed scaling).
fn finish_step(
    jac: &DMatrix<f64>,
    e: &DVector<f64>,
    mean: f64,
    q: &DVector<f64>,
    chain: &SerialChain,
    gain: Gain,
    ibvs: &IbvsOptions,
) -> Result<LawStep> {
    let norm = e.norm();
    let lambda = gain.at(norm);
    let opts = IbvsOptions {
        gain_lambda: lambda,
        ..*ibvs
    };
    let cmd = ibvs_step(jac, e, q, chain, &opts)?;
    if cmd.qdot_rad_s.iter().any(|v| !v.is_finite()) {
        bail!("the law produced a non-finite command");
    }
    Ok(LawStep {
        qdot_rad_s: cmd.qdot_rad_s,
        mean_error_px: mean,
        error_norm_px: norm,
        gain: lambda,
    })
}

/// The law of a task: eye-in-hand or eye-to-hand.
#[derive(Debug, Clone)]
pub enum ServoLaw {
    /// Camera on the tip.
    EyeInHand(EyeInHandLaw),
    /// Fixed camera, target on the tip.
    EyeToHand(EyeToHandLaw),
    /// Adaptive, from a coarse calibration ([`super::uncalibrated`]): fixed camera and target on
    /// the tip, or camera on the tip and fixed target.
    Uncalibrated(Box<super::uncalibrated::UncalibratedLaw>),
}

impl ServoLaw {
    /// One step (see the laws) at joints `q`, for a frame taken at `t_s` (seconds, any origin)
    /// when the joints were `q_seen` (the adaptive law's estimates use the pair).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        chain: &SerialChain,
        q: &DVector<f64>,
        q_seen: &DVector<f64>,
        s_px: &[ImagePoint],
        depth_m: &[f64],
        t_s: f64,
    ) -> Result<LawStep> {
        match self {
            ServoLaw::EyeInHand(l) => l.step(chain, q, s_px, depth_m),
            ServoLaw::EyeToHand(l) => l.step(chain, q, s_px, depth_m),
            ServoLaw::Uncalibrated(l) => l.step(chain, q, q_seen, s_px, t_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::pose_row::pose_from_row;
    use vservo_calib::TagFamily;

    #[test]
    fn adaptive_gain_runs_from_zero_to_infinity_with_the_given_slope() {
        for (zero, inf) in [(4.0, 1.0), (0.3, 1.5)] {
            let g = Gain::Adaptive {
                zero,
                inf,
                slope: 0.2,
            };
            assert!((g.at(0.0) - zero).abs() < 1e-12);
            assert!((g.at(1e6) - inf).abs() < 1e-9);
            let slope = (g.at(1e-6) - g.at(0.0)) / 1e-6;
            assert!((slope.abs() - 0.2).abs() < 1e-4, "{slope}");
            assert_eq!(slope < 0.0, zero > inf);
        }
        // ViSP's form for λ0 > λ∞.
        let (l0, li, s) = (4.0f64, 1.0f64, 30.0f64);
        let x = 0.05f64;
        let visp = (l0 - li) * (-s * x / (l0 - li)).exp() + li;
        assert!(
            (Gain::Adaptive {
                zero: l0,
                inf: li,
                slope: s
            }
            .at(x)
                - visp)
                .abs()
                < 1e-12
        );
    }

    /// The law on projected corners (no image): a KR210 with a flange camera converges on a tag
    /// from about 45 mm / 12 deg away, with each depth mode.
    #[test]
    // 1.5708 rad: the example cell's start joint as its file gives it, not π/2.
    #[allow(clippy::approx_constant)]
    fn eye_in_hand_ibvs_converges_on_projected_corners() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/control/urdf/kr210l150.urdf");
        let chain =
            vservo_control::load_urdf_chain(std::path::Path::new(urdf), "base_link", "tool0")
                .unwrap();
        let camera = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
        let tip_from_cam = pose_from_row(&[0.01, -0.02, 0.05, 0.0, 0.0, 0.3]);
        let corners = tag_corners_m(0.1, TagFamily::Tag36h11, 0);
        let goal = pose_from_row(&[0.0, 0.0, 0.35, 0.0, 0.0, 0.0]);
        let (desired_px, desired_depth_m) = project_corners(&camera, &goal, &corners).unwrap();
        let q_ref = DVector::from_vec(vec![0.0, -0.5, 0.5, 0.0, 1.5708, 0.0]);
        let world_from_cam_goal = chain.forward(&q_ref).unwrap() * tip_from_cam;
        let world_from_target = world_from_cam_goal * goal;
        let start = world_from_cam_goal * pose_from_row(&[0.03, -0.02, 0.025, 0.15, -0.12, 0.1]);
        let q0 = vservo_control::solve_ik(
            &chain,
            &(start * tip_from_cam.inverse()),
            &q_ref,
            &Default::default(),
        )
        .unwrap();
        for depth in [DepthMode::Current, DepthMode::Desired, DepthMode::Mean] {
            let law = EyeInHandLaw {
                camera: camera.clone(),
                tip_from_cam,
                desired_px: desired_px.clone(),
                desired_depth_m: desired_depth_m.clone(),
                gain: Gain::Constant(1.0),
                depth,
                ibvs: IbvsOptions::default(),
            };
            let mut q = q0.clone();
            let mut first = None;
            let mut last = f64::NAN;
            for _ in 0..600 {
                let cam_from_target =
                    (chain.forward(&q).unwrap() * tip_from_cam).inverse() * world_from_target;
                let (s, z) = project_corners(&camera, &cam_from_target, &corners).unwrap();
                let step = law.step(&chain, &q, &s, &z).unwrap();
                first.get_or_insert(step.mean_error_px);
                last = step.mean_error_px;
                q += step.qdot_rad_s * 0.02;
            }
            assert!(first.unwrap() > 30.0, "{first:?}");
            assert!(
                last < 0.01,
                "{depth:?}: {last} px after 12 s (from {first:?})"
            );
        }
    }
}
