//! The rendered peg-in-hole world: KR210 on a rotation plate, the rod, the magazine camera.

#[allow(unused_imports)]
use super::*;
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::{
    DVector, Isometry3, Matrix3x4, Point3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use vservo_calib::Camera;
use vservo_control::kinematics::SerialChain;
use vservo_control::uncalibrated::{projection_matrix, AlignmentTargets};
use vservo_control::{kr210, solve_ik, IkOptions};
use vservo_datasets::{
    render, rod_cam_from_world, rod_camera, rod_scene, FramePoses, RenderOptions, ROD_FRAME,
    ROD_LENGTH_M,
};
use vservo_vision::{Frame, FrameImage, RodParams, RodTracker, Tracked};

/// The fixed geometry of the scene: camera, robot placement, taught joint positions.
pub struct PegInHoleWorld {
    /// The scenario.
    pub scenario: PegInHoleScenario,
    /// The camera.
    pub camera: Camera,
    /// `cam_from_world`.
    pub cam_from_world: Isometry3<f64>,
    /// The KR210 with its nominal tool at the rod tip (the rod frame: +z into the rod): the
    /// robot's kinematic model, which the simulated robot also moves by (no kinematic error is
    /// simulated). The true rod of a trial is off this tool by the trial's tool error.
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

pub(super) fn ik_multi(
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

    pub(super) fn render_frame(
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
pub(super) fn luma_table() -> &'static [u8] {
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

/// The position of the rod tip at `O_m` seen by the camera, pixels (for tests).
pub fn om_tip_px(world: &PegInHoleWorld) -> Option<Vector2<f64>> {
    let p = world.cam_from_world * world.world_from_om * Point3::origin();
    world.camera.project(&p).map(|pr| to_v2(&pr.pixel))
}
