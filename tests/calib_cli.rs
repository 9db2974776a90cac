//! `vservo calib ...` and `vservo detect-tags` on rendered images written to a temporary folder.

use assert_cmd::Command;
use image::GrayImage;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use std::path::Path;
use vservo::cli::calib::synthetic_hand_eye;
use vservo_calib::opencv::{tag_bit_image, HandEyeSetup, TagFamily};
use vservo_calib::{pose_distance, Camera, CameraInfo, Distortion, Pattern};
use vservo_datasets::{
    calibration_poses, project_features, render_target, PrintedSheet, TargetRenderOptions,
};

fn vservo() -> Command {
    Command::cargo_bin("vservo").unwrap()
}

fn camera() -> Camera {
    Camera::new(605.0, 602.0, 322.0, 241.0, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.12,
            k2: 0.04,
            p1: 0.0004,
            p2: -0.0003,
            k3: 0.0,
        })
}

fn render(layout: &Pattern, cam: &Camera, pose: &Isometry3<f64>, seed: u64) -> GrayImage {
    let opts = TargetRenderOptions {
        noise_sigma_grey: 1.0,
        seed,
        ..TargetRenderOptions::default()
    };
    render_target(layout, cam, pose, &opts).unwrap()
}

fn tag_grid(family: TagFamily, cols: u32, rows: u32, tag_m: f64, spacing_m: f64) -> Pattern {
    Pattern::AprilTagGrid {
        cols,
        rows,
        tag_m,
        spacing_m,
        family,
        start_id: 0,
    }
}

fn stderr_line(out: &std::process::Output) -> String {
    let e = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(e.trim_end().lines().count(), 1, "not one line: {e}");
    e.trim_end().to_string()
}

#[test]
fn calib_intrinsics_writes_camera_info_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let cam = camera();
    let layout = Pattern::Chessboard {
        cols: 9,
        rows: 6,
        square_m: 0.025,
    };
    for (k, p) in calibration_poses(&layout, &cam, 12, 4, 8.0)
        .unwrap()
        .iter()
        .enumerate()
    {
        render(&layout, &cam, p, k as u64)
            .save(dir.path().join(format!("view{k:02}.png")))
            .unwrap();
    }
    // A view without the board is reported and dropped, not fatal.
    GrayImage::from_pixel(640, 480, image::Luma([128]))
        .save(dir.path().join("view99.png"))
        .unwrap();
    let out = dir.path().join("camera.yaml");
    let glob = format!("{}/view*.png", dir.path().display());
    let o = vservo()
        .args(["calib", "intrinsics", "--images", &glob])
        .args([
            "--pattern",
            "chessboard:9x6:0.025",
            "--leave-one-out",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("  without ").count(), 12, "{stdout}");
    assert!(stdout.contains("leave-one-out spread: fx "), "{stdout}");
    assert!(
        stdout.contains("view99.png: rejected: pattern not found"),
        "{stdout}"
    );
    assert!(stdout.contains("12 of 13 views"), "{stdout}");
    let info = CameraInfo::load(&out).unwrap();
    assert_eq!(info.camera_name, "camera");
    assert!((info.camera.fx_px / cam.fx_px - 1.0).abs() < 0.003);
    assert!((info.camera.cy_px - cam.cy_px).abs() < 1.0);
    let report = image::open(dir.path().join("camera.png")).unwrap();
    assert!(report.width() > 1000 && report.height() > 600);

    // Bad inputs: one line each, naming the input.
    let o = vservo()
        .args(["calib", "intrinsics", "--images", "/nonexistent/*.png"])
        .args(["--pattern", "chessboard:9x6:0.025", "--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("image glob `/nonexistent/*.png` matches no file"));
    let o = vservo()
        .args(["calib", "intrinsics", "--images", &glob])
        .args(["--pattern", "chessboard:9x6", "--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("pattern `chessboard:9x6`: expected 3 fields"));
    let blank = format!("{}/view99.png", dir.path().display());
    let o = vservo()
        .args(["calib", "intrinsics", "--images", &blank])
        .args(["--pattern", "chessboard:9x6:0.025", "--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr_line(&o);
    assert!(
        e.contains("pattern chessboard:9x6:0.025 not found in any image:")
            && e.contains("view99.png"),
        "{e}"
    );
    GrayImage::from_pixel(320, 240, image::Luma([128]))
        .save(dir.path().join("view50.png"))
        .unwrap();
    let o = vservo()
        .args(["calib", "intrinsics", "--images", &glob])
        .args(["--pattern", "chessboard:9x6:0.025", "--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr_line(&o);
    assert!(
        e.contains("inconsistent image sizes:") && e.contains("view50.png is 320x240"),
        "{e}"
    );
    let two = format!("{}/view0[01].png", dir.path().display());
    let o = vservo()
        .args(["calib", "intrinsics", "--images", &two])
        .args(["--pattern", "chessboard:9x6:0.025", "--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("too few views: 2 usable, at least 3 needed"));
}

#[test]
fn calib_stereo_writes_both_cameras_and_the_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let cam = camera();
    let layout = Pattern::AsymmetricCircles {
        cols: 4,
        rows: 9,
        spacing_m: 0.02,
        radius_m: 0.006,
    };
    let right_from_left = Isometry3::from_parts(
        Translation3::new(-0.12, 0.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, -0.02, 0.0),
    );
    let [x0, x1, y0, y1] = layout.sheet_m();
    let corners = [
        Point3::new(x0, y0, 0.0),
        Point3::new(x1, y0, 0.0),
        Point3::new(x1, y1, 0.0),
        Point3::new(x0, y1, 0.0),
    ];
    let poses: Vec<_> = calibration_poses(&layout, &cam, 30, 8, 8.0)
        .unwrap()
        .into_iter()
        .filter(|p| {
            corners.iter().all(|c| {
                cam.project(&(right_from_left * p * c))
                    .is_some_and(|q| cam.contains(&q.pixel, 8.0))
            })
        })
        .take(8)
        .collect();
    assert_eq!(poses.len(), 8);
    for (k, p) in poses.iter().enumerate() {
        render(&layout, &cam, p, 2 * k as u64)
            .save(dir.path().join(format!("l{k}.png")))
            .unwrap();
        render(&layout, &cam, &(right_from_left * p), 2 * k as u64 + 1)
            .save(dir.path().join(format!("r{k}.png")))
            .unwrap();
    }
    let out = dir.path().join("head.yaml");
    let o = vservo()
        .args(["calib", "stereo"])
        .args(["--left", &format!("{}/l*.png", dir.path().display())])
        .args(["--right", &format!("{}/r*.png", dir.path().display())])
        .args(["--pattern", "acircles:4x9:0.02", "--fix-k3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let baseline: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("baseline_m: "))
        .unwrap()
        .parse()
        .unwrap();
    assert!((baseline - 0.12).abs() < 1e-3, "baseline {baseline}");
    let left = CameraInfo::load(dir.path().join("head_left.yaml")).unwrap();
    let right = CameraInfo::load(dir.path().join("head_right.yaml")).unwrap();
    assert!((left.camera.fx_px / cam.fx_px - 1.0).abs() < 0.005);
    assert!((right.camera.fx_px / cam.fx_px - 1.0).abs() < 0.005);
}

fn yaml_vec(text: &str, section: &str, key: &str) -> Vec<f64> {
    let start = text.find(&format!("{section}:")).unwrap();
    let line = text[start..]
        .lines()
        .find_map(|l| l.trim().strip_prefix(&format!("{key}: ")))
        .unwrap();
    line.trim_matches(['[', ']'])
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect()
}

#[test]
fn calib_hand_eye_from_rendered_tag_grid_views() {
    let dir = tempfile::tempdir().unwrap();
    let cam = camera();
    let layout = tag_grid(TagFamily::Tag36h11, 3, 2, 0.03, 0.008);
    let data = synthetic_hand_eye(HandEyeSetup::EyeInHand, 10, 5, 0.0, 0.0);
    let mut csv = String::from("image,x_m,y_m,z_m,rx_rad,ry_rad,rz_rad\n");
    for (k, (m, c)) in data
        .base_from_gripper
        .iter()
        .zip(&data.cam_from_target)
        .enumerate()
    {
        let name = format!("he{k:02}.png");
        assert!(project_features(&layout, &cam, c)
            .iter()
            .all(|p| p.is_some_and(|q| cam.contains(&q, 5.0))));
        render(&layout, &cam, c, k as u64)
            .save(dir.path().join(&name))
            .unwrap();
        let t = m.translation.vector;
        let r = m.rotation.scaled_axis();
        csv += &format!(
            "{name},{:?},{:?},{:?},{:?},{:?},{:?}\n",
            t.x, t.y, t.z, r.x, r.y, r.z
        );
    }
    let poses = dir.path().join("robot_poses.csv");
    std::fs::write(&poses, csv).unwrap();
    let intr = dir.path().join("camera.yaml");
    CameraInfo {
        camera_name: "mobile".into(),
        camera: cam.clone(),
    }
    .save(&intr)
    .unwrap();
    let glob = format!("{}/he*.png", dir.path().display());
    for method in ["tsai", "park", "horaud", "andreff", "daniilidis"] {
        let out = dir.path().join(format!("hand_eye_{method}.yaml"));
        let o = vservo()
            .args(["calib", "hand-eye", "--poses"])
            .arg(&poses)
            .args(["--images", &glob])
            .args(["--pattern", "apriltag-grid:3x2:0.03:0.008", "--intrinsics"])
            .arg(&intr)
            .args(["--method", method, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&out).unwrap();
        let t = yaml_vec(&text, "gripper_from_cam", "translation_m");
        let q = yaml_vec(&text, "gripper_from_cam", "quaternion_xyzw");
        let got = Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
        );
        let (dt, dr) = pose_distance(&got, &data.mount_from_cam);
        println!("hand-eye CLI {method}: {:.3} mm {:.4} deg", dt * 1e3, dr);
        assert!(dt < 3e-3 && dr < 0.3, "{method}: {} mm {dr} deg", dt * 1e3);
    }
    // Degenerate motion through the CLI: the same robot pose for every image.
    let same: String = std::fs::read_to_string(&poses)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k == 0 {
                format!("{l}\n")
            } else {
                format!("he{:02}.png,0.5,0,0.3,0,0,0.1\n", k - 1)
            }
        })
        .collect();
    std::fs::write(&poses, same).unwrap();
    let o = vservo()
        .args(["calib", "hand-eye", "--poses"])
        .arg(&poses)
        .args(["--images", &glob])
        .args(["--pattern", "apriltag-grid:3x2:0.03:0.008", "--intrinsics"])
        .arg(&intr)
        .args(["--out", "x.yaml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("degenerate hand-eye motion"));
}

#[test]
fn detect_tags_writes_the_csv_for_every_family() {
    let dir = tempfile::tempdir().unwrap();
    let cam = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
    let pose = |layout: &Pattern| {
        Translation3::new(0.0, 0.0, 0.35)
            * UnitQuaternion::from_euler_angles(0.2, -0.1, 0.3)
            * Translation3::from(-layout.centre_m().coords)
    };
    for family in TagFamily::ALL {
        let b = tag_bit_image(family, 0).unwrap();
        let spacing =
            0.03 / b.width_at_border as f64 * ((b.total_width - b.width_at_border) as f64 + 1.0);
        let layout = tag_grid(family, 2, 1, 0.03, spacing.max(0.01));
        let p = pose(&layout);
        let sub = dir.path().join(family.name());
        std::fs::create_dir_all(&sub).unwrap();
        render(&layout, &cam, &p, 1)
            .save(sub.join("a.png"))
            .unwrap();
        let out = sub.join("tags.csv");
        let o = vservo()
            .args([
                "detect-tags",
                "--images",
                &format!("{}/*.png", sub.display()),
            ])
            .args(["--family", family.name(), "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(
            log.contains(&format!("2 {} tags in", family.name())),
            "{log}"
        );
        assert!(log.contains(" ms "), "{log}");
        let text = std::fs::read_to_string(&out).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("image,id,u0,v0,u1,v1,u2,v2,u3,v3"));
        let rows: Vec<Vec<String>> = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        assert_eq!(rows.len(), 2, "{family}");
        let truth = project_features(&layout, &cam, &p);
        for r in &rows {
            assert!(Path::new(&r[0]).ends_with("a.png"));
            let id: usize = r[1].parse().unwrap();
            // Library corner i is printed corner [3, 2, 1, 0][i] of the tag.
            for (i, printed) in [3usize, 2, 1, 0].iter().enumerate() {
                let u: f64 = r[2 + 2 * i].parse().unwrap();
                let v: f64 = r[3 + 2 * i].parse().unwrap();
                let t = truth[4 * id + printed].unwrap();
                assert!(
                    (u - t.u_px).hypot(v - t.v_px) < 0.5,
                    "{family} id {id} corner {i}: ({u}, {v}) vs {t:?}"
                );
            }
        }
    }
    let o = vservo()
        .args([
            "detect-tags",
            "--images",
            "/nonexistent/*.png",
            "--family",
            "tag37h11",
        ])
        .args(["--out", "x.csv"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("tag family `tag37h11`: unknown"));
}
