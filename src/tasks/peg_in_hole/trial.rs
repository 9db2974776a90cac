//! One peg-in-hole trial: both methods from the same start.

#[allow(unused_imports)]
use super::*;
use anyhow::Result;
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_control::uncalibrated::AlignmentTargets;

/// Runs one seeded trial: the adaptive method, and IBVS when `with_ibvs`.
pub fn run_trial(
    world: &PegInHoleWorld,
    targets: &AlignmentTargets,
    seed: u64,
    with_ibvs: bool,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<TrialOutcome> {
    run_trial_recorded(world, targets, seed, with_ibvs, progress, None)
}

/// [`run_trial`], recording the adaptive method's phase 2 into `recorder` when given.
pub fn run_trial_recorded(
    world: &PegInHoleWorld,
    targets: &AlignmentTargets,
    seed: u64,
    with_ibvs: bool,
    progress: Option<&indicatif::ProgressBar>,
    recorder: Option<&mut crate::tasks::peg_in_hole::record::PegRecorder>,
) -> Result<TrialOutcome> {
    let s = &world.scenario;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let e_tip = rng.gen_range(-s.layout.plate_tip_error_max_m..s.layout.plate_tip_error_max_m);
    let phi = e_tip / world.tip_radius_m;
    let c = coarse(world, &mut rng);
    // The true rod off the nominal tool (drawn after the plate and the camera, so those stay
    // what they were for each seed before the tool error existed).
    let lat = s.tool_offset_lateral_max_m;
    let ax = s.tool_offset_axial_max_m;
    let mut draw = |m: f64| if m > 0.0 { rng.gen_range(-m..=m) } else { 0.0 };
    let tool = Vector3::new(draw(lat), draw(lat), draw(ax));
    let tcp_from_rod = Isometry3::translation(tool.x, tool.y, tool.z);
    // What the controller is given (no field of the world).
    let known = PegControllerModel::given(world, &c, targets);
    // Phase 1: PTP from a home pose (A1 turned away) to the taught approach pose.
    let mut home = world.q_approach.clone();
    home[0] += 0.6;
    let ptp = ptp_time(&world.chain, &home, &world.q_approach, s.ptp_speed_fraction);
    // Both methods from the same start, coarse calibration and nominal tool.
    let run = |method, recorder| {
        run_method(
            world,
            method,
            phi,
            &tcp_from_rod,
            &known,
            &world.q_approach,
            seed,
            progress,
            recorder,
        )
    };
    let adaptive = run(Method::Adaptive, recorder)?;
    let ibvs = if with_ibvs {
        run(Method::Ibvs, None)?
    } else {
        MethodOutcome {
            method: Method::Ibvs,
            converged: false,
            status: crate::runtime::summary::RunStatus::NotRun,
            steps: 0,
            servo_time_s: 0.0,
            final_feature_error_px: f64::NAN,
            om_position_error_mm: [f64::NAN; 3],
            om_orientation_error_deg: [f64::NAN; 3],
            om_error_along_ray_mm: f64::NAN,
            om_error_across_ray_mm: f64::NAN,
            final_position_error_mm: [f64::NAN; 3],
            final_orientation_error_deg: [f64::NAN; 3],
            insertion: None,
            switches: Vec::new(),
            joint_limit_margin_min_rad: f64::NAN,
            records: Vec::new(),
        }
    };
    Ok(TrialOutcome {
        seed,
        plate_tip_error_mm: e_tip * 1e3,
        intrinsics_error: c.intrinsics_error,
        camera_position_error_mm: c.position_error_mm,
        camera_rotation_error_deg: c.rotation_error_deg,
        tool_offset_mm: [tool.x * 1e3, tool.y * 1e3, tool.z * 1e3],
        ptp_time_s: ptp,
        adaptive,
        ibvs,
    })
}
