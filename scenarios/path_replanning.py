"""Path re-planning by analogy on the 6-DOF FANUC (dissertation Sec. 7.2, Figs. 7.4-7.6).

Scene A: four bars frame a window in front of the robot; the peg's TCP must pass through it to a target
``target_depth`` beyond, pointing along the window's normal.  Test scenes (B, C and ``trials`` randomised ones) move
the window and target around the robot's base (azimuth φ), shift, turn and tilt them and reshape the window
slightly.  The start configuration q_0 is the same in every scene; the goal q_f is solved by collision-aware IK
of the target pose, seeded by A's goal (problem set-up, timed for neither method).

Planner (:class:`leafsystems.replanning.planner.PathPlanner`): ``KinematicTrajectoryOptimization`` with
``MinimumDistanceLowerBoundConstraint`` at sampled path points, SNOPT (optimality tolerance 1e-3).  Per test scene:

* ``linear``: one solve from the straight joint-space line q_0 → q_f;
* ``linear_near``: the same with the warped solve's reduced constraint set (below), to show how much of the speedup
  that solver device alone gives;
* ``two_stage``: solve without the collision constraints from the line, then with them from that path;
* ``warped``: A's path warped into the test scene, then one solve from it, with φ ≥ d_min imposed only at the samples
  where the guess comes within ``near_margin`` of the bars (``PathPlanner.plan``: every sample is checked at the
  solution, and if one is violated the full problem is solved from the guess; all timed).  The warp registers the
  scenes' point sets by SPR (:func:`leafsystems.registration.spr.register`), takes the **similarity part** of the registration
  (the Umeyama fit of X → T(X), scale · rotation + translation, :func:`similarity_registration`), carries A's TCP
  pose at its closest approach to the bars through it by (7.1)-(7.2), solves that one pose by IK and moves A's path
  near the window by the resulting joint-space correction; A's free-space prefix becomes the straight joint line
  from q_0, re-timed (:func:`window_warp_guess`).  The scene point sets constrain the space the path sweeps: bar
  surfaces *and* the window's inside and the approach corridor to the target.

Which part carries the path: the similarity part (``warp_field = "similarity"``, default) or the full non-rigid field
(``"full"``); why the similarity part: ``docs/notes/replanning.md``.  The robot's start does not move with the scene,
so the warped path's free-space prefix is re-planned as a straight joint-space line.

Success = the solver's success **and** no penetration anywhere along the path (dense check, joint steps ≤ 5 mrad).
What a cell would execute (``executed``, every scene): :meth:`PathPlanner.plan_verified` from the warped guess, falling
back to the linear one, else a hold at q_0 — never an unverified path; each executed path is checked densely once
more (``executed.unverified``, ``executed.nan``: both expected 0).  Solver faults (``planner.solve_failure_rate``, 0 by
default; then no draw is made): that fraction of the test scenes' solves report failure
(:class:`leafsystems.replanning.planner.PathPlanner`, seeded per scene; scene A's training path is planned without
them, before the trials); ``summary.faults`` counts the injected failures and ``survived``, the scenes whose executed
path is verified or the hold (``scenarios/path_replanning_solver_failure.yaml``: 10 %).

``median_speedup`` = linear solve time / (registration + IK + warped solve time) over scenes both solve;
``median_speedup_solve_only`` leaves out registration and IK.  Writes ``results.json``, ``scenes.png`` (TCP paths of
A, B, C, Figs. 7.4-7.6) and ``replay.html`` (A, B, C with both paths).
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import BsplineBasis, RigidTransform
from pydrake.trajectories import BsplineTrajectory

from diagrams.planning_world import BoxObstacle, make_planning_world
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register
from leafsystems.replanning.planner import PathPlanner, PlannerConfig, dense_min_distance, linear_guess, solve_ik
from leafsystems.replanning.warm_start import closest_approach, free_prefix, similarity_registration, window_warp_guess
from leafsystems.replanning.warping import check_homeomorphism
from models.window_scene import WindowScene
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = "Path re-planning on the FANUC (Sec. 7.2): KTO from linear vs SPR-warped initialisation."


@dataclass
class PathReplanningConfig:
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    q_start_deg: list[float] = field(default_factory=lambda: [-80.0, 0.0, 0.0, 0.0, -60.0, 0.0])
    q_goal_seed_deg: list[float] = field(default_factory=lambda: [0.0, 15.5663, -14.2043, 0.0, -60.2367, 0.0])
    scene_a: WindowScene = field(default_factory=WindowScene)
    # B: the window turned toward the start (linear initialisation gets stuck), C: turned away (it solves, slowly).
    scene_b: WindowScene = field(default_factory=lambda: WindowScene(azimuth=np.radians(-30.0), yaw=np.radians(8.0),
                                                                     centre=[0.52, 0.0, 0.48], height=0.30))
    scene_c: WindowScene = field(default_factory=lambda: WindowScene(azimuth=np.radians(40.0), yaw=np.radians(-10.0),
                                                                     width=0.30, target_offset=[0.03, -0.02]))
    # Randomised test scenes: uniform in ±range around scene A (azimuth over the whole interval).
    azimuth_range_deg: list[float] = field(default_factory=lambda: [-45.0, 45.0])
    shift_range: float = 0.05  # m, each axis of the window centre
    yaw_range_deg: float = 15.0
    tilt_range_deg: float = 10.0
    roll_range_deg: float = 10.0
    size_range: float = 0.02  # m, opening width and height
    target_range: float = 0.01  # m, target depth and in-plane offset
    goal_min_distance: float = 0.015  # m, clearance of the goal IK
    blend_clearance: float = 0.10  # m, A's path is "free" (replaced by a straight line) while this far from bars
    guess_samples: int = 30  # samples of A's path fitted into the warped guess (one IK, at the window)
    near_margin: float = 0.06  # m (= influence_distance), warped solve: φ ≥ d_min only where the guess is this close
    point_spacing: float = 0.05  # m, registered bar points (0.03: 126 points, SPR 8.6 ms; 0.05: 86, 4.3 ms)
    spr: SprParams = field(default_factory=SprParams)
    warp_field: str = "similarity"  # the part of the registration that carries the path: "similarity" or "full"
    trials: int = 50
    quick_trials: int = 4


# ------------------------------------------------------------------------------------------------------------------
# Scenes


def random_scene(cfg: PathReplanningConfig, rng: np.random.Generator) -> WindowScene:
    A = cfg.scene_a
    u = lambda r: rng.uniform(-r, r)  # noqa: E731
    return dataclasses.replace(
        A, azimuth=np.radians(rng.uniform(*cfg.azimuth_range_deg)),
        centre=list(np.asarray(A.centre) + rng.uniform(-cfg.shift_range, cfg.shift_range, 3)),
        yaw=A.yaw + np.radians(u(cfg.yaw_range_deg)), tilt=A.tilt + np.radians(u(cfg.tilt_range_deg)),
        roll=A.roll + np.radians(u(cfg.roll_range_deg)), width=A.width + u(cfg.size_range),
        height=A.height + u(cfg.size_range), target_depth=A.target_depth + u(cfg.target_range),
        target_offset=list(np.asarray(A.target_offset) + rng.uniform(-cfg.target_range, cfg.target_range, 2)))


def _goal(world, scene: WindowScene, cfg: PathReplanningConfig):
    """Collision-aware IK of the target pose, seeded by ``q_goal_seed_deg`` with joint 1 turned toward the window."""
    seed = np.radians(cfg.q_goal_seed_deg)
    seed[0] += scene.azimuth + scene.yaw
    return solve_ik(world, scene.X_WTarget(), seed, min_distance=cfg.goal_min_distance, free_axis_rotation=True)


def _result_row(r) -> dict:
    return {"success": r.success, "solver_success": r.solver_success, "solve_time_s": r.solve_time,
            "dense_min_distance_m": r.dense_min_distance, "status": r.solver_status}


def solve_scene_a(cfg: PathReplanningConfig):
    """A's path, the training path: from the linear initialisation, else by the two-stage recipe.

    Returns (PlanResult, method name).  Raises ``RuntimeError`` if neither gives a densely collision-free path.
    """
    world = make_planning_world(cfg.scene_a.bars())
    qf, ok = _goal(world, cfg.scene_a, cfg)
    if not ok:
        raise RuntimeError("scene A: goal IK failed")
    q0 = np.radians(cfg.q_start_deg)
    # the training path is planned before the trials, without the injected solver faults
    planner = PathPlanner(world, dataclasses.replace(cfg.planner, solve_failure_rate=0.0))
    lin = linear_guess(q0, qf, cfg.planner)
    res = planner.plan(q0, qf, lin)
    if res.success:
        return res, "linear"
    res = planner.plan(q0, qf, planner.plan(q0, qf, lin, collision=False, check=False).trajectory)
    if res.success:
        return res, "two_stage"
    raise RuntimeError(f"scene A: no collision-free path (dense min distance {res.dense_min_distance:.3f} m)")


def _bspline(control_points: np.ndarray, duration: float, pc: PlannerConfig):
    basis = BsplineBasis(pc.order, pc.control_points, initial_parameter_value=0.0, final_parameter_value=duration)
    return BsplineTrajectory(basis, [c[:, None] for c in control_points])


def _control_points(traj) -> np.ndarray:
    return np.array([c.ravel() for c in traj.control_points()])


def plan_scene(cfg: PathReplanningConfig, scene: WindowScene, a_traj, s_free: float,
               s_window: float, fault_key=()) -> tuple[dict, dict]:
    """Linear, two-stage and warped initialisations in one test scene, and the path a cell would execute: (row of
    figures, the PlanResults).  ``fault_key`` seeds the injected solver failures (:class:`PathPlanner`)."""
    pc = cfg.planner
    world = make_planning_world(scene.bars())
    qf, ok = _goal(world, scene, cfg)
    q0 = np.radians(cfg.q_start_deg)
    row = {"goal_ik": ok}
    if not ok:
        return row, {}
    planner = PathPlanner(world, pc, fault_key)
    lin = linear_guess(q0, qf, pc)
    plans = {"linear": planner.plan(q0, qf, lin),
             "linear_near": planner.plan(q0, qf, lin, near_margin=cfg.near_margin)}
    stage1 = planner.plan(q0, qf, lin, collision=False, check=False)
    plans["two_stage"] = planner.plan(q0, qf, stage1.trajectory)
    # Warp: register A → this scene, take the similarity part, carry A's path through it, then solve.
    X_pts, Y_pts = cfg.scene_a.points(cfg.point_spacing), scene.points(cfg.point_spacing)
    t0 = time.process_time()
    reg = register(X_pts, Y_pts, cfg.spr)
    sim = similarity_registration(reg, X_pts)
    t_reg = time.process_time() - t0
    t0 = time.process_time()
    field_ = sim if cfg.warp_field == "similarity" else reg
    guess, window_ik_ok = window_warp_guess(field_, world, a_traj, q0, qf, s_free, s_window,
                                            planner.velocity_limits, pc, cfg.guess_samples)
    # A similarity (s R, s > 0) is a homeomorphism everywhere; the full field is checked along A's TCP path.
    homeomorphism_ok = True if cfg.warp_field == "similarity" else bool(
        check_homeomorphism(reg, tcp_path(world, a_traj, cfg.guess_samples)).ok)
    t_ik = time.process_time() - t0
    plans["warped"] = planner.plan(q0, qf, guess, near_margin=cfg.near_margin)
    plans["warped_guess"] = guess
    executed = planner.plan_verified(q0, qf, [("warped", guess, {"near_margin": cfg.near_margin}),
                                              ("linear", lin, {})])
    plans["executed"] = executed
    for key in ("linear", "linear_near", "two_stage", "warped"):
        row[key] = _result_row(plans[key])
    row["executed"] = _executed_row(world, executed, q0, qf, pc)
    row["two_stage"]["solve_time_s"] += stage1.solve_time
    target_a, target = cfg.scene_a.X_WTarget()[:3, 3], scene.X_WTarget()[:3, 3]
    row["warped"].update({
        "registration_s": t_reg, "ik_s": t_ik, "total_s": t_reg + t_ik + plans["warped"].solve_time,
        "window_ik_ok": bool(window_ik_ok), "homeomorphism_ok": homeomorphism_ok,
        "target_error_similarity_m": float(np.linalg.norm(sim.transform(target_a[None])[0] - target)),
        "target_error_full_m": float(np.linalg.norm(reg.transform(target_a[None])[0] - target)),
    })
    return row, plans


def _executed_row(world, v, q0: np.ndarray, qf: np.ndarray, pc: PlannerConfig) -> dict:
    """The executed path's figures: where it came from, whether it reaches the goal, and a second dense check of it
    (``unverified``: it penetrates an obstacle or leaves the start/goal; ``nan``: a non-finite control point)."""
    traj = v.trajectory
    cp = _control_points(traj)
    finite = bool(np.all(np.isfinite(cp)))
    dmin = dense_min_distance(world, traj, pc.dense_step) if finite else float("nan")
    start_ok = bool(finite and np.allclose(traj.value(traj.start_time()).ravel(), q0, atol=1e-4))
    end = qf if not v.held else q0
    end_ok = bool(finite and np.allclose(traj.value(traj.end_time()).ravel(), end, atol=1e-4))
    return {"source": v.source, "held": v.held, "healthy": v.healthy, "reached_goal": not v.held,
            "solves": len(v.attempts), "injected_failures": int(sum(r.injected_failure for _, r in v.attempts)),
            "solve_time_s": float(sum(r.solve_time for _, r in v.attempts)), "dense_min_distance_m": dmin,
            "nan": not finite, "unverified": not (finite and dmin >= 0.0 and start_ok and end_ok)}


def run_test_scene(item) -> dict:
    """One randomised test scene (module-level for the process pool): the row of :func:`plan_scene`.

    Scenes are drawn from ``default_rng(seed)`` until the goal IK finds a collision-free goal (``rejected`` counts
    the redraws; a scene without one is not a planning problem)."""
    cfg, seed, a_control_points, a_duration, s_free, s_window = item
    rng = np.random.default_rng(seed)
    a_traj = _bspline(a_control_points, a_duration, cfg.planner)
    for rejected in range(20):
        scene = random_scene(cfg, rng)
        row = plan_scene(cfg, scene, a_traj, s_free, s_window, (seed, rejected))[0]
        if row["goal_ik"]:
            row.update(seed=seed, rejected=rejected, scene=dataclasses.asdict(scene))
            return row
    raise RuntimeError(f"test scene seed {seed}: no collision-free goal in 20 draws")


def _rate(rows, key) -> float:
    return float(np.mean([r[key]["success"] for r in rows]))


def summarize(rows: list[dict]) -> dict:
    """The summary figures over test-scene rows (see the module docstring)."""
    lin = np.array([r["linear"]["success"] for r in rows])
    war = np.array([r["warped"]["success"] for r in rows])
    both = [r for r, a, b in zip(rows, lin, war) if a and b]
    med = lambda v: float(np.median(v)) if len(v) else float("nan")  # noqa: E731
    tunnel = [r["linear"]["solver_success"] and not r["linear"]["success"] for r in rows]
    return {
        "linear_init_success_rate": float(lin.mean()),
        "warped_init_success_rate": float(war.mean()),
        "median_speedup": med([r["linear"]["solve_time_s"] / r["warped"]["total_s"] for r in both]),
        "median_speedup_solve_only": med([r["linear"]["solve_time_s"] / r["warped"]["solve_time_s"] for r in both]),
        "median_warp_time_s": med([r["warped"]["registration_s"] + r["warped"]["ik_s"] for r in rows]),
        "linear_near_init_success_rate": _rate(rows, "linear_near"),
        "median_speedup_same_solver": med([r["linear_near"]["solve_time_s"] / r["warped"]["total_s"] for r in rows
                                           if r["linear_near"]["success"] and r["warped"]["success"]]),
        "trials": len(rows),
        "both_solved": len(both),
        "two_stage_success_rate": _rate(rows, "two_stage"),
        "warped_success_rate_where_linear_fails": float(war[~lin].mean()) if (~lin).any() else float("nan"),
        "linear_tunnelling_rate": float(np.mean(tunnel)),
        "median_linear_solve_time_s": med([r["linear"]["solve_time_s"] for r in both]),
        "median_warped_total_time_s": med([r["warped"]["total_s"] for r in both]),
        "median_target_error_similarity_m": med([r["warped"]["target_error_similarity_m"] for r in rows]),
        "median_target_error_full_m": med([r["warped"]["target_error_full_m"] for r in rows]),
        "warp_field": None,
        "executed": {
            "reached_goal_rate": float(np.mean([r["executed"]["reached_goal"] for r in rows])),
            "from_warped": int(sum(r["executed"]["source"] == "warped" for r in rows)),
            "from_linear_fallback": int(sum(r["executed"]["source"] == "linear" for r in rows)),
            "held": int(sum(r["executed"]["held"] for r in rows)),
            "unverified": int(sum(r["executed"]["unverified"] for r in rows)),
            "nan": int(sum(r["executed"]["nan"] for r in rows)),
        },
    }


def tcp_path(world, trajectory, n: int = 120) -> np.ndarray:
    """(n, 3) TCP positions along a joint trajectory."""
    out = []
    for t in np.linspace(trajectory.start_time(), trajectory.end_time(), n):
        world.plant.SetPositions(world.plant_context, trajectory.value(t).ravel())
        out.append(world.tcp.CalcPoseInWorld(world.plant_context).translation())
    return np.array(out)


def _draw_box(ax, ob: BoxObstacle, color):
    c = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * ob.size / 2
    c = c @ ob.X_WB[:3, :3].T + ob.X_WB[:3, 3]
    for a in range(8):
        for b in range(a + 1, 8):
            if bin(a ^ b).count("1") == 1:
                ax.plot(*c[[a, b]].T, color=color, lw=0.8)


def plot_scenes(ctx: ScenarioContext, scenes: dict, paths: dict) -> None:
    """scenes.png: bars, target and TCP paths of A, B, C (Figs. 7.4-7.6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 5))
    styles = {"linear": ("tab:red", "linear init"), "warped": ("tab:green", "warped init"),
              "warped_guess": ("tab:green", "warped A-path (guess)")}
    for i, (name, scene) in enumerate(scenes.items()):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        for ob in scene.bars():
            _draw_box(ax, ob, "tab:purple")
        ax.scatter(*scene.X_WTarget()[:3, 3], color="k", s=20, label="target")
        for key, (p, ok) in paths[name].items():
            color, label = styles[key]
            ax.plot(*p.T, color=color, ls=":" if key == "warped_guess" else ("-" if ok else "--"),
                    label=f"{label} ({'ok' if ok else 'FAILED'})" if key != "warped_guess" else label)
        ax.set_title(f"scene {name}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=35, azim=-150)
        ax.legend(fontsize=7, loc="upper left")
    save_figure(fig, ctx, "scenes.png")


def record_replay(ctx: ScenarioContext, scenes: dict, trajectories: dict) -> None:
    """replay.html: one robot per (scene, initialisation), laid out in a grid, each playing its path."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return
    worlds = []
    for i, (name, scene) in enumerate(scenes.items()):
        for j, (key, traj) in enumerate(trajectories[name].items()):
            prefix = f"{name}_{key}"
            world = make_planning_world(scene.bars(), meshcat=meshcat, prefix=prefix)
            meshcat.SetTransform(f"/drake/{prefix}", RigidTransform([2.0 * j, 2.0 * i, 0.0]))
            worlds.append((world, traj))
    meshcat.StartRecording(frames_per_second=30.0, set_visualizations_while_recording=False)
    t_end = max(traj.end_time() for _, traj in worlds)
    for t in np.arange(0.0, t_end + 1.0 / 30.0, 1.0 / 30.0):
        for world, traj in worlds:
            world.context.SetTime(t)
            world.plant.SetPositions(world.plant_context, traj.value(min(t, traj.end_time())).ravel())
            world.diagram.ForcedPublish(world.context)
    meshcat.StopRecording()
    meshcat.PublishRecording()


def run(cfg: PathReplanningConfig, ctx: ScenarioContext) -> dict:
    if cfg.warp_field not in ("similarity", "full"):
        raise ValueError(f"warp_field must be 'similarity' or 'full', got {cfg.warp_field!r}")
    a, a_method = solve_scene_a(cfg)
    a_cp, a_T = _control_points(a.trajectory), a.trajectory.end_time()
    scenes = {"A": cfg.scene_a, "B": cfg.scene_b, "C": cfg.scene_c}
    named, paths, trajectories = {}, {}, {}
    world_a = make_planning_world(cfg.scene_a.bars())
    paths["A"] = {"linear": (tcp_path(world_a, a.trajectory), a.success)}
    s_free = free_prefix(world_a, a.trajectory, cfg.blend_clearance)
    s_window = closest_approach(world_a, a.trajectory)
    trajectories["A"] = {a_method: a.trajectory}
    for name in ("B", "C"):
        row, plans = plan_scene(cfg, scenes[name], a.trajectory, s_free, s_window)
        if not row["goal_ik"]:
            raise RuntimeError(f"scene {name}: goal IK failed")
        named[name] = row
        world = make_planning_world(scenes[name].bars())
        paths[name] = {k: (tcp_path(world, plans[k].trajectory), plans[k].success) for k in ("linear", "warped")}
        paths[name]["warped_guess"] = (tcp_path(world, plans["warped_guess"]), True)
        trajectories[name] = {k: plans[k].trajectory for k in ("linear", "warped")}
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    items = [(cfg, ctx.seed * 100_003 + i, a_cp, a_T, s_free, s_window) for i in range(n)]
    rows = map_trials(run_test_scene, items, ctx.jobs, desc="test scenes")
    summary = summarize(rows)
    summary["warp_field"] = cfg.warp_field
    if cfg.planner.solve_failure_rate > 0:
        keys = ("linear", "linear_near", "two_stage", "warped")
        summary["faults"] = {
            "solve_failure_rate": cfg.planner.solve_failure_rate,
            # the rows' solves (the two-stage's stage 1, a guess never executed, is not counted)
            "solves": int(4 * len(rows) + sum(r["executed"]["solves"] for r in rows)),
            "injected_failures": int(sum(r[k]["status"].startswith("InjectedFailure") for r in rows for k in keys)
                                     + sum(r["executed"]["injected_failures"] for r in rows)),
            "survived": int(sum(not r["executed"]["unverified"] for r in rows)),
            "trials": len(rows),
        }
    summary["scene_a_method"] = a_method
    summary["scene_a_free_prefix_s"] = s_free
    summary["scene_a_window_s"] = s_window
    for name, row in named.items():
        for key in ("linear", "linear_near", "two_stage", "warped"):
            summary[f"{name}.{key}_success"] = row[key]["success"]
        summary[f"{name}.linear_solve_time_s"] = row["linear"]["solve_time_s"]
        summary[f"{name}.warped_total_time_s"] = row["warped"]["total_s"]
    plot_scenes(ctx, scenes, paths)
    record_replay(ctx, scenes, trajectories)
    return {"summary": summary, "scene_a": {"method": a_method, "solve_time_s": a.solve_time,
                                            "dense_min_distance_m": a.dense_min_distance},
            "named_scenes": named, "test_scenes": rows}


def main(argv=None):
    return scenario_main("path_replanning", PathReplanningConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
