"""The rope-tracking rig (Ch. 6, Sec. 6.4): a rope on a table with one end driven along a handle path, the overhead
depth camera and its cloud, and the SPR observer on that cloud."""

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from diagrams.cameras import add_rope_camera
from leafsystems.deformable.observer import ObserverParams
from leafsystems.deformable.observer_system import SprObserver
from leafsystems.deformable.perception import PerceptionConfig
from leafsystems.deformable.rope_cloud import RopeCloud
from models.rope import RopeHandles, RopeSpec, add_rope, add_table

__all__ = ["RopeTrackingRig", "make_rope_tracking_rig"]


@dataclass
class RopeTrackingRig:
    diagram: object
    plant: object
    rope: RopeHandles
    sensor: object  # the RgbdSensor
    cloud: RopeCloud
    observer: SprObserver
    x0: np.ndarray  # (N, 3) the observer's initial estimate


def make_rope_tracking_rig(waypoints: np.ndarray, time_step: float, n_links: int, bending_stiffness: float,
                           perception: PerceptionConfig, observer: ObserverParams, meshcat=None) -> RopeTrackingRig:
    """Builds the rig.  ``waypoints`` (K, 4): rows [t (s), x, y, z (m, world)] of the handle path (linear between
    them; the driven end follows it); the observer starts from a straight rope at the first waypoint along +x, the
    rope's known start pose, until the caller resets it (``scenarios.rope_tracking`` does, from the first cloud:
    :func:`leafsystems.deformable.initialization.initial_nodes`)."""
    W = np.asarray(waypoints, float)
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"), b)
    add_table(plant, size=(1.6, 1.2))
    rope = add_rope(plant, RopeSpec(n_links=n_links, driven_end=True, bending_stiffness=bending_stiffness),
                    scene_graph=sg)
    plant.Finalize()
    traj = PiecewisePolynomial.FirstOrderHold(W[:, 0], W[:, 1:].T)
    handle = b.AddSystem(TrajectorySource(traj, output_derivative_order=1))
    b.Connect(handle.get_output_port(), plant.get_desired_state_input_port(rope.driver_instance))
    zeros = b.AddSystem(ConstantVectorSource(np.zeros(2 * plant.num_actuated_dofs(rope.instance))))
    b.Connect(zeros.get_output_port(), plant.get_desired_state_input_port(rope.instance))
    sensor = add_rope_camera(b, sg, perception.camera)
    cloud = b.AddSystem(RopeCloud([int(body.index()) for body in rope.links], perception))
    b.Connect(sensor.depth_image_32F_output_port(), cloud.GetInputPort("depth_image"))
    b.Connect(sensor.label_image_output_port(), cloud.GetInputPort("label_image"))
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(b, sg, meshcat)
    L = rope.spec.link_length
    x0 = W[0, 1:] + np.outer((np.arange(n_links) + 0.5) * L, [1.0, 0.0, 0.0])
    x0[:, 2] = rope.spec.radius
    obs = b.AddSystem(SprObserver(x0, observer, camera=perception.camera))
    b.Connect(cloud.GetOutputPort("point_cloud"), obs.GetInputPort("point_cloud"))
    b.Connect(cloud.GetOutputPort("occluder"), obs.GetInputPort("occluder"))
    return RopeTrackingRig(b.Build(), plant, rope, sensor, cloud, obs, x0)
