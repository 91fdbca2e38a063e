"""Transfer of poses through a registration's map T (Eqs. 5.3–5.5): p' = T(p), R' = orth(J_T(p) R)."""
from __future__ import annotations

import numpy as np

from leafsystems.common.se3 import orthonormalize
from leafsystems.registration.params import SprResult

__all__ = ["transfer_poses"]


def transfer_poses(result: SprResult, X_poses: np.ndarray) -> np.ndarray:
    """Maps homogeneous poses through T: p' = T(p) (5.3), R' = orth(J_T(p) R) (5.4)-(5.5).

    Parameters
    ----------
    result : SprResult, X_poses : (K, D+1, D+1) poses in the source scene's frame.

    Returns
    -------
    (K, D+1, D+1) ndarray, in the target scene's frame.
    """
    D = result.X_warped.shape[1]
    X_poses = np.asarray(X_poses, dtype=float)
    if X_poses.ndim != 3 or X_poses.shape[1:] != (D + 1, D + 1):
        raise ValueError(f"X_poses must have shape (K, {D + 1}, {D + 1}), got {X_poses.shape}")
    p = X_poses[:, :D, D]
    out = np.zeros_like(X_poses)
    out[:, D, D] = 1.0
    if len(p) == 0:
        return out
    out[:, :D, D] = result.transform(p)
    out[:, :D, :D] = orthonormalize(result.jacobian(p) @ X_poses[:, :D, :D])
    return out
