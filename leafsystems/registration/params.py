"""The parameters of a Structure Preserved Registration (:class:`SprParams`) and its outcome, the map T
(:class:`SprResult`, Eq. 4.22 in the displacement form)."""
import math
from dataclasses import dataclass, field

import numpy as np

from leafsystems.common.blas import one_blas_thread
from leafsystems.common.checks import as_points
from leafsystems.registration.kernel import gaussian_kernel
from leafsystems.registration.local_structure import _SMALL_SV

__all__ = ["SprParams", "SprResult"]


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
        fade as σ² shrinks (the choice of τ: ``docs/notes/registration.md``).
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
        Convergence threshold of the test chosen by ``converge`` (default 1e-3, for ``"step"``; the Q̃ test's former
        default was 1e-6).
    converge : str
        ``"step"`` (default): converged when, two iterations in a row, the RMS step of T(X) is at most ``tol``
        (normalised units: a fraction of the source's RMS radius) and σ² changed by at most 2 % (or by at most 1e-7,
        σ² collapsing onto an exact match); with μ by EM also |Δμ| ≤ ``tol``, and there, and in the fit that decides
        the visibility pass (continued from where the test stopped it), both bounds are 4× tighter (why:
        ``docs/notes/registration.md``, "The default stopping test").  ``"q"``: converged when the relative change
        of the objective Q̃ (4.29) between iterations is at most ``tol`` (the default before; why not now:
        ``docs/notes/registration.md``).  ``"sigma2"``: when the absolute change of σ² (normalised
        units) is at most ``tol``, the test of pycpd's ``DeformableRegistration`` (``|σ²_k - σ²_(k-1)| <=
        tolerance``), for comparing like with like.
        Near convergence Q̃ ≈ -N_P D/2 (1 + log σ²) - reg/2, so a relative change ``tol`` of Q̃ is a relative
        change of σ² of about 2 tol |Q̃| / (N_P D), while the σ² test stops once σ² itself is of the order of
        ``tol`` (how the two compare: ``docs/notes/registration.md``).
    normalize : bool
        Normalise to zero mean and unit total variance (Sec. 4.5) and map back afterwards; ``frame`` says whose.
    frame : str
        ``"source"`` (default): both sets with the source's mean and scale, for sets given in one frame up to a
        moderate motion and scaling (tracking, grasp transfer, the CHUI protocol of the benchmark); with
        ``translation`` a rigid shift is still absorbed exactly, but a large global scaling is not
        (``docs/notes/registration.md``).  ``"own"``: each set with its own mean and scale (Sec. 4.5): a scaling
        is absorbed exactly, but an occluded or outlier-ridden target is shifted and rescaled.
    sigma2_init : float or None
        Initial σ² in the target's units (e.g. the previous frame's ``SprResult.sigma2``); None: from the data.
    estimate_w : bool or "auto"
        True: estimate μ by EM each iteration, never below ``w`` (beyond the dissertation).  ``"auto"`` (default):
        keep μ = ``w`` unless the converged mixture leaves more than 15 % of the target unexplained (the ML outlier
        weight of its final centroids and σ² under a uniform density 1/V of the target's bounding box), then continue
        the EM from that fit with μ by EM (no floor) and u = 1/V.  False: μ = ``w`` throughout.
    robust_normalize : bool
        Only with ``frame="own"``: re-estimate the target's normalisation from the correspondences of a first pass and,
        if it moved, register again in the new frame (beyond the dissertation; see :func:`_robust_target_frame`).
    gamma : float
        Weight γ of the visibility prior (beyond the dissertation, ``docs/derivations/spr.md``, section 7): if more
        than 20 % of X has no correspondences after the EM, it runs again with -γ/2 Σ_n h_n |v(x_n)|² added to
        (4.29), h_n the lack of support of x_n, so the unseen part keeps its shape instead of following the field's
        extrapolation.  0: off.
    solver : str
        ``"auto"``, ``"dense"`` or ``"lowrank"`` M-step.
    estep : str
        ``"auto"``, ``"dense"`` or ``"truncated"`` E-step.
    debias : bool
        Subtract the mixture's own deconvolution bias from each M-step (``docs/derivations/spr.md``, section 8):
        T = id exactly when Y = X, also for open curves; one extra (N, N) E-step per iteration (dense).  Off by
        default (why: ``docs/notes/registration.md``).
    translation : bool
        Add an unpenalised translation t to the field, T(x) = x + G(x) W + t (``docs/derivations/spr.md``,
        section 4), so that a rigid shift costs nothing in either frame (beyond the dissertation; False: the EM of
        (4.34) alone).

    Defaults: β = 2, λ = 3, K = 5, μ = 0.1 are the dissertation's (Sec. 4.5); τ = 100 (with ρ = 0.5, which makes
    L = K - 1 on curves) replaces its τ = 10; ``frame="source"``, ``gamma = 10`` and ``translation`` are for
    occluded targets and rigid shifts, ``frame="own"`` with ``robust_normalize`` for sets in unrelated frames or
    scales.  Why these values and what was tried instead: ``docs/notes/registration.md``; the benchmark ratios to
    CPD (``scenarios/registration_benchmark.py``): ``docs/results.md``.
    """

    beta: float = 2.0
    lam: float = 3.0
    tau: float = 100.0
    k: int = 5
    rho: float = _SMALL_SV
    w: float = 0.1
    max_iter: int = 150
    tol: float = 1e-3
    normalize: bool = True
    frame: str = "source"
    converge: str = "step"
    sigma2_init: float | None = None
    estimate_w: bool | str = "auto"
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
        if not (isinstance(self.estimate_w, (bool, np.bool_)) or self.estimate_w == "auto"):
            raise ValueError(f"SprParams.estimate_w must be a bool or 'auto', got {self.estimate_w!r}")
        for name in ("normalize", "robust_normalize", "debias", "translation"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"SprParams.{name} must be a bool, got {getattr(self, name)!r}")
        if self.converge not in ("q", "sigma2", "step"):
            raise ValueError(f"SprParams.converge must be 'step', 'q' or 'sigma2', got {self.converge!r}")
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

    @one_blas_thread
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

    @one_blas_thread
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
