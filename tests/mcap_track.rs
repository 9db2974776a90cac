//! `vservo track --mcap` (issue 7): blobs and a moving-edge line tracked through a recorded
//! image topic, CSV rows against the drawn truth, the annotated output MCAP, bad tracker files.

use assert_cmd::Command;
use image::GrayImage;
use std::path::Path;
use vservo_datasets::mcap::foxglove::ImageAnnotations;
use vservo_datasets::mcap::{FrameCompression, McapFile, McapWriter};
use vservo_vision::{Frame, FrameImage};

const N: u64 = 8;

fn disc(img: &mut GrayImage, cx: f64, cy: f64, r: f64) {
    for (x, y, p) in img.enumerate_pixels_mut() {
        if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) <= r * r {
            p[0] = 255;
        }
    }
}

/// Frame k: two bright discs moving 1 px per frame, and a vertical edge at u = 100.5 + k / 2
/// in the lower half... drawn as dark left / bright right in a band.
fn write_recording(path: &Path) {
    let mut w = McapWriter::create(path).unwrap();
    for k in 0..N {
        let mut img = GrayImage::from_pixel(200, 120, image::Luma([30]));
        disc(&mut img, 40.0 + k as f64, 40.0, 6.0);
        disc(&mut img, 60.0, 80.0 + k as f64, 6.0);
        let edge = 140 + k as u32 / 2;
        for y in 0..120 {
            for x in edge..200 {
                img.put_pixel(x, y, image::Luma([220]));
            }
        }
        let f = Frame::new(k * 40_000_000, "cam", FrameImage::Gray(img));
        w.write_frame("/camera/image_raw", &f, FrameCompression::Raw)
            .unwrap();
    }
    w.finish().unwrap();
}

fn vservo() -> Command {
    Command::cargo_bin("vservo").unwrap()
}

#[test]
fn blobs_and_line_through_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("in.mcap");
    write_recording(&rec);
    // Blobs.
    let cfg = dir.path().join("blobs.toml");
    std::fs::write(
        &cfg,
        "kind = \"blobs\"\nseeds = [[40.0, 40.0], [60.0, 80.0]]\nthreshold = 128\n",
    )
    .unwrap();
    let out = dir.path().join("blobs.csv");
    let ann = dir.path().join("ann.mcap");
    vservo()
        .args(["track", "--mcap"])
        .arg(&rec)
        .args(["--topic", "/camera/image_raw", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--annotate")
        .arg(&ann)
        .assert()
        .success();
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("frame,stamp_ns,index,u,v,area,status"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 2 * N as usize);
    for r in &rows {
        let k: f64 = r[0].parse().unwrap();
        let (u, v): (f64, f64) = (r[3].parse().unwrap(), r[4].parse().unwrap());
        let (tu, tv) = if r[2] == "0" {
            (40.0 + k, 40.0)
        } else {
            (60.0, 80.0 + k)
        };
        assert!((u - tu).abs() < 0.05 && (v - tv).abs() < 0.05, "{r:?}");
        assert_eq!(r[6], "ok");
        assert_eq!(r[1], (k as u64 * 40_000_000).to_string());
    }
    // The annotated file: the frames and one ImageAnnotations per frame with both centroids.
    let f = McapFile::open(&ann).unwrap();
    let info = f.info().unwrap();
    let count = |t: &str| {
        info.topics
            .iter()
            .find(|x| x.topic == t)
            .map(|x| x.message_count)
    };
    assert_eq!(count("/camera/image_raw"), Some(N));
    assert_eq!(count("/camera/image_raw/annotations"), Some(N));
    let a = ImageAnnotations::decode(
        &f.messages_on(&["/camera/image_raw/annotations"])
            .next()
            .unwrap()
            .unwrap()
            .data,
    )
    .unwrap();
    assert_eq!(a.points[0].points.len(), 2);
    assert!((a.points[0].points[0][0] - 40.5).abs() < 0.05);

    // Moving-edge line: the vertical edge between columns edge-1 and edge (u = edge - 0.5).
    let cfg = dir.path().join("line.toml");
    std::fs::write(
        &cfg,
        "kind = \"line\"\ninit = [139.5, 20.0, 139.5, 100.0]\n",
    )
    .unwrap();
    let out = dir.path().join("line.csv");
    vservo()
        .args(["track", "--mcap"])
        .arg(&rec)
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("frame,stamp_ns,a,b,c,rho,theta,sites,status")
    );
    for l in lines {
        let r: Vec<&str> = l.split(',').collect();
        let k: u32 = r[0].parse().unwrap();
        assert_eq!(r[8], "ok", "{l}");
        let (a, b, c): (f64, f64, f64) = (
            r[2].parse().unwrap(),
            r[3].parse().unwrap(),
            r[4].parse().unwrap(),
        );
        let u_edge = (140 + k / 2) as f64 - 0.5;
        // a u + b v + c = 0 with a ~ 1, b ~ 0: u = -c / a.
        assert!(b.abs() < 0.01, "{l}");
        assert!(
            (-c / a - u_edge).abs() < 0.3,
            "frame {k}: u = {} vs {u_edge}",
            -c / a
        );
    }
}

#[test]
fn bad_tracker_files_and_topics() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("in.mcap");
    write_recording(&rec);
    let out = dir.path().join("x.csv");
    let run = |cfg_text: &str, topic: &str| {
        let cfg = dir.path().join("c.toml");
        std::fs::write(&cfg, cfg_text).unwrap();
        let o = vservo()
            .args(["track", "--mcap"])
            .arg(&rec)
            .args(["--topic", topic, "--config"])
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
    let e = run("kind = \"centerline\"\n", "/camera/image_raw");
    assert!(e.contains("c.toml") && e.contains("centerline"), "{e}");
    let e = run("kind = \"blobs\"\nseeds = []\n", "/camera/image_raw");
    assert!(e.contains("`seeds` is empty"), "{e}");
    let e = run("kind = \"blobs\"\nseeds = [[1.0, 2.0]]\n", "/nope");
    assert!(
        e.contains("in.mcap") && e.contains("no topic `/nope`"),
        "{e}"
    );
}

#[test]
fn info_lists_topics_with_counts_and_time_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("in.mcap");
    write_recording(&rec);
    let o = vservo()
        .arg("info")
        .arg(&rec)
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["indexed"], true);
    let t = &v["topics"][0];
    assert_eq!(t["topic"], "/camera/image_raw");
    assert_eq!(t["schema"], "sensor_msgs/msg/Image");
    assert_eq!(t["messages"], N);
    assert_eq!(t["last_log_time_ns"], (N - 1) * 40_000_000);
    let o = vservo().arg("info").arg(&rec).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("/camera/image_raw") && text.contains("indexed"),
        "{text}"
    );
    // Not an MCAP file: one line naming it.
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, "hello").unwrap();
    let o = vservo().arg("info").arg(&bad).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.mcap") && e.contains("bad magic") && e.trim().lines().count() == 1,
        "{e}"
    );
}
