//! The multi-task control law of step 2, Eq. 41 of dual-arm-multicamera-ibvs:
//!
//! ```text
//! q̇ = −λ (A J)⁺ A e + (I − P) α,   α = −k ∇H(q)   (H of Eq. 27)
//! ```
//!
//! # The null-space projector
//!
//! Eq. 41 prints `P = J_Rs2⁺ J_Rs2`, the projector of the **whole** 10 × 7 Jacobian. `I − J⁺J`
//! projects onto `null(J_Rs2) ⊂ null(A J_Rs2)`, so it never disturbs the active sub-tasks, but it
//! is **zero** whenever `J_Rs2` has rank 7 — the generic case away from the aligned pose with 10
//! rows, 7 joints and a camera on the arm — and then joint-limit avoidance is switched off even
//! while only 2 rows are active and 5 joint directions are free.
//! [`NullSpaceProjector::ActiveTask`] (the default) uses `P = (A J)⁺ (A J)`, the projector onto the
//! null space of the **active** task: the secondary term then acts whenever the active sub-tasks
//! leave freedom, and still does not disturb them (`A J (I − P) = 0`).
//!
//! # Other choices
//!
//! * `(·)⁺` is the SVD pseudo-inverse of [`crate::pseudo_inverse`] (relative tolerance);
//!   `(A J)⁺ A e` equals the least-squares step on the active rows only.
//! * Sign: the paper writes `+k ∇H`; as in [`crate::law`], `α = −k ∇H` with `k ≥ 0` descends the
//!   joint-limit cost.
//! * The output is scaled as a whole (direction kept) to `max_joint_speed_fraction` of the URDF
//!   speeds, as [`crate::ibvs_step`] (which computes the active-projector form: it is called with
//!   `A J` and `A e`).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_vector, ControlError, Result};
use crate::kinematics::SerialChain;
use crate::law::{ibvs_step, joint_limit_gradient, pseudo_inverse, IbvsOptions};
use crate::multitask::active::{ActiveMatrix, SubTask, SwitchEvent, SwitchThresholds};
use crate::multitask::jacobian::{MobileDesired, MULTITASK_ROWS};
use crate::robot::saturation_scale;

/// Which null-space projector the joint-limit term of Eq. 41 goes through (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NullSpaceProjector {
    /// `I − J_Rs2⁺ J_Rs2` as printed in Eq. 41 (zero when `J_Rs2` has full column rank).
    Paper,
    /// `I − (A J_Rs2)⁺ (A J_Rs2)`: the null space of the active sub-tasks.
    #[default]
    ActiveTask,
}

/// Tuning of [`multitask_step`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MultiTaskOptions {
    /// Task gain λ_R2 of Eq. 41, 1/s (≥ 0).
    pub gain_lambda: f64,
    /// Joint-limit gain k_R2 (≥ 0, `α = −k ∇H`), rad²/s.
    pub joint_limit_gain_k: f64,
    /// Norm p of the joint-limit cost of Eq. 27 (≥ 2; the paper uses 6).
    pub p_norm: f64,
    /// Relative tolerance of the pseudo-inverses (≥ 0).
    pub pinv_tolerance: f64,
    /// Joint speeds are scaled to at most this fraction of the URDF speed limits, in (0, 1].
    pub max_joint_speed_fraction: f64,
    /// When each sub-task counts as done (Eq. 31).
    pub thresholds: SwitchThresholds,
    /// Null-space projector of the joint-limit term.
    pub projector: NullSpaceProjector,
    /// How the mobile camera's desired features enter `J_Rs2` (used by callers of
    /// [`crate::multitask::multitask_jacobian`]; carried here so one options struct configures
    /// the whole step).
    pub mobile_desired: MobileDesired,
}

impl Default for MultiTaskOptions {
    fn default() -> Self {
        Self {
            gain_lambda: 1.0,
            joint_limit_gain_k: 0.2,
            p_norm: 6.0,
            pinv_tolerance: 1e-6,
            max_joint_speed_fraction: 0.2,
            thresholds: SwitchThresholds::default(),
            projector: NullSpaceProjector::default(),
            mobile_desired: MobileDesired::default(),
        }
    }
}

impl MultiTaskOptions {
    /// The gains as [`IbvsOptions`] (the law helpers' options); checks them.
    pub fn ibvs_options(&self) -> Result<IbvsOptions> {
        let o = IbvsOptions {
            gain_lambda: self.gain_lambda,
            joint_limit_gain_k: self.joint_limit_gain_k,
            p_norm: self.p_norm,
            pinv_tolerance: self.pinv_tolerance,
            max_joint_speed_fraction: self.max_joint_speed_fraction,
            posture_gain: 0.0,
        };
        o.validate()?;
        self.thresholds.validate()?;
        Ok(o)
    }
}

/// The output of [`multitask_step`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiTaskCommand {
    /// Joint velocities, rad/s (finite, within the speed limits).
    pub qdot_rad_s: DVector<f64>,
    /// The factor in (0, 1] the raw output was scaled by to respect the speed limits.
    pub saturation_scale: f64,
    /// Numerical rank of `A J_Rs2`.
    pub active_rank: usize,
    /// The sub-tasks active for this command (after this step's switch).
    pub active: Vec<SubTask>,
    /// The sub-task switched on at this step, if any.
    pub switched: Option<SwitchEvent>,
    /// The full error `e` of Eq. 29 (10 entries; ρ px, θ rad, k px, n px).
    pub error: DVector<f64>,
    /// The threshold-scaled error of each sub-task in [`SubTask::ORDER`] (≤ 1: done).
    pub scaled_errors: [f64; 4],
}

/// One step of the multi-task law (Eq. 30-31 and 41 of dual-arm-multicamera-ibvs): updates the
/// active matrix with `error` (at most one switch), then
/// `q̇ = −λ (A J)⁺ A e + (I − P)(−k ∇H)` with `P` chosen by `opts.projector`, scaled to the speed
/// limits.
///
/// * `jacobian`: `J_Rs2` (10 × n, [`crate::multitask::multitask_jacobian`]); `error`: `e`
///   ([`crate::multitask::MultiTaskFeatures::error`]).
/// * `q`: joint positions; `chain`: limits and speeds.
///
/// Fails on size mismatches, non-finite inputs, invalid options or a non-finite result.
pub fn multitask_step(
    jacobian: &DMatrix<f64>,
    error: &DVector<f64>,
    active: &mut ActiveMatrix,
    q: &DVector<f64>,
    chain: &SerialChain,
    opts: &MultiTaskOptions,
) -> Result<MultiTaskCommand> {
    let ibvs = opts.ibvs_options()?;
    let n = chain.dof();
    if jacobian.shape() != (MULTITASK_ROWS, n) {
        return Err(ControlError::DimensionMismatch {
            what: format!(
                "multi-task Jacobian J_Rs2 ({} x {}), size",
                jacobian.nrows(),
                jacobian.ncols()
            ),
            expected: MULTITASK_ROWS * n,
            found: jacobian.len(),
        });
    }
    check_finite("multi-task Jacobian J_Rs2", jacobian.iter())?;
    check_vector("multi-task error e", error, MULTITASK_ROWS)?;
    chain.check_positions(q)?;
    let before = active.events().len();
    active.update(error, &opts.thresholds)?;
    let switched = active.events().get(before).copied();
    let a = active.diagonal();
    let aj = DMatrix::from_fn(MULTITASK_ROWS, n, |i, j| a[i] * jacobian[(i, j)]);
    let ae = error.component_mul(&a);
    // The active-projector form is exactly ibvs_step on (A J, A e).
    let active_cmd = ibvs_step(&aj, &ae, q, chain, &ibvs)?;
    let (qdot_rad_s, saturation_scale_used) = match opts.projector {
        NullSpaceProjector::ActiveTask => (active_cmd.qdot_rad_s, active_cmd.saturation_scale),
        NullSpaceProjector::Paper => {
            let pinv_aj = pseudo_inverse(&aj, opts.pinv_tolerance)?;
            let pinv_j = pseudo_inverse(jacobian, opts.pinv_tolerance)?;
            let grad =
                joint_limit_gradient(q, &chain.lower_limits(), &chain.upper_limits(), opts.p_norm)?;
            let alpha = grad * -opts.joint_limit_gain_k;
            let null_space = &alpha - &pinv_j * (jacobian * &alpha);
            let raw = -(pinv_aj * &ae) * opts.gain_lambda + null_space;
            check_finite("multi-task joint velocities", raw.iter())?;
            let max = chain.max_velocities() * opts.max_joint_speed_fraction;
            let scale = saturation_scale(&raw, &max);
            (raw * scale, scale)
        }
    };
    let mut scaled_errors = [0.0; 4];
    for (slot, task) in scaled_errors.iter_mut().zip(SubTask::ORDER) {
        *slot = opts.thresholds.scaled_error(task, error)?;
    }
    Ok(MultiTaskCommand {
        qdot_rad_s,
        saturation_scale: saturation_scale_used,
        active_rank: active_cmd.jacobian_rank,
        active: active.active(),
        switched,
        error: error.clone(),
        scaled_errors,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::{solve_ik, IkOptions};
    use crate::law::joint_limit_gradient;
    use crate::multitask::jacobian::multitask_jacobian;
    use crate::multitask::scene::{Scene, PLUG_TERMINAL_M, SOCKET_TERMINAL_M, TIP_RADIUS_M};
    use crate::robot::{Robot, SimRobot};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

    /// The start: the plug turned by `angle_deg` about a tilted axis through its terminal point
    /// and moved by `offset_mm` (tool frame), from the aligned pose.
    fn start_pose(s: &Scene, angle_deg: f64, offset_mm: [f64; 3]) -> DVector<f64> {
        let goal = s.chain.forward(&s.q_goal).unwrap();
        let pt = Vector3::new(0.0, 0.0, PLUG_TERMINAL_M);
        let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, -0.6, 0.4));
        let turn = Translation3::from(pt)
            * UnitQuaternion::from_axis_angle(&axis, angle_deg.to_radians())
            * Translation3::from(-pt);
        let shift = Translation3::from(Vector3::from(offset_mm) * 1e-3);
        let target = goal * Isometry3::from(shift) * turn;
        solve_ik(&s.chain, &target, &s.q_goal, &IkOptions::default()).unwrap()
    }

    struct LoopResult {
        steps: usize,
        switch_steps: Vec<(SubTask, usize)>,
        q: DVector<f64>,
        min_margin_rad: f64,
        limit_hits: usize,
        always_in_view: bool,
        final_error: DVector<f64>,
    }

    fn run_loop(
        s: &Scene,
        q0: &DVector<f64>,
        opts: &MultiTaskOptions,
        max_steps: usize,
    ) -> LoopResult {
        let dt = 0.02;
        let mut robot = SimRobot::new(s.chain.clone(), q0.clone()).unwrap();
        let mut active = ActiveMatrix::new();
        let (lo, up) = (s.chain.lower_limits(), s.chain.upper_limits());
        let mut min_margin_rad = f64::INFINITY;
        let mut always_in_view = true;
        let mut steps = 0;
        let mut final_error = DVector::zeros(10);
        for step in 0..max_steps {
            let q = robot.joint_positions().unwrap();
            assert!(
                s.chain.within_limits(&q),
                "step {step}: joint limits crossed: {q}"
            );
            for i in 0..7 {
                min_margin_rad = min_margin_rad.min(q[i] - lo[i]).min(up[i] - q[i]);
            }
            always_in_view &= s.in_view(&q, 0.0);
            let f = s.features(&q).unwrap();
            let e = f.error();
            let j = multitask_jacobian(&s.chain, &q, &s.cameras, &f, opts.mobile_desired).unwrap();
            let cmd = multitask_step(&j, &e, &mut active, &q, &s.chain, opts).unwrap();
            assert!(cmd.qdot_rad_s.iter().all(|x| x.is_finite()));
            steps = step;
            final_error = e.clone();
            if active.is_complete() && cmd.scaled_errors.iter().all(|&x| x < 1e-3) {
                break;
            }
            robot.command_joint_velocities(&cmd.qdot_rad_s).unwrap();
            robot.advance(dt).unwrap();
        }
        LoopResult {
            steps,
            switch_steps: active
                .events()
                .iter()
                .map(|ev| (ev.activated, ev.update))
                .collect(),
            q: robot.joint_positions().unwrap(),
            min_margin_rad,
            limit_hits: robot.limit_hits(),
            always_in_view,
            final_error,
        }
    }

    /// Position error of the plug's terminal point vs the socket's (mm), angle between the plug
    /// axis and the reversed socket axis (deg), rotation about the axis from the tip marks (deg).
    fn relative_pose_error(s: &Scene, q: &DVector<f64>) -> (f64, f64, f64) {
        let tool = s.chain.forward(q).unwrap();
        let plug_t = tool * Point3::new(0.0, 0.0, PLUG_TERMINAL_M);
        let socket_t = s.base_from_socket * Point3::new(0.0, 0.0, SOCKET_TERMINAL_M);
        let plug_axis = tool * Vector3::z();
        let socket_axis = s.base_from_socket * Vector3::z();
        let axis_deg = plug_axis.angle(&(-socket_axis)).to_degrees();
        // tip marks: their directions from the terminal points, projected ⟂ to the socket axis
        let perp = |v: Vector3<f64>| v - socket_axis * socket_axis.dot(&v);
        let plug_n = tool * Point3::new(TIP_RADIUS_M, 0.0, PLUG_TERMINAL_M) - plug_t;
        let socket_n =
            s.base_from_socket * Point3::new(TIP_RADIUS_M, 0.0, SOCKET_TERMINAL_M) - socket_t;
        let roll_deg = perp(plug_n).angle(&perp(socket_n)).to_degrees();
        ((plug_t - socket_t).norm() * 1e3, axis_deg, roll_deg)
    }

    /// THE end-to-end test (no images): from 40-50 mm / 15 deg off the aligned pose, the four
    /// sub-tasks switch on in order and the plug ends aligned with the socket.
    #[test]
    fn closed_loop_aligns_the_plug_with_the_socket() {
        let s = Scene::new();
        let q0 = start_pose(&s, 15.0, [25.0, -20.0, 30.0]);
        assert!(s.in_view(&q0, 20.0), "start out of view");
        let (p0, a0, r0) = relative_pose_error(&s, &q0);
        assert!(
            (30.0..60.0).contains(&p0) && (10.0..20.0).contains(&a0.max(r0)),
            "start {p0} mm {a0} deg {r0} deg"
        );
        let opts = MultiTaskOptions::default();
        let out = run_loop(&s, &q0, &opts, 4000);
        let (p, a, r) = relative_pose_error(&s, &out.q);
        println!(
            "start {p0:.1} mm axis {a0:.2} deg roll {r0:.2} deg; after {} steps: {p:.2e} mm axis {a:.2e} deg roll {r:.2e} deg; switches {:?}; min joint margin {:.3} rad; |e| {:.2e}",
            out.steps, out.switch_steps, out.min_margin_rad, out.final_error.amax()
        );
        let order: Vec<SubTask> = out.switch_steps.iter().map(|(t, _)| *t).collect();
        assert_eq!(order, SubTask::ORDER[1..].to_vec());
        assert!(out.switch_steps.windows(2).all(|w| w[0].1 < w[1].1));
        assert!(
            p < 1.0 && a < 0.5 && r < 0.5,
            "final {p} mm, axis {a} deg, roll {r} deg"
        );
        assert_eq!(out.limit_hits, 0);
        assert!(out.min_margin_rad > 0.0);
        assert!(out.always_in_view, "a feature left an image");
        assert!(out.steps < 3999, "did not converge");
    }

    /// Only co-planar M active, λ = 0 (null-space term only): with J_Rs2 of rank 7 the paper's
    /// projector I − J⁺J is zero, so joint-limit avoidance does nothing; the active-task
    /// projector moves the joints down the cost H without changing the active features.
    #[test]
    fn active_task_projector_acts_where_the_papers_vanishes() {
        let s = Scene::new();
        let q = start_pose(&s, 15.0, [25.0, -20.0, 30.0]);
        let f = s.features(&q).unwrap();
        let j = multitask_jacobian(&s.chain, &q, &s.cameras, &f, MobileDesired::Moving).unwrap();
        let sv = j.singular_values();
        assert!(sv.min() > 1e-3 * sv.max(), "J_Rs2 should have rank 7: {sv}");
        let e = f.error();
        let base = MultiTaskOptions {
            gain_lambda: 0.0,
            joint_limit_gain_k: 1.0,
            ..MultiTaskOptions::default()
        };
        let grad = joint_limit_gradient(&q, &s.chain.lower_limits(), &s.chain.upper_limits(), 6.0)
            .unwrap();
        let run = |projector| {
            let mut a = ActiveMatrix::new();
            let cmd = multitask_step(
                &j,
                &e,
                &mut a,
                &q,
                &s.chain,
                &MultiTaskOptions { projector, ..base },
            )
            .unwrap();
            assert_eq!(cmd.active, vec![SubTask::CoPlanarMobile]);
            (cmd, a)
        };
        let (paper, _) = run(NullSpaceProjector::Paper);
        let (ours, a) = run(NullSpaceProjector::ActiveTask);
        assert!(
            paper.qdot_rad_s.norm() < 1e-9 * grad.norm(),
            "paper q̇ {}",
            paper.qdot_rad_s
        );
        assert!(
            ours.qdot_rad_s.norm() > 0.1 * grad.norm(),
            "ours q̇ {} grad {grad}",
            ours.qdot_rad_s
        );
        assert!(grad.dot(&ours.qdot_rad_s) < 0.0, "H must decrease");
        let disturbance = (a.matrix() * &j) * &ours.qdot_rad_s;
        assert!(
            disturbance.amax() < 1e-9 * j.amax() * ours.qdot_rad_s.norm(),
            "{disturbance}"
        );
        assert_eq!(ours.active_rank, 2);
    }

    /// The paper's Eq. 40 (`s*_M` constant) in the same loop: the co-planar task, driven by the
    /// wrist only, stalls with a 0.32 rad θ error in M (the socket's motion in M, which the exact
    /// derivative uses, is what lets the upper arm help) and nothing is ever switched on. The
    /// paper's projector with the exact Jacobian converges like the default.
    #[test]
    fn papers_constant_mobile_desired_stalls_where_the_exact_one_converges() {
        let s = Scene::new();
        let q0 = start_pose(&s, 15.0, [25.0, -20.0, 30.0]);
        let paper = MultiTaskOptions {
            mobile_desired: MobileDesired::Constant,
            projector: NullSpaceProjector::Paper,
            ..MultiTaskOptions::default()
        };
        let out = run_loop(&s, &q0, &paper, 1000);
        assert!(out.switch_steps.is_empty(), "{:?}", out.switch_steps);
        assert!(
            out.final_error[1].abs() > 0.1,
            "θ error in M {}",
            out.final_error[1]
        );
        let exact_paper_projector = MultiTaskOptions {
            projector: NullSpaceProjector::Paper,
            ..MultiTaskOptions::default()
        };
        let out = run_loop(&s, &q0, &exact_paper_projector, 2000);
        let (p, a, r) = relative_pose_error(&s, &out.q);
        assert!(
            p < 1.0 && a < 0.5 && r < 0.5,
            "final {p} mm, axis {a} deg, roll {r} deg"
        );
        assert_eq!(out.switch_steps.len(), 3);
    }

    #[test]
    fn options_serde_defaults_and_bad_inputs() {
        let o: MultiTaskOptions =
            serde_json::from_str(r#"{"projector": "paper", "mobile_desired": "constant"}"#)
                .unwrap();
        assert_eq!(o.projector, NullSpaceProjector::Paper);
        assert_eq!(o.mobile_desired, MobileDesired::Constant);
        assert_eq!(o.gain_lambda, MultiTaskOptions::default().gain_lambda);
        assert_eq!(
            MultiTaskOptions::default().projector,
            NullSpaceProjector::ActiveTask
        );
        assert_eq!(
            MultiTaskOptions::default().mobile_desired,
            MobileDesired::Moving
        );
        let s = Scene::new();
        let q = s.q_goal.clone();
        let mut a = ActiveMatrix::new();
        let j = DMatrix::zeros(10, 7);
        let e = DVector::zeros(10);
        let opts = MultiTaskOptions::default();
        assert!(multitask_step(&DMatrix::zeros(9, 7), &e, &mut a, &q, &s.chain, &opts).is_err());
        assert!(multitask_step(&j, &DVector::zeros(8), &mut a, &q, &s.chain, &opts).is_err());
        let mut jn = j.clone();
        jn[(3, 3)] = f64::NAN;
        assert!(multitask_step(&jn, &e, &mut a, &q, &s.chain, &opts).is_err());
        let bad = MultiTaskOptions {
            gain_lambda: -1.0,
            ..opts
        };
        assert!(multitask_step(&j, &e, &mut a, &q, &s.chain, &bad).is_err());
        assert_eq!(a.updates(), 0, "no update on rejected input");
    }
}
