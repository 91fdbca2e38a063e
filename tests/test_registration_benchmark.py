"""A --quick run of scenarios.registration_benchmark (one trial per level, one level per family) and its replay; the
replay checker on pages that lack an animation or a camera."""
import json

import numpy as np
import pytest
from replay_check import check_replay

from scenarios import registration_benchmark as rb


def test_quick_run_and_replay(tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("shapes: [fish]\nmethods: [spr, cpd]\ndeformation_levels: [2.0]\nocclusion_levels: [0.3]\n"
                   "outlier_levels: [1.0]\nchui: false\n")
    out = tmp_path / "out"
    rb.main(["--quick", "--trials", "1", "--out", str(out), "--config", str(cfg)])
    s = json.loads((out / "results.json").read_text())["summary"]
    assert s["trials_per_level"] == 1
    for key in ("fish/deformation/2", "fish/occlusion/0.3", "fish/outliers/1"):
        assert set(s[key]) == {"spr", "cpd"} and all(np.isfinite(v) and v > 0 for v in s[key].values())
    for family in rb.FAMILIES:
        assert (out / f"gallery_{family}.png").stat().st_size > 5000
    # per family and method the flip-book of point sets from X to T(X)
    replay = check_replay(out / "replay.html", [f"/registration/{f}/{m}/warp/" for f in rb.FAMILIES
                                                for m in ("spr", "cpd")])
    assert len(replay.animated("/warp/")) == len(rb.FAMILIES) * 2 * rb.REPLAY_STEPS


def test_replay_check_needs_an_animation_and_a_camera(tmp_path):
    from pydrake.geometry import Box, Meshcat
    from pydrake.math import RigidTransform

    from scenarios._common import frame_camera

    meshcat = Meshcat()
    meshcat.SetObject("/box", Box(1.0, 1.0, 1.0))
    page = tmp_path / "replay.html"
    page.write_text(meshcat.StaticHtml())
    with pytest.raises(AssertionError, match="no animation"):
        check_replay(page, ["box"])
    meshcat.StartRecording(frames_per_second=10.0)
    for k in range(3):
        meshcat.SetTransform("/box", RigidTransform([0.1 * k, 0.0, 0.0]), 0.1 * k)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    page.write_text(meshcat.StaticHtml())
    with pytest.raises(AssertionError, match="no animated path containing 'sphere'"):
        check_replay(page, ["sphere"])
    with pytest.raises(AssertionError, match="camera"):
        check_replay(page, ["box"])
    frame_camera(meshcat, [1.0, 2.0, 0.5], [0.5, -1.0, 1.0])
    page.write_text(meshcat.StaticHtml())
    replay = check_replay(page, ["box"])
    assert replay.keyframes["/box"] == 3
    np.testing.assert_allclose(replay.camera_target, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(replay.camera_position, [1.5, 1.0, 1.5])
