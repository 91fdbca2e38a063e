"""The press cell of the station demo: the station with :class:`leafsystems.sensing.press_sequencer.PressSequencer`
on its Cartesian / force interface, and 1 kHz loggers of the F/T reading and the phase."""

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from diagrams.station import StationConfig, make_station
from leafsystems.sensing.press_sequencer import PressConfig, PressSequencer

__all__ = ["make_press_cell"]


def make_press_cell(station_cfg: StationConfig, press: PressConfig, meshcat=None):
    """Returns (diagram, station, sequencer, F/T logger, phase logger); the press is over the hole's top face."""
    h = station_cfg.hole
    p_WHole = np.array(h.xyz) + [0, 0, h.base_height]
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
    # The TCP's home pose, from the station's own kinematics.
    plant = station.GetSubsystemByName("plant")
    plant_ctx = plant.CreateDefaultContext()
    X_WT_home = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool")).CalcPoseInWorld(plant_ctx)
    seq = builder.AddNamedSystem("sequencer", PressSequencer(press, p_WHole, X_WT_home, station_cfg.controller_period))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    for port in ("twist_command", "wrench_command", "compliance"):
        builder.Connect(seq.GetOutputPort(port), station.GetInputPort(f"fanuc.{port}"))
    ft_log = LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, 1e-3)
    phase_log = LogVectorOutput(seq.GetOutputPort("phase"), builder, 1e-3)
    return builder.Build(), station, seq, ft_log, phase_log
