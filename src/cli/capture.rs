//! `vservo capture`: frames from a live camera, ids and timestamps checked.

use super::common::LiveCameraArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct CaptureArgs {
    /// aravis:<id | serial=S | address=A> or opencv:<index | path | gst:pipeline>.
    #[arg(long)]
    pub camera: String,
    /// Frames to capture.
    #[arg(long)]
    pub frames: usize,
    /// Record the frames (and per-frame metrics) to this MCAP file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub live: LiveCameraArgs,
}

/// Run `vservo capture`.
pub fn run(a: CaptureArgs) -> Result<()> {
    let settings = a.live.settings()?;
    let r =
        crate::tools::capture::capture(&a.camera, &settings, a.frames, a.out.as_deref(), !a.json)
            .context("capture")?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!("{}", r.line());
        if let Some(p) = &r.out {
            println!("recording: {}", p.display());
        }
    }
    Ok(())
}
