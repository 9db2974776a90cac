//! `vservo track --mcap` with the `object` and `apriltag` trackers (issue 7): rendered plug views
//! and AprilTag boards written to an MCAP, tracked by the CLI, CSV rows checked against the
//! renderer's analytic truth (centerline bisector, tip mark, terminal point; projected tag
//! corners), the annotated output MCAP, bad tracker files.

use assert_cmd::Command;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;
use vservo_calib::opencv::{TagFamily, LIBRARY_CORNER_TO_PRINTED};
use vservo_calib::Pattern;
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_datasets::mcap::foxglove::ImageAnnotations;
use vservo_datasets::mcap::{FrameCompression, McapFile, McapWriter};
use vservo_datasets::{
    centerline_truth, project_features, render, render_target, CenterlineTruth, FramePoses,
    HeldObject, RenderOptions, Scene, TargetRenderOptions,
};
use vservo_vision::{Frame, FrameImage};

fn vservo() -> Command {
    Command::cargo_bin("vservo").unwrap()
}

/// Parsed CSV: header, rows of fields.
fn read_csv(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

fn num(s: &str) -> f64 {
    s.parse()
        .unwrap_or_else(|_| panic!("`{s}` is not a number"))
}

/// Tool pose of a plug whose body centre is at `centre` (camera frame, metres), axis in the
/// image plane at `in_plane_deg` from +u, the tip mark facing the camera.
fn plug_pose(centre: [f64; 3], in_plane_deg: f64, body_mid_z: f64) -> Isometry3<f64> {
    let a = in_plane_deg.to_radians();
    let d = Vector3::new(a.cos(), a.sin(), 0.0);
    let x = -Vector3::z();
    let y = d.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, d]));
    Isometry3::from_parts(
        Translation3::from(Vector3::from(centre) - body_mid_z * d),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Angle (degrees) between two lines and distance (pixels) of the truth's point nearest to the
/// image of the axis midpoint from the measured line.
fn line_errors(rho: f64, theta: f64, truth: &CenterlineTruth) -> (f64, f64) {
    let t = &truth.bisector_px;
    let mid = ImagePoint::new(
        0.5 * (truth.axis_start_px.u_px + truth.terminal_px.u_px),
        0.5 * (truth.axis_start_px.v_px + truth.terminal_px.v_px),
    );
    let s = t.signed_distance_px(&mid);
    let foot = ImagePoint::new(
        mid.u_px - s * t.theta_rad.cos(),
        mid.v_px - s * t.theta_rad.sin(),
    );
    let mut da = (theta - t.theta_rad).abs() % std::f64::consts::PI;
    if da > 0.5 * std::f64::consts::PI {
        da = std::f64::consts::PI - da;
    }
    let measured = ImageLine::from_polar_px(rho, theta, 500.0, 500.0, 320.0, 240.0);
    (da.to_degrees(), measured.signed_distance_px(&foot).abs())
}

#[test]
fn object_features_through_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("plug.mcap");
    let camera = Camera::from_hfov(60.0, 640, 480).unwrap();
    let plug = HeldObject::plug("right_tool", "p_");
    let mut scene = Scene::default();
    scene.primitives.extend(plug.primitives.clone());
    let mid = 0.5 * (plug.axis_start_m.z + plug.terminal_m.z);
    let n = 4u64;
    let mut truths = Vec::new();
    let mut w = McapWriter::create(&rec).unwrap();
    for k in 0..n {
        // The plug slides right and turns 5 degrees per frame.
        let pose = plug_pose(
            [-0.05 + 0.02 * k as f64, 0.01, 0.45],
            15.0 + 5.0 * k as f64,
            mid,
        );
        let mut poses = FramePoses::new();
        poses.insert("right_tool".into(), pose);
        let opts = RenderOptions {
            noise_sigma_grey: 1.0,
            seed: 5 + k,
            ..RenderOptions::default()
        };
        let out = render(&scene, &poses, &camera, &Isometry3::identity(), &opts).unwrap();
        truths.push(centerline_truth(&camera, &pose, &plug).unwrap());
        let f = Frame::new(1_000 + k * 33_000_000, "cam", FrameImage::Rgb(out.image));
        w.write_frame("/cam/image_raw", &f, FrameCompression::Raw)
            .unwrap();
    }
    // A frame without the plug: a `lost` row.
    let empty = render(
        &Scene::default(),
        &FramePoses::new(),
        &camera,
        &Isometry3::identity(),
        &RenderOptions::default(),
    )
    .unwrap();
    let f = Frame::new(1_000 + n * 33_000_000, "cam", FrameImage::Rgb(empty.image));
    w.write_frame("/cam/image_raw", &f, FrameCompression::Raw)
        .unwrap();
    w.finish().unwrap();

    let cfg = dir.path().join("object.toml");
    std::fs::write(
        &cfg,
        "kind = \"object\"\npreset = \"plug\"\n[params]\nmin_area_px = 100.0\n",
    )
    .unwrap();
    let out = dir.path().join("object.csv");
    let ann = dir.path().join("ann.mcap");
    vservo()
        .args(["track", "--mcap"])
        .arg(&rec)
        .args(["--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--annotate")
        .arg(&ann)
        .assert()
        .success();
    let (header, rows) = read_csv(&out);
    assert_eq!(
        header,
        "frame,stamp_ns,rho,theta,centroid_u,centroid_v,tip_u,tip_v,terminal_u,terminal_v,area,length,width,partial,status"
    );
    assert_eq!(rows.len(), n as usize + 1);
    let (mut worst_deg, mut worst_px, mut worst_tip, mut worst_term) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (k, (r, t)) in rows.iter().zip(&truths).enumerate() {
        assert_eq!(r.len(), 15, "{r:?}");
        assert_eq!(num(&r[0]) as usize, k);
        assert_eq!(num(&r[1]) as u64, 1_000 + k as u64 * 33_000_000);
        assert_eq!((r[13].as_str(), r[14].as_str()), ("", "ok"), "{r:?}");
        let (deg, px) = line_errors(num(&r[2]), num(&r[3]), t);
        let tip = ImagePoint::new(num(&r[6]), num(&r[7])).distance_px(&t.tip_mark_px);
        let term = ImagePoint::new(num(&r[8]), num(&r[9])).distance_px(&t.terminal_px);
        println!(
            "frame {k}: centerline {deg:.4} deg {px:.3} px, tip {tip:.3} px, terminal {term:.3} px"
        );
        worst_deg = worst_deg.max(deg);
        worst_px = worst_px.max(px);
        worst_tip = worst_tip.max(tip);
        worst_term = worst_term.max(term);
    }
    assert!(
        worst_deg < 0.3 && worst_px < 0.5,
        "{worst_deg} deg {worst_px} px"
    );
    assert!(worst_tip < 0.5, "tip {worst_tip} px");
    // The region's end is not the projected terminal point (the end face and the rounding of
    // the body reach past it; vservo-vision's objects test reports this distance without a
    // bound): measured 3.4 to 6.7 px here. Checked: near the truth, and on the centerline.
    assert!(worst_term < 8.0, "terminal {worst_term} px");
    for r in &rows[..n as usize] {
        let l = ImageLine::from_polar_px(num(&r[2]), num(&r[3]), 500.0, 500.0, 320.0, 240.0);
        let t = ImagePoint::new(num(&r[8]), num(&r[9]));
        assert!(l.signed_distance_px(&t).abs() < 1e-3, "{r:?}");
    }
    let last = &rows[n as usize];
    assert_eq!(last[14], "lost", "{last:?}");
    assert!(last[2..14].iter().all(|v| v.is_empty()), "{last:?}");

    // The annotated MCAP: the frames and one ImageAnnotations per frame (centerline strip, tip
    // and terminal points).
    let f = McapFile::open(&ann).unwrap();
    let info = f.info().unwrap();
    let count = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .map_or(0, |t| t.message_count)
    };
    assert_eq!(count("/cam/image_raw"), n + 1);
    assert_eq!(count("/cam/image_raw/annotations"), n + 1);
    let first = f
        .messages_on(&["/cam/image_raw/annotations"])
        .next()
        .unwrap()
        .unwrap();
    let a = ImageAnnotations::decode(&first.data).unwrap();
    assert_eq!(a.points.len(), 2);
    assert_eq!(a.points[1].points.len(), 2, "tip and terminal");
    let tip = a.points[1].points[0];
    assert!(
        (tip[0] - 0.5 - truths[0].tip_mark_px.u_px).abs() < 0.5
            && (tip[1] - 0.5 - truths[0].tip_mark_px.v_px).abs() < 0.5,
        "{tip:?}"
    );
}

fn tag_layout(cols: u32, rows: u32, start: u32) -> Pattern {
    Pattern::AprilTagGrid {
        cols,
        rows,
        tag_m: 0.04,
        spacing_m: 0.012,
        family: TagFamily::Tag36h11,
        start_id: start,
    }
}

#[test]
fn apriltags_through_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("tags.mcap");
    let camera = Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
    let layout = tag_layout(2, 1, 3);
    let centre = layout.centre_m();
    let n = 3u64;
    let mut truths = Vec::new();
    let mut w = McapWriter::create(&rec).unwrap();
    for k in 0..n {
        let pose = Translation3::new(-0.03 + 0.03 * k as f64, 0.01, 0.35)
            * UnitQuaternion::from_euler_angles(0.2, -0.1 * k as f64, 0.3 * k as f64)
            * Translation3::from(-centre.coords);
        let opts = TargetRenderOptions {
            noise_sigma_grey: 1.0,
            seed: 9 + k,
            ..TargetRenderOptions::default()
        };
        let img = render_target(&layout, &camera, &pose, &opts).unwrap();
        truths.push(project_features(&layout, &camera, &pose));
        let f = Frame::new(k * 40_000_000, "cam", FrameImage::Gray(img));
        w.write_frame("/tags", &f, FrameCompression::Raw).unwrap();
    }
    let blank = image::GrayImage::from_pixel(640, 480, image::Luma([120]));
    w.write_frame(
        "/tags",
        &Frame::new(n * 40_000_000, "cam", FrameImage::Gray(blank)),
        FrameCompression::Raw,
    )
    .unwrap();
    w.finish().unwrap();

    let cfg = dir.path().join("tags.toml");
    std::fs::write(&cfg, "kind = \"apriltag\"\nfamily = \"tag36h11\"\n").unwrap();
    let out = dir.path().join("tags.csv");
    let ann = dir.path().join("ann.mcap");
    vservo()
        .args(["track", "--mcap"])
        .arg(&rec)
        .args(["--topic", "/tags", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--annotate")
        .arg(&ann)
        .assert()
        .success();
    let (header, rows) = read_csv(&out);
    assert_eq!(
        header,
        "frame,stamp_ns,id,u0,v0,u1,v1,u2,v2,u3,v3,centre_u,centre_v,margin,status"
    );
    assert_eq!(rows.len(), 2 * n as usize + 1, "{rows:?}");
    let mut worst = 0.0f64;
    for k in 0..n as usize {
        let tags: Vec<&Vec<String>> = rows.iter().filter(|r| num(&r[0]) as usize == k).collect();
        let ids: Vec<u32> = tags.iter().map(|r| num(&r[2]) as u32).collect();
        assert_eq!(ids, vec![3, 4], "frame {k}");
        for r in tags {
            assert_eq!(r[14], "ok");
            let t = (num(&r[2]) as usize) - 3;
            for (lib, printed) in LIBRARY_CORNER_TO_PRINTED.iter().enumerate() {
                let p = ImagePoint::new(num(&r[3 + 2 * lib]), num(&r[4 + 2 * lib]));
                let truth = truths[k][4 * t + printed].unwrap();
                worst = worst.max(p.distance_px(&truth));
            }
        }
    }
    println!("worst tag corner error {worst:.4} px");
    assert!(worst < 0.5, "{worst} px");
    let last = rows.last().unwrap();
    assert_eq!((num(&last[0]) as u64, last[14].as_str()), (n, "none"));

    let f = McapFile::open(&ann).unwrap();
    let first = f
        .messages_on(&["/tags/annotations"])
        .next()
        .unwrap()
        .unwrap();
    let a = ImageAnnotations::decode(&first.data).unwrap();
    assert_eq!(a.points.len(), 2, "one closed quad per tag");
    assert_eq!(a.points[0].points.len(), 5);
    let texts: Vec<&str> = a.texts.iter().map(|t| t.text.as_str()).collect();
    assert_eq!(texts, vec!["3", "4"]);
}

#[test]
fn bad_object_and_apriltag_files() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("grey.mcap");
    let mut w = McapWriter::create(&rec).unwrap();
    let img = image::GrayImage::from_pixel(64, 48, image::Luma([100]));
    w.write_frame(
        "/cam",
        &Frame::new(7, "cam", FrameImage::Gray(img)),
        FrameCompression::Raw,
    )
    .unwrap();
    w.finish().unwrap();
    let out = dir.path().join("x.csv");
    let run = |cfg_text: &str| {
        let cfg = dir.path().join("c.toml");
        std::fs::write(&cfg, cfg_text).unwrap();
        let o = vservo()
            .args(["track", "--mcap"])
            .arg(&rec)
            .args(["--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success());
        let e = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        e
    };
    let e = run("kind = \"object\"\n[params]\nbody_hue = 3\n");
    assert!(e.contains("c.toml") && e.contains("body_hue"), "{e}");
    let e = run("kind = \"object\"\n[params]\nmin_area_px = -1.0\n");
    assert!(e.contains("c.toml") && e.contains("min_area_px"), "{e}");
    let e = run("kind = \"object\"\npreset = \"cable\"\n");
    assert!(e.contains("c.toml") && e.contains("cable"), "{e}");
    let e = run("kind = \"apriltag\"\nfamily = \"tag99h1\"\n");
    assert!(e.contains("c.toml") && e.contains("tag99h1"), "{e}");
    let e = run("kind = \"apriltag\"\ndecimate = 0.5\n");
    assert!(e.contains("c.toml") && e.contains("decimat"), "{e}");
    // Object features need colour: a grey recording is an error naming the frame.
    let e = run("kind = \"object\"\n");
    assert!(
        e.contains("grey.mcap") && e.contains("frame 0") && e.contains("RGB"),
        "{e}"
    );
}
