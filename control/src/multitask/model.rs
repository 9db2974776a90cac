//! A 3-D model of an object's feature points, to compute [`ObjectFeatureSet`]s by projection
//! (simulation without images, and the model side of a rendered scene).

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};
use vservo_calib::Camera;

use crate::error::{ControlError, Result};
use crate::multitask::line::ObjectFeatureSet;

/// The three feature points of an object (plug or socket) in the object's frame, metres: a point
/// of its axis imaged as the centroid `c`, the terminal point `t` (axis ∩ end face) and the tip
/// mark `n` (on the rim of the end face), section 4.1 of dual-arm-multicamera-ibvs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectModel {
    /// Axis point imaged as the centroid, object frame, m.
    pub centroid_m: Point3<f64>,
    /// Terminal point (centre of the end face, on the axis), object frame, m.
    pub terminal_m: Point3<f64>,
    /// Tip mark on the rim of the end face, object frame, m.
    pub tip_m: Point3<f64>,
}

impl ObjectModel {
    /// A cylinder along the object frame's +z axis (a plug along its tool z): centroid point at
    /// `z = centroid_z_m`, terminal point at `z = terminal_z_m`, tip mark at
    /// `(tip_radius_m, 0, terminal_z_m)`.
    pub fn along_z(centroid_z_m: f64, terminal_z_m: f64, tip_radius_m: f64) -> Self {
        Self {
            centroid_m: Point3::new(0.0, 0.0, centroid_z_m),
            terminal_m: Point3::new(0.0, 0.0, terminal_z_m),
            tip_m: Point3::new(tip_radius_m, 0.0, terminal_z_m),
        }
    }

    /// The object's features seen by `camera` at `cam_from_object`, the line oriented from the
    /// centroid to the terminal point ([`ObjectFeatureSet::from_points`]). Fails when a point is
    /// behind the camera or the line is degenerate in the image. Does not check that the points
    /// are inside the image (use [`Camera::contains`]).
    pub fn observe(
        &self,
        camera: &Camera,
        cam_from_object: &Isometry3<f64>,
    ) -> Result<ObjectFeatureSet> {
        let project = |p: &Point3<f64>, name: &str| {
            camera
                .project(&(cam_from_object * p))
                .ok_or_else(|| ControlError::InvalidInput {
                    what: format!("object {name} point"),
                    problem: "is behind the camera or not finite".into(),
                })
        };
        let c = project(&self.centroid_m, "centroid")?;
        let t = project(&self.terminal_m, "terminal")?;
        let n = project(&self.tip_m, "tip")?;
        ObjectFeatureSet::from_points(c.pixel, t.pixel, n.pixel, c.depth_m, t.depth_m, n.depth_m)
    }
}
