"""Gates that see more than the wrench (docs/derivations/gating.md): a depth-gated GMR whose outputs stay linear in the
wrench is certified by the vertex check; a planted pair of dampers that are each stable but share no Lyapunov function
is destabilised by depth switching, and the check refuses it."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.linalg import expm

from leafsystems.admittance.controller import GmrAdmittanceController
from leafsystems.admittance.gmr import FeedRule, GmrModel, embedded_dampers, embedding, fit_gmr, gating_violations
from leafsystems.admittance.stability import closed_loop_matrix, lyapunov_check
from leafsystems.admittance.stable_fit import fit_stable_gmr
from leafsystems.common.io import atomic_save_npz, load_npz

DEPTH = ("depth",)


# --- (a) a depth-gated stable fit -----------------------------------------------------------------------------------
K_P_FIT = np.r_[2.0, 2.0, 2.0, 40.0, 40.0, 40.0]
K_I_FIT = np.r_[5.0, 5.0, 5.0, 100.0, 100.0, 100.0]
K_D_FIT = np.r_[0.5, 0.5, 0.5, 20.0, 20.0, 20.0]


def depth_demo(rng, n):
    """Wrenches independent of the depth d ~ U[0, 20 mm]; the lateral admittance is 2e-3 m/(N s) above 10 mm and
    0.5e-3 below, so only the depth tells the two apart.  Returns U = [w; d] (n, 7) and V (n, 4)."""
    W = rng.normal(size=(n, 6)) * np.r_[0.05, 0.05, 0.005, 2.0, 2.0, 3.0] + np.r_[0, 0, 0, 0, 0, -6.0]
    d = rng.uniform(0.0, 0.02, n)
    gain = np.where(d < 0.01, 2e-3, 0.5e-3)
    V = np.c_[gain * W[:, 3], gain * W[:, 4], 0.05 * W[:, 0], 0.05 * W[:, 1]]
    return np.c_[W, d], V + 1e-4 * rng.normal(size=V.shape)


def test_depth_gated_stable_fit_is_certified_exactly_linear_in_the_wrench_and_predicts_better():
    rng = np.random.default_rng(0)
    U, V = depth_demo(rng, 1400)
    tr, te = slice(0, 1000), slice(1000, None)
    m = fit_stable_gmr(U[tr], V[tr], K_P_FIT, K_D_FIT, condition="dissipation", n_components=4,
                       feature_names=DEPTH)
    assert m.feature_names == DEPTH and m.input_dim == 7 and m.input_names[-1] == "depth"
    assert m.admittances.shape == (4, 4, 7) and m.wrench_admittances.shape == (4, 4, 6)
    assert np.all(m.feature_admittances == 0.0) and np.all(m.preloads == 0.0)  # exactly, not to round-off
    assert gating_violations(m) == []
    rep = lyapunov_check(m, K_P_FIT, K_I_FIT, K_D_FIT)
    assert rep.stable and rep.conditions["3.15"].holds and rep.conditions["dissipation"].holds, rep.failing()
    assert rep.dampers.shape == (8, 6, 6)
    # the gates really use the depth: the same wrench at 5 mm and at 15 mm selects different components
    w = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, -6.0]
    assert np.abs(m.weights(np.r_[w, 0.005]) - m.weights(np.r_[w, 0.015])).max() > 0.5
    # held-out lateral error against the wrench-only stable fit on the same data
    wrench_only = fit_stable_gmr(U[tr, :6], V[tr], K_P_FIT, K_D_FIT, condition="dissipation", n_components=4)
    err = np.abs(m.predict(U[te]) - V[te]).mean(axis=0)
    err_w = np.abs(wrench_only.predict(U[te, :6]) - V[te]).mean(axis=0)
    assert err[0] < 0.5 * err_w[0] and err[1] < 0.5 * err_w[1], (err, err_w)
    # the unconstrained depth-gated fit has depth columns and preloads: outside the argument, refused
    free = fit_gmr(U[tr], V[tr], n_components=4, feature_names=DEPTH)
    with pytest.raises(ValueError, match="feature columns zero") as e:
        lyapunov_check(free, K_P_FIT, K_I_FIT, K_D_FIT)
    assert "3.15" in str(e.value)
    with pytest.raises(ValueError, match="feature columns zero"):
        embedded_dampers(free)
    with pytest.raises(ValueError, match="does not cover"):
        GmrAdmittanceController(free, K_P_FIT, K_I_FIT, K_D_FIT)
    assert GmrAdmittanceController(free, K_P_FIT, K_I_FIT, K_D_FIT, allow_unverified=True).report is None
    with pytest.raises(ValueError, match=r"W must have shape \(n, 7\)"):
        fit_stable_gmr(U[tr, :6], V[tr], K_P_FIT, K_D_FIT, n_components=4, feature_names=DEPTH)


def test_only_zero_preloads_and_zero_feature_columns_pass():
    gates = dict(priors=[1.0], means_w=np.zeros((1, 7)), covariances_w=np.eye(7)[None])
    A = np.zeros((1, 4, 7))
    A[0, 0, 3] = 1e-3
    ok = GmrModel.from_dampers(**gates, admittances=A, feature_names=DEPTH)
    assert gating_violations(ok) == [] and lyapunov_check(ok, K_P_FIT, K_I_FIT, K_D_FIT).stable
    # the vertices are those of the wrench block, also in the sampled-data check
    wrench_only = GmrModel.from_dampers([1.0], np.zeros((1, 6)), np.eye(6)[None], A[:, :, :6])
    np.testing.assert_array_equal(embedded_dampers(ok), embedded_dampers(wrench_only))
    K_s = np.r_[800.0, 800.0, 800.0, 1e4, 1e4, 1e4]
    rep, ref = (lyapunov_check(x, K_P_FIT, K_I_FIT, K_D_FIT, servo_stiffness=K_s) for x in (ok, wrench_only))
    assert rep.conditions["sampled_data"].holds and "sampled_small_gain" in rep.conditions
    assert {k: c.margin for k, c in rep.conditions.items()} == {k: c.margin for k, c in ref.conditions.items()}
    A_bad = A.copy()
    A_bad[0, 1, 6] = 1e-3  # v_y ← depth: not a damper on the wrench
    msgs = gating_violations(GmrModel.from_dampers(**gates, admittances=A_bad, feature_names=DEPTH))
    assert len(msgs) == 1 and msgs[0].startswith("feature columns zero")
    b = np.zeros((1, 4))
    b[0, 2] = 1e-4
    msgs = gating_violations(GmrModel.from_dampers(**gates, admittances=A, preloads=b, feature_names=DEPTH))
    assert len(msgs) == 1 and msgs[0].startswith("3.15")
    with pytest.raises(ValueError, match="input_dim must be 8"):
        GmrModel.from_dampers(**gates, admittances=A, feature_names=("depth", "phase"))
    with pytest.raises(ValueError, match="feature_names"):
        GmrModel.from_dampers(**gates, admittances=A, feature_names=("f_z",))


# --- (b) the planted counter-example --------------------------------------------------------------------------------
M0 = np.diag([0.02, 0.02, 0.02, 2.0, 2.0, 2.0])
K_P = np.diag([0.5, 0.5, 0.5, 40.0, 40.0, 40.0])
K_I = np.diag([2.0, 2.0, 2.0, 400.0, 400.0, 400.0])
K_D = np.diag([0.2, 0.2, 0.2, 30.0, 30.0, 30.0])
W_SCALE = np.r_[0.1, 0.1, 0.1, 3.0, 3.0, 3.0]
D_SHALLOW, D_DEEP = 0.005, 0.015  # m: the depths the two components sit at


def depth_switched(coupling):
    """Two dampers gated by depth alone (identical wrench gates, depth s.d. 1 mm): v_x ← c·f_y at 5 mm and
    v_y ← −c·f_x at 15 mm (c in m/(N s)).  Each alone is a cascade of two damped axes; together they can circulate
    energy x → y → x.  Returns the 2-component model and the two 1-component models."""
    A = np.zeros((2, 4, 7))
    A[0, 0, 4] = coupling  # output v_x, input f_y
    A[1, 1, 3] = -coupling  # output v_y, input f_x
    mu = np.zeros((2, 7))
    mu[:, 6] = D_SHALLOW, D_DEEP
    S = np.zeros((2, 7, 7))
    S[:, :6, :6] = np.diag(W_SCALE**2)
    S[:, 6, 6] = 1e-3**2
    pair = GmrModel.from_dampers([0.5, 0.5], mu, S, A, feature_names=DEPTH)
    singles = [GmrModel.from_dampers([1.0], mu[i:i + 1], S[i:i + 1], A[i:i + 1], feature_names=DEPTH)
               for i in range(2)]
    return pair, singles


def simulate(model, depth, t_end, dt=1e-3):
    """Theorem 1's loop frozen at M0 (Coriolis-free): M ẍ = −K_I x̃ + K_P (ẋ_c − ẋ) + w, w = −K_d ẋ, with the
    model in the loop, ẋ_c = E ŷ([w; d(t)]) (no feed); RK4 with d held over each step.  Returns the energy
    zᵀ diag(K_I, M0) z along the way (z = [x̃; ẋ], x̃_x(0) = 1 mm)."""
    E = embedding(4)
    P = np.block([[K_I, np.zeros((6, 6))], [np.zeros((6, 6)), M0]])

    def f(z, d):
        v = z[6:]
        w = -K_D @ v
        xc = E @ model.predict(np.r_[w, d])
        return np.r_[v, np.linalg.solve(M0, -K_I @ z[:6] + K_P @ (xc - v) + w)]

    z = np.zeros(12)
    z[3] = 1e-3
    out = [z @ P @ z]
    for k in range(int(round(t_end / dt))):
        d = depth((k + 0.5) * dt)
        k1 = f(z, d)
        k2 = f(z + 0.5 * dt * k1, d)
        k3 = f(z + 0.5 * dt * k2, d)
        k4 = f(z + dt * k3, d)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(z @ P @ z)
    return np.array(out)


def test_planted_counter_example_switching_destabilises_and_only_the_common_check_catches_it():
    c = 400.0 / (40.0 * 30.0)  # K_P Â K_d has the off-diagonal 400 against K_P + K_d = 70 on (v_x, v_y)
    pair, singles = depth_switched(c)
    assert all(gating_violations(m) == [] for m in [pair] + singles)  # linear in w: the argument's premise holds
    # each component on its own: Hurwitz in Theorem 1's closed loop, and certified by its own SDP
    A_cl = [closed_loop_matrix(M0, K_P, K_I, K_D, D) for D in embedded_dampers(pair, feed=None)]
    assert all(np.linalg.eigvals(A).real.max() < -3.0 for A in A_cl)
    for m in singles:
        rep = lyapunov_check(m, K_P, K_I, K_D, feed=None, inertia=M0)
        assert not rep.conditions["dissipation"].holds  # not dissipative, yet stable:
        assert rep.stable and rep.certificate == "sdp", rep.failing()
    # together: no common quadratic Lyapunov function, so the check refuses the gated model
    rep = lyapunov_check(pair, K_P, K_I, K_D, feed=None, inertia=M0)
    assert not rep.stable and rep.certificate is None and rep.sdp is not None and not rep.sdp.found
    assert rep.sdp.t > 0
    # and rightly: a depth square wave (20 ms at each depth) makes the monodromy matrix expanding ...
    tau = 0.02
    assert np.abs(np.linalg.eigvals(expm(A_cl[1] * tau) @ expm(A_cl[0] * tau))).max() > 2.0
    square = simulate(pair, lambda t: D_SHALLOW if int(t // tau) % 2 == 0 else D_DEEP, t_end=0.3)
    assert square[-1] > 1e4 * square[0], square[-1] / square[0]
    # ... while the loop frozen at either depth decays, and so does the fixed half-half blend (here dissipative:
    # its energy never increases)
    for d in (D_SHALLOW, D_DEEP):
        frozen = simulate(pair, lambda t: d, t_end=1.5)
        assert frozen[-1] < 1e-2 * frozen[0], (d, frozen[-1] / frozen[0])
    blend = simulate(pair, lambda t: 0.5 * (D_SHALLOW + D_DEEP), t_end=1.5)
    assert np.all(np.diff(blend) <= 1e-12 * blend[0]) and blend[-1] < 0.5 * blend[0]
    # the same gating with dampers that pass the common check (a quarter of the coupling: dissipative) decays
    safe, _ = depth_switched(c / 4)
    rep = lyapunov_check(safe, K_P, K_I, K_D, feed=None, inertia=M0)
    assert rep.stable and rep.certificate == "energy"
    e = simulate(safe, lambda t: D_SHALLOW if int(t // tau) % 2 == 0 else D_DEEP, t_end=0.3)
    assert np.all(np.diff(e) <= 1e-12 * e[0]) and e[-1] < 0.25 * e[0]


# --- (c) persistence ------------------------------------------------------------------------------------------------
def gated_model(rng, n=3):
    """A certified depth-gated model: diagonal compliances (3.16 holds), gates on [w; d] that mostly separate the
    components by depth (means 2, 10, 18 mm, s.d. about 3 mm) with some wrench-depth correlation."""
    A = np.zeros((n, 4, 7))
    for i in range(n):
        A[i, 0, 3], A[i, 1, 4], A[i, 2, 0], A[i, 3, 1] = rng.uniform(0.2e-3, 2e-3, 4)
    scale = np.r_[0.1, 0.1, 0.02, 4.0, 4.0, 6.0, 0.003]
    L = 0.3 * rng.normal(size=(n, 7, 7)) * scale[None, :, None]
    S = L @ L.transpose(0, 2, 1) + np.diag(scale**2)
    mu = np.c_[rng.normal(size=(n, 6)) * 0.1 * scale[:6], np.linspace(0.002, 0.018, n)]
    return GmrModel.from_dampers(np.full(n, 1 / n), mu, S, A, feature_names=DEPTH)


def test_save_load_round_trip_with_feature_names(tmp_path):
    m = gated_model(np.random.default_rng(1))
    m.save(tmp_path / "g.npz")
    assert load_npz(tmp_path / "g.npz", "skill-learning/gmr-model-v2")["feature_names"].dtype.kind == "U"
    back = GmrModel.load(tmp_path / "g.npz")
    assert back.feature_names == DEPTH and back.input_dim == 7
    for a, b in ((m.priors, back.priors), (m.means, back.means), (m.covariances, back.covariances),
                 (m.admittances, back.admittances), (m.preloads, back.preloads)):
        np.testing.assert_array_equal(a, b)
    assert np.all(back.feature_admittances == 0.0) and np.all(back.preloads == 0.0)
    U = np.c_[np.random.default_rng(2).normal(size=(20, 6)), np.linspace(0, 0.02, 20)]
    np.testing.assert_array_equal(back.predict(U), m.predict(U))
    assert lyapunov_check(back, K_P_FIT, K_I_FIT, K_D_FIT).stable
    # a wrench-only model keeps the v1 tag (older readers can read it); an old v1 file without dampers loads
    w_only = GmrModel(m.priors, m.means[:, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10]],
                      m.covariances[:, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10]][:, :, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10]], 6)
    w_only.save(tmp_path / "w.npz")
    assert "admittances" in load_npz(tmp_path / "w.npz", "skill-learning/gmr-model-v1")
    atomic_save_npz(tmp_path / "old.npz", "skill-learning/gmr-model-v1", priors=w_only.priors, means=w_only.means,
                    covariances=w_only.covariances, input_dim=np.int64(6))
    old = GmrModel.load(tmp_path / "old.npz")
    assert old.feature_names == () and old.input_names == ("tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
    np.testing.assert_allclose(old.admittances, w_only.admittances, rtol=0, atol=1e-12)
    # malformed: a v2 file without names; dampers that do not reproduce the covariances
    atomic_save_npz(tmp_path / "bad.npz", "skill-learning/gmr-model-v2", priors=m.priors, means=m.means,
                    covariances=m.covariances, input_dim=np.int64(7))
    with pytest.raises(ValueError, match="needs feature_names"):
        GmrModel.load(tmp_path / "bad.npz")
    atomic_save_npz(tmp_path / "bad2.npz", "skill-learning/gmr-model-v2", priors=m.priors, means=m.means,
                    covariances=m.covariances, input_dim=np.int64(7), feature_names=np.array(DEPTH),
                    admittances=m.admittances + 1e-3, preloads=m.preloads)
    with pytest.raises(ValueError, match="do not reproduce"):
        GmrModel.load(tmp_path / "bad2.npz")


# --- (d) the controller with a depth-gated model --------------------------------------------------------------------
def test_controller_with_a_depth_gated_model_in_a_diagram():
    m = gated_model(np.random.default_rng(3))
    w = np.r_[0.02, -0.01, 0.0, 1.0, -2.0, -8.0]
    depth = 0.012
    b = DiagramBuilder()
    wrench = b.AddSystem(ConstantVectorSource(w))
    features = b.AddSystem(ConstantVectorSource([depth]))
    ctrl = b.AddSystem(GmrAdmittanceController(m, K_P_FIT, K_I_FIT, K_D_FIT, period=1e-3, filter_time_constant=4e-3))
    assert ctrl.report.stable and ctrl.GetInputPort("features").size() == 1
    b.Connect(wrench.get_output_port(), ctrl.GetInputPort("wrench_tcp"))
    b.Connect(features.get_output_port(), ctrl.GetInputPort("features"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.0095)  # updates at t = 0, 1, …, 9 ms: ten samples
    ctx = ctrl.GetMyContextFromRoot(sim.get_context())
    alpha = 1e-3 / (4e-3 + 1e-3)
    w_bar = w * (1 - (1 - alpha) ** 10)
    expected = embedding(4) @ m.predict(np.r_[w_bar, depth])
    expected[5] = FeedRule()(w_bar[5])
    cmd = ctrl.GetOutputPort("twist_command").Eval(ctx)
    np.testing.assert_allclose(cmd, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ctrl.twist(w_bar, [depth]), expected, rtol=1e-12, atol=1e-15)
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 1.0
    # the depth matters: another depth, another command
    assert np.abs(ctrl.twist(w_bar, [0.002]) - cmd).max() > 1e-5


def test_controller_without_features_holds_zero_twist_and_reports_unhealthy():
    m = gated_model(np.random.default_rng(4))
    b = DiagramBuilder()
    wrench = b.AddSystem(ConstantVectorSource(np.r_[0.0, 0.0, 0.0, 1.0, 0.0, -5.0]))
    ctrl = b.AddSystem(GmrAdmittanceController(m, K_P_FIT, K_I_FIT, K_D_FIT))
    b.Connect(wrench.get_output_port(), ctrl.GetInputPort("wrench_tcp"))  # "features" left unconnected
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.0105)
    ctx = ctrl.GetMyContextFromRoot(sim.get_context())
    np.testing.assert_array_equal(ctrl.GetOutputPort("twist_command").Eval(ctx), np.zeros(6))
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 0.0
    # a fixed value later resumes the gated command; a non-finite feature holds it
    ctrl.GetInputPort("features").FixValue(ctx, [0.01])
    sim.AdvanceTo(0.0125)
    cmd = ctrl.GetOutputPort("twist_command").Eval(ctx)
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 1.0 and cmd[5] > 0.0
    ctrl.GetInputPort("features").FixValue(ctx, [np.nan])
    sim.AdvanceTo(0.0145)
    np.testing.assert_array_equal(ctrl.GetOutputPort("twist_command").Eval(ctx), cmd)
    assert ctrl.GetOutputPort("healthy").Eval(ctx)[0] == 0.0
    with pytest.raises(ValueError, match="need the features"):
        ctrl.twist(np.zeros(6))
