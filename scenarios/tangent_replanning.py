"""Tangent-space re-planning of a planar rope (dissertation Sec. 7.4, Figs. 7.11, 7.12, 7.15, 7.16), kinematic.

One end of the rope is fixed (vertex 0), the robot holds the other (the grasp vertex).  A training manipulation
(frames t = 1 … T, inextensible by construction) is transferred to randomised test ropes by

* ``spr``: SPR in the Cartesian plane (Sec. 6.3): the training frames warped by T, the grasp path T(q_G^t);
* ``tspr``: T-SPR, SPR on the tangent graphs and the transfer (7.3)
  (:func:`leafsystems.replanning.tangent_space.tspr_transfer`);
* ``tspr_cartesian``: T-SPR with the Cartesian correspondence (7.6).

Cases: ``L_to_vertical`` (Fig. 7.11: an L with equal legs straightened upward; the test L has unequal legs and another
length), ``L_to_horizontal`` (Figs. 7.12/7.15: the same L laid out horizontally), ``bend_90`` (Fig. 7.16: a straight
rope bent 90° around a shaft; the test rope starts curved).  Per method and case:

* ``final_shape_error_m``: RMS distance, at equal arc-length fractions, between the final test shape (for SPR the
  shape it warps the training rope into, T(q^T)) and the training's final shape scaled to the test rope's length
  and placed at its fixed end;
* ``max_stretch``: max_t |p_G^t - p_0| / ℓ_G, ℓ_G the test rope's length between the fixed end and the grasp; above 1
  the grasp path *must* overstretch the rope, whatever the rope does in between;
* ``max_length_ratio``: the longest frame of the transferred rope over its initial length (1 for T-SPR, Theorem 5).

The test ropes are not rotated against training, and the target is the training's final shape in the world frame
(the demonstrated goal, e.g. "vertical"); how (7.3) and (7.6) differ against that target:
``docs/derivations/tangent_space.md``.  Success measure: T-SPR (both variants) never overstretches
(``max_stretch`` ≤ 1 + ``overstretch_tolerance`` in every trial, ``summary.tspr_never_overstretches``).

This is kinematic; the physical rope in Drake is :mod:`scenarios.rope_tspr`.  Writes ``results.json`` (``summary``:
per case and method ``median_final_shape_error_m``, ``max_stretch``, ``overstretch_rate``, ``max_length_ratio``;
``tspr_never_overstretches``), one figure per case (``CASE.png``: training, SPR and T-SPR frames of the first
test rope) and ``replay.html`` (:func:`replay`: the same frames as ropes stepping through t = 1 … T).
"""

from dataclasses import dataclass

import numpy as np

from leafsystems.registration.params import SprParams
from leafsystems.replanning.tangent_space import (curve_length, final_shape_error, max_stretch, spr_transfer,
                                                  tspr_transfer)
from models.rope_cases import CASES, RopeCaseConfig, initial_test_rope, training_frames
from scenarios._common import ScenarioContext, frame_camera, save_figure, scenario_main, show_in_turn

DESCRIPTION = "Rope re-planning by SPR vs T-SPR (kinematic, Figs. 7.11/7.12/7.15/7.16): final-shape error, stretch."

METHODS = ("spr", "tspr", "tspr_cartesian")


@dataclass
class TangentReplanningConfig(RopeCaseConfig):
    overstretch_tolerance: float = 1e-6  # max_stretch above 1 + this counts as overstretching
    trials: int = 50
    quick_trials: int = 3


def evaluate(cfg: TangentReplanningConfig, train: np.ndarray, test: np.ndarray) -> dict:
    """All three methods on one test rope: per method the figures of the module docstring and the frames."""
    grasp = cfg.segments  # the free end
    params = SprParams()
    L0 = curve_length(test)
    out = {}
    frames, j_G, path, _ = spr_transfer(train, test, grasp, params)
    out["spr"] = dict(frames=frames, path=path, grasp=j_G)
    for method, kind in (("tspr", "tangent"), ("tspr_cartesian", "cartesian")):
        tr = tspr_transfer(train, test, grasp, method=kind, params=params, angle_scale=cfg.angle_scale)
        out[method] = dict(frames=tr.curves, path=tr.grasp_path, grasp=tr.grasp_vertex)
    for m in METHODS:
        r = out[m]
        ell = curve_length(test[: r["grasp"] + 1])
        r["final_shape_error_m"] = final_shape_error(r["frames"][-1], train[-1], test)
        r["max_stretch"] = max_stretch(r["path"], test[0], ell)
        r["max_length_ratio"] = float(curve_length(r["frames"]).max() / L0)
    return out


def _plot(case, train, test, res, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4), sharex=True, sharey=True)
    panels = [("training", None, train, train[:, -1]),
              ("test by SPR", "spr", res["spr"]["frames"], res["spr"]["path"]),
              ("test by T-SPR (7.3)", "tspr", res["tspr"]["frames"], res["tspr"]["path"])]
    for ax, (title, m, frames, path) in zip(axes, panels):
        for t, f in enumerate(frames):
            ax.plot(f[:, 0], f[:, 1], "r-", alpha=0.25 + 0.75 * t / max(1, len(frames) - 1), lw=2)
        ax.plot(path[:, 0], path[:, 1], "g.-", lw=1.5, label="grasp path")
        if m is None:
            ax.set_title(title)
        else:
            ax.plot(test[:, 0], test[:, 1], "k:", lw=1, label="test rope, t = 1")
            ax.set_title(f"{title}\nshape err {res[m]['final_shape_error_m'] * 1e3:.1f} mm, "
                         f"stretch {res[m]['max_stretch']:.3f}")
        ax.plot(0, 0, "ko")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[1].legend(loc="best", fontsize=8)
    fig.suptitle(case, y=1.06)
    save_figure(fig, ctx, f"{case}.png")


REPLAY_SPACING = 0.8  # m between the replay's panels
REPLAY_FRAME_S = 1.0  # s each frame is shown


def replay(ctx: ScenarioContext, first: dict) -> None:
    """Records, per case (a row, ``/tangent/CASE``; ``first[case] = (train, test, res)`` of the first test rope) and
    panel (a column: ``training``, ``spr``, ``tspr``), the rope frames t = 1 … T as lines at z = 0 that show in turn
    (``…/PANEL/rope/T``), ``REPLAY_FRAME_S`` each, over the static grasp path (green), the test rope at t = 1 (grey,
    SPR and T-SPR panels) and the fixed end (a black sphere)."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform

    def line(P):
        return np.column_stack([P, np.zeros(len(P))]).T

    meshcat.StartRecording(frames_per_second=4.0)
    for ci, (case, (train, test, res)) in enumerate(first.items()):
        panels = {"training": (train, train[:, -1]), "spr": (res["spr"]["frames"], res["spr"]["path"]),
                  "tspr": (res["tspr"]["frames"], res["tspr"]["path"])}
        for pi, (panel, (frames, path)) in enumerate(panels.items()):
            base = f"/tangent/{case}/{panel}"
            meshcat.SetTransform(base, RigidTransform([pi * REPLAY_SPACING, -ci * REPLAY_SPACING, 0.0]))
            meshcat.SetObject(f"{base}/fixed_end", Sphere(0.01), Rgba(0.0, 0.0, 0.0, 1.0))
            meshcat.SetLine(f"{base}/grasp_path", line(path), 2.0, Rgba(0.1, 0.6, 0.2, 1.0))
            if panel != "training":
                meshcat.SetLine(f"{base}/test_rope", line(test), 1.0, Rgba(0.5, 0.5, 0.5, 1.0))
            paths = [f"{base}/rope/{t:02d}" for t in range(len(frames))]
            for p, f in zip(paths, frames):
                meshcat.SetLine(p, line(f), 3.0, Rgba(0.85, 0.1, 0.1, 1.0))
            show_in_turn(meshcat, paths, REPLAY_FRAME_S * np.arange(len(frames)))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    meshcat.SetProperty("/Axes", "visible", False)
    frame_camera(meshcat, [REPLAY_SPACING, -REPLAY_SPACING * (len(first) - 1) / 2 + 0.15, 0.0], (0.0, -0.5, 1.5))


def run(cfg: TangentReplanningConfig, ctx: ScenarioContext) -> dict:
    n_trials = ctx.trials_or(cfg.trials, cfg.quick_trials)
    rng = np.random.default_rng(ctx.seed)
    summary, per_case, first = {}, {}, {}
    tol = cfg.overstretch_tolerance
    for case in CASES:
        train = training_frames(case, cfg)
        rows = {m: {"final_shape_error_m": [], "max_stretch": [], "max_length_ratio": []} for m in METHODS}
        for trial in range(n_trials):
            test = initial_test_rope(case, cfg, None if trial == 0 else rng)
            res = evaluate(cfg, train, test)
            if trial == 0:
                _plot(case, train, test, res, ctx)
                first[case] = (train, test, res)
            for m in METHODS:
                for k in rows[m]:
                    rows[m][k].append(res[m][k])
        per_case[case] = rows
        for m in METHODS:
            err = np.array(rows[m]["final_shape_error_m"])
            st = np.array(rows[m]["max_stretch"])
            summary[f"{case}.{m}.median_final_shape_error_m"] = float(np.median(err))
            summary[f"{case}.{m}.max_stretch"] = float(st.max())
            summary[f"{case}.{m}.overstretch_rate"] = float(np.mean(st > 1 + tol))
            summary[f"{case}.{m}.max_length_ratio"] = float(np.max(rows[m]["max_length_ratio"]))
    summary["tspr_never_overstretches"] = bool(all(
        summary[f"{c}.{m}.overstretch_rate"] == 0.0 for c in CASES for m in ("tspr", "tspr_cartesian")))
    summary["trials"] = n_trials
    replay(ctx, first)
    return {"summary": summary, "per_case": per_case}


def main(argv=None):
    return scenario_main("tangent_replanning", TangentReplanningConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
