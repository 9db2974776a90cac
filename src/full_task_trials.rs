//! Monte-Carlo robustness of the full dual-arm task (`vservo demo plug-socket --trials N`):
//! random initial relative errors of the paper's magnitude (random directions), Gaussian
//! measurement noise on every image point and calibration errors of the controller's camera
//! models (both cameras and the mobile camera's mount), one trial per seed.
//!
//! A trial succeeds when both steps end and every per-axis final error is within the paper's
//! tolerance (5 mm / 2 deg, section 6). Trials run on `std::thread::available_parallelism`
//! worker threads; every trial depends only on its seed, so the result does not depend on the
//! number of threads.

use crate::full_task::{run_full_task, write_full_task_folder, FullTaskScenario};
use crate::scenario::CalibrationErrorSpec;
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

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
    s.self_motion_posture_gain = s.self_motion_posture_gain.max(2.0);
    s
}

/// One trial's result (a row of `trials.csv`).
#[derive(Debug, Clone, Serialize)]
pub struct TrialRow {
    /// Trial seed.
    pub seed: u64,
    /// Both steps ended.
    pub converged: bool,
    /// Converged and within the paper's tolerance on every axis.
    pub success: bool,
    /// Simulated time to the end of the run, s.
    pub time_s: f64,
    /// Final position error per base axis, mm.
    pub pos_x_mm: f64,
    /// See `pos_x_mm`.
    pub pos_y_mm: f64,
    /// See `pos_x_mm`.
    pub pos_z_mm: f64,
    /// Final orientation error per base axis, deg.
    pub rot_x_deg: f64,
    /// See `rot_x_deg`.
    pub rot_y_deg: f64,
    /// See `rot_x_deg`.
    pub rot_z_deg: f64,
    /// Initial position error norm, mm.
    pub initial_position_mm: f64,
    /// Initial rotation angle, deg (norm of the per-axis rotation vector).
    pub initial_orientation_deg: f64,
    /// `ok` or why the trial failed.
    pub status: String,
}

impl TrialRow {
    fn max_pos_mm(&self) -> f64 {
        self.pos_x_mm
            .abs()
            .max(self.pos_y_mm.abs())
            .max(self.pos_z_mm.abs())
    }
    fn max_rot_deg(&self) -> f64 {
        self.rot_x_deg
            .abs()
            .max(self.rot_y_deg.abs())
            .max(self.rot_z_deg.abs())
    }
}

/// Statistics over the trials (`summary.json` of the run folder, printed by the CLI).
#[derive(Debug, Clone, Serialize)]
pub struct TrialsSummary {
    /// Scenario name.
    pub scenario: String,
    /// First seed.
    pub seed: u64,
    /// Number of trials.
    pub trials: usize,
    /// What was perturbed.
    pub robustness: RobustnessSpec,
    /// Successful trials (converged and within 5 mm / 2 deg on every axis).
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Median over the converged trials of the largest per-axis position error, mm.
    pub median_position_error_mm: f64,
    /// Worst (over the converged trials) largest per-axis position error, mm.
    pub worst_position_error_mm: f64,
    /// Median over the converged trials of the largest per-axis orientation error, deg.
    pub median_orientation_error_deg: f64,
    /// Worst largest per-axis orientation error over the converged trials, deg.
    pub worst_orientation_error_deg: f64,
    /// Median simulated time to converge over the converged trials, s.
    pub median_time_to_converge_s: f64,
    /// Failure statuses with their counts.
    pub failures: Vec<(String, usize)>,
}

/// Median (the mean of the two middle values for an even count); NaN for no values.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Run one trial; an error setting it up (no reachable start...) is a failed row, not an abort.
pub fn run_trial(scenario: &FullTaskScenario, seed: u64) -> TrialRow {
    let failed = |status: String| TrialRow {
        seed,
        converged: false,
        success: false,
        time_s: f64::NAN,
        pos_x_mm: f64::NAN,
        pos_y_mm: f64::NAN,
        pos_z_mm: f64::NAN,
        rot_x_deg: f64::NAN,
        rot_y_deg: f64::NAN,
        rot_z_deg: f64::NAN,
        initial_position_mm: f64::NAN,
        initial_orientation_deg: f64::NAN,
        status,
    };
    let out = match run_full_task(scenario, seed, None) {
        Ok(o) => o,
        Err(e) => return failed(format!("{e:#}")),
    };
    let dt = scenario.step1.control.dt_s;
    let time_s = out
        .step2
        .last()
        .map_or(out.step1.summary.sim_time_s, |r| r.t_s + dt);
    let [px, py, pz] = out.final_position_error_mm;
    let [rx, ry, rz] = out.final_orientation_error_deg;
    let norm = |a: [f64; 3]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut row = TrialRow {
        seed,
        converged: out.converged,
        success: false,
        time_s,
        pos_x_mm: px,
        pos_y_mm: py,
        pos_z_mm: pz,
        rot_x_deg: rx,
        rot_y_deg: ry,
        rot_z_deg: rz,
        initial_position_mm: norm(out.initial_position_error_mm),
        initial_orientation_deg: norm(out.initial_orientation_error_deg),
        status: out.status.clone(),
    };
    row.success = row.converged
        && row.max_pos_mm() < PAPER_POSITION_TOLERANCE_MM
        && row.max_rot_deg() < PAPER_ORIENTATION_TOLERANCE_DEG;
    if row.converged && !row.success {
        row.status = "converged outside the paper's 5 mm / 2 deg".into();
    }
    row
}

/// The failure class of a status: its text with every number replaced by `#` (so that "lost
/// at t = 3.2 s" and "lost at t = 4.08 s" count together).
fn failure_class(status: &str) -> String {
    let mut out = String::with_capacity(status.len());
    for ch in status.chars() {
        let numeric = ch.is_ascii_digit() || (ch == '.' && out.ends_with('#'));
        if numeric {
            if !out.ends_with('#') {
                out.push('#');
            }
        } else {
            out.push(ch);
        }
    }
    out
}

/// Run `trials` trials (seeds `seed`, `seed + 1`, ...) of `base` under `spec`; writes
/// `trials.csv`, `summary.json` and the first trial's run folder (`first/`) into `out`.
pub fn run_trials(
    base: &FullTaskScenario,
    spec: &RobustnessSpec,
    out: &Path,
    seed: u64,
    trials: usize,
) -> Result<TrialsSummary> {
    anyhow::ensure!(trials >= 1, "--trials must be at least 1");
    spec.calibration_error.validate()?;
    crate::run_folder::create(out)?;
    let scenario = trial_scenario(base, spec);
    let bar = indicatif::ProgressBar::new(trials as u64).with_prefix("trials");
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<TrialRow>> = Mutex::new(Vec::new());
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(trials);
    std::thread::scope(|sc| {
        for _ in 0..workers {
            sc.spawn(|| loop {
                let t = next.fetch_add(1, Ordering::Relaxed);
                if t >= trials {
                    break;
                }
                let row = run_trial(&scenario, seed.wrapping_add(t as u64));
                bar.inc(1);
                if let Ok(mut r) = rows.lock() {
                    r.push(row);
                }
            });
        }
    });
    bar.finish_and_clear();
    let mut rows = rows
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a trial worker panicked"))?;
    rows.sort_by_key(|r| r.seed);
    let mut w = csv::Writer::from_path(out.join("trials.csv"))
        .with_context(|| format!("{}: cannot write", out.join("trials.csv").display()))?;
    for r in &rows {
        w.serialize(r)?;
    }
    w.flush()?;
    // The first trial's full run folder (plots, steps.csv), re-run: runs are deterministic.
    let first = run_full_task(&scenario, seed, None);
    if let Ok(o) = &first {
        write_full_task_folder(&out.join("first"), &scenario, seed, o)?;
    }
    let converged: Vec<&TrialRow> = rows.iter().filter(|r| r.converged).collect();
    let successes = rows.iter().filter(|r| r.success).count();
    let mut failures: Vec<(String, usize)> = Vec::new();
    for r in rows.iter().filter(|r| !r.success) {
        let class = failure_class(&r.status);
        match failures.iter_mut().find(|(c, _)| *c == class) {
            Some((_, n)) => *n += 1,
            None => failures.push((class, 1)),
        }
    }
    failures.sort_by(|a, b| b.1.cmp(&a.1));
    let worst = |f: &dyn Fn(&TrialRow) -> f64| {
        converged
            .iter()
            .map(|r| f(r))
            .fold(f64::NAN, |a: f64, b| if a.is_nan() { b } else { a.max(b) })
    };
    let summary = TrialsSummary {
        scenario: scenario.name.clone(),
        seed,
        trials,
        robustness: *spec,
        successes,
        success_rate: successes as f64 / trials as f64,
        median_position_error_mm: median(converged.iter().map(|r| r.max_pos_mm()).collect()),
        worst_position_error_mm: worst(&|r| r.max_pos_mm()),
        median_orientation_error_deg: median(converged.iter().map(|r| r.max_rot_deg()).collect()),
        worst_orientation_error_deg: worst(&|r| r.max_rot_deg()),
        median_time_to_converge_s: median(converged.iter().map(|r| r.time_s).collect()),
        failures,
    };
    crate::run_folder::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }

    #[test]
    fn failure_classes_ignore_numbers() {
        assert_eq!(
            failure_class("marker right/2 lost at t = 3.24 s (x=3)"),
            "marker right/# lost at t = # s (x=#)"
        );
        assert_eq!(
            failure_class("step 2: budget of 2500 steps exhausted"),
            "step #: budget of # steps exhausted"
        );
    }

    #[test]
    fn calibration_errors_stay_within_their_bounds() {
        use rand::SeedableRng;
        let spec = CalibrationErrorSpec::default();
        let cam = vservo_calib::Camera::from_hfov(70.0, 640, 480).unwrap();
        let pose = vservo_control::look_at(
            nalgebra::Point3::new(0.1, 0.2, 1.5),
            nalgebra::Point3::new(0.5, 0.0, 1.0),
            nalgebra::Vector3::z(),
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut worst_mm, mut worst_deg, mut worst_frac) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..200 {
            let c = spec.perturb_camera(&cam, &mut rng);
            for (a, b) in [
                (c.fx_px, cam.fx_px),
                (c.fy_px, cam.fy_px),
                (c.cx_px, cam.cx_px),
                (c.cy_px, cam.cy_px),
            ] {
                worst_frac = worst_frac.max((a / b - 1.0).abs());
            }
            let p = spec.perturb_pose(&pose, &mut rng);
            let (a, b) = (p.inverse(), pose.inverse());
            let d = (a.translation.vector - b.translation.vector).abs().max() * 1000.0;
            worst_mm = worst_mm.max(d);
            worst_deg = worst_deg.max((a.rotation * b.rotation.inverse()).angle().to_degrees());
        }
        assert!(
            worst_frac <= 0.03 + 1e-12 && worst_frac > 0.02,
            "{worst_frac}"
        );
        assert!(worst_mm <= 5.0 + 1e-9 && worst_mm > 4.0, "{worst_mm}");
        assert!(worst_deg <= 1.0 + 1e-9 && worst_deg > 0.8, "{worst_deg}");
    }

    #[test]
    fn trial_scenario_applies_the_perturbations() {
        let base = FullTaskScenario::plug_socket();
        let s = trial_scenario(&base, &RobustnessSpec::default());
        assert_eq!(s.step1.measurement_noise_px, 0.5);
        assert!(s.step1.calibration_error.is_some());
        assert!(s.step1.start.relative_error.unwrap().random_directions);
        assert!(s.step1.control.converged_px >= 2.0);
    }
}
