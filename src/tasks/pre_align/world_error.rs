//! Errors of the world against the nominal models the controller is given: how a real cell
//! differs from its drawings. Each is drawn once per trial from the trial seed and applied to
//! the **world only** (the renderer's scene and the simulated robots); the controller keeps the
//! nominal values. A bound of 0 turns that error off; the default turns every one off.
//!
//! * **Joint zero offsets**: the true joint angle is the encoder reading plus an offset
//!   `U(-joint_zero_deg, joint_zero_deg)` per joint (the world's chain turns each joint's frame
//!   by it; the controller reads the encoder and uses the nominal chain).
//! * **Link lengths**: every joint-to-joint offset of the chain longer than 1 mm, and the flange
//!   to tool offset, is lengthened along its own direction by `U(-link_length_mm, link_length_mm)`.
//! * **Grasp**: the held object sits in the gripper off its nominal pose by
//!   `U(-grasp_mm, grasp_mm)` per tool axis and turned by `U(-grasp_deg, grasp_deg)` about each
//!   tool axis (x, then y, then z, about the tool origin) — full task only.
//! * **Object geometry**: the body radius and length of each held object off by
//!   `U(-geometry_mm, geometry_mm)` each, the other cylinders' and discs' radii by their own
//!   draws; what is fixed to the end face moves with it — full task only.

use anyhow::{bail, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use vservo_control::SerialChain;

/// Bounds of the world's errors (see the module doc); all 0: the world is the nominal model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct WorldErrorSpec {
    /// Object-in-gripper position error bound per tool axis, mm.
    pub grasp_mm: f64,
    /// Object-in-gripper rotation error bound about each tool axis, deg.
    pub grasp_deg: f64,
    /// Object length and radius error bound, mm.
    pub geometry_mm: f64,
    /// Joint zero-offset bound per joint, deg.
    pub joint_zero_deg: f64,
    /// Link-length error bound per link, mm.
    pub link_length_mm: f64,
}

impl WorldErrorSpec {
    /// The bounds of issue 18: grasp ±2 mm / ±1 deg per axis, geometry ±0.5 mm, joint zeros
    /// ±0.05 deg, link lengths ±0.3 mm.
    pub fn real_cell() -> Self {
        Self {
            grasp_mm: 2.0,
            grasp_deg: 1.0,
            geometry_mm: 0.5,
            joint_zero_deg: 0.05,
            link_length_mm: 0.3,
        }
    }

    /// True when every bound is 0.
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// Checks that every bound is finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("grasp_mm", self.grasp_mm),
            ("grasp_deg", self.grasp_deg),
            ("geometry_mm", self.geometry_mm),
            ("joint_zero_deg", self.joint_zero_deg),
            ("link_length_mm", self.link_length_mm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("`world_error.{name}` = {v} must be finite and >= 0");
            }
        }
        if self.geometry_mm >= 2.0 {
            bail!(
                "`world_error.geometry_mm` = {} must be < 2 (the smallest radius is 2.5 mm)",
                self.geometry_mm
            );
        }
        Ok(())
    }

    /// The world's chain: `nominal` with the drawn joint zero offsets and link-length errors.
    /// Draws a fixed number of values per joint whatever the bounds, so that turning one error
    /// off does not change the draws of the others.
    pub fn perturb_chain(&self, nominal: &SerialChain, rng: &mut impl Rng) -> SerialChain {
        let mut chain = nominal.clone();
        let lengthen = |t: &mut Translation3<f64>, d_m: f64| {
            let len = t.vector.norm();
            if len > 1e-3 {
                t.vector *= (len + d_m) / len;
            }
        };
        for joint in &mut chain.joints {
            let zero = symmetric(rng, self.joint_zero_deg).to_radians();
            let d_len = symmetric(rng, self.link_length_mm) / 1000.0;
            lengthen(&mut joint.parent_from_joint.translation, d_len);
            // The true angle is the reading plus `zero`: the joint frame turned about its axis.
            joint.parent_from_joint *= UnitQuaternion::from_axis_angle(&joint.axis, zero);
        }
        let d_tool = symmetric(rng, self.link_length_mm) / 1000.0;
        lengthen(&mut chain.last_from_tool.translation, d_tool);
        chain
    }

    /// The drawn grasp error: `tool_from_true_object = error * tool_from_nominal_object`.
    /// Always draws six values.
    pub fn grasp_error(&self, rng: &mut impl Rng) -> Isometry3<f64> {
        let t = Vector3::from_fn(|_, _| symmetric(rng, self.grasp_mm) / 1000.0);
        let a = Vector3::from_fn(|_, _| symmetric(rng, self.grasp_deg).to_radians());
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a.z)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a.y)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a.x);
        Isometry3::from_parts(t.into(), r)
    }
}

/// `U(-bound, bound)`, or 0 for a zero bound; always draws one value.
pub fn symmetric(rng: &mut impl Rng, bound: f64) -> f64 {
    let u: f64 = rng.gen_range(-1.0..=1.0);
    u * bound
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn off_keeps_the_chain_and_the_grasp() {
        let nominal = vservo_control::sda5f::right_arm(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let spec = WorldErrorSpec::default();
        let chain = spec.perturb_chain(&nominal, &mut rng);
        let q = DVector::from_vec(vec![0.1, -0.5, 0.3, -1.0, 0.2, 0.7, -0.4]);
        let d = chain.forward(&q).unwrap().inverse() * nominal.forward(&q).unwrap();
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12);
        assert_eq!(spec.grasp_error(&mut rng), Isometry3::identity());
    }

    #[test]
    fn errors_stay_within_their_bounds_and_move_the_tool() {
        let nominal = vservo_control::sda5f::right_arm(0.0);
        let spec = WorldErrorSpec::real_cell();
        let q = DVector::from_vec(vec![0.1, -0.5, 0.3, -1.0, 0.2, 0.7, -0.4]);
        let mut moved = 0.0_f64;
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let chain = spec.perturb_chain(&nominal, &mut rng);
            for (j, n) in chain.joints.iter().zip(&nominal.joints) {
                let dl = j.parent_from_joint.translation.vector.norm()
                    - n.parent_from_joint.translation.vector.norm();
                assert!(dl.abs() <= 0.3e-3 + 1e-12, "link length off by {dl}");
                let da =
                    (n.parent_from_joint.rotation.inverse() * j.parent_from_joint.rotation).angle();
                assert!(da <= 0.05_f64.to_radians() + 1e-12, "zero offset {da}");
            }
            let d = chain.forward(&q).unwrap().inverse() * nominal.forward(&q).unwrap();
            moved = moved.max(d.translation.vector.norm());
            let g = spec.grasp_error(&mut rng);
            assert!(g.translation.vector.amax() <= 2e-3 + 1e-12);
            assert!(g.rotation.angle() <= 3f64.sqrt() * 1f64.to_radians() + 1e-9);
        }
        // Seven joints of 0.05 deg at arm's length and 0.3 mm per link: about a millimetre.
        assert!(moved > 2e-4 && moved < 5e-3, "tool moved by {moved} m");
    }

    #[test]
    fn bad_bounds_are_refused_with_their_name() {
        let spec = WorldErrorSpec {
            grasp_deg: f64::NAN,
            ..WorldErrorSpec::default()
        };
        let e = spec.validate().unwrap_err().to_string();
        assert!(e.contains("world_error.grasp_deg"), "{e}");
    }
}
