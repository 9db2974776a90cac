//! Sub-pixel accuracy of `detect_blobs` on anti-aliased renders (own rasteriser in `common`):
//! acceptance RMS < 0.1 px for 10..40 px markers with Gaussian noise sigma = 2 grey levels.

mod common;

use common::{render_gray, render_rgb, Ellipse};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_vision::{detect_blobs, BlobKind, BlobParams, Frame, FrameImage, Polarity};

const TRIALS: usize = 40;

fn gray_params() -> BlobParams {
    BlobParams {
        kind: BlobKind::Gray {
            threshold: 125,
            polarity: Polarity::Bright,
        },
        min_area_px: 20.0,
        ..BlobParams::default()
    }
}

/// RMS centroid error (px) over `TRIALS` random sub-pixel centres for one marker shape.
fn rms_error(diameter: f64, aspect: f64, color: bool, seed: u64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (96u32, 96u32);
    let mut sq = 0.0;
    let mut worst = 0.0f64;
    for _ in 0..TRIALS {
        let cu = 48.0 + rng.gen_range(-0.5..0.5);
        let cv = 48.0 + rng.gen_range(-0.5..0.5);
        let theta = rng.gen_range(0.0..std::f64::consts::PI);
        let e = Ellipse {
            cu,
            cv,
            a: diameter / 2.0,
            b: diameter / 2.0 * aspect,
            theta,
        };
        let (image, params) = if color {
            let img = render_rgb(
                w,
                h,
                [110.0, 110.0, 110.0],
                [40.0, 200.0, 60.0],
                &[e],
                2.0,
                0.0,
                &mut rng,
            );
            (
                FrameImage::Rgb(img),
                BlobParams {
                    min_area_px: 20.0,
                    ..BlobParams::default()
                },
            )
        } else {
            (
                FrameImage::Gray(render_gray(w, h, 50.0, 200.0, &[e], 2.0, &mut rng)),
                gray_params(),
            )
        };
        let blobs = detect_blobs(&Frame::new(0, "cam", image), &params).unwrap();
        assert_eq!(blobs.len(), 1, "diameter {diameter}: {blobs:?}");
        let c = blobs[0].centroid;
        let d2 = (c.u_px - cu).powi(2) + (c.v_px - cv).powi(2);
        worst = worst.max(d2.sqrt());
        sq += d2;
    }
    ((sq / TRIALS as f64).sqrt(), worst)
}

#[test]
fn gray_discs_rms_below_a_tenth_of_a_pixel() {
    for (i, d) in [10.0, 20.0, 40.0].into_iter().enumerate() {
        let (rms, worst) = rms_error(d, 1.0, false, 100 + i as u64);
        println!("gray disc d={d} px: rms {rms:.4} px, worst {worst:.4} px");
        assert!(rms < 0.1, "gray disc d={d}: rms {rms}");
    }
}

#[test]
fn gray_ellipses_rms_below_a_tenth_of_a_pixel() {
    for (i, d) in [14.0, 24.0, 40.0].into_iter().enumerate() {
        let (rms, worst) = rms_error(d, 0.7, false, 200 + i as u64);
        println!("gray ellipse 2a={d} px b/a=0.7: rms {rms:.4} px, worst {worst:.4} px");
        assert!(rms < 0.1, "gray ellipse d={d}: rms {rms}");
    }
}

#[test]
fn green_discs_rms_below_a_tenth_of_a_pixel() {
    for (i, d) in [10.0, 20.0, 40.0].into_iter().enumerate() {
        let (rms, worst) = rms_error(d, 1.0, true, 300 + i as u64);
        println!("green disc d={d} px: rms {rms:.4} px, worst {worst:.4} px");
        assert!(rms < 0.1, "green disc d={d}: rms {rms}");
    }
}

#[test]
fn binary_centroid_is_worse_than_soft_centroid() {
    // Sanity check that the test can fail: OpenCV's binary centroid (naive pipeline) on the same
    // renders is clearly less accurate than the soft centroid for small discs.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut sq_soft, mut sq_bin) = (0.0, 0.0);
    for _ in 0..TRIALS {
        let cu = 48.0 + rng.gen_range(-0.5..0.5);
        let cv = 48.0 + rng.gen_range(-0.5..0.5);
        let img = render_gray(
            96,
            96,
            50.0,
            200.0,
            &[Ellipse::disc(cu, cv, 10.0)],
            2.0,
            &mut rng,
        );
        let f = Frame::new(0, "cam", FrameImage::Gray(img));
        let soft = detect_blobs(&f, &gray_params()).unwrap()[0].centroid;
        let bin = vservo_vision::naive_full_frame_centroids(&f, &gray_params()).unwrap()[0];
        sq_soft += (soft.u_px - cu).powi(2) + (soft.v_px - cv).powi(2);
        sq_bin += (bin.u_px - cu).powi(2) + (bin.v_px - cv).powi(2);
    }
    let (soft, bin) = (
        (sq_soft / TRIALS as f64).sqrt(),
        (sq_bin / TRIALS as f64).sqrt(),
    );
    println!("d=10: soft rms {soft:.4} px, binary rms {bin:.4} px");
    assert!(soft < 0.5 * bin, "soft {soft} vs binary {bin}");
}

/// A magenta mark on an orange body next to a blue object (the plug's tip mark at the junction
/// with the socket): blue projects onto the orange → magenta segment with full weight, so
/// without the blend-residual test the soft centroid is pulled towards the blue side.
#[test]
fn colour_centroid_ignores_a_third_colour_in_the_window() {
    let (w, h) = (64u32, 48u32);
    let orange = [230.0, 120.0, 20.0];
    let magenta = [230.0, 30.0, 200.0];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (cu, cv) = (30.3, 24.6);
    let mut img = render_rgb(
        w,
        h,
        orange,
        magenta,
        &[Ellipse::disc(cu, cv, 8.0)],
        2.0,
        0.0,
        &mut rng,
    );
    // A blue object from column 36 on (1.7 px from the mark's edge, inside the moment band).
    for y in 0..h {
        for x in 36..w {
            img.put_pixel(x, y, image::Rgb([30, 70, 220]));
        }
    }
    let frame = Frame::new(0, "cam", FrameImage::Rgb(img));
    let params = |residual: Option<f64>| BlobParams {
        kind: BlobKind::Color {
            hsv_low: [140, 100, 60],
            hsv_high: [170, 255, 255],
        },
        min_area_px: 10.0,
        max_blend_residual: residual,
        ..BlobParams::default()
    };
    let err = |residual: Option<f64>| {
        let blobs = detect_blobs(&frame, &params(residual)).unwrap();
        assert_eq!(blobs.len(), 1, "{blobs:?}");
        blobs[0]
            .centroid
            .distance_px(&vservo_calib::ImagePoint::new(cu, cv))
    };
    let (without, with) = (err(None), err(Some(0.35)));
    eprintln!("centroid error: {without:.3} px without the residual test, {with:.3} px with it");
    // 0.22 px measured without the test (the local background and the 2 px band of the centroid
    // already keep most of the blue out; with the blue 2.2 px away it was 0.09 px, and > 0.5 px
    // before the local background); this asserts the case still needs the residual test.
    assert!(
        without > 0.15,
        "the third colour should bias the plain soft centroid: {without}"
    );
    assert!(with < 0.1, "{with}");
}
