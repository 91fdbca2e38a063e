"""The similarity η of two point sets from an SPR registration (Eqs. 6.2–6.3)."""
import math

import numpy as np

from leafsystems.common.blas import one_blas_thread
from leafsystems.common.checks import as_points
from leafsystems.registration.kernel import _EXP_CLAMP, _median_spacing, _sqdist
from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register

__all__ = ["similarity", "similarity_from_result"]


def _log_likelihood_ref(Xw: np.ndarray, Y: np.ndarray, sigma2: float, w: float) -> float:
    """Σ_m log[(1-μ)/N Σ_n exp(-|y_m - x̄_n|²/(2σ²)) + μ (2πσ²)^{D/2} / M]  (≤ 0).

    The mixture log-likelihood (4.5) scaled by (2πσ²)^{D/2} per point, so that each term is ≤ 0 for any σ².
    """
    N, D = Xw.shape
    M = len(Y)
    A = -_sqdist(Xw, Y) / (2.0 * sigma2)
    amax = A.max(axis=0)
    s = np.exp(np.maximum(A - amax, _EXP_CLAMP)).sum(axis=0)
    inl = np.log((1.0 - w) / N) + amax + np.log(s)
    out = math.log(max(w, 1e-300) * min((2.0 * math.pi * sigma2) ** (D / 2.0), 1.0) / M)
    return float(np.sum(np.logaddexp(inl, out)))


@one_blas_thread
def similarity(X_s: np.ndarray, X_t: np.ndarray, params: SprParams | None = None) -> float:
    """Similarity η of Eq. (6.2): η = Q_t^t / Q_s^t, 1.0 for identical sets, dropping with deformation.

    Registers X_s → X_t with ``params`` and evaluates :func:`similarity_from_result`.  η(X, X) = 1 exactly when the
    self-registration is the identity: always with ``debias=True``; without it open curves slide along themselves
    and score a little less (``docs/derivations/spr.md``, section 8).

    Parameters
    ----------
    X_s : (N, D) source set, X_t : (M, D) target set (M ≥ 2), params : SprParams for the registration (default
        ``SprParams(estimate_w=False)``: an estimated outlier weight would explain the unmatched part of a
        dissimilar set as outliers and raise η).

    Returns
    -------
    float in [0, 1].
    """
    params = SprParams(estimate_w=False) if params is None else params
    X_s = as_points(X_s, "X_s")
    X_t = as_points(X_t, "X_t", dim=X_s.shape[1], min_points=2)
    return similarity_from_result(register(X_s, X_t, params), X_t)


@one_blas_thread
def similarity_from_result(result: SprResult, X_t: np.ndarray) -> float:
    """η of Eq. (6.2) for a registration ``result`` of some X_s onto ``X_t``.

    (6.2) as printed divides the final registration objectives Q, which is ill-posed for the self-registration (its
    Q → +∞); derivation: ``docs/derivations/similarity.md``.  Here both Q are the mixture log-likelihood of the
    target, scaled so that every term is ≤ 0 (:func:`_log_likelihood_ref`), evaluated in the target's normalised
    frame at one fixed bandwidth σ_η with the outlier weight μ of the registration (at least 1e-3): Q_s^t with the
    centroids T(X_s), Q_t^t with the centroids X_t themselves (the ideal self-registration).  σ_η = ½ × the larger
    of the median nearest-neighbour spacings of X_t and T(X_s) (why: ``docs/notes/registration.md``).  η is clipped
    to [0, 1] (a warped set can explain X_t marginally better than X_t itself).

    Parameters
    ----------
    result : SprResult of a registration onto X_t, X_t : (M, D) target set (M ≥ 2).

    Returns
    -------
    float in [0, 1].
    """
    X_t = as_points(X_t, "X_t", dim=result.X_warped.shape[1], min_points=2)
    Yn = result.to_normalized_target(X_t)
    Xw = result.to_normalized_target(result.X_warped)
    sig = 0.5 * max(_median_spacing(Yn), _median_spacing(Xw))
    w = max(float(result.w), 1e-3)
    q_tt = _log_likelihood_ref(Yn, Yn, sig**2, w)
    q_st = _log_likelihood_ref(Xw, Yn, sig**2, w)
    if q_st >= 0.0:
        return 1.0
    return float(min(max(q_tt / q_st, 0.0), 1.0))
