//! The image-based visual servoing law with null-space joint-limit avoidance, Eq. 24-27 of
//! dual-arm-multicamera-ibvs.
//!
//! ```text
//! q̇ = -λ J⁺ e + (I - J⁺ J) α,   α = -k ∇H(q),   H(q) = ‖(q - q̄) ⊘ (q_max - q_min)‖_p
//! ```
//!
//! * `J⁺` is the true Moore–Penrose inverse (via SVD, [`pseudo_inverse`]). The paper writes
//!   `(JᵀJ)⁻¹Jᵀ`, which does not exist when `J` has rank < n — and the 8 × 7 Jacobian of 4 points of
//!   one rigid body has rank ≤ 6 — so we do not use that formula.
//! * Sign of the null-space term: the paper's Eq. 26 writes `+k ∇H` with `H` a cost to *minimise*,
//!   which needs `k < 0`. We write `α = -k ∇H` with `k > 0` (gradient descent on `H`).
//! * The whole `q̇` is then scaled (direction kept) so that `|q̇_i| <=
//!   max_joint_speed_fraction × max_velocity_i` (the chain's URDF speeds).
//!
//! [`saturated`] adds joint-limit saturation ([`ibvs_step_saturated`]).
//!
//! Pure: no clocks, no I/O.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_vector, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::robot::saturation_scale;

pub mod saturated;

pub use saturated::{ibvs_step_saturated, SaturatedCommand};

/// Tuning of [`ibvs_step`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IbvsOptions {
    /// Task gain λ of Eq. 24-26, 1/s (≥ 0).
    pub gain_lambda: f64,
    /// Joint-limit avoidance gain k (≥ 0; α = -k ∇H, see the module doc), rad²/s.
    pub joint_limit_gain_k: f64,
    /// The norm p of the joint-limit cost of Eq. 27 (≥ 2; the paper uses 6).
    pub p_norm: f64,
    /// Singular values ≤ `pinv_tolerance × σ_max` are treated as zero in `J⁺` (relative, ≥ 0).
    pub pinv_tolerance: f64,
    /// Joint speeds are scaled to at most this fraction of the URDF speed limits, in (0, 1].
    pub max_joint_speed_fraction: f64,
    /// Gain of an optional posture term added to the null-space gradient,
    /// `α += k_p (q_posture − q)` (1/s, ≥ 0; 0 = the paper's law). Used only by
    /// [`ibvs_step_with_posture`] with a posture: a 7-joint arm servoing a 6-DOF tool pose has a
    /// one-dimensional self-motion the task does not fix, and the term keeps the elbow near a
    /// taught posture. Not in the papers.
    pub posture_gain: f64,
}

impl Default for IbvsOptions {
    fn default() -> Self {
        Self {
            gain_lambda: 0.5,
            joint_limit_gain_k: 0.5,
            p_norm: 6.0,
            pinv_tolerance: 1e-6,
            max_joint_speed_fraction: 0.5,
            posture_gain: 0.0,
        }
    }
}

impl IbvsOptions {
    /// Checks every field's range (see the field docs).
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, value: f64, range: &str| {
            Err(ControlError::InvalidInput {
                what: format!("IbvsOptions::{what}"),
                problem: format!("{value} must be {range}"),
            })
        };
        if !(self.gain_lambda.is_finite() && self.gain_lambda >= 0.0) {
            return bad("gain_lambda", self.gain_lambda, "finite and >= 0");
        }
        if !(self.joint_limit_gain_k.is_finite() && self.joint_limit_gain_k >= 0.0) {
            return bad(
                "joint_limit_gain_k",
                self.joint_limit_gain_k,
                "finite and >= 0",
            );
        }
        if !(self.p_norm.is_finite() && self.p_norm >= 2.0) {
            return bad("p_norm", self.p_norm, "finite and >= 2");
        }
        if !(self.pinv_tolerance.is_finite() && self.pinv_tolerance >= 0.0) {
            return bad("pinv_tolerance", self.pinv_tolerance, "finite and >= 0");
        }
        if !(self.max_joint_speed_fraction.is_finite()
            && self.max_joint_speed_fraction > 0.0
            && self.max_joint_speed_fraction <= 1.0)
        {
            return bad(
                "max_joint_speed_fraction",
                self.max_joint_speed_fraction,
                "in (0, 1]",
            );
        }
        if !(self.posture_gain.is_finite() && self.posture_gain >= 0.0) {
            return bad("posture_gain", self.posture_gain, "finite and >= 0");
        }
        Ok(())
    }
}

/// A joint velocity command computed by [`ibvs_step`].
#[derive(Debug, Clone, PartialEq)]
pub struct JointCommand {
    /// Joint velocities, rad/s (finite, within the speed limits).
    pub qdot_rad_s: DVector<f64>,
    /// The factor in (0, 1] the raw law output was multiplied by to respect the speed limits
    /// (1 when nothing saturated).
    pub saturation_scale: f64,
    /// Numerical rank of the task Jacobian (singular values kept in `J⁺`).
    pub jacobian_rank: usize,
}

fn check_limit_vectors(
    q: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    p: f64,
) -> Result<()> {
    let n = q.len();
    check_vector("joint positions q", q, n)?;
    check_vector("lower joint limits", lower, n)?;
    check_vector("upper joint limits", upper, n)?;
    if let Some(i) = (0..n).find(|&i| upper[i] <= lower[i]) {
        return Err(ControlError::InvalidInput {
            what: format!("joint limits of joint {i}"),
            problem: format!("upper {} must exceed lower {}", upper[i], lower[i]),
        });
    }
    if !(p.is_finite() && p >= 2.0) {
        return Err(ControlError::InvalidInput {
            what: "norm p".into(),
            problem: format!("{p} must be finite and >= 2"),
        });
    }
    Ok(())
}

/// The normalised deviations `(q_i - q̄_i) / (q_max,i - q_min,i)`.
fn normalised_deviation(
    q: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> DVector<f64> {
    DVector::from_iterator(
        q.len(),
        (0..q.len()).map(|i| (q[i] - 0.5 * (lower[i] + upper[i])) / (upper[i] - lower[i])),
    )
}

/// The joint-limit cost of Eq. 27 of dual-arm-multicamera-ibvs:
/// `H(q) = ‖(q - q̄) ⊘ (q_max - q_min)‖_p`, with `q̄` the mid-range and `⊘` element-wise division.
/// Fails on mismatched lengths, non-finite values, `upper <= lower` or `p < 2`.
pub fn joint_limit_cost(
    q: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    p: f64,
) -> Result<f64> {
    check_limit_vectors(q, lower, upper, p)?;
    let x = normalised_deviation(q, lower, upper);
    let max = x.amax();
    if max == 0.0 {
        return Ok(0.0);
    }
    // scaled to avoid overflow of |x|^p
    Ok(max
        * x.iter()
            .map(|xi| (xi.abs() / max).powf(p))
            .sum::<f64>()
            .powf(1.0 / p))
}

/// The analytic gradient of [`joint_limit_cost`]:
/// `∂H/∂q_i = sign(x_i) (|x_i| / H)^(p-1) / (q_max,i - q_min,i)` with `x` the normalised
/// deviation. At `q = q̄` (`H = 0`, where the norm is not differentiable) it returns zero.
pub fn joint_limit_gradient(
    q: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    p: f64,
) -> Result<DVector<f64>> {
    let h = joint_limit_cost(q, lower, upper, p)?;
    if h == 0.0 {
        return Ok(DVector::zeros(q.len()));
    }
    let x = normalised_deviation(q, lower, upper);
    Ok(DVector::from_iterator(
        q.len(),
        (0..q.len())
            .map(|i| x[i].signum() * (x[i].abs() / h).powf(p - 1.0) / (upper[i] - lower[i])),
    ))
}

/// Moore–Penrose inverse via SVD and its numerical rank: singular values ≤ `tol × σ_max` are
/// treated as zero.
fn pseudo_inverse_and_rank(j: &DMatrix<f64>, tol: f64) -> Result<(DMatrix<f64>, usize)> {
    check_finite("matrix to pseudo-invert", j.iter())?;
    if !(tol.is_finite() && tol >= 0.0) {
        return Err(ControlError::InvalidInput {
            what: "pseudo-inverse tolerance".into(),
            problem: format!("{tol} must be finite and >= 0"),
        });
    }
    let (m, n) = j.shape();
    if m == 0 || n == 0 {
        return Ok((DMatrix::zeros(n, m), 0));
    }
    let svd =
        nalgebra::SVD::try_new(j.clone(), true, true, f64::EPSILON, 10_000).ok_or_else(|| {
            ControlError::Singular {
                what: "SVD of the matrix to pseudo-invert".into(),
                problem: "did not converge".into(),
            }
        })?;
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(ControlError::Singular {
            what: "SVD of the matrix to pseudo-invert".into(),
            problem: "no singular vectors".into(),
        });
    };
    let sigma_max = svd.singular_values.max();
    let threshold = tol * sigma_max;
    let mut pinv = DMatrix::zeros(n, m);
    let mut rank = 0;
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s > threshold && s > 0.0 {
            rank += 1;
            pinv += (v_t.row(k).transpose() / s) * u.column(k).transpose();
        }
    }
    Ok((pinv, rank))
}

/// The Moore–Penrose pseudo-inverse `J⁺` (n × m) of `j` (m × n) via SVD, singular values
/// `<= tol × σ_max` treated as zero (relative tolerance). Used for Eq. 24-26 of
/// dual-arm-multicamera-ibvs instead of the paper's `(JᵀJ)⁻¹Jᵀ`, which does not exist when `J`
/// is rank deficient (see the module doc). Fails on a non-finite `j` or `tol`, or if the SVD does
/// not converge.
pub fn pseudo_inverse(j: &DMatrix<f64>, tol: f64) -> Result<DMatrix<f64>> {
    pseudo_inverse_and_rank(j, tol).map(|(pinv, _)| pinv)
}

/// One step of the IBVS law with joint-limit avoidance (Eq. 26 / 28 of
/// dual-arm-multicamera-ibvs): `q̇ = -λ J⁺ e + (I - J⁺J) α`, `α = -k ∇H(q)` (Eq. 27), scaled as a
/// whole so that `|q̇_i| <= max_joint_speed_fraction × chain.joints[i].max_velocity_rad_s`.
///
/// * `jacobian`: the task Jacobian `J_s` (m × n, `ṡ = J_s q̇`, e.g.
///   [`crate::eye_to_hand_point_jacobian`]); `error`: `e = s - s*` (m).
/// * `q`: current joint positions (n); `chain`: gives the limits and speeds (n joints).
///
/// Fails on size mismatches, non-finite inputs, invalid options or a non-finite result.
pub fn ibvs_step(
    jacobian: &DMatrix<f64>,
    error: &DVector<f64>,
    q: &DVector<f64>,
    chain: &SerialChain,
    opts: &IbvsOptions,
) -> Result<JointCommand> {
    ibvs_step_with_posture(jacobian, error, q, chain, opts, None)
}

/// [`ibvs_step`] with the null-space gradient `α = −k ∇H + k_p (q_posture − q)`
/// ([`IbvsOptions::posture_gain`]); `posture = None` or `posture_gain = 0` is [`ibvs_step`].
/// Fails as [`ibvs_step`], and on a posture of the wrong size or non-finite.
pub fn ibvs_step_with_posture(
    jacobian: &DMatrix<f64>,
    error: &DVector<f64>,
    q: &DVector<f64>,
    chain: &SerialChain,
    opts: &IbvsOptions,
    posture: Option<&DVector<f64>>,
) -> Result<JointCommand> {
    opts.validate()?;
    let n = chain.dof();
    if jacobian.ncols() != n {
        return Err(ControlError::DimensionMismatch {
            what: "task Jacobian columns".into(),
            expected: n,
            found: jacobian.ncols(),
        });
    }
    check_vector("task error e", error, jacobian.nrows())?;
    chain.check_positions(q)?;
    let (pinv, jacobian_rank) = pseudo_inverse_and_rank(jacobian, opts.pinv_tolerance)?;
    let task = -(&pinv * error) * opts.gain_lambda;
    let grad = joint_limit_gradient(q, &chain.lower_limits(), &chain.upper_limits(), opts.p_norm)?;
    let mut alpha = grad * -opts.joint_limit_gain_k;
    if let Some(qp) = posture {
        check_vector("posture q", qp, n)?;
        if opts.posture_gain > 0.0 {
            alpha += (qp - q) * opts.posture_gain;
        }
    }
    let null_space = &alpha - &pinv * (jacobian * &alpha);
    let raw = task + null_space;
    check_finite("IBVS joint velocities", raw.iter())?;
    let max = chain.max_velocities() * opts.max_joint_speed_fraction;
    check_finite("joint speed limits", max.iter())?;
    if let Some(i) = (0..n).find(|&i| max[i] <= 0.0) {
        return Err(ControlError::InvalidInput {
            what: format!("velocity limit of joint {}", chain.joints[i].name),
            problem: format!("{} must be > 0", chain.joints[i].max_velocity_rad_s),
        });
    }
    let scale = saturation_scale(&raw, &max);
    Ok(JointCommand {
        qdot_rad_s: raw * scale,
        saturation_scale: scale,
        jacobian_rank,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn posture_term_moves_only_in_the_null_space_and_towards_the_posture() {
        let chain = right_arm(0.0);
        let q = q_star();
        let qp = DVector::from_vec(vec![1.2, 0.1, 0.4, -0.9, 0.2, 0.6, 0.9]);
        let j6 = chain.jacobian(&q).unwrap();
        let j = DMatrix::from_iterator(6, 7, j6.iter().copied());
        let opts = IbvsOptions {
            joint_limit_gain_k: 0.0,
            posture_gain: 1.0,
            max_joint_speed_fraction: 1.0,
            ..IbvsOptions::default()
        };
        let zero = DVector::zeros(6);
        let cmd = ibvs_step_with_posture(&j, &zero, &q, &chain, &opts, Some(&qp)).unwrap();
        // No tool motion, and the posture error shrinks to first order.
        assert!(
            (&j * &cmd.qdot_rad_s).amax() < 1e-9,
            "{}",
            &j * &cmd.qdot_rad_s
        );
        assert!(cmd.qdot_rad_s.dot(&(&qp - &q)) > 1e-6);
        // Without a posture, or with gain 0, it is ibvs_step.
        let plain = ibvs_step(&j, &zero, &q, &chain, &opts).unwrap();
        assert_eq!(plain.qdot_rad_s.amax(), 0.0);
        let off = IbvsOptions {
            posture_gain: 0.0,
            ..opts
        };
        let none = ibvs_step_with_posture(&j, &zero, &q, &chain, &off, Some(&qp)).unwrap();
        assert_eq!(none.qdot_rad_s, plain.qdot_rad_s);
        assert!(
            ibvs_step_with_posture(&j, &zero, &q, &chain, &opts, Some(&DVector::zeros(3))).is_err()
        );
    }
    use crate::eye_to_hand::eye_to_hand_point_jacobian;
    use crate::eye_to_hand::tests::observe;
    use crate::robot::{Robot, SimRobot};
    use crate::sda5f::right_arm;
    use crate::view::look_at;
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vservo_calib::{pose_distance, Camera, ImagePoint};

    /// The goal pose: a well-conditioned right-arm pose (smallest singular value of the 6 × 7
    /// Jacobian 0.167), tool 0.71 m in front of the base, tool z (the marker plane normal)
    /// pointing forward (+x), towards the camera. (q = 0.3…0.9 is regular too but its smallest
    /// singular value is only 0.045, too close to a singularity for a 30 mm / 10 deg start.)
    fn q_star() -> DVector<f64> {
        DVector::from_vec(vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7])
    }

    /// The fixed camera of the law tests: 1 m in front of (+x) the tool at `q`, 0.2 m above,
    /// looking at it with base z up.
    fn scene_at(chain: &SerialChain, q: &DVector<f64>) -> (Camera, Isometry3<f64>) {
        let tool = chain.forward(q).unwrap().translation.vector;
        let eye = Point3::from(tool + Vector3::new(1.0, 0.0, 0.2));
        (
            Camera::from_hfov(60.0, 640, 480).unwrap(),
            look_at(eye, Point3::from(tool), Vector3::z()).unwrap(),
        )
    }

    fn scene(chain: &SerialChain) -> (Camera, Isometry3<f64>) {
        scene_at(chain, &q_star())
    }

    fn task(
        chain: &SerialChain,
        cam: &Camera,
        cam_from_base: &Isometry3<f64>,
        q: &DVector<f64>,
    ) -> (DMatrix<f64>, Vec<(ImagePoint, f64)>) {
        let obs = observe(chain, cam, cam_from_base, q).unwrap();
        let js = eye_to_hand_point_jacobian(
            cam,
            cam_from_base,
            &chain.jacobian(q).unwrap(),
            &chain.forward(q).unwrap(),
            &obs,
        )
        .unwrap();
        (js, obs)
    }

    fn feature_error(obs: &[(ImagePoint, f64)], desired: &[(ImagePoint, f64)]) -> DVector<f64> {
        DVector::from_iterator(
            2 * obs.len(),
            obs.iter()
                .zip(desired)
                .flat_map(|((s, _), (d, _))| [s.u_px - d.u_px, s.v_px - d.v_px]),
        )
    }

    fn max_point_error_px(e: &DVector<f64>) -> f64 {
        (0..e.len() / 2)
            .map(|i| e[2 * i].hypot(e[2 * i + 1]))
            .fold(0.0, f64::max)
    }

    /// Newton steps on the tool pose error (position, rotation log), minimal-norm update.
    fn inverse_kinematics(
        chain: &SerialChain,
        q_start: &DVector<f64>,
        target: &Isometry3<f64>,
    ) -> DVector<f64> {
        let mut q = q_start.clone();
        for _ in 0..50 {
            let t = chain.forward(&q).unwrap();
            let dp = target.translation.vector - t.translation.vector;
            let dr = (target.rotation * t.rotation.inverse()).scaled_axis();
            let err = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
            if err.norm() < 1e-13 {
                break;
            }
            let j = chain.jacobian(&q).unwrap();
            let jd = DMatrix::from_iterator(6, 7, j.iter().copied());
            q +=
                pseudo_inverse(&jd, 1e-9).unwrap() * DVector::from_iterator(6, err.iter().copied());
        }
        q
    }

    fn grad_fd(q: &DVector<f64>, lo: &DVector<f64>, up: &DVector<f64>, p: f64) -> DVector<f64> {
        let h = 1e-6;
        DVector::from_iterator(
            q.len(),
            (0..q.len()).map(|i| {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[i] += h;
                qm[i] -= h;
                (joint_limit_cost(&qp, lo, up, p).unwrap()
                    - joint_limit_cost(&qm, lo, up, p).unwrap())
                    / (2.0 * h)
            }),
        )
    }

    #[test]
    fn cost_examples_and_errors() {
        let lo = DVector::from_vec(vec![-1.0, 0.0]);
        let up = DVector::from_vec(vec![1.0, 4.0]);
        assert_eq!(
            joint_limit_cost(&DVector::from_vec(vec![0.0, 2.0]), &lo, &up, 6.0).unwrap(),
            0.0
        );
        assert_eq!(
            joint_limit_gradient(&DVector::from_vec(vec![0.0, 2.0]), &lo, &up, 6.0).unwrap(),
            DVector::zeros(2)
        );
        // x = (0.5, 0.25), p = 2: sqrt(0.25 + 0.0625)
        let h = joint_limit_cost(&DVector::from_vec(vec![1.0, 3.0]), &lo, &up, 2.0).unwrap();
        assert!((h - 0.3125f64.sqrt()).abs() < 1e-12);
        assert!(joint_limit_cost(&DVector::zeros(3), &lo, &up, 6.0).is_err());
        assert!(joint_limit_cost(&DVector::zeros(2), &up, &lo, 6.0).is_err());
        assert!(joint_limit_cost(&DVector::zeros(2), &lo, &up, 1.0).is_err());
        assert!(
            joint_limit_gradient(&DVector::from_vec(vec![f64::NAN, 0.0]), &lo, &up, 6.0).is_err()
        );
    }

    #[test]
    fn pseudo_inverse_is_moore_penrose_for_rank_deficient() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // 8 x 7 of rank 5
        let a = DMatrix::from_fn(8, 5, |_, _| rng.gen_range(-1.0..1.0));
        let b = DMatrix::from_fn(5, 7, |_, _| rng.gen_range(-1.0..1.0));
        let j = &a * &b;
        let (p, rank) = pseudo_inverse_and_rank(&j, 1e-9).unwrap();
        assert_eq!(rank, 5);
        assert!((&j * &p * &j - &j).norm() < 1e-10);
        assert!((&p * &j * &p - &p).norm() < 1e-10);
        assert!(((&j * &p).transpose() - &j * &p).norm() < 1e-10);
        assert!(((&p * &j).transpose() - &p * &j).norm() < 1e-10);
        // wide, full row rank: J J⁺ = I
        let w = DMatrix::from_fn(6, 7, |_, _| rng.gen_range(-1.0..1.0));
        let wp = pseudo_inverse(&w, 1e-9).unwrap();
        assert!(
            (&w * &wp - DMatrix::identity(6, 6)).norm() < 1e-10,
            "J J⁺ = {}",
            &w * &wp
        );
        // full column rank: equals (JᵀJ)⁻¹Jᵀ
        let f = DMatrix::from_fn(8, 6, |_, _| rng.gen_range(-1.0..1.0));
        let classic = (f.transpose() * &f).try_inverse().unwrap() * f.transpose();
        assert!((pseudo_inverse(&f, 1e-9).unwrap() - classic).norm() < 1e-10);
        let mut bad = f.clone();
        bad[(0, 0)] = f64::INFINITY;
        assert!(pseudo_inverse(&bad, 1e-9).is_err());
        assert_eq!(
            pseudo_inverse(&DMatrix::zeros(0, 3), 1e-9).unwrap().shape(),
            (3, 0)
        );
    }

    #[test]
    fn options_default_validate_and_serde() {
        let o = IbvsOptions::default();
        o.validate().unwrap();
        assert_eq!(o.p_norm, 6.0);
        let parsed: IbvsOptions = serde_json::from_str(r#"{"gain_lambda": 2.0}"#).unwrap();
        assert_eq!(
            parsed,
            IbvsOptions {
                gain_lambda: 2.0,
                ..IbvsOptions::default()
            }
        );
        assert!(IbvsOptions {
            max_joint_speed_fraction: 0.0,
            ..o
        }
        .validate()
        .is_err());
        assert!(IbvsOptions { p_norm: 1.0, ..o }.validate().is_err());
        assert!(IbvsOptions {
            gain_lambda: f64::NAN,
            ..o
        }
        .validate()
        .is_err());
    }

    #[test]
    fn step_rejects_bad_inputs() {
        let chain = right_arm(0.0);
        let (cam, cam_from_base) = scene(&chain);
        let (js, _) = task(&chain, &cam, &cam_from_base, &q_star());
        let o = IbvsOptions::default();
        assert!(ibvs_step(&js, &DVector::zeros(7), &q_star(), &chain, &o).is_err());
        assert!(ibvs_step(&js, &DVector::zeros(8), &DVector::zeros(6), &chain, &o).is_err());
        let mut e = DVector::zeros(8);
        e[1] = f64::NAN;
        assert!(matches!(
            ibvs_step(&js, &e, &q_star(), &chain, &o),
            Err(ControlError::NonFinite { .. })
        ));
        let js6 = js.columns(0, 6).into_owned();
        assert!(ibvs_step(&js6, &DVector::zeros(8), &q_star(), &chain, &o).is_err());
    }

    /// (a) The null-space term does not change ṡ: J (I - J⁺J) α ≈ 0 for the 8 × 7, rank-6 point
    /// Jacobian, and the command with e = 0 produces ṡ ≈ 0.
    #[test]
    fn null_space_term_does_not_move_the_features() {
        let chain = right_arm(0.0);
        let (cam, cam_from_base) = scene(&chain);
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for _ in 0..20 {
            let q = DVector::from_fn(7, |i, _| q_star()[i] + rng.gen_range(-0.2..0.2));
            let (js, _) = task(&chain, &cam, &cam_from_base, &q);
            let alpha = DVector::from_fn(7, |_, _| rng.gen_range(-1.0..1.0));
            let (p, rank) = pseudo_inverse_and_rank(&js, 1e-6).unwrap();
            assert_eq!(rank, 6);
            let n = DMatrix::identity(7, 7) - &p * &js;
            let sdot = &js * (&n * &alpha);
            assert!(
                sdot.norm() < 1e-9 * js.norm() * alpha.norm(),
                "J N α = {sdot}"
            );
            let cmd = ibvs_step(
                &js,
                &DVector::zeros(8),
                &q,
                &chain,
                &IbvsOptions {
                    joint_limit_gain_k: 5.0,
                    ..IbvsOptions::default()
                },
            )
            .unwrap();
            assert!(cmd.qdot_rad_s.norm() > 1e-6, "null-space motion expected");
            assert!((&js * &cmd.qdot_rad_s).norm() < 1e-9 * js.norm() * cmd.qdot_rad_s.norm());
        }
    }

    /// (b) With the task satisfied (e = 0) and the E joint near its upper limit, the self-motion
    /// decreases H at every step and keeps the tool (and so the features) in place. (The
    /// self-motion of this near-SRS arm is mostly S and E; U, the elbow, hardly takes part, so a
    /// U near its limit could not be relieved.)
    #[test]
    fn self_motion_decreases_joint_limit_cost_near_a_limit() {
        let chain = right_arm(0.0);
        let mut q0 = q_star();
        q0[2] = 2.8; // E, upper limit 2.95
        let (cam, cam_from_base) = scene_at(&chain, &q0);
        let tool0 = chain.forward(&q0).unwrap();
        let mut robot = SimRobot::new(chain.clone(), q0.clone()).unwrap();
        let opts = IbvsOptions {
            joint_limit_gain_k: 2.0,
            ..IbvsOptions::default()
        };
        let (lo, up) = (chain.lower_limits(), chain.upper_limits());
        let mut h_prev = joint_limit_cost(&q0, &lo, &up, opts.p_norm).unwrap();
        let h_start = h_prev;
        for _ in 0..100 {
            let q = robot.joint_positions().unwrap();
            let (js, _) = task(&chain, &cam, &cam_from_base, &q);
            let cmd = ibvs_step(&js, &DVector::zeros(8), &q, &chain, &opts).unwrap();
            robot.command_joint_velocities(&cmd.qdot_rad_s).unwrap();
            robot.advance(0.02).unwrap();
            let h =
                joint_limit_cost(&robot.joint_positions().unwrap(), &lo, &up, opts.p_norm).unwrap();
            assert!(h < h_prev, "H rose from {h_prev} to {h}");
            h_prev = h;
        }
        let q = robot.joint_positions().unwrap();
        let (dist_m, angle_deg) = pose_distance(&tool0, &chain.forward(&q).unwrap());
        assert!(
            h_prev < h_start - 0.01,
            "H only went from {h_start} to {h_prev}"
        );
        println!(
            "self-motion: H {h_start:.4} -> {h_prev:.4}, E {:.3} -> {:.3} rad",
            q0[2], q[2]
        );
        assert!(
            q[2] < 2.8 - 0.05,
            "E should move away from its limit: {}",
            q[2]
        );
        assert!(
            dist_m < 1e-3 && angle_deg < 0.1,
            "tool drifted {dist_m} m, {angle_deg} deg"
        );
        assert_eq!(robot.limit_hits(), 0);
    }

    /// (c) Closed loop without images: 4 points on the right tool seen by a fixed camera; the arm
    /// starts 30 mm / 10 deg from the goal pose and must converge to < 0.1 px.
    #[test]
    fn closed_loop_converges_to_goal_pose() {
        let chain = right_arm(0.0);
        let (cam, cam_from_base) = scene(&chain);
        let goal = chain.forward(&q_star()).unwrap();
        let (_, desired) = task(&chain, &cam, &cam_from_base, &q_star());
        // start pose: 30 mm along a diagonal, 10 deg about a skew axis (both in the base frame)
        let offset = Vector3::new(1.0, -1.0, 1.0).normalize() * 0.03;
        let rot = UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, 2.0, -1.0).normalize() * 10f64.to_radians(),
        );
        let start = Isometry3::from_parts(
            Translation3::from(goal.translation.vector + offset),
            rot * goal.rotation,
        );
        let q0 = inverse_kinematics(&chain, &q_star(), &start);
        let (d0, a0) = pose_distance(&chain.forward(&q0).unwrap(), &goal);
        assert!(
            (d0 - 0.03).abs() < 1e-6 && (a0 - 10.0).abs() < 1e-4,
            "start pose {d0} m {a0} deg"
        );
        let mut robot = SimRobot::new(chain.clone(), q0).unwrap();
        let opts = IbvsOptions {
            gain_lambda: 1.0,
            ..IbvsOptions::default()
        };
        let mut steps = 0;
        let mut err_px = f64::INFINITY;
        let mut initial_err_px = None;
        while steps < 1000 {
            let q = robot.joint_positions().unwrap();
            assert!(chain.within_limits(&q));
            let (js, obs) = task(&chain, &cam, &cam_from_base, &q);
            assert!(
                obs.iter().all(|(p, _)| cam.contains(p, 0.0)),
                "a marker left the image"
            );
            let e = feature_error(&obs, &desired);
            err_px = max_point_error_px(&e);
            initial_err_px.get_or_insert(err_px);
            if err_px < 0.1 {
                break;
            }
            let cmd = ibvs_step(&js, &e, &q, &chain, &opts).unwrap();
            assert!(cmd.qdot_rad_s.iter().all(|v| v.is_finite()));
            robot.command_joint_velocities(&cmd.qdot_rad_s).unwrap();
            robot.advance(0.02).unwrap();
            steps += 1;
        }
        let q = robot.joint_positions().unwrap();
        let (dist_m, angle_deg) = pose_distance(&chain.forward(&q).unwrap(), &goal);
        println!("closed loop: initial {:.2} px, final {err_px:.4} px after {steps} steps, pose error {:.4} mm {:.4} deg", initial_err_px.unwrap_or(0.0), dist_m * 1e3, angle_deg);
        assert!(
            err_px < 0.1,
            "no convergence: {err_px} px after {steps} steps"
        );
        assert!(steps < 600, "too slow: {steps} steps");
        assert!(
            dist_m < 1e-3 && angle_deg < 0.2,
            "final pose error {dist_m} m, {angle_deg} deg"
        );
        assert_eq!(robot.limit_hits(), 0);
    }

    /// (d) Saturation scales the whole vector: the direction is kept and the limiting joint sits
    /// exactly at fraction × its speed limit.
    #[test]
    fn saturation_keeps_direction() {
        let chain = right_arm(0.0);
        let (cam, cam_from_base) = scene(&chain);
        let (js, _) = task(&chain, &cam, &cam_from_base, &q_star());
        let e = DVector::from_vec(vec![300.0, -200.0, 250.0, 100.0, -300.0, 50.0, 0.0, 400.0]);
        let opts = IbvsOptions::default();
        let cmd = ibvs_step(&js, &e, &q_star(), &chain, &opts).unwrap();
        let pinv = pseudo_inverse(&js, opts.pinv_tolerance).unwrap();
        let grad = joint_limit_gradient(
            &q_star(),
            &chain.lower_limits(),
            &chain.upper_limits(),
            opts.p_norm,
        )
        .unwrap();
        let alpha = grad * -opts.joint_limit_gain_k;
        let raw = -(&pinv * &e) * opts.gain_lambda + &alpha - &pinv * (&js * &alpha);
        assert!(cmd.saturation_scale < 1.0);
        assert!((&cmd.qdot_rad_s - &raw * cmd.saturation_scale).norm() < 1e-12 * raw.norm());
        let cos = cmd.qdot_rad_s.dot(&raw) / (cmd.qdot_rad_s.norm() * raw.norm());
        assert!((cos - 1.0).abs() < 1e-12);
        let ratios: Vec<f64> = cmd
            .qdot_rad_s
            .iter()
            .zip(chain.max_velocities().iter())
            .map(|(v, m)| v.abs() / (opts.max_joint_speed_fraction * m))
            .collect();
        let worst = ratios.iter().cloned().fold(0.0, f64::max);
        assert!((worst - 1.0).abs() < 1e-12, "ratios {ratios:?}");
        // small error: no saturation
        let small = ibvs_step(&js, &(e * 1e-3), &q_star(), &chain, &opts).unwrap();
        assert_eq!(small.saturation_scale, 1.0);
    }

    proptest! {
        #[test]
        fn gradient_matches_finite_differences(u in prop::collection::vec(0.02f64..0.98, 7), p in 2.0f64..8.0) {
            let chain = right_arm(0.0);
            let (lo, up) = (chain.lower_limits(), chain.upper_limits());
            let q = DVector::from_fn(7, |i, _| lo[i] + u[i] * (up[i] - lo[i]));
            let g = joint_limit_gradient(&q, &lo, &up, p).unwrap();
            let fd = grad_fd(&q, &lo, &up, p);
            prop_assert!((&g - &fd).norm() < 1e-6 * (1.0 + g.norm()), "analytic {g} fd {fd}");
        }
    }
}
