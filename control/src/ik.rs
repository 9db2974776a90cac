//! Inverse kinematics by damped least squares, for teaching poses and placing scenario starts.
//!
//! Not part of the papers' methods (their loops are purely image based); vservo uses it to turn a
//! Cartesian start or taught tool pose of a scenario into joint positions.

use crate::error::{ControlError, Result};
use crate::kinematics::SerialChain;
use nalgebra::{DMatrix, DVector, Isometry3, Vector6};
use serde::{Deserialize, Serialize};

/// Settings of [`solve_ik`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IkOptions {
    /// Stop when the position error is below this, metres.
    pub tolerance_m: f64,
    /// Stop when the rotation error is below this, radians.
    pub tolerance_rad: f64,
    /// Damping λ of `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`.
    pub damping: f64,
    /// Largest joint step per iteration, radians.
    pub max_step_rad: f64,
    /// Iteration budget.
    pub max_iterations: usize,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            tolerance_m: 1e-7,
            tolerance_rad: 1e-7,
            damping: 1e-3,
            max_step_rad: 0.2,
            max_iterations: 500,
        }
    }
}

/// The 6-vector pose error `[p_target - p; log(R_target Rᵀ)]` in the base frame.
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Joint positions (within the limits) that put the tool at `base_from_tool_target`, starting the
/// damped-least-squares iteration at `q_seed`. Fails when the iteration does not reach the
/// tolerances (target out of reach, or blocked by the joint limits).
pub fn solve_ik(
    chain: &SerialChain,
    base_from_tool_target: &Isometry3<f64>,
    q_seed: &DVector<f64>,
    opts: &IkOptions,
) -> Result<DVector<f64>> {
    let mut q = chain.clamp_to_limits(q_seed)?;
    let (lo, hi) = (chain.lower_limits(), chain.upper_limits());
    let mut last = f64::INFINITY;
    for _ in 0..opts.max_iterations {
        let e = pose_error(&chain.forward(&q)?, base_from_tool_target);
        let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        last = ep + er;
        if ep < opts.tolerance_m && er < opts.tolerance_rad {
            return Ok(q);
        }
        let j = DMatrix::from_iterator(6, chain.dof(), chain.jacobian(&q)?.iter().copied());
        let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * opts.damping.powi(2);
        let y = jjt
            .lu()
            .solve(&DVector::from_column_slice(e.as_slice()))
            .ok_or_else(|| ControlError::InvalidInput {
                what: "inverse kinematics".into(),
                problem: "singular damped system".into(),
            })?;
        let mut dq = j.transpose() * y;
        let m = dq.amax();
        if m > opts.max_step_rad {
            dq *= opts.max_step_rad / m;
        }
        q += dq;
        for i in 0..q.len() {
            q[i] = q[i].clamp(lo[i], hi[i]);
        }
    }
    Err(ControlError::InvalidInput {
        what: format!("inverse kinematics of {}", chain.name),
        problem: format!(
            "did not converge (residual {last:.2e} after {} iterations)",
            opts.max_iterations
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sda5f;

    #[test]
    fn recovers_a_reachable_pose() {
        let arm = sda5f::right_arm(0.0);
        let q_true = DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
        let target = arm.forward(&q_true).unwrap();
        let seed = &q_true + DVector::from_element(7, 0.15);
        let q = solve_ik(&arm, &target, &seed, &IkOptions::default()).unwrap();
        let e = pose_error(&arm.forward(&q).unwrap(), &target);
        assert!(e.norm() < 1e-6, "{e}");
        assert!(arm.within_limits(&q));
    }

    #[test]
    fn unreachable_pose_is_an_error() {
        let arm = sda5f::left_arm(0.0);
        let far = Isometry3::translation(3.0, 0.0, 1.0);
        let seed = DVector::from_element(7, 0.3);
        let err = solve_ik(&arm, &far, &seed, &IkOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("did not converge"), "{err}");
    }
}
