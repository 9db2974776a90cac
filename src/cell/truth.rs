//! The truth file of a virtual cell: one JSON line per served frame ([`super::TruthLine`]:
//! timestamp, GVSP frame id, render sequence number, joints, `world_from_cam`,
//! `cam_from_target` and the target's true features in pixels), flushed line by line so a
//! test can read it while the cell runs.

use std::io::Write;
use std::path::Path;
use std::sync::mpsc::Receiver;
use std::thread::JoinHandle;

use anyhow::{Context, Result};

use super::TruthLine;

/// Creates `path` and writes every line received until the senders are gone.
pub fn spawn_writer(path: &Path, rx: Receiver<TruthLine>) -> Result<JoinHandle<Result<()>>> {
    let name = format!("--truth-out {}", path.display());
    let file = std::fs::File::create(path).with_context(|| format!("{name}: cannot create"))?;
    std::thread::Builder::new()
        .name("cell-truth".into())
        .spawn(move || {
            let mut w = std::io::BufWriter::new(file);
            for line in rx {
                serde_json::to_writer(&mut w, &line).with_context(|| format!("{name}: write"))?;
                w.write_all(b"\n")
                    .with_context(|| format!("{name}: write"))?;
                w.flush().with_context(|| format!("{name}: write"))?;
            }
            Ok(())
        })
        .context("start the truth writer thread")
}

/// Reads a truth file back (tests, evaluation).
pub fn read_truth(path: &Path) -> Result<Vec<serde_json::Value>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("truth file {}: cannot read", path.display()))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("truth file {}: line {}", path.display(), i + 1))
        })
        .collect()
}
