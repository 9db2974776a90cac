//! Interop with the reference Python MCAP clients (PyPI `mcap` + `mcap-ros2-support`, installed
//! by `.ci/run`): vservo reads sensor_msgs/Image frames written by `mcap_ros2.writer`, and
//! Python's reader finds the schemas, channels and message counts of vservo's run recording and
//! decodes one of its ROS 2 images to the same pixels. These tests fail, not skip, without
//! python3 or the packages.

use std::path::Path;
use std::process::Command;
use vservo::runtime::recorder::{command_topic, RecordOptions, FEATURES_TOPIC};
use vservo::tasks::pre_align::record::RunRecorder;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::PreAlignLoop;
use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames};
use vservo_datasets::FrameSource;
use vservo_vision::FrameImage;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/mcap_interop.py");

fn python(args: &[&str]) -> String {
    let out = Command::new("python3")
        .arg(SCRIPT)
        .args(args)
        .output()
        .expect("python3 must be installed (see .ci/run)");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "python3 {SCRIPT} {args:?} failed: {stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The pattern of `pattern()` in mcap_interop.py.
fn pattern(k: u32, x: u32, y: u32, c: u32) -> u8 {
    ((x * 3 + y * 7 + k * 11 + c * 50) % 256) as u8
}

#[test]
fn vservo_reads_frames_written_by_python_mcap_ros2() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.mcap");
    python(&["write", path.to_str().unwrap()]);
    let file = McapFile::open(&path).unwrap();
    let info = file.info().unwrap();
    assert_eq!(info.profile, "ros2");
    assert_eq!(info.topics.len(), 3);
    assert!(info.topics.iter().all(|t| t.message_count == 5
        && t.schema_name == "sensor_msgs/msg/Image"
        && t.message_encoding == "cdr"));
    for topic in [
        "/camera/image_raw",
        "/camera/color/image_raw",
        "/camera/bgr/image_raw",
    ] {
        let mut src = McapFrames::new(&file, Some(topic)).unwrap();
        for k in 0..5u32 {
            let f = src.next_frame().unwrap().expect("five frames");
            assert_eq!(f.stamp_ns, u64::from(k) * 33_000_000, "{topic}");
            assert_eq!(f.camera_id, "camera");
            match &f.image {
                FrameImage::Gray(g) => {
                    assert_eq!(topic, "/camera/image_raw");
                    for (x, y, p) in g.enumerate_pixels() {
                        assert_eq!(p[0], pattern(k, x, y, 0));
                    }
                }
                // rgb8 and bgr8 both decode to R, G, B = channels 0, 1, 2 of the pattern.
                FrameImage::Rgb(c) => {
                    for (x, y, p) in c.enumerate_pixels() {
                        for ch in 0..3 {
                            assert_eq!(p[ch], pattern(k, x, y, ch as u32), "{topic} ({x},{y})");
                        }
                    }
                }
            }
        }
        assert!(src.next_frame().unwrap().is_none());
    }
}

#[test]
fn python_mcap_reads_a_vservo_run_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let scenario = PreAlignScenario::builtin();
    let mut lp = PreAlignLoop::new(scenario.clone(), 2).unwrap();
    let taught = lp.world.taught_frame().unwrap();
    let first = lp
        .world
        .render_at(&lp.joint_positions().unwrap(), 0)
        .unwrap();
    let opts = RecordOptions {
        path: path.clone(),
        frames: FrameCompression::Raw,
        ..Default::default()
    };
    let mut r = RunRecorder::create(&opts, &scenario, 2, &lp, &taught).unwrap();
    let steps = 4;
    let mut frames = Vec::new();
    for step in 0..steps {
        let f = lp.next_frame().unwrap();
        let rec = lp.step_on_frame(f.as_ref()).unwrap();
        let frame = f.unwrap_or_else(|| first.clone());
        r.record_step(step, &frame, &rec).unwrap();
        frames.push(frame);
    }
    r.finish().unwrap();
    let cam = &scenario.camera.id;
    let FrameImage::Rgb(img) = &frames[2].image else {
        panic!("the head camera renders colour")
    };
    let ros = |schema: &str, count: usize| serde_json::json!({"schema": schema, "schema_encoding": "ros2msg", "message_encoding": "cdr", "count": count});
    let expected = serde_json::json!({
        "topics": {
            format!("/{cam}/image_raw"): ros("sensor_msgs/msg/Image", steps),
            format!("/{cam}/camera_info"): ros("sensor_msgs/msg/CameraInfo", 1),
            command_topic("left"): ros("sensor_msgs/msg/JointState", steps),
            command_topic("right"): ros("sensor_msgs/msg/JointState", steps),
            format!("/{cam}/annotations"): {"schema": "foxglove.ImageAnnotations", "schema_encoding": "protobuf", "message_encoding": "protobuf", "count": steps},
            FEATURES_TOPIC: {"schema": "vservo.Features", "schema_encoding": "jsonschema", "message_encoding": "json", "count": steps},
        },
        "image": {
            "topic": format!("/{cam}/image_raw"),
            "index": 2,
            "width": img.width(),
            "height": img.height(),
            "encoding": "rgb8",
            "data_hex": img.as_raw().iter().map(|b| format!("{b:02x}")).collect::<String>(),
        }
    });
    let exp_path = dir.path().join("expected.json");
    std::fs::write(&exp_path, expected.to_string()).unwrap();
    let out = python(&["read", path.to_str().unwrap(), exp_path.to_str().unwrap()]);
    assert_eq!(out.trim(), "ok");
    assert!(Path::new(&path).exists());
}
