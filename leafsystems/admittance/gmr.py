"""Gaussian mixture regression as a learned admittance (dissertation Sec. 3.3) and its 6-D embedding (Sec. 3.4).

The stability certificate is :mod:`leafsystems.admittance.stability`, the stable-by-construction fit
:mod:`leafsystems.admittance.stable_fit`; the derivations behind all three: ``docs/derivations/theorem1.md``.

The regressor
-------------
A GMM over the joint vector ``[w; ẋ_c]`` (inputs first, the array layout of the ``gmr`` library's ``GMM``) is fitted
to demonstrations (Eq. 3.2–3.3) and conditioned on the wrench (Eq. 3.6).  In the mechanics reading of Eq. 3.9 it is a
blend of N linear dampers: weights ``h^i(w)`` (3.7), admittances ``A^i = Σ^i_ẋw (Σ^i_w)⁻¹`` (3.8) and preloads
``b^i = μ^i_ẋ − A^i μ^i_w`` whose blend is ``μ̄_ẋ`` (3.11).
(3.8) as printed reads Σ_x Σ_w⁻¹, "a square 6 × 6 matrix"; it is Σ_ẋw Σ_w⁻¹, dv × dw (docs/derivations/theorem1.md).

Conventions (shared with :mod:`leafsystems.sensing.ft_sensor` and :mod:`leafsystems.admittance.controller`)
-----------------------------------------------------------------------------------------------------------
- Tool frame T at the TCP (the peg tip), +z_T along the peg axis in the insertion direction.
- Model input ``w`` (6,): the contact wrench **applied to the peg by the environment**, about the TCP, expressed in T,
  in Drake's ``SpatialForce`` order ``[τx, τy, τz, fx, fy, fz]`` (N·m, N) — :data:`WRENCH_NAMES`.  (The dissertation
  writes ``[F; M]``; only the order differs.)  A damped environment then reads ``w = −K_d ẋ`` with K_d ⪰ 0 for a
  passive one, which is exactly Theorem 1's ``w_e = w_d − K_d ẋ`` with ``w_d = 0``.
- Model output (4,): ``[v_x, v_y, ω_x, ω_y]`` in T (m/s, rad/s) — :data:`OUTPUT_NAMES`, the issue's order.
- The 6-D system of Theorem 1 uses Drake's ``SpatialVelocity`` order ``ẋ = [ω_x, ω_y, ω_z, v_x, v_y, v_z]``
  (:data:`TWIST_NAMES`); its gains ``K_P, K_I`` (6, 6) act on that order and ``K_d`` (6, 6) maps it to ``[τ; f]``.

Embedding the 4-output block in the 6-D system of Theorem 1 (Sec. 3.4)
----------------------------------------------------------------------
``ẋ_c = E ŷ(w) + e_vz φ(f_z)`` with ``E`` (6, 4) the placement of :data:`OUTPUT_NAMES` in :data:`TWIST_NAMES`
(:func:`embedding`), ``ω_z = 0`` (a zero row) and the feed rule of Sec. 3.4, ``v_z = max{0, 0.01 (1 − F_z/20)}``,
i.e. ``φ(f_z) = max{0, v_f (1 + f_z / F_stop)}`` with the resistance ``F_z = −f_z``, v_f = 0.01 m/s, F_stop = 20 N
(:class:`FeedRule`).  The feed is a damper on the segment from 0 to ``(v_f/F_stop) e_vz e_fzᵀ`` plus a constant
preload ``v_f e_vz`` (which only moves the equilibrium), so the 6-D admittance lies in the convex hull of the 2N vertex
dampers ``Â^{i,k} = E A^i + a_k e_vz e_fzᵀ``, a_k ∈ {0, v_f/F_stop} (:func:`embedded_dampers`), on which everything
is checked; the per-damper preloads ``E b^i`` must vanish (3.15).

Gate features (beyond the dissertation; ``docs/derivations/gating.md``)
---------------------------------------------------------------------
A model may condition on k extra gate inputs after the wrench, ``u = [w; s]`` with ``s`` named by
:attr:`GmrModel.feature_names` (e.g. ``("depth",)``, the insertion depth in m): ``input_dim = 6 + k``, the gates are
``h^i(w, s)`` and :attr:`GmrModel.admittances` is (N, dv, 6 + k).  Theorem 1's certificate covers such a model when
every output stays linear in the wrench: the feature columns of every A^i and every preload b^i vanish, so
``ŷ = Σ h^i(w, s) A^i_w w`` with ``A^i_w`` = :attr:`GmrModel.wrench_admittances`.  :func:`embedded_dampers` builds the
vertices from the wrench block and raises ``ValueError`` otherwise (:func:`gating_violations`).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from leafsystems.common.io import atomic_save_npz, load_npz

__all__ = ["WRENCH_NAMES", "OUTPUT_NAMES", "TWIST_NAMES", "FeedRule", "GmrModel", "fit_gmr", "embedding",
           "embedded_dampers", "gating_violations", "constant_admittance", "heldout_error"]

WRENCH_NAMES = ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
OUTPUT_NAMES = ("v_x", "v_y", "omega_x", "omega_y")
TWIST_NAMES = ("omega_x", "omega_y", "omega_z", "v_x", "v_y", "v_z")
_FORMAT = "skill-learning/gmr-model-v1"  # wrench-only models (k = 0)
_FORMAT_GATED = "skill-learning/gmr-model-v2"  # models with gate features: a v1 reader must not take them
_DAMPER_RTOL = 1e-10  # given dampers must reproduce the GMM's cross blocks and means to this relative backward error
_IV_Z, _IF_Z = TWIST_NAMES.index("v_z"), WRENCH_NAMES.index("f_z")


@dataclass(frozen=True)
class FeedRule:
    """The axial feed of Sec. 3.4: ``v_z = max{0, speed (1 − F_z/stop_force)}`` with the resistance ``F_z = −f_z``.

    ``speed`` in m/s, ``stop_force`` in N; f_z is the environment's force on the peg along +z_T (see module docs).
    """

    speed: float = 0.01
    stop_force: float = 20.0

    def __post_init__(self):
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise ValueError(f"FeedRule.speed must be finite and ≥ 0, got {self.speed}")
        if not (math.isfinite(self.stop_force) and self.stop_force > 0):
            raise ValueError(f"FeedRule.stop_force must be finite and > 0, got {self.stop_force}")

    def __call__(self, f_z):
        """v_z (m/s) for the environment force f_z (N) on the peg along +z_T; scalar or array."""
        return np.maximum(0.0, self.speed * (1.0 + np.asarray(f_z, float) / self.stop_force))

    @property
    def admittance(self) -> float:
        """The slope v_f / F_stop (m/s per N): the feed's vertex damper is ``admittance · e_vz e_fzᵀ``."""
        return self.speed / self.stop_force


def _as_2d(X, name: str, ncols: int) -> tuple[np.ndarray, bool]:
    X = np.asarray(X, dtype=float)
    single = X.ndim == 1
    X2 = X[None] if single else X
    if X2.ndim != 2 or X2.shape[1] != ncols:
        raise ValueError(f"{name} must have shape ({ncols},) or (n, {ncols}), got {X.shape}")
    if not np.all(np.isfinite(X2)):
        raise ValueError(f"{name} contains NaN or inf")
    return X2, single


def _feature_names(names, input_dim: int | None = None) -> tuple[str, ...]:
    """The gate feature names as a tuple of distinct non-empty strings, none a wrench name (ValueError otherwise)."""
    if isinstance(names, str):
        raise ValueError(f"feature_names must be a sequence of names, e.g. ('depth',), got the string {names!r}")
    out = tuple(names)
    for name in out:
        if not (isinstance(name, str) and name) or name in WRENCH_NAMES:
            raise ValueError(f"feature_names must be non-empty strings other than the wrench names {WRENCH_NAMES}, "
                             f"got {name!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"feature_names must be distinct, got {out}")
    if out and input_dim is not None and input_dim != 6 + len(out):
        raise ValueError(f"a model with gate features {out} has the 6 wrench inputs {WRENCH_NAMES} first: "
                         f"input_dim must be {6 + len(out)}, got {input_dim}")
    return out


class GmrModel:
    """A GMM over ``[u; y]`` conditioned on the first ``input_dim`` coordinates u (Eq. 3.6–3.11).

    Parameters
    ----------
    priors : (N,) mixing weights α^i > 0 summing to one.
    means : (N, dw + dv) component means, inputs first.
    covariances : (N, dw + dv, dw + dv) symmetric positive definite component covariances.
    input_dim : dw, the number of leading input coordinates.
    feature_names : names of k gate features (module docs): the inputs are then ``u = [w; s]``, the 6 wrench channels
        of :data:`WRENCH_NAMES` followed by the k features, and ``input_dim`` must be 6 + k.  Default (): no features.
    admittances (N, dv, dw), preloads (N, dv) : the dampers of Eq. (3.9) when they are known exactly
        (:meth:`from_dampers`, :meth:`load`).  They must reproduce the cross blocks ``Σ^i_yu = A^i Σ^i_u`` and the means
        ``μ^i_y = A^i μ^i_u + b^i`` to a relative backward error of 1e-10 (``ValueError`` otherwise) and are then used
        as given, so structural zeros (a held column, b^i = 0) stay exactly zero.  Default: computed by (3.8).

    Inverses and log-determinants of the input blocks Σ^i_u are precomputed, so one :meth:`predict` of one input is
    a handful of small array operations (see ``benchmarks/gmr_speed.py``).
    """

    def __init__(self, priors, means, covariances, input_dim: int, *, feature_names=(), admittances=None,
                 preloads=None):
        priors = np.array(priors, dtype=float)
        means = np.array(means, dtype=float)
        covariances = np.array(covariances, dtype=float)
        if priors.ndim != 1 or priors.size == 0:
            raise ValueError(f"priors must have shape (N,) with N ≥ 1, got {priors.shape}")
        n = priors.size
        if means.ndim != 2 or means.shape[0] != n:
            raise ValueError(f"means must have shape ({n}, D), got {means.shape}")
        d = means.shape[1]
        if covariances.shape != (n, d, d):
            raise ValueError(f"covariances must have shape ({n}, {d}, {d}), got {covariances.shape}")
        if not (isinstance(input_dim, (int, np.integer)) and 1 <= input_dim < d):
            raise ValueError(f"input_dim must be an integer in [1, {d - 1}], got {input_dim!r}")
        self._features = _feature_names(feature_names, int(input_dim))
        for name, a in (("priors", priors), ("means", means), ("covariances", covariances)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN or inf")
        if np.any(priors <= 0) or abs(priors.sum() - 1.0) > 1e-8:
            raise ValueError(f"priors must be positive and sum to one (sum = {priors.sum():.12g})")
        if not np.allclose(covariances, covariances.transpose(0, 2, 1), rtol=1e-10, atol=0.0):
            raise ValueError("covariances must be symmetric")
        try:
            np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            raise ValueError("covariances must be positive definite (regularise the fit)") from None
        dw = int(input_dim)
        self._priors, self._means, self._covariances, self._dw = priors, means, covariances, dw
        for a in (priors, means, covariances):
            a.flags.writeable = False
        mu_w, mu_y = means[:, :dw], means[:, dw:]
        S_w, S_yw = covariances[:, :dw, :dw], covariances[:, dw:, :dw]
        L = np.linalg.cholesky(S_w)
        L_inv = np.linalg.inv(L)  # (N, dw, dw); ‖L⁻¹(w − μ)‖² is the Mahalanobis distance
        if admittances is None and preloads is None:
            self._A = np.linalg.solve(S_w, S_yw.transpose(0, 2, 1)).transpose(0, 2, 1)  # (3.8), Σ_w symmetric
            self._b = mu_y - np.einsum("nij,nj->ni", self._A, mu_w)  # damper preloads μ_y − A μ_w
        else:
            self._A, self._b = _given_dampers(admittances, preloads, mu_w, mu_y, S_w, S_yw)
        log_det = 2.0 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
        self._log_norm = np.log(priors) - 0.5 * (dw * math.log(2.0 * math.pi) + log_det)
        # Stacked so that one matmul gives every component's whitened residual: L⁻¹w − L⁻¹μ.
        self._L_inv_2d = L_inv.reshape(n * dw, dw)
        self._L_inv_mu = np.einsum("nij,nj->ni", L_inv, mu_w).reshape(n * dw)
        self._A_2d = self._A.reshape(n, -1)
        for a in (self._A, self._b):
            a.flags.writeable = False

    # --- parameters -------------------------------------------------------------------------------------------
    @property
    def priors(self) -> np.ndarray:
        """(N,) mixing weights α^i."""
        return self._priors

    @property
    def means(self) -> np.ndarray:
        """(N, dw + dv) component means, inputs first."""
        return self._means

    @property
    def covariances(self) -> np.ndarray:
        """(N, dw + dv, dw + dv) component covariances."""
        return self._covariances

    @property
    def input_dim(self) -> int:
        """dw: 6 (the wrench) + k (gate features) for a model of the wrench, any dw ≥ 1 in general."""
        return self._dw

    @property
    def output_dim(self) -> int:
        return self._means.shape[1] - self._dw

    @property
    def n_components(self) -> int:
        return self._priors.size

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The k gate feature names, inputs 6 … 6 + k − 1 (() for a wrench-only model)."""
        return self._features

    @property
    def n_features(self) -> int:
        """k, the number of gate features."""
        return len(self._features)

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the dw inputs: :data:`WRENCH_NAMES` + :attr:`feature_names` for a model with 6 + k inputs,
        ``input_0, input_1, …`` for a model of dw ≠ 6 inputs without features."""
        if self._dw == 6 + self.n_features:
            return WRENCH_NAMES + self._features
        return tuple(f"input_{j}" for j in range(self._dw))

    @property
    def admittances(self) -> np.ndarray:
        """(N, dv, dw): ``A^i = Σ^i_ẋu (Σ^i_u)⁻¹``, Eq. (3.8); columns in :attr:`input_names` order."""
        return self._A

    @property
    def wrench_admittances(self) -> np.ndarray:
        """(N, dv, 6): the wrench columns of :attr:`admittances` ([τ; f] order), the dampers of the certificate."""
        if self._dw != 6 + self.n_features:
            raise ValueError(f"the wrench block needs a model with 6 wrench inputs (+ gate features), got "
                             f"input_dim = {self._dw} with {self.n_features} features")
        return self._A[:, :, :6]

    @property
    def feature_admittances(self) -> np.ndarray:
        """(N, dv, k): the gate-feature columns of :attr:`admittances` (units: output per feature unit)."""
        return self._A[:, :, self._dw - self.n_features:]

    @property
    def preloads(self) -> np.ndarray:
        """(N, dv): the damper preloads ``b^i = μ^i_ẋ − A^i μ^i_u`` of Eq. (3.9); their h-blend is μ̄_ẋ (3.11)."""
        return self._b

    # --- evaluation -------------------------------------------------------------------------------------------
    def _log_weights(self, W2: np.ndarray) -> np.ndarray:
        r = (W2 @ self._L_inv_2d.T - self._L_inv_mu).reshape(W2.shape[0], self.n_components, self._dw)
        return self._log_norm - 0.5 * np.einsum("nkj,nkj->nk", r, r)

    def weights(self, W) -> np.ndarray:
        """h^i(u) of Eq. (3.7). W (dw,) or (n, dw), inputs in :attr:`input_names` order ([w; s] for a model with
        gate features) → (N,) or (n, N); each row sums to one."""
        W2, single = _as_2d(W, "W", self._dw)
        logit = self._log_weights(W2)
        logit -= logit.max(axis=1, keepdims=True)  # log-sum-exp: no underflow far from every component
        h = np.exp(logit)
        h /= h.sum(axis=1, keepdims=True)
        return h[0] if single else h

    def predict(self, W) -> np.ndarray:
        """The conditional mean of Eq. (3.6) = Σ h^i(u) (b^i + A^i u) (3.9). W (dw,) or (n, dw), inputs in
        :attr:`input_names` order → (dv,) or (n, dv)."""
        W2, single = _as_2d(W, "W", self._dw)
        if single:  # the 1 kHz path: five small array operations
            w = W2[0]
            r = (self._L_inv_2d @ w - self._L_inv_mu).reshape(self.n_components, self._dw)
            logit = self._log_norm - 0.5 * np.einsum("kj,kj->k", r, r)
            h = np.exp(logit - logit.max())
            h /= h.sum()
            return h @ self._b + (h @ self._A_2d).reshape(self.output_dim, self._dw) @ w
        h = self.weights(W2)
        return h @ self._b + np.einsum("nk,kij,nj->ni", h, self._A, W2)

    def preload(self, W) -> np.ndarray:
        """μ̄_ẋ(u) = Σ h^i(u) b^i, Eq. (3.11). W (dw,) or (n, dw) → (dv,) or (n, dv)."""
        return self.weights(W) @ self._b

    @classmethod
    def from_dampers(cls, priors, means_w, covariances_w, admittances, preloads=None,
                     conditional_covariances=None, *, feature_names=()) -> "GmrModel":
        """The GMM whose GMR has the given gates and dampers (the inverse of Eq. 3.8–3.9).

        Parameters
        ----------
        priors (N,), means_w (N, dw), covariances_w (N, dw, dw) : the gates (α^i, μ^i_u, Σ^i_u) of Eq. (3.7).
        admittances (N, dv, dw) : A^i.  preloads (N, dv) : b^i (default zero, i.e. μ^i_ẋ = A^i μ^i_u, 3.15).
        conditional_covariances (N, dv, dv) : Σ^i_ẋ|u (default 1e-6·I); only the likelihood depends on it.
        feature_names : the gate features of the inputs 6 … dw − 1 (see :class:`GmrModel`).

        Returns
        -------
        GmrModel with ``μ^i_ẋ = A^i μ^i_u + b^i``, ``Σ^i_ẋu = A^i Σ^i_u``, ``Σ^i_ẋ = Σ^i_ẋ|u + A^i Σ^i_u A^iᵀ``, whose
        :attr:`admittances` and :attr:`preloads` are the given arrays exactly.
        """
        A = np.asarray(admittances, dtype=float)
        mu_w = np.asarray(means_w, dtype=float)
        S_w = np.asarray(covariances_w, dtype=float)
        if A.ndim != 3 or mu_w.shape != (A.shape[0], A.shape[2]) or S_w.shape != (A.shape[0],) + (A.shape[2],) * 2:
            raise ValueError(f"admittances (N, dv, dw), means_w (N, dw), covariances_w (N, dw, dw) disagree: "
                             f"{A.shape}, {mu_w.shape}, {S_w.shape}")
        n, dv, dw = A.shape
        b = np.zeros((n, dv)) if preloads is None else np.asarray(preloads, dtype=float)
        S_c = (np.broadcast_to(1e-6 * np.eye(dv), (n, dv, dv)) if conditional_covariances is None
               else np.asarray(conditional_covariances, dtype=float))
        if b.shape != (n, dv) or S_c.shape != (n, dv, dv):
            raise ValueError(f"preloads must be ({n}, {dv}) and conditional_covariances ({n}, {dv}, {dv}), got "
                             f"{b.shape}, {S_c.shape}")
        S_w = _sym(S_w)
        S_yw = np.einsum("nij,njk->nik", A, S_w)
        cov = np.block([[S_w, S_yw.transpose(0, 2, 1)], [S_yw, S_c + np.einsum("nij,nkj->nik", S_yw, A)]])
        means = np.hstack([mu_w, np.einsum("nij,nj->ni", A, mu_w) + b])
        return cls(priors, means, _sym(cov), dw, feature_names=feature_names, admittances=A, preloads=b)

    # --- persistence ------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Writes the parameters, the dampers and the feature names to an ``.npz`` (atomic, no pickle).

        Tagged ``skill-learning/gmr-model-v1`` without gate features (the arrays an older reader expects, plus the
        dampers, which it ignores) and ``skill-learning/gmr-model-v2`` with them (``feature_names`` a unicode array),
        which a reader that does not know gate features refuses.
        """
        arrays = dict(priors=self._priors, means=self._means, covariances=self._covariances,
                      input_dim=np.int64(self._dw), admittances=self._A, preloads=self._b)
        if self._features:
            atomic_save_npz(path, _FORMAT_GATED, feature_names=np.array(self._features, dtype=str), **arrays)
        else:
            atomic_save_npz(path, _FORMAT, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GmrModel":
        """Reads a model written by :meth:`save` (v1 or v2; a v1 file without dampers gets them from Eq. 3.8);
        a foreign or malformed file raises ``ValueError``."""
        try:
            a = load_npz(path, _FORMAT_GATED)
        except ValueError:
            a = load_npz(path, _FORMAT)
            if "feature_names" in a:
                raise ValueError(f"{path}: a {_FORMAT!r} file cannot carry feature_names") from None
        else:
            if "feature_names" not in a:
                raise ValueError(f"{path}: a {_FORMAT_GATED!r} file needs feature_names")
        missing = {"priors", "means", "covariances", "input_dim"} - set(a)
        if missing:
            raise ValueError(f"{path}: missing arrays {sorted(missing)}")
        if ("admittances" in a) != ("preloads" in a):
            raise ValueError(f"{path}: admittances and preloads come together")
        names = () if "feature_names" not in a else tuple(str(x) for x in np.atleast_1d(a["feature_names"]))
        return cls(a["priors"], a["means"], a["covariances"], int(a["input_dim"]), feature_names=names,
                   admittances=a.get("admittances"), preloads=a.get("preloads"))


def _given_dampers(A, b, mu_w, mu_y, S_w, S_yw) -> tuple[np.ndarray, np.ndarray]:
    """Checked copies of given dampers (A (N, dv, dw), b (N, dv)) against the GMM blocks (backward error)."""
    if A is None or b is None:
        raise ValueError("admittances and preloads must be given together")
    A, b = np.array(A, dtype=float), np.array(b, dtype=float)
    if A.shape != S_yw.shape or b.shape != mu_y.shape:
        raise ValueError(f"admittances must have shape {S_yw.shape} and preloads {mu_y.shape}, got {A.shape}, "
                         f"{b.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        raise ValueError("admittances or preloads contain NaN or inf")
    aA = np.abs(A)
    r_cov = np.abs(np.einsum("nij,njk->nik", A, S_w) - S_yw).max(axis=(1, 2))
    s_cov = np.einsum("nij,njk->nik", aA, np.abs(S_w)).max(axis=(1, 2))
    r_mu = np.abs(np.einsum("nij,nj->ni", A, mu_w) + b - mu_y).max(axis=1)
    s_mu = (np.einsum("nij,nj->ni", aA, np.abs(mu_w)) + np.abs(b) + np.abs(mu_y)).max(axis=1)
    bad = np.flatnonzero((r_cov > _DAMPER_RTOL * s_cov) | (r_mu > _DAMPER_RTOL * s_mu))
    if bad.size:
        raise ValueError(f"the given admittances / preloads do not reproduce Σ_ẋu = A Σ_u and μ_ẋ = A μ_u + b "
                         f"(Eq. 3.8–3.9) for components {bad.tolist()}")
    return A, b


# ------------------------------------------------------------------------------------------------------------------
# Fitting
# ------------------------------------------------------------------------------------------------------------------
def _check_data(W, V) -> tuple[np.ndarray, np.ndarray]:
    W = np.asarray(W, dtype=float)
    V = np.asarray(V, dtype=float)
    if W.ndim != 2 or W.shape[0] == 0:
        raise ValueError(f"W must have shape (n, dw) with n ≥ 1, got {W.shape}")
    if V.ndim != 2 or V.shape[0] != W.shape[0]:
        raise ValueError(f"V must have shape ({W.shape[0]}, dv) (one row per row of W), got {V.shape}")
    for name, a in (("W", W), ("V", V)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    return W, V


def fit_gmr(W, V, n_components: int = 15, random_state: int = 0, *, reg_covar: float = 1e-6,
            max_iter: int = 500, feature_names=()) -> GmrModel:
    """Fits the joint GMM of Eq. (3.2) by k-means initialisation + EM (scikit-learn ``GaussianMixture``).

    Parameters
    ----------
    W : (n, dw) wrenches (see the module docs for the order and sign; SI units); with ``feature_names`` (k names)
        (n, 6 + k), the wrench followed by the gate features (e.g. the insertion depth in m).  Nothing holds the
        feature columns of the admittances or the preloads at zero here: such a model is not covered by the
        certificate (:func:`embedded_dampers` refuses it); :func:`leafsystems.admittance.stable_fit.fit_stable_gmr`
        fits a certified one.
    V : (n, dv) velocities, e.g. ``[v_x, v_y, ω_x, ω_y]`` (m/s, rad/s).
    n_components : N (the dissertation uses 15).
    random_state : seed of the k-means initialisation.
    reg_covar : added to the diagonal of every covariance *of the standardised data* (each column scaled to unit
        standard deviation before fitting), so the regularisation is relative to each channel's spread and no
        component is singular even on a channel that is constant (e.g. τ_z ≡ 0).

    Returns
    -------
    GmrModel in the original units.
    """
    from sklearn.mixture import GaussianMixture

    W, V = _check_data(W, V)
    features = _feature_names(feature_names)
    if features and W.shape[1] != 6 + len(features):
        raise ValueError(f"W must have shape (n, {6 + len(features)}) (the wrench, then the features {features}), "
                         f"got {W.shape}")
    if not (isinstance(n_components, (int, np.integer)) and 1 <= n_components <= W.shape[0]):
        raise ValueError(f"n_components must be an integer in [1, n = {W.shape[0]}], got {n_components!r}")
    if not reg_covar > 0:
        raise ValueError(f"reg_covar must be > 0, got {reg_covar}")
    X = np.hstack([W, V])
    centre, scale = X.mean(axis=0), X.std(axis=0)
    scale[scale == 0] = 1.0
    gm = GaussianMixture(n_components=int(n_components), covariance_type="full", init_params="kmeans",
                         reg_covar=reg_covar, max_iter=max_iter, random_state=random_state)
    gm.fit((X - centre) / scale)
    means = gm.means_ * scale + centre
    covariances = gm.covariances_ * np.outer(scale, scale)
    covariances = 0.5 * (covariances + covariances.transpose(0, 2, 1))
    return GmrModel(gm.weights_ / gm.weights_.sum(), means, covariances, W.shape[1], feature_names=features)


def embedding(output_dim: int) -> np.ndarray:
    """E (6, dv): places the model's outputs in the 6-D twist [ω; v] of Theorem 1.

    dv = 4: :data:`OUTPUT_NAMES` → :data:`TWIST_NAMES` (ω_z and v_z rows zero); dv = 6: the identity (a model that
    outputs the full twist in :data:`TWIST_NAMES` order).
    """
    if output_dim == 6:
        return np.eye(6)
    if output_dim != 4:
        raise ValueError(f"the 6-D embedding needs a model with 4 ({OUTPUT_NAMES}) or 6 outputs, got {output_dim}")
    E = np.zeros((6, 4))
    for j, name in enumerate(OUTPUT_NAMES):
        E[TWIST_NAMES.index(name), j] = 1.0
    return E


def _feed_vertices(feed: FeedRule | None) -> list[float]:
    return [0.0] if feed is None or feed.speed == 0 else [0.0, feed.admittance]


def gating_violations(m: GmrModel, feature_tol: float = 1e-9, preload_tol: float = 1e-9) -> list[str]:
    """Why the certificate does not cover a model with gate features ([] if it does, or if the model has none).

    The argument of ``docs/derivations/gating.md`` needs every output linear in the wrench: "feature columns zero"
    (max over components i, outputs j and features c of ``|A^i_jc| √Σ^i_u[c, c]`` — the output one component standard
    deviation of the feature would produce, m/s or rad/s — at most ``feature_tol``) and "3.15" (every ``‖b^i‖`` at
    most ``preload_tol``, m/s, rad/s).  Each entry names its condition and its value.
    """
    if m.n_features == 0:
        return []
    out = []
    k = m.n_features
    sd = np.sqrt(np.diagonal(m.covariances, axis1=1, axis2=2)[:, m.input_dim - k:m.input_dim])  # (N, k)
    eff = np.abs(m.feature_admittances) * sd[:, None, :]
    if eff.max() > feature_tol:
        i = int(eff.max(axis=(1, 2)).argmax())
        out.append(f"feature columns zero: the admittance columns of the gate features {m.feature_names} must vanish "
                   f"(max |A^i_feature| σ^i_feature = {eff.max():.3g} > {feature_tol:g}, worst damper {i})")
    b = np.linalg.norm(m.preloads, axis=1)
    if b.max() > preload_tol:
        out.append(f"3.15: with gate features every preload must vanish (max ‖b^i‖ = {b.max():.3g} > "
                   f"{preload_tol:g}, worst damper {int(b.argmax())})")
    return out


def embedded_dampers(m: GmrModel, feed: FeedRule | None = FeedRule(), *, feature_tol: float = 1e-9,
                     preload_tol: float = 1e-9) -> np.ndarray:
    """The vertex dampers of the 6-D admittance (module docs): (K, 6, 6) with K = N (no feed) or 2N.

    Row order :data:`TWIST_NAMES`, column order :data:`WRENCH_NAMES`; vertex (i, k) is at index ``i·n_feed + k``.
    Built from :attr:`GmrModel.wrench_admittances`; a model with gate features must pass :func:`gating_violations`
    (with ``feature_tol``, ``preload_tol``), else ``ValueError`` naming the failing conditions.
    """
    if m.input_dim != 6 + m.n_features:
        raise ValueError(f"the 6-D embedding needs a model with 6 wrench inputs (+ named gate features), got "
                         f"input_dim = {m.input_dim} with {m.n_features} features")
    bad = gating_violations(m, feature_tol, preload_tol)
    if bad:
        raise ValueError("the certificate does not cover this gated model: " + "; ".join(bad)
                         + " (docs/derivations/gating.md)")
    E = embedding(m.output_dim)
    if feed is not None and m.output_dim == 6:
        raise ValueError("a 6-output model already commands v_z: pass feed=None")
    A6 = np.einsum("ij,njk->nik", E, m.wrench_admittances)
    out = []
    for A in A6:
        for a in _feed_vertices(feed):
            Ak = A.copy()
            Ak[_IV_Z, _IF_Z] += a
            out.append(Ak)
    return np.array(out)


# ------------------------------------------------------------------------------------------------------------------
# Stability
# ------------------------------------------------------------------------------------------------------------------
def _sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def constant_admittance(compliance) -> GmrModel:
    """The baseline as a one-component GMR.

    ``[v_x, v_y, ω_x, ω_y] = diag(c_vx, c_vy, c_ωx, c_ωy) [f_x, f_y, τ_x, τ_y]``; ``compliance`` (6,) in twist
    order [ω; v] (rad/s per N·m, m/s per N); its ω_z and v_z entries are unused (ω_z = 0, v_z is the feed rule).
    """
    c = np.asarray(compliance, float)
    if c.shape != (6,) or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError(f"compliance must be 6 finite numbers ≥ 0, got {compliance}")
    A = np.zeros((1, 4, 6))
    A[0, 0, 3], A[0, 1, 4], A[0, 2, 0], A[0, 3, 1] = c[3], c[4], c[0], c[1]
    return GmrModel.from_dampers(np.ones(1), np.zeros((1, 6)), np.eye(6)[None], A)



def heldout_error(model: GmrModel, synced) -> tuple[float, float]:
    """Mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖ (mm/s) and mean ‖(ω̂_x, ω̂_y) − (ω_x, ω_y)‖ (deg/s) over all samples (a
    depth-gated model gets each demonstration's recorded depth as its feature)."""
    W = np.vstack([d.W if not model.feature_names else np.column_stack([d.W, d.depth]) for d in synced])
    V = np.vstack([d.V[:, [3, 4, 0, 1]] for d in synced])
    E = model.predict(W) - V
    return float(np.linalg.norm(E[:, :2], axis=1).mean() * 1e3), float(np.degrees(np.linalg.norm(E[:, 2:], axis=1)
                                                                                 .mean()))
