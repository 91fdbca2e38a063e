"""Structure Preserved Registration (SPR), dissertation Sec. 4.4, with the corrections this project measured.

SPR moves a source point set ``X`` (N, D) onto a target ``Y`` (M, D), D = 2 or 3, by EM on a Gaussian mixture whose
centroids are the warped source points, regularised by a smooth global motion (Gaussian kernel, weight λ) and by the
local structure of ``X`` (MLLE weights, weight τ).

Notation (normalised coordinates throughout the EM)::

    X  (N, D)  source points             Y   (M, D)  target points
    G  (N, N)  G_ij = g(x_i - x_j) = exp(-|x_i - x_j|^2 / (2 β^2))       (Theorem 3, Eq. 4.22)
    W  (N, D)  kernel weights            T(z) = z + Σ_n w_n g(z - x_n)     (displacement form, see below)
    P  (N, M)  P_nm = p(n | y_m)         Eq. (4.8), with the uniform outlier weight μ (``w``)
    Φ  (N, N)  Σ_l S^(l)ᵀ S^(l)          Eq. (4.33), from the MLLE weights of Eqs. (4.12)-(4.17)

Corrections to the printed equations (each checked by a test or the benchmark):

1. **Displacement form.** (4.34)/(4.36) as printed take T(X) = G W, so the smoothness term E_Global = Tr(WᵀGW)
   penalises T itself and pulls the shape toward the origin.  We use CPD's convention T(X) = X + G W, i.e. the
   regularised field is the displacement v(z) = T(z) - z.  Derivation of the M-step from (4.29) with X̄ = X + GW
   and the local term on the displacement (correction 2)::

       Q̃(W) = -1/(2σ²) Σ_nm P_nm |y_m - x_n - (GW)_n|² - λ/2 Tr(WᵀGW) - τ/2 Tr((GW)ᵀ Φ (GW)) + const
       ∂Q̃/∂W = 1/σ² G [P Y - d(P1) X - d(P1) G W] - λ G W - τ G Φ G W = 0
       (multiply by σ², cancel the invertible G on the left)
       [d(P1) G + λσ² I + τσ² Φ G] W = P Y - d(P1) X                                   (4.34, corrected)

   The matrix of (4.34) is kept; only its right-hand side changes (P Y → P Y - d(P1) X).  σ² then follows (4.35)
   with T(X) = X + GW in place of GW:  σ² = Σ_nm P_nm |y_m - T(x_n)|² / (N_P D).
2. **Local term on the displacement.** E_Local = Σ_nl |Σ_i S_ni^(l) v(x_i)|² with v = GW.  On T(X) itself (as in
   4.18/4.32) and with the curve choice of L, it rewards shrinking and collapses the shape at large τ.  Every S^(l)
   sums to one, so translations cost nothing; the exact (null-space) weights also reconstruct x_n, so affine
   displacements cost nothing along them, while the suboptimal ones (L > K - rank, :func:`mlle_weights`) resist
   local stretching.
3. **Woodbury.** With G ≈ U Λ Uᵀ (top eigenpairs) and A = d(P1) + τσ²Φ, c = λσ²::

       (A U Λ Uᵀ + c I)⁻¹ = 1/c [I - A U (c Λ⁻¹ + Uᵀ A U)⁻¹ Uᵀ]
                         = 1/c [I - (1/c) A U (Λ⁻¹ + (1/c) Uᵀ A U)⁻¹ Uᵀ]

   (4.37) as printed lacks the factor 1/c = 1/(λσ²) in front of the inner inverse.
4. **Unpenalised translation** (beyond the dissertation; ``SprParams.translation``).  T(X) = X + G W + 1 tᵀ with
   t (D,) free: Φ 1 = 0 (every row of every S^(l) sums to zero with its -1), so E_Local does not see t, and neither
   does Tr(WᵀGW).  The normal equations of Q̃(W, t) (the data term of item 1 with X + GW + 1tᵀ, the prior
   -γ/2 Σ h_n |(GW)_n|² on the non-rigid part only) are the joint (N + 1) system::

       ∂/∂W:  A W + P1 tᵀ = R,            A = d(P1 + γσ² h) G + λσ² I + τσ² Φ G,   R = P Y - d(P1) X
       ∂/∂t:  (G P1)ᵀ W + N_P tᵀ = 1ᵀ R

   With Z = A⁻¹ R, z = A⁻¹ P1 (one factorisation, D + 1 right-hand sides) the Schur complement gives
   tᵀ = (1ᵀR - (G P1)ᵀ Z) / (N_P - (G P1)ᵀ z) and W = Z - z tᵀ.  Both differences cancel badly as λσ² → 0; summing
   the rows of A Z = R and A z = P1 (1ᵀΦ = 0) gives 1ᵀR - P1ᵀ G Z = σ² (λ 1ᵀZ + γ hᵀ G Z), and likewise for z, so

       t = (λ 1ᵀZ + γ (G h)ᵀ Z) / (λ 1ᵀz + γ (G h)ᵀ z),

   the form :func:`mstep_translation` uses (equivalently, the optimum has λ 1ᵀW + γ hᵀ G W = 0: without the
   prior the kernel weights carry no net translation).  With the prior on the whole displacement of the unseen
   nodes (source frame, below) P1 becomes P1 + γσ² h in both equations and t = 1ᵀZ / 1ᵀz.  The denominator is
   σ⁻² times the Schur complement of the joint Hessian, which is positive definite (G is), so it is > 0.  The
   low-rank path solves A with the same right-hand sides by Woodbury.  The EM starts with the centroids aligned
   (t₀ = mean Ŷ - mean X̂, σ² from the aligned sets), so that it is translation-equivariant: Y + 1cᵀ gives T + c
   exactly (tested).  The result folds t into its output offset (``SprResult.y_mean``).

Acceleration (Sec. 4.4, chosen automatically by size; each path is tested against the dense one):

* ``solver="lowrank"`` (N > 600): randomised top eigenpairs of G (G formed once up to N = 4000, applied block-wise
  beyond), kept down to a relative eigenvalue of 1e-9; the M-step then costs O(N k²) with the corrected Woodbury
  identity.  After convergence W is projected onto span(U) so that ``transform`` (which evaluates the exact kernel)
  reproduces ``X_warped`` at the source points (the Nyström extension of the low-rank field).
* ``estep="truncated"`` (N M ≥ 4e6, once the cut radius is below eight target spacings): each kernel sum keeps
  the nearest centroids within |y - x̄|² ≤ 2σ² · 20 (dropped weights < 2e-9), found on a KD-tree of X̄ (24 per
  target point, doubled up to N/8 as needed); otherwise the dense E-step runs.  P is then sparse.
* Dense E-steps with N M ≥ 250 000 run in float32 (see :func:`_estep_dense` for the error).
* Exponents are clamped at -700 (float32: -87) before ``np.exp`` (numpy's exp is 10-20× slower for subnormals).
* Small problems (the tracking regime, N = 50, M = 200) are bound by numpy's per-call overhead: Φ is assembled
  from closed-form per-point blocks (:func:`_phi_blocks`: a D×D instead of a K×K eigenproblem per point, no
  explicit S^(l)), the target's part of the E-step is formed once per EM, the M-step matrix is built transposed so
  that LAPACK factorises it in place, |x̄|² and Pᵀ1 are not recomputed, and the E-step's column sums are one
  gemv.  What is left per iteration (≈ 85-105 µs): the E-step ≈ 40 µs (half of it ``np.exp`` of the 10⁴
  entries), the M-step ≈ 25 µs (OpenBLAS's LU of a 50×50 matrix; a Cholesky form is barely faster), the rest ≈ 20
  small numpy calls; the setup before the first E-step is ≈ 470 µs, Φ ≈ 200 µs of it.  The iteration count is
  the larger lever: SPR's default test (relative change of Q̃, ``SprParams.converge``) ran 13 iterations where
  pycpd's |Δσ²| test stops after 7.5 at the same tol, with near-identical σ² trajectories, so the benchmark
  compares like with like (``converge="sigma2"``, pycpd's test, tested to stop at pycpd's iteration).  Measured
  (``python -m benchmarks.registration_speed --repeats 40 --only tracking``, one BLAS thread, twelve runs at load
  2-6 on 2 cores): tracking 1.17-1.77 ms median against pycpd's 3.57-5.00 ms, ratio 0.320-0.356 (target ≤ 0.5),
  7 EM iterations against pycpd's 7.5, error 13.5 mm against 14.2 mm; with the default relative-Q test at tol
  1e-3: 1.68-2.53 ms, 0.468-0.520×, 13 iterations, error 12.7 mm; 103-150 µs per iteration with 30 forced
  (103-109 in nine runs, 137-150 in three runs preempted by other jobs); grasp (N = M = 900) 112 ms against 1.85 s
  (0.06×), error 3.10 mm against 3.25 mm.  Before the closed-form Φ and in-place M-step: 2.98 ms (0.68×) and
  170 µs per iteration.

Beyond the dissertation: ``estimate_w=True`` estimates the outlier weight μ by EM (μ ← 1 - N_P/M, the M-step of the
mixing weight of (4.2)-(4.3), never below ``w``, with a proper uniform density 1/V of the target's bounding box in
place of (4.4)'s 1/M); ``robust_normalize=True`` re-estimates the target's normalisation from the correspondences
of a first registration (a weighted similarity fit, :func:`_robust_target_frame`) and registers again, so uniform
outliers no longer shift and shrink the target.

Occlusion: the frame and the visibility prior (beyond the dissertation).  Under occlusion two things make the
error, both on the unseen part of X: (i) the Sec. 4.5 normalisation shifts the occluded target's centroid and
blows it up to unit variance, an offset and scale error no local term undoes (``robust_normalize`` corrects it
only as well as the first pass's correspondences allow); ``frame="source"`` normalises both sets with the source's
statistics instead, for sets given in one frame.  (ii) The smooth field extrapolates the seen part's displacement
into the unseen part (with β = 2 over the whole shape) and its nodes end up farther from the truth than not moving
them at all (fish, 50 % occlusion: 0.56 against 0.45).  ``gamma`` adds a prior on the displacement of the nodes
without correspondences to the objective (4.29)::

    Q̃_γ(W) = Q̃(W) - γ/2 Σ_n h_n |(GW)_n|²,   h_n = (1 - min(1, p_n))³,  p_n = (P1)_n N / N_P
    ∂/∂W:  ... - γ G d(h) G W   =>   [d(P1 + γσ² h) G + λσ² I + τσ² Φ G] W = P Y - d(P1) X

i.e. the M-step of correction 1 with P1 + γσ²h in place of P1 on the left (the right-hand side is unchanged; the
low-rank solve likewise).  h is fixed from a first, prior-free EM (h updated inside the EM pulled back nodes that
had not yet reached their targets and cost up to 2x under strong deformation), and the second EM runs only when
more than 20 % of X is unsupported (h_n > 0.5), so clean and outlier targets keep the first result.  For rows of
unseen nodes (P1 ≈ 0) the balance γ v_n + λ w_n + τ (Φ G W)_n = 0 does not depend on σ².

With the translation (item 4) the EM is translation-equivariant (Y + 1t₀ᵀ gives the same W and t + t₀, also with
the initial σ² taken from the centred sets), so ``frame`` only decides the scale; that is what lets the default
``frame="source"`` absorb a rigid shift exactly.  A free t, however, follows the occluded target's centroid in the
coarse phase (fish, 50 % occlusion, 20 trials: 0.82× CPD against 0.38× without t).  So in the source frame the
prior holds the *whole* displacement of unseen nodes, -γ/2 Σ_n h_n |(GW)_n + t|² (sets in one frame: what is not
seen stays put), which puts P1 + γσ²h in the translation's equations too and gives t = 1ᵀZ / 1ᵀz; in the own
frame it stays on GW.  The visibility pass is kept only if its final σ² is at most 2× the first pass's: a larger
σ² means the prior fought the seen part (one character trial went from 0.22 to 0.62 without this gate; gates of
1.5 / 2 / 3 / none gave 0.63 / 0.66 / 0.64 / 0.72× CPD on the fish and 0.77 / 0.77 / 0.80 / 0.98× on the
character at 30 % occlusion, 0.58 / 0.48 / 0.45 / 0.35× and 0.41 / 0.36 / 0.36 / 0.38× at 50 %, 20 trials).

Self-registration and ``debias``.  T = id is a fixed point of the EM only if the M-step's right-hand side
R = P Y - d(P1) X vanishes at X̄ = X, i.e. if every posterior mean ŷ_n = (P Y)_n / (P1)_n equals x_n.  For Y = X
that holds at σ → 0 only: at finite σ, ŷ_n - x_n is the mixture's deconvolution bias b_n(σ) (the ML centroids of a
Gaussian mixture sit inside the data), inward at the ends of open curves and toward the concave side of bends.  A
circle only shrinks radially and re-expands as σ falls, but an open curve is compressed along itself in the coarse
phase, and a compression along a uniformly sampled curve is a flat direction of the mixture likelihood (and lies in
the MLLE null space) until σ reaches the sampling spacing, when the nodes lock onto neighbours one spacing off:
``register(L, L)`` of 40 points on a 1 m line slid nodes by up to 28 mm (pycpd does the same: τ = 0 is CPD), and
``similarity(L, L)`` was 0.986.  Slower σ² annealing (σ² ≥ 0.8 × its previous value) fixed 40 points but not 100.
``debias=True`` subtracts the same bias measured on the current centroids against themselves::

    x̂_n = Σ_n' P^self_nn' x̄_n' / Σ_n' P^self_nn'    (Eq. 4.8 with X̄ as the target, same σ², μ)
    R = P Y - d(P1) X - d(P1) (x̂ - X̄)

so that Y = X gives P = P^self, X̄ = X, R = 0 and W = 0 at every σ (T = id exactly), and the correction vanishes as
σ → 0 (x̂ → X̄).  It is not the default: with uniform outliers far above the fixed μ the uncorrected shrinkage had
been cancelling their outward pull, and debiasing raised the outlier errors to 1.2× CPD (benchmark, 30 trials).
"""

import math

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


def _normalization(A: np.ndarray, name: str) -> tuple[np.ndarray, float]:
    """Mean m and scale s with mean |a - m|² = s² (zero mean, unit total variance, Sec. 4.5)."""
    mean = A.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((A - mean) ** 2, axis=1)))
    if not scale > 1e-12 * (1.0 + float(np.abs(A).max())):
        raise ValueError(f"{name}: all points are identical (zero spread); registration is undefined")
    return mean, scale


def _em(Xn: np.ndarray, Yn: np.ndarray, params: SprParams, sigma2: float, hidden: np.ndarray | None = None,
        t0: np.ndarray | None = None):
    """EM on normalised data.  Returns (W, t, X̄ = T(X), last E-step, σ², Q, iterations, converged, μ).

    ``hidden`` (N,) in [0, 1]: the weights h_n of the visibility prior (``SprParams.gamma``), or None.
    ``t0`` (D,): the translation of the first E-step (with ``SprParams.translation``), or None (zero).
    """
    N, D = Xn.shape
    M = Yn.shape[0]
    beta, lam, tau = float(params.beta), float(params.lam), float(params.tau)
    w = float(params.w)
    use_lowrank = params.solver == "lowrank" or (params.solver == "auto" and N > 600)
    U = lamG = None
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
    yy = np.einsum("ij,ij->i", Yn, Yn)
    yy_sum = float(yy.sum())
    if params.estimate_w:
        ext = Yn.max(axis=0) - Yn.min(axis=0)
        u = 1.0 / float(np.prod(np.maximum(ext, 1e-3 * ext.max())))
        w_floor = max(w, _W_MIN)  # params.w is the floor: the EM alone drives μ to 0 on clean data
        w = min(w_floor, _W_MAX)
    else:
        u = 1.0 / M
    u_self = u if params.estimate_w else 1.0 / N  # the self-E-step's uniform density (debias)
    trunc_ok = params.estep == "truncated" or (params.estep == "auto" and N * M >= _TRUNC_MIN)
    single = N * M >= _SINGLE_MIN
    target = _DenseTarget(Yn, yy, single)
    rhs = np.empty((N, D + 1 if params.translation else D))  # [R, P1] (item 4) or R
    R = rhs[:, :D]
    # try the truncated E-step once the cut radius is below eight target spacings
    trunc_sigma2 = (8.0 * _median_spacing(Yn)) ** 2 / (2.0 * _TRUNC_CUT) if trunc_ok else 0.0
    anchor = hidden is not None and params.frame == "source"
    Gh = None  # G h for the translation's equation with the visibility prior (module docstring, item 4)
    if hidden is not None and params.translation and not anchor:
        Gh = G @ hidden if not use_lowrank else U @ (lamG * (U.T @ hidden))
    t = np.zeros(D) if t0 is None else np.array(t0, dtype=float)
    Xw = Xn + t
    xx = None  # |x̄_n|², carried from the σ² update to the next E-step
    GW = np.zeros_like(Xn)
    W = np.zeros_like(Xn)
    Q_prev = None
    Q = -np.inf
    resid = None
    by_q = params.converge == "q"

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
        # -γ/2 Σ h_n |(GW)_n|² adds γσ² d(h) G to the matrix, i.e. P1 -> P1 + γσ² h on its left (module docstring).
        np.multiply(E.P1[:, None], Xn, out=R)
        np.subtract(E.PY, R, out=R)
        P1m = E.P1 if hidden is None else E.P1 + (params.gamma * sigma2) * hidden
        if params.debias:
            # the self-posterior means x̂ of X̄ against itself; R -= d(P1) (x̂ - X̄)  (module docstring)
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
            W, t = mstep_translation(W, lam, params.gamma if Gh is not None else 0.0, Gh)
        GW = G @ W if not use_lowrank else U @ (lamG[:, None] * (U.T @ W))
        np.add(Xn, GW, out=Xw)
        Xw += t
        # σ² (4.35) with T(X) = X + GW.
        xx = np.einsum("ij,ij->i", Xw, Xw)  # also the next dense E-step's |x̄|²
        resid = E.pt1_dot(yy, yy_sum) - 2.0 * float(np.vdot(Xw, E.PY)) + float(E.P1 @ xx)
        sigma2_new = max(resid / (E.Np * D), _SIGMA2_MIN)
        if params.estimate_w:
            w = min(max(1.0 - E.Np / M, w_floor), _W_MAX)  # M-step of the mixing weight of (4.2)-(4.3)
        step = abs(sigma2_new - sigma2)
        sigma2 = sigma2_new
        if by_q:
            Q = objective()
            done = Q_prev is not None and abs(Q - Q_prev) <= params.tol * max(abs(Q_prev), 1.0)
            Q_prev = Q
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
    pass stands (a second pass under pure deformation only cost accuracy).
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
    y_rot = np.eye(X.shape[1])
    passes = 2 if (params.robust_normalize and params.normalize and params.frame == "own") else 1
    for p in range(passes):
        Yn = (Y - y_mean) @ y_rot / y_scale
        # With the translation the EM starts from the centroids aligned, t0 = mean(Ŷ) - mean(X̂): then Y + c gives
        # exactly T + c (translation-equivariance, module docstring item 4), in either frame.  The second pass's
        # frame is aligned by the correspondences already (an occluded target's centroid is off on purpose): t0 = 0.
        t0 = Yn.mean(axis=0) - Xn.mean(axis=0) if (params.translation and p == 0) else np.zeros(X.shape[1])
        if params.sigma2_init is not None:
            sigma2 = params.sigma2_init / y_scale**2
        elif p == 0:
            sigma2 = initial_sigma2(Xn + t0, Yn)
        else:
            # the frames are aligned now: a data-sized σ² would re-run the coarse phase that squeezes the unmatched
            # part of X onto the target; start from the first pass's σ², at least _PASS2_SIGMA2
            sigma2 = max(sigma2_y / y_scale**2, _PASS2_SIGMA2)
        sigma2_start = sigma2
        W, t, Xw, E, sigma2, Q, it, converged, w = _em(Xn, Yn, params, sigma2, t0=t0)
        sigma2_y = sigma2 * y_scale**2
        if p + 1 < passes:
            frame = _robust_target_frame(Xn, Yn, E, y_mean, y_scale, y_rot)
            if frame is None:
                break
            y_mean, y_scale, y_rot = frame
    if params.gamma > 0:
        hidden = _hidden_weights(E, Xn.shape[0])
        if np.mean(hidden > 0.5) > _HIDDEN_FRAC:
            second = _em(Xn, Yn, params, sigma2_start, hidden, t0)
            if second[4] <= _VIS_SIGMA2_GATE * sigma2:  # else the prior fought the seen part: keep the first pass
                W, t, Xw, E, sigma2, Q, it, converged, w = second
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


