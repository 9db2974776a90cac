//! `vservo info in.mcap`: the topics of a recording with schemas, message counts and log-time
//! ranges, plus its attachments, metadata records and chunk compressions.

use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;
use vservo_datasets::mcap::{McapFile, McapInfo, ReadMode};

/// Read the summary of `path` (indexed when possible).
pub fn info(path: &Path) -> Result<McapInfo> {
    let f = McapFile::open(path)?;
    Ok(f.info()?)
}

/// The human-readable listing.
pub fn format_info(path: &Path, i: &McapInfo) -> String {
    let mut s = String::new();
    let mode = match i.mode {
        ReadMode::Indexed => "indexed (summary)",
        ReadMode::Linear => "linear scan (no usable summary)",
    };
    let _ = writeln!(
        s,
        "{}: {} bytes, profile `{}`, read by {mode}",
        path.display(),
        i.file_bytes,
        i.profile
    );
    let mut comp: Vec<(String, usize)> = Vec::new();
    for c in &i.chunks {
        match comp.iter_mut().find(|(n, _)| n == c) {
            Some(e) => e.1 += 1,
            None => comp.push((c.clone(), 1)),
        }
    }
    let comp: Vec<String> = comp.iter().map(|(n, k)| format!("{k} {n}")).collect();
    let _ = writeln!(
        s,
        "chunks: {}",
        if comp.is_empty() {
            "none".to_string()
        } else {
            comp.join(", ")
        }
    );
    let width = i
        .topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let _ = writeln!(
        s,
        "{:width$}  {:>8}  {:>12}  {:>12}  schema",
        "topic", "messages", "first_s", "last_s"
    );
    for t in &i.topics {
        let _ = writeln!(
            s,
            "{:width$}  {:>8}  {:>12.6}  {:>12.6}  {} ({}, {})",
            t.topic,
            t.message_count,
            t.first_log_time_ns as f64 * 1e-9,
            t.last_log_time_ns as f64 * 1e-9,
            t.schema_name,
            t.schema_encoding,
            t.message_encoding
        );
    }
    for (name, media, bytes) in &i.attachments {
        let _ = writeln!(s, "attachment {name} ({media}, {bytes} bytes)");
    }
    for name in &i.metadata {
        let _ = writeln!(s, "metadata {name}");
    }
    s
}

/// The JSON form (`--json`).
pub fn info_json(i: &McapInfo) -> serde_json::Value {
    serde_json::json!({
        "file_bytes": i.file_bytes,
        "profile": i.profile,
        "indexed": i.mode == ReadMode::Indexed,
        "chunks": i.chunks,
        "topics": i.topics.iter().map(|t| serde_json::json!({
            "topic": t.topic,
            "schema": t.schema_name,
            "schema_encoding": t.schema_encoding,
            "message_encoding": t.message_encoding,
            "messages": t.message_count,
            "first_log_time_ns": t.first_log_time_ns,
            "last_log_time_ns": t.last_log_time_ns,
        })).collect::<Vec<_>>(),
        "attachments": i.attachments.iter().map(|(n, m, b)| serde_json::json!({"name": n, "media_type": m, "bytes": b})).collect::<Vec<_>>(),
        "metadata": i.metadata,
    })
}
