//! Renderer tests against analytic and brute-force references.

use nalgebra::{Isometry3, Point3, Vector3};
use std::f64::consts::PI;
use vservo_calib::{Camera, Distortion, ImagePoint};
use vservo_datasets::*;

fn prim(
    name: &str,
    pose: Isometry3<f64>,
    shape: Shape,
    material: Material,
    is_marker: bool,
) -> Primitive {
    Primitive {
        name: name.into(),
        frame: "world".into(),
        frame_from_primitive: pose,
        shape,
        material,
        is_marker,
    }
}

fn black_scene(prims: Vec<Primitive>) -> Scene {
    Scene {
        primitives: prims,
        background_rgb: [0, 0, 0],
        ambient: 0.3,
        light_dir_world: [0.0, 0.0, -1.0],
    }
}

fn flat(rgb: [u8; 3]) -> Material {
    Material::Flat { rgb }
}

fn grey(out: &Rendered, u: u32, v: u32) -> f64 {
    out.image.get_pixel(u, v)[0] as f64
}

/// Coverage-weighted centroid of the red channel over the image (pixels).
fn red_centroid(out: &Rendered) -> (f64, f64, f64) {
    let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
    for (u, v, p) in out.image.enumerate_pixels() {
        let w = p[0] as f64 / 255.0;
        s += w;
        su += w * u as f64;
        sv += w * v as f64;
    }
    (su / s, sv / s, s)
}

#[test]
fn missing_frame_and_bad_inputs_are_errors() {
    let mut scene = black_scene(vec![]);
    scene.primitives.push(Primitive {
        frame: "left_tool".into(),
        ..prim(
            "p",
            Isometry3::identity(),
            Shape::Sphere { radius_m: 0.1 },
            flat([1, 1, 1]),
            false,
        )
    });
    let cam = Camera::from_hfov(60.0, 32, 24).unwrap();
    let opts = RenderOptions::default();
    let e = render(
        &scene,
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("left_tool"), "{e}");
    let mut bad_cam = cam.clone();
    bad_cam.fx_px = 0.0;
    assert!(matches!(
        render(
            &black_scene(vec![]),
            &FramePoses::new(),
            &bad_cam,
            &Isometry3::identity(),
            &opts
        ),
        Err(DatasetsError::InvalidCamera { .. })
    ));
    let bad_opts = RenderOptions {
        supersample: 0,
        ..opts
    };
    assert!(render(
        &black_scene(vec![]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &bad_opts
    )
    .is_err());
}

/// A box in front of a disc hides part of it: the drawn colour and the visible fraction say so.
#[test]
fn z_buffer_occlusion() {
    let cam = Camera::new(400.0, 400.0, 79.5, 59.5, 160, 120).unwrap();
    let disc = prim(
        "m",
        Isometry3::translation(0.0, 0.0, 1.0),
        Shape::Disc { radius_m: 0.1 },
        flat([255, 0, 0]),
        true,
    );
    let opts = RenderOptions::default();
    let alone = render(
        &black_scene(vec![disc.clone()]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap();
    assert!(alone.markers[0].in_image);
    assert!(
        (alone.markers[0].visible_fraction - 1.0).abs() < 2e-3,
        "{}",
        alone.markers[0].visible_fraction
    );
    // A green box covering x >= 0 (the right half of the disc), between camera and disc.
    let blocker = prim(
        "b",
        Isometry3::translation(0.5, 0.0, 0.8),
        Shape::Box {
            half_extents_m: [0.5, 0.5, 0.05],
        },
        flat([0, 255, 0]),
        false,
    );
    let out = render(
        &black_scene(vec![disc.clone(), blocker.clone()]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap();
    assert_eq!(out.image.get_pixel(100, 60).0, [0, 255, 0]);
    assert_eq!(out.image.get_pixel(60, 60).0, [255, 0, 0]);
    let f = out.markers[0].visible_fraction;
    assert!((f - 0.5).abs() < 5e-3, "visible fraction {f}");
    // Order in the scene does not matter.
    let out2 = render(
        &black_scene(vec![blocker, disc]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap();
    assert_eq!(out.image, out2.image);
}

/// Exact area of `{p in [u-½,u+½]×[v-½,v+½] : n·p <= c}` by clipping the square.
fn half_plane_coverage(u: f64, v: f64, n: [f64; 2], c: f64) -> f64 {
    let sq = [
        [u - 0.5, v - 0.5],
        [u + 0.5, v - 0.5],
        [u + 0.5, v + 0.5],
        [u - 0.5, v + 0.5],
    ];
    let f = |p: &[f64; 2]| n[0] * p[0] + n[1] * p[1] - c;
    let mut poly = Vec::new();
    for i in 0..4 {
        let (a, b) = (sq[i], sq[(i + 1) % 4]);
        let (fa, fb) = (f(&a), f(&b));
        if fa <= 0.0 {
            poly.push(a);
        }
        if (fa <= 0.0) != (fb <= 0.0) {
            let t = fa / (fa - fb);
            poly.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    let m = poly.len();
    (0..m)
        .map(|i| poly[i][0] * poly[(i + 1) % m][1] - poly[(i + 1) % m][0] * poly[i][1])
        .sum::<f64>()
        .abs()
        * 0.5
}

/// The grey level of every edge pixel of a white half-plane equals its exact coverage.
///
/// Bounds (n = 4 and n = 8, + rounding): axis-aligned edges within `1/(2n²)` (the lattice has a
/// distinct row and column per sample); any orientation within `0.6/n` worst case and `0.3/n` (worst at 45°, where the lattice folds onto 2n - 1 diagonals)
/// on average over the edge pixels of one edge. `1/n²` for every orientation is out of reach of
/// any n² point pattern: an offline sweep over orientations and offsets gave a worst error of
/// 0.124 (regular 4×4 grid) and 0.142 (this lattice) at n = 4, 0.062 / 0.067 at n = 8, and a
/// worst per-orientation mean of 0.063 / 0.054 (n = 4) and 0.031 / 0.025 (n = 8).
#[test]
fn anti_aliased_edges_match_coverage() {
    let f = 300.0;
    let cam = Camera::new(f, f, 63.7, 48.2, 128, 96).unwrap();
    for n in [4u32, 8] {
        let opts = RenderOptions {
            supersample: n,
            ..Default::default()
        };
        let n2 = (n * n) as f64;
        for theta_deg in [
            0.0f64, 7.0, 22.5, 30.0, 45.0, 63.0, 90.0, 121.0, 180.0, 251.0,
        ] {
            let th = theta_deg.to_radians();
            // The edge passes 0.013 m (3.9 px) from the optical axis.
            let w = 1.0;
            let (tx, ty) = (-(w - 0.013) * th.cos(), -(w - 0.013) * th.sin());
            let pose = Isometry3::new(Vector3::new(tx, ty, 1.0), Vector3::new(0.0, 0.0, th));
            let plane = prim(
                "p",
                pose,
                Shape::Plane {
                    half_width_m: Some(w),
                    half_height_m: None,
                },
                flat([255, 255, 255]),
                false,
            );
            let out = render(
                &black_scene(vec![plane]),
                &FramePoses::new(),
                &cam,
                &Isometry3::identity(),
                &opts,
            )
            .unwrap();
            // Inside: cosθ (u - cx) + sinθ (v - cy) <= f (cosθ tx + sinθ ty + w).
            let nrm = [th.cos(), th.sin()];
            let c = f * (nrm[0] * tx + nrm[1] * ty + w) + nrm[0] * cam.cx_px + nrm[1] * cam.cy_px;
            let (mut edge_pixels, mut worst, mut sum_err) = (0usize, 0.0f64, 0.0f64);
            for v in 0..96u32 {
                for u in 0..128u32 {
                    let cov = half_plane_coverage(u as f64, v as f64, nrm, c);
                    let err = (grey(&out, u, v) / 255.0 - cov).abs();
                    if cov > 0.0 && cov < 1.0 {
                        edge_pixels += 1;
                        sum_err += err;
                    } else {
                        assert!(
                            err < 1e-12,
                            "n {n} theta {theta_deg}: interior pixel ({u}, {v}) is not flat"
                        );
                    }
                    worst = worst.max(err);
                }
            }
            let mean = sum_err / edge_pixels as f64;
            assert!(
                edge_pixels > 50,
                "theta {theta_deg}: {edge_pixels} edge pixels"
            );
            let axis_aligned = (theta_deg % 90.0) == 0.0;
            let tol = if axis_aligned {
                0.5 / n2
            } else {
                0.6 / n as f64
            } + 0.5 / 255.0
                + 1e-9;
            assert!(
                worst <= tol,
                "n {n} theta {theta_deg} deg: worst coverage error {worst} > {tol}"
            );
            assert!(
                mean <= 0.3 / n as f64 + 0.5 / 255.0,
                "n {n} theta {theta_deg} deg: mean coverage error {mean}"
            );
        }
    }
}

/// The ground-truth centroid of a tilted disc equals a brute-force 64×64-samples-per-pixel
/// coverage centroid to 0.01 px, and is not the projection of the disc centre.
#[test]
fn marker_centroid_matches_brute_force() {
    let cam = Camera::new(520.0, 515.0, 161.3, 118.9, 320, 240).unwrap();
    let cases = [
        Isometry3::new(Vector3::new(0.02, -0.01, 0.35), Vector3::new(0.9, 0.3, 0.2)),
        Isometry3::new(Vector3::new(-0.08, 0.05, 0.4), Vector3::new(-0.4, 0.7, 1.0)),
    ];
    for (k, pose) in cases.iter().enumerate() {
        let r = 0.02;
        let disc = prim(
            "m",
            *pose,
            Shape::Disc { radius_m: r },
            flat([255, 0, 0]),
            true,
        );
        let out = render(
            &black_scene(vec![disc]),
            &FramePoses::new(),
            &cam,
            &Isometry3::identity(),
            &RenderOptions::default(),
        )
        .unwrap();
        let truth = &out.markers[0];
        let centroid = truth.centroid_px.unwrap();
        // Brute force: 64×64 samples per pixel over the rim's bounding box.
        let rim: Vec<ImagePoint> = (0..256)
            .map(|i| {
                let a = 2.0 * PI * i as f64 / 256.0;
                cam.project(&(pose * Point3::new(r * a.cos(), r * a.sin(), 0.0)))
                    .unwrap()
                    .pixel
            })
            .collect();
        let u0 = rim
            .iter()
            .map(|p| p.u_px)
            .fold(f64::INFINITY, f64::min)
            .floor() as i64
            - 1;
        let u1 = rim
            .iter()
            .map(|p| p.u_px)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil() as i64
            + 1;
        let v0 = rim
            .iter()
            .map(|p| p.v_px)
            .fold(f64::INFINITY, f64::min)
            .floor() as i64
            - 1;
        let v1 = rim
            .iter()
            .map(|p| p.v_px)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil() as i64
            + 1;
        let inv = pose.inverse();
        let o = inv * Point3::origin();
        let (mut s, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
        let m = 64;
        for v in v0..=v1 {
            for u in u0..=u1 {
                for j in 0..m {
                    for i in 0..m {
                        let uu = u as f64 - 0.5 + (i as f64 + 0.5) / m as f64;
                        let vv = v as f64 - 0.5 + (j as f64 + 0.5) / m as f64;
                        let d = inv.rotation
                            * Vector3::new(
                                (uu - cam.cx_px) / cam.fx_px,
                                (vv - cam.cy_px) / cam.fy_px,
                                1.0,
                            );
                        let t = -o.z / d.z;
                        let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                        if t > 0.0 && x * x + y * y <= r * r {
                            s += 1.0;
                            su += uu;
                            sv += vv;
                        }
                    }
                }
            }
        }
        let brute = ImagePoint::new(su / s, sv / s);
        let err = centroid.distance_px(&brute);
        assert!(
            err < 0.01,
            "case {k}: analytic {centroid:?} vs brute force {brute:?}: {err} px"
        );
        let shift = truth.center_px.unwrap().distance_px(&brute);
        assert!(
            shift > 0.05,
            "case {k}: the test must tell centroid from centre ({shift} px)"
        );
        // The rendered (adaptive) image's coverage centroid is close too.
        let (ru, rv, _) = red_centroid(&out);
        assert!(
            ImagePoint::new(ru, rv).distance_px(&brute) < 0.03,
            "case {k}: rendered centroid ({ru}, {rv})"
        );
    }
}

fn noisy_scene() -> (Scene, FramePoses) {
    let mut scene = Scene {
        primitives: marker_plate("tool", "m", 0.03, 0.008, [255, 40, 40]),
        ..Scene::default()
    };
    scene.primitives.push(prim(
        "table",
        Isometry3::translation(0.0, 0.0, 0.8),
        Shape::Plane {
            half_width_m: None,
            half_height_m: None,
        },
        Material::Checker {
            rgb_a: [200, 200, 200],
            rgb_b: [90, 90, 90],
            square_m: 0.05,
        },
        false,
    ));
    let mut poses = FramePoses::new();
    poses.insert(
        "tool".into(),
        Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(PI, 0.0, 0.0)),
    );
    (scene, poses)
}

#[test]
fn rendering_is_deterministic() {
    let (scene, poses) = noisy_scene();
    let cam = Camera::from_hfov(60.0, 96, 72).unwrap();
    let opts = RenderOptions {
        noise_sigma_grey: 3.0,
        blur_sigma_px: 0.7,
        seed: 7,
        ..Default::default()
    };
    let a = render(&scene, &poses, &cam, &Isometry3::identity(), &opts).unwrap();
    let b = render(&scene, &poses, &cam, &Isometry3::identity(), &opts).unwrap();
    assert_eq!(a.image.as_raw(), b.image.as_raw());
    assert_eq!(a.markers, b.markers);
    let c = render(
        &scene,
        &poses,
        &cam,
        &Isometry3::identity(),
        &RenderOptions {
            seed: 8,
            ..opts.clone()
        },
    )
    .unwrap();
    assert_ne!(a.image.as_raw(), c.image.as_raw());
    // The noise has the asked spread: compare with the noise-free blurred image.
    let clean = render(
        &scene,
        &poses,
        &cam,
        &Isometry3::identity(),
        &RenderOptions {
            noise_sigma_grey: 0.0,
            ..opts
        },
    )
    .unwrap();
    let diffs: Vec<f64> = a
        .image
        .as_raw()
        .iter()
        .zip(clean.image.as_raw())
        .map(|(&x, &y)| x as f64 - y as f64)
        .collect();
    let sd = (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt();
    assert!((sd - 3.0).abs() < 0.3, "noise sd {sd}");
}

/// With barrel distortion a straight 3-D edge renders curved, along the curve Camera::project
/// gives; a marker near the corner lands where Camera::project says.
#[test]
fn distortion_is_rendered_exactly() {
    let d = Distortion {
        k1: -0.3,
        k2: 0.08,
        p1: 0.0005,
        p2: -0.0005,
        k3: 0.0,
    };
    let cam = Camera::new(200.0, 200.0, 79.5, 59.5, 160, 120)
        .unwrap()
        .with_distortion(d);
    // White plane covering world y <= -0.2 at depth 1 (the top of the image): edge at y = -0.2.
    let plane = prim(
        "p",
        Isometry3::translation(0.0, -1.2, 1.0),
        Shape::Plane {
            half_width_m: None,
            half_height_m: Some(1.0),
        },
        flat([255, 255, 255]),
        false,
    );
    let opts = RenderOptions {
        supersample: 8,
        ..Default::default()
    };
    let out = render(
        &black_scene(vec![plane]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap();
    // Expected edge curve from Camera::project of the 3-D edge points.
    let curve: Vec<ImagePoint> = (0..4001)
        .map(|i| {
            cam.project(&Point3::new(-1.0 + i as f64 * 0.0005, -0.2, 1.0))
                .unwrap()
                .pixel
        })
        .collect();
    let edge_at = |u: f64| {
        let k = curve
            .windows(2)
            .position(|w| w[0].u_px <= u && w[1].u_px > u)
            .unwrap();
        let (a, b) = (curve[k], curve[k + 1]);
        a.v_px + (u - a.u_px) / (b.u_px - a.u_px) * (b.v_px - a.v_px)
    };
    let mut rows = Vec::new();
    for u in (10..150).step_by(10) {
        let measured = (0..120).map(|v| grey(&out, u, v) / 255.0).sum::<f64>() - 0.5;
        let expected = edge_at(u as f64);
        assert!(
            (measured - expected).abs() < 0.1,
            "column {u}: edge at {measured} vs {expected}"
        );
        rows.push(measured);
    }
    // Curved: the middle of the edge is more than 1 px from the chord of its ends.
    let chord_mid = 0.5 * (rows[0] + rows[rows.len() - 1]);
    assert!(
        (rows[rows.len() / 2] - chord_mid).abs() > 1.0,
        "edge is straight: {rows:?}"
    );

    // A small marker near the corner.
    let centre = Point3::new(-0.35, -0.25, 1.0);
    let disc = prim(
        "m",
        Isometry3::translation(centre.x, centre.y, centre.z),
        Shape::Disc { radius_m: 0.012 },
        flat([255, 0, 0]),
        true,
    );
    let out = render(
        &black_scene(vec![disc]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &opts,
    )
    .unwrap();
    let want = cam.project(&centre).unwrap().pixel;
    let pinhole = ImagePoint::new(200.0 * -0.35 + 79.5, 200.0 * -0.25 + 59.5);
    assert!(
        want.distance_px(&pinhole) > 3.0,
        "distortion must move the marker"
    );
    let (ru, rv, _) = red_centroid(&out);
    let got = ImagePoint::new(ru, rv);
    assert!(
        got.distance_px(&want) < 0.1,
        "rendered {got:?} vs projected {want:?}"
    );
    let truth = out.markers[0].centroid_px.unwrap();
    assert!(
        truth.distance_px(&got) < 0.1,
        "truth {truth:?} vs rendered {got:?}"
    );
    assert!(out.markers[0].in_image);
}

/// Edge pixels of a fronto-parallel checker get the exact area mix of the two square colours
/// (analytic checker anti-aliasing), and flat squares stay flat.
#[test]
fn checker_edges_match_exact_coverage() {
    // Squares of 0.05 m at 1 m with f = 300: 15 px, boundaries at u = cx + 15 k (not on pixel
    // edges because cx has a fraction).
    let cam = Camera::new(300.0, 300.0, 63.3, 47.8, 128, 96).unwrap();
    let plane = prim(
        "table",
        Isometry3::translation(0.0, 0.0, 1.0),
        Shape::Plane {
            half_width_m: None,
            half_height_m: None,
        },
        Material::Checker {
            rgb_a: [200, 200, 200],
            rgb_b: [40, 40, 40],
            square_m: 0.05,
        },
        false,
    );
    let out = render(
        &black_scene(vec![plane]),
        &FramePoses::new(),
        &cam,
        &Isometry3::identity(),
        &RenderOptions::default(),
    )
    .unwrap();
    // Colours of the two squares (Lambert-shaded), read in the interior of the squares at the centre.
    let (u_a, v_a) = (cam.cx_px + 7.0, cam.cy_px + 7.0); // square (0, 0): rgb_a
    let lit_a = grey(&out, u_a.round() as u32, v_a.round() as u32);
    let lit_b = grey(&out, (u_a + 15.0).round() as u32, v_a.round() as u32);
    assert!(lit_a > lit_b + 50.0, "{lit_a} {lit_b}");
    let sq_px = 15.0;
    // Fraction of [x - ½, x + ½] in even cells along one axis, and the cell of the low end.
    let split = |x: f64, c: f64| {
        let (lo, hi) = ((x - 0.5 - c) / sq_px, (x + 0.5 - c) / sq_px);
        let k = lo.floor();
        let f = if hi.floor() > k {
            ((k + 1.0) - lo) * sq_px
        } else {
            1.0
        };
        (f, k as i64)
    };
    let mut checked = 0;
    for v in 0..96u32 {
        for u in 0..128u32 {
            let (fa, ka) = split(u as f64, cam.cx_px);
            let (fb, kb) = split(v as f64, cam.cy_px);
            // Even fraction: low-low and high-high cells share the parity of the low-low cell.
            let same = fa * fb + (1.0 - fa) * (1.0 - fb);
            let low_even = (ka + kb).rem_euclid(2) == 0;
            let even = if low_even { same } else { 1.0 - same };
            let want = even * lit_a + (1.0 - even) * lit_b;
            let got = grey(&out, u, v);
            assert!(
                (got - want).abs() <= 1.0,
                "pixel ({u}, {v}): {got} vs exact {want}"
            );
            if even > 0.0 && even < 1.0 {
                checked += 1;
            }
        }
    }
    assert!(checked > 500, "{checked} edge pixels");
}
