"""The whole assembly (the headline of ``make demo``): lead-through, Ch. 2 alignment, Ch. 3 learned insertion.

Each trial builds the station with the hole block at a random tilt and offset that no skill is told (sampled as in
:mod:`scenarios.peg_alignment`: tilt uniform in ``alignment.tilt_range_deg``, azimuth uniform, top-face centre uniform
in ±``alignment.hole_offset_mm``).  Then:

1. *Lead-through* (:func:`scenarios.peg_alignment.lead_through_start`, the only part that knows the hole): the arm is
   placed by inverse kinematics just above the wedge of a three-point contact, offset towards the far rim and aimed
   with a random error — a rough, human-like placement.
2. *Alignment* (Ch. 2, :class:`leafsystems.alignment.AlignmentSequencer` with
   :class:`leafsystems.ft_estimator.FtMisalignmentEstimator`, μ calibrated first by the Fig. 2.7 presses of
   :func:`scenarios.peg_alignment.run_trial`): press into the wedge, estimate the hole's tilt and position from the
   three-point contact wrench, back off, re-orient onto the estimated axis ``preapproach_height`` above the estimated
   top face.
3. *Insertion* (Ch. 3): when the sequencer reaches its ``feed`` phase, :class:`SkillHandover` switches the arm's
   command to the learned, certified GMR admittance (:func:`scenarios.gmr_insertion.learn`, the same model and loop as
   ``python -m scenarios.gmr_insertion``): the feed rule down the peg axis, the GMR laterally and in tilt, in the TCP
   frame — which after the alignment is (nearly) the hole's frame.

Success: the end face 20 mm below the *true* top face along the true axis within the time budget.  Cycle time: from
the lead-through start to 20 mm (the whole assembly; the alignment's and the insertion's parts beside it).  Contact
force: the station's filtered F/T reading (``ft.wrench_tcp``, ``insertion.insertion_ft_filter_s`` low-pass, 5 ms by
default), mean ‖f‖ from the first contact after
the hand-over to the end (the alignment's press commands 31.6 N by design, so it is reported separately as a peak).
Measured (``python -m scenarios.assembly --jobs 1``, the default 25 trials, seed 0, the model of the 50 cached
demonstrations, 13 min): 17/25 inserted — aligned 24/25 (residual axis error 0.78°, position 0.053 mm), the learned
insertion after the alignment 17/24 — cycle 4.47 s (alignment 1.74 s + insertion 2.73 s), mean force 2.99 N.
With ``--trials 10``: 8/10 inserted, cycle 4.54 s (alignment 1.74 s + insertion 2.80 s), mean force 3.26 N, residual
axis error after the alignment 0.84° mean (0.22–1.71°), 0.06 mm; both failures aligned (0.68°, 1.16°) and then
the learned insertion stalled at 4.8 and 1.3 mm at 18–21 N — the insertion's losses of
:mod:`scenarios.gmr_insertion`, not the alignment's.  ``--quick`` (the first of these trials) inserts.

Writes ``results.json`` (``summary``: ``success_rate``, ``mean_cycle_time_s``, ``mean_contact_force_N``, …),
``assembly_force.png`` (F/T force and depth over one trial, phases shaded) and ``replay.html`` (Meshcat replay of the
first trial with contact-force arrows).
"""

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from diagrams.station import make_station
from leafsystems.alignment import FEED, FAILED, PHASES, SEQUENCER_RESULT_LAYOUT, AlignmentSequencer, insertion_depth
from leafsystems.contact_model import fit_friction
from leafsystems.ft_estimator import FtMisalignmentEstimator
from leafsystems.gmr import GmrModel
from scenarios import gmr_insertion, peg_alignment
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = ("The whole assembly: a rough lead-through into three-point contact with an unknown tilted, offset "
               "hole, the Ch. 2 alignment, then the learned, certified GMR admittance inserts 20 mm.")


# The certified GMR that this scenario learns from the 50 demonstrations python -m scenarios.gmr_insertion caches
# (seed 0, behind the 5 ms F/T low-pass): what --quick uses when that cache is absent.  Regenerate: run
# python -m scenarios.gmr_insertion, then python -m scenarios.assembly --quick, and copy out/assembly/gmr_model.npz.
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "insertion_gmr.npz"


@dataclass
class AssemblyConfig:
    alignment: peg_alignment.PegAlignmentConfig = field(default_factory=peg_alignment.PegAlignmentConfig)
    # The learned insertion behind the station's 5 ms F/T low-pass, the one the alignment skill is tuned with.  The
    # --quick trial (seed 500, 19.2° hole, residual axis error 1.15° after the alignment), measured with the model
    # of 6 demonstrations: 5 ms stopped at 3.8 mm, 1 ms reached 19.3 mm with a 166 N filtered peak; with the model of
    # the 50 cached demonstrations (what --quick now uses) 5 ms inserted 20 mm, 2.92 s after the hand-over, 4.5 N.
    insertion: gmr_insertion.GmrInsertionConfig = field(
        default_factory=lambda: gmr_insertion.GmrInsertionConfig(insertion_ft_filter_s=0.005))
    # Where the demonstrations of the GMR are cached (shared with python -m scenarios.gmr_insertion).
    demos_dir: str = "out/gmr_insertion/demos"
    model: str = ""  # a saved GmrModel (.npz) to use instead of learning one ("": learn it)
    mu_estimator: float = 0.0  # > 0: the estimator's μ, no calibration (0: calibrate)
    insert_timeout_s: float = 4.0  # s from the hand-over (the feed caps 20 mm + the pre-approach at ≈ 2.4 s)


class SkillHandover(LeafSystem):
    """Passes the alignment sequencer's commands to the arm until its ``feed`` phase, then the GMR's twist.

    Input ports:
        phase (1,): the sequencer's phase index (:data:`leafsystems.alignment.PHASES`).
        sequencer_twist, sequencer_wrench, sequencer_compliance (6,): the sequencer's station commands (twist [ω; v]
            in T, rad/s and m/s; wrench the tool exerts [τ; f] in T, N·m and N; force-mode compliance per axis).
        gmr_twist (6,): the learned admittance's twist command [ω; v] in T.
    Discrete state (updated every ``period`` s): handed_over (1,): 0, then 1 (latched) from the first update at which
        the phase is ``feed``; a ``failed`` phase before that never hands over.  t_handover (1,) s (NaN before).
    Output ports:
        twist_command, wrench_command, compliance (6,): to the station's ``fanuc.*`` inputs — the sequencer's before
            the hand-over; afterwards the GMR twist with zero wrench and zero compliance (pure twist command, as the
            learned controller was certified for).
        handed_over (1,): the state.
    """

    def __init__(self, period: float):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._seq = {k: self.DeclareVectorInputPort(f"sequencer_{k}", 6) for k in ("twist", "wrench", "compliance")}
        self._gmr = self.DeclareVectorInputPort("gmr_twist", 6)
        self._state = self.DeclareDiscreteState(np.array([0.0, np.nan]))
        for name, key in (("twist_command", "twist"), ("wrench_command", "wrench"), ("compliance", "compliance")):
            self.DeclareVectorOutputPort(name, 6, lambda c, o, key=key: o.SetFromVector(self._select(c, key)))
        self.DeclareVectorOutputPort("handed_over", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).get_value()[:1]), prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _select(self, context, key: str) -> np.ndarray:
        if context.get_discrete_state(self._state).get_value()[0] > 0.5:
            return self._gmr.Eval(context) if key == "twist" else np.zeros(6)
        return self._seq[key].Eval(context)

    def _update(self, context, discrete_state):
        handed, t_h = context.get_discrete_state(self._state).get_value()
        if handed < 0.5 and int(self._phase.Eval(context)[0]) == FEED:
            discrete_state.set_value(self._state, [1.0, context.get_time()])


@dataclass
class AssemblyTrial:
    index: int
    seed: int
    config: AssemblyConfig
    mu_estimator: float
    model_path: str
    keep_trace: bool = False


def assembly_trial(spec: AssemblyTrial, meshcat=None) -> dict:
    """One lead-through + alignment + learned insertion (module docstring); plain numbers (and traces if asked)."""
    cfg, acfg = spec.config, spec.config.alignment
    rng = np.random.default_rng(spec.seed)
    tilt = np.radians(rng.uniform(*acfg.tilt_range_deg))
    azimuth = np.radians(rng.uniform(-180.0, 180.0))
    hole_offset = rng.uniform(-1, 1, 2) * acfg.hole_offset_mm * 1e-3
    start_offset = rng.uniform(*acfg.start_offset_mm) * 1e-3
    aim_error = rng.uniform(-1, 1) * np.radians(acfg.aim_error_deg)

    station_cfg = copy.deepcopy(acfg.station)
    # the F/T low-pass the learned controller is certified behind (gmr_insertion.insertion_station)
    station_cfg.ft.filter_time_constant = cfg.insertion.insertion_ft_filter_s
    h = station_cfg.hole
    g = peg_alignment._geometry(station_cfg)
    R_hole = peg_alignment._hole_rotation(tilt, azimuth)
    p_top = np.array(h.xyz, float) + [0.0, 0.0, h.base_height] + np.append(hole_offset, 0.0)
    z_H = R_hole.matrix()[:, 2]
    h.xyz = list(p_top - h.base_height * z_H)
    h.rpy_deg = list(np.degrees(RollPitchYaw(R_hole).vector()))

    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(station_cfg, meshcat))
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName("fanuc_tool"))
    R_WT0 = tcp.CalcPoseInWorld(plant.CreateDefaultContext()).rotation().matrix()
    p_start, alpha_start, psi_true = peg_alignment.lead_through_start(R_WT0, p_top, R_hole.matrix(), g, start_offset,
                                                                      acfg.start_lift_mm * 1e-3)
    period = station_cfg.controller_period
    estimator = builder.AddNamedSystem("estimator", FtMisalignmentEstimator(
        g, spec.mu_estimator, period=period, window=acfg.estimator_window,
        max_press_error=np.radians(acfg.max_press_error_deg)))
    seq = builder.AddNamedSystem("sequencer", AlignmentSequencer(g, acfg.alignment, psi_true + aim_error,
                                                                 period=period))
    gmr_cfg = dataclasses.replace(cfg.insertion, station=station_cfg)
    gmr = builder.AddNamedSystem("gmr", gmr_insertion._controller(gmr_cfg, GmrModel.load(spec.model_path)))
    handover = builder.AddNamedSystem("handover", SkillHandover(period))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), estimator.GetInputPort("wrench_tcp"))
    builder.Connect(seq.GetOutputPort("hold"), estimator.GetInputPort("hold"))
    builder.Connect(station.GetOutputPort("fanuc.X_WTcp"), seq.GetInputPort("X_WTcp"))
    builder.Connect(station.GetOutputPort("ft.wrench_tcp"), seq.GetInputPort("wrench_tcp"))
    builder.Connect(estimator.GetOutputPort("estimate"), seq.GetInputPort("estimate"))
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
    arm = plant.GetModelInstanceByName("fanuc")
    q_start = peg_alignment._solve_ik(plant, RigidTransform(RotationMatrix(R_WT0), p_start),
                                      np.radians(station_cfg.q_home_deg))
    plant.SetPositions(plant.GetMyMutableContextFromRoot(root), arm, q_start)
    controller = station.GetSubsystemByName("fanuc.controller")
    controller.set_commanded_positions(controller.GetMyMutableContextFromRoot(root), q_start)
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
        "tilt_hole_deg": float(np.degrees(tilt)), "azimuth_deg": float(np.degrees(azimuth)),
        "hole_offset_mm": (hole_offset * 1e3).tolist(), "start_offset_mm": start_offset * 1e3,
        "aim_error_deg": float(np.degrees(aim_error)), "alpha_start_deg": float(np.degrees(alpha_start)),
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


def calibrate_mu(config: AssemblyConfig, ctx: ScenarioContext) -> float:
    """μ of the estimator from the Fig. 2.7 presses (:func:`scenarios.peg_alignment.run_trial`, calibration mode;
    --quick: two of the four tilts, as ``peg_alignment --quick``) and :func:`leafsystems.contact_model.fit_friction`."""
    tilts = peg_alignment.CALIBRATION_TILTS_DEG if not ctx.quick else peg_alignment.CALIBRATION_TILTS_DEG[::3]
    a = config.alignment
    specs = [peg_alignment.TrialSpec(k, 10_000 + ctx.seed * 100 + k, a, a.mu0, tilt_deg=t, azimuth_deg=0.0,
                                     calibration=True) for k, t in enumerate(tilts)]
    cal = [c for c in map_trials(peg_alignment.run_trial, specs, jobs=ctx.jobs, desc="calibration")
           if c["final_phase"] == "done" and np.all(np.isfinite(c["window_wrench"]))]
    if not cal:
        raise RuntimeError("calibration: no press reached a slipping, aimed press")
    g = peg_alignment._geometry(a.station)
    return float(fit_friction(peg_alignment._planar([c["window_wrench"] for c in cal]),
                              np.radians([c["alpha_true_deg"] for c in cal]), g, mu0=a.mu0))


def run(config: AssemblyConfig, ctx: ScenarioContext) -> dict:
    icfg = config.insertion
    heldout = float("nan")
    stored = gmr_insertion.stored_demonstrations(icfg, ctx.seed, config.demos_dir)
    model_source = config.model or "learned"
    if config.model:
        model = GmrModel.load(config.model)
    elif ctx.quick and stored < icfg.demonstrations:
        # --quick without the 50 demonstrations python -m scenarios.gmr_insertion caches in demos_dir (a clean
        # clone): the shipped model those 50 give (6 new demonstrations gave a model that jammed at 3.8 mm).
        model_source = str(SHIPPED_MODEL)
        print(f"assembly --quick: {config.demos_dir} does not hold the {icfg.demonstrations} demonstrations; using "
              f"the shipped model {SHIPPED_MODEL} (run python -m scenarios.gmr_insertion to learn it here)")
        model = GmrModel.load(SHIPPED_MODEL)
    else:
        n_held = min(icfg.heldout, icfg.demonstrations // 3)
        model, _, held, _ = gmr_insertion.learn(icfg, ctx, icfg.demonstrations, n_held, Path(config.demos_dir))
        heldout = gmr_insertion._heldout_error(model, held)[0]
    model_path = ctx.out_dir / "gmr_model.npz"
    model.save(model_path)
    check = gmr_insertion._controller(icfg, model).report  # raises unless certified
    mu = config.mu_estimator if config.mu_estimator > 0 else calibrate_mu(config, ctx)

    n = ctx.trials_or(25, 1)
    specs = [AssemblyTrial(k, ctx.seed * 1_000_003 + 500 + k, config, mu, str(model_path), keep_trace=(k == 0))
             for k in range(n)]
    first = assembly_trial(specs[0], ctx.recording_meshcat())  # the replay trial, in this process
    trials = [first] + map_trials(assembly_trial, specs[1:], ctx.jobs, desc="assemblies")
    ok = [t for t in trials if t["success"]]
    mean = (lambda k, rows: float(np.nanmean([r[k] for r in rows])) if rows else float("nan"))
    aligned = [t for t in trials if t["aligned"]]
    summary = {
        "success_rate": len(ok) / n, "trials": n, "successes": len(ok),
        "mean_cycle_time_s": mean("cycle_time_s", ok),
        "mean_contact_force_N": mean("mean_contact_force_N", ok),
        "mean_alignment_time_s": mean("alignment_time_s", ok), "mean_insertion_time_s": mean("insertion_time_s", ok),
        "aligned_rate": len(aligned) / n,
        "insertion_success_after_alignment": len(ok) / len(aligned) if aligned else float("nan"),
        "mean_abs_tilt_error_deg": mean("hole_axis_error_deg", aligned),
        "mean_hole_position_error_mm": mean("hole_position_error_mm", aligned),
        "peak_insertion_force_N": float(np.nanmax([t["peak_insertion_force_N"] for t in aligned])) if aligned
        else float("nan"),
        "mu_estimator": mu, "certified_stable": bool(check.stable),
        "heldout_error_mm_s": heldout, "model": model_source,
        "depth_mm": icfg.depth_mm,
        "force_reading": f"filtered F/T (ft.wrench_tcp, {icfg.insertion_ft_filter_s * 1e3:g} ms low-pass)",
    }
    _plot(first, ctx)
    trials_out = [{k: v for k, v in t.items() if k != "trace"} for t in trials]
    return {"summary": summary, "trials": trials_out}


def _plot(trial: dict, ctx: ScenarioContext) -> None:
    import matplotlib.pyplot as plt

    tr = trial["trace"]
    fig, (ax0, ax1) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    ax0.plot(tr["t"], tr["force"], lw=1)
    ax0.set_ylabel("‖f‖ filtered F/T [N]")
    ax1.plot(tr["depth"][:, 0], tr["depth"][:, 1] * 1e3, lw=1)
    ax1.axhline(20.0, color="0.5", ls="--")
    ax1.set(xlabel="time [s]", ylabel="depth below the top face [mm]")
    for ax in (ax0, ax1):
        ax.axvspan(tr["t"][0], tr["t"][tr["handed"]][0] if tr["handed"].any() else tr["t"][-1], color="tab:orange",
                   alpha=0.12, lw=0)
        ax.grid(alpha=0.3)
    ax0.set_title(f"assembly trial {trial['index']}: alignment (shaded), then the learned insertion "
                  f"({'success' if trial['success'] else 'no success'})")
    save_figure(fig, ctx, "assembly_force.png")


def main(argv=None):
    return scenario_main("assembly", AssemblyConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
