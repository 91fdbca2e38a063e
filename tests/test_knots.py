"""Knot verification (leafsystems.deformable.knots): the Alexander polynomial on synthetic unknots, trefoils,
figure-eights and torus knots, closed and as open ropes with their ends pulled apart."""
import numpy as np
import pytest

from leafsystems.deformable.knots import _det, alexander_polynomial, close_rope, crossings, knot_type

T = np.linspace(0.0, 2 * np.pi, 200, endpoint=False)
TREFOIL = np.c_[np.sin(T) + 2 * np.sin(2 * T), np.cos(T) - 2 * np.cos(2 * T), -np.sin(3 * T)]
FIGURE_EIGHT = np.c_[(2 + np.cos(2 * T)) * np.cos(3 * T), (2 + np.cos(2 * T)) * np.sin(3 * T), np.sin(4 * T)]
WOBBLY_CIRCLE = np.c_[np.cos(T), np.sin(T), 0.3 * np.sin(5 * T)]
TORUS_2_5 = np.c_[(np.cos(5 * T) + 2) * np.cos(2 * T), (np.cos(5 * T) + 2) * np.sin(2 * T), -np.sin(5 * T)]


def _open(V, cut, tail=3.0):
    """V (closed) cut open before index ``cut``, both ends pulled out radially by ``tail`` (a rope's free ends)."""
    W = np.roll(V, -cut, axis=0)
    c = V.mean(axis=0)
    s = np.linspace(0.0, tail, 20)[1:, None]
    out = []
    for p in (W[0], W[-1]):
        r = np.r_[(p - c)[:2] / np.linalg.norm((p - c)[:2]), 0.0]
        out.append(p + s * r)
    return np.vstack([out[0][::-1], W, out[1]])


@pytest.mark.parametrize("V, delta", [(WOBBLY_CIRCLE, (1,)), (TREFOIL, (1, -1, 1)), (FIGURE_EIGHT, (-1, 3, -1)),
                                      (TORUS_2_5, (1, -1, 1, -1, 1))])
def test_alexander_polynomial_of_closed_knots_in_any_view(V, delta):
    for seed in range(4):
        assert alexander_polynomial(V, seed=seed) == delta


def test_the_mirror_and_a_resampling_do_not_change_it():
    assert alexander_polynomial(TREFOIL * [1, 1, -1]) == (1, -1, 1)
    assert alexander_polynomial(FIGURE_EIGHT[::3]) == (-1, 3, -1)


@pytest.mark.parametrize("V, name", [(TREFOIL, "trefoil"), (FIGURE_EIGHT, "figure_eight")])
@pytest.mark.parametrize("cut", [10, 37, 120, 150])
def test_open_ropes_with_their_ends_pulled_apart(V, name, cut):
    got, _, agreement = knot_type(_open(V, cut))
    assert got == name
    assert agreement >= 0.8


def test_a_loop_that_only_looks_knotted_is_an_unknot():
    # the trefoil with one crossing switched (its under strand lifted over): the same picture from above, no knot
    cr = crossings(TREFOIL)
    assert len(cr) == 3
    _, p_under, _ = cr[0]
    V = TREFOIL.copy()
    i = np.arange(len(V))
    d = np.minimum(np.abs(i - p_under), len(V) - np.abs(i - p_under))
    V[:, 2] += 3.0 * np.where(d < 12, np.cos(0.5 * np.pi * d / 12) ** 2, 0.0)
    assert len(crossings(V)) == 3  # still three crossings seen from above
    assert knot_type(V, closed=True)[0] == "unknot"
    assert knot_type(_open(V, 60))[0] == "unknot"


def test_a_straight_rope_and_a_shaken_one_are_unknots():
    s = np.linspace(0.0, 1.0, 50)
    assert knot_type(np.c_[s, 0.1 * np.sin(9 * s), np.zeros(50)])[0] == "unknot"
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(0.0, 0.01, (50, 3)), axis=0) + np.c_[s, np.zeros((50, 2))]
    assert knot_type(walk)[0] == "unknot"  # small wiggles about a line tie nothing


def test_integer_determinant_is_exact():
    # [[1-t, t], [-1, 1-t]]: (1-t)^2 + t = 1 - t + t^2
    assert _det([[[1, -1], [0, 1]], [[-1], [1, -1]]]) == [1, -1, 1]
    assert _det([[[2]]]) == [2]


def test_bad_inputs():
    with pytest.raises(ValueError, match="V"):
        alexander_polynomial(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="direction"):
        close_rope(TREFOIL[:50], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="closures"):
        knot_type(TREFOIL[:50], closures=0)
    with pytest.raises(ValueError, match="meets itself"):
        alexander_polynomial(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 0], [1, 1, 0]], float))
