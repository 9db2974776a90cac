//! Camera *and* tool parameters unknown (section VI of uncalibrated-peg-in-hole: "taking the
//! camera intrinsic and extrinsic parameters and tool parameters as unknown parameters
//! together").
//!
//! The paper prints the regressors only for the camera parameters; this is their extension to
//! the tool, derived here. A point carried by the end effector at the unknown `ᵉx` (the tool
//! parameter: where the rod's end-face point is in the end-effector frame) projects as
//! `c_z [y; 1] = M [R ᵉx + ξ; 1]` (Eq. 2), which is bilinear in `M` and `ᵉx`. Written out,
//!
//! `(M [R ᵉx + ξ; 1])_r = Σ_{c,b} M_rc ᵉx_b R_cb + Σ_c M_rc ξ_c + M_r3`,
//!
//! it is *linear* in the 13 products and entries `n_r = [M_rc ᵉx_b (c, b = 0..2), M_r0, M_r1,
//! M_r2, M_r3]` of each row, with the known pose terms `φ(T) = [R_00, R_01, …, R_22, ξ_0, ξ_1,
//! ξ_2, 1]`: `c_z [y; 1] = N φ(T)`, `N` the 3 × 13 *lifted* parameter matrix. Everything of
//! Eq. 3-7 and 13-14 then holds with `N` for `M` and `φ` for `X̃ = T [ᵉx; 1]`:
//!
//! * `dφ/dt = Φ(T) ṙ`: `Ṙ = sk(ω) R` gives the rows of `R`, `ξ̇ = v` the next three, the last is
//!   constant;
//! * `c_z = n₃ᵀ φ` (Eq. 4), `a = Φᵀ n₃` (Eq. 5), `A = N₁₂ Φ − y aᵀ` (Eq. 6);
//! * `A ρ = N₁₂ g − y n₃ᵀ g` with `g = Φ ρ` is linear in `N` (Eq. 7), and so are `aᵀ ρ`, the
//!   estimation error `e = ĉ_z y − p̂ = Σ_j (y_a N̂_2j − N̂_aj) φ_j` (Eq. 14) and the controller
//!   difference `Y` (Eq. 13), by the same row rules as [`super::model`] with 13 columns for 4.
//!
//! One entry of `N` is held fixed to remove the projective scale (as for `M`): the entry
//! `M_rc` the camera parameterisation fixes, which is also an entry of `N`. The products are
//! estimated as independent parameters (the rank-one structure `M_rc ᵉx_b` is not imposed), so a
//! point feature has 38 free parameters where the camera-only model has 11. The vanishing point
//! needs no tool parameter: the paper defines it as the image of `[r₃; 0]`, the end-effector z
//! axis, so its feature vector is known by definition.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix2x6, Matrix3, Matrix3x4, Vector2, Vector3};
use nalgebra::{Vector4, Vector6};
use serde::{Deserialize, Serialize};

use crate::error::{ControlError, Result};

/// Columns of the lifted parameter matrix `N` of a point (9 products, 3 rotation-free camera
/// entries, the translation column).
pub const LIFTED_COLUMNS: usize = 13;

/// The known pose terms `φ(T) = [vec_row(R); ξ; 1]` of `c_z [y; 1] = N φ(T)`.
pub fn lifted_pose(base_from_ee: &Isometry3<f64>) -> DVector<f64> {
    let r = base_from_ee.rotation.to_rotation_matrix();
    let t = base_from_ee.translation.vector;
    let mut phi = DVector::zeros(LIFTED_COLUMNS);
    for c in 0..3 {
        for b in 0..3 {
            phi[3 * c + b] = r[(c, b)];
        }
        phi[9 + c] = t[c];
    }
    phi[12] = 1.0;
    phi
}

/// `Φ(T)` with `dφ/dt = Φ ṙ` (13 × 6), `ṙ = [v; ω]` the twist of the end-effector origin in the
/// base frame: `Ṙ = sk(ω) R`, `ξ̇ = v`.
pub fn lifted_pose_rate(base_from_ee: &Isometry3<f64>) -> DMatrix<f64> {
    let r = base_from_ee.rotation.to_rotation_matrix().into_inner();
    let mut m = DMatrix::zeros(LIFTED_COLUMNS, 6);
    for j in 0..3 {
        m[(9 + j, j)] = 1.0;
    }
    for k in 0..3 {
        let sk: Matrix3<f64> = Vector3::ith(k, 1.0).cross_matrix() * r;
        for c in 0..3 {
            for b in 0..3 {
                m[(3 * c + b, 3 + k)] = sk[(c, b)];
            }
        }
    }
    m
}

/// The lifted parameter matrix `N(M, ᵉx)` (3 × 13) of a camera `M` and a point `ᵉx`.
pub fn lifted_matrix(m: &Matrix3x4<f64>, x_ee: &Vector3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, LIFTED_COLUMNS, |r, j| match j {
        0..=8 => m[(r, j / 3)] * x_ee[j % 3],
        9..=11 => m[(r, j - 9)],
        _ => m[(r, 3)],
    })
}

/// The camera block `[P | m₄]` of a lifted matrix (columns 9-12): the `M` the products are
/// taken with.
pub fn camera_block(n: &DMatrix<f64>) -> Matrix3x4<f64> {
    Matrix3x4::from_fn(|r, c| n[(r, 9 + c)])
}

/// The tool point `ᵉx` that best explains the products of a lifted matrix with its own camera
/// block (least squares per coordinate: `ᵉx_b = ⟨P, Π_b⟩ / ⟨P, P⟩`, `Π_b` the 3 × 3 block of
/// products with `ᵉx_b`). `None` when the camera block is zero or the result is not finite.
pub fn tool_point(n: &DMatrix<f64>) -> Option<Vector3<f64>> {
    let mut pp = 0.0;
    let mut x = Vector3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            let p = n[(r, 9 + c)];
            pp += p * p;
            for b in 0..3 {
                x[b] += p * n[(r, 3 * c + b)];
            }
        }
    }
    let x = x / pp;
    (pp > 0.0 && x.iter().all(|v| v.is_finite())).then_some(x)
}

/// `L` with `A ρ = L vec(N)` for `g = Φ ρ` (row-major `vec` of the 3 × `cols` matrix): row `a`
/// has `g_j` at `N[(a, j)]` and `−y_a g_j` at `N[(2, j)]`. The same rule as for `M`.
fn a_rho_full(g: &DVector<f64>, y: &Vector2<f64>) -> DMatrix<f64> {
    let cols = g.len();
    let mut l = DMatrix::zeros(2, 3 * cols);
    for a in 0..2 {
        for j in 0..cols {
            l[(a, cols * a + j)] = g[j];
            l[(a, 2 * cols + j)] = -y[a] * g[j];
        }
    }
    l
}

/// `ℓ` with `aᵀ ρ = ℓ vec(N)`: `g_j` at `N[(2, j)]`.
fn a_dot_rho_full(g: &DVector<f64>) -> DMatrix<f64> {
    let cols = g.len();
    let mut l = DMatrix::zeros(1, 3 * cols);
    for j in 0..cols {
        l[(0, 2 * cols + j)] = g[j];
    }
    l
}

/// `W_full` with `e = ĉ_z y − p̂ = W_full vec(N̂)` (Eq. 14): row `a` has `−φ_j` at `N[(a, j)]`
/// and `y_a φ_j` at `N[(2, j)]`.
fn e_full(phi: &DVector<f64>, y: &Vector2<f64>) -> DMatrix<f64> {
    let cols = phi.len();
    let mut l = DMatrix::zeros(2, 3 * cols);
    for a in 0..2 {
        for j in 0..cols {
            l[(a, cols * a + j)] = -phi[j];
            l[(a, 2 * cols + j)] = y[a] * phi[j];
        }
    }
    l
}

/// Depth `c_z = n₃ᵀ φ` (Eq. 4 with `N`).
pub fn lifted_depth(n: &DMatrix<f64>, base_from_ee: &Isometry3<f64>) -> f64 {
    (n.row(2) * lifted_pose(base_from_ee))[0]
}

/// The image `y = N₁₂ φ / c_z` (Eq. 2 with `N`); `None` when `c_z` is not positive or the
/// image not finite.
pub fn lifted_project(n: &DMatrix<f64>, base_from_ee: &Isometry3<f64>) -> Option<Vector2<f64>> {
    let p = n * lifted_pose(base_from_ee);
    let y = Vector2::new(p[0], p[1]) / p[2];
    (p[2] > 0.0 && y.iter().all(|v| v.is_finite())).then_some(y)
}

/// `a = Φᵀ n₃` (Eq. 5 with `N`).
pub fn lifted_a_vector(n: &DMatrix<f64>, base_from_ee: &Isometry3<f64>) -> Vector6<f64> {
    let a = lifted_pose_rate(base_from_ee).transpose() * n.row(2).transpose();
    Vector6::from_column_slice(a.as_slice())
}

/// `A = N₁₂ Φ − y aᵀ` (Eq. 6 with `N`), `y` the measured image.
pub fn lifted_a_matrix(
    n: &DMatrix<f64>,
    base_from_ee: &Isometry3<f64>,
    y: &Vector2<f64>,
) -> Matrix2x6<f64> {
    let phi = lifted_pose_rate(base_from_ee);
    let top = n.rows(0, 2) * &phi;
    let a = lifted_a_vector(n, base_from_ee);
    Matrix2x6::from_fn(|r, c| top[(r, c)] - y[r] * a[c])
}

/// The unknown parameters of a point with camera and tool unknown: the 39 entries of `N` minus
/// one held at `fixed_value`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolParameterisation {
    /// Row-major indices into `N` (3 × 13) of the free parameters, in the order of `θ`.
    pub free: Vec<usize>,
    /// Row-major index of the fixed entry of `N`.
    pub fixed: usize,
    /// Its value.
    pub fixed_value: f64,
}

impl ToolParameterisation {
    /// Around the initial estimate `m0` and tool `x0`, fixing the entry of `N` that is the
    /// entry `fixed_m` (row-major in `M`) of the camera block, at its value in `m0`. Fails when
    /// that entry is zero or not finite, or `fixed_m` is out of range.
    pub fn new(m0: &Matrix3x4<f64>, fixed_m: usize) -> Result<Self> {
        if fixed_m >= 12 {
            return Err(ControlError::InvalidInput {
                what: "fixed entry of M".into(),
                problem: format!("index {fixed_m} is not an entry of a 3 x 4 matrix"),
            });
        }
        let (r, c) = (fixed_m / 4, fixed_m % 4);
        let fixed = LIFTED_COLUMNS * r + 9 + c;
        let fixed_value = m0[(r, c)];
        if !(fixed_value.is_finite() && fixed_value != 0.0) {
            return Err(ControlError::InvalidInput {
                what: "fixed entry of M".into(),
                problem: format!("M[{fixed_m}] = {fixed_value} must be finite and non-zero"),
            });
        }
        Ok(Self {
            free: (0..3 * LIFTED_COLUMNS).filter(|&i| i != fixed).collect(),
            fixed,
            fixed_value,
        })
    }

    /// Number of free parameters (38).
    pub fn len(&self) -> usize {
        self.free.len()
    }

    /// True when there are no free parameters.
    pub fn is_empty(&self) -> bool {
        self.free.is_empty()
    }

    fn entry(n: &DMatrix<f64>, i: usize) -> f64 {
        n[(i / LIFTED_COLUMNS, i % LIFTED_COLUMNS)]
    }

    /// `θ` of a lifted matrix, after scaling it so that its fixed entry equals `fixed_value`.
    pub fn theta_of(&self, n: &DMatrix<f64>) -> Result<DVector<f64>> {
        let v = Self::entry(n, self.fixed);
        let s = self.fixed_value / v;
        if !s.is_finite() || s == 0.0 {
            return Err(ControlError::Singular {
                what: "scale of N".into(),
                problem: format!("fixed entry N[{}] = {v}", self.fixed),
            });
        }
        Ok(DVector::from_iterator(
            self.len(),
            self.free.iter().map(|&i| s * Self::entry(n, i)),
        ))
    }

    /// `θ` of a camera `m` and a tool point `x_ee`.
    pub fn theta_of_camera_and_tool(
        &self,
        m: &Matrix3x4<f64>,
        x_ee: &Vector3<f64>,
    ) -> Result<DVector<f64>> {
        self.theta_of(&lifted_matrix(m, x_ee))
    }

    /// The matrix `N(θ)`. Fails on a `θ` of the wrong length.
    pub fn matrix(&self, theta: &DVector<f64>) -> Result<DMatrix<f64>> {
        if theta.len() != self.len() {
            return Err(ControlError::DimensionMismatch {
                what: "parameter vector theta".into(),
                expected: self.len(),
                found: theta.len(),
            });
        }
        let mut n = DMatrix::zeros(3, LIFTED_COLUMNS);
        for (&i, &t) in self.free.iter().zip(theta.iter()) {
            n[(i / LIFTED_COLUMNS, i % LIFTED_COLUMNS)] = t;
        }
        n[(self.fixed / LIFTED_COLUMNS, self.fixed % LIFTED_COLUMNS)] = self.fixed_value;
        Ok(n)
    }

    fn split(&self, full: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let rows = full.nrows();
        let q = DMatrix::from_fn(rows, self.len(), |r, k| full[(r, self.free[k])]);
        let sigma = DVector::from_fn(rows, |r, _| full[(r, self.fixed)] * self.fixed_value);
        (q, sigma)
    }

    /// `Q(ρ, y)` and `σ` of Eq. 7 with camera and tool unknown: `A(t) ρ = Q θ + σ` for every
    /// `θ` (`A` built from `N(θ)`).
    pub fn q_sigma(
        &self,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        rho: &Vector6<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let g = lifted_pose_rate(base_from_ee) * DVector::from_column_slice(rho.as_slice());
        self.split(&a_rho_full(&g, y))
    }

    /// The regressor of `a(t)ᵀ ρ = q_aᵀ θ + σ_a`.
    pub fn a_regressor(
        &self,
        base_from_ee: &Isometry3<f64>,
        rho: &Vector6<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let g = lifted_pose_rate(base_from_ee) * DVector::from_column_slice(rho.as_slice());
        self.split(&a_dot_rho_full(&g))
    }

    /// `W` of Eq. 14 and the offset `w₀`: `e = ĉ_z y − p̂ = W θ̂ + w₀`, zero at the true `θ`.
    pub fn w_regressor(
        &self,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        self.split(&e_full(&lifted_pose(base_from_ee), y))
    }

    /// `Y` of Eq. 13 for `u = −(Aᵀ + ½ a Δyᵀ) K₁ Δy` (`K₁ = k₁ I₂`): `û − u = Y (θ̂ − θ)`
    /// (6 × 38); row `c` is `−(κᵀ L(Φ e_c) + ½ (Δyᵀ κ) ℓ(Φ e_c))`, `κ = K₁ Δy`.
    pub fn y_regressor(
        &self,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        dy: &Vector2<f64>,
        k1: f64,
    ) -> DMatrix<f64> {
        let kappa = dy * k1;
        let quad = dy.dot(&kappa);
        let phi = lifted_pose_rate(base_from_ee);
        let kap = DMatrix::from_row_slice(1, 2, kappa.as_slice());
        let mut out = DMatrix::zeros(6, self.len());
        for c in 0..6 {
            let g = phi.column(c).into_owned();
            let row = &kap * a_rho_full(&g, y) + a_dot_rho_full(&g) * (0.5 * quad);
            for (k, &i) in self.free.iter().enumerate() {
                out[(c, k)] = -row[(0, i)];
            }
        }
        out
    }
}

/// `X̃ = T [ᵉx; 1]` of a point (for comparisons with [`super::model`]).
pub fn homogeneous_point(base_from_ee: &Isometry3<f64>, x_ee: &Vector3<f64>) -> Vector4<f64> {
    let p = base_from_ee * nalgebra::Point3::from(*x_ee);
    Vector4::new(p.x, p.y, p.z, 1.0)
}

#[cfg(test)]
mod tests {
    use super::super::model::tests::{moved, random_m, random_pose};
    use super::super::model::{a_matrix, a_vector, depth, p_vector};
    use super::super::BodyFeature;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_x(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        Vector3::from_fn(|_, _| rng.gen_range(-0.2..0.2))
    }

    /// The regressor times the true parameter vector is the depth-scaled projection:
    /// `N(M, ᵉx) φ(T) = M T [ᵉx; 1] = [c_z y; c_z]`, and the lifted `a`, `A` are the camera
    /// model's for the true tool.
    #[test]
    fn lifted_projection_and_interaction_equal_the_camera_models() {
        let mut rng = ChaCha8Rng::seed_from_u64(71);
        for _ in 0..200 {
            let (m, x, t) = (
                random_m(&mut rng),
                random_x(&mut rng),
                random_pose(&mut rng),
            );
            let n = lifted_matrix(&m, &x);
            let xh = homogeneous_point(&t, &x);
            let lhs = &n * lifted_pose(&t);
            let rhs = m * xh;
            assert!((0..3).all(|r| (lhs[r] - rhs[r]).abs() < 1e-9 * (1.0 + rhs.norm())));
            let f = BodyFeature::point(x);
            assert!((lifted_depth(&n, &t) - depth(&m, &xh)).abs() < 1e-9 * (1.0 + rhs.norm()));
            let y = Vector2::new(rng.gen_range(0.0..2000.0), rng.gen_range(0.0..2000.0));
            let a = lifted_a_vector(&n, &t) - a_vector(&m, &f, &t);
            let big = lifted_a_matrix(&n, &t, &y) - a_matrix(&m, &f, &t, &y);
            assert!(a.norm() < 1e-9 * (1.0 + m.norm()), "{a}");
            assert!(big.norm() < 1e-7 * (1.0 + m.norm()), "{big}");
            // the tool point and the camera block are recovered from an exact lifted matrix
            assert!((tool_point(&n).unwrap() - x).norm() < 1e-12);
            assert!((camera_block(&n) - m).norm() < 1e-12 * m.norm());
        }
    }

    /// `dφ/dt = Φ ṙ` against central differences, and `A ρ = d(c_z y)/dt − ċ_z y` (Eq. 6) of
    /// the lifted model against differences of the projection.
    #[test]
    fn lifted_rates_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(72);
        for _ in 0..200 {
            let (m, x, t) = (
                random_m(&mut rng),
                random_x(&mut rng),
                random_pose(&mut rng),
            );
            let rho = Vector6::from_fn(|_, _| rng.gen_range(-1.0..1.0));
            let h = 1e-6;
            let (tp, tm) = (moved(&t, &rho, h), moved(&t, &rho, -h));
            let dphi = (lifted_pose(&tp) - lifted_pose(&tm)) / (2.0 * h);
            let phi_rho = lifted_pose_rate(&t) * DVector::from_column_slice(rho.as_slice());
            assert!((&dphi - &phi_rho).norm() < 1e-6 * (1.0 + dphi.norm()));
            let (xp, xm) = (homogeneous_point(&tp, &x), homogeneous_point(&tm, &x));
            let zdot = (depth(&m, &xp) - depth(&m, &xm)) / (2.0 * h);
            let pdot = (p_vector(&m, &xp) - p_vector(&m, &xm)) / (2.0 * h);
            let xh = homogeneous_point(&t, &x);
            let y = p_vector(&m, &xh) / depth(&m, &xh);
            let n = lifted_matrix(&m, &x);
            let got = lifted_a_matrix(&n, &t, &y) * rho;
            let expected = pdot - y * zdot;
            assert!((got - expected).norm() < 1e-6 * (1.0 + expected.norm()));
            assert!((lifted_a_vector(&n, &t).dot(&rho) - zdot).abs() < 1e-6 * (1.0 + zdot.abs()));
        }
    }

    /// Eq. 7, 13, 14 with camera and tool unknown: exact for any `θ`.
    #[test]
    fn lifted_regressors_are_exact() {
        let mut rng = ChaCha8Rng::seed_from_u64(73);
        for _ in 0..100 {
            let (m_true, m0) = (random_m(&mut rng), random_m(&mut rng));
            let (x_true, x0) = (random_x(&mut rng), random_x(&mut rng));
            let par = ToolParameterisation::new(&m0, 10).unwrap();
            assert_eq!(par.len(), 38);
            let t = random_pose(&mut rng);
            let rho = Vector6::from_fn(|_, _| rng.gen_range(-1.0..1.0));
            // Eq. 7 for an arbitrary θ
            let theta = DVector::from_fn(par.len(), |_, _| rng.gen_range(-3000.0..3000.0));
            let n = par.matrix(&theta).unwrap();
            let y = Vector2::new(rng.gen_range(0.0..2000.0), rng.gen_range(0.0..2000.0));
            let (q, sigma) = par.q_sigma(&t, &y, &rho);
            let lhs = lifted_a_matrix(&n, &t, &y) * rho;
            let rhs = &q * &theta + sigma;
            assert!((lhs[0] - rhs[0]).abs() + (lhs[1] - rhs[1]).abs() < 1e-8 * (1.0 + lhs.norm()));
            let (qa, sa) = par.a_regressor(&t, &rho);
            let a_rho = (&qa * &theta + sa)[0];
            assert!((lifted_a_vector(&n, &t).dot(&rho) - a_rho).abs() < 1e-8 * (1.0 + a_rho.abs()));
            assert!((par.theta_of(&n).unwrap() - &theta).norm() < 1e-9 * theta.norm());
            // Eq. 14: e = W Δθ, zero at the truth (the true camera and the true tool)
            let th_true = par.theta_of_camera_and_tool(&m_true, &x_true).unwrap();
            let th_hat = par.theta_of_camera_and_tool(&m0, &x0).unwrap();
            let xh = homogeneous_point(&t, &x_true);
            let y_meas = p_vector(&m_true, &xh) / depth(&m_true, &xh);
            let n_hat = par.matrix(&th_hat).unwrap();
            let p_hat = &n_hat * lifted_pose(&t);
            let e = y_meas * p_hat[2] - Vector2::new(p_hat[0], p_hat[1]);
            let (w, w0) = par.w_regressor(&t, &y_meas);
            let e_lin = &w * (&th_hat - &th_true);
            assert!((e[0] - e_lin[0]).abs() + (e[1] - e_lin[1]).abs() < 1e-7 * (1.0 + e.norm()));
            assert!((&w * &th_true + &w0).norm() < 1e-7 * (1.0 + y_meas.norm()));
            // Eq. 13: û − u = Y Δθ
            let n_true = par.matrix(&th_true).unwrap();
            let dy = Vector2::new(rng.gen_range(-50.0..50.0), rng.gen_range(-50.0..50.0));
            let k1 = 1e-6;
            let u = |nn: &DMatrix<f64>| -> Vector6<f64> {
                -(lifted_a_matrix(nn, &t, &y).transpose()
                    + lifted_a_vector(nn, &t) * dy.transpose() * 0.5)
                    * (dy * k1)
            };
            let diff = u(&n_hat) - u(&n_true);
            let yd = par.y_regressor(&t, &y, &dy, k1) * (&th_hat - &th_true);
            let err = (0..6).map(|i| (diff[i] - yd[i]).abs()).fold(0.0, f64::max);
            assert!(err < 1e-8 * (1.0 + diff.norm()), "{err:e}");
        }
    }

    /// From a coarse camera and a tool 9 mm off, the window term of Eq. 15 alone (arm at rest,
    /// no image error) over 40 stored samples at varied poses identifies the lifted parameters:
    /// the implied tool point ends within 1 µm of the true one, the camera block on the true
    /// `M` (the lifted projection is a DLT in 13 pose terms, determined by 19 or more generic
    /// samples).
    #[test]
    fn the_window_term_identifies_camera_and_tool() {
        use super::super::{FeatureEstimator, FeatureGains};
        let mut rng = ChaCha8Rng::seed_from_u64(74);
        let m = random_m(&mut rng);
        let mut m0 = m;
        m0[(0, 0)] *= 1.08;
        m0[(1, 2)] += 60.0;
        m0[(0, 3)] += 30.0;
        let x_true = Vector3::new(0.008, -0.003, 0.15);
        let x0 = x_true + Vector3::new(0.002, 0.003, -0.008);
        let mut est = FeatureEstimator::with_tool(BodyFeature::point(x0), &m0, 10, 40).unwrap();
        assert!(est.estimates_tool());
        for _ in 0..40 {
            let t = random_pose(&mut rng);
            let xh = homogeneous_point(&t, &x_true);
            est.record(&t, &(p_vector(&m, &xh) / depth(&m, &xh)));
        }
        let before = (est.tool_hat().unwrap() - x_true).norm();
        let gains = FeatureGains {
            k1: 1e-6,
            k2: 1.0,
            k3: 1.0,
        };
        let rest = Isometry3::identity();
        for _ in 0..20 {
            est.update(
                &rest,
                &Vector2::zeros(),
                &Vector2::zeros(),
                &Vector6::zeros(),
                &gains,
                1e6,
            )
            .unwrap();
        }
        let after = (est.tool_hat().unwrap() - x_true).norm();
        eprintln!(
            "tool error {:.3} mm -> {:.2e} mm",
            before * 1e3,
            after * 1e3
        );
        assert!(before > 0.008 && after < 1e-6, "{before} -> {after}");
        assert!(est.relative_parameter_error_true(&m, &x_true).unwrap() < 1e-6);
        let m_scaled = m * (m0[(2, 2)] / m[(2, 2)]);
        assert!((est.m_hat() - m_scaled).norm() < 1e-6 * m_scaled.norm());
        // the direction feature has no tool parameters
        assert!(FeatureEstimator::with_tool(BodyFeature::direction(x0), &m0, 10, 4).is_err());
    }

    #[test]
    fn tool_parameterisation_rejects_bad_fixed_entries() {
        let m = Matrix3x4::from_fn(|r, c| (r * 4 + c) as f64);
        assert!(ToolParameterisation::new(&m, 0).is_err()); // zero
        assert!(ToolParameterisation::new(&m, 12).is_err());
        let p = ToolParameterisation::new(&m, 10).unwrap();
        assert_eq!(p.fixed, 2 * 13 + 11);
        assert!(p.matrix(&DVector::zeros(3)).is_err());
        assert!(tool_point(&DMatrix::zeros(3, 13)).is_none());
    }
}
