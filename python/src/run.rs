//! Closed loops and batches: `vservo.run` (one pre-alignment run), one trial of a `--trials`
//! batch as its `trials.csv` row (what `vservo.batch.trials` schedules), and `vservo track
//! --mcap` over one recording (what `vservo.batch.track` schedules). Each is single-run and
//! deterministic; the GIL is released while it runs.

use crate::{err, err_in, json_text, to_py, type_error};
use pyo3::prelude::*;
use pyo3::types::PyString;
use std::path::PathBuf;
use vservo::tasks::pre_align::episode::{batch_trial_row, demo_pre_align};
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tools::track_mcap::{config_from_toml, load_config, track_mcap, TrackerConfig};

/// A pre-alignment scenario: a built-in name (`"pre-align"`, `"plug-socket"`), a scenario file
/// (JSON, as `--print-scenario` writes) or a dict of the same content.
fn scenario(obj: &Bound<'_, PyAny>) -> PyResult<PreAlignScenario> {
    if let Ok(s) = obj.cast::<PyString>() {
        return PreAlignScenario::by_name_or_file(&s.to_cow()?).map_err(err);
    }
    if let Ok(p) = obj.extract::<PathBuf>() {
        return PreAlignScenario::load(&p).map_err(err);
    }
    let text = json_text(obj, "scenario")?;
    let s: PreAlignScenario =
        serde_json::from_str(&text).map_err(|e| err_in("scenario <dict>", e))?;
    s.validate()
        .map_err(|e| err_in("scenario <dict>", format!("{e:#}")))?;
    Ok(s)
}

/// The built-in pre-alignment scenario `name` as a dict (what `--print-scenario` prints).
#[pyfunction]
#[pyo3(signature = (name="pre-align"))]
fn scenario_dict<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    let s = match name {
        "pre-align" => PreAlignScenario::builtin(),
        "plug-socket" => PreAlignScenario::plug_socket(),
        other => {
            return Err(crate::value_error(
                "name",
                format!("`{other}`: expected \"pre-align\" or \"plug-socket\""),
            ))
        }
    };
    to_py(py, &s)
}

/// One `demo pre-align` run with `seed` into the run folder `out`; the summary as a dict.
#[pyfunction]
fn run_pre_align<'py>(
    py: Python<'py>,
    scenario_: &Bound<'py, PyAny>,
    seed: u64,
    out: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    let s = scenario(scenario_)?;
    let summary = py
        .detach(|| demo_pre_align(&s, &out, seed, 1))
        .map_err(err)?;
    to_py(py, &summary)
}

/// Trial `trial` (seed `seed`) of a `demo pre-align --trials` batch of `scenario`: the
/// `trials.csv` header and row, as lists of the CSV's fields.
#[pyfunction]
fn pre_align_trial_row(
    py: Python<'_>,
    scenario_: &Bound<'_, PyAny>,
    trial: usize,
    seed: u64,
) -> PyResult<(Vec<String>, Vec<String>)> {
    let s = scenario(scenario_)?;
    let row = py
        .detach(|| batch_trial_row(&s, trial, seed))
        .map_err(err)?;
    Ok((row.header(), row.values()))
}

/// A tracker config: a tracker file (TOML path) or a dict of its content.
fn tracker_config(obj: &Bound<'_, PyAny>) -> PyResult<TrackerConfig> {
    if !obj.is_instance_of::<pyo3::types::PyDict>() {
        let p: PathBuf = obj
            .extract()
            .map_err(|_| type_error("tracker_config", "expected a dict or a TOML file path"))?;
        return load_config(&p).map_err(err);
    }
    let text = json_text(obj, "tracker_config")?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| type_error("tracker_config", e))?;
    if !v.is_object() {
        return Err(type_error(
            "tracker_config",
            "expected a dict or a TOML file path",
        ));
    }
    let toml_text = toml::to_string(&v).map_err(|e| err_in("tracker config <dict>", e))?;
    config_from_toml(&toml_text, "tracker config <dict>").map_err(err)
}

/// `vservo track --mcap input [--topic topic] --config config --out out`: the CSV written to
/// `out`; returns `(frames, lost)`.
#[pyfunction]
#[pyo3(signature = (input, config, out, topic=None))]
fn track_recording(
    py: Python<'_>,
    input: PathBuf,
    config: &Bound<'_, PyAny>,
    out: PathBuf,
    topic: Option<String>,
) -> PyResult<(usize, usize)> {
    let c = tracker_config(config)?;
    let stats = py
        .detach(|| track_mcap(&input, topic.as_deref(), &c, &out, None, false))
        .map_err(|e| err(e.context("track")))?;
    Ok((stats.frames, stats.lost))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(scenario_dict, m)?)?;
    m.add_function(wrap_pyfunction!(run_pre_align, m)?)?;
    m.add_function(wrap_pyfunction!(pre_align_trial_row, m)?)?;
    m.add_function(wrap_pyfunction!(track_recording, m)?)?;
    Ok(())
}
