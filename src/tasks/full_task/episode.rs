//! A full-task run: step 1, the posture restoration between the steps, step 2.

#[allow(unused_imports)]
use super::*;
use crate::runtime::summary::RunStatus;
use crate::tasks::pre_align::episode::{demo_limits, run_episode};
use crate::tasks::pre_align::PreAlignLoop;
use anyhow::Result;
use nalgebra::DVector;
use vservo_control::posture_step;
use vservo_control::Robot;
use vservo_vision::{Frame, FrameImage};

/// Everything a full run produced.
pub struct FullTaskOutcome {
    /// Step 1 (pre-alignment) result.
    pub step1: crate::tasks::pre_align::episode::RunOutcome,
    /// Control periods of the posture restoration between the steps ([`restore_posture`]).
    pub posture_steps: usize,
    /// Step 2 records.
    pub step2: Vec<AlignRecord>,
    /// Switch instants of the sub-tasks (name, time s).
    pub switches: Vec<(String, f64)>,
    /// Step 2 done.
    pub converged: bool,
    /// How it ended.
    pub status: RunStatus,
    /// Final relative position error, mm (base axes).
    pub final_position_error_mm: [f64; 3],
    /// Final relative orientation error, deg (base axes).
    pub final_orientation_error_deg: [f64; 3],
    /// Initial relative position error (step 1 start), mm.
    pub initial_position_error_mm: [f64; 3],
    /// Initial relative orientation error (step 1 start), deg.
    pub initial_orientation_error_deg: [f64; 3],
    /// Last fixed and mobile frames.
    pub last_frames: (Frame, Frame),
}

/// Between the steps: each arm moves in the null space of its tool Jacobian (the tool, the held
/// object and the markers stay where step 1 left them) back towards its taught joint posture.
/// Step 1 servoes the tool pose only, and a 7-joint arm can reach it with its elbow elsewhere,
/// which points the forearm's mobile camera away from the objects (2 of 10 Monte-Carlo trials
/// before the step-1 posture term). This is a descent along the self-motion only: it removes a
/// residual elbow offset, but it could not bring back the elbow of those two trials, which
/// stopped at a local minimum far from the taught joints - the step-1 posture term
/// ([`vservo_control::IbvsOptions::posture_gain`]) is what fixed them. Runs until the
/// null-space part of the posture error is below 1 mrad or `max_steps` periods; returns the
/// periods used. Not in the paper (its trials start from taught poses whose elbow the operator
/// chose).
pub fn restore_posture(lp: &mut PreAlignLoop, max_steps: usize) -> Result<usize> {
    let gain = 2.0; // 1/s
    let tol = lp.ctl.scenario.law.pinv_tolerance;
    for k in 0..max_steps {
        let mut worst: f64 = 0.0;
        let mut commands = Vec::new();
        let qs = lp.world.joint_positions()?;
        for (arm, q) in lp.ctl.arms.iter().zip(&qs) {
            // At most 0.2 of each joint's speed limit, as the control laws.
            let p = posture_step(&arm.chain, q, &arm.taught_q, gain, tol, 0.2)?;
            worst = worst.max(p.null_space_error_amax_rad);
            commands.push(p.qdot_rad_s);
        }
        if worst < 1e-3 {
            return Ok(k);
        }
        // Each command for one period, then at rest.
        for (robot, qdot) in lp.world.robots.iter_mut().zip(&commands) {
            robot.command_joint_velocities(qdot)?;
            robot.advance(lp.world.scenario.control.dt_s)?;
            robot.stop()?;
        }
        lp.ctl.step_count += 1;
    }
    Ok(max_steps)
}

/// Run step 1 then step 2.
pub fn run_full_task(
    scenario: &FullTaskScenario,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FullTaskOutcome> {
    run_full_task_recorded(scenario, seed, progress, None)
}

/// [`run_full_task`], recording both steps as MCAP when `record` is given
/// ([`crate::tasks::full_task::record::full_task_step1`], [`crate::tasks::full_task::record::FullTaskRecorder`]).
pub fn run_full_task_recorded(
    scenario: &FullTaskScenario,
    seed: u64,
    progress: Option<&indicatif::ProgressBar>,
    record: Option<&crate::runtime::recorder::RecordOptions>,
) -> Result<FullTaskOutcome> {
    let (mut world, objects) = set_up_world(scenario, seed)?;
    let (step1, recorder) = run_episode(
        &mut world,
        demo_limits(&scenario.step1),
        progress,
        None,
        |lp, taught| {
            record
                .map(|r| super::record::full_task_step1(r, scenario, seed, lp, taught))
                .transpose()
        },
    )?;
    let posture_steps = if step1.summary.converged {
        restore_posture(&mut world, 250)?
    } else {
        0
    };
    let mut al = AlignLoop::new(world, scenario.clone(), objects)?;
    let mut recorder = recorder
        .map(|r| crate::tasks::full_task::record::FullTaskRecorder::start(r, &al))
        .transpose()?;
    // Initial relative error: re-created from the step 1 start joints.
    let (ip, ir) = {
        let saved: Vec<DVector<f64>> = al.pre.world.joint_positions()?;
        let starts: Vec<DVector<f64>> = step1
            .records
            .first()
            .map(|r| {
                r.arms
                    .iter()
                    .map(|a| DVector::from_vec(a.q_rad.clone()))
                    .collect()
            })
            .unwrap_or_default();
        for (robot, q) in al.pre.world.robots.iter_mut().zip(&starts) {
            *robot = vservo_control::SimRobot::new(robot.chain().clone(), q.clone())?;
        }
        let e = al.relative_error()?;
        for (robot, q) in al.pre.world.robots.iter_mut().zip(&saved) {
            *robot = vservo_control::SimRobot::new(robot.chain().clone(), q.clone())?;
        }
        e
    };
    let mut records = Vec::new();
    let mut status = RunStatus::Ok;
    if !step1.summary.converged {
        status = RunStatus::Step1NotConverged(Box::new(step1.summary.status.clone()));
    } else {
        while !al.done() {
            if al.steps >= scenario.max_steps {
                status = RunStatus::Step2BudgetExhausted {
                    steps: scenario.max_steps,
                };
                break;
            }
            let q_before = match recorder {
                Some(_) => al.pre.world.joint_positions()?,
                None => Vec::new(),
            };
            records.push(al.step()?);
            if let (Some(r), Some(last)) = (recorder.as_mut(), records.last()) {
                r.record_step(&al, &q_before, last)?;
            }
            if let Some(p) = progress {
                p.inc(1);
            }
            if let Some(why) = &al.stopped {
                status = RunStatus::Step2Stopped {
                    reason: why.clone(),
                };
                break;
            }
        }
    }
    let switches = al
        .ctl
        .active
        .events()
        .iter()
        .map(|ev| {
            (
                ev.activated.name().to_string(),
                al.start_s + ev.update as f64 * al.pre.ctl.scenario.control.dt_s,
            )
        })
        .collect();
    let (p, r) = al.relative_error()?;
    let qs = al.pre.world.joint_positions()?;
    let idx = (al.pre.ctl.step_count + al.steps) as u64 + 7;
    let ff = al.pre.world.render_camera(
        &al.pre.world.camera.clone(),
        &al.pre.world.cam_from_base.clone(),
        &qs,
        idx,
    )?;
    let mp = al.mobile_cam_from_base()?;
    let fm = al
        .pre
        .world
        .render_camera(&al.mobile_camera.clone(), &mp, &qs, idx)?;
    let converged = al.done() && status.is_ok();
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(FullTaskOutcome {
        step1,
        posture_steps,
        step2: records,
        switches,
        converged,
        status,
        final_position_error_mm: p,
        final_orientation_error_deg: r,
        initial_position_error_mm: ip,
        initial_orientation_error_deg: ir,
        last_frames: (
            Frame::new(0, "head_left", FrameImage::Rgb(ff.image)),
            Frame::new(0, al.scenario.mobile.id.clone(), FrameImage::Rgb(fm.image)),
        ),
    })
}
