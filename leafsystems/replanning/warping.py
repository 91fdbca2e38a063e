"""Warping demonstrated motions through an SPR registration (dissertation Sec. 7.2), with the Theorem 2 check.

A registration T (:class:`leafsystems.registration.params.SprResult`, source scene → target scene, both in the world
frame W) carries a training motion into the new scene:

* pose trajectories: p' = T(p) (7.1), R' = orth(J_T(p) R) (7.2), orth(A) = U Vᵀ of the SVD A = U Σ Vᵀ (the pose map
  itself is :func:`leafsystems.registration.transfer.transfer_poses`); the timing is unchanged (sample k keeps its
  time t_k);
* joint-space paths: the TCP poses (forward kinematics) are warped as above and each warped pose is solved by Drake's
  ``InverseKinematics``, seeded by the previous waypoint's solution; waypoints whose IK fails (checked by forward
  kinematics, not only by the solver's flag) are reported.

Theorem 2 (Sec. 4.3) transfers collision-freedom only if T is a homeomorphism on the region the path sweeps.
:func:`check_homeomorphism` checks the local part of that on a dense sampling of the path (spacing a fraction of the
kernel width β·s_x, over which a Gaussian-kernel field cannot vary much): det J_T > 0 at every sample, and no fold
between consecutive samples (the warped chord T(b) - T(a) keeps a positive component along the linearised image
J_T(a)(b - a); a fold turns the image back on itself).  Every warp returns this check with its result; a warp that
fails it has ``ok == False`` and is never silently passed on as valid (the LeafSystem,
:class:`leafsystems.replanning.warper.TrajectoryWarper`, holds its last valid output).
Global injectivity (two distant parts of the path mapped onto each other) is not certified by this local test.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from leafsystems.registration.transfer import transfer_poses
from leafsystems.registration.params import SprResult

__all__ = ["HomeomorphismCheck", "PoseWarp", "JointWarp", "check_homeomorphism", "warp_pose_trajectory",
           "warp_piecewise_pose", "warp_joint_path"]


@dataclass
class HomeomorphismCheck:
    """The outcome of :func:`check_homeomorphism` (Theorem 2's precondition, checked locally).

    Attributes
    ----------
    ok : bool
        True if det J_T > ``min_det`` at every dense sample and no segment folds.
    min_det : float
        Smallest det J_T over the dense samples.
    points : (L, D) ndarray
        The dense samples (source frame) at which J_T was evaluated.
    det : (L,) ndarray
        det J_T at ``points``.
    segment : (L,) ndarray of int
        Index k of the input segment [p_k, p_{k+1}] each sample lies on (tube samples included).
    bad_segments : (F,) ndarray of int
        Sorted input segments with a non-positive determinant or a fold.
    folded_segments : (G,) ndarray of int
        The subset of ``bad_segments`` where the warped chord turns back (fold between samples).
    """

    ok: bool
    min_det: float
    points: np.ndarray
    det: np.ndarray
    segment: np.ndarray
    bad_segments: np.ndarray
    folded_segments: np.ndarray

    @property
    def message(self) -> str:
        if self.ok:
            return f"T is orientation-preserving along the path (min det J_T = {self.min_det:.3g})"
        return (f"T is not a homeomorphism along the path: min det J_T = {self.min_det:.3g}, bad segments "
                f"{self.bad_segments.tolist()}, folded {self.folded_segments.tolist()}")


@dataclass
class PoseWarp:
    """A warped pose trajectory: the training samples' times, the warped poses X_W (K, 4, 4) and the check."""

    times: np.ndarray
    X: np.ndarray
    check: HomeomorphismCheck | None

    @property
    def ok(self) -> bool:
        """True if the Theorem 2 check ran and passed."""
        return self.check is not None and self.check.ok

    def piecewise_pose(self) -> PiecewisePose:
        """The warped poses as a ``PiecewisePose`` linear in position and slerp in rotation, at the same times."""
        return _make_piecewise_pose(self.times, self.X)


@dataclass
class JointWarp:
    """A warped joint-space path.

    Attributes
    ----------
    times : (K,) ndarray, the training waypoints' times (s), unchanged.
    q : (K, nq) ndarray, IK solution per waypoint (for a failed waypoint: the solver's last iterate).
    X_target : (K, 4, 4) ndarray, warped TCP poses X_W,Tcp the IK aimed at.
    position_error : (K,) ndarray, |p_FK(q_k) - p_target| (m).
    orientation_error : (K,) ndarray, angle of R_FK(q_k)ᵀ R_target (rad).
    failed : (F,) ndarray of int, waypoints whose IK failed or missed the tolerances.
    check : HomeomorphismCheck of the TCP path, or None if not run.
    """

    times: np.ndarray
    q: np.ndarray
    X_target: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    failed: np.ndarray
    check: HomeomorphismCheck | None = field(default=None)

    @property
    def ok(self) -> bool:
        """True if every waypoint was solved and the Theorem 2 check ran and passed."""
        return len(self.failed) == 0 and self.check is not None and self.check.ok

    def trajectory(self) -> PiecewisePolynomial:
        """The joint path as a first-order hold through the waypoints at the training times."""
        return PiecewisePolynomial.FirstOrderHold(self.times, self.q.T)


# ----------------------------------------------------------------------------------------------------------------
# Validation


def _check_result(result) -> int:
    if not isinstance(result, SprResult):
        raise ValueError(f"result must be an SprResult, got {type(result).__name__}")
    return result.X_warped.shape[1]


def _check_times(times, K: int) -> np.ndarray:
    times = np.asarray(times, dtype=float)
    if times.shape != (K,) or not np.all(np.isfinite(times)):
        raise ValueError(f"times must be a finite ({K},) array, got shape {times.shape}")
    if K >= 2 and np.any(np.diff(times) <= 0):
        raise ValueError("times must be strictly increasing")
    return times


def _check_poses(X, D: int, name: str) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (D + 1, D + 1) or len(X) == 0 or not np.all(np.isfinite(X)):
        raise ValueError(f"{name} must be a finite non-empty (K, {D + 1}, {D + 1}) array of homogeneous transforms, "
                         f"got shape {X.shape}")
    R = X[:, :D, :D]
    if np.abs(R @ np.transpose(R, (0, 2, 1)) - np.eye(D)).max() > 1e-6:
        raise ValueError(f"{name}: rotation blocks are not orthonormal")
    return X


def _make_piecewise_pose(times: np.ndarray, X: np.ndarray) -> PiecewisePose:
    if len(times) < 2:
        raise ValueError("a PiecewisePose needs at least two samples")
    return PiecewisePose.MakeLinear(times, [RigidTransform(RotationMatrix(x[:3, :3]), x[:3, 3]) for x in X])


# ----------------------------------------------------------------------------------------------------------------
# Theorem 2 check


def check_homeomorphism(result: SprResult, p_path: np.ndarray, *, max_spacing: float | None = None,
                        tube_radius: float = 0.0, min_det: float = 0.0) -> HomeomorphismCheck:
    """Checks that T is locally a homeomorphism along a piecewise-linear path (Theorem 2's precondition).

    Each segment [p_k, p_{k+1}] is subdivided to spacing ≤ ``max_spacing``; at every sample det J_T must exceed
    ``min_det``, and for consecutive samples a, b the warped chord must satisfy
    (T(b) - T(a)) · J_T(a)(b - a) > 0 (otherwise the image folds back between them).  With ``tube_radius`` r > 0
    the determinant is also checked at p ± r e_d around each sample (the volume a tool of radius r sweeps).

    Parameters
    ----------
    result : SprResult, the registration (source → target).
    p_path : (K, D) array, path points in the source frame, K ≥ 1.
    max_spacing : float, sample spacing (source units); default 0.05 β s_x, a twentieth of the kernel width.
    tube_radius : float ≥ 0.
    min_det : float, threshold on det J_T (0: orientation-preserving).

    Returns
    -------
    HomeomorphismCheck
    """
    D = _check_result(result)
    p = np.asarray(p_path, dtype=float)
    if p.ndim != 2 or p.shape[1] != D or len(p) == 0 or not np.all(np.isfinite(p)):
        raise ValueError(f"p_path must be a finite non-empty (K, {D}) array, got shape {p.shape}")
    h = 0.05 * result.beta * result.x_scale if max_spacing is None else float(max_spacing)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"max_spacing must be a positive float, got {max_spacing!r}")
    if not (np.isfinite(tube_radius) and tube_radius >= 0):
        raise ValueError(f"tube_radius must be a float >= 0, got {tube_radius!r}")
    seg_pts, seg_idx, pair_seg = [p[:1]], [np.zeros(1, int)], []
    for k in range(len(p) - 1):
        n = max(1, int(np.ceil(np.linalg.norm(p[k + 1] - p[k]) / h)))
        u = np.arange(1, n + 1)[:, None] / n
        seg_pts.append(p[k] + u * (p[k + 1] - p[k]))
        seg_idx.append(np.full(n, k))
        pair_seg.append(np.full(n, k))
    line = np.concatenate(seg_pts)
    line_seg = np.concatenate(seg_idx)
    J = result.jacobian(line)
    folded = np.zeros(0, int)
    if len(line) > 1:
        d = np.diff(line, axis=0)
        chord = np.diff(result.transform(line), axis=0)
        lin = np.einsum("kab,kb->ka", J[:-1], d)
        moving = np.linalg.norm(d, axis=1) > 0
        fold = moving & (np.sum(chord * lin, axis=1) <= 0)
        folded = np.unique(np.concatenate(pair_seg)[fold])
    points, det, seg = line, np.linalg.det(J), line_seg
    if tube_radius > 0:
        offs = np.concatenate([np.eye(D), -np.eye(D)]) * tube_radius
        tube = (line[:, None, :] + offs[None]).reshape(-1, D)
        points = np.concatenate([line, tube])
        det = np.concatenate([det, np.linalg.det(result.jacobian(tube))])
        seg = np.concatenate([line_seg, np.repeat(line_seg, 2 * D)])
    bad = np.union1d(np.unique(seg[~(det > min_det)]), folded).astype(int)
    return HomeomorphismCheck(ok=len(bad) == 0, min_det=float(det.min()), points=points, det=det, segment=seg,
                              bad_segments=bad, folded_segments=folded.astype(int))


# ----------------------------------------------------------------------------------------------------------------
# Pose trajectories


def warp_pose_trajectory(result: SprResult, times: np.ndarray, X_poses: np.ndarray, *, check: bool = True,
                         **check_kwargs) -> PoseWarp:
    """Warps sampled poses by (7.1)-(7.2), keeping their times.

    Parameters
    ----------
    result : SprResult with D = 3 (source scene → target scene).
    times : (K,) strictly increasing sample times (s).
    X_poses : (K, 4, 4) homogeneous poses in the source scene's frame.
    check : run :func:`check_homeomorphism` on the positions (keyword arguments are passed on).

    Returns
    -------
    PoseWarp, poses in the target scene's frame.
    """
    D = _check_result(result)
    if D != 3:
        raise ValueError(f"result must be a 3-D registration for pose trajectories, got D = {D}")
    X_poses = _check_poses(X_poses, D, "X_poses")
    times = _check_times(times, len(X_poses))
    report = check_homeomorphism(result, X_poses[:, :3, 3], **check_kwargs) if check else None
    return PoseWarp(times=times, X=transfer_poses(result, X_poses), check=report)


def warp_piecewise_pose(result: SprResult, trajectory: PiecewisePose, *, samples_per_segment: int = 1,
                        check: bool = True, **check_kwargs) -> PoseWarp:
    """Warps a ``PiecewisePose`` at its breaks (and ``samples_per_segment`` - 1 evenly spaced times inside each).

    Returns
    -------
    PoseWarp; ``.piecewise_pose()`` is linear/slerp between the warped samples.
    """
    if not isinstance(trajectory, PiecewisePose):
        raise ValueError(f"trajectory must be a PiecewisePose, got {type(trajectory).__name__}")
    if not (isinstance(samples_per_segment, int) and samples_per_segment >= 1):
        raise ValueError(f"samples_per_segment must be an integer >= 1, got {samples_per_segment!r}")
    breaks = np.asarray(trajectory.get_segment_times(), dtype=float)
    u = np.arange(samples_per_segment) / samples_per_segment
    times = np.append((breaks[:-1, None] + u * np.diff(breaks)[:, None]).ravel(), breaks[-1])
    X = np.array([trajectory.GetPose(t).GetAsMatrix4() for t in times])
    return warp_pose_trajectory(result, times, X, check=check, **check_kwargs)


# ----------------------------------------------------------------------------------------------------------------
# Joint-space paths


def _rotation_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def warp_joint_path(result: SprResult, plant, tcp_frame, times: np.ndarray, q_path: np.ndarray, *,
                    position_tol: float = 1e-4, theta_tol: float = 1e-3, check: bool = True,
                    **check_kwargs) -> JointWarp:
    """Warps a joint-space path through its TCP poses, solving IK per waypoint (Sec. 7.2).

    For each waypoint k: X_k = FK(q_k) of ``tcp_frame`` in W, X'_k by (7.1)-(7.2), then ``InverseKinematics`` with
    the position within a box of half-width ``position_tol`` and the orientation within ``theta_tol`` of X'_k, a
    quadratic cost |q - q_seed|² and the initial guess q_seed.  The seed comes from the previous waypoint: the last
    solved waypoint j plus the training path's joint step, q_seed = q'_j + (q_k - q_j) (q_0 for the first), so an
    identity warp returns the training path itself and a smooth warp keeps its joint increments where it can.  A
    waypoint counts as solved only if the solver succeeded *and* FK of its solution meets the tolerances (plus 1e-6
    slack for the solver's constraint tolerance).

    Parameters
    ----------
    result : SprResult, D = 3, registered in the world frame W.
    plant : a finalised ``MultibodyPlant``.
    tcp_frame : the TCP ``Frame`` of ``plant``.
    times : (K,) strictly increasing waypoint times (s).
    q_path : (K, nq) training joint path (all of the plant's positions).
    position_tol : m; theta_tol : rad.
    check : run :func:`check_homeomorphism` on the training TCP path (keyword arguments passed on).

    Returns
    -------
    JointWarp
    """
    D = _check_result(result)
    if D != 3:
        raise ValueError(f"result must be a 3-D registration, got D = {D}")
    nq = plant.num_positions()
    q_path = np.asarray(q_path, dtype=float)
    if q_path.ndim != 2 or q_path.shape[1] != nq or len(q_path) == 0 or not np.all(np.isfinite(q_path)):
        raise ValueError(f"q_path must be a finite non-empty (K, {nq}) array, got shape {q_path.shape}")
    times = _check_times(times, len(q_path))
    for name, v in (("position_tol", position_tol), ("theta_tol", theta_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive float, got {v!r}")
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()

    def fk(q):
        plant.SetPositions(ctx, q)
        return tcp_frame.CalcPoseInWorld(ctx).GetAsMatrix4()

    X_train = np.array([fk(q) for q in q_path])
    report = check_homeomorphism(result, X_train[:, :3, 3], **check_kwargs) if check else None
    X_target = transfer_poses(result, X_train)
    q_out = np.zeros_like(q_path)
    pos_err, rot_err, failed = np.zeros(len(q_path)), np.zeros(len(q_path)), []
    q_last, k_last = q_path[0], 0
    for k, Xk in enumerate(X_target):
        q_seed = q_last + (q_path[k] - q_path[k_last])
        ik = InverseKinematics(plant)
        p, R = Xk[:3, 3], RotationMatrix(Xk[:3, :3])
        ik.AddPositionConstraint(tcp_frame, np.zeros(3), world, p - position_tol, p + position_tol)
        ik.AddOrientationConstraint(world, R, tcp_frame, RotationMatrix(), theta_tol)
        ik.prog().AddQuadraticErrorCost(np.eye(nq), q_seed, ik.q())
        sol = Solve(ik.prog(), q_seed)
        q = sol.GetSolution(ik.q())
        Xq = fk(q)
        pos_err[k] = np.linalg.norm(Xq[:3, 3] - p)
        rot_err[k] = _rotation_angle(Xq[:3, :3].T @ Xk[:3, :3])
        q_out[k] = q
        solved = (sol.is_success() and np.all(np.abs(Xq[:3, 3] - p) <= position_tol + 1e-6)
                  and rot_err[k] <= theta_tol + 1e-6)
        if solved:
            q_last, k_last = q, k
        else:
            failed.append(k)
    return JointWarp(times=times, q=q_out, X_target=X_target, position_error=pos_err, orientation_error=rot_err,
                     failed=np.array(failed, dtype=int), check=report)


# ----------------------------------------------------------------------------------------------------------------
# LeafSystem


