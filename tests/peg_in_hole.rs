//! The peg-in-hole assembly of uncalibrated-peg-in-hole on rendered frames: one seeded trial
//! (plate error and coarse calibration drawn from the seed), the uncalibrated adaptive servo
//! (with the width term, see `UncalibratedConfig::width_gain_per_s`) and classical IBVS with the
//! same coarse calibration, phase 3 and the insertion check. The frames are rendered as in the
//! CLI (2592 × 2048, 2 × 2 anti-aliasing, 1 grey level of noise). The 50-trial numbers are in
//! docs/papers.md (`vservo demo peg-in-hole --trials 50`). Frame budget 400 per method (20 s).
//! Every trial draws a tool error (the world's rod off the controller's nominal tool); the
//! controller estimates the camera and tool parameters.

use nalgebra::Vector3;
use vservo::tasks::peg_in_hole::{demo_peg_in_hole, run_trial, PegInHoleScenario, PegInHoleWorld};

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

/// The headline numbers under test: a few seeded trials through the real `--trials` path
/// (`demo_peg_in_hole`, the runtime's seeded trials runner, `trials.csv`), with the default
/// scenario (coarse camera, tool off the nominal by up to 2 mm across and 10 mm along the rod,
/// camera and tool parameters estimated, full 2592 × 2048 frames) and the IBVS comparison off.
/// The tolerances were chosen on seeds 500-511 and not changed after this test first ran on
/// 7001-7004 (the evaluation seeds of docs/papers.md are 1-50 and 1001-1050). Each trial must insert the rod with a margin. Measured
/// on seeds 500-511: clearance 0.59-0.85 mm, the tip -0.13 to -0.33 mm off `O_m` along the
/// viewing ray and within 0.09 mm across it, final errors up to 0.97 px (the aligned test is
/// 1 px); on 7001-7004: clearance 0.54-0.73 mm, along the ray -0.18 to -0.32 mm, across
/// within 0.12 mm, tilt below 0.08 deg. About 40 s on 2 free cores (4 trials on 2 threads).
#[test]
fn seeded_trials_through_the_trials_runner_insert_within_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let scenario = PegInHoleScenario {
        ibvs_trials: 0,
        threads: 2,
        ..PegInHoleScenario::default()
    };
    assert!(scenario.servo.estimate_tool);
    let trials = 4;
    let summary = demo_peg_in_hole(&scenario, &out, 7001, trials).unwrap();
    let mut csv = csv::Reader::from_path(out.join("trials.csv")).unwrap();
    let headers = csv.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = csv.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), trials);
    for r in &rows {
        let f = |name: &str| -> f64 { r[col(name)].parse().unwrap() };
        let seed = &r[col("seed")];
        eprintln!(
            "seed {seed}: {} tool ({:+.2}, {:+.2}, {:+.2}) mm, clearance {:.3} mm, ray {:+.3} mm, across {:+.4} mm, tilt {:.3} deg, {:.3} px",
            &r[col("adaptive_status")],
            f("tool_offset_x_mm"),
            f("tool_offset_y_mm"),
            f("tool_offset_z_mm"),
            f("adaptive_clearance_mm"),
            f("adaptive_om_error_along_ray_mm"),
            f("adaptive_om_error_across_ray_mm"),
            f("adaptive_tilt_deg"),
            f("adaptive_final_feature_error_px"),
        );
        // the world's rod is not the controller's nominal tool
        let tool = Vector3::new(
            f("tool_offset_x_mm"),
            f("tool_offset_y_mm"),
            f("tool_offset_z_mm"),
        );
        assert!(tool.norm() > 0.1, "seed {seed}: no tool error drawn");
        assert_eq!(&r[col("adaptive_inserted")], "true", "seed {seed}");
        assert_eq!(&r[col("success")], "true", "seed {seed}");
        assert!(f("adaptive_final_feature_error_px") < 1.0, "seed {seed}");
        assert!(f("adaptive_clearance_mm") > 0.3, "seed {seed}");
        assert!(
            f("adaptive_om_error_along_ray_mm").abs() < 0.6,
            "seed {seed}"
        );
        assert!(
            f("adaptive_om_error_across_ray_mm").abs() < 0.35,
            "seed {seed}"
        );
        assert!(f("adaptive_tilt_deg") < 0.2, "seed {seed}");
    }
    let batch = summary.batch.expect("a batch summary");
    assert_eq!((batch.trials, batch.successes), (trials, trials));
}
