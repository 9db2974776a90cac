//! Cameras, trackers and detectors: `vservo.Camera`, `BlobTracker`, `MeLineTracker`,
//! `measure_object`, `detect_tags`, `vanishing_point`, `read_image`.

use crate::arrays::{frame_image, image_to_py, matrix_to_py, with_gray};
use crate::{err, err_in, from_py, to_py, type_error, value_error};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::sync::Mutex;
use vservo_calib::opencv::{GrayView, TagDetector as RustTagDetector, TagFamily};
use vservo_calib::{CameraInfo, ImagePoint, NormalizedPoint};
use vservo_vision::{BlobParams, Frame, MeParams, ObjectParams, PixelLine, PixelRect, Tracked};

/// `base` with the fields of the dict `obj` over it (unknown fields are a `ValueError` naming
/// them); `base` itself when `obj` is `None`.
pub fn merged<T: Serialize + DeserializeOwned>(
    base: &T,
    obj: Option<&Bound<'_, PyAny>>,
    what: &str,
) -> PyResult<T> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        let v = serde_json::to_value(base).map_err(|e| err_in(what, e))?;
        return serde_json::from_value(v).map_err(|e| err_in(what, e));
    };
    let mut b = serde_json::to_value(base).map_err(|e| err_in(what, e))?;
    let user: serde_json::Value = from_py(obj, what)?;
    let (Some(bm), serde_json::Value::Object(um)) = (b.as_object_mut(), user) else {
        return Err(type_error(what, "expected a dict"));
    };
    for (k, v) in um {
        if !bm.contains_key(&k) {
            let known: Vec<&String> = bm.keys().collect();
            return Err(value_error(
                what,
                format!("unknown field `{k}` (fields: {known:?})"),
            ));
        }
        bm.insert(k, v);
    }
    serde_json::from_value(b).map_err(|e| value_error(what, e))
}

/// A tracked value as a dict with `status = "tracked"`, or `{"status": "lost", "reason": ...}`.
pub fn tracked_to_py<'py, T: Serialize>(
    py: Python<'py>,
    t: &Tracked<T>,
) -> PyResult<Bound<'py, PyAny>> {
    match t {
        Tracked::Tracked(v) => {
            let d = to_py(py, v)?;
            if let Ok(dict) = d.cast::<PyDict>() {
                dict.set_item("status", "tracked")?;
            }
            Ok(d)
        }
        Tracked::Lost { reason } => {
            let d = PyDict::new(py);
            d.set_item("status", "lost")?;
            d.set_item("reason", reason.to_string())?;
            Ok(d.into_any())
        }
    }
}

fn frame(image: &Bound<'_, PyAny>, stamp_ns: u64) -> PyResult<Frame> {
    Ok(Frame::new(stamp_ns, "python", frame_image(image, "image")?))
}

/// A pixel `(u, v)` from any sequence of two numbers (tuple, list, array).
pub fn point(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<ImagePoint> {
    let v: Vec<f64> = obj
        .extract()
        .map_err(|_| type_error(what, "expected (u, v) pixels"))?;
    match v.as_slice() {
        [u, v] => Ok(ImagePoint::new(*u, *v)),
        _ => Err(value_error(
            what,
            format!("{} values, expected (u, v) pixels", v.len()),
        )),
    }
}

/// A pinhole camera with distortion (calib's `Camera`): intrinsics in pixels, OpenCV's
/// distortion model, image size. Camera frame x right, y down, z forward.
#[pyclass(module = "vservo", name = "Camera")]
pub struct Camera {
    pub inner: vservo_calib::Camera,
}

#[pymethods]
impl Camera {
    /// `Camera(fx, fy, cx, cy, width, height, distortion=None)`; distortion `[k1, k2, p1, p2, k3]`.
    #[new]
    #[pyo3(signature = (fx, fy, cx, cy, width, height, distortion=None))]
    fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
        distortion: Option<[f64; 5]>,
    ) -> PyResult<Self> {
        let mut c = vservo_calib::Camera::new(fx, fy, cx, cy, width, height).map_err(err)?;
        if let Some([k1, k2, p1, p2, k3]) = distortion {
            c = c.with_distortion(vservo_calib::Distortion { k1, k2, p1, p2, k3 });
            c.validate().map_err(err)?;
        }
        Ok(Camera { inner: c })
    }

    /// The camera of a ROS `camera_info` YAML file (as `vservo calib intrinsics` writes).
    #[staticmethod]
    fn from_yaml(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Camera {
            inner: CameraInfo::load(&path).map_err(err)?.camera,
        })
    }

    /// The camera of a dict with the serde fields (`fx_px`, ..., `distortion`, `width_px`, ...).
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        let c: vservo_calib::Camera = from_py(d, "camera")?;
        c.validate().map_err(err)?;
        Ok(Camera { inner: c })
    }

    /// The serde fields as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.inner)
    }

    /// The 3 x 3 intrinsic matrix K.
    fn k<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        matrix_to_py(py, &self.inner.k_matrix())
    }

    #[getter]
    fn width(&self) -> u32 {
        self.inner.width_px
    }

    #[getter]
    fn height(&self) -> u32 {
        self.inner.height_px
    }

    /// Pixel of a point `(X, Y, Z)` in the camera frame (metres): `(u, v)` with distortion, or
    /// `None` behind the camera.
    fn project(&self, point_cam: [f64; 3]) -> Option<(f64, f64)> {
        let p = nalgebra::Point3::new(point_cam[0], point_cam[1], point_cam[2]);
        self.inner
            .project(&p)
            .map(|pr| (pr.pixel.u_px, pr.pixel.v_px))
    }

    /// Pixel `(u, v)` of a normalised (undistorted) point `(x, y)`.
    fn pixel_from_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.inner.pixel_from_normalized(NormalizedPoint {
            x_norm: x,
            y_norm: y,
        });
        (p.u_px, p.v_px)
    }

    /// Normalised undistorted point `(x, y)` of a pixel, or `None` when it cannot be undistorted.
    fn normalized_from_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        self.inner
            .normalized_from_pixel(ImagePoint::new(u, v))
            .map(|n| (n.x_norm, n.y_norm))
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Camera(fx={}, fy={}, cx={}, cy={}, width={}, height={})",
            c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.width_px, c.height_px
        )
    }
}

fn blob_preset(preset: &str) -> PyResult<BlobParams> {
    match preset {
        "default" => Ok(BlobParams::default()),
        "white_dots" => Ok(BlobParams::white_dots()),
        other => Err(value_error(
            "preset",
            format!("`{other}`: expected \"default\" or \"white_dots\""),
        )),
    }
}

/// Blobs tracked frame to frame (vision's `BlobTracker`): seeded in a first frame, then followed.
#[pyclass(module = "vservo", name = "BlobTracker")]
pub struct BlobTracker {
    inner: vservo_vision::BlobTracker,
}

#[pymethods]
impl BlobTracker {
    /// `BlobTracker(params=None, preset="default")`: `params` is a dict of `BlobParams` fields
    /// over the preset's (`"default"`: green markers, `"white_dots"`).
    #[new]
    #[pyo3(signature = (params=None, preset="default"))]
    fn new(params: Option<&Bound<'_, PyAny>>, preset: &str) -> PyResult<Self> {
        let p = merged(&blob_preset(preset)?, params, "params")?;
        Ok(BlobTracker {
            inner: vservo_vision::BlobTracker::new(p).map_err(err)?,
        })
    }

    /// The parameters of a preset as a dict.
    #[staticmethod]
    #[pyo3(signature = (preset="default"))]
    fn default_params<'py>(py: Python<'py>, preset: &str) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &blob_preset(preset)?)
    }

    /// The current parameters as a dict.
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.params())
    }

    /// Start from one seed pixel `(u, v)` per blob; a list of blob dicts (`centroid`, `area_px`,
    /// ..., `status`) in seed order.
    #[pyo3(signature = (image, seeds, stamp_ns=0))]
    fn init<'py>(
        &mut self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        seeds: Vec<Bound<'py, PyAny>>,
        stamp_ns: u64,
    ) -> PyResult<Bound<'py, PyList>> {
        let f = frame(image, stamp_ns)?;
        let seeds = seeds
            .iter()
            .enumerate()
            .map(|(i, s)| point(s, &format!("seeds[{i}]")))
            .collect::<PyResult<Vec<_>>>()?;
        let found = self.inner.init_from_seeds(&f, &seeds).map_err(err)?;
        let items = found
            .iter()
            .map(|t| tracked_to_py(py, t))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, items)
    }

    /// Track every blob into this frame; the list of blob dicts in seed order.
    #[pyo3(signature = (image, stamp_ns=0))]
    fn track<'py>(
        &mut self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        stamp_ns: u64,
    ) -> PyResult<Bound<'py, PyList>> {
        let f = frame(image, stamp_ns)?;
        let found = self.inner.track(&f).map_err(err)?;
        let items = found
            .iter()
            .map(|t| tracked_to_py(py, t))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, items)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }
}

/// One straight edge tracked by moving edges (vision's `MeLineTracker`).
#[pyclass(module = "vservo", name = "MeLineTracker")]
pub struct MeLineTracker {
    inner: vservo_vision::MeLineTracker,
}

#[pymethods]
impl MeLineTracker {
    /// `MeLineTracker(params=None)`: a dict of `MeParams` fields (the `[me]` table of a tracker
    /// file) over the defaults.
    #[new]
    #[pyo3(signature = (params=None))]
    fn new(params: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let p: MeParams = merged(&MeParams::default(), params, "params")?;
        p.validate().map_err(|e| err_in("params", e))?;
        Ok(MeLineTracker {
            inner: vservo_vision::MeLineTracker::new(p).map_err(err)?,
        })
    }

    /// The default parameters as a dict.
    #[staticmethod]
    fn default_params(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
        to_py(py, &MeParams::default())
    }

    /// Start on the edge through the pixels `p1`, `p2` of this frame; a line dict (`line`
    /// {a, b, c}, `extremities`, `sites`, `scale_px`, `status`).
    #[pyo3(signature = (image, p1, p2, stamp_ns=0))]
    fn init<'py>(
        &mut self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        p1: &Bound<'py, PyAny>,
        p2: &Bound<'py, PyAny>,
        stamp_ns: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let f = frame(image, stamp_ns)?;
        let m = self
            .inner
            .init_from_points(&f, point(p1, "p1")?, point(p2, "p2")?)
            .map_err(err)?;
        tracked_to_py(py, &m)
    }

    /// Track the edge into this frame; a line dict.
    #[pyo3(signature = (image, stamp_ns=0))]
    fn track<'py>(
        &mut self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        stamp_ns: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let f = frame(image, stamp_ns)?;
        let m = self.inner.track(&f).map_err(err)?;
        tracked_to_py(py, &m)
    }
}

/// The object features (centerline, tip and terminal points, ...) of one coloured object in an
/// RGB frame (vision's `measure_object`); `params` are `ObjectParams` fields over the preset
/// (`"plug"` or `"socket"`), `roi` `(x, y, w, h)`.
#[pyfunction]
#[pyo3(signature = (image, camera, params=None, preset="plug", roi=None))]
fn measure_object<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    camera: PyRef<'py, Camera>,
    params: Option<&Bound<'py, PyAny>>,
    preset: &str,
    roi: Option<[u32; 4]>,
) -> PyResult<Bound<'py, PyAny>> {
    let base = match preset {
        "plug" => ObjectParams::plug(),
        "socket" => ObjectParams::socket(),
        other => {
            return Err(value_error(
                "preset",
                format!("`{other}`: expected \"plug\" or \"socket\""),
            ))
        }
    };
    let p = merged(&base, params, "params")?;
    let f = frame(image, 0)?;
    let roi = roi.map(|[x, y, w, h]| PixelRect { x, y, w, h });
    let m = vservo_vision::measure_object(&f, &camera.inner, &p, roi).map_err(err)?;
    tracked_to_py(py, &m)
}

/// An AprilTag detector for one family (the decode table is built once: keep it for many
/// images).
#[pyclass(module = "vservo", name = "TagDetector")]
pub struct TagDetector {
    inner: Mutex<RustTagDetector>,
}

#[pymethods]
impl TagDetector {
    /// `TagDetector(family="tag36h11", decimate=1.0, min_decision_margin=20.0)`.
    #[new]
    #[pyo3(signature = (family="tag36h11", decimate=1.0, min_decision_margin=20.0))]
    fn new(family: &str, decimate: f32, min_decision_margin: f32) -> PyResult<Self> {
        let fam: TagFamily = family.parse().map_err(err)?;
        let mut d = RustTagDetector::new(fam).map_err(err)?;
        d.set_decimate(decimate).map_err(err)?;
        d.set_min_decision_margin(min_decision_margin)
            .map_err(err)?;
        Ok(TagDetector {
            inner: Mutex::new(d),
        })
    }

    /// The tags in a grey `H x W` uint8 image (read in place when C-contiguous): a list of dicts
    /// `id`, `corners` (4 x 2 array, the library's order, pixel centres at integer coordinates),
    /// `centre`, `hamming`, `decision_margin`.
    fn detect<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyList>> {
        let found = with_gray(image, "image", |w, h, px| -> PyResult<_> {
            let view = GrayView::new(w, h, px).map_err(err)?;
            let mut d = self
                .inner
                .lock()
                .map_err(|_| err_in("tag detector", "poisoned by an earlier panic"))?;
            d.detect(&view).map_err(err)
        })??;
        let mut items = Vec::new();
        for t in &found {
            let d = PyDict::new(py);
            d.set_item("id", t.id)?;
            let corners = nalgebra::Matrix4x2::from_fn(|i, j| {
                if j == 0 {
                    t.corners[i].u_px
                } else {
                    t.corners[i].v_px
                }
            });
            d.set_item("corners", matrix_to_py(py, &corners)?)?;
            d.set_item("centre", (t.centre.u_px, t.centre.v_px))?;
            d.set_item("hamming", t.hamming)?;
            d.set_item("decision_margin", t.decision_margin)?;
            items.push(d);
        }
        PyList::new(py, items)
    }
}

/// AprilTags in a grey image (one-off; build a `TagDetector` for many images).
#[pyfunction]
#[pyo3(signature = (image, family="tag36h11", decimate=1.0, min_decision_margin=20.0))]
fn detect_tags<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    family: &str,
    decimate: f32,
    min_decision_margin: f32,
) -> PyResult<Bound<'py, PyList>> {
    TagDetector::new(family, decimate, min_decision_margin)?.detect(py, image)
}

fn pixel_line(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PixelLine> {
    let (a, b, c): (f64, f64, f64) = if let Ok(t) = obj.extract() {
        t
    } else {
        let l: PixelLine = from_py(obj, what)?;
        (l.a, l.b, l.c)
    };
    PixelLine::from_coefficients(a, b, c)
        .ok_or_else(|| value_error(what, format!("({a}, {b}, {c}) is not a line")))
}

/// The vanishing point of two pixel lines `a u + b v + c = 0` (tuples `(a, b, c)` or dicts):
/// a dict `homogeneous`, `point` (or None at infinity), `at_infinity`, `direction`,
/// `angle_between_rad`, `sensitivity`.
#[pyfunction]
fn vanishing_point<'py>(
    py: Python<'py>,
    l1: &Bound<'py, PyAny>,
    l2: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let vp = vservo_vision::vanishing_point(&pixel_line(l1, "l1")?, &pixel_line(l2, "l2")?);
    to_py(py, &vp)
}

/// An image file (PNG, PGM/PPM, JPEG) as a NumPy array (`H x W` grey or `H x W x 3` RGB), as
/// vservo's image sequences read it.
#[pyfunction]
fn read_image(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Bound<'_, PyAny>> {
    let img = vservo_datasets::read_image(&path).map_err(err)?;
    image_to_py(py, &img)
}

/// A frame of the renderer (datasets' `render`) showing the plug of the dual-arm task (orange
/// body, magenta tip mark) at `cam_from_plug` (4 x 4, the plug's tool frame in the camera frame),
/// with grey noise `noise_sigma_grey` drawn from `seed`: an RGB array. Also the plug's body
/// length along its axis, `(axis_start_z_m, terminal_z_m)`, for placing it.
#[pyfunction]
#[pyo3(signature = (camera, cam_from_plug, noise_sigma_grey=0.0, seed=1))]
fn render_plug<'py>(
    py: Python<'py>,
    camera: PyRef<'py, Camera>,
    cam_from_plug: &Bound<'py, PyAny>,
    noise_sigma_grey: f64,
    seed: u64,
) -> PyResult<(Bound<'py, PyAny>, (f64, f64))> {
    use vservo_datasets::{render, FramePoses, HeldObject, RenderOptions, Scene};
    let pose = crate::control::isometry(cam_from_plug, "cam_from_plug")?;
    let plug = HeldObject::plug("plug", "p_");
    let mut scene = Scene::default();
    scene.primitives.extend(plug.primitives.clone());
    let mut poses = FramePoses::new();
    poses.insert("plug".into(), pose);
    let opts = RenderOptions {
        noise_sigma_grey,
        seed,
        ..RenderOptions::default()
    };
    let out = render(
        &scene,
        &poses,
        &camera.inner,
        &nalgebra::Isometry3::identity(),
        &opts,
    )
    .map_err(err)?;
    let img = image_to_py(py, &vservo_vision::FrameImage::Rgb(out.image))?;
    Ok((img, (plug.axis_start_m.z, plug.terminal_m.z)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_plug, m)?)?;
    m.add_class::<Camera>()?;
    m.add_class::<BlobTracker>()?;
    m.add_class::<MeLineTracker>()?;
    m.add_class::<TagDetector>()?;
    m.add_function(wrap_pyfunction!(measure_object, m)?)?;
    m.add_function(wrap_pyfunction!(detect_tags, m)?)?;
    m.add_function(wrap_pyfunction!(vanishing_point, m)?)?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    Ok(())
}
