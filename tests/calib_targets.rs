//! Target detection on rendered views (datasets::targets) against the projected ground truth:
//! chessboard corners, circle centres, AprilTag grid corners (corner order and pixel convention
//! of the AprilTag library), and the AprilTag benchmark images of ViSP-images.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use vservo_calib::opencv::{
    tag_bit_image, DetectOptions, GrayView, Pattern, TagDetector, TagFamily, TargetDetector,
};
use vservo_calib::{Camera, Distortion, ImagePoint};
use vservo_datasets::{project_features, render_target, TargetRenderOptions};

fn camera() -> Camera {
    Camera::new(620.0, 615.0, 318.0, 243.0, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.18,
            k2: 0.06,
            p1: 0.0008,
            p2: -0.0006,
            k3: 0.0,
        })
}

fn pose(t: [f64; 3], r_deg: [f64; 3], centre: nalgebra::Point3<f64>) -> Isometry3<f64> {
    Translation3::new(t[0], t[1], t[2])
        * UnitQuaternion::from_euler_angles(
            r_deg[0].to_radians(),
            r_deg[1].to_radians(),
            r_deg[2].to_radians(),
        )
        * Translation3::from(-centre.coords)
}

/// Detection errors against the truth: (rms, max) pixels, matching points by id.
fn errors(
    layout: &Pattern,
    pattern: Pattern,
    cam: &Camera,
    p: &Isometry3<f64>,
) -> (f64, f64, usize) {
    let opts = TargetRenderOptions {
        noise_sigma_grey: 1.0,
        seed: 3,
        ..TargetRenderOptions::default()
    };
    let img = render_target(layout, cam, p, &opts).unwrap();
    let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
    let mut det = TargetDetector::new(pattern, DetectOptions::default()).unwrap();
    let d = det.detect(&view).unwrap().expect("pattern found");
    let truth = project_features(layout, cam, p);
    let (mut s, mut m) = (0.0f64, 0.0f64);
    for (x, id) in d.image_points.iter().zip(&d.point_ids) {
        let t: ImagePoint = truth[*id].unwrap();
        let e = x.distance_px(&t);
        s += e * e;
        m = m.max(e);
    }
    let n = d.image_points.len();
    ((s / n as f64).sqrt(), m, n)
}

#[test]
fn chessboard_corners_match_truth() {
    let layout = Pattern::Chessboard {
        cols: 9,
        rows: 6,
        square_m: 0.025,
    };
    let pattern: Pattern = "chessboard:9x6:0.025".parse().unwrap();
    let p = pose([0.01, -0.01, 0.45], [20.0, -15.0, 8.0], layout.centre_m());
    let (rms, max, n) = errors(&layout, pattern, &camera(), &p);
    println!("chessboard: rms {rms:.4} px, max {max:.4} px");
    assert_eq!(n, 54);
    assert!(rms < 0.06 && max < 0.2, "rms {rms} max {max}");
}

#[test]
fn circle_grids_match_truth() {
    let layout = Pattern::Circles {
        cols: 7,
        rows: 5,
        spacing_m: 0.03,
        radius_m: 0.008,
    };
    let pattern: Pattern = "circles:7x5:0.03".parse().unwrap();
    let p = pose([0.0, 0.01, 0.55], [15.0, 10.0, -5.0], layout.centre_m());
    let (rms, max, n) = errors(&layout, pattern, &camera(), &p);
    assert_eq!(n, 35);
    println!("circles: rms {rms:.4} px, max {max:.4} px");
    assert!(rms < 0.15 && max < 0.4, "symmetric rms {rms} max {max}");

    let layout = Pattern::AsymmetricCircles {
        cols: 4,
        rows: 9,
        spacing_m: 0.02,
        radius_m: 0.006,
    };
    let pattern: Pattern = "acircles:4x9:0.02".parse().unwrap();
    let p = pose([0.0, 0.0, 0.45], [-10.0, 15.0, 5.0], layout.centre_m());
    let (rms, max, n) = errors(&layout, pattern, &camera(), &p);
    assert_eq!(n, 36);
    println!("acircles: rms {rms:.4} px, max {max:.4} px");
    assert!(rms < 0.15 && max < 0.4, "asymmetric rms {rms} max {max}");
}

fn tag_layout(family: TagFamily, cols: u32, rows: u32, start: u32) -> Pattern {
    // The bit images of the circle and standard families reach past the black border: keep
    // them apart by that much plus one cell.
    let t = tag_bit_image(family, start).unwrap();
    let cell = 0.04 / t.width_at_border as f64;
    let spacing_m = (0.012f64).max(cell * ((t.total_width - t.width_at_border) as f64 + 1.0));
    Pattern::AprilTagGrid {
        cols,
        rows,
        tag_m: 0.04,
        spacing_m,
        family,
        start_id: start,
    }
}

/// The corner order (LIBRARY_CORNER_TO_PRINTED) and the half-pixel shift of the library are
/// right: rendered tag corners come back within a fraction of a pixel, for a rolled grid too (so
/// a wrong corner order cannot hide behind symmetry).
#[test]
fn apriltag_grid_corners_match_truth() {
    let layout = tag_layout(TagFamily::Tag36h11, 4, 3, 7);
    let pattern: Pattern = "apriltag-grid:4x3:0.04:0.012:tag36h11:7".parse().unwrap();
    for roll in [0.0, 70.0, 160.0] {
        let p = pose([0.0, 0.0, 0.5], [15.0, -10.0, roll], layout.centre_m());
        let (rms, max, n) = errors(&layout, pattern, &camera(), &p);
        assert_eq!(n, 48, "roll {roll}");
        println!("tags roll {roll}: rms {rms:.4} px, max {max:.4} px");
        assert!(rms < 0.15 && max < 0.4, "roll {roll}: rms {rms} max {max}");
    }
}

/// Every family of the library is detected on a rendered tag, with its id.
#[test]
fn every_family_detects_a_rendered_tag() {
    let cam = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
    for family in TagFamily::ALL {
        let layout = tag_layout(family, 2, 1, 3);
        let p = pose([0.0, 0.0, 0.3], [10.0, 5.0, 0.0], layout.centre_m());
        let img = render_target(&layout, &cam, &p, &TargetRenderOptions::default()).unwrap();
        let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
        let mut d = TagDetector::new(family).unwrap();
        let mut ids: Vec<u32> = d.detect(&view).unwrap().iter().map(|t| t.id).collect();
        ids.sort();
        assert_eq!(ids, vec![3, 4], "{family}");
    }
}

/// ViSP-images' AprilTag benchmark: the library finds the tag of each family picture.
#[test]
fn visp_apriltag_benchmark_images() {
    let dir =
        std::path::Path::new("/usr/share/visp-images-data/ViSP-images/AprilTag/benchmark/640x480");
    // DESIGN: a test whose data is missing fails, it does not skip.
    assert!(
        dir.is_dir(),
        "{} is missing: install visp-images-data (scripts/deps.sh does)",
        dir.display()
    );
    for (file, family) in [
        ("tag16_05_640x480.png", TagFamily::Tag16h5),
        ("tag25_09_640x480.png", TagFamily::Tag25h9),
        ("tag36_11_640x480.png", TagFamily::Tag36h11),
        ("tag21_07_640x480.png", TagFamily::TagCircle21h7),
        ("tag49_12_640x480.png", TagFamily::TagCircle49h12),
        ("tag48_12_640x480.png", TagFamily::TagCustom48h12),
        ("tag41_12_640x480.png", TagFamily::TagStandard41h12),
        ("tag52_13_640x480.png", TagFamily::TagStandard52h13),
    ] {
        let img = image::open(dir.join(file)).unwrap().to_luma8();
        let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
        let mut d = TagDetector::new(family).unwrap();
        let tags = d.detect(&view).unwrap();
        assert!(!tags.is_empty(), "{file}: no {family} tag");
    }
}

/// ViSP-images' AprilTag.pgm with ViSP's ground truth corners (rows `v u`, in the library's order
/// and pixel convention): our corners are the same, in the same order, shifted by −½ px (pixel
/// centres at integer coordinates).
#[test]
fn visp_apriltag_ground_truth_corners() {
    let dir = std::path::Path::new("/usr/share/visp-images-data/ViSP-images/AprilTag");
    // DESIGN: a test whose data is missing fails, it does not skip.
    assert!(
        dir.is_dir(),
        "{} is missing: install visp-images-data (scripts/deps.sh does)",
        dir.display()
    );
    let text = std::fs::read_to_string(dir.join("ground_truth_detection.txt")).unwrap();
    let mut truth: Vec<(u32, Vec<(f64, f64)>)> = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(id) = line.strip_prefix("36h11_id:_") {
            truth.push((id.parse().unwrap(), Vec::new()));
        } else if let Some((_, c)) = truth.last_mut() {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            c.push((v[1], v[0]));
        }
    }
    assert!(truth.len() >= 10);
    let img = image::open(dir.join("AprilTag.pgm")).unwrap().to_luma8();
    let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
    let tags = TagDetector::new(TagFamily::Tag36h11)
        .unwrap()
        .detect(&view)
        .unwrap();
    let mut worst = 0.0f64;
    for (id, corners) in &truth {
        let t = tags
            .iter()
            .find(|t| t.id == *id)
            .unwrap_or_else(|| panic!("id {id} not found"));
        for (c, (u, v)) in t.corners.iter().zip(corners) {
            worst = worst.max((c.u_px + 0.5 - u).hypot(c.v_px + 0.5 - v));
        }
    }
    println!(
        "ViSP AprilTag.pgm: {} tags, worst corner difference {worst:.4} px",
        truth.len()
    );
    assert!(worst < 0.1, "{worst}");
}
