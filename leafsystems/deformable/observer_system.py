"""The SPR rope observer (dissertation Sec. 6.2–6.3) as a LeafSystem: point clouds in, the tracked rope nodes out
(the step itself is :func:`leafsystems.deformable.observer.observer_step`)."""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from leafsystems.deformable.observer import ObserverParams, ObserverState, StepInfo, _points, observer_step

__all__ = ["SprObserver"]


class SprObserver(LeafSystem):
    """The rope state estimator (Sec. 6.3, Algorithm 1) as a sampled LeafSystem.

    Input
    -----
    point_cloud : abstract ``pydrake.perception.PointCloud``, world frame, m (e.g. the output of
        :class:`leafsystems.deformable.rope_cloud.RopeCloud`).  Non-finite points are dropped.  (The numpy functions
        of :mod:`leafsystems.deformable.observer` take an (M, 3) array instead.)
    occluder : (3,) [c_x, c_y, r] (m), only if constructed with ``camera`` (a
        :class:`leafsystems.deformable.perception.CameraConfig`): the end prior then treats points outside the image
        or inside that occluder cylinder as hidden (:func:`leafsystems.deformable.perception.hidden_test`);
        unconnected: no occluder.  Without ``camera`` the end prior uses the cloud's extent alone.

    State (discrete, updated every ``params.period`` s from t = ``params.period``)
    -----
    nodes : (3N,) node estimates x̃_n stacked [x_0, y_0, z_0, x_1, ...], m, world frame.
    velocities : (3N,) virtual-rope node velocities, m/s.
    sigma2 : (1,) σ² of the last registration, m² (the warm start of the next one).
    healthy : (1,) 1.0 if the last frame was registered, 0.0 if it was missed (cloud with < ``min_points`` points,
        e.g. a dropped camera frame, or a failed registration: held or predicted, ``params.missing_frame``).
    target : (3N,) the last registered target of the refinement, m (only with ``missing_frame == "predict"``;
        initially X0).

    Outputs
    -------
    node_positions : (3N,) = nodes.   healthy : (1,) = healthy.
    """

    def __init__(self, X0: np.ndarray, params: ObserverParams | None = None, sigma2_init: float = 1e-4,
                 camera=None):
        super().__init__()
        self._params = ObserverParams() if params is None else params
        self._params.validate()
        X0 = _points(X0, "X0", self._params.spr.k + 1)
        if not (math.isfinite(sigma2_init) and sigma2_init > 0):
            raise ValueError(f"sigma2_init must be a finite number > 0 (m²), got {sigma2_init!r}")
        self._N = len(X0)
        self._cloud = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self._camera = camera
        self._occluder = self.DeclareVectorInputPort("occluder", 3) if camera is not None else None
        self._nodes = self.DeclareDiscreteState(X0.ravel())
        self._vel = self.DeclareDiscreteState(np.zeros(3 * self._N))
        self._sigma2 = self.DeclareDiscreteState(np.array([sigma2_init]))
        self._healthy = self.DeclareDiscreteState(np.array([1.0]))
        self._target = None
        if self._params.missing_frame == "predict":
            self._target = self.DeclareDiscreteState(X0.ravel())
        self.DeclareStateOutputPort("node_positions", self._nodes)
        self.DeclareStateOutputPort("healthy", self._healthy)
        p = self._params.period
        self.DeclarePeriodicDiscreteUpdateEvent(p, p, self._update)
        self.last_info: StepInfo | None = None  # diagnostics of the last frame (not state: for timing reports)

    @property
    def params(self) -> ObserverParams:
        return self._params

    def reset(self, context, X0: np.ndarray, sigma2: float = 1e-4) -> None:
        """Re-initialises the state in this system's ``context`` (e.g. between trials): nodes X0 (N, 3) m, zero
        velocities, σ² (m²), healthy."""
        X0 = _points(X0, "X0")
        if X0.shape != (self._N, 3):
            raise ValueError(f"X0 must have shape ({self._N}, 3), got {X0.shape}")
        if not (math.isfinite(sigma2) and sigma2 > 0):
            raise ValueError(f"sigma2 must be a finite number > 0 (m²), got {sigma2!r}")
        context.get_mutable_discrete_state(self._nodes).SetFromVector(X0.ravel())
        context.get_mutable_discrete_state(self._vel).SetFromVector(np.zeros(3 * self._N))
        context.get_mutable_discrete_state(self._sigma2).SetFromVector([sigma2])
        context.get_mutable_discrete_state(self._healthy).SetFromVector([1.0])
        if self._target is not None:
            context.get_mutable_discrete_state(self._target).SetFromVector(X0.ravel())

    def _update(self, context, discrete_state):
        xyz = self._cloud.Eval(context).xyzs().T.astype(float)
        Y = xyz[np.all(np.isfinite(xyz), axis=1)]
        state = ObserverState(
            X=context.get_discrete_state(self._nodes).get_value().reshape(self._N, 3),
            V=context.get_discrete_state(self._vel).get_value().reshape(self._N, 3),
            sigma2=float(context.get_discrete_state(self._sigma2).get_value()[0]),
            X_target=None if self._target is None else
            context.get_discrete_state(self._target).get_value().reshape(self._N, 3))
        hidden = None
        if self._camera is not None:
            from leafsystems.deformable.perception import hidden_test

            occ = self._occluder.Eval(context) if self._occluder.HasValue(context) else np.zeros(3)
            hidden = hidden_test(self._camera, occ)
        new, info = observer_step(state, Y, self._params, hidden)
        self.last_info = info
        discrete_state.set_value(self._nodes, new.X.ravel())
        discrete_state.set_value(self._vel, new.V.ravel())
        discrete_state.set_value(self._sigma2, [new.sigma2])
        discrete_state.set_value(self._healthy, [1.0 if info.healthy else 0.0])
        if self._target is not None:
            discrete_state.set_value(self._target, new.X_target.ravel())
