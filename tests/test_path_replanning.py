"""Path re-planning (Sec. 7.2): planner pieces against second computations, and a --quick smoke run."""
import json

import numpy as np
from pydrake.math import RollPitchYaw

from leafsystems.replanning import PlannerConfig, fit_bspline, linear_guess
from leafsystems.spr import register
from scenarios import path_replanning as pr


def test_similarity_part_of_a_registration_recovers_a_rigid_scene_motion():
    rng = np.random.default_rng(0)
    A = pr.WindowScene()
    X = A.points()
    for _ in range(3):
        R = RollPitchYaw(*rng.uniform(-0.2, 0.2, 3)).ToRotationMatrix().matrix()
        t = rng.uniform(-0.05, 0.05, 3)
        sim = pr.similarity_registration(register(X, X @ R.T + t), X)
        Z = rng.uniform(-0.5, 0.5, (20, 3)) + X.mean(0)  # also far from the point set
        np.testing.assert_allclose(sim.transform(Z), Z @ R.T + t, atol=2e-3)
        np.testing.assert_allclose(sim.jacobian(Z[:2]), np.stack([R, R]), atol=5e-3)


def test_umeyama_matches_closed_form_and_blend_hits_endpoints():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(30, 3))
    R = RollPitchYaw(*rng.uniform(-1, 1, 3)).ToRotationMatrix().matrix()
    s, R_est, t = pr.umeyama(X, 1.3 * X @ R.T + [1.0, 2.0, 3.0])
    assert abs(s - 1.3) < 1e-12 and np.allclose(R_est, R) and np.allclose(t, [1, 2, 3])
    u = np.linspace(0, 1, 7)
    Q = rng.normal(size=(7, 6))
    B = pr.blend_endpoints(u, Q, np.zeros(6), np.ones(6))
    np.testing.assert_allclose(B[[0, -1]], [np.zeros(6), np.ones(6)], atol=1e-15)


def test_bspline_fit_reproduces_a_spline_of_its_own_basis():
    cfg = PlannerConfig()
    rng = np.random.default_rng(2)
    truth = linear_guess(np.zeros(6), np.ones(6), cfg, duration=1.0)
    s = np.linspace(0, 1, 30)
    Q = np.array([truth.value(u).ravel() for u in s])
    fit = fit_bspline(s, Q, cfg, duration=2.0)
    for u in s:
        np.testing.assert_allclose(fit.value(2.0 * u).ravel(), truth.value(u).ravel(), atol=1e-9)


def test_path_replanning_quick(tmp_path):
    res = pr.main(["--quick", "--trials", "2", "--out", str(tmp_path), "--no-replay"])
    s = res["summary"]
    assert s["trials"] == 2
    assert set(["linear_init_success_rate", "warped_init_success_rate", "median_speedup", "median_speedup_solve_only",
                "median_warp_time_s", "trials"]) <= set(s)
    # Scene B is as hard as the dissertation's: the linear initialisation fails, the warped A-path solves.
    assert s["B.linear_success"] is False and s["B.warped_success"] is True
    assert s["C.warped_success"] is True
    for row in res["test_scenes"]:
        for key in ("linear", "two_stage", "warped"):
            r = row[key]
            # success means the solver's flag and a densely checked, penetration-free path
            assert r["success"] == (r["solver_success"] and r["dense_min_distance_m"] >= 0.0)
        assert row["warped"]["target_error_similarity_m"] < 0.05
    assert (tmp_path / "scenes.png").stat().st_size > 20_000
    assert json.loads((tmp_path / "results.json").read_text())["summary"]["trials"] == 2


def test_dense_check_matches_brute_force_and_sees_between_samples():
    from leafsystems.replanning import dense_min_distance, make_planning_world, min_distance

    cfg = pr.PathReplanningConfig()
    world = make_planning_world(cfg.scene_a.bars())
    q0 = np.radians(cfg.q_start_deg)
    qf, ok = pr._goal(world, cfg.scene_a, cfg)
    assert ok and min_distance(world, q0) > 0 and min_distance(world, qf) >= cfg.goal_min_distance - 1e-6
    line = linear_guess(q0, qf, cfg.planner)
    brute = min(min_distance(world, line.value(t).ravel()) for t in np.linspace(0, 1, 4001))
    dense = dense_min_distance(world, line, 0.005)
    assert brute < 0  # the straight line passes through a bar although both ends are clear
    assert abs(dense - brute) < 2e-3
