//! Recording of every demo and run as MCAP (issue 7, item 2): `demo plug-socket` (both steps,
//! fixed and mobile camera), `demo peg-in-hole` (2592 × 2048 frames, rod features) and
//! `vservo run` (against the fake KUKA RSI controllers). Each test makes a short run, reads its
//! `run.mcap` back with vservo's reader and checks the topics, schemas and message counts, that
//! the frames are the ones the run saw (re-rendered bit for bit, or the run's saved first frame,
//! or the tracker's features reproduced exactly on them), the annotations, the joint commands.

use assert_cmd::Command;
use nalgebra::DVector;
use std::collections::BTreeMap;
use vservo::runtime::recorder::{
    command_topic, joint_state_topic, RecordOptions, FEATURES_TOPIC, RUN_METADATA,
    TASK_ERROR_TOPIC, TAUGHT_TOPIC,
};
use vservo::tasks::full_task::{run_full_task_recorded, set_up_world, AlignLoop, FullTaskScenario};
use vservo::tasks::pre_align::drivers::{run_with_robot, RobotUrl, RunOptions};
use vservo::tasks::pre_align::record::read_run_metadata;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::PreAlignLoop;
use vservo_datasets::mcap::foxglove::{ImageAnnotations, PointsType};
use vservo_datasets::mcap::ros2::JointState;
use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames, ReadMode};
use vservo_datasets::FrameSource;
use vservo_vision::{Frame, FrameImage, RodParams, RodTracker, Tracked};

/// Topic → (schema name, message count) of a recording.
fn topics(file: &McapFile) -> BTreeMap<String, (String, u64)> {
    file.info()
        .unwrap()
        .topics
        .into_iter()
        .map(|t| (t.topic, (t.schema_name, t.message_count)))
        .collect()
}

fn metadata(file: &McapFile) -> BTreeMap<String, String> {
    file.metadata()
        .unwrap()
        .into_iter()
        .find(|(n, _)| n == RUN_METADATA)
        .expect("vservo.run metadata")
        .1
}

fn frames_of(file: &McapFile, topic: &str) -> Vec<Frame> {
    let mut src = McapFrames::new(file, Some(topic)).unwrap();
    let mut out = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        out.push(f);
    }
    out
}

fn joint_states(file: &McapFile, topic: &str) -> Vec<JointState> {
    file.messages_on(&[topic])
        .map(|m| JointState::decode(&m.unwrap().data).unwrap())
        .collect()
}

fn json_of(file: &McapFile, topic: &str) -> Vec<serde_json::Value> {
    file.messages_on(&[topic])
        .map(|m| serde_json::from_slice(&m.unwrap().data).unwrap())
        .collect()
}

fn annotations_of(file: &McapFile, topic: &str) -> Vec<ImageAnnotations> {
    file.messages_on(&[topic])
        .map(|m| ImageAnnotations::decode(&m.unwrap().data).unwrap())
        .collect()
}

/// Expected topics: every per-step topic with `n` messages, plus the extras.
fn expect_topics(
    got: &BTreeMap<String, (String, u64)>,
    per_step: &[(&str, &str, u64)],
    what: &str,
) {
    for (topic, schema, n) in per_step {
        let (s, c) = got
            .get(*topic)
            .unwrap_or_else(|| panic!("{what}: no topic {topic} in {:?}", got.keys()));
        assert_eq!((s.as_str(), *c), (*schema, *n), "{what}: topic {topic}");
    }
    assert_eq!(got.len(), per_step.len(), "{what}: topics {:?}", got.keys());
}

const IMAGE: &str = "sensor_msgs/msg/Image";
const INFO: &str = "sensor_msgs/msg/CameraInfo";
const JOINTS: &str = "sensor_msgs/msg/JointState";
const ANN: &str = "foxglove.ImageAnnotations";

/// A plug-socket task that starts at the taught poses without planning (step 1 converges in a
/// few frames) and stops step 2 after 3 frames.
fn short_plug_socket() -> FullTaskScenario {
    let mut s = FullTaskScenario::plug_socket();
    s.step1.start.relative_error = None;
    s.step1.start.position_offset_mm = [0.0, 0.0];
    s.step1.start.orientation_offset_deg = [0.0, 0.0];
    s.step1.control.planning.enabled = false;
    s.step1.control.max_steps = 60;
    s.max_steps = 3;
    s
}

#[test]
fn plug_socket_records_both_steps_and_both_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let sc = short_plug_socket();
    let seed = 2;
    let opts = RecordOptions {
        path: path.clone(),
        frames: FrameCompression::Raw,
        ..Default::default()
    };
    let out = run_full_task_recorded(&sc, seed, None, Some(&opts)).unwrap();
    assert!(out.step1.summary.converged, "{}", out.step1.summary.status);
    let (n1, n2) = (out.step1.records.len() as u64, out.step2.len() as u64);
    assert_eq!(n2, 3, "{}", out.status);
    let n = n1 + n2;
    let file = McapFile::open(&path).unwrap();
    assert_eq!(file.mode(), ReadMode::Indexed);
    let (head, mobile) = (sc.step1.camera.id.clone(), sc.mobile.id.clone());
    let (hi, mi) = (format!("/{head}/image_raw"), format!("/{mobile}/image_raw"));
    let (ha, ma) = (
        format!("/{head}/annotations"),
        format!("/{mobile}/annotations"),
    );
    let got = topics(&file);
    expect_topics(
        &got,
        &[
            (&hi, IMAGE, n),
            (&mi, IMAGE, n2),
            (&format!("/{head}/camera_info"), INFO, 1),
            (&format!("/{mobile}/camera_info"), INFO, 1),
            (&ha, ANN, n),
            (&ma, ANN, n2),
            (TAUGHT_TOPIC, IMAGE, 1),
            (FEATURES_TOPIC, "vservo.Features", n),
            (TASK_ERROR_TOPIC, "vservo.TaskError", n),
            (&joint_state_topic("left"), JOINTS, n),
            (&joint_state_topic("right"), JOINTS, n),
            (&command_topic("left"), JOINTS, n),
            (&command_topic("right"), JOINTS, n),
        ],
        "plug-socket",
    );
    let meta = metadata(&file);
    assert_eq!(meta["demo"], "plug-socket");
    assert_eq!(meta["seed"], "2");
    assert_eq!(meta["image_topics"], format!("{hi},{mi}"));
    let stored: FullTaskScenario = serde_json::from_str(&meta["scenario"]).unwrap();
    assert_eq!(stored, sc);
    // Replay is for pre-alignment recordings: a one-line refusal naming the file.
    let e = read_run_metadata(&file).unwrap_err().to_string();
    assert!(e.contains("run.mcap") && e.contains("plug-socket") && !e.contains('\n'));

    // Step 1's first frame is the run's (saved in the run folder as step1/first_frame.png).
    let head_frames = frames_of(&file, &hi);
    let mobile_frames = frames_of(&file, &mi);
    assert_eq!(head_frames[0].image, out.step1.first_frame.image);
    // Step 2: both cameras re-rendered at the recorded joints and frame index, bit for bit.
    let feats = json_of(&file, FEATURES_TOPIC);
    let left_q = joint_states(&file, &joint_state_topic("left"));
    let right_q = joint_states(&file, &joint_state_topic("right"));
    let right_cmd = joint_states(&file, &command_topic("right"));
    let left_cmd = joint_states(&file, &command_topic("left"));
    let (lp, objects) = set_up_world(&sc, seed).unwrap();
    let mut al = AlignLoop::new(lp, sc.clone(), objects).unwrap();
    assert_eq!(mobile_frames.len() as u64, n2);
    for (k, mobile_frame) in mobile_frames.iter().enumerate() {
        let s = n1 as usize + k;
        assert_eq!(feats[s]["phase"], "step2");
        let idx = feats[s]["frame_index"].as_u64().unwrap();
        let qs = vec![
            DVector::from_vec(left_q[s].position.clone()),
            DVector::from_vec(right_q[s].position.clone()),
        ];
        for (robot, q) in al.pre.world.robots.iter_mut().zip(&qs) {
            *robot = vservo_control::SimRobot::new(robot.chain().clone(), q.clone()).unwrap();
        }
        let w = &al.pre.world;
        let fixed = w
            .render_camera(&w.camera, &w.cam_from_base, &qs, idx)
            .unwrap();
        let pose = al.mobile_cam_from_base().unwrap();
        let mob = al
            .pre
            .world
            .render_camera(&al.mobile_camera, &pose, &qs, idx + 1_000_000)
            .unwrap();
        assert_eq!(
            head_frames[s].image,
            FrameImage::Rgb(fixed.image),
            "fixed {k}"
        );
        assert_eq!(mobile_frame.image, FrameImage::Rgb(mob.image), "mobile {k}");
        let t = (out.step2[k].t_s * 1e9) as u64;
        assert_eq!((head_frames[s].stamp_ns, mobile_frame.stamp_ns), (t, t));
        // Commands: the right arm's step-2 command exactly, the left arm held.
        assert_eq!(right_cmd[s].velocity, out.step2[k].qdot_rad_s);
        assert!(left_cmd[s].velocity.iter().all(|v| *v == 0.0));
        assert_eq!(right_cmd[s].header.stamp_ns, t);
    }
    // Step-2 annotations: per camera, plug and socket centerline + terminal/tip points, a text.
    for topic in [&ha, &ma] {
        let anns = annotations_of(&file, topic);
        let last = anns.last().unwrap();
        let kinds: Vec<PointsType> = last.points.iter().map(|p| p.kind).collect();
        assert_eq!(
            kinds,
            [
                PointsType::LineList,
                PointsType::Points,
                PointsType::LineList,
                PointsType::Points
            ],
            "{topic}"
        );
        assert_eq!(last.points[1].points.len(), 2);
        assert!(last.texts[0].text.starts_with("step 2"), "{topic}");
    }
    let errs = json_of(&file, TASK_ERROR_TOPIC);
    let e: Vec<f64> = serde_json::from_value(errs[n as usize - 1]["error"].clone()).unwrap();
    assert_eq!(e, out.step2[2].error);
}

#[test]
fn peg_in_hole_records_the_rod_features_on_full_size_frames() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("short.json");
    std::fs::write(
        &scenario,
        r#"{"supersample": 1, "max_servo_steps": 3, "threads": 1, "ibvs_trials": 0}"#,
    )
    .unwrap();
    let out = dir.path().join("run");
    let cli = Command::cargo_bin("vservo")
        .unwrap()
        .args(["demo", "peg-in-hole", "--trials", "1", "--seed", "4"])
        .arg("--scenario")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        cli.status.success(),
        "{}",
        String::from_utf8_lossy(&cli.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let n = summary["steps"].as_u64().unwrap();
    assert!(n >= 1);
    let file = McapFile::open(out.join("run.mcap")).unwrap();
    let got = topics(&file);
    expect_topics(
        &got,
        &[
            ("/magazine/image_raw", IMAGE, n),
            ("/magazine/camera_info", INFO, 1),
            ("/magazine/annotations", ANN, n),
            (FEATURES_TOPIC, "vservo.Features", n),
            (TASK_ERROR_TOPIC, "vservo.TaskError", n),
            (&joint_state_topic("kr210"), JOINTS, n),
            (&command_topic("kr210"), JOINTS, n),
        ],
        "peg-in-hole",
    );
    let meta = metadata(&file);
    assert_eq!(
        (meta["demo"].as_str(), meta["method"].as_str()),
        ("peg-in-hole", "adaptive")
    );
    // The frames are the run's: the rod tracker, run on them as the run ran it, gives back the
    // recorded contour points bit for bit.
    let frames = frames_of(&file, "/magazine/image_raw");
    let feats = json_of(&file, FEATURES_TOPIC);
    let anns = annotations_of(&file, "/magazine/annotations");
    let mut tracker = RodTracker::new(RodParams::default()).unwrap();
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.image.dimensions(), (2592, 2048));
        assert!(matches!(f.image, FrameImage::Gray(_)));
        assert_eq!(f.stamp_ns, (k as f64 * 0.05 * 1e9).round() as u64);
        let tracked = if k == 0 {
            tracker.init_auto(f).unwrap()
        } else {
            tracker.track(f).unwrap()
        };
        let Tracked::Tracked(rod) = tracked else {
            panic!("frame {k}: rod lost")
        };
        let rec: Vec<[f64; 2]> =
            serde_json::from_value(feats[k]["rod"]["contour_px"].clone()).unwrap();
        let want: Vec<[f64; 2]> = rod
            .contour_points
            .iter()
            .map(|p| [p.u_px, p.v_px])
            .collect();
        assert_eq!(rec, want, "frame {k}");
        // Annotations: the three tracked segments and the contour points (+ 0.5 px).
        let a = &anns[k];
        assert_eq!(a.points[0].kind, PointsType::LineList);
        assert_eq!(a.points[0].points.len(), 6);
        assert_eq!(a.points[1].points[0], [want[0][0] + 0.5, want[0][1] + 0.5]);
        assert_eq!(a.texts.len(), 1);
    }
    let q = joint_states(&file, &joint_state_topic("kr210"));
    assert_eq!(q[0].name.len(), 6);
    assert_eq!(q[0].name[0], "kr210_joint_1");
    let c = joint_states(&file, &command_topic("kr210"));
    assert!(c.iter().all(|m| m.velocity.iter().all(|v| v.is_finite())));
}

#[test]
fn run_against_the_fake_rsi_controllers_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut sc = PreAlignScenario::builtin();
    sc.start.position_offset_mm = [8.0, 12.0];
    sc.start.orientation_offset_deg = [2.0, 4.0];
    sc.control.max_steps = 4;
    let opts = RunOptions {
        robot: RobotUrl::FakeRsi,
        record: Some(RecordOptions {
            path: path.clone(),
            frames: FrameCompression::Png,
            ..Default::default()
        }),
        ..RunOptions::default()
    };
    let run = run_with_robot(&sc, 3, &opts, None, None).unwrap();
    let recs = &run.outcome.records;
    let n = recs.len() as u64;
    assert_eq!(n, 4, "{}", run.outcome.summary.status);
    let file = McapFile::open(&path).unwrap();
    let cam = &sc.camera.id;
    let it = format!("/{cam}/image/compressed");
    expect_topics(
        &topics(&file),
        &[
            (&it, "sensor_msgs/msg/CompressedImage", n),
            (&format!("/{cam}/camera_info"), INFO, 1),
            (&format!("/{cam}/annotations"), ANN, n),
            (TAUGHT_TOPIC, IMAGE, 1),
            (FEATURES_TOPIC, "vservo.Features", n),
            (TASK_ERROR_TOPIC, "vservo.TaskError", n),
            (&joint_state_topic("left"), JOINTS, n),
            (&joint_state_topic("right"), JOINTS, n),
            (&command_topic("left"), JOINTS, n),
            (&command_topic("right"), JOINTS, n),
        ],
        "run",
    );
    let meta = metadata(&file);
    assert_eq!(meta["demo"], "run");
    assert!(meta["robot"].contains("FakeRsi"), "{}", meta["robot"]);
    let stored = read_run_metadata(&file).unwrap();
    assert_eq!(stored.scenario, sc);
    // Frames (PNG: lossless): step 0 is the run's first frame; step k is the frame rendered at
    // the joint positions the controllers reported, bit for bit.
    let frames = frames_of(&file, &it);
    assert_eq!(frames[0].image, run.outcome.first_frame.image);
    let lp = PreAlignLoop::new(sc.clone(), 3).unwrap();
    let sides = ["left", "right"];
    let qs: Vec<Vec<JointState>> = sides
        .iter()
        .map(|s| joint_states(&file, &joint_state_topic(s)))
        .collect();
    for (k, f) in frames.iter().enumerate().skip(1) {
        let q: Vec<DVector<f64>> = qs
            .iter()
            .map(|v| DVector::from_vec(v[k].position.clone()))
            .collect();
        let want = lp.world.render_at(&q, k as u64).unwrap();
        assert_eq!(f, &want, "frame {k}");
    }
    // Joint states and commands: what the loop saw and commanded, exactly.
    for (i, side) in sides.iter().enumerate() {
        let c = joint_states(&file, &command_topic(side));
        for (k, rec) in recs.iter().enumerate() {
            assert_eq!(qs[i][k].position, rec.arms[i].q_rad, "{side} {k}");
            assert_eq!(c[k].velocity, rec.arms[i].qdot_rad_s, "{side} {k}");
        }
    }
    let anns = annotations_of(&file, &format!("/{cam}/annotations"));
    assert_eq!(anns[1].texts.len(), 2);
    assert_eq!(anns[1].points[0].kind, PointsType::Points);
}
