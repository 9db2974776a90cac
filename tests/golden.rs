//! Golden images: rendered scenes with their expected marker centroids in `tests/golden/<case>/`.
//!
//! Each case is re-rendered and compared with its PNG (per-channel tolerances), its ground-truth
//! marker centroids are compared with the JSON, and the blob detector is run on the fresh render:
//! every fully visible marker must be found within the case's centroid tolerance of its ground
//! truth. `VSERVO_BLESS=1 cargo test --test golden` rewrites the PNGs and JSONs (review the diff).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::PreAlignLoop;
use vservo_calib::{Camera, Distortion};
use vservo_control::look_at;
use vservo_datasets::{
    render, FramePoses, Material, Primitive, RenderOptions, Rendered, Scene, Shape,
};
use vservo_vision::{detect_blobs, BlobParams, Frame, FrameImage};

#[derive(Debug, Serialize, Deserialize)]
struct ExpectedMarker {
    name: String,
    centroid_px: Option<[f64; 2]>,
    visible_fraction: f64,
}

#[derive(Debug, Serialize, Deserialize)]
struct Expected {
    case: String,
    width_px: u32,
    height_px: u32,
    /// Largest allowed mean absolute difference per channel to the golden PNG, grey levels.
    image_mean_abs_tol: f64,
    /// Largest allowed fraction of channel values differing by more than 2 grey levels.
    image_outlier_fraction_tol: f64,
    /// Detected centroid vs ground truth, pixels.
    centroid_tol_px: f64,
    markers: Vec<ExpectedMarker>,
}

fn dir(case: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(case)
}

fn pose(t: [f64; 3], axis_angle: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
    )
}

fn disc(name: &str, at: Isometry3<f64>, radius_m: f64, rgb: [u8; 3]) -> Primitive {
    Primitive {
        name: name.into(),
        frame: "world".into(),
        frame_from_primitive: at,
        shape: Shape::Disc { radius_m },
        material: Material::Flat { rgb },
        is_marker: true,
    }
}

/// The built-in pre-align scenario, both arms at their taught poses (seed 1).
fn case_pre_align_taught() -> (Rendered, BlobParams) {
    let lp = PreAlignLoop::new(PreAlignScenario::builtin(), 1).unwrap();
    let qs: Vec<_> = lp.ctl.arms.iter().map(|a| a.taught_q.clone()).collect();
    (
        lp.world.render_with_truth(&qs, 7).unwrap(),
        lp.ctl.scenario.blobs.clone(),
    )
}

/// Green discs of 10 to 40 px diameter, tilted up to 60 deg, through a distorted lens.
fn case_tilted_discs_distorted() -> (Rendered, BlobParams) {
    let cam = Camera::new(700.0, 700.0, 319.5, 239.5, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.12,
            k2: 0.03,
            p1: 0.0005,
            p2: -0.0003,
            k3: 0.0,
        });
    let cam_from_world = look_at(
        [0.0, 0.0, 0.0].into(),
        [0.0, 0.0, 1.0].into(),
        Vector3::new(0.0, -1.0, 0.0),
    )
    .unwrap();
    let mut scene = Scene {
        background_rgb: [70, 70, 75],
        ..Scene::default()
    };
    let specs = [
        ([-0.15, -0.10, 0.9], [0.0, 0.0, 0.0], 0.0065),
        ([0.05, -0.11, 1.0], [0.6, 0.0, 0.0], 0.010),
        ([0.20, -0.05, 0.8], [0.0, 0.9, 0.0], 0.012),
        ([-0.20, 0.10, 1.1], [0.5, 0.5, 0.0], 0.016),
        ([0.0, 0.08, 0.7], [-0.3, 0.2, 0.1], 0.018),
        ([0.22, 0.14, 0.9], [0.0, -1.0, 0.0], 0.020),
    ];
    for (k, (t, r, rad)) in specs.iter().enumerate() {
        // discs face the camera (normal -z), then tilted
        let at = pose(*t, [0.0, 0.0, 0.0])
            * pose([0.0; 3], *r)
            * pose([0.0; 3], [std::f64::consts::PI, 0.0, 0.0]);
        scene
            .primitives
            .push(disc(&format!("disc{k}"), at, *rad, [40, 200, 60]));
    }
    let r = render(
        &scene,
        &FramePoses::new(),
        &cam,
        &cam_from_world,
        &RenderOptions::default(),
    )
    .unwrap();
    // The most tilted disc has an axis ratio near 0.4.
    (
        r,
        BlobParams {
            min_circularity: 0.3,
            ..BlobParams::default()
        },
    )
}

/// Spheres and discs on a checkered floor, one disc half hidden by a box, blur and noise.
fn case_occlusion_noise() -> (Rendered, BlobParams) {
    let cam = Camera::from_hfov(60.0, 640, 480).unwrap();
    let cam_from_world = look_at(
        [0.0, -0.6, 0.5].into(),
        [0.0, 0.0, 0.0].into(),
        Vector3::z(),
    )
    .unwrap();
    let mut scene = Scene::default();
    scene.primitives.push(Primitive {
        name: "floor".into(),
        frame: "world".into(),
        frame_from_primitive: Isometry3::identity(),
        shape: Shape::Plane {
            half_width_m: Some(0.6),
            half_height_m: Some(0.6),
        },
        material: Material::Checker {
            rgb_a: [160, 160, 160],
            rgb_b: [110, 110, 110],
            square_m: 0.05,
        },
        is_marker: false,
    });
    scene.primitives.push(disc(
        "flat_free",
        pose([-0.12, 0.0, 0.001], [0.0; 3]),
        0.02,
        [40, 200, 60],
    ));
    scene.primitives.push(disc(
        "flat_hidden",
        pose([0.12, 0.0, 0.001], [0.0; 3]),
        0.02,
        [40, 200, 60],
    ));
    scene.primitives.push(Primitive {
        name: "blocker".into(),
        frame: "world".into(),
        frame_from_primitive: pose([0.12, -0.1, 0.04], [0.0; 3]),
        shape: Shape::Box {
            half_extents_m: [0.03, 0.02, 0.04],
        },
        material: Material::Lambert { rgb: [180, 60, 50] },
        is_marker: false,
    });
    let sphere = |name: &str, t: [f64; 3]| Primitive {
        name: name.into(),
        frame: "world".into(),
        frame_from_primitive: pose(t, [0.0; 3]),
        shape: Shape::Sphere { radius_m: 0.015 },
        material: Material::Flat { rgb: [40, 200, 60] },
        is_marker: true,
    };
    scene.primitives.push(sphere("ball_a", [0.0, 0.12, 0.05]));
    scene
        .primitives
        .push(sphere("ball_b", [-0.05, -0.15, 0.10]));
    let opts = RenderOptions {
        supersample: 4,
        noise_sigma_grey: 2.0,
        blur_sigma_px: 0.5,
        seed: 42,
    };
    (
        render(&scene, &FramePoses::new(), &cam, &cam_from_world, &opts).unwrap(),
        BlobParams::default(),
    )
}

fn check(case: &str, build: fn() -> (Rendered, BlobParams), centroid_tol_px: f64) {
    let (rendered, params) = build();
    let d = dir(case);
    let png = d.join("frame.png");
    let json = d.join("expected.json");
    let expected_now = Expected {
        case: case.into(),
        width_px: rendered.image.width(),
        height_px: rendered.image.height(),
        image_mean_abs_tol: 0.05,
        image_outlier_fraction_tol: 0.001,
        centroid_tol_px,
        markers: rendered
            .markers
            .iter()
            .map(|m| ExpectedMarker {
                name: m.name.clone(),
                centroid_px: m.centroid_px.map(|p| [p.u_px, p.v_px]),
                visible_fraction: m.visible_fraction,
            })
            .collect(),
    };
    if std::env::var_os("VSERVO_BLESS").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(&d).unwrap();
        rendered.image.save(&png).unwrap();
        std::fs::write(
            &json,
            serde_json::to_string_pretty(&expected_now).unwrap() + "\n",
        )
        .unwrap();
        eprintln!("blessed {case}");
    }
    let golden = image::open(&png)
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e} (run with VSERVO_BLESS=1 to create it)",
                png.display()
            )
        })
        .to_rgb8();
    let expected: Expected =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        golden.dimensions(),
        rendered.image.dimensions(),
        "{case}: size"
    );
    let (mut sum, mut outliers) = (0.0f64, 0usize);
    for (a, b) in golden.as_raw().iter().zip(rendered.image.as_raw()) {
        let d = (*a as f64 - *b as f64).abs();
        sum += d;
        outliers += usize::from(d > 2.0);
    }
    let n = golden.as_raw().len() as f64;
    assert!(
        sum / n <= expected.image_mean_abs_tol,
        "{case}: mean abs difference {} > {}",
        sum / n,
        expected.image_mean_abs_tol
    );
    assert!(
        outliers as f64 / n <= expected.image_outlier_fraction_tol,
        "{case}: {outliers} channel values differ by more than 2"
    );
    // Ground truth is analytic: it must match the JSON closely.
    assert_eq!(
        expected.markers.len(),
        rendered.markers.len(),
        "{case}: marker count"
    );
    for (e, m) in expected.markers.iter().zip(&rendered.markers) {
        assert_eq!(e.name, m.name);
        match (e.centroid_px, m.centroid_px) {
            (Some(a), Some(b)) => assert!(
                (a[0] - b.u_px).abs() < 1e-6 && (a[1] - b.v_px).abs() < 1e-6,
                "{case}/{}: truth moved",
                e.name
            ),
            (None, None) => {}
            _ => panic!("{case}/{}: centroid presence changed", e.name),
        }
        assert!(
            (e.visible_fraction - m.visible_fraction).abs() < 0.01,
            "{case}/{}: visibility changed",
            e.name
        );
    }
    // Features from the image, not from ground truth.
    let frame = Frame::new(0, case, FrameImage::Rgb(rendered.image.clone()));
    let blobs = detect_blobs(&frame, &params).unwrap();
    let mut checked = 0;
    for m in &rendered.markers {
        let (Some(c), true) = (m.centroid_px, m.in_image && m.visible_fraction > 0.999) else {
            continue;
        };
        let nearest = blobs
            .iter()
            .map(|b| b.centroid.distance_px(&c))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < expected.centroid_tol_px,
            "{case}/{}: detected centroid {nearest:.4} px from ground truth (tol {})",
            m.name,
            expected.centroid_tol_px
        );
        checked += 1;
    }
    assert!(
        checked >= 2,
        "{case}: only {checked} fully visible markers checked"
    );
}

#[test]
fn golden_pre_align_taught() {
    check("pre-align-taught", case_pre_align_taught, 0.1);
}

#[test]
fn golden_tilted_discs_distorted() {
    check("tilted-discs-distorted", case_tilted_discs_distorted, 0.1);
}

#[test]
fn golden_occlusion_noise() {
    check("occlusion-noise", case_occlusion_noise, 0.1);
}

/// The partly hidden marker must be reported as partly visible by the renderer.
#[test]
fn golden_occlusion_is_visible_in_truth() {
    let (r, _) = case_occlusion_noise();
    let hidden = r.markers.iter().find(|m| m.name == "flat_hidden").unwrap();
    let free = r.markers.iter().find(|m| m.name == "flat_free").unwrap();
    assert!(free.visible_fraction > 0.999, "{}", free.visible_fraction);
    assert!(hidden.visible_fraction < 0.9, "{}", hidden.visible_fraction);
}
