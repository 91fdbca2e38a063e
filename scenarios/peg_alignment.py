"""Auto-alignment from three-point contact (Ch. 2): calibration of μ (Fig. 2.7), then alignment trials on random holes
(Fig. 2.8, 2.9) in the FANUC station.

Each trial builds the station with the hole block welded at a random tilt (``HoleConfig.rpy_deg``) and azimuth; a
scripted lead-through (the only part that knows the hole) places the arm by inverse kinematics just above the wedge of
the three-point contact — offset toward the far rim by a random distance within the chamfer and ``start_lift`` up the
hole axis, its press aimed with a random error — and :class:`leafsystems.alignment.AlignmentSequencer` runs the skill:
lead-in (push into the wedge, compliant tilt hold), press (re-aimed from the measured moment), estimate (tilt swept
up, :class:`leafsystems.ft_estimator.FtMisalignmentEstimator` on a short window), back-off, re-orientation and
re-positioning, feed, hybrid force/velocity insertion.  Success = the sequencer done, the end face ≥ 20 mm below the
true top face along the true axis, and the *filtered* F/T force |f| (``ft.wrench_tcp``, 5 ms low-pass) never above
``alignment.force_limit`` during the compensation and the insertion (the press itself commands 31.6 N).

The calibration presses the known hole at the four tilts of Fig. 2.7, once with the hole leaning toward four world
azimuths (0°, 90°, 180°, −90°: the μ the skill uses) and once all at 0° (a single-azimuth protocol like the
dissertation's): the effective μ depends on the world azimuth of the lean (``summarise``), and the summary compares
both on the same trials.

Measured (``--trials 100 --jobs 2 --no-replay``, seed 0, 92 min): 96/100 inserted; mean |tilt error| 0.88° and
|O_H error| 0.074 mm over all 100 (0.39° and 0.039 mm without the two 5° holes); μ* 0.2479 (4 azimuths) and 0.2555
(all at 0°) against the simulated 0.25.  Failures: the two holes tilted ≈ 5° wedged during the sweep (M_y rose with
the hold torque while the peg did not turn; estimates 28° and 34°, insertion timed out), and two at 28° reached the
45 N force limit where the chamfer meets the bore (estimates 1.0° low).

Writes ``results.json`` (``summary``: ``success_rate``, ``mean_abs_tilt_error_deg``, ``mean_abs_position_error_mm``,
``mu_fitted``, ``mu_true``, ``trials``, ``clearance_mm``, ``time_step_s`` and more), ``tilt.png`` (Fig. 2.8),
``position.png`` (Fig. 2.9), ``closed_form_error.png`` and ``estimators.png`` (planar with the true μ, planar with the
calibrated μ, rim3d, on the same trials).
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from diagrams.station import StationConfig
from leafsystems.alignment import FAILURES, PHASES, SEQUENCER_RESULT_LAYOUT, AlignmentConfig
from leafsystems.contact_model import PegHole
from leafsystems.io import atomic_write_json
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = ("Ch. 2 auto-alignment: μ calibration at four tilts, then random tilted holes: estimate from three-point "
               "contact, compensate, insert 20 mm (Fig. 2.7-2.9).")

CALIBRATION_TILTS_DEG = (10.36, 15.75, 20.38, 26.47)  # Fig. 2.7


@dataclass
class PegAlignmentConfig:
    station: StationConfig = field(default_factory=lambda: StationConfig(mu=0.25))
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    mu0: float = 0.4  # start of the friction fit (the nominal μ)
    # Hole azimuth of each calibration press (one per tilt of Fig. 2.7).  The planar model's bias depends on the
    # world azimuth of the lean (the end-face contacts' lateral force, see summarise()); presses spread over the
    # azimuths fit an effective μ for all of them.  The single-azimuth protocol (all 0°) is always run as well.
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
class TrialSpec:
    index: int
    seed: int
    config: PegAlignmentConfig
    mu_estimator: float
    tilt_deg: float | None = None  # fixed tilt (calibration) or None (random)
    azimuth_deg: float | None = None
    calibration: bool = False
    keep_trace: bool = False  # return the time series (F/T, phase, estimate) too


def _geometry(station: StationConfig) -> PegHole:
    from models.testbed import PegSpec

    r = PegSpec().diameter / 2
    return PegHole(hole_radius=r + station.hole.clearance_mm * 5e-4, peg_radius=r,
                   chamfer=station.hole.chamfer_mm * 1e-3)


def _hole_rotation(tilt: float, azimuth: float):
    from pydrake.math import RotationMatrix

    return RotationMatrix.MakeZRotation(azimuth) @ RotationMatrix.MakeYRotation(tilt)


def _solve_ik(plant, X_WT_goal, q_guess) -> np.ndarray:
    """Arm joint positions (6,) putting the TCP at ``X_WT_goal`` (Drake ``InverseKinematics``)."""
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    arm = plant.GetModelInstanceByName("fanuc")
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
    ik = InverseKinematics(plant, with_joint_limits=True)
    p = X_WT_goal.translation()
    ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p - 1e-9, p + 1e-9)
    ik.AddOrientationConstraint(plant.world_frame(), X_WT_goal.rotation(), tcp, RotationMatrix(), 1e-9)
    q0 = np.zeros(plant.num_positions())
    plant.SetPositionsInArray(arm, q_guess, q0)
    result = Solve(ik.prog(), q0)
    if not result.is_success():
        raise RuntimeError(f"lead-through IK failed for the TCP pose {X_WT_goal}")
    return plant.GetPositionsFromArray(arm, result.GetSolution(ik.q()))


def _penetration_monitor(plant):
    """A periodic system tracking the deepest point-contact penetration (m) seen so far (output ``max_depth``)."""
    from pydrake.systems.framework import LeafSystem

    class PenetrationMonitor(LeafSystem):
        """Input: contact_results (abstract ContactResults).  State/output: max_depth (1,) m."""

        def __init__(self, period):
            super().__init__()
            self._cr = self.DeclareAbstractInputPort("contact_results",
                                                     plant.get_contact_results_output_port().Allocate())
            self._max = self.DeclareDiscreteState(1)
            self.DeclareStateOutputPort("max_depth", self._max)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

        def _update(self, context, discrete_state):
            cr = self._cr.Eval(context)
            depth = context.get_discrete_state(self._max).get_value()[0]
            for i in range(cr.num_point_pair_contacts()):
                depth = max(depth, cr.point_pair_contact_info(i).point_pair().depth)
            discrete_state.set_value(self._max, [depth])

    return PenetrationMonitor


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
    from leafsystems.contact_model import hole_offset_in_peg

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


def run_trial(spec: TrialSpec) -> dict:
    """One lead-through + alignment skill run; returns plain numbers and arrays (see the module docstring)."""
    import copy

    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from diagrams.station import make_station
    from leafsystems.alignment import AlignmentSequencer, insertion_depth
    from leafsystems.ft_estimator import FtMisalignmentEstimator

    cfg = spec.config
    rng = np.random.default_rng(spec.seed)
    tilt = np.radians(spec.tilt_deg if spec.tilt_deg is not None else rng.uniform(*cfg.tilt_range_deg))
    azimuth = np.radians(spec.azimuth_deg if spec.azimuth_deg is not None else rng.uniform(-180.0, 180.0))
    hole_offset = rng.uniform(-1, 1, 2) * cfg.hole_offset_mm * 1e-3 * (not spec.calibration)
    start_offset = rng.uniform(*cfg.start_offset_mm) * 1e-3
    aim_error = rng.uniform(-1, 1) * np.radians(cfg.aim_error_deg) * (not spec.calibration)

    station_cfg = copy.deepcopy(cfg.station)
    h = station_cfg.hole
    g = _geometry(station_cfg)
    R_hole = _hole_rotation(tilt, azimuth)
    p_top = np.array(h.xyz, float) + [0.0, 0.0, h.base_height] + np.append(hole_offset, 0.0)
    z_H = R_hole.matrix()[:, 2]
    h.xyz = list(p_top - h.base_height * z_H)
    h.rpy_deg = list(np.degrees(RollPitchYaw(R_hole).vector()))

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg))
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
    X_WT_home = tcp.CalcPoseInWorld(plant.CreateDefaultContext())
    R_WT0 = X_WT_home.rotation().matrix()
    p_start, alpha_start, psi_true = lead_through_start(R_WT0, p_top, R_hole.matrix(), g, start_offset,
                                                        cfg.start_lift_mm * 1e-3)
    period = station_cfg.controller_period
    estimator = builder.AddNamedSystem("estimator", FtMisalignmentEstimator(
        g, spec.mu_estimator, period=period, window=cfg.estimator_window,
        max_press_error=np.radians(cfg.max_press_error_deg)))
    seq = builder.AddNamedSystem("sequencer", AlignmentSequencer(
        g, cfg.alignment, psi_true + aim_error, period=period, calibration=spec.calibration))
    monitor = builder.AddNamedSystem("penetration", _penetration_monitor(plant)(cfg.penetration_period))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), estimator.GetInputPort("wrench_tcp"))
    builder.Connect(seq.GetOutputPort("hold"), estimator.GetInputPort("hold"))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    builder.Connect(estimator.GetOutputPort("estimate"), seq.GetInputPort("estimate"))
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
    plant_ctx = plant.GetMyMutableContextFromRoot(root)
    arm = plant.GetModelInstanceByName("fanuc")
    q_start = _solve_ik(plant, RigidTransform(RotationMatrix(R_WT0), p_start), np.radians(station_cfg.q_home_deg))
    plant.SetPositions(plant_ctx, arm, q_start)
    controller = station.GetSubsystemByName("fanuc.controller")
    controller.set_commanded_positions(controller.GetMyMutableContextFromRoot(root), q_start)
    depth0 = _initial_penetration(station, root)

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
        "tilt_hole_deg": float(np.degrees(tilt)), "azimuth_deg": float(np.degrees(azimuth)),
        "start_offset_mm": start_offset * 1e3, "aim_error_deg": float(np.degrees(aim_error)),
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


def _initial_penetration(station, root) -> float:
    """Deepest penetration (m) of the placed start pose (0 if the lead-through placed the peg clear of the hole)."""
    query = station.GetOutputPort("query_object").Eval(station.GetMyContextFromRoot(root))
    pairs = query.ComputePointPairPenetration()
    return max((p.depth for p in pairs), default=0.0)


def _planar(window_wrenches):
    from leafsystems.contact_model import planar_wrench_from_tcp

    Fx, Fz, My, *_ = planar_wrench_from_tcp(np.asarray(window_wrenches, float))
    return np.stack([Fx, Fz, My], axis=-1)


def _offline_errors(trials, g: PegHole, mu: float, method: str, end_face_coeffs=None):
    """Tilt error (deg) and |O_H error| (mm) of one estimator on the trials' recorded windows and TCP poses.

    ``method="end_face"``: :func:`contact_model.estimate_tilt_end_face` with κ = ``end_face_ratio_at(φ̂,
    end_face_coeffs)``, φ̂ the world azimuth of the estimated x^P (from ψ̂ and the TCP pose at the latch).
    """
    from pydrake.math import RigidTransform, RotationMatrix

    from leafsystems.alignment import hole_in_world
    from leafsystems.contact_model import (end_face_ratio_at, estimate_tilt_end_face, misalignment_from_tcp_wrench,
                                           planar_wrench_from_tcp)

    tilt_err, pos_err = [], []
    for tr in trials:
        w = np.asarray(tr["window_wrench"], float)
        # a trial that failed before the latch has no window (and misalignment_from_tcp_wrench raises on NaN ψ)
        valid = np.all(np.isfinite(w))
        R_WT = np.asarray(tr["R_WT_latch"]).reshape(3, 3)
        if valid and method == "end_face":
            Fx, Fz, My, psi, _, valid = planar_wrench_from_tcp(w)
            x_P = R_WT @ [np.cos(psi), np.sin(psi), 0.0]
            kappa = end_face_ratio_at(np.arctan2(x_P[1], x_P[0]), end_face_coeffs)
            alpha, ok = estimate_tilt_end_face(Fx, Fz, My, g, mu, kappa)
            valid = bool(valid and ok)
        elif valid:
            alpha, psi, _, valid = misalignment_from_tcp_wrench(w, g, mu, method)
        if not valid:
            tilt_err.append(np.nan)
            pos_err.append(np.nan)
            continue
        X_WT = RigidTransform(RotationMatrix(R_WT), tr["p_WT_latch"])
        p_WH, _ = hole_in_world(X_WT, float(alpha), float(psi), g)
        tilt_err.append(np.degrees(alpha) - tr["alpha_true_deg"])
        pos_err.append(1e3 * np.linalg.norm(p_WH - np.asarray(tr["p_WH_true"])))
    return np.array(tilt_err), np.array(pos_err)


def _lateral_error_mm(tr) -> float:
    """Error of the estimated O_H across the true hole axis (the dissertation's L_PH error, Fig. 2.9), mm."""
    d = np.asarray(tr["p_WH_hat"]) - np.asarray(tr["p_WH_true"])
    z = np.asarray(tr["z_WH_true"])
    return float(1e3 * np.linalg.norm(d - (d @ z) * z))


def run(config: PegAlignmentConfig, ctx: ScenarioContext) -> dict:
    g = _geometry(config.station)
    # 1. Calibration (Fig. 2.7): the known hole at the four tilts, the wrench of the slipping press recorded; once at
    # the configured azimuths (the skill's μ) and once all at azimuth 0° (the single-azimuth protocol, for comparison).
    tilts = CALIBRATION_TILTS_DEG if not ctx.quick else CALIBRATION_TILTS_DEG[::3]  # --quick: 10.36° and 26.47°
    azimuths = config.calibration_azimuths_deg if not ctx.quick else config.calibration_azimuths_deg[::3]
    if len(config.calibration_azimuths_deg) != len(CALIBRATION_TILTS_DEG):
        raise ValueError(f"calibration_azimuths_deg needs one azimuth per calibration tilt "
                         f"({len(CALIBRATION_TILTS_DEG)}), got {config.calibration_azimuths_deg}")
    sets = {"spread": azimuths, "az0": [0.0] * len(tilts)}
    cal_specs = [TrialSpec(k, 10_000 + ctx.seed * 100 + k, config, config.mu0, tilt_deg=a, azimuth_deg=az,
                           calibration=True) for name, azs in sets.items() for k, (a, az) in enumerate(zip(tilts, azs))]
    cal_all = map_trials(run_trial, cal_specs, jobs=ctx.jobs, desc="calibration")
    cal, cal_az0 = cal_all[:len(tilts)], cal_all[len(tilts):]
    fits = {name: _calibrate(c, g, config.mu0) for name, c in (("spread", cal), ("az0", cal_az0))}
    W_cal, a_cal, mu_fit, mu_fit_rim3d = fits["spread"]
    mu_fit_az0 = fits["az0"][2]

    # 2. Trials on random holes, the skill's estimator with the calibrated μ; the raw trials are saved after each
    # chunk (trials.json), so a long run that is stopped keeps what it has (trial k's seed does not depend on n).
    n = ctx.trials_or(25, 2)
    specs = [TrialSpec(k, ctx.seed * 1_000_003 + k, config, mu_fit) for k in range(n)]
    trials = []
    for start in range(0, n, 10):
        trials += map_trials(run_trial, specs[start:start + 10], jobs=ctx.jobs, desc=f"trials {start + 1}-")
        atomic_write_json(ctx.out_dir / "trials.json", {"mu_fitted": mu_fit, "mu_fitted_rim3d": mu_fit_rim3d,
                                                        "mu_fitted_az0": mu_fit_az0, "calibration": cal,
                                                        "calibration_az0": cal_az0, "trials": trials})
    return summarise(config, cal + cal_az0, W_cal, a_cal, mu_fit, mu_fit_rim3d, mu_fit_az0, trials, ctx)


def _calibrate(cal, g: PegHole, mu0: float):
    """(W (n, 3), α (n,) rad, μ* planar, μ* rim3d) from calibration presses (Eq. 2.34); raises if < 2 usable."""
    from leafsystems.contact_model import fit_friction

    ok = [c for c in cal if c["final_phase"] == "done" and np.all(np.isfinite(c["window_wrench"]))]
    if len(ok) < min(2, len(cal)):
        raise RuntimeError(f"calibration: only {len(ok)} of {len(cal)} presses reached a slipping, aimed press: {cal}")
    W = _planar([c["window_wrench"] for c in ok])
    a = np.radians([c["alpha_true_deg"] for c in ok])
    return W, a, fit_friction(W, a, g, mu0=mu0), fit_friction(W, a, g, mu0=mu0, method="rim3d")


def summarise_saved(trials_json, out_dir, config: PegAlignmentConfig | None = None) -> dict:
    """:func:`summarise` from a run's ``trials.json`` (written after every 10 trials), e.g. of a stopped long run.

    ``config`` must be the run's (default: the dataclass defaults); figures go to ``out_dir``.  Returns the same
    dict as :func:`run`, e.g. ``summarise_saved("out/peg_alignment/trials.json", "out/partial")["summary"]``.
    """
    from pathlib import Path

    from leafsystems.io import read_json

    config = config if config is not None else PegAlignmentConfig()
    saved = read_json(trials_json)
    g = _geometry(config.station)
    W_cal, a_cal, mu_fit, mu_fit_rim3d = _calibrate(saved["calibration"], g, config.mu0)
    mu_fit_az0 = _calibrate(saved["calibration_az0"], g, config.mu0)[2]
    ctx = ScenarioContext(name="peg_alignment", out_dir=Path(out_dir))
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    return summarise(config, saved["calibration"] + saved["calibration_az0"], W_cal, a_cal, mu_fit, mu_fit_rim3d,
                     mu_fit_az0, saved["trials"], ctx)


def summarise(config: PegAlignmentConfig, cal, W_cal, a_cal, mu_fit, mu_fit_rim3d, mu_fit_az0, trials, ctx) -> dict:
    """The summary, estimator comparison and figures from the calibration and the trials' raw results."""
    g = _geometry(config.station)
    mu_true = float(config.station.mu)
    n = len(trials)

    success = np.array([t["success"] for t in trials])
    estimated = np.array([np.isfinite(t["alpha_hat_deg"]) for t in trials])
    tilt_err = np.array([t["alpha_hat_deg"] - t["alpha_true_deg"] for t in trials])
    pos_err = np.array([1e3 * np.linalg.norm(np.subtract(t["p_WH_hat"], t["p_WH_true"])) for t in trials])
    lat_err = np.array([_lateral_error_mm(t) for t in trials])
    compare = {}
    for name, mu, method in (("planar_true_mu", mu_true, "exact"), ("planar_calibrated", mu_fit, "exact"),
                             ("planar_calibrated_az0", mu_fit_az0, "exact"),
                             ("closed_form_calibrated", mu_fit, "closed_form"), ("rim3d_true_mu", mu_true, "rim3d"),
                             ("rim3d_calibrated", mu_fit_rim3d, "rim3d")):
        te, pe = _offline_errors(trials, g, mu, method)
        compare[name] = _comparison(mu, te, pe)
    # the correction: κ(φ) = k0 + k2 cos 2φ fitted on all calibration presses (at the planar μ*), then α̂ with it
    from leafsystems.contact_model import fit_end_face_ratio

    cal_ok = [c for c in cal if c["final_phase"] == "done" and np.all(np.isfinite(c["window_wrench"]))]
    phi_cal = np.radians([c["azimuth_deg"] for c in cal_ok])
    if np.unique(np.round(np.cos(2 * phi_cal), 6)).size >= 2:
        end_face_coeffs = fit_end_face_ratio(_planar([c["window_wrench"] for c in cal_ok]),
                                             np.radians([c["alpha_true_deg"] for c in cal_ok]), phi_cal, g, mu_fit)
        te, pe = _offline_errors(trials, g, mu_fit, "end_face", end_face_coeffs)
    else:  # the presses that succeeded do not determine the cos 2φ term
        end_face_coeffs, te, pe = np.full(2, np.nan), np.full(len(trials), np.nan), np.full(len(trials), np.nan)
    compare["end_face_calibrated"] = {**_comparison(mu_fit, te, pe), "end_face_coeffs": end_face_coeffs.tolist()}
    # the cause of the azimuth-dependent bias: the end-face forces' lateral share κ (planar model: κ = μ)
    from leafsystems.contact_model import end_face_force_ratio

    latched = [t for t in trials if np.all(np.isfinite(t["window_wrench"]))]
    kappa = (end_face_force_ratio(*_planar([t["window_wrench"] for t in latched]).T,
                                  np.radians([t["alpha_true_deg"] for t in latched]), g, mu_true)
             if latched else np.array([]))
    az_latched = np.array([t["azimuth_deg"] for t in latched])
    near_plane = np.abs(np.sin(np.radians(az_latched))) < 0.5  # lean within ±30° of the arm's x–z plane
    penetration = max(t["max_penetration_mm"] for t in cal + trials)
    summary = {
        "success_rate": float(success.mean()),
        "mean_abs_tilt_error_deg": _nanmean(np.abs(tilt_err[estimated])),
        "mean_abs_position_error_mm": _nanmean(pos_err[estimated]),
        "mean_abs_lateral_position_error_mm": _nanmean(lat_err[estimated]),
        "mu_fitted": mu_fit,
        "mu_true": mu_true,
        "mu_fitted_rim3d": mu_fit_rim3d,
        "mu_fitted_az0": mu_fit_az0,
        "calibration_azimuths_deg": list(config.calibration_azimuths_deg),
        "trials": n,
        "successes": int(success.sum()),
        "estimates": int(estimated.sum()),
        "clearance_mm": config.station.hole.clearance_mm,
        "chamfer_mm": config.station.hole.chamfer_mm,
        "time_step_s": config.station.time_step,
        "force_limit_N": config.alignment.force_limit,
        "max_filtered_force_after_press_N": max(t["peak_force_after_press_N"] for t in trials),
        "max_penetration_mm": penetration,
        "mean_abs_tilt_error_true_mu_deg": compare["planar_true_mu"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_rim3d_deg": compare["rim3d_calibrated"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_calibrated_az0_deg": compare["planar_calibrated_az0"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_end_face_deg": compare["end_face_calibrated"]["mean_abs_tilt_error_deg"],
        "mean_abs_position_error_end_face_mm": compare["end_face_calibrated"]["mean_abs_position_error_mm"],
        "end_face_coeffs": compare["end_face_calibrated"]["end_face_coeffs"],
        "median_end_face_ratio_near_arm_plane": _nanmedian(kappa[near_plane]),
        "median_end_face_ratio_off_arm_plane": _nanmedian(kappa[~near_plane]),
        "failures": {f: int(sum(t["failure"] == f for t in trials)) for f in FAILURES if f != "none"},
        "mean_trial_sim_time_s": float(np.mean([t["sim_time_s"] for t in trials])),
    }
    _plot_tilt(trials, g, ctx)
    _plot_position(trials, lat_err, pos_err, g, ctx)
    _plot_estimators(trials, compare, kappa, az_latched, mu_true, ctx)
    from leafsystems.contact_model import plot_closed_form_error

    save_figure(plot_closed_form_error(g, [0.0, mu_fit, mu_true, 0.3]), ctx, "closed_form_error.png")
    return {"summary": summary, "calibration": {"trials": cal, "wrenches": W_cal.tolist(),
                                                "alphas_deg": np.degrees(a_cal).tolist()},
            "estimators": compare, "end_face_ratio": kappa.tolist(), "trials": trials}


def _comparison(mu, tilt_err, pos_err) -> dict:
    return {"mu": mu, "valid": int(np.isfinite(tilt_err).sum()), "mean_abs_tilt_error_deg": _nanmean(np.abs(tilt_err)),
            "mean_tilt_error_deg": _nanmean(tilt_err), "mean_abs_position_error_mm": _nanmean(pos_err),
            "tilt_error_deg": tilt_err.tolist()}


def _nanmedian(x) -> float:
    x = np.asarray(x, float)
    return float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan")


def _nanmean(x) -> float:
    x = np.asarray(x, float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")


def _plot_tilt(trials, g: PegHole, ctx) -> None:
    """Fig. 2.8: estimated vs actual tilt with the ±acos(r/R) band."""
    import matplotlib.pyplot as plt

    a = np.array([t["alpha_true_deg"] for t in trials])
    ah = np.array([t["alpha_hat_deg"] for t in trials])
    ok = np.array([t["success"] for t in trials])
    band = np.degrees(g.alpha_min)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    lim = np.array([0.0, 35.0])
    ax.fill_between(lim, lim - band, lim + band, color="0.9", label=f"±acos(r/R) = ±{band:.2f}° (Eq. 2.5)")
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.plot(a[ok], ah[ok], "o", label="inserted")
    ax.plot(a[~ok], ah[~ok], "rx", label="failed")
    ax.set_xlabel("actual tilt α (deg)")
    ax.set_ylabel("estimated tilt α̂ (deg)")
    ax.set_title(f"Tilt estimates over {len(trials)} trials (planar model, calibrated μ)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, ctx, "tilt.png")


def _plot_position(trials, lat_err, pos_err, g: PegHole, ctx) -> None:
    """Fig. 2.9: position error of O_H per trial with the ±w band (Eq. 2.4)."""
    import matplotlib.pyplot as plt

    k = np.arange(1, len(trials) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    w = 1e3 * g.chamfer
    ax.axhspan(0, w, color="0.92", label=f"w = {w:g} mm (Eq. 2.4)")
    ax.plot(k, lat_err, "o", label="across the hole axis (L_PH)")
    ax.plot(k, pos_err, "s", mfc="none", label="3-D |O_H error|")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("position error (mm)")
    ax.set_title("Hole-centre estimate error per trial")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, ctx, "position.png")


def _plot_estimators(trials, compare, kappa, az_kappa, mu, ctx) -> None:
    """Tilt error of each estimator on the same trials' recorded wrenches, over the tilt and the hole azimuth; and
    the end-face force ratio κ (``contact_model.end_face_force_ratio``) over the azimuth."""
    import matplotlib.pyplot as plt

    a = np.array([t["alpha_true_deg"] for t in trials])
    az = np.array([t["azimuth_deg"] for t in trials])
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.4))
    axes[2].plot(az_kappa, kappa, "ko", mfc="none")
    axes[2].axhline(mu, color="C0", label=f"planar model: κ = μ = {mu:g}")
    axes[2].set_ylim(0.0, 1.0)
    axes[2].set_xlabel("hole azimuth (deg, world)")
    axes[2].set_ylabel("end-face lateral/axial force ratio κ at the true tilt")
    axes[2].legend(fontsize=7)
    axes[2].grid(alpha=0.3)
    axes = axes[:2]
    for name, marker in (("planar_true_mu", "o"), ("planar_calibrated", "s"), ("planar_calibrated_az0", "D"),
                         ("rim3d_true_mu", "^"), ("rim3d_calibrated", "v"), ("end_face_calibrated", "*")):
        c = compare[name]
        label = f"{name} (μ = {c['mu']:.3f}): mean |err| {c['mean_abs_tilt_error_deg']:.2f}°"
        for ax, x in zip(axes, (a, az)):
            ax.plot(x, c["tilt_error_deg"], marker, mfc="none", label=label)
    for ax, xlabel in zip(axes, ("actual tilt α (deg)", "hole azimuth (deg, world)")):
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("α̂ − α (deg)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Estimators on the same trials' recorded wrenches (calibrated: 4 azimuths; _az0: all at 0°)")
    save_figure(fig, ctx, "estimators.png")


def main(argv=None):
    return scenario_main("peg_alignment", PegAlignmentConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
