"""Wrench maths of the F/T sensor (plain numpy): moving a wrench's reference point, sensor frame → TCP frame (Eq. 3.1),
the tool's gravity wrench, and the gain of the first-order low-pass.

Wrenches are 6-vectors in Drake's ``SpatialForce`` order ``[τx, τy, τz, fx, fy, fz]`` (N·m, N).
"""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce

__all__ = ["shift_wrench", "wrench_sensor_to_tcp", "wrench_transform_to_tcp", "gravity_wrench",
           "gravity_wrench_matrix", "lowpass_gain"]


def shift_wrench(w_A: np.ndarray, p_AB_A: np.ndarray) -> np.ndarray:
    """Moves a wrench ``[τ; f]`` applied at point A to point B (same frame): τ_B = τ_A − p_AB × f."""
    w_A = np.asarray(w_A, float)
    return SpatialForce(w_A[:3], w_A[3:]).Shift(np.asarray(p_AB_A, float)).get_coeffs().copy()


def wrench_sensor_to_tcp(w_M_M: np.ndarray, X_MTcp: RigidTransform) -> np.ndarray:
    """Eq. (3.1): the wrench measured at the sensor (at Mo, in M) expressed at the TCP, in the TCP frame.

    F_Tcp = R_MTcpᵀ F_M,   τ_Tcp = R_MTcpᵀ (τ_M − p_MTcp × F_M).
    """
    w_Tcp_M = shift_wrench(w_M_M, X_MTcp.translation())
    R_TcpM = X_MTcp.rotation().inverse()
    return np.concatenate([R_TcpM @ w_Tcp_M[:3], R_TcpM @ w_Tcp_M[3:]])


def _skew(p) -> np.ndarray:
    """[p]×, the (3, 3) matrix with [p]× f = p × f."""
    x, y, z = np.asarray(p, float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def wrench_transform_to_tcp(X_MTcp: RigidTransform) -> np.ndarray:
    """The (6, 6) matrix T of Eq. (3.1) as a linear map, ``wrench_sensor_to_tcp(w, X_MTcp) == T @ w`` (to rounding):

        T = [[R_MTcpᵀ, −R_MTcpᵀ [p_MTcp]×], [0, R_MTcpᵀ]].
    """
    R_TcpM = X_MTcp.rotation().matrix().T
    T = np.zeros((6, 6))
    T[:3, :3] = T[3:, 3:] = R_TcpM
    T[:3, 3:] = -R_TcpM @ _skew(X_MTcp.translation())
    return T


def gravity_wrench(mass: float, p_MoMcm_M: np.ndarray, R_WM, g_W=(0.0, 0.0, -9.81)) -> np.ndarray:
    """The weight of a body of ``mass`` with COM at ``p_MoMcm_M``, as a wrench about Mo expressed in M."""
    f_M = mass * (R_WM.inverse() @ np.asarray(g_W, float))
    return np.concatenate([_skew(p_MoMcm_M) @ f_M, f_M])


def gravity_wrench_matrix(mass: float, p_MoMcm_M: np.ndarray) -> np.ndarray:
    """The (6, 3) matrix G = m [[p_MoMcm]×; I] with ``gravity_wrench(mass, p_MoMcm_M, R_WM, g_W) == G @ (R_WMᵀ g_W)``
    (to rounding): the weight wrench of a body rigidly attached to M as a linear function of gravity in M."""
    return mass * np.vstack([_skew(p_MoMcm_M), np.eye(3)])


def lowpass_gain(period: float, time_constant: float) -> float:
    """Gain a of the discrete first-order low-pass y ← y + a (u − y) (backward Euler of τ ẏ = u − y)."""
    return 1.0 if time_constant <= 0 else period / (time_constant + period)
