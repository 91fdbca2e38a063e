"""Argument checks shared by the skills: each returns the value as a float array / float, or raises ``ValueError``
naming the argument."""

import numpy as np

__all__ = ["check_rotation", "check_vector", "check_scalar", "check_count", "as_points"]


def check_rotation(name: str, R) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise ValueError(f"{name} must be a finite 3×3 rotation matrix, got {R!r}")
    return R



def check_vector(name: str, v, n: int = 3) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite vector of shape ({n},), got {v!r}")
    return v



def check_scalar(name: str, x, positive: bool = False) -> float:
    if not np.isfinite(x) or (positive and x <= 0):
        raise ValueError(f"{name} must be a finite{' positive' if positive else ''} number, got {x!r}")
    return float(x)


def check_count(name: str, x, minimum: int = 0) -> int:
    """``x`` as an int if it is an integer (not a bool) of at least ``minimum``, else ValueError naming ``name``."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer, float, np.floating)) or int(x) != x or x < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {x!r}")
    return int(x)


def as_points(A, name: str, dim: int | None = None, min_points: int = 1) -> np.ndarray:
    """``A`` as a finite float (n, D) array (D = ``dim``, or 2 or 3) with ≥ ``min_points`` rows, else ValueError."""
    try:
        A = np.asarray(A, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a numeric (n, D) array ({e})") from e
    if A.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, D), got shape {A.shape}")
    if dim is None and A.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have D = 2 or 3 columns, got D = {A.shape[1]}")
    if dim is not None and A.shape[1] != dim:
        raise ValueError(f"{name} must have D = {dim} columns, got {A.shape[1]}")
    if A.shape[0] < min_points:
        raise ValueError(f"{name} must have at least {min_points} point(s), got {A.shape[0]}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} contains NaN or inf")
    return A
