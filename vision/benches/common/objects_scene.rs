//! The synthetic two-object scene of `benches/objects.rs` (also used by
//! `examples/object_track_profile.rs`): an orange and a blue band with magenta tip marks on a
//! grey textured background, anti-aliased by 4x4 supersampling.

use image::{Rgb, RgbImage};
use vservo_vision::{Frame, FrameImage, PixelRect};

/// Band from `a` to `b` of half-width `hw` in `rgb`, 4x4 supersampled near its edges, with a
/// magenta disc of radius `hw / 4` at 0.9 of its length.
pub fn band(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], hw: f64, rgb: [f64; 3]) {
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

#[allow(dead_code)] // used by the bench, not by the example
pub fn scene(w: u32, h: u32) -> (Frame, [PixelRect; 2]) {
    scene_moved(w, h, 0)
}

/// The bands of frame `k` of the moving sequence: both moved by k (0.6, 0.35) px (at 640x480;
/// scaled with the frame) and turned by k 0.05° about their first end.
pub fn scene_moved(w: u32, h: u32, k: usize) -> (Frame, [PixelRect; 2]) {
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let t = 12.0 * ((x as f64 * 0.05).sin() * (y as f64 * 0.037).cos());
        let g = (100.0 + t) as u8;
        Rgb([g, g, g])
    });
    let s = w as f64 / 640.0;
    let (a1, b1) = ([120.0 * s, 100.0 * s], [300.0 * s, 180.0 * s]);
    let (a2, b2) = ([520.0 * s, 380.0 * s], [360.0 * s, 260.0 * s]);
    let kf = k as f64;
    let moved = |a: [f64; 2], b: [f64; 2]| {
        let (sn, cs) = (0.05 * kf).to_radians().sin_cos();
        let d = [b[0] - a[0], b[1] - a[1]];
        let a = [a[0] + 0.6 * kf * s, a[1] + 0.35 * kf * s];
        (
            a,
            [a[0] + cs * d[0] - sn * d[1], a[1] + sn * d[0] + cs * d[1]],
        )
    };
    let (a1, b1) = moved(a1, b1);
    let (a2, b2) = moved(a2, b2);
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
