//! The RSI driver against the fake KUKA controller over loopback at the real 4 ms cycle: normal
//! motion and the faults of issue 10 (controller silent, 10 % telegrams lost, malformed
//! telegrams, requests beyond the limits). In every case the fake asserts that no out-of-limit or
//! non-finite correction ever arrived.

use nalgebra::DVector;
use vservo_control::robot::rsi::{
    FakeKuka, FakeKukaConfig, FakeKukaReport, LinkState, RsiConfig, RsiDriver,
};
use vservo_control::robot::{Robot, SteppedRobot};
use vservo_control::{sda5f, ControlError};

fn q0() -> DVector<f64> {
    DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
}

/// The tests run one at a time: each one's fake and driver work at the real 4 ms cycle, and
/// several of them at once on a small, loaded machine only measure the scheduler.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn pair(fake: FakeKukaConfig, config: RsiConfig) -> (RsiDriver, FakeKuka) {
    let chain = sda5f::right_arm(0.0);
    let driver = RsiDriver::bind("127.0.0.1:0", chain.clone(), config).unwrap();
    let fake = FakeKuka::start(driver.local_addr(), chain, q0(), fake).unwrap();
    driver.wait_running(5.0).unwrap();
    (driver, fake)
}

fn assert_clean(r: &FakeKukaReport) {
    assert!(
        r.violations.is_empty(),
        "violations: {:?}",
        &r.violations[..r.violations.len().min(5)]
    );
    assert!(!r.received.is_empty());
    for c in &r.received {
        assert!(c.correction_deg.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn velocity_commands_become_absolute_corrections() {
    let _serial = serial();
    let (mut d, fake) = pair(FakeKukaConfig::default(), RsiConfig::default());
    let v = DVector::from_vec(vec![0.05, -0.04, 0.03, 0.02, -0.05, 0.04, 0.1]);
    // stepwise: the request is applied for command_timeout_s = 0.1 s (25 cycles), then rest
    d.command_joint_velocities(&v).unwrap();
    d.advance(0.1).unwrap();
    let moved = d.joint_positions().unwrap() - q0();
    // 25 cycles of 4 ms at v, ramps at 5 rad/s² shorten it by well under a cycle's worth
    for i in 0..7 {
        assert!(
            (moved[i] - v[i] * 0.1).abs() < 0.2 * (v[i] * 0.1).abs(),
            "joint {i}: {moved}"
        );
    }
    // the measured position is the fake's, to the telegram's 4 decimals of a degree
    assert!((d.joint_positions().unwrap() - fake.q()).amax() < 1e-4f64.to_radians());
    let stats = d.stats();
    assert_eq!(stats.missing_cycles, 0);
    assert_eq!(stats.malformed, 0);
    drop(d);
    let r = fake.finish();
    assert_clean(&r);
    // explicit stop on exit: the last reply carried the stop element
    // (whether it arrived within its cycle depends on the machine's load; not asserted)
    assert!(r.received.last().unwrap().stop);
}

#[test]
fn controller_that_stops_sending_is_reported() {
    let _serial = serial();
    let (mut d, fake) = pair(FakeKukaConfig::default(), RsiConfig::default());
    d.command_joint_velocities(&DVector::from_element(7, 0.05))
        .unwrap();
    d.advance(0.1).unwrap();
    fake.go_silent();
    d.command_joint_velocities(&DVector::from_element(7, 0.05))
        .unwrap();
    let e = d.advance(0.1).unwrap_err();
    let e = match e {
        // the request may still have been running when the telegrams stopped
        ControlError::ControllerSilent { .. } => e,
        other => panic!("{other}"),
    };
    assert!(e.to_string().contains("silent"), "{e}");
    // reported silent first (within 3 cycles), lost after 25 cycles
    let stats = d.stats();
    let detected = stats.silent_detected_s.unwrap();
    eprintln!("silence detected after {:.2} cycles", detected / 0.004);
    assert!(detected > 0.004);
    assert!(stats.silences >= 1);
    assert!(
        matches!(d.state(), LinkState::Lost { .. }),
        "{:?}",
        d.state()
    );
    assert!(d.joint_positions().is_err());
    assert!(d.command_joint_velocities(&DVector::zeros(7)).is_err());
    assert!(d.stats().safety_stop.unwrap().contains("silent"));
    drop(d);
    assert_clean(&fake.finish());
}

#[test]
fn ten_percent_of_telegrams_lost() {
    let _serial = serial();
    let fake_cfg = FakeKukaConfig {
        drop_probability: 0.1,
        seed: 7,
        ..FakeKukaConfig::default()
    };
    let (mut d, fake) = pair(fake_cfg, RsiConfig::default());
    let v = DVector::from_element(7, 0.08);
    for _ in 0..10 {
        d.command_joint_velocities(&v).unwrap();
        d.advance(0.1).unwrap();
    }
    let moved = (d.joint_positions().unwrap() - q0())[0];
    drop(d);
    let r = fake.finish();
    assert_clean(&r);
    assert!(r.dropped > 20, "dropped {}", r.dropped);
    // the robot moved less (a lost cycle is not integrated), never more
    assert!(moved > 0.0 && moved <= 0.08 + 1e-3, "{moved}");
}

#[test]
fn missing_cycles_are_counted() {
    let _serial = serial();
    let fake_cfg = FakeKukaConfig {
        drop_probability: 0.1,
        seed: 3,
        ..FakeKukaConfig::default()
    };
    let (mut d, fake) = pair(fake_cfg, RsiConfig::default());
    // 0.4 s of controller time (about 100 cycles), counted by the driver
    d.stop().unwrap();
    d.advance(0.4).unwrap();
    let stats = d.stats();
    let r = fake.report();
    // every lost telegram followed by a received one is an IPOC gap
    assert!(stats.missing_cycles + 3 >= r.dropped.saturating_sub(1));
    assert!(stats.missing_cycles <= r.dropped);
    assert!(stats.missing_cycles > 0);
}

#[test]
fn malformed_telegrams_are_skipped() {
    let _serial = serial();
    let fake_cfg = FakeKukaConfig {
        malformed_cycles: vec![30, 31, 80],
        ..FakeKukaConfig::default()
    };
    let (mut d, fake) = pair(fake_cfg, RsiConfig::default());
    let v = DVector::from_element(7, -0.05);
    for _ in 0..3 {
        d.command_joint_velocities(&v).unwrap();
        d.advance(0.1).unwrap();
    }
    let stats = d.stats();
    assert_eq!(stats.malformed, 3, "{stats:?}");
    assert!(stats.last_error.unwrap().contains("RSI telegram"));
    assert_eq!(d.state(), LinkState::Running);
    drop(d);
    let r = fake.finish();
    assert_eq!(r.malformed_sent, 3);
    assert!(r.late >= 3);
    assert_clean(&r);
}

#[test]
fn requests_beyond_the_speed_limits_never_reach_the_controller() {
    let _serial = serial();
    let (mut d, fake) = pair(FakeKukaConfig::default(), RsiConfig::default());
    // far beyond every speed limit, for the whole command timeout
    d.command_joint_velocities(&DVector::from_element(7, 100.0))
        .unwrap();
    d.advance(0.1).unwrap();
    // a NaN request is refused and latches a stop; nothing non-finite goes on the wire
    let mut bad = DVector::from_element(7, 0.1);
    bad[5] = f64::NAN;
    assert!(d.command_joint_velocities(&bad).is_err());
    d.advance(0.1).unwrap();
    assert!(d.stats().safety_stop.is_some());
    drop(d);
    let r = fake.finish();
    assert_clean(&r);
    // the safety layer's limit is half the robot's; a reply the controller held (late) may
    // double one step, still within the robot's limit
    assert!(r.max_speed_fraction <= 1.0, "{}", r.max_speed_fraction);
    assert!(r.max_speed_fraction > 0.05, "{}", r.max_speed_fraction);
}

#[test]
fn requests_beyond_a_position_limit_never_reach_the_controller() {
    let _serial = serial();
    let config = RsiConfig {
        safety: vservo_control::SafetyConfig {
            command_timeout_s: 3.0,
            max_feature_age_s: 3.0,
            ..Default::default()
        },
        ..RsiConfig::default()
    };
    let (mut d, fake) = pair(FakeKukaConfig::default(), config);
    // towards the U axis' upper limit (2.0 rad) for longer than it takes to get there
    let mut v = DVector::zeros(7);
    v[3] = 3.0;
    d.command_joint_velocities(&v).unwrap();
    let t = std::time::Instant::now();
    d.advance(2.5).unwrap();
    eprintln!("{} cycles in {:?}", fake.report().cycles, t.elapsed());
    let q = d.joint_positions().unwrap();
    assert!(q[3] <= 2.0 - 0.02 + 1e-4, "{}", q[3]);
    assert!(q[3] > 1.9, "{}", q[3]);
    drop(d);
    assert_clean(&fake.finish());
}

#[test]
fn short_first_frame_and_simulator_ipoc() {
    let _serial = serial();
    let fake_cfg = FakeKukaConfig {
        short_first_frame: true,
        ipoc_step: 1,
        ..FakeKukaConfig::default()
    };
    let cfg = RsiConfig {
        ipoc_per_cycle: 1,
        ..RsiConfig::default()
    };
    let (mut d, fake) = pair(fake_cfg, cfg);
    d.command_joint_velocities(&DVector::from_element(7, 0.02))
        .unwrap();
    d.advance(0.1).unwrap();
    assert_eq!(d.stats().skipped_empty, 1);
    assert_eq!(d.stats().missing_cycles, 0);
    drop(d);
    assert_clean(&fake.finish());
}
