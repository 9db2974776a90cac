//! `vservo track-line`: moving-edge tracking of one line through an image sequence.

use crate::tools::track_line;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct TrackLineArgs {
    /// printf-like pattern of the images, e.g. 'dir/image.%04d.pgm'.
    #[arg(long)]
    pub images: String,
    /// Two points U1,V1,U2,V2 (pixels) on the edge in the first frame.
    #[arg(long, allow_hyphen_values = true)]
    pub init: String,
    /// Output CSV (frame,a,b,c,rho,theta,sites,status).
    #[arg(long)]
    pub out: PathBuf,
    /// Moving-edge parameters (TOML, fields of MeParams; missing keys keep their defaults).
    #[arg(long)]
    pub params: Option<PathBuf>,
}

/// Run `vservo track-line`.
pub fn run(a: TrackLineArgs) -> Result<()> {
    let init = track_line::parse_init(&a.init)?;
    let params = match &a.params {
        Some(p) => track_line::load_params(p)?,
        None => vservo_vision::MeParams::default(),
    };
    let stats =
        track_line::track_line(&a.images, init, &params, &a.out, true).context("track-line")?;
    println!(
        "{} frames, {} lost -> {}",
        stats.frames,
        stats.lost,
        a.out.display()
    );
    Ok(())
}
