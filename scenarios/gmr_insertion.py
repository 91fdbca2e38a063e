"""Learned compliant insertion (dissertation Sec. 3.4, Table 3.1, Figs. 3.10, 3.11, 3.13, 3.14) on the station.

1. Demonstrations: the scripted, phase-aware expert of :mod:`leafsystems.demonstrator` inserts the peg from random
   misalignments on the station arm (the demonstration device); each recording is the F/T sensor's wrench (1 kHz, at
   the sensor) and motion-capture twist (960 Hz).  Cached in ``OUT/demos/demo_XX.csv`` (re-used when present).
2. Learning: Sec. 3.2 processing (:func:`leafsystems.demonstration.process`: Eq. 3.1, synchronisation onto the
   960 Hz clock by linear interpolation, 10 ms moving average; no DTW — the demonstrations start from different
   misalignments, so they do not share one contact sequence to warp onto), the samples in contact (‖f‖ > 0.5 N), a
   stable-by-construction GMR (:func:`fit_learned_admittance`: :func:`leafsystems.gmr.fit_stable_gmr`, condition
   "dissipation" and the sampled-data small-gain ball, standardised least squares), checked by
   :func:`leafsystems.gmr.lyapunov_check` including the sampled-data loop (``certified_stable``; the controller
   refuses an uncertified model); held-out prediction error on the last ``heldout`` demonstrations, which
   the fit never sees: mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖ in mm/s over all their samples (ω in deg/s beside it).
   Gains of Theorem 1 (abstract, diagonal, twist order): K_P = K_I = K_d = I; servo stiffness of the sampled-data
   check K_s = diag(800 N·m/rad ×3, 7e5 N/m ×3) (an estimate, see the config).
3. Evaluation: four groups of starts, 20 mm insertion with :class:`leafsystems.gmr_controller.GmrAdmittanceController`
   (GMR laterally and in tilt, the feed rule v_z = max{0, 0.01(1 − F_z/20)} axially, ω_z = 0), and on the same
   starts a hand-tuned constant (diagonal) admittance with the same feed; optionally (``policies``) the uncertified
   GMR and the demonstrator itself.

Measured, ``python -m scenarios.gmr_insertion --no-replay --jobs 2`` (the default 25 trials per group, 35 min; seed
0, timeout 3.2 s; success a/b/c/d; cycle, force, torque over the successes; target 100/100/96/96 %,
≤ 2.2/2.3/2.8/2.8 s, ≤ 2.2 N, ≤ 0.032 N·m):

- learned (certified, ρ = 0.944, held-out 0.259 mm/s): 88/48/48/28 %, 2.45/2.53/2.78/2.804 s, 4.5/5.7/11.7/8.7 N,
  0.033/0.045/0.123/0.064 N·m;
- baseline: 32/24/0/4 % (the learned beats it in (c), (d));
- demonstrator: 100/100/100/76 %, 2.49/2.63/2.78/2.93 s, 2.0/3.1/4.0/5.1 N, 0.016/0.028/0.025/0.038 N·m.

The expert itself meets the force target in (a) only (2.0 N; 3.1–5.1 N in b–d), and the stall is why: with the feed
of Sec. 3.4 a tilted peg is held at the chamfer–bore junction at the feed's stop force (20 N) until it has
straightened, and the straightening rate is bounded by the rotational gain the sampled loop tolerates
(a·K_s·T ≲ 0.4, ``drake_notes``).  Per trial ``stall_time_s`` (‖f‖ above 10 N) and ``stall_force_share`` (its
share of ∫‖f‖dt): the demonstrator stalls 0.20/0.42/0.46/0.69 s, which carries 73/91/78/95 % of its mean force; the
learned 0.30/0.42/0.67/0.59 s (59–79 %).
Of the 47 learned failures in that run 15 stopped at the junction (0.9–1.0 mm deep), 8 on the chamfer above it, and
24 crawled, still tilted, deeper into the bore until the timeout.

Where the learned insertion loses (measured, 5 trials per group, seed 0, timeout 3.2 s, ``--jobs 1``, config
``policies: [learned, unverified, demonstrator]``; success a/b/c/d, mean force of the successes):

- the demonstrator (nominal style, 5 ms station): 100/100/100/60 %, cycle 2.53/2.68/2.71/2.88 s, 2.3/3.5/3.9/4.5 N —
  the upper bound of imitation misses the force target itself: it waits 0.3–0.5 s at the chamfer–bore junction at
  the feed's stall force (≈ 20–30 N) while it straightens;
- the certified GMR: 80/60/60/20 %, 5.3–7.2 N (80/60/60/40 % with ``policies: [learned]`` and the present code);
  the unverified GMR (fit_gmr, same gates; sampled loop ρ = 1.13): 40/40/0/40 % with 60–310 N mean forces over all
  trials — the certificate costs nothing, it is what keeps the learned loop from chattering; the loss is the
  imitation (the GMR recovers only ≈ 65 % of the demonstrated ω_xy, regression slope on the training data, because
  the demonstrator's bore-phase pivot is not a function of the wrench alone).
- Tried: copies of the training pairs rotated about the peg axis (4 copies: ω slope 0.36, worse; dropped);
  45 components (fit only: ω slope 0.75, held-out 0.265 mm/s); demonstrations recorded to 20 mm (``demo_depth_mm: 20``,
  held-out 0.162 mm/s but 40/20/40/40 %, jams at the chamfer with > 100 N: the deep free-sliding samples take over
  gates).  With ``policies: [learned]`` and one change each (the default model on the same starts, re-measured with
  this code: 80/60/60/40 % at 5 per group, 90/70/40/30 % at 10): ``n_components: 30`` 60/40/40/20 %;
  ``insertion_ft_filter_s: 0.005`` 60/40/40/20 %; ``zero_inputs: [tau_z]`` 80/40/40/20 % (5 per group);
  ``min_training_force: 2.0`` 80/60/40/30 %, ``reg_covar: 0.03`` 70/80/20/20 % (10 per group); demonstrations by
  a stiffer-turning expert (``operator: {rotational_compliance: 0.45}``, ``policies: [learned, demonstrator]``):
  the GMR of them 80/0/40/60 % (60/0/60/60 % in the run that recorded them; this is the re-run on the cached
  demonstrations) — the expert itself reaches 100/100/100/100 % at 1.7/2.8/2.9/4.5 N on those starts (5 per
  group).
- Tried and not kept (code reverted): a wrench-only pivot for the expert, the rim point towards the centre of
  pressure of the axial force (in the wedge it agrees with the pose-based high-rim pivot: cos 0.99 over 1,700
  samples of two demonstrations) — as its only bore-phase pivot 0/0/0/0 %, in the wedge only (TCP pivot deeper)
  80/60/20/0 %: it crawls in the bore; DAgger (2 rounds of 25 rollouts of the learner, labelled with the expert's
  commanded twist at the learner's states): 20/40/0/20 % — the expert's pivot, right on its own path, labels the
  learner's tilted states in the bore badly.
- Why imitation stops there (offline analyses): a 20-nearest-neighbour regressor on the standardised wrench,
  cross-validated by demonstration (5 folds), predicts ω_xy no better than the GMR (correlation 0.33–0.85 vs
  0.37–0.85), so the demonstrated tilt velocity is no more a function of the wrench than the GMR already captures;
  along the expert's own wedge states the GMR's ω agrees (cos 0.88–0.93, slope 0.86), but in closed loop its wedge
  response is dominated by the f_z column (the q × f term of the pivot, which in the expert cancels most of τ) whose
  sign flips as the gates switch, and the learner's F_z climbs to 35–45 N where the expert's stays at the feed's 20 N.

Starts: the lowest point of the peg's end face ``gap_mm`` above the top face; the TCP offset laterally by a radial
offset of uniformly random direction and magnitude uniform in the group's ``offset_mm`` range, all within the 1 mm
chamfer's capture range (1.015 mm; no search phase: a start outside it lands on the flat top face, where a wrench
carries no direction); tilt about the TCP, per axis uniform in ±``tilt_deg`` (x_H and y_H independently).
Success: the TCP 20 mm below the top face within ``timeout_s``.  Cycle time: from the start (peg in free space) to
20 mm.  Forces and torques: the station's filtered F/T reading (``ft.wrench_tcp``, at the TCP; the insertions run
behind a 1 ms low-pass, ``insertion_ft_filter_s``, the demonstrations behind the station's 5 ms), per trial the mean
of ‖f‖ and ‖τ‖ from first contact (‖f‖ > 0.2 N) to the end of the trial; raw point-contact peaks are 2–5× higher.  Group figures: cycle time, force and torque averaged over the successful trials (``*_all_*`` over all).
"""

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

import models
from diagrams.station import StationConfig, make_station, pose_from
from leafsystems.demonstration import (Demonstration, load_demonstration_csv, process, save_demonstration_csv,
                                       training_data)
from leafsystems.demonstrator import MotionCapture, OperatorStyle, ScriptedDemonstrator, sample_operator, solve_tcp_ik
from leafsystems.ft_sensor import FtSensorConfig
from leafsystems.gmr import FeedRule, GmrModel, fit_gmr, fit_stable_gmr
from leafsystems.gmr_controller import GmrAdmittanceController
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = ("Learned compliant insertion (Table 3.1): 50 scripted demonstrations, a certified GMR admittance, "
               "four misalignment groups vs a constant-admittance baseline (Figs. 3.11, 3.13, 3.14).")

GROUPS = {"a": ((0.0, 0.5), 1.0), "b": ((0.5, 1.0), 1.0), "c": ((0.0, 0.5), 3.0), "d": ((0.5, 1.0), 3.0)}
POLICIES = ("learned", "baseline", "unverified", "demonstrator")


def _station_default() -> StationConfig:
    # Mini45-like resolution noise on the reading (std ≈ 1/16 N, 1/752 N·m).
    return StationConfig(ft=FtSensorConfig(noise_force_std=0.0625, noise_torque_std=1.0 / 752.0))


@dataclass
class GmrInsertionConfig:
    station: StationConfig = field(default_factory=_station_default)
    demonstrations: int = 50
    demo_offset_mm: list[float] = field(default_factory=lambda: [0.0, 1.0])  # radial offset range of the demos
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


# ------------------------------------------------------------------------------------------------------------------
# The rig: station + a policy driving fanuc.twist_command, with loggers
# ------------------------------------------------------------------------------------------------------------------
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

    ``policy`` is ``("demonstrator", OperatorStyle, seed)``, ``("gmr", GmrAdmittanceController)``.
    """

    def __init__(self, station_cfg: StationConfig, policy, mocap_noise=(0.0, 0.0), seed: int = 0):
        self.cfg = station_cfg
        builder = DiagramBuilder()
        station = builder.AddNamedSystem("station", make_station(station_cfg))
        plant = station.GetSubsystemByName("plant")
        self.plant, self.station = plant, station
        self.arm = plant.GetModelInstanceByName("fanuc")
        self.tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
        self._plant_ctx = plant.CreateDefaultContext()
        self.q_home = plant.GetPositions(self._plant_ctx, self.arm)
        self.R_WT_up = self.tcp.CalcPoseInWorld(self._plant_ctx).rotation()
        h = station_cfg.hole
        self.X_WH = pose_from(h.xyz, h.rpy_deg) @ RigidTransform([0, 0, h.base_height])
        self.peg_radius = models.PegSpec().diameter / 2
        self.chamfer = h.chamfer_mm * 1e-3
        self.bore_radius = self.peg_radius + h.clearance_mm * 1e-3 / 2
        period = station_cfg.controller_period
        if policy[0] == "demonstrator":
            ctrl = builder.AddNamedSystem("policy", ScriptedDemonstrator(
                policy[1], self.X_WH, self.R_WT_up, peg_radius=self.peg_radius, bore_radius=self.bore_radius, chamfer=self.chamfer,
                period=period, seed=policy[2]))
            builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), ctrl.GetInputPort("X_WTcp"))
        elif policy[0] == "gmr":
            ctrl = builder.AddNamedSystem("policy", policy[1])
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
            "twist": LogVectorOutput(mocap.GetOutputPort("twist"), builder, 1.0 / 960.0),
            "pose": LogVectorOutput(mocap.GetOutputPort("pose"), builder, 1.0 / 960.0),
        }
        self.X_MTcp = station.GetSubsystemByName("ft").X_MTcp
        self.diagram = builder.Build()

    def start_pose(self, start: Start, gap: float) -> RigidTransform:
        """X_WTcp of a start: the lowest rim point ``gap`` above the top face."""
        tilt = np.r_[start.tilt, 0.0]
        R_HT = RollPitchYaw(tilt).ToRotationMatrix() @ (self.X_WH.rotation().inverse() @ self.R_WT_up)
        z = gap + self.peg_radius * np.sin(np.linalg.norm(start.tilt))
        return self.X_WH @ RigidTransform(R_HT, np.r_[start.offset, z])

    def run(self, start: Start, gap: float, depth: float, timeout: float) -> dict:
        """One trial from ``start``; stops at ``depth`` (m) or ``timeout`` (s).  Returns the logs (numpy arrays)."""
        q0 = solve_tcp_ik(self.plant, self._plant_ctx, self.arm, self.tcp, self.start_pose(start, gap), self.q_home)
        simulator = Simulator(self.diagram)
        root = simulator.get_mutable_context()
        self.plant.SetPositions(self.plant.GetMyMutableContextFromRoot(root), self.arm, q0)
        controller = self.station.GetSubsystemByName("fanuc.controller")
        controller.set_commanded_positions(controller.GetMyMutableContextFromRoot(root), q0)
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
        out = {"success": success, "t_end": float(root.get_time())}
        for k, logger in self._logs.items():
            log = logger.FindLog(root)
            out[f"t_{k}"], out[k] = log.sample_times().copy(), log.data().T.copy()
        reached = np.flatnonzero(-out["pose"][:, 2] >= depth)
        out["cycle_time"] = (float(out["t_pose"][reached[0]]) if reached.size else out["t_end"]) if success \
            else float("nan")
        return out


# ------------------------------------------------------------------------------------------------------------------
# Trials (module-level so that map_trials can send them to worker processes)
# ------------------------------------------------------------------------------------------------------------------
def insertion_station(config: GmrInsertionConfig) -> StationConfig:
    """The station of the insertions: ``config.station`` with the F/T low-pass ``insertion_ft_filter_s``."""
    return replace(config.station, ft=replace(config.station.ft, filter_time_constant=config.insertion_ft_filter_s))


def _controller(config: GmrInsertionConfig, model: GmrModel, allow_unverified: bool = False
                ) -> GmrAdmittanceController:
    """The learned (or constant) admittance behind the station's filtered ``ft.wrench_tcp`` (d = 2, τ_s of
    :func:`insertion_station`)."""
    return GmrAdmittanceController(
        model, np.array(config.K_P), np.array(config.K_I), np.array(config.K_d),
        period=config.station.controller_period, filter_time_constant=0.0, feed=FeedRule(),
        servo_stiffness=np.array(config.servo_stiffness), delay_steps=2,
        sensor_filter_time_constant=config.insertion_ft_filter_s, allow_unverified=allow_unverified)


def constant_admittance(compliance) -> GmrModel:
    """The baseline as a one-component GMR: ``[v_x, v_y, ω_x, ω_y] = diag(c_vx, c_vy, c_ωx, c_ωy) [f_x, f_y, τ_x, τ_y]``.

    ``compliance`` (6,) in twist order [ω; v] (rad/s per N·m, m/s per N); its ω_z and v_z entries are unused (ω_z = 0,
    v_z is the feed rule).
    """
    c = np.asarray(compliance, float)
    if c.shape != (6,) or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError(f"compliance must be 6 finite numbers ≥ 0, got {compliance}")
    A = np.zeros((1, 4, 6))
    A[0, 0, 3], A[0, 1, 4], A[0, 2, 0], A[0, 3, 1] = c[3], c[4], c[0], c[1]
    return GmrModel.from_dampers(np.ones(1), np.zeros((1, 6)), np.eye(6)[None], A)


def demonstration_trial(item) -> Demonstration:
    """One demonstration: ``item = (config, k, start, style)``; recorded until ``demo_depth_mm`` deep."""
    config, k, start, style = item
    rig = InsertionRig(config.station, ("demonstrator", style, 1000 + k), config.mocap_noise, seed=2000 + k)
    r = rig.run(start, config.gap_mm * 1e-3, config.demo_depth_mm * 1e-3, config.demo_timeout_s)
    meta = {"index": k, "offset_m": start.offset.tolist(), "tilt_rad": start.tilt.tolist(), "success": r["success"],
            "final_depth_m": float(-r["pose"][-1, 2]),
            "speed": style.speed, "lateral_compliance": style.lateral_compliance,
            "rotational_compliance": style.rotational_compliance, "align_gain": style.align_gain}
    return Demonstration(r["t_wrench_sensor"], r["wrench_sensor"], r["t_twist"], r["twist"], rig.X_MTcp, meta)


def evaluation_trial(item) -> dict:
    """One 20 mm insertion: ``item = (config, policy, model_path, start, k)``; returns the trial's figures and traces.

    ``policy`` is one of :data:`POLICIES`; "demonstrator" runs the nominal expert (seed 5000 + k, no model) on the
    demonstrations' station, the others the model at ``model_path`` behind :func:`insertion_station`.  Each trial
    builds its own rig with F/T noise seed 3000 + k (k: the trial's index over all groups), so a trial's outcome does
    not depend on which trials a worker ran before it (``--jobs``), and every policy meets the same noise.
    """
    config, policy, model_path, start, k = item
    if policy == "demonstrator":
        station = replace(config.station, ft=replace(config.station.ft, seed=3000 + k))
        rig = InsertionRig(station, ("demonstrator", config.operator, 5000 + k))
    else:
        station = insertion_station(config)
        station = replace(station, ft=replace(station.ft, seed=3000 + k))
        rig = InsertionRig(station, ("gmr", _controller(config, GmrModel.load(model_path),
                                                        allow_unverified=(policy == "unverified"))))
    r = rig.run(start, config.gap_mm * 1e-3, config.depth_mm * 1e-3, config.timeout_s)
    w = r["wrench_tcp"]
    f, tau = np.linalg.norm(w[:, 3:], axis=1), np.linalg.norm(w[:, :3], axis=1)
    touch = np.flatnonzero(f > 0.2)
    window = slice(touch[0], None) if touch.size else slice(0, 0)
    # The stall: samples above half the feed's stop force (the feed has all but stopped: the peg is held up, in the
    # data at the chamfer–bore junction while it straightens), and its share of ∫‖f‖dt from first contact.
    f_in = f[window]
    stall = f_in > 0.5 * FeedRule().stop_force
    return {"success": r["success"], "cycle_time_s": r["cycle_time"],
            "stall_time_s": float(stall.sum() * np.median(np.diff(r["t_wrench_tcp"]))),
            "stall_force_share": float(f_in[stall].sum() / f_in.sum()) if f_in.sum() > 0 else 0.0,
            "mean_contact_force_N": float(f_in.mean()) if touch.size else 0.0,
            "mean_contact_torque_Nm": float(tau[window].mean()) if touch.size else 0.0,
            "peak_contact_force_N": float(f.max()), "peak_contact_torque_Nm": float(tau.max()),
            "final_depth_mm": float(-r["pose"][-1, 2] * 1e3),
            "t": r["t_wrench_tcp"], "wrench": w, "t_pose": r["t_pose"], "pose": r["pose"]}


# ------------------------------------------------------------------------------------------------------------------
# The scenario
# ------------------------------------------------------------------------------------------------------------------
def _demo_key(config: GmrInsertionConfig, seed: int) -> dict:
    import dataclasses

    return {"seed": seed, "station": dataclasses.asdict(config.station),
            "operator": dataclasses.asdict(config.operator), "spread": config.operator_spread,
            "offset_mm": list(config.demo_offset_mm), "tilt_deg": config.demo_tilt_deg,
            "mocap_noise": list(config.mocap_noise), "gap_mm": config.gap_mm, "timeout_s": config.demo_timeout_s,
            # absent at the default 5 mm: the key of the demonstrations cached before the option existed
            **({"depth_mm": config.demo_depth_mm} if config.demo_depth_mm != 5.0 else {})}


def stored_demonstrations(config: GmrInsertionConfig, seed: int, folder) -> int:
    """How many demonstrations ``folder`` holds that were recorded with these settings and seed (0: none)."""
    from leafsystems.io import read_json

    folder = Path(folder)
    try:
        stored = read_json(folder / "key.json")
        n = int(stored.pop("n"))
    except (OSError, ValueError, KeyError):
        return 0
    return n if stored == _demo_key(config, seed) and all((folder / f"demo_{k:02d}.csv").exists()
                                                           for k in range(n)) else 0


def demonstrations(config: GmrInsertionConfig, ctx: ScenarioContext, n: int, folder: Path | None = None
                   ) -> list[Demonstration]:
    """The ``n`` demonstrations (Fig. 3.10), from ``folder`` (default ``OUT/demos``) if at least ``n`` were recorded
    there with the same settings (demonstration k does not depend on n: the starts are drawn in order)."""
    from leafsystems.io import atomic_write_json

    folder = ctx.out_dir / "demos" if folder is None else Path(folder)
    paths = [folder / f"demo_{k:02d}.csv" for k in range(n)]
    if stored_demonstrations(config, ctx.seed, folder) >= n:
        return [load_demonstration_csv(p) for p in paths]
    rng = np.random.default_rng([ctx.seed, 1])
    items = [(config, k, sample_start(rng, config.demo_offset_mm, config.demo_tilt_deg),
              sample_operator(rng, config.operator, config.operator_spread)) for k in range(n)]
    demos = map_trials(demonstration_trial, items, ctx.jobs, desc="demonstrations")
    folder.mkdir(parents=True, exist_ok=True)
    for p, d in zip(paths, demos):
        save_demonstration_csv(p, d)
    atomic_write_json(folder / "key.json", {"n": n, **_demo_key(config, ctx.seed)})
    return demos


def fit_learned_admittance(W, V, config: GmrInsertionConfig, seed: int = 0) -> GmrModel:
    """:func:`leafsystems.gmr.fit_stable_gmr`: condition "dissipation", standardised least squares, and the
    sampled-data small-gain ball of the station's loop (the loop :func:`_controller` checks: T, d = 2, the F/T
    low-pass ``insertion_ft_filter_s``, no controller filter), so the model is certified by construction.
    """
    return fit_stable_gmr(W, V, np.array(config.K_P), np.array(config.K_d), condition="dissipation",
                          n_components=config.n_components, random_state=seed, reg_covar=config.reg_covar,
                          ridge=config.ridge, standardize=True, servo_stiffness=np.array(config.servo_stiffness),
                          period=config.station.controller_period, filter_time_constant=0.0, delay_steps=2,
                          sensor_filter_time_constant=config.insertion_ft_filter_s,
                          zero_inputs=tuple(config.zero_inputs))


def _heldout_error(model: GmrModel, synced) -> tuple[float, float]:
    """Mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖ (mm/s) and mean ‖(ω̂_x, ω̂_y) − (ω_x, ω_y)‖ (deg/s) over all samples."""
    W = np.vstack([d.W for d in synced])
    V = np.vstack([d.V[:, [3, 4, 0, 1]] for d in synced])
    E = model.predict(W) - V
    return float(np.linalg.norm(E[:, :2], axis=1).mean() * 1e3), float(np.degrees(np.linalg.norm(E[:, 2:], axis=1)
                                                                                 .mean()))


def _group_summary(rows: list[dict]) -> dict:
    """Success rate; cycle time, mean force and torque, stall time and the stall's share of the force over the
    successful trials (:func:`evaluation_trial`; ``*_all``: over every trial)."""
    ok = [r for r in rows if r["success"]]
    mean = (lambda k, rs: float(np.mean([r[k] for r in rs])) if rs else float("nan"))
    return {"success_rate": len(ok) / len(rows), "mean_cycle_time_s": mean("cycle_time_s", ok),
            "mean_contact_force_N": mean("mean_contact_force_N", ok),
            "mean_contact_torque_Nm": mean("mean_contact_torque_Nm", ok), "trials": len(rows),
            "mean_stall_time_s": mean("stall_time_s", ok), "stall_force_share": mean("stall_force_share", ok),
            "mean_contact_force_all_N": mean("mean_contact_force_N", rows),
            "mean_contact_torque_all_Nm": mean("mean_contact_torque_Nm", rows),
            "peak_contact_force_N": float(max(r["peak_contact_force_N"] for r in rows)),
            "peak_contact_torque_Nm": float(max(r["peak_contact_torque_Nm"] for r in rows))}


def learn(config: GmrInsertionConfig, ctx: ScenarioContext, n_demos: int, n_held: int, demos_dir=None):
    """Demonstrations → Sec. 3.2 processing → contact samples → the certified fit (:func:`fit_learned_admittance`).

    Returns (model, demonstrations, the last ``n_held`` processed demonstrations, held out of the fit, the training
    samples ``(W, V)`` it was fitted to).
    """
    demos = demonstrations(config, ctx, n_demos, demos_dir)
    synced = [process(d, window_s=config.smoothing_window_s) for d in demos]
    train, held = synced[:n_demos - n_held], synced[n_demos - n_held:]
    samples = contact_samples(config, train)
    return fit_learned_admittance(*samples, config, ctx.seed), demos, held, samples


def contact_samples(config: GmrInsertionConfig, synced) -> tuple[np.ndarray, np.ndarray]:
    """W (n, 6), V (n, 4) of the processed demonstrations ``synced`` with ‖f‖ > ``min_training_force`` (see config)."""
    W, V = training_data(synced)
    touch = np.linalg.norm(W[:, 3:], axis=1) > config.min_training_force
    return W[touch], V[touch]


def run(config: GmrInsertionConfig, ctx: ScenarioContext) -> dict:
    n_demos = config.demonstrations if not ctx.quick else min(config.demonstrations, 6)
    if ctx.quick:  # a smoke run: short insertions, short timeout
        config = replace(config, depth_mm=min(config.depth_mm, 5.0), timeout_s=min(config.timeout_s, 1.5),
                         demo_timeout_s=min(config.demo_timeout_s, 2.0), demo_depth_mm=min(config.demo_depth_mm, 5.0))
    n_held = min(config.heldout, n_demos // 3) if not ctx.quick else 1
    unknown = sorted(set(config.policies) - set(POLICIES))
    if unknown or not config.policies:
        raise ValueError(f"policies must be a non-empty subset of {POLICIES}, got {config.policies}")
    policies = ["learned"] + [p for p in POLICIES[1:] if p in config.policies]
    model, demos, held, samples = learn(config, ctx, n_demos, n_held)
    paths = {"learned": ctx.out_dir / "gmr_model.npz", "baseline": ctx.out_dir / "baseline_model.npz",
             "unverified": ctx.out_dir / "unverified_model.npz", "demonstrator": None}
    model.save(paths["learned"])
    constant_admittance(config.baseline_compliance).save(paths["baseline"])
    # The trials run only certified models: the controller refuses any other (ValueError naming the condition) —
    # except the "unverified" block, which is there to measure what the certificate costs.
    learned_check = _controller(config, model).report
    base_check = _controller(config, GmrModel.load(paths["baseline"])).report
    err_v, err_w = _heldout_error(model, held)
    if "unverified" in policies:
        free = fit_gmr(*samples, config.n_components, ctx.seed, reg_covar=config.reg_covar)
        free.save(paths["unverified"])
        free_check = _controller(config, free, allow_unverified=True).report

    n = ctx.trials_or(25, 2)
    rng = np.random.default_rng([ctx.seed, 2])
    starts = {g: [sample_start(rng, off, tilt) for _ in range(n)] for g, (off, tilt) in GROUPS.items()}
    rows = {}
    for policy in policies:
        items = [(config, policy, paths[policy], s, i * n + k) for i, g in enumerate(GROUPS)
                 for k, s in enumerate(starts[g])]
        res = map_trials(evaluation_trial, items, ctx.jobs, desc=policy)
        rows[policy] = {g: res[i * n:(i + 1) * n] for i, g in enumerate(GROUPS)}
    summary = {
        "certified_stable": bool(learned_check.stable),
        "certificate": learned_check.certificate,
        "failing_conditions": learned_check.failing(),
        "sampled_data_spectral_radius": float(learned_check.sampled.max_spectral_radius),
        "sampled_small_gain_margin": float(learned_check.conditions["sampled_small_gain"].margin),
        "heldout_error_mm_s": err_v,
        "heldout_error_deg_s": err_w,
        "demonstrations": n_demos, "demonstrations_inserted": int(sum(d.metadata["success"] for d in demos)),
        "heldout_demonstrations": n_held, "trials_per_group": n, "depth_mm": config.depth_mm,
        "groups": {g: _group_summary(rows["learned"][g]) for g in GROUPS},
    }
    if "baseline" in rows:
        summary["baseline"] = {"certified_stable": bool(base_check.stable),
                               "groups": {g: _group_summary(rows["baseline"][g]) for g in GROUPS}}
    if "unverified" in rows:
        e_v, e_w = _heldout_error(free, held)
        summary["unverified"] = {"certified_stable": bool(free_check.stable), "failing_conditions": free_check.failing(),
                                 "heldout_error_mm_s": e_v, "heldout_error_deg_s": e_w,
                                 "groups": {g: _group_summary(rows["unverified"][g]) for g in GROUPS}}
    if "demonstrator" in rows:
        summary["demonstrator"] = {"ft_filter_s": config.station.ft.filter_time_constant,
                                   "groups": {g: _group_summary(rows["demonstrator"][g]) for g in GROUPS}}
    _plots(ctx, demos, model, held, rows)
    trials = {p: {g: [{k: v for k, v in r.items() if not isinstance(v, np.ndarray)} for r in rows[p][g]]
                  for g in GROUPS} for p in rows}
    starts_out = {g: [{"offset_mm": (s.offset * 1e3).tolist(), "tilt_deg": np.degrees(s.tilt).tolist()}
                      for s in starts[g]] for g in GROUPS}
    return {"summary": summary, "trials": trials, "starts": starts_out,
            "conditions": {k: {"holds": c.holds, "margin": c.margin} for k, c in learned_check.conditions.items()}}


def _plots(ctx: ScenarioContext, demos, model: GmrModel, held, rows) -> None:
    import matplotlib.pyplot as plt

    # Fig. 3.10: the demonstrations' initial misalignments.
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(9, 4))
    off = np.array([d.metadata["offset_m"] for d in demos]) * 1e3
    tilt = np.degrees(np.array([d.metadata["tilt_rad"] for d in demos]))
    ok = np.array([d.metadata["success"] for d in demos])
    ax0.scatter(off[ok, 0], off[ok, 1], c="tab:blue", s=14, label="inserted")
    ax0.scatter(off[~ok, 0], off[~ok, 1], c="tab:red", s=14, label="not inserted")
    ax0.add_patch(plt.Circle((0, 0), 1.015, fill=False, ls="--", color="0.5"))
    ax0.set(xlabel="offset x_H [mm]", ylabel="offset y_H [mm]", aspect="equal", title="initial position offsets")
    ax0.legend(fontsize=8)
    ax1.scatter(tilt[:, 0], tilt[:, 1], c=np.where(ok, "tab:blue", "tab:red"), s=14)
    ax1.set(xlabel="tilt about x_H [deg]", ylabel="tilt about y_H [deg]", aspect="equal", title="initial tilts")
    fig.suptitle(f"Fig. 3.10: {len(demos)} demonstrations from random misalignments")
    save_figure(fig, ctx, "fig3_10_demonstrations.png")

    # Fig. 3.11: GMR output vs the demonstrated corrective velocity on a held-out demonstration.
    d = held[0]
    pred = model.predict(d.W)
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 7))
    for ax, k, name, col, scale, unit in zip(axes, range(4), ("v_x", "v_y", "ω_x", "ω_y"), (3, 4, 0, 1),
                                             (1e3, 1e3, np.degrees(1), np.degrees(1)),
                                             ("mm/s", "mm/s", "deg/s", "deg/s")):
        ax.plot(d.t, d.V[:, col] * scale, "r--", lw=1, label="demonstrated")
        ax.plot(d.t, pred[:, k] * scale, "b-", lw=1, label="GMR")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fig. 3.11: GMR prediction on a held-out demonstration")
    save_figure(fig, ctx, "fig3_11_gmr_heldout.png")

    # Figs. 3.13 / 3.14: force and torque of one learned trial in the hardest group with a success.
    for g in ("d", "c", "b", "a"):
        done = [r for r in rows["learned"][g] if r["success"]]
        if done:
            r = done[0]
            break
    else:
        r = rows["learned"]["d"][0]
    for name, sl, unit, fname in (("force", slice(3, 6), "N", "fig3_13_force.png"),
                                  ("torque", slice(0, 3), "N·m", "fig3_14_torque.png")):
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for k, axis in enumerate("xyz"):
            ax.plot(r["t"], r["wrench"][:, sl][:, k], lw=1, label=f"{name} {axis}")
        ax.set(xlabel="time [s]", ylabel=f"{name} on the peg at the TCP [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"Fig. 3.{13 if name == 'force' else 14}: learned insertion (group {g}), filtered F/T reading")
        save_figure(fig, ctx, fname)

    # Success per group, learned vs baseline.
    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = np.arange(len(GROUPS))
    width = 0.8 / len(rows)
    for k, p in enumerate(rows):
        ax.bar(x + width * k, [100 * _group_summary(rows[p][g])["success_rate"] for g in GROUPS], width, label=p)
    ax.set_xticks(x + 0.4 - width / 2, [f"({g})" for g in GROUPS])
    ax.set(ylabel="success [%]", title="Table 3.1: success per group")
    ax.legend(fontsize=8)
    save_figure(fig, ctx, "table3_1_success.png")


def main(argv=None):
    return scenario_main("gmr_insertion", GmrInsertionConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
