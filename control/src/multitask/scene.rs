//! A reference scene of step 2 without images, for tests, benches and examples: the SDA5F right
//! arm holding a plug along its tool z, a still socket aligned with the plug at `q_goal`, a fixed
//! head camera and a mobile camera on the forearm link of joint 4 (U). Features come from
//! projecting the object models ([`ObjectModel::observe`]), not from images.

use nalgebra::{DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::Camera;

use crate::error::Result;
use crate::ik::{solve_ik, IkOptions};
use crate::kinematics::{rpy_isometry, SerialChain};
use crate::multitask::jacobian::{MobileCameraMount, MultiTaskCameras, MultiTaskFeatures};
use crate::multitask::model::ObjectModel;
use crate::sda5f::right_arm;
use crate::view::look_at;

/// End-effector to plug terminal point, metres (section 6.2: 245 mm).
pub const PLUG_TERMINAL_M: f64 = 0.245;
/// End-effector to socket terminal point, metres (section 6.2: 252 mm).
pub const SOCKET_TERMINAL_M: f64 = 0.252;
/// Distance of the tip mark from the object axis, metres.
pub const TIP_RADIUS_M: f64 = 0.012;
/// Length of the visible object body ending at the terminal point, metres.
pub const BODY_M: f64 = 0.08;

/// The reference scene (see the module doc).
#[derive(Debug, Clone)]
pub struct Scene {
    /// The SDA5F right arm.
    pub chain: SerialChain,
    /// Fixed and mobile cameras.
    pub cameras: MultiTaskCameras,
    /// The plug, in the right tool frame.
    pub plug: ObjectModel,
    /// The socket, in its own frame.
    pub socket: ObjectModel,
    /// Pose of the socket frame in the base frame (still).
    pub base_from_socket: Isometry3<f64>,
    /// Joint positions where plug and socket are aligned, radians.
    pub q_goal: DVector<f64>,
}

impl Default for Scene {
    fn default() -> Self {
        Self::new()
    }
}

impl Scene {
    /// Build the scene. Its inputs are constants checked by the tests, hence the `expect`s.
    pub fn new() -> Self {
        let chain = right_arm(0.0);
        let seed = DVector::from_vec(vec![-0.775, -0.76, 1.148, -1.03, -1.34, -1.247, -1.137]);
        let deg = |d: f64| d.to_radians();
        let taught = rpy_isometry([0.45, -0.20, 1.10], [deg(-90.0), 0.0, deg(-30.0)]);
        let q_goal = solve_ik(&chain, &taught, &seed, &IkOptions::default())
            .expect("the reference pose is reachable");
        let base_from_tool = chain.forward(&q_goal).expect("FK of a valid q");
        // socket: its axis opposite to the plug's, terminal points and tip marks coincide
        let tool_from_socket = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, PLUG_TERMINAL_M + SOCKET_TERMINAL_M),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let base_from_socket = base_from_tool * tool_from_socket;
        let plug = ObjectModel::along_z(PLUG_TERMINAL_M - BODY_M, PLUG_TERMINAL_M, TIP_RADIUS_M);
        let socket =
            ObjectModel::along_z(SOCKET_TERMINAL_M - BODY_M, SOCKET_TERMINAL_M, TIP_RADIUS_M);
        let fixed = Camera::from_hfov(65.0, 640, 480).expect("valid camera");
        let fixed_cam_from_base = look_at(
            Point3::new(0.05, 0.0, 1.50),
            Point3::new(0.50, 0.0, 1.08),
            Vector3::z(),
        )
        .expect("distinct eye and target");
        let link_index = 3;
        let base_from_link = chain.link_poses(&q_goal).expect("FK of a valid q")[link_index];
        let terminal = base_from_tool * Point3::new(0.0, 0.0, PLUG_TERMINAL_M);
        // a bracket on the forearm holds the camera 0.35 m above the wrist (at q_goal)
        let eye = Point3::new(0.36, -0.38, 1.45);
        let base_from_cam = look_at(eye, terminal, Vector3::z())
            .expect("distinct eye and target")
            .inverse();
        let mobile_mount = MobileCameraMount {
            link_index,
            link_from_cam: base_from_link.inverse() * base_from_cam,
        };
        Self {
            chain,
            cameras: MultiTaskCameras {
                fixed,
                fixed_cam_from_base,
                mobile: Camera::from_hfov(70.0, 640, 480).expect("valid camera"),
                mobile_mount,
            },
            plug,
            socket,
            base_from_socket,
            q_goal,
        }
    }

    /// The four feature sets at `q`, by projection of the models.
    pub fn features(&self, q: &DVector<f64>) -> Result<MultiTaskFeatures> {
        let base_from_tool = self.chain.forward(q)?;
        let m_from_base = self
            .cameras
            .mobile_mount
            .base_from_cam(&self.chain, q)?
            .inverse();
        let f_from_base = self.cameras.fixed_cam_from_base;
        Ok(MultiTaskFeatures {
            plug_mobile: self
                .plug
                .observe(&self.cameras.mobile, &(m_from_base * base_from_tool))?,
            socket_mobile: self
                .socket
                .observe(&self.cameras.mobile, &(m_from_base * self.base_from_socket))?,
            plug_fixed: self
                .plug
                .observe(&self.cameras.fixed, &(f_from_base * base_from_tool))?,
            socket_fixed: self
                .socket
                .observe(&self.cameras.fixed, &(f_from_base * self.base_from_socket))?,
        })
    }

    /// True when the twelve points are inside both images with a margin.
    pub fn in_view(&self, q: &DVector<f64>, margin_px: f64) -> bool {
        match self.features(q) {
            Ok(f) => {
                let inside = |cam: &Camera, o: &crate::multitask::line::ObjectFeatureSet| {
                    [o.c, o.t, o.n].iter().all(|p| cam.contains(p, margin_px))
                };
                inside(&self.cameras.mobile, &f.plug_mobile)
                    && inside(&self.cameras.mobile, &f.socket_mobile)
                    && inside(&self.cameras.fixed, &f.plug_fixed)
                    && inside(&self.cameras.fixed, &f.socket_fixed)
            }
            Err(_) => false,
        }
    }
}

#[cfg(test)]
/// Central differences (h = 1e-6 rad) of a vector function of `q`.
pub(crate) fn fd_in_q(
    q: &DVector<f64>,
    m: usize,
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
) -> nalgebra::DMatrix<f64> {
    let h = 1e-6;
    let mut out = nalgebra::DMatrix::zeros(m, q.len());
    for i in 0..q.len() {
        let mut qp = q.clone();
        let mut qm = q.clone();
        qp[i] += h;
        qm[i] -= h;
        out.set_column(i, &((f(&qp) - f(&qm)) / (2.0 * h)));
    }
    out
}

#[cfg(test)]
/// The values `(ρ, θ, k, n_u, n_v)` of `obj` in the representation aligned to `reference`, θ
/// unwrapped around `reference.theta_rad` (for finite differences).
pub(crate) fn aligned_values(
    obj: &crate::multitask::line::ObjectFeatureSet,
    reference: &crate::multitask::line::ObjectFeatureSet,
) -> DVector<f64> {
    let a = obj.aligned_to(reference);
    let mut v = a.values();
    v[1] = reference.theta_rad
        + crate::multitask::line::wrap_angle_rad(a.theta_rad - reference.theta_rad);
    DVector::from_iterator(5, v.iter().copied())
}

#[cfg(test)]
/// Joint positions around `q_goal` (seeded), offsets up to `amplitude_rad` per joint.
pub(crate) fn q_near_goal(scene: &Scene, seed: u64, amplitude_rad: f64) -> DVector<f64> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    DVector::from_iterator(
        7,
        scene
            .q_goal
            .iter()
            .map(|&x| x + rng.gen_range(-amplitude_rad..amplitude_rad)),
    )
}
