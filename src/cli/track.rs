//! `vservo track`: a configured tracker over a recording's image topic or a live camera.

use super::common::{finish_live, LiveArgs, LiveCameraArgs};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct TrackArgs {
    /// The MCAP recording.
    #[arg(long, required_unless_present = "camera", conflicts_with = "camera")]
    pub mcap: Option<PathBuf>,
    /// Track live from this camera instead: aravis:<id | serial=S | address=A> or
    /// opencv:<index | path | gst:pipeline> (prints latency p50/p99 and drops at the end).
    #[arg(long)]
    pub camera: Option<String>,
    /// With --camera: stop after this many processed frames (default: until Ctrl-C or the end
    /// of the source).
    #[arg(long, requires = "camera")]
    pub frames: Option<u64>,
    /// With --camera: record frames, annotations and per-frame metrics to this MCAP file.
    #[arg(long, requires = "camera")]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub live: LiveCameraArgs,
    /// Image topic (default: the recording's only image topic).
    #[arg(long)]
    pub topic: Option<String>,
    /// Tracker file (TOML): `kind = "blobs"` with `seeds`, or `kind = "line"` with `init`.
    #[arg(long)]
    pub config: PathBuf,
    /// Output CSV (blobs: frame,stamp_ns,index,u,v,area,status; line:
    /// frame,stamp_ns,a,b,c,rho,theta,sites,status); required with --mcap.
    #[arg(long, required_unless_present = "camera")]
    pub out: Option<PathBuf>,
    /// Also write the frames and foxglove.ImageAnnotations of the tracked features here.
    #[arg(long)]
    pub annotate: Option<PathBuf>,
    #[command(flatten)]
    pub live_view: LiveArgs,
}

/// Run `vservo track`.
pub fn run(a: TrackArgs) -> Result<()> {
    if a.camera.is_some() {
        live(a)
    } else {
        recording(a)
    }
}

fn live(a: TrackArgs) -> Result<()> {
    let config = crate::tools::track_mcap::load_config(&a.config)?;
    if a.topic.is_some() || a.annotate.is_some() {
        anyhow::bail!("track --camera takes --record instead of --topic / --annotate");
    }
    let settings = a.live.settings()?;
    let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = std::sync::Arc::clone(&interrupt);
    let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
    let live = a.live_view.start()?;
    let outputs = crate::tools::track_live::TrackLiveOutputs {
        csv: a.out.clone(),
        record: a.record.clone(),
        live: live.clone(),
    };
    let report = crate::tools::track_live::track_live(
        a.camera.as_deref().unwrap_or_default(),
        &settings,
        &config,
        a.frames,
        &outputs,
        Some(interrupt),
    )
    .context("track --camera")?;
    finish_live(live)?;
    println!("{}", report.lines());
    crate::tools::track_live::report_result(&report)
}

fn recording(a: TrackArgs) -> Result<()> {
    let config = crate::tools::track_mcap::load_config(&a.config)?;
    let (Some(mcap), Some(out)) = (a.mcap.as_ref(), a.out.as_ref()) else {
        anyhow::bail!("track needs --mcap and --out (or --camera)");
    };
    let live = a.live_view.start()?;
    let stats = crate::tools::track_mcap::track_mcap_live(
        mcap,
        a.topic.as_deref(),
        &config,
        out,
        a.annotate.as_deref(),
        true,
        live.as_ref(),
    )
    .context("track")?;
    finish_live(live)?;
    println!(
        "{} frames, {} lost -> {}",
        stats.frames,
        stats.lost,
        out.display()
    );
    Ok(())
}
