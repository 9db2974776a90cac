//! Property tests of the line geometry of the moving-edge module: representation round trips
//! and the vanishing point of projected 3-D parallel lines.

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_vision::{vanishing_point, PixelLine};

fn camera() -> Camera {
    Camera::new(3125.0, 3125.0, 1295.5, 1023.5, 2592, 2048).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn polar_and_coefficient_forms_round_trip(rho in -3000.0f64..3000.0, theta in -10.0f64..10.0, k in prop_oneof![-50.0f64..-0.01, 0.01f64..50.0]) {
        let l = PixelLine::from_polar(rho, theta).unwrap();
        let (r2, t2) = l.to_polar();
        prop_assert!(t2 > -std::f64::consts::FRAC_PI_2 - 1e-12 && t2 <= std::f64::consts::FRAC_PI_2 + 1e-12);
        let back = PixelLine::from_polar(r2, t2).unwrap();
        prop_assert!((back.a - l.a).abs() < 1e-12 && (back.b - l.b).abs() < 1e-12 && (back.c - l.c).abs() < 1e-9);
        // Same line from scaled coefficients, either sign.
        let s = PixelLine::from_coefficients(k * l.a, k * l.b, k * l.c).unwrap();
        prop_assert!((s.a - l.a).abs() < 1e-12 && (s.b - l.b).abs() < 1e-12 && (s.c - l.c).abs() < 1e-9);
        prop_assert!(l.a >= 0.0 && ((l.a * l.a + l.b * l.b) - 1.0).abs() < 1e-12);
        // Through two of its points.
        let (p, q) = (l.point_at(-100.0), l.point_at(250.0));
        let t = PixelLine::through_points(&p, &q).unwrap();
        prop_assert!((t.a - l.a).abs() < 1e-9 && (t.b - l.b).abs() < 1e-9 && (t.c - l.c).abs() < 1e-6);
        // Through the calib ImageLine and back: same pixel line; the normalised form agrees.
        let cam = camera();
        let il: ImageLine = l.to_image_line(&cam);
        let b2 = PixelLine::from_image_line(&il).unwrap();
        prop_assert!((b2.a - l.a).abs() < 1e-12 && (b2.b - l.b).abs() < 1e-12 && (b2.c - l.c).abs() < 1e-9);
        let n = cam.normalized_from_pixel(p).unwrap();
        prop_assert!((il.a_norm * n.x_norm + il.b_norm * n.y_norm + il.c_norm).abs() < 1e-9);
    }

    #[test]
    fn vanishing_point_of_projected_parallel_lines_is_the_projection_of_their_direction(
        p1 in (-0.5f64..0.5, -0.4f64..0.4, 0.8f64..3.0),
        p2 in (-0.5f64..0.5, -0.4f64..0.4, 0.8f64..3.0),
        dir in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
    ) {
        let d = Vector3::new(dir.0, dir.1, dir.2);
        prop_assume!(d.norm() > 0.1);
        let d = d.normalize();
        prop_assume!(d.z.abs() > 0.02); // a finite vanishing point (up to ~150 000 px out)
        let cam = camera();
        let a = Point3::new(p1.0, p1.1, p1.2);
        let b = Point3::new(p2.0, p2.1, p2.2);
        // Two distinct parallel lines, not through the camera centre, not the same image line.
        let n1 = a.coords.cross(&d);
        let n2 = b.coords.cross(&d);
        prop_assume!(n1.norm() > 0.05 && n2.norm() > 0.05);
        prop_assume!(n1.normalize().cross(&n2.normalize()).norm() > 0.02);
        let proj = |p: Point3<f64>| cam.project(&p).map(|x| x.pixel);
        let step = 0.05;
        let (Some(a1), Some(a2), Some(b1), Some(b2)) = (proj(a), proj(a + d * step), proj(b), proj(b + d * step)) else {
            return Ok(());
        };
        let l1 = PixelLine::through_points(&a1, &a2).unwrap();
        let l2 = PixelLine::through_points(&b1, &b2).unwrap();
        let vp = vanishing_point(&l1, &l2);
        let truth = ImagePoint::new(cam.fx_px * d.x / d.z + cam.cx_px, cam.fy_px * d.y / d.z + cam.cy_px);
        let p = vp.point.expect("finite");
        prop_assert!(!vp.at_infinity);
        let tol = 1e-6 * (1.0 + truth.u_px.hypot(truth.v_px));
        prop_assert!(p.distance_px(&truth) < tol, "{p:?} vs {truth:?}");
        prop_assert!(vp.sensitivity >= 1.0 && vp.sensitivity.is_finite());
    }

    #[test]
    fn vanishing_point_never_nan(rho1 in -3000.0f64..3000.0, rho2 in -3000.0f64..3000.0, theta in -3.2f64..3.2, dtheta in prop_oneof![Just(0.0f64), -1e-15f64..1e-15, -0.1f64..0.1]) {
        let l1 = PixelLine::from_polar(rho1, theta).unwrap();
        let l2 = PixelLine::from_polar(rho2, theta + dtheta).unwrap();
        let vp = vanishing_point(&l1, &l2);
        prop_assert!(vp.homogeneous.iter().all(|x| x.is_finite()));
        prop_assert!(vp.direction.iter().all(|x| x.is_finite()));
        prop_assert!(vp.angle_between_rad.is_finite() && !vp.sensitivity.is_nan());
        prop_assert_eq!(vp.at_infinity, vp.point.is_none());
        if let Some(p) = vp.point { prop_assert!(p.is_finite()); }
    }
}
