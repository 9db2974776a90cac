//! The real-time pipeline: a capture thread reads a [`LiveSource`] into a newest-frame-wins
//! [`LatestSlot`]; a processing thread takes the newest frame, runs the processing closure
//! (tracking → features), measures the latency from the frame's arrival to its features, runs an
//! optional recording closure, and hands the result to the consumer (the control loop) through a
//! second newest-wins slot.
//!
//! The safety rule: a failing source (camera unplugged, killed, timing out) or a failing stage
//! closes the output slot with [`Closed::Failed`] as soon as the failure is known (the capture
//! thread closes it itself, without waiting for the processing stage); the consumer's next
//! [`Pipeline::recv`] returns [`PipelineEvent::Failed`] at once and for ever (features pending or
//! finished after the failure are discarded), so a control loop that only commands the robot on
//! [`PipelineEvent::Output`] stops its command stream.

use super::metrics::{CaptureCounters, FrameMetrics, LatencySummary, PipelineMetrics};
use super::queue::{Closed, LatestSlot, Take};
use crate::error::Result;
use crate::source::FrameSource;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use vservo_vision::Frame;

/// Host realtime clock, nanoseconds since the Unix epoch (0 if the clock is before it).
pub fn host_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A frame from a live source with what the pipeline needs beyond the pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveFrame {
    /// The frame; its `stamp_ns` is the camera's (hardware) timestamp when it has one.
    pub frame: Frame,
    /// The camera's frame id, unwrapped to increase strictly.
    pub frame_id: u64,
    /// Host realtime clock when the frame was complete on the host, ns (the start of the
    /// latency measurement).
    pub arrival_ns: u64,
    /// The pixel format as delivered (GenICam name, or `BGR8` / `Mono8` for OpenCV).
    pub pixel_format: String,
}

/// A live source: frames with ids and arrival times, and counters.
pub trait LiveSource: Send {
    /// A name for messages and metrics (the camera id).
    fn name(&self) -> &str;
    /// The next frame (waiting for it); `Ok(None)` at the end of a file; an error when the
    /// camera fails (timeout, disconnection).
    fn next_live(&mut self) -> Result<Option<LiveFrame>>;
    /// Counters since the source was opened.
    fn counters(&self) -> CaptureCounters;
}

/// Any [`FrameSource`] as a live source: ids count from 0, arrival is when the frame was read.
pub struct FrameSourceAdapter<S> {
    name: String,
    inner: S,
    next_id: u64,
}

impl<S: FrameSource + Send> FrameSourceAdapter<S> {
    /// Wrap `inner` under `name`.
    pub fn new(name: impl Into<String>, inner: S) -> Self {
        Self {
            name: name.into(),
            inner,
            next_id: 0,
        }
    }
}

impl<S: FrameSource + Send> LiveSource for FrameSourceAdapter<S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_live(&mut self) -> Result<Option<LiveFrame>> {
        let Some(frame) = self.inner.next_frame()? else {
            return Ok(None);
        };
        let pixel_format = match frame.image {
            vservo_vision::FrameImage::Gray(_) => "Mono8",
            vservo_vision::FrameImage::Rgb(_) => "RGB8",
        };
        let id = self.next_id;
        self.next_id += 1;
        Ok(Some(LiveFrame {
            frame,
            frame_id: id,
            arrival_ns: host_now_ns(),
            pixel_format: pixel_format.into(),
        }))
    }

    fn counters(&self) -> CaptureCounters {
        CaptureCounters {
            frames: self.next_id,
            ..Default::default()
        }
    }
}

/// One processed frame as the consumer gets it.
#[derive(Debug, Clone, PartialEq)]
pub struct Processed<P> {
    /// The frame's metrics line (id, stamps, latency, counters so far).
    pub metrics: FrameMetrics,
    /// What the processing closure returned (the features).
    pub output: P,
}

/// What the consumer sees.
#[derive(Debug, Clone, PartialEq)]
pub enum PipelineEvent<P> {
    /// The newest processed frame.
    Output(Processed<P>),
    /// The source ended normally (end of a file) or the pipeline was stopped.
    Finished,
    /// The source or a stage failed: stop commanding the robot. The one-line reason.
    Failed(String),
}

/// Tuning of a pipeline.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PipelineOptions {
    /// Keep every latency (for percentiles); at most this many (the first ones).
    pub max_latency_samples: usize,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        Self {
            max_latency_samples: 1_000_000,
        }
    }
}

#[derive(Default)]
struct Acc {
    capture: CaptureCounters,
    processed: u64,
    latencies: Vec<u64>,
    failure: Option<String>,
}

/// The processing closure: features of a frame, or a one-line error that stops the pipeline.
pub type ProcessFn<P> = Box<dyn FnMut(&LiveFrame) -> std::result::Result<P, String> + Send>;
/// The recording closure, run after the latency is measured (writing frames and metrics to an
/// MCAP does not count as latency); an error stops the pipeline.
pub type RecordFn<P> =
    Box<dyn FnMut(&LiveFrame, &Processed<P>) -> std::result::Result<(), String> + Send>;

/// A running pipeline (see the module doc). Dropping it stops it.
pub struct Pipeline<P> {
    source_name: String,
    input: LatestSlot<LiveFrame>,
    output: LatestSlot<Processed<P>>,
    stop: Arc<AtomicBool>,
    acc: Arc<Mutex<Acc>>,
    threads: Vec<JoinHandle<()>>,
}

fn lock(acc: &Mutex<Acc>) -> std::sync::MutexGuard<'_, Acc> {
    acc.lock().unwrap_or_else(|p| p.into_inner())
}

impl<P: Send + 'static> Pipeline<P> {
    /// Start the capture and processing threads.
    pub fn spawn<S: LiveSource + 'static>(
        mut source: S,
        mut process: ProcessFn<P>,
        mut record: Option<RecordFn<P>>,
        opts: PipelineOptions,
    ) -> Self {
        let source_name = source.name().to_string();
        let input = LatestSlot::<LiveFrame>::new();
        let output = LatestSlot::<Processed<P>>::new();
        let stop = Arc::new(AtomicBool::new(false));
        let acc = Arc::new(Mutex::new(Acc::default()));
        let capture = {
            let (input, output, stop, acc) = (
                input.clone(),
                output.clone(),
                Arc::clone(&stop),
                Arc::clone(&acc),
            );
            std::thread::Builder::new()
                .name("vservo-capture".into())
                .spawn(move || {
                    let end = loop {
                        if stop.load(Ordering::Acquire) {
                            break Closed::Finished;
                        }
                        let r = source.next_live();
                        lock(&acc).capture = source.counters();
                        match r {
                            Ok(Some(f)) => {
                                if !input.put(f) {
                                    break Closed::Finished;
                                }
                            }
                            Ok(None) => break Closed::Finished,
                            Err(e) => break Closed::Failed(e.to_string().replace('\n', " ")),
                        }
                    };
                    if let Closed::Failed(why) = &end {
                        lock(&acc).failure.get_or_insert_with(|| why.clone());
                        // The consumer learns of the failure now, even while the processing
                        // stage is still busy with an older frame (whose result is refused).
                        output.close(Closed::Failed(why.clone()));
                    }
                    input.close(end);
                })
        };
        let processing = {
            let (input, output, stop, acc) = (
                input.clone(),
                output.clone(),
                Arc::clone(&stop),
                Arc::clone(&acc),
            );
            let max_samples = opts.max_latency_samples;
            std::thread::Builder::new()
                .name("vservo-processing".into())
                .spawn(move || {
                    let fail = |why: String| {
                        lock(&acc).failure.get_or_insert_with(|| why.clone());
                        stop.store(true, Ordering::Release);
                        input.close(Closed::Failed(why.clone()));
                        output.close(Closed::Failed(why));
                    };
                    loop {
                        match input.take() {
                            Take::Item(f) => {
                                let r = process(&f);
                                let done = host_now_ns();
                                let p = match r {
                                    Ok(p) => p,
                                    Err(e) => {
                                        fail(format!("processing frame {}: {e}", f.frame_id));
                                        break;
                                    }
                                };
                                let latency_ns = done.saturating_sub(f.arrival_ns);
                                let (processed, capture) = {
                                    let mut a = lock(&acc);
                                    a.processed += 1;
                                    if a.latencies.len() < max_samples {
                                        a.latencies.push(latency_ns);
                                    }
                                    (a.processed, a.capture)
                                };
                                let item = Processed {
                                    metrics: FrameMetrics {
                                        frame_id: f.frame_id,
                                        stamp_ns: f.frame.stamp_ns,
                                        arrival_ns: f.arrival_ns,
                                        latency_ns,
                                        processed,
                                        queue_dropped: input.stats().dropped,
                                        capture,
                                    },
                                    output: p,
                                };
                                if let Some(rec) = record.as_mut() {
                                    if let Err(e) = rec(&f, &item) {
                                        fail(format!("recording frame {}: {e}", f.frame_id));
                                        break;
                                    }
                                }
                                output.put(item);
                            }
                            Take::Finished => {
                                output.close(Closed::Finished);
                                break;
                            }
                            Take::Failed(why) => {
                                output.close(Closed::Failed(why));
                                break;
                            }
                        }
                    }
                    // Dropping `record` here flushes what it owns before the thread ends.
                    drop(record);
                })
        };
        let mut threads = Vec::new();
        let mut spawn_error = None;
        for t in [capture, processing] {
            match t {
                Ok(h) => threads.push(h),
                Err(e) => spawn_error = Some(format!("cannot start a pipeline thread: {e}")),
            }
        }
        let p = Self {
            source_name,
            input,
            output,
            stop,
            acc,
            threads,
        };
        if let Some(why) = spawn_error {
            lock(&p.acc).failure = Some(why.clone());
            p.input.close(Closed::Failed(why.clone()));
            p.output.close(Closed::Failed(why));
        }
        p
    }

    /// The newest processed frame, waiting for it; or how the pipeline ended.
    pub fn recv(&self) -> PipelineEvent<P> {
        match self.output.take() {
            Take::Item(p) => PipelineEvent::Output(p),
            Take::Finished => PipelineEvent::Finished,
            Take::Failed(why) => PipelineEvent::Failed(why),
        }
    }

    /// Like [`Self::recv`] with a timeout (`None`: nothing within it).
    pub fn recv_timeout(&self, timeout: Duration) -> Option<PipelineEvent<P>> {
        self.output.take_timeout(timeout).map(|t| match t {
            Take::Item(p) => PipelineEvent::Output(p),
            Take::Finished => PipelineEvent::Finished,
            Take::Failed(why) => PipelineEvent::Failed(why),
        })
    }

    /// The metrics so far.
    pub fn metrics(&self) -> PipelineMetrics {
        let a = lock(&self.acc);
        PipelineMetrics {
            source: self.source_name.clone(),
            capture: a.capture,
            queue: self.input.stats(),
            output: self.output.stats(),
            processed: a.processed,
            latency: LatencySummary::of(&a.latencies),
            failure: a.failure.clone(),
        }
    }

    /// Every latency recorded so far (arrival → features), ns, in processing order.
    pub fn latencies_ns(&self) -> Vec<u64> {
        lock(&self.acc).latencies.clone()
    }

    /// Stop both threads (the capture thread ends after its current read, at most the
    /// source's frame timeout) and return the final metrics.
    pub fn stop(mut self) -> PipelineMetrics {
        self.shutdown();
        self.metrics()
    }

    /// [`Pipeline::stop`], also returning every latency ([`Pipeline::latencies_ns`]) taken after
    /// the threads ended, so that the two agree (a frame processed between a
    /// `latencies_ns()` call and `stop()` would be in the metrics only).
    pub fn stop_with_latencies(mut self) -> (PipelineMetrics, Vec<u64>) {
        self.shutdown();
        (self.metrics(), self.latencies_ns())
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Release);
        // The processing thread must not wait for frames that will not come.
        self.input.close(Closed::Finished);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl<P> Drop for Pipeline<P> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        self.input.close(Closed::Finished);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
