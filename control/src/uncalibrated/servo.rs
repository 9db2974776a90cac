//! The three-phase rod alignment of section IV-A of uncalibrated-peg-in-hole (attitude Eq. 8,
//! collinearity, longitudinal Eq. 9) driven by the adaptive controller Eq. 12 and the update
//! law Eq. 15.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3x4, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::adaptive::{FeatureEstimator, FeatureGains};
use super::model::{conditioning, BodyFeature};
use crate::error::{ControlError, Result};
use crate::kinematics::SerialChain;

/// The alignment phase (Fig. 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AlignmentPhase {
    /// Vanishing-point error (Eq. 8), `n = 1` feature.
    Attitude,
    /// Perpendicular distance of `y_p1`, `y_p2` to the lines `y_vdes → y_pdi`, `n = 2`.
    Collinearity,
    /// Contour-point error (Eq. 9), `n = 2`.
    Longitudinal,
    /// The longitudinal error is below its threshold: the rod is at `O_m`.
    Aligned,
}

impl AlignmentPhase {
    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            AlignmentPhase::Attitude => "attitude",
            AlignmentPhase::Collinearity => "collinearity",
            AlignmentPhase::Longitudinal => "longitudinal",
            AlignmentPhase::Aligned => "aligned",
        }
    }
}

/// The paper's gains of section V for one phase and the settings of the whole alignment.
///
/// Units: pixels, metres, seconds, radians. The paper prints `K₁₁ = 5e-8 I₂`,
/// `K₁₂ = K₁₃ = 2e-7 I₂`, `K₂ = 1e3 I₉`, `K₃ = 1e-4 I₂`, without saying the units of `M`. With
/// `M` in pixels and metres (our convention) and the fixed entry at its calibrated value, the
/// defaults are the paper's values (see [`UncalibratedConfig::default`] for why no rescaling is
/// needed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UncalibratedConfig {
    /// Gains of the vanishing point in the attitude phase.
    pub attitude: FeatureGains,
    /// Gains of each contour point in the collinearity phase.
    pub collinearity: FeatureGains,
    /// Gains of each contour point in the longitudinal phase.
    pub longitudinal: FeatureGains,
    /// `threshold_v`: attitude → collinearity when `|Δy_v|` is below it, px (paper: 1).
    pub threshold_v_px: f64,
    /// The attitude switch compares the mean of `Δy_v` over this many frames (the current one
    /// and the ones before it in the attitude phase) with `threshold_v` (1 = the paper's
    /// instantaneous test). The vanishing point of two nearly parallel edges is far from the
    /// image and jitters by tens of pixels with 1 grey level of image noise.
    pub vanishing_switch_frames: usize,
    /// `threshold_transl`: collinearity → longitudinal when both `|Δy_di|` are below it, px
    /// (paper: 0.1).
    pub threshold_transl_px: f64,
    /// Longitudinal → aligned when both `|Δy_pi|` are below it, px (paper: 1).
    pub threshold_longitudinal_px: f64,
    /// `k`: number of stored past samples per feature in Eq. 15.
    pub window: usize,
    /// A sample is stored every this many control steps.
    pub sample_every_steps: usize,
    /// Row-major index of the entry of `M` held fixed (must be used by both features:
    /// a left-block entry, default 10 = `M[(2, 2)]`).
    pub fixed_entry: usize,
    /// The vanishing point is lost when the edges meet at less than this angle, degrees.
    pub min_vanishing_angle_deg: f64,
    /// Image width, px (features must stay inside).
    pub image_width_px: u32,
    /// Image height, px.
    pub image_height_px: u32,
    /// Contour points closer than this to the border stop the arm, px.
    pub border_margin_px: f64,
    /// Smallest accepted [`conditioning`] of an estimate `M̂` (rank test).
    pub min_conditioning: f64,
    /// The twist is scaled (direction kept) to at most this linear speed, m/s.
    pub max_linear_m_s: f64,
    /// ... and this angular speed, rad/s.
    pub max_angular_rad_s: f64,
    /// Gain of the width (depth) term, 1/s; 0 = the paper's law alone. See
    /// [`width_error`] and [`UncalibratedServo::step`]: a deviation from the paper, added to
    /// the collinearity and longitudinal phases because the along-ray depth of the tip is seen
    /// only through the rod's image width, a mode that Eq. 12 converges about 10⁴ times slower
    /// than the others (hours at the paper's gains).
    pub width_gain_per_s: f64,
    /// With the width term on, longitudinal → aligned also needs `|Δw|` below this, px.
    pub threshold_width_px: f64,
    /// ... as the mean over this many frames of the longitudinal phase (`Δw` jitters by about
    /// 0.01 px with 1 grey level of image noise).
    pub width_switch_frames: usize,
    /// Estimate the tool parameters too (section VI): the contour points' end-effector
    /// coordinates are unknown, and each point's estimator works on the lifted parameters
    /// `N(M, ᵉx)` of [`super::tool`] (38 per point) instead of the entries of `M` (11); the
    /// [`RodModel`] given is then only the initial (nominal) tool. `false`: the tool is taken
    /// as known (the rod model is exact). The vanishing point has no tool parameter (the paper
    /// defines it as the image of the end-effector z axis).
    pub estimate_tool: bool,
}

impl Default for UncalibratedConfig {
    /// The paper's gains of section V unchanged: with `M` in pixels and metres, the end
    /// effector at the flange (1.5 m from the rod tip) and the fixed entry `M[(2, 2)]` at its
    /// coarse-calibration value, they give closed-loop time constants below a second for the
    /// features, the speed limits below then set the pace (Fig. 8-10 take 4-11 s).
    fn default() -> Self {
        let paper = |k1: f64| FeatureGains {
            k1,
            k2: 1e3,
            k3: 1e-4,
        };
        Self {
            attitude: paper(5e-8),
            collinearity: paper(2e-7),
            longitudinal: paper(2e-7),
            threshold_v_px: 1.0,
            vanishing_switch_frames: 1,
            threshold_transl_px: 0.1,
            threshold_longitudinal_px: 1.0,
            window: 20,
            sample_every_steps: 5,
            fixed_entry: 10,
            min_vanishing_angle_deg: 0.05,
            image_width_px: 2592,
            image_height_px: 2048,
            border_margin_px: 5.0,
            min_conditioning: 1e-6,
            max_linear_m_s: 0.1,
            max_angular_rad_s: 0.2,
            width_gain_per_s: 0.0,
            threshold_width_px: 0.01,
            width_switch_frames: 1,
            estimate_tool: false,
        }
    }
}

impl UncalibratedConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        self.attitude.validate("attitude")?;
        self.collinearity.validate("collinearity")?;
        self.longitudinal.validate("longitudinal")?;
        let pos = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ControlError::InvalidInput {
                    what: format!("UncalibratedConfig::{what}"),
                    problem: format!("{v} must be finite and > 0"),
                })
            }
        };
        pos("threshold_v_px", self.threshold_v_px)?;
        pos("threshold_transl_px", self.threshold_transl_px)?;
        pos("threshold_longitudinal_px", self.threshold_longitudinal_px)?;
        pos("max_linear_m_s", self.max_linear_m_s)?;
        pos("max_angular_rad_s", self.max_angular_rad_s)?;
        pos("min_conditioning", self.min_conditioning)?;
        pos("threshold_width_px", self.threshold_width_px)?;
        if !(self.width_gain_per_s.is_finite() && self.width_gain_per_s >= 0.0) {
            return Err(ControlError::InvalidInput {
                what: "UncalibratedConfig::width_gain_per_s".into(),
                problem: format!("{} must be finite and >= 0", self.width_gain_per_s),
            });
        }
        if self.window == 0
            || self.sample_every_steps == 0
            || self.vanishing_switch_frames == 0
            || self.width_switch_frames == 0
        {
            return Err(ControlError::InvalidInput {
                what: "UncalibratedConfig::window / sample_every_steps".into(),
                problem: "must be at least 1".into(),
            });
        }
        if self.fixed_entry >= 12 || self.fixed_entry % 4 == 3 {
            return Err(ControlError::InvalidInput {
                what: "UncalibratedConfig::fixed_entry".into(),
                problem: format!(
                    "{} must index the left 3x3 block of M (0..12, not 3, 7, 11)",
                    self.fixed_entry
                ),
            });
        }
        Ok(())
    }

    fn gains(&self, phase: AlignmentPhase) -> FeatureGains {
        match phase {
            AlignmentPhase::Attitude => self.attitude,
            AlignmentPhase::Collinearity => self.collinearity,
            _ => self.longitudinal,
        }
    }
}

/// The rod model in the end-effector frame: the axis direction (the direction whose image is
/// the vanishing point, oriented away from the camera so its depth is positive) and the two
/// end-face points whose images are the contour points `y_p1`, `y_p2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RodModel {
    /// Rod axis in the end-effector frame (unit-free).
    pub axis_ee: Vector3<f64>,
    /// The end-face points of `y_p1`, `y_p2` in the end-effector frame, metres.
    pub points_ee: [Vector3<f64>; 2],
}

/// What the tracker measured this frame, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RodImage {
    /// `y_v` when finite.
    pub vanishing_px: Option<Vector2<f64>>,
    /// Angle between the two edges, radians (conditioning of `y_v`).
    pub edge_angle_rad: f64,
    /// `y_p1`, `y_p2`.
    pub contour_px: [Vector2<f64>; 2],
}

/// The desired features, sampled once at `O_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AlignmentTargets {
    /// `y_vdes`.
    pub vanishing_px: Vector2<f64>,
    /// `y_pd1`, `y_pd2`.
    pub contour_px: [Vector2<f64>; 2],
}

/// Why the alignment stopped the arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StopReason {
    /// The tracker lost the rod.
    TrackingLost(String),
    /// The vanishing point is needed but the edges are (nearly) parallel.
    VanishingPointLost {
        /// Angle between the edges, degrees.
        edge_angle_deg: f64,
    },
    /// A contour point left the image (or its margin).
    FeatureOutsideImage {
        /// Which point (0 or 1).
        index: usize,
        /// Where, pixels.
        u_px: f64,
        /// Where, pixels.
        v_px: f64,
    },
    /// An estimate `θ̂` holds NaN or infinity.
    NonFiniteEstimate {
        /// `vanishing`, `point 1` or `point 2`.
        feature: String,
    },
    /// An estimate `M̂` is rank-deficient (or nearly).
    RankDeficientEstimate {
        /// Which feature.
        feature: String,
        /// Its conditioning.
        conditioning: f64,
    },
    /// An estimated depth `ĉ_z` is not positive.
    NonPositiveDepth {
        /// Which feature.
        feature: String,
        /// The depth.
        depth: f64,
    },
    /// The computed twist was not finite.
    NonFiniteCommand,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::TrackingLost(r) => write!(f, "tracking lost: {r}"),
            StopReason::VanishingPointLost { edge_angle_deg } => write!(
                f,
                "vanishing point lost: at infinity or edges only {edge_angle_deg:.3} deg apart"
            ),
            StopReason::FeatureOutsideImage { index, u_px, v_px } => write!(
                f,
                "contour point {} at ({u_px:.1}, {v_px:.1}) px left the image",
                index + 1
            ),
            StopReason::NonFiniteEstimate { feature } => {
                write!(f, "estimate of {feature}: not finite")
            }
            StopReason::RankDeficientEstimate {
                feature,
                conditioning,
            } => write!(
                f,
                "estimate of {feature}: rank-deficient projection (conditioning {conditioning:.2e})"
            ),
            StopReason::NonPositiveDepth { feature, depth } => {
                write!(
                    f,
                    "estimate of {feature}: depth {depth:.3e} is not positive"
                )
            }
            StopReason::NonFiniteCommand => write!(f, "computed twist: not finite"),
        }
    }
}

/// The state after a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ServoStatus {
    /// Servoing.
    Running,
    /// The longitudinal phase ended: aligned with `O_m`.
    Aligned,
    /// Stopped; the twist is zero.
    Stopped(StopReason),
}

/// The result of [`UncalibratedServo::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct ServoStep {
    /// The phase the twist belongs to.
    pub phase: AlignmentPhase,
    /// True when the phase changed this step.
    pub switched: bool,
    /// The commanded end-effector twist `ṙ = [v; ω]` (base frame), scaled to the speed limits;
    /// zero when stopped or aligned. Always finite.
    pub twist: Vector6<f64>,
    /// Status.
    pub status: ServoStatus,
    /// `|Δy_v|` (Eq. 8), px, when the vanishing point is measured.
    pub vanishing_error_px: Option<f64>,
    /// `max_i |Δy_di|` (collinearity), px.
    pub collinearity_error_px: f64,
    /// `max_i |Δy_pi|` (Eq. 9), px.
    pub longitudinal_error_px: f64,
    /// Width error `Δw` ([`width_error`]), px.
    pub width_error_px: f64,
}

/// `Δy_v = y_v − y_vdes` (Eq. 8).
pub fn vanishing_error(y_v: &Vector2<f64>, targets: &AlignmentTargets) -> Vector2<f64> {
    y_v - targets.vanishing_px
}

/// `Δy_di`: the vector from the line through `y_vdes` and `y_pdi` to `y_pi`, perpendicular to
/// it (section IV-A-2, blue lines of Fig. 5b). Falls back to `y_pi − y_pdi` when the two
/// desired points coincide.
pub fn collinearity_error(
    y_p: &Vector2<f64>,
    i: usize,
    targets: &AlignmentTargets,
) -> Vector2<f64> {
    let d = targets.contour_px[i] - targets.vanishing_px;
    let diff = y_p - targets.contour_px[i];
    let n = d.norm();
    if !(n > 0.0) {
        return diff;
    }
    let t = d / n;
    diff - t * t.dot(&diff)
}

/// Unit normal of the desired edge line through `y_vdes` and `y_pdi` (`None` when they
/// coincide); the normals of both lines point the same way.
fn desired_line_normal(i: usize, targets: &AlignmentTargets) -> Option<Vector2<f64>> {
    let d = |k: usize| {
        let d = targets.contour_px[k] - targets.vanishing_px;
        let n = d.norm();
        (n > 0.0).then(|| Vector2::new(-d.y, d.x) / n)
    };
    let n0 = d(0)?;
    let ni = d(i)?;
    Some(if ni.dot(&n0) < 0.0 { -ni } else { ni })
}

/// The width error `Δw = n₁ᵀ Δy_d1 − n₂ᵀ Δy_d2`, px: how much farther apart the contour points
/// are, across the desired edge lines (`n_i` their normals), than the desired edges at the
/// same place along the rod. The desired edges meet at `y_vdes`, so `Δw` does not change when
/// the rod slides along its axis at the desired attitude; it is the (only) image of the tip's
/// displacement along the viewing ray (about 0.034 px per mm at 1.1 m for the 16 mm rod).
/// Not in the paper (see [`UncalibratedConfig::width_gain_per_s`]). NaN when a desired line is
/// degenerate.
pub fn width_error(contour_px: &[Vector2<f64>; 2], targets: &AlignmentTargets) -> f64 {
    let e = |i: usize| {
        desired_line_normal(i, targets).map_or(f64::NAN, |n| {
            n.dot(&(contour_px[i] - targets.contour_px[i]))
        })
    };
    e(0) - e(1)
}

/// `Δy_pi = y_pi − y_pdi` (Eq. 9).
pub fn longitudinal_error(
    y_p: &Vector2<f64>,
    i: usize,
    targets: &AlignmentTargets,
) -> Vector2<f64> {
    y_p - targets.contour_px[i]
}

const NAMES: [&str; 3] = ["vanishing point", "point 1", "point 2"];

/// What the last step used, kept for the update of Eq. 15.
#[derive(Debug, Clone)]
struct Pending {
    base_from_ee: Isometry3<f64>,
    active: Vec<(usize, Vector2<f64>, Vector2<f64>)>,
    phase: AlignmentPhase,
}

/// The uncalibrated three-phase alignment: three estimators (vanishing point, two contour
/// points, each with its own parameters as in the paper), the phase logic and the checks that
/// stop the arm.
#[derive(Debug, Clone)]
pub struct UncalibratedServo {
    config: UncalibratedConfig,
    estimators: [FeatureEstimator; 3],
    targets: AlignmentTargets,
    phase: AlignmentPhase,
    steps: usize,
    pending: Option<Pending>,
    /// The last `Δy_v` of the attitude phase (at most `vanishing_switch_frames`).
    vp_history: std::collections::VecDeque<Vector2<f64>>,
    /// The last `Δw` of the longitudinal phase (at most `width_switch_frames`).
    dw_history: std::collections::VecDeque<f64>,
}

impl UncalibratedServo {
    /// A servo starting in the attitude phase with every estimate at `m0` (the coarse
    /// calibration). Fails on an invalid config or an unusable `m0`.
    pub fn new(
        config: UncalibratedConfig,
        m0: &Matrix3x4<f64>,
        rod: &RodModel,
        targets: AlignmentTargets,
    ) -> Result<Self> {
        config.validate()?;
        let k = config.window;
        let f = config.fixed_entry;
        let point = |x: Vector3<f64>| {
            if config.estimate_tool {
                FeatureEstimator::with_tool(BodyFeature::point(x), m0, f, k)
            } else {
                FeatureEstimator::new(BodyFeature::point(x), m0, f, k)
            }
        };
        let estimators = [
            FeatureEstimator::new(BodyFeature::direction(rod.axis_ee), m0, f, k)?,
            point(rod.points_ee[0])?,
            point(rod.points_ee[1])?,
        ];
        Ok(Self {
            config,
            estimators,
            targets,
            phase: AlignmentPhase::Attitude,
            steps: 0,
            pending: None,
            vp_history: std::collections::VecDeque::new(),
            dw_history: std::collections::VecDeque::new(),
        })
    }

    /// The current phase.
    pub fn phase(&self) -> AlignmentPhase {
        self.phase
    }

    /// The estimators: vanishing point, point 1, point 2.
    pub fn estimators(&self) -> &[FeatureEstimator; 3] {
        &self.estimators
    }

    /// Mutable access to the estimators (e.g. to inject a bad estimate in a test).
    pub fn estimators_mut(&mut self) -> &mut [FeatureEstimator; 3] {
        &mut self.estimators
    }

    /// The configuration.
    pub fn config(&self) -> &UncalibratedConfig {
        &self.config
    }

    /// The targets.
    pub fn targets(&self) -> &AlignmentTargets {
        &self.targets
    }

    fn stopped(&mut self, reason: StopReason, v: Option<f64>, c: f64, l: f64) -> ServoStep {
        self.pending = None;
        ServoStep {
            phase: self.phase,
            switched: false,
            twist: Vector6::zeros(),
            status: ServoStatus::Stopped(reason),
            vanishing_error_px: v,
            collinearity_error_px: c,
            longitudinal_error_px: l,
            width_error_px: f64::NAN,
        }
    }

    /// One control step (Eq. 12) at end-effector pose `base_from_ee` (from the robot's
    /// kinematics) with this frame's measurement (`Err(reason)` when the tracker lost the rod).
    /// Switches phase when the current one's error is below its threshold. The twist is zero
    /// whenever the status is not `Running`. Call [`Self::update`] with the executed twist
    /// afterwards.
    pub fn step(
        &mut self,
        base_from_ee: &Isometry3<f64>,
        measured: std::result::Result<&RodImage, String>,
    ) -> ServoStep {
        self.pending = None;
        let img = match measured {
            Ok(m) => *m,
            Err(reason) => {
                return self.stopped(StopReason::TrackingLost(reason), None, f64::NAN, f64::NAN)
            }
        };
        let vp_ok = img.edge_angle_rad.to_degrees() >= self.config.min_vanishing_angle_deg;
        let vp_err = img
            .vanishing_px
            .filter(|_| vp_ok)
            .map(|v| vanishing_error(&v, &self.targets).norm());
        let coll = (0..2)
            .map(|i| collinearity_error(&img.contour_px[i], i, &self.targets).norm())
            .fold(0.0, f64::max);
        let long = (0..2)
            .map(|i| longitudinal_error(&img.contour_px[i], i, &self.targets).norm())
            .fold(0.0, f64::max);
        let dw = width_error(&img.contour_px, &self.targets);
        if self.phase == AlignmentPhase::Longitudinal && dw.is_finite() {
            if self.dw_history.len() == self.config.width_switch_frames {
                self.dw_history.pop_front();
            }
            self.dw_history.push_back(dw);
        } else {
            self.dw_history.clear();
        }
        let width_ok = self.config.width_gain_per_s == 0.0
            || (self.dw_history.len() == self.config.width_switch_frames
                && (self.dw_history.iter().sum::<f64>() / self.dw_history.len() as f64).abs()
                    < self.config.threshold_width_px);
        // Bad measurements stop the arm.
        let (w, h) = (
            f64::from(self.config.image_width_px),
            f64::from(self.config.image_height_px),
        );
        let mg = self.config.border_margin_px;
        for (index, p) in img.contour_px.iter().enumerate() {
            let inside = p.iter().all(|v| v.is_finite())
                && p.x >= mg
                && p.y >= mg
                && p.x <= w - 1.0 - mg
                && p.y <= h - 1.0 - mg;
            if !inside {
                return self.stopped(
                    StopReason::FeatureOutsideImage {
                        index,
                        u_px: p.x,
                        v_px: p.y,
                    },
                    vp_err,
                    coll,
                    long,
                );
            }
        }
        // The mean Δy_v of the attitude switch.
        let vp_switch_err = match img.vanishing_px.filter(|_| vp_ok) {
            Some(v) if self.phase == AlignmentPhase::Attitude => {
                if self.vp_history.len() == self.config.vanishing_switch_frames {
                    self.vp_history.pop_front();
                }
                self.vp_history
                    .push_back(vanishing_error(&v, &self.targets));
                let n = self.vp_history.len();
                (n == self.config.vanishing_switch_frames)
                    .then(|| (self.vp_history.iter().sum::<Vector2<f64>>() / n as f64).norm())
            }
            _ => {
                self.vp_history.clear();
                None
            }
        };
        // Phase switches.
        let start = self.phase;
        loop {
            let next = match self.phase {
                AlignmentPhase::Attitude => match vp_switch_err {
                    Some(e) if e < self.config.threshold_v_px => AlignmentPhase::Collinearity,
                    _ => break,
                },
                AlignmentPhase::Collinearity if coll < self.config.threshold_transl_px => {
                    AlignmentPhase::Longitudinal
                }
                AlignmentPhase::Longitudinal
                    if long < self.config.threshold_longitudinal_px && width_ok =>
                {
                    AlignmentPhase::Aligned
                }
                _ => break,
            };
            self.phase = next;
        }
        let switched = self.phase != start;
        if self.phase == AlignmentPhase::Aligned {
            return ServoStep {
                phase: self.phase,
                switched,
                twist: Vector6::zeros(),
                status: ServoStatus::Aligned,
                vanishing_error_px: vp_err,
                collinearity_error_px: coll,
                longitudinal_error_px: long,
                width_error_px: dw,
            };
        }
        // The active features and their errors (Eq. 10, 11).
        let active: Vec<(usize, Vector2<f64>, Vector2<f64>)> = match self.phase {
            AlignmentPhase::Attitude => {
                let Some(v) = img.vanishing_px.filter(|_| vp_ok) else {
                    return self.stopped(
                        StopReason::VanishingPointLost {
                            edge_angle_deg: img.edge_angle_rad.to_degrees(),
                        },
                        vp_err,
                        coll,
                        long,
                    );
                };
                vec![(0, v, vanishing_error(&v, &self.targets))]
            }
            AlignmentPhase::Collinearity => (0..2)
                .map(|i| {
                    let y = img.contour_px[i];
                    (i + 1, y, collinearity_error(&y, i, &self.targets))
                })
                .collect(),
            _ => (0..2)
                .map(|i| {
                    let y = img.contour_px[i];
                    (i + 1, y, longitudinal_error(&y, i, &self.targets))
                })
                .collect(),
        };
        // Estimate checks.
        for &(k, _, _) in &active {
            let est = &self.estimators[k];
            let feature = NAMES[k].to_string();
            if !est.theta().iter().all(|v| v.is_finite()) {
                return self.stopped(
                    StopReason::NonFiniteEstimate { feature },
                    vp_err,
                    coll,
                    long,
                );
            }
            let c = conditioning(&est.m_hat());
            if !(c >= self.config.min_conditioning) {
                return self.stopped(
                    StopReason::RankDeficientEstimate {
                        feature,
                        conditioning: c,
                    },
                    vp_err,
                    coll,
                    long,
                );
            }
            let z = est.depth_hat(base_from_ee);
            if !(z > 0.0) {
                return self.stopped(
                    StopReason::NonPositiveDepth { feature, depth: z },
                    vp_err,
                    coll,
                    long,
                );
            }
        }
        // Eq. 12.
        let gains = self.config.gains(self.phase);
        let mut twist = Vector6::zeros();
        for &(k, y, dy) in &active {
            twist += self.estimators[k].control_term(base_from_ee, &y, &dy, gains.k1);
        }
        if self.config.width_gain_per_s > 0.0 && self.phase != AlignmentPhase::Attitude {
            twist += self.width_term(base_from_ee, &img, dw);
        }
        let twist = scale_twist(
            &twist,
            self.config.max_linear_m_s,
            self.config.max_angular_rad_s,
        );
        if !twist.iter().all(|v| v.is_finite()) {
            return self.stopped(StopReason::NonFiniteCommand, vp_err, coll, long);
        }
        self.pending = Some(Pending {
            base_from_ee: *base_from_ee,
            active,
            phase: self.phase,
        });
        ServoStep {
            phase: self.phase,
            switched,
            twist,
            status: ServoStatus::Running,
            vanishing_error_px: vp_err,
            collinearity_error_px: coll,
            longitudinal_error_px: long,
            width_error_px: dw,
        }
    }

    /// The update law Eq. 15 for the features of the last [`Self::step`], with the twist the
    /// robot executed over `dt_s` (after its own scaling); stores a window sample every
    /// `sample_every_steps` steps. Does nothing when the last step was not `Running`.
    pub fn update(&mut self, executed_twist: &Vector6<f64>, dt_s: f64) -> Result<()> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        let gains = self.config.gains(p.phase);
        let sample = self.steps.is_multiple_of(self.config.sample_every_steps);
        self.steps += 1;
        for (k, y, dy) in p.active {
            let est = &mut self.estimators[k];
            if sample {
                est.record(&p.base_from_ee, &y);
            }
            est.update(&p.base_from_ee, &y, &dy, executed_twist, &gains, dt_s)?;
        }
        Ok(())
    }

    /// The Lyapunov function Eq. 16 over the features active in `phase`, with the true `M`, the
    /// pose and the measurement (the same `Δy` as the controller), the rod model the servo was
    /// given taken as the true one.
    pub fn lyapunov(
        &self,
        phase: AlignmentPhase,
        m_true: &Matrix3x4<f64>,
        base_from_ee: &Isometry3<f64>,
        img: &RodImage,
    ) -> Result<f64> {
        let rod = RodModel {
            axis_ee: self.estimators[0].feature.x_ee,
            points_ee: [
                self.estimators[1].feature.x_ee,
                self.estimators[2].feature.x_ee,
            ],
        };
        self.lyapunov_true(phase, m_true, &rod, base_from_ee, img)
    }

    /// [`Self::lyapunov`] against the true camera `m_true` and the true rod `rod_true` (the
    /// true tool). For evaluation only: a controller has neither.
    pub fn lyapunov_true(
        &self,
        phase: AlignmentPhase,
        m_true: &Matrix3x4<f64>,
        rod_true: &RodModel,
        base_from_ee: &Isometry3<f64>,
        img: &RodImage,
    ) -> Result<f64> {
        let gains = self.config.gains(phase);
        let terms: Vec<(usize, Vector2<f64>)> = match phase {
            AlignmentPhase::Attitude => match img.vanishing_px {
                Some(v) => vec![(0, vanishing_error(&v, &self.targets))],
                None => return Ok(f64::NAN),
            },
            AlignmentPhase::Collinearity => (0..2)
                .map(|i| {
                    (
                        i + 1,
                        collinearity_error(&img.contour_px[i], i, &self.targets),
                    )
                })
                .collect(),
            _ => (0..2)
                .map(|i| {
                    (
                        i + 1,
                        longitudinal_error(&img.contour_px[i], i, &self.targets),
                    )
                })
                .collect(),
        };
        let mut v = 0.0;
        for (k, dy) in terms {
            let x_true = match k {
                0 => rod_true.axis_ee,
                _ => rod_true.points_ee[k - 1],
            };
            v += self.estimators[k].lyapunov_true(m_true, &x_true, base_from_ee, &dy, &gains)?;
        }
        Ok(v)
    }

    /// The width term (not in the paper): the translation `v = −k_w Ĵ_wᵀ Δw / |Ĵ_w|²` along
    /// the estimated gradient [`Self::width_gradient`] of the width error. `Ĵ_w` points about
    /// along the viewing ray of the tip, where Eq. 12 barely moves the rod; an error of its
    /// direction (a wrong `M̂`) moves the points sideways, which Eq. 12 then corrects. Zero when
    /// `Δw` or the gradient is unusable.
    fn width_term(&self, base_from_ee: &Isometry3<f64>, img: &RodImage, dw: f64) -> Vector6<f64> {
        let Some(j) = self.width_gradient(base_from_ee, img) else {
            return Vector6::zeros();
        };
        let n2 = j.norm_squared();
        if !(dw.is_finite() && n2.is_finite() && n2 > 0.0) {
            return Vector6::zeros();
        }
        let v = -j * (self.config.width_gain_per_s * dw / n2);
        Vector6::new(v.x, v.y, v.z, 0.0, 0.0, 0.0)
    }

    /// `Ĵ_w = n₁ᵀ L̂₁ − n₂ᵀ L̂₂` (translation columns, px/m): the estimated gradient of
    /// [`width_error`] with respect to the end-effector translation, `L̂_i = Â_i / ĉ_zi` the
    /// interaction matrix of contour point `i` from its estimate (Eq. 6 and 4 with `M̂_i`),
    /// `n_i` the normals of the desired edge lines. `None` when a desired line is degenerate.
    pub fn width_gradient(
        &self,
        base_from_ee: &Isometry3<f64>,
        img: &RodImage,
    ) -> Option<Vector3<f64>> {
        let mut j = Vector3::zeros();
        for i in 0..2 {
            let n = desired_line_normal(i, &self.targets)?;
            let est = &self.estimators[i + 1];
            let a = est.a_hat(base_from_ee, &img.contour_px[i]);
            let z = est.depth_hat(base_from_ee);
            let row = n.transpose() * a.fixed_columns::<3>(0) / z;
            let sign = if i == 0 { 1.0 } else { -1.0 };
            j += row.transpose() * sign;
        }
        Some(j)
    }
}

/// `twist` scaled as a whole so that `|v| <= max_linear` and `|ω| <= max_angular`; zero when
/// not finite.
pub fn scale_twist(twist: &Vector6<f64>, max_linear: f64, max_angular: f64) -> Vector6<f64> {
    if !twist.iter().all(|v| v.is_finite()) {
        return Vector6::zeros();
    }
    let v = twist.fixed_rows::<3>(0).norm();
    let w = twist.fixed_rows::<3>(3).norm();
    let mut s: f64 = 1.0;
    if v > max_linear {
        s = s.min(max_linear / v);
    }
    if w > max_angular {
        s = s.min(max_angular / w);
    }
    twist * s
}

/// Joint velocities that produce the end-effector twist `twist` (`J(q) q̇ = ṙ`, the chain's
/// geometric Jacobian): `q̇ = J⁻¹ ṙ` for a 6-DOF chain. Fails when the smallest singular
/// value of `J` is below `min_singular` (near a singularity), on bad inputs or a non-finite
/// result.
pub fn twist_to_joint_velocities(
    chain: &SerialChain,
    q: &DVector<f64>,
    twist: &Vector6<f64>,
    min_singular: f64,
) -> Result<DVector<f64>> {
    let j = chain.jacobian(q)?;
    let j = DMatrix::from_iterator(6, chain.dof(), j.iter().copied());
    let svd = j.clone().svd(true, true);
    let smallest = svd.singular_values.min();
    if !(smallest >= min_singular) || chain.dof() < 6 {
        return Err(ControlError::Singular {
            what: format!("Jacobian of chain {}", chain.name),
            problem: format!("smallest singular value {smallest:.2e} < {min_singular:.2e}"),
        });
    }
    let rhs = DVector::from_column_slice(twist.as_slice());
    let qd = svd
        .solve(&rhs, min_singular * 1e-3)
        .map_err(|e| ControlError::Singular {
            what: format!("Jacobian of chain {}", chain.name),
            problem: e.to_string(),
        })?;
    if !qd.iter().all(|v| v.is_finite()) {
        return Err(ControlError::NonFinite {
            what: "joint velocities of the twist".into(),
        });
    }
    Ok(qd)
}
