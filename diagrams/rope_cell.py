"""The rope cell (Ch. 6): the rope station (two FANUC arms with parallel-jaw grippers, a rope on a table, an overhead
depth camera), the SPR observer on the camera's cloud, one pose follower per arm, and the executor of a step.

The step convention every step trajectory follows: sample 0 above the grasp, sample 1 at the grasp (the jaws close
there: :func:`models.rope.grasp_nearest_link` welds the link in reach), samples 2 … K−3 the motion, sample K−2 the
release (jaws open), sample K−1 above it.  An approach from the current TCP pose to sample 0 is added at run time.
The cell's break test (peak link tension above the rope's ``tension_limit``) holds at every instant, the 0.5 s
switch-on transient of a grasp weld included; that transient's peak is also recorded apart (``grasp_peak``).

Collisions: the cell also watches the plant's contact results (every ``collision_check_period`` s) for a robot body
(arm link, F/T sensor, gripper or finger) touching the other arm's bodies or an arm link touching anything that is not
the same arm (the table, the shaft, the rope).  Its peak normal force is ``collision_peak`` (N) and the pair
``collision_pair``; a contact above ``collision_limit`` stops the simulation as a break does (``collided``), as a real
cell's collision detection stops the arms.  The gripper's own contact with the table at a grasp is not a collision.

Camera faults (``RopeCellConfig.camera_faults``, off by default; off, the diagram is the one without them): a
:class:`leafsystems.sensing.camera_faults.CameraFaults` between the station's ``rope.point_cloud`` and the observer
drops or delays frames; the observer flags a missed frame on its ``healthy`` port and holds or predicts
(``observer_missing_frame``).  With faults on, :meth:`RopeCell.observe` waits up to ``wait_frames`` frames for a
registered one before the estimate is used, as a cell would not plan on a stale estimate; and with or without them
:meth:`RopeCell.execute` refuses a trajectory that is not finite (the arms hold), so no NaN reaches a command.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from diagrams.rope_station import RopeStationConfig, make_rope_station
from leafsystems.deformable.initialization import initial_nodes
from leafsystems.deformable.observer import ObserverParams, VirtualRopeParams
from leafsystems.deformable.observer_system import SprObserver
from leafsystems.deformable.task_planner import DualArmTrajectory
from leafsystems.replanning.warping import PoseWarp
from leafsystems.sensing.camera_faults import CameraFaultConfig, CameraFaults
from leafsystems.sensing.pose_follower import PoseFollower
from models.rope import grasp_nearest_link, release_grasp, straight_rope_pose

__all__ = ["RopeCellConfig", "RopeCell", "ArmMotion", "gripper_pose", "step_trajectory", "OPEN", "CLOSED"]


@dataclass
class RopeCellConfig:
    world: RopeStationConfig = field(default_factory=lambda: RopeStationConfig(bending_stiffness=0.005))
    speed: float = 0.2  # m/s of the approach and retreat moves
    approach_height: float = 0.06  # m above the grasp
    settle_time: float = 0.4  # s before every observation
    retreat_xyz: list[float] = field(default_factory=lambda: [0.38, 1.12, -0.22, 0.40])  # x_left, x_right, y, z (m)
    capture_distance: float = 0.02  # m, the jaws' reach when closing
    em_iterations: int = 8  # the observer's EM iterations per frame
    camera_faults: CameraFaultConfig = field(default_factory=CameraFaultConfig)  # off by default (module docstring)
    observer_missing_frame: str = "hold"  # ObserverParams.missing_frame: "hold" or "predict"
    observer_reacquire: bool = False  # ObserverParams.reacquire: re-route a hidden end onto a strand no node explains
    wait_frames: int = 5  # with camera faults: frames RopeCell.observe waits for a registered one
    collision_limit: float = 0.0  # N: a robot contact above this (module docstring) is a collision and stops the run
    collision_check_period: float = 0.02  # s between two looks at the contact results


OPEN, CLOSED = 0.06, 0.012  # jaw widths, m



def gripper_pose(p_W, heading: float) -> np.ndarray:
    """TCP pose (4, 4) pointing down with its jaws across a link of the given heading (the weld's T.y = link x)."""
    c, s = np.cos(heading), np.sin(heading)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])
    X[:3, 3] = p_W
    return X



@dataclass
class ArmMotion:
    """One arm's part of a step: planar path (P, 2) of the grasped link centre and its heading (P,), lifted or
    not (a pinning arm stays on the table); ``drop``: a lifted link is released where it is, not lowered first;
    ``park``: a TCP height (m) the arm holds at ``path[0]`` through the whole step, grasping nothing (an arm kept out
    of the other's way)."""

    path: np.ndarray
    heading: np.ndarray
    lift: bool = True
    drop: bool = False
    park: float | None = None



class RopeCell:
    """Station + rope + camera + SprObserver + one PoseFollower per arm, and the step executor."""

    def __init__(self, cfg: RopeCellConfig, task: str, meshcat=None, observe: bool = True,
                 rest: bool = True):
        """``observe``: camera and observer in the loop; ``rest``: the arms wait out of view between steps."""
        self.cfg = cfg
        self.rest = rest
        world_cfg = replace(cfg.world, shaft=task == "wind_shaft", camera=observe)
        b = DiagramBuilder()
        station, self.world = make_rope_station(world_cfg, meshcat)
        self.station = b.AddNamedSystem("station", station)
        spec = self.world.rope.spec
        period = world_cfg.station.controller_period
        self.followers = {}
        for arm in self.world.arms:
            f = b.AddNamedSystem(f"{arm}.follower", PoseFollower(period))
            b.Connect(self.station.GetOutputPort(f"{arm}.X_WTcp"), f.GetInputPort("X_WTcp"))
            b.Connect(f.GetOutputPort("twist_command"), self.station.GetInputPort(f"{arm}.twist_command"))
            self.followers[arm] = f
        self.observer = None
        if observe:
            params = ObserverParams(rope=VirtualRopeParams(link_length=spec.link_length,
                                                           node_mass=self.world.rope.links[0].default_mass(),
                                                           table_height=world_cfg.table_height, radius=spec.radius))
            params = replace(params, spr=replace(params.spr, max_iter=cfg.em_iterations),
                             missing_frame=cfg.observer_missing_frame, reacquire=cfg.observer_reacquire)
            X0 = np.arange(spec.n_links)[:, None] * [spec.link_length, 0.0, 0.0]  # replaced by reset()
            self.observer = b.AddNamedSystem("observer", SprObserver(X0, params))
            cloud = self.station.GetOutputPort("rope.point_cloud")
            if cfg.camera_faults.enabled:
                faults = b.AddNamedSystem("camera.faults", CameraFaults(cfg.camera_faults, params.period))
                b.Connect(cloud, faults.GetInputPort("point_cloud"))
                cloud = faults.GetOutputPort("point_cloud")
            b.Connect(cloud, self.observer.GetInputPort("point_cloud"))
        self.diagram = b.Build()
        self.sim = Simulator(self.diagram)
        self.root = self.sim.get_mutable_context()
        self.plant = self.world.plant
        self.pc = self.plant.GetMyMutableContextFromRoot(self.root)
        self.z_grasp = world_cfg.table_height + spec.radius + world_cfg.grasp_depth  # TCP height at a grasp
        self.peak_tension = self.grasp_peak = 0.0
        self.broken = self.grasping = False
        self.collided, self.collision_peak, self.collision_pair = False, 0.0, None
        self._owner = self._body_owners()
        self._next_collision_check = 0.0
        self.faults = dict(unhealthy_observations=0, waited_frames=0, nonfinite_estimates=0,
                           refused_trajectories=0)  # counters over the cell's life (camera faults, NaN guard)
        self.meshcat = meshcat
        for arm in self.world.arms:
            for port, v in (("wrench_command", np.zeros(6)), ("compliance", np.zeros(6)),
                            ("gripper_width_command", [OPEN])):
                self.station.GetInputPort(f"{arm}.{port}").FixValue(self.station.GetMyContextFromRoot(self.root), v)
        self.sim.set_monitor(self._monitor)
        pc = self.plant.CreateDefaultContext()
        self.q_home = {arm: self.plant.GetPositions(pc, self.plant.GetModelInstanceByName(arm))
                       for arm in self.world.arms}
        self.q_rest = None

    def _body_owners(self) -> dict:
        """Body index → (arm name, is an arm link) for every robot body; other bodies are absent."""
        owners = {}
        for arm in self.world.arms:
            for name, is_link in ((arm, True), (f"{arm}_tool", False)):
                if self.plant.HasModelInstanceNamed(name):
                    for b in self.plant.GetBodyIndices(self.plant.GetModelInstanceByName(name)):
                        owners[int(b)] = (arm, is_link)
        return owners

    def _check_collisions(self, pc) -> bool:
        """Updates ``collision_peak``/``collision_pair`` from the contact results; True if above the limit."""
        results = self.plant.get_contact_results_output_port().Eval(pc)
        found = False
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            oa, ob = self._owner.get(a), self._owner.get(b)
            if oa is None and ob is None:
                continue
            if oa is not None and ob is not None:
                hit = oa[0] != ob[0]  # the two arms touch
            else:
                hit = (oa or ob)[1]  # an arm link (not the tool) touches the world
            if not hit:
                continue
            f = float(np.linalg.norm(info.contact_force()))
            if f > self.collision_peak:
                self.collision_peak = f
                self.collision_pair = (self.plant.get_body(info.bodyA_index()).scoped_name().to_string(),
                                       self.plant.get_body(info.bodyB_index()).scoped_name().to_string())
            found = found or f > self.cfg.collision_limit
        return found

    def _monitor(self, root):
        pc = self.plant.GetMyContextFromRoot(root)
        if root.get_time() >= self._next_collision_check:
            self._next_collision_check = root.get_time() + self.cfg.collision_check_period
            if self._check_collisions(pc) and not self.collided:
                self.collided = True
                return EventStatus.ReachedTermination(self.diagram, "robot collision")
        m = self.world.rope.measure(self.plant, pc)
        if self.grasping:  # the switch-on transient of the welds: recorded apart too, and a break like any other
            self.grasp_peak = max(self.grasp_peak, float(np.max(m.tension)))
        self.peak_tension = max(self.peak_tension, float(np.max(m.tension)))
        if m.broken and not self.broken:
            self.broken = True
            return EventStatus.ReachedTermination(self.diagram, "rope broke")
        return EventStatus.DidNothing()

    # -------------------------------------------------------------------------------------------- trial set-up

    def reset(self, p0, headings: np.ndarray) -> None:
        """Arms at rest out of the camera's view, grasps open, the rope laid out as a planar chain (p0 (2,), link
        headings (N,)), the observer started from the camera's first cloud
        (:func:`leafsystems.deformable.initialization.initial_nodes`; no ground truth)."""
        self.world.reset(self.pc)
        if not self.rest:
            self.q_rest = self.q_home
        if self.q_rest is None:  # the first time: from home to the rest poses, recorded
            self._place_arms(self.q_home)
            self._lay_rope(p0, headings)
            self.retreat()
            self.q_rest = {a: self.plant.GetPositions(self.pc, self.plant.GetModelInstanceByName(a))
                           for a in self.world.arms}
        self._place_arms(self.q_rest)
        self._lay_rope(p0, headings)
        if self.observer is not None:  # its first estimate from the first cloud alone (node 0: the end with smaller x)
            spec = self.world.rope.spec
            self.observer.reset(self.observer.GetMyMutableContextFromRoot(self.root),
                                initial_nodes(self.cloud(), spec.n_links, spec.link_length, surface_offset=spec.radius))
        self.peak_tension, self.grasp_peak, self.broken = 0.0, 0.0, False
        self.collided, self.collision_peak, self.collision_pair = False, 0.0, None
        self._next_collision_check = self.root.get_time()
        self.advance(self.cfg.settle_time)

    def _lay_rope(self, p0, headings: np.ndarray) -> None:
        plant, pc, rope = self.plant, self.pc, self.world.rope
        z = self.cfg.world.table_height + rope.spec.radius + 0.0005
        straight_rope_pose(plant, pc, rope, [*p0, z], heading=float(headings[0]))
        for j, dth in zip(rope.bend_joints[::2], np.diff(headings)):
            j.set_angle(pc, float(dth))
        for inst in (rope.instance, rope.driver_instance):
            if inst is not None:
                plant.SetVelocities(pc, inst, np.zeros(plant.num_velocities(inst)))

    def _place_arms(self, q: dict) -> None:
        t = self.root.get_time()
        for arm in self.world.arms:
            inst = self.plant.GetModelInstanceByName(arm)
            self.plant.SetPositions(self.pc, inst, q[arm])
            self.plant.SetVelocities(self.pc, inst, np.zeros(6))
            ctrl = self.station.GetSubsystemByName(f"{arm}.controller")
            ctrl.set_commanded_positions(ctrl.GetMyMutableContextFromRoot(self.root), q[arm])
            self.followers[arm].set_trajectory(self.followers[arm].GetMyMutableContextFromRoot(self.root), None, t)

    def arm_bases_xy(self) -> np.ndarray:
        """(n_arms, 2) planar positions (m, world) of the arms' base links, in ``world.arms`` order."""
        return np.array([self.plant.EvalBodyPoseInWorld(
            self.pc, self.plant.GetBodyByName("base_link", self.plant.GetModelInstanceByName(a))).translation()[:2]
            for a in self.world.arms])

    def truth(self) -> np.ndarray:
        return self.world.rope.link_centres(self.plant, self.pc)

    def estimate(self) -> np.ndarray:
        octx = self.observer.GetMyContextFromRoot(self.root)
        return self.observer.GetOutputPort("node_positions").Eval(octx).reshape(-1, 3).copy()

    def observer_healthy(self) -> bool:
        """Whether the observer registered its last frame (its ``healthy`` port)."""
        octx = self.observer.GetMyContextFromRoot(self.root)
        return bool(self.observer.GetOutputPort("healthy").Eval(octx)[0] > 0.5)

    def observe(self) -> np.ndarray:
        """The estimate (N, 3) the planner uses: with camera faults on, after waiting up to ``wait_frames`` frame
        periods for a registered frame (counted in ``faults``); without them, :meth:`estimate` now."""
        if self.cfg.camera_faults.enabled:
            period = self.observer.params.period
            if not self.observer_healthy():
                self.faults["unhealthy_observations"] += 1
            for _ in range(self.cfg.wait_frames):
                if self.observer_healthy() or self.stopped:
                    break
                self.advance(period)
                self.faults["waited_frames"] += 1
        X = self.estimate()
        if not np.all(np.isfinite(X)):
            self.faults["nonfinite_estimates"] += 1
        return X

    def cloud(self) -> np.ndarray:
        pc = self.station.GetOutputPort("rope.point_cloud").Eval(self.station.GetMyContextFromRoot(self.root))
        return pc.xyzs().T.copy()

    @property
    def stopped(self) -> bool:
        """The run was stopped: the rope broke or a robot collided."""
        return self.broken or self.collided

    def advance(self, dt: float) -> None:
        if not self.stopped:
            self.sim.AdvanceTo(self.root.get_time() + dt)

    # -------------------------------------------------------------------------------------------- execution

    def _follow(self, X: dict, times: np.ndarray) -> None:
        """Tracks the sampled poses X[arm] (K, 4, 4) at ``times`` (K,), starting now; 0.1 s extra to settle."""
        t0 = self.root.get_time() - times[0]  # the trajectory's time times[0] is now
        for arm in self.world.arms:
            f = self.followers[arm]
            f.set_trajectory(f.GetMyMutableContextFromRoot(self.root), PoseWarp(times, X[arm], None).piecewise_pose(),
                             t0)
        self.advance(times[-1] - times[0] + 0.1)

    def _jaws(self, width: float) -> None:
        sctx = self.station.GetMyContextFromRoot(self.root)
        for arm in self.world.arms:
            self.station.GetInputPort(f"{arm}.gripper_width_command").FixValue(sctx, [width])

    def execute(self, trajectory: DualArmTrajectory) -> dict:
        """Runs one step trajectory (the step convention of the module docstring); returns the grasped links.  A
        trajectory with a non-finite time or pose is refused: nothing moves (``refused`` in the result)."""
        X = dict(zip(self.world.arms, (trajectory.X_left, trajectory.X_right)))  # one arm: the left entry
        if not (np.all(np.isfinite(trajectory.times)) and all(np.all(np.isfinite(X[a])) for a in self.world.arms)):
            self.faults["refused_trajectories"] += 1
            return {"grasped": {a: None for a in self.world.arms}, "refused": True}
        t = np.asarray(trajectory.times)
        now = {a: self.world.tcp[a].CalcPoseInWorld(self.pc).GetAsMatrix4() for a in self.world.arms}
        dist = max(np.linalg.norm(X[a][0, :3, 3] - now[a][:3, 3]) for a in self.world.arms)
        T_a = max(0.8, dist / self.cfg.speed)
        self._follow({a: np.stack([now[a], X[a][0]]) for a in self.world.arms}, np.array([0.0, T_a]))
        self._follow({a: X[a][:2] for a in self.world.arms}, t[:2])
        self._jaws(CLOSED)
        grasped = {a: grasp_nearest_link(self.plant, self.pc, self.world.welds[a], self.cfg.capture_distance)
                   for a in self.world.arms}
        # A weld switched on with the link up to capture_distance away snaps it onto the grasp point; the tension of
        # that transient (the 0.5 s from the grasp to the lift) counts toward a break and is also reported apart,
        # as grasp_peak_tension_N.
        self.grasping = True
        self._follow({a: X[a][1:3] for a in self.world.arms}, t[1:3])
        self.grasping = False
        self._follow({a: X[a][2:-1] for a in self.world.arms}, t[2:-1])
        for a in self.world.arms:
            release_grasp(self.plant, self.pc, self.world.welds[a])
        self._jaws(OPEN)
        self._follow({a: X[a][-2:] for a in self.world.arms}, t[-2:])
        if self.rest:
            self.retreat()
        return {"grasped": {a: (None if g is None else int(g)) for a, g in grasped.items()}}

    def retreat(self) -> None:
        """Both arms out of the camera's view of the rope (``retreat_xyz``), then ``settle_time`` still."""
        now = {a: self.world.tcp[a].CalcPoseInWorld(self.pc).GetAsMatrix4() for a in self.world.arms}
        xl, xr, y, z = self.cfg.retreat_xyz
        goal = dict(zip(self.world.arms, (gripper_pose([xl, y, z], 0.0), gripper_pose([xr, y, z], np.pi))))
        dist = max(np.linalg.norm(goal[a][:3, 3] - now[a][:3, 3]) for a in self.world.arms)
        self._follow({a: np.stack([now[a], goal[a]]) for a in self.world.arms},
                     np.array([0.0, max(0.5, dist / self.cfg.speed)]))
        self.advance(self.cfg.settle_time)


def step_trajectory(motions: list, z_grasp: float, approach_height: float, lift: float, path_speed: float
                    ) -> DualArmTrajectory:
    """Samples the step convention (module docstring) for both arms, ``motions`` = [ArmMotion of arm 0, of arm 1],
    on shared times: 0.7 s descent to the grasp height ``z_grasp`` (m, TCP), 0.5 s to lift by ``lift`` (m; a pinning
    arm stays down), the paths at ``path_speed`` (m/s, at least 1 s), 0.4 s to lower, 0.6 s to rise back to
    ``approach_height`` (m) above the grasp; a parked arm (``ArmMotion.park``) holds one pose throughout."""
    P = max(len(m.path) for m in motions)
    length = max(np.sum(np.linalg.norm(np.diff(m.path, axis=0), axis=1)) for m in motions)
    t_move = max(1.0, length / path_speed)
    times = np.r_[0.0, 0.7, 1.2, 1.2 + np.linspace(0.0, t_move, P)[1:], 1.6 + t_move, 2.2 + t_move]
    X = []
    for m in motions:
        idx = np.minimum(np.arange(P), len(m.path) - 1)
        path, head = m.path[idx], m.heading[idx]
        up = z_grasp + (lift if m.lift else 0.0)
        if m.park is not None:
            X.append(np.array([gripper_pose([*path[0], m.park], head[0])] * len(times)))
            continue
        poses = [gripper_pose([*path[0], z_grasp + approach_height], head[0]),
                 gripper_pose([*path[0], z_grasp], head[0])]
        poses += [gripper_pose([*p, up], h) for p, h in zip(path, head)]
        poses += [gripper_pose([*path[-1], up if m.drop else z_grasp], head[-1]),
                  gripper_pose([*path[-1], z_grasp + approach_height], head[-1])]
        X.append(np.array(poses))
    return DualArmTrajectory(times, X[0], X[1])
