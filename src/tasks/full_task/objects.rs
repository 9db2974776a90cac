//! The held objects of the full task (plug and socket, cup and lid), their tip marks and spins.

#[allow(unused_imports)]
use super::*;
use crate::tasks::pre_align::scenario::{PreAlignScenario, Side};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use vservo_datasets::HeldObject;
use vservo_vision::ObjectParams;

/// Seed offset of the mobile camera's calibration-error draw.
pub(super) const MOBILE_CALIBRATION_STREAM: u64 = 0xCA1B_0000_0000_0002;

/// The object's frame in its tool frame: origin at the terminal point, z along its axis (start
/// to terminal), x towards its tip mark (the mark's direction across the axis).
pub fn tool_from_object(o: &HeldObject) -> Isometry3<f64> {
    let z = o.axis_dir();
    let radial = (o.tip_mark_m - o.terminal_m) - z * (o.tip_mark_m - o.terminal_m).dot(&z);
    let x = radial.try_normalize(1e-12).unwrap_or_else(|| {
        z.cross(&Vector3::x())
            .try_normalize(1e-12)
            .unwrap_or(Vector3::y())
    });
    let y = z.cross(&x);
    let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        o.terminal_m.coords.into(),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The object turned about its own axis by `spin_rad`: primitives and model points (for an
/// object whose axis is the tool's z axis, a turn about tool z).
pub fn spun(o: HeldObject, spin_rad: f64) -> HeldObject {
    let axis = nalgebra::Unit::new_normalize(o.axis_dir());
    let t = o.terminal_m.coords;
    let r = Isometry3::from_parts(t.into(), UnitQuaternion::identity())
        * Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&axis, spin_rad),
        )
        * Isometry3::from_parts((-t).into(), UnitQuaternion::identity());
    moved(o, &r)
}

/// `o` moved rigidly in its frame by `m` (`frame_from_moved = m * frame_from_nominal`):
/// primitives and model points.
pub fn moved(mut o: HeldObject, m: &Isometry3<f64>) -> HeldObject {
    for p in &mut o.primitives {
        p.frame_from_primitive = m * p.frame_from_primitive;
    }
    o.axis_start_m = m * o.axis_start_m;
    o.terminal_m = m * o.terminal_m;
    o.tip_mark_m = m * o.tip_mark_m;
    o.frame_from_tip_mark = m * o.frame_from_tip_mark;
    o
}

/// The spin about the object's axis that turns its tip mark towards base +z (the cameras look
/// down on the workspace) at a tool pose.
pub fn spin_towards_up(base_from_tool: &Isometry3<f64>, o: &HeldObject) -> f64 {
    let f = tool_from_object(o);
    let up = f.rotation.inverse() * (base_from_tool.rotation.inverse() * Vector3::z());
    up.y.atan2(up.x)
}

/// The spin (about its axis, rad) that turns an object's tip mark towards a weighted bisector
/// of the directions from the object's terminal point to the head camera (weight
/// `head_weight`) and to the mobile camera (weight 1), at the taught pose of arm `arm` of
/// `s1`; the mobile camera's eye is where `mobile` mounts it (beside the right tool).
pub fn spin_towards_cameras(
    s1: &PreAlignScenario,
    mobile: &MobileCameraSpec,
    arm: usize,
    o: &HeldObject,
    head_weight: f64,
) -> f64 {
    let head_eye = Point3::from(s1.camera.eye_base_m);
    let right = s1
        .arms
        .iter()
        .position(|a| a.side == Side::Right)
        .unwrap_or(1);
    let mobile_eye = Point3::from(
        s1.arms[right].taught_base_from_tool().translation.vector
            + Vector3::from(mobile.eye_from_tool_base_m),
    );
    let f = s1.arms[arm].taught_base_from_tool() * tool_from_object(o);
    let p = Point3::from(f.translation.vector);
    let d: Vector3<f64> = head_weight * (head_eye - p).normalize() + (mobile_eye - p).normalize();
    let local: Vector3<f64> = f.rotation.inverse() * d;
    local.y.atan2(local.x)
}

/// Which pair of objects the full task aligns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectPair {
    /// Plug (right arm) and socket (left arm), section 6.2.
    #[default]
    PlugSocket,
    /// Lid (right arm, the moving "plug" role) and cup (left arm, held still), section 6.3.
    CupLid,
}

impl ObjectPair {
    /// (moving object on the right tool, still object on the left tool), spun about their axes.
    pub fn objects(self, right_spin_rad: f64, left_spin_rad: f64) -> (HeldObject, HeldObject) {
        match self {
            ObjectPair::PlugSocket => objects(right_spin_rad, left_spin_rad),
            ObjectPair::CupLid => {
                let mut lid = HeldObject::lid("right_tool", "lid/");
                recolour_tip(&mut lid, "lid/tip", LID_TIP_RGB);
                // Both cameras look down on the lid: its mark goes on the top face, 10 mm in
                // from the rim (on the 15 mm rim the head camera hardly sees it).
                let top_z = lid.terminal_m.z - 0.015;
                place_tip_mark(
                    &mut lid,
                    Point3::new(0.032, 0.0, top_z - TIP_MARK_LIFT_M),
                    -Vector3::z(),
                    CUP_LID_TIP_RADIUS_M,
                );
                // The cup's mark 90 mm below the rim, where the lid above does not hide it.
                let mut cup = HeldObject::cup("left_tool", "cup/");
                let (dir, t, r) = (cup.axis_dir(), cup.terminal_m, cup.radius_m);
                let radial = Vector3::z();
                place_tip_mark(
                    &mut cup,
                    t - 0.09 * dir + (r + TIP_MARK_LIFT_M) * radial,
                    radial,
                    CUP_LID_TIP_RADIUS_M,
                );
                (spun(lid, right_spin_rad), spun(cup, left_spin_rad))
            }
        }
    }
}

/// Radius of the cup's and the lid's tip marks, m: a choice, 1.5x the plug's and socket's
/// 4 mm marks; not compared against the smaller marks on cup-lid.
pub const CUP_LID_TIP_RADIUS_M: f64 = 0.006;

/// Height of a tip mark above its surface, m (as the datasets objects).
pub(super) const TIP_MARK_LIFT_M: f64 = vservo_datasets::objects::TIP_MARK_LIFT_M;

/// Moves the tip mark of `o` (the primitive named `*tip`) to `centre_m` (object frame) facing
/// `normal` (unit), with radius `radius_m`.
pub(super) fn place_tip_mark(
    o: &mut HeldObject,
    centre_m: Point3<f64>,
    normal: Vector3<f64>,
    radius_m: f64,
) {
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &normal).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let pose = Isometry3::from_parts(centre_m.coords.into(), rot);
    for p in o.primitives.iter_mut().filter(|p| p.name.ends_with("tip")) {
        p.frame_from_primitive = pose;
        p.shape = vservo_datasets::Shape::Disc { radius_m };
    }
    o.tip_mark_m = centre_m;
    o.frame_from_tip_mark = pose;
    o.tip_mark_radius_m = radius_m;
}

/// Colour of the lid's tip mark (blue: the lid is yellow, the cup's mark magenta).
pub const LID_TIP_RGB: [u8; 3] = [30, 70, 220];

/// Gives the primitive `name` of `o` (its tip mark) the colour `rgb`.
pub(super) fn recolour_tip(o: &mut HeldObject, name: &str, rgb: [u8; 3]) {
    for p in o.primitives.iter_mut().filter(|p| p.name == name) {
        p.material = match p.material.clone() {
            vservo_datasets::Material::Lambert { .. } => vservo_datasets::Material::Lambert { rgb },
            _ => vservo_datasets::Material::Flat { rgb },
        };
    }
    o.tip_rgb = rgb;
}

/// The plug (right tool) and the socket (left tool, yellow tip mark), spun about their axes.
pub fn objects(plug_spin_rad: f64, socket_spin_rad: f64) -> (HeldObject, HeldObject) {
    let mut socket = HeldObject::socket("left_tool", "socket/");
    recolour_tip(&mut socket, "socket/tip", SOCKET_TIP_RGB);
    (
        spun(HeldObject::plug("right_tool", "plug/"), plug_spin_rad),
        spun(socket, socket_spin_rad),
    )
}

/// Socket measurement with the yellow tip mark (OpenCV hue 22-34).
pub fn socket_params() -> ObjectParams {
    ObjectParams {
        tip_hsv_low: [22, 100, 60],
        tip_hsv_high: [34, 255, 255],
        ..ObjectParams::socket()
    }
}
