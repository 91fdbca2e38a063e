"""Tests of leafsystems.registration.spr: closed forms, finite differences, pycpd, and the dense path as references."""
import math

import numpy as np
import pytest
import scipy.sparse as sp
from pycpd import DeformableRegistration

from leafsystems.registration import estep, kernel, local_structure, mstep, spr
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register
from leafsystems.registration.similarity import similarity


def _rotation(rng, D, max_deg):
    if D == 2:
        a = math.radians(rng.uniform(-max_deg, max_deg))
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = math.radians(rng.uniform(-max_deg, max_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def _blob(rng, n, D):
    """A smooth random closed curve (2-D) or surface-ish cloud (3-D)."""
    if D == 2:
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        r = 1 + 0.3 * np.sin(3 * t + rng.uniform(0, 6)) + 0.1 * np.cos(5 * t)
        return np.c_[2 * r * np.cos(t), r * np.sin(t)]
    X = rng.normal(size=(n, 3)) * [1.5, 1.0, 0.6]
    return X


def _warp(X, rng, amp=0.3):
    """A smooth random non-rigid warp."""
    D = X.shape[1]
    c = rng.normal(size=(4, D))
    a = rng.normal(size=(4, D)) * amp
    g = np.exp(-0.5 * ((X[:, None, :] - c[None]) ** 2).sum(-1))
    return X + g @ a


@pytest.mark.parametrize("D", [2, 3])
def test_rigid_copy_is_recovered(D):
    rng = np.random.default_rng(1 + D)
    for _ in range(3):
        X = _blob(rng, 80, D)
        Y = rng.uniform(0.7, 1.5) * X @ _rotation(rng, D, 20).T + rng.normal(size=D) * 2
        res = register(X, Y, SprParams(beta=10.0, lam=1.0, tau=0.0))
        assert res.converged
        assert np.abs(res.X_warped - Y).max() < 1e-3 * np.abs(Y).max()
        res = register(X, Y, SprParams(beta=10.0, lam=1.0, tau=300.0))
        assert np.abs(res.X_warped - Y).max() < 1e-3 * np.abs(Y).max()


def test_matches_pycpd_without_local_term():
    """With τ = 0, γ = 0, no translation and no normalisation SPR's EM is CPD's; pycpd (target X, source Y) must
    agree."""
    rng = np.random.default_rng(7)
    X = _blob(rng, 60, 2)
    Y = _warp(X, rng)[rng.permutation(60)[:50]] + 0.01 * rng.normal(size=(50, 2))
    params = SprParams(beta=2.0, lam=3.0, tau=0.0, gamma=0.0, w=0.1, normalize=False, max_iter=40, tol=1e-300,
                       translation=False)
    res = register(X, Y, params)
    cpd = DeformableRegistration(X=Y, Y=X, alpha=3.0, beta=2.0, w=0.1, max_iterations=40, tolerance=0.0)
    TY, _ = cpd.register()
    assert res.iterations == 40 == cpd.iteration
    np.testing.assert_allclose(res.X_warped, TY, atol=1e-7)
    np.testing.assert_allclose(res.sigma2, cpd.sigma2, rtol=1e-6)
    np.testing.assert_allclose(res.P, cpd.P, atol=1e-8)


def test_sigma2_convergence_test_is_pycpds():
    """``converge="sigma2"`` stops where pycpd's |Δσ²| <= tolerance does, at the same iteration and state."""
    rng = np.random.default_rng(8)
    for tol in (1e-2, 1e-3, 1e-4):
        X = _blob(rng, 60, 2)
        Y = _warp(X, rng)[rng.permutation(60)[:50]] + 0.01 * rng.normal(size=(50, 2))
        params = SprParams(beta=2.0, lam=3.0, tau=0.0, gamma=0.0, w=0.1, normalize=False, max_iter=100, tol=tol,
                           translation=False, converge="sigma2")
        res = register(X, Y, params)
        cpd = DeformableRegistration(X=Y, Y=X, alpha=3.0, beta=2.0, w=0.1, max_iterations=100, tolerance=tol)
        TY, _ = cpd.register()
        assert res.converged and 1 < res.iterations == cpd.iteration < 100
        np.testing.assert_allclose(res.X_warped, TY, atol=1e-7)
        # Q̃ evaluated once after the EM equals the per-iteration value of the relative-Q test's run
        forced = register(X, Y, SprParams(**{**params.__dict__, "tol": 1e-300, "max_iter": res.iterations,
                                             "converge": "q"}))
        np.testing.assert_allclose(res.Q, forced.Q, rtol=1e-12)


def _objective(W, Xn, Yn, P, G, Phi, lam, tau, sigma2):
    """Q̃(W) of (4.29) in the displacement form, from the sums of (4.21) directly."""
    T = Xn + G @ W
    d2 = ((Yn[None, :, :] - T[:, None, :]) ** 2).sum(-1)
    V = G @ W
    local = np.sum(V * (Phi @ V))
    return -np.sum(P * d2) / (2 * sigma2) - lam / 2 * np.sum(W * (G @ W)) - tau / 2 * local


def test_corrected_mstep_is_the_maximiser():
    """The corrected (4.34) zeroes the gradient of Q̃(W) (finite differences) and beats the printed form."""
    rng = np.random.default_rng(3)
    X = _blob(rng, 30, 2)
    Y = _warp(X, rng)
    P = rng.uniform(0, 1, (30, 30)) ** 4
    P /= P.sum(0, keepdims=True) * 1.1
    beta, lam, tau, sigma2 = 2.0, 3.0, 50.0, 0.05
    G = kernel.gaussian_kernel(X, X, beta)
    Phi = local_structure.local_structure_matrix(X, 5).toarray()
    P1 = P.sum(1)
    R = P @ Y - P1[:, None] * X
    W = mstep.mstep_dense(G, tau * Phi @ G + lam * np.eye(30), P1, R, sigma2)
    eps = 1e-6
    for (n, d) in [(0, 0), (7, 1), (19, 0), (29, 1)]:
        E = np.zeros_like(W)
        E[n, d] = eps
        g = (_objective(W + E, X, Y, P, G, Phi, lam, tau, sigma2)
             - _objective(W - E, X, Y, P, G, Phi, lam, tau, sigma2)) / (2 * eps)
        assert abs(g) < 1e-4
    # with the visibility prior -γ/2 Σ h_n |(GW)_n|² the same solve with P1 + γσ²h on the left maximises Q̃ - prior
    gamma, h = 10.0, rng.uniform(0, 1, 30) ** 3
    W_h = mstep.mstep_dense(G, tau * Phi @ G + lam * np.eye(30), P1 + gamma * sigma2 * h, R, sigma2)

    def q_h(W):
        return _objective(W, X, Y, P, G, Phi, lam, tau, sigma2) - gamma / 2 * h @ ((G @ W) ** 2).sum(1)

    for (n, d) in [(0, 0), (7, 1), (19, 0), (29, 1)]:
        E = np.zeros_like(W)
        E[n, d] = eps
        assert abs(q_h(W_h + E) - q_h(W_h - E)) / (2 * eps) < 1e-4
    W_printed = np.linalg.solve(P1[:, None] * G + lam * sigma2 * np.eye(30) + tau * sigma2 * Phi @ G, P @ Y)
    # the printed solution maximises the T(X) = GW model; read as a displacement it is worse
    assert _objective(W, X, Y, P, G, Phi, lam, tau, sigma2) > _objective(W_printed, X, Y, P, G, Phi, lam, tau,
                                                                           sigma2)


def test_woodbury_equals_dense_solve():
    """With the full eigendecomposition of G the corrected Woodbury solve is exact; the printed (4.37) is not."""
    rng = np.random.default_rng(4)
    X = _blob(rng, 40, 3)
    G = kernel.gaussian_kernel(X, X, 1.0)
    lamG, U = np.linalg.eigh(G)
    Phi = local_structure.local_structure_matrix(X, 5)
    P1 = rng.uniform(0.1, 2.0, 40)
    R = rng.normal(size=(40, 3))
    lam, tau, sigma2 = 3.0, 30.0, 0.02
    W_dense = mstep.mstep_dense(G, tau * (Phi @ G) + lam * np.eye(40), P1, R, sigma2)
    W_low = mstep.mstep_lowrank(U, lamG, Phi @ U, P1, R, lam, tau, sigma2)
    np.testing.assert_allclose(W_low, W_dense, rtol=1e-6, atol=1e-6 * np.abs(W_dense).max())
    # (4.37) as printed: 1/c [I - A U (Λ⁻¹ + UᵀAU / c)⁻¹ Uᵀ]
    c = lam * sigma2
    AU = P1[:, None] * U + tau * sigma2 * (Phi @ U)
    W_printed = (R - AU @ np.linalg.solve(np.diag(1 / lamG) + U.T @ AU / c, U.T @ R)) / c
    assert np.abs(W_printed - W_dense).max() > 1e-2 * np.abs(W_dense).max()


def _objective_t(W, t, Xn, Yn, P, G, Phi, lam, tau, sigma2, gamma, h, anchor):
    """Q̃(W, t) with T(X) = X + GW + 1tᵀ and the visibility prior on GW (or on GW + t with ``anchor``)."""
    V = G @ W
    T = Xn + V + t
    d2 = ((Yn[None, :, :] - T[:, None, :]) ** 2).sum(-1)
    Vh = V + t if anchor else V
    return (-np.sum(P * d2) / (2 * sigma2) - lam / 2 * np.sum(W * V) - tau / 2 * np.sum(V * (Phi @ V))
            - gamma / 2 * h @ (Vh**2).sum(1))


@pytest.mark.parametrize("anchor", [False, True])
def test_translation_mstep_equals_the_joint_dense_solve(anchor):
    """W, t of the Schur form (module docstring item 4) solve the joint (N + 1) normal equations, zero the gradient
    of Q̃(W, t) (finite differences), through the dense and the Woodbury solve of A; and Φ 1 = 0."""
    rng = np.random.default_rng(21)
    N = 30
    X = _blob(rng, N, 2)
    Y = _warp(X, rng) + [0.4, -0.3]
    P = rng.uniform(0, 1, (N, N)) ** 4
    P /= P.sum(0, keepdims=True) * 1.1
    beta, lam, tau, sigma2, gamma = 2.0, 3.0, 50.0, 0.05, 10.0
    h = rng.uniform(0, 1, N) ** 3
    G = kernel.gaussian_kernel(X, X, beta)
    Phi = local_structure.local_structure_matrix(X, 5).toarray()
    np.testing.assert_allclose(Phi @ np.ones(N), 0.0, atol=1e-12)
    P1 = P.sum(1)
    R = P @ Y - P1[:, None] * X
    P1m = P1 + gamma * sigma2 * h
    A = P1m[:, None] * G + sigma2 * (tau * Phi @ G + lam * np.eye(N))
    p = P1m if anchor else P1  # the translation's weights: with the anchored prior P1 + γσ²h
    J = np.block([[A, p[:, None]], [(G @ p)[None, :], np.array([[p.sum()]])]])
    sol = np.linalg.solve(J, np.vstack([R, R.sum(0)]))
    lamG, U = np.linalg.eigh(G)
    for Zz in (mstep.mstep_dense(G, tau * Phi @ G + lam * np.eye(N), P1m, np.c_[R, p], sigma2),
               mstep.mstep_lowrank(U, lamG, Phi @ U, P1m, np.c_[R, p], lam, tau, sigma2)):
        W, t = mstep.mstep_translation(Zz, lam, 0.0 if anchor else gamma, None if anchor else G @ h)
        np.testing.assert_allclose(W, sol[:N], rtol=1e-6, atol=1e-8 * np.abs(sol[:N]).max())
        np.testing.assert_allclose(t, sol[N], rtol=1e-6, atol=1e-10)
    eps = 1e-6
    args = (X, Y, P, G, Phi, lam, tau, sigma2, gamma, h, anchor)
    for d in range(2):
        e = np.eye(2)[d] * eps
        assert abs(_objective_t(W, t + e, *args) - _objective_t(W, t - e, *args)) / (2 * eps) < 1e-4
    for (n, d) in [(0, 0), (11, 1), (29, 0)]:
        E = np.zeros_like(W)
        E[n, d] = eps
        assert abs(_objective_t(W + E, t, *args) - _objective_t(W - E, t, *args)) / (2 * eps) < 1e-4


def test_translation_is_absorbed_exactly():
    """With the translation the EM is translation-equivariant: Y + c gives T + c, in both frames; J_T unchanged."""
    rng = np.random.default_rng(22)
    X = _blob(rng, 70, 2)
    Y = _warp(X, rng, 0.2)
    for params in (SprParams(), SprParams(frame="own")):
        ref = register(X, Y, params)
        for c in ([3.0, -2.0], [-40.0, 15.0]):
            res = register(X, Y + c, params)
            np.testing.assert_allclose(res.X_warped, ref.X_warped + c, atol=1e-9 * (1 + np.abs(c).max()))
            Z = X[:5] + 0.1
            np.testing.assert_allclose(res.transform(Z), ref.transform(Z) + c, atol=1e-9 * (1 + np.abs(c).max()))
            np.testing.assert_allclose(res.jacobian(Z), ref.jacobian(Z), atol=1e-9)
    # without it (the EM of (4.34) alone) the source frame leaves most of a large shift to the kernel field
    res = register(X, Y + [3.0, -2.0], SprParams(translation=False))
    assert np.abs(res.X_warped - Y - [3.0, -2.0]).max() > 1e-2


def test_jacobian_matches_finite_differences_and_transform_matches_warped():
    rng = np.random.default_rng(5)
    for D in (2, 3):
        X = _blob(rng, 70, D)
        Y = 1.3 * _warp(X, rng) + 0.5
        res = register(X, Y)
        np.testing.assert_allclose(res.transform(X), res.X_warped, atol=1e-10)
        Z = X[:5] + 0.1 * rng.normal(size=(5, D))
        J = res.jacobian(Z)
        assert J.shape == (5, D, D)
        h = 1e-5
        J_fd = np.stack([(res.transform(Z + h * e) - res.transform(Z - h * e)) / (2 * h) for e in np.eye(D)], axis=2)
        np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_mlle_weights_sum_to_one_and_reconstruct_a_plane():
    rng = np.random.default_rng(6)
    # points of a random plane in 3-D: with L = K - rank(D_n) (rho -> 0) every weight vector reconstructs x_n exactly
    B = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2]
    X = rng.normal(size=(60, 2)) @ B.T + rng.normal(size=3)
    idx, S, L = local_structure.mlle_weights(X, 6, rho=1e-9)
    assert idx.shape == (60, 6) and np.all(L == 6 - 2)
    for n in range(60):
        for l in range(L[n]):
            assert abs(S[n, l].sum() - 1) < 1e-10
            np.testing.assert_allclose(S[n, l] @ X[idx[n]], X[n], atol=1e-10)
    # default rho: the L small singular values include the nonzero small ones; weights still sum to one, and the
    # null-space part still reconstructs exactly (the suboptimal vectors do not)
    idx, S, L = local_structure.mlle_weights(X, 6)
    assert np.all((L >= 4) & (L <= 5))
    for n in range(60):
        np.testing.assert_allclose(S[n, : L[n]].sum(-1), 1.0, atol=1e-10)
        assert np.all(S[n, L[n]:] == 0)
    # points of a smooth curve: the "curve choice" L = K - 1 comes out by itself
    t = np.linspace(0, 3, 80)
    C = np.c_[np.cos(t), np.sin(t), 0.2 * t]
    assert np.all(local_structure.mlle_weights(C, 5)[2] == 4)
    # general 2-D points, exact rank: L = K - D, exact reconstruction (K > D)
    X = rng.normal(size=(50, 2))
    idx, S, L = local_structure.mlle_weights(X, 5, rho=1e-9)
    assert np.all(L == 3)
    np.testing.assert_allclose(S.sum(-1), 1.0, atol=1e-10)
    np.testing.assert_allclose(np.einsum("nlk,nkd->nld", S, X[idx]), np.repeat(X[:, None], 3, 1), atol=1e-10)
    # Φ annihilates constant displacement fields (S^(l) 1 = 0); with exact-rank weights also affine ones (S^(l) X = 0)
    assert np.abs(local_structure.local_structure_matrix(X, 5) @ np.ones(50)).max() < 1e-10
    Phi = local_structure.local_structure_matrix(X, 5, rho=1e-9)
    assert np.abs(Phi @ (X @ rng.normal(size=(2, 2)))).max() < 1e-9


def test_mlle_handles_duplicates_and_collinear_points():
    rng = np.random.default_rng(8)
    line = np.c_[np.linspace(0, 1, 30), 2 * np.linspace(0, 1, 30)]
    dup = np.vstack([line, line[:10]])
    for X in (line, dup, np.vstack([np.zeros((8, 3)), rng.normal(size=(20, 3))])):
        idx, S, L = local_structure.mlle_weights(X, 5)
        assert np.all(np.isfinite(S))
        for n in range(len(X)):
            np.testing.assert_allclose(S[n, : L[n]].sum(-1), 1.0, atol=1e-9)
    # K ≤ D: null(D_n) is empty, y_0 = 0 and (4.15)'s pseudo-inverse branch gives the weights
    for k in (2, 3):
        X3 = rng.normal(size=(20, 3))
        idx, S, L = local_structure.mlle_weights(X3, k, rho=1e-6)
        assert np.all(L == 1) and np.all(np.isfinite(S))
        np.testing.assert_allclose(S[:, 0].sum(-1), 1.0, atol=1e-10)
        idx, S, L = local_structure.mlle_weights(X3, k)
        for n in range(20):
            np.testing.assert_allclose(S[n, : L[n]].sum(-1), 1.0, atol=1e-10)
    res = register(line, 1.5 * line + 1.0)
    assert np.all(np.isfinite(res.X_warped))
    res = register(dup, dup[::-1] * 0.9)
    assert np.all(np.isfinite(res.X_warped))


def test_closed_form_phi_equals_the_sum_over_explicit_weight_vectors():
    """Φ (4.33) from the per-point closed form (D×D eigenproblem) equals Σ_l S^(l)ᵀ S^(l) built row by row from
    :func:`mlle_weights`, dense and sparse, on curves, clouds, a plane, duplicates and collinear points; K ≤ D
    takes the explicit route."""
    rng = np.random.default_rng(23)
    s = np.linspace(0, 1, 40)
    sets = [np.c_[np.cos(5 * s), np.sin(3 * s), s], np.c_[np.cos(5 * s), np.sin(3 * s)], rng.normal(size=(60, 3)),
            np.c_[rng.normal(size=(50, 2)), np.zeros(50)], np.c_[s, 2 * s, 0 * s],
            np.repeat(rng.normal(size=(15, 2)), 3, axis=0), np.repeat(np.c_[s, s], 2, axis=0)]
    for X in sets:
        for k, rho in ((4, 0.5), (5, 0.5), (8, 1e-7)):
            assert local_structure._phi_blocks(X, k, rho) is not None
            idx, S, L = local_structure.mlle_weights(X, k, rho)
            N = len(X)
            ref = np.zeros((N, N))
            for n in range(N):
                for l in range(L[n]):
                    row = np.zeros(N)
                    row[n] = -1.0
                    row[idx[n]] += S[n, l]
                    ref += np.outer(row, row)
            tol = 1e-7 * np.abs(ref).max()
            np.testing.assert_allclose(local_structure.local_structure_matrix(X, k, rho, dense=True), ref, atol=tol)
            np.testing.assert_allclose(local_structure.local_structure_matrix(X, k, rho).toarray(), ref, atol=tol)
    X3 = rng.normal(size=(20, 3))
    assert local_structure._phi_blocks(X3, 3, 0.5) is None
    Phi = local_structure.local_structure_matrix(X3, 3, dense=True)
    np.testing.assert_allclose(Phi @ np.ones(20), 0.0, atol=1e-12)


def _estep_reference(X, Y, sigma2, w):
    d2 = ((Y[None] - X[:, None]) ** 2).sum(-1)
    e = np.exp(-d2 / (2 * sigma2))
    return e / (e.sum(0) + (2 * np.pi * sigma2) ** (X.shape[1] / 2) * w * len(X) / ((1 - w) * len(Y)))


def test_estep_matches_eq_4_8_and_truncated_path():
    rng = np.random.default_rng(9)
    X = _blob(rng, 50, 3)
    Y = _warp(X, rng)[:40]
    w = 0.2
    for sigma2 in (2.0, 0.02, 1e-4):  # the clamp of exponents is skipped at σ² = 2 and needed at 1e-4
        c = estep._outlier_constant(sigma2, w, 50, 1 / 40, 3)
        E = estep._estep_dense(X, Y, (Y * Y).sum(1), sigma2, c)
        P_ref = _estep_reference(X, Y, sigma2, w)
        np.testing.assert_allclose(E.matrix(), P_ref, atol=1e-14)
        np.testing.assert_allclose(E.P1, P_ref.sum(1), atol=1e-12)
        np.testing.assert_allclose(E.Pt1, P_ref.sum(0), atol=1e-12)
        np.testing.assert_allclose(E.PY, P_ref @ Y, atol=1e-12)
    # truncated: refuses when the kk nearest centroids may not hold the mass, else agrees with (4.8)
    sigma2 = 0.02
    c = estep._outlier_constant(sigma2, w, 50, 1 / 40, 3)
    assert estep._estep_truncated(X, Y, 2.0, c) is None  # every centroid in reach: refuses
    np.testing.assert_allclose(estep._estep_truncated(X, Y, sigma2, c, kk=2).P1, estep._estep_truncated(X, Y, sigma2, c).P1)
    Et = estep._estep_truncated(X, Y, sigma2, c)
    assert Et is not None and sp.issparse(Et.matrix())
    P_ref = _estep_reference(X, Y, sigma2, w)
    # stated tolerance: dropped kernel values are < exp(-20) ~ 2e-9, so P entries move by < 2e-9 / denominator
    np.testing.assert_allclose(Et.matrix().toarray(), P_ref, atol=1e-7)
    np.testing.assert_allclose(Et.PY, P_ref @ Y, atol=1e-7)
    np.testing.assert_allclose(Et.P1, P_ref.sum(1), atol=1e-7)
    np.testing.assert_allclose(Et.Pt1, P_ref.sum(0), atol=1e-7)


def test_single_precision_estep_agrees_with_double():
    """Stated tolerance of the float32 E-step (N M ≥ 250 000): posteriors within ~3e-7/σ² relative."""
    rng = np.random.default_rng(16)
    X = _blob(rng, 300, 3)
    X = (X - X.mean(0)) / np.sqrt(((X - X.mean(0)) ** 2).sum(1).mean())
    Y = _warp(X, rng, 0.1)
    yy = (Y * Y).sum(1)
    for sigma2 in (1.0, 1e-2, 1e-3):
        c = estep._outlier_constant(sigma2, 0.1, 300, 1 / 300, 3)
        E64 = estep._estep_dense(X, Y, yy, sigma2, c)
        E32 = estep._estep_dense(X, Y, yy, sigma2, c, single=True)
        tol = 2e-6 + 1e-6 / sigma2
        np.testing.assert_allclose(E32.P1, E64.P1, rtol=tol, atol=tol * E64.P1.max())
        np.testing.assert_allclose(E32.PY, E64.PY, rtol=tol, atol=tol * np.abs(E64.PY).max())
        np.testing.assert_allclose(E32.Pt1, E64.Pt1, rtol=tol, atol=tol)


def test_single_precision_registration_agrees_with_double(monkeypatch):
    rng = np.random.default_rng(17)
    X = _blob(rng, 520, 3)
    Y = _warp(X, rng, 0.2)[rng.permutation(520)[:500]]
    params = SprParams(max_iter=40, solver="dense")
    res32 = register(X, Y, params)  # N M = 260 000: float32 E-step
    monkeypatch.setattr(spr, "_SINGLE_MIN", 10**12)
    res64 = register(X, Y, params)
    assert np.abs(res32.X_warped - res64.X_warped).max() < 1e-4 * np.abs(Y).max()


def test_lowrank_and_truncated_paths_agree_with_dense():
    """Stated tolerance: 1e-4 of the target's scale on T(X) for both accelerated paths."""
    rng = np.random.default_rng(10)
    X = _blob(rng, 400, 3)
    Y = _warp(X, rng, 0.2)[rng.permutation(400)[:350]]
    base = SprParams(solver="dense", estep="dense")
    ref = register(X, Y, base)
    scale = np.abs(Y).max()
    for kw in ({"solver": "lowrank"}, {"estep": "truncated"}, {"solver": "lowrank", "estep": "truncated"}):
        p = SprParams(**{**base.__dict__, **kw})
        res = register(X, Y, p)
        assert abs(res.iterations - ref.iterations) <= 3
        assert np.abs(res.X_warped - ref.X_warped).max() < 1e-4 * scale, kw
        assert np.abs(res.transform(X) - res.X_warped).max() < 1e-4 * scale, kw
        assert sp.issparse(res.P) == ("estep" in kw)  # the truncated E-step ran (at least) last


def test_kernel_eigs_reproduce_G():
    rng = np.random.default_rng(11)
    X = _blob(rng, 300, 3)
    X = (X - X.mean(0)) / np.sqrt(((X - X.mean(0)) ** 2).sum(1).mean())  # normalised, as the solver sees it
    G = kernel.gaussian_kernel(X, X, 2.0)
    U, lam = kernel.kernel_eigs(X, 2.0)
    assert U.shape[1] < 300 // 4
    np.testing.assert_allclose(U.T @ U, np.eye(len(lam)), atol=1e-10)
    assert np.abs(U @ np.diag(lam) @ U.T - G).max() < 1e-6 * lam[0]


def test_similarity_is_one_for_identical_sets_and_drops_with_deformation():
    rng = np.random.default_rng(12)
    X = _blob(rng, 90, 2)
    assert similarity(X, X) == pytest.approx(1.0, abs=1e-3)
    etas = []
    for amp in (0.1, 0.4, 0.8):
        etas.append(np.mean([similarity(X, _warp(X, np.random.default_rng(s), amp)) for s in range(3)]))
    assert etas[0] > etas[1] > etas[2]
    other = rng.uniform(-2, 2, (90, 2))
    assert similarity(X, other) < etas[0]


def _self_registration_sets(rng):
    """A 2-D and a 3-D straight line (40 points over 1 m), a circle, and an open smooth 3-D curve (a rope)."""
    from leafsystems.registration import shapes

    u = np.linspace(0.0, 1.0, 40)
    t = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
    return {"line2d": np.c_[u, 0.3 * u], "line3d": np.c_[u, 0.5 * u, 0.2 * u] / np.sqrt(1.29) + [0.1, -0.2, 0.3],
            "circle": np.c_[np.cos(t), np.sin(t)], "curve3d": shapes.curve3d(rng, 50, 1.0)}


def test_debias_makes_self_registration_the_identity():
    """With ``debias`` a set registered onto itself stays put (T = id is then an exact fixed point of the EM), and
    η = 1; without it the nodes of an open curve slide along it by about one spacing (module docstring)."""
    sets = _self_registration_sets(np.random.default_rng(18))
    line = sets["line2d"]
    assert np.abs(register(line, line).X_warped - line).max() > 0.01  # the slide (> 10 mm) that debias removes
    for name, X in sets.items():
        res = register(X, X, SprParams(debias=True))
        assert np.abs(res.X_warped - X).max() < 1e-9, name
        np.testing.assert_allclose(res.transform(X[::7] + 0.01), X[::7] + 0.01, atol=1e-9, err_msg=name)
        assert similarity(X, X, SprParams(debias=True)) == pytest.approx(1.0, abs=1e-12), name
    circle = sets["circle"]  # a closed, uniformly sampled curve only shrinks radially: the identity without debias
    assert np.abs(register(circle, circle).X_warped - circle).max() < 1e-9
    # debias leaves a genuine registration intact: a deformed line is still recovered
    Y = line + 0.05 * np.sin(np.pi * line[:, :1]) * [0.0, 1.0]
    res = register(line, Y, SprParams(debias=True))
    assert np.abs(res.X_warped - Y).max() < 1e-3


def test_sigma2_init_and_units():
    rng = np.random.default_rng(13)
    X = _blob(rng, 60, 2)
    Y = 10.0 * _warp(X, rng, 0.1)
    own = SprParams(frame="own")  # Y is a 10x scaled copy: the own frame absorbs the scaling
    res = register(X, Y, own)
    # σ² is reported in Y's units: the P-weighted mean squared residual of (4.35)
    d2 = ((Y[None] - res.X_warped[:, None]) ** 2).sum(-1)
    assert res.sigma2 == pytest.approx(np.sum(res.P * d2) / (res.P.sum() * 2), rel=0.05)
    # sigma2_init in Y's units: the data's own initial σ² (of the centred sets, as the EM starts with the
    # centroids aligned) reproduces the run
    mx, sx = X.mean(0), np.sqrt(((X - X.mean(0)) ** 2).sum(1).mean())
    my, sy = Y.mean(0), np.sqrt(((Y - Y.mean(0)) ** 2).sum(1).mean())
    s2 = kernel.initial_sigma2((X - mx) / sx, (Y - my) / sy) * sy**2
    res2 = register(X, Y, SprParams(frame="own", sigma2_init=s2))
    np.testing.assert_allclose(res2.X_warped, res.X_warped, atol=1e-9)
    # the same in the source frame (both sets scaled by the source's s_x)
    s2 = kernel.initial_sigma2((X - mx) / sx, (Y - my) / (10 * sx)) * sx**2
    np.testing.assert_allclose(register(X, Y / 10, SprParams(sigma2_init=s2)).X_warped,
                               register(X, Y / 10).X_warped, atol=1e-9)
    # a warm start far below the residuals (every point an outlier) restarts σ² from the data instead of stalling
    res3 = register(X + 0.5, Y, SprParams(frame="own", sigma2_init=1e-12))
    assert res3.converged and np.abs(res3.X_warped - res.X_warped).max() < 1e-2 * np.abs(Y).max()


def test_robust_normalize_recovers_an_occluded_similarity_copy():
    """30 % of a rotated, scaled, shifted fish is missing: the Sec. 4.5 normalisation blows the rest up to unit
    variance and the missing part gets squeezed; the correspondence-based frame of the second pass undoes that."""
    from leafsystems.registration import shapes

    X = shapes.fish()
    R = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    truth = 2.0 * X @ R.T + [3.0, -1.0]
    plain, robust = [], []
    for seed in range(3):
        Y = truth[shapes.occlude(truth, np.random.default_rng(seed), 0.3)]
        plain.append(np.linalg.norm(register(X, Y, SprParams(frame="own", robust_normalize=False)).X_warped - truth,
                                    axis=1).mean())
        res = register(X, Y, SprParams(frame="own", robust_normalize=True))
        robust.append(np.linalg.norm(res.X_warped - truth, axis=1).mean())
        np.testing.assert_allclose(res.transform(X), res.X_warped, atol=1e-9)  # the rotated frame maps back
        assert np.abs(res.y_rot - np.eye(2)).max() > 1e-3  # ... and is a rotation here: check J through it
        h, Z = 1e-5, X[:4] + 0.05
        J_fd = np.stack([(res.transform(Z + h * e) - res.transform(Z - h * e)) / (2 * h) for e in np.eye(2)], axis=2)
        np.testing.assert_allclose(res.jacobian(Z), J_fd, atol=1e-6)
    assert np.mean(robust) < 0.5 * np.mean(plain)
    # an unoccluded deformed copy: the frame does not move, the gate keeps the first pass
    Y = _warp(X, np.random.default_rng(5), 0.1)
    np.testing.assert_allclose(register(X, Y, SprParams(frame="own")).X_warped,
                               register(X, Y, SprParams(frame="own", robust_normalize=False)).X_warped)


def test_shared_frame_and_visibility_prior_under_occlusion():
    """Half of a deformed fish is missing, in the source's frame (the CHUI protocol).  ``frame="source"`` keeps
    the target from being shifted and rescaled, and the visibility pass keeps the unseen half from following the
    field's extrapolation (without it the shared frame alone is worse than the default)."""
    from leafsystems.registration import shapes

    X = shapes.fish()
    err = {"own": [], "source_no_prior": [], "source": []}
    for seed in range(12):
        rng = np.random.default_rng([19, seed])
        truth = shapes.deform(X, rng, 2.0)
        keep = shapes.occlude(truth, rng, 0.5)
        for name, params in (("own", SprParams(frame="own")), ("source_no_prior", SprParams(gamma=0.0)),
                             ("source", SprParams())):
            res = register(X, truth[keep], params)
            err[name].append(np.linalg.norm(res.X_warped - truth, axis=1).mean())
            if seed == 0:
                np.testing.assert_allclose(res.transform(X), res.X_warped, atol=1e-9)
    m = {k: float(np.mean(v)) for k, v in err.items()}  # measured: own 0.268, no prior 0.427, source 0.179
    assert m["source"] < 0.8 * m["own"] and m["source"] < 0.6 * m["source_no_prior"], m


def test_estimated_outlier_weight_tracks_the_true_fraction():
    rng = np.random.default_rng(14)
    X = _blob(rng, 80, 2)
    truth = _warp(X, rng, 0.1)
    Y = np.vstack([truth + rng.normal(scale=0.02, size=truth.shape), rng.uniform(-3, 3, (160, 2)) + [1.0, 0.5]])
    res = register(X, Y, SprParams(estimate_w=True, robust_normalize=True))
    assert 0.5 < res.w < 0.8  # true outlier fraction 2/3
    fixed = register(X, Y, SprParams(estimate_w=False))
    assert np.linalg.norm(res.X_warped - truth, axis=1).mean() < np.linalg.norm(fixed.X_warped - truth, axis=1).mean()


@pytest.mark.parametrize(
    "X, Y, params, match",
    [
        (np.full((10, 2), np.nan), np.zeros((10, 2)), None, "X contains NaN"),
        (np.ones((10, 2)), np.r_[np.ones((9, 2)), [[np.inf, 0]]], None, "Y contains NaN or inf"),
        (np.zeros((10, 4)), np.zeros((10, 4)), None, "D = 2 or 3"),
        (np.random.default_rng(0).normal(size=(10, 2)), np.zeros((10, 3)), None, "Y must have D = 2"),
        (np.random.default_rng(0).normal(size=(5, 2)), np.zeros((10, 2)), None, "at least k \\+ 1"),
        (np.zeros((0, 2)), np.zeros((10, 2)), None, "X must have at least"),
        (np.random.default_rng(0).normal(size=(10, 2)), np.zeros((0, 2)), None, "Y must have at least 1"),
        (np.ones((10, 3)), np.random.default_rng(0).normal(size=(10, 3)), None, "X: all points are identical"),
        (np.random.default_rng(0).normal(size=(10, 3)), np.ones((10, 3)), None, "Y: all points are identical"),
        (np.zeros(10), np.zeros((10, 2)), None, "2-D array"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(w=1.0), "SprParams.w"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(beta=-1), "SprParams.beta"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(k=0), "SprParams.k"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(solver="x"), "SprParams.solver"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(converge="sigma"), "SprParams.converge"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(sigma2_init=0.0), "sigma2_init"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(frame="target"), "SprParams.frame"),
        (np.random.default_rng(0).normal(size=(10, 2)),) * 2 + (SprParams(gamma=-1.0), "SprParams.gamma"),
        (np.random.default_rng(0).normal(size=(10, 3)), np.ones((10, 3)), SprParams(frame="source"),
         "Y: all points are identical"),
    ],
)
def test_bad_input_raises_value_error(X, Y, params, match):
    with pytest.raises(ValueError, match=match):
        register(X, Y, params)


def test_bad_input_to_result_methods_and_similarity():
    rng = np.random.default_rng(15)
    X = _blob(rng, 30, 2)
    res = register(X, X + 0.1)
    with pytest.raises(ValueError, match="Z must have D = 2"):
        res.transform(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="Z contains NaN"):
        res.jacobian(np.full((1, 2), np.nan))
    with pytest.raises(ValueError, match="X_t must have at least 2"):
        similarity(X, X[:1])
