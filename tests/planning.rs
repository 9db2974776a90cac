//! Visual path planning in the loop (issue 3): the plug-socket start of section 6.2 of
//! dual-arm-multicamera-ibvs, servoed on rendered frames along the planned image trajectories.

use nalgebra::{DVector, Isometry3};
use vservo::tasks::pre_align::episode::run_trial;
use vservo::tasks::pre_align::scenario::{PreAlignScenario, Side};
use vservo::tasks::pre_align::PreAlignLoop;

/// Plug / socket frames (terminal points on the tool axes) in the camera frame at joints `qs`.
fn objects(lp: &PreAlignLoop, qs: &[DVector<f64>]) -> (Isometry3<f64>, Isometry3<f64>) {
    let spec = lp.ctl.scenario.start.relative_error.clone().unwrap();
    let get = |side: Side, d: f64| {
        let i = lp.ctl.arms.iter().position(|a| a.side == side).unwrap();
        lp.world.cam_from_base
            * lp.world.robots[i].chain().forward(&qs[i]).unwrap()
            * Isometry3::translation(0.0, 0.0, d)
    };
    (
        get(Side::Right, spec.plug_terminal_m),
        get(Side::Left, spec.socket_terminal_m),
    )
}

#[test]
fn start_has_the_papers_relative_error() {
    let lp = PreAlignLoop::new(PreAlignScenario::plug_socket(), 1).unwrap();
    let q0 = lp.joint_positions().unwrap();
    let q1: Vec<_> = lp.ctl.arms.iter().map(|a| a.taught_q.clone()).collect();
    let (p0, s0) = objects(&lp, &q0);
    let (p1, s1) = objects(&lp, &q1);
    let dp = ((p0.translation.vector - s0.translation.vector)
        - (p1.translation.vector - s1.translation.vector))
        * 1000.0;
    let r_err =
        (p0.rotation * s0.rotation.inverse()) * (p1.rotation * s1.rotation.inverse()).inverse();
    let (r, p, y) = r_err.euler_angles();
    let want_p = [81.2, 280.6, -74.3];
    let want_r = [44.3, -86.2, -0.9];
    for k in 0..3 {
        assert!(
            (dp[k] - want_p[k]).abs() < 1e-3,
            "position error axis {k}: {} mm",
            dp[k]
        );
    }
    for (k, got) in [r, p, y].iter().enumerate() {
        assert!(
            (got.to_degrees() - want_r[k]).abs() < 1e-3,
            "orientation error axis {k}: {} deg",
            got.to_degrees()
        );
    }
    // All 8 markers are seen at the start.
    for arm in &lp.ctl.arms {
        assert!(
            arm.current_px.iter().all(|p| p.is_some()),
            "{} arm: marker not seen",
            arm.side.name()
        );
    }
}

#[test]
fn planned_run_from_the_papers_error_keeps_features_in_view_and_converges() {
    let scenario = PreAlignScenario::plug_socket();
    let mut lp = PreAlignLoop::new(scenario.clone(), 1).unwrap();
    let plan = lp.ctl.plan.clone().expect("planning is on");
    assert_eq!(
        plan.waypoints.len(),
        51,
        "50 intermediate waypoints + the start"
    );
    while !lp.converged() {
        assert!(
            lp.step_count() < scenario.control.max_steps,
            "not converged"
        );
        let rec = lp.step().unwrap();
        for ((arm, robot), a) in lp.ctl.arms.iter().zip(&lp.world.robots).zip(&rec.arms) {
            assert!(arm.stopped.is_none(), "{:?}", arm.stopped);
            assert!(
                robot
                    .chain()
                    .within_limits(&DVector::from_vec(a.q_rad.clone())),
                "joint limit crossed"
            );
            assert!(
                a.border_margin_px > 10.0,
                "{} arm: a marker {} px from the border at t={}",
                arm.side.name(),
                a.border_margin_px,
                rec.t_s
            );
        }
    }
    let plan = lp.ctl.plan.as_ref().unwrap();
    // The loop starts on waypoint 1 and ends on waypoint 50 (the desired features): 49 switches.
    assert_eq!(plan.index, 50);
    assert_eq!(plan.switches.len(), 49, "every waypoint was visited");
    let worst_switch = plan
        .switches
        .iter()
        .map(|s| s.max_error_px)
        .fold(0.0, f64::max);
    assert!(
        worst_switch < 2.0,
        "error at a waypoint switch {worst_switch} px"
    );
    for (arm, robot) in lp.ctl.arms.iter().zip(&lp.world.robots) {
        assert!(
            arm.max_error_px() < 1.0,
            "{} arm final error {}",
            arm.side.name(),
            arm.max_error_px()
        );
        assert_eq!(robot.limit_hits(), 0);
    }
}

/// The comparison without planning: the summary has no planning section, and seed 1 (measured
/// 2026-12-22: converged in 47 steps, the markers at least 57.6 px inside the image) converges
/// with every marker kept in view.
#[test]
fn unplanned_comparison_is_reported() {
    let mut scenario = PreAlignScenario::plug_socket();
    scenario.control.planning.enabled = false;
    let out = run_trial(&scenario, 1, None).unwrap();
    let s = &out.summary;
    assert!(s.details.planning.is_none());
    assert!(s.converged, "status {}", s.status);
    assert!(s.status.is_ok(), "status {}", s.status);
    assert!(
        s.details.min_border_margin_px > 20.0,
        "a marker came within {:.1} px of the border",
        s.details.min_border_margin_px
    );
    eprintln!(
        "unplanned plug-socket: converged={} steps={} margin={:.1}px status={}",
        s.converged, s.steps, s.details.min_border_margin_px, s.status
    );
}
