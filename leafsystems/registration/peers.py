"""The peer registration methods the evaluations compare SPR with, behind one call: pycpd's non-rigid CPD (an
optional dependency: ``pip install -e .[bench]``)."""
import math

import numpy as np

__all__ = ["cpd_register"]


def _normalized(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    mean = A.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((A - mean) ** 2, axis=1)))
    return (A - mean) / scale, mean, scale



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

    if normalize and frame == "source":
        Xn, my, sy = _normalized(X)
        Yn = (Y - my) / sy
    elif normalize:
        Xn, _, _ = _normalized(X)
        Yn, my, sy = _normalized(Y)
    else:
        Xn, Yn, my, sy = X, Y, 0.0, 1.0
    reg = DeformableRegistration(X=Yn, Y=Xn, alpha=lam, beta=beta, w=w, max_iterations=max_iter, tolerance=tol)
    TX, _ = reg.register()
    return TX * sy + my
