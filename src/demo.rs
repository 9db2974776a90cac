//! `vservo demo pre-align`: run the pre-alignment loop on rendered frames and write a run folder.

use crate::plots;
use crate::pre_align::{PreAlignLoop, StepRecord};
use crate::run_folder::{self, Phase};
use crate::scenario::PreAlignScenario;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use vservo_vision::{Frame, FrameImage};

/// Per-arm results of a run.
#[derive(Debug, Clone, Serialize)]
pub struct ArmSummary {
    /// `left` / `right`.
    pub side: String,
    /// Final max point error, px.
    pub final_feature_error_px: f64,
    /// Final tool position error against the taught pose, mm (base axes, current − taught).
    pub final_position_error_mm: [f64; 3],
    /// Final tool orientation error (rotation vector, base axes), degrees.
    pub final_orientation_error_deg: [f64; 3],
    /// Initial tool position offset norm, mm.
    pub initial_position_error_mm: f64,
    /// Initial tool rotation offset, degrees.
    pub initial_orientation_error_deg: f64,
    /// Smallest joint-limit margin over the run, rad.
    pub joint_limit_margin_min_rad: f64,
    /// Times the simulator had to clamp a joint at a limit.
    pub limit_hits: usize,
    /// Why the arm stopped, when it did.
    pub stopped: Option<String>,
}

/// The `summary.json` of one run.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Trial seed.
    pub seed: u64,
    /// Both arms below the threshold for the required steps.
    pub converged: bool,
    /// Control steps done.
    pub steps: usize,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// Worst final max point error of the arms, px.
    pub final_feature_error_px: f64,
    /// Per axis, the signed value of the arm with the larger magnitude, mm.
    pub final_position_error_mm: [f64; 3],
    /// Per axis, the signed value of the arm with the larger magnitude, degrees.
    pub final_orientation_error_deg: [f64; 3],
    /// Smallest joint-limit margin of any joint over the run, rad.
    pub joint_limit_margin_min_rad: f64,
    /// Phases of the run.
    pub phases: Vec<Phase>,
    /// `ok` or the reason the run stopped.
    pub status: String,
    /// Per-arm details.
    pub arms: Vec<ArmSummary>,
    /// Smallest distance of any tracked marker to the image border over the run, pixels.
    pub min_border_margin_px: f64,
    /// Visual path planning, when used.
    pub planning: Option<PlanningSummary>,
    /// The same start servoed without planning (plug-socket comparison), when run.
    pub unplanned: Option<Box<RunSummary>>,
}

/// How the waypoints were followed.
#[derive(Debug, Clone, Serialize)]
pub struct PlanningSummary {
    /// Intermediate waypoints planned.
    pub waypoints: usize,
    /// Waypoint switches done.
    pub switches: usize,
    /// Largest marker error to the current waypoint at a switch, pixels.
    pub max_error_at_switch_px: f64,
    /// Largest marker error to the current waypoint over the run, pixels.
    pub max_tracking_error_px: f64,
    /// Time of the first frame on the last waypoint (the desired features), seconds.
    pub final_waypoint_reached_s: Option<f64>,
}

/// A finished run: its summary, its step records and the frames worth keeping.
pub struct RunOutcome {
    /// Summary.
    pub summary: RunSummary,
    /// Every step.
    pub records: Vec<StepRecord>,
    /// Frame at the start.
    pub first_frame: Frame,
    /// Frame at the end.
    pub last_frame: Frame,
    /// Frame at the taught poses.
    pub taught_frame: Frame,
    /// The planned waypoints, when planned.
    pub plan: Option<vservo_control::PlannedWaypoints>,
}

fn worst_per_axis(v: impl Iterator<Item = [f64; 3]>) -> [f64; 3] {
    let mut w = [0.0f64; 3];
    for a in v {
        for k in 0..3 {
            if a[k].abs() > w[k].abs() {
                w[k] = a[k];
            }
        }
    }
    w
}

/// Run one trial to convergence, a stop, or the step budget.
pub fn run_trial(
    scenario: &PreAlignScenario,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<RunOutcome> {
    Ok(run_trial_keep(scenario, seed, progress)?.0)
}

/// [`run_trial`], also handing back the loop in its final state (the full task continues from it).
pub fn run_trial_keep(
    scenario: &PreAlignScenario,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<(RunOutcome, PreAlignLoop)> {
    run_trial_recorded(scenario, seed, progress, None)
}

/// [`run_trial_keep`], recording the run as MCAP when `record` is given (see [`crate::record`]).
pub fn run_trial_recorded(
    scenario: &PreAlignScenario,
    seed: u64,
    progress: Option<&ProgressBar>,
    record: Option<&crate::record::RecordOptions>,
) -> Result<(RunOutcome, PreAlignLoop)> {
    let (outcome, lp, recorder) = run_trial_recording(scenario, seed, progress, |lp, taught| {
        record
            .map(|r| {
                crate::record::RunRecorder::create(r, scenario, seed, lp, taught)
                    .with_context(|| format!("recording {}", r.path.display()))
            })
            .transpose()
    })?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok((outcome, lp))
}

/// [`run_trial_keep`] with the recorder made by `start` from the loop and its taught frame
/// (`None`: no recording); the recorder is handed back unfinished (the full task records
/// step 2 into the same file).
pub fn run_trial_recording(
    scenario: &PreAlignScenario,
    seed: u64,
    progress: Option<&ProgressBar>,
    start: impl FnOnce(&PreAlignLoop, &Frame) -> Result<Option<crate::record::RunRecorder>>,
) -> Result<(RunOutcome, PreAlignLoop, Option<crate::record::RunRecorder>)> {
    let mut lp = PreAlignLoop::new(scenario.clone(), seed)?;
    let taught_frame = lp.taught_frame()?;
    let first_frame = lp.render_at(&lp.joint_positions()?, 0)?;
    let mut recorder = start(&lp, &taught_frame)?;
    let initial: Vec<(f64, f64)> = lp
        .arms
        .iter()
        .map(|a| a.pose_error().map(|(p, r)| (norm3(p), norm3(r))))
        .collect::<Result<_>>()?;
    let mut records = Vec::new();
    let mut margin_min = f64::INFINITY;
    let mut status = String::from("ok");
    loop {
        let frame = lp.next_frame()?;
        let step = lp.step_count;
        let rec = lp.step_on_frame(frame.as_ref())?;
        if let Some(r) = recorder.as_mut() {
            r.record_step(step, frame.as_ref().unwrap_or(&first_frame), &rec)?;
        }
        for a in &rec.arms {
            margin_min = margin_min.min(a.limit_margin_rad);
        }
        records.push(rec);
        if let Some(p) = progress {
            p.inc(1);
        }
        if lp.converged() {
            break;
        }
        if lp.arms.iter().all(|a| a.stopped.is_some()) {
            break;
        }
        if lp.step_count >= scenario.control.max_steps {
            status = format!(
                "step budget of {} steps exhausted",
                scenario.control.max_steps
            );
            break;
        }
    }
    let stops: Vec<String> = lp.arms.iter().filter_map(|a| a.stopped.clone()).collect();
    if !stops.is_empty() {
        status = format!("stopped: {}", stops.join("; "));
    }
    let last_frame = lp.render_at(&lp.joint_positions()?, lp.step_count as u64)?;
    let mut arms = Vec::new();
    for (arm, init) in lp.arms.iter().zip(&initial) {
        let (p, r) = arm.pose_error()?;
        let idx = lp.arms.iter().position(|a| a.side == arm.side).unwrap_or(0);
        let margin = records
            .iter()
            .map(|rec| rec.arms[idx].limit_margin_rad)
            .fold(f64::INFINITY, f64::min);
        arms.push(ArmSummary {
            side: arm.side.name().into(),
            final_feature_error_px: arm.max_error_px(),
            final_position_error_mm: p,
            final_orientation_error_deg: r,
            initial_position_error_mm: init.0,
            initial_orientation_error_deg: init.1,
            joint_limit_margin_min_rad: margin,
            limit_hits: arm.robot.limit_hits(),
            stopped: arm.stopped.clone(),
        });
    }
    let sim_time_s = lp.step_count as f64 * scenario.control.dt_s;
    let min_border_margin_px = records
        .iter()
        .flat_map(|r| r.arms.iter().map(|a| a.border_margin_px))
        .fold(f64::INFINITY, f64::min);
    let planning = lp.plan.as_ref().map(|p| PlanningSummary {
        waypoints: p.waypoints.len().saturating_sub(1),
        switches: p.switches.len(),
        max_error_at_switch_px: p
            .switches
            .iter()
            .map(|s| s.max_error_px)
            .fold(0.0, f64::max),
        max_tracking_error_px: records
            .iter()
            .flat_map(|r| r.arms.iter().map(|a| a.target_max_error_px))
            .fold(0.0, f64::max),
        final_waypoint_reached_s: records
            .iter()
            .find(|r| r.waypoint.is_some_and(|w| w + 1 >= p.waypoints.len()))
            .map(|r| r.t_s),
    });
    let phases = match &planning {
        Some(PlanningSummary {
            final_waypoint_reached_s: Some(t),
            ..
        }) => vec![
            Phase {
                name: "planned-trajectory".into(),
                start_s: 0.0,
                end_s: *t,
            },
            Phase {
                name: "final-regulation".into(),
                start_s: *t,
                end_s: sim_time_s,
            },
        ],
        _ => vec![Phase {
            name: "pre-align".into(),
            start_s: 0.0,
            end_s: sim_time_s,
        }],
    };
    let converged = lp.converged() && stops.is_empty();
    let summary = RunSummary {
        scenario: scenario.name.clone(),
        seed,
        converged,
        steps: lp.step_count,
        sim_time_s,
        final_feature_error_px: arms
            .iter()
            .map(|a| a.final_feature_error_px)
            .fold(0.0, f64::max),
        final_position_error_mm: worst_per_axis(arms.iter().map(|a| a.final_position_error_mm)),
        final_orientation_error_deg: worst_per_axis(
            arms.iter().map(|a| a.final_orientation_error_deg),
        ),
        joint_limit_margin_min_rad: margin_min,
        phases,
        status,
        arms,
        min_border_margin_px,
        planning,
        unplanned: None,
    };
    let plan = lp.plan.as_ref().map(|p| p.waypoints.clone());
    Ok((
        RunOutcome {
            summary,
            records,
            first_frame,
            last_frame,
            taught_frame,
            plan,
        },
        lp,
        recorder,
    ))
}

fn norm3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Write `steps.csv`: one row per control step.
pub fn write_steps_csv(path: &Path, outcome: &RunOutcome, sides: &[String]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    let mut header = vec!["t_s".to_string()];
    for side in sides {
        header.push(format!("{side}_error_norm_px"));
        header.push(format!("{side}_max_error_px"));
        for k in 0..4 {
            header.extend([format!("{side}_u{k}_px"), format!("{side}_v{k}_px")]);
        }
        for k in 0..4 {
            header.extend([
                format!("{side}_u{k}_star_px"),
                format!("{side}_v{k}_star_px"),
            ]);
        }
        for j in 1..=7 {
            header.push(format!("{side}_q{j}_rad"));
        }
        for j in 1..=7 {
            header.push(format!("{side}_qdot{j}_rad_s"));
        }
    }
    w.write_record(&header)?;
    for rec in &outcome.records {
        let mut row = vec![format!("{:.4}", rec.t_s)];
        for a in &rec.arms {
            row.push(format!("{:.6}", a.error_norm_px));
            row.push(format!("{:.6}", a.max_error_px));
            row.extend(a.s_px.iter().chain(&a.s_star_px).map(|v| format!("{v:.4}")));
            row.extend(
                a.q_rad
                    .iter()
                    .chain(&a.qdot_rad_s)
                    .map(|v| format!("{v:.6}")),
            );
        }
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

fn save_frame(frame: &Frame, path: &Path) -> Result<()> {
    match &frame.image {
        FrameImage::Rgb(img) => img.save(path),
        FrameImage::Gray(img) => img.save(path),
    }
    .with_context(|| format!("{}: cannot write", path.display()))
}

/// Write a complete run folder for one trial.
pub fn write_run_folder(dir: &Path, outcome: &RunOutcome) -> Result<()> {
    run_folder::create(dir)?;
    run_folder::write_json(&dir.join("summary.json"), &outcome.summary)?;
    let sides: Vec<String> = outcome
        .summary
        .arms
        .iter()
        .map(|a| a.side.clone())
        .collect();
    write_steps_csv(&dir.join("steps.csv"), outcome, &sides)?;
    save_frame(&outcome.first_frame, &dir.join("first_frame.png"))?;
    save_frame(&outcome.last_frame, &dir.join("last_frame.png"))?;
    save_frame(&outcome.taught_frame, &dir.join("taught_frame.png"))?;
    if let Err(e) = plots::error_norms(&dir.join("plots/error_norm.png"), outcome, &sides) {
        eprintln!("warning: plot error_norm.png not written: {e:#}");
    }
    plots::feature_trajectories(&dir.join("plots/feature_trajectories.png"), outcome)?;
    let margin = plots::per_arm(outcome, &sides, |a| a.border_margin_px);
    let figures: Vec<(&str, &str, &str, Vec<plots::Series>, bool)> = vec![
        (
            "border_margin.png",
            "Smallest marker distance to the image border",
            "margin (px)",
            margin,
            false,
        ),
        (
            "waypoint_error.png",
            "Error to the current reference (waypoint when planned), max over markers",
            "max |s - s_ref| (px)",
            plots::per_arm(outcome, &sides, |a| a.target_max_error_px),
            true,
        ),
    ];
    for (name, title, y, series, log) in figures {
        if let Err(e) = plots::time_series(&dir.join("plots").join(name), title, y, &series, log) {
            eprintln!("warning: plot {name} not written: {e:#}");
        }
    }
    Ok(())
}

/// One row of `trials.csv`.
#[derive(Debug, Clone, Serialize)]
struct TrialRow {
    trial: usize,
    seed: u64,
    converged: bool,
    steps: usize,
    sim_time_s: f64,
    final_feature_error_px: f64,
    pos_err_x_mm: f64,
    pos_err_y_mm: f64,
    pos_err_z_mm: f64,
    rot_err_x_deg: f64,
    rot_err_y_deg: f64,
    rot_err_z_deg: f64,
    joint_limit_margin_min_rad: f64,
    min_border_margin_px: f64,
    status: String,
    /// Empty when no comparison run was made.
    unplanned_converged: Option<bool>,
    unplanned_min_border_margin_px: Option<f64>,
    unplanned_status: Option<String>,
}

impl TrialRow {
    fn new(trial: usize, sm: &RunSummary) -> Self {
        TrialRow {
            trial,
            seed: sm.seed,
            converged: sm.converged,
            steps: sm.steps,
            sim_time_s: sm.sim_time_s,
            final_feature_error_px: sm.final_feature_error_px,
            pos_err_x_mm: sm.final_position_error_mm[0],
            pos_err_y_mm: sm.final_position_error_mm[1],
            pos_err_z_mm: sm.final_position_error_mm[2],
            rot_err_x_deg: sm.final_orientation_error_deg[0],
            rot_err_y_deg: sm.final_orientation_error_deg[1],
            rot_err_z_deg: sm.final_orientation_error_deg[2],
            joint_limit_margin_min_rad: sm.joint_limit_margin_min_rad,
            min_border_margin_px: sm.min_border_margin_px,
            status: sm.status.clone(),
            unplanned_converged: sm.unplanned.as_ref().map(|u| u.converged),
            unplanned_min_border_margin_px: sm.unplanned.as_ref().map(|u| u.min_border_margin_px),
            unplanned_status: sm.unplanned.as_ref().map(|u| u.status.clone()),
        }
    }
}

/// Run a trial and, when it is planned, the same start without planning for comparison (its run
/// folder goes to `unplanned/` when `out` is given).
fn run_with_comparison(
    scenario: &PreAlignScenario,
    seed: u64,
    bar: Option<&ProgressBar>,
    out: Option<&Path>,
    record: Option<&crate::record::RecordOptions>,
) -> Result<RunOutcome> {
    let mut outcome = run_trial_recorded(scenario, seed, bar, record)?.0;
    if scenario.control.planning.enabled {
        let mut plain = scenario.clone();
        plain.control.planning.enabled = false;
        let un = run_trial(&plain, seed, None).context("comparison run without planning")?;
        if let Some(dir) = out {
            write_run_folder(&dir.join("unplanned"), &un)?;
        }
        outcome.summary.unplanned = Some(Box::new(un.summary));
    }
    Ok(outcome)
}

/// The `demo pre-align` command: one trial (`trials == 1`) or a Monte-Carlo batch. A planned
/// scenario is also run without planning from the same start, for comparison.
pub fn demo_pre_align(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
) -> Result<RunSummary> {
    demo_pre_align_recorded(scenario, out, seed, trials, None)
}

/// [`demo_pre_align`], recording the (first) trial as MCAP when `record` is given.
pub fn demo_pre_align_recorded(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    record: Option<&crate::record::RecordOptions>,
) -> Result<RunSummary> {
    run_folder::create(out)?;
    let style = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} steps {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    if trials <= 1 {
        let bar = ProgressBar::new(scenario.control.max_steps as u64)
            .with_style(style)
            .with_prefix(scenario.name.clone());
        let outcome = run_with_comparison(scenario, seed, Some(&bar), Some(out), record)?;
        bar.finish_and_clear();
        write_run_folder(out, &outcome)?;
        return Ok(outcome.summary);
    }
    let mut scenario = scenario.clone();
    if let Some(rel) = scenario.start.relative_error.as_mut() {
        // Monte Carlo over the paper's start: same magnitudes, random directions.
        rel.random_directions = true;
    }
    let bar = ProgressBar::new(trials as u64).with_prefix("trials");
    let mut rows = Vec::new();
    let mut first: Option<RunOutcome> = None;
    for t in 0..trials {
        let s = seed.wrapping_add(t as u64);
        let outcome = run_with_comparison(&scenario, s, None, None, record.filter(|_| t == 0))
            .with_context(|| format!("trial {t} (seed {s})"))?;
        rows.push(TrialRow::new(t, &outcome.summary));
        bar.inc(1);
        if first.is_none() {
            first = Some(outcome);
        }
    }
    bar.finish_and_clear();
    let first = first.context("no trial ran")?;
    write_run_folder(out, &first)?;
    let mut w = csv::Writer::from_path(out.join("trials.csv"))?;
    for r in &rows {
        w.serialize(r)?;
    }
    w.flush()?;
    let ok = rows.iter().filter(|r| r.converged).count();
    let ok_plain = rows
        .iter()
        .filter(|r| r.unplanned_converged == Some(true))
        .count();
    let compared = rows.iter().any(|r| r.unplanned_converged.is_some());
    let mut summary = first.summary.clone();
    let mut value = serde_json::to_value(&summary)?;
    if let serde_json::Value::Object(m) = &mut value {
        m.insert("trials".into(), trials.into());
        m.insert("success_rate".into(), (ok as f64 / trials as f64).into());
        if compared {
            m.insert(
                "success_rate_unplanned".into(),
                (ok_plain as f64 / trials as f64).into(),
            );
        }
        let worst =
            |f: &dyn Fn(&TrialRow) -> f64| rows.iter().map(f).fold(0.0f64, |a, b| a.max(b.abs()));
        m.insert(
            "worst_final_feature_error_px".into(),
            worst(&|r| r.final_feature_error_px).into(),
        );
        m.insert(
            "worst_position_error_mm".into(),
            worst(&|r| {
                r.pos_err_x_mm
                    .abs()
                    .max(r.pos_err_y_mm.abs())
                    .max(r.pos_err_z_mm.abs())
            })
            .into(),
        );
        m.insert(
            "worst_orientation_error_deg".into(),
            worst(&|r| {
                r.rot_err_x_deg
                    .abs()
                    .max(r.rot_err_y_deg.abs())
                    .max(r.rot_err_z_deg.abs())
            })
            .into(),
        );
        m.insert(
            "note".into(),
            "per-run keys describe the first trial; trials.csv has every trial".into(),
        );
    }
    run_folder::write_json(&out.join("summary.json"), &value)?;
    summary.status = if compared {
        format!("{ok}/{trials} trials converged with planning, {ok_plain}/{trials} without")
    } else {
        format!("{ok}/{trials} trials converged")
    };
    summary.converged = ok == trials;
    let _ = std::io::stdout().flush();
    Ok(summary)
}
