//! The shared plumbing of the per-frame CSV commands (`track-blobs`, `track-line`): the output
//! file with its header line and a progress bar over the frames.

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Create `out`, write `header`, and make a progress bar over `frames` frames (hidden unless
/// `progress`).
pub fn open(
    out: &Path,
    header: &str,
    frames: usize,
    progress: bool,
) -> Result<(BufWriter<File>, ProgressBar)> {
    let file =
        File::create(out).with_context(|| format!("output {}: cannot create", out.display()))?;
    let mut w = BufWriter::new(file);
    writeln!(w, "{header}")?;
    let bar = if progress {
        ProgressBar::new(frames as u64).with_style(
            ProgressStyle::with_template("[{bar:30}] {pos}/{len} frames")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
    } else {
        ProgressBar::hidden()
    };
    Ok((w, bar))
}
