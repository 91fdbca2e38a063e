"""Following a TCP pose trajectory through the station's twist interface (the warped trajectories of Eqs. 6.4-6.5).

The station's :class:`leafsystems.sensing.cartesian_controller.CartesianController` turns a TCP twist into joint
commands by differential IK at the controller rate; this system supplies the twist that tracks a pose trajectory X_d(t):

    V_T = [R_TW ω_d; R_TW v_d] + K · [rotvec(R_TD); R_TW (p_d − p)]        (each part speed-limited)

feed-forward (the trajectory's spatial velocity, world frame, turned into T) plus a proportional pose servo
(:func:`leafsystems.common.se3.tracking_twist`).  The trajectory is a Drake ``PiecewisePose`` (linear in position, slerp
in rotation; e.g. ``PoseWarp.piecewise_pose()``) held in abstract state; :meth:`PoseFollower.set_trajectory` replaces it
between simulation segments, with its start time.  Before the start and after the end the trajectory's end poses are
held.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePose

from leafsystems.common.se3 import tracking_twist

__all__ = ["PoseFollower"]


class PoseFollower(LeafSystem):
    """Tracks a TCP pose trajectory through a twist command (module docstring).

    Input
    -----
    X_WTcp : abstract RigidTransform, the measured TCP pose (world frame), e.g. ``fanuc.X_WTcp``.

    State
    -----
    trajectory (abstract): (PiecewisePose or None, start time t0 in s).  None: hold still (zero twist).
    twist (discrete, 6): the last command.

    Output
    ------
    twist_command : (6,) [ω; v] in the TCP frame (rad/s, m/s), updated every ``period`` s.
    """

    def __init__(self, period: float, gain: float = 5.0, max_speed: float = 0.2, max_angular_speed: float = 1.0):
        super().__init__()
        for name, v in (("period", period), ("gain", gain), ("max_speed", max_speed),
                        ("max_angular_speed", max_angular_speed)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        self._gain, self._vmax, self._wmax = gain, max_speed, max_angular_speed
        self._pose = self.DeclareAbstractInputPort("X_WTcp", AbstractValue.Make(RigidTransform()))
        self._traj = self.DeclareAbstractState(AbstractValue.Make((None, 0.0)))
        self._tw = self.DeclareDiscreteState(6)
        self.DeclareStateOutputPort("twist_command", self._tw)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def set_trajectory(self, context, trajectory: PiecewisePose | None, t0: float) -> None:
        """Replaces the trajectory in this system's ``context``; it starts (its time 0) at simulation time ``t0``."""
        if trajectory is not None and not isinstance(trajectory, PiecewisePose):
            raise ValueError(f"trajectory must be a PiecewisePose or None, got {type(trajectory).__name__}")
        if not np.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0!r}")
        context.get_mutable_abstract_state(int(self._traj)).set_value((trajectory, float(t0)))
        context.get_mutable_discrete_state(self._tw).SetFromVector(np.zeros(6))

    def _update(self, context, state):
        traj, t0 = context.get_abstract_state(int(self._traj)).get_value()
        twist = np.zeros(6)
        if traj is not None:
            t = float(np.clip(context.get_time() - t0, traj.start_time(), traj.end_time()))
            moving = traj.start_time() < context.get_time() - t0 < traj.end_time()
            V = traj.GetVelocity(t) if moving else np.zeros(6)
            twist = tracking_twist(self._pose.Eval(context), traj.GetPose(t), np.asarray(V).ravel(), self._gain,
                                   self._vmax, self._wmax)
        state.get_mutable_discrete_state(self._tw).SetFromVector(twist)
