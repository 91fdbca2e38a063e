"""Manipulating a rope on a table into a sketched shape (dissertation Figs. 6.17-6.18): targets, key points, moves.

Plain numpy, planar (the table's x-y plane), m.

* :func:`sketch_targets`: the user's curve (a polyline of 2-D points, any scale) resampled at equal arc length to the
  rope's N nodes, scaled so that its length is the rope's node-to-node length (N − 1) L.
* :func:`inflection_nodes`: the key nodes of a target shape: its two ends, the nodes where the curvature changes sign
  (inflection points) and, between two key nodes more than ``max_gap`` nodes apart, the node of largest |curvature|
  (a long arc of one sign is pinned down at its apex).  The discrete curvature of node n is the signed turning angle
  of the polyline there, smoothed over ``smooth`` nodes; a sign change counts where |κ| exceeds ``min_turn`` on both
  sides (the noise of a straight stretch is no inflection).
* :func:`place_target`: where the shape goes: the target's best planar rigid alignment (2-D Kabsch) onto the current
  estimate, so that the arms move the rope as little as they must (a shape anywhere on the table is the shape).
* :func:`plan_move`: the next move, from the estimate: the key node farthest from its placed target is carried to it
  by one arm, while the other arm pins the key node on the far side nearest to it that is already within
  ``pin_tolerance`` of its target (or, if none, the nearest key node, or node, ``min_pin_gap`` or more nodes away),
  so the rest of the rope is not dragged along; a pin from which the goal is out of the rope's reach is not taken.
  The arm that carries is the one whose base is nearer to the carried node and its goal (given the bases), else
  the one on the moved node's side of the rope (node index below N/2: arm 0).
* :func:`shape_error`: the mean node distance to the placed target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from leafsystems.common.checks import as_points, check_count, check_scalar
from models.rope_shapes import planar_fit


def _resample(P: np.ndarray, n: int) -> np.ndarray:
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    s = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(s, arc, P[:, k]) for k in range(P.shape[1])], axis=1)


def sketch_targets(sketch, n_nodes: int, link_length: float) -> np.ndarray:
    """Target node positions (N, 2): the sketch (K ≥ 2 points (K, 2), any length) resampled at equal arc length and
    scaled about its centroid to the length (N − 1) L."""
    P = as_points(sketch, "sketch", dim=2, min_points=2)
    n = check_count("n_nodes", n_nodes, 3)
    L = check_scalar("link_length", link_length, positive=True)
    length = float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    if length <= 0:
        raise ValueError("sketch must have a positive length")
    G = _resample(P, 4 * n)
    G = _resample(G, n)  # twice: equal spacing along the dense polyline, close to equal along the sketch's chords
    scale = (n - 1) * L / float(np.sum(np.linalg.norm(np.diff(G, axis=0), axis=1)))
    c = G.mean(axis=0)
    return c + scale * (G - c)


def turning_angles(G: np.ndarray) -> np.ndarray:
    """Signed turning angle (rad) of the polyline G (N, 2) at every node (0 at the ends), (N,)."""
    d = np.diff(G, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    t = np.angle(np.exp(1j * np.diff(h)))
    return np.r_[0.0, t, 0.0]


def inflection_nodes(G, smooth: int = 3, min_turn: float = math.radians(3.0), max_gap: int = 6) -> np.ndarray:
    """Key node indices (sorted, (K,)) of the target G (N, 2): ends, inflections, apexes of long arcs (module
    docstring)."""
    G = as_points(G, "G", dim=2, min_points=3)
    N = len(G)
    k = turning_angles(G)
    if smooth > 1:
        k = np.convolve(k, np.ones(smooth) / smooth, mode="same")
    keys = {0, N - 1}
    sig = np.flatnonzero(np.abs(k) > min_turn / max(smooth, 1))
    for a, b in zip(sig[:-1], sig[1:]):
        if np.sign(k[a]) != np.sign(k[b]):
            keys.add(int(round(0.5 * (a + b))))
    changed = True
    while changed:
        changed = False
        ks = sorted(keys)
        for a, b in zip(ks[:-1], ks[1:]):
            if b - a > max_gap:
                inner = np.arange(a + 2, b - 1)
                if len(inner) == 0:
                    continue
                m = int(inner[np.argmax(np.abs(k[inner]))]) if np.any(np.abs(k[inner]) > 0) else (a + b) // 2
                keys.add(m)
                changed = True
    return np.array(sorted(keys))


def place_target(G, X) -> np.ndarray:
    """The target G (N, 2) moved by the planar rigid motion that best fits it onto the estimate X (N, ≥2) (least
    squares, node to node), (N, 2)."""
    G = as_points(G, "G", dim=2, min_points=2)
    X = np.asarray(X, float)[:, :2]
    if X.shape != G.shape:
        raise ValueError(f"X must have {len(G)} nodes like G, got {X.shape}")
    return planar_fit(G, X)


def shape_error(X, G_placed) -> float:
    """Mean planar distance (m) of the nodes X (N, ≥2) to the placed target (N, 2)."""
    return float(np.mean(np.linalg.norm(np.asarray(X, float)[:, :2] - G_placed, axis=1)))


@dataclass
class Move:
    """One step: ``carry`` node moved from its estimate to ``goal`` (2,) by arm ``carry_arm`` (0 or 1) while arm
    1 − carry_arm pins node ``pin`` (None: that arm stays out)."""

    carry: int
    goal: np.ndarray
    carry_arm: int
    pin: int | None
    error: float  # the carried node's distance to its goal before the move, m


def plan_move(X, G_placed, keys, pin_tolerance: float = 0.01, min_pin_gap: int = 3, link_length: float = 0.02,
              slack: float = 0.95, exclude=(), pin: bool = True, arm_xy=None) -> Move | None:
    """The next move (module docstring) for the estimate X (N, ≥2), the placed target (N, 2) and the key nodes
    ``keys``; key nodes in ``exclude`` are not carried.  None if every key node is within ``pin_tolerance``.

    The rope between the carried and the pinned node cannot stretch: a pin p is only taken if the goal lies within
    ``slack`` · |c − p| · L of it (L = ``link_length``, m).  If no pin on that side allows the whole move, the
    farthest-gap pin is taken and the goal is pulled back onto that reach (the next step goes on from there).
    With ``pin`` False the move has no pin (the other arm stays out).

    The carrying arm: with ``arm_xy`` (2, 2), the planar base positions of arms 0 and 1 (m), the arm whose base is
    nearer to the farther of the carried node and its goal (a long reach stretches the arm down toward the table);
    without it, arm 0 for the first half of the nodes and arm 1 for the second."""
    X = np.asarray(X, float)[:, :2]
    N = len(X)
    keys = np.asarray(keys, int)
    err = np.linalg.norm(X - G_placed, axis=1)
    cand = [int(k) for k in keys if int(k) not in set(exclude) and err[k] > pin_tolerance]
    if not cand:
        return None
    c = max(cand, key=lambda k: err[k])
    goal = G_placed[c].copy()
    if arm_xy is None:
        arm = 0 if c < N / 2 else 1
    else:
        bases = np.asarray(arm_xy, float)
        if bases.shape != (2, 2) or not np.all(np.isfinite(bases)):
            raise ValueError(f"arm_xy must be a finite (2, 2) array of base positions, got {bases!r}")
        need = [max(np.linalg.norm(X[c] - b), np.linalg.norm(goal - b)) for b in bases]
        arm = int(np.argmin(need)) if need[0] != need[1] else (0 if c < N / 2 else 1)
    if not pin:
        return Move(carry=c, goal=goal, carry_arm=arm, pin=None, error=float(err[c]))

    def reach(k):
        return slack * abs(k - c) * link_length

    def ok(k):
        return np.linalg.norm(goal - X[k]) <= reach(k)

    # the pin goes on the other arm's side of the carried node: the rope between them is what the move shapes
    beyond = [k for k in range(N) if (k > c if arm == 0 else k < c) and abs(k - c) >= min_pin_gap]
    if not beyond:
        return Move(carry=c, goal=goal, carry_arm=arm, pin=None, error=float(err[c]))
    key_set = set(int(k) for k in keys)
    for pool in ([k for k in beyond if k in key_set and err[k] <= pin_tolerance and ok(k)],
                 [k for k in beyond if k in key_set and ok(k)],
                 [k for k in beyond if ok(k)]):
        if pool:
            pin = min(pool, key=lambda k: abs(k - c))
            return Move(carry=c, goal=goal, carry_arm=arm, pin=pin, error=float(err[c]))
    pin = max(beyond, key=lambda k: abs(k - c))
    d = goal - X[pin]
    goal = X[pin] + d * (reach(pin) / np.linalg.norm(d))
    return Move(carry=c, goal=goal, carry_arm=arm, pin=pin, error=float(err[c]))


def random_sketch(rng: np.random.Generator, n_points: int = 60, max_turn_per_length: float = 6.0,
                  modes: int = 3) -> np.ndarray:
    """A random smooth sketch (n_points, 2) of unit length: curvature κ(s) a sum of ``modes`` random sinusoids on
    s ∈ [0, 1], scaled so that max |κ| is uniform in [0.5, 1] × ``max_turn_per_length`` (rad per unit length)."""
    s = np.linspace(0.0, 1.0, n_points)
    kappa = np.zeros_like(s)
    for m in range(1, modes + 1):
        kappa += rng.normal() / m * np.sin(np.pi * m * s + rng.uniform(0, 2 * np.pi))
    kappa *= rng.uniform(0.5, 1.0) * max_turn_per_length / max(np.abs(kappa).max(), 1e-9)
    ds = s[1] - s[0]
    heading = np.r_[0.0, np.cumsum(kappa[:-1] * ds)]
    P = np.r_[[[0.0, 0.0]], np.cumsum(np.c_[np.cos(heading), np.sin(heading)][:-1] * ds, axis=0)]
    return P


def _arc(c, r, a0, a1, n):
    a = np.linspace(a0, a1, n)
    return np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a)]


#: Built-in sketches (any scale: :func:`sketch_targets` scales them to the rope).
BUILTIN_SKETCHES = {
    "s_curve": np.c_[np.linspace(0.0, 1.0, 40), 0.18 * np.sin(np.linspace(0.0, 2 * np.pi, 40))],
    "u_shape": np.r_[np.c_[np.zeros(10), np.linspace(0.3, 0.0, 10)][:-1], _arc((0.15, 0.0), 0.15, np.pi, 2 * np.pi,
                                                                               20)[:-1],
                     np.c_[np.full(10, 0.3), np.linspace(0.0, 0.3, 10)]],
    "w_shape": np.c_[np.linspace(0.0, 1.0, 5), [0.0, -0.25, 0.0, -0.25, 0.0]],
    "hook": np.r_[np.c_[np.linspace(0.0, 0.6, 20), np.zeros(20)][:-1], _arc((0.6, 0.15), 0.15, -np.pi / 2,
                                                                           np.pi / 2, 20)],
}
