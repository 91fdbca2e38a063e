"""The assembly cell (Ch. 2 + 3): the alignment cell's tilted, offset hole and lead-through, the alignment skill, and
— when the sequencer reaches its ``feed`` phase — the hand-over (:class:`leafsystems.admittance.handover.SkillHandover`)
to the learned, certified GMR admittance that inserts the peg.

One trial (:func:`assembly_trial`), drawn as the alignment cell's (:func:`diagrams.alignment_cell.sample_tilted_hole`):

1. *Lead-through* (:func:`diagrams.alignment_cell.lead_through_start`, the only part that knows the hole): the arm is
   placed by inverse kinematics just above the wedge of a three-point contact, offset towards the far rim and aimed
   with a random error.
2. *Alignment* (Ch. 2): press into the wedge, estimate the hole's tilt and position from the three-point contact
   wrench, back off, re-orient onto the estimated axis ``preapproach_height`` above the estimated top face.
3. *Insertion* (Ch. 3): the feed rule down the peg axis, the GMR laterally and in tilt, in the TCP frame — which after
   the alignment is (nearly) the hole's frame.

Success: the end face ``depth_mm`` below the *true* top face along the true axis within the time budget.  Cycle time:
from the lead-through start to that depth.  Contact force: the station's filtered F/T reading (``ft.wrench_tcp``,
``insertion.insertion_ft_filter_s`` low-pass), mean ‖f‖ from the first contact after the hand-over to the end (the
alignment's press commands 31.6 N by design, so it is reported separately as a peak).
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from diagrams.alignment_cell import (AlignmentCellConfig, add_alignment_skill, hole_rotation, lead_through_start,
                                     peg_hole_geometry, sample_tilted_hole)
from diagrams.insertion_rig import InsertionConfig, make_controller
from diagrams.station import make_station, place_arm, solve_station_ik
from leafsystems.admittance.gmr import GmrModel
from leafsystems.admittance.handover import SkillHandover
from leafsystems.alignment.motions import insertion_depth
from leafsystems.alignment.sequencer import FAILED, PHASES, SEQUENCER_RESULT_LAYOUT

__all__ = ["AssemblyCellConfig", "AssemblyTrial", "assembly_trial"]


@dataclass
class AssemblyCellConfig:
    alignment: AlignmentCellConfig = field(default_factory=AlignmentCellConfig)
    # The learned insertion behind the station's 5 ms F/T low-pass, the one the alignment skill is tuned with, its
    # demonstrations recorded on the alignment's station (Ch. 2's sharp peg, μ, the Mini45): the peg it inserts.  The
    # hand-over comes after the alignment (residual ≲ 0.3 mm, ≲ 1.5°), so the demonstrations start 0–1 mm off the axis
    # (0–2 mm, Table 3.1's range, jams the learned insertion of make demo's trial: docs/notes/admittance.md).
    insertion: InsertionConfig = field(default_factory=lambda: InsertionConfig(
        insertion_ft_filter_s=0.005, station=AlignmentCellConfig().station, demo_offset_mm=[0.0, 1.0]))
    insert_timeout_s: float = 4.0  # s from the hand-over (the feed caps 20 mm + the pre-approach at ≈ 2.4 s)


@dataclass
class AssemblyTrial:
    index: int
    seed: int
    config: AssemblyCellConfig
    mu_estimator: float
    model_path: str
    keep_trace: bool = False



def assembly_trial(spec: AssemblyTrial, meshcat=None) -> dict:
    """One lead-through + alignment + learned insertion (module docstring); plain numbers (and traces if asked)."""
    cfg, acfg = spec.config, spec.config.alignment
    rng = np.random.default_rng(spec.seed)
    hole = sample_tilted_hole(rng, acfg)
    station_cfg, p_top, z_H = hole.station, hole.p_top, hole.z_H
    # the F/T low-pass the learned controller is certified behind (diagrams.insertion_rig.insertion_station)
    station_cfg.ft.filter_time_constant = cfg.insertion.insertion_ft_filter_s
    g = peg_hole_geometry(station_cfg)

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
    R_WT0 = tcp.CalcPoseInWorld(plant.CreateDefaultContext()).rotation().matrix()
    p_start, alpha_start, psi_true = lead_through_start(R_WT0, p_top, hole_rotation(hole.tilt, hole.azimuth).matrix(),
                                                        g, hole.start_offset, acfg.start_lift_mm * 1e-3)
    period = station_cfg.controller_period
    estimator, seq = add_alignment_skill(builder, station, g, acfg, spec.mu_estimator, psi_true + hole.aim_error,
                                         period)
    gmr_cfg = dataclasses.replace(cfg.insertion, station=station_cfg)
    gmr = builder.AddNamedSystem("gmr", make_controller(gmr_cfg, GmrModel.load(spec.model_path)))
    handover = builder.AddNamedSystem("handover", SkillHandover(period))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), gmr.GetInputPort("wrench_tcp"))
    builder.Connect(seq.GetOutputPort("phase"), handover.GetInputPort("phase"))
    builder.Connect(gmr.GetOutputPort("twist_command"), handover.GetInputPort("gmr_twist"))
    for key, port in (("twist", "twist_command"), ("wrench", "wrench_command"), ("compliance", "compliance")):
        builder.Connect(seq.GetOutputPort(port), handover.GetInputPort(f"sequencer_{key}"))
        builder.Connect(handover.GetOutputPort(port), station.GetInputPort(f"fanuc.{port}"))
    ft_log = LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, period)
    phase_log = LogVectorOutput(seq.GetOutputPort("phase"), builder, period)
    handed_log = LogVectorOutput(handover.GetOutputPort("handed_over"), builder, period)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    q_start = solve_station_ik(plant, RigidTransform(RotationMatrix(R_WT0), p_start),
                               np.radians(station_cfg.q_home_deg))
    place_arm(station, root, q_start)
    visualizer = station.GetSubsystemByName("meshcat_visualizer") if meshcat is not None else None
    if visualizer is not None:
        visualizer.StartRecording()
    simulator.Initialize()
    seq_ctx, hand_ctx = seq.GetMyContextFromRoot(root), handover.GetMyContextFromRoot(root)
    station_ctx = station.GetMyContextFromRoot(root)
    t, t_done, depth_log = 0.0, np.nan, []
    t_end = acfg.sim_timeout + cfg.insert_timeout_s
    while t < t_end - 1e-9:
        t = min(t + 0.02, t_end)
        simulator.AdvanceTo(t)
        depth = insertion_depth(station.GetOutputPort("fanuc.X_WTcp").Eval(station_ctx).translation(), p_top, z_H)
        depth_log.append((t, depth))
        handed = handover.GetOutputPort("handed_over").Eval(hand_ctx)[0] > 0.5
        if handed and depth >= gmr_cfg.depth_mm * 1e-3:
            t_done = t
            break
        if not handed and seq.GetOutputPort("phase").Eval(seq_ctx)[0] == FAILED:
            break
        t_h = hand_ctx.get_discrete_state(0).get_value()[1]
        if handed and t - t_h > cfg.insert_timeout_s:
            break
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()

    L = SEQUENCER_RESULT_LAYOUT
    result = seq.GetOutputPort("result").Eval(seq_ctx)
    t_h = float(hand_ctx.get_discrete_state(0).get_value()[1])
    log = ft_log.FindLog(root)
    times, w = log.sample_times(), log.data().T
    phases = phase_log.FindLog(root).data()[0]
    handed = handed_log.FindLog(root).data()[0] > 0.5
    force = np.linalg.norm(w[:, 3:], axis=1)
    after = handed & (force > 0.2)
    window = handed & (times >= times[after][0]) if after.any() else np.zeros_like(handed)
    R_WT_latch = result[L["R_WT"]].reshape(3, 3)
    alpha_true = float(np.arccos(np.clip(-R_WT_latch[:, 2] @ z_H, -1.0, 1.0))) if np.isfinite(R_WT_latch).all() \
        else float("nan")
    success = bool(np.isfinite(t_done))
    out = {
        "index": spec.index, "seed": spec.seed, "success": success,
        "tilt_hole_deg": float(np.degrees(hole.tilt)), "azimuth_deg": float(np.degrees(hole.azimuth)),
        "hole_offset_mm": (hole.hole_offset * 1e3).tolist(), "start_offset_mm": hole.start_offset * 1e3,
        "aim_error_deg": float(np.degrees(hole.aim_error)), "alpha_start_deg": float(np.degrees(alpha_start)),
        "alpha_true_deg": float(np.degrees(alpha_true)), "alpha_hat_deg": float(np.degrees(result[L["alpha"]])),
        "hole_position_error_mm": float(1e3 * np.linalg.norm(result[L["p_WH"]] - (p_top - g.chamfer * z_H))),
        "hole_axis_error_deg": float(np.degrees(np.arccos(np.clip(result[L["z_WH"]] @ z_H, -1, 1)))),
        "aligned": bool(np.isfinite(t_h)), "alignment_time_s": t_h,
        "insertion_time_s": float(t_done - t_h) if success else float("nan"),
        "cycle_time_s": float(t_done) if success else float("nan"),
        "final_depth_mm": float(depth_log[-1][1] * 1e3),
        "mean_contact_force_N": float(force[window].mean()) if window.any() else float("nan"),
        "peak_insertion_force_N": float(force[handed].max()) if handed.any() else float("nan"),
        "peak_alignment_force_N": float(force[~handed].max()) if (~handed).any() else 0.0,
        "final_sequencer_phase": PHASES[int(phases[-1])],
    }
    if spec.keep_trace:
        out["trace"] = {"t": times, "force": force, "phase": phases, "handed": handed,
                        "depth": np.array(depth_log)}
    return out
