//! Task Jacobian of points carried by an arm and seen by a fixed camera (eye-to-hand), Eq. 18-23
//! of dual-arm-multicamera-ibvs.
//!
//! # Conventions
//!
//! * Eq. 18 with a fixed camera: `ṡ = L (v^F - v_obj^F)` with `v^F = 0`, so `ṡ = -L v_obj^F`,
//!   where `L` is the camera-velocity interaction matrix of Eq. 19 ([`crate::point_interaction_px`])
//!   and `v_obj^F` the twist of the tool (the body carrying the points) expressed in the camera
//!   frame F **and referenced at F's origin**.
//! * `W_B^F` of Eq. 20 ([`vservo_calib::twist_transform`] of `cam_from_base`) maps a base-frame
//!   twist referenced at the **base origin** to a camera-frame twist at the camera origin. The
//!   paper's "velocity screw of the end-effector" `v^B = J q̇` (Eq. 21) must therefore be the
//!   twist referenced at the base origin: we take the geometric Jacobian `J` of
//!   [`crate::SerialChain::jacobian`] (tool twist at the tool point) and move its reference point,
//!   `J' = [J_v - [ω]× p_tool; J_ω]` column by column (`v_o = v_tool - ω × p_tool`, as
//!   [`vservo_calib::twist_at_origin`]).
//! * Then `J_s = -L W_B^F J'` (Eq. 22-23), stacked over the points, `2j × n`.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Vector3, Vector6};
use vservo_calib::{twist_at_origin, twist_transform, Camera, ImagePoint};

use crate::error::{check_finite, ControlError, Result};
use crate::feature_point::{point_interaction_px, stacked_error_px, PointFeature};

/// `J_s` (2j × n) with `ṡ = J_s q̇` for `j` points rigidly attached to an arm's tool and seen in
/// pixels by a fixed camera: Eq. 22-23 of dual-arm-multicamera-ibvs, `J_s = -L W_B^F J'` (see the
/// module doc for the twist conventions).
///
/// * `camera`: the fixed camera; `cam_from_base`: its pose (F from B).
/// * `tool_jacobian_base`: the arm's geometric Jacobian (6 × n, base frame, tool twist at the
///   tool point, [`crate::SerialChain::jacobian`]); `base_from_tool`: the current tool pose.
/// * `points`: for each point its current pixel and its depth in the camera frame (m).
///
/// Rows `2i, 2i+1` are the u, v rows of point `i`. Fails on no points, a zero-column or
/// non-finite Jacobian, a non-finite pose, or a point whose interaction matrix fails (non-finite
/// pixel, depth not positive).
pub fn eye_to_hand_point_jacobian(
    camera: &Camera,
    cam_from_base: &Isometry3<f64>,
    tool_jacobian_base: &Matrix6xX<f64>,
    base_from_tool: &Isometry3<f64>,
    points: &[(ImagePoint, f64)],
) -> Result<DMatrix<f64>> {
    let n = tool_jacobian_base.ncols();
    if n == 0 {
        return Err(ControlError::InvalidInput {
            what: "tool Jacobian".into(),
            problem: "has no columns".into(),
        });
    }
    if points.is_empty() {
        return Err(ControlError::InvalidInput {
            what: "points".into(),
            problem: "no point given".into(),
        });
    }
    check_finite("tool Jacobian", tool_jacobian_base.iter())?;
    check_finite(
        "camera pose cam_from_base",
        cam_from_base
            .translation
            .vector
            .iter()
            .chain(cam_from_base.rotation.coords.iter()),
    )?;
    check_finite(
        "tool pose base_from_tool",
        base_from_tool
            .translation
            .vector
            .iter()
            .chain(base_from_tool.rotation.coords.iter()),
    )?;
    let p_tool: Vector3<f64> = base_from_tool.translation.vector;
    // J': the tool twist referenced at the base origin, then W_B^F (Eq. 20).
    let mut jac_at_origin = Matrix6xX::zeros(n);
    for i in 0..n {
        let col = Vector6::from_iterator(tool_jacobian_base.column(i).iter().copied());
        jac_at_origin.set_column(i, &twist_at_origin(&col, &p_tool));
    }
    let cam_twist_jac = twist_transform(cam_from_base) * jac_at_origin;
    let mut js = DMatrix::zeros(2 * points.len(), n);
    for (i, &(p, depth_m)) in points.iter().enumerate() {
        let l = point_interaction_px(camera, p, depth_m).map_err(|e| match e {
            ControlError::InvalidInput { what, problem } => ControlError::InvalidInput {
                what: format!("point {i}: {what}"),
                problem,
            },
            ControlError::NonFinite { what } => ControlError::NonFinite {
                what: format!("point {i}: {what}"),
            },
            other => other,
        })?;
        let rows = -(l * &cam_twist_jac);
        js.view_mut((2 * i, 0), (2, n)).copy_from(&rows);
    }
    check_finite("eye-to-hand point Jacobian", js.iter())?;
    Ok(js)
}

/// The task of point features carried by an arm and seen by a fixed camera
/// ([`eye_to_hand_point_task`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PointTask {
    /// `e = s − s*` (2j, pixels), [`stacked_error_px`].
    pub error_px: DVector<f64>,
    /// `J_s` (2j × n, pixels per rad) with `ė = J_s q̇`, [`eye_to_hand_point_jacobian`].
    pub jacobian: DMatrix<f64>,
}

/// The error `e = s − s*` and the task Jacobian `J_s` of point features on an arm's tool seen
/// by a fixed camera: Eq. 22-23 of dual-arm-multicamera-ibvs, the inputs of
/// [`crate::ibvs_step`] (Eq. 26 / 28). Rows `2i, 2i+1` belong to `features[i]`, which gives the
/// current pixel `s`, the desired pixel `s_star` and the depth used in its interaction matrix
/// (Eq. 19). Arguments and failures otherwise as [`eye_to_hand_point_jacobian`].
pub fn eye_to_hand_point_task(
    camera: &Camera,
    cam_from_base: &Isometry3<f64>,
    tool_jacobian_base: &Matrix6xX<f64>,
    base_from_tool: &Isometry3<f64>,
    features: &[PointFeature],
) -> Result<PointTask> {
    let points: Vec<(ImagePoint, f64)> = features.iter().map(|f| (f.s, f.depth_m)).collect();
    let jacobian = eye_to_hand_point_jacobian(
        camera,
        cam_from_base,
        tool_jacobian_base,
        base_from_tool,
        &points,
    )?;
    Ok(PointTask {
        error_px: stacked_error_px(features),
        jacobian,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kinematics::SerialChain;
    use crate::sda5f::{left_arm, right_arm};
    use crate::view::look_at;
    use nalgebra::{DVector, Point3};
    use proptest::prelude::*;

    /// Marker points on the tool: a ±30 mm square in the tool xy plane.
    pub(crate) fn marker_offsets() -> [Point3<f64>; 4] {
        [
            Point3::new(0.03, 0.03, 0.0),
            Point3::new(-0.03, 0.03, 0.0),
            Point3::new(-0.03, -0.03, 0.0),
            Point3::new(0.03, -0.03, 0.0),
        ]
    }

    /// Pixels and depths of the markers at `q`, `None` when one is behind the camera.
    pub(crate) fn observe(
        chain: &SerialChain,
        camera: &Camera,
        cam_from_base: &Isometry3<f64>,
        q: &DVector<f64>,
    ) -> Option<Vec<(ImagePoint, f64)>> {
        let base_from_tool = chain.forward(q).ok()?;
        marker_offsets()
            .iter()
            .map(|m| {
                camera
                    .project(&(cam_from_base * base_from_tool * m))
                    .map(|p| (p.pixel, p.depth_m))
            })
            .collect()
    }

    fn pixels(obs: &[(ImagePoint, f64)]) -> DVector<f64> {
        DVector::from_iterator(
            2 * obs.len(),
            obs.iter().flat_map(|(p, _)| [p.u_px, p.v_px]),
        )
    }

    /// A camera 1 m in front of (+x) the tool at q, slightly above it, looking at the tool.
    fn camera_for(chain: &SerialChain, q: &DVector<f64>) -> (Camera, Isometry3<f64>) {
        let tool = chain.forward(q).unwrap().translation.vector;
        let eye = Point3::from(tool + Vector3::new(1.0, 0.1, 0.2));
        (
            Camera::from_hfov(60.0, 640, 480).unwrap(),
            look_at(eye, Point3::from(tool), Vector3::z()).unwrap(),
        )
    }

    #[test]
    fn rejects_bad_inputs() {
        let chain = right_arm(0.0);
        let q = DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
        let (cam, cam_from_base) = camera_for(&chain, &q);
        let j = chain.jacobian(&q).unwrap();
        let t = chain.forward(&q).unwrap();
        assert!(eye_to_hand_point_jacobian(&cam, &cam_from_base, &j, &t, &[]).is_err());
        let bad = [(ImagePoint::new(10.0, 10.0), -1.0)];
        assert!(eye_to_hand_point_jacobian(&cam, &cam_from_base, &j, &t, &bad).is_err());
        let mut jn = j.clone();
        jn[(2, 3)] = f64::NAN;
        let ok = [(ImagePoint::new(10.0, 10.0), 1.0)];
        assert!(matches!(
            eye_to_hand_point_jacobian(&cam, &cam_from_base, &jn, &t, &ok),
            Err(ControlError::NonFinite { .. })
        ));
    }

    #[test]
    fn rank_is_at_most_6_for_one_rigid_body() {
        let chain = right_arm(0.0);
        let q = DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
        let (cam, cam_from_base) = camera_for(&chain, &q);
        let obs = observe(&chain, &cam, &cam_from_base, &q).unwrap();
        let js = eye_to_hand_point_jacobian(
            &cam,
            &cam_from_base,
            &chain.jacobian(&q).unwrap(),
            &chain.forward(&q).unwrap(),
            &obs,
        )
        .unwrap();
        assert_eq!(js.shape(), (8, 7));
        let sv = js.singular_values();
        let max = sv.max();
        let mut sorted: Vec<f64> = sv.iter().copied().collect();
        sorted.sort_by(|a, b| b.total_cmp(a));
        assert!(
            sorted[5] > 1e-4 * max,
            "rank 6 expected, singular values {sorted:?}"
        );
        assert!(
            sorted[6] < 1e-9 * max,
            "rank <= 6 expected, singular values {sorted:?}"
        );
    }

    /// The task of the markers at `q` with the desired pixels those at `q_star`: its Jacobian is
    /// that of [`eye_to_hand_point_jacobian`] bit for bit, and its error changes with `q` as
    /// `ė = J_s q̇` (central finite differences of FK and projection).
    #[test]
    fn point_task_error_and_jacobian_match_finite_differences() {
        let chain = right_arm(0.0);
        let q_star = DVector::from_vec(vec![1.0, 0.3, 0.2, -0.7, 0.0, 0.8, 0.7]);
        let q = DVector::from_vec(vec![1.05, 0.27, 0.22, -0.66, 0.03, 0.78, 0.74]);
        let (cam, cam_from_base) = camera_for(&chain, &q_star);
        let desired = observe(&chain, &cam, &cam_from_base, &q_star).unwrap();
        let task_at = |q: &DVector<f64>| {
            let obs = observe(&chain, &cam, &cam_from_base, q).unwrap();
            let feats: Vec<PointFeature> = obs
                .iter()
                .zip(&desired)
                .map(|(&(s, depth_m), &(s_star, _))| PointFeature { s, s_star, depth_m })
                .collect();
            let task = eye_to_hand_point_task(
                &cam,
                &cam_from_base,
                &chain.jacobian(q).unwrap(),
                &chain.forward(q).unwrap(),
                &feats,
            )
            .unwrap();
            (task, obs)
        };
        let (task, obs) = task_at(&q);
        let js = eye_to_hand_point_jacobian(
            &cam,
            &cam_from_base,
            &chain.jacobian(&q).unwrap(),
            &chain.forward(&q).unwrap(),
            &obs,
        )
        .unwrap();
        assert_eq!(task.jacobian, js);
        assert_eq!(task.error_px, pixels(&obs) - pixels(&desired));
        assert!(task.error_px.amax() > 1.0, "the start must be off the goal");
        let h = 1e-6;
        let mut fd = DMatrix::zeros(8, 7);
        for i in 0..7 {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[i] += h;
            qm[i] -= h;
            fd.set_column(
                i,
                &((task_at(&qp).0.error_px - task_at(&qm).0.error_px) / (2.0 * h)),
            );
        }
        let rel = (&task.jacobian - &fd).norm() / fd.norm();
        assert!(rel < 1e-4, "relative error {rel:e}");
        assert!(eye_to_hand_point_task(
            &cam,
            &cam_from_base,
            &chain.jacobian(&q).unwrap(),
            &chain.forward(&q).unwrap(),
            &[]
        )
        .is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// THE key test: J_s against central finite differences of the whole chain
        /// q -> FK -> marker points in the camera -> Camera::project (pixels).
        #[test]
        fn point_jacobian_matches_finite_differences_of_the_full_chain(
            u in prop::collection::vec(0.1f64..0.9, 7), right in any::<bool>(), torso in -0.5f64..0.5)
        {
            let chain = if right { right_arm(torso) } else { left_arm(torso) };
            let q = DVector::from_iterator(7, chain.joints.iter().zip(&u).map(|(j, &t)| j.lower_rad + t * (j.upper_rad - j.lower_rad)));
            let (cam, cam_from_base) = camera_for(&chain, &q);
            let obs = observe(&chain, &cam, &cam_from_base, &q).unwrap();
            let js = eye_to_hand_point_jacobian(&cam, &cam_from_base, &chain.jacobian(&q).unwrap(), &chain.forward(&q).unwrap(), &obs).unwrap();
            let h = 1e-6;
            let mut fd = DMatrix::zeros(8, 7);
            for i in 0..7 {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[i] += h;
                qm[i] -= h;
                let sp = pixels(&observe(&chain, &cam, &cam_from_base, &qp).unwrap());
                let sm = pixels(&observe(&chain, &cam, &cam_from_base, &qm).unwrap());
                fd.set_column(i, &((sp - sm) / (2.0 * h)));
            }
            let rel = (&js - &fd).norm() / fd.norm();
            prop_assert!(rel < 1e-4, "relative error {rel:e}\nJ_s {js}\nfd {fd}");
        }
    }
}
