//! Closed-loop acceptance of the first loop (issue 2): from seeded random starts 30-60 mm /
//! 10-20 deg away from the taught pre-alignment poses, both SDA5F arms servo on features extracted
//! from rendered frames until the feature error is below threshold, and reach the taught pose.

use nalgebra::DVector;
use vservo::tasks::pre_align::scenario::PreAlignScenario;
use vservo::tasks::pre_align::PreAlignLoop;
use vservo_control::Robot;

/// Runs one seeded trial, asserting the joint limits at every step; returns (steps, worst
/// feature error px, worst position error mm, worst orientation error deg, initial offsets).
fn run(seed: u64) -> (usize, f64, f64, f64, Vec<(f64, f64)>) {
    let scenario = PreAlignScenario::builtin();
    let max_steps = scenario.control.max_steps;
    let mut lp = PreAlignLoop::new(scenario, seed).expect("set up the loop");
    let initial: Vec<(f64, f64)> = (0..lp.world.arms.len())
        .map(|i| {
            let (p, r) = lp.world.pose_error(i).unwrap();
            (
                p.iter().map(|x| x * x).sum::<f64>().sqrt(),
                r.iter().map(|x| x * x).sum::<f64>().sqrt(),
            )
        })
        .collect();
    while !lp.converged() {
        assert!(
            lp.step_count() < max_steps,
            "seed {seed}: not converged in {max_steps} steps"
        );
        let rec = lp.step().expect("step");
        for ((arm, robot), a) in lp.ctl.arms.iter().zip(&lp.world.robots).zip(&rec.arms) {
            let q = DVector::from_vec(a.q_rad.clone());
            assert!(
                robot.chain().within_limits(&q),
                "seed {seed}: joint limit crossed at t={}",
                rec.t_s
            );
            assert!(
                a.qdot_rad_s.iter().all(|v| v.is_finite()),
                "non-finite command"
            );
            assert!(
                arm.stopped.is_none(),
                "seed {seed}: arm stopped: {:?}",
                arm.stopped
            );
        }
    }
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (i, arm) in lp.ctl.arms.iter().enumerate() {
        assert_eq!(
            lp.world.robots[i].limit_hits(),
            0,
            "the simulator had to clamp a joint"
        );
        let (p, r) = lp.world.pose_error(i).unwrap();
        worst.0 = worst.0.max(arm.max_error_px());
        worst.1 = worst.1.max(p.iter().fold(0.0f64, |m, x| m.max(x.abs())));
        worst.2 = worst.2.max(r.iter().fold(0.0f64, |m, x| m.max(x.abs())));
    }
    (lp.step_count(), worst.0, worst.1, worst.2, initial)
}

fn check_seeds(seeds: std::ops::Range<u64>) {
    for seed in seeds {
        let (steps, px, mm, deg, initial) = run(seed);
        eprintln!("seed {seed}: {steps} steps, {px:.4} px, {mm:.3} mm, {deg:.3} deg, initial {initial:.1?}");
        for (p, r) in &initial {
            assert!(
                (29.9..=60.1).contains(p) && (9.9..=20.1).contains(r),
                "seed {seed}: start offset {p} mm / {r} deg outside the spec"
            );
        }
        assert!(px < 0.5, "seed {seed}: feature error {px} px");
        assert!(mm < 1.0, "seed {seed}: position error {mm} mm");
        assert!(deg < 0.2, "seed {seed}: orientation error {deg} deg");
    }
}

#[test]
fn ten_seeded_starts_converge_part_1() {
    check_seeds(1..6);
}

#[test]
fn ten_seeded_starts_converge_part_2() {
    check_seeds(6..11);
}

/// A marker pushed out of the image stops its arm with a zero command and a clear status, while
/// the other arm carries on.
#[test]
fn marker_leaving_the_image_stops_the_arm() {
    let mut lp = PreAlignLoop::new(PreAlignScenario::builtin(), 3).unwrap();
    for _ in 0..3 {
        lp.step().unwrap();
    }
    // Someone shoves the right arm: its first joint swings it out of the camera's view.
    let right = lp
        .ctl
        .arms
        .iter()
        .position(|a| a.side == vservo::tasks::pre_align::scenario::Side::Right)
        .unwrap();
    let mut shoved = false;
    for _ in 0..400 {
        let mut v = DVector::zeros(7);
        v[0] = 1.0;
        lp.world.robots[right].command_joint_velocities(&v).unwrap();
        lp.world.robots[right].advance(0.02).unwrap();
        let q = lp.world.robots[right].joint_positions().unwrap();
        let cams = lp.world.markers_cam(right, &q).unwrap();
        if cams.iter().any(|p| {
            lp.world
                .camera
                .project(p)
                .is_none_or(|pr| !lp.world.camera.contains(&pr.pixel, 0.0))
        }) {
            shoved = true;
            break;
        }
    }
    assert!(shoved, "could not push a marker out of the image");
    let rec = lp.step().unwrap();
    let arm = &lp.ctl.arms[right];
    let status = arm.stopped.clone().expect("the arm must be stopped");
    assert!(
        status.contains("lost") && status.contains("right/"),
        "{status}"
    );
    assert!(
        rec.arms[right].qdot_rad_s.iter().all(|v| *v == 0.0),
        "stopped arm got a non-zero command"
    );
    assert!(lp.world.robots[right]
        .last_command()
        .iter()
        .all(|v| *v == 0.0));
    assert!(
        rec.arms[right].s_px.iter().any(|v| v.is_nan()),
        "the lost marker must not be reported as a position"
    );
    // The other arm keeps servoing.
    let left = 1 - right;
    assert!(lp.ctl.arms[left].stopped.is_none());
    assert!(rec.arms[left].qdot_rad_s.iter().any(|v| *v != 0.0));
    // Following steps keep the stopped arm at zero.
    let rec = lp.step().unwrap();
    assert!(rec.arms[right].qdot_rad_s.iter().all(|v| *v == 0.0));
}
