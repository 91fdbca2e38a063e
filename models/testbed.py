"""Procedural testbed parts: the ATI Mini45-size F/T sensor body, the peg tool, the chamfered hole block and a
parallel-jaw gripper of the size of a Schunk WSG 50 (as Drake's own WSG model); peg and hole of the dissertation's
Table 2.1.

Frames (monogram notation):
- ``ft_sensor`` body S: origin on the flange face, z along the tool axis; welded to the arm's ``tool0``.
- ``tool`` body T: welded to S at the sensor's tool face (z = ``FtSensorSpec.thickness``) by the joint ``ft_weld``,
  whose reaction wrench is the F/T reading.  Frame ``tcp`` on T: the centre of the peg's end face, z out of the peg.
- ``hole_block`` body H: origin at the bore axis on the block's top face, z out of the hole (up).

The bore is not convex, so it is a ring of ``segments`` convex prisms.  Each prism's (r, z) cross-section is the convex
pentagon (R, −depth) → (R_out, −depth) → (R_out, 0) → (R + c, 0) → (R, −c): one convex piece carries both its bore
facet and its 45° chamfer facet, so there is no box top face (no "ledge") under the chamfer where they meet.

Point contact on the faces next to the junction gets exactly the chamfer and bore normals (``tests/test_station.py``);
where the peg's *corner* (end-face rim) meets the convex pieces' junction *edge* the penetration direction is
ill-defined and FCL reports normals more vertical than either face's — a corner-on-edge artefact of point contact, not a
modelled ledge (``docs/drake_facts.md``; measured: ``docs/notes/station.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import Box, Convex, Cylinder, InMemoryMesh, ProximityProperties
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import PrismaticJoint, SpatialInertia, UnitInertia

__all__ = [
    "FtSensorSpec", "PegSpec", "HoleSpec", "contact_properties", "add_ft_sensor", "add_peg", "add_hole_block",
    "add_gripper", "hole_segment_vertices", "peg_vertices",
]

ALUMINIUM_DENSITY = 2700.0  # kg/m³, 6061-T6


@dataclass
class FtSensorSpec:
    """ATI Mini45 size: Ø45 × 15.7 mm, 92 g."""

    diameter: float = 0.045
    thickness: float = 0.0157
    mass: float = 0.092


@dataclass
class PegSpec:
    """The dissertation's peg (Ø25.370 mm h7, aluminium) in a Ø40 × 20 mm holder.

    ``edge_radius`` (m) rounds the tip's edges (a deburred turned part; size and why: docs/derivations/peg_edge.md):
    the collision geometry is then one convex polytope — ``facets`` sides around (facets at radius r, corners
    1/cos(π/facets) out), ``edge_facets`` facets over each rounded edge — whose contact normals at the hole's
    chamfer–bore edge stay between the two faces' normals.  ``tip_chamfer`` (m): a 45° chamfer of that width on the
    tip (its two edges rounded too).  ``edge_radius = 0``: the sharp-edged cylinder primitive.
    """

    diameter: float = 0.025370
    length: float = 0.060
    holder_diameter: float = 0.040
    holder_length: float = 0.020
    edge_radius: float = 0.0
    facets: int = 96
    edge_facets: int = 6
    tip_chamfer: float = 0.0


@dataclass
class HoleSpec:
    """The hole block: Ø(peg + clearance) bore, 1 mm × 45° chamfer, ``depth`` deep, ``segments`` convex pieces.

    ``clearance`` is diametral (the dissertation's H7/h7 fit: 0.030 mm).  The ring's facets are at the apothem R; its
    corners lie at R / cos(π / segments) (+6.8 µm for 96 segments at R = 12.7 mm).
    """

    clearance: float = 30e-6
    chamfer: float = 0.001
    depth: float = 0.030
    wall: float = 0.015
    segments: int = 96
    base_height: float = 0.25  # a pedestal lifts the top face this far above the frame the block is placed in


def contact_properties(mu: float, stiffness: float = 1e7, dissipation: float = 50.0) -> ProximityProperties:
    """Point-contact properties for a tight fit (``docs/drake_facts.md``): stiff, no SAP relaxation time, Coulomb
    ``mu``."""
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
    props.AddProperty("material", "point_contact_stiffness", stiffness)
    props.AddProperty("material", "hunt_crossley_dissipation", dissipation)
    props.AddProperty("material", "relaxation_time", 0.0)
    return props


def _cylinder_inertia(density: float, radius: float, length: float, p_BoBcm: np.ndarray) -> SpatialInertia:
    """Spatial inertia of a z-axis solid cylinder centred at ``p_BoBcm``, about Bo, expressed in B."""
    M = SpatialInertia.SolidCylinderWithDensity(density, radius, length, [0.0, 0.0, 1.0])
    return M.Shift(-np.asarray(p_BoBcm, float))


def add_ft_sensor(plant, parent_frame, instance, spec: FtSensorSpec = FtSensorSpec(), mu: float = 0.3):
    """Adds the F/T sensor body ``ft_sensor`` (S) welded to ``parent_frame``; returns the body."""
    r, h = spec.diameter / 2, spec.thickness
    density = spec.mass / (np.pi * r * r * h)
    body = plant.AddRigidBody("ft_sensor", instance, _cylinder_inertia(density, r, h, [0, 0, h / 2]))
    X_SG = RigidTransform([0, 0, h / 2])
    plant.RegisterVisualGeometry(body, X_SG, Cylinder(r, h), "ft_sensor_visual", [0.6, 0.6, 0.65, 1.0])
    plant.WeldFrames(parent_frame, body.body_frame(), RigidTransform())
    return body


def add_peg(plant, sensor_body, instance, spec: PegSpec = PegSpec(), sensor: FtSensorSpec = FtSensorSpec(),
            mu: float = 0.3, stiffness: float = 1e7):
    """Adds the peg tool T (holder + peg) welded to the sensor's tool face by joint ``ft_weld``.

    Returns ``(body, weld_joint, tcp_frame)``.  T's origin is at the sensor's tool face; the TCP is at
    z = holder_length + length (the peg's end-face centre).
    """
    rh, lh = spec.holder_diameter / 2, spec.holder_length
    rp, lp = spec.diameter / 2, spec.length
    M = _cylinder_inertia(ALUMINIUM_DENSITY, rh, lh, [0, 0, lh / 2])
    M += _cylinder_inertia(ALUMINIUM_DENSITY, rp, lp, [0, 0, lh + lp / 2])
    body = plant.AddRigidBody("tool", instance, M)
    plant.RegisterVisualGeometry(body, RigidTransform([0, 0, lh / 2]), Cylinder(rh, lh), "holder_visual",
                                 [0.3, 0.3, 0.35, 1.0])
    X_TPeg = RigidTransform([0, 0, lh + lp / 2])
    plant.RegisterVisualGeometry(body, X_TPeg, Cylinder(rp, lp), "peg_visual", [0.75, 0.75, 0.8, 1.0])
    if spec.edge_radius > 0:  # the rounded-rim polytope, its end face at the TCP, pointing along +z_T
        mesh = InMemoryMesh(mesh_file=MemoryFile(_obj_text(peg_vertices(spec)), ".obj", "peg.obj"))
        X_TTip = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0, 0, lh + lp])
        plant.RegisterCollisionGeometry(body, X_TTip, Convex(mesh), "peg_collision", contact_properties(mu, stiffness))
    else:
        plant.RegisterCollisionGeometry(body, X_TPeg, Cylinder(rp, lp), "peg_collision",
                                        contact_properties(mu, stiffness))
    weld = plant.WeldFrames(sensor_body.body_frame(), body.body_frame(), RigidTransform([0, 0, sensor.thickness]))
    tcp = plant.AddFrame(_fixed_frame("tcp", body, RigidTransform([0, 0, lh + lp])))
    return body, weld, tcp


def _fillet(polyline, radius: float, n: int) -> list[tuple[float, float]]:
    """The convex (r, z) polyline with every interior corner replaced by a circular arc of ``radius`` tangent to both
    edges, sampled at ``n`` + 1 points (the corner's end points are kept where the arc would not fit)."""
    P = [np.asarray(p, float) for p in polyline]
    out = [tuple(P[0])]
    for a, b, c in zip(P[:-2], P[1:-1], P[2:]):
        u, v = (a - b) / np.linalg.norm(a - b), (c - b) / np.linalg.norm(c - b)
        half = np.arccos(np.clip(u @ v, -1.0, 1.0)) / 2  # half the interior angle
        d = radius / np.tan(half)  # from the corner to the tangent points
        if radius <= 0 or d > min(np.linalg.norm(a - b), np.linalg.norm(c - b)) / 2 + 1e-12:
            out.append(tuple(b))
            continue
        t0, t1 = b + d * u, b + d * v
        centre = b + (radius / np.sin(half)) * (u + v) / np.linalg.norm(u + v)
        a0, a1 = (np.arctan2(*(q - centre)[::-1]) for q in (t0, t1))
        sweep = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        out += [tuple(centre + radius * np.array([np.cos(a0 + s * sweep), np.sin(a0 + s * sweep)]))
                for s in np.linspace(0.0, 1.0, n + 1)]
    out.append(tuple(P[-1]))
    return out


def peg_vertices(spec: PegSpec) -> np.ndarray:
    """(V, 3) vertices of the peg's collision polytope in a frame with the end-face centre at the origin and the peg
    along +z: ``facets``-gon rings (facets at the radius of each profile point) over the (r, z) profile — the end face,
    the ``tip_chamfer`` (45°, width w; none if 0), the side up to ``length`` — with its convex corners rounded by
    ``edge_radius`` in ``edge_facets`` steps each; plus the end-face centre and the top centre."""
    r, e, n, w = spec.diameter / 2, spec.edge_radius, spec.facets, spec.tip_chamfer
    if not (0 < e < r and n >= 8 and spec.edge_facets >= 1 and 0 <= w < r / 2):
        raise ValueError(f"PegSpec needs 0 < edge_radius < radius, facets >= 8, edge_facets >= 1, 0 <= tip_chamfer < "
                         f"radius / 2; got {spec.edge_radius}, {spec.facets}, {spec.edge_facets}, {spec.tip_chamfer}")
    corners = [(0.0, 0.0)] + ([(r - w, 0.0), (r, w)] if w > 0 else [(r, 0.0)]) + [(r, spec.length)]
    profile = _fillet(corners, e, spec.edge_facets)[1:]  # without the end-face centre (added below)
    angles = 2 * np.pi * (np.arange(n) + 0.5) / n
    ring = np.column_stack([np.cos(angles), np.sin(angles)]) / np.cos(np.pi / n)
    V = [np.zeros(3), [0.0, 0.0, spec.length]]
    for rho, z in profile:
        V += [np.array([x, y, z]) for x, y in rho * ring]
    return np.array(V)


def _fixed_frame(name, body, X_BF):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), X_BF)


def hole_segment_vertices(R: float, spec: HoleSpec, i: int) -> np.ndarray:
    """(10, 3) vertices, in H, of the convex prism of segment ``i`` (of ``spec.segments``) around a bore of apothem R.

    The prism spans the angle [θ_i − π/n, θ_i + π/n]; its inner face is the polygon facet at apothem R, and it is
    extruded radially along θ_i (so neighbouring prisms overlap behind the bore surface, never in front of it).
    """
    n, c = spec.segments, spec.chamfer
    R_out = R + c + spec.wall
    half = np.pi / n
    theta = 2 * np.pi * i / n
    u = np.array([np.cos(theta), np.sin(theta), 0.0])  # radial (facet normal, pointing into the wall)
    t = np.array([-np.sin(theta), np.cos(theta), 0.0])  # tangential
    rz = [(R, -spec.depth), (R_out, -spec.depth), (R_out, 0.0), (R + c, 0.0), (R, -c)]  # convex pentagon (r, z)
    verts = []
    for r, z in rz:
        w = r * np.tan(half) * 1.02  # tangential half-width at radius r (2 % overlap closes seams behind the facet)
        for s in (-1.0, 1.0):
            verts.append(r * u + s * w * t + [0.0, 0.0, z])
    return np.array(verts)


def _obj_text(vertices: np.ndarray) -> str:
    """An OBJ with ``vertices`` only (Convex takes the hull; faces are implied)."""
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    lines.append("f 1 2 3")  # one face keeps strict OBJ readers happy; the convex hull is computed from the vertices
    return "\n".join(lines) + "\n"


def add_hole_block(plant, instance, X_WH: RigidTransform, peg: PegSpec = PegSpec(), spec: HoleSpec = HoleSpec(),
                   mu: float = 0.3, stiffness: float = 1e7):
    """Adds the hole block H (welded to the world at ``X_WH``) with a Ø(peg.diameter + clearance) chamfered bore.

    Returns the body.  H's origin is at the bore axis on the top face; the pedestal below is part of H.
    """
    if not spec.segments >= 96:
        raise ValueError(f"spec.segments must be >= 96 (the bore's rim radius varies more than the clearance), "
                         f"got {spec.segments}")
    if not spec.clearance > 0:
        raise ValueError(f"spec.clearance must be > 0 (diametral, m), got {spec.clearance}")
    R = (peg.diameter + spec.clearance) / 2
    body = plant.AddRigidBody("hole_block", instance, SpatialInertia.SolidBoxWithDensity(
        ALUMINIUM_DENSITY, 0.06, 0.06, spec.depth))
    props = contact_properties(mu, stiffness)
    colour = [0.55, 0.6, 0.7, 1.0]
    for i in range(spec.segments):
        mesh = InMemoryMesh(mesh_file=MemoryFile(_obj_text(hole_segment_vertices(R, spec, i)), ".obj", f"seg{i}.obj"))
        shape = Convex(mesh)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"bore_{i}", props)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, f"bore_{i}_visual", colour)
    R_out = R + spec.chamfer + spec.wall
    floor = Box(2 * R_out, 2 * R_out, 0.005)
    X_HFloor = RigidTransform([0, 0, -spec.depth - 0.0025])
    plant.RegisterCollisionGeometry(body, X_HFloor, floor, "bore_floor", props)
    plant.RegisterVisualGeometry(body, X_HFloor, floor, "bore_floor_visual", colour)
    if spec.base_height > spec.depth + 0.005:
        ped_h = spec.base_height - spec.depth - 0.005
        X_HPed = RigidTransform([0, 0, -spec.depth - 0.005 - ped_h / 2])
        plant.RegisterVisualGeometry(body, X_HPed, Box(0.08, 0.08, ped_h), "pedestal_visual", [0.3, 0.3, 0.3, 1.0])
    plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WH @ RigidTransform([0, 0, spec.base_height]))
    return body


def add_gripper(plant, parent_frame, instance, mu: float = 1.0):
    """Adds a parallel-jaw gripper of WSG-50 size welded to ``parent_frame`` (its z along the approach axis).

    Body box 0.146 × 0.0725 × 0.05 m, 0.99 kg; two 0.05 kg fingers (0.012 × 0.082 × 0.02 m) on prismatic joints
    ``left_finger_joint`` / ``right_finger_joint`` along ∓x, 0–0.055 m travel, 80 N.  Returns ``(body, tcp_frame)``;
    the TCP frame ``tcp`` sits between the fingertips.
    """
    body_size = (0.146, 0.0725, 0.05)
    finger_size = (0.012, 0.082, 0.02)
    body = plant.AddRigidBody("gripper", instance, SpatialInertia(
        0.99, [0, 0, 0], UnitInertia(6.39e-4 / 0.99, 1.963e-3 / 0.99, 2.190e-3 / 0.99)))
    # Body box with its long side along x, its thickness along the approach z.
    X_GBox = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [0, 0, body_size[2] / 2])
    box = Box(body_size[0], body_size[2], body_size[1])
    plant.RegisterVisualGeometry(body, X_GBox, box, "gripper_visual", [0.4, 0.4, 0.45, 1.0])
    plant.RegisterCollisionGeometry(body, X_GBox, box, "gripper_collision", contact_properties(mu, 1e5))
    plant.WeldFrames(parent_frame, body.body_frame(), RigidTransform())
    finger_inertia = SpatialInertia(0.05, [0, 0, 0], UnitInertia(2.97e-5 / 0.05, 2.27e-6 / 0.05, 2.86e-5 / 0.05))
    z_f = body_size[2] + finger_size[1] / 2
    for side, sign in (("left", -1.0), ("right", 1.0)):
        finger = plant.AddRigidBody(f"{side}_finger", instance, finger_inertia)
        shape = Box(finger_size[0], finger_size[2], finger_size[1])
        plant.RegisterVisualGeometry(finger, RigidTransform(), shape, f"{side}_finger_visual", [0.2, 0.2, 0.2, 1.0])
        plant.RegisterCollisionGeometry(finger, RigidTransform(), shape, f"{side}_finger_collision",
                                        contact_properties(mu, 1e5))
        # The joint's parent frame sits where the closed finger's centre is (fingertips touching at the centre line).
        F_base = plant.AddFrame(_fixed_frame(f"{side}_finger_base", body,
                                             RigidTransform([sign * finger_size[0] / 2, 0, z_f])))
        joint = plant.AddJoint(PrismaticJoint(
            f"{side}_finger_joint", F_base, finger.body_frame(), [sign, 0, 0],
            pos_lower_limit=0.0, pos_upper_limit=0.055, damping=2.0))
        joint.set_default_translation(0.0)
        plant.AddJointActuator(f"{side}_finger_actuator", joint, 80.0)
    tcp = plant.AddFrame(_fixed_frame("tcp", body, RigidTransform([0, 0, body_size[2] + finger_size[1] * 0.75])))
    return body, tcp
