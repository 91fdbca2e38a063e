"""A mass-spring sheet by position-based dynamics (plain numpy): the simulated T-shirt of the cloth tracking scenario
and the observer's virtual sheet (Sec. 6.4: the cloth "simulated as mass spring systems on triangular meshes").

One :func:`sheet_step` of length ``dt`` runs ``substeps`` substeps of h = dt / substeps (Müller et al. 2007):

1. velocities: gravity, the optional per-node PD tracking force of Eq. (6.1), f = K_P (x̃_target − x) − K_D v, taken
   implicitly (v⁺ = (m v + h m g + h K_P (x̃ − x)) / (m + h K_D + h² K_P), stable at any gain), and a velocity
   damping ``damping`` (1/s);
2. predicted positions x* = x + h v⁺; pinned nodes (a hand's grasp) are set to their given positions;
3. ``iterations`` sweeps over the constraints: the stretch springs |x_i − x_j| = L (stiffness 1) and the bending
   springs at stiffness ``bend_stiffness`` ∈ [0, 1] per sweep, by Jacobi (``solver`` "jacobi": every node's
   corrections averaged and over-relaxed by ``relaxation``; the springs give more) or by Gauss-Seidel in colour
   batches ("gauss_seidel", :func:`edge_colors`: no two constraints of a batch share a node; how much each stretches:
   ``docs/notes/deformable.md``), then the table z ≥ ``table_height`` + ``thickness`` / 2 and, with
   ``self_collision``, every pair of nodes that are not mesh neighbours pushed apart to ``collision_distance``
   (pairs from scipy's ``cKDTree.query_pairs``, recomputed every substep; the layers of a fold then rest on each
   other; a Jacobi sweep, each node's corrections averaged and over-relaxed by ``relaxation``);
4. Coulomb friction, position-based (Macklin et al. 2014): on the table, with d the depth the free move x* went into
   it, a tangential move of the substep shorter than ``friction`` · d is undone, a longer one shortened by it;
   between layers the same with d a pair's penetration at x* and ``layer_friction``, on the upper node's move relative
   to the lower one (after ``collision_iterations`` more sweeps of the collisions and the table alone, so that the
   layers end each substep apart);
5. v = (x − x_old) / h (PBD's velocity update).

Pinned nodes never move in the sweeps (infinite mass).  Shapes: positions and velocities (N, 3) in m and m/s, world
frame, z up.
"""


import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["SheetParams", "edge_colors", "neighbour_pairs", "sheet_step"]


@dataclass
class SheetParams:
    """Parameters of :func:`sheet_step` (SI units)."""

    substeps: int = 10
    iterations: int = 20
    relaxation: float = 1.5
    bend_stiffness: float = 0.0005
    damping: float = 2.0
    table_height: float = 0.0
    thickness: float = 0.004
    friction: float = 0.5
    layer_friction: float = 0.5
    self_collision: bool = True
    collision_distance: float = 0.035
    gravity: float = -9.81
    solver: str = "jacobi"
    collision_iterations: int = 5

    def validate(self) -> None:
        if not (isinstance(self.collision_iterations, (int, np.integer)) and self.collision_iterations >= 0):
            raise ValueError(f"SheetParams.collision_iterations must be an integer >= 0, got "
                             f"{self.collision_iterations!r}")
        for name in ("substeps", "iterations"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"SheetParams.{name} must be an integer >= 1, got {value!r}")
        for name, lo, hi in (("relaxation", 0.0, 2.0), ("bend_stiffness", 0.0, 1.0), ("friction", 0.0, 1.0),
                             ("layer_friction", 0.0, 1.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi) or (name == "relaxation" and value == 0):
                raise ValueError(f"SheetParams.{name} must be in {'(' if name == 'relaxation' else '['}{lo}, {hi}], "
                                 f"got {value!r}")
        if self.solver not in ("jacobi", "gauss_seidel"):
            raise ValueError(f"SheetParams.solver must be 'jacobi' or 'gauss_seidel', got {self.solver!r}")
        for name in ("damping", "thickness", "collision_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SheetParams.{name} must be >= 0, got {value!r}")


def neighbour_pairs(mesh) -> set:
    """The node pairs (i < j) that self-collision leaves alone: joined by a stretch or bending edge."""
    E = np.vstack([mesh.stretch, mesh.bend])
    return set(zip(np.minimum(E[:, 0], E[:, 1]).tolist(), np.maximum(E[:, 0], E[:, 1]).tolist()))


def edge_colors(E: np.ndarray, n: int) -> list[np.ndarray]:
    """The edges E (E, 2) split into batches (index arrays into E) of which no two share a node (greedy colouring):
    the constraints of one batch can be projected at once, the batches one after the other (Gauss-Seidel)."""
    used = [set() for _ in range(n)]
    color = np.empty(len(E), int)
    for e, (a, b) in enumerate(np.asarray(E, int).tolist()):
        c = 0
        while c in used[a] or c in used[b]:
            c += 1
        color[e] = c
        used[a].add(c)
        used[b].add(c)
    return [np.nonzero(color == c)[0] for c in range(color.max() + 1)] if len(E) else []


_COLORS: dict = {}


def _mesh_batches(mesh) -> tuple[list, list]:
    """:func:`edge_colors` of the mesh's stretch and bending edges, cached for the last mesh (keyed by its edges)."""
    key = (mesh.n, mesh.stretch.tobytes(), mesh.bend.tobytes())
    if key not in _COLORS:
        _COLORS.clear()
        _COLORS[key] = (edge_colors(mesh.stretch, mesh.n), edge_colors(mesh.bend, mesh.n))
    return _COLORS[key]


def _corrections(x, E, rest, w, stiffness):
    """The position corrections of the distance constraints |x_i − x_j| = rest (inverse masses w): (i, j, s, ok) with
    x_i += w_i s and x_j −= w_j s, ``ok`` the constraints that act."""
    i, j = E[:, 0], E[:, 1]
    d = x[j] - x[i]
    length = np.linalg.norm(d, axis=1)
    wsum = w[i] + w[j]
    ok = (length > 1e-12) & (wsum > 0)
    s = np.where(ok, stiffness * (length - rest) / np.where(ok, length * wsum, 1.0), 0.0)[:, None] * d
    return i, j, s, ok


def _project_batch(x, E, rest, w, stiffness):
    """Projects the constraints of one colour batch (no shared node) in place (Gauss-Seidel)."""
    i, j, s, _ = _corrections(x, E, rest, w, stiffness)
    x[i] += w[i, None] * s
    x[j] -= w[j, None] * s


def _project_edges(x, E, rest, w, stiffness, dx, count):
    """Accumulates the corrections of the constraints into dx, and how many act on each node into count (Jacobi)."""
    i, j, s, ok = _corrections(x, E, rest, w, stiffness)
    np.add.at(dx, i, w[i, None] * s)
    np.add.at(dx, j, -w[j, None] * s)
    np.add.at(count, i, ok & (w[i] > 0))
    np.add.at(count, j, ok & (w[j] > 0))


def _separate(x, pairs, w, params, floor, pinned, P):
    """One Jacobi sweep pushing the touching non-neighbour pairs apart to the collision distance, then the table and the
    pinned nodes."""
    if pairs is not None:
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        close = np.linalg.norm(d, axis=1) < params.collision_distance
        if close.any():
            P2 = pairs[close]
            dx = np.zeros_like(x)
            count = np.zeros(len(x))
            _project_edges(x, P2, np.full(len(P2), params.collision_distance), w, 1.0, dx, count)
            x = x + params.relaxation * dx / np.maximum(count, 1.0)[:, None]
    np.maximum(x[:, 2], floor, out=x[:, 2])
    if len(pinned):
        x[pinned] = P
    return x


def sheet_step(x: np.ndarray, v: np.ndarray, mesh, params: SheetParams, dt: float, pinned: np.ndarray | None = None,
               pinned_positions=None, target: np.ndarray | None = None, kp: float = 0.0, kd: float = 0.0,
               exclude: set | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Advances the sheet by ``dt`` (s); returns (x, v) (N, 3), new arrays.

    ``pinned`` (P,) node indices held at ``pinned_positions`` (P, 3) — or a callable of the substep's end time
    t ∈ (0, dt] returning them (a hand moving during the step).  ``target`` (N, 3) with gains ``kp`` (N/m) and ``kd``
    (N·s/m), each one number or one per node (N,): the tracking force of Eq. (6.1) on every unpinned node.
    ``exclude``: :func:`neighbour_pairs` of the mesh (computed here if None and self-collision is on).
    """
    x = np.array(x, float)
    v = np.array(v, float)
    n = len(x)
    if x.shape != (n, 3) or v.shape != (n, 3) or n != mesh.n:
        raise ValueError(f"x and v must both have shape ({mesh.n}, 3), got {x.shape} and {v.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    m = mesh.node_mass
    h = dt / params.substeps
    kp = np.asarray(kp, float)
    kp_n = kp[:, None] if kp.ndim == 1 else kp  # per node (N,) or one gain
    kd_n = np.asarray(kd, float)[:, None] if np.ndim(kd) == 1 else kd
    w = np.ones(n)
    pinned = np.zeros(0, int) if pinned is None else np.asarray(pinned, int)
    w[pinned] = 0.0
    if params.self_collision and exclude is None:
        exclude = neighbour_pairs(mesh)
    g = np.array([0.0, 0.0, params.gravity])
    floor = params.table_height + 0.5 * params.thickness
    stretch_batches, bend_batches = _mesh_batches(mesh) if params.solver == "gauss_seidel" else ([], [])
    for s in range(params.substeps):
        if target is not None and np.any(kp > 0):
            v = (m * v + h * m * g + h * kp_n * (target - x)) / (m + h * kd_n + h * h * kp_n)
        else:
            v = v + h * g
        v *= 1.0 / (1.0 + h * params.damping)
        x_old = x
        x = x + h * v
        depth = np.maximum(0.0, floor - x[:, 2])  # how far the free move went into the table
        P = None
        if len(pinned):
            P = pinned_positions((s + 1) * h) if callable(pinned_positions) else pinned_positions
            x[pinned] = P
        pairs = None
        if params.self_collision and params.collision_distance > 0:
            found = cKDTree(x).query_pairs(params.collision_distance, output_type="ndarray")
            if len(found):
                keep = np.fromiter(((a, b) not in exclude for a, b in found.tolist()), bool, len(found))
                pairs = found[keep] if keep.any() else None
        if pairs is not None:
            pair_depth = np.maximum(0.0, params.collision_distance
                                    - np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1))
        for _ in range(params.iterations):
            if params.solver == "gauss_seidel":
                for b in stretch_batches:
                    _project_batch(x, mesh.stretch[b], mesh.stretch_rest[b], w, 1.0)
                if params.bend_stiffness > 0:
                    for b in bend_batches:
                        _project_batch(x, mesh.bend[b], mesh.bend_rest[b], w, params.bend_stiffness)
            else:
                dx = np.zeros_like(x)
                count = np.zeros(n)
                _project_edges(x, mesh.stretch, mesh.stretch_rest, w, 1.0, dx, count)
                if params.bend_stiffness > 0 and len(mesh.bend):
                    _project_edges(x, mesh.bend, mesh.bend_rest, w, params.bend_stiffness, dx, count)
                x = x + params.relaxation * dx / np.maximum(count, 1.0)[:, None]
            x = _separate(x, pairs, w, params, floor, pinned, P)
        for _ in range(params.collision_iterations):  # non-penetration last: the layers stay apart
            x = _separate(x, pairs, w, params, floor, pinned, P)
        if pairs is not None and params.layer_friction > 0:  # Coulomb friction between resting layers, as on the
            # table: with d the pair's penetration at the predicted positions, the upper node's tangential move
            # relative to the lower one is cut by up to layer_friction · d (undone if shorter)
            P2 = pairs[pair_depth > 0]
            if len(P2):
                dep = pair_depth[pair_depth > 0]
                upper_is_1 = x[P2[:, 1], 2] >= x[P2[:, 0], 2]
                up = np.where(upper_is_1, P2[:, 1], P2[:, 0])
                low = np.where(upper_is_1, P2[:, 0], P2[:, 1])
                rel = (x[up, :2] - x_old[up, :2]) - (x[low, :2] - x_old[low, :2])
                length = np.linalg.norm(rel, axis=1)
                cut = np.minimum(1.0, params.layer_friction * dep / np.maximum(length, 1e-12))[:, None] * rel
                corr = np.zeros((n, 2))
                hits = np.zeros(n)
                np.add.at(corr, up, cut)
                np.add.at(hits, up, 1.0)
                moved = (hits > 0) & (w > 0)
                x[moved, :2] -= corr[moved] / hits[moved, None]
        if depth.any():  # Coulomb friction on the table, position-based: a tangential move shorter than μ·depth is
            # undone, a longer one shortened by μ·depth
            on = depth > 0
            slide = x[on, :2] - x_old[on, :2]
            length = np.linalg.norm(slide, axis=1)
            cut = np.minimum(1.0, params.friction * depth[on] / np.maximum(length, 1e-12))
            x[on, :2] -= cut[:, None] * slide
        v = (x - x_old) / h
    return x, v
