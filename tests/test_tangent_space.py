"""T-SPR (Sec. 7.4): Theorem 5 as a property test, round trips and closed-form transfers."""
import numpy as np
import pytest

from leafsystems.replanning.tangent_space import (curve_length, integrate_tangents, max_stretch, spr_transfer, tangent_angles,
                                       tangent_graph, tspr_transfer)


def _random_curve(rng, N):
    theta = np.cumsum(rng.normal(0.0, 0.4, N)) + rng.uniform(-np.pi, np.pi)
    delta = rng.uniform(0.005, 0.03, N)
    return integrate_tangents(rng.normal(0.0, 0.2, 2), theta, delta)


def _random_motion(rng, curve, T):
    """Training frames: the initial curve's angles blended toward a random target shape (inextensible)."""
    g = tangent_graph(curve)
    target = np.cumsum(rng.normal(0.0, 0.5, len(g.theta))) + rng.uniform(-np.pi, np.pi)
    alpha = np.linspace(0.0, 1.0, T)[:, None]
    return integrate_tangents(g.anchor, (1 - alpha) * g.theta + alpha * target, g.delta)


def _rot(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def test_theorem5_length_invariant_for_random_curves_and_motions():
    rng = np.random.default_rng(5)
    for trial in range(12):
        N, M, T = rng.integers(12, 30), rng.integers(12, 30), rng.integers(2, 6)
        train = _random_motion(rng, _random_curve(rng, N), T)
        test = _random_curve(rng, M)
        L_test = curve_length(test)
        i_G = int(rng.integers(1, N + 1))
        for method in ("tangent", "cartesian"):
            tr = tspr_transfer(train, test, i_G, method=method)
            assert tr.curves.shape == (T, M + 1, 2)
            np.testing.assert_allclose(curve_length(tr.curves), L_test, rtol=0, atol=1e-9)
            np.testing.assert_allclose(tr.curves[0], test, atol=1e-12)  # frame 1 is the test rope itself
            np.testing.assert_allclose(tr.curves[:, 0], np.broadcast_to(test[0], (T, 2)), atol=1e-15)
            # The grasp point can never be farther from the fixed end than the rope between them.
            ell = curve_length(test[: tr.grasp_vertex + 1])
            assert max_stretch(tr.grasp_path, test[0], ell) <= 1 + 1e-12
            assert 1 <= tr.grasp_vertex <= M
            np.testing.assert_allclose(tr.P.sum(axis=0), 1.0, atol=1e-12)


def test_integration_inverts_tangent_graph():
    rng = np.random.default_rng(6)
    for _ in range(20):
        c = _random_curve(rng, int(rng.integers(3, 40)))
        g = tangent_graph(c)
        np.testing.assert_allclose(integrate_tangents(g.anchor, g.theta, g.delta), c, atol=1e-12)
        np.testing.assert_allclose(g.length, curve_length(c), rtol=1e-14)
        np.testing.assert_allclose(g.s[0], g.delta[0] / 2)
        # Unwrapped: neighbouring angles differ by less than π and match the segment directions.
        d = np.diff(c, axis=0)
        assert np.all(np.abs(np.diff(g.theta)) < np.pi)
        np.testing.assert_allclose(np.cos(g.theta) * g.delta, d[:, 0], atol=1e-12)


def test_angles_unwrapped_over_time():
    # A straight rope spinning through ±π: the first segment's angle keeps increasing across frames.
    a = np.linspace(0.0, 3 * np.pi, 13)
    frames = np.stack([np.outer(np.arange(6), [np.cos(t), np.sin(t)]) for t in a])
    th = tangent_angles(frames)
    np.testing.assert_allclose(th, np.repeat(a[:, None], 5, axis=1), atol=1e-12)


def test_same_and_rotated_rope_reproduce_training():
    rng = np.random.default_rng(7)
    N = 20
    d = np.full(N, 0.02)
    th_L = np.r_[np.zeros(10), np.full(10, np.pi / 2)]
    alpha = np.linspace(0, 1, 4)[:, None]
    train = integrate_tangents(np.zeros(2), (1 - alpha) * th_L + alpha * np.pi / 2, d)
    for method in ("tangent", "cartesian"):
        tr = tspr_transfer(train, train[0], N, method=method)
        np.testing.assert_allclose(tr.curves, train, atol=1e-6)
        assert tr.grasp_vertex == N
    # A rotated test rope: the tangent-graph registration shifts θ, so the whole manipulation turns with the rope
    # (closed form: R train).  (7.6) copies absolute training angles, so it ends in training's direction instead.
    for a in rng.uniform(-1.0, 1.0, 3):
        R = _rot(a)
        tr = tspr_transfer(train, train[0] @ R.T, N, method="tangent")
        np.testing.assert_allclose(tr.curves, train @ R.T, atol=1e-6)
        tr6 = tspr_transfer(train, train[0] @ R.T, N, method="cartesian")
        np.testing.assert_allclose(tangent_angles(tr6.curves[-1]), np.pi / 2, atol=1e-3)


def test_spr_baseline_overstretches_where_tspr_does_not():
    # Fig. 7.11: L with equal legs → vertical line at training; the test L has legs 0.12 / 0.28 m.
    N = 20
    d = np.full(N, 0.02)
    th_L = np.r_[np.zeros(10), np.full(10, np.pi / 2)]
    alpha = np.linspace(0, 1, 4)[:, None]
    train = integrate_tangents(np.zeros(2), (1 - alpha) * th_L + alpha * np.pi / 2, d)
    test = integrate_tangents(np.zeros(2), np.r_[np.zeros(6), np.full(14, np.pi / 2)], d)
    frames, j_G, path, _ = spr_transfer(train, test, N)
    assert j_G == N
    assert max_stretch(path, test[0], 0.4) > 1.05  # SPR: the grasp goes beyond the rope's reach
    tr = tspr_transfer(train, test, N)
    assert max_stretch(tr.grasp_path, test[0], 0.4) <= 1 + 1e-12
    np.testing.assert_allclose(tangent_angles(tr.curves[-1]), np.pi / 2, atol=0.02)  # straight and vertical


def test_bad_input_raises():
    c = np.column_stack([np.arange(10.0), np.zeros(10)])
    with pytest.raises(ValueError, match="zero-length"):
        tangent_graph(np.vstack([c, c[-1:]]))
    with pytest.raises(ValueError, match="grasp_vertex"):
        tspr_transfer(c[None], c, 0)
    with pytest.raises(ValueError, match="method"):
        tspr_transfer(c[None], c, 3, method="cpd")
    with pytest.raises(ValueError, match="train_frames"):
        tspr_transfer(np.full((2, 10, 2), np.nan), c, 3)
    with pytest.raises(ValueError, match="delta"):
        integrate_tangents(np.zeros(2), np.zeros(3), np.array([1.0, 0.0, 1.0]))
