//! The four sub-tasks of step 2 and the active matrix that switches them on in sequence
//! (Eq. 29-31 of dual-arm-multicamera-ibvs).
//!
//! The paper: `A = diag{A_2, A_3, A_4, A_5}` with `A_2 = 0 → I` (on from the start),
//! `A_3 = 0 → I when e_R2 = 0`, `A_4 = 0 → I when e_R3 = 0`, `A_5 = 0 → I when e_R4 = 0`.
//! "= 0" is implemented as "below its threshold" ([`SwitchThresholds`]), a switched-on sub-task
//! stays on (the paper only switches 0 → I), and at most one sub-task is switched on per
//! [`ActiveMatrix::update`] (one control step), each switch recorded as a [`SwitchEvent`].
//!
//! # Mixed units
//!
//! A sub-task mixes px and rad, so its "error norm" is the threshold-scaled infinity norm
//! ([`SwitchThresholds::scaled_error`]): `max(|e_ρ|/ρ_thr, |e_θ|/θ_thr)` for a line sub-task,
//! `max(|e_k|/k_thr, ‖e_n‖/n_thr)` for a co-point sub-task (`‖e_n‖` the pixel distance of the tip
//! points). The sub-task is satisfied when it is ≤ 1, i.e. every component is within its own
//! threshold.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{check_vector, ControlError, Result};
use crate::multitask::jacobian::MULTITASK_ROWS;

/// One sub-task of Eq. 29 of dual-arm-multicamera-ibvs, in the order they are switched on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SubTask {
    /// `e_R2`: co-planar constraint, (ρ, θ) of the plug vs the socket in the mobile camera (Eq. 14).
    CoPlanarMobile,
    /// `e_R3`: co-linear constraint, (ρ, θ) in the fixed camera (Eq. 15).
    CoLinearFixed,
    /// `e_R4`: co-point constraint, (k, n) in the mobile camera (Eq. 16).
    CoPointMobile,
    /// `e_R5`: co-point constraint, (k, n) in the fixed camera (Eq. 17).
    CoPointFixed,
}

impl SubTask {
    /// The sub-tasks in switching order.
    pub const ORDER: [SubTask; 4] = [
        SubTask::CoPlanarMobile,
        SubTask::CoLinearFixed,
        SubTask::CoPointMobile,
        SubTask::CoPointFixed,
    ];

    /// Its rows in the 10-vector error and in `J_Rs2`: 0-1, 2-3, 4-6, 7-9.
    pub fn rows(self) -> Range<usize> {
        match self {
            SubTask::CoPlanarMobile => 0..2,
            SubTask::CoLinearFixed => 2..4,
            SubTask::CoPointMobile => 4..7,
            SubTask::CoPointFixed => 7..10,
        }
    }

    /// Its position in [`SubTask::ORDER`].
    pub fn index(self) -> usize {
        match self {
            SubTask::CoPlanarMobile => 0,
            SubTask::CoLinearFixed => 1,
            SubTask::CoPointMobile => 2,
            SubTask::CoPointFixed => 3,
        }
    }

    /// A short name ("co-planar M", ...).
    pub fn name(self) -> &'static str {
        match self {
            SubTask::CoPlanarMobile => "co-planar M",
            SubTask::CoLinearFixed => "co-linear F",
            SubTask::CoPointMobile => "co-point M",
            SubTask::CoPointFixed => "co-point F",
        }
    }
}

/// Per-sub-task, per-component thresholds below which a sub-task counts as done ("e = 0" of
/// Eq. 31). Units in the names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SwitchThresholds {
    /// Co-planar M: |ρ − ρ*|, px.
    pub co_planar_rho_px: f64,
    /// Co-planar M: |θ − θ*|, rad.
    pub co_planar_theta_rad: f64,
    /// Co-linear F: |ρ − ρ*|, px.
    pub co_linear_rho_px: f64,
    /// Co-linear F: |θ − θ*|, rad.
    pub co_linear_theta_rad: f64,
    /// Co-point M: |k − k*|, px.
    pub co_point_mobile_k_px: f64,
    /// Co-point M: ‖n − n*‖, px.
    pub co_point_mobile_n_px: f64,
    /// Co-point F: |k − k*|, px (switches nothing; tells when the whole task is done).
    pub co_point_fixed_k_px: f64,
    /// Co-point F: ‖n − n*‖, px (as `co_point_fixed_k_px`).
    pub co_point_fixed_n_px: f64,
}

impl Default for SwitchThresholds {
    fn default() -> Self {
        Self {
            co_planar_rho_px: 2.0,
            co_planar_theta_rad: 0.01,
            co_linear_rho_px: 2.0,
            co_linear_theta_rad: 0.01,
            co_point_mobile_k_px: 2.0,
            co_point_mobile_n_px: 2.0,
            co_point_fixed_k_px: 1.0,
            co_point_fixed_n_px: 1.0,
        }
    }
}

impl SwitchThresholds {
    /// Checks that every threshold is finite and > 0.
    pub fn validate(&self) -> Result<()> {
        let all = [
            ("co_planar_rho_px", self.co_planar_rho_px),
            ("co_planar_theta_rad", self.co_planar_theta_rad),
            ("co_linear_rho_px", self.co_linear_rho_px),
            ("co_linear_theta_rad", self.co_linear_theta_rad),
            ("co_point_mobile_k_px", self.co_point_mobile_k_px),
            ("co_point_mobile_n_px", self.co_point_mobile_n_px),
            ("co_point_fixed_k_px", self.co_point_fixed_k_px),
            ("co_point_fixed_n_px", self.co_point_fixed_n_px),
        ];
        match all.iter().find(|(_, x)| !(x.is_finite() && *x > 0.0)) {
            Some((name, x)) => Err(ControlError::InvalidInput {
                what: format!("SwitchThresholds::{name}"),
                problem: format!("{x} must be finite and > 0"),
            }),
            None => Ok(()),
        }
    }

    /// The threshold-scaled infinity norm of `task`'s part of the 10-vector `error` (module doc):
    /// ≤ 1 when every component is within its threshold. Fails on a wrong length or non-finite
    /// error.
    pub fn scaled_error(&self, task: SubTask, error: &DVector<f64>) -> Result<f64> {
        check_vector("multi-task error e", error, MULTITASK_ROWS)?;
        let r = task.rows().start;
        Ok(match task {
            SubTask::CoPlanarMobile => (error[r].abs() / self.co_planar_rho_px)
                .max(error[r + 1].abs() / self.co_planar_theta_rad),
            SubTask::CoLinearFixed => (error[r].abs() / self.co_linear_rho_px)
                .max(error[r + 1].abs() / self.co_linear_theta_rad),
            SubTask::CoPointMobile => (error[r].abs() / self.co_point_mobile_k_px)
                .max(error[r + 1].hypot(error[r + 2]) / self.co_point_mobile_n_px),
            SubTask::CoPointFixed => (error[r].abs() / self.co_point_fixed_k_px)
                .max(error[r + 1].hypot(error[r + 2]) / self.co_point_fixed_n_px),
        })
    }
}

/// A sub-task being switched on by [`ActiveMatrix::update`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwitchEvent {
    /// The number of the update (0-based) at which it happened.
    pub update: usize,
    /// The sub-task switched on.
    pub activated: SubTask,
    /// The scaled error ([`SwitchThresholds::scaled_error`]) of the previous sub-task that
    /// triggered it (≤ 1).
    pub trigger_scaled_error: f64,
}

/// The active matrix `A` of Eq. 30-31 of dual-arm-multicamera-ibvs as a state machine: the first
/// `active_count` sub-tasks of [`SubTask::ORDER`] are active (co-planar M from the start).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActiveMatrix {
    active_count: usize,
    updates: usize,
    events: Vec<SwitchEvent>,
}

impl Default for ActiveMatrix {
    fn default() -> Self {
        Self::new()
    }
}

impl ActiveMatrix {
    /// Only co-planar M active (`A_2 = I`, the others 0).
    pub fn new() -> Self {
        Self {
            active_count: 1,
            updates: 0,
            events: Vec::new(),
        }
    }

    /// Every sub-task active (`A = I`).
    pub fn all_active() -> Self {
        Self {
            active_count: SubTask::ORDER.len(),
            updates: 0,
            events: Vec::new(),
        }
    }

    /// Switches on the next sub-task when the last active one is within its thresholds (at most
    /// one switch per call) and returns it. Fails on a bad error vector or thresholds.
    pub fn update(
        &mut self,
        error: &DVector<f64>,
        thresholds: &SwitchThresholds,
    ) -> Result<Option<SubTask>> {
        thresholds.validate()?;
        let update = self.updates;
        self.updates += 1;
        let last = SubTask::ORDER[self.active_count - 1];
        let scaled = thresholds.scaled_error(last, error)?;
        if self.active_count < SubTask::ORDER.len() && scaled <= 1.0 {
            let next = SubTask::ORDER[self.active_count];
            self.active_count += 1;
            self.events.push(SwitchEvent {
                update,
                activated: next,
                trigger_scaled_error: scaled,
            });
            return Ok(Some(next));
        }
        Ok(None)
    }

    /// The active sub-tasks, in order.
    pub fn active(&self) -> Vec<SubTask> {
        SubTask::ORDER[..self.active_count].to_vec()
    }

    /// True when `task` is active.
    pub fn is_active(&self, task: SubTask) -> bool {
        task.index() < self.active_count
    }

    /// True when all four sub-tasks are active.
    pub fn is_complete(&self) -> bool {
        self.active_count == SubTask::ORDER.len()
    }

    /// The diagonal of `A` (10 entries, 1 for the rows of active sub-tasks, else 0).
    pub fn diagonal(&self) -> DVector<f64> {
        let mut d = DVector::zeros(MULTITASK_ROWS);
        for task in self.active() {
            d.rows_mut(task.rows().start, task.rows().len()).fill(1.0);
        }
        d
    }

    /// `A` itself (10 × 10 diagonal).
    pub fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&self.diagonal())
    }

    /// The switch events so far.
    pub fn events(&self) -> &[SwitchEvent] {
        &self.events
    }

    /// How many times [`ActiveMatrix::update`] was called.
    pub fn updates(&self) -> usize {
        self.updates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn switches_in_order_one_per_update_and_stays_on() {
        let th = SwitchThresholds::default();
        let mut a = ActiveMatrix::new();
        assert_eq!(a.active(), vec![SubTask::CoPlanarMobile]);
        assert_eq!(a.diagonal().sum(), 2.0);
        // co-planar not yet done (θ too large although ρ is fine)
        let mut e = DVector::from_element(10, 100.0);
        e[0] = 0.5;
        e[1] = 0.05;
        assert_eq!(a.update(&e, &th).unwrap(), None);
        // all zero: one switch per update
        let zero = DVector::zeros(10);
        assert_eq!(a.update(&zero, &th).unwrap(), Some(SubTask::CoLinearFixed));
        assert_eq!(a.update(&zero, &th).unwrap(), Some(SubTask::CoPointMobile));
        // co-point M: k fine, n 3 px away (2.4, 1.8) -> not done
        let mut e = DVector::zeros(10);
        e[5] = 2.4;
        e[6] = 1.8;
        assert_eq!(a.update(&e, &th).unwrap(), None);
        assert!((th.scaled_error(SubTask::CoPointMobile, &e).unwrap() - 1.5).abs() < 1e-12);
        // the earlier sub-tasks' errors do not matter any more and they stay on
        let mut e = DVector::from_element(10, 50.0);
        e[4] = 0.1;
        e[5] = 0.1;
        e[6] = 0.1;
        assert_eq!(a.update(&e, &th).unwrap(), Some(SubTask::CoPointFixed));
        assert!(a.is_complete());
        assert_eq!(a.update(&zero, &th).unwrap(), None);
        assert_eq!(a.matrix(), DMatrix::identity(10, 10));
        let order: Vec<SubTask> = a.events().iter().map(|ev| ev.activated).collect();
        assert_eq!(order, SubTask::ORDER[1..].to_vec());
        assert_eq!(
            a.events().iter().map(|ev| ev.update).collect::<Vec<_>>(),
            vec![1, 2, 4]
        );
        assert_eq!(a.updates(), 6);
    }

    #[test]
    fn rejects_bad_inputs() {
        let mut a = ActiveMatrix::new();
        let th = SwitchThresholds::default();
        assert!(a.update(&DVector::zeros(9), &th).is_err());
        let bad = SwitchThresholds {
            co_linear_theta_rad: 0.0,
            ..th
        };
        assert!(a.update(&DVector::zeros(10), &bad).is_err());
        let mut e = DVector::zeros(10);
        e[1] = f64::NAN;
        assert!(a.update(&e, &th).is_err());
        assert!(!a.is_active(SubTask::CoLinearFixed));
    }
}
