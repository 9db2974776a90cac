//! One IBVS control step for 4 points on the SDA5F right tool (FK, Jacobian, eye-to-hand task
//! Jacobian, law), and its parts. Prints the law's cost against a baseline in the same process:
//! nalgebra's own `SVD::pseudo_inverse` of the same 8 × 7 task Jacobian.
//!
//! And one step of the multi-task IBVS of step 2 (Eq. 33-41) on the reference scene
//! ([`vservo_control::multitask::scene`]): the 10 × 7 J_Rs2, the active matrix, the pseudo-inverse
//! and the null-space projector, against the same SVD baseline on J_Rs2.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Point3, Vector3};
use std::time::Instant;
use vservo_calib::Camera;
use vservo_control::{eye_to_hand_point_jacobian, ibvs_step, look_at, sda5f, IbvsOptions};

fn bench(c: &mut Criterion) {
    let chain = sda5f::right_arm(0.0);
    let q = DVector::from_vec(vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7]);
    let cam = Camera::from_hfov(60.0, 640, 480).expect("camera");
    let tool = chain.forward(&q).expect("fk").translation.vector;
    let cam_from_base = look_at(
        Point3::from(tool + Vector3::new(1.0, 0.0, 0.2)),
        Point3::from(tool),
        Vector3::z(),
    )
    .expect("look_at");
    let markers = [(0.03, 0.03), (-0.03, 0.03), (-0.03, -0.03), (0.03, -0.03)]
        .map(|(x, y)| Point3::new(x, y, 0.0));
    let opts = IbvsOptions::default();
    let step = |q: &DVector<f64>| {
        let base_from_tool = chain.forward(q).expect("fk");
        let obs: Vec<_> = markers
            .iter()
            .map(|m| {
                let p = cam
                    .project(&(cam_from_base * base_from_tool * m))
                    .expect("visible");
                (p.pixel, p.depth_m)
            })
            .collect();
        let js = eye_to_hand_point_jacobian(
            &cam,
            &cam_from_base,
            &chain.jacobian(q).expect("jacobian"),
            &base_from_tool,
            &obs,
        )
        .expect("task jacobian");
        let e = DVector::from_element(8, 1.0);
        ibvs_step(&js, &e, q, &chain, &opts).expect("law")
    };
    c.bench_function("sda5f_forward", |b| b.iter(|| chain.forward(black_box(&q))));
    c.bench_function("sda5f_jacobian", |b| {
        b.iter(|| chain.jacobian(black_box(&q)))
    });
    c.bench_function("full_ibvs_step_4_points", |b| {
        b.iter(|| step(black_box(&q)))
    });

    // ratio against the baseline, same process
    let base_from_tool = chain.forward(&q).expect("fk");
    let obs: Vec<_> = markers
        .iter()
        .map(|m| {
            let p = cam
                .project(&(cam_from_base * base_from_tool * m))
                .expect("visible");
            (p.pixel, p.depth_m)
        })
        .collect();
    let js = eye_to_hand_point_jacobian(
        &cam,
        &cam_from_base,
        &chain.jacobian(&q).expect("jacobian"),
        &base_from_tool,
        &obs,
    )
    .expect("task jacobian");
    let e = DVector::from_element(8, 1.0);
    let n = 20_000;
    let t0 = Instant::now();
    for _ in 0..n {
        black_box(ibvs_step(black_box(&js), &e, &q, &chain, &opts).expect("law"));
    }
    let law = t0.elapsed().as_secs_f64() / n as f64;
    let t0 = Instant::now();
    for _ in 0..n {
        black_box(
            nalgebra::SVD::new(black_box(js.clone()), true, true)
                .pseudo_inverse(1e-9)
                .expect("pinv"),
        );
    }
    let base = t0.elapsed().as_secs_f64() / n as f64;
    println!(
        "ibvs_step {:.2} us, baseline nalgebra SVD pseudo_inverse {:.2} us, ratio {:.2}",
        law * 1e6,
        base * 1e6,
        law / base
    );
}

/// The multi-task step of step 2 with every sub-task active (the most expensive case).
fn bench_multitask(c: &mut Criterion) {
    use vservo_control::multitask::scene::Scene;
    use vservo_control::{multitask_jacobian, multitask_step, ActiveMatrix, MultiTaskOptions};
    let scene = Scene::new();
    let q = scene.q_goal.map(|x| x + 0.03);
    let opts = MultiTaskOptions::default();
    let jacobian_of = |q: &DVector<f64>| {
        let f = scene.features(q).expect("features");
        let j = multitask_jacobian(&scene.chain, q, &scene.cameras, &f, opts.mobile_desired)
            .expect("J_Rs2");
        (j, f.error())
    };
    // An active matrix with all four sub-tasks on: zero error switches them all.
    let all_on = || {
        let mut a = ActiveMatrix::new();
        let zero = DVector::zeros(10);
        for _ in 0..4 {
            a.update(&zero, &opts.thresholds).expect("update");
        }
        a
    };
    let (j, e) = jacobian_of(&q);
    c.bench_function("multitask_features_and_jacobian_10x7", |b| {
        b.iter(|| jacobian_of(black_box(&q)))
    });
    c.bench_function("multitask_step_law_10x7", |b| {
        let mut a = all_on();
        b.iter(|| multitask_step(black_box(&j), &e, &mut a, &q, &scene.chain, &opts).expect("law"))
    });
    let n = 20_000;
    let mut a = all_on();
    let t0 = Instant::now();
    for _ in 0..n {
        black_box(multitask_step(black_box(&j), &e, &mut a, &q, &scene.chain, &opts).expect("law"));
    }
    let law = t0.elapsed().as_secs_f64() / n as f64;
    let t0 = Instant::now();
    for _ in 0..n {
        black_box(
            nalgebra::SVD::new(black_box(j.clone()), true, true)
                .pseudo_inverse(1e-9)
                .expect("pinv"),
        );
    }
    let base = t0.elapsed().as_secs_f64() / n as f64;
    let t0 = Instant::now();
    for _ in 0..n / 10 {
        black_box(jacobian_of(black_box(&q)));
    }
    let jac = t0.elapsed().as_secs_f64() / (n / 10) as f64;
    println!(
        "multitask_step (10x7, all sub-tasks active) {:.2} us, features + J_Rs2 {:.2} us, baseline nalgebra SVD pseudo_inverse of J_Rs2 {:.2} us, law/baseline {:.2}",
        law * 1e6,
        jac * 1e6,
        base * 1e6,
        law / base
    );
}

criterion_group!(benches, bench, bench_multitask);
criterion_main!(benches);
