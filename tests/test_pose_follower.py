"""PoseFollower / tracking_twist: feed-forward plus pose servo tracks a moving pose (kinematic integration)."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePose

from leafsystems.sensing.pose_follower import PoseFollower
from leafsystems.common.se3 import tracking_twist


def _integrate(X: RigidTransform, V_T: np.ndarray, dt: float) -> RigidTransform:
    """Moves X by the body twist V_T = [ω; v] (in T) for dt: X ← X · exp(V_T dt)."""
    w, v = V_T[:3] * dt, V_T[3:] * dt
    angle = np.linalg.norm(w)
    from pydrake.common.eigen_geometry import AngleAxis

    R = RotationMatrix(AngleAxis(angle, w / angle)) if angle > 0 else RotationMatrix()
    return X.multiply(RigidTransform(R, v))


def _trajectory(rng):
    poses = [RigidTransform(RotationMatrix.MakeZRotation(a) @ RotationMatrix.MakeXRotation(np.pi), p)
             for a, p in zip(rng.uniform(-1, 1, 4), rng.uniform(-0.1, 0.1, (4, 3)) + [0.5, 0, 0.3])]
    return PiecewisePose.MakeLinear([0.0, 1.0, 2.0, 3.0], poses)


def test_feedforward_alone_tracks_exactly_and_feedback_removes_an_offset():
    rng = np.random.default_rng(0)
    traj = _trajectory(rng)
    dt = 1e-3
    X_exact = traj.GetPose(0.0)
    X_off = RigidTransform(X_exact.rotation(), X_exact.translation() + [0.01, -0.01, 0.005])
    for k in range(int(3.0 / dt)):
        t = k * dt
        D, V = traj.GetPose(t), np.asarray(traj.GetVelocity(t)).ravel()
        X_exact = _integrate(X_exact, tracking_twist(X_exact, D, V, 5.0, 1.0, 2.0), dt)
        X_off = _integrate(X_off, tracking_twist(X_off, D, V, 5.0, 1.0, 2.0), dt)
    end = traj.GetPose(3.0)
    assert np.linalg.norm(X_exact.translation() - end.translation()) < 2e-3  # first-order integration error only
    # an initial 15 mm offset decays like exp(-5 t): 15 mm · e^-15 ≈ 5e-9 m, plus the integration error
    assert np.linalg.norm(X_off.translation() - end.translation()) < 2e-3
    assert np.linalg.norm(X_off.translation() - X_exact.translation()) < 1e-4
    angle = X_off.rotation().InvertAndCompose(end.rotation()).ToAngleAxis().angle()
    assert angle < 2e-3


def test_leafsystem_outputs_the_tracking_twist():
    rng = np.random.default_rng(1)
    traj = _trajectory(rng)
    dut = PoseFollower(period=0.01, gain=4.0, max_speed=0.5, max_angular_speed=2.0)
    ctx = dut.CreateDefaultContext()
    X = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.45, 0.02, 0.33])
    dut.GetInputPort("X_WTcp").FixValue(ctx, X)
    sim = Simulator(dut, ctx)
    dut.set_trajectory(ctx, traj, t0=0.5)
    sim.AdvanceTo(1.205)  # last update at t = 1.2: trajectory time 0.7
    expected = tracking_twist(X, traj.GetPose(0.7), np.asarray(traj.GetVelocity(0.7)).ravel(), 4.0, 0.5, 2.0)
    np.testing.assert_allclose(dut.GetOutputPort("twist_command").Eval(ctx), expected, atol=1e-12)
    dut.set_trajectory(ctx, None, 0.0)
    sim.AdvanceTo(1.3)
    np.testing.assert_array_equal(dut.GetOutputPort("twist_command").Eval(ctx), np.zeros(6))


def test_bad_input_raises():
    with pytest.raises(ValueError, match="period"):
        PoseFollower(period=0.0)
    with pytest.raises(ValueError, match="V_WD"):
        tracking_twist(RigidTransform(), RigidTransform(), np.full(6, np.nan), 1.0, 1.0, 1.0)
    dut = PoseFollower(period=0.01)
    with pytest.raises(ValueError, match="trajectory"):
        dut.set_trajectory(dut.CreateDefaultContext(), "not a trajectory", 0.0)
