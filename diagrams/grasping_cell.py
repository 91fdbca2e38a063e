"""The grasping cell of dissertation Ch. 5 (Fig. 5.3): the FANUC with the WSG-50-size parallel gripper, a table, one
procedural object (:mod:`models.objects`) resting on it, two calibrated depth cameras looking at the workspace from
either side, the perception systems (background mask → Drake ``DepthImageToPointCloud`` → fusion), and a
:class:`leafsystems.sensing.pose_follower.PoseFollower` driving the station's twist interface.

It is :func:`diagrams.station.make_station` with its ``prefinalize``/``postfinalize`` callbacks (table, object,
finger pads, cameras), wrapped with the follower in an outer diagram.  Without ``robot`` it is the same table,
object and cameras alone (for classification runs and the grasp database, no arm to simulate).

Grasps are friction grasps: no weld. Point contact gives one contact point per geometry pair, so a finger's box alone
would hold an object at one point and let it swing about the grasp axis; each finger therefore carries a grid of small
compliant spheres protruding ``pad_protrusion`` from its inner face (a pressure patch of points: the soft fingers the
rating of Eq. 5.9 assumes), registered in ``prefinalize`` on the gripper's finger bodies. The finger PD gains are raised
to ``finger_kp``: the jaws close on the object (width command 0, the finger actuators' 80 N at most) and then hold it
with a set force kp·(q − q_d) from the measured width (:meth:`GraspingCell.grip_width`).

Camera faults (``GraspingCellConfig.camera_faults``, off by default; off, the diagram is the one without them): a
:class:`leafsystems.sensing.camera_faults.CameraFaults` per camera (stream = the camera's index, frames every
``camera_period``) between its ``DepthImageToPointCloud`` and the fusion drops frames; :meth:`GraspingCell.capture`
then waits for the next frame of a camera whose frame was dropped, up to ``capture_frames`` frames, and fuses what
arrived (one camera's cloud if the other's never did).  Delays are refused here: the capture is one shot of a scene at
rest, where a stale frame is the same cloud.  The empty-workspace capture (:meth:`GraspingCell.capture_background`)
reads the cameras directly: it is taken at set-up, where a missed frame is simply taken again.

Frames: the pinch frame G of a grasp (:mod:`models.objects`: x_G the closing axis, z_G the approach) sits
``pinch_above_tip`` behind the fingertips on the TCP's axis: X_TcpG = [I, (0, 0, d)] with
d = tip_below_tcp − pinch_above_tip (:class:`leafsystems.grasping.refinement.GripperGeometry`).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo
from pydrake.trajectories import PiecewisePose

from diagrams.cameras import add_depth_camera, look_at
from diagrams.station import HoleConfig, StationConfig, make_station
from leafsystems.grasping.cloud_system import BackgroundMask, CloudFusion
from leafsystems.grasping.refinement import GripperGeometry
from leafsystems.grasping.segmentation import SegmentationConfig, fuse_clouds
from leafsystems.sensing.camera_faults import CameraFaultConfig, CameraFaults
from leafsystems.sensing.cartesian_controller import CartesianConfig
from leafsystems.sensing.ft_sensor import FtSensorConfig
from leafsystems.sensing.gripper import MAX_WIDTH
from leafsystems.sensing.pose_follower import PoseFollower
from models.objects import ObjectSpec, add_object
from models.rope import add_table
from models.testbed import contact_properties

__all__ = ["CameraSpec", "GraspingCellConfig", "GraspingCell", "grasping_station"]


def grasping_station(time_step: float = 1e-3) -> StationConfig:
    """One gripper arm, plant and controllers at ``time_step`` (1 ms: no tight fit here), no hole block."""
    return StationConfig(time_step=time_step, controller_period=time_step, tool="gripper",
                         hole=HoleConfig(enabled=False), cartesian=CartesianConfig(period=time_step),
                         ft=FtSensorConfig(period=time_step), contact_arrows=False)


@dataclass
class CameraSpec:
    """A pinhole depth camera at ``eye`` looking at ``target`` (world, m), ``fov_y_deg`` vertical field of view."""

    eye: list[float] = field(default_factory=lambda: [0.6, -0.5, 0.5])
    target: list[float] = field(default_factory=lambda: [0.6, 0.0, 0.0])
    width: int = 640
    height: int = 480
    fov_y_deg: float = 50.0
    near: float = 0.2
    far: float = 2.0

    def X_WC(self) -> RigidTransform:
        return look_at(self.eye, self.target)

    def info(self) -> CameraInfo:
        return CameraInfo(self.width, self.height, np.radians(self.fov_y_deg))


@dataclass
class GraspingCellConfig:
    """The cell (SI units).

    ``station``: the arm (default :func:`grasping_station`). The table top is at ``table_height``, centred at
    ``table_center``; ``cameras`` look at the workspace from two sides (Fig. 5.3). ``finger_kp`` / ``finger_kd``: the
    finger PD gains (N/m, N·s/m); ``pad_*``: the sphere grid on each finger's inner face (radius, protrusion, m;
    point-contact stiffness, N/m: a compliant rubber pad, so that a few degrees of misalignment still load every row;
    rows as heights of the sphere centres above the fingertip, m; columns across the finger, m). ``pinch_above_tip``:
    the grasp centre's height above the fingertips (m). ``object_mu``: Coulomb friction of the objects.
    """

    station: StationConfig = field(default_factory=grasping_station)
    table_height: float = 0.0
    table_center: list[float] = field(default_factory=lambda: [0.65, 0.0])
    table_size: list[float] = field(default_factory=lambda: [1.0, 1.0])
    table_mu: float = 0.5
    cameras: list[CameraSpec] = field(default_factory=lambda: [
        CameraSpec(eye=[0.62, -0.52, 0.52]), CameraSpec(eye=[0.62, 0.52, 0.52])])
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    finger_kp: float = 8000.0
    finger_kd: float = 60.0
    finger_mu: float = 1.0
    pad_radius: float = 0.003
    pad_protrusion: float = 0.0025
    pad_stiffness: float = 30000.0
    pad_rows: list[float] = field(default_factory=lambda: [0.003, 0.006, 0.010, 0.015, 0.021, 0.028, 0.038, 0.05])
    pad_columns: list[float] = field(default_factory=lambda: [-0.009, -0.0045, 0.0, 0.0045, 0.009])
    pinch_above_tip: float = 0.008
    object_mu: float = 0.6
    camera_faults: CameraFaultConfig = field(default_factory=CameraFaultConfig)  # off by default (module docstring)
    camera_period: float = 1.0 / 30.0  # s, the cameras' frame period (the faults' frame clock)
    capture_frames: int = 3  # with camera faults: frames a capture waits for each camera


class GraspingCell:
    """The cell's diagram, simulator and the operations of a grasp trial (module docstring).

    ``spec`` is the object (None: an empty workspace).  ``robot=False`` builds table, object and cameras only.
    """

    def __init__(self, cfg: GraspingCellConfig | None = None, spec: ObjectSpec | None = None, meshcat=None,
                 robot: bool = True):
        self.cfg = GraspingCellConfig() if cfg is None else cfg
        self.cfg.segmentation.validate()
        self.cfg.camera_faults.validate()
        if self.cfg.camera_faults.delay_frames > 0:
            raise ValueError("GraspingCellConfig.camera_faults.delay_frames must be 0: the capture is one shot of a "
                             "scene at rest, where a delayed frame is the same cloud (module docstring)")
        if not (np.isfinite(self.cfg.camera_period) and self.cfg.camera_period > 0):
            raise ValueError(f"GraspingCellConfig.camera_period must be > 0 (s), got {self.cfg.camera_period!r}")
        if not (isinstance(self.cfg.capture_frames, int) and self.cfg.capture_frames >= 1):
            raise ValueError(f"GraspingCellConfig.capture_frames must be an integer >= 1, got "
                             f"{self.cfg.capture_frames!r}")
        if len(self.cfg.cameras) < 1:
            raise ValueError("GraspingCellConfig.cameras must list at least one camera")
        self.spec, self.robot, self.meshcat = spec, robot, meshcat
        out: dict = {}
        if robot:
            if self.cfg.station.tool != "gripper":
                raise ValueError(f"cfg.station.tool must be 'gripper', got {self.cfg.station.tool!r}")
            station = make_station(self.cfg.station, meshcat, prefinalize=lambda p, sg: self._prefinalize(p, sg, out),
                                   postfinalize=lambda b, p, sg: self._postfinalize(b, p, sg, out))
        else:
            station = self._bare_scene(out, meshcat)
        b = DiagramBuilder()
        self.station = b.AddNamedSystem("station", station)
        self.plant = station.GetSubsystemByName("plant")
        self.follower = None
        if robot:
            period = self.cfg.station.controller_period
            self.follower = b.AddNamedSystem("follower", PoseFollower(period, gain=5.0, max_speed=0.25,
                                                                      max_angular_speed=1.2))
            b.Connect(self.station.GetOutputPort("fanuc.X_WTcp"), self.follower.GetInputPort("X_WTcp"))
            b.Connect(self.follower.GetOutputPort("twist_command"), self.station.GetInputPort("fanuc.twist_command"))
        self.diagram = b.Build()
        self.sim = Simulator(self.diagram)
        self.root = self.sim.get_mutable_context()
        self.pc = self.plant.GetMyMutableContextFromRoot(self.root)
        self.body = self.plant.GetBodyByName("object") if spec is not None else None
        self.masks = [station.GetSubsystemByName(f"camera_{i}.mask") for i in range(len(self.cfg.cameras))]
        self.fusion = station.GetSubsystemByName("cloud.fusion")
        self.sensors = [station.GetSubsystemByName(f"camera_{i}") for i in range(len(self.cfg.cameras))]
        self.camera_faults = [station.GetSubsystemByName(f"camera_{i}.faults") for i in range(len(self.cfg.cameras))] \
            if self.cfg.camera_faults.enabled else []
        if robot:
            sctx = self.station.GetMyContextFromRoot(self.root)
            for port, v in (("fanuc.wrench_command", np.zeros(6)), ("fanuc.compliance", np.zeros(6)),
                            ("fanuc.gripper_width_command", [MAX_WIDTH])):
                self.station.GetInputPort(port).FixValue(sctx, v)
            self.instance = self.plant.GetModelInstanceByName("fanuc")
            self.tcp = self.plant.GetFrameByName("tcp", self.plant.GetModelInstanceByName("fanuc_tool"))
            self.gripper = self.plant.GetBodyByName("gripper")
            self.q_home = self.plant.GetPositions(self.pc, self.instance).copy()
        self.geometry = GripperGeometry(pinch_above_tip=self.cfg.pinch_above_tip,
                                        pad_protrusion=self.cfg.pad_protrusion)
        self.X_TcpG = RigidTransform(self.geometry.X_TcpG())

    # ------------------------------------------------------------------------------------------------ building

    def _add_world(self, plant, scene_graph) -> None:
        c = self.cfg
        add_table(plant, height=c.table_height, size=tuple(c.table_size), mu=c.table_mu,
                  center_xy=tuple(c.table_center))
        if self.spec is not None:
            self.spec.mu = c.object_mu
            add_object(plant, self.spec, "object")

    def _prefinalize(self, plant, scene_graph, out) -> None:
        c = self.cfg
        self._add_world(plant, scene_graph)
        tool = plant.GetModelInstanceByName("fanuc_tool")
        for j in ("left_finger_actuator", "right_finger_actuator"):
            plant.GetJointActuatorByName(j, tool).set_controller_gains(PdControllerGains(p=c.finger_kp, d=c.finger_kd))
        props = contact_properties(c.finger_mu, c.pad_stiffness)
        half_x, half_z = GripperGeometry().finger[0] / 2, GripperGeometry().finger[2] / 2
        for side, sign in (("left", -1.0), ("right", 1.0)):
            finger = plant.GetBodyByName(f"{side}_finger", tool)
            x = -sign * (half_x - c.pad_radius + c.pad_protrusion)  # the inner face is on the gripper's centre side
            for i, h in enumerate(c.pad_rows):
                for j, y in enumerate(c.pad_columns):
                    plant.RegisterCollisionGeometry(finger, RigidTransform([x, y, half_z - h]), Sphere(c.pad_radius),
                                                    f"{side}_pad_{i}_{j}", props)
        # the gripper's own geometries (pads included) and the arm's never collide with each other
        ids = [g for inst in (plant.GetModelInstanceByName("fanuc"), tool) for b in plant.GetBodyIndices(inst)
               for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))

    def _postfinalize(self, builder, plant, scene_graph, out) -> None:
        c = self.cfg
        fusion = builder.AddNamedSystem("cloud.fusion", CloudFusion(len(c.cameras), c.segmentation.workspace_lo,
                                                                    c.segmentation.workspace_hi))
        for i, cam in enumerate(c.cameras):
            sensor = add_depth_camera(builder, scene_graph, cam.X_WC(), cam.info(), cam.near, cam.far, f"camera_{i}")
            mask = builder.AddNamedSystem(f"camera_{i}.mask", BackgroundMask(cam.width, cam.height,
                                                                            c.segmentation.min_height))
            dipc = builder.AddNamedSystem(f"camera_{i}.points", DepthImageToPointCloud(cam.info(),
                                                                                      fields=BaseField.kXYZs))
            builder.Connect(sensor.depth_image_32F_output_port(), mask.GetInputPort("depth_image"))
            builder.Connect(mask.GetOutputPort("depth_image"), dipc.depth_image_input_port())
            builder.Connect(sensor.body_pose_in_world_output_port(), dipc.camera_pose_input_port())
            cloud = dipc.point_cloud_output_port()
            if c.camera_faults.enabled:
                faults = builder.AddNamedSystem(f"camera_{i}.faults", CameraFaults(c.camera_faults, c.camera_period,
                                                                                  stream=i))
                builder.Connect(cloud, faults.GetInputPort("point_cloud"))
                cloud = faults.GetOutputPort("point_cloud")
            builder.Connect(cloud, fusion.GetInputPort(f"point_cloud_{i}"))
        builder.ExportOutput(fusion.GetOutputPort("point_cloud"), "cloud.point_cloud")

    def _bare_scene(self, out, meshcat):
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        b = DiagramBuilder()
        plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=self.cfg.station.time_step), b)
        self._add_world(plant, sg)
        plant.Finalize()
        self._postfinalize(b, plant, sg, out)
        if meshcat is not None:
            MeshcatVisualizer.AddToBuilder(b, sg, meshcat, MeshcatVisualizerParams(
                role=Role.kIllustration, prefix="station")).set_name("meshcat_visualizer")
        d = b.Build()
        d.set_name("grasping_scene")
        return d

    # ------------------------------------------------------------------------------------------------ the object

    def place_object(self, X_WO: RigidTransform) -> None:
        """Puts the object at ``X_WO`` at rest."""
        if self.body is None:
            raise ValueError("the cell has no object (spec=None)")
        self.plant.SetFreeBodyPose(self.pc, self.body, X_WO)
        self.plant.SetFreeBodySpatialVelocity(self.pc, self.body, _zero_velocity())

    def object_pose(self) -> RigidTransform:
        return self.body.EvalPoseInWorld(self.pc)

    # ------------------------------------------------------------------------------------------------ perception

    def depth_images(self) -> list:
        """Each camera's depth image (H, W) float32, m (+inf where nothing is seen)."""
        out = []
        for s in self.sensors:
            img = s.depth_image_32F_output_port().Eval(s.GetMyContextFromRoot(self.root))
            out.append(np.asarray(img.data, dtype=np.float32)[:, :, 0].copy())
        return out

    def capture_background(self) -> None:
        """The empty-workspace capture (Fig. 5.4b): the object moved out of view for the render, then put back."""
        X = self.object_pose() if self.body is not None else None
        if X is not None:
            self.plant.SetFreeBodyPose(self.pc, self.body, RigidTransform([20.0, 20.0, -20.0]))
        for m, d in zip(self.masks, self.depth_images()):
            m.set_background(m.GetMyMutableContextFromRoot(self.root), d)
        if X is not None:
            self.place_object(X)

    def cloud(self) -> np.ndarray:
        """The fused foreground cloud (K, 3), world frame, m (before down-sampling and clustering)."""
        return self.fusion.points(self.fusion.GetMyContextFromRoot(self.root))

    def capture(self) -> tuple[np.ndarray, dict]:
        """The fused foreground cloud (K, 3) (world, m) a trial works on, and what the capture met.

        Without camera faults: :meth:`cloud` now, {"frames": 1, "dropped": 0, "cameras": n}.  With them: each camera
        whose current frame is dropped is read again at its next frame (the simulation advanced by
        ``camera_period``), up to ``capture_frames`` frames; the clouds that arrived are fused (none: an empty
        cloud).  The dict gives the frames waited over ("frames"), the dropped frames met ("dropped") and the cameras
        whose cloud was fused ("cameras")."""
        n = len(self.cfg.cameras)
        if not self.camera_faults:
            return self.cloud(), {"frames": 1, "dropped": 0, "cameras": n}
        got, dropped, frames = [None] * n, 0, 0
        for frames in range(1, self.cfg.capture_frames + 1):
            for i, f in enumerate(self.camera_faults):
                if got[i] is None:
                    fctx = f.GetMyContextFromRoot(self.root)
                    if f.GetOutputPort("healthy").Eval(fctx)[0] > 0.5:
                        got[i] = f.GetOutputPort("point_cloud").Eval(fctx).xyzs().T
                    else:
                        dropped += 1
            if all(g is not None for g in got) or frames == self.cfg.capture_frames:
                break
            self.advance(self.cfg.camera_period)
        seg = self.cfg.segmentation
        P = fuse_clouds([g for g in got if g is not None], seg.workspace_lo, seg.workspace_hi)
        return P, {"frames": frames, "dropped": dropped, "cameras": sum(g is not None for g in got)}

    # ------------------------------------------------------------------------------------------------ the arm

    def X_WTcp(self) -> RigidTransform:
        return self.tcp.CalcPoseInWorld(self.pc)

    def X_WG(self) -> RigidTransform:
        """The pinch frame G of the gripper (module docstring) in the world."""
        return self.X_WTcp() @ self.X_TcpG

    def tcp_of(self, X_WG) -> RigidTransform:
        """The TCP pose that puts the pinch frame at ``X_WG`` (RigidTransform or (4, 4))."""
        X_WG = X_WG if isinstance(X_WG, RigidTransform) else RigidTransform(np.asarray(X_WG, float))
        return X_WG @ self.X_TcpG.inverse()

    def solve_ik(self, X_WTcp: RigidTransform, q_seed=None, tol: float = 1e-6):
        """Joint positions (6,) for the TCP pose (Drake ``InverseKinematics`` 0.1 rad inside the joint limits, seeded
        at ``q_seed``, default home), or None if it fails.

        Like :func:`diagrams.station.solve_station_ik`, but seeded with the plant's current positions elsewhere (the
        object's free body, the fingers; no constraint involves them): seeding them with zeros, as that function
        does, hands SNOPT a zero quaternion; and with a cost |q - q_home|² that picks the solution nearest home.
        """
        from pydrake.math import RotationMatrix
        from pydrake.multibody.inverse_kinematics import InverseKinematics
        from pydrake.solvers import Solve

        q0 = self.plant.GetPositions(self.pc).copy()
        self.plant.SetPositionsInArray(self.instance, self.q_home if q_seed is None else np.asarray(q_seed), q0)
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        q = ik.q()
        # the arm's joints 0.1 rad inside their limits (the differential IK slows down at a limit)
        idx = self.plant.GetPositionsFromArray(self.instance, np.arange(len(q0))).astype(int)
        lo = self.plant.GetPositionLowerLimits()[idx] + 0.1
        hi = self.plant.GetPositionUpperLimits()[idx] - 0.1
        ik.prog().AddBoundingBoxConstraint(lo, hi, q[idx])
        # among the solutions, the one nearest home (no wrist flips: the differential IK must track the way there)
        q_ref = q0.copy()
        self.plant.SetPositionsInArray(self.instance, self.q_home, q_ref)
        ik.prog().AddQuadraticErrorCost(np.eye(len(q0)), q_ref, q)
        p = X_WTcp.translation()
        ik.AddPositionConstraint(self.tcp, np.zeros(3), self.plant.world_frame(), p - tol, p + tol)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WTcp.rotation(), self.tcp, RotationMatrix(), tol)
        result = Solve(ik.prog(), q0)
        if not result.is_success():
            return None
        return self.plant.GetPositionsFromArray(self.instance, result.GetSolution(q))

    def reachable(self, waypoints, clearance: float = 0.01) -> bool:
        """f_IK's complement for (5.10): every pose of the pinch frame in ``waypoints`` (K, 4, 4) (e.g. above the
        pre-grasp, the pre-grasp, the grasp, the lift: :func:`leafsystems.grasping.refinement.approach_waypoints`)
        has an IK solution, each seeded with the previous one (the first from home), and the arm's links keep
        ``clearance`` (m) from the table there and on the joint-space line from home to the first (the links'
        collision hulls; the gripper against table and object is the refinement's test)."""
        q, qs = self.q_home, []
        for X in np.asarray(waypoints, float):
            q = self.solve_ik(self.tcp_of(X), q)
            if q is None:
                return False
            qs.append(q)
        path = [(1 - s) * self.q_home + s * qs[0] for s in np.linspace(0.0, 1.0, 6)[1:-1]]
        return all(self.table_distance(q) >= clearance for q in path + qs)

    def table_distance(self, q, max_distance: float = 0.05) -> float:
        """The least distance (m) between the arm's links (at joint positions q (6,)) and the table, capped at
        ``max_distance`` (negative: penetration); the gripper is the refinement's box test."""
        if not hasattr(self, "_scratch"):
            self._scratch = self.diagram.CreateDefaultContext()
            arm = {g for b in self.plant.GetBodyIndices(self.instance)
                   for g in self.plant.GetCollisionGeometriesForBody(self.plant.get_body(b))}
            table = set(self.plant.GetCollisionGeometriesForBody(self.plant.GetBodyByName("table")))
            self._pairs = (arm, table)
        ctx = self._scratch
        pctx = self.plant.GetMyMutableContextFromRoot(ctx)
        self.plant.SetPositions(pctx, self.instance, np.asarray(q, float))
        query = self.station.GetOutputPort("query_object").Eval(self.station.GetMyContextFromRoot(ctx))
        arm, table = self._pairs
        best = max_distance
        for a in arm:
            for t in table:
                d = float(query.ComputeSignedDistancePairClosestPoints(a, t).distance)
                best = min(best, d)
        return best

    def go_home(self) -> None:
        """Arm at home, at rest, follower idle, jaws open."""
        self.plant.SetPositions(self.pc, self.instance, self.q_home)
        self.plant.SetVelocities(self.pc, self.instance, np.zeros(6))
        ctrl = self.station.GetSubsystemByName("fanuc.controller")
        ctrl.set_commanded_positions(ctrl.GetMyMutableContextFromRoot(self.root), self.q_home)
        self.follower.set_trajectory(self.follower.GetMyMutableContextFromRoot(self.root), None, self.now())
        self.set_width(MAX_WIDTH)

    def set_width(self, width: float) -> None:
        """The jaws' width command (m, clipped to [0, 0.11] by the gripper)."""
        self.station.GetInputPort("fanuc.gripper_width_command").FixValue(
            self.station.GetMyContextFromRoot(self.root), [float(width)])

    def grip_width(self, width_estimate: float, force: float = 40.0) -> float:
        """The width command that closes on an object ``width_estimate`` wide (m) with ``force`` per finger (N):
        kp·(q − q_d) = force with q = width/2 (fingers centred), clamped at 0 (thin objects get less)."""
        return max(0.0, float(width_estimate) - 2.0 * force / self.cfg.finger_kp)

    def finger_width(self) -> float:
        """The jaws' current opening (m): the sum of the finger joints' positions."""
        tool = self.plant.GetModelInstanceByName("fanuc_tool")
        return float(sum(self.plant.GetJointByName(j, tool).get_translation(self.pc)
                         for j in ("left_finger_joint", "right_finger_joint")))

    def tool_force_world(self) -> np.ndarray:
        """The wrist F/T sensor's force (N, world frame, (3,)): its ``ft.wrench_tcp`` reading (tool weight
        compensated, filtered) turned into the world by the TCP's measured orientation."""
        w = self.station.GetOutputPort("ft.wrench_tcp").Eval(self.station.GetMyContextFromRoot(self.root))
        return self.X_WTcp().rotation().matrix() @ np.asarray(w, float)[3:]

    def return_home(self, joint_speed: float = 1.0) -> None:
        """Jaws open, then the joint-space line from the current joints home (followed as TCP poses through the
        twist interface, as the way in, at most ``joint_speed`` rad/s)."""
        self.set_width(MAX_WIDTH)
        self.advance(0.3)
        q0 = self.plant.GetPositions(self.pc, self.instance).copy()
        poses = self._joint_line_poses(q0, self.q_home, 20)
        t = max(float(np.max(np.abs(self.q_home - q0))) / joint_speed, 0.5)
        self.follow(poses, np.linspace(0.0, t, len(poses)), settle=0.3)

    def follow(self, poses, times, settle: float = 0.2) -> None:
        """Tracks the TCP poses (list of RigidTransform) at ``times`` (s, from now; increasing), then ``settle`` s."""
        t0 = self.now()
        traj = PiecewisePose.MakeLinear(list(np.asarray(times, float)), list(poses))
        self.follower.set_trajectory(self.follower.GetMyMutableContextFromRoot(self.root), traj, t0 - times[0])
        self.advance(times[-1] - times[0] + settle)

    def execute_grasp(self, waypoints, opening: float, width: float, force: float = 40.0, speed: float = 0.25,
                      slow_speed: float = 0.08, joint_speed: float = 1.0) -> dict:
        """Approach, close, lift (Sec. 5.4) through the pinch-frame ``waypoints`` (4, 4, 4) of
        :func:`leafsystems.grasping.refinement.approach_waypoints` (above the pre-grasp, pre-grasp, grasp, lift):
        jaws open to ``opening``; to the first along the TCP path of the joint-space line to its IK solution (the
        differential IK then stays on that solution's branch; a Cartesian line can swing the wrist into its limits),
        at most ``speed`` and ``joint_speed`` rad/s; down to the pre-grasp at ``speed``; along z_G to the grasp at
        ``slow_speed``; close until the jaws stop on the object, then hold it with ``force`` per finger (N,
        :meth:`grip_width` of the measured width; ``width``, the cloud's estimate, is not needed for it and is only
        recorded); lift at ``slow_speed``.

        Returns the measured outcome: ``reached`` (the first waypoint within 5 mm and 0.05 rad; if not, nothing else
        was done), ``rise`` (m, the object's lift), ``slip_mm`` / ``slip_deg`` (the change of the object's pose in the
        gripper frame G from the closed jaws to the end of the lift), ``width_closed`` (m, the jaws' opening once
        closed), ``held_N`` (N: the vertical load the wrist F/T sensor gained from the open jaws at the grasp to the
        end of the lift — what the cell itself can tell of a drop) and ``t_end`` (s).
        """
        goals = [self.tcp_of(X) for X in np.asarray(waypoints, float)]
        self.set_width(opening)
        width_estimate = float(width)
        q0 = self.plant.GetPositions(self.pc, self.instance).copy()
        q_first = self.solve_ik(goals[0], q0)
        out = {"rise": 0.0, "slip_mm": float("nan"), "slip_deg": float("nan"), "width_closed": float("nan"),
               "reached": False, "t_end": self.now()}
        if q_first is None:
            return out
        poses = self._joint_line_poses(q0, q_first, 20)
        d0 = sum(np.linalg.norm(b.translation() - a.translation()) for a, b in zip(poses[:-1], poses[1:]))
        t0 = max(d0 / speed, float(np.max(np.abs(q_first - q0))) / joint_speed, 0.3)
        self.follow(poses, np.linspace(0.0, t0, len(poses)), settle=0.3)
        for _ in range(5):  # hold the goal up to 1 s more while the servo closes in
            err = self.X_WTcp().inverse() @ goals[0]
            if np.linalg.norm(err.translation()) < 0.005 and err.rotation().ToAngleAxis().angle() < 0.05:
                break
            self.advance(0.2)
        err = self.X_WTcp().inverse() @ goals[0]
        out["reached"] = bool(np.linalg.norm(err.translation()) < 0.005 and err.rotation().ToAngleAxis().angle() < 0.05)
        out["pre_grasp_error_mm"] = 1e3 * float(np.linalg.norm(err.translation()))
        out["pre_grasp_error_deg"] = float(np.degrees(err.rotation().ToAngleAxis().angle()))
        out["t_end"] = self.now()
        if not out["reached"]:
            return out
        d1 = np.linalg.norm(goals[1].translation() - goals[0].translation())
        if d1 > 1e-4:
            self.follow([goals[0], goals[1]], [0.0, max(d1 / speed, 0.2)], settle=0.1)
        d2 = np.linalg.norm(goals[2].translation() - goals[1].translation())
        self.follow([goals[1], goals[2]], [0.0, max(d2 / slow_speed, 0.3)], settle=0.2)
        # close until the jaws meet the object (command 0: the actuators' 80 N at most), then hold it with ``force``
        # from the measured width (a force-controlled close; the cloud's width estimate only sets the opening)
        f_open = self.tool_force_world()  # at the grasp, jaws open: the reference of the held weight
        self.set_width(0.0)
        self.advance(0.4)
        self.set_width(self.grip_width(self.finger_width(), force))
        self.advance(0.3)
        z_before = self.object_pose().translation()[2]
        X_GO_0 = self.X_WG().inverse() @ self.object_pose()
        closed = self.finger_width()
        d3 = np.linalg.norm(goals[3].translation() - goals[2].translation())
        self.follow([self.X_WTcp(), goals[3]], [0.0, max(d3 / slow_speed, 0.3)], settle=0.3)
        X_GO_1 = self.X_WG().inverse() @ self.object_pose()
        out["held_N"] = float(f_open[2] - self.tool_force_world()[2])  # the load the lift added, as the sensor sees
        dX = X_GO_0.inverse() @ X_GO_1
        out.update(rise=float(self.object_pose().translation()[2] - z_before),
                   slip_mm=1e3 * float(np.linalg.norm(X_GO_1.translation() - X_GO_0.translation())),
                   slip_deg=float(np.degrees(dX.rotation().ToAngleAxis().angle())), width_closed=closed,
                   width_estimate=width_estimate, t_end=self.now())
        return out

    def _joint_line_poses(self, q0, q1, n: int) -> list:
        """TCP poses (RigidTransform) at ``n`` evenly spaced points of the joint-space line q0 → q1."""
        ctx = self.plant.CreateDefaultContext()
        out = []
        for s in np.linspace(0.0, 1.0, n):
            self.plant.SetPositions(ctx, self.instance, (1 - s) * np.asarray(q0) + s * np.asarray(q1))
            out.append(self.tcp.CalcPoseInWorld(ctx))
        return out

    def save_state(self):
        """A copy of the whole diagram context (time, state, parameters), for :meth:`restore_state`."""
        return self.root.Clone()

    def restore_state(self, saved) -> None:
        """Returns the simulation to a :meth:`save_state` copy (e.g. to run another plan from the same scene)."""
        self.root.SetTimeStateAndParametersFrom(saved)
        self.sim.Initialize()

    def now(self) -> float:
        return self.root.get_time()

    def advance(self, dt: float) -> None:
        self.sim.AdvanceTo(self.now() + float(dt))

    def draw_cloud(self, path: str, P: np.ndarray, rgba=(0.1, 0.4, 1.0, 1.0), size: float = 0.004) -> None:
        """Shows the points P (K, 3) in Meshcat (if any) under ``path``."""
        if self.meshcat is None:
            return
        from leafsystems.deformable.perception import to_point_cloud

        self.meshcat.SetObject(path, to_point_cloud(P), size, Rgba(*rgba))


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))
