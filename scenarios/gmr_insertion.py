"""Learned compliant insertion (dissertation Sec. 3.4, Table 3.1, Figs. 3.10, 3.11, 3.13, 3.14) on the station.

1. Demonstrations: the scripted, phase-aware expert of :mod:`leafsystems.admittance.demonstrator` inserts the peg from random
   misalignments on the station arm (the demonstration device); each recording is the F/T sensor's wrench (1 kHz, at
   the sensor) and motion-capture twist (960 Hz).  Cached in ``OUT/demos/demo_XX.csv`` (re-used when present).
2. Learning: Sec. 3.2 processing (:func:`leafsystems.admittance.demonstration.process`: Eq. 3.1, synchronisation onto the
   960 Hz clock by linear interpolation, 10 ms moving average; no DTW — the demonstrations start from different
   misalignments, so they do not share one contact sequence to warp onto), the samples in contact (‖f‖ > 0.5 N), a
   stable-by-construction GMR (:func:`fit_learned_admittance`: :func:`leafsystems.admittance.gmr.fit_stable_gmr`, condition
   "dissipation" and the sampled-data small-gain ball, standardised least squares), checked by
   :func:`leafsystems.admittance.gmr.lyapunov_check` including the sampled-data loop (``certified_stable``; the controller
   refuses an uncertified model); held-out prediction error on the last ``heldout`` demonstrations, which
   the fit never sees: mean ‖(v̂_x, v̂_y) − (v_x, v_y)‖ in mm/s over all their samples (ω in deg/s beside it).
   Gains of Theorem 1 (abstract, diagonal, twist order): K_P = K_I = K_d = I; servo stiffness of the sampled-data
   check K_s = diag(800 N·m/rad ×3, 7e5 N/m ×3) (an estimate, see the config).
3. Evaluation: four groups of starts, 20 mm insertion with :class:`leafsystems.admittance.controller.GmrAdmittanceController`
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

from dataclasses import dataclass, replace

import numpy as np

from diagrams.insertion_rig import (InsertionConfig, evaluation_trial, learn, make_controller, sample_start)
from leafsystems.admittance.gmr import GmrModel, constant_admittance, fit_gmr, heldout_error
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = ("Learned compliant insertion (Table 3.1): 50 scripted demonstrations, a certified GMR admittance, "
               "four misalignment groups vs a constant-admittance baseline (Figs. 3.11, 3.13, 3.14).")

GROUPS = {"a": ((0.0, 0.5), 1.0), "b": ((0.5, 1.0), 1.0), "c": ((0.0, 0.5), 3.0), "d": ((0.5, 1.0), 3.0)}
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
            "peak_contact_torque_Nm": float(max(r["peak_contact_torque_Nm"] for r in rows))}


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
    constant_admittance(config.baseline_compliance).save(paths["baseline"])
    # The trials run only certified models: the controller refuses any other (ValueError naming the condition) —
    # except the "unverified" block, which is there to measure what the certificate costs.
    learned_check = make_controller(config, model).report
    base_check = make_controller(config, GmrModel.load(paths["baseline"])).report
    err_v, err_w = heldout_error(model, held)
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
        "demonstrations": n_demos, "demonstrations_inserted": int(sum(d.metadata["success"] for d in demos)),
        "heldout_demonstrations": n_held, "trials_per_group": n, "depth_mm": config.depth_mm,
        "groups": {g: _group_summary(rows["learned"][g]) for g in GROUPS},
    }
    if "baseline" in rows:
        summary["baseline"] = {"certified_stable": bool(base_check.stable),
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
