"""The alignment cell (Ch. 2): the station with the hole block at a random tilt and offset, a scripted lead-through
into the wedge of a three-point contact, and the alignment skill (F/T estimator + sequencer) wired to the arm.

One trial (:func:`alignment_trial`): the hole block is welded at a tilt and azimuth (``HoleConfig.rpy_deg``) no skill
is told; a scripted lead-through (the only part that knows the hole, :func:`lead_through_start`) places the arm by
inverse kinematics just above the wedge — offset toward the far rim by a random distance within the chamfer and
``start_lift_mm`` up the hole axis, its press aimed with a random error — and
:class:`leafsystems.alignment.sequencer.AlignmentSequencer` runs the skill with
:class:`leafsystems.alignment.estimator.FtMisalignmentEstimator`.  Success = the sequencer done, the end face
≥ ``insertion_depth`` below the true top face along the true axis, and the filtered F/T force |f| (``ft.wrench_tcp``)
never above ``alignment.force_limit`` during the compensation and the insertion (the press itself commands 31.6 N).

:func:`add_alignment_skill` is the wiring both this cell and the assembly cell (:mod:`diagrams.assembly_cell`) use.
"""

import copy
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from diagrams.monitors import PenetrationMonitor
from diagrams.station import StationConfig, initial_penetration, make_station, place_arm, solve_station_ik
from leafsystems.alignment.contact_model import PegHole, fit_friction, hole_offset_in_peg, planar_wrench_from_tcp
from leafsystems.alignment.estimator import FtMisalignmentEstimator
from leafsystems.alignment.motions import insertion_depth
from leafsystems.alignment.sequencer import (FAILURES, PHASES, SEQUENCER_RESULT_LAYOUT, AlignmentConfig,
                                             AlignmentSequencer)
from leafsystems.sensing.ft_sensor import mini45
from models.testbed import PegSpec

__all__ = ["AlignmentCellConfig", "AlignmentTrial", "CALIBRATION_TILTS_DEG", "peg_hole_geometry", "hole_rotation",
           "TiltedHole", "sample_tilted_hole", "lead_through_start", "add_alignment_skill", "alignment_trial",
           "planar_wrenches", "calibration_fit"]

CALIBRATION_TILTS_DEG = (10.36, 15.75, 20.38, 26.47)  # Fig. 2.7


@dataclass
class AlignmentCellConfig:
    # the Mini45 with its noise, a bias and the tare; Ch. 2's sharp peg (the contact model's geometry)
    station: StationConfig = field(default_factory=lambda: StationConfig(mu=0.25, ft=mini45()))
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    mu0: float = 0.4  # start of the friction fit (the nominal μ)
    # Hole azimuth of each calibration press (one per tilt of Fig. 2.7).  The planar model's bias depends on the
    # world azimuth of the lean (the end-face contacts' lateral force); presses spread over the azimuths fit an
    # effective μ for all of them.  The single-azimuth protocol (all 0°) is always run as well.
    calibration_azimuths_deg: list[float] = field(default_factory=lambda: [0.0, 90.0, 180.0, -90.0])
    tilt_range_deg: list[float] = field(default_factory=lambda: [5.0, 30.0])
    hole_offset_mm: float = 5.0  # the hole's top-face centre: uniform in ±this box around the default (x, y)
    start_offset_mm: list[float] = field(default_factory=lambda: [0.2, 1.0])  # lead-through start, toward the far rim
    start_lift_mm: float = 0.3  # lead-through start above the wedge along the hole axis
    aim_error_deg: float = 5.0  # lead-through press azimuth error: uniform in ±this
    estimator_window: float = 0.015  # s (10–20 ms during the sweep)
    max_press_error_deg: float = 5.0
    sim_timeout: float = 12.0  # s simulated per trial
    penetration_period: float = 1e-3  # s between penetration-depth checks


@dataclass
class AlignmentTrial:
    index: int
    seed: int
    config: AlignmentCellConfig
    mu_estimator: float
    tilt_deg: float | None = None  # fixed tilt (calibration) or None (random)
    azimuth_deg: float | None = None
    calibration: bool = False
    keep_trace: bool = False  # return the time series (F/T, phase, estimate) too


def peg_hole_geometry(station: StationConfig) -> PegHole:
    """The contact model's geometry of the station's peg and hole (radii, chamfer; m)."""
    r = PegSpec().diameter / 2
    return PegHole(hole_radius=r + station.hole.clearance_mm * 5e-4, peg_radius=r,
                   chamfer=station.hole.chamfer_mm * 1e-3)


def hole_rotation(tilt: float, azimuth: float) -> RotationMatrix:
    """R_WHole = R_z(azimuth) R_y(tilt): the hole axis leaning by ``tilt`` rad toward world azimuth ``azimuth``."""
    return RotationMatrix.MakeZRotation(azimuth) @ RotationMatrix.MakeYRotation(tilt)


@dataclass
class TiltedHole:
    """A trial's hole and lead-through draw: tilt and azimuth (rad), top-face offset (2,) m, lead-through start
    offset (m) and aim error (rad); ``station`` has the hole block placed, ``p_top`` (3,) and ``z_H`` (3,) are the
    true top-face centre and axis (out of the hole) in W."""

    tilt: float
    azimuth: float
    hole_offset: np.ndarray
    start_offset: float
    aim_error: float
    station: StationConfig
    p_top: np.ndarray
    z_H: np.ndarray


def sample_tilted_hole(rng: np.random.Generator, cfg: AlignmentCellConfig, tilt_deg: float | None = None,
                       azimuth_deg: float | None = None, calibration: bool = False) -> TiltedHole:
    """Draws tilt (uniform in ``tilt_range_deg`` unless given), azimuth (uniform), top-face offset (uniform in
    ±``hole_offset_mm``; none in calibration), start offset (uniform in ``start_offset_mm``) and aim error (uniform
    in ±``aim_error_deg``; none in calibration), in this order, and places the hole block in a copy of the station."""
    tilt = np.radians(tilt_deg if tilt_deg is not None else rng.uniform(*cfg.tilt_range_deg))
    azimuth = np.radians(azimuth_deg if azimuth_deg is not None else rng.uniform(-180.0, 180.0))
    hole_offset = rng.uniform(-1, 1, 2) * cfg.hole_offset_mm * 1e-3 * (not calibration)
    start_offset = rng.uniform(*cfg.start_offset_mm) * 1e-3
    aim_error = rng.uniform(-1, 1) * np.radians(cfg.aim_error_deg) * (not calibration)
    station = copy.deepcopy(cfg.station)
    h = station.hole
    R_hole = hole_rotation(tilt, azimuth)
    p_top = np.array(h.xyz, float) + [0.0, 0.0, h.base_height] + np.append(hole_offset, 0.0)
    z_H = R_hole.matrix()[:, 2]
    h.xyz = list(p_top - h.base_height * z_H)
    h.rpy_deg = list(np.degrees(RollPitchYaw(R_hole).vector()))
    return TiltedHole(float(tilt), float(azimuth), hole_offset, float(start_offset), float(aim_error), station,
                      p_top, z_H)


def lead_through_start(R_WT, p_Wtop, R_WHole, g: PegHole, offset: float, lift: float):
    """The lead-through's start pose and true contact geometry for a peg at orientation R_WT over a tilted hole.

    The relative tilt is α = ∠(z^P, z^H) (z^P = −z_T); x^P is the direction toward which z^H leans, and the model's
    hole frame is R_WH = R_WP·R_y(α) (Eq. 2.13) with O_H ``chamfer`` below the top face.  The three-point pose puts
    O_P at O_H − R_WP·d_P(α) (Eqs. 2.30–2.32); the start is ``offset`` along x^H and ``lift`` along z^H from it.

    Returns
    -------
    p_WT_start : (3,)
    alpha : float
        True relative tilt, rad.
    psi_T : float
        Azimuth of x^P in T (the aim of a correct press), rad.
    """
    R_WT = np.asarray(R_WT, float)
    z_P = -R_WT[:, 2]
    z_H = np.asarray(R_WHole, float)[:, 2]
    alpha = float(np.arccos(np.clip(z_P @ z_H, -1.0, 1.0)))
    x_P = z_H - (z_H @ z_P) * z_P
    x_P /= np.linalg.norm(x_P)
    R_WP = np.column_stack([x_P, np.cross(z_P, x_P), z_P])
    c, s = np.cos(alpha), np.sin(alpha)
    R_WH = R_WP @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    O_H = np.asarray(p_Wtop, float) - g.chamfer * z_H
    p_start = O_H - R_WP @ hole_offset_in_peg(alpha, g) + R_WH @ [offset, 0.0, lift]
    x_P_T = R_WT.T @ x_P
    return p_start, alpha, float(np.arctan2(x_P_T[1], x_P_T[0]))


def add_alignment_skill(builder: DiagramBuilder, station, g: PegHole, cfg: AlignmentCellConfig, mu_estimator: float,
                        lead_in_psi: float, period: float, calibration: bool = False):
    """Adds the estimator (``estimator``) and the sequencer (``sequencer``) and connects their inputs to the station
    (``ft.wrench_tcp``, ``fanuc.X_WTcp``) and to each other; the caller connects the sequencer's ``twist_command``,
    ``wrench_command`` and ``compliance``.  Returns (estimator, sequencer)."""
    estimator = builder.AddNamedSystem("estimator", FtMisalignmentEstimator(
        g, mu_estimator, period=period, window=cfg.estimator_window,
        max_press_error=np.radians(cfg.max_press_error_deg)))
    seq = builder.AddNamedSystem("sequencer", AlignmentSequencer(g, cfg.alignment, lead_in_psi, period=period,
                                                                 calibration=calibration))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), estimator.GetInputPort("wrench_tcp"))
    builder.Connect(seq.GetOutputPort("hold"), estimator.GetInputPort("hold"))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    builder.Connect(estimator.GetOutputPort("estimate"), seq.GetInputPort("estimate"))
    return estimator, seq


def alignment_trial(spec: AlignmentTrial, meshcat=None) -> dict:
    """One lead-through + alignment skill run (module docstring); plain numbers and lists (and traces if asked)."""
    cfg = spec.config
    rng = np.random.default_rng(spec.seed)
    hole = sample_tilted_hole(rng, cfg, spec.tilt_deg, spec.azimuth_deg, spec.calibration)
    station_cfg, p_top, z_H = hole.station, hole.p_top, hole.z_H
    g = peg_hole_geometry(station_cfg)

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
    R_WT0 = tcp.CalcPoseInWorld(plant.CreateDefaultContext()).rotation().matrix()
    p_start, alpha_start, psi_true = lead_through_start(R_WT0, p_top, hole_rotation(hole.tilt, hole.azimuth).matrix(),
                                                        g, hole.start_offset, cfg.start_lift_mm * 1e-3)
    period = station_cfg.controller_period
    estimator, seq = add_alignment_skill(builder, station, g, cfg, spec.mu_estimator, psi_true + hole.aim_error,
                                         period, calibration=spec.calibration)
    monitor = builder.AddNamedSystem("penetration", PenetrationMonitor(plant, cfg.penetration_period))
    builder.Connect(station.GetOutputPort("plant.contact_results"), monitor.GetInputPort("contact_results"))
    for port in ("twist_command", "wrench_command", "compliance"):
        builder.Connect(seq.GetOutputPort(port), station.GetInputPort(f"fanuc.{port}"))
    ft_log = LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, period)
    phase_log = LogVectorOutput(seq.GetOutputPort("phase"), builder, period)
    est_log = LogVectorOutput(estimator.GetOutputPort("estimate"), builder, period)
    q_log = LogVectorOutput(station.GetOutputPort("fanuc.position_measured"), builder, period)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    q_start = solve_station_ik(plant, RigidTransform(RotationMatrix(R_WT0), p_start),
                               np.radians(station_cfg.q_home_deg))
    place_arm(station, root, q_start)
    depth0 = initial_penetration(station, root)

    visualizer = station.GetSubsystemByName("meshcat_visualizer") if meshcat is not None else None
    if visualizer is not None:
        visualizer.StartRecording()
    t_wall = time.perf_counter()
    simulator.Initialize()
    t = 0.0
    seq_ctx = seq.GetMyContextFromRoot(root)
    while t < cfg.sim_timeout:
        t = min(t + 0.05, cfg.sim_timeout)
        simulator.AdvanceTo(t)
        if seq.GetOutputPort("phase").Eval(seq_ctx)[0] in (PHASES.index("done"), PHASES.index("failed")):
            break
    wall = time.perf_counter() - t_wall
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()

    L = SEQUENCER_RESULT_LAYOUT
    result = seq.GetOutputPort("result").Eval(seq_ctx).copy()
    log = ft_log.FindLog(root)
    times, wrenches = log.sample_times(), log.data().T
    phases = phase_log.FindLog(root).data()[0]
    t_latch = result[L["t_latch"]]
    in_window = (times > t_latch - cfg.estimator_window + 1e-9) & (times <= t_latch + 1e-9)
    window_wrench = wrenches[in_window].mean(axis=0) if in_window.any() else np.full(6, np.nan)
    R_WT_latch = result[L["R_WT"]].reshape(3, 3)
    alpha_true = float(np.arccos(np.clip(-R_WT_latch[:, 2] @ z_H, -1.0, 1.0)))
    X_WT_end = station.GetOutputPort("fanuc.X_WTcp").Eval(station.GetMyContextFromRoot(root))
    depth_end = insertion_depth(X_WT_end.translation(), p_top, z_H)
    force = np.linalg.norm(wrenches[:, 3:], axis=1)
    skill = (phases >= PHASES.index("press")) & (phases < PHASES.index("done"))
    after_press = (phases >= PHASES.index("backoff")) & (phases < PHASES.index("done"))
    peak_force = float(force[skill].max()) if skill.any() else 0.0
    peak_after = float(force[after_press].max()) if after_press.any() else 0.0
    final_phase = PHASES[int(seq.GetOutputPort("phase").Eval(seq_ctx)[0])]
    max_depth = float(monitor.GetOutputPort("max_depth").Eval(monitor.GetMyContextFromRoot(root))[0])
    success = (final_phase == "done" and depth_end >= cfg.alignment.insertion_depth
               and peak_after <= cfg.alignment.force_limit)
    out = {
        "index": spec.index, "seed": spec.seed, "calibration": spec.calibration,
        "tilt_hole_deg": float(np.degrees(hole.tilt)), "azimuth_deg": float(np.degrees(hole.azimuth)),
        "start_offset_mm": hole.start_offset * 1e3, "aim_error_deg": float(np.degrees(hole.aim_error)),
        "alpha_start_deg": float(np.degrees(alpha_start)), "alpha_true_deg": float(np.degrees(alpha_true)),
        "alpha_hat_deg": float(np.degrees(result[L["alpha"]])), "psi_hat": float(result[L["psi"]]),
        "p_WH_hat": result[L["p_WH"]].tolist(), "z_WH_hat": result[L["z_WH"]].tolist(),
        "p_WH_true": (p_top - g.chamfer * z_H).tolist(), "z_WH_true": z_H.tolist(),
        "R_WT_latch": R_WT_latch.ravel().tolist(), "p_WT_latch": result[L["p_WT"]].tolist(),
        "window_wrench": window_wrench.tolist(), "press_error_deg": float(np.degrees(result[L["press_error"]])),
        "final_phase": final_phase, "failure": FAILURES[int(result[L["reason"]])],
        "depth_end_mm": depth_end * 1e3, "peak_force_N": peak_force,
        "peak_force_after_press_N": peak_after, "max_penetration_mm": max_depth * 1e3,
        "initial_penetration_mm": depth0 * 1e3, "success": bool(success),
        "sim_time_s": float(root.get_time()), "wall_s": wall,
    }
    if spec.keep_trace:
        out["trace"] = {"t": times, "wrench": wrenches, "phase": phases, "estimate": est_log.FindLog(root).data().T,
                        "q": q_log.FindLog(root).data().T}
    return out


def planar_wrenches(window_wrenches) -> np.ndarray:
    """(n, 3) [F_x, F_z, M_y] of the contact model from TCP wrenches (n, 6) (``planar_wrench_from_tcp``)."""
    Fx, Fz, My, *_ = planar_wrench_from_tcp(np.asarray(window_wrenches, float))
    return np.stack([Fx, Fz, My], axis=-1)


def calibration_fit(presses: list[dict], g: PegHole, mu0: float, methods=("exact",), min_presses: int | None = None):
    """(W (n, 3), α (n,) rad, {method: μ*}) from calibration presses (Eq. 2.34, :func:`fit_friction`) that reached
    a slipping, aimed press; raises RuntimeError if fewer than ``min_presses`` (default min(2, len(presses))) did."""
    ok = [c for c in presses if c["final_phase"] == "done" and np.all(np.isfinite(c["window_wrench"]))]
    need = min(2, len(presses)) if min_presses is None else min_presses
    if not ok or len(ok) < need:
        raise RuntimeError(f"calibration: only {len(ok)} of {len(presses)} presses reached a slipping, aimed press")
    W = planar_wrenches([c["window_wrench"] for c in ok])
    a = np.radians([c["alpha_true_deg"] for c in ok])
    return W, a, {m: fit_friction(W, a, g, mu0=mu0, method=m) for m in methods}
