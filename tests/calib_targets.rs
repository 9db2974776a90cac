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

/// Detection errors against the truth: (rms, max) pixels and the count, matching points by id.
fn errors(
    layout: &Pattern,
    pattern: Pattern,
    cam: &Camera,
    p: &Isometry3<f64>,
) -> (f64, f64, usize) {
    let (rms, max, n, _) = errors_and_mean_offset(layout, pattern, cam, p);
    (rms, max, n)
}

/// As [`errors`], plus the mean of (detected − truth) per axis, px: a pixel-convention error
/// shows as a constant offset there, while lens curvature and noise average out.
fn errors_and_mean_offset(
    layout: &Pattern,
    pattern: Pattern,
    cam: &Camera,
    p: &Isometry3<f64>,
) -> (f64, f64, usize, [f64; 2]) {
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
    let (mut s, mut m, mut off) = (0.0f64, 0.0f64, [0.0f64; 2]);
    for (x, id) in d.image_points.iter().zip(&d.point_ids) {
        let t: ImagePoint = truth[*id].unwrap();
        let e = x.distance_px(&t);
        s += e * e;
        m = m.max(e);
        off[0] += x.u_px - t.u_px;
        off[1] += x.v_px - t.v_px;
    }
    let n = d.image_points.len();
    let off = off.map(|o| o / n as f64);
    ((s / n as f64).sqrt(), m, n, off)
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
/// right: rendered tag corners (the renderer's pixel centres are at integer coordinates, as
/// calib's) come back within a fraction of a pixel, for a rolled grid too (so a wrong corner
/// order cannot hide behind symmetry), with no mean offset.
#[test]
fn apriltag_grid_corners_match_truth() {
    let layout = tag_layout(TagFamily::Tag36h11, 4, 3, 7);
    let pattern: Pattern = "apriltag-grid:4x3:0.04:0.012:tag36h11:7".parse().unwrap();
    for roll in [0.0, 70.0, 160.0] {
        let p = pose([0.0, 0.0, 0.5], [15.0, -10.0, roll], layout.centre_m());
        let (rms, max, n, off) = errors_and_mean_offset(&layout, pattern, &camera(), &p);
        assert_eq!(n, 48, "roll {roll}");
        println!(
            "tags roll {roll}: rms {rms:.4} px, max {max:.4} px, mean offset ({:.4}, {:.4}) px",
            off[0], off[1]
        );
        assert!(rms < 0.15 && max < 0.4, "roll {roll}: rms {rms} max {max}");
        // Measured within 0.021 px; half a pixel of convention would be 0.5.
        assert!(
            off.iter().all(|o| o.abs() < 0.06),
            "roll {roll}: mean offset {off:?} px"
        );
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
        "{} is missing: install the Debian package visp-images-data (scripts/deps.sh does)",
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

/// Pixel conventions on ViSP-images' `AprilTag/AprilTag.pgm` (12 tag36h11 tags) and its
/// `ground_truth_detection.txt` (per tag a line `36h11_id:_<id>`, then four rows `v u`, in the
/// library's corner order).
///
/// - The AprilTag library (3.2 vendored in apriltag-sys 0.3, Debian's 3.3 alike) puts the centre
///   of pixel `x` at `x + ½`; [`TagDetector`] subtracts ½ once, so our corners have pixel centres
///   at integer coordinates, as calib and the renderer (see `apriltag_grid_corners_match_truth`).
/// - ViSP's `vpDetectorAprilTag` copies the library's corners into `vpImagePoint`s unchanged,
///   although ViSP's own convention (`vpImage` indexing and interpolation, `vpDot` centroids) is
///   integer pixel centres too. The ground-truth file was written that way, so it is in the
///   library's convention: compared raw, every corner is off by about (½, ½) px (0.71-0.74 px).
///
/// The test does not take either side's word for it: it also fits the four outer edges of every
/// tag itself (50 % crossings of bilinearly interpolated profiles, pixel centres at integer
/// coordinates) and checks that the file sits (½, ½) px from those fits and our corners do not.
#[test]
fn visp_apriltag_ground_truth_corners() {
    let dir = std::path::Path::new("/usr/share/visp-images-data/ViSP-images/AprilTag");
    // DESIGN: a test whose data is missing fails, it does not skip.
    assert!(
        dir.is_dir(),
        "{} is missing: install the Debian package visp-images-data (scripts/deps.sh does)",
        dir.display()
    );
    let text = std::fs::read_to_string(dir.join("ground_truth_detection.txt")).unwrap();
    // (id, corners (u, v) as the file has them: pixel centres at +½).
    let mut truth: Vec<(u32, Vec<(f64, f64)>)> = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(id) = line.strip_prefix("36h11_id:_") {
            truth.push((id.parse().unwrap(), Vec::new()));
        } else if let Some((_, c)) = truth.last_mut() {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            assert_eq!(v.len(), 2, "row {line:?}");
            c.push((v[1], v[0]));
        }
    }
    assert_eq!(truth.len(), 12);
    assert!(truth.iter().all(|(_, c)| c.len() == 4));
    let img = image::open(dir.join("AprilTag.pgm")).unwrap().to_luma8();
    let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
    for (decimate, max_allowed_px) in [(1.0f32, 0.1), (2.0, 0.35)] {
        let mut det = TagDetector::new(TagFamily::Tag36h11).unwrap();
        det.set_decimate(decimate).unwrap();
        let tags = det.detect(&view).unwrap();
        let mut err_px = Vec::new();
        let mut err_raw_px = Vec::new();
        // Sums of (file − edge fit) and (ours − edge fit), per axis.
        let (mut file_off, mut ours_off) = ([0.0f64; 2], [0.0f64; 2]);
        for (id, corners) in &truth {
            let t = tags
                .iter()
                .find(|t| t.id == *id)
                .unwrap_or_else(|| panic!("decimate {decimate}: id {id} not found"));
            let fit = edge_fit_corners(&img, &t.corners);
            for ((c, &(u, v)), f) in t.corners.iter().zip(corners).zip(&fit) {
                err_px.push((c.u_px - (u - 0.5)).hypot(c.v_px - (v - 0.5)));
                err_raw_px.push((c.u_px - u).hypot(c.v_px - v));
                file_off[0] += u - f.u_px;
                file_off[1] += v - f.v_px;
                ours_off[0] += c.u_px - f.u_px;
                ours_off[1] += c.v_px - f.v_px;
            }
        }
        let n = err_px.len() as f64;
        let (file_off, ours_off) = (file_off.map(|s| s / n), ours_off.map(|s| s / n));
        let (median, max) = median_max(&mut err_px);
        let (median_raw, max_raw) = median_max(&mut err_raw_px);
        println!(
            "ViSP AprilTag.pgm decimate {decimate}: corners − (file − ½): median {median:.4} px, \
             max {max:.4} px (against the file as is: median {median_raw:.3}, max {max_raw:.3}); \
             mean offset from our edge fits: file ({:.3}, {:.3}) px, ours ({:.3}, {:.3}) px",
            file_off[0], file_off[1], ours_off[0], ours_off[1]
        );
        assert!(
            max < max_allowed_px,
            "decimate {decimate}: worst corner {max} px"
        );
        assert!(
            file_off.iter().all(|o| (o - 0.5).abs() < 0.1),
            "decimate {decimate}: the file is not at +½ px: {file_off:?}"
        );
        assert!(
            ours_off.iter().all(|o| o.abs() < 0.1),
            "decimate {decimate}: our corners are off the edge fits: {ours_off:?}"
        );
    }
}

/// Median and largest of some errors.
fn median_max(e: &mut [f64]) -> (f64, f64) {
    e.sort_by(f64::total_cmp);
    (e[e.len() / 2], e[e.len() - 1])
}

/// Bilinear grey level at `(u, v)`, pixel centres at integer coordinates (inside the image).
fn grey_at(img: &image::GrayImage, u: f64, v: f64) -> f64 {
    let (u0, v0) = (u.floor(), v.floor());
    let (a, b) = (u - u0, v - v0);
    let g = |du: f64, dv: f64| f64::from(img.get_pixel((u0 + du) as u32, (v0 + dv) as u32)[0]);
    (1.0 - a) * (1.0 - b) * g(0.0, 0.0)
        + a * (1.0 - b) * g(1.0, 0.0)
        + (1.0 - a) * b * g(0.0, 1.0)
        + a * b * g(1.0, 1.0)
}

/// The corners of a dark tag border on a light surround, measured independently of the library:
/// near each side of the quad `corners`, 30 profiles along the outward normal (±2.5 px, 0.05 px
/// steps) give the 50 % crossing between the dark and light ends, a total least-squares line goes
/// through them, and neighbouring lines meet at the corners (pixel centres at integer
/// coordinates, same order as `corners`).
fn edge_fit_corners(img: &image::GrayImage, corners: &[ImagePoint; 4]) -> [ImagePoint; 4] {
    let cu = corners.iter().map(|p| p.u_px).sum::<f64>() / 4.0;
    let cv = corners.iter().map(|p| p.v_px).sum::<f64>() / 4.0;
    // (point on the line, unit direction) per side.
    let mut lines = [([0.0f64; 2], [0.0f64; 2]); 4];
    for (side, line) in lines.iter_mut().enumerate() {
        let (a, b) = (corners[side], corners[(side + 1) % 4]);
        let (du, dv) = (b.u_px - a.u_px, b.v_px - a.v_px);
        let len = du.hypot(dv);
        let (mut nu, mut nv) = (-dv / len, du / len);
        if nu * ((a.u_px + b.u_px) / 2.0 - cu) + nv * ((a.v_px + b.v_px) / 2.0 - cv) < 0.0 {
            (nu, nv) = (-nu, -nv);
        }
        let mut pts = Vec::new();
        for s in 0..30 {
            let t = 0.2 + 0.6 * f64::from(s) / 29.0;
            let (pu, pv) = (a.u_px + t * du, a.v_px + t * dv);
            let d: Vec<f64> = (0..=100).map(|k| -2.5 + 0.05 * f64::from(k)).collect();
            let g: Vec<f64> = d
                .iter()
                .map(|d| grey_at(img, pu + d * nu, pv + d * nv))
                .collect();
            let dark = g[..20].iter().copied().fold(f64::MAX, f64::min);
            let light = g[81..].iter().copied().fold(f64::MIN, f64::max);
            let mid = 0.5 * (dark + light);
            if let Some(k) = (0..100).find(|&k| g[k] < mid && g[k + 1] >= mid) {
                let x = d[k] + 0.05 * (mid - g[k]) / (g[k + 1] - g[k]);
                pts.push([pu + x * nu, pv + x * nv]);
            }
        }
        assert!(pts.len() >= 20, "side {side}: {} edge points", pts.len());
        let n = pts.len() as f64;
        let m = [
            pts.iter().map(|p| p[0]).sum::<f64>() / n,
            pts.iter().map(|p| p[1]).sum::<f64>() / n,
        ];
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in &pts {
            let (x, y) = (p[0] - m[0], p[1] - m[1]);
            sxx += x * x;
            sxy += x * y;
            syy += y * y;
        }
        let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        *line = (m, [th.cos(), th.sin()]);
    }
    let mut out = [ImagePoint::new(0.0, 0.0); 4];
    for (i, c) in out.iter_mut().enumerate() {
        // Corner i joins side i − 1 and side i: p + s dp = q + t dq.
        let ((p, dp), (q, dq)) = (lines[(i + 3) % 4], lines[i]);
        let det = dq[0] * dp[1] - dp[0] * dq[1];
        let s = ((q[1] - p[1]) * dq[0] - (q[0] - p[0]) * dq[1]) / det;
        *c = ImagePoint::new(p[0] + s * dp[0], p[1] + s * dp[1]);
    }
    out
}
