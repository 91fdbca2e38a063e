"""How imitable the demonstrator is from what the learner sees: the cross-validated R² of the demonstrated
``[v_x, v_y, ω_x, ω_y]`` predicted from the learner's inputs (the wrench, optionally more features), with folds grouped
by demonstration so that no demonstration is both trained on and tested.

Two regressors give two numbers: a k-nearest-neighbour regressor on standardised inputs (scikit-learn; a flexible
ceiling of any function of those inputs at this data size) and the GMR of :func:`leafsystems.admittance.gmr.fit_gmr`
(what the learning pipeline can reach before its stability constraints).  R² = 1 − SSE / SST per output, SST about the
test fold's mean; R² ≈ 0 means the inputs explain none of the demonstrated velocity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leafsystems.admittance.gmr import OUTPUT_NAMES, fit_gmr

__all__ = ["ImitabilityReport", "imitability"]


@dataclass
class ImitabilityReport:
    """Per output (``OUTPUT_NAMES`` order) the cross-validated R² of each regressor, and the sample counts."""

    r2_knn: np.ndarray  # (4,)
    r2_gmr: np.ndarray  # (4,)
    samples: int
    demonstrations: int

    def as_dict(self) -> dict:
        return {"r2_knn": dict(zip(OUTPUT_NAMES, map(float, self.r2_knn))),
                "r2_gmr": dict(zip(OUTPUT_NAMES, map(float, self.r2_gmr))),
                "samples": self.samples, "demonstrations": self.demonstrations}


def _r2(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    sse = np.sum((y - y_hat) ** 2, axis=0)
    sst = np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    return 1.0 - sse / np.where(sst > 0, sst, np.nan)


def imitability(X, Y, groups, *, folds: int = 5, neighbours: int = 20, n_components: int = 15,
                max_train: int = 20000, seed: int = 0) -> ImitabilityReport:
    """Cross-validated R² (grouped by ``groups``) of ``Y`` (n, 4) from ``X`` (n, d).

    Parameters
    ----------
    X : (n, d) learner inputs (e.g. the TCP wrench [τ; f], N·m and N).  Y : (n, 4) demonstrated
        ``[v_x, v_y, ω_x, ω_y]`` (m/s, rad/s).  groups : (n,) demonstration index of every sample.
    folds : GroupKFold splits (at most the number of demonstrations).  neighbours : k of the k-NN regressor.
    n_components : of the GMR.  max_train : training samples per fold are subsampled evenly to at most this many.
    """
    from sklearn.model_selection import GroupKFold
    from sklearn.neighbors import KNeighborsRegressor

    X, Y, groups = np.asarray(X, float), np.asarray(Y, float), np.asarray(groups)
    if X.ndim != 2 or Y.shape != (len(X), 4) or groups.shape != (len(X),):
        raise ValueError(f"X (n, d), Y (n, 4) and groups (n,) must agree, got {X.shape}, {Y.shape}, {groups.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("X and Y must be finite")
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError(f"groups must name at least 2 demonstrations, got {n_groups}")
    pred_knn, pred_gmr = np.zeros_like(Y), np.zeros_like(Y)
    for train, test in GroupKFold(n_splits=min(folds, n_groups)).split(X, Y, groups):
        if len(train) > max_train:
            train = train[np.linspace(0, len(train) - 1, max_train).astype(int)]
        mu, sd = X[train].mean(axis=0), X[train].std(axis=0) + 1e-12
        knn = KNeighborsRegressor(n_neighbors=min(neighbours, len(train))).fit((X[train] - mu) / sd, Y[train])
        pred_knn[test] = knn.predict((X[test] - mu) / sd)
        pred_gmr[test] = fit_gmr(X[train], Y[train], n_components=n_components, random_state=seed).predict(X[test])
    return ImitabilityReport(_r2(Y, pred_knn), _r2(Y, pred_gmr), len(X), n_groups)
