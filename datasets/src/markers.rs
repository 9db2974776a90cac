//! Scene helpers: marker plates for end effectors.
//!
//! A plate is a thin dark-grey box whose top face is the tool frame's z = 0 plane, with 4 flat
//! coloured discs lifted [`MARKER_LIFT_M`] above it (normal +z). Marker `k` is named
//! `<prefix>k`, in this fixed order in the tool frame's xy plane:
//! 0 = (+x, +y), 1 = (-x, +y), 2 = (-x, -y), 3 = (+x, -y) (counter-clockwise seen from +z).

use crate::scene::{Material, Primitive, Shape};
use nalgebra::{Isometry3, Point3};

/// Height of the marker discs above the plate's top face, metres.
pub const MARKER_LIFT_M: f64 = 0.0005;
/// Thickness of the plate, metres.
pub const PLATE_THICKNESS_M: f64 = 0.004;
/// Colour of the plate.
pub const PLATE_RGB: [u8; 3] = [50, 50, 50];

/// Centres of the 4 markers in the tool frame, in the order of the module docs:
/// `(±half_side_m, ±half_side_m, MARKER_LIFT_M)`.
pub fn marker_layout_m(half_side_m: f64) -> [Point3<f64>; 4] {
    let (s, z) = (half_side_m, MARKER_LIFT_M);
    [
        Point3::new(s, s, z),
        Point3::new(-s, s, z),
        Point3::new(-s, -s, z),
        Point3::new(s, -s, z),
    ]
}

/// A plate attached to `frame` with 4 marker discs of radius `radius_m` and colour `rgb` at
/// [`marker_layout_m`]`(half_side_m)`. The plate (named `<prefix>plate`) extends `2 radius_m`
/// beyond the marker centres. Returns the plate first, then markers 0..3.
pub fn marker_plate(
    frame: &str,
    name_prefix: &str,
    half_side_m: f64,
    radius_m: f64,
    rgb: [u8; 3],
) -> Vec<Primitive> {
    let half = half_side_m + 2.0 * radius_m;
    let mut prims = vec![Primitive {
        name: format!("{name_prefix}plate"),
        frame: frame.to_string(),
        frame_from_primitive: Isometry3::translation(0.0, 0.0, -0.5 * PLATE_THICKNESS_M),
        shape: Shape::Box {
            half_extents_m: [half, half, 0.5 * PLATE_THICKNESS_M],
        },
        material: Material::Lambert { rgb: PLATE_RGB },
        is_marker: false,
    }];
    for (k, c) in marker_layout_m(half_side_m).iter().enumerate() {
        prims.push(Primitive {
            name: format!("{name_prefix}{k}"),
            frame: frame.to_string(),
            frame_from_primitive: Isometry3::translation(c.x, c.y, c.z),
            shape: Shape::Disc { radius_m },
            material: Material::Flat { rgb },
            is_marker: true,
        });
    }
    prims
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plate_markers_follow_the_layout() {
        let prims = marker_plate("right_tool", "r", 0.03, 0.008, [255, 0, 0]);
        assert_eq!(prims.len(), 5);
        let layout = marker_layout_m(0.03);
        for k in 0..4 {
            let p = &prims[k + 1];
            assert_eq!(p.name, format!("r{k}"));
            assert!(p.is_marker && p.frame == "right_tool");
            assert!((p.frame_from_primitive.translation.vector - layout[k].coords).norm() < 1e-15);
        }
        assert!(
            layout[0].x > 0.0
                && layout[0].y > 0.0
                && layout[1].x < 0.0
                && layout[2].y < 0.0
                && layout[3].x > 0.0
        );
        assert!(!prims[0].is_marker && prims[0].name == "rplate");
    }
}
