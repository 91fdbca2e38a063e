"""Writes the FANUC LR Mate 200iD/7L visual meshes, ``models/meshes/fanuc_lrmate200id7l/visual/LINK.obj``, from the
binary STLs of ROS-Industrial's ``fanuc_lrmate200id_support`` (the project's reference copy by default).

    python -m models.make_fanuc_meshes [--source ../shared/reference/fanuc_lrmate200id7l_meshes]

Each STL becomes a Wavefront OBJ with the same triangles in the same order and winding: the float32 vertex
coordinates de-duplicated by exact equality and printed as the shortest decimal that reads back as the same float32,
and one unit normal per triangle (``vn``; faces ``f a//n b//n c//n``, flat shading) — Drake's VTK renderer refuses
an OBJ without normals, so the depth cameras could not render the arm.  The collision hulls are made from these
files by :mod:`models.make_collision_hulls`.  Files are written atomically.
"""

import argparse
import hashlib
import os
import struct
import tempfile
from pathlib import Path

import numpy as np

LINKS = ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6")
MESH_DIR = Path(__file__).resolve().parent / "meshes" / "fanuc_lrmate200id7l"
DEFAULT_SOURCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "fanuc_lrmate200id7l_meshes"


def read_binary_stl(data: bytes) -> np.ndarray:
    """Triangle corners (T, 3, 3) float32 of a binary STL."""
    if len(data) < 84:
        raise ValueError("not a binary STL: shorter than its 84-byte header")
    n = struct.unpack("<I", data[80:84])[0]
    if len(data) != 84 + 50 * n:
        raise ValueError(f"not a binary STL: {len(data)} bytes for {n} triangles")
    dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    return np.frombuffer(data, dt, count=n, offset=84)["v"].copy()


def obj_text(corners: np.ndarray, header: list[str]) -> str:
    """OBJ text of triangles ``corners`` (T, 3, 3): shared vertices, one face normal per triangle."""
    verts, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    tri = inverse.reshape(-1, 3)
    c = corners.astype(np.float64)
    normals = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])

    def fmt(x):
        return np.format_float_positional(x, unique=True, trim="-")

    lines = [f"# {h}" for h in header] + [f"# {len(verts)} vertices, {len(tri)} triangles"]
    lines += [f"v {fmt(x)} {fmt(y)} {fmt(z)}" for x, y, z in verts]
    lines += [f"vn {a:.6f} {b:.6f} {c_:.6f}" for a, b, c_ in normals]
    lines += [f"f {i}//{k} {j}//{k} {m}//{k}" for k, (i, j, m) in enumerate(tri + 1, start=1)]
    return "\n".join(lines) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o644)  # mkstemp creates 0600
    os.replace(tmp, path)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m models.make_fanuc_meshes", description=__doc__.splitlines()[0])
    p.add_argument("--source", type=Path, default=DEFAULT_SOURCE, help="folder with visual/LINK.stl and SOURCE_COMMIT")
    args = p.parse_args(argv)
    commit = (args.source / "SOURCE_COMMIT").read_text().split()[0][:12]
    out = MESH_DIR / "visual"
    out.mkdir(parents=True, exist_ok=True)
    for link in LINKS:
        data = (args.source / "visual" / f"{link}.stl").read_bytes()
        header = [f"FANUC LR Mate 200iD/7L {link} (visual), metres, in the link frame.",
                  f"Converted from ROS-Industrial fanuc_lrmate200id_support visual/{link}.stl (commit {commit},",
                  f"sha256 {hashlib.sha256(data).hexdigest()}) by python -m models.make_fanuc_meshes; BSD licence: "
                  "../LICENSE."]
        _atomic_write(out / f"{link}.obj", obj_text(read_binary_stl(data), header))
        print(f"wrote {out / f'{link}.obj'}")


if __name__ == "__main__":
    main()
