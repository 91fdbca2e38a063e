"""The Gaussian kernel of SPR's global motion (Theorem 3, Eq. 4.22), the initial σ² (4.35 at the start), and the
randomised top eigenpairs of G for the low-rank M-step (Sec. 4.4).

Shapes: A (n, D), B (m, D) → (n, m); D = 2 or 3.
"""
import numpy as np
from scipy.spatial import cKDTree

from leafsystems.common.blas import one_blas_thread

__all__ = ["gaussian_kernel", "initial_sigma2", "kernel_eigs"]


_EXP_CLAMP = -700.0  # exp(-700) ~ 1e-304 is still a normal double



_DENSE_G_MAX = 4000  # kernel_eigs forms G explicitly up to this N



_EIG_RTOL = 1e-9  # low-rank G keeps eigenvalues >= _EIG_RTOL * λ_max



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



def _kernel_matmul(X: np.ndarray, V: np.ndarray, beta: float, chunk: int = 1 << 21) -> np.ndarray:
    """G @ V without storing G (row blocks of about ``chunk`` entries)."""
    N = len(X)
    step = max(1, chunk // N)
    out = np.empty((N, V.shape[1]))
    for i in range(0, N, step):
        out[i : i + step] = gaussian_kernel(X[i : i + step], X, beta) @ V
    return out



@one_blas_thread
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


def _median_spacing(A: np.ndarray) -> float:
    """Median nearest-neighbour distance (the mean if the median is 0, e.g. duplicated points; 1e-3 if all are)."""
    d = cKDTree(A).query(A, k=2)[0][:, 1]
    return float(np.median(d)) or float(np.mean(d)) or 1e-3
