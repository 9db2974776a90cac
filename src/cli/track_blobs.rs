//! `vservo track-blobs`: grey blobs through an image sequence from seeds in the first frame.

use crate::tools::track_blobs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use vservo_vision::{BlobKind, BlobParams, Polarity};

#[derive(Args)]
pub struct TrackBlobsArgs {
    /// printf-like pattern of the images, e.g. 'dir/image.%04d.pgm'.
    #[arg(long)]
    pub images: String,
    /// Seed pixel U,V of a blob in the first frame (repeat for several blobs).
    #[arg(long = "seed", required = true)]
    pub seeds: Vec<String>,
    /// Output CSV (frame,index,u,v,area,status).
    #[arg(long)]
    pub out: PathBuf,
    /// Grey threshold (0-255).
    #[arg(long, default_value_t = 150)]
    pub threshold: u8,
    /// Blobs are darker than the background.
    #[arg(long)]
    pub dark: bool,
    /// Smallest blob area, pixels.
    #[arg(long)]
    pub min_area: Option<f64>,
    /// Largest blob area, pixels.
    #[arg(long)]
    pub max_area: Option<f64>,
}

/// Run `vservo track-blobs`.
pub fn run(a: TrackBlobsArgs) -> Result<()> {
    let seeds = a
        .seeds
        .iter()
        .map(|s| track_blobs::parse_seed(s))
        .collect::<Result<Vec<_>>>()?;
    let mut params = BlobParams::white_dots();
    params.kind = BlobKind::Gray {
        threshold: a.threshold,
        polarity: if a.dark {
            Polarity::Dark
        } else {
            Polarity::Bright
        },
    };
    if let Some(v) = a.min_area {
        params.min_area_px = v;
    }
    if let Some(v) = a.max_area {
        params.max_area_px = v;
    }
    let stats = track_blobs::track_blobs(&a.images, &seeds, &params, &a.out, true)
        .context("track-blobs")?;
    println!(
        "{} frames, {} blobs, {} lost (frame, blob) pairs -> {}",
        stats.frames,
        seeds.len(),
        stats.lost,
        a.out.display()
    );
    Ok(())
}
