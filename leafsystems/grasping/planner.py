"""The grasp planner of Sec. 5.3: transfer, rating, selection and refinement of the source's demonstrated grasps
for one segmented, classified object.

    g'_i = (T(t_i), orth(∇T(t_i) R_i))         (5.3)-(5.5), :func:`leafsystems.registration.transfer.transfer_poses`
    Q_i  = σ_min(G) / σ_max(G)                  (5.9), :mod:`leafsystems.grasping.rating` (-1: rejected)
    in decreasing Q (Q > 0 only), those whose gravity moment arm about the axis is at most ``max_moment_arm``
    first (beyond the dissertation: the isotropy index is blind to where the grasp lies on the object, a lifted
    wrench held by its head turns out of the jaws, ``docs/notes/grasping.md``): the orientation search (5.10),
    :mod:`leafsystems.grasping.refinement`; the first grasp with a feasible orientation is the plan, else the
    next-rated one (the fall-back of Sec. 5.3).

Outcomes (``GraspPlan.outcome``): ``"planned"``, ``"no_valid_grasp"`` (every Q < 0), ``"no_feasible_grasp"``
(rated grasps exist but none is reachable and collision-free: e.g. an object out of reach).
"""
from dataclasses import dataclass, field

import numpy as np

from leafsystems.grasping.database import FamilyEntry
from leafsystems.grasping.rating import RatingConfig, rate_grasps
from leafsystems.grasping.refinement import GripperGeometry, Refined, RefinementConfig, refine
from leafsystems.registration.transfer import transfer_poses

__all__ = ["PlannerConfig", "GraspPlan", "plan_grasp"]


@dataclass
class PlannerConfig:
    """The rating's and the refinement's parameters; ``max_moment_arm`` (m) splits the rated grasps into those tried
    first and the rest (inf: by Q alone, as printed)."""

    rating: RatingConfig = field(default_factory=RatingConfig)
    refinement: RefinementConfig = field(default_factory=RefinementConfig)
    max_moment_arm: float = 0.035


@dataclass
class GraspPlan:
    """The transferred grasps X_WG (I, 4, 4) with their ratings, the order they were tried in, and the outcome:
    the chosen grasp's index (-1: none) and its :class:`Refined` pose."""

    outcome: str
    poses: np.ndarray
    names: list
    ratings: list
    order: list
    chosen: int = -1
    refined: Refined | None = None

    @property
    def Q(self) -> np.ndarray:
        return np.array([r.Q for r in self.ratings])


def plan_grasp(entry: FamilyEntry, mapping, cloud: np.ndarray, reachable, table_z: float = 0.0,
               cfg: PlannerConfig | None = None, geom: GripperGeometry | None = None, exclude=()) -> GraspPlan:
    """Plans a grasp of the object whose cloud (M, 3) (world, m) the source ``entry`` was registered onto by
    ``mapping`` (a map of :mod:`leafsystems.grasping.alignment`); ``reachable(waypoints) -> bool`` is f_IK's
    complement for the waypoints (K, 4, 4) of G (:func:`leafsystems.grasping.refinement.approach_waypoints`).
    Grasps named in ``exclude`` (e.g. one that was just tried and dropped) are rated but not tried."""
    cfg = PlannerConfig() if cfg is None else cfg
    poses = transfer_poses(mapping, entry.grasps)
    ratings = rate_grasps(cloud, poses, cfg.rating, table_z)
    Q = np.array([r.Q for r in ratings])
    far = np.array([not (r.moment_arm <= cfg.max_moment_arm) for r in ratings])
    skip = set(exclude)
    order = [int(i) for i in np.lexsort((-Q, far)) if Q[i] > 0 and entry.names[i] not in skip]
    plan = GraspPlan("no_valid_grasp", poses, list(entry.names), ratings, order)
    if not order:
        return plan
    plan.outcome = "no_feasible_grasp"
    for i in order:
        r = refine(poses[i], cloud, ratings[i].width, reachable, table_z, cfg.refinement, geom)
        if r is not None:
            plan.outcome, plan.chosen, plan.refined = "planned", i, r
            return plan
    return plan
