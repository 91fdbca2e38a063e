"""The rope-tracking rig (Ch. 6, Sec. 6.4): a rope on a table with one end driven along a handle path, or held by
point handles that a script moves (a person's hands: :class:`PointHandles`), the overhead depth camera and its cloud,
and the SPR observer on that cloud."""

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains, PrismaticJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from diagrams.cameras import add_rope_camera
from leafsystems.deformable.observer import ObserverParams
from leafsystems.deformable.observer_system import SprObserver
from leafsystems.deformable.perception import PerceptionConfig
from leafsystems.deformable.rope_cloud import RopeCloud
from models.rope import RopeHandles, RopeSpec, add_rope, add_table
from models.rope_shapes import self_crossings

__all__ = ["RopeTrackingRig", "PointHandles", "OverhandScript", "make_rope_tracking_rig"]


@dataclass
class RopeTrackingRig:
    diagram: object
    plant: object
    rope: RopeHandles
    sensor: object  # the RgbdSensor
    cloud: RopeCloud
    observer: SprObserver
    x0: np.ndarray  # (N, 3) the observer's initial estimate
    handles: "PointHandles | None" = None


class PointHandles:
    """``count`` point handles that hold rope links: each a massless-like point (1 g) on three PD-driven prismatic
    joints from the world (stiffness ``stiffness`` N/m, damping 2√stiffness N·s/m as the rope's end driver: a 14 ms
    lag), drawn as the end driver's 6 mm sphere (seen by the camera as a fingertip is), its desired path a
    :class:`~pydrake.systems.primitives.TrajectorySource` (:meth:`move`), and one ball constraint to every link's
    centre, all off until :meth:`grasp` switches one on (a hand closing on that link; the hand has no collision
    geometry).  Construct before ``Finalize()``, then :meth:`connect`.  A path lives in the handle's source system
    (``UpdateTrajectory``), not in the context: one simulation per rig."""

    PARK = np.array([0.0, 0.8, 0.5])  # m: where a free handle waits (off the table, out of the camera's view)

    def __init__(self, plant, rope: RopeHandles, count: int, stiffness: float = 2e4):
        if not (isinstance(count, int) and count >= 1):
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        self.plant, self.rope, self.count = plant, rope, count
        self.instances, self.joints, self.ids, self.sources, self.held = [], [], [], [], [None] * count
        M = SpatialInertia.SolidSphereWithMass(1e-3, 0.004)
        gains = PdControllerGains(p=stiffness, d=2.0 * np.sqrt(stiffness))
        for h in range(count):
            inst = plant.AddModelInstance(f"hand{h}")
            frame, joints = plant.world_frame(), []
            for i, axis in enumerate(np.eye(3)):
                body = plant.AddRigidBody(f"hand{h}_{'xyz'[i]}", inst, M)
                j = plant.AddJoint(PrismaticJoint(f"hand{h}_{'xyz'[i]}_joint", frame, body.body_frame(), axis))
                plant.AddJointActuator(j.name() + "_act", j).set_controller_gains(gains)
                joints.append(j)
                frame = body.body_frame()
            plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(0.006), f"hand{h}_visual",
                                         np.array([0.2, 0.2, 0.9, 1.0]))
            self.ids.append([plant.AddBallConstraint(body, np.zeros(3), link, np.zeros(3)) for link in rope.links])
            self.instances.append(inst)
            self.joints.append(joints)

    def connect(self, builder) -> None:
        """One TrajectorySource per handle (parked) into the plant's desired-state port of its instance."""
        for inst in self.instances:
            src = builder.AddSystem(TrajectorySource(self._hold(self.PARK, 0.0), output_derivative_order=1))
            builder.Connect(src.get_output_port(), self.plant.get_desired_state_input_port(inst))
            self.sources.append(src)

    @staticmethod
    def _hold(p, t0: float) -> PiecewisePolynomial:
        p = np.asarray(p, float).reshape(3, 1)
        return PiecewisePolynomial.FirstOrderHold([t0, t0 + 1e3], np.hstack([p, p]))

    def position(self, plant_context, h: int) -> np.ndarray:
        """Handle ``h``'s position (3,), m, world."""
        return np.array([j.get_translation(plant_context) for j in self.joints[h]])

    def reset(self, plant_context) -> None:
        """Every handle parked and holding nothing."""
        for h in range(self.count):
            self.release(plant_context, h)
            self._place(plant_context, h, self.PARK, 0.0)

    def _place(self, plant_context, h: int, p, t: float) -> None:
        for j, v in zip(self.joints[h], p):
            j.set_translation(plant_context, float(v))
            j.set_translation_rate(plant_context, 0.0)
        self.sources[h].UpdateTrajectory(self._hold(p, t))

    def _check(self, h, n=None) -> None:
        if not (isinstance(h, (int, np.integer)) and 0 <= h < self.count):
            raise ValueError(f"h must be a handle index in [0, {self.count}), got {h!r}")
        N = len(self.rope.links)
        if n is not None and not (isinstance(n, (int, np.integer)) and 0 <= n < N):
            raise ValueError(f"n must be a link index in [0, {N}), got {n!r}")

    def grasp(self, plant_context, h: int, n: int) -> None:
        """Handle ``h`` is put on link ``n``'s centre (a jump: the scripted hand is taken to be there already, as
        a person's fingers reach the rope before closing) and holds it."""
        self._check(h, n)
        self.release(plant_context, h)
        p = self.rope.link_centres(self.plant, plant_context)[n]
        self._place(plant_context, h, p, plant_context.get_time())
        self.plant.SetConstraintActiveStatus(plant_context, self.ids[h][n], True)
        self.held[h] = n

    def release(self, plant_context, h: int) -> None:
        """Handle ``h`` lets go (every one of its ball constraints off)."""
        self._check(h)
        for cid in self.ids[h]:
            self.plant.SetConstraintActiveStatus(plant_context, cid, False)
        self.held[h] = None

    def hold(self, plant_context, h: int) -> None:
        """Handle ``h`` stops where it is: its velocity zeroed and its desired position held there."""
        self._check(h)
        self._place(plant_context, h, self.position(plant_context, h), plant_context.get_time())

    def park(self, plant_context, h: int) -> None:
        """Handle ``h``'s desired position set to :attr:`PARK` (it goes there under its PD)."""
        self._check(h)
        self.sources[h].UpdateTrajectory(self._hold(self.PARK, plant_context.get_time()))

    def move(self, plant_context, paths: dict, speed: float) -> float:
        """Commands every handle h of ``paths`` (h → (P, 3) waypoints, m) from its current position through its
        waypoints at a common pace: the longest path at ``speed`` (m/s, at least 0.2 s); returns the end time."""
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a finite number > 0 (m/s), got {speed!r}")
        t0 = plant_context.get_time()
        legs = {}
        for h, P in paths.items():
            self._check(h)
            P = np.vstack([self.position(plant_context, h), np.asarray(P, float).reshape(-1, 3)])
            legs[h] = (P, np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        T = max([0.2] + [s[-1] / speed for _, s in legs.values()])
        for h, (P, s) in legs.items():
            keep = np.r_[True, np.diff(s) > 1e-9]
            P, s = P[keep], s[keep]
            if len(s) < 2:
                self.sources[h].UpdateTrajectory(self._hold(P[0], t0))
                continue
            times = t0 + T * s / s[-1]
            traj = PiecewisePolynomial.FirstOrderHold(np.r_[times, times[-1] + 1e3], np.hstack([P.T, P[-1:].T]))
            self.sources[h].UpdateTrajectory(traj)
        return t0 + T


def make_rope_tracking_rig(waypoints: np.ndarray, time_step: float, n_links: int, bending_stiffness: float,
                           perception: PerceptionConfig, observer: ObserverParams, meshcat=None,
                           point_handles: int = 0, scene=None) -> RopeTrackingRig:
    """Builds the rig.  ``waypoints`` (K, 4): rows [t (s), x, y, z (m, world)] of the handle path (linear between
    them; the driven end follows it); the observer starts from a straight rope at the first waypoint along +x, the
    rope's known start pose, until the caller resets it (``scenarios.rope_tracking`` does, from the first cloud:
    :func:`leafsystems.deformable.initialization.initial_nodes`).  ``point_handles`` > 0: no driven end; the rope
    is held by that many :class:`PointHandles` (``waypoints`` then gives only the start point, row 0).  ``scene``:
    a callable ``scene(plant)`` adding more fixed geometry (e.g. :func:`models.wire_board.add_fixtures`) before
    ``Finalize()``."""
    W = np.asarray(waypoints, float)
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"), b)
    add_table(plant, size=(1.6, 1.2))
    if scene is not None:
        scene(plant)
    rope = add_rope(plant, RopeSpec(n_links=n_links, driven_end=point_handles == 0,
                                    bending_stiffness=bending_stiffness), scene_graph=sg)
    hands = PointHandles(plant, rope, point_handles) if point_handles else None
    plant.Finalize()
    if hands is None:
        traj = PiecewisePolynomial.FirstOrderHold(W[:, 0], W[:, 1:].T)
        handle = b.AddSystem(TrajectorySource(traj, output_derivative_order=1))
        b.Connect(handle.get_output_port(), plant.get_desired_state_input_port(rope.driver_instance))
    else:
        hands.connect(b)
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
    return RopeTrackingRig(b.Build(), plant, rope, sensor, cloud, obs, x0, hands)


@dataclass
class OverhandScript:
    """The scripted person tying an overhand knot (a trefoil) in the rope with three hands (``PointHandles(3)``),
    in four moves, each planned from the true rope at its start (the person sees the rope).  Lengths in m in the
    rope's start frame (origin at link 0's start, x along the straight rope, z up from the table), speeds m/s.

    1. Loop: hand 0 holds link 0, hand 1 pins link ``pin_link``, hand 2 carries the far end lifted by ``lift``
       along ``loop_path`` and lays it down across the rope (the first crossing, the end's strand on top); all let
       go (held, link 0 would make the standing part a taut string in the next lift).
    2. Hand 1 lifts the loop's link nearest the end (more than 2 links from the crossing) by ``tunnel``.
    3. Hand 2 carries the end on the table under the lifted strand to the loop's centroid, then lifted by 0.6
       ``lift`` out over the loop's far side to ``thread_reach`` loop radii beyond the centroid, and lays it down.
    4. Hand 1 lowers the strand and lets go; hand 0 takes link 0 again and holds it while hand 2 pulls the end on
       along the threading direction by ``pull`` at ``pull_speed`` (the rope stays in the camera's view); both let
       go; ``rest`` s still.
    Under, then over: the end's strand alternates over, under, over through the three crossings, the trefoil's
    diagram.
    """

    pin_link: int = 20
    lift: float = 0.10
    loop_path: list[list[float]] = field(
        default_factory=lambda: [[0.95, 0.0], [0.75, 0.22], [0.50, 0.22], [0.45, 0.0], [0.45, -0.20]])
    tunnel: float = 0.05
    thread_reach: float = 1.6
    pull: float = 0.15
    speed: float = 0.1
    pull_speed: float = 0.05
    settle: float = 0.5
    rest: float = 1.0

    def moves(self, hands: PointHandles, plant_context, start) -> Iterator[float]:
        """Generator: commands the next move (grasps, releases, paths) and yields the time (s) the caller should
        simulate to before asking for the next one.  ``start`` (3,): link 0's start point on the table (world)."""
        o = np.r_[np.asarray(start, float)[:2], 0.0]
        N = hands.rope.spec.n_links
        z0 = hands.rope.spec.radius + 0.001

        def X():
            return hands.rope.link_centres(hands.plant, plant_context)

        def now():
            return plant_context.get_time()

        hands.grasp(plant_context, 0, 0)
        hands.grasp(plant_context, 1, self.pin_link)
        hands.grasp(plant_context, 2, N - 1)
        loop = [o + [x, y, self.lift] for x, y in self.loop_path]
        yield hands.move(plant_context, {2: loop + [loop[-1] - [0.0, 0.0, self.lift - z0]]}, self.speed)
        for h in (0, 1, 2):  # let go: lifting the loop with link 0 held would pull the standing part taut
            hands.release(plant_context, h)
        yield now() + self.settle
        Xs = X()
        c = self_crossings(Xs)
        if len(c) == 0:
            raise RuntimeError("OverhandScript: the loop did not cross the rope (no crossing after move 1)")
        i, j = c[0]
        centroid = Xs[i:j + 1, :2].mean(axis=0)
        radius = float(np.linalg.norm(Xs[i:j + 1, :2] - centroid, axis=1).max())
        inner = np.arange(i + 3, j - 2)
        lifted = int(inner[np.argmin(np.linalg.norm(Xs[inner, :2] - Xs[N - 1, :2], axis=1))])
        hands.grasp(plant_context, 1, lifted)
        p_l = Xs[lifted]
        yield hands.move(plant_context, {1: [[p_l[0], p_l[1], z0 + self.tunnel]]}, self.speed)
        hands.grasp(plant_context, 2, N - 1)  # after the lift: holding the end too would stretch the short tail
        u = centroid - Xs[N - 1, :2]
        u /= np.linalg.norm(u)
        out = centroid + self.thread_reach * radius * u
        h = 0.6 * self.lift
        yield hands.move(plant_context, {2: [[*centroid, z0], [*centroid, h], [*out, h], [*out, z0]]}, self.speed)
        hands.release(plant_context, 2)
        yield hands.move(plant_context, {1: [[p_l[0], p_l[1], z0]]}, self.speed)
        hands.release(plant_context, 1)
        yield now() + self.settle
        Xs = X()
        hands.grasp(plant_context, 0, 0)
        hands.grasp(plant_context, 2, N - 1)
        yield hands.move(plant_context, {2: [[*(Xs[N - 1, :2] + self.pull * u), Xs[N - 1, 2]]]}, self.pull_speed)
        hands.release(plant_context, 0)
        hands.release(plant_context, 2)
        yield now() + self.rest
