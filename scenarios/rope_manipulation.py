"""Dual-arm rope manipulation by analogy (dissertation Sec. 6.3 "Task Planning" / "Motion Planning", Figs. 6.5, 6.6).

Two FANUC arms with parallel-jaw grippers and a 40 cm rope of twenty 2 cm links on a table
(:mod:`diagrams.rope_station`).  Three tasks, each demonstrated once by a scripted demonstration from a nominal
initial rope:

* ``line_to_z``: a straight rope → a 'Z' (three strands) in two steps (Fig. 6.5): fold the right third back under
  (the left arm pins link 2), then fold the left third over (the right arm parked at its rest pose: pinning a link of
  the 13 cm Z brought the two grippers and forearms into each other, ``docs/notes/deformable.md``);
* ``l_to_line``: an L (90° corner at link 10) → a straight line, one step (both ends pulled apart to 1 % slack; at
  test the warped step is blended onto the demonstrated line ends, ``anchor_line_ends``, as ``anchor_to_shaft`` does
  for the shaft: the warp registered on the L moves the far line ends and shortens the span,
  ``docs/notes/deformable.md``);
* ``wind_shaft``: a straight rope passing a vertical shaft → wound 90° around it, one step (the left arm holds the
  left end, the right arm carries the right end along the inextensible wrapping path).

Each task has its own :class:`leafsystems.deformable.task_planner.TaskPlanner`; the demonstration records, per step,
the observer's estimate X_s at the step's start and the dual-arm TCP trajectory.  Then, from randomised initial
ropes, the loop is (Fig. 6.6): observe X^t (the :class:`leafsystems.deformable.observer_system.SprObserver` running
at 10 Hz on the overhead depth camera's rope cloud, Algorithm 1) → η of Eq. (6.2) against every stored state →
argmax step (6.3) → its trajectories warped by the registration X_s → X^t (6.4, 6.5) →
:class:`leafsystems.sensing.pose_follower.PoseFollower` → the station's differential IK (joint commands).  Below
η_thre = 0.8 the state is an unknown failure: a scripted recovery demonstration (grasp both ends and pull the rope
straight onto the task's nominal line) runs from that state and is stored, so that a similar failure later is
recovered without help.  A fraction of the trials start from such a state on purpose (a 'Π'; a 150° arc is not
one, its η against the line is above η_thre: ``docs/notes/deformable.md``).

Every step trajectory follows one convention: sample 0 above the grasp, sample 1 at the grasp (the jaws close
there: :func:`models.rope.grasp_nearest_link` welds the link in reach), samples 2 … K−3 the motion, sample K−2 the
release (jaws open), sample K−1 above it.  An approach from the current TCP pose to sample 0 is added at run time.

Success = no robot collision (the rope cell's collision watch, :mod:`diagrams.rope_cell`), no break (peak link
tension below the rope's ``tension_limit`` at every instant, a grasp weld's switch-on transient included; that
transient's peak is also reported apart) and the final rope (true link centres) within ``success_distance``
(1.5 cm) mean of the goal: the demonstration's final true shape.  Beside it the do-nothing baseline: the same
distance of the trial's start rope (``do_nothing_error_m``), which the bound must fail.  The observer starts each
trial from the camera's first cloud (:class:`diagrams.rope_cell.RopeCell`, no ground truth).  For the shaft task
the goal is compared in the world frame (the shaft fixes where the wrap must be); for the free-table tasks after the
best planar rigid alignment of the goal onto the final shape (a 'Z' anywhere on the table is a 'Z').  Target: a
success rate ≥ 0.9 per task.

The rope's bending stiffness here is ``world.bending_stiffness`` = 0.005 N·m/rad per joint, not Sec. 6.4's 0.5,
with which the rope springs back straight the moment it is released, so no shape task could succeed
(``docs/derivations/rope_bending.md``).  The planner warps in the table plane (``TaskPlanner(planar=True)``), a
fold's carried end is dropped from its lift (``ArmMotion.drop``), the lift is 1 cm, and ``wind_shaft`` blends the
warped trajectories into the shaft-anchored demonstration (``anchor_to_shaft``, :func:`anchor_blend`): why each, from
the failure analyses of ``line_to_z`` and ``wind_shaft``, is in ``docs/notes/deformable.md``.

Camera faults (``camera_faults``, :class:`leafsystems.sensing.camera_faults.CameraFaultConfig`, off by default; off,
the run is the one without them): the cell drops or delays the observer's frames (:class:`diagrams.rope_cell.RopeCell`:
the observer flags and holds or predicts, an observation waits for a registered frame), in the demonstration and the
trials alike.  ``summary.tasks.NAME.faults`` counts the
dropped / delayed frames of the trials, the observations that found the observer unhealthy and the frames waited,
non-finite estimates and refused trajectories (none expected), and ``survived`` (trials without a crash or a
non-finite estimate); the success rate without faults is the same command without the config.

Writes ``results.json`` (``summary.tasks.NAME.{success_rate, failures_detected, recoveries_reused, ...}``),
``NAME.png`` per task (demonstration states and goal, the first trial's final rope) and ``replay.html`` (the first
trial of the first task, with the point cloud, the estimate and the true rope; the camera on the table).  Measured
figures: ``docs/results.md``.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from diagrams.rope_cell import ArmMotion, RopeCell, RopeCellConfig
from diagrams.rope_cell import step_trajectory as cell_step_trajectory
from leafsystems.deformable.spr_settings import rope_spr_params
from leafsystems.deformable.task_planner import DualArmTrajectory, TaskPlanner, anchor_blend
from leafsystems.sensing.camera_faults import frame_faults
from models.rope_shapes import aligned_error, heading_at, polyline_nodes, unwrap_to, wind_path
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = ("Dual-arm rope manipulation (Sec. 6.3, Figs. 6.5/6.6): line->Z, L->line, 90 deg wind; observer in "
               "the loop, task planner, warped trajectories, recovery demonstrations.")

TASKS = ("line_to_z", "l_to_line", "wind_shaft")
ARMS = ("fanuc_left", "fanuc_right")


@dataclass
class RopeManipulationConfig(RopeCellConfig):
    """The rope cell's configuration (:class:`diagrams.rope_cell.RopeCellConfig`) and the tasks' and trials'."""

    tasks: list[str] = field(default_factory=lambda: list(TASKS))
    trials: int = 20  # per task
    quick_trials: int = 2
    shift: float = 0.02  # m, initial rope offset, uniform ± per axis
    heading_deg: float = 6.0  # initial rotation, uniform ±
    bend_std: float = 0.02  # rad, random bend per joint
    failure_fraction: float = 0.25  # trials started from a 'Π'-shaped rope (an unknown state)
    eta_threshold: float = 0.8
    success_distance: float = 0.015  # m, mean node distance to the goal (doing nothing must fail it)
    path_speed: float = 0.1  # m/s of the grasped links along a step's path
    # m, a carried link's height above the table; low, so that a fold does not lift its strand off the table
    # (a higher lift broke the rope in line_to_z: docs/notes/deformable.md)
    lift: float = 0.01
    rest: bool = True  # the arms wait at retreat_xyz (out of the camera's view) before every observation
    max_steps: int = 4  # executed plans per trial
    replay_trial: bool = True
    # wind_shaft: after the grasp, the warped trajectories are blended into the demonstrated (world-frame) ones,
    # which are anchored to the shaft (see anchor_blend); False: the plain warp of Eqs. (6.4), (6.5)
    anchor_to_shaft: bool = True
    anchor_line_ends: bool = True  # l_to_line: the ends carried onto the demonstrated line ends (anchor_blend)
    line_slack: float = 0.01  # the straightened line's end-to-end span is (1 - slack) of the rope's (was 4 %)
    wrap_slack: float = 0.0  # wind_shaft: the carried end's path is (1 - slack) of the rope beyond the shaft (was 2 %)


# The task planner's registrations (each set in its own frame, the Sec. 4.5 parameters, tau = 100), pinned
PLANNER_SPR = rope_spr_params(max_iter=150, tol=1e-6)


# ----------------------------------------------------------------------------------------------------------------
# Rope shapes and scripted demonstrations (plain numpy)


def step_trajectory(motions: dict, cfg: RopeManipulationConfig, z_grasp: float) -> DualArmTrajectory:
    """The rope cell's step convention (:func:`diagrams.rope_cell.step_trajectory`) for both arms (``motions``: arm →
    ArmMotion) with this scenario's approach height, lift and path speed."""
    return cell_step_trajectory([motions[a] for a in ARMS], z_grasp, cfg.approach_height, cfg.lift, cfg.path_speed)


def pin(node_xy, heading: float, P: int = 2) -> ArmMotion:
    return ArmMotion(np.tile(node_xy, (P, 1)), np.full(P, heading), lift=False)


def nominal_shape(task: str, L: float, N: int, cfg: RopeManipulationConfig) -> tuple[np.ndarray, np.ndarray]:
    """(p0 (2,), link headings (N,)) of the task's nominal initial rope."""
    if task == "l_to_line":
        return np.array([0.58, -0.08]), np.r_[np.zeros(N // 2), np.full(N - N // 2, np.pi / 2)]
    return np.array([0.55, 0.0]), np.zeros(N)


def demonstration(task: str, cfg: RopeManipulationConfig, L: float, N: int, z_grasp: float):
    """The scripted demonstration's steps: a list of functions X_true (N, 3) → dual-arm trajectory, evaluated on
    the demonstrator's view of the rope at the start of each step."""
    phis = np.linspace(0.0, np.pi, 9)
    w = cfg.world

    _, xr, y_rest, z_rest = cfg.retreat_xyz

    def fold_right(X):
        # fold links 13..19 back under (toward -y) around a virtual pin 2.5 cm wide; the left arm pins link 2, far
        # from where the carried end lands (pinning link 5 put the two grippers and forearms into each other)
        q, u = X[12, :2] + 0.5 * (X[13, :2] - X[12, :2]), _unit(X[19, :2] - X[12, :2])
        ell = np.linalg.norm(X[19, :2] - q)
        path, rot = wind_path(q, u, ell, 0.025, -1.0, phis)
        h19 = heading_at(X, 19)
        # the carried end is dropped from its lift: lowering it with both grasps welded pushes the strand back
        # through the loop into the pinned link (docs/notes/deformable.md)
        return step_trajectory({ARMS[0]: pin(X[2, :2], heading_at(X, 2)),
                                ARMS[1]: ArmMotion(path, h19 + rot, drop=True)}, cfg, z_grasp)

    def fold_left(X):
        # fold links 0..6 over (toward +y) with the right arm parked at its rest pose: on the 13 cm Z no link of the
        # folded strands is far enough from where link 0 lands for a second gripper to pin it
        q, u = X[6, :2] + 0.5 * (X[7, :2] - X[6, :2]), _unit(X[0, :2] - X[7, :2])
        ell = np.linalg.norm(X[0, :2] - q)
        path, rot = wind_path(q, u, ell, 0.025, -1.0, phis)
        return step_trajectory({ARMS[0]: ArmMotion(path, heading_at(X, 0) + rot, drop=True),
                                ARMS[1]: ArmMotion(np.array([[xr, y_rest]]), np.array([np.pi]), park=z_rest)},
                               cfg, z_grasp)

    def straighten(X):
        return straighten_to(X, line_ends(cfg, L, N), cfg, z_grasp)

    def wind(X):
        c = np.asarray(w.shaft_xy, float)
        R = w.shaft_radius + w.rope_spec().radius + 0.001
        q = c + np.array([0.0, -R])
        ell = (1.0 - cfg.wrap_slack) * (L * (N - 1) - np.linalg.norm(q - X[0, :2]))
        path, rot = wind_path(q, np.array([1.0, 0.0]), ell, R, 1.0, np.linspace(0.0, np.pi / 2, 7))
        return step_trajectory({ARMS[0]: pin(X[0, :2], heading_at(X, 0)),
                                ARMS[1]: ArmMotion(path, heading_at(X, N - 1) + rot)}, cfg, z_grasp)

    return {"line_to_z": [("fold_right", fold_right), ("fold_left", fold_left)],
            "l_to_line": [("straighten", straighten)],
            "wind_shaft": [("wind", wind)]}[task]


def line_ends(cfg: RopeManipulationConfig, L: float, N: int) -> np.ndarray:
    """(2, 2) planar positions of links 0 and N−1 on the nominal line, ``cfg.line_slack`` slack."""
    p0 = np.array([0.55, 0.0])
    span = (1.0 - cfg.line_slack) * L * (N - 1)
    mid = p0 + [0.5 * L * N, 0.0]
    return np.array([mid - [span / 2, 0.0], mid + [span / 2, 0.0]])


def straighten_to(X: np.ndarray, ends: np.ndarray, cfg: RopeManipulationConfig, z_grasp: float
                  ) -> DualArmTrajectory:
    """The recovery demonstration: both end links lifted and carried onto ``ends`` (2, 2), headed along the line."""
    N = len(X)
    line = np.arctan2(*(ends[1] - ends[0])[::-1])
    motions = {}
    for arm, node, end in ((ARMS[0], 0, ends[0]), (ARMS[1], N - 1, ends[1])):
        h0 = heading_at(X, node)
        h1 = unwrap_to(line, h0)
        s = np.linspace(0.0, 1.0, 6)[:, None]
        motions[arm] = ArmMotion((1 - s) * X[node, :2] + s * end, ((1 - s) * h0 + s * h1).ravel())
    return step_trajectory(motions, cfg, z_grasp)


def _unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


# ----------------------------------------------------------------------------------------------------------------
# Tasks


def _random_start(task: str, cfg: RopeManipulationConfig, rng: np.random.Generator, L: float, N: int,
                  unknown: bool) -> tuple[np.ndarray, np.ndarray]:
    """A randomised initial rope (p0 (2,), link headings (N,)): the task's nominal shape, or with ``unknown`` a
    'Π' (a quarter up, half across, a quarter down; η below η_thre against the line and the L:
    ``docs/notes/deformable.md``), then a random offset, rotation and per-joint bend."""
    p0, head = nominal_shape(task, L, N, cfg)
    if unknown:
        q = N // 4
        head = np.r_[np.full(q, np.pi / 2), np.zeros(N - 2 * q), np.full(q, -np.pi / 2)]
        p0 = np.array([0.65, -0.16])
    dpsi = np.radians(rng.uniform(-cfg.heading_deg, cfg.heading_deg))
    head = head + dpsi + np.r_[0.0, np.cumsum(rng.normal(0.0, cfg.bend_std, N - 1))]
    shift = rng.uniform(-cfg.shift, cfg.shift, 2)
    if task == "wind_shaft":
        shift[1] = -abs(shift[1])  # keep clear of the shaft
    return p0 + shift, head


def _clear_of_shaft(cfg: RopeManipulationConfig, p0, head, L: float) -> bool:
    X = polyline_nodes(p0, head, L)
    d = np.linalg.norm(X - np.asarray(cfg.world.shaft_xy), axis=1)
    return bool(np.all(d > cfg.world.shaft_radius + cfg.world.rope_spec().radius + 0.002))


def teach(cell: RopeCell, task: str, cfg: RopeManipulationConfig) -> dict:
    """Runs the scripted demonstration from the nominal rope; returns the planner and the demonstration record."""
    spec = cell.world.rope.spec
    L, N = spec.link_length, spec.n_links
    cell.reset(*nominal_shape(task, L, N, cfg))
    initial = cell.truth()

    def recovery(X_t):
        return X_t, straighten_to(X_t, line_ends(cfg, L, N), cfg, cell.z_grasp)

    planner = TaskPlanner(PLANNER_SPR, cfg.eta_threshold, recovery=recovery, planar=True)
    states = []
    for name, script in demonstration(task, cfg, L, N, cell.z_grasp):
        X_s = cell.observe()
        traj = script(cell.truth())  # the demonstrator sees the rope itself
        planner.add_step(name, X_s, traj)
        states.append(X_s)
        cell.execute(traj)
    return dict(planner=planner, goal=cell.truth(), initial=initial, states=states, broken=cell.broken,
                collided=cell.collided, collision_peak_N=cell.collision_peak, collision_pair=cell.collision_pair,
                peak_tension=cell.peak_tension, final_steps={len(states) - 1})


def run_trial(cell: RopeCell, task: str, cfg: RopeManipulationConfig, demo: dict, rng: np.random.Generator,
              unknown: bool) -> dict:
    spec = cell.world.rope.spec
    L, N = spec.link_length, spec.n_links
    for _ in range(20):
        p0, head = _random_start(task, cfg, rng, L, N, unknown)
        if task != "wind_shaft" or _clear_of_shaft(cfg, p0, head, L):
            break
    cell.reset(p0, head)
    start = cell.truth()
    t_start, counters = cell.root.get_time(), dict(cell.faults)
    planner: TaskPlanner = demo["planner"]
    f0, r0 = planner.failures_detected, planner.recoveries_reused
    final_names = {planner.names[i] for i in demo["final_steps"]}
    log = []
    recovery_ends = task == "l_to_line"  # straightening is the goal itself
    done = False
    for _ in range(cfg.max_steps):
        X_t = cell.observe()
        plan = planner.plan(X_t)
        traj = DualArmTrajectory(plan.left.times, plan.left.X, plan.right.X)
        if (task == "wind_shaft" and cfg.anchor_to_shaft and not plan.recovery) or (task == "l_to_line"
                                                                                    and cfg.anchor_line_ends):
            demo_traj = planner.trajectory(plan.step)
            traj = DualArmTrajectory(traj.times, anchor_blend(traj.times, traj.X_left, demo_traj.X_left),
                                     anchor_blend(traj.times, traj.X_right, demo_traj.X_right))
        out = cell.execute(traj)
        log.append(dict(step=plan.name, eta=plan.eta, failure=plan.failure, recovery=plan.recovery,
                        warp_ok=bool(plan.left.ok and plan.right.ok), **out))
        if cell.stopped or plan.name in final_names or (plan.recovery and recovery_ends):
            done = not cell.stopped
            break
    final = cell.truth()
    goal = demo["goal"]
    err_world = float(np.mean(np.linalg.norm(final - goal, axis=1)))
    err = err_world if task == "wind_shaft" else aligned_error(final, goal)
    base = float(np.mean(np.linalg.norm(start - goal, axis=1))) if task == "wind_shaft" else aligned_error(start, goal)
    est_err = float(np.mean(np.linalg.norm(cell.estimate() - final, axis=1)))
    faults = {}
    if cfg.camera_faults.enabled:
        period = cell.observer.params.period
        frames = range(int(round(t_start / period)) + 1, int(round(cell.root.get_time() / period)) + 1)
        dropped, delay = frame_faults(cfg.camera_faults, frames)
        faults = dict(frames=len(frames), dropped_frames=int(dropped.sum()), delayed_frames=int(np.sum(delay > 0)),
                      **{k: v - counters[k] for k, v in cell.faults.items()})
    return dict(faults=faults, success=bool(done and not cell.stopped and err < cfg.success_distance), error_m=err,
                do_nothing_error_m=base,
                error_world_m=err_world, estimate_error_m=est_err, broken=cell.broken, collided=cell.collided,
                collision_peak_N=cell.collision_peak, collision_pair=cell.collision_pair,
                peak_tension_N=cell.peak_tension, grasp_peak_tension_N=cell.grasp_peak, unknown_start=unknown,
                steps=log,
                failures_detected=planner.failures_detected - f0, recoveries_reused=planner.recoveries_reused - r0,
                start=start, final=final)


def run_task(args) -> dict:
    """Teach a task once, then run its trials (in one process: the planner's memory carries over)."""
    task, cfg, n_trials, seed, meshcat = args
    t_wall = time.perf_counter()
    cell = RopeCell(cfg, task, meshcat, rest=cfg.rest)
    demo = teach(cell, task, cfg)
    rng = np.random.default_rng([seed, TASKS.index(task)])
    unknown = rng.random(n_trials) < cfg.failure_fraction
    trials = []
    for k in range(n_trials):
        rec = meshcat is not None and k == 0
        if rec:
            cell.station.GetSubsystemByName("meshcat_visualizer").StartRecording()
        trials.append(run_trial(cell, task, cfg, demo, rng, bool(unknown[k])))
        if rec:
            _draw_cloud(meshcat, cell)
            viz = cell.station.GetSubsystemByName("meshcat_visualizer")
            viz.StopRecording()
            viz.PublishRecording()
    sim_time = cell.root.get_time()
    wall = time.perf_counter() - t_wall
    return dict(task=task, demo={k: v for k, v in demo.items() if k != "planner"}, trials=trials,
                pool=demo["planner"].names, rtf=sim_time / wall, wall_s=wall)


def _draw_cloud(meshcat, cell: RopeCell) -> None:
    """The last point cloud, the observer's estimate (blue) and the true link centres (red), as static overlays."""
    from pydrake.geometry import Rgba

    from leafsystems.deformable.perception import to_point_cloud

    meshcat.SetObject("rope/cloud", to_point_cloud(cell.cloud()), 0.004, Rgba(0.1, 0.1, 0.1, 1.0))
    meshcat.SetLine("rope/estimate", cell.estimate().T, 3.0, Rgba(0.1, 0.3, 1.0, 1.0))
    meshcat.SetLine("rope/truth", cell.truth().T, 3.0, Rgba(1.0, 0.1, 0.1, 1.0))


def _plot(res: dict, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demo = res["demo"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True, sharey=True)
    ax = axes[0]
    ax.plot(*demo["initial"][:, :2].T, "k.-", label="demo start")
    for k, X in enumerate(demo["states"][1:], 1):
        ax.plot(*X[:, :2].T, ".-", alpha=0.6, label=f"step {k + 1} state (estimate)")
    ax.plot(*demo["goal"][:, :2].T, "g.-", lw=2, label="goal (demo end)")
    ax.set_title(f"{res['task']}: demonstration")
    ax = axes[1]
    for tr in res["trials"][:6]:
        ax.plot(*tr["final"][:, :2].T, ".-", color="tab:blue" if tr["success"] else "tab:red", alpha=0.7)
        ax.plot(*tr["start"][:, :2].T, ":", color="0.6")
    ax.plot(*demo["goal"][:, :2].T, "g-", lw=2)
    ax.set_title("trials: start (dotted), final (blue ok / red failed), goal (green)")
    for ax in axes:
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].legend(fontsize=7)
    save_figure(fig, ctx, f"{res['task']}.png")


def run(cfg: RopeManipulationConfig, ctx: ScenarioContext) -> dict:
    for t in cfg.tasks:
        if t not in TASKS:
            raise ValueError(f"tasks: unknown task {t!r}, expected some of {TASKS}")
    for name in ("line_slack", "wrap_slack"):
        if not 0.0 <= getattr(cfg, name) < 0.5:
            raise ValueError(f"{name} must be in [0, 0.5), got {getattr(cfg, name)!r}")
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    meshcat = ctx.recording_meshcat()
    frame_camera(meshcat, [*cfg.world.table_xy, cfg.world.table_height], (0.0, -1.1, 0.8))  # both arms, the table
    items = [(t, cfg, n, ctx.seed, meshcat if i == 0 else None) for i, t in enumerate(cfg.tasks)]
    if ctx.jobs > 1:  # a Meshcat does not cross processes
        items = [(t, c, k, s, None) for t, c, k, s, _ in items]
        ctx.meshcat = None
    results = map_trials(run_task, items, ctx.jobs, desc="tasks")
    summary = {"tasks": {}}
    for res in results:
        tr = res["trials"]
        _plot(res, ctx)
        summary["tasks"][res["task"]] = {
            "success_rate": float(np.mean([t["success"] for t in tr])),
            "failures_detected": int(sum(t["failures_detected"] for t in tr)),
            "recoveries_reused": int(sum(t["recoveries_reused"] for t in tr)),
            "trials": len(tr),
            "unknown_starts": int(sum(t["unknown_start"] for t in tr)),
            "breaks": int(sum(t["broken"] for t in tr)),
            "collisions": int(sum(t["collided"] for t in tr)),
            "max_collision_force_N": float(max(t["collision_peak_N"] for t in tr)),
            "median_error_m": float(np.median([t["error_m"] for t in tr])),
            "median_do_nothing_error_m": float(np.median([t["do_nothing_error_m"] for t in tr])),
            "do_nothing_success_rate": float(np.mean([t["do_nothing_error_m"] < cfg.success_distance for t in tr])),
            "max_peak_tension_N": float(max(t["peak_tension_N"] for t in tr)),
            "max_grasp_peak_tension_N": float(max(t["grasp_peak_tension_N"] for t in tr)),
            "median_estimate_error_m": float(np.median([t["estimate_error_m"] for t in tr])),
            "demo_broken": bool(res["demo"]["broken"]),
            "demo_collided": bool(res["demo"]["collided"]),
            "pool": res["pool"],
            "rtf": res["rtf"],
        }
        if cfg.camera_faults.enabled:
            fs = [t["faults"] for t in tr]
            agg = {k: int(sum(f[k] for f in fs)) for k in fs[0]}
            summary["tasks"][res["task"]]["faults"] = {
                **agg, "drop_rate": cfg.camera_faults.drop_rate, "delay_frames": cfg.camera_faults.delay_frames,
                "survived": int(sum(f["nonfinite_estimates"] == 0 for f in fs)),
                "successes": int(sum(t["success"] for t in tr))}
    summary["target_success_rate"] = 0.9
    per_task = {r["task"]: [{k: v for k, v in t.items() if k not in ("start", "final")} for t in r["trials"]]
                for r in results}
    return {"summary": summary, "trials": per_task}


def main(argv=None):
    return scenario_main("rope_manipulation", RopeManipulationConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
