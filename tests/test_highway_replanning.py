"""Highway re-planning in configuration-time space (Sec. 7.3): checks against second computations, --quick run."""
import json

import numpy as np
import pytest
from replay_check import check_replay

from leafsystems.replanning.config_time import (check_trajectory, from_registration_frame, rect_corners,
                                                rectangles_overlap, to_registration_frame, transfer)
from models.highway import demo_trajectory, demos
from scenarios import highway_replanning as hw


def test_separating_axis_matches_closed_form_and_point_sampling():
    rng = np.random.default_rng(0)
    L, W = 4.5, 1.8
    # Axis-aligned: overlap iff |dx| < L and |dy| < W.
    c = rng.uniform(-6, 6, (400, 2))
    A = rect_corners(np.zeros((400, 2)), np.zeros(400), L, W)
    B = rect_corners(c, np.zeros(400), L, W)
    np.testing.assert_array_equal(rectangles_overlap(A, B), (np.abs(c[:, 0]) < L) & (np.abs(c[:, 1]) < W))
    # Rotated: a dense grid of A's points inside B means overlap (sampling can only miss thin overlaps).
    h = rng.uniform(-np.pi, np.pi, 200)
    c = rng.uniform(-5, 5, (200, 2))
    A = rect_corners(np.zeros((200, 2)), h, L, W)
    B = rect_corners(c, np.zeros(200), L, W)
    got = rectangles_overlap(A, B)
    g = np.stack(np.meshgrid(np.linspace(-L / 2, L / 2, 61), np.linspace(-W / 2, W / 2, 25)), -1).reshape(-1, 2)
    for k in range(200):
        u = np.array([np.cos(h[k]), np.sin(h[k])])
        pts = g[:, :1] * u + g[:, 1:] * [-u[1], u[0]]
        inside = np.any((np.abs(pts[:, 0] - c[k, 0]) < L / 2) & (np.abs(pts[:, 1] - c[k, 1]) < W / 2))
        if inside:
            assert got[k]


def test_registration_frame_round_trip_and_identity_transfer():
    cfg = hw.HighwayReplanningConfig()
    demo = demos()["overtaking"]
    t = np.arange(0.0, cfg.horizon, 0.1)
    P = demo_trajectory(demo, t)
    xi = to_registration_frame(P, demo.speed, cfg.scale)
    np.testing.assert_allclose(from_registration_frame(xi, demo.speed, cfg.scale), P, atol=1e-12)
    # The training scene onto itself: the warp returns the demonstration (to a few cm) and it stays collision-free.
    P2, _ = transfer(demo, demo.cars, cfg, t, cfg.spr)
    assert np.abs(P2 - P).max() < 0.05
    assert check_trajectory(P2, demo.cars, cfg).collision_free


def test_checks_catch_time_reversal_and_collisions():
    cfg = hw.HighwayReplanningConfig()
    demo = demos()["overtaking"]
    t = np.arange(0.0, cfg.horizon, 0.1)
    P = demo_trajectory(demo, t)
    back = P.copy()
    back[50, 2] = back[48, 2]  # goes back in time
    r = check_trajectory(back, demo.cars, cfg)
    assert not r.time_monotone and not r.collision_free
    stay = P.copy()
    stay[:, 1] = 0.0  # never leaves the lane: drives into the slower car ahead
    r = check_trajectory(stay, demo.cars, cfg)
    assert r.time_monotone and not r.collision_free and r.collisions > 0


def test_pin_ends_moves_the_ends_only():
    from leafsystems.replanning.config_time import end_errors, pin_ends

    demo = demos()["lane_switch"]
    t = np.arange(0.0, 10.0 + 1e-9, 0.1)
    P = demo_trajectory(demo, t)
    off = P + [2.0, 0.3, -0.2]  # a warp that moved the whole trajectory
    assert min(end_errors(off, demo)) > 0.05
    pinned = pin_ends(off, t, demo, blend_time=1.0)
    assert max(end_errors(pinned, demo)) < 1e-12  # starts where the ego is, ends in its goal lane
    middle = (t > 1.0) & (t < 9.0)
    np.testing.assert_allclose(pinned[middle], off[middle])  # the warp itself is kept between the blends
    assert np.all(np.diff(pinned[:, 2]) > 0)
    with pytest.raises(ValueError, match="blend_time"):
        pin_ends(off, t, demo, blend_time=0.0)


def test_highway_replanning_quick(tmp_path):
    res = hw.main(["--quick", "--out", str(tmp_path)])
    s = res["summary"]
    assert s["trials"] == 5
    for case in hw.CASES:
        assert 0.0 <= s[f"{case}.collision_free"] <= 1.0
        assert s[f"{case}.time_monotone"] == 1.0
        assert (tmp_path / f"{case}.png").stat().st_size > 20_000
    # The transfer helps where the unchanged demonstration collides.
    assert s["lane_switch.collision_free"] > s["lane_switch.unwarped_collision_free"]
    for row in res["trials"]:
        assert row["collision_free"] <= row["time_monotone"]
        assert row["success"] == (row["collision_free"] and row["start_error_m"] <= 0.05
                                  and row["goal_error_m"] <= 0.05)
        assert row["start_error_m"] <= 0.05  # pinned, though the warp alone moved the start by metres:
    assert s["overtaking.median_raw_start_error_m"] > 0.5
    assert json.loads((tmp_path / "results.json").read_text())["summary"]["trials"] == 5
    # the replay: per case the road's other cars, the demonstrated and the warped ego, driven over the horizon
    replay = check_replay(tmp_path / "replay.html", [f"/highway/{case}/{body}" for case in hw.CASES
                                                     for body in ("car_0", "ego_demonstrated")] + ["ego_warped"],
                          min_keyframes=50)
    assert replay.camera_target is not None
