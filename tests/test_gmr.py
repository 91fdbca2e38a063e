"""GMR regressor (Eq. 3.6–3.11), its persistence, the stable-by-construction fit and the LeafSystem wrapper."""
import numpy as np
import pytest
from gmr import GMM
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from leafsystems.admittance.gmr import FeedRule, GmrModel, embedded_dampers, embedding, fit_gmr
from leafsystems.admittance.stable_fit import fit_stable_gmr
from leafsystems.admittance.stability import lyapunov_check, sampled_gain_disc
from leafsystems.admittance.controller import GmrAdmittanceController
from leafsystems.common.io import atomic_save_npz

K_P = np.r_[2.0, 2.0, 2.0, 40.0, 40.0, 40.0]
K_I = np.r_[5.0, 5.0, 5.0, 100.0, 100.0, 100.0]
K_D = np.r_[0.5, 0.5, 0.5, 20.0, 20.0, 20.0]
ACT = [0, 1, 3, 4]  # the twist axes [ω_x, ω_y, v_x, v_y] of the 4 outputs


def random_model(rng, n=6, dw=6, dv=4, spread=3.0):
    A = rng.normal(size=(n, dw + dv, dw + dv))
    cov = A @ A.transpose(0, 2, 1) / (dw + dv) + 0.1 * np.eye(dw + dv)
    priors = rng.uniform(0.2, 1.0, n)
    return GmrModel(priors / priors.sum(), rng.normal(scale=spread, size=(n, dw + dv)), cov, dw)


def synthetic_demo(rng, n):
    """A phase-dependent admittance: the lateral gain switches with the axial force (sign as in leafsystems.admittance.gmr)."""
    W = rng.normal(size=(n, 6)) * np.r_[0.05, 0.05, 0.005, 2.0, 2.0, 3.0] + np.r_[0, 0, 0, 0, 0, -6.0]
    gain = np.where(W[:, 5] > -6.0, 2e-3, 0.5e-3)
    V = np.c_[gain * W[:, 3], gain * W[:, 4], 0.05 * W[:, 0], 0.05 * W[:, 1]]
    return W, V + 1e-4 * rng.normal(size=V.shape)


def test_predict_and_weights_equal_gmr_library():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = random_model(rng)
        ref = GMM(m.n_components, priors=m.priors, means=m.means, covariances=m.covariances)
        X = rng.normal(scale=3.0, size=(40, 6))
        np.testing.assert_allclose(m.predict(X), ref.predict(np.arange(6), X), rtol=0, atol=1e-9)
        for x in X[:5]:
            np.testing.assert_allclose(m.predict(x), ref.predict(np.arange(6), x[None])[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(m.weights(x), ref.condition(np.arange(6), x).priors, rtol=0, atol=1e-9)
        h = m.weights(X)
        np.testing.assert_allclose(h.sum(axis=1), 1.0, rtol=0, atol=1e-12)
        assert np.all(h >= 0)


def test_dampers_reproduce_the_regression():
    rng = np.random.default_rng(1)
    m = random_model(rng)
    S = m.covariances
    for i in range(m.n_components):  # (3.8) by a second route: least squares of Σ_w Aᵀ = Σ_wẋ
        A_ls = np.linalg.lstsq(S[i, :6, :6], S[i, :6, 6:], rcond=None)[0].T
        np.testing.assert_allclose(m.admittances[i], A_ls, rtol=1e-10, atol=1e-12)
    X = rng.normal(scale=3.0, size=(30, 6))
    h = m.weights(X)
    A_bar = np.einsum("nk,kij->nij", h, m.admittances)  # (3.10)
    np.testing.assert_allclose(m.preload(X), h @ (m.means[:, 6:] - np.einsum("kij,kj->ki", m.admittances,
                                                                              m.means[:, :6])), atol=1e-12)
    np.testing.assert_allclose(m.predict(X), np.einsum("nij,nj->ni", A_bar, X) + m.preload(X), atol=1e-12)  # (3.12)
    far = np.full(6, 1e3)  # far from every component: log-sum-exp keeps the weights finite
    assert np.all(np.isfinite(m.weights(far))) and abs(m.weights(far).sum() - 1) < 1e-12


def test_bad_inputs_raise_naming_the_argument():
    rng = np.random.default_rng(2)
    m = random_model(rng, n=2)
    for bad, name in ((np.r_[np.nan, np.zeros(5)], "W"), (np.zeros(5), "W"), (np.zeros((3, 7)), "W")):
        with pytest.raises(ValueError, match=name):
            m.predict(bad)
    with pytest.raises(ValueError, match="priors"):
        GmrModel([0.5, 0.6], m.means, m.covariances, 6)
    with pytest.raises(ValueError, match="positive definite"):
        GmrModel(m.priors, m.means, np.zeros_like(m.covariances), 6)
    with pytest.raises(ValueError, match="input_dim"):
        GmrModel(m.priors, m.means, m.covariances, 10)
    with pytest.raises(ValueError, match="V must have shape"):
        fit_gmr(np.zeros((10, 6)), np.zeros((9, 4)))
    with pytest.raises(ValueError, match="W contains NaN"):
        fit_gmr(np.full((10, 6), np.nan), np.zeros((10, 4)))
    with pytest.raises(ValueError, match="n_components"):
        fit_gmr(np.zeros((10, 6)), np.zeros((10, 4)), n_components=11)


def test_fit_learns_a_phase_dependent_admittance():
    rng = np.random.default_rng(3)
    W, V = synthetic_demo(rng, 1500)
    W[:, 2] = 0.0  # a constant channel must not make a component singular
    m = fit_gmr(W[:1000], V[:1000], n_components=6, random_state=0)
    assert m.n_components == 6 and m.input_dim == 6 and m.output_dim == 4
    err = np.abs(m.predict(W[1000:]) - V[1000:]).mean(axis=0)
    # A constant admittance (least squares through the origin) cannot follow the switch.
    A_const = np.linalg.lstsq(W[:1000], V[:1000], rcond=None)[0]
    err_const = np.abs(W[1000:] @ A_const - V[1000:]).mean(axis=0)
    assert err[0] < 0.5 * err_const[0] and err[1] < 0.5 * err_const[1]
    m2 = fit_gmr(W[:1000], V[:1000], n_components=6, random_state=0)
    np.testing.assert_array_equal(m.means, m2.means)  # seeded


def test_save_load_round_trip_and_foreign_files(tmp_path):
    m = random_model(np.random.default_rng(4))
    m.save(tmp_path / "m.npz")
    back = GmrModel.load(tmp_path / "m.npz")
    for a, b in ((m.priors, back.priors), (m.means, back.means), (m.covariances, back.covariances)):
        np.testing.assert_array_equal(a, b)
    assert back.input_dim == 6
    np.savez(tmp_path / "plain.npz", priors=m.priors, means=m.means, covariances=m.covariances, input_dim=6)
    with pytest.raises(ValueError, match="format tag"):
        GmrModel.load(tmp_path / "plain.npz")
    atomic_save_npz(tmp_path / "other.npz", "skill-learning/something-else-v1", priors=m.priors)
    with pytest.raises(ValueError, match="not a"):
        GmrModel.load(tmp_path / "other.npz")
    atomic_save_npz(tmp_path / "partial.npz", "skill-learning/gmr-model-v1", priors=m.priors)
    with pytest.raises(ValueError, match="missing"):
        GmrModel.load(tmp_path / "partial.npz")


def test_feed_rule_is_a_sector_damper_plus_constant_preload():
    feed = FeedRule()
    f = np.random.default_rng(5).uniform(-100, 40, 500)
    v = feed(f)
    np.testing.assert_allclose(feed(np.r_[0.0, -10.0, -20.0, -30.0]), [0.01, 0.005, 0.0, 0.0])  # Sec. 3.4, F_z = −f_z
    sigma = (v - feed.speed) / f
    assert np.all(sigma >= 0) and np.all(sigma <= feed.admittance * (1 + 1e-12))


def test_stable_fit_is_certified_and_equals_least_squares_when_unconstrained():
    rng = np.random.default_rng(6)
    W, V = synthetic_demo(rng, 1400)
    Wtr, Vtr, Wte = W[:1000], V[:1000], W[1000:]
    m0 = fit_gmr(Wtr, Vtr, n_components=4)
    sse = {}
    for cond in ("3.16", "dissipation"):
        m = fit_stable_gmr(Wtr, Vtr, K_P, K_D, condition=cond, n_components=4)
        rep = lyapunov_check(m, K_P, K_I, K_D)
        assert rep.conditions["3.15"].holds and rep.conditions[cond].holds and rep.stable, rep.failing()
        np.testing.assert_allclose(m.weights(Wte), m0.weights(Wte), atol=1e-12)  # the gates are kept
        sse[cond] = ((m.predict(Wtr) - Vtr) ** 2).sum()
        assert np.isfinite(m.predict(Wte)).all()
    assert sse["dissipation"] <= sse["3.16"] * (1 + 1e-6)  # the weaker constraint can only fit the training set better
    # With K_P + K_d ≫ K_P Â K_d the LMIs are inactive and the SDP is plain least squares of v ≈ Σ h^i A^i w.
    m = fit_stable_gmr(Wtr, Vtr, np.full(6, 1e6), np.full(6, 1e-3), condition="dissipation", n_components=4,
                       ridge=0.0)
    H = m0.weights(Wtr)
    F = (H[:, :, None] * Wtr[:, None, :]).reshape(len(Wtr), -1)
    theta = np.linalg.lstsq(F, Vtr, rcond=None)[0]
    pred_ls = F @ theta
    np.testing.assert_allclose(m.predict(Wtr), pred_ls, atol=2e-6 * np.abs(Vtr).max())


def test_stable_fit_holds_the_zero_inputs_columns_at_zero():
    rng = np.random.default_rng(7)
    W, V = synthetic_demo(rng, 800)
    m = fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4, zero_inputs=("tau_z", "f_x"))
    free = fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4)
    scale = np.abs(m.admittances).max()
    # (exact zeros in the solve; the model stores Σ_ẋw = A Σ_w and recomputes A = Σ_ẋw Σ_w⁻¹: round-off only)
    assert np.abs(m.admittances[:, :, [2, 3]]).max() <= 1e-7 * scale < np.abs(free.admittances[:, :, [2, 3]]).max()
    np.testing.assert_allclose(m.weights(W), free.weights(W), atol=1e-12)  # the gates are kept
    assert lyapunov_check(m, K_P, K_I, K_D).stable
    with pytest.raises(ValueError, match="zero_inputs"):
        fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4, zero_inputs=("f_w",))


def _planted(rng, n=3):
    """A certified 4-output model (3.16 holds): Â = K_P⁻¹ X K_d⁻¹ with sym(X) ⪰ 0 on the active axes."""
    act = [0, 1, 3, 4]
    E = embedding(4)
    A = np.zeros((n, 4, 6))
    for i in range(n):
        G = rng.normal(size=(4, 4))
        X = np.zeros((6, 6))
        X[np.ix_(act, act)] = G @ G.T + (G - G.T)
        A[i] = E.T @ (X / K_P[:, None] / K_D[None, :])
    L = rng.normal(size=(n, 6, 6))
    S_w = L @ L.transpose(0, 2, 1) + np.eye(6)
    return GmrModel.from_dampers(np.full(n, 1 / n), rng.normal(scale=2.0, size=(n, 6)), S_w, A)


def test_controller_filters_predicts_feeds_and_holds_on_nan():
    rng = np.random.default_rng(7)
    m = _planted(rng)
    ctrl = GmrAdmittanceController(m, K_P, K_I, K_D, period=1e-3, filter_time_constant=4e-3)
    assert ctrl.report.stable
    ctx = ctrl.CreateDefaultContext()
    w = np.r_[0.02, -0.01, 0.0, 1.0, -2.0, -8.0]
    ctrl.GetInputPort("wrench_tcp").FixValue(ctx, w)
    sim = Simulator(ctrl, ctx)
    sim.AdvanceTo(0.0095)  # updates at t = 0, 1, …, 9 ms: ten samples
    alpha = 1e-3 / (4e-3 + 1e-3)
    w_bar = w * (1 - (1 - alpha) ** 10)
    cmd = ctrl.GetOutputPort("twist_command").Eval(ctx)
    expected = embedding(4) @ m.predict(w_bar)
    expected[5] = FeedRule()(w_bar[5])
    np.testing.assert_allclose(cmd, expected, rtol=1e-12, atol=1e-15)
    assert cmd[2] == 0.0 and ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 1.0
    ctrl.GetInputPort("wrench_tcp").FixValue(ctx, np.r_[np.nan, np.zeros(5)])
    sim.AdvanceTo(0.0125)
    np.testing.assert_array_equal(ctrl.GetOutputPort("twist_command").Eval(ctx), cmd)
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 0.0
    ctrl.GetInputPort("wrench_tcp").FixValue(ctx, w)
    sim.AdvanceTo(0.0135)
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 1.0


def test_controller_in_a_diagram_and_refusal():
    rng = np.random.default_rng(8)
    m = _planted(rng)
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.zeros(6)))
    ctrl = b.AddSystem(GmrAdmittanceController(m, K_P, K_I, K_D))
    b.Connect(src.get_output_port(), ctrl.GetInputPort("wrench_tcp"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.01)
    cmd = ctrl.GetOutputPort("twist_command").Eval(ctrl.GetMyContextFromRoot(sim.get_context()))
    np.testing.assert_allclose(cmd, [0, 0, 0, 0, 0, 0.01], atol=1e-12)  # no contact: pure feed (b^i ≈ 1e-15)
    unverified = fit_gmr(*synthetic_demo(rng, 400), n_components=3)
    with pytest.raises(ValueError, match=r"3\.15"):
        GmrAdmittanceController(unverified, K_P, K_I, K_D)
    ctrl2 = GmrAdmittanceController(unverified, K_P, K_I, K_D, allow_unverified=True)
    assert not ctrl2.report.stable
    with pytest.raises(ValueError, match="sampled_data"):  # a far too stiff servo for this admittance
        GmrAdmittanceController(m, K_P, K_I, K_D, servo_stiffness=np.full(6, 1e9))


def test_embedding_places_outputs():
    E = embedding(4)
    y = np.r_[1.0, 2.0, 3.0, 4.0]  # [v_x, v_y, ω_x, ω_y]
    np.testing.assert_array_equal(E @ y, [3.0, 4.0, 0.0, 1.0, 2.0, 0.0])  # [ω_x, ω_y, ω_z, v_x, v_y, v_z]
    m = _planted(np.random.default_rng(9), n=2)
    D = embedded_dampers(m)
    assert D.shape == (4, 6, 6)
    np.testing.assert_array_equal(D[1] - D[0], np.where(np.arange(36).reshape(6, 6) == 35, FeedRule().admittance, 0))
    assert np.all(D[:, 2] == 0)  # ω_z row


def test_six_output_model_embeds_as_identity():
    A = np.eye(6)[None] * 1e-3  # yields along every axis
    m6 = GmrModel.from_dampers([1.0], np.zeros((1, 6)), np.eye(6)[None], A)
    rep = lyapunov_check(m6, K_P, K_I, K_D, feed=None)
    np.testing.assert_array_equal(rep.dampers, A)
    assert rep.stable and rep.certificate == "theorem1"
    with pytest.raises(ValueError, match="feed=None"):
        lyapunov_check(m6, K_P, K_I, K_D)
    with pytest.raises(ValueError, match="4 .* or 6 outputs"):
        embedding(3)


def test_stable_fit_with_the_sampled_data_ball_is_certified_for_the_sampled_loop():
    rng = np.random.default_rng(12)
    W, V = synthetic_demo(rng, 1000)
    K_s, T, tau_s = np.r_[800.0, 800.0, 800.0, 7e5, 7e5, 7e5], 1e-3, 5e-3
    loop = dict(servo_stiffness=K_s, period=T, filter_time_constant=0.0, delay_steps=2,
                sensor_filter_time_constant=tau_s)
    free = fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4, standardize=True)
    ball = fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4, standardize=True,
                          sampled_margin=0.1, **loop)
    rep_free, rep_ball = (lyapunov_check(m, K_P, K_I, K_D, **loop) for m in (free, ball))
    # the demonstrated lateral gains (2e-3 m/s per N: a·K_s·T = 1.4) are far outside the sampled loop's range
    assert not rep_free.conditions["sampled_data"].holds and not rep_free.stable
    assert rep_ball.stable and rep_ball.conditions["sampled_data"].holds, rep_ball.failing()
    assert rep_ball.conditions["sampled_small_gain"].margin >= 0.1 - 1e-6  # the margin asked for
    # Second computation of the ball: T K^½ (E A^i) K^½ on [ω_x, ω_y, v_x, v_y] within (1 − margin) r of g0 I.
    g0, r = sampled_gain_disc(T, 0.0, 2, tau_s)
    kh = np.sqrt(K_s)[ACT]
    for A in np.einsum("ij,njk->nik", embedding(4), ball.admittances):
        G = T * kh[:, None] * A[np.ix_(ACT, ACT)] * kh[None, :]
        assert np.linalg.norm(G - g0 * np.eye(4), 2) <= 0.9 * r * (1 + 1e-6)
    assert ((ball.predict(W) - V) ** 2).sum() > ((free.predict(W) - V) ** 2).sum()
    with pytest.raises(ValueError, match="feed"):  # the feed's own loop a·K_s·T = 0.7 > 0.52
        fit_stable_gmr(W, V, K_P, K_D, condition="dissipation", n_components=4, feed=FeedRule(0.02), **loop)
