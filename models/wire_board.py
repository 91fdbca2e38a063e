"""The wire-harness board of Ch. 6 (Fig. 6.19): fixtures on the table that a wire is routed through.

A fixture is a U-clip: two vertical posts (cylinders welded to the world) either side of a slot whose axis follows the
route; a wire pressed down between the posts is *seated*.  The slot's clear width is the wire's diameter plus
``clearance`` on each side.  Layouts (:func:`random_layout`) put ``count`` fixtures along a zig-zag route from the
wire's connector (its link 0, held) across the board.  Lengths in m, world frame, the board's top at z = 0.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Cylinder, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction

__all__ = ["FixtureSpec", "BoardLayout", "random_layout", "add_fixtures"]


@dataclass
class FixtureSpec:
    """One clip's geometry: ``post_radius`` and ``post_height`` of its two posts, ``clearance`` between the wire
    (radius ``wire_radius``) and each post, friction ``mu``."""

    post_radius: float = 0.005
    post_height: float = 0.025
    clearance: float = 0.003
    wire_radius: float = 0.005
    mu: float = 0.5

    @property
    def half_width(self) -> float:
        """Half the slot's clear width: the wire's centre is seated within this of the slot's axis (m)."""
        return self.wire_radius + self.clearance

    @property
    def post_offset(self) -> float:
        """Distance of each post's axis from the slot's axis (m)."""
        return self.half_width + self.post_radius


@dataclass
class BoardLayout:
    """Where the route goes: ``anchor`` (2,) the connector (link 0's start), ``slots`` (F, 2) the fixtures' slot
    centres in routing order and ``axes`` (F, 2) their unit slot axes (along the route)."""

    anchor: np.ndarray
    slots: np.ndarray
    axes: np.ndarray
    spec: FixtureSpec = field(default_factory=FixtureSpec)

    @property
    def route(self) -> np.ndarray:
        """(F + 1, 2): the anchor, then the slot centres."""
        return np.vstack([self.anchor, self.slots])

    @property
    def normals(self) -> np.ndarray:
        """(F, 2): the unit slot axes turned +90° in the board's plane (across the slot, towards its "l" post)."""
        return np.stack([-self.axes[:, 1], self.axes[:, 0]], axis=1)

    def span_lengths(self) -> np.ndarray:
        """(F,) straight distances anchor → slot 0 → slot 1 → … (m)."""
        return np.linalg.norm(np.diff(self.route, axis=0), axis=1)


def _axes(route: np.ndarray) -> np.ndarray:
    """Unit slot axes: at each slot the bisector of the incoming and outgoing route directions (the last: incoming)."""
    d = np.diff(route, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    axes = d.copy()
    axes[:-1] += d[1:]
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)


def random_layout(rng: np.random.Generator, count: int = 4, anchor=(-0.45, 0.0), spacing=(0.13, 0.17),
                  lateral=(0.05, 0.10), spec: FixtureSpec | None = None, max_route: float = np.inf) -> BoardLayout:
    """``count`` fixtures: the i-th ``spacing`` (uniform, m) further along +x than the one before it, alternately
    ``lateral`` (uniform, m) to the +y and the −y side of the connector's line, starting to +y; drawn again (up to
    1000 times, else ValueError) until the route (connector → slots) is at most ``max_route`` long (m): the wire must
    reach the last fixture with length to spare."""
    if not (isinstance(count, (int, np.integer)) and count >= 1):
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    for name, rng_ in (("spacing", spacing), ("lateral", lateral)):
        lo, hi = rng_
        if not (0 <= lo <= hi):
            raise ValueError(f"{name} must be (lo, hi) with 0 <= lo <= hi, got {rng_!r}")
    a = np.asarray(anchor, float)
    for _ in range(1000):
        x = a[0] + np.cumsum(rng.uniform(*spacing, count))
        y = a[1] + rng.uniform(*lateral, count) * np.where(np.arange(count) % 2 == 0, 1.0, -1.0)
        slots = np.stack([x, y], axis=1)
        route = np.vstack([a, slots])
        if np.linalg.norm(np.diff(route, axis=0), axis=1).sum() <= max_route:
            return BoardLayout(a, slots, _axes(route), spec or FixtureSpec())
    raise ValueError(f"max_route = {max_route} m: no layout of {count} fixtures with spacing {spacing} and lateral "
                     f"{lateral} is that short")


def add_fixtures(plant, layout: BoardLayout) -> list:
    """Welds the posts of every fixture of ``layout`` to the world (collision and visual geometry on the world body;
    before ``Finalize()``); returns the geometry names."""
    s = layout.spec
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(s.mu, s.mu))
    props.AddProperty("material", "point_contact_stiffness", 2e4)
    props.AddProperty("material", "hunt_crossley_dissipation", 20.0)
    world = plant.world_body()
    names = []
    for i, (c, n) in enumerate(zip(layout.slots, layout.normals)):
        for side, sgn in (("l", 1.0), ("r", -1.0)):
            p = c + sgn * s.post_offset * n
            X = RigidTransform([p[0], p[1], 0.5 * s.post_height])
            name = f"fixture{i}_{side}"
            plant.RegisterCollisionGeometry(world, X, Cylinder(s.post_radius, s.post_height), name, props)
            plant.RegisterVisualGeometry(world, X, Cylinder(s.post_radius, s.post_height), name + "_visual",
                                         np.array([0.85, 0.85, 0.9, 1.0]))
            names.append(name)
    return names
