"""Station demo: the arm carries the peg from home to above the hole, descends under Cartesian control into the bore,
presses on the bore floor with 10 N by the force-control mode, holds, and retracts.

Success: the press sequencer reaches ``done`` (``completed``); ``steady_press_force_N`` is the mean axial F/T reading
over the press phase after its first second (against the commanded ``press_force``); ``rtf`` is simulated over wall
time.  Writes ``results.json`` (``summary``: ``max_contact_force_N``, ``steady_press_force_N``, ``rtf``, ``completed``
and more), ``ft.png`` (F/T reading vs time) and ``replay.html`` (the run, the camera on the hole block).
"""

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator

from diagrams.press_cell import make_press_cell
from diagrams.station import StationConfig
from leafsystems.sensing.press_sequencer import DONE, PHASES, PRESS, PressConfig
from scenarios._common import ScenarioContext, frame_station, save_figure, scenario_main

DESCRIPTION = "FANUC station: carry the peg above the hole, descend, press with 10 N, hold, retract (F/T plot)."


@dataclass
class StationDemoConfig(PressConfig):
    station: StationConfig = field(default_factory=StationConfig)
    timeout: float = 12.0  # s simulated


def run(config: StationDemoConfig, ctx: ScenarioContext) -> dict:
    meshcat = ctx.recording_meshcat()
    station_cfg = config.station
    frame_station(meshcat, station_cfg)
    diagram, station, seq, ft_log, phase_log = make_press_cell(station_cfg, config, meshcat)
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    visualizer = station.GetSubsystemByName("meshcat_visualizer") if meshcat is not None else None
    if visualizer is not None:
        visualizer.StartRecording()
    simulator.Initialize()
    t_wall = time.perf_counter()
    t = 0.0
    dt_chunk = 0.25
    while t < config.timeout:
        t = min(t + dt_chunk, config.timeout)
        simulator.AdvanceTo(t)
        if seq.GetOutputPort("phase").Eval(seq.GetMyContextFromRoot(root))[0] == DONE:
            break
    wall = time.perf_counter() - t_wall
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()

    log = ft_log.FindLog(root)
    times, w = log.sample_times(), log.data().T
    phases = phase_log.FindLog(root).data()[0]
    force = np.linalg.norm(w[:, 3:], axis=1)
    press = phases == PRESS
    t_press = times[press]
    hold = press & (times > (t_press[0] + 1.0 if press.any() else np.inf))
    final_phase = int(phases[-1])
    summary = {
        "max_contact_force_N": float(force.max()),
        "steady_press_force_N": float(-w[hold, 5].mean()) if hold.any() else float("nan"),
        "press_force_commanded_N": config.press_force,
        "completed": final_phase == DONE,
        "final_phase": PHASES[final_phase],
        "sim_time_s": float(simulator.get_context().get_time()),
        "rtf": float(simulator.get_context().get_time() / wall),
        "time_step_s": station_cfg.time_step,
        "clearance_mm": station_cfg.hole.clearance_mm,
    }
    _plot(times, w, phases, ctx)
    return {"summary": summary}


def _plot(times, w, phases, ctx: ScenarioContext) -> None:
    import matplotlib.pyplot as plt

    fig, (ax_f, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for k, name in enumerate("xyz"):
        ax_f.plot(times, w[:, 3 + k], label=f"F{name}")
        ax_t.plot(times, w[:, k], label=f"M{name}")
    for ax in (ax_f, ax_t):
        for p in range(1, len(PHASES)):
            on = np.flatnonzero(phases == p)
            if on.size:
                ax.axvline(times[on[0]], color="0.7", lw=0.8)
        ax.legend(loc="upper left", ncol=3, fontsize=8)
        ax.grid(alpha=0.3)
    ax_f.set_ylabel("force on tool, TCP frame [N]")
    ax_t.set_ylabel("torque [N·m]")
    ax_t.set_xlabel("time [s]  (grey lines: approach | descend | press | retract | done)")
    fig.suptitle("Station demo: F/T reading (environment on tool, at the TCP, gravity-compensated)")
    save_figure(fig, ctx, "ft.png")


def main(argv=None):
    return scenario_main("station_demo", StationDemoConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
