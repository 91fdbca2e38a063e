"""The window scenes of path re-planning (Sec. 7.2, Figs. 7.4–7.6): four bars frame a window in front of the robot,
with a target pose beyond it; the point set SPR registers between scenes."""

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from diagrams.planning_world import BoxObstacle

__all__ = ["WindowScene"]


@dataclass
class WindowScene:
    """A window of four bars and a target beyond it (m, rad).

    The window frame F: origin at the opening's centre ``p_WF`` = Rz(azimuth) ``centre``; x^F (the normal, away
    from the robot) at yaw ``azimuth + yaw`` and pitched by ``tilt``, rotated in its plane by ``roll``.
    """

    centre: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.45])
    azimuth: float = 0.0
    yaw: float = 0.0
    tilt: float = 0.0
    roll: float = 0.0
    width: float = 0.32  # opening (m)
    height: float = 0.32
    bar: float = 0.04  # bar cross-section in the window plane
    depth: float = 0.06  # bar extent along the normal
    target_depth: float = 0.15  # target beyond the window's centre plane, along x^F
    target_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])  # (y^F, z^F) of the target

    def X_WF(self) -> np.ndarray:
        R = (RotationMatrix.MakeZRotation(self.azimuth + self.yaw) @ RotationMatrix.MakeYRotation(-self.tilt)
             @ RotationMatrix.MakeXRotation(self.roll))
        p = RotationMatrix.MakeZRotation(self.azimuth).multiply(np.asarray(self.centre, float))
        return RigidTransform(R, p).GetAsMatrix4()

    def bars(self) -> list[BoxObstacle]:
        """The four bars (top, bottom, left, right) as boxes in W."""
        w, h, t, d = self.width, self.height, self.bar, self.depth
        X_WF = self.X_WF()
        out = []
        for off, size in (((0, 0, h / 2 + t / 2), (d, w + 2 * t, t)), ((0, 0, -h / 2 - t / 2), (d, w + 2 * t, t)),
                          ((0, w / 2 + t / 2, 0), (d, t, h)), ((0, -w / 2 - t / 2, 0), (d, t, h))):
            X = X_WF.copy()
            X[:3, 3] = X_WF[:3, :3] @ np.array(off, float) + X_WF[:3, 3]
            out.append(BoxObstacle(X, np.array(size, float)))
        return out

    def X_WTarget(self) -> np.ndarray:
        """Target TCP pose: beyond the window, the peg's z (out of the peg) along x^F."""
        X_WF = self.X_WF()
        X = np.eye(4)
        X[:3, :3] = X_WF[:3, :3] @ RotationMatrix.MakeYRotation(np.pi / 2).matrix()
        X[:3, 3] = X_WF[:3, :3] @ np.array([self.target_depth, *self.target_offset]) + X_WF[:3, 3]
        return X

    def points(self, spacing: float = 0.03) -> np.ndarray:
        """The point set registered by SPR (N, 3), in W: the bars' front and back faces, the window's inside
        (a grid in its centre plane) and the corridor from the window to the target (5 points).

        The same construction in every scene, so corresponding points come in the same order (SPR does not use it).
        """
        w, h, t, d = self.width, self.height, self.bar, self.depth
        pts = []
        for x in (-d / 2, d / 2):  # bar faces: a ring of points on each face plane
            ys = np.arange(-w / 2 - t / 2, w / 2 + t / 2 + 1e-9, spacing)
            zs = np.arange(-h / 2 - t / 2, h / 2 + t / 2 + 1e-9, spacing)
            for z in (-h / 2 - t / 2, h / 2 + t / 2):
                pts += [(x, y, z) for y in ys]
            for y in (-w / 2 - t / 2, w / 2 + t / 2):
                pts += [(x, y, z) for z in zs[1:-1]]
        g = np.linspace(-0.35, 0.35, 5)
        pts += [(0.0, a * w, b * h) for a in g for b in g]  # inside the window
        tgt = np.array([self.target_depth, *self.target_offset])
        pts += [tuple(u * tgt) for u in np.linspace(0.2, 1.0, 5)]  # corridor to the target
        P = np.array(pts, float)
        X_WF = self.X_WF()
        return P @ X_WF[:3, :3].T + X_WF[:3, 3]
