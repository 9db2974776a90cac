//! The simulated world of a pre-alignment trial: the true camera and its pose, the scene, the
//! true plate mounts and taught poses, the robots. It renders the frames the controller sees,
//! executes the commands it returns, and evaluates the run (tool pose errors). Nothing of it is
//! handed to the controller except frames, joint positions and, at set-up, the operator's seeds.

use super::scenario::{PreAlignScenario, Side};
use crate::runtime::seam::{Observation, World};
use anyhow::{anyhow, Result};
use nalgebra::{DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::{Camera, ImagePoint};
use vservo_control::{SerialChain, SimRobot, SteppedRobot};
use vservo_datasets::{render, FramePoses, RenderOptions, Rendered, Scene};
use vservo_vision::{Frame, FrameImage};

/// Tracker seeds of every arm (scenario order), pixels.
pub type SeedSets = Vec<Vec<ImagePoint>>;

/// The truth of one arm: taught pose and joints, and the marker plate as mounted.
#[derive(Debug, Clone)]
pub struct ArmTruth {
    /// Which arm.
    pub side: Side,
    /// Joint positions at the taught pose.
    pub taught_q: DVector<f64>,
    /// Taught tool pose (the reference of the evaluation).
    pub taught_base_from_tool: Isometry3<f64>,
    /// Where the marker plate sits on the tool.
    pub tool_from_plate: Isometry3<f64>,
    /// Marker centres in the plate frame.
    pub markers_plate_m: [Point3<f64>; 4],
}

impl ArmTruth {
    /// Frame id of the plate in the scene.
    pub fn plate_frame(&self) -> String {
        format!("{}_plate", self.side.name())
    }
}

/// The simulated world (see the module doc). `R` is the robot: the kinematic [`SimRobot`], or a
/// driver of a real or fake controller.
pub struct PreAlignWorld<R = SimRobot> {
    /// The scenario (render settings, frame period).
    pub scenario: PreAlignScenario,
    /// The fixed camera as it is.
    pub camera: Camera,
    /// Its pose as it is.
    pub cam_from_base: Isometry3<f64>,
    /// The scene drawn by the renderer.
    pub scene: Scene,
    /// The truth of every arm (scenario order).
    pub arms: Vec<ArmTruth>,
    /// The robots (scenario order).
    pub robots: Vec<R>,
    /// Trial seed (the render noise of every frame derives from it).
    pub seed: u64,
}

/// Frame poses of the scene for the given joint positions.
fn frame_poses<R: SteppedRobot>(
    arms: &[ArmTruth],
    robots: &[R],
    qs: &[DVector<f64>],
) -> Result<FramePoses> {
    let parts: Vec<_> = arms
        .iter()
        .zip(robots)
        .map(|(a, r)| (a.side, r.chain(), a.tool_from_plate))
        .collect();
    cell_frame_poses(&parts, qs)
}

/// Frame poses of a cell's scene ([`super::cell_scene`]) at joint positions `qs`: for each arm
/// (its side, a kinematic chain, where its marker plate sits on the tool) the plate, the tool
/// (`<side>_tool`, where held objects attach) and the links. The world passes its own chains;
/// a controller's model of the cell the nominal ones.
pub fn cell_frame_poses(
    arms: &[(Side, &SerialChain, Isometry3<f64>)],
    qs: &[DVector<f64>],
) -> Result<FramePoses> {
    let mut poses = FramePoses::new();
    for ((side, chain, tool_from_plate), q) in arms.iter().zip(qs) {
        let base_from_tool = chain.forward(q)?;
        poses.insert(
            format!("{}_plate", side.name()),
            base_from_tool * tool_from_plate,
        );
        // Held objects (scenario `held_objects`) attach to `<side>_tool`.
        poses.insert(format!("{}_tool", side.name()), base_from_tool);
        // The arm's links, drawn as grey cylinders between successive joint origins.
        let links = chain.link_poses(q)?;
        for (k, pair) in links.windows(2).enumerate() {
            poses.insert(
                format!("{}_link{k}", side.name()),
                segment_pose(&pair[0].translation.vector, &pair[1].translation.vector),
            );
        }
    }
    Ok(poses)
}

/// A frame at the midpoint of a segment with z along it (for drawing a link as a cylinder).
fn segment_pose(a: &Vector3<f64>, b: &Vector3<f64>) -> Isometry3<f64> {
    let d = b - a;
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
        // d is anti-parallel to z (or zero): a half turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts(Translation3::from(0.5 * (a + b)), rot)
}

impl<R: SteppedRobot> PreAlignWorld<R> {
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
        let poses = frame_poses(&self.arms, &self.robots, qs)?;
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
        let poses = frame_poses(&self.arms, &self.robots, qs)?;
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
        self.robots
            .iter()
            .map(|r| r.joint_positions().map_err(Into::into))
            .collect()
    }

    /// The frame rendered at the taught poses (where s* comes from).
    pub fn taught_frame(&self) -> Result<Frame> {
        let qs: Vec<_> = self.arms.iter().map(|a| a.taught_q.clone()).collect();
        // Frame index u64::MAX: its own noise, distinct from every loop frame.
        self.render_at(&qs, u64::MAX / 2)
    }

    /// Marker centres of arm `i` in the true camera frame at joints `q`.
    pub fn markers_cam(&self, i: usize, q: &DVector<f64>) -> Result<Vec<Point3<f64>>> {
        let arm = &self.arms[i];
        let cam_from_plate =
            self.cam_from_base * self.robots[i].chain().forward(q)? * arm.tool_from_plate;
        Ok(arm
            .markers_plate_m
            .iter()
            .map(|p| cam_from_plate * p)
            .collect())
    }

    /// Pixels of arm `i`'s markers at `q`, used only as tracker seeds. They come from the true
    /// camera, not the controller's model: they stand for the operator's clicks (or a detector)
    /// that start a tracker; with calibration errors the model's prediction can be 25 px off,
    /// more than the spacing of the markers.
    pub fn operator_seeds(&self, i: usize, q: &DVector<f64>) -> Result<Vec<ImagePoint>> {
        self.markers_cam(i, q)?
            .iter()
            .map(|p| {
                self.camera.project(p).map(|pr| pr.pixel).ok_or_else(|| {
                    anyhow!(
                        "a marker of the {} arm is behind the camera",
                        self.arms[i].side.name()
                    )
                })
            })
            .collect()
    }

    /// The operator's seeds of every arm at the taught joints and at the current joints.
    pub fn seeds(&self) -> Result<(SeedSets, SeedSets)> {
        let qs = self.joint_positions()?;
        let taught = (0..self.arms.len())
            .map(|i| self.operator_seeds(i, &self.arms[i].taught_q))
            .collect::<Result<_>>()?;
        let now = (0..self.arms.len())
            .map(|i| self.operator_seeds(i, &qs[i]))
            .collect::<Result<_>>()?;
        Ok((taught, now))
    }

    /// Current `base_from_tool` of arm `i` (true kinematics).
    pub fn base_from_tool(&self, i: usize) -> Result<Isometry3<f64>> {
        let r = &self.robots[i];
        Ok(r.chain().forward(&r.joint_positions()?)?)
    }

    /// Tool pose error of arm `i` against its taught pose: position (mm, base axes, signed:
    /// current − taught) and orientation (rotation vector of R R_taught⁻¹, base axes, degrees).
    pub fn pose_error(&self, i: usize) -> Result<([f64; 3], [f64; 3])> {
        let cur = self.base_from_tool(i)?;
        let taught = &self.arms[i].taught_base_from_tool;
        let dp = (cur.translation.vector - taught.translation.vector) * 1000.0;
        let dr = (cur.rotation * taught.rotation.inverse())
            .scaled_axis()
            .map(f64::to_degrees);
        Ok(([dp.x, dp.y, dp.z], [dr.x, dr.y, dr.z]))
    }

    /// Execute one period's commands: a zero command stops the arm, any other is commanded;
    /// then every robot advances by one frame period.
    pub fn apply(&mut self, commands: &[DVector<f64>]) -> Result<()> {
        for (robot, qdot) in self.robots.iter_mut().zip(commands) {
            if qdot.iter().all(|v| *v == 0.0) {
                robot.stop()?;
            } else {
                robot.command_joint_velocities(qdot)?;
            }
        }
        for robot in &mut self.robots {
            robot.advance(self.scenario.control.dt_s)?;
        }
        Ok(())
    }
}

impl<R: SteppedRobot> World for PreAlignWorld<R> {
    fn observe(&mut self, index: u64) -> Result<Observation> {
        let joints_rad = self.joint_positions()?;
        let frame = if index == 0 {
            None
        } else {
            Some(self.render_at(&joints_rad, index)?)
        };
        Ok(Observation {
            t_s: index as f64 * self.scenario.control.dt_s,
            frames: frame.into_iter().collect(),
            joints_rad,
        })
    }

    fn apply(&mut self, commands: &[DVector<f64>]) -> Result<()> {
        PreAlignWorld::apply(self, commands)
    }

    fn stop(&mut self) {
        for r in &mut self.robots {
            let _ = r.stop();
        }
    }
}
