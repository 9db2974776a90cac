//! The rendered world of a pre-alignment trial: frames of the fixed camera at given joint
//! positions (true camera, true scene), the taught frame, the robots' joint positions.

#[allow(unused_imports)]
use super::*;
use anyhow::Result;
use nalgebra::{DVector, Isometry3};
use vservo_calib::Camera;
use vservo_control::SteppedRobot;
use vservo_datasets::{render, RenderOptions, Rendered};
use vservo_vision::{Frame, FrameImage};

impl<R: SteppedRobot> PreAlignLoop<R> {
    pub(super) fn render_opts(&self, frame_index: u64) -> RenderOptions {
        RenderOptions {
            seed: self
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(frame_index),
            ..self.scenario.render.clone()
        }
    }

    /// Render any camera (`cam_from_base`) at joint positions `qs` (one per arm).
    pub fn render_camera(
        &self,
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        qs: &[DVector<f64>],
        frame_index: u64,
    ) -> Result<Rendered> {
        let poses = frame_poses(&self.arms, qs)?;
        Ok(render(
            &self.scene,
            &poses,
            camera,
            cam_from_base,
            &self.render_opts(frame_index),
        )?)
    }

    /// Render the head camera at joint positions `qs` (one per arm), with the renderer's ground
    /// truth of the markers.
    pub fn render_with_truth(&self, qs: &[DVector<f64>], frame_index: u64) -> Result<Rendered> {
        let poses = frame_poses(&self.arms, qs)?;
        Ok(render(
            &self.scene,
            &poses,
            &self.camera,
            &self.cam_from_base,
            &self.render_opts(frame_index),
        )?)
    }

    /// Render the head camera at joint positions `qs` (one per arm).
    pub fn render_at(&self, qs: &[DVector<f64>], frame_index: u64) -> Result<Frame> {
        let r = self.render_with_truth(qs, frame_index)?;
        let stamp_ns = (frame_index as f64 * self.scenario.control.dt_s * 1e9).round() as u64;
        Ok(Frame::new(
            stamp_ns,
            self.scenario.camera.id.clone(),
            FrameImage::Rgb(r.image),
        ))
    }

    /// Current joint positions of every arm.
    pub fn joint_positions(&self) -> Result<Vec<DVector<f64>>> {
        self.arms
            .iter()
            .map(|a| a.robot.joint_positions().map_err(Into::into))
            .collect()
    }

    /// The frame rendered at the taught poses (where s* comes from).
    pub fn taught_frame(&self) -> Result<Frame> {
        let qs: Vec<_> = self.arms.iter().map(|a| a.taught_q.clone()).collect();
        // Frame index u64::MAX: its own noise, distinct from every loop frame.
        self.render_at(&qs, u64::MAX / 2)
    }
}
