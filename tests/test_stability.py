"""Stability verification of the learned admittance (Theorem 1, Sec. 3.3, and the certificates beyond it).

Planted models with known margins; the closed loop of Theorem 1 simulated (Cartesian manipulator with a
configuration-dependent inertia and its Coriolis terms, damped environment acting on the robot, feed rule on v_z);
the SDP search; the sampled-data loop against closed-form characteristic polynomials.
"""
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from leafsystems.admittance.gmr import FeedRule, GmrModel, embedded_dampers, embedding
from leafsystems.admittance.stability import (_sampled_loop, closed_loop_matrix, common_lyapunov_search, lyapunov_check, sampled_data_check, sampled_gain_disc)
from leafsystems.admittance.controller import GmrAdmittanceController

ACT = [0, 1, 3, 4]  # the twist axes [ω_x, ω_y, v_x, v_y] the 4-output block commands
M0 = np.diag([0.02, 0.02, 0.02, 2.0, 2.0, 2.0])
K_P = np.diag([0.5, 0.5, 0.5, 40.0, 40.0, 40.0])
K_I = np.diag([2.0, 2.0, 2.0, 400.0, 400.0, 400.0])
K_D = np.diag([0.2, 0.2, 0.2, 30.0, 30.0, 30.0])
W_SCALE = np.r_[0.1, 0.1, 0.1, 3.0, 3.0, 3.0]  # wrenches seen at |v| ~ 0.1 m/s, |ω| ~ 0.5 rad/s


def planted(rng, X_act, preloads=None):
    """A 4-output model whose 6-D dampers satisfy K_P Â^i K_d = X^i on the active axes (zero elsewhere)."""
    n = len(X_act)
    A = np.zeros((n, 4, 6))
    for i, Xa in enumerate(X_act):
        X = np.zeros((6, 6))
        X[np.ix_(ACT, ACT)] = Xa
        A[i] = embedding(4).T @ np.linalg.solve(K_P, X) @ np.linalg.inv(K_D)
    L = rng.normal(size=(n, 6, 6)) * W_SCALE[None, :, None]
    S_w = L @ L.transpose(0, 2, 1) + np.diag(W_SCALE**2)
    return GmrModel.from_dampers(np.full(n, 1 / n), rng.normal(size=(n, 6)) * W_SCALE, S_w, A, preloads)


def psd_block(rng, eigs):
    """sym part with the given eigenvalues, plus a random skew part (energy-neutral)."""
    Q = np.linalg.qr(rng.normal(size=(4, 4)))[0]
    G = rng.normal(size=(4, 4))
    return Q @ np.diag(eigs) @ Q.T + (G - G.T)


def test_planted_stable_models_pass_every_condition():
    rng = np.random.default_rng(0)
    for _ in range(10):
        m = planted(rng, [psd_block(rng, rng.uniform(0.1, 5.0, 4)) for _ in range(4)])
        rep = lyapunov_check(m, K_P, K_I, K_D)
        assert rep.theorem1 and rep.stable and rep.certificate == "theorem1", rep.failing()
        assert all(c.holds for c in rep.conditions.values())
        np.testing.assert_allclose(rep.conditions["3.16"].margin, 0.0, atol=1e-9)  # ω_z row: a zero eigenvalue
        np.testing.assert_allclose(rep.conditions["3.14"].margin, 2.0)
        np.testing.assert_allclose(rep.conditions["3.13"].margin, 0.5)


def test_violations_fail_the_right_condition_with_the_right_margin():
    rng = np.random.default_rng(1)
    good = [psd_block(rng, [1.0, 2.0, 3.0, 4.0]) for _ in range(3)]
    # an energy-injecting damper: sym(K_P A K_d) has eigenvalue −0.3
    rep = lyapunov_check(planted(rng, good + [psd_block(rng, [-0.3, 1.0, 2.0, 3.0])]), K_P, K_I, K_D)
    assert not rep.conditions["3.16"].holds and not rep.theorem1
    np.testing.assert_allclose(rep.conditions["3.16"].margin, -0.3, rtol=1e-9)
    assert "worst damper 3" in rep.conditions["3.16"].detail
    assert all(rep.conditions[k].holds for k in ("3.13", "3.14", "3.15", "K_d ⪰ 0", "dissipation"))
    assert rep.stable and rep.certificate == "energy"  # K_P + K_d more than absorb it: the corrected proof holds
    # a preload: μ̄ ≠ 0
    b = np.zeros((4, 4))
    b[2] = [0.0, 0.002, 0.0, 0.0]
    rep = lyapunov_check(planted(rng, good + [good[0]], preloads=b), K_P, K_I, K_D)
    assert not rep.conditions["3.15"].holds and not rep.stable and rep.certificate is None
    np.testing.assert_allclose(rep.conditions["3.15"].margin, -0.002, rtol=1e-9)
    assert "worst damper 2" in rep.conditions["3.15"].detail
    assert [k for k, c in rep.conditions.items() if not c.holds] == ["3.15"]
    # K_I not positive definite, and not symmetric
    m = planted(rng, good)
    K_I_bad = K_I.copy()
    K_I_bad[4, 4] = -0.5
    rep = lyapunov_check(m, K_P, K_I_bad, K_D)
    assert not rep.conditions["3.14"].holds and not rep.stable
    np.testing.assert_allclose(rep.conditions["3.14"].margin, -0.5)
    K_I_skew = K_I.copy()
    K_I_skew[0, 1] = 1.0
    rep = lyapunov_check(m, K_P, K_I_skew, K_D)
    np.testing.assert_allclose(rep.conditions["3.14"].margin, -0.5)  # −‖skew‖₂ = −1/2
    # K_P indefinite
    K_P_bad = K_P.copy()
    K_P_bad[3, 3] = -1.0
    np.testing.assert_allclose(lyapunov_check(m, K_P_bad, K_I, K_D).conditions["3.13"].margin, -1.0)


def test_dissipation_margin_is_the_minimum_over_the_hull():
    """Second computation: random points of the hull (gates h and feed slope σ) never go below the vertex margin."""
    rng = np.random.default_rng(2)
    m = planted(rng, [psd_block(rng, [-3.0, 1.0, 2.0, 3.0]), psd_block(rng, [0.5, 1.0, 2.0, 3.0])])
    rep = lyapunov_check(m, K_P, K_I, K_D)
    A6 = np.einsum("ij,njk->nik", embedding(4), m.admittances)
    Ez = np.zeros((6, 6))
    Ez[5, 5] = FeedRule().admittance
    vals = []
    for _ in range(2000):
        h = rng.dirichlet(np.ones(2))
        A = np.einsum("n,nij->ij", h, A6) + rng.uniform() * Ez
        vals.append(np.linalg.eigvalsh(0.5 * ((X := K_P @ A @ K_D + K_P + K_D) + X.T))[0])
    assert min(vals) >= rep.conditions["dissipation"].margin - 1e-12
    assert min(vals) <= rep.conditions["dissipation"].margin + 0.05 * abs(rep.conditions["dissipation"].margin)


class Arm:
    """Cartesian manipulator ``M(x) ẍ + C(x, ẋ) ẋ + G(x) = τ + w`` with ``M(x) = M0 + Σ_k sin(x_k) B_k``.

    C from the Christoffel symbols of M: ``C ẋ = Ṁ ẋ − ½ [ẋᵀ ∂_i M ẋ]_i``, so Ṁ − 2C is skew (3.20).
    """

    def __init__(self, rng, coupling=0.1):
        R = rng.normal(size=(6, 6, 6))
        R = R + R.transpose(0, 2, 1)
        R /= np.linalg.norm(R, 2, axis=(1, 2))[:, None, None]
        s = np.sqrt(np.diag(M0))
        self.B = coupling * R * np.outer(s, s)  # Σ_k |B_k| ≤ 6·coupling·M0 scale: M(x) stays positive definite
        self.g = rng.normal(size=6)

    def M(self, x):
        return M0 + np.einsum("nk,kij->nij", np.sin(x), self.B)

    def C_times_v(self, x, v):
        dM = np.cos(x)[:, :, None, None] * self.B  # (n, k, i, j) = ∂M_ij/∂x_k
        M_dot = np.einsum("nkij,nk->nij", dM, v)
        return np.einsum("nij,nj->ni", M_dot, v) - 0.5 * np.einsum("nj,nijk,nk->ni", v, dM, v)

    def G(self, x):
        return self.g + 0.5 * np.sin(x)


def simulate(m, arm, K_P, K_I, K_d, x0, v0, feed, t_end=1.5, dt=2e-3, P=None):
    """RK4 of Theorem 1's closed loop for a batch of initial states; returns V at every step, (steps, n).

    V is (3.17), or ``zᵀ P z`` with z = [x̃; ẋ] when P (12, 12) is given.
    """
    E = embedding(4)
    p = np.zeros(6) if feed is None else feed.speed * np.eye(6)[5]
    x_star = np.linalg.solve(K_I, K_P @ p)  # the feed preload moves the equilibrium (module docs of gmr)

    def rhs(x, v):
        w = -v @ K_d.T  # the environment's wrench on the peg
        xc = m.predict(w) @ E.T
        if feed is not None:
            xc[:, 5] = feed(w[:, 5])
        tau = (xc - v) @ K_P.T - x @ K_I.T + arm.G(x)
        return v, np.linalg.solve(arm.M(x), (tau - arm.C_times_v(x, v) - arm.G(x) + w)[..., None])[..., 0]

    def V(x, v):
        xt = x - x_star
        if P is not None:
            z = np.hstack([xt, v])
            return np.einsum("ni,ij,nj->n", z, P, z)
        return 0.5 * np.einsum("ni,ij,nj->n", xt, K_I, xt) + 0.5 * np.einsum("ni,nij,nj->n", v, arm.M(x), v)

    x, v = x0 + x_star, v0
    out = [V(x, v)]
    for _ in range(int(round(t_end / dt))):
        k1 = rhs(x, v)
        k2 = rhs(x + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1])
        k3 = rhs(x + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1])
        k4 = rhs(x + dt * k3[0], v + dt * k3[1])
        x = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append(V(x, v))
    return np.array(out)


def initial_states(rng, n):
    return (rng.normal(size=(n, 6)) * np.r_[0.3, 0.3, 0.3, 0.02, 0.02, 0.02],
            rng.normal(size=(n, 6)) * np.r_[0.5, 0.5, 0.5, 0.1, 0.1, 0.1])


def test_lyapunov_function_never_increases_for_a_certified_model():
    rng = np.random.default_rng(3)
    arm = Arm(rng)
    m = planted(rng, [psd_block(rng, rng.uniform(0.2, 5.0, 4)) for _ in range(5)])
    assert lyapunov_check(m, K_P, K_I, K_D).certificate == "theorem1"
    x0, v0 = initial_states(rng, 40)
    V = simulate(m, arm, K_P, K_I, K_D, x0, v0, FeedRule())
    dV = np.diff(V, axis=0)
    assert np.all(dV <= 1e-9 * V[0]), dV.max()
    assert np.all(V[-1] < 0.3 * V[0]), (V[-1] / V[0]).max()  # and it decays (slowest: overdamped rotation)
    # The weights really vary along the trajectories (otherwise this would test one damper only).
    assert np.ptp(m.weights(-v0 @ K_D.T), axis=0).max() > 0.5


def test_lyapunov_function_grows_for_a_planted_violating_model():
    rng = np.random.default_rng(4)
    arm = Arm(rng)
    bad = np.diag([-1.0, -1.0, -85.0, -85.0])  # net damping −0.3 N·m·s/rad and −15 N·s/m: energy injection
    m = planted(rng, [bad + 0.1 * psd_block(rng, [1.0, 1.0, 1.0, 1.0]) for _ in range(2)])
    rep = lyapunov_check(m, K_P, K_I, K_D, inertia=M0)
    assert not rep.conditions["3.16"].holds and not rep.conditions["dissipation"].holds
    assert not rep.stable and rep.sdp is not None and not rep.sdp.found
    x0, v0 = initial_states(rng, 20)
    V = simulate(m, arm, K_P, K_I, K_D, x0, v0, FeedRule(), t_end=0.6)
    assert np.all(V[-1] > 20 * V[0]), (V[-1] / V[0]).min()


def test_printed_theorem_claims_too_much_without_strict_dissipation():
    """K_P = 0, K_d = 0 satisfies 3.13–3.16, but the loop is the undamped oscillator M ẍ = −K_I x: V is conserved."""
    rng = np.random.default_rng(5)
    m = planted(rng, [psd_block(rng, [1.0, 1.0, 1.0, 1.0])])
    zero = np.zeros((6, 6))
    rep = lyapunov_check(m, zero, K_I, zero, feed=None)
    assert rep.theorem1 and not rep.conditions["dissipation"].holds and not rep.stable
    x0, v0 = initial_states(rng, 5)
    V = simulate(m, Arm(rng), zero, K_I, zero, x0, v0, None, t_end=1.0)
    np.testing.assert_allclose(V[-1], V[0], rtol=1e-5)  # no decay: not asymptotically stable


def test_sdp_finds_a_certificate_iff_the_frozen_loop_is_hurwitz():
    rng = np.random.default_rng(6)
    seen = {True: 0, False: 0}
    for _ in range(40):
        Xa = rng.normal(size=(4, 4)) * np.sqrt(np.outer(np.diag(K_P + K_D)[ACT], np.diag(K_P + K_D)[ACT]))
        m = planted(rng, [Xa])
        A6 = embedded_dampers(m, feed=None)
        Acl = closed_loop_matrix(M0, K_P, K_I, K_D, A6[0])
        re = np.linalg.eigvals(Acl).real.max()
        if abs(re) < 0.5:  # too close to marginal for a bounded-condition P: not a clean case
            continue
        res = common_lyapunov_search(A6, M0[None], K_P, K_I, K_D)
        assert res.found == (re < 0), (re, res.t)
        seen[re < 0] += 1
        if res.found:  # verify the certificate independently, in the original coordinates
            assert np.linalg.eigvalsh(res.P)[0] > 0
            assert np.linalg.eigvalsh(Acl.T @ res.P + res.P @ Acl)[-1] < 0
    assert seen[True] >= 3 and seen[False] >= 3


def test_sdp_certifies_what_theorem1_cannot():
    rng = np.random.default_rng(7)
    # Strong skew coupling with an indefinite symmetric part beyond K_P + K_d: dissipation fails, the loop is stable.
    Xa = np.zeros((4, 4))
    Xa[2, 3], Xa[3, 2] = 300.0, -100.0  # v_x ← f_y, v_y ← −f_x: mostly gyroscopic, sym part ±100 > K_P + K_d = 70
    Xa[0, 1], Xa[1, 0] = 3.0, -2.0
    m = planted(rng, [Xa, Xa + np.diag([0.1, 0.1, 1.0, 1.0])])
    inertias = np.array([M0, 1.3 * M0])
    rep = lyapunov_check(m, K_P, K_I, K_D, inertia=inertias)
    assert not rep.conditions["3.16"].holds and not rep.conditions["dissipation"].holds
    assert rep.certificate == "sdp" and rep.stable, rep.sdp
    for M in inertias:
        for A in rep.dampers:
            Acl = closed_loop_matrix(M, K_P, K_I, K_D, A)
            assert np.linalg.eigvalsh(Acl.T @ rep.sdp.P + rep.sdp.P @ Acl)[-1] < 0
    # Along trajectories of the nonlinear loop (state-dependent gates, feed) with the inertia M0 of the certificate,
    # zᵀPz never increases, while Theorem 1's energy V does.
    x0, v0 = initial_states(rng, 20)
    arm = Arm(rng, coupling=0.0)
    VP = simulate(m, arm, K_P, K_I, K_D, x0, v0, FeedRule(), t_end=1.0, P=rep.sdp.P)
    assert np.all(np.diff(VP, axis=0) <= 1e-9 * VP[0]) and np.all(VP[-1] < VP[0])
    V = simulate(m, arm, K_P, K_I, K_D, x0, v0, FeedRule(), t_end=1.0)
    assert np.diff(V, axis=0).max() > 0


def _scalar(g, tau, d, T=1e-3, K=1e4):
    A = np.zeros((1, 6, 6))
    A[0, 3, 3] = g / (K * T)  # v_x ← f_x, loop gain a·K·T = g
    return sampled_data_check(A, np.r_[1.0, 1.0, 1.0, K, K, K], T, tau, d)


def test_sampled_data_spectral_radius_matches_the_characteristic_polynomial():
    T = 1e-3
    for tau in (0.0, 2e-3, 5e-3):
        alpha = T / (tau + T)
        for g in (0.1, 0.4, 0.9, 1.5, 1.99, 2.2, 3.0):
            # d = 0: (z − 1)(z − (1 − α)) = −α g z;  d = 1: (z − 1)(z − (1 − α)) = −α g
            polys = {0: [1, -(2 - alpha - alpha * g), 1 - alpha], 1: [1, -(2 - alpha), 1 - alpha + alpha * g]}
            for d, poly in polys.items():
                r = _scalar(g, tau, d)
                rho = max(np.abs(np.roots(poly)).max(), 1 - alpha)  # the other five filter states decay at 1 − α
                np.testing.assert_allclose(r.max_spectral_radius, rho, rtol=1e-9)
                if abs(rho - 1) > 0.02:
                    assert r.lmi_found == (rho < 1), (tau, g, d, rho, r.lmi_t)
    # no filter, no delay: the classic |1 − a K T| < 2 bound
    assert _scalar(1.9, 0.0, 0).lmi_found and not _scalar(2.1, 0.0, 0).lmi_found


def test_sampled_data_lmi_certificate_and_report():
    rng = np.random.default_rng(8)
    m = planted(rng, [psd_block(rng, rng.uniform(0.5, 5.0, 4)) for _ in range(4)])
    soft, stiff = np.r_[5.0, 5.0, 5.0, 2e4, 2e4, 2e4], np.r_[5e4, 5e4, 5e4, 2e8, 2e8, 2e8]
    rep = lyapunov_check(m, K_P, K_I, K_D, servo_stiffness=soft)
    c = rep.conditions["sampled_data"]
    assert c.holds and rep.stable and 0 < c.margin < 1
    assert list(rep.sampled.pinned) == [2]  # e_ωz: no damper commands ω_z
    # Without the filter the loop is far from neutral and a common P for arbitrary switching exists (the loop
    # lyapunov_check builds: the feed at its slope, d = 1):
    S = sampled_data_check(embedded_dampers(m, FeedRule())[1::2], soft, filter_time_constant=0.0, delay_steps=1)
    assert S.lmi_found and len(S.Phi) == 4
    for F in S.Phi:  # the switching certificate, checked independently
        assert np.linalg.eigvalsh(F.T @ S.P @ F - S.P)[-1] < 0
    rep = lyapunov_check(m, K_P, K_I, K_D, servo_stiffness=stiff)
    assert not rep.conditions["sampled_data"].holds and not rep.stable
    assert rep.sampled.max_spectral_radius > 1 and rep.conditions["sampled_data"].margin < 0


class _StiffServo(LeafSystem):
    """The sampled-data model in Drake: e ← e + T·twist each period; output the spring's wrench w = −K_s e."""

    def __init__(self, K_s, period):
        super().__init__()
        self._K_s = np.diag(K_s)
        self._T = period
        self._twist = self.DeclareVectorInputPort("twist", 6)
        self._e = self.DeclareDiscreteState(6)
        self.DeclareVectorOutputPort("wrench", 6, self._calc, prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _calc(self, context, out):
        out.SetFromVector(-self._K_s @ context.get_discrete_state(self._e).get_value())

    def _update(self, context, state):
        e = context.get_discrete_state(self._e).get_value()
        state.set_value(self._e, e + self._T * self._twist.Eval(context))


def test_controller_in_a_sampled_loop_decays_or_grows_at_the_predicted_rate():
    """The Drake diagram (controller and servo updating at the same instants) is the d = 1 model of the check."""
    T, K, tau = 1e-3, 1e4, 5e-3
    K_s = np.r_[1.0, 1.0, 1.0, K, K, K]
    for g in (0.6, 1.3):
        A = np.zeros((1, 4, 6))
        A[0, 0, 3] = g / (K * T)  # v_x ← f_x
        m = GmrModel.from_dampers([1.0], np.zeros((1, 6)), np.eye(6)[None] * W_SCALE**2, A)
        b = DiagramBuilder()
        ctrl = b.AddSystem(GmrAdmittanceController(m, K_P, K_I, K_D, period=T, filter_time_constant=tau, feed=None,
                                                   servo_stiffness=K_s, allow_unverified=True))
        servo = b.AddSystem(_StiffServo(K_s, T))
        b.Connect(servo.GetOutputPort("wrench"), ctrl.GetInputPort("wrench_tcp"))
        b.Connect(ctrl.GetOutputPort("twist_command"), servo.GetInputPort("twist"))
        rho_sim = _measured_decay_rate(b, servo, T)
        rho = ctrl.report.sampled.max_spectral_radius
        np.testing.assert_allclose(rho_sim, rho, rtol=2e-3)
        assert ctrl.report.conditions["sampled_data"].holds == (g < 1.0)


class _LowPass(LeafSystem):
    """A sampled sensor stage: s ← s + β (u − s) each period, output s (like leafsystems.sensing.ft_sensor.FtSensor)."""

    def __init__(self, period, time_constant):
        super().__init__()
        self._beta = period / (time_constant + period)
        self._u = self.DeclareVectorInputPort("u", 6)
        self._s = self.DeclareDiscreteState(6)
        self.DeclareStateOutputPort("y", self._s)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        s = context.get_discrete_state(self._s).get_value()
        state.set_value(self._s, s + self._beta * (self._u.Eval(context) - s))


def test_sampled_loop_with_a_filtering_sensor_stage():
    T, K, tau, tau_s = 1e-3, 1e4, 2e-3, 5e-3
    K_s = np.r_[1.0, 1.0, 1.0, K, K, K]
    A6 = np.zeros((1, 6, 6))
    A6[0, 3, 3] = 0.3 / (K * T)
    # a vanishing sensor time constant is the pure delay
    r0 = sampled_data_check(A6, K_s, T, tau, 2)
    r1 = sampled_data_check(A6, K_s, T, tau, 2, sensor_filter_time_constant=1e-12)
    np.testing.assert_allclose(r1.max_spectral_radius, r0.max_spectral_radius, rtol=1e-8)
    for g in (0.3, 0.7):
        A = np.zeros((1, 4, 6))
        A[0, 0, 3] = g / (K * T)
        m = GmrModel.from_dampers([1.0], np.zeros((1, 6)), np.eye(6)[None] * W_SCALE**2, A)
        b = DiagramBuilder()
        ctrl = b.AddSystem(GmrAdmittanceController(m, K_P, K_I, K_D, period=T, filter_time_constant=tau, feed=None,
                                                   servo_stiffness=K_s, delay_steps=2,
                                                   sensor_filter_time_constant=tau_s, allow_unverified=True))
        servo = b.AddSystem(_StiffServo(K_s, T))
        sensor = b.AddSystem(_LowPass(T, tau_s))
        b.Connect(servo.GetOutputPort("wrench"), sensor.GetInputPort("u"))
        b.Connect(sensor.GetOutputPort("y"), ctrl.GetInputPort("wrench_tcp"))
        b.Connect(ctrl.GetOutputPort("twist_command"), servo.GetInputPort("twist"))
        rho_sim = _measured_decay_rate(b, servo, T)
        np.testing.assert_allclose(rho_sim, ctrl.report.sampled.max_spectral_radius, rtol=2e-3)
        assert ctrl.report.conditions["sampled_data"].holds == (ctrl.report.sampled.max_spectral_radius < 1)


def _measured_decay_rate(builder, servo, T):
    """Per-step decay rate of the servo's x error after a 0.1 mm kick, simulated for 400 controller periods."""
    sim = Simulator(builder.Build())
    sctx = servo.GetMyContextFromRoot(sim.get_context())
    sctx.SetDiscreteState(np.r_[0, 0, 0, 1e-4, 0, 0])
    e = []
    for k in range(1, 401):
        sim.AdvanceTo(k * T + 0.5 * T)
        e.append(sctx.get_discrete_state().get_value()[3])
    e = np.abs(e)
    return (e[380:].max() / e[180:200].max()) ** (1 / 200)


def _scalar_loop_unstable(g, beta):
    """The station's scalar loop (d = 2, sensor filter β, no controller filter) from its characteristic polynomial:
    ẽ_{k+1} = ẽ_k + g s_k, s_{k+1} = (1 − β) s_k − β ẽ_{k−1}  ⇒  z (z − 1)(z − 1 + β) + g β = 0 (complex g allowed)."""
    return np.abs(np.roots(np.r_[np.polymul([1, -1], [1, -1 + beta]), 0] + np.r_[0, 0, 0, g * beta])).max() >= 1


def test_sampled_gain_disc_is_the_complex_gain_margin_and_certifies_switching():
    T, tau_s = 1e-3, 5e-3
    beta = T / (tau_s + T)
    g0, r = sampled_gain_disc(T, 0.0, 2, tau_s)
    # Second computation: for complex scalar gains the small-gain disc is exact — the nearest complex gain that
    # destabilises the g0 loop (bisection on the characteristic polynomial, over directions) lies at distance r.
    dist = []
    for phi in np.linspace(0, 2 * np.pi, 181):
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if _scalar_loop_unstable(g0 + mid * np.exp(1j * phi), beta) else (mid, hi)
        dist.append(lo)
    np.testing.assert_allclose(min(dist), r, rtol=1e-3)
    assert not _scalar_loop_unstable(0.51, beta) and _scalar_loop_unstable(0.53, beta)  # the interval 0 < g < 0.52
    # Arbitrary switching among non-normal matrices in the ball: the 6-axis loop (sampled_data_check's Φ) decays.
    rng = np.random.default_rng(11)
    K_s = np.r_[800.0, 800.0, 800.0, 7e5, 7e5, 7e5]
    kh = np.sqrt(K_s)
    dampers = []
    for _ in range(8):
        D = rng.normal(size=(6, 6))
        D *= 0.98 * r / np.linalg.norm(D, 2)
        dampers.append((g0 * np.eye(6) + D) / (T * kh[:, None] * kh[None, :]))  # Â with T K^½ Â K^½ = g0 I + D
    Phi = _sampled_loop(np.array(dampers), np.diag(K_s), T, 0.0, 2, tau_s)  # the matrices sampled_data_check tests
    assert np.abs(np.linalg.eigvals(Phi)).max() < 1
    scale = np.r_[np.ones(6), K_s, np.ones(6), K_s]  # e, w̄, e_{k-1}, s in comparable units
    for trial in range(5):
        z = rng.normal(size=Phi.shape[1]) * scale
        z0 = np.linalg.norm(z / scale)
        for k in range(4000):
            z = Phi[rng.integers(len(dampers))] @ z
        assert np.linalg.norm(z / scale) < 1e-3 * z0
