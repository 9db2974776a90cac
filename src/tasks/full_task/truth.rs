//! The held objects as they truly are (world side): the nominal plug and socket (or lid and cup)
//! with the per-trial geometry and grasp errors of the scenario's `world_error`
//! ([`crate::tasks::pre_align::world_error`]). The renderer draws these and the evaluation
//! measures the relative pose between them; the controller never sees them — it keeps the
//! nominal objects ([`super::controller::AlignController`]).

#[allow(unused_imports)]
use super::*;
use crate::tasks::pre_align::world_error::{symmetric, WorldErrorSpec};
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vservo_datasets::{HeldObject, Shape};

/// The held objects as they are in the world of one trial.
#[derive(Debug, Clone)]
pub struct WorldObjects {
    /// The right tool's (moving) object.
    pub plug: HeldObject,
    /// The left tool's (still) object.
    pub socket: HeldObject,
}

/// The world of full-task trial `seed`: the true objects ([`true_objects`]) drawn in the
/// pre-alignment world's scene, the scenario's nominal `held_objects` kept by its controller.
/// Without grasp and geometry errors the scene holds the scenario's `held_objects` as they are.
pub fn set_up_world(
    scenario: &FullTaskScenario,
    seed: u64,
) -> anyhow::Result<(crate::tasks::pre_align::PreAlignLoop, WorldObjects)> {
    let spec = &scenario.step1.world_error;
    let nominal = scenario
        .pair
        .objects(scenario.plug_spin_rad, scenario.socket_spin_rad);
    let (plug, socket) = true_objects(spec, nominal, seed);
    let held = (spec.grasp_mm > 0.0 || spec.grasp_deg > 0.0 || spec.geometry_mm > 0.0).then(|| {
        let mut p = plug.primitives.clone();
        p.extend(socket.primitives.iter().cloned());
        p
    });
    let pre =
        crate::tasks::pre_align::PreAlignLoop::new_with_held(scenario.step1.clone(), seed, held)?;
    Ok((pre, WorldObjects { plug, socket }))
}

/// Seed offset of the object-error draws (grasp and geometry; their own stream).
const OBJECT_ERROR_STREAM: u64 = 0x0B1E_C700_0000_0001;

/// The true (moving, still) objects of trial `seed`: `nominal` = (right tool's, left tool's)
/// objects as the scenario builds them, each with its geometry error, then its grasp error.
/// With both bounds 0 the objects are the nominal ones, bit for bit.
pub fn true_objects(
    spec: &WorldErrorSpec,
    nominal: (HeldObject, HeldObject),
    seed: u64,
) -> (HeldObject, HeldObject) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ OBJECT_ERROR_STREAM);
    let mut draw = |o: HeldObject| {
        let o = with_geometry_error(o, spec.geometry_mm, &mut rng);
        let grasp = spec.grasp_error(&mut rng);
        grasped(o, &grasp)
    };
    let moving = draw(nominal.0);
    let still = draw(nominal.1);
    (moving, still)
}

/// `o` held off its nominal pose: `tool_from_true = error * tool_from_nominal` for every
/// primitive and model point.
pub fn grasped(o: HeldObject, error: &Isometry3<f64>) -> HeldObject {
    if *error == Isometry3::identity() {
        return o;
    }
    moved(o, error)
}

/// `o` with its geometry off by up to `bound_mm`: the body (the primitive named `*body`) gets a
/// radius error and a length error (its start stays, its end face moves along the axis); every
/// other cylinder and disc its own radius error; what sits on the far half of the body (the end
/// face's pins and holes, a tip mark near the end) moves with the end face, and a tip mark on the
/// side surface moves out with the body's radius. A fixed number of values is drawn per
/// primitive whatever the bound.
pub fn with_geometry_error(mut o: HeldObject, bound_mm: f64, rng: &mut impl Rng) -> HeldObject {
    let d_radius = symmetric(rng, bound_mm) / 1000.0;
    let d_length = symmetric(rng, bound_mm) / 1000.0;
    let own: Vec<f64> = o
        .primitives
        .iter()
        .map(|_| symmetric(rng, bound_mm) / 1000.0)
        .collect();
    if bound_mm == 0.0 {
        return o;
    }
    let dir = o.axis_dir();
    let start = o.axis_start_m;
    let along = |p: &Isometry3<f64>| (p.translation.vector - start.coords).dot(&dir);
    let body_mid = o
        .primitives
        .iter()
        .find(|p| p.name.ends_with("body"))
        .map(|p| along(&p.frame_from_primitive))
        .unwrap_or(f64::INFINITY);
    let end_shift = Translation3::from(dir * d_length);
    let nominal_radius = o.radius_m;
    let mut radius_delta = None;
    for (p, d_own) in o.primitives.iter_mut().zip(own) {
        let is_body = p.name.ends_with("body");
        let is_tip = p.name.ends_with("tip");
        let on_end = !is_body && along(&p.frame_from_primitive) > body_mid;
        match &mut p.shape {
            Shape::Cylinder {
                radius_m,
                half_length_m,
            } => {
                let d = if is_body { d_radius } else { d_own };
                if (*radius_m - nominal_radius).abs() < 1e-12 && radius_delta.is_none() {
                    radius_delta = Some(d);
                }
                *radius_m += d;
                if is_body {
                    *half_length_m += 0.5 * d_length;
                    p.frame_from_primitive =
                        Translation3::from(dir * (0.5 * d_length)) * p.frame_from_primitive;
                }
            }
            Shape::Disc { radius_m } => *radius_m += d_own,
            _ => {}
        }
        if on_end {
            p.frame_from_primitive = end_shift * p.frame_from_primitive;
        }
        if is_tip {
            // A mark on the side surface moves out with the body's radius.
            let normal: Vector3<f64> = p.frame_from_primitive.rotation * Vector3::z();
            let radial = normal - dir * normal.dot(&dir);
            if radial.norm() > 0.5 {
                p.frame_from_primitive =
                    Translation3::from(radial.normalize() * d_radius) * p.frame_from_primitive;
            }
            o.frame_from_tip_mark = p.frame_from_primitive;
            o.tip_mark_m = p.frame_from_primitive.translation.vector.into();
            if let Shape::Disc { radius_m } = p.shape {
                o.tip_mark_radius_m = radius_m;
            }
        }
    }
    o.terminal_m += dir * d_length;
    o.radius_m += radius_delta.unwrap_or(0.0);
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> (HeldObject, HeldObject) {
        ObjectPair::PlugSocket.objects(0.3, -0.2)
    }

    #[test]
    fn no_error_gives_the_nominal_objects() {
        let (p, s) = true_objects(&WorldErrorSpec::default(), nominal(), 5);
        let (np, ns) = nominal();
        assert_eq!(p.primitives, np.primitives);
        assert_eq!(s.primitives, ns.primitives);
        assert_eq!((p.terminal_m, s.tip_mark_m), (np.terminal_m, ns.tip_mark_m));
    }

    #[test]
    fn geometry_error_moves_the_end_face_and_the_mark_consistently() {
        let (np, _) = nominal();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let p = with_geometry_error(np.clone(), 0.5, &mut rng);
        let d_len =
            (p.terminal_m - p.axis_start_m).norm() - (np.terminal_m - np.axis_start_m).norm();
        let d_r = p.radius_m - np.radius_m;
        assert!(d_len.abs() <= 0.5e-3 && d_r.abs() <= 0.5e-3);
        assert!(d_len.abs() > 1e-6 && d_r.abs() > 1e-6, "{d_len} {d_r}");
        // The tip mark keeps its place relative to the end face and on the surface.
        let axis = np.axis_dir();
        let rel = |o: &HeldObject| o.tip_mark_m - o.terminal_m;
        let (a, b) = (rel(&np), rel(&p));
        assert!((a.dot(&axis) - b.dot(&axis)).abs() < 1e-12);
        let radial = |v: nalgebra::Vector3<f64>| (v - axis * v.dot(&axis)).norm();
        assert!((radial(b) - radial(a) - d_r).abs() < 1e-12);
        // The body cylinder ends at the new end face.
        let body = p
            .primitives
            .iter()
            .find(|q| q.name.ends_with("body"))
            .unwrap();
        let Shape::Cylinder { half_length_m, .. } = body.shape else {
            panic!()
        };
        let end = body.frame_from_primitive * nalgebra::Point3::new(0.0, 0.0, half_length_m);
        assert!((end - p.terminal_m).norm() < 1e-12);
    }

    #[test]
    fn the_grasp_error_moves_everything_rigidly() {
        let spec = WorldErrorSpec {
            grasp_mm: 2.0,
            grasp_deg: 1.0,
            ..WorldErrorSpec::default()
        };
        let (p, _) = true_objects(&spec, nominal(), 11);
        let (np, _) = nominal();
        let d0 = (p.terminal_m - p.tip_mark_m).norm();
        assert!((d0 - (np.terminal_m - np.tip_mark_m).norm()).abs() < 1e-12);
        let moved = (p.terminal_m - np.terminal_m).norm();
        // 2 mm per axis and 1 deg per axis at 245 mm from the tool: at most ~9 mm.
        assert!(moved > 1e-4 && moved < 1e-2, "terminal moved by {moved} m");
    }
}
