//! The real-time pipeline without a camera: a source and a processing stage driven step by step
//! through channels (no sleeps), so the interleavings are exactly the ones the test chooses.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::time::Duration;
use vservo_datasets::live::{
    CaptureCounters, LiveFrame, LiveSource, Pipeline, PipelineEvent, PipelineOptions,
};
use vservo_datasets::{DatasetsError, Result};
use vservo_vision::{Frame, FrameImage};

/// What the test tells the source to do next.
enum Step {
    Frame(u64),
    Fail(&'static str),
    End,
}

/// A source that announces each `next_live` call on `asked` (so the test knows the previous
/// frame was handed to the queue) and then waits for the test's next step.
struct Scripted {
    asked: Sender<()>,
    steps: Receiver<Step>,
    frames: u64,
}

impl LiveSource for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }

    fn next_live(&mut self) -> Result<Option<LiveFrame>> {
        let _ = self.asked.send(());
        match self.steps.recv() {
            Ok(Step::Frame(id)) => {
                self.frames += 1;
                Ok(Some(LiveFrame {
                    frame: Frame::new(
                        id * 1000,
                        "scripted",
                        FrameImage::Gray(image::GrayImage::new(4, 4)),
                    ),
                    frame_id: id,
                    arrival_ns: vservo_datasets::live::host_now_ns(),
                    pixel_format: "Mono8".into(),
                }))
            }
            Ok(Step::Fail(why)) => Err(DatasetsError::Live {
                camera: "scripted".into(),
                problem: why.into(),
            }),
            Ok(Step::End) | Err(_) => Ok(None),
        }
    }

    fn counters(&self) -> CaptureCounters {
        CaptureCounters {
            frames: self.frames,
            ..Default::default()
        }
    }
}

struct Harness {
    pipeline: Pipeline<u64>,
    asked: Receiver<()>,
    steps: Sender<Step>,
    started: Receiver<u64>,
    gate: Sender<()>,
}

/// A pipeline whose processing reports each frame it starts on `started` and then waits for
/// one `gate` message (the slow consumer).
fn harness() -> Harness {
    let (asked_tx, asked) = channel();
    let (steps, steps_rx) = channel();
    let (started_tx, started) = channel();
    let (gate, gate_rx) = channel::<()>();
    let source = Scripted {
        asked: asked_tx,
        steps: steps_rx,
        frames: 0,
    };
    let pipeline = Pipeline::spawn(
        source,
        Box::new(move |f: &LiveFrame| {
            let _ = started_tx.send(f.frame_id);
            gate_rx.recv().map_err(|_| "gate closed".to_string())?;
            Ok(f.frame_id)
        }),
        None,
        PipelineOptions::default(),
    );
    Harness {
        pipeline,
        asked,
        steps,
        started,
        gate,
    }
}

impl Harness {
    /// Hand frame `id` to the source and wait until the capture thread has queued it (it asks
    /// for the next step only after `put`).
    fn feed(&self, id: u64) {
        self.steps.send(Step::Frame(id)).unwrap();
        self.asked.recv().unwrap();
    }
}

#[test]
fn a_slow_consumer_only_ever_gets_the_newest_frame() {
    let h = harness();
    h.asked.recv().unwrap(); // the capture thread waits for its first frame
    h.feed(0);
    assert_eq!(h.started.recv().unwrap(), 0);
    let mut rng = ChaCha8Rng::seed_from_u64(91);
    let (mut next, mut expected_drops, mut processed) = (1u64, 0u64, 1u64);
    let mut last_out = None;
    for _ in 0..200 {
        // While the processing is busy with the previous frame, a burst of 1..=6 frames arrives.
        let burst = rng.gen_range(1..=6u64);
        for _ in 0..burst {
            h.feed(next);
            next += 1;
        }
        expected_drops += burst - 1;
        let newest = next - 1;
        h.gate.send(()).unwrap(); // the slow stage finishes its frame ...
                                  // ... and the next frame it starts is the newest one, never an older one.
        assert_eq!(h.started.recv().unwrap(), newest);
        processed += 1;
        // The consumer side: outputs strictly increase.
        if let Some(PipelineEvent::Output(p)) = h.pipeline.recv_timeout(Duration::from_secs(10)) {
            assert!(last_out.is_none_or(|l| p.output > l));
            assert_eq!(p.output, p.metrics.frame_id);
            last_out = Some(p.output);
        }
    }
    h.gate.send(()).unwrap();
    h.steps.send(Step::End).unwrap();
    let m = h.pipeline.stop();
    assert_eq!(m.queue.dropped, expected_drops, "{m:?}");
    assert_eq!(m.queue.put, next);
    assert_eq!(m.processed, processed);
    assert_eq!(m.queue.taken, processed);
    assert_eq!(m.capture.frames, next);
    assert_eq!(m.failure, None);
}

/// The safety rule: after the source fails, the consumer (a control loop) gets `Failed` at once
/// and never another feature, even one processed before the failure and not yet taken.
#[test]
fn a_failing_source_stops_the_command_stream() {
    let h = harness();
    h.asked.recv().unwrap();
    let mut commands = Vec::new();
    for id in 0..5u64 {
        h.feed(id);
        assert_eq!(h.started.recv().unwrap(), id);
        h.gate.send(()).unwrap();
        match h.pipeline.recv_timeout(Duration::from_secs(10)) {
            Some(PipelineEvent::Output(p)) => commands.push(p.output),
            other => panic!("{other:?}"),
        }
    }
    // Frame 5 is being processed (the stage is stuck on it) when the camera fails: the consumer
    // learns of the failure without waiting for the stage.
    h.feed(5);
    assert_eq!(h.started.recv().unwrap(), 5);
    h.steps.send(Step::Fail("cable pulled")).unwrap();
    let reason = match h.pipeline.recv_timeout(Duration::from_secs(10)) {
        Some(PipelineEvent::Failed(why)) => why,
        other => panic!("{other:?}"),
    };
    assert!(
        reason.contains("scripted") && reason.contains("cable pulled"),
        "{reason}"
    );
    // The stage finishes frame 5 after the failure: its features are refused.
    h.gate.send(()).unwrap();
    assert_eq!(commands, vec![0, 1, 2, 3, 4]);
    // Sticky: no feature after a failure.
    for _ in 0..3 {
        assert_eq!(
            h.pipeline.recv_timeout(Duration::from_millis(1)),
            Some(PipelineEvent::Failed(reason.clone()))
        );
    }
    let m = h.pipeline.stop();
    assert_eq!(m.failure.as_deref(), Some(reason.as_str()));
}

#[test]
fn a_failing_stage_stops_the_pipeline() {
    let (asked_tx, _asked) = channel();
    let (steps, steps_rx) = channel();
    let source = Scripted {
        asked: asked_tx,
        steps: steps_rx,
        frames: 0,
    };
    let pipeline: Pipeline<u64> = Pipeline::spawn(
        source,
        Box::new(|f: &LiveFrame| Err(format!("tracker lost everything at {}", f.frame_id))),
        None,
        PipelineOptions::default(),
    );
    steps.send(Step::Frame(7)).unwrap();
    match pipeline.recv_timeout(Duration::from_secs(10)) {
        Some(PipelineEvent::Failed(why)) => {
            assert!(why.contains("processing frame 7") && why.contains("lost everything"))
        }
        other => panic!("{other:?}"),
    }
    drop(steps); // the capture thread sees the end of the script and exits
    let m = pipeline.stop();
    assert!(m.failure.is_some());
}

#[test]
fn the_end_of_a_source_is_finished_not_failed() {
    let h = harness();
    h.asked.recv().unwrap();
    h.feed(0);
    h.steps.send(Step::End).unwrap();
    assert_eq!(h.started.recv().unwrap(), 0);
    h.gate.send(()).unwrap();
    let mut got = Vec::new();
    loop {
        match h.pipeline.recv_timeout(Duration::from_secs(10)) {
            Some(PipelineEvent::Output(p)) => got.push(p.output),
            Some(PipelineEvent::Finished) => break,
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(got, vec![0]);
    assert_eq!(h.pipeline.stop().failure, None);
}

/// `reinit = true` of a line tracker file: a frame where the line is lost is followed by a new
/// start from `init` (what a live view needs when its edge leaves the image).
#[test]
fn a_lost_line_starts_again_from_init_when_asked() {
    use vservo::tools::track_mcap::{FrameTracker, TrackerConfig};
    let step = |edge: bool| {
        Frame::new(
            0,
            "synthetic",
            FrameImage::Gray(image::GrayImage::from_fn(80, 60, |x, _| {
                image::Luma([if !edge {
                    100
                } else if x < 40 {
                    30
                } else {
                    220
                }])
            })),
        )
    };
    let cfg = |reinit: bool| -> TrackerConfig {
        toml::from_str(&format!(
            "kind = \"line\"\ninit = [39.5, 10.0, 39.5, 50.0]\nreinit = {reinit}\n"
        ))
        .unwrap()
    };
    let mut with = FrameTracker::new(&cfg(true)).unwrap();
    assert_eq!(with.track(&step(true)).unwrap().tracked, 1);
    assert_eq!(
        with.track(&step(false)).unwrap().lost,
        1,
        "nothing to track"
    );
    let again = with.track(&step(true)).unwrap();
    assert_eq!(again.tracked, 1, "{:?}", again.rows);
    // The line found again is the step at x = 39.5 (between the dark and bright columns).
    for p in &again.points {
        assert!((p.u_px - 39.5).abs() < 0.6, "{p:?}");
    }
}
