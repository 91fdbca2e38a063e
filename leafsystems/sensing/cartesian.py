"""Maths of the Cartesian / force-control interface (plain numpy): twist limits, the per-axis admittance of the force
mode, and the closed-form differential IK step (derived in the module docstring of
:mod:`leafsystems.sensing.cartesian_controller`).

Vectors are in Drake's order: twists ``[ωx ωy ωz vx vy vz]`` and wrenches ``[τx τy τz fx fy fz]``, in the TCP frame.
"""

import numpy as np

__all__ = ["clamp_twist", "admittance_twist", "joint_velocity_for_twist"]


def clamp_twist(V: np.ndarray, max_angular: float, max_linear: float) -> np.ndarray:
    """Scales the angular and linear parts of ``V`` (6,) down to the speed limits (directions kept)."""
    V = np.array(V, float)
    for sl, vmax in ((slice(0, 3), max_angular), (slice(3, 6), max_linear)):
        n = np.linalg.norm(V[sl])
        if n > vmax:
            V[sl] *= vmax / n
    return V



def admittance_twist(V_cmd, W_cmd, W_env, compliance) -> np.ndarray:
    """V = V_cmd + c ⊙ (W_cmd + W_env): the force-control mode (module docstring), all (6,) in the TCP frame."""
    return np.asarray(V_cmd, float) + np.asarray(compliance, float) * (np.asarray(W_cmd, float)
                                                                        + np.asarray(W_env, float))



def joint_velocity_for_twist(J: np.ndarray, V: np.ndarray, q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray,
                             v_max: np.ndarray, dt: float, damping: float = 1e-4) -> tuple[np.ndarray, float]:
    """q̇ = α J⁺ V with the largest α ∈ [0, 1] keeping |q̇| ≤ v_max and q + q̇ dt within [q_lower, q_upper].

    Parameters
    ----------
    J : (6, n) spatial-velocity Jacobian of the TCP (world frame).  V : (6,) desired TCP twist (world frame).
    q, q_lower, q_upper, v_max : (n,).  dt : integration step (s).

    Returns
    -------
    (qdot (n,), alpha).  J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (λ = ``damping``), i.e. J⁻¹ away from singularities.
    """
    qdot = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), V)
    alpha = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.abs(qdot)
        lim = np.where(speed > v_max, v_max / speed, 1.0)
        alpha = min(alpha, float(np.min(lim)))
        step = qdot * dt
        room = np.where(step > 0, (q_upper - q) / step, np.where(step < 0, (q_lower - q) / step, np.inf))
        alpha = min(alpha, float(np.min(np.clip(room, 0.0, np.inf))))
    alpha = max(alpha, 0.0)
    return alpha * qdot, alpha
