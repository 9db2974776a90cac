//! The MotoROS driver against the fake MotoROS controller over loopback (4 ms interpolation,
//! 25 ms state period): both SDA5F arms as control groups 0 and 1 in one connection, streamed
//! points within the limits, BUSY flow control, limits enforced, link loss reported.

use nalgebra::DVector;
use vservo_control::robot::motoros::{
    FakeMotoros, FakeMotorosConfig, MotorosConfig, MotorosDriver,
};
use vservo_control::robot::{Robot, SteppedRobot};
use vservo_control::{sda5f, SafetyConfig};

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn q0() -> DVector<f64> {
    DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
}

fn setup(safety: SafetyConfig) -> (std::sync::Arc<MotorosDriver>, FakeMotoros) {
    let arms = vec![
        (0, sda5f::left_arm(0.0), q0()),
        (1, sda5f::right_arm(0.0), q0()),
    ];
    let fake = FakeMotoros::start_sda5f(arms, FakeMotorosConfig::default()).unwrap();
    let config = MotorosConfig {
        motion_port: fake.motion_port(),
        state_port: fake.motion_port() + 1,
        safety,
        ..MotorosConfig::default()
    };
    let driver = MotorosDriver::connect(
        config,
        vec![(0, sda5f::left_arm(0.0)), (1, sda5f::right_arm(0.0))],
    )
    .unwrap();
    (driver, fake)
}

#[test]
fn both_arms_stream_in_one_connection() {
    let _s = serial();
    let (driver, fake) = setup(SafetyConfig {
        command_timeout_s: 0.2,
        ..SafetyConfig::default()
    });
    let mut arms = driver.arms();
    assert_eq!(arms.len(), 2);
    assert!((arms[0].joint_positions().unwrap() - q0()).amax() < 1e-6);
    let v = DVector::from_vec(vec![0.05, -0.04, 0.03, 0.02, -0.05, 0.04, 0.1]);
    arms[0].command_joint_velocities(&v).unwrap();
    arms[1].command_joint_velocities(&(-&v)).unwrap();
    arms[0].advance(0.2).unwrap();
    arms[1].advance(0.2).unwrap();
    let left = arms[0].joint_positions().unwrap() - q0();
    let right = arms[1].joint_positions().unwrap() - q0();
    for i in 0..7 {
        // 0.2 s at v, shortened by the ramps (5 rad/s²) by well under 20 %
        assert!(
            (left[i] - v[i] * 0.2).abs() < 0.2 * (v[i] * 0.2).abs(),
            "{left}"
        );
        assert!(
            (right[i] + v[i] * 0.2).abs() < 0.2 * (v[i] * 0.2).abs(),
            "{right}"
        );
    }
    // the feedback is the fake's (f32 on the wire)
    assert!((arms[0].joint_positions().unwrap() - fake.q(0).unwrap()).amax() < 1e-6);
    let stats = driver.stats();
    assert!(stats.points_sent > 10, "{stats:?}");
    assert!(stats.stopped.is_none());
    drop(arms);
    drop(driver);
    let r = fake.finish();
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    assert!(r.max_speed_fraction > 0.005 && r.max_speed_fraction <= 0.5 + 1e-3);
    // trajectory mode was started and left again on exit
    assert_eq!(r.ctrl_commands.first(), Some(&200121));
    assert_eq!(r.ctrl_commands.last(), Some(&200122));
}

#[test]
fn requests_beyond_the_limits_never_reach_the_controller() {
    let _s = serial();
    let (driver, fake) = setup(SafetyConfig {
        command_timeout_s: 2.5,
        max_feature_age_s: 2.5,
        ..SafetyConfig::default()
    });
    let mut arms = driver.arms();
    // far beyond the speed limits on the left arm; the right arm's U axis against its limit
    arms[0]
        .command_joint_velocities(&DVector::from_element(7, 50.0))
        .unwrap();
    let mut v = DVector::zeros(7);
    v[3] = 3.0;
    arms[1].command_joint_velocities(&v).unwrap();
    arms[1].advance(2.5).unwrap();
    let q = arms[1].joint_positions().unwrap();
    assert!(q[3] <= 2.0 - 0.02 + 1e-5 && q[3] > 1.9, "{}", q[3]);
    // NaN is refused and latches the arm's safety stop
    let mut bad = DVector::from_element(7, 0.1);
    bad[0] = f64::NAN;
    assert!(arms[0].command_joint_velocities(&bad).is_err());
    assert!(driver.stats().safety_stop.is_some());
    drop(arms);
    drop(driver);
    let r = fake.finish();
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    assert!(
        r.max_speed_fraction <= 0.5 + 1e-3,
        "{}",
        r.max_speed_fraction
    );
    assert!(r.busy_replies > 0, "flow control was exercised");
}

#[test]
fn a_controller_that_goes_away_is_reported() {
    let _s = serial();
    let (driver, fake) = setup(SafetyConfig::default());
    let mut arms = driver.arms();
    drop(fake);
    arms[0].command_joint_velocities(&DVector::zeros(7)).ok();
    let e = arms[0].advance(0.1).unwrap_err().to_string();
    assert!(e.contains("MotoROS"), "{e}");
    assert!(arms[1].joint_positions().is_err());
}
