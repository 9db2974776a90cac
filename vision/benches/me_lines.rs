//! Moving-edge line tracking against the naive full-frame OpenCV pipeline (Canny + HoughLines
//! at 1 px / 1°), in the same run:
//! (a) ViSP's real `line/` sequence (365x256, visp-images-data): per-frame `MeLineTracker::track`
//!     with the parameters of the `line/` test (sample step 5 px, range 15 px);
//! (b) the rendered rod of section V (2592x2048, noise sigma 2): `RodTracker::track` of the two
//!     edges and the end face per frame.
//! Prints the ratio naive / tracking for both.

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use image::GrayImage;
use vservo_calib::ImagePoint;
use vservo_datasets::{
    render, rod_cam_from_world, rod_camera, rod_scene, rod_sequence_pose, FramePoses,
    RenderOptions, ROD_FRAME,
};
use vservo_vision::{
    naive_full_frame_lines, Frame, FrameImage, MeLineTracker, MeParams, RodParams, RodTracker,
};

const LINE_DIR: &str = "/usr/share/visp-images-data/ViSP-images/line";

fn line_frames() -> Vec<GrayImage> {
    (1..=33)
        .map(|k| {
            let p = format!("{LINE_DIR}/image.{k:04}.pgm");
            image::open(&p)
                .unwrap_or_else(|e| panic!("{p}: {e} (install visp-images-data)"))
                .to_luma8()
        })
        .collect()
}

fn line_params() -> MeParams {
    MeParams {
        sample_step_px: 5.0,
        range_px: 15,
        ..MeParams::default()
    }
}

fn rod_frames(n: usize) -> Vec<Frame> {
    let cam = rod_camera().unwrap();
    (0..n)
        .map(|k| {
            let mut poses = FramePoses::new();
            poses.insert(ROD_FRAME.into(), rod_sequence_pose(k));
            let opts = RenderOptions {
                supersample: 4,
                noise_sigma_grey: 2.0,
                seed: 100 + k as u64,
                ..RenderOptions::default()
            };
            let out = render(&rod_scene(), &poses, &cam, &rod_cam_from_world(), &opts).unwrap();
            let g = image::DynamicImage::ImageRgb8(out.image).to_luma8();
            Frame::new(k as u64, "rod_cam", FrameImage::Gray(g))
        })
        .collect()
}

/// Track the whole `line/` sequence once (init on frame 1 not timed by the caller's division).
fn track_line_sequence(frames: &[GrayImage]) -> usize {
    let mut t = MeLineTracker::new(line_params()).unwrap();
    let _ = t
        .init_gray(
            &frames[0],
            ImagePoint::new(161.0, 60.0),
            ImagePoint::new(275.0, 200.0),
        )
        .unwrap();
    let mut n = 0;
    for f in &frames[1..] {
        n += usize::from(t.track_gray(f).unwrap().is_tracked());
    }
    n
}

fn median_s(mut f: impl FnMut(), reps: usize) -> f64 {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn bench(c: &mut Criterion) {
    let lines = line_frames();
    let rods = rod_frames(3);
    let rod_gray: Vec<&GrayImage> = rods
        .iter()
        .map(|f| match &f.image {
            FrameImage::Gray(g) => g,
            FrameImage::Rgb(_) => unreachable!(),
        })
        .collect();
    let mut rod = RodTracker::new(RodParams::default()).unwrap();
    assert!(rod.init_auto(&rods[0]).unwrap().is_tracked());

    let mut g = c.benchmark_group("me_lines");
    g.sample_size(10);
    g.bench_function("line_365x256/me_track_32_frames", |b| {
        b.iter(|| black_box(track_line_sequence(&lines)))
    });
    g.bench_function("line_365x256/naive_canny_hough_per_frame", |b| {
        b.iter(|| black_box(naive_full_frame_lines(&lines[16], 10).unwrap()))
    });
    let mut k = 0usize;
    g.bench_function("rod_2592x2048/me_track_rod_per_frame", |b| {
        b.iter(|| {
            k += 1;
            black_box(rod.track(&rods[1 + k % 2]).unwrap())
        })
    });
    g.bench_function("rod_2592x2048/naive_canny_hough_per_frame", |b| {
        b.iter(|| black_box(naive_full_frame_lines(rod_gray[1], 10).unwrap()))
    });
    g.finish();

    // Ratios in the same process (medians of repeated runs).
    let me_line = median_s(
        || {
            black_box(track_line_sequence(&lines));
        },
        21,
    ) / 32.0;
    let naive_line = median_s(
        || {
            black_box(naive_full_frame_lines(&lines[16], 10).unwrap());
        },
        21,
    );
    let mut k = 0usize;
    let me_rod = median_s(
        || {
            k += 1;
            black_box(rod.track(&rods[1 + k % 2]).unwrap());
        },
        21,
    );
    let naive_rod = median_s(
        || {
            black_box(naive_full_frame_lines(rod_gray[1], 10).unwrap());
        },
        11,
    );
    println!(
        "line/ 365x256: ME {:.1} us/frame (incl. one init per 32 frames), naive Canny+Hough {:.1} us/frame: ratio {:.1}x",
        me_line * 1e6,
        naive_line * 1e6,
        naive_line / me_line
    );
    println!(
        "rod 2592x2048: ME (2 edges + end face) {:.2} ms/frame, naive Canny+Hough {:.2} ms/frame: ratio {:.1}x (target 20x)",
        me_rod * 1e3,
        naive_rod * 1e3,
        naive_rod / me_rod
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
