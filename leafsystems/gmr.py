"""Gaussian mixture regression as a learned admittance, and its stability certificate (dissertation Sec. 3.3).

The regressor
-------------
A GMM over the joint vector ``[w; ẋ_c]`` (inputs first, the array layout of the ``gmr`` library's ``GMM``) is fitted
to demonstrations (Eq. 3.2–3.3) and conditioned on the wrench (Eq. 3.6).  In the mechanics reading of Eq. 3.9 it is a
blend of N linear dampers: weights ``h^i(w)`` (3.7), admittances ``A^i = Σ^i_ẋw (Σ^i_w)⁻¹`` (3.8; printed as
``Σ_x Σ_w⁻¹``, and it is ``dv × dw``, not "a square 6 × 6 matrix" unless dv = dw) and preloads
``b^i = μ^i_ẋ − A^i μ^i_w`` whose blend is ``μ̄_ẋ`` (3.11).

Conventions (shared with :mod:`leafsystems.ft_sensor` and :mod:`leafsystems.gmr_controller`)
------------------------------------------------------------------------------------------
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
(:func:`embedding`), ``ω_z = 0`` (a zero row) and the feed rule of Sec. 3.4, ``v_z = max{0, 0.01 (1 − F_z/20)}``.
Here the resistance ``F_z`` is the push of the hole back on the peg, ``F_z = −f_z``, so
``φ(f_z) = max{0, v_f (1 + f_z / F_stop)}`` with v_f = 0.01 m/s, F_stop = 20 N (:class:`FeedRule`).  Write
``φ(f) = v_f + σ(f) f`` with ``σ(f) = v_f/F_stop`` for ``f ≥ −F_stop`` and ``σ(f) = −v_f/f ∈ (0, v_f/F_stop)`` below:
the feed is a damper whose admittance ``σ e_vz e_fzᵀ`` lies on the segment from ``0`` to ``(v_f/F_stop) e_vz e_fzᵀ``,
plus the *constant* preload ``v_f e_vz``.  So the 6-D admittance lies in the convex hull of the 2N vertex dampers
``Â^{i,k} = E A^i + a_k e_vz e_fzᵀ``, a_k ∈ {0, v_f/F_stop} (:func:`embedded_dampers`), and everything below is checked
on those vertices.  A constant preload p only moves the equilibrium: with ``x̃ = x − K_I⁻¹ K_P p`` the control law of
Theorem 1 reads ``τ = K_P(Ā w − ẋ) − K_I x̃ + G``, so it does not enter the certificate; the per-damper preloads
``E b^i`` do, and must vanish (3.15).

Theorem 1, re-derived (and where the print is off)
-------------------------------------------------
With ``V = ½ x̃ᵀ K_I x̃ + ½ ẋᵀ M_x ẋ`` (3.17; "x is the velocity" in the text is the position), the skew symmetry of
``Ṁ_x − 2C_x`` (3.20; printed with ``Ċ_x``) and the contact wrench acting on the robot, ``M_x ẍ + C_x ẋ + G_x = τ + w``
(the printed (3.19) leaves ``w`` out of the dynamics):

    V̇ = −ẋᵀ [K_P Ā K_d + K_P + K_d] ẋ,   Ā = Σ h^i Â^i,   if every damper preload vanishes and K_I = K_Iᵀ.

- (3.13) K_P ⪰ 0, (3.16) K_P Â^i K_d ⪰ 0 (symmetric part) and a passive environment K_d ⪰ 0 give V̇ ≤ 0 — Lyapunov
  stability.  *Asymptotic* stability, claimed with K_P ⪰ 0 alone, needs strictness: K_P = 0 (or K_P = K_d = 0 without
  contact) satisfies 3.13–3.16 and leaves the undamped oscillator M ẍ = −K_I x.  The condition the proof really uses is
  ``Q^{i,k} = sym(K_P Â^{i,k} K_d + K_P + K_d) ≻ 0`` on every vertex ("dissipation"); it is implied by the printed
  conditions when K_P ≻ 0 or K_d ≻ 0, and is much weaker than 3.16 (K_P and K_d add damping that 3.16 throws away).
- The suggestion "choose K_P = K_dᵀ to satisfy 3.16" only moves the condition: K_dᵀ A K_d ⪰ 0 ⇔ A ⪰ 0 on range(K_d).
- On the embedding with diagonal gains, 3.16 forces ``A^i[:, τz] = 0`` and ``A^i[:, fz] = 0``: the ω_z row and the
  feed's a = 0 vertex put zeros on the diagonal of sym(K_P Â K_d), so any coupling to those columns makes it indefinite.
  The dissipation condition has no such restriction.

Beyond the dissertation (:func:`lyapunov_check`)
------------------------------------------------
- (a) If neither the printed nor the corrected (dissipation) certificate holds, an SDP (Drake ``MathematicalProgram``,
  PSD constraints, Clarabel, SCS as fallback) searches a common quadratic Lyapunov function ``zᵀ P z`` of the closed
  loop ``ż = A_cl(M, Â) z``, z = [x̃; ẋ], over the convex hull of the dampers and over given inertia matrices
  (Coriolis neglected: the local, slow-motion model of insertion); every P is verified in floating point.
- (b) :func:`fit_stable_gmr`: the stable-by-construction fit — zero preloads (3.15) and an LMI on each A^i (3.16 or
  dissipation) while minimising the training prediction error; the gates h(w) are unchanged.
- (c) The sampled-data loop: the controller at period T against a stiff velocity servo whose spring (stiffness K_s)
  carries the contact wrench, with the first-order wrench low-pass of the controller and d periods of delay
  (:func:`sampled_data_check`): the condition is that every frozen-damper loop has spectral radius < 1; a common
  discrete Lyapunov function (arbitrary switching among the dampers) is searched and reported as well.  Theorem 1's
  K_P, K_I and M play no part there: a stiff servo tracks the command whatever they are.
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from pydrake.solvers import ClarabelSolver, MathematicalProgram, ScsSolver

from leafsystems.io import atomic_save_npz, load_npz

__all__ = [
    "WRENCH_NAMES", "OUTPUT_NAMES", "TWIST_NAMES", "FeedRule", "GmrModel", "fit_gmr", "fit_stable_gmr", "embedding",
    "embedded_dampers", "Condition", "SdpResult", "SampledDataResult", "LyapunovReport", "lyapunov_check",
    "sampled_data_check", "sampled_gain_disc", "closed_loop_matrix", "common_lyapunov_search",
]

WRENCH_NAMES = ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
OUTPUT_NAMES = ("v_x", "v_y", "omega_x", "omega_y")
TWIST_NAMES = ("omega_x", "omega_y", "omega_z", "v_x", "v_y", "v_z")
_FORMAT = "skill-learning/gmr-model-v1"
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


class GmrModel:
    """A GMM over ``[w; y]`` conditioned on the first ``input_dim`` coordinates (Eq. 3.6–3.11).

    Parameters
    ----------
    priors : (N,) mixing weights α^i > 0 summing to one.
    means : (N, dw + dv) component means, inputs first.
    covariances : (N, dw + dv, dw + dv) symmetric positive definite component covariances.
    input_dim : dw, the number of leading input coordinates.

    Inverses and log-determinants of the input blocks Σ^i_w are precomputed, so one :meth:`predict` of one wrench is
    a handful of small array operations (see ``benchmarks/gmr_speed.py``).
    """

    def __init__(self, priors, means, covariances, input_dim: int):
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
        self._A = np.linalg.solve(S_w, S_yw.transpose(0, 2, 1)).transpose(0, 2, 1)  # (3.8), Σ_w symmetric
        self._b = mu_y - np.einsum("nij,nj->ni", self._A, mu_w)  # damper preloads μ_y − A μ_w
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
        return self._dw

    @property
    def output_dim(self) -> int:
        return self._means.shape[1] - self._dw

    @property
    def n_components(self) -> int:
        return self._priors.size

    @property
    def admittances(self) -> np.ndarray:
        """(N, dv, dw): ``A^i = Σ^i_ẋw (Σ^i_w)⁻¹``, Eq. (3.8)."""
        return self._A

    @property
    def preloads(self) -> np.ndarray:
        """(N, dv): the damper preloads ``b^i = μ^i_ẋ − A^i μ^i_w`` of Eq. (3.9); their h-blend is μ̄_ẋ (3.11)."""
        return self._b

    # --- evaluation -------------------------------------------------------------------------------------------
    def _log_weights(self, W2: np.ndarray) -> np.ndarray:
        r = (W2 @ self._L_inv_2d.T - self._L_inv_mu).reshape(W2.shape[0], self.n_components, self._dw)
        return self._log_norm - 0.5 * np.einsum("nkj,nkj->nk", r, r)

    def weights(self, W) -> np.ndarray:
        """h^i(w) of Eq. (3.7). W (dw,) or (n, dw) → (N,) or (n, N); each row sums to one."""
        W2, single = _as_2d(W, "W", self._dw)
        logit = self._log_weights(W2)
        logit -= logit.max(axis=1, keepdims=True)  # log-sum-exp: no underflow far from every component
        h = np.exp(logit)
        h /= h.sum(axis=1, keepdims=True)
        return h[0] if single else h

    def predict(self, W) -> np.ndarray:
        """The conditional mean of Eq. (3.6) = Σ h^i(w) (b^i + A^i w) (3.9). W (dw,) or (n, dw) → (dv,) or (n, dv)."""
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
        """μ̄_ẋ(w) = Σ h^i(w) b^i, Eq. (3.11). W (dw,) or (n, dw) → (dv,) or (n, dv)."""
        return self.weights(W) @ self._b

    @classmethod
    def from_dampers(cls, priors, means_w, covariances_w, admittances, preloads=None,
                     conditional_covariances=None) -> "GmrModel":
        """The GMM whose GMR has the given gates and dampers (the inverse of Eq. 3.8–3.9).

        Parameters
        ----------
        priors (N,), means_w (N, dw), covariances_w (N, dw, dw) : the gates (α^i, μ^i_w, Σ^i_w) of Eq. (3.7).
        admittances (N, dv, dw) : A^i.  preloads (N, dv) : b^i (default zero, i.e. μ^i_ẋ = A^i μ^i_w, 3.15).
        conditional_covariances (N, dv, dv) : Σ^i_ẋ|w (default 1e-6·I); only the likelihood depends on it.

        Returns
        -------
        GmrModel with ``μ^i_ẋ = A^i μ^i_w + b^i``, ``Σ^i_ẋw = A^i Σ^i_w``, ``Σ^i_ẋ = Σ^i_ẋ|w + A^i Σ^i_w A^iᵀ``.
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
        S_yw = np.einsum("nij,njk->nik", A, S_w)
        cov = np.block([[S_w, S_yw.transpose(0, 2, 1)], [S_yw, S_c + np.einsum("nij,nkj->nik", S_yw, A)]])
        means = np.hstack([mu_w, np.einsum("nij,nj->ni", A, mu_w) + b])
        return cls(priors, means, _sym(cov), dw)

    # --- persistence ------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Writes the parameters to an ``.npz`` (atomic, no pickle) tagged ``skill-learning/gmr-model-v1``."""
        atomic_save_npz(path, _FORMAT, priors=self._priors, means=self._means, covariances=self._covariances,
                        input_dim=np.int64(self._dw))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GmrModel":
        """Reads a model written by :meth:`save`; a foreign or malformed file raises ``ValueError``."""
        a = load_npz(path, _FORMAT)
        missing = {"priors", "means", "covariances", "input_dim"} - set(a)
        if missing:
            raise ValueError(f"{path}: missing arrays {sorted(missing)}")
        return cls(a["priors"], a["means"], a["covariances"], int(a["input_dim"]))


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
            max_iter: int = 500) -> GmrModel:
    """Fits the joint GMM of Eq. (3.2) by k-means initialisation + EM (scikit-learn ``GaussianMixture``).

    Parameters
    ----------
    W : (n, dw) wrenches (see the module docs for the order and sign; SI units).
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
    return GmrModel(gm.weights_ / gm.weights_.sum(), means, covariances, W.shape[1])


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


def embedded_dampers(m: GmrModel, feed: FeedRule | None = FeedRule()) -> np.ndarray:
    """The vertex dampers of the 6-D admittance (module docs): (K, 6, 6) with K = N (no feed) or 2N.

    Row order :data:`TWIST_NAMES`, column order :data:`WRENCH_NAMES`; vertex (i, k) is at index ``i·n_feed + k``.
    """
    if m.input_dim != 6:
        raise ValueError(f"the 6-D embedding needs a model with 6 wrench inputs, got input_dim = {m.input_dim}")
    E = embedding(m.output_dim)
    if feed is not None and m.output_dim == 6:
        raise ValueError("a 6-output model already commands v_z: pass feed=None")
    A6 = np.einsum("ij,njk->nik", E, m.admittances)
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


def _min_eig(X) -> np.ndarray:
    return np.linalg.eigvalsh(_sym(X))[..., 0]


def _gain(K, name: str) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape == (6,):
        K = np.diag(K)
    if K.shape != (6, 6):
        raise ValueError(f"{name} must have shape (6, 6) (or (6,) for a diagonal), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"{name} contains NaN or inf")
    return K


@dataclass(frozen=True)
class Condition:
    """One checked condition: ``holds`` and a signed ``margin`` (≥ 0 when it holds; its unit is in ``detail``)."""

    name: str
    holds: bool
    margin: float
    detail: str = ""


@dataclass(frozen=True)
class SdpResult:
    """The common-quadratic-Lyapunov search: ``found`` iff ``t < 0`` in ``A_clᵀP + P A_cl ⪯ t I, I ⪯ P ⪯ κ I``
    (t floored at −1; coordinates of :func:`common_lyapunov_search`, P returned in the original ones)."""

    found: bool
    t: float
    P: np.ndarray | None
    solver: str
    detail: str


@dataclass(frozen=True)
class SampledDataResult:
    """The sampled-data loop: vertex matrices Φ (K, n, n), their spectral radii, and the common discrete LMI.

    State z = [e_k, w̄_k, e_{k−1}, …, (s_k)] (see :func:`sampled_data_check`).  ``pinned`` lists the coordinates of z
    removed as constant (axes no damper commands); Φ and P are on the rest.
    """

    spectral_radii: np.ndarray
    lmi_found: bool
    lmi_t: float
    P: np.ndarray | None
    Phi: np.ndarray = field(repr=False)
    pinned: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    @property
    def max_spectral_radius(self) -> float:
        return float(self.spectral_radii.max())


@dataclass(frozen=True)
class LyapunovReport:
    """What :func:`lyapunov_check` found.

    conditions : name → :class:`Condition`: "3.13", "3.14", "3.15", "3.16" (as printed, on the 6-D embedding),
        "K_d ⪰ 0" (passive environment, the term the printed proof omits), "dissipation" (the strict condition the
        proof needs) and, when a servo was given, "sampled_data" (every frozen-damper sampled loop has spectral
        radius < 1; whether a common discrete Lyapunov function for arbitrary switching was also found is in its
        detail and in ``sampled``) and, for a diagonal K_s, "sampled_small_gain" (every damper in the ball of
        :func:`sampled_gain_disc`: stable under any switching among the dampers; sufficient, not required).
    theorem1 : the printed conditions 3.13–3.16 all hold.
    certificate : "theorem1" (printed conditions + passive environment + strict dissipation), "energy" (V of 3.17
        with the weaker dissipation condition), "sdp" (a common quadratic Lyapunov function), or None.
    stable : a continuous-time certificate exists and, if checked, "sampled_data" holds.
    """

    conditions: dict
    theorem1: bool
    certificate: str | None
    stable: bool
    dampers: np.ndarray = field(repr=False)
    sdp: SdpResult | None = None
    sampled: SampledDataResult | None = None

    def failing(self) -> list[str]:
        """Names of the conditions that do not hold, with their margins, for error messages."""
        return [f"{c.name} (margin {c.margin:.3g}; {c.detail})" for c in self.conditions.values() if not c.holds]


def _minimax_lmi(build, n: int, kappa: float):
    """min t ≥ −1 s.t. build(P, t) ⪰ 0 (symmetric expressions) and I ⪯ P ⪯ κ I. Returns (t, P, solver).

    The floor t ≥ −1 keeps P moderate once a certificate exists (t is homogeneous in P otherwise).  Clarabel first;
    if it reports a numerical failure, SCS.  Callers verify the returned P themselves (:func:`_verified`): a solver's
    "solved" is not taken as a certificate.
    """
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    t = prog.NewContinuousVariables(1, "t")[0]
    # numpy checks the FP status flags after its object-dtype loops; Drake's symbolic arithmetic can leave
    # FE_INVALID set there, which numpy reports as a spurious RuntimeWarning.  No float arithmetic of ours is muted.
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(P - np.eye(n))
        prog.AddPositiveSemidefiniteConstraint(kappa * np.eye(n) - P)
        for expr in build(P, t):
            prog.AddPositiveSemidefiniteConstraint(expr)
    prog.AddBoundingBoxConstraint(-1.0, np.inf, t)
    prog.AddLinearCost(t)
    failures = []
    for solver in (ClarabelSolver(), ScsSolver()):
        res = solver.Solve(prog)
        if res.is_success():
            return float(res.GetSolution(t)), res.GetSolution(P), solver.solver_id().name()
        failures.append(f"{solver.solver_id().name()}: {res.get_solution_result()}")
    return math.inf, None, "; ".join(failures)


def _verified(P, residuals) -> bool:
    """True iff P ≻ 0 and every residual matrix (A_clᵀP + P A_cl, or ΦᵀPΦ − P) is negative definite, in floats."""
    if P is None:
        return False
    P = _sym(P)
    scale = np.linalg.eigvalsh(P)[-1]
    return bool(np.linalg.eigvalsh(P)[0] > 0 and all(np.linalg.eigvalsh(_sym(Q))[-1] < -1e-9 * scale
                                                      for Q in residuals))


def closed_loop_matrix(M, K_P, K_I, K_d, A6) -> np.ndarray:
    """A_cl (12, 12) of ``M ẍ = −K_I x̃ − (K_P A6 K_d + K_P + K_d) ẋ`` (Theorem 1 frozen at one damper), z = [x̃; ẋ]."""
    D = K_P @ A6 @ K_d + K_P + K_d
    M_inv = np.linalg.inv(M)
    return np.block([[np.zeros((6, 6)), np.eye(6)], [-M_inv @ K_I, -M_inv @ D]])


def common_lyapunov_search(dampers, inertias, K_P, K_I, K_d, kappa: float = 1e6) -> SdpResult:
    """(a) A common quadratic Lyapunov function of ``ż = A_cl(M, Â) z`` over every damper and inertia given.

    Parameters
    ----------
    dampers : (K, 6, 6) vertex dampers; inertias : (k, 6, 6) Cartesian inertias (the vertices of the inertia set the
        arm sweeps); K_P, K_I, K_d : (6, 6).  kappa : the bound on P's condition number.

    Solves min t s.t. A_clᵀ P + P A_cl ⪯ t I on every (damper, inertia) pair, I ⪯ P ⪯ κ I.  ``found`` (t < 0)
    certifies the hull of the dampers for every inertia M whose inverse lies in the convex hull of the given M_j⁻¹:
    A_cl is affine in Â for fixed M and in M⁻¹ for fixed Â, λmax(A_clᵀP + P A_cl) is convex in each, so its maximum
    over the product of the two hulls is at a pair of vertices.  t ≥ 0 means no common quadratic function with
    cond(P) ≤ κ exists.  The model neglects Coriolis terms (slow motion) and the arm's inertia change along the way.
    """
    K_P, K_I, K_d = _gain(K_P, "K_P"), _gain(K_I, "K_I"), _gain(K_d, "K_d")
    lam, U = np.linalg.eigh(_sym(K_I))
    if lam[0] <= 0:
        raise ValueError("K_I must be symmetric positive definite for the Lyapunov search (condition 3.14)")
    mats = [closed_loop_matrix(M, K_P, K_I, K_d, A) for M in inertias for A in dampers]
    # Energy coordinates of (3.17) for the first inertia, z̃ = [K_I^½ x̃; M^½ ẋ] (there P = I is Theorem 1's V), and
    # time scaled by ω0 = ‖K_I^½ M^-½‖; neither change affects whether a quadratic Lyapunov function exists.
    mu, Um = np.linalg.eigh(inertias[0])
    KI_h = U @ np.diag(np.sqrt(lam)) @ U.T
    M_h = Um @ np.diag(np.sqrt(mu)) @ Um.T
    T_inv = np.block([[KI_h, np.zeros((6, 6))], [np.zeros((6, 6)), M_h]])
    T = np.linalg.inv(T_inv)
    w0 = np.linalg.norm(KI_h @ np.linalg.inv(M_h), 2)
    mats = [T_inv @ A @ T / w0 for A in mats]
    t, P, solver = _minimax_lmi(lambda P, t: [t * np.eye(12) - (A.T @ P + P @ A) for A in mats], 12, kappa)
    found = _verified(P, [] if P is None else [A.T @ P + P @ A for A in mats])
    detail = (f"{len(mats)} vertex systems (dampers × inertias); min t = {t:.3g} with I ⪯ P ⪯ {kappa:g} I "
              f"(energy coordinates, time scaled by ω0 = {w0:.3g} rad/s)")
    return SdpResult(found=found, t=t, P=None if P is None else T_inv.T @ P @ T_inv, solver=solver, detail=detail)


def _sampled_loop(dampers, K_s, T: float, tau: float, d: int, tau_s: float) -> np.ndarray:
    """Φ (K, n, n) of the sampled loop of :func:`sampled_data_check` for each damper (arguments already checked)."""
    sensor = tau_s > 0
    alpha = T / (tau + T)
    beta = T / (tau_s + T)
    d_e = d - int(sensor)  # pure delays of e
    # z = [e_k, w̄_k, e_{k−1}, …, e_{k−d_e}, (s_k)], blocks of 6
    n = 6 * (2 + d_e + int(sensor))
    I6 = np.eye(6)

    def sel(b):  # (6, n) picking block b
        out = np.zeros((6, n))
        out[:, 6 * b:6 * b + 6] = I6
        return out

    def e_lag(j):  # block holding e_{k−j}
        return 0 if j == 0 else 1 + j

    s_blk = 2 + d_e
    w_k = sel(s_blk) if sensor else -K_s @ sel(e_lag(d))
    wbar_next = (1 - alpha) * sel(1) + alpha * w_k
    Phi = []
    for A in dampers:
        F = np.zeros((n, n))
        F[0:6] = sel(0) + T * A @ wbar_next
        F[6:12] = wbar_next
        for j in range(1, d_e + 1):  # shift register
            F[6 * e_lag(j):6 * e_lag(j) + 6] = sel(e_lag(j - 1))
        if sensor:
            F[6 * s_blk:6 * s_blk + 6] = (1 - beta) * sel(s_blk) - beta * K_s @ sel(e_lag(d_e))
        Phi.append(F)
    return np.array(Phi)


@functools.lru_cache(maxsize=32)
def sampled_gain_disc(period: float = 1e-3, filter_time_constant: float = 5e-3, delay_steps: int = 1,
                      sensor_filter_time_constant: float = 0.0, n_freq: int = 4096) -> tuple[float, float]:
    """The disc |g − g0| ≤ r of normalised loop gains that the sampled loop tolerates under arbitrary switching.

    In the coordinates ``ẽ = K_s^½ e`` the loop of :func:`sampled_data_check` is the same scalar loop on every axis,
    closed through the matrix gain ``G = T K_s^½ Â K_s^½`` (for a scalar damper a, G = a·K_s·T): ``ẽ_{k+1} = ẽ_k +
    G ŵ_{k+1}`` with ``ŵ = K_s^-½ w̄`` the filtered, delayed ``−ẽ``.  Write ``G = g0 I + Δ``: the loop with g0 is
    stable with the scalar closed-loop map H_g0(z) from a disturbance on ẽ to ŵ, and by the small-gain theorem the
    loop stays stable for every *time-varying* Δ_k with ``‖Δ_k‖₂ ≤ r < 1 / ‖H_g0‖∞`` — so every matrix in the
    spectral-norm ball ``‖G − g0 I‖₂ ≤ r`` is certified, and so is any switching or blending among such dampers
    (the ball is convex).  The ball is a convex (LMI) constraint on Â, which :func:`fit_stable_gmr` imposes.

    Returns
    -------
    (g0, r): the centre maximising r = 1/‖H_g0‖∞ (grid over g0 in the scalar loop's stable interval, ‖·‖∞ on
    ``n_freq`` frequencies in [0, π]; a grid estimate, so callers keep a margin below r).  T = 1 ms, τ_s = 5 ms,
    d = 2, τ = 0 (the station): g0 ≈ 0.187, r ≈ 0.107 (the stable interval is 0 < g < 0.52).
    """
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period}")
    if not (filter_time_constant >= 0 and sensor_filter_time_constant >= 0):
        raise ValueError("filter_time_constant and sensor_filter_time_constant must be ≥ 0")
    if not (isinstance(delay_steps, (int, np.integer)) and delay_steps >= int(sensor_filter_time_constant > 0)):
        raise ValueError(f"delay_steps must be an integer ≥ 0 (≥ 1 with a sensor filter), got {delay_steps!r}")
    # One axis of the 6-axis loop (K_s = I): Φ(g) = Φ0 + g e_0 cᵀ (e_0: the e row).
    Phi = _sampled_loop(np.array([np.zeros((6, 6)), np.eye(6) / period]), np.eye(6), period, filter_time_constant,
                        int(delay_steps), sensor_filter_time_constant)
    axis0 = np.arange(0, Phi.shape[1], 6)
    Phi0, c = Phi[0][np.ix_(axis0, axis0)], (Phi[1] - Phi[0])[np.ix_(axis0, axis0)][0]
    n = Phi0.shape[0]
    z = np.exp(1j * np.linspace(0.0, np.pi, n_freq))

    def radius(g0: float) -> float:  # 1/‖H_g0‖∞, H(z) = cᵀ (zI − Φn)⁻¹ e_0 by the modes of Φn; 0 if Φn is unstable
        lam, U = np.linalg.eig(Phi0 + g0 * np.outer(np.eye(n)[0], c))
        if np.abs(lam).max() >= 1.0:
            return 0.0
        H = ((c @ U) * np.linalg.solve(U, np.eye(n)[:, 0])) @ (1.0 / (z[None, :] - lam[:, None]))
        return float(1.0 / np.abs(H).max())

    grid = np.linspace(1e-3, 2.0, 400)
    r = np.array([radius(g) for g in grid])
    k = int(r.argmax())
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 41)
    r_fine = np.array([radius(g) for g in fine])
    best = (float(fine[r_fine.argmax()]), float(r_fine.max()))
    if best[1] == 0.0:
        raise ValueError("the sampled loop is unstable for every scalar gain")
    return best


def sampled_data_check(dampers, servo_stiffness, period: float = 1e-3, filter_time_constant: float = 5e-3,
                       delay_steps: int = 1, kappa: float = 1e6,
                       sensor_filter_time_constant: float = 0.0, search_lmi: bool = True) -> SampledDataResult:
    """The sampled-data loop: the controller at period T against a stiff velocity servo and a rigid contact.

    Model (per vertex damper Â, (6, 6) twist [ω; v] ← wrench [τ; f]): the servo tracks the commanded twist exactly
    over each period, the environment is rigid, so the contact wrench is carried by the servo spring, ``−K_s e`` with
    e the commanded-minus-allowed pose (rotation vector, translation).  The controller reads ``w_k = −K_s e_{k−d}``
    (d periods of delay), low-passes it, ``w̄_{k+1} = w̄_k + α (w_k − w̄_k)`` with ``α = T/(τ + T)``, and holds
    ``ẋ_c = Â w̄_{k+1}`` until the next sample: ``e_{k+1} = e_k + T ẋ_c``.  Preloads only shift the fixed point.
    With ``sensor_filter_time_constant`` τ_s > 0 the last of the d delays is a sampled sensor that low-passes too:
    ``w_k = s_k``, ``s_{k+1} = s_k + β (−K_s e_{k−d+1} − s_k)``, β = T/(τ_s + T) (d ≥ 1) — the station's
    :class:`leafsystems.ft_sensor.FtSensor` in front of the controller.

    Parameters
    ----------
    dampers : (K, 6, 6) vertex dampers (:func:`embedded_dampers`).
    servo_stiffness : (6, 6) or (6,) K_s in [rot; trans] order (N·m/rad, N/m).
    period : T (s); filter_time_constant : τ (s) of the controller's filter, 0 for none.
    delay_steps : d ≥ 0.  d = 1 is a servo and a controller updating at the same instants, each reading the other's
        state (the Drake diagram of ``tests/test_stability.py``); a sampled F/T sensor between them makes d = 2.
        Stability limits of a·K_s·T for a scalar damper a, T = 1 ms: 1.0 (d = 1, any τ); 0.52 (d = 2, sensor
        τ_s = 5 ms, controller τ = 0); 0.24 (the same with τ = 5 ms: two filters in series); 0.36 (d = 3,
        τ_s = 5 ms, τ = 0) — the last is close to the ≲ 0.4 measured on the station (drake_notes.md), consistent
        with the implicit-PD servo adding about one period of lag.
    sensor_filter_time_constant : τ_s (s), 0 for a pure delay.

    Returns
    -------
    SampledDataResult with the spectral radius of each vertex matrix Φ (necessary: every frozen damper must be
    stable) and ``lmi_found``: a common P with ``Φᵀ P Φ − P ≺ 0`` on every vertex, verified in floating point after
    the solve (sufficient for any switching among the vertices, since Φ is affine in Â and Φ ↦ Φᵀ P Φ is convex).
    Near-neutral loops (ρ close to 1 with strong non-normality) need cond(P) ≳ 1e5, where the solvers can fail:
    then ``lmi_found`` is False although every ρ < 1.  State coordinates that no damper ever changes (zero rows, e.g.
    ω_z) are constant inputs to the rest and are removed first (``pinned``).  :func:`lyapunov_check` passes the feed
    at its slope only: the saturated branch of the feed commands exactly v_z = 0, which closes no loop on z (the z
    deflection stays where it is) — the continuous-time sector vertex a = 0 has no sampled-data counterpart.
    ``search_lmi=False`` skips the LMI (``lmi_found`` False, ``lmi_t`` NaN), e.g. when the small-gain ball of
    :func:`sampled_gain_disc` already certifies switching.
    """
    dampers = np.asarray(dampers, float)
    if dampers.ndim != 3 or dampers.shape[1:] != (6, 6):
        raise ValueError(f"dampers must have shape (K, 6, 6), got {dampers.shape}")
    K_s = _gain(servo_stiffness, "servo_stiffness")
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period}")
    if not filter_time_constant >= 0:
        raise ValueError(f"filter_time_constant must be ≥ 0, got {filter_time_constant}")
    if not sensor_filter_time_constant >= 0:
        raise ValueError(f"sensor_filter_time_constant must be ≥ 0, got {sensor_filter_time_constant}")
    if not (isinstance(delay_steps, (int, np.integer)) and delay_steps >= 0):
        raise ValueError(f"delay_steps must be an integer ≥ 0, got {delay_steps!r}")
    sensor = sensor_filter_time_constant > 0
    if sensor and delay_steps < 1:
        raise ValueError("a sampled sensor filter is one of the delay steps: delay_steps must be ≥ 1")
    d_e = int(delay_steps) - int(sensor)  # pure delays of e
    Phi = _sampled_loop(dampers, K_s, period, filter_time_constant, int(delay_steps), sensor_filter_time_constant)
    n = Phi.shape[1]
    # Axes the controller never commands (a zero row in every damper, e.g. ω_z) keep e constant: such a coordinate is
    # a constant input to the rest of the loop (it moves the fixed point only) and is removed before the test.
    unit = np.eye(n)
    keep = np.array([not np.all(Phi[:, s, :] == unit[s]) for s in range(n)])
    Phi = Phi[:, keep][:, :, keep]
    rho = np.abs(np.linalg.eigvals(Phi)).max(axis=1)
    pinned = np.flatnonzero(~keep)
    if rho.max() >= 1.0 or not search_lmi:
        return SampledDataResult(spectral_radii=rho, lmi_found=False, lmi_t=math.inf if search_lmi else math.nan,
                                 P=None, Phi=Phi, pinned=pinned)
    # Coordinates in which the mean vertex is a Euclidean contraction: R from its discrete Lyapunov matrix
    # (Φ̄ᵀ P0 Φ̄ − P0 + I = 0, P0 = RᵀR).  The search then starts near P = I whatever the units of e and w̄.
    # First the units: w̄ per axis in units of K_s·e (so w̄ ≈ −e on a stiff axis).
    ks = np.abs(np.diag(K_s)).copy()
    ks[ks == 0] = 1.0
    S_inv = np.diag(1.0 / np.r_[np.ones(6), ks, np.ones(6 * d_e), ks if sensor else np.zeros(0)][keep])
    S = np.linalg.inv(S_inv)
    Phi_u = np.array([S_inv @ F @ S for F in Phi])
    P0 = solve_discrete_lyapunov(Phi_u.mean(axis=0).T, np.eye(Phi.shape[1]))
    try:
        R = np.linalg.cholesky(_sym(P0)).T @ S_inv
    except np.linalg.LinAlgError:  # the mean vertex itself is not stable: no common P exists either
        return SampledDataResult(spectral_radii=rho, lmi_found=False, lmi_t=math.inf, P=None, Phi=Phi, pinned=pinned)
    R_inv = np.linalg.inv(R)
    Phi_b = [R @ F @ R_inv for F in Phi]
    n_r = Phi.shape[1]
    t, P, solver = _minimax_lmi(lambda P, t: [t * np.eye(n_r) + P - F.T @ P @ F for F in Phi_b], n_r, kappa)
    found = _verified(P, [] if P is None else [F.T @ P @ F - P for F in Phi_b])
    if P is not None:
        P = R.T @ P @ R
    return SampledDataResult(spectral_radii=rho, lmi_found=found, lmi_t=t, P=P, Phi=Phi, pinned=pinned)


def lyapunov_check(m: GmrModel, K_P, K_I, K_d, *, feed: FeedRule | None = FeedRule(), inertia=None,
                   servo_stiffness=None, period: float = 1e-3, filter_time_constant: float = 5e-3,
                   delay_steps: int = 1, sensor_filter_time_constant: float = 0.0, rtol: float = 1e-8,
                   preload_tol: float = 1e-9, kappa: float = 1e6) -> LyapunovReport:
    """Theorem 1 (3.13–3.16) on the 6-D embedding, the corrected conditions, and the certificates beyond it.

    Parameters
    ----------
    m : a model with 6 wrench inputs and 4 (:data:`OUTPUT_NAMES`) or 6 (:data:`TWIST_NAMES`) outputs.
    K_P, K_I : (6, 6) or (6,) inner-loop gains on the twist [ω; v] (Theorem 1's τ_v = K_P(ẋ_c − ẋ) − K_I x).
    K_d : (6, 6) or (6,) environment damping, w = −K_d ẋ (wrench on the peg, [τ; f] ← [ω; v]).
    feed : the Sec. 3.4 feed rule included in the embedding (None for a 6-output model or no feed).
    inertia : (6, 6) Cartesian inertia or (k, 6, 6) inertias spanning the workspace, for the SDP search (a); without
        it the SDP is not run.
    servo_stiffness : (6, 6) or (6,) K_s for the sampled-data check (c) with ``period``, ``filter_time_constant``,
        ``delay_steps``, ``sensor_filter_time_constant`` (see :func:`sampled_data_check`); without it the check is
        not run.
    rtol : a semidefinite condition holds if its margin ≥ −rtol · (scale of the matrices); a definite one needs
        margin > rtol · scale.  preload_tol : 3.15 holds if every ‖b^i‖ ≤ preload_tol (m/s, rad/s).

    Returns
    -------
    LyapunovReport; margins are minimum eigenvalues of symmetric parts (units of the matrix), for 3.15 −max‖b^i‖.
    """
    K_P, K_I, K_d = _gain(K_P, "K_P"), _gain(K_I, "K_I"), _gain(K_d, "K_d")
    dampers = embedded_dampers(m, feed)
    n_feed = len(_feed_vertices(feed))
    nP, nI, nd = (np.linalg.norm(K, 2) for K in (K_P, K_I, K_d))
    nA = max(np.linalg.norm(dampers, 2, axis=(1, 2)).max(), 1e-300)
    C = {}

    mP = float(_min_eig(K_P))
    C["3.13"] = Condition("3.13", bool(mP >= -rtol * nP), mP, "K_P ⪰ 0: λmin(sym K_P)")
    skew = np.linalg.norm(K_I - K_I.T, 2) / 2
    mI = float(_min_eig(K_I)) if skew <= rtol * nI else -float(skew)
    C["3.14"] = Condition("3.14", bool(mI > rtol * nI), mI,
                          "K_I ≻ 0: λmin(K_I)" if skew <= rtol * nI else "K_I is not symmetric: −‖skew(K_I)‖₂")
    b = np.linalg.norm(m.preloads, axis=1)
    worst = int(b.argmax())
    fp = "" if feed is None or feed.speed == 0 else (f"; the feed's constant preload {feed.speed:g} m/s on v_z only "
                                                     f"shifts the equilibrium")
    C["3.15"] = Condition("3.15", bool(b.max() <= preload_tol), -float(b.max()),
                          f"μ̄_ẋ ≡ 0: −max_i ‖μ^i_ẋ − A^i μ^i_w‖ (worst damper {worst}){fp}")
    S16 = _min_eig(K_P @ dampers @ K_d)
    k16 = int(S16.argmin())
    C["3.16"] = Condition("3.16", bool(S16.min() >= -rtol * nP * nA * nd), float(S16.min()),
                          f"K_P A^i K_d ⪰ 0 on the 6-D embedding: min λmin(sym) (worst damper {k16 // n_feed})")
    md = float(_min_eig(K_d))
    C["K_d ⪰ 0"] = Condition("K_d ⪰ 0", bool(md >= -rtol * nd), md, "passive environment: λmin(sym K_d)")
    Sdis = _min_eig(K_P @ dampers @ K_d + K_P + K_d)
    kdis = int(Sdis.argmin())
    scale = nP * nA * nd + nP + nd
    C["dissipation"] = Condition(
        "dissipation", bool(Sdis.min() > rtol * scale), float(Sdis.min()),
        f"sym(K_P Â K_d + K_P + K_d) ≻ 0 on every vertex: min λmin (worst damper {kdis // n_feed})")

    theorem1 = all(C[k].holds for k in ("3.13", "3.14", "3.15", "3.16"))
    base = C["3.14"].holds and C["3.15"].holds
    certificate, sdp = None, None
    if base and C["dissipation"].holds:
        certificate = "theorem1" if theorem1 and C["K_d ⪰ 0"].holds else "energy"
    elif base and inertia is not None:
        M = np.asarray(inertia, float)
        M = M[None] if M.ndim == 2 else M
        if M.ndim != 3 or M.shape[1:] != (6, 6) or not np.all(np.isfinite(M)):
            raise ValueError(f"inertia must be a finite (6, 6) or (k, 6, 6) array, got shape {M.shape}")
        if np.any(_min_eig(M) <= 0) or not np.allclose(M, _sym(M)):
            raise ValueError("inertia must be symmetric positive definite")
        sdp = common_lyapunov_search(dampers, M, K_P, K_I, K_d, kappa)
        certificate = "sdp" if sdp.found else None

    sampled = None
    if servo_stiffness is not None:
        K_s = _gain(servo_stiffness, "servo_stiffness")
        ball = False
        if _is_diagonal(K_s) and np.all(np.diag(K_s) > 0):
            g0, r = sampled_gain_disc(period, filter_time_constant, delay_steps, sensor_filter_time_constant)
            axes = np.flatnonzero(embedding(m.output_dim).any(axis=1))
            A6 = np.einsum("ij,njk->nik", embedding(m.output_dim), m.admittances)
            dev = np.linalg.norm(_loop_gains(A6, K_s, period, axes) - g0 * np.eye(axes.size), 2, axis=(1, 2))
            ball = bool(dev.max() < r)
            C["sampled_small_gain"] = Condition(
                "sampled_small_gain", ball, float(1.0 - dev.max() / r),
                f"every damper in the small-gain ball ‖T K_s^½ Â K_s^½ − {g0:.3g} I‖₂ < r = {r:.3g} on the commanded "
                f"axes {[TWIST_NAMES[a] for a in axes]}: 1 − max ‖·‖/r (worst damper {int(dev.argmax())}); "
                f"sufficient for any switching among the dampers (sampled_gain_disc), not required for `stable`")
        sampled = sampled_data_check(dampers[n_feed - 1::n_feed], K_s, period, filter_time_constant,
                                     delay_steps, kappa, sensor_filter_time_constant, search_lmi=not ball)
        rho = sampled.max_spectral_radius
        lmi = ("not searched (the small-gain ball certifies it)" if ball else
               f"{'found' if sampled.lmi_found else 'not found'} (t = {sampled.lmi_t:.3g})")
        C["sampled_data"] = Condition(
            "sampled_data", bool(rho < 1.0), 1.0 - rho,
            f"T = {period:g} s, τ = {filter_time_constant:g} s, d = {delay_steps}, τ_s = "
            f"{sensor_filter_time_constant:g} s: 1 − max spectral radius of the "
            f"frozen-damper loops (ρ = {rho:.4g}); a common discrete Lyapunov function for arbitrary switching {lmi}")
    stable = certificate is not None and (sampled is None or C["sampled_data"].holds)
    return LyapunovReport(conditions=C, theorem1=theorem1, certificate=certificate, stable=stable, dampers=dampers,
                          sdp=sdp, sampled=sampled)


# ------------------------------------------------------------------------------------------------------------------
# (b) Stable by construction
# ------------------------------------------------------------------------------------------------------------------
def _loop_gains(admittances6, K_s, period: float, axes) -> np.ndarray:
    """G^i = T K_s^½ Â^i K_s^½ on the given twist axes (principal block): (N, k, k); K_s diagonal (6, 6)."""
    kh = np.sqrt(np.diag(K_s))[axes]
    return period * kh[:, None] * np.asarray(admittances6)[:, axes][:, :, axes] * kh[None, :]


def _is_diagonal(K) -> bool:
    return bool(np.all(K == np.diag(np.diag(K))))


def fit_stable_gmr(W, V, K_P, K_d, *, condition: str = "3.16", feed: FeedRule | None = FeedRule(),
                   n_components: int = 15, random_state: int = 0, reg_covar: float = 1e-6,
                   ridge: float = 1e-8, standardize: bool = False, servo_stiffness=None, period: float = 1e-3,
                   filter_time_constant: float = 5e-3, delay_steps: int = 1,
                   sensor_filter_time_constant: float = 0.0, sampled_margin: float = 0.1,
                   zero_inputs=()) -> GmrModel:
    """A GMR whose every damper satisfies 3.15 and an LMI by construction (SEDS-like, Khansari-Zadeh & Billard).

    Fits :func:`fit_gmr`, keeps its gates (α^i, μ^i_w, Σ^i_w, hence h(w)), and re-solves all admittances jointly:

        min_{A^1..A^N}  Σ_n ‖v_n − Σ_i h^i(w_n) A^i w_n‖² + ridge·tr(G)/N ‖(A − A_0) S‖²
        s.t.  sym(K_P Â^{i,k} K_d) ⪰ 0            (condition="3.16"),  or
              sym(K_P Â^{i,k} K_d + K_P + K_d) ⪰ ε (condition="dissipation", ε = 1e-4 (‖K_P‖ + ‖K_d‖)),
              ‖T K_s^½ (E A^i)_LL K_s^½ − g0 I‖₂ ≤ (1 − sampled_margin) r   (if ``servo_stiffness`` is given),

    over every vertex (i, k) of the embedding (module docs); the preloads are zero (μ^i_ẋ = A^i μ^i_w, 3.15), so the
    prediction is linear in the A^i and the problem is a convex SDP (Drake MathematicalProgram, Clarabel).  The
    joint covariances are rebuilt with the new cross blocks ``Σ_ẋw = A Σ_w`` and the old conditional covariance.

    The last constraint certifies the sampled-data loop of :func:`sampled_data_check` by construction: (g0, r) is
    the small-gain disc of :func:`sampled_gain_disc` for that loop, L the axes the model commands (rows of E; ω_x,
    ω_y, v_x, v_y for a 4-output model).  Every blend of such dampers, however h(w) switches, is inside the ball, so
    the loop on L is stable; the feed's v_z row (only its slope on f_z, the same in every damper) is a scalar loop of
    its own whose output enters L as an input (a cascade), and ω_z is not commanded.  So this needs the feed's scalar
    loop to be stable, which is checked (``ValueError`` otherwise).

    Parameters
    ----------
    W (n, 6), V (n, 4) : as :func:`fit_gmr`.  K_P, K_d : (6, 6) or (6,) gains the certificate is for.
    condition : "3.16" (the printed condition) or "dissipation" (the weaker condition of the corrected proof).
    standardize : the least-squares problem and its ridge in units of the wrench channels' standard deviations
        (S = diag(std W); else S = I).  Torques (~0.1 N·m) and forces (~10 N) differ by two orders, and at a single
        contact the moment is nearly collinear with the force (τ ≈ p × f): an SI ridge then leaves the torque columns
        free to take large, opposing entries.  The constraints are in SI either way.
    servo_stiffness : (6,) or diagonal (6, 6) K_s (N·m/rad, N/m) of the sampled loop, with ``period``,
        ``filter_time_constant``, ``delay_steps``, ``sensor_filter_time_constant`` as in :func:`lyapunov_check`;
        None: no sampled-data constraint.  sampled_margin : in [0, 1), the fraction of r kept in reserve (the disc
        comes from a frequency grid).
    zero_inputs : names of :data:`WRENCH_NAMES` that no admittance reacts to: their columns of every A^i are held at
        zero (a structural constraint of the fit, e.g. ``("tau_z",)`` when ω_z = 0 and nothing should answer the
        twisting moment; the gates still see every channel).
    """
    zero_cols = []
    for name in zero_inputs:
        if name not in WRENCH_NAMES:
            raise ValueError(f"zero_inputs must name wrench channels of {WRENCH_NAMES}, got {name!r}")
        zero_cols.append(WRENCH_NAMES.index(name))
    if condition not in ("3.16", "dissipation"):
        raise ValueError(f"condition must be '3.16' or 'dissipation', got {condition!r}")
    K_P, K_d = _gain(K_P, "K_P"), _gain(K_d, "K_d")
    if not ridge >= 0:
        raise ValueError(f"ridge must be ≥ 0, got {ridge}")
    if not 0 <= sampled_margin < 1:
        raise ValueError(f"sampled_margin must be in [0, 1), got {sampled_margin}")
    m0 = fit_gmr(W, V, n_components, random_state, reg_covar=reg_covar)
    if m0.input_dim != 6 or (m0.output_dim == 6 and feed is not None):
        raise ValueError("fit_stable_gmr needs W (n, 6) and V (n, 4) (or V (n, 6) in twist order with feed=None)")
    W, V = _check_data(W, V)
    N, dw, dv = m0.n_components, m0.input_dim, m0.output_dim
    E = embedding(dv)
    sw = np.maximum(W.std(axis=0), 1e-300) if standardize else np.ones(dw)
    H = m0.weights(W)
    F = (H[:, :, None] * (W / sw)[:, None, :]).reshape(len(W), N * dw)  # v̂ = F θ, θ = stacked (A^i S)ᵀ (N·dw, dv)
    G = F.T @ F
    lam = ridge * np.trace(G) / N
    theta0 = (m0.admittances * sw).transpose(0, 2, 1).reshape(N * dw, dv)
    try:
        L = np.linalg.cholesky(G + lam * np.eye(N * dw))
    except np.linalg.LinAlgError:
        raise ValueError("the gated design matrix is singular (a constant wrench channel or too few samples): "
                         "use ridge > 0") from None
    rhs = np.linalg.solve(L, F.T @ V + lam * theta0)  # ‖Lᵀθ − rhs‖² = objective + const
    disc = None
    if servo_stiffness is not None:
        K_s = _gain(servo_stiffness, "servo_stiffness")
        if not _is_diagonal(K_s) or np.any(np.diag(K_s) <= 0):
            raise ValueError("servo_stiffness must be diagonal with positive entries for the sampled-data constraint")
        g0, r = sampled_gain_disc(period, filter_time_constant, delay_steps, sensor_filter_time_constant)
        axes = np.flatnonzero(E.any(axis=1))
        if feed is not None and feed.speed > 0:
            Fz = np.zeros((1, 6, 6))
            Fz[0, _IV_Z, _IF_Z] = feed.admittance
            rho_feed = sampled_data_check(Fz, K_s, period, filter_time_constant, delay_steps, kappa=1e6,
                                          sensor_filter_time_constant=sensor_filter_time_constant).max_spectral_radius
            if rho_feed >= 1.0:
                raise ValueError(f"the feed's own sampled loop is unstable (ρ = {rho_feed:.4g}): lower "
                                 f"feed.speed / feed.stop_force or servo_stiffness[5]")
        disc = (g0, (1.0 - sampled_margin) * r, axes, K_s)
    # Scaled for the solver: θ = θ_s θ̃, residual / ‖rhs‖, every LMI / c (a positive factor leaves it unchanged).
    th_s = max(np.abs(theta0).max(), 1e-300)
    r_s = max(np.linalg.norm(rhs), 1e-300)
    verts = _feed_vertices(feed)
    nP, nd = np.linalg.norm(K_P, 2), np.linalg.norm(K_d, 2)
    c = nP * nd * max(th_s * np.abs(1.0 / sw).max(), verts[-1]) + (nP + nd if condition == "dissipation" else 0.0)
    eps = 0.0 if condition == "3.16" else 1e-4 * (nP + nd) / c  # well above lyapunov_check's rtol · scale
    prog = MathematicalProgram()
    theta_t = prog.NewContinuousVariables(N * dw, dv, "theta")
    s = prog.NewContinuousVariables(1, "s")[0]
    with np.errstate(invalid="ignore"):  # see _minimax_lmi
        resid = ((L.T * (th_s / r_s)) @ theta_t - rhs / r_s).reshape(-1)
        prog.AddLorentzConeConstraint(np.r_[s, resid])
        prog.AddLinearCost(s)
        for i in range(N):
            for col in zero_cols:
                prog.AddBoundingBoxConstraint(0.0, 0.0, theta_t[i * dw + col, :])
            A6 = (E * th_s) @ theta_t[i * dw:(i + 1) * dw, :].T / sw  # E A^i in SI
            for a in verts:
                Fz = np.zeros((6, 6))
                Fz[_IV_Z, _IF_Z] = a
                X = (K_P / c) @ (A6 + Fz) @ K_d
                if condition == "dissipation":
                    X = X + (K_P + K_d) / c
                prog.AddPositiveSemidefiniteConstraint(0.5 * (X + X.T) - eps * np.eye(6))
            if disc is not None:
                g0, rad, axes, K_s = disc
                k = axes.size
                D = _loop_gains(A6[None], K_s, period, axes)[0] - g0 * np.eye(k)
                prog.AddPositiveSemidefiniteConstraint(np.block([[rad * np.eye(k), D], [D.T, rad * np.eye(k)]]))
    res = ClarabelSolver().Solve(prog)
    if not res.is_success():
        raise ValueError(f"the constrained fit failed ({res.get_solution_result()}): condition {condition!r} "
                         f"{'and the sampled-data ball ' if disc is not None else ''}may be infeasible for these gains")
    theta = th_s * res.GetSolution(theta_t)
    A = theta.reshape(N, dw, dv).transpose(0, 2, 1) / sw
    S_cond = m0.covariances[:, dw:, dw:] - np.einsum("nij,nkj->nik", m0.admittances, m0.covariances[:, dw:, :dw])
    return GmrModel.from_dampers(m0.priors, m0.means[:, :dw], m0.covariances[:, :dw, :dw], A, None, S_cond)
