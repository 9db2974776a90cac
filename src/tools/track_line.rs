//! `vservo track-line`: track one straight edge through an image sequence with the moving-edge
//! tracker, initialised from two points on the edge in the first frame.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::Path;
use vservo_calib::ImagePoint;
use vservo_datasets::{FrameSource, ImageSequence};
use vservo_vision::{MeLineTracker, MeParams, Tracked};

/// Parse `--init U1,V1,U2,V2` (pixels).
pub fn parse_init(text: &str) -> Result<[f64; 4]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        bail!("--init `{text}`: expected U1,V1,U2,V2 (four numbers separated by commas)");
    }
    let mut out = [0.0; 4];
    for (o, s) in out.iter_mut().zip(&parts) {
        let v: f64 = s
            .parse()
            .map_err(|_| anyhow::anyhow!("--init `{text}`: `{s}` is not a number"))?;
        if !v.is_finite() {
            bail!("--init `{text}`: `{s}` is not finite");
        }
        *o = v;
    }
    Ok(out)
}

/// Read moving-edge parameters from a TOML file (missing keys keep their defaults).
pub fn load_params(path: &Path) -> Result<MeParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("params {}: cannot read", path.display()))?;
    let p: MeParams = toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "params {}: {}",
            path.display(),
            e.to_string().replace('\n', " ")
        )
    })?;
    p.validate()
        .with_context(|| format!("params {}", path.display()))?;
    Ok(p)
}

/// Counts of one `track-line` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackLineStats {
    /// Rows written (frames, including missing ones).
    pub frames: usize,
    /// Rows with status `lost` (including missing frames).
    pub lost: usize,
}

/// Track the edge through `pattern` and write `frame,a,b,c,rho,theta,sites,status`: one row per
/// frame number from the first to the last file (frames numbered as in the file names); `a u +
/// b v + c = 0` in pixels with `a² + b² = 1`, `a >= 0`; `rho = -c`, `theta = atan2(b, a)` in
/// (-π/2, π/2] radians (`u cos θ + v sin θ = ρ`); `sites` the sites that passed; `status` `ok`
/// or `lost` (a missing file in the numbering is a `lost` row with 0 sites; once lost the
/// tracker stays lost).
pub fn track_line(
    pattern: &str,
    init: [f64; 4],
    params: &MeParams,
    out: &Path,
    progress: bool,
) -> Result<TrackLineStats> {
    let mut seq = ImageSequence::from_pattern(pattern)?;
    let numbers = seq.frame_numbers().to_vec();
    let mut tracker = MeLineTracker::new(params.clone())?;
    let (mut w, bar) = crate::tools::sequence_csv::open(
        out,
        "frame,a,b,c,rho,theta,sites,status",
        numbers.len(),
        progress,
    )?;
    let mut stats = TrackLineStats { frames: 0, lost: 0 };
    let mut k = 0usize;
    let mut previous: Option<u64> = None;
    while let Some(frame) = seq.next_frame()? {
        let number = numbers.get(k).copied().unwrap_or(k as u64);
        if let Some(p) = previous {
            for missing in p + 1..number {
                writeln!(w, "{missing},,,,,,0,lost")?;
                stats.frames += 1;
                stats.lost += 1;
            }
        }
        let file = seq
            .path(k)
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        let m = if k == 0 {
            tracker
                .init_from_points(
                    &frame,
                    ImagePoint::new(init[0], init[1]),
                    ImagePoint::new(init[2], init[3]),
                )
                .with_context(|| format!("frame {number} ({file}): --init"))?
        } else {
            tracker
                .track(&frame)
                .with_context(|| format!("frame {number} ({file})"))?
        };
        match m {
            Tracked::Tracked(l) => {
                let (rho, theta) = l.line.to_polar();
                writeln!(
                    w,
                    "{number},{:.9},{:.9},{:.6},{:.6},{:.9},{},ok",
                    l.line.a, l.line.b, l.line.c, rho, theta, l.sites
                )?
            }
            Tracked::Lost { .. } => {
                stats.lost += 1;
                writeln!(w, "{number},,,,,,{},lost", tracker.sites().len())?
            }
        }
        stats.frames += 1;
        previous = Some(number);
        k += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    Ok(stats)
}
