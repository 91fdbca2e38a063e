"""Procedural point sets for registration experiments: a fish contour, a character-like stroke figure, 3-D curves,
and CHUI-style perturbations (smooth random deformation, occlusion, uniform outliers).

The CHUI synthetic data of Chui & Rangarajan (the benchmark of dissertation Sec. 4.5, Figs. 4.9-4.14) is not
redistributable here, so the project generates shapes of the same kind and size: a closed fish-like contour of 98
points and a Chinese-character-like figure of 105 points on open strokes.  Every generator returns sets normalised
to zero mean and unit total variance (mean squared distance to the centroid = 1).
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["normalize", "fish", "character", "curve3d", "deform", "occlude", "add_outliers", "make_trial"]

# Fish outline (counter-clockwise from the snout): body, dorsal bump, tail fork, belly.
_FISH = np.array([
    [3.0, 0.0], [2.6, 0.45], [1.9, 0.8], [1.0, 1.05], [0.2, 1.25], [-0.3, 1.15], [-0.9, 0.8], [-1.6, 0.45],
    [-2.1, 0.2], [-2.8, 0.9], [-3.1, 0.95], [-2.75, 0.0], [-3.1, -0.95], [-2.8, -0.9], [-2.1, -0.2],
    [-1.6, -0.45], [-0.9, -0.75], [-0.2, -0.95], [0.6, -0.9], [1.4, -0.8], [2.2, -0.55], [2.7, -0.3],
])

# Character-like figure (in the spirit of 木/永): strokes as polylines.
_STROKES = [
    np.array([[-1.0, 0.55], [1.0, 0.6]]),  # horizontal
    np.array([[0.0, 1.3], [0.02, -1.2], [-0.2, -1.05]]),  # vertical with hook
    np.array([[-0.05, 0.45], [-0.5, -0.1], [-1.05, -0.6]]),  # left-falling
    np.array([[0.05, 0.45], [0.55, -0.15], [1.1, -0.55]]),  # right-falling
    np.array([[-0.65, 1.05], [-0.45, 0.85]]),  # dot
]


def normalize(X: np.ndarray) -> np.ndarray:
    """X with zero mean and unit total variance (mean squared distance to the centroid = 1)."""
    X = np.asarray(X, dtype=float)
    Xc = X - X.mean(axis=0)
    return Xc / np.sqrt(np.mean(np.sum(Xc**2, axis=1)))


def _resample_closed(P: np.ndarray, n: int) -> np.ndarray:
    """n points equally spaced in arc length on the periodic cubic spline through the rows of P."""
    Q = np.vstack([P, P[:1]])
    t = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))]
    spl = CubicSpline(t, Q, bc_type="periodic")
    fine = spl(np.linspace(0.0, t[-1], 20 * n, endpoint=False))
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(np.vstack([fine, fine[:1]]), axis=0), axis=1))]
    return np.stack([np.interp(np.linspace(0.0, s[-1], n, endpoint=False), s, fine[np.arange(len(s)) % len(fine), d])
                     for d in range(P.shape[1])], axis=1)


def _resample_polyline(P: np.ndarray, n: int) -> np.ndarray:
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, P[:, d]) for d in range(P.shape[1])], axis=1)


def fish(n: int = 98) -> np.ndarray:
    """A closed fish-like contour of n points (equal arc-length spacing), normalised.  Returns (n, 2)."""
    if n < 8:
        raise ValueError(f"n must be >= 8, got {n}")
    return normalize(_resample_closed(_FISH, n))


def character(n: int = 105) -> np.ndarray:
    """A character-like figure of five strokes, n points shared by stroke length, normalised.  Returns (n, 2)."""
    lengths = np.array([np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in _STROKES])
    if n < 2 * len(_STROKES):
        raise ValueError(f"n must be >= {2 * len(_STROKES)}, got {n}")
    counts = np.maximum(2, np.round(n * lengths / lengths.sum()).astype(int))
    counts[np.argmax(counts)] += n - counts.sum()
    return normalize(np.vstack([_resample_polyline(s, c) for s, c in zip(_STROKES, counts)]))


def curve3d(rng: np.random.Generator, n: int = 50, length: float = 1.0, wiggle: float = 1.0) -> np.ndarray:
    """A smooth random open 3-D curve (a rope's centre line) of the given length with n equally spaced nodes.

    The curve is a low-frequency random Fourier path; ``wiggle`` scales its curvature (0: a straight line).
    Not normalised: it starts at the origin and is in the units of ``length``.  Returns (n, 3).
    """
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    u = np.linspace(0.0, 1.0, 40 * n)
    path = np.outer(u, [1.0, 0.0, 0.0])
    for f in (1, 2, 3):
        a = rng.normal(size=(2, 3)) * wiggle * 0.25 / f
        a[:, 2] *= 0.3  # ropes lie mostly flat
        path = path + np.outer(np.sin(np.pi * f * u), a[0]) + np.outer(1 - np.cos(np.pi * f * u), a[1])
    P = _resample_polyline(path, n)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    return (P - P[0]) * (length / seg)


def deform(X: np.ndarray, rng: np.random.Generator, level: float, n_ctrl: int = 8, width: float = 0.7) -> np.ndarray:
    """A smooth random non-rigid warp of X (normalised units): X + Σ_j a_j exp(-|x - c_j|²/(2 width²)).

    Centres c_j are drawn from X, amplitudes a_j ~ N(0, (0.12 level)² I): level 1-5 spans mild to strong bending,
    like CHUI's deformation levels.
    """
    X = np.asarray(X, dtype=float)
    c = X[rng.choice(len(X), size=n_ctrl, replace=len(X) < n_ctrl)]
    a = rng.normal(scale=0.12 * level, size=(n_ctrl, X.shape[1]))
    g = np.exp(-np.sum((X[:, None, :] - c[None]) ** 2, axis=-1) / (2.0 * width**2))
    return X + g @ a


def occlude(Y: np.ndarray, rng: np.random.Generator, fraction: float) -> np.ndarray:
    """Indices (sorted) of the points of Y kept when the ``fraction`` of its points nearest to a random point of Y
    is removed (one contiguous missing part, like CHUI's occlusion)."""
    n_drop = int(round(fraction * len(Y)))
    if n_drop <= 0:
        return np.arange(len(Y))
    seed = Y[rng.integers(len(Y))]
    drop = np.argsort(np.linalg.norm(Y - seed, axis=1), kind="stable")[:n_drop]
    return np.setdiff1d(np.arange(len(Y)), drop)


def add_outliers(Y: np.ndarray, rng: np.random.Generator, ratio: float, margin: float = 0.2) -> np.ndarray:
    """Y with round(ratio · len(Y)) uniform points in Y's bounding box grown by ``margin`` of its size.  (M', D)."""
    n = int(round(ratio * len(Y)))
    lo, hi = Y.min(axis=0), Y.max(axis=0)
    pad = margin * (hi - lo)
    return np.vstack([Y, rng.uniform(lo - pad, hi + pad, size=(n, Y.shape[1]))])


def make_trial(shape: str, family: str, level: float, base_deformation: float, seed) -> tuple:
    """(X, Y, X*) of one trial; ``seed`` seeds ``np.random.default_rng``."""
    rng = np.random.default_rng(seed)
    X = fish() if shape == "fish" else character()
    truth = deform(X, rng, level if family == "deformation" else base_deformation)
    if family == "occlusion":
        Y = truth[occlude(truth, rng, level)]
    elif family == "outliers":
        Y = add_outliers(truth, rng, level)
    else:
        Y = truth
    return X, Y, truth
