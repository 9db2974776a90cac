//! # vservo-control
//!
//! From image measurements to joint velocities, with no OpenCV and no I/O: visual features and
//! their interaction matrices, the task Jacobian of points carried by an arm and seen by a fixed
//! camera, the IBVS law with null-space joint-limit avoidance (and joint-limit saturation,
//! [`law::saturated`]), serial-chain kinematics (hand-built or parsed from URDF, [`urdf`]), the Yaskawa MOTOMAN SDA5F and
//! KUKA KR 210 models and the Universal Robots UR5e / UR10e ([`ur_arms`], from UR's DH
//! parameters) (with URDF equivalents in `control/urdf/`), the
//! [`self_motion`] of a redundant arm, and the [`Robot`] trait with a kinematic [`SimRobot`], the
//! [`robot::safety`] layer and the drivers of real controllers ([`robot::rsi`] for KUKA RSI,
//! [`robot::motoros`] for Yaskawa MotoROS, [`robot::ur`] for Universal Robots RTDE) with fake
//! controllers for tests.
//!
//! Equations are those of dual-arm-multicamera-ibvs: section 5.1 (Eq. 18-28) here, the
//! projective path planner of section 3 (Eq. 1-8) in [`path_planning`], and the multi-task IBVS of
//! section 5.2 (Eq. 29-41) with the object features of section 4 in [`multitask`]; where the
//! printed equations are inconsistent the module docs say so and what is implemented. Conventions:
//! twists are `[v; ω]` (linear first); interaction matrices use the camera-velocity convention
//! `ṡ = L v_c`; poses are `b_from_a`; angles in radians.
//!
//! ```
//! use vservo_calib::{Camera, ImagePoint};
//! use vservo_control::{point_interaction_norm, point_interaction_px};
//!
//! // A point on the optical axis at 2 m: moving the camera forward (v_z > 0) leaves it in place,
//! // moving it right (v_x > 0) moves the point left in the image.
//! let l = point_interaction_norm(0.0, 0.0, 2.0);
//! assert_eq!(l[(0, 0)], -0.5);
//! assert_eq!(l[(0, 2)], 0.0);
//!
//! let cam = Camera::new(600.0, 600.0, 320.0, 240.0, 640, 480)?;
//! let l_px = point_interaction_px(&cam, ImagePoint::new(320.0, 240.0), 2.0)?;
//! assert_eq!(l_px[(0, 0)], -300.0); // -f / Z, Eq. 19
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod error;
pub mod eye_to_hand;
pub mod feature_point;
pub mod ik;
pub mod kinematics;
pub mod kr210;
pub mod law;
pub mod multitask;
pub mod path_planning;
pub mod robot;
pub mod sda5f;
pub mod self_motion;
pub mod uncalibrated;
pub mod ur_arms;
pub mod urdf;
pub mod view;

pub use error::{ControlError, Result};
pub use eye_to_hand::{eye_to_hand_point_jacobian, eye_to_hand_point_task, PointTask};
pub use feature_point::{
    point_interaction_norm, point_interaction_px, stacked_error_px, stacked_interaction_px,
    PointFeature,
};
pub use ik::{pose_error, solve_ik, IkOptions};
pub use kinematics::{rpy_isometry, Joint, SerialChain};
pub use law::{
    ibvs_step, ibvs_step_saturated, joint_limit_cost, joint_limit_gradient, pseudo_inverse,
    IbvsOptions, JointCommand, SaturatedCommand,
};
pub use multitask::{
    multitask_jacobian, multitask_step, ActiveMatrix, MobileCameraMount, MobileDesired,
    MultiTaskCameras, MultiTaskCommand, MultiTaskFeatures, MultiTaskOptions, NullSpaceProjector,
    ObjectFeatureSet, ObjectModel, SubTask,
};
pub use path_planning::{
    DualArmPlan, PlannedWaypoints, ProjectivePath, RelativeParams, RotationEigen,
};
pub use robot::safety::{SafetyConfig, SafetyLayer};
pub use robot::{RealTimeSim, Robot, SimRobot, SteppedRobot};
pub use self_motion::{
    hold_self_motion, null_space_posture_error, posture_step, scale_to_speed_limits,
    tool_row_space_projector, PostureStep, SELF_MOTION_PINV_TOLERANCE,
};
pub use urdf::{chain_from_urdf, load_urdf_chain};
pub use view::look_at;
