//! `vservo run` and `vservo rsi-timing`: a scenario's loop against a real or fake robot controller.

use super::common::{finish_live, frame_compression, FramesArg, LiveArgs};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct RunArgs {
    /// Built-in scenario (`pre-align`, `plug-socket`) or a scenario file (JSON).
    pub scenario: String,
    /// sim, rsi://HOST:PORT (PORT and PORT+1 for the two arms), motoros://HOST[:PORT],
    /// fake-rsi or fake-motoros (in-process fake controllers on loopback).
    #[arg(long)]
    pub robot: String,
    /// Run folder; default: a new folder under runs/.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the start poses and of the image noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Safety limits (JSON, fields of SafetyConfig; missing keys keep their defaults).
    #[arg(long)]
    pub safety: Option<PathBuf>,
    /// Real-time loop: the robot keeps moving between frames (default: each frame's command
    /// is executed for one camera period, then the loop waits for rest).
    #[arg(long)]
    pub no_settle: bool,
    /// Record the run as MCAP to this file (default: run.mcap in the run folder).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not write run.mcap.
    #[arg(long)]
    pub no_record: bool,
    /// How recorded frames are stored: raw (bit-exact), png (lossless) or jpeg (lossy).
    #[arg(long, value_enum, default_value_t = FramesArg::Raw)]
    pub frames: FramesArg,
    #[command(flatten)]
    pub live: LiveArgs,
}

#[derive(Args)]
pub struct RsiTimingArgs {
    /// Telegrams to answer.
    #[arg(long, default_value_t = 10_000)]
    pub cycles: usize,
}

/// Run `vservo run`.
pub fn run(a: RunArgs) -> Result<()> {
    let live = a.live.start()?;
    crate::tasks::pre_align::drivers::cli_run(
        &a.scenario,
        &a.robot,
        a.out.as_deref(),
        a.seed,
        a.safety.as_deref(),
        !a.no_settle,
        // An empty path: run.mcap in the run folder (chosen by cli_run).
        (!a.no_record || live.is_some()).then(|| crate::runtime::recorder::RecordOptions {
            path: a.record.clone().unwrap_or_default(),
            frames: frame_compression(a.frames),
            live: live.clone(),
            live_only: a.no_record,
        }),
    )?;
    finish_live(live)
}

/// Run `vservo rsi-timing`.
pub fn rsi_timing(a: RsiTimingArgs) -> Result<()> {
    crate::tasks::pre_align::drivers::cli_rsi_timing(a.cycles)
}
