"""A procedural T-shirt-like sheet (Fig. 6.10): a triangle mesh on a square grid cut to a T, with the spring edges of a
mass-spring cloth (the dissertation's cloth model, Sec. 6.4: "mass spring systems on triangular meshes").

Layout (m, the sheet's own frame, lying flat in z = 0 before it is placed): the body is ``body_width`` wide (x) and
``body_length`` long (y, the hem at y = 0, the collar at y = body_length); a sleeve ``sleeve_length`` long and
``sleeve_width`` wide hangs off each shoulder (the top ``sleeve_width`` of the body, both sides).  Nodes sit on the
grid of pitch ``spacing``; every grid square with its four corners in the T becomes two triangles.

Edges (index pairs into the nodes): ``stretch`` the grid's sides and both diagonals of every square (structural and
shear springs), ``bend`` the pairs two grid steps apart along x or y with the middle node in the sheet (bending
springs).  Rest lengths are those of the flat sheet.
"""


import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ClothMesh", "TShirtSpec", "subdivision_matrix", "tshirt_mesh"]


@dataclass
class TShirtSpec:
    """A child's T-shirt (m, kg): body 0.40 × 0.46 m, 0.12 m sleeves, 0.16 kg of cotton jersey (≈ 0.5 kg/m²)."""

    body_width: float = 0.40
    body_length: float = 0.46
    sleeve_length: float = 0.12
    sleeve_width: float = 0.16
    spacing: float = 0.04
    mass: float = 0.16

    def validate(self) -> None:
        for name in ("body_width", "body_length", "sleeve_width", "spacing", "mass"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TShirtSpec.{name} must be > 0, got {value!r}")
        if not (math.isfinite(self.sleeve_length) and self.sleeve_length >= 0):
            raise ValueError(f"TShirtSpec.sleeve_length must be >= 0, got {self.sleeve_length!r}")
        if self.sleeve_width > self.body_length:
            raise ValueError(f"TShirtSpec.sleeve_width ({self.sleeve_width}) must be <= body_length "
                             f"({self.body_length})")
        if min(self.body_width, self.body_length) < 2 * self.spacing:
            raise ValueError(f"TShirtSpec.spacing ({self.spacing}) must leave >= 2 grid steps across the body")


@dataclass
class ClothMesh:
    """The sheet: ``X0`` (N, 3) flat node positions (m), ``triangles`` (T, 3), ``stretch`` (E, 2) and ``bend``
    (B, 2) node index pairs with rest lengths ``stretch_rest`` (E,) and ``bend_rest`` (B,) (m), ``grid`` (N, 2) the
    nodes' integer grid coordinates, ``node_mass`` (kg, equal for all nodes)."""

    X0: np.ndarray
    triangles: np.ndarray
    stretch: np.ndarray
    stretch_rest: np.ndarray
    bend: np.ndarray
    bend_rest: np.ndarray
    grid: np.ndarray
    node_mass: float

    @property
    def n(self) -> int:
        return len(self.X0)


def tshirt_mesh(spec: TShirtSpec | None = None) -> ClothMesh:
    """The T-shirt's mesh (default ``TShirtSpec()``), centred on the body's centre (x = 0, y = 0 at mid-length), flat
    at z = 0."""
    spec = spec or TShirtSpec()
    spec.validate()
    h = spec.spacing
    nx_body = int(round(spec.body_width / h))
    ny = int(round(spec.body_length / h))
    n_sleeve = int(round(spec.sleeve_length / h))
    n_sw = int(round(spec.sleeve_width / h))
    # grid columns i in [-n_sleeve, nx_body + n_sleeve], rows j in [0, ny]; a node is in the T if it is in the body
    # or in a sleeve (the top n_sw rows)
    nodes = {}
    for j in range(ny + 1):
        for i in range(-n_sleeve, nx_body + n_sleeve + 1):
            if 0 <= i <= nx_body or j >= ny - n_sw:
                nodes[(i, j)] = len(nodes)
    grid = np.array(list(nodes.keys()), int)
    X0 = np.c_[(grid[:, 0] - nx_body / 2) * h, (grid[:, 1] - ny / 2) * h, np.zeros(len(grid))]
    triangles, stretch, bend = [], set(), []
    for (i, j), a in nodes.items():
        b, c, d = nodes.get((i + 1, j)), nodes.get((i, j + 1)), nodes.get((i + 1, j + 1))
        if None not in (b, c, d):
            triangles += [(a, b, d), (a, d, c)]
            stretch |= {(a, b), (a, c), (b, d), (c, d), (a, d), (b, c)}
        for di, dj in ((2, 0), (0, 2)):
            m, e = nodes.get((i + di // 2, j + dj // 2)), nodes.get((i + di, j + dj))
            if m is not None and e is not None:
                bend.append((a, e))
    stretch = np.array(sorted(tuple(sorted(p)) for p in stretch), int)
    bend = np.array(bend, int)
    return ClothMesh(X0=X0, triangles=np.array(triangles, int), stretch=stretch, stretch_rest=_lengths(X0, stretch),
                     bend=bend, bend_rest=_lengths(X0, bend), grid=grid, node_mass=spec.mass / len(X0))


def _lengths(X: np.ndarray, E: np.ndarray) -> np.ndarray:
    return np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)


def subdivision_matrix(mesh: ClothMesh, levels: int) -> np.ndarray:
    """S (D, N): the points of the mesh's grid refined ``levels`` times (pitch spacing / levels) as bilinear
    combinations of the nodes (D = N for 1; every node is one of the rows, with weight 1), so that S X is the refined
    sheet of a node configuration X (N, 3).  Points inside a grid square are bilinear in its four corners; points on
    a side with no square beside it are linear in its two ends."""
    if not (isinstance(levels, (int, np.integer)) and levels >= 1):
        raise ValueError(f"levels must be an integer >= 1, got {levels!r}")
    key = {tuple(r): k for k, r in enumerate(mesh.grid.tolist())}
    rows = []
    for (i, j), a in key.items():
        for di in range(levels):
            for dj in range(levels):
                u, v = di / levels, dj / levels
                if di == 0 and dj == 0:
                    rows.append({a: 1.0})
                elif all(c in key for c in ((i + 1, j), (i, j + 1), (i + 1, j + 1))):
                    rows.append({a: (1 - u) * (1 - v), key[(i + 1, j)]: u * (1 - v), key[(i, j + 1)]: (1 - u) * v,
                                 key[(i + 1, j + 1)]: u * v})
                elif dj == 0 and (i + 1, j) in key:
                    rows.append({a: 1 - u, key[(i + 1, j)]: u})
                elif di == 0 and (i, j + 1) in key:
                    rows.append({a: 1 - v, key[(i, j + 1)]: v})
    S = np.zeros((len(rows), mesh.n))
    for r, weights in enumerate(rows):
        for c, w in weights.items():
            S[r, c] = w
    return S
