//! Live cameras and the real-time pipeline.
//!
//! - [`LiveCamera`]: a [`crate::FrameSource`] (and a [`LiveSource`] with frame ids, arrival
//!   times and counters) with two backends: GenICam cameras through Aravis
//!   ([`aravis::AravisCamera`], feature `aravis`, on by default) and OpenCV's `VideoCapture`
//!   ([`opencv::OpenCvCamera`]: V4L2 / UVC devices, video files, GStreamer pipelines).
//! - A camera is named by a [`CameraSpec`]: `aravis:<id | serial=S | address=A>`,
//!   `opencv:<index | path | gst:pipeline>`.
//! - [`gige_device`] (feature `aravis`): a GigE Vision device in this process (Aravis' fake
//!   camera with the image content of a [`gige_device::FrameFiller`]), the virtual cell's camera.
//! - [`pixel`]: GenICam pixel formats → frame images (Mono8, Mono16, the Bayer 8-bit mosaics,
//!   RGB8, BGR8); anything else is an error naming the camera and the format.
//! - [`LatestSlot`]: the newest-frame-wins hand-over; [`Pipeline`]: capture thread → slot →
//!   processing thread → slot → consumer, with [`PipelineMetrics`] and the failure of the source
//!   as a value ([`PipelineEvent::Failed`]) the control loop sees.
//!
//! ```
//! use vservo_datasets::live::{LatestSlot, Take};
//! let slot = LatestSlot::new();
//! slot.put(1);
//! slot.put(2); // 1 was not taken: dropped
//! assert_eq!(slot.take(), Take::Item(2));
//! assert_eq!(slot.stats().dropped, 1);
//! ```

#[cfg(feature = "aravis")]
pub mod aravis;
#[cfg(feature = "aravis")]
pub mod gige_device;
pub mod metrics;
pub mod opencv;
pub mod pipeline;
pub mod pixel;
pub mod queue;

pub use metrics::{
    frame_metrics_schema, percentile, CaptureCounters, FrameMetrics, LatencySummary,
    PipelineMetrics,
};
pub use pipeline::{
    host_now_ns, FrameSourceAdapter, LiveFrame, LiveSource, Pipeline, PipelineEvent,
    PipelineOptions, ProcessFn, Processed, RecordFn,
};
pub use queue::{Closed, LatestSlot, SlotStats, Take};

use crate::error::{DatasetsError, Result};
use crate::source::FrameSource;
use serde::{Deserialize, Serialize};
use vservo_vision::Frame;

/// A camera found by discovery.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// `aravis` or `opencv`.
    pub backend: String,
    /// What to put after `aravis:` / `opencv:` to open it.
    pub id: String,
    /// Vendor.
    pub vendor: String,
    /// Model.
    pub model: String,
    /// Serial number (empty when unknown).
    pub serial: String,
    /// Network or bus address, or device node.
    pub address: String,
    /// `GigEVision`, `USB3Vision`, `V4L2`.
    pub protocol: String,
}

impl DeviceInfo {
    /// The spec that opens it (`aravis:Aravis-Fake-GV01`).
    pub fn spec(&self) -> String {
        format!("{}:{}", self.backend, self.id)
    }
}

/// Camera settings; `None` leaves the camera's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSettings {
    /// GenICam pixel format (`Mono8`, `BayerRG8`...).
    pub pixel_format: Option<String>,
    /// Exposure time, microseconds.
    pub exposure_us: Option<f64>,
    /// Gain (the camera's unit, usually dB).
    pub gain: Option<f64>,
    /// Acquisition frame rate, Hz.
    pub frame_rate_hz: Option<f64>,
    /// Region of interest x, y, width, height, pixels.
    pub roi: Option<[u32; 4]>,
    /// Buffers in the acquisition pool (each of the camera's payload size).
    pub buffers: usize,
    /// Longest wait for a complete frame before the source reports a failure, ms.
    pub frame_timeout_ms: u64,
}

impl Default for CameraSettings {
    fn default() -> Self {
        Self {
            pixel_format: None,
            exposure_us: None,
            gain: None,
            frame_rate_hz: None,
            roi: None,
            buffers: 8,
            frame_timeout_ms: 2000,
        }
    }
}

impl CameraSettings {
    /// Check the values (finite, positive where they must be).
    pub fn validate(&self) -> Result<()> {
        let bad = |p: String| {
            Err(DatasetsError::Live {
                camera: "settings".into(),
                problem: p,
            })
        };
        for (name, v) in [
            ("exposure_us", self.exposure_us),
            ("gain", self.gain),
            ("frame_rate_hz", self.frame_rate_hz),
        ] {
            if let Some(v) = v {
                if !v.is_finite() || (name != "gain" && v <= 0.0) {
                    return bad(format!("{name} = {v} is not a positive finite number"));
                }
            }
        }
        if let Some([_, _, w, h]) = self.roi {
            if w == 0 || h == 0 || w > i32::MAX as u32 || h > i32::MAX as u32 {
                return bad(format!("roi of {w}x{h} pixels"));
            }
        }
        if self.buffers == 0 {
            return bad("buffers = 0".into());
        }
        if self.frame_timeout_ms == 0 {
            return bad("frame_timeout_ms = 0".into());
        }
        Ok(())
    }
}

/// Which camera to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSpec {
    /// `aravis:<id | serial=S | address=A>` (the selector text after `aravis:`).
    Aravis(String),
    /// `opencv:<index | path | gst:pipeline>`.
    OpenCv(opencv::OpenCvTarget),
}

impl CameraSpec {
    /// Parse `aravis:...` or `opencv:...`.
    pub fn parse(s: &str) -> Result<Self> {
        let err = |p: &str| DatasetsError::Live {
            camera: s.into(),
            problem: p.into(),
        };
        if let Some(rest) = s.strip_prefix("aravis:") {
            if rest.is_empty() {
                return Err(err("empty Aravis id (aravis:<id | serial=S | address=A>)"));
            }
            Ok(Self::Aravis(rest.into()))
        } else if let Some(rest) = s.strip_prefix("opencv:") {
            if rest.is_empty() {
                return Err(err(
                    "empty OpenCV target (opencv:<index | path | gst:pipeline>)",
                ));
            }
            Ok(Self::OpenCv(opencv::OpenCvTarget::parse(rest)))
        } else {
            Err(err(
                "unknown backend (expected aravis:<id | serial=S | address=A> or opencv:<index | path | gst:pipeline>)",
            ))
        }
    }
}

/// Every camera both backends find (Aravis only with the feature `aravis`).
pub fn list_cameras() -> Vec<DeviceInfo> {
    let mut v = Vec::new();
    #[cfg(feature = "aravis")]
    v.extend(aravis::list_aravis());
    v.extend(opencv::list_v4l2());
    v
}

enum Backend {
    #[cfg(feature = "aravis")]
    Aravis(Box<aravis::AravisCamera>),
    OpenCv(Box<opencv::OpenCvCamera>),
}

/// A live camera of either backend.
pub struct LiveCamera {
    backend: Backend,
}

impl LiveCamera {
    /// Open the camera of `spec` with `settings`.
    pub fn open(spec: &CameraSpec, settings: &CameraSettings) -> Result<Self> {
        let backend = match spec {
            #[cfg(feature = "aravis")]
            CameraSpec::Aravis(sel) => Backend::Aravis(Box::new(aravis::AravisCamera::open(
                &aravis::AravisSelector::parse(sel),
                settings,
            )?)),
            #[cfg(not(feature = "aravis"))]
            CameraSpec::Aravis(sel) => {
                return Err(DatasetsError::Live {
                    camera: format!("aravis:{sel}"),
                    problem: "vservo-datasets was built without the `aravis` feature".into(),
                })
            }
            CameraSpec::OpenCv(t) => {
                Backend::OpenCv(Box::new(opencv::OpenCvCamera::open(t, settings)?))
            }
        };
        Ok(Self { backend })
    }

    /// Parse `spec` and open it.
    pub fn open_spec(spec: &str, settings: &CameraSettings) -> Result<Self> {
        Self::open(&CameraSpec::parse(spec)?, settings)
    }

    fn source(&mut self) -> &mut dyn LiveSource {
        match &mut self.backend {
            #[cfg(feature = "aravis")]
            Backend::Aravis(c) => c.as_mut(),
            Backend::OpenCv(c) => c.as_mut(),
        }
    }

    /// The frame rate the camera is set to, Hz (0 when unknown).
    pub fn frame_rate_hz(&self) -> f64 {
        match &self.backend {
            #[cfg(feature = "aravis")]
            Backend::Aravis(c) => c.frame_rate_hz().unwrap_or(0.0),
            Backend::OpenCv(c) => c.frame_rate_hz(),
        }
    }
}

impl LiveSource for LiveCamera {
    fn name(&self) -> &str {
        match &self.backend {
            #[cfg(feature = "aravis")]
            Backend::Aravis(c) => c.name(),
            Backend::OpenCv(c) => c.name(),
        }
    }

    fn next_live(&mut self) -> Result<Option<LiveFrame>> {
        self.source().next_live()
    }

    fn counters(&self) -> CaptureCounters {
        match &self.backend {
            #[cfg(feature = "aravis")]
            Backend::Aravis(c) => c.counters(),
            Backend::OpenCv(c) => c.counters(),
        }
    }
}

impl FrameSource for LiveCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        Ok(self.next_live()?.map(|f| f.frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse() {
        assert_eq!(
            CameraSpec::parse("aravis:Aravis-Fake-GV01").unwrap(),
            CameraSpec::Aravis("Aravis-Fake-GV01".into())
        );
        assert_eq!(
            CameraSpec::parse("opencv:2").unwrap(),
            CameraSpec::OpenCv(opencv::OpenCvTarget::Index(2))
        );
        for bad in ["aravis:", "opencv:", "usb:0", "Aravis-Fake"] {
            let e = CameraSpec::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn settings_are_checked() {
        assert!(CameraSettings::default().validate().is_ok());
        let mut s = CameraSettings {
            frame_rate_hz: Some(f64::NAN),
            ..Default::default()
        };
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("frame_rate_hz"));
        s.frame_rate_hz = None;
        s.roi = Some([0, 0, 0, 10]);
        assert!(s.validate().is_err());
        s.roi = None;
        s.gain = Some(-3.0);
        assert!(s.validate().is_ok(), "negative gains exist");
    }
}
