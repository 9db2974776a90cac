//! One feature's parameter estimate, its share of the controller (Eq. 12), its update law with a
//! window of `k` stored samples (Eq. 15) and its term of the Lyapunov function (Eq. 16) of
//! uncalibrated-peg-in-hole.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3x4, Vector2, Vector6};
use serde::{Deserialize, Serialize};

use super::model::{a_matrix, a_vector, depth, BodyFeature, Parameterisation};
use crate::error::{ControlError, Result};

/// The gains of one feature in one phase: `K₁ = k1 I₂`, `K₂ = k2 I`, `K₃ = k3 I₂` (Eq. 12, 15).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeatureGains {
    /// `K₁` of Eq. 12, m/(s·px²) for points (rad/(s·px²) for the vanishing point).
    pub k1: f64,
    /// `K₂` of Eq. 15 (the inverse adaptation rate).
    pub k2: f64,
    /// `K₃` of Eq. 15 (weight of the stored estimation errors), 1/px².
    pub k3: f64,
}

impl FeatureGains {
    /// Checks that every gain is finite and positive.
    pub fn validate(&self, what: &str) -> Result<()> {
        for (name, v) in [("k1", self.k1), ("k2", self.k2), ("k3", self.k3)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControlError::InvalidInput {
                    what: format!("{what}.{name}"),
                    problem: format!("{v} must be finite and > 0"),
                });
            }
        }
        Ok(())
    }
}

/// One stored sample `(r(t_j), y(t_j))`, kept as its regressor: `e(t_j) = W_j θ̂ + w0_j`.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    w: DMatrix<f64>,
    w0: DVector<f64>,
}

/// The estimate `θ̂` of one feature's parameters and its window of past samples.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureEstimator {
    /// The end-effector feature.
    pub feature: BodyFeature,
    /// Which entries of `M` are estimated.
    pub par: Parameterisation,
    theta: DVector<f64>,
    window: VecDeque<Sample>,
    capacity: usize,
}

impl FeatureEstimator {
    /// An estimator starting at `m0` (e.g. from a coarse calibration), fixing entry `fixed`
    /// (row-major) of `M`, with a window of `k` samples (`k >= 1`).
    pub fn new(feature: BodyFeature, m0: &Matrix3x4<f64>, fixed: usize, k: usize) -> Result<Self> {
        if k == 0 {
            return Err(ControlError::InvalidInput {
                what: "window size k".into(),
                problem: "must be at least 1".into(),
            });
        }
        let par = Parameterisation::new(feature.kind, m0, fixed)?;
        let theta = par.theta_of(m0)?;
        Ok(Self {
            feature,
            par,
            theta,
            window: VecDeque::with_capacity(k),
            capacity: k,
        })
    }

    /// The current estimate `θ̂`.
    pub fn theta(&self) -> &DVector<f64> {
        &self.theta
    }

    /// Overwrites `θ̂` (tests of bad estimates, restarts). Fails on a wrong length.
    pub fn set_theta(&mut self, theta: DVector<f64>) -> Result<()> {
        if theta.len() != self.par.len() {
            return Err(ControlError::DimensionMismatch {
                what: "parameter vector theta".into(),
                expected: self.par.len(),
                found: theta.len(),
            });
        }
        self.theta = theta;
        Ok(())
    }

    /// `M̂ = M(θ̂)`.
    pub fn m_hat(&self) -> Matrix3x4<f64> {
        // The length always matches: `theta` is only set through checked paths.
        self.par
            .matrix(&self.theta)
            .unwrap_or_else(|_| Matrix3x4::zeros())
    }

    /// Estimated depth `ĉ_z` (Eq. 4 with `M̂`).
    pub fn depth_hat(&self, base_from_ee: &Isometry3<f64>) -> f64 {
        depth(&self.m_hat(), &self.feature.homogeneous(base_from_ee))
    }

    /// The feature's term of Eq. 12: `−(Âᵀ + ½ â Δyᵀ) K₁ Δy`, `y` the measured image and `Δy`
    /// its error (`K₁ = k1 I₂`).
    pub fn control_term(
        &self,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        dy: &Vector2<f64>,
        k1: f64,
    ) -> Vector6<f64> {
        let m = self.m_hat();
        let a = a_matrix(&m, &self.feature, base_from_ee, y);
        let av = a_vector(&m, &self.feature, base_from_ee);
        -(a.transpose() + av * dy.transpose() * 0.5) * (dy * k1)
    }

    /// Stores the sample `(r(t), y(t))` in the window (the oldest one leaves when full).
    pub fn record(&mut self, base_from_ee: &Isometry3<f64>, y: &Vector2<f64>) {
        let (w, w0) = self.par.w_regressor(&self.feature, base_from_ee, y);
        if self.window.len() == self.capacity {
            self.window.pop_front();
        }
        self.window.push_back(Sample { w, w0 });
    }

    /// Number of stored samples.
    pub fn samples(&self) -> usize {
        self.window.len()
    }

    /// `e(t_j) = ĉ_z(t_j) y(t_j) − p̂(t_j)` (Eq. 14) of every stored sample, with the current
    /// `θ̂`.
    pub fn window_errors(&self) -> Vec<Vector2<f64>> {
        self.window
            .iter()
            .map(|s| {
                let e = &s.w * &self.theta + &s.w0;
                Vector2::new(e[0], e[1])
            })
            .collect()
    }

    /// The update law Eq. 15, `dθ̂/dt = −K₂⁻¹ (Yᵀ ṙ + Σ_j W_jᵀ K₃ e(t_j))`, over `dt_s`.
    ///
    /// * The paper prints `Yᵀ q̇`; the stability proof (Eq. 17-19) needs `Yᵀ ṙ`, the
    ///   end-effector twist, which is used. `ṙ` is the twist the robot actually executes (after
    ///   any speed scaling): with it the proof still gives `V̇ <= 0` for a scaled command.
    /// * The window term is integrated implicitly (backward Euler,
    ///   `(I + dt/k2 H) θ̂⁺ = θ̂ − dt/k2 (Yᵀṙ + b)` with `H = Σ Wᵀ K₃ W`, `b = Σ Wᵀ K₃ w0`), so a
    ///   large `K₃` or a long window cannot make the discrete update unstable; the `Yᵀ ṙ` term
    ///   explicitly.
    ///
    /// `y`, `dy`: the feature's measured image and error this step; `k1` as in
    /// [`Self::control_term`]. Fails on non-finite inputs or a non-finite result (the estimate
    /// is then left unchanged).
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        dy: &Vector2<f64>,
        twist: &Vector6<f64>,
        gains: &FeatureGains,
        dt_s: f64,
    ) -> Result<()> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ControlError::InvalidInput {
                what: "time step dt_s".into(),
                problem: format!("{dt_s} must be finite and >= 0"),
            });
        }
        if !(twist
            .iter()
            .chain(y.iter())
            .chain(dy.iter())
            .all(|v| v.is_finite()))
        {
            return Err(ControlError::NonFinite {
                what: "adaptive update inputs (twist, y, dy)".into(),
            });
        }
        let n = self.par.len();
        let yr = self
            .par
            .y_regressor(&self.feature, base_from_ee, y, dy, gains.k1);
        let tw = DVector::from_column_slice(twist.as_slice());
        let mut h = DMatrix::<f64>::zeros(n, n);
        let mut b = yr.transpose() * tw;
        for s in &self.window {
            h += s.w.transpose() * &s.w * gains.k3;
            b += s.w.transpose() * &s.w0 * gains.k3;
        }
        let c = dt_s / gains.k2;
        let lhs = DMatrix::<f64>::identity(n, n) + h * c;
        let rhs = &self.theta - b * c;
        let next = lhs.lu().solve(&rhs).ok_or_else(|| ControlError::Singular {
            what: "adaptive update".into(),
            problem: "I + dt/k2 H is singular".into(),
        })?;
        if !next.iter().all(|v| v.is_finite()) {
            return Err(ControlError::NonFinite {
                what: "updated parameter estimate".into(),
            });
        }
        self.theta = next;
        Ok(())
    }

    /// This feature's term of the Lyapunov function Eq. 16,
    /// `½ (c_z Δyᵀ K₁ Δy + Δθᵀ K₂ Δθ)`, with the true `M` (scaled like `θ̂`, so `c_z` is the
    /// true depth in that scale). Fails when `m_true`'s fixed entry is zero.
    pub fn lyapunov(
        &self,
        m_true: &Matrix3x4<f64>,
        base_from_ee: &Isometry3<f64>,
        dy: &Vector2<f64>,
        gains: &FeatureGains,
    ) -> Result<f64> {
        let theta_true = self.par.theta_of(m_true)?;
        let m = self.par.matrix(&theta_true)?;
        let cz = depth(&m, &self.feature.homogeneous(base_from_ee));
        let d = &self.theta - theta_true;
        Ok(0.5 * (cz * gains.k1 * dy.norm_squared() + gains.k2 * d.norm_squared()))
    }

    /// `|θ̂ − θ|` against a true `M` (scaled like `θ̂`), relative to `|θ|`.
    pub fn relative_parameter_error(&self, m_true: &Matrix3x4<f64>) -> Result<f64> {
        let theta_true = self.par.theta_of(m_true)?;
        Ok((&self.theta - &theta_true).norm() / theta_true.norm())
    }
}
