"""Wire-harness failure detection from a rope estimate (Ch. 6, Fig. 6.19), plain numpy.

The observer's nodes X (N, 3) (or, for the evaluation, the simulated rope's link centres) are read as a polyline.  A
fixture is **seated** when the polyline passes within ``seat_tolerance`` of its slot centre in the board's plane and
below the posts' tops there; a span between consecutive route points (the connector, then the slots) is **loose**
when the polyline's length between the points where it passes them exceeds ``slack_ratio`` times their straight
distance.  The same functions give the skill's verdicts (on the estimate) and the truth (on the simulated rope), so
detection is scored like for like.  Lengths in m.
"""

from dataclasses import dataclass

import numpy as np

from leafsystems.common.checks import as_points, check_scalar

__all__ = ["Passage", "passage", "arc_lengths", "HarnessVerdict", "assess", "node_at_arc"]


@dataclass
class Passage:
    """Where the polyline passes a board point c: ``distance`` (m) in the x-y plane from c to the polyline,
    ``arc`` (m) the arc length from node 0 of its nearest point, ``height`` (m) that point's z, ``node`` the nearest
    node's index."""

    distance: float
    arc: float
    height: float
    node: int


def arc_lengths(X: np.ndarray) -> np.ndarray:
    """(N,) cumulative polyline length from node 0 to each node (3-D), m."""
    X = as_points(X, "X", dim=3, min_points=2)
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))]


def passage(X: np.ndarray, c, from_arc: float = -np.inf) -> Passage:
    """The polyline's nearest approach (in x-y) to the board point ``c`` (2,) among its points at arc length
    ``from_arc`` or beyond (m from node 0; the part of the wire after the previous fixture): :class:`Passage`."""
    X = as_points(X, "X", dim=3, min_points=2)
    c = np.asarray(c, float).reshape(-1)[:2]
    s = arc_lengths(X)
    A, B = X[:-1], X[1:]
    d = B[:, :2] - A[:, :2]
    dd = np.einsum("ij,ij->i", d, d)
    u = np.where(dd > 0, np.einsum("ij,ij->i", c - A[:, :2], d) / np.where(dd > 0, dd, 1.0), 0.0)
    seg = np.diff(s)
    u_min = np.where(seg > 0, (float(from_arc) - s[:-1]) / np.where(seg > 0, seg, 1.0), 0.0)
    u = np.clip(u, np.clip(u_min, 0.0, 1.0), 1.0)  # segments wholly before from_arc keep only their end point
    P = A + u[:, None] * (B - A)
    dist = np.linalg.norm(P[:, :2] - c, axis=1)
    dist[s[1:] < float(from_arc)] = np.inf
    if not np.isfinite(dist).any():
        dist[-1] = np.linalg.norm(P[-1, :2] - c)  # from_arc beyond the wire's end: its last point
    k = int(np.argmin(dist))
    arc = s[k] + u[k] * (s[k + 1] - s[k])
    return Passage(float(dist[k]), float(arc), float(P[k, 2]), int(k if u[k] < 0.5 else k + 1))


@dataclass
class HarnessVerdict:
    """Per fixture ``seated`` (F,) bool, per span ``ratio`` (F,) (polyline length over straight distance; span j
    ends at fixture j, span 0 starts at the connector) and ``loose`` (F,) bool, and ``passages`` (the fixtures')."""

    seated: np.ndarray
    ratio: np.ndarray
    loose: np.ndarray
    passages: list

    @property
    def ok(self) -> np.ndarray:
        """(F,) fixture seated and its incoming span not loose."""
        return self.seated & ~self.loose


def assess(X: np.ndarray, anchor, slots, seat_tolerance: float, post_height: float, slack_ratio: float,
           anchor_arc: float = 0.0) -> HarnessVerdict:
    """Verdicts for the route ``anchor`` (2,) → ``slots`` (F, 2) on the polyline ``X`` (N, 3).

    ``anchor_arc``: the arc length (m from node 0) at which the wire leaves the connector (its link 0 is held there:
    −L/2, the link's start, for nodes at the link centres).  Each fixture's passage is sought on the wire beyond the
    previous fixture's (so a free end lying near a fixture is not taken for the routed wire); a span of zero length
    along the wire (a wire routed out of order) counts as loose.
    """
    tol = check_scalar("seat_tolerance", seat_tolerance, positive=True)
    h = check_scalar("post_height", post_height, positive=True)
    ratio_max = check_scalar("slack_ratio", slack_ratio, positive=True)
    slots = np.asarray(slots, float).reshape(-1, 2)
    route = np.vstack([np.asarray(anchor, float).reshape(2), slots])
    ps, arc = [], float(anchor_arc)
    for c in slots:  # each fixture on the wire beyond the previous one's passage (the route's order along the wire)
        ps.append(passage(X, c, from_arc=arc))
        arc = ps[-1].arc
    seated = np.array([p.distance <= tol and p.height <= h for p in ps], bool)
    arcs = np.r_[float(anchor_arc), [p.arc for p in ps]]
    straight = np.linalg.norm(np.diff(route, axis=0), axis=1)
    along = np.diff(arcs)
    ratio = np.where(along > 1e-9, along / np.maximum(straight, 1e-9), np.inf)
    return HarnessVerdict(seated, ratio, ratio > ratio_max, ps)


def node_at_arc(X: np.ndarray, arc: float, at_least: bool = False) -> int:
    """The node of ``X`` (N, 3) whose arc length from node 0 is nearest ``arc`` (m); with ``at_least`` the first
    node at or beyond it (the last node if none is)."""
    s = arc_lengths(X)
    if at_least:
        return int(min(np.searchsorted(s, float(arc) - 1e-12), len(s) - 1))
    return int(np.argmin(np.abs(s - float(arc))))
