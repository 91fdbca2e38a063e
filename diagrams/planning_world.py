"""The planning world of path re-planning (dissertation Sec. 7.2): the FANUC with its F/T sensor and peg among box
obstacles welded to the world, as a finalised continuous ``MultibodyPlant`` diagram for distance queries."""

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, CollisionFilterDeclaration, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

import models
from leafsystems.replanning.planner import PlanningWorld

__all__ = ["BoxObstacle", "make_planning_world"]


@dataclass
class BoxObstacle:
    """A box welded to the world: pose X_WB (4, 4) of its centre and full side lengths ``size`` (3,) in m."""

    X_WB: np.ndarray
    size: np.ndarray



def make_planning_world(obstacles: list[BoxObstacle], meshcat=None, prefix: str = "planning",
                        color=(0.5, 0.3, 0.7, 1.0)) -> PlanningWorld:
    """Builds the FANUC at the world origin with the peg tool, and welds ``obstacles`` to the world.

    Collisions among the robot's own bodies are filtered (the planner only avoids the obstacles).  With
    ``meshcat`` a ``MeshcatVisualizer`` (illustration role, under ``/drake/<prefix>``) is added.
    """
    if not obstacles:
        raise ValueError("obstacles must be a non-empty list of BoxObstacle")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    arm = models.add_fanuc(plant, "fanuc")
    tool = plant.AddModelInstance("tool")
    sensor = models.add_ft_sensor(plant, plant.GetFrameByName("tool0", arm), tool)
    # the sharp cylinder: the tip's edge break is irrelevant at the planner's clearances, and its query is cheaper
    _, _, tcp = models.add_peg(plant, sensor, tool, spec=models.PegSpec(edge_radius=0.0))
    world = plant.world_body()
    for i, ob in enumerate(obstacles):
        X = np.asarray(ob.X_WB, float)
        size = np.asarray(ob.size, float)
        if X.shape != (4, 4) or size.shape != (3,) or not np.all(size > 0):
            raise ValueError(f"obstacles[{i}] needs X_WB (4, 4) and size (3,) > 0, got {X.shape}, {size}")
        box = Box(*size)
        plant.RegisterCollisionGeometry(world, RigidTransform(X), box, f"obstacle_{i}", ProximityProperties())
        plant.RegisterVisualGeometry(world, RigidTransform(X), box, f"obstacle_{i}_visual", np.array(color))
    plant.Finalize()
    robot = [plant.get_body(b) for b in plant.GetBodyIndices(arm)] + \
            [plant.get_body(b) for b in plant.GetBodyIndices(tool)]
    geoms = plant.CollectRegisteredGeometries(robot)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geoms))
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                       MeshcatVisualizerParams(role=Role.kIllustration, prefix=prefix))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return PlanningWorld(diagram, plant, scene_graph, tcp, arm, list(obstacles), context,
                         plant.GetMyMutableContextFromRoot(context))
