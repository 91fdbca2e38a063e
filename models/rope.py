"""A procedural rope (dissertation Sec. 6.4): a chain of capsules joined by two revolute joints per link.

Link n is a capsule whose axis is the link body's x axis, centred on the body origin; its cylinder is ``link_length``
long, so consecutive links meet at the cylinder ends (the hemispherical caps overlap; that pair is filtered from
contact).  Between link n and link n+1 sit two ``RevoluteJoint``s through a 1e-5 kg intermediate body: one about
the link's z axis (bending in the rope plane when the rope lies flat) and one about the intermediate's y axis.  Each
joint carries an actuator whose *implicit* PD (``PdControllerGains(p = bending_stiffness, d = bending_damping)``)
acts toward zero: the rope's bending stiffness, integrated implicitly by the discrete (SAP) plant, so it stays
stable at dt = 1 ms.  Two revolute joints rather than a ``BallRpyJoint``, whose singularity at pitch ±90° a rope
reaches (``docs/drake_facts.md``).  The rope has no roll (torsion) freedom between links.

The first link is either free (a floating body) or held at its start point by an *end driver*: three prismatic
joints (world x, y, z) to a small handle, stiffly PD-servoed to the handle's desired position, then two unactuated
revolute joints (z, y) to link 0.  The driver lives in its own model instance, so its desired state
(``plant.get_desired_state_input_port(handles.driver_instance)``, [p_d (3), v_d (3)] in m, m/s, world frame) is
independent of the rope's (all zeros: the straight rope).

Ground truth for tracking is :meth:`RopeHandles.link_centres` (the coloured markers of Fig. 6.11).

Bending stiffness.  Sec. 6.4's "joint stiffness (0.5 Nm/rad)" is the per-joint spring of the estimator's *virtual*
rope; a chain of links of length ℓ with a joint spring k is a rod of flexural rigidity EI = k ℓ (derivation:
``docs/derivations/rope_bending.md``).  ``RopeSpec``'s default 0.5 N·m/rad at ℓ = 2 cm is that rod, a springy one
that straightens when released; the manipulation scenarios and ``scenarios.rope_tracking``'s default sequence use
0.005 N·m/rad (EI = 1e-4 N·m²), a limp rope that keeps the shape it is laid in (why: ``docs/notes/deformable.md``).

Grasping (:func:`add_grasp_welds`, :func:`grasp_nearest_link`, :func:`release_grasp`): by *weld constraints*, not
by finger contact.  Before ``Finalize()`` two welds per (gripper, link) pair are added (the link's axis along the
jaws' ±y, so that one of the two matches the rope's direction) and all are switched off in the context; when the
jaws close, the weld of the link nearest the gripper's grasp frame (within a capture distance) whose orientation is
closer is switched on with ``plant.SetConstraintActiveStatus``.  The welds give a grasp whose slip is zero by
construction (why not finger contact: ``docs/notes/deformable.md``), and the capture distance keeps the violation at
switch-on small (a weld switched on at a cm-size violation snaps the link over: ``docs/drake_facts.md``).
Gripper–rope collisions are filtered, so the fingers do not push the rope.

Tension: the reaction force of the joint that carries link n+1 (:meth:`RopeHandles.measure`), projected onto the
chord from link n+1's centre to link n's (the rope's direction at the joint; link n+1's axis where it is straight,
and still the pull between the links at a sharp bend, where the force is across link n+1's own axis).  Revolute
joints are exact (minimal coordinates), so the *gap* between link ends is zero up to round-off by construction; it
is reported anyway, so that a rope made of constraints can be measured the same way.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Capsule, CollisionFilterDeclaration, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
)

__all__ = ["RopeSpec", "RopeHandles", "RopeMeasurement", "add_rope", "add_table", "SHORT_ROPE", "straight_rope_pose",
           "rope_along", "GraspWelds", "add_grasp_welds", "grasp_nearest_link", "release_grasp", "grasped_link"]


@dataclass(frozen=True)
class RopeSpec:
    """Geometry and material of a rope (SI units).

    Attributes
    ----------
    n_links : int
        Number of capsule links N (≥ 2).
    link_length : float
        Cylinder length of a link = joint spacing, m.  The rope's length is ``n_links * link_length``.
    radius : float
        Capsule radius, m.
    density : float
        kg/m³ (1.5 g/cm³, Sec. 6.4).
    bending_stiffness : float
        Implicit-PD proportional gain k of every bending joint, N·m/rad (0.5, Sec. 6.4); the rod's flexural
        rigidity is EI = k · link_length (``docs/derivations/rope_bending.md``).
    bending_damping : float
        Implicit-PD derivative gain, N·m·s/rad.
    mu : float
        Coulomb friction of the rope (with itself and the table).
    contact_stiffness : float
        Point-contact stiffness, N/m.
    tension_limit : float
        A link tension above this (N) counts as a break (Sec. 7.4's overstretch).
    driven_end : bool
        Hold link 0's start at a PD-driven handle (three prismatic joints); otherwise link 0 floats.
    driver_stiffness, driver_damping : float
        The handle's per-axis implicit PD gains, N/m and N·s/m.
    color : tuple
        RGBA of the visual geometry.
    """

    n_links: int = 50
    link_length: float = 0.020
    radius: float = 0.005
    density: float = 1500.0
    bending_stiffness: float = 0.5
    bending_damping: float = 0.002
    mu: float = 0.5
    contact_stiffness: float = 2e4
    tension_limit: float = 20.0
    driven_end: bool = False
    driver_stiffness: float = 2000.0
    driver_damping: float = 60.0
    color: tuple = (0.9, 0.35, 0.1, 1.0)

    def validate(self) -> None:
        """Raises ``ValueError`` naming the first invalid field."""
        if not (isinstance(self.n_links, (int, np.integer)) and self.n_links >= 2):
            raise ValueError(f"RopeSpec.n_links must be an integer >= 2, got {self.n_links!r}")
        for name in ("link_length", "radius", "density", "bending_stiffness", "contact_stiffness", "tension_limit",
                     "driver_stiffness"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"RopeSpec.{name} must be a finite number > 0, got {v!r}")
        for name in ("bending_damping", "mu", "driver_damping"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"RopeSpec.{name} must be a finite number >= 0, got {v!r}")

    @property
    def length(self) -> float:
        """Rope length, m."""
        return self.n_links * self.link_length


SHORT_ROPE = RopeSpec(n_links=20, link_length=0.020)  # the 40 cm rope of twenty 2 cm links (Sec. 7.4)

_INTERMEDIATE_MASS = 1e-5  # kg
_HANDLE_MASS = 1e-3  # kg


@dataclass
class RopeMeasurement:
    """Tension and link gaps of a rope at one instant.

    Attributes
    ----------
    tension : (N - 1,) ndarray
        Axial force (N) in joint n → n+1, positive when the rope is pulled apart.
    gap : (N - 1,) ndarray
        Distance (m) between link n's end and link n+1's start.
    broken : bool
        ``max(tension) > tension_limit``.
    """

    tension: np.ndarray
    gap: np.ndarray
    broken: bool


@dataclass
class RopeHandles:
    """What :func:`add_rope` added: bodies, joints and the measuring functions."""

    spec: RopeSpec
    instance: object  # ModelInstanceIndex of the rope
    links: list  # N RigidBody, link n's frame: origin at the centre, x along the rope
    intermediates: list  # N - 1 (N + 0 with a driver: one more between the handle and link 0)
    bend_joints: list = field(default_factory=list)  # 2 (N - 1) RevoluteJoint, (z, y) per link pair
    carrier_joints: list = field(default_factory=list)  # N - 1: the joint whose child is link n+1
    driver_instance: object = None
    driver_joints: list = field(default_factory=list)  # [x, y, z] PrismaticJoint, or empty
    handle: object = None

    def _poses(self, plant: MultibodyPlant, plant_context) -> tuple[np.ndarray, np.ndarray]:
        """(R_WL (N, 3, 3), p_WL (N, 3)) of the links, from one evaluation of the plant's body-poses port."""
        X = plant.get_body_poses_output_port().Eval(plant_context)
        Xs = [X[int(b.index())] for b in self.links]
        return np.array([x.rotation().matrix() for x in Xs]), np.array([x.translation() for x in Xs])

    def link_centres(self, plant: MultibodyPlant, plant_context) -> np.ndarray:
        """Link-centre positions p_WLn, (N, 3) in m, world frame: the tracking ground truth."""
        return self._poses(plant, plant_context)[1]

    def link_ends(self, plant: MultibodyPlant, plant_context) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) points of every link in the world frame, each (N, 3)."""
        R, p = self._poses(plant, plant_context)
        half = 0.5 * self.spec.link_length * R[:, :, 0]  # the link's x axis in W, half a link long
        return p - half, p + half

    def measure(self, plant: MultibodyPlant, plant_context) -> RopeMeasurement:
        """Tension in each joint (from ``plant.get_reaction_forces_output_port()``), link gaps and the break flag.

        The reaction port gives, per joint, the spatial force on the joint's child body at the child frame Jc,
        expressed in Jc.  Here Jc of a carrier joint sits at link n+1's start, oriented as link n+1, so the force
        the chain exerts on link n+1 there is f_W = R_WL(n+1) f_Jc; the rope pulls link n+1 toward link n when in
        tension: T = f_W · u, u the unit chord from link n+1's centre to link n's (on a straight rope −f_x).
        """
        F = plant.get_reaction_forces_output_port().Eval(plant_context)
        R, c = self._poses(plant, plant_context)
        half = 0.5 * self.spec.link_length * R[:, :, 0]
        u = c[:-1] - c[1:]  # chord from link n+1's centre to link n's: a pull along it is tension
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        f_J = np.array([F[j.index()].translational() for j in self.carrier_joints])
        tension = np.einsum("nij,nj,ni->n", R[1:], f_J, u)
        gap = np.linalg.norm((c[1:] - half[1:]) - (c[:-1] + half[:-1]), axis=1)
        return RopeMeasurement(tension=tension, gap=gap, broken=bool(np.max(tension) > self.spec.tension_limit))


def _rope_props(spec: RopeSpec) -> ProximityProperties:
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(spec.mu, spec.mu))
    props.AddProperty("material", "point_contact_stiffness", spec.contact_stiffness)
    props.AddProperty("material", "hunt_crossley_dissipation", 20.0)
    return props


def add_table(plant: MultibodyPlant, height: float = 0.0, size=(1.6, 1.2), mu: float = 0.5,
              color=(0.2, 0.5, 0.25, 1.0), center_xy=(0.0, 0.0)):
    """A table slab welded to the world, top face at z = ``height``, centred at ``center_xy`` (m); returns the body."""
    from pydrake.geometry import Box

    body = plant.AddRigidBody("table", plant.AddModelInstance("table"),
                              SpatialInertia(1.0, np.zeros(3), UnitInertia(1, 1, 1)))
    X_BG = RigidTransform([0.0, 0.0, -0.025])
    box = Box(size[0], size[1], 0.05)
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
    props.AddProperty("material", "point_contact_stiffness", 2e4)
    props.AddProperty("material", "hunt_crossley_dissipation", 20.0)
    plant.RegisterCollisionGeometry(body, X_BG, box, "table_collision", props)
    plant.RegisterVisualGeometry(body, X_BG, box, "table_visual", np.asarray(color))
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform([center_xy[0], center_xy[1], height]))
    return body


def _revolute(plant, name, parent_frame, child_body, X_CJc, axis):
    child_frame = child_body.body_frame() if X_CJc is None else plant.AddFrame(
        FixedOffsetFrame(name + "_jc", child_body.body_frame(), X_CJc))
    return plant.AddJoint(RevoluteJoint(name, parent_frame, child_frame, axis, 0.0))


def add_rope(plant: MultibodyPlant, spec: RopeSpec = RopeSpec(), name: str = "rope", scene_graph=None) -> RopeHandles:
    """Adds a rope (and, with ``spec.driven_end``, its end driver) to ``plant`` before ``Finalize()``.

    Parameters
    ----------
    plant : MultibodyPlant (discrete, SAP family; not finalised).
    spec : RopeSpec.
    name : model instance name (the driver is ``name + "_driver"``).
    scene_graph : SceneGraph the plant is registered with; needed to filter contact between adjacent links.
        Without it only bodies joined directly by a joint are filtered, i.e. no link pair (they meet through an
        intermediate body), and adjacent capsules would collide at their overlapping caps.

    Returns
    -------
    RopeHandles.  Place the rope with :func:`straight_rope_pose` (or ``plant.SetFreeBodyPose`` on ``links[0]``);
    all bending joints at 0 make it straight along link 0's x axis.
    """
    spec.validate()
    if plant.is_finalized():
        raise ValueError("plant must not be finalised: add_rope adds bodies and joints")
    instance = plant.AddModelInstance(name)
    L, r = spec.link_length, spec.radius
    M_link = SpatialInertia.SolidCapsuleWithDensity(spec.density, r, L, [1.0, 0.0, 0.0])
    M_mid = SpatialInertia.SolidSphereWithMass(_INTERMEDIATE_MASS, 0.001)
    X_LG = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2))  # Drake capsules lie along z; the link's x
    props = _rope_props(spec)
    links, mids, bend, carrier = [], [], [], []
    for n in range(spec.n_links):
        b = plant.AddRigidBody(f"{name}_link{n}", instance, M_link)
        plant.RegisterCollisionGeometry(b, X_LG, Capsule(r, L), f"{name}_link{n}_collision", props)
        plant.RegisterVisualGeometry(b, X_LG, Capsule(r, L), f"{name}_link{n}_visual", np.asarray(spec.color))
        links.append(b)
    X_start = RigidTransform([-L / 2, 0.0, 0.0])
    X_end = RigidTransform([L / 2, 0.0, 0.0])
    for n in range(spec.n_links - 1):
        mid = plant.AddRigidBody(f"{name}_mid{n}", instance, M_mid)
        mids.append(mid)
        p_end = plant.AddFrame(FixedOffsetFrame(f"{name}_link{n}_end", links[n].body_frame(), X_end))
        jz = _revolute(plant, f"{name}_bend{n}_z", p_end, mid, None, [0.0, 0.0, 1.0])
        jy = _revolute(plant, f"{name}_bend{n}_y", mid.body_frame(), links[n + 1], X_start, [0.0, 1.0, 0.0])
        bend += [jz, jy]
        carrier.append(jy)
    for j in bend:
        act = plant.AddJointActuator(j.name() + "_act", j)
        act.set_controller_gains(PdControllerGains(p=spec.bending_stiffness, d=spec.bending_damping))
    handles = RopeHandles(spec=spec, instance=instance, links=links, intermediates=mids, bend_joints=bend,
                          carrier_joints=carrier)
    if spec.driven_end:
        _add_driver(plant, spec, name, handles, X_start, M_mid)
    if scene_graph is not None:
        fm = scene_graph.collision_filter_manager()
        for n in range(spec.n_links - 1):
            pair = plant.CollectRegisteredGeometries([links[n], links[n + 1]])
            fm.Apply(CollisionFilterDeclaration().ExcludeWithin(pair))
    return handles


def _add_driver(plant, spec: RopeSpec, name: str, handles: RopeHandles, X_start, M_mid) -> None:
    drv = plant.AddModelInstance(name + "_driver")
    M_h = SpatialInertia.SolidSphereWithMass(_HANDLE_MASS, 0.004)
    frames = [plant.world_frame()]
    joints = []
    for k, axis in enumerate(np.eye(3)):
        b = plant.AddRigidBody(f"{name}_handle" if k == 2 else f"{name}_slider{k}", drv,
                               M_h if k == 2 else SpatialInertia.SolidSphereWithMass(_HANDLE_MASS, 0.004))
        j = plant.AddJoint(PrismaticJoint(f"{name}_drive_{'xyz'[k]}", frames[-1], b.body_frame(), axis))
        joints.append(j)
        frames.append(b.body_frame())
        act = plant.AddJointActuator(j.name() + "_act", j)
        act.set_controller_gains(PdControllerGains(p=spec.driver_stiffness, d=spec.driver_damping))
    handle = plant.GetBodyByName(f"{name}_handle", drv)
    plant.RegisterVisualGeometry(handle, RigidTransform(), Sphere(0.006), f"{name}_handle_visual",
                                 np.array([0.2, 0.2, 0.9, 1.0]))
    mid = plant.AddRigidBody(f"{name}_mid_handle", drv, M_mid)
    _revolute(plant, f"{name}_hold_z", handle.body_frame(), mid, None, [0.0, 0.0, 1.0])
    _revolute(plant, f"{name}_hold_y", mid.body_frame(), handles.links[0], X_start, [0.0, 1.0, 0.0])
    handles.intermediates.append(mid)
    handles.driver_instance = drv
    handles.driver_joints = joints
    handles.handle = handle


def straight_rope_pose(plant: MultibodyPlant, plant_context, handles: RopeHandles, p_W0, heading: float = 0.0) -> None:
    """Puts the rope straight, starting at ``p_W0`` (3,) and pointing along the world-plane angle ``heading`` (rad).

    Sets every bending joint to 0 and link 0's pose (free rope) or the driver's joints (driven rope, hold joints
    set to ``heading`` about z).
    """
    p = np.array(p_W0, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"p_W0 must be a finite (3,) point, got {p_W0!r}")
    for j in handles.bend_joints:
        j.set_angle(plant_context, 0.0)
    L = handles.spec.link_length
    R = RotationMatrix.MakeZRotation(heading)
    if handles.driver_instance is None:
        plant.SetFreeBodyPose(plant_context, handles.links[0], RigidTransform(R, p + R.multiply([L / 2, 0.0, 0.0])))
    else:
        for j, v in zip(handles.driver_joints, p):
            j.set_translation(plant_context, v)
        plant.GetJointByName(handles.links[0].name().replace("_link0", "") + "_hold_z",
                             handles.driver_instance).set_angle(plant_context, heading)


def rope_along(plant: MultibodyPlant, plant_context, handles: RopeHandles, joints_W) -> None:
    """Lays a free rope (no driver) along the joint points ``joints_W`` (N + 1, 3) of its links (spacing the link
    length, e.g. :func:`models.rope_shapes.chain_along`): link 0's free pose, then every bending pair (z, y) from the
    next link's direction in the current link's frame (x along the link; no twist accumulates: the chain has none)."""
    J = np.asarray(joints_W, float)
    N = handles.spec.n_links
    if J.shape != (N + 1, 3) or not np.all(np.isfinite(J)):
        raise ValueError(f"joints_W must be a finite ({N + 1}, 3) array, got shape {J.shape}")
    if handles.driver_instance is not None:
        raise ValueError("rope_along lays a free rope; this one has a driven end")
    d = np.diff(J, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = d[0]
    up = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(up, x)
    y /= np.linalg.norm(y)
    R = np.column_stack([x, y, np.cross(x, y)])
    plant.SetFreeBodyPose(plant_context, handles.links[0],
                          RigidTransform(RotationMatrix(R), J[0] + 0.5 * handles.spec.link_length * x))
    for n in range(N - 1):
        local = R.T @ d[n + 1]
        tz, ty = np.arctan2(local[1], local[0]), -np.arcsin(np.clip(local[2], -1.0, 1.0))
        handles.bend_joints[2 * n].set_angle(plant_context, float(tz))
        handles.bend_joints[2 * n + 1].set_angle(plant_context, float(ty))
        R = R @ RotationMatrix.MakeZRotation(tz).matrix() @ RotationMatrix.MakeYRotation(ty).matrix()


# ----------------------------------------------------------------------------------------------------------------
# Grasping by weld constraints

# Grasp frame P on the gripper, relative to its TCP frame T: the link's x along T.y, its z along −T.z (up when the
# gripper points down), so R_TP has columns [T.y, T.x, −T.z]; the second variant is turned by π about P's z.
_R_TP = (RotationMatrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])),
         RotationMatrix(np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])))


@dataclass
class GraspWelds:
    """The weld constraints of one gripper on every rope link (see the module docstring).

    Attributes
    ----------
    gripper : RigidBody the grasp frame P is fixed to.
    X_GP : tuple of two RigidTransforms, the grasp frame's two orientation variants in the gripper body frame G.
    ids : list of N pairs of MultibodyConstraintId (link n: variant 0, variant 1).
    links : the rope's N link bodies.
    """

    gripper: object
    X_GP: tuple
    ids: list
    links: list

    def p_WP(self, plant: MultibodyPlant, plant_context) -> np.ndarray:
        """The grasp point in the world frame, (3,) m."""
        return plant.EvalBodyPoseInWorld(plant_context, self.gripper).multiply(self.X_GP[0].translation())


def add_grasp_welds(plant: MultibodyPlant, gripper_body, X_GT: RigidTransform, handles: RopeHandles,
                    depth: float = 0.0, scene_graph=None, filter_bodies=()) -> GraspWelds:
    """Adds 2 N weld constraints between a gripper and the rope's links, before ``Finalize()`` (SAP only).

    Parameters
    ----------
    plant : MultibodyPlant (not finalised, SAP).
    gripper_body : the gripper's RigidBody G.
    X_GT : pose of the gripper's TCP frame T in G.
    handles : RopeHandles of the rope.
    depth : the grasp point's offset along T's z (m): P = T translated by ``depth`` T.z.
    scene_graph : if given, collisions between ``filter_bodies`` (e.g. the gripper and its fingers) and the rope
        are filtered.
    filter_bodies : bodies whose contact with the rope is filtered.

    Returns
    -------
    GraspWelds.  Call :func:`release_grasp` on a new context: Drake creates constraints switched on.
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalised: add_grasp_welds adds constraints")
    if not np.isfinite(depth):
        raise ValueError(f"depth must be finite (m), got {depth!r}")
    p_GP = X_GT.multiply([0.0, 0.0, float(depth)])
    X_GP = tuple(RigidTransform(X_GT.rotation().multiply(R), p_GP) for R in _R_TP)
    ids = [tuple(plant.AddWeldConstraint(gripper_body, X, link, RigidTransform()) for X in X_GP)
           for link in handles.links]
    if scene_graph is not None and filter_bodies:
        rope = plant.CollectRegisteredGeometries(handles.links)
        tool = plant.CollectRegisteredGeometries(list(filter_bodies))
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(rope, tool))
    return GraspWelds(gripper=gripper_body, X_GP=X_GP, ids=ids, links=list(handles.links))


def release_grasp(plant: MultibodyPlant, plant_context, welds: GraspWelds) -> None:
    """Switches every weld of ``welds`` off (the jaws open)."""
    for pair in welds.ids:
        for cid in pair:
            plant.SetConstraintActiveStatus(plant_context, cid, False)


def grasped_link(plant: MultibodyPlant, plant_context, welds: GraspWelds) -> int | None:
    """Index of the link held by ``welds`` (an active weld), or None."""
    for n, pair in enumerate(welds.ids):
        if any(plant.GetConstraintActiveStatus(plant_context, cid) for cid in pair):
            return n
    return None


def grasp_nearest_link(plant: MultibodyPlant, plant_context, welds: GraspWelds, capture_distance: float = 0.015
                       ) -> int | None:
    """The jaws close: welds the link whose centre is nearest the grasp point, if within ``capture_distance`` (m).

    Of the link's two weld variants the one whose frame is closer in orientation to the link's is switched on.
    Any earlier grasp of this gripper is released first.

    Returns
    -------
    The grasped link index, or None (nothing within reach: the jaws close on air).
    """
    if not (np.isfinite(capture_distance) and capture_distance > 0):
        raise ValueError(f"capture_distance must be a finite number > 0 (m), got {capture_distance!r}")
    release_grasp(plant, plant_context, welds)
    X_WG = plant.EvalBodyPoseInWorld(plant_context, welds.gripper)
    p_WP = X_WG.multiply(welds.X_GP[0].translation())
    X_WL = [plant.EvalBodyPoseInWorld(plant_context, b) for b in welds.links]
    d = np.array([np.linalg.norm(X.translation() - p_WP) for X in X_WL])
    n = int(np.argmin(d))
    if d[n] > capture_distance:
        return None
    R_WL = X_WL[n].rotation()
    angles = [(X_WG.rotation().multiply(X.rotation())).InvertAndCompose(R_WL).ToAngleAxis().angle()
              for X in welds.X_GP]
    plant.SetConstraintActiveStatus(plant_context, welds.ids[n][int(np.argmin(angles))], True)
    return n
