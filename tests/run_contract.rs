//! The run-folder contract: every demo, `vservo run` and every `--trials` batch writes a
//! `summary.json` with the DESIGN keys at the top level; a batch gives the same `trials.csv`
//! whatever the number of worker threads. Short settings: the keys do not depend on
//! convergence.

use std::path::Path;
use vservo::runtime::run_folder;
use vservo::tasks::full_task::trials::{run_trials, RobustnessSpec};
use vservo::tasks::full_task::{run_full_task, write_full_task_folder, FullTaskScenario};
use vservo::tasks::peg_in_hole::{demo_peg_in_hole, PegInHoleScenario};
use vservo::tasks::pre_align::drivers::{run_and_write, RobotUrl, RunOptions};
use vservo::tasks::pre_align::episode::{demo_batch, demo_pre_align};
use vservo::tasks::pre_align::scenario::PreAlignScenario;

/// The keys of DESIGN.md's run-folder contract.
const DESIGN_KEYS: [&str; 10] = [
    "scenario",
    "converged",
    "steps",
    "sim_time_s",
    "final_feature_error_px",
    "final_position_error_mm",
    "final_orientation_error_deg",
    "joint_limit_margin_min_rad",
    "phases",
    "status",
];

fn summary(dir: &Path) -> serde_json::Map<String, serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    v.as_object().expect("summary.json is an object").clone()
}

fn assert_design_keys(dir: &Path, batch: bool) {
    let s = summary(dir);
    for k in DESIGN_KEYS {
        assert!(s.contains_key(k), "{}: no top-level `{k}`", dir.display());
    }
    assert!(
        s["status"].is_string(),
        "{}: status {:?}",
        dir.display(),
        s["status"]
    );
    assert!(s["phases"].is_array());
    assert_eq!(
        s["final_position_error_mm"].as_array().map(Vec::len),
        Some(3)
    );
    for k in [
        "trials",
        "success_rate",
        "workers",
        "wall_time_s",
        "trials_per_minute",
    ] {
        assert_eq!(s.contains_key(k), batch, "{}: `{k}`", dir.display());
    }
    if batch {
        let tpm = s["trials_per_minute"].as_f64().unwrap_or(f64::NAN);
        let wall = s["wall_time_s"].as_f64().unwrap_or(f64::NAN);
        let trials = s["trials"].as_f64().unwrap_or(f64::NAN);
        assert!(
            tpm > 0.0 && (tpm * wall / 60.0 - trials).abs() < 1e-6 * trials,
            "{}: {tpm} trials/min over {wall} s for {trials} trials",
            dir.display()
        );
    }
    assert!(
        dir.join("steps.csv").is_file(),
        "{}: steps.csv",
        dir.display()
    );
}

fn short_pre_align(steps: usize) -> PreAlignScenario {
    let mut s = PreAlignScenario::builtin();
    s.control.max_steps = steps;
    s
}

#[test]
fn every_demo_and_run_writes_the_design_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = |n: &str| tmp.path().join(n);

    demo_pre_align(&short_pre_align(4), &dir("pre-align"), 1, 1).unwrap();
    assert_design_keys(&dir("pre-align"), false);

    for name in ["plug-socket", "cup-lid"] {
        let mut s = FullTaskScenario::by_name_or_file(name).unwrap();
        s.step1.control.max_steps = 3;
        s.max_steps = 3;
        let out = run_full_task(&s, 1, None).unwrap();
        write_full_task_folder(&dir(name), &s, 1, &out).unwrap();
        assert_design_keys(&dir(name), false);
        let sm = summary(&dir(name));
        assert!(
            sm["status"]
                .as_str()
                .unwrap()
                .starts_with("step 1 did not converge"),
            "{:?}",
            sm["status"]
        );
    }

    let peg = PegInHoleScenario {
        max_servo_steps: 3,
        ibvs_trials: 1,
        ..PegInHoleScenario::default()
    };
    demo_peg_in_hole(&peg, &dir("peg-in-hole"), 1, 1).unwrap();
    // peg-in-hole always reports its trials (adaptive and IBVS side by side).
    assert_design_keys(&dir("peg-in-hole"), true);

    let opts = RunOptions {
        robot: RobotUrl::Sim,
        ..RunOptions::default()
    };
    run_and_write(&short_pre_align(3), 1, &opts, &dir("run"), None, None).unwrap();
    assert_design_keys(&dir("run"), false);
    assert!(dir("run").join("driver.json").is_file());
}

#[test]
fn a_batch_writes_the_design_keys_and_the_same_trials_csv_on_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = short_pre_align(6);
    let mut csv = Vec::new();
    for threads in [1, 2] {
        let out = tmp.path().join(format!("t{threads}"));
        run_folder::create(&out).unwrap();
        let s = demo_batch(&scenario, &out, 5, 4, None, threads).unwrap();
        assert_eq!(s.batch.as_ref().map(|b| b.trials), Some(4));
        let workers = s
            .batch
            .as_ref()
            .and_then(|b| b.throughput)
            .map(|t| t.workers);
        assert_eq!(workers, Some(threads));
        assert_design_keys(&out, true);
        csv.push(std::fs::read(out.join("trials.csv")).unwrap());
    }
    assert_eq!(csv[0], csv[1], "trials.csv differs between 1 and 2 threads");
    let text = String::from_utf8(csv[0].clone()).unwrap();
    assert_eq!(text.lines().count(), 5, "{text}");
    assert!(text.starts_with("trial,seed,converged,success,"), "{text}");
    // Seeds 5..=8, one per trial, in order.
    for (k, line) in text.lines().skip(1).enumerate() {
        assert!(line.starts_with(&format!("{k},{},", 5 + k)), "{line}");
    }
}

#[test]
fn the_full_task_batch_writes_the_design_keys_and_a_row_per_trial() {
    let tmp = tempfile::tempdir().unwrap();
    let mut s = FullTaskScenario::plug_socket();
    s.step1.control.max_steps = 2;
    s.max_steps = 2;
    let out = tmp.path().join("batch");
    let sm = run_trials(&s, &RobustnessSpec::default(), &out, 3, 2, 2).unwrap();
    assert_design_keys(&out, true);
    let b = sm.batch.expect("batch statistics");
    assert_eq!((b.trials, b.successes), (2, 0));
    // Both trials end in step 1: one failure class, counted twice, without their numbers.
    assert_eq!(b.failures.len(), 1, "{:?}", b.failures);
    assert_eq!(b.failures[0].1, 2);
    assert!(
        b.failures[0].0.starts_with("step 1 did not converge"),
        "{:?}",
        b.failures
    );
    let text = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    assert_eq!(text.lines().count(), 3, "{text}");
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with("initial_position_mm,initial_orientation_deg"));
    assert!(summary(&out).contains_key("robustness"));
}
