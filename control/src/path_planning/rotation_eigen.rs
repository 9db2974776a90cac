//! Eigen-decomposition of a rotation, `R = U Λ(β) U*`, the basis of the rotation interpolation of
//! Eq. 7 of dual-arm-multicamera-ibvs (the paper's Ref. [29]).

use nalgebra::{Complex, Matrix3, Vector3};

use crate::error::{check_finite, ControlError, Result};

/// Rotations whose angle is below this (radians) are treated as the identity (axis `z`, β = 0).
pub const IDENTITY_ANGLE_RAD: f64 = 1e-12;

/// A rotation `R = exp(β [u]×)` written as `R = U Λ(β) U*` (used by Eq. 7 of
/// dual-arm-multicamera-ibvs).
///
/// `Λ(β) = diag(1, e^{iβ}, e^{-iβ})` and the columns of the unitary `U` are the eigenvectors
/// `u`, `w = (a - i b)/√2`, `w̄ = (a + i b)/√2`, where `(a, b, u)` is a right-handed orthonormal
/// basis (`b = u × a`). Convention: β ∈ [0, π]; the axis is `z` for the identity; at β = π exactly
/// both `±u` describe `R`, the one chosen is deterministic (from the symmetric part, sign from the
/// antisymmetric part when it is not zero), and the interpolated path turns about it.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationEigen {
    /// Unit rotation axis `u` (eigenvector of eigenvalue 1).
    pub axis: Vector3<f64>,
    /// Rotation angle β ∈ [0, π], radians.
    pub angle_rad: f64,
    /// The unitary matrix `U = [u, w, w̄]` of eigenvectors.
    pub eigenvectors: Matrix3<Complex<f64>>,
}

impl RotationEigen {
    /// Decomposes a rotation matrix. The angle comes from `atan2(|vee(R - Rᵀ)|/2, (tr R - 1)/2)`;
    /// the axis from the antisymmetric part `R - Rᵀ = 2 sin β [u]×` when β ≤ 2π/3, else from the
    /// symmetric part `(R + Rᵀ)/2 - cos β I = (1 - cos β) u uᵀ` (well conditioned near π), so no
    /// NaN appears at β = 0 or β = π. Fails when `r` is not finite or not a rotation (to 1e-6).
    pub fn new(r: &Matrix3<f64>) -> Result<Self> {
        check_finite("rotation to decompose", r.iter())?;
        let ortho = (r.transpose() * r - Matrix3::identity()).amax();
        if ortho > 1e-6 || r.determinant() < 0.0 {
            return Err(ControlError::InvalidInput {
                what: "rotation to decompose".into(),
                problem: format!(
                    "is not a rotation (|RᵀR - I| = {ortho:e}, det = {})",
                    r.determinant()
                ),
            });
        }
        // 2 sin β u
        let w2 = Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
        let sin_b = 0.5 * w2.norm();
        let cos_b = (0.5 * (r.trace() - 1.0)).clamp(-1.0, 1.0);
        let angle_rad = sin_b.atan2(cos_b);
        let axis = if angle_rad < IDENTITY_ANGLE_RAD {
            return Ok(Self::from_axis_angle(&Vector3::z(), 0.0));
        } else if cos_b > -0.5 {
            w2 / w2.norm()
        } else {
            let sym = 0.5 * (r + r.transpose()) - cos_b * Matrix3::identity();
            let j = (0..3)
                .max_by(|&a, &b| sym[(a, a)].total_cmp(&sym[(b, b)]))
                .unwrap_or(0);
            let col: Vector3<f64> = sym.column(j).into_owned();
            let n = col.norm();
            if n.is_nan() || n <= 0.0 {
                return Err(ControlError::Singular {
                    what: "rotation axis".into(),
                    problem: "symmetric part is zero".into(),
                });
            }
            let u = col / n;
            if u.dot(&w2) < 0.0 {
                -u
            } else {
                u
            }
        };
        Ok(Self::from_axis_angle(&axis, angle_rad))
    }

    /// The decomposition of `exp(angle_rad [axis]×)`; `axis` must be a unit vector.
    pub fn from_axis_angle(axis: &Vector3<f64>, angle_rad: f64) -> Self {
        let u = *axis;
        // Basis vector least aligned with u, made orthogonal to it.
        let k = (0..3)
            .min_by(|&a, &b| u[a].abs().total_cmp(&u[b].abs()))
            .unwrap_or(0);
        let mut e = Vector3::zeros();
        e[k] = 1.0;
        let a = (e - e.dot(&u) * u).normalize();
        let b = u.cross(&a);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let c = |x: f64, y: f64| Complex::new(x, y);
        let eigenvectors = Matrix3::new(
            c(u.x, 0.0),
            c(s * a.x, -s * b.x),
            c(s * a.x, s * b.x),
            c(u.y, 0.0),
            c(s * a.y, -s * b.y),
            c(s * a.y, s * b.y),
            c(u.z, 0.0),
            c(s * a.z, -s * b.z),
            c(s * a.z, s * b.z),
        );
        Self {
            axis: u,
            angle_rad,
            eigenvectors,
        }
    }

    /// `Λ(θ) = diag(1, e^{iθ}, e^{-iθ})`, the eigenvalue matrix of Eq. 7 of
    /// dual-arm-multicamera-ibvs.
    pub fn lambda(angle_rad: f64) -> Matrix3<Complex<f64>> {
        let e = Complex::new(angle_rad.cos(), angle_rad.sin());
        Matrix3::from_diagonal(&Vector3::new(Complex::new(1.0, 0.0), e, e.conj()))
    }

    /// `Re(U Λ(σβ) U*)`: the rotation by `σ β` about the axis.
    pub fn rotation_at(&self, sigma: f64) -> Matrix3<f64> {
        let m =
            self.eigenvectors * Self::lambda(sigma * self.angle_rad) * self.eigenvectors.adjoint();
        m.map(|z| z.re)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};
    use proptest::prelude::*;

    fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
        Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).into_inner()
    }

    #[test]
    fn eigenvectors_satisfy_r_u_equals_u_lambda() {
        let r = rot(Vector3::new(0.3, -0.5, 0.8), 1.1);
        let e = RotationEigen::new(&r).unwrap();
        let rc = r.map(|x| Complex::new(x, 0.0));
        let lhs = rc * e.eigenvectors;
        let rhs = e.eigenvectors * RotationEigen::lambda(e.angle_rad);
        assert!((lhs - rhs).camax() < 1e-14);
        // U is unitary
        let uu = e.eigenvectors.adjoint() * e.eigenvectors;
        assert!((uu - Matrix3::identity().map(|x| Complex::new(x, 0.0))).camax() < 1e-14);
        assert!((e.angle_rad - 1.1).abs() < 1e-14);
    }

    #[test]
    fn identity_and_half_turn_give_no_nan() {
        let e = RotationEigen::new(&Matrix3::identity()).unwrap();
        assert_eq!(e.angle_rad, 0.0);
        assert!((e.rotation_at(0.5) - Matrix3::identity()).amax() < 1e-15);
        for axis in [
            Vector3::x(),
            Vector3::new(1.0, 2.0, -3.0),
            Vector3::new(-1e-3, 1.0, 1e-4),
        ] {
            for angle in [std::f64::consts::PI, std::f64::consts::PI - 1e-9, 3.1] {
                let r = rot(axis, angle);
                let e = RotationEigen::new(&r).unwrap();
                assert!(e.axis.iter().all(|x| x.is_finite()));
                assert!(
                    (e.angle_rad - angle).abs() < 1e-7,
                    "{} vs {angle}",
                    e.angle_rad
                );
                assert!((e.rotation_at(1.0) - r).amax() < 1e-12);
                let half = e.rotation_at(0.5);
                let half_angle = Rotation3::from_matrix_unchecked(half).angle();
                assert!((half_angle - 0.5 * angle).abs() < 1e-7);
                if angle < std::f64::consts::PI {
                    // the sign of the axis follows the antisymmetric part
                    assert!(e.axis.dot(&axis.normalize()) > 0.999_999);
                }
            }
        }
    }

    #[test]
    fn rejects_non_rotations() {
        assert!(RotationEigen::new(&(2.0 * Matrix3::identity())).is_err());
        assert!(RotationEigen::new(&(-Matrix3::<f64>::identity())).is_err());
        let mut r = Matrix3::identity();
        r[(0, 1)] = f64::NAN;
        assert!(RotationEigen::new(&r).is_err());
    }

    proptest! {
        #[test]
        fn decomposition_reproduces_rotation(
            theta in 0.0f64..std::f64::consts::PI, phi in -3.2f64..3.2, angle in 0.0f64..(std::f64::consts::PI - 2e-6),
            sigma in 0.0f64..1.0,
        ) {
            let axis = Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            let r = rot(axis, angle);
            let e = RotationEigen::new(&r).unwrap();
            prop_assert!((e.rotation_at(1.0) - r).amax() < 1e-12);
            prop_assert!((e.rotation_at(sigma) - rot(axis, sigma * angle)).amax() < 1e-9);
        }
    }
}
