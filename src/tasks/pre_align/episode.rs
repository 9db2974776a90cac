//! The pre-alignment episode (`vservo demo pre-align`, `vservo run`, step 1 of the full task):
//! the loop stepped by [`crate::runtime::episode`], its summary, its run folder, and the
//! Monte-Carlo batch of `--trials N`.

use super::plots;
use super::record::RunRecorder;
use super::scenario::PreAlignScenario;
use super::{PreAlignLoop, StepRecord};
use crate::runtime::episode::{self, Episode, EpisodeEnd, EpisodeLimits, StepObserver};
use crate::runtime::recorder::RecordOptions;
use crate::runtime::run_folder;
use crate::runtime::seam::{Controller, World};
use crate::runtime::stats::{norm3, worst_per_axis};
use crate::runtime::summary::{BatchStats, Phase, RunStatus, RunSummary, StopCause, TrialRow};
use crate::runtime::trials;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::Path;
use vservo_control::SteppedRobot;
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

/// What a pre-alignment run adds to the [`RunSummary`] keys.
#[derive(Debug, Clone, Serialize)]
pub struct PreAlignDetails {
    /// Per-arm details.
    pub arms: Vec<ArmSummary>,
    /// Smallest distance of any tracked marker to the image border over the run, pixels.
    pub min_border_margin_px: f64,
    /// Visual path planning, when used.
    pub planning: Option<PlanningSummary>,
    /// The same start servoed without planning (plug-socket comparison), when run.
    pub unplanned: Option<Box<PreAlignSummary>>,
    /// In a batch with the comparison: the fraction of trials converged without planning.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub success_rate_unplanned: Option<f64>,
}

/// `summary.json` of a pre-alignment run.
pub type PreAlignSummary = RunSummary<PreAlignDetails>;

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
    pub summary: PreAlignSummary,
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

impl<R: SteppedRobot> Episode for PreAlignLoop<R> {
    type Record = StepRecord;
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        PreAlignLoop::next_frame(self)
    }
    fn step_on_frame(&mut self, frame: Option<&Frame>) -> Result<StepRecord> {
        PreAlignLoop::step_on_frame(self, frame)
    }
    fn steps_done(&self) -> usize {
        self.ctl.step_count
    }
    fn finished(&self) -> bool {
        Controller::finished(&self.ctl)
    }
    fn stop_robots(&mut self) {
        World::stop(&mut self.world);
    }
}

/// The MCAP recording as an observer of the steps (step 0, which has no frame of its own, is
/// recorded with the first frame).
struct Recording<'a> {
    rec: RunRecorder,
    first_frame: &'a Frame,
}

impl StepObserver<StepRecord> for Recording<'_> {
    fn on_step(&mut self, step: usize, frame: Option<&Frame>, record: &StepRecord) -> Result<()> {
        self.rec
            .record_step(step, frame.unwrap_or(self.first_frame), record)
    }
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

/// [`run_trial_keep`], recording the run as MCAP when `record` is given (see
/// [`super::record`]).
pub fn run_trial_recorded(
    scenario: &PreAlignScenario,
    seed: u64,
    progress: Option<&ProgressBar>,
    record: Option<&RecordOptions>,
) -> Result<(RunOutcome, PreAlignLoop)> {
    let mut lp = PreAlignLoop::new(scenario.clone(), seed)?;
    let (outcome, recorder) = run_episode(
        &mut lp,
        demo_limits(scenario),
        progress,
        None,
        |lp, taught| {
            record
                .map(|r| {
                    RunRecorder::create(r, scenario, seed, lp, taught)
                        .with_context(|| format!("recording {}", r.path.display()))
                })
                .transpose()
        },
    )?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok((outcome, lp))
}

/// The limits of a demo run: the scenario's step budget; a failing step is an error.
pub fn demo_limits(scenario: &PreAlignScenario) -> EpisodeLimits<'static> {
    EpisodeLimits {
        max_steps: scenario.control.max_steps,
        interrupt: None,
        errors_end_the_run: false,
    }
}

/// Step `lp` (on any robot) with [`crate::runtime::episode::run`] until it ends, then assemble
/// its outcome. The recorder made by `start` from the loop and its taught frame (`None`: no
/// recording) records every step and is handed back unfinished (the full task records step 2
/// into the same file); `observer` sees every step too (a live view).
pub fn run_episode<R: SteppedRobot>(
    lp: &mut PreAlignLoop<R>,
    limits: EpisodeLimits<'_>,
    progress: Option<&ProgressBar>,
    observer: Option<&mut dyn StepObserver<StepRecord>>,
    start: impl FnOnce(&PreAlignLoop<R>, &Frame) -> Result<Option<RunRecorder>>,
) -> Result<(RunOutcome, Option<RunRecorder>)> {
    let taught_frame = lp.world.taught_frame()?;
    let first_frame = lp.world.render_at(&lp.joint_positions()?, 0)?;
    let mut recording = start(lp, &taught_frame)?.map(|rec| Recording {
        rec,
        first_frame: &first_frame,
    });
    let initial: Vec<(f64, f64)> = (0..lp.world.arms.len())
        .map(|i| lp.world.pose_error(i).map(|(p, r)| (norm3(p), norm3(r))))
        .collect::<Result<_>>()?;
    let mut bar = progress.cloned();
    let mut observers: Vec<&mut dyn StepObserver<StepRecord>> = Vec::new();
    if let Some(r) = recording.as_mut() {
        observers.push(r);
    }
    if let Some(b) = bar.as_mut() {
        observers.push(b);
    }
    if let Some(o) = observer {
        observers.push(o);
    }
    let (records, end) = episode::run(lp, limits, &mut observers)?;
    drop(observers);
    let recorder = recording.map(|r| r.rec);
    let outcome = outcome(lp, records, &end, &initial, first_frame, taught_frame)?;
    Ok((outcome, recorder))
}

/// The outcome of a finished episode: the summary, the records and the frames to keep.
fn outcome<R: SteppedRobot>(
    lp: &PreAlignLoop<R>,
    records: Vec<StepRecord>,
    end: &EpisodeEnd,
    initial: &[(f64, f64)],
    first_frame: Frame,
    taught_frame: Frame,
) -> Result<RunOutcome> {
    let scenario = &lp.ctl.scenario;
    let stops: Vec<String> = lp
        .ctl
        .arms
        .iter()
        .filter_map(|a| a.stopped.clone())
        .collect();
    let status = if !stops.is_empty() {
        RunStatus::Stopped {
            cause: lp
                .ctl
                .arms
                .iter()
                .find_map(|a| a.stop_cause)
                .unwrap_or(StopCause::FeatureLost),
            reasons: stops,
        }
    } else {
        match end {
            EpisodeEnd::Finished => RunStatus::Ok,
            EpisodeEnd::BudgetExhausted(n) => RunStatus::BudgetExhausted { steps: Some(*n) },
            EpisodeEnd::Interrupted => RunStatus::Interrupted,
            EpisodeEnd::RobotError(m) => RunStatus::RobotError { message: m.clone() },
        }
    };
    let last_frame = lp
        .world
        .render_at(&lp.joint_positions()?, lp.ctl.step_count as u64)?;
    let mut arms = Vec::new();
    for (idx, (arm, init)) in lp.ctl.arms.iter().zip(initial).enumerate() {
        // Evaluation: the world's truth (true kinematics, taught pose).
        let (p, r) = lp.world.pose_error(idx)?;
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
            limit_hits: lp.world.robots[idx].limit_hits(),
            stopped: arm.stopped.clone(),
        });
    }
    let margin_min = records
        .iter()
        .flat_map(|rec| rec.arms.iter().map(|a| a.limit_margin_rad))
        .fold(f64::INFINITY, f64::min);
    let sim_time_s = lp.ctl.step_count as f64 * scenario.control.dt_s;
    let min_border_margin_px = records
        .iter()
        .flat_map(|r| r.arms.iter().map(|a| a.border_margin_px))
        .fold(f64::INFINITY, f64::min);
    let planning = lp.ctl.plan.as_ref().map(|p| PlanningSummary {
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
    let converged = lp.converged() && status.is_ok();
    let summary = RunSummary {
        scenario: scenario.name.clone(),
        seed: lp.ctl.seed,
        converged,
        steps: lp.ctl.step_count,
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
        realtime_factor: None,
        details: PreAlignDetails {
            arms,
            min_border_margin_px,
            planning,
            unplanned: None,
            success_rate_unplanned: None,
        },
        batch: None,
    };
    let plan = lp.ctl.plan.as_ref().map(|p| p.waypoints.clone());
    Ok(RunOutcome {
        summary,
        records,
        first_frame,
        last_frame,
        taught_frame,
        plan,
    })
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
        .details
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
    let figures: Vec<(&str, &str, &str, Vec<crate::runtime::plots::Series>, bool)> = vec![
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
        if let Err(e) = crate::runtime::plots::time_series(
            &dir.join("plots").join(name),
            title,
            y,
            &series,
            log,
        ) {
            eprintln!("warning: plot {name} not written: {e:#}");
        }
    }
    Ok(())
}

/// A row of `trials.csv`: the common columns, then the pre-alignment's own.
fn trial_row(trial: usize, sm: &PreAlignSummary) -> TrialRow {
    let mut row = TrialRow::from_summary(trial, sm, sm.converged);
    let d = &sm.details;
    let opt = |v: Option<String>| v.unwrap_or_default();
    row.extra = vec![
        (
            "min_border_margin_px".into(),
            d.min_border_margin_px.to_string(),
        ),
        (
            "unplanned_converged".into(),
            opt(d.unplanned.as_ref().map(|u| u.converged.to_string())),
        ),
        (
            "unplanned_min_border_margin_px".into(),
            opt(d
                .unplanned
                .as_ref()
                .map(|u| u.details.min_border_margin_px.to_string())),
        ),
        (
            "unplanned_status".into(),
            opt(d.unplanned.as_ref().map(|u| u.status.to_string())),
        ),
    ];
    row
}

/// Run a trial and, when it is planned, the same start without planning for comparison (its run
/// folder goes to `unplanned/` when `out` is given).
fn run_with_comparison(
    scenario: &PreAlignScenario,
    seed: u64,
    bar: Option<&ProgressBar>,
    out: Option<&Path>,
    record: Option<&RecordOptions>,
) -> Result<RunOutcome> {
    let t0 = std::time::Instant::now();
    let mut outcome = run_trial_recorded(scenario, seed, bar, record)?.0;
    let wall_s = t0.elapsed().as_secs_f64();
    outcome.summary.realtime_factor = Some(outcome.summary.sim_time_s / wall_s.max(1e-9));
    if scenario.control.planning.enabled {
        let mut plain = scenario.clone();
        plain.control.planning.enabled = false;
        let un = run_trial(&plain, seed, None).context("comparison run without planning")?;
        if let Some(dir) = out {
            write_run_folder(&dir.join("unplanned"), &un)?;
        }
        outcome.summary.details.unplanned = Some(Box::new(un.summary));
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
) -> Result<PreAlignSummary> {
    demo_pre_align_recorded(scenario, out, seed, trials, None)
}

/// [`demo_pre_align`], recording the (first) trial as MCAP when `record` is given. A batch runs
/// on [`trials::default_threads`] workers; the run folder holds the first trial's files, the
/// summary its keys plus the batch's statistics, `trials.csv` every trial.
pub fn demo_pre_align_recorded(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    record: Option<&RecordOptions>,
) -> Result<PreAlignSummary> {
    demo_pre_align_shard(scenario, out, seed, trials, trials::Shard::WHOLE, record)
}

/// [`demo_pre_align_recorded`] for one shard of a batch (`--shard I/N`, see
/// [`demo_batch_shard`]); a shard other than the whole needs `trials >= 2`.
pub fn demo_pre_align_shard(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    shard: trials::Shard,
    record: Option<&RecordOptions>,
) -> Result<PreAlignSummary> {
    anyhow::ensure!(
        shard == trials::Shard::WHOLE || trials >= 2,
        "--shard {shard} splits a batch: it needs --trials N with N >= 2"
    );
    anyhow::ensure!(trials >= 1, "--trials must be at least 1");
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
    demo_batch_shard(
        scenario,
        out,
        seed,
        trials,
        shard,
        record,
        trials::default_threads(trials)?,
    )
}

/// The batch of [`demo_pre_align_recorded`] on `threads` workers (the result does not depend
/// on it).
pub fn demo_batch(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    record: Option<&RecordOptions>,
    threads: usize,
) -> Result<PreAlignSummary> {
    demo_batch_shard(
        scenario,
        out,
        seed,
        trials,
        trials::Shard::WHOLE,
        record,
        threads,
    )
}

/// The scenario every trial of a batch runs: the paper's start keeps its magnitudes and takes
/// random directions.
pub fn batch_scenario(scenario: &PreAlignScenario) -> PreAlignScenario {
    let mut scenario = scenario.clone();
    if let Some(rel) = scenario.start.relative_error.as_mut() {
        // Monte Carlo over the paper's start: same magnitudes, random directions.
        rel.random_directions = true;
    }
    scenario
}

/// Trial `trial` of a batch on its own: the `trials.csv` row that [`demo_batch`] writes for it
/// when `seed` is the trial's seed (the batch's seed + `trial`). `scenario` is the scenario as
/// given to the batch.
pub fn batch_trial_row(scenario: &PreAlignScenario, trial: usize, seed: u64) -> Result<TrialRow> {
    let o = run_with_comparison(&batch_scenario(scenario), seed, None, None, None)
        .with_context(|| format!("trial {trial} (seed {seed})"))?;
    Ok(trial_row(trial, &o.summary))
}

/// [`demo_batch`] for the trials of `shard` only (`--shard I/N`): `trials.csv` has their rows
/// (batch-wide indices and seeds), the run folder the shard's first trial, the summary the
/// shard's statistics.
pub fn demo_batch_shard(
    scenario: &PreAlignScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    shard: trials::Shard,
    record: Option<&RecordOptions>,
    threads: usize,
) -> Result<PreAlignSummary> {
    run_folder::create(out)?;
    let scenario = batch_scenario(scenario);
    let range = shard.range(trials);
    anyhow::ensure!(
        !range.is_empty(),
        "--shard {shard}: no trial of {trials} falls in this shard"
    );
    let (first_trial, trials) = (range.start, range.len());
    let seed = trials::trial_seed(seed, first_trial);
    let bar = ProgressBar::new(trials as u64).with_prefix("trials");
    let (outcomes, throughput) = trials::run_seeded_timed(seed, trials, threads, |t, s| {
        let o = run_with_comparison(&scenario, s, None, None, record.filter(|_| t == 0))
            .with_context(|| format!("trial {} (seed {s})", first_trial + t));
        bar.inc(1);
        o
    });
    bar.finish_and_clear();
    let mut rows = Vec::new();
    let mut first: Option<RunOutcome> = None;
    for (t, o) in outcomes.into_iter().enumerate() {
        let o = o?;
        rows.push(trial_row(first_trial + t, &o.summary));
        if first.is_none() {
            first = Some(o);
        }
    }
    let first = first.context("no trial ran")?;
    write_run_folder(out, &first)?;
    trials::write_trials_csv(&out.join("trials.csv"), &rows)?;
    let mut summary = first.summary.clone();
    let compared = summary.details.unplanned.is_some();
    if compared {
        let ok_plain = rows
            .iter()
            .filter(|r| {
                r.extra
                    .iter()
                    .any(|(k, v)| k == "unplanned_converged" && v == "true")
            })
            .count();
        summary.details.success_rate_unplanned = Some(ok_plain as f64 / trials as f64);
    }
    summary.batch = Some(BatchStats {
        throughput: Some(throughput),
        ..BatchStats::of(&rows)
    });
    run_folder::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}
