"""Maths of the Cartesian / force-control interface (plain numpy): twist limits, the per-axis admittance of the force
mode, and the closed-form differential IK step (derived in the module docstring of
:mod:`leafsystems.sensing.cartesian_controller`).

Vectors are in Drake's order: twists ``[ωx ωy ωz vx vy vz]`` and wrenches ``[τx τy τz fx fy fz]``, in the TCP frame.

These run once per controller period, on 6-vectors: they call LAPACK directly and do the per-joint limit arithmetic
on Python floats, because numpy's per-call overhead (``np.linalg.solve``'s checks, ``np.errstate``) outweighs the
arithmetic at this size.
"""

import math

import numpy as np
from scipy.linalg.lapack import dgesv

__all__ = ["clamp_twist", "admittance_twist", "twist_command", "joint_velocity_for_twist", "step_limit",
           "damped_pinv_solve"]


def clamp_twist(V: np.ndarray, max_angular: float, max_linear: float) -> np.ndarray:
    """Scales the angular and linear parts of ``V`` (6,) down to the speed limits (directions kept); returns a copy."""
    V = np.array(V, float)
    w0, w1, w2, v0, v1, v2 = V.tolist()
    n = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # np.linalg.norm(V[:3]), to rounding
    if n > max_angular:
        V[:3] *= max_angular / n
    n = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if n > max_linear:
        V[3:] *= max_linear / n
    return V


def admittance_twist(V_cmd, W_cmd, W_env, compliance) -> np.ndarray:
    """V = V_cmd + c ⊙ (W_cmd + W_env): the force-control mode (module docstring), all (6,) in the TCP frame."""
    return np.asarray(V_cmd, float) + np.asarray(compliance, float) * (np.asarray(W_cmd, float)
                                                                        + np.asarray(W_env, float))


def twist_command(V_cmd, W_cmd, W_env, compliance, max_angular: float, max_linear: float) -> list[float]:
    """``clamp_twist(admittance_twist(V_cmd, W_cmd, W_env, compliance), max_angular, max_linear)`` on sequences of 6
    Python floats (the same operations, so the same values to rounding); returns a list of 6 floats."""
    w0, w1, w2, v0, v1, v2 = [v + c * (a + b) for v, c, a, b in zip(V_cmd, compliance, W_cmd, W_env)]
    n = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if n > max_angular:
        s = max_angular / n
        w0, w1, w2 = w0 * s, w1 * s, w2 * s
    n = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if n > max_linear:
        s = max_linear / n
        v0, v1, v2 = v0 * s, v1 * s, v2 * s
    return [w0, w1, w2, v0, v1, v2]


def step_limit(qdot, q, q_lower, q_upper, v_max, dt: float) -> float:
    """The largest α ∈ [0, 1] with |α q̇| ≤ v_max and q + α q̇ dt within [q_lower, q_upper] (a q outside its limits
    and moving further out gives 0).  All arguments are sequences of floats of one length (n,)."""
    alpha = 1.0
    for s, qi, lo, hi, vm in zip(qdot, q, q_lower, q_upper, v_max):
        a = s if s >= 0.0 else -s
        if a > vm and vm / a < alpha:
            alpha = vm / a
        step = s * dt
        if step > 0.0:
            room = (hi - qi) / step
        elif step < 0.0:
            room = (lo - qi) / step
        else:
            continue
        if room < alpha:
            alpha = room if room > 0.0 else 0.0
    return alpha


def damped_pinv_solve(J: np.ndarray, V: np.ndarray, damping_matrix: np.ndarray) -> np.ndarray:
    """J⁺ V = Jᵀ (J Jᵀ + λ² I)⁻¹ V for J (m, n), V (m,) and ``damping_matrix`` = λ² I (m, m) (LU solve, as
    ``np.linalg.solve``; LinAlgError if J Jᵀ + λ² I is singular)."""
    A = J @ J.T
    A += damping_matrix
    _, _, x, info = dgesv(A, V, overwrite_a=True)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return J.T @ x


def joint_velocity_for_twist(J: np.ndarray, V: np.ndarray, q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray,
                             v_max: np.ndarray, dt: float, damping: float = 1e-4) -> tuple[np.ndarray, float]:
    """q̇ = α J⁺ V with the largest α ∈ [0, 1] keeping |q̇| ≤ v_max and q + q̇ dt within [q_lower, q_upper].

    Parameters
    ----------
    J : (6, n) spatial-velocity Jacobian of the TCP.  V : (6,) desired TCP twist, expressed in J's expressed-in frame
    (the world frame in :class:`~leafsystems.sensing.cartesian_controller.CartesianController`).
    q, q_lower, q_upper, v_max : (n,).  dt : integration step (s).

    Returns
    -------
    (qdot (n,), alpha).  J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (λ = ``damping``), i.e. J⁻¹ away from singularities.
    """
    J = np.asarray(J, float)
    qdot = damped_pinv_solve(J, np.asarray(V, float), damping**2 * np.eye(J.shape[0]))
    alpha = step_limit(qdot.tolist(), np.asarray(q, float).tolist(), np.asarray(q_lower, float).tolist(),
                       np.asarray(q_upper, float).tolist(), np.asarray(v_max, float).tolist(), dt)
    return alpha * qdot, alpha
