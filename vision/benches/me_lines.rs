//! Moving-edge line tracking against the naive full-frame OpenCV pipeline (Canny + HoughLines
//! at 1 px / 1°), in the same run:
//! (a) ViSP's real `line/` sequence (365x256, visp-images-data): per-frame `MeLineTracker::track`
//!     with two parameter sets: ours (sample step 5 px, range 15 px, mask 5, threshold 20 grey;
//!     the set this bench always had) and the ViSP-equivalent set of ViSP 3.5's `line/` example
//!     (`example/tracking/trackMeLine.cpp` with the `vpMe` defaults of 3.5, see [`visp_params`]);
//! (b) the rendered rod of section V (2592x2048, noise sigma 2): `RodTracker::track` of the two
//!     edges and the end face per frame.
//! Prints the ratio naive / tracking for both, and the per-frame time of the ViSP-equivalent set
//! against ViSP's own time on this sequence:
//!
//! ViSP 3.5 `vpMeLine::track` on `line/` with the parameters of [`visp_params`], measured on this
//! machine (2 cores, the other one busy): **106 us/frame** (84-127 us over several runs). ViSP is
//! not a dependency: those numbers are recorded here ([`VISP_US_PER_FRAME`], and the fastest run
//! measured since, [`VISP_BEST_US_PER_FRAME`]: 55.1 us with the other core idle), the goal of
//! issue 19 is at most half. The ratio is printed median against the recorded median (depends on
//! the load of both runs) and fastest against fastest run (the fair one on a shared machine).
//!
//! Same-load comparison (2026-12-25, a Monte-Carlo run on the other core): `benches/visp/
//! me_line_visp.cpp` (ViSP 3.5.0 from Debian) and `examples/me_line_profile.rs visp 201`
//! alternated three times: vpMeLine median 111-114 us/frame (fastest 86-92), MeLineTracker
//! median 44.6-46.8 us/frame (fastest 36.3-37.7): **0.40x** (0.41x fastest against fastest;
//! after the first step only, 50.5-55.5 us against 112-118: 0.45x). Instructions (callgrind, init and
//! tracking only): vpMeLine 672k per frame, MeLineTracker 344k (0.51x). With the other core
//! idle (same protocol, a few minutes later): vpMeLine median 57.5-67.4 us (fastest 55.1-59.2),
//! MeLineTracker median 26.3-29.3 us (fastest 24.6-27.0): **0.44-0.46x** (the code before this
//! work: 35.9-39.1 us mean, 0.62x).
//!
//! Profile (callgrind on `examples/me_line_profile.rs visp 10`, 2026-12-25): 72% of the
//! instructions in `EdgeMasks::responses_along_normal` (the bilinear row sums of each site's
//! strip: 35 rows x 5 cells for range 15 and mask 5), 9% of them in libm's `round` (two calls per
//! row for the fixed-point positions), 15% in the two robust refits per frame, the rest in the
//! candidate search. After removing the `round` calls and the per-cell bounds checks, with the
//! cell and correlation loops unrolled for the usual mask sizes and the IRLS buffers reused:
//! 454k → 344k instructions per frame (init and tracking, divided by 32), the same lines bit for
//! bit.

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

/// ViSP 3.5 `vpMeLine` on `line/`, us per frame (see the module docs).
const VISP_US_PER_FRAME: f64 = 106.0;

/// The fastest ViSP 3.5 run measured on this machine, us per frame: `benches/visp/
/// me_line_visp.cpp 201` on 2026-12-25 in a quiet minute (medians 57.5-59.1 us then; the 106 us
/// of [`VISP_US_PER_FRAME`] were measured with the other core busy).
const VISP_BEST_US_PER_FRAME: f64 = 55.1;

fn line_params() -> MeParams {
    MeParams {
        sample_step_px: 5.0,
        range_px: 15,
        ..MeParams::default()
    }
}

/// ViSP 3.5's `line/` example in our units ([`MeParams::visp_line_example`]).
fn visp_params() -> MeParams {
    MeParams::visp_line_example()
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

/// Track the whole `line/` sequence once with our parameters (init on frame 1 not timed by the
/// caller's division).
fn track_line_sequence(frames: &[GrayImage]) -> usize {
    track_sequence(
        frames,
        line_params(),
        ImagePoint::new(161.0, 60.0),
        ImagePoint::new(275.0, 200.0),
    )
}

/// Track the whole `line/` sequence once with [`visp_params`], initialised from the two points
/// of ViSP's example (`(i, j)` = (96, 191) and (122, 211)).
fn track_line_sequence_visp(frames: &[GrayImage]) -> usize {
    track_sequence(
        frames,
        visp_params(),
        ImagePoint::new(191.0, 96.0),
        ImagePoint::new(211.0, 122.0),
    )
}

fn track_sequence(frames: &[GrayImage], params: MeParams, p1: ImagePoint, p2: ImagePoint) -> usize {
    let mut t = MeLineTracker::new(params).unwrap();
    let _ = t.init_gray(&frames[0], p1, p2).unwrap();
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
    g.bench_function("line_365x256/me_track_32_frames_visp_params", |b| {
        b.iter(|| black_box(track_line_sequence_visp(&lines)))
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
    // Median and fastest of 41 runs: the other core is often busy, the fastest run is the
    // least disturbed one (compared with ViSP's fastest recorded run).
    let mut visp_runs: Vec<f64> = (0..41)
        .map(|_| {
            let t = Instant::now();
            black_box(track_line_sequence_visp(&lines));
            t.elapsed().as_secs_f64() / 32.0
        })
        .collect();
    visp_runs.sort_by(f64::total_cmp);
    let (me_line_visp, me_line_visp_best) = (visp_runs[20], visp_runs[0]);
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
        "line/ 365x256, ViSP-equivalent parameters (range 15, sample step 10, mask 5): ME median {:.1} us/frame (fastest {:.1}), ViSP 3.5 vpMeLine {:.0} us/frame (fastest {:.0}, recorded): ratio ours/ViSP {:.2} median/median, {:.2} fastest/fastest (goal <= 0.5)",
        me_line_visp * 1e6,
        me_line_visp_best * 1e6,
        VISP_US_PER_FRAME,
        VISP_BEST_US_PER_FRAME,
        me_line_visp * 1e6 / VISP_US_PER_FRAME,
        me_line_visp_best * 1e6 / VISP_BEST_US_PER_FRAME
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
