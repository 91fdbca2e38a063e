"""TCP inverse kinematics of one arm of a ``MultibodyPlant``."""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JacobianWrtVariable

__all__ = ["solve_tcp_ik"]


def solve_tcp_ik(plant, plant_context, arm_instance, tcp_frame, X_WT_goal: RigidTransform, q_seed,
                 tol: float = 1e-10, max_iterations: int = 50) -> np.ndarray:
    """Joint positions (6,) of ``arm_instance`` putting ``tcp_frame`` at ``X_WT_goal``: Newton on the spatial Jacobian.

    Raises ValueError if the pose error (rad + m) does not fall below ``tol`` (an unreachable pose).
    """
    q = np.array(q_seed, float)
    v_index = np.asarray(plant.GetVelocitiesFromArray(arm_instance, np.arange(plant.num_velocities())), int)
    for _ in range(max_iterations):
        plant.SetPositions(plant_context, arm_instance, q)
        X = tcp_frame.CalcPoseInWorld(plant_context)
        aa = (X_WT_goal.rotation() @ X.rotation().inverse()).ToAngleAxis()
        err = np.concatenate([aa.angle() * aa.axis(), X_WT_goal.translation() - X.translation()])
        if np.linalg.norm(err) < tol:
            return q
        J = plant.CalcJacobianSpatialVelocity(plant_context, JacobianWrtVariable.kV, tcp_frame, np.zeros(3),
                                              plant.world_frame(), plant.world_frame())[:, v_index]
        q = q + np.linalg.solve(J, err)
    raise ValueError(f"X_WT_goal is not reachable: pose error {np.linalg.norm(err):.3g} after {max_iterations} steps")
