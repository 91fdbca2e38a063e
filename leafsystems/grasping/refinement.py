"""Grasp refinement by an orientation search about the grasp axis (dissertation Sec. 5.3, Fig. 5.2, Eq. 5.10).

Rotating a parallel-jaw grasp about its axis x_G leaves its contacts, hence its rating (5.9), unchanged; among the
sampled orientations R_i = R_0 R_x(θ_i) the search takes

    min_i  Δξ(R_0, R_i) + C [f_IK(t, R_i) + f_col(t, R_i, Y)]                                   (5.10)

with Δξ(R_0, R_i) = 1 - |ξ(R_0)ᵀ ξ(R_i)| ∈ [0, 1] the quaternion deviation (the absolute value: ξ and -ξ are one
rotation; ``docs/derivations/grasping.md``, section 4), minimised over the gripper's two finger assignments (R and
R R_z(π) are the same grasp of a symmetric parallel gripper).  Since C > 1 ≥ Δξ, the minimum is the feasible sample
of least Δξ, so the samples are tested in increasing Δξ and the search stops at the first feasible one (each f_IK
is a Drake ``InverseKinematics`` solve).  If none is feasible the value of (5.10) is ≥ C: :func:`refine` returns
None and the caller tries the next-rated grasp.

f_col (:func:`collides`): the gripper — two finger boxes at the approach opening and the body box, in the pinch
frame G — along its whole way in: lowered vertically from above the object to the pre-grasp, then along z_G over
the approach distance to the grasp (:func:`approach_waypoints`), against the object's cloud Y (any point inside,
boxes grown by ``collision_margin``) and against the table (every box corner at least ``clearance`` above it).  A
grasp centre closer to the table than the fingertips allow is first moved back along the approach by up to
``max_shift`` (flat objects: the jaws close just above the table).  f_IK (the caller's ``reachable``) is asked
about the same waypoints.
"""
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["GripperGeometry", "RefinementConfig", "Refined", "quaternion_deviation", "orientation_samples",
           "gripper_boxes", "approach_waypoints", "collides", "table_shift", "refine"]


@dataclass
class GripperGeometry:
    """The WSG-50-size gripper of ``models/testbed.py`` (``add_gripper``), m.

    ``finger`` (closing x, width y, length z) and ``body`` (x, y, z) boxes; ``tip_below_tcp``: the fingertips lie
    that far beyond the TCP along z_Tcp; ``body_above_tcp``: the body's face toward the fingers that far behind it;
    ``pinch_above_tip``: the pinch frame G (a grasp's centre) sits that far behind the fingertips; ``max_width``:
    the jaws' full opening (between the fingers' faces); ``pad_protrusion``: the pads stand that far out of each
    face.
    """

    finger: tuple = (0.012, 0.020, 0.082)
    body: tuple = (0.146, 0.0725, 0.05)
    tip_below_tcp: float = 0.0205
    body_above_tcp: float = 0.0615
    pinch_above_tip: float = 0.008
    max_width: float = 0.11
    pad_protrusion: float = 0.0025

    def X_TcpG(self) -> np.ndarray:
        """The pinch frame in the TCP frame (4, 4): a shift along z_Tcp."""
        X = np.eye(4)
        X[2, 3] = self.tip_below_tcp - self.pinch_above_tip
        return X


@dataclass
class RefinementConfig:
    """The orientation search (SI units).

    ``samples``: orientations about the axis (evenly spaced over 2π, each with both finger assignments); ``C`` the
    penalty weight of (5.10); ``approach_distance``: the pre-grasp stand-off along -z_G; ``clearance``: of every
    gripper corner above the table; ``max_shift``: how far the centre may move back to clear the table;
    ``collision_margin``: growth of the boxes for the cloud test; ``max_cloud_hits``: cloud points tolerated inside;
    ``finger_margin``: the approach opening is the contact width plus twice this and the pads (at most the full
    width);
    ``lift``: the lift height whose end pose must be reachable too; ``safe_height``: the gripper starts its
    descent to the pre-grasp this far above the cloud's top; ``descent_step``: the sampling of that descent for the
    collision test.
    """

    samples: int = 24
    C: float = 1000.0
    approach_distance: float = 0.10
    clearance: float = 0.002
    max_shift: float = 0.012
    collision_margin: float = 0.001
    max_cloud_hits: int = 0
    finger_margin: float = 0.008
    lift: float = 0.11
    safe_height: float = 0.03
    descent_step: float = 0.01

    def validate(self) -> None:
        if int(self.samples) < 1:
            raise ValueError(f"RefinementConfig.samples must be >= 1, got {self.samples!r}")
        if not self.C > 1.0:
            raise ValueError(f"RefinementConfig.C must exceed 1 (the largest Δξ), got {self.C!r}")
        if not self.descent_step > 0:
            raise ValueError(f"RefinementConfig.descent_step must be > 0 (m), got {self.descent_step!r}")
        for name in ("approach_distance", "clearance", "max_shift", "collision_margin", "finger_margin", "lift",
                     "safe_height"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"RefinementConfig.{name} must be >= 0 (m), got {v!r}")


@dataclass
class Refined:
    """The refined grasp: X_WG (4, 4) of the pinch frame, the value of (5.10) (= Δξ), the shift back along the
    approach (m), the approach opening (m), how many samples were tested, and the waypoints of G (4, 4, 4): above
    the pre-grasp, the pre-grasp, the grasp, the lifted grasp."""

    X_WG: np.ndarray
    cost: float
    shift: float
    opening: float
    tested: int
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))


def _quat(R: np.ndarray) -> np.ndarray:
    from pydrake.math import RotationMatrix

    return RotationMatrix(np.asarray(R, float)).ToQuaternion().wxyz()


def quaternion_deviation(R0: np.ndarray, R: np.ndarray) -> float:
    """Δξ(R_0, R) = 1 - |ξ(R_0)ᵀ ξ(R)| ∈ [0, 1] (the text of Eq. 5.10, with the absolute value)."""
    return float(1.0 - abs(_quat(R0) @ _quat(R)))


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


FLIP = np.diag([-1.0, -1.0, 1.0])  # R_z(π): the fingers swapped


def orientation_samples(R0: np.ndarray, samples: int = 24) -> list:
    """[(Δξ, R_i)] sorted by Δξ: R_i = R_0 R_x(θ_k) and R_0 R_x(θ_k) R_z(π), θ_k = 2πk / ``samples``; Δξ is the
    least deviation from R_0 over the two finger assignments."""
    R0 = np.asarray(R0, float)
    out = []
    for k in range(int(samples)):
        Rk = R0 @ _rx(2 * math.pi * k / int(samples))
        d = min(quaternion_deviation(R0, Rk), quaternion_deviation(R0 @ FLIP, Rk))
        out += [(d, Rk), (d, Rk @ FLIP)]
    out.sort(key=lambda x: x[0])
    return out


def gripper_boxes(geom: GripperGeometry, opening: float, sweep: float = 0.0) -> list:
    """The gripper as boxes in G: [(centre (3,), half extents (3,))] of the two fingers with their pads (faces at
    ±opening/2, pads reaching ``pad_protrusion`` inside) and the body, each extended back along -z_G by ``sweep``
    (the approach)."""
    fx, fy, fz = geom.finger
    fx = fx + geom.pad_protrusion
    tip = geom.pinch_above_tip  # the fingertips at z_G = +tip
    boxes = []
    for sign in (1.0, -1.0):
        z0, z1 = tip - fz - sweep, tip
        boxes.append((np.array([sign * (opening / 2 - geom.pad_protrusion + fx / 2), 0.0, (z0 + z1) / 2]),
                      np.array([fx / 2, fy / 2, (z1 - z0) / 2])))
    bx, by, bz = geom.body
    face = tip - fz  # the body's face toward the fingers
    z0, z1 = face - bz - sweep, face
    boxes.append((np.array([0.0, 0.0, (z0 + z1) / 2]), np.array([bx / 2, by / 2, (z1 - z0) / 2])))
    return boxes


def _corners(c: np.ndarray, h: np.ndarray) -> np.ndarray:
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return c + s * h


def table_shift(X_WG: np.ndarray, geom: GripperGeometry, opening: float, table_z: float, clearance: float) -> float:
    """The shift s ≥ 0 back along -z_G that lifts the fingertips ``clearance`` above the table (inf if moving back
    does not raise them: an approach that is not downward)."""
    R, p = X_WG[:3, :3], X_WG[:3, 3]
    low = min(float(np.min((_corners(c, h) @ R.T + p)[:, 2])) for c, h in gripper_boxes(geom, opening)[:2])
    need = table_z + clearance - low
    if need <= 0:
        return 0.0
    rise = -R[2, 2]  # height gained per metre moved along -z_G
    return need / rise if rise > 1e-3 else math.inf


def approach_waypoints(X_WG: np.ndarray, cloud: np.ndarray, geom: GripperGeometry, opening: float,
                       cfg: RefinementConfig) -> np.ndarray:
    """The way in and out of the grasp X_WG (4, 4) as poses of G (4, 4, 4): above the pre-grasp (the pre-grasp
    raised until the gripper's lowest corner is ``safe_height`` above the cloud's top; the pre-grasp itself if it is
    already), the pre-grasp (``approach_distance`` back along -z_G), the grasp, the grasp lifted by ``lift``."""
    X_pre = np.array(X_WG, float)
    X_pre[:3, 3] -= cfg.approach_distance * X_WG[:3, 2]
    R, p = X_pre[:3, :3], X_pre[:3, 3]
    low = min(float(np.min((_corners(c, h) @ R.T + p)[:, 2])) for c, h in gripper_boxes(geom, opening))
    X_above = X_pre.copy()
    X_above[2, 3] += max(0.0, float(np.max(np.asarray(cloud)[:, 2])) + cfg.safe_height - low)
    X_lift = np.array(X_WG, float)
    X_lift[2, 3] += cfg.lift
    return np.stack([X_above, X_pre, np.asarray(X_WG, float), X_lift])


def _box_hits(X: np.ndarray, cloud: np.ndarray, boxes, margin: float) -> int:
    P_G = (cloud - X[:3, 3]) @ X[:3, :3]
    return sum(int(np.sum(np.all(np.abs(P_G - c) <= h + margin, axis=1))) for c, h in boxes)


def collides(X_WG: np.ndarray, cloud: np.ndarray, geom: GripperGeometry, opening: float, table_z: float,
             cfg: RefinementConfig) -> bool:
    """f_col of (5.10) (module docstring): True if the gripper on its way in to X_WG (4, 4) — lowered from above the
    cloud to the pre-grasp, then along z_G — meets the cloud (M, 3) or the table."""
    cloud = np.asarray(cloud, float)
    R, p = X_WG[:3, :3], X_WG[:3, 3]
    swept = gripper_boxes(geom, opening, cfg.approach_distance)
    for c, h in swept:
        if float(np.min((_corners(c, h) @ R.T + p)[:, 2])) < table_z + cfg.clearance - 1e-9:
            return True
    if _box_hits(X_WG, cloud, swept, cfg.collision_margin) > cfg.max_cloud_hits:
        return True
    X_above, X_pre = approach_waypoints(X_WG, cloud, geom, opening, cfg)[:2]
    rise = X_above[2, 3] - X_pre[2, 3]
    boxes = gripper_boxes(geom, opening)
    for dz in np.arange(cfg.descent_step, rise + cfg.descent_step, cfg.descent_step):
        X = X_pre.copy()
        X[2, 3] += min(dz, rise)
        if _box_hits(X, cloud, boxes, cfg.collision_margin) > cfg.max_cloud_hits:
            return True
    return False


def refine(X_WG0: np.ndarray, cloud: np.ndarray, width: float, reachable: Callable[[np.ndarray], bool],
           table_z: float = 0.0, cfg: RefinementConfig | None = None,
           geom: GripperGeometry | None = None) -> Refined | None:
    """The orientation search (5.10) for the rated grasp X_WG0 (4, 4) with contact width ``width`` (m) on the cloud
    (M, 3); ``reachable(waypoints)`` is f_IK's complement: True when every pose of G in ``waypoints`` (K, 4, 4)
    (:func:`approach_waypoints`) is reachable.  Returns the :class:`Refined` grasp or None when every sample is
    infeasible."""
    cfg = RefinementConfig() if cfg is None else cfg
    geom = GripperGeometry() if geom is None else geom
    cfg.validate()
    X_WG0 = np.asarray(X_WG0, float)
    opening = min(geom.max_width, float(width) + 2 * (cfg.finger_margin + geom.pad_protrusion))
    tested = 0
    for d, R in orientation_samples(X_WG0[:3, :3], cfg.samples):
        tested += 1
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, X_WG0[:3, 3]
        s = table_shift(X, geom, opening, table_z, cfg.clearance)
        if s > cfg.max_shift:
            continue
        X[:3, 3] -= s * R[:, 2]
        if collides(X, cloud, geom, opening, table_z, cfg):
            continue
        way = approach_waypoints(X, cloud, geom, opening, cfg)
        if reachable(way):
            return Refined(X, d, s, opening, tested, way)
    return None
