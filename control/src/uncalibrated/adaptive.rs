//! One feature's parameter estimate, its share of the controller (Eq. 12), its update law with a
//! window of `k` stored samples (Eq. 15) and its term of the Lyapunov function (Eq. 16) of
//! uncalibrated-peg-in-hole.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix2x6, Matrix3x4, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::model::{a_matrix, a_vector, depth, BodyFeature, FeatureKind, Parameterisation};
use super::tool::{
    camera_block, lifted_a_matrix, lifted_a_vector, lifted_depth, tool_point, ToolParameterisation,
};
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
///
/// Two models: camera parameters unknown ([`Self::new`]: `θ` from the entries of `M`, the
/// feature's end-effector coordinates `ᵉx` taken as known), or camera and tool parameters
/// unknown ([`Self::with_tool`], points only: `θ` from the lifted matrix `N(M, ᵉx)` of
/// [`super::tool`], `feature.x_ee` then only the initial (nominal) tool).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureEstimator {
    /// The end-effector feature (with the tool unknown: its nominal coordinates, the initial
    /// estimate).
    pub feature: BodyFeature,
    /// Which entries of `M` are estimated (with the tool unknown: only the scale and fixed
    /// entry are shared with `tool`; `θ` is then `tool`'s).
    pub par: Parameterisation,
    /// With the tool unknown: the parameterisation of `N` that `θ` belongs to.
    tool: Option<ToolParameterisation>,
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
            tool: None,
            theta,
            window: VecDeque::with_capacity(k),
            capacity: k,
        })
    }

    /// An estimator of a point's camera *and* tool parameters (section VI), starting at the
    /// coarse camera `m0` and the nominal tool point `feature.x_ee`, fixing entry `fixed`
    /// (row-major in `M`) of the camera block of `N`. Fails for a direction (the vanishing
    /// point's feature vector is the end-effector z axis by definition, see [`super::tool`]).
    pub fn with_tool(
        feature: BodyFeature,
        m0: &Matrix3x4<f64>,
        fixed: usize,
        k: usize,
    ) -> Result<Self> {
        if feature.kind != FeatureKind::Point {
            return Err(ControlError::InvalidInput {
                what: "tool parameters".into(),
                problem: "only a point feature has tool parameters to estimate".into(),
            });
        }
        let mut est = Self::new(feature, m0, fixed, k)?;
        let tool = ToolParameterisation::new(m0, fixed)?;
        est.theta = tool.theta_of_camera_and_tool(m0, &feature.x_ee)?;
        est.tool = Some(tool);
        Ok(est)
    }

    /// True when the tool parameters are estimated too.
    pub fn estimates_tool(&self) -> bool {
        self.tool.is_some()
    }

    /// With the tool estimated: the lifted estimate `N̂ = N(θ̂)` (3 × 13).
    pub fn lifted_hat(&self) -> Option<DMatrix<f64>> {
        self.tool.as_ref().and_then(|t| t.matrix(&self.theta).ok())
    }

    /// The tool point the estimate implies ([`super::tool::tool_point`] of `N̂`); the nominal
    /// point when the tool is not estimated.
    pub fn tool_hat(&self) -> Option<Vector3<f64>> {
        match self.lifted_hat() {
            Some(n) => tool_point(&n),
            None => Some(self.feature.x_ee),
        }
    }

    /// The current estimate `θ̂`.
    pub fn theta(&self) -> &DVector<f64> {
        &self.theta
    }

    /// Overwrites `θ̂` (tests of bad estimates, restarts). Fails on a wrong length.
    pub fn set_theta(&mut self, theta: DVector<f64>) -> Result<()> {
        if theta.len() != self.theta.len() {
            return Err(ControlError::DimensionMismatch {
                what: "parameter vector theta".into(),
                expected: self.theta.len(),
                found: theta.len(),
            });
        }
        self.theta = theta;
        Ok(())
    }

    /// `M̂ = M(θ̂)`; with the tool estimated, the camera block `[P̂ | m̂₄]` of `N̂`.
    pub fn m_hat(&self) -> Matrix3x4<f64> {
        // The length always matches: `theta` is only set through checked paths.
        match &self.tool {
            Some(_) => self
                .lifted_hat()
                .map_or_else(Matrix3x4::zeros, |n| camera_block(&n)),
            None => self
                .par
                .matrix(&self.theta)
                .unwrap_or_else(|_| Matrix3x4::zeros()),
        }
    }

    /// Estimated depth `ĉ_z` (Eq. 4 with `M̂`, or with `N̂`).
    pub fn depth_hat(&self, base_from_ee: &Isometry3<f64>) -> f64 {
        match self.lifted_hat() {
            Some(n) => lifted_depth(&n, base_from_ee),
            None => depth(&self.m_hat(), &self.feature.homogeneous(base_from_ee)),
        }
    }

    /// The estimated depth-independent interaction matrix `Â` (Eq. 6 with `M̂`, or `N̂`) at the
    /// measured image `y`.
    pub fn a_hat(&self, base_from_ee: &Isometry3<f64>, y: &Vector2<f64>) -> Matrix2x6<f64> {
        match self.lifted_hat() {
            Some(n) => lifted_a_matrix(&n, base_from_ee, y),
            None => a_matrix(&self.m_hat(), &self.feature, base_from_ee, y),
        }
    }

    /// The estimated `â` (Eq. 5 with `M̂`, or `N̂`).
    pub fn a_vector_hat(&self, base_from_ee: &Isometry3<f64>) -> Vector6<f64> {
        match self.lifted_hat() {
            Some(n) => lifted_a_vector(&n, base_from_ee),
            None => a_vector(&self.m_hat(), &self.feature, base_from_ee),
        }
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
        let a = self.a_hat(base_from_ee, y);
        let av = self.a_vector_hat(base_from_ee);
        -(a.transpose() + av * dy.transpose() * 0.5) * (dy * k1)
    }

    /// Stores the sample `(r(t), y(t))` in the window (the oldest one leaves when full).
    pub fn record(&mut self, base_from_ee: &Isometry3<f64>, y: &Vector2<f64>) {
        let (w, w0) = match &self.tool {
            Some(t) => t.w_regressor(base_from_ee, y),
            None => self.par.w_regressor(&self.feature, base_from_ee, y),
        };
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
        let n = self.theta.len();
        let yr = match &self.tool {
            Some(t) => t.y_regressor(base_from_ee, y, dy, gains.k1),
            None => self
                .par
                .y_regressor(&self.feature, base_from_ee, y, dy, gains.k1),
        };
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

    /// `θ` of the true camera `m_true` and the true tool point `x_true` (the true feature's
    /// end-effector coordinates), in the scale of `θ̂`; without tool estimation `x_true` plays
    /// no part. For evaluation only.
    pub fn theta_true(
        &self,
        m_true: &Matrix3x4<f64>,
        x_true: &Vector3<f64>,
    ) -> Result<DVector<f64>> {
        match &self.tool {
            Some(t) => t.theta_of_camera_and_tool(m_true, x_true),
            None => self.par.theta_of(m_true),
        }
    }

    /// This feature's term of the Lyapunov function Eq. 16,
    /// `½ (c_z Δyᵀ K₁ Δy + Δθᵀ K₂ Δθ)`, with the true `M` (scaled like `θ̂`, so `c_z` is the
    /// true depth in that scale) and the nominal feature taken as the true one. Fails when
    /// `m_true`'s fixed entry is zero.
    pub fn lyapunov(
        &self,
        m_true: &Matrix3x4<f64>,
        base_from_ee: &Isometry3<f64>,
        dy: &Vector2<f64>,
        gains: &FeatureGains,
    ) -> Result<f64> {
        self.lyapunov_true(m_true, &self.feature.x_ee, base_from_ee, dy, gains)
    }

    /// [`Self::lyapunov`] with the true feature coordinates `x_true` (the true tool): the
    /// true depth is that of the true feature, and with the tool estimated `Δθ` is taken over
    /// the lifted parameters of the true camera and tool. For evaluation only.
    pub fn lyapunov_true(
        &self,
        m_true: &Matrix3x4<f64>,
        x_true: &Vector3<f64>,
        base_from_ee: &Isometry3<f64>,
        dy: &Vector2<f64>,
        gains: &FeatureGains,
    ) -> Result<f64> {
        let theta_true = self.theta_true(m_true, x_true)?;
        // the true M in the scale of θ̂
        let m = self.par.normalise(m_true)?;
        let truth = BodyFeature {
            kind: self.feature.kind,
            x_ee: *x_true,
        };
        let cz = depth(&m, &truth.homogeneous(base_from_ee));
        let d = &self.theta - theta_true;
        Ok(0.5 * (cz * gains.k1 * dy.norm_squared() + gains.k2 * d.norm_squared()))
    }

    /// `|θ̂ − θ|` against a true `M` (scaled like `θ̂`), relative to `|θ|`, the nominal
    /// feature taken as the true one.
    pub fn relative_parameter_error(&self, m_true: &Matrix3x4<f64>) -> Result<f64> {
        self.relative_parameter_error_true(m_true, &self.feature.x_ee)
    }

    /// [`Self::relative_parameter_error`] against the true camera and tool. For evaluation only.
    pub fn relative_parameter_error_true(
        &self,
        m_true: &Matrix3x4<f64>,
        x_true: &Vector3<f64>,
    ) -> Result<f64> {
        let theta_true = self.theta_true(m_true, x_true)?;
        Ok((&self.theta - &theta_true).norm() / theta_true.norm())
    }
}
