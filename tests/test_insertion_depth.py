"""The depth a depth-gated GMR sees: recorded with the demonstrations (CSV round trip, processing) and measured by the
robot from its own TCP pose (InsertionDepth)."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from leafsystems.admittance.demonstration import (Demonstration, load_demonstration_csv, process,
                                                  save_demonstration_csv)
from leafsystems.admittance.depth import InsertionDepth, insertion_depth_below


def _demo(depth=True):
    rng = np.random.default_rng(0)
    t_w, t_v = np.arange(200) * 1e-3, 0.0005 + np.arange(190) / 960
    d = 0.002 + 0.01 * t_v
    return Demonstration(t_w, rng.normal(size=(200, 6)), t_v, rng.normal(size=(190, 6)), RigidTransform([0, 0, 0.08]),
                         {"k": 1}, d if depth else None)


def test_depth_survives_the_csv_and_is_resampled_with_the_twist(tmp_path):
    demo = _demo()
    save_demonstration_csv(tmp_path / "d.csv", demo)
    back = load_demonstration_csv(tmp_path / "d.csv")
    np.testing.assert_array_equal(back.depth, demo.depth)
    synced = process(back, window_s=0.005)
    # a linear depth stays linear through interpolation and a centred moving average (away from the ends)
    inner = slice(10, -10)
    np.testing.assert_allclose(synced.depth[inner], 0.002 + 0.01 * synced.t[inner], atol=1e-9)
    assert process(_demo(depth=False)).depth is None
    with pytest.raises(ValueError, match="depth"):
        Demonstration(demo.t_w, demo.W_S, demo.t_v, demo.V, demo.X_MTcp, {}, demo.depth[:-1])


def test_insertion_depth_is_the_tcp_below_the_taught_top_face():
    X_WH = RigidTransform(RollPitchYaw(0.1, -0.05, 0.3), [0.55, 0.02, 0.25])
    p_HT = np.array([0.0005, -0.0003, -0.004])  # 4 mm deep
    X_WT = X_WH @ RigidTransform(p_HT)
    assert insertion_depth_below(X_WH, X_WT.translation()) == pytest.approx(0.004)
    sys = InsertionDepth(X_WH, 1e-3)
    sim = Simulator(sys)
    ctx = sim.get_mutable_context()
    sys.GetInputPort("X_WTcp").FixValue(ctx, X_WT)
    sim.AdvanceTo(0.0025)
    assert sys.GetOutputPort("depth").Eval(ctx)[0] == pytest.approx(0.004)
