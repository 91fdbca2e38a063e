"""The scripted demonstrator and the learned-insertion scenario (Sec. 3.4): math, one tilted demonstration, a smoke run."""
import json

import numpy as np
import pytest
from replay_check import check_replay
from pydrake.math import RigidTransform, RollPitchYaw

from leafsystems.admittance.demonstration import process
from leafsystems.admittance.expert import (BORE, CHAMFER, OperatorStyle, demonstrator_twist, insertion_phase, lowest_rim_direction, sample_operator)
from dataclasses import replace

from diagrams.insertion_rig import InsertionConfig, Start, demonstration_trial
from diagrams.station import PegConfig
from leafsystems.admittance.gmr import FeedRule, constant_admittance
from scenarios.gmr_insertion import main

R_UP = RollPitchYaw(np.pi, 0, 0).ToRotationMatrix()  # z_T down in H
PEG_R, BORE_R, CHAMFER_DEPTH = 0.012685, 0.0127, 0.001


def test_demonstrator_twist_is_phase_aware_and_feeds_by_the_rule():
    rng = np.random.default_rng(0)
    style = OperatorStyle(speed=0.01, stop_force=20.0)
    feed = FeedRule()
    for _ in range(50):
        w, theta = rng.normal(size=6) * [0.1, 0.1, 0.01, 5, 5, 10], rng.normal(size=3) * 0.02
        chamfer = demonstrator_twist(style, CHAMFER, w, theta, np.zeros(6))
        bore = demonstrator_twist(style, BORE, w, theta, np.zeros(6))
        np.testing.assert_allclose(chamfer[:3], 0.0)  # orientation held at the chamfer
        np.testing.assert_allclose(bore[:2], style.rotational_compliance * w[:2] - style.align_gain * theta[:2])
        # About a pivot q: the moment about q drives ω, and the TCP moves on the rotation about q (second computation:
        # the velocity of the TCP point of a body turning at ω about q is ω × (p_TCP − q)).
        q = np.r_[rng.normal(size=2) * 0.01, 0.0]
        pivot = demonstrator_twist(style, BORE, w, theta, np.zeros(6), q)
        tau_q = w[:3] - np.cross(q, w[3:])
        np.testing.assert_allclose(pivot[:2], style.rotational_compliance * tau_q[:2] - style.align_gain * theta[:2])
        omega = np.r_[pivot[:2], 0.0]
        np.testing.assert_allclose(pivot[3:5], style.lateral_compliance * w[3:5] + np.cross(omega, -q)[:2])
        for V in (chamfer, bore, pivot):
            assert V[5] == pytest.approx(float(feed(w[5])))  # the same law as the learned controller's feed
        for V in (chamfer, bore):
            np.testing.assert_allclose(V[3:5], style.lateral_compliance * w[3:5])
    s = sample_operator(rng, style, 0.3)
    assert s.speed <= 0.01 and s != style
    with pytest.raises(ValueError, match="lateral_compliance"):
        OperatorStyle(lateral_compliance=-1.0)
    with pytest.raises(ValueError, match="pivot"):
        OperatorStyle(pivot="elbow")


def _rim_lowest(X_HT, r, n=20000):
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    P = X_HT.translation()[:, None] + X_HT.rotation().matrix() @ np.vstack([r * np.cos(phi), r * np.sin(phi),
                                                                            np.zeros(n)])
    return P[:, np.argmin(P[2])]


def test_insertion_phase_matches_a_brute_force_lowest_rim_point():
    rng = np.random.default_rng(1)
    for _ in range(200):
        tilt = np.radians(rng.uniform(-3, 3, 2))
        X = RigidTransform(RollPitchYaw(*tilt, 0).ToRotationMatrix() @ R_UP,
                           np.r_[rng.uniform(-1.5e-3, 1.5e-3, 2), rng.uniform(-2e-3, 0.5e-3)])
        p = _rim_lowest(X, PEG_R)
        margin_z, margin_r = abs(p[2] + CHAMFER_DEPTH), abs(np.hypot(*p[:2]) - BORE_R - 1e-4)
        if min(margin_z, margin_r) < 2e-6:  # on the boundary to the sampling's resolution
            continue
        expected = BORE if (p[2] <= -CHAMFER_DEPTH and np.hypot(*p[:2]) <= BORE_R + 1e-4) else CHAMFER
        assert insertion_phase(X, PEG_R, BORE_R, CHAMFER_DEPTH) == expected
        u = X.rotation() @ lowest_rim_direction(X.rotation())
        np.testing.assert_allclose(X.translation() + PEG_R * u, p, atol=PEG_R * 2 * np.pi / 20000)


def test_constant_admittance_is_the_diagonal_law():
    rng = np.random.default_rng(2)
    c = np.array([0.1, 0.2, 0.0, 3e-4, 4e-4, 0.0])
    m = constant_admittance(c)
    W = rng.normal(size=(20, 6))
    np.testing.assert_allclose(m.predict(W), np.column_stack([c[3] * W[:, 3], c[4] * W[:, 4], c[0] * W[:, 0],
                                                              c[1] * W[:, 1]]), atol=1e-12)
    with pytest.raises(ValueError, match="compliance"):
        constant_admittance([1.0, 2.0])


def test_demonstrator_inserts_a_tilted_peg_and_the_recording_is_consistent():
    """One short demonstration from a 2.5° tilt: it reaches 5 mm depth (which needs the tilt under ≈ 0.3°), on the
    sharp-edged peg (the chamfered one can stay tilted more: its cylinder engages 1.1 mm less)."""
    config = InsertionConfig()
    config = replace(config, station=replace(config.station, peg=PegConfig()))
    start = Start(np.array([0.6e-3, -0.2e-3]), np.radians([1.5, -2.0]))
    demo = demonstration_trial((config, 0, start, config.operator))
    assert demo.metadata["success"]
    assert np.median(np.diff(demo.t_w)) == pytest.approx(1e-3) and np.median(np.diff(demo.t_v)) == pytest.approx(
        1 / 960)
    # Second computation from the recorded twist alone: ∫ v_z dt is the travel from the start to the final depth
    # (from the motion-capture pose), and the rotation ∫ ω_xy dt undoes the initial tilt (small angles).
    synced = process(demo)
    travel = np.trapezoid(synced.V[:, 5], synced.t)  # v_z along +z_T = into the hole
    assert demo.metadata["final_depth_m"] >= 5e-3
    start_height = config.gap_mm * 1e-3 + PEG_R * np.sin(np.linalg.norm(start.tilt))
    assert travel == pytest.approx(demo.metadata["final_depth_m"] + start_height, abs=0.1e-3)
    turned = np.trapezoid(synced.V[:, :2], synced.t, axis=0)
    assert np.linalg.norm(turned) == pytest.approx(np.linalg.norm(start.tilt), abs=np.radians(0.3))


def test_quick_scenario_smoke(tmp_path):
    """6 demonstrations (the --quick cap; 5 fitted), one 2 mm trial per group and policy: the learned model is certified
    (by construction: every damper in the sampled loop's small-gain ball) and inserts at least once.  With 4
    demonstrations (3 fitted) the certified model stopped at 1.0–1.15 mm in all four groups (the chamfer–bore
    junction): too few demonstrations, not too little luck."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("demonstrations: 6\ndepth_mm: 2.0\ntimeout_s: 1.2\npolicies: [learned, baseline]\n")
    out = tmp_path / "out"
    main(["--quick", "--trials", "1", "--out", str(out), "--config", str(cfg)])
    res = json.loads((out / "results.json").read_text())
    s = res["summary"]
    assert s["certified_stable"] is True and s["sampled_small_gain_margin"] > 0
    assert np.isfinite(s["heldout_error_mm_s"]) and s["heldout_error_mm_s"] > 0
    for block in (s["groups"], s["baseline"]["groups"]):
        assert set(block) == {"a", "b", "c", "d"}
        for g in block.values():
            for k in ("success_rate", "mean_contact_force_all_N", "mean_contact_torque_all_Nm"):
                assert np.isfinite(g[k]) and g[k] >= 0
            if g["success_rate"] > 0:
                assert 0 < g["mean_cycle_time_s"] <= 1.2 and np.isfinite(g["mean_contact_force_N"])
    learned = sum(g["success_rate"] * g["trials"] for g in s["groups"].values())
    depths = [t["final_depth_mm"] for g in res["trials"]["learned"].values() for t in g]
    assert s["demonstrations_inserted"] >= 1 and learned >= 1, depths
    for png in ("fig3_10_demonstrations.png", "fig3_11_gmr_heldout.png", "fig3_13_force.png", "fig3_14_torque.png"):
        assert (out / png).stat().st_size > 1000
    assert (out / "demos" / "demo_00.csv").exists()
    # the replay: group d's first learned trial once more, with the Meshcat; the same outcome as in the evaluation
    check_replay(out / "replay.html", ["fanuc", "hole"])
    r = res["replay"]
    assert r["inserted"] == r["evaluation_inserted"]
    assert r["final_depth_mm"] == pytest.approx(r["evaluation_final_depth_mm"], abs=1e-6)


def test_unknown_policy_is_refused_before_any_simulation(tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("policies: [learned, expert]\n")
    with pytest.raises(ValueError, match="policies"):
        main(["--quick", "--no-replay", "--out", str(tmp_path / "out"), "--config", str(cfg)])
