//! BlobTracker, detect_markers_ordered and errors on synthetic anti-aliased renders.

mod common;

use common::{render_rgb, Ellipse};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vservo_calib::ImagePoint;
use vservo_vision::{
    detect_blobs, detect_markers_ordered, BlobParams, BlobTracker, Frame, FrameImage, LostReason,
    Tracked, VisionError,
};

const GREY: [f64; 3] = [110.0, 110.0, 110.0];
const GREEN: [f64; 3] = [40.0, 200.0, 60.0];

fn frame(centres: &[(f64, f64)], diameter: f64, seed: u64) -> Frame {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shapes: Vec<Ellipse> = centres
        .iter()
        .map(|&(u, v)| Ellipse::disc(u, v, diameter))
        .collect();
    Frame::new(
        seed,
        "cam",
        FrameImage::Rgb(render_rgb(
            320, 240, GREY, GREEN, &shapes, 2.0, 10.0, &mut rng,
        )),
    )
}

fn seeds(c: &[(f64, f64)]) -> Vec<ImagePoint> {
    c.iter()
        .map(|&(u, v)| ImagePoint::new(u.round(), v.round()))
        .collect()
}

#[test]
fn tracks_moving_discs_with_subpixel_accuracy() {
    let start = [(60.3, 50.7), (250.1, 60.2), (80.6, 190.4), (240.9, 180.8)];
    let mut tracker = BlobTracker::new(BlobParams::default()).unwrap();
    let init = tracker
        .init_from_seeds(&frame(&start, 20.0, 1), &seeds(&start))
        .unwrap();
    assert!(init.iter().all(Tracked::is_tracked), "{init:?}");
    let mut sq = 0.0;
    let mut n = 0.0;
    for i in 1..30 {
        let t = i as f64;
        let c: Vec<(f64, f64)> = start
            .iter()
            .map(|&(u, v)| (u + 1.3 * t, v + 0.7 * t + 0.2 * (t * 0.5).sin()))
            .collect();
        let res = tracker.track(&frame(&c, 20.0, 100 + i)).unwrap();
        for (r, &(u, v)) in res.iter().zip(&c) {
            let b = r.tracked().unwrap_or_else(|| panic!("frame {i}: {r:?}"));
            sq += (b.centroid.u_px - u).powi(2) + (b.centroid.v_px - v).powi(2);
            n += 1.0;
        }
    }
    let rms = (sq / n).sqrt();
    assert!(rms < 0.1, "tracking rms {rms} px");
}

#[test]
fn seed_outside_image_is_an_error_naming_it() {
    let c = [(60.0, 50.0)];
    let mut tracker = BlobTracker::new(BlobParams::default()).unwrap();
    let e = tracker
        .init_from_seeds(
            &frame(&c, 20.0, 1),
            &[ImagePoint::new(60.0, 50.0), ImagePoint::new(400.0, 10.0)],
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            VisionError::SeedOutsideImage {
                index: 1,
                width_px: 320,
                height_px: 240,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("400") && e.to_string().contains("320x240"),
        "{e}"
    );
}

#[test]
fn seed_without_blob_is_lost_and_two_seeds_on_one_blob_are_ambiguous() {
    let c = [(60.0, 50.0), (200.0, 150.0)];
    let mut tracker = BlobTracker::new(BlobParams::default()).unwrap();
    let r = tracker
        .init_from_seeds(
            &frame(&c, 20.0, 1),
            &[
                ImagePoint::new(150.0, 100.0),
                ImagePoint::new(198.0, 150.0),
                ImagePoint::new(203.0, 152.0),
            ],
        )
        .unwrap();
    assert!(
        matches!(r[0].lost_reason(), Some(LostReason::NotFound { .. })),
        "{:?}",
        r[0]
    );
    assert_eq!(
        r[1].lost_reason(),
        Some(&LostReason::Ambiguous { other: 2 })
    );
    assert_eq!(
        r[2].lost_reason(),
        Some(&LostReason::Ambiguous { other: 1 })
    );
}

#[test]
fn lost_blob_stays_lost_without_fallback_and_is_reacquired_with_it() {
    let c = [(60.0, 50.0), (200.0, 150.0)];
    for fallback in [false, true] {
        let params = BlobParams {
            full_frame_fallback: fallback,
            ..BlobParams::default()
        };
        let mut tracker = BlobTracker::new(params).unwrap();
        assert!(tracker
            .init_from_seeds(&frame(&c, 20.0, 1), &seeds(&c))
            .unwrap()
            .iter()
            .all(Tracked::is_tracked));
        // Blob 1 disappears.
        let r = tracker.track(&frame(&c[..1], 20.0, 2)).unwrap();
        assert!(r[0].is_tracked());
        assert!(!r[1].is_tracked(), "{:?}", r[1]);
        // It comes back 3 px away.
        let back = [(60.0, 50.0), (203.0, 150.0)];
        let r = tracker.track(&frame(&back, 20.0, 3)).unwrap();
        if fallback {
            let b = r[1].tracked().unwrap_or_else(|| panic!("{:?}", r[1]));
            assert!(b.centroid.distance_px(&ImagePoint::new(203.0, 150.0)) < 0.1);
        } else {
            assert_eq!(r[1].lost_reason(), Some(&LostReason::PreviouslyLost));
        }
    }
}

#[test]
fn blobs_moving_onto_each_other_are_not_merged() {
    let mut tracker = BlobTracker::new(BlobParams::default()).unwrap();
    let c = [(100.0, 100.0), (140.0, 100.0)];
    tracker
        .init_from_seeds(&frame(&c, 16.0, 1), &seeds(&c))
        .unwrap();
    // Blob 1 vanishes, blob 0 stays: tracker 1 must not take blob 0 (30+ px away: TooFar or not
    // found), and never both report the same blob.
    let r = tracker.track(&frame(&[(110.0, 100.0)], 16.0, 2)).unwrap();
    if let (Some(a), Some(b)) = (r[0].tracked(), r[1].tracked()) {
        assert!(a.centroid.distance_px(&b.centroid) > 2.0);
    }
    // Both jump onto one blob halfway: at most one may be tracked, and not onto the same blob.
    let mut tracker = BlobTracker::new(BlobParams {
        max_jump_px: 30.0,
        ..BlobParams::default()
    })
    .unwrap();
    tracker
        .init_from_seeds(&frame(&c, 16.0, 1), &seeds(&c))
        .unwrap();
    let r = tracker.track(&frame(&[(120.0, 100.0)], 16.0, 3)).unwrap();
    assert_eq!(
        r[0].lost_reason(),
        Some(&LostReason::Ambiguous { other: 1 }),
        "{r:?}"
    );
    assert_eq!(
        r[1].lost_reason(),
        Some(&LostReason::Ambiguous { other: 0 }),
        "{r:?}"
    );
}

#[test]
fn markers_come_back_in_layout_order() {
    let c = [(60.0, 50.0), (250.0, 60.0), (240.0, 180.0), (80.0, 190.0)];
    let f = frame(&c, 20.0, 5);
    // Expected positions roughly (10 px off) and in a different order than raster order.
    let expected: Vec<ImagePoint> = [3usize, 1, 0, 2]
        .iter()
        .map(|&k| ImagePoint::new(c[k].0 + 10.0, c[k].1 - 8.0))
        .collect();
    let r = detect_markers_ordered(&f, &BlobParams::default(), &expected).unwrap();
    for (j, &k) in [3usize, 1, 0, 2].iter().enumerate() {
        let b = r[j].tracked().unwrap();
        assert!(b.centroid.distance_px(&ImagePoint::new(c[k].0, c[k].1)) < 0.1);
    }
    let r = detect_markers_ordered(&f, &BlobParams::default(), &expected[..3]).unwrap();
    assert_eq!(
        r[0].lost_reason(),
        Some(&LostReason::CountMismatch {
            found: 4,
            expected: 3
        })
    );
}

#[test]
fn input_errors() {
    let empty = Frame::new(0, "cam", FrameImage::Rgb(image::RgbImage::new(0, 0)));
    let e = detect_blobs(&empty, &BlobParams::default()).unwrap_err();
    assert!(matches!(e, VisionError::EmptyImage { .. }), "{e}");
    let gray = Frame::new(0, "cam", FrameImage::Gray(image::GrayImage::new(10, 10)));
    assert!(matches!(
        detect_blobs(&gray, &BlobParams::default()),
        Err(VisionError::UnsupportedImage { .. })
    ));
    let bad = BlobParams {
        min_area_px: 100.0,
        max_area_px: 10.0,
        ..BlobParams::default()
    };
    assert!(matches!(
        BlobTracker::new(bad.clone()),
        Err(VisionError::InvalidParams {
            field: "max_area_px",
            ..
        })
    ));
    assert!(detect_blobs(&frame(&[], 10.0, 0), &bad).is_err());
}

#[test]
fn isolated_noise_pixels_do_not_bias_the_centroid() {
    // Salt pixels just outside the disc (below threshold: they are not part of the component).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (cu, cv) = (100.3, 80.6);
    let mut img = render_rgb(
        200,
        160,
        GREY,
        GREEN,
        &[Ellipse::disc(cu, cv, 14.0)],
        2.0,
        0.0,
        &mut rng,
    );
    for (x, y) in [(109u32, 80u32), (100, 89), (91, 72), (110, 90)] {
        img.put_pixel(x, y, image::Rgb([90, 150, 95]));
    }
    let f = Frame::new(0, "cam", FrameImage::Rgb(img));
    let b = detect_blobs(&f, &BlobParams::default()).unwrap();
    assert_eq!(b.len(), 1);
    let err = b[0].centroid.distance_px(&ImagePoint::new(cu, cv));
    assert!(err < 0.15, "error {err} px");
}
