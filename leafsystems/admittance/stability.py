"""Theorem 1's stability certificate of a GMR admittance (dissertation Sec. 3.3, Eqs. 3.13–3.17) and the sampled-data
check of the 1 kHz loop.

Conventions and the 6-D embedding of the learned 4-output block are those of :mod:`leafsystems.admittance.gmr`.
Derivations of everything below: ``docs/derivations/theorem1.md``.

Theorem 1 (:func:`lyapunov_check`): with ``V = ½ x̃ᵀ K_I x̃ + ½ ẋᵀ M_x ẋ`` (3.17) and the environment ``w = −K_d ẋ``,

    V̇ = −ẋᵀ [K_P Ā K_d + K_P + K_d] ẋ,   Ā = Σ h^i Â^i,   if every damper preload vanishes and K_I = K_Iᵀ,

so the check reports the printed conditions 3.13–3.16 on the 6-D embedding, the passive environment K_d ⪰ 0 and the
condition the proof really uses, ``sym(K_P Â^{i,k} K_d + K_P + K_d) ≻ 0`` on every vertex ("dissipation").

Printed equations:

- (3.19) as printed leaves the contact wrench out of the dynamics; derivation: docs/derivations/theorem1.md.
- (3.17) calls x the velocity; it is the position.  (3.20) is printed with Ċ_x; it is Ṁ_x − 2C_x that is skew.
- Asymptotic stability, claimed with K_P ⪰ 0 alone, needs strict dissipation (K_P = 0 satisfies 3.13–3.16).
- With diagonal gains on the embedding, 3.16 forces the τ_z and f_z columns of every A^i to zero; dissipation does not.

Beyond the dissertation: (a) :func:`common_lyapunov_search`, an SDP for a common quadratic Lyapunov function of the
closed loop over the dampers' hull and given inertias (Coriolis neglected), run when neither certificate holds;
(b) the stable-by-construction fit (:mod:`leafsystems.admittance.stable_fit`); (c) :func:`sampled_data_check`, the
controller at period T against a stiff velocity servo (stiffness K_s) with its wrench low-pass and d periods of delay:
every frozen-damper loop must have spectral radius < 1, and a common discrete Lyapunov function (arbitrary switching
among the dampers) is searched as well; :func:`sampled_gain_disc` gives the small-gain ball that certifies any
switching.  Theorem 1's K_P, K_I and M play no part in (c): a stiff servo tracks the command whatever they are.

Gate features (``docs/derivations/gating.md``): a model whose gates also see k features (e.g. the insertion depth)
is checked on the vertex dampers of its wrench block, which is valid for any gate weights in the simplex, provided
the feature columns of every A^i and every preload vanish — :func:`lyapunov_check` raises ``ValueError`` otherwise
(:func:`leafsystems.admittance.gmr.gating_violations`).  Which results hold under arbitrary switching of the gates:
every continuous-time certificate ("theorem1", "energy", "sdp" — each a common Lyapunov function of all vertices),
"sampled_small_gain" and a found common discrete LMI; not the frozen-damper spectral radii of "sampled_data" alone.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from pydrake.solvers import ClarabelSolver, MathematicalProgram, ScsSolver, SolverOptions

from leafsystems.admittance.gmr import (FeedRule, GmrModel, TWIST_NAMES, _feed_vertices, _sym, embedded_dampers,
                                       embedding)

__all__ = ["Condition", "SdpResult", "SampledDataResult", "LyapunovReport", "lyapunov_check", "sampled_data_check",
           "sampled_gain_disc", "closed_loop_matrix", "common_lyapunov_search"]


def _min_eig(X) -> np.ndarray:
    return np.linalg.eigvalsh(_sym(X))[..., 0]


def _gain(K, name: str) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape == (6,):
        K = np.diag(K)
    if K.shape != (6, 6):
        raise ValueError(f"{name} must have shape (6, 6) (or (6,) for a diagonal), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"{name} contains NaN or inf")
    return K


@dataclass(frozen=True)
class Condition:
    """One checked condition: ``holds`` and a signed ``margin`` (≥ 0 when it holds; its unit is in ``detail``)."""

    name: str
    holds: bool
    margin: float
    detail: str = ""


@dataclass(frozen=True)
class SdpResult:
    """The common-quadratic-Lyapunov search: ``found`` iff ``t < 0`` in ``A_clᵀP + P A_cl ⪯ t I, I ⪯ P ⪯ κ I``
    (t floored at −1; coordinates of :func:`common_lyapunov_search`, P returned in the original ones)."""

    found: bool
    t: float
    P: np.ndarray | None
    solver: str
    detail: str


@dataclass(frozen=True)
class SampledDataResult:
    """The sampled-data loop: vertex matrices Φ (K, n, n), their spectral radii, and the common discrete LMI.

    State z = [e_k, w̄_k, e_{k−1}, …, (s_k)] (see :func:`sampled_data_check`).  ``pinned`` lists the coordinates of z
    removed as constant (axes no damper commands); Φ and P are on the rest.
    """

    spectral_radii: np.ndarray
    lmi_found: bool
    lmi_t: float
    P: np.ndarray | None
    Phi: np.ndarray = field(repr=False)
    pinned: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    @property
    def max_spectral_radius(self) -> float:
        return float(self.spectral_radii.max())


@dataclass(frozen=True)
class LyapunovReport:
    """What :func:`lyapunov_check` found.

    conditions : name → :class:`Condition`: "3.13", "3.14", "3.15", "3.16" (as printed, on the 6-D embedding),
        "K_d ⪰ 0" (passive environment, the term the printed proof omits), "dissipation" (the strict condition the
        proof needs) and, when a servo was given, "sampled_data" (every frozen-damper sampled loop has spectral
        radius < 1; whether a common discrete Lyapunov function for arbitrary switching was also found is in its
        detail and in ``sampled``) and, for a diagonal K_s, "sampled_small_gain" (every damper in the ball of
        :func:`sampled_gain_disc`: stable under any switching among the dampers; sufficient, not required).
    theorem1 : the printed conditions 3.13–3.16 all hold.
    certificate : "theorem1" (printed conditions + passive environment + strict dissipation), "energy" (V of 3.17
        with the weaker dissipation condition), "sdp" (a common quadratic Lyapunov function), or None.
    stable : a continuous-time certificate exists and, if checked, "sampled_data" holds.
    """

    conditions: dict
    theorem1: bool
    certificate: str | None
    stable: bool
    dampers: np.ndarray = field(repr=False)
    sdp: SdpResult | None = None
    sampled: SampledDataResult | None = None

    def failing(self) -> list[str]:
        """Names of the conditions that do not hold, with their margins, for error messages."""
        return [f"{c.name} (margin {c.margin:.3g}; {c.detail})" for c in self.conditions.values() if not c.holds]


def _minimax_lmi(build, n: int, kappa: float):
    """min t ≥ −1 s.t. build(P, t) ⪰ 0 (symmetric expressions) and I ⪯ P ⪯ κ I. Returns (t, P, solver).

    The floor t ≥ −1 keeps P moderate once a certificate exists (t is homogeneous in P otherwise).  Clarabel first;
    if it reports a numerical failure, Clarabel again with ten times its default static regularisation (1e-7; its
    KKT factorisation can fail on these problems after a round-off-sized change of the data), then SCS.  Callers
    verify the returned P themselves (:func:`_verified`): a solver's "solved" is not taken as a certificate.
    """
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    t = prog.NewContinuousVariables(1, "t")[0]
    # numpy checks the FP status flags after its object-dtype loops; Drake's symbolic arithmetic can leave
    # FE_INVALID set there, which numpy reports as a spurious RuntimeWarning.  No float arithmetic of ours is muted.
    with np.errstate(invalid="ignore"):
        prog.AddPositiveSemidefiniteConstraint(P - np.eye(n))
        prog.AddPositiveSemidefiniteConstraint(kappa * np.eye(n) - P)
        for expr in build(P, t):
            prog.AddPositiveSemidefiniteConstraint(expr)
    prog.AddBoundingBoxConstraint(-1.0, np.inf, t)
    prog.AddLinearCost(t)
    failures = []
    regularised = SolverOptions()
    regularised.SetOption(ClarabelSolver.id(), "static_regularization_constant", 1e-7)
    for solver, options in ((ClarabelSolver(), None), (ClarabelSolver(), regularised), (ScsSolver(), None)):
        res = solver.Solve(prog, None, options)
        if res.is_success():
            return float(res.GetSolution(t)), res.GetSolution(P), solver.solver_id().name()
        failures.append(f"{solver.solver_id().name()}{'' if options is None else ' (regularised)'}: "
                        f"{res.get_solution_result()}")
    return math.inf, None, "; ".join(failures)


def _verified(P, residuals) -> bool:
    """True iff P ≻ 0 and every residual matrix (A_clᵀP + P A_cl, or ΦᵀPΦ − P) is negative definite, in floats."""
    if P is None:
        return False
    P = _sym(P)
    scale = np.linalg.eigvalsh(P)[-1]
    return bool(np.linalg.eigvalsh(P)[0] > 0 and all(np.linalg.eigvalsh(_sym(Q))[-1] < -1e-9 * scale
                                                      for Q in residuals))


def closed_loop_matrix(M, K_P, K_I, K_d, A6) -> np.ndarray:
    """A_cl (12, 12) of ``M ẍ = −K_I x̃ − (K_P A6 K_d + K_P + K_d) ẋ`` (Theorem 1 frozen at one damper), z = [x̃; ẋ]."""
    D = K_P @ A6 @ K_d + K_P + K_d
    M_inv = np.linalg.inv(M)
    return np.block([[np.zeros((6, 6)), np.eye(6)], [-M_inv @ K_I, -M_inv @ D]])


def common_lyapunov_search(dampers, inertias, K_P, K_I, K_d, kappa: float = 1e6) -> SdpResult:
    """(a) A common quadratic Lyapunov function of ``ż = A_cl(M, Â) z`` over every damper and inertia given.

    Parameters
    ----------
    dampers : (K, 6, 6) vertex dampers; inertias : (k, 6, 6) Cartesian inertias (the vertices of the inertia set the
        arm sweeps); K_P, K_I, K_d : (6, 6).  kappa : the bound on P's condition number.

    Solves min t s.t. A_clᵀ P + P A_cl ⪯ t I on every (damper, inertia) pair, I ⪯ P ⪯ κ I.  ``found`` (t < 0)
    certifies the hull of the dampers for every inertia M whose inverse lies in the convex hull of the given M_j⁻¹
    (why the vertices suffice: ``docs/derivations/theorem1.md``).  t ≥ 0 means no common quadratic function with
    cond(P) ≤ κ exists.  The model neglects Coriolis terms (slow motion) and the arm's inertia change along the way.
    """
    K_P, K_I, K_d = _gain(K_P, "K_P"), _gain(K_I, "K_I"), _gain(K_d, "K_d")
    lam, U = np.linalg.eigh(_sym(K_I))
    if lam[0] <= 0:
        raise ValueError("K_I must be symmetric positive definite for the Lyapunov search (condition 3.14)")
    mats = [closed_loop_matrix(M, K_P, K_I, K_d, A) for M in inertias for A in dampers]
    # Energy coordinates of (3.17) for the first inertia, z̃ = [K_I^½ x̃; M^½ ẋ] (there P = I is Theorem 1's V), and
    # time scaled by ω0 = ‖K_I^½ M^-½‖; neither change affects whether a quadratic Lyapunov function exists.
    mu, Um = np.linalg.eigh(inertias[0])
    KI_h = U @ np.diag(np.sqrt(lam)) @ U.T
    M_h = Um @ np.diag(np.sqrt(mu)) @ Um.T
    T_inv = np.block([[KI_h, np.zeros((6, 6))], [np.zeros((6, 6)), M_h]])
    T = np.linalg.inv(T_inv)
    w0 = np.linalg.norm(KI_h @ np.linalg.inv(M_h), 2)
    mats = [T_inv @ A @ T / w0 for A in mats]
    t, P, solver = _minimax_lmi(lambda P, t: [t * np.eye(12) - (A.T @ P + P @ A) for A in mats], 12, kappa)
    found = _verified(P, [] if P is None else [A.T @ P + P @ A for A in mats])
    detail = (f"{len(mats)} vertex systems (dampers × inertias); min t = {t:.3g} with I ⪯ P ⪯ {kappa:g} I "
              f"(energy coordinates, time scaled by ω0 = {w0:.3g} rad/s)")
    return SdpResult(found=found, t=t, P=None if P is None else T_inv.T @ P @ T_inv, solver=solver, detail=detail)


def _sampled_loop(dampers, K_s, T: float, tau: float, d: int, tau_s: float) -> np.ndarray:
    """Φ (K, n, n) of the sampled loop of :func:`sampled_data_check` for each damper (arguments already checked)."""
    sensor = tau_s > 0
    alpha = T / (tau + T)
    beta = T / (tau_s + T)
    d_e = d - int(sensor)  # pure delays of e
    # z = [e_k, w̄_k, e_{k−1}, …, e_{k−d_e}, (s_k)], blocks of 6
    n = 6 * (2 + d_e + int(sensor))
    I6 = np.eye(6)

    def sel(b):  # (6, n) picking block b
        out = np.zeros((6, n))
        out[:, 6 * b:6 * b + 6] = I6
        return out

    def e_lag(j):  # block holding e_{k−j}
        return 0 if j == 0 else 1 + j

    s_blk = 2 + d_e
    w_k = sel(s_blk) if sensor else -K_s @ sel(e_lag(d))
    wbar_next = (1 - alpha) * sel(1) + alpha * w_k
    Phi = []
    for A in dampers:
        F = np.zeros((n, n))
        F[0:6] = sel(0) + T * A @ wbar_next
        F[6:12] = wbar_next
        for j in range(1, d_e + 1):  # shift register
            F[6 * e_lag(j):6 * e_lag(j) + 6] = sel(e_lag(j - 1))
        if sensor:
            F[6 * s_blk:6 * s_blk + 6] = (1 - beta) * sel(s_blk) - beta * K_s @ sel(e_lag(d_e))
        Phi.append(F)
    return np.array(Phi)


@functools.lru_cache(maxsize=32)
def sampled_gain_disc(period: float = 1e-3, filter_time_constant: float = 5e-3, delay_steps: int = 1,
                      sensor_filter_time_constant: float = 0.0, n_freq: int = 4096) -> tuple[float, float]:
    """The disc |g − g0| ≤ r of normalised loop gains that the sampled loop tolerates under arbitrary switching.

    In the coordinates ``ẽ = K_s^½ e`` the loop of :func:`sampled_data_check` is the same scalar loop on every axis,
    closed through the matrix gain ``G = T K_s^½ Â K_s^½`` (for a scalar damper a, G = a·K_s·T).  With
    ``G = g0 I + Δ`` and H_g0(z) the scalar closed-loop map of the loop with g0, the small-gain theorem certifies every
    matrix in the spectral-norm ball ``‖G − g0 I‖₂ ≤ r < 1 / ‖H_g0‖∞``, and any switching or blending among such
    dampers (derivation: ``docs/derivations/theorem1.md``).  The ball is a convex (LMI) constraint on Â, which
    :func:`leafsystems.admittance.stable_fit.fit_stable_gmr` imposes.

    Returns
    -------
    (g0, r): the centre maximising r = 1/‖H_g0‖∞ (grid over g0 in the scalar loop's stable interval, ‖·‖∞ on
    ``n_freq`` frequencies in [0, π]; a grid estimate, so callers keep a margin below r).  T = 1 ms, τ_s = 5 ms,
    d = 2, τ = 0 (the station): g0 ≈ 0.187, r ≈ 0.107 (the stable interval is 0 < g < 0.52).
    """
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period}")
    if not (filter_time_constant >= 0 and sensor_filter_time_constant >= 0):
        raise ValueError("filter_time_constant and sensor_filter_time_constant must be ≥ 0")
    if not (isinstance(delay_steps, (int, np.integer)) and delay_steps >= int(sensor_filter_time_constant > 0)):
        raise ValueError(f"delay_steps must be an integer ≥ 0 (≥ 1 with a sensor filter), got {delay_steps!r}")
    # One axis of the 6-axis loop (K_s = I): Φ(g) = Φ0 + g e_0 cᵀ (e_0: the e row).
    Phi = _sampled_loop(np.array([np.zeros((6, 6)), np.eye(6) / period]), np.eye(6), period, filter_time_constant,
                        int(delay_steps), sensor_filter_time_constant)
    axis0 = np.arange(0, Phi.shape[1], 6)
    Phi0, c = Phi[0][np.ix_(axis0, axis0)], (Phi[1] - Phi[0])[np.ix_(axis0, axis0)][0]
    n = Phi0.shape[0]
    z = np.exp(1j * np.linspace(0.0, np.pi, n_freq))

    def radius(g0: float) -> float:  # 1/‖H_g0‖∞, H(z) = cᵀ (zI − Φn)⁻¹ e_0 by the modes of Φn; 0 if Φn is unstable
        lam, U = np.linalg.eig(Phi0 + g0 * np.outer(np.eye(n)[0], c))
        if np.abs(lam).max() >= 1.0:
            return 0.0
        H = ((c @ U) * np.linalg.solve(U, np.eye(n)[:, 0])) @ (1.0 / (z[None, :] - lam[:, None]))
        return float(1.0 / np.abs(H).max())

    grid = np.linspace(1e-3, 2.0, 400)
    r = np.array([radius(g) for g in grid])
    k = int(r.argmax())
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 41)
    r_fine = np.array([radius(g) for g in fine])
    best = (float(fine[r_fine.argmax()]), float(r_fine.max()))
    if best[1] == 0.0:
        raise ValueError("the sampled loop is unstable for every scalar gain")
    return best


def sampled_data_check(dampers, servo_stiffness, period: float = 1e-3, filter_time_constant: float = 5e-3,
                       delay_steps: int = 1, kappa: float = 1e6,
                       sensor_filter_time_constant: float = 0.0, search_lmi: bool = True) -> SampledDataResult:
    """The sampled-data loop: the controller at period T against a stiff velocity servo and a rigid contact.

    Model (per vertex damper Â, (6, 6) twist [ω; v] ← wrench [τ; f]): the servo tracks the commanded twist exactly
    over each period, the environment is rigid, so the contact wrench is carried by the servo spring, ``−K_s e`` with
    e the commanded-minus-allowed pose (rotation vector, translation).  The controller reads ``w_k = −K_s e_{k−d}``
    (d periods of delay), low-passes it, ``w̄_{k+1} = w̄_k + α (w_k − w̄_k)`` with ``α = T/(τ + T)``, and holds
    ``ẋ_c = Â w̄_{k+1}`` until the next sample: ``e_{k+1} = e_k + T ẋ_c``.  Preloads only shift the fixed point.
    With ``sensor_filter_time_constant`` τ_s > 0 the last of the d delays is a sampled sensor that low-passes too:
    ``w_k = s_k``, ``s_{k+1} = s_k + β (−K_s e_{k−d+1} − s_k)``, β = T/(τ_s + T) (d ≥ 1) — the station's
    :class:`leafsystems.sensing.ft_sensor.FtSensor` in front of the controller.

    Parameters
    ----------
    dampers : (K, 6, 6) vertex dampers (:func:`embedded_dampers`).
    servo_stiffness : (6, 6) or (6,) K_s in [rot; trans] order (N·m/rad, N/m).
    period : T (s); filter_time_constant : τ (s) of the controller's filter, 0 for none.
    delay_steps : d ≥ 0.  d = 1 is a servo and a controller updating at the same instants, each reading the other's
        state (the Drake diagram of ``tests/test_stability.py``); a sampled F/T sensor between them makes d = 2.
        Stability limits of a·K_s·T for a scalar damper a, by d, τ and τ_s: ``docs/derivations/theorem1.md``.
    sensor_filter_time_constant : τ_s (s), 0 for a pure delay.

    Returns
    -------
    SampledDataResult with the spectral radius of each vertex matrix Φ (necessary: every frozen damper must be
    stable) and ``lmi_found``: a common P with ``Φᵀ P Φ − P ≺ 0`` on every vertex, verified in floating point after
    the solve (sufficient for any switching among the vertices, since Φ is affine in Â and Φ ↦ Φᵀ P Φ is convex).
    Near-neutral loops (ρ close to 1 with strong non-normality) need cond(P) ≳ 1e5, where the solvers can fail:
    then ``lmi_found`` is False although every ρ < 1.  State coordinates that no damper ever changes (zero rows, e.g.
    ω_z) are constant inputs to the rest and are removed first (``pinned``).  :func:`lyapunov_check` passes the feed
    at its slope only: the saturated branch of the feed commands exactly v_z = 0, which closes no loop on z (the z
    deflection stays where it is) — the continuous-time sector vertex a = 0 has no sampled-data counterpart.
    ``search_lmi=False`` skips the LMI (``lmi_found`` False, ``lmi_t`` NaN), e.g. when the small-gain ball of
    :func:`sampled_gain_disc` already certifies switching.
    """
    dampers = np.asarray(dampers, float)
    if dampers.ndim != 3 or dampers.shape[1:] != (6, 6):
        raise ValueError(f"dampers must have shape (K, 6, 6), got {dampers.shape}")
    K_s = _gain(servo_stiffness, "servo_stiffness")
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period}")
    if not filter_time_constant >= 0:
        raise ValueError(f"filter_time_constant must be ≥ 0, got {filter_time_constant}")
    if not sensor_filter_time_constant >= 0:
        raise ValueError(f"sensor_filter_time_constant must be ≥ 0, got {sensor_filter_time_constant}")
    if not (isinstance(delay_steps, (int, np.integer)) and delay_steps >= 0):
        raise ValueError(f"delay_steps must be an integer ≥ 0, got {delay_steps!r}")
    sensor = sensor_filter_time_constant > 0
    if sensor and delay_steps < 1:
        raise ValueError("a sampled sensor filter is one of the delay steps: delay_steps must be ≥ 1")
    d_e = int(delay_steps) - int(sensor)  # pure delays of e
    Phi = _sampled_loop(dampers, K_s, period, filter_time_constant, int(delay_steps), sensor_filter_time_constant)
    n = Phi.shape[1]
    # Axes the controller never commands (a zero row in every damper, e.g. ω_z) keep e constant: such a coordinate is
    # a constant input to the rest of the loop (it moves the fixed point only) and is removed before the test.
    unit = np.eye(n)
    keep = np.array([not np.all(Phi[:, s, :] == unit[s]) for s in range(n)])
    Phi = Phi[:, keep][:, :, keep]
    rho = np.abs(np.linalg.eigvals(Phi)).max(axis=1)
    pinned = np.flatnonzero(~keep)
    if rho.max() >= 1.0 or not search_lmi:
        return SampledDataResult(spectral_radii=rho, lmi_found=False, lmi_t=math.inf if search_lmi else math.nan,
                                 P=None, Phi=Phi, pinned=pinned)
    # Coordinates in which the mean vertex is a Euclidean contraction: R from its discrete Lyapunov matrix
    # (Φ̄ᵀ P0 Φ̄ − P0 + I = 0, P0 = RᵀR).  The search then starts near P = I whatever the units of e and w̄.
    # First the units: w̄ per axis in units of K_s·e (so w̄ ≈ −e on a stiff axis).
    ks = np.abs(np.diag(K_s)).copy()
    ks[ks == 0] = 1.0
    S_inv = np.diag(1.0 / np.r_[np.ones(6), ks, np.ones(6 * d_e), ks if sensor else np.zeros(0)][keep])
    S = np.linalg.inv(S_inv)
    Phi_u = np.array([S_inv @ F @ S for F in Phi])
    P0 = solve_discrete_lyapunov(Phi_u.mean(axis=0).T, np.eye(Phi.shape[1]))
    try:
        R = np.linalg.cholesky(_sym(P0)).T @ S_inv
    except np.linalg.LinAlgError:  # the mean vertex itself is not stable: no common P exists either
        return SampledDataResult(spectral_radii=rho, lmi_found=False, lmi_t=math.inf, P=None, Phi=Phi, pinned=pinned)
    R_inv = np.linalg.inv(R)
    Phi_b = [R @ F @ R_inv for F in Phi]
    n_r = Phi.shape[1]
    t, P, solver = _minimax_lmi(lambda P, t: [t * np.eye(n_r) + P - F.T @ P @ F for F in Phi_b], n_r, kappa)
    found = _verified(P, [] if P is None else [F.T @ P @ F - P for F in Phi_b])
    if P is not None:
        P = R.T @ P @ R
    return SampledDataResult(spectral_radii=rho, lmi_found=found, lmi_t=t, P=P, Phi=Phi, pinned=pinned)


def lyapunov_check(m: GmrModel, K_P, K_I, K_d, *, feed: FeedRule | None = FeedRule(), inertia=None,
                   servo_stiffness=None, period: float = 1e-3, filter_time_constant: float = 5e-3,
                   delay_steps: int = 1, sensor_filter_time_constant: float = 0.0, rtol: float = 1e-8,
                   preload_tol: float = 1e-9, kappa: float = 1e6, feature_tol: float = 1e-9) -> LyapunovReport:
    """Theorem 1 (3.13–3.16) on the 6-D embedding, the corrected conditions, and the certificates beyond it.

    Parameters
    ----------
    m : a model with 6 wrench inputs (optionally followed by gate features, see the module docs) and 4
        (:data:`OUTPUT_NAMES`) or 6 (:data:`TWIST_NAMES`) outputs.
    K_P, K_I : (6, 6) or (6,) inner-loop gains on the twist [ω; v] (Theorem 1's τ_v = K_P(ẋ_c − ẋ) − K_I x).
    K_d : (6, 6) or (6,) environment damping, w = −K_d ẋ (wrench on the peg, [τ; f] ← [ω; v]).
    feed : the Sec. 3.4 feed rule included in the embedding (None for a 6-output model or no feed).
    inertia : (6, 6) Cartesian inertia or (k, 6, 6) inertias spanning the workspace, for the SDP search (a); without
        it the SDP is not run.
    servo_stiffness : (6, 6) or (6,) K_s for the sampled-data check (c) with ``period``, ``filter_time_constant``,
        ``delay_steps``, ``sensor_filter_time_constant`` (see :func:`sampled_data_check`); without it the check is
        not run.
    rtol : a semidefinite condition holds if its margin ≥ −rtol · (scale of the matrices); a definite one needs
        margin > rtol · scale.  preload_tol : 3.15 holds if every ‖b^i‖ ≤ preload_tol (m/s, rad/s).
    feature_tol : for a model with gate features, the tolerance of "feature columns zero"
        (:func:`leafsystems.admittance.gmr.gating_violations`).

    Returns
    -------
    LyapunovReport; margins are minimum eigenvalues of symmetric parts (units of the matrix), for 3.15 −max‖b^i‖.

    Raises
    ------
    ValueError for a model with gate features whose feature columns or preloads do not vanish (the certificate does
    not cover it; the message names the failing condition).
    """
    K_P, K_I, K_d = _gain(K_P, "K_P"), _gain(K_I, "K_I"), _gain(K_d, "K_d")
    dampers = embedded_dampers(m, feed, feature_tol=feature_tol, preload_tol=preload_tol)
    n_feed = len(_feed_vertices(feed))
    nP, nI, nd = (np.linalg.norm(K, 2) for K in (K_P, K_I, K_d))
    nA = max(np.linalg.norm(dampers, 2, axis=(1, 2)).max(), 1e-300)
    C = {}

    mP = float(_min_eig(K_P))
    C["3.13"] = Condition("3.13", bool(mP >= -rtol * nP), mP, "K_P ⪰ 0: λmin(sym K_P)")
    skew = np.linalg.norm(K_I - K_I.T, 2) / 2
    mI = float(_min_eig(K_I)) if skew <= rtol * nI else -float(skew)
    C["3.14"] = Condition("3.14", bool(mI > rtol * nI), mI,
                          "K_I ≻ 0: λmin(K_I)" if skew <= rtol * nI else "K_I is not symmetric: −‖skew(K_I)‖₂")
    b = np.linalg.norm(m.preloads, axis=1)
    worst = int(b.argmax())
    fp = "" if feed is None or feed.speed == 0 else (f"; the feed's constant preload {feed.speed:g} m/s on v_z only "
                                                     f"shifts the equilibrium")
    C["3.15"] = Condition("3.15", bool(b.max() <= preload_tol), -float(b.max()),
                          f"μ̄_ẋ ≡ 0: −max_i ‖μ^i_ẋ − A^i μ^i_w‖ (worst damper {worst}){fp}")
    S16 = _min_eig(K_P @ dampers @ K_d)
    k16 = int(S16.argmin())
    C["3.16"] = Condition("3.16", bool(S16.min() >= -rtol * nP * nA * nd), float(S16.min()),
                          f"K_P A^i K_d ⪰ 0 on the 6-D embedding: min λmin(sym) (worst damper {k16 // n_feed})")
    md = float(_min_eig(K_d))
    C["K_d ⪰ 0"] = Condition("K_d ⪰ 0", bool(md >= -rtol * nd), md, "passive environment: λmin(sym K_d)")
    Sdis = _min_eig(K_P @ dampers @ K_d + K_P + K_d)
    kdis = int(Sdis.argmin())
    scale = nP * nA * nd + nP + nd
    C["dissipation"] = Condition(
        "dissipation", bool(Sdis.min() > rtol * scale), float(Sdis.min()),
        f"sym(K_P Â K_d + K_P + K_d) ≻ 0 on every vertex: min λmin (worst damper {kdis // n_feed})")

    theorem1 = all(C[k].holds for k in ("3.13", "3.14", "3.15", "3.16"))
    base = C["3.14"].holds and C["3.15"].holds
    certificate, sdp = None, None
    if base and C["dissipation"].holds:
        certificate = "theorem1" if theorem1 and C["K_d ⪰ 0"].holds else "energy"
    elif base and inertia is not None:
        M = np.asarray(inertia, float)
        M = M[None] if M.ndim == 2 else M
        if M.ndim != 3 or M.shape[1:] != (6, 6) or not np.all(np.isfinite(M)):
            raise ValueError(f"inertia must be a finite (6, 6) or (k, 6, 6) array, got shape {M.shape}")
        if np.any(_min_eig(M) <= 0) or not np.allclose(M, _sym(M)):
            raise ValueError("inertia must be symmetric positive definite")
        sdp = common_lyapunov_search(dampers, M, K_P, K_I, K_d, kappa)
        certificate = "sdp" if sdp.found else None

    sampled = None
    if servo_stiffness is not None:
        K_s = _gain(servo_stiffness, "servo_stiffness")
        ball = False
        if _is_diagonal(K_s) and np.all(np.diag(K_s) > 0):
            g0, r = sampled_gain_disc(period, filter_time_constant, delay_steps, sensor_filter_time_constant)
            axes = np.flatnonzero(embedding(m.output_dim).any(axis=1))
            A6 = np.einsum("ij,njk->nik", embedding(m.output_dim), m.wrench_admittances)
            dev = np.linalg.norm(_loop_gains(A6, K_s, period, axes) - g0 * np.eye(axes.size), 2, axis=(1, 2))
            ball = bool(dev.max() < r)
            C["sampled_small_gain"] = Condition(
                "sampled_small_gain", ball, float(1.0 - dev.max() / r),
                f"every damper in the small-gain ball ‖T K_s^½ Â K_s^½ − {g0:.3g} I‖₂ < r = {r:.3g} on the commanded "
                f"axes {[TWIST_NAMES[a] for a in axes]}: 1 − max ‖·‖/r (worst damper {int(dev.argmax())}); "
                f"sufficient for any switching among the dampers (sampled_gain_disc), not required for `stable`")
        sampled = sampled_data_check(dampers[n_feed - 1::n_feed], K_s, period, filter_time_constant,
                                     delay_steps, kappa, sensor_filter_time_constant, search_lmi=not ball)
        rho = sampled.max_spectral_radius
        lmi = ("not searched (the small-gain ball certifies it)" if ball else
               f"{'found' if sampled.lmi_found else 'not found'} (t = {sampled.lmi_t:.3g})")
        C["sampled_data"] = Condition(
            "sampled_data", bool(rho < 1.0), 1.0 - rho,
            f"T = {period:g} s, τ = {filter_time_constant:g} s, d = {delay_steps}, τ_s = "
            f"{sensor_filter_time_constant:g} s: 1 − max spectral radius of the "
            f"frozen-damper loops (ρ = {rho:.4g}); a common discrete Lyapunov function for arbitrary switching {lmi}")
    stable = certificate is not None and (sampled is None or C["sampled_data"].holds)
    return LyapunovReport(conditions=C, theorem1=theorem1, certificate=certificate, stable=stable, dampers=dampers,
                          sdp=sdp, sampled=sampled)


# ------------------------------------------------------------------------------------------------------------------
# (b) Stable by construction
# ------------------------------------------------------------------------------------------------------------------
def _loop_gains(admittances6, K_s, period: float, axes) -> np.ndarray:
    """G^i = T K_s^½ Â^i K_s^½ on the given twist axes (principal block): (N, k, k); K_s diagonal (6, 6)."""
    kh = np.sqrt(np.diag(K_s))[axes]
    return period * kh[:, None] * np.asarray(admittances6)[:, axes][:, :, axes] * kh[None, :]



def _is_diagonal(K) -> bool:
    return bool(np.all(K == np.diag(np.diag(K))))
