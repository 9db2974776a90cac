//! Unit tests of the image errors of the three phases: Eq. 8 (the vanishing point), the
//! collinearity error of section IV-A-2, Eq. 9 (the contour points) and the width error; and of
//! one estimator's update law (Eq. 15) on its own.

use nalgebra::Vector2;

use super::servo::{
    collinearity_error, longitudinal_error, vanishing_error, width_error, AlignmentTargets,
};

/// Desired vanishing point above the image, desired contour points below it on two edge lines
/// that meet there.
fn targets() -> AlignmentTargets {
    AlignmentTargets {
        vanishing_px: Vector2::new(640.0, -2000.0),
        contour_px: [Vector2::new(600.0, 700.0), Vector2::new(690.0, 705.0)],
    }
}

/// Unit direction of desired edge line `i` (from the vanishing point to its contour point) and
/// a unit normal of it.
fn line(i: usize) -> (Vector2<f64>, Vector2<f64>) {
    let t = targets();
    let d = (t.contour_px[i] - t.vanishing_px).normalize();
    (d, Vector2::new(-d.y, d.x))
}

#[test]
fn vanishing_error_is_the_difference_to_the_desired_vanishing_point() {
    let t = targets();
    let e = vanishing_error(&Vector2::new(650.0, -1990.0), &t);
    assert_eq!(e, Vector2::new(10.0, 10.0));
    assert_eq!(vanishing_error(&t.vanishing_px, &t), Vector2::zeros());
}

#[test]
fn collinearity_error_is_the_offset_across_the_desired_edge_line() {
    let t = targets();
    for i in 0..2 {
        let (d, n) = line(i);
        // On the desired line, anywhere along it: no collinearity error, but a longitudinal one.
        for s in [-50.0, 0.0, 30.0, 400.0] {
            let y = t.contour_px[i] + d * s;
            let e = collinearity_error(&y, i, &t);
            assert!(e.norm() < 1e-9, "line {i}, s {s}: {e}");
            let l = longitudinal_error(&y, i, &t);
            assert!((l - d * s).norm() < 1e-9, "line {i}, s {s}: {l}");
        }
        // Off the line by h along its normal, and slid along it by s: the error is h n, whatever s.
        for (h, s) in [(3.0, 0.0), (-2.5, 40.0), (0.7, -120.0)] {
            let y = t.contour_px[i] + n * h + d * s;
            let e = collinearity_error(&y, i, &t);
            assert!((e - n * h).norm() < 1e-9, "line {i}: {e} vs {}", n * h);
            assert!(e.dot(&d).abs() < 1e-9);
            // Eq. 9 is the whole difference.
            let l = longitudinal_error(&y, i, &t);
            assert!((l - (n * h + d * s)).norm() < 1e-9);
        }
    }
}

#[test]
fn collinearity_error_falls_back_to_the_difference_on_a_degenerate_line() {
    let mut t = targets();
    t.contour_px[1] = t.vanishing_px;
    let y = t.vanishing_px + Vector2::new(2.0, -1.0);
    assert_eq!(collinearity_error(&y, 1, &t), Vector2::new(2.0, -1.0));
}

#[test]
fn width_error_measures_the_spread_across_the_desired_edges_only() {
    let t = targets();
    let (d0, n0) = line(0);
    let (d1, mut n1) = line(1);
    // The normals of both lines point the same way (as `width_error` orients them).
    if n1.dot(&n0) < 0.0 {
        n1 = -n1;
    }
    // Sliding both points along their own desired lines changes nothing.
    let slid = [t.contour_px[0] + d0 * 25.0, t.contour_px[1] + d1 * -40.0];
    assert!(width_error(&slid, &t).abs() < 1e-9);
    // Both moved across their edges by the same amount in the same sense: no change in width.
    let shifted = [t.contour_px[0] + n0 * 2.0, t.contour_px[1] + n1 * 2.0];
    assert!(width_error(&shifted, &t).abs() < 1e-9);
    // Moved apart by h each, against each other: the width error is 2h (sign: point 1 along n,
    // point 2 against it).
    let h = 1.5;
    let apart = [t.contour_px[0] + n0 * h, t.contour_px[1] - n1 * h];
    assert!((width_error(&apart, &t) - 2.0 * h).abs() < 1e-9);
    // A degenerate desired line gives NaN, not a number that looks valid.
    let mut bad = t;
    bad.contour_px[0] = bad.vanishing_px;
    assert!(width_error(&t.contour_px, &bad).is_nan());
}

/// A point on the end effector seen by a camera 1.2 m away, at a few poses: the true `M` and the
/// samples `(pose, y)` it makes.
fn point_samples() -> (
    nalgebra::Matrix3x4<f64>,
    super::BodyFeature,
    Vec<(nalgebra::Isometry3<f64>, Vector2<f64>)>,
) {
    use nalgebra::{Isometry3, Matrix3, Vector3};
    let k = Matrix3::new(1200.0, 0.0, 640.0, 0.0, 1200.0, 512.0, 0.0, 0.0, 1.0);
    let cam_from_base = Isometry3::new(
        Vector3::new(0.05, -0.02, 1.2),
        Vector3::new(0.1, -0.2, 0.05),
    );
    let m = super::projection_matrix(&k, &cam_from_base);
    let f = super::BodyFeature::point(Vector3::new(0.02, 0.0, 0.15));
    let poses: Vec<Isometry3<f64>> = (0..8)
        .map(|j| {
            let a = j as f64;
            Isometry3::new(
                Vector3::new(
                    0.1 * (a * 0.7).sin(),
                    0.08 * (a * 1.3).cos(),
                    0.05 * (a * 0.4).sin(),
                ),
                Vector3::new(
                    0.3 * (a * 0.9).sin(),
                    0.2 * (a * 0.5).cos(),
                    0.25 * (a * 1.7).sin(),
                ),
            )
        })
        .collect();
    let samples = poses
        .into_iter()
        .map(|p| (p, super::project(&m, &f.homogeneous(&p)).unwrap()))
        .collect();
    (m, f, samples)
}

/// At the true parameters, with the image at its goal and the arm at rest, Eq. 15 leaves the
/// estimate where it is (the stored samples' errors are zero).
#[test]
fn the_true_parameters_are_a_fixed_point_of_the_update() {
    let (m, f, samples) = point_samples();
    let mut est = super::FeatureEstimator::new(f, &m, 10, 8).unwrap();
    for (p, y) in &samples {
        est.record(p, y);
    }
    assert!(est.window_errors().iter().all(|e| e.norm() < 1e-9));
    let gains = super::FeatureGains {
        k1: 1e-6,
        k2: 1.0,
        k3: 1e-4,
    };
    let (p, y) = samples[3];
    let before = est.theta().clone();
    est.update(
        &p,
        &y,
        &Vector2::zeros(),
        &nalgebra::Vector6::zeros(),
        &gains,
        0.01,
    )
    .unwrap();
    assert!((est.theta() - before).norm() < 1e-12);
}

/// From a wrong estimate, the window term of Eq. 15 alone (arm at rest, no image error) drives
/// the stored samples' errors down, step after step, and the parameter error with them.
#[test]
fn the_window_term_reduces_the_stored_errors_and_the_parameter_error() {
    let (m, f, samples) = point_samples();
    let mut m0 = m;
    m0[(0, 0)] *= 1.1;
    m0[(1, 3)] += 40.0;
    m0[(2, 1)] += 0.02;
    let mut est = super::FeatureEstimator::new(f, &m0, 10, 8).unwrap();
    for (p, y) in &samples {
        est.record(p, y);
    }
    let sq = |est: &super::FeatureEstimator| -> f64 {
        est.window_errors().iter().map(|e| e.norm_squared()).sum()
    };
    let gains = super::FeatureGains {
        k1: 1e-6,
        k2: 1.0,
        k3: 100.0,
    };
    let (p, y) = samples[0];
    let (mut last_sq, mut last_par) = (sq(&est), est.relative_parameter_error(&m).unwrap());
    assert!(last_sq > 1.0 && last_par > 0.01);
    let (first_sq, first_par) = (last_sq, last_par);
    for _ in 0..50 {
        est.update(
            &p,
            &y,
            &Vector2::zeros(),
            &nalgebra::Vector6::zeros(),
            &gains,
            0.05,
        )
        .unwrap();
        let (now_sq, now_par) = (sq(&est), est.relative_parameter_error(&m).unwrap());
        assert!(
            now_sq <= last_sq * (1.0 + 1e-12),
            "{now_sq} after {last_sq}"
        );
        (last_sq, last_par) = (now_sq, now_par);
    }
    eprintln!("window errors {first_sq:.3e} -> {last_sq:.3e} px², parameter error {first_par:.4} -> {last_par:.4}");
    assert!(last_sq < first_sq * 1e-3, "{last_sq} vs {first_sq}");
    // Measured: 1.4e4 -> 2.1 px² (m·px scale of Eq. 14) in 50 steps; the parameter error goes
    // down more slowly (0.064 -> 0.051): eight poses within 0.1 m / 0.3 rad at 1.2 m determine
    // some directions of θ poorly, which is why the paper asks for excitation.
    assert!(last_par < first_par, "{last_par} vs {first_par}");
}
