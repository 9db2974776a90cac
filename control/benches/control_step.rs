//! One IBVS control step for 4 points on the SDA5F right tool (FK, Jacobian, eye-to-hand task
//! Jacobian, law), and its parts. Prints the law's cost against a baseline in the same process:
//! nalgebra's own `SVD::pseudo_inverse` of the same 8 × 7 task Jacobian.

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

criterion_group!(benches, bench);
criterion_main!(benches);
