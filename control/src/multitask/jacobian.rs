//! Feature derivatives in the fixed and the mobile camera and the multi-task Jacobian `J_Rs2`
//! (Eq. 29, 33-37 and 40 of dual-arm-multicamera-ibvs).
//!
//! # Conventions
//!
//! * Twists are `[v; ω]`, linear first. `J'_R` is the plug's (right tool's) twist referenced at
//!   the **base origin** (as in [`crate::eye_to_hand`]): `J' = [J_v − [ω]× p_tool; J_ω]`, so that
//!   `W_B^X = twist_transform(x_from_base)` (Eq. 20) maps it to the twist in camera X at X's
//!   origin. The plug is rigid on the tool, so the tool Jacobian is the plug's.
//! * Fixed camera F (Eq. 36): `ṡ_F = −L_F W_B^F J'_R q̇`.
//! * Mobile camera M on link `link_index` of the arm (Eq. 33-34): `ṡ_M = L_M (v^M − v_R^M)` with
//!   `v^M = J_M q̇` the camera's own twist in M at M's origin ([`MobileCameraMount::twist_jacobian_cam`],
//!   from [`crate::SerialChain::link_jacobian`]) and `v_R^M = W_B^M(q) J'_R q̇` the plug's twist
//!   in M at M's origin. The columns of the joints before the camera's link cancel (camera and
//!   plug move together), so the plug moves in the mobile image only through the later joints.
//! * Desired features in M: the socket is still, but M moves, so `ṡ*_M = L*_M v^M`. The paper's
//!   `J_Rs2` (Eq. 40) treats `s*` as constant ([`MobileDesired::Constant`]); the exact error
//!   derivative `ė_M = L_M (v^M − v_R^M) − L*_M v^M` is [`MobileDesired::Moving`]. The fixed
//!   camera's desired features are constant (socket and F still).
//! * Rows of the 10-vector error and of `J_Rs2` (Eq. 29, 40): `0-1` co-planar M (ρ, θ of the plug
//!   in M), `2-3` co-linear F (ρ, θ in F), `4-6` co-point M (k, n_u, n_v in M), `7-9` co-point F
//!   (k, n_u, n_v in F). The plug's features are taken in the line representation aligned to the
//!   socket's ([`ObjectFeatureSet::aligned_to`]) for both the error and the Jacobian.
//! * Eq. 40 prints `ṡ = A J_Rs2 q̇`; the `A` belongs to the left side (`A ṡ = A J_Rs2 q̇`, i.e.
//!   `ė_A = A J q̇`, Eq. 32). Here `J_Rs2` is returned without `A` ([`crate::multitask::ActiveMatrix`]
//!   applies it).

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Vector6};
use serde::{Deserialize, Serialize};
use vservo_calib::{twist_at_origin, twist_transform, Camera};

use crate::error::{check_finite, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::multitask::line::ObjectFeatureSet;

/// Number of rows of the multi-task error and Jacobian (Eq. 29, 40).
pub const MULTITASK_ROWS: usize = 10;

/// A camera rigidly mounted on an intermediate link of the arm (the paper's mobile camera on the
/// right forearm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MobileCameraMount {
    /// Index into [`SerialChain::link_poses`] of the link carrying the camera (`i` = the frame of
    /// joint `i`, 0-based; e.g. 3 = joint 4 U of the SDA5F, the forearm before the R roll).
    pub link_index: usize,
    /// The camera frame (x right, y down, z forward) in that link's frame.
    pub link_from_cam: Isometry3<f64>,
}

impl MobileCameraMount {
    /// `base_from_cam(q)` = `link_poses(q)[link_index] · link_from_cam`. Fails on a bad `q` or
    /// link index.
    pub fn base_from_cam(&self, chain: &SerialChain, q: &DVector<f64>) -> Result<Isometry3<f64>> {
        let poses = chain.link_poses(q)?;
        let link = poses
            .get(self.link_index)
            .ok_or_else(|| ControlError::InvalidInput {
                what: "mobile camera link_index".into(),
                problem: format!(
                    "{} exceeds the chain's {} joints",
                    self.link_index,
                    chain.dof()
                ),
            })?;
        Ok(link * self.link_from_cam)
    }

    /// `J_M` (6 × dof): the camera's twist `v^M = J_M q̇` expressed in the camera frame at its
    /// origin (Eq. 33), the rotated [`SerialChain::link_jacobian`] of the camera origin.
    pub fn twist_jacobian_cam(
        &self,
        chain: &SerialChain,
        q: &DVector<f64>,
    ) -> Result<Matrix6xX<f64>> {
        let jac_base = chain.link_jacobian(q, self.link_index, &self.link_from_cam)?;
        let cam_from_base_rot = self.base_from_cam(chain, q)?.rotation.inverse();
        let r = cam_from_base_rot.to_rotation_matrix().into_inner();
        let mut jac = Matrix6xX::zeros(chain.dof());
        jac.fixed_rows_mut::<3>(0)
            .copy_from(&(r * jac_base.fixed_rows::<3>(0)));
        jac.fixed_rows_mut::<3>(3)
            .copy_from(&(r * jac_base.fixed_rows::<3>(3)));
        Ok(jac)
    }
}

/// The two cameras of step 2: the fixed (head) camera F and the mobile camera M on the arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiTaskCameras {
    /// Fixed camera intrinsics.
    pub fixed: Camera,
    /// Pose of the fixed camera, F from base.
    pub fixed_cam_from_base: Isometry3<f64>,
    /// Mobile camera intrinsics.
    pub mobile: Camera,
    /// Where the mobile camera is mounted.
    pub mobile_mount: MobileCameraMount,
}

/// How the mobile camera's desired features (the socket seen by the moving camera M) enter the
/// error derivative.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MobileDesired {
    /// As the paper's Eq. 40: `s*_M` treated as constant, `ė_M = L_M (J_M − W_B^M J'_R) q̇`.
    Constant,
    /// Exact: `ė_M = (L_M (J_M − W_B^M J'_R) − L*_M J_M) q̇` (the socket moves in M as M moves).
    #[default]
    Moving,
}

/// The measured features of step 2 (section 4.2 of dual-arm-multicamera-ibvs): the plug (current,
/// `s`) and the socket (desired, `s*`) in both cameras.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MultiTaskFeatures {
    /// The plug in the mobile camera.
    pub plug_mobile: ObjectFeatureSet,
    /// The socket in the mobile camera (desired features of co-planar and co-point M).
    pub socket_mobile: ObjectFeatureSet,
    /// The plug in the fixed camera.
    pub plug_fixed: ObjectFeatureSet,
    /// The socket in the fixed camera (desired features of co-linear and co-point F).
    pub socket_fixed: ObjectFeatureSet,
}

impl MultiTaskFeatures {
    /// The task error `e` of Eq. 29 (10 entries, rows as in the module doc: ρ px, θ rad, k px,
    /// n px), plug against socket with the line representations aligned and θ wrapped.
    pub fn error(&self) -> DVector<f64> {
        let em = self.plug_mobile.error_to(&self.socket_mobile);
        let ef = self.plug_fixed.error_to(&self.socket_fixed);
        DVector::from_vec(vec![
            em[0], em[1], ef[0], ef[1], em[2], em[3], em[4], ef[2], ef[3], ef[4],
        ])
    }
}

/// `J'_R`: the tool (plug) twist referenced at the base origin, in the base frame (6 × dof).
pub fn tool_twist_jacobian_at_base_origin(
    chain: &SerialChain,
    q: &DVector<f64>,
) -> Result<Matrix6xX<f64>> {
    let jac = chain.jacobian(q)?;
    let p_tool = chain.forward(q)?.translation.vector;
    let mut out = Matrix6xX::zeros(chain.dof());
    for i in 0..chain.dof() {
        let col = Vector6::from_iterator(jac.column(i).iter().copied());
        out.set_column(i, &twist_at_origin(&col, &p_tool));
    }
    Ok(out)
}

fn to_dmatrix(m: &nalgebra::Matrix5x6<f64>, g: &Matrix6xX<f64>) -> DMatrix<f64> {
    let prod = m * g;
    DMatrix::from_iterator(5, g.ncols(), prod.iter().copied())
}

/// The rates of the plug's five features `(ρ, θ, k, n_u, n_v)` in the fixed camera, `5 × dof`:
/// `ṡ_F = −L_F W_B^F J'_R q̇` (Eq. 36-37), with `L_F` = [`ObjectFeatureSet::interaction_px`] at
/// `plug` (in its given line representation).
pub fn fixed_plug_feature_jacobian(
    chain: &SerialChain,
    q: &DVector<f64>,
    camera: &Camera,
    cam_from_base: &Isometry3<f64>,
    plug: &ObjectFeatureSet,
) -> Result<DMatrix<f64>> {
    let g = twist_transform(cam_from_base) * tool_twist_jacobian_at_base_origin(chain, q)?;
    finite(
        -to_dmatrix(&plug.interaction_px(camera)?, &g),
        "fixed plug feature Jacobian",
    )
}

/// The rates of the plug's five features in the mobile camera, `5 × dof`:
/// `ṡ_M = L_M (J_M − W_B^M J'_R) q̇` (Eq. 33-35).
pub fn mobile_plug_feature_jacobian(
    chain: &SerialChain,
    q: &DVector<f64>,
    camera: &Camera,
    mount: &MobileCameraMount,
    plug: &ObjectFeatureSet,
) -> Result<DMatrix<f64>> {
    let cam_from_base = mount.base_from_cam(chain, q)?.inverse();
    let rel = mount.twist_jacobian_cam(chain, q)?
        - twist_transform(&cam_from_base) * tool_twist_jacobian_at_base_origin(chain, q)?;
    finite(
        to_dmatrix(&plug.interaction_px(camera)?, &rel),
        "mobile plug feature Jacobian",
    )
}

/// The rates of the socket's (still) five features in the mobile camera, `5 × dof`:
/// `ṡ*_M = L*_M J_M q̇` (the desired features move because M moves; ignored by Eq. 40).
pub fn mobile_socket_feature_jacobian(
    chain: &SerialChain,
    q: &DVector<f64>,
    camera: &Camera,
    mount: &MobileCameraMount,
    socket: &ObjectFeatureSet,
) -> Result<DMatrix<f64>> {
    finite(
        to_dmatrix(
            &socket.interaction_px(camera)?,
            &mount.twist_jacobian_cam(chain, q)?,
        ),
        "mobile socket feature Jacobian",
    )
}

fn finite(m: DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    check_finite(what, m.iter())?;
    Ok(m)
}

/// The multi-task image Jacobian `J_Rs2` (10 × dof) of Eq. 40 of dual-arm-multicamera-ibvs, with
/// `ė = J_Rs2 q̇` for the error of [`MultiTaskFeatures::error`] (rows in the module doc).
///
/// * `mobile_desired`: [`MobileDesired::Constant`] gives the paper's matrix (`s*_M` constant);
///   [`MobileDesired::Moving`] subtracts `L*_M J_M` from the mobile rows (exact derivative).
/// * The plug's interaction matrices are evaluated in the line representation aligned to the
///   socket's, matching the error.
///
/// Fails on a bad `q`, a bad mount, a feature whose interaction matrix fails (degenerate line,
/// depth not positive) or a non-finite result.
pub fn multitask_jacobian(
    chain: &SerialChain,
    q: &DVector<f64>,
    cameras: &MultiTaskCameras,
    features: &MultiTaskFeatures,
    mobile_desired: MobileDesired,
) -> Result<DMatrix<f64>> {
    let plug_m = features.plug_mobile.aligned_to(&features.socket_mobile);
    let plug_f = features.plug_fixed.aligned_to(&features.socket_fixed);
    let mut jm =
        mobile_plug_feature_jacobian(chain, q, &cameras.mobile, &cameras.mobile_mount, &plug_m)?;
    if mobile_desired == MobileDesired::Moving {
        jm -= mobile_socket_feature_jacobian(
            chain,
            q,
            &cameras.mobile,
            &cameras.mobile_mount,
            &features.socket_mobile,
        )?;
    }
    let jf = fixed_plug_feature_jacobian(
        chain,
        q,
        &cameras.fixed,
        &cameras.fixed_cam_from_base,
        &plug_f,
    )?;
    let n = chain.dof();
    let mut j = DMatrix::zeros(MULTITASK_ROWS, n);
    j.rows_mut(0, 2).copy_from(&jm.rows(0, 2));
    j.rows_mut(2, 2).copy_from(&jf.rows(0, 2));
    j.rows_mut(4, 3).copy_from(&jm.rows(2, 3));
    j.rows_mut(7, 3).copy_from(&jf.rows(2, 3));
    check_finite("multi-task Jacobian J_Rs2", j.iter())?;
    Ok(j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multitask::scene::{aligned_values, fd_in_q, q_near_goal, Scene};

    fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    fn test_poses(scene: &Scene) -> Vec<DVector<f64>> {
        let mut qs = vec![scene.q_goal.clone()];
        for seed in 0..4 {
            let q = q_near_goal(scene, seed, 0.08);
            assert!(scene.in_view(&q, 5.0), "test pose {seed} out of view");
            qs.push(q);
        }
        qs
    }

    #[test]
    fn fixed_camera_feature_rates_match_finite_differences() {
        let s = Scene::new();
        for q in test_poses(&s) {
            let f0 = s.features(&q).unwrap().plug_fixed;
            let j = fixed_plug_feature_jacobian(
                &s.chain,
                &q,
                &s.cameras.fixed,
                &s.cameras.fixed_cam_from_base,
                &f0,
            )
            .unwrap();
            let fd = fd_in_q(&q, 5, |qq| {
                aligned_values(&s.features(qq).unwrap().plug_fixed, &f0)
            });
            assert!(
                rel(&j, &fd) < 1e-4,
                "relative error {:e}\n{j}\n{fd}",
                rel(&j, &fd)
            );
        }
    }

    #[test]
    fn mobile_camera_feature_rates_match_finite_differences() {
        let s = Scene::new();
        let mount = &s.cameras.mobile_mount;
        for q in test_poses(&s) {
            let f = s.features(&q).unwrap();
            // the plug, Eq. 33-35: moves in M only through the joints after the camera's link
            let j = mobile_plug_feature_jacobian(
                &s.chain,
                &q,
                &s.cameras.mobile,
                mount,
                &f.plug_mobile,
            )
            .unwrap();
            let fd = fd_in_q(&q, 5, |qq| {
                aligned_values(&s.features(qq).unwrap().plug_mobile, &f.plug_mobile)
            });
            assert!(
                rel(&j, &fd) < 1e-4,
                "plug: relative error {:e}\n{j}\n{fd}",
                rel(&j, &fd)
            );
            assert!(
                j.columns(0, 4).amax() < 1e-9 * j.amax(),
                "plug columns of joints 1-4: {j}"
            );
            // the socket (desired): still, but M moves: ṡ* = L* J_M q̇
            let js = mobile_socket_feature_jacobian(
                &s.chain,
                &q,
                &s.cameras.mobile,
                mount,
                &f.socket_mobile,
            )
            .unwrap();
            let fds = fd_in_q(&q, 5, |qq| {
                aligned_values(&s.features(qq).unwrap().socket_mobile, &f.socket_mobile)
            });
            assert!(
                rel(&js, &fds) < 1e-4,
                "socket: relative error {:e}\n{js}\n{fds}",
                rel(&js, &fds)
            );
            assert!(
                js.columns(4, 3).amax() < 1e-9 * js.amax(),
                "socket columns of joints 5-7: {js}"
            );
            assert!(js.amax() > 10.0, "the socket moves in M: {js}");
        }
    }

    /// THE key test: the whole 10 × 7 J_Rs2 against central differences of the simulated chain
    /// q → FK → 3-D points → both cameras → features. `Moving` is the derivative of the error;
    /// the paper's `Constant` is the derivative of the plug's features only (s* frozen), and
    /// differs from the error's derivative.
    #[test]
    fn multitask_jacobian_matches_finite_differences_of_the_full_chain() {
        let s = Scene::new();
        for q in test_poses(&s) {
            let f0 = s.features(&q).unwrap();
            let exact =
                multitask_jacobian(&s.chain, &q, &s.cameras, &f0, MobileDesired::Moving).unwrap();
            let paper =
                multitask_jacobian(&s.chain, &q, &s.cameras, &f0, MobileDesired::Constant).unwrap();
            assert_eq!(exact.shape(), (10, 7));
            let fd_error = fd_in_q(&q, 10, |qq| s.features(qq).unwrap().error());
            let fd_frozen = fd_in_q(&q, 10, |qq| {
                MultiTaskFeatures {
                    socket_mobile: f0.socket_mobile,
                    socket_fixed: f0.socket_fixed,
                    ..s.features(qq).unwrap()
                }
                .error()
            });
            let (r_exact, r_paper, r_paper_vs_e) = (
                rel(&exact, &fd_error),
                rel(&paper, &fd_frozen),
                rel(&paper, &fd_error),
            );
            assert!(
                r_exact < 1e-4,
                "Moving vs d e/dq: {r_exact:e}\n{exact}\n{fd_error}"
            );
            assert!(
                r_paper < 1e-4,
                "Constant vs d s/dq: {r_paper:e}\n{paper}\n{fd_frozen}"
            );
            assert!(
                r_paper_vs_e > 0.05,
                "the paper's J should not be d e/dq: {r_paper_vs_e:e}"
            );
            // the fixed-camera rows are the same in both
            assert!((exact.rows(2, 2) - paper.rows(2, 2)).amax() < 1e-12);
            assert!((exact.rows(7, 3) - paper.rows(7, 3)).amax() < 1e-12);
        }
    }

    #[test]
    fn rejects_bad_inputs() {
        let s = Scene::new();
        let q = s.q_goal.clone();
        let mut f = s.features(&q).unwrap();
        f.plug_fixed.z_t_m = -1.0;
        assert!(multitask_jacobian(&s.chain, &q, &s.cameras, &f, MobileDesired::Moving).is_err());
        let f = s.features(&q).unwrap();
        assert!(multitask_jacobian(
            &s.chain,
            &DVector::zeros(6),
            &s.cameras,
            &f,
            MobileDesired::Moving
        )
        .is_err());
        let mut cams = s.cameras.clone();
        cams.mobile_mount.link_index = 9;
        assert!(multitask_jacobian(&s.chain, &q, &cams, &f, MobileDesired::Moving).is_err());
        // a plug seen end-on: c = t in the image
        let mut f = s.features(&q).unwrap();
        f.plug_mobile.c = f.plug_mobile.t;
        assert!(matches!(
            multitask_jacobian(&s.chain, &q, &s.cameras, &f, MobileDesired::Moving),
            Err(ControlError::Singular { .. })
        ));
    }
}
