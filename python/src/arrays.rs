//! NumPy arrays in and out: frames (`uint8`, `H x W` or `H x W x 3`) and `float64` vectors and
//! matrices, with a `TypeError` / `ValueError` naming the argument for anything else.

use crate::{type_error, value_error};
use image::{GrayImage, RgbImage};
use nalgebra::{DMatrix, DVector};
use numpy::prelude::*;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayDyn, PyUntypedArray};
use pyo3::prelude::*;
use vservo_vision::FrameImage;

/// The array behind `obj`, checked to be `uint8` with shape `(H, W)` or `(H, W, 3)`, `H, W >= 1`.
fn u8_image_array<'py>(
    obj: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let py = obj.py();
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        let t = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        return Err(type_error(
            what,
            format!("expected a numpy.ndarray of dtype uint8 (H x W or H x W x 3), got {t}"),
        ));
    };
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(type_error(what, format!("dtype {dtype}, expected uint8")));
    }
    let shape = arr.shape().to_vec();
    let ok = matches!(shape.as_slice(), [h, w] | [h, w, 3] if *h > 0 && *w > 0);
    if !ok {
        return Err(value_error(
            what,
            format!("shape {shape:?}, expected (H, W) or (H, W, 3) with H, W >= 1"),
        ));
    }
    if shape[0] > u32::MAX as usize || shape[1] > u32::MAX as usize {
        return Err(value_error(what, format!("shape {shape:?} is too large")));
    }
    Ok(arr.cast::<PyArrayDyn<u8>>()?.clone())
}

/// The pixels of an image array in row-major order: borrowed when C-contiguous, else copied
/// (numpy's `as_slice` also accepts Fortran order, whose memory is column-major).
fn with_pixels<R>(arr: &Bound<'_, PyArrayDyn<u8>>, f: impl FnOnce(&[u8]) -> R) -> PyResult<R> {
    let ro = arr.try_readonly().map_err(|e| value_error("image", e))?;
    if arr.is_c_contiguous() {
        if let Ok(s) = ro.as_slice() {
            return Ok(f(s));
        }
    }
    let copied: Vec<u8> = ro.as_array().iter().copied().collect();
    Ok(f(&copied))
}

/// A frame image from a NumPy array (one copy into the image buffer).
pub fn frame_image(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<FrameImage> {
    let arr = u8_image_array(obj, what)?;
    let shape = arr.shape().to_vec();
    let (h, w) = (shape[0] as u32, shape[1] as u32);
    let data = with_pixels(&arr, |s| s.to_vec())?;
    let bad = || value_error(what, "pixel buffer does not match its shape");
    Ok(if shape.len() == 2 {
        FrameImage::Gray(GrayImage::from_raw(w, h, data).ok_or_else(bad)?)
    } else {
        FrameImage::Rgb(RgbImage::from_raw(w, h, data).ok_or_else(bad)?)
    })
}

/// Run `f` on the grey pixels of `obj` (`H x W` uint8) without a copy when it is C-contiguous.
pub fn with_gray<R>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    f: impl FnOnce(u32, u32, &[u8]) -> R,
) -> PyResult<R> {
    let arr = u8_image_array(obj, what)?;
    let shape = arr.shape().to_vec();
    if shape.len() != 2 {
        return Err(value_error(
            what,
            format!("shape {shape:?}, expected a grey image (H, W)"),
        ));
    }
    with_pixels(&arr, |s| f(shape[1] as u32, shape[0] as u32, s))
}

/// A frame image as a new NumPy array (`H x W` or `H x W x 3`, uint8).
pub fn image_to_py<'py>(py: Python<'py>, img: &FrameImage) -> PyResult<Bound<'py, PyAny>> {
    let (w, h) = img.dimensions();
    match img {
        FrameImage::Gray(g) => {
            let a = PyArray1::from_slice(py, g.as_raw());
            Ok(a.reshape([h as usize, w as usize])?.into_any())
        }
        FrameImage::Rgb(c) => {
            let a = PyArray1::from_slice(py, c.as_raw());
            let a: Bound<'py, PyArray3<u8>> = a.reshape([h as usize, w as usize, 3])?;
            Ok(a.into_any())
        }
    }
}

/// A float vector from any sequence of numbers (or a 1-D array), of length `n` when given.
pub fn vector(obj: &Bound<'_, PyAny>, what: &str, n: Option<usize>) -> PyResult<DVector<f64>> {
    let v: Vec<f64> = obj
        .extract()
        .map_err(|_| type_error(what, "expected a sequence of numbers"))?;
    if let Some(n) = n {
        if v.len() != n {
            return Err(value_error(
                what,
                format!("{} values, expected {n}", v.len()),
            ));
        }
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(value_error(what, "a value is not finite"));
    }
    Ok(DVector::from_vec(v))
}

/// A float matrix from a 2-D array or a list of rows.
pub fn matrix(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<DMatrix<f64>> {
    let rows: Vec<Vec<f64>> = obj
        .extract()
        .map_err(|_| type_error(what, "expected a 2-D array of numbers"))?;
    let m = rows.len();
    let n = rows.first().map_or(0, Vec::len);
    if m == 0 || n == 0 || rows.iter().any(|r| r.len() != n) {
        return Err(value_error(
            what,
            "expected a non-empty rectangular 2-D array",
        ));
    }
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        return Err(value_error(what, "a value is not finite"));
    }
    Ok(DMatrix::from_fn(m, n, |i, j| rows[i][j]))
}

/// A matrix (any nalgebra storage) as a new 2-D float64 array.
pub fn matrix_to_py<'py, R, C, S>(
    py: Python<'py>,
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> PyResult<Bound<'py, PyAny>>
where
    R: nalgebra::Dim,
    C: nalgebra::Dim,
    S: nalgebra::RawStorage<f64, R, C>,
{
    let (r, c) = m.shape();
    let rows: Vec<Vec<f64>> = (0..r)
        .map(|i| (0..c).map(|j| m[(i, j)]).collect())
        .collect();
    Ok(PyArray2::from_vec2(py, &rows)
        .map_err(|e| value_error("result", e))?
        .into_any())
}

/// A vector as a new 1-D float64 array.
pub fn vector_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyAny> {
    PyArray1::from_slice(py, v).into_any()
}
