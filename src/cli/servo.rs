//! `vservo servo`: visual servoing of a user's own cell, live (see [`crate::servo`]).

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;

use crate::servo::{run_servo, ServoOptions, Task};

#[derive(Args)]
pub struct ServoArgs {
    /// The task file (TOML: [robot], [camera], [target], [goal], [law], [safety]).
    #[arg(long)]
    pub task: PathBuf,
    /// Run folder (summary.json, steps.csv).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// Run `vservo servo`.
pub fn run(a: ServoArgs) -> Result<()> {
    if let Some(d) = a.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration-s {d}: must be a positive number of seconds");
        }
    }
    let task = Task::load(&a.task)?;
    let summary = run_servo(
        &task,
        &ServoOptions {
            out: a.out.clone(),
            duration_s: a.duration_s,
        },
    )?;
    println!("{summary}");
    if let Some(o) = &a.out {
        println!("run folder: {}", o.display());
    }
    Ok(())
}
