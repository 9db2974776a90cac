//! The self-motion of a redundant arm: the tool row-space projector `J⁺J`, a posture term that
//! moves only in its complement `I − J⁺J`, and the scaling of a joint command to a fraction of
//! the joint speed limits.
//!
//! A 7-joint arm servoing a 6-DOF tool pose has a one-dimensional self-motion that the task does
//! not fix (the elbow swings about the shoulder–wrist line). These functions keep it near a
//! taught posture; they are the posture terms of the full plug–socket task, **not in the
//! papers** (dual-arm-multicamera-ibvs Eq. 26/28 only use the null space for the joint-limit
//! gradient; the projector is the same `I − J⁺J`).
//!
//! * `J` is the chain's 6 × n geometric Jacobian ([`SerialChain::jacobian`]), `J⁺` its
//!   Moore–Penrose inverse ([`crate::pseudo_inverse`], relative tolerance).
//! * The speed scaling divides the whole vector by one factor (direction kept), like the control
//!   laws, so that `|q̇_i| <= fraction × max_velocity_i`.
//!
//! Pure: no clocks, no I/O.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_finite, check_vector, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::law::pseudo_inverse;

/// The pseudo-inverse tolerance of the tool row-space projector used by [`hold_self_motion`]
/// (relative to `σ_max`, see [`crate::pseudo_inverse`]): the 6 × 7 tool Jacobian away from
/// singularities has full row rank, so only numerically zero singular values are dropped.
pub const SELF_MOTION_PINV_TOLERANCE: f64 = 1e-9;

/// Checks a speed fraction: finite and in (0, 1].
fn check_fraction(what: &str, fraction: f64) -> Result<()> {
    if fraction.is_finite() && fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidInput {
            what: what.to_string(),
            problem: format!("{fraction} must be in (0, 1]"),
        })
    }
}

/// Checks a gain: finite and >= 0.
fn check_gain(what: &str, gain: f64) -> Result<()> {
    if gain.is_finite() && gain >= 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidInput {
            what: what.to_string(),
            problem: format!("{gain} must be finite and >= 0"),
        })
    }
}

/// `qdot` (rad/s, one entry per joint of `chain`) multiplied by one factor `s ∈ (0, 1]` so that
/// `|q̇_i| <= fraction × chain.joints[i].max_velocity_rad_s` for every joint; the direction is
/// kept, and a command already within the limits is returned unchanged. `s` is the smallest
/// `limit_i / |q̇_i|` over the joints above their limit; a joint whose limit is not positive is
/// not considered.
///
/// Fails on a `qdot` of the wrong size or not finite, or a `fraction` outside (0, 1].
pub fn scale_to_speed_limits(
    qdot: DVector<f64>,
    chain: &SerialChain,
    fraction: f64,
) -> Result<DVector<f64>> {
    check_vector("joint velocities to scale", &qdot, chain.dof())?;
    check_fraction("joint speed fraction", fraction)?;
    let mut scale: f64 = 1.0;
    for (i, v) in qdot.iter().enumerate() {
        let lim = fraction * chain.joints[i].max_velocity_rad_s;
        if v.abs() > lim && lim > 0.0 {
            scale = scale.min(lim / v.abs());
        }
    }
    let mut out = qdot;
    out *= scale;
    Ok(out)
}

/// The tool Jacobian of `chain` at `q` as a 6 × n dynamic matrix.
fn tool_jacobian(chain: &SerialChain, q: &DVector<f64>) -> Result<DMatrix<f64>> {
    let j6 = chain.jacobian(q)?;
    Ok(DMatrix::from_iterator(6, q.len(), j6.iter().copied()))
}

/// `P = J⁺J` (n × n) of the tool's 6 × n Jacobian at `q`: the orthogonal projector onto the joint
/// motions that move the tool; its complement `I − P` is the self-motion of a redundant arm (the
/// null-space projector of Eq. 26 of dual-arm-multicamera-ibvs with the tool Jacobian).
/// `pinv_tolerance` is the relative tolerance of [`crate::pseudo_inverse`]
/// ([`SELF_MOTION_PINV_TOLERANCE`] in [`hold_self_motion`]).
///
/// Fails on a `q` of the wrong size or not finite, or a bad tolerance.
pub fn tool_row_space_projector(
    chain: &SerialChain,
    q: &DVector<f64>,
    pinv_tolerance: f64,
) -> Result<DMatrix<f64>> {
    let j = tool_jacobian(chain, q)?;
    let jp = pseudo_inverse(&j, pinv_tolerance)?;
    Ok(&jp * &j)
}

/// The posture error in the self-motion: `(I − J⁺J)(q_taught − q)` (n, rad), with `J⁺J` the
/// [`tool_row_space_projector`] at `q` and tolerance `pinv_tolerance`. Moving along it leaves the
/// tool in place to first order.
///
/// Fails as [`tool_row_space_projector`], and on a `taught_q` of the wrong size or not finite.
pub fn null_space_posture_error(
    chain: &SerialChain,
    q: &DVector<f64>,
    taught_q: &DVector<f64>,
    pinv_tolerance: f64,
) -> Result<DVector<f64>> {
    let n = q.len();
    check_vector("taught joint positions", taught_q, n)?;
    let projector = tool_row_space_projector(chain, q, pinv_tolerance)?;
    Ok((DMatrix::identity(n, n) - projector) * (taught_q - q))
}

/// A task command plus a posture term in the self-motion, then scaled to the speed limits:
///
/// ```text
/// q̇ = scale(q̇_task + (I − J⁺J) k_p (q_taught − q))
/// ```
///
/// with `J⁺J` the [`tool_row_space_projector`] at `q` (tolerance
/// [`SELF_MOTION_PINV_TOLERANCE`]) and `scale` [`scale_to_speed_limits`] with
/// `max_speed_fraction`. Used in step 2 of the plug–socket task: the self-motion of the 7-joint
/// arm moves only its forearm (the mobile camera), a direction the multi-task Jacobian barely
/// observes, and measurement noise makes it drift; the term pulls it back to the taught posture.
/// `posture_gain = 0` returns `qdot_task` (scaled, which changes nothing when it is already within
/// the limits). Not in the papers.
///
/// Fails on inputs of the wrong size or not finite, a negative or non-finite gain, a fraction
/// outside (0, 1], or a non-finite result.
pub fn hold_self_motion(
    chain: &SerialChain,
    q: &DVector<f64>,
    qdot_task: &DVector<f64>,
    taught_q: &DVector<f64>,
    posture_gain: f64,
    max_speed_fraction: f64,
) -> Result<DVector<f64>> {
    let n = q.len();
    check_vector("task joint velocities", qdot_task, chain.dof())?;
    check_vector("taught joint positions", taught_q, chain.dof())?;
    check_gain("self-motion posture gain", posture_gain)?;
    let null =
        DMatrix::identity(n, n) - tool_row_space_projector(chain, q, SELF_MOTION_PINV_TOLERANCE)?;
    let out = qdot_task + null * ((taught_q - q) * posture_gain);
    check_finite("self-motion hold command", out.iter())?;
    scale_to_speed_limits(out, chain, max_speed_fraction)
}

/// One period of the posture restoration of a redundant arm ([`posture_step`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PostureStep {
    /// The joint velocities, rad/s: `gain × (I − J⁺J)(q_taught − q)` scaled to the speed limits.
    pub qdot_rad_s: DVector<f64>,
    /// `max_i |((I − J⁺J)(q_taught − q))_i|`, rad: the largest joint error left in the
    /// self-motion (the restoration stops when it is small).
    pub null_space_error_amax_rad: f64,
}

/// The command of one arm restoring its taught posture through the self-motion only (the tool
/// stays in place to first order): `q̇ = scale(gain × (I − J⁺J)(q_taught − q))`, with `J⁺` from
/// [`crate::pseudo_inverse`] at `pinv_tolerance` and `scale` [`scale_to_speed_limits`] with
/// `max_speed_fraction`; also returns `max |(I − J⁺J)(q_taught − q)|`. Not in the papers.
///
/// Fails on inputs of the wrong size or not finite, a negative or non-finite gain, a bad
/// tolerance or fraction, or a non-finite result.
pub fn posture_step(
    chain: &SerialChain,
    q: &DVector<f64>,
    taught_q: &DVector<f64>,
    gain: f64,
    pinv_tolerance: f64,
    max_speed_fraction: f64,
) -> Result<PostureStep> {
    check_gain("posture restoration gain", gain)?;
    let step = null_space_posture_error(chain, q, taught_q, pinv_tolerance)?;
    let null_space_error_amax_rad = step.amax();
    let qdot = step * gain;
    check_finite("posture restoration command", qdot.iter())?;
    Ok(PostureStep {
        qdot_rad_s: scale_to_speed_limits(qdot, chain, max_speed_fraction)?,
        null_space_error_amax_rad,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sda5f::right_arm;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn q0() -> DVector<f64> {
        DVector::from_vec(vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7])
    }

    fn taught() -> DVector<f64> {
        DVector::from_vec(vec![1.2, 0.1, 0.5, -0.9, 0.2, 0.6, 0.9])
    }

    #[test]
    fn projector_is_symmetric_idempotent_and_spans_the_tool_motions() {
        let chain = right_arm(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10 {
            let q = DVector::from_fn(7, |i, _| q0()[i] + rng.gen_range(-0.3..0.3));
            let p = tool_row_space_projector(&chain, &q, SELF_MOTION_PINV_TOLERANCE).unwrap();
            assert!((&p * &p - &p).amax() < 1e-12, "not idempotent");
            assert!((p.transpose() - &p).amax() < 1e-12, "not symmetric");
            // rank 6 (trace of a projector), J (I − P) = 0, J P = J
            assert!((p.trace() - 6.0).abs() < 1e-9, "trace {}", p.trace());
            let j = tool_jacobian(&chain, &q).unwrap();
            let null = DMatrix::identity(7, 7) - &p;
            assert!((&j * &null).amax() < 1e-12 * j.amax().max(1.0));
            assert!((&j * &p - &j).amax() < 1e-12 * j.amax().max(1.0));
        }
        assert!(tool_row_space_projector(&chain, &DVector::zeros(6), 1e-9).is_err());
        assert!(tool_row_space_projector(&chain, &q0(), -1.0).is_err());
    }

    #[test]
    fn scaling_keeps_the_direction_and_bounds_every_joint() {
        let chain = right_arm(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let fraction = 0.3;
        let mut scaled_cases = 0;
        for _ in 0..50 {
            let raw = DVector::from_fn(7, |_, _| rng.gen_range(-3.0..3.0));
            let out = scale_to_speed_limits(raw.clone(), &chain, fraction).unwrap();
            let ratios: Vec<f64> = (0..7)
                .map(|i| out[i].abs() / (fraction * chain.joints[i].max_velocity_rad_s))
                .collect();
            let worst = ratios.iter().copied().fold(0.0, f64::max);
            assert!(worst <= 1.0 + 1e-12, "ratios {ratios:?}");
            // One factor for all joints, in (0, 1].
            let k = out.dot(&raw) / raw.norm_squared();
            assert!(k > 0.0 && k <= 1.0);
            assert!((&out - &raw * k).amax() < 1e-12);
            if k < 1.0 {
                scaled_cases += 1;
                assert!(
                    (worst - 1.0).abs() < 1e-12,
                    "the limiting joint is at its limit"
                );
            } else {
                assert_eq!(out, raw);
            }
        }
        assert!(scaled_cases > 10, "{scaled_cases}");
        // Hand case: joint 0 at twice its limit halves everything.
        let mut v = DVector::zeros(7);
        v[0] = 2.0 * fraction * chain.joints[0].max_velocity_rad_s;
        v[3] = 0.01;
        let out = scale_to_speed_limits(v.clone(), &chain, fraction).unwrap();
        assert_eq!(out[0], fraction * chain.joints[0].max_velocity_rad_s);
        assert_eq!(out[3], 0.005);
        assert!(scale_to_speed_limits(v.clone(), &chain, 0.0).is_err());
        assert!(scale_to_speed_limits(v.clone(), &chain, 1.5).is_err());
        assert!(scale_to_speed_limits(DVector::zeros(6), &chain, 0.5).is_err());
        v[1] = f64::NAN;
        assert!(scale_to_speed_limits(v, &chain, 0.5).is_err());
    }

    #[test]
    fn hold_with_zero_gain_is_the_task_command_and_the_term_stays_in_the_self_motion() {
        let chain = right_arm(0.0);
        let q = q0();
        let task = DVector::from_vec(vec![0.05, -0.02, 0.03, 0.01, -0.04, 0.02, 0.01]);
        let out = hold_self_motion(&chain, &q, &task, &taught(), 0.0, 0.5).unwrap();
        assert_eq!(out, task);
        // With a gain and no task: no tool motion, towards the taught posture.
        let zero = DVector::zeros(7);
        let held = hold_self_motion(&chain, &q, &zero, &taught(), 0.5, 1.0).unwrap();
        let j = tool_jacobian(&chain, &q).unwrap();
        assert!(held.amax() > 1e-4);
        assert!((&j * &held).amax() < 1e-10, "{}", &j * &held);
        assert!(held.dot(&(taught() - &q)) > 0.0);
        // The posture term is added to the task command.
        let both = hold_self_motion(&chain, &q, &task, &taught(), 0.5, 1.0).unwrap();
        assert!((&both - (&task + &held)).amax() < 1e-15);
        // Scaled as a whole to the speed fraction.
        let big = hold_self_motion(&chain, &q, &(&task * 100.0), &taught(), 0.5, 0.1).unwrap();
        assert!((0..7).all(|i| big[i].abs() <= 0.1 * chain.joints[i].max_velocity_rad_s + 1e-15));
        assert!(hold_self_motion(&chain, &q, &task, &taught(), -1.0, 0.5).is_err());
        assert!(hold_self_motion(&chain, &q, &task, &DVector::zeros(3), 0.5, 0.5).is_err());
    }

    #[test]
    fn posture_step_moves_in_the_self_motion_and_restores_the_posture() {
        let chain = right_arm(0.0);
        let taught = taught();
        let mut q = q0();
        let tool0 = chain.forward(&q).unwrap();
        let first = posture_step(&chain, &q, &taught, 2.0, 1e-6, 0.2).unwrap();
        let err = null_space_posture_error(&chain, &q, &taught, 1e-6).unwrap();
        assert_eq!(first.null_space_error_amax_rad, err.amax());
        assert!(first.null_space_error_amax_rad > 1e-2);
        let j = tool_jacobian(&chain, &q).unwrap();
        assert!((&j * &first.qdot_rad_s).amax() < 1e-10);
        assert!(
            (0..7).all(|i| first.qdot_rad_s[i].abs() <= 0.2 * chain.joints[i].max_velocity_rad_s)
        );
        // Integrating it shrinks the self-motion error and keeps the tool in place.
        let mut last = first.null_space_error_amax_rad;
        for _ in 0..300 {
            let s = posture_step(&chain, &q, &taught, 2.0, 1e-6, 0.2).unwrap();
            last = s.null_space_error_amax_rad;
            if last < 1e-3 {
                break;
            }
            q += &s.qdot_rad_s * 0.02;
        }
        assert!(last < first.null_space_error_amax_rad * 0.5, "{last}");
        let (dist_m, angle_deg) = vservo_calib::pose_distance(&tool0, &chain.forward(&q).unwrap());
        assert!(
            dist_m < 2e-3 && angle_deg < 0.2,
            "{dist_m} m {angle_deg} deg"
        );
        // Gain 0: no motion; errors.
        let still = posture_step(&chain, &q0(), &taught, 0.0, 1e-6, 0.2).unwrap();
        assert_eq!(still.qdot_rad_s.amax(), 0.0);
        assert!(posture_step(&chain, &q0(), &taught, f64::NAN, 1e-6, 0.2).is_err());
        assert!(posture_step(&chain, &q0(), &DVector::zeros(7), 2.0, 1e-6, 0.0).is_err());
    }
}
