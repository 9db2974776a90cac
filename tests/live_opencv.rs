//! The OpenCV VideoCapture backend through the live interface: an image-sequence pattern
//! (`img_%03d.png`, which VideoCapture reads like a video) tracked live through the pipeline
//! and captured by the CLI.

use std::path::Path;
use vservo::tools::track_live::{track_live, TrackLiveOutputs};
use vservo::tools::track_mcap::TrackerConfig;
use vservo_datasets::live::CameraSettings;

/// 30 frames, 80x60, a bright 12x12 square moving to the right by 1 px every third frame.
///
/// The whole motion (9 px) is smaller than the blob tracker's largest accepted jump (20 px), so
/// the square is tracked however many frames the newest-frame-wins queue drops: which frames
/// the consumer sees depends on thread scheduling, the result must not.
fn write_sequence(dir: &Path) -> String {
    for k in 0..30u32 {
        let s = shift_px(k);
        let img = image::GrayImage::from_fn(80, 60, |x, y| {
            let inside = (10 + s..22 + s).contains(&x) && (20..32).contains(&y);
            image::Luma([if inside { 230 } else { 30 }])
        });
        img.save(dir.join(format!("img_{k:03}.png"))).unwrap();
    }
    dir.join("img_%03d.png").to_string_lossy().into_owned()
}

/// The square's shift in frame `k`, pixels.
fn shift_px(k: u32) -> u32 {
    k / 3
}

#[test]
fn an_image_sequence_is_tracked_live() {
    let dir = tempfile::tempdir().unwrap();
    let pattern = write_sequence(dir.path());
    let config: TrackerConfig =
        toml::from_str("kind = \"blobs\"\nseeds = [[15.5, 25.5]]\nthreshold = 128\n").unwrap();
    let csv = dir.path().join("blobs.csv");
    let report = track_live(
        &format!("opencv:{pattern}"),
        &CameraSettings::default(),
        &config,
        None,
        &TrackLiveOutputs {
            csv: Some(csv.clone()),
            record: None,
            ..Default::default()
        },
        None,
    )
    .unwrap();
    assert_eq!(report.status, "finished", "{}", report.lines());
    assert_eq!(report.metrics.capture.frames, 30);
    assert!(report.processed >= 1);
    assert_eq!(
        report.processed + report.metrics.queue.dropped,
        30,
        "every frame is processed or counted as dropped"
    );
    assert_eq!(
        report.tracked_frames,
        report.processed,
        "{}",
        report.lines()
    );
    // The centroid of each processed frame is the square's centre (shift + 15.5, 25.5) for the
    // frame's index k, which the stamps (25 Hz clock of the sequence) give.
    let text = std::fs::read_to_string(&csv).unwrap();
    for line in text.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let stamp: u64 = c[1].parse().unwrap();
        let k = (stamp / 40_000_000) as u32;
        let (u, v): (f64, f64) = (c[3].parse().unwrap(), c[4].parse().unwrap());
        assert!(
            (u - (shift_px(k) as f64 + 15.5)).abs() < 1e-6 && (v - 25.5).abs() < 1e-6,
            "{line}"
        );
    }
}

#[test]
fn cli_capture_of_a_sequence_and_bad_specs() {
    let dir = tempfile::tempdir().unwrap();
    let pattern = write_sequence(dir.path());
    let out = dir.path().join("cap.mcap");
    let o = assert_cmd::Command::cargo_bin("vservo")
        .unwrap()
        .args([
            "capture",
            "--camera",
            &format!("opencv:{pattern}"),
            "--frames",
            "12",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["frames"], 12);
    assert_eq!(j["size"], serde_json::json!([80, 60]));
    assert_eq!(j["ids_increasing"], true);
    assert_eq!(j["stamps_increasing"], true);
    let file = vservo_datasets::mcap::McapFile::open(&out).unwrap();
    assert_eq!(file.info().unwrap().topics.len(), 2);

    // More frames than the file has: a clear error.
    let o = assert_cmd::Command::cargo_bin("vservo")
        .unwrap()
        .args([
            "capture",
            "--camera",
            &format!("opencv:{pattern}"),
            "--frames",
            "31",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("ended after 30 frames"), "{err}");
    // An unknown backend.
    let o = assert_cmd::Command::cargo_bin("vservo")
        .unwrap()
        .args(["capture", "--camera", "usb:0", "--frames", "1"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown backend"));
}
