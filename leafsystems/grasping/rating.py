"""Rating of transferred grasps by the grasp isotropy index (dissertation Sec. 5.3, "Grasping Pose Selection",
Eq. 5.9).

Contacts by line search along the grasp axis a = x_G of a grasp pose (:mod:`models.objects`: x_G the closing
direction, z_G the approach, origin the grasp centre t).  The search runs over the finger pads' footprint rather than
the bare axis line: the cameras see a resting object mostly from above, so the cloud holds its top and sides while
the centre lies inside it.  The points that a closing finger can touch are those with |y_G| ≤ ``pad_half_width``
and z_G between the fingers' back end and their tips; along the axis (their x_G) the search steps outward from the
centre on each side while the next such point lies within ``gap`` (a surface sampled on the 5 mm grid), and the
contact c± is the last point reached: where the finger, closing along ∓a, meets the object.  A grasp is rated
Q = -1 (rejected) when

* no footprint point lies within ``gap`` of the centre along the axis (the centre was mapped to an empty or sparse
  region of the cloud),
* a contact lies farther than ``max_offset`` from the axis (the contacts stray from the axis),
* the object extends along the axis beyond half the jaw width on a side (the jaws cannot close around it),
* the contacts are wider than ``w_max`` or closer than ``w_min``, or
* (with the table height given) the object rises less than ``min_grip_height`` above the table at a contact: the
  pads, whose tips stay clear of the table, would meet a flat or round part (a cable on the table) below its
  widest section and ride over it.

Beside Q each rating carries the gravity moment arm about the grasp axis, |(a × e_z)·(p_o - t)| (m): the cloud
centroid's horizontal distance from the axis, across it.  Gravity's moment about the axis is resisted by the pads'
friction alone, and it is the one load an isotropy index cannot see (for two contacts Q ≈ w/2 wherever they lie,
``docs/derivations/grasping.md``, section 3); the planner tries short-arm grasps first (:mod:`.planner`).

Otherwise Q = σ_min(G) / σ_max(G) (5.9) of the grasp map G (6 × 8) of the two contacts as soft fingers (Murray,
Li & Sastry, Ch. 5): contact i at p_i = c_i - p_o (p_o the cloud's centroid, the object pose g_o up to a rotation,
which leaves the singular values unchanged) with its inward normal n_i along the axis (a parallel gripper's pad
normal) transmits a force f ∈ R³ and a torsion about n_i:

    G_i = [[R_i, 0], [[p_i]× R_i, n_i]]  (6 × 4),   R_i = [t_i1, t_i2, n_i],   G = [G_1, G_2].

Lengths in m, so Q is not dimensionless: for contacts at ±(w/2) a around p_o it is exactly w/2
(``docs/derivations/grasping.md``, section 3).
"""
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RatingConfig", "GraspRating", "contact_frame", "grasp_map", "isotropy_index", "line_search_contacts",
           "rate_grasps"]


@dataclass
class RatingConfig:
    """The line search and the limits (m): ``gap`` the largest step between neighbouring points along the axis;
    ``pad_half_width`` half the finger's width (across the axis, along y_G); ``finger_length`` and
    ``pinch_above_tip`` place the fingers along z_G (tips at z_G = +pinch_above_tip); ``max_offset`` the largest
    distance of a contact from the axis; ``min_grip_height`` the least height of the object above the table at each
    contact (the highest footprint point within ``gap`` of it); ``w_max`` the widest graspable contact pair (the
    jaws' 0.11 m less the pads), ``w_min`` the narrowest."""

    gap: float = 0.008
    pad_half_width: float = 0.010
    finger_length: float = 0.082
    pinch_above_tip: float = 0.008
    max_offset: float = 0.03
    min_grip_height: float = 0.007
    w_max: float = 0.105
    w_min: float = 0.002

    def validate(self) -> None:
        for name in ("gap", "pad_half_width", "finger_length", "max_offset", "min_grip_height", "w_max", "w_min"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"RatingConfig.{name} must be a finite number > 0 (m), got {v!r}")
        if self.w_min >= self.w_max:
            raise ValueError("RatingConfig.w_min must be below w_max")


@dataclass
class GraspRating:
    """Q of (5.9) (-1: rejected, ``reason`` says why), the contacts c+ and c- (2, 3) (NaN if not found), their
    width along the axis (m) and gravity's moment arm about the axis (m, module docstring)."""

    Q: float
    contacts: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    width: float = float("nan")
    reason: str = ""
    moment_arm: float = float("nan")


def contact_frame(n: np.ndarray) -> np.ndarray:
    """R_i = [t_1, t_2, n] (3, 3): a right-handed frame whose z is the unit normal ``n``."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(ref, n)
    t1 /= np.linalg.norm(t1)
    return np.c_[t1, np.cross(n, t1), n]


def _hat(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def grasp_map(contacts: np.ndarray, normals: np.ndarray, p_o: np.ndarray) -> np.ndarray:
    """G (6, 4K) of K soft-finger contacts at ``contacts`` (K, 3) with inward ``normals`` (K, 3), about the object
    origin ``p_o`` (3,) (module docstring); rows: force (3), moment about p_o (3)."""
    contacts, normals = np.asarray(contacts, float), np.asarray(normals, float)
    blocks = []
    for c, n in zip(contacts, normals):
        R = contact_frame(n)
        p = c - np.asarray(p_o, float)
        Gi = np.zeros((6, 4))
        Gi[:3, :3] = R
        Gi[3:, :3] = _hat(p) @ R
        Gi[3:, 3] = R[:, 2]
        blocks.append(Gi)
    return np.hstack(blocks)


def isotropy_index(G: np.ndarray) -> float:
    """σ_min / σ_max of G (Eq. 5.9), 0 for a rank-deficient map."""
    sv = np.linalg.svd(np.asarray(G, float), compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


def line_search_contacts(cloud: np.ndarray, X_WG: np.ndarray, cfg: RatingConfig, table_z: float | None = None
                         ) -> GraspRating:
    """The contacts of the grasp X_WG (4, 4) on the cloud (M, 3) (module docstring), with Q unset (0) or -1 and the
    reason; ``table_z``: the table's height (m) for the grip-height test (None: no test)."""
    R, t = X_WG[:3, :3], X_WG[:3, 3]
    P = (np.asarray(cloud, float) - t) @ R  # the cloud in G
    foot = (np.abs(P[:, 1]) <= cfg.pad_half_width) & (P[:, 2] <= cfg.pinch_above_tip) & (
        P[:, 2] >= cfg.pinch_above_tip - cfg.finger_length)
    idx = np.flatnonzero(foot)
    x = P[idx, 0]
    if len(x) == 0 or np.min(np.abs(x)) > cfg.gap:
        return GraspRating(-1.0, reason="centre not on the object")
    ends = []
    for sign in (1.0, -1.0):
        s = np.sort(sign * x[sign * x >= -cfg.gap])  # outward along ±a, from just behind the centre
        steps = np.diff(s)
        stop = np.flatnonzero(steps > cfg.gap)
        reach = s[stop[0]] if len(stop) else s[-1]
        if not len(stop) and reach > cfg.w_max / 2:
            return GraspRating(-1.0, reason="object wider than the jaws")
        ends.append(idx[np.argmin(np.abs(sign * x - reach))])
    C = np.asarray(cloud, float)[ends]
    width = float((P[ends[0], 0] - P[ends[1], 0]))
    offset = float(np.max(np.linalg.norm(P[ends, 1:], axis=1)))
    if offset > cfg.max_offset:
        return GraspRating(-1.0, C, width, "contacts stray from the axis")
    if width > cfg.w_max:
        return GraspRating(-1.0, C, width, "contacts wider than the jaws")
    if width < cfg.w_min:
        return GraspRating(-1.0, C, width, "contacts too close")
    if table_z is not None:
        for e in ends:
            near = idx[np.abs(x - P[e, 0]) <= cfg.gap]
            if float(np.max(np.asarray(cloud, float)[near, 2])) < table_z + cfg.min_grip_height:
                return GraspRating(-1.0, C, width, "too low to pinch above the table")
    return GraspRating(0.0, C, width)


def rate_grasps(cloud: np.ndarray, poses: np.ndarray, cfg: RatingConfig | None = None,
                table_z: float | None = None) -> list:
    """:class:`GraspRating` of every grasp pose (I, 4, 4) (world) on the object's cloud (M, 3) (world, m); with
    ``table_z`` (m) the grip-height test runs too."""
    cfg = RatingConfig() if cfg is None else cfg
    cfg.validate()
    cloud = np.asarray(cloud, float)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) < 3:
        raise ValueError(f"cloud must be a (M >= 3, 3) array, got shape {cloud.shape}")
    poses = np.asarray(poses, float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (I, 4, 4), got {poses.shape}")
    p_o = cloud.mean(axis=0)
    out = []
    for X in poses:
        r = line_search_contacts(cloud, X, cfg, table_z)
        if r.Q == 0.0:
            a = X[:3, 0] / np.linalg.norm(X[:3, 0])
            r.moment_arm = abs(float(np.cross(a, [0.0, 0.0, 1.0]) @ (p_o - X[:3, 3])))
            r.Q = isotropy_index(grasp_map(r.contacts, np.array([-a, a]), p_o))
        out.append(r)
    return out
