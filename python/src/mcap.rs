//! MCAP recordings: `vservo.mcap.open(path)` (frames of an image topic, camera calibrations) and
//! `vservo.mcap.Writer` (frames, JSON messages), over datasets' reader and writer.

use crate::arrays::image_to_py;
use crate::vision::Camera;
use crate::{err, err_in, json_text, value_error};
use pyo3::exceptions::PyStopIteration;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Mutex;
use vservo_datasets::mcap::{
    decode_calibration, FrameCompression, McapFile, McapFrames, McapWriter, SchemaSpec,
};
use vservo_datasets::FrameSource;
use vservo_vision::Frame;

type FrameMsg = Result<Option<(Frame, String)>, String>;

/// The frames of one image topic of a recording, in file order: iterating yields
/// `(image, stamp_ns, topic)`. The file is read by a thread of its own, two frames ahead.
#[pyclass(module = "vservo.mcap", name = "Frames")]
pub struct Frames {
    rx: Mutex<Receiver<FrameMsg>>,
    topic: String,
    done: bool,
}

#[pymethods]
impl Frames {
    /// The image topic read.
    #[getter]
    fn topic(&self) -> &str {
        &self.topic
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        if self.done {
            return Err(PyStopIteration::new_err(()));
        }
        let rx = &self.rx;
        let msg = py.detach(|| {
            rx.lock()
                .map_err(|_| "reader poisoned".to_string())
                .and_then(|r| r.recv().unwrap_or(Ok(None)))
        });
        match msg {
            Ok(Some((frame, topic))) => {
                let img = image_to_py(py, &frame.image)?;
                Ok((img, frame.stamp_ns, topic).into_pyobject(py)?.into_any())
            }
            Ok(None) => {
                self.done = true;
                Err(PyStopIteration::new_err(()))
            }
            Err(e) => {
                self.done = true;
                Err(crate::Error::new_err(e))
            }
        }
    }
}

/// An MCAP recording opened for reading.
#[pyclass(module = "vservo.mcap", name = "Recording")]
pub struct Recording {
    path: PathBuf,
}

#[pymethods]
impl Recording {
    /// The file.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The topics: a list of dicts `topic`, `schema`, `message_count`.
    fn topics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let file = McapFile::open(&self.path).map_err(err)?;
        let info = file.info().map_err(err)?;
        let mut out = Vec::new();
        for t in &info.topics {
            let d = PyDict::new(py);
            d.set_item("topic", &t.topic)?;
            d.set_item("schema", &t.schema_name)?;
            d.set_item("message_count", t.message_count)?;
            out.push(d);
        }
        PyList::new(py, out)
    }

    /// The frames of `topic` (default: the recording's only image topic).
    #[pyo3(signature = (topic=None))]
    fn frames(&self, topic: Option<String>) -> PyResult<Frames> {
        // Open here so that a bad file or topic fails at once, not at the first frame.
        let file = McapFile::open(&self.path).map_err(err)?;
        let topic = McapFrames::new(&file, topic.as_deref())
            .map_err(err)?
            .topic()
            .to_string();
        let (tx, rx) = sync_channel::<FrameMsg>(2);
        let t = topic.clone();
        std::thread::spawn(move || {
            let mut frames = match McapFrames::new(&file, Some(&t)) {
                Ok(f) => f,
                Err(e) => {
                    let _ = tx.send(Err(format!("{e:#}")));
                    return;
                }
            };
            loop {
                let m = match frames.next_frame() {
                    Ok(Some(f)) => Ok(Some((f, t.clone()))),
                    Ok(None) => Ok(None),
                    Err(e) => Err(format!("{:#}", anyhow::Error::from(e)).replace('\n', " ")),
                };
                let end = !matches!(m, Ok(Some(_)));
                // The consumer gone (iterator dropped) ends the thread.
                if tx.send(m).is_err() || end {
                    return;
                }
            }
        });
        Ok(Frames {
            rx: Mutex::new(rx),
            topic,
            done: false,
        })
    }

    fn __iter__(&self) -> PyResult<Frames> {
        self.frames(None)
    }

    /// The first camera calibration (`sensor_msgs/msg/CameraInfo` or
    /// `foxglove.CameraCalibration`) of `topic` (default: any topic) as a dict `topic`,
    /// `stamp_ns`, `frame_id`, `width`, `height`, `distortion_model`, `d`, `k` (row major), and
    /// `camera` (a `vservo.Camera`, None when K is not a pinhole matrix); None when there is none.
    #[pyo3(signature = (topic=None))]
    fn camera_info<'py>(
        &self,
        py: Python<'py>,
        topic: Option<&str>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let file = McapFile::open(&self.path).map_err(err)?;
        for m in file.messages() {
            let m = m.map_err(err)?;
            if topic.is_some_and(|t| t != m.channel.topic) {
                continue;
            }
            let Some(c) = decode_calibration(&m.channel, &m.data)
                .map_err(|p| err_in(&format!("{} {}", self.path.display(), m.channel.topic), p))?
            else {
                continue;
            };
            let d = PyDict::new(py);
            d.set_item("topic", &m.channel.topic)?;
            d.set_item("stamp_ns", c.stamp_ns)?;
            d.set_item("frame_id", &c.frame_id)?;
            d.set_item("width", c.width)?;
            d.set_item("height", c.height)?;
            d.set_item("distortion_model", &c.distortion_model)?;
            d.set_item("d", c.d.clone())?;
            d.set_item("k", c.k.to_vec())?;
            let mut dist = [0.0; 5];
            for (o, v) in dist.iter_mut().zip(&c.d) {
                *o = *v;
            }
            let cam = vservo_calib::Camera::new(c.k[0], c.k[4], c.k[2], c.k[5], c.width, c.height)
                .ok()
                .map(|cam| {
                    cam.with_distortion(vservo_calib::Distortion {
                        k1: dist[0],
                        k2: dist[1],
                        p1: dist[2],
                        p2: dist[3],
                        k3: dist[4],
                    })
                });
            match cam {
                Some(inner) => d.set_item("camera", Camera { inner })?,
                None => d.set_item("camera", py.None())?,
            }
            return Ok(Some(d));
        }
        Ok(None)
    }
}

/// Open an MCAP recording for reading (fails at once on a file that is not MCAP).
#[pyfunction]
fn mcap_open(path: PathBuf) -> PyResult<Recording> {
    McapFile::open(&path).map_err(err)?;
    Ok(Recording { path })
}

/// An MCAP file being written (zstd chunks): frames as `sensor_msgs/msg/Image` or
/// `CompressedImage`, JSON messages with a JSON schema. Use as a context manager, or call
/// `close()`: the summary is written then.
#[pyclass(module = "vservo.mcap", name = "Writer")]
pub struct Writer {
    inner: Mutex<Option<McapWriter>>,
}

impl Writer {
    fn with<R>(&self, f: impl FnOnce(&mut McapWriter) -> PyResult<R>) -> PyResult<R> {
        let mut g = self
            .inner
            .lock()
            .map_err(|_| err_in("mcap writer", "poisoned by an earlier panic"))?;
        match g.as_mut() {
            Some(w) => f(w),
            None => Err(err_in("mcap writer", "already closed")),
        }
    }
}

#[pymethods]
impl Writer {
    /// `Writer(path)`: create (or overwrite) the file.
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        Ok(Writer {
            inner: Mutex::new(Some(McapWriter::create(&path).map_err(err)?)),
        })
    }

    /// A frame (uint8 `H x W` or `H x W x 3`) on `topic`, header stamp and log time `stamp_ns`;
    /// `compression` `"raw"` (bit-exact, default), `"png"` (lossless) or `"jpeg"` (lossy).
    #[pyo3(signature = (topic, image, stamp_ns, frame_id="camera", compression="raw"))]
    fn write_frame(
        &self,
        topic: &str,
        image: &Bound<'_, PyAny>,
        stamp_ns: u64,
        frame_id: &str,
        compression: &str,
    ) -> PyResult<()> {
        let c = match compression {
            "raw" => FrameCompression::Raw,
            "png" => FrameCompression::Png,
            "jpeg" => FrameCompression::Jpeg,
            other => {
                return Err(value_error(
                    "compression",
                    format!("`{other}`: expected \"raw\", \"png\" or \"jpeg\""),
                ))
            }
        };
        let frame = Frame::new(
            stamp_ns,
            frame_id,
            crate::arrays::frame_image(image, "image")?,
        );
        self.with(|w| w.write_frame(topic, &frame, c).map_err(err))
    }

    /// A JSON message (any JSON-like value) on `topic` with schema `schema_name` (its JSON
    /// schema `json_schema`, default `{}`), log time `log_time_ns`.
    #[pyo3(signature = (topic, value, log_time_ns, schema_name="json", json_schema=None))]
    fn write_json(
        &self,
        topic: &str,
        value: &Bound<'_, PyAny>,
        log_time_ns: u64,
        schema_name: &str,
        json_schema: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let v: serde_json::Value = serde_json::from_str(&json_text(value, "value")?)
            .map_err(|e| value_error("value", e))?;
        let schema: serde_json::Value = match json_schema {
            Some(s) => serde_json::from_str(&json_text(s, "json_schema")?)
                .map_err(|e| value_error("json_schema", e))?,
            None => serde_json::json!({}),
        };
        let spec = SchemaSpec::json(schema_name, &schema);
        self.with(|w| w.write_json(topic, &spec, &v, log_time_ns).map_err(err))
    }

    /// Write the summary and the footer; the writer cannot be used afterwards.
    fn close(&self) -> PyResult<()> {
        let w = self
            .inner
            .lock()
            .map_err(|_| err_in("mcap writer", "poisoned by an earlier panic"))?
            .take();
        match w {
            Some(w) => w.finish().map_err(err),
            None => Ok(()),
        }
    }

    fn __enter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&self, _args: &Bound<'_, pyo3::types::PyTuple>) -> PyResult<bool> {
        self.close()?;
        Ok(false)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Recording>()?;
    m.add_class::<Frames>()?;
    m.add_class::<Writer>()?;
    m.add_function(wrap_pyfunction!(mcap_open, m)?)?;
    Ok(())
}
