//! The peg-in-hole layout of sections II-C and V of uncalibrated-peg-in-hole: the eye-to-hand
//! camera of [`crate::rod`] under the magazine, the transition frame `O_m` (the rod pose at
//! which the desired features are sampled), the probe with its 18 mm opening at a known
//! transform from `O_m`, the rotation plate carrying the robot, and the insertion check
//! (lateral tip error and tilt against the clearance).
//!
//! Frames follow [`crate::rod`]: world z up, the camera at the world origin looking along +y
//! tilted up by 20°, the rod frame at the tip with +z along the axis into the rod (the tip
//! leads along −z). The robot itself (KUKA KR210) is placed by the root package, which owns the
//! kinematics; this module holds only geometry.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::rod::{cam_from_rod_edge_on, rod_cam_from_world, ROD_DIAMETER_M};

/// Diameter of the probe opening, metres (section V).
pub const PROBE_OPENING_DIAMETER_M: f64 = 0.018;

/// The layout of the magazine, in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PegInHoleLayout {
    /// The rod tip at `O_m`, camera frame.
    pub om_tip_cam_m: [f64; 3],
    /// The rod axis at `O_m` (into the rod), camera frame; made perpendicular to the viewing
    /// ray of the tip so the end face is seen edge-on.
    pub om_axis_cam: [f64; 3],
    /// The probe frame in `O_m` (the rod frame at `O_m`): z is the probe axis (the rod enters
    /// along −z), the origin the centre of the opening. Default: 100 mm straight ahead of the
    /// tip. A lateral offset `d` would turn the uncontrolled roll of the rod about its axis
    /// (the features ignore it, section IV-A-1) into a lateral error of `d · roll`.
    pub om_from_probe_xyz_m: [f64; 3],
    /// Diameter of the opening, metres.
    pub probe_opening_diameter_m: f64,
    /// Length of the opening the rod must pass (a bore), metres.
    pub probe_bore_length_m: f64,
    /// The phase-3 PTP stops the tip this far in front of the opening before inserting, metres.
    pub probe_standoff_m: f64,
    /// How deep the tip is inserted (past the entry plane), metres.
    pub insertion_depth_m: f64,
    /// Radius of the rotation plate (plate axis to robot base), metres (paper: about 2 m).
    pub plate_radius_m: f64,
    /// Largest repeat error of the rod tip caused by the plate encoder, metres (paper: 50 mm).
    pub plate_tip_error_max_m: f64,
}

impl Default for PegInHoleLayout {
    fn default() -> Self {
        Self {
            om_tip_cam_m: [0.30, 0.22, 1.1],
            om_axis_cam: [-0.35, -0.27, 0.2],
            om_from_probe_xyz_m: [0.0, 0.0, -0.1],
            probe_opening_diameter_m: PROBE_OPENING_DIAMETER_M,
            probe_bore_length_m: 0.03,
            probe_standoff_m: 0.05,
            insertion_depth_m: 0.03,
            plate_radius_m: 2.0,
            plate_tip_error_max_m: 0.05,
        }
    }
}

impl PegInHoleLayout {
    /// `world_from_rod` at the transition frame `O_m`.
    pub fn world_from_om(&self) -> Isometry3<f64> {
        rod_cam_from_world().inverse()
            * cam_from_rod_edge_on(
                Vector3::from(self.om_tip_cam_m),
                Vector3::from(self.om_axis_cam),
            )
    }

    /// `O_m`-frame pose of the probe opening.
    pub fn om_from_probe(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.om_from_probe_xyz_m)),
            UnitQuaternion::identity(),
        )
    }

    /// `world_from_probe`.
    pub fn world_from_probe(&self) -> Isometry3<f64> {
        self.world_from_om() * self.om_from_probe()
    }

    /// The horizontal unit vector of the viewing ray of the tip at `O_m` (world frame): the
    /// robot and the plate axis lie behind the tip along it.
    pub fn ray_horizontal_world(&self) -> Vector3<f64> {
        let tip = self.world_from_om().translation.vector;
        let origin = rod_cam_from_world().inverse().translation.vector;
        let r = tip - origin;
        Vector3::new(r.x, r.y, 0.0).normalize()
    }
}

/// The result of the insertion check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InsertionCheck {
    /// Distance of the rod axis from the probe axis in the entry plane, mm.
    pub lateral_entry_mm: f64,
    /// The same at the bottom of the bore, mm.
    pub lateral_bottom_mm: f64,
    /// Angle between the rod axis and the probe axis, degrees.
    pub tilt_deg: f64,
    /// `R_opening − r_rod / cos(tilt) − max(lateral)`, mm: what is left of the 1 mm radial
    /// clearance (negative: the rod hits the rim).
    pub clearance_mm: f64,
    /// True when the clearance is not negative.
    pub inserted: bool,
}

/// Does a rod with its tip frame at `world_from_rod` (axis +z into the rod) pass through the
/// bore of the probe at `world_from_probe` (axis z, entry plane at its origin, bore of
/// `layout.probe_bore_length_m` along −z)? The rod axis line is intersected with the entry and
/// bottom planes; the rod's cross-section there is an ellipse of half-width `r / cos(tilt)`.
pub fn insertion_check(
    layout: &PegInHoleLayout,
    world_from_rod: &Isometry3<f64>,
    world_from_probe: &Isometry3<f64>,
) -> InsertionCheck {
    let probe_from_rod = world_from_probe.inverse() * world_from_rod;
    let p = probe_from_rod.translation.vector;
    let d = probe_from_rod.rotation * Vector3::z();
    let cos_tilt = d.z.abs().min(1.0);
    let tilt = cos_tilt.acos();
    let at_plane = |z: f64| -> f64 {
        if cos_tilt < 1e-9 {
            return f64::INFINITY;
        }
        let s = (z - p.z) / d.z;
        let q = Point3::from(p + d * s);
        q.x.hypot(q.y)
    };
    let entry = at_plane(0.0);
    let bottom = at_plane(-layout.probe_bore_length_m);
    let r_rod = 0.5 * ROD_DIAMETER_M;
    let half = if cos_tilt > 1e-9 {
        r_rod / cos_tilt
    } else {
        f64::INFINITY
    };
    let clearance = 0.5 * layout.probe_opening_diameter_m - half - entry.max(bottom);
    InsertionCheck {
        lateral_entry_mm: entry * 1e3,
        lateral_bottom_mm: bottom * 1e3,
        tilt_deg: tilt.to_degrees(),
        clearance_mm: clearance * 1e3,
        inserted: clearance.is_finite() && clearance >= 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::{rod_camera, rod_truth};

    #[test]
    fn om_is_seen_edge_on_inside_the_image_and_the_probe_check_is_geometric() {
        let layout = PegInHoleLayout::default();
        let cam = rod_camera().unwrap();
        let truth = rod_truth(&cam, &rod_cam_from_world(), &layout.world_from_om()).unwrap();
        assert!(truth.end_face_sagitta_px < 1e-6);
        for p in truth.contour_points {
            assert!(p.u_px > 200.0 && p.u_px < 2392.0 && p.v_px > 200.0 && p.v_px < 1848.0);
        }
        // perfectly aligned: the whole 1 mm radial clearance is left
        let probe = layout.world_from_probe();
        let inside = probe * Isometry3::translation(0.0, 0.0, -0.03);
        let c = insertion_check(&layout, &inside, &probe);
        assert!((c.clearance_mm - 1.0).abs() < 1e-9 && c.inserted, "{c:?}");
        // 0.6 mm lateral: 0.4 mm left; 1.2 mm: blocked
        let off = |dx: f64| probe * Isometry3::translation(dx, 0.0, -0.03);
        assert!((insertion_check(&layout, &off(0.0006), &probe).clearance_mm - 0.4).abs() < 1e-9);
        assert!(!insertion_check(&layout, &off(0.0012), &probe).inserted);
        // a tilt of 3° about x through the tip: lateral at the bottom plane = 30 mm · tan(3°)
        // (the tip is at the bottom), half width 8 / cos(3°)
        let t = 3f64.to_radians();
        let tilted = inside * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t);
        let c = insertion_check(&layout, &tilted, &probe);
        let expected = 9.0 - 8.0 / t.cos() - 30.0 * t.tan();
        assert!(
            (c.clearance_mm - expected).abs() < 1e-6,
            "{c:?} vs {expected}"
        );
        assert!((c.tilt_deg - 3.0).abs() < 1e-9);
        assert!(!c.inserted);
    }
}
