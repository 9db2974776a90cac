//! Live capture from Aravis's fake GigE Vision camera (`arv-fake-gv-camera-0.8`, a child process
//! serving on 127.0.0.1; the tests fail when it is not installed). Each test runs
//! in its own network namespace with only loopback (see `live_common::isolated`).
//!
//! The fake camera's test pattern is a diagonal grey ramp, value (x + y + frame) mod 255: a
//! bright-to-dark step edge along every line x + y = c with c + frame ≡ 0 (mod 255), moving by
//! one unit of x + y per frame. The line tracker follows one of those edges (normal at 45°).

mod live_common;

use assert_cmd::Command;
use live_common::FakeCamera;
use std::time::Duration;
use vservo::tools::track_live::{track_live, TrackLiveOutputs};
use vservo::tools::track_mcap::TrackerConfig;
use vservo_datasets::live::aravis::list_aravis;
use vservo_datasets::live::{
    CameraSettings, FrameMetrics, LiveCamera, LiveSource, Pipeline, PipelineEvent, PipelineOptions,
};
use vservo_datasets::mcap::{McapFile, McapFrames};
use vservo_datasets::FrameSource;
use vservo_vision::FrameImage;

fn fast() -> CameraSettings {
    CameraSettings {
        frame_rate_hz: Some(500.0),
        frame_timeout_ms: 1000,
        ..Default::default()
    }
}

/// The edge tracker for the fake pattern: a segment on x + y = 700 in the 512x512 image, searched
/// ±95 px along its normal (±134 in x + y: at least one of the edges, 255 apart in x + y, is
/// always inside, and it stays at least 200 px long for the next 400 frames).
fn edge_config() -> TrackerConfig {
    toml::from_str("kind = \"line\"\ninit = [250.0, 450.0, 450.0, 250.0]\n[me]\nrange_px = 95\n")
        .expect("config")
}

#[test]
fn discover_capture_record_and_track_live() {
    if !live_common::isolated("discover_capture_record_and_track_live") {
        return;
    }
    let Some(fake) = FakeCamera::start("C") else {
        return;
    };
    let found = list_aravis();
    let d = found
        .iter()
        .find(|d| d.id == fake.id())
        .expect("the fake camera is discovered");
    assert_eq!(
        (d.vendor.as_str(), d.model.as_str(), d.serial.as_str()),
        ("Aravis", "Fake", fake.serial.as_str())
    );
    assert_eq!(d.address, "127.0.0.1");
    assert_eq!(d.protocol, "GigEVision");

    // Capture 250 frames and record them.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("capture.mcap");
    let r = vservo::tools::capture::capture(
        &format!("aravis:{}", fake.id()),
        &fast(),
        250,
        Some(&out),
        false,
    )
    .unwrap();
    assert_eq!(r.frames, 250);
    assert_eq!(r.size, (512, 512));
    assert_eq!(r.pixel_format, "Mono8");
    assert!(r.ids_increasing && r.stamps_increasing, "{r:?}");
    assert_eq!(r.inconsistent_frames, 0);
    assert!(r.last_id >= r.first_id + 249);

    // Read the recording back: the same frames, stamps strictly increasing.
    let file = McapFile::open(&out).unwrap();
    let mut frames = McapFrames::new(&file, None).unwrap();
    let (mut n, mut last) = (0usize, 0u64);
    while let Some(f) = frames.next_frame().unwrap() {
        assert_eq!(f.image.dimensions(), (512, 512));
        assert!(matches!(f.image, FrameImage::Gray(_)));
        assert!(n == 0 || f.stamp_ns > last);
        if n == 0 {
            assert_eq!(f.stamp_ns, r.first_stamp_ns);
        }
        last = f.stamp_ns;
        n += 1;
    }
    assert_eq!(n, 250);
    assert_eq!(last, r.last_stamp_ns);
    let info = file.info().unwrap();
    let metrics = info
        .topics
        .iter()
        .find(|t| t.topic == vservo::tools::capture::METRICS_TOPIC)
        .expect("metrics topic");
    assert_eq!(metrics.message_count, 250);

    // Track live on the fake camera's moving edge, recording the processed frames.
    let record = dir.path().join("live.mcap");
    let csv = dir.path().join("live.csv");
    let report = track_live(
        &format!("aravis:{}", fake.id()),
        &CameraSettings {
            frame_rate_hz: Some(250.0),
            ..fast()
        },
        &edge_config(),
        Some(200),
        &TrackLiveOutputs {
            csv: Some(csv.clone()),
            record: Some(record.clone()),
            ..Default::default()
        },
        None,
    )
    .unwrap();
    assert_eq!(report.status, "frames", "{}", report.lines());
    assert!(report.processed >= 200);
    assert_eq!(
        report.tracked_frames,
        report.processed,
        "{}",
        report.lines()
    );
    assert_eq!(report.latencies_ns.len() as u64, report.processed);
    let m = &report.metrics;
    assert!(m.capture.frames >= m.processed);
    assert_eq!(m.latency.count as u64, m.processed);
    assert!(m.latency.p50_ns <= m.latency.p99_ns);
    // Every tracked line has the pattern's 45° normal.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut rows = 0;
    for line in text.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        let theta: f64 = cols[6].parse().unwrap();
        assert!(
            (theta - std::f64::consts::FRAC_PI_4).abs() < 0.02,
            "theta {theta} in {line}"
        );
        rows += 1;
    }
    assert_eq!(rows as u64, report.processed);
    // The recording has one metrics message per processed frame, with increasing frame ids.
    let file = McapFile::open(&record).unwrap();
    let mut ids = Vec::new();
    for msg in file.messages_on(&[vservo::tools::capture::METRICS_TOPIC]) {
        let fm: FrameMetrics = serde_json::from_slice(&msg.unwrap().data).unwrap();
        ids.push(fm.frame_id);
    }
    assert_eq!(ids.len() as u64, report.processed);
    assert!(ids.windows(2).all(|w| w[1] > w[0]));
}

#[test]
fn pixel_formats_roi_and_settings() {
    if !live_common::isolated("pixel_formats_roi_and_settings") {
        return;
    }
    let Some(fake) = FakeCamera::start("F") else {
        return;
    };
    let spec = format!("aravis:{}", fake.id());
    for (format, colour) in [
        ("Mono8", false),
        ("Mono16", false),
        ("BayerRG8", true),
        ("BayerBG8", true),
        ("BayerGB8", true),
        ("BayerGR8", true),
        ("RGB8", true),
    ] {
        let s = CameraSettings {
            pixel_format: Some(format.into()),
            roi: Some([16, 32, 128, 64]),
            exposure_us: Some(1000.0),
            gain: Some(1.0),
            ..fast()
        };
        let mut cam = LiveCamera::open_spec(&spec, &s).unwrap();
        for _ in 0..3 {
            let f = cam.next_live().unwrap().unwrap();
            assert_eq!(f.pixel_format, format);
            assert_eq!(f.frame.image.dimensions(), (128, 64), "{format}");
            assert_eq!(
                matches!(f.frame.image, FrameImage::Rgb(_)),
                colour,
                "{format}"
            );
            assert_eq!(f.frame.camera_id, fake.id());
        }
        // Incomplete frames (UDP packets lost when the machine is loaded) are skipped and
        // counted; they are not asserted to be zero here (lost_packets_... covers them).
        let c = cam.counters();
        assert_eq!(c.frames, 3, "{format}: {c:?}");
    }

    // A format the pipeline cannot convert: a clear error naming the camera and the format.
    let bad = CameraSettings {
        pixel_format: Some("Mono12Packed".into()),
        ..fast()
    };
    let e = LiveCamera::open_spec(&spec, &bad)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains(&fake.id()) && e.contains("`Mono12Packed`") && e.contains("not supported"),
        "{e}"
    );
    // A format the pipeline handles but this camera does not offer.
    let bgr = CameraSettings {
        pixel_format: Some("BGR8".into()),
        ..fast()
    };
    let e = LiveCamera::open_spec(&spec, &bgr)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("`BGR8` is not offered") && e.contains("Mono16"),
        "{e}"
    );
    // A frame rate outside the camera's bounds.
    let fps = CameraSettings {
        frame_rate_hz: Some(1e6),
        ..fast()
    };
    let e = LiveCamera::open_spec(&spec, &fps)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("frame rate") && e.contains(&fake.id()), "{e}");
}

/// Settings read back from the camera, and a reader slower than the camera: with a pool of two
/// buffers, the frames that found no free buffer never arrive and show up as frame-id gaps
/// (`dropped`), while the ids of the delivered frames still increase. (The pause only makes the
/// reader slow; nothing waits on it for synchronisation.)
#[test]
fn settings_read_back_and_a_slow_reader_counts_drops() {
    if !live_common::isolated("settings_read_back_and_a_slow_reader_counts_drops") {
        return;
    }
    let Some(fake) = FakeCamera::start("S") else {
        return;
    };
    let s = CameraSettings {
        exposure_us: Some(2500.0),
        gain: Some(2.0),
        buffers: 2,
        ..fast()
    };
    let sel = vservo_datasets::live::aravis::AravisSelector::parse(&fake.id());
    let mut cam = vservo_datasets::live::aravis::AravisCamera::open(&sel, &s).unwrap();
    assert!((cam.exposure_us().unwrap() - 2500.0).abs() < 1.0);
    assert!((cam.gain().unwrap() - 2.0).abs() < 1e-6);
    assert!((cam.frame_rate_hz().unwrap() - 500.0).abs() < 1.0);
    assert_eq!(cam.info().serial, fake.serial);
    let first = cam.next_live().unwrap().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut last = first.frame_id;
    for _ in 0..5 {
        let f = cam.next_live().unwrap().unwrap();
        assert!(f.frame_id > last);
        last = f.frame_id;
    }
    let c = cam.counters();
    assert_eq!(c.frames, 6);
    assert!(c.dropped > 0, "{c:?}");
    // Every id between the first and the last delivered frame is delivered (5), a gap
    // (`dropped`) or an incomplete frame whose id was known (at most `incomplete`): under load
    // the simulator's frames can arrive incomplete too.
    let span = last - first.frame_id;
    assert!(span >= 5 + c.dropped, "{c:?}");
    assert!(span <= 5 + c.dropped + c.incomplete, "{c:?}");
    assert!(span < 20_000, "no spurious 16-bit wrap: {c:?}");
}

/// Lost packets (the simulator drops one GVSP packet in a thousand; a 512x512 frame has a few
/// hundred packets): incomplete frames are counted and skipped, the delivered ones keep
/// increasing ids, and delivered + incomplete + dropped accounts for every id in the range.
#[test]
fn lost_packets_are_counted_as_incomplete_frames() {
    if !live_common::isolated("lost_packets_are_counted_as_incomplete_frames") {
        return;
    }
    let Some(fake) = FakeCamera::start_with("P", &["-r", "1"]) else {
        return;
    };
    let r = vservo::tools::capture::capture(
        &format!("aravis:{}", fake.id()),
        &CameraSettings {
            frame_rate_hz: Some(200.0),
            ..fast()
        },
        120,
        None,
        false,
    )
    .unwrap();
    assert!(r.ids_increasing && r.stamps_increasing, "{r:?}");
    let c = r.counters;
    assert!(c.incomplete > 0, "{c:?}");
    assert_eq!(c.frames, 120);
    // Incomplete frames after the last delivered one are not in the id range yet.
    let span = r.last_id - r.first_id + 1;
    assert!(span <= c.frames + c.incomplete + c.dropped, "{r:?}");
    assert!(
        span + c.incomplete >= c.frames + c.incomplete + c.dropped,
        "{r:?}"
    );
}

#[test]
fn unknown_camera_lists_what_was_found() {
    if !live_common::isolated("unknown_camera_lists_what_was_found") {
        return;
    }
    let Some(fake) = FakeCamera::start("U") else {
        return;
    };
    let e = LiveCamera::open_spec("aravis:No-Such-Camera", &fast())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("No-Such-Camera") && e.contains("not found") && e.contains(&fake.id()),
        "{e}"
    );
    assert!(!e.contains('\n'));
    // By serial and by address.
    for sel in [
        format!("serial={}", fake.serial),
        "address=127.0.0.1".to_string(),
    ] {
        let mut cam = LiveCamera::open_spec(&format!("aravis:{sel}"), &fast()).unwrap();
        assert_eq!(cam.name(), fake.id());
        assert!(cam.next_live().unwrap().is_some());
    }
}

/// The camera process is killed mid-stream: the source reports a clear error within its frame
/// timeout, the pipeline closes with `Failed`, and a consumer that only commands on `Output`
/// stops commanding (and the pipeline stops without hanging).
#[test]
fn killing_the_camera_stops_the_pipeline_and_the_commands() {
    if !live_common::isolated("killing_the_camera_stops_the_pipeline_and_the_commands") {
        return;
    }
    let Some(mut fake) = FakeCamera::start("K") else {
        return;
    };
    let settings = CameraSettings {
        frame_timeout_ms: 500,
        ..fast()
    };
    let cam = LiveCamera::open_spec(&format!("aravis:{}", fake.id()), &settings).unwrap();
    let pipeline = Pipeline::spawn(
        cam,
        Box::new(|f: &vservo_datasets::live::LiveFrame| Ok(f.frame_id)),
        None,
        PipelineOptions::default(),
    );
    let mut commands = 0u64;
    let mut killed = false;
    let failure = loop {
        match pipeline.recv_timeout(Duration::from_secs(20)) {
            Some(PipelineEvent::Output(_)) => {
                commands += 1; // a robot command per fresh feature
                if commands == 30 && !killed {
                    fake.kill();
                    killed = true;
                }
                assert!(
                    commands < 30 + 10_000,
                    "frames keep coming after the camera process was killed"
                );
            }
            Some(PipelineEvent::Failed(why)) => break why,
            Some(PipelineEvent::Finished) => panic!("the stream cannot finish by itself"),
            None => panic!("no event within 20 s: the pipeline hangs"),
        }
    };
    assert!(killed);
    assert!(
        failure.contains(&fake.id()) && failure.contains("no complete frame"),
        "{failure}"
    );
    // The failure is sticky: the consumer never gets features again.
    assert_eq!(
        pipeline.recv_timeout(Duration::from_millis(10)),
        Some(PipelineEvent::Failed(failure.clone()))
    );
    let m = pipeline.stop();
    assert_eq!(m.failure.as_deref(), Some(failure.as_str()));
    assert!(commands >= 30);
}

#[test]
fn cli_cameras_capture_and_track() {
    if !live_common::isolated("cli_cameras_capture_and_track") {
        return;
    }
    let Some(fake) = FakeCamera::start("L") else {
        return;
    };
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["cameras", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let specs: Vec<&str> = j["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|c| c["spec"].as_str())
        .collect();
    let spec = format!("aravis:{}", fake.id());
    assert!(specs.contains(&spec.as_str()), "{specs:?}");

    let dir = tempfile::tempdir().unwrap();
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args([
            "capture", "--camera", &spec, "--frames", "40", "--fps", "500", "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["frames"], 40);
    assert_eq!(j["ids_increasing"], true);

    let cfg = dir.path().join("edge.toml");
    std::fs::write(
        &cfg,
        "kind = \"line\"\ninit = [250.0, 450.0, 450.0, 250.0]\n[me]\nrange_px = 95\n",
    )
    .unwrap();
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["track", "--camera", &spec, "--config"])
        .arg(&cfg)
        .args(["--frames", "40", "--fps", "500"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("p50") && text.contains("p99") && text.contains("drops:"),
        "{text}"
    );

    // --mcap and --camera are exclusive; an unknown camera is a one-line error.
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["track", "--camera", &spec, "--mcap", "x.mcap", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["capture", "--camera", "aravis:Nope", "--frames", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not found") && err.contains(&fake.id()),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}
