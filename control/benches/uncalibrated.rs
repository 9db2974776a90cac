//! One adaptive step of the uncalibrated alignment (Eq. 12-15 of uncalibrated-peg-in-hole) in
//! its longitudinal phase: two contour-point features, the controller Eq. 12, the update law
//! Eq. 15 with a window of k = 1, 20, 100 stored samples per feature. Prints the cost of each
//! step against a baseline in the same process: the controller term of Eq. 12 alone (no
//! parameter update). Also the same step with the width term of the peg-in-hole scenario
//! (`width_gain_per_s`, not in the paper), k = 20.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::time::Instant;
use vservo_control::uncalibrated::{
    project, projection_matrix, AlignmentTargets, BodyFeature, RodImage, RodModel,
    UncalibratedConfig, UncalibratedServo,
};

struct Scene {
    m: nalgebra::Matrix3x4<f64>,
    rod: RodModel,
    pose: Isometry3<f64>,
    img: RodImage,
}

fn scene() -> Scene {
    let k = Matrix3::new(3125.0, 0.0, 1295.5, 0.0, 3125.0, 1023.5, 0.0, 0.0, 1.0);
    let m = projection_matrix(&k, &Isometry3::identity());
    let rod = RodModel {
        axis_ee: Vector3::z(),
        points_ee: [Vector3::x() * 0.008, -Vector3::x() * 0.008],
    };
    let pose = Isometry3::from_parts(
        Translation3::new(0.25, 0.2, 1.1),
        UnitQuaternion::from_scaled_axis(Vector3::new(1.2, -0.4, 0.1)),
    );
    let f = |b: BodyFeature| project(&m, &b.homogeneous(&pose)).expect("in front");
    let img = RodImage {
        vanishing_px: Some(f(BodyFeature::direction(rod.axis_ee))),
        edge_angle_rad: 0.01,
        contour_px: [
            f(BodyFeature::point(rod.points_ee[0])),
            f(BodyFeature::point(rod.points_ee[1])),
        ],
    };
    Scene { m, rod, pose, img }
}

/// A servo in the longitudinal phase with `k` samples stored per point.
fn servo(s: &Scene, k: usize) -> UncalibratedServo {
    servo_cfg(s, k, 0.0)
}

fn servo_cfg(s: &Scene, k: usize, width_gain_per_s: f64) -> UncalibratedServo {
    let cfg = UncalibratedConfig {
        width_gain_per_s,
        window: k,
        sample_every_steps: 1,
        threshold_v_px: 1e9,
        threshold_transl_px: 1e9,
        threshold_longitudinal_px: 1e-9,
        ..UncalibratedConfig::default()
    };
    let off = Vector2::new(3.0, -2.0);
    let targets = AlignmentTargets {
        vanishing_px: s.img.vanishing_px.expect("vp"),
        contour_px: [s.img.contour_px[0] + off, s.img.contour_px[1] + off],
    };
    let mut servo = UncalibratedServo::new(cfg, &(s.m * 1.05), &s.rod, targets).expect("servo");
    for i in 0..k {
        let pose = Isometry3::translation(1e-3 * i as f64, 0.0, 0.0) * s.pose;
        let st = servo.step(&pose, Ok(&s.img));
        servo.update(&st.twist, 1e-3).expect("update");
    }
    servo
}

fn adaptive_step(servo: &mut UncalibratedServo, s: &Scene) {
    let st = servo.step(&s.pose, Ok(&s.img));
    servo.update(&st.twist, 1e-3).expect("update");
}

fn bench(c: &mut Criterion) {
    let s = scene();
    for k in [1usize, 20, 100] {
        let mut sv = servo(&s, k);
        c.bench_function(&format!("adaptive_step_k{k}"), |b| {
            b.iter(|| adaptive_step(black_box(&mut sv), &s))
        });
    }
    let mut sv = servo_cfg(&s, 20, 1.0);
    c.bench_function("adaptive_step_k20_width_term", |b| {
        b.iter(|| adaptive_step(black_box(&mut sv), &s))
    });
    let mut sv = servo(&s, 20);
    c.bench_function("controller_eq12_only", |b| {
        b.iter(|| sv.step(black_box(&s.pose), Ok(&s.img)))
    });

    // ratios against the baseline, same process
    let n = 5_000;
    let mut sv = servo(&s, 20);
    let t0 = Instant::now();
    for _ in 0..n {
        black_box(sv.step(black_box(&s.pose), Ok(&s.img)));
    }
    let base = t0.elapsed().as_secs_f64() / n as f64;
    for (k, wg) in [(1usize, 0.0), (20, 0.0), (100, 0.0), (20, 1.0)] {
        let mut sv = servo_cfg(&s, k, wg);
        let t0 = Instant::now();
        for _ in 0..n {
            adaptive_step(black_box(&mut sv), &s);
        }
        let t = t0.elapsed().as_secs_f64() / n as f64;
        println!(
            "adaptive step, 2 points, k = {k}{}: {:.2} us; baseline controller Eq. 12 only {:.2} us; ratio {:.1}",
            if wg > 0.0 { ", width term" } else { "" },
            t * 1e6,
            base * 1e6,
            t / base
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
