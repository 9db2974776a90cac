//! Render time of the pre-align demo scene (`benches/pre_align_scene.json`: the scene, frame poses
//! at the start joints and camera of the root package's `PreAlignLoop::new(PreAlignScenario::builtin(),
//! seed 0)`: checkered table of 0.1 m squares, two marker plates with 4 discs each, 7 link cylinders
//! per arm, the head camera with its distortion, supersample 4, noise sigma 1) at 640×480 and at
//! 2592×2048 (same field of view and distortion); and of a demo-like scene (two end-effector plates with 4 discs each, two boxes, two
//! cylinders, a plain or checkered table plane) at 640×480 and 2592×2048, distortion-free and distorted
//! (ray table warmed up before timing); and the virtual cell's AprilTag frame on one and two
//! threads; and the peg-in-hole rod at 2592×2048 with the demo's settings (supersample 2, noise 1).
//! The pre-align scene and the rod are timed with the reference algorithm (`render_reference`)
//! next to the fast path on one and two threads, the ratios printed at the end of the group.
//! Run: `cargo bench -p vservo-datasets --bench render`.
//!
//! Release numbers (`cargo bench`, 2026-12-25, 2 cores, the other core partly busy with a
//! Monte Carlo; the in-process ratios printed by the bench): pre-align 640×480 reference
//! 18.3 ms, fast 14.5 ms on one thread (1.26x), 11.6 ms on two (1.58x); 2592×2048 189 / 145 /
//! 94 ms (1.30x, 2.01x); rod 2592×2048 70 / 64 / 44 ms (1.09x, 1.60x). The issue's goals
//! (3 ms VGA with anti-aliasing, 12 ms for the rod) are not met.
//!
//! Where the time of the pre-align VGA frame goes (reference, dev profile, phase timers and
//! `perf`, 2026-12): setup (primitives, rays, tile lists) ~0.5 ms; pass 1 (centre rays) ~11 ms;
//! edge marks ~3 ms; pass 3 ~18 ms: ~19 400 edge pixels, of which ~14 500 get the analytic
//! checker footprint (5 centre intersections and a polygon clip each) and ~4 900 are
//! supersampled (16 chord-iterated distorted rays each, traced against the tile's list: `trace`,
//! `intersect`, `intersect_box` and `Distortion::distort` are the top symbols); the noise
//! (921 600 samples, ChaCha8 and the rounding loop) ~5 ms; marker truths ~0.3 ms.
//!
//! The fast path, measured with `examples/render_phases.rs` (dev profile: opt-level 2, debug
//! assertions on; median of 30 frames; 2 cores shared with another job, load average ~2.8, so
//! the second render thread mostly waited for a core), 2026-12-25. Before issue 19's round on
//! the fast path (main 0687100): 15.2–15.9 ms on one thread, 15.8–16.6 ms on two, reference
//! 18.0–18.2 ms; phases on one thread (temporary timers): setup 0.3 ms, pass 1 4.0, pass 3 10.5
//! (checker footprints 3.4 for ~14 600 pixels; ~4 900 supersampled pixels: sample rays 3.5,
//! their traces 3.1), area replay 0.7, marker truths 0.2, noise 2.0. After: 13.7 ms on one
//! thread, 14.3–14.5 ms on two, the reference unchanged; callgrind, one thread: 219 → 209 M
//! instructions per frame. What changed: the 16 sample rays of a distorted pixel in lockstep
//! (`PixelRays::sub_all`, ~1 ms); marker areas from integer counts per band when the supersample
//! is a power of two (no serial replay, 0.7 ms off the two-thread critical path); each band
//! adds its noise right after its pass 3, in place, from integer steps per quantile
//! (`RoundedSteps`). Remaining at one thread: pass 1 ~3.9 ms (~67 000 centre rays traced),
//! pass 3 ~9 ms, noise ~1.9 ms, the rest ~0.5 ms; `trace` (with `intersect`) is ~35 % of the
//! instructions, then the sample rays' chord iterations (~12 %) and the checker footprints
//! (~11 %).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Point3, Vector3};
use std::hint::black_box;
use vservo_calib::{Camera, Distortion};
use vservo_datasets::{
    marker_plate, render, render_reference, render_with_threads, FramePoses, Material, Primitive,
    RenderOptions, Scene, Shape,
};

fn demo_scene(checker_table: bool) -> (Scene, FramePoses, Isometry3<f64>) {
    let mut scene = Scene::default();
    scene
        .primitives
        .extend(marker_plate("left_tool", "l", 0.03, 0.008, [255, 40, 40]));
    scene
        .primitives
        .extend(marker_plate("right_tool", "r", 0.03, 0.008, [40, 90, 255]));
    let world = |name: &str, pose: Isometry3<f64>, shape: Shape, rgb: [u8; 3]| Primitive {
        name: name.into(),
        frame: "world".into(),
        frame_from_primitive: pose,
        shape,
        material: Material::Lambert { rgb },
        is_marker: false,
    };
    let table = world(
        "table",
        Isometry3::identity(),
        Shape::Plane {
            half_width_m: None,
            half_height_m: None,
        },
        [150, 140, 125],
    );
    scene.primitives.push(if checker_table {
        Primitive {
            material: Material::Checker {
                rgb_a: [180, 170, 150],
                rgb_b: [120, 110, 100],
                square_m: 0.1,
            },
            ..table
        }
    } else {
        table
    });
    scene.primitives.push(world(
        "box_a",
        Isometry3::translation(0.25, 0.1, 0.05),
        Shape::Box {
            half_extents_m: [0.05, 0.08, 0.05],
        },
        [200, 160, 60],
    ));
    scene.primitives.push(world(
        "box_b",
        Isometry3::translation(-0.3, -0.15, 0.03),
        Shape::Box {
            half_extents_m: [0.04, 0.04, 0.03],
        },
        [90, 180, 90],
    ));
    scene.primitives.push(world(
        "cyl_a",
        Isometry3::translation(0.0, 0.25, 0.1),
        Shape::Cylinder {
            radius_m: 0.03,
            half_length_m: 0.1,
        },
        [160, 160, 200],
    ));
    scene.primitives.push(world(
        "cyl_b",
        Isometry3::new(
            Vector3::new(-0.15, 0.2, 0.02),
            Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        ),
        Shape::Cylinder {
            radius_m: 0.02,
            half_length_m: 0.08,
        },
        [200, 100, 160],
    ));
    let mut poses = FramePoses::new();
    // Tools above the table, plates facing up (+z world) towards the camera.
    poses.insert(
        "left_tool".into(),
        Isometry3::new(Vector3::new(-0.1, 0.0, 0.3), Vector3::new(0.2, -0.1, 0.0)),
    );
    poses.insert(
        "right_tool".into(),
        Isometry3::new(Vector3::new(0.1, 0.02, 0.3), Vector3::new(-0.15, 0.2, 0.3)),
    );
    // Camera 1 m above the table looking down, tilted a little.
    let eye = Point3::new(0.0, -0.3, 1.0);
    let world_from_cam = Isometry3::face_towards(&eye, &Point3::new(0.0, 0.0, 0.1), &Vector3::y());
    (scene, poses, world_from_cam.inverse())
}

#[path = "common/pre_align_fixture.rs"]
mod fixture;
use fixture::pre_align_fixture;

/// Mean wall time of `n` renders by `g`, ms (the in-process timings of the printed ratios).
fn ms_per_frame(n: u32, g: &dyn Fn() -> vservo_datasets::Rendered) -> f64 {
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        black_box(g());
    }
    t0.elapsed().as_secs_f64() / f64::from(n) * 1e3
}

fn bench_pre_align(c: &mut Criterion) {
    let f = pre_align_fixture();
    let mut group = c.benchmark_group("render_pre_align");
    group.sample_size(20);
    let mut ratios = Vec::new();
    for (w, h) in [(f.camera.width_px, f.camera.height_px), (2592, 2048)] {
        let cam = Camera::from_hfov(f.camera.hfov_deg, w, h)
            .unwrap()
            .with_distortion(f.camera.distortion);
        let t0 = std::time::Instant::now();
        let out = render(&f.scene, &f.poses, &cam, &f.cam_from_world, &f.render).unwrap();
        eprintln!(
            "pre_align {w}x{h}: first render {:?}; markers in image: {}/{}",
            t0.elapsed(),
            out.markers.iter().filter(|m| m.in_image).count(),
            out.markers.len()
        );
        let reference =
            || render_reference(&f.scene, &f.poses, &cam, &f.cam_from_world, &f.render).unwrap();
        let fast = |threads: usize| {
            render_with_threads(
                &f.scene,
                &f.poses,
                &cam,
                &f.cam_from_world,
                &f.render,
                threads,
            )
            .unwrap()
        };
        assert!(
            reference() == out && fast(1) == out,
            "fast path = reference"
        );
        if let Some(dir) = std::env::var_os("VSERVO_BENCH_PNG") {
            let path = std::path::Path::new(&dir).join(format!("pre_align_{w}x{h}.png"));
            let _ = out.image.save(path);
        }
        group.bench_function(format!("{w}x{h}_reference"), |b| {
            b.iter(|| black_box(reference()))
        });
        for threads in [1usize, 2] {
            group.bench_function(format!("{w}x{h}_fast_{threads}_threads"), |b| {
                b.iter(|| black_box(fast(threads)))
            });
        }
        // The same in-process timing as `bench_cell_tag`, for the printed ratios.
        let time = |g: &dyn Fn() -> vservo_datasets::Rendered| {
            ms_per_frame(if w > 1000 { 5 } else { 30 }, g)
        };
        let base = time(&reference);
        let one = time(&|| fast(1));
        let two = time(&|| fast(2));
        ratios.push(format!(
            "pre_align {w}x{h}: reference {base:.2} ms, fast on 1 thread {one:.2} ms (ratio {:.2}x), on 2 threads {two:.2} ms (ratio {:.2}x)",
            base / one,
            base / two
        ));
    }
    group.finish();
    for r in ratios {
        println!("{r}");
    }
}

fn bench(c: &mut Criterion) {
    let (scene, poses, cam_from_world) = demo_scene(false);
    let opts = RenderOptions::default();
    let d = Distortion {
        k1: -0.2,
        k2: 0.05,
        p1: 0.0005,
        p2: -0.0003,
        k3: 0.0,
    };
    let cams = [
        ("640x480", Camera::from_hfov(60.0, 640, 480).unwrap()),
        ("2592x2048", Camera::from_hfov(60.0, 2592, 2048).unwrap()),
        (
            "640x480_distorted",
            Camera::from_hfov(60.0, 640, 480)
                .unwrap()
                .with_distortion(d),
        ),
        (
            "2592x2048_distorted",
            Camera::from_hfov(60.0, 2592, 2048)
                .unwrap()
                .with_distortion(d),
        ),
    ];
    let mut group = c.benchmark_group("render_demo");
    group.sample_size(20);
    for (name, cam) in &cams {
        let t0 = std::time::Instant::now();
        let out = render(&scene, &poses, cam, &cam_from_world, &opts).unwrap();
        eprintln!("{name}: first render (builds the ray table if distorted) {:?}; markers in image: {}/{}",
            t0.elapsed(), out.markers.iter().filter(|m| m.in_image).count(), out.markers.len());
        group.bench_function(*name, |b| {
            b.iter(|| black_box(render(&scene, &poses, cam, &cam_from_world, &opts).unwrap()))
        });
    }
    let (checker, _, _) = demo_scene(true);
    for (name, cam) in &cams[..2] {
        group.bench_function(format!("{name}_checker_table"), |b| {
            b.iter(|| black_box(render(&checker, &poses, cam, &cam_from_world, &opts).unwrap()))
        });
    }
    let noisy = RenderOptions {
        noise_sigma_grey: 2.0,
        blur_sigma_px: 0.8,
        ..opts
    };
    group.bench_function("640x480_blur_noise", |b| {
        b.iter(|| black_box(render(&scene, &poses, &cams[0].1, &cam_from_world, &noisy).unwrap()))
    });
    group.finish();
    if let Some(dir) = std::env::var_os("VSERVO_BENCH_PNG") {
        let out = render(&checker, &poses, &cams[2].1, &cam_from_world, &opts).unwrap();
        let _ = out
            .image
            .save(std::path::Path::new(&dir).join("demo_render.png"));
    }
}

/// The virtual cell's AprilTag frame (VGA, f = 600 px, a 0.1 m tag 0.35 m away and tilted,
/// supersample 2, blur 1 px, noise 1): the reference (every pixel sampled) on one thread is the
/// baseline; the fast path (regions proven to see one shade filled without sampling, the same
/// image bit for bit) on one and two threads; and both without the blur (a cell file's default),
/// on two threads. Prints the ratios reference / fast.
fn bench_cell_tag(c: &mut Criterion) {
    use vservo_calib::{Pattern, TagFamily};
    use vservo_datasets::{TargetRenderOptions, TargetRenderer};
    let camera = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
    let grid = Pattern::AprilTagGrid {
        cols: 1,
        rows: 1,
        tag_m: 0.1,
        spacing_m: 0.025,
        family: TagFamily::Tag36h11,
        start_id: 0,
    };
    let fast = TargetRenderer::new(&grid, &camera, 2).unwrap();
    let reference = TargetRenderer::new(&grid, &camera, 2)
        .unwrap()
        .into_reference();
    let pose = Isometry3::from_parts(
        nalgebra::Translation3::new(-0.05, -0.05, 0.35),
        nalgebra::UnitQuaternion::from_euler_angles(0.15, -0.1, 0.2),
    );
    let opts = |threads: usize, blur_sigma_px: f64| TargetRenderOptions {
        supersample: 2,
        noise_sigma_grey: 1.0,
        blur_sigma_px,
        seed: 3,
        threads,
        ..TargetRenderOptions::default()
    };
    assert!(
        fast.render(&pose, &opts(1, 1.0)).unwrap()
            == reference.render(&pose, &opts(1, 1.0)).unwrap()
    );
    let mut group = c.benchmark_group("render_cell_tag_640x480");
    group.bench_function("reference_1_thread", |b| {
        b.iter(|| black_box(reference.render(&pose, &opts(1, 1.0)).unwrap()))
    });
    for threads in [1usize, 2] {
        group.bench_function(format!("fast_{threads}_threads"), |b| {
            b.iter(|| black_box(fast.render(&pose, &opts(threads, 1.0)).unwrap()))
        });
    }
    group.bench_function("reference_2_threads_no_blur", |b| {
        b.iter(|| black_box(reference.render(&pose, &opts(2, 0.0)).unwrap()))
    });
    group.bench_function("fast_2_threads_no_blur", |b| {
        b.iter(|| black_box(fast.render(&pose, &opts(2, 0.0)).unwrap()))
    });
    group.finish();
    let time = |r: &TargetRenderer, o: &TargetRenderOptions| {
        let n = 20;
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            black_box(r.render(&pose, o).unwrap());
        }
        t0.elapsed().as_secs_f64() / n as f64 * 1e3
    };
    let base = time(&reference, &opts(1, 1.0));
    let one = time(&fast, &opts(1, 1.0));
    let two = time(&fast, &opts(2, 1.0));
    let cell_base = time(&reference, &opts(2, 0.0));
    let cell = time(&fast, &opts(2, 0.0));
    println!(
        "cell tag 640x480, blur 1: reference {base:.2} ms, fast {one:.2} ms (ratio {:.1}x), fast on 2 threads {two:.2} ms ({:.1}x); no blur (a cell file's default), 2 threads: reference {cell_base:.2} ms, fast {cell:.2} ms (ratio {:.1}x)",
        base / one,
        base / two,
        cell_base / cell
    );
}

/// The peg-in-hole rod at 2592×2048 at the demo's settings (`demo peg-in-hole`: supersample 2,
/// noise 1 grey level; no distortion), frame 0 of the rod sequence: the reference algorithm
/// against the fast path on one and two threads, the ratios printed (the issue's goal: 12 ms).
fn bench_rod(c: &mut Criterion) {
    use vservo_datasets::{
        rod_cam_from_world, rod_camera, rod_scene, rod_sequence_pose, ROD_FRAME,
    };
    let cam = rod_camera().unwrap();
    let scene = rod_scene();
    let mut poses = FramePoses::new();
    poses.insert(ROD_FRAME.into(), rod_sequence_pose(0));
    let cam_from_world = rod_cam_from_world();
    let opts = RenderOptions {
        supersample: 2,
        noise_sigma_grey: 1.0,
        ..RenderOptions::default()
    };
    let reference = || render_reference(&scene, &poses, &cam, &cam_from_world, &opts).unwrap();
    let fast = |threads: usize| {
        render_with_threads(&scene, &poses, &cam, &cam_from_world, &opts, threads).unwrap()
    };
    assert!(reference() == fast(2), "fast path = reference");
    let mut group = c.benchmark_group("render_rod_2592x2048");
    group.sample_size(10);
    group.bench_function("reference", |b| b.iter(|| black_box(reference())));
    for threads in [1usize, 2] {
        group.bench_function(format!("fast_{threads}_threads"), |b| {
            b.iter(|| black_box(fast(threads)))
        });
    }
    group.finish();
    let time = |g: &dyn Fn() -> vservo_datasets::Rendered| ms_per_frame(5, g);
    let base = time(&reference);
    let one = time(&|| fast(1));
    let two = time(&|| fast(2));
    println!(
        "rod 2592x2048 (supersample 2, noise 1): reference {base:.2} ms, fast on 1 thread {one:.2} ms (ratio {:.2}x), on 2 threads {two:.2} ms (ratio {:.2}x)",
        base / one,
        base / two
    );
}

criterion_group!(benches, bench_pre_align, bench, bench_cell_tag, bench_rod);
criterion_main!(benches);
