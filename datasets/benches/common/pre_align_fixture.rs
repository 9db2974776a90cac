//! `benches/pre_align_scene.json`, the pre-align demo's first frame (scene, frame poses, head
//! camera, render options), shared by the render bench and `examples/render_phases.rs`.

use nalgebra::Isometry3;
use serde::Deserialize;
use vservo_calib::{Camera, Distortion};
use vservo_datasets::{FramePoses, RenderOptions, Scene};

/// The camera part of the fixture.
#[derive(Deserialize)]
pub struct FixtureCamera {
    pub hfov_deg: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub distortion: Distortion,
}

/// The fixture.
#[derive(Deserialize)]
pub struct Fixture {
    pub camera: FixtureCamera,
    pub cam_from_world: Isometry3<f64>,
    pub render: RenderOptions,
    pub scene: Scene,
    pub poses: FramePoses,
}

impl Fixture {
    /// The fixture's camera at `w` × `h` (same field of view and distortion).
    #[allow(dead_code)]
    pub fn camera_at(&self, w: u32, h: u32) -> Camera {
        Camera::from_hfov(self.camera.hfov_deg, w, h)
            .expect("fixture camera")
            .with_distortion(self.camera.distortion)
    }
}

/// The fixture, parsed.
pub fn pre_align_fixture() -> Fixture {
    serde_json::from_str(include_str!("../pre_align_scene.json")).expect("valid fixture")
}
