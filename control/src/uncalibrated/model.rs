//! The depth-independent interaction matrix of a point and of a vanishing point (Eq. 2-7 of
//! uncalibrated-peg-in-hole) and the regressors of the adaptive law (Eq. 13, 14).
//!
//! # Conventions
//!
//! * `M` is the 3 × 4 projection matrix `Ω · cT_b` (Eq. 2): pixels for the image rows, metres
//!   for the translation column. Its entries are indexed row-major, `M[(r, c)]` ↔ `4 r + c`.
//! * `T(r) = base_from_ee` is the end-effector pose (Eq. 1) and `ṙ = [v; ω]` its twist in the
//!   base frame, `v` the velocity of the end-effector origin (what
//!   [`crate::SerialChain::jacobian`] gives).
//! * A feature is the projection of a homogeneous end-effector vector `[ᵉx; h]`: `h = 1` for a
//!   point (Eq. 3), `h = 0` for a direction, whose projection is a vanishing point (section
//!   IV-A: `y_v` is the projection of `[r₃; 0]`). With `w = R ᵉx` and `X̃ = T [ᵉx; h]`:
//!   `c_z y = M₁₂ X̃` (Eq. 3), `c_z = m₃ᵀ X̃` (Eq. 4), and `dX̃/dt = [g; 0]` with
//!   `g = h v + ω × w = [h I₃, −sk(w)] ṙ`, which gives Eq. 5 and 6 for both kinds:
//!   `a = [h p₃; w × p₃]` and `A = P₁₂ [h I₃, −sk(w)] − y aᵀ` (`P` the left 3 × 3 block of `M`,
//!   `p₃ᵀ` its third row). For `h = 1` this is exactly the paper's Eq. 5.
//! * Parameters (Eq. 7): `A ρ` is linear in the entries of `M`. A point depends on all 12
//!   entries, a direction only on the 9 of `P`. One entry is fixed to remove the projective
//!   scale; the others form `θ` ([`Parameterisation`]) and `A ρ = Q(ρ, y) θ + σ`, `σ` the fixed
//!   entry's share. The paper counts 9 parameters for every feature (`K₂ = 10³ I₉`); our point
//!   features have 11 free parameters because the translation column of `M` enters their
//!   projection. The end-effector coordinates `ᵉx` are taken as known (the rod's nominal
//!   geometry), see the module doc of [`crate::uncalibrated`].

use nalgebra::{
    DVector, Isometry3, Matrix2x6, Matrix3, Matrix3x4, SMatrix, Vector2, Vector3, Vector4, Vector6,
};
use serde::{Deserialize, Serialize};

use crate::error::{ControlError, Result};

/// A 2 × 12 matrix acting on the row-major entries of `M`.
pub type Regressor12 = SMatrix<f64, 2, 12>;

/// What kind of end-effector feature is projected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FeatureKind {
    /// A point `[ᵉx; 1]` (the contour points `y_p1`, `y_p2`).
    Point,
    /// A direction `[ᵉx; 0]` whose image is a vanishing point (the rod axis `r₃`).
    Direction,
}

impl FeatureKind {
    /// The homogeneous coordinate `h`.
    pub fn h(self) -> f64 {
        match self {
            FeatureKind::Point => 1.0,
            FeatureKind::Direction => 0.0,
        }
    }

    /// The entries of `M` the projection depends on (row-major indices).
    pub fn entries(self) -> Vec<usize> {
        match self {
            FeatureKind::Point => (0..12).collect(),
            FeatureKind::Direction => (0..12).filter(|i| i % 4 != 3).collect(),
        }
    }
}

/// A feature carried by the end effector: `[ᵉx; h]` in the end-effector frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyFeature {
    /// Point or direction.
    pub kind: FeatureKind,
    /// `ᵉx`: the point (metres) or the direction (unit-free) in the end-effector frame.
    pub x_ee: Vector3<f64>,
}

impl BodyFeature {
    /// A point on the end effector, metres.
    pub fn point(x_ee: Vector3<f64>) -> Self {
        Self {
            kind: FeatureKind::Point,
            x_ee,
        }
    }

    /// A direction on the end effector (e.g. the rod axis).
    pub fn direction(x_ee: Vector3<f64>) -> Self {
        Self {
            kind: FeatureKind::Direction,
            x_ee,
        }
    }

    /// `X̃ = T(r) [ᵉx; h]` in the base frame.
    pub fn homogeneous(&self, base_from_ee: &Isometry3<f64>) -> Vector4<f64> {
        let w = base_from_ee.rotation * self.x_ee;
        let h = self.kind.h();
        let p = w + base_from_ee.translation.vector * h;
        Vector4::new(p.x, p.y, p.z, h)
    }

    /// `w = R ᵉx` (the feature vector rotated into the base frame).
    pub fn rotated(&self, base_from_ee: &Isometry3<f64>) -> Vector3<f64> {
        base_from_ee.rotation * self.x_ee
    }

    /// `[h I₃, −sk(w)]`: the map `ṙ ↦ g = dX̃₁₂₃/dt`.
    pub fn velocity_map(&self, base_from_ee: &Isometry3<f64>) -> SMatrix<f64, 3, 6> {
        let w = self.rotated(base_from_ee);
        let mut g = SMatrix::<f64, 3, 6>::zeros();
        g.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * self.kind.h()));
        g.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-w.cross_matrix()));
        g
    }
}

/// Depth `c_z = m₃ᵀ X̃` (Eq. 4).
pub fn depth(m: &Matrix3x4<f64>, x: &Vector4<f64>) -> f64 {
    (m.row(2) * x)[0]
}

/// `p = M₁₂ X̃` (Eq. 3).
pub fn p_vector(m: &Matrix3x4<f64>, x: &Vector4<f64>) -> Vector2<f64> {
    let p = m * x;
    Vector2::new(p.x, p.y)
}

/// The image `y = M₁₂ X̃ / c_z` (Eq. 2); `None` when `c_z` is not positive or not finite.
pub fn project(m: &Matrix3x4<f64>, x: &Vector4<f64>) -> Option<Vector2<f64>> {
    let z = depth(m, x);
    let y = p_vector(m, x) / z;
    (z > 0.0 && y.iter().all(|v| v.is_finite())).then_some(y)
}

/// `a(t)` of Eq. 5 (`ċ_z = aᵀ ṙ`): `a = [h p₃; w × p₃]`.
pub fn a_vector(
    m: &Matrix3x4<f64>,
    feature: &BodyFeature,
    base_from_ee: &Isometry3<f64>,
) -> Vector6<f64> {
    let g = feature.velocity_map(base_from_ee);
    let p3 = Vector3::new(m[(2, 0)], m[(2, 1)], m[(2, 2)]);
    g.transpose() * p3
}

/// The depth-independent interaction matrix `A(t)` of Eq. 6 (`c_z ẏ = A ṙ`):
/// `A = P₁₂ [h I₃, −sk(w)] − y aᵀ`, with `y` the (measured or projected) image of the feature.
pub fn a_matrix(
    m: &Matrix3x4<f64>,
    feature: &BodyFeature,
    base_from_ee: &Isometry3<f64>,
    y: &Vector2<f64>,
) -> Matrix2x6<f64> {
    let g = feature.velocity_map(base_from_ee);
    let p12 = m.fixed_view::<2, 3>(0, 0);
    p12 * g - y * a_vector(m, feature, base_from_ee).transpose()
}

/// `L` with `A ρ = L vec(M)` (row-major `vec`), for `g = [h I₃, −sk(w)] ρ`: row `a` has `g_c` at
/// `M[(a, c)]` and `−y_a g_c` at `M[(2, c)]`, `c < 3`.
fn a_rho_full(g: &Vector3<f64>, y: &Vector2<f64>) -> Regressor12 {
    let mut l = Regressor12::zeros();
    for a in 0..2 {
        for c in 0..3 {
            l[(a, 4 * a + c)] = g[c];
            l[(a, 8 + c)] = -y[a] * g[c];
        }
    }
    l
}

/// `ℓ` with `aᵀ ρ = ℓ vec(M)`: `g_c` at `M[(2, c)]`.
fn a_dot_rho_full(g: &Vector3<f64>) -> SMatrix<f64, 1, 12> {
    let mut l = SMatrix::<f64, 1, 12>::zeros();
    for c in 0..3 {
        l[(0, 8 + c)] = g[c];
    }
    l
}

/// `W_full` with `e = ĉ_z y − p̂ = W_full vec(M̂)` (Eq. 14): row `a` has `−X̃_j` at `M[(a, j)]`
/// and `y_a X̃_j` at `M[(2, j)]`.
fn e_full(x: &Vector4<f64>, y: &Vector2<f64>) -> Regressor12 {
    let mut l = Regressor12::zeros();
    for a in 0..2 {
        for j in 0..4 {
            l[(a, 4 * a + j)] = -x[j];
            l[(a, 8 + j)] = y[a] * x[j];
        }
    }
    l
}

/// The unknown parameters `θ` of one feature (Eq. 7): the entries of `M` the feature depends
/// on, minus one entry held fixed at `fixed_value` to remove the scale of `M`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameterisation {
    /// Row-major indices into `M` of the free parameters, in the order of `θ`.
    pub free: Vec<usize>,
    /// Row-major index of the fixed entry.
    pub fixed: usize,
    /// Its value.
    pub fixed_value: f64,
}

impl Parameterisation {
    /// The parameterisation of a `kind` feature around an initial estimate `m0`, fixing the
    /// entry `fixed` (row-major) at its value in `m0`. Fails when that entry is not used by the
    /// feature, is zero or is not finite.
    pub fn new(kind: FeatureKind, m0: &Matrix3x4<f64>, fixed: usize) -> Result<Self> {
        let entries = kind.entries();
        if !entries.contains(&fixed) {
            return Err(ControlError::InvalidInput {
                what: "fixed entry of M".into(),
                problem: format!("index {fixed} is not a parameter of a {kind:?} feature"),
            });
        }
        let fixed_value = m0[(fixed / 4, fixed % 4)];
        if !(fixed_value.is_finite() && fixed_value != 0.0) {
            return Err(ControlError::InvalidInput {
                what: "fixed entry of M".into(),
                problem: format!("M[{fixed}] = {fixed_value} must be finite and non-zero"),
            });
        }
        Ok(Self {
            free: entries.into_iter().filter(|&i| i != fixed).collect(),
            fixed,
            fixed_value,
        })
    }

    /// Number of free parameters.
    pub fn len(&self) -> usize {
        self.free.len()
    }

    /// True when there are no free parameters.
    pub fn is_empty(&self) -> bool {
        self.free.is_empty()
    }

    /// `θ` of a matrix `m`, after scaling `m` so that its fixed entry equals `fixed_value` (the
    /// true parameters of a true `M`). Fails when that entry of `m` is zero or not finite.
    pub fn theta_of(&self, m: &Matrix3x4<f64>) -> Result<DVector<f64>> {
        let v = m[(self.fixed / 4, self.fixed % 4)];
        let s = self.fixed_value / v;
        if !s.is_finite() || s == 0.0 {
            return Err(ControlError::Singular {
                what: "scale of M".into(),
                problem: format!("fixed entry M[{}] = {v}", self.fixed),
            });
        }
        Ok(DVector::from_iterator(
            self.len(),
            self.free.iter().map(|&i| s * m[(i / 4, i % 4)]),
        ))
    }

    /// `m` scaled so that its fixed entry equals `fixed_value` (the matrix `θ_of` reads).
    pub fn normalise(&self, m: &Matrix3x4<f64>) -> Result<Matrix3x4<f64>> {
        self.matrix(&self.theta_of(m)?)
    }

    /// The matrix `M(θ)` (entries the feature does not use are zero). Fails on a `θ` of the
    /// wrong length.
    pub fn matrix(&self, theta: &DVector<f64>) -> Result<Matrix3x4<f64>> {
        if theta.len() != self.len() {
            return Err(ControlError::DimensionMismatch {
                what: "parameter vector theta".into(),
                expected: self.len(),
                found: theta.len(),
            });
        }
        let mut m = Matrix3x4::zeros();
        for (&i, &t) in self.free.iter().zip(theta.iter()) {
            m[(i / 4, i % 4)] = t;
        }
        m[(self.fixed / 4, self.fixed % 4)] = self.fixed_value;
        Ok(m)
    }

    /// Splits a `2 × 12` map on `vec(M)` into `(Q, σ)`: the free columns and the fixed
    /// column times `fixed_value`.
    fn split<const R: usize>(
        &self,
        full: &SMatrix<f64, R, 12>,
    ) -> (nalgebra::DMatrix<f64>, nalgebra::DVector<f64>) {
        let q = nalgebra::DMatrix::from_fn(R, self.len(), |r, k| full[(r, self.free[k])]);
        let sigma = nalgebra::DVector::from_fn(R, |r, _| full[(r, self.fixed)] * self.fixed_value);
        (q, sigma)
    }

    /// `Q(ρ, y)` and `σ` of Eq. 7: `A(t) ρ = Q θ + σ` for every `θ` (`A` built from `M(θ)`).
    pub fn q_sigma(
        &self,
        feature: &BodyFeature,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        rho: &Vector6<f64>,
    ) -> (nalgebra::DMatrix<f64>, nalgebra::DVector<f64>) {
        let g = feature.velocity_map(base_from_ee) * rho;
        self.split(&a_rho_full(&g, y))
    }

    /// The regressor of `a(t)ᵀ ρ = q_aᵀ θ + σ_a` (Eq. 5 is linear in `m₃` too).
    pub fn a_regressor(
        &self,
        feature: &BodyFeature,
        base_from_ee: &Isometry3<f64>,
        rho: &Vector6<f64>,
    ) -> (nalgebra::DMatrix<f64>, nalgebra::DVector<f64>) {
        let g = feature.velocity_map(base_from_ee) * rho;
        self.split(&a_dot_rho_full(&g))
    }

    /// `W(r(t), y(t))` of Eq. 14 and the offset `w₀`: `e = ĉ_z y − p̂ = W θ̂ + w₀`. With the
    /// true `θ` the error is zero, so `e = W (θ̂ − θ) = W Δθ`.
    pub fn w_regressor(
        &self,
        feature: &BodyFeature,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
    ) -> (nalgebra::DMatrix<f64>, nalgebra::DVector<f64>) {
        self.split(&e_full(&feature.homogeneous(base_from_ee), y))
    }

    /// `Y(r(t), y(t))` of Eq. 13 for the controller term `u = −(Aᵀ + ½ a Δyᵀ) K₁ Δy` (with
    /// `K₁ = k₁ I₂`): `û − u = Y (θ̂ − θ)` (6 × n). Column `c` of `Aᵀ κ` is `(A e_c)·κ`, so row
    /// `c` of `Y` is `−(κᵀ Q(e_c, y) + ½ (Δyᵀ κ) q_a(e_c)ᵀ)`, `κ = K₁ Δy`.
    pub fn y_regressor(
        &self,
        feature: &BodyFeature,
        base_from_ee: &Isometry3<f64>,
        y: &Vector2<f64>,
        dy: &Vector2<f64>,
        k1: f64,
    ) -> nalgebra::DMatrix<f64> {
        let kappa = dy * k1;
        let quad = dy.dot(&kappa);
        let gmap = feature.velocity_map(base_from_ee);
        let mut out = nalgebra::DMatrix::zeros(6, self.len());
        for c in 0..6 {
            let g = gmap.column(c).into_owned();
            let l = a_rho_full(&g, y);
            let la = a_dot_rho_full(&g);
            let row = kappa.transpose() * l + la * (0.5 * quad);
            for (k, &i) in self.free.iter().enumerate() {
                out[(c, k)] = -row[(0, i)];
            }
        }
        out
    }
}

/// The camera matrix `M = Ω · cam_from_base` of Eq. 2 from a pinhole `K` (3 × 3, pixels) and a
/// pose (metres).
pub fn projection_matrix(k: &Matrix3<f64>, cam_from_base: &Isometry3<f64>) -> Matrix3x4<f64> {
    let h = cam_from_base.to_homogeneous();
    k * h.fixed_view::<3, 4>(0, 0)
}

/// Smallest over largest singular value of the left 3 × 3 block of `M` (0 when degenerate or
/// not finite): a full-rank projection has a well-conditioned `P`.
pub fn conditioning(m: &Matrix3x4<f64>) -> f64 {
    if !m.iter().all(|v| v.is_finite()) {
        return 0.0;
    }
    let p: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    // Scale the rows alike (pixel rows are ~f, the depth row ~1).
    let mut p = p;
    for r in 0..3 {
        let n = p.row(r).norm();
        if !(n > 0.0) {
            return 0.0;
        }
        let row = p.row(r) / n;
        p.set_row(r, &row);
    }
    let sv = p.singular_values();
    let (lo, hi) = (sv.min(), sv.max());
    if hi > 0.0 && lo.is_finite() {
        lo / hi
    } else {
        0.0
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(in crate::uncalibrated) fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.3..0.3),
            ),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )),
        )
    }

    /// A camera 2 m in front of the base origin, looking at it.
    pub(in crate::uncalibrated) fn random_m(rng: &mut ChaCha8Rng) -> Matrix3x4<f64> {
        let f = rng.gen_range(500.0..3000.0);
        let k = Matrix3::new(
            f,
            0.0,
            rng.gen_range(300.0..1000.0),
            0.0,
            f * rng.gen_range(0.9..1.1),
            rng.gen_range(200.0..800.0),
            0.0,
            0.0,
            1.0,
        );
        let cam_from_base = Isometry3::from_parts(
            Translation3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1), 2.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.3..0.3),
            )),
        );
        projection_matrix(&k, &cam_from_base)
    }

    fn random_feature(rng: &mut ChaCha8Rng, kind: FeatureKind) -> BodyFeature {
        let x = Vector3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
        );
        match kind {
            FeatureKind::Point => BodyFeature::point(x),
            // Keep the direction pointing away from the camera (positive depth).
            FeatureKind::Direction => BodyFeature::direction(x),
        }
    }

    fn random_twist(rng: &mut ChaCha8Rng) -> Vector6<f64> {
        Vector6::from_fn(|_, _| rng.gen_range(-1.0..1.0))
    }

    /// Pose after moving with twist `rho` (base frame, about the end-effector origin) for `s`.
    pub(in crate::uncalibrated) fn moved(
        t: &Isometry3<f64>,
        rho: &Vector6<f64>,
        s: f64,
    ) -> Isometry3<f64> {
        let v = Vector3::new(rho[0], rho[1], rho[2]);
        let w = Vector3::new(rho[3], rho[4], rho[5]);
        Isometry3::from_parts(
            Translation3::from(t.translation.vector + v * s),
            UnitQuaternion::from_scaled_axis(w * s) * t.rotation,
        )
    }

    #[test]
    fn a_and_big_a_match_finite_differences_of_cz_and_cz_y() {
        let mut rng = ChaCha8Rng::seed_from_u64(61);
        for trial in 0..200 {
            let kind = if trial % 2 == 0 {
                FeatureKind::Point
            } else {
                FeatureKind::Direction
            };
            let m = random_m(&mut rng);
            let f = random_feature(&mut rng, kind);
            let t = random_pose(&mut rng);
            let rho = random_twist(&mut rng);
            let x = f.homogeneous(&t);
            let z = depth(&m, &x);
            let y = p_vector(&m, &x) / z;
            let h = 1e-6;
            let (xp, xm) = (
                f.homogeneous(&moved(&t, &rho, h)),
                f.homogeneous(&moved(&t, &rho, -h)),
            );
            let zdot = (depth(&m, &xp) - depth(&m, &xm)) / (2.0 * h);
            let pdot = (p_vector(&m, &xp) - p_vector(&m, &xm)) / (2.0 * h);
            let a = a_vector(&m, &f, &t);
            assert!(
                (a.dot(&rho) - zdot).abs() < 1e-6 * (1.0 + zdot.abs()),
                "Eq. 5: {} vs {zdot}",
                a.dot(&rho)
            );
            // Eq. 6: c_z ẏ = ṗ − ċ_z y
            let expected = pdot - y * zdot;
            let got = a_matrix(&m, &f, &t, &y) * rho;
            assert!(
                (got - expected).norm() < 1e-6 * (1.0 + expected.norm()),
                "Eq. 6: {got} vs {expected}"
            );
            // and the interaction matrix A / c_z is the derivative of the image itself
            if kind == FeatureKind::Point || z.abs() > 0.1 {
                let yp = p_vector(&m, &xp) / depth(&m, &xp);
                let ym = p_vector(&m, &xm) / depth(&m, &xm);
                let ydot = (yp - ym) / (2.0 * h);
                assert!((got / z - ydot).norm() < 1e-5 * (1.0 + ydot.norm()));
            }
        }
    }

    #[test]
    fn eq7_linear_parameterisation_is_exact() {
        let mut rng = ChaCha8Rng::seed_from_u64(62);
        for trial in 0..200 {
            let kind = if trial % 2 == 0 {
                FeatureKind::Point
            } else {
                FeatureKind::Direction
            };
            let m0 = random_m(&mut rng);
            let fixed = if kind == FeatureKind::Point { 11 } else { 10 };
            let par = Parameterisation::new(kind, &m0, fixed).unwrap();
            // any θ, not only the true one
            let theta = DVector::from_fn(par.len(), |_, _| rng.gen_range(-3000.0..3000.0));
            let m = par.matrix(&theta).unwrap();
            let f = random_feature(&mut rng, kind);
            let t = random_pose(&mut rng);
            let y = Vector2::new(rng.gen_range(0.0..2000.0), rng.gen_range(0.0..2000.0));
            let rho = random_twist(&mut rng);
            let (q, sigma) = par.q_sigma(&f, &t, &y, &rho);
            let lhs = a_matrix(&m, &f, &t, &y) * rho;
            let rhs = &q * &theta + sigma;
            assert!((lhs[0] - rhs[0]).abs() + (lhs[1] - rhs[1]).abs() < 1e-9 * (1.0 + lhs.norm()));
            let (qa, sa) = par.a_regressor(&f, &t, &rho);
            let a_rho = (&qa * &theta + sa)[0];
            assert!((a_vector(&m, &f, &t).dot(&rho) - a_rho).abs() < 1e-9 * (1.0 + a_rho.abs()));
            // round trip θ ↔ M
            assert!((par.theta_of(&m).unwrap() - &theta).norm() < 1e-9 * theta.norm());
        }
    }

    #[test]
    fn eq14_error_is_w_times_parameter_error_and_zero_at_the_truth() {
        let mut rng = ChaCha8Rng::seed_from_u64(63);
        for trial in 0..200 {
            let kind = if trial % 2 == 0 {
                FeatureKind::Point
            } else {
                FeatureKind::Direction
            };
            let m_true = random_m(&mut rng);
            let m0 = random_m(&mut rng); // a wrong estimate gives the scale
            let par = Parameterisation::new(kind, &m0, 10).unwrap();
            let theta_true = par.theta_of(&m_true).unwrap();
            let f = random_feature(&mut rng, kind);
            let t = random_pose(&mut rng);
            let x = f.homogeneous(&t);
            let y = p_vector(&m_true, &x) / depth(&m_true, &x); // measured image
            let theta_hat = par.theta_of(&m0).unwrap();
            let m_hat = par.matrix(&theta_hat).unwrap();
            let e = y * depth(&m_hat, &x) - p_vector(&m_hat, &x);
            let (w, w0) = par.w_regressor(&f, &t, &y);
            let e_lin = &w * (&theta_hat - &theta_true);
            assert!(
                (e[0] - e_lin[0]).abs() + (e[1] - e_lin[1]).abs() < 1e-7 * (1.0 + e.norm()),
                "{e} vs {e_lin}"
            );
            let e_aff = &w * &theta_hat + &w0;
            assert!((e[0] - e_aff[0]).abs() + (e[1] - e_aff[1]).abs() < 1e-7 * (1.0 + e.norm()));
            assert!((&w * &theta_true + &w0).norm() < 1e-7 * (1.0 + y.norm()));
        }
    }

    #[test]
    fn eq13_y_regressor_is_the_controller_difference() {
        let mut rng = ChaCha8Rng::seed_from_u64(64);
        for trial in 0..100 {
            let kind = if trial % 2 == 0 {
                FeatureKind::Point
            } else {
                FeatureKind::Direction
            };
            let m_true = random_m(&mut rng);
            let m0 = random_m(&mut rng);
            let par = Parameterisation::new(kind, &m0, 10).unwrap();
            let (th, th_hat) = (par.theta_of(&m_true).unwrap(), par.theta_of(&m0).unwrap());
            let (m, m_hat) = (par.matrix(&th).unwrap(), par.matrix(&th_hat).unwrap());
            let f = random_feature(&mut rng, kind);
            let t = random_pose(&mut rng);
            let y = Vector2::new(rng.gen_range(0.0..2000.0), rng.gen_range(0.0..2000.0));
            let dy = Vector2::new(rng.gen_range(-50.0..50.0), rng.gen_range(-50.0..50.0));
            let k1 = 1e-6;
            let u = |mm: &Matrix3x4<f64>| -> Vector6<f64> {
                -(a_matrix(mm, &f, &t, &y).transpose()
                    + a_vector(mm, &f, &t) * dy.transpose() * 0.5)
                    * (dy * k1)
            };
            let diff = u(&m_hat) - u(&m);
            let yd = par.y_regressor(&f, &t, &y, &dy, k1) * (&th_hat - &th);
            let err = (0..6).map(|i| (diff[i] - yd[i]).abs()).fold(0.0, f64::max);
            assert!(err < 1e-8 * (1.0 + diff.norm()), "{err:e}");
        }
    }

    #[test]
    fn parameterisation_rejects_bad_fixed_entries() {
        let m = Matrix3x4::from_fn(|r, c| (r * 4 + c) as f64);
        assert!(Parameterisation::new(FeatureKind::Direction, &m, 3).is_err());
        assert!(Parameterisation::new(FeatureKind::Point, &m, 0).is_err()); // zero
        let p = Parameterisation::new(FeatureKind::Direction, &m, 10).unwrap();
        assert_eq!(p.len(), 8);
        assert_eq!(
            Parameterisation::new(FeatureKind::Point, &m, 11)
                .unwrap()
                .len(),
            11
        );
        assert!(p.matrix(&DVector::zeros(3)).is_err());
        assert_eq!(conditioning(&Matrix3x4::zeros()), 0.0);
        let mut nan = m;
        nan[(0, 0)] = f64::NAN;
        assert_eq!(conditioning(&nan), 0.0);
    }
}
