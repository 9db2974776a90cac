//! Exact ray–primitive intersections in the primitive's local frame.
//!
//! A ray is `origin + t dir` (the direction need not be unit length; `t` is in units of `dir`).
//! Only hits with `t > t_min` count. Closed shapes (sphere, box, cylinder) seen from inside show
//! their inner surface (the far hit). Normals are unit, outward (closed shapes) or +z (disc,
//! plane); the renderer flips them towards the viewer for its double-sided shading.

use crate::scene::Shape;
use nalgebra::{Point3, Vector3};

/// The nearest intersection of a ray with a shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub t: f64,
    /// Hit point, local frame, metres.
    pub point_local: Point3<f64>,
    /// Unit surface normal at the hit, local frame.
    pub normal_local: Vector3<f64>,
    /// Which face was hit: box 0..6 = +x, -x, +y, -y, +z, -z; cylinder 0 = side, 1 = +z cap,
    /// 2 = -z cap; disc, plane and sphere 0.
    pub face: u8,
}

/// Nearest hit of the ray `origin + t dir` (local frame) with `shape`, for `t > t_min`.
#[inline]
pub fn intersect(
    shape: &Shape,
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
    t_min: f64,
) -> Option<Hit> {
    let o = origin.coords;
    let d = *dir;
    let at = |t: f64| Point3::from(o + d * t);
    match *shape {
        Shape::Disc { radius_m } => {
            let t = plane_t(o.z, d.z, t_min)?;
            let p = at(t);
            (p.x * p.x + p.y * p.y <= radius_m * radius_m).then_some(Hit {
                t,
                point_local: p,
                normal_local: Vector3::z(),
                face: 0,
            })
        }
        Shape::Plane {
            half_width_m,
            half_height_m,
        } => {
            let t = plane_t(o.z, d.z, t_min)?;
            let p = at(t);
            let inside_x = half_width_m.is_none_or(|w| p.x.abs() <= w);
            let inside_y = half_height_m.is_none_or(|h| p.y.abs() <= h);
            (inside_x && inside_y).then_some(Hit {
                t,
                point_local: p,
                normal_local: Vector3::z(),
                face: 0,
            })
        }
        Shape::Sphere { radius_m } => {
            let a = d.dot(&d);
            let b = o.dot(&d);
            let c = o.dot(&o) - radius_m * radius_m;
            let disc = b * b - a * c;
            if !(disc >= 0.0 && a > 0.0) {
                return None;
            }
            let s = disc.sqrt();
            let t0 = (-b - s) / a;
            let t1 = (-b + s) / a;
            let t = if t0 > t_min {
                t0
            } else if t1 > t_min {
                t1
            } else {
                return None;
            };
            let p = at(t);
            Some(Hit {
                t,
                point_local: p,
                normal_local: p.coords / radius_m,
                face: 0,
            })
        }
        Shape::Box { half_extents_m } => intersect_box(&half_extents_m, &o, &d, t_min),
        Shape::Cylinder {
            radius_m,
            half_length_m,
        } => {
            let mut best: Option<Hit> = None;
            let mut offer = |h: Hit| {
                if best.is_none_or(|b| h.t < b.t) {
                    best = Some(h);
                }
            };
            // Side: (ox + t dx)² + (oy + t dy)² = r², |z| <= half_length.
            let a = d.x * d.x + d.y * d.y;
            if a > 0.0 {
                let b = o.x * d.x + o.y * d.y;
                let c = o.x * o.x + o.y * o.y - radius_m * radius_m;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let s = disc.sqrt();
                    for t in [(-b - s) / a, (-b + s) / a] {
                        if t > t_min {
                            let p = at(t);
                            if p.z.abs() <= half_length_m {
                                let n = Vector3::new(p.x, p.y, 0.0) / radius_m;
                                offer(Hit {
                                    t,
                                    point_local: p,
                                    normal_local: n,
                                    face: 0,
                                });
                            }
                        }
                    }
                }
            }
            // Caps.
            for (z, face, nz) in [(half_length_m, 1u8, 1.0), (-half_length_m, 2u8, -1.0)] {
                if let Some(t) = plane_t(o.z - z, d.z, t_min) {
                    let p = at(t);
                    if p.x * p.x + p.y * p.y <= radius_m * radius_m {
                        offer(Hit {
                            t,
                            point_local: p,
                            normal_local: Vector3::new(0.0, 0.0, nz),
                            face,
                        });
                    }
                }
            }
            best
        }
    }
}

/// Ray parameter where `oz + t dz = 0`, if beyond `t_min`.
fn plane_t(oz: f64, dz: f64, t_min: f64) -> Option<f64> {
    if dz == 0.0 {
        return None;
    }
    let t = -oz / dz;
    (t > t_min && t.is_finite()).then_some(t)
}

/// Slab test for an axis-aligned box centred at the origin.
fn intersect_box(h: &[f64; 3], o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64) -> Option<Hit> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut axis_near = 0usize;
    let mut axis_far = 0usize;
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let mut t0 = (-h[k] - o[k]) * inv;
        let mut t1 = (h[k] - o[k]) * inv;
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        if t0 > t_near {
            t_near = t0;
            axis_near = k;
        }
        if t1 < t_far {
            t_far = t1;
            axis_far = k;
        }
        if t_near > t_far {
            return None;
        }
    }
    let (t, axis, entering) = if t_near > t_min {
        (t_near, axis_near, true)
    } else if t_far > t_min {
        (t_far, axis_far, false)
    } else {
        return None;
    };
    if !t.is_finite() {
        return None;
    }
    // Entering through a face the ray moves into (d < 0 on +face); leaving through the opposite.
    let positive_face = if entering {
        d[axis] < 0.0
    } else {
        d[axis] > 0.0
    };
    let mut n = Vector3::zeros();
    n[axis] = if positive_face { 1.0 } else { -1.0 };
    let face = (2 * axis + usize::from(!positive_face)) as u8;
    Some(Hit {
        t,
        point_local: Point3::from(o + d * t),
        normal_local: n,
        face,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const EPS: f64 = 1e-12;

    fn hit(shape: &Shape, o: [f64; 3], d: [f64; 3]) -> Option<Hit> {
        intersect(shape, &Point3::from(o), &Vector3::from(d), 1e-9)
    }

    #[test]
    fn disc_analytic() {
        let s = Shape::Disc { radius_m: 1.0 };
        let h = hit(&s, [0.5, 0.0, 2.0], [0.0, 0.0, -1.0]).unwrap();
        assert!((h.t - 2.0).abs() < EPS && h.point_local.z.abs() < EPS);
        // From behind (double-sided).
        assert!((hit(&s, [0.0, 0.5, -3.0], [0.0, 0.0, 2.0]).unwrap().t - 1.5).abs() < EPS);
        assert!(hit(&s, [1.01, 0.0, 2.0], [0.0, 0.0, -1.0]).is_none());
        assert!(hit(&s, [0.0, 0.0, 2.0], [0.0, 0.0, 1.0]).is_none());
        assert!(hit(&s, [0.0, 0.0, 2.0], [1.0, 0.0, 0.0]).is_none());
    }

    #[test]
    fn plane_bounded_and_unbounded() {
        let inf = Shape::Plane {
            half_width_m: None,
            half_height_m: None,
        };
        let h = hit(&inf, [1e3, -1e3, 1.0], [0.0, 0.0, -0.5]).unwrap();
        assert!((h.t - 2.0).abs() < EPS);
        let strip = Shape::Plane {
            half_width_m: Some(1.0),
            half_height_m: None,
        };
        assert!(hit(&strip, [0.9, 1e3, 1.0], [0.0, 0.0, -1.0]).is_some());
        assert!(hit(&strip, [1.1, 0.0, 1.0], [0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn sphere_analytic() {
        let s = Shape::Sphere { radius_m: 1.0 };
        let h = hit(&s, [0.0, 0.0, -5.0], [0.0, 0.0, 1.0]).unwrap();
        assert!((h.t - 4.0).abs() < EPS);
        assert!((h.normal_local - Vector3::new(0.0, 0.0, -1.0)).norm() < EPS);
        // Grazing at x = 0.6: z = -0.8.
        let h = hit(&s, [0.6, 0.0, -5.0], [0.0, 0.0, 1.0]).unwrap();
        assert!((h.t - 4.2).abs() < EPS);
        // From inside: far hit.
        assert!((hit(&s, [0.0; 3], [0.0, 0.0, 2.0]).unwrap().t - 0.5).abs() < EPS);
        assert!(hit(&s, [1.01, 0.0, -5.0], [0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn box_slab_faces() {
        let s = Shape::Box {
            half_extents_m: [1.0, 2.0, 3.0],
        };
        let h = hit(&s, [5.0, 0.0, 0.0], [-1.0, 0.0, 0.0]).unwrap();
        assert!((h.t - 4.0).abs() < EPS && h.face == 0 && h.normal_local.x == 1.0);
        let h = hit(&s, [0.0, -7.0, 0.5], [0.0, 1.0, 0.0]).unwrap();
        assert!((h.t - 5.0).abs() < EPS && h.face == 3 && h.normal_local.y == -1.0);
        let h = hit(&s, [0.0, 0.0, 10.0], [0.1, 0.1, -1.0]).unwrap();
        assert!((h.t - 7.0).abs() < EPS && h.face == 4);
        // Inside: exit face.
        let h = hit(&s, [0.0; 3], [0.0, 0.0, -1.0]).unwrap();
        assert!((h.t - 3.0).abs() < EPS && h.face == 5 && h.normal_local.z == -1.0);
        assert!(hit(&s, [1.5, 0.0, 10.0], [0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn cylinder_side_and_caps() {
        let s = Shape::Cylinder {
            radius_m: 1.0,
            half_length_m: 2.0,
        };
        let h = hit(&s, [5.0, 0.0, 1.0], [-1.0, 0.0, 0.0]).unwrap();
        assert!((h.t - 4.0).abs() < EPS && h.face == 0 && (h.normal_local.x - 1.0).abs() < EPS);
        let h = hit(&s, [0.5, 0.0, 5.0], [0.0, 0.0, -1.0]).unwrap();
        assert!((h.t - 3.0).abs() < EPS && h.face == 1);
        let h = hit(&s, [0.5, 0.0, -5.0], [0.0, 0.0, 1.0]).unwrap();
        assert!((h.t - 3.0).abs() < EPS && h.face == 2);
        // Misses above the side, beside the caps.
        assert!(hit(&s, [5.0, 0.0, 2.5], [-1.0, 0.0, 0.0]).is_none());
        assert!(hit(&s, [1.2, 0.0, 5.0], [0.0, 0.0, -1.0]).is_none());
        // Oblique through the cap edge region: enters the cap, not the side.
        let h = hit(&s, [0.0, 0.0, 3.0], [0.5, 0.0, -1.0]).unwrap();
        assert!((h.t - 1.0).abs() < EPS && h.face == 1);
    }

    proptest! {
        /// Every reported hit lies on the surface and along the ray; a ray aimed at a surface
        /// point from outside hits at or before it.
        #[test]
        fn hits_are_on_the_surface(ox in -3.0f64..3.0, oy in -3.0f64..3.0, oz in 2.5f64..6.0,
                                   tx in -0.9f64..0.9, ty in -0.9f64..0.9, kind in 0usize..4) {
            let shape = match kind {
                0 => Shape::Sphere { radius_m: 1.0 },
                1 => Shape::Box { half_extents_m: [1.0, 0.8, 0.6] },
                2 => Shape::Cylinder { radius_m: 0.9, half_length_m: 0.7 },
                _ => Shape::Disc { radius_m: 1.0 },
            };
            // A target point on the top of the shape's footprint.
            let target = match kind {
                0 => {
                    let (x, y) = (0.7 * tx, 0.7 * ty);
                    Point3::new(x, y, (1.0 - x * x - y * y).sqrt())
                }
                1 => Point3::new(tx, ty * 0.8, 0.6),
                2 => Point3::new(tx * 0.6, ty * 0.6, 0.7),
                _ => Point3::new(tx * 0.7, ty * 0.7, 0.0),
            };
            let o = Point3::new(ox, oy, oz);
            let d = target - o;
            let h = intersect(&shape, &o, &d, 1e-9).expect("aimed ray must hit");
            prop_assert!(h.t <= 1.0 + 1e-9);
            let p = h.point_local;
            prop_assert!((o + d * h.t - p).norm() < 1e-9);
            let on_surface = match kind {
                0 => (p.coords.norm() - 1.0).abs() < 1e-9,
                1 => {
                    let q = [p.x.abs() - 1.0, p.y.abs() - 0.8, p.z.abs() - 0.6];
                    q.iter().all(|&x| x < 1e-9) && q.iter().any(|&x| x.abs() < 1e-9)
                }
                2 => {
                    let r = p.x.hypot(p.y);
                    (r < 0.9 + 1e-9 && p.z.abs() < 0.7 + 1e-9)
                        && ((r - 0.9).abs() < 1e-9 || (p.z.abs() - 0.7).abs() < 1e-9)
                }
                _ => p.z.abs() < 1e-12 && p.x.hypot(p.y) <= 1.0,
            };
            prop_assert!(on_surface, "{p:?}");
            prop_assert!((h.normal_local.norm() - 1.0).abs() < 1e-9);
        }
    }
}
