"""The trajectory warper (dissertation Sec. 7.2) as a LeafSystem: a registration in, the warped pose trajectory and its
Theorem 2 health out (the maths is :mod:`leafsystems.replanning.warping`)."""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register
from leafsystems.replanning.warping import warp_joint_path, warp_piecewise_pose

__all__ = ["TrajectoryWarper"]


class TrajectoryWarper(LeafSystem):
    """Warps a training pose trajectory (or joint path) through a registration, holding its last valid result.

    Pose mode (default): the training trajectory is a ``PiecewisePose`` and the output a :class:`PoseWarp`.
    Joint mode (``plant`` and ``tcp_frame`` given): the training trajectory is a ``PiecewisePolynomial`` q(t) of all
    of ``plant``'s positions (rad, m), warped at its breaks by :func:`warp_joint_path`; the output a
    :class:`JointWarp` (``.trajectory()`` gives the warped first-order-hold ``PiecewisePolynomial``).

    Input ports (abstract):
        ``training_trajectory``: a ``PiecewisePose`` (poses of the TCP in the source scene's frame, m, s), in joint
        mode a ``PiecewisePolynomial`` (nq rows), or None.
        ``registration``: an :class:`~leafsystems.registration.params.SprResult` (source scene → target scene,
        D = 3), or a pair ``(X, Y)`` of scene point sets (N, 3), (M, 3) in m, registered here by
        :func:`leafsystems.registration.spr.register` with ``params``, or None.

    State:
        abstract: the last valid :class:`PoseWarp` (None until one was computed);
        abstract: the last registered scene pair and its SprResult (a pair input is registered once, not per period);
        discrete ``healthy`` (1,): 1.0 if the last update produced a valid warp, else 0.0.

    Output ports:
        ``warped_trajectory`` (abstract): the held :class:`PoseWarp` (``.piecewise_pose()`` gives the
        ``PiecewisePose`` in the target scene's frame, same times) or :class:`JointWarp`, or None.
        ``healthy`` (1,): the health flag.

    Every ``period`` seconds the inputs are read and warped.  A missing input, bad input (``ValueError``), a failed
    Theorem 2 check (:func:`check_homeomorphism`) or, in joint mode, any failed IK waypoint keeps the previous warp
    and lowers ``healthy``.
    """

    def __init__(self, period: float = 0.1, samples_per_segment: int = 1, params: SprParams | None = None,
                 plant=None, tcp_frame=None, **check_kwargs):
        super().__init__()
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive float, got {period!r}")
        if (plant is None) != (tcp_frame is None):
            raise ValueError("plant and tcp_frame must be given together (joint mode) or not at all (pose mode)")
        self._plant, self._tcp = plant, tcp_frame
        self._params = SprParams() if params is None else params
        self._params.validate()
        self._samples = samples_per_segment
        self._check_kwargs = check_kwargs
        self._traj = self.DeclareAbstractInputPort("training_trajectory", AbstractValue.Make(None))
        self._reg = self.DeclareAbstractInputPort("registration", AbstractValue.Make(None))
        self._warp = self.DeclareAbstractState(AbstractValue.Make(None))
        self._cache = self.DeclareAbstractState(AbstractValue.Make(None))  # (X, Y, SprResult) of a pair input
        self._healthy = self.DeclareDiscreteState(np.zeros(1))
        self.DeclareAbstractOutputPort("warped_trajectory", lambda: AbstractValue.Make(None), self._output,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._warp)})
        self.DeclareStateOutputPort("healthy", self._healthy)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def _output(self, context, value):
        value.set_value(context.get_abstract_state(self._warp).get_value())

    def _update(self, context, state):
        traj = self._traj.Eval(context)
        reg = self._reg.Eval(context)
        warp = None
        if traj is not None and reg is not None:
            try:
                if isinstance(reg, tuple):
                    reg = self._registration(state, reg)
                warp = self._warp_of(reg, traj)
            except ValueError:
                warp = None
        good = warp is not None and warp.ok
        if good:
            state.get_mutable_abstract_state(self._warp).set_value(warp)
        state.get_mutable_discrete_state(self._healthy).set_value([1.0 if good else 0.0])

    def _warp_of(self, reg: SprResult, traj):
        if self._plant is None:
            return warp_piecewise_pose(reg, traj, samples_per_segment=self._samples, **self._check_kwargs)
        if not isinstance(traj, PiecewisePolynomial):
            raise ValueError(f"training_trajectory must be a PiecewisePolynomial in joint mode, got "
                             f"{type(traj).__name__}")
        times = np.asarray(traj.get_segment_times(), dtype=float)
        q = np.array([traj.value(t).ravel() for t in times])
        return warp_joint_path(reg, self._plant, self._tcp, times, q, **self._check_kwargs)

    def _registration(self, state, pair: tuple) -> SprResult:
        """Registers a scene pair, reusing the held result while the pair is unchanged."""
        if len(pair) != 2:
            raise ValueError(f"registration must be an SprResult or a pair (X, Y), got a {len(pair)}-tuple")
        X, Y = np.asarray(pair[0], dtype=float), np.asarray(pair[1], dtype=float)
        cache = state.get_mutable_abstract_state(self._cache)
        last = cache.get_value()
        if last is not None and last[0].shape == X.shape and last[1].shape == Y.shape and \
                np.array_equal(last[0], X) and np.array_equal(last[1], Y):
            return last[2]
        result = register(X, Y, self._params)
        cache.set_value((X.copy(), Y.copy(), result))
        return result
