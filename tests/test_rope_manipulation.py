"""scenarios.rope_manipulation: the scripted-demonstration geometry (numpy) and a --quick smoke run."""
import json

import numpy as np
import pytest
from replay_check import check_replay

from scipy.spatial.transform import Rotation, Slerp

from diagrams.rope_cell import gripper_pose
from leafsystems.deformable.task_planner import anchor_blend
from models.rope_shapes import aligned_error, polyline_nodes, wind_path
from scenarios.rope_manipulation import main


def test_wind_path_is_the_inextensible_wrap():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-np.pi, np.pi)
        u = np.array([np.cos(a), np.sin(a)])
        q, ell, R, side = rng.uniform(-1, 1, 2), rng.uniform(0.1, 0.3), rng.uniform(0.01, 0.05), rng.choice([-1, 1])
        phis = np.linspace(0.0, np.pi / 2, 7)
        P, rot = wind_path(q, u, ell, R, side, phis)
        c = q + side * R * np.array([-u[1], u[0]])
        # second computation: the free strand is tangent to the pin, so |End − c|² = R² + (ell − R φ)²
        np.testing.assert_allclose(np.linalg.norm(P - c, axis=1), np.hypot(R, ell - R * phis), rtol=1e-12)
        np.testing.assert_allclose(P[0], q + ell * u, atol=1e-12)
        np.testing.assert_allclose(rot, side * phis)
        # the strand's direction at the end is u turned by side·φ, perpendicular to the radius at the tangent point
        tangent_point = P[-1] - (ell - R * phis[-1]) * np.array([np.cos(a + rot[-1]), np.sin(a + rot[-1])])
        assert np.linalg.norm(tangent_point - c) == pytest.approx(R, rel=1e-12)


def test_gripper_pose_points_down_with_the_jaws_across_the_link():
    for heading in np.linspace(-3, 3, 7):
        X = gripper_pose([0.1, 0.2, 0.3], heading)
        R = X[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 1], [np.cos(heading), np.sin(heading), 0.0], atol=1e-12)  # T.y = link x
        np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_aligned_error_ignores_a_planar_rigid_motion():
    rng = np.random.default_rng(1)
    X = np.column_stack([polyline_nodes([0.0, 0.0], np.cumsum(rng.normal(0, 0.3, 20)), 0.02), np.zeros(20)])
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = X @ R.T + [0.3, -0.2, 0.0]
    assert aligned_error(moved, X) < 1e-12
    noisy = moved + [0.0, 0.0, 0.01]  # a height offset is not aligned away
    assert aligned_error(noisy, X) == pytest.approx(0.01, rel=1e-9)


def test_anchor_blend_goes_from_the_warp_at_the_grasp_to_the_demonstration():
    rng = np.random.default_rng(2)
    K = 9
    times = np.r_[0.0, 0.7, 1.2, 1.2 + np.sort(rng.uniform(0.1, 2.0, K - 5)), 3.6, 4.2]
    Xd = np.array([gripper_pose(rng.uniform(-0.5, 0.5, 3), h) for h in rng.uniform(-3, 3, K)])
    # a planar warp: a rotation about z and a shift of every pose (what Eq. (6.5) in the table plane leaves)
    Xw = Xd.copy()
    a = rng.uniform(-0.3, 0.3, K)
    for k in range(K):
        Xw[k, :3, :3] = Rotation.from_rotvec([0.0, 0.0, a[k]]).as_matrix() @ Xd[k, :3, :3]
    Xw[:, :2, 3] += rng.uniform(-0.02, 0.02, (K, 2))
    B = anchor_blend(times, Xw, Xd)
    np.testing.assert_allclose(B[:3], Xw[:3], atol=1e-12)  # approach, grasp and lift where the rope is
    np.testing.assert_allclose(B[-3:], Xd[-3:], atol=1e-12)  # the end of the motion and the release: the demo
    w = (times - times[2]) / (times[-3] - times[2])
    for k in range(3, K - 3):
        np.testing.assert_allclose(B[k, :3, 3], (1 - w[k]) * Xw[k, :3, 3] + w[k] * Xd[k, :3, 3], atol=1e-12)
        # second computation of the orientation: scipy's slerp between the two rotations
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix([Xw[k, :3, :3], Xd[k, :3, :3]]))
        np.testing.assert_allclose(B[k, :3, :3], slerp([w[k]]).as_matrix()[0], atol=1e-9)
    tilted = Xd.copy()
    tilted[4, :3, :3] = Rotation.from_rotvec([0.2, 0.0, 0.0]).as_matrix() @ Xd[4, :3, :3]
    with pytest.raises(ValueError, match="about world z"):
        anchor_blend(times, Xw, tilted)
    with pytest.raises(ValueError, match="finite"):
        anchor_blend(np.r_[times[:-1], np.nan], Xw, Xd)
    with pytest.raises(ValueError, match="X_demo"):
        anchor_blend(times, Xw, Xd[:-1])


def test_quick_smoke(tmp_path):
    cfg = tmp_path / "smoke.yaml"
    # the scenario's own 20 x 2 cm rope (a 10 x 4 cm rope broke: the warped line asked for 2.4 cm more than its
    # 4 % slack of 1.4 cm), fast moves, the arms not retreating between steps: ~25 s
    cfg.write_text("tasks: [l_to_line]\nfailure_fraction: 0.0\nsettle_time: 0.2\nspeed: 0.4\npath_speed: 0.25\n"
                   "rest: false\n")
    main(["--quick", "--trials", "1", "--out", str(tmp_path), "--config", str(cfg)])
    res = json.loads((tmp_path / "results.json").read_text())
    t = res["summary"]["tasks"]["l_to_line"]
    assert set(t) >= {"success_rate", "failures_detected", "recoveries_reused"}
    assert t["trials"] == 1 and not t["demo_broken"]
    # the demonstration's straightening, warped onto a randomised L, straightens it: within 3 cm, unbroken
    assert t["success_rate"] == 1.0 and t["breaks"] == 0 and t["failures_detected"] == 0
    trial = res["trials"]["l_to_line"][0]
    assert trial["steps"][0]["step"] == "straighten" and trial["steps"][0]["warp_ok"]
    assert trial["error_m"] < 0.03 and not trial["broken"]
    assert (tmp_path / "l_to_line.png").exists()
    check_replay(tmp_path / "replay.html", ["rope", "fanuc"])
