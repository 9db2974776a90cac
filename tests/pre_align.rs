//! Step 1 (pre-alignment) robustness: IK continuation of the starts (joint-limit saturation is
//! tested in control/src/law/saturated.rs),
//! marker acceptance from the predicted marker images and servoing while a marker is hidden.
//! Seeded trials of the plug-socket Monte-Carlo run (`vservo demo plug-socket --trials`).

use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use vservo::tasks::full_task::trials::{trial_scenario, RobustnessSpec};
use vservo::tasks::full_task::FullTaskScenario;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::{ik_by_continuation, PreAlignLoop};
use vservo_control::sda5f;

/// Step 1 of the plug-socket Monte-Carlo trials, on a world that is its drawings (no joint-zero
/// or link-length error, `world_error` off): the tests below are about what seeds 29 and 95 do
/// there (a plate seen at 74 deg, a marker hidden by the socket) and about predictions from the
/// exact models; with the built-in's kinematic errors seed 95 no longer hides the marker.
fn trial_step1() -> PreAlignScenario {
    let mut s = trial_scenario(&FullTaskScenario::plug_socket(), &RobustnessSpec::default()).step1;
    s.world_error = Default::default();
    s
}

#[test]
fn ik_continuation_reaches_the_target_on_the_taught_branch() {
    let chain = sda5f::left_arm(0.0);
    let taught_q = DVector::from_vec(vec![0.05, -0.66, 0.73, -0.75, 2.56, 1.28, 1.04]);
    let taught = chain.forward(&taught_q).unwrap();
    let target = Isometry3::from_parts(
        Translation3::from(taught.translation.vector + Vector3::new(-0.03, -0.05, 0.03)),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.3, -0.2)) * taught.rotation,
    );
    let q = ik_by_continuation(&chain, &taught, &taught_q, &target).unwrap();
    let reached = chain.forward(&q).unwrap();
    assert!((reached.translation.vector - target.translation.vector).norm() < 1e-6);
    assert!((reached.rotation * target.rotation.inverse()).angle() < 1e-6);
    assert!(chain.within_limits(&q));
    // On the taught branch: no joint half a turn away from the taught one.
    assert!((&q - &taught_q).amax() < 1.5, "{q}");
}

/// Seed 29 of the trials starts with the left plate seen at about 74 deg: its markers are
/// ellipses of axis ratio 0.27. A fixed circularity limit of 0.3 lost one in the first frame;
/// the predicted-image limits accept them, and the loop starts with every marker tracked.
#[test]
fn tilted_markers_are_ellipses_not_failures() {
    let mut fixed = trial_step1();
    fixed.control.marker_acceptance = None;
    let lp = PreAlignLoop::new(fixed, 29).unwrap();
    let stop = lp.ctl.arms[0]
        .stopped
        .clone()
        .expect("fixed limits lose a tilted marker");
    assert!(stop.contains("circularity"), "{stop}");

    let lp = PreAlignLoop::new(trial_step1(), 29).unwrap();
    for a in &lp.ctl.arms {
        assert!(a.stopped.is_none(), "{:?}", a.stopped);
        assert!(a.current_px.iter().all(|c| c.is_some()));
    }
    let expected = lp
        .ctl
        .expected_marker_images(0, &lp.joint_positions().unwrap()[0])
        .unwrap();
    let ratio = expected.iter().map(|e| e.2).fold(1.0, f64::min);
    assert!(ratio < 0.35, "predicted axis ratio {ratio}");
}

/// Seed 95: the socket hides a plug marker about 1 s into the run. The hidden marker is reported
/// lost (its feature is `None`), the arm keeps servoing on three markers, the marker is found
/// again when it reappears, and the run converges with all four; with `min_tracked_markers = 4`
/// the same run stops the arm with the marker named.
#[test]
fn a_hidden_marker_is_reported_lost_while_the_arm_servoes_on_three() {
    // (steps with the marker hidden, steps with it found again after that, stop, converged)
    let run = |min_tracked: usize, max_steps: usize| {
        let mut s = trial_step1();
        s.control.min_tracked_markers = min_tracked;
        let mut lp = PreAlignLoop::new(s, 95).unwrap();
        let (mut hidden_steps, mut found_again) = (0, 0);
        for _ in 0..max_steps {
            lp.step().unwrap();
            let hidden = lp.ctl.arms[1].current_px.iter().any(|c| c.is_none());
            if hidden && lp.ctl.arms[1].stopped.is_none() {
                hidden_steps += 1;
            } else if !hidden && hidden_steps > 0 {
                found_again += 1;
            }
            if lp.ctl.arms.iter().any(|a| a.stopped.is_some()) || lp.converged() {
                break;
            }
        }
        (
            hidden_steps,
            found_again,
            lp.ctl.arms[1].stopped.clone(),
            lp.converged(),
        )
    };
    let (hidden, found_again, stopped, converged) = run(3, 600);
    assert!(stopped.is_none(), "{stopped:?}");
    assert!(hidden > 0, "the marker was never hidden");
    assert!(found_again > 0, "the hidden marker was never found again");
    assert!(
        converged,
        "the run did not converge after the marker came back"
    );
    let (_, _, stopped, _) = run(4, 60);
    let s = stopped.expect("with 4 markers required the arm stops");
    assert!(s.starts_with("marker right/0 lost"), "{s}");
}

/// The predicted marker images (area `π r² fx fy cos θ / (d² cos³ α)`, axis ratio `cos θ`)
/// against the blobs measured in the rendered first frame of a tilted start (exact camera model).
#[test]
fn predicted_marker_images_match_the_rendered_blobs() {
    let mut s = trial_step1();
    s.calibration_error = None;
    s.measurement_noise_px = 0.0;
    let lp = PreAlignLoop::new(s, 29).unwrap();
    let qs = lp.joint_positions().unwrap();
    let frame = lp.world.render_at(&qs, 0).unwrap();
    let mut checked = 0;
    for (i, arm) in lp.ctl.arms.iter().enumerate() {
        let expected = lp.ctl.expected_marker_images(i, &qs[i]).unwrap();
        let seeds: Vec<_> = arm.current_px.iter().map(|c| c.unwrap()).collect();
        let mut tracker = arm.tracker.clone();
        let found = tracker.init_from_seeds(&frame, &seeds).unwrap();
        for (m, (px, area, ratio)) in found.iter().zip(&expected) {
            let b = m.tracked().expect("every marker is tracked");
            let px = px.unwrap();
            assert!(
                b.centroid.distance_px(&px) < 3.0,
                "{:?} vs {px:?}",
                b.centroid
            );
            // The segmented area is the anti-aliased disc plus its boundary pixels (10-30 %).
            let rel = b.area_px / area;
            assert!((0.8..1.4).contains(&rel), "area {} vs {area}", b.area_px);
            assert!(
                (b.circularity - ratio).abs() < 0.05,
                "{} vs {ratio}",
                b.circularity
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 8);
}
