"""SPR's M-step: the kernel weights W of the corrected Eq. (4.34) (dense, and low-rank by the corrected Woodbury
identity of 4.37) and the unpenalised translation t (``docs/derivations/spr.md``, sections 1, 3, 4)."""
import numpy as np
from scipy.linalg.blas import daxpy as _daxpy
from scipy.linalg.lapack import dgesv as _dgesv

__all__ = ["mstep_dense", "mstep_lowrank", "mstep_translation"]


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
    """Solves the corrected (4.34) with G ≈ U Λ Uᵀ by the corrected Woodbury identity
    (``docs/derivations/spr.md``, section 3).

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
    """W and t of the M-step with an unpenalised translation, T(X) = X + G W + 1 tᵀ
    (``docs/derivations/spr.md``, section 4).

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
