"""Makes the grasp database H of Eq. (5.2b) (``models/grasp_database.npz``): one source object per family of
:mod:`models.objects`, its point cloud as the grasping cell's two depth cameras see it, and its demonstrated grasps.

Run:  python -m models.make_grasp_database [--out models/grasp_database.npz] [--max-points 900] [--calibration 20]

The source object rests at the workspace centre and is captured at ``YAWS`` (four quarter turns: the teacher turns
the object so that every side is seen once); each capture is segmented (background mask, 5 mm voxels, DBSCAN:
:mod:`leafsystems.grasping.segmentation`), the largest cluster mapped into the object frame O with the known pose,
and the captures merged on the 5 mm grid (``cloud_full``).  The registration cloud ``cloud`` is the same on the
finest grid (5 mm, i.e. itself, then 6, 7 … mm) that leaves at most ``max_points`` points.  The grasps are
:func:`models.objects.object_grasps` of the source object: the demonstration, taught as poses of the gripper's pinch
frame in O (a cup by its handle or rim, pliers at the joint, …).

The unknown-object threshold of each family (``FamilyEntry.threshold``) is calibrated on ``calibration`` random
objects of the family (their own random stream, not the scenario's): ``THRESHOLD_FACTOR`` × the largest
classification score (5.6)-(5.8) of the family's source registered onto them, so that an object scoring above it
resembles its nearest family less than any calibration member did.
"""
import argparse
import math
from pathlib import Path

import numpy as np

from models.objects import FAMILIES, object_grasps, rest_pose, sample_object, source_object

__all__ = ["capture_object_cloud", "reduce_cloud", "calibration_scores", "make_database", "DEFAULT_PATH", "YAWS"]

DEFAULT_PATH = Path(__file__).resolve().parent / "grasp_database.npz"
YAWS = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
THRESHOLD_FACTOR = 1.4
CALIBRATION_SEED = 5_000_003


def capture_object_cloud(spec, yaws=YAWS, cell_cfg=None) -> np.ndarray:
    """The merged 5 mm cloud (N, 3) of ``spec`` in its frame O from the cell's cameras at the given yaws."""
    from diagrams.grasping_cell import GraspingCell
    from leafsystems.grasping.segmentation import segment_objects, voxel_down_sample

    cell = GraspingCell(cell_cfg, spec, robot=False)
    center = cell.cfg.cameras[0].target[:2]
    seg = cell.cfg.segmentation
    parts = []
    for yaw in yaws:
        X_WO = rest_pose(center, yaw, cell.cfg.table_height, lift=0.0)
        cell.place_object(X_WO)
        cell.capture_background()
        clusters = segment_objects(cell.cloud(), seg)
        if not clusters:
            raise RuntimeError(f"the {spec.family} source object was not seen at yaw {yaw:.2f} rad")
        X_OW = X_WO.inverse()
        parts.append(clusters[0] @ X_OW.rotation().matrix().T + X_OW.translation())
    return voxel_down_sample(np.vstack(parts), seg.voxel_size)


def reduce_cloud(X: np.ndarray, max_points: int, voxel: float = 0.005, step: float = 0.001) -> np.ndarray:
    """X itself if it has at most ``max_points`` points, else X on the finest voxel grid (``voxel + step``,
    ``voxel + 2 step``, …) that leaves at most that many."""
    from leafsystems.grasping.segmentation import voxel_down_sample

    if max_points < 10:
        raise ValueError(f"max_points must be >= 10, got {max_points}")
    if len(X) <= max_points:
        return np.asarray(X, float).copy()
    out = voxel_down_sample(X, voxel + step)
    while len(out) > max_points:
        voxel += step
        out = voxel_down_sample(X, voxel)
    return out


def calibration_scores(entry, family: str, n: int, cell_cfg=None, classifier=None) -> np.ndarray:
    """The classification scores (m) of the source ``entry`` registered onto ``n`` random objects of ``family``
    seen by the cell's cameras at random headings (the calibration stream ``CALIBRATION_SEED``)."""
    from diagrams.grasping_cell import GraspingCell
    from leafsystems.grasping.classification import register_source
    from leafsystems.grasping.classification import ClassifierConfig
    from leafsystems.grasping.segmentation import segment_objects

    cfg = ClassifierConfig() if classifier is None else classifier
    rng = np.random.default_rng([CALIBRATION_SEED, FAMILIES.index(family)])
    out = []
    for _ in range(int(n)):
        spec = sample_object(family, rng)
        cell = GraspingCell(cell_cfg, spec, robot=False)
        c = cell.cfg.cameras[0].target[:2]
        cell.place_object(rest_pose(np.asarray(c) + rng.uniform(-0.08, 0.08, 2), rng.uniform(-math.pi, math.pi),
                                    cell.cfg.table_height, lift=0.0))
        cell.capture_background()
        clusters = segment_objects(cell.cloud(), cell.cfg.segmentation)
        if clusters:
            out.append(register_source(entry, clusters[0], cfg, cell.cfg.table_height, family).score)
    return np.array(out)


def make_database(max_points: int = 900, families=FAMILIES, cell_cfg=None, calibration: int = 20):
    """The :class:`leafsystems.grasping.database.GraspDatabase` of the source objects (module docstring)."""
    from leafsystems.grasping.database import FamilyEntry, GraspDatabase

    entries = {}
    for f in families:
        spec = source_object(f)
        full = capture_object_cloud(spec, cell_cfg=cell_cfg)
        names, grasps = object_grasps(spec)
        params = {k: float(v) for k, v in spec.params.items()}
        entries[f] = FamilyEntry(cloud=reduce_cloud(full, max_points), cloud_full=full, grasps=grasps, names=names,
                                 params=params)
        if calibration > 0:
            scores = calibration_scores(entries[f], f, calibration, cell_cfg)
            entries[f].threshold = THRESHOLD_FACTOR * float(scores.max()) if len(scores) else float("nan")
    return GraspDatabase(list(families), entries)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m models.make_grasp_database", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_PATH)
    p.add_argument("--max-points", type=int, default=900)
    p.add_argument("--calibration", type=int, default=20, help="random objects per family for the threshold")
    args = p.parse_args(argv)
    db = make_database(args.max_points, calibration=args.calibration)
    db.save(args.out)
    for f in db.families:
        e = db[f]
        print(f"{f:12s} cloud {len(e.cloud):4d} points (full {len(e.cloud_full):4d}), unknown above "
              f"{1e3 * e.threshold:.1f} mm, grasps: {', '.join(e.names)}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
