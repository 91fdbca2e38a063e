"""Smoke run of the tangent re-planning scenario (--quick): figures, Theorem 5 and the plots on disk."""
import json

from replay_check import check_replay
from scenarios import tangent_replanning


def test_tangent_replanning_quick(tmp_path):
    results = tangent_replanning.main(["--quick", "--out", str(tmp_path)])
    s = results["summary"]
    assert s["trials"] == 3
    assert s["tspr_never_overstretches"] is True
    for case in tangent_replanning.CASES:
        for m in ("tspr", "tspr_cartesian"):
            assert abs(s[f"{case}.{m}.max_length_ratio"] - 1.0) < 1e-9  # Theorem 5
            assert s[f"{case}.{m}.max_stretch"] <= 1.0 + 1e-9
        assert (tmp_path / f"{case}.png").stat().st_size > 10_000
    # Fig. 7.11: SPR's grasp path leaves the rope's reach; T-SPR straightens the test L to within a few mm.
    assert s["L_to_vertical.spr.overstretch_rate"] > 0
    assert s["L_to_vertical.spr.max_stretch"] > 1.05
    assert s["L_to_vertical.tspr.median_final_shape_error_m"] < 0.005
    assert s["L_to_vertical.spr.median_final_shape_error_m"] > 10 * s["L_to_vertical.tspr.median_final_shape_error_m"]
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["summary"]["trials"] == 3
    # the replay: per case the training, SPR and T-SPR rope frames showing in turn
    check_replay(tmp_path / "replay.html", [f"/tangent/{case}/{panel}/rope/" for case in tangent_replanning.CASES
                                            for panel in ("training", "spr", "tspr")])
