"""Warm starts of the path planner from a demonstrated path (Sec. 7.2): the similarity part of a registration
(Umeyama fit of X → T(X)), the demonstrated path warped into a test scene with one IK at the window, and the path
parameters where the path leaves free space and comes closest to the obstacles."""

import dataclasses

import numpy as np
from pydrake.trajectories import BsplineTrajectory

from leafsystems.registration.params import SprResult
from leafsystems.registration.transfer import transfer_poses
from leafsystems.replanning.planner import PlannerConfig, fit_bspline, min_distance, solve_ik

__all__ = ["umeyama", "similarity_registration", "window_warp_guess", "free_prefix", "closest_approach"]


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
    the solver spent most of its iterations undoing that (docs/notes/replanning.md).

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
    T = trajectory.end_time()
    for s in np.linspace(0.0, 1.0, samples)[1:]:
        if min_distance(world, trajectory.value(s * T).ravel()) < clearance:
            return float(max(s - 1.0 / (samples - 1), 1.0 / (samples - 1)))
    return 1.0



def closest_approach(world, trajectory, samples: int = 100) -> float:
    """The path parameter s ∈ [0, 1] where the robot comes closest to the obstacles (``samples`` evenly spaced)."""
    T = trajectory.end_time()
    s = np.linspace(0.0, 1.0, samples)
    return float(s[int(np.argmin([min_distance(world, trajectory.value(u * T).ravel()) for u in s]))])
