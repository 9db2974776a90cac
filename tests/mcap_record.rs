//! Recording and replay of `demo pre-align` runs (issue 7): frames round-trip bit-identical,
//! annotations and features survive, and a replay of a recorded closed loop reproduces the
//! recorded commands exactly (and points at the first difference when a command was altered).

use vservo::runtime::recorder::{
    command_topic, joint_state_topic, RecordOptions, FEATURES_TOPIC, TASK_ERROR_TOPIC,
};
use vservo::tasks::pre_align::episode::run_trial_recorded;
use vservo::tasks::pre_align::record::{read_run_metadata, RunRecorder};
use vservo::tasks::pre_align::replay::replay;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::{PreAlignLoop, StepRecord};
use vservo_datasets::mcap::foxglove::{ImageAnnotations, PointsType};
use vservo_datasets::mcap::ros2::JointState;
use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames, ReadMode};
use vservo_datasets::FrameSource;
use vservo_vision::Frame;

/// Run `steps` steps of the loop, recording them; returns the frames and records.
fn record_steps(
    path: &std::path::Path,
    frames_kind: FrameCompression,
    steps: usize,
    alter_step: Option<usize>,
) -> (Vec<Frame>, Vec<StepRecord>) {
    let scenario = PreAlignScenario::builtin();
    let mut lp = PreAlignLoop::new(scenario.clone(), 3).unwrap();
    let taught = lp.world.taught_frame().unwrap();
    let first = lp
        .world
        .render_at(&lp.joint_positions().unwrap(), 0)
        .unwrap();
    let opts = RecordOptions {
        path: path.to_path_buf(),
        frames: frames_kind,
        ..Default::default()
    };
    let mut r = RunRecorder::create(&opts, &scenario, 3, &lp, &taught).unwrap();
    let (mut frames, mut recs) = (Vec::new(), Vec::new());
    for step in 0..steps {
        let f = lp.next_frame().unwrap();
        let mut rec = lp.step_on_frame(f.as_ref()).unwrap();
        if alter_step == Some(step) {
            rec.arms[1].qdot_rad_s[2] += 1e-12;
        }
        let frame = f.unwrap_or_else(|| first.clone());
        r.record_step(step, &frame, &rec).unwrap();
        frames.push(frame);
        recs.push(rec);
    }
    r.finish().unwrap();
    (frames, recs)
}

#[test]
fn frames_annotations_and_features_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    for kind in [FrameCompression::Raw, FrameCompression::Png] {
        let path = dir.path().join(format!("{kind:?}.mcap"));
        let (frames, recs) = record_steps(&path, kind, 6, None);
        let file = McapFile::open(&path).unwrap();
        assert_eq!(file.mode(), ReadMode::Indexed);
        let run = read_run_metadata(&file).unwrap();
        assert_eq!(run.seed, 3);
        assert_eq!(run.scenario.name, PreAlignScenario::builtin().name);
        assert_eq!(file.attachments().unwrap()[0].name, "scenario.json");
        // Frames: bit-identical, stamps from the simulation clock.
        let mut src = McapFrames::new(&file, Some(&run.image_topic)).unwrap();
        for (k, want) in frames.iter().enumerate() {
            let got = src.next_frame().unwrap().unwrap();
            assert_eq!(&got, want, "{kind:?} frame {k}");
            assert_eq!(got.stamp_ns, (k as f64 * 0.04 * 1e9).round() as u64);
        }
        assert!(src.next_frame().unwrap().is_none());
        // Annotations: the current features (shifted to Foxglove's pixel-corner origin) and a
        // line from each to its reference; one text per arm.
        let cam = &PreAlignScenario::builtin().camera.id;
        let ann_topic = format!("/{cam}/annotations");
        let anns: Vec<ImageAnnotations> = file
            .messages_on(&[ann_topic.as_str()])
            .map(|m| ImageAnnotations::decode(&m.unwrap().data).unwrap())
            .collect();
        assert_eq!(anns.len(), recs.len());
        for (a, rec) in anns.iter().zip(&recs) {
            assert_eq!(a.texts.len(), rec.arms.len());
            for (k, arm) in rec.arms.iter().enumerate() {
                let pts = &a.points[3 * k];
                assert_eq!(pts.kind, PointsType::Points);
                let want: Vec<[f64; 2]> = arm
                    .s_px
                    .chunks(2)
                    .map(|c| [c[0] + 0.5, c[1] + 0.5])
                    .collect();
                assert_eq!(pts.points, want);
                let lines = &a.points[3 * k + 2];
                assert_eq!(lines.kind, PointsType::LineList);
                assert_eq!(lines.points.len(), 2 * want.len());
                assert_eq!(
                    lines.points[1],
                    [arm.target_px[0] + 0.5, arm.target_px[1] + 0.5]
                );
            }
        }
        // Features and task errors (JSON), joint states and commands (CDR) survive exactly.
        let feats: Vec<serde_json::Value> = file
            .messages_on(&[FEATURES_TOPIC])
            .map(|m| serde_json::from_slice(&m.unwrap().data).unwrap())
            .collect();
        let errs = file.messages_on(&[TASK_ERROR_TOPIC]).count();
        assert_eq!((feats.len(), errs), (recs.len(), recs.len()));
        for (f, rec) in feats.iter().zip(&recs) {
            for (k, arm) in rec.arms.iter().enumerate() {
                let s: Vec<f64> = serde_json::from_value(f["arms"][k]["s_px"].clone()).unwrap();
                assert_eq!(s, arm.s_px);
            }
        }
        for (k, side) in ["left", "right"].iter().enumerate() {
            let q: Vec<JointState> = file
                .messages_on(&[joint_state_topic(side).as_str()])
                .map(|m| JointState::decode(&m.unwrap().data).unwrap())
                .collect();
            let c: Vec<JointState> = file
                .messages_on(&[command_topic(side).as_str()])
                .map(|m| JointState::decode(&m.unwrap().data).unwrap())
                .collect();
            for ((q, c), rec) in q.iter().zip(&c).zip(&recs) {
                assert_eq!(q.position, rec.arms[k].q_rad);
                assert_eq!(c.velocity, rec.arms[k].qdot_rad_s);
                assert_eq!(q.name[0], format!("{side}_joint_1"));
            }
        }
    }
}

#[test]
fn replay_of_a_recorded_closed_loop_reproduces_the_commands_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let scenario = PreAlignScenario::builtin();
    let opts = RecordOptions {
        path: path.clone(),
        frames: FrameCompression::Raw,
        ..Default::default()
    };
    let (outcome, _) = run_trial_recorded(&scenario, 1, None, Some(&opts)).unwrap();
    assert!(outcome.summary.converged, "{}", outcome.summary.status);
    let r = replay(&path, false).unwrap();
    assert!(r.identical(), "{:?}", r.first_difference);
    assert!(r.setup_frames_identical);
    assert_eq!(r.steps, outcome.summary.steps);
    assert_eq!(r.values_compared, outcome.summary.steps * 14);
}

#[test]
fn replay_reports_the_first_difference() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("altered.mcap");
    record_steps(&path, FrameCompression::Raw, 8, Some(5));
    let r = replay(&path, false).unwrap();
    let d = r.first_difference.expect("a difference");
    assert!(
        d.starts_with("step 5 (t = 0.200 s), right arm, joint 3"),
        "{d}"
    );
    assert_eq!(r.steps, 6);
}
