"""F/T sensor faults (#19): dropouts (NaN bursts of 1–20 ms at a rate) and a bias step, off by default and then
bit-for-bit the sensor of before; the consumers (the Cartesian controller, the GMR admittance, the alignment and press
sequencers) hold the last finite wrench, report it on their ``healthy`` port and never pass a NaN on to a command; a
short closed-loop press and a short learned insertion with 1 % and 5 % dropouts keep every commanded joint position
finite."""
from dataclasses import replace

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.tree import JointIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from diagrams.station import HoleConfig, ObjectConfig, StationConfig, make_station
from leafsystems.sensing.cartesian_controller import CartesianConfig, CartesianController
from leafsystems.sensing.ft_sensor import DropoutProcess, FtSensor, FtSensorConfig, mini45

T = 1e-3


# -- helpers ----------------------------------------------------------------------------------------------------------

def _runs(mask: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in a boolean sequence."""
    m = np.r_[False, np.asarray(mask, bool), False].astype(int)
    d = np.diff(m)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def _all_finite(log: np.ndarray) -> bool:
    """The check applied to the commanded joint positions (the negative control applies it to the raw reading)."""
    return bool(np.all(np.isfinite(log)))


def _flags_follow(down: np.ndarray, lost: np.ndarray) -> bool:
    """A consumer's health flag is 0 exactly at the lost samples, seen up to 2 updates later (it reads the sensor's
    output of the previous update)."""
    return any(np.array_equal(down[s:], lost[:lost.size - s]) and not down[:s].any() for s in range(3))


_STATION = {}


def _plant_and_sensor_args():
    """A station's plant and its sensor's (weld, tcp, tool bodies), built once."""
    if not _STATION:
        station = make_station(StationConfig(hole=HoleConfig(enabled=False)))
        plant = station.GetSubsystemByName("plant")
        sensor = station.GetSubsystemByName("ft")
        _STATION["args"] = (plant, plant.get_joint(JointIndex(sensor._weld_index)), plant.GetFrameByName("tcp"),
                            [plant.get_body(b) for b in sensor._tool_bodies])
    return _STATION["args"]


def _sensor_run(configs, n: int, force=(0.0, 0.0, 5.0), system_type=FtSensor, inputs_rng=None):
    """Each config's sensor on the same fixed (or, with ``inputs_rng``, random) inputs for ``n`` updates; returns per
    sensor (wrench_sensor (n, 6), wrench_tcp (n, 6), healthy (n,), the system)."""
    plant, weld, tcp, bodies = _plant_and_sensor_args()
    systems = [system_type(plant, weld, tcp, c, bodies) if not isinstance(system_type, list) else
               system_type[i](plant, weld, tcp, c, bodies) for i, c in enumerate(configs)]
    sims = [Simulator(s) for s in systems]
    ctxs = [sim.get_mutable_context() for sim in sims]
    x = np.r_[plant.GetDefaultPositions(), np.zeros(plant.num_velocities())]
    value = plant.get_reaction_forces_output_port().Allocate()
    value.set_value([SpatialForce(np.zeros(3), np.asarray(force, float))] * plant.num_joints())
    for s, c in zip(systems, ctxs):
        s.GetInputPort("reaction_forces").FixValue(c, value)
        s.GetInputPort("state").FixValue(c, x)
    for sim in sims:
        sim.Initialize()
    out = [(np.empty((n, 6)), np.empty((n, 6)), np.empty(n)) for _ in systems]
    for k in range(n):
        if inputs_rng is not None:
            value.set_value([SpatialForce(inputs_rng.normal(0, 0.5, 3), inputs_rng.normal(0, 20.0, 3))
                             for _ in range(plant.num_joints())])
            for s, c in zip(systems, ctxs):
                s.GetInputPort("reaction_forces").FixValue(c, value)
        for s, sim, c, o in zip(systems, sims, ctxs, out):
            sim.AdvanceTo(k * T + T / 2)  # the update at k T
            o[0][k] = s.GetOutputPort("wrench_sensor").Eval(c)
            o[1][k] = s.GetOutputPort("wrench_tcp").Eval(c)
            o[2][k] = s.GetOutputPort("healthy").Eval(c)[0]
    return [(*o, s) for o, s in zip(out, systems)]


# -- the sensor -------------------------------------------------------------------------------------------------------

def test_dropout_process_fraction_and_burst_lengths():
    """The renewal process alone over 10⁶ updates: bursts of 1–20 updates, uniform, the lost fraction the rate."""
    for rate in (0.01, 0.05):
        proc = DropoutProcess(rate, 1, 20, np.random.default_rng(4))
        left, lost = 0, np.empty(1_000_000, bool)
        for k in range(lost.size):
            lost[k], left = proc.step(left)
        runs = _runs(lost)
        assert runs.min() >= 1 and runs.max() <= 20 and set(runs) == set(range(1, 21))  # adjacent bursts merge
        assert lost.mean() == pytest.approx(rate, rel=0.1), lost.mean()


def test_sensor_dropouts_are_nan_bursts_of_1_to_20_ms_at_the_rate():
    """200 s of a noisy sensor at 1 % dropouts: NaN on both wrench outputs exactly where healthy is 0, in bursts of
    1–20 ms, 1 % of the time; the low-pass stays finite; resuming, the outputs are finite again."""
    n = 200_000
    cfg = mini45(seed=5, dropout_rate=0.01)
    (ws, wt, h, sensor), = _sensor_run([cfg], n)
    lost = np.isnan(ws).any(axis=1)
    assert np.array_equal(np.isnan(ws).all(axis=1), lost) and np.array_equal(np.isnan(wt).all(axis=1), lost)
    np.testing.assert_array_equal(h == 0.0, lost)
    runs = _runs(lost)  # in periods of 1 ms; a healthy sample separates two bursts
    assert runs.size > 100 and runs.min() >= 1 and runs.max() <= 20
    assert lost.mean() == pytest.approx(0.01, rel=0.25), lost.mean()  # ~190 bursts: 3 σ of the draw
    assert np.all(np.isfinite(ws[~lost])) and np.all(np.isfinite(wt[~lost])) and not lost[0]


def test_sensor_dropouts_at_5_percent():
    """60 s at 5 %: bursts of 1–20 ms, mean 10.5 ms within the draw's spread, the fraction the rate."""
    (ws, _, _, _), = _sensor_run([FtSensorConfig(dropout_rate=0.05, seed=2)], 60_000)
    runs = _runs(np.isnan(ws[:, 0]))
    assert runs.size > 150 and runs.min() >= 1 and runs.max() <= 20
    assert 9.0 < runs.mean() < 12.0
    assert np.isnan(ws[:, 0]).mean() == pytest.approx(0.05, rel=0.2)


def _sensor_before_faults():
    """FtSensor as it was before the fault options (commit 509d581), from the repository's history; None without it."""
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    try:
        text = subprocess.run(["git", "show", f"{BEFORE_FAULTS}:leafsystems/sensing/ft_sensor.py"], cwd=root,
                              capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    spec = importlib.util.spec_from_loader("ft_sensor_before_faults", loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    exec(compile(text, f"{BEFORE_FAULTS}:ft_sensor.py", "exec"), module.__dict__)
    return module.FtSensor


BEFORE_FAULTS = "509d581"


def test_faults_off_equal_the_sensor_of_before_bit_for_bit():
    """Faults at their off values (given explicitly or not) give the outputs of the sensor before the fault options
    (the repository's history) bit for bit on random inputs, a non-finite one included, and leave its generator in
    the same state."""
    off = dict(dropout_rate=0.0, dropout_min_s=1e-3, dropout_max_s=20e-3, bias_step=[0.0] * 6, bias_step_time=0.0)
    assert {k: getattr(FtSensorConfig(), k) for k in off} == off == FtSensorConfig.FAULTS_OFF
    Before = _sensor_before_faults()
    if Before is None:
        pytest.skip(f"commit {BEFORE_FAULTS} is not in this clone's history")
    for base in (mini45(seed=3), FtSensorConfig(noise_force_std=0.05, seed=9, filter_time_constant=0.0)):
        configs = [base, base, replace(base, **off)]
        res = _sensor_run(configs, 300, system_type=[Before, FtSensor, FtSensor],
                          inputs_rng=np.random.default_rng(1))
        for new in res[1:]:
            for a, b in zip(new[:3], res[0][:3]):
                np.testing.assert_array_equal(a, b)
            assert new[3]._rng.bit_generator.state == res[0][3]._rng.bit_generator.state


def test_dropouts_leave_the_noise_sequence_unchanged():
    """Unfiltered, the readings outside the bursts equal those of the same sensor without dropouts, bit for bit, and
    both generators end in the same state (the bursts come from their own stream)."""
    base = mini45(seed=8, filter_time_constant=0.0)
    (w0, _, _, s0), (w1, _, h1, s1) = _sensor_run([base, replace(base, dropout_rate=0.05)], 5000,
                                                  inputs_rng=np.random.default_rng(3))
    lost = h1 == 0.0
    assert 0.02 < lost.mean() < 0.1
    # (y ← y + (u − y) with a = 1 differs from u by the rounding of the previous y, which a burst held)
    np.testing.assert_allclose(w1[~lost], w0[~lost], rtol=1e-13, atol=1e-12)
    assert np.all(np.isnan(w1[lost]))
    assert s1._rng.bit_generator.state == s0._rng.bit_generator.state


def test_filtered_reading_resumes_from_the_held_state():
    """A slow low-pass (τ = 1 s) rising to a constant reading u: through a burst its state is held, so the first
    reading after the burst is one filter step from the last one before it, y + a (u − y)."""
    from leafsystems.sensing.wrench import lowpass_gain

    cfg = FtSensorConfig(dropout_rate=0.05, seed=1, filter_time_constant=1.0)
    (ws, _, h, _), (w_ref, _, _, _) = _sensor_run([cfg, replace(cfg, filter_time_constant=0.0)], 5000)
    u, a = w_ref[-1], lowpass_gain(T, 1.0)
    lost = h == 0.0
    ends = np.flatnonzero(~lost[1:] & lost[:-1]) + 1  # first update after a burst
    starts = np.flatnonzero(lost[1:] & ~lost[:-1]) + 1
    assert ends.size > 10
    for e in ends:
        before = starts[starts < e][-1] - 1  # the last reading before the burst
        np.testing.assert_allclose(ws[e], ws[before] + a * (u - ws[before]), rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(ws[~lost])) and np.all(np.abs(ws[~lost][:, 5]) > 0)


def test_bias_step_appears_at_its_time():
    """A step of [0.01, 0, 0, 0, 1, −2] at t = 0.1005 s: absent from the updates before it, present in every one from
    the first update at or after it (unfiltered, noise-free: exactly the step)."""
    step = [0.01, 0.0, 0.0, 0.0, 1.0, -2.0]
    base = FtSensorConfig(filter_time_constant=0.0)
    (w0, _, _, _), (w1, _, h1, _) = _sensor_run([base, replace(base, bias_step=step, bias_step_time=0.1005)], 200)
    k0 = 101  # the update at 0.101 s
    np.testing.assert_array_equal(w1[:k0], w0[:k0])
    np.testing.assert_allclose(w1[k0:] - w0[k0:], np.tile(step, (200 - k0, 1)), atol=1e-12)
    assert np.all(h1 == 1.0)


@pytest.mark.parametrize("field,value", [("dropout_rate", -0.01), ("dropout_rate", 1.0), ("dropout_rate", np.nan),
                                         ("dropout_min_s", 0.0), ("dropout_max_s", 0.5e-3),
                                         ("bias_step", [1.0, 2.0]), ("bias_step", [np.inf] + [0.0] * 5),
                                         ("bias_step_time", -1.0)])
def test_bad_fault_options_are_refused_naming_the_field(field, value):
    plant, weld, tcp, bodies = _plant_and_sensor_args()
    with pytest.raises(ValueError, match=field):
        FtSensor(plant, weld, tcp, replace(FtSensorConfig(), **{field: value}), bodies)


def test_bad_hold_times_are_refused_naming_the_field():
    from leafsystems.alignment.contact_model import PegHole
    from leafsystems.alignment.sequencer import AlignmentConfig, AlignmentSequencer

    plant, _, tcp, _ = _plant_and_sensor_args()
    with pytest.raises(ValueError, match="wrench_hold_time"):
        CartesianController(plant, plant.GetModelInstanceByName("fanuc"), tcp, np.zeros(6),
                            CartesianConfig(wrench_hold_time=-0.01))
    with pytest.raises(ValueError, match="wrench_hold_time"):
        AlignmentSequencer(PegHole(), AlignmentConfig(wrench_hold_time=-1.0), 0.0)


# -- the consumers ----------------------------------------------------------------------------------------------------

def test_cartesian_controller_bridges_a_dropout_then_holds_still():
    """Force mode on a constant reading: a 10 ms NaN gap with a 20 ms hold moves on the held reading (the same q_d as
    without the gap), healthy 0 meanwhile; a 40 ms gap holds q_d after 20 ms; without the hold it holds q_d at once.
    Every q_d finite."""
    plant, _, tcp, _ = _plant_and_sensor_args()
    arm = plant.GetModelInstanceByName("fanuc")
    q0 = np.radians(StationConfig().q_home_deg)
    w = np.array([0.0, 0.0, 0.0, 1.0, 0.0, -2.0])

    def drive(hold, gap):
        ctrl = CartesianController(plant, arm, tcp, q0, CartesianConfig(wrench_hold_time=hold))
        sim = Simulator(ctrl)
        c = sim.get_mutable_context()
        ctrl.GetInputPort("twist_command").FixValue(c, np.zeros(6))
        ctrl.GetInputPort("compliance").FixValue(c, np.full(6, 1e-3))
        ctrl.GetInputPort("state").FixValue(c, np.r_[plant.GetDefaultPositions(), np.zeros(plant.num_velocities())])
        qs, hs = [], []
        for k in range(80):
            ctrl.GetInputPort("wrench_tcp").FixValue(c, np.full(6, np.nan) if k in gap else w)
            sim.AdvanceTo(k * T + T / 2)
            qs.append(ctrl.GetOutputPort("position_commanded").Eval(c).copy())
            hs.append(ctrl.GetOutputPort("healthy").Eval(c)[0])
        return np.array(qs), np.array(hs)

    q_ref, h_ref = drive(0.0, ())
    assert np.all(h_ref == 1.0) and np.linalg.norm(q_ref[-1] - q0) > 1e-5  # it moves
    q, h = drive(0.02, range(30, 40))
    np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-15)
    assert np.array_equal(h == 0.0, np.isin(np.arange(80), range(30, 40)))
    q, h = drive(0.02, range(30, 70))
    assert _all_finite(q)
    np.testing.assert_allclose(q[:50], q_ref[:50], atol=1e-15)  # bridged for 20 updates
    np.testing.assert_array_equal(q[50:70], np.tile(q[49], (20, 1)))  # then q_d held
    assert np.all(h[30:70] == 0.0) and h[75] == 1.0 and not np.array_equal(q[75], q[69])  # resumed
    q, h = drive(0.0, range(30, 40))
    np.testing.assert_array_equal(q[30:40], np.tile(q[29], (10, 1)))  # as before the option: held at once


def test_gmr_controller_holds_its_command_through_a_burst_and_resumes():
    """The GMR admittance behind a dropping sensor's reading: the command is held (finite) while the reading is NaN,
    healthy 0; after the burst it follows the reading again."""
    from diagrams.insertion_rig import make_controller
    from diagrams.assembly_cell import AssemblyCellConfig
    from diagrams.make_insertion_model import MODEL
    from leafsystems.admittance.gmr import GmrModel

    ctrl = make_controller(AssemblyCellConfig().insertion, GmrModel.load(MODEL))
    sim = Simulator(ctrl)
    c = sim.get_mutable_context()
    rng = np.random.default_rng(0)
    proc = DropoutProcess(0.05, 1, 20, np.random.default_rng(1))
    left, cmds, hs, lost = 0, [], [], []
    for k in range(2000):
        gone, left = proc.step(left)
        w = np.r_[rng.normal(0, 0.02, 3), rng.normal(0, 2.0, 2), -3.0 + rng.normal(0, 0.5)]
        ctrl.GetInputPort("wrench_tcp").FixValue(c, np.full(6, np.nan) if gone else w)
        sim.AdvanceTo(k * T + T / 2)
        cmds.append(ctrl.GetOutputPort("twist_command").Eval(c).copy())
        hs.append(ctrl.GetOutputPort("healthy").Eval(c)[0])
        lost.append(gone)
    cmds, hs, lost = np.array(cmds), np.array(hs), np.array(lost)
    assert lost.sum() > 20 and _all_finite(cmds)
    np.testing.assert_array_equal(hs == 0.0, lost)
    held = np.flatnonzero(lost[1:]) + 1
    np.testing.assert_array_equal(cmds[held], cmds[held - 1])  # held through the burst
    back = np.flatnonzero(~lost[1:] & lost[:-1]) + 1
    assert np.mean([not np.array_equal(cmds[b], cmds[b - 1]) for b in back]) > 0.9  # resumed


def test_alignment_sequencer_bridges_a_short_dropout_and_fails_a_long_one():
    from leafsystems.alignment.contact_model import PegHole
    from leafsystems.alignment.motions import press_wrench_command
    from leafsystems.alignment.sequencer import FAILURES, PHASES, SEQUENCER_RESULT_LAYOUT, AlignmentConfig, \
        AlignmentSequencer

    def run(gap, hold):
        seq = AlignmentSequencer(PegHole(), AlignmentConfig(wrench_hold_time=hold), lead_in_psi=1.1)
        sim = Simulator(seq)
        c = sim.get_mutable_context()
        X = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.55, 0.0, 0.25])
        seq.GetInputPort("X_WTcp").FixValue(c, AbstractValue.Make(X))
        seq.GetInputPort("estimate").FixValue(c, np.zeros(8))
        good = -press_wrench_command(1.1, 30.0, 10.0)
        phases, hs, cmds = [], [], []
        for k in range(80):
            seq.GetInputPort("wrench_tcp").FixValue(c, np.full(6, np.nan) if k in gap else good)
            sim.AdvanceTo(k * T + T / 2)
            phases.append(PHASES[int(seq.GetOutputPort("phase").Eval(c)[0])])
            hs.append(seq.GetOutputPort("healthy").Eval(c)[0])
            cmds.append(np.r_[seq.GetOutputPort("twist_command").Eval(c), seq.GetOutputPort("wrench_command").Eval(c)])
        reason = FAILURES[int(seq.GetOutputPort("result").Eval(c)[SEQUENCER_RESULT_LAYOUT["reason"]])]
        return phases, np.array(hs), np.array(cmds), reason

    phases, h, cmds, reason = run(range(30, 45), 0.02)
    assert "failed" not in phases and reason == "none" and _all_finite(cmds)
    assert np.array_equal(h == 0.0, np.isin(np.arange(80), range(30, 45)))
    phases, h, cmds, reason = run(range(30, 70), 0.02)
    assert phases[-1] == "failed" and reason == "bad_input" and phases[49] != "failed" and phases[50] == "failed"
    phases, _, _, reason = run(range(30, 32), 0.0)  # without the hold: fails at once, as before
    assert phases[30] == "failed" and reason == "bad_input"


# -- closed loop on the station ---------------------------------------------------------------------------------------

def _press_on_plate(ft: FtSensorConfig, hold: float, duration: float):
    """The force-mode press of tests/test_station.py (10 N on a welded plate, 1 ms steps), logged
    every period: commanded joint positions, ft.wrench_tcp, ft.healthy, fanuc.healthy."""
    probe = make_station(StationConfig(time_step=1e-3, hole=HoleConfig(enabled=False)))
    X = probe.GetOutputPort("fanuc.X_WTcp").Eval(probe.CreateDefaultContext())
    top = X.translation()[2] - 0.0005
    plate = ObjectConfig(name="plate", shape="box", size=[0.1, 0.1, 0.02],
                         xyz=[X.translation()[0], X.translation()[1], top - 0.01], welded=True, mu=0.3)
    config = StationConfig(time_step=1e-3, hole=HoleConfig(enabled=False), objects=[plate], ft=ft,
                           cartesian=CartesianConfig(wrench_hold_time=hold))
    builder = DiagramBuilder()
    station = builder.AddSystem(make_station(config))
    logs = {name: LogVectorOutput(station.GetOutputPort(name), builder, T) for name in
            ("fanuc.position_commanded", "ft.wrench_tcp", "ft.healthy", "fanuc.healthy", "plant.state")}
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    sc = station.GetMyMutableContextFromRoot(ctx)
    for name, value in {"fanuc.twist_command": np.zeros(6),
                        "fanuc.wrench_command": np.array([0, 0, 0, 0, 0, 10.0]),
                        "fanuc.compliance": np.array([0, 0, 0, 0, 0, 2e-4])}.items():
        station.GetInputPort(name).FixValue(sc, value)
    sim.AdvanceTo(duration)
    return {name: log.FindLog(ctx).data().T.copy() for name, log in logs.items()}


@pytest.mark.parametrize("rate,hold", [(0.01, 0.05), (0.05, 0.05), (0.05, 0.0)])
def test_press_with_dropouts_keeps_every_commanded_joint_position_finite(rate, hold):
    """2 s of force-mode press with a Mini45 dropping 1 % or 5 % of its samples (the controller bridging them, or,
    hold 0, holding still through them): no exception, every commanded joint position and the plant state finite,
    ft.healthy 0 exactly at the NaN readings, fanuc.healthy 0 there too, and the press still at 10 N at the end.
    Negative control: the same finiteness check fails on the raw reading, which does contain the NaN bursts."""
    r = _press_on_plate(mini45(seed=11, dropout_rate=rate), hold, 2.0)
    q = r["fanuc.position_commanded"]
    assert q.shape[0] >= 2000 and _all_finite(q) and _all_finite(r["plant.state"])
    lost = np.isnan(r["ft.wrench_tcp"]).any(axis=1)
    assert lost.sum() >= 10 and not _all_finite(r["ft.wrench_tcp"])  # the negative control
    assert _runs(lost).max() <= 20
    np.testing.assert_array_equal(r["ft.healthy"][:, 0] == 0.0, lost)
    assert _flags_follow(r["fanuc.healthy"][:, 0] == 0.0, lost)  # the controller reports each lost sample
    # (2 s hold only a few bursts: the fraction is measured over the long runs above)
    tail = r["ft.wrench_tcp"][-200:, 5]
    assert abs(np.nanmean(tail) + 10.0) < 1.5


def test_learned_insertion_with_dropouts_keeps_every_commanded_joint_position_finite():
    """0.6 s of the shipped certified GMR inserting (Ch. 3's station, 0.1 ms steps) with 5 % dropouts: the GMR holds
    its command through each burst (healthy 0), the arm bridges them, every commanded joint position stays finite and
    the peg goes down."""
    from diagrams.assembly_cell import AssemblyCellConfig
    from diagrams.insertion_rig import InsertionRig, insertion_station, make_controller, sample_start
    from diagrams.make_insertion_model import MODEL
    from leafsystems.admittance.gmr import GmrModel

    config = AssemblyCellConfig().insertion
    station = insertion_station(config)
    station = replace(station, ft=replace(station.ft, dropout_rate=0.05, seed=3),
                      cartesian=replace(station.cartesian, wrench_hold_time=0.05))
    rig = InsertionRig(station, ("gmr", make_controller(config, GmrModel.load(MODEL))), log_health=True)
    r = rig.run(sample_start(np.random.default_rng(0), (0.0, 1.0), 1.0), config.gap_mm * 1e-3, 3e-3, 0.6)
    assert _all_finite(r["position_commanded"]) and r["position_commanded"].shape[0] >= 600
    lost = np.isnan(r["wrench_tcp"]).any(axis=1)
    assert lost.sum() > 5 and not _all_finite(r["wrench_tcp"])
    np.testing.assert_array_equal(r["ft_healthy"][:, 0] == 0.0, lost)
    assert _flags_follow(r["policy_healthy"][:, 0] == 0.0, lost)  # the GMR reports each lost sample
    assert _flags_follow(r["arm_healthy"][:, 0] == 0.0, lost)  # the arm's controller bridges it
    assert -r["pose"][-1, 2] > 0.0  # below the top face


# -- config plumbing --------------------------------------------------------------------------------------------------

def test_scenario_yaml_turns_the_faults_on():
    """``station: {ft: {dropout_rate: …}}`` in a gmr_insertion config keeps the Mini45 defaults around it, and the
    shipped example YAML loads; with the faults off the demonstrations' cache key is the one of before."""
    from pathlib import Path

    from diagrams.insertion_rig import _demo_key
    from scenarios._common import load_config
    from scenarios.gmr_insertion import GmrInsertionConfig

    cfg = load_config(GmrInsertionConfig, "gmr_insertion",
                      data="station: {ft: {dropout_rate: 0.01}, cartesian: {wrench_hold_time: 0.05}}")
    assert cfg.station.ft.dropout_rate == 0.01 and cfg.station.cartesian.wrench_hold_time == 0.05
    assert cfg.station.ft.tare_samples == 50 and cfg.station.ft.noise_force_std == 1 / 16  # mini45 kept
    assert cfg.station.peg.tip_chamfer_mm == 1.0 and cfg.timeout_s == 3.2  # the scenario's own defaults kept
    example = Path(__file__).resolve().parents[1] / "scenarios" / "gmr_insertion_ft_dropout.yaml"
    ex = load_config(GmrInsertionConfig, "gmr_insertion", config_file=str(example))
    assert ex.station.ft.dropout_rate > 0 and ex.station.cartesian.wrench_hold_time > 0
    assert ex.station.ft.tare_samples == 50
    key = _demo_key(GmrInsertionConfig(), 0)
    assert "dropout_rate" not in key["station"]["ft"] and "wrench_hold_time" not in key["station"]["cartesian"]
    assert _demo_key(cfg, 0)["station"]["ft"]["dropout_rate"] == 0.01
