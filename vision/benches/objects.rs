//! Object-feature extraction per frame (`measure_object` for two objects: an orange and a blue
//! band with magenta tip marks on a grey textured background) at 640x480 and 2592x2048, full
//! frame and with a region of interest around each object (the tracking case). Prints the ratio
//! full-frame / ROI.

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use image::{Rgb, RgbImage};
use vservo_calib::Camera;
use vservo_vision::{measure_object, Frame, FrameImage, ObjectParams, PixelRect};

/// Band from `a` to `b` of half-width `hw` in `rgb`, 4x4 supersampled near its edges, with a
/// magenta disc of radius `hw / 4` at 0.9 of its length.
fn band(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], hw: f64, rgb: [f64; 3]) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len = d[0].hypot(d[1]);
    let dir = [d[0] / len, d[1] / len];
    let tip = [a[0] + 0.9 * d[0], a[1] + 0.9 * d[1]];
    let tr = hw / 4.0;
    let (w, h) = img.dimensions();
    let x0 = (a[0].min(b[0]) - hw - 2.0).max(0.0) as u32;
    let x1 = ((a[0].max(b[0]) + hw + 2.0) as u32).min(w);
    let y0 = (a[1].min(b[1]) - hw - 2.0).max(0.0) as u32;
    let y1 = ((a[1].max(b[1]) + hw + 2.0) as u32).min(h);
    for y in y0..y1 {
        for x in x0..x1 {
            let p = img.get_pixel_mut(x, y);
            let bg = p.0.map(f64::from);
            let mut acc = [0.0; 3];
            for i in 0..4 {
                for j in 0..4 {
                    let u = x as f64 - 0.375 + 0.25 * i as f64;
                    let v = y as f64 - 0.375 + 0.25 * j as f64;
                    let (pu, pv) = (u - a[0], v - a[1]);
                    let s = pu * dir[0] + pv * dir[1];
                    let t = -pu * dir[1] + pv * dir[0];
                    let c = if (u - tip[0]).hypot(v - tip[1]) <= tr {
                        [230.0, 30.0, 200.0]
                    } else if (0.0..=len).contains(&s) && t.abs() <= hw {
                        rgb
                    } else {
                        bg
                    };
                    for k in 0..3 {
                        acc[k] += c[k] / 16.0;
                    }
                }
            }
            *p = Rgb(acc.map(|c| c.round() as u8));
        }
    }
}

fn scene(w: u32, h: u32) -> (Frame, [PixelRect; 2]) {
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let t = 12.0 * ((x as f64 * 0.05).sin() * (y as f64 * 0.037).cos());
        let g = (100.0 + t) as u8;
        Rgb([g, g, g])
    });
    let s = w as f64 / 640.0;
    let (a1, b1) = ([120.0 * s, 100.0 * s], [300.0 * s, 180.0 * s]);
    let (a2, b2) = ([520.0 * s, 380.0 * s], [360.0 * s, 260.0 * s]);
    band(&mut img, a1, b1, 20.0 * s, [230.0, 120.0, 20.0]);
    band(&mut img, a2, b2, 22.0 * s, [30.0, 70.0, 220.0]);
    let rect = |a: [f64; 2], b: [f64; 2], m: f64| {
        let x0 = (a[0].min(b[0]) - m) as u32;
        let y0 = (a[1].min(b[1]) - m) as u32;
        PixelRect::new(
            x0,
            y0,
            ((a[0] - b[0]).abs() + 2.0 * m) as u32,
            ((a[1] - b[1]).abs() + 2.0 * m) as u32,
        )
        .grown_clipped(0, w, h)
    };
    (
        Frame::new(0, "bench", FrameImage::Rgb(img)),
        [rect(a1, b1, 40.0 * s), rect(a2, b2, 40.0 * s)],
    )
}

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
        g.finish();
        let time = |roi: bool| {
            let n = 10;
            let t0 = Instant::now();
            for _ in 0..n {
                run(roi);
            }
            t0.elapsed().as_secs_f64() / n as f64
        };
        let (full, roi) = (time(false), time(true));
        println!(
            "objects {w}x{h}: two objects full frame {:.2} ms, with ROI {:.2} ms, ratio full/ROI {:.1}",
            full * 1e3,
            roi * 1e3,
            full / roi
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
