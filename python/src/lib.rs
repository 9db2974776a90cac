//! `vservo._native`: the Python bindings of vservo's crates (pyo3, abi3). The pure-Python package
//! `vservo` (python/vservo/) re-exports what is here and adds `vservo.batch` (Ray).
//!
//! Conventions of every binding:
//! - Frames are NumPy `uint8` arrays, `H x W` (grey) or `H x W x 3` (RGB). A C-contiguous array
//!   is read in place where the Rust side takes a borrowed view (`detect_tags`), and copied
//!   once into the frame buffer where it takes an owned image (the trackers); any other strides
//!   are copied in logical order. A wrong type or dtype is a `TypeError`, a wrong shape a
//!   `ValueError`, both naming the argument.
//! - Parameters are dicts with the fields of the serde structs of the TOML / JSON configs (missing
//!   fields keep their defaults where the struct has them); results are plain dicts, lists and
//!   NumPy arrays, through serde (JSON: floats round-trip bit for bit).
//! - Errors from vservo are `vservo.Error` (a `ValueError`) with the CLI's one-line message.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

mod arrays;
mod control;
mod mcap;
mod run;
mod vision;

// Module `vservo`: the class is `vservo.Error` for pickle too (Ray sends a task's exception back).
pyo3::create_exception!(
    vservo,
    Error,
    PyValueError,
    "An error reported by vservo: bad parameters, unreadable files, a failed run. The message is \
     the command line's one-line error."
);

/// A vservo error as `vservo.Error`, with the CLI's one-line message (contexts joined).
pub(crate) fn err(e: impl Into<anyhow::Error>) -> PyErr {
    let e: anyhow::Error = e.into();
    Error::new_err(format!("{e:#}").replace('\n', " "))
}

/// `what: message` as `vservo.Error`.
pub(crate) fn err_in(what: &str, e: impl std::fmt::Display) -> PyErr {
    Error::new_err(format!("{what}: {e}").replace('\n', " "))
}

/// A `TypeError` naming the argument.
pub(crate) fn type_error(what: &str, problem: impl std::fmt::Display) -> PyErr {
    PyTypeError::new_err(format!("{what}: {problem}"))
}

/// A `ValueError` naming the argument.
pub(crate) fn value_error(what: &str, problem: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {problem}"))
}

/// A Rust value as plain Python objects (through JSON, which round-trips floats exactly).
pub(crate) fn to_py<'py>(
    py: Python<'py>,
    v: &impl serde::Serialize,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| err_in("result", e))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A Python object (dict, list, numbers) as a Rust value of the serde struct `T`; a field that
/// does not fit is a `ValueError` naming `what` and serde's reason.
pub(crate) fn from_py<T: serde::de::DeserializeOwned>(
    obj: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<T> {
    let json = obj.py().import("json")?;
    let text: String = json
        .call_method1("dumps", (obj,))
        .map_err(|e| type_error(what, format!("not JSON-like data ({e})")))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| value_error(what, e))
}

/// The Python object as JSON text (for the serde structs that are read from JSON by vservo).
pub(crate) fn json_text(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<String> {
    let json = obj.py().import("json")?;
    json.call_method1("dumps", (obj,))
        .map_err(|e| type_error(what, format!("not JSON-like data ({e})")))?
        .extract()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<Error>())?;
    vision::register(m)?;
    mcap::register(m)?;
    control::register(m)?;
    run::register(m)?;
    Ok(())
}
