//! A scene: analytic primitives attached to named frames.
//!
//! Every primitive lives in a named frame (`"world"` or e.g. `"right_tool"`); the poses of the
//! frames are given per render as [`FramePoses`] (`world_from_frame`), so a robot moving its tool
//! moves the primitives attached to it. Shapes are described in their own local frame
//! (`frame_from_primitive` places that local frame in the named frame).

use crate::error::{DatasetsError, Result};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Name of the implicit root frame, whose pose is always the identity.
pub const WORLD_FRAME: &str = "world";

/// Poses of the named frames: `world_from_frame`. `"world"` is implicit (identity) and need not
/// be given.
pub type FramePoses = BTreeMap<String, Isometry3<f64>>;

/// An analytic shape in its local frame (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Shape {
    /// A flat disc in the local xy plane, centred at the origin, normal +z; double-sided.
    Disc {
        /// Radius, metres.
        radius_m: f64,
    },
    /// A sphere centred at the origin.
    Sphere {
        /// Radius, metres.
        radius_m: f64,
    },
    /// An axis-aligned box centred at the origin.
    Box {
        /// Half the side lengths along local x, y, z, metres.
        half_extents_m: [f64; 3],
    },
    /// A capped cylinder, axis = local z, centred at the origin.
    Cylinder {
        /// Radius, metres.
        radius_m: f64,
        /// Half the length along z, metres.
        half_length_m: f64,
    },
    /// A rectangle in the local xy plane, normal +z, double-sided. `None` = unbounded along
    /// that axis (an infinite table or wall).
    Plane {
        /// Half the extent along local x, metres, or `None` for unbounded.
        half_width_m: Option<f64>,
        /// Half the extent along local y, metres, or `None` for unbounded.
        half_height_m: Option<f64>,
    },
}

impl Shape {
    /// Half extents of an axis-aligned box that contains the shape in its local frame;
    /// `None` when the shape is unbounded.
    pub fn local_half_extents_m(&self) -> Option<[f64; 3]> {
        match *self {
            Shape::Disc { radius_m } => Some([radius_m, radius_m, 0.0]),
            Shape::Sphere { radius_m } => Some([radius_m; 3]),
            Shape::Box { half_extents_m } => Some(half_extents_m),
            Shape::Cylinder {
                radius_m,
                half_length_m,
            } => Some([radius_m, radius_m, half_length_m]),
            Shape::Plane {
                half_width_m: Some(w),
                half_height_m: Some(h),
            } => Some([w, h, 0.0]),
            Shape::Plane { .. } => None,
        }
    }

    /// Check that the dimensions are positive and finite; `problem` text on failure.
    fn check(&self) -> std::result::Result<(), String> {
        let pos = |what: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(format!("{what} = {x} must be positive and finite"))
            }
        };
        match *self {
            Shape::Disc { radius_m } | Shape::Sphere { radius_m } => pos("radius_m", radius_m),
            Shape::Box { half_extents_m } => half_extents_m
                .iter()
                .try_for_each(|&h| pos("half_extents_m", h)),
            Shape::Cylinder {
                radius_m,
                half_length_m,
            } => {
                pos("radius_m", radius_m)?;
                pos("half_length_m", half_length_m)
            }
            Shape::Plane {
                half_width_m,
                half_height_m,
            } => {
                half_width_m.map_or(Ok(()), |w| pos("half_width_m", w))?;
                half_height_m.map_or(Ok(()), |h| pos("half_height_m", h))
            }
        }
    }
}

/// How a primitive is coloured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Material {
    /// Diffuse: `rgb × (ambient + (1 - ambient) max(0, n·l))`.
    Lambert {
        /// Albedo, 8-bit RGB.
        rgb: [u8; 3],
    },
    /// Unlit constant colour (markers): the light is ignored.
    Flat {
        /// Colour, 8-bit RGB.
        rgb: [u8; 3],
    },
    /// Lambert-shaded checkerboard. On discs, planes and cylinder caps the squares tile the local
    /// xy plane (square (0,0) = `rgb_a` covers `[0, square_m)²`); on a box face they tile the two
    /// local coordinates of the face (xy on the ±z faces); on cylinder sides and spheres the
    /// parity is that of the 3-D cell `floor(x/s) + floor(y/s) + floor(z/s)` of the hit point.
    Checker {
        /// Colour of the even squares.
        rgb_a: [u8; 3],
        /// Colour of the odd squares.
        rgb_b: [u8; 3],
        /// Side of a square, metres.
        square_m: f64,
    },
}

/// One analytic primitive of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    /// Unique name (marker truths are reported under it).
    pub name: String,
    /// Frame the primitive is attached to: `"world"` or a frame of the [`FramePoses`].
    pub frame: String,
    /// Pose of the primitive's local frame in its frame.
    pub frame_from_primitive: Isometry3<f64>,
    /// The geometry.
    pub shape: Shape,
    /// The colouring.
    pub material: Material,
    /// True for fiducial markers: [`crate::render()`] reports a [`crate::MarkerTruth`] for it.
    pub is_marker: bool,
}

impl Primitive {
    /// Pose of the primitive in the world for the given frame poses.
    ///
    /// Fails with [`DatasetsError::MissingFrame`] naming the frame when it is not `"world"` and
    /// not in `poses`.
    pub fn world_from_primitive(&self, poses: &FramePoses) -> Result<Isometry3<f64>> {
        if let Some(world_from_frame) = poses.get(&self.frame) {
            Ok(world_from_frame * self.frame_from_primitive)
        } else if self.frame == WORLD_FRAME {
            Ok(self.frame_from_primitive)
        } else {
            Err(DatasetsError::MissingFrame {
                primitive: self.name.clone(),
                frame: self.frame.clone(),
            })
        }
    }

    /// Check the shape dimensions, the material and the pose.
    pub fn validate(&self) -> Result<()> {
        let bad = |problem: String| DatasetsError::InvalidPrimitive {
            primitive: self.name.clone(),
            problem,
        };
        self.shape.check().map_err(bad)?;
        if let Material::Checker { square_m, .. } = self.material {
            if !(square_m.is_finite() && square_m > 0.0) {
                return Err(bad(format!(
                    "checker square_m = {square_m} must be positive and finite"
                )));
            }
        }
        if !isometry_is_finite(&self.frame_from_primitive) {
            return Err(bad("frame_from_primitive is not finite".into()));
        }
        Ok(())
    }
}

/// True when every coefficient of the isometry is finite.
pub(crate) fn isometry_is_finite(iso: &Isometry3<f64>) -> bool {
    iso.translation.vector.iter().all(|c| c.is_finite())
        && iso.rotation.coords.iter().all(|c| c.is_finite())
}

/// A scene: primitives, background colour and lighting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Scene {
    /// The primitives, in any order (the nearest hit wins).
    pub primitives: Vec<Primitive>,
    /// Colour of rays that hit nothing.
    pub background_rgb: [u8; 3],
    /// Ambient fraction in [0, 1] of the Lambert shading.
    pub ambient: f64,
    /// Direction TO the (directional) light, world frame; need not be unit length.
    pub light_dir_world: [f64; 3],
}

impl Default for Scene {
    /// An empty scene: dark grey background, ambient 0.3, light from above (+z world) and slightly
    /// to the side.
    fn default() -> Self {
        Scene {
            primitives: Vec::new(),
            background_rgb: [30, 30, 30],
            ambient: 0.3,
            light_dir_world: [0.3, -0.2, 1.0],
        }
    }
}

impl Scene {
    /// Check every primitive, the ambient and the light direction.
    pub fn validate(&self) -> Result<()> {
        for p in &self.primitives {
            p.validate()?;
        }
        if !(0.0..=1.0).contains(&self.ambient) {
            return Err(DatasetsError::InvalidPrimitive {
                primitive: "<scene>".into(),
                problem: format!("ambient = {} is not in [0, 1]", self.ambient),
            });
        }
        let l = self.light_dir_world;
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        if !(n.is_finite() && n > 0.0) {
            return Err(DatasetsError::InvalidPrimitive {
                primitive: "<scene>".into(),
                problem: "light_dir_world must be finite and non-zero".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn disc(frame: &str) -> Primitive {
        Primitive {
            name: "m0".into(),
            frame: frame.into(),
            frame_from_primitive: Isometry3::translation(0.0, 0.0, 0.01),
            shape: Shape::Disc { radius_m: 0.01 },
            material: Material::Flat { rgb: [255, 0, 0] },
            is_marker: true,
        }
    }

    #[test]
    fn missing_frame_is_an_error_naming_it() {
        let err = disc("right_tool")
            .world_from_primitive(&FramePoses::new())
            .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("right_tool") && msg.contains("m0"), "{msg}");
        let world = disc("world")
            .world_from_primitive(&FramePoses::new())
            .unwrap();
        assert!((world.translation.vector - Vector3::new(0.0, 0.0, 0.01)).norm() < 1e-15);
        let mut poses = FramePoses::new();
        poses.insert("right_tool".into(), Isometry3::translation(1.0, 0.0, 0.0));
        let p = disc("right_tool").world_from_primitive(&poses).unwrap();
        assert!((p.translation.vector - Vector3::new(1.0, 0.0, 0.01)).norm() < 1e-15);
    }

    #[test]
    fn scene_serde_round_trip() {
        let mut scene = Scene::default();
        scene.primitives.push(disc("world"));
        scene.primitives.push(Primitive {
            name: "table".into(),
            frame: "world".into(),
            frame_from_primitive: Isometry3::identity(),
            shape: Shape::Plane {
                half_width_m: None,
                half_height_m: Some(1.0),
            },
            material: Material::Checker {
                rgb_a: [0, 0, 0],
                rgb_b: [255, 255, 255],
                square_m: 0.1,
            },
            is_marker: false,
        });
        let json = serde_json::to_string(&scene).unwrap();
        let back: Scene = serde_json::from_str(&json).unwrap();
        assert_eq!(back, scene);
        let partial: Scene = serde_json::from_str(r#"{"ambient": 0.5}"#).unwrap();
        assert_eq!(partial.ambient, 0.5);
        assert!(partial.primitives.is_empty());
    }

    #[test]
    fn invalid_primitives_are_rejected() {
        let mut p = disc("world");
        p.shape = Shape::Disc { radius_m: -1.0 };
        assert!(p.validate().unwrap_err().to_string().contains("radius_m"));
        p.shape = Shape::Cylinder {
            radius_m: 0.1,
            half_length_m: f64::NAN,
        };
        assert!(p.validate().is_err());
        let s = Scene {
            light_dir_world: [0.0; 3],
            ..Scene::default()
        };
        assert!(s.validate().is_err());
    }
}
