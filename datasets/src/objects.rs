//! Held objects of the dual-arm experiments (section 6 of dual-arm-multicamera-ibvs): plug,
//! socket, cup and lid as renderer primitives attached to a tool frame, and the ground truth of
//! their object features (centerline, terminal point, tip mark; section 4.1, Eq. 9-13).
//!
//! Object frame convention: the primitives are attached to the named frame given to the
//! constructor (the tool frame of an arm); `z` is the object's axis, pointing out of the gripper.
//! All geometry of [`HeldObject`] is in that frame, metres.
//!
//! Ground truth ([`centerline_truth`]) is computed for a distortion-free pinhole (the camera's
//! distortion is ignored: with distortion the image of a 3-D line is a curve). Under perspective
//! the two silhouette edges of a cylinder are the images of its two tangent planes through the
//! camera centre; their image-plane angle bisector is NOT the projection of the 3-D axis (the
//! offset grows with the lateral position of the object in the view and with `radius / depth`:
//! about 0.3-0.6 px for a 20 mm radius at 0.4 m, 25° off the optical axis, f = 600 px). An
//! image-only estimator (silhouette edges, region moments) measures the bisector, so
//! [`CenterlineTruth::bisector_px`] is the reference for the measured centerline; the projected
//! axis is reported too, with the difference.

use crate::marker_truth::projected_circle_centre_norm;
use crate::scene::{Material, Primitive, Shape};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImageLine, ImagePoint, MIN_DEPTH_M};

/// Terminal point of the plug along the tool axis (end-face centre), metres (section 6.2).
pub const PLUG_TERMINAL_M: f64 = 0.245;
/// Terminal point of the socket along the tool axis (end-face centre), metres (section 6.2).
pub const SOCKET_TERMINAL_M: f64 = 0.252;
/// Terminal point of the lid along the tool axis, metres (section 6.3).
pub const LID_TERMINAL_M: f64 = 0.155;
/// Offset of the cup's terminal point along the tool axis ("165 mm in parallel"), metres.
pub const CUP_TERMINAL_PARALLEL_M: f64 = 0.165;
/// Offset of the cup's terminal point across the tool axis, along tool +x ("124 mm in
/// vertical"), metres.
pub const CUP_TERMINAL_VERTICAL_M: f64 = 0.124;
/// Where the body of plug, socket and lid starts along the tool axis (the gripper's fingers end
/// there), metres.
pub const BODY_START_M: f64 = 0.06;
/// Plug body colour (orange; OpenCV HSV about (14, 233, 230)).
pub const PLUG_RGB: [u8; 3] = [230, 120, 20];
/// Socket body colour (blue; OpenCV HSV about (114, 220, 220)).
pub const SOCKET_RGB: [u8; 3] = [30, 70, 220];
/// Cup body colour (red; OpenCV HSV about (0, 217, 200)).
pub const CUP_RGB: [u8; 3] = [200, 30, 30];
/// Lid body colour, its handle's (yellow; OpenCV HSV about (27, 220, 220)).
pub const LID_RGB: [u8; 3] = [220, 200, 30];
/// Colour of the lid's disc (light grey: outside every body and mark colour range).
pub const LID_DISC_RGB: [u8; 3] = [170, 170, 170];
/// Tip mark colour of every object (magenta; OpenCV HSV about (154, 222, 230)), drawn flat
/// (unlit) so its colour does not depend on the light.
pub const TIP_RGB: [u8; 3] = [230, 30, 200];
/// Colour of the plug's pins.
pub const PIN_RGB: [u8; 3] = [170, 170, 175];
/// Colour of the socket's holes (dark discs on its end face).
pub const HOLE_RGB: [u8; 3] = [15, 15, 15];
/// Radius of the tip mark disc, metres.
pub const TIP_MARK_RADIUS_M: f64 = 0.004;
/// Height of the tip-mark disc above the body's side surface, metres.
pub const TIP_MARK_LIFT_M: f64 = 0.0003;
/// Distance of the tip-mark centre from the end face along the axis, metres.
pub const TIP_MARK_FROM_END_M: f64 = 0.007;

/// An object held by a gripper, in the attached frame (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldObject {
    /// Renderer primitives, all attached to the object's frame. The tip mark is an
    /// `is_marker` primitive (named `<prefix>tip`), so [`crate::render()`] reports its truth.
    pub primitives: Vec<Primitive>,
    /// Start of the body on its axis (the end next to the gripper), metres.
    pub axis_start_m: Point3<f64>,
    /// Terminal point: centre of the end face (cup: centre of the rim), metres.
    pub terminal_m: Point3<f64>,
    /// Centre of the tip-mark disc, metres.
    pub tip_mark_m: Point3<f64>,
    /// Pose of the tip-mark disc (its local z = disc normal) in the object's frame.
    pub frame_from_tip_mark: Isometry3<f64>,
    /// Radius of the tip-mark disc, metres.
    pub tip_mark_radius_m: f64,
    /// Radius of the cylindrical body whose silhouette gives the centerline, metres.
    pub radius_m: f64,
    /// Body colour.
    pub body_rgb: [u8; 3],
    /// Tip-mark colour.
    pub tip_rgb: [u8; 3],
}

fn cylinder(
    name: String,
    frame: &str,
    pose: Isometry3<f64>,
    radius_m: f64,
    length_m: f64,
    material: Material,
) -> Primitive {
    Primitive {
        name,
        frame: frame.to_string(),
        frame_from_primitive: pose,
        shape: Shape::Cylinder {
            radius_m,
            half_length_m: 0.5 * length_m,
        },
        material,
        is_marker: false,
    }
}

fn disc(
    name: String,
    frame: &str,
    pose: Isometry3<f64>,
    radius_m: f64,
    rgb: [u8; 3],
    is_marker: bool,
) -> Primitive {
    Primitive {
        name,
        frame: frame.to_string(),
        frame_from_primitive: pose,
        shape: Shape::Disc { radius_m },
        material: Material::Flat { rgb },
        is_marker,
    }
}

/// A cylindrical body along `axis` (unit, object frame) from `start` to `terminal`, with its tip
/// mark on the side surface in direction `radial` (unit, ⟂ axis), [`TIP_MARK_FROM_END_M`] from
/// the end face.
struct BodySpec<'a> {
    frame: &'a str,
    prefix: &'a str,
    start: Point3<f64>,
    terminal: Point3<f64>,
    radius_m: f64,
    body_rgb: [u8; 3],
    radial: Vector3<f64>,
}

/// Rotation taking local z to `dir` (unit).
fn z_to(dir: &Vector3<f64>) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), dir).unwrap_or_else(|| {
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

fn body(spec: BodySpec<'_>) -> HeldObject {
    let axis = spec.terminal - spec.start;
    let length = axis.norm();
    let dir = axis / length;
    let mid = spec.start + 0.5 * axis;
    let body = cylinder(
        format!("{}body", spec.prefix),
        spec.frame,
        Isometry3::from_parts(mid.coords.into(), z_to(&dir)),
        spec.radius_m,
        length,
        Material::Lambert { rgb: spec.body_rgb },
    );
    let tip_centre =
        spec.terminal - TIP_MARK_FROM_END_M * dir + (spec.radius_m + TIP_MARK_LIFT_M) * spec.radial;
    let frame_from_tip_mark = Isometry3::from_parts(tip_centre.coords.into(), z_to(&spec.radial));
    let tip = disc(
        format!("{}tip", spec.prefix),
        spec.frame,
        frame_from_tip_mark,
        TIP_MARK_RADIUS_M,
        TIP_RGB,
        true,
    );
    HeldObject {
        primitives: vec![body, tip],
        axis_start_m: spec.start,
        terminal_m: spec.terminal,
        tip_mark_m: tip_centre,
        frame_from_tip_mark,
        tip_mark_radius_m: TIP_MARK_RADIUS_M,
        radius_m: spec.radius_m,
        body_rgb: spec.body_rgb,
        tip_rgb: TIP_RGB,
    }
}

impl HeldObject {
    /// The plug of section 6.2 held by the right arm: orange cylinder of radius 20 mm from
    /// z = [`BODY_START_M`] to the end face at z = [`PLUG_TERMINAL_M`], two grey pins (radius
    /// 2.5 mm, 12 mm long) protruding from the end face at y = ±8 mm, magenta tip mark on the
    /// side surface at +x. Primitive names start with `prefix`.
    pub fn plug(frame: &str, prefix: &str) -> HeldObject {
        let mut o = body(BodySpec {
            frame,
            prefix,
            start: Point3::new(0.0, 0.0, BODY_START_M),
            terminal: Point3::new(0.0, 0.0, PLUG_TERMINAL_M),
            radius_m: 0.02,
            body_rgb: PLUG_RGB,
            radial: Vector3::x(),
        });
        for (k, y) in [0.008, -0.008].into_iter().enumerate() {
            o.primitives.push(cylinder(
                format!("{prefix}pin{k}"),
                frame,
                Isometry3::translation(0.0, y, PLUG_TERMINAL_M + 0.006),
                0.0025,
                0.012,
                Material::Lambert { rgb: PIN_RGB },
            ));
        }
        o
    }

    /// The socket of section 6.2 held by the left arm: blue cylinder of radius 20 mm from
    /// z = [`BODY_START_M`] to the end face at z = [`SOCKET_TERMINAL_M`], two dark discs (the
    /// holes, radius 3 mm) on the end face at y = ±8 mm, magenta tip mark at +x.
    pub fn socket(frame: &str, prefix: &str) -> HeldObject {
        let mut o = body(BodySpec {
            frame,
            prefix,
            start: Point3::new(0.0, 0.0, BODY_START_M),
            terminal: Point3::new(0.0, 0.0, SOCKET_TERMINAL_M),
            radius_m: 0.02,
            body_rgb: SOCKET_RGB,
            radial: Vector3::x(),
        });
        for (k, y) in [0.008, -0.008].into_iter().enumerate() {
            o.primitives.push(disc(
                format!("{prefix}hole{k}"),
                frame,
                Isometry3::translation(0.0, y, SOCKET_TERMINAL_M + 0.0002),
                0.003,
                HOLE_RGB,
                false,
            ));
        }
        o
    }

    /// The cup of section 6.3, held "in vertical" by the left arm: a red cylinder (radius
    /// 30 mm, 220 mm tall: longer than wide also where the lid hides its top, so that its image
    /// region has a clear major axis) whose axis is tool +x, at z = [`CUP_TERMINAL_PARALLEL_M`] along the
    /// tool axis; its terminal point is the centre of the open rim at x =
    /// [`CUP_TERMINAL_VERTICAL_M`] (so `axis_start_m` → `terminal_m` is the cup's axis, not the
    /// tool's). Tip mark on the side at +z (away from the gripper). A cylinder, not a box: the
    /// paper does not describe the cup's shape.
    pub fn cup(frame: &str, prefix: &str) -> HeldObject {
        let z = CUP_TERMINAL_PARALLEL_M;
        body(BodySpec {
            frame,
            prefix,
            start: Point3::new(CUP_TERMINAL_VERTICAL_M - 0.22, 0.0, z),
            terminal: Point3::new(CUP_TERMINAL_VERTICAL_M, 0.0, z),
            radius_m: 0.03,
            body_rgb: CUP_RGB,
            radial: Vector3::z(),
        })
    }

    /// The lid of section 6.3 held by the right arm: a yellow handle (radius 10 mm) from
    /// z = [`BODY_START_M`] to z = 0.14 m and the lid itself, a grey disc ([`LID_DISC_RGB`],
    /// radius 42 mm, 15 mm thick) up to the terminal point z = [`LID_TERMINAL_M`]. `radius_m`
    /// is the handle's (its silhouette gives the centerline: the body colour is the handle's
    /// only); tip mark on the disc's rim at +x, about two handle widths off the centerline.
    pub fn lid(frame: &str, prefix: &str) -> HeldObject {
        let lid_r = 0.042;
        let mut o = body(BodySpec {
            frame,
            prefix,
            start: Point3::new(0.0, 0.0, 0.14),
            terminal: Point3::new(0.0, 0.0, LID_TERMINAL_M),
            radius_m: lid_r,
            body_rgb: LID_RGB,
            radial: Vector3::x(),
        });
        // The disc is grey: the body colour is the handle's only, so the body region is long
        // and thin in every view (a yellow disc seen from above is nearly round, and with the
        // handle on it the region's major axis flips between the disc's and the handle's).
        o.primitives[0].material = Material::Lambert { rgb: LID_DISC_RGB };
        o.primitives.push(cylinder(
            format!("{prefix}handle"),
            frame,
            Isometry3::translation(0.0, 0.0, 0.5 * (BODY_START_M + 0.14)),
            0.01,
            0.14 - BODY_START_M,
            Material::Lambert { rgb: LID_RGB },
        ));
        o.axis_start_m = Point3::new(0.0, 0.0, BODY_START_M);
        o.radius_m = 0.01;
        o
    }

    /// Unit axis direction (start → terminal), object frame.
    pub fn axis_dir(&self) -> Vector3<f64> {
        (self.terminal_m - self.axis_start_m).normalize()
    }
}

/// Ground truth of the object features in one view (zero distortion, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CenterlineTruth {
    /// Image of the 3-D axis (plane through the camera centre and the axis).
    pub axis_px: ImageLine,
    /// The two silhouette lines of the (infinite) cylinder: images of the two planes through the
    /// camera centre tangent to it.
    pub silhouette_px: [ImageLine; 2],
    /// Angle bisector of the two silhouette lines (the one between them): the reference for an
    /// image-based centerline.
    pub bisector_px: ImageLine,
    /// Projection of the terminal point.
    pub terminal_px: ImagePoint,
    /// Projection of the axis start.
    pub axis_start_px: ImagePoint,
    /// Centre of the image ellipse of the tip-mark disc (= centroid of its drawn area).
    pub tip_mark_px: ImagePoint,
    /// Projection of the 3-D centre of the tip mark.
    pub tip_mark_center_px: ImagePoint,
    /// Projected end diameter `l` of Eq. 13: distance between the silhouette lines measured
    /// along the bisector's normal through the projected terminal point, pixels.
    pub end_diameter_px: f64,
    /// Depth of the terminal point, metres.
    pub terminal_depth_m: f64,
    /// Angle between the bisector and the projected axis, radians (≥ 0).
    pub bisector_axis_angle_rad: f64,
    /// Distance between the bisector and the projected axis at the image of the axis midpoint,
    /// pixels (≥ 0).
    pub bisector_axis_offset_px: f64,
}

/// A pixel line from the normal `n` (camera frame) of a plane through the camera centre:
/// `n · (x, y, 1) = 0` on the normalised plane. Canonical form: θ in (-π/2, π/2].
fn line_from_plane_normal(camera: &Camera, n: &Vector3<f64>) -> Option<ImageLine> {
    // x = (u - cx)/fx, y = (v - cy)/fy.
    let a = n.x / camera.fx_px;
    let b = n.y / camera.fy_px;
    let c = n.z - n.x * camera.cx_px / camera.fx_px - n.y * camera.cy_px / camera.fy_px;
    let k = a.hypot(b);
    if !(k.is_finite() && k > 0.0) {
        return None;
    }
    Some(canonical_line(camera, a / k, b / k, -c / k))
}

/// `ImageLine` from the pixel normal (nu, nv) (unit) and ρ, with θ in (-π/2, π/2].
pub(crate) fn canonical_line(camera: &Camera, nu: f64, nv: f64, rho: f64) -> ImageLine {
    let (mut nu, mut nv, mut rho) = (nu, nv, rho);
    if nu < 0.0 || (nu == 0.0 && nv < 0.0) {
        nu = -nu;
        nv = -nv;
        rho = -rho;
    }
    let theta = nv.atan2(nu);
    ImageLine::from_polar_px(
        rho,
        theta,
        camera.fx_px,
        camera.fy_px,
        camera.cx_px,
        camera.cy_px,
    )
}

/// Internal angle bisector of two pixel lines (normals flipped to agree first).
fn bisector(camera: &Camera, l1: &ImageLine, l2: &ImageLine) -> Option<ImageLine> {
    let n1 = (l1.theta_rad.cos(), l1.theta_rad.sin(), l1.rho_px);
    let mut n2 = (l2.theta_rad.cos(), l2.theta_rad.sin(), l2.rho_px);
    if n1.0 * n2.0 + n1.1 * n2.1 < 0.0 {
        n2 = (-n2.0, -n2.1, -n2.2);
    }
    let (a, b, r) = (n1.0 + n2.0, n1.1 + n2.1, n1.2 + n2.2);
    let k = a.hypot(b);
    (k > 1e-12).then(|| canonical_line(camera, a / k, b / k, r / k))
}

fn pinhole_pixel(camera: &Camera, p: &Point3<f64>) -> Option<ImagePoint> {
    (p.z > MIN_DEPTH_M).then(|| {
        ImagePoint::new(
            camera.fx_px * p.x / p.z + camera.cx_px,
            camera.fy_px * p.y / p.z + camera.cy_px,
        )
    })
}

fn line_point_distance(l: &ImageLine, p: &ImagePoint) -> f64 {
    l.signed_distance_px(p).abs()
}

/// Ground truth of the object features of `object` seen by `camera` (its distortion ignored)
/// when the object's frame is at `cam_from_frame`: the image of the axis, the exact silhouette
/// lines (tangent planes from the camera centre), their bisector, the projected terminal point,
/// the tip-mark centroid and the projected end diameter `l` (Eq. 13).
///
/// `None` when the terminal point, the axis start or the tip mark is not in front of the camera,
/// or the camera centre is inside the cylinder, or the axis points at the camera centre.
pub fn centerline_truth(
    camera: &Camera,
    cam_from_frame: &Isometry3<f64>,
    object: &HeldObject,
) -> Option<CenterlineTruth> {
    let start = cam_from_frame * object.axis_start_m;
    let terminal = cam_from_frame * object.terminal_m;
    let d = (terminal - start).try_normalize(1e-12)?;
    let a_perp = start.coords - start.coords.dot(&d) * d;
    let dist = a_perp.norm();
    let r = object.radius_m;
    if !(dist > r) {
        return None;
    }
    let e1 = a_perp / dist;
    let e2 = d.cross(&e1);
    let cos_phi = r / dist;
    let sin_phi = (1.0 - cos_phi * cos_phi).sqrt();
    let n_plus = cos_phi * e1 + sin_phi * e2;
    let n_minus = cos_phi * e1 - sin_phi * e2;
    let s1 = line_from_plane_normal(camera, &n_plus)?;
    let s2 = line_from_plane_normal(camera, &n_minus)?;
    let axis_n = start.coords.cross(&d);
    let axis_px = line_from_plane_normal(camera, &axis_n)?;
    let bis = bisector(camera, &s1, &s2)?;
    let terminal_px = pinhole_pixel(camera, &terminal)?;
    let axis_start_px = pinhole_pixel(camera, &start)?;
    let cam_from_tip = cam_from_frame * object.frame_from_tip_mark;
    let tip_norm = projected_circle_centre_norm(&cam_from_tip, object.tip_mark_radius_m)?;
    let tip_mark_px = ImagePoint::new(
        camera.fx_px * tip_norm.x_norm + camera.cx_px,
        camera.fy_px * tip_norm.y_norm + camera.cy_px,
    );
    let tip_mark_center_px = pinhole_pixel(camera, &(cam_from_frame * object.tip_mark_m))?;
    // l: the two silhouette lines cut along the bisector's normal through the terminal point.
    let (nu, nv) = (bis.theta_rad.cos(), bis.theta_rad.sin());
    let cut = |l: &ImageLine| {
        // Point terminal + s (nu, nv) on l: (terminal + s n)·n_l = rho_l.
        let (lu, lv) = (l.theta_rad.cos(), l.theta_rad.sin());
        let den = nu * lu + nv * lv;
        (l.rho_px - terminal_px.u_px * lu - terminal_px.v_px * lv) / den
    };
    let end_diameter_px = (cut(&s1) - cut(&s2)).abs();
    let mid = pinhole_pixel(
        camera,
        &Point3::from(0.5 * (start.coords + terminal.coords)),
    )?;
    let mut dtheta = (bis.theta_rad - axis_px.theta_rad).abs() % std::f64::consts::PI;
    if dtheta > 0.5 * std::f64::consts::PI {
        dtheta = std::f64::consts::PI - dtheta;
    }
    let foot = {
        let s = axis_px.signed_distance_px(&mid);
        ImagePoint::new(
            mid.u_px - s * axis_px.theta_rad.cos(),
            mid.v_px - s * axis_px.theta_rad.sin(),
        )
    };
    let truth = CenterlineTruth {
        axis_px,
        silhouette_px: [s1, s2],
        bisector_px: bis,
        terminal_px,
        axis_start_px,
        tip_mark_px,
        tip_mark_center_px,
        end_diameter_px,
        terminal_depth_m: terminal.z,
        bisector_axis_angle_rad: dtheta,
        bisector_axis_offset_px: line_point_distance(&bis, &foot),
    };
    end_diameter_px.is_finite().then_some(truth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn cam() -> Camera {
        Camera::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap()
    }

    #[test]
    fn silhouette_lines_are_tangent_and_symmetric_on_axis() {
        // Axis vertical in the image (along camera y), centred: the bisector is the axis.
        let pose = Isometry3::new(
            Vector3::new(0.0, -0.15, 0.5),
            Vector3::new(-FRAC_PI_2, 0.0, 0.0),
        );
        let o = HeldObject::plug("t", "p");
        let t = centerline_truth(&cam(), &pose, &o).unwrap();
        assert!(t.axis_px.theta_rad.abs() < 1e-12, "{:?}", t.axis_px);
        assert!((t.axis_px.rho_px - 320.0).abs() < 1e-9);
        assert!(t.bisector_axis_offset_px < 1e-9 && t.bisector_axis_angle_rad < 1e-12);
        // Width: 2 f r / sqrt(z² - r²) at depth 0.5.
        let w = 2.0 * 600.0 * 0.02 / (0.25f64 - 0.0004).sqrt();
        assert!(
            (t.end_diameter_px - w).abs() < 1e-6,
            "{} vs {w}",
            t.end_diameter_px
        );
    }

    #[test]
    fn off_axis_bisector_differs_from_projected_axis() {
        // Axis vertical in the image, 0.2 m to the right at 0.4 m: perspective shifts the
        // bisector outward by f (tan(a+b) + tan(a-b))/2 - f tan(a).
        let pose = Isometry3::new(
            Vector3::new(0.2, -0.15, 0.4),
            Vector3::new(-FRAC_PI_2, 0.0, 0.0),
        );
        let o = HeldObject::plug("t", "p");
        let t = centerline_truth(&cam(), &pose, &o).unwrap();
        let a = (0.2f64 / 0.4).atan();
        let b = (0.02 / 0.2f64.hypot(0.4)).asin();
        let mid = 0.5 * ((a + b).tan() + (a - b).tan());
        let expect = 600.0 * (mid - a.tan());
        assert!(
            (t.bisector_axis_offset_px - expect).abs() < 1e-6,
            "{} vs {expect}",
            t.bisector_axis_offset_px
        );
        assert!(t.bisector_axis_offset_px > 0.5);
    }
}
