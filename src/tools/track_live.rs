//! `vservo track --camera SPEC --config tracker.toml [--frames N] [--out features.csv]
//! [--record run.mcap]`: track live through the real-time pipeline
//! ([`vservo_datasets::live::Pipeline`]): the capture thread keeps only the newest frame, the
//! processing thread runs the [`FrameTracker`] of the tracker file on it, and the latency from
//! the frame's arrival to its features is measured per frame. At the end: latency p50 / p99 and
//! the drops (queue, camera, incomplete).
//!
//! Recording (`--record`): the processed frames (raw) on `/<camera>/image_raw`, the
//! annotations on `/<camera>/annotations`, one `vservo.LiveMetrics` message per processed frame
//! on [`crate::tools::capture::METRICS_TOPIC`], and the final metrics as a `vservo.live` metadata
//! record.

use crate::tools::capture::{metrics_schema, topic_name, METRICS_TOPIC};
use crate::tools::track_mcap::{FrameTracker, TrackedFrame, TrackerConfig};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use vservo_datasets::live::{
    CameraSettings, LiveCamera, LiveSource, Pipeline, PipelineEvent, PipelineMetrics,
    PipelineOptions,
};
use vservo_datasets::mcap::{FrameCompression, McapWriter};

/// Where a live tracking run writes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackLiveOutputs {
    /// CSV of the tracked features (columns of [`FrameTracker::csv_header`]).
    pub csv: Option<PathBuf>,
    /// MCAP recording.
    pub record: Option<PathBuf>,
    /// Live view: the frames, annotations and metrics of the recording, per processed frame.
    pub live: Option<crate::runtime::live::LiveLink>,
}

/// How a live tracking run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackLiveReport {
    /// Frames processed.
    pub processed: u64,
    /// Processed frames in which every feature was tracked.
    pub tracked_frames: u64,
    /// Lost (frame, feature) pairs.
    pub lost: u64,
    /// The pipeline's metrics.
    pub metrics: PipelineMetrics,
    /// Every latency, ns, in processing order.
    pub latencies_ns: Vec<u64>,
    /// `frames` (the asked number was reached), `finished` (end of the source), `interrupted`
    /// or `failed: <reason>`.
    pub status: String,
}

impl TrackLiveReport {
    /// The end-of-run lines: counts, latency p50 / p99 / max, drops.
    pub fn lines(&self) -> String {
        let m = &self.metrics;
        let ms = |ns: u64| ns as f64 / 1e6;
        format!(
            "{}: {} frames processed ({} captured), {} with every feature tracked, {} lost features; status {}\nlatency arrival->features: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} frames)\ndrops: queue {} (newest frame won), camera {} (frame-id gaps), incomplete {}, underruns {}",
            m.source,
            self.processed,
            m.capture.frames,
            self.tracked_frames,
            self.lost,
            self.status,
            ms(m.latency.p50_ns),
            ms(m.latency.p99_ns),
            ms(m.latency.max_ns),
            m.latency.count,
            m.queue.dropped,
            m.capture.dropped,
            m.capture.incomplete,
            m.capture.underruns
        )
    }
}

#[derive(Default)]
struct Sinks {
    csv: Option<BufWriter<File>>,
    mcap: Option<McapWriter>,
    tracked_frames: u64,
    lost: u64,
}

/// Open `camera` and track live; see the module doc.
pub fn track_live(
    camera: &str,
    settings: &CameraSettings,
    config: &TrackerConfig,
    frames: Option<u64>,
    outputs: &TrackLiveOutputs,
    interrupt: Option<Arc<AtomicBool>>,
) -> Result<TrackLiveReport> {
    let cam = LiveCamera::open_spec(camera, settings)?;
    track_live_from(cam, config, frames, outputs, interrupt)
}

/// [`track_live`] on an open source.
pub fn track_live_from<S: LiveSource + 'static>(
    source: S,
    config: &TrackerConfig,
    frames: Option<u64>,
    outputs: &TrackLiveOutputs,
    interrupt: Option<Arc<AtomicBool>>,
) -> Result<TrackLiveReport> {
    let name = source.name().to_string();
    let cam_topic = topic_name(&name);
    let image_topic = format!("/{cam_topic}/image_raw");
    let ann_topic = format!("/{cam_topic}/annotations");
    let mut tracker = FrameTracker::new(config)?;
    let mut sinks = Sinks::default();
    if let Some(p) = &outputs.csv {
        let f =
            File::create(p).with_context(|| format!("output {}: cannot create", p.display()))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{}", tracker.csv_header())?;
        sinks.csv = Some(w);
    }
    if let Some(p) = &outputs.record {
        let mut w = McapWriter::create(p)?;
        let mut m = BTreeMap::new();
        m.insert("camera".to_string(), name.clone());
        m.insert("image_topic".to_string(), image_topic.clone());
        w.metadata("vservo.live.setup", m)?;
        sinks.mcap = Some(w);
    }
    let sinks = Arc::new(Mutex::new(sinks));
    let process = Box::new(move |f: &vservo_datasets::live::LiveFrame| {
        tracker
            .track(&f.frame)
            .map_err(|e| format!("{e:#}").replace('\n', " "))
    });
    let record = {
        let sinks = Arc::clone(&sinks);
        let schema = metrics_schema();
        let live = outputs.live.clone();
        let ann_schema = vservo_datasets::mcap::SchemaSpec::known(
            vservo_datasets::mcap::foxglove::IMAGE_ANNOTATIONS,
        )
        .context("no schema foxglove.ImageAnnotations")?;
        Box::new(
            move |f: &vservo_datasets::live::LiveFrame,
                  p: &vservo_datasets::live::Processed<TrackedFrame>| {
                let mut s = sinks.lock().map_err(|_| "sinks poisoned".to_string())?;
                s.lost += p.output.lost as u64;
                if p.output.lost == 0 {
                    s.tracked_frames += 1;
                }
                if let Some(w) = s.csv.as_mut() {
                    for row in &p.output.rows {
                        writeln!(w, "{row}").map_err(|e| format!("csv: {e}"))?;
                    }
                }
                if let Some(w) = s.mcap.as_mut() {
                    let t = f.frame.stamp_ns;
                    let err = |e: vservo_datasets::DatasetsError| e.to_string();
                    w.write_frame(&image_topic, &f.frame, FrameCompression::Raw)
                        .map_err(err)?;
                    w.write_annotations(&ann_topic, &p.output.annotations, t)
                        .map_err(err)?;
                    let m = serde_json::to_value(&p.metrics).map_err(|e| e.to_string())?;
                    w.write_json(METRICS_TOPIC, &schema, &m, t).map_err(err)?;
                }
                if let Some(l) = &live {
                    let t = f.frame.stamp_ns;
                    let err = |e: anyhow::Error| format!("live view: {e:#}");
                    l.frame(&image_topic, &f.frame, t, false).map_err(err)?;
                    l.message(&ann_topic, &ann_schema, t, || p.output.annotations.encode())
                        .map_err(err)?;
                    let m = serde_json::to_value(&p.metrics).map_err(|e| e.to_string())?;
                    l.message(METRICS_TOPIC, &schema, t, || m.to_string().into_bytes())
                        .map_err(err)?;
                    l.end_step().map_err(err)?;
                }
                Ok(())
            },
        )
    };
    let pipeline = Pipeline::spawn(source, process, Some(record), PipelineOptions::default());
    let status = loop {
        if interrupt.as_ref().is_some_and(|i| i.load(Ordering::SeqCst)) {
            break "interrupted".to_string();
        }
        match pipeline.recv_timeout(Duration::from_millis(200)) {
            None => continue,
            Some(PipelineEvent::Output(p)) => {
                if frames.is_some_and(|n| p.metrics.processed >= n) {
                    break "frames".to_string();
                }
            }
            Some(PipelineEvent::Finished) => break "finished".to_string(),
            Some(PipelineEvent::Failed(why)) => break format!("failed: {why}"),
        }
    };
    let (metrics, latencies_ns) = pipeline.stop_with_latencies();
    let mut s = sinks
        .lock()
        .map_err(|_| anyhow::anyhow!("track: output sinks poisoned"))?;
    if let Some(mut w) = s.csv.take() {
        w.flush()?;
    }
    if let Some(mut w) = s.mcap.take() {
        let mut m = BTreeMap::new();
        m.insert("metrics".to_string(), serde_json::to_string(&metrics)?);
        m.insert("status".to_string(), status.clone());
        w.metadata("vservo.live", m)?;
        w.finish()?;
    }
    Ok(TrackLiveReport {
        processed: metrics.processed,
        tracked_frames: s.tracked_frames,
        lost: s.lost,
        metrics,
        latencies_ns,
        status,
    })
}

/// Shorthand used by the CLI: the report, or an error when the source failed (after printing
/// the statistics).
pub fn report_result(report: &TrackLiveReport) -> Result<()> {
    match report.status.strip_prefix("failed: ") {
        Some(why) => anyhow::bail!("track --camera: {why}"),
        None => Ok(()),
    }
}
