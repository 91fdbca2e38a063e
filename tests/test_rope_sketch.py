"""Rope to a sketched shape: the planner's maths (leafsystems.deformable.shape_planner) and a short closed-loop run of
scenarios.rope_sketch on the simulated cell."""
import numpy as np
import pytest

from leafsystems.deformable.shape_planner import (BUILTIN_SKETCHES, inflection_nodes, place_target, plan_move,
                                                  random_sketch, shape_error, sketch_targets, turning_angles)

N, L = 20, 0.02


def test_sketch_targets_are_evenly_spaced_at_the_link_length():
    for sketch in list(BUILTIN_SKETCHES.values()) + [random_sketch(np.random.default_rng(0)) * 7.0]:
        G = sketch_targets(sketch, N, L)
        d = np.linalg.norm(np.diff(G, axis=0), axis=1)
        assert G.shape == (N, 2)
        assert abs(d.sum() - (N - 1) * L) < 1e-9
        assert d.std() < 0.1 * L


def test_inflection_nodes_find_the_s_curves_middle_and_the_ends():
    G = sketch_targets(BUILTIN_SKETCHES["s_curve"], N, L)
    keys = inflection_nodes(G)
    assert keys[0] == 0 and keys[-1] == N - 1
    k = turning_angles(G)
    # one key node where the curvature changes sign (between the two lobes)
    flips = [n for n in keys[1:-1] if np.sign(k[n - 2]) != np.sign(k[n + 2])]
    assert len(flips) >= 1
    assert np.all(np.diff(keys) <= 6)  # no stretch of more than max_gap nodes without a key node
    straight = np.c_[np.arange(N) * L, np.zeros(N)]
    assert set(inflection_nodes(straight)) >= {0, N - 1}


def test_place_target_undoes_a_rigid_motion():
    G = sketch_targets(BUILTIN_SKETCHES["hook"], N, L)
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    X = G @ R.T + [0.3, -0.1]
    assert shape_error(X, place_target(G, X)) < 1e-12
    assert shape_error(X, G) > 0.1


def test_plan_move_carries_the_worst_key_node_and_pins_beyond_it():
    G = sketch_targets(BUILTIN_SKETCHES["s_curve"], N, L)
    X = G.copy()
    X[3] += [0.0, 0.04]  # node 3 is 4 cm off
    keys = np.array([0, 3, 10, 16, 19])
    m = plan_move(X, G, keys, pin_tolerance=0.008, min_pin_gap=5)
    assert m.carry == 3 and m.carry_arm == 0
    assert m.pin == 10  # the nearest placed key node at least 5 nodes beyond, on the other arm's side
    assert np.allclose(m.goal, G[3])
    assert plan_move(G, G, keys) is None  # everything placed: nothing to do


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="sketch"):
        sketch_targets([[0.0, 0.0]], N, L)
    with pytest.raises(ValueError, match="n_nodes"):
        sketch_targets(BUILTIN_SKETCHES["hook"], 2, L)
    with pytest.raises(ValueError, match="link_length"):
        sketch_targets(BUILTIN_SKETCHES["hook"], N, -1.0)
    with pytest.raises(ValueError, match="X"):
        place_target(np.zeros((N, 2)), np.zeros((N - 1, 2)))


def test_a_short_run_shapes_the_rope_far_better_than_doing_nothing(tmp_path):
    from scenarios import rope_sketch

    res = rope_sketch.main(["--quick", "--no-replay", "--out", str(tmp_path)])
    s = res["summary"]
    assert s["trials"] == 1 and s["breaks"] == 0
    assert s["do_nothing"]["mean_error_m"] > rope_sketch.RopeSketchConfig().min_departure - 1e-9
    assert s["mean_error_m"] < 0.5 * s["do_nothing"]["mean_error_m"]
    assert (tmp_path / "sketches.png").exists()


def test_plan_move_never_asks_the_rope_to_stretch():
    X = np.c_[np.arange(N) * L, np.zeros(N)]
    G = X.copy()
    G[0] = [0.04, 0.10]  # beyond what the 5 links to node 5 can reach, within the 10 links to node 10
    m = plan_move(X, G, np.array([0, 5, 10, 19]), pin_tolerance=0.008, min_pin_gap=5, link_length=L)
    assert m.carry == 0 and m.pin is not None
    assert np.linalg.norm(m.goal - X[m.pin]) <= 0.95 * abs(m.pin - m.carry) * L + 1e-12
    assert m.pin == 10  # the nearest pin from which the goal is in reach: node 5 is not
    G[0] = [-0.5, 0.0]  # out of reach of every pin: the farthest pin, and the goal pulled back onto its reach
    m = plan_move(X, G, np.array([0, 5, 10, 19]), pin_tolerance=0.008, min_pin_gap=5, link_length=L)
    assert m.pin == N - 1
    assert abs(np.linalg.norm(m.goal - X[m.pin]) - 0.95 * (N - 1) * L) < 1e-12


def test_plan_move_gives_the_carry_to_the_arm_that_reaches():
    """With the arms' bases, a node of the right half whose goal lies near the left arm is carried by the left arm;
    without them the node index decides (the right arm); a bad arm_xy is refused."""
    from leafsystems.deformable.shape_planner import plan_move
    N = 20
    X = np.c_[0.55 + 0.02 * np.arange(N), np.zeros(N)]
    G = X.copy()
    G[15] = [0.45, 0.10]  # node 15 (right half) wanted far to the left
    bases = np.array([[0.0, 0.0], [1.5, 0.0]])
    assert plan_move(X, G, [15], pin=False).carry_arm == 1
    m = plan_move(X, G, [15], pin=False, arm_xy=bases)
    assert m.carry == 15 and m.carry_arm == 0
    G2 = X.copy()
    G2[15] = [1.0, 0.05]  # to the right: the right arm keeps it
    assert plan_move(X, G2, [15], pin=False, arm_xy=bases).carry_arm == 1
    with pytest.raises(ValueError, match="arm_xy"):
        plan_move(X, G, [15], arm_xy=[0.0, 1.5])
