"""The observer's first estimate from the first cloud (leafsystems.deformable.initialization): synthetic ropes."""
import numpy as np
import pytest

from leafsystems.deformable.initialization import initial_nodes
from models.rope_shapes import polyline_nodes

N, L, R = 50, 0.02, 0.005


def _rope(rng):
    """Link centres (N, 3) of a random planar rope at height R and its top-surface cloud (400, 3) with 2 mm noise,
    spanning the rope's whole length N L (link end to link end)."""
    head = np.cumsum(rng.normal(0.0, 0.12, N)) + rng.uniform(-3, 3)
    X = np.c_[polyline_nodes(rng.uniform(-0.2, 0.2, 2), head, L), np.full(N, R)]
    ends = np.vstack([X[0] - 0.5 * (X[1] - X[0]), X, X[-1] + 0.5 * (X[-1] - X[-2])])
    s = np.linspace(0.0, N + 1, 400)
    P = np.stack([np.interp(s, np.arange(N + 2), ends[:, k]) for k in range(3)], axis=1)
    P += rng.normal(0.0, 0.002, P.shape)
    P[:, 2] = 2 * R
    return X, P


def test_initial_nodes_recover_a_flat_rope_from_its_cloud():
    rng = np.random.default_rng(0)
    errs, base = [], []
    for _ in range(5):
        X, P = _rope(rng)
        Xe = initial_nodes(rng.permutation(P), N, L, first_end_near=X[0], surface_offset=R)
        errs.append(np.linalg.norm(Xe - X, axis=1).mean())
        line = X[0] + np.linspace(0.0, 1.0, N)[:, None] * (X[-1] - X[0])  # the chord through the true end nodes
        base.append(np.linalg.norm(line - X, axis=1).mean())
        # node spacing is the link length
        assert np.allclose(np.linalg.norm(np.diff(Xe, axis=0), axis=1), L, atol=0.2 * L)
    assert max(errs) < 0.005, errs
    assert min(base) > 0.01, base  # the baseline: the chord through the true ends is off by more than 1 cm


def test_the_end_convention_orders_the_nodes():
    rng = np.random.default_rng(1)
    X, P = _rope(rng)
    near_last = initial_nodes(P, N, L, first_end_near=X[-1], surface_offset=R)
    assert np.linalg.norm(near_last[::-1] - X, axis=1).mean() < 0.005
    default = initial_nodes(P, N, L)  # node 0 is the end with the smaller x
    assert default[0, 0] <= default[-1, 0]


def test_a_gap_in_the_cloud_is_bridged():
    rng = np.random.default_rng(2)
    X, P = _rope(rng)
    keep = np.ones(len(P), bool)
    keep[160:240] = False  # 20 % of the points, one piece in the middle
    Xe = initial_nodes(P[keep], N, L, first_end_near=X[0], surface_offset=R)
    assert np.linalg.norm(Xe - X, axis=1).mean() < 0.01


def test_stray_points_are_dropped_before_the_tree():
    rng = np.random.default_rng(4)
    X, P = _rope(rng)
    lo, hi = P.min(axis=0) - 0.1, P.max(axis=0) + 0.1
    stray = rng.uniform(lo, hi, (200, 3))  # 50 % uniform outliers over the rope's box, as the tracking scenario's
    stray[:, 2] = rng.uniform(0.0, 0.05, 200)
    Y = np.vstack([P, stray])
    good = initial_nodes(Y, N, L, first_end_near=X[0], surface_offset=R)
    raw = initial_nodes(Y, N, L, first_end_near=X[0], surface_offset=R, cluster_eps=None)
    assert np.linalg.norm(good - X, axis=1).mean() < 0.006
    assert np.linalg.norm(raw - X, axis=1).mean() > 0.02  # without the filter the tree runs through the strays


@pytest.mark.parametrize("kw, name", [(dict(n_nodes=1), "n_nodes"), (dict(link_length=0.0), "link_length"),
                                      (dict(surface_offset=-1.0), "surface_offset"),
                                      (dict(first_end_near=[0.0, 1.0]), "first_end_near"),
                                      (dict(Y=np.zeros((10, 3))), "Y")])
def test_bad_inputs_name_the_argument(kw, name):
    _, P = _rope(np.random.default_rng(3))
    args = dict(Y=P, n_nodes=N, link_length=L) | kw
    with pytest.raises(ValueError, match=name):
        initial_nodes(**args)
