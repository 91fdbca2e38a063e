"""SE(3) helpers shared by the skills: rotation vectors, exp(so(3)), the nearest rotation, and the pose servo twists.

Twists are ``[ω; v]`` (6,) in the TCP frame T (rad/s, m/s), Drake's ``SpatialVelocity`` order; poses are Drake
``RigidTransform`` (X_WT: the TCP T in the world W).
"""

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from leafsystems.common.checks import check_rotation

__all__ = ["rotation_vector", "exp_so3", "orthonormalize", "pose_servo_twist", "tracking_twist"]


def rotation_vector(R) -> np.ndarray:
    """Axis·angle (3,) of a rotation matrix (angle in [0, π]), via Drake's ``ToAngleAxis``."""
    aa = RotationMatrix(check_rotation("R", R)).ToAngleAxis()
    return aa.angle() * aa.axis()



def pose_servo_twist(X_WT: RigidTransform, X_WG: RigidTransform, gain: float, max_speed: float,
                     max_angular_speed: float) -> np.ndarray:
    """Twist [ω; v] (6,) in T moving the TCP toward the goal pose G: gain·(error), each part speed-limited.

    The position error is p_WG − p_WT, the orientation error the rotation vector of R_TG; both are expressed in T.
    """
    R_WT = X_WT.rotation().matrix()
    v_T = gain * (R_WT.T @ (X_WG.translation() - X_WT.translation()))
    w_T = gain * rotation_vector(R_WT.T @ X_WG.rotation().matrix())
    for part, vmax in ((v_T, max_speed), (w_T, max_angular_speed)):
        n = np.linalg.norm(part)
        if n > vmax:
            part *= vmax / n
    return np.concatenate([w_T, v_T])



def exp_so3(theta) -> np.ndarray:
    """exp([θ]×) (3, 3), Rodrigues' formula."""
    angle = float(np.linalg.norm(theta))
    if angle < 1e-15:
        return np.eye(3)
    k = np.asarray(theta) / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def orthonormalize(A: np.ndarray) -> np.ndarray:
    """orth(A) = U Vᵀ with A = U Σ Vᵀ, Eqs. (5.4)-(5.5), the nearest rotation (det +1 enforced).

    Parameters
    ----------
    A : (..., D, D) array.

    Returns
    -------
    (..., D, D) ndarray of rotations.
    """
    U, _, Vt = np.linalg.svd(A)
    det = np.linalg.det(U @ Vt)
    U[..., :, -1] *= np.where(det < 0, -1.0, 1.0)[..., None]
    return U @ Vt


def tracking_twist(X_WT: RigidTransform, X_WD: RigidTransform, V_WD: np.ndarray, gain: float, max_speed: float,
                   max_angular_speed: float) -> np.ndarray:
    """Twist [ω; v] (6,) in T tracking the desired pose D moving with spatial velocity V_WD = [ω; v] (6,), world.

    The feed-forward part is V_WD re-expressed in T (not limited: a trajectory is planned within the limits); the
    feedback part is :func:`pose_servo_twist` with ``gain`` (1/s) and the speed limits.
    """
    V_WD = np.asarray(V_WD, dtype=float)
    if V_WD.shape != (6,) or not np.all(np.isfinite(V_WD)):
        raise ValueError(f"V_WD must be a finite (6,) spatial velocity, got {V_WD!r}")
    R_TW = X_WT.rotation().matrix().T
    ff = np.concatenate([R_TW @ V_WD[:3], R_TW @ V_WD[3:]])
    return ff + pose_servo_twist(X_WT, X_WD, gain, max_speed, max_angular_speed)
