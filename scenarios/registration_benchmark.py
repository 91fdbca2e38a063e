"""Chapter 4's registration benchmark (Sec. 4.5, Figs. 4.9-4.14): SPR against CPD under deformation, occlusion and
outliers, on CHUI-style 2-D shapes the project generates itself (:mod:`leafsystems.registration.shapes`).

Protocol (one trial = one random target; every method registers the same source X onto the same target Y):

* source X: the fish contour (98 points) or the character-like figure (105 points), unit total variance;
* ground truth X* = ``shapes.deform(X, level)``; deformation family: Y = X*, level 1-5;
* occlusion family: Y = X* (level ``base_deformation``) without the given fraction of its points (one contiguous part);
* outlier family: Y = X* (level ``base_deformation``) plus ratio × N uniform points in its bounding box (+20 %);
* error: mean |T(x_n) - x*_n| divided by the total-variance scale of X* ("unit-variance units"), averaged over trials.

Methods: ``spr`` (``SprParams()``: the source's scale for both sets, an unpenalised translation), ``spr_dissertation``
(μ = 0.1, λ = 3, β = 2, K = 5, τ = 10, the Sec. 4.5 normalisation of each set, no translation, no visibility
prior), ``spr_tau0`` (the defaults without the local term), ``spr_robust`` (the defaults with the EM outlier
weight), ``spr_own`` (the defaults with ``frame="own"``: each set normalised with its own statistics, Sec. 4.5,
with the correspondence-based second pass), ``cpd`` (pycpd 2.0.0, β = 2, λ = 3, μ = 0.1, each set normalised to
zero mean and unit variance as in Sec. 4.5, then mapped back; the reference of every ratio) and ``cpd_source``
(the same CPD with the source's normalisation for both sets: how much of the gain is the frame).

Success measure: the error ratio to ``cpd`` of ``spr`` and ``spr_own`` per shape — at 30 % occlusion ≤ 0.75, at
50 % ≤ 0.6, at every outlier level ≤ 1, at every deformation level ≤ 1.10 — and of ``spr_robust`` at 2×N outliers
≤ 0.7 (:func:`_targets`).

Writes ``results.json`` (``summary``: ``trials_per_level``, ``SHAPE/FAMILY/LEVEL`` → mean error per method,
``SHAPE/targets`` → the ratios and whether each target is met; beside it the full ``errors``, ``standard_errors``
and ``targets``), ``errors.png`` (error against level per family, Figs. 4.12-4.14), ``gallery_FAMILY.png`` (target,
source and SPR's T(X) per level, Figs. 4.9-4.11) and ``replay.html`` (:func:`_replay`: per family one trial of the
first shape at the family's last level, SPR's and CPD's T(X) growing out of X onto Y).  Measured figures:
``docs/results.md``.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from leafsystems.registration.peers import cpd_register
from leafsystems.registration.shapes import make_trial
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main, show_in_turn

DESCRIPTION = "Registration benchmark of Ch. 4: SPR vs CPD (pycpd) under deformation, occlusion and outliers"

FAMILIES = ("deformation", "occlusion", "outliers")
METHODS = {
    "spr": SprParams(),
    "spr_dissertation": SprParams(w=0.1, lam=3.0, beta=2.0, k=5, tau=10.0, frame="own", robust_normalize=False,
                                  gamma=0.0, translation=False),
    "spr_tau0": SprParams(tau=0.0),
    "spr_robust": SprParams(estimate_w=True),
    "spr_own": SprParams(frame="own"),
    "cpd": "own",
    "cpd_source": "source",
}


@dataclass
class RegistrationBenchmarkConfig:
    """Shapes, levels and trial counts (``--trials`` overrides ``trials``; ``--quick`` uses ``quick_trials``)."""

    shapes: list[str] = field(default_factory=lambda: ["fish", "character"])
    deformation_levels: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0, 4.0, 5.0])
    occlusion_levels: list[float] = field(default_factory=lambda: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    outlier_levels: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0, 1.5, 2.0])
    base_deformation: float = 2.0
    trials: int = 100  # CHUI's count per level
    quick_trials: int = 4
    cpd_max_iter: int = 150
    cpd_tol: float = 1e-5
    methods: list[str] = field(default_factory=lambda: list(METHODS))  # a subset of METHODS ("cpd" required)


def _error(TX: np.ndarray, truth: np.ndarray) -> float:
    """Mean point error of T(X) against the true warped source, over the truth's RMS radius (Sec. 4.5 scale)."""
    scale = math.sqrt(np.mean(np.sum((truth - truth.mean(axis=0)) ** 2, axis=1)))
    return float(np.mean(np.linalg.norm(TX - truth, axis=1)) / scale)


def _run_trial(job: tuple) -> dict:
    shape, family, level, base_deformation, seed, cpd_max_iter, cpd_tol, methods = job
    X, Y, truth = make_trial(shape, family, level, base_deformation, seed)
    out = {}
    for name in methods:
        params = METHODS[name]
        if isinstance(params, str):
            TX = cpd_register(X, Y, max_iter=cpd_max_iter, tol=cpd_tol, frame=params)
        else:
            TX = register(X, Y, params).X_warped
        out[name] = _error(TX, truth)
    return out


def _levels(config: RegistrationBenchmarkConfig, family: str) -> list[float]:
    return {"deformation": config.deformation_levels, "occlusion": config.occlusion_levels,
            "outliers": config.outlier_levels}[family]


def _targets(table: dict, methods: list[str]) -> dict:
    """The issue's accuracy targets, checked on each shape for ``spr`` and ``spr_own`` (each one SprParams for
    every family), as ratios to ``cpd``."""
    checks = {}
    for shape, fam in table.items():
        def ratio(family, level, method):
            row = fam[family].get(f"{level:g}")
            return None if row is None else row[method] / row["cpd"]

        checks[shape] = {}
        for m in [m for m in ("spr", "spr_own") if m in methods]:
            r30, r50 = ratio("occlusion", 0.3, m), ratio("occlusion", 0.5, m)
            out_ratios = [v[m] / v["cpd"] for k, v in fam["outliers"].items() if float(k) > 0]
            def_ratios = [v[m] / v["cpd"] for v in fam["deformation"].values()]
            checks[shape].update({
                f"{m}/occlusion_30_ratio": r30, f"{m}/occlusion_30_met": r30 is not None and r30 <= 0.75,
                f"{m}/occlusion_50_ratio": r50, f"{m}/occlusion_50_met": r50 is not None and r50 <= 0.6,
                f"{m}/outliers_max_ratio": max(out_ratios) if out_ratios else None,
                f"{m}/outliers_met": bool(out_ratios) and max(out_ratios) <= 1.0,
                f"{m}/deformation_max_ratio": max(def_ratios) if def_ratios else None,
                f"{m}/deformation_met": bool(def_ratios) and max(def_ratios) <= 1.1,
            })
        r_rob = ratio("outliers", 2.0, "spr_robust") if "spr_robust" in methods else None
        checks[shape].update({"robust_outliers_2N_ratio": r_rob,
                              "robust_outliers_2N_stretch_met": r_rob is not None and r_rob <= 0.7})
    return checks


def _plot_errors(table: dict, config, ctx: ScenarioContext) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(table), 3, figsize=(15, 4 * len(table)), squeeze=False)
    for r, (shape, fam) in enumerate(table.items()):
        for c, family in enumerate(FAMILIES):
            ax = axes[r, c]
            levels = _levels(config, family)
            for name in config.methods:
                ax.plot(levels, [fam[family][f"{lv:g}"][name] for lv in levels], "o-", label=name)
            ax.set_title(f"{shape}: {family}  (Fig. {4.12 + 0.01 * c:.2f})")
            ax.set_xlabel({"deformation": "deformation level", "occlusion": "occluded fraction",
                           "outliers": "outliers / N"}[family])
            ax.set_ylabel("mean error (unit-variance units)")
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    save_figure(fig, ctx, "errors.png")


def _plot_gallery(config, ctx: ScenarioContext) -> None:
    """Figs. 4.9-4.11: target (red), source (grey) and SPR's T(X) (blue) for each level, seed ``ctx.seed``."""
    import matplotlib.pyplot as plt

    for family in FAMILIES:
        levels = _levels(config, family)
        fig, axes = plt.subplots(len(config.shapes), len(levels), figsize=(3 * len(levels), 3 * len(config.shapes)),
                                 squeeze=False)
        for r, shape in enumerate(config.shapes):
            for c, lv in enumerate(levels):
                X, Y, truth = make_trial(shape, family, lv, config.base_deformation, [ctx.seed, 99, r, c])
                TX = register(X, Y, METHODS["spr"]).X_warped
                ax = axes[r, c]
                ax.plot(X[:, 0], X[:, 1], ".", color="0.75", ms=3)
                ax.plot(Y[:, 0], Y[:, 1], "r.", ms=4)
                ax.plot(TX[:, 0], TX[:, 1], "bo", ms=2.5, mfc="none")
                ax.set_title(f"{family} {lv:g}: err {_error(TX, truth):.3f}", fontsize=9)
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
        save_figure(fig, ctx, f"gallery_{family}.png")


REPLAY_SPACING = 4.0  # between the replay's panels, in the shapes' unit-variance units
REPLAY_STEPS = 16  # point sets from X to T(X), one per 1/8 s of the replay


def _replay(config: RegistrationBenchmarkConfig, ctx: ScenarioContext) -> None:
    """Draws into the replay Meshcat, for each family (a row; ``/registration/FAMILY``) one trial of the first shape
    at the family's last level (the gallery's seed), and per method (a column: SPR with ``METHODS["spr"]``, CPD with
    ``METHODS["cpd"]``) the target Y (red), the source X (grey) and the warp as a recorded flip-book: the point sets
    (1 - s) X + s T(X) for s from 0 to 1 (blue, ``…/METHOD/warp/K``), the last one (T(X)) held.  The 2-D sets lie
    at z = 0."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return
    from pydrake.geometry import Rgba
    from pydrake.math import RigidTransform

    from leafsystems.deformable.perception import to_point_cloud

    def cloud(P):
        return to_point_cloud(np.column_stack([P, np.zeros(len(P))]))

    fps, size = 8.0, 0.06
    meshcat.StartRecording(frames_per_second=fps)
    s = np.linspace(0.0, 1.0, REPLAY_STEPS)
    times = (np.arange(REPLAY_STEPS) + 2) / fps  # X alone for the first 2 frames
    for fi, family in enumerate(FAMILIES):
        levels = _levels(config, family)
        li = len(levels) - 1
        X, Y, _ = make_trial(config.shapes[0], family, levels[li], config.base_deformation, [ctx.seed, 99, 0, li])
        warped = {"spr": register(X, Y, METHODS["spr"]).X_warped,
                  "cpd": cpd_register(X, Y, max_iter=config.cpd_max_iter, tol=config.cpd_tol, frame=METHODS["cpd"])}
        for mi, (method, TX) in enumerate(warped.items()):
            base = f"/registration/{family}/{method}"
            meshcat.SetTransform(base, RigidTransform([mi * REPLAY_SPACING, -fi * REPLAY_SPACING, 0.0]))
            meshcat.SetObject(f"{base}/target_Y", cloud(Y), size, Rgba(0.9, 0.1, 0.1, 1.0))
            meshcat.SetObject(f"{base}/source_X", cloud(X), 0.6 * size, Rgba(0.6, 0.6, 0.6, 1.0))
            paths = [f"{base}/warp/{k:02d}" for k in range(REPLAY_STEPS)]
            for path, sk in zip(paths, s):
                meshcat.SetObject(path, cloud((1 - sk) * X + sk * TX), size, Rgba(0.1, 0.3, 1.0, 1.0))
            show_in_turn(meshcat, paths, times)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    meshcat.SetProperty("/Axes", "visible", False)
    centre = [REPLAY_SPACING / 2, -REPLAY_SPACING * (len(FAMILIES) - 1) / 2 - 0.3, 0.0]  # the near row is larger
    frame_camera(meshcat, centre, (0.0, -1.5, 7.5))


def run(config: RegistrationBenchmarkConfig, ctx: ScenarioContext) -> dict:
    for s in config.shapes:
        if s not in ("fish", "character"):
            raise ValueError(f"shapes: unknown shape {s!r} (use 'fish' or 'character')")
    bad = [m for m in config.methods if m not in METHODS]
    if bad or "cpd" not in config.methods:
        raise ValueError(f"methods: {bad or config.methods} invalid; choose from {list(METHODS)}, including 'cpd'")
    n_trials = ctx.trials_or(config.trials, config.quick_trials)
    jobs, keys = [], []
    for si, shape in enumerate(config.shapes):
        for fi, family in enumerate(FAMILIES):
            for li, lv in enumerate(_levels(config, family)):
                for t in range(n_trials):
                    jobs.append((shape, family, float(lv), config.base_deformation, [ctx.seed, si, fi, li, t],
                                 config.cpd_max_iter, config.cpd_tol, list(config.methods)))
                    keys.append((shape, family, f"{lv:g}"))
    results = map_trials(_run_trial, jobs, jobs=ctx.jobs, desc="registrations")
    table: dict = {s: {f: {} for f in FAMILIES} for s in config.shapes}
    sem: dict = {s: {f: {} for f in FAMILIES} for s in config.shapes}
    for key in dict.fromkeys(keys):
        errs = [res for k, res in zip(keys, results) if k == key]
        shape, family, lv = key
        table[shape][family][lv] = {m: float(np.mean([e[m] for e in errs])) for m in config.methods}
        sem[shape][family][lv] = {m: float(np.std([e[m] for e in errs]) / math.sqrt(len(errs)))
                                  for m in config.methods}
    _plot_errors(table, config, ctx)
    _plot_gallery(config, ctx)
    _replay(config, ctx)
    checks = _targets(table, config.methods)
    summary = {"trials_per_level": n_trials}
    for shape in config.shapes:
        for family in FAMILIES:
            for lv, row in table[shape][family].items():
                summary[f"{shape}/{family}/{lv}"] = {m: round(v, 4) for m, v in row.items()}
        summary[f"{shape}/targets"] = {k: (round(v, 3) if isinstance(v, float) else v)
                                       for k, v in checks[shape].items()}
    return {"summary": summary, "errors": table, "standard_errors": sem, "targets": checks}


def main(argv=None):
    return scenario_main("registration_benchmark", RegistrationBenchmarkConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
