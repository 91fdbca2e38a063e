"""The cloth observer (Sec. 6.4, Fig. 6.10) as a LeafSystem: the cloth's point cloud in, the tracked mesh nodes out
(the step itself is :func:`leafsystems.deformable.cloth_observer.cloth_observer_step`)."""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from leafsystems.deformable.cloth_observer import (
    ClothObserverParams,
    ClothStepInfo,
    cloth_observer_step,
    downsample_cloud,
    update_holds,
)
from leafsystems.deformable.observer import ObserverState
from leafsystems.deformable.sheet import neighbour_pairs

__all__ = ["ClothObserver", "GRIPPER_OPEN", "GRIPPER_PINCH_ALL", "GRIPPER_PINCH_TOP"]

GRIPPER_OPEN, GRIPPER_PINCH_ALL, GRIPPER_PINCH_TOP = 0.0, 1.0, 2.0
_LAYER = {GRIPPER_PINCH_ALL: "all", GRIPPER_PINCH_TOP: "top"}


class ClothObserver(LeafSystem):
    """The cloth state estimator as a sampled LeafSystem.

    Input
    -----
    point_cloud : abstract ``pydrake.perception.PointCloud``, the cloth's segmented points, world frame, m (non-finite
        points dropped); down-sampled by the system (:func:`leafsystems.deformable.cloth_observer.downsample_cloud`,
        frame k drawing from ``numpy.random.default_rng([seed, k])``).
    grippers : (4H,) [x, y, z, mode] per gripper (m, world; mode :data:`GRIPPER_OPEN`, :data:`GRIPPER_PINCH_ALL`,
        :data:`GRIPPER_PINCH_TOP`): the pinch points the observer is told (a robot's commanded gripper poses).
        Unconnected: no gripper.  Declared only with ``grippers`` > 0.

    State (discrete, updated every ``params.period`` s from t = ``params.period``)
    -----
    nodes : (3N,) node estimates stacked [x_0, y_0, z_0, x_1, ...], m.  velocities : (3N,) the virtual sheet's, m/s.
    sigma2 : (1,) σ² of the last registration, m².  healthy : (1,) 1.0 if the last frame was registered, else 0.0.
    grippers_last : (4H,) the grippers input at the last update (each frame's start).  holds (abstract): per gripper
    None or (node indices, offsets from its pinch point).

    Outputs
    -------
    node_positions : (3N,) = nodes.   healthy : (1,) = healthy.

    ``camera`` (a :class:`leafsystems.deformable.perception.CameraConfig`, optional): nodes it cannot see get no
    tracking force (:func:`leafsystems.deformable.cloth_observer.visible_nodes`); ``grasp_radius`` (m): the grippers'
    pinch radius.
    """

    def __init__(self, mesh, X0: np.ndarray, params: ClothObserverParams | None = None, sigma2_init: float = 1e-4,
                 camera=None, grippers: int = 0, grasp_radius: float = 0.035, seed: int = 0):
        super().__init__()
        self._params = ClothObserverParams() if params is None else params
        self._params.validate()
        X0 = np.asarray(X0, float)
        if X0.shape != (mesh.n, 3) or not np.all(np.isfinite(X0)):
            raise ValueError(f"X0 must be finite with shape ({mesh.n}, 3), got {X0.shape}")
        if not (math.isfinite(sigma2_init) and sigma2_init > 0):
            raise ValueError(f"sigma2_init must be a finite number > 0 (m²), got {sigma2_init!r}")
        if not (isinstance(grippers, int) and grippers >= 0):
            raise ValueError(f"grippers must be an integer >= 0, got {grippers!r}")
        self._mesh, self._N, self._H = mesh, mesh.n, grippers
        self._exclude = neighbour_pairs(mesh)
        self._camera, self._radius, self._seed = camera, float(grasp_radius), int(seed)
        self._cloud = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self._grippers = self.DeclareVectorInputPort("grippers", 4 * grippers) if grippers else None
        self._nodes = self.DeclareDiscreteState(X0.ravel())
        self._vel = self.DeclareDiscreteState(np.zeros(3 * self._N))
        self._sigma2 = self.DeclareDiscreteState(np.array([sigma2_init]))
        self._healthy = self.DeclareDiscreteState(np.array([1.0]))
        if grippers:
            self._last = self.DeclareDiscreteState(np.zeros(4 * grippers))
            self._holds = self.DeclareAbstractState(AbstractValue.Make([None] * grippers))
        self.DeclareStateOutputPort("node_positions", self._nodes)
        self.DeclareStateOutputPort("healthy", self._healthy)
        p = self._params.period
        self.DeclarePeriodicUnrestrictedUpdateEvent(p, p, self._update)
        self.last_info: ClothStepInfo | None = None  # diagnostics of the last frame (not state)

    def _update(self, context, state):
        p = self._params
        xyz = self._cloud.Eval(context).xyzs().T.astype(float)
        k = int(round(context.get_time() / p.period))
        Y = downsample_cloud(xyz[np.all(np.isfinite(xyz), axis=1)], p, np.random.default_rng([self._seed, k]))
        obs = ObserverState(
            X=context.get_discrete_state(self._nodes).get_value().reshape(self._N, 3),
            V=context.get_discrete_state(self._vel).get_value().reshape(self._N, 3),
            sigma2=float(context.get_discrete_state(self._sigma2).get_value()[0]))
        held = None
        if self._H:
            now = (self._grippers.Eval(context) if self._grippers.HasValue(context)
                   else np.zeros(4 * self._H)).reshape(self._H, 4)
            last = context.get_discrete_state(self._last).get_value().reshape(self._H, 4)
            # a gripper closed over the whole frame holds from its pose at the last update to its pose now
            closed = (last[:, 3] != GRIPPER_OPEN) & (now[:, 3] != GRIPPER_OPEN) & np.all(np.isfinite(now[:, :3]), 1)
            start = np.where(closed[:, None], last[:, :3], np.nan)
            layers = [_LAYER.get(float(m), "all") for m in last[:, 3]]
            holds, held = update_holds(context.get_abstract_state(int(self._holds)).get_value(), obs.X, start,
                                       now[:, :3], layers, self._radius)
            state.get_mutable_abstract_state(int(self._holds)).set_value(holds)
            state.get_mutable_discrete_state(int(self._last)).SetFromVector(now.ravel())
        new, info = cloth_observer_step(obs, Y, self._mesh, p, self._exclude, held=held, camera=self._camera)
        self.last_info = info
        state.get_mutable_discrete_state(int(self._nodes)).SetFromVector(new.X.ravel())
        state.get_mutable_discrete_state(int(self._vel)).SetFromVector(new.V.ravel())
        state.get_mutable_discrete_state(int(self._sigma2)).SetFromVector([new.sigma2])
        state.get_mutable_discrete_state(int(self._healthy)).SetFromVector([1.0 if info.healthy else 0.0])
