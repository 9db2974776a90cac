//! The full plug-socket task (issue 4): step 1 with planning from the paper's initial error, then
//! the multi-task IBVS of step 2 on object features measured in the fixed and the mobile camera.

use vservo::tasks::full_task::{run_full_task, FullTaskOutcome, FullTaskScenario};

#[test]
fn plug_socket_full_task_aligns_within_the_papers_tolerance() {
    let scenario = FullTaskScenario::plug_socket();
    let out = run_full_task(&scenario, 1, None).unwrap();
    eprintln!(
        "status {} | step1 {} steps | step2 {} steps | switches {:?} | initial {:.1?} mm {:.1?} deg | final {:.3?} mm {:.3?} deg",
        out.status, out.step1.summary.steps, out.step2.len(), out.switches, out.initial_position_error_mm,
        out.initial_orientation_error_deg, out.final_position_error_mm, out.final_orientation_error_deg
    );
    if let Ok(dir) = std::env::var("VSERVO_DEBUG_DIR") {
        for (name, f) in [
            ("first", &out.step1.first_frame),
            ("taught", &out.step1.taught_frame),
            ("last_fixed", &out.last_frames.0),
            ("last_mobile", &out.last_frames.1),
        ] {
            if let vservo_vision::FrameImage::Rgb(img) = &f.image {
                img.save(format!("{dir}/{name}.png")).unwrap();
            }
        }
    }
    for r in out.step2.iter().step_by(200) {
        eprintln!(
            "t {:.1} scaled {:.3?} pos {:.2?} rot {:.2?}",
            r.t_s, r.scaled_errors, r.relative_position_mm, r.relative_orientation_deg
        );
    }
    if let Some(r) = out.step2.last() {
        eprintln!(
            "last scaled errors {:?} active {:?}",
            r.scaled_errors, r.active
        );
        eprintln!("last error {:.3?}", r.error);
        eprintln!("last features {:.2?}", r.features);
    }
    // The issue's tolerance: 1 mm and 0.5 deg per axis (seed 1 ends at (-0.23, 0.29, -0.10) mm,
    // (0.04, -0.10, -0.00) deg; before the predicted error at alignment was subtracted it ended
    // at (0.19, -0.45, 0.43) mm, (-0.08, 0.46, 0.07) deg: the rotation about the objects' axis
    // is the weak one).
    assert_aligned(&out, 1.0, 0.5);
}

/// At exact alignment every step-2 error should vanish: what the measurements report there is
/// their bias (plus noise), which bounds the final accuracy of step 2. Measured (2026-12-14,
/// mean of 4 noisy frames): lines within 0.11 px / 0.001 rad in both cameras, k and n within
/// 0.74 px; 2026-12-22 (after the blob centroid's local background): every row within 0.113 px. (Before the tip mark's soft centroid dropped non-blend pixels, `max_blend_residual`,
/// k and n were off by up to 2.7 px: the marks sit 7 mm from the junction and blue socket
/// pixels counted as magenta mark.)
#[test]
fn step2_errors_at_exact_alignment_are_small() {
    let mut al = at_taught_poses(FullTaskScenario::plug_socket(), 1);
    al.put_plug_at_alignment().unwrap();
    let (dp, dr) = al.relative_error().unwrap();
    assert!(
        dp.iter().chain(&dr).all(|x| x.abs() < 1e-6),
        "not aligned: {dp:?} mm {dr:?} deg"
    );
    let n = 4;
    let mut mean = [0.0; 10];
    for k in 0..n {
        let e = al.measure_now(100 + k).unwrap().error();
        for (m, v) in mean.iter_mut().zip(e.iter()) {
            *m += v / n as f64;
        }
    }
    eprintln!("mean step-2 error at exact alignment: {mean:.3?}");
    // rows: rho_M, theta_M, rho_F, theta_F, k_M, n_M (2), k_F, n_F (2)
    // Measured 2026-12-22: every pixel row within 0.113 px (n_M), so one bound of 0.3 px; it was
    // 3.5 px for k and n, which a regression back to 0.74 px (or to 2.7 px) would have passed.
    for (i, bound) in [
        (0, 0.3),
        (2, 0.3),
        (4, 0.3),
        (5, 0.3),
        (6, 0.3),
        (7, 0.3),
        (8, 0.3),
        (9, 0.3),
    ] {
        assert!(
            mean[i].abs() < bound,
            "row {i}: {:.3} px (bound {bound})",
            mean[i]
        );
    }
    for i in [1, 3] {
        assert!(mean[i].abs() < 0.003, "row {i}: {:.5} rad", mean[i]);
    }
}

/// The error predicted at exact alignment (a model render there, `predicted_error_at_alignment`)
/// is what the loop's own measurements show at exact alignment (other noise frames, the true
/// cameras): measured 2026-12-15, plug-socket within 0.11 px and 0.001 rad of the prediction.
/// Without the prediction the raw errors there were up to 0.73 px (n_F), and for cup-lid up to
/// 3.3 px (k_F). Since the blob centroid's local background (issue 18, item 7) the plug-socket
/// raw errors there are at most 0.16 px and the prediction is within 0.047 px, so the pixel
/// bound is 0.1 px (below the raw error, so a zero prediction fails) instead of 0.3 px.
#[test]
fn predicted_error_at_alignment_matches_the_measured_one() {
    let mut al = at_taught_poses(FullTaskScenario::plug_socket(), 1);
    let predicted = al.predicted_error_at_alignment().unwrap();
    al.put_plug_at_alignment_at_rest().unwrap();
    let n = 9;
    let errors: Vec<_> = (0..n)
        .map(|k| al.measure_now(300 + k).unwrap().error())
        .collect();
    for i in 0..10 {
        let mut col: Vec<f64> = errors.iter().map(|e| e[i]).collect();
        col.sort_by(f64::total_cmp);
        let d = col[n as usize / 2] - predicted[i];
        eprintln!(
            "row {i}: measured {:.4} predicted {:.4} difference {d:.4}",
            col[n as usize / 2],
            predicted[i]
        );
        let bound = if i == 1 || i == 3 { 0.003 } else { 0.1 };
        assert!(
            d.abs() < bound,
            "row {i}: measured {:.3} predicted {:.3}",
            col[n as usize / 2],
            predicted[i]
        );
    }
    // The raw error there is not zero (what the prediction removes): 0.16 px on one row.
    assert!(predicted.amax() > 0.1, "{predicted:.3}");
}

/// With the controller's camera models wrong (the Monte-Carlo's intrinsics ±3 %, poses ±5 mm /
/// 1 deg), the marks' offset at alignment laid in the measured image of the socket
/// (`offset_in_measured_image`) leaves smaller co-point errors at exact alignment than the
/// model's image of the offset. Measured 2026-12-15: what the model errors add to the six
/// co-point rows, RMS, mean over seeds 1-4, 0.167 px with the model's image of the offset and
/// 0.110 px laid in the measured image.
#[test]
fn offset_in_the_measured_image_resists_camera_model_errors() {
    // The co-point rows (k, n in both cameras) at exact alignment, seed `seed`, with or without
    // the camera-model errors, the offset laid in the measured image or not.
    let rows = |seed: u64, calibration_error: bool, on: bool| {
        let mut scenario = FullTaskScenario::plug_socket();
        scenario.offset_in_measured_image = on;
        if calibration_error {
            scenario.step1.calibration_error = Some(Default::default());
        }
        let mut al = at_taught_poses(scenario, seed);
        al.put_plug_at_alignment_at_rest().unwrap();
        let e = al.measure_now(400).unwrap().error();
        e.rows(4, 6).into_owned()
    };
    // RMS of what the camera-model errors add to those rows.
    let (mut off, mut on) = (0.0, 0.0);
    for seed in 1..=4u64 {
        let d_off = (rows(seed, true, false) - rows(seed, false, false)).norm() / 6f64.sqrt();
        let d_on = (rows(seed, true, true) - rows(seed, false, true)).norm() / 6f64.sqrt();
        eprintln!("seed {seed}: added by the model errors: off {d_off:.3} px, on {d_on:.3} px");
        off += d_off / 4.0;
        on += d_on / 4.0;
    }
    assert!(on < 0.7 * off, "on {on:.3} px vs off {off:.3} px");
}

/// The cup-lid task (section 6.3) from the paper's initial error, seed 1: both steps converge,
/// the sub-tasks switch in the paper's order, no joint limit is crossed, and the result is
/// within the issue's 1 mm / 0.5 deg per axis. Seed 1 ends at (0.08, -0.19, -0.22) mm,
/// (-0.31, 0.17, -0.32) deg: the tilt about x is the weak one (the lid's centerline in the head
/// camera comes from a short region, its handle hidden by the gripper). Before the predicted
/// error at alignment and the coverage-weighted moments it ended at (-0.54, 1.15, 0.26) mm,
/// (0.92, 0.15, 1.81) deg.
#[test]
fn cup_lid_full_task_aligns_within_the_issues_tolerance() {
    let scenario = FullTaskScenario::cup_lid();
    let out = run_full_task(&scenario, 1, None).unwrap();
    eprintln!(
        "cup-lid: status {} | switches {:?} | initial {:.1?} mm {:.1?} deg | final {:.3?} mm {:.3?} deg",
        out.status, out.switches, out.initial_position_error_mm, out.initial_orientation_error_deg,
        out.final_position_error_mm, out.final_orientation_error_deg
    );
    assert_aligned(&out, 1.0, 0.5);
}

/// Both steps converged, the sub-tasks switched in the paper's order, every per-axis error is
/// within `position_mm` / `orientation_deg`, and no joint limit was crossed in step 2.
fn assert_aligned(out: &FullTaskOutcome, position_mm: f64, orientation_deg: f64) {
    assert!(out.converged, "{}", out.status);
    let names: Vec<&str> = out.switches.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(
        names,
        ["co-linear F", "co-point M", "co-point F"],
        "the paper's order"
    );
    for k in 0..3 {
        assert!(
            out.final_position_error_mm[k].abs() < position_mm,
            "position axis {k}: {:?}",
            out.final_position_error_mm
        );
        assert!(
            out.final_orientation_error_deg[k].abs() < orientation_deg,
            "orientation axis {k}: {:?}",
            out.final_orientation_error_deg
        );
    }
    for r in &out.step2 {
        assert!(r.limit_margin_rad > 0.0, "joint limit crossed");
    }
}

/// Step 2's loop of `scenario` (world of seed `seed`) with both arms at their taught poses.
fn at_taught_poses(scenario: FullTaskScenario, seed: u64) -> vservo::tasks::full_task::AlignLoop {
    let lp = vservo::tasks::pre_align::PreAlignLoop::new(scenario.step1.clone(), seed).unwrap();
    let mut al = vservo::tasks::full_task::AlignLoop::new(lp, scenario).unwrap();
    let taught: Vec<_> = al
        .pre
        .world
        .arms
        .iter()
        .map(|a| a.taught_q.clone())
        .collect();
    for (robot, q) in al.pre.world.robots.iter_mut().zip(taught) {
        *robot = vservo_control::SimRobot::new(robot.chain().clone(), q).unwrap();
    }
    al
}
