//! The run folder of a full-task run: summary, steps, plots.

#[allow(unused_imports)]
use super::*;
use crate::runtime::summary::{Phase, RunSummary};
use crate::tasks::pre_align::episode::PreAlignSummary;
use anyhow::{Context, Result};
use serde::Serialize;
use vservo_vision::FrameImage;

/// What a full-task run adds to the [`RunSummary`] keys (`final_feature_error_px` is the
/// largest scaled sub-task error at the end, 1 = its switching threshold; the position and
/// orientation errors are the plug's terminal point and orientation against the socket's,
/// base axes).
#[derive(Debug, Clone, Serialize)]
pub struct FullTaskDetails {
    /// The relative position error at the start of step 1, mm.
    pub initial_position_error_mm: [f64; 3],
    /// The relative orientation error at the start of step 1, deg.
    pub initial_orientation_error_deg: [f64; 3],
    /// Switch instants of the sub-tasks (name, s).
    pub switches: Vec<(String, f64)>,
    /// Step 1's own summary.
    pub step1: PreAlignSummary,
    /// In a batch: what the trials perturbed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robustness: Option<super::trials::RobustnessSpec>,
}

/// `summary.json` of a full-task run.
pub type FullTaskSummary = RunSummary<FullTaskDetails>;

/// The summary of a full-task run.
pub fn full_task_summary(
    scenario: &FullTaskScenario,
    seed: u64,
    out: &FullTaskOutcome,
) -> FullTaskSummary {
    let dt = scenario.step1.control.dt_s;
    let t1 = out.step1.summary.sim_time_s;
    let t_end = out.step2.last().map_or(t1, |r| r.t_s + dt);
    let mut phases = vec![Phase {
        name: "step1-pre-align".into(),
        start_s: 0.0,
        end_s: t1,
    }];
    let t2 = t1 + out.posture_steps as f64 * dt;
    if out.posture_steps > 0 {
        phases.push(Phase {
            name: "posture".into(),
            start_s: t1,
            end_s: t2,
        });
    }
    let mut starts: Vec<(String, f64)> = vec![("co-planar M".into(), t2)];
    starts.extend(out.switches.iter().cloned());
    for (k, (name, t)) in starts.iter().enumerate() {
        let end = starts.get(k + 1).map_or(t_end, |n| n.1);
        phases.push(Phase {
            name: format!("step2-{name}"),
            start_s: *t,
            end_s: end,
        });
    }
    let margin = out
        .step2
        .iter()
        .map(|r| r.limit_margin_rad)
        .fold(out.step1.summary.joint_limit_margin_min_rad, f64::min);
    RunSummary {
        scenario: scenario.name.clone(),
        seed,
        converged: out.converged,
        steps: out.step1.summary.steps + out.step2.len(),
        sim_time_s: t_end,
        final_feature_error_px: out.step2.last().map_or(f64::NAN, |r| {
            r.scaled_errors.iter().copied().fold(0.0, f64::max)
        }),
        final_position_error_mm: out.final_position_error_mm,
        final_orientation_error_deg: out.final_orientation_error_deg,
        joint_limit_margin_min_rad: margin,
        phases,
        status: out.status.clone(),
        realtime_factor: None,
        details: FullTaskDetails {
            initial_position_error_mm: out.initial_position_error_mm,
            initial_orientation_error_deg: out.initial_orientation_error_deg,
            switches: out.switches.clone(),
            step1: out.step1.summary.clone(),
            robustness: None,
        },
        batch: None,
    }
}

/// Write the run folder of a full task.
pub fn write_full_task_folder(
    dir: &std::path::Path,
    scenario: &FullTaskScenario,
    seed: u64,
    out: &FullTaskOutcome,
) -> Result<FullTaskSummary> {
    use crate::runtime::plots::{time_series, Series};
    use crate::runtime::run_folder;
    run_folder::create(dir)?;
    crate::tasks::pre_align::episode::write_run_folder(&dir.join("step1"), &out.step1)?;
    let _dt = scenario.step1.control.dt_s;
    let _t1 = out.step1.summary.sim_time_s;
    let summary = full_task_summary(scenario, seed, out);
    run_folder::write_json(&dir.join("summary.json"), &summary)?;
    // steps.csv of step 2.
    let mut w = csv::Writer::from_path(dir.join("steps.csv"))?;
    let mut header = vec!["t_s".to_string(), "active".into()];
    for n in ["coplanar_m", "colinear_f", "copoint_m", "copoint_f"] {
        header.push(format!("scaled_error_{n}"));
    }
    for (cam, obj) in [
        ("m", "plug"),
        ("m", "socket"),
        ("f", "plug"),
        ("f", "socket"),
    ] {
        for f in ["rho_px", "theta_rad", "k_px", "n_u_px", "n_v_px"] {
            header.push(format!("{obj}_{cam}_{f}"));
        }
    }
    header.extend(
        [
            "rel_x_mm",
            "rel_y_mm",
            "rel_z_mm",
            "rel_rx_deg",
            "rel_ry_deg",
            "rel_rz_deg",
        ]
        .map(String::from),
    );
    header.extend((1..=7).map(|j| format!("right_qdot{j}_rad_s")));
    w.write_record(&header)?;
    for r in &out.step2 {
        let mut row = vec![format!("{:.4}", r.t_s), r.active.join("+")];
        row.extend(r.scaled_errors.iter().map(|v| format!("{v:.5}")));
        row.extend(r.features.iter().flatten().map(|v| format!("{v:.5}")));
        row.extend(
            r.relative_position_mm
                .iter()
                .chain(&r.relative_orientation_deg)
                .map(|v| format!("{v:.4}")),
        );
        row.extend(r.qdot_rad_s.iter().map(|v| format!("{v:.6}")));
        w.write_record(&row)?;
    }
    w.flush()?;
    for (name, f) in [
        ("last_fixed.png", &out.last_frames.0),
        ("last_mobile.png", &out.last_frames.1),
    ] {
        if let FrameImage::Rgb(img) = &f.image {
            img.save(dir.join(name))
                .with_context(|| format!("{}: cannot write", dir.join(name).display()))?;
        }
    }
    // Figures like Fig. 10-12 of the paper.
    let series = |label: &str, f: &dyn Fn(&AlignRecord) -> f64| Series {
        label: label.into(),
        points: out.step2.iter().map(|r| (r.t_s, f(r))).collect(),
    };
    let mut figs: Vec<(&str, &str, &str, Vec<Series>, bool)> = Vec::new();
    for (k, (fname, title, unit)) in [
        ("rho.png", "Centerline rho (Fig. 10a)", "rho (px)"),
        ("theta.png", "Centerline theta (Fig. 10b)", "theta (rad)"),
        ("k.png", "Terminal point k (Fig. 10c)", "k (px)"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut v = Vec::new();
        for (i, lab) in ["plug M", "socket M", "plug F", "socket F"]
            .iter()
            .enumerate()
        {
            // Show |rho| and |k|: the two objects' lines are oriented oppositely.
            v.push(series(lab, &move |r: &AlignRecord| {
                if k == 1 {
                    r.features[i][k]
                } else {
                    r.features[i][k].abs()
                }
            }));
        }
        figs.push((fname, title, unit, v, false));
    }
    figs.push((
        "subtask_errors.png",
        "Sub-task errors, scaled by their switching thresholds (Fig. 11)",
        "scaled error",
        (0..4)
            .map(|i| {
                series(
                    ["co-planar M", "co-linear F", "co-point M", "co-point F"][i],
                    &move |r: &AlignRecord| r.scaled_errors[i],
                )
            })
            .collect(),
        true,
    ));
    figs.push((
        "relative_position.png",
        "Plug terminal - socket terminal (Fig. 12a)",
        "mm",
        (0..3)
            .map(|i| {
                series(["x", "y", "z"][i], &move |r: &AlignRecord| {
                    r.relative_position_mm[i]
                })
            })
            .collect(),
        false,
    ));
    figs.push((
        "relative_orientation.png",
        "Plug orientation error (Fig. 12b)",
        "deg",
        (0..3)
            .map(|i| {
                series(["rx", "ry", "rz"][i], &move |r: &AlignRecord| {
                    r.relative_orientation_deg[i]
                })
            })
            .collect(),
        false,
    ));
    for (name, title, y, s, log) in figs {
        if let Err(e) = time_series(&dir.join("plots").join(name), title, y, &s, log) {
            eprintln!("warning: plot {name} not written: {e:#}");
        }
    }
    Ok(summary)
}
