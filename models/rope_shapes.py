"""Planar rope shapes for the rope tasks (plain numpy): a chain's link centres from its headings, the inextensible path
of a strand wound around a pin, and the distance between two chains after the best planar rigid alignment."""

import numpy as np

__all__ = ["polyline_nodes", "wind_path", "aligned_error", "self_crossings"]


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



def aligned_error(X: np.ndarray, G: np.ndarray) -> float:
    """Mean node distance (m) after the best planar rigid motion of G (N, 3) onto X (N, 3) (Kabsch in x-y)."""
    a, b = G[:, :2] - G[:, :2].mean(0), X[:, :2] - X[:, :2].mean(0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = (U @ D @ Vt).T
    G2 = (a @ R.T) + X[:, :2].mean(0)
    return float(np.mean(np.linalg.norm(np.column_stack([G2, G[:, 2]]) - X, axis=1)))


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
