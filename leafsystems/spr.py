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

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.blas import daxpy as _daxpy
from scipy.linalg.lapack import dgesv as _dgesv
import scipy.sparse as sp
from scipy.spatial import cKDTree
from threadpoolctl import ThreadpoolController

__all__ = [
    "SprParams",
    "SprResult",
    "register",
    "as_points",
    "similarity",
    "similarity_from_result",
    "mlle_weights",
    "local_structure_matrix",
    "gaussian_kernel",
    "kernel_eigs",
    "initial_sigma2",
    "mstep_dense",
    "mstep_lowrank",
    "mstep_translation",
]

_EXP_CLAMP = -700.0  # exp(-700) ~ 1e-304 is still a normal double
_EXP_CLAMP_SINGLE = -87.0  # exp(-87) ~ 1.6e-38 is still a normal float32
_SINGLE_MIN = 250_000  # dense E-steps with N M at least this run in float32
_TRUNC_CUT = 20.0  # truncated E-step drops kernel values below exp(-20) ~ 2e-9
_TRUNC_K = 24  # ... and keeps at first this many nearest centroids per target point
_TRUNC_MIN = 4_000_000  # the truncated E-step is tried for N M at least this (measured: slower than the dense
#                         float32 E-step at N = M = 1000, 2.6x faster at N = M = 5000)
_SIGMA2_MIN = 1e-10  # floor on σ² in normalised units (exact matches drive σ² to 0)
_RANK_RTOL = 1e-6  # numerical rank of D_n (singular values from the Gram matrix: ~1e-8 relative noise)
_DENSE_G_MAX = 4000  # kernel_eigs forms G explicitly up to this N
_DENSE_PHI_MAX = 400  # Φ as a dense matrix up to this N
_SMALL_SV = 0.5  # a singular value of D_n below 0.5 × the largest counts as "small" (L of Eq. 4.16)
_EIG_RTOL = 1e-9  # low-rank G keeps eigenvalues >= _EIG_RTOL * λ_max
# SPR's matrices are small (N ≤ a few thousand, D ≤ 3): multi-threaded OpenBLAS only spins on them, and on a loaded
# 2-core machine it made registrations 5-20× slower (kernel_eigs at N = 300: 4.9 s against 0.04 s).  Every public
# entry point runs with one BLAS thread (reading the thread counts costs ~1 µs; threadpoolctl's ``limit`` context
# cost 7-9 µs per call, 0.4 % of a tracking registration).
_BLAS_LIBS = ThreadpoolController().select(user_api="blas").lib_controllers


def _one_blas_thread(fn):
    """Runs ``fn`` with one BLAS thread (switching only if some BLAS runs more); internal hot paths call
    ``fn.__wrapped__``."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        old = [lib.num_threads for lib in _BLAS_LIBS]
        if all(n == 1 for n in old):
            return fn(*args, **kwargs)
        for lib in _BLAS_LIBS:
            lib.set_num_threads(1)
        try:
            return fn(*args, **kwargs)
        finally:
            for lib, n in zip(_BLAS_LIBS, old):
                lib.set_num_threads(n)

    return wrapper

_FRAME_GATE = 0.2  # robust_normalize: a second pass only if the target frame moves by more (log-scale, offset)
_PASS2_SIGMA2 = 0.03  # ... starting from at least this σ² (normalised units; σ ≈ 0.17)
_HIDDEN_FRAC = 0.2  # visibility pass: only if more than this fraction of X has (almost) no correspondences
_VIS_SIGMA2_GATE = 2.0  # ... and its result only if its final σ² is at most this multiple of the first pass's
_W_MIN, _W_MAX = 1e-4, 0.99  # range of the EM-estimated outlier weight (μ = 0 would be absorbing)


@dataclass
class SprParams:
    """Parameters of :func:`register`.

    Attributes
    ----------
    beta : float
        Width β of the Gaussian kernel g (normalised units), Theorem 3.  Larger is more rigid.
    lam : float
        Weight λ of the global smoothness term E_Global, Eq. (4.21).
    tau : float
        Weight τ of the local-structure term E_Local, Eq. (4.21).  Both terms enter the M-step as λσ², τσ², so they
        fade as σ² shrinks; τ = 10 (the dissertation's) barely acts, τ ≈ 1e2-1e3 is where it pays.
    k : int
        Number K of nearest neighbours for the MLLE weights, Eq. (4.12).
    rho : float
        A singular value of the MLLE difference matrix D_n below ``rho`` × its largest counts as small; L of (4.16)
        is their number (see :func:`mlle_weights`).
    w : float
        Weight μ of the uniform outlier component, Eq. (4.3), in [0, 1).  With ``estimate_w`` the initial value.
    max_iter : int
        Maximum EM iterations.
    tol : float
        Convergence threshold of the test chosen by ``converge``.
    converge : str
        ``"q"`` (default): converged when the relative change of the objective Q̃ (4.29) between iterations is at
        most ``tol``.  ``"sigma2"``: when the absolute change of σ² (normalised units) is at most ``tol``, the test
        of pycpd's ``DeformableRegistration`` (``|σ²_k - σ²_(k-1)| <= tolerance``), for comparing like with like.
        The two differ a lot: near convergence Q̃ ≈ -N_P D/2 (1 + log σ²) - reg/2, so a relative change ``tol``
        of Q̃ is a relative change of σ² of about 2 tol |Q̃| / (N_P D) (≈ 1 % at tol = 1e-3 in the tracking
        regime, |Q̃| ≈ 2e3), while the σ² test at tol = 1e-3 stops as soon as σ² falls by less than 1e-3, i.e.
        once σ² itself is of that order (tracking: 7-8 iterations against 11-13).
    normalize : bool
        Normalise to zero mean and unit total variance (Sec. 4.5) and map back afterwards; ``frame`` says whose.
    frame : str
        ``"source"`` (default): both sets with the source's mean and scale, for sets given in one frame up to a
        moderate motion and scaling (tracking, grasp transfer, the CHUI protocol of the benchmark); with
        ``translation`` a rigid shift is still absorbed exactly, but a large global scaling is not (a 10x scaled
        copy is not recovered; 0.7-1.5x rotated copies are, with large β).  ``"own"``: each set with its own mean
        and scale (Sec. 4.5): a scaling is absorbed exactly, but an occluded or outlier-ridden target is shifted
        and rescaled.
    sigma2_init : float or None
        Initial σ² in the target's units (e.g. the previous frame's ``SprResult.sigma2``); None: from the data.
    estimate_w : bool
        Estimate μ by EM each iteration, never below ``w`` (beyond the dissertation).
    robust_normalize : bool
        Only with ``frame="own"``: re-estimate the target's normalisation from the correspondences of a first pass and,
        if it moved, register again in the new frame (beyond the dissertation; see :func:`_robust_target_frame`).
    gamma : float
        Weight γ of the visibility prior (beyond the dissertation, module docstring): if more than 20 % of X has no
        correspondences after the EM, it runs again with -γ/2 Σ_n h_n |v(x_n)|² added to (4.29), h_n the lack of
        support of x_n, so the unseen part keeps its shape instead of following the field's extrapolation.  0: off.
    solver : str
        ``"auto"``, ``"dense"`` or ``"lowrank"`` M-step.
    estep : str
        ``"auto"``, ``"dense"`` or ``"truncated"`` E-step.
    debias : bool
        Subtract the mixture's own deconvolution bias from each M-step (module docstring): T = id exactly when
        Y = X, also for open curves; one extra (N, N) E-step per iteration (dense).  Off by default (outliers).
    translation : bool
        Add an unpenalised translation t to the field, T(x) = x + G(x) W + t (module docstring, item 4), so that
        a rigid shift costs nothing in either frame (beyond the dissertation; False: the EM of (4.34) alone).

    Defaults: β = 2, λ = 3, K = 5, μ = 0.1 are the dissertation's (Sec. 4.5).  τ = 100 (with ρ = 0.5, which makes
    L = K - 1 on curves) replaces its τ = 10, which only ties CPD.  In ``scenarios/registration_benchmark`` occlusion
    errors fall with τ (fish, 30 % occlusion, paired trials: 0.89× CPD at τ = 100, 0.79× at 150, 0.73× at K = 8 and
    τ = 100), but the strongest deformations rise above CPD's + 10 % from τ ≈ 150 on (character, level 4: 1.09× at
    τ = 100, 1.12× at 150, 1.25× at K = 8 and τ = 100); stiffer or softer β, λ trade the same way.  Under occlusion
    the error is made by the unseen part of X (module docstring): ``frame="source"`` removes the target's shift
    and rescaling, the visibility prior ``gamma = 10`` (γ = 30 and 100 raised the error of the seen part) holds
    the unseen part in place, and ``translation`` keeps a rigid shift exact (other skills rely on that; without
    it the source frame was not the default).  ``frame="own"`` with ``robust_normalize`` is the alternative for
    sets in unrelated frames or scales.  Measured (``scenarios/registration_benchmark --jobs 1`` with ``methods:
    [spr, spr_own, spr_robust, cpd]``, 100 trials per level, ratio to CPD, fish / character): defaults: 30 %
    occlusion 0.672 / 0.644 (target ≤ 0.75), 50 % 0.462 / 0.545 (≤ 0.6), outliers at most 0.978 / 0.852 (≤ 1),
    deformation at most 0.987 / 1.067 (≤ 1.10): every target met; ``frame="own"``: 0.765 / 0.729, 0.770 / 0.716,
    0.994 / 1.014, 1.088 / 1.057; ``estimate_w`` at 2×N outliers 0.329 / 0.202 (stretch ≤ 0.7).  Before the
    translation: own frame 0.76 / 0.74, 0.81 / 0.77, 1.00 / 1.02, 1.11 / 1.10; source frame 0.70 / 0.79,
    0.47 / 0.56, 0.98 / 0.84, 0.98 / 1.04.
    Slower σ² annealing and estimating a similarity jointly with W (rigid CPD inside the EM, or as a first pass)
    were tried and lost (the latter up to 1.5-2x, rotating the character); so did a free translation with the
    visibility prior on GW only (fish, 50 % occlusion: 0.82× against 0.49× with it on GW + t, 20 trials).
    """

    beta: float = 2.0
    lam: float = 3.0
    tau: float = 100.0
    k: int = 5
    rho: float = _SMALL_SV
    w: float = 0.1
    max_iter: int = 150
    tol: float = 1e-6
    normalize: bool = True
    frame: str = "source"
    converge: str = "q"
    sigma2_init: float | None = None
    estimate_w: bool = False
    robust_normalize: bool = True
    gamma: float = 10.0
    solver: str = "auto"
    estep: str = "auto"
    debias: bool = False
    translation: bool = True

    def validate(self) -> None:
        """Raises ``ValueError`` naming the first invalid field."""
        for name in ("beta", "lam", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SprParams.{name} must be a finite number > 0, got {v!r}")
        for name in ("tau", "gamma"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SprParams.{name} must be a finite number >= 0, got {v!r}")
        if self.frame not in ("source", "own"):
            raise ValueError(f"SprParams.frame must be 'source' or 'own', got {self.frame!r}")
        if not (isinstance(self.w, (int, float)) and 0.0 <= self.w < 1.0):
            raise ValueError(f"SprParams.w (outlier weight μ) must be in [0, 1), got {self.w!r}")
        if not (isinstance(self.k, (int, np.integer)) and self.k >= 1):
            raise ValueError(f"SprParams.k must be an integer >= 1, got {self.k!r}")
        if not (isinstance(self.rho, (int, float)) and 0.0 < self.rho <= 1.0):
            raise ValueError(f"SprParams.rho must be in (0, 1], got {self.rho!r}")
        if not (isinstance(self.max_iter, (int, np.integer)) and self.max_iter >= 1):
            raise ValueError(f"SprParams.max_iter must be an integer >= 1, got {self.max_iter!r}")
        if self.sigma2_init is not None and not (math.isfinite(self.sigma2_init) and self.sigma2_init > 0):
            raise ValueError(f"SprParams.sigma2_init must be None or a finite number > 0, got {self.sigma2_init!r}")
        for name in ("normalize", "estimate_w", "robust_normalize", "debias", "translation"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"SprParams.{name} must be a bool, got {getattr(self, name)!r}")
        if self.converge not in ("q", "sigma2"):
            raise ValueError(f"SprParams.converge must be 'q' or 'sigma2', got {self.converge!r}")
        if self.solver not in ("auto", "dense", "lowrank"):
            raise ValueError(f"SprParams.solver must be 'auto', 'dense' or 'lowrank', got {self.solver!r}")
        if self.estep not in ("auto", "dense", "truncated"):
            raise ValueError(f"SprParams.estep must be 'auto', 'dense' or 'truncated', got {self.estep!r}")


@dataclass
class SprResult:
    """The outcome of :func:`register`: the transformation T and the final EM state.

    Attributes
    ----------
    X_warped : (N, D) ndarray
        T(X), Eq. (4.36) in the displacement form, in Y's frame.
    P : (N, M) ndarray or scipy.sparse.csr_array
        Posteriors p(n | y_m), Eq. (4.8) (sparse when the truncated E-step ran last).
    sigma2 : float
        Final σ² in Y's units (pass it as ``sigma2_init`` to warm-start a tracker).
    Q : float
        Objective Q̃ of (4.29) (displacement form, normalised coordinates) at the final (W, σ²).
    iterations : int
        EM iterations run.
    converged : bool
        True if the convergence test of ``SprParams.converge`` passed (or σ² reached its floor) within ``max_iter``.
    w : float
        Outlier weight μ at the end (differs from ``params.w`` only with ``estimate_w``).
    """

    X_warped: np.ndarray
    P: np.ndarray
    sigma2: float
    Q: float
    iterations: int
    converged: bool
    w: float
    beta: float
    W: np.ndarray = field(repr=False)  # (N, D) kernel weights, normalised units
    X_norm: np.ndarray = field(repr=False)  # (N, D) normalised source
    x_mean: np.ndarray = field(repr=False)
    x_scale: float = field(repr=False)
    y_mean: np.ndarray = field(repr=False)  # (D,) output offset: the target frame's mean plus the M-step's t
    y_scale: float = field(repr=False)
    y_rot: np.ndarray = field(repr=False)  # (D, D): normalised target ŷ = (y - y_mean) @ y_rot / y_scale

    def to_target_frame(self, Zn: np.ndarray) -> np.ndarray:
        """Maps points from the normalised target frame to Y's frame: y = y_scale ŷ y_rotᵀ + y_mean."""
        return (Zn * self.y_scale) @ self.y_rot.T + self.y_mean

    def to_normalized_target(self, Z: np.ndarray) -> np.ndarray:
        """Maps points of Y's frame to the normalised target frame (the inverse of :meth:`to_target_frame`)."""
        return (Z - self.y_mean) @ self.y_rot / self.y_scale

    def _kernel_at(self, Z: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
        Z = as_points(Z, name, dim=self.X_norm.shape[1], min_points=0)
        Zn = (Z - self.x_mean) / self.x_scale
        return Zn, gaussian_kernel(Zn, self.X_norm, self.beta)

    @_one_blas_thread
    def transform(self, Z: np.ndarray) -> np.ndarray:
        """T at arbitrary points, Eq. (4.22) in the displacement form.

        Parameters
        ----------
        Z : (K, D) array, in X's frame.

        Returns
        -------
        (K, D) ndarray, in Y's frame.
        """
        Zn, Gz = self._kernel_at(Z, "Z")
        return self.to_target_frame(Zn + Gz @ self.W)

    @_one_blas_thread
    def jacobian(self, Z: np.ndarray) -> np.ndarray:
        """∂T/∂z at arbitrary points (for pose transfer, Eqs. 5.4, 6.5, 7.2).

        With T(z) = s_y R_y (z̃ + Σ_n w_n g(z̃ - x_n)) + m_y, z̃ = (z - m_x)/s_x (R_y = I unless
        ``robust_normalize``):  ∂T/∂z = (s_y/s_x) R_y [I - 1/β² Σ_n g(z̃ - x_n) w_n (z̃ - x_n)ᵀ].

        Parameters
        ----------
        Z : (K, D) array, in X's frame.

        Returns
        -------
        (K, D, D) ndarray; ``J[k, a, b] = ∂T_a/∂z_b`` at ``Z[k]``.
        """
        Zn, Gz = self._kernel_at(Z, "Z")
        D = Zn.shape[1]
        GW = Gz @ self.W  # (K, D)
        outer = GW[:, :, None] * Zn[:, None, :] - np.einsum("kn,na,nb->kab", Gz, self.W, self.X_norm)
        J = np.eye(D)[None] - outer / self.beta**2
        return (self.y_rot @ J) * (self.y_scale / self.x_scale)


# ----------------------------------------------------------------------------------------------------------------
# Validation and small helpers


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


def _normalization(A: np.ndarray, name: str) -> tuple[np.ndarray, float]:
    """Mean m and scale s with mean |a - m|² = s² (zero mean, unit total variance, Sec. 4.5)."""
    mean = A.mean(axis=0)
    scale = math.sqrt(np.mean(np.sum((A - mean) ** 2, axis=1)))
    if not scale > 1e-12 * (1.0 + float(np.abs(A).max())):
        raise ValueError(f"{name}: all points are identical (zero spread); registration is undefined")
    return mean, scale


def gaussian_kernel(A: np.ndarray, B: np.ndarray, beta: float) -> np.ndarray:
    """g(a_i - b_j) = exp(-|a_i - b_j|² / (2β²)), Theorem 3.  A (n, D), B (m, D) -> (n, m)."""
    d2 = _sqdist(A, B)
    d2 *= -0.5 / beta**2
    np.maximum(d2, _EXP_CLAMP, out=d2)
    return np.exp(d2, out=d2)


def _sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    d2 = A @ (-2.0 * B.T)
    d2 += np.einsum("ij,ij->i", A, A)[:, None]
    d2 += np.einsum("ij,ij->i", B, B)[None, :]
    np.maximum(d2, 0.0, out=d2)
    return d2


def initial_sigma2(X: np.ndarray, Y: np.ndarray) -> float:
    """σ² = Σ_nm |x_n - y_m|² / (D N M) in O((N + M) D) (CPD's initialisation)."""
    N, D = X.shape
    M = Y.shape[0]
    s = M * np.sum(X * X) + N * np.sum(Y * Y) - 2.0 * X.sum(0) @ Y.sum(0)
    return float(s) / (D * N * M)


# ----------------------------------------------------------------------------------------------------------------
# Local structure: MLLE weights (4.12)-(4.17) and Φ (4.33)


def _knn(X: np.ndarray, k: int) -> np.ndarray:
    """Indices (N, k) of the k nearest other points, nearest first (duplicates of x_n count as neighbours).

    Brute force up to N = 200 (faster there), a KD-tree beyond, where self may not come first among duplicates.
    """
    N = len(X)
    if N <= 64:  # one sort of each row is cheaper than partitioning first (ties in any order)
        d2 = _sqdist(X, X)
        d2.flat[:: N + 1] = np.inf
        return np.argsort(d2, axis=1)[:, :k]
    if N <= 200:
        d2 = _sqdist(X, X)
        d2.flat[:: N + 1] = np.inf
        idx = np.argpartition(d2, k - 1, axis=1)[:, :k]  # self (at +inf) is never among the first k ≤ N - 1
        order = np.argsort(np.take_along_axis(d2, idx, axis=1), axis=1, kind="stable")
        return np.take_along_axis(idx, order, axis=1)
    _, idx = cKDTree(X).query(X, k=k + 1)
    idx = np.asarray(idx).reshape(N, k + 1)
    is_self = idx == np.arange(N)[:, None]
    order = np.argsort(is_self, axis=1, kind="stable")  # non-self first, in distance order
    return np.take_along_axis(idx, order, axis=1)[:, :k]


def _mlle_args(X, k, rho: float) -> np.ndarray:
    """Validates the arguments of :func:`mlle_weights`; returns X as a float (N, D) array."""
    X = as_points(X, "X")
    N = X.shape[0]
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if N < k + 1:
        raise ValueError(f"X must have at least k + 1 = {k + 1} points for k = {k} neighbours, got N = {N}")
    if not 0.0 < rho <= 1.0:
        raise ValueError(f"rho must be in (0, 1], got {rho!r}")
    return X


def _singular_masks(sv: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Masks (N, r) of the singular values sv (N, r) of each D_n that count for its exact rank (> 1e-6 × the
    largest) and that are large (≥ ``rho`` × the largest: the local dimension d_n); all False if D_n = 0."""
    smax = sv[:, -1:]
    nonzero = smax > 0
    smax = np.maximum(smax, 1e-300)
    return (sv > _RANK_RTOL * smax) & nonzero, (sv >= max(rho, _RANK_RTOL) * smax) & nonzero


@_one_blas_thread
def mlle_weights(X: np.ndarray, k: int, rho: float = _SMALL_SV) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The L suboptimal MLLE weight vectors of every point, Eqs. (4.12)-(4.17).

    For each x_n with neighbour indices I_n (K nearest) and D_n = [x_i - x_n]_{i∈I_n} (D, K):

    * S* (4.15): with y_0 the projection of 1_K on null(D_n), S* = y_0 / (1ᵀ y_0) if y_0 ≠ 0, else
      (D_nᵀD_n)⁺ 1 / (1ᵀ (D_nᵀD_n)⁺ 1) (the branch for singular D_nᵀD_n; duplicates and collinear points).
    * L = the number of *small* singular values of D_n (its K singular values, zeros included): those below
      ``rho`` × the largest, i.e. L = K - d_n with d_n the local intrinsic dimension (at least 1).  Points of a
      curve get L = K - 1 (the "curve choice"), of a surface L = K - 2, whatever D is.  V (K, L): the right
      singular vectors of the L smallest singular values.  With ``rho`` ≤ 1e-6, L = K - rank(D_n) and every S^(l)
      reconstructs x_n exactly; with the default ρ = 0.5 the extra, suboptimal vectors make E_Local resist local
      stretching along a curve, which is what pays under occlusion (``scenarios/registration_benchmark``).
    * α = |Vᵀ 1_K| / √L, h = (α 1_L - Vᵀ 1_K) / |α 1_L - Vᵀ 1_K| (0 if that vector is 0), H = I - 2 h hᵀ (4.17).
    * S^(l) = (1 - α) S* + V H[:, l], l = 1..L (4.16).  Each S^(l) sums to one (H maps Vᵀ1 to α 1_L).

    Parameters
    ----------
    X : (N, D) array.
    k : int, number of neighbours K (N ≥ K + 1).
    rho : float in (0, 1], threshold of a small singular value relative to the largest.

    Returns
    -------
    idx : (N, K) int ndarray, neighbour indices I_n.
    S : (N, Lmax, K) ndarray, S[n, l] = S_n^(l) (rows l ≥ L_n are zero).
    L : (N,) int ndarray, L_n.
    """
    X = _mlle_args(X, k, rho)
    idx = _knn(X, k)
    Dn = X[idx] - X[:, None, :]  # (N, K, D) = D_nᵀ
    # Right singular vectors and singular values of D_n from the K×K Gram D_nᵀ D_n (ascending: smallest first).
    ev, V = np.linalg.eigh(Dn @ np.transpose(Dn, (0, 2, 1)))
    sv = np.sqrt(np.maximum(ev, 0.0))  # (N, K) ascending
    is_rank, is_large = _singular_masks(sv, rho)
    rank = is_rank.sum(axis=1)  # exact rank: null(D_n) for S*
    L = np.maximum(k - is_large.sum(axis=1), 1)  # K - d_n, d_n the local dimension
    Lmax = int(L.max())
    cols = np.arange(k)
    # S* (4.15): y_0 = V_0 V_0ᵀ 1 (V_0: the K - rank null-space columns), else the pseudo-inverse branch.
    null = (cols[None, :] < (k - rank)[:, None]).astype(float)  # (N, K)
    Vt1_full = V.sum(axis=1)  # (N, K): column sums = Vᵀ 1
    y0 = np.einsum("nij,nj->ni", V, null * Vt1_full)
    y0sum = y0.sum(axis=1)
    ok = y0sum > 1e-10 * k
    Sstar = y0 / np.where(ok, y0sum, 1.0)[:, None]
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        Gb = Dn[bad] @ np.transpose(Dn[bad], (0, 2, 1))
        z = np.linalg.pinv(Gb, hermitian=True).sum(axis=2)  # (D_nᵀ D_n)⁺ 1
        Sstar[bad] = z / z.sum(axis=1, keepdims=True)
    # (4.16)-(4.17) for all points at once, padded to Lmax columns with a mask.
    m = (cols[None, :Lmax] < L[:, None]).astype(float)  # (N, Lmax)
    Vs = V[:, :, :Lmax] * m[:, None, :]  # (N, K, Lmax): the L smallest singular directions, rest zero
    Vt1 = Vt1_full[:, :Lmax] * m  # Vᵀ 1_K
    alpha = np.linalg.norm(Vt1, axis=1) / np.sqrt(L)
    hv = alpha[:, None] * m - Vt1  # α 1_L - Vᵀ 1_K
    hn = np.linalg.norm(hv, axis=1)
    h = hv / np.where(hn > 1e-12, hn, np.inf)[:, None]  # h = 0 when α 1_L = Vᵀ 1_K
    VH = np.transpose(Vs, (0, 2, 1)) - 2.0 * h[:, :, None] * (Vs @ h[:, :, None]).transpose(0, 2, 1)  # (VH)ᵀ
    S = ((1.0 - alpha)[:, None, None] * Sstar[:, None, :] + VH) * m[:, :, None]
    return idx, S, L


def _phi_blocks(X: np.ndarray, k: int, rho: float):
    """Each point's block of Φ (4.33) in closed form, without the individual S^(l) (:func:`local_structure_matrix`).

    Row n of S^(l) is s̃_l = [-1, (1 - α) S* + u_l] over J_n = [n, I_n] with u_l = V H e_l (V the L small right
    singular directions, :func:`mlle_weights`).  H is orthogonal and maps α 1_L to Vᵀ1, so Σ_l u_l u_lᵀ = V Vᵀ =
    P_s (the projector on the small directions) and Σ_l u_l = V H 1_L = P_s 1 / α; with a = (1 - α) S*::

        Σ_l s̃_l s̃_lᵀ = [[L, -bᵀ], [-b, L a aᵀ + a uᵀ + u aᵀ + P_s]],   u = P_s 1 / α,  b = L a + u,

    where α = |P_s 1| / √L.  P_s = I - V_d V_dᵀ and the null-space projector of S* need only the d_n ≤ D large
    (resp. rank) right singular vectors V_r = D_nᵀ U / s from the D×D eigenproblem of D_n D_nᵀ, not the K×K one.
    Returns (J (N, K+1), blocks (N, K+1, K+1)), or None when the closed form does not apply: K ≤ D (L = 1 may
    then hold a large direction), or some α_n = 0 (Σ_l u_l then depends on the basis of V).  X, k, rho as
    validated by :func:`_mlle_args`.
    """
    N, D = X.shape
    if k <= D:
        return None
    idx = _knn(X, k)
    Dn = X[idx] - X[:, None, :]  # (N, K, D) = D_nᵀ
    ev, U = np.linalg.eigh(np.transpose(Dn, (0, 2, 1)) @ Dn)  # D_n D_nᵀ: the nonzero spectrum of D_nᵀ D_n
    sv = np.sqrt(np.maximum(ev, 0.0))  # (N, D) ascending
    is_rank, is_large = _singular_masks(sv, rho)
    L = k - is_large.sum(axis=1)
    Vr = (Dn @ U) / np.where(is_rank, sv, np.inf)[:, None, :]  # (N, K, D) right singular vectors, 0 beyond rank
    c = np.einsum("nkd->nd", Vr)  # (N, D) = V_rᵀ 1
    y0 = 1.0 - np.einsum("nkd,nd->nk", Vr, c)  # (I - V_r V_rᵀ) 1: 1 projected on null(D_n), (4.15)
    y0sum = y0.sum(axis=1)
    ok = y0sum > 1e-10 * k
    Sstar = y0 / np.where(ok, y0sum, 1.0)[:, None]
    if not np.all(ok):  # (D_nᵀ D_n)⁺ 1 = V_r d(1/s²) V_rᵀ 1
        z = np.einsum("nkd,nd->nk", Vr, c / np.where(is_rank, ev, np.inf))
        Sstar = np.where(ok[:, None], Sstar, z / np.where(ok, 1.0, z.sum(axis=1))[:, None])
    Vd = Vr * is_large[:, None, :]
    ps1 = 1.0 - np.einsum("nkd,nd->nk", Vd, c)  # P_s 1
    alpha = np.sqrt(np.einsum("nk,nk->n", ps1, ps1) / L)
    if not np.all(alpha > 1e-12):
        return None
    a = (1.0 - alpha)[:, None] * Sstar
    u = ps1 / alpha[:, None]
    b = L[:, None] * a + u
    blk = np.empty((N, k + 1, k + 1))
    blk[:, 0, 0] = L
    blk[:, 0, 1:] = blk[:, 1:, 0] = -b
    inner = blk[:, 1:, 1:]
    np.multiply(a[:, :, None], b[:, None, :], out=inner)  # L a aᵀ + a uᵀ = a bᵀ
    inner += u[:, :, None] * a[:, None, :]
    inner -= Vd @ np.transpose(Vr, (0, 2, 1))  # P_s = I - V_d V_dᵀ (V_d ⊂ V_r, orthonormal)
    diag = np.arange(1, k + 1)
    blk[:, diag, diag] += 1.0
    return np.concatenate([np.arange(N)[:, None], idx], axis=1), blk


@_one_blas_thread
def local_structure_matrix(X: np.ndarray, k: int, rho: float = _SMALL_SV, dense: bool = False):
    """Φ = Σ_l S^(l)ᵀ S^(l), Eq. (4.33), as a sparse (N, N) matrix.

    S^(l) (N, N) has row n equal to -1 at column n and S_n^(l) at the neighbours I_n (Eq. 4.18's convention), so
    E_Local(V) = Σ_nl |Σ_i S_ni^(l) v_i|² = Tr(Vᵀ Φ V).  Each point's (K+1)² block comes in closed form from the
    D×D eigenproblem of D_n (:func:`_phi_blocks`); where that does not apply, from the explicit S^(l) of
    :func:`mlle_weights` (tested equal).  Returns a ``scipy.sparse.csr_array``, or with ``dense`` an ndarray
    (faster for small N).
    """
    return _local_structure(_mlle_args(X, k, rho), k, rho, dense)


def _local_structure(X: np.ndarray, k: int, rho: float, dense: bool):
    """:func:`local_structure_matrix` of a validated X."""
    blocks = _phi_blocks(X, k, rho)
    if blocks is not None:
        J, blk = blocks
        N = len(J)
        if dense:
            flat = (J[:, :, None] * N + J[:, None, :]).ravel()
            return np.bincount(flat, weights=blk.ravel(), minlength=N * N).reshape(N, N)
        rows = np.broadcast_to(J[:, :, None], blk.shape).ravel()
        cols = np.broadcast_to(J[:, None, :], blk.shape).ravel()
        return sp.coo_array((blk.ravel(), (rows, cols)), shape=(N, N)).tocsr()  # duplicates are summed
    idx, S, L = mlle_weights.__wrapped__(X, k, rho)
    N, Lmax, _ = S.shape
    # B (N Lmax, N) stacks the rows of every S^(l); padded rows (l ≥ L_n) are zero.
    row = np.arange(N * Lmax).reshape(N, Lmax)
    m = np.arange(Lmax)[None, :] < L[:, None]
    rows = np.concatenate([row[m], np.repeat(row[m], k)])
    own = np.repeat(np.arange(N), Lmax).reshape(N, Lmax)[m]
    cols = np.concatenate([own, np.repeat(idx[:, None, :], Lmax, 1)[m].ravel()])
    vals = np.concatenate([-np.ones(int(m.sum())), S[m].ravel()])
    if dense:
        B = np.zeros((N * Lmax, N))
        B[rows, cols] = vals  # no (row, col) pair repeats: I_n excludes n and has no duplicates
        return B.T @ B
    B = sp.csr_array((vals, (rows, cols)), shape=(N * Lmax, N))
    return (B.T @ B).tocsr()


# ----------------------------------------------------------------------------------------------------------------
# Low-rank G (Sec. 4.4)


def _kernel_matmul(X: np.ndarray, V: np.ndarray, beta: float, chunk: int = 1 << 21) -> np.ndarray:
    """G @ V without storing G (row blocks of about ``chunk`` entries)."""
    N = len(X)
    step = max(1, chunk // N)
    out = np.empty((N, V.shape[1]))
    for i in range(0, N, step):
        out[i : i + step] = gaussian_kernel(X[i : i + step], X, beta) @ V
    return out


@_one_blas_thread
def kernel_eigs(X: np.ndarray, beta: float, rtol: float = _EIG_RTOL, seed: int = 0, max_rank: int | None = None):
    """Top eigenpairs of G by a randomised range finder with one power iteration (Halko et al. 2011), Sec. 4.4.

    G is formed once when it fits in ``_DENSE_G_MAX``² entries, else applied block by block without storing it.
    The rank k is grown (doubling) until the smallest kept eigenvalue is below ``rtol`` × the largest; eigenvalues
    below that are dropped.

    Returns
    -------
    U : (N, k) ndarray with orthonormal columns, lam : (k,) ndarray (descending), or ``None`` when more than
    ``max_rank`` (default N/4) eigenpairs would be needed (use the dense solver then).
    """
    N = len(X)
    max_rank = max_rank if max_rank is not None else max(N // 4, 1)
    if N <= _DENSE_G_MAX:
        G = gaussian_kernel(X, X, beta)
        apply = G.__matmul__
    else:
        def apply(V):
            return _kernel_matmul(X, V, beta)
    rng = np.random.default_rng(seed)
    k = min(max(int(round(N ** (1.0 / 3.0))) * 4, 32), max_rank)
    while True:
        p = min(k + 10, N)
        Qm = np.linalg.qr(apply(rng.standard_normal((N, p))))[0]
        Qm = np.linalg.qr(apply(Qm))[0]
        lam, Vb = np.linalg.eigh(Qm.T @ apply(Qm))
        lam, Vb = lam[::-1], Vb[:, ::-1]
        keep = lam >= rtol * lam[0]
        if not keep[-1] or p >= N:
            n = int(keep.sum())
            return Qm @ Vb[:, :n], lam[:n]
        if k >= max_rank:
            return None
        k = min(2 * k, max_rank)


# ----------------------------------------------------------------------------------------------------------------
# EM


@dataclass
class _Estep:
    """Sufficient statistics of one E-step (Eq. 4.8); the (N, M) posterior itself is built only on demand."""

    P1: np.ndarray  # (N,) = P 1
    pt1: np.ndarray | None  # (M,) = Pᵀ 1 (truncated E-step), None for the dense one: 1 - c / den
    PY: np.ndarray  # (N, D) = P Y
    Np: float
    kernel: object  # dense (N, M) unnormalised e_nm, or the (M, N) sparse normalised posterior transposed
    inv_den: np.ndarray | None  # (M,) 1 / (Σ_n e_nm + c) for the dense kernel
    c: float = 0.0  # the outlier term c of the dense denominators

    @property
    def Pt1(self) -> np.ndarray:
        """(M,) = Pᵀ 1."""
        return self.pt1 if self.pt1 is not None else 1.0 - self.c * self.inv_den

    def pt1_dot(self, v: np.ndarray, v_sum: float) -> float:
        """(Pᵀ 1) · v, given v_sum = Σ v (for the dense E-step: Σ v - c (1/den) · v, without forming Pᵀ 1)."""
        if self.pt1 is not None:
            return float(self.pt1 @ v)
        return v_sum - self.c * float(self.inv_den @ v)

    def matrix(self):
        """P (N, M): an ndarray for the dense E-step, a ``scipy.sparse.csr_array`` for the truncated one."""
        if self.inv_den is not None:
            return self.kernel.astype(np.float64, copy=False) * self.inv_den
        return sp.csr_array(self.kernel.T)


class _DenseTarget:
    """The target's part of the dense E-step, formed once per EM: B = [Yᵀ; -½ 1ᵀ; -½ |y|²ᵀ] (D+2, M) and
    [Y, 1] (M, D+1), in the E-step's precision."""

    __slots__ = ("B", "Y1", "ymax", "dt", "clamp", "a", "ones")

    def __init__(self, Y: np.ndarray, yy: np.ndarray, single: bool = False):
        M, D = Y.shape
        self.dt = np.float32 if single else np.float64
        self.clamp = _EXP_CLAMP_SINGLE if single else _EXP_CLAMP
        self.B = np.empty((D + 2, M), dtype=self.dt)
        self.B[:D] = Y.T
        self.B[D] = -0.5
        self.B[D + 1] = -0.5 * yy
        self.Y1 = np.empty((M, D + 1), dtype=self.dt)
        self.Y1[:, :D] = Y
        self.Y1[:, D] = 1.0
        self.ymax = math.sqrt(float(yy.max()))
        self.a = None  # (N, D+2) buffer [X̄, |x̄|², 1] of the last E-step
        self.ones = None  # (N,) ones: the column sums 1ᵀE as one BLAS gemv (4x faster than E.sum(axis=0) here)


def _estep_dense(Xw, Y, yy, sigma2, c, single: bool = False, target: _DenseTarget | None = None,
                 xx: np.ndarray | None = None) -> _Estep:
    """Eq. (4.8): P_nm = e_nm / (Σ_n e_nm + c), e_nm = exp(-|y_m - x̄_n|²/(2σ²)).

    The exponent -(|x̄|² - 2 x̄ᵀy + |y|²)/(2σ²) comes from one (N, D+2) @ (D+2, M) product, and P Y, P 1 from one
    product of the unnormalised kernel with [Y, 1] scaled by 1/den, so P itself is never formed in the EM loop.
    With ``single`` the (N, M) work runs in float32 (about 2× faster; used for N M ≥ ``_SINGLE_MIN``): on the
    normalised data the exponent then carries an absolute error of about 3e-7 / σ², i.e. relative errors of the
    posteriors of 3e-4 at σ² = 1e-3 (the accelerated-path test bounds the effect on T(X)).  ``target``: the
    :class:`_DenseTarget` of (Y, yy, single), formed here if None; ``xx`` (N,): |x̄_n|² if known.
    """
    tg = _DenseTarget(Y, yy, single) if target is None else target
    N, D = Xw.shape
    if xx is None:
        xx = np.einsum("ij,ij->i", Xw, Xw)
    a = tg.a
    if a is None or a.shape[0] != N:
        a = tg.a = np.ones((N, D + 2), dtype=tg.dt)
        tg.ones = np.ones(N)
    a[:, :D] = Xw
    a[:, D] = xx
    A = (a * (1.0 / sigma2)) @ tg.B
    if (math.sqrt(xx.max()) + tg.ymax) ** 2 * (0.5 / sigma2) > -tg.clamp:
        np.maximum(A, tg.clamp, out=A)  # only when some exponent can reach the subnormal range
    np.exp(A, out=A)
    den = tg.ones @ A if tg.dt is np.float64 else A.sum(axis=0, dtype=np.float64)  # float32: float64 sums
    den += c
    inv = 1.0 / den
    S = A @ (tg.Y1 * inv.astype(tg.dt, copy=False)[:, None])
    if tg.dt is not np.float64:
        S = S.astype(np.float64)
    P1 = S[:, D]
    return _Estep(P1, None, S[:, :D], float(P1.sum()), A, inv, c)


def _estep_truncated(Xw, Y, sigma2, c, kk: int = _TRUNC_K) -> _Estep | None:
    """Eq. (4.8) with each kernel sum truncated to the nearest centroids within |y - x̄|² ≤ 2σ² · 20.

    One KD-tree on X̄; each target point keeps its ``kk`` nearest centroids inside the cut radius, ``kk`` doubling
    (up to N/8) while more than 1 % of the target points have all ``kk`` inside it, i.e. while the truncation
    could drop significant terms.  Returns None (use the dense E-step) if even N/8 neighbours do not suffice.
    """
    N, D = Xw.shape
    M = len(Y)
    r = math.sqrt(2.0 * sigma2 * _TRUNC_CUT)
    tree = cKDTree(Xw)
    kk = min(kk, N)
    while True:
        d, idx = tree.query(Y, k=kk, distance_upper_bound=r)
        d, idx = d.reshape(M, kk), idx.reshape(M, kk)
        if np.count_nonzero(np.isfinite(d[:, -1])) <= 0.01 * M:
            break
        if 2 * kk > max(N // 8, _TRUNC_K):
            return None
        kk *= 2
    missing = idx >= N
    e = np.exp(np.maximum(d**2 * (-0.5 / sigma2), _EXP_CLAMP))
    e[missing] = 0.0
    idx[missing] = 0
    den = e.sum(axis=1) + c
    den[den <= 0] = 1.0  # no centroid in reach and μ = 0: the point carries no weight
    Pmk = e / den[:, None]
    PT = sp.csr_array((Pmk.ravel(), idx.ravel(), np.arange(0, M * kk + 1, kk)), shape=(M, N))
    P1 = np.bincount(idx.ravel(), weights=Pmk.ravel(), minlength=N)
    PY = np.asarray(PT.T @ Y)
    return _Estep(P1, Pmk.sum(axis=1), PY, float(P1.sum()), PT, None)


def _outlier_constant(sigma2: float, w: float, N: int, u: float, D: int) -> float:
    """The uniform term of (4.8)'s denominator: (2πσ²)^{D/2} μ N u / (1 - μ), u the uniform density.

    (4.4) takes u = 1/M, which is what :func:`register` uses with a fixed μ (the dissertation's and CPD's choice).
    It is not a density over space, and an EM estimate of μ with it collapses to 0; with ``estimate_w`` u is
    1/V, V the volume of the target's bounding box (normalised units).
    """
    return (2.0 * math.pi * sigma2) ** (D / 2.0) * w * N * u / (1.0 - w)


def mstep_dense(G: np.ndarray, C: np.ndarray, P1: np.ndarray, R: np.ndarray, sigma2: float) -> np.ndarray:
    """Solves the corrected (4.34) densely: [d(P1) G + σ² C] W = R with C = τ Φ G + λ I.

    Parameters
    ----------
    G : (N, N) kernel matrix, C : (N, N) = τ Φ G + λ I, P1 : (N,) = P 1, R : (N, D) = P Y - d(P1) X (or any
    number of right-hand-side columns), sigma2 : σ².

    Returns
    -------
    W : (N, D) ndarray.
    """
    return _mstep_dense_t(G, np.ascontiguousarray(C.T), P1, R, sigma2)


def _mstep_dense_t(G: np.ndarray, CT: np.ndarray, P1: np.ndarray, R: np.ndarray, sigma2: float) -> np.ndarray:
    """:func:`mstep_dense` from CT = Cᵀ (C-contiguous): the matrix is built transposed, Aᵀ = G d(P1) + σ² Cᵀ (G
    symmetric), in C order, i.e. A itself in the Fortran order LAPACK factorises in place (no copy)."""
    AT = G * P1
    _daxpy(CT.ravel(), AT.ravel(), a=sigma2)  # AT += σ² CT in place (both C-contiguous)
    lu, piv, W, info = _dgesv(AT.T, R, overwrite_a=True)
    if info != 0:
        raise np.linalg.LinAlgError(f"M-step matrix (4.34) is singular (LAPACK dgesv info = {info})")
    return W


def mstep_lowrank(U, lamG, PhiU, P1, R, lam: float, tau: float, sigma2: float) -> np.ndarray:
    """Solves the corrected (4.34) with G ≈ U Λ Uᵀ by the corrected Woodbury identity (module docstring, item 3).

    W = 1/c [R - A U (c Λ⁻¹ + Uᵀ A U)⁻¹ Uᵀ R],  A = d(P1) + τσ² Φ,  c = λσ².

    Parameters
    ----------
    U : (N, k) orthonormal eigenvectors of G, lamG : (k,) eigenvalues, PhiU : (N, k) = Φ U or None (τ = 0),
    P1 : (N,), R : (N, D), lam : λ, tau : τ, sigma2 : σ².

    Returns
    -------
    W : (N, D) ndarray.
    """
    c = lam * sigma2
    AU = P1[:, None] * U
    if PhiU is not None:
        AU += (tau * sigma2) * PhiU
    inner = U.T @ AU
    inner.flat[:: len(lamG) + 1] += c / lamG
    return (R - AU @ np.linalg.solve(inner, U.T @ R)) / c


def mstep_translation(Zz: np.ndarray, lam: float, gamma: float = 0.0,
                      Gh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """W and t of the M-step with an unpenalised translation, T(X) = X + G W + 1 tᵀ (module docstring, item 4).

    Given Zz = [Z, z] = A⁻¹ [R, P1] from the corrected (4.34) matrix A (dense or Woodbury, one factorisation),
    the Schur complement of the joint (N + 1) system gives

        t = (λ 1ᵀZ + γ (G h)ᵀ Z) / (λ 1ᵀz + γ (G h)ᵀ z),   W = Z - z tᵀ,

    which has no cancellation (the textbook form (1ᵀR - (G P1)ᵀ Z) / (N_P - (G P1)ᵀ z) subtracts numbers that
    agree to O(λσ²)).

    Parameters
    ----------
    Zz : (N, D + 1), lam : λ, gamma : γ of the visibility prior (0 without it), Gh : (N,) = G h or None.

    Returns
    -------
    W : (N, D) ndarray, t : (D,) ndarray (zero if the denominator is not positive, e.g. no correspondences).
    """
    D = Zz.shape[1] - 1
    num = Zz.sum(axis=0)  # [1ᵀZ, 1ᵀz]
    if gamma > 0 and Gh is not None:
        num = lam * num + gamma * (Gh @ Zz)
    den = float(num[D])
    t = num[:D] / den if den > 0 else np.zeros(D)
    return Zz[:, :D] - Zz[:, D:] * t, t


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


@_one_blas_thread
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


# ----------------------------------------------------------------------------------------------------------------
# Similarity η (6.2)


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


def _median_spacing(A: np.ndarray) -> float:
    """Median nearest-neighbour distance (the mean if the median is 0, e.g. duplicated points; 1e-3 if all are)."""
    d = cKDTree(A).query(A, k=2)[0][:, 1]
    return float(np.median(d)) or float(np.mean(d)) or 1e-3


@_one_blas_thread
def similarity(X_s: np.ndarray, X_t: np.ndarray, params: SprParams | None = None) -> float:
    """Similarity η of Eq. (6.2): η = Q_t^t / Q_s^t, 1.0 for identical sets, dropping with deformation.

    Registers X_s → X_t with ``params`` and evaluates :func:`similarity_from_result`.  η(X, X) = 1 exactly when the
    self-registration is the identity: always with ``debias=True``; without it open curves slide along themselves
    and score a little less (a straight line of 40 points: 0.986; module docstring).

    Parameters
    ----------
    X_s : (N, D) source set, X_t : (M, D) target set (M ≥ 2), params : SprParams for the registration.

    Returns
    -------
    float in [0, 1].
    """
    params = SprParams() if params is None else params
    X_s = as_points(X_s, "X_s")
    X_t = as_points(X_t, "X_t", dim=X_s.shape[1], min_points=2)
    return similarity_from_result(register(X_s, X_t, params), X_t)


@_one_blas_thread
def similarity_from_result(result: SprResult, X_t: np.ndarray) -> float:
    """η of Eq. (6.2) for a registration ``result`` of some X_s onto ``X_t``.

    (6.2) as printed divides the final registration objectives Q; registering X_t to itself drives σ² to zero and
    its Q to +∞ (the -N_P D/2 log σ² term), so the ratio is ill-posed.  Here both Q are the mixture log-likelihood
    of the target, scaled so that every term is ≤ 0 (:func:`_log_likelihood_ref`), evaluated in the target's
    normalised frame at one fixed bandwidth σ_η with the outlier weight μ of the registration (at least 1e-3):
    Q_s^t with the centroids T(X_s), Q_t^t with the centroids X_t themselves (the ideal self-registration).
    σ_η = ½ × the larger of the median nearest-neighbour spacings of X_t and T(X_s): wider bandwidths made every
    smooth closed contour look alike (η > 0.9 between 2-, 3- and 5-lobed shapes), narrower ones punish sampling
    noise.  η is clipped to [0, 1] (a warped set can explain X_t marginally better than X_t itself).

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
