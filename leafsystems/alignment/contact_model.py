"""Three-point contact of a tilted peg in a round hole: the misalignment model of Ch. 2 (Eqs. 2.1–2.34).

Conventions (the dissertation's Fig. 2.3 and 2.4, re-derived in ``docs/derivations/contact_model.md``):

- Peg frame P: origin O_P at the centre of the peg's end face, z^P along the peg axis pointing *into the peg* (away
  from the hole), x^P chosen so the hole is symmetric about the x^P–z^P plane, with the side contact P_c on the −x^P
  side (Eq. 2.14).  The station's TCP frame T has z out of the peg, z_T = −z^P: see :func:`planar_wrench_from_tcp`.
- Hole frame H: origin O_H at the centre of the bore's top edge (the circle of radius R on which all three contacts
  lie; with a chamfer it is the circle where the chamfer meets the bore, ``chamfer`` below the top face), z^H along
  the bore axis pointing out of the hole, y^H ∥ y^P.  The pose of P in H is Eq. (2.13): R_HP = R_y(−α) and
  p_HP = [ΔO_x^H, 0, ΔO_z^H].
- Forces: (F_x, F_z, M_y) is the resultant of the contact forces *applied to the peg by the hole*, about O_P,
  expressed in P.  Pressing the peg along −x^P and −z^P gives F_x, F_z > 0.

Tilt estimators (:func:`estimate_tilt`): ``method="exact"``, the unique root of (2.28) with R ≠ r; ``"closed_form"``,
(2.29) as printed; ``"rim3d"`` (beyond the dissertation, :func:`rim3d_moment`), the exact 3-D contact points with the
end-face normals of the two crossing rims (:func:`rim_contact_normals`).  Also beyond it: the end-face contacts'
lateral-to-axial force ratio κ (:func:`end_face_force_ratio`, :func:`estimate_tilt_end_face`,
:func:`fit_end_face_ratio`).  The planar model is the default; why, and what the station measured with each model:
``docs/notes/alignment.md``.

Printed equations (derivation of each remark: ``docs/derivations/contact_model.md``):

- (2.13) as printed is called the map from hole to peg coordinates; it maps peg to hole coordinates (P in H).
- (2.29) as printed puts R = r in the geometry of (2.28); ``method="exact"`` solves (2.28) without that approximation.
- Fig. 2.3's friction directions model fully mobilised friction under loading: with F_z − μF_x ≤ 0 there is no
  three-point solution (F_e ≤ 0), for a 30 N / 10 N press every μ ≥ 1/3.

Everything is vectorised: array arguments broadcast against each other.  Pure functions raise ``ValueError`` on bad
input or outside three-point contact; :func:`estimate_tilt_flagged` is the variant for vectorised and run-time use that
returns a validity mask instead of raising.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PegHole", "three_point_geometry", "three_point_wrench", "contact_forces", "estimate_tilt",
    "estimate_tilt_flagged", "rim_contact_normals", "rim3d_moment", "hole_offset_in_peg", "fit_friction",
    "chamfer_capture", "three_point_possible", "position_error_bound", "tilt_error_bound", "errors_within_bounds",
    "planar_wrench_from_tcp", "press_azimuth_error", "hole_pose_in_tcp", "misalignment_from_tcp_wrench",
    "closed_form_error", "end_face_force_ratio", "estimate_tilt_end_face", "fit_end_face_ratio", "end_face_ratio_at",
]

METHODS = ("exact", "closed_form", "rim3d")
_RIM3D_GRID = 257  # tilts scanned for the increasing root of the rim3d moment
_RIM3D_MAX_TILT = np.radians(45.0)  # upper end of the rim3d search (see _rim3d_root)
_BISECTION_STEPS = 64  # the interval (α_min, π/2) is < 1.6 rad wide: 2⁻⁶⁴ · 1.6 is below double resolution


@dataclass(frozen=True)
class PegHole:
    """Peg and hole dimensions in metres (Table 2.1: Ø25.400 H7 hole, Ø25.370 h7 peg, 1 mm chamfer).

    Parameters
    ----------
    hole_radius : float
        R, radius of the bore.
    peg_radius : float
        r < R, radius of the peg.
    chamfer : float
        w ≥ 0, chamfer width at the hole's mouth (Eq. 2.1).
    """

    hole_radius: float = 0.0127
    peg_radius: float = 0.012685
    chamfer: float = 0.001

    def __post_init__(self):
        for name in ("hole_radius", "peg_radius", "chamfer"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0 or (v == 0 and name != "chamfer"):
                raise ValueError(f"PegHole.{name} must be a finite positive length in metres, got {v!r}")
        if not self.peg_radius < self.hole_radius:
            raise ValueError(f"PegHole.peg_radius ({self.peg_radius}) must be smaller than hole_radius "
                             f"({self.hole_radius}): the peg must fit the hole")

    @property
    def clearance(self) -> float:
        """Radial clearance R − r in metres."""
        return self.hole_radius - self.peg_radius

    @property
    def alpha_min(self) -> float:
        """acos(r/R) in rad (Eq. 2.3), computed as 2·asin(√((R − r)/2R)) to keep precision at µm clearances."""
        return 2.0 * np.arcsin(np.sqrt(self.clearance / (2.0 * self.hole_radius)))


# ---------------------------------------------------------------------------------------------------------------
# Input checks


def _finite(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return a


def _check_mu(mu) -> np.ndarray:
    m = _finite("mu", mu)
    if np.any(m < 0) or np.any(m >= 1):
        raise ValueError(f"mu must lie in [0, 1) (the model divides by 1 − μ²), got {mu!r}")
    return m


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def _check_three_point_alpha(alpha, g: PegHole) -> np.ndarray:
    a = _finite("alpha", alpha)
    if np.any(a <= g.alpha_min) or np.any(a >= np.pi / 2):
        raise ValueError(f"alpha must lie in (acos(r/R), π/2) = ({g.alpha_min:.6g}, {np.pi / 2:.6g}) rad for "
                         f"three-point contact (Eq. 2.3), got {alpha!r}")
    return a


# ---------------------------------------------------------------------------------------------------------------
# Geometry and statics


def _geometry(a: np.ndarray, g: PegHole):
    """(s, c, R − r·c, G) with G = r·cos²α − 2R·cosα + r, in forms that keep precision when R − r ≪ R."""
    r = g.peg_radius
    s, c = np.sin(a), np.cos(a)
    one_minus_c = 2.0 * np.sin(a / 2) ** 2
    R_minus_rc = g.clearance + r * one_minus_c
    G = r * one_minus_c ** 2 - 2.0 * g.clearance * c
    return s, c, R_minus_rc, G


def three_point_geometry(alpha, g: PegHole):
    """h(α) and β(α) of the three-point contact, Eqs. (2.23)–(2.24).

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    g : PegHole

    Returns
    -------
    h : ndarray, shape (...)
        Height of P_c above the end face along z^P, m: 2(R − r cosα)/sinα (Eq. 2.23).
    beta : ndarray, shape (...)
        Angle between O_P→P_e1 and y^P, rad: asin((r cos²α − 2R cosα + r)/(r sin²α)) (Eq. 2.24); −π/2 at
        α = acos(r/R) (the two end-face contacts merge: two-point contact), → π/2 as α → π/2.
    """
    a = _check_three_point_alpha(alpha, g)
    s, _, R_minus_rc, G = _geometry(a, g)
    return 2.0 * R_minus_rc / s, np.arcsin(np.clip(G / (g.peg_radius * s * s), -1.0, 1.0))


def three_point_wrench(alpha, g: PegHole, mu, F_c, F_e):
    """Resultant wrench of the three contact forces on the peg at O_P in P, Eqs. (2.6)–(2.8).

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    g : PegHole
    mu : array_like, shape (...)
        Coulomb friction coefficient in [0, 1).
    F_c, F_e : array_like, shape (...)
        Normal force at the side contact P_c (along +x^P) and at *each* end-face contact P_e1, P_e2 (along +z^P), N ≥ 0.

    Returns
    -------
    F_x, F_z, M_y : ndarray, shape (...)
        N, N, N·m: F_x = F_c + 2μF_e, F_z = μF_c + 2F_e, M_y = F_c·h + μF_c·r + 2F_e·r·sinβ.
    """
    a = _check_three_point_alpha(alpha, g)
    m = _check_mu(mu)
    Fc, Fe = _finite("F_c", F_c), _finite("F_e", F_e)
    if np.any(Fc < 0) or np.any(Fe < 0):
        raise ValueError(f"F_c and F_e are normal-force magnitudes and must be ≥ 0, got F_c={F_c!r}, F_e={F_e!r}")
    s, _, R_minus_rc, G = _geometry(a, g)
    h = 2.0 * R_minus_rc / s
    r_sin_beta = G / (s * s)
    out = (Fc + 2 * m * Fe, m * Fc + 2 * Fe, Fc * h + m * Fc * g.peg_radius + 2 * Fe * r_sin_beta)
    return tuple(np.array(v) for v in np.broadcast_arrays(*out))


def contact_forces(F_x, F_z, mu):
    """Normal forces from the measured resultant, Eqs. (2.9)–(2.10).

    Returns
    -------
    F_c, F_e : ndarray, shape (...)
        (F_x − μF_z)/(1 − μ²) and (F_z − μF_x)/(2(1 − μ²)) in N.  Negative values mean the forces are not those of
        a three-point contact with fully mobilised friction.
    """
    Fx, Fz, m = _finite("F_x", F_x), _finite("F_z", F_z), _check_mu(mu)
    d = 1.0 - m * m
    return (Fx - m * Fz) / d, (Fz - m * Fx) / (2.0 * d)


# ---------------------------------------------------------------------------------------------------------------
# Tilt estimation


def _moment_residual(a, g, mu, A, B, My):
    """(1 − μ²)·(M_y,model(α) − M_y) with A = F_z − μF_x, B = F_x − μF_z: Eq. (2.11), strictly increasing in α on
    (acos(r/R), π/2) when A, B ≥ 0 (dh/dα = 2(r − R cosα)/sin²α and d(r sinβ)/dα = 2(R + R cos²α − 2r cosα)/sin³α
    are both positive there)."""
    s, _, R_minus_rc, G = _geometry(a, g)
    return B * (2.0 * R_minus_rc / s + mu * g.peg_radius) + A * G / (s * s) - (1.0 - mu * mu) * My


def _exact_root(A, B, My, g, mu, clip: bool):
    """Vectorised bisection for the root of Eq. (2.28) on (acos(r/R), π/2).

    Returns (alpha, bracketed).  Where the residual does not change sign over the interval, alpha is the nearer end
    if ``clip`` (a continuous extension, used by the friction fit) and NaN otherwise.
    """
    lo = np.full(np.broadcast(A, B, My, mu).shape, g.alpha_min)
    hi = np.full_like(lo, np.pi / 2)
    f_lo = _moment_residual(lo, g, mu, A, B, My)
    f_hi = _moment_residual(hi, g, mu, A, B, My)
    bracketed = (f_lo <= 0) & (f_hi >= 0)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        up = _moment_residual(mid, g, mu, A, B, My) > 0
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    alpha = 0.5 * (lo + hi)
    if clip:
        alpha = np.where(bracketed, alpha, np.where(f_lo > 0, g.alpha_min, np.pi / 2))
    else:
        alpha = np.where(bracketed, alpha, np.nan)
    return alpha, bracketed


def _closed_form(Fx, Fz, My, g, mu):
    """Eq. (2.29) literally; NaN where F_z − μF_x = 0 or the discriminant is negative."""
    r = g.peg_radius
    A, B = Fz - mu * Fx, Fx - mu * Fz
    C = (r * Fz - My) * mu ** 2 - r * Fx * mu + My
    disc = r ** 2 * B ** 2 + r * A * C
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = 2.0 * np.arctan(-B / A + np.sqrt(disc) / (r * A))
    return np.where((A != 0) & (disc >= 0), alpha, np.nan)


def estimate_tilt_flagged(F_x, F_z, M_y, g: PegHole, mu, method: str = "exact", rel_tol: float = 1e-9,
                          rim_elevation=None):
    """Tilt from the measured wrench, with a validity mask instead of exceptions (for arrays and running systems).

    Parameters
    ----------
    F_x, F_z, M_y : array_like, shape (...)
        Resultant on the peg at O_P in P (N, N, N·m); non-finite entries are reported invalid.
    g : PegHole
    mu : array_like, shape (...)
        Friction coefficient in [0, 1) (validated: a bad μ is a programming error and raises).
    method : {"exact", "closed_form", "rim3d"}
        ``"exact"``: the unique root of Eq. (2.28) on (acos(r/R), π/2), no R ≈ r approximation.
        ``"closed_form"``: Eq. (2.29) as printed (R ≈ r).
        ``"rim3d"``: the root of :func:`rim3d_moment` (3-D contact normals at P_e) on its main increasing branch,
        searched up to 45° (not meant for tilts below ≈ 8°, see ``_rim3d_root``).
    rel_tol : float
        F_z − μF_x and (planar methods) F_x − μF_z must exceed ``rel_tol·(|F_x| + |F_z|)`` (both normal forces
        positive).
    rim_elevation : float or None
        For ``"rim3d"``: the end-face contact normals, as :func:`rim_contact_normals`.

    Returns
    -------
    alpha : ndarray, shape (...)
        Estimated tilt in rad; NaN where the method yields no number (no root of (2.28) in the three-point range,
        negative discriminant or F_z = μF_x in (2.29), no rim3d root, non-finite input).  The closed form may
        return a number outside (acos(r/R), π/2): it is kept (so its error can be plotted) but flagged invalid.
    valid : ndarray of bool, shape (...)
        True where the wrench is that of a three-point contact for this model: finite input, F_c > 0, F_e > 0 and
        alpha in (acos(r/R), π/2) (for (2.29), whose value can lie outside).
    """
    _check_method(method)
    _check_elevation(rim_elevation)
    m = _check_mu(mu)
    Fx, Fz, My = (np.asarray(v, dtype=float) for v in (F_x, F_z, M_y))
    Fx, Fz, My, m = np.broadcast_arrays(Fx, Fz, My, m)
    finite = np.isfinite(Fx) & np.isfinite(Fz) & np.isfinite(My)
    Fx, Fz, My = (np.where(finite, v, 0.0) for v in (Fx, Fz, My))
    A, B = Fz - m * Fx, Fx - m * Fz
    tol = rel_tol * (np.abs(Fx) + np.abs(Fz))
    # F_e > 0 needs F_z − μF_x > 0 in every model; F_c > 0 is F_x − μF_z > 0 in the planar ones (rim3d: NaN if not)
    forces_ok = finite & (A > tol) & ((B > tol) | (method == "rim3d"))
    if method == "exact":
        alpha, _ = _exact_root(A, B, My, g, m, clip=False)
    elif method == "closed_form":
        alpha = _closed_form(Fx, Fz, My, g, m)
    else:
        alpha = _rim3d_root(Fx, Fz, My, g, m, rim_elevation)
    alpha = np.where(finite, alpha, np.nan)
    with np.errstate(invalid="ignore"):
        valid = forces_ok & (alpha > g.alpha_min) & (alpha < np.pi / 2)
    return alpha, valid


def estimate_tilt(F_x, F_z, M_y, g: PegHole, mu, method: str = "exact", rim_elevation=None):
    """Tilt α̂ of the peg against the hole from the measured wrench, Eq. (2.28) or (2.29) (or the rim3d model).

    Parameters and methods as :func:`estimate_tilt_flagged`.

    Returns
    -------
    alpha : ndarray, shape (...)
        Tilt in rad.

    Raises
    ------
    ValueError
        If an input is not finite, or any entry is not a three-point contact for the model (F_z − μF_x or
        F_x − μF_z not positive, no root in (acos(r/R), π/2), negative discriminant of (2.29)); the message counts
        the entries and names the first.
    """
    for name, v in (("F_x", F_x), ("F_z", F_z), ("M_y", M_y)):
        _finite(name, v)
    alpha, valid = estimate_tilt_flagged(F_x, F_z, M_y, g, mu, method, rim_elevation=rim_elevation)
    if not np.all(valid):
        bad = np.argwhere(~np.atleast_1d(valid))
        Fx, Fz, My, m = (np.atleast_1d(np.broadcast_arrays(F_x, F_z, M_y, np.asarray(mu, float))[i])
                         for i in range(4))
        i = tuple(bad[0])
        raise ValueError(
            f"{len(bad)} wrench(es) are not a three-point contact for the {method!r} model (Eq. 2.28/2.29), e.g. "
            f"F_x={Fx[i]:.6g} N, F_z={Fz[i]:.6g} N, M_y={My[i]:.6g} N·m, mu={m[i]:.6g} "
            f"(F_z − μF_x = {Fz[i] - m[i] * Fx[i]:.3g}, estimate {np.atleast_1d(alpha)[i]!r} rad)")
    return alpha


# ---------------------------------------------------------------------------------------------------------------
# 3-D rim contact: the contact normals at P_e1, P_e2 (beyond the dissertation)


def _rim_frames(a, g: PegHole, elevation=None):
    """(h, sinβ, n_e1) for tilts a: n_e1 the unit contact normal at P_e1 in P (see :func:`rim_contact_normals`)."""
    R, r = g.hole_radius, g.peg_radius
    s, c, R_minus_rc, G = _geometry(a, g)
    sb = np.clip(G / (r * s * s), -1.0, 1.0)
    cb = np.sqrt(1.0 - sb * sb)
    sbp = (R_minus_rc - r * c * sb) / R  # (2.21), x: R sinβ' = ΔO_x^H − r sinβ cosα
    cbp = r * cb / R  # (2.21), y: R cosβ' = r cosβ
    zero = np.zeros_like(sb)
    if elevation is None:
        t1 = np.stack([cb, -sb, zero], axis=-1)  # tangent of the peg's end-face rim at P_e1
        t2 = np.stack([c * cbp, sbp, -s * cbp], axis=-1)  # tangent of the bore's rim at P_e1, R_PH·[cosβ', sinβ', 0]
        n = np.cross(t1, t2)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        inward = np.stack([sb, cb, zero], axis=-1)  # towards the peg axis from P_e1
        n *= np.sign(np.sum(n * inward, axis=-1))[..., None]
    else:
        # cosγ·(inward radial of the bore at P_e1) + sinγ·z^H, then R_PH = R_y(α)
        nx_H, ny_H, nz_H = -np.cos(elevation) * sbp, np.cos(elevation) * cbp, np.sin(elevation) + zero
        n = np.stack([c * nx_H + s * nz_H, ny_H, -s * nx_H + c * nz_H], axis=-1)
    return 2.0 * R_minus_rc / s, sb, n


def _check_elevation(rim_elevation):
    if rim_elevation is not None and not (np.isfinite(rim_elevation) and 0 <= rim_elevation <= np.pi / 2):
        raise ValueError(f"rim_elevation must be None (edge–edge normals) or an angle in [0, π/2] rad, "
                         f"got {rim_elevation!r}")


def rim_contact_normals(alpha, g: PegHole, rim_elevation=None):
    """End-face contact P_e1 and its contact normal from the 3-D geometry of the two crossing rims, in P.

    The end-face rim of the peg (circle of radius r in z^P = 0) crosses the bore's rim (circle of radius R in
    z^H = 0) at P_e1, P_e2 (Eqs. 2.15–2.22 are exact in 3-D).  Two sharp edges that cross touch along their
    common perpendicular, so the normal is n = t1 × t2 (t1: peg-rim tangent [cosβ, −sinβ, 0]; t2: bore-rim tangent
    R_PH·[cosβ', sinβ', 0]), signed to push the peg towards its axis — nearly horizontal, unlike the planar model's
    n = z^P, and undefined at α → acos(r/R) where the rims become tangent (t1 ∥ t2).  P_e2 and its normal are the
    mirror images in y^P.  Derivation: ``docs/derivations/contact_model.md``.

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    g : PegHole
    rim_elevation : float or None
        None: the edge–edge normal above.  An angle γ (rad): the normal n = cosγ·(inward radial of the bore) +
        sinγ·z^H instead — still normal to the bore's rim, at elevation γ above its plane (a rounded bore edge,
        or a contact query that reports such normals, as Drake's point contact does: ``docs/notes/alignment.md``).

    Returns
    -------
    p_e1 : ndarray, shape (..., 3)
        [−r sinβ, −r cosβ, 0] (Eq. 2.15), m.
    n_e1 : ndarray, shape (..., 3)
        Unit normal of the force on the peg at P_e1.
    """
    a = _check_three_point_alpha(alpha, g)
    _check_elevation(rim_elevation)
    _, sb, n = _rim_frames(a, g, rim_elevation)
    r = g.peg_radius
    return np.stack([-r * sb, -r * np.sqrt(1 - sb * sb), np.zeros_like(sb)], axis=-1), n


def _rim3d(a, g, mu, Fx, Fz, elevation=None):
    """(M_y, F_c, F_e) of the rim3d model; NaN where its normal forces are not positive."""
    h, sb, n = _rim_frames(a, g, elevation)
    u = np.stack(np.broadcast_arrays(Fx, np.zeros_like(Fx), Fz), axis=-1)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    ut = u - np.sum(u * n, axis=-1, keepdims=True) * n
    f = ut / np.linalg.norm(ut, axis=-1, keepdims=True)  # friction on the peg opposes a slip along −u
    kx = n[..., 0] + mu * f[..., 0]
    kz = n[..., 2] + mu * f[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        Fe = (Fz - mu * Fx) / (2.0 * (kz - mu * kx))
        Fc = Fx - 2.0 * Fe * kx
        My = Fc * (h + mu * g.peg_radius) + 2.0 * Fe * g.peg_radius * sb * kz
    ok = (kz - mu * kx > 0) & (Fe > 0) & (Fc > 0)
    return np.where(ok, My, np.nan), np.where(ok, Fc, np.nan), np.where(ok, Fe, np.nan)


def rim3d_moment(alpha, g: PegHole, mu, F_x, F_z, rim_elevation=None):
    """M_y of a three-point contact with the 3-D rim normals, for a press that balances (F_x, F_z).

    The planar statics (2.6)–(2.8) with the end-face forces along the normals of :func:`rim_contact_normals`
    (edge–edge, or at ``rim_elevation``) instead of z^P.  Friction is fully mobilised as in Fig. 2.3: μF_c along +z^P at
    P_c (whose normal x^P is exact: the bore's rim against the peg's side), and at P_e along the projection of the
    press direction u = [F_x, 0, F_z]/|F| onto the contact's tangent plane (the peg slips along −u while it is
    pushed into the wedge; in the planar model any such u gives +x^P).  With k = n_e1 + μ f_e1 (x and z parts)::

        F_x = F_c + 2F_e k_x,   F_z = μF_c + 2F_e k_z,   M_y = F_c (h + μr) + 2F_e r sinβ k_z

    (the moment of the rim forces about y^P is r sinβ times their z^P force because P_e lie in z^P = 0; their y^P
    components, M_x and M_z cancel between P_e1 and P_e2).  With k = (μ, 1) this is (2.6)–(2.11) exactly.

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    g : PegHole
    mu : array_like, shape (...)
        Friction coefficient in [0, 1).
    F_x, F_z : array_like, shape (...)
        The resultant on the peg at O_P in P (N), > 0.
    rim_elevation : float or None
        The end-face contact normals, as :func:`rim_contact_normals`.

    Returns
    -------
    M_y, F_c, F_e : ndarray, shape (...)
        N·m and N (F_e: normal force at each end-face contact).

    Raises
    ------
    ValueError
        On bad input, or where the press admits no positive normal forces in this model.
    """
    a = _check_three_point_alpha(alpha, g)
    m = _check_mu(mu)
    _check_elevation(rim_elevation)
    Fx, Fz = _finite("F_x", F_x), _finite("F_z", F_z)
    if np.any(Fx <= 0) or np.any(Fz <= 0):
        raise ValueError(f"F_x and F_z must be > 0 (the peg pressed along −x^P, −z^P), got {F_x!r}, {F_z!r}")
    a, m, Fx, Fz = np.broadcast_arrays(a, m, Fx, Fz)
    out = _rim3d(a, g, m, Fx, Fz, rim_elevation)
    if not np.all(np.isfinite(out[0])):
        raise ValueError(f"no three-point contact with positive normal forces in the rim3d model for alpha={alpha!r}, "
                         f"mu={mu!r}, F_x={F_x!r}, F_z={F_z!r}")
    return out


def _rim3d_root(Fx, Fz, My, g, mu, elevation=None):
    """Root of rim3d M_y(α) = M_y on its main branch: a grid scan of (acos(r/R), 45°], then bisection.

    The largest-α crossing from below is taken; NaN where there is none.  M_y(α) is not monotonic within a few
    degrees of acos(r/R) (roots there are not taken: not meant for tilts below ≈ 8°) and turns back above its
    maximum; the search stops at 45° (where the side contact would leave the rim for a 45° chamfer).  Why:
    ``docs/derivations/contact_model.md``.
    """
    shape = np.broadcast(Fx, Fz, My, mu).shape
    Fx, Fz, My, mu = (np.broadcast_to(v, shape).reshape(-1, 1) for v in (Fx, Fz, My, mu))
    grid = np.linspace(g.alpha_min * (1 + 1e-6), _RIM3D_MAX_TILT, _RIM3D_GRID)[None, :]
    with np.errstate(invalid="ignore"):
        res = _rim3d(grid, g, mu, Fx, Fz, elevation)[0] - My
        up = (res[:, :-1] < 0) & (res[:, 1:] >= 0)
    found = up.any(axis=1)
    k = up.shape[1] - 1 - np.argmax(up[:, ::-1], axis=1)  # the last (largest-α) increasing crossing
    lo = grid[0, k].copy()
    hi = grid[0, k + 1].copy()
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        with np.errstate(invalid="ignore"):
            above = _rim3d(mid[:, None], g, mu, Fx, Fz, elevation)[0][:, 0] - My[:, 0] >= 0
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return np.where(found, 0.5 * (lo + hi), np.nan).reshape(shape)


def end_face_force_ratio(F_x, F_z, M_y, alpha, g: PegHole, mu):
    """κ = X_e / Z_e, the lateral-to-axial ratio of the end-face contact forces that a wrench implies at a known tilt.

    The one quantity the planar model fixes: κ = μ (normal along z^P, friction along +x^P, Eq. 2.6).  Generalised
    statics, Eqs. (2.6)–(2.8) with X_e and Z_e, the x^P and z^P sums of the forces at P_e1 and P_e2, left free::

        F_x = F_c + X_e,   F_z = μF_c + Z_e,   M_y = F_c (h + μr) + Z_e r sinβ

    (X_e acts at z^P = 0 and has no moment about O_P), so F_c = (M_y − F_z r sinβ) / (h + μr − μ r sinβ) and
    κ = (F_x − F_c) / (F_z − μF_c), with h, β of (2.23)–(2.24).  A rim contact whose normal lies in the bore rim's
    normal plane (which contains z^H = [sinα, 0, cosα]_P; its radial parts cancel between P_e1 and P_e2) has
    n_x/n_z ≈ tanα, and friction along +x^P adds to that: such contacts give κ between ≈ tanα and tan(α + atan μ).

    Parameters
    ----------
    F_x, F_z, M_y : array_like, shape (...)
        Resultant on the peg at O_P in P (N, N, N·m).
    alpha : array_like, shape (...)
        True tilt in rad, in (acos(r/R), π/2).
    g : PegHole
    mu : array_like, shape (...)
        Friction coefficient at the side contact P_c (fully mobilised there), in [0, 1).

    Returns
    -------
    kappa : ndarray, shape (...)
        NaN where F_z − μF_c = 0.
    """
    Fx, Fz, My = _finite("F_x", F_x), _finite("F_z", F_z), _finite("M_y", M_y)
    m = _check_mu(mu)
    h, beta = three_point_geometry(alpha, g)
    S = g.peg_radius * np.sin(beta)
    F_c = (My - Fz * S) / (h + m * g.peg_radius - m * S)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (Fx - F_c) / (Fz - m * F_c)
    return np.where(np.isfinite(kappa), kappa, np.nan)


def estimate_tilt_end_face(F_x, F_z, M_y, g: PegHole, mu, end_face_ratio):
    """Tilt from the wrench with the end-face contacts' lateral share κ given (beyond the dissertation).

    The statics of :func:`end_face_force_ratio` with κ known: F_c = (F_x − κF_z)/(1 − κμ) and
    Z_e = (F_z − μF_x)/(1 − κμ) do not depend on α, and α̂ is the root of F_c (h(α) + μr) + Z_e r sinβ(α) = M_y on
    (acos(r/R), π/2) — Eq. (2.28)'s moment with (1 − μ²)F_c and (1 − μ²)Z_e in place of F_x − μF_z and F_z − μF_x,
    so it is increasing and its root unique.  κ = μ is the exact root of (2.28).

    Parameters
    ----------
    F_x, F_z, M_y : array_like, shape (...)
        Resultant on the peg at O_P in P (N, N, N·m); non-finite entries are invalid.
    g : PegHole
    mu : array_like, shape (...)
        Friction coefficient of the side contact, in [0, 1).
    end_face_ratio : array_like, shape (...)
        κ, finite, with κμ < 1 (e.g. :func:`end_face_ratio_at`).

    Returns
    -------
    alpha : ndarray, shape (...)
        rad; NaN where there is no root or F_c, Z_e are not positive.
    valid : ndarray of bool, shape (...)
    """
    m = _check_mu(mu)
    k = _finite("end_face_ratio", end_face_ratio)
    if np.any(k * m >= 1):
        raise ValueError(f"end_face_ratio·mu must be < 1, got end_face_ratio={end_face_ratio!r}, mu={mu!r}")
    Fx, Fz, My, m, k = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (F_x, F_z, M_y)), m, k)
    finite = np.isfinite(Fx) & np.isfinite(Fz) & np.isfinite(My)
    Fx, Fz, My = (np.where(finite, v, 0.0) for v in (Fx, Fz, My))
    scale = (1.0 - m * m) / (1.0 - k * m)
    A, B = (Fz - m * Fx) * scale, (Fx - k * Fz) * scale
    alpha, bracketed = _exact_root(A, B, My, g, m, clip=False)
    valid = finite & (A > 0) & (B > 0) & bracketed
    return np.where(valid, alpha, np.nan), valid


def end_face_ratio_at(azimuth, coeffs):
    """κ(φ) = k0 + k2·cos 2φ at the world azimuth φ (rad) of the lean: the model of :func:`fit_end_face_ratio`."""
    k0, k2 = (float(c) for c in coeffs)
    return k0 + k2 * np.cos(2.0 * _finite("azimuth", azimuth))


def fit_end_face_ratio(wrenches, alphas, azimuths, g: PegHole, mu):
    """(k0, k2) of κ(φ) = k0 + k2 cos 2φ by least squares on calibration presses (beyond the dissertation).

    Each press at a known tilt gives its κ (:func:`end_face_force_ratio`); φ is the world azimuth toward which the
    hole axis leans.  κ varies with the lean's azimuth relative to the arm as cos 2φ (measured in the station:
    ``docs/notes/alignment.md``); four presses at 0°, 90°, 180°, −90° determine both terms.

    Parameters
    ----------
    wrenches : array_like, shape (n, 3)
        [F_x, F_z, M_y] per press, in P.
    alphas, azimuths : array_like, shape (n,)
        True tilts and lean azimuths, rad; at least two distinct values of cos 2φ.
    g : PegHole
    mu : float

    Returns
    -------
    coeffs : ndarray, shape (2,)
    """
    W = _finite("wrenches", wrenches)
    a, phi = _finite("alphas", alphas), _finite("azimuths", azimuths)
    if W.ndim != 2 or W.shape[1] != 3 or a.shape != (W.shape[0],) or phi.shape != a.shape:
        raise ValueError(f"wrenches must be (n, 3) and alphas, azimuths (n,), got {W.shape}, {a.shape}, {phi.shape}")
    X = np.column_stack([np.ones_like(phi), np.cos(2.0 * phi)])
    if np.linalg.matrix_rank(X) < 2:
        raise ValueError("azimuths must include at least two distinct values of cos 2φ (e.g. 0° and 90°)")
    kappa = end_face_force_ratio(W[:, 0], W[:, 1], W[:, 2], a, g, mu)
    return np.linalg.lstsq(X, kappa, rcond=None)[0]


def hole_offset_in_peg(alpha, g: PegHole) -> np.ndarray:
    """Position d_P of the hole centre O_H in the peg frame P, Eqs. (2.30)–(2.32).

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    g : PegHole

    Returns
    -------
    d_P : ndarray, shape (..., 3)
        [R cosα − r, 0, (R cos²α − 2r cosα + R)/sinα] in m.
    """
    a = _check_three_point_alpha(alpha, g)
    R = g.hole_radius
    one_minus_c = 2.0 * np.sin(a / 2) ** 2
    c = np.cos(a)
    x = g.clearance - R * one_minus_c
    z = (R * one_minus_c ** 2 + 2.0 * c * g.clearance) / np.sin(a)
    return np.stack([x, np.zeros_like(x), z], axis=-1)


# ---------------------------------------------------------------------------------------------------------------
# Friction regression


def fit_friction(wrenches, alphas, g: PegHole, mu0: float = 0.4, method: str = "exact", rim_elevation=None) -> float:
    """Friction coefficient μ* = argmin_μ Σ (α_i − α̂_i(μ))², Eq. (2.34), by a bounded local search from ``mu0``.

    Parameters
    ----------
    wrenches : array_like, shape (n, 3)
        Measured [F_x, F_z, M_y] per calibration pose (N, N, N·m), in P.
    alphas : array_like, shape (n,)
        True tilts in rad.
    g : PegHole
    mu0 : float
        Start of the search (the nominal μ).  Friction is searched in [0, μ_max), μ_max = min(1, min F_z/F_x,
        min F_x/F_z) — beyond it the model has F_e or F_c < 0 — and a ``mu0`` above is moved just inside: with the
        dissertation's 30 N / 10 N press and μ0 = 0.4 the search starts at 0.333.
    method : {"exact", "closed_form", "rim3d"}
        Estimator inside the loss.  For the exact root, wrenches whose root leaves the three-point range are
        scored at the nearer end of the range (a continuous loss); for the others a missing value scores π.
    rim_elevation : float or None
        For ``"rim3d"``, as :func:`rim_contact_normals`.

    Returns
    -------
    mu : float
    """
    from scipy.optimize import least_squares

    _check_method(method)
    _check_elevation(rim_elevation)
    W = _finite("wrenches", wrenches)
    a = _finite("alphas", alphas)
    if W.ndim != 2 or W.shape[1] != 3 or W.shape[0] == 0:
        raise ValueError(f"wrenches must have shape (n, 3) with n ≥ 1, got {W.shape}")
    if a.shape != (W.shape[0],):
        raise ValueError(f"alphas must have shape ({W.shape[0]},) to match wrenches, got {a.shape}")
    if not (np.isfinite(mu0) and 0 <= mu0 < 1):
        raise ValueError(f"mu0 must lie in [0, 1), got {mu0!r}")
    Fx, Fz, My = W.T
    if np.any(Fx <= 0) or np.any(Fz <= 0):
        raise ValueError("wrenches must have F_x > 0 and F_z > 0 (the peg pressed along −x^P and −z^P); "
                         f"got F_x={Fx}, F_z={Fz}")
    mu_max = min(1.0, float(np.min(Fz / Fx)), float(np.min(Fx / Fz)))
    upper = mu_max * (1.0 - 1e-6)

    def residual(x):
        m = x[0]
        if method == "exact":
            est, _ = _exact_root(Fz - m * Fx, Fx - m * Fz, My, g, m, clip=True)
        else:
            est = estimate_tilt_flagged(Fx, Fz, My, g, m, method, rim_elevation=rim_elevation)[0]
            est = np.where(np.isnan(est), np.pi + a, est)
        return est - a

    x0 = min(mu0, 0.999 * upper)
    sol = least_squares(residual, [x0], bounds=([0.0], [upper]), xtol=1e-12, ftol=1e-14, gtol=1e-14)
    return float(sol.x[0])


# ---------------------------------------------------------------------------------------------------------------
# Contact conditions and error bounds (Sec. 2.2)


def chamfer_capture(L_PH, alpha, g: PegHole):
    """True where the peg lands on the chamfer, not the surrounding face: L_PH < R − r cosα + w, Eq. (2.1).

    ``L_PH`` (m) is the lateral distance from O_P to O_H along the hole's radius; ``alpha`` the tilt in rad.
    """
    L, a = _finite("L_PH", L_PH), _finite("alpha", alpha)
    return L < g.hole_radius - g.peg_radius * np.cos(a) + g.chamfer


def three_point_possible(alpha, g: PegHole):
    """True where the tilt admits three-point contact: α > acos(r/R), Eq. (2.3) (equivalently 2r/cosα > 2R, 2.2)."""
    return np.abs(_finite("alpha", alpha)) > g.alpha_min


def position_error_bound(alpha, g: PegHole):
    """R − r cosα + w (m), the bound of Eq. (2.4) on |L̂_PH − L_PH| (≈ w)."""
    return g.hole_radius - g.peg_radius * np.cos(_finite("alpha", alpha)) + g.chamfer


def tilt_error_bound(g: PegHole) -> float:
    """acos(r/R) (rad), the bound of Eq. (2.5) on |α̂ − α| (2.785° for Table 2.1)."""
    return g.alpha_min


def errors_within_bounds(L_hat, L_PH, alpha_hat, alpha, g: PegHole):
    """True where both estimation errors satisfy Eqs. (2.4) and (2.5): compensation then leaves three-point contact."""
    L_hat, L, ah, a = (_finite(n, v) for n, v in
                       (("L_hat", L_hat), ("L_PH", L_PH), ("alpha_hat", alpha_hat), ("alpha", alpha)))
    return (np.abs(L_hat - L) < position_error_bound(a, g)) & (np.abs(ah - a) < tilt_error_bound(g))


# ---------------------------------------------------------------------------------------------------------------
# 3-D wrench ↔ the planar model (azimuth)


def planar_wrench_from_tcp(wrench_tcp, min_lateral_force: float = 1e-6):
    """The planar (F_x, F_z, M_y) of the model from a 3-D TCP wrench, for a hole tilted in any direction.

    The TCP frame T (``models/testbed.py``) has its origin at O_P and z_T out of the peg, z_T = −z^P.  The hole is
    symmetric about x^P–z^P and the side contact pushes the peg along +x^P (F_x = F_c + 2μF_e > 0), so x^P is the
    direction of the lateral force: x^P = [cosψ, sinψ, 0]_T, y^P = z^P × x^P = [sinψ, −cosψ, 0]_T, z^P = [0, 0, −1]_T.

    Parameters
    ----------
    wrench_tcp : array_like, shape (..., 6)
        Wrench on the peg by the environment about the TCP, expressed in T, in Drake SpatialForce order
        [τx, τy, τz, fx, fy, fz] (N·m, N).
    min_lateral_force : float
        Below this lateral force (N) the azimuth is undefined and the entry is invalid.

    Returns
    -------
    F_x, F_z, M_y : ndarray, shape (...)
        The model's inputs, in P.
    psi : ndarray, shape (...)
        Azimuth ψ = atan2(fy, fx) of x^P in T, rad.
    off_plane : ndarray, shape (..., 3)
        [F_y, M_x, M_z] in P, zero for the symmetric three-point contact (a consistency check).
    valid : ndarray of bool, shape (...)
        Finite wrench with lateral force ≥ ``min_lateral_force``.
    """
    w = np.asarray(wrench_tcp, dtype=float)
    if w.shape[-1:] != (6,):
        raise ValueError(f"wrench_tcp must have shape (..., 6) [τx τy τz fx fy fz], got {w.shape}")
    tau, f = w[..., :3], w[..., 3:]
    psi = np.arctan2(f[..., 1], f[..., 0])
    cp, sp = np.cos(psi), np.sin(psi)
    Fx = cp * f[..., 0] + sp * f[..., 1]
    Fy = sp * f[..., 0] - cp * f[..., 1]
    Fz = -f[..., 2]
    Mx = cp * tau[..., 0] + sp * tau[..., 1]
    My = sp * tau[..., 0] - cp * tau[..., 1]
    Mz = -tau[..., 2]
    valid = np.all(np.isfinite(w), axis=-1) & (np.hypot(f[..., 0], f[..., 1]) >= min_lateral_force)
    return Fx, Fz, My, psi, np.stack([Fy, Mx, Mz], axis=-1), valid


def press_azimuth_error(wrench_tcp):
    """Angle e = atan2(M_x, M_y) of the moment in the frame of :func:`planar_wrench_from_tcp` (rad), shape (...).

    In the symmetric three-point contact the moment is along y^P, so e = 0.  The lateral force only says where the
    arm *presses* (at equilibrium it is minus the commanded lateral force), so a press not aimed along the hole's
    lean plane gives a wrong azimuth and a wrong tilt, and shows as e ≠ 0, with the sign of the aiming error: re-aim
    the press at ψ − k·e until e ≈ 0, or treat |e| > a few degrees as "not a symmetric three-point contact"
    (measured e and k: ``docs/notes/alignment.md``).
    """
    _, _, My, _, off, _ = planar_wrench_from_tcp(wrench_tcp)
    return np.arctan2(off[..., 1], My)


def _R_TP(psi):
    """(..., 3, 3) rotation of P in T for azimuth ψ: columns x^P, y^P, z^P in T."""
    cp, sp = np.cos(psi), np.sin(psi)
    zero, one = np.zeros_like(cp), np.ones_like(cp)
    return np.stack([np.stack([cp, sp, zero], -1), np.stack([sp, -cp, zero], -1),
                     np.stack([zero, zero, -one], -1)], axis=-1)


def hole_pose_in_tcp(alpha, psi, g: PegHole):
    """Pose of the hole frame H in the TCP frame T from the tilt and azimuth: maps d_P back to 3-D.

    Parameters
    ----------
    alpha : array_like, shape (...)
        Tilt in rad, in (acos(r/R), π/2).
    psi : array_like, shape (...)
        Azimuth of x^P in T (from :func:`planar_wrench_from_tcp`).
    g : PegHole

    Returns
    -------
    R_TH : ndarray, shape (..., 3, 3)
        Orientation of H in T: R_TP · R_PH with R_PH = R_y(α) (the transpose of Eq. 2.13's rotation); its third
        column is the hole axis z^H in T (pointing out of the hole, so ≈ −z_T).
    p_TH : ndarray, shape (..., 3)
        O_H in T, m: R_TP · d_P with d_P of Eqs. (2.30)–(2.32).
    """
    a, p = np.broadcast_arrays(_check_three_point_alpha(alpha, g), _finite("psi", psi))
    R_TP = _R_TP(p)
    s, c = np.sin(a), np.cos(a)
    zero, one = np.zeros_like(s), np.ones_like(s)
    R_PH = np.stack([np.stack([c, zero, -s], -1), np.stack([zero, one, zero], -1),
                     np.stack([s, zero, c], -1)], axis=-1)
    return R_TP @ R_PH, np.einsum("...ij,...j->...i", R_TP, hole_offset_in_peg(a, g))


def misalignment_from_tcp_wrench(wrench_tcp, g: PegHole, mu, method: str = "exact",
                                 min_lateral_force: float = 1e-6, rim_elevation=None, max_press_error=None):
    """Tilt, azimuth and hole position in the TCP frame from a 3-D TCP wrench (flag variant, never raises on data).

    :func:`planar_wrench_from_tcp`, then :func:`estimate_tilt_flagged`, then :func:`hole_pose_in_tcp`.

    Parameters
    ----------
    wrench_tcp : array_like, shape (..., 6)
        [τx τy τz fx fy fz] on the peg by the environment, about O_P, in T (z_T out of the peg).
    g, mu, method, rim_elevation
        As :func:`estimate_tilt_flagged`.
    min_lateral_force : float
        As :func:`planar_wrench_from_tcp`.
    max_press_error : float or None
        If given (rad), entries with |:func:`press_azimuth_error`| above it are invalid (not a symmetric contact).

    Returns
    -------
    alpha : ndarray, shape (...)
        Tilt in rad (NaN where no estimate).
    psi : ndarray, shape (...)
        Azimuth of x^P in T, rad.
    p_TH : ndarray, shape (..., 3)
        Hole centre O_H in T, m (NaN where invalid).
    valid : ndarray of bool, shape (...)
    """
    Fx, Fz, My, psi, _, ok = planar_wrench_from_tcp(wrench_tcp, min_lateral_force)
    alpha, valid = estimate_tilt_flagged(Fx, Fz, My, g, mu, method, rim_elevation=rim_elevation)
    valid = valid & ok
    if max_press_error is not None:
        valid = valid & (np.abs(press_azimuth_error(wrench_tcp)) <= max_press_error)
    valid = valid & np.isfinite(psi)
    safe = np.where(valid, alpha, 0.5 * (g.alpha_min + np.pi / 2))
    _, p_TH = hole_pose_in_tcp(safe, np.where(valid, psi, 0.0), g)  # placeholders where invalid: never raises
    return np.where(valid, alpha, np.nan), psi, np.where(valid[..., None], p_TH, np.nan), valid


# ---------------------------------------------------------------------------------------------------------------
# The closed form's error (a figure the dissertation does not have)


def closed_form_error(alpha, g: PegHole, mu, F_x: float = 30.0, F_z: float = 10.0):
    """Error of the exact root and of Eq. (2.29) on noiseless wrenches of :func:`three_point_wrench`.

    The wrench at each α has the given press F_x, F_z (the dissertation's 30 N and 10 N); F_c, F_e follow from
    (2.9)–(2.10) and M_y from (2.8).

    Returns
    -------
    err_exact, err_closed : ndarray, shape (...)
        α̂ − α in rad; NaN where the method yields no value.
    """
    Fc, Fe = contact_forces(F_x, F_z, mu)
    if np.any(Fc <= 0) or np.any(Fe <= 0):
        raise ValueError(f"F_x={F_x}, F_z={F_z} with mu={mu} give F_c={Fc}, F_e={Fe}: not a three-point contact "
                         "(need F_z − μF_x > 0 and F_x − μF_z > 0)")
    a = _check_three_point_alpha(alpha, g)
    Fx, Fz, My = three_point_wrench(a, g, mu, Fc, Fe)
    ex, _ = estimate_tilt_flagged(Fx, Fz, My, g, mu, "exact")
    cf, _ = estimate_tilt_flagged(Fx, Fz, My, g, mu, "closed_form")
    return ex - a, cf - a


