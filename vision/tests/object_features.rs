//! `measure_object` on synthetic frames drawn here (no renderer): an anti-aliased orange band
//! (flat colour) with a magenta tip disc on grey. Checks the (ρ, θ) convention of Eq. 9-10, the
//! tip side, and the lost / error cases. Accuracy against the exact renderer truth is in
//! `datasets/tests/objects.rs`.

use image::{Rgb, RgbImage};
use vservo_calib::Camera;
use vservo_vision::{measure_object, Frame, FrameImage, LostReason, ObjectParams, VisionError};

const BODY: [f64; 3] = [230.0, 120.0, 20.0];
const TIP: [f64; 3] = [230.0, 30.0, 200.0];
const BG: [f64; 3] = [40.0, 40.0, 40.0];

/// A band of half-width `hw` from `a` to `b` (pixel centres at integers) with a tip disc of
/// radius `tr` at `tip`, 8x8 supersampled.
fn draw(w: u32, h: u32, a: [f64; 2], b: [f64; 2], hw: f64, tip: [f64; 2], tr: f64) -> Frame {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len = d[0].hypot(d[1]);
    let dir = [d[0] / len, d[1] / len];
    let img = RgbImage::from_fn(w, h, |x, y| {
        let mut acc = [0.0; 3];
        for i in 0..8 {
            for j in 0..8 {
                let u = x as f64 - 0.5 + (i as f64 + 0.5) / 8.0;
                let v = y as f64 - 0.5 + (j as f64 + 0.5) / 8.0;
                let (pu, pv) = (u - a[0], v - a[1]);
                let s = pu * dir[0] + pv * dir[1];
                let t = -pu * dir[1] + pv * dir[0];
                let c = if (u - tip[0]).hypot(v - tip[1]) <= tr {
                    TIP
                } else if (0.0..=len).contains(&s) && t.abs() <= hw {
                    BODY
                } else {
                    BG
                };
                for k in 0..3 {
                    acc[k] += c[k] / 64.0;
                }
            }
        }
        Rgb(acc.map(|c| c.round() as u8))
    });
    Frame::new(0, "synthetic", FrameImage::Rgb(img))
}

fn camera() -> Camera {
    Camera::new(500.0, 500.0, 160.0, 120.0, 320, 240).unwrap()
}

#[test]
fn vertical_band_gives_theta_zero_and_rho_u() {
    // Axis vertical at u = 150.3, tip at the bottom end.
    let f = draw(
        320,
        240,
        [150.3, 40.0],
        [150.3, 200.0],
        12.0,
        [150.3, 190.0],
        4.0,
    );
    let m = measure_object(&f, &camera(), &ObjectParams::plug(), None).unwrap();
    let m = m.tracked().expect("found");
    assert!(m.partial.is_none(), "{m:?}");
    // Refined: sub-pixel. Moments of the binary mask: an axis-aligned edge is quantised to
    // whole pixels (up to 0.5 px per edge).
    for (l, tol) in [(&m.centerline, 0.05), (&m.centerline_moments, 0.5)] {
        assert!(l.theta_rad.abs() < 1e-3, "{l:?}");
        assert!((l.rho_px - 150.3).abs() < tol, "{l:?}");
    }
    let tip = m.tip.tracked().unwrap();
    assert!((tip.u_px - 150.3).abs() < 0.05 && (tip.v_px - 190.0).abs() < 0.05);
    // The terminal point is the bottom end of the band (v = 200), on the centerline.
    let t = m.terminal.tracked().unwrap();
    assert!(
        (t.v_px - 200.0).abs() < 0.6 && (t.u_px - 150.3).abs() < 0.05,
        "{t:?}"
    );
    assert!((m.end_diameter_px.unwrap() - 24.0).abs() < 0.1);
}

#[test]
fn tilted_band_normal_form_and_direction() {
    // Axis at 30° from +u towards +v: normal θ = 120° → canonical θ = -60°, ρ = u cos θ + v sin θ.
    let a = [80.0, 60.0];
    let ang = 30f64.to_radians();
    let b = [a[0] + 150.0 * ang.cos(), a[1] + 150.0 * ang.sin()];
    let tip = [a[0] + 8.0 * ang.cos(), a[1] + 8.0 * ang.sin()];
    let f = draw(320, 240, a, b, 10.0, tip, 3.5);
    let m = measure_object(&f, &camera(), &ObjectParams::plug(), None).unwrap();
    let m = m.tracked().expect("found");
    let th = (-60f64).to_radians();
    let rho = a[0] * th.cos() + a[1] * th.sin();
    for l in [&m.centerline, &m.centerline_moments] {
        assert!((l.theta_rad - th).abs() < 2e-3, "{l:?}");
        assert!((l.rho_px - rho).abs() < 0.1, "{l:?} vs {rho}");
    }
    // Line direction (-sin θ, cos θ) is along the axis.
    let d = [-m.centerline.theta_rad.sin(), m.centerline.theta_rad.cos()];
    assert!((d[0] * ang.cos() + d[1] * ang.sin()).abs() > 0.999);
    // The tip is at the `a` end, so the terminal point is there.
    let t = m.terminal.tracked().unwrap();
    assert!(t.u_px < 85.0, "{t:?}");
}

#[test]
fn no_body_is_lost_and_grey_frame_is_an_error() {
    let f = Frame::new(
        0,
        "c",
        FrameImage::Rgb(RgbImage::from_pixel(64, 48, Rgb([40, 40, 40]))),
    );
    let m = measure_object(&f, &camera(), &ObjectParams::plug(), None).unwrap();
    assert!(matches!(m.lost_reason(), Some(LostReason::NotFound { .. })));
    // A tiny body: lost, area out of range.
    let f = draw(64, 48, [30.0, 20.0], [34.0, 20.0], 2.0, [0.0, 0.0], 0.0);
    let m = measure_object(&f, &camera(), &ObjectParams::plug(), None).unwrap();
    assert!(
        matches!(m.lost_reason(), Some(LostReason::AreaOutOfRange { .. })),
        "{m:?}"
    );
    let g = Frame::new(0, "c", FrameImage::Gray(image::GrayImage::new(64, 48)));
    let e = measure_object(&g, &camera(), &ObjectParams::plug(), None).unwrap_err();
    assert!(matches!(e, VisionError::UnsupportedImage { .. }), "{e}");
}

#[test]
fn short_body_is_partial_from_moments() {
    let f = draw(
        320,
        240,
        [150.0, 100.0],
        [150.0, 130.0],
        12.0,
        [150.0, 125.0],
        3.0,
    );
    let m = measure_object(&f, &camera(), &ObjectParams::plug(), None).unwrap();
    let m = m.tracked().unwrap();
    assert!(
        matches!(
            m.partial,
            Some(vservo_vision::PartialReason::TooShort { .. })
        ),
        "{m:?}"
    );
    assert!(m.edges.is_none() && m.centerline == m.centerline_moments);
}
