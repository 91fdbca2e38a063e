"""The two baselines the grasping skill is compared with, as maps for the grasp transfer
(:mod:`leafsystems.grasping.alignment`): rigid ICP (open3d; template matching, the approach Sec. 5.3 contrasts SPR
with) and CPD's non-rigid registration (pycpd, as :func:`leafsystems.registration.peers.cpd_register`), each from
the same rigid pre-alignment as SPR.
"""
import math
from dataclasses import dataclass

import numpy as np

from leafsystems.common.blas import one_blas_thread
from leafsystems.grasping.alignment import RigidMap

__all__ = ["icp_map", "CpdMap", "cpd_map"]


def icp_map(X: np.ndarray, Y: np.ndarray, init: np.ndarray, max_distance: float = 0.02,
            iterations: int = 50) -> RigidMap:
    """Rigid point-to-point ICP (open3d ``registration_icp``) of X (N, 3) onto Y (M, 3) from the pose ``init``
    (4, 4); correspondences within ``max_distance`` (m).  Returns the :class:`RigidMap` of the final pose."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(X, float)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(Y, float)))
    res = reg.registration_icp(src, tgt, float(max_distance), np.asarray(init, float),
                               reg.TransformationEstimationPointToPoint(),
                               reg.ICPConvergenceCriteria(max_iteration=int(iterations)))
    T = np.asarray(res.transformation)
    return RigidMap(T[:3, :3].copy(), T[:3, 3].copy(), np.asarray(X, float))


@dataclass
class CpdMap:
    """CPD's displacement field T(z) = z + Σ_n g(z̃ - x̃_n) w_n (pycpd's ``transform_point_cloud``), in the
    normalised frame z̃ = (z - mean) / scale of the source (both sets there, like SPR's ``frame="source"``);
    g(r) = exp(-|r|²/(2β²))."""

    X: np.ndarray  # (N, 3) source, m
    Xn: np.ndarray  # (N, 3) normalised source
    W: np.ndarray  # (N, 3) pycpd's weights
    beta: float
    mean: np.ndarray
    scale: float

    def _kernel(self, Z):
        Zn = (np.asarray(Z, float).reshape(-1, 3) - self.mean) / self.scale
        d2 = np.sum((Zn[:, None, :] - self.Xn[None]) ** 2, axis=2)
        return Zn, np.exp(-d2 / (2 * self.beta**2))

    @property
    def X_warped(self) -> np.ndarray:
        return self.transform(self.X)

    def transform(self, Z: np.ndarray) -> np.ndarray:
        Zn, G = self._kernel(Z)
        return (Zn + G @ self.W) * self.scale + self.mean

    def jacobian(self, Z: np.ndarray) -> np.ndarray:
        """∂T/∂z (K, 3, 3) = I - 1/β² Σ_n g_n w_n (z̃ - x̃_n)ᵀ (the scale cancels)."""
        Zn, G = self._kernel(Z)
        diff = Zn[:, None, :] - self.Xn[None]  # (K, N, 3)
        J = np.eye(3)[None] - np.einsum("kn,na,knb->kab", G, self.W, diff) / self.beta**2
        return J


@one_blas_thread
def cpd_map(X: np.ndarray, Y: np.ndarray, beta: float = 2.0, lam: float = 50.0, w: float = 0.1,
            max_iter: int = 50, tol: float = 1e-4) -> CpdMap:
    """pycpd's ``DeformableRegistration`` of X (N, 3) onto Y (M, 3), both normalised with X's mean and scale;
    ``lam`` is pycpd's α, ``tol`` its |Δσ²| test.  Runs on one BLAS thread, like SPR."""
    from pycpd import DeformableRegistration

    X, Y = np.asarray(X, float), np.asarray(Y, float)
    mean = X.mean(axis=0)
    scale = math.sqrt(float(np.mean(np.sum((X - mean) ** 2, axis=1))))
    Xn, Yn = (X - mean) / scale, (Y - mean) / scale
    reg = DeformableRegistration(X=Yn, Y=Xn, alpha=lam, beta=beta, w=w, max_iterations=max_iter, tolerance=tol)
    reg.register()
    return CpdMap(X, Xn, np.asarray(reg.W, float).copy(), float(beta), mean, scale)
