"""SPR's local structure: MLLE weights (Eqs. 4.12–4.17) of a point set and the matrix Φ = Σ_l S^(l)ᵀ S^(l) (4.33)."""
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from leafsystems.common.blas import one_blas_thread
from leafsystems.common.checks import as_points
from leafsystems.registration.kernel import _sqdist

__all__ = ["mlle_weights", "local_structure_matrix"]


_RANK_RTOL = 1e-6  # numerical rank of D_n (singular values from the Gram matrix: ~1e-8 relative noise)



_DENSE_PHI_MAX = 400  # Φ as a dense matrix up to this N



_SMALL_SV = 0.5  # a singular value of D_n below 0.5 × the largest counts as "small" (L of Eq. 4.16)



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



@one_blas_thread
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
      stretching along a curve, which is what pays under occlusion (``docs/notes/registration.md``).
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



@one_blas_thread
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
