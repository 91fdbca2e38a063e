"""The grasp database H of Eq. (5.2b): per object family, the source object's point cloud and its demonstrated
grasps, saved as one ``.npz`` (``allow_pickle=False``) through :mod:`leafsystems.common.io`.

Arrays per family F (O: the source object's frame, z up, the table at z = 0; m)::

    F.cloud       (N, 3)     the registration cloud X (at most ``max_points`` points)
    F.cloud_full  (N', 3)    the 5 mm cloud the dissimilarity (5.6)-(5.8) is measured with
    F.grasps      (I, 4, 4)  X_OG of the demonstrated grasps (x_G closing axis, z_G approach, origin the centre)
    F.names       (I,)       the grasps' names
    F.params      ()         the source object's parameters, JSON text
    F.threshold   ()         the family's unknown-object threshold on the classification score (m; NaN: none)
"""
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leafsystems.common.io import atomic_save_npz, load_npz

__all__ = ["FamilyEntry", "GraspDatabase", "FORMAT"]

FORMAT = "skill_learning.grasp_database.v1"


@dataclass
class FamilyEntry:
    """One family's source object: clouds (m, O frame), grasps X_OG (I, 4, 4), their names, the parameters, and
    the score above which an object classified as this family is of no known family (m; NaN: the classifier's
    global threshold)."""

    cloud: np.ndarray
    cloud_full: np.ndarray
    grasps: np.ndarray
    names: list
    params: dict = field(default_factory=dict)
    threshold: float = float("nan")

    def validate(self, family: str) -> None:
        for name in ("cloud", "cloud_full"):
            A = np.asarray(getattr(self, name))
            if A.ndim != 2 or A.shape[1] != 3 or len(A) < 10 or not np.all(np.isfinite(A)):
                raise ValueError(f"{family}.{name} must be a finite (N >= 10, 3) array, got shape {A.shape}")
        G = np.asarray(self.grasps)
        if G.ndim != 3 or G.shape[1:] != (4, 4) or not 1 <= len(G) <= 12:
            raise ValueError(f"{family}.grasps must be (I, 4, 4) with 1 <= I <= 12, got {G.shape}")
        if len(self.names) != len(G):
            raise ValueError(f"{family}.names must name each of its {len(G)} grasps")


@dataclass
class GraspDatabase:
    """Families in a fixed order (the classifier's class indices) and their :class:`FamilyEntry`."""

    families: list
    entries: dict

    def __post_init__(self):
        for f in self.families:
            if f not in self.entries:
                raise ValueError(f"GraspDatabase: family {f!r} has no entry")
            self.entries[f].validate(f)

    def __getitem__(self, family: str) -> FamilyEntry:
        return self.entries[family]

    def save(self, path) -> None:
        arrays = {"families": np.array(self.families)}
        for f in self.families:
            e = self.entries[f]
            arrays[f"{f}.cloud"] = np.asarray(e.cloud, float)
            arrays[f"{f}.cloud_full"] = np.asarray(e.cloud_full, float)
            arrays[f"{f}.grasps"] = np.asarray(e.grasps, float)
            arrays[f"{f}.names"] = np.array(e.names)
            arrays[f"{f}.params"] = np.array(json.dumps(e.params, sort_keys=True))
            arrays[f"{f}.threshold"] = np.array(float(e.threshold))
        atomic_save_npz(path, FORMAT, **arrays)

    @classmethod
    def load(cls, path) -> "GraspDatabase":
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no grasp database at {str(path)!r}; make it with: python -m models.make_grasp_database")
        a = load_npz(path, FORMAT)
        families = [str(f) for f in a["families"]]
        entries = {f: FamilyEntry(cloud=a[f"{f}.cloud"], cloud_full=a[f"{f}.cloud_full"], grasps=a[f"{f}.grasps"],
                                  names=[str(n) for n in a[f"{f}.names"]], params=json.loads(str(a[f"{f}.params"])),
                                  threshold=float(a[f"{f}.threshold"]) if f"{f}.threshold" in a else float("nan"))
                   for f in families}
        return cls(families, entries)
