"""Trajectory warper (Sec. 7.2): identity, rigid rotation, planted fold, unreachable IK, the LeafSystem."""
from dataclasses import replace

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

import models
from leafsystems.registration.spr import register
from leafsystems.replanning.warper import TrajectoryWarper
from leafsystems.replanning.warping import (check_homeomorphism, warp_joint_path, warp_piecewise_pose, warp_pose_trajectory)

C = np.array([0.5, 0.0, 0.4])  # centre of the scene (m, world frame)
_g = np.linspace(-0.2, 0.2, 6)
SCENE = np.stack(np.meshgrid(_g, _g, _g), -1).reshape(-1, 3) + C  # (216, 3) grid around the path
Q_HOME = np.radians([0.0, 15.5663, -14.2043, 0.0, -60.2367, 0.0])


def _random_poses(rng, K, half=0.12):
    X = np.zeros((K, 4, 4))
    X[:, 3, 3] = 1.0
    for k in range(K):
        X[k, :3, :3] = RollPitchYaw(*rng.uniform(-1.5, 1.5, 3)).ToRotationMatrix().matrix()
        X[k, :3, 3] = C + rng.uniform(-half, half, 3)
    return X


def _angle(Ra, Rb):
    return np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))


@pytest.fixture(scope="module")
def identity_result():
    return register(SCENE, SCENE)


def _field(base, centers, W, beta, mean, scale_out=1.0):
    """A hand-made T(z) = mean + scale_out [(z - mean) + Σ_n w_n g(z - mean - c_n)] (unit input scale)."""
    return replace(base, W=np.asarray(W, float), X_norm=np.asarray(centers, float), beta=float(beta),
                   x_mean=np.asarray(mean, float), x_scale=1.0, y_mean=np.asarray(mean, float),
                   y_scale=float(scale_out))


def test_identity_registration_returns_path_unchanged(identity_result):
    rng = np.random.default_rng(0)
    X = _random_poses(rng, 10)
    times = np.sort(rng.uniform(0, 3, 10))
    w = warp_pose_trajectory(identity_result, times, X)
    assert w.ok, w.check.message
    np.testing.assert_array_equal(w.times, times)
    np.testing.assert_allclose(w.X, X, atol=1e-9)
    # Exactly zero field: bit-level identity up to the SVD round-off, through the PiecewisePose path too.
    exact = _field(identity_result, np.zeros((1, 3)), np.zeros((1, 3)), 1.0, C)
    traj = PiecewisePose.MakeLinear(times, [RigidTransform(x) for x in X])
    wp = warp_piecewise_pose(exact, traj, samples_per_segment=3)
    assert wp.ok and len(wp.times) == 3 * 9 + 1
    out = wp.piecewise_pose()
    for t in np.linspace(times[0], times[-1], 17):
        np.testing.assert_allclose(out.GetPose(t).GetAsMatrix4(), traj.GetPose(t).GetAsMatrix4(), atol=1e-12)


def test_rotated_scene_rotates_poses():
    rng = np.random.default_rng(1)
    for _ in range(3):
        R = RollPitchYaw(*rng.uniform(-0.5, 0.5, 3)).ToRotationMatrix().matrix()
        t = rng.uniform(-0.1, 0.1, 3)
        res = register(SCENE, (SCENE - C) @ R.T + C + t)
        X = _random_poses(rng, 8)
        w = warp_pose_trajectory(res, np.arange(8.0), X)
        assert w.ok, w.check.message
        # Closed form of a rigid motion about C: p' = R (p - C) + C + t, R' = R R_k.
        np.testing.assert_allclose(w.X[:, :3, 3], (X[:, :3, 3] - C) @ R.T + C + t, atol=1e-4)
        for k in range(8):
            assert _angle(w.X[k, :3, :3], R @ X[k, :3, :3]) < np.radians(0.05)


def test_det_check_catches_planted_fold(identity_result):
    # T(z) = z + a e_x g(z - C): ∂T_x/∂x = 1 - a (x - C_x)/β² g < 0 near x - C_x = β once a > β e^{1/2}.
    beta = 0.05
    fold = _field(identity_result, np.zeros((1, 3)), [[0.3, 0.0, 0.0]], beta, C)
    mild = _field(identity_result, np.zeros((1, 3)), [[0.3 * beta, 0.0, 0.0]], beta, C)
    p = C + np.array([[-0.4, 0.01, 0.0], [0.4, 0.01, 0.0], [0.4, 0.3, 0.0]])  # the fold lies inside segment 0
    assert np.all(np.linalg.det(fold.jacobian(p)) > 0.99)  # the samples themselves look fine
    rep = check_homeomorphism(fold, p)
    assert not rep.ok and rep.min_det < 0
    assert rep.bad_segments.tolist() == [0] and rep.folded_segments.tolist() == [0]
    # Finite-difference cross-check of the reported determinant at its worst sample.
    z = rep.points[np.argmin(rep.det)]
    e = 1e-6
    J_fd = np.stack([(fold.transform([z + e * d])[0] - fold.transform([z - e * d])[0]) / (2 * e)
                     for d in np.eye(3)], axis=1)
    assert abs(np.linalg.det(J_fd) - rep.min_det) < 1e-6
    assert check_homeomorphism(mild, p).ok
    # A warp through the fold is reported, not passed as valid.
    X = np.tile(np.eye(4), (3, 1, 1))
    X[:, :3, 3] = p
    assert not warp_pose_trajectory(fold, [0.0, 1.0, 2.0], X).ok
    # A tube around a path that passes beside the fold catches it too.
    beside = C + np.array([[-0.4, 0.0, 0.16], [0.4, 0.0, 0.16]])
    assert check_homeomorphism(fold, beside).ok
    assert not check_homeomorphism(fold, beside, tube_radius=0.1).ok


@pytest.fixture(scope="module")
def fanuc():
    plant = MultibodyPlant(0.0)
    models.add_fanuc(plant)
    plant.Finalize()
    return plant, plant.GetFrameByName("tool0")


def test_ik_warp_reports_unreachable_waypoints(fanuc, identity_result):
    plant, tcp = fanuc
    K = 6
    q_path = Q_HOME + np.linspace(0, 1, K)[:, None] * np.array([0.6, 0.3, 0.2, 0.0, 0.2, 0.3])
    ctx = plant.CreateDefaultContext()
    X_train = []
    for q in q_path:
        plant.SetPositions(ctx, q)
        X_train.append(tcp.CalcPoseInWorld(ctx).GetAsMatrix4())
    X_train = np.array(X_train)
    c = X_train[0, :3, 3]
    times = np.linspace(0.0, 2.0, K)
    same = warp_joint_path(_field(identity_result, np.zeros((1, 3)), np.zeros((1, 3)), 1.0, c), plant, tcp, times,
                           q_path)
    assert same.ok and len(same.failed) == 0
    np.testing.assert_allclose(same.q, q_path, atol=1e-6)
    # Scaling the scene 4x about the first TCP position pushes the far waypoints beyond the arm's ~0.9 m reach.
    far = warp_joint_path(_field(identity_result, np.zeros((1, 3)), np.zeros((1, 3)), 1.0, c, scale_out=4.0),
                          plant, tcp, times, q_path)
    reach = np.linalg.norm(far.X_target[:, :3, 3] - [0.05, 0.0, 0.33], axis=1)  # from the shoulder (joint 2)
    assert not far.ok
    assert len(far.failed) > 0 and set(far.failed) == set(np.flatnonzero(far.position_error > 2e-4))
    assert np.all(reach[far.failed] > 0.9) and 0 not in far.failed
    # Solved waypoints really reach their targets (FK check by a fresh context).
    for k in set(range(K)) - set(far.failed):
        plant.SetPositions(ctx, far.q[k])
        np.testing.assert_allclose(tcp.CalcPoseInWorld(ctx).translation(), far.X_target[k, :3, 3], atol=2e-4)
    np.testing.assert_allclose(far.trajectory().value(times[2]).ravel(), far.q[2])


def test_bad_input_raises(identity_result):
    X = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="times"):
        warp_pose_trajectory(identity_result, [0.0, 0.0, 1.0], X)
    with pytest.raises(ValueError, match="X_poses"):
        warp_pose_trajectory(identity_result, [0.0, 1.0, 2.0], np.full((3, 4, 4), np.nan))
    with pytest.raises(ValueError, match="result"):
        warp_pose_trajectory(None, [0.0, 1.0, 2.0], X)
    with pytest.raises(ValueError, match="p_path"):
        check_homeomorphism(identity_result, np.zeros((0, 3)))


def test_leafsystem_holds_last_valid_warp(identity_result):
    beta = 0.05
    fold = _field(identity_result, np.zeros((1, 3)), [[0.3, 0.0, 0.0]], beta, C)
    traj = PiecewisePose.MakeLinear([0.0, 1.0], [RigidTransform(C - [0.4, 0, 0]), RigidTransform(C + [0.4, 0, 0])])
    dut = TrajectoryWarper(period=0.1)
    sim = Simulator(dut)
    ctx = sim.get_mutable_context()
    dut.GetInputPort("training_trajectory").FixValue(ctx, AbstractValue.Make(traj))
    dut.GetInputPort("registration").FixValue(ctx, AbstractValue.Make(identity_result))
    assert dut.GetOutputPort("warped_trajectory").Eval(ctx) is None
    sim.AdvanceTo(0.05)  # the update at t = 0
    warp = dut.GetOutputPort("warped_trajectory").Eval(ctx)
    assert warp.ok and dut.GetOutputPort("healthy").Eval(ctx)[0] == 1.0
    np.testing.assert_allclose(warp.piecewise_pose().GetPose(0.5).translation(), C, atol=1e-9)
    dut.GetInputPort("registration").FixValue(ctx, AbstractValue.Make(fold))
    sim.AdvanceTo(0.15)  # the update at t = 0.1 sees the fold: hold the last warp, lower the flag
    assert dut.GetOutputPort("healthy").Eval(ctx)[0] == 0.0
    held = dut.GetOutputPort("warped_trajectory").Eval(ctx)
    np.testing.assert_array_equal(held.X, warp.X)
    dut.GetInputPort("registration").FixValue(ctx, AbstractValue.Make(None))
    sim.AdvanceTo(0.25)
    assert dut.GetOutputPort("healthy").Eval(ctx)[0] == 0.0


def test_leafsystem_registers_scene_pair():
    rng = np.random.default_rng(3)
    R = RollPitchYaw(0.1, -0.2, 0.3).ToRotationMatrix().matrix()
    Y = (SCENE - C) @ R.T + C
    X = _random_poses(rng, 4)
    traj = PiecewisePose.MakeLinear(np.arange(4.0), [RigidTransform(x) for x in X])
    dut = TrajectoryWarper(period=0.1)
    sim = Simulator(dut)
    ctx = sim.get_mutable_context()
    dut.GetInputPort("training_trajectory").FixValue(ctx, AbstractValue.Make(traj))
    dut.GetInputPort("registration").FixValue(ctx, AbstractValue.Make((SCENE, Y)))
    sim.AdvanceTo(0.15)
    warp = dut.GetOutputPort("warped_trajectory").Eval(ctx)
    assert dut.GetOutputPort("healthy").Eval(ctx)[0] == 1.0
    np.testing.assert_allclose(warp.X[:, :3, 3], (X[:, :3, 3] - C) @ R.T + C, atol=1e-4)
    dut.GetInputPort("registration").FixValue(ctx, AbstractValue.Make((SCENE, Y, Y)))
    sim.AdvanceTo(0.25)
    assert dut.GetOutputPort("healthy").Eval(ctx)[0] == 0.0


def test_leafsystem_joint_mode(fanuc, identity_result):
    plant, tcp = fanuc
    q_path = Q_HOME + np.linspace(0, 1, 4)[:, None] * np.array([0.4, 0.2, 0.1, 0.0, 0.2, 0.3])
    times = np.array([0.0, 0.5, 1.0, 2.0])
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q_path[0])
    c = tcp.CalcPoseInWorld(ctx).translation()
    shift = replace(identity_result, W=np.zeros((1, 3)), X_norm=np.zeros((1, 3)), x_mean=c, x_scale=1.0,
                    y_mean=c + [0.0, 0.03, -0.02], y_scale=1.0)  # T(z) = z + (0, 3, -2) cm
    dut = TrajectoryWarper(period=0.1, plant=plant, tcp_frame=tcp)
    sim = Simulator(dut)
    sctx = sim.get_mutable_context()
    dut.GetInputPort("training_trajectory").FixValue(sctx, AbstractValue.Make(
        PiecewisePolynomial.FirstOrderHold(times, q_path.T)))
    dut.GetInputPort("registration").FixValue(sctx, AbstractValue.Make(shift))
    sim.AdvanceTo(0.05)
    warp = dut.GetOutputPort("warped_trajectory").Eval(sctx)
    assert dut.GetOutputPort("healthy").Eval(sctx)[0] == 1.0 and warp.ok
    np.testing.assert_array_equal(warp.times, times)
    for k in range(4):
        np.testing.assert_allclose(warp.trajectory().value(times[k]).ravel(), warp.q[k], atol=1e-12)
        plant.SetPositions(ctx, q_path[k])
        p_train = tcp.CalcPoseInWorld(ctx).translation()
        plant.SetPositions(ctx, warp.q[k])
        np.testing.assert_allclose(tcp.CalcPoseInWorld(ctx).translation(), p_train + [0.0, 0.03, -0.02], atol=2e-4)
    with pytest.raises(ValueError, match="together"):
        TrajectoryWarper(plant=plant)
