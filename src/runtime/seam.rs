//! The seam between a world and a controller. A world (a rendered simulation, a recording, the
//! virtual cell, a live cell) yields stamped frames and joint positions and executes joint
//! commands; a controller sees only those observations and its own models, and returns the
//! commands. Truth (the scene, the true cameras, grasps and kinematics) stays inside the world
//! type, where only the world's own code and an evaluation beside the loop can read it.

use anyhow::Result;
use nalgebra::DVector;
use vservo_vision::Frame;

/// What a controller observes at one control period.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Time of the observation on the world's clock (simulation or capture), seconds.
    pub t_s: f64,
    /// The frames of this period (none: keep the current features), each with its own stamp
    /// and camera id.
    pub frames: Vec<Frame>,
    /// Joint positions of every arm at the observation, rad.
    pub joints_rad: Vec<DVector<f64>>,
}

/// A world: observations out, joint commands in.
pub trait World {
    /// The observation of control period `index` (a stepped simulation renders its frame
    /// `index`; period 0 may carry no frame, its features come from the trackers' set-up).
    fn observe(&mut self, index: u64) -> Result<Observation>;
    /// Execute one period's joint-velocity commands (rad/s, one vector per arm).
    fn apply(&mut self, commands: &[DVector<f64>]) -> Result<()>;
    /// Bring every robot to rest (best effort).
    fn stop(&mut self);
}

/// A controller: joint commands from observations and nothing else.
pub trait Controller {
    /// What one step did (a row of `steps.csv`).
    type Record;
    /// One control period: the commands (one vector per arm, rad/s) and the record.
    fn step(&mut self, obs: &Observation) -> Result<(Vec<DVector<f64>>, Self::Record)>;
    /// Steps done.
    fn steps_done(&self) -> usize;
    /// True when the task is done or every arm stopped.
    fn finished(&self) -> bool;
}
