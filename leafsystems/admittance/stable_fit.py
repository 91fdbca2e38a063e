"""The stable-by-construction GMR fit (beyond the dissertation): zero preloads (3.15) and an LMI on every admittance
(3.16 or the dissipation condition of :mod:`leafsystems.admittance.stability`), optionally inside the sampled-data
small-gain ball of the 1 kHz loop, while minimising the training prediction error; the gates h(w) are unchanged.
The gates may also see named features (e.g. the insertion depth), whose admittance columns are then zero
(``docs/derivations/gating.md``)."""
from __future__ import annotations

import numpy as np

from pydrake.solvers import ClarabelSolver, MathematicalProgram

from leafsystems.admittance.gmr import (_IF_Z, _IV_Z, WRENCH_NAMES, FeedRule, GmrModel, _check_data, _feed_vertices,
                                       embedding, fit_gmr)
from leafsystems.admittance.stability import _gain, _is_diagonal, _loop_gains, sampled_data_check, sampled_gain_disc

__all__ = ["fit_stable_gmr"]


def fit_stable_gmr(W, V, K_P, K_d, *, condition: str = "3.16", feed: FeedRule | None = FeedRule(),
                   n_components: int = 15, random_state: int = 0, reg_covar: float = 1e-6,
                   ridge: float = 1e-8, standardize: bool = False, servo_stiffness=None, period: float = 1e-3,
                   filter_time_constant: float = 5e-3, delay_steps: int = 1,
                   sensor_filter_time_constant: float = 0.0, sampled_margin: float = 0.1,
                   zero_inputs=(), feature_names=()) -> GmrModel:
    """A GMR whose every damper satisfies 3.15 and an LMI by construction (SEDS-like, Khansari-Zadeh & Billard).

    Fits :func:`fit_gmr`, keeps its gates (α^i, μ^i_u, Σ^i_u, hence h(u)), and re-solves all admittances jointly
    (u = w, or u = [w; s] with gate features s; the sums below run over the wrench columns only):

        min_{A^1..A^N}  Σ_n ‖v_n − Σ_i h^i(u_n) A^i w_n‖² + ridge·tr(G)/N ‖(A − A_0) S‖²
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
    W (n, 6) or (n, 6 + k) with ``feature_names``, V (n, 4) : as :func:`fit_gmr`.  K_P, K_d : (6, 6) or (6,) gains
        the certificate is for.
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
    feature_names : k names of gate features, the last k columns of W (:class:`GmrModel`).  Their columns of every
        A^i are exactly zero (they are not unknowns of the SDP) and the preloads are zero as for every fit, so each
        output stays linear in the wrench and the certificate covers any gate weights h(w, s)
        (``docs/derivations/gating.md``); the returned model has :attr:`GmrModel.feature_names` set.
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
    m0 = fit_gmr(W, V, n_components, random_state, reg_covar=reg_covar, feature_names=feature_names)
    k_f = m0.n_features
    if m0.input_dim != 6 + k_f or (m0.output_dim == 6 and feed is not None):
        raise ValueError("fit_stable_gmr needs W (n, 6) (or (n, 6 + k) with k feature_names) and V (n, 4) (or V (n, 6) "
                         "in twist order with feed=None)")
    W, V = _check_data(W, V)
    U, W = W, W[:, :6]  # the gates see U = [w; s]; the dampers act on w
    N, dw, dv = m0.n_components, 6, m0.output_dim
    E = embedding(dv)
    sw = np.maximum(W.std(axis=0), 1e-300) if standardize else np.ones(dw)
    H = m0.weights(U)
    F = (H[:, :, None] * (W / sw)[:, None, :]).reshape(len(W), N * dw)  # v̂ = F θ, θ = stacked (A^i S)ᵀ (N·dw, dv)
    G = F.T @ F
    lam = ridge * np.trace(G) / N
    theta0 = (m0.wrench_admittances * sw).transpose(0, 2, 1).reshape(N * dw, dv)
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
    for col in zero_cols:  # held at zero by the bounds; exactly zero in the model
        theta[col::dw, :] = 0.0
    A = np.zeros((N, dv, 6 + k_f))  # the feature columns stay exactly zero
    A[:, :, :6] = theta.reshape(N, dw, dv).transpose(0, 2, 1) / sw
    du = m0.input_dim
    S_cond = m0.covariances[:, du:, du:] - np.einsum("nij,nkj->nik", m0.admittances, m0.covariances[:, du:, :du])
    return GmrModel.from_dampers(m0.priors, m0.means[:, :du], m0.covariances[:, :du, :du], A, None, S_cond,
                                 feature_names=m0.feature_names)
