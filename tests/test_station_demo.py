"""The station demo end to end: results.json with the summary figures, the F/T plot and a Meshcat replay."""
import json

import pytest
from replay_check import check_replay

from scenarios import station_demo


def test_station_demo_presses_with_commanded_force(tmp_path):
    results = station_demo.main(["--quick", "--out", str(tmp_path)])
    s = results["summary"]
    assert s["completed"]
    assert s["steady_press_force_N"] == pytest.approx(10.0, rel=0.02)
    assert s["max_contact_force_N"] >= s["steady_press_force_N"]
    assert s["rtf"] > 0
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["summary"]["completed"] is True
    assert (tmp_path / "ft.png").stat().st_size > 10_000
    check_replay(tmp_path / "replay.html", ["fanuc", "hole"])
