"""The alignment skill: the compensation-motion math against independent geometry, and a --quick scenario run."""
import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from replay_check import check_replay
from scipy.optimize import brentq

from leafsystems.alignment.sequencer import FAILURES
from leafsystems.alignment.motions import (aligned_tcp_pose, backoff_pose, hole_in_world, insertion_depth, press_wrench_command, reaim_azimuth, tilt_hold_twist, tilt_sweep_rate)
from leafsystems.common.se3 import pose_servo_twist, rotation_vector
from leafsystems.alignment.contact_model import PegHole, planar_wrench_from_tcp, three_point_geometry

G = PegHole(0.0127, 0.012685, 0.001)


def _random_pose(rng) -> RigidTransform:
    return RigidTransform(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.5, 0.5, 3))


def _exp(theta):
    angle = np.linalg.norm(theta)
    return RotationMatrix.Identity() if angle == 0 else RotationMatrix(AngleAxis(angle, theta / angle))


def test_press_wrench_reads_as_the_model_press():
    """At equilibrium the F/T reads −W_cmd; the contact model's decomposition must see F_x = 30, F_z = 10 at ψ."""
    rng = np.random.default_rng(0)
    for psi in rng.uniform(-np.pi, np.pi, 20):
        Fx, Fz, My, psi_hat, off, valid = planar_wrench_from_tcp(-press_wrench_command(psi, 30.0, 10.0))
        assert valid and Fx == pytest.approx(30.0) and Fz == pytest.approx(10.0) and My == pytest.approx(0.0)
        assert np.angle(np.exp(1j * (psi_hat - psi))) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(off, 0.0, atol=1e-12)


def test_tilt_sweep_increases_the_relative_tilt_at_the_rate():
    """Turning T by ω_T·dt about the TCP raises ∠(z^P, z^H) by rate·dt (finite difference), for any ψ."""
    rng = np.random.default_rng(1)
    from leafsystems.alignment.contact_model import hole_pose_in_tcp

    for _ in range(20):
        alpha, psi, rate, dt = rng.uniform(0.1, 0.5), rng.uniform(-np.pi, np.pi), rng.uniform(0.02, 0.1), 1e-4
        R_TH, _ = hole_pose_in_tcp(alpha, psi, G)
        z_H_T = R_TH[:, 2]
        assert np.degrees(np.arccos(-z_H_T[2])) == pytest.approx(np.degrees(alpha))  # z^P = −z_T
        R_TT2 = _exp(tilt_sweep_rate(psi, rate) * dt).matrix()
        new_alpha = np.arccos(np.clip(-(R_TT2[:, 2] @ z_H_T), -1, 1))
        assert (new_alpha - alpha) / dt == pytest.approx(rate, rel=1e-3)


def test_hole_in_world_is_the_three_point_contact():
    """The estimated hole is touched at three points: the end-face rim crosses the bore's rim circle (radius R, in
    the plane ⟂ z^H through O_H) at two points, and the side point P_c = O_P + h z^P − r x^P lies on the bore
    cylinder (distance R from the axis) at the rim's height — checked by root finding on the geometry, not by
    Eqs. 2.30–2.32."""
    rng = np.random.default_rng(2)
    for _ in range(15):
        X_WT = _random_pose(rng)
        alpha, psi = rng.uniform(np.radians(4), np.radians(35)), rng.uniform(-np.pi, np.pi)
        p_WH, z_WH = hole_in_world(X_WT, alpha, psi, G)
        R_WT, O_P = X_WT.rotation().matrix(), X_WT.translation()
        z_P = -R_WT[:, 2]
        x_P = R_WT @ [np.cos(psi), np.sin(psi), 0.0]
        assert np.degrees(np.arccos(z_P @ z_WH)) == pytest.approx(np.degrees(alpha))
        u, v = R_WT[:, 0], R_WT[:, 1]

        def rim(phi):
            return O_P + G.peg_radius * (np.cos(phi) * u + np.sin(phi) * v)

        f = lambda phi: z_WH @ (rim(phi) - p_WH)  # noqa: E731
        phis = np.linspace(0, 2 * np.pi, 721)
        roots = [brentq(f, a, b) for a, b in zip(phis[:-1], phis[1:]) if f(a) * f(b) < 0]
        assert len(roots) == 2
        for phi in roots:
            assert np.linalg.norm(rim(phi) - p_WH) == pytest.approx(G.hole_radius, abs=1e-9)
        h, _ = three_point_geometry(alpha, G)
        P_c = O_P + h * z_P - G.peg_radius * x_P
        d = P_c - p_WH
        assert np.linalg.norm(d - (d @ z_WH) * z_WH) == pytest.approx(G.hole_radius, abs=1e-9)
        assert d @ z_WH == pytest.approx(0.0, abs=1e-9)  # on the rim circle too (the bore's top edge)


def test_aligned_pose_points_the_peg_down_the_axis_by_the_smallest_rotation():
    rng = np.random.default_rng(3)
    for _ in range(30):
        X_WT = _random_pose(rng)
        z = rng.normal(size=3)
        z /= np.linalg.norm(z)
        p = rng.uniform(-0.5, 0.5, 3)
        height = rng.uniform(0.0, 0.01)
        X_WG = aligned_tcp_pose(X_WT.rotation().matrix(), p, 3.0 * z, height)
        R_WG = X_WG.rotation().matrix()
        np.testing.assert_allclose(R_WG[:, 2], -z, atol=1e-12)
        np.testing.assert_allclose(X_WG.translation(), p + height * z, atol=1e-12)
        turn = np.linalg.norm(rotation_vector(R_WG @ X_WT.rotation().matrix().T))
        assert turn == pytest.approx(np.arccos(np.clip(X_WT.rotation().matrix()[:, 2] @ -z, -1, 1)), abs=1e-9)
    with pytest.raises(ValueError, match="z_WH"):
        aligned_tcp_pose(np.eye(3), np.zeros(3), [0.0, np.nan, 1.0], 0.0)
    with pytest.raises(ValueError, match="R_WT"):
        aligned_tcp_pose(np.ones((3, 3)), np.zeros(3), [0.0, 0.0, 1.0], 0.0)


def test_backoff_and_depth_along_the_axis():
    rng = np.random.default_rng(4)
    for _ in range(20):
        z = rng.normal(size=3)
        z /= np.linalg.norm(z)
        top = rng.uniform(-0.5, 0.5, 3)
        X = aligned_tcp_pose(np.asarray(RotationMatrix(RollPitchYaw(rng.uniform(-3, 3, 3))).matrix()), top, z,
                             -0.004)
        assert insertion_depth(X.translation(), top, z) == pytest.approx(0.004)
        d = rng.uniform(0.0, 0.03)
        X_back = backoff_pose(X, d)
        assert insertion_depth(X_back.translation(), top, z) == pytest.approx(0.004 - d)
        np.testing.assert_allclose(X_back.rotation().matrix(), X.rotation().matrix())


def test_pose_servo_and_tilt_hold_converge_when_integrated():
    """Integrating the servo twist (in T) with a first-order update reaches the goal; the hold's ω points to it."""
    rng = np.random.default_rng(5)
    X, G_pose = _random_pose(rng), _random_pose(rng)
    G_pose = RigidTransform(G_pose.rotation(), X.translation() + rng.uniform(-0.02, 0.02, 3))
    dt = 1e-3
    for _ in range(5000):  # ≤ π at 0.8 rad/s, then exponential at 30/s
        V = pose_servo_twist(X, G_pose, 30.0, 0.1, 0.8)
        assert np.linalg.norm(V[3:]) <= 0.1 + 1e-12 and np.linalg.norm(V[:3]) <= 0.8 + 1e-12
        X = X @ RigidTransform(_exp(V[:3] * dt), V[3:] * dt)
    np.testing.assert_allclose(X.translation(), G_pose.translation(), atol=1e-6)
    assert np.linalg.norm(rotation_vector(X.rotation().matrix().T @ G_pose.rotation().matrix())) < 1e-6
    R, R_goal = np.eye(3), _exp(np.array([0.0, 0.01, 0.0])).matrix()
    np.testing.assert_allclose(tilt_hold_twist(R, R_goal, 20.0, 0.1), [0.0, 0.02, 0.0], atol=1e-12)


def test_reaim_wraps_and_rejects_bad_input():
    assert reaim_azimuth(np.pi - 0.01, -0.1, 0.5) == pytest.approx(-np.pi + 0.04)
    assert reaim_azimuth(0.2, 0.1, 0.5) == pytest.approx(0.15)
    # bounded about the press azimuth, across the ±π seam too
    assert reaim_azimuth(0.0, -1.0, 0.5, psi_center=0.0, max_offset=0.1) == pytest.approx(0.1)
    assert reaim_azimuth(np.pi - 0.05, -0.5, 0.5, np.pi - 0.05, 0.1) == pytest.approx(-np.pi + 0.05)
    assert reaim_azimuth(0.3, 0.2, 0.5, psi_center=0.25, max_offset=0.1) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="press_error"):
        reaim_azimuth(0.0, np.nan, 0.5)
    with pytest.raises(ValueError, match="psi"):
        press_wrench_command(np.inf, 30.0, 10.0)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    from scenarios import peg_alignment

    out = tmp_path_factory.mktemp("peg_alignment")
    return peg_alignment.main(["--quick", "--jobs", "2", "--out", str(out)]), out


def test_quick_scenario_inserts_with_a_finite_estimate(quick_run):
    results, out = quick_run
    s = results["summary"]
    for key in ("success_rate", "mean_abs_tilt_error_deg", "mean_abs_position_error_mm", "mu_fitted", "mu_true",
                "trials", "clearance_mm", "time_step_s"):
        assert key in s
    assert s["trials"] == 2 and s["clearance_mm"] == 0.030 and s["time_step_s"] == 1e-4
    assert any(t["success"] and np.isfinite(t["alpha_hat_deg"]) for t in results["trials"])
    assert np.isfinite(s["mean_abs_tilt_error_deg"]) and np.isfinite(s["mu_fitted"])
    for png in ("tilt.png", "position.png", "closed_form_error.png", "estimators.png"):
        assert (out / png).stat().st_size > 10_000
    check_replay(out / "replay.html", ["fanuc", "hole"])  # the first random trial, recorded in the parent process


def test_summary_from_the_saved_trials_equals_the_run_summary(quick_run, tmp_path):
    """A stopped long run is summarised from its trials.json: the same figures as the run's own summary."""
    from scenarios.peg_alignment import summarise_saved

    results, out = quick_run
    again = summarise_saved(out / "trials.json", tmp_path)["summary"]
    assert again.keys() == results["summary"].keys()
    for key, value in results["summary"].items():
        if isinstance(value, float):
            assert again[key] == pytest.approx(value, nan_ok=True), key
        else:
            assert again[key] == value, key


def test_peg_never_passes_through_the_wall(quick_run):
    """Deepest point-contact penetration (sampled every 1 ms) over all runs stays below the 30 µm diametral
    clearance (measured: ≤ 12.6 µm over 25 trials at 1e7 N/m); a peg through a wall would show millimetres."""
    results, _ = quick_run
    runs = results["trials"] + results["calibration"]["trials"]
    assert all(r["initial_penetration_mm"] == 0.0 for r in runs)
    assert 0.0 < results["summary"]["max_penetration_mm"] < 0.030


def _sequencer_on_fixed_inputs(wrench, t_end):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator

    from leafsystems.alignment.sequencer import PHASES, SEQUENCER_RESULT_LAYOUT, AlignmentConfig, AlignmentSequencer

    seq = AlignmentSequencer(G, AlignmentConfig(), lead_in_psi=0.3)
    sim = Simulator(seq)
    ctx = sim.get_mutable_context()
    X = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.55, 0.0, 0.25])
    seq.GetInputPort("X_WTcp").FixValue(ctx, AbstractValue.Make(X))
    seq.GetInputPort("wrench_tcp").FixValue(ctx, wrench)
    seq.GetInputPort("estimate").FixValue(ctx, np.zeros(8))  # never valid, press error 0
    phases = []
    for t in np.arange(0.01, t_end, 0.01):
        sim.AdvanceTo(t)
        phases.append(PHASES[int(seq.GetOutputPort("phase").Eval(ctx)[0])])
    return seq, ctx, phases, SEQUENCER_RESULT_LAYOUT


def test_sequencer_presses_where_the_force_points_and_fails_safely_without_slip():
    """Lead-in ends at 90 % of the lateral press; the skill's press takes the measured azimuth; a contact that never
    slips (fixed pose) gives no estimate: failed, all commands zero, the estimate NaN."""
    psi = -0.7
    seq, ctx, phases, L = _sequencer_on_fixed_inputs(-press_wrench_command(psi, 30.0, 10.0), 2.8)
    assert phases[0] == "press" and "estimate" in phases and phases[-1] == "failed"
    result = seq.GetOutputPort("result").Eval(ctx)
    assert FAILURES[int(result[L["reason"]])] == "no_estimate" and np.isnan(result[L["alpha"]])
    for port in ("twist_command", "wrench_command", "compliance", "hold"):
        np.testing.assert_array_equal(seq.GetOutputPort(port).Eval(ctx), 0.0)


def test_sequencer_press_command_and_bad_input():
    psi = 1.1
    seq, ctx, phases, _ = _sequencer_on_fixed_inputs(-press_wrench_command(psi, 30.0, 10.0), 0.06)
    assert phases[-1] == "press"
    np.testing.assert_allclose(seq.GetOutputPort("wrench_command").Eval(ctx), press_wrench_command(psi, 30.0, 10.0))
    assert seq.GetOutputPort("hold").Eval(ctx)[0] == 1.0
    bad = np.full(6, np.nan)
    seq, ctx, phases, L = _sequencer_on_fixed_inputs(bad, 0.03)
    assert phases[-1] == "failed"
    assert FAILURES[int(seq.GetOutputPort("result").Eval(ctx)[L["reason"]])] == "bad_input"
    np.testing.assert_array_equal(seq.GetOutputPort("twist_command").Eval(ctx), 0.0)


def test_tilt_search_rate_integrates_to_the_sinusoid():
    """∫ω dt of the search equals A·sin(2πft) about y^P (trapezoid rule against the closed form)."""
    from leafsystems.alignment.motions import tilt_search_rate

    psi, A, f = 0.4, np.radians(1.5), 1.0
    t = np.linspace(0.0, 0.8, 8001)
    y_P = np.array([np.sin(psi), -np.cos(psi), 0.0])
    rate = np.array([-(tilt_search_rate(psi, tk, A, f) @ y_P) for tk in t])  # +θ turns like tilt_sweep_rate: −y^P
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    np.testing.assert_allclose(theta, A * np.sin(2 * np.pi * f * t), atol=1e-8)
