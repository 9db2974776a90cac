//! Object-feature extraction per frame for two objects (an orange and a blue band with magenta
//! tip marks on a grey textured background) at 640x480 and 2592x2048, four ways in the same
//! process:
//! - `measure_object` on the full frame;
//! - `measure_object` with a region of interest around each object;
//! - `ObjectTracker` in tracking mode, on a sequence of 8 frames in which both bands move by
//!   (0.6, 0.35) px and turn by 0.05° per frame, played forwards and backwards (every frame
//!   tracked: a re-initialisation panics the bench);
//! - the naive full-frame OpenCV pipeline (`naive_full_frame_object`: inRange + connected
//!   components + Canny + HoughLines, per object).
//!
//! Prints the times and the ratios full / tracking, ROI / tracking and naive / tracking.
//!
//! Profile of the tracking mode (callgrind on `examples/object_track_profile.rs 640 480 100`,
//! 2026-12-25): ~2.7 M instructions per object and frame, ~60% in the edge profiles (the
//! sub-pixel pass and the wide first pass, the chroma of each 2x2 block computed once) and ~38% in
//! the tip mark's blob measurement (OpenCV segmentation of a small window and the soft centroid
//! with its background fit, `centroid::measure`, unchanged from the full measurement). The first
//! version spent 13 M per object, most of it in a per-pixel chroma read with libm `floor`.

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use vservo_calib::Camera;
use vservo_vision::{
    measure_object, naive_full_frame_object, Frame, ObjectParams, ObjectTrackMode, ObjectTracker,
    ObjectTrackerParams,
};

#[path = "common/objects_scene.rs"]
mod objects_scene;
use objects_scene::{scene, scene_moved};

fn bench(c: &mut Criterion) {
    let params = [ObjectParams::plug(), ObjectParams::socket()];
    for (w, h) in [(640u32, 480u32), (2592, 2048)] {
        let (frame, rois) = scene(w, h);
        let camera = Camera::from_hfov(60.0, w, h).expect("camera");
        let run = |roi: bool| {
            for (k, p) in params.iter().enumerate() {
                let m =
                    measure_object(&frame, &camera, p, roi.then_some(rois[k])).expect("measure");
                assert!(m.tracked().is_some_and(|m| m.partial.is_none()), "{m:?}");
            }
        };
        run(false);
        run(true);
        let mut g = c.benchmark_group(format!("objects_{w}x{h}"));
        g.sample_size(if w > 1000 { 20 } else { 50 });
        g.bench_function("two_objects_full_frame", |b| b.iter(|| run(false)));
        g.bench_function("two_objects_roi", |b| b.iter(|| run(true)));
        // Medians of 11 batches (the other core may be busy).
        let median_ms = |f: &mut dyn FnMut(), per_batch: usize| {
            let mut v: Vec<f64> = (0..11)
                .map(|_| {
                    let t0 = Instant::now();
                    for _ in 0..per_batch {
                        f();
                    }
                    t0.elapsed().as_secs_f64() * 1e3 / per_batch as f64
                })
                .collect();
            v.sort_by(f64::total_cmp);
            v[5]
        };
        let full = median_ms(&mut || run(false), 3);
        let roi = median_ms(&mut || run(true), 3);

        // Tracking mode on the moving sequence, forwards and backwards.
        let seq: Vec<Frame> = (0..8).map(|k| scene_moved(w, h, k).0).collect();
        let order: Vec<usize> = (0..8).chain((1..7).rev()).collect();
        let mut trackers: Vec<ObjectTracker> = params
            .iter()
            .map(|p| ObjectTracker::new(p.clone(), ObjectTrackerParams::default()).unwrap())
            .collect();
        for t in trackers.iter_mut() {
            let r = t.track(&seq[0], &camera).expect("track");
            assert!(r.measurement.tracked().is_some_and(|m| m.partial.is_none()));
        }
        let mut step = 0usize;
        let mut track_next = || {
            step += 1;
            let f = &seq[order[step % order.len()]];
            for t in trackers.iter_mut() {
                let r = t.track(f, &camera).expect("track");
                assert_eq!(r.mode, ObjectTrackMode::Tracked, "{r:?}");
            }
        };
        g.bench_function("two_objects_tracking", |b| b.iter(&mut track_next));
        let naive = || {
            for p in &params {
                let o = naive_full_frame_object(&frame, p).expect("naive");
                assert!(o.is_some_and(|o| o.lines.len() >= 2));
            }
        };
        g.bench_function("two_objects_naive_opencv", |b| b.iter(naive));
        g.finish();
        let tracking = median_ms(&mut track_next, 20);
        let naive_ms = median_ms(&mut || naive(), 3);
        println!(
            "objects {w}x{h} (medians): two objects full frame {full:.2} ms, with ROI {roi:.2} ms, tracking {tracking:.3} ms, naive OpenCV {naive_ms:.2} ms; ratios full/ROI {:.1}, full/tracking {:.1}, ROI/tracking {:.1}, naive/tracking {:.1}",
            full / roi,
            full / tracking,
            roi / tracking,
            naive_ms / tracking
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
