"""Demonstration processing (Sec. 3.2): Eq. 3.1, synchronisation, smoothing, DTW, CSV, training data."""
import itertools
from functools import lru_cache

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from leafsystems.admittance.demonstration import (Demonstration, SyncedDemonstration, dtw, load_demonstration_csv,
                                       moving_average, process, save_demonstration_csv, synchronize, training_data,
                                       warp_onto, wrench_to_tcp)
from leafsystems.admittance.gmr import fit_gmr


def eq_3_1_printed(w_S_FM, p):
    """Eq. (3.1) exactly as printed, on the dissertation's order [F; M]."""
    x, y, z = p
    T = np.eye(6)
    T[3:, :3] = [[0, z, -y], [-z, 0, x], [y, -x, 0]]
    return T @ w_S_FM


def random_demo(rng, duration=1.0, X_MTcp=None, t0_w=0.0, t0_v=0.0):
    t_w = t0_w + np.arange(int(duration * 1000)) / 1000.0
    t_v = t0_v + np.arange(int(duration * 960)) / 960.0
    return Demonstration(t_w, rng.normal(size=(t_w.size, 6)), t_v, rng.normal(size=(t_v.size, 6)),
                         X_MTcp if X_MTcp is not None else RigidTransform([0.001, -0.002, 0.1]),
                         {"operator": "test", "trial": 3})


# ---------------------------------------------------------------------------------------------------------------
# Eq. 3.1
# ---------------------------------------------------------------------------------------------------------------
def test_eq_3_1_hand_computed_case():
    # Sensor 0.1 m above the TCP along z_M, TCP offset 0.02 m along x_M.  A pure force f = (1, 0, 2) N at the
    # sensor origin: about the TCP, τ = −p × f = −(0.02, 0, 0.1) × (1, 0, 2) = −(0·2 − 0.1·0, 0.1·1 − 0.02·2, 0)
    # = (0, −0.06, 0) N·m.
    w = wrench_to_tcp([0, 0, 0, 1.0, 0, 2.0], RigidTransform([0.02, 0.0, 0.1]))
    np.testing.assert_allclose(w, [0, -0.06, 0, 1.0, 0, 2.0], atol=1e-15)


def test_eq_3_1_matches_printed_matrix_and_rotates():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p = rng.normal(scale=0.1, size=3)
        W_S = rng.normal(size=(5, 6))  # [τ; f]
        W_T = wrench_to_tcp(W_S, RigidTransform(p))
        printed = np.array([eq_3_1_printed(np.r_[w[3:], w[:3]], p) for w in W_S])  # [F; M]
        np.testing.assert_allclose(W_T, np.c_[printed[:, 3:], printed[:, :3]], atol=1e-12)
        # With a rotation: the same physical wrench expressed in the rotated TCP frame.
        R = RotationMatrix(RollPitchYaw(rng.normal(size=3)))
        W_R = wrench_to_tcp(W_S, RigidTransform(R, p))
        Rt = R.matrix().T
        np.testing.assert_allclose(W_R, np.c_[W_T[:, :3] @ Rt.T, W_T[:, 3:] @ Rt.T], atol=1e-12)
    with pytest.raises(ValueError, match="W_S"):
        wrench_to_tcp(np.zeros((3, 5)), RigidTransform())


# ---------------------------------------------------------------------------------------------------------------
# Synchronisation and smoothing
# ---------------------------------------------------------------------------------------------------------------
def test_synchronize_reproduces_linear_signal():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=6), rng.normal(size=6)
    c, d = rng.normal(size=6), rng.normal(size=6)
    t_w = 0.0013 + np.arange(1000) / 1000.0
    t_v = 0.0 + np.arange(960) / 960.0
    t, W, V = synchronize(t_w, a + np.outer(t_w, b), t_v, c + np.outer(t_v, d))
    assert t[0] == pytest.approx(0.0013) and t[-1] <= min(t_w[-1], t_v[-1])
    np.testing.assert_allclose(np.diff(t), 1 / 960.0, rtol=1e-9)  # default: the lower rate
    np.testing.assert_allclose(W, a + np.outer(t, b), atol=1e-12)
    np.testing.assert_allclose(V, c + np.outer(t, d), atol=1e-12)
    t2, _, _ = synchronize(t_w, a + np.outer(t_w, b), t_v, c + np.outer(t_v, d), rate=500.0)
    np.testing.assert_allclose(np.diff(t2), 2e-3, rtol=1e-9)
    with pytest.raises(ValueError, match="overlap"):
        synchronize(t_w, np.zeros((1000, 6)), t_v + 5.0, np.zeros((960, 6)))


def test_moving_average_constant_linear_and_noise():
    rng = np.random.default_rng(3)
    const = np.full((50, 3), 2.5)
    np.testing.assert_allclose(moving_average(const, 7), const, atol=1e-13)
    line = np.outer(np.arange(50.0), [1.0, -2.0]) + 3.0
    np.testing.assert_allclose(moving_average(line, 9), line, atol=1e-11)  # symmetric shrinking ends
    for k in (5, 11, 31):
        x = rng.normal(size=200_000)
        y = moving_average(x, k)[k:-k]
        assert np.var(y) * k == pytest.approx(np.var(x), rel=0.05)
    # Window in seconds: 0.011 s at 1 kHz is 11 samples.
    x = rng.normal(size=1000)
    np.testing.assert_array_equal(moving_average(x, window_s=0.011, dt=1e-3), moving_average(x, 11))
    # Ends are the average of the samples available symmetrically: sample 1 of a window-5 filter averages 0..2.
    np.testing.assert_allclose(moving_average(x, 5)[[0, 1, 2]], [x[0], x[:3].mean(), x[:5].mean()])
    with pytest.raises(ValueError, match="odd"):
        moving_average(x, 4)
    with pytest.raises(ValueError, match="NaN"):
        moving_average(np.r_[1.0, np.nan, 2.0], 3)


# ---------------------------------------------------------------------------------------------------------------
# DTW
# ---------------------------------------------------------------------------------------------------------------
def brute_force_dtw(a, b, band=None):
    """Minimum over every monotone path (steps (1,0), (0,1), (1,1)) of Σ‖a_i − b_j‖, by explicit enumeration."""
    n, m = len(a), len(b)
    s = (n - 1) / (m - 1)

    def admissible(i, j):
        return band is None or abs(i - j * s) <= band

    @lru_cache(maxsize=None)
    def paths(i, j):
        if (i, j) == (n - 1, m - 1):
            return [((i, j),)]
        out = []
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            if i + di < n and j + dj < m and admissible(i + di, j + dj):
                out += [((i, j),) + p for p in paths(i + di, j + dj)]
        return out

    costs = [sum(np.linalg.norm(a[i] - b[j]) for i, j in p) for p in paths(0, 0)]
    return min(costs), len(costs)


def test_dtw_equals_brute_force():
    rng = np.random.default_rng(4)
    n_paths = 0
    for n, m, band in itertools.product((1, 3, 5), (2, 4, 6), (None, 1.0, 2.0)):
        if band is not None and band < max(1.0, (n - 1) / (m - 1) / 2):
            with pytest.raises(ValueError, match="band must be"):
                dtw(rng.normal(size=(n, 2)), rng.normal(size=(m, 2)), band=band)
            continue
        for _ in range(3):
            a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
            res = dtw(a, b, band=band)
            best, count = brute_force_dtw(a, b, band)
            assert res.cost == pytest.approx(best, rel=1e-12)
            n_paths += count
            # The returned path is admissible and its cost is the reported one.
            p = res.path
            assert tuple(p[0]) == (0, 0) and tuple(p[-1]) == (n - 1, m - 1)
            steps = np.diff(p, axis=0)
            assert np.all((steps >= 0) & (steps <= 1)) and np.all(steps.sum(axis=1) >= 1)
            assert res.cost == pytest.approx(np.linalg.norm(a[p[:, 0]] - b[p[:, 1]], axis=1).sum(), rel=1e-12)
    assert n_paths > 1000  # the enumeration compared against many alternatives


def test_dtw_recovers_time_stretch():
    f = lambda s: np.c_[np.sin(2 * np.pi * s), np.cos(3 * np.pi * s) + s]  # a curve that never revisits itself
    for stretch in (1.5, 0.7, 2.0):
        n = 400
        m = int(round(n * stretch))
        a, b = f(np.linspace(0, 1, n)), f(np.linspace(0, 1, m))
        for band in (None, 10.0):
            res = dtw(a, b, band=band)
            i, j = res.path[:, 0], res.path[:, 1]
            # Sample j of b is time j/(m−1), sample i of a is i/(n−1): the true warp is i = j (n−1)/(m−1).
            assert np.max(np.abs(i - j * (n - 1) / (m - 1))) <= 1.0
            slope = np.polyfit(j, i, 1)[0]
            assert slope == pytest.approx((n - 1) / (m - 1), rel=0.01)
    with pytest.raises(ValueError, match="band"):
        dtw(a, b, band=0.5)
    with pytest.raises(ValueError, match="b must"):
        dtw(a, np.zeros((5, 3)))


def test_warp_onto_reference_time_base():
    f = lambda s: np.c_[np.sin(2 * np.pi * s), np.cos(3 * np.pi * s) + s, s ** 2, np.sin(s), s, -s]
    t_ref = np.arange(500) / 960.0
    t_slow = np.arange(800) / 960.0
    ref = SyncedDemonstration(t_ref, f(t_ref / t_ref[-1]), 2 * f(t_ref / t_ref[-1]), {})
    slow = SyncedDemonstration(t_slow, f(t_slow / t_slow[-1]), 2 * f(t_slow / t_slow[-1]), {"trial": 7})
    out = warp_onto(slow, ref, band=30.0)
    np.testing.assert_array_equal(out.t, ref.t)
    assert out.metadata["trial"] == 7 and out.metadata["dtw_cost"] >= 0
    # Each reference instant gets the slow demo's samples of the same phase (one sample spacing of the slow demo).
    step = np.max(np.abs(np.diff(slow.W, axis=0)))
    assert np.max(np.abs(out.W - ref.W)) <= step
    assert np.max(np.abs(out.V - ref.V)) <= 2 * step


# ---------------------------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    X = RigidTransform(RotationMatrix(RollPitchYaw(0.1, -0.2, 0.3)), [0.001, 0.002, 0.12])
    demo = random_demo(rng, 0.2, X)
    path = tmp_path / "sub" / "demo.csv"
    save_demonstration_csv(path, demo)
    back = load_demonstration_csv(path)
    for name in ("t_w", "W_S", "t_v", "V"):
        np.testing.assert_array_equal(getattr(back, name), getattr(demo, name))
    np.testing.assert_allclose(back.X_MTcp.GetAsMatrix4(), X.GetAsMatrix4(), atol=1e-15)
    assert back.metadata == demo.metadata
    assert [p.name for p in path.parent.iterdir()] == ["demo.csv"]  # no temp file left behind
    X2 = RigidTransform([0, 0, 0.2])
    assert np.allclose(load_demonstration_csv(path, X_MTcp=X2).X_MTcp.translation(), [0, 0, 0.2])
    demo.metadata["bad"] = object()
    with pytest.raises(ValueError, match="metadata must be JSON"):
        save_demonstration_csv(path, demo)
    assert load_demonstration_csv(path).metadata == {"operator": "test", "trial": 3}  # old file intact


GOOD = ("# X_MTcp: 0 0 0.1 1 0 0 0\n"
        "stream,t,c0,c1,c2,c3,c4,c5\n"
        "wrench,0.000,0,0,0,0,0,1\n"
        "twist,0.000,0,0,0,0,0,0.01\n"
        "wrench,0.001,0,0,0,0,0,1\n"
        "twist,0.00104,0,0,0,0,0,0.01\n")


@pytest.mark.parametrize("text, message", [
    (GOOD.replace("stream,t,c0,c1,c2,c3,c4,c5", "stream,t,c0,c1,c2,c3,c4"), r"csv:2: expected the header"),
    (GOOD.replace("wrench,0.001,0,0,0,0,0,1", "wrench,0.001,0,0,0,0,1"), r"csv:5: expected 8 columns"),
    (GOOD.replace("wrench,0.001,0,0,0,0,0,1", "wrench,0.001,0,0,abc,0,0,1"), r"csv:5: non-numeric value 'abc'"),
    (GOOD.replace("wrench,0.001,0,0,0,0,0,1", "wrench,0.001,0,0,nan,0,0,1"), r"csv:5: NaN"),
    (GOOD.replace("wrench,0.001,0,0,0,0,0,1", "wrench,0.000,0,0,0,0,0,1"), r"csv:5: wrench time .* not increase"),
    (GOOD.replace("twist,0.00104", "force,0.00104"), r"csv:6: unknown stream 'force'"),
    (GOOD.replace("twist,0.00104,0,0,0,0,0,0.01\n", ""), r"twist stream needs ≥ 2 samples"),
    (GOOD.replace("# X_MTcp: 0 0 0.1 1 0 0 0\n", ""), r"no '# X_MTcp:' line"),
    (GOOD.replace("0 0 0.1 1 0 0 0", "0 0 0.1 2 0 0 0"), r"csv:1: X_MTcp .* unit quaternion"),
    ("# only a comment\n", r"no header line"),
])
def test_malformed_csv_raises(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_demonstration_csv(path)


def test_good_csv_parses(tmp_path):
    path = tmp_path / "good.csv"
    path.write_text(GOOD)
    d = load_demonstration_csv(path)
    np.testing.assert_array_equal(d.t_v, [0.0, 0.00104])
    np.testing.assert_array_equal(d.W_S[:, 5], [1.0, 1.0])


# ---------------------------------------------------------------------------------------------------------------
# Demonstration validation, processing, training data
# ---------------------------------------------------------------------------------------------------------------
def test_demonstration_rejects_bad_input():
    t = np.arange(10) / 1000.0
    with pytest.raises(ValueError, match="W_S must have shape"):
        Demonstration(t, np.zeros((10, 5)), t, np.zeros((10, 6)))
    with pytest.raises(ValueError, match="t_v must increase"):
        Demonstration(t, np.zeros((10, 6)), t[::-1], np.zeros((10, 6)))
    with pytest.raises(ValueError, match="V contains NaN"):
        Demonstration(t, np.zeros((10, 6)), t, np.full((10, 6), np.nan))


def test_process_and_training_data_shapes():
    rng = np.random.default_rng(6)
    demos = [random_demo(rng, dur) for dur in (0.5, 0.6, 0.7)]
    s = process(demos[0], window=5)
    assert s.W.shape == s.V.shape == (s.t.size, 6)
    # Processing is Eq. 3.1 then interpolation then smoothing; on the raw samples' common clock the wrench is the
    # interpolation of the TCP wrench.
    t, W, _ = synchronize(demos[0].t_w, wrench_to_tcp(demos[0].W_S, demos[0].X_MTcp), demos[0].t_v, demos[0].V)
    np.testing.assert_allclose(process(demos[0]).W, W)
    np.testing.assert_allclose(s.W, moving_average(W, 5))
    W_all, V_all = training_data(demos, window_s=0.005)
    n_total = sum(process(d).t.size for d in demos)
    assert W_all.shape == (n_total, 6) and V_all.shape == (n_total, 4)
    # V columns are [v_x, v_y, ω_x, ω_y] of the twist [ω; v].
    s0 = process(demos[0], window_s=0.005)
    np.testing.assert_allclose(V_all[:s0.t.size], s0.V[:, [3, 4, 0, 1]])
    # Aligned on demo 0: every demonstration now has demo 0's length.
    W_al, V_al = training_data(demos, window=5, reference=0, band=200.0)
    assert W_al.shape == (3 * s.t.size, 6) and V_al.shape == (3 * s.t.size, 4)
    # The layout is what fit_gmr takes.
    m = fit_gmr(W_all, V_all, n_components=3, random_state=0)
    assert m.predict(W_all[:4]).shape == (4, 4)
    with pytest.raises(ValueError, match="at least one"):
        training_data([])
    with pytest.raises(ValueError, match="reference"):
        training_data(demos, reference=5)


def phase_profile(p):
    """A contact-wrench profile over the insertion phase p ∈ [0, 1] ([τ; f] at the TCP, in T)."""
    contact = 1 / (1 + np.exp(-(p - 0.3) * 25))
    return np.c_[0.05 * np.sin(2 * np.pi * p), -0.03 * contact, 0 * p, 1.5 * np.cos(3 * p), -0.8 * p,
                 -6.0 * contact]


def recorded_demo(rng, duration, X_MTcp):
    """A demonstration that goes through the same phases in ``duration`` seconds, recorded at 1 kHz / 960 Hz with
    Mini45-resolution noise (1/752 N·m, 1/16 N)."""
    t_w = np.arange(int(duration * 1000)) / 1000.0
    t_v = 0.0004 + np.arange(int(duration * 960)) / 960.0
    W_T = phase_profile(t_w / duration)
    W_S = wrench_to_tcp(W_T, X_MTcp.inverse())  # Eq. 3.1 run backwards: the reading at the sensor
    V = np.c_[0.02 * np.sin(np.pi * t_v / duration), np.zeros((t_v.size, 4)), np.full(t_v.size, 0.02 / duration)]
    noise = rng.normal(size=W_S.shape) * np.r_[[1 / 752] * 3, [1 / 16] * 3]
    return Demonstration(t_w, W_S + noise, t_v, V, X_MTcp, {"duration": duration})


def test_pipeline_aligns_demonstrations_of_different_speeds():
    rng = np.random.default_rng(7)
    X = RigidTransform(RotationMatrix(RollPitchYaw(0.0, 0.0, 0.4)), [0.002, -0.001, 0.11])
    # Eq. 3.1 with the inverse pose undoes Eq. 3.1.
    W = rng.normal(size=(10, 6))
    np.testing.assert_allclose(wrench_to_tcp(wrench_to_tcp(W, X), X.inverse()), W, atol=1e-12)
    ref = process(recorded_demo(rng, 1.0, X), window_s=0.011)
    slow = process(recorded_demo(rng, 1.7, X), window_s=0.011)
    # Processing recovered the TCP wrench profile: force noise 1/16 N averaged over 11 samples ≈ 0.019 N.
    err_f = np.sqrt(np.mean((ref.W[:, 3:] - phase_profile(ref.t)[:, 3:]) ** 2))
    assert 0.01 < err_f < 0.03
    warped = warp_onto(slow, ref, band=0.5 * ref.t.size)
    # The same instants of the slow demo without warping are far off; warped, it is near the noise level.
    k = ref.t.size
    err_by_index = np.sqrt(np.mean((slow.W[:k, 3:] - ref.W[:, 3:]) ** 2))
    err_aligned = np.sqrt(np.mean((warped.W[:, 3:] - phase_profile(ref.t)[:, 3:]) ** 2))
    assert err_aligned < 2 * err_f and 20 * err_aligned < err_by_index
    # Warping keeps each (w, ẋ) pair of the slow demo: its velocities stay its own (0.02/1.7 m/s feed).
    np.testing.assert_allclose(warped.V[:, 5], 0.02 / 1.7, rtol=1e-9)
