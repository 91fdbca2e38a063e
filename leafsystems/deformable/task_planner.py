"""Task planning for rope manipulation (dissertation Sec. 6.3 "Task Planning", Fig. 6.6), pure numpy logic.

A task is a sequence of recorded steps s = 1..S: the rope's node positions X_s (N, 3) at the start of the step and
the dual-arm end-effector trajectory demonstrated for it.  For an observed state X^t (the observer's estimate):

* η_s^t of Eq. (6.2) is computed against every stored step
  (:func:`leafsystems.registration.similarity.similarity_from_result`; like
  :meth:`leafsystems.registration.analogy.AnalogyMemory.remind` the smaller of η(X_s → X^t) and η(X^t → X_s), since
  (6.2) alone is one-sided);
* s* = argmax_s η_s^t, Eq. (6.3);
* the step's training trajectories are warped by the registration T: X_s → X^t, positions p ↦ T(p) (6.4),
  orientations R ↦ orth(J_T(p) R) (6.5), timing unchanged
  (:func:`leafsystems.replanning.warping.warp_pose_trajectory`, which also runs the Theorem 2 homeomorphism check);
  with ``planar`` (a rope on a horizontal table, world z up) T is the 2-D registration of the states' x-y
  projections, applied to the poses' x-y, each pose keeps its demonstrated height and turns only about z
  (R ↦ blkdiag(orth(J_T(p_xy)), 1) R).  A 3-D registration of two almost planar ropes leaves the field's z
  component undetermined (what that did on the table rope: ``docs/notes/deformable.md``);
* if max_s η_s^t < η_thre (0.8) an unknown failure is reported, the recovery-demonstration callback is called and its
  (state, trajectory) is added to the scenario pool, so that the same failure is recognised and recovered without
  help next time (Fig. 6.6).

The pool is an :class:`leafsystems.registration.analogy.AnalogyMemory`: one entry per step, scene = X_s, action poses
``"left"`` / ``"right"`` = the two arms' sampled poses X_W (K, 4, 4), metadata = name, kind (``"step"`` or
``"recovery"``) and the sample times.  Trajectories are sampled arrays with shared times (a
:class:`DualArmTrajectory`); ``PoseWarp.piecewise_pose()`` of a plan's result gives a Drake ``PiecewisePose``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from leafsystems.registration.analogy import Action, AnalogyMemory
from leafsystems.registration.transfer import transfer_poses
from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register
from leafsystems.registration.similarity import similarity, similarity_from_result
from leafsystems.replanning.warping import PoseWarp, check_homeomorphism, warp_pose_trajectory

__all__ = ["DualArmTrajectory", "StepPlan", "TaskPlanner", "anchor_blend"]

_ARMS = ("left", "right")


@dataclass
class DualArmTrajectory:
    """A demonstrated dual-arm motion sampled at shared times.

    Attributes
    ----------
    times : (K,) strictly increasing sample times (s), K ≥ 2.
    X_left, X_right : (K, 4, 4) homogeneous end-effector poses X_W of the two arms, in the world frame W.
    """

    times: np.ndarray
    X_left: np.ndarray
    X_right: np.ndarray

    def validated(self, name: str = "trajectory") -> "DualArmTrajectory":
        """A float copy; ``ValueError`` naming ``name`` and the bad field."""
        times = np.asarray(self.times, dtype=float)
        if times.ndim != 1 or len(times) < 2 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise ValueError(f"{name}.times must be a finite, strictly increasing (K,) array with K >= 2, "
                             f"got shape {times.shape}")
        try:
            action = Action(poses={"left": self.X_left, "right": self.X_right}).validated(3)
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from e
        for arm in _ARMS:
            if len(action.poses[arm]) != len(times):
                raise ValueError(f"{name}.X_{arm} must have {len(times)} poses (one per time), "
                                 f"got {len(action.poses[arm])}")
        return DualArmTrajectory(times, action.poses["left"], action.poses["right"])


@dataclass
class StepPlan:
    """The result of :meth:`TaskPlanner.plan`.

    Attributes
    ----------
    step : int
        Index of the chosen pool entry s* (6.3) — after a failure, the newly stored recovery.
    name : str
        Its name.
    eta : float
        max_s η_s^t (6.2) over the pool as it was before this call (below the threshold on a failure).
    etas : (S,) ndarray
        η_s^t against every entry of the pool before this call.
    failure : bool
        True if ``eta`` < η_thre (an unknown failure, Fig. 6.6).
    recovery : bool
        True if the chosen entry is a recovery (taught now on a failure, or reused from an earlier failure).
    result : SprResult or None
        The registration X_s* → X^t that warped the trajectories (of the x-y projections with ``planar``).
    left, right : PoseWarp or None
        The step's trajectories warped by (6.4)-(6.5), same times; None after a failure with no recovery callback.
    """

    step: int
    name: str
    eta: float
    etas: np.ndarray
    failure: bool
    recovery: bool
    result: SprResult | None
    left: PoseWarp | None
    right: PoseWarp | None


RecoveryCallback = Callable[[np.ndarray], "tuple[np.ndarray, DualArmTrajectory]"]


class TaskPlanner:
    """Step recognition (6.2)-(6.3), trajectory warping (6.4)-(6.5) and failure recovery (Fig. 6.6).

    Parameters
    ----------
    params : SprParams of every registration (default ``SprParams()``).
    threshold : η_thre, below which the observed state matches no step (default 0.8, Sec. 6.3/6.4).
    recovery : optional callback ``recovery(X_t) -> (X_r, trajectory)``: the human recovery demonstration for the
        failure state X_t (N, 3); X_r (N', 3) is the state it was taught from (usually X_t itself) and
        ``trajectory`` a :class:`DualArmTrajectory`.  Both are stored as a new pool entry.
    planar : warp in the horizontal plane only (module docstring); η (6.2) is computed in 3-D either way.

    Attributes
    ----------
    memory : AnalogyMemory holding the pool.
    failures_detected : plans with max η < η_thre (this session; not saved).
    recoveries_reused : plans whose chosen entry (η ≥ η_thre) is a stored recovery (this session; not saved).
    """

    def __init__(self, params: SprParams | None = None, threshold: float = 0.8,
                 recovery: RecoveryCallback | None = None, planar: bool = False):
        self._init(AnalogyMemory(params, threshold), recovery, planar)

    def _init(self, memory: AnalogyMemory, recovery: RecoveryCallback | None, planar: bool) -> None:
        if recovery is not None and not callable(recovery):
            raise ValueError(f"recovery must be callable or None, got {type(recovery).__name__}")
        if not isinstance(planar, bool):
            raise ValueError(f"planar must be a bool, got {planar!r}")
        self.memory = memory
        self.recovery = recovery
        self.planar = planar
        self.failures_detected = 0
        self.recoveries_reused = 0

    @property
    def threshold(self) -> float:
        return self.memory.threshold

    @property
    def names(self) -> list[str]:
        return [e.metadata["name"] for e in self.memory.entries]

    def __len__(self) -> int:
        return len(self.memory)

    def _state(self, X, name: str) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"{name} must be an (N, 3) array of rope node positions, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError(f"{name} contains NaN or inf")
        if len(X) < self.memory.params.k + 1:
            raise ValueError(f"{name} needs at least k + 1 = {self.memory.params.k + 1} nodes, got {len(X)}")
        return X

    def add_step(self, name: str, X_s: np.ndarray, trajectory: DualArmTrajectory, *, kind: str = "step") -> int:
        """Records a step: its initial rope state X_s (N, 3) and demonstrated trajectory; returns its index."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        if name in self.names:
            raise ValueError(f"name {name!r} is already in the pool")
        if kind not in ("step", "recovery"):
            raise ValueError(f"kind must be 'step' or 'recovery', got {kind!r}")
        X_s = self._state(X_s, "X_s")
        if not isinstance(trajectory, DualArmTrajectory):
            raise ValueError(f"trajectory must be a DualArmTrajectory, got {type(trajectory).__name__}")
        traj = trajectory.validated("trajectory")
        return self.memory.add(X_s, Action(poses={"left": traj.X_left, "right": traj.X_right}),
                               {"name": name, "kind": kind, "times": traj.times.tolist()})

    def trajectory(self, step: int) -> DualArmTrajectory:
        """The recorded (unwarped) trajectory of pool entry ``step``."""
        e = self.memory.entries[step]
        return DualArmTrajectory(np.array(e.metadata["times"]), e.action.poses["left"], e.action.poses["right"])

    def similarities(self, X_t: np.ndarray) -> tuple[np.ndarray, list[SprResult]]:
        """η_s^t (6.2) of X^t against every pool entry and the registrations X_s → X^t.

        Returns
        -------
        etas : (S,) ndarray in [0, 1]; results : S SprResults.
        """
        X_t = self._state(X_t, "X_t")
        params = self.memory.params
        etas, results = [], []
        for e in self.memory.entries:
            res = register(e.scene, X_t, params)
            etas.append(min(similarity_from_result(res, X_t), similarity(X_t, e.scene, params)))
            results.append(res)
        return np.array(etas), results

    def _register_for_warp(self, step: int, X_t: np.ndarray, result: SprResult) -> SprResult:
        """The registration that warps step ``step``'s trajectories: ``result`` (3-D), or with ``planar`` the
        registration of the x-y projections."""
        if not self.planar:
            return result
        return register(self.memory.entries[step].scene[:, :2], X_t[:, :2], self.memory.params)

    def _warp(self, step: int, result: SprResult) -> tuple[PoseWarp, PoseWarp]:
        traj = self.trajectory(step)
        if not self.planar:
            return (warp_pose_trajectory(result, traj.times, traj.X_left),
                    warp_pose_trajectory(result, traj.times, traj.X_right))
        return _planar_warp(result, traj.times, traj.X_left), _planar_warp(result, traj.times, traj.X_right)

    def plan(self, X_t: np.ndarray) -> StepPlan:
        """Recognises the step of the observed state X^t (N, 3) and warps its trajectories (see module docstring).

        On a failure (max η < η_thre, or an empty pool) the recovery callback is called once and its demonstration
        stored; the returned plan then carries the recovery's trajectories warped by its state X_r → X^t.
        """
        X_t = self._state(X_t, "X_t")
        if not len(self.memory):
            raise ValueError("the task planner has no recorded steps (call add_step first)")
        etas, results = self.similarities(X_t)
        best = int(np.argmax(etas))  # Eq. (6.3)
        eta = float(etas[best])
        if eta >= self.threshold:
            is_recovery = self.memory.entries[best].metadata["kind"] == "recovery"
            self.recoveries_reused += int(is_recovery)
            result = self._register_for_warp(best, X_t, results[best])
            return StepPlan(best, self.names[best], eta, etas, False, is_recovery, result, *self._warp(best, result))
        self.failures_detected += 1
        if self.recovery is None:
            return StepPlan(best, self.names[best], eta, etas, True, False, None, None, None)
        taught = self.recovery(X_t)
        if not (isinstance(taught, tuple) and len(taught) == 2):
            raise ValueError(f"recovery must return (X_r, trajectory), got {type(taught).__name__}")
        try:
            index = self.add_step(f"recovery_{len(self.memory)}", taught[0], taught[1], kind="recovery")
        except ValueError as e:
            raise ValueError(f"recovery returned a bad demonstration: {e}") from e
        result = self._register_for_warp(index, X_t, register(self.memory.entries[index].scene, X_t,
                                                              self.memory.params))
        return StepPlan(index, self.names[index], eta, etas, True, True, result, *self._warp(index, result))

    # ------------------------------------------------------------------------------------------------ persistence

    def save(self, folder: str | Path) -> None:
        """Writes the pool with :meth:`AnalogyMemory.save` (counters are per session and not saved)."""
        self.memory.save(folder)

    @classmethod
    def load(cls, folder: str | Path, recovery: RecoveryCallback | None = None, planar: bool = False
             ) -> "TaskPlanner":
        """Reads a pool written by :meth:`save` (``planar`` as in the constructor); ``ValueError`` if an entry is
        not a task-planner step."""
        memory = AnalogyMemory.load(folder)
        for i, e in enumerate(memory.entries):
            md = e.metadata
            if (not isinstance(md.get("name"), str) or md.get("kind") not in ("step", "recovery")
                    or set(e.action.poses) != set(_ARMS) or e.scene.shape[1] != 3):
                raise ValueError(f"{folder}: entry {i} is not a task-planner step")
            DualArmTrajectory(np.asarray(md.get("times", []), dtype=float), e.action.poses["left"],
                              e.action.poses["right"]).validated(f"entry {i}")
        planner = cls.__new__(cls)
        planner._init(memory, recovery, planar)
        return planner


def _planar_warp(result: SprResult, times: np.ndarray, X_poses: np.ndarray) -> PoseWarp:
    """Warps (K, 4, 4) world poses by a 2-D registration ``result`` of x-y projections (module docstring):
    p_xy ↦ T(p_xy), z kept, R ↦ blkdiag(orth(J_T(p_xy)), 1) R — Eqs. (6.4), (6.5) in the table plane."""
    X_poses = np.asarray(X_poses, dtype=float)
    P2 = np.tile(np.eye(3), (len(X_poses), 1, 1))
    P2[:, :2, 2] = X_poses[:, :2, 3]
    W2 = transfer_poses(result, P2)  # translation T(p_xy), rotation orth(J_T(p_xy))
    out = X_poses.copy()
    out[:, :2, 3] = W2[:, :2, 2]
    out[:, :2, :3] = W2[:, :2, :2] @ X_poses[:, :2, :3]
    return PoseWarp(times=np.asarray(times, dtype=float), X=out, check=check_homeomorphism(result, P2[:, :2, 2]))


def anchor_blend(times: np.ndarray, X_warped: np.ndarray, X_demo: np.ndarray) -> np.ndarray:
    """Poses (K, 4, 4) that follow the warped step ``X_warped`` (K, 4, 4) up to the lift (samples 0-2 of the step
    convention: the grasp is where the rope is) and the demonstrated ``X_demo`` (K, 4, 4) from the end of the
    motion on (sample K−3: the world-fixed shaft is where the wrap must end), blended linearly in ``times`` (K,)
    in between: position (1−w) p_warped + w p_demo, orientation the yaw-slerp R_z(w θ) R_warped with
    R_z(θ) = R_demo R_warpedᵀ.

    Why: the map T of Eq. (6.4) is registered on the rope alone, so a warped wrap moves with the rope's random start
    offset, while the shaft does not (the dissertation's tasks had no such anchor).  Both inputs must point the
    TCP down (rotations about world z of each other, as the planar warp of Eq. (6.5) leaves them).
    """
    times, Xw, Xd = (np.asarray(a, float) for a in (times, X_warped, X_demo))
    K = len(times)
    if K < 6 or times.shape != (K,) or Xw.shape != (K, 4, 4) or Xd.shape != (K, 4, 4):
        raise ValueError(f"anchor_blend: times (K,), X_warped and X_demo (K, 4, 4) with K >= 6, got "
                         f"{times.shape}, {Xw.shape}, {Xd.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(Xw)) and np.all(np.isfinite(Xd))):
        raise ValueError("anchor_blend: times, X_warped, X_demo must be finite")
    rel = Xd[:, :3, :3] @ np.transpose(Xw[:, :3, :3], (0, 2, 1))
    if not np.allclose(rel[:, 2], [0.0, 0.0, 1.0], atol=1e-6):
        raise ValueError("anchor_blend: X_warped and X_demo must differ by rotations about world z")
    w = np.clip((times - times[2]) / (times[K - 3] - times[2]), 0.0, 1.0)
    a = w * np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
    Rz = np.zeros((K, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a), 1
    out = Xw.copy()
    out[:, :3, :3] = Rz @ Xw[:, :3, :3]
    out[:, :3, 3] = (1 - w)[:, None] * Xw[:, :3, 3] + w[:, None] * Xd[:, :3, 3]
    return out
