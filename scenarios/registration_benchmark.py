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

On the Chui–Rangarajan data (``--chui-dir``, default the folder ``shared/data/chui`` beside the repository's root; its README; the
loader :mod:`leafsystems.registration.chui`), every kind (def, noise, outlier, occlusion, rot) and level of both shapes,
``chui_samples`` samples per file (``--quick``: ``chui_quick_samples``), three methods at their defaults:
``spr`` (``SprParams()``), ``cpd`` (pycpd's ``DeformableRegistration`` at pycpd's defaults, each set normalised as
in Sec. 4.5) and ``bcpd`` (probreg's ``registration_bcpd`` at probreg's defaults, the same normalisation).  Error: the
data README's, mean |T(x1[i]) - y2[i]| over the source rows with ground truth (in the data's units; occlusion: the
rows recovered by :func:`leafsystems.registration.chui.occlusion_rows`, started from every method's T(x1) on y2).
Targets (:func:`_chui_targets`, per shape and kind): ``spr`` ≤ ``cpd`` at every level, ≤ 0.75 × ``cpd`` under
occlusion and ≤ 0.9 × with outliers at the two highest levels, ≤ ``bcpd`` at the majority of levels.  Writes
``chui_KIND.png`` (error against level, one line per method, a panel per shape) and under ``summary``
``chui/SHAPE/KIND/LEVEL`` → per method the mean error and the mean time per registration (ms), and
``chui/SHAPE/KIND/targets``.  ``chui: false`` (config) leaves the CHUI part out.

Writes ``results.json`` (``summary``: ``trials_per_level``, ``SHAPE/FAMILY/LEVEL`` → mean error per method,
``SHAPE/targets`` → the ratios and whether each target is met; beside it the full ``errors``, ``standard_errors``
and ``targets``), ``errors.png`` (error against level per family, Figs. 4.12-4.14), ``gallery_FAMILY.png`` (target,
source and SPR's T(X) per level, Figs. 4.9-4.11) and ``replay.html`` (:func:`_replay`: per family one trial of the
first shape at the family's last level, SPR's and CPD's T(X) growing out of X onto Y).  Measured figures:
``docs/results.md``.
"""

import importlib.util
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leafsystems.registration import chui
from leafsystems.registration.peers import PeerFailure, bcpd_register, cpd_register, pycpd_register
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
    generated: bool = True  # the generated families above (False: only the CHUI data)
    chui: bool = True  # also the Chui–Rangarajan data (--chui-dir)
    # relative paths from the repository's root; default: shared/data/chui beside it (a data folder, not a note)
    chui_dir: str = "../shared/data/chui"  # input data, not in the repository (tests/test_docs.py exempts this file)
    chui_shapes: list[str] = field(default_factory=lambda: list(chui.SHAPES))
    chui_kinds: list[str] = field(default_factory=lambda: list(chui.KINDS))
    chui_levels: list[int] = field(default_factory=list)  # empty: every level of each kind
    chui_samples: int = 60  # every sample of each file
    chui_quick_samples: int = 2
    chui_methods: list[str] = field(default_factory=lambda: list(CHUI_METHODS))  # a subset of CHUI_METHODS


REPO_ROOT = Path(__file__).resolve().parents[1]


def _spr_defaults(x, y):
    return register(x, y, SprParams()).X_warped


CHUI_METHODS = {
    "spr": _spr_defaults,  # SprParams()
    "cpd": pycpd_register,  # pycpd's DeformableRegistration at its defaults, Sec. 4.5 normalisation of each set
    "bcpd": bcpd_register,  # probreg's registration_bcpd at its defaults, the same normalisation
}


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


def chui_dir(config: RegistrationBenchmarkConfig) -> Path:
    """``config.chui_dir``, a relative path taken from the repository's root; ``ValueError`` if it is no folder."""
    d = Path(config.chui_dir).expanduser()
    d = d if d.is_absolute() else (REPO_ROOT / d)
    if not d.is_dir():
        raise ValueError(f"--chui-dir: no folder {d.resolve()} with the Chui–Rangarajan data (fish_def_1.npz, ...); "
                         f"pass --chui-dir DIR, or set chui: false in the config to leave it out")
    return d.resolve()


def _chui_levels(config: RegistrationBenchmarkConfig, kind: str) -> list[int]:
    return [lv for lv in chui.LEVELS[kind] if not config.chui_levels or lv in config.chui_levels]


def _chui_inits(x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """The starts of the occlusion correspondences: the loader's own and every CHUI method's T(x1) on y2."""
    starts = chui._default_inits(x, y)
    for fn in (pycpd_register, bcpd_register):
        try:
            starts.append(fn(x, y))
        except (PeerFailure, ImportError):  # a failed or an uninstalled peer gives no start
            pass
    return starts


def _run_chui_file(job: tuple) -> dict:
    """Every sample of one CHUI file: per method the error (data README) and the time of each registration."""
    from threadpoolctl import threadpool_limits

    directory, shape, kind, level, samples, methods = job
    with threadpool_limits(1):  # every method on one BLAS thread (SPR's own setting), so the times compare
        return _chui_file(directory, shape, kind, level, samples, methods)


def _chui_file(directory, shape, kind, level, samples, methods) -> dict:
    data = chui.load_chui(directory, shape, kind, level, samples, init=_chui_inits)
    out = {m: {"error": [], "time": []} for m in methods}
    out["fit_residual"] = [s.fit_residual for s in data]
    for s in data:
        for m in methods:
            t0 = time.perf_counter()
            try:
                TX = CHUI_METHODS[m](s.x, s.y)
                err = float(np.mean(np.linalg.norm(TX[s.rows] - s.truth, axis=1)))
            except PeerFailure:
                err = math.nan
            out[m]["time"].append(time.perf_counter() - t0)
            out[m]["error"].append(err)
    return out


def _chui_targets(table: dict, methods: list[str]) -> dict:
    """The issue's targets on the CHUI data, per shape and kind (``table[shape][kind][level][method]`` = mean
    error): ``spr`` ≤ ``cpd`` at every level; under occlusion ≤ 0.75 × ``cpd`` and with outliers ≤ 0.9 × at the
    two highest levels; ``spr`` ≤ ``bcpd`` at more than half of the levels."""
    checks = {}
    for shape, kinds in table.items():
        for kind, levels in kinds.items():
            c = {}
            if "spr" in methods and "cpd" in methods:
                ratios = {lv: row["spr"] / row["cpd"] for lv, row in levels.items()}
                c["spr_cpd_ratio"] = ratios
                c["spr_le_cpd_all_levels"] = all(r <= 1.0 for r in ratios.values())
                top = [ratios[lv] for lv in sorted(ratios, key=int)[-2:]]
                bound = {"occlusion": 0.75, "outlier": 0.9}.get(kind)
                if bound is not None and len(ratios) >= len(chui.LEVELS[kind]):
                    c[f"top2_le_{bound}"] = all(r <= bound for r in top)
            if "spr" in methods and "bcpd" in methods:
                wins = [row["spr"] <= row["bcpd"] for row in levels.values() if np.isfinite(row["bcpd"])]
                c["spr_le_bcpd_levels"] = f"{sum(wins)}/{len(levels)}"
                c["spr_le_bcpd_majority"] = sum(wins) > len(levels) / 2
            checks[f"{shape}/{kind}"] = c
    return checks


def _plot_chui(table: dict, kinds: list[str], methods: list[str], ctx: ScenarioContext) -> None:
    """One figure per CHUI kind: mean error against level for each method that ran (``methods``, not the configured
    list: an optional peer that is not installed is left out)."""
    import matplotlib.pyplot as plt

    for kind in kinds:
        shapes = [s for s in table if table[s].get(kind)]
        if not shapes:
            continue
        fig, axes = plt.subplots(1, len(shapes), figsize=(5.5 * len(shapes), 4.2), squeeze=False)
        for ax, shape in zip(axes[0], shapes):
            levels = sorted(table[shape][kind], key=int)
            for m in methods:
                ax.plot([int(lv) for lv in levels], [table[shape][kind][lv][m] for lv in levels], "o-", label=m)
            ax.set_title(f"CHUI {shape}: {kind}")
            ax.set_xlabel(f"{kind} level")
            ax.set_ylabel("mean error |T(x1) - y2| (data units)")
            ax.set_xticks([int(lv) for lv in levels])
            ax.grid(alpha=0.3)
            ax.legend()
        save_figure(fig, ctx, f"chui_{kind}.png")


def run_chui(config: RegistrationBenchmarkConfig, ctx: ScenarioContext) -> dict:
    """The CHUI part of :func:`run`: summary entries, the full per-sample errors and the targets."""
    directory = chui_dir(config)
    bad = [m for m in config.chui_methods if m not in CHUI_METHODS]
    bad += [k for k in config.chui_kinds if k not in chui.KINDS] + [s for s in config.chui_shapes
                                                                   if s not in chui.SHAPES]
    if bad:
        raise ValueError(f"chui_methods / chui_kinds / chui_shapes: unknown {bad}; methods {list(CHUI_METHODS)}, "
                         f"kinds {chui.KINDS}, shapes {chui.SHAPES}")
    methods = list(config.chui_methods)
    if "bcpd" in methods and importlib.util.find_spec("probreg") is None:
        print("registration_benchmark: bcpd left out, probreg is not installed (pip install -e '.[peers]')",
              flush=True)
        methods.remove("bcpd")
    samples = config.chui_quick_samples if ctx.quick else config.chui_samples
    jobs = [(str(directory), shape, kind, lv, samples, methods)
            for shape in config.chui_shapes for kind in config.chui_kinds for lv in _chui_levels(config, kind)]
    results = map_trials(_run_chui_file, jobs, jobs=ctx.jobs, desc="CHUI files")
    table: dict = {s: {k: {} for k in config.chui_kinds} for s in config.chui_shapes}
    summary, full = {"chui_samples_per_file": samples}, {}
    for job, res in zip(jobs, results):
        _, shape, kind, lv, _, methods = job
        table[shape][kind][str(lv)] = {m: float(np.nanmean(res[m]["error"])) for m in methods}
        summary[f"chui/{shape}/{kind}/{lv}"] = {
            m: {"error": round(float(np.nanmean(res[m]["error"])), 5),
                "time_ms": round(1e3 * float(np.mean(res[m]["time"])), 2),
                **({"failures": int(np.sum(np.isnan(res[m]["error"])))} if np.any(np.isnan(res[m]["error"])) else {})}
            for m in methods}
        if kind == "occlusion":
            summary[f"chui/{shape}/{kind}/{lv}"]["rows_fit_residual_median"] = round(
                float(np.median(res["fit_residual"])), 6)
        full[f"{shape}/{kind}/{lv}"] = res
    _plot_chui(table, config.chui_kinds, methods, ctx)
    checks = _chui_targets(table, methods)
    for key, c in checks.items():
        summary[f"chui/{key}/targets"] = {k: ({lv: round(r, 3) for lv, r in v.items()} if isinstance(v, dict) else v)
                                          for k, v in c.items()}
    return {"summary": summary, "chui_errors": full, "chui_targets": checks}


def run(config: RegistrationBenchmarkConfig, ctx: ScenarioContext) -> dict:
    if config.chui:
        chui_dir(config)  # a missing folder fails before the generated families run
    out = run_generated(config, ctx) if config.generated else {"summary": {}}
    if config.chui:
        c = run_chui(config, ctx)
        out["summary"].update(c.pop("summary"))
        out.update(c)
    return out


def run_generated(config: RegistrationBenchmarkConfig, ctx: ScenarioContext) -> dict:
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


def _flags(parser):
    parser.add_argument("--chui-dir", default=None, metavar="DIR",
                        help="folder of the Chui–Rangarajan .npz files (default: the config's chui_dir, "
                             "shared/data/chui beside the repository's root)")

    def apply(config, args):
        if args.chui_dir is not None:
            config.chui_dir = str(Path(args.chui_dir).expanduser().resolve())
        if config.chui:
            chui_dir(config)  # a missing folder is a usage error before anything runs
    return apply


def main(argv=None):
    return scenario_main("registration_benchmark", RegistrationBenchmarkConfig, run, DESCRIPTION, argv,
                         extra_flags=_flags)


if __name__ == "__main__":
    main()
