"""Path re-planning (Sec. 7.2): planner pieces against second computations, and a --quick smoke run."""
import json

import numpy as np
from pydrake.math import RollPitchYaw

from leafsystems.replanning.planner import PlannerConfig, fit_bspline, linear_guess
from leafsystems.registration.spr import register
from leafsystems.replanning.warm_start import (closest_approach, free_prefix, similarity_registration, umeyama,
                                               window_warp_guess)
from models.window_scene import WindowScene
from scenarios import path_replanning as pr


def test_similarity_part_of_a_registration_recovers_a_rigid_scene_motion():
    rng = np.random.default_rng(0)
    A = WindowScene()
    X = A.points()
    for _ in range(3):
        R = RollPitchYaw(*rng.uniform(-0.2, 0.2, 3)).ToRotationMatrix().matrix()
        t = rng.uniform(-0.05, 0.05, 3)
        sim = similarity_registration(register(X, X @ R.T + t), X)
        Z = rng.uniform(-0.5, 0.5, (20, 3)) + X.mean(0)  # also far from the point set
        np.testing.assert_allclose(sim.transform(Z), Z @ R.T + t, atol=2e-3)
        np.testing.assert_allclose(sim.jacobian(Z[:2]), np.stack([R, R]), atol=5e-3)


def test_umeyama_matches_closed_form():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(30, 3))
    R = RollPitchYaw(*rng.uniform(-1, 1, 3)).ToRotationMatrix().matrix()
    s, R_est, t = umeyama(X, 1.3 * X @ R.T + [1.0, 2.0, 3.0])
    assert abs(s - 1.3) < 1e-12 and np.allclose(R_est, R) and np.allclose(t, [1, 2, 3])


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
        for key in ("linear", "linear_near", "two_stage", "warped"):
            r = row[key]
            # success means the solver's flag and a densely checked, penetration-free path
            assert r["success"] == (r["solver_success"] and r["dense_min_distance_m"] >= 0.0)
        assert row["warped"]["target_error_similarity_m"] < 0.05
    assert (tmp_path / "scenes.png").stat().st_size > 20_000
    assert json.loads((tmp_path / "results.json").read_text())["summary"]["trials"] == 2


def test_dense_check_matches_brute_force_and_sees_between_samples():
    from leafsystems.replanning.planner import dense_min_distance, min_distance
    from diagrams.planning_world import make_planning_world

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


def test_fit_bspline_with_zero_end_velocity_reproduces_such_a_spline():
    cfg = PlannerConfig()
    rng = np.random.default_rng(3)
    C = rng.normal(size=(cfg.control_points, 6))
    C[1], C[-2] = C[0], C[-1]
    truth = pr._bspline(C, 1.5, cfg)
    s = np.linspace(0, 1, 25)
    fit = fit_bspline(s, np.array([truth.value(1.5 * u).ravel() for u in s]), cfg, 1.5, zero_end_velocity=True)
    np.testing.assert_allclose(pr._control_points(fit), C, atol=1e-9)
    np.testing.assert_allclose(fit.EvalDerivative(0.0, 1).ravel(), 0.0, atol=1e-12)


def test_window_warp_guess_identity_and_base_rotation():
    """Identity registration: A's own path near the window and A's timing.  The scene turned by φ about the
    robot's base axis (joint 1, world z): A's path near the window with joint 1 turned by φ."""
    from leafsystems.replanning.planner import PathPlanner
    from diagrams.planning_world import make_planning_world

    cfg = pr.PathReplanningConfig()
    a, _ = pr.solve_scene_a(cfg)
    world = make_planning_world(cfg.scene_a.bars())
    s_free = free_prefix(world, a.trajectory, cfg.blend_clearance)
    s_w = closest_approach(world, a.trajectory)
    assert 0 < s_free <= s_w < 1
    X = cfg.scene_a.points()
    v_max = PathPlanner(world, cfg.planner).velocity_limits
    q0, T = np.radians(cfg.q_start_deg), a.trajectory.end_time()
    for phi in (0.0, np.radians(25.0)):
        Rz = RollPitchYaw(0.0, 0.0, phi).ToRotationMatrix().matrix()
        sim = similarity_registration(register(X, X @ Rz.T), X)
        qf = a.trajectory.value(T).ravel() + [phi, 0, 0, 0, 0, 0]
        guess, ok = window_warp_guess(sim, world, a.trajectory, q0, qf, s_free, s_w, v_max, cfg.planner)
        assert ok
        Tg = guess.end_time()
        np.testing.assert_allclose(guess.value(0.0).ravel(), q0, atol=1e-12)
        np.testing.assert_allclose(guess.value(Tg).ravel(), qf, atol=1e-12)
        for t in (0.0, Tg):
            np.testing.assert_allclose(guess.EvalDerivative(t, 1).ravel(), 0.0, atol=1e-9)
        if phi == 0.0:
            assert abs(Tg - T) < 1e-3 * T
        for u in np.linspace(s_w, 1.0, 8):  # near the window: A's path, joint 1 turned by φ
            t_g = Tg - (1.0 - u) * T  # the part after the prefix keeps A's timing
            expect = a.trajectory.value(u * T).ravel() + [phi, 0, 0, 0, 0, 0]
            np.testing.assert_allclose(guess.value(t_g).ravel(), expect, atol=5e-3)


def test_near_margin_solve_is_a_solution_of_the_full_problem():
    """Constraints dropped where the guess is clear: the result satisfies every sample's constraint and has the
    full problem's cost (a KKT point of the relaxed problem that satisfies the rest is one of the full problem)."""
    import pytest
    from leafsystems.replanning.planner import PathPlanner, min_distance
    from diagrams.planning_world import make_planning_world

    cfg = pr.PathReplanningConfig()
    a, _ = pr.solve_scene_a(cfg)
    world = make_planning_world(cfg.scene_a.bars())
    planner = PathPlanner(world, cfg.planner)
    q0, T = np.radians(cfg.q_start_deg), a.trajectory.end_time()
    qf = a.trajectory.value(T).ravel()
    near = planner.plan(q0, qf, a.trajectory, near_margin=0.06)
    full = planner.plan(q0, qf, a.trajectory)
    assert near.success and full.success
    traj = near.trajectory
    for s in np.linspace(0, 1, cfg.planner.collision_samples):  # d_min at every sample (to SNOPT's tolerance)
        assert min_distance(world, traj.value(s * traj.end_time()).ravel()) >= cfg.planner.min_distance - 1e-4
    assert abs(traj.end_time() - full.trajectory.end_time()) < 1e-2 * T
    with pytest.raises(ValueError, match="near_margin"):
        planner.plan(q0, qf, a.trajectory, near_margin=-1.0)
