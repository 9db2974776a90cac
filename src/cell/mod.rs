//! The virtual cell (`vservo virtual-cell`): a simulated robot cell that serves a real GigE
//! Vision camera and a real robot controller protocol (KUKA RSI or MotoROS) on this host, so a
//! live servo loop can be tested end to end without hardware.
//!
//! It is a *world* in the sense of [`crate::runtime::seam`]: it owns the truth (the URDF robot's
//! joint state, the true camera and hand-eye pose, the target) and a controller outside it sees
//! only what a real cell shows — images over GigE Vision and joint feedback over the robot
//! protocol. Truth leaves only through the truth file ([`truth`]), for evaluation.
//!
//! Threads: the controller's ([`robot`]); the render thread, which at every frame period of the
//! camera (on the Unix-time grid Aravis' device thread also uses) samples the joints, renders
//! ([`view`]) and publishes the newest frame; Aravis' device thread, whose fill takes the newest
//! frame not yet served (waiting for it when rendering is behind, so the frame rate drops rather
//! than a frame being repeated under a new stamp); and the truth writer. A frame's timestamp is
//! the instant its joints were sampled.

pub mod config;
pub mod robot;
pub mod truth;
pub mod view;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use nalgebra::DVector;
use serde::Serialize;
use vservo_datasets::live::gige_device::{FillRequest, FrameFiller, GigeDevice, GigeDeviceConfig};

pub use config::{Cell, Fault, FaultKind};
pub use robot::{CellController, ControllerKind, ControllerTally};
pub use view::{CellImage, CellView, FrameTruth};

/// How to run a cell.
#[derive(Debug, Clone)]
pub struct CellOptions {
    /// Camera serial number (its GigE Vision id is `Aravis-Fake-<serial>`).
    pub serial: String,
    /// Interface address the camera listens on.
    pub interface: String,
    /// The controller.
    pub controller: ControllerKind,
    /// Truth file (JSON lines), if any.
    pub truth_out: Option<PathBuf>,
}

/// A frame rendered and waiting to be served.
struct Rendered {
    seq: u64,
    stamp_ns: u64,
    image: CellImage,
    truth: FrameTruth,
    /// A `cover_target` fault hid the target.
    covered: bool,
}

#[derive(Default)]
struct Slot {
    newest: Option<Arc<Rendered>>,
    served_seq: u64,
}

/// Counters shared by the threads.
#[derive(Default)]
struct Counters {
    rendered: AtomicU64,
    served: AtomicU64,
    /// Frame periods the renderer missed because the previous frame was not done.
    missed_periods: AtomicU64,
    /// Rendered frames replaced by a newer one before a fill took them.
    superseded: AtomicU64,
    /// Fills that found no new frame in time and served the last one again (its own stamp).
    repeated: AtomicU64,
    render_ns_total: AtomicU64,
    /// Host time of the latest fill start, ns (0: none yet).
    last_fill_ns: AtomicU64,
    /// Frame period the device's registers say, ns.
    period_ns: AtomicU64,
    /// Host time of the first fill, ns (0: none yet): the faults' clock starts there.
    first_fill_ns: AtomicU64,
}

struct Shared {
    slot: Mutex<Slot>,
    ready: Condvar,
    counters: Counters,
    quit: AtomicBool,
    faults: Vec<Fault>,
}

impl Shared {
    /// Seconds since the first frame served (`None` before it).
    fn fault_clock_s(&self) -> Option<f64> {
        match self.counters.first_fill_ns.load(Ordering::SeqCst) {
            0 => None,
            t0 => Some(now_ns().saturating_sub(t0) as f64 * 1e-9),
        }
    }

    /// The fault of `kind` in force now, if any.
    fn fault(&self, kind: FaultKind) -> Option<Fault> {
        let t = self.fault_clock_s()?;
        self.faults
            .iter()
            .find(|f| f.kind == kind && f.active(t))
            .copied()
    }
}

/// What the robot did after a fault began (the cell's evaluation of a controller's reaction).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultReport {
    /// The fault.
    pub kind: FaultKind,
    /// Its start, seconds after the first frame served.
    pub at_s: f64,
    /// Its start, host time, ns since the Unix epoch (0: it never began, no frame was served).
    pub onset_ns: u64,
    /// Fastest joint at the start, rad/s (joint positions sampled every [`MOTION_SAMPLE_MS`]).
    pub speed_at_onset_rad_s: f64,
    /// From the start until the robot stood still for good (within the fault and at most 2 s
    /// after its start), ms; `None` if it did not.
    pub at_rest_after_ms: Option<f64>,
}

/// Period of the cell's joint-motion monitor, ms.
pub const MOTION_SAMPLE_MS: u64 = 10;

/// One line of the truth file.
#[derive(Debug, Clone, Serialize)]
pub struct TruthLine {
    /// The frame's timestamp (the GVSP timestamp a client reads), ns since the Unix epoch.
    pub stamp_ns: u64,
    /// GVSP frame id (16 bit, wraps from 65535 to 1).
    pub frame_id: u64,
    /// Rendering sequence number (counts every rendered frame).
    pub render_seq: u64,
    /// A `cover_target` fault hid the target in this frame.
    pub covered: bool,
    /// The timestamp's offset from the instant the frame shows, ns (a `stale_stamps` fault).
    pub stamp_offset_ns: u64,
    /// The truth.
    #[serde(flatten)]
    pub truth: FrameTruth,
}

/// What a cell did; printed as one line on exit.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CellSummary {
    /// Frames served to a client.
    pub frames_served: u64,
    /// Frames rendered.
    pub frames_rendered: u64,
    /// Frame periods lost because rendering was slower than the frame rate.
    pub frames_dropped_by_rendering: u64,
    /// Rendered frames no fill took (rendered while the client did not ask for one in time).
    pub frames_superseded: u64,
    /// Fills that served the previous frame again (with its own stamp) because no new one came.
    pub frames_repeated: u64,
    /// Mean render time, ms.
    pub mean_render_ms: f64,
    /// Controller cycles.
    pub controller_cycles: u64,
    /// Limit or finiteness violations the controller recorded.
    pub violations: Vec<String>,
    /// The injected faults and how the robot reacted.
    pub faults: Vec<FaultReport>,
}

impl std::fmt::Display for CellSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "virtual-cell: {} frames served, {} rendered, {} dropped by rendering (mean render {:.1} ms), {} repeated, {} controller cycles, {} violations",
            self.frames_served,
            self.frames_rendered,
            self.frames_dropped_by_rendering,
            self.mean_render_ms,
            self.frames_repeated,
            self.controller_cycles,
            self.violations.len()
        )?;
        if let Some(v) = self.violations.first() {
            write!(f, " (first: {v})")?;
        }
        Ok(())
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A running virtual cell; see the module doc. Dropping it stops it.
pub struct VirtualCell {
    device: Option<GigeDevice>,
    controller: Option<Arc<CellController>>,
    shared: Arc<Shared>,
    render: Option<JoinHandle<()>>,
    writer: Option<JoinHandle<Result<()>>>,
    /// The joint-motion monitor: `(host ns, fastest joint rad/s)` every [`MOTION_SAMPLE_MS`].
    monitor: Option<JoinHandle<Vec<(u64, f64)>>>,
    device_id: String,
}

/// Samples the joints every [`MOTION_SAMPLE_MS`] while there are faults to judge, and silences
/// the controller while a `controller_stop` fault is in force.
fn monitor_loop(shared: Arc<Shared>, controller: Arc<CellController>) -> Vec<(u64, f64)> {
    let mut log = Vec::new();
    let mut last: Option<(u64, DVector<f64>)> = None;
    let mut silenced = false;
    // At most an hour of samples.
    let cap = (3_600_000 / MOTION_SAMPLE_MS) as usize;
    while !shared.quit.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(MOTION_SAMPLE_MS));
        let silence = shared.fault(FaultKind::ControllerStop).is_some();
        if silence != silenced {
            controller.set_silent(silence);
            silenced = silence;
        }
        let (t, q) = (now_ns(), controller.q());
        if let Some((t0, q0)) = &last {
            let dt = (t - t0) as f64 * 1e-9;
            let speed = if q.len() == q0.len() && dt > 0.0 {
                (&q - q0).amax() / dt
            } else {
                0.0
            };
            if log.len() < cap {
                log.push((t, speed));
            }
        }
        last = Some((t, q));
    }
    log
}

/// How the robot reacted to each fault, from the motion log.
fn fault_reports(faults: &[Fault], first_fill_ns: u64, log: &[(u64, f64)]) -> Vec<FaultReport> {
    // "Still": no joint faster than this (the fakes integrate exactly: a robot at rest has
    // bit-identical joints).
    const STILL_RAD_S: f64 = 1e-9;
    faults
        .iter()
        .map(|f| {
            if first_fill_ns == 0 {
                return FaultReport {
                    kind: f.kind,
                    at_s: f.at_s,
                    onset_ns: 0,
                    speed_at_onset_rad_s: f64::NAN,
                    at_rest_after_ms: None,
                };
            }
            let onset = first_fill_ns + (f.at_s * 1e9) as u64;
            let end = first_fill_ns.saturating_add((f.until_s.min(f.at_s + 2.0) * 1e9) as u64);
            let window: Vec<&(u64, f64)> = log
                .iter()
                .filter(|(t, _)| *t >= onset && *t <= end)
                .collect();
            let speed_at_onset_rad_s = window.first().map_or(f64::NAN, |(_, v)| *v);
            // The first sample after which every sample in the window is still.
            let at_rest_after_ms = match window.iter().rposition(|(_, v)| *v > STILL_RAD_S) {
                None if !window.is_empty() => Some(0.0),
                None => None,
                Some(i) if i + 1 < window.len() => {
                    Some((window[i + 1].0.saturating_sub(onset)) as f64 * 1e-6)
                }
                Some(_) => None,
            };
            FaultReport {
                kind: f.kind,
                at_s: f.at_s,
                onset_ns: onset,
                speed_at_onset_rad_s,
                at_rest_after_ms,
            }
        })
        .collect()
}

struct CellFiller {
    shared: Arc<Shared>,
    last: Option<Arc<Rendered>>,
    truth: Option<mpsc::Sender<TruthLine>>,
    format_warned: bool,
}

impl FrameFiller for CellFiller {
    fn fill(&mut self, req: FillRequest<'_>) -> Option<u64> {
        let c = &self.shared.counters;
        let _ = c
            .first_fill_ns
            .compare_exchange(0, now_ns(), Ordering::SeqCst, Ordering::SeqCst);
        // A stopped camera sends nothing until the fault ends (or the cell stops).
        while self.shared.fault(FaultKind::CameraStop).is_some()
            && !self.shared.quit.load(Ordering::SeqCst)
        {
            std::thread::sleep(Duration::from_millis(10));
        }
        c.last_fill_ns.store(now_ns(), Ordering::SeqCst);
        if req.frame_period_us > 0 {
            c.period_ns
                .store(req.frame_period_us as u64 * 1000, Ordering::SeqCst);
        }
        let period = Duration::from_nanos(c.period_ns.load(Ordering::SeqCst).max(1_000_000));
        // Wait for a frame newer than the last one served: up to 3 periods (and at least 0.3 s,
        // the device thread must get back to its control packets).
        let deadline = Instant::now() + (3 * period).max(Duration::from_millis(300));
        // A camera sends the frame it is reading out, not one a period older: while the frame of
        // the current period boundary is being rendered (for at most one period), an older
        // unserved one is not sent. Without this, a device timer that fires just after a render
        // starts sends every frame one period late.
        let period_ns = period.as_nanos() as u64;
        let boundary_ns = now_ns() / period_ns * period_ns;
        let older_until = Instant::now() + period;
        let mut frame = None;
        {
            let mut s = self.shared.slot.lock().unwrap_or_else(|p| p.into_inner());
            loop {
                if let Some(n) = s.newest.clone() {
                    // (a frame rendered before an idle spell is not served: too old)
                    let fresh = now_ns().saturating_sub(n.stamp_ns)
                        < 4 * period.as_nanos() as u64 + 200_000_000;
                    let current = n.stamp_ns >= boundary_ns || Instant::now() >= older_until;
                    if n.seq > s.served_seq && fresh && current {
                        s.served_seq = n.seq;
                        frame = Some(n);
                        break;
                    }
                }
                let now = Instant::now();
                if now >= deadline || self.shared.quit.load(Ordering::SeqCst) {
                    break;
                }
                // (woken by the next render, or when an older frame may be sent)
                let until = if now < older_until {
                    older_until
                } else {
                    deadline
                };
                s = self
                    .shared
                    .ready
                    .wait_timeout(s, until - now)
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        }
        let repeated = frame.is_none();
        let frame = match frame.or_else(|| self.last.clone()) {
            Some(f) => f,
            None => {
                req.data.fill(0);
                return None;
            }
        };
        let format = req.pixel_format.unwrap_or("?");
        if !frame.image.write_region(
            format,
            req.x_offset,
            req.y_offset,
            req.width,
            req.height,
            req.data,
        ) {
            req.data.fill(0);
            if !self.format_warned {
                eprintln!("virtual-cell: a client set pixel format {format}, which the cell does not render: black frames");
                self.format_warned = true;
            }
        }
        let offset_ns = self
            .shared
            .fault(FaultKind::StaleStamps)
            .map_or(0, |f| (f.age_s * 1e9) as u64);
        let stamp_ns = frame.stamp_ns.saturating_sub(offset_ns);
        if repeated {
            c.repeated.fetch_add(1, Ordering::SeqCst);
        } else {
            c.served.fetch_add(1, Ordering::SeqCst);
            if let Some(tx) = &self.truth {
                let _ = tx.send(TruthLine {
                    stamp_ns,
                    frame_id: req.frame_id,
                    render_seq: frame.seq,
                    covered: frame.covered,
                    stamp_offset_ns: offset_ns,
                    truth: frame.truth.clone(),
                });
            }
        }
        self.last = Some(frame.clone());
        Some(stamp_ns)
    }
}

fn render_loop(shared: Arc<Shared>, view: CellView, controller: Arc<CellController>) {
    let c = &shared.counters;
    let mut seq = 0u64;
    let mut last_report = Instant::now();
    let mut served_at_report = 0u64;
    let fps = view.cell().fps;
    let seed0 = view.cell().scene.seed;
    while !shared.quit.load(Ordering::SeqCst) {
        let period_ns = c.period_ns.load(Ordering::SeqCst).max(1_000_000);
        // Render only while a client takes frames (a fill in the last second).
        let last_fill = c.last_fill_ns.load(Ordering::SeqCst);
        let active = last_fill > 0 && now_ns().saturating_sub(last_fill) < 1_000_000_000;
        let now = now_ns();
        let next = (now / period_ns + 1) * period_ns;
        if !active {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        std::thread::sleep(Duration::from_nanos(next.saturating_sub(now_ns())));
        let stamp_ns = next;
        let q = controller.q();
        let t0 = Instant::now();
        let result = view.render(&q, seed0.wrapping_add(seq));
        c.render_ns_total
            .fetch_add(t0.elapsed().as_nanos() as u64, Ordering::SeqCst);
        let (mut image, truth) = match result {
            Ok(r) => r,
            Err(e) => {
                eprintln!(
                    "virtual-cell: cannot render at joints {:?}: {e}",
                    q.as_slice()
                );
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        let covered = shared.fault(FaultKind::CoverTarget).is_some();
        if covered {
            image.cover(&truth.features_px);
        }
        seq += 1;
        c.rendered.fetch_add(1, Ordering::SeqCst);
        let done = now_ns();
        if done > next + period_ns {
            c.missed_periods
                .fetch_add((done - next) / period_ns, Ordering::SeqCst);
        }
        {
            let mut s = shared.slot.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(old) = &s.newest {
                if old.seq > s.served_seq {
                    c.superseded.fetch_add(1, Ordering::SeqCst);
                }
            }
            s.newest = Some(Arc::new(Rendered {
                seq,
                stamp_ns,
                image,
                truth,
                covered,
            }));
        }
        shared.ready.notify_all();
        // Once a second: say so when the camera serves slower than its frame rate.
        if last_report.elapsed() >= Duration::from_secs(1) {
            let served = c.served.load(Ordering::SeqCst);
            let rate = (served - served_at_report) as f64 / last_report.elapsed().as_secs_f64();
            let want = 1e9 / period_ns as f64;
            if served > served_at_report && rate < 0.9 * want {
                let mean = c.render_ns_total.load(Ordering::SeqCst) as f64
                    / c.rendered.load(Ordering::SeqCst).max(1) as f64
                    * 1e-6;
                eprintln!(
                    "virtual-cell: camera at {rate:.1} fps, below its {want:.1} fps (cell file: {fps}): rendering takes {mean:.1} ms per frame"
                );
            }
            served_at_report = served;
            last_report = Instant::now();
        }
    }
}

impl VirtualCell {
    /// Starts the controller, the renderer and the camera of `cell`.
    pub fn start(cell: Cell, options: &CellOptions) -> Result<Self> {
        let view = CellView::new(cell.clone())?;
        let q0 = DVector::from_vec(cell.start_q.clone());
        // Render once before anything starts: a scene that cannot be rendered is a start error.
        view.render(&q0, 0).with_context(|| {
            format!(
                "cell file {}: cannot render the start pose",
                cell.path.display()
            )
        })?;
        let (w, h) = (cell.camera.camera.width_px, cell.camera.camera.height_px);
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot::default()),
            ready: Condvar::new(),
            counters: Counters::default(),
            quit: AtomicBool::new(false),
            faults: cell.faults.clone(),
        });
        shared
            .counters
            .period_ns
            .store((1e9 / cell.fps).round() as u64, Ordering::SeqCst);
        let controller = Arc::new(CellController::start(
            &options.controller,
            &cell.chain,
            q0,
            &cell.motoros_groups,
        )?);
        if cell
            .faults
            .iter()
            .any(|f| f.kind == FaultKind::ControllerStop)
            && !controller.can_go_silent()
        {
            anyhow::bail!(
                "cell file {}: [[faults]] controller_stop needs the RSI controller (--rsi-target)",
                cell.path.display()
            );
        }
        let (truth_tx, writer) = match &options.truth_out {
            Some(p) => {
                let (tx, rx) = mpsc::channel();
                (Some(tx), Some(truth::spawn_writer(p, rx)?))
            }
            None => (None, None),
        };
        let filler = CellFiller {
            shared: shared.clone(),
            last: None,
            truth: truth_tx,
            format_warned: false,
        };
        let device = GigeDevice::start(
            &GigeDeviceConfig {
                interface: options.interface.clone(),
                serial: options.serial.clone(),
                width: w,
                height: h,
                pixel_format: cell.pixel_format.clone(),
                frame_rate_hz: cell.fps,
            },
            Box::new(filler),
        )?;
        let device_id = device.id().to_string();
        let render = {
            let (shared, controller) = (shared.clone(), controller.clone());
            std::thread::Builder::new()
                .name("cell-render".into())
                .spawn(move || render_loop(shared, view, controller))
                .context("start the render thread")?
        };
        let monitor = if cell.faults.is_empty() {
            None
        } else {
            let (shared, controller) = (shared.clone(), controller.clone());
            Some(
                std::thread::Builder::new()
                    .name("cell-motion".into())
                    .spawn(move || monitor_loop(shared, controller))
                    .context("start the motion monitor thread")?,
            )
        };
        Ok(Self {
            device: Some(device),
            controller: Some(controller),
            shared,
            render: Some(render),
            writer,
            monitor,
            device_id,
        })
    }

    /// The camera's GigE Vision id (`aravis:<id>` opens it).
    pub fn camera_id(&self) -> &str {
        &self.device_id
    }

    /// The robot's actual joints, rad.
    pub fn q(&self) -> Option<DVector<f64>> {
        self.controller.as_ref().map(|c| c.q())
    }

    /// Stops everything; what the cell did. The truth file is complete when this returns.
    pub fn stop(mut self) -> Result<CellSummary> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<CellSummary> {
        self.shared.quit.store(true, Ordering::SeqCst);
        self.shared.ready.notify_all();
        // The device first (its thread calls the filler, which holds the truth sender).
        self.device.take();
        if let Some(t) = self.render.take() {
            let _ = t.join();
        }
        let log = self
            .monitor
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        let tally = match self.controller.take() {
            Some(c) => match Arc::try_unwrap(c) {
                Ok(c) => c.finish(),
                Err(_) => ControllerTally::default(),
            },
            None => ControllerTally::default(),
        };
        let written = match self.writer.take() {
            Some(w) => w
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("truth writer panicked"))),
            None => Ok(()),
        };
        let c = &self.shared.counters;
        let rendered = c.rendered.load(Ordering::SeqCst);
        let summary = CellSummary {
            frames_served: c.served.load(Ordering::SeqCst),
            frames_rendered: rendered,
            frames_dropped_by_rendering: c.missed_periods.load(Ordering::SeqCst),
            frames_superseded: c.superseded.load(Ordering::SeqCst),
            frames_repeated: c.repeated.load(Ordering::SeqCst),
            mean_render_ms: c.render_ns_total.load(Ordering::SeqCst) as f64
                / rendered.max(1) as f64
                * 1e-6,
            controller_cycles: tally.cycles,
            violations: tally.violations,
            faults: fault_reports(
                &self.shared.faults,
                c.first_fill_ns.load(Ordering::SeqCst),
                &log,
            ),
        };
        written?;
        Ok(summary)
    }
}

impl Drop for VirtualCell {
    fn drop(&mut self) {
        if self.device.is_some() || self.render.is_some() {
            let _ = self.shutdown();
        }
    }
}
