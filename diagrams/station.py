"""The FANUC station: MultibodyPlant (SAP, point contact tuned for a 15 µm fit) + SceneGraph, one or two LR Mate
200iD/7L arms with an F/T sensor and a tool (peg, gripper or none), the hole block, and per arm a Cartesian
controller driving the arm's stiff implicit joint PD.

Exported ports (arm prefix ``fanuc`` for one arm; ``fanuc_left``/``fanuc_right`` for two, sensors ``ft``/``ft_left``…)::

    fanuc.twist_command (in)     fanuc.wrench_command (in)    fanuc.compliance (in)
    fanuc.position_measured      fanuc.velocity_estimated     fanuc.position_commanded
    fanuc.X_WTcp (abstract)      fanuc.healthy                fanuc.gripper_width_command (in, gripper only)
    ft.wrench_sensor             ft.wrench_tcp                ft.X_MTcp (abstract)         ft.healthy
    ft.wrench_measured (the unfiltered true wrench, for evaluations only)
    plant.state  plant.contact_results  plant.body_poses  plant.reaction_forces  query_object

The controllers and sensors are periodic discrete systems (``controller_period``, 1 kHz by default) whose outputs
depend only on their own state, so the plant can step at 0.1 ms without calling Python every step.
"""

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import JointIndex, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, MatrixGain

import models
from leafsystems.sensing.cartesian_controller import CartesianConfig, CartesianController, add_gravity_feedforward
from leafsystems.sensing.ft_sensor import FtSensor, FtSensorConfig
from leafsystems.sensing.gripper import GripperCommand
from leafsystems.sensing.wrench import wrench_transform_to_tcp

__all__ = ["StationConfig", "HoleConfig", "PegConfig", "ObjectConfig", "make_station", "arm_names", "pose_from",
           "solve_station_ik",
           "place_arm", "initial_penetration"]


@dataclass
class HoleConfig:
    """The peg-hole testbed: block pose (the top face's bore centre sits ``base_height`` above ``xyz``)."""

    enabled: bool = True
    xyz: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.0])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    clearance_mm: float = 0.030  # diametral (H7/h7)
    chamfer_mm: float = 1.0
    depth_mm: float = 30.0
    segments: int = 96
    base_height: float = 0.25


@dataclass
class PegConfig:
    """The peg tool's tip (:class:`models.testbed.PegSpec`): ``edge_radius_mm`` the rounding of its edges (0: the
    sharp cylinder of Ch. 2's contact model), ``tip_chamfer_mm`` a 45° tip chamfer of that width (0: none),
    ``facets`` the sides of its collision polytope, ``edge_facets`` the facets of each rounded edge.  Ch. 3's peg
    (:mod:`diagrams.insertion_rig`) is chamfered and rounded; why the pegs differ: docs/derivations/peg_edge.md."""

    edge_radius_mm: float = 0.0
    tip_chamfer_mm: float = 0.0
    facets: int = 96
    edge_facets: int = 6

    def spec(self) -> "models.PegSpec":
        return models.PegSpec(edge_radius=self.edge_radius_mm * 1e-3, tip_chamfer=self.tip_chamfer_mm * 1e-3,
                              facets=self.facets, edge_facets=self.edge_facets)


@dataclass
class ObjectConfig:
    """A simple object: ``box`` (size = [x, y, z]) or ``cylinder`` (size = [radius, length]), welded or free."""

    name: str = "object"
    shape: str = "box"
    size: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.05])
    xyz: list[float] = field(default_factory=lambda: [0.5, 0.0, 0.025])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass: float = 0.1
    welded: bool = False
    mu: float = 0.8


@dataclass
class StationConfig:
    time_step: float = 1e-4  # s: 0.1 ms for the tight fit; 1 ms is enough without it
    controller_period: float = 1e-3
    arms: int = 1  # 1, or 2 facing each other along world x (rope work)
    arm_spacing: float = 1.5  # m between the two bases (their home TCPs 0.4 m apart)
    tool: str = "peg"  # "peg" | "gripper" | "none"
    mu: float = 0.3  # Coulomb friction of peg and hole (both, so the combined μ is this)
    contact_stiffness: float = 1e7  # N/m, point contact
    sap_near_rigid_threshold: float = 0.1
    # Home: TCP 0.15 m above the default hole's top face, tool z pointing down.
    q_home_deg: list[float] = field(default_factory=lambda: [0.0, 15.5663, -14.2043, 0.0, -60.2367, 0.0])
    joint_kp: list[float] = field(default_factory=lambda: [2e5, 2e5, 1e5, 2e4, 2e4, 5e3])  # N·m/rad, implicit PD
    joint_kd: list[float] = field(default_factory=lambda: [2e3, 2e3, 1e3, 1e2, 1e2, 2e1])  # N·m·s/rad
    hole: HoleConfig = field(default_factory=HoleConfig)
    peg: PegConfig = field(default_factory=PegConfig)
    objects: list[ObjectConfig] = field(default_factory=list)
    ft: FtSensorConfig = field(default_factory=FtSensorConfig)
    cartesian: CartesianConfig = field(default_factory=CartesianConfig)
    contact_arrows: bool = True


def arm_names(config: StationConfig) -> list[tuple[str, str]]:
    """[(arm prefix, F/T prefix)] for the configured number of arms."""
    if config.arms == 1:
        return [("fanuc", "ft")]
    if config.arms == 2:
        return [("fanuc_left", "ft_left"), ("fanuc_right", "ft_right")]
    raise ValueError(f"config.arms must be 1 or 2, got {config.arms}")


def pose_from(xyz, rpy_deg) -> RigidTransform:
    return RigidTransform(RollPitchYaw(np.radians(rpy_deg)), np.asarray(xyz, float))


def _check(config: StationConfig) -> None:
    if config.tool not in ("peg", "gripper", "none"):
        raise ValueError(f"config.tool must be 'peg', 'gripper' or 'none', got {config.tool!r}")
    if not (0 < config.time_step <= config.controller_period):
        raise ValueError(f"config.time_step must be in (0, controller_period], got {config.time_step}")
    ratio = config.controller_period / config.time_step
    if abs(ratio - round(ratio)) > 1e-9:
        raise ValueError("config.controller_period must be a whole multiple of config.time_step")
    for name in ("q_home_deg", "joint_kp", "joint_kd"):
        if len(getattr(config, name)) != 6:
            raise ValueError(f"config.{name} must have 6 entries")


def make_station(config: StationConfig = StationConfig(), meshcat: Meshcat | None = None, *,
                 prefinalize: Callable | None = None, postfinalize: Callable | None = None) -> Diagram:
    """Builds the station Diagram (see the module docstring for its ports).  ``meshcat`` is optional.

    Subsystems by name: ``plant``, ``scene_graph``, ``{arm}.controller``, ``{ft}`` (the FtSensor),
    ``meshcat_visualizer`` (with Meshcat); C++ helpers of the controller and sensor: ``{ft}.wrench_to_tcp`` (the
    exported ``{ft}.wrench_tcp``), ``{arm}.desired_state_demux`` (``{arm}.position_commanded``) and, for a tool
    without joints, ``{arm}.gravity_feedforward`` (+ ``_state``, ``_arm``: the plant's gravity feed-forward).

    Optional callbacks for extra models (e.g. a rope, whose PD actuators need their desired-state port fed):
    ``prefinalize(plant, scene_graph)`` runs just before ``plant.Finalize()`` (add bodies, joints, constraints,
    collision filters); ``postfinalize(builder, plant, scene_graph)`` runs after it, before ``builder.Build()``
    (add and connect systems, e.g. cameras; export ports with ``builder.ExportOutput``).
    """
    _check(config)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=config.time_step, contact_model="point", discrete_contact_approximation="sap",
        sap_near_rigid_threshold=config.sap_near_rigid_threshold), builder)
    arms = []
    for i, (arm, ft) in enumerate(arm_names(config)):
        X_WB = RigidTransform() if i == 0 else pose_from([config.arm_spacing, 0, 0], [0, 0, 180])
        instance = models.add_fanuc(plant, arm, X_WB)
        tool_instance = plant.AddModelInstance(f"{arm}_tool")
        sensor = models.add_ft_sensor(plant, plant.GetFrameByName("tool0", instance), tool_instance, mu=config.mu)
        weld, tcp, tool_bodies = _add_tool(plant, config, sensor, tool_instance)
        arms.append((arm, ft, instance, tool_instance, weld, tcp, tool_bodies))
    if config.hole.enabled:
        h = config.hole
        spec = models.HoleSpec(clearance=h.clearance_mm * 1e-3, chamfer=h.chamfer_mm * 1e-3, depth=h.depth_mm * 1e-3,
                               segments=h.segments, base_height=h.base_height)
        models.add_hole_block(plant, plant.AddModelInstance("hole"), pose_from(h.xyz, h.rpy_deg), spec=spec,
                              mu=config.mu, stiffness=config.contact_stiffness)
    for obj in config.objects:
        _add_object(plant, obj)
    for arm, *_ in arms:
        instance = plant.GetModelInstanceByName(arm)
        for k, j in enumerate(models.FANUC_JOINTS):
            actuator = plant.GetJointActuatorByName(j, instance)
            actuator.set_controller_gains(PdControllerGains(p=config.joint_kp[k], d=config.joint_kd[k]))
    _filter_arm_self_collisions(plant, scene_graph, [(a[2], a[3]) for a in arms])
    if prefinalize is not None:
        prefinalize(plant, scene_graph)
    plant.Finalize()
    if postfinalize is not None:
        postfinalize(builder, plant, scene_graph)

    q_home = np.radians(config.q_home_deg)
    for arm, ft, instance, tool_instance, weld, tcp, tool_bodies in arms:
        plant.SetDefaultPositions(instance, q_home)
        controller = builder.AddNamedSystem(f"{arm}.controller",
                                            CartesianController(plant, instance, tcp, q_home, config.cartesian))
        sensor = builder.AddNamedSystem(ft, FtSensor(plant, weld, tcp, config.ft, tool_bodies))
        builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
        builder.Connect(plant.get_state_output_port(), sensor.GetInputPort("state"))
        builder.Connect(plant.get_state_output_port(), controller.GetInputPort("state"))
        # The sensor's wrench_tcp, the controller's position_commanded and (without carried joints) its τ_g(q_d) as
        # C++ systems on their state outputs (the same values without a Python call per period): Eq. (3.1) as a
        # 6 × 6 gain, q_d as the first half of [q_d; q̇_d], τ_g by InverseDynamics.
        to_tcp = builder.AddNamedSystem(f"{ft}.wrench_to_tcp", MatrixGain(wrench_transform_to_tcp(sensor.X_MTcp)))
        builder.Connect(sensor.GetOutputPort("wrench_sensor"), to_tcp.get_input_port())
        builder.Connect(to_tcp.get_output_port(), controller.GetInputPort("wrench_tcp"))
        desired = builder.AddNamedSystem(f"{arm}.desired_state_demux", Demultiplexer([6, 6]))
        builder.Connect(controller.GetOutputPort("desired_state"), desired.get_input_port())
        builder.Connect(controller.GetOutputPort("desired_state"), plant.get_desired_state_input_port(instance))
        if controller.gravity_from_q_d:
            feedforward = add_gravity_feedforward(builder, controller, f"{arm}.gravity_feedforward")
        else:
            feedforward = controller.GetOutputPort("feedforward_torque")
        builder.Connect(feedforward, plant.get_actuation_input_port(instance))
        for port in ("twist_command", "wrench_command", "compliance"):
            builder.ExportInput(controller.GetInputPort(port), f"{arm}.{port}")
        builder.ExportOutput(desired.get_output_port(0), f"{arm}.position_commanded")
        for port in ("X_WTcp", "healthy"):
            builder.ExportOutput(controller.GetOutputPort(port), f"{arm}.{port}")
        _export_arm_state(builder, plant, instance, arm)
        if config.tool == "gripper":
            gripper = builder.AddNamedSystem(f"{arm}.gripper_command", GripperCommand())
            builder.Connect(gripper.GetOutputPort("desired_state"), plant.get_desired_state_input_port(tool_instance))
            builder.ExportInput(gripper.GetInputPort("width_command"), f"{arm}.gripper_width_command")
        for port in ("wrench_sensor", "wrench_tcp", "X_MTcp", "healthy", "wrench_measured"):
            builder.ExportOutput((to_tcp.get_output_port() if port == "wrench_tcp" else sensor.GetOutputPort(port)),
                                 f"{ft}.{port}")

    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_contact_results_output_port(), "plant.contact_results")
    builder.ExportOutput(plant.get_body_poses_output_port(), "plant.body_poses")
    builder.ExportOutput(plant.get_reaction_forces_output_port(), "plant.reaction_forces")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration, prefix="station"))
        visualizer.set_name("meshcat_visualizer")
        if config.contact_arrows:
            ContactVisualizer.AddToBuilder(builder, plant, meshcat, ContactVisualizerParams(
                newtons_per_meter=200.0, radius=0.001)).set_name("contact_visualizer")
    diagram = builder.Build()
    diagram.set_name("fanuc_station")
    return diagram


def _add_tool(plant, config: StationConfig, sensor, tool_instance):
    """The tool behind the sensor; returns (F/T weld joint, TCP frame, bodies carried by the sensor)."""
    if config.tool == "peg":
        body, weld, tcp = models.add_peg(plant, sensor, tool_instance, spec=config.peg.spec(), mu=config.mu,
                                         stiffness=config.contact_stiffness)
        return weld, tcp, [body]
    if config.tool == "gripper":
        mount = plant.AddFrame(_fixed(plant, "gripper_mount", sensor, _x_z(models.FtSensorSpec().thickness)))
        body, tcp = models.add_gripper(plant, mount, tool_instance)
        weld = _weld_of(plant, body)
        fingers = [plant.GetBodyByName(f"{s}_finger", tool_instance) for s in ("left", "right")]
        for j in ("left_finger_joint", "right_finger_joint"):
            plant.GetJointActuatorByName(j.replace("joint", "actuator"), tool_instance).set_controller_gains(
                PdControllerGains(p=2000.0, d=20.0))
        return weld, tcp, [body, *fingers]
    # No tool: a flange plate so the sensor still has a child to weigh (a bare Mini45 reading zero contact).
    from pydrake.multibody.tree import SpatialInertia

    plate = plant.AddRigidBody("tool", tool_instance, SpatialInertia.SolidCylinderWithDensity(
        2700.0, 0.02, 0.002, [0, 0, 1]).Shift([0, 0, -0.001]))
    weld = plant.WeldFrames(sensor.body_frame(), plate.body_frame(), _x_z(models.FtSensorSpec().thickness))
    tcp = plant.AddFrame(_fixed(plant, "tcp", plate, RigidTransform()))
    return weld, tcp, [plate]


def _x_z(z: float) -> RigidTransform:
    return RigidTransform([0.0, 0.0, z])


def _fixed(plant, name, body, X_BF):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), X_BF)


def _weld_of(plant, child_body):
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if joint.child_body().index() == child_body.index() and joint.type_name() == "weld":
            return joint
    raise RuntimeError(f"no weld joint for {child_body.name()}")


def _add_object(plant, obj: ObjectConfig) -> None:
    from pydrake.geometry import Box, Cylinder
    from pydrake.multibody.tree import SpatialInertia

    instance = plant.AddModelInstance(obj.name)
    if obj.shape == "box":
        shape = Box(*obj.size)
        M = SpatialInertia.SolidBoxWithMass(obj.mass, *obj.size)
    elif obj.shape == "cylinder":
        shape = Cylinder(*obj.size)
        M = SpatialInertia.SolidCylinderWithMass(obj.mass, obj.size[0], obj.size[1], [0, 0, 1])
    else:
        raise ValueError(f"objects[{obj.name}].shape must be 'box' or 'cylinder', got {obj.shape!r}")
    body = plant.AddRigidBody(obj.name, instance, M)
    plant.RegisterVisualGeometry(body, RigidTransform(), shape, f"{obj.name}_visual", [0.8, 0.4, 0.2, 1.0])
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"{obj.name}_collision",
                                    models.testbed.contact_properties(obj.mu, 1e6))
    X = pose_from(obj.xyz, obj.rpy_deg)
    if obj.welded:
        plant.WeldFrames(plant.world_frame(), body.body_frame(), X)
    else:
        plant.SetDefaultFreeBodyPose(body, X)


def _filter_arm_self_collisions(plant, scene_graph, arm_tool_pairs) -> None:
    """The arms' box geometry overlaps at the joints: filter collisions within each (arm, tool) pair."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    for pair in arm_tool_pairs:
        ids = [g for inst in pair for b in plant.GetBodyIndices(inst)
               for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))


def _export_arm_state(builder, plant, instance, arm: str) -> None:
    from pydrake.systems.primitives import Demultiplexer

    demux = builder.AddNamedSystem(f"{arm}.state_demux", Demultiplexer([6, 6]))
    builder.Connect(plant.get_state_output_port(instance), demux.get_input_port())
    builder.ExportOutput(demux.get_output_port(0), f"{arm}.position_measured")
    builder.ExportOutput(demux.get_output_port(1), f"{arm}.velocity_estimated")


def solve_station_ik(plant, X_WT_goal: RigidTransform, q_guess, arm: str = "fanuc") -> np.ndarray:
    """Joint positions (6,) of ``arm`` putting its tool's ``tcp`` frame at ``X_WT_goal`` (Drake
    ``InverseKinematics`` within the joint limits, seeded at ``q_guess``); RuntimeError if it fails."""
    from pydrake.math import RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    instance = plant.GetModelInstanceByName(arm)
    tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName(f"{arm}_tool"))
    ik = InverseKinematics(plant, with_joint_limits=True)
    p = X_WT_goal.translation()
    ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p - 1e-9, p + 1e-9)
    ik.AddOrientationConstraint(plant.world_frame(), X_WT_goal.rotation(), tcp, RotationMatrix(), 1e-9)
    q0 = np.zeros(plant.num_positions())
    plant.SetPositionsInArray(instance, q_guess, q0)
    result = Solve(ik.prog(), q0)
    if not result.is_success():
        raise RuntimeError(f"station IK failed for the TCP pose {X_WT_goal}")
    return plant.GetPositionsFromArray(instance, result.GetSolution(ik.q()))


def place_arm(station: Diagram, root_context, q, arm: str = "fanuc") -> None:
    """Sets ``arm``'s joint positions to ``q`` (6,) in the plant and resets its controller's commanded q_d to them
    (otherwise the servo pulls the arm back to its previous command)."""
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(root_context), plant.GetModelInstanceByName(arm), q)
    controller = station.GetSubsystemByName(f"{arm}.controller")
    controller.set_commanded_positions(controller.GetMyMutableContextFromRoot(root_context), q)


def initial_penetration(station: Diagram, root_context) -> float:
    """Deepest point-pair penetration (m) of the current poses (0 if nothing touches)."""
    query = station.GetOutputPort("query_object").Eval(station.GetMyContextFromRoot(root_context))
    return max((p.depth for p in query.ComputePointPairPenetration()), default=0.0)
