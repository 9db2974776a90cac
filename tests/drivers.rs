//! Issue 10 acceptance: the foundation's pre-alignment closed loop (rendered frames → blob
//! tracking → IBVS) converges against the fake KUKA RSI controllers (one 4 ms RSI channel per
//! arm) and against the fake MotoROS controller (both arms as control groups) as it does against
//! the kinematic SimRobot, and the fake controllers never receive an out-of-limit or non-finite
//! command; plus the CLI.
//!
//! Frame clock vs real-time motion: the drivers run stepped (`settle`): each frame's command is
//! applied for one camera period of controller time (RSI cycles counted by IPOC, MotoROS streamed
//! point time), then the loop waits until the arm is at rest and the controller has reported the
//! final position before it renders the next frame. The motion per frame is thus fixed by the
//! controller's own cycles, not by how long rendering takes. A smaller start offset than the
//! foundation's Monte Carlo keeps the real-time runs short.

use assert_cmd::Command;
use vservo::tasks::pre_align::drivers::{run_with_robot, RobotUrl, RunOptions};
use vservo::tasks::pre_align::scenario::PreAlignScenario;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn scenario() -> PreAlignScenario {
    let mut s = PreAlignScenario::builtin();
    s.start.position_offset_mm = [8.0, 12.0];
    s.start.orientation_offset_deg = [2.0, 4.0];
    s.control.converged_px = 0.05;
    s.control.max_steps = 400;
    s
}

struct Outcome {
    converged: bool,
    steps: usize,
    px: f64,
    mm: f64,
    deg: f64,
    violations: Vec<String>,
    status: String,
}

fn run(robot: RobotUrl) -> Outcome {
    let opts = RunOptions {
        robot: robot.clone(),
        ..RunOptions::default()
    };
    let t = std::time::Instant::now();
    let r = run_with_robot(&scenario(), 3, &opts, None, None).expect("run");
    let s = &r.outcome.summary;
    let o = Outcome {
        converged: s.converged,
        steps: s.steps,
        px: s.final_feature_error_px,
        mm: s
            .final_position_error_mm
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs())),
        deg: s
            .final_orientation_error_deg
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs())),
        violations: r.report.fake_violations.clone(),
        status: s.status.to_string(),
    };
    eprintln!(
        "{robot:?}: converged={} steps={} {:.4} px {:.4} mm {:.4} deg, {:?} wall; drivers {:?}; reply {:?} us",
        o.converged,
        o.steps,
        o.px,
        o.mm,
        o.deg,
        t.elapsed(),
        r.report.drivers,
        r.report.reply_time_us
    );
    for rec in &r.outcome.records {
        for a in &rec.arms {
            assert!(a.qdot_rad_s.iter().all(|v| v.is_finite()));
        }
    }
    o
}

fn assert_converged_like_sim(o: &Outcome, sim: &Outcome) {
    assert!(o.converged, "not converged: {}", o.status);
    assert!(o.violations.is_empty(), "{:?}", o.violations);
    assert!(
        o.px < 0.5 && o.mm < 1.0 && o.deg < 0.2,
        "{} px {} mm {} deg",
        o.px,
        o.mm,
        o.deg
    );
    // as against SimRobot: same order of steps and of final error
    assert!(
        (o.steps as f64) < 1.5 * sim.steps as f64 + 20.0,
        "{} steps vs {} with SimRobot",
        o.steps,
        sim.steps
    );
    assert!(
        o.mm < sim.mm + 0.3,
        "{} mm vs {} with SimRobot",
        o.mm,
        sim.mm
    );
}

#[test]
fn pre_align_converges_against_the_fake_rsi_controllers() {
    let _s = serial();
    let sim = run(RobotUrl::Sim);
    assert!(sim.converged, "{}", sim.status);
    let rsi = run(RobotUrl::FakeRsi);
    assert_converged_like_sim(&rsi, &sim);
}

#[test]
fn pre_align_converges_against_the_fake_motoros_controller() {
    let _s = serial();
    let sim = run(RobotUrl::Sim);
    let moto = run(RobotUrl::FakeMotoros);
    assert_converged_like_sim(&moto, &sim);
}

#[test]
fn pre_align_converges_with_ten_percent_of_the_rsi_telegrams_lost() {
    let _s = serial();
    let opts = RunOptions {
        robot: RobotUrl::FakeRsi,
        fake_rsi: vservo_control::robot::rsi::FakeKukaConfig {
            drop_probability: 0.1,
            seed: 11,
            ..Default::default()
        },
        ..RunOptions::default()
    };
    let r = run_with_robot(&scenario(), 3, &opts, None, None).expect("run");
    let s = &r.outcome.summary;
    eprintln!(
        "10 % lost: converged={} steps={} drivers {:?}",
        s.converged, s.steps, r.report.drivers
    );
    assert!(s.converged, "{}", s.status);
    assert!(
        r.report.fake_violations.is_empty(),
        "{:?}",
        r.report.fake_violations
    );
    let mm = s
        .final_position_error_mm
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(mm < 1.0, "{mm} mm");
}

#[test]
fn cli_run_and_bad_robot_urls() {
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["run", "pre-align", "--robot", "ftp://x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--robot ftp://x"), "{err}");
    let out = Command::cargo_bin("vservo")
        .unwrap()
        .args(["run", "no-such-scenario.json", "--robot", "fake-rsi"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stderr).lines().count(), 1);
    let help = Command::cargo_bin("vservo")
        .unwrap()
        .args(["run", "--help"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("rsi://HOST:PORT"));
}

#[test]
fn rsi_reply_timing_runs() {
    let _s = serial();
    let ([p50, p99, max], _late) = vservo::tasks::pre_align::drivers::rsi_timing(300).unwrap();
    // measured, not asserted beyond sanity: the numbers go into the issue note
    assert!(p50 > 0.0 && p50 <= p99 && p99 <= max);
}
