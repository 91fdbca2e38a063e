"""The peer registration methods the evaluations compare SPR with, behind one call each: pycpd's non-rigid CPD
(:func:`cpd_register`) and probreg's Bayesian CPD (:func:`bcpd_register`), both optional dependencies
(``pip install -e .[bench]``)."""
import math
import warnings

import numpy as np

__all__ = ["cpd_register", "pycpd_register", "bcpd_register", "PeerFailure"]


class PeerFailure(RuntimeError):
    """A peer library raised or returned non-finite points (its own numerical failure, not a usage error)."""


def _normalized(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    mean = A.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((A - mean) ** 2, axis=1)))
    return (A - mean) / scale, mean, scale


def _frames(X: np.ndarray, Y: np.ndarray, normalize: bool, frame: str):
    """(X̂, Ŷ, m, s): the Sec. 4.5 normalisation of each set (``frame="own"``) or of both with the source's
    statistics (``frame="source"``); m, s map the result back to Y's frame."""
    if frame not in ("own", "source"):
        raise ValueError(f"frame must be 'own' or 'source', got {frame!r}")
    if normalize and frame == "source":
        Xn, m, s = _normalized(X)
        return Xn, (Y - m) / s, m, s
    if normalize:
        Xn, _, _ = _normalized(X)
        Yn, m, s = _normalized(Y)
        return Xn, Yn, m, s
    return X, Y, 0.0, 1.0


def cpd_register(X: np.ndarray, Y: np.ndarray, beta: float = 2.0, lam: float = 3.0, w: float = 0.1,
                 max_iter: int = 150, tol: float = 1e-5, normalize: bool = True, frame: str = "own") -> np.ndarray:
    """T(X) by pycpd's non-rigid CPD (the peer library), with the Sec. 4.5 normalisation of each set
    (``frame="own"``) or of both with the source's statistics (``frame="source"``).

    pycpd names the target X and the moved set Y; its ``alpha`` is λ.  Returns (N, D) in Y's frame.
    """
    try:
        from pycpd import DeformableRegistration
    except ImportError as e:  # an optional peer
        raise ImportError("cpd_register needs pycpd: pip install -e '.[bench]'") from e

    Xn, Yn, my, sy = _frames(X, Y, normalize, frame)
    reg = DeformableRegistration(X=Yn, Y=Xn, alpha=lam, beta=beta, w=w, max_iterations=max_iter, tolerance=tol)
    TX, _ = reg.register()
    return TX * sy + my


def pycpd_register(X: np.ndarray, Y: np.ndarray, normalize: bool = True, frame: str = "own", **kwargs) -> np.ndarray:
    """T(X) by pycpd's ``DeformableRegistration`` at pycpd's own defaults (α = 2, β = 2, w = 0, tolerance 1e-3 on
    |Δσ²|, 100 iterations) unless ``kwargs`` (its ``alpha``, ``beta``, ``w``, ``max_iterations``, ``tolerance``) say
    otherwise, with the normalisation of :func:`cpd_register`.  Returns (N, D) in Y's frame."""
    try:
        from pycpd import DeformableRegistration
    except ImportError as e:  # an optional peer
        raise ImportError("pycpd_register needs pycpd: pip install -e '.[bench]'") from e

    Xn, Yn, my, sy = _frames(X, Y, normalize, frame)
    TX, _ = DeformableRegistration(X=Yn, Y=Xn, **kwargs).register()
    return TX * sy + my


def bcpd_register(X: np.ndarray, Y: np.ndarray, normalize: bool = True, frame: str = "own", **kwargs) -> np.ndarray:
    """T(X) by probreg's Bayesian Coherent Point Drift (``probreg.bcpd.registration_bcpd``: a similarity and a
    non-rigid displacement estimated together), at probreg's defaults unless ``kwargs`` (its ``w``, ``maxiter``,
    ``tol``, ``lmd``, ``k``, ``gamma``) say otherwise, with the normalisation of :func:`cpd_register`.

    Returns (N, D) in Y's frame.  Raises :class:`PeerFailure` when probreg raises a numerical error (e.g. its SVD
    not converging once every posterior has underflowed) or returns non-finite points.
    """
    try:
        from probreg import bcpd
    except ImportError as e:  # an optional peer
        raise ImportError("bcpd_register needs probreg: pip install -e '.[peers]'") from e

    Xn, Yn, my, sy = _frames(X, Y, normalize, frame)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            TX = np.asarray(bcpd.registration_bcpd(Xn, Yn, **kwargs).transform(Xn), dtype=float)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError, ZeroDivisionError) as e:
        raise PeerFailure(f"probreg BCPD failed: {e}") from e
    if TX.shape != Xn.shape or not np.all(np.isfinite(TX)):
        raise PeerFailure("probreg BCPD returned non-finite points")
    return TX * sy + my
