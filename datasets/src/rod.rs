//! The rod scene of section V of uncalibrated-peg-in-hole (a 1500 mm × 16 mm rod held by the
//! robot, seen by a 2592x2048 camera with a 15 mm lens on 4.8 µm pixels, optical axis about 20°
//! above the ground) and the exact ground truth of its image features (Fig. 5): the two
//! silhouette edges, the end-face line, the contour points and the vanishing point.
//!
//! Conventions: world z up; the rod's own frame [`ROD_FRAME`] has its origin at the centre of
//! the end face (the tip) and its +z axis along the rod axis, into the rod. The nominal pose puts
//! the tip where the camera sees the end face edge-on (the rod axis is perpendicular to the
//! viewing ray of the tip), so the end face images as a straight segment: the chord between the
//! two contour points. Silhouette truth: the two generators of the cylinder on the planes
//! through the camera centre tangent to it.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::{Camera, ImagePoint};
use vservo_vision::PixelLine;

use crate::error::Result;
use crate::scene::{Material, Primitive, Scene, Shape};

/// Name of the frame the rod is attached to (its tip; +z into the rod).
pub const ROD_FRAME: &str = "rod";
/// Rod length, metres.
pub const ROD_LENGTH_M: f64 = 1.5;
/// Rod diameter, metres.
pub const ROD_DIAMETER_M: f64 = 0.016;
/// Angle between the optical axis and the ground, degrees.
pub const ROD_CAMERA_TILT_DEG: f64 = 20.0;

/// The camera of section V: 2592x2048 px, f = 15 mm / 4.8 µm = 3125 px, centred principal
/// point, no distortion.
pub fn rod_camera() -> Result<Camera> {
    let f = 0.015 / 4.8e-6;
    Camera::new(f, f, 1295.5, 1023.5, 2592, 2048).map_err(|e| {
        crate::error::DatasetsError::InvalidCamera {
            problem: e.to_string(),
        }
    })
}

/// The camera at the world origin looking along world +y, tilted up by
/// [`ROD_CAMERA_TILT_DEG`] (camera x = world x, camera y pointing down).
pub fn rod_cam_from_world() -> Isometry3<f64> {
    let t = ROD_CAMERA_TILT_DEG.to_radians();
    let z = Vector3::new(0.0, t.cos(), t.sin());
    let x = Vector3::x();
    let y = z.cross(&x);
    let world_from_cam = Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&world_from_cam),
    )
    .inverse()
}

/// The rod scene: a light grey Lambert cylinder on a dark background, bright ambient so both
/// silhouettes contrast with the background whatever the light.
pub fn rod_scene() -> Scene {
    Scene {
        primitives: vec![Primitive {
            name: "rod".into(),
            frame: ROD_FRAME.into(),
            frame_from_primitive: Isometry3::translation(0.0, 0.0, 0.5 * ROD_LENGTH_M),
            shape: Shape::Cylinder {
                radius_m: 0.5 * ROD_DIAMETER_M,
                half_length_m: 0.5 * ROD_LENGTH_M,
            },
            material: Material::Lambert {
                rgb: [210, 210, 210],
            },
            is_marker: false,
        }],
        background_rgb: [25, 25, 25],
        ambient: 0.6,
        light_dir_world: [0.3, -0.2, 1.0],
    }
}

/// `cam_from_rod` with the tip at `tip_cam` (camera frame, metres) and the axis along
/// `axis_cam`, made perpendicular to the viewing ray of the tip (end face seen edge-on).
pub fn cam_from_rod_edge_on(tip_cam: Vector3<f64>, axis_cam: Vector3<f64>) -> Isometry3<f64> {
    let ray = tip_cam.normalize();
    let d = (axis_cam - ray * ray.dot(&axis_cam)).normalize();
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts(Translation3::from(tip_cam), rot)
}

/// `world_from_rod` of frame `k` of the motion sequence: the tip moves by (-1.5, -1, 1) mm and
/// the axis turns by about 0.1° per frame from the nominal pose (tip at (0.385, 0.297, 1.1) m in
/// the camera frame, near the bottom-right corner of the image; the rod goes up, left and away
/// across the whole image, its edges meeting at a vanishing point about 7000 px from the
/// principal point), staying edge-on.
pub fn rod_sequence_pose(k: usize) -> Isometry3<f64> {
    let kf = k as f64;
    let tip = Vector3::new(0.385 - 0.0015 * kf, 0.297 - 0.001 * kf, 1.1 + 0.001 * kf);
    let axis = Vector3::new(-0.35 + 0.001 * kf, -0.27, 0.2 - 0.001 * kf);
    rod_cam_from_world().inverse() * cam_from_rod_edge_on(tip, axis)
}

/// Exact image features of the rod (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodTruth {
    /// The two silhouette edges.
    pub edges: [PixelLine; 2],
    /// The end-face line: through the two contour points.
    pub end_face: PixelLine,
    /// Where each edge meets the end face (projections of the rim points of the generators).
    pub contour_points: [ImagePoint; 2],
    /// Vanishing point of the edges (projection of the axis direction), homogeneous pixels.
    pub vanishing_homogeneous: [f64; 3],
    /// The vanishing point when finite.
    pub vanishing: Option<ImagePoint>,
    /// Sagitta of the end-face ellipse (semi-minor axis), pixels: how far the end face departs
    /// from the straight chord.
    pub end_face_sagitta_px: f64,
}

/// The ground truth for the rod at `world_from_rod` seen by `camera` at `cam_from_world`
/// (pinhole, distortion ignored); `None` when the camera is inside the rod or the tip is
/// behind it.
pub fn rod_truth(
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    world_from_rod: &Isometry3<f64>,
) -> Option<RodTruth> {
    let cam_from_rod = cam_from_world * world_from_rod;
    let tip = cam_from_rod.translation.vector;
    let d = cam_from_rod.rotation * Vector3::z();
    let r = 0.5 * ROD_DIAMETER_M;
    // Foot of the perpendicular from the camera centre on the axis.
    let q = tip - d * tip.dot(&d);
    let dist = q.norm();
    if !(dist > r) || !(tip.z > 0.0) {
        return None;
    }
    let e1 = -q / dist;
    let e2 = d.cross(&e1);
    let (c, s) = (r / dist, (1.0 - (r / dist).powi(2)).sqrt());
    let k = camera.k_matrix();
    let k_inv_t = k.try_inverse()?.transpose();
    let mut edges = [PixelLine::from_polar(0.0, 0.0)?; 2];
    let mut contour = [ImagePoint::default(); 2];
    for (i, sign) in [1.0, -1.0].iter().enumerate() {
        // Tangent generator through T = q + r (c e1 ± s e2), direction d.
        let t = q + (e1 * c + e2 * (sign * s)) * r;
        let n = t.cross(&d);
        let l = k_inv_t * n;
        edges[i] = PixelLine::from_coefficients(l.x, l.y, l.z)?;
        // Its point on the end-face plane (through the tip, normal d).
        let p = t + d * (tip - t).dot(&d);
        contour[i] = camera.project(&Point3::from(p))?.pixel;
    }
    let end_face = PixelLine::through_points(&contour[0], &contour[1])?;
    let v = k * d;
    let vanishing = (v.z.abs() > 1e-12).then(|| ImagePoint::new(v.x / v.z, v.y / v.z));
    let r_px = camera.fx_px * r / tip.norm();
    let sagitta = r_px * d.dot(&tip.normalize()).abs();
    Some(RodTruth {
        edges,
        end_face,
        contour_points: contour,
        vanishing_homogeneous: [v.x, v.y, v.z],
        vanishing,
        end_face_sagitta_px: sagitta,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{render, RenderOptions};
    use crate::scene::FramePoses;

    #[test]
    fn truth_is_consistent_and_the_rod_is_rendered_where_the_truth_says() {
        let cam = rod_camera().unwrap();
        assert!((cam.fx_px - 3125.0).abs() < 1e-9);
        let pose = rod_sequence_pose(0);
        let truth = rod_truth(&cam, &rod_cam_from_world(), &pose).unwrap();
        assert!(truth.end_face_sagitta_px < 1e-6);
        // The contour points lie on their edges, the edges meet at the vanishing point.
        for i in 0..2 {
            assert!(
                truth.edges[i]
                    .signed_distance_px(&truth.contour_points[i])
                    .abs()
                    < 1e-6
            );
        }
        let vp = truth.vanishing.unwrap();
        for e in &truth.edges {
            assert!(e.signed_distance_px(&vp).abs() < 1e-6 * (1.0 + vp.u_px.hypot(vp.v_px)));
        }
        // Width at the tip: about 2 f r / distance (42 px), stretched off-axis.
        let w = truth.contour_points[0].distance_px(&truth.contour_points[1]);
        assert!(w > 38.0 && w < 50.0, "{w}");
        // Render a crop-sized camera around the tip: inside the rod is bright, outside dark.
        let mut poses = FramePoses::new();
        poses.insert(ROD_FRAME.into(), pose);
        let out = render(
            &rod_scene(),
            &poses,
            &cam,
            &rod_cam_from_world(),
            &RenderOptions {
                supersample: 1,
                ..RenderOptions::default()
            },
        )
        .unwrap();
        let mid = ImagePoint::new(
            0.5 * (truth.contour_points[0].u_px + truth.contour_points[1].u_px),
            0.5 * (truth.contour_points[0].v_px + truth.contour_points[1].v_px),
        );
        let [du, dv] = truth.edges[0].direction();
        let sign = if truth.end_face.signed_distance_px(&vp) > 0.0 {
            1.0
        } else {
            -1.0
        };
        let [nu, nv] = truth.end_face.normal();
        let inside = ImagePoint::new(mid.u_px + sign * 10.0 * nu, mid.v_px + sign * 10.0 * nv);
        let outside = ImagePoint::new(mid.u_px - sign * 10.0 * nu, mid.v_px - sign * 10.0 * nv);
        let px = |p: &ImagePoint| {
            out.image
                .get_pixel(p.u_px.round() as u32, p.v_px.round() as u32)[0]
        };
        assert!(px(&inside) > 100, "{} {du} {dv}", px(&inside));
        assert!(px(&outside) < 40, "{}", px(&outside));
    }
}
