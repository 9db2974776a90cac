//! Stereo calibration (OpenCV stereoCalibrate) of a rendered head camera pair, baseline 0.12 m:
//! the recovered right_from_left against the truth.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::opencv::{
    calibrate_stereo, DetectOptions, GrayView, Pattern, StereoOptions, TargetDetector, ViewInput,
};
use vservo_calib::{pose_distance, Camera, Distortion};
use vservo_datasets::{calibration_poses, render_target, PrintedSheet, TargetRenderOptions};

fn cameras() -> (Camera, Camera) {
    let l = Camera::new(600.0, 598.0, 321.0, 238.0, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.15,
            k2: 0.05,
            p1: 0.0005,
            p2: -0.0004,
            k3: 0.0,
        });
    let r = Camera::new(606.0, 603.0, 317.0, 243.0, 640, 480)
        .unwrap()
        .with_distortion(Distortion {
            k1: -0.17,
            k2: 0.07,
            p1: -0.0003,
            p2: 0.0006,
            k3: 0.0,
        });
    (l, r)
}

/// Right camera 0.12 m to the right of the left one, toed in by 3 deg, slightly rolled.
fn right_from_left() -> Isometry3<f64> {
    let rot = UnitQuaternion::from_euler_angles(
        0.4f64.to_radians(),
        -3.0f64.to_radians(),
        0.6f64.to_radians(),
    );
    // Left-camera origin seen from the right camera: the right camera centre is at +0.12 m x.
    let centre_in_left = Vector3::new(0.12, 0.002, -0.001);
    Isometry3::from_parts(Translation3::from(-(rot * centre_in_left)), rot)
}

#[test]
fn rendered_head_pair_recovers_the_baseline() {
    let (lc, rc) = cameras();
    let layout = Pattern::Chessboard {
        cols: 8,
        rows: 6,
        square_m: 0.03,
    };
    let pattern: Pattern = "chessboard:8x6:0.03".parse().unwrap();
    let truth = right_from_left();
    let [x0, x1, y0, y1] = layout.sheet_m();
    let corners = [
        Point3::new(x0, y0, 0.0),
        Point3::new(x1, y0, 0.0),
        Point3::new(x1, y1, 0.0),
        Point3::new(x0, y1, 0.0),
    ];
    let poses: Vec<Isometry3<f64>> = calibration_poses(&layout, &lc, 40, 11, 8.0)
        .unwrap()
        .into_iter()
        .filter(|p| {
            corners.iter().all(|c| {
                rc.project(&(truth * p * c))
                    .is_some_and(|q| rc.contains(&q.pixel, 8.0))
            })
        })
        .take(14)
        .collect();
    assert!(poses.len() >= 12, "{} poses fit both cameras", poses.len());
    let mut det = TargetDetector::new(pattern, DetectOptions::default()).unwrap();
    let mut render = |cam: &Camera, pose: &Isometry3<f64>, name: String, seed: u64| {
        let opts = TargetRenderOptions {
            noise_sigma_grey: 1.0,
            seed,
            ..TargetRenderOptions::default()
        };
        let img = render_target(&layout, cam, pose, &opts).unwrap();
        let view = GrayView::new(img.width(), img.height(), img.as_raw()).unwrap();
        ViewInput {
            name,
            width_px: img.width(),
            height_px: img.height(),
            detection: det.detect(&view).unwrap(),
        }
    };
    let mut left = Vec::new();
    let mut right = Vec::new();
    for (k, p) in poses.iter().enumerate() {
        left.push(render(&lc, p, format!("left{k:02}.png"), 2 * k as u64));
        right.push(render(
            &rc,
            &(truth * p),
            format!("right{k:02}.png"),
            2 * k as u64 + 1,
        ));
    }
    let cal = calibrate_stereo(
        &left,
        &right,
        &pattern.to_string(),
        &StereoOptions::default(),
    )
    .unwrap();
    let (dt, dr) = pose_distance(&cal.right_from_left, &truth);
    let baseline = cal.right_from_left.inverse().translation.vector.norm();
    println!(
        "stereo: {} pairs, RMS {:.4} px, baseline {:.5} m (truth {:.5}), error {:.3} mm / {:.4} deg",
        cal.pairs.len(),
        cal.rms_px,
        baseline,
        truth.inverse().translation.vector.norm(),
        dt * 1e3,
        dr
    );
    assert!(cal.pairs.len() >= 12);
    assert!(cal.rms_px < 0.1, "RMS {}", cal.rms_px);
    assert!(dt < 1e-3, "translation error {} mm", dt * 1e3);
    assert!(dr < 0.05, "rotation error {dr} deg");
    assert!((cal.left.fx_px / lc.fx_px - 1.0).abs() < 0.003);
    assert!((cal.right.fx_px / rc.fx_px - 1.0).abs() < 0.003);

    // Unpaired inputs are a one-line error.
    let e = calibrate_stereo(&left, &right[..5], "x", &StereoOptions::default())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "stereo views: {} left images but 5 right images (they must pair up)",
            left.len()
        )
    );
}
