"""scenarios.rope_tspr: the local-plane placement (numpy) and a --quick smoke run on a cheap config."""
import json

import numpy as np
from replay_check import check_replay

from scenarios.rope_tspr import RopeTsprConfig, grasp_motion, main, to_local, to_world


def test_plane_placement_round_trips_and_keeps_lengths():
    rng = np.random.default_rng(0)
    cfg = RopeTsprConfig()
    P = rng.normal(size=(30, 2))
    np.testing.assert_allclose(to_local(to_world(P, cfg), cfg), P, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(to_world(P, cfg), axis=0), axis=1),
                               np.linalg.norm(np.diff(P, axis=0), axis=1), rtol=1e-12)
    np.testing.assert_allclose(to_world(np.zeros(2), cfg), cfg.anchor_xy)


def test_grasp_motion_is_the_last_link_centre_and_heading():
    cfg = RopeTsprConfig()
    frames = np.stack([np.column_stack([np.linspace(0, 0.4, 21), np.zeros(21)]),
                       np.column_stack([np.zeros(21), np.linspace(0, 0.4, 21)])])
    m = grasp_motion(frames, cfg)
    np.testing.assert_allclose(to_local(m.path, cfg), [[0.39, 0.0], [0.0, 0.39]], atol=1e-12)
    np.testing.assert_allclose(m.heading - m.heading[0], [0.0, np.pi / 2], atol=1e-12)  # the link turned 90°


def test_quick_smoke(tmp_path):
    cfg = tmp_path / "smoke.yaml"
    cfg.write_text("cases: [bend_90]\npath_speed: 0.15\ntransfer: {segments: 10, frames: 4}\n"
                   "world: {station: {time_step: 0.004, controller_period: 0.004, cartesian: {period: 0.004}, "
                   "ft: {period: 0.004}}}\n")
    main(["--quick", "--out", str(tmp_path), "--config", str(cfg)])
    s = json.loads((tmp_path / "results.json").read_text())["summary"]
    assert s["bend_90.tspr.max_stretch"] <= 1.0 + 1e-9  # Theorem 5: the T-SPR path never asks for more rope
    assert s["bend_90.spr.max_stretch"] > 1.0  # the SPR-warped winding path asks for more rope than there is
    # ... and on the physical rope that shows: T-SPR winds it without a break and with less peak tension
    assert s["bend_90.tspr.break_rate"] == 0.0
    assert s["bend_90.tspr.median_peak_tension_N"] < s["bend_90.spr.median_peak_tension_N"]
    assert (tmp_path / "bend_90.png").exists()
    check_replay(tmp_path / "replay.html", ["rope", "fanuc"])
