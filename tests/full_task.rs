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
    let mut al = at_taught_poses(drawings(FullTaskScenario::plug_socket()), 1);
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
    let mut al = at_taught_poses(drawings(FullTaskScenario::plug_socket()), 1);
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
        let mut scenario = drawings(FullTaskScenario::plug_socket());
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
/// within the issue's 1 mm / 0.5 deg per axis. Seed 1 ends at (0.09, -0.07, -0.06) mm,
/// (0.09, 0.05, -0.36) deg since the lid's disc is grey and its centerline comes from the yellow
/// handle alone; with a yellow disc it ended at (0.08, -0.19, -0.22) mm, (-0.31, 0.17, -0.32)
/// deg, and before the predicted error at alignment and the coverage-weighted moments at
/// (-0.54, 1.15, 0.26) mm, (0.92, 0.15, 1.81) deg.
///
/// On the drawings (no grasp, geometry or kinematic error in the world); the real-cell errors
/// are in `cup_lid_monte_carlo_trials_succeed` and docs/papers.md.
#[test]
fn cup_lid_full_task_aligns_within_the_issues_tolerance() {
    let scenario = drawings(FullTaskScenario::cup_lid());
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

/// `s` with a world that is its drawings (no grasp, geometry or kinematic error): the tests of
/// what the measurements show at exact alignment are about the images, not about model errors.
fn drawings(mut s: FullTaskScenario) -> FullTaskScenario {
    s.step1.world_error = Default::default();
    s
}

/// The controller's models are the nominal ones and the world's are not (issue 18, item 1):
/// with grasp errors only (±2 mm, ±1 deg per axis), the right arm's joints where the controller
/// believes the plug aligned put the true plug exactly where the two drawn grasp errors take it
/// (the relative pose computed from them alone), several millimetres off; the measured error
/// there differs from the controller's prediction of it by pixels, while at the true alignment
/// the two agree to within what the forearm camera's other viewpoint makes (the prediction
/// models the images, not the grasp). With
/// every error on, the controller's chains and objects are still the nominal ones.
#[test]
fn the_controller_keeps_the_nominal_models_while_the_world_has_errors() {
    use nalgebra::Isometry3;
    use vservo::tasks::full_task::{alignment_tool_pose, facing, tool_from_object};
    use vservo::tasks::pre_align::WorldErrorSpec;
    let mut s = FullTaskScenario::plug_socket();
    s.step1.world_error = WorldErrorSpec {
        grasp_mm: 2.0,
        grasp_deg: 1.0,
        ..WorldErrorSpec::default()
    };
    let (np, ns) = s.pair.objects(s.plug_spin_rad, s.socket_spin_rad);
    let mut al = at_taught_poses(s, 3);
    assert_eq!(al.ctl.plug.primitives, np.primitives);
    assert_eq!(al.ctl.socket.primitives, ns.primitives);
    // The drawn grasp errors: tool_from_true = G * tool_from_nominal.
    let g_plug = tool_from_object(&al.objects.plug) * tool_from_object(&np).inverse();
    let g_socket = tool_from_object(&al.objects.socket) * tool_from_object(&ns).inverse();
    for g in [&g_plug, &g_socket] {
        assert!(g.translation.vector.amax() <= 2e-3 + 1e-9, "{g}");
        assert!(g.translation.vector.norm() > 1e-4 || g.rotation.angle() > 1e-3);
    }
    // The controller's alignment: where the nominal plug meets the nominal socket.
    let qs = al.pre.world.joint_positions().unwrap();
    let q_ctl = al.ctl.model_alignment_joints(&al.pre.ctl, &qs).unwrap();
    let predicted = al.predicted_error_at_alignment().unwrap();
    let right = 1;
    let chain = al.pre.world.robots[right].chain().clone();
    al.pre.world.robots[right] = vservo_control::SimRobot::new(chain, q_ctl).unwrap();
    let (dp, dr) = al.relative_error().unwrap();
    // The same relative pose from the grasp errors alone (no kinematic error here): the true
    // plug at T_r G_p P with T_r = T_l S F P⁻¹, the true socket at T_l G_s S.
    let t_l = al.pre.world.base_from_tool(0).unwrap();
    let (p, sk) = (tool_from_object(&np), tool_from_object(&ns));
    let plug_true: Isometry3<f64> = alignment_tool_pose(&(t_l * sk), &np) * g_plug * p;
    let socket_true = t_l * g_socket * sk;
    let expected_dp = (plug_true.translation.vector - socket_true.translation.vector) * 1000.0;
    let expected_dr = (plug_true.rotation * (socket_true * facing()).rotation.inverse())
        .scaled_axis()
        .map(f64::to_degrees);
    eprintln!("at the controller's alignment: {dp:.3?} mm {dr:.3?} deg (from the grasp errors: {expected_dp:.3?} mm {expected_dr:.3?} deg)");
    for k in 0..3 {
        // The IK's tolerance.
        assert!(
            (dp[k] - expected_dp[k]).abs() < 1e-3,
            "{dp:?} vs {expected_dp}"
        );
        assert!(
            (dr[k] - expected_dr[k]).abs() < 1e-3,
            "{dr:?} vs {expected_dr}"
        );
    }
    assert!(
        dp.iter().map(|v| v * v).sum::<f64>().sqrt() > 1.0,
        "the grasp errors should move the plug by millimetres: {dp:?}"
    );
    // What the cameras show there is not the prediction: the misalignment is in the images.
    let there = al.measure_now(500).unwrap().error() - &predicted;
    // ... while at the true alignment it is, as in the drawings.
    al.put_plug_at_alignment_at_rest().unwrap();
    let aligned = al.measure_now(501).unwrap().error() - &predicted;
    let px = |e: &nalgebra::DVector<f64>| {
        [0, 2, 4, 5, 6, 7, 8, 9]
            .map(|i| e[i].abs())
            .into_iter()
            .fold(0.0, f64::max)
    };
    eprintln!(
        "measured - predicted: at the controller's alignment {:.3} px, at the true one {:.3} px",
        px(&there),
        px(&aligned)
    );
    eprintln!("rows at the true alignment: {:.3?}", aligned.as_slice());
    // Measured (seed 3): 20.8 px at the controller's alignment; 0.73 px at the true one, on the
    // mobile camera's rows (ρ_M -0.47 px, k_M -0.73 px; the fixed camera's within 0.06 px): the
    // true alignment needs other right-arm joints than the nominal one, and the forearm camera
    // moves with them.
    assert!(px(&there) > 5.0, "{there:.3}");
    assert!(px(&aligned) < 1.5, "{aligned:.3}");
    // Every error on: the controller's chains are the nominal ones, the world's are not.
    let al = at_taught_poses(FullTaskScenario::plug_socket(), 3);
    let qs = al.pre.world.joint_positions().unwrap();
    for (i, q) in qs.iter().enumerate() {
        let nominal = vservo::tasks::pre_align::setup::arm_chain_of(&al.pre.ctl.scenario, i);
        let ctl = al.pre.ctl.arms[i].chain.forward(q).unwrap();
        assert_eq!(ctl, nominal.forward(q).unwrap());
        let world = al.pre.world.robots[i].chain().forward(q).unwrap();
        let d = (world.translation.vector - ctl.translation.vector).norm();
        eprintln!(
            "arm {i}: the world's tool is {:.3} mm from the model's",
            d * 1000.0
        );
        assert!(d > 1e-5 && d < 5e-3, "{d}");
    }
    assert_eq!(al.ctl.plug.primitives, np.primitives);
    assert!((al.objects.plug.terminal_m - np.terminal_m).norm() > 1e-4);
    assert!(al.objects.plug.radius_m != np.radius_m);
}

/// Step 2's loop of `scenario` (world of seed `seed`) with both arms at their taught poses.
fn at_taught_poses(scenario: FullTaskScenario, seed: u64) -> vservo::tasks::full_task::AlignLoop {
    let (lp, objects) = vservo::tasks::full_task::set_up_world(&scenario, seed).unwrap();
    let mut al = vservo::tasks::full_task::AlignLoop::new(lp, scenario, objects).unwrap();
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

/// The headline numbers under test (issue 18, item 6): Monte-Carlo trials of each dual-arm task
/// through the trials runner (`vservo demo plug-socket --trials N`): random directions of the
/// paper's initial error, 0.5 px measurement noise, camera-model errors and the world's grasp,
/// geometry and kinematic errors. Two trials on two workers, from the evaluation seeds (1001
/// on, never used for tuning; see docs/papers.md): each must succeed (both steps converge within
/// the paper's 5 mm / 2 deg per axis) and the batch's worst errors stay within a regression
/// bound well inside it (seeds 1001-1002: 0.31 mm / 0.76 deg in the 100-trial run, whose numbers
/// are in docs/papers.md). Plug-socket only: cup-lid fails both seeds under these errors
/// (1001 converges 3.0 mm / 4.4 deg off, 1002 loses a feature in step 1), see docs/papers.md.
fn trials_of(base: FullTaskScenario, seed: u64, position_mm: f64, orientation_deg: f64) {
    use vservo::tasks::full_task::trials::{run_trials, RobustnessSpec};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let s = run_trials(&base, &RobustnessSpec::default(), &out, seed, 2, 2).unwrap();
    let b = s.batch.expect("batch statistics");
    eprintln!(
        "{}: {}/{} | median {:.3} mm {:.3} deg | worst {:.3} mm {:.3} deg | failures {:?}",
        base.name,
        b.successes,
        b.trials,
        b.median_position_error_mm,
        b.median_orientation_error_deg,
        b.worst_position_error_mm,
        b.worst_orientation_error_deg,
        b.failures
    );
    assert_eq!((b.successes, b.trials), (2, 2), "{:?}", b.failures);
    assert!(b.worst_position_error_mm < position_mm, "{b:?}");
    assert!(b.worst_orientation_error_deg < orientation_deg, "{b:?}");
    let csv = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
}

#[test]
fn plug_socket_monte_carlo_trials_succeed() {
    trials_of(FullTaskScenario::plug_socket(), 1001, 2.0, 1.0);
}

/// The paper's Eq. 40 as printed (the mobile camera's desired features taken as constant) on
/// rendered frames fails, and the failure is reported, not absorbed (issue 18, item 5). From the
/// taught poses of plug-socket seed 1 (a tuning seed), the exact derivative (ours) completes
/// co-planar M within 100 periods; with the printed form co-planar M never completes, the arm runs
/// away and the loop stops with a status naming the feature that left the mobile camera (after
/// step 1 of the same seed: 110 mm / 45 deg away at 24.8 s, docs/papers.md). Every command on the
/// way is finite.
#[test]
fn papers_constant_mobile_desired_fails_visibly_on_rendered_frames() {
    use vservo_control::multitask::MobileDesired;
    let run = |desired: MobileDesired, max_steps: usize| {
        let mut s = FullTaskScenario::plug_socket();
        s.multitask.mobile_desired = desired;
        let mut al = at_taught_poses(s, 1);
        let mut switched_at = None;
        for k in 0..max_steps {
            let r = al.step().unwrap();
            assert!(
                r.qdot_rad_s.iter().all(|x| x.is_finite()),
                "{desired:?} step {k}"
            );
            if r.active.len() > 1 {
                switched_at = Some(k);
            }
            if al.stopped.is_some() || switched_at.is_some() {
                break;
            }
        }
        let (dp, dr) = al.relative_error().unwrap();
        eprintln!(
            "{desired:?}: {} steps, co-planar M done at {switched_at:?}, stopped {:?}, {dp:.1?} mm {dr:.1?} deg",
            al.steps, al.stopped
        );
        (switched_at, al.stopped.clone())
    };
    let (ours, stopped) = run(MobileDesired::Moving, 100);
    assert!(
        ours.is_some(),
        "the exact derivative should complete co-planar M"
    );
    assert!(stopped.is_none(), "{stopped:?}");
    let (paper, stopped) = run(MobileDesired::Constant, 800);
    assert!(
        paper.is_none(),
        "the printed Eq. 40 completed co-planar M at {paper:?}"
    );
    let why = stopped.expect("the printed Eq. 40 should end in a stop with a status");
    assert!(why.contains("in the mobile camera"), "{why}");
}
