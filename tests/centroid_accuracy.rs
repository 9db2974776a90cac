//! Centroid accuracy of the blob detector on the renderer's frames against the renderer's
//! analytic ground truth (issue 2): RMS < 0.1 px with Gaussian noise sigma = 2 grey levels, for
//! markers of 10 to 40 px diameter at random sub-pixel positions and tilts.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_calib::Camera;
use vservo_control::look_at;
use vservo_datasets::{render, FramePoses, Material, Primitive, RenderOptions, Scene, Shape};
use vservo_vision::{detect_blobs, BlobParams, Frame, FrameImage};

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
