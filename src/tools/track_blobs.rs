//! `vservo track-blobs`: track grey-level blobs through an image sequence from seed pixels.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::Path;
use vservo_calib::ImagePoint;
use vservo_datasets::{FrameSource, ImageSequence};
use vservo_vision::{BlobParams, BlobTracker, Tracked};

/// Parse a seed `U,V` (pixels).
pub fn parse_seed(text: &str) -> Result<ImagePoint> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        bail!("seed `{text}`: expected U,V (two numbers separated by a comma)");
    }
    let num = |s: &str| -> Result<f64> {
        let v: f64 = s
            .parse()
            .map_err(|_| anyhow::anyhow!("seed `{text}`: `{s}` is not a number"))?;
        if !v.is_finite() {
            bail!("seed `{text}`: `{s}` is not finite");
        }
        Ok(v)
    };
    Ok(ImagePoint::new(num(parts[0])?, num(parts[1])?))
}

/// Counts of one `track-blobs` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackStats {
    /// Frames processed.
    pub frames: usize,
    /// (frame, blob) pairs reported lost.
    pub lost: usize,
}

/// Track the blobs seeded in the first frame of `pattern` through every frame and write the CSV
/// `frame,index,u,v,area,status` (frames numbered as in the file names).
pub fn track_blobs(
    pattern: &str,
    seeds: &[ImagePoint],
    params: &BlobParams,
    out: &Path,
    progress: bool,
) -> Result<TrackStats> {
    if seeds.is_empty() {
        bail!("no --seed given: at least one U,V seed in the first frame is needed");
    }
    let mut seq = ImageSequence::from_pattern(pattern)?;
    let numbers = seq.frame_numbers().to_vec();
    let mut tracker = BlobTracker::new(params.clone())?;
    let (mut w, bar) = crate::tools::sequence_csv::open(
        out,
        "frame,index,u,v,area,status",
        numbers.len(),
        progress,
    )?;
    let mut stats = TrackStats { frames: 0, lost: 0 };
    let mut k = 0usize;
    while let Some(frame) = seq.next_frame()? {
        let number = numbers.get(k).copied().unwrap_or(k as u64);
        let file = seq
            .path(k)
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        let found = if k == 0 {
            tracker
                .init_from_seeds(&frame, seeds)
                .with_context(|| format!("frame {number} ({file})"))?
        } else {
            tracker
                .track(&frame)
                .with_context(|| format!("frame {number} ({file})"))?
        };
        for (i, m) in found.iter().enumerate() {
            match m {
                Tracked::Tracked(b) => writeln!(
                    w,
                    "{number},{i},{:.4},{:.4},{:.1},ok",
                    b.centroid.u_px, b.centroid.v_px, b.area_px
                )?,
                Tracked::Lost { .. } => {
                    stats.lost += 1;
                    writeln!(w, "{number},{i},,,,lost")?
                }
            }
        }
        stats.frames += 1;
        k += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    Ok(stats)
}
