"""TaskPlanner (Sec. 6.3, Eqs. 6.2-6.5, Fig. 6.6): step recognition, warping, failure recovery, persistence."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from leafsystems.registration.analogy import AnalogyMemory
from leafsystems.deformable.task_planner import DualArmTrajectory, TaskPlanner


def _rope(corners, n=40):
    """n equally spaced nodes along the polyline through ``corners`` (m)."""
    c = np.asarray(corners, dtype=float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, c[:, i]) for i in range(3)])


# Initial rope states of the recorded steps (Fig. 6.5-like shapes on a table, metres).  An L-shape is left out: its
# long straight legs make it and the line look alike to η (measured η(line → perturbed L) 0.88-0.96, η(L → perturbed
# line) 0.93-0.97, 5 mm noise), so one pool should not hold both.
STEPS = {
    "line": _rope([[0, 0, 0], [1, 0, 0]]),
    "z": _rope([[0, 0, 0], [0.4, 0, 0], [0.1, 0.3, 0], [0.5, 0.3, 0]]),
    "u": _rope([[0, 0.3, 0], [0, 0, 0], [0.4, 0, 0], [0.4, 0.3, 0]]),
}
_th = np.linspace(0.0, 4 * np.pi, 40)
COIL = np.column_stack([0.15 * np.cos(_th), 0.15 * np.sin(_th), 0.03 * _th])  # a rope wound twice: no recorded step


def _trajectory(X, rng, K=8):
    """Two grasp-and-lift motions near nodes N/4 and 3N/4, with random tilted orientations."""
    t = np.linspace(0.0, 2.0, K)
    out = []
    for node, lift in ((len(X) // 4, [0, 0.1, 0.05]), (3 * len(X) // 4, [0, -0.05, 0.08])):
        P = np.tile(np.eye(4), (K, 1, 1))
        P[:, :3, 3] = X[node] + [0, 0, 0.02] + np.outer(np.linspace(0, 1, K), lift)
        P[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(K, 3)) * 0.3).as_matrix()
        out.append(P)
    return DualArmTrajectory(t, *out)


def _planner(rng, recovery=None):
    tp = TaskPlanner(recovery=recovery)
    for name, X in STEPS.items():
        tp.add_step(name, X, _trajectory(X, rng))
    return tp


def _perturbed(X, rng, noise=0.005, angle=0.1, shift=0.05):
    """A small rigid motion (rotation ~angle rad, translation ~shift m) plus node noise (m)."""
    R = Rotation.from_rotvec(rng.normal(size=3) * angle).as_matrix()
    return X @ R.T + rng.normal(size=3) * shift + rng.normal(size=X.shape) * noise, R


def test_picks_the_recorded_step_on_perturbed_copies():
    rng = np.random.default_rng(0)
    tp = _planner(rng)
    memory = AnalogyMemory(tp.memory.params, shortlist=len(STEPS))  # second computation of η: the memory's remind
    for X in STEPS.values():
        memory.add(X, tp.memory.entries[0].action)
    for trial in range(5):
        for s, X in enumerate(STEPS.values()):
            X_t, _ = _perturbed(X, rng)
            plan = tp.plan(X_t)
            assert plan.step == s and plan.name == list(STEPS)[s] and not plan.failure and not plan.recovery
            assert plan.eta >= 0.8 and plan.eta == plan.etas.max() and plan.etas.shape == (len(STEPS),)
            rem = memory.remind(X_t)
            assert rem.index == s and rem.eta == pytest.approx(plan.eta, abs=1e-9)
            assert plan.left.ok and plan.right.ok
            np.testing.assert_array_equal(plan.left.times, tp.trajectory(s).times)
    assert tp.failures_detected == 0 and tp.recoveries_reused == 0


def test_translated_step_warps_its_trajectory_by_the_same_translation():
    # SPR's normalisation absorbs a translation exactly, so T(p) = p + t (6.4) and J_T = I, R' = R (6.5) in closed
    # form.  (A rotation is absorbed only approximately by the non-rigid field off the rope; see the report.)
    rng = np.random.default_rng(1)
    tp = _planner(rng)
    for s, name in enumerate(["z", "u"], start=1):
        t = rng.normal(size=3) * 0.1
        plan = tp.plan(STEPS[name] + t)
        assert plan.step == s
        rec = tp.trajectory(s)
        for warped, X in ((plan.left.X, rec.X_left), (plan.right.X, rec.X_right)):
            np.testing.assert_allclose(warped[:, :3, 3], X[:, :3, 3] + t, atol=1e-9)
            np.testing.assert_allclose(warped[:, :3, :3], X[:, :3, :3], atol=1e-9)


def test_planar_warp_keeps_heights_and_turns_only_about_z():
    # A table rope: the target is a planar translation of a recorded state plus height noise (a camera's z is the
    # rope's top surface, a few mm off).  The planar warp sees only x-y, so in closed form p_xy -> p_xy + t,
    # z unchanged, R unchanged; with a rotation about z added, heights stay exact and R' R^T is a rotation about z.
    rng = np.random.default_rng(7)
    tp = TaskPlanner(planar=True)
    for name, X in STEPS.items():
        tp.add_step(name, X, _trajectory(X, rng))
    for s, name in enumerate(["z", "u"], start=1):
        t = np.r_[rng.normal(size=2) * 0.1, 0.0]
        n = len(STEPS[name])
        X_t = STEPS[name] + t + np.column_stack([np.zeros((n, 2)), rng.normal(0.0, 0.004, n)])
        plan = tp.plan(X_t)
        assert plan.step == s and plan.left.ok and plan.right.ok
        assert plan.result.X_warped.shape[1] == 2
        rec = tp.trajectory(s)
        for warped, X in ((plan.left.X, rec.X_left), (plan.right.X, rec.X_right)):
            np.testing.assert_allclose(warped[:, :3, 3], X[:, :3, 3] + t, atol=1e-9)
            np.testing.assert_allclose(warped[:, :3, :3], X[:, :3, :3], atol=1e-9)
        a = rng.uniform(-0.4, 0.4)
        Rz = Rotation.from_rotvec([0.0, 0.0, a]).as_matrix()
        plan = tp.plan(X_t @ Rz.T)
        assert plan.step == s
        for warped, X in ((plan.left.X, rec.X_left), (plan.right.X, rec.X_right)):
            np.testing.assert_array_equal(warped[:, 2, 3], X[:, 2, 3])
            dR = warped[:, :3, :3] @ np.transpose(X[:, :3, :3], (0, 2, 1))
            np.testing.assert_allclose(dR[:, 2, :], np.tile([0.0, 0.0, 1.0], (len(X), 1)), atol=1e-12)
            np.testing.assert_allclose(np.linalg.det(warped[:, :3, :3]), 1.0, atol=1e-12)


def test_identity_scene_returns_the_recorded_trajectory():
    # The exactly straight line is left out: SPR's self-registration of an evenly sampled straight line slides the
    # nodes along it by up to one spacing (a flat direction of the likelihood), so T is not the identity there.
    rng = np.random.default_rng(2)
    tp = _planner(rng)
    for s, name in enumerate(["z", "u"], start=1):
        plan = tp.plan(STEPS[name])
        assert plan.step == s and plan.eta >= 0.9
        rec = tp.trajectory(s)
        np.testing.assert_allclose(plan.left.X, rec.X_left, atol=1e-9)
        np.testing.assert_allclose(plan.right.X, rec.X_right, atol=1e-9)
        np.testing.assert_array_equal(plan.right.times, rec.times)


def test_unrelated_shape_is_a_failure_recovered_once_then_reused(tmp_path):
    rng = np.random.default_rng(3)
    calls = []

    def recovery(X_t):
        calls.append(X_t.copy())
        return X_t, _trajectory(X_t, rng)

    tp = _planner(rng, recovery)
    plan = tp.plan(COIL)
    assert plan.failure and plan.recovery and plan.eta < 0.8 and plan.etas.max() < 0.8
    assert len(calls) == 1 and plan.step == len(STEPS) and len(tp) == len(STEPS) + 1
    np.testing.assert_allclose(plan.left.X, tp.trajectory(plan.step).X_left, atol=1e-6)  # taught in this very scene
    assert tp.failures_detected == 1 and tp.recoveries_reused == 0

    again, _ = _perturbed(COIL, rng)
    plan = tp.plan(again)
    assert not plan.failure and plan.recovery and plan.step == len(STEPS) and plan.eta >= 0.8
    assert len(calls) == 1 and tp.failures_detected == 1 and tp.recoveries_reused == 1

    tp.save(tmp_path)
    loaded = TaskPlanner.load(tmp_path)  # no callback: the stored recovery must suffice
    assert loaded.names == tp.names and loaded.threshold == tp.threshold
    for s in range(len(tp)):
        a, b = tp.trajectory(s), loaded.trajectory(s)
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.X_left, b.X_left)
    plan = loaded.plan(again)
    assert plan.recovery and not plan.failure and loaded.recoveries_reused == 1

    no_help = _planner(rng)  # a failure with no recovery callback is reported, nothing is stored
    plan = no_help.plan(COIL)
    assert plan.failure and plan.left is None and len(no_help) == len(STEPS) and no_help.failures_detected == 1


def test_bad_input_raises_value_error():
    rng = np.random.default_rng(4)
    tp = _planner(rng)
    good = _trajectory(STEPS["z"], rng)
    with pytest.raises(ValueError, match="X_t"):
        tp.plan(np.full((40, 3), np.nan))
    with pytest.raises(ValueError, match="X_t"):
        tp.plan(np.zeros((40, 2)))
    with pytest.raises(ValueError, match="X_s"):
        tp.add_step("new", np.zeros((3, 3)), good)
    with pytest.raises(ValueError, match="name"):
        tp.add_step("z", STEPS["z"], good)
    with pytest.raises(ValueError, match="trajectory.times"):
        tp.add_step("new", STEPS["z"], DualArmTrajectory(good.times[::-1], good.X_left, good.X_right))
    with pytest.raises(ValueError, match="trajectory.X_right"):
        tp.add_step("new", STEPS["z"], DualArmTrajectory(good.times, good.X_left, good.X_right[:-1]))
    bad = good.X_left.copy()
    bad[0, :3, :3] *= 2.0
    with pytest.raises(ValueError, match="trajectory.*left"):
        tp.add_step("new", STEPS["z"], DualArmTrajectory(good.times, bad, good.X_right))
    with pytest.raises(ValueError, match="no recorded steps"):
        TaskPlanner().plan(STEPS["z"])
    with pytest.raises(ValueError, match="recovery"):
        TaskPlanner(recovery=3)
    with pytest.raises(ValueError, match="recovery must return"):
        _planner(rng, lambda X: None).plan(COIL)
    with pytest.raises(ValueError, match="recovery returned a bad demonstration: X_s"):
        _planner(rng, lambda X: (X[:3], good)).plan(COIL)
    assert len(tp) == len(STEPS)


def test_load_refuses_a_memory_that_is_not_a_task_pool(tmp_path):
    rng = np.random.default_rng(5)
    tp = _planner(rng)
    memory = AnalogyMemory()
    memory.add(STEPS["z"], tp.memory.entries[1].action, {"kind": "step"})  # no name, no times
    memory.save(tmp_path)
    with pytest.raises(ValueError, match="entry 0 is not a task-planner step"):
        TaskPlanner.load(tmp_path)
