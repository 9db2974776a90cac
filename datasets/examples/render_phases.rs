//! Timing harness of the pre-align VGA frame (`benches/pre_align_scene.json`), without criterion:
//! median ms per frame of the fast path on 1 and 2 threads and of the reference, after checking
//! that they agree. Cheap to build in the dev profile (no release build of the dependencies):
//! `cargo run -p vservo-datasets --example render_phases [frames]` (default 30).

use std::hint::black_box;
use std::time::Instant;
use vservo_calib::Camera;
use vservo_datasets::{render_reference, render_with_threads};

#[path = "../benches/common/pre_align_fixture.rs"]
mod fixture;

/// CPU time of the calling thread, ns (Linux: `/proc/thread-self/schedstat`; 0 elsewhere):
/// on a shared machine it leaves out the time the thread waited for a core.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// Median, min and max wall ms per frame, and the mean CPU ms of the calling thread (the
/// kernel's count moves in scheduler ticks, so only the mean over the frames means something).
fn median_ms(frames: usize, mut g: impl FnMut()) -> (f64, f64, f64, f64) {
    let (mut t, cpu): (Vec<f64>, Vec<f64>) = (0..frames)
        .map(|_| {
            let (t0, c0) = (Instant::now(), thread_cpu_ns());
            g();
            let c = (thread_cpu_ns() - c0) as f64 * 1e-6;
            (t0.elapsed().as_secs_f64() * 1e3, c)
        })
        .unzip();
    t.sort_by(f64::total_cmp);
    let mean_cpu = cpu.iter().sum::<f64>() / frames as f64;
    (t[0], t[t.len() / 2], t[t.len() - 1], mean_cpu)
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .map_or(30, |s| s.parse().expect("frame count"));
    let which = std::env::args().nth(2).unwrap_or_else(|| "all".into());
    let f = fixture::pre_align_fixture();
    let cam = Camera::from_hfov(f.camera.hfov_deg, f.camera.width_px, f.camera.height_px)
        .unwrap()
        .with_distortion(f.camera.distortion);
    let fast = |threads: usize| {
        render_with_threads(
            &f.scene,
            &f.poses,
            &cam,
            &f.cam_from_world,
            &f.render,
            threads,
        )
        .unwrap()
    };
    let reference =
        || render_reference(&f.scene, &f.poses, &cam, &f.cam_from_world, &f.render).unwrap();
    let want = reference();
    assert!(fast(1) == want && fast(2) == want, "fast path = reference");
    let report = |name: &str, (lo, med, hi, cpu): (f64, f64, f64, f64)| {
        println!(
            "{name:<16} median {med:7.2} ms  (min {lo:.2}, max {hi:.2}, {frames} frames; \
             CPU of the calling thread: mean {cpu:.2} ms)"
        );
    };
    if which == "all" || which == "1" {
        report(
            "fast, 1 thread",
            median_ms(frames, || drop(black_box(fast(1)))),
        );
    }
    if which == "all" || which == "2" {
        report(
            "fast, 2 threads",
            median_ms(frames, || drop(black_box(fast(2)))),
        );
    }
    if which == "all" || which == "ref" {
        report(
            "reference",
            median_ms(frames, || drop(black_box(reference()))),
        );
    }
}
