"""The whole assembly (diagrams/assembly_cell.py, scenarios/assembly.py): the skill hand-over and a one-trial smoke run."""
import json

import numpy as np
from pydrake.systems.analysis import Simulator
from replay_check import check_replay

from leafsystems.alignment.sequencer import FAILED, FEED, PRESS
from leafsystems.admittance.handover import SkillHandover
from scenarios.assembly import SHIPPED_MODEL, main


def _handover_run(phases):
    """Drives a SkillHandover through a phase sequence (one per 1 ms step); returns its outputs after each step."""
    rng = np.random.default_rng(3)
    seq = {k: rng.normal(size=6) for k in ("twist", "wrench", "compliance")}
    gmr = rng.normal(size=6)
    h = SkillHandover(1e-3)
    ctx = h.CreateDefaultContext()
    for k, v in seq.items():
        h.GetInputPort(f"sequencer_{k}").FixValue(ctx, v)
    h.GetInputPort("gmr_twist").FixValue(ctx, gmr)
    outs = []
    sim = Simulator(h, ctx)
    for k, phase in enumerate(phases):
        h.GetInputPort("phase").FixValue(sim.get_mutable_context(), [float(phase)])
        sim.AdvanceTo((k + 1) * 1e-3 - 1e-6)
        c = sim.get_context()
        outs.append({p: h.GetOutputPort(p).Eval(c).copy() for p in ("twist_command", "wrench_command", "compliance",
                                                                     "handed_over")})
    return seq, gmr, outs


def test_handover_latches_at_the_feed_phase_and_never_after_a_failure():
    seq, gmr, outs = _handover_run([PRESS, PRESS, FEED, PRESS, FAILED])
    for o in outs[:2]:  # before: the sequencer's commands
        np.testing.assert_array_equal(o["twist_command"], seq["twist"])
        np.testing.assert_array_equal(o["compliance"], seq["compliance"])
        assert o["handed_over"][0] == 0
    for o in outs[2:]:  # from the feed phase on, latched: the GMR twist, no wrench, no compliance
        np.testing.assert_array_equal(o["twist_command"], gmr)
        np.testing.assert_array_equal(o["wrench_command"], np.zeros(6))
        np.testing.assert_array_equal(o["compliance"], np.zeros(6))
        assert o["handed_over"][0] == 1
    _, _, outs = _handover_run([PRESS, FAILED, FAILED])
    assert all(o["handed_over"][0] == 0 for o in outs)


def test_assembly_smoke_one_trial(tmp_path):
    """Lead-through, alignment, hand-over and the learned insertion to 20 mm on the --quick hole (seed 500, 19.2°).

    The model is ``models/insertion_gmr.npz`` (``SHIPPED_MODEL``): the certified GMR that ``python -m scenarios.assembly
    --quick`` learns from the 50 cached demonstrations of ``python -m scenarios.gmr_insertion`` (behind the 5 ms
    F/T low-pass).  μ is the nominal one (no calibration) to keep this fast.  With 6 demonstrations (the old
    --quick model) this insertion jammed at 3.8 mm.
    """
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"model: {SHIPPED_MODEL}\nmu_estimator: 0.25\ninsert_timeout_s: 3.5\n")
    out = tmp_path / "out"
    main(["--quick", "--out", str(out), "--config", str(cfg)])
    res = json.loads((out / "results.json").read_text())
    s, trial = res["summary"], res["trials"][0]
    assert s["trials"] == 1 and s["certified_stable"] is True
    assert s["aligned_rate"] == 1.0  # the alignment reached its hand-over
    assert s["mean_abs_tilt_error_deg"] < 3.0 and s["mean_hole_position_error_mm"] < 1.0
    assert trial["success"] and trial["final_depth_mm"] >= 20.0, trial  # the learned admittance inserted it
    assert np.isfinite(trial["peak_insertion_force_N"]) and trial["mean_contact_force_N"] > 0
    assert (out / "assembly_force.png").stat().st_size > 1000
    check_replay(out / "replay.html", ["fanuc", "hole"])
