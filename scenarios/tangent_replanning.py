"""Tangent-space re-planning of a planar rope (dissertation Sec. 7.4, Figs. 7.11, 7.12, 7.15, 7.16), kinematic.

One end of the rope is fixed (vertex 0), the robot holds the other (the grasp vertex).  A training manipulation
(frames t = 1 … T, inextensible by construction) is transferred to randomised test ropes by

* ``spr``: SPR in the Cartesian plane (Sec. 6.3): the training frames warped by T, the grasp path T(q_G^t);
* ``tspr``: T-SPR, SPR on the tangent graphs and the transfer (7.3) (:func:`leafsystems.tangent_space.tspr_transfer`);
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
(the demonstrated goal, e.g. "vertical").  (7.6) copies the training's absolute tangent angles, so with the same
segment count its final shape matches that target by construction; (7.3) carries the test rope's initial tangent
offset through T (a rotated rope turns the whole manipulation with it), so an initially curved test rope stays
curved by the same amount on top of the demonstrated bend.

This is kinematic: the physical rope in Drake comes with the deformable-object work.  Writes ``results.json`` and
one figure per case (``CASE.png``: training, SPR and T-SPR frames of the first test rope).
"""

from dataclasses import dataclass, field

import numpy as np

from leafsystems.spr import SprParams
from leafsystems.tangent_space import (curve_length, integrate_tangents, max_stretch, spr_transfer,
                                       tspr_transfer)
from scenarios._common import ScenarioContext, save_figure, scenario_main

DESCRIPTION = "Rope re-planning by SPR vs T-SPR (kinematic, Figs. 7.11/7.12/7.15/7.16): final-shape error, stretch."

CASES = ("L_to_vertical", "L_to_horizontal", "bend_90")
METHODS = ("spr", "tspr", "tspr_cartesian")


@dataclass
class TangentReplanningConfig:
    segments: int = 20  # the dissertation's rope: 20 links of 2 cm
    train_length: float = 0.4  # m
    frames: int = 4  # t = 1 … 4 as in Fig. 7.13
    test_length_range: list[float] = field(default_factory=lambda: [0.3, 0.5])  # m, uniform
    leg_fraction_range: list[float] = field(default_factory=lambda: [0.2, 0.4])  # first leg of the test L
    curvature_range: list[float] = field(default_factory=lambda: [-3.0, 3.0])  # 1/m, initial arc of the bend test
    shaft_radius: float = 0.03  # m, bend_90
    angle_scale: float = 1.0 / np.pi  # weight of θ in the tangent graph
    overstretch_tolerance: float = 1e-6  # max_stretch above 1 + this counts as overstretching
    trials: int = 50
    quick_trials: int = 3


def _blend(theta0: np.ndarray, theta1: np.ndarray, frames: int) -> np.ndarray:
    """(frames, N) angles moving linearly from theta0 to theta1 (an inextensible motion once integrated)."""
    a = np.linspace(0.0, 1.0, frames)[:, None]
    return (1 - a) * theta0 + a * theta1


def _l_angles(n: int, first_leg: float) -> np.ndarray:
    k = int(round(first_leg * n))
    return np.r_[np.zeros(k), np.full(n - k, np.pi / 2)]


def _bend_angles(s: np.ndarray, length: float, radius: float) -> np.ndarray:
    """Straight, then a quarter circle of the given radius centred on the rope, then straight: 0 → π/2."""
    arc = np.pi / 2 * radius
    s0 = length / 2 - arc / 2
    return np.clip((s - s0) / radius, 0.0, np.pi / 2)


def training_frames(case: str, cfg: TangentReplanningConfig) -> np.ndarray:
    """(T, N+1, 2) training frames of a case, fixed end at the origin."""
    n, L = cfg.segments, cfg.train_length
    d = np.full(n, L / n)
    s = np.cumsum(d) - d / 2
    if case == "L_to_vertical":
        th = _blend(_l_angles(n, 0.5), np.full(n, np.pi / 2), cfg.frames)
    elif case == "L_to_horizontal":
        th = _blend(_l_angles(n, 0.5), np.zeros(n), cfg.frames)
    elif case == "bend_90":
        th = _blend(np.zeros(n), _bend_angles(s, L, cfg.shaft_radius), cfg.frames)
    else:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    return integrate_tangents(np.zeros(2), th, d)


def initial_test_rope(case: str, cfg: TangentReplanningConfig, rng: np.random.Generator | None) -> np.ndarray:
    """(N+1, 2) a test rope's initial shape; ``rng=None`` gives the nominal test (the first trial)."""
    n = cfg.segments
    lo, hi = cfg.test_length_range
    L = (lo + hi) / 2 if rng is None else rng.uniform(lo, hi)
    d = np.full(n, L / n)
    if case in ("L_to_vertical", "L_to_horizontal"):
        f = cfg.leg_fraction_range[0] if rng is None else rng.uniform(*cfg.leg_fraction_range)
        th = _l_angles(n, f)
    else:
        kappa = cfg.curvature_range[1] if rng is None else rng.uniform(*cfg.curvature_range)
        th = kappa * (np.cumsum(d) - d / 2)
    return integrate_tangents(np.zeros(2), th, d)


def _at_fractions(curve: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points of a polyline at arc-length fractions u ∈ [0, 1]."""
    c = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))]
    return np.column_stack([np.interp(u * c[-1], c, curve[:, i]) for i in range(2)])


def final_shape_error(final: np.ndarray, train_final: np.ndarray, test_initial: np.ndarray) -> float:
    """RMS distance (m) to the training's final shape scaled to the test rope and placed at its fixed end."""
    u = np.linspace(0.0, 1.0, 4 * len(test_initial))
    scale = curve_length(test_initial) / curve_length(train_final)
    target = test_initial[0] + scale * (_at_fractions(train_final, u) - train_final[0])
    return float(np.sqrt(np.mean(np.sum((_at_fractions(final, u) - target) ** 2, axis=1))))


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


def run(cfg: TangentReplanningConfig, ctx: ScenarioContext) -> dict:
    n_trials = ctx.trials_or(cfg.trials, cfg.quick_trials)
    rng = np.random.default_rng(ctx.seed)
    summary, per_case = {}, {}
    tol = cfg.overstretch_tolerance
    for case in CASES:
        train = training_frames(case, cfg)
        rows = {m: {"final_shape_error_m": [], "max_stretch": [], "max_length_ratio": []} for m in METHODS}
        for trial in range(n_trials):
            test = initial_test_rope(case, cfg, None if trial == 0 else rng)
            res = evaluate(cfg, train, test)
            if trial == 0:
                _plot(case, train, test, res, ctx)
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
    return {"summary": summary, "per_case": per_case}


def main(argv=None):
    return scenario_main("tangent_replanning", TangentReplanningConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
