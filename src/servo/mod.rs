//! `vservo servo`: visual servoing of a user's own cell, live. The camera's capture thread keeps
//! the newest frame (the live pipeline of `datasets`), a processing thread detects the AprilTag
//! and estimates its pose with the task's camera model (for the depths), and the control thread
//! turns each processed frame into one joint-velocity command ([`law`]) that goes to the driver
//! (RSI at 4 ms, MotoROS streaming) through its safety layer, with the command's age (capture
//! stamp to now) so the watchdog ramps to zero on stale features.
//!
//! The controller knows only what the task file gives it (nominal URDF, camera_info, hand-eye
//! pose, tag size and goal) and its own measurements; it never sees a truth. The end:
//! `converged` (mean corner error under the threshold for N frames), `target lost` (unseen for
//! the timeout: the robot is commanded zero at the first frame without the tag), `camera failed`
//! / `camera stopped` (no frame for the timeout), `robot error` (the driver failed: controller
//! silent, link lost), `interrupted` (Ctrl-C) or `step budget exhausted` (`--duration-s`). Every
//! end commands zero first.

pub mod law;
pub mod measure;
pub mod record;
pub mod task;
pub mod teach;
pub mod uncalibrated;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use nalgebra::DVector;
use serde::Serialize;
use vservo_calib::ImagePoint;
use vservo_control::robot::motoros::{MotorosConfig, MotorosDriver};
use vservo_control::robot::rsi::{RsiConfig, RsiDriver};
use vservo_control::robot::ur::{UrConfig, UrDriver};
use vservo_control::{IbvsOptions, Robot};
use vservo_datasets::live::{
    host_now_ns, percentile, CameraSettings, LiveCamera, Pipeline, PipelineEvent, PipelineOptions,
};

use law::{project_corners, EyeInHandLaw, EyeToHandLaw, ServoLaw};
#[cfg(test)]
use measure::order_markers_cyclic;
pub use measure::TargetMeasurement;
pub(crate) use measure::{detector_process, order_like};
pub use task::Task;

/// One row of `steps.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct ServoStep {
    /// Seconds since the first frame.
    pub t_s: f64,
    /// Camera frame id.
    pub frame_id: u64,
    /// The tag was seen.
    pub seen: bool,
    /// Mean corner error, px (NaN when unseen).
    pub mean_error_px: f64,
    /// Capture stamp to the frame's arrival on this host, ms (exposure, readout, transport; NaN
    /// on a camera clock that is not the host's).
    pub capture_to_arrival_ms: f64,
    /// Capture stamp to features, ms.
    pub capture_to_feature_ms: f64,
    /// Features to command sent, ms.
    pub feature_to_command_ms: f64,
    /// Capture stamp to command sent, ms.
    pub capture_to_command_ms: f64,
    /// Largest |q̇|, rad/s.
    pub max_qdot_rad_s: f64,
    /// Age of the frame when its command was sent, ms (see [`task::ClockMode`]).
    pub frame_age_ms: f64,
    /// What the loop did: `servo`, or why it commanded zero.
    pub action: String,
}

/// Something the loop did outside its normal stepping (in `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct ServoEvent {
    /// Seconds since the first frame.
    pub t_s: f64,
    /// What happened.
    pub what: String,
}

/// Task-specific part of `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ServoDetails {
    /// Frames processed.
    pub frames: u64,
    /// Frames without the tag.
    pub frames_without_target: u64,
    /// Frames the pipeline dropped (newest wins) or the camera lost.
    pub frames_dropped: u64,
    /// Capture -> command latency, ms.
    pub latency_capture_to_command_ms_p50: f64,
    /// Capture -> command latency, ms.
    pub latency_capture_to_command_ms_p99: f64,
    /// Capture -> arrival on this host, ms (NaN on a camera clock).
    pub latency_capture_to_arrival_ms_p50: f64,
    /// Capture -> arrival on this host, ms (NaN on a camera clock).
    pub latency_capture_to_arrival_ms_p99: f64,
    /// Capture -> features latency, ms.
    pub latency_capture_to_feature_ms_p50: f64,
    /// Capture -> features latency, ms.
    pub latency_capture_to_feature_ms_p99: f64,
    /// Features -> command latency, ms.
    pub latency_feature_to_command_ms_p99: f64,
    /// Frames older than the safety layer's `max_feature_age_s` (not servoed on).
    pub frames_stale: u64,
    /// The camera clock the frame ages were measured on (`host` or `device`).
    pub camera_clock: String,
    /// Steps written to run.mcap.
    pub recorded_steps: u64,
    /// Steps not recorded because the writer was behind.
    pub recording_dropped: u64,
    /// Zero commands and other events, in order.
    pub events: Vec<ServoEvent>,
    /// The driver and its address.
    pub link: String,
    /// Why the position errors are null.
    pub note: String,
}

/// How `vservo servo` runs.
#[derive(Debug, Clone, Default)]
pub struct ServoOptions {
    /// Run folder.
    pub out: Option<PathBuf>,
    /// Stop after this long, seconds.
    pub duration_s: Option<f64>,
    /// Recording: `out/run.mcap` by default when `out` is set; this path instead; none with
    /// `no_record`.
    pub record: Option<PathBuf>,
    /// Do not record.
    pub no_record: bool,
    /// Stream what is recorded to this live view too.
    pub live: Option<crate::runtime::live::LiveLink>,
}

/// The robot, through its driver.
pub(crate) fn connect(task: &Task) -> Result<(Box<dyn Robot>, String)> {
    match &task.url {
        task::RobotUrl::Rsi(addr) => {
            let config = RsiConfig {
                safety: task.safety.clone(),
                settle: false,
                ..RsiConfig::default()
            };
            let driver = RsiDriver::bind(addr, task.chain.clone(), config)
                .with_context(|| format!("rsi://{addr}"))?;
            driver
                .wait_running(10.0)
                .with_context(|| format!("rsi://{addr}: no RSI telegrams from the controller"))?;
            let name = format!("RSI {addr}");
            Ok((Box::new(driver), name))
        }
        task::RobotUrl::Motoros(host, port, group) => {
            let config = MotorosConfig {
                host: host.clone(),
                motion_port: *port,
                state_port: port + 1,
                safety: task.safety.clone(),
                settle: false,
                ..MotorosConfig::default()
            };
            let driver = MotorosDriver::connect(config, vec![(*group, task.chain.clone())])
                .with_context(|| format!("motoros://{host}:{port}"))?;
            let arm = driver
                .arms()
                .into_iter()
                .next()
                .context("MotoROS: no group")?;
            let name = format!("MotoROS {host}:{port} group {group}");
            Ok((Box::new(arm), name))
        }
        task::RobotUrl::Ur(host, port) => {
            let config = UrConfig {
                host: host.clone(),
                rtde_port: *port,
                script_port: port - 2,
                safety: task.safety.clone(),
                settle: false,
                ..UrConfig::default()
            };
            let driver = UrDriver::connect(task.chain.clone(), config)
                .with_context(|| format!("ur://{host}:{port}"))?;
            let name = format!("UR {host}:{port}");
            Ok((Box::new(driver), name))
        }
        task::RobotUrl::Sim(q0) => {
            let robot = vservo_control::RealTimeSim::start(
                task.chain.clone(),
                task.safety.clone(),
                DVector::from_column_slice(q0),
                0.004,
            )
            .context("url = \"sim\"")?;
            Ok((Box::new(robot), "sim (dry run: no controller)".to_string()))
        }
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// The age of frames, on the clock [`task::ClockMode`] says (resolved at the first frame).
struct FrameClock {
    mode: task::ClockMode,
    min_transport_ns: i128,
}

impl FrameClock {
    fn new(mode: task::ClockMode) -> Self {
        Self {
            mode,
            min_transport_ns: i128::MAX,
        }
    }

    /// `host` or `device` (after the first frame).
    fn name(&self) -> &'static str {
        match self.mode {
            task::ClockMode::Host => "host",
            task::ClockMode::Device => "device",
            task::ClockMode::Auto => "auto (no frame)",
        }
    }

    /// Age at host time `now_ns` of a frame stamped `stamp_ns` that arrived at `arrival_ns`, s.
    fn age_s(&mut self, stamp_ns: u64, arrival_ns: u64, now_ns: u64) -> f64 {
        let transport = arrival_ns as i128 - stamp_ns as i128;
        if self.mode == task::ClockMode::Auto {
            self.mode = if (0..1_000_000_000).contains(&transport) {
                task::ClockMode::Host
            } else {
                task::ClockMode::Device
            };
        }
        match self.mode {
            task::ClockMode::Device => {
                self.min_transport_ns = self.min_transport_ns.min(transport);
                let queued = now_ns as i128 - arrival_ns as i128;
                (queued + transport - self.min_transport_ns).max(0) as f64 * 1e-9
            }
            _ => now_ns.saturating_sub(stamp_ns) as f64 * 1e-9,
        }
    }
}

/// The joints at host time `t_ns`, linearly interpolated in `history` (readings `(host ns,
/// joints)` in time order); the first or last reading outside their span.
fn joints_at(history: &std::collections::VecDeque<(u64, DVector<f64>)>, t_ns: u64) -> DVector<f64> {
    let (Some(first), Some(last)) = (history.front(), history.back()) else {
        return DVector::zeros(0);
    };
    if t_ns <= first.0 {
        return first.1.clone();
    }
    if t_ns >= last.0 {
        return last.1.clone();
    }
    for w in history.iter().collect::<Vec<_>>().windows(2) {
        let ((ta, qa), (tb, qb)) = (w[0], w[1]);
        if t_ns >= *ta && t_ns <= *tb && tb > ta {
            let f = (t_ns - ta) as f64 / (tb - ta) as f64;
            return qa + (qb - qa) * f;
        }
    }
    last.1.clone()
}

/// The desired corners (px) and their depths (m) of the task's goal.
pub fn desired_features(task: &Task) -> Result<(Vec<ImagePoint>, Vec<f64>)> {
    match &task.goal {
        task::Goal::Pose(p) => project_corners(&task.camera.camera, p, &task.target.points_m()),
        task::Goal::Taught(d) => Ok((d.points(), d.depths_m.clone())),
        task::Goal::Unset => anyhow::bail!(
            "task file {}: no [goal]: give cam_from_target, or desired = \"desired.json\" from `vservo teach`",
            task.path.display()
        ),
    }
}

/// Runs the servo loop of `task`; writes the run folder when `options.out` is set. Returns the
/// summary.
pub fn run_servo(
    task: &Task,
    options: &ServoOptions,
) -> Result<crate::runtime::summary::RunSummary<ServoDetails>> {
    use crate::runtime::summary::{RunStatus, RunSummary, StopCause};
    let (desired_px, desired_depth_m) = desired_features(task)?;
    let ibvs = IbvsOptions {
        max_joint_speed_fraction: task.max_joint_speed_fraction,
        ..IbvsOptions::default()
    };
    let mut law = match (task.mount, task.law) {
        (task::CameraMount::EyeToHand(base_from_cam), task::LawKind::Uncalibrated(options)) => {
            let tip_from_target = task
                .tip_from_target
                .context("[law] kind = \"uncalibrated\" needs [target] tip_from_target")?;
            let points: Vec<nalgebra::Vector3<f64>> = task
                .target
                .points_m()
                .iter()
                .map(|p| (tip_from_target * p).coords)
                .collect();
            ServoLaw::Uncalibrated(Box::new(uncalibrated::UncalibratedLaw::new(
                &task.camera.camera,
                &base_from_cam.inverse(),
                &points,
                desired_px.clone(),
                options,
                ibvs,
            )?))
        }
        (task::CameraMount::EyeInHand(tip_from_cam), task::LawKind::Uncalibrated(options)) => {
            ServoLaw::Uncalibrated(Box::new(uncalibrated::UncalibratedLaw::eye_in_hand(
                &task.camera.camera,
                &tip_from_cam,
                &task.target.points_m(),
                desired_px.clone(),
                options,
                ibvs,
            )?))
        }
        (task::CameraMount::EyeInHand(tip_from_cam), _) => ServoLaw::EyeInHand(EyeInHandLaw {
            camera: task.camera.camera.clone(),
            tip_from_cam,
            desired_px: desired_px.clone(),
            desired_depth_m,
            gain: task.gain,
            depth: task.depth,
            ibvs,
        }),
        (task::CameraMount::EyeToHand(base_from_cam), _) => ServoLaw::EyeToHand(EyeToHandLaw {
            camera: task.camera.camera.clone(),
            base_from_cam,
            desired_px: desired_px.clone(),
            desired_depth_m,
            gain: task.gain,
            depth: task.depth,
            ibvs,
        }),
    };
    // Markers come in a cyclic order: match them to the last frame's (the desired ones at first).
    let reorder = matches!(task.target, task::TargetModel::Markers { .. });
    let mut last_points: Option<Vec<ImagePoint>> = None;
    let record_path = if options.no_record {
        None
    } else {
        options
            .record
            .clone()
            .or_else(|| options.out.as_ref().map(|d| d.join("run.mcap")))
    };
    if let Some(dir) = &options.out {
        crate::runtime::run_folder::create(dir)?;
    }
    let (mut robot, link) = connect(task)?;
    let mut recorder = match &record_path {
        Some(p) => Some(record::ServoRecorder::start(
            p,
            std::fs::read_to_string(&task.path).unwrap_or_default(),
            &task.camera.camera,
            desired_px.clone(),
            &link,
            options.live.clone(),
        )?),
        None => None,
    };
    let camera = LiveCamera::open_spec(&task.source, &CameraSettings::default())
        .with_context(|| format!("[camera] source {}", task.source))?;
    let pipeline = Pipeline::spawn(
        camera,
        detector_process(task, recorder.is_some())?,
        None,
        PipelineOptions::default(),
    );
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let t0 = Instant::now();
    // No frame for this long ends the run; a frame later than 1.5 camera periods is a gap, at
    // which the robot is commanded zero at once.
    let frame_timeout = Duration::from_secs_f64(task.lost_timeout_s.max(0.2));
    let max_age_s = task.safety.max_feature_age_s;
    let mut clock = FrameClock::new(task.clock);
    let mut period_s: Option<f64> = None;
    let mut last_arrival: Option<Instant> = None;
    let mut zeroed_for_gap = false;
    let mut steps: Vec<ServoStep> = Vec::new();
    let mut events: Vec<ServoEvent> = Vec::new();
    let (mut good, mut unseen, mut stale) = (0usize, 0u64, 0u64);
    let (mut lost_since, mut stale_since) = (None::<Instant>, None::<Instant>);
    let mut last_error = f64::NAN;
    let mut margin = f64::INFINITY;
    let mut first_stamp = None;
    let mut last_q: Vec<f64> = Vec::new();
    let mut q_history: std::collections::VecDeque<(u64, DVector<f64>)> = Default::default();
    let t_s = |t0: Instant| t0.elapsed().as_secs_f64();
    let status = loop {
        if interrupted.load(Ordering::SeqCst) {
            break RunStatus::Interrupted;
        }
        if options
            .duration_s
            .is_some_and(|d| t0.elapsed().as_secs_f64() > d)
        {
            break RunStatus::BudgetExhausted { steps: None };
        }
        let wait = match period_s {
            Some(p) if !zeroed_for_gap => Duration::from_secs_f64((1.5 * p).clamp(0.005, 1.0)),
            _ => Duration::from_millis(20).min(frame_timeout),
        };
        let event = match pipeline.recv_timeout(wait) {
            Some(e) => e,
            None => {
                let since = last_arrival.map_or(t0.elapsed(), |t| t.elapsed());
                if period_s.is_some() && !zeroed_for_gap {
                    zeroed_for_gap = true;
                    events.push(ServoEvent {
                        t_s: t_s(t0),
                        what: format!(
                            "zero commanded: no frame for {:.0} ms",
                            since.as_secs_f64() * 1e3
                        ),
                    });
                    let sent = robot.stop();
                    if let Some(r) = recorder.as_mut() {
                        r.push(record::RecordStep {
                            stamp_ns: host_now_ns(),
                            frame_id: 0,
                            frame: None,
                            corners: None,
                            q_rad: last_q.clone(),
                            qdot_rad_s: vec![0.0; last_q.len()],
                            mean_error_px: f64::NAN,
                            action: "zero: no frame".into(),
                        });
                    }
                    if let Err(e) = sent {
                        break RunStatus::RobotError {
                            message: e.to_string(),
                        };
                    }
                }
                if since >= frame_timeout {
                    let _ = robot.stop();
                    break RunStatus::Stopped {
                        cause: StopCause::FeatureLost,
                        reasons: vec![format!(
                            "camera stopped: no frame for {:.1} s",
                            since.as_secs_f64()
                        )],
                    };
                }
                continue;
            }
        };
        let p = match event {
            PipelineEvent::Output(p) => p,
            PipelineEvent::Finished => {
                let _ = robot.stop();
                break RunStatus::Stopped {
                    cause: StopCause::FeatureLost,
                    reasons: vec!["camera stopped: the source ended".into()],
                };
            }
            PipelineEvent::Failed(why) => {
                let _ = robot.stop();
                break RunStatus::Stopped {
                    cause: StopCause::FeatureLost,
                    reasons: vec![format!("camera failed: {why}")],
                };
            }
        };
        let now = Instant::now();
        if let Some(prev) = last_arrival {
            let dt = now.duration_since(prev).as_secs_f64();
            // The camera period: a running mean that ignores gaps.
            if !zeroed_for_gap {
                period_s = Some(match period_s {
                    Some(p) => 0.9 * p + 0.1 * dt.min(3.0 * p),
                    None => dt,
                });
            }
        }
        last_arrival = Some(now);
        zeroed_for_gap = false;
        let m = &p.metrics;
        let stamp0 = *first_stamp.get_or_insert(m.stamp_ns);
        let features_at = host_now_ns();
        let q = match robot.joint_positions() {
            Ok(q) => q,
            Err(e) => {
                let _ = robot.stop();
                break RunStatus::RobotError {
                    message: e.to_string(),
                };
            }
        };
        last_q = q.iter().copied().collect();
        // The joints when the frame was taken: interpolated in the joint readings of the last
        // frames (host clock; the current reading when the camera is on its own clock).
        q_history.push_back((features_at, q.clone()));
        while q_history.len() > 64 {
            q_history.pop_front();
        }
        let q_seen = if clock.mode == task::ClockMode::Device {
            q.clone()
        } else {
            joints_at(&q_history, m.stamp_ns)
        };
        for i in 0..q.len() {
            let j = &task.chain.joints[i];
            margin = margin.min((q[i] - j.lower_rad).min(j.upper_rad - q[i]));
        }
        let age_s = clock.age_s(m.stamp_ns, m.arrival_ns, host_now_ns());
        let too_old = age_s > max_age_s;
        let measured: Option<(Vec<ImagePoint>, Vec<f64>)> = match &p.output.points {
            Some(pts) if reorder => order_like(
                pts,
                &p.output.depths_m,
                last_points.as_ref().unwrap_or(&desired_px),
            )
            .or_else(|| order_like(pts, &p.output.depths_m, &desired_px)),
            Some(pts) => Some((pts.clone(), p.output.depths_m.clone())),
            None => None,
        };
        if let Some((pts, _)) = &measured {
            last_points = Some(pts.clone());
        }
        let (seen, qdot, err, action) = match (&measured, too_old) {
            (_, true) => (
                measured.is_some(),
                DVector::zeros(q.len()),
                f64::NAN,
                format!("zero: frame {:.0} ms old", age_s * 1e3),
            ),
            (Some((c, z)), false) => match law.step(
                &task.chain,
                &q,
                &q_seen,
                c,
                z,
                m.stamp_ns.saturating_sub(stamp0) as f64 * 1e-9,
            ) {
                Ok(s) => (true, s.qdot_rad_s, s.mean_error_px, "servo".to_string()),
                Err(e) => {
                    let _ = robot.stop();
                    break RunStatus::Stopped {
                        cause: StopCause::LawFailed,
                        reasons: vec![e.to_string()],
                    };
                }
            },
            (None, false) => (
                false,
                DVector::zeros(q.len()),
                f64::NAN,
                "zero: target not seen".to_string(),
            ),
        };
        let servoing = seen && !too_old;
        if too_old {
            stale += 1;
            if stale_since.is_none() {
                events.push(ServoEvent {
                    t_s: t_s(t0),
                    what: format!(
                        "zero commanded: frame {} is {:.0} ms old (limit {:.0} ms)",
                        m.frame_id,
                        age_s * 1e3,
                        max_age_s * 1e3
                    ),
                });
            }
            stale_since.get_or_insert(now);
        } else {
            stale_since = None;
        }
        if !seen && !too_old {
            unseen += 1;
            if lost_since.is_none() {
                events.push(ServoEvent {
                    t_s: t_s(t0),
                    what: format!(
                        "zero commanded: {} not seen in frame {}",
                        task.target.name(),
                        m.frame_id
                    ),
                });
            }
            lost_since.get_or_insert(now);
        } else if seen {
            if lost_since.is_some() {
                events.push(ServoEvent {
                    t_s: t_s(t0),
                    what: format!("{} seen again in frame {}", task.target.name(), m.frame_id),
                });
            }
            lost_since = None;
        }
        let sent = if servoing {
            robot.command_with_feature_age(&qdot, age_s)
        } else {
            robot.stop()
        };
        let commanded_at = host_now_ns();
        if let Some(r) = recorder.as_mut() {
            r.push(record::RecordStep {
                stamp_ns: m.stamp_ns,
                frame_id: m.frame_id,
                frame: p.output.frame.clone(),
                corners: measured.as_ref().map(|(c, _)| c.clone()),
                q_rad: last_q.clone(),
                qdot_rad_s: qdot.iter().copied().collect(),
                mean_error_px: err,
                action: action.clone(),
            });
        }
        if let Err(e) = sent {
            let _ = robot.stop();
            break RunStatus::RobotError {
                message: e.to_string(),
            };
        }
        steps.push(ServoStep {
            t_s: m.stamp_ns.saturating_sub(stamp0) as f64 * 1e-9,
            frame_id: m.frame_id,
            seen,
            mean_error_px: err,
            capture_to_arrival_ms: if clock.mode == task::ClockMode::Host {
                ms(m.arrival_ns.saturating_sub(m.stamp_ns))
            } else {
                f64::NAN
            },
            capture_to_feature_ms: ms(features_at.saturating_sub(m.stamp_ns)),
            feature_to_command_ms: ms(commanded_at.saturating_sub(features_at)),
            capture_to_command_ms: ms(commanded_at.saturating_sub(m.stamp_ns)),
            max_qdot_rad_s: qdot.amax(),
            frame_age_ms: age_s * 1e3,
            action,
        });
        if servoing {
            last_error = err;
            good = if err < task.converge_px { good + 1 } else { 0 };
            if good >= task.converge_frames {
                let _ = robot.stop();
                break RunStatus::Ok;
            }
        }
        if let Some(since) = stale_since {
            if since.elapsed() >= frame_timeout {
                let _ = robot.stop();
                break RunStatus::Stopped {
                    cause: StopCause::StaleFeatures,
                    reasons: vec![format!(
                        "stale frames: {stale} frames older than {:.0} ms, the newest {:.0} ms old, for {:.2} s",
                        max_age_s * 1e3,
                        age_s * 1e3,
                        since.elapsed().as_secs_f64()
                    )],
                };
            }
        }
        if let Some(since) = lost_since {
            let lost = since.elapsed().as_secs_f64();
            if lost >= task.lost_timeout_s && !task.resume_after_loss
                || lost >= task.lost_timeout_s * 4.0
            {
                let _ = robot.stop();
                break RunStatus::Stopped {
                    cause: StopCause::FeatureLost,
                    reasons: vec![format!(
                        "target lost: {} unseen for {lost:.2} s",
                        task.target.name()
                    )],
                };
            }
        }
    };
    let _ = robot.stop();
    let metrics = pipeline.stop();
    let recorded = match recorder.take() {
        Some(r) => r.finish()?,
        None => record::RecordStats::default(),
    };
    let converged = matches!(status, RunStatus::Ok);
    // Latencies of the frames that were servoed on.
    let servoed: Vec<&ServoStep> = steps.iter().filter(|s| s.action == "servo").collect();
    let sorted = |f: &dyn Fn(&ServoStep) -> f64| {
        let mut v: Vec<u64> = servoed.iter().map(|s| (f(s) * 1e6) as u64).collect();
        v.sort_unstable();
        v
    };
    let c2c = sorted(&|s| s.capture_to_command_ms);
    let c2f = sorted(&|s| s.capture_to_feature_ms);
    let c2a = sorted(&|s| s.capture_to_arrival_ms);
    let host_clock = clock.mode == task::ClockMode::Host;
    let f2c = sorted(&|s| s.feature_to_command_ms);
    let pct = |v: &[u64], q: f64| percentile(v, q).map(ms).unwrap_or(f64::NAN);
    let summary = RunSummary {
        scenario: format!("servo {}", task.path.display()),
        seed: 0,
        converged,
        steps: steps.len(),
        sim_time_s: t0.elapsed().as_secs_f64(),
        final_feature_error_px: last_error,
        final_position_error_mm: [f64::NAN; 3],
        final_orientation_error_deg: [f64::NAN; 3],
        joint_limit_margin_min_rad: margin,
        phases: Vec::new(),
        status,
        realtime_factor: None,
        details: ServoDetails {
            frames: steps.len() as u64,
            frames_without_target: unseen,
            frames_dropped: metrics.queue.dropped + metrics.capture.dropped + metrics.capture.incomplete,
            latency_capture_to_command_ms_p50: pct(&c2c, 0.5),
            latency_capture_to_command_ms_p99: pct(&c2c, 0.99),
            latency_capture_to_arrival_ms_p50: if host_clock { pct(&c2a, 0.5) } else { f64::NAN },
            latency_capture_to_arrival_ms_p99: if host_clock { pct(&c2a, 0.99) } else { f64::NAN },
            latency_capture_to_feature_ms_p50: pct(&c2f, 0.5),
            latency_capture_to_feature_ms_p99: pct(&c2f, 0.99),
            latency_feature_to_command_ms_p99: pct(&f2c, 0.99),
            frames_stale: stale,
            camera_clock: clock.name().into(),
            recorded_steps: recorded.written,
            recording_dropped: recorded.dropped,
            events,
            link,
            note: "a live controller does not know its pose errors: they are null; the virtual cell's truth file has them".into(),
        },
        batch: None,
    };
    if let Some(dir) = &options.out {
        write_run_folder(dir, &summary, &steps)?;
    }
    Ok(summary)
}

fn write_run_folder(
    dir: &Path,
    summary: &crate::runtime::summary::RunSummary<ServoDetails>,
    steps: &[ServoStep],
) -> Result<()> {
    use crate::runtime::plots::{time_series, Series};
    crate::runtime::run_folder::write_json(&dir.join("summary.json"), summary)?;
    let path = dir.join("steps.csv");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&path)
            .with_context(|| format!("{}: cannot create", path.display()))?,
    );
    writeln!(w, "t_s,frame_id,seen,mean_error_px,capture_to_arrival_ms,capture_to_feature_ms,feature_to_command_ms,capture_to_command_ms,max_qdot_rad_s,frame_age_ms,action")?;
    for s in steps {
        writeln!(
            w,
            "{:.6},{},{},{:.4},{:.3},{:.3},{:.3},{:.3},{:.6},{:.3},{}",
            s.t_s,
            s.frame_id,
            s.seen as u8,
            s.mean_error_px,
            s.capture_to_arrival_ms,
            s.capture_to_feature_ms,
            s.feature_to_command_ms,
            s.capture_to_command_ms,
            s.max_qdot_rad_s,
            s.frame_age_ms,
            s.action
        )?;
    }
    w.flush()?;
    let plots = dir.join("plots");
    time_series(
        &plots.join("error.png"),
        "mean corner error",
        "px",
        &[Series {
            label: "mean corner error".into(),
            points: steps.iter().map(|s| (s.t_s, s.mean_error_px)).collect(),
        }],
        true,
    )?;
    time_series(
        &plots.join("latency.png"),
        "latency",
        "ms",
        &[
            Series {
                label: "capture -> features".into(),
                points: steps
                    .iter()
                    .map(|s| (s.t_s, s.capture_to_feature_ms))
                    .collect(),
            },
            Series {
                label: "capture -> command".into(),
                points: steps
                    .iter()
                    .map(|s| (s.t_s, s.capture_to_command_ms))
                    .collect(),
            },
        ],
        false,
    )?;
    time_series(
        &plots.join("joint_speed.png"),
        "fastest joint",
        "rad/s",
        &[Series {
            label: "max |qdot|".into(),
            points: steps.iter().map(|s| (s.t_s, s.max_qdot_rad_s)).collect(),
        }],
        false,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::pose_row::pose_from_row;

    #[test]
    fn frame_age_on_the_host_clock_and_on_a_camera_clock() {
        // Host clock: stamps 5 ms before arrival; the age is now - stamp.
        let mut c = FrameClock::new(task::ClockMode::Auto);
        let t = 1_700_000_000_000_000_000u64;
        assert!((c.age_s(t, t + 5_000_000, t + 7_000_000) - 0.007).abs() < 1e-12);
        assert_eq!(c.name(), "host");
        // Camera clock (ticks since power-up): the age is the time since arrival plus the
        // transport delay above the smallest seen; a frame whose stamp jumps back 0.3 s is 0.3 s
        // older than its arrival says.
        let mut c = FrameClock::new(task::ClockMode::Auto);
        let dev = 12_000_000_000u64;
        assert!((c.age_s(dev, t, t + 2_000_000) - 0.002).abs() < 1e-12);
        assert_eq!(c.name(), "device");
        let a = c.age_s(dev + 33_000_000, t + 33_000_000, t + 35_000_000);
        assert!((a - 0.002).abs() < 1e-12, "{a}");
        let stale = c.age_s(
            dev + 66_000_000 - 300_000_000,
            t + 66_000_000,
            t + 66_000_000,
        );
        assert!((stale - 0.3).abs() < 1e-9, "{stale}");
        // Told: host, even when the first frame looks otherwise.
        let mut c = FrameClock::new(task::ClockMode::Host);
        assert!(c.age_s(dev, t, t) > 1e6);
    }

    #[test]
    fn markers_are_ordered_cyclically_with_their_depths_in_any_detection_order() {
        let camera = vservo_calib::Camera::new(600.0, 600.0, 319.5, 239.5, 640, 480).unwrap();
        let layout = vservo_datasets::marker_layout_m(0.03).to_vec();
        for row in [
            [0.02, -0.01, 0.5, 0.1, -0.2, 0.3],
            [-0.03, 0.02, 0.45, 3.0, 0.1, 0.2],
        ] {
            let cam_from_plate = pose_from_row(&row);
            let (px, z) = law::project_corners(&camera, &cam_from_plate, &layout).unwrap();
            // Any detection order gives the same points and depths, in a cyclic order.
            for perm in [[0, 1, 2, 3], [2, 0, 3, 1], [3, 2, 1, 0]] {
                let found: Vec<ImagePoint> = perm.iter().map(|&i| px[i]).collect();
                let (pts, depths) = order_markers_cyclic(&camera, &found, &layout).unwrap();
                for (p, d) in pts.iter().zip(&depths) {
                    let k = px
                        .iter()
                        .position(|q| {
                            (q.u_px - p.u_px).abs() < 1e-12 && (q.v_px - p.v_px).abs() < 1e-12
                        })
                        .unwrap();
                    assert!((d - z[k]).abs() < 1e-4, "{d} vs {}", z[k]);
                }
                // Neighbours in the list are neighbours on the plate (no diagonal).
                for i in 0..4 {
                    let (a, b) = (pts[i], pts[(i + 1) % 4]);
                    let (c, d) = (pts[(i + 2) % 4], pts[(i + 3) % 4]);
                    let side = (a.u_px - b.u_px).hypot(a.v_px - b.v_px);
                    let diag = (a.u_px - c.u_px).hypot(a.v_px - c.v_px);
                    assert!(side < diag && (b.u_px - d.u_px).hypot(b.v_px - d.v_px) > side);
                }
            }
        }
        assert!(order_markers_cyclic(&camera, &[ImagePoint::new(1.0, 1.0)], &layout).is_none());
    }
}
