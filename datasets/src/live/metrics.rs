//! Metrics of a live pipeline: capture counters, queue drops, per-frame latency and its
//! percentiles.

use super::queue::SlotStats;
use serde::{Deserialize, Serialize};

/// What a live source counted since it was opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CaptureCounters {
    /// Complete frames delivered.
    pub frames: u64,
    /// Buffers that came back incomplete (missing packets, timeout, size mismatch...) and were
    /// not delivered.
    pub incomplete: u64,
    /// Frames the camera numbered but that never arrived (gaps in the frame ids, incomplete
    /// buffers excluded).
    pub dropped: u64,
    /// Times the driver had no free buffer for a frame (the consumer was too slow to give
    /// buffers back), as the driver counts them.
    pub underruns: u64,
}

/// The `q`-quantile (0 ≤ q ≤ 1) of sorted values by the nearest-rank rule: the smallest value
/// with at least `q·n` values at or below it. `None` for no values.
pub fn percentile(sorted: &[u64], q: f64) -> Option<u64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Summary of the latencies of one run, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Frames measured.
    pub count: usize,
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest.
    pub max_ns: u64,
    /// Mean.
    pub mean_ns: f64,
}

impl LatencySummary {
    /// The summary of a set of latencies (any order).
    pub fn of(latencies_ns: &[u64]) -> Self {
        let mut v = latencies_ns.to_vec();
        v.sort_unstable();
        let count = v.len();
        Self {
            count,
            p50_ns: percentile(&v, 0.5).unwrap_or(0),
            p99_ns: percentile(&v, 0.99).unwrap_or(0),
            max_ns: v.last().copied().unwrap_or(0),
            mean_ns: if count == 0 {
                0.0
            } else {
                v.iter().map(|&x| x as f64).sum::<f64>() / count as f64
            },
        }
    }
}

/// Metrics of a pipeline run (or of the run so far).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PipelineMetrics {
    /// Source name (camera id).
    pub source: String,
    /// What the source counted.
    pub capture: CaptureCounters,
    /// Capture → processing slot (its `dropped` are frames the processing never saw because a
    /// newer one had arrived).
    pub queue: SlotStats,
    /// Processing → consumer slot.
    pub output: SlotStats,
    /// Frames processed.
    pub processed: u64,
    /// Latency from frame arrival (buffer complete on the host) to features, every processed
    /// frame.
    pub latency: LatencySummary,
    /// Why the run ended: `None` while running or after a normal end, the one-line failure
    /// otherwise.
    pub failure: Option<String>,
}

impl PipelineMetrics {
    /// Every frame that was captured or announced by the camera but not processed.
    pub fn total_dropped(&self) -> u64 {
        self.queue.dropped + self.capture.dropped + self.capture.incomplete
    }
}

/// One processed frame's line of the metrics topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMetrics {
    /// The camera's frame id (unwrapped, increasing).
    pub frame_id: u64,
    /// The frame's capture stamp (camera clock), ns.
    pub stamp_ns: u64,
    /// Host time (realtime clock) at which the frame was complete, ns.
    pub arrival_ns: u64,
    /// Arrival → features, ns.
    pub latency_ns: u64,
    /// Processed frames so far, this one included.
    pub processed: u64,
    /// Frames dropped by the newest-wins queue so far.
    pub queue_dropped: u64,
    /// Capture counters so far.
    pub capture: CaptureCounters,
}

/// JSON schema of [`FrameMetrics`] (for the MCAP metrics topic).
pub fn frame_metrics_schema() -> serde_json::Value {
    let int = serde_json::json!({"type": "integer"});
    serde_json::json!({
        "title": "vservo.LiveMetrics",
        "type": "object",
        "properties": {
            "frame_id": int, "stamp_ns": int, "arrival_ns": int, "latency_ns": int,
            "processed": int, "queue_dropped": int,
            "capture": {"type": "object", "properties": {
                "frames": int, "incomplete": int, "dropped": int, "underruns": int
            }}
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn percentiles_match_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in 1..60usize {
            let v: Vec<u64> = (0..n).map(|_| rng.gen_range(0..1000)).collect();
            let mut s = v.clone();
            s.sort_unstable();
            for q in [0.0, 0.01, 0.5, 0.9, 0.99, 1.0] {
                let p = percentile(&s, q).unwrap();
                // Brute force: the smallest value x of the set with #{v <= x} >= q n.
                let want = s
                    .iter()
                    .copied()
                    .find(|&x| (v.iter().filter(|&&y| y <= x).count() as f64) >= q * n as f64)
                    .unwrap();
                assert_eq!(p, want, "n {n} q {q}");
            }
        }
        assert_eq!(percentile(&[], 0.5), None);
        let s = LatencySummary::of(&[5, 1, 3]);
        assert_eq!((s.count, s.p50_ns, s.p99_ns, s.max_ns), (3, 3, 5, 5));
        assert!((s.mean_ns - 3.0).abs() < 1e-12);
    }
}
