//! Intrinsic calibration (OpenCV calibrateCamera) on rendered chessboard and circle-grid views at
//! known intrinsics and distortion (the acceptance: fx, fy within 0.3 %, cx, cy within
//! 1 px, RMS < 0.1 px at noise sigma 1), rejection of bad views, the bad-input errors, and the
//! real ViSP-images circle grid `calibration/grid36-0*.pgm`.

use nalgebra::Point3;
use vservo_calib::opencv::{
    calibrate_intrinsics, leave_one_out, view_rms_px, DetectOptions, GrayView, IntrinsicsOptions,
    Pattern, TargetDetector, ViewInput, ViewRejection,
};
use vservo_calib::{Camera, Distortion, ImagePoint};
use vservo_datasets::{calibration_poses, render_target, TargetRenderOptions};

fn truth() -> Camera {
    Camera::new(612.0, 608.0, 324.5, 236.0, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.21,
            k2: 0.09,
            p1: 0.0009,
            p2: -0.0007,
            k3: -0.01,
        })
}

fn rendered_views(
    layout: &Pattern,
    pattern: Pattern,
    cam: &Camera,
    n: usize,
    seed: u64,
) -> Vec<ViewInput> {
    let poses = calibration_poses(layout, cam, n, seed, 8.0).unwrap();
    let mut det = TargetDetector::new(pattern, DetectOptions::default()).unwrap();
    poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let opts = TargetRenderOptions {
                noise_sigma_grey: 1.0,
                seed: seed * 1000 + k as u64,
                ..TargetRenderOptions::default()
            };
            let img = render_target(layout, cam, p, &opts).unwrap();
            let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
            ViewInput {
                name: format!("view{k:02}.png"),
                width_px: img.width(),
                height_px: img.height(),
                detection: det.detect(&view).unwrap(),
            }
        })
        .collect()
}

fn check_acceptance(name: &str, views: &[ViewInput], pattern: &Pattern) {
    let t = truth();
    let cal =
        calibrate_intrinsics(views, &pattern.to_string(), &IntrinsicsOptions::default()).unwrap();
    let c = &cal.camera;
    println!(
        "{name}: {} of {} views, fx {:.3} ({:+.4} %), fy {:.3} ({:+.4} %), cx {:.3} ({:+.3} px), cy {:.3} ({:+.3} px), k1 {:.4} k2 {:.4} p1 {:.5} p2 {:.5} k3 {:.4}, RMS {:.4} px",
        cal.used_views(),
        views.len(),
        c.fx_px,
        100.0 * (c.fx_px / t.fx_px - 1.0),
        c.fy_px,
        100.0 * (c.fy_px / t.fy_px - 1.0),
        c.cx_px,
        c.cx_px - t.cx_px,
        c.cy_px,
        c.cy_px - t.cy_px,
        c.distortion.k1,
        c.distortion.k2,
        c.distortion.p1,
        c.distortion.p2,
        c.distortion.k3,
        cal.rms_px
    );
    assert!(
        cal.used_views() >= 12,
        "{name}: {} views used",
        cal.used_views()
    );
    assert!(
        (c.fx_px / t.fx_px - 1.0).abs() < 0.003,
        "{name}: fx {}",
        c.fx_px
    );
    assert!(
        (c.fy_px / t.fy_px - 1.0).abs() < 0.003,
        "{name}: fy {}",
        c.fy_px
    );
    assert!((c.cx_px - t.cx_px).abs() < 1.0, "{name}: cx {}", c.cx_px);
    assert!((c.cy_px - t.cy_px).abs() < 1.0, "{name}: cy {}", c.cy_px);
    assert!(cal.rms_px < 0.1, "{name}: RMS {}", cal.rms_px);
    // Our RMS (calib's projection) and OpenCV's agree: the distortion models are the same.
    assert!((cal.rms_px - cal.opencv_rms_px).abs() < 1e-3 * cal.rms_px.max(1e-3));
    // The distortion of the calibrated camera maps pixels like the true one over the image
    // (coefficients trade off against each other, the mapping does not).
    let mut worst = 0.0f64;
    for v in (20..460).step_by(40) {
        for u in (20..620).step_by(40) {
            let p = ImagePoint::new(u as f64, v as f64);
            let n = t.normalized_from_pixel(p).unwrap();
            worst = worst.max(c.pixel_from_normalized(n).distance_px(&p));
        }
    }
    println!("{name}: worst pixel mapping difference to the truth {worst:.3} px");
    assert!(worst < 1.0, "{name}: mapping differs by {worst} px");
}

#[test]
fn rendered_chessboard_meets_the_acceptance() {
    let layout = Pattern::Chessboard {
        cols: 9,
        rows: 6,
        square_m: 0.025,
    };
    let pattern: Pattern = "chessboard:9x6:0.025".parse().unwrap();
    let views = rendered_views(&layout, pattern, &truth(), 14, 1);
    check_acceptance("chessboard", &views, &pattern);
}

#[test]
fn rendered_circle_grid_meets_the_acceptance() {
    let layout = Pattern::Circles {
        cols: 7,
        rows: 6,
        spacing_m: 0.03,
        radius_m: 0.008,
    };
    let pattern: Pattern = "circles:7x6:0.03".parse().unwrap();
    let views = rendered_views(&layout, pattern, &truth(), 14, 2);
    check_acceptance("circles", &views, &pattern);
}

/// Bad views are dropped with their reason; the bad-input errors are one line naming the input.
#[test]
fn bad_views_and_bad_inputs() {
    let layout = Pattern::Chessboard {
        cols: 7,
        rows: 5,
        square_m: 0.03,
    };
    let pattern: Pattern = "chessboard:7x5:0.03".parse().unwrap();
    let spec = pattern.to_string();
    let mut views = rendered_views(&layout, pattern, &truth(), 8, 3);
    // View 1: not found; view 2: too few points; view 3: corners moved by up to 3 px.
    views[1].detection = None;
    if let Some(d) = views[2].detection.as_mut() {
        d.image_points.truncate(5);
        d.object_points_m.truncate(5);
        d.point_ids.truncate(5);
    }
    if let Some(d) = views[3].detection.as_mut() {
        for (k, p) in d.image_points.iter_mut().enumerate() {
            p.u_px += 3.0 * ((k * 7 % 5) as f64 / 4.0 - 0.5);
            p.v_px -= 3.0 * ((k * 3 % 4) as f64 / 3.0 - 0.5);
        }
    }
    let cal = calibrate_intrinsics(&views, &spec, &IntrinsicsOptions::default()).unwrap();
    assert_eq!(cal.views[1].status, Err(ViewRejection::NotFound));
    assert!(matches!(
        cal.views[2].status,
        Err(ViewRejection::TooFewPoints { found: 5, .. })
    ));
    assert!(
        matches!(cal.views[3].status, Err(ViewRejection::RmsOutlier { .. })),
        "{:?}",
        cal.views[3].status
    );
    assert_eq!(cal.used_views(), 5);
    // Per-view RMS against an independent brute-force reprojection with the returned poses.
    for (v, r) in views.iter().zip(&cal.views) {
        if let (Ok(rms), Some(pose), Some(d)) = (&r.status, &r.cam_from_target, &v.detection) {
            let mut s = 0.0;
            for (x, o) in d.image_points.iter().zip(&d.object_points_m) {
                let pc: Point3<f64> = pose * o;
                let n = vservo_calib::NormalizedPoint::new(pc.x / pc.z, pc.y / pc.z);
                let dn = cal.camera.distortion.distort(n);
                let u = cal.camera.fx_px * dn.x_norm + cal.camera.cx_px;
                let w = cal.camera.fy_px * dn.y_norm + cal.camera.cy_px;
                s += (u - x.u_px).powi(2) + (w - x.v_px).powi(2);
            }
            let brute = (s / d.image_points.len() as f64).sqrt();
            assert!((brute - rms).abs() < 1e-9);
            assert!((view_rms_px(&cal.camera, pose, d) - rms).abs() < 1e-12);
        }
    }

    // Too few views.
    let e = calibrate_intrinsics(&views[..2], &spec, &IntrinsicsOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("too few views: 1 usable, at least 3 needed"),
        "{e}"
    );
    assert!(e.contains("view01.png: pattern not found"), "{e}");
    assert!(!e.contains('\n'));
    // Pattern found nowhere: every file named.
    let mut none = views[..3].to_vec();
    for v in &mut none {
        v.detection = None;
    }
    let e = calibrate_intrinsics(&none, &spec, &IntrinsicsOptions::default())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "pattern chessboard:7x5:0.03 not found in any image: view00.png, view01.png, view02.png"
    );
    // Inconsistent sizes.
    let mut sizes = views.clone();
    sizes[4].width_px = 800;
    let e = calibrate_intrinsics(&sizes, &spec, &IntrinsicsOptions::default())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "inconsistent image sizes: view04.png is 800x480, view00.png is 640x480"
    );
}

/// ViSP-images' calibration grid (6x6 dark circles, 4 views of 640x480): calibrates with a
/// sub-pixel RMS, and leaving out any one view moves fx, fy by less than 3 % and the principal
/// point by less than 15 px (3 views of 36 points remain; the numbers are in the note).
#[test]
fn visp_grid36_calibrates_and_is_stable() {
    let dir = std::path::Path::new("/usr/share/visp-images-data/ViSP-images/calibration");
    // DESIGN: a test whose data is missing fails, it does not skip.
    assert!(
        dir.is_dir(),
        "{} is missing: install the Debian package visp-images-data (scripts/deps.sh does)",
        dir.display()
    );
    let pattern: Pattern = "circles:6x6:0.03".parse().unwrap();
    let mut det = TargetDetector::new(pattern, DetectOptions::default()).unwrap();
    let mut views = Vec::new();
    for k in 1..=4 {
        let name = format!("grid36-0{k}.pgm");
        let img = image::open(dir.join(&name)).unwrap().to_luma8();
        let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
        views.push(ViewInput {
            name,
            width_px: img.width(),
            height_px: img.height(),
            detection: det.detect(&view).unwrap(),
        });
    }
    assert!(views.iter().all(|v| v.detection.is_some()));
    let opts = IntrinsicsOptions {
        fix_k3: true,
        ..IntrinsicsOptions::default()
    };
    let cal = calibrate_intrinsics(&views, &pattern.to_string(), &opts).unwrap();
    let c = &cal.camera;
    println!(
        "grid36: fx {:.2} fy {:.2} cx {:.2} cy {:.2} k1 {:.4} k2 {:.4} p1 {:.5} p2 {:.5}, RMS {:.4} px, per view {:?}",
        c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.distortion.k1, c.distortion.k2, c.distortion.p1,
        c.distortion.p2, cal.rms_px,
        cal.views.iter().map(|v| v.status.clone().map(|r| (r * 1e4).round() / 1e4)).collect::<Vec<_>>()
    );
    assert_eq!(cal.used_views(), 4);
    assert!(cal.rms_px < 0.5, "RMS {}", cal.rms_px);
    let loo = leave_one_out(&views, &cal, &opts).unwrap();
    assert_eq!(loo.len(), 4);
    for (name, l) in &loo {
        println!(
            "grid36 without {name}: fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
            l.fx_px, l.fy_px, l.cx_px, l.cy_px
        );
        assert!(
            (l.fx_px / c.fx_px - 1.0).abs() < 0.03,
            "{name}: fx {}",
            l.fx_px
        );
        assert!(
            (l.fy_px / c.fy_px - 1.0).abs() < 0.03,
            "{name}: fy {}",
            l.fy_px
        );
        assert!((l.cx_px - c.cx_px).abs() < 15.0, "{name}: cx {}", l.cx_px);
        assert!((l.cy_px - c.cy_px).abs() < 15.0, "{name}: cy {}", l.cy_px);
    }
}

/// An AprilTag grid (partial views allowed, points matched by tag id) calibrates too: the tag
/// corners of the library are less precise than chessboard corners (about 0.1 px RMS), so the
/// bounds are those of the acceptance except the RMS (< 0.2 px).
#[test]
fn rendered_apriltag_grid_calibrates() {
    use vservo_calib::opencv::TagFamily;
    let layout = Pattern::AprilTagGrid {
        cols: 5,
        rows: 4,
        tag_m: 0.03,
        spacing_m: 0.009,
        family: TagFamily::Tag36h11,
        start_id: 0,
    };
    let pattern: Pattern = "apriltag-grid:5x4:0.03:0.009".parse().unwrap();
    let views = rendered_views(&layout, pattern, &truth(), 12, 5);
    let t = truth();
    let cal =
        calibrate_intrinsics(&views, &pattern.to_string(), &IntrinsicsOptions::default()).unwrap();
    let c = &cal.camera;
    println!(
        "apriltag grid: {} views, fx {:+.4} %, fy {:+.4} %, cx {:+.3} px, cy {:+.3} px, RMS {:.4} px",
        cal.used_views(),
        100.0 * (c.fx_px / t.fx_px - 1.0),
        100.0 * (c.fy_px / t.fy_px - 1.0),
        c.cx_px - t.cx_px,
        c.cy_px - t.cy_px,
        cal.rms_px
    );
    assert_eq!(cal.used_views(), 12);
    assert!((c.fx_px / t.fx_px - 1.0).abs() < 0.003);
    assert!((c.fy_px / t.fy_px - 1.0).abs() < 0.003);
    // Measured (+0.007, -0.199) px; without TagDetector's half-pixel shift the tag corners
    // move by (½, ½) and the principal point with them: (+0.507, +0.301) px.
    assert!(
        (c.cx_px - t.cx_px).abs() < 0.35 && (c.cy_px - t.cy_px).abs() < 0.35,
        "principal point off by ({}, {}) px",
        c.cx_px - t.cx_px,
        c.cy_px - t.cy_px
    );
    assert!(cal.rms_px < 0.2, "RMS {}", cal.rms_px);
}
