"""Path planning helpers for re-planning by analogy (dissertation Sec. 7.2): the FANUC with its peg tool among box
obstacles, Drake's ``KinematicTrajectoryOptimization`` with minimum-distance constraints, B-spline warm starts and a
dense collision check.

The planner (:class:`PathPlanner`) solves, for a fixed start q_0 and goal q_f (rad)::

    min_{control points, T}   w_T T + w_L Σ_i |c_{i+1} - c_i|        (duration + path-length costs)
    s.t.  q(0) = q_0,  q(1) = q_f,  q̇(0) = q̇(1) = 0,  q ∈ [q_min, q_max],  |q̇| ≤ v_max,
          φ(q(s_j)) ≥ d_min  at ``collision_samples`` evenly spaced s_j ∈ [0, 1]

with φ the smallest signed distance between the robot (arm + tool, its own pairs filtered) and the obstacles
(``MinimumDistanceLowerBoundConstraint``), by SNOPT.  φ ≥ d_min holds only at the samples, so every returned
path is checked densely by :func:`dense_min_distance` (joint-space steps ≤ ``dense_step`` rad), and a plan
counts as a success only if the solver succeeded **and** the dense check found no penetration.

SNOPT runs with a major optimality tolerance of 1e-3 (``optimality_tolerance``), so that a feasible point it cannot
improve counts as a success (why: ``docs/notes/replanning.md``); the major iteration limit bounds the time of a solve
that gets stuck.  The world itself is built by :func:`diagrams.planning_world.make_planning_world`.

Solver faults (issue #19; ``PlannerConfig.solve_failure_rate``, 0 by default: then no draw is made and nothing
changes): each :meth:`PathPlanner.plan` reports failure with that probability whatever SNOPT returned
(``PlanResult.injected_failure``), drawn from ``default_rng([solve_failure_seed, *fault_key])`` (``fault_key``: e.g.
the scene's seed).  :meth:`PathPlanner.plan_verified` is what a cell executes: the first of several initialisations
whose plan is a success (solver success, the dense check clear, every control point finite), else a hold at q_0 —
an unverified path is never returned.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import BsplineBasis
from pydrake.multibody.inverse_kinematics import InverseKinematics, MinimumDistanceLowerBoundConstraint
from pydrake.planning import KinematicTrajectoryOptimization
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.trajectories import BsplineTrajectory


__all__ = ["PlannerConfig", "PlanResult", "VerifiedPlan", "PlanningWorld", "PathPlanner", "min_distance",
           "dense_min_distance", "fit_bspline", "linear_guess", "hold_trajectory", "solve_ik"]


@dataclass
class PlannerConfig:
    """Settings of :class:`PathPlanner` (SI units, rad)."""

    control_points: int = 12  # B-spline control points of the path
    order: int = 4  # B-spline order (cubic)
    collision_samples: int = 64  # s_j where φ ≥ d_min is imposed
    min_distance: float = 0.015  # d_min (m)
    influence_distance: float = 0.06  # pairs farther than this do not enter the constraint (m)
    duration_cost: float = 1.0
    path_length_cost: float = 1.0
    max_duration: float = 5.0  # s
    velocity_limit_fraction: float = 0.5  # of the URDF joint velocity limits
    optimality_tolerance: float = 1e-3  # SNOPT "Major optimality tolerance"
    major_iterations: int = 300  # SNOPT "Major iterations limit"
    dense_step: float = 0.005  # rad, largest joint step of the dense collision check
    solve_failure_rate: float = 0.0  # fraction of plan() calls reported failed (a fault; 0: none)
    solve_failure_seed: int = 0  # base seed of those draws


@dataclass
class PlanResult:
    """One solve: the solver's flag, wall time (s), the path, and the dense check's smallest distance (m)."""

    solver_success: bool
    solve_time: float
    trajectory: BsplineTrajectory
    dense_min_distance: float
    solver_status: str = ""
    injected_failure: bool = False  # the failure was injected (PlannerConfig.solve_failure_rate)

    @property
    def success(self) -> bool:
        """Solver success and no penetration anywhere along the densely sampled path."""
        return self.solver_success and self.dense_min_distance >= 0.0

    @property
    def verified(self) -> bool:
        """:attr:`success`, and every control point of the path finite: a path a cell may execute."""
        cp = np.array([c.ravel() for c in self.trajectory.control_points()])
        return bool(self.success and np.isfinite(self.dense_min_distance) and np.all(np.isfinite(cp))
                    and np.isfinite(self.trajectory.end_time()))


@dataclass
class VerifiedPlan:
    """What :meth:`PathPlanner.plan_verified` hands to execution: a verified path or a hold at q_0.

    ``trajectory``: the first verified attempt's path, or (``held``) a constant path at q_0 of 1 s; ``source``: the
    name of the attempt it came from, or "hold"; ``attempts``: (name, PlanResult) of every solve made, in order;
    ``healthy``: the first attempt gave it (False: a fall-back or the hold)."""

    trajectory: BsplineTrajectory
    source: str
    attempts: list
    held: bool
    healthy: bool


@dataclass
class PlanningWorld:
    """A finalised diagram of the FANUC (+ F/T sensor + peg) among box obstacles, with its contexts."""

    diagram: object
    plant: object
    scene_graph: object
    tcp: object  # the peg's TCP frame
    arm: object  # ModelInstanceIndex of the arm
    obstacles: list = field(default_factory=list)  # diagrams.planning_world.BoxObstacle
    context: object = None  # diagram context
    plant_context: object = None


def min_distance(world: PlanningWorld, q: np.ndarray, max_distance: float = 1.0) -> float:
    """Smallest signed distance (m) between the robot and the obstacles at configuration q (capped at max)."""
    world.plant.SetPositions(world.plant_context, q)
    query = world.plant.get_geometry_query_input_port().Eval(world.plant_context)
    pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance)
    return min([p.distance for p in pairs], default=max_distance)


def dense_min_distance(world: PlanningWorld, trajectory, step: float = 0.005) -> float:
    """Smallest robot-obstacle signed distance (m) along ``trajectory``, sampled so no joint moves more than ``step``.

    The trajectory is first sampled at 200 points to bound its joint speed, then at the spacing that keeps every
    joint increment ≤ ``step`` rad (a bound that holds between those samples only up to the curvature of the
    spline, hence the factor 2 margin on the count).
    """
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be a positive float, got {step!r}")
    t0, t1 = trajectory.start_time(), trajectory.end_time()
    coarse = np.array([trajectory.value(t).ravel() for t in np.linspace(t0, t1, 200)])
    travel = np.abs(np.diff(coarse, axis=0)).max(axis=1).sum()
    n = max(200, int(np.ceil(2.0 * travel / step)) + 1)
    return min(min_distance(world, trajectory.value(t).ravel()) for t in np.linspace(t0, t1, n))


def solve_ik(world: PlanningWorld, X_WTcp: np.ndarray, q_seed: np.ndarray, *, position_tol: float = 1e-4,
             theta_tol: float = 1e-3, min_distance: float | None = None,
             free_axis_rotation: bool = False) -> tuple[np.ndarray, bool]:
    """IK of the TCP pose X_WTcp (4, 4) with the cost |q - q_seed|², seeded by q_seed (rad).

    ``free_axis_rotation``: constrain only the direction of the TCP's z axis (the peg is symmetric about it), not
    the rotation about it.  ``min_distance``: the robot stays ≥ that far (m) from the obstacles; the IK is then solved
    twice, first without the distance constraint and then with it from the first solution (a collision-aware IK
    from a far seed gets stuck: ``docs/notes/replanning.md``).  Returns (q, success).
    """
    from pydrake.math import RotationMatrix
    from pydrake.solvers import Solve

    X_WTcp = np.asarray(X_WTcp, float)
    q_seed = np.asarray(q_seed, float)
    nq = world.plant.num_positions()
    if X_WTcp.shape != (4, 4) or q_seed.shape != (nq,):
        raise ValueError(f"X_WTcp must be (4, 4) and q_seed ({nq},), got {X_WTcp.shape}, {q_seed.shape}")
    W = world.plant.world_frame()
    q, ok = q_seed, True
    for distance in ([None] if min_distance is None else [None, min_distance]):
        ik = InverseKinematics(world.plant, world.plant_context)
        p = X_WTcp[:3, 3]
        ik.AddPositionConstraint(world.tcp, np.zeros(3), W, p - position_tol, p + position_tol)
        if free_axis_rotation:
            ik.AddAngleBetweenVectorsConstraint(world.tcp, [0.0, 0.0, 1.0], W, X_WTcp[:3, 2], 0.0, theta_tol)
        else:
            ik.AddOrientationConstraint(W, RotationMatrix(X_WTcp[:3, :3]), world.tcp, RotationMatrix(), theta_tol)
        if distance is not None:
            ik.AddMinimumDistanceLowerBoundConstraint(distance, 0.1)
        ik.prog().AddQuadraticErrorCost(np.eye(nq), q_seed, ik.q())
        sol = Solve(ik.prog(), q)
        q, ok = sol.GetSolution(ik.q()), bool(sol.is_success())
    return q, ok


def hold_trajectory(q0: np.ndarray, config: PlannerConfig, duration: float = 1.0) -> BsplineTrajectory:
    """A path that stays at q0 (rad) for ``duration`` s, in the planner's B-spline basis (every control point q0)."""
    q0 = np.asarray(q0, float)
    return linear_guess(q0, q0, config, duration)


def linear_guess(q0: np.ndarray, qf: np.ndarray, config: PlannerConfig, duration: float = 1.0) -> BsplineTrajectory:
    """The straight joint-space line q0 → qf as a B-spline with the planner's basis (control points on the line)."""
    basis = BsplineBasis(config.order, config.control_points, initial_parameter_value=0.0,
                         final_parameter_value=duration)
    u = np.linspace(0.0, 1.0, config.control_points)
    return BsplineTrajectory(basis, [(q0 + a * (qf - q0))[:, None] for a in u])


def fit_bspline(s: np.ndarray, Q: np.ndarray, config: PlannerConfig, duration: float = 1.0, *,
                zero_end_velocity: bool = False) -> BsplineTrajectory:
    """Least-squares B-spline (the planner's basis on [0, duration]) through waypoints Q (K, nq) at s (K,) in [0, 1],
    its end control points pinned to Q[0] and Q[-1] (a clamped spline then starts and ends there exactly).

    ``zero_end_velocity``: also pin the second and second-to-last control points to the ends, which makes the
    spline's velocity zero at both ends (of a clamped spline q̇(0) ∝ c_1 - c_0), as the planner requires.
    """
    s = np.asarray(s, float)
    Q = np.asarray(Q, float)
    if Q.ndim != 2 or len(s) != len(Q) or len(Q) < 2:
        raise ValueError(f"s (K,) and Q (K, nq) must match with K >= 2, got {s.shape}, {Q.shape}")
    n = config.control_points
    basis = BsplineBasis(config.order, n, initial_parameter_value=0.0, final_parameter_value=1.0)
    A = np.array([[basis.EvaluateBasisFunctionI(i, float(si)) for i in range(n)] for si in s])
    if zero_end_velocity:  # c_1 = c_0 and c_{n-2} = c_{n-1}: merge their basis functions
        A = np.column_stack([A[:, 0] + A[:, 1], A[:, 2:-2], A[:, -2] + A[:, -1]])
    rhs = Q - np.outer(A[:, 0], Q[0]) - np.outer(A[:, -1], Q[-1])
    inner = np.linalg.lstsq(A[:, 1:-1], rhs, rcond=None)[0]
    ends = 2 if zero_end_velocity else 1
    C = np.vstack([Q[:1]] * ends + [inner] + [Q[-1:]] * ends)
    basis_T = BsplineBasis(config.order, n, initial_parameter_value=0.0, final_parameter_value=duration)
    return BsplineTrajectory(basis_T, [c[:, None] for c in C])


class PathPlanner:
    """``KinematicTrajectoryOptimization`` of a collision-free joint path in a :class:`PlanningWorld` (see module)."""

    def __init__(self, world: PlanningWorld, config: PlannerConfig | None = None, fault_key=()):
        """``fault_key``: integers that, with ``config.solve_failure_seed``, seed the injected solver failures (module
        docstring; unused when ``config.solve_failure_rate`` is 0)."""
        self.world = world
        self.config = PlannerConfig() if config is None else config
        plant = world.plant
        self._lower = plant.GetPositionLowerLimits()
        self._upper = plant.GetPositionUpperLimits()
        self._vmax = plant.GetVelocityUpperLimits() * self.config.velocity_limit_fraction
        self._collision = MinimumDistanceLowerBoundConstraint(plant, self.config.min_distance, world.plant_context,
                                                              None, self.config.influence_distance)
        self._options = SolverOptions()
        sid = SnoptSolver().solver_id()
        self._options.SetOption(sid, "Major optimality tolerance", self.config.optimality_tolerance)
        self._options.SetOption(sid, "Major iterations limit", self.config.major_iterations)
        self._solver = SnoptSolver()
        self._fault_rng = None
        rate = self.config.solve_failure_rate
        if isinstance(rate, bool) or not (isinstance(rate, (int, float)) and np.isfinite(rate) and 0 <= rate <= 1):
            raise ValueError(f"config.solve_failure_rate must be a number in [0, 1], got {rate!r}")
        if rate > 0:
            self._fault_rng = np.random.default_rng([int(self.config.solve_failure_seed), *map(int, fault_key)])

    @property
    def velocity_limits(self) -> np.ndarray:
        """(nq,) joint speed bounds imposed by the planner (rad/s): the URDF limits × ``velocity_limit_fraction``."""
        return self._vmax.copy()

    def plan(self, q0: np.ndarray, qf: np.ndarray, guess: BsplineTrajectory, *, collision: bool = True,
             check: bool = True, near_margin: float | None = None) -> PlanResult:
        """Solves from the initial guess; ``collision=False`` drops the distance constraints (stage 1 of the
        two-stage recipe).  The solve is timed (problem construction included); the dense check is not.

        ``near_margin`` (m): impose φ ≥ d_min only at the samples s_j where the *guess* comes within that distance
        of the obstacles, then check every sample at the solution and, if one is violated or the solve failed,
        solve the full problem from the guess (all of it timed).  A KKT point of the problem with fewer
        constraints that satisfies the others is a KKT point of the full problem (their multipliers zero), so the
        result solves the same problem; it costs fewer constraint evaluations when the guess keeps most of the path
        clear (a re-solve, when needed, costs more).
        """
        nq = self.world.plant.num_positions()
        q0, qf = np.asarray(q0, float), np.asarray(qf, float)
        if q0.shape != (nq,) or qf.shape != (nq,):
            raise ValueError(f"q0 and qf must have shape ({nq},), got {q0.shape}, {qf.shape}")
        if near_margin is not None and not (np.isfinite(near_margin) and near_margin > 0):
            raise ValueError(f"near_margin must be a positive float or None, got {near_margin!r}")
        t_start = time.process_time()
        samples = np.linspace(0.0, 1.0, self.config.collision_samples) if collision else np.zeros(0)
        if near_margin is not None and collision:
            T = guess.end_time()
            near = np.array([min_distance(self.world, guess.value(s * T).ravel(), near_margin) < near_margin
                             for s in samples])
            result, trajopt = self._solve(q0, qf, guess, samples[near])
            traj = trajopt.ReconstructTrajectory(result)
            T = traj.end_time()
            if not (result.is_success() and all(
                    self._collision.CheckSatisfied(traj.value(s * T).ravel(), 1e-6) for s in samples[~near])):
                result, trajopt = self._solve(q0, qf, guess, samples)  # from the guess: traj may cut through a bar
        else:
            result, trajopt = self._solve(q0, qf, guess, samples)
        elapsed = time.process_time() - t_start
        traj = trajopt.ReconstructTrajectory(result)
        dmin = dense_min_distance(self.world, traj, self.config.dense_step) if check else float("nan")
        status = str(result.get_solution_result()).split(".")[-1]
        injected = self._fault_rng is not None and self._fault_rng.random() < self.config.solve_failure_rate
        if injected:  # the fault: the result reports failure, whatever the solver found
            return PlanResult(False, elapsed, traj, dmin, f"InjectedFailure({status})", True)
        return PlanResult(bool(result.is_success()), elapsed, traj, dmin, status)

    def plan_verified(self, q0: np.ndarray, qf: np.ndarray, attempts) -> VerifiedPlan:
        """The path to execute: :meth:`plan` from each initialisation of ``attempts`` in turn, a list of (name,
        guess BsplineTrajectory, keyword arguments of :meth:`plan`, e.g. ``{"near_margin": 0.06}``), stopping at
        the first :attr:`PlanResult.verified` one; if none is, a hold at q0 (:class:`VerifiedPlan`).  The dense
        check is always made (``check`` cannot be turned off here)."""
        q0 = np.asarray(q0, float)
        done = []
        for name, guess, kwargs in attempts:
            kwargs = {k: v for k, v in dict(kwargs).items() if k != "check"}
            r = self.plan(q0, qf, guess, **kwargs)
            done.append((name, r))
            if r.verified:
                return VerifiedPlan(r.trajectory, name, done, held=False, healthy=len(done) == 1)
        return VerifiedPlan(hold_trajectory(q0, self.config), "hold", done, held=True, healthy=False)

    def _solve(self, q0: np.ndarray, qf: np.ndarray, guess: BsplineTrajectory, samples: np.ndarray):
        """Builds the program (see module) with φ ≥ d_min at path parameters ``samples`` and solves it by SNOPT."""
        cfg = self.config
        nq = len(q0)
        trajopt = KinematicTrajectoryOptimization(nq, cfg.control_points, cfg.order)
        trajopt.AddDurationCost(cfg.duration_cost)
        trajopt.AddPathLengthCost(cfg.path_length_cost)
        trajopt.AddPositionBounds(self._lower, self._upper)
        trajopt.AddVelocityBounds(-self._vmax, self._vmax)
        trajopt.AddDurationConstraint(0.1, cfg.max_duration)
        trajopt.AddPathPositionConstraint(q0, q0, 0.0)
        trajopt.AddPathPositionConstraint(qf, qf, 1.0)
        zeros = np.zeros((nq, 1))
        trajopt.AddPathVelocityConstraint(zeros, zeros, 0.0)
        trajopt.AddPathVelocityConstraint(zeros, zeros, 1.0)
        for s in samples:
            trajopt.AddPathPositionConstraint(self._collision, float(s))
        trajopt.SetInitialGuess(guess)
        return self._solver.Solve(trajopt.get_mutable_prog(), None, self._options), trajopt
