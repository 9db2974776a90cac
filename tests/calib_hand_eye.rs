//! Hand-eye calibration (OpenCV calibrateHandEye, five methods) on synthetic robot and target
//! poses: noise-free within 1 mm / 0.1 deg for every method, eye-in-hand and eye-to-hand; the
//! result solves A X = X B (checked on the relative motions, independently of OpenCV); degenerate
//! motions and mismatched inputs are clear errors.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vservo::cli::calib::synthetic_hand_eye;
use vservo_calib::opencv::{calibrate_hand_eye, HandEyeMethod, HandEyeSetup};
use vservo_calib::pose_distance;

#[test]
fn noise_free_poses_give_the_transform_for_every_method() {
    for setup in [HandEyeSetup::EyeInHand, HandEyeSetup::EyeToHand] {
        for seed in [1, 2] {
            let d = synthetic_hand_eye(setup, 12, seed, 0.0, 0.0);
            for method in HandEyeMethod::ALL {
                let cal =
                    calibrate_hand_eye(&d.base_from_gripper, &d.cam_from_target, setup, method)
                        .unwrap();
                let (dt, dr) = pose_distance(&cal.mount_from_cam, &d.mount_from_cam);
                assert!(
                    dt < 1e-3 && dr < 0.1,
                    "{setup:?} {method} seed {seed}: {} mm {dr} deg",
                    dt * 1e3
                );
                assert!(cal.target_spread_m < 1e-3 && cal.target_spread_deg < 0.1);
                // A_ij X = X B_ij on every consecutive pair (robot motion A, camera motion B).
                let x = cal.mount_from_cam;
                for i in 0..d.base_from_gripper.len() - 1 {
                    let (a, b) = match setup {
                        HandEyeSetup::EyeInHand => (
                            d.base_from_gripper[i].inverse() * d.base_from_gripper[i + 1],
                            d.cam_from_target[i] * d.cam_from_target[i + 1].inverse(),
                        ),
                        HandEyeSetup::EyeToHand => (
                            d.base_from_gripper[i] * d.base_from_gripper[i + 1].inverse(),
                            d.cam_from_target[i] * d.cam_from_target[i + 1].inverse(),
                        ),
                    };
                    let (et, er) = pose_distance(&(a * x), &(x * b));
                    assert!(et < 1e-3 && er < 0.1, "AX = XB residual {et} m {er} deg");
                }
            }
        }
    }
}

#[test]
fn noise_degrades_gracefully() {
    // 0.5 mm / 0.1 deg on every pose: a few millimetres, a fraction of a degree (table in the note).
    for setup in [HandEyeSetup::EyeInHand, HandEyeSetup::EyeToHand] {
        let d = synthetic_hand_eye(setup, 15, 7, 0.5e-3, 0.1);
        let cal = calibrate_hand_eye(
            &d.base_from_gripper,
            &d.cam_from_target,
            setup,
            HandEyeMethod::Tsai,
        )
        .unwrap();
        let (dt, dr) = pose_distance(&cal.mount_from_cam, &d.mount_from_cam);
        assert!(dt < 6e-3 && dr < 0.6, "{setup:?}: {} mm {dr} deg", dt * 1e3);
    }
}

#[test]
fn degenerate_and_mismatched_inputs_are_errors() {
    // A SCARA-like robot: every gripper pose turned about the base z axis only.
    let poses: Vec<Isometry3<f64>> = (0..8)
        .map(|k| {
            Isometry3::from_parts(
                Translation3::new(0.4 + 0.02 * k as f64, 0.1 * (k % 3) as f64, 0.3),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2 * k as f64),
            )
        })
        .collect();
    let targets = poses.clone();
    for method in HandEyeMethod::ALL {
        let e = calibrate_hand_eye(&poses, &targets, HandEyeSetup::EyeInHand, method)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("degenerate hand-eye motion: all relative rotations are about one axis (0.000, 0.000, 1.000)")
                || e.starts_with("degenerate hand-eye motion: all relative rotations are about one axis (-0.000, -0.000, -1.000)")
                || e.starts_with("degenerate hand-eye motion: all relative rotations are about one axis (0.000, 0.000, -1.000)")
                || e.starts_with("degenerate hand-eye motion: all relative rotations are about one axis (-0.000, -0.000, 1.000)"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
    // Pure translations.
    let shifts: Vec<Isometry3<f64>> = (0..5)
        .map(|k| Isometry3::translation(0.1 * k as f64, 0.0, 0.2))
        .collect();
    let e = calibrate_hand_eye(
        &shifts,
        &shifts,
        HandEyeSetup::EyeToHand,
        HandEyeMethod::Park,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("rotate by less than 2 deg"), "{e}");
    let d = synthetic_hand_eye(HandEyeSetup::EyeInHand, 6, 1, 0.0, 0.0);
    let e = calibrate_hand_eye(
        &d.base_from_gripper,
        &d.cam_from_target[..5],
        HandEyeSetup::EyeInHand,
        HandEyeMethod::Tsai,
    )
    .unwrap_err()
    .to_string();
    assert_eq!(e, "hand-eye poses: 6 robot poses but 5 target poses");
    let e = calibrate_hand_eye(
        &d.base_from_gripper[..2],
        &d.cam_from_target[..2],
        HandEyeSetup::EyeInHand,
        HandEyeMethod::Tsai,
    )
    .unwrap_err()
    .to_string();
    assert_eq!(
        e,
        "degenerate hand-eye motion: 2 robot poses, at least 3 needed"
    );
}
