//! Monte-Carlo throughput: trials per minute of each task's built-in scenario on the trials
//! runner ([`vservo::runtime::trials::run_seeded`]), on one worker (the baseline: one trial at a
//! time, its renders on every core) and on one worker per core (one trial per core, each render
//! on its share of the cores), in the same process. The trials are the ones `--trials N` runs
//! (pre-align: random directions of the paper's start with the unplanned comparison; plug-socket:
//! the robustness run's camera, image and world errors; peg-in-hole: the adaptive method with
//! coarse camera and tool parameters), seeds 1, 2, ... (a sample takes the next seeds, so no two
//! samples time the same trial).
//!
//! Run: `cargo bench --bench trials` (all three tasks, ~20 min on 2 cores), or one task:
//! `cargo bench --bench trials -- pre_align` (`plug_socket`, `peg_in_hole`). Each sample is one
//! batch of `workers` trials (criterion's flat sampling, 10 samples); the trials per minute and
//! the ratio of many workers over one are printed at the end of each group.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use vservo::runtime::trials::run_seeded_timed;
use vservo::tasks::full_task::trials::{run_trial as full_task_trial, trial_scenario};
use vservo::tasks::full_task::{trials::RobustnessSpec, FullTaskScenario};
use vservo::tasks::peg_in_hole::{run_trial as peg_trial, sample_targets};
use vservo::tasks::peg_in_hole::{PegInHoleScenario, PegInHoleWorld};
use vservo::tasks::pre_align::episode::batch_trial_row;
use vservo::tasks::pre_align::scenario::PreAlignScenario;

/// One batch of `trials` trials starting at `seed` on `workers` workers: returns its wall time
/// (pre-align and peg-in-hole panic when a trial cannot be set up; a plug-socket trial that
/// fails is a row with its status, timed like any other).
type Batch<'a> = dyn Fn(u64, usize, usize) -> Duration + 'a;

fn group(c: &mut Criterion, task: &str, batch: &Batch) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut g = c.benchmark_group(format!("trials_{task}"));
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(1));
    let seed = AtomicU64::new(1);
    let mut per_minute = Vec::new();
    for workers in [1, cores] {
        let mut spent = Duration::ZERO;
        let mut trials = 0usize;
        g.bench_with_input(
            BenchmarkId::new("workers", workers),
            &workers,
            |b, &workers| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        let s = seed.fetch_add(workers as u64, Ordering::Relaxed);
                        total += black_box(batch(s, workers, workers));
                    }
                    spent += total;
                    trials += iters as usize * workers;
                    // Time per trial: criterion's numbers are per trial on either side.
                    total / workers as u32
                })
            },
        );
        if trials > 0 {
            per_minute.push((workers, trials as f64 * 60.0 / spent.as_secs_f64()));
        }
        if cores == 1 {
            break;
        }
    }
    g.finish();
    // Nothing ran when the group was filtered out on the command line.
    let Some(&(_, base)) = per_minute.first() else {
        return;
    };
    for (w, tpm) in &per_minute {
        println!(
            "{task}: {tpm:.2} trials/min on {w} worker(s), {:.2}x the one-worker baseline",
            tpm / base
        );
    }
}

fn bench_pre_align(c: &mut Criterion) {
    let scenario = PreAlignScenario::builtin();
    group(c, "pre_align", &|seed, trials, workers| {
        let (rows, tp) = run_seeded_timed(seed, trials, workers, |k, s| {
            batch_trial_row(&scenario, k, s).expect("pre-align trial")
        });
        assert!(rows.iter().all(|r| r.sim_time_s > 0.0));
        Duration::from_secs_f64(tp.wall_time_s)
    });
}

fn bench_plug_socket(c: &mut Criterion) {
    let scenario = trial_scenario(&FullTaskScenario::plug_socket(), &RobustnessSpec::default());
    group(c, "plug_socket", &|seed, trials, workers| {
        let (rows, tp) = run_seeded_timed(seed, trials, workers, |k, s| {
            full_task_trial(&scenario, k, s, false).0
        });
        assert_eq!(rows.len(), trials);
        Duration::from_secs_f64(tp.wall_time_s)
    });
}

fn bench_peg_in_hole(c: &mut Criterion) {
    let set_up = std::sync::OnceLock::new();
    group(c, "peg_in_hole", &|seed, trials, workers| {
        let (world, targets) = set_up.get_or_init(|| {
            let world =
                PegInHoleWorld::new(PegInHoleScenario::default()).expect("peg-in-hole world");
            let targets = sample_targets(&world).expect("peg-in-hole targets");
            (world, targets)
        });
        let (out, tp) = run_seeded_timed(seed, trials, workers, |_, s| {
            peg_trial(world, targets, s, false, None).expect("peg-in-hole trial")
        });
        assert_eq!(out.len(), trials);
        Duration::from_secs_f64(tp.wall_time_s)
    });
}

criterion_group!(
    benches,
    bench_pre_align,
    bench_plug_socket,
    bench_peg_in_hole
);
criterion_main!(benches);
