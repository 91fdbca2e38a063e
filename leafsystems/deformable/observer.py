"""The rope state estimator of dissertation Sec. 6.3 (Figs. 6.3-6.4, Algorithm 1): registration + physics refinement.

Per point-cloud frame Y^t (M, 3):

1. **Registration.**  The last estimate X̃^{t-1} (N, 3) is registered onto Y^t by SPR
   (:func:`leafsystems.registration.spr.register`, Eq. 4.36) or, for comparison, by CPD (pycpd), warm-started with
   the last frame's σ² (``sigma2_init``) and a fixed, small number of EM iterations (why fixed:
   ``docs/notes/deformable.md``).  Both sets are normalised with the *source's* mean and scale (one similarity for
   both), so that β, λ keep their Sec. 4.5 meaning and an occluded cloud is not blown up to unit variance, as SPR's
   per-set normalisation would do.  Result: the SPR estimate X^t.
2. **Physics refinement (Eq. 6.1).**  A virtual rope X̃ is pulled toward X^t by the tracking force
   f_n = K_P (x_n − x̃_n) − K_D dx̃_n/dt (K_P = 10 N/m, K_D = 0.5 N·s/m, Sec. 6.4; (6.1)'s backward difference
   (x̃^{t-1} − x̃^t)/Δt is −dx̃/dt) and stepped until the next frame.  Its nodes are the estimate and the next
   registration's source.

The virtual rope is a light-weight numpy chain, not a second MultibodyPlant (why: ``docs/notes/deformable.md``): N
point masses (the link mass) with inextensible links of the rope's link length, integrated by position-based dynamics
(Müller et al. 2007): per substep h an implicit-Euler step of the per-node PD force (unconditionally stable:
v⁺ = (m v + h K_P (x − x̃)) / (m + h K_D + h² K_P)), then sweeps of a one-sided bend limit, the table
(z ≥ top + radius) and the link lengths; at the end of the frame an exact follow-the-leader pass
(:func:`project_lengths`).

**End prior** (beyond the dissertation, ``ObserverParams.end_prior``, on by default).  Plain frame-to-frame
registration lets nodes slide *along* the rope: a slide changes neither the mixture likelihood nor the local term,
and the smooth field leaves the spacing uneven; the physics refinement alone does not fix it.
:func:`end_anchored_resample` re-places the nodes at spacing L along their own curve, anchored at the ends of the
material that the cloud shows — a length/geodesic prior in the spirit of CDCPD2 and TrackDLO; with the camera's
blind set (``hidden``, CDCPD2's visibility reasoning) it also tells a hidden end from a rope end.  Its effect, the
remaining occlusion failure (a strand re-emerging beyond a hidden end is not re-acquired) and the variants tried:
``docs/notes/deformable.md``; measured errors: ``docs/results.md``.

The math is in plain functions (:func:`register_nodes`, :func:`refine`, :func:`observer_step`); the LeafSystem around
them is :class:`leafsystems.deformable.observer_system.SprObserver`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register
from leafsystems.common.checks import as_points
from leafsystems.deformable.spr_settings import rope_spr_params

__all__ = [
    "VirtualRopeParams", "ObserverParams", "ObserverState", "StepInfo", "register_nodes", "project_onto_chain",
    "end_anchored_resample", "reacquire_end", "project_lengths", "separate_segments", "refine",
    "remove_isolated_points", "observer_step",
]


@dataclass
class VirtualRopeParams:
    """The virtual rope of the physics refinement (SI units).

    Attributes
    ----------
    link_length : float
        Node spacing, m (the tracked rope's link length).
    node_mass : float
        Mass per node, kg (the rope's link mass: 3.1 g for a 20 mm × r 5 mm capsule at 1.5 g/cm³).
    kp, kd : float
        K_P (N/m) and K_D (N·s/m) of Eq. (6.1).
    dt : float
        Substep, s.
    iterations : int
        Constraint-projection sweeps per substep.
    table_height : float or None
        z of the table top (m); nodes are kept at z ≥ table_height + radius.  None: no table.
    radius : float
        Rope radius, m.
    max_bend : float
        Largest angle (rad) between consecutive links, enforced as the one-sided constraint
        |x̃_{n+1} − x̃_{n−1}| ≥ 2 L cos(θ_max / 2).  Without it the chain folds into zig-zags that swallow length
        (``docs/notes/deformable.md``).  0.6 rad per 20 mm link is a 33 mm radius of curvature, tighter than the
        stiff rope takes.
    gravity : float
        m/s² along world −z.  A node the cloud does not pull on (occluded) falls to the table like the real rope
        instead of floating where it was last seen (``docs/notes/deformable.md``).  A pulled node sags m g / K_P =
        3 mm below its target.
    self_contact : bool
        Keep non-adjacent links of the virtual rope at least 2 ``radius`` apart (segment to segment, a projection
        per sweep: :func:`separate_segments`), so that the virtual rope cannot pass through itself and a knot's
        crossings keep their over/under order when the registration pulls one strand through another (the
        dissertation's physics engine has the rope's self-contact).  Off: the strands pass freely.
    """

    link_length: float = 0.020
    node_mass: float = 3.14e-3
    kp: float = 10.0
    kd: float = 0.5
    dt: float = 0.01
    iterations: int = 3
    table_height: float | None = None
    radius: float = 0.005
    max_bend: float = 0.6
    gravity: float = 9.81
    self_contact: bool = False

    def validate(self) -> None:
        for name in ("link_length", "node_mass", "kp", "dt", "radius", "max_bend"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VirtualRopeParams.{name} must be a finite number > 0, got {v!r}")
        for name in ("kd", "gravity"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"VirtualRopeParams.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.iterations, (int, np.integer)) and self.iterations >= 1):
            raise ValueError(f"VirtualRopeParams.iterations must be an integer >= 1, got {self.iterations!r}")


def _default_spr() -> SprParams:
    return rope_spr_params(max_iter=8, tol=1e-12)


@dataclass
class ObserverParams:
    """Parameters of :func:`observer_step`.

    Attributes
    ----------
    method : str
        ``"spr"`` (:func:`leafsystems.registration.spr.register`) or ``"cpd"`` (pycpd's DeformableRegistration,
        same β, λ, μ, iterations and warm start; no local term).
    spr : SprParams
        Registration parameters (``max_iter`` is the fixed EM iteration count per frame; ``sigma2_init`` and
        ``normalize`` are set by the observer).
    refine : bool
        Run the physics refinement of Eq. (6.1); False: the registration result is the estimate.
    rope : VirtualRopeParams
    end_prior : bool
        Re-place the registered nodes at spacing L along their curve, anchored at the cloud's visible ends
        (:func:`end_anchored_resample`), before the refinement (module docstring).
    period : float
        Frame period, s (the virtual rope is stepped this long per frame).
    min_points : int
        Fewer cloud points than this (e.g. a dropped camera frame, delivered as an empty cloud): a missed frame,
        reported unhealthy and handled by ``missing_frame``.
    missing_frame : str
        What a missed frame (or a failed registration) does: ``"hold"`` keeps the estimate and zeroes the virtual
        rope's velocities; ``"predict"`` steps the virtual rope one period under the tracking force of Eq. (6.1)
        toward the last registered target (the physics model run on the last measurement, its velocities kept).
    sigma2_min : float
        Floor on the warm-start σ², m² (a σ² of zero can never catch a moving rope again).
    reacquire : bool
        After the end prior, re-route a hidden end onto a strand of the cloud that no node explains
        (:func:`reacquire_end`): the rope's end re-emerging beyond where it was hidden.  Off: such a strand is left to
        the registration, which does not reach it.
    outlier_radius : float
        m; > 0: before anything else, drop every cloud point with fewer than ``outlier_neighbors`` other points within
        this distance (:func:`remove_isolated_points`, a radius outlier filter: stray returns are isolated, the rope's
        points lie a voxel apart along it).  0 (default): every point is kept.
    outlier_neighbors : int
        The neighbours a point needs within ``outlier_radius`` to be kept.
    """

    method: str = "spr"
    spr: SprParams = field(default_factory=_default_spr)
    refine: bool = True
    rope: VirtualRopeParams = field(default_factory=VirtualRopeParams)
    end_prior: bool = True
    period: float = 0.1
    min_points: int = 10
    sigma2_min: float = 1e-6
    missing_frame: str = "hold"
    reacquire: bool = False
    outlier_radius: float = 0.0
    outlier_neighbors: int = 1

    def validate(self) -> None:
        if self.method not in ("spr", "cpd"):
            raise ValueError(f"ObserverParams.method must be 'spr' or 'cpd', got {self.method!r}")
        self.spr.validate()
        self.rope.validate()
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"ObserverParams.period must be > 0, got {self.period!r}")
        if not (isinstance(self.min_points, (int, np.integer)) and self.min_points >= 1):
            raise ValueError(f"ObserverParams.min_points must be an integer >= 1, got {self.min_points!r}")
        if not (math.isfinite(self.sigma2_min) and self.sigma2_min > 0):
            raise ValueError(f"ObserverParams.sigma2_min must be > 0, got {self.sigma2_min!r}")
        if self.missing_frame not in ("hold", "predict"):
            raise ValueError(f"ObserverParams.missing_frame must be 'hold' or 'predict', got {self.missing_frame!r}")
        if not (math.isfinite(self.outlier_radius) and self.outlier_radius >= 0):
            raise ValueError(f"ObserverParams.outlier_radius must be >= 0 (m), got {self.outlier_radius!r}")
        if not (isinstance(self.outlier_neighbors, (int, np.integer)) and self.outlier_neighbors >= 1):
            raise ValueError(f"ObserverParams.outlier_neighbors must be an integer >= 1, got "
                             f"{self.outlier_neighbors!r}")


@dataclass
class ObserverState:
    """X̃ (N, 3) node estimates (m, world), V (N, 3) their velocities (m/s), σ² (m²) of the last registration;
    ``X_target`` (N, 3) the last registered target of the refinement (m; None: none yet), which a ``"predict"``
    missed frame pulls toward."""

    X: np.ndarray
    V: np.ndarray
    sigma2: float
    X_target: np.ndarray | None = None


@dataclass
class StepInfo:
    """What one :func:`observer_step` did: health, the refinement's target X (N, 3) (the registration result, after
    the end prior if on), and the wall time of each component in ms."""

    healthy: bool
    X_registered: np.ndarray
    registration_ms: float = 0.0
    end_prior_ms: float = 0.0
    refinement_ms: float = 0.0
    reason: str = ""


def _points(A, name: str, min_rows: int = 0) -> np.ndarray:
    """``A`` as a finite (n, 3) array with at least ``min_rows`` rows (the rope lives in 3-D)."""
    return as_points(A, name, dim=3, min_points=min_rows)


def register_nodes(X: np.ndarray, Y: np.ndarray, sigma2: float | None, params: ObserverParams
                   ) -> tuple[np.ndarray, float]:
    """Registers the node estimate X onto the cloud Y (step 1 of the module docstring).

    Parameters
    ----------
    X : (N, 3) source nodes, m.  Y : (M, 3) cloud, m.  sigma2 : warm-start σ² in m² (None: from the data).
    params : ObserverParams (``method``, ``spr``).

    Returns
    -------
    (X_reg (N, 3) in m, σ² in m²).
    """
    X = _points(X, "X", 2)
    Y = _points(Y, "Y", 1)
    mean = X.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((X - mean) ** 2, axis=1)))
    Xn, Yn = (X - mean) / scale, (Y - mean) / scale
    s2 = None if sigma2 is None else max(sigma2, params.sigma2_min) / scale**2
    p = params.spr
    if params.method == "spr":
        res = register(Xn, Yn, replace(p, sigma2_init=s2, normalize=False))
        Xw, s2_new = res.X_warped, res.sigma2
    else:
        from pycpd import DeformableRegistration

        reg = DeformableRegistration(X=Yn, Y=Xn, alpha=p.lam, beta=p.beta, w=p.w, sigma2=s2,
                                     max_iterations=p.max_iter, tolerance=0.0)
        Xw, _ = reg.register()
        s2_new = reg.sigma2
    return Xw * scale + mean, float(s2_new) * scale**2


def project_onto_chain(X: np.ndarray, Y: np.ndarray, extension: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length coordinates of points on the polyline through the nodes, extended past both ends.

    Parameters
    ----------
    X : (N, 3) nodes (the polyline x_0 → x_{N-1}, arc coordinate 0 at x_0).  Y : (M, 3) points.
    extension : length (m) of the straight continuations past x_0 (negative coordinates) and x_{N-1}.

    Returns
    -------
    (s (M,) arc coordinate of each point's closest polyline point, d (M,) its distance), m.
    """
    A, arc = _extended(X, extension)
    seg = A[1:] - A[:-1]  # (N + 1, 3)
    seg_len = np.diff(arc)
    s0 = arc[:-1]  # arc coordinate of each segment's start
    rel = Y[:, None, :] - A[None, :-1, :]  # (M, N + 1, 3)
    u = np.clip(np.einsum("msd,sd->ms", rel, seg) / np.maximum(seg_len**2, 1e-18), 0.0, 1.0)
    d2 = np.sum((rel - u[..., None] * seg[None]) ** 2, axis=2)
    best = np.argmin(d2, axis=1)
    idx = np.arange(len(Y))
    return s0[best] + u[idx, best] * seg_len[best], np.sqrt(d2[idx, best])


def _extended(X: np.ndarray, extension: float) -> tuple[np.ndarray, np.ndarray]:
    """The node polyline with straight continuations of length ``extension`` past both ends, and its arc
    coordinates (0 at x_0).  Returns (A (N + 2, 3), arc (N + 2,))."""
    A = np.vstack([X[0] + extension * _end_direction(X), X, X[-1] + extension * _end_direction(X[::-1])])
    return A, np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(A, axis=0), axis=1))] - extension


def _end_direction(X: np.ndarray) -> np.ndarray:
    """Unit vector from the first node with a distinct position toward x_0 (the chain's outward tangent there)."""
    d = X[0] - X[1:]
    n = np.linalg.norm(d, axis=1)
    i = np.flatnonzero(n > 1e-9)
    return d[i[0]] / n[i[0]] if len(i) else np.array([1.0, 0.0, 0.0])


def end_anchored_resample(X: np.ndarray, Y: np.ndarray, link_length: float, max_distance: float,
                          reach_tol: float | None = None, hidden=None) -> tuple[np.ndarray, int]:
    """Nodes re-placed at spacing L along the registered curve, anchored at the ends the cloud shows.

    Beyond Sec. 6.3: a slide of the nodes along the rope changes neither the mixture likelihood nor the
    local-structure term, and the smooth SPR field leaves the spacing uneven (compressed behind, stretched ahead of
    a moving rope); only the ends of the material see the slide, and only the rope's length fixes the spacing.  The
    cloud is projected onto the node polyline extended by 3 L past its ends (:func:`project_onto_chain`; points
    farther than ``max_distance`` are ignored), giving the cloud's extent [s_lo, s_hi] in arc length: the extreme
    points that have another point within L along the rope (a stray outlier near an end does not extend it).  Each
    end proposes a placement of node 0, q_tail = s_lo + L/2 and q_head = s_hi − L/2 − (N − 1) L.  If the extent
    covers the rope's length N L (within ``reach_tol``, default L), both ends are seen and q_0 is their mean.  If it
    is shorter, an end is hidden (occluded) and the proposal that moves the nodes least from the registration's own
    placement q_mid = (S_0 + S_{N−1})/2 − (N − 1) L/2 is taken: a hidden end's proposal jumps by the hidden length,
    a seen end's by the rope's motion in one frame.  That guess fails when the rope slides fast toward its hidden
    end (a lifted end pulled under an occluder: ``docs/notes/deformable.md``).  Given ``hidden`` (what the camera
    cannot see, e.g. the arm's silhouette that a robot knows from its own kinematics — CDCPD2's visibility idea),
    an end is seen exactly when the point L/2 beyond the cloud's extreme along the curve is visible: the rope ends
    there, rather than disappearing behind something.  Both seen: their mean if the extent covers the rope's length
    (within ``reach_tol``), else (rope hidden between the seen ends, e.g. under a knot's crossings) the one nearer
    q_mid, as the mean would put both ends past what the cloud shows; one: that one; none: q_mid.  Node n goes to
    arc coordinate q_n = q_0 + n L along the registered curve (extended straight past its ends by N L).

    Parameters
    ----------
    X : (N, 3) registered nodes, Y : (M, 3) cloud, link_length : L (m), max_distance : m, reach_tol : m.
    hidden : callable or None; ``hidden(P)`` for (K, 3) world points returns a (K,) bool array, True where the
        camera's view of the point is blocked.

    Returns
    -------
    (X_resampled (N, 3), number of ends used: 2 (both seen), 1 (one hidden), 0 (none: q_mid)).
    """
    L = float(link_length)
    tol = L if reach_tol is None else float(reach_tol)
    ext = 3.0 * L
    N = len(X)
    s, d = project_onto_chain(X, Y, ext)
    s = np.sort(s[d <= max_distance])
    A, arc = _extended(X, N * L)  # long enough for any placement: no node is clamped onto another
    S0, S1 = arc[1], arc[-2]  # arc coordinates of x_0 and x_{N-1}
    q0 = q_mid = 0.5 * (S0 + S1) - 0.5 * (N - 1) * L
    seen = 0
    paired = np.flatnonzero(np.diff(s) <= L)  # points with a neighbour within L along the rope
    if len(paired):
        lo, hi = s[paired[0]], s[paired[-1] + 1]  # the extremes, ignoring isolated points (stray outliers)
        q_tail, q_head = lo + 0.5 * L, hi - 0.5 * L - (N - 1) * L
        if hidden is not None:
            probes = np.stack([np.interp([lo - 0.5 * L, hi + 0.5 * L], arc, A[:, k]) for k in range(3)], axis=1)
            ok = ~np.asarray(hidden(probes), dtype=bool)
            q_seen = [q for q, v in zip((q_tail, q_head), ok) if v]
            if len(q_seen) == 2 and hi - lo < N * L - tol:
                # both ends seen, but the cloud's extent is shorter than the rope: rope is hidden between them (the
                # lower strand of a crossing); averaging would push both ends past what the cloud shows
                q0, seen = min(q_seen, key=lambda q: abs(q - q_mid)), 1
            elif q_seen:
                q0, seen = float(np.mean(q_seen)), len(q_seen)
        elif hi - lo >= N * L - tol:
            q0, seen = 0.5 * (q_tail + q_head), 2
        else:
            q0, seen = min((q_tail, q_head), key=lambda q: abs(q - q_mid)), 1
    q = np.clip(q0 + L * np.arange(N), arc[0], arc[-1])
    return np.stack([np.interp(q, arc, A[:, k]) for k in range(3)], axis=1), seen


def _sweep_links(P: np.ndarray, L: float) -> None:
    """One Gauss-Seidel sweep of pairwise link-length projections, even links then odd links, in place."""
    for a in (0, 1):
        Pb = P[a + 1::2]
        Pa = P[a::2][: len(Pb)]
        d = Pb - Pa
        corr = 0.5 * (1.0 - L / np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-12))[:, None] * d
        Pa += corr  # views into P
        Pb -= corr


def project_lengths(P: np.ndarray, link_length: float, sweeps: int = 1) -> np.ndarray:
    """Puts the chain exactly onto |x_{n+1} − x_n| = L: Gauss-Seidel sweeps, then follow-the-leader from the middle.

    ``sweeps`` rounds of pairwise projections over the even, then the odd links (position-based dynamics: they
    share a violation between both nodes but carry it only one link per sweep, so a pulled 50-link chain stays
    stretched), then follow-the-leader (as in Müller et al. 2012, "Fast simulation of inextensible hair"): from the
    middle node outward each node is moved onto the sphere of radius L around its already placed neighbour, along
    the current direction.  Exact in one pass (the Newton projection tried instead: ``docs/notes/deformable.md``).

    Parameters
    ----------
    P : (N, 3) node positions (modified in place and returned).  link_length : L (m).  sweeps : int ≥ 0.
    """
    L = float(link_length)
    for _ in range(sweeps):
        _sweep_links(P, L)
    Q = P.tolist()  # plain floats: faster than numpy rows for this sequential pass (docs/notes/deformable.md)
    mid = len(Q) // 2
    for order, step in ((range(mid, len(Q) - 1), 1), (range(mid, 0, -1), -1)):
        for n in order:
            (ax, ay, az), (bx, by, bz) = Q[n], Q[n + step]
            dx, dy, dz = bx - ax, by - ay, bz - az
            f = L / max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
            Q[n + step] = [ax + f * dx, ay + f * dy, az + f * dz]
    P[:] = Q
    return P


def separate_segments(P: np.ndarray, distance: float, link_length: float) -> np.ndarray:
    """One projection of the chain's self-contact: every pair of non-adjacent segments [p_i, p_i+1], [p_j, p_j+1]
    (j ≥ i + 2) closer than ``distance`` (m) is pushed apart along the line between their closest points, half each,
    the push shared by each segment's two end nodes by their barycentric weights (position-based dynamics).  Pairs
    whose midpoints are farther apart than ``link_length`` + ``distance`` cannot touch and are skipped.  A pair whose
    closest points coincide is pushed apart along z (the upper segment up).  P (N, 3) is modified in place and
    returned."""
    A, D = P[:-1], np.diff(P, axis=0)
    mid = A + 0.5 * D
    i, j = np.nonzero(np.triu(np.linalg.norm(mid[:, None] - mid[None], axis=2) < link_length + distance, k=2))
    if len(i) == 0:
        return P
    a, u, b, v = A[i], D[i], A[j], D[j]
    w = a - b
    uu, vv, uv = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", v, v), np.einsum("ij,ij->i", u, v)
    uw, vw = np.einsum("ij,ij->i", u, w), np.einsum("ij,ij->i", v, w)
    den = np.maximum(uu * vv - uv * uv, 1e-18)
    s = np.clip((uv * vw - vv * uw) / den, 0.0, 1.0)  # closest point parameters, clamped (segment-segment)
    t = np.clip((uv * s + vw) / np.maximum(vv, 1e-18), 0.0, 1.0)
    s = np.clip((uv * t - uw) / np.maximum(uu, 1e-18), 0.0, 1.0)
    d = (a + s[:, None] * u) - (b + t[:, None] * v)
    dist = np.linalg.norm(d, axis=1)
    hit = dist < distance
    if not np.any(hit):
        return P
    i, j, s, t, d, dist = i[hit], j[hit], s[hit], t[hit], d[hit], dist[hit]
    n = np.where(dist[:, None] > 1e-9, d / np.maximum(dist, 1e-9)[:, None],
                 np.where((P[i, 2] + P[i + 1, 2] >= P[j, 2] + P[j + 1, 2])[:, None], [0.0, 0.0, 1.0],
                          [0.0, 0.0, -1.0]))
    push = 0.5 * (distance - dist)[:, None] * n  # each segment's closest point moves by this (apart)
    for k, (wa, wb) in enumerate(((1.0 - s, s), (1.0 - t, t))):
        norm = (wa * wa + wb * wb)[:, None]
        sign = 1.0 if k == 0 else -1.0
        idx = i if k == 0 else j
        np.add.at(P, idx, sign * push * (wa[:, None] / norm))
        np.add.at(P, idx + 1, sign * push * (wb[:, None] / norm))
    return P


def refine(X_target: np.ndarray, X: np.ndarray, V: np.ndarray, duration: float, rope: VirtualRopeParams
           ) -> tuple[np.ndarray, np.ndarray]:
    """Steps the virtual rope for ``duration`` s under the tracking force of Eq. (6.1) (module docstring).

    Parameters
    ----------
    X_target : (N, 3) registration estimate x_n, m.  X, V : (N, 3) virtual nodes x̃_n (m) and velocities (m/s).
    duration : s, rounded to whole substeps (at least one).  rope : VirtualRopeParams.

    Returns
    -------
    (X (N, 3), V (N, 3)) after the last substep.
    """
    X_target = _points(X_target, "X_target", 2)
    X = _points(X, "X", len(X_target)).copy()
    V = _points(V, "V", len(X_target)).copy()
    if len(X) != len(X_target) or len(V) != len(X_target):
        raise ValueError(f"X_target, X, V must have the same number of rows, got {len(X_target)}, {len(X)}, {len(V)}")
    h, m, L = rope.dt, rope.node_mass, rope.link_length
    kp = rope.kp
    denom = m + h * rope.kd + h * h * kp
    f_g = np.array([0.0, 0.0, -m * rope.gravity])  # the weight of a node
    bends = [(a, 2, 4) for a in range(4)]  # disjoint (n, n + 2) pairs as (start, gap, step) slices
    d_min = 2.0 * L * math.cos(0.5 * rope.max_bend)
    z_min = None if rope.table_height is None else rope.table_height + rope.radius
    for _ in range(max(1, int(round(duration / h)))):
        # implicit Euler of m dv/dt = K_P (x - x̃) - K_D v + m g, per node (K_P diagonal)
        V = (m * V + h * (kp * (X_target - X) + f_g)) / denom
        P = X + h * V
        for _ in range(rope.iterations):
            for a, gap, step in bends:  # bend limit |x̃_{n+1} - x̃_{n-1}| >= 2 L cos(θ_max / 2), one-sided
                Pb = P[a + gap::step]
                Pa = P[a::step][: len(Pb)]
                if len(Pb) == 0:
                    continue
                d = Pb - Pa
                dist = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
                corr = 0.5 * np.minimum(1.0 - d_min / np.maximum(dist, 1e-12), 0.0) * d
                Pa += corr  # views into P: in-place Gauss-Seidel update
                Pb -= corr
            if z_min is not None:
                np.maximum(P[:, 2], z_min, out=P[:, 2])
            if rope.self_contact:
                separate_segments(P, 2.0 * rope.radius, L)
            _sweep_links(P, L)
        V = (P - X) / h
        X = P
    project_lengths(X, L, 0)  # exact lengths at the end of the frame
    if z_min is not None:  # the table wins over the lengths (a sub-mm compromise where the chain meets it)
        np.maximum(X[:, 2], z_min, out=X[:, 2])
    return X, V


def _walk(C: np.ndarray, start: np.ndarray, L: float) -> np.ndarray:
    """A nearest-neighbour walk from ``start`` (3,) through the points C (K, 3), steps of at most 2 L after the
    first; returns the path (P, 3), ``start`` first."""
    path, left, cur = [np.asarray(start, float)], list(range(len(C))), np.asarray(start, float)
    while left:
        dd = np.linalg.norm(C[left] - cur, axis=1)
        j = int(np.argmin(dd))
        if len(path) > 1 and dd[j] > 2.0 * L:
            break
        cur = C[left.pop(j)]
        path.append(cur)
    return np.asarray(path)


def reacquire_end(X: np.ndarray, Y: np.ndarray, link_length: float, far: float, min_points: int = 8
                  ) -> tuple[np.ndarray, int | None]:
    """Re-routes a hidden end of the chain onto a strand of the cloud that the chain does not explain.

    The end prior keeps a hidden end's nodes on the straight continuation of the registered curve; if the rope's end
    re-emerges beyond the occlusion somewhere else, no node is near those points and the registration's smooth field
    does not reach them.  Here: the cloud points farther than ``far`` (m) from the node polyline are clustered
    (scikit-learn's DBSCAN, ε = L, 4 samples); the largest cluster of at least ``min_points`` is a strand.  A node
    is supported if a cloud point lies within ``far`` of it; an end whose last r ≥ 2 nodes are unsupported, whose
    last supported node x_k is within (r + 1) L of the strand, is re-routed: its r nodes are placed at spacing L along
    the path from x_k into the strand and along it (a nearest-neighbour walk through the strand's points, steps of at
    most 2 L, smoothed over three points), continued straight past the walk's end.  Of two such ends the one nearer
    the strand.  If no end is unsupported (a lagging end lying on other strands of a knot counts as supported), an
    end node within 4 L of a strand whose walk from it is at least 3 L long takes it: its last r = walk length / L
    nodes (2 ≤ r ≤ N/3) are re-routed the same way from node r in from that end.

    Parameters
    ----------
    X : (N, 3) nodes, Y : (M, 3) cloud, link_length : L (m), far : m, min_points : int.

    Returns
    -------
    (X (N, 3), the re-routed end (0 or N − 1) or None: X unchanged).
    """
    from sklearn.cluster import DBSCAN

    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    N, L = len(X), float(link_length)
    if len(Y) < min_points or N < 4:
        return X, None
    _, d = project_onto_chain(X, Y, 0.0)
    U = Y[d > far]
    if len(U) < min_points:
        return X, None
    labels = DBSCAN(eps=L, min_samples=4).fit(U).labels_
    if not np.any(labels >= 0):
        return X, None
    counts = np.bincount(labels[labels >= 0])
    if counts.max() < min_points:
        return X, None
    C = U[labels == int(np.argmax(counts))]
    dn = np.min(np.linalg.norm(X[:, None] - Y[None], axis=2), axis=1)
    supported = dn <= far
    if not np.any(supported):
        return X, None
    best = None
    for end in (0, N - 1):
        order = np.arange(N) if end == 0 else np.arange(N)[::-1]
        r = int(np.argmax(supported[order]))  # unsupported nodes at this end
        if r < 2:
            continue
        k = int(order[r])
        gap = float(np.min(np.linalg.norm(C - X[k], axis=1)))
        if gap <= (r + 1) * L and (best is None or gap < best[3]):
            best = (end, r, k, gap)
    if best is None:  # no hidden end: an end that lies beside the strand (it was dragged elsewhere unseen)
        for end in (0, N - 1):
            gap = float(np.min(np.linalg.norm(C - X[end], axis=1)))
            length = float(np.sum(np.linalg.norm(np.diff(_walk(C, X[end], L), axis=0), axis=1)))
            r = int(min(max(round(length / L), 2), N // 3))
            if gap <= 4.0 * L and length >= 3.0 * L and (best is None or gap < best[3]):
                best = (end, r, r if end == 0 else N - 1 - r, gap)
    if best is None:
        return X, None
    end, r, k, _ = best
    P = _walk(C, X[k], L)
    if len(P) >= 4:  # smooth the walk's zig-zag through the voxels (the start stays at x_k)
        P[1:-1] = (P[:-2] + P[1:-1] + P[2:]) / 3.0
    P = P[np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-9]]
    if len(P) < 2:
        return X, None
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    u = (P[-1] - P[-2]) / np.linalg.norm(P[-1] - P[-2])
    q = L * np.arange(1, r + 1)
    new = np.stack([np.interp(q, arc, P[:, i]) for i in range(3)], axis=1)
    beyond = q > arc[-1]
    new[beyond] = P[-1] + (q[beyond] - arc[-1])[:, None] * u
    out = X.copy()
    out[np.arange(k + 1, N) if end == N - 1 else np.arange(k - 1, -1, -1)] = new
    return out, end


def remove_isolated_points(Y: np.ndarray, radius: float, neighbors: int) -> np.ndarray:
    """The points of Y (M, 3) with at least ``neighbors`` other points of Y within ``radius`` (m): a radius outlier
    filter (scipy's ``cKDTree.query_ball_point``; open3d's ``remove_radius_outlier`` with ``nb_points = neighbors``
    keeps the same points).  (M', 3), M' ≤ M, in Y's order."""
    if len(Y) == 0:
        return Y
    counts = cKDTree(Y).query_ball_point(Y, radius, return_length=True)
    return Y[counts > neighbors]  # the count includes the point itself


def observer_step(state: ObserverState, Y: np.ndarray, params: ObserverParams, hidden=None
                  ) -> tuple[ObserverState, StepInfo]:
    """One frame of Algorithm 1: register the estimate onto Y, then refine it physically for one period.

    Parameters
    ----------
    state : ObserverState before the frame.  Y : (M, 3) cloud in m (finite).  params : ObserverParams.
    hidden : optional visibility test of the end prior (:func:`end_anchored_resample`).

    Returns
    -------
    (new state, StepInfo).  With M < ``min_points`` or a failed registration the frame is missed: ``healthy`` is
    False and the state is held (velocities zeroed) or, with ``params.missing_frame == "predict"`` and a target
    from an earlier frame, the virtual rope is stepped one period toward that target (:func:`_missed`).
    """
    Y = _points(Y, "Y")
    if params.outlier_radius > 0:
        Y = remove_isolated_points(Y, params.outlier_radius, params.outlier_neighbors)
    if len(Y) < params.min_points:
        return _missed(state, params, f"{len(Y)} points < min_points = {params.min_points}")
    t0 = time.perf_counter()
    try:
        X_reg, sigma2 = register_nodes(state.X, Y, state.sigma2, params)
    except ValueError as e:  # e.g. every point explained as an outlier
        return _missed(state, params, str(e))
    t1 = time.perf_counter()
    if params.end_prior:
        X_reg, _ = end_anchored_resample(X_reg, Y, params.rope.link_length,
                                         2.0 * params.rope.radius + 2.0 * math.sqrt(sigma2), hidden=hidden)
    if params.reacquire:
        X_reg, _ = reacquire_end(X_reg, Y, params.rope.link_length,
                                 2.0 * params.rope.radius + 2.0 * math.sqrt(sigma2) + params.rope.link_length)
    t2 = time.perf_counter()
    timing = dict(registration_ms=1e3 * (t1 - t0), end_prior_ms=1e3 * (t2 - t1))
    if not params.refine:
        return _checked(state, X_reg, (X_reg - state.X) / params.period, sigma2, StepInfo(True, X_reg, **timing),
                        params)
    X, V = refine(X_reg, state.X, state.V, params.period, params.rope)
    return _checked(state, X, V, sigma2, StepInfo(True, X_reg, refinement_ms=1e3 * (time.perf_counter() - t2),
                                                  **timing), params)


def _held(state: ObserverState) -> ObserverState:
    return ObserverState(state.X.copy(), np.zeros_like(state.V), state.sigma2, state.X_target)


def _missed(state: ObserverState, params: ObserverParams, reason: str) -> tuple[ObserverState, StepInfo]:
    """A frame without a registration (``reason``): the held state, or with ``missing_frame == "predict"`` the
    virtual rope stepped one period toward ``state.X_target`` (held if there is none or the step is not finite).
    ``healthy`` is False either way."""
    if params.missing_frame == "predict" and state.X_target is not None:
        if params.refine:
            X, V = refine(state.X_target, state.X, state.V, params.period, params.rope)
        else:  # the estimate is the registration itself: it moves to the last target
            X, V = state.X_target.copy(), np.zeros_like(state.V)
        if np.all(np.isfinite(X)) and np.all(np.isfinite(V)):
            return (ObserverState(X, V, state.sigma2, state.X_target),
                    StepInfo(False, state.X_target.copy(), reason=f"{reason}; predicted"))
    return _held(state), StepInfo(False, state.X.copy(), reason=reason)


def _checked(state: ObserverState, X, V, sigma2, info: StepInfo, params: ObserverParams
             ) -> tuple[ObserverState, StepInfo]:
    """The new state (its target the frame's registration), or the missed frame's if anything came out
    non-finite."""
    if np.all(np.isfinite(X)) and np.all(np.isfinite(V)) and math.isfinite(sigma2):
        return ObserverState(X, V, sigma2, info.X_registered), info
    return _missed(state, params, "non-finite estimate")
