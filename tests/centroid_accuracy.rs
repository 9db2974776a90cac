//! Centroid accuracy of the blob detector.
//!
//! - On the renderer's frames against the renderer's analytic ground truth (issue 2): RMS < 0.1 px
//!   with Gaussian noise sigma = 2 grey levels, for markers of 10 to 40 px diameter at random
//!   sub-pixel positions and tilts.
//! - On frames the renderer did not make (issue 18, item 7; generator in `centroid_scenes`):
//!   bright discs of radius 6-14 px on flat, textured (sinusoids), graded and value-noise dark
//!   backgrounds, blur sigma 0.8 px, noise sigma 2 grey levels, truth = the disc centre:
//!   median < 0.05 px, worst < 0.2 px, on seeds that were not used for tuning.

mod centroid_scenes;

use centroid_scenes::{Background, SceneParams};
use image::GrayImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_calib::Camera;
use vservo_control::look_at;
use vservo_datasets::{render, FramePoses, Material, Primitive, RenderOptions, Scene, Shape};
use vservo_vision::{
    detect_blobs, BackgroundFit, BlobKind, BlobParams, Frame, FrameImage, Polarity,
};

/// RMS error (px) over `frames` frames of 6 discs whose image diameters lie in `diameter_px`.
fn rms_for(diameter_px: (f64, f64), seed: u64, frames: usize) -> (f64, f64, usize) {
    let cam = Camera::new(800.0, 800.0, 319.5, 239.5, 640, 480).unwrap();
    let cam_from_world = look_at(
        [0.0, 0.0, 0.0].into(),
        [0.0, 0.0, 1.0].into(),
        Vector3::new(0.0, -1.0, 0.0),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut sum2, mut worst, mut n) = (0.0, 0.0f64, 0usize);
    for f in 0..frames {
        let mut scene = Scene {
            background_rgb: [110, 110, 115],
            ..Scene::default()
        };
        for k in 0..6 {
            let depth = rng.gen_range(0.6..1.2);
            let diameter = rng.gen_range(diameter_px.0..diameter_px.1);
            let radius_m = 0.5 * diameter * depth / 800.0;
            // Spread over a 3 x 2 grid of cells with random sub-pixel offsets.
            let (cx, cy) = (-0.25 + 0.25 * (k % 3) as f64, -0.12 + 0.24 * (k / 3) as f64);
            let x = (cx + rng.gen_range(-0.04..0.04)) * depth;
            let y = (cy + rng.gen_range(-0.04..0.04)) * depth;
            let tilt = UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.gen_range(-0.6..0.6),
                rng.gen_range(-0.6..0.6),
                0.0,
            ));
            let at = Isometry3::from_parts(
                Translation3::new(x, y, depth),
                tilt * UnitQuaternion::from_scaled_axis(Vector3::new(
                    std::f64::consts::PI,
                    0.0,
                    0.0,
                )),
            );
            scene.primitives.push(Primitive {
                name: format!("m{k}"),
                frame: "world".into(),
                frame_from_primitive: at,
                shape: Shape::Disc { radius_m },
                material: Material::Flat { rgb: [40, 200, 60] },
                is_marker: true,
            });
        }
        let opts = RenderOptions {
            supersample: 8,
            noise_sigma_grey: 2.0,
            blur_sigma_px: 0.0,
            seed: seed * 1000 + f as u64,
        };
        let r = render(&scene, &FramePoses::new(), &cam, &cam_from_world, &opts).unwrap();
        let blobs = detect_blobs(
            &Frame::new(0, "acc", FrameImage::Rgb(r.image)),
            &BlobParams {
                min_area_px: 20.0,
                ..BlobParams::default()
            },
        )
        .unwrap();
        for m in &r.markers {
            let c = m.centroid_px.unwrap();
            let e = blobs
                .iter()
                .map(|b| b.centroid.distance_px(&c))
                .fold(f64::INFINITY, f64::min);
            assert!(e < 1.0, "marker {} not detected (nearest {e} px)", m.name);
            sum2 += e * e;
            worst = worst.max(e);
            n += 1;
        }
    }
    ((sum2 / n as f64).sqrt(), worst, n)
}

#[test]
fn rms_below_a_tenth_of_a_pixel_for_10_to_40_px_markers() {
    for (range, seed) in [((10.0, 16.0), 1), ((16.0, 28.0), 2), ((28.0, 40.0), 3)] {
        let (rms, worst, n) = rms_for(range, seed, 5);
        eprintln!("diameter {range:?} px: RMS {rms:.4} px, worst {worst:.4} px over {n} markers");
        assert!(rms < 0.1, "diameter {range:?}: RMS {rms} px");
    }
}

/// Errors (px) of the grey-blob centroid, with `track-blobs`' parameters, on `frames` frames of
/// 12 discs each from the independent generator.
fn independent_errors(
    background: Background,
    fit: BackgroundFit,
    seed: u64,
    frames: u64,
) -> Vec<f64> {
    let params = BlobParams {
        kind: BlobKind::Gray {
            threshold: 150,
            polarity: Polarity::Bright,
        },
        background_fit: fit,
        ..BlobParams::white_dots()
    };
    let mut errors = Vec::new();
    for f in 0..frames {
        let s = centroid_scenes::scene(
            &SceneParams {
                background,
                ..SceneParams::default()
            },
            seed * 1000 + f,
        );
        let img = GrayImage::from_raw(s.width_px, s.height_px, s.pixels).unwrap();
        let blobs = detect_blobs(&Frame::new(0, "discs", FrameImage::Gray(img)), &params).unwrap();
        for d in &s.discs {
            let truth = vservo_calib::ImagePoint::new(d.u_px, d.v_px);
            let e = blobs
                .iter()
                .map(|b| b.centroid.distance_px(&truth))
                .fold(f64::INFINITY, f64::min);
            assert!(
                e < 2.0,
                "{background:?} frame {f}: disc at ({:.2}, {:.2}) r {:.2} px not detected (nearest {e} px)",
                d.u_px,
                d.v_px,
                d.radius_px
            );
            errors.push(e);
        }
    }
    errors
}

fn median_worst(errors: &[f64]) -> (f64, f64) {
    let mut e = errors.to_vec();
    e.sort_by(|a, b| a.total_cmp(b));
    let n = e.len();
    let median = if n % 2 == 1 {
        e[n / 2]
    } else {
        0.5 * (e[n / 2 - 1] + e[n / 2])
    };
    (median, e[n - 1])
}

/// The seeds of this test were not used to tune the centroid. Its background model (8cc9a95:
/// robust plane + rim-local residual, 2 px band) was developed on seeds 11 (flat), 12
/// (textured) and 13 (graded); the assertions run on seeds 101-104, first run once the
/// algorithm was fixed, and on the value-noise background, added afterwards (the centroid was
/// not changed for it). 5 frames x 12 discs per background, radii 6-14 px.
///
/// Measured (median / worst, px, 2026-12-22): flat 0.0095 / 0.029, textured 0.026 / 0.067,
/// graded 0.0093 / 0.028, value noise 0.013 / 0.032 with the default
/// [`BackgroundFit::PlaneAndLocal`]. With [`BackgroundFit::Median`] (one background level from
/// the annulus) textured gives 0.064 / 0.199 and fails; the centroid before 8cc9a95 (one level
/// from the bounding box's outer ring) gave flat 0.0076 / 0.017, textured 0.148 / 0.496, graded
/// 0.022 / 0.088, value noise 0.068 / 0.340, and fails on textured and value noise.
#[test]
fn independent_discs_on_flat_textured_graded_and_value_noise_backgrounds() {
    let mut failures = Vec::new();
    for (background, seed) in [
        (Background::Flat, 101),
        (Background::Textured, 102),
        (Background::Graded, 103),
        (Background::ValueNoise, 104),
    ] {
        let errors = independent_errors(background, BackgroundFit::PlaneAndLocal, seed, 5);
        let (median, worst) = median_worst(&errors);
        eprintln!(
            "{background:?} (seed {seed}): median {median:.4} px, worst {worst:.4} px over {} discs",
            errors.len()
        );
        if !(median < 0.05 && worst < 0.2) {
            failures.push(format!(
                "{background:?}: median {median:.4} px, worst {worst:.4} px"
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}
