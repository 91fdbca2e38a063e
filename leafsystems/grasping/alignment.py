"""Rigid pre-alignment of a source cloud onto an object resting on the table, and the maps T the grasp transfer
(Eqs. 5.3-5.5) goes through.

The objects lie on the table in an arbitrary heading, and SPR (like CPD) converges only from a moderate initial
misalignment; every method (SPR, CPD, rigid ICP) therefore starts from the same rigid pre-alignment X_YX: a rotation
about the vertical and a translation, found by a yaw grid of ``yaws`` headings, each refined by a symmetric trimmed
ICP restricted to those four degrees of freedom, the best by the symmetric dissimilarity of Eq. (5.7)
(``docs/notes/grasping.md``).

A *map* is any object with ``X_warped`` (N, 3), ``transform(Z) -> (K, 3)`` and ``jacobian(Z) -> (K, 3, 3)`` (as
:class:`leafsystems.registration.params.SprResult`), so that
:func:`leafsystems.registration.transfer.transfer_poses` transfers grasps through any of them.
"""
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["RigidMap", "ComposedMap", "prealign", "mean_min_distance", "dissimilarity"]


def mean_min_distance(A: np.ndarray, B: np.ndarray, tree_B: cKDTree | None = None) -> float:
    """d(A, B) of Eq. (5.6): the mean over the points of A (N, 3) of the distance to the nearest point of B (M, 3)."""
    A = np.asarray(A, float)
    if len(A) == 0 or len(B) == 0:
        raise ValueError("mean_min_distance: both point sets must be non-empty")
    tree = cKDTree(B) if tree_B is None else tree_B
    return float(tree.query(A)[0].mean())


def dissimilarity(A: np.ndarray, B: np.ndarray) -> float:
    """D(A, B) = d(A, B) + d(B, A) of Eq. (5.7) (m), symmetric in its arguments."""
    return mean_min_distance(A, B) + mean_min_distance(B, A)


@dataclass
class RigidMap:
    """T(z) = R z + t (a rigid map, the ICP baseline's transfer): ``R`` (3, 3), ``t`` (3,), ``X`` (N, 3) source."""

    R: np.ndarray
    t: np.ndarray
    X: np.ndarray

    @property
    def X_warped(self) -> np.ndarray:
        return self.transform(self.X)

    def transform(self, Z: np.ndarray) -> np.ndarray:
        return np.asarray(Z, float).reshape(-1, 3) @ self.R.T + self.t

    def jacobian(self, Z: np.ndarray) -> np.ndarray:
        return np.repeat(self.R[None], len(np.asarray(Z).reshape(-1, 3)), axis=0)

    def as_matrix(self) -> np.ndarray:
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = self.R, self.t
        return X


@dataclass
class ComposedMap:
    """T(z) = T_reg(R_pre z + t_pre): a registration ``reg`` (a map from the pre-aligned source) after the rigid
    pre-alignment ``pre`` (4, 4); ∇T(z) = ∇T_reg(R_pre z + t_pre) R_pre."""

    pre: np.ndarray
    reg: object

    @property
    def X_warped(self) -> np.ndarray:
        return self.reg.X_warped

    def _pre(self, Z):
        return np.asarray(Z, float).reshape(-1, 3) @ self.pre[:3, :3].T + self.pre[:3, 3]

    def transform(self, Z: np.ndarray) -> np.ndarray:
        return self.reg.transform(self._pre(Z))

    def jacobian(self, Z: np.ndarray) -> np.ndarray:
        return self.reg.jacobian(self._pre(Z)) @ self.pre[:3, :3]


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _fit_yaw(P: np.ndarray, Q: np.ndarray, tz: float | None) -> tuple[float, np.ndarray]:
    """The yaw θ and translation t minimising Σ |R_z(θ) p_i + t - q_i|² (t_z fixed to ``tz`` unless None)."""
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    a, b = P[:, :2] - mp[:2], Q[:, :2] - mq[:2]
    theta = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    R = _rz(theta)
    t = mq - R @ mp
    if tz is not None:
        t[2] = tz
    return theta, t


def _icp_yaw(Xs, Ys, Y, tree_Y, R, t, iterations: int, tz):
    """The 4-DOF symmetric trimmed ICP from (R, t); returns (R, t, D on the subsets)."""
    for _ in range(int(iterations)):
        A = Xs @ R.T + t
        d_f, j_f = tree_Y.query(A)
        d_b, i_b = cKDTree(A).query(Ys)
        P = np.vstack([Xs, Xs[i_b]])
        Q = np.vstack([Y[j_f], Ys])
        d = np.concatenate([d_f, d_b])
        keep = d <= 2.5 * max(float(np.median(d)), 1e-4)
        theta, t = _fit_yaw(P[keep], Q[keep], tz)
        R = _rz(theta)
    A = Xs @ R.T + t
    return R, t, float(tree_Y.query(A)[0].mean() + cKDTree(A).query(Ys)[0].mean())


def prealign(X: np.ndarray, Y: np.ndarray, yaws: int = 12, points: int = 300, iterations: int = 12,
             tz: float | None = 0.0, seed: int = 0, keep: int = 4, coarse_iterations: int = 4,
             min_separation_deg: float = 20.0) -> list:
    """Rigid pre-alignments X_YX (4, 4) of the source X (N, 3) onto the target Y (M, 3) (module docstring), best
    first.

    Parameters
    ----------
    X, Y : source (object frame) and target (world) clouds, m.
    yaws : headings of the initial grid (evenly spaced over 2π), each started with the centroids aligned and run
        ``coarse_iterations`` ICP iterations on half-size subsets; the ``keep`` best are refined by ``iterations``
        more on subsets of ``points`` points.  Pairs farther than 2.5 × the median pair distance are dropped.
    tz : the vertical offset (m) fixed by the table (the source's table plane at z = 0, the target's at ``tz``);
        None: estimated like the horizontal offset.
    seed : of the random subsets.
    min_separation_deg : refined poses whose headings are closer than this to a better one are dropped.

    Returns
    -------
    list of (X_YX (4, 4), D): distinct poses and their symmetric dissimilarity (5.7) on the subsets (m), D
    increasing.
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    if len(X) < 3 or len(Y) < 3:
        raise ValueError(f"prealign needs at least 3 points in X and Y, got {len(X)} and {len(Y)}")
    rng = np.random.default_rng(seed)
    Xs = X[rng.choice(len(X), min(points, len(X)), replace=False)]
    Ys = Y[rng.choice(len(Y), min(points, len(Y)), replace=False)]
    h = max(len(Xs) // 2, 3), max(len(Ys) // 2, 3)
    tree_Y = cKDTree(Y)
    coarse = []
    for k in range(int(yaws)):
        R = _rz(2 * math.pi * k / int(yaws))
        t = Y.mean(axis=0) - R @ X.mean(axis=0)
        if tz is not None:
            t[2] = tz
        coarse.append(_icp_yaw(Xs[:h[0]], Ys[:h[1]], Y, tree_Y, R, t, coarse_iterations, tz))
    coarse.sort(key=lambda c: c[2])
    fine = sorted((_icp_yaw(Xs, Ys, Y, tree_Y, R, t, iterations, tz) for R, t, _ in coarse[:int(keep)]),
                  key=lambda c: c[2])
    out, headings = [], []
    for R, t, D in fine:
        a = math.atan2(R[1, 0], R[0, 0])
        if any(abs((a - b + math.pi) % (2 * math.pi) - math.pi) < math.radians(min_separation_deg) for b in headings):
            continue
        headings.append(a)
        X_YX = np.eye(4)
        X_YX[:3, :3], X_YX[:3, 3] = R, t
        out.append((X_YX, D))
    return out
