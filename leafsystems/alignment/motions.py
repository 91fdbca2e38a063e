"""The motions of the alignment skill (Ch. 2, Fig. 2.5) as plain numpy on poses: the press wrench, the tilt sweep and
search rates, the compliant tilt hold, the estimated hole in the world, the compensated and backed-off TCP poses,
the insertion depth and the press re-aim.

Frames (as :mod:`leafsystems.alignment.contact_model`): T is the TCP frame (origin O_P at the peg's end-face centre, z_T
out of the peg, into the hole); the peg frame P has z^P = −z_T and x^P the direction of the lateral force the hole puts
on the peg, at azimuth ψ in T (x^P = [cosψ, sinψ, 0]_T, y^P = [sinψ, −cosψ, 0]_T).  The hole frame H has its origin O_H
on the bore's rim circle (``chamfer`` below the top face) and z^H along the bore axis, out of the hole.
"""

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from leafsystems.alignment.contact_model import PegHole, hole_pose_in_tcp
from leafsystems.common.checks import check_rotation, check_scalar, check_vector
from leafsystems.common.se3 import exp_so3, rotation_vector

__all__ = ["press_wrench_command", "lateral_force_azimuth", "tilt_sweep_rate", "tilt_search_rate", "tilt_hold_twist",
           "hole_in_world", "aligned_tcp_pose", "backoff_pose", "insertion_depth", "reaim_azimuth"]


def press_wrench_command(psi: float, lateral: float, axial: float) -> np.ndarray:
    """Wrench the tool exerts on the hole for the press (Fig. 2.7), in T, [τ; f] (6,).

    The peg is pushed along −x^P with ``lateral`` N and along −z^P (= +z_T) with ``axial`` N, so at equilibrium the
    F/T reads f = lateral·x^P − axial·z_T, i.e. the model's F_x = lateral, F_z = axial.
    """
    psi = check_scalar("psi", psi)
    f = np.array([-lateral * np.cos(psi), -lateral * np.sin(psi), axial], dtype=float)
    if not np.all(np.isfinite(f)):
        raise ValueError(f"lateral and axial must be finite forces, got {lateral!r}, {axial!r}")
    return np.concatenate([np.zeros(3), f])



def lateral_force_azimuth(wrench_tcp) -> float:
    """ψ = atan2(f_y, f_x) of a TCP wrench [τ; f] (6,): the azimuth of x^P (as ``planar_wrench_from_tcp``)."""
    w = check_vector("wrench_tcp", wrench_tcp, 6)
    return float(np.arctan2(w[4], w[3]))



def tilt_sweep_rate(psi: float, rate: float) -> np.ndarray:
    """Angular velocity ω_T (3,) in T that tilts the peg *away* from the hole axis at ``rate`` rad/s.

    The hole axis leans towards +x^P (z^H = [sinα, 0, cosα] in P, R_PH = R_y(α)); turning the peg by R_y(−δ) in P
    gives z^P·z^H = cos(α + δ), so ω_P = −δ̇ y^P and ω_T = −δ̇ [sinψ, −cosψ, 0].
    """
    psi = check_scalar("psi", psi)
    return -check_scalar("rate", rate) * np.array([np.sin(psi), -np.cos(psi), 0.0])



def tilt_search_rate(psi: float, t: float, amplitude: float, frequency: float) -> np.ndarray:
    """ω_T (3,) of the jam tilt search θ(t) = A·sin(2πft) about y^P = [sinψ, −cosψ, 0]_T: θ̇ = 2πfA·cos(2πft).

    θ > 0 turns the peg as :func:`tilt_sweep_rate` does (away from the estimated hole axis).
    """
    rate = 2 * np.pi * frequency * amplitude * np.cos(2 * np.pi * frequency * check_scalar("t", t))
    return tilt_sweep_rate(psi, rate)



def tilt_hold_twist(R_WT, R_WT_goal, stiffness: float, compliance: float) -> np.ndarray:
    """Rotational twist command (3,) in T realising a compliant hold of ``R_WT_goal`` with ``stiffness`` N·m/rad.

    With the rotational axes in force mode (compliance c, W_cmd = 0), ω = ω_cmd + c·τ_env; ω_cmd = c·K·θ (θ the
    rotation vector from the current to the goal orientation, in T) makes the equilibrium τ_env = −K·θ: a torsional
    spring K about the TCP, through which the contact moments act freely.
    """
    R = check_rotation("R_WT", R_WT)
    theta_T = rotation_vector(R.T @ check_rotation("R_WT_goal", R_WT_goal))
    return check_scalar("compliance", compliance) * check_scalar("stiffness", stiffness) * theta_T



def hole_in_world(X_WT: RigidTransform, alpha: float, psi: float, g: PegHole):
    """Hole centre O_H and axis z^H in W from the estimate (α̂, ψ̂) and the TCP pose of the same instant.

    p_WH = X_WT · p_TH and z^H_W = R_WT · R_TH[:, 2] with (R_TH, p_TH) of ``contact_model.hole_pose_in_tcp``
    (Eqs. 2.13, 2.30–2.32 turned to 3-D by the azimuth).

    Returns
    -------
    p_WH : ndarray, shape (3,)
    z_WH : ndarray, shape (3,)
        Unit vector pointing out of the hole.
    """
    R_TH, p_TH = hole_pose_in_tcp(alpha, psi, g)
    R_WT = X_WT.rotation().matrix()
    return X_WT.translation() + R_WT @ p_TH, R_WT @ R_TH[:, 2]



def aligned_tcp_pose(R_WT, p_WH, z_WH, height: float) -> RigidTransform:
    """The compensated TCP pose of Fig. 2.5: peg axis on the hole axis, end face ``height`` above O_H.

    The orientation is the smallest rotation that takes z_T (the peg's pointing direction) onto −z^H applied to the
    current R_WT (so the spin about the peg axis is kept); the position is p_WH + height·z^H.

    Parameters
    ----------
    R_WT : array_like, shape (3, 3)
        Current TCP orientation.
    p_WH, z_WH : array_like, shape (3,)
        Hole centre and axis (out of the hole) in W; z_WH is normalised here.
    height : float
        m along z^H above O_H.
    """
    R = check_rotation("R_WT", R_WT)
    p = check_vector("p_WH", p_WH)
    z = check_vector("z_WH", z_WH)
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise ValueError(f"z_WH must be a non-zero direction, got {z_WH!r}")
    z = z / nz
    a, b = R[:, 2], -z
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-12 and c < 0:
        raise ValueError("the TCP points straight out of the hole (z_T = z^H): no unique smallest rotation")
    R_align = exp_so3(axis / s * np.arctan2(s, c)) if s >= 1e-12 else np.eye(3)
    return RigidTransform(RotationMatrix(R_align @ R), p + check_scalar("height", height) * z)



def backoff_pose(X_WT: RigidTransform, distance: float) -> RigidTransform:
    """The TCP pose ``distance`` m back along the peg axis (−z_T), orientation kept: X_WT · [0, 0, −d]."""
    return X_WT @ RigidTransform([0.0, 0.0, -check_scalar("distance", distance)])



def insertion_depth(p_WT, p_Wtop, z_WH) -> float:
    """Depth of the end face below the hole's top-face centre along the axis: (p_top − p_WT)·ẑ^H, m."""
    z = check_vector("z_WH", z_WH)
    return float((check_vector("p_Wtop", p_Wtop) - check_vector("p_WT", p_WT)) @ (z / np.linalg.norm(z)))



def reaim_azimuth(psi: float, press_error: float, gain: float, psi_center: float | None = None,
                  max_offset: float = np.pi) -> float:
    """ψ − k·e wrapped to (−π, π]: the press re-aimed against the press error e (``press_azimuth_error``).

    With ``psi_center``, the result is clamped to within ``max_offset`` rad of it (wrapped difference): a press
    error that is not an aiming error (e.g. from the corner-on-edge contact normals at the chamfer–bore junction)
    otherwise drives ψ away without bound (measured: ``docs/notes/alignment.md``).
    """
    out = check_scalar("psi", psi) - check_scalar("gain", gain) * check_scalar("press_error", press_error)
    if psi_center is not None:
        c = check_scalar("psi_center", psi_center)
        d = np.arctan2(np.sin(out - c), np.cos(out - c))
        out = c + np.clip(d, -abs(max_offset), abs(max_offset))
    return float(np.arctan2(np.sin(out), np.cos(out)))
