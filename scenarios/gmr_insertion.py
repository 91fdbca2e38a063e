"""Learned compliant insertion (dissertation Sec. 3.4, Table 3.1, Figs. 3.10, 3.11, 3.13, 3.14) on the station.

1. Demonstrations: the phase-aware scripted expert (:mod:`leafsystems.admittance.expert`) inserts the peg from random
   misalignments; each recording is the F/T wrench at the sensor (1 kHz) and the motion-capture twist (960 Hz), cached
   in ``OUT/demos/demo_XX.csv`` (re-used when present).
2. Learning (:func:`diagrams.insertion_rig.learn`): Sec. 3.2 processing (Eq. 3.1, 960 Hz clock, 10 ms moving average,
   no DTW), the samples with ‖f‖ > 0.5 N, the certified GMR of :func:`diagrams.insertion_rig.fit_learned_admittance`
   (checked by :func:`leafsystems.admittance.stability.lyapunov_check` with the sampled-data loop), held-out error on
   the last ``heldout`` demonstrations (mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖, mm/s).
3. Evaluation: groups a–d of starts (:data:`GROUPS`: radial offset range in mm within the chamfer's 1.015 mm capture,
   per-axis tilt ± deg), 20 mm insertions with the certified GMR (feed rule axially, ω_z = 0) and, on the same starts,
   the constant-admittance baseline, optionally (``policies``) the uncertified GMR and the demonstrator.
Success: the TCP ``depth_mm`` below the top face within ``timeout_s``; cycle time: from the start to that depth;
force, torque: mean ‖f‖, ‖τ‖ of the filtered ``ft.wrench_tcp`` (``insertion_ft_filter_s`` low-pass) from first contact
(‖f‖ > 0.2 N) to the end; group figures over the successes (``*_all``: over every trial).
Writes ``results.json`` (``summary``: ``certified_stable``, ``sampled_data_spectral_radius``, ``heldout_error_mm_s``,
``groups``; ``baseline``, ``unverified``, ``demonstrator`` blocks), ``gmr_model.npz`` (and the baseline's, the
unverified GMR's ``*_model.npz``), ``fig3_10_demonstrations.png``, ``fig3_11_gmr_heldout.png``, ``fig3_13_force.png``,
``fig3_14_torque.png``, ``table3_1_success.png`` and ``replay.html`` (the learned policy's first group-d trial run
again in this process with the Meshcat, :func:`_replay`; the camera on the hole block).  Figures:
``docs/results.md`` (Ch. 3); what was tried: ``docs/notes/admittance.md``.
"""

from dataclasses import dataclass, replace

import numpy as np

from diagrams.insertion_rig import (InsertionConfig, InsertionRig, contact_samples, evaluation_trial, heldout_errors,
                                    insertion_station, learn, make_controller, sample_start)
from leafsystems.admittance.imitability import imitability
from leafsystems.admittance.demonstration import process
from leafsystems.admittance.gmr import GmrModel, constant_admittance, fit_gmr, heldout_error
from scenarios._common import STATION_VIEW, ScenarioContext, frame_station, map_trials, save_figure, scenario_main

DESCRIPTION = ("Learned compliant insertion (Table 3.1): 50 scripted demonstrations, a certified GMR admittance, "
               "four misalignment groups vs a constant-admittance baseline (Figs. 3.11, 3.13, 3.14).")

# Table 3.1's groups: small (±1 mm) or large (±2 mm) position and small (±1°) or large (±3°) orientation misalignment —
# here the radial offset uniform in 0–1 or 1–2 mm (in a random direction), the tilt about each axis in ±1° or ±3°.
GROUPS = {"a": ((0.0, 1.0), 1.0), "b": ((1.0, 2.0), 1.0), "c": ((0.0, 1.0), 3.0), "d": ((1.0, 2.0), 3.0)}
POLICIES = ("learned", "baseline", "unverified", "demonstrator")


@dataclass
class GmrInsertionConfig(InsertionConfig):
    """The insertion rig's configuration (:class:`diagrams.insertion_rig.InsertionConfig`)."""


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
            "peak_contact_torque_Nm": float(max(r["peak_contact_torque_Nm"] for r in rows)),
            "inserted": int(sum(r["inserted"] for r in rows)),
            "out_of_sensor_range": int(sum(not r["within_sensor_range"] for r in rows)),
            "peak_true_lateral_force_N": float(max(r["peak_true_lateral_force_N"] for r in rows)),
            "peak_true_axial_force_N": float(max(r["peak_true_axial_force_N"] for r in rows))}


def _score(rows: list[dict]) -> tuple[float, float]:
    """A baseline candidate's score on the tuning starts: success rate, then the lower mean contact force."""
    return (float(np.mean([r["success"] for r in rows])),
            -float(np.mean([r["mean_contact_force_N"] for r in rows])))


def tune_baseline(config: GmrInsertionConfig, ctx: ScenarioContext, n_per_group: int) -> tuple[list[float], list]:
    """The best constant diagonal admittance (compliance [ω; v], 6) of the grid ``baseline_grid_lateral`` ×
    ``baseline_grid_rotational`` on ``n_per_group`` starts per group drawn from their own seed (not the evaluation's);
    candidates the sampled-data check does not certify are skipped.  Returns (the best compliance, the table)."""
    rng = np.random.default_rng([ctx.seed, 3])
    starts = [(g, sample_start(rng, off, tilt)) for g, (off, tilt) in GROUPS.items() for _ in range(n_per_group)]
    folder = ctx.out_dir / "baseline_grid"
    folder.mkdir(parents=True, exist_ok=True)
    table, items, names = [], [], []
    for a in config.baseline_grid_lateral:
        for b in config.baseline_grid_rotational:
            c = [b, b, 0.0, a, a, 0.0]
            m = constant_admittance(c)
            try:
                make_controller(config, m)
            except ValueError:
                table.append({"compliance": c, "certified": False})
                continue
            path = folder / f"c_{len(names)}.npz"
            m.save(path)
            names.append((c, len(table)))
            table.append({"compliance": c, "certified": True})
            items += [(config, "baseline", path, s, 10_000 + len(items) + k) for k, (_, s) in enumerate(starts)]
    if not names:
        raise ValueError("baseline_grid_*: no certified constant admittance on the grid")
    res = map_trials(evaluation_trial, items, ctx.jobs, desc="baseline grid")
    m = len(starts)
    for j, (c, row) in enumerate(names):
        rs = res[j * m:(j + 1) * m]
        table[row].update(success_rate=_score(rs)[0], mean_contact_force_N=-_score(rs)[1])
    best = max(range(len(names)), key=lambda j: _score(res[j * m:(j + 1) * m]))
    return names[best][0], table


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
    model, demos, held, samples = learn(config, ctx.seed, n_demos, n_held, ctx.out_dir / "demos",
                                        lambda fn, items: map_trials(fn, items, ctx.jobs, desc="demonstrations"))
    paths = {"learned": ctx.out_dir / "gmr_model.npz", "baseline": ctx.out_dir / "baseline_model.npz",
             "unverified": ctx.out_dir / "unverified_model.npz", "demonstrator": None}
    model.save(paths["learned"])
    baseline_table = None
    if "baseline" in policies:  # the tuned baseline (config.baseline_compliance only if the grid is empty)
        if config.baseline_grid_lateral and config.baseline_grid_rotational:
            grid = config if not ctx.quick else replace(  # a smoke run: two candidates, one start per group
                config, baseline_grid_lateral=config.baseline_grid_lateral[:2],
                baseline_grid_rotational=config.baseline_grid_rotational[:1])
            c, baseline_table = tune_baseline(grid, ctx, config.baseline_tuning_starts if not ctx.quick else 1)
            config = replace(config, baseline_compliance=c)
    constant_admittance(config.baseline_compliance).save(paths["baseline"])
    # The trials run only certified models: the controller refuses any other (ValueError naming the condition) —
    # except the "unverified" block, which is there to measure what the certificate costs.
    learned_check = make_controller(config, model).report
    base_check = make_controller(config, GmrModel.load(paths["baseline"])).report
    err_v, err_w = heldout_error(model, held)
    held_contact = heldout_errors(model, held, config)
    imit = None
    if config.imitability and n_demos - n_held >= 2:
        X, Y, groups = [], [], []
        for k, d in enumerate([process(dm, window_s=config.smoothing_window_s) for dm in demos[:n_demos - n_held]]):
            W, V = contact_samples(config, [d])
            X.append(W), Y.append(V), groups.append(np.full(len(W), k))
        imit = imitability(np.vstack(X), np.vstack(Y), np.concatenate(groups), n_components=config.n_components,
                           max_train=8000, seed=ctx.seed).as_dict()
    if "unverified" in policies:
        free = fit_gmr(*samples, config.n_components, ctx.seed, reg_covar=config.reg_covar)
        free.save(paths["unverified"])
        free_check = make_controller(config, free, allow_unverified=True).report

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
        "heldout_contact": held_contact,
        "imitability": imit,
        "demonstrations": n_demos, "demonstrations_inserted": int(sum(d.metadata["success"] for d in demos)),
        "heldout_demonstrations": n_held, "trials_per_group": n, "depth_mm": config.depth_mm,
        "groups": {g: _group_summary(rows["learned"][g]) for g in GROUPS},
    }
    if "baseline" in rows:
        summary["baseline"] = {"certified_stable": bool(base_check.stable),
                               "compliance": list(config.baseline_compliance), "grid": baseline_table,
                               "groups": {g: _group_summary(rows["baseline"][g]) for g in GROUPS}}
    if "unverified" in rows:
        e_v, e_w = heldout_error(free, held)
        summary["unverified"] = {"certified_stable": bool(free_check.stable), "failing_conditions": free_check.failing(),
                                 "heldout_error_mm_s": e_v, "heldout_error_deg_s": e_w,
                                 "groups": {g: _group_summary(rows["unverified"][g]) for g in GROUPS}}
    if "demonstrator" in rows:
        summary["demonstrator"] = {"ft_filter_s": config.station.ft.filter_time_constant,
                                   "groups": {g: _group_summary(rows["demonstrator"][g]) for g in GROUPS}}
    _plots(ctx, demos, model, held, rows)
    d = list(GROUPS).index("d")
    replay = _replay(config, ctx, paths["learned"], starts["d"][0], d * n, rows["learned"]["d"][0])
    trials = {p: {g: [{k: v for k, v in r.items() if not isinstance(v, np.ndarray)} for r in rows[p][g]]
                  for g in GROUPS} for p in rows}
    starts_out = {g: [{"offset_mm": (s.offset * 1e3).tolist(), "tilt_deg": np.degrees(s.tilt).tolist()}
                      for s in starts[g]] for g in GROUPS}
    return {"summary": summary, "trials": trials, "starts": starts_out,
            "conditions": {k: {"holds": c.holds, "margin": c.margin} for k, c in learned_check.conditions.items()},
            "replay": replay}


def _replay(config: GmrInsertionConfig, ctx: ScenarioContext, model_path, start, k: int, row: dict) -> dict | None:
    """Records the learned policy's trial ``k`` (``start``) into the replay Meshcat: the rig of
    :func:`diagrams.insertion_rig.evaluation_trial` (its station, F/T noise seed 3000 + k, controller) built with the
    Meshcat and run once more here, beside the evaluation (whose figures it does not touch).  Returns whether it
    reached ``depth_mm`` and its final depth next to the evaluation's (``row``), or None without a replay."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return None
    station = insertion_station(config)
    station = replace(station, ft=replace(station.ft, seed=3000 + k))
    frame_station(meshcat, station, np.multiply(STATION_VIEW, 0.5), above=0.02)
    rig = InsertionRig(station, ("gmr", make_controller(config, GmrModel.load(model_path))), meshcat=meshcat)
    r = rig.run(start, config.gap_mm * 1e-3, config.depth_mm * 1e-3, config.timeout_s)
    depth = float(-r["pose"][-1, 2] * 1e3)
    return {"policy": "learned", "group": "d", "trial": 0, "inserted": bool(r["success"]), "final_depth_mm": depth,
            "evaluation_inserted": bool(row.get("inserted", row["success"])),
            "evaluation_final_depth_mm": row["final_depth_mm"]}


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
