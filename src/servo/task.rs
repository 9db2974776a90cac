//! The task file of `vservo servo` (TOML): the user's robot, camera, target, goal, law and safety
//! limits. Everything in it is what a real controller is given (nominal URDF, calibrated camera
//! model, hand-eye pose); paths are relative to the task file; unknown keys are errors naming the
//! key.
//!
//! ```toml
//! [robot]
//! urdf = "kr210l150.urdf"
//! base_link = "base_link"
//! tip_link = "tool0"
//! url = "rsi://127.0.0.1:49152"   # the address the KR C4 sends its RSI telegrams to; or
//!                                 # "sim" with start_joints_rad = [...] (a dry run)
//!
//! [camera]
//! source = "aravis:Aravis-Fake-VC01"
//! info = "camera.yaml"            # ROS camera_info (vservo calib intrinsics)
//! mount = "eye_in_hand"
//! tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # or "hand_eye.yaml" (vservo calib hand-eye)
//! clock = "auto"                  # frame stamps on the "host" or the "device" clock
//!
//! [target]
//! kind = "apriltag"
//! family = "tag36h11"
//! id = 0
//! size_m = 0.1
//! decimate = 2.0                   # optional: AprilTag quad decimation (faster, default 1)
//!
//! [goal]
//! cam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]   # or desired = "desired.json" (vservo teach)
//!
//! [law]
//! kind = "ibvs"
//! gain = 0.8                       # or gain_zero / gain_inf / gain_slope (adaptive)
//! depth = "current"                # "desired" | "mean"
//! converge_px = 0.5
//! converge_frames = 10
//! ```

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;
use serde::Deserialize;
use vservo_calib::{CameraInfo, TagFamily};
use vservo_control::{load_urdf_chain, SafetyConfig, SerialChain};

use crate::runtime::pose_row::{pose_from_row, PoseRow};

/// `[robot]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    urdf: PathBuf,
    base_link: String,
    tip_link: String,
    url: String,
    #[serde(default)]
    motoros_group: Option<i32>,
    #[serde(default)]
    start_joints_rad: Option<Vec<f64>>,
}

/// A pose given inline or as the YAML file `vservo calib hand-eye` writes.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum PoseOrFile {
    Inline(PoseRow),
    File(PathBuf),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Mount {
    EyeInHand,
    EyeToHand,
}

/// `[camera]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraSection {
    source: String,
    info: PathBuf,
    mount: Mount,
    #[serde(default)]
    tip_from_cam: Option<PoseOrFile>,
    #[serde(default)]
    base_from_cam: Option<PoseOrFile>,
    #[serde(default)]
    clock: Option<ClockMode>,
}

/// Which clock the camera's frame timestamps are on (for the age of a frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// The host's clock (PTP-synchronised GigE cameras, the virtual cell, stamps of the host):
    /// a frame's age is now − stamp.
    Host,
    /// The camera's own clock (ticks since it powered up): a frame's age is the time since it
    /// arrived plus its transport delay in excess of the smallest one seen (a lower bound).
    Device,
    /// `host` when the first frame's stamp is within 1 s before its arrival, else `device`.
    Auto,
}

/// `[target]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetSection {
    kind: String,
    #[serde(default)]
    family: Option<String>,
    #[serde(default)]
    id: Option<u32>,
    #[serde(default)]
    size_m: Option<f64>,
    #[serde(default)]
    decimate: Option<f32>,
    #[serde(default)]
    half_side_m: Option<f64>,
    #[serde(default)]
    hsv_low: Option<[u8; 3]>,
    #[serde(default)]
    hsv_high: Option<[u8; 3]>,
    #[serde(default)]
    min_area_px: Option<f64>,
    #[serde(default)]
    max_area_px: Option<f64>,
    #[serde(default)]
    tip_from_target: Option<PoseRow>,
}

/// What the servo measures.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetModel {
    /// One AprilTag: its 4 outer corners.
    AprilTag {
        /// Family.
        family: TagFamily,
        /// Id.
        id: u32,
        /// Outer border edge, metres.
        size_m: f64,
    },
    /// Four colour discs on a plate at `(±h, ±h)` (the layout of
    /// [`vservo_datasets::marker_layout_m`]): their centroids.
    Markers {
        /// `h`, metres.
        half_side_m: f64,
        /// How the discs are found.
        blobs: vservo_vision::BlobParams,
    },
}

impl TargetModel {
    /// The target's points in its own frame, in the order the servo's measurements use.
    pub fn points_m(&self) -> Vec<nalgebra::Point3<f64>> {
        match self {
            TargetModel::AprilTag { family, id, size_m } => {
                super::law::tag_corners_m(*size_m, *family, *id)
            }
            TargetModel::Markers { half_side_m, .. } => {
                vservo_datasets::marker_layout_m(*half_side_m).to_vec()
            }
        }
    }

    /// One line naming the target (a taught file must have been taught on the same one).
    pub fn describe(&self) -> String {
        match self {
            TargetModel::AprilTag { family, id, size_m } => {
                format!("apriltag {family} id {id} size {size_m} m")
            }
            TargetModel::Markers { half_side_m, .. } => {
                format!("4 markers half side {half_side_m} m")
            }
        }
    }

    /// Short name for messages (`tag 0`, `the markers`).
    pub fn name(&self) -> String {
        match self {
            TargetModel::AprilTag { id, .. } => format!("tag {id}"),
            TargetModel::Markers { .. } => "the markers".into(),
        }
    }
}

/// Where the camera is, as the task's hand-eye calibration says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraMount {
    /// On the robot's tip: `tip_from_cam`.
    EyeInHand(Isometry3<f64>),
    /// Fixed, looking at the target the robot holds: `base_from_cam` (base of the task's chain).
    EyeToHand(Isometry3<f64>),
}

/// `[goal]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalSection {
    #[serde(default)]
    cam_from_target: Option<PoseRow>,
    #[serde(default)]
    desired: Option<PathBuf>,
}

/// Where the interaction matrix takes its depths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthMode {
    /// `L(s, Z)`: the current features at the depths of the current tag pose (PnP on the model).
    Current,
    /// `L(s*, Z*)`: the desired features at the goal depths (constant matrix).
    Desired,
    /// `½ (L(s, Z) + L(s*, Z*))`.
    Mean,
}

/// `[law]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct LawSection {
    kind: String,
    #[serde(default)]
    gain: Option<f64>,
    #[serde(default)]
    gain_zero: Option<f64>,
    #[serde(default)]
    gain_inf: Option<f64>,
    #[serde(default)]
    gain_slope: Option<f64>,
    #[serde(default)]
    depth: Option<DepthMode>,
    #[serde(default = "default_converge_px")]
    converge_px: f64,
    #[serde(default = "default_converge_frames")]
    converge_frames: usize,
    #[serde(default = "default_speed_fraction")]
    max_joint_speed_fraction: f64,
    #[serde(default = "default_lost_s")]
    lost_timeout_s: f64,
    #[serde(default)]
    resume_after_loss: bool,
    // kind = "uncalibrated"
    #[serde(default)]
    control: Option<String>,
    #[serde(default)]
    lambda: Option<f64>,
    #[serde(default)]
    k1: Option<f64>,
    #[serde(default)]
    k2: Option<f64>,
    #[serde(default)]
    k3: Option<f64>,
    #[serde(default)]
    window: Option<usize>,
    #[serde(default)]
    sample_every: Option<usize>,
    #[serde(default)]
    max_linear_m_s: Option<f64>,
    #[serde(default)]
    max_angular_rad_s: Option<f64>,
}

/// Which law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawKind {
    /// IBVS with the task's calibration.
    Ibvs,
    /// The adaptive law of [`super::uncalibrated`], from the task's calibration as a coarse guess.
    Uncalibrated(super::uncalibrated::UncalibratedOptions),
}

fn default_depth() -> DepthMode {
    DepthMode::Current
}
fn default_converge_px() -> f64 {
    0.5
}
fn default_converge_frames() -> usize {
    10
}
fn default_speed_fraction() -> f64 {
    0.5
}
fn default_lost_s() -> f64 {
    0.5
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    robot: RobotSection,
    camera: CameraSection,
    target: TargetSection,
    #[serde(default)]
    goal: GoalSection,
    law: LawSection,
    #[serde(default)]
    safety: SafetyConfig,
}

/// The gain λ of the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gain {
    /// Constant λ, 1/s.
    Constant(f64),
    /// `λ(x) = λ∞ + (λ0 − λ∞) exp(−λ'0 x / |λ0 − λ∞|)` with `x = ‖e‖` (pixels here): λ0 at zero
    /// error, λ∞ for large errors, slope λ'0 at zero. With λ0 > λ∞ this is ViSP's
    /// `vpAdaptiveGain` (fast near convergence); λ0 < λ∞ (not in ViSP) lowers the gain near
    /// convergence, which averages the corner noise over more frames.
    Adaptive {
        /// λ0, 1/s.
        zero: f64,
        /// λ∞, 1/s.
        inf: f64,
        /// λ'0, 1/(s px).
        slope: f64,
    },
}

impl Gain {
    /// λ at error norm `x` (px).
    pub fn at(&self, x: f64) -> f64 {
        match *self {
            Gain::Constant(l) => l,
            Gain::Adaptive { zero, inf, slope } => {
                let a = zero - inf;
                if a.abs() < 1e-12 {
                    zero
                } else {
                    inf + a * (-slope * x / a.abs()).exp()
                }
            }
        }
    }
}

/// How the robot is reached.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotUrl {
    /// KUKA RSI: bind this address (`HOST:PORT`) for the controller's telegrams.
    Rsi(String),
    /// Yaskawa MotoROS: motion server at HOST:PORT (state server on PORT + 1), control group.
    Motoros(String, u16, i32),
    /// Universal Robots: RTDE at HOST:PORT (30004 by default; the script port is 30002, or
    /// PORT - 2 when PORT is given).
    Ur(String, u16),
    /// `sim`: a dry run: the robot exists only in software ([`vservo_control::RealTimeSim`],
    /// the drivers' safety layer and integration ticked every 4 ms on the host clock), starting
    /// at `[robot] start_joints_rad`. Nothing reaches a controller; a live camera sees nothing
    /// move, so the loop shows the commands it would send.
    Sim(Vec<f64>),
}

/// What the servo drives the features to.
#[derive(Debug, Clone)]
pub enum Goal {
    /// `cam_from_target`: the desired corners are the model camera's projection of the tag there.
    Pose(Isometry3<f64>),
    /// Taught with `vservo teach` (the file it wrote).
    Taught(Box<super::teach::Desired>),
    /// No `[goal]` (a task file to teach with).
    Unset,
}

/// A checked task.
#[derive(Debug, Clone)]
pub struct Task {
    /// The task file.
    pub path: PathBuf,
    /// The robot's nominal chain.
    pub chain: SerialChain,
    /// Where the robot is.
    pub url: RobotUrl,
    /// The camera spec (`aravis:…`, `opencv:…`).
    pub source: String,
    /// The camera model (the calibration the task was given).
    pub camera: CameraInfo,
    /// The camera's mount and hand-eye pose.
    pub mount: CameraMount,
    /// The target.
    pub target: TargetModel,
    /// The goal.
    pub goal: Goal,
    /// AprilTag quad decimation (1: full resolution; 2 halves the quad search's resolution).
    pub decimate: f32,
    /// The camera's clock.
    pub clock: ClockMode,
    /// Gain.
    pub gain: Gain,
    /// Depth of the interaction matrix.
    pub depth: DepthMode,
    /// Converged when the mean corner error is below this, px …
    pub converge_px: f64,
    /// … for this many consecutive frames.
    pub converge_frames: usize,
    /// Joint speeds at most this fraction of the URDF limits.
    pub max_joint_speed_fraction: f64,
    /// The target unseen for this long ends the run (`target lost`), seconds.
    pub lost_timeout_s: f64,
    /// After a loss, go on when the target is seen again within the timeout.
    pub resume_after_loss: bool,
    /// The safety layer of the driver.
    pub safety: SafetyConfig,
    /// The law.
    pub law: LawKind,
    /// `[target] tip_from_target`: the nominal grasp (where the robot holds the target), for the
    /// uncalibrated law.
    pub tip_from_target: Option<Isometry3<f64>>,
}

fn hand_eye_yaml(path: &Path, key: &str) -> Result<Isometry3<f64>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("hand-eye file {}: cannot read", path.display()))?;
    let v: serde_yaml::Value = serde_yaml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "hand-eye file {}: not YAML: {}",
            path.display(),
            e.to_string().replace('\n', " ")
        )
    })?;
    let pose = v.get(key).with_context(|| {
        format!(
            "hand-eye file {}: no `{key}` (the file of `vservo calib hand-eye`)",
            path.display()
        )
    })?;
    let nums = |k: &str, n: usize| -> Result<Vec<f64>> {
        let a = pose
            .get(k)
            .and_then(|x| x.as_sequence())
            .with_context(|| format!("hand-eye file {}: `{key}.{k}` is missing", path.display()))?;
        let v: Vec<f64> = a
            .iter()
            .filter_map(|x| x.as_f64())
            .filter(|x| x.is_finite())
            .collect();
        if v.len() != n {
            bail!(
                "hand-eye file {}: `{key}.{k}` needs {n} finite numbers",
                path.display()
            );
        }
        Ok(v)
    };
    let t = nums("translation_m", 3)?;
    let r = nums("rotation_vector_rad", 3)?;
    Ok(pose_from_row(&[t[0], t[1], t[2], r[0], r[1], r[2]]))
}

fn parse_url(url: &str, group: Option<i32>) -> Result<RobotUrl> {
    if group.is_some() && !url.starts_with("motoros://") {
        bail!("[robot] motoros_group is for motoros:// URLs");
    }
    if let Some(a) = url.strip_prefix("rsi://") {
        if a.parse::<std::net::SocketAddr>().is_err() {
            bail!("[robot] url = \"{url}\": rsi://HOST:PORT needs an IP address and a port");
        }
        return Ok(RobotUrl::Rsi(a.to_string()));
    }
    if let Some(a) = url.strip_prefix("motoros://") {
        let (host, port) = match a.rsplit_once(':') {
            Some((h, p)) => (
                h.to_string(),
                p.parse::<u16>()
                    .ok()
                    .with_context(|| format!("[robot] url = \"{url}\": bad port"))?,
            ),
            None => (a.to_string(), 50240),
        };
        let g = group.unwrap_or(0);
        if !(0..=3).contains(&g) {
            bail!("[robot] motoros_group = {g} is not in 0..=3");
        }
        return Ok(RobotUrl::Motoros(host, port, g));
    }
    if url == "sim" {
        return Ok(RobotUrl::Sim(Vec::new()));
    }
    if let Some(a) = url.strip_prefix("ur://") {
        let (host, port) = match a.rsplit_once(':') {
            Some((h, p)) => (
                h.to_string(),
                p.parse::<u16>()
                    .ok()
                    .filter(|p| *p > 2)
                    .with_context(|| format!("[robot] url = \"{url}\": bad port"))?,
            ),
            None => (a.to_string(), 30004),
        };
        if host.is_empty() {
            bail!("[robot] url = \"{url}\": ur://HOST[:PORT] needs a host");
        }
        return Ok(RobotUrl::Ur(host, port));
    }
    bail!("[robot] url = \"{url}\": expected rsi://HOST:PORT, motoros://HOST[:PORT], ur://HOST[:PORT] or sim")
}

impl Task {
    /// Read and check a task file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, true)
    }

    /// Read and check a task file for `vservo teach`: its `[goal]` is not read (the file it names
    /// may not exist yet) and is [`Goal::Unset`].
    pub fn load_for_teaching(path: &Path) -> Result<Self> {
        Self::load_with(path, false)
    }

    fn load_with(path: &Path, with_goal: bool) -> Result<Self> {
        let name = format!("task file {}", path.display());
        let text = std::fs::read_to_string(path).with_context(|| format!("{name}: cannot read"))?;
        let mut f: TaskFile = toml::from_str(&text)
            .map_err(|e| crate::runtime::pose_row::toml_error(&name, &text, &e))?;
        if !with_goal {
            f.goal = GoalSection::default();
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_file(f, dir, path).with_context(|| name.clone())
    }

    fn from_file(f: TaskFile, dir: &Path, path: &Path) -> Result<Self> {
        let chain = load_urdf_chain(
            &dir.join(&f.robot.urdf),
            &f.robot.base_link,
            &f.robot.tip_link,
        )
        .map_err(|e| anyhow::anyhow!("[robot] {e}"))?;
        let url = match (parse_url(&f.robot.url, f.robot.motoros_group)?, &f.robot.start_joints_rad) {
            (RobotUrl::Sim(_), None) => bail!("[robot] url = \"sim\" needs start_joints_rad (the joints the simulated robot starts at)"),
            (RobotUrl::Sim(_), Some(q)) => {
                let q0 = nalgebra::DVector::from_column_slice(q);
                if q.len() != chain.dof() {
                    bail!("[robot] start_joints_rad has {} values for the {} joints of {} -> {}", q.len(), chain.dof(), f.robot.base_link, f.robot.tip_link);
                }
                chain.check_limits(&q0).map_err(|e| anyhow::anyhow!("[robot] start_joints_rad: {e}"))?;
                RobotUrl::Sim(q.clone())
            }
            (_, Some(_)) => bail!("[robot] start_joints_rad is for url = \"sim\" (a driver reads the joints from its controller)"),
            (u, None) => u,
        };
        let camera = CameraInfo::load(dir.join(&f.camera.info))
            .map_err(|e| anyhow::anyhow!("[camera] {e}"))?;
        let pose = |p: &PoseOrFile, key: &str| -> Result<Isometry3<f64>> {
            match p {
                PoseOrFile::Inline(r) if r.iter().all(|v| v.is_finite()) => Ok(pose_from_row(r)),
                PoseOrFile::Inline(r) => bail!("[camera] {key} = {r:?} is not finite"),
                PoseOrFile::File(file) => hand_eye_yaml(
                    &dir.join(file),
                    if key == "tip_from_cam" {
                        "gripper_from_cam"
                    } else {
                        key
                    },
                ),
            }
        };
        let mount = match (
            f.camera.mount,
            &f.camera.tip_from_cam,
            &f.camera.base_from_cam,
        ) {
            (Mount::EyeInHand, Some(p), None) => CameraMount::EyeInHand(pose(p, "tip_from_cam")?),
            (Mount::EyeToHand, None, Some(p)) => CameraMount::EyeToHand(pose(p, "base_from_cam")?),
            (Mount::EyeInHand, _, _) => {
                bail!("[camera] mount = \"eye_in_hand\" needs tip_from_cam (and no base_from_cam)")
            }
            (Mount::EyeToHand, _, _) => {
                bail!("[camera] mount = \"eye_to_hand\" needs base_from_cam (and no tip_from_cam)")
            }
        };
        let t = &f.target;
        let target = match t.kind.as_str() {
            "apriltag" => {
                if t.half_side_m.is_some() || t.hsv_low.is_some() || t.hsv_high.is_some() {
                    bail!("[target] half_side_m, hsv_low and hsv_high are for kind = \"markers\"");
                }
                let family: TagFamily = t
                    .family
                    .as_deref()
                    .unwrap_or("tag36h11")
                    .parse()
                    .map_err(|e| anyhow::anyhow!("[target] family: {e}"))?;
                let size_m = t.size_m.context("[target] size_m is missing")?;
                if !(size_m.is_finite() && size_m > 0.0) {
                    bail!("[target] size_m = {size_m} must be > 0");
                }
                TargetModel::AprilTag {
                    family,
                    id: t.id.unwrap_or(0),
                    size_m,
                }
            }
            "markers" => {
                if t.family.is_some() || t.id.is_some() || t.size_m.is_some() {
                    bail!("[target] family, id and size_m are for kind = \"apriltag\"");
                }
                let half_side_m = t
                    .half_side_m
                    .context("[target] half_side_m is missing (kind = \"markers\")")?;
                if !(half_side_m.is_finite() && half_side_m > 0.0) {
                    bail!("[target] half_side_m = {half_side_m} must be > 0");
                }
                let (Some(lo), Some(hi)) = (t.hsv_low, t.hsv_high) else {
                    bail!("[target] kind = \"markers\" needs hsv_low and hsv_high (OpenCV HSV, H in 0..=180)");
                };
                let mut blobs = vservo_vision::BlobParams {
                    kind: vservo_vision::BlobKind::Color {
                        hsv_low: lo,
                        hsv_high: hi,
                    },
                    ..vservo_vision::BlobParams::default()
                };
                if let Some(a) = t.min_area_px {
                    blobs.min_area_px = a;
                }
                if let Some(a) = t.max_area_px {
                    blobs.max_area_px = a;
                }
                blobs
                    .validate()
                    .map_err(|e| anyhow::anyhow!("[target] {e}"))?;
                TargetModel::Markers { half_side_m, blobs }
            }
            k => bail!("[target] kind = \"{k}\": expected \"apriltag\" or \"markers\""),
        };
        let goal = match (&f.goal.cam_from_target, &f.goal.desired) {
            (Some(r), None) if r.iter().all(|v| v.is_finite()) && r[2] > 0.0 => {
                Goal::Pose(pose_from_row(r))
            }
            (Some(r), None) => bail!(
                "[goal] cam_from_target = {r:?}: must be finite with the target in front (z > 0)"
            ),
            (None, Some(file)) => {
                let d = super::teach::Desired::load(&dir.join(file))?;
                d.check_target(&target)?;
                Goal::Taught(Box::new(d))
            }
            (None, None) => Goal::Unset,
            _ => bail!("[goal] needs one of cam_from_target and desired, not both"),
        };
        let decimate = f.target.decimate.unwrap_or(1.0);
        if !(decimate.is_finite() && (1.0..=8.0).contains(&decimate)) {
            bail!("[target] decimate = {decimate} is not in [1, 8]");
        }
        let l = &f.law;
        let uncal_keys = [
            ("control", l.control.is_some()),
            ("lambda", l.lambda.is_some()),
            ("k1", l.k1.is_some()),
            ("k2", l.k2.is_some()),
            ("k3", l.k3.is_some()),
            ("window", l.window.is_some()),
            ("sample_every", l.sample_every.is_some()),
            ("max_linear_m_s", l.max_linear_m_s.is_some()),
            ("max_angular_rad_s", l.max_angular_rad_s.is_some()),
        ];
        let law = match l.kind.as_str() {
            "ibvs" => {
                if let Some((k, _)) = uncal_keys.iter().find(|(_, set)| *set) {
                    bail!("[law] {k} is for kind = \"uncalibrated\"");
                }
                LawKind::Ibvs
            }
            "uncalibrated" => {
                use super::uncalibrated::{UncalibratedControl, UncalibratedOptions};
                let ibvs_keys = [
                    ("gain", l.gain.is_some()),
                    ("gain_zero", l.gain_zero.is_some()),
                    ("gain_inf", l.gain_inf.is_some()),
                    ("gain_slope", l.gain_slope.is_some()),
                    ("depth", l.depth.is_some()),
                ];
                if let Some((k, _)) = ibvs_keys.iter().find(|(_, set)| *set) {
                    bail!("[law] {k} is for kind = \"ibvs\" (the uncalibrated law has lambda and k1, k2, k3, and needs no depth)");
                }
                if matches!(mount, CameraMount::EyeToHand(_)) && f.target.tip_from_target.is_none()
                {
                    bail!("[law] kind = \"uncalibrated\" needs [target] tip_from_target (the nominal grasp)");
                }
                let d = match mount {
                    CameraMount::EyeInHand(_) => UncalibratedOptions::eye_in_hand(),
                    CameraMount::EyeToHand(_) => UncalibratedOptions::default(),
                };
                let control = match l.control.as_deref() {
                    None | Some("pseudo_inverse") => UncalibratedControl::PseudoInverse,
                    Some("paper") => UncalibratedControl::Paper,
                    Some(c) => {
                        bail!("[law] control = \"{c}\": expected \"pseudo_inverse\" or \"paper\"")
                    }
                };
                LawKind::Uncalibrated(UncalibratedOptions {
                    control,
                    lambda: l.lambda.unwrap_or(d.lambda),
                    gains: vservo_control::uncalibrated::FeatureGains {
                        k1: l.k1.unwrap_or(d.gains.k1),
                        k2: l.k2.unwrap_or(d.gains.k2),
                        k3: l.k3.unwrap_or(d.gains.k3),
                    },
                    window: l.window.unwrap_or(d.window),
                    sample_every: l.sample_every.unwrap_or(d.sample_every),
                    max_linear_m_s: l.max_linear_m_s.unwrap_or(d.max_linear_m_s),
                    max_angular_rad_s: l.max_angular_rad_s.unwrap_or(d.max_angular_rad_s),
                    fixed_entry: d.fixed_entry,
                })
            }
            k => bail!("[law] kind = \"{k}\": expected \"ibvs\" or \"uncalibrated\""),
        };
        if let LawKind::Uncalibrated(o) = &law {
            let ok = |v: f64| v.is_finite() && v > 0.0;
            if !(ok(o.lambda)
                && ok(o.gains.k1)
                && ok(o.gains.k2)
                && ok(o.gains.k3)
                && ok(o.max_linear_m_s)
                && ok(o.max_angular_rad_s)
                && o.window >= 1
                && o.sample_every >= 1)
            {
                bail!("[law] lambda, k1, k2, k3, max_linear_m_s, max_angular_rad_s must be finite and > 0, window and sample_every >= 1");
            }
        }
        let tip_from_target = match &f.target.tip_from_target {
            Some(r) if r.iter().all(|v| v.is_finite()) => Some(pose_from_row(r)),
            Some(r) => bail!("[target] tip_from_target = {r:?} is not finite"),
            None => None,
        };
        let gain = match (l.gain, l.gain_zero, l.gain_inf, l.gain_slope) {
            (Some(g), None, None, None) => Gain::Constant(g),
            (None, Some(z), Some(i), Some(s)) => Gain::Adaptive {
                zero: z,
                inf: i,
                slope: s,
            },
            (None, None, None, None) => Gain::Constant(0.8),
            _ => bail!("[law] give either gain or all of gain_zero, gain_inf, gain_slope"),
        };
        let bad_gain = match gain {
            Gain::Constant(g) => !(g.is_finite() && g > 0.0),
            Gain::Adaptive { zero, inf, slope } => {
                ![zero, inf, slope].iter().all(|v| v.is_finite() && *v > 0.0)
            }
        };
        if bad_gain {
            bail!("[law] gains must be finite and > 0");
        }
        if !(l.converge_px.is_finite() && l.converge_px > 0.0) || l.converge_frames == 0 {
            bail!("[law] converge_px must be > 0 and converge_frames >= 1");
        }
        if !(l.max_joint_speed_fraction > 0.0 && l.max_joint_speed_fraction <= 1.0) {
            bail!(
                "[law] max_joint_speed_fraction = {} is not in (0, 1]",
                l.max_joint_speed_fraction
            );
        }
        if !(l.lost_timeout_s.is_finite() && l.lost_timeout_s > 0.0) {
            bail!("[law] lost_timeout_s = {} must be > 0", l.lost_timeout_s);
        }
        f.safety
            .validate()
            .map_err(|e| anyhow::anyhow!("[safety] {e}"))?;
        Ok(Task {
            path: path.to_path_buf(),
            chain,
            url,
            source: f.camera.source,
            camera,
            mount,
            target,
            goal,
            decimate,
            clock: f.camera.clock.unwrap_or(ClockMode::Auto),
            gain,
            depth: l.depth.unwrap_or_else(default_depth),
            converge_px: l.converge_px,
            converge_frames: l.converge_frames,
            max_joint_speed_fraction: l.max_joint_speed_fraction,
            lost_timeout_s: l.lost_timeout_s,
            resume_after_loss: l.resume_after_loss,
            safety: f.safety,
            law,
            tip_from_target,
        })
    }
}
