//! The full plug-socket task (issue 4): step 1 with planning from the paper's initial error, then
//! the multi-task IBVS of step 2 on object features measured in the fixed and the mobile camera.

use vservo::full_task::{run_full_task, FullTaskScenario};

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
    assert!(out.converged, "{}", out.status);
    let names: Vec<&str> = out.switches.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names.len(), 3, "three switches after co-planar: {names:?}");
    assert_eq!(
        names,
        ["co-linear F", "co-point M", "co-point F"],
        "the paper's order"
    );
    // The paper's tolerance (5 mm / 2 deg per axis); the 1 mm / 0.5 deg is not reached
    // yet (about 2 mm axial, 1.2 deg: see the issue note).
    for k in 0..3 {
        assert!(
            out.final_position_error_mm[k].abs() < 5.0,
            "position axis {k}: {:?}",
            out.final_position_error_mm
        );
        assert!(
            out.final_orientation_error_deg[k].abs() < 2.0,
            "orientation axis {k}: {:?}",
            out.final_orientation_error_deg
        );
    }
    for r in &out.step2 {
        assert!(r.limit_margin_rad > 0.0, "joint limit crossed");
    }
}

#[test]
#[ignore]
fn debug_axes() {
    use vservo::full_task::AlignLoop;
    let scenario = FullTaskScenario::plug_socket();
    let lp = vservo::pre_align::PreAlignLoop::new(scenario.step1.clone(), 1).unwrap();
    let mut al = AlignLoop::new(lp, scenario).unwrap();
    for arm in al.world.arms.iter_mut() {
        arm.robot =
            vservo_control::SimRobot::new(arm.robot.chain().clone(), arm.taught_q.clone()).unwrap();
    }
    let (p, s) = al.object_poses().unwrap();
    let m = |r: &nalgebra::UnitQuaternion<f64>| r.to_rotation_matrix().into_inner();
    eprintln!(
        "plug x {} z {}",
        m(&p.rotation).column(0).transpose(),
        m(&p.rotation).column(2).transpose()
    );
    eprintln!(
        "sock x {} z {}",
        m(&s.rotation).column(0).transpose(),
        m(&s.rotation).column(2).transpose()
    );
    eprintln!("rel {:?}", al.relative_error().unwrap());
}
