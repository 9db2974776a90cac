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

/// A hand-computable scene: a camera `f = 1000 px`, `c = (640, 512)` at the base origin looking
/// along +z (`M = K [I | 0]`), the rod tip at (0, 0, 1) m, its axis `d = (0, 1, 1)/√2` (away and
/// down the image), the end-face points at `±8 mm` along x. The rod pose (end-effector frame: z
/// along the axis, x along the end-face chord) turned by `tilt_rad` about x through the tip and
/// moved by `shift_m`, and its image `(y_v, [y_p1, y_p2])` by [`super::project`].
fn hand_scene(tilt_rad: f64, shift_m: nalgebra::Vector3<f64>) -> (Vector2<f64>, [Vector2<f64>; 2]) {
    use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
    let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 512.0, 0.0, 0.0, 1.0);
    let m = super::projection_matrix(&k, &Isometry3::identity());
    let a = std::f64::consts::FRAC_PI_4 + tilt_rad;
    let z = Vector3::new(0.0, a.cos(), a.sin());
    let x = Vector3::x();
    let rot = Rotation3::from_basis_unchecked(&[x, z.cross(&x), z]);
    let pose = Isometry3::from_parts(
        Translation3::from(Vector3::new(0.0, 0.0, 1.0) + shift_m),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    let img = |f: super::BodyFeature| super::project(&m, &f.homogeneous(&pose)).unwrap();
    let vp = img(super::BodyFeature::direction(Vector3::z()));
    let p = |s: f64| img(super::BodyFeature::point(Vector3::new(s * 0.008, 0.0, 0.0)));
    (vp, [p(-1.0), p(1.0)])
}

/// Eq. 8, the collinearity error and Eq. 9 on the projected rod of [`hand_scene`], against
/// values computed by hand: zero at the aligned configuration; a 5 mm shift along the camera x
/// axis (depth 1 m) moves both contour points by +5 px in u and not the vanishing point; the
/// collinearity error is that shift's component across the desired edge lines, whose direction
/// from `y_vdes = (640, 1512)` to `y_pd = (640 ∓ 8, 512)` is `(∓8, −1000)`; a slide along the
/// rod axis leaves the collinearity error zero; a tilt of the axis towards the optical axis
/// moves the vanishing point up the image (`v = 512 + 1000 cot(45° + α)`).
#[test]
fn errors_of_the_projected_rod_match_hand_computed_values() {
    use nalgebra::Vector3;
    let (vp, pts) = hand_scene(0.0, Vector3::zeros());
    // the desired features, by hand
    assert!((vp - Vector2::new(640.0, 1512.0)).norm() < 1e-9, "{vp}");
    assert!((pts[0] - Vector2::new(632.0, 512.0)).norm() < 1e-9);
    assert!((pts[1] - Vector2::new(648.0, 512.0)).norm() < 1e-9);
    let t = AlignmentTargets {
        vanishing_px: vp,
        contour_px: pts,
    };
    // aligned: every error is zero
    for i in 0..2 {
        assert!(collinearity_error(&pts[i], i, &t).norm() < 1e-12);
        assert!(longitudinal_error(&pts[i], i, &t).norm() < 1e-12);
    }
    assert!(vanishing_error(&vp, &t).norm() < 1e-12);
    // 5 mm along the camera's x axis at 1 m depth: +5 px in u for both points
    let (vp2, moved) = hand_scene(0.0, Vector3::new(0.005, 0.0, 0.0));
    assert!(vanishing_error(&vp2, &t).norm() < 1e-9);
    for (i, s) in [(0, -1.0), (1, 1.0)] {
        let l = longitudinal_error(&moved[i], i, &t);
        assert!(
            (l - Vector2::new(5.0, 0.0)).norm() < 1e-9,
            "Eq. 9, point {i}: {l}"
        );
        // across the line of direction (∓8, −1000) (normalised; its sign does not matter), by hand
        let d = Vector2::new(-s * 8.0, 1000.0) / (64.0f64 + 1e6).sqrt();
        let expected = Vector2::new(5.0, 0.0) - d * (5.0 * d.x);
        let e = collinearity_error(&moved[i], i, &t);
        assert!((e - expected).norm() < 1e-9, "point {i}: {e} vs {expected}");
        assert!(e.x > 4.99 && e.x < 5.0, "sign and size: {e}");
    }
    // sliding 20 mm along the axis: on the desired lines (no collinearity error), but a
    // longitudinal error that points along them, away from the vanishing point for a slide
    // towards the camera side of the tip
    let d = Vector3::new(0.0, 1.0, 1.0).normalize();
    let (_, slid) = hand_scene(0.0, -d * 0.02);
    for i in 0..2 {
        assert!(collinearity_error(&slid[i], i, &t).norm() < 1e-9);
        let l = longitudinal_error(&slid[i], i, &t);
        assert!(
            l.norm() > 1.0 && l.dot(&(t.vanishing_px - t.contour_px[i])) < 0.0,
            "{l}"
        );
    }
    // a tilt α about x through the tip: the vanishing point moves to v = 512 + 1000 cot(45° + α)
    let alpha = 0.01;
    let (vp3, _) = hand_scene(alpha, Vector3::zeros());
    let v_expected = 512.0 + 1000.0 / (std::f64::consts::FRAC_PI_4 + alpha).tan();
    let e = vanishing_error(&vp3, &t);
    assert!(
        e.x.abs() < 1e-9 && (e.y - (v_expected - 1512.0)).abs() < 1e-9,
        "{e}"
    );
    assert!(
        e.y < -15.0,
        "tilted towards the optical axis: the vanishing point goes up: {e}"
    );
}
