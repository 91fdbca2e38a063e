"""Rope manipulation to a sketched shape (dissertation Sec. 6.3, Figs. 6.17-6.18).

The rope cell of :mod:`diagrams.rope_cell` (two FANUC arms with parallel-jaw grippers, a 40 cm rope of twenty 2 cm
links on a table, the overhead depth camera and the SPR observer).  The target is a curve the user draws: a list of
2-D points (``sketch_points`` in a YAML config), a built-in sketch (``sketches``: names of
:data:`leafsystems.deformable.shape_planner.BUILTIN_SKETCHES`) or, by default, a random smooth curve per trial
(:func:`~leafsystems.deformable.shape_planner.random_sketch`).  The rope starts straight (randomly shifted, turned
and bent a little, as in ``rope_manipulation``).

Per trial (:mod:`leafsystems.deformable.shape_planner`): the sketch is resampled to the rope's nodes and its key
nodes found from the curvature (ends, inflection points, apexes of long arcs).  Then, until the error stops
improving: observe (the observer's estimate X; the skill never reads the simulator), place the target on X (best
planar rigid fit), carry the key node farthest from its target there with the arm on its side
(:func:`~leafsystems.deformable.shape_planner.plan_move`; with ``pin`` the other arm pins a key node beyond it), and
observe again.  Once every key node is within
``pin_tolerance`` of its target the moves go to the worst of all nodes.  The loop stops after ``patience`` steps
without an improvement of ``min_improvement`` in the estimated error, or after ``max_steps`` (``quick_max_steps``
with ``--quick``).

Evaluation (the simulator's truth): the final true link centres against the target placed on them by the same rigid
fit, mean node distance; success = at most ``success_distance`` and no break (a link tension above the rope's limit
at any time, the grasps' switch-on included).  Baseline: doing nothing, the straight start against the same target.

Writes ``results.json`` (``summary.{success_rate, mean_error_m, do_nothing.*, steps_mean, ...}``; per trial the
steps), ``sketches.png`` (start, target and final rope of the first trials) and ``replay.html`` (the first trial).
Measured figures: ``docs/results.md``.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from diagrams.rope_cell import ArmMotion, RopeCell, RopeCellConfig, step_trajectory
from leafsystems.deformable.task_planner import DualArmTrajectory
from leafsystems.deformable.shape_planner import (BUILTIN_SKETCHES, inflection_nodes, place_target, plan_move,
                                                  random_sketch, shape_error, sketch_targets)
from models.rope_shapes import heading_at, unwrap_to
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = ("Rope to a sketched shape (Figs. 6.17/6.18): key nodes from curvature, two arms, the observer's "
               "feedback, re-planned until the error stops improving; against doing nothing.")


@dataclass
class RopeSketchConfig(RopeCellConfig):
    """The rope cell's configuration (:class:`diagrams.rope_cell.RopeCellConfig`) and the trials'."""

    trials: int = 10
    quick_trials: int = 1
    sketches: list[str] = field(default_factory=lambda: ["random"])  # cycled over the trials
    sketch_points: list[list[float]] | None = None  # a user's sketch (K, 2); overrides ``sketches``
    random_max_turn: float = 10.0  # rad per unit length of a random sketch (random_sketch's max_turn_per_length)
    # a random sketch is redrawn until a straight rope is this far from it (mean node distance after the rigid fit):
    # a nearly straight sketch is no task (doing nothing must fail the success bound clearly)
    min_departure: float = 0.03
    start_xy: list[float] = field(default_factory=lambda: [0.55, 0.0])  # link 0 of the straight start (m)
    shift: float = 0.02  # m, uniform ± per axis
    heading_deg: float = 6.0  # uniform ±
    bend_std: float = 0.02  # rad per joint
    success_distance: float = 0.015  # m, mean node distance to the placed target
    pin_tolerance: float = 0.008  # m: a key node this close to its target counts as placed (and may pin)
    min_pin_gap: int = 5  # nodes between the carried and the pinned node (the grippers clear each other)
    # the goal within reach_slack · (rope length between carried and pinned node) of the pin: the welded ends fix
    # both links' headings, and a bent rope between them needs more length than the chord
    reach_slack: float = 0.7
    # the carrying arm is the one whose base is nearer to the carried node and its goal (plan_move's arm_xy); off:
    # by node index (first half left), which sent an arm 1 m across the table and its elbow into it
    reach_aware_arm: bool = True
    # the other arm pins a node during a move; off: with both ends of the moved stretch welded the rope was pulled
    # taut to a break, where a single carried node drags its neighbours along (measured: docs/notes/deformable.md)
    pin: bool = False
    max_turn_deg: float = 45.0  # the carried link's heading turns toward the target's by at most this per move
    max_steps: int = 14
    quick_max_steps: int = 4
    patience: int = 3
    min_improvement: float = 0.001  # m
    path_speed: float = 0.08  # m/s of a carried link
    lift: float = 0.008  # m, a carried link's height above the table
    rest: bool = True  # the arms leave the camera's view before every observation


def _sketch(cfg: RopeSketchConfig, k: int, rng: np.random.Generator, N: int, L: float) -> tuple[str, np.ndarray]:
    if cfg.sketch_points is not None:
        return "user", np.asarray(cfg.sketch_points, float)
    name = cfg.sketches[k % len(cfg.sketches)]
    if name != "random":
        return name, BUILTIN_SKETCHES[name]
    straight = np.c_[np.arange(N) * L, np.zeros(N)]
    for _ in range(100):
        sketch = random_sketch(rng, max_turn_per_length=cfg.random_max_turn)
        G = sketch_targets(sketch, N, L)
        if shape_error(straight, place_target(G, straight)) >= cfg.min_departure:
            break
    return "random", sketch


def move_trajectory(move, X: np.ndarray, G: np.ndarray, cell: RopeCell, cfg: RopeSketchConfig):
    """The dual-arm step of a :class:`~leafsystems.deformable.shape_planner.Move`: the carried link's centre from its
    estimate to its goal (7 samples), its heading turned from the estimate's toward the target's (by at most
    ``max_turn_deg``).  With a pin: on a spiral about the pinned node (distance and bearing interpolated: a straight
    line would push the rope between into a buckle and pull it taut again), the other arm pinning its node where the
    estimate has it; without (``move.pin`` None): on a straight line, the other arm staying where it is."""
    c = move.carry
    h0 = heading_at(X, c)
    turn = np.radians(cfg.max_turn_deg)
    h1 = h0 + float(np.clip(unwrap_to(heading_at(G, c), h0) - h0, -turn, turn))
    s = np.linspace(0.0, 1.0, 7)
    p = move.pin
    if p is None:
        path = (1 - s)[:, None] * X[c, :2] + s[:, None] * move.goal
    else:
        d0, d1 = X[c, :2] - X[p, :2], move.goal - X[p, :2]
        r0, r1 = np.hypot(*d0), np.hypot(*d1)
        b0 = np.arctan2(d0[1], d0[0])
        b1 = unwrap_to(np.arctan2(d1[1], d1[0]), b0)
        r, b = (1 - s) * r0 + s * r1, (1 - s) * b0 + s * b1
        path = X[p, :2] + np.c_[r * np.cos(b), r * np.sin(b)]
    carry = ArmMotion(path, (1 - s) * h0 + s * h1)
    if p is None:
        traj = step_trajectory([carry, carry], cell.z_grasp, cfg.approach_height, cfg.lift, cfg.path_speed)
        idle = cell.world.arms[1 - move.carry_arm]
        X_idle = np.tile(cell.world.tcp[idle].CalcPoseInWorld(cell.pc).GetAsMatrix4(), (len(traj.times), 1, 1))
        return DualArmTrajectory(traj.times, *((traj.X_left, X_idle) if move.carry_arm == 0 else
                                               (X_idle, traj.X_right)))
    pin = ArmMotion(np.tile(X[p, :2], (2, 1)), np.full(2, heading_at(X, p)), lift=False)
    motions = [carry, pin] if move.carry_arm == 0 else [pin, carry]
    return step_trajectory(motions, cell.z_grasp, cfg.approach_height, cfg.lift, cfg.path_speed)


def run_trial(args) -> dict:
    """One sketch: builds its cell, runs the loop of the module docstring, evaluates against the truth."""
    k, cfg, seed, meshcat, max_steps = args
    t_wall = time.perf_counter()
    rng = np.random.default_rng([seed, k])
    cell = RopeCell(cfg, "sketch", meshcat, rest=cfg.rest)
    spec = cell.world.rope.spec
    L, N = spec.link_length, spec.n_links
    name, sketch = _sketch(cfg, k, rng, N, L)
    G = sketch_targets(sketch, N, L)
    keys = inflection_nodes(G)
    dpsi = np.radians(rng.uniform(-cfg.heading_deg, cfg.heading_deg))
    head = dpsi + np.r_[0.0, np.cumsum(rng.normal(0.0, cfg.bend_std, N - 1))]
    p0 = np.asarray(cfg.start_xy, float) + rng.uniform(-cfg.shift, cfg.shift, 2)
    rec = meshcat is not None
    if rec:
        cell.station.GetSubsystemByName("meshcat_visualizer").StartRecording()
    cell.reset(p0, head)
    start = cell.truth()
    steps, best, stall, refine = [], np.inf, 0, False
    bases = cell.arm_bases_xy() if cfg.reach_aware_arm else None
    for _ in range(max_steps):
        X = cell.observe()
        Gp = place_target(G, X)
        err = shape_error(X, Gp)
        if err < best - cfg.min_improvement:
            best, stall = err, 0
        else:
            stall += 1
            if stall >= cfg.patience:
                break
        move = plan_move(X, Gp, np.arange(N) if refine else keys, cfg.pin_tolerance, cfg.min_pin_gap, L,
                         cfg.reach_slack, pin=cfg.pin, arm_xy=bases)
        if move is None and not refine:
            refine = True
            move = plan_move(X, Gp, np.arange(N), cfg.pin_tolerance, cfg.min_pin_gap, L,
                             cfg.reach_slack, pin=cfg.pin, arm_xy=bases)
        if move is None:
            break
        out = cell.execute(move_trajectory(move, X, Gp, cell, cfg))
        steps.append(dict(carry=move.carry, pin=move.pin, arm=move.carry_arm, node_error_m=move.error,
                          goal_distance_m=float(np.linalg.norm(move.goal - X[move.carry, :2])),
                          goal_xy=[float(v) for v in move.goal],
                          estimated_error_m=err, refine=refine, grasped=out["grasped"], broken=cell.broken,
                          collided=cell.collided, peak_tension_N=cell.peak_tension,
                          grasp_peak_tension_N=cell.grasp_peak))
        if cell.stopped:
            break
    final = cell.truth()
    if rec:
        viz = cell.station.GetSubsystemByName("meshcat_visualizer")
        viz.StopRecording()
        viz.PublishRecording()
    broken = bool(cell.broken or cell.grasp_peak > spec.tension_limit)  # a grasp's switch-on transient counts too
    target = place_target(G, final)
    error = shape_error(final, target)
    baseline = shape_error(start, place_target(G, start))
    est = cell.estimate()
    return dict(trial=k, sketch=name,
                success=bool(error <= cfg.success_distance and not broken and not cell.collided),
                error_m=error, do_nothing_error_m=baseline, broken=broken, collided=cell.collided,
                collision_peak_N=cell.collision_peak, collision_pair=cell.collision_pair,
                peak_tension_N=max(cell.peak_tension, cell.grasp_peak),
                estimate_error_m=float(np.mean(np.linalg.norm(est - final, axis=1))),
                estimated_final_error_m=shape_error(est, place_target(G, est)), key_nodes=keys.tolist(),
                steps=steps, n_steps=len(steps), start=start, final=final, target=target,
                wall_s=time.perf_counter() - t_wall, sim_s=cell.root.get_time())


def _plot(trials: list, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = trials[:6]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.4 * len(shown), 3.6), squeeze=False)
    for ax, tr in zip(axes[0], shown):
        ax.plot(*tr["start"][:, :2].T, ":", color="0.5", label="start")
        ax.plot(*tr["target"].T, "g-", lw=3, alpha=0.5, label="sketch (placed)")
        ax.plot(*tr["target"][tr["key_nodes"]].T, "go", ms=4)
        ax.plot(*tr["final"][:, :2].T, ".-", color="tab:blue" if tr["success"] else "tab:red", label="final")
        ax.set_title(f"{tr['sketch']} #{tr['trial']}: {1e3 * tr['error_m']:.1f} mm ({tr['n_steps']} steps)\n"
                     f"do nothing {1e3 * tr['do_nothing_error_m']:.0f} mm", fontsize=8)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    save_figure(fig, ctx, "sketches.png")


def run(cfg: RopeSketchConfig, ctx: ScenarioContext) -> dict:
    for s in cfg.sketches:
        if s != "random" and s not in BUILTIN_SKETCHES:
            raise ValueError(f"sketches: unknown sketch {s!r}, expected 'random' or one of {sorted(BUILTIN_SKETCHES)}")
    if cfg.sketch_points is not None:
        sketch_targets(cfg.sketch_points, 3, 0.02)  # ValueError naming 'sketch' for a bad user sketch
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    meshcat = ctx.recording_meshcat()
    frame_camera(meshcat, [*cfg.world.table_xy, cfg.world.table_height], (0.0, -1.1, 0.8))
    steps = cfg.quick_max_steps if ctx.quick else cfg.max_steps
    items = [(k, cfg, ctx.seed, meshcat if k == 0 and ctx.jobs == 1 else None, steps) for k in range(n)]
    if ctx.jobs > 1:
        ctx.meshcat = None
    trials = map_trials(run_trial, items, ctx.jobs, desc="sketches")
    _plot(trials, ctx)
    err = np.array([t["error_m"] for t in trials])
    base = np.array([t["do_nothing_error_m"] for t in trials])
    summary = {
        "success_rate": float(np.mean([t["success"] for t in trials])),
        "trials": len(trials),
        "mean_error_m": float(err.mean()),
        "max_error_m": float(err.max()),
        "do_nothing": {"mean_error_m": float(base.mean()), "min_error_m": float(base.min()),
                       "success_rate": float(np.mean(base <= cfg.success_distance))},
        "breaks": int(sum(t["broken"] for t in trials)),
        "collisions": int(sum(t["collided"] for t in trials)),
        "max_collision_force_N": float(max(t["collision_peak_N"] for t in trials)),
        "steps_mean": float(np.mean([t["n_steps"] for t in trials])),
        "median_estimate_error_m": float(np.median([t["estimate_error_m"] for t in trials])),
        "max_peak_tension_N": float(max(t["peak_tension_N"] for t in trials)),
        "success_distance_m": cfg.success_distance,
        "wall_s_per_trial": float(np.mean([t["wall_s"] for t in trials])),
        "rtf": float(sum(t["sim_s"] for t in trials) / sum(t["wall_s"] for t in trials)),
    }
    return {"summary": summary,
            "trials": [{k: v for k, v in t.items() if k not in ("start", "final", "target")} for t in trials]}


def main(argv=None):
    return scenario_main("rope_sketch", RopeSketchConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
