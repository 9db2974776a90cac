//! Capture-to-features latency of the live pipeline on Aravis's fake GigE Vision camera at its
//! maximum frame rate (1000 Hz, 512x512 Mono8): frame complete on the host → moving-edge line
//! features, through the capture thread, the newest-frame-wins slot and the processing thread.
//!
//! Baseline in the same process: the same pipeline and tracker on the same pattern generated in
//! memory (no network, no Aravis), as fast as it can go. Criterion measures the mean latency per
//! processed frame (`iter_custom` sums the pipeline's own per-frame latencies); p50 / p99, the
//! drops and the processed rate are printed from every recorded latency.
//!
//! `cargo bench -p vservo-datasets --bench live_latency` (skips the camera part, saying so, when
//! `arv-fake-gv-camera-0.8` is not installed or no private network namespace can be made: the
//! bench runs itself in one so that Aravis's discovery broadcasts stay on loopback).

use criterion::{criterion_group, Criterion};
use image::GrayImage;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use vservo_calib::ImagePoint;
use vservo_datasets::live::aravis::list_aravis;
use vservo_datasets::live::{
    CameraSettings, FrameSourceAdapter, LatencySummary, LiveCamera, LiveFrame, LiveSource,
    Pipeline, PipelineEvent, PipelineOptions,
};
use vservo_datasets::FrameSource;
use vservo_vision::{Frame, FrameImage, MeLineTracker, MeParams, Tracked};

/// The fake camera's pattern: (x + y + k) mod 255, frame k, 512x512.
struct Ramp {
    k: u32,
}

impl FrameSource for Ramp {
    fn next_frame(&mut self) -> vservo_datasets::Result<Option<Frame>> {
        let k = self.k;
        self.k += 1;
        let img = GrayImage::from_fn(512, 512, |x, y| image::Luma([((x + y + k) % 255) as u8]));
        Ok(Some(Frame::new(
            u64::from(k) * 1_000_000,
            "ramp",
            FrameImage::Gray(img),
        )))
    }
}

/// Moving-edge line tracking of one wrap edge of the ramp (see tests/live_aravis.rs).
fn edge_tracker() -> vservo_datasets::live::ProcessFn<bool> {
    let params = MeParams {
        range_px: 95,
        ..MeParams::default()
    };
    let mut tr = MeLineTracker::new(params).expect("params");
    let mut first = true;
    let init = |tr: &mut MeLineTracker, f: &Frame| {
        tr.init_from_points(
            f,
            ImagePoint::new(250.0, 450.0),
            ImagePoint::new(450.0, 250.0),
        )
    };
    // The edge leaves the image at the top-left corner after a few hundred frames: then the
    // tracker starts again on the segment, where another edge of the ramp always is.
    Box::new(move |f: &LiveFrame| {
        let m = if std::mem::take(&mut first) {
            init(&mut tr, &f.frame)
        } else {
            tr.track(&f.frame)
        }
        .map_err(|e| e.to_string())?;
        let m = match m {
            Tracked::Tracked(_) => m,
            Tracked::Lost { .. } => init(&mut tr, &f.frame).map_err(|e| e.to_string())?,
        };
        Ok(matches!(m, Tracked::Tracked(_)))
    })
}

struct Fake(Child);

impl Drop for Fake {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_fake() -> Option<(Fake, String)> {
    let serial = format!("B{}", std::process::id());
    let child = match Command::new("arv-fake-gv-camera-0.8")
        .args(["-i", "127.0.0.1", "-s", &serial])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
    {
        Ok(c) => Fake(c),
        Err(e) => {
            println!("skipped the camera part: arv-fake-gv-camera-0.8: {e}");
            return None;
        }
    };
    let id = format!("Aravis-Fake-{serial}");
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if list_aravis().iter().any(|d| d.id == id) {
            return Some((child, id));
        }
    }
    println!("skipped the camera part: the fake camera did not show up in discovery");
    None
}

/// Sum of the latencies of the next `iters` processed frames; also collects, per frame, the
/// time from the camera's own timestamp to the features (meaningful for the fake camera, whose
/// timestamps are the host's realtime clock when it generates the frame).
fn latency_of(p: &Pipeline<bool>, iters: u64, from_stamp: &mut Vec<u64>) -> Duration {
    let mut total = Duration::ZERO;
    let mut n = 0;
    while n < iters {
        match p.recv_timeout(Duration::from_secs(10)) {
            Some(PipelineEvent::Output(o)) => {
                let m = &o.metrics;
                total += Duration::from_nanos(m.latency_ns);
                from_stamp.push((m.arrival_ns + m.latency_ns).saturating_sub(m.stamp_ns));
                assert!(o.output, "frame {}: the edge was not found", m.frame_id);
                n += 1;
            }
            other => panic!("pipeline ended: {other:?}"),
        }
    }
    total
}

fn report(name: &str, p: Pipeline<bool>, start: Instant) -> LatencySummary {
    let lat = p.latencies_ns();
    let m = p.stop();
    let s = LatencySummary::of(&lat);
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{name}: {} frames processed of {} captured in {:.1} s ({:.0} captured/s), latency p50 {:.3} ms p99 {:.3} ms max {:.3} ms, drops: queue {} camera {} incomplete {}",
        m.processed,
        m.capture.frames,
        secs,
        m.capture.frames as f64 / secs,
        s.p50_ns as f64 / 1e6,
        s.p99_ns as f64 / 1e6,
        s.max_ns as f64 / 1e6,
        m.queue.dropped,
        m.capture.dropped,
        m.capture.incomplete
    );
    s
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("capture_to_features");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));

    let start = Instant::now();
    let baseline = Pipeline::spawn(
        FrameSourceAdapter::new("ramp", Ramp { k: 121 }),
        edge_tracker(),
        None,
        PipelineOptions::default(),
    );
    let mut unused = Vec::new();
    g.bench_function("in_memory_baseline", |b| {
        b.iter_custom(|iters| latency_of(&baseline, iters, &mut unused))
    });
    let base = report("in-memory baseline", baseline, start);

    let isolated = std::env::var_os(NETNS_ENV).is_some_and(|v| v == "1");
    if let Some((_fake, id)) = isolated.then(start_fake).flatten() {
        let settings = CameraSettings {
            frame_rate_hz: Some(1000.0),
            ..Default::default()
        };
        let cam = LiveCamera::open_spec(&format!("aravis:{id}"), &settings).expect("open");
        println!(
            "{}: {:.0} Hz set (the fake camera's maximum)",
            cam.name(),
            cam.frame_rate_hz()
        );
        let start = Instant::now();
        let live = Pipeline::spawn(cam, edge_tracker(), None, PipelineOptions::default());
        let mut from_stamp = Vec::new();
        g.bench_function("fake_gige_1000hz", |b| {
            b.iter_custom(|iters| latency_of(&live, iters, &mut from_stamp))
        });
        let cam = report("fake GigE camera", live, start);
        let st = LatencySummary::of(&from_stamp);
        println!(
            "fake GigE camera, camera timestamp -> features: p50 {:.3} ms p99 {:.3} ms ({} frames)",
            st.p50_ns as f64 / 1e6,
            st.p99_ns as f64 / 1e6,
            st.count
        );
        println!(
            "ratio fake camera / in-memory baseline: p50 {:.2}, p99 {:.2}",
            cam.p50_ns as f64 / base.p50_ns.max(1) as f64,
            cam.p99_ns as f64 / base.p99_ns.max(1) as f64
        );
    }
    g.finish();
}

criterion_group!(benches, bench);

/// Set inside the private network namespace the bench re-runs itself in.
const NETNS_ENV: &str = "VSERVO_LIVE_NETNS";

/// Aravis's discovery broadcasts on every interface: the bench runs itself again in a network
/// namespace with only loopback (`unshare --net`, root), or without the camera part when it
/// cannot.
fn main() {
    if std::env::var_os(NETNS_ENV).is_none() {
        let exe = std::env::current_exe().expect("bench binary path");
        let status = Command::new("unshare")
            .args([
                "--net",
                "--",
                "sh",
                "-c",
                "ip link set lo up && exec \"$0\" \"$@\"",
            ])
            .arg(&exe)
            .args(std::env::args_os().skip(1))
            .env(NETNS_ENV, "1")
            .status();
        match status {
            Ok(s) => std::process::exit(s.code().unwrap_or(1)),
            Err(e) => {
                println!("no private network namespace ({e}): the camera part is skipped");
                std::env::set_var(NETNS_ENV, "unavailable");
            }
        }
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
