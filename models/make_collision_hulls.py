"""Few-vertex collision hulls of the FANUC LR Mate 200iD/7L links, each containing its link's mesh.

Run from the repository root (numpy and scipy only)::

    python -m models.make_collision_hulls                     # all links, at most 128 vertices each
    python -m models.make_collision_hulls --max-vertices 96 link_2 link_4
    python -m models.make_collision_hulls --check             # report only, write nothing

Reads ``meshes/fanuc_lrmate200id7l/visual/LINK.obj`` and writes ``meshes/fanuc_lrmate200id7l/collision/LINK.obj``
(to a temporary file in the same folder, then ``os.replace``), which the URDF loads with ``<drake:declare_convex/>``.
The meshes' own convex hulls have 193-2,864 vertices, which made Drake's distance queries slow and their values
noisy; these have at most ``--max-vertices`` and contain the mesh.

Method, per link, with V the mesh's vertices and H = conv(V) (``scipy.spatial.ConvexHull``).  The collision hull
is an intersection of **supporting half-spaces** of V, n·x ≤ max_{v ∈ V} n·v
(``scipy.spatial.HalfspaceIntersection``, about the mean of H's vertices).  Each of them holds every mesh vertex, so the result contains the mesh by
construction; it is finally scaled about that centre by 1 + s, with s the smallest that moves every plane out by
``SAFETY`` = 0.1 µm (so that the printed coordinates and Drake's own Qhull run cannot put a mesh vertex outside;
it moves a vertex by < 1 µm), and containment is checked again on the written coordinates.

1. **Greedy cutting.**  Start from the bounding box (the six axis planes) and repeatedly add the supporting plane
   that cuts the polytope's vertex farthest from H deepest: its normal is the direction from that vertex's
   closest point on H to the vertex.  Each plane adds about two vertices; stop before the polytope has more than
   ``--max-vertices`` and keep the plane set with the smallest offset seen.
2. **Plane exchange.**  Drop a plane (of the 5 whose removal raises the offset least, the first that helps),
   refill by step 1 and keep the result if its offset is smaller; repeat until no exchange helps.  At 128
   vertices this took the offsets from 1.09/3.16/3.21/1.81/1.64/1.22/0.10 mm (base_link, link_1 … link_6) to
   1.01/2.52/2.84/1.47/1.25/0.86/0.10 mm.

The **offset** (printed, and written in each OBJ's header) is the Hausdorff distance from the collision hull to H:
the largest distance of one of its vertices from H (distance to a convex set is convex, so its maximum over the
polytope is at a vertex), computed exactly as the smallest point-to-triangle distance to H's boundary triangles.
It is how far the collision geometry reaches beyond the real link.  The script refuses (does not write, exit
status 1) a hull reaching farther than ``--max-offset`` (3 mm) or not containing every mesh vertex.

Measured (default ``--max-vertices 128``, 21 s): 126-128 vertices per link (66-80 planes), offsets 0.10 mm (link_6)
to 2.84 mm (link_2); the table is in ``meshes/fanuc_lrmate200id7l/README.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

MESH_DIR = Path(__file__).resolve().parent / "meshes" / "fanuc_lrmate200id7l"
LINKS = ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6")
SAFETY = 1e-7  # m, the smallest margin by which the hull contains every mesh vertex


@dataclass
class Hull:
    """A reduced hull: vertices (n, 3), outward triangles (m, 3) (0-based), and its figures."""

    vertices: np.ndarray
    triangles: np.ndarray
    planes: int  # number of supporting planes it is the intersection of
    offset: float  # m, Hausdorff distance from the hull to conv(mesh)


def read_obj_vertices(path: Path) -> np.ndarray:
    """The ``v x y z`` lines of an OBJ file as an (n, 3) float array."""
    rows = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    return np.array(rows, float)


def closest_points_on_hull(P: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (m,) and closest points (m, 3) of points P (m, 3) on the surface made of ``triangles`` (t, 3, 3)
    (for points outside a convex body, its boundary's closest point is the body's)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.einsum("mtk,tk->mt", P[:, None, :] - a[None], n)
    foot = P[:, None, :] - h[..., None] * n[None]  # (m, t, 3), projection on each triangle's plane

    def inner_side(u, v):  # the foot is on the triangle's side of edge u→v
        return np.einsum("mtk,tk->mt", np.cross(v - u, foot - u[None]), n) >= 0.0

    inside = inner_side(a, b) & inner_side(b, c) & inner_side(c, a)
    best_d = np.where(inside, np.abs(h), np.inf)
    best_x = foot
    for u, v in ((a, b), (b, c), (c, a)):  # else the closest point is on an edge
        e = v - u
        s = np.clip(np.einsum("mtk,tk->mt", P[:, None, :] - u[None], e) / np.einsum("tk,tk->t", e, e), 0.0, 1.0)
        x = u[None] + s[..., None] * e[None]
        d = np.linalg.norm(P[:, None, :] - x, axis=2)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_x = np.where(better[..., None], x, best_x)
    j = np.argmin(best_d, axis=1)
    rows = np.arange(len(P))
    return best_d[rows, j], best_x[rows, j]


def polytope(normals: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Vertices of {x : normals x ≤ levels}, a bounded polytope with the origin inside (else ``ValueError``), with
    the copies Qhull returns of a vertex where more than three planes meet welded (within 1e-9 m)."""
    halfspaces = np.column_stack([normals, -levels])
    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # an unbounded intersection: points at infinity
            points = HalfspaceIntersection(halfspaces, np.zeros(3)).intersections
    except QhullError as e:
        raise ValueError("not a bounded polytope around the origin") from e
    if not np.all(np.isfinite(points)) or np.abs(points).max() > 10.0:
        raise ValueError("not a bounded polytope around the origin")
    points = points[ConvexHull(points).vertices]
    keep = np.ones(len(points), bool)
    for i, j in sorted(cKDTree(points).query_pairs(1e-9)):
        if keep[i]:
            keep[j] = False
    return points[keep]


class _Cutter:
    """Polytopes cut from one mesh's supporting planes, with the distances of their vertices to the mesh's hull
    (memoised by vertex: a cut keeps most vertices).  Works about the mean of H's vertices."""

    def __init__(self, V: np.ndarray):
        self.centre = V[ConvexHull(V).vertices].mean(axis=0)  # strictly inside H: the half-spaces' interior point
        self.W = V - self.centre
        hull = ConvexHull(self.W)
        self._eq = hull.equations
        self._triangles = self.W[hull.simplices]
        self._memo: dict[bytes, tuple[float, np.ndarray]] = {}

    def levels(self, normals: np.ndarray) -> np.ndarray:
        """The supporting planes' levels max_v n·v (the centred frame)."""
        return (self.W @ normals.T).max(axis=0)

    def polytope(self, normals: np.ndarray) -> np.ndarray:
        """The intersection of the supporting half-spaces n·x ≤ max_v n·v (vertices, centred frame)."""
        return polytope(normals, self.levels(normals))

    def distances(self, P: np.ndarray, memo: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Distances of P's vertices to the mesh's hull and their closest points on it."""
        keys = [np.round(p, 12).tobytes() for p in P] if memo else [b""] * len(P)
        new = [i for i, k in enumerate(keys) if not memo or k not in self._memo]
        if new:
            Q = P[new]
            dq, xq = np.zeros(len(Q)), Q.copy()
            outside = (Q @ self._eq[:, :3].T + self._eq[:, 3]).max(axis=1) > 0.0
            if outside.any():
                dq[outside], xq[outside] = closest_points_on_hull(Q[outside], self._triangles)
            if not memo:
                return dq, xq
            self._memo.update({keys[i]: (di, xi) for i, di, xi in zip(new, dq, xq)})
        return (np.array([self._memo[k][0] for k in keys]), np.array([self._memo[k][1] for k in keys]))

    def offset(self, normals: np.ndarray) -> float:
        """Hausdorff distance of the polytope of ``normals`` from the mesh's hull (inf if it is unbounded)."""
        try:
            return float(self.distances(self.polytope(normals))[0].max())
        except ValueError:
            return np.inf

    def greedy(self, normals: np.ndarray, max_vertices: int) -> tuple[np.ndarray, float]:
        """Adds planes, each cutting the farthest vertex (from the hull) deepest, while the polytope has at most
        ``max_vertices`` vertices; returns the planes with the smallest offset seen and that offset."""
        best = (normals, np.inf)
        while True:
            P = self.polytope(normals)
            if len(P) > max_vertices:
                return best
            d, x = self.distances(P)
            if d.max() < best[1]:
                best = (normals, float(d.max()))
            i = int(np.argmax(d))
            if d[i] <= SAFETY:
                return best
            normals = np.vstack([normals, (P[i] - x[i]) / d[i]])  # the supporting plane at the closest point


def reduce_hull(V: np.ndarray, max_vertices: int = 128, exchanges: int = 100, tries: int = 5) -> Hull:
    """The collision hull of mesh vertices V (module: greedy cutting, then up to ``exchanges`` plane exchanges
    trying the ``tries`` best removals each)."""
    if max_vertices < 8:
        raise ValueError(f"max_vertices must be >= 8 (the starting bounding box), got {max_vertices!r}")
    cut = _Cutter(np.asarray(V, float))
    normals, offset = cut.greedy(np.vstack([np.eye(3), -np.eye(3)]), max_vertices)
    for _ in range(exchanges):
        cost = [cut.offset(np.delete(normals, j, axis=0)) for j in range(len(normals))]
        for j in np.argsort(cost)[:tries]:
            if not np.isfinite(cost[j]):
                break
            candidate, value = cut.greedy(np.delete(normals, j, axis=0), max_vertices)
            if value < offset - 1e-7:
                normals, offset = candidate, value
                break
        else:
            break
    # Margin: scale about the centre by 1 + s, which moves every plane out by s · level ≥ SAFETY.
    levels = cut.levels(normals)
    P = cut.polytope(normals) * (1.0 + SAFETY / levels.min())
    offset = float(cut.distances(P, memo=False)[0].max())
    return Hull(P + cut.centre, outward_triangles(P), len(normals), offset)


def outward_triangles(vertices: np.ndarray) -> np.ndarray:
    """The hull's triangles with outward (counter-clockwise seen from outside) winding."""
    hull = ConvexHull(vertices)
    tri = hull.simplices.copy()
    a, b, c = (vertices[tri[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0.0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri


def _fmt(x: float) -> str:
    """Fixed-point to 1e-10 m (rounding moves a vertex by ≤ 5e-11 m, well inside ``SAFETY``), trailing zeros cut."""
    s = f"{x:.10f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-", "-0") else s


def obj_text(link: str, source: Path, hull: Hull, n_source: int) -> str:
    """The OBJ file: a header in the style of the converted meshes, then ``v`` and outward ``f`` lines."""
    header = [
        f"# FANUC LR Mate 200iD/7L {link} (collision), metres, in the link frame.",
        (f"# Made by models/make_collision_hulls.py from ../visual/{source.name} ({n_source} vertices, sha256"
         f" {hashlib.sha256(source.read_bytes()).hexdigest()}):"),
        (f"# intersection of {hull.planes} supporting planes of the mesh (greedy cutting of the worst corner), contains"
         f" the mesh; max offset {hull.offset * 1e3:.2f} mm outside the mesh's convex hull. BSD licence: ../LICENSE."),
        f"# {len(hull.vertices)} vertices, {len(hull.triangles)} triangles",
    ]
    lines = header + [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in hull.vertices]
    lines += [f"f {i} {j} {k}" for i, j, k in hull.triangles + 1]
    return "\n".join(lines) + "\n"


def write_atomically(path: Path, text: str) -> None:
    """Writes ``text`` to a temporary file beside ``path``, then renames it over ``path``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)  # mkstemp makes it 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def containment_error(V: np.ndarray, hull_vertices: np.ndarray) -> float:
    """Largest plane distance (m) of a mesh vertex outside conv(hull_vertices) (≤ 0: all inside)."""
    eq = ConvexHull(hull_vertices).equations
    return float((V @ eq[:, :3].T + eq[:, 3]).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("links", nargs="*", default=list(LINKS), help="links to make (default: all)")
    ap.add_argument("--max-vertices", type=int, default=128)
    ap.add_argument("--max-offset", type=float, default=0.003, help="m; refuse a hull reaching farther out")
    ap.add_argument("--check", action="store_true", help="report only, write nothing")
    args = ap.parse_args(argv)
    status = 0
    print(f"{'link':10s} {'mesh v':>7s} {'its hull v':>10s} {'planes':>6s} {'collision v':>11s} {'offset mm':>9s}"
          f" {'margin m':>9s}")
    for link in args.links:
        if link not in LINKS:
            raise SystemExit(f"unknown link {link!r}; one of {', '.join(LINKS)}")
        source = MESH_DIR / "visual" / f"{link}.obj"
        V = read_obj_vertices(source)
        hull = reduce_hull(V, args.max_vertices)
        text = obj_text(link, source, hull, len(V))
        written = np.array([line.split()[1:4] for line in text.splitlines() if line.startswith("v ")], float)
        err = containment_error(V, written)
        print(f"{link:10s} {len(V):7d} {len(ConvexHull(V).vertices):10d} {hull.planes:6d} {len(hull.vertices):11d}"
              f" {hull.offset * 1e3:9.3f} {-err:9.1e}")  # margin: every mesh vertex is inside by at least this
        if err > 0.0 or hull.offset > args.max_offset:
            print(f"  {link}: not written (containment {err:.1e} m, offset {hull.offset * 1e3:.2f} mm)")
            status = 1
            continue
        if not args.check:
            write_atomically(MESH_DIR / "collision" / f"{link}.obj", text)
    return status


if __name__ == "__main__":
    sys.exit(main())
