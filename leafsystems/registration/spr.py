"""Structure Preserved Registration (SPR), dissertation Sec. 4.4: the EM and :func:`register`.

:func:`register` moves a source point set ``X`` (N, D) onto a target ``Y`` (M, D), D = 2 or 3, by EM on a Gaussian
mixture whose centroids are the warped source points T(X), regularised by a smooth global motion (Gaussian kernel,
weight λ) and by the local structure of ``X`` (MLLE weights, weight τ).  It returns an :class:`SprResult` with T(X)
in Y's frame, the posteriors P, σ² and the kernel weights W (T at any point: ``SprResult.transform``).

Notation (normalised coordinates throughout the EM)::

    X  (N, D)  source points             Y   (M, D)  target points
    G  (N, N)  G_ij = g(x_i - x_j) = exp(-|x_i - x_j|^2 / (2 β^2))       (Theorem 3, Eq. 4.22)
    W  (N, D)  kernel weights            T(z) = z + Σ_n w_n g(z - x_n)     (displacement form, see below)
    P  (N, M)  P_nm = p(n | y_m)         Eq. (4.8), with the uniform outlier weight μ (``w``)
    Φ  (N, N)  Σ_l S^(l)ᵀ S^(l)          Eq. (4.33), from the MLLE weights of Eqs. (4.12)-(4.17)

Corrections to the printed equations and extensions (derivations: ``docs/derivations/spr.md``, by section number):

1. Displacement form: (4.34)/(4.36) as printed take T(X) = G W; here T(X) = X + G W, right-hand side P Y - d(P1) X.
2. Local term on the displacement: E_Local = Σ_nl |Σ_i S_ni^(l) v(x_i)|² with v = GW, not on T(X) (4.18/4.32).
3. Woodbury: (4.37) as printed lacks the factor 1/(λσ²) in front of the inner inverse.
4. Unpenalised translation t (``SprParams.translation``, beyond the dissertation): T(X) = X + G W + 1 tᵀ.
5. Outlier weight μ by EM (``estimate_w``, beyond the dissertation), with the density 1/V in place of (4.4)'s 1/M;
   with ``estimate_w="auto"`` (default) only when the fixed-μ fit leaves more than ``_W_GATE`` of the target
   unexplained (:func:`_outliers_above`), in a second EM continued from the first one's result.
6. Robust target frame (``robust_normalize``): the target re-normalised from a first pass's correspondences.
7. Visibility prior (``gamma``, beyond the dissertation): -γ/2 Σ_n h_n |(GW)_n|² added to (4.29).
8. ``debias``: the mixture's own deconvolution bias subtracted from each M-step, so that T = id for Y = X.

Stopping (``SprParams.converge``, beyond the dissertation): by default when T(X) and σ² have settled (the RMS step
of T(X) ≤ ``tol``, |Δσ²| ≤ 2 % of σ², twice in a row; 4× tighter with μ by EM and for the fit that decides the
visibility pass); the relative change of Q̃ (``"q"``) and pycpd's |Δσ²| test (``"sigma2"``) on request.

Acceleration (Sec. 4.4, chosen automatically by size; each path is tested against the dense one):

* ``solver="lowrank"`` (N > 600): randomised top eigenpairs of G (:func:`kernel_eigs`, G formed once up to N = 4000,
  applied block-wise beyond), kept down to a relative eigenvalue of 1e-9; the M-step then costs O(N k²) with the
  corrected Woodbury identity.  After convergence W is projected onto span(U) so that ``transform`` (which evaluates
  the exact kernel) reproduces ``X_warped`` at the source points (the Nyström extension of the low-rank field).
* ``estep="truncated"`` (N M ≥ 4e6, once the cut radius is below eight target spacings): each kernel sum keeps the
  nearest centroids within |y - x̄|² ≤ 2σ² · 20 (dropped weights < 2e-9), found on a KD-tree of X̄; P is then sparse.
* Dense E-steps with N M ≥ 250 000 run in float32 (error: :func:`_estep_dense`); exponents are clamped at -700
  (float32: -87) before ``np.exp``.

Measured speed and accuracy: ``docs/results.md``; the speed work and tried variants: ``docs/notes/registration.md``.
"""

import math
from dataclasses import dataclass

import numpy as np

from leafsystems.common.blas import one_blas_thread
from leafsystems.common.checks import as_points
from leafsystems.registration.estep import (_SINGLE_MIN, _TRUNC_CUT, _TRUNC_MIN, _DenseTarget, _Estep, _estep_dense,
                                            _estep_truncated, _outlier_constant)
from leafsystems.registration.kernel import _median_spacing, gaussian_kernel, initial_sigma2, kernel_eigs
from leafsystems.registration.local_structure import _DENSE_PHI_MAX, _local_structure
from leafsystems.registration.mstep import _mstep_dense_t, mstep_lowrank, mstep_translation
from leafsystems.registration.params import SprParams, SprResult

__all__ = ["register"]

_SIGMA2_MIN = 1e-10  # floor on σ² in normalised units (exact matches drive σ² to 0)
_FRAME_GATE = 0.2  # robust_normalize: a second pass only if the target frame moves by more (log-scale, offset)
_PASS2_SIGMA2 = 0.03  # ... starting from at least this σ² (normalised units; σ ≈ 0.17)
_HIDDEN_FRAC = 0.2  # visibility pass: only if more than this fraction of X has (almost) no correspondences
_VIS_SIGMA2_GATE = 2.0  # ... and its result only if its final σ² is at most this multiple of the first pass's
_W_MIN, _W_MAX = 1e-4, 0.99  # range of the EM-estimated outlier weight (μ = 0 would be absorbing)
# converge="step" (docs/notes/registration.md, "The default stopping test"): |Δσ²| <= _STEP_S σ² (or <= _STEP_ABS,
# σ² collapsing onto an exact match) with the RMS step of T(X) <= tol, _STEP_PATIENCE iterations in a row; in an EM
# with μ by EM and in the continued fit that decides the visibility pass, both bounds times _STEP_STRICT
_STEP_S = 2e-2
_STEP_ABS = 1e-7
_STEP_PATIENCE = 2
_STEP_STRICT = 0.25
_W_GATE = 0.15  # estimate_w="auto": re-register with μ by EM if the fixed-μ result leaves μ̂ above this


@dataclass(frozen=True)
class _Outliers:
    """How an EM treats the outlier weight μ: ``w`` fixed (or, with ``estimate``, the initial value, never below
    ``floor``), with the uniform density u = 1/V of the target's bounding box (``density``) or (4.4)'s 1/M."""

    w: float
    estimate: bool = False
    density: bool = False
    floor: float = _W_MIN


def _uniform_density(Yn: np.ndarray) -> float:
    """1/V, V the volume of the bounding box of Ŷ (each side at least 1e-3 of the longest)."""
    ext = Yn.max(axis=0) - Yn.min(axis=0)
    return 1.0 / float(np.prod(np.maximum(ext, 1e-3 * ext.max())))


def _outliers_above(Xw: np.ndarray, Yn: np.ndarray, sigma2: float, gate: float) -> bool:
    """Whether the ML outlier weight μ̂ of the converged mixture (centroids X̄ and σ² fixed, u = 1/V of
    :func:`_uniform_density`) exceeds ``gate``.  The log-likelihood L(μ) = Σ_m log((1 - μ) p_m + μ u), with
    p_m = Σ_n N(y_m; x̄_n, σ²I) / N, is concave in μ, so μ̂ > gate exactly when
    L'(gate) = Σ_m (u - p_m) / ((1 - gate) p_m + gate u) > 0: one pass over the target instead of a fixed-point
    iteration for μ̂ itself (its cost: ``docs/notes/registration.md``)."""
    N, D = Xw.shape
    d2 = gaussian_kernel(Yn, Xw, math.sqrt(sigma2))  # exp(-|y - x̄|² / (2σ²))
    p = d2.sum(axis=1) / (N * (2.0 * math.pi * sigma2) ** (D / 2.0))
    u = _uniform_density(Yn)
    return float(np.sum((u - p) / ((1.0 - gate) * p + gate * u))) > 0.0


def _normalization(A: np.ndarray, name: str) -> tuple[np.ndarray, float]:
    """Mean m and scale s with mean |a - m|² = s² (zero mean, unit total variance, Sec. 4.5)."""
    mean = A.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((A - mean) ** 2, axis=1)))
    if not scale > 1e-12 * (1.0 + float(np.abs(A).max())):
        raise ValueError(f"{name}: all points are identical (zero spread); registration is undefined")
    return mean, scale


@dataclass
class _Setup:
    """What every EM on one normalised source shares (built once per :func:`register`, whatever the passes):
    the kernel G (or its top eigenpairs U, λ_G), Φ, and Cᵀ = τ G Φ + λ I (or Φ U)."""

    use_lowrank: bool
    G: np.ndarray | None
    U: np.ndarray | None
    lamG: np.ndarray | None
    Phi: object
    CT: np.ndarray | None
    PhiU: np.ndarray | None


def _setup(Xn: np.ndarray, params: SprParams) -> _Setup:
    N = Xn.shape[0]
    beta, lam, tau = float(params.beta), float(params.lam), float(params.tau)
    use_lowrank = params.solver == "lowrank" or (params.solver == "auto" and N > 600)
    G = U = lamG = None
    if use_lowrank:
        eig = kernel_eigs.__wrapped__(Xn, beta)
        if eig is None and params.solver == "lowrank":
            eig = kernel_eigs.__wrapped__(Xn, beta, max_rank=N)
        if eig is not None:
            U, lamG = eig
        use_lowrank = eig is not None
    if not use_lowrank:
        G = gaussian_kernel(Xn, Xn, beta)
    Phi = None
    if tau > 0:
        Phi = _local_structure(Xn, params.k, params.rho, dense=N <= _DENSE_PHI_MAX)  # Xn validated (register)
    CT = PhiU = None
    if not use_lowrank:
        # (4.34): d(P1) G + σ² C with C = τ Φ G + λ I, kept as Cᵀ = τ G Φ + λ I for the in-place LU
        CT = lam * np.eye(N) if Phi is None else tau * (G @ Phi) + lam * np.eye(N)
    elif Phi is not None:
        PhiU = Phi @ U  # (N, k)
    return _Setup(use_lowrank, G, U, lamG, Phi, CT, PhiU)


def _em(Xn: np.ndarray, Yn: np.ndarray, params: SprParams, sigma2: float, hidden: np.ndarray | None = None,
        t0: np.ndarray | None = None, mu: "_Outliers | None" = None, W0: np.ndarray | None = None,
        strict: bool = False, setup: "_Setup | None" = None):
    """EM on normalised data.  Returns (W, t, X̄ = T(X), last E-step, σ², Q, iterations, converged, μ).

    ``hidden`` (N,) in [0, 1]: the weights h_n of the visibility prior (``SprParams.gamma``), or None.
    ``t0`` (D,): the translation of the first E-step (with ``SprParams.translation``), or None (zero).
    ``mu``: how the outlier weight μ is treated (:class:`_Outliers`); None: fixed at ``params.w`` with (4.4)'s u = 1/M.
    ``W0`` (N, D): the kernel weights to start from (continuing an EM, with its t as ``t0``), or None (zero).
    ``strict``: with ``converge="step"``, both bounds of the test times ``_STEP_STRICT`` (as with μ by EM).
    ``setup``: G, Φ and the M-step's constant part (:func:`_setup`), shared by the passes of one registration.
    """
    N, D = Xn.shape
    M = Yn.shape[0]
    lam, tau = float(params.lam), float(params.tau)
    w = float(params.w)
    setup = _setup(Xn, params) if setup is None else setup
    use_lowrank, G, U, lamG, Phi, CT, PhiU = (setup.use_lowrank, setup.G, setup.U, setup.lamG, setup.Phi, setup.CT,
                                              setup.PhiU)
    yy = np.einsum("ij,ij->i", Yn, Yn)
    yy_sum = float(yy.sum())
    mu = _Outliers(w) if mu is None else mu
    estimate_w = mu.estimate
    w_floor = mu.floor
    w = min(max(mu.w, w_floor), _W_MAX) if estimate_w else mu.w
    u = _uniform_density(Yn) if mu.density else 1.0 / M
    u_self = u if mu.density else 1.0 / N  # the self-E-step's uniform density (debias)
    trunc_ok = params.estep == "truncated" or (params.estep == "auto" and N * M >= _TRUNC_MIN)
    single = N * M >= _SINGLE_MIN
    target = _DenseTarget(Yn, yy, single)
    rhs = np.empty((N, D + 1 if params.translation else D))  # [R, P1] (item 4) or R
    R = rhs[:, :D]
    # try the truncated E-step once the cut radius is below eight target spacings
    trunc_sigma2 = (8.0 * _median_spacing(Yn)) ** 2 / (2.0 * _TRUNC_CUT) if trunc_ok else 0.0
    anchor = hidden is not None and params.frame == "source"
    Gh = None  # G h for the translation's equation with the visibility prior (docs/derivations/spr.md, 4)
    if hidden is not None and params.translation and not anchor:
        Gh = G @ hidden if not use_lowrank else U @ (lamG * (U.T @ hidden))
    t = np.zeros(D) if t0 is None else np.array(t0, dtype=float)
    xx = None  # |x̄_n|², carried from the σ² update to the next E-step
    if W0 is None:
        GW = np.zeros_like(Xn)
        W = np.zeros_like(Xn)
    else:  # continue from a previous EM's field (its W, t and σ²)
        W = np.array(W0, dtype=float)
        GW = G @ W if not use_lowrank else U @ (lamG[:, None] * (U.T @ W))
    Xw = Xn + GW + t
    Q_prev = None
    Q = -np.inf
    resid = None
    by_q = params.converge == "q"
    by_step = params.converge == "step"
    calm = 0
    tol_x = params.tol * (_STEP_STRICT if (estimate_w or strict) else 1.0)
    tol_s = _STEP_S * (_STEP_STRICT if (estimate_w or strict) else 1.0)

    def objective() -> float:
        """Q̃ of (4.29), displacement form, at the last M-step; the data term equals -N_P D/2 at its σ²."""
        reg = lam * float(np.vdot(W, GW))
        if Phi is not None:
            reg += tau * float(np.vdot(GW, Phi @ GW))
        if hidden is not None:
            V = GW + t if anchor else GW
            reg += params.gamma * float(hidden @ np.einsum("ij,ij->i", V, V))
        return -0.5 * resid / sigma2 - 0.5 * E.Np * D * math.log(sigma2) - 0.5 * reg

    converged = False
    restarted = False
    it = 0
    for it in range(1, int(params.max_iter) + 1):
        c = _outlier_constant(sigma2, w, N, u, D)
        E = None
        if trunc_ok and (params.estep == "truncated" or sigma2 < trunc_sigma2):
            E = _estep_truncated(Xw, Yn, sigma2, c)
            if E is None:
                trunc_sigma2 = sigma2 / 2.0  # too many neighbours in reach: retry once σ² has halved
        if E is None:
            E = _estep_dense(Xw, Yn, yy, sigma2, c, single, target, xx)
        if E.Np <= 1e-9 * M:
            # Every target point is explained as an outlier: σ² (e.g. a warm start) is far below the residuals.
            # Restart σ² from the data instead of stalling; a second collapse means the sets do not overlap.
            if restarted:
                raise ValueError("registration lost every correspondence (all target points explained as "
                                 "outliers); lower SprParams.w or check that X and Y overlap")
            restarted = True
            sigma2 = initial_sigma2(Xw, Yn)
            resid = None  # no M-step at this σ² (yet)
            continue
        # M-step (4.34) corrected: [d(P1) G + λσ² I + τσ² Φ G] W = P Y - d(P1) X; the visibility prior
        # -γ/2 Σ h_n |(GW)_n|² adds γσ² d(h) G to the matrix, i.e. P1 -> P1 + γσ² h on its left (derivation, 7).
        np.multiply(E.P1[:, None], Xn, out=R)
        np.subtract(E.PY, R, out=R)
        P1m = E.P1 if hidden is None else E.P1 + (params.gamma * sigma2) * hidden
        if params.debias:
            # the self-posterior means x̂ of X̄ against itself; R -= d(P1) (x̂ - X̄)  (docs/derivations/spr.md, 8)
            Es = _estep_dense(Xw, Xw, np.einsum("ij,ij->i", Xw, Xw), sigma2,
                              _outlier_constant(sigma2, w, N, u_self, D), single)
            R -= E.P1[:, None] * (Es.PY / np.maximum(Es.P1, 1e-300)[:, None] - Xw)
        if params.translation:
            # [R, P1]: the Schur solve of item 4; in the source frame the visibility prior holds the whole
            # displacement of unseen nodes, P1 -> P1 + γσ² h in the translation's equations too
            rhs[:, D] = P1m if anchor else E.P1
        if not use_lowrank:
            W = _mstep_dense_t(G, CT, P1m, rhs, sigma2)
        else:
            W = mstep_lowrank(U, lamG, PhiU, P1m, rhs, lam, tau, sigma2)
        if params.translation:
            t_old = t
            W, t = mstep_translation(W, lam, params.gamma if Gh is not None else 0.0, Gh)
        GW_old = GW
        GW = G @ W if not use_lowrank else U @ (lamG[:, None] * (U.T @ W))
        np.add(Xn, GW, out=Xw)
        Xw += t
        # σ² (4.35) with T(X) = X + GW.
        xx = np.einsum("ij,ij->i", Xw, Xw)  # also the next dense E-step's |x̄|²
        resid = E.pt1_dot(yy, yy_sum) - 2.0 * float(np.vdot(Xw, E.PY)) + float(E.P1 @ xx)
        sigma2_new = max(resid / (E.Np * D), _SIGMA2_MIN)
        dw = 0.0
        if estimate_w:
            w_new = min(max(1.0 - E.Np / M, w_floor), _W_MAX)  # M-step of the mixing weight of (4.2)-(4.3)
            dw, w = abs(w_new - w), w_new
        step = abs(sigma2_new - sigma2)
        sigma2 = sigma2_new
        if by_q:
            Q = objective()
            done = Q_prev is not None and abs(Q - Q_prev) <= params.tol * max(abs(Q_prev), 1.0)
            Q_prev = Q
        elif by_step:
            dX = GW - GW_old
            if params.translation:
                dX += t - t_old
            dx = math.sqrt(float(np.vdot(dX, dX)) / N)
            calm = calm + 1 if (dx <= tol_x and dw <= tol_x
                                and (step <= tol_s * sigma2 or step <= _STEP_ABS)) else 0
            done = calm >= _STEP_PATIENCE
        else:
            done = step <= params.tol  # pycpd's DeformableRegistration test, |Δσ²| in normalised units
        if done or sigma2 <= _SIGMA2_MIN:
            converged = True
            break
    if not by_q and resid is not None:
        Q = objective()
    if use_lowrank:
        W = U @ (U.T @ W)  # Nyström-consistent weights: the exact kernel then reproduces X̄ at X
    return W, t, Xw, E, sigma2, Q, it, converged, w


def _robust_target_frame(Xn, Yn, E: _Estep, y_mean, y_scale, y_rot):
    """The target's normalisation re-estimated from the correspondences of a first registration.

    Each target point y_m gets the posterior-mean source point x̂_m = Σ_n P_nm x_n / Σ_n P_nm and the inlier
    weight r_m = Σ_n P_nm.  The weighted similarity (s, R, t) with x̂_m ≈ s R y_m + t (Umeyama 1991) then puts the
    target into the source's normalised frame: outliers (r ≈ 0) no longer shift or shrink it, and an occluded
    target is no longer blown up to unit variance.  Returns the new (y_mean, y_scale, y_rot), or None when the fit
    changes the scale by less than e^±0.2 and the offset by less than 0.2 (normalised units): then the first
    pass stands (a second pass under pure deformation only cost accuracy: ``docs/notes/registration.md``).
    """
    r = np.asarray(E.Pt1).ravel()
    keep = r > 1e-6 * max(r.max(), 1e-300)
    if keep.sum() < Yn.shape[1] + 1:
        return None
    P = E.matrix()
    Pk = P[:, keep] if isinstance(P, np.ndarray) else P.tocsc()[:, np.flatnonzero(keep)]
    xhat = np.asarray(Pk.T @ Xn) / r[keep, None]
    a, b, rk = Yn[keep], xhat, r[keep] / r[keep].sum()
    ma, mb = rk @ a, rk @ b
    S = (b - mb).T @ ((a - ma) * rk[:, None])  # Σ_m r_m (x̂_m - m_b)(y_m - m_a)ᵀ
    U, sv, Vt = np.linalg.svd(S)
    d = np.ones(len(sv))
    d[-1] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ np.diag(d) @ Vt
    var_a = rk @ np.sum((a - ma) ** 2, axis=1)
    s = float(sv @ d) / var_a
    if not s > 0:
        return None
    t = mb - s * R @ ma
    if abs(math.log(s)) < _FRAME_GATE and np.linalg.norm(t) < _FRAME_GATE:
        return None  # the moment-based frame was fine: keep the first pass
    # ŷ' = s R ŷ + t with ŷ = (y - m) y_rot / sc   =>   ŷ' = (y - m') y_rot Rᵀ / sc',  sc' = sc / s
    new_scale = y_scale / s
    new_rot = y_rot @ R.T
    new_mean = y_mean - new_scale * (t @ new_rot.T)
    return new_mean, new_scale, new_rot


def _hidden_weights(E: _Estep, N: int) -> np.ndarray:
    """h_n = (1 - min(1, p_n))³ with p_n = (P1)_n N / N_P the support of x_n relative to the average node.

    0 for a node with its share of target points, 1 for one with none (an occluded part of X).
    """
    p = E.P1 * (N / max(E.Np, 1e-300))
    return np.clip(1.0 - p, 0.0, 1.0) ** 3


@dataclass
class _Fit:
    """The state of one registration in a fixed source frame (:func:`_fit`)."""

    Xn: np.ndarray
    Yn: np.ndarray
    W: np.ndarray
    t: np.ndarray
    Xw: np.ndarray
    E: _Estep
    sigma2: float
    Q: float
    iterations: int
    converged: bool
    w: float
    y_mean: np.ndarray
    y_scale: float
    y_rot: np.ndarray


def _fit(Xn: np.ndarray, Y: np.ndarray, params: SprParams, y_mean, y_scale) -> _Fit:
    """The passes of :func:`register` for the normalised source ``Xn``: the EM (twice with ``robust_normalize`` if
    the target frame moves), the EM with μ by EM (``estimate_w="auto"``, if the fixed-μ fit leaves more than
    ``_W_GATE`` of the target unexplained) and the visibility pass (``gamma``)."""
    D = Xn.shape[1]
    y_rot = np.eye(D)
    total = 0
    w0 = float(params.w)
    # μ by EM from the start (True; params.w its floor), never (False), or only when needed ("auto")
    mu = _Outliers(w0, estimate=True, density=True, floor=max(w0, _W_MIN)) if params.estimate_w is True else None
    passes = 2 if (params.robust_normalize and params.normalize and params.frame == "own") else 1
    setup = _setup(Xn, params)  # Xn is the same in every pass
    for p in range(passes):
        Yn = (Y - y_mean) @ y_rot / y_scale
        # With the translation the EM starts from the centroids aligned, t0 = mean(Ŷ) - mean(X̂): then Y + c gives
        # exactly T + c (translation-equivariance, docs/derivations/spr.md, 4), in either frame.  The second pass's
        # frame is aligned by the correspondences already (an occluded target's centroid is off on purpose): t0 = 0.
        t0 = Yn.mean(axis=0) - Xn.mean(axis=0) if (params.translation and p == 0) else np.zeros(D)
        if params.sigma2_init is not None:
            sigma2 = params.sigma2_init / y_scale**2
        elif p == 0:
            sigma2 = initial_sigma2(Xn + t0, Yn)
        else:
            # the frames are aligned now: a data-sized σ² would re-run the coarse phase that squeezes the unmatched
            # part of X onto the target; start from the first pass's σ², at least _PASS2_SIGMA2
            sigma2 = max(sigma2_y / y_scale**2, _PASS2_SIGMA2)
        sigma2_start = sigma2
        W, t, Xw, E, sigma2, Q, it, converged, w = _em(Xn, Yn, params, sigma2, t0=t0, mu=mu, setup=setup)
        total += it
        sigma2_y = sigma2 * y_scale**2
        if p + 1 < passes:
            frame = _robust_target_frame(Xn, Yn, E, y_mean, y_scale, y_rot)
            if frame is None:
                break
            y_mean, y_scale, y_rot = frame
    if params.estimate_w == "auto" and _outliers_above(Xw, Yn, sigma2, _W_GATE):
        # the fixed-μ fit leaves part of the target unexplained: run the EM again with μ by EM (docs/derivations/spr.md,
        # section 5); estimating μ from the start instead lets clean targets settle for partial matches
        mu = _Outliers(w0, estimate=True, density=True)
        # ... continued from the fixed-μ fit (W, t, σ²) rather than from scratch (docs/notes/registration.md)
        W, t, Xw, E, sigma2, Q, it, converged, w = _em(Xn, Yn, params, sigma2, t0=t, mu=mu, W0=W, setup=setup)
        total += it
    if params.gamma > 0:
        hidden = _hidden_weights(E, Xn.shape[0])
        if np.mean(hidden > 0.5) > _HIDDEN_FRAC and params.converge == "step":
            # the gate below compares with this fit's σ²: continue it under the strict test
            mu_now = None if mu is None else _Outliers(w, mu.estimate, mu.density, mu.floor)
            W, t, Xw, E, sigma2, Q, it, converged, w = _em(Xn, Yn, params, sigma2, t0=t, mu=mu_now, W0=W,
                                                           strict=True, setup=setup)
            total += it
            hidden = _hidden_weights(E, Xn.shape[0])
        if np.mean(hidden > 0.5) > _HIDDEN_FRAC:
            # the visibility pass keeps μ (an estimated μ is not re-estimated: under the prior's pull it can run away)
            mu_vis = None if mu is None else _Outliers(w, density=mu.density)
            second = _em(Xn, Yn, params, sigma2_start, hidden, t0, mu=mu_vis, setup=setup)
            total += second[6]
            if second[4] <= _VIS_SIGMA2_GATE * sigma2:  # else the prior fought the seen part: keep the first pass
                W, t, Xw, E, sigma2, Q, it, converged, w = second
    return _Fit(Xn, Yn, W, t, Xw, E, sigma2, Q, total, converged, w, y_mean, y_scale, y_rot)


@one_blas_thread
def register(X: np.ndarray, Y: np.ndarray, params: SprParams | None = None) -> SprResult:
    """Registers the source ``X`` onto the target ``Y`` by SPR (Sec. 4.4; corrections in the module docstring).

    Parameters
    ----------
    X : (N, D) array, source (moved), D = 2 or 3, N ≥ k + 1.
    Y : (M, D) array, target, M ≥ 1.
    params : SprParams, default ``SprParams()``.

    Returns
    -------
    SprResult
    """
    return _register(X, Y, params)


def _register(X: np.ndarray, Y: np.ndarray, params: SprParams | None = None) -> SprResult:
    params = SprParams() if params is None else params
    params.validate()
    X = as_points(X, "X")
    Y = as_points(Y, "Y", dim=X.shape[1])
    if X.shape[0] < params.k + 1:
        raise ValueError(f"X must have at least k + 1 = {params.k + 1} points (SprParams.k = {params.k}), "
                         f"got N = {X.shape[0]}")
    if params.normalize:
        x_mean, x_scale = _normalization(X, "X")
        y_mean, y_scale = _normalization(Y, "Y") if len(Y) > 1 else (Y[0].copy(), x_scale)
        if params.frame == "source":
            y_mean, y_scale = x_mean, x_scale
    else:
        _normalization(X, "X")  # still refuse a degenerate source
        x_mean, x_scale = np.zeros(X.shape[1]), 1.0
        y_mean, y_scale = np.zeros(X.shape[1]), 1.0
    Xn = (X - x_mean) / x_scale
    fit = _fit(Xn, Y, params, y_mean, y_scale)
    W, t, Xw, E, sigma2, Q, it, converged, w = (fit.W, fit.t, fit.Xw, fit.E, fit.sigma2, fit.Q, fit.iterations,
                                                fit.converged, fit.w)
    y_mean, y_scale, y_rot = fit.y_mean, fit.y_scale, fit.y_rot
    # T(z) = z̃ + G(z̃) W + t in the normalised target frame; t is folded into the output offset, i.e. the result's
    # normalised target frame is the EM's shifted by t (P and σ² do not change under a common shift).
    X_warped = (Xw * y_scale) @ y_rot.T + y_mean
    y_mean = y_mean + y_scale * (t @ y_rot.T)
    return SprResult(
        X_warped=X_warped, P=E.matrix(),
        sigma2=float(sigma2 * y_scale**2), Q=float(Q), iterations=it, converged=converged, w=float(w),
        beta=float(params.beta), W=W, X_norm=Xn, x_mean=x_mean, x_scale=float(x_scale), y_mean=y_mean,
        y_scale=float(y_scale), y_rot=y_rot,
    )


