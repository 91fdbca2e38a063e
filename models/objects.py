"""The six procedural object families of the grasping experiments (dissertation Sec. 5.4, Figs. 5.5-5.6) and their
adder for a ``MultibodyPlant``.

Every object is one rigid body made of convex pieces (Drake ``Box``, ``Cylinder``, ``Capsule``, ``Sphere`` and
``Convex`` prisms); articulated families (pliers, toy manipulator, toy humanoid) are built at their sampled joint
angles.  The object frame O has z up and its lowest point at z = 0: ``X_WO = [R_z(yaw), (x, y, table_z)]`` puts it
on a table at rest.  Lengths in m, angles in rad, masses in kg (densities of steel, ceramic, plastic).

Families and parameters (``sample_object(family, rng)``; ``source_object(family)`` is the one object per family
whose grasps are demonstrated, ``models/make_grasp_database.py``)::

    cup          radius, height, wall, handle (0/1), handle_reach            ceramic, 16 wall sectors + bottom
    pliers       jaw_length, handle_length, opening (rad; closed ~0), width, thickness   steel
    wrench       length, head (jaw opening), end_a / end_b (0 open, 1 ring), thickness    steel
    adapter      cable_length, c1, c2, c3 (heading Fourier coefficients, rad)  a connector and a barrel plug
                 joined by a capsule cable
    manipulator  q1 (base yaw), q2 (shoulder from vertical), q3 (elbow), q4 (wrist), scale     aluminium base
    humanoid     arm_l, arm_r (shoulder abduction), leg_l, leg_r (hip abduction), head_turn, scale  plastic

:func:`object_grasps` gives each family's task-aware grasps as poses ``X_OG`` (4, 4) of the gripper's pinch frame G
in O: x_G the grasp (closing) axis, z_G the approach direction (from the gripper into the object), the origin the
grasp centre.  For the source object they are the demonstration; for any other object of the family they are the
ground truth against which transferred grasps are measured.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import Box, Capsule, Convex, Cylinder, InMemoryMesh, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import CalcSpatialInertia, SpatialInertia

__all__ = ["FAMILIES", "Piece", "ObjectSpec", "sample_object", "source_object", "make_object", "object_grasps",
           "add_object", "rest_pose", "distractor_object", "grasp_frame"]

FAMILIES = ("cup", "pliers", "wrench", "adapter", "manipulator", "humanoid")

STEEL, CERAMIC, PLASTIC, ALUMINIUM, RUBBER = 7850.0, 2300.0, 1100.0, 2700.0, 1300.0


@dataclass
class Piece:
    """One convex piece of an object.

    ``shape`` "box" (dims = (lx, ly, lz)), "cylinder" / "capsule" (dims = (radius, length), axis z of P), "sphere"
    (dims = (radius,)) or "convex" (``vertices`` (V, 3) in P, the hull is the piece).  ``X_OP`` (4, 4): the
    piece's pose in O.  ``density`` in kg/m³.
    """

    shape: str
    dims: tuple = ()
    X_OP: np.ndarray = field(default_factory=lambda: np.eye(4))
    density: float = PLASTIC
    vertices: np.ndarray | None = None
    color: tuple = (0.7, 0.7, 0.7, 1.0)

    def drake_shape(self, name: str = "piece"):
        if self.shape == "box":
            return Box(*self.dims)
        if self.shape == "cylinder":
            return Cylinder(*self.dims)
        if self.shape == "capsule":
            return Capsule(*self.dims)
        if self.shape == "sphere":
            return Sphere(*self.dims)
        if self.shape == "convex":
            lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in np.asarray(self.vertices, float)]
            lines.append("f 1 2 3")  # Convex takes the hull of the vertices; one face keeps OBJ readers happy
            return Convex(InMemoryMesh(mesh_file=MemoryFile("\n".join(lines) + "\n", ".obj", f"{name}.obj")))
        raise ValueError(f"Piece.shape must be box, cylinder, capsule, sphere or convex, got {self.shape!r}")

    def corners(self) -> np.ndarray:
        """Points (K, 3) in O on the piece's boundary that include its extreme points along the O axes (for the
        rest height and bounding boxes)."""
        R, p = self.X_OP[:3, :3], self.X_OP[:3, 3]
        if self.shape == "convex":
            return np.asarray(self.vertices, float) @ R.T + p
        if self.shape == "box":
            P = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.array(self.dims) / 2
            return P @ R.T + p
        if self.shape == "sphere":
            return p + self.dims[0] * np.vstack([np.eye(3), -np.eye(3)])
        r, L = self.dims
        d = R[:, 2]
        ends = [p - d * L / 2, p + d * L / 2]
        if self.shape == "capsule":
            return np.vstack([e + r * np.vstack([np.eye(3), -np.eye(3)]) for e in ends])
        out = []
        for e in ends:
            for k in range(3):  # the rim's extreme points along each O axis
                v = np.eye(3)[k] - d[k] * d
                n = np.linalg.norm(v)
                if n > 1e-9:
                    out += [e + r * v / n, e - r * v / n]
            out.append(e)
        return np.array(out)


@dataclass
class ObjectSpec:
    """An object of one family: its parameters and its pieces, in O (lowest point at z = 0)."""

    family: str
    params: dict
    pieces: list
    mu: float = 0.6

    def spatial_inertia(self) -> SpatialInertia:
        """Sum of the pieces' solid inertias about Oo, expressed in O (overlaps are counted twice)."""
        M = SpatialInertia.Zero()
        for i, p in enumerate(self.pieces):
            Mp = CalcSpatialInertia(p.drake_shape(f"mass{i}"), p.density)  # about Po, in P
            X = RigidTransform(self.X(p))
            M += Mp.ReExpress(X.rotation()).Shift(-X.translation())
        return M

    def mass(self) -> float:
        return float(self.spatial_inertia().get_mass())

    @staticmethod
    def X(piece: Piece) -> np.ndarray:
        return np.asarray(piece.X_OP, float)

    def corners(self) -> np.ndarray:
        return np.vstack([p.corners() for p in self.pieces])


# ---------------------------------------------------------------------------------------------------------------
# small helpers


def _T(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    X[:3, 3] = p
    return X


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _z_to(d) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``d`` (x as close to world x or y as possible)."""
    z = np.asarray(d, float) / np.linalg.norm(d)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    return np.c_[x, np.cross(z, x), z]


def _segment(kind: str, a, b, r: float, density: float, color) -> Piece:
    """A cylinder or capsule of radius r from point a to point b (O frame)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    return Piece(kind, (r, L), _T(_z_to(b - a), (a + b) / 2), density, color=color)


def _prism(poly_xy, z0: float, z1: float, density: float, color) -> Piece:
    """A convex prism over the convex polygon ``poly_xy`` (K, 2) between heights z0 < z1 (O frame)."""
    P = np.asarray(poly_xy, float)
    V = np.vstack([np.c_[P, np.full(len(P), z0)], np.c_[P, np.full(len(P), z1)]])
    return Piece("convex", (), np.eye(4), density, vertices=V, color=color)


def _slab(center_xy, direction: float, length: float, w0: float, w1: float, z0: float, z1: float, density, color,
          ) -> Piece:
    """A flat tapered bar (trapezoid prism) from ``center_xy`` along heading ``direction``: width w0 at the start,
    w1 at the end."""
    c = np.asarray(center_xy, float)
    u = np.array([math.cos(direction), math.sin(direction)])
    n = np.array([-u[1], u[0]])
    poly = [c + n * w0 / 2, c - n * w0 / 2, c + u * length - n * w1 / 2, c + u * length + n * w1 / 2]
    return _prism(poly, z0, z1, density, color)


def _ring_sectors(center_xy, r_in: float, r_out: float, z0: float, z1: float, n: int, density, color,
                  a0: float = 0.0, a1: float = 2 * math.pi, arc_points: int = 3) -> list:
    """An annulus (or its part from angle a0 to a1) as ``n`` convex sectors: chords inside, arcs outside."""
    c = np.asarray(center_xy, float)
    out = []
    edges = np.linspace(a0, a1, n + 1)
    for k in range(n):
        lo, hi = edges[k] - 1e-3, edges[k + 1] + 1e-3  # a slight overlap: no seam between sectors
        arc = np.linspace(lo, hi, arc_points)
        poly = [c + r_out * np.array([math.cos(t), math.sin(t)]) for t in arc]
        poly += [c + r_in * np.array([math.cos(hi), math.sin(hi)]), c + r_in * np.array([math.cos(lo), math.sin(lo)])]
        out.append(_prism(poly, z0, z1, density, color))
    return out


def grasp_frame(center, axis, approach) -> np.ndarray:
    """X_OG (4, 4): origin ``center``, x_G along ``axis``, z_G along ``approach`` (made orthogonal to the axis)."""
    x = np.asarray(axis, float)
    x = x / np.linalg.norm(x)
    z = np.asarray(approach, float)
    z = z - (z @ x) * x
    z = z / np.linalg.norm(z)
    return _T(np.c_[x, np.cross(z, x), z], center)


DOWN = (0.0, 0.0, -1.0)


# ---------------------------------------------------------------------------------------------------------------
# the families: each _build_F(params) -> (pieces, grasps [(name, X_OG)])


def _build_cup(p: dict):
    r, h, w = p["radius"], p["height"], p["wall"]
    col = (0.85, 0.85, 0.9, 1.0)
    pieces = _ring_sectors((0, 0), r - w, r, 0.0, h, 16, CERAMIC, col)
    pieces.append(Piece("cylinder", (r - w + 1e-4, 0.006), _T(None, (0, 0, 0.004)), CERAMIC, color=col))
    grasps = []
    rim = h - 0.022  # deep enough that the pads grip the wall, not its top edge
    if p["handle"] >= 0.5:
        s, ht, tb = p["handle_reach"], 0.012, 0.008  # reach beyond the wall, thickness across (y), bar thickness
        z_top, z_bot = 0.85 * h, 0.3 * h
        x_out = r + s
        pieces.append(Piece("box", (s + w, ht, tb), _T(None, (r - w / 2 + (s + w) / 2, 0, z_top)), CERAMIC,
                            color=col))
        pieces.append(Piece("box", (s + w, ht, tb), _T(None, (r - w / 2 + (s + w) / 2, 0, z_bot)), CERAMIC,
                            color=col))
        pieces.append(Piece("box", (tb, ht, z_top - z_bot + tb), _T(None, (x_out, 0, (z_top + z_bot) / 2)), CERAMIC,
                            color=col))
        # the handle's outer bar, gripped across its thickness (y), approached from outside the cup (-x)
        grasps.append(("handle", grasp_frame((x_out, 0, 0.62 * h), (0, 1, 0), (-1, 0, 0))))
    for name, a in (("rim_back", math.pi), ("rim_left", math.pi / 2), ("rim_right", -math.pi / 2)):
        u = np.array([math.cos(a), math.sin(a), 0.0])
        grasps.append((name, grasp_frame(u * (r - w / 2) + [0, 0, rim], u, DOWN)))
    return pieces, grasps


def _build_pliers(p: dict):
    Lj, Lh, th, wd, t = p["jaw_length"], p["handle_length"], p["opening"], p["width"], p["thickness"]
    splay = math.radians(8.0)
    metal, grip = (0.55, 0.57, 0.6, 1.0), (0.8, 0.15, 0.1, 1.0)
    pieces = [Piece("cylinder", (0.6 * wd, t), _T(None, (0, 0, t / 2)), STEEL, color=metal)]
    heads = {}
    for side, sg in (("a", 1.0), ("b", -1.0)):
        jaw = sg * th / 2
        hd = math.pi + sg * (th / 2 + splay)
        pieces.append(_slab((0, 0), jaw, Lj, wd, 0.4 * wd, 0.0, t, STEEL, metal))
        pieces.append(_slab((0, 0), hd, 0.25 * Lh, wd, 0.9 * wd, 0.0, t, STEEL, metal))
        c = 0.25 * Lh * np.array([math.cos(hd), math.sin(hd)])
        pieces.append(_slab(c, hd, 0.75 * Lh, 1.1 * wd, 0.95 * wd, 0.0, t, RUBBER, grip))
        heads[side] = hd
    grasps = [("joint", grasp_frame((0, 0, t / 2), (0, 1, 0), DOWN))]
    for side in ("a", "b"):
        hd = heads[side]
        u = np.array([math.cos(hd), math.sin(hd), 0.0])
        grasps.append((f"handle_{side}", grasp_frame(0.6 * Lh * u + [0, 0, t / 2], (-u[1], u[0], 0), DOWN)))
    grasps.append(("jaws", grasp_frame((0.45 * Lj, 0, t / 2), (0, 1, 0), DOWN)))
    return pieces, grasps


def _build_wrench(p: dict):
    L, s, t = p["length"], p["head"], p["thickness"]
    col = (0.7, 0.72, 0.75, 1.0)
    R = 0.9 * s + 0.007  # head outer radius
    wh = 0.35 * s + 0.008  # handle width
    pieces, grasps = [], []
    xa, xb = L / 2 - R, -(L / 2 - R)  # head centres (end a at +x, end b at -x)
    pieces.append(Piece("box", (xa - xb - 0.8 * R, wh, t), _T(None, (0, 0, t / 2)), STEEL, color=col))
    for x_c, kind, sg in ((xa, p["end_a"], 1.0), (xb, p["end_b"], -1.0)):
        if kind >= 0.5:  # ring end: a hexagon-nut bore in an annulus
            pieces += _ring_sectors((x_c, 0), 0.58 * s, R, 0.0, t, 10, STEEL, col)
        else:  # open end: two prongs around a jaw gap of width s opening outward, 15° off the handle axis
            a = sg * 0.0 + (0.0 if sg > 0 else math.pi) + math.radians(15.0) * sg
            u = np.array([math.cos(a), math.sin(a)])
            n = np.array([-u[1], u[0]])
            c = np.array([x_c, 0.0])
            back = [c - u * R * 0.95 + n * 0.75 * R, c - u * R * 0.95 - n * 0.75 * R,
                    c - u * 0.1 * R - n * (s / 2 + 0.002), c - u * 0.1 * R + n * (s / 2 + 0.002)]
            pieces.append(_prism(back, 0.0, t, STEEL, col))
            for sn in (1.0, -1.0):
                prong = [c + sn * n * s / 2 - u * 0.1 * R, c + sn * n * R - u * 0.3 * R,
                         c + sn * n * (0.8 * R) + u * 0.95 * R, c + sn * n * s / 2 + u * 0.95 * R]
                pieces.append(_prism(prong, 0.0, t, STEEL, col))
    grasps.append(("handle_middle", grasp_frame((0, 0, t / 2), (0, 1, 0), DOWN)))
    grasps.append(("handle_a", grasp_frame((0.45 * xa, 0, t / 2), (0, 1, 0), DOWN)))
    grasps.append(("handle_b", grasp_frame((0.45 * xb, 0, t / 2), (0, 1, 0), DOWN)))
    grasps.append(("head_a", grasp_frame((xa - 0.2 * R, 0, t / 2), (0, 1, 0), DOWN)))
    return pieces, grasps


def adapter_curve(p: dict, n: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """The cable's centre line (n, 2) in the table plane (centred) and its headings (n,), from the heading
    φ(s) = c1 sin(π s) + c2 sin(2π s) + c3 sin(3π s), s ∈ [0, 1] (arc length / cable_length)."""
    s = np.linspace(0.0, 1.0, n)
    phi = p["c1"] * np.sin(np.pi * s) + p["c2"] * np.sin(2 * np.pi * s) + p["c3"] * np.sin(3 * np.pi * s)
    ds = p["cable_length"] / (n - 1)
    xy = np.zeros((n, 2))
    for k in range(1, n):
        m = 0.5 * (phi[k] + phi[k - 1])
        xy[k] = xy[k - 1] + ds * np.array([math.cos(m), math.sin(m)])
    return xy - xy.mean(axis=0), phi


def _build_adapter(p: dict):
    rc = 0.0028
    xy, phi = adapter_curve(p)
    cable, plug_a, plug_b = (0.1, 0.1, 0.12, 1.0), (0.2, 0.3, 0.8, 1.0), (0.85, 0.85, 0.8, 1.0)
    pieces = [_segment("capsule", [*xy[k], rc], [*xy[k + 1], rc], rc, RUBBER, cable) for k in range(len(xy) - 1)]
    grasps = []
    # plug A: a connector body (50 × 26 × 14 mm) before the first node; plug B: a barrel plug (Ø12 mm, 32 mm)
    # after the last one; each behind a strain relief (Ø9 mm, 14 mm)
    rr, lr = 0.0045, 0.014
    for name, k, sg, col in (("a", 0, -1.0, plug_a), ("b", len(xy) - 1, 1.0, plug_b)):
        u = sg * np.array([math.cos(phi[k]), math.sin(phi[k])])
        n = np.array([-u[1], u[0]])
        c_rel = xy[k] + u * lr / 2
        pieces.append(_segment("cylinder", [*(xy[k] - u * 0.002), rr], [*(xy[k] + u * lr), rr], rr, RUBBER, col))
        if name == "a":
            size = (0.050, 0.026, 0.014)
            c_plug = xy[k] + u * (lr + size[0] / 2)
            R = np.c_[[*u, 0], [*n, 0], [0, 0, 1]]
            pieces.append(Piece("box", size, _T(R, (*c_plug, size[2] / 2)), PLASTIC, color=col))
            z_plug = size[2] / 2
        else:
            rp, lp = 0.006, 0.032
            c_plug = xy[k] + u * (lr + lp / 2)
            pieces.append(_segment("cylinder", [*(xy[k] + u * lr), rp], [*(xy[k] + u * (lr + lp)), rp], rp, PLASTIC,
                                   col))
            z_plug = rp
        grasps.append((f"plug_{name}", grasp_frame((*c_plug, z_plug), (*n, 0), DOWN)))
        grasps.append((f"relief_{name}", grasp_frame((*c_rel, rr), (*n, 0), DOWN)))
    return pieces, grasps


def manipulator_links(p: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Forward kinematics of the toy arm: the shoulder, elbow, wrist and tip points (O frame) as
    [(start, end)] of link 2, link 3 and the end block."""
    sc = p["scale"]
    z_sh = 0.11 * sc
    L2, L3, L4 = 0.10 * sc, 0.09 * sc, 0.04 * sc
    yaw = _rz(p["q1"])
    d2 = yaw @ _ry(p["q2"]) @ np.array([0, 0, 1.0])
    d3 = yaw @ _ry(p["q2"] + p["q3"]) @ np.array([0, 0, 1.0])
    d4 = yaw @ _ry(p["q2"] + p["q3"] + p["q4"]) @ np.array([0, 0, 1.0])
    sh = np.array([0, 0, z_sh])
    el = sh + L2 * d2
    wr = el + L3 * d3
    tip = wr + L4 * d4
    return [(sh, el), (el, wr), (wr, tip)]


def _build_manipulator(p: dict):
    sc = p["scale"]
    base_c, link_c, tool_c = (0.3, 0.3, 0.35, 1.0), (0.95, 0.55, 0.1, 1.0), (0.2, 0.2, 0.2, 1.0)
    rb, hb = 0.055 * sc, 0.016 * sc
    pieces = _ring_sectors((0, 0), 0.0, rb, 0.0, hb, 6, ALUMINIUM, base_c, arc_points=4)
    wc = 0.032 * sc
    z_sh = 0.11 * sc
    yaw = _rz(p["q1"])
    pieces.append(Piece("box", (wc, wc, z_sh - hb), _T(yaw, (0, 0, (z_sh + hb) / 2)), PLASTIC, color=link_c))
    (sh, el), (_, wr), (_, tip) = manipulator_links(p)
    ax = yaw @ np.array([0, 1.0, 0])  # the joint axes (horizontal)
    pieces.append(Piece("cylinder", (0.018 * sc, 0.036 * sc), _T(_z_to(ax), sh), PLASTIC, color=tool_c))
    pieces.append(Piece("cylinder", (0.015 * sc, 0.03 * sc), _T(_z_to(ax), el), PLASTIC, color=tool_c))
    grasps = []
    for name, a, b, w in (("link2", sh, el, 0.026), ("link3", el, wr, 0.022), ("tool", wr, tip, 0.03)):
        d = (b - a) / np.linalg.norm(b - a)
        R = np.c_[ax, np.cross(d, ax), d]  # x across the joint axis, z along the link
        dims = (w * sc, 0.8 * w * sc, np.linalg.norm(b - a))
        pieces.append(Piece("box", dims, _T(R, (a + b) / 2), PLASTIC, color=tool_c if name == "tool" else link_c))
        # gripped across the link's width (along the joint axis), approached perpendicular to the link, from above
        appr = np.cross(ax, d)
        appr = -appr if appr[2] > 0 else appr
        grasps.append((name, grasp_frame(a + (0.5 if name != "tool" else 0.6) * (b - a), ax, appr)))
    # the column, gripped across from the side (horizontal approach along the arm's plane)
    grasps.insert(0, ("column", grasp_frame((0, 0, 0.5 * (z_sh + hb) - 0.01 * sc), yaw @ [0, 1.0, 0],
                                             yaw @ [-1.0, 0, 0])))
    return pieces, grasps


def humanoid_limbs(p: dict) -> dict:
    """Start and end points (O frame, before the rest-height shift) of the four limbs of the lying toy."""
    sc = p["scale"]
    out = {}
    for name, (x0, y0), base, sign, L in (("arm_l", (0.029, 0.036), -math.pi / 2, 1.0, 0.07),
                                          ("arm_r", (-0.029, 0.036), -math.pi / 2, -1.0, 0.07),
                                          ("leg_l", (0.013, -0.046), -math.pi / 2, 1.0, 0.085),
                                          ("leg_r", (-0.013, -0.046), -math.pi / 2, -1.0, 0.085)):
        a = base + sign * p[name]
        start = np.array([x0, y0]) * sc
        out[name] = (start, start + L * sc * np.array([math.cos(a), math.sin(a)]))
    return out


def _build_humanoid(p: dict):
    sc = p["scale"]
    body, skin = (0.2, 0.45, 0.85, 1.0), (0.95, 0.8, 0.65, 1.0)
    tz = 0.03 * sc  # torso thickness
    pieces = [Piece("box", (0.05 * sc, 0.09 * sc, tz), _T(None, (0, 0, tz / 2)), PLASTIC, color=body)]
    hr = 0.021 * sc
    head_c = np.array([0.0, 0.045 * sc + hr + 0.004 * sc])
    pieces.append(Piece("sphere", (hr,), _T(None, (*head_c, hr)), PLASTIC, color=skin))
    pieces.append(_segment("cylinder", [0, 0.04 * sc, tz / 2], [*head_c, hr], 0.008 * sc, PLASTIC, skin))
    # across the chest and across the hips (a lying toy is not lifted by its round head: one contact point per
    # finger cannot hold the body's moment)
    grasps = [("chest", grasp_frame((0, 0.015 * sc, tz / 2), (1, 0, 0), DOWN)),
              ("hips", grasp_frame((0, -0.03 * sc, tz / 2), (1, 0, 0), DOWN))]
    for name, (a, b) in humanoid_limbs(p).items():
        r = (0.0085 if name.startswith("arm") else 0.0105) * sc
        pieces.append(_segment("capsule", [*a, r], [*b, r], r, PLASTIC, skin if name.startswith("arm") else body))
        if name in ("arm_l", "leg_r"):
            d = (b - a) / np.linalg.norm(b - a)
            grasps.append((name, grasp_frame((*(a + 0.55 * (b - a)), r), (-d[1], d[0], 0), DOWN)))
    return pieces, grasps


_BUILDERS = {"cup": _build_cup, "pliers": _build_pliers, "wrench": _build_wrench, "adapter": _build_adapter,
             "manipulator": _build_manipulator, "humanoid": _build_humanoid}

_SOURCES = {
    "cup": dict(radius=0.04, height=0.10, wall=0.005, handle=1.0, handle_reach=0.025),
    "pliers": dict(jaw_length=0.04, handle_length=0.12, opening=0.0, width=0.014, thickness=0.011),
    "wrench": dict(length=0.17, head=0.013, end_a=0.0, end_b=1.0, thickness=0.008),
    "adapter": dict(cable_length=0.24, c1=0.5, c2=0.6, c3=0.0),
    "manipulator": dict(q1=0.0, q2=math.radians(30.0), q3=math.radians(70.0), q4=math.radians(20.0), scale=1.0),
    "humanoid": dict(arm_l=math.radians(40.0), arm_r=math.radians(40.0), leg_l=math.radians(10.0),
                     leg_r=math.radians(10.0), head_turn=0.0, scale=1.0),
}


def _sample_params(family: str, rng: np.random.Generator) -> dict:
    u = rng.uniform
    if family == "cup":
        return dict(radius=u(0.032, 0.045), height=u(0.075, 0.115), wall=u(0.0035, 0.006),
                    handle=float(u() < 0.8), handle_reach=u(0.018, 0.03))
    if family == "pliers":
        opening = u(0.0, math.radians(4.0)) if u() < 0.5 else u(math.radians(15.0), math.radians(35.0))
        return dict(jaw_length=u(0.03, 0.05), handle_length=u(0.09, 0.14), opening=opening, width=u(0.012, 0.016),
                    thickness=u(0.009, 0.012))
    if family == "wrench":
        return dict(length=u(0.13, 0.21), head=u(0.009, 0.018), end_a=float(u() < 0.3), end_b=float(u() < 0.7),
                    thickness=u(0.007, 0.009))
    if family == "adapter":
        return dict(cable_length=u(0.18, 0.30), c1=u(-1.2, 1.2), c2=u(-1.0, 1.0), c3=u(-0.6, 0.6))
    if family == "manipulator":
        while True:
            p = dict(q1=u(-math.pi, math.pi), q2=u(math.radians(-60), math.radians(60)),
                     q3=u(math.radians(20), math.radians(110)) * (1 if u() < 0.5 else -1),
                     q4=u(math.radians(-60), math.radians(60)), scale=u(0.9, 1.1))
            if min(pt[2] for seg in manipulator_links(p) for pt in seg) < 0.04:  # the arm stays above the table
                continue
            com = make_object("manipulator", **p).spatial_inertia().get_com()
            if math.hypot(com[0], com[1]) < 0.6 * 0.055 * p["scale"]:  # it stands: the COM well inside the base
                return p
    if family == "humanoid":
        return dict(arm_l=u(math.radians(10), math.radians(100)), arm_r=u(math.radians(10), math.radians(100)),
                    leg_l=u(0.0, math.radians(40)), leg_r=u(0.0, math.radians(40)), head_turn=0.0,
                    scale=u(0.9, 1.1))
    raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")


def make_object(family: str, **params) -> ObjectSpec:
    """The object of ``family`` with ``params`` (the keys of the module docstring), resting at z = 0 in O."""
    if family not in _BUILDERS:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    missing = set(_SOURCES[family]) - set(params)
    if missing:
        raise ValueError(f"params of a {family} lack {sorted(missing)}")
    pieces, _ = _BUILDERS[family](params)
    spec = ObjectSpec(family, dict(params), pieces)
    dz = -float(spec.corners()[:, 2].min())
    for pc in spec.pieces:
        if pc.shape == "convex":
            pc.vertices = np.asarray(pc.vertices, float) + [0, 0, dz]
        else:
            pc.X_OP = np.array(pc.X_OP, float)
            pc.X_OP[2, 3] += dz
    spec.params["_dz"] = dz
    return spec


def object_grasps(spec: ObjectSpec) -> tuple[list[str], np.ndarray]:
    """The family's task-aware grasps of ``spec``: names and poses X_OG (I, 4, 4) (module docstring)."""
    params = {k: v for k, v in spec.params.items() if k != "_dz"}
    _, grasps = _BUILDERS[spec.family](params)
    X = np.stack([g for _, g in grasps])
    X[:, 2, 3] += spec.params.get("_dz", 0.0)
    return [n for n, _ in grasps], X


def sample_object(family: str, rng: np.random.Generator) -> ObjectSpec:
    """A random object of ``family`` (shape, size and configuration parameters drawn as in the module docstring)."""
    return make_object(family, **_sample_params(family, rng))


def source_object(family: str) -> ObjectSpec:
    """The family's source object (whose grasps are demonstrated)."""
    if family not in _SOURCES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    return make_object(family, **_SOURCES[family])


def distractor_object() -> ObjectSpec:
    """An object of no family (a stacked pyramid of three boxes), for the unknown-family outcome."""
    col = (0.6, 0.3, 0.7, 1.0)
    pieces = [Piece("box", (0.09, 0.09, 0.03), _T(None, (0, 0, 0.015)), PLASTIC, color=col),
              Piece("box", (0.06, 0.06, 0.03), _T(None, (0, 0, 0.045)), PLASTIC, color=col),
              Piece("box", (0.03, 0.03, 0.03), _T(None, (0, 0, 0.075)), PLASTIC, color=col)]
    return ObjectSpec("distractor", {"_dz": 0.0}, pieces)


def rest_pose(xy, yaw: float, table_z: float = 0.0, lift: float = 0.0005) -> RigidTransform:
    """X_WO of an object at rest on a table top at ``table_z`` (``lift`` m above it, to settle)."""
    return RigidTransform(RotationMatrix.MakeZRotation(float(yaw)), [float(xy[0]), float(xy[1]), table_z + lift])


def add_object(plant, spec: ObjectSpec, name: str = "object", stiffness: float = 1e5, dissipation: float = 20.0):
    """Adds ``spec`` as one free rigid body ``name`` (in its own model instance) with a visual and a collision
    geometry per piece (point-contact properties, Coulomb ``spec.mu``).  Returns the body; set its pose with
    ``plant.SetDefaultFreeBodyPose`` / ``SetFreeBodyPose`` (e.g. :func:`rest_pose`)."""
    from models.testbed import contact_properties

    instance = plant.AddModelInstance(name)
    body = plant.AddRigidBody(name, instance, spec.spatial_inertia())
    props = contact_properties(spec.mu, stiffness, dissipation)
    for i, pc in enumerate(spec.pieces):
        shape = pc.drake_shape(f"{name}_{i}")
        X = RigidTransform(ObjectSpec.X(pc))
        plant.RegisterVisualGeometry(body, X, shape, f"{name}_visual_{i}", np.asarray(pc.color))
        plant.RegisterCollisionGeometry(body, X, shape, f"{name}_collision_{i}", props)
    return body
