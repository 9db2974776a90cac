//! `vservo replay run.mcap`: feed the frames of a recorded `demo pre-align` run through the same
//! vision and control configuration (the scenario and seed stored in the file) and compare the
//! joint-velocity commands with the recorded ones, bit for bit.
//!
//! The loop is rebuilt from the stored scenario and seed: taught poses, start poses, desired
//! features and tracker seeds are computed again as in the recorded run (these come from the
//! model and from the frames rendered at set-up, which are checked against the recorded taught
//! frame and step-0 frame). From step 1 on, every frame the trackers see is the recorded one,
//! and the simulated arms integrate the replayed commands.

use super::record::read_run_metadata;
use crate::runtime::recorder::{command_topic, TAUGHT_TOPIC};
use crate::tasks::pre_align::PreAlignLoop;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;
use vservo_datasets::mcap::ros2::JointState;
use vservo_datasets::mcap::{McapFile, McapFrames};

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// Steps replayed.
    pub steps: usize,
    /// Joint-velocity values compared.
    pub values_compared: usize,
    /// The first difference, `None` when every command is identical.
    pub first_difference: Option<String>,
    /// The frames rendered at set-up equal the recorded taught frame and step-0 frame.
    pub setup_frames_identical: bool,
}

impl ReplayReport {
    /// True when the replay reproduced every recorded command exactly.
    pub fn identical(&self) -> bool {
        self.first_difference.is_none()
    }
}

/// Replay `path` (see the module doc).
pub fn replay(path: &Path, progress: bool) -> Result<ReplayReport> {
    replay_live(path, progress, None)
}

/// [`replay`], streaming each replayed step to a live view as the recorder formats it (the
/// recorded frame, the replayed features, errors, joints and commands).
pub fn replay_live(
    path: &Path,
    progress: bool,
    live: Option<&crate::runtime::live::LiveLink>,
) -> Result<ReplayReport> {
    let file = McapFile::open(path)?;
    let run = read_run_metadata(&file)?;
    if serde_json::to_string(&run.scenario)? != run.scenario_json {
        eprintln!(
            "warning: {}: the stored scenario does not re-serialise identically (numbers may have lost bits)",
            path.display()
        );
    }
    let mut lp = PreAlignLoop::new(run.scenario.clone(), run.seed)
        .with_context(|| format!("{}: rebuilding the recorded loop", path.display()))?;
    let sides: Vec<String> = lp
        .ctl
        .arms
        .iter()
        .map(|a| a.side.name().to_string())
        .collect();
    // Recorded commands per arm, in step order.
    let mut recorded: Vec<Vec<Vec<f64>>> = vec![Vec::new(); sides.len()];
    let topics: Vec<String> = sides.iter().map(|s| command_topic(s)).collect();
    let topic_refs: Vec<&str> = topics.iter().map(String::as_str).collect();
    for m in file.messages_on(&topic_refs) {
        let m = m?;
        let k = topics
            .iter()
            .position(|t| *t == m.channel.topic)
            .unwrap_or(0);
        let js = JointState::decode(&m.data).map_err(|p| {
            anyhow::anyhow!(
                "{}: topic `{}` message {}: {p}",
                path.display(),
                m.channel.topic,
                recorded[k].len()
            )
        })?;
        recorded[k].push(js.velocity);
    }
    let n_steps = recorded.first().map_or(0, Vec::len);
    if n_steps == 0 {
        bail!("{}: no recorded joint commands", path.display());
    }
    if recorded.iter().any(|r| r.len() != n_steps) {
        bail!(
            "{}: the arms have different numbers of recorded commands ({:?})",
            path.display(),
            recorded.iter().map(Vec::len).collect::<Vec<_>>()
        );
    }
    // Set-up frames: what PreAlignLoop::new rendered against what was recorded.
    let mut setup_same = true;
    {
        let mut taught = McapFrames::new(&file, Some(TAUGHT_TOPIC))?;
        if let Some(t) = vservo_datasets::FrameSource::next_frame(&mut taught)? {
            setup_same &= t.image == lp.world.taught_frame()?.image;
        }
    }
    let mut streamed = match live {
        Some(l) => Some(super::record::RunRecorder::create(
            &crate::runtime::recorder::RecordOptions {
                live: Some(l.clone()),
                live_only: true,
                ..Default::default()
            },
            &run.scenario,
            run.seed,
            &lp,
            &lp.world.taught_frame()?,
        )?),
        None => None,
    };
    let mut frames = McapFrames::new(&file, Some(&run.image_topic))?;
    let bar = if progress {
        ProgressBar::new(n_steps as u64).with_style(
            ProgressStyle::with_template("replay [{bar:30}] {pos}/{len} steps")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
    } else {
        ProgressBar::hidden()
    };
    let mut report = ReplayReport {
        steps: 0,
        values_compared: 0,
        first_difference: None,
        setup_frames_identical: true,
    };
    #[allow(clippy::needless_range_loop)] // `step` also names the step in the report.
    for step in 0..n_steps {
        let Some(frame) = vservo_datasets::FrameSource::next_frame(&mut frames)? else {
            report.first_difference = Some(format!(
                "the recording has {n_steps} commands per arm but only {step} frames"
            ));
            break;
        };
        let rec = if step == 0 {
            let first = lp.world.render_at(&lp.joint_positions()?, 0)?;
            setup_same &= first.image == frame.image;
            lp.step_on_frame(None)?
        } else {
            lp.step_on_frame(Some(&frame))?
        };
        report.steps += 1;
        bar.inc(1);
        if let Some(s) = streamed.as_mut() {
            s.record_step(step, &frame, &rec)?;
        }
        for (k, arm) in rec.arms.iter().enumerate() {
            let Some(want) = recorded[k].get(step) else {
                break;
            };
            if want.len() != arm.qdot_rad_s.len() {
                report.first_difference = Some(format!(
                    "step {step} (t = {:.3} s), {} arm: {} recorded joint velocities, {} replayed",
                    rec.t_s,
                    sides[k],
                    want.len(),
                    arm.qdot_rad_s.len()
                ));
                break;
            }
            for (j, (r, p)) in want.iter().zip(&arm.qdot_rad_s).enumerate() {
                report.values_compared += 1;
                if r.to_bits() != p.to_bits() {
                    report.first_difference = Some(format!(
                        "step {step} (t = {:.3} s), {} arm, joint {}: recorded {r:e} rad/s, replayed {p:e} rad/s (difference {:e})",
                        rec.t_s,
                        sides[k],
                        j + 1,
                        p - r
                    ));
                    break;
                }
            }
            if report.first_difference.is_some() {
                break;
            }
        }
        if report.first_difference.is_some() {
            break;
        }
    }
    bar.finish_and_clear();
    report.setup_frames_identical = setup_same;
    Ok(report)
}
