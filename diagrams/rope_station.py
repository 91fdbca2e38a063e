"""The FANUC station with a rope on a table (dissertation Ch. 6, Sec. 7.4): one or two arms with the parallel-jaw
gripper, a rope grasped by weld constraints (:func:`models.rope.add_grasp_welds`), an optional shaft to wind
around, an optional fixed rope end, and the overhead depth camera of :mod:`leafsystems.deformable.perception`.

It is :func:`diagrams.station.make_station` with its ``prefinalize``/``postfinalize`` callbacks; every station
port is exported unchanged, plus (with ``camera``) ``rope.point_cloud`` (abstract PointCloud, world frame, m) and
``rope.occluder``.  The plant and controllers step at ``time_step`` (4 ms by default: rope and gripper need no
0.1 ms step, and the arms' implicit PD is stable at any step).

The grasp welds are compliant: SAP regularises a constraint on a body of mass m with a stiffness of order m/dt²,
and a rope link weighs 3 g, so at the default step an overstretch shows up as a *grasp gap* long before the link
tension reaches a break limit of 20 N; the stiffness grows as 1/dt² (use 1 ms where breaks must be resolved;
``docs/drake_facts.md``, measured: ``docs/notes/deformable.md``).

Fixed end: the rope's end driver (``RopeSpec.driven_end``), three prismatic joints stiffly PD-servoed to a
constant handle position — a fixed end that yields F / ``driver_stiffness`` (1 mm at 20 N by default); a driver
rather than a constraint to the world body (``docs/drake_facts.md``).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.primitives import ConstantVectorSource

import models
from diagrams.station import HoleConfig, StationConfig, arm_names, make_station
from leafsystems.sensing.cartesian_controller import CartesianConfig
from leafsystems.sensing.ft_sensor import FtSensorConfig
from leafsystems.deformable.perception import CameraConfig, PerceptionConfig
from leafsystems.deformable.rope_cloud import RopeCloud
from diagrams.cameras import add_rope_camera
from models.rope import RopeHandles, RopeSpec, add_grasp_welds, add_rope, add_table, release_grasp

__all__ = ["RopeStationConfig", "RopeWorld", "make_rope_station", "rope_station_arms"]

def rope_station_arms(time_step: float = 4e-3, arms: int = 2) -> StationConfig:
    """The arm station for rope work: ``arms`` gripper arms, plant and controllers at ``time_step``, no hole."""
    return StationConfig(time_step=time_step, controller_period=time_step, arms=arms, tool="gripper",
                         hole=HoleConfig(enabled=False), cartesian=CartesianConfig(period=time_step),
                         ft=FtSensorConfig(period=time_step), contact_arrows=False)


@dataclass
class RopeStationConfig:
    """The rope world (SI units).

    ``station`` is the arm station (default: two gripper arms at 4 ms, no hole block).  The rope is ``n_links``
    capsules of ``link_length`` (the Sec. 7.4 rope: 20 × 2 cm) with ``tension_limit`` (N) as its break threshold.
    The table top is at ``table_height`` centred at ``table_xy``; the shaft (if ``shaft``) a vertical cylinder of
    ``shaft_radius`` standing on it at ``shaft_xy``.  ``fixed_end``: link 0's start held at ``fixed_end_xy`` on the
    table by the end driver.  ``grasp_depth``: the grasp point's offset below the gripper TCP (m; the rope's
    centre sits there when held).  ``camera``: add the overhead depth camera and the rope cloud.
    """

    station: StationConfig = field(default_factory=rope_station_arms)
    n_links: int = 20
    link_length: float = 0.02
    tension_limit: float = 20.0
    bending_stiffness: float = 0.5
    rope_mu: float = 0.3
    table_height: float = 0.25
    table_xy: list[float] = field(default_factory=lambda: [0.75, 0.0])
    table_size: list[float] = field(default_factory=lambda: [0.7, 0.7])
    shaft: bool = False
    shaft_xy: list[float] = field(default_factory=lambda: [0.75, 0.05])
    shaft_radius: float = 0.03
    shaft_height: float = 0.06
    fixed_end: bool = False
    fixed_end_xy: list[float] = field(default_factory=lambda: [0.55, 0.0])
    driver_stiffness: float = 2e4
    grasp_depth: float = 0.017
    camera: bool = True
    camera_config: CameraConfig = field(default_factory=lambda: CameraConfig(
        width=320, height=240, fov_y_deg=45.0, position=[0.75, 0.0, 1.05]))
    voxel_size: float = 0.008

    def rope_spec(self) -> RopeSpec:
        return RopeSpec(n_links=self.n_links, link_length=self.link_length, tension_limit=self.tension_limit,
                        bending_stiffness=self.bending_stiffness, mu=self.rope_mu, driven_end=self.fixed_end,
                        driver_stiffness=self.driver_stiffness, driver_damping=2.0 * np.sqrt(self.driver_stiffness))


@dataclass
class RopeWorld:
    """What :func:`make_rope_station` built: the plant, the rope, and per arm its grasp welds and TCP frame."""

    config: RopeStationConfig
    plant: object
    rope: RopeHandles
    welds: dict  # arm prefix -> GraspWelds
    tcp: dict  # arm prefix -> TCP Frame
    arms: list  # arm prefixes, e.g. ["fanuc_left", "fanuc_right"]
    cloud: object = None  # RopeCloud, with the camera

    def reset(self, plant_context) -> None:
        """Opens every grasp (Drake creates the welds switched on in a new context)."""
        for w in self.welds.values():
            release_grasp(self.plant, plant_context, w)


def _add_shaft(plant, cfg: RopeStationConfig) -> None:
    body = plant.AddRigidBody("shaft", plant.AddModelInstance("shaft"),
                              SpatialInertia(1.0, np.zeros(3), UnitInertia(1, 1, 1)))
    shape = Cylinder(cfg.shaft_radius, cfg.shaft_height)
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, "shaft_collision",
                                    models.testbed.contact_properties(0.3, 2e4, 20.0))
    plant.RegisterVisualGeometry(body, RigidTransform(), shape, "shaft_visual", np.array([0.6, 0.6, 0.65, 1.0]))
    plant.WeldFrames(plant.world_frame(), body.body_frame(),
                     RigidTransform([*cfg.shaft_xy, cfg.table_height + cfg.shaft_height / 2]))


def make_rope_station(config: RopeStationConfig | None = None, meshcat=None):
    """Builds the rope station.  Returns ``(diagram, RopeWorld)``; call ``world.reset(plant_context)`` on every
    new context before simulating (it switches the grasp welds off)."""
    cfg = RopeStationConfig() if config is None else config
    if cfg.station.tool != "gripper":
        raise ValueError(f"config.station.tool must be 'gripper' for rope work, got {cfg.station.tool!r}")
    spec = cfg.rope_spec()
    spec.validate()
    arms = [a for a, _ in arm_names(cfg.station)]
    out: dict = {}

    def prefinalize(plant, scene_graph):
        add_table(plant, height=cfg.table_height, size=tuple(cfg.table_size), center_xy=tuple(cfg.table_xy))
        if cfg.shaft:
            _add_shaft(plant, cfg)
        rope = add_rope(plant, spec, scene_graph=scene_graph)
        welds, tcp = {}, {}
        for arm in arms:
            tool = plant.GetModelInstanceByName(f"{arm}_tool")
            gripper = plant.GetBodyByName("gripper", tool)
            frame = plant.GetFrameByName("tcp", tool)
            bodies = [gripper] + [plant.GetBodyByName(f"{s}_finger", tool) for s in ("left", "right")]
            welds[arm] = add_grasp_welds(plant, gripper, frame.GetFixedPoseInBodyFrame(), rope, cfg.grasp_depth,
                                         scene_graph, bodies)
            tcp[arm] = frame
        out.update(rope=rope, welds=welds, tcp=tcp)

    def postfinalize(builder, plant, scene_graph):
        rope = out["rope"]
        zeros = builder.AddNamedSystem("rope.straight", ConstantVectorSource(
            np.zeros(2 * plant.num_actuated_dofs(rope.instance))))
        builder.Connect(zeros.get_output_port(), plant.get_desired_state_input_port(rope.instance))
        if rope.driver_instance is not None:
            p = [*cfg.fixed_end_xy, cfg.table_height + spec.radius]
            hold = builder.AddNamedSystem("rope.fixed_end", ConstantVectorSource(np.r_[p, np.zeros(3)]))
            builder.Connect(hold.get_output_port(), plant.get_desired_state_input_port(rope.driver_instance))
        if cfg.camera:
            pcfg = PerceptionConfig(camera=cfg.camera_config, voxel_size=cfg.voxel_size)
            sensor = add_rope_camera(builder, scene_graph, pcfg.camera)
            cloud = builder.AddNamedSystem("rope.cloud", RopeCloud([int(b.index()) for b in rope.links], pcfg))
            builder.Connect(sensor.depth_image_32F_output_port(), cloud.GetInputPort("depth_image"))
            builder.Connect(sensor.label_image_output_port(), cloud.GetInputPort("label_image"))
            builder.ExportOutput(cloud.GetOutputPort("point_cloud"), "rope.point_cloud")
            builder.ExportOutput(cloud.GetOutputPort("occluder"), "rope.occluder")
            out["cloud"] = cloud

    diagram = make_station(cfg.station, meshcat, prefinalize=prefinalize, postfinalize=postfinalize)
    plant = diagram.GetSubsystemByName("plant")
    world = RopeWorld(config=cfg, plant=plant, rope=out["rope"], welds=out["welds"], tcp=out["tcp"], arms=arms,
                      cloud=out.get("cloud"))
    return diagram, world
