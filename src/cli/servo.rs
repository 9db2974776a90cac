//! `vservo servo` and `vservo teach`: visual servoing of a user's own cell, live (see
//! [`crate::servo`]).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::servo::teach::{teach, TeachOptions};
use crate::servo::{run_servo, ServoOptions, Task};

#[derive(Args)]
pub struct ServoArgs {
    /// The task file (TOML: [robot], [camera], [target], [goal], [law], [safety]).
    #[arg(long)]
    pub task: PathBuf,
    /// Run folder (summary.json, steps.csv, plots/, run.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Record to this MCAP file (default: run.mcap in the run folder).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not record.
    #[arg(long, conflicts_with = "record")]
    pub no_record: bool,
    #[command(flatten)]
    pub live: super::common::LiveArgs,
}

/// Run `vservo servo`.
pub fn run(a: ServoArgs) -> Result<()> {
    if let Some(d) = a.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration-s {d}: must be a positive number of seconds");
        }
    }
    if a.no_record && a.live.live.is_some() {
        bail!("--live streams what run.mcap records: it cannot be combined with --no-record");
    }
    let task = Task::load(&a.task)?;
    let live = a.live.start()?;
    let summary = run_servo(
        &task,
        &ServoOptions {
            out: a.out.clone(),
            duration_s: a.duration_s,
            record: a.record.clone(),
            no_record: a.no_record,
            live: live.clone(),
        },
    )?;
    super::common::finish_live(live)?;
    println!("{summary}");
    if let Some(o) = &a.out {
        println!("run folder: {}", o.display());
    }
    Ok(())
}

#[derive(Args)]
pub struct TeachArgs {
    /// The task file (its [goal] is not read: teaching makes one).
    #[arg(long)]
    pub task: PathBuf,
    /// The desired-features file to write (`[goal] desired = "…"` in the task file).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames to average.
    #[arg(long, default_value_t = 30)]
    pub frames: usize,
    /// Refuse when a corner spreads more than this over the frames (RMS), px.
    #[arg(long, default_value_t = 0.5)]
    pub max_spread_px: f64,
}

/// Run `vservo teach`.
pub fn run_teach(a: TeachArgs) -> Result<()> {
    let task = Task::load_for_teaching(&a.task)?;
    let d = teach(
        &task,
        &TeachOptions {
            frames: a.frames,
            max_spread_px: a.max_spread_px,
            ..TeachOptions::default()
        },
    )?;
    let text = serde_json::to_string_pretty(&d)?;
    std::fs::write(&a.out, text + "\n")
        .with_context(|| format!("--out {}: cannot write", a.out.display()))?;
    let worst = d.spread_px.iter().copied().fold(0.0, f64::max);
    println!(
        "taught {} over {} frames: point spread at most {worst:.3} px RMS, depth {:.4} m; joints {:?}; wrote {}",
        d.target,
        d.frames,
        d.depths_m.iter().sum::<f64>() / 4.0,
        d.joints_rad
            .iter()
            .map(|q| format!("{q:.4}"))
            .collect::<Vec<_>>(),
        a.out.display()
    );
    Ok(())
}
