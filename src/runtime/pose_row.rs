//! Poses as rows `[x, y, z, rx, ry, rz]` (metres, rotation vector in radians) in the TOML files
//! of the cell and the servo task, and TOML errors as one line.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A pose as written in the file: `[x, y, z, rx, ry, rz]`.
pub type PoseRow = [f64; 6];

/// The isometry of a `[x, y, z, rx, ry, rz]` row (rotation vector in radians).
pub fn pose_from_row(row: &PoseRow) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(row[0], row[1], row[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(row[3], row[4], row[5])),
    )
}

/// The `[x, y, z, rx, ry, rz]` row of an isometry.
pub fn row_from_pose(pose: &Isometry3<f64>) -> PoseRow {
    let t = pose.translation.vector;
    let r = pose.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// A toml error as one line: `what: line L: message`.
pub fn toml_error(what: &str, text: &str, e: &toml::de::Error) -> anyhow::Error {
    let line = e
        .span()
        .map(|s| {
            format!(
                "line {}: ",
                text[..s.start.min(text.len())].lines().count().max(1)
            )
        })
        .unwrap_or_default();
    anyhow::anyhow!("{what}: {line}{}", e.message().replace('\n', " "))
}
