//! Blob detection and tracking on synthetic RGB frames (640x480 and 2592x2048, 8 green discs of
//! ~20 / ~60 px on a grey textured background): (a) the naive full-frame OpenCV pipeline
//! (cvtColor RGB→HSV, inRange, connectedComponentsWithStats, centroids from stats), (b)
//! `detect_blobs` on the full frame, (c) `BlobTracker::track` on the next frame with the blobs
//! moved by 1-2 px. Prints the ratio naive / tracking.

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_calib::ImagePoint;
use vservo_vision::{
    detect_blobs, naive_full_frame_centroids, BlobParams, BlobTracker, Frame, FrameImage,
};

fn render(w: u32, h: u32, centres: &[(f64, f64)], r: f64, seed: u64) -> Frame {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let t =
            12.0 * ((x as f64 * 0.05).sin() * (y as f64 * 0.037).cos()) + rng.gen_range(-4.0..4.0);
        let g = (110.0 + t).clamp(0.0, 255.0) as u8;
        Rgb([g, g, g])
    });
    for &(cu, cv) in centres {
        let (x0, x1) = (
            (cu - r - 2.0).max(0.0) as u32,
            ((cu + r + 2.0) as u32).min(w),
        );
        let (y0, y1) = (
            (cv - r - 2.0).max(0.0) as u32,
            ((cv + r + 2.0) as u32).min(h),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let mut n = 0;
                for i in 0..4 {
                    for j in 0..4 {
                        let u = x as f64 - 0.375 + 0.25 * i as f64 - cu;
                        let v = y as f64 - 0.375 + 0.25 * j as f64 - cv;
                        n += (u * u + v * v <= r * r) as u32;
                    }
                }
                let c = n as f64 / 16.0;
                let p = img.get_pixel_mut(x, y);
                let mix = |bg: u8, fg: f64| (bg as f64 * (1.0 - c) + fg * c).round() as u8;
                *p = Rgb([mix(p.0[0], 40.0), mix(p.0[1], 200.0), mix(p.0[2], 60.0)]);
            }
        }
    }
    Frame::new(seed, "bench", FrameImage::Rgb(img))
}

fn centres(w: u32, h: u32, shift: f64) -> Vec<(f64, f64)> {
    (0..8)
        .map(|k| {
            let (i, j) = (k % 4, k / 4);
            (
                w as f64 * (0.15 + 0.23 * i as f64) + shift,
                h as f64 * (0.3 + 0.4 * j as f64) + 0.6 * shift,
            )
        })
        .collect()
}

fn mean_time_s(mut f: impl FnMut(), iters: u32) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..iters {
        f();
    }
    t.elapsed().as_secs_f64() / iters as f64
}

fn bench_size(c: &mut Criterion, w: u32, h: u32, diameter: f64) {
    let params = BlobParams {
        max_area_px: 20000.0,
        max_bbox_px: 200,
        ..BlobParams::default()
    };
    let first = render(w, h, &centres(w, h, 0.0), diameter / 2.0, 1);
    let next = render(w, h, &centres(w, h, 1.5), diameter / 2.0, 2);
    let seeds: Vec<ImagePoint> = centres(w, h, 0.0)
        .iter()
        .map(|&(u, v)| ImagePoint::new(u, v))
        .collect();
    assert_eq!(
        naive_full_frame_centroids(&first, &params).unwrap().len(),
        8
    );
    assert_eq!(detect_blobs(&first, &params).unwrap().len(), 8);
    let mut tracker = BlobTracker::new(params.clone()).unwrap();
    assert!(tracker
        .init_from_seeds(&first, &seeds)
        .unwrap()
        .iter()
        .all(|t| t.is_tracked()));
    let tracked_state = tracker.clone();
    assert!(tracker.track(&next).unwrap().iter().all(|t| t.is_tracked()));

    let mut g = c.benchmark_group(format!("blobs_{w}x{h}"));
    g.bench_function("naive_full_frame_opencv", |b| {
        b.iter(|| naive_full_frame_centroids(&next, &params).unwrap())
    });
    g.bench_function("detect_blobs_full_frame", |b| {
        b.iter(|| detect_blobs(&next, &params).unwrap())
    });
    g.bench_function("tracker_track", |b| {
        b.iter_batched(
            || tracked_state.clone(),
            |mut t| t.track(&next).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    g.finish();

    // Ratio measured in the same process (not asserted).
    let naive = mean_time_s(
        || drop(naive_full_frame_centroids(&next, &params).unwrap()),
        20,
    );
    let detect = mean_time_s(|| drop(detect_blobs(&next, &params).unwrap()), 20);
    let track = mean_time_s(|| drop(tracked_state.clone().track(&next).unwrap()), 200);
    println!(
        "{w}x{h}: naive {:.3} ms, detect_blobs {:.3} ms, track {:.3} ms, naive/track = {:.1}x",
        naive * 1e3,
        detect * 1e3,
        track * 1e3,
        naive / track
    );
}

fn benches(c: &mut Criterion) {
    bench_size(c, 640, 480, 20.0);
    bench_size(c, 2592, 2048, 60.0);
}

criterion_group!(blob_benches, benches);
criterion_main!(blob_benches);
