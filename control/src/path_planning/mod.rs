//! Projective visual path planning of the two end-effectors seen by a fixed camera, with dual-arm
//! coordination: section 3 (Eq. 1-8) of dual-arm-multicamera-ibvs.
//!
//! # Conventions
//!
//! * `R_B^A`, `t_B^A` in the paper = rotation / origin of frame B expressed in frame A, i.e. the
//!   pose `a_from_b`. The paper's `(R_R0^F, t_R0^F)` is `cam_from_right0`, `R_R1^R0` the rotation
//!   of `right0_from_right1 = cam_from_right0⁻¹ · cam_from_right1`.
//! * Pin-hole model `z [s; 1] = K x^F` with `s` in UNDISTORTED pixels. The public pixel API
//!   ([`DualArmPlan::waypoints`]) takes and returns DISTORTED (measured) pixels and converts with
//!   [`vservo_calib::Camera`].
//! * Eq. 1 (verified, and tested by `eq1_is_rigid_motion_of_points_fixed_on_the_ee`): for a point
//!   fixed on the right end-effector, `x^F = R_R0^F x^R0 + t_R0^F` at the start and
//!   `x^F = R_R1^F x^R1 + t_R1^F` at the end with `x^R1 = x^R0`, so
//!   `x1^F = R_R0^F R_R1^R0 (R_R0^F)ᵀ (x0^F - t_R0^F) + t_R0^F + R_R0^F t_R1^R0`; multiplied by
//!   K this is Eq. 1 with `G_R0^R1 = K R_R0^F R_R1^R0 (R_R0^F)ᵀ K⁻¹`, `g_R0 = K t_R0^F`,
//!   `g_R0^R1 = K R_R0^F t_R1^R0`.
//! * Eq. 3 holds exactly with this convention (`G_R0^R1 G_R^L = K R_L1^F (R_L0^F)ᵀ K⁻¹ =
//!   G_L0^L1`, `g_R0 + g_R0^L0 = K t_L0^F`, `g_R0^R1 + g_R1^L1 - g_R0^L0 = K (t_L1^F - t_L0^F)`);
//!   tested for random poses.
//! * Eq. 6-7: `g_R0^Rσ = σ g_R0^R1`, `G_R0^Rσ = V Λ(σβ) V⁻¹`, `V = K R_R0^F U` with
//!   `R_R1^R0 = U Λ(β) U*` ([`RotationEigen`]), β ∈ [0, π]: the end-effector rotates about a
//!   fixed axis and its origin moves on a straight line ([`ProjectivePath::cam_from_ee_at`]).
//!   σ ∈ [0, 1]; other values are errors.
//!
//! # Eq. 5 as printed, and the reading vservo uses
//!
//! The left line of Eq. 5 (and 8) interpolates only the right arm's parameters and keeps the
//! relative parameters at their final values. At σ = 0 it places the left end-effector at
//! rotation `R_R0^F (R_R1^F)ᵀ R_L1^F` and origin `t_R0^F + R_R1^F t_L1^R1`, i.e. it does NOT
//! reproduce the initial left features unless the relative pose is unchanged AND the right arm
//! does not rotate (it is right at σ = 1). It is available as [`DualArmPlan::eq5_literal_left`]
//! for comparison only.
//!
//! vservo's chosen reading of Eq. 3-5: the left arm's projective parameters are DERIVED from the
//! right arm's through Eq. 3 (`G_L0^L1 = G_R0^R1 G_R^L`, `g_L0 = g_R0 + g_R0^L0`,
//! `g_L0^L1 = g_R0^R1 + g_R1^L1 - g_R0^L0`) and then interpolated with Eq. 6-7 with the SAME σ as
//! the right arm (time synchronisation: one σ drives both arms). This satisfies both boundary
//! conditions for both arms and, since Eq. 3 is exact, equals planning the left arm directly
//! from its own poses. At intermediate σ the relative rotation of a rigid relative motion is
//! preserved, the relative position follows a chord, not an arc (see [`DualArmPlan`]).
//!
//! # The loop
//!
//! [`DualArmPlan::waypoints`] samples Eq. 8 at `σ_k = k/n` from the measured initial features.
//! At σ = 1 the waypoint is the model's prediction of the final features; the loop replaces it
//! by the measured desired features (the paper: "the final waypoint is the constant desired
//! feature set"), with [`PlannedWaypoints::replace_final`].
//!
//! # Example
//!
//! ```
//! use nalgebra::{Isometry3, Point3, Vector3};
//! use vservo_calib::Camera;
//! use vservo_control::DualArmPlan;
//!
//! let camera = Camera::new(800.0, 800.0, 320.0, 240.0, 640, 480)?;
//! let k = camera.k_matrix();
//! // cam_from_ee at the start (0) and the end (1) of each arm
//! let right0 = Isometry3::new(Vector3::new(0.15, 0.05, 1.2), Vector3::new(0.3, -0.2, 0.1));
//! let right1 = Isometry3::new(Vector3::new(0.05, 0.0, 1.0), Vector3::new(0.0, 0.2, 0.4));
//! let left0 = Isometry3::new(Vector3::new(-0.15, 0.0, 1.1), Vector3::new(-0.2, 0.3, 0.0));
//! let left1 = Isometry3::new(Vector3::new(-0.05, 0.02, 1.0), Vector3::new(0.1, 0.1, -0.3));
//! let plan = DualArmPlan::new(&k, &right0, &right1, &left0, &left1)?;
//!
//! // four feature points on each end-effector, as measured at the start (pixels, depths)
//! let marks = [[0.03, 0.0, 0.0], [0.0, 0.03, 0.0], [-0.03, 0.0, 0.01], [0.0, -0.03, 0.0]];
//! let seen = |pose: &Isometry3<f64>| -> Vec<_> {
//!     marks
//!         .iter()
//!         .filter_map(|m| camera.project(&(pose * Point3::from(*m))))
//!         .map(|p| (p.pixel, p.depth_m))
//!         .collect()
//! };
//! let wp = plan.waypoints(&camera, &seen(&right0), &seen(&left0), 10)?;
//! assert_eq!(wp.len(), 11);
//! // the last waypoint is the projection of the final pose
//! let final_left = seen(&left1);
//! assert!(wp.left[10][0].distance_px(&final_left[0].0) < 1e-9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod dual_arm;
mod projective_path;
mod rotation_eigen;
#[cfg(test)]
mod test_support;
mod waypoints;

pub use dual_arm::{DualArmPlan, RelativeParams};
pub use projective_path::ProjectivePath;
pub use rotation_eigen::{RotationEigen, IDENTITY_ANGLE_RAD};
pub use waypoints::PlannedWaypoints;
