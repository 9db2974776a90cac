//! `vservo capture --camera SPEC --frames N [--out capture.mcap]`: read N frames from a live
//! camera, check that frame ids and timestamps increase, and record them (raw
//! `sensor_msgs/msg/Image` on `/<camera>/image_raw`, one `vservo.LiveMetrics` JSON message per
//! frame on [`METRICS_TOPIC`], the camera and its settings as a `vservo.capture` metadata
//! record).

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vservo_datasets::live::{
    frame_metrics_schema, host_now_ns, CameraSettings, CaptureCounters, FrameMetrics, LiveCamera,
    LiveFrame, LiveSource,
};
use vservo_datasets::mcap::{FrameCompression, McapWriter, SchemaSpec};

/// Topic of the per-frame live metrics.
pub const METRICS_TOPIC: &str = "/vservo/live/metrics";
/// Name of the metadata record of a capture.
pub const CAPTURE_METADATA: &str = "vservo.capture";

/// A camera id as a topic name component: letters and digits kept, anything else `_`,
/// lower case (`Aravis-Fake-GV01` → `aravis_fake_gv01`).
pub fn topic_name(camera_id: &str) -> String {
    let s: String = camera_id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_matches('_').to_string();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        format!("camera_{s}")
    } else {
        s
    }
}

/// The JSON schema of the metrics topic.
pub fn metrics_schema() -> SchemaSpec {
    SchemaSpec::json("vservo.LiveMetrics", &frame_metrics_schema())
}

/// What a capture did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaptureReport {
    /// The camera's name (id).
    pub camera: String,
    /// Frames read.
    pub frames: usize,
    /// Width and height of the frames, pixels.
    pub size: (u32, u32),
    /// Pixel format of the first frame.
    pub pixel_format: String,
    /// Unwrapped ids of the first and last frame.
    pub first_id: u64,
    /// See `first_id`.
    pub last_id: u64,
    /// Capture stamps of the first and last frame, ns.
    pub first_stamp_ns: u64,
    /// See `first_stamp_ns`.
    pub last_stamp_ns: u64,
    /// Every frame id was larger than the previous one.
    pub ids_increasing: bool,
    /// Every stamp was larger than the previous one.
    pub stamps_increasing: bool,
    /// Frames of another size or pixel format than the first.
    pub inconsistent_frames: usize,
    /// The source's counters at the end.
    pub counters: CaptureCounters,
    /// Wall time of the capture, s.
    pub elapsed_s: f64,
    /// Where the frames were recorded.
    pub out: Option<PathBuf>,
}

impl CaptureReport {
    /// One line for the terminal.
    pub fn line(&self) -> String {
        format!(
            "{}: {} frames {}x{} {} in {:.2} s ({:.1} fps), ids {}..{} {}, stamps {}, dropped {}, incomplete {}, underruns {}",
            self.camera,
            self.frames,
            self.size.0,
            self.size.1,
            self.pixel_format,
            self.elapsed_s,
            self.frames as f64 / self.elapsed_s.max(1e-9),
            self.first_id,
            self.last_id,
            if self.ids_increasing { "increasing" } else { "NOT increasing" },
            if self.stamps_increasing { "increasing" } else { "NOT increasing" },
            self.counters.dropped,
            self.counters.incomplete,
            self.counters.underruns
        )
    }
}

/// Capture `frames` frames from `camera` (a spec, `aravis:<id>` / `opencv:<target>`).
pub fn capture(
    camera: &str,
    settings: &CameraSettings,
    frames: usize,
    out: Option<&Path>,
    progress: bool,
) -> Result<CaptureReport> {
    if frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    let mut cam = LiveCamera::open_spec(camera, settings)?;
    capture_from(&mut cam, settings, frames, out, progress)
}

/// [`capture`] from an open source.
pub fn capture_from(
    cam: &mut dyn LiveSource,
    settings: &CameraSettings,
    frames: usize,
    out: Option<&Path>,
    progress: bool,
) -> Result<CaptureReport> {
    let name = cam.name().to_string();
    let topic = format!("/{}/image_raw", topic_name(&name));
    let mut w = match out {
        Some(p) => {
            let mut w = McapWriter::create(p)?;
            let mut m = BTreeMap::new();
            m.insert("camera".to_string(), name.clone());
            m.insert("settings".to_string(), serde_json::to_string(settings)?);
            m.insert("image_topic".to_string(), topic.clone());
            w.metadata(CAPTURE_METADATA, m)?;
            Some(w)
        }
        None => None,
    };
    let schema = metrics_schema();
    let bar = if progress {
        ProgressBar::new(frames as u64).with_style(
            ProgressStyle::with_template("[{bar:30}] {pos}/{len} frames")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
    } else {
        ProgressBar::hidden()
    };
    let start = Instant::now();
    let mut first: Option<LiveFrame> = None;
    let (mut last_id, mut last_stamp) = (0u64, 0u64);
    let mut report = CaptureReport {
        camera: name.clone(),
        frames: 0,
        size: (0, 0),
        pixel_format: String::new(),
        first_id: 0,
        last_id: 0,
        first_stamp_ns: 0,
        last_stamp_ns: 0,
        ids_increasing: true,
        stamps_increasing: true,
        inconsistent_frames: 0,
        counters: CaptureCounters::default(),
        elapsed_s: 0.0,
        out: out.map(Path::to_path_buf),
    };
    for k in 0..frames {
        let f = cam
            .next_live()
            .with_context(|| format!("capture frame {k}"))?
            .with_context(|| format!("{name}: the stream ended after {k} frames"))?;
        if let Some(f0) = &first {
            report.ids_increasing &= f.frame_id > last_id;
            report.stamps_increasing &= f.frame.stamp_ns > last_stamp;
            if f.frame.image.dimensions() != f0.frame.image.dimensions()
                || f.pixel_format != f0.pixel_format
            {
                report.inconsistent_frames += 1;
            }
        }
        (last_id, last_stamp) = (f.frame_id, f.frame.stamp_ns);
        if let Some(w) = w.as_mut() {
            w.write_frame(&topic, &f.frame, FrameCompression::Raw)?;
            let m = FrameMetrics {
                frame_id: f.frame_id,
                stamp_ns: f.frame.stamp_ns,
                arrival_ns: f.arrival_ns,
                latency_ns: host_now_ns().saturating_sub(f.arrival_ns),
                processed: k as u64 + 1,
                queue_dropped: 0,
                capture: cam.counters(),
            };
            w.write_json(
                METRICS_TOPIC,
                &schema,
                &serde_json::to_value(&m)?,
                f.frame.stamp_ns,
            )?;
        }
        if first.is_none() {
            first = Some(f);
        }
        report.frames += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    report.elapsed_s = start.elapsed().as_secs_f64();
    report.counters = cam.counters();
    if let Some(f0) = &first {
        report.size = f0.frame.image.dimensions();
        report.pixel_format = f0.pixel_format.clone();
        report.first_id = f0.frame_id;
        report.first_stamp_ns = f0.frame.stamp_ns;
    }
    report.last_id = last_id;
    report.last_stamp_ns = last_stamp;
    if let Some(mut w) = w {
        let mut m = BTreeMap::new();
        m.insert("report".to_string(), serde_json::to_string(&report)?);
        w.metadata("vservo.capture.report", m)?;
        w.finish()?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names() {
        assert_eq!(topic_name("Aravis-Fake-GV01"), "aravis_fake_gv01");
        assert_eq!(topic_name("opencv:/tmp/a.avi"), "opencv__tmp_a_avi");
        assert_eq!(topic_name("0"), "camera_0");
        assert_eq!(topic_name("--"), "camera_");
    }
}
