"""Wire-harness failure detection (Fig. 6.19): the checks on synthetic wires, the board layout, and one routed trial
with a planted drop that the observer must catch and the redo must fix."""
import numpy as np
import pytest

from leafsystems.deformable.harness import arc_lengths, assess, node_at_arc, passage
from models.wire_board import FixtureSpec, random_layout

ANCHOR = np.array([0.0, 0.0])
SLOTS = np.array([[0.2, 0.1], [0.4, -0.1]])


def _wire(points, n=60, z=0.005):
    """A polyline of n nodes through ``points`` (K, 2), at height z."""
    P = np.asarray(points, float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    t = np.linspace(0.0, s[-1], n)
    return np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1]), np.full(n, z)]


def _check(X):
    return assess(X, ANCHOR, SLOTS, seat_tolerance=0.012, post_height=0.025, slack_ratio=1.2)


def test_taut_wire_through_every_slot_passes():
    v = _check(_wire([ANCHOR, *SLOTS, [0.6, 0.0]]))
    assert v.seated.all() and not v.loose.any() and v.ok.all()
    assert np.allclose(v.ratio, 1.0, atol=0.01)


def test_dropped_wire_fails_only_its_fixture():
    off = SLOTS[1] + [0.0, -0.04]  # laid 4 cm beside fixture 1
    v = _check(_wire([ANCHOR, SLOTS[0], off, [0.6, 0.0]]))
    assert v.seated.tolist() == [True, False]
    assert v.passages[1].distance > 0.02  # the polyline's nearest approach: on the segment towards the dropped point
    # a wire 1 cm off is still in the tolerance, 1.3 cm off is not
    assert _check(_wire([ANCHOR, SLOTS[0], SLOTS[1] + [0.0, 0.010], [0.6, 0.0]])).seated[1]
    assert not _check(_wire([ANCHOR, SLOTS[0], SLOTS[1] + [0.0, 0.013], [0.6, 0.0]])).seated[1]


def test_wire_above_the_posts_is_not_seated():
    X = _wire([ANCHOR, *SLOTS, [0.6, 0.0]])
    X[:, 2] = 0.04
    assert not _check(X).seated.any()


def test_slack_span_is_loose_and_only_that_one():
    bulge = [SLOTS[0], [0.3, 0.1], [0.35, -0.02], [0.3, -0.1], SLOTS[1]]  # a loop of extra wire in span 1
    v = _check(_wire([ANCHOR, *bulge, [0.6, 0.0]], n=120))
    assert v.seated.all()
    assert v.loose.tolist() == [False, True] and v.ratio[1] > 1.3
    assert v.ok.tolist() == [True, False]


def test_wire_routed_out_of_order_is_loose():
    v = _check(_wire([ANCHOR, SLOTS[1], SLOTS[0]]))  # passes fixture 1 before fixture 0
    assert v.loose[1] and np.isinf(v.ratio[1])


def test_wire_passing_a_fixture_out_of_route_order_does_not_seat_it():
    """The wire passes through fixture 1's slot before it reaches the connector, then through fixture 0 and away
    from fixture 1: fixture 1's passage is sought beyond fixture 0's along the wire, so it is not seated."""
    wire = _wire([[0.45, -0.1], ANCHOR, SLOTS[0], [0.5, 0.3]], n=120)  # through fixture 1 before the anchor only
    v = assess(wire, ANCHOR, SLOTS, 0.012, 0.025, 1.2, anchor_arc=passage(wire, ANCHOR).arc)
    assert v.seated.tolist() == [True, False]
    assert passage(wire, SLOTS[1]).distance < 0.012  # overall, the part before the anchor would seat it


def test_passage_and_arc_helpers():
    X = _wire([[0.0, 0.0], [1.0, 0.0]], n=11, z=0.0)
    assert arc_lengths(X)[-1] == pytest.approx(1.0)
    p = passage(X, [0.43, 0.02])
    assert p.distance == pytest.approx(0.02) and p.arc == pytest.approx(0.43) and p.node == 4
    assert node_at_arc(X, 0.71) == 7


def test_bad_arguments_raise_value_errors_naming_them():
    X = _wire([ANCHOR, *SLOTS])
    with pytest.raises(ValueError, match="seat_tolerance"):
        assess(X, ANCHOR, SLOTS, seat_tolerance=0.0, post_height=0.025, slack_ratio=1.2)
    with pytest.raises(ValueError, match="slack_ratio"):
        assess(X, ANCHOR, SLOTS, seat_tolerance=0.01, post_height=0.025, slack_ratio=float("nan"))
    with pytest.raises(ValueError, match="X"):
        passage(np.zeros((1, 3)), [0.0, 0.0])
    with pytest.raises(ValueError, match="count"):
        random_layout(np.random.default_rng(0), count=0)
    with pytest.raises(ValueError, match="spacing"):
        random_layout(np.random.default_rng(0), spacing=(0.2, 0.1))


def test_random_layout_zigzags_along_x():
    lay = random_layout(np.random.default_rng(3), 4)
    assert lay.slots.shape == (4, 2) and np.all(np.diff(lay.route[:, 0]) > 0.1)
    assert np.all(np.sign(lay.slots[:, 1]) == [1, -1, 1, -1])
    assert np.allclose(np.linalg.norm(lay.axes, axis=1), 1.0)
    assert FixtureSpec().post_offset > FixtureSpec().half_width > FixtureSpec().wire_radius
    short = random_layout(np.random.default_rng(3), 4, max_route=0.8)
    assert short.span_lengths().sum() <= 0.8
    with pytest.raises(ValueError, match="max_route"):
        random_layout(np.random.default_rng(3), 4, max_route=0.1)


def test_planted_drop_is_detected_and_redone():
    """One fixture, a 0.5 m wire: the planted drop leaves the truth failed, the estimate flags it, the redo seats it
    (the open-loop run of the same start stays failed: ``scenarios.wire_harness``'s baseline)."""
    from diagrams.wire_harness_rig import HarnessConfig, harness_trial

    cfg = HarnessConfig(fixtures=1, n_links=25, max_redos=1)
    r = harness_trial((cfg, 0, ("drop", 0), None))
    first = r["checks"][0]
    assert first["planted"] == "drop" and not first["true_seated"][0] and not first["est_seated"][0]
    assert first["est_distance_mm"][0] > 25.0
    last = r["checks"][-1]
    assert last["true_seated"][0] and last["est_seated"][0] and r["redos"] == 1
    assert r["success"] and r["max_tension_N"] < 5.0


def test_seat_point_moves_away_from_the_incoming_side():
    """The wire is laid ``bias`` across the slot, on the side away from the previous route point (which the
    incoming wire crosses the clip from)."""
    from diagrams.wire_harness_rig import _seat_point

    lay = random_layout(np.random.default_rng(3), 3)
    assert np.array_equal(_seat_point(lay, 2, 0.0015), lay.slots[2])  # the last: the wire comes in along its axis
    for j in range(2):
        p = _seat_point(lay, j, 0.0015)
        n = lay.normals[j]
        assert np.linalg.norm(p - lay.slots[j]) == pytest.approx(0.0015)
        assert np.dot(p - lay.slots[j], n) * np.dot(lay.route[j] - lay.slots[j], n) < 0
    assert np.allclose(_seat_point(lay, 1, 0.0), lay.slots[1])


def test_estimate_slid_along_the_wire_is_restarted_from_the_cloud():
    """A tracked estimate whose nodes slid 5 cm along the wire (node 0 away from the connector hand) makes the cell
    start the observer again from the cloud, and the next frame is back on the wire; one on the wire is left
    alone."""
    from diagrams.wire_harness_rig import HarnessConfig, _Cell

    cfg = HarnessConfig(fixtures=1, n_links=25)
    lay = random_layout(np.random.default_rng(0), 1, cfg.anchor)
    cell = _Cell(cfg, lay)
    X = cell.estimate()
    assert cell.restarts == 0 and np.linalg.norm(X - cell.truth(), axis=1).mean() < 0.006
    frame, calls = cell._next_frame, []

    def slid_once():  # the tracker's next frame, its nodes slid 5 cm along the (straight) wire the first time
        calls.append(1)
        return frame() + ([0.05, 0.0, 0.0] if len(calls) == 1 else 0.0)

    cell._next_frame = slid_once
    X = cell.estimate()
    assert cell.restarts == 1 and len(calls) == 2 and np.linalg.norm(X - cell.truth(), axis=1).mean() < 0.006
