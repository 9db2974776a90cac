//! The peg-in-hole assembly of uncalibrated-peg-in-hole on rendered frames: one seeded trial
//! (plate error and coarse calibration drawn from the seed), the uncalibrated adaptive servo
//! (with the width term, see `UncalibratedConfig::width_gain_per_s`) and classical IBVS with the
//! same coarse calibration, phase 3 and the insertion check. The frames are rendered as in the
//! CLI (2592 × 2048, 2 × 2 anti-aliasing, 1 grey level of noise). The 50-trial numbers are in
//! the issue note (`vservo demo peg-in-hole --trials 50`). Frame budget 400 per method (20 s).

use nalgebra::Vector3;
use vservo::tasks::peg_in_hole::{run_trial, PegInHoleScenario, PegInHoleWorld};

fn scenario() -> PegInHoleScenario {
    PegInHoleScenario {
        max_servo_steps: 400,
        ..PegInHoleScenario::default()
    }
}

#[test]
fn adaptive_servo_aligns_the_rod_on_rendered_frames_and_is_compared_with_ibvs() {
    let world = PegInHoleWorld::new(scenario()).unwrap();
    // the tip at O_m is well inside the image
    let tip = vservo::tasks::peg_in_hole::om_tip_px(&world).unwrap();
    assert!(tip.x > 300.0 && tip.x < 2300.0 && tip.y > 300.0 && tip.y < 1800.0);
    let targets = vservo::tasks::peg_in_hole::sample_targets(&world).unwrap();
    let o = run_trial(&world, &targets, 3, true, None).unwrap();
    for m in [&o.adaptive, &o.ibvs] {
        eprintln!(
            "{:?}: {} after {:.2} s ({} frames), final {:.3} px, O_m error {:?} mm (along ray {:.2}, across {:.2}), insertion {:?}, switches {:?}",
            m.method, m.status, m.servo_time_s, m.steps, m.final_feature_error_px, m.om_position_error_mm,
            m.om_error_along_ray_mm, m.om_error_across_ray_mm, m.insertion, m.switches
        );
    }
    eprintln!(
        "plate {:.1} mm, camera {:.1} mm / {:.2} deg, intrinsics {:?}",
        o.plate_tip_error_mm,
        o.camera_position_error_mm,
        o.camera_rotation_error_deg,
        o.intrinsics_error
    );
    let a = &o.adaptive;
    // The paper's three phases in order, ending below 1 px.
    assert!(a.converged, "{}", a.status);
    let names: Vec<&str> = a.switches.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names, ["collinearity", "longitudinal", "aligned"]);
    assert!(a.final_feature_error_px < 1.0);
    // Seen directly, the tip error across the viewing ray is sub-millimetre; along the ray it
    // is only observed through the rod's 42 px image width (about 26 mm per px).
    assert!(
        a.om_error_across_ray_mm.abs() < 1.0,
        "{}",
        a.om_error_across_ray_mm
    );
    // With the width term the tip is also in place along the viewing ray, and the rod enters
    // the 18 mm opening.
    assert!(
        a.om_error_along_ray_mm.abs() < 0.7,
        "{}",
        a.om_error_along_ray_mm
    );
    let ins = a.insertion.expect("phase 3 ran");
    assert!(ins.tilt_deg < 0.5, "{ins:?}");
    assert!(ins.inserted, "{ins:?}");
    // the clearance is the geometry's: 1 mm radial minus the lateral error at the bore
    let lateral = ins.lateral_entry_mm.max(ins.lateral_bottom_mm);
    let expected = 9.0 - 8.0 / ins.tilt_deg.to_radians().cos() - lateral;
    assert!((ins.clearance_mm - expected).abs() < 1e-6);
    assert_eq!(ins.inserted, ins.clearance_mm >= 0.0);
    // The lateral error at the probe is the error left at O_m (the probe is straight ahead).
    let om = Vector3::from(a.om_position_error_mm);
    assert!((Vector3::new(om.x, om.y, 0.0).norm() - ins.lateral_entry_mm).abs() < 1.5);
    // IBVS with the same coarse calibration also ran to the end on the same frames.
    assert!(o.ibvs.steps > 0);
    assert!(o
        .ibvs
        .records
        .iter()
        .all(|r| r.twist.iter().all(|v| v.is_finite())));
    assert!(a
        .records
        .iter()
        .all(|r| r.twist.iter().all(|v| v.is_finite())));
    // V(t) (Eq. 16, true M) does not increase within a phase beyond the integration error.
    for w in a.records.windows(2) {
        if w[0].phase == w[1].phase && w[0].lyapunov.is_finite() && w[1].lyapunov.is_finite() {
            assert!(
                w[1].lyapunov <= w[0].lyapunov * (1.0 + 1e-6),
                "V {} -> {} at {:.2} s",
                w[0].lyapunov,
                w[1].lyapunov,
                w[1].t_s
            );
        }
    }
}

#[test]
fn cli_rejects_bad_input_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = assert_cmd::Command::cargo_bin("vservo")
        .unwrap()
        .args(["demo", "peg-in-hole", "--trials", "0", "--out"])
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--trials") && err.trim().lines().count() == 1,
        "{err}"
    );
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"dt_s\": -1}").unwrap();
    let out = assert_cmd::Command::cargo_bin("vservo")
        .unwrap()
        .args(["demo", "peg-in-hole", "--scenario"])
        .arg(&bad)
        .args(["--out"])
        .arg(dir.path().join("run2"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("dt_s") && err.trim().lines().count() == 1,
        "{err}"
    );
}

#[test]
fn fast_grey_conversion_equals_to_luma8() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(91);
    let img = image::RgbImage::from_fn(300, 200, |_, _| image::Rgb(rng.gen()));
    assert_eq!(
        vservo::tasks::peg_in_hole::to_luma8_fast(&img),
        image::DynamicImage::ImageRgb8(img.clone()).to_luma8()
    );
}
