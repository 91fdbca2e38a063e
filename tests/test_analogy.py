"""Tests of leafsystems.registration.analogy: pose transfer against closed forms, the remind/fallback loop, save/load."""
import json
import math

import numpy as np
import pytest

from leafsystems.common import io
from leafsystems.registration.analogy import Action, AnalogyMemory, shape_descriptor
from leafsystems.common.se3 import orthonormalize
from leafsystems.registration.transfer import transfer_poses
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register


def _rot3(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _pose(R, p):
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def _contour(n, lobes, rng=None, amp=0.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 1 + 0.35 * np.sin(lobes * t)
    if rng is not None:
        r = r + amp * np.sin(2 * t + rng.uniform(0, 6))
    return np.c_[1.5 * r * np.cos(t), r * np.sin(t)]


def test_orthonormalize_is_the_nearest_rotation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = _rot3(rng.normal(size=3), rng.uniform(0, np.pi))
        S = np.diag(rng.uniform(0.5, 2.0, 3))
        np.testing.assert_allclose(orthonormalize(2.7 * R), R, atol=1e-12)
        Rn = orthonormalize(R @ S @ R.T @ R)  # symmetric-positive stretch of a rotation: polar factor is R
        np.testing.assert_allclose(Rn, R, atol=1e-10)
    A = rng.normal(size=(50, 3, 3))
    Rs = orthonormalize(A)
    np.testing.assert_allclose(Rs @ np.transpose(Rs, (0, 2, 1)), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)


def test_pose_transfer_matches_the_rigid_closed_form():
    """For Y = s R0 X + t the transferred pose of (R, p) is (R0 R, s R0 p + t), Eqs. (5.3)-(5.5)."""
    rng = np.random.default_rng(1)
    X = rng.normal(size=(120, 3)) * [1.0, 0.7, 0.4]
    R0, s, t = _rot3([1, 2, 0.5], math.radians(15)), 1.4, np.array([0.3, -1.0, 2.0])
    res = register(X, s * X @ R0.T + t, SprParams(beta=10.0, lam=1.0))
    poses = np.stack([_pose(_rot3(rng.normal(size=3), rng.uniform(0, 3)), rng.normal(size=3) * 0.5)
                      for _ in range(6)])
    out = transfer_poses(res, poses)
    for P, Pn in zip(poses, out):
        np.testing.assert_allclose(Pn[:3, :3], R0 @ P[:3, :3], atol=1e-4)
        np.testing.assert_allclose(Pn[:3, 3], s * R0 @ P[:3, 3] + t, atol=1e-3)
        np.testing.assert_allclose(Pn[3], [0, 0, 0, 1])


def test_transfer_maps_points_and_trajectories():
    X = _contour(80, 3)
    Y = 1.2 * X + [0.5, 0.1] + 0.05 * np.sin(3 * X[:, ::-1])
    mem = AnalogyMemory()
    res = register(X, Y, mem.params)
    traj = np.stack([np.array([[math.cos(a), -math.sin(a), x], [math.sin(a), math.cos(a), 0.2], [0, 0, 1]])
                     for a, x in zip(np.linspace(0, 1, 10), np.linspace(-1, 1, 10))])
    action = Action(points={"grasp": X[:3], "empty": np.zeros((0, 2))}, poses={"path": traj})
    out = mem.transfer(action, res)
    np.testing.assert_allclose(out.points["grasp"], res.X_warped[:3], atol=1e-9)
    assert out.points["empty"].shape == (0, 2)
    assert out.poses["path"].shape == (10, 3, 3)
    np.testing.assert_allclose(out.poses["path"][:, :2, 2], res.transform(traj[:, :2, 2]))
    R = out.poses["path"][:, :2, :2]
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(2), (10, 2, 2)), atol=1e-12)


def _memory():
    mem = AnalogyMemory()
    for lobes in (2, 3, 5):
        X = _contour(70, lobes)
        mem.add(X, Action(points={"grasp": X[:2]}), {"lobes": lobes})
    return mem


def test_remind_finds_the_deformed_entry_and_falls_back_below_threshold():
    rng = np.random.default_rng(3)
    mem = _memory()
    for lobes, idx in ((3, 1), (5, 2), (2, 0)):
        scene = 0.8 * _contour(70, lobes, rng, 0.05) @ np.array([[0.96, -0.28], [0.28, 0.96]]).T + 3.0
        rem = mem.remind(scene)
        assert rem.index == idx and rem.entry.metadata["lobes"] == lobes
        assert rem.eta >= 0.8
        out = mem.act(scene, fallback=lambda s: pytest.fail("fallback called although an analogy exists"))
        assert out.analogy and out.index == idx
        np.testing.assert_allclose(out.action.points["grasp"], rem.result.transform(rem.entry.action.points["grasp"]))
    # a scene unlike every entry: no analogy, the demonstration is stored and then reminded
    t = np.linspace(0, 1, 70)
    stroke = np.c_[t, 0.3 * np.sin(9 * t) + 0.5 * t**2]
    calls = []

    def demo(s):
        calls.append(len(s))
        return Action(points={"grasp": s[:2]})

    out = mem.act(stroke, demo, {"kind": "stroke"})
    assert not out.analogy and calls == [70] and len(mem) == 4 and out.index == 3
    assert out.reminder is not None and out.reminder.eta < 0.8
    out = mem.act(stroke + 0.01, demo)
    assert out.analogy and out.index == 3 and calls == [70]


def test_descriptor_is_similarity_invariant():
    X = _contour(60, 3)
    R = np.array([[0.6, -0.8], [0.8, 0.6]])
    np.testing.assert_allclose(shape_descriptor(X), shape_descriptor(3.0 * X @ R.T + 7.0), atol=1e-12)


def test_save_load_round_trip_and_refuses_foreign_files(tmp_path):
    mem = _memory()
    poses = np.stack([np.eye(3)] * 4)
    mem.add(_contour(50, 4), Action(points={"a": np.ones((3, 2))}, poses={"traj": poses}), {"note": "x"})
    mem.save(tmp_path / "m")
    back = AnalogyMemory.load(tmp_path / "m")
    assert len(back) == len(mem) and back.threshold == mem.threshold and back.params == mem.params
    for a, b in zip(mem.entries, back.entries):
        np.testing.assert_array_equal(a.scene, b.scene)
        assert a.metadata == b.metadata
        assert a.action.points.keys() == b.action.points.keys() and a.action.poses.keys() == b.action.poses.keys()
        for k in a.action.points:
            np.testing.assert_array_equal(a.action.points[k], b.action.points[k])
        for k in a.action.poses:
            np.testing.assert_array_equal(a.action.poses[k], b.action.poses[k])
    scene = _contour(70, 3) * 1.1
    assert back.remind(scene).index == mem.remind(scene).index
    # a foreign .npz in place of an entry
    np.savez(tmp_path / "m" / "entry_0000.npz", scene=np.zeros((10, 2)))
    with pytest.raises(ValueError, match="format tag"):
        AnalogyMemory.load(tmp_path / "m")
    # a foreign index, an index naming a file outside the folder, a malformed index
    (tmp_path / "m" / "index.json").write_text(json.dumps({"entries": []}))
    with pytest.raises(ValueError, match="format tag"):
        AnalogyMemory.load(tmp_path / "m")
    io.atomic_write_json(tmp_path / "m" / "index.json", {"threshold": 0.8, "shortlist": 3, "params": {},
                                                         "entries": [{"file": "../x.npz"}]},
                         fmt="skill-learning/analogy-memory/v1")
    with pytest.raises(ValueError, match="bad entry file name"):
        AnalogyMemory.load(tmp_path / "m")
    io.atomic_write_json(tmp_path / "m" / "index.json", {"threshold": 0.8}, fmt="skill-learning/analogy-memory/v1")
    with pytest.raises(ValueError, match="malformed"):
        AnalogyMemory.load(tmp_path / "m")


def test_bad_input_raises_value_error():
    mem = _memory()
    with pytest.raises(ValueError, match="scene contains NaN"):
        mem.remind(np.full((20, 2), np.nan))
    with pytest.raises(ValueError, match="memory holds D = 2"):
        mem.remind(np.zeros((20, 3)))
    with pytest.raises(ValueError, match="at least k \\+ 1"):
        mem.add(np.zeros((3, 2)), Action())
    with pytest.raises(ValueError, match=r"action.points\['g'\]"):
        mem.add(_contour(20, 2), Action(points={"g": np.zeros((2, 3))}))
    with pytest.raises(ValueError, match=r"action.poses\['p'\]"):
        mem.add(_contour(20, 2), Action(poses={"p": np.zeros((2, 4, 4))}))
    with pytest.raises(ValueError, match="not orthonormal"):
        mem.add(_contour(20, 2), Action(poses={"p": np.stack([2 * np.eye(3)])}))
    bad_row = np.stack([np.eye(3)])
    bad_row[0, 2, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        mem.add(_contour(20, 2), Action(poses={"p": bad_row}))
    with pytest.raises(ValueError, match="JSON"):
        mem.add(_contour(20, 2), Action(), {"x": object()})
    with pytest.raises(ValueError, match="threshold"):
        AnalogyMemory(threshold=1.5)
    res = register(_contour(20, 2), _contour(20, 2))
    with pytest.raises(ValueError, match="X_poses"):
        transfer_poses(res, np.zeros((2, 4, 4)))
