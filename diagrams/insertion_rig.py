"""The insertion rig (Ch. 3): the station with one policy on ``fanuc.twist_command`` — the scripted demonstrator with
motion capture, or a (learned or constant) admittance controller — and the recorders of a trial; the demonstration
cache and the learning pipeline of the learned insertion.

Starts (:class:`Start`): the lowest point of the peg's end face ``gap_mm`` above the top face; the TCP offset
laterally (a vector in the hole frame) and tilted about x_H and y_H through the TCP.  Success: the TCP ``depth_mm``
below the top face within ``timeout_s``.  Forces and torques of a trial: the station's filtered F/T reading
(``ft.wrench_tcp``, at the TCP), mean of ‖f‖ and ‖τ‖ from first contact (‖f‖ > 0.2 N) to the end of the trial.
"""

import dataclasses
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from diagrams.station import PegConfig, StationConfig, make_station, place_arm, pose_from
from leafsystems.admittance.controller import GmrAdmittanceController
from leafsystems.admittance.depth import InsertionDepth
from leafsystems.admittance.demonstration import (Demonstration, load_demonstration_csv, process,
                                                  save_demonstration_csv, training_data)
from leafsystems.admittance.demonstrator import MotionCapture, ScriptedDemonstrator
from leafsystems.admittance.expert import OperatorStyle, sample_operator
from leafsystems.admittance.gmr import FeedRule, GmrModel
from leafsystems.admittance.stable_fit import fit_stable_gmr
from leafsystems.common.io import atomic_write_json, read_json
from leafsystems.common.kinematics import solve_tcp_ik
from leafsystems.sensing.ft_sensor import FtSensorConfig, mini45

#: The ATI Mini45's rated range (SI-290-10 calibration): |F_x|, |F_y| (here the lateral norm), |F_z|, |T_i|.
MINI45_RANGE = {"lateral_N": 290.0, "axial_N": 580.0, "torque_Nm": 10.0}

__all__ = ["MINI45_RANGE", "InsertionConfig", "Start", "sample_start", "InsertionRig", "insertion_station", "make_controller",
           "demonstration_trial", "evaluation_trial", "stored_demonstrations", "demonstrations",
           "fit_learned_admittance", "contact_samples", "heldout_errors", "learn"]


def _station_default() -> StationConfig:
    # The Mini45 (resolution noise, a bias, the tare before contact) and Ch. 3's peg: a 1 mm × 45° tip chamfer (the
    # dissertation's "peg and hole ... with 1.0 mm chamfers"), its edges rounded by 0.3 mm (docs/derivations/peg_edge.md)
    return StationConfig(ft=mini45(), peg=PegConfig(edge_radius_mm=0.3, tip_chamfer_mm=1.0))



@dataclass
class InsertionConfig:
    station: StationConfig = field(default_factory=_station_default)
    demonstrations: int = 50
    demo_offset_mm: list[float] = field(default_factory=lambda: [0.0, 2.0])  # radial offset range of the demos
    demo_tilt_deg: float = 3.0  # per-axis tilt range of the demos
    operator: OperatorStyle = field(default_factory=OperatorStyle)
    operator_spread: float = 0.3  # log-uniform spread of the operator's speed and gains
    mocap_noise: list[float] = field(default_factory=lambda: [2e-3, 2e-5])  # rad/s, m/s (white, 960 Hz)
    heldout: int = 10  # demonstrations left out of the fit
    smoothing_window_s: float = 0.01  # moving average of Sec. 3.2
    n_components: int = 15
    # Free-space samples (wrench = sensor noise + the tool's inertia) carry no admittance but give the gates of tiny
    # wrench variance and spuriously large A^i there; the fit uses the samples with ‖f‖ above this (N).
    min_training_force: float = 0.5
    reg_covar: float = 0.1  # covariance floor and ridge of the fit, relative to unit-variance wrench channels
    ridge: float = 0.1
    # Wrench channels no learned admittance may react to (fit_stable_gmr's zero_inputs): [] or e.g. [tau_z].
    zero_inputs: list[str] = field(default_factory=list)
    # Abstract gains of Theorem 1 (diagonal, twist order [ω; v]) the certificate is for, and the servo stiffness of
    # the sampled-data check (N·m/rad, N/m): an estimate, not a measurement — the arm's Cartesian servo (≈ 8e5 N/m)
    # in series with the 1e7 N/m point contact; in rotation the end face on the rim, k r²/2 ≈ 800 N·m/rad.
    K_P: list[float] = field(default_factory=lambda: [1.0] * 6)
    K_I: list[float] = field(default_factory=lambda: [1.0] * 6)
    K_d: list[float] = field(default_factory=lambda: [1.0] * 6)
    servo_stiffness: list[float] = field(default_factory=lambda: [8e2, 8e2, 8e2, 7e5, 7e5, 7e5])
    baseline_compliance: list[float] = field(default_factory=lambda: [0.15, 0.15, 0.0, 4e-4, 4e-4, 0.0])
    # The baseline is the best constant (diagonal) admittance of a grid search on starts the evaluation does not use:
    # every (lateral m/s/N, rotational rad/s/N·m) pair that the sampled loop certifies, scored by success, then force.
    baseline_grid_lateral: list[float] = field(default_factory=lambda: [2e-4, 4e-4, 5.5e-4])
    baseline_grid_rotational: list[float] = field(default_factory=lambda: [0.1, 0.3, 0.5])
    baseline_tuning_starts: int = 2  # per group
    imitability: bool = True  # report the demonstrations' grouped cross-validated R² (admittance/imitability.py)
    # The GMR's gates see the TCP's depth below the top face too (each component stays linear in the wrench:
    # docs/derivations/gating.md); the demonstrations must have recorded it.
    gate_on_depth: bool = False
    # The F/T low-pass (s) of the station during the insertions (learned and baseline) and in the loop they are
    # certified for; the demonstrations keep station.ft.filter_time_constant.  The certified small-gain ball of the
    # sampled loop grows as it shrinks: a·K_s·T ∈ [0.080, 0.294] at 5 ms, [0.048, 0.394] at 1 ms (sampled_gain_disc).
    insertion_ft_filter_s: float = 0.001
    gap_mm: float = 0.3
    depth_mm: float = 20.0
    timeout_s: float = 4.0  # evaluation trials
    demo_timeout_s: float = 4.0  # demonstrations
    demo_depth_mm: float = 5.0  # a demonstration is recorded until the peg is this deep
    # The blocks evaluated on the same starts: "learned" (the certified GMR, always run: the summary's groups),
    # "baseline" (the constant admittance), "unverified" (fit_gmr without the certificate, allow_unverified: what
    # the certified fit costs), "demonstrator" (the nominal scripted expert on the demonstrations' station, 5 ms
    # F/T low-pass: the upper bound of imitation).
    policies: list[str] = field(default_factory=lambda: ["learned", "baseline"])



@dataclass
class Start:
    """A trial's initial misalignment: TCP offset (m, in H) and tilt (rad, about x_H and y_H through the TCP)."""

    offset: np.ndarray
    tilt: np.ndarray



def sample_start(rng: np.random.Generator, offset_mm, tilt_deg: float) -> Start:
    """Radial offset: uniform direction, magnitude uniform in ``offset_mm`` (lo, hi); tilt per axis in ±tilt_deg."""
    phi = rng.uniform(0, 2 * np.pi)
    r = rng.uniform(*offset_mm) * 1e-3
    return Start(np.array([r * np.cos(phi), r * np.sin(phi)]), np.radians(rng.uniform(-tilt_deg, tilt_deg, 2)))



class InsertionRig:
    """The station with one policy on ``fanuc.twist_command`` and the recorders of a trial.

    ``policy`` is ``("demonstrator", OperatorStyle, seed)``, ``("gmr", GmrAdmittanceController)``.  With ``meshcat``
    every :meth:`run` is recorded into it (a replay).  With ``log_health`` the trial also logs the commanded joint
    positions (``position_commanded``) and the health flags of the sensor, the arm's controller and (if it has one)
    the policy (``ft_healthy``, ``arm_healthy``, ``policy_healthy``), every period: for the F/T fault tests.
    """

    def __init__(self, station_cfg: StationConfig, policy, mocap_noise=(0.0, 0.0), seed: int = 0, meshcat=None,
                 log_health: bool = False):
        self.cfg = station_cfg
        builder = DiagramBuilder()
        station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
        plant = station.GetSubsystemByName("plant")
        self.plant, self.station = plant, station
        self.arm = plant.GetModelInstanceByName("fanuc")
        self.tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
        self._plant_ctx = plant.CreateDefaultContext()
        self.q_home = plant.GetPositions(self._plant_ctx, self.arm)
        self.R_WT_up = self.tcp.CalcPoseInWorld(self._plant_ctx).rotation()
        h = station_cfg.hole
        self.X_WH = pose_from(h.xyz, h.rpy_deg) @ RigidTransform([0, 0, h.base_height])
        peg = station_cfg.peg.spec()
        self.peg_radius, self.tip_chamfer = peg.diameter / 2, peg.tip_chamfer
        self.chamfer = h.chamfer_mm * 1e-3
        self.bore_radius = self.peg_radius + h.clearance_mm * 1e-3 / 2
        period = station_cfg.controller_period
        if policy[0] == "demonstrator":
            ctrl = builder.AddNamedSystem("policy", ScriptedDemonstrator(
                policy[1], self.X_WH, self.R_WT_up, peg_radius=self.peg_radius, bore_radius=self.bore_radius,
                chamfer=self.chamfer, tip_chamfer=self.tip_chamfer, period=period, seed=policy[2]))
            builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), ctrl.GetInputPort("X_WTcp"))
        elif policy[0] == "gmr":
            ctrl = builder.AddNamedSystem("policy", policy[1])
            if ctrl.HasInputPort("features"):  # a depth-gated model: its gates see the TCP's depth
                depth = builder.AddNamedSystem("depth", InsertionDepth(self.X_WH, period))
                builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), depth.GetInputPort("X_WTcp"))
                builder.Connect(depth.GetOutputPort("depth"), ctrl.GetInputPort("features"))
        else:
            raise ValueError(f"policy must be ('demonstrator', style, seed) or ('gmr', controller), got {policy!r}")
        builder.Connect(station.GetOutputPort("ft.wrench_tcp"), ctrl.GetInputPort("wrench_tcp"))
        builder.Connect(ctrl.GetOutputPort("twist_command"), station.GetInputPort("fanuc.twist_command"))
        mocap = builder.AddNamedSystem("mocap", MotionCapture(plant, self.tcp, self.X_WH, self.R_WT_up,
                                                              noise_std=tuple(mocap_noise), seed=seed))
        builder.Connect(station.GetOutputPort("plant.state"), mocap.GetInputPort("state"))
        self._logs = {
            "wrench_tcp": LogVectorOutput(station.GetOutputPort("ft.wrench_tcp"), builder, period),
            "wrench_sensor": LogVectorOutput(station.GetOutputPort("ft.wrench_sensor"), builder, period),
            "wrench_true": LogVectorOutput(station.GetOutputPort("ft.wrench_measured"), builder, period),
            "twist": LogVectorOutput(mocap.GetOutputPort("twist"), builder, 1.0 / 960.0),
            "pose": LogVectorOutput(mocap.GetOutputPort("pose"), builder, 1.0 / 960.0),
        }
        if log_health:
            self._logs.update({
                "position_commanded": LogVectorOutput(station.GetOutputPort("fanuc.position_commanded"), builder,
                                                      period),
                "ft_healthy": LogVectorOutput(station.GetOutputPort("ft.healthy"), builder, period),
                "arm_healthy": LogVectorOutput(station.GetOutputPort("fanuc.healthy"), builder, period)})
            if ctrl.HasOutputPort("healthy"):
                self._logs["policy_healthy"] = LogVectorOutput(ctrl.GetOutputPort("healthy"), builder, period)
        self.X_MTcp = station.GetSubsystemByName("ft").X_MTcp
        self.diagram = builder.Build()

    def start_pose(self, start: Start, gap: float) -> RigidTransform:
        """X_WTcp of a start: the lowest point of the end face's rim (radius r − tip chamfer) ``gap`` above the top
        face."""
        tilt = np.r_[start.tilt, 0.0]
        R_HT = RollPitchYaw(tilt).ToRotationMatrix() @ (self.X_WH.rotation().inverse() @ self.R_WT_up)
        z = gap + (self.peg_radius - self.tip_chamfer) * np.sin(np.linalg.norm(start.tilt))
        return self.X_WH @ RigidTransform(R_HT, np.r_[start.offset, z])

    def run(self, start: Start, gap: float, depth: float, timeout: float) -> dict:
        """One trial from ``start``; stops at ``depth`` (m) or ``timeout`` (s).  Returns the logs (numpy arrays)."""
        q0 = solve_tcp_ik(self.plant, self._plant_ctx, self.arm, self.tcp, self.start_pose(start, gap), self.q_home)
        simulator = Simulator(self.diagram)
        root = simulator.get_mutable_context()
        place_arm(self.station, root, q0)
        visualizer = self.station.GetSubsystemByName("meshcat_visualizer") if self.station.HasSubsystemNamed(
            "meshcat_visualizer") else None
        if visualizer is not None:
            visualizer.StartRecording()
        simulator.Initialize()
        mocap = self.diagram.GetSubsystemByName("mocap")
        mocap_ctx = mocap.GetMyContextFromRoot(root)
        t, success = 0.0, False
        while t < timeout - 1e-9:
            t = min(t + 0.05, timeout)
            simulator.AdvanceTo(t)
            if -mocap.GetOutputPort("pose").Eval(mocap_ctx)[2] >= depth:
                success = True
                break
        if visualizer is not None:
            visualizer.StopRecording()
            visualizer.PublishRecording()
        out = {"success": success, "t_end": float(root.get_time())}
        for k, logger in self._logs.items():
            log = logger.FindLog(root)
            out[f"t_{k}"], out[k] = log.sample_times().copy(), log.data().T.copy()
        reached = np.flatnonzero(-out["pose"][:, 2] >= depth)
        out["cycle_time"] = (float(out["t_pose"][reached[0]]) if reached.size else out["t_end"]) if success \
            else float("nan")
        return out



def insertion_station(config: InsertionConfig) -> StationConfig:
    """The station of the insertions: ``config.station`` with the F/T low-pass ``insertion_ft_filter_s``."""
    return replace(config.station, ft=replace(config.station.ft, filter_time_constant=config.insertion_ft_filter_s))



def make_controller(config: InsertionConfig, model: GmrModel, allow_unverified: bool = False
                ) -> GmrAdmittanceController:
    """The learned (or constant) admittance behind the station's filtered ``ft.wrench_tcp`` (d = 2, τ_s of
    :func:`insertion_station`)."""
    return GmrAdmittanceController(
        model, np.array(config.K_P), np.array(config.K_I), np.array(config.K_d),
        period=config.station.controller_period, filter_time_constant=0.0, feed=FeedRule(),
        servo_stiffness=np.array(config.servo_stiffness), delay_steps=2,
        sensor_filter_time_constant=config.insertion_ft_filter_s, allow_unverified=allow_unverified)



def demonstration_trial(item) -> Demonstration:
    """One demonstration: ``item = (config, k, start, style)``; recorded until ``demo_depth_mm`` deep."""
    config, k, start, style = item
    rig = InsertionRig(config.station, ("demonstrator", style, 1000 + k), config.mocap_noise, seed=2000 + k)
    r = rig.run(start, config.gap_mm * 1e-3, config.demo_depth_mm * 1e-3, config.demo_timeout_s)
    meta = {"index": k, "offset_m": start.offset.tolist(), "tilt_rad": start.tilt.tolist(), "success": r["success"],
            "final_depth_m": float(-r["pose"][-1, 2]),
            "speed": style.speed, "lateral_compliance": style.lateral_compliance,
            "rotational_compliance": style.rotational_compliance, "align_gain": style.align_gain}
    depth = -r["pose"][:, 2] if np.array_equal(r["t_pose"], r["t_twist"]) else None  # the mocap's depth in H
    t_w, W = _finite_rows(r["t_wrench_sensor"], r["wrench_sensor"])  # F/T dropouts: the lost samples left out
    return Demonstration(t_w, W, r["t_twist"], r["twist"], rig.X_MTcp, meta, depth)


def _finite_rows(t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, X) without the rows of X that are not finite (an F/T dropout's NaN samples); unchanged if there are none."""
    ok = np.all(np.isfinite(X), axis=1)
    return (t, X) if ok.all() else (t[ok], X[ok])



def evaluation_trial(item) -> dict:
    """One 20 mm insertion: ``item = (config, policy, model_path, start, k)``; returns the trial's figures and traces.

    ``policy`` is "learned", "baseline", "unverified" or "demonstrator"; "demonstrator" runs the nominal expert (seed
    5000 + k, no model) on the demonstrations' station, the others the model at ``model_path`` behind
    :func:`insertion_station`.  Each trial builds its own rig with F/T noise seed 3000 + k (k: the trial's index over
    all groups), so a trial's outcome does not depend on which trials a worker ran before it (``--jobs``), and every
    policy meets the same noise.
    """
    config, policy, model_path, start, k = item
    if policy == "demonstrator":
        station = replace(config.station, ft=replace(config.station.ft, seed=3000 + k))
        rig = InsertionRig(station, ("demonstrator", config.operator, 5000 + k))
    else:
        station = insertion_station(config)
        station = replace(station, ft=replace(station.ft, seed=3000 + k))
        rig = InsertionRig(station, ("gmr", make_controller(config, GmrModel.load(model_path),
                                                        allow_unverified=(policy == "unverified"))))
    r = rig.run(start, config.gap_mm * 1e-3, config.depth_mm * 1e-3, config.timeout_s)
    r["t_wrench_tcp"], r["wrench_tcp"] = _finite_rows(r["t_wrench_tcp"], r["wrench_tcp"])  # without lost samples
    w = r["wrench_tcp"]
    f, tau = np.linalg.norm(w[:, 3:], axis=1), np.linalg.norm(w[:, :3], axis=1)
    touch = np.flatnonzero(f > 0.2)
    window = slice(touch[0], None) if touch.size else slice(0, 0)
    # The stall: samples above half the feed's stop force (the feed has all but stopped: the peg is held up, in the
    # data at the chamfer–bore junction while it straightens), and its share of ∫‖f‖dt from first contact.
    f_in = f[window]
    stall = f_in > 0.5 * FeedRule().stop_force
    # The Mini45's rated range (SI-290-10): a trial whose true wrench at the sensor leaves it is a failure (the real
    # sensor would saturate, the real parts would gall).
    true = r["wrench_true"]
    peak_lateral = float(np.linalg.norm(true[:, 3:5], axis=1).max()) if len(true) else 0.0
    peak_axial = float(np.abs(true[:, 5]).max()) if len(true) else 0.0
    peak_torque = float(np.abs(true[:, :3]).max()) if len(true) else 0.0
    in_range = (peak_lateral <= MINI45_RANGE["lateral_N"] and peak_axial <= MINI45_RANGE["axial_N"]
                and peak_torque <= MINI45_RANGE["torque_Nm"])
    return {"success": bool(r["success"] and in_range), "inserted": r["success"], "within_sensor_range": in_range,
            "peak_true_lateral_force_N": peak_lateral, "peak_true_axial_force_N": peak_axial,
            "peak_true_torque_Nm": peak_torque, "cycle_time_s": r["cycle_time"] if in_range else float("nan"),
            "stall_time_s": float(stall.sum() * np.median(np.diff(r["t_wrench_tcp"]))),
            "stall_force_share": float(f_in[stall].sum() / f_in.sum()) if f_in.sum() > 0 else 0.0,
            "mean_contact_force_N": float(f_in.mean()) if touch.size else 0.0,
            "mean_contact_torque_Nm": float(tau[window].mean()) if touch.size else 0.0,
            "peak_contact_force_N": float(f.max()), "peak_contact_torque_Nm": float(tau.max()),
            "final_depth_mm": float(-r["pose"][-1, 2] * 1e3),
            "t": r["t_wrench_tcp"], "wrench": w, "t_pose": r["t_pose"], "pose": r["pose"]}



def _station_key(station: StationConfig) -> dict:
    """``station`` as a dict, without the F/T fault options and the controller's wrench hold at their off values (the
    key of the demonstrations cached before the options existed)."""
    d = dataclasses.asdict(station)
    for name, off in FtSensorConfig.FAULTS_OFF.items():
        if d["ft"][name] == off:
            del d["ft"][name]
    if d["cartesian"]["wrench_hold_time"] == 0.0:
        del d["cartesian"]["wrench_hold_time"]
    return d


def _demo_key(config: InsertionConfig, seed: int) -> dict:
    return {"seed": seed, "station": _station_key(config.station),
            "operator": dataclasses.asdict(config.operator), "spread": config.operator_spread,
            "offset_mm": list(config.demo_offset_mm), "tilt_deg": config.demo_tilt_deg,
            "mocap_noise": list(config.mocap_noise), "gap_mm": config.gap_mm, "timeout_s": config.demo_timeout_s,
            # absent at the default 5 mm: the key of the demonstrations cached before the option existed
            **({"depth_mm": config.demo_depth_mm} if config.demo_depth_mm != 5.0 else {})}



def stored_demonstrations(config: InsertionConfig, seed: int, folder) -> int:
    """How many demonstrations ``folder`` holds that were recorded with these settings and seed (0: none)."""
    folder = Path(folder)
    try:
        stored = read_json(folder / "key.json")
        n = int(stored.pop("n"))
    except (OSError, ValueError, KeyError):
        return 0
    return n if stored == _demo_key(config, seed) and all((folder / f"demo_{k:02d}.csv").exists()
                                                           for k in range(n)) else 0



def demonstrations(config: InsertionConfig, seed: int, n: int, folder, map_fn=map) -> list[Demonstration]:
    """The ``n`` demonstrations (Fig. 3.10), from ``folder`` if at least ``n`` were recorded there with the same
    settings and seed (demonstration k does not depend on n: the starts are drawn in order); else recorded with
    ``map_fn(demonstration_trial, items)`` (e.g. a process pool) and cached there as CSV with a ``key.json``."""
    folder = Path(folder)
    paths = [folder / f"demo_{k:02d}.csv" for k in range(n)]
    if stored_demonstrations(config, seed, folder) >= n:
        return [load_demonstration_csv(p) for p in paths]
    rng = np.random.default_rng([seed, 1])
    items = [(config, k, sample_start(rng, config.demo_offset_mm, config.demo_tilt_deg),
              sample_operator(rng, config.operator, config.operator_spread)) for k in range(n)]
    demos = list(map_fn(demonstration_trial, items))
    folder.mkdir(parents=True, exist_ok=True)
    for p, d in zip(paths, demos):
        save_demonstration_csv(p, d)
    atomic_write_json(folder / "key.json", {"n": n, **_demo_key(config, seed)})
    return demos



def fit_learned_admittance(W, V, config: InsertionConfig, seed: int = 0) -> GmrModel:
    """:func:`leafsystems.admittance.stable_fit.fit_stable_gmr`: condition "dissipation", standardised least squares,
    and the sampled-data small-gain ball of the station's loop (the loop :func:`make_controller` checks: T, d = 2, the
    F/T low-pass ``insertion_ft_filter_s``, no controller filter), so the model is certified by construction.
    """
    return fit_stable_gmr(W, V, np.array(config.K_P), np.array(config.K_d), condition="dissipation",
                          n_components=config.n_components, random_state=seed, reg_covar=config.reg_covar,
                          ridge=config.ridge, standardize=True, servo_stiffness=np.array(config.servo_stiffness),
                          period=config.station.controller_period, filter_time_constant=0.0, delay_steps=2,
                          sensor_filter_time_constant=config.insertion_ft_filter_s,
                          zero_inputs=tuple(config.zero_inputs),
                          feature_names=("depth",) if config.gate_on_depth else ())



def learn(config: InsertionConfig, seed: int, n_demos: int, n_held: int, demos_dir, map_fn=map):
    """Demonstrations → Sec. 3.2 processing → contact samples → the certified fit (:func:`fit_learned_admittance`).

    Returns (model, demonstrations, the last ``n_held`` processed demonstrations, held out of the fit, the training
    samples ``(W, V)`` it was fitted to).
    """
    demos = demonstrations(config, seed, n_demos, demos_dir, map_fn)
    synced = [process(d, window_s=config.smoothing_window_s) for d in demos]
    train, held = synced[:n_demos - n_held], synced[n_demos - n_held:]
    samples = contact_samples(config, train)
    return fit_learned_admittance(*samples, config, seed), demos, held, samples



def heldout_errors(model: GmrModel, synced, config: InsertionConfig) -> dict:
    """Held-out prediction error on the contact samples (:func:`contact_samples`) of the demonstrations ``synced``,
    beside a zero-velocity predictor's: mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖ (mm/s) and ‖(ω̂_x, ω̂_y) − (ω_x, ω_y)‖
    (deg/s)."""
    W, V = contact_samples(config, synced)
    out = {"contact_samples": len(W)}
    for name, E in (("model", model.predict(W) - V), ("zero", -V)):
        out[f"{name}_mm_s"] = float(np.linalg.norm(E[:, :2], axis=1).mean() * 1e3)
        out[f"{name}_deg_s"] = float(np.degrees(np.linalg.norm(E[:, 2:], axis=1).mean()))
    return out


def _inputs(config: InsertionConfig, synced) -> tuple[np.ndarray, np.ndarray]:
    """The model inputs U (n, 6) wrenches, or (n, 7) with the depth when ``gate_on_depth``, and V (n, 4)."""
    W, V = training_data(synced)
    if not config.gate_on_depth:
        return W, V
    if any(d.depth is None for d in synced):
        raise ValueError("gate_on_depth needs demonstrations that recorded the depth (re-record them)")
    return np.column_stack([W, np.concatenate([d.depth for d in synced])]), V


def contact_samples(config: InsertionConfig, synced) -> tuple[np.ndarray, np.ndarray]:
    """U (n, 6 or 7: the wrench, then the depth with ``gate_on_depth``), V (n, 4) of the processed demonstrations
    ``synced`` with ‖f‖ > ``min_training_force`` (see config)."""
    U, V = _inputs(config, synced)
    touch = np.linalg.norm(U[:, 3:6], axis=1) > config.min_training_force
    return U[touch], V[touch]
