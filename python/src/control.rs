//! Control: interaction matrices (point, line, vanishing point / depth-independent), one IBVS
//! step with joint-limit avoidance, the uncalibrated estimator, URDF chains.

use crate::arrays::{matrix, matrix_to_py, vector, vector_to_py};
use crate::vision::{merged, Camera};
use crate::{err, from_py, value_error};
use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
    Vector6,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vservo_calib::ImagePoint;
use vservo_control::uncalibrated::{self, BodyFeature, FeatureGains};
use vservo_control::{IbvsOptions, SerialChain};

/// A rigid transform from a 4 x 4 homogeneous matrix (rotation orthonormal to 1e-6).
pub(crate) fn isometry(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Isometry3<f64>> {
    let m = matrix(obj, what)?;
    if m.shape() != (4, 4) {
        return Err(value_error(
            what,
            format!("shape {:?}, expected (4, 4)", m.shape()),
        ));
    }
    let r = Matrix3::from_fn(|i, j| m[(i, j)]);
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 || r.determinant() < 0.0 {
        return Err(value_error(what, "the rotation block is not a rotation"));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        rot,
    ))
}

fn m34(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Matrix3x4<f64>> {
    let m = matrix(obj, what)?;
    if m.shape() != (3, 4) {
        return Err(value_error(
            what,
            format!("shape {:?}, expected (3, 4)", m.shape()),
        ));
    }
    Ok(Matrix3x4::from_fn(|i, j| m[(i, j)]))
}

fn vec3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vector3<f64>> {
    let v = vector(obj, what, Some(3))?;
    Ok(Vector3::new(v[0], v[1], v[2]))
}

fn vec2(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vector2<f64>> {
    let v = vector(obj, what, Some(2))?;
    Ok(Vector2::new(v[0], v[1]))
}

fn body_feature(kind: &str, x_ee: &Bound<'_, PyAny>) -> PyResult<BodyFeature> {
    let x = vec3(x_ee, "x_ee")?;
    match kind {
        "point" => Ok(BodyFeature::point(x)),
        "direction" => Ok(BodyFeature::direction(x)),
        other => Err(value_error(
            "kind",
            format!("`{other}`: expected \"point\" or \"direction\" (a vanishing point)"),
        )),
    }
}

/// The 2 x 6 interaction matrix of a normalised image point `(x, y)` at depth `depth_m`
/// (camera velocity `[v; ω]`).
#[pyfunction]
fn point_interaction(py: Python<'_>, x: f64, y: f64, depth_m: f64) -> PyResult<Bound<'_, PyAny>> {
    if !(depth_m.is_finite() && depth_m > 0.0 && x.is_finite() && y.is_finite()) {
        return Err(value_error(
            "depth_m",
            format!("{depth_m} must be finite and > 0 (x, y finite)"),
        ));
    }
    matrix_to_py(py, &vservo_control::point_interaction_norm(x, y, depth_m))
}

/// The 2 x 6 interaction matrix of a pixel point `(u, v)` at depth `depth_m` (Eq. 19 of
/// dual-arm-multicamera-ibvs).
#[pyfunction]
fn point_interaction_px<'py>(
    py: Python<'py>,
    camera: PyRef<'py, Camera>,
    u: f64,
    v: f64,
    depth_m: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let l = vservo_control::point_interaction_px(&camera.inner, ImagePoint::new(u, v), depth_m)
        .map_err(err)?;
    matrix_to_py(py, &l)
}

/// The 2 x 6 interaction matrix (rows ρ̇, θ̇) of the line through the pixels `c` and `t`
/// (depths `z_c_m`, `z_t_m`) at angle `theta_rad` (Eq. 38 of dual-arm-multicamera-ibvs).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn line_interaction_px<'py>(
    py: Python<'py>,
    camera: PyRef<'py, Camera>,
    c: &Bound<'py, PyAny>,
    z_c_m: f64,
    t: &Bound<'py, PyAny>,
    z_t_m: f64,
    theta_rad: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let l = vservo_control::multitask::line_interaction_px(
        &camera.inner,
        crate::vision::point(c, "c")?,
        z_c_m,
        crate::vision::point(t, "t")?,
        z_t_m,
        theta_rad,
    )
    .map_err(err)?;
    matrix_to_py(py, &l)
}

/// The depth-independent interaction matrix `A` (2 x 6, Eq. 6 of uncalibrated-peg-in-hole,
/// `c_z ẏ = A ṙ`) of a feature carried by the end effector: `kind` `"point"` (`x_ee` metres) or
/// `"direction"` (its image is a vanishing point), projection matrix `m` (3 x 4), pose
/// `base_from_ee` (4 x 4), image `y` (pixels).
#[pyfunction]
fn depth_independent_interaction<'py>(
    py: Python<'py>,
    kind: &str,
    x_ee: &Bound<'py, PyAny>,
    m: &Bound<'py, PyAny>,
    base_from_ee: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let f = body_feature(kind, x_ee)?;
    let a = uncalibrated::a_matrix(
        &m34(m, "m")?,
        &f,
        &isometry(base_from_ee, "base_from_ee")?,
        &vec2(y, "y")?,
    );
    matrix_to_py(py, &a)
}

/// A serial chain (URDF joints from `base` to `tip`).
#[pyclass(module = "vservo", name = "Chain")]
pub struct Chain {
    inner: SerialChain,
}

#[pymethods]
impl Chain {
    /// The chain `base_link` -> `tip_link` of a URDF file (revolute, continuous, fixed joints).
    #[staticmethod]
    fn from_urdf(path: std::path::PathBuf, base_link: &str, tip_link: &str) -> PyResult<Self> {
        Ok(Chain {
            inner: vservo_control::load_urdf_chain(&path, base_link, tip_link).map_err(err)?,
        })
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.inner.dof()
    }

    /// Joint names.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// `base_from_tip` at joints `q` (radians) as a 4 x 4 matrix.
    fn forward<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let q = vector(q, "q", Some(self.inner.dof()))?;
        let t = self.inner.forward(&q).map_err(err)?;
        matrix_to_py(py, &t.to_homogeneous())
    }

    /// The 6 x n geometric Jacobian (rows v, ω in the base frame, at the tip) at `q`.
    fn jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let q = vector(q, "q", Some(self.inner.dof()))?;
        matrix_to_py(py, &self.inner.jacobian(&q).map_err(err)?)
    }

    /// Lower joint limits, radians.
    fn lower_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vector_to_py(py, self.inner.lower_limits().as_slice())
    }

    /// Upper joint limits, radians.
    fn upper_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vector_to_py(py, self.inner.upper_limits().as_slice())
    }
}

/// One step of IBVS with joint-limit avoidance (Eq. 26-28 of dual-arm-multicamera-ibvs):
/// `q̇ = -λ J⁺ e + (I - J⁺J) α`, scaled to the chain's speed limits. `jacobian` m x n, `error`
/// m, `q` n, `options` a dict of `IbvsOptions` fields. Returns a dict `qdot_rad_s` (array),
/// `saturation_scale`, `jacobian_rank`.
#[pyfunction]
#[pyo3(signature = (jacobian, error, q, chain, options=None))]
fn ibvs_step<'py>(
    py: Python<'py>,
    jacobian: &Bound<'py, PyAny>,
    error: &Bound<'py, PyAny>,
    q: &Bound<'py, PyAny>,
    chain: PyRef<'py, Chain>,
    options: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts: IbvsOptions = merged(&IbvsOptions::default(), options, "options")?;
    let j = matrix(jacobian, "jacobian")?;
    let e = vector(error, "error", Some(j.nrows()))?;
    let q = vector(q, "q", Some(chain.inner.dof()))?;
    let c = vservo_control::ibvs_step(&j, &e, &q, &chain.inner, &opts).map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("qdot_rad_s", vector_to_py(py, c.qdot_rad_s.as_slice()))?;
    d.set_item("saturation_scale", c.saturation_scale)?;
    d.set_item("jacobian_rank", c.jacobian_rank)?;
    Ok(d)
}

/// The adaptive estimate of one feature's projection parameters (uncalibrated-peg-in-hole,
/// Eq. 12-16): `FeatureEstimator(kind, x_ee, m0, fixed=11, window=10)`.
#[pyclass(module = "vservo", name = "FeatureEstimator")]
pub struct FeatureEstimator {
    inner: uncalibrated::FeatureEstimator,
}

#[pymethods]
impl FeatureEstimator {
    #[new]
    #[pyo3(signature = (kind, x_ee, m0, fixed=11, window=10))]
    fn new(
        kind: &str,
        x_ee: &Bound<'_, PyAny>,
        m0: &Bound<'_, PyAny>,
        fixed: usize,
        window: usize,
    ) -> PyResult<Self> {
        let f = body_feature(kind, x_ee)?;
        Ok(FeatureEstimator {
            inner: uncalibrated::FeatureEstimator::new(f, &m34(m0, "m0")?, fixed, window)
                .map_err(err)?,
        })
    }

    /// The parameter vector θ̂.
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vector_to_py(py, self.inner.theta().as_slice())
    }

    /// The estimated projection matrix M̂ (3 x 4).
    fn m_hat<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        matrix_to_py(py, &self.inner.m_hat())
    }

    /// The estimated depth at pose `base_from_ee` (4 x 4).
    fn depth_hat(&self, base_from_ee: &Bound<'_, PyAny>) -> PyResult<f64> {
        Ok(self
            .inner
            .depth_hat(&isometry(base_from_ee, "base_from_ee")?))
    }

    /// The controller term of Eq. 12 (a twist, 6) for image `y`, error `dy` and gain `k1`.
    fn control_term<'py>(
        &self,
        py: Python<'py>,
        base_from_ee: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
        dy: &Bound<'py, PyAny>,
        k1: f64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let t = self.inner.control_term(
            &isometry(base_from_ee, "base_from_ee")?,
            &vec2(y, "y")?,
            &vec2(dy, "dy")?,
            k1,
        );
        Ok(vector_to_py(py, t.as_slice()))
    }

    /// Store a sample (pose, measured image) in the window of Eq. 15.
    fn record(&mut self, base_from_ee: &Bound<'_, PyAny>, y: &Bound<'_, PyAny>) -> PyResult<()> {
        self.inner
            .record(&isometry(base_from_ee, "base_from_ee")?, &vec2(y, "y")?);
        Ok(())
    }

    /// Samples in the window.
    fn samples(&self) -> usize {
        self.inner.samples()
    }

    /// One update of Eq. 15 over `dt_s` with the twist applied, `gains` a dict `k1`, `k2`, `k3`.
    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        base_from_ee: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
        dy: &Bound<'_, PyAny>,
        twist: &Bound<'_, PyAny>,
        gains: &Bound<'_, PyAny>,
        dt_s: f64,
    ) -> PyResult<()> {
        let g: FeatureGains = from_py(gains, "gains")?;
        let tw = vector(twist, "twist", Some(6))?;
        self.inner
            .update(
                &isometry(base_from_ee, "base_from_ee")?,
                &vec2(y, "y")?,
                &vec2(dy, "dy")?,
                &Vector6::from_column_slice(tw.as_slice()),
                &g,
                dt_s,
            )
            .map_err(err)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Chain>()?;
    m.add_class::<FeatureEstimator>()?;
    m.add_function(wrap_pyfunction!(point_interaction, m)?)?;
    m.add_function(wrap_pyfunction!(point_interaction_px, m)?)?;
    m.add_function(wrap_pyfunction!(line_interaction_px, m)?)?;
    m.add_function(wrap_pyfunction!(depth_independent_interaction, m)?)?;
    m.add_function(wrap_pyfunction!(ibvs_step, m)?)?;
    Ok(())
}
