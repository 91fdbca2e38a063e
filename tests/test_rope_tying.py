"""Three point hands tie an overhand knot (diagrams.rope_tracking_rig.OverhandScript) in the 1 m limp rope of the
knot-tracking sequence: the loop, the lift, the end threaded under then over, the pull.  The knot is read from the
simulated link centres by its Alexander polynomial (leafsystems.deformable.knots), after each move."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from diagrams.rope_tracking_rig import OverhandScript, PointHandles, make_rope_tracking_rig
from leafsystems.deformable.knots import knot_type
from leafsystems.deformable.observer import ObserverParams
from leafsystems.deformable.perception import PerceptionConfig
from models.rope import straight_rope_pose
from models.rope_shapes import self_crossings

START = np.array([-0.5, 0.0, 0.006])


def _rig(time_step=4e-3):
    W = np.array([[0.0, *START], [1.0, *START]])
    rig = make_rope_tracking_rig(W, time_step, 50, 0.005, PerceptionConfig(), ObserverParams(), point_handles=3)
    sim = Simulator(rig.diagram)
    pc = rig.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    straight_rope_pose(rig.plant, pc, rig.rope, START)
    rig.handles.reset(pc)
    sim.Initialize()
    return rig, sim, pc


def test_three_hands_tie_a_trefoil_and_the_rope_is_not_yanked():
    rig, sim, pc = _rig()
    knots, crossings, peak = [], [], 0.0
    for t_end in OverhandScript().moves(rig.handles, pc, START):
        while pc.get_time() < t_end - 1e-9:
            sim.AdvanceTo(min(pc.get_time() + 0.1, t_end))
            peak = max(peak, float(rig.rope.measure(rig.plant, pc).tension.max()))
        X = rig.rope.link_centres(rig.plant, pc)
        knots.append(knot_type(X))
        crossings.append(len(self_crossings(X)))
    assert crossings[1] == 1 and knots[1][0] == "unknot"  # the loop: one crossing, no knot yet
    name, delta, agreement = knots[-1]
    assert name == "trefoil" and agreement >= 0.8  # tied, pulled and let go: an overhand knot
    assert np.all(X[:, 2] < 0.04)  # lying on the table
    assert peak < 10.0  # a person's pull (N), not a stretched rope


def test_hands_bad_inputs():
    rig, sim, pc = _rig()
    with pytest.raises(ValueError, match="speed"):
        rig.handles.move(pc, {0: [[0.0, 0.0, 0.1]]}, 0.0)
    with pytest.raises(ValueError, match="count"):
        PointHandles(rig.plant, rig.rope, 0)
    with pytest.raises(ValueError, match="link index"):
        rig.handles.grasp(pc, 0, 50)
    with pytest.raises(ValueError, match="handle index"):
        rig.handles.move(pc, {3: [[0.0, 0.0, 0.1]]}, 0.1)


def test_quick_knot_tracking_run(tmp_path):
    import json
    from pathlib import Path

    from scenarios.rope_tracking import main

    cfg = tmp_path / "cfg.yaml"
    text = (Path(__file__).parent.parent / "scenarios" / "rope_tracking_knot.yaml").read_text()
    cfg.write_text(text + "quick_duration: 1.0\ntiming_repeats: 2\ntiming_sizes: [100]\n")
    main(["--quick", "--out", str(tmp_path), "--config", str(cfg), "--no-replay"])
    s = json.loads((tmp_path / "results.json").read_text())["summary"]
    assert s["knot"]["truth"] == "unknot"  # one second in: the loop is not laid yet
    assert set(s["knot"]) == {"truth", "clean", "noise", "outliers", "occlusion"}
    assert max(s["mean_tracking_error_mm"].values()) < 15.0  # the first second: the end lifted, easy to follow
