"""SPR's E-step: posteriors P_nm = p(n | y_m) of Eq. (4.8) with the uniform outlier weight μ — dense (float64, or
float32 for large N M) and truncated to the nearest centroids (sparse P) for very large sets."""
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from leafsystems.registration.kernel import _EXP_CLAMP

__all__: list[str] = []


_EXP_CLAMP_SINGLE = -87.0  # exp(-87) ~ 1.6e-38 is still a normal float32



_SINGLE_MIN = 250_000  # dense E-steps with N M at least this run in float32



_TRUNC_CUT = 20.0  # truncated E-step drops kernel values below exp(-20) ~ 2e-9



_TRUNC_K = 24  # ... and keeps at first this many nearest centroids per target point



_TRUNC_MIN = 4_000_000  # the truncated E-step is tried for N M at least this (below it the dense float32 E-step is
#                         faster: docs/notes/registration.md)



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
        self.ones = None  # (N,) ones: the column sums 1ᵀE as one BLAS gemv (faster than E.sum(axis=0) here:
        #                   docs/notes/registration.md)



def _estep_dense(Xw, Y, yy, sigma2, c, single: bool = False, target: _DenseTarget | None = None,
                 xx: np.ndarray | None = None) -> _Estep:
    """Eq. (4.8): P_nm = e_nm / (Σ_n e_nm + c), e_nm = exp(-|y_m - x̄_n|²/(2σ²)).

    The exponent -(|x̄|² - 2 x̄ᵀy + |y|²)/(2σ²) comes from one (N, D+2) @ (D+2, M) product, and P Y, P 1 from one
    product of the unnormalised kernel with [Y, 1] scaled by 1/den, so P itself is never formed in the EM loop.
    With ``single`` the (N, M) work runs in float32 (faster; used for N M ≥ ``_SINGLE_MIN``): on the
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
