//! The one run summary (`summary.json` of every run folder): the keys of the run-folder
//! contract once, the task's details flattened in, a typed status, and the one-line result
//! every command prints.

use super::stats::{max_abs3, max_or_nan, median};
use serde::{Serialize, Serializer};
use std::fmt;

/// A phase of a run (name, start and end in simulation time).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Phase {
    /// Phase name.
    pub name: String,
    /// Start, seconds.
    pub start_s: f64,
    /// End, seconds.
    pub end_s: f64,
}

/// What stopped an arm or a servo before it converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum StopCause {
    /// A tracked feature was lost (marker, tip mark, rod edge).
    FeatureLost,
    /// The robot stalled (a joint at its limit with the task unfinished).
    Stalled,
    /// The control law could not compute a command (singular matrix, non-finite value).
    LawFailed,
    /// The frames were older than the safety layer accepts (a camera clock or buffering fault).
    StaleFeatures,
}

impl StopCause {
    /// A short label (failure classes of a batch).
    pub fn label(self) -> &'static str {
        match self {
            StopCause::FeatureLost => "feature lost",
            StopCause::Stalled => "stalled",
            StopCause::LawFailed => "control law failed",
            StopCause::StaleFeatures => "stale features",
        }
    }
}

/// Why a run ended. Serialised as its text (`"ok"` or the reason), as in every earlier
/// `summary.json`.
#[derive(Debug, Clone, PartialEq)]
pub enum RunStatus {
    /// Converged, or ran to its natural end.
    Ok,
    /// The step budget ran out (`steps`: the budget, when the task names it).
    BudgetExhausted {
        /// The budget, steps.
        steps: Option<usize>,
    },
    /// The controller stopped the robots; `reasons` per arm, joined by `; `.
    Stopped {
        /// The first cause.
        cause: StopCause,
        /// Per-arm reasons.
        reasons: Vec<String>,
    },
    /// Ctrl-C: the robots were stopped.
    Interrupted,
    /// The robot (driver or controller) failed.
    RobotError {
        /// The driver's message.
        message: String,
    },
    /// A multi-step task's first step did not converge; the second did not start.
    Step1NotConverged(Box<RunStatus>),
    /// Step 2's step budget ran out.
    Step2BudgetExhausted {
        /// The budget, steps.
        steps: usize,
    },
    /// Step 2 stopped.
    Step2Stopped {
        /// Why.
        reason: String,
    },
    /// The servo stopped itself (the uncalibrated servo's own reason).
    ServoStopped {
        /// Why.
        cause: StopCause,
        /// The servo's reason.
        reason: String,
    },
    /// Converged, but outside the tolerance a batch judges success by.
    OutsideTolerance {
        /// The tolerance, as text (`the paper's 5 mm / 2 deg`).
        tolerance: String,
    },
    /// The trial could not be set up (no reachable start...).
    SetupFailed {
        /// Why.
        message: String,
    },
    /// The method was not run in this trial.
    NotRun,
}

impl RunStatus {
    /// True for [`RunStatus::Ok`].
    pub fn is_ok(&self) -> bool {
        matches!(self, RunStatus::Ok)
    }

    /// The failure class of a batch: the kind of ending, without the numbers of this run.
    pub fn class(&self) -> String {
        match self {
            RunStatus::Ok => "ok".into(),
            RunStatus::BudgetExhausted { .. } => "step budget exhausted".into(),
            RunStatus::Stopped { cause, .. } => format!("stopped: {}", cause.label()),
            RunStatus::Interrupted => "interrupted".into(),
            RunStatus::RobotError { .. } => "robot error".into(),
            RunStatus::Step1NotConverged(inner) => {
                format!("step 1 did not converge: {}", inner.class())
            }
            RunStatus::Step2BudgetExhausted { .. } => "step 2: step budget exhausted".into(),
            RunStatus::Step2Stopped { .. } => "stopped in step 2".into(),
            RunStatus::ServoStopped { cause, .. } => format!("servo stopped: {}", cause.label()),
            RunStatus::OutsideTolerance { .. } => "converged outside the tolerance".into(),
            RunStatus::SetupFailed { .. } => "set-up failed".into(),
            RunStatus::NotRun => "not run".into(),
        }
    }
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunStatus::Ok => write!(f, "ok"),
            RunStatus::BudgetExhausted { steps: Some(n) } => {
                write!(f, "step budget of {n} steps exhausted")
            }
            RunStatus::BudgetExhausted { steps: None } => write!(f, "step budget exhausted"),
            RunStatus::Stopped { reasons, .. } => write!(f, "stopped: {}", reasons.join("; ")),
            RunStatus::Interrupted => write!(f, "interrupted (Ctrl-C): robots stopped"),
            RunStatus::RobotError { message } => write!(f, "robot error: {message}"),
            RunStatus::Step1NotConverged(inner) => write!(f, "step 1 did not converge: {inner}"),
            RunStatus::Step2BudgetExhausted { steps } => {
                write!(f, "step 2: budget of {steps} steps exhausted")
            }
            RunStatus::Step2Stopped { reason } => write!(f, "stopped in step 2: {reason}"),
            RunStatus::ServoStopped { reason, .. } => write!(f, "{reason}"),
            RunStatus::OutsideTolerance { tolerance } => {
                write!(f, "converged outside {tolerance}")
            }
            RunStatus::SetupFailed { message } => write!(f, "{message}"),
            RunStatus::NotRun => write!(f, "not run"),
        }
    }
}

impl Serialize for RunStatus {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// What a batch of trials adds to the summary (`--trials N`), over every trial of the batch.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BatchStats {
    /// Number of trials.
    pub trials: usize,
    /// Successful trials (the task's criterion, e.g. converged within the paper's tolerance).
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Median over the converged trials of the largest per-axis position error, mm.
    pub median_position_error_mm: f64,
    /// Worst largest per-axis position error of the converged trials, mm.
    pub worst_position_error_mm: f64,
    /// Median over the converged trials of the largest per-axis orientation error, deg.
    pub median_orientation_error_deg: f64,
    /// Worst largest per-axis orientation error of the converged trials, deg.
    pub worst_orientation_error_deg: f64,
    /// Worst final feature error of the converged trials.
    pub worst_final_feature_error_px: f64,
    /// Median simulated time of the converged trials, s.
    pub median_time_to_converge_s: f64,
    /// Failure classes ([`RunStatus::class`]) with their counts, most frequent first.
    pub failures: Vec<(String, usize)>,
    /// What the per-run keys describe in a batch.
    pub note: String,
    /// How fast the batch ran (wall clock; set by the task's batch runner, `None` for stats
    /// computed from rows alone). Differs from run to run, unlike every other key.
    #[serde(flatten)]
    pub throughput: Option<super::trials::Throughput>,
}

/// One trial of a batch: the keys every task reports (a row of `trials.csv`), then the
/// task's own columns.
#[derive(Debug, Clone)]
pub struct TrialRow {
    /// Trial index (0-based).
    pub trial: usize,
    /// Its seed.
    pub seed: u64,
    /// The run converged.
    pub converged: bool,
    /// The task's success criterion.
    pub success: bool,
    /// Simulated time of the run, s.
    pub sim_time_s: f64,
    /// Final feature error (the task's unit: px, or scaled sub-task error).
    pub final_feature_error_px: f64,
    /// Final position error per axis, mm.
    pub final_position_error_mm: [f64; 3],
    /// Final orientation error per axis, deg.
    pub final_orientation_error_deg: [f64; 3],
    /// Smallest joint-limit margin, rad.
    pub joint_limit_margin_min_rad: f64,
    /// How it ended.
    pub status: RunStatus,
    /// The task's own columns (name, value), the same names in every row of a batch.
    pub extra: Vec<(String, String)>,
}

impl TrialRow {
    /// A row for a trial that could not run (`status` says why); every number NaN.
    pub fn failed(trial: usize, seed: u64, status: RunStatus) -> Self {
        Self {
            trial,
            seed,
            converged: false,
            success: false,
            sim_time_s: f64::NAN,
            final_feature_error_px: f64::NAN,
            final_position_error_mm: [f64::NAN; 3],
            final_orientation_error_deg: [f64::NAN; 3],
            joint_limit_margin_min_rad: f64::NAN,
            status,
            extra: Vec::new(),
        }
    }

    /// A row from a run's summary (`success`: the task's criterion).
    pub fn from_summary<D>(trial: usize, s: &RunSummary<D>, success: bool) -> Self {
        Self {
            trial,
            seed: s.seed,
            converged: s.converged,
            success,
            sim_time_s: s.sim_time_s,
            final_feature_error_px: s.final_feature_error_px,
            final_position_error_mm: s.final_position_error_mm,
            final_orientation_error_deg: s.final_orientation_error_deg,
            joint_limit_margin_min_rad: s.joint_limit_margin_min_rad,
            status: s.status.clone(),
            extra: Vec::new(),
        }
    }

    /// The column names: the common ones, then `extra`'s.
    pub fn header(&self) -> Vec<String> {
        let mut h: Vec<String> = [
            "trial",
            "seed",
            "converged",
            "success",
            "sim_time_s",
            "final_feature_error_px",
            "pos_err_x_mm",
            "pos_err_y_mm",
            "pos_err_z_mm",
            "rot_err_x_deg",
            "rot_err_y_deg",
            "rot_err_z_deg",
            "joint_limit_margin_min_rad",
            "status",
        ]
        .map(String::from)
        .to_vec();
        h.extend(self.extra.iter().map(|(k, _)| k.clone()));
        h
    }

    /// The values, in [`header`](Self::header) order (floats in Rust's shortest round-trip
    /// form, NaN as `NaN`).
    pub fn values(&self) -> Vec<String> {
        let mut v = vec![
            self.trial.to_string(),
            self.seed.to_string(),
            self.converged.to_string(),
            self.success.to_string(),
            self.sim_time_s.to_string(),
            self.final_feature_error_px.to_string(),
        ];
        v.extend(self.final_position_error_mm.iter().map(f64::to_string));
        v.extend(self.final_orientation_error_deg.iter().map(f64::to_string));
        v.push(self.joint_limit_margin_min_rad.to_string());
        v.push(self.status.to_string());
        v.extend(self.extra.iter().map(|(_, x)| x.clone()));
        v
    }
}

impl BatchStats {
    /// The statistics of a batch's rows.
    pub fn of(rows: &[TrialRow]) -> Self {
        let converged: Vec<&TrialRow> = rows.iter().filter(|r| r.converged).collect();
        let successes = rows.iter().filter(|r| r.success).count();
        let mut failures: Vec<(String, usize)> = Vec::new();
        for r in rows.iter().filter(|r| !r.success) {
            let class = match &r.status {
                RunStatus::Ok => "converged, not a success".to_string(),
                s => s.class(),
            };
            match failures.iter_mut().find(|(c, _)| *c == class) {
                Some((_, n)) => *n += 1,
                None => failures.push((class, 1)),
            }
        }
        failures.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        let pos = |r: &&TrialRow| max_abs3(r.final_position_error_mm);
        let rot = |r: &&TrialRow| max_abs3(r.final_orientation_error_deg);
        Self {
            trials: rows.len(),
            successes,
            success_rate: successes as f64 / rows.len().max(1) as f64,
            median_position_error_mm: median(converged.iter().map(pos).collect()),
            worst_position_error_mm: max_or_nan(converged.iter().map(pos)),
            median_orientation_error_deg: median(converged.iter().map(rot).collect()),
            worst_orientation_error_deg: max_or_nan(converged.iter().map(rot)),
            worst_final_feature_error_px: max_or_nan(
                converged.iter().map(|r| r.final_feature_error_px),
            ),
            median_time_to_converge_s: median(converged.iter().map(|r| r.sim_time_s).collect()),
            failures,
            note: "per-run keys describe the first trial; trials.csv has every trial".into(),
            throughput: None,
        }
    }
}

/// `summary.json`: the run-folder contract's keys, then the task's `details` flattened in,
/// then, for a batch, its statistics.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary<D> {
    /// Scenario name.
    pub scenario: String,
    /// Trial seed (of the first trial in a batch).
    pub seed: u64,
    /// The task's convergence criterion held at the end.
    pub converged: bool,
    /// Control steps done.
    pub steps: usize,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// Final feature error (px, or the task's scaled error).
    pub final_feature_error_px: f64,
    /// Final position error the scenario is about, per axis, signed, mm.
    pub final_position_error_mm: [f64; 3],
    /// Final orientation error, per axis (rotation vector), signed, degrees.
    pub final_orientation_error_deg: [f64; 3],
    /// Smallest distance of any joint to a limit over the run, rad.
    pub joint_limit_margin_min_rad: f64,
    /// Phases of the run.
    pub phases: Vec<Phase>,
    /// How the run ended.
    pub status: RunStatus,
    /// Simulated time over the wall time of the run's loop (`demo pre-align` single runs; `None`
    /// elsewhere, and then not written). The one wall-clock number of `summary.json`: it differs
    /// from run to run, everything else is deterministic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime_factor: Option<f64>,
    /// What is specific to the task.
    #[serde(flatten)]
    pub details: D,
    /// A batch's statistics (`--trials N`), `None` for a single run.
    #[serde(flatten)]
    pub batch: Option<BatchStats>,
}

impl<D> RunSummary<D> {
    /// The same summary with other details.
    pub fn map_details<E>(self, f: impl FnOnce(D) -> E) -> RunSummary<E> {
        RunSummary {
            scenario: self.scenario,
            seed: self.seed,
            converged: self.converged,
            steps: self.steps,
            sim_time_s: self.sim_time_s,
            final_feature_error_px: self.final_feature_error_px,
            final_position_error_mm: self.final_position_error_mm,
            final_orientation_error_deg: self.final_orientation_error_deg,
            joint_limit_margin_min_rad: self.joint_limit_margin_min_rad,
            phases: self.phases,
            status: self.status,
            realtime_factor: self.realtime_factor,
            details: f(self.details),
            batch: self.batch,
        }
    }
}

/// The one-line result of a run (or of a batch: its rates and errors).
impl<D> fmt::Display for RunSummary<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = self.final_position_error_mm;
        let r = self.final_orientation_error_deg;
        match &self.batch {
            None => write!(
                f,
                "{}: converged={} steps={} sim_time={:.2}s feature_error={:.3}px position_error_mm=[{:.3}, {:.3}, {:.3}] orientation_error_deg=[{:.3}, {:.3}, {:.3}] status={}",
                self.scenario, self.converged, self.steps, self.sim_time_s,
                self.final_feature_error_px, p[0], p[1], p[2], r[0], r[1], r[2], self.status
            )
            .and_then(|()| match self.realtime_factor {
                Some(x) => write!(f, " realtime_factor={x:.1}x"),
                None => Ok(()),
            }),
            Some(b) => {
                write!(
                    f,
                    "{}: trials={} success={}/{} ({:.1} %) | median final error {:.3} mm / {:.3} deg | worst {:.3} mm / {:.3} deg | median time to converge {:.2} s",
                    self.scenario, b.trials, b.successes, b.trials, 100.0 * b.success_rate,
                    b.median_position_error_mm, b.median_orientation_error_deg,
                    b.worst_position_error_mm, b.worst_orientation_error_deg,
                    b.median_time_to_converge_s
                )?;
                if let Some(tp) = &b.throughput {
                    write!(
                        f,
                        " | {:.1} trials/min on {} worker{} ({:.1} s)",
                        tp.trials_per_minute,
                        tp.workers,
                        if tp.workers == 1 { "" } else { "s" },
                        tp.wall_time_s
                    )?;
                }
                for (class, n) in &b.failures {
                    write!(f, "\n  failed {n}x: {class}")?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn row(trial: usize, converged: bool, success: bool, status: RunStatus, pos: f64) -> TrialRow {
        TrialRow {
            trial,
            seed: trial as u64 + 1,
            converged,
            success,
            sim_time_s: 2.0 + trial as f64,
            final_feature_error_px: 0.1,
            final_position_error_mm: [pos, -2.0 * pos, 0.0],
            final_orientation_error_deg: [0.0, 0.5, -0.25],
            joint_limit_margin_min_rad: 0.3,
            status,
            extra: vec![("task_column".into(), format!("x{trial}"))],
        }
    }

    #[test]
    fn status_serialises_as_the_earlier_strings() {
        let cases = [
            (RunStatus::Ok, "ok"),
            (
                RunStatus::BudgetExhausted { steps: Some(400) },
                "step budget of 400 steps exhausted",
            ),
            (
                RunStatus::Stopped {
                    cause: StopCause::FeatureLost,
                    reasons: vec!["a".into(), "b".into()],
                },
                "stopped: a; b",
            ),
            (
                RunStatus::Step1NotConverged(Box::new(RunStatus::Interrupted)),
                "step 1 did not converge: interrupted (Ctrl-C): robots stopped",
            ),
        ];
        for (s, text) in cases {
            assert_eq!(serde_json::to_value(&s).unwrap(), serde_json::json!(text));
        }
    }

    #[test]
    fn failure_classes_group_by_kind_not_by_numbers() {
        let lost = |t: &str| RunStatus::Stopped {
            cause: StopCause::FeatureLost,
            reasons: vec![format!("marker right/2 lost at t = {t} s")],
        };
        let rows = vec![
            row(0, true, true, RunStatus::Ok, 1.0),
            row(1, false, false, lost("3.24"), f64::NAN),
            row(2, false, false, lost("4.08"), f64::NAN),
            row(
                3,
                true,
                false,
                RunStatus::OutsideTolerance {
                    tolerance: "x".into(),
                },
                9.0,
            ),
        ];
        let b = BatchStats::of(&rows);
        assert_eq!(b.trials, 4);
        assert_eq!(b.successes, 1);
        assert_eq!(b.success_rate, 0.25);
        assert_eq!(
            b.failures,
            vec![
                ("stopped: feature lost".to_string(), 2),
                ("converged outside the tolerance".to_string(), 1)
            ]
        );
        // Medians and worst values over the converged trials (0 and 3): per-axis max |.|.
        assert_eq!(b.median_position_error_mm, 10.0);
        assert_eq!(b.worst_position_error_mm, 18.0);
        assert_eq!(b.median_time_to_converge_s, 3.5);
    }

    #[test]
    fn summary_has_the_contract_keys_then_details_then_batch() {
        #[derive(Serialize)]
        struct Details {
            arms: usize,
        }
        let mut s = RunSummary {
            scenario: "x".into(),
            seed: 1,
            converged: true,
            steps: 3,
            sim_time_s: 0.12,
            final_feature_error_px: 0.5,
            final_position_error_mm: [0.0; 3],
            final_orientation_error_deg: [0.0; 3],
            joint_limit_margin_min_rad: 0.2,
            phases: Vec::new(),
            status: RunStatus::Ok,
            realtime_factor: None,
            details: Details { arms: 2 },
            batch: None,
        };
        let text = serde_json::to_string(&s).unwrap();
        // No wall-clock key unless it is set; then after `status`, in the line too.
        assert!(!text.contains("realtime_factor") && !s.to_string().contains("realtime"));
        s.realtime_factor = Some(12.5);
        let with = serde_json::to_string(&s).unwrap();
        assert!(with.find("\"status\":") < with.find("\"realtime_factor\":12.5"));
        assert!(
            s.to_string().ends_with("status=ok realtime_factor=12.5x"),
            "{s}"
        );
        s.realtime_factor = None;
        let at = |k: &str| text.find(&format!("\"{k}\":")).unwrap_or(usize::MAX);
        let order = [
            "scenario",
            "seed",
            "converged",
            "steps",
            "sim_time_s",
            "final_feature_error_px",
            "final_position_error_mm",
            "final_orientation_error_deg",
            "joint_limit_margin_min_rad",
            "phases",
            "status",
            "arms",
        ];
        for w in order.windows(2) {
            assert!(at(w[0]) < at(w[1]), "{} before {}: {text}", w[0], w[1]);
        }
        assert!(at("arms") < text.len() && !text.contains("trials"));
        s.batch = Some(BatchStats::of(&[row(0, true, true, RunStatus::Ok, 1.0)]));
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["trials"], 1);
        assert_eq!(v["success_rate"], 1.0);
        assert!(s.to_string().contains("success=1/1"));
        assert!(v.get("trials_per_minute").is_none() && !s.to_string().contains("trials/min"));
        for (workers, line) in [(1usize, "on 1 worker (4.0 s)"), (2, "on 2 workers (4.0 s)")] {
            let tp = super::super::trials::Throughput::of(2, workers, Duration::from_secs(4));
            s.batch.as_mut().unwrap().throughput = Some(tp);
            let v = serde_json::to_value(&s).unwrap();
            assert_eq!(v["trials_per_minute"], 30.0);
            assert_eq!(
                (v["workers"].as_u64(), v["wall_time_s"].as_f64()),
                (Some(workers as u64), Some(4.0))
            );
            let text = s.to_string();
            assert!(
                text.contains(&format!("| 30.0 trials/min {line}")),
                "{text}"
            );
        }
    }

    #[test]
    fn trial_rows_have_the_common_columns_then_the_tasks() {
        let r = row(2, false, false, RunStatus::NotRun, 1.5);
        assert_eq!(r.header().len(), r.values().len());
        assert_eq!(r.header().last().map(String::as_str), Some("task_column"));
        assert_eq!(r.values()[13], "not run");
        assert_eq!(r.values()[6], "1.5");
    }
}
