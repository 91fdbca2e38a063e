"""SPR-warped vs T-SPR paths on a physical rope (dissertation Sec. 7.4, Figs. 7.15, 7.16): one arm, one end fixed.

The kinematic transfer of :mod:`scenarios.tangent_replanning` executed in Drake: a training manipulation of the
40 cm rope (frames t = 1 … T, vertex 0 fixed, the free end grasped) is transferred to a randomised test rope
(length 0.3–0.5 m, twenty links of length/20; an L with other legs, or an initially curved rope) by

* ``spr``: SPR in the Cartesian plane (Sec. 6.3): the grasp path is the warped training path T(q_G^t);
* ``tspr``: T-SPR (:func:`leafsystems.replanning.tangent_space.tspr_transfer`, Eqs. 7.3-7.5): the grasp path of the
  test rope's own inextensible frames.

The physical test rope lies on the table with link 0's start held by the end driver (a 2e4 N/m fixed end); one
gripper arm grasps the last link (weld constraint), drags it along the path *on the table* (no lift: a lifted end
would itself stretch the rope by lift²/2ℓ) and releases it.  The plant steps at 1 ms (the grasp weld's stiffness
grows as 1/dt², see :mod:`diagrams.rope_station`); the task is known (no camera: the transfer needs only the test
rope's initial shape, as in the dissertation).  Measured per trial: the peak link tension (every plant step, outside
the 0.5 s switch-on transient of the grasp weld, reported separately), a break (tension above the rope's
``tension_limit``, 20 N: the run stops there), and the final-shape error (RMS,
:func:`leafsystems.replanning.tangent_space.final_shape_error`, the final true rope against the training's final
shape scaled to the test rope).  Success measure, the dissertation's claim: SPR overstretches and breaks the rope in
the winding task; T-SPR never does (``summary.tspr_never_breaks``).

The training/test frames live in a local plane (vertex 0 at the origin, the rope along local +x); the world places
them at ``anchor_xy`` turned by ``plane_deg`` about z, inside the arm's reach (the orientation tried first put the
end out of reach: ``docs/notes/replanning.md``).  There is no physical shaft here: the winding path of ``bend_90``
goes around where the shaft would be (a test rope that starts curved would cut through a shaft fixed for the
training rope).

Writes ``results.json`` (``summary``: per case and method ``break_rate``, ``median_peak_tension_N``,
``median_final_shape_error_m``, ``max_stretch``; ``tspr_never_breaks``), ``CASE.png`` (paths and final ropes of the
first trial) and ``replay.html`` (the first trial, the camera on the table).  Measured figures: ``docs/results.md``;
what they show: ``docs/notes/replanning.md``.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from diagrams.rope_cell import ArmMotion, RopeCell, RopeCellConfig, gripper_pose
from diagrams.rope_station import RopeStationConfig, rope_station_arms
from leafsystems.deformable.spr_settings import rope_spr_params
from leafsystems.deformable.task_planner import DualArmTrajectory
from leafsystems.replanning.tangent_space import final_shape_error, max_stretch, spr_transfer, tspr_transfer
from models.rope_cases import RopeCaseConfig, initial_test_rope, training_frames
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = "Physical rope, one arm, one end fixed: SPR-warped vs T-SPR grasp paths (Figs. 7.15/7.16): breaks."

CASES = ("L_to_horizontal", "bend_90")
METHODS = ("spr", "tspr")


def _world_default() -> RopeStationConfig:
    # 1 ms: the grasp weld's stiffness ~ m/dt² must let an overstretch of ~1 cm reach the break limit
    # (docs/drake_facts.md)
    return RopeStationConfig(station=rope_station_arms(1e-3, arms=1), bending_stiffness=0.005, fixed_end=True,
                             table_xy=[0.65, 0.0], table_size=[0.8, 0.8])


@dataclass
class RopeTsprConfig:
    world: RopeStationConfig = field(default_factory=_world_default)
    transfer: RopeCaseConfig = field(default_factory=lambda: RopeCaseConfig(frames=9))
    cases: list[str] = field(default_factory=lambda: list(CASES))
    trials: int = 6  # per case (each runs both methods)
    quick_trials: int = 1
    anchor_xy: list[float] = field(default_factory=lambda: [0.33, 0.0])  # world position of the fixed end, m
    plane_deg: float = 0.0  # the local +x axis turned by this about world z
    path_speed: float = 0.05  # m/s along the grasp path
    cell: RopeCellConfig = field(default_factory=RopeCellConfig)  # its world is replaced per trial


def to_world(P: np.ndarray, cfg: RopeTsprConfig) -> np.ndarray:
    """Local plane points (..., 2) → world x-y (..., 2)."""
    a = np.radians(cfg.plane_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.asarray(P) @ R.T + np.asarray(cfg.anchor_xy, float)


def to_local(P: np.ndarray, cfg: RopeTsprConfig) -> np.ndarray:
    a = np.radians(cfg.plane_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (np.asarray(P) - np.asarray(cfg.anchor_xy, float)) @ R


def grasp_motion(frames: np.ndarray, cfg: RopeTsprConfig) -> ArmMotion:
    """The last link's centre and heading over the frames (T, N+1, 2), in the world."""
    W = to_world(frames, cfg)
    centre = 0.5 * (W[:, -1] + W[:, -2])
    d = W[:, -1] - W[:, -2]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return ArmMotion(centre, heading, lift=False)


def _trajectory(motion: ArmMotion, cfg: RopeTsprConfig, z_grasp: float) -> DualArmTrajectory:
    """The step convention of :mod:`diagrams.rope_cell` for one arm, the path at ``path_speed``."""
    m = cfg.cell
    seg = np.linalg.norm(np.diff(motion.path, axis=0), axis=1)
    t_move = np.r_[0.0, np.cumsum(np.maximum(seg / cfg.path_speed, 0.2))]
    times = np.r_[0.0, 0.7, 1.2, 1.2 + t_move[1:], 1.6 + t_move[-1], 2.2 + t_move[-1]]
    p, h = motion.path, motion.heading
    X = [gripper_pose([*p[0], z_grasp + m.approach_height], h[0]), gripper_pose([*p[0], z_grasp], h[0])]
    X += [gripper_pose([*q, z_grasp], a) for q, a in zip(p, h)]
    X += [gripper_pose([*p[-1], z_grasp], h[-1]), gripper_pose([*p[-1], z_grasp + m.approach_height], h[-1])]
    X = np.array(X)
    return DualArmTrajectory(times, X, X)  # one arm: the cell uses the left entry


def run_trial(args) -> dict:
    case, cfg, seed, k, meshcat = args
    rng = np.random.default_rng([seed, CASES.index(case), k])
    tcfg = cfg.transfer
    train = training_frames(case, tcfg)
    test = initial_test_rope(case, tcfg, None if k == 0 else rng)
    n = tcfg.segments
    grasp = n
    length = float(np.sum(np.linalg.norm(np.diff(test, axis=0), axis=1)))
    params = rope_spr_params()  # the registrations' settings pinned (SprParams' defaults may change)
    spr_frames, _, spr_path, _ = spr_transfer(train, test, grasp, params)
    tr = tspr_transfer(train, test, grasp, angle_scale=tcfg.angle_scale, params=params)
    paths = {"spr": spr_frames, "tspr": tr.curves}
    world_cfg = replace(cfg.world, n_links=n, link_length=length / n, fixed_end_xy=list(to_world(test[0], cfg)))
    mcfg = replace(cfg.cell, world=world_cfg)
    out = {"length_m": length, "test": test, "train_final": train[-1]}
    for method in METHODS:
        cell = RopeCell(mcfg, "rope_tspr", meshcat if method == "tspr" else None, observe=False, rest=False)
        d = np.diff(to_world(test, cfg), axis=0)
        cell.reset(to_world(test[0], cfg), np.arctan2(d[:, 1], d[:, 0]))
        motion = grasp_motion(paths[method], cfg)
        if meshcat is not None and method == "tspr":
            cell.station.GetSubsystemByName("meshcat_visualizer").StartRecording()
        res = cell.execute(_trajectory(motion, cfg, cell.z_grasp))
        if meshcat is not None and method == "tspr":
            viz = cell.station.GetSubsystemByName("meshcat_visualizer")
            viz.StopRecording()
            viz.PublishRecording()
        start, end = cell.world.rope.link_ends(cell.plant, cell.pc)
        final = to_local(np.vstack([start[:1], end])[:, :2], cfg)
        out[method] = dict(
            broken=cell.broken, collided=cell.collided, collision_peak_N=cell.collision_peak,
            peak_tension_N=cell.peak_tension, grasp_peak_tension_N=cell.grasp_peak,
            final_shape_error_m=final_shape_error(final, train[-1], test),
            max_stretch=max_stretch(to_local(motion.path, cfg), test[0], length - 0.5 * length / n),
            grasped=res["grasped"], path=paths[method][:, -1], final=final)
    return dict(case=case, trial=k, **out)


def _plot(case: str, r: dict, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True, sharey=True)
    for ax, m in zip(axes, METHODS):
        res = r[m]
        ax.plot(*r["test"].T, "k:", label="test rope, start")
        ax.plot(*res["path"].T, "g.-", label="grasp path")
        ax.plot(*res["final"].T, "r-", lw=2, label="final rope (true)")
        ax.plot(0, 0, "ko")
        ax.set_title(f"{m}: peak tension {res['peak_tension_N']:.1f} N{' BROKE' if res['broken'] else ''}\n"
                     f"final-shape error {1e3 * res['final_shape_error_m']:.1f} mm, stretch {res['max_stretch']:.3f}")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x local (m)")
    axes[0].set_ylabel("y local (m)")
    axes[0].legend(fontsize=8)
    fig.suptitle(case, y=1.04)
    save_figure(fig, ctx, f"{case}.png")


def run(cfg: RopeTsprConfig, ctx: ScenarioContext) -> dict:
    for c in cfg.cases:
        if c not in CASES:
            raise ValueError(f"cases: unknown case {c!r}, expected some of {CASES}")
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    meshcat = ctx.recording_meshcat() if ctx.jobs <= 1 else None
    if ctx.jobs > 1:
        ctx.meshcat = None
    frame_camera(meshcat, [*cfg.world.table_xy, cfg.world.table_height], (0.25, -0.9, 0.7))  # the arm, the table
    items = [(c, cfg, ctx.seed, k, meshcat if (c == cfg.cases[0] and k == 0) else None)
             for c in cfg.cases for k in range(n)]
    rows = map_trials(run_trial, items, ctx.jobs, desc="trials")
    summary, per_case = {}, {}
    for c in cfg.cases:
        rc = [r for r in rows if r["case"] == c]
        _plot(c, rc[0], ctx)
        for m in METHODS:
            summary[f"{c}.{m}.break_rate"] = float(np.mean([r[m]["broken"] for r in rc]))
            summary[f"{c}.{m}.collision_rate"] = float(np.mean([r[m]["collided"] for r in rc]))
            summary[f"{c}.{m}.median_peak_tension_N"] = float(np.median([r[m]["peak_tension_N"] for r in rc]))
            summary[f"{c}.{m}.median_final_shape_error_m"] = float(np.median(
                [r[m]["final_shape_error_m"] for r in rc]))
            summary[f"{c}.{m}.max_stretch"] = float(max(r[m]["max_stretch"] for r in rc))
        per_case[c] = [{"trial": r["trial"], "length_m": r["length_m"],
                        **{m: {k: v for k, v in r[m].items() if k not in ("path", "final")} for m in METHODS}}
                       for r in rc]
    summary["tspr_never_breaks"] = bool(all(summary[f"{c}.tspr.break_rate"] == 0.0 for c in cfg.cases))
    summary["trials"] = n
    summary["tension_limit_N"] = cfg.world.tension_limit
    return {"summary": summary, "per_case": per_case}


def main(argv=None):
    return scenario_main("rope_tspr", RopeTsprConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
