"""Real-time factor (simulated / wall time) of the station against the bare plant, run on demand:
``python -m benchmarks.station_rtf``.

Cases (each run ``--repeats`` times; medians reported):

- ``free_motion_1ms`` / ``free_motion_0.1ms``: the arm following a sinusoidal TCP twist in free space (no hole); the
  twist comes from C++ systems (``Sine`` → ``ZeroOrderHold``), so only the station's own systems run Python.
- ``tight_fit_press_0.1ms``: the station demo's press cell (:func:`diagrams.press_cell.make_press_cell`: peg carried
  over the hole, descent into the 15 µm-radial-clearance bore, 10 N press in force mode, hold, retract; the
  sequencer is a Python system) at 0.1 ms plant steps, run to the sequencer's ``done`` as the demo does.

The bare plant of each case (``bare``) is the same MultibodyPlant and SceneGraph (built as
:func:`diagrams.station.make_station` builds them: same models, hole, contact parameters and joint PD) without the
controller, the sensor or the command source: its desired joint state and feed-forward torque come from a
``TrajectorySource`` and a ``ZeroOrderHold`` at the controller's period replaying the controller's commands logged in
that case's station run (q_d logged each controller period; q̇_d = Δq_d / period; τ_g(q_d) as the controller
computes it), so it goes through the same motion and the same contacts.  ``replay_dq`` is the largest joint-position
difference (rad) between the station run and the replay at the end (a check that the replay reproduced the run).
``plant_only_free_*`` is the earlier reference: the plant without hole, holding its home posture under constant
commands.

``ratio`` = RTF(station) / RTF(bare), per repetition (station and bare run back to back), median over repetitions.
Each RTF is reported from wall time (``rtf``) and from process CPU time (``rtf_cpu``, less sensitive to other
processes on a shared machine).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput, Sine, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from diagrams.station import HoleConfig, StationConfig, make_station

CASES = ("free_motion_1ms", "free_motion_0.1ms", "tight_fit_press_0.1ms")


def _timed(simulator: Simulator, advance) -> dict:
    """Runs ``advance(simulator)`` and returns the simulated time and the wall and CPU seconds it took."""
    t_sim0 = simulator.get_context().get_time()
    wall, cpu = time.perf_counter(), time.process_time()
    advance(simulator)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    sim = simulator.get_context().get_time() - t_sim0
    return {"sim_s": sim, "wall_s": wall, "cpu_s": cpu, "rtf": sim / wall, "rtf_cpu": sim / cpu}


def _sine_twist(builder, period: float):
    """[0.2 sin 2t, 0, 0.3 cos 3t, 0.1 sin t, 0.1 cos 2t, 0.05 sin 3t] (TCP frame), sampled every ``period``."""
    sine = builder.AddSystem(Sine(np.array([0.2, 0.0, 0.3, 0.1, 0.1, 0.05]), np.array([2.0, 1.0, 3.0, 1.0, 2.0, 3.0]),
                                  np.array([0.0, 0.0, np.pi / 2, 0.0, np.pi / 2, 0.0])))
    hold = builder.AddSystem(ZeroOrderHold(period, 6))
    builder.Connect(sine.get_output_port(0), hold.get_input_port())
    return hold.get_output_port()


def station_free_motion(config: StationConfig, duration: float) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """The station following the sine twist for ``duration``: (timing, log times, logged q_d (6, N), final q)."""
    builder = DiagramBuilder()
    station = builder.AddSystem(make_station(config))
    builder.Connect(_sine_twist(builder, config.controller_period), station.GetInputPort("fanuc.twist_command"))
    q_log = LogVectorOutput(station.GetOutputPort("fanuc.position_commanded"), builder, config.controller_period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    timing = _timed(simulator, lambda s: s.AdvanceTo(duration))
    root = simulator.get_context()
    log = q_log.FindLog(root)
    q = station.GetOutputPort("fanuc.position_measured").Eval(station.GetMyContextFromRoot(root))
    return timing, log.sample_times(), log.data(), np.array(q)


def station_press(config: StationConfig, stop_time: float | None) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """The station demo's press cell (the diagram of :func:`diagrams.press_cell.make_press_cell`, rebuilt here with
    one more logger, q_d for the bare replay), advanced in 0.25 s chunks until the sequencer is done (as
    :func:`scenarios.station_demo.run`) or ``stop_time``; returns like :func:`station_free_motion`."""
    from leafsystems.sensing.press_sequencer import DONE, PHASES, PressSequencer
    from scenarios.station_demo import StationDemoConfig

    demo = StationDemoConfig(station=config)
    h = config.hole
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(config))
    plant = station.GetSubsystemByName("plant")
    X_WT_home = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool")).CalcPoseInWorld(
        plant.CreateDefaultContext())
    seq = builder.AddNamedSystem("sequencer", PressSequencer(demo, np.array(h.xyz) + [0, 0, h.base_height],
                                                             X_WT_home, config.controller_period))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    for port in ("twist_command", "wrench_command", "compliance"):
        builder.Connect(seq.GetOutputPort(port), station.GetInputPort(f"fanuc.{port}"))
    ft_log = LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, 1e-3)
    LogVectorOutput(seq.GetOutputPort("phase"), builder, 1e-3)
    q_log = LogVectorOutput(station.GetOutputPort("fanuc.position_commanded"), builder, config.controller_period)
    simulator = Simulator(builder.Build())
    root = simulator.get_mutable_context()
    simulator.Initialize()
    end = min(demo.timeout, stop_time) if stop_time else demo.timeout

    def phase():
        return int(seq.GetOutputPort("phase").Eval(seq.GetMyContextFromRoot(root))[0])

    def advance(sim):
        t = 0.0
        while t < end:
            t = min(t + 0.25, end)
            sim.AdvanceTo(t)
            if phase() == DONE:
                break

    timing = _timed(simulator, advance)
    log = q_log.FindLog(root)
    q = station.GetOutputPort("fanuc.position_measured").Eval(station.GetMyContextFromRoot(root))
    timing["final_phase"] = PHASES[phase()]
    timing["max_force_N"] = float(np.linalg.norm(ft_log.FindLog(root).data()[3:], axis=0).max())
    return timing, log.sample_times(), log.data(), np.array(q)


def bare_plant(config: StationConfig):
    """The station's MultibodyPlant and SceneGraph alone (one arm), built as :func:`diagrams.station.make_station`
    builds them: returns (builder, plant, arm instance)."""
    import models
    from diagrams.station import _add_object, _add_tool, _filter_arm_self_collisions, pose_from
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=config.time_step, contact_model="point", discrete_contact_approximation="sap",
        sap_near_rigid_threshold=config.sap_near_rigid_threshold), builder)
    arm = models.add_fanuc(plant, "fanuc")
    tool = plant.AddModelInstance("fanuc_tool")
    sensor = models.add_ft_sensor(plant, plant.GetFrameByName("tool0", arm), tool, mu=config.mu)
    _add_tool(plant, config, sensor, tool)
    if config.hole.enabled:
        h = config.hole
        spec = models.HoleSpec(clearance=h.clearance_mm * 1e-3, chamfer=h.chamfer_mm * 1e-3, depth=h.depth_mm * 1e-3,
                               segments=h.segments, base_height=h.base_height)
        models.add_hole_block(plant, plant.AddModelInstance("hole"), pose_from(h.xyz, h.rpy_deg), spec=spec,
                              mu=config.mu, stiffness=config.contact_stiffness)
    for obj in config.objects:
        _add_object(plant, obj)
    for k, j in enumerate(models.FANUC_JOINTS):
        plant.GetJointActuatorByName(j, arm).set_controller_gains(
            PdControllerGains(p=config.joint_kp[k], d=config.joint_kd[k]))
    _filter_arm_self_collisions(plant, scene_graph, [(arm, tool)])
    plant.Finalize()
    plant.SetDefaultPositions(arm, np.radians(config.q_home_deg))
    return builder, plant, arm


def _check_same_plant(config: StationConfig, plant) -> None:
    station_plant = make_station(config).GetSubsystemByName("plant")
    for what in ("num_bodies", "num_joints", "num_positions", "num_velocities", "num_collision_geometries"):
        if getattr(plant, what)() != getattr(station_plant, what)():
            raise RuntimeError(f"bare plant differs from the station's in {what}")


def bare_replay(config: StationConfig, times: np.ndarray, q_d: np.ndarray, end: float) -> tuple[dict, np.ndarray]:
    """The bare plant driven by the logged q_d until ``end``: (timing, final q).

    The log's sample L_k at t_k is the controller's state before its update at t_k (the start state, then the result
    of the update at t_k-1).  A ZeroOrderHold with the controller's period, started at L_0 and sampling L_k+1 at t_k
    from a TrajectorySource, changes its output at the same event times as the controller, so each plant step reads
    the command the station's plant read.
    """
    builder, plant, arm = bare_plant(config)
    _check_same_plant(config, plant)
    T = config.controller_period
    qdot = np.diff(q_d, axis=1) / T  # the controller sets q_k+1 = q_k + q̇ T
    ctx = plant.CreateDefaultContext()
    tau = np.empty_like(q_d)
    v = plant.GetVelocitiesFromArray(arm, np.arange(plant.num_velocities())).astype(int)
    for k in range(q_d.shape[1]):
        plant.SetPositions(ctx, arm, q_d[:, k])
        tau[:, k] = -plant.CalcGravityGeneralizedForces(ctx)[v]
    commands = np.vstack([q_d, np.hstack([np.zeros((6, 1)), qdot]), tau])  # the controller's state [q; q̇; τ_g]
    ahead = np.hstack([commands[:, 1:], commands[:, -1:]])  # at t_k, the result of the update at t_k
    breaks = np.append(times - T / 2, max(times[-1], end) + T)
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(
        breaks, np.hstack([ahead, ahead[:, -1:]]))))
    hold = builder.AddSystem(ZeroOrderHold(T, 18))
    demux = builder.AddSystem(Demultiplexer([12, 6]))
    builder.Connect(source.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), demux.get_input_port())
    builder.Connect(demux.get_output_port(0), plant.get_desired_state_input_port(arm))
    builder.Connect(demux.get_output_port(1), plant.get_actuation_input_port(arm))
    simulator = Simulator(builder.Build())
    hold.GetMyMutableContextFromRoot(simulator.get_mutable_context()).SetDiscreteState(commands[:, 0])
    simulator.Initialize()
    timing = _timed(simulator, lambda s: s.AdvanceTo(end))
    q = plant.GetPositions(plant.GetMyContextFromRoot(simulator.get_context()), arm)
    return timing, np.array(q)


def plant_only(time_step: float, duration: float) -> dict:
    """The plant without hole, arm at home under constant commands: no Python system in the loop."""
    config = StationConfig(time_step=time_step, hole=HoleConfig(enabled=False))
    builder, plant, arm = bare_plant(config)
    simulator = Simulator(builder.Build())
    ctx = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    q = np.radians(config.q_home_deg)
    plant.get_desired_state_input_port(arm).FixValue(ctx, np.concatenate([q, np.zeros(6)]))
    plant.get_actuation_input_port(arm).FixValue(ctx, np.zeros(6))
    simulator.Initialize()
    return _timed(simulator, lambda s: s.AdvanceTo(duration))


def run_case(case: str, duration: float, press_stop: float | None) -> dict:
    """One repetition of ``case``: the station run, then its bare replay."""
    if case.startswith("free_motion"):
        config = StationConfig(time_step=1e-3 if case.endswith("_1ms") else 1e-4, hole=HoleConfig(enabled=False))
        station, times, q_d, q_station = station_free_motion(config, duration if case.endswith("_1ms")
                                                             else duration / 3)
    else:
        config = StationConfig(time_step=1e-4)
        station, times, q_d, q_station = station_press(config, press_stop)
    bare, q_bare = bare_replay(config, times, q_d, station["sim_s"])
    return {"station": station, "bare": bare, "ratio": station["rtf"] / bare["rtf"],
            "ratio_cpu": station["rtf_cpu"] / bare["rtf_cpu"], "replay_dq": float(np.abs(q_bare - q_station).max())}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3.0, help="simulated seconds of free motion at 1 ms (a third of "
                                                               "it at 0.1 ms)")
    p.add_argument("--repeats", type=int, default=3, help="repetitions of every case (medians reported)")
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {', '.join(CASES)}")
    p.add_argument("--press-stop", type=float, default=None, help="stop the press at this simulated time (s) "
                                                                  "instead of at the sequencer's done")
    p.add_argument("--json", default=None, help="also write every repetition to this JSON file")
    args = p.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    unknown = set(cases) - set(CASES)
    if unknown:
        p.error(f"unknown cases {sorted(unknown)}; choose from {CASES}")
    runs = {c: [] for c in cases}
    refs = {"plant_only_free_1ms": [], "plant_only_free_0.1ms": []}
    for r in range(args.repeats):
        for c in cases:
            runs[c].append(run_case(c, args.duration, args.press_stop))
            print(f"  [{r + 1}/{args.repeats}] {c}: station rtf {runs[c][-1]['station']['rtf']:.3f}, bare rtf "
                  f"{runs[c][-1]['bare']['rtf']:.3f}, ratio {runs[c][-1]['ratio']:.3f} "
                  f"(cpu {runs[c][-1]['ratio_cpu']:.3f})", flush=True)
        refs["plant_only_free_1ms"].append(plant_only(1e-3, args.duration))
        refs["plant_only_free_0.1ms"].append(plant_only(1e-4, args.duration / 3))

    def med(values):
        return float(np.median(values))

    summary = {}
    print(f"\nStation vs bare plant, medians of {args.repeats} (RTF = simulated / wall time; ratio = station / bare, "
          f"per repetition):")
    print(f"  {'case':24s} {'station':>8s} {'bare':>8s} {'ratio':>7s} {'ratio_cpu':>9s} {'replay_dq':>10s}")
    for c, rs in runs.items():
        summary[c] = {"rtf_station": med([x["station"]["rtf"] for x in rs]), "rtf_bare": med([x["bare"]["rtf"]
                                                                                              for x in rs]),
                      "ratio": med([x["ratio"] for x in rs]), "ratio_cpu": med([x["ratio_cpu"] for x in rs]),
                      "replay_dq": max(x["replay_dq"] for x in rs)}
        s = summary[c]
        print(f"  {c:24s} {s['rtf_station']:8.3f} {s['rtf_bare']:8.3f} {s['ratio']:7.3f} {s['ratio_cpu']:9.3f} "
              f"{s['replay_dq']:10.1e}")
    for k, rs in refs.items():
        summary[k] = {"rtf": med([x["rtf"] for x in rs]), "rtf_cpu": med([x["rtf_cpu"] for x in rs])}
        print(f"  {k:24s} {summary[k]['rtf']:8.3f}  (no hole, constant commands)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"summary": summary, "runs": runs, "refs": refs}, f, indent=1, default=str)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
