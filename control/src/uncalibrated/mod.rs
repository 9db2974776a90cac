//! Uncalibrated adaptive visual servoing with the depth-independent interaction matrix and the
//! three-phase rod alignment of uncalibrated-peg-in-hole (Eq. 2-16, section IV).
//!
//! * [`model`]: `M`, `c_z`, `a(t)`, `A(t)` for an end-effector point and for a direction whose
//!   image is a vanishing point (Eq. 2-6), the linear parameterisation `A ρ = Q θ + σ` (Eq. 7),
//!   the regressors `Y` (Eq. 13) and `W` (Eq. 14).
//! * [`adaptive`]: one feature's estimate `θ̂`, its controller term (Eq. 12), its update law
//!   with a window of `k` stored samples (Eq. 15) and its Lyapunov term (Eq. 16).
//! * [`tool`]: the tool parameters estimated with the camera's (section VI): the lifted
//!   parameter matrix `N(M, ᵉx)` in which the projection of a point is linear, its regressors.
//! * [`servo`]: the phases attitude (Eq. 8), collinearity and longitudinal (Eq. 9), the checks
//!   that stop the arm, and the twist → joint-velocity map.
//! * [`ibvs_baseline`]: the classical IBVS the paper compares with, on the same features with
//!   the interaction matrix of a fixed (coarse) `M`.
//!
//! Choices where the paper is silent or inconsistent:
//! * The unknowns are the entries of `M` (intrinsics × extrinsics) and, with
//!   [`UncalibratedConfig::estimate_tool`], the end-effector coordinates of the contour points
//!   (the tool: products `M_rc ᵉx_b` estimated as parameters of their own, [`tool`]); without
//!   it the rod's nominal geometry is taken as exact. The rod axis is the end-effector z axis
//!   by definition (the paper's `r₃`), so the vanishing point has camera parameters only.
//!   Each feature has its own copy of the parameters and its own update, as in Eq. 15.
//! * The paper's Eq. 15 multiplies `Yᵀ` by `q̇`; its proof needs the twist `ṙ`, which is used.
//! * `Y` is defined by `û − u = Y Δθ` for the term `u = −(Aᵀ + ½ a Δyᵀ) K₁ Δy` of Eq. 12/13.
//! * `K₁ = k₁ I₂` (a scalar per feature and phase): then the collinearity error
//!   `Δy_d = N Nᵀ Δy` keeps the proof of Eq. 19 (`Aᵀ K₁ Δy_d = Aᵀ N Nᵀ K₁ Δy_d`).
//!
//! ```
//! use nalgebra::{Isometry3, Matrix3, Vector2, Vector3, Vector6};
//! use vservo_control::uncalibrated::{a_matrix, depth, projection_matrix, BodyFeature};
//!
//! let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 512.0, 0.0, 0.0, 1.0);
//! let m = projection_matrix(&k, &Isometry3::translation(0.0, 0.0, 2.0));
//! let tip = BodyFeature::point(Vector3::new(0.0, 0.0, 0.0));
//! let pose = Isometry3::identity();
//! let x = tip.homogeneous(&pose);
//! assert_eq!(depth(&m, &x), 2.0);
//! // Moving the point along x at 1 m/s moves its image at f / z = 500 px/s: c_z ẏ = A ṙ.
//! let a = a_matrix(&m, &tip, &pose, &Vector2::new(640.0, 512.0));
//! let ydot = a * Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0) / 2.0;
//! assert!((ydot.x - 500.0).abs() < 1e-12 && ydot.y.abs() < 1e-12);
//! ```

// `!(x > y)` is used on purpose: it is also true when x is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod adaptive;
pub mod ibvs_baseline;
pub mod model;
pub mod servo;
pub mod tool;

#[cfg(test)]
mod closed_loop_tests;
#[cfg(test)]
mod error_tests;

pub use adaptive::{FeatureEstimator, FeatureGains};
pub use ibvs_baseline::{rod_ibvs_twist, RodIbvsOptions};
pub use model::{
    a_matrix, a_vector, conditioning, depth, p_vector, project, projection_matrix, BodyFeature,
    FeatureKind, Parameterisation,
};
pub use servo::{
    collinearity_error, longitudinal_error, scale_twist, twist_to_joint_velocities,
    vanishing_error, width_error, AlignmentPhase, AlignmentTargets, RodImage, RodModel,
    ServoStatus, ServoStep, StopReason, UncalibratedConfig, UncalibratedServo,
};
