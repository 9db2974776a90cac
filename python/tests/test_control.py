"""The control bindings: URDF chains against `vservo robot --json` (identical numbers), the
interaction matrices against their printed formulas, one IBVS step against its equation, the
uncalibrated estimator's depth-independent matrix."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import vservo

ROOT = Path(__file__).resolve().parents[2]
KR210 = ROOT / "control/urdf/kr210l150.urdf"
Q = [0.1, -0.5, 0.8, 0.2, 0.6, -0.3]


def test_chain_forward_kinematics_and_jacobian_equal_vservo_robot(cli):
    p = cli("robot", "--urdf", KR210, "--base", "base_link", "--tip", "tool0",
            "--joints", ",".join(map(str, Q)), "--json")
    want = json.loads(p.stdout)
    chain = vservo.Chain.from_urdf(KR210, "base_link", "tool0")
    assert chain.dof == 6 and chain.joint_names == want["joints"]
    t = chain.forward(Q)
    assert t[:3, 3].tolist() == want["base_from_tip"]["xyz_m"]
    assert t[:3, :3].tolist() == want["base_from_tip"]["rotation"]
    assert t[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert chain.jacobian(Q).tolist() == want["jacobian"]
    assert np.all(chain.lower_limits() < chain.upper_limits())
    with pytest.raises(ValueError, match="q: 2 values, expected 6"):
        chain.forward([0.0, 0.0])
    with pytest.raises(vservo.Error, match="no_such_link"):
        vservo.Chain.from_urdf(KR210, "base_link", "no_such_link")


def test_point_and_line_interaction_matrices():
    x, y, z = 0.1, -0.2, 1.5
    want = np.array([
        [-1 / z, 0.0, x / z, x * y, -(1 + x * x), y],
        [0.0, -1 / z, y / z, 1 + y * y, -x * y, -x],
    ])
    assert np.array_equal(vservo.point_interaction(x, y, z), want)
    cam = vservo.Camera(800.0, 800.0, 320.0, 240.0, 640, 480)
    lpx = vservo.point_interaction_px(cam, 320.0 + 800 * x, 240.0 + 800 * y, z)
    assert np.allclose(lpx, 800 * want, rtol=0, atol=1e-9)
    line = vservo.line_interaction_px(cam, (300.0, 200.0), 1.0, (400.0, 260.0), 1.2, np.arctan2(-100, 60))
    assert line.shape == (2, 6) and np.all(np.isfinite(line))
    with pytest.raises(vservo.Error, match="apart"):
        vservo.line_interaction_px(cam, (300.0, 200.0), 1.0, (300.0, 200.0), 1.0, 0.3)
    with pytest.raises(ValueError, match="depth_m"):
        vservo.point_interaction(x, y, 0.0)


def test_ibvs_step_is_the_equation_with_joint_limit_avoidance():
    chain = vservo.Chain.from_urdf(KR210, "base_link", "tool0")
    rng = np.random.default_rng(3)
    j = rng.normal(size=(8, 6))
    e = rng.normal(size=8) * 1e-3
    opts = {"gain_lambda": 0.5, "joint_limit_gain_k": 0.0, "max_joint_speed_fraction": 1.0}
    c = vservo.ibvs_step(j, e, Q, chain, opts)
    want = -0.5 * np.linalg.pinv(j) @ e
    assert c["jacobian_rank"] == 6
    assert c["saturation_scale"] == 1.0
    assert np.allclose(c["qdot_rad_s"], want, rtol=1e-9, atol=1e-15)
    # The null-space term only moves in the null space of J.
    j4 = j[:4]
    c0 = vservo.ibvs_step(j4, e[:4], Q, chain, {"joint_limit_gain_k": 0.0})
    c1 = vservo.ibvs_step(j4, e[:4], Q, chain, {"joint_limit_gain_k": 0.5})
    d = c1["qdot_rad_s"] / c1["saturation_scale"] - c0["qdot_rad_s"] / c0["saturation_scale"]
    assert np.linalg.norm(d) > 0 and np.allclose(j4 @ d, 0, atol=1e-12)
    with pytest.raises(ValueError, match="unknown field `gain`"):
        vservo.ibvs_step(j, e, Q, chain, {"gain": 1.0})
    with pytest.raises(ValueError, match="error: 3 values, expected 8"):
        vservo.ibvs_step(j, e[:3], Q, chain)


def test_depth_independent_interaction_and_the_estimator():
    k = np.array([[1000.0, 0, 640], [0, 1000.0, 512], [0, 0, 1]])
    ext = np.hstack([np.eye(3), [[0.0], [0.0], [2.0]]])
    m = k @ ext
    pose = np.eye(4)
    a = vservo.depth_independent_interaction("point", [0, 0, 0], m, pose, [640.0, 512.0])
    # c_z ydot = A rdot: 1 m/s along x moves the image at f / z = 500 px/s.
    ydot = a @ np.array([1.0, 0, 0, 0, 0, 0]) / 2.0
    assert ydot[0] == pytest.approx(500.0, abs=1e-12) and abs(ydot[1]) < 1e-12
    vp = vservo.depth_independent_interaction("direction", [0, 0, 1], m, pose, [640.0, 512.0])
    assert vp.shape == (2, 6) and np.all(vp[:, :3] == 0)
    est = vservo.FeatureEstimator("point", [0.0, 0.0, 0.0], m, fixed=11, window=3)
    assert np.allclose(est.m_hat(), m)
    assert est.depth_hat(pose) == pytest.approx(2.0)
    est.record(pose, [640.0, 512.0])
    assert est.samples() == 1
    before = est.theta().copy()
    est.update(pose, [650.0, 512.0], [10.0, 0.0], [0.01, 0, 0, 0, 0, 0], {"k1": 1e-4, "k2": 1.0, "k3": 1e-3}, 0.01)
    assert est.theta().shape == before.shape
    assert est.control_term(pose, [650.0, 512.0], [10.0, 0.0], 1e-4).shape == (6,)
    with pytest.raises(ValueError, match="kind"):
        vservo.FeatureEstimator("line", [0, 0, 0], m)
    with pytest.raises(ValueError, match="rotation"):
        est.depth_hat(np.diag([1.0, 1.0, -1.0, 1.0]))
