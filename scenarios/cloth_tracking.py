"""Cloth tracking (Fig. 6.10, issue #17): a T-shirt folded in eight steps by two hands, seen by a depth camera from
above, its mesh nodes tracked by SPR with the virtual sheet's physics refinement.

``python -m scenarios.cloth_tracking`` (common flags; ``--quick``: the first step only).

The rig (:mod:`diagrams.cloth_rig`): a child's T-shirt (:class:`models.cloth.TShirtSpec`, 173 nodes at 4 cm, 0.16 kg)
simulated as a mass-spring sheet (:mod:`leafsystems.deformable.sheet`: stretch springs, table with Coulomb friction,
self-collision, so that a fold's layers rest on each other), folded by two hands (:func:`diagrams.cloth_rig.
default_fold_steps`: both sleeves in, both sides in, the bottom half up, then the bottom half, the right side and the
left side unfolded again), and a depth camera 1.2 m above the table (640 × 480) that renders the sheet and the hands
(z-buffer); the hands and forearms hide the cloth under them, the top layer hides the layers under it.

Each frame (10 Hz) the cloth's pixels are back-projected, voxel down-sampled (1 cm) and cut to 200 points
(:func:`leafsystems.deformable.cloth_observer.downsample_cloud`).  Observers, all started from the first cloud
(:func:`leafsystems.deformable.cloth_observer.first_cloth_estimate`, the flat template placed on it), none told the
truth:

* ``spr``: SPR on the sheet refined once (633 points), the virtual sheet (the simulated shirt's own model, K_P 10 N/m,
  K_D 0.02 N·s/m) stepped under the tracking force of Eq. (6.1) on the nodes the camera sees (the estimate rendered
  from the camera; nodes under a layer are left to the physics); it is told nothing about the hands (a person
  folding);
* ``spr_gripper``: the same, also told each hand's pinch point and when it closes and opens (as a robot knows its own
  gripper's commanded pose): the nodes of its estimate that such a pinch takes (:func:`leafsystems.deformable.
  cloth_observer.grasped_nodes`) move with the hand, and the hands hide the nodes under them;
* ``spr_plain``: frame-to-frame SPR alone (no physics);
* ``hold``: the first estimate kept (doing nothing), the baseline every observer must beat.

Error: per frame the mean over the 173 nodes of |x̃_n − x_n| (m) against the simulated nodes, averaged over the
frames.  The shirt is mirror-symmetric, so its first cloud cannot tell the left sleeve from the right: the first
estimate's labelling is matched to the truth's once, at the first frame (the better of the two), and kept.

Success measure (``summary.targets_met``): the mean error of ``spr`` and of ``spr_gripper`` each ≤ 20 mm over the eight
steps, one registration of 200 points ≤ 20 ms (``spr``'s median over the frames, one BLAS thread), and the ``hold``
baseline above 20 mm.  Writes ``results.json``, ``tracking_error.png`` (error against time, per observer, the steps
shaded), ``configurations.png`` (the end of every step: cloud, truth, the ``spr_gripper`` estimate) and ``replay.html`` (the
truth and the ``spr_gripper`` estimate at the end of each step, in turn).  Measured figures: ``docs/results.md``.
"""


import time
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from diagrams.cloth_rig import FoldScript, hand_spheres, simulate_folding
from leafsystems.deformable.cloth_observer import (
    ClothObserverParams,
    cloth_observer_step,
    downsample_cloud,
    first_cloth_estimate,
    update_holds,
)
from leafsystems.deformable.observer import ObserverState
from leafsystems.deformable.perception import CameraConfig
from leafsystems.deformable.sheet import SheetParams, neighbour_pairs
from models.cloth import TShirtSpec
from scenarios._common import (
    ScenarioContext,
    frame_camera,
    save_figure,
    scenario_main,
    show_in_turn,
)

DESCRIPTION = "Cloth tracking (Fig. 6.10): a T-shirt folded in eight steps, tracked by SPR with the sheet's physics"

OBSERVERS = ("spr", "spr_gripper", "spr_plain", "hold")


@dataclass
class ClothTrackingConfig:
    """The experiment: the shirt, the hands' script, the simulated sheet, the observer, the camera (m, world) and
    the resolution (pixels) at which the observer renders its estimate to tell seen nodes from hidden ones;
    ``quick_duration`` (s) cuts the run under ``--quick``; ``error_bound_mm`` the target."""

    shirt: TShirtSpec = field(default_factory=TShirtSpec)
    script: FoldScript = field(default_factory=FoldScript)
    sheet: SheetParams = field(default_factory=SheetParams)
    observer: ClothObserverParams = field(default_factory=ClothObserverParams)
    camera_position: list[float] = field(default_factory=lambda: [0.05, 0.0, 1.2])
    visibility_resolution: list[int] = field(default_factory=lambda: [160, 120])
    quick_duration: float = 4.2
    error_bound_mm: float = 20.0


def mirror_permutation(mesh) -> np.ndarray:
    """(N,) node index of each node's mirror image across the shirt's centre line (grid column i ↦ i_min + i_max −
    i)."""
    g = mesh.grid
    key = {tuple(r): k for k, r in enumerate(g.tolist())}
    s = g[:, 0].max() + g[:, 0].min()
    return np.array([key[(s - i, j)] for i, j in g.tolist()])


def track(name: str, clouds: list, run, params: ClothObserverParams, X0: np.ndarray, sigma2: float,
          camera: CameraConfig | None) -> dict:
    """Runs observer ``name`` over the frames; returns its estimates (F, N, 3), healthy flags and timings (ms)."""
    mesh = run.mesh
    exclude = neighbour_pairs(mesh)
    if name == "hold":
        return {"X": np.repeat(X0[None], len(clouds), axis=0), "healthy": np.ones(len(clouds), bool),
                "registration_ms": [], "step_ms": []}
    p = replace(params, refine=False) if name == "spr_plain" else params
    st = ObserverState(X0.copy(), np.zeros_like(X0), sigma2)
    holding = [None, None]
    X, healthy, reg, step = [], [], [], []
    for k, Y in enumerate(tqdm(clouds, desc=name, leave=False)):
        held, occluders = None, None
        if name == "spr_gripper":
            holding, held = update_holds(holding, st.X, run.hands_start[k], run.hands[k], [run.layer[k]] * 2,
                                         run.grasp_radius)
            hands = run.hands_start[k][np.all(np.isfinite(run.hands_start[k]), axis=1)]
            occluders = hand_spheres(hands, run.hand_radius) if len(hands) else None
        t0 = time.perf_counter()
        st, info = cloth_observer_step(st, Y, mesh, p, exclude, held=held,
                                       camera=camera if name in ("spr", "spr_gripper") else None, occluders=occluders)
        step.append(1e3 * (time.perf_counter() - t0))
        reg.append(info.registration_ms)
        X.append(st.X)
        healthy.append(info.healthy)
    return {"X": np.asarray(X), "healthy": np.asarray(healthy), "registration_ms": reg, "step_ms": step}


def run(cfg: ClothTrackingConfig, ctx: ScenarioContext) -> dict:
    cfg.observer.validate()
    cfg.sheet.validate()
    camera = CameraConfig(position=list(cfg.camera_position))
    w, h = cfg.visibility_resolution
    vis_camera = CameraConfig(position=list(cfg.camera_position), width=int(w), height=int(h),
                              fov_y_deg=camera.fov_y_deg)
    end = min(cfg.quick_duration, cfg.script.total_time()) if ctx.quick else cfg.script.total_time()
    bar = tqdm(total=int(round(end / cfg.observer.period)), desc="folding", leave=False)
    t0 = time.perf_counter()
    sim = simulate_folding(cfg.script, cfg.shirt, cfg.sheet, camera, cfg.observer.period,
                           cfg.quick_duration if ctx.quick else None, progress=lambda k, n: bar.update(1))
    bar.close()
    sim_s = time.perf_counter() - t0
    truth = sim.truth
    F = len(truth)
    with threadpool_limits(1, "blas"):
        clouds = [downsample_cloud(P, cfg.observer, np.random.default_rng([ctx.seed, k]))
                  for k, P in enumerate(sim.raw)]
        X0, sigma2 = first_cloth_estimate(clouds[0], sim.mesh, cfg.observer)
        mirror = mirror_permutation(sim.mesh)
        if np.linalg.norm(X0[mirror] - truth[0], axis=1).mean() < np.linalg.norm(X0 - truth[0], axis=1).mean():
            X0 = X0[mirror]  # the labelling of the mirror-symmetric shirt, matched once (module docstring)
        results = {name: track(name, clouds, sim, cfg.observer, X0, sigma2, vis_camera) for name in OBSERVERS}
    err = {name: np.linalg.norm(r["X"] - truth, axis=2).mean(axis=1) for name, r in results.items()}  # (F,) m
    steps = sim.step
    per_step = {name: [round(1e3 * float(e[steps == i].mean()), 1) if np.any(steps == i) else None
                       for i in range(len(sim.step_names))] for name, e in err.items()}
    mean_mm = {name: round(1e3 * float(e.mean()), 2) for name, e in err.items()}
    reg_ms = float(np.median(results["spr"]["registration_ms"]))
    step_ms = float(np.median(results["spr"]["step_ms"]))
    points = [len(c) for c in clouds]
    _plots(ctx, sim, err, results["spr_gripper"]["X"], clouds)
    _replay(ctx, sim, results["spr_gripper"]["X"])
    summary = {
        "mean_node_error_mm": mean_mm,
        "max_node_error_mm": {name: round(1e3 * float(e.max()), 1) for name, e in err.items()},
        "per_step_error_mm": {name: dict(zip(sim.step_names, per_step[name])) for name in ("spr", "spr_gripper")},
        "first_estimate_error_mm": round(1e3 * float(err["spr"][0]), 1) if F else None,
        "registration_ms": round(reg_ms, 2),
        "observer_step_ms": round(step_ms, 2),
        "cloud_points_median": float(np.median(points)),
        "frames": F,
        "unhealthy_frames_spr": int((~results["spr"]["healthy"]).sum()),
        "targets_met": {
            "spr_error_le_bound": mean_mm["spr"] <= cfg.error_bound_mm,
            "spr_gripper_error_le_bound": mean_mm["spr_gripper"] <= cfg.error_bound_mm,
            "registration_200_le_20ms": reg_ms <= 20.0,
            "hold_baseline_above_bound": mean_mm["hold"] > cfg.error_bound_mm,
        },
    }
    return {
        "summary": summary,
        "per_step_error_mm": per_step,
        "error_mm_per_frame": {name: np.round(1e3 * e, 2).tolist() for name, e in err.items()},
        "simulation": {"frames": F, "duration_s": round(F * sim.period, 2), "wall_s": round(sim_s, 1),
                       "nodes": sim.mesh.n, "max_strain": round(sim.max_strain, 3),
                       "raw_points_median": float(np.median([len(r) for r in sim.raw])), "steps": sim.step_names},
    }


def _step_ends(sim) -> list[int]:
    """Frame 0 and the last frame of every step the run reached."""
    return [0] + [int(np.nonzero(sim.step == i)[0][-1]) for i in range(len(sim.step_names)) if np.any(sim.step == i)]


def _plots(ctx: ScenarioContext, sim, err: dict, X_est: np.ndarray, clouds: list) -> None:
    """tracking_error.png (every observer) and configurations.png (``X_est``, the ``spr_gripper`` estimates)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(sim.truth)) * sim.period
    fig, ax = plt.subplots(figsize=(10, 4))
    for i, name in enumerate(sim.step_names):
        on = sim.step == i
        if on.any():
            ax.axvspan(t[on][0], t[on][-1] + sim.period, color="0.92" if i % 2 else "0.85", lw=0)
            ax.text(t[on].mean(), 0.97, name, transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=7,
                    rotation=90)
    for name, e in err.items():
        ax.plot(t, 1e3 * e, label=f"{name} (mean {1e3 * e.mean():.1f} mm)")
    ax.axhline(20.0, color="k", ls=":", lw=1, label="target 20 mm")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("mean node error (mm)")
    ax.legend(fontsize=8, loc="upper left")
    save_figure(fig, ctx, "tracking_error.png")
    frames = _step_ends(sim)
    cols = 3
    rows = int(np.ceil(len(frames) / cols))
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    for a, k in zip(axs.ravel(), frames):
        T, X, Y = sim.truth[k], X_est[k], clouds[k]
        a.plot(Y[:, 0], Y[:, 1], ".", color="0.6", ms=3, label="cloud")
        a.scatter(T[:, 0], T[:, 1], s=6, c="tab:green", label="truth")
        a.scatter(X[:, 0], X[:, 1], s=6, c="tab:red", label="spr_gripper")
        title = "start" if k == 0 else sim.step_names[sim.step[k]]
        a.set_title(f"{title}: {1e3 * np.linalg.norm(X - T, axis=1).mean():.0f} mm", fontsize=9)
        a.set_aspect("equal")
        a.set_xlim(-0.45, 0.45)
        a.set_ylim(-0.35, 0.35)
    for a in axs.ravel()[len(frames):]:
        a.axis("off")
    axs[0, 0].legend(fontsize=7, loc="lower left")
    save_figure(fig, ctx, "configurations.png")


def _replay(ctx: ScenarioContext, sim, X_est: np.ndarray) -> None:
    """replay.html: the truth (green) and the ``spr_gripper`` estimate (red) at the start and the end of each step."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform

    from leafsystems.deformable.perception import to_point_cloud

    meshcat.SetObject("/cloth/table", Box(1.2, 1.0, 0.02), Rgba(0.6, 0.5, 0.4, 1.0))
    meshcat.SetTransform("/cloth/table", RigidTransform([0.0, 0.0, -0.01]))
    ends = _step_ends(sim)
    for n, k in enumerate(ends):
        for what, P, rgba in (("truth", sim.truth[k], Rgba(0.1, 0.7, 0.2, 1.0)), ("estimate", X_est[k],
                                                                                 Rgba(0.9, 0.1, 0.1, 1.0))):
            meshcat.SetObject(f"/cloth/{what}_{n}", to_point_cloud(P + [0.0, 0.0, 0.002]), 0.012, rgba)
    meshcat.StartRecording(set_visualizations_while_recording=False)
    for what in ("truth", "estimate"):
        show_in_turn(meshcat, [f"/cloth/{what}_{n}" for n in range(len(ends))], [float(n) for n in range(len(ends))])
    meshcat.StopRecording()
    meshcat.PublishRecording()
    frame_camera(meshcat, [0.0, 0.0, 0.0], [0.0, -0.9, 0.9])


def main(argv=None):
    return scenario_main("cloth_tracking", ClothTrackingConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
