"""The imitability measure: cross-validated R², grouped by demonstration, against planted data."""
import numpy as np
import pytest

from leafsystems.admittance.imitability import imitability


def _data(rng, hidden: bool, n_demos: int = 6, per: int = 120):
    X, Y, g = [], [], []
    A = rng.normal(size=(4, 6)) * 1e-3
    for k in range(n_demos):
        W = rng.normal(size=(per, 6))
        h = rng.normal(size=(per, 4)) * 1e-3  # what the learner does not see
        Y.append(h if hidden else W @ A.T + 1e-5 * rng.normal(size=(per, 4)))
        X.append(W)
        g.append(np.full(per, k))
    return np.vstack(X), np.vstack(Y), np.concatenate(g)


def test_a_function_of_the_inputs_is_imitable_and_a_hidden_one_is_not():
    rng = np.random.default_rng(0)
    rep = imitability(*_data(rng, hidden=False), n_components=3)
    assert np.all(rep.r2_gmr > 0.99) and np.all(rep.r2_knn > 0.75)
    rep = imitability(*_data(rng, hidden=True), n_components=3)
    assert np.all(rep.r2_gmr < 0.05) and np.all(rep.r2_knn < 0.05)  # nothing explained (over-fitting: < 0)
    assert rep.demonstrations == 6 and rep.samples == 720


def test_bad_inputs_are_refused():
    X, Y, g = _data(np.random.default_rng(1), hidden=False, n_demos=3, per=20)
    with pytest.raises(ValueError, match="groups"):
        imitability(X, Y, np.zeros(len(X)))
    with pytest.raises(ValueError, match="agree"):
        imitability(X, Y[:, :3], g)
