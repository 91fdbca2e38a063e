"""The whole assembly (the headline of ``make demo``): lead-through, Ch. 2 alignment, Ch. 3 learned insertion.

Each trial (:func:`diagrams.assembly_cell.assembly_trial`) builds the station with the hole block at a random tilt and
offset that no skill is told (sampled as in :mod:`scenarios.peg_alignment`: tilt uniform in
``alignment.tilt_range_deg``, azimuth uniform, top-face centre uniform in ±``alignment.hole_offset_mm``).  Then:

1. *Lead-through* (:func:`diagrams.alignment_cell.lead_through_start`, the only part that knows the hole): the arm is
   placed by inverse kinematics just above the wedge of a three-point contact, offset towards the far rim and aimed
   with a random error — a rough, human-like placement.
2. *Alignment* (Ch. 2, :class:`leafsystems.alignment.sequencer.AlignmentSequencer` with
   :class:`leafsystems.alignment.estimator.FtMisalignmentEstimator`, μ calibrated first by the Fig. 2.7 presses,
   :func:`calibrate_mu`): press into the wedge, estimate the hole's tilt and position from the three-point contact
   wrench, back off, re-orient onto the estimated axis ``preapproach_height`` above the estimated top face.
3. *Insertion* (Ch. 3): when the sequencer reaches its ``feed`` phase,
   :class:`leafsystems.admittance.handover.SkillHandover` switches the arm's command to the learned, certified GMR
   admittance (:func:`diagrams.insertion_rig.learn`, the same model and loop as ``python -m scenarios.gmr_insertion``):
   the feed rule down the peg axis, the GMR laterally and in tilt, in the TCP frame — which after the alignment is
   (nearly) the hole's frame.

Success: the end face 20 mm below the *true* top face along the true axis within the time budget.  Cycle time: from
the lead-through start to 20 mm (the whole assembly; the alignment's and the insertion's parts beside it).  Contact
force: the station's filtered F/T reading (``ft.wrench_tcp``, ``insertion.insertion_ft_filter_s`` low-pass, 5 ms by
default), mean ‖f‖ from the first contact after the hand-over to the end (the alignment's press commands 31.6 N by
design, so it is reported separately as a peak).

Writes ``results.json`` (``summary``: ``success_rate``, ``mean_cycle_time_s``, ``mean_contact_force_N``, …),
``gmr_model.npz``, ``assembly_force.png`` (F/T force and depth over one trial, phases shaded) and ``replay.html``
(Meshcat replay of the first trial with contact-force arrows, the camera on the hole block).  Measured figures:
``docs/results.md`` (Ch. 2 + 3); where the failures stalled: ``docs/notes/admittance.md``.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diagrams.alignment_cell import CALIBRATION_TILTS_DEG, AlignmentTrial, alignment_trial, calibration_fit, peg_hole_geometry
from diagrams.assembly_cell import AssemblyCellConfig, AssemblyTrial, assembly_trial
from diagrams.insertion_rig import learn, make_controller, stored_demonstrations
from leafsystems.admittance.gmr import GmrModel, heldout_error
from scenarios._common import ScenarioContext, frame_station, map_trials, save_figure, scenario_main

DESCRIPTION = ("The whole assembly: a rough lead-through into three-point contact with an unknown tilted, offset "
               "hole, the Ch. 2 alignment, then the learned, certified GMR admittance inserts 20 mm.")


# The certified GMR of the 50 demonstrations python -m scenarios.gmr_insertion caches (seed 0, behind the 5 ms F/T
# low-pass): what --quick uses when that cache is absent (how to regenerate it: README).
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "insertion_gmr.npz"


@dataclass
class AssemblyConfig(AssemblyCellConfig):
    # Where the demonstrations of the GMR are cached (recorded on the alignment's station, so not gmr_insertion's).
    demos_dir: str = "out/assembly/demos"
    model: str = ""  # a saved GmrModel (.npz) to use instead of learning one ("": learn it)
    mu_estimator: float = 0.0  # > 0: the estimator's μ, no calibration (0: calibrate)


def calibrate_mu(config: AssemblyConfig, ctx: ScenarioContext) -> float:
    """μ of the estimator from the Fig. 2.7 presses (the alignment cell in calibration mode, one press per
    calibration tilt at the azimuths ``alignment.calibration_azimuths_deg``, as ``peg_alignment`` calibrates;
    --quick: two of the four) and :func:`leafsystems.alignment.contact_model.fit_friction`."""
    a = config.alignment
    if len(a.calibration_azimuths_deg) != len(CALIBRATION_TILTS_DEG):
        raise ValueError(f"alignment.calibration_azimuths_deg needs one azimuth per calibration tilt "
                         f"({len(CALIBRATION_TILTS_DEG)}), got {a.calibration_azimuths_deg}")
    pairs = list(zip(CALIBRATION_TILTS_DEG, a.calibration_azimuths_deg))
    if ctx.quick:
        pairs = pairs[::3]
    specs = [AlignmentTrial(k, 10_000 + ctx.seed * 100 + k, a, a.mu0, tilt_deg=t, azimuth_deg=az, calibration=True)
             for k, (t, az) in enumerate(pairs)]
    cal = map_trials(alignment_trial, specs, jobs=ctx.jobs, desc="calibration")
    return float(calibration_fit(cal, peg_hole_geometry(a.station), a.mu0, min_presses=1)[2]["exact"])


def run(config: AssemblyConfig, ctx: ScenarioContext) -> dict:
    icfg = config.insertion
    heldout = float("nan")
    stored = stored_demonstrations(icfg, ctx.seed, config.demos_dir)
    model_source = config.model or "learned"
    if config.model:
        model = GmrModel.load(config.model)
    elif ctx.quick and stored < icfg.demonstrations:
        # --quick without the 50 demonstrations python -m scenarios.gmr_insertion caches in demos_dir (a clean
        # clone): the shipped model those 50 give (a model of 6 new demonstrations jams: docs/notes/admittance.md).
        model_source = str(SHIPPED_MODEL)
        print(f"assembly --quick: {config.demos_dir} does not hold the {icfg.demonstrations} demonstrations; using "
              f"the shipped model {SHIPPED_MODEL} (run python -m scenarios.gmr_insertion to learn it here)")
        model = GmrModel.load(SHIPPED_MODEL)
    else:
        n_held = min(icfg.heldout, icfg.demonstrations // 3)
        model, _, held, _ = learn(icfg, ctx.seed, icfg.demonstrations, n_held, Path(config.demos_dir),
                                  lambda fn, items: map_trials(fn, items, ctx.jobs, desc="demonstrations"))
        heldout = heldout_error(model, held)[0]
    model_path = ctx.out_dir / "gmr_model.npz"
    model.save(model_path)
    check = make_controller(icfg, model).report  # raises unless certified
    mu = config.mu_estimator if config.mu_estimator > 0 else calibrate_mu(config, ctx)

    n = ctx.trials_or(25, 1)
    specs = [AssemblyTrial(k, ctx.seed * 1_000_003 + 500 + k, config, mu, str(model_path), keep_trace=(k == 0))
             for k in range(n)]
    meshcat = ctx.recording_meshcat()
    frame_station(meshcat, config.alignment.station, above=0.05)
    # the replay trial runs in this process (while the pool runs the others)
    trials = map_trials(assembly_trial, specs, ctx.jobs, desc="assemblies", first_meshcat=meshcat)
    first = trials[0]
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
