//! The run folder of `demo peg-in-hole`: summary, trials.csv, steps.csv, plots.

#[allow(unused_imports)]
use super::*;
use crate::runtime::plots::{self, Series};
use crate::runtime::run_folder;
use crate::runtime::summary::Phase;
use crate::runtime::summary::{BatchStats, RunStatus, RunSummary, TrialRow};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::Vector3;
use serde::Serialize;
use std::path::Path;
use vservo_control::uncalibrated::AlignmentPhase;

/// Summary of one method over the trials.
#[derive(Debug, Clone, Serialize)]
pub struct MethodSummary {
    /// Trials the method ran on.
    pub trials: usize,
    /// Mean |tip error along the viewing ray| at `O_m`, mm.
    pub mean_abs_along_ray_mm: f64,
    /// Worst |tip error across the viewing ray| at `O_m` of the converged trials, mm.
    pub worst_abs_across_ray_mm: f64,
    /// Trials ending phase 2 with < 1 px.
    pub converged: usize,
    /// Trials where the rod entered the probe.
    pub inserted: usize,
    /// Fraction inserted.
    pub success_rate: f64,
    /// Worst final longitudinal error of the converged trials, px.
    pub worst_final_feature_error_px: f64,
    /// Smallest clearance left, mm (NaN when none inserted).
    pub min_clearance_mm: f64,
    /// Mean clearance left over trials that reached phase 3, mm.
    pub mean_clearance_mm: f64,
    /// Worst tip error norm at `O_m`, mm.
    pub worst_om_position_error_mm: f64,
    /// Mean phase-2 time, s.
    pub mean_servo_time_s: f64,
}

pub(super) fn method_summary<'a>(
    outs: impl Iterator<Item = &'a MethodOutcome> + Clone,
) -> MethodSummary {
    let n = outs.clone().count().max(1);
    let conv: Vec<&MethodOutcome> = outs.clone().filter(|o| o.converged).collect();
    let ins = outs
        .clone()
        .filter(|o| o.insertion.is_some_and(|c| c.inserted))
        .count();
    let clear: Vec<f64> = outs
        .clone()
        .filter_map(|o| o.insertion.map(|c| c.clearance_mm))
        .collect();
    MethodSummary {
        trials: outs.clone().count(),
        mean_abs_along_ray_mm: outs
            .clone()
            .map(|o| o.om_error_along_ray_mm.abs())
            .sum::<f64>()
            / n as f64,
        worst_abs_across_ray_mm: conv
            .iter()
            .map(|o| o.om_error_across_ray_mm.abs())
            .fold(0.0, f64::max),
        converged: conv.len(),
        inserted: ins,
        success_rate: ins as f64 / n as f64,
        worst_final_feature_error_px: conv
            .iter()
            .map(|o| o.final_feature_error_px)
            .fold(0.0, f64::max),
        min_clearance_mm: clear.iter().copied().fold(f64::NAN, f64::min),
        mean_clearance_mm: if clear.is_empty() {
            f64::NAN
        } else {
            clear.iter().sum::<f64>() / clear.len() as f64
        },
        worst_om_position_error_mm: outs
            .clone()
            .map(|o| Vector3::from(o.om_position_error_mm).norm())
            .fold(0.0, f64::max),
        mean_servo_time_s: outs.map(|o| o.servo_time_s).sum::<f64>() / n as f64,
    }
}

/// What `demo peg-in-hole` adds to the [`RunSummary`] keys (which describe the first trial's
/// adaptive method: steps are its phase-2 frames, the errors the rod's at insertion in the
/// probe frame).
#[derive(Debug, Clone, Serialize)]
pub struct PegInHoleDetails {
    /// The rod entered the probe (first trial).
    pub inserted: bool,
    /// Clearance left at insertion, mm (first trial; null when phase 3 did not run).
    pub insertion_clearance_mm: Option<f64>,
    /// The adaptive method over all trials.
    pub adaptive: MethodSummary,
    /// Classical IBVS with the same coarse calibration over all trials.
    pub ibvs: MethodSummary,
    /// The first trial's details.
    pub first_trial: TrialOutcome,
}

/// `summary.json` of `demo peg-in-hole`.
pub type PegInHoleSummary = RunSummary<PegInHoleDetails>;

/// Runs `trials` seeded trials and writes the run folder.
pub fn demo_peg_in_hole(
    scenario: &PegInHoleScenario,
    out: &Path,
    seed: u64,
    trials: usize,
) -> Result<PegInHoleSummary> {
    demo_peg_in_hole_recorded(scenario, out, seed, trials, None)
}

/// The one-line account of a trial (printed as the trials finish).
fn trial_line(o: &TrialOutcome) -> String {
    let line = |m: &MethodOutcome| {
        format!(
            "{} {:.1}s {:.3}px ray {:+.2}mm across {:+.2}mm clearance {}",
            m.status,
            m.servo_time_s,
            m.final_feature_error_px,
            m.om_error_along_ray_mm,
            m.om_error_across_ray_mm,
            m.insertion
                .map_or("-".into(), |c| format!("{:.3}mm", c.clearance_mm)),
        )
    };
    format!(
        "trial {}: plate {:+.1} mm | adaptive {} | ibvs {}",
        o.seed,
        o.plate_tip_error_mm,
        line(&o.adaptive),
        line(&o.ibvs)
    )
}

/// [`demo_peg_in_hole`], recording the first trial's adaptive phase 2 as MCAP when `record` is
/// given ([`super::record::PegRecorder`]). Trials run on `scenario.threads` workers of the
/// runtime's trials runner (the result does not depend on their number).
pub fn demo_peg_in_hole_recorded(
    scenario: &PegInHoleScenario,
    out: &Path,
    seed: u64,
    trials: usize,
    record: Option<&crate::runtime::recorder::RecordOptions>,
) -> Result<PegInHoleSummary> {
    if trials == 0 {
        bail!("--trials must be at least 1");
    }
    let world = PegInHoleWorld::new(scenario.clone())?;
    let targets = sample_targets(&world)?;
    run_folder::create(out)?;
    let bar = indicatif::ProgressBar::new((trials * 2 * scenario.max_servo_steps) as u64)
        .with_prefix("peg-in-hole");
    let recorder = std::sync::Mutex::new(
        record
            .map(|r| super::record::PegRecorder::create(r, scenario, seed, &world.camera))
            .transpose()?,
    );
    let (results, throughput) =
        crate::runtime::trials::run_seeded_timed(seed, trials, scenario.threads, |i, s| {
            let mut rec = match i {
                0 => recorder.lock().ok().and_then(|mut g| g.take()),
                _ => None,
            };
            let r = run_trial_recorded(
                &world,
                &targets,
                s,
                i < scenario.ibvs_trials,
                Some(&bar),
                rec.as_mut(),
            );
            if let (Some(rec), Ok(mut g)) = (rec, recorder.lock()) {
                *g = Some(rec);
            }
            if let Ok(o) = &r {
                let text = trial_line(o);
                if bar.is_hidden() {
                    eprintln!("{text}");
                } else {
                    bar.println(text);
                }
            }
            r.with_context(|| format!("trial {s}"))
        });
    if let Some(r) = recorder
        .into_inner()
        .map_err(|_| anyhow!("a trial thread panicked"))?
    {
        r.finish()?;
    }
    let outcomes = results.into_iter().collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    let rows: Vec<TrialRow> = outcomes
        .iter()
        .enumerate()
        .map(|(k, o)| trial_row(k, o))
        .collect();
    crate::runtime::trials::write_trials_csv(&out.join("trials.csv"), &rows)?;
    let first = outcomes[0].clone();
    write_steps_csv(&out.join("steps.csv"), &first.adaptive.records)?;
    write_steps_csv(&out.join("steps_ibvs.csv"), &first.ibvs.records)?;
    write_plots(&out.join("plots"), &first)?;
    let a = &first.adaptive;
    let mut phases = vec![Phase {
        name: "ptp_to_camera".into(),
        start_s: 0.0,
        end_s: first.ptp_time_s,
    }];
    let mut start = first.ptp_time_s;
    let mut name = AlignmentPhase::Attitude.name().to_string();
    for (n, t) in &a.switches {
        phases.push(Phase {
            name: name.clone(),
            start_s: start,
            end_s: first.ptp_time_s + t,
        });
        start = first.ptp_time_s + t;
        name = n.clone();
    }
    if name != AlignmentPhase::Aligned.name() {
        phases.push(Phase {
            name,
            start_s: start,
            end_s: first.ptp_time_s + a.servo_time_s,
        });
    }
    if a.insertion.is_some() {
        phases.push(Phase {
            name: "ptp_to_probe_and_insert".into(),
            start_s: first.ptp_time_s + a.servo_time_s,
            end_s: first.ptp_time_s + a.servo_time_s + 2.0,
        });
    }
    let adaptive = method_summary(outcomes.iter().map(|o| &o.adaptive));
    let ibvs = method_summary(
        outcomes
            .iter()
            .map(|o| &o.ibvs)
            .filter(|m| m.status != RunStatus::NotRun),
    );
    let summary = RunSummary {
        scenario: scenario.name.clone(),
        seed,
        converged: a.converged,
        steps: a.steps,
        sim_time_s: first.ptp_time_s + a.servo_time_s,
        final_feature_error_px: a.final_feature_error_px,
        final_position_error_mm: a.final_position_error_mm,
        final_orientation_error_deg: a.final_orientation_error_deg,
        joint_limit_margin_min_rad: a.joint_limit_margin_min_rad,
        phases,
        status: a.status.clone(),
        realtime_factor: None,
        details: PegInHoleDetails {
            inserted: a.insertion.is_some_and(|c| c.inserted),
            insertion_clearance_mm: a.insertion.map(|c| c.clearance_mm),
            adaptive,
            ibvs,
            first_trial: first.clone(),
        },
        batch: Some(BatchStats {
            throughput: Some(throughput),
            ..BatchStats::of(&rows)
        }),
    };
    run_folder::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// A row of `trials.csv`: the common columns from the adaptive method (success: the rod
/// entered the probe), then the drawn errors and both methods' results.
fn trial_row(k: usize, o: &TrialOutcome) -> TrialRow {
    let a = &o.adaptive;
    let mut row = TrialRow {
        trial: k,
        seed: o.seed,
        converged: a.converged,
        success: a.insertion.is_some_and(|c| c.inserted),
        sim_time_s: o.ptp_time_s + a.servo_time_s,
        final_feature_error_px: a.final_feature_error_px,
        final_position_error_mm: a.final_position_error_mm,
        final_orientation_error_deg: a.final_orientation_error_deg,
        joint_limit_margin_min_rad: a.joint_limit_margin_min_rad,
        status: a.status.clone(),
        extra: vec![
            (
                "plate_tip_error_mm".into(),
                format!("{:.3}", o.plate_tip_error_mm),
            ),
            (
                "camera_position_error_mm".into(),
                format!("{:.3}", o.camera_position_error_mm),
            ),
            (
                "camera_rotation_error_deg".into(),
                format!("{:.3}", o.camera_rotation_error_deg),
            ),
            (
                "tool_offset_x_mm".into(),
                format!("{:.3}", o.tool_offset_mm[0]),
            ),
            (
                "tool_offset_y_mm".into(),
                format!("{:.3}", o.tool_offset_mm[1]),
            ),
            (
                "tool_offset_z_mm".into(),
                format!("{:.3}", o.tool_offset_mm[2]),
            ),
        ],
    };
    for (name, m) in [("adaptive", &o.adaptive), ("ibvs", &o.ibvs)] {
        let c = m.insertion;
        let f = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.4}"));
        let cols = [
            ("converged", m.converged.to_string()),
            ("status", m.status.to_string()),
            ("servo_time_s", format!("{:.3}", m.servo_time_s)),
            (
                "final_feature_error_px",
                format!("{:.4}", m.final_feature_error_px),
            ),
            ("om_error_x_mm", format!("{:.4}", m.om_position_error_mm[0])),
            ("om_error_y_mm", format!("{:.4}", m.om_position_error_mm[1])),
            ("om_error_z_mm", format!("{:.4}", m.om_position_error_mm[2])),
            (
                "om_error_along_ray_mm",
                format!("{:.4}", m.om_error_along_ray_mm),
            ),
            (
                "om_error_across_ray_mm",
                format!("{:.4}", m.om_error_across_ray_mm),
            ),
            ("lateral_entry_mm", f(c.map(|c| c.lateral_entry_mm))),
            ("lateral_bottom_mm", f(c.map(|c| c.lateral_bottom_mm))),
            ("tilt_deg", f(c.map(|c| c.tilt_deg))),
            ("clearance_mm", f(c.map(|c| c.clearance_mm))),
            ("inserted", c.is_some_and(|c| c.inserted).to_string()),
        ];
        row.extra
            .extend(cols.into_iter().map(|(k, v)| (format!("{name}_{k}"), v)));
    }
    row
}

pub(super) fn write_steps_csv(path: &Path, records: &[StepRecord]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    let mut header: Vec<String> = [
        "t_s",
        "phase",
        "vanishing_error_px",
        "translation_error_px",
        "longitudinal_error_px",
        "lyapunov",
        "param_err_vp",
        "param_err_p1",
        "param_err_p2",
        "tip_err_x_mm",
        "tip_err_y_mm",
        "tip_err_z_mm",
        "width_error_px",
        "tip_along_ray_mm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    header.extend((0..6).map(|i| format!("twist_{i}")));
    header.extend((1..=6).map(|i| format!("q_a{i}_rad")));
    w.write_record(&header)?;
    for r in records {
        let mut row = vec![format!("{:.3}", r.t_s), r.phase.clone()];
        row.extend(
            [
                r.vanishing_error_px,
                r.translation_error_px,
                r.longitudinal_error_px,
                r.lyapunov,
            ]
            .iter()
            .chain(r.parameter_error.iter())
            .chain(r.tip_error_mm.iter())
            .chain([r.width_error_px, r.tip_along_ray_mm].iter())
            .chain(r.twist.iter())
            .chain(r.q_rad.iter())
            .map(|v| format!("{v:.6e}")),
        );
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

pub(super) fn with_switches(
    mut series: Vec<Series>,
    o: &MethodOutcome,
    lo: f64,
    hi: f64,
) -> Vec<Series> {
    for (name, t) in &o.switches {
        series.push(Series {
            label: format!("switch: {name}"),
            points: vec![(*t, lo), (*t, hi)],
        });
    }
    series
}

pub(super) fn write_plots(dir: &Path, o: &TrialOutcome) -> Result<()> {
    let a = &o.adaptive;
    let col = |f: &dyn Fn(&StepRecord) -> f64, recs: &[StepRecord]| -> Vec<(f64, f64)> {
        recs.iter().map(|r| (r.t_s, f(r))).collect()
    };
    let range = |pts: &[(f64, f64)]| {
        let v: Vec<f64> = pts
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        (
            v.iter().copied().fold(f64::INFINITY, f64::min).max(1e-3),
            v.iter().copied().fold(0.0, f64::max).max(1.0),
        )
    };
    type Figure<'a> = (&'a str, &'a str, &'a dyn Fn(&StepRecord) -> f64);
    let figs: [Figure; 3] = [
        (
            "vanishing_point_error.png",
            "Image error of the vanishing point |Δy_v| (Fig. 8)",
            &|r| r.vanishing_error_px,
        ),
        (
            "translation_error.png",
            "Translation (collinearity) error max |Δy_di| (Fig. 9)",
            &|r| r.translation_error_px,
        ),
        (
            "longitudinal_error.png",
            "Longitudinal error max |Δy_pi| (Fig. 10)",
            &|r| r.longitudinal_error_px,
        ),
    ];
    for (file, title, f) in figs {
        let pa = col(f, &a.records);
        let pi = col(f, &o.ibvs.records);
        let (lo, hi) = range(&pa);
        let series = with_switches(
            vec![
                Series {
                    label: "adaptive (uncalibrated)".into(),
                    points: pa,
                },
                Series {
                    label: "IBVS, coarse calibration".into(),
                    points: pi,
                },
            ],
            a,
            lo,
            hi,
        );
        plots::time_series(&dir.join(file), title, "px", &series, true)?;
    }
    let pv = col(&|r| r.lyapunov, &a.records);
    let (lo, hi) = range(&pv);
    plots::time_series(
        &dir.join("lyapunov.png"),
        "Lyapunov function V(t) of Eq. 16 (true M)",
        "V",
        &with_switches(
            vec![Series {
                label: "V".into(),
                points: pv,
            }],
            a,
            lo,
            hi,
        ),
        true,
    )?;
    let names = ["vanishing point", "point 1", "point 2"];
    let series: Vec<Series> = (0..3)
        .map(|i| Series {
            label: names[i].into(),
            points: col(&|r| r.parameter_error[i], &a.records),
        })
        .collect();
    plots::time_series(
        &dir.join("parameters.png"),
        "Estimated parameters: |θ̂ − θ| / |θ| per feature",
        "relative error",
        &series,
        false,
    )?;
    let series: Vec<Series> = (0..3)
        .map(|i| Series {
            label: ["x", "y", "z"][i].into(),
            points: col(&|r| r.tip_error_mm[i], &a.records),
        })
        .collect();
    plots::time_series(
        &dir.join("tip_error.png"),
        "Rod tip error against O_m (world), adaptive",
        "mm",
        &series,
        false,
    )?;
    Ok(())
}
