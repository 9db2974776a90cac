//! `vservo calib intrinsics | stereo | hand-eye | hand-eye-sim`: camera calibration from image
//! files (calib's OpenCV routines), results as ROS `camera_info` YAML and pose YAML files, with a
//! progress bar and a PNG report (every view with its detected points, per-view RMS bars).

use anyhow::{anyhow, bail, Context, Result};
use image::{GrayImage, Rgb, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::sync::Once;
use vservo_calib::opencv::{
    calibrate_hand_eye, calibrate_intrinsics, calibrate_stereo, target_pose, DetectOptions,
    GrayView, HandEyeCalibration, HandEyeMethod, HandEyeSetup, IntrinsicsCalibration,
    IntrinsicsOptions, Pattern, StereoCalibration, StereoOptions, TargetDetector, ViewInput,
};
use vservo_calib::{pose_distance, Camera, CameraInfo};

/// The image files matching a glob, sorted by name; fails when none match.
pub fn expand_glob(pattern: &str) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = glob::glob(pattern)
        .with_context(|| format!("image glob `{pattern}`"))?
        .filter_map(|p| p.ok())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("image glob `{pattern}` matches no file");
    }
    Ok(files)
}

fn progress(n: usize, show: bool, what: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(n as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {wide_msg}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

/// Read the images and detect the pattern in each (grey images are kept for the report).
pub fn detect_views(
    files: &[PathBuf],
    pattern: Pattern,
    show_progress: bool,
) -> Result<(Vec<ViewInput>, Vec<GrayImage>)> {
    let mut det = TargetDetector::new(pattern, DetectOptions::default())?;
    let pb = progress(files.len(), show_progress, "detecting");
    let mut views = Vec::with_capacity(files.len());
    let mut images = Vec::with_capacity(files.len());
    for f in files {
        let img = image::open(f)
            .with_context(|| format!("image {}", f.display()))?
            .to_luma8();
        let view = GrayView::new(img.width(), img.height(), img.as_raw())?;
        let detection = det.detect(&view)?;
        views.push(ViewInput {
            name: f.display().to_string(),
            width_px: img.width(),
            height_px: img.height(),
            detection,
        });
        images.push(img);
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok((views, images))
}

/// `vservo calib intrinsics`: calibrate, write the camera_info YAML and the PNG report; with
/// `leave_one_out`, also the cameras calibrated without each used view (stability check).
pub fn cli_intrinsics(
    images_glob: &str,
    pattern: &str,
    out: &Path,
    report: Option<&Path>,
    options: &IntrinsicsOptions,
    leave_one_out: bool,
    show_progress: bool,
) -> Result<(IntrinsicsCalibration, Vec<(String, Camera)>)> {
    let pattern: Pattern = pattern.parse()?;
    let files = expand_glob(images_glob)?;
    let (views, images) = detect_views(&files, pattern, show_progress)?;
    let cal = calibrate_intrinsics(&views, &pattern.to_string(), options)?;
    let name = out
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "camera".into());
    CameraInfo {
        camera_name: name,
        camera: cal.camera.clone(),
    }
    .save(out)?;
    let report = report
        .map(Path::to_path_buf)
        .unwrap_or_else(|| out.with_extension("png"));
    write_report(&report, &views, &images, &cal)
        .with_context(|| format!("report {}", report.display()))?;
    let loo = if leave_one_out {
        vservo_calib::opencv::leave_one_out(&views, &cal, options)?
    } else {
        Vec::new()
    };
    Ok((cal, loo))
}

/// The leave-one-out cameras and the spread of fx, fy (%) and cx, cy (px) around the full
/// calibration.
pub fn leave_one_out_summary(cal: &IntrinsicsCalibration, loo: &[(String, Camera)]) -> String {
    let c = &cal.camera;
    let mut s = String::new();
    let (mut fx, mut fy, mut cx, mut cy) = (
        (f64::INFINITY, f64::NEG_INFINITY),
        (f64::INFINITY, f64::NEG_INFINITY),
        (f64::INFINITY, f64::NEG_INFINITY),
        (f64::INFINITY, f64::NEG_INFINITY),
    );
    let upd = |r: &mut (f64, f64), v: f64| {
        r.0 = r.0.min(v);
        r.1 = r.1.max(v);
    };
    for (name, l) in loo {
        s += &format!(
            "  without {name}: fx {:.3} fy {:.3} cx {:.3} cy {:.3}\n",
            l.fx_px, l.fy_px, l.cx_px, l.cy_px
        );
        upd(&mut fx, 100.0 * (l.fx_px / c.fx_px - 1.0));
        upd(&mut fy, 100.0 * (l.fy_px / c.fy_px - 1.0));
        upd(&mut cx, l.cx_px - c.cx_px);
        upd(&mut cy, l.cy_px - c.cy_px);
    }
    s += &format!(
        "leave-one-out spread: fx {:+.2}..{:+.2} %, fy {:+.2}..{:+.2} %, cx {:+.2}..{:+.2} px, cy {:+.2}..{:+.2} px",
        fx.0, fx.1, fy.0, fy.1, cx.0, cx.1, cy.0, cy.1
    );
    s
}

/// One line per view and the result, for the terminal.
pub fn summary(cal: &IntrinsicsCalibration) -> String {
    let mut s = String::new();
    for v in &cal.views {
        match &v.status {
            Ok(r) => s += &format!("  {}: RMS {r:.3} px\n", v.name),
            Err(e) => s += &format!("  {}: rejected: {e}\n", v.name),
        }
    }
    let c = &cal.camera;
    let d = &c.distortion;
    s += &format!(
        "fx {:.3} fy {:.3} cx {:.3} cy {:.3} k1 {:.5} k2 {:.5} p1 {:.5} p2 {:.5} k3 {:.5}; {} of {} views, RMS {:.4} px",
        c.fx_px, c.fy_px, c.cx_px, c.cy_px, d.k1, d.k2, d.p1, d.p2, d.k3,
        cal.used_views(), cal.views.len(), cal.rms_px
    );
    s
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];
static FONT: Once = Once::new();

fn font_ok() -> bool {
    FONT.call_once(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    break;
                }
            }
        }
    });
    FONT_PATHS.iter().any(|p| Path::new(p).exists())
}

/// The PNG report: a grid of the views (scaled to 320 px wide) with the detected points as small
/// crosses (green: used view, red: rejected), then a bar chart of the per-view RMS.
pub fn write_report(
    path: &Path,
    views: &[ViewInput],
    images: &[GrayImage],
    cal: &IntrinsicsCalibration,
) -> Result<()> {
    let thumb_w = 320u32;
    let cols = 4u32.min(views.len().max(1) as u32);
    let (iw, ih) = images
        .first()
        .map(|i| i.dimensions())
        .ok_or_else(|| anyhow!("no views"))?;
    let scale = thumb_w as f64 / iw as f64;
    let thumb_h = (ih as f64 * scale).round().max(1.0) as u32;
    let rows = (views.len() as u32).div_ceil(cols);
    let chart_h = 320u32;
    let (w, h) = (cols * (thumb_w + 8) + 8, rows * (thumb_h + 8) + 8 + chart_h);
    let mut canvas = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    for (k, (v, img)) in views.iter().zip(images).enumerate() {
        let (x0, y0) = (
            8 + (k as u32 % cols) * (thumb_w + 8),
            8 + (k as u32 / cols) * (thumb_h + 8),
        );
        let small =
            image::imageops::resize(img, thumb_w, thumb_h, image::imageops::FilterType::Triangle);
        for (x, y, p) in small.enumerate_pixels() {
            canvas.put_pixel(x0 + x, y0 + y, Rgb([p.0[0]; 3]));
        }
        let used = cal.views.get(k).is_some_and(|r| r.status.is_ok());
        let colour = if used {
            Rgb([0, 200, 0])
        } else {
            Rgb([230, 0, 0])
        };
        if let Some(d) = &v.detection {
            for p in &d.image_points {
                let (cx, cy) = (x0 as f64 + p.u_px * scale, y0 as f64 + p.v_px * scale);
                for t in -2i64..=2 {
                    put(&mut canvas, cx as i64 + t, cy as i64, colour);
                    put(&mut canvas, cx as i64, cy as i64 + t, colour);
                }
            }
        }
        if !used {
            // A red frame around rejected views.
            for x in 0..thumb_w {
                for dy in [0, thumb_h - 1] {
                    put(&mut canvas, (x0 + x) as i64, (y0 + dy) as i64, colour);
                }
            }
            for y in 0..thumb_h {
                for dx in [0, thumb_w - 1] {
                    put(&mut canvas, (x0 + dx) as i64, (y0 + y) as i64, colour);
                }
            }
        }
    }
    if font_ok() {
        let mut buf = canvas.into_raw();
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let (_, chart_area) = root.split_vertically(h - chart_h);
            let rms: Vec<f64> = cal
                .views
                .iter()
                .map(|v| v.status.as_ref().copied().unwrap_or(0.0))
                .collect();
            let ymax = rms.iter().copied().fold(0.0f64, f64::max).max(1e-3) * 1.2;
            let mut chart = ChartBuilder::on(&chart_area)
                .caption(
                    format!(
                        "per-view reprojection RMS (px); total {:.4} px, {} of {} views",
                        cal.rms_px,
                        cal.used_views(),
                        cal.views.len()
                    ),
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(-0.5..rms.len() as f64 - 0.5, 0.0..ymax)
                .map_err(|e| anyhow!("chart: {e}"))?;
            chart
                .configure_mesh()
                .x_desc("view (input order)")
                .x_labels(rms.len().min(30))
                .x_label_formatter(&|x| format!("{x:.0}"))
                .disable_x_mesh()
                .y_max_light_lines(1)
                .draw()
                .map_err(|e| anyhow!("chart: {e}"))?;
            chart
                .draw_series(rms.iter().enumerate().map(|(k, r)| {
                    let style = if cal.views[k].status.is_ok() {
                        RGBColor(31, 119, 180).filled()
                    } else {
                        RGBColor(214, 39, 40).filled()
                    };
                    Rectangle::new([(k as f64 - 0.35, 0.0), (k as f64 + 0.35, *r)], style)
                }))
                .map_err(|e| anyhow!("chart: {e}"))?;
            root.present().map_err(|e| anyhow!("report: {e}"))?;
        }
        canvas = RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("report buffer"))?;
    }
    canvas
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// YAML of a pose: translation (m), quaternion `[x, y, z, w]`, rotation vector (rad) and the
/// 4×4 matrix row-major.
fn pose_yaml(name: &str, p: &Isometry3<f64>) -> String {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    let r = p.rotation.scaled_axis();
    let m = p.to_homogeneous();
    let rows: Vec<String> = (0..4)
        .map(|i| {
            format!(
                "{:?}, {:?}, {:?}, {:?}",
                m[(i, 0)],
                m[(i, 1)],
                m[(i, 2)],
                m[(i, 3)]
            )
        })
        .collect();
    format!(
        "{name}:\n  translation_m: [{:?}, {:?}, {:?}]\n  quaternion_xyzw: [{:?}, {:?}, {:?}, {:?}]\n  rotation_vector_rad: [{:?}, {:?}, {:?}]\n  matrix: [{}]\n",
        t.x, t.y, t.z, q.x, q.y, q.z, q.w, r.x, r.y, r.z, rows.join(", ")
    )
}

/// `vservo calib stereo`: both cameras' camera_info files next to `out` (`<stem>_left.yaml`,
/// `<stem>_right.yaml`) and `out` with `right_from_left`.
pub fn cli_stereo(
    left_glob: &str,
    right_glob: &str,
    pattern: &str,
    out: &Path,
    options: &StereoOptions,
    show_progress: bool,
) -> Result<StereoCalibration> {
    let pattern: Pattern = pattern.parse()?;
    let lf = expand_glob(left_glob)?;
    let rf = expand_glob(right_glob)?;
    let (lv, _) = detect_views(&lf, pattern, show_progress)?;
    let (rv, _) = detect_views(&rf, pattern, show_progress)?;
    let cal = calibrate_stereo(&lv, &rv, &pattern.to_string(), options)?;
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "stereo".into());
    for (side, cam) in [("left", &cal.left), ("right", &cal.right)] {
        let p = out.with_file_name(format!("{stem}_{side}.yaml"));
        CameraInfo {
            camera_name: format!("{stem}_{side}"),
            camera: cam.clone(),
        }
        .save(&p)?;
    }
    let text = format!(
        "# vservo calib stereo: X_right = right_from_left * X_left\npattern: {pattern:?}\npairs: {}\nrms_px: {:?}\nbaseline_m: {:?}\n{}",
        cal.pairs.len(),
        cal.rms_px,
        cal.right_from_left.inverse().translation.vector.norm(),
        pose_yaml("right_from_left", &cal.right_from_left)
    );
    std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(cal)
}

/// Robot poses `base_from_gripper` from a CSV with header
/// `image,x_m,y_m,z_m,rx_rad,ry_rad,rz_rad` (translation and rotation vector); `image` is the
/// file name of the view taken at that pose.
pub fn read_robot_poses(path: &Path) -> Result<Vec<(String, Isometry3<f64>)>> {
    let mut rd =
        csv::Reader::from_path(path).with_context(|| format!("robot poses {}", path.display()))?;
    let headers = rd.headers()?.clone();
    let want = ["image", "x_m", "y_m", "z_m", "rx_rad", "ry_rad", "rz_rad"];
    let idx: Vec<usize> = want
        .iter()
        .map(|w| {
            headers.iter().position(|h| h.trim() == *w).ok_or_else(|| {
                anyhow!(
                    "robot poses {}: missing column `{w}` (header image,x_m,y_m,z_m,rx_rad,ry_rad,rz_rad)",
                    path.display()
                )
            })
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for (line, rec) in rd.records().enumerate() {
        let rec = rec.with_context(|| format!("robot poses {}", path.display()))?;
        let mut v = [0.0f64; 6];
        for k in 0..6 {
            let s = rec.get(idx[k + 1]).unwrap_or("").trim();
            v[k] = s
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .ok_or_else(|| {
                    anyhow!(
                        "robot poses {} row {}: `{}` = `{s}` is not a finite number",
                        path.display(),
                        line + 2,
                        want[k + 1]
                    )
                })?;
        }
        let image = rec.get(idx[0]).unwrap_or("").trim().to_string();
        out.push((
            image,
            Isometry3::from_parts(
                Translation3::new(v[0], v[1], v[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5])),
            ),
        ));
    }
    Ok(out)
}

/// `vservo calib hand-eye`: target poses from the images (solvePnP with the given intrinsics),
/// robot poses from the CSV (matched by file name), hand-eye YAML out.
#[allow(clippy::too_many_arguments)]
pub fn cli_hand_eye(
    poses_csv: &Path,
    images_glob: &str,
    pattern: &str,
    intrinsics: &Path,
    setup: HandEyeSetup,
    method: HandEyeMethod,
    out: &Path,
    show_progress: bool,
) -> Result<HandEyeCalibration> {
    let pattern: Pattern = pattern.parse()?;
    let camera = CameraInfo::load(intrinsics)?.camera;
    let robot = read_robot_poses(poses_csv)?;
    let files = expand_glob(images_glob)?;
    let (views, _) = detect_views(&files, pattern, show_progress)?;
    let mut m = Vec::new();
    let mut c = Vec::new();
    let mut skipped = Vec::new();
    for (f, v) in files.iter().zip(&views) {
        let fname = f
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let pose = robot
            .iter()
            .find(|(img, _)| *img == fname || Path::new(img) == f.as_path())
            .map(|(_, p)| *p)
            .ok_or_else(|| {
                anyhow!(
                    "robot poses {}: no row for image {fname}",
                    poses_csv.display()
                )
            })?;
        let target = match &v.detection {
            Some(d) => target_pose(&camera, d)?,
            None => None,
        };
        match target {
            Some(t) => {
                m.push(pose);
                c.push(t);
            }
            None => skipped.push(fname),
        }
    }
    if !skipped.is_empty() {
        eprintln!("pattern not found in {}", skipped.join(", "));
    }
    if m.is_empty() {
        bail!(
            "pattern {pattern} not found in any image: {}",
            skipped.join(", ")
        );
    }
    let cal = calibrate_hand_eye(&m, &c, setup, method)?;
    let (name, holder) = match setup {
        HandEyeSetup::EyeInHand => ("gripper_from_cam", "base_from_target"),
        HandEyeSetup::EyeToHand => ("base_from_cam", "gripper_from_target"),
    };
    let text = format!(
        "# vservo calib hand-eye\nsetup: {}\nmethod: {}\nviews: {}\ntarget_spread_m: {:?}\ntarget_spread_deg: {:?}\n{}{}",
        match setup {
            HandEyeSetup::EyeInHand => "eye-in-hand",
            HandEyeSetup::EyeToHand => "eye-to-hand",
        },
        method,
        m.len(),
        cal.target_spread_m,
        cal.target_spread_deg,
        pose_yaml(name, &cal.mount_from_cam),
        pose_yaml(holder, &cal.holder_from_target)
    );
    std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))?;
    Ok(cal)
}

/// Synthetic hand-eye data: robot poses, target poses, and the truth.
#[derive(Debug, Clone)]
pub struct HandEyeSample {
    /// `base_from_gripper` per view.
    pub base_from_gripper: Vec<Isometry3<f64>>,
    /// `cam_from_target` per view.
    pub cam_from_target: Vec<Isometry3<f64>>,
    /// The true `gripper_from_cam` (eye-in-hand) or `base_from_cam` (eye-to-hand).
    pub mount_from_cam: Isometry3<f64>,
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller from two uniforms (deterministic for a seed).
    let u1: f64 = rng.gen_range(1e-12..1.0);
    let u2: f64 = rng.gen_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn perturb(
    p: &Isometry3<f64>,
    sigma_m: f64,
    sigma_deg: f64,
    rng: &mut ChaCha8Rng,
) -> Isometry3<f64> {
    let dt = Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * sigma_m;
    let dr = Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * sigma_deg.to_radians();
    Isometry3::from_parts(
        Translation3::from(p.translation.vector + dt),
        UnitQuaternion::from_scaled_axis(dr) * p.rotation,
    )
}

/// `n` synthetic views of a hand-eye setup: the camera looks at the target from 0.35-0.55 m in
/// directions up to 35° off the target normal, with random roll (eye-in-hand); or the gripper
/// carries the target through a 0.3 m box in front of the fixed camera, turned up to 35° about
/// random axes (eye-to-hand). Gaussian noise of `sigma_m` per axis and `sigma_deg` per axis
/// (small rotation vector) on both the robot poses and the target poses.
pub fn synthetic_hand_eye(
    setup: HandEyeSetup,
    n: usize,
    seed: u64,
    sigma_m: f64,
    sigma_deg: f64,
) -> HandEyeSample {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rv = |rng: &mut ChaCha8Rng, max_deg: f64| {
        Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ) * max_deg.to_radians()
    };
    let mut base_from_gripper = Vec::with_capacity(n);
    let mut cam_from_target = Vec::with_capacity(n);
    let mount_from_cam;
    match setup {
        HandEyeSetup::EyeInHand => {
            let x = Isometry3::from_parts(
                Translation3::new(0.045, -0.032, 0.11),
                UnitQuaternion::from_euler_angles(0.05, -0.12, 1.571),
            );
            mount_from_cam = x;
            // Target on the table, facing up (its z into the table).
            let base_from_target = Isometry3::from_parts(
                Translation3::new(0.6, 0.05, 0.0),
                UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3),
            );
            for _ in 0..n {
                // Camera on a sphere cap above the target, looking at it, random roll.
                let tilt = rng.gen_range(0.0..35.0f64).to_radians();
                let az = rng.gen_range(0.0..360.0f64).to_radians();
                let roll = rng.gen_range(-60.0..60.0f64).to_radians();
                let dist = rng.gen_range(0.35..0.55);
                // In the target frame the camera sits at -z (the printed side), looking along +z.
                let target_from_cam =
                    UnitQuaternion::from_euler_angles(tilt * az.cos(), tilt * az.sin(), roll);
                let t =
                    target_from_cam * Vector3::new(0.0, 0.0, -dist) + Vector3::new(0.04, 0.03, 0.0);
                let tfc = Isometry3::from_parts(Translation3::from(t), target_from_cam);
                let base_from_cam = base_from_target * tfc;
                base_from_gripper.push(base_from_cam * x.inverse());
                cam_from_target.push(tfc.inverse());
            }
        }
        HandEyeSetup::EyeToHand => {
            let base_from_cam = Isometry3::from_parts(
                Translation3::new(1.2, 0.3, 0.7),
                UnitQuaternion::from_euler_angles(-2.2, 0.1, 1.9),
            );
            mount_from_cam = base_from_cam;
            let gripper_from_target = Isometry3::from_parts(
                Translation3::new(0.0, 0.02, 0.08),
                UnitQuaternion::from_euler_angles(0.0, 0.2, 0.1),
            );
            // A workspace point 0.6 m in front of the camera.
            let centre = base_from_cam * nalgebra::Point3::new(0.0, 0.0, 0.6);
            // Gripper orientation that shows the target to the camera.
            let cam_from_target0 = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0);
            let base_from_gripper0_rot =
                base_from_cam.rotation * cam_from_target0 * gripper_from_target.rotation.inverse();
            for _ in 0..n {
                let rot =
                    UnitQuaternion::from_scaled_axis(rv(&mut rng, 35.0)) * base_from_gripper0_rot;
                let t = centre.coords + rv(&mut rng, 1.0).map(|x| x.to_degrees() * 0.15);
                let bfg = Isometry3::from_parts(Translation3::from(t), rot);
                base_from_gripper.push(bfg);
                cam_from_target.push(base_from_cam.inverse() * bfg * gripper_from_target);
            }
        }
    }
    if sigma_m > 0.0 || sigma_deg > 0.0 {
        for p in base_from_gripper
            .iter_mut()
            .chain(cam_from_target.iter_mut())
        {
            *p = perturb(p, sigma_m, sigma_deg, &mut rng);
        }
    }
    HandEyeSample {
        base_from_gripper,
        cam_from_target,
        mount_from_cam,
    }
}

/// `vservo calib hand-eye-sim`: a Markdown table of the hand-eye errors (mean and max over
/// `trials`) for every setup, method and noise level.
pub fn cli_hand_eye_sim(trials: usize, views: usize, seed: u64) -> Result<String> {
    let levels = [(0.0, 0.0), (0.1e-3, 0.05), (0.5e-3, 0.1), (1e-3, 0.2)];
    let mut s = String::from(
        "| setup | method | noise (mm / deg) | mean err (mm) | max err (mm) | mean err (deg) | max err (deg) |\n|---|---|---|---|---|---|---|\n",
    );
    for setup in [HandEyeSetup::EyeInHand, HandEyeSetup::EyeToHand] {
        for method in HandEyeMethod::ALL {
            for (sm, sd) in levels {
                let (mut et, mut er, mut mt, mut mr) = (0.0, 0.0, 0.0f64, 0.0f64);
                for k in 0..trials {
                    let d = synthetic_hand_eye(setup, views, seed + k as u64, sm, sd);
                    let cal = calibrate_hand_eye(
                        &d.base_from_gripper,
                        &d.cam_from_target,
                        setup,
                        method,
                    )?;
                    let (t, r) = pose_distance(&cal.mount_from_cam, &d.mount_from_cam);
                    et += t;
                    er += r;
                    mt = mt.max(t);
                    mr = mr.max(r);
                }
                let n = trials.max(1) as f64;
                s += &format!(
                    "| {} | {} | {:.1} / {:.2} | {:.3} | {:.3} | {:.4} | {:.4} |\n",
                    match setup {
                        HandEyeSetup::EyeInHand => "eye-in-hand",
                        HandEyeSetup::EyeToHand => "eye-to-hand",
                    },
                    method,
                    sm * 1e3,
                    sd,
                    et / n * 1e3,
                    mt * 1e3,
                    er / n,
                    mr
                );
            }
        }
    }
    Ok(s)
}

/// `vservo calib ...` arguments.
#[derive(clap::Args, Debug)]
pub struct CalibArgs {
    /// What to calibrate.
    #[command(subcommand)]
    pub command: CalibCommand,
}

/// The calibrations.
#[derive(clap::Subcommand, Debug)]
pub enum CalibCommand {
    /// Intrinsics and distortion of one camera from views of a planar target; writes a ROS
    /// camera_info YAML and a PNG report (views with detections, per-view RMS).
    Intrinsics {
        /// Images, a glob (quote it): 'calib/*.png'.
        #[arg(long)]
        images: String,
        /// chessboard:COLSxROWS:SQUARE_M | circles:COLSxROWS:SPACING_M |
        /// acircles:COLSxROWS:SPACING_M | apriltag-grid:COLSxROWS:TAG_M:SPACING_M[:FAMILY[:START_ID]]
        #[arg(long)]
        pattern: String,
        /// camera_info YAML to write.
        #[arg(long)]
        out: PathBuf,
        /// PNG report (default: OUT with extension .png).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Keep k3 at zero (few views, narrow lenses).
        #[arg(long)]
        fix_k3: bool,
        /// Fewest usable views.
        #[arg(long, default_value_t = 3)]
        min_views: usize,
        /// Also calibrate without each used view and print the spread of the intrinsics.
        #[arg(long)]
        leave_one_out: bool,
    },
    /// A synchronised camera pair: both camera_info files (OUT_left.yaml, OUT_right.yaml) and
    /// right_from_left in OUT.
    Stereo {
        /// Left images, a glob; sorted names pair up with the right ones.
        #[arg(long)]
        left: String,
        /// Right images, a glob.
        #[arg(long)]
        right: String,
        /// Target pattern (as for `intrinsics`).
        #[arg(long)]
        pattern: String,
        /// YAML with right_from_left.
        #[arg(long)]
        out: PathBuf,
        /// Refine the intrinsics in the stereo optimisation instead of keeping the
        /// single-camera ones.
        #[arg(long)]
        refine_intrinsics: bool,
        /// Keep k3 at zero.
        #[arg(long)]
        fix_k3: bool,
    },
    /// Hand-eye: gripper_from_cam (eye-in-hand) or base_from_cam (--eye-to-hand).
    HandEye {
        /// Robot poses base_from_gripper, CSV image,x_m,y_m,z_m,rx_rad,ry_rad,rz_rad.
        #[arg(long)]
        poses: PathBuf,
        /// Images, a glob; matched to the CSV rows by file name.
        #[arg(long)]
        images: String,
        /// Target pattern (an AprilTag or asymmetric grid: no 180 deg ambiguity).
        #[arg(long)]
        pattern: String,
        /// camera_info YAML of the camera.
        #[arg(long)]
        intrinsics: PathBuf,
        /// The camera is fixed and the gripper holds the target.
        #[arg(long)]
        eye_to_hand: bool,
        /// tsai | park | horaud | andreff | daniilidis.
        #[arg(long, default_value = "tsai")]
        method: String,
        /// YAML to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Hand-eye on synthetic poses: a Markdown table of errors per setup, method and noise level.
    HandEyeSim {
        /// Trials per cell.
        #[arg(long, default_value_t = 50)]
        trials: usize,
        /// Views per trial.
        #[arg(long, default_value_t = 15)]
        views: usize,
        /// Seed of the first trial.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Run `vservo calib ...`.
pub fn run_cli(args: CalibArgs) -> Result<()> {
    let show = std::io::IsTerminal::is_terminal(&std::io::stderr());
    match args.command {
        CalibCommand::Intrinsics {
            images,
            pattern,
            out,
            report,
            fix_k3,
            min_views,
            leave_one_out,
        } => {
            let opts = IntrinsicsOptions {
                fix_k3,
                min_views,
                ..IntrinsicsOptions::default()
            };
            let (cal, loo) = cli_intrinsics(
                &images,
                &pattern,
                &out,
                report.as_deref(),
                &opts,
                leave_one_out,
                show,
            )
            .context("calib intrinsics")?;
            println!("{}", summary(&cal));
            if leave_one_out {
                println!("{}", leave_one_out_summary(&cal, &loo));
            }
            println!("-> {}", out.display());
        }
        CalibCommand::Stereo {
            left,
            right,
            pattern,
            out,
            refine_intrinsics,
            fix_k3,
        } => {
            let opts = StereoOptions {
                intrinsics: IntrinsicsOptions {
                    fix_k3,
                    ..IntrinsicsOptions::default()
                },
                fix_intrinsics: !refine_intrinsics,
            };
            let cal =
                cli_stereo(&left, &right, &pattern, &out, &opts, show).context("calib stereo")?;
            let t = cal.right_from_left.translation.vector;
            println!(
                "{} pairs, RMS {:.4} px, right_from_left t = ({:.5}, {:.5}, {:.5}) m, rotation {:.4} deg -> {}",
                cal.pairs.len(),
                cal.rms_px,
                t.x,
                t.y,
                t.z,
                cal.right_from_left.rotation.angle().to_degrees(),
                out.display()
            );
        }
        CalibCommand::HandEye {
            poses,
            images,
            pattern,
            intrinsics,
            eye_to_hand,
            method,
            out,
        } => {
            let method: HandEyeMethod = method.parse()?;
            let setup = if eye_to_hand {
                HandEyeSetup::EyeToHand
            } else {
                HandEyeSetup::EyeInHand
            };
            let cal = cli_hand_eye(
                &poses,
                &images,
                &pattern,
                &intrinsics,
                setup,
                method,
                &out,
                show,
            )
            .context("calib hand-eye")?;
            let t = cal.mount_from_cam.translation.vector;
            println!(
                "{} {}: t = ({:.5}, {:.5}, {:.5}) m, target spread {:.3} mm / {:.3} deg -> {}",
                if eye_to_hand {
                    "base_from_cam"
                } else {
                    "gripper_from_cam"
                },
                method,
                t.x,
                t.y,
                t.z,
                cal.target_spread_m * 1e3,
                cal.target_spread_deg,
                out.display()
            );
        }
        CalibCommand::HandEyeSim {
            trials,
            views,
            seed,
        } => print!("{}", cli_hand_eye_sim(trials, views, seed)?),
    }
    Ok(())
}
