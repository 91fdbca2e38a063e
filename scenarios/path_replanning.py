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

Which part carries the path: the similarity part (``warp_field = "similarity"``, default).  The full non-rigid field
(``"full"``) is measured too: it puts A's target within ~0.2 mm of the new one (the target is one of the registered
points; the similarity part leaves ~1 cm, the scenes' reshaping and target jitter), but most of A's path runs
through free space 0.2-0.5 m off the point sets, where only the similarity part is constrained; on the same 13
scenes (seed 1) both warps solved 12, and the full field's warped solves were slower (median speedup 0.81× vs
1.12×, with the earlier 14-waypoint warp).  The robot's start does not move with the scene, so the warped path's
free-space prefix is re-planned as a straight joint-space line (from A's own optimum a solve takes ~0.01 s CPU).

Success = the solver's success **and** no penetration anywhere along the path (dense check, joint steps ≤ 5 mrad).
``median_speedup`` = linear solve time / (registration + IK + warped solve time) over scenes both solve;
``median_speedup_solve_only`` leaves out registration and IK.  Writes ``results.json``, ``scenes.png`` (TCP paths of
A, B, C, Figs. 7.4-7.6) and ``replay.html`` (A, B, C with both paths).

Measured (``python -m scenarios.path_replanning``, 50 scenes, seed 0, CPU time of this process): linear init
succeeds in 56 % (its failures: iteration limit, infeasible, or one solver "success" tunnelling through a bar
between samples), warped init in 100 %, two-stage 36 %; median speedup 2.82× total, 3.48× solve-only (28 scenes
both solve; warp = registration 0.006 s + one IK and the fit 0.003 s; median linear solve 0.24 s, warped total
0.066 s; a second run gave 2.85× / 3.48×).  The reduced constraint set alone speeds up the linear solves too
(median 0.72× of their time where both succeed; ``linear_near`` succeeds in 60 %): against it the warped init is
2.34× faster (``median_speedup_same_solver``, 30 scenes).  The issue's 3× total target is not met (solve-only
passes it).  Scene B: linear fails, warped 0.22 s (its reduced solve violated a dropped sample, so the full problem
was solved again); scene C: 0.57 s vs 0.07 s.  CPU-time figures on this shared machine vary by ~15 % between
runs.  Steps (same scenes and timing rule): IK at 14 waypoints with the full TCP orientation and the start
correction blended over the prefix, 1.25× (warp 0.039 s); one IK at the window and a straight re-timed prefix,
1.83×; 0.05 m point spacing, 2.16×; reduced constraint set with ``near_margin`` 0.08 m, 2.34× (same-solver
2.98×); 0.06 m (the constraint's influence distance: the dropped samples are exactly those where the constraint
is inactive at the guess), 2.82×.
The 14-waypoint IK fixed the TCP orientation all along; near the wrist singularity where A's path crosses the
window its wrist joints swung by up to ±90° between waypoints, and the solver spent its iterations undoing that.
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import BsplineBasis, RigidTransform, RotationMatrix
from pydrake.trajectories import BsplineTrajectory

from diagrams.planning_world import BoxObstacle, make_planning_world
from leafsystems.replanning.planner import PathPlanner, PlannerConfig, fit_bspline, linear_guess, solve_ik
from leafsystems.registration.transfer import transfer_poses
from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register
from leafsystems.replanning.warping import check_homeomorphism
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = "Path re-planning on the FANUC (Sec. 7.2): KTO from linear vs SPR-warped initialisation."


@dataclass
class WindowScene:
    """A window of four bars and a target beyond it (m, rad).

    The window frame F: origin at the opening's centre ``p_WF`` = Rz(azimuth) ``centre``; x^F (the normal, away
    from the robot) at yaw ``azimuth + yaw`` and pitched by ``tilt``, rotated in its plane by ``roll``.
    """

    centre: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.45])
    azimuth: float = 0.0
    yaw: float = 0.0
    tilt: float = 0.0
    roll: float = 0.0
    width: float = 0.32  # opening (m)
    height: float = 0.32
    bar: float = 0.04  # bar cross-section in the window plane
    depth: float = 0.06  # bar extent along the normal
    target_depth: float = 0.15  # target beyond the window's centre plane, along x^F
    target_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])  # (y^F, z^F) of the target

    def X_WF(self) -> np.ndarray:
        R = (RotationMatrix.MakeZRotation(self.azimuth + self.yaw) @ RotationMatrix.MakeYRotation(-self.tilt)
             @ RotationMatrix.MakeXRotation(self.roll))
        p = RotationMatrix.MakeZRotation(self.azimuth).multiply(np.asarray(self.centre, float))
        return RigidTransform(R, p).GetAsMatrix4()

    def bars(self) -> list[BoxObstacle]:
        """The four bars (top, bottom, left, right) as boxes in W."""
        w, h, t, d = self.width, self.height, self.bar, self.depth
        X_WF = self.X_WF()
        out = []
        for off, size in (((0, 0, h / 2 + t / 2), (d, w + 2 * t, t)), ((0, 0, -h / 2 - t / 2), (d, w + 2 * t, t)),
                          ((0, w / 2 + t / 2, 0), (d, t, h)), ((0, -w / 2 - t / 2, 0), (d, t, h))):
            X = X_WF.copy()
            X[:3, 3] = X_WF[:3, :3] @ np.array(off, float) + X_WF[:3, 3]
            out.append(BoxObstacle(X, np.array(size, float)))
        return out

    def X_WTarget(self) -> np.ndarray:
        """Target TCP pose: beyond the window, the peg's z (out of the peg) along x^F."""
        X_WF = self.X_WF()
        X = np.eye(4)
        X[:3, :3] = X_WF[:3, :3] @ RotationMatrix.MakeYRotation(np.pi / 2).matrix()
        X[:3, 3] = X_WF[:3, :3] @ np.array([self.target_depth, *self.target_offset]) + X_WF[:3, 3]
        return X

    def points(self, spacing: float = 0.03) -> np.ndarray:
        """The point set registered by SPR (N, 3), in W: the bars' front and back faces, the window's inside
        (a grid in its centre plane) and the corridor from the window to the target (5 points).

        The same construction in every scene, so corresponding points come in the same order (SPR does not use it).
        """
        w, h, t, d = self.width, self.height, self.bar, self.depth
        pts = []
        for x in (-d / 2, d / 2):  # bar faces: a ring of points on each face plane
            ys = np.arange(-w / 2 - t / 2, w / 2 + t / 2 + 1e-9, spacing)
            zs = np.arange(-h / 2 - t / 2, h / 2 + t / 2 + 1e-9, spacing)
            for z in (-h / 2 - t / 2, h / 2 + t / 2):
                pts += [(x, y, z) for y in ys]
            for y in (-w / 2 - t / 2, w / 2 + t / 2):
                pts += [(x, y, z) for z in zs[1:-1]]
        g = np.linspace(-0.35, 0.35, 5)
        pts += [(0.0, a * w, b * h) for a in g for b in g]  # inside the window
        tgt = np.array([self.target_depth, *self.target_offset])
        pts += [tuple(u * tgt) for u in np.linspace(0.2, 1.0, 5)]  # corridor to the target
        P = np.array(pts, float)
        X_WF = self.X_WF()
        return P @ X_WF[:3, :3].T + X_WF[:3, 3]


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
# The registration part that carries the path


def umeyama(X: np.ndarray, Y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity Y ≈ s R X + t of corresponding points (Umeyama 1991).

    Parameters
    ----------
    X, Y : (N, D) arrays, N ≥ D + 1.

    Returns
    -------
    s : float, R : (D, D) rotation, t : (D,)
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    if X.shape != Y.shape or X.ndim != 2 or len(X) <= X.shape[1]:
        raise ValueError(f"X and Y must be matching (N, D) arrays with N > D, got {X.shape}, {Y.shape}")
    mx, my = X.mean(0), Y.mean(0)
    Xc, Yc = X - mx, Y - my
    U, S, Vt = np.linalg.svd(Yc.T @ Xc / len(X))
    E = np.eye(X.shape[1])
    E[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    R = U @ E @ Vt
    s = float(np.trace(np.diag(S) @ E) / (Xc**2).sum(1).mean())
    return s, R, my - s * R @ mx


def similarity_registration(result: SprResult, X: np.ndarray) -> SprResult:
    """The similarity part of an SPR registration as an ``SprResult``: T_sim(z) = s R (z - m) + m' with (s, R) the
    Umeyama fit of X → T(X) (``result.X_warped``); its Jacobian s R makes (7.2) rotate poses by R."""
    s, R, t = umeyama(X, result.X_warped)
    m = np.asarray(X, float).mean(0)
    D = X.shape[1]
    return dataclasses.replace(result, W=np.zeros((1, D)), X_norm=np.zeros((1, D)), x_mean=m, x_scale=1.0,
                               y_mean=s * R @ m + t, y_scale=s, y_rot=R)


def window_warp_guess(registration: SprResult, world, a_traj, q0: np.ndarray, qf: np.ndarray, s_free: float,
                      s_window: float, v_max: np.ndarray, config: PlannerConfig,
                      samples: int = 30) -> tuple[BsplineTrajectory, bool]:
    """A's path warped into a test scene as the planner's initial guess, with one IK (at the window).

    A's path q_A(s), s ∈ [0, 1], has a free-space prefix s < ``s_free`` and a part near the bars.  Only the latter
    has to move with the scene, and there the registration (a similarity, mostly a turn about the base axis) moves
    the joints nearly rigidly.  So the TCP pose of A at its closest approach to the bars, ``s_window``, is carried
    through the registration by (7.1)-(7.2) and solved by IK (the peg's axis only; seed q_A(s_w) with joint 1
    turned by the registration's yaw), which gives the joint-space correction Δ_w = q_w - q_A(s_w).  Near the
    window the guess is A's path plus a correction that is Δ_w up to s_w and then fades linearly into the goal's
    Δ_f = q_f - q_A(1)::

        q(s) = q_A(s) + Δ_w + max(0, (s - s_w) / (1 - s_w)) (Δ_f - Δ_w),   s ≥ s_free

    and the free-space prefix is the straight joint-space line from q_0 to that path's first point, timed at A's
    ratio of prefix duration to the prefix's slowest-joint time max_i |Δq_i| / v_max,i (the robot's start does not
    move with the scene, so the prefix changes length; A's own timing is kept near the window).  The samples are
    fitted by the planner's B-spline with zero end velocities (:func:`fit_bspline`).

    IK of every waypoint of the path (the earlier recipe) fixed the TCP orientation all along, which near the wrist
    singularity (q_5 ≈ 0, where A's path crosses the window) swung joints 4 and 6 by up to ±90° between waypoints:
    the solver spent most of its iterations undoing that (measured in the module docstring).

    Parameters
    ----------
    registration : SprResult, scene A → test scene (its similarity part, or the full field).
    world : the test scene's PlanningWorld.  a_traj : A's path (BsplineTrajectory on [0, T_A]).
    q0, qf : (nq,) start and goal of the test scene (rad).
    s_free, s_window : A's free-prefix end and closest approach to the bars, 0 < s_free ≤ s_window < 1.
    v_max : (nq,) joint speed bounds (rad/s).  config : the planner's settings (spline basis).
    samples : number of samples of A's path fitted (no IK at them).

    Returns
    -------
    (BsplineTrajectory guess on [0, T'], the window IK's success flag)
    """
    if not 0.0 < s_free <= s_window < 1.0:
        raise ValueError(f"need 0 < s_free <= s_window < 1, got s_free={s_free!r}, s_window={s_window!r}")
    if samples < 4:
        raise ValueError(f"samples must be >= 4, got {samples!r}")
    T_a = a_traj.end_time()
    q_a = lambda u: a_traj.value(u * T_a).ravel()  # noqa: E731
    q_w = q_a(s_window)
    world.plant.SetPositions(world.plant_context, q_w)
    X_a = world.tcp.CalcPoseInWorld(world.plant_context).GetAsMatrix4()  # the robot is the same in every scene
    X_w = transfer_poses(registration, X_a[None])[0]
    R = X_w[:3, :3] @ X_a[:3, :3].T
    seed = q_w.copy()
    seed[0] += np.arctan2(R[1, 0], R[0, 0])  # the yaw the registration turns the window's TCP pose by
    q_ik, ok = solve_ik(world, X_w, seed, free_axis_rotation=True)
    d_w, d_f = q_ik - q_w, qf - q_a(1.0)
    s = np.linspace(0.0, 1.0, samples)
    s_near = s[s >= s_free]
    ramp = np.clip((s_near - s_window) / (1.0 - s_window), 0.0, 1.0)[:, None]
    Q_near = np.array([q_a(u) for u in s_near]) + d_w + ramp * (d_f - d_w)
    slowest = lambda dq: float(np.max(np.abs(dq) / v_max))  # noqa: E731
    T_pre = T_a * s_near[0] * slowest(Q_near[0] - q0) / max(slowest(q_a(s_near[0]) - q_a(0.0)), 1e-9)
    n_pre = len(s) - len(s_near)
    t = np.concatenate([np.linspace(0.0, T_pre, n_pre + 1)[:-1], T_pre + (s_near - s_near[0]) * T_a])
    Q = np.vstack([q0 + np.outer(t[:n_pre] / max(T_pre, 1e-9), Q_near[0] - q0), Q_near])
    return fit_bspline(t / t[-1], Q, config, t[-1], zero_end_velocity=True), ok


def free_prefix(world, trajectory, clearance: float, samples: int = 100) -> float:
    """The path parameter s ∈ (0, 1] up to which the robot stays ≥ ``clearance`` (m) from every obstacle."""
    from leafsystems.replanning.planner import min_distance

    T = trajectory.end_time()
    for s in np.linspace(0.0, 1.0, samples)[1:]:
        if min_distance(world, trajectory.value(s * T).ravel()) < clearance:
            return float(max(s - 1.0 / (samples - 1), 1.0 / (samples - 1)))
    return 1.0


def closest_approach(world, trajectory, samples: int = 100) -> float:
    """The path parameter s ∈ [0, 1] where the robot comes closest to the obstacles (``samples`` evenly spaced)."""
    from leafsystems.replanning.planner import min_distance

    T = trajectory.end_time()
    s = np.linspace(0.0, 1.0, samples)
    return float(s[int(np.argmin([min_distance(world, trajectory.value(u * T).ravel()) for u in s]))])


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
    planner = PathPlanner(world, cfg.planner)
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
               s_window: float) -> tuple[dict, dict]:
    """Linear, two-stage and warped initialisations in one test scene: (row of figures, the PlanResults)."""
    pc = cfg.planner
    world = make_planning_world(scene.bars())
    qf, ok = _goal(world, scene, cfg)
    q0 = np.radians(cfg.q_start_deg)
    row = {"goal_ik": ok}
    if not ok:
        return row, {}
    planner = PathPlanner(world, pc)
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
    for key in ("linear", "linear_near", "two_stage", "warped"):
        row[key] = _result_row(plans[key])
    row["two_stage"]["solve_time_s"] += stage1.solve_time
    target_a, target = cfg.scene_a.X_WTarget()[:3, 3], scene.X_WTarget()[:3, 3]
    row["warped"].update({
        "registration_s": t_reg, "ik_s": t_ik, "total_s": t_reg + t_ik + plans["warped"].solve_time,
        "window_ik_ok": bool(window_ik_ok), "homeomorphism_ok": homeomorphism_ok,
        "target_error_similarity_m": float(np.linalg.norm(sim.transform(target_a[None])[0] - target)),
        "target_error_full_m": float(np.linalg.norm(reg.transform(target_a[None])[0] - target)),
    })
    return row, plans


def run_test_scene(item) -> dict:
    """One randomised test scene (module-level for the process pool): the row of :func:`plan_scene`.

    Scenes are drawn from ``default_rng(seed)`` until the goal IK finds a collision-free goal (``rejected`` counts
    the redraws; a scene without one is not a planning problem)."""
    cfg, seed, a_control_points, a_duration, s_free, s_window = item
    rng = np.random.default_rng(seed)
    a_traj = _bspline(a_control_points, a_duration, cfg.planner)
    for rejected in range(20):
        scene = random_scene(cfg, rng)
        row = plan_scene(cfg, scene, a_traj, s_free, s_window)[0]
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
