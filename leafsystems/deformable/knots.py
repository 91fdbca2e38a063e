"""Which knot a rope is tied in: the Alexander polynomial of the rope closed through far points.

A knot is a closed curve; an open rope is closed first (:func:`close_rope`): both ends are carried out to infinity in
one direction and joined there.  A direction whose rays pass through the knotted part can tie a knot of its own, so
:func:`knot_type` closes the rope in several random directions and takes the majority (the stochastic closure of the
knot-theory literature on open chains); for a rope whose ends are pulled apart nearly every direction agrees.

The invariant (:func:`alexander_polynomial`) of a closed polygon V (M, 3):

1. A generic projection: V is rotated by a random rotation (``seed``) and projected on its x-y plane, with z the
   height toward the viewer; the rotation is re-drawn until no crossing lies within ``eps`` of a segment's end and
   no two strands cross at equal height (a non-generic view).
2. The crossing diagram: every pair of non-adjacent segments that cross in the projection, with which strand is over
   (the larger z at the crossing) and the crossing's sign (the right-hand rule on the over and under directions).
3. The arcs: the diagram cut at every under-passage, numbered along the curve; crossing c has over arc i, the under
   arc j that arrives at it and the under arc k that leaves it.
4. The Alexander matrix (n × n for n crossings): row c has 1 − t at column i and, for a positive crossing, t at j
   and −1 at k (for a negative one −1 at j and t at k; the entries add up when arcs coincide).  Δ(t) is the
   determinant of the matrix with its last row and column removed, computed exactly over the integers (fraction-free
   Bareiss elimination on integer polynomials), normalised to the lowest power t⁰ and sign Δ(1) = +1.

Δ is a knot invariant: unknot 1, trefoil t² − t + 1 → (1, −1, 1), figure-eight (−1, 3, −1), 5₁ (1, −1, 1, −1, 1),
5₂ (2, −3, 2); a square or a granny knot (1, −2, 3, −2, 1), the trefoil's square (the product of the factors' Δ).
It tells these apart but not every pair of knots (a knot with Δ = 1 need not be the unknot); :func:`knot_type` names
the common ones.
"""
from __future__ import annotations

import math

import numpy as np

from leafsystems.common.checks import as_points, check_count

KNOWN = {
    (1,): "unknot",
    (1, -1, 1): "trefoil",
    (-1, 3, -1): "figure_eight",
    (1, -1, 1, -1, 1): "cinquefoil",
    (2, -3, 2): "three_twist",
    (1, -2, 3, -2, 1): "square_or_granny",
    (-2, 5, -2): "stevedore",
}


# ----------------------------------------------------------------------------------------------------------------
# Integer polynomials as tuples of Python ints, lowest power first


def _trim(p: list) -> list:
    while len(p) > 1 and p[-1] == 0:
        p = p[:-1]
    return p


def _mul(a: list, b: list) -> list:
    out = [0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        if x:
            for j, y in enumerate(b):
                out[i + j] += x * y
    return _trim(out)


def _sub(a: list, b: list) -> list:
    n = max(len(a), len(b))
    return _trim([(a[i] if i < len(a) else 0) - (b[i] if i < len(b) else 0) for i in range(n)])


def _exact_div(a: list, b: list) -> list:
    """a / b for integer polynomials when b divides a exactly (Bareiss guarantees it); ValueError otherwise."""
    a, b = _trim(list(a)), _trim(list(b))
    if b == [0]:
        raise ZeroDivisionError("division by the zero polynomial")
    if a == [0]:
        return [0]
    q = [0] * max(1, len(a) - len(b) + 1)
    r = list(a)
    for k in range(len(a) - len(b), -1, -1):
        c, rem = divmod(r[k + len(b) - 1], b[-1])
        if rem:
            raise ValueError("inexact polynomial division")
        q[k] = c
        for j, y in enumerate(b):
            r[k + j] -= c * y
    if any(r):
        raise ValueError("inexact polynomial division")
    return _trim(q)


def _det(M: list[list[list]]) -> list:
    """Determinant of a square matrix of integer polynomials (fraction-free Bareiss elimination)."""
    n = len(M)
    if n == 0:
        return [1]
    A = [[list(e) for e in row] for row in M]
    sign, prev = 1, [1]
    for k in range(n - 1):
        if A[k][k] == [0]:
            swap = next((i for i in range(k + 1, n) if A[i][k] != [0]), None)
            if swap is None:
                return [0]
            A[k], A[swap] = A[swap], A[k]
            sign = -sign
        for i in range(k + 1, n):
            for j in range(k + 1, n):
                A[i][j] = _exact_div(_sub(_mul(A[i][j], A[k][k]), _mul(A[i][k], A[k][j])), prev)
            A[i][k] = [0]
        prev = A[k][k]
    return [sign * c for c in A[n - 1][n - 1]]


def _normalise(p: list) -> tuple:
    p = _trim(list(p))
    while len(p) > 1 and p[0] == 0:
        p = p[1:]
    if sum(p) < 0:
        p = [-c for c in p]
    return tuple(int(c) for c in p)


# ----------------------------------------------------------------------------------------------------------------
# Diagram


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def crossings(V: np.ndarray, eps: float = 1e-9) -> list[tuple[float, float, int]] | None:
    """The crossings of the closed polygon V (M, 3) seen along −z (projection on x-y): a list of (p_over, p_under,
    sign), p the curve parameter (segment index + fraction along it) of the over and the under strand.  None if the
    view is not generic (a crossing within ``eps`` of a segment end, or strands at equal height there)."""
    M = len(V)
    A, B = V, np.roll(V, -1, axis=0)
    D = B - A
    i, j = np.triu_indices(M, k=2)
    keep = ~((i == 0) & (j == M - 1))  # the first and the last segment are adjacent
    i, j = i[keep], j[keep]
    d1, d2 = D[i, :2], D[j, :2]
    den = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    r = A[j, :2] - A[i, :2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r[:, 0] * d2[:, 1] - r[:, 1] * d2[:, 0]) / den
        u = (r[:, 0] * d1[:, 1] - r[:, 1] * d1[:, 0]) / den
    scale = float(np.abs(D[:, :2]).max()) or 1.0
    parallel = np.abs(den) <= eps * scale * scale
    near = (np.abs(s) < eps) | (np.abs(s - 1) < eps) | (np.abs(u) < eps) | (np.abs(u - 1) < eps)
    hit = (s > 0) & (s < 1) & (u > 0) & (u < 1)
    if np.any(hit & parallel) or np.any(near & (s > -eps) & (s < 1 + eps) & (u > -eps) & (u < 1 + eps)):
        return None
    out = []
    for k in np.flatnonzero(hit & ~parallel):
        a, b, sa, ub = int(i[k]), int(j[k]), float(s[k]), float(u[k])
        za, zb = A[a, 2] + sa * D[a, 2], A[b, 2] + ub * D[b, 2]
        if abs(za - zb) <= eps * max(1.0, abs(za), abs(zb)):
            return None
        (po, do), (pu, du) = ((a + sa, D[a]), (b + ub, D[b])) if za > zb else ((b + ub, D[b]), (a + sa, D[a]))
        sign = 1 if do[0] * du[1] - do[1] * du[0] > 0 else -1  # right-handed: under crosses over from right to left
        out.append((po, pu, sign))
    return out


def alexander_polynomial(V, seed: int = 0, eps: float = 1e-9, max_views: int = 50) -> tuple:
    """Δ(t) of the closed polygon V (M, 3) (M ≥ 3; V[0] is not repeated at the end), normalised (module docstring):
    a tuple of integer coefficients, lowest power first."""
    V = as_points(V, "V", dim=3, min_points=3)
    rng = np.random.default_rng(seed)
    for _ in range(max_views):
        X = V @ _random_rotation(rng).T
        cr = crossings(X, eps)
        if cr is not None:
            break
    else:
        raise ValueError(f"V: no generic projection found in {max_views} views (a polygon that meets itself?)")
    n = len(cr)
    if n == 0:
        return (1,)
    under = np.array([c[1] for c in cr])
    order = np.argsort(under)
    rank = np.empty(n, int)
    rank[order] = np.arange(n)  # crossing c is the rank[c]-th under-passage along the curve
    sorted_under = under[order]
    M = [[[0] for _ in range(n)] for _ in range(n)]

    def add(row, col, poly):
        M[row][col] = _sub(M[row][col], [-c for c in poly])

    for c, (po, pu, sign) in enumerate(cr):
        over_arc = int(np.searchsorted(sorted_under, po) - 1) % n  # arc k runs from under-passage k to k + 1
        k_out = rank[c]
        k_in = (rank[c] - 1) % n
        add(c, over_arc, [1, -1])
        if sign > 0:
            add(c, k_in, [0, 1])
            add(c, k_out, [-1])
        else:
            add(c, k_in, [-1])
            add(c, k_out, [0, 1])
    minor = [row[:-1] for row in M[:-1]]
    return _normalise(_det(minor))


def close_rope(X, direction, reach: float = 10.0) -> np.ndarray:
    """The open rope X (N, 3) closed at infinity in ``direction`` (3,): both ends carried out along it to ``reach``
    times the rope's extent and joined there.  Returns the closed polygon (N + 2, 3)."""
    X = as_points(X, "X", dim=3, min_points=3)
    u = np.asarray(direction, float)
    if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-12:
        raise ValueError(f"direction must be a finite non-zero (3,) vector, got {direction!r}")
    if not (math.isfinite(reach) and reach > 1):
        raise ValueError(f"reach must be a finite number > 1, got {reach!r}")
    extent = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0))) or 1.0
    d = reach * extent * u / np.linalg.norm(u)
    return np.vstack([X, X[-1] + d, X[0] + d])


def knot_type(X, closed: bool = False, closures: int = 15, seed: int = 0) -> tuple[str, tuple, float]:
    """(name, Δ, agreement) of the rope X (N, 3).  An open rope (``closed`` False) is closed at infinity in
    ``closures`` random directions (:func:`close_rope`; a direction through the knotted part can add a knot of its
    own) and Δ is the most frequent of theirs; ``agreement`` is the fraction of closures that gave it (1.0 for a
    closed curve).  The name is from :data:`KNOWN`, else ``"unknown"``."""
    if closed:
        delta, agree = alexander_polynomial(X, seed=seed), 1.0
    else:
        closures = check_count("closures", closures, 1)
        rng = np.random.default_rng(seed)
        votes: dict[tuple, int] = {}
        for k in range(closures):
            delta = alexander_polynomial(close_rope(X, rng.normal(size=3)), seed=seed + k)
            votes[delta] = votes.get(delta, 0) + 1
        delta = max(votes, key=votes.get)
        agree = votes[delta] / closures
    return KNOWN.get(delta, "unknown"), delta, agree
