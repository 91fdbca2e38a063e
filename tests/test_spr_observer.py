"""SprObserver (Sec. 6.3, Algorithm 1): tracking a synthetic moving rope, holding on empty clouds, the refinement."""
import numpy as np
import pytest
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.common.value import AbstractValue

from leafsystems.registration.params import SprParams
from leafsystems.registration.shapes import add_outliers
from leafsystems.deformable.observer import (ObserverParams, ObserverState, VirtualRopeParams, end_anchored_resample, observer_step, project_onto_chain, refine)
from leafsystems.deformable.observer_system import SprObserver

N, L, R = 50, 0.02, 0.005


def _snake(t, speed=0.05):
    """A rope sliding along its own sinusoidal path at ``speed`` (m/s): the along-rope motion that plain
    registration cannot see.  Returns (nodes (N, 3), fine path (K, 3), its arc length (K,), tail arc a0)."""
    x = np.linspace(0.0, 3.0, 6001)
    P = np.stack([x, 0.12 * np.sin(2 * np.pi * x / 0.7), np.full_like(x, R)], axis=1)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    a0 = speed * t
    a = a0 + (np.arange(N) + 0.5) * L
    return np.stack([np.interp(a, arc, P[:, d]) for d in range(3)], axis=1), P, arc, a0


def _cloud(t, rng, M=200, noise=0.0):
    """M points on the upper half of the rope's tube surface (what a camera above sees), plus Gaussian noise."""
    X, P, arc, a0 = _snake(t)
    a = rng.uniform(a0, a0 + N * L, M)
    C = np.stack([np.interp(a, arc, P[:, d]) for d in range(3)], axis=1)
    T = np.stack([np.interp(a + 1e-3, arc, P[:, d]) for d in range(3)], axis=1) - C
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    nrm = np.cross([0.0, 0.0, 1.0], T)
    phi = rng.uniform(0.0, np.pi, M)
    Y = C + R * (np.cos(phi)[:, None] * nrm + np.sin(phi)[:, None] * np.array([0.0, 0.0, 1.0]))
    return Y + noise * rng.normal(size=Y.shape), X


def _track(params, frames=40, noise=0.0):
    rng = np.random.default_rng(0)
    X0 = _snake(0.0)[0]
    st = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    err = []
    for k in range(1, frames + 1):
        Y, Xt = _cloud(0.1 * k, rng, noise=noise)
        st, info = observer_step(st, Y, params)
        assert info.healthy
        err.append(np.linalg.norm(st.X - Xt, axis=1).mean())
    return np.array(err), st


def test_tracks_a_sliding_rope_where_plain_registration_drifts():
    err, st = _track(ObserverParams(rope=VirtualRopeParams(table_height=0.0)), noise=0.002)
    assert err.mean() < 0.015
    seg = np.linalg.norm(np.diff(st.X, axis=0), axis=1)
    np.testing.assert_allclose(seg, L, rtol=0.02)
    # the plain frame-to-frame observer (Algorithm 1 without the end prior, with the dissertation's SPR: no
    # translation term) falls behind the slide; SprParams' translation alone cut its error from 100 mm to 8 mm
    err_plain, _ = _track(ObserverParams(spr=SprParams(max_iter=8, tol=1e-12, translation=False), end_prior=False,
                                         rope=VirtualRopeParams(table_height=0.0)), noise=0.002)
    assert err_plain.mean() > 3.0 * err.mean()
    # the CPD-registered observer with the same warm start, end prior and refinement tracks as well
    err_cpd, _ = _track(ObserverParams(method="cpd", rope=VirtualRopeParams(table_height=0.0)), frames=15, noise=0.002)
    assert err_cpd.mean() < 0.015


def test_refinement_keeps_link_lengths_and_the_table():
    rng = np.random.default_rng(1)
    X = np.c_[np.arange(N) * L, np.zeros(N), np.full(N, R)]
    target = X * np.array([1.3, 1.0, 1.0]) + rng.normal(scale=0.01, size=X.shape)  # stretched and noisy
    target[:, 2] -= 0.02  # pulled into the table
    rope = VirtualRopeParams(table_height=0.0)
    Xr, V = refine(target, X, np.zeros_like(X), 0.5, rope)
    seg = np.linalg.norm(np.diff(Xr, axis=0), axis=1)
    np.testing.assert_allclose(seg, L, rtol=0.01)
    assert Xr[:, 2].min() >= R - 1e-12
    # bends stay within max_bend: |x_{n+1} - x_{n-1}| >= 2 L cos(θ/2) (a little slack for the finite iterations)
    assert np.linalg.norm(Xr[2:] - Xr[:-2], axis=1).min() >= 0.98 * 2 * L * np.cos(0.5 * rope.max_bend)
    # and it moved toward the target: the target's centroid is 0.147 m further along x
    assert Xr[:, 0].mean() - X[:, 0].mean() > 0.1


def test_refinement_converges_to_a_reachable_target():
    # a target that is itself a valid rope (unit spacing, gentle bend): the overdamped PD settles onto it
    s = np.arange(N) * L
    th = 0.8 * s
    target = np.c_[np.cumsum(L * np.cos(th)), np.cumsum(L * np.sin(th)), np.full(N, 0.1)]
    target[:, :2] -= target[0, :2]
    X0 = target + np.array([0.02, -0.01, 0.0])
    rope = VirtualRopeParams()
    Xr, V = refine(target, X0, np.zeros_like(X0), 2.0, rope)
    sag = np.array([0.0, 0.0, rope.node_mass * rope.gravity / rope.kp])  # static balance K_P δ = m g: 3.1 mm
    assert np.linalg.norm(Xr - (target - sag), axis=1).max() < 1e-4
    assert np.abs(V).max() < 1e-2


def test_project_onto_chain_matches_dense_sampling():
    rng = np.random.default_rng(2)
    X = np.cumsum(rng.normal(scale=0.02, size=(12, 3)), axis=0)
    Y = X.mean(axis=0) + rng.normal(scale=0.05, size=(40, 3))
    ext = 0.03
    s, d = project_onto_chain(X, Y, ext)
    # second computation: the extended polyline sampled every 10 µm
    T0 = (X[0] - X[1]) / np.linalg.norm(X[0] - X[1])
    T1 = (X[-1] - X[-2]) / np.linalg.norm(X[-1] - X[-2])
    A = np.vstack([X[0] + ext * T0, X, X[-1] + ext * T1])
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(A, axis=0), axis=1))] - ext
    q = np.arange(arc[0], arc[-1], 1e-5)
    F = np.stack([np.interp(q, arc, A[:, k]) for k in range(3)], axis=1)
    dd = np.linalg.norm(Y[:, None, :] - F[None], axis=2)
    np.testing.assert_allclose(d, dd.min(axis=1), atol=1e-5)
    q_best = q[dd.argmin(axis=1)]
    # compare arc coordinates where the closest point is unique (no other point 5 mm away along the arc as close)
    far = np.abs(q[None, :] - q_best[:, None]) > 0.005
    unique = np.where(far, dd, np.inf).min(axis=1) > dd.min(axis=1) + 1e-4
    assert unique.sum() > 30
    np.testing.assert_allclose(s[unique], q_best[unique], atol=2e-5)


def test_end_anchored_resample_recovers_a_slide():
    rng = np.random.default_rng(3)
    Xt = _snake(1.0)[0]
    Y, _ = _cloud(1.0, rng, M=400)
    for t_lag in (0.8, 0.2):  # the same curve 10 mm (40 mm) behind along the rope
        X_lag = _snake(t_lag)[0]
        Xr, seen = end_anchored_resample(X_lag, Y, L, 2 * R + 0.005)
        assert seen == 2
        assert np.linalg.norm(Xr - Xt, axis=1).mean() < 0.006 < np.linalg.norm(X_lag - Xt, axis=1).mean()


def test_end_anchored_resample_with_a_hidden_end():
    rng = np.random.default_rng(4)
    Xt, P, arc, a0 = _snake(1.0)
    Y, _ = _cloud(1.0, rng, M=400)
    x_cut = np.interp(a0 + 0.25, arc, P[:, 0])  # an occluder hides the first 25 cm of the rope (x < x_cut)
    Y = Y[Y[:, 0] > x_cut]
    X_lag = _snake(0.6)[0]  # 20 mm behind
    hidden = lambda Q: Q[:, 0] <= x_cut  # noqa: E731
    Xr, seen = end_anchored_resample(X_lag, Y, L, 2 * R + 0.005, hidden=hidden)
    assert seen == 1
    assert np.linalg.norm(Xr - Xt, axis=1).mean() < 0.006
    # blind, the occluder's edge passes for the tail as soon as the rope slides toward it faster than it is hidden:
    # here the cloud is 25 cm short, so the blind rule takes the proposal nearer the registration (the head's)
    Xb, seen_b = end_anchored_resample(X_lag, Y, L, 2 * R + 0.005)
    assert seen_b == 1


def test_end_anchored_resample_with_both_ends_seen_and_rope_hidden_between():
    # the cloud's extent along the nodes is 5 links short of the rope while both of its ends are seen (rope hidden
    # under a crossing): the nodes stay at the registration's placement, anchored at the end that agrees with it,
    # instead of the mean of the two ends' proposals (which would put both ends 2.5 links past the cloud)
    rng = np.random.default_rng(5)
    X = np.c_[np.arange(N) * L, np.zeros(N), np.full(N, R)]
    Y = np.c_[rng.uniform(-L / 2, (N - 1) * L + L / 2 - 5 * L, 300), rng.normal(0, 1e-3, 300), np.full(300, 2 * R)]
    Xr, seen = end_anchored_resample(X, Y, L, 2 * R + 0.005, hidden=lambda Q: np.zeros(len(Q), bool))
    assert seen == 1
    assert np.abs(Xr[:, 0] - X[:, 0]).max() < 0.003


def test_bad_input_raises():
    st = ObserverState(np.zeros((N, 3)), np.zeros((N, 3)), 1e-4)
    with pytest.raises(ValueError, match="Y"):
        observer_step(st, np.full((30, 3), np.nan), ObserverParams())
    with pytest.raises(ValueError, match="Y"):
        observer_step(st, np.zeros((30, 2)), ObserverParams())
    with pytest.raises(ValueError, match="method"):
        ObserverParams(method="icp").validate()
    with pytest.raises(ValueError, match="kp"):
        VirtualRopeParams(kp=0.0).validate()


def test_tiny_cloud_holds_the_estimate():
    X0 = _snake(0.0)[0]
    st = ObserverState(X0.copy(), np.ones_like(X0), 1e-4)
    new, info = observer_step(st, X0[:3], ObserverParams())
    assert not info.healthy and "min_points" in info.reason
    np.testing.assert_array_equal(new.X, X0)
    np.testing.assert_array_equal(new.V, 0.0)


def _point_cloud(Y):
    pc = PointCloud(len(Y), Fields(BaseField.kXYZs))
    pc.mutable_xyzs()[:] = np.asarray(Y, np.float32).T
    return pc


class _Clouds(LeafSystem):
    """Emits the synthetic cloud of the frame at the current time (frames at k · 0.1 s), or an empty cloud."""

    def __init__(self, empty=False):
        super().__init__()
        self._empty = empty
        self.DeclareAbstractOutputPort("cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

    def _calc(self, context, out):
        if self._empty:
            out.set_value(PointCloud(0))
            return
        k = int(round(context.get_time() / 0.1))
        Y, _ = _cloud(0.1 * k, np.random.default_rng(k))
        out.set_value(_point_cloud(np.vstack([Y, [[np.inf, np.inf, np.inf]]])))  # invalid pixels are dropped


def _run_system(empty, T=1.0):
    X0 = _snake(0.0)[0]
    b = DiagramBuilder()
    obs = b.AddSystem(SprObserver(X0))
    src = b.AddSystem(_Clouds(empty))
    b.Connect(src.get_output_port(), obs.GetInputPort("point_cloud"))
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(T)
    ctx = obs.GetMyContextFromRoot(sim.get_context())
    return X0, obs.GetOutputPort("node_positions").Eval(ctx).reshape(-1, 3), obs.GetOutputPort("healthy").Eval(ctx)


def test_leafsystem_matches_the_functions():
    X0, X_sys, healthy = _run_system(empty=False, T=1.05)  # events at 0.1 ... 1.0 s
    st = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    for k in range(1, 11):
        Y, Xt = _cloud(0.1 * k, np.random.default_rng(k))
        Y32 = Y.astype(np.float32).astype(float)  # the PointCloud stores float32
        st, _ = observer_step(st, Y32, ObserverParams())
    np.testing.assert_allclose(X_sys, st.X, atol=1e-9)
    assert healthy[0] == 1.0
    assert np.linalg.norm(X_sys - Xt, axis=1).mean() < 0.015


def test_leafsystem_holds_on_an_empty_cloud():
    X0, X_sys, healthy = _run_system(empty=True, T=0.35)
    np.testing.assert_array_equal(X_sys, X0)
    assert healthy[0] == 0.0


def test_reset_restarts_the_state():
    X0, _, _ = _run_system(empty=True, T=0.0)
    obs = SprObserver(X0)
    ctx = obs.CreateDefaultContext()
    ctx.get_mutable_discrete_state(3).SetFromVector([0.0])  # as after a held frame
    X1 = X0 + [0.1, -0.2, 0.0]
    obs.reset(ctx, X1, sigma2=2e-4)
    np.testing.assert_array_equal(obs.GetOutputPort("node_positions").Eval(ctx).reshape(-1, 3), X1)
    assert obs.GetOutputPort("healthy").Eval(ctx)[0] == 1.0
    with pytest.raises(ValueError, match="X0"):
        obs.reset(ctx, X1[:-1])
    with pytest.raises(ValueError, match="sigma2"):
        obs.reset(ctx, X1, sigma2=0.0)


def _crossing_chains():
    """A chain at spacing L whose end strand (along y, 2 cm higher) crosses over its first strand (along x) at the
    origin, seen from above: the first strand along x to (0.15, 0), a detour round to (0, -0.15), then up along y.
    Returns the nodes (N, 3) and the indices of the two nodes of each strand nearest the crossing."""
    from models.rope_shapes import chain_along

    z1 = R + 0.02
    curve = np.array([[-0.2, 0.0, R], [0.15, 0.0, R], [0.15, -0.15, z1], [0.0, -0.15, z1], [0.0, 0.25, z1]])
    X = chain_along(curve, L, 50)
    low = np.argsort(np.where(X[:, 2] < R + 1e-6, np.abs(X[:, 0]), np.inf))[:2]
    high = np.argsort(np.where(X[:, 2] > z1 - 1e-6, np.abs(X[:, 1]), np.inf))[:2]
    return X, np.sort(low), np.sort(high)


def test_separate_segments_pushes_a_crossing_apart_to_the_contact_distance():
    from leafsystems.deformable.observer import separate_segments

    X, low, high = _crossing_chains()
    P = X.copy()
    P[high.min() - 3:, 2] = R + 0.004  # the upper strand 4 mm above the lower one's axis: 6 mm into the 1 cm contact
    before = P.copy()
    separate_segments(P, 2 * R, L)
    assert P[high, 2].mean() - P[low, 2].mean() >= 2 * R - 1e-3  # apart by the contact distance, upper still up
    assert np.abs(P[:3] - before[:3]).max() == 0.0  # far nodes untouched
    # strands already 2 cm apart are left alone
    assert np.array_equal(separate_segments(X.copy(), 2 * R, L), X)


def test_self_contact_keeps_a_strand_from_being_pulled_through_another():
    # the target drags the upper strand 3 cm down through the lower one (as a registration that lost the over/under
    # order would); the lower strand's target is where it lies
    X, low, high = _crossing_chains()
    target = X.copy()
    target[X[:, 2] > R + 1e-6, 2] -= 0.03
    for contact in (True, False):
        rope = VirtualRopeParams(table_height=None, gravity=0.0, self_contact=contact)
        Xr, V = X.copy(), np.zeros_like(X)
        for _ in range(10):
            Xr, V = refine(target, Xr, V, 0.1, rope)
        gap = Xr[high, 2].mean() - Xr[low, 2].mean()  # the two strands' heights at the crossing
        if contact:
            assert gap > R / 2  # stopped on top of the lower strand (squeezed: the pull goes on)
        else:
            assert gap < -R  # pulled through it


def test_reacquire_end_reroutes_a_hidden_end_onto_the_strand_it_emerged_as():
    from leafsystems.deformable.observer import reacquire_end

    rng = np.random.default_rng(6)
    # the truth: 30 nodes along x, then 20 turning 90° toward +y (the end emerged from under an occluder, sideways)
    th = np.r_[np.zeros(30), np.full(20, np.pi / 2)]
    d = np.c_[np.cos(th), np.sin(th), np.zeros(N)] * L
    truth = np.cumsum(d, axis=0) + [0.0, 0.0, R]
    # the estimate: the first 30 nodes right, the rest carried straight on along x (the end prior's guess for a
    # hidden end); the camera sees links 0-29 and the re-emerged 40-49 (30-39 hidden)
    X = np.r_[truth[:30], truth[29] + np.outer(np.arange(1, 21), [L, 0.0, 0.0])]
    visible = np.r_[np.arange(0, 30), np.arange(40, 50)]
    Y = np.repeat(truth[visible], 4, axis=0) + rng.normal(0.0, 1e-3, (4 * len(visible), 3))
    far = 0.025
    Xr, end = reacquire_end(X, Y, L, far)
    assert end == N - 1
    # onto the emerged strand through the hidden part, within the node or so where the support ends (far of a point)
    assert np.linalg.norm(Xr[30:] - truth[30:], axis=1).max() < 1.5 * L
    assert np.linalg.norm(X[40:] - truth[40:], axis=1).min() > 0.1  # from far off
    np.testing.assert_array_equal(Xr[:30], X[:30])  # the seen part untouched


def test_reacquire_end_leaves_an_explained_cloud_and_sparse_outliers_alone():
    from leafsystems.deformable.observer import reacquire_end

    rng = np.random.default_rng(7)
    X = np.c_[np.arange(N) * L, np.zeros(N), np.full(N, R)]
    Y = np.repeat(X, 3, axis=0) + rng.normal(0.0, 1e-3, (3 * N, 3))
    assert reacquire_end(X, Y, L, 0.025)[1] is None
    outliers = np.c_[rng.uniform(-0.2, 1.2, 60), rng.uniform(-0.4, 0.4, 60), rng.uniform(0.0, 0.1, 60)]
    Xr, end = reacquire_end(X, np.vstack([Y, outliers]), L, 0.025)
    assert end is None and np.array_equal(Xr, X)


def test_remove_isolated_points_equals_a_brute_force_count_and_open3d():
    """A point is kept iff another point lies within the radius (neighbors = 1), or two (neighbors = 2): checked
    against the pairwise distances and against open3d's radius outlier filter."""
    import open3d as o3d

    from leafsystems.deformable.observer import remove_isolated_points

    rng = np.random.default_rng(3)
    Y, _ = _cloud(0.0, rng)
    Y = add_outliers(Y, rng, 0.5)
    D = np.linalg.norm(Y[:, None] - Y[None], axis=2)
    for neighbors in (1, 2):
        kept = remove_isolated_points(Y, 0.016, neighbors)
        expected = Y[(D <= 0.016).sum(axis=1) - 1 >= neighbors]
        np.testing.assert_array_equal(kept, expected)
        _, index = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Y)).remove_radius_outlier(
            nb_points=neighbors, radius=0.016)
        np.testing.assert_array_equal(kept, Y[np.asarray(index, int)])
    assert len(remove_isolated_points(Y, 0.016, 1)) < len(Y) - 50  # most of the 100 stray points go
    assert remove_isolated_points(np.zeros((0, 3)), 0.016, 1).shape == (0, 3)


def test_outlier_filter_halves_the_tracking_error_under_50_percent_outliers():
    """The sliding snake with as many uniform outliers as rope points (half the cloud), 40 frames: the observer with
    the 16 mm filter against the same observer without it, and against its own error on the clean clouds."""
    from dataclasses import replace

    def track(radius, ratio):
        p = replace(ObserverParams(), outlier_radius=radius)
        rng = np.random.default_rng(0)
        X0 = _snake(0.0)[0]
        st = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
        err = []
        for k in range(1, 41):
            Y, Xt = _cloud(0.1 * k, rng)
            st, info = observer_step(st, add_outliers(Y, rng, ratio), p)
            assert info.healthy
            err.append(np.linalg.norm(st.X - Xt, axis=1).mean())
        return float(np.mean(err))

    unfiltered, filtered, clean = track(0.0, 0.5), track(0.016, 0.5), track(0.016, 0.0)
    assert filtered < 0.7 * unfiltered, (filtered, unfiltered)
    assert filtered < 1.5 * clean, (filtered, clean)


def test_outlier_filter_parameters_are_checked():
    with pytest.raises(ValueError, match="outlier_radius"):
        ObserverParams(outlier_radius=-0.01).validate()
    with pytest.raises(ValueError, match="outlier_neighbors"):
        ObserverParams(outlier_neighbors=0).validate()
