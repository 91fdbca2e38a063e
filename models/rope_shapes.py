"""Rope shapes for the rope tasks (plain numpy): a chain's link centres from its headings, the inextensible path of a
strand wound around a pin, the distance between two chains after the best planar rigid alignment, and open knotted
curves (a rope tied in a trefoil or a figure-eight with its ends pulled out) with the chain's joints along a curve."""

import numpy as np

__all__ = ["polyline_nodes", "wind_path", "planar_fit", "aligned_error", "heading_at", "unwrap_to", "self_crossings",
           "open_knot_curve", "chain_along"]


def polyline_nodes(p0, headings: np.ndarray, L: float) -> np.ndarray:
    """Link centres (N, 2) of a planar chain starting at p0 (2,) with link headings (N,) rad and link length L."""
    d = np.column_stack([np.cos(headings), np.sin(headings)]) * L
    ends = np.asarray(p0, float) + np.vstack([np.zeros(2), np.cumsum(d, axis=0)])
    return 0.5 * (ends[1:] + ends[:-1])



def wind_path(q, u, ell: float, radius: float, side: float, phis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inextensible path of a strand's end wound around a pin (plane): the strand leaves the tangent point q (2,)
    along u (2,, unit) with free length ell; the pin (centre-line radius ``radius``) lies on the ``side`` (+1 left,
    −1 right of u).  Returns end points (P, 2) and the rotation side·φ (P,) of the strand at each φ.

    End(φ) = c + Rot(side φ)(q − c) + (ell − radius φ) Rot(side φ) u,  c = q + side · radius · rot90(u).
    """
    q, u = np.asarray(q, float), np.asarray(u, float)
    n = np.array([-u[1], u[0]])
    c = q + side * radius * n
    out = []
    for phi in phis:
        a = side * phi
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        out.append(c + R @ (q - c) + (ell - radius * phi) * (R @ u))
    return np.array(out), side * np.asarray(phis, float)



def planar_fit(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The x-y of G (N, ≥2) moved by the planar rigid motion that best fits it onto X's (N, ≥2) (least squares,
    node to node: Kabsch in x-y), (N, 2)."""
    a, b = G[:, :2] - G[:, :2].mean(0), X[:, :2] - X[:, :2].mean(0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = (U @ D @ Vt).T
    return (a @ R.T) + X[:, :2].mean(0)


def aligned_error(X: np.ndarray, G: np.ndarray) -> float:
    """Mean node distance (m) after the best planar rigid motion of G (N, 3) onto X (N, 3) (:func:`planar_fit`)."""
    return float(np.mean(np.linalg.norm(np.column_stack([planar_fit(G, X), G[:, 2]]) - X, axis=1)))


def heading_at(X: np.ndarray, n: int) -> float:
    """Heading (rad) of the chain X (N, ≥2) at node n, from its neighbours (one-sided at the ends)."""
    a, b = X[max(n - 1, 0)], X[min(n + 1, len(X) - 1)]
    return float(np.arctan2(b[1] - a[1], b[0] - a[0]))


def unwrap_to(h: float, ref: float) -> float:
    """The angle h (rad) moved by whole turns to within π of ``ref``."""
    return float(h + 2 * np.pi * np.round((ref - h) / (2 * np.pi)))


def self_crossings(X: np.ndarray) -> np.ndarray:
    """Pairs (i, j), j ≥ i + 2, of chain segments [x_i, x_i+1], [x_j, x_j+1] whose x-y projections cross.

    Parameters
    ----------
    X : (N, 3) link centres, m.

    Returns
    -------
    (K, 2) int array (K = 0: the rope does not cross itself seen from above).
    """
    P = np.asarray(X, dtype=float)[:, :2]
    a, d = P[:-1], np.diff(P, axis=0)  # segment starts and directions, (N - 1, 2)

    def side(o, u, q):  # sign of the cross product u × (q - o), broadcast over segment pairs
        return np.sign(u[..., 0] * (q[..., 1] - o[..., 1]) - u[..., 1] * (q[..., 0] - o[..., 0]))

    A, U = a[:, None], d[:, None]
    B, V = a[None, :], d[None, :]
    cross = ((side(A, U, B) * side(A, U, B + V) < 0) & (side(B, V, A) * side(B, V, A + U) < 0))
    i, j = np.nonzero(np.triu(cross, k=2))
    return np.column_stack([i, j])


def open_knot_curve(kind: str, size: float, tail: float, lift: float = 1.5, samples: int = 600) -> np.ndarray:
    """A knotted open curve (K, 3), m: the closed ``kind`` ("trefoil": (sin t + 2 sin 2t, cos t − 2 cos 2t,
    −sin 3t); "figure_eight": ((2 + cos 2t) cos 3t, (2 + cos 2t) sin 3t, sin 4t)) scaled by ``size`` in x-y and
    ``lift`` · ``size`` in z (strands apart at the crossings), cut open on its outer part and both ends carried out
    radially (in the plane of the end) by ``tail``; lowest point at z = 0."""
    t = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    if kind == "trefoil":
        V, cut = np.c_[np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)], samples // 15
    elif kind == "figure_eight":
        V, cut = np.c_[(2 + np.cos(2 * t)) * np.cos(3 * t), (2 + np.cos(2 * t)) * np.sin(3 * t), np.sin(4 * t)], 0
    else:
        raise ValueError(f"kind must be 'trefoil' or 'figure_eight', got {kind!r}")
    if not (np.isfinite(size) and size > 0 and np.isfinite(tail) and tail >= 0):
        raise ValueError(f"size must be > 0 and tail >= 0 (m), got {size!r}, {tail!r}")
    V = V * [size, size, lift * size]
    W = np.roll(V, -cut, axis=0)
    c = V.mean(axis=0)
    ends = []
    for p in (W[0], W[-1]):
        r = np.r_[(p - c)[:2] / np.linalg.norm((p - c)[:2]), 0.0]
        ends.append(p + np.linspace(0.0, tail, 60)[1:, None] * r)
    C = np.vstack([ends[0][::-1], W, ends[1]])
    return C - [0.0, 0.0, C[:, 2].min()]


def chain_along(curve: np.ndarray, link_length: float, n_links: int) -> np.ndarray:
    """Joint points (n_links + 1, 3) of a chain of rigid links laid along the polyline ``curve`` (K, 3) from its
    start: each next point is the first point of the curve beyond the last one at chord distance ``link_length``.
    ValueError if the curve is too short."""
    C = np.asarray(curve, float)
    fine = int(max(20, 8 * n_links))
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))]
    ss = np.linspace(0.0, arc[-1], fine * 50)
    P = np.stack([np.interp(ss, arc, C[:, k]) for k in range(3)], axis=1)
    J, i = [P[0]], 0
    for _ in range(n_links):
        d = np.linalg.norm(P[i:] - J[-1], axis=1)
        k = np.flatnonzero(d >= link_length)
        if len(k) == 0:
            raise ValueError(f"curve too short for {n_links} links of {link_length} m")
        i += int(k[0])
        J.append(P[i])
    return np.array(J)
