//! Ground truth of the markers of a rendered image: where their centres and centroids land.
//!
//! The image of a circle under perspective is a conic whose centre is *not* the projection of the
//! circle's centre. [`projected_circle_centre_norm`] computes the exact centre of that ellipse from
//! the plane-to-image homography; this is the centroid of the marker's image area that a blob
//! detector measures (for a distortion-free camera).

use crate::scene::Shape;
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImagePoint, NormalizedPoint, MIN_DEPTH_M};

/// Ground truth of one marker primitive (`is_marker`) in one rendered image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerTruth {
    /// The primitive's name.
    pub name: String,
    /// Projection of the 3-D centre of the marker (the local origin); `None` behind the camera.
    pub center_px: Option<ImagePoint>,
    /// Centroid of the drawn marker area: for discs (and spheres, through their silhouette
    /// circle) the centre of the projected ellipse (see [`projected_circle_centre_norm`]), with
    /// the lens distortion applied to that undistorted centre (an approximation when the
    /// distortion is not zero: distortion does not map the ellipse centre to the centroid of the
    /// distorted area exactly). `None` for other shapes and when the outline is not entirely in
    /// front of the camera (the image is then not an ellipse).
    pub centroid_px: Option<ImagePoint>,
    /// Depth (camera z) of the marker centre, metres; `None` behind the camera.
    pub depth_m: Option<f64>,
    /// True when the whole marker outline projects inside the image (discs and spheres: 64 points
    /// of the rim / silhouette circle; other shapes: the corners of their local bounding box).
    pub in_image: bool,
    /// Fraction in [0, 1] of the marker's image area that is drawn: not occluded and inside the
    /// image. Discs and spheres: drawn area (from the render's samples) over the analytic area of
    /// the projected outline, inside and outside the image. Other shapes: pixel-centre samples
    /// where it is in front over samples where it would be hit alone, inside the image only.
    pub visible_fraction: f64,
}

/// Centre, on the undistorted normalised image plane, of the image of the circle of radius
/// `radius_m` centred at the origin of the xy plane of the frame `cam_from_circle` places.
///
/// With the plane-to-image homography `H = [r1 r2 t]` (`K = I`: normalised coordinates) and the
/// circle as the conic `C = diag(1, 1, -r²)` on the plane, the image conic is
/// `C' = H⁻ᵀ C H⁻¹ = [[a, b, d], [b, c, e], [d, e, f]]` and its centre solves
/// `[[a, b], [b, c]] x = -[d, e]`. A pinhole `K` is affine and maps the centre to the pixel centre
/// of the pixel ellipse. `None` unless every point of the circle is in front of the camera (depth
/// above [`MIN_DEPTH_M`]), i.e. unless the image is a bounded ellipse.
pub fn projected_circle_centre_norm(
    cam_from_circle: &Isometry3<f64>,
    radius_m: f64,
) -> Option<NormalizedPoint> {
    let r = cam_from_circle.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = cam_from_circle.translation.vector;
    // Smallest depth over the circle: t_z - r |(R31, R32)|.
    let min_depth = t.z - radius_m * m[(2, 0)].hypot(m[(2, 1)]);
    if !(min_depth > MIN_DEPTH_M) {
        return None;
    }
    let h = Matrix3::from_columns(&[m.column(0).into_owned(), m.column(1).into_owned(), t]);
    let h_inv = h.try_inverse()?;
    let c = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -radius_m * radius_m));
    let q = h_inv.transpose() * c * h_inv;
    let (a, b, cc, d, e) = (q[(0, 0)], q[(0, 1)], q[(1, 1)], q[(0, 2)], q[(1, 2)]);
    let det = a * cc - b * b;
    if !(det.is_finite() && det.abs() > 0.0) {
        return None;
    }
    let x = (-d * cc + b * e) / det;
    let y = (-a * e + b * d) / det;
    (x.is_finite() && y.is_finite()).then_some(NormalizedPoint::new(x, y))
}

/// The circle whose image is the marker's outline: the disc's rim, or the sphere's silhouette
/// (circle of tangency of the viewing cone). Returns `cam_from_circle` and the radius.
pub(crate) fn outline_circle(
    shape: &Shape,
    cam_from_prim: &Isometry3<f64>,
) -> Option<(Isometry3<f64>, f64)> {
    match *shape {
        Shape::Disc { radius_m } => Some((*cam_from_prim, radius_m)),
        Shape::Sphere { radius_m } => {
            let c = cam_from_prim.translation.vector;
            let dist2 = c.norm_squared();
            if !(dist2 > radius_m * radius_m) {
                return None;
            }
            let k = 1.0 - radius_m * radius_m / dist2;
            let rot = UnitQuaternion::rotation_between(&Vector3::z(), &c).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            });
            Some((
                Isometry3::from_parts((c * k).into(), rot),
                radius_m * k.sqrt(),
            ))
        }
        _ => None,
    }
}

/// Geometry part of a marker truth (everything but the visibility), plus the outline area.
pub(crate) struct MarkerGeometry {
    /// The truth with `visible_fraction` still 0.
    pub truth: MarkerTruth,
    /// Analytic area of the projected outline in pixels² (discs, spheres), `None` otherwise.
    pub outline_area_px2: Option<f64>,
}

/// Number of rim points used for the in-image test.
const RIM_POINTS_IN_IMAGE: usize = 64;
/// Number of rim points of the polygon whose area approximates the projected outline area.
const RIM_POINTS_AREA: usize = 512;

/// Projections of `n` points of a circle; `None` when one is behind the camera.
fn rim_pixels(
    camera: &Camera,
    cam_from_circle: &Isometry3<f64>,
    radius_m: f64,
    n: usize,
) -> Option<Vec<ImagePoint>> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            let p = cam_from_circle * Point3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0);
            camera.project(&p).map(|pr| pr.pixel)
        })
        .collect()
}

/// Compute the geometric truth of a marker.
pub(crate) fn marker_geometry(
    name: &str,
    shape: &Shape,
    cam_from_prim: &Isometry3<f64>,
    camera: &Camera,
) -> MarkerGeometry {
    let centre = Point3::from(cam_from_prim.translation.vector);
    let proj = camera.project(&centre);
    let mut truth = MarkerTruth {
        name: name.to_string(),
        center_px: proj.map(|p| p.pixel),
        centroid_px: None,
        depth_m: proj.map(|p| p.depth_m),
        in_image: false,
        visible_fraction: 0.0,
    };
    let mut outline_area_px2 = None;
    if let Some((cam_from_circle, radius)) = outline_circle(shape, cam_from_prim) {
        if let Some(c) = projected_circle_centre_norm(&cam_from_circle, radius) {
            truth.centroid_px = Some(camera.pixel_from_normalized(c));
            truth.in_image = rim_pixels(camera, &cam_from_circle, radius, RIM_POINTS_IN_IMAGE)
                .is_some_and(|pts| pts.iter().all(|p| camera.contains(p, 0.0)));
            outline_area_px2 =
                rim_pixels(camera, &cam_from_circle, radius, RIM_POINTS_AREA).map(|pts| {
                    let n = pts.len();
                    let twice: f64 = (0..n)
                        .map(|i| {
                            let (p, q) = (pts[i], pts[(i + 1) % n]);
                            p.u_px * q.v_px - q.u_px * p.v_px
                        })
                        .sum();
                    0.5 * twice.abs()
                });
        }
    } else if let Some(h) = shape.local_half_extents_m() {
        truth.in_image = (0..8).all(|k| {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            let p = cam_from_prim * Point3::new(s(1) * h[0], s(2) * h[1], s(4) * h[2]);
            camera
                .project(&p)
                .is_some_and(|pr| camera.contains(&pr.pixel, 0.0))
        });
    }
    MarkerGeometry {
        truth,
        outline_area_px2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fronto-parallel circle projects to a circle centred on the projected centre.
    #[test]
    fn fronto_parallel_centre_is_projected_centre() {
        let pose = Isometry3::translation(0.1, -0.05, 1.0);
        let c = projected_circle_centre_norm(&pose, 0.02).unwrap();
        assert!((c.x_norm - 0.1).abs() < 1e-14 && (c.y_norm + 0.05).abs() < 1e-14);
    }

    /// A tilted circle: the ellipse centre from the conic equals the midpoint of the two extreme
    /// image points of the circle along the tilt direction (computed by projection), and differs
    /// from the projection of the 3-D centre.
    #[test]
    fn tilted_centre_matches_extremes() {
        // Tilt about the x axis: the ellipse's axis of symmetry is x = const.
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(0.8, 0.0, 0.0));
        let r = 0.1;
        let c = projected_circle_centre_norm(&pose, r).unwrap();
        let top = pose * Point3::new(0.0, r, 0.0);
        let bottom = pose * Point3::new(0.0, -r, 0.0);
        let mid_y = 0.5 * (top.y / top.z + bottom.y / bottom.z);
        assert!(c.x_norm.abs() < 1e-14);
        assert!(
            (c.y_norm - mid_y).abs() < 1e-12,
            "{} vs {}",
            c.y_norm,
            mid_y
        );
        assert!(c.y_norm.abs() > 1e-3, "perspective shifts the centre");
        // Crossing the camera plane: no ellipse.
        let close = Isometry3::new(Vector3::new(0.0, 0.0, 0.05), Vector3::new(1.2, 0.0, 0.0));
        assert!(projected_circle_centre_norm(&close, r).is_none());
    }

    #[test]
    fn sphere_silhouette_is_symmetric_about_its_axis() {
        let pose = Isometry3::translation(0.3, 0.0, 1.0);
        let (circle, r) = outline_circle(&Shape::Sphere { radius_m: 0.2 }, &pose).unwrap();
        // Tangency: each rim point p satisfies (p - c)·p = 0 (the ray is tangent).
        for k in 0..8 {
            let a = k as f64;
            let p = circle * Point3::new(r * a.cos(), r * a.sin(), 0.0);
            let c = Point3::new(0.3, 0.0, 1.0);
            assert!(((p - c).dot(&p.coords)).abs() < 1e-12);
            assert!(((p - c).norm() - 0.2).abs() < 1e-12);
        }
    }
}
