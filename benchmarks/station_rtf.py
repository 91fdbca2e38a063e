"""Real-time factor (simulated / wall time) of the station, run on demand: ``python -m benchmarks.station_rtf``.

Cases:
- ``tight_fit_press``: the station demo (peg carried over the hole, descent into the 15 µm-radial-clearance bore, 10 N
  press on its floor in force mode, hold, retract) at 0.1 ms plant steps.
- ``free_motion_1ms`` / ``free_motion_0.1ms``: the arm following a sinusoidal TCP twist in free space.
- ``plant_only_free_1ms``: the same plant with constant joint commands and no Python systems — the floor the
  Python controllers are measured against (the ratio shows what they cost).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from diagrams.station import HoleConfig, StationConfig, make_station


class _SineTwist(LeafSystem):
    def __init__(self, period):
        super().__init__()
        self._v = self.DeclareDiscreteState(6)
        self.DeclareStateOutputPort("twist", self._v)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        t = context.get_time()
        state.set_value(self._v, [0.2 * np.sin(2 * t), 0, 0.3 * np.cos(3 * t), 0.1 * np.sin(t), 0.1 * np.cos(2 * t),
                                  0.05 * np.sin(3 * t)])


def free_motion(time_step: float, duration: float) -> float:
    config = StationConfig(time_step=time_step, hole=HoleConfig(enabled=False))
    builder = DiagramBuilder()
    station = builder.AddSystem(make_station(config))
    twist = builder.AddSystem(_SineTwist(config.controller_period))
    builder.Connect(twist.get_output_port(), station.GetInputPort("fanuc.twist_command"))
    sim = Simulator(builder.Build())
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return duration / (time.perf_counter() - t0)


def plant_only(time_step: float, duration: float) -> float:
    """The bare plant (arm + peg, implicit PD, constant commands): no Python system in the loop."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains

    import models

    config = StationConfig(time_step=time_step)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, contact_model="point",
                                                      discrete_contact_approximation="sap"), builder)
    arm = models.add_fanuc(plant)
    tool = plant.AddModelInstance("tool")
    sensor = models.add_ft_sensor(plant, plant.GetFrameByName("tool0", arm), tool)
    models.add_peg(plant, sensor, tool)
    for k, j in enumerate(models.FANUC_JOINTS):
        plant.GetJointActuatorByName(j, arm).set_controller_gains(
            PdControllerGains(p=config.joint_kp[k], d=config.joint_kd[k]))
    plant.Finalize()
    q = np.radians(config.q_home_deg)
    plant.SetDefaultPositions(arm, q)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    plant.get_desired_state_input_port(arm).FixValue(ctx, np.concatenate([q, np.zeros(6)]))
    plant.get_actuation_input_port(arm).FixValue(ctx, np.zeros(6))
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration)
    return duration / (time.perf_counter() - t0)


def tight_fit_press() -> dict:
    from scenarios import station_demo

    with tempfile.TemporaryDirectory() as out:
        results = station_demo.main(["--no-replay", "--out", out])
    return results["summary"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3.0, help="simulated seconds of each free-motion case")
    args = p.parse_args(argv)
    rows = {
        "free_motion_1ms": free_motion(1e-3, args.duration),
        "plant_only_free_1ms": plant_only(1e-3, args.duration),
        "free_motion_0.1ms": free_motion(1e-4, args.duration / 3),
        "plant_only_free_0.1ms": plant_only(1e-4, args.duration / 3),
    }
    press = tight_fit_press()
    rows["tight_fit_press_0.1ms"] = press["rtf"]
    print("\nStation real-time factor (simulated / wall time; targets: press >= 0.1, free motion at 1 ms >= 1):")
    for k, v in rows.items():
        print(f"  {k:26s} {v:7.2f}")
    print(f"  controllers' cost at 1 ms: RTF ratio station/plant-only = "
          f"{rows['free_motion_1ms'] / rows['plant_only_free_1ms']:.2f}")
    print(json.dumps({"rtf": rows, "press_summary": press}, default=float))
    return rows


if __name__ == "__main__":
    main()
