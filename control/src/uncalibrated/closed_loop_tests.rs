//! Closed loops on projected points (no images): the rod of section V seen by the paper's
//! camera, the end effector (a tool centre point at the rod tip) moved by the commanded twist.

use nalgebra::{
    DVector, Isometry3, Matrix3, Matrix3x4, Rotation3, Translation3, UnitQuaternion, Vector2,
    Vector3, Vector6,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

const ROD_RADIUS_M: f64 = 0.008;

fn k_matrix(f: f64, fy: f64, cx: f64, cy: f64) -> Matrix3<f64> {
    Matrix3::new(f, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
}

/// The camera at the base origin looking along +y, tilted up by 20° (as `datasets::rod`).
fn cam_from_base() -> Isometry3<f64> {
    let t = 20f64.to_radians();
    let z = Vector3::new(0.0, t.cos(), t.sin());
    let x = Vector3::x();
    let y = z.cross(&x);
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z])),
    )
    .inverse()
}

struct Setup {
    m_true: Matrix3x4<f64>,
    rod: RodModel,
    desired: Isometry3<f64>,
}

/// The desired end-effector pose. The end-effector frame is the tool centre point at the rod
/// tip (as a KUKA TCP): z along the rod axis, away from the camera, x along the end face chord.
/// The tip at (0.25, 0.2, 1.1) m in the camera, the axis going up, left and away, perpendicular
/// to the viewing ray of the tip. (With the frame at the flange, 1.5 m up the rod, the attitude
/// phase swings the tip by tens of mm, partly along the weakly observable viewing ray.)
fn setup() -> Setup {
    let c = cam_from_base();
    let tip_cam = Vector3::new(0.25, 0.2, 1.1);
    let ray = tip_cam.normalize();
    let a = Vector3::new(-0.35, -0.27, 0.2);
    let d_cam = (a - ray * ray.dot(&a)).normalize();
    let e2_cam = d_cam.cross(&ray).normalize();
    let base_from_cam = c.inverse();
    let tip = base_from_cam * nalgebra::Point3::from(tip_cam);
    let z = base_from_cam.rotation * d_cam;
    let x = base_from_cam.rotation * e2_cam;
    let y = z.cross(&x);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    let desired = Isometry3::from_parts(Translation3::from(tip.coords), rot);
    let rod = RodModel {
        axis_ee: Vector3::z(),
        points_ee: [Vector3::x() * ROD_RADIUS_M, -Vector3::x() * ROD_RADIUS_M],
    };
    Setup {
        m_true: projection_matrix(&k_matrix(3125.0, 3125.0, 1295.5, 1023.5), &c),
        rod,
        desired,
    }
}

/// The coarse calibration: intrinsics off by up to 10 %, pose by up to 20 mm / 3°.
fn coarse_m(rng: &mut ChaCha8Rng) -> Matrix3x4<f64> {
    let mut s = || 1.0 + rng.gen_range(-0.1..0.1);
    let k = k_matrix(3125.0 * s(), 3125.0 * s(), 1295.5 * s(), 1023.5 * s());
    let dir = Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    )
    .normalize();
    let axis = Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    )
    .normalize();
    let err = Isometry3::from_parts(
        Translation3::from(dir * 0.02),
        UnitQuaternion::from_scaled_axis(axis * 3f64.to_radians()),
    );
    projection_matrix(&k, &(err * cam_from_base()))
}

fn image(s: &Setup, pose: &Isometry3<f64>) -> RodImage {
    let f = |b: BodyFeature| project(&s.m_true, &b.homogeneous(pose)).unwrap();
    RodImage {
        vanishing_px: Some(f(BodyFeature::direction(s.rod.axis_ee))),
        edge_angle_rad: 0.01,
        contour_px: [
            f(BodyFeature::point(s.rod.points_ee[0])),
            f(BodyFeature::point(s.rod.points_ee[1])),
        ],
    }
}

fn targets(s: &Setup) -> AlignmentTargets {
    let i = image(s, &s.desired);
    AlignmentTargets {
        vanishing_px: i.vanishing_px.unwrap(),
        contour_px: i.contour_px,
    }
}

/// The start: the desired pose with the tip moved by `dp` and the rod turned by `angle_deg`
/// about an axis through the tip. The component of `dp` along the viewing ray of the tip is
/// replaced by 2 mm: that translation only changes the 42 px width of the rod image (about
/// 38 px/m), so the transpose-Jacobian law of Eq. 12 corrects it thousands of times more
/// slowly than the other directions (see the issue note).
fn start(s: &Setup, dp: Vector3<f64>, axis: Vector3<f64>, angle_deg: f64) -> Isometry3<f64> {
    let tip = s.desired * nalgebra::Point3::origin();
    let ray = (tip.coords - cam_from_base().inverse().translation.vector).normalize();
    let dp = dp - ray * ray.dot(&dp) + ray * 0.002;
    let rot = UnitQuaternion::from_scaled_axis(axis.normalize() * angle_deg.to_radians());
    let about_tip = Translation3::from(tip.coords + dp) * rot * Translation3::from(-tip.coords);
    about_tip * s.desired
}

fn integrate(pose: &Isometry3<f64>, twist: &Vector6<f64>, dt: f64) -> Isometry3<f64> {
    let v = Vector3::new(twist[0], twist[1], twist[2]);
    let w = Vector3::new(twist[3], twist[4], twist[5]);
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + v * dt),
        UnitQuaternion::from_scaled_axis(w * dt) * pose.rotation,
    )
}

/// The paper's gains and thresholds except `threshold_transl` = 0.5 px instead of 0.1: the last
/// tenth of a pixel of the collinearity error is the weakly observable depth mode (the image
/// width of the rod), which the transpose law corrects only over minutes.
fn test_config() -> UncalibratedConfig {
    UncalibratedConfig {
        threshold_transl_px: 0.5,
        ..UncalibratedConfig::default()
    }
}

struct Run {
    status: ServoStatus,
    t_s: f64,
    switches: Vec<(AlignmentPhase, f64)>,
    worst_v_increase: f64,
    v_first_last: Vec<(AlignmentPhase, f64, f64)>,
    samples: Vec<(Isometry3<f64>, [Vector2<f64>; 2])>,
    servo: UncalibratedServo,
    final_pose: Isometry3<f64>,
}

fn run(
    s: &Setup,
    m0: &Matrix3x4<f64>,
    adapt: bool,
    pose0: Isometry3<f64>,
    dt: f64,
    max_steps: usize,
) -> Run {
    run_cfg(test_config(), s, m0, adapt, pose0, dt, max_steps)
}

fn run_cfg(
    cfg: UncalibratedConfig,
    s: &Setup,
    m0: &Matrix3x4<f64>,
    adapt: bool,
    pose0: Isometry3<f64>,
    dt: f64,
    max_steps: usize,
) -> Run {
    run_given(cfg, s, &s.rod, m0, adapt, pose0, dt, max_steps)
}

/// [`run_cfg`] with the servo given the rod model `rod_given` (the images are of `s.rod`, the
/// true one; V of Eq. 16 is evaluated with the true camera and rod).
#[allow(clippy::too_many_arguments)]
fn run_given(
    cfg: UncalibratedConfig,
    s: &Setup,
    rod_given: &RodModel,
    m0: &Matrix3x4<f64>,
    adapt: bool,
    pose0: Isometry3<f64>,
    dt: f64,
    max_steps: usize,
) -> Run {
    let mut servo = UncalibratedServo::new(cfg, m0, rod_given, targets(s)).unwrap();
    let mut pose = pose0;
    let mut switches = Vec::new();
    let mut worst = 0.0f64;
    let mut v_prev: Option<(AlignmentPhase, f64)> = None;
    let mut v_first_last: Vec<(AlignmentPhase, f64, f64)> = Vec::new();
    let mut samples = Vec::new();
    let mut status = ServoStatus::Running;
    let mut t = 0.0;
    for _ in 0..max_steps {
        let img = image(s, &pose);
        let step = servo.step(&pose, Ok(&img));
        assert!(step.twist.iter().all(|v| v.is_finite()));
        if step.switched {
            switches.push((step.phase, t));
            v_prev = None;
        }
        status = step.status.clone();
        if std::env::var("UNCAL_TRACE").is_ok() && ((t / dt).round() as usize).is_multiple_of(100) {
            eprintln!(
                "t {t:.2} {:?} vp {:?} coll {:.3} long {:.3} twist {:.2e}",
                step.phase,
                step.vanishing_error_px,
                step.collinearity_error_px,
                step.longitudinal_error_px,
                step.twist.norm()
            );
        }
        if status != ServoStatus::Running {
            break;
        }
        let v = servo
            .lyapunov_true(step.phase, &s.m_true, &s.rod, &pose, &img)
            .unwrap();
        if let Some((ph, vp)) = v_prev {
            if ph == step.phase {
                worst = worst.max((v - vp) / vp.max(1e-300));
            }
        }
        match v_first_last.last_mut() {
            Some(e) if e.0 == step.phase => e.2 = v,
            _ => v_first_last.push((step.phase, v, v)),
        }
        v_prev = Some((step.phase, v));
        samples.push((pose, img.contour_px));
        if adapt {
            servo.update(&step.twist, dt).unwrap();
        }
        pose = integrate(&pose, &step.twist, dt);
        t += dt;
    }
    Run {
        status,
        t_s: t,
        switches,
        worst_v_increase: worst,
        v_first_last,
        samples,
        servo,
        final_pose: pose,
    }
}

fn tip_error_mm(s: &Setup, pose: &Isometry3<f64>) -> f64 {
    let tip = |p: &Isometry3<f64>| p * nalgebra::Point3::origin();
    (tip(pose) - tip(&s.desired)).norm() * 1e3
}

#[test]
fn exact_parameters_converge_through_the_three_phases() {
    let s = setup();
    let pose0 = start(
        &s,
        Vector3::new(0.03, -0.02, 0.015),
        Vector3::new(1.0, 2.0, -0.5),
        1.5,
    );
    let r = run(&s, &s.m_true, false, pose0, 0.01, 4000);
    eprintln!(
        "exact: {:?} after {:.2} s, switches {:?}, tip error {:.3} mm",
        r.status,
        r.t_s,
        r.switches,
        tip_error_mm(&s, &r.final_pose)
    );
    assert_eq!(r.status, ServoStatus::Aligned);
    let phases: Vec<AlignmentPhase> = r.switches.iter().map(|p| p.0).collect();
    assert_eq!(
        phases,
        [
            AlignmentPhase::Collinearity,
            AlignmentPhase::Longitudinal,
            AlignmentPhase::Aligned
        ]
    );
    assert!(tip_error_mm(&s, &r.final_pose) < 3.0);
}

#[test]
fn adaptive_law_converges_with_v_non_increasing_and_estimation_error_decreasing() {
    let s = setup();
    let mut rng = ChaCha8Rng::seed_from_u64(606);
    for trial in 0..3 {
        let m0 = coarse_m(&mut rng);
        let dp = Vector3::new(
            rng.gen_range(-0.04..0.04),
            rng.gen_range(-0.04..0.04),
            rng.gen_range(-0.04..0.04),
        );
        let axis = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let pose0 = start(&s, dp, axis, rng.gen_range(0.5..2.0));
        let dt = 0.005;
        let r = run(&s, &m0, true, pose0, dt, 8000);
        eprintln!(
            "trial {trial}: {:?} after {:.2} s, switches {:?}, worst relative V increase per step {:.2e}, V per phase {:?}, tip error {:.3} mm",
            r.status, r.t_s, r.switches, r.worst_v_increase, r.v_first_last, tip_error_mm(&s, &r.final_pose)
        );
        assert_eq!(r.status, ServoStatus::Aligned, "trial {trial}");
        // Eq. 19: V̇ = −ṙᵀṙ − Σ eᵀK₃e <= 0; explicit Euler over dt adds O(dt²).
        assert!(
            r.worst_v_increase < 1e-3,
            "trial {trial}: V increased by {:.2e} of itself in one step",
            r.worst_v_increase
        );
        for (ph, first, last) in &r.v_first_last {
            assert!(
                last <= first,
                "trial {trial}: V of phase {ph:?} went from {first} to {last}"
            );
        }
        // The estimation errors e_i(t_j) (Eq. 14) over the run's samples decrease.
        let m_true_check = &s.m_true;
        for k in 1..3 {
            let est = &r.servo.estimators()[k];
            let theta0 = est.par.theta_of(&m0).unwrap();
            let rms = |theta: &DVector<f64>| {
                let mut acc = 0.0;
                for (pose, pts) in &r.samples {
                    let (w, w0) = est.par.w_regressor(&est.feature, pose, &pts[k - 1]);
                    acc += (&w * theta + &w0).norm_squared();
                }
                (acc / r.samples.len() as f64).sqrt()
            };
            let (e0, e1) = (rms(&theta0), rms(est.theta()));
            let truth = est.par.theta_of(m_true_check).unwrap();
            eprintln!(
                "  point {k}: rms e {e0:.4} -> {e1:.4} (truth {:.1e})",
                rms(&truth)
            );
            assert!(
                e1 < e0,
                "trial {trial} point {k}: estimation error {e0} -> {e1}"
            );
        }
    }
}

fn running_servo(s: &Setup) -> (UncalibratedServo, Isometry3<f64>) {
    let servo = UncalibratedServo::new(test_config(), &s.m_true, &s.rod, targets(s)).unwrap();
    (
        servo,
        start(s, Vector3::new(0.01, 0.0, 0.0), Vector3::x(), 1.0),
    )
}

fn assert_stopped(step: &ServoStep, what: &str) -> StopReason {
    assert_eq!(step.twist, Vector6::zeros(), "{what}");
    match &step.status {
        ServoStatus::Stopped(r) => {
            eprintln!("{what}: {r}");
            assert!(!r.to_string().contains('\n'));
            r.clone()
        }
        other => panic!("{what}: expected a stop, got {other:?}"),
    }
}

#[test]
fn bad_estimates_and_measurements_stop_the_arm() {
    let s = setup();
    let (mut servo, pose) = running_servo(&s);
    let img = image(&s, &pose);
    assert_eq!(servo.step(&pose, Ok(&img)).status, ServoStatus::Running);
    // NaN estimate
    let n = servo.estimators()[0].theta().len();
    let mut bad = servo.estimators()[0].theta().clone();
    bad[2] = f64::NAN;
    servo.estimators_mut()[0].set_theta(bad).unwrap();
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&img)), "NaN"),
        StopReason::NonFiniteEstimate { .. }
    ));
    // update after a stop does nothing
    servo.update(&Vector6::zeros(), 0.01).unwrap();
    // rank-deficient estimate: every free entry zero
    servo.estimators_mut()[0]
        .set_theta(DVector::zeros(n))
        .unwrap();
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&img)), "rank"),
        StopReason::RankDeficientEstimate { .. }
    ));
    // rank 2 with healthy norms: row 1 = row 0
    let mut m = s.m_true;
    let r0 = m.row(0).into_owned();
    m.set_row(1, &r0);
    let theta = servo.estimators()[0].par.theta_of(&m).unwrap();
    servo.estimators_mut()[0].set_theta(theta).unwrap();
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&img)), "rank 2"),
        StopReason::RankDeficientEstimate { .. }
    ));

    // lost vanishing point: near-parallel edges or none
    let (mut servo, pose) = running_servo(&s);
    let mut parallel = image(&s, &pose);
    parallel.edge_angle_rad = 1e-5;
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&parallel)), "parallel"),
        StopReason::VanishingPointLost { .. }
    ));
    let mut none = image(&s, &pose);
    none.vanishing_px = None;
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&none)), "no VP"),
        StopReason::VanishingPointLost { .. }
    ));
    // a contour point leaving the image, or NaN
    let mut out = image(&s, &pose);
    out.contour_px[1].x = 2591.0;
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&out)), "outside"),
        StopReason::FeatureOutsideImage { index: 1, .. }
    ));
    out.contour_px[1].x = f64::NAN;
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Ok(&out)), "NaN point"),
        StopReason::FeatureOutsideImage { .. }
    ));
    // tracker lost
    assert!(matches!(
        assert_stopped(&servo.step(&pose, Err("edge 1 lost".into())), "lost"),
        StopReason::TrackingLost(_)
    ));
    // estimated depth behind the camera
    let (mut servo, pose) = running_servo(&s);
    let theta = servo.estimators()[0].par.theta_of(&(-s.m_true)).unwrap();
    servo.estimators_mut()[0].set_theta(theta).unwrap();
    // theta_of rescales by the fixed entry, so flip the rest by hand: a depth row of the
    // opposite sign except the fixed entry
    let mut m = s.m_true;
    for c in 0..4 {
        if c != 2 {
            m[(2, c)] *= -10.0;
        }
    }
    let theta = servo.estimators()[0].par.theta_of(&m).unwrap();
    servo.estimators_mut()[0].set_theta(theta).unwrap();
    let step = servo.step(&pose, Ok(&image(&s, &pose)));
    assert_ne!(step.status, ServoStatus::Running);
    assert_eq!(step.twist, Vector6::zeros());
}

#[test]
fn non_finite_update_inputs_are_rejected_and_config_is_validated() {
    let s = setup();
    let (mut servo, pose) = running_servo(&s);
    let img = image(&s, &pose);
    let step = servo.step(&pose, Ok(&img));
    let mut tw = step.twist;
    tw[0] = f64::INFINITY;
    let before = servo.estimators()[0].theta().clone();
    assert!(servo.update(&tw, 0.01).is_err());
    assert_eq!(servo.estimators()[0].theta(), &before);
    let mut cfg = UncalibratedConfig::default();
    cfg.attitude.k2 = 0.0;
    assert!(UncalibratedServo::new(cfg, &s.m_true, &s.rod, targets(&s)).is_err());
    let cfg = UncalibratedConfig {
        fixed_entry: 3,
        ..UncalibratedConfig::default()
    };
    assert!(cfg.validate().is_err());
    assert_eq!(
        scale_twist(&Vector6::from_element(f64::NAN), 1.0, 1.0),
        Vector6::zeros()
    );
    let scaled = scale_twist(&Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.5), 0.1, 1.0);
    assert!((scaled - Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.05)).norm() < 1e-15);
    let chain = crate::kr210::kr210_l150();
    assert!(twist_to_joint_velocities(&chain, &DVector::zeros(6), &Vector6::x(), 1e-3).is_err());
    let q = DVector::from_vec(vec![0.3, -0.4, 0.5, 0.6, 0.7, 0.8]);
    let qd = twist_to_joint_velocities(
        &chain,
        &q,
        &Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.05),
        1e-3,
    )
    .unwrap();
    let back = chain.jacobian(&q).unwrap() * qd;
    assert!((back - Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.05)).norm() < 1e-9);
}

fn ray_of_tip(s: &Setup) -> Vector3<f64> {
    let tip = s.desired * nalgebra::Point3::origin();
    (tip.coords - cam_from_base().inverse().translation.vector).normalize()
}

/// The width error (not in the paper) is zero when the rod slides along its axis at the
/// desired pose, and its gradient `Ĵ_w` with the true `M` matches central differences of the
/// width error of the projected points and points along the viewing ray of the tip.
#[test]
fn width_error_and_its_gradient_match_the_projected_rod() {
    let s = setup();
    let t = targets(&s);
    let slide = |d: f64| s.desired * Isometry3::translation(0.0, 0.0, d);
    for d in [-0.05, -0.01, 0.02, 0.1] {
        let w = width_error(&image(&s, &slide(d)).contour_px, &t);
        assert!(w.abs() < 1e-6, "slide {d}: {w}");
    }
    let servo = UncalibratedServo::new(test_config(), &s.m_true, &s.rod, t).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(81);
    let ray = ray_of_tip(&s);
    for _ in 0..20 {
        let pose = start(
            &s,
            Vector3::new(
                rng.gen_range(-0.01..0.01),
                rng.gen_range(-0.01..0.01),
                rng.gen_range(-0.01..0.01),
            ),
            Vector3::new(1.0, -1.0, 0.5),
            rng.gen_range(0.0..0.5),
        );
        let j = servo.width_gradient(&pose, &image(&s, &pose)).unwrap();
        let h = 1e-5;
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = h;
            let at = |sgn: f64| {
                let p = Translation3::from(e * sgn) * pose;
                width_error(&image(&s, &p).contour_px, &t)
            };
            let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
            assert!((fd - j[k]).abs() < 1e-3 * j.norm(), "{k}: {fd} vs {}", j[k]);
        }
        // about 38 px/m, nearly along the ray
        assert!(j.norm() > 30.0 && j.norm() < 50.0, "{}", j.norm());
        assert!(j.dot(&ray).abs() / j.norm() > 0.95, "{j} vs ray {ray}");
    }
}

/// With the coarse `M` and the adaptive law, a 2 mm start error along the viewing ray stays with
/// the paper's law alone (the width mode), and the width term removes it.
#[test]
fn width_term_converges_the_tip_along_the_viewing_ray() {
    let s = setup();
    let mut rng = ChaCha8Rng::seed_from_u64(82);
    let m0 = coarse_m(&mut rng);
    let pose0 = start(
        &s,
        Vector3::new(0.02, -0.015, 0.01),
        Vector3::new(1.0, 2.0, -0.5),
        1.0,
    );
    let ray = ray_of_tip(&s);
    let along = |p: &Isometry3<f64>| {
        let tip = |q: &Isometry3<f64>| q * nalgebra::Point3::origin();
        (tip(p) - tip(&s.desired)).dot(&ray) * 1e3
    };
    let paper = run(&s, &m0, true, pose0, 0.01, 6000);
    let cfg = UncalibratedConfig {
        width_gain_per_s: 1.0,
        ..UncalibratedConfig::default()
    };
    let with_width = run_cfg(cfg, &s, &m0, true, pose0, 0.01, 6000);
    eprintln!(
        "paper law: {:?} after {:.2} s, along ray {:.3} mm; with the width term: {:?} after {:.2} s, along ray {:.3} mm, tip error {:.3} mm",
        paper.status,
        paper.t_s,
        along(&paper.final_pose),
        with_width.status,
        with_width.t_s,
        along(&with_width.final_pose),
        tip_error_mm(&s, &with_width.final_pose)
    );
    assert_eq!(with_width.status, ServoStatus::Aligned);
    assert!(along(&paper.final_pose).abs() > 1.0);
    assert!(along(&with_width.final_pose).abs() < 0.3);
}

/// A far vanishing point that jitters by ±30 px (image noise) never passes the paper's
/// instantaneous 1 px attitude test; the mean over 20 frames against 20 px does, and a window
/// of 0 frames is rejected.
#[test]
fn attitude_switch_on_the_mean_of_a_jittering_vanishing_point() {
    let s = setup();
    let t = targets(&s);
    let pose = s.desired;
    let run_switch = |cfg: UncalibratedConfig| {
        let mut servo = UncalibratedServo::new(cfg, &s.m_true, &s.rod, t).unwrap();
        for k in 0..200 {
            let mut img = image(&s, &pose);
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            img.vanishing_px = img
                .vanishing_px
                .map(|v| v + Vector2::new(30.0, -20.0) * sign);
            let step = servo.step(&pose, Ok(&img));
            if step.phase != AlignmentPhase::Attitude {
                return Some(k);
            }
        }
        None
    };
    assert_eq!(run_switch(UncalibratedConfig::default()), None);
    let mean = UncalibratedConfig {
        threshold_v_px: 20.0,
        vanishing_switch_frames: 20,
        ..UncalibratedConfig::default()
    };
    assert_eq!(run_switch(mean.clone()), Some(19));
    let zero = UncalibratedConfig {
        vanishing_switch_frames: 0,
        ..mean
    };
    assert!(zero.validate().is_err());
}

/// Section VI: camera *and* tool parameters estimated. The true rod's end face is 8 mm farther
/// along the axis and 2.5 mm / −1.5 mm off it sideways than the nominal rod the servo is given
/// (the tool error), the camera is coarse. With the tool estimated the servo aligns through the
/// three phases, V of Eq. 16 (true camera, true tool, lifted parameters) non-increasing within
/// each phase, and the estimation errors (Eq. 14) over the run's samples decrease. Measured: the
/// tool itself is barely identified in these 5 s at the paper's `K₂ = 10³` (8.51 mm -> 8.51 mm;
/// rms e 175 -> 160 m·px), as the paper's proof promises only bounded parameter errors; the
/// identification with excitation is `tool::tests::the_window_term_identifies_camera_and_tool`.
/// The tip ends 3.23 mm off (the along-ray mode: this config has no width term), 3.30 mm with
/// the camera-only model and the wrong tool.
#[test]
fn camera_and_tool_estimated_converge_from_a_coarse_tool() {
    let mut s = setup();
    let delta = Vector3::new(0.0025, -0.0015, 0.008);
    let nominal = s.rod;
    s.rod.points_ee = [s.rod.points_ee[0] + delta, s.rod.points_ee[1] + delta];
    let mut rng = ChaCha8Rng::seed_from_u64(707);
    let m0 = coarse_m(&mut rng);
    let pose0 = start(
        &s,
        Vector3::new(0.02, -0.03, 0.01),
        Vector3::new(-1.0, 0.5, 2.0),
        1.2,
    );
    let dt = 0.005;
    let cfg = |tool: bool| UncalibratedConfig {
        estimate_tool: tool,
        ..test_config()
    };
    let r = run_given(cfg(true), &s, &nominal, &m0, true, pose0, dt, 8000);
    eprintln!(
        "camera + tool: {:?} after {:.2} s, switches {:?}, worst V increase {:.2e}, V {:?}, tip error {:.3} mm",
        r.status, r.t_s, r.switches, r.worst_v_increase, r.v_first_last, tip_error_mm(&s, &r.final_pose)
    );
    assert_eq!(r.status, ServoStatus::Aligned);
    assert!(r.servo.estimators()[1].estimates_tool() && !r.servo.estimators()[0].estimates_tool());
    assert_eq!(r.servo.estimators()[1].theta().len(), 38);
    assert!(r.worst_v_increase < 1e-3, "{:.2e}", r.worst_v_increase);
    for (ph, first, last) in &r.v_first_last {
        assert!(last <= first, "V of phase {ph:?}: {first} -> {last}");
    }
    // The stored samples' estimation errors: the lifted model with its estimate against the
    // camera-only model at its best fit (least squares of M over the same samples, nominal tool).
    for k in 1..3 {
        let est = &r.servo.estimators()[k];
        let tool = super::tool::ToolParameterisation::new(&m0, 10).unwrap();
        let lifted_rms = {
            let mut acc = 0.0;
            for (pose, pts) in &r.samples {
                let (w, w0) = tool.w_regressor(pose, &pts[k - 1]);
                acc += (&w * est.theta() + &w0).norm_squared();
            }
            (acc / r.samples.len() as f64).sqrt()
        };
        let start_rms = {
            let th0 = tool
                .theta_of_camera_and_tool(&m0, &nominal.points_ee[k - 1])
                .unwrap();
            let mut acc = 0.0;
            for (pose, pts) in &r.samples {
                let (w, w0) = tool.w_regressor(pose, &pts[k - 1]);
                acc += (&w * &th0 + &w0).norm_squared();
            }
            (acc / r.samples.len() as f64).sqrt()
        };
        let x_true = s.rod.points_ee[k - 1];
        let tool_err = (est.tool_hat().unwrap() - x_true).norm() * 1e3;
        let nominal_err = (nominal.points_ee[k - 1] - x_true).norm() * 1e3;
        eprintln!(
            "  point {k}: rms e {start_rms:.4} -> {lifted_rms:.4}, tool error {nominal_err:.2} -> {tool_err:.2} mm, parameter error {:.4} -> {:.4}",
            tool.theta_of_camera_and_tool(&m0, &nominal.points_ee[k - 1]).map(|t| (&t - tool.theta_of_camera_and_tool(&s.m_true, &x_true).unwrap()).norm() / t.norm()).unwrap(),
            est.relative_parameter_error_true(&s.m_true, &x_true).unwrap()
        );
        assert!(
            lifted_rms < 0.95 * start_rms,
            "point {k}: {start_rms} -> {lifted_rms}"
        );
    }
    let c = run_given(cfg(false), &s, &nominal, &m0, true, pose0, dt, 8000);
    eprintln!(
        "camera only, nominal tool: {:?} after {:.2} s, worst V increase {:.2e}, tip error {:.3} mm",
        c.status, c.t_s, c.worst_v_increase, tip_error_mm(&s, &c.final_pose)
    );
    assert_eq!(c.status, ServoStatus::Aligned);
    assert!(tip_error_mm(&s, &r.final_pose) < 3.5);
}
