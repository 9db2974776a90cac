//! Tests of the reference renderer (`render.rs`): the culls change no pixel.

use super::*;
use crate::rod::{cam_from_rod_edge_on, rod_cam_from_world, rod_camera, rod_scene};
use crate::scene::Primitive;
use crate::ROD_FRAME;
use nalgebra::{Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_calib::Distortion;

fn both(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
) -> (Rendered, Rendered) {
    (
        render_culled(scene, poses, camera, cam_from_world, opts, true).unwrap(),
        render_culled(scene, poses, camera, cam_from_world, opts, false).unwrap(),
    )
}

/// The capsule cull and the skipped empty tiles change no pixel and no marker truth: the
/// rod of the peg-in-hole scene at random poses (full 2592 × 2048 camera, with and without
/// anti-aliasing, noise and blur), and random scenes of every bounded shape (markers,
/// checkers, a distorted camera, primitives partly behind the camera).
#[test]
fn fast_render_equals_the_plain_algorithm_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(71);
    let cam = rod_camera().unwrap();
    let cam_from_world = rod_cam_from_world();
    let world_from_cam = cam_from_world.inverse();
    for k in 0..4 {
        let tip = Vector3::new(
            rng.gen_range(-0.3..0.4),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(0.8..1.4),
        );
        let axis = Vector3::new(
            rng.gen_range(-0.5..0.5),
            rng.gen_range(-0.5..0.5),
            rng.gen_range(-0.2..0.4),
        );
        let mut poses = FramePoses::new();
        poses.insert(
            ROD_FRAME.into(),
            world_from_cam * cam_from_rod_edge_on(tip, axis),
        );
        let opts = RenderOptions {
            supersample: 1 + k % 2,
            noise_sigma_grey: if k >= 2 { 1.5 } else { 0.0 },
            blur_sigma_px: if k == 3 { 0.8 } else { 0.0 },
            seed: k as u64,
        };
        let (fast, plain) = both(&rod_scene(), &poses, &cam, &cam_from_world, &opts);
        assert!(fast == plain, "rod pose {k}");
        // the rod is in view
        let lit = fast.image.pixels().filter(|p| p.0[0] > 100).count();
        assert!(lit > 10_000, "rod pose {k}: {lit} lit pixels");
    }
    let mut small = Camera::from_hfov(70.0, 160, 120).unwrap();
    for k in 0..12 {
        if k % 3 == 2 {
            small.distortion = Distortion {
                k1: -0.2,
                k2: 0.05,
                ..Distortion::default()
            };
        } else {
            small.distortion = Distortion::default();
        }
        let n = rng.gen_range(1..6);
        let primitives = (0..n)
            .map(|i| {
                let shape = match rng.gen_range(0..5) {
                    0 => Shape::Sphere {
                        radius_m: rng.gen_range(0.02..0.3),
                    },
                    1 => Shape::Box {
                        half_extents_m: [
                            rng.gen_range(0.01..0.3),
                            rng.gen_range(0.01..0.3),
                            rng.gen_range(0.01..0.6),
                        ],
                    },
                    2 => Shape::Cylinder {
                        radius_m: rng.gen_range(0.005..0.1),
                        half_length_m: rng.gen_range(0.05..1.0),
                    },
                    3 => Shape::Disc {
                        radius_m: rng.gen_range(0.02..0.3),
                    },
                    _ => Shape::Plane {
                        half_width_m: Some(rng.gen_range(0.05..0.5)),
                        half_height_m: Some(rng.gen_range(0.05..0.5)),
                    },
                };
                let material = if rng.gen_bool(0.3) {
                    Material::Checker {
                        rgb_a: [200, 40, 40],
                        rgb_b: [20, 200, 90],
                        square_m: 0.05,
                    }
                } else {
                    Material::Lambert {
                        rgb: [rng.gen(), rng.gen(), rng.gen()],
                    }
                };
                // some poses close to or partly behind the camera
                let pose = Isometry3::from_parts(
                    Translation3::new(
                        rng.gen_range(-0.6..0.6),
                        rng.gen_range(-0.5..0.5),
                        rng.gen_range(-0.2..2.5),
                    ),
                    UnitQuaternion::from_scaled_axis(Vector3::new(
                        rng.gen_range(-3.0..3.0),
                        rng.gen_range(-3.0..3.0),
                        rng.gen_range(-3.0..3.0),
                    )),
                );
                Primitive {
                    name: format!("p{i}"),
                    frame: "world".into(),
                    frame_from_primitive: pose,
                    shape,
                    material,
                    is_marker: i == 0,
                }
            })
            .collect();
        let scene = Scene {
            primitives,
            ..Scene::default()
        };
        let opts = RenderOptions {
            supersample: 1 + k as u32 % 3,
            noise_sigma_grey: if k % 2 == 0 { 1.0 } else { 0.0 },
            ..RenderOptions::default()
        };
        let (fast, plain) = both(
            &scene,
            &FramePoses::new(),
            &small,
            &Isometry3::identity(),
            &opts,
        );
        assert!(fast == plain, "random scene {k}: {scene:?}");
    }
}

/// The capsule test itself: no tile that a primitive's ray hits is ever culled, checked
/// ray by ray on a dense grid against the exact intersection.
#[test]
fn capsule_never_culls_a_hit() {
    let mut rng = ChaCha8Rng::seed_from_u64(72);
    let mut culled = 0usize;
    for _ in 0..200 {
        let shape = Shape::Cylinder {
            radius_m: rng.gen_range(0.005..0.2),
            half_length_m: rng.gen_range(0.05..1.0),
        };
        let cam_from_prim = Isometry3::from_parts(
            Translation3::new(
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.5..0.5),
                rng.gen_range(0.3..2.0),
            ),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
            )),
        );
        let Some(c) = Capsule::new(&shape, &cam_from_prim) else {
            continue;
        };
        let prim_from_cam = cam_from_prim.inverse();
        let o = Point3::from(prim_from_cam.translation.vector);
        let step = 0.02;
        for i in 0..60 {
            for j in 0..60 {
                let r = [
                    -0.6 + i as f64 * step,
                    -0.6 + (i + 1) as f64 * step,
                    -0.6 + j as f64 * step,
                    -0.6 + (j + 1) as f64 * step,
                ];
                if c.may_hit(&r) {
                    continue;
                }
                culled += 1;
                for a in 0..5 {
                    for b in 0..5 {
                        let x = r[0] + (r[1] - r[0]) * a as f64 / 4.0;
                        let y = r[2] + (r[3] - r[2]) * b as f64 / 4.0;
                        let d = prim_from_cam.rotation * Vector3::new(x, y, 1.0);
                        assert!(
                            intersect(&shape, &o, &d, MIN_DEPTH_M).is_none(),
                            "culled tile {r:?} is hit at ({x}, {y})"
                        );
                    }
                }
            }
        }
    }
    assert!(culled > 100_000, "{culled}");
}

#[test]
fn the_render_thread_count_can_be_set_per_thread() {
    let default = default_render_threads();
    assert!((1..=4).contains(&default));
    set_render_threads_of_this_thread(Some(3));
    assert_eq!(default_render_threads(), 3);
    // Another thread keeps the default.
    assert_eq!(
        std::thread::spawn(default_render_threads).join().unwrap(),
        default
    );
    set_render_threads_of_this_thread(Some(0));
    assert_eq!(default_render_threads(), 1);
    set_render_threads_of_this_thread(None);
    assert_eq!(default_render_threads(), default);
}
