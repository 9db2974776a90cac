//! The seeded trials runner (`--trials N --seed S`): trial `k` runs with seed `S + k` on a pool
//! of worker threads; results come back in trial order, so they do not depend on the number of
//! threads (every trial depends only on its seed). `trials.csv` is written here, once for every
//! task.

use super::summary::TrialRow;
use anyhow::{Context, Result};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The environment variable that sets the number of worker threads (default: the number of
/// cores).
pub const THREADS_ENV: &str = "VSERVO_THREADS";

/// Worker threads for `trials` trials: `VSERVO_THREADS` when set (at least 1), else the number
/// of cores; never more than the trials.
pub fn default_threads(trials: usize) -> Result<usize> {
    let n = match std::env::var(THREADS_ENV) {
        Ok(v) => v
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n >= 1)
            .with_context(|| format!("{THREADS_ENV}={v}: expected a whole number >= 1"))?,
        Err(_) => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    Ok(n.min(trials.max(1)))
}

/// The seed of trial `k` of a batch that starts at `seed`.
pub fn trial_seed(seed: u64, k: usize) -> u64 {
    seed.wrapping_add(k as u64)
}

/// The worker threads [`run_seeded`] starts for `trials` trials on `threads`: at least 1, at
/// most one per trial.
pub fn workers(threads: usize, trials: usize) -> usize {
    threads.clamp(1, trials.max(1))
}

/// How fast a batch ran, measured on the wall clock around the trials runner. With
/// `realtime_factor` the only numbers of a `summary.json` that differ from run to run (the
/// trials themselves depend only on their seeds).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Throughput {
    /// Worker threads the trials ran on.
    pub workers: usize,
    /// Wall time of the whole batch, s.
    pub wall_time_s: f64,
    /// Trials over the wall time, per minute.
    pub trials_per_minute: f64,
}

impl Throughput {
    /// `trials` trials on `workers` workers in `wall`.
    pub fn of(trials: usize, workers: usize, wall: std::time::Duration) -> Self {
        let wall_time_s = wall.as_secs_f64();
        Self {
            workers,
            wall_time_s,
            trials_per_minute: trials as f64 * 60.0 / wall_time_s.max(1e-9),
        }
    }
}

/// [`run_seeded`], timed: the results and the batch's [`Throughput`].
pub fn run_seeded_timed<T: Send>(
    seed: u64,
    trials: usize,
    threads: usize,
    trial: impl Fn(usize, u64) -> T + Sync,
) -> (Vec<T>, Throughput) {
    let t0 = std::time::Instant::now();
    let out = run_seeded(seed, trials, threads, trial);
    let tp = Throughput::of(trials, workers(threads, trials), t0.elapsed());
    (out, tp)
}

/// Run `trial(k, seed + k)` for `k` in `0..trials` on `threads` workers; the results in trial
/// order. `trial` must depend only on its arguments for the batch to be reproducible.
pub fn run_seeded<T: Send>(
    seed: u64,
    trials: usize,
    threads: usize,
    trial: impl Fn(usize, u64) -> T + Sync,
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<T>>> = Mutex::new((0..trials).map(|_| None).collect());
    let workers = workers(threads, trials);
    // The cores are shared among the workers: each worker's renders get their share instead of
    // every render spawning a thread per core (with 2 workers on 2 cores that doubled the
    // threads and spent half the CPU time in the kernel). The images do not depend on it.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let render_threads = (cores / workers).max(1);
    std::thread::scope(|sc| {
        for _ in 0..workers {
            sc.spawn(|| loop {
                vservo_datasets::set_render_threads_of_this_thread(Some(render_threads));
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= trials {
                    break;
                }
                let out = trial(k, trial_seed(seed, k));
                if let Ok(mut s) = slots.lock() {
                    s[k] = Some(out);
                }
            });
        }
    });
    // A worker that panicked poisons nothing we need: its panic is re-raised by the scope.
    slots
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .flatten()
        .collect()
}

/// One part of a batch (`--shard I/N`): shard `index` of `count` takes the contiguous block of
/// trials `index * T / count .. (index + 1) * T / count` (rounded down) of a batch of `T`, with
/// their batch-wide indices and seeds, so the `trials.csv` rows of shards `0/N` .. `N-1/N` put
/// one after the other are the rows of the whole batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which part, `0..count`.
    pub index: usize,
    /// Number of parts, at least 1.
    pub count: usize,
}

impl Shard {
    /// The whole batch (`0/1`).
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parse `I/N` (`0 <= I < N`).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || anyhow::anyhow!("--shard `{text}`: expected I/N with 0 <= I < N, e.g. 0/2");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The trials of this shard in a batch of `trials`.
    pub fn range(&self, trials: usize) -> std::ops::Range<usize> {
        let at = |i: usize| (i as u128 * trials as u128 / self.count.max(1) as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Write `trials.csv`: a header line (the common columns, then the task's), one row per trial.
pub fn write_trials_csv(path: &Path, rows: &[TrialRow]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("{}: cannot write", path.display()))?;
    if let Some(first) = rows.first() {
        w.write_record(first.header())?;
    }
    for r in rows {
        w.write_record(r.values())?;
    }
    w.flush()
        .with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_trial_order_for_any_thread_count() {
        let f = |k: usize, s: u64| {
            // Uneven work, so that the workers finish out of order.
            let spin = (s % 3) * 20_000;
            let mut x = s;
            for _ in 0..spin {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
            (k, s, x)
        };
        let one = run_seeded(100, 9, 1, f);
        let four = run_seeded(100, 9, 4, f);
        assert_eq!(one, four);
        assert_eq!(
            one.iter().map(|r| r.0).collect::<Vec<_>>(),
            (0..9).collect::<Vec<_>>()
        );
        assert_eq!(one[3].1, 103);
        assert!(run_seeded(1, 0, 2, f).is_empty());
        let (timed, tp) = run_seeded_timed(100, 9, 4, f);
        assert_eq!(timed, one);
        assert_eq!(tp.workers, 4);
        assert!(tp.wall_time_s > 0.0 && tp.trials_per_minute.is_finite());
        assert_eq!(workers(8, 3), 3);
        assert_eq!(workers(0, 3), 1);
        assert_eq!(workers(2, 0), 1);
    }

    #[test]
    fn throughput_is_trials_over_wall_minutes() {
        let tp = Throughput::of(30, 2, std::time::Duration::from_secs(90));
        assert_eq!((tp.workers, tp.wall_time_s), (2, 90.0));
        assert!((tp.trials_per_minute - 20.0).abs() < 1e-12);
    }

    #[test]
    fn shards_split_a_batch_into_contiguous_blocks() {
        for trials in [0, 1, 7, 8, 50] {
            for count in 1..=5 {
                let mut all = Vec::new();
                for index in 0..count {
                    all.extend(Shard { index, count }.range(trials));
                }
                assert_eq!(
                    all,
                    (0..trials).collect::<Vec<_>>(),
                    "{trials} trials, {count}"
                );
            }
        }
        assert_eq!(Shard::parse("1/2").unwrap(), Shard { index: 1, count: 2 });
        assert_eq!(Shard::parse("0/2").unwrap().range(8), 0..4);
        for bad in ["2/2", "0/0", "1", "a/2", "-1/2", "1/2/3"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("I/N"), "{e}");
        }
    }
}
