"""Station demo: the arm carries the peg from home to above the hole, descends under Cartesian control into the bore,
presses on the bore floor with 10 N by the force-control mode, holds, and retracts.

Writes ``results.json`` (``summary``: ``max_contact_force_N``, ``steady_press_force_N``, ``rtf``), ``ft.png`` (F/T
reading vs time) and ``replay.html``.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from diagrams.station import StationConfig, make_station
from scenarios._common import ScenarioContext, save_figure, scenario_main

DESCRIPTION = "FANUC station: carry the peg above the hole, descend, press with 10 N, hold, retract (F/T plot)."

APPROACH, DESCEND, PRESS, RETRACT, DONE = range(5)
PHASES = ("approach", "descend", "press", "retract", "done")


@dataclass
class StationDemoConfig:
    station: StationConfig = field(default_factory=StationConfig)
    approach_height: float = 0.005  # m above the hole's top face
    descend_speed: float = 0.01  # m/s
    contact_threshold: float = 2.0  # N: switch from velocity descent to force control
    press_force: float = 10.0  # N along the peg axis (tool z), exerted on the environment
    press_compliance: float = 2e-4  # m/s per N on the tool z axis
    hold_time: float = 1.0  # s at the commanded force
    retract_height: float = 0.06  # m above the top face
    retract_speed: float = 0.05  # m/s
    gain: float = 4.0  # 1/s, pose servo of the approach and retract
    max_speed: float = 0.1  # m/s
    timeout: float = 12.0  # s simulated


class PressSequencer(LeafSystem):
    """Approach → descend → press (force mode) → hold → retract, as a periodic discrete state machine.

    Inputs: X_WTcp (abstract RigidTransform), wrench_tcp (6,) [τ; f] of the environment on the tool, in TCP.
    State: [phase, phase start time] (2,).
    Outputs: twist_command (6,), wrench_command (6,), compliance (6,) in the TCP frame; phase (1,).
    """

    def __init__(self, config: StationDemoConfig, p_WHole, X_WTcp_home, period: float):
        super().__init__()
        self._cfg = config
        self._p_above = np.asarray(p_WHole, float) + [0, 0, config.approach_height]
        self._p_retract = np.asarray(p_WHole, float) + [0, 0, config.retract_height]
        self._R_WT = X_WTcp_home.rotation()
        self._pose = self.DeclareAbstractInputPort("X_WTcp", _abstract_pose())
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._s = self.DeclareDiscreteState(np.array([APPROACH, 0.0]))  # phase, phase start time
        self.DeclareVectorOutputPort("twist_command", 6, self._calc_twist, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("wrench_command", 6, self._calc_wrench, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("compliance", 6, self._calc_compliance, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetFromVector(self._state(c)[:1]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self._tw = self.DeclareDiscreteState(6)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _state(self, context):
        return context.get_discrete_state(self._s).get_value()

    def _servo(self, X_WT, p_goal) -> np.ndarray:
        """Twist in the TCP frame toward p_goal at the home orientation (proportional, speed-limited)."""
        v_W = self._cfg.gain * (p_goal - X_WT.translation())
        n = np.linalg.norm(v_W)
        if n > self._cfg.max_speed:
            v_W *= self._cfg.max_speed / n
        R_TW = X_WT.rotation().inverse()
        aa = (self._R_WT @ R_TW).ToAngleAxis()  # rotation from the current to the home orientation, in W
        w_W = self._cfg.gain * aa.angle() * aa.axis()
        return np.concatenate([R_TW @ w_W, R_TW @ v_W])

    def _update(self, context, discrete_state):
        phase, t0 = self._state(context)
        t = context.get_time()
        X_WT = self._pose.Eval(context)
        f_env = self._wrench.Eval(context)[3:]
        twist = np.zeros(6)
        new_phase = phase
        if phase == APPROACH:
            twist = self._servo(X_WT, self._p_above)
            if np.linalg.norm(X_WT.translation() - self._p_above) < 5e-6:  # inside the 15 µm clearance
                new_phase = DESCEND
        elif phase == DESCEND:
            twist[5] = self._cfg.descend_speed  # tool z points down, into the hole
            if -f_env[2] > self._cfg.contact_threshold:
                new_phase = PRESS
        elif phase == PRESS:
            if t - t0 > self._cfg.hold_time + 1.0:  # 1 s to settle, then the hold
                new_phase = RETRACT
        elif phase == RETRACT:
            twist[5] = -self._cfg.retract_speed
            if X_WT.translation()[2] > self._p_retract[2]:
                new_phase = DONE
        discrete_state.set_value(self._tw, twist)
        discrete_state.set_value(self._s, [new_phase, t if new_phase != phase else t0])

    def _calc_twist(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._tw).get_value())

    def _calc_wrench(self, context, output):
        w = np.zeros(6)
        if self._state(context)[0] == PRESS:
            w[5] = self._cfg.press_force
        output.SetFromVector(w)

    def _calc_compliance(self, context, output):
        c = np.zeros(6)
        if self._state(context)[0] == PRESS:
            c[5] = self._cfg.press_compliance
        output.SetFromVector(c)


def _abstract_pose():
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform

    return AbstractValue.Make(RigidTransform())


def run(config: StationDemoConfig, ctx: ScenarioContext) -> dict:
    meshcat = ctx.recording_meshcat()
    station_cfg = config.station
    h = station_cfg.hole
    p_WHole = np.array(h.xyz) + [0, 0, h.base_height]
    if meshcat is not None:
        meshcat.SetCameraPose(p_WHole + [0.45, -0.55, 0.35], p_WHole + [0, 0, 0.1])
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
    # The TCP's home pose, from the station's own kinematics.
    plant = station.GetSubsystemByName("plant")
    plant_ctx = plant.CreateDefaultContext()
    X_WT_home = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool")).CalcPoseInWorld(plant_ctx)
    seq = builder.AddNamedSystem("sequencer", PressSequencer(config, p_WHole, X_WT_home, station_cfg.controller_period))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    for port in ("twist_command", "wrench_command", "compliance"):
        builder.Connect(seq.GetOutputPort(port), station.GetInputPort(f"fanuc.{port}"))
    ft_log = LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, 1e-3)
    phase_log = LogVectorOutput(seq.GetOutputPort("phase"), builder, 1e-3)
    diagram = builder.Build()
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
