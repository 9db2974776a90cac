//! The IBVS law of [`crate::law`] with joint-limit saturation: joints that the command would
//! carry past a limit within one control period are taken out of the task.
//!
//! The joint-limit gradient of Eq. 27 of dual-arm-multicamera-ibvs only acts in the null space of
//! the task, so the task term `−λ J⁺ e` of Eq. 26/28 can still drive a joint into its limit. This
//! is a saturation in the style of the redundancy-resolution literature (not in the paper): while
//! the command would cross a limit within `dt_s`, the first such joint's column of `J` is zeroed
//! and the law recomputed, so that the remaining joints carry the task.

use nalgebra::{DMatrix, DVector};

use crate::error::{check_positive, Result};
use crate::kinematics::SerialChain;
use crate::law::{ibvs_step_with_posture, IbvsOptions};

/// A command of [`ibvs_step_saturated`].
#[derive(Debug, Clone, PartialEq)]
pub struct SaturatedCommand {
    /// Joint velocities, rad/s: no joint crosses its limit within `dt_s`.
    pub qdot_rad_s: DVector<f64>,
    /// The joints taken out of the task (their Jacobian column zeroed), in the order they were
    /// saturated; empty when this is the plain law.
    pub saturated_joints: Vec<usize>,
}

/// The IBVS command of Eq. 26 / 28 of dual-arm-multicamera-ibvs with the posture term
/// ([`ibvs_step_with_posture`]) and joint-limit saturation: while the command would carry a
/// joint past its limit within one period `dt_s` (`q_k + q̇_k dt_s` beyond `[lower, upper]`
/// while moving towards it), the first such joint is taken out of the task (its column of
/// `jacobian` zeroed) and the command recomputed, so the remaining joints carry the task. A
/// saturated joint then moves only by its null-space terms (the joint-limit gradient and the
/// posture term, both pointing away from the limit); if even those would carry it past its
/// limit, its velocity is set to 0. Without a joint about to cross a limit this is exactly
/// [`ibvs_step_with_posture`]. At most `n + 1` law evaluations.
///
/// Arguments as [`ibvs_step_with_posture`]; `dt_s` is the control period (finite, > 0). Fails as
/// [`ibvs_step_with_posture`] and on a bad `dt_s`.
pub fn ibvs_step_saturated(
    jacobian: &DMatrix<f64>,
    error: &DVector<f64>,
    q: &DVector<f64>,
    chain: &SerialChain,
    opts: &IbvsOptions,
    posture: Option<&DVector<f64>>,
    dt_s: f64,
) -> Result<SaturatedCommand> {
    check_positive("control period dt_s", dt_s)?;
    let n = chain.dof();
    let mut saturated = vec![false; n];
    let mut saturated_joints = Vec::new();
    let mut j = jacobian.clone();
    loop {
        let mut qdot = ibvs_step_with_posture(&j, error, q, chain, opts, posture)?.qdot_rad_s;
        let past = |k: usize, v: f64| {
            let next = q[k] + v * dt_s;
            (v > 0.0 && next > chain.joints[k].upper_rad)
                || (v < 0.0 && next < chain.joints[k].lower_rad)
        };
        for k in (0..n).filter(|&k| saturated[k]) {
            if past(k, qdot[k]) {
                qdot[k] = 0.0;
            }
        }
        match (0..n).find(|&k| !saturated[k] && past(k, qdot[k])) {
            Some(k) => {
                saturated[k] = true;
                saturated_joints.push(k);
                j.column_mut(k).fill(0.0);
            }
            None => {
                return Ok(SaturatedCommand {
                    qdot_rad_s: qdot,
                    saturated_joints,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sda5f::right_arm;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random joints, half of the time one of them within 0.01 rad of a limit, random 8 × 7
    /// Jacobians and errors large enough to push joints into their limits.
    #[test]
    fn never_crosses_a_limit_and_is_the_plain_law_inside() {
        let chain = right_arm(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let opts = IbvsOptions {
            gain_lambda: 6.0,
            posture_gain: 0.5,
            ..IbvsOptions::default()
        };
        let dt = 0.04;
        let posture = DVector::from_vec(vec![-0.7, -0.57, 1.69, -0.28, -0.47, -1.40, 0.56]);
        let (mut saturated_cases, mut plain_cases) = (0, 0);
        for trial in 0..200 {
            let mut q = DVector::from_fn(7, |k, _| {
                let (lo, hi) = (chain.joints[k].lower_rad, chain.joints[k].upper_rad);
                rng.gen_range(lo + 0.3..hi - 0.3)
            });
            if trial % 2 == 0 {
                let k = rng.gen_range(0..7);
                q[k] = if rng.gen_bool(0.5) {
                    chain.joints[k].upper_rad - rng.gen_range(0.0..0.01)
                } else {
                    chain.joints[k].lower_rad + rng.gen_range(0.0..0.01)
                };
            }
            let js = DMatrix::from_fn(8, 7, |_, _| rng.gen_range(-300.0..300.0));
            let e = DVector::from_fn(8, |_, _| rng.gen_range(-20.0..20.0));
            let cmd = ibvs_step_saturated(&js, &e, &q, &chain, &opts, Some(&posture), dt).unwrap();
            let plain = ibvs_step_with_posture(&js, &e, &q, &chain, &opts, Some(&posture))
                .unwrap()
                .qdot_rad_s;
            let mut crosses_plain = false;
            for k in 0..7 {
                let next = q[k] + cmd.qdot_rad_s[k] * dt;
                assert!(cmd.qdot_rad_s[k].is_finite());
                assert!(
                    next <= chain.joints[k].upper_rad && next >= chain.joints[k].lower_rad,
                    "trial {trial}: joint {k} {} -> {next}",
                    q[k]
                );
                let np = q[k] + plain[k] * dt;
                crosses_plain |= np > chain.joints[k].upper_rad || np < chain.joints[k].lower_rad;
            }
            if crosses_plain {
                saturated_cases += 1;
                assert!(!cmd.saturated_joints.is_empty());
            } else {
                plain_cases += 1;
                assert_eq!(cmd.qdot_rad_s, plain, "trial {trial}");
                assert!(cmd.saturated_joints.is_empty());
            }
        }
        assert!(saturated_cases > 10, "{saturated_cases} saturated cases");
        assert!(plain_cases > 10, "{plain_cases} plain cases");
    }

    /// A joint at its upper limit that the task pushes up: it is taken out of the task and the
    /// others still reduce the error (ė = J q̇ points against e).
    #[test]
    fn a_joint_at_its_limit_leaves_the_task_to_the_others() {
        let chain = right_arm(0.0);
        let mut q = DVector::from_vec(vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7]);
        q[0] = chain.joints[0].upper_rad;
        let j6 = chain.jacobian(&q).unwrap();
        let js = DMatrix::from_iterator(6, 7, j6.iter().copied());
        // An error whose plain correction moves joint 0 up.
        let opts = IbvsOptions {
            joint_limit_gain_k: 0.0,
            ..IbvsOptions::default()
        };
        let pinv = crate::pseudo_inverse(&js, opts.pinv_tolerance).unwrap();
        let mut up = DVector::zeros(7);
        up[0] = 1.0;
        let e = -(&js * &up) * 0.1;
        let plain = ibvs_step_with_posture(&js, &e, &q, &chain, &opts, None).unwrap();
        assert!(plain.qdot_rad_s[0] > 0.0, "{}", &pinv * &e);
        let cmd = ibvs_step_saturated(&js, &e, &q, &chain, &opts, None, 0.01).unwrap();
        assert_eq!(cmd.saturated_joints, vec![0]);
        // Out of the task, no null-space term: joint 0 stays (up to rounding), inside its limit.
        assert!(cmd.qdot_rad_s[0].abs() < 1e-12, "{}", cmd.qdot_rad_s);
        assert!(q[0] + cmd.qdot_rad_s[0] * 0.01 <= chain.joints[0].upper_rad);
        assert!(
            cmd.qdot_rad_s.amax() > 1e-3,
            "the other joints carry the task"
        );
        let edot = &js * &cmd.qdot_rad_s;
        assert!(edot.dot(&e) < 0.0, "the error must still decrease");
        assert!(ibvs_step_saturated(&js, &e, &q, &chain, &opts, None, 0.0).is_err());
        assert!(ibvs_step_saturated(&js, &e, &q, &chain, &opts, None, f64::NAN).is_err());
    }
}
