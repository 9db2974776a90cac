//! Step 2 of dual-arm-multicamera-ibvs: multi-task IBVS of the plug against the socket seen by a
//! fixed camera F and a mobile camera M on the right forearm (sections 4 and 5.2, Eq. 9-17 and
//! 29-41).
//!
//! * [`line`]: the object features `(ρ, θ, k, n)` of one object in one camera, the line
//!   interaction matrix (Eq. 38), the `k` row (Eq. 39; `k = t·d`, not the printed Eq. 11) and
//!   the terminal point from the tip point (Eq. 13).
//! * [`model`]: 3-D feature points of an object, projected into [`line::ObjectFeatureSet`]s.
//! * [`jacobian`]: feature derivatives in F and M (Eq. 33-37) and the 10 × 7 multi-task Jacobian
//!   `J_Rs2` (Eq. 40), with the paper's constant mobile desired features or the exact moving ones.
//! * [`active`]: the sub-tasks and the active matrix (Eq. 30-31).
//! * [`law`]: the control law (Eq. 41) with the paper's or the active-task null-space projector.
//!
//! A control step: measure (or project) the four [`MultiTaskFeatures`], `e =
//! features.error()`, `J = multitask_jacobian(..)`, `multitask_step(&J, &e, &mut active, ..)`.

pub mod active;
pub mod jacobian;
pub mod law;
pub mod line;
pub mod model;
pub mod scene;

pub use active::{ActiveMatrix, SubTask, SwitchEvent, SwitchThresholds};
pub use jacobian::{
    fixed_plug_feature_jacobian, mobile_plug_feature_jacobian, mobile_socket_feature_jacobian,
    multitask_jacobian, tool_twist_jacobian_at_base_origin, MobileCameraMount, MobileDesired,
    MultiTaskCameras, MultiTaskFeatures, MULTITASK_ROWS,
};
pub use law::{multitask_step, MultiTaskCommand, MultiTaskOptions, NullSpaceProjector};
pub use line::{
    k_along_line_px, line_interaction_px, terminal_from_tip, wrap_angle_rad, ObjectFeatureSet,
    MIN_LINE_POINT_SEPARATION_PX,
};
pub use model::ObjectModel;
