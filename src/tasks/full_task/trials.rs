//! Monte-Carlo robustness of the full dual-arm task (`vservo demo plug-socket --trials N`):
//! random initial relative errors of the paper's magnitude (random directions), Gaussian
//! measurement noise on every image point and calibration errors of the controller's camera
//! models (both cameras and the mobile camera's mount), one trial per seed.
//!
//! A trial succeeds when both steps end and every per-axis final error is within the paper's
//! tolerance (5 mm / 2 deg, section 6). Trials run on the runtime's seeded trials runner
//! ([`crate::runtime::trials`]); every trial depends only on its seed, so the result does not
//! depend on the number of threads.

use super::report::{full_task_summary, write_full_task_folder, FullTaskSummary};
use super::{run_full_task, FullTaskOutcome, FullTaskScenario};
use crate::runtime::run_folder;
use crate::runtime::stats::{max_abs3, norm3};
use crate::runtime::summary::{BatchStats, RunStatus, TrialRow};
use crate::runtime::trials;
use crate::tasks::pre_align::scenario::CalibrationErrorSpec;
use anyhow::Result;
use serde::Serialize;
use std::path::Path;

/// The paper's tolerance on every position axis, mm.
pub const PAPER_POSITION_TOLERANCE_MM: f64 = 5.0;
/// The paper's tolerance on every orientation axis, deg.
pub const PAPER_ORIENTATION_TOLERANCE_DEG: f64 = 2.0;

/// What the Monte-Carlo trials perturb.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobustnessSpec {
    /// Measurement noise on every image point, px.
    pub measurement_noise_px: f64,
    /// Calibration errors of the controller's camera models.
    pub calibration_error: CalibrationErrorSpec,
}

impl Default for RobustnessSpec {
    /// The robustness run: 0.5 px noise, intrinsics ±3 %, camera poses ±5 mm / 1 deg.
    fn default() -> Self {
        Self {
            measurement_noise_px: 0.5,
            calibration_error: CalibrationErrorSpec::default(),
        }
    }
}

/// The scenario of the trials: random directions of the paper's initial error, the
/// perturbations of `spec`, and thresholds that noise lets converge (step 1: the marker
/// convergence threshold and the waypoint advance at least 4 sigma of the noise, step 2 then
/// removes what step 1 leaves; step 2: the settling tolerance on the mean command).
pub fn trial_scenario(base: &FullTaskScenario, spec: &RobustnessSpec) -> FullTaskScenario {
    let mut s = base.clone();
    if let Some(rel) = s.step1.start.relative_error.as_mut() {
        rel.random_directions = true;
    }
    s.step1.measurement_noise_px = spec.measurement_noise_px;
    s.step1.calibration_error = Some(spec.calibration_error);
    let floor = 4.0 * spec.measurement_noise_px;
    s.step1.control.converged_px = s.step1.control.converged_px.max(floor);
    s.step1.control.planning.advance_px = s.step1.control.planning.advance_px.max(floor);
    // The settling test of step 2 compares the mean command of one second with a tolerance;
    // that mean is the net joint motion over the second, and with noise the pose jitters
    // (0.5 px: about 0.3 mm / 0.75 deg about the axis, joints about 0.013 rad): 0.1 rad/s per
    // px of noise.
    s.done_joint_speed_rad_s = s
        .done_joint_speed_rad_s
        .max(0.1 * spec.measurement_noise_px);
    // With noise and a wrong mobile-camera mount the self-motion drifts faster: a stiffer
    // posture term (2 /s; without noise it slows the final settling, so it is not the default).
    // Off (the paper's form) stays off.
    if s.self_motion_posture_gain > 0.0 {
        s.self_motion_posture_gain = s.self_motion_posture_gain.max(2.0);
    }
    s
}

/// The row of one trial, and its outcome when `keep` (the first trial's run folder); an error
/// setting it up (no reachable start...) is a failed row, not an abort.
pub fn run_trial(
    scenario: &FullTaskScenario,
    trial: usize,
    seed: u64,
    keep: bool,
) -> (TrialRow, Option<FullTaskOutcome>) {
    let out = match run_full_task(scenario, seed, None) {
        Ok(o) => o,
        Err(e) => {
            let mut row = TrialRow::failed(
                trial,
                seed,
                RunStatus::SetupFailed {
                    message: format!("{e:#}"),
                },
            );
            row.extra = vec![
                ("initial_position_mm".into(), f64::NAN.to_string()),
                ("initial_orientation_deg".into(), f64::NAN.to_string()),
            ];
            return (row, None);
        }
    };
    let s = full_task_summary(scenario, seed, &out);
    let within = max_abs3(s.final_position_error_mm) < PAPER_POSITION_TOLERANCE_MM
        && max_abs3(s.final_orientation_error_deg) < PAPER_ORIENTATION_TOLERANCE_DEG;
    let mut row = TrialRow::from_summary(trial, &s, s.converged && within);
    if s.converged && !within {
        row.status = RunStatus::OutsideTolerance {
            tolerance: "the paper's 5 mm / 2 deg".into(),
        };
    }
    row.extra = vec![
        (
            "initial_position_mm".into(),
            norm3(s.details.initial_position_error_mm).to_string(),
        ),
        (
            "initial_orientation_deg".into(),
            norm3(s.details.initial_orientation_error_deg).to_string(),
        ),
    ];
    (row, keep.then_some(out))
}

/// Run `trials` trials (seeds `seed`, `seed + 1`, ...) of `base` under `spec` on `threads`
/// workers (the result does not depend on it); writes `trials.csv`, the first trial's run
/// folder and `summary.json` (the first trial's keys and the batch's statistics) into `out`.
pub fn run_trials(
    base: &FullTaskScenario,
    spec: &RobustnessSpec,
    out: &Path,
    seed: u64,
    trials: usize,
    threads: usize,
) -> Result<FullTaskSummary> {
    anyhow::ensure!(trials >= 1, "--trials must be at least 1");
    spec.calibration_error.validate()?;
    run_folder::create(out)?;
    let scenario = trial_scenario(base, spec);
    let bar = indicatif::ProgressBar::new(trials as u64).with_prefix("trials");
    let (results, throughput) = trials::run_seeded_timed(seed, trials, threads, |k, s| {
        let r = run_trial(&scenario, k, s, k == 0);
        bar.inc(1);
        r
    });
    bar.finish_and_clear();
    let mut first = None;
    let mut rows = Vec::new();
    for (row, o) in results {
        rows.push(row);
        if first.is_none() {
            first = o;
        }
    }
    trials::write_trials_csv(&out.join("trials.csv"), &rows)?;
    let mut summary = match &first {
        Some(o) => write_full_task_folder(out, &scenario, seed, o)?,
        None => anyhow::bail!("trial 0 (seed {seed}): {}", rows[0].status),
    };
    summary.details.robustness = Some(*spec);
    summary.batch = Some(BatchStats {
        throughput: Some(throughput),
        ..BatchStats::of(&rows)
    });
    run_folder::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}
